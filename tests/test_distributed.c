/* What a distributed optimisation rests on, checked in one process: the
 * images and gradients of disjoint sample ranges add up to those of all
 * samples, and the shares of the processes (optimize_share) cover every
 * sample of every view exactly once. The MPI runs themselves are in
 * test_optimize.c (optimize_mpi_*) and tests/mpi_check.c. */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "adjoint/adjoint.h"
#include "adjoint/fd.h"
#include "adjoint/optimize.h"
#include "grad_util.h"
#include "mpi_util.h"
#include "pbdr.h"
#include "test.h"
#include "transport/render.h"

static double lumps(int x, int y, int z)
{
    return 2.0 + sin(1.3 * x + 0.4) * cos(0.9 * y - 0.2) + 0.6 * cos(1.7 * z + 0.5 * x);
}

/* A grid medium over a diffuse floor, lit by a sky and a sun, through a
 * Gaussian reconstruction filter: pixels get weights from neighbouring
 * samples, so the film's normalisation is not a sample count. */
static pbdr_scene *ranges_scene(pbdr_context *ctx, int spp)
{
    grad_write_vol(ctx, "lumps.vol", 6, lumps);
    char xml[4096];
    snprintf(xml, sizeof xml,
             "<scene version='3.0.0'><integrator type='volpath'><integer name='max_depth' value='5'/></integrator>"
             "<sensor type='perspective'><float name='fov' value='50'/>"
             "<transform name='to_world'><lookat origin='0.5,0.9,2.4' target='0.5,0.4,0.5' up='0,1,0'/></transform>"
             "<sampler type='independent'><integer name='sample_count' value='%d'/></sampler>"
             "<film type='hdrfilm'><integer name='width' value='20'/><integer name='height' value='16'/>"
             "<rfilter type='gaussian'/></film></sensor>"
             "<emitter type='constant'><rgb name='radiance' value='0.4,0.5,0.7'/></emitter>"
             "<emitter type='directional'><vector name='direction' value='-0.5,-1,-0.3'/>"
             "<rgb name='irradiance' value='4,3.8,3.4'/></emitter>"
             "<bsdf type='diffuse' id='floor'><rgb name='reflectance' value='0.5,0.4,0.3'/></bsdf>"
             "<shape type='rectangle'><transform name='to_world'><rotate x='1' angle='-90'/><scale value='2'/>"
             "<translate x='0.5' y='-0.01' z='0.5'/></transform><ref id='floor'/></shape>"
             "<shape type='cube'><transform name='to_world'><scale value='0.5'/><translate x='0.5' y='0.5' z='0.5'/>"
             "</transform><bsdf type='null'/><medium type='heterogeneous' name='interior' id='cloud'>"
             "<volume type='gridvolume' name='sigma_t'><string name='filename' value='lumps.vol'/></volume>"
             "<float name='albedo' value='0.8'/></medium></shape></scene>",
             spp);
    return grad_load_scene(ctx, xml);
}

static image render_range(pbdr_context *ctx, pbdr_scene *sc, int spp, int first, int count)
{
    pbdr_render_options ro;
    pbdr_render_options_init(&ro);
    ro.spp = spp;
    ro.seed = 41;
    ro.seed_set = 1;
    ro.sample_first = first;
    ro.sample_count = count;
    image img;
    REQUIRE_OK(ctx, render_rgb(ctx, sc, &ro, &img, NULL));
    return img;
}

static double image_sum(const image *a)
{
    double s = 0;
    for (size_t i = 0; i < (size_t)a->width * a->height * 3; i++)
        s += a->data[i];
    return s;
}

TEST(render_sample_ranges_add_up)
{
    pbdr_context *ctx = test_context(0);
    const int spp = 7;
    pbdr_scene *sc = ranges_scene(ctx, spp);
    image full = render_range(ctx, sc, spp, 0, 0);
    /* Two splits of the 7 samples, one of them with a single-sample range. */
    static const int cuts[2][4] = {{0, 3, 7, -1}, {0, 1, 4, 7}};
    double peak = 0;
    for (size_t i = 0; i < (size_t)full.width * full.height * 3; i++)
        peak = fmax(peak, full.data[i]);
    CHECK(peak > 0.05);
    for (int c = 0; c < 2; c++) {
        image sum;
        REQUIRE_OK(ctx, image_alloc(ctx, &sum, full.width, full.height, 3));
        for (int k = 0; k + 1 < 4 && cuts[c][k + 1] >= 0; k++) {
            int first = cuts[c][k], count = cuts[c][k + 1] - cuts[c][k];
            image part = render_range(ctx, sc, spp, first, count);
            /* A part carries its share of the light: normalised by the
             * weight of all samples, not by its own. */
            double share = image_sum(&part) / image_sum(&full);
            CHECK_MSG(fabs(share - (double)count / spp) < 0.25 * count / spp + 0.05,
                      "samples [%d, %d) hold %.3f of the image, not about %.3f", first, first + count, share,
                      (double)count / spp);
            for (size_t i = 0; i < (size_t)full.width * full.height * 3; i++)
                sum.data[i] += part.data[i];
            image_free(&part);
        }
        double worst = 0;
        for (size_t i = 0; i < (size_t)full.width * full.height * 3; i++)
            worst = fmax(worst, fabs((double)sum.data[i] - full.data[i]));
        printf("    split %d: max |sum of ranges - all samples| = %.3g (peak %.3g)\n", c, worst, peak);
        CHECK_MSG(worst <= 1e-5 * peak, "the ranges' images add up to within %.3g of the full image, not 1e-5 * %.3g",
                  worst, peak);
        image_free(&sum);
    }
    /* A range outside the spp is an error, not an empty image. */
    pbdr_render_options ro;
    pbdr_render_options_init(&ro);
    ro.spp = spp;
    ro.sample_first = 5;
    ro.sample_count = 3;
    image bad;
    CHECK(render_rgb(ctx, sc, &ro, &bad, NULL) == PBDR_ERROR_INVALID_ARGUMENT);
    image_free(&full);
    pbdr_scene_release(sc);
    pbdr_context_release(ctx);
}

/* The PRB pass over all spp samples against passes over [0, a) and [a, spp)
 * into the same gradient buffers. */
TEST(prb_sample_ranges_add_up)
{
    pbdr_context *ctx = test_context(0);
    const int spp = 6, a = 2;
    pbdr_scene *sc = ranges_scene(ctx, spp);
    param *params[2] = {grad_param(sc, "cloud.sigma_t.data"), grad_param(sc, "floor.reflectance.value")};
    for (int i = 0; i < 2; i++)
        REQUIRE_OK(ctx, param_enable_grad(ctx, params[i]));
    /* d loss / d image against a brighter target: nonzero nearly everywhere. */
    image target = render_range(ctx, sc, 16, 0, 0);
    for (size_t i = 0; i < (size_t)target.width * target.height * 3; i++)
        target.data[i] = 1.3f * target.data[i] + 0.02f;
    image dI = grad_weighting(ctx, sc, &target, 16);
    adjoint_options o = {.sensor = 0, .spp = spp, .seed = 9, .method = PBDR_GRAD_PRB,
                         .density = PBDR_DENSITY_POISSON};
    float *full[2];
    params_zero_grad(&sc->params);
    REQUIRE_OK(ctx, adjoint_render(ctx, sc, &o, &dI, NULL));
    for (int i = 0; i < 2; i++) {
        full[i] = malloc(params[i]->size * sizeof(float));
        memcpy(full[i], params[i]->grad, params[i]->size * sizeof(float));
    }
    /* The first range alone: a different, smaller estimate. */
    params_zero_grad(&sc->params);
    o.sample_first = 0;
    o.sample_count = a;
    REQUIRE_OK(ctx, adjoint_render(ctx, sc, &o, &dI, NULL));
    double first_part = 0, whole = 0;
    for (size_t k = 0; k < params[0]->size; k++) {
        first_part += params[0]->grad[k];
        whole += full[0][k];
    }
    o.sample_first = a;
    o.sample_count = spp - a;
    REQUIRE_OK(ctx, adjoint_render(ctx, sc, &o, &dI, NULL));
    printf("    sum of density derivatives: all %.5g, samples [0, %d) %.5g\n", whole, a, first_part);
    CHECK_MSG(fabs(first_part) < 0.8 * fabs(whole) && fabs(first_part) > 0.05 * fabs(whole),
              "samples [0, %d) carry %.3g of the derivative %.3g: not about their share", a, first_part, whole);
    for (int i = 0; i < 2; i++) {
        double peak = 0, worst = 0;
        for (size_t k = 0; k < params[i]->size; k++) {
            peak = fmax(peak, fabs(full[i][k]));
            worst = fmax(worst, fabs((double)params[i]->grad[k] - full[i][k]));
        }
        printf("    %s: max |[0,%d) + [%d,%d) - all| = %.3g (peak %.3g)\n", params[i]->name, a, a, spp, worst, peak);
        CHECK(peak > 0);
        CHECK_MSG(worst <= 1e-5 * peak, "%s: the ranges' gradients differ by %.3g from the pass over all samples",
                  params[i]->name, worst);
        free(full[i]);
    }
    image_free(&dI);
    image_free(&target);
    pbdr_scene_release(sc);
    pbdr_context_release(ctx);
}

TEST(optimize_share_covers_every_sample_once)
{
    int owner[12][40];
    optimize_piece pieces[12];
    for (int n = 1; n <= 9; n++)
        for (int spp = 1; spp <= 7; spp += 2)
            for (int size = 1; size <= 12; size++) {
                for (int b = 0; b < n; b++)
                    for (int k = 0; k < spp; k++)
                        owner[b][k] = -1;
                int total = 0, most = 0, least = 1 << 30;
                for (int r = 0; r < size; r++) {
                    int count = optimize_share(n, spp, r, size, pieces), mine = 0;
                    for (int p = 0; p < count; p++) {
                        const optimize_piece *pc = &pieces[p];
                        CHECK(pc->batch_index >= 0 && pc->batch_index < n && pc->count > 0 && pc->first >= 0 &&
                              pc->first + pc->count <= spp);
                        CHECK(p == 0 || pc->batch_index > pieces[p - 1].batch_index);
                        for (int k = pc->first; k < pc->first + pc->count; k++) {
                            CHECK_MSG(owner[pc->batch_index][k] < 0, "n %d spp %d size %d: sample %d of view %d twice",
                                      n, spp, size, k, pc->batch_index);
                            owner[pc->batch_index][k] = r;
                        }
                        mine += pc->count;
                    }
                    total += mine;
                    most = mine > most ? mine : most;
                    least = mine < least ? mine : least;
                }
                CHECK_MSG(total == n * spp, "n %d spp %d size %d: %d of %d samples shared out", n, spp, size, total,
                          n * spp);
                CHECK(most - least <= 1); /* balanced to a sample */
                /* A view is split exactly when more than one rank holds part of it. */
                for (int b = 0; b < n; b++) {
                    int split = 0;
                    for (int k = 1; k < spp; k++)
                        split |= owner[b][k] != owner[b][0];
                    CHECK_MSG(split == optimize_view_is_split(n, spp, size, b), "n %d spp %d size %d view %d", n, spp,
                              size, b);
                }
            }
}

/* The primitives over 3 real processes (tests/mpi_check.c): chunked sums,
 * agreement on a failure of one or two ranks, the public distributed step. */
TEST(distributed_primitives)
{
    const char *why = mpi_unavailable();
    if (why)
        test_skip(why);
    char prog[4096];
    snprintf(prog, sizeof prog, "%s/tests/pbdr-mpi-check", PBDR_BUILD_DIR);
    const char *log = test_path("mpi_check.log");
    const char *args[] = {"-n", "3", prog, "3", NULL};
    int rc = mpi_run(args, log, 120);
    char *text = NULL;
    size_t size = 0;
    FILE *f = fopen(log, "r");
    if (f) {
        text = calloc(1, 1 << 16);
        size = fread(text, 1, (1 << 16) - 1, f);
        fclose(f);
    }
    CHECK_MSG(rc == 0 && text && strstr(text, "3 processes, 0 failed checks"), "mpirun -n 3 pbdr-mpi-check: exit %d%s\n%s",
              rc, rc == -2 ? " (timed out: a hang)" : "", text ? text : "(no output)");
    (void)size;
    free(text);
}

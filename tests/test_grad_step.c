/* The whole gradient step (adjoint/step.h): render, loss, adjoint.
 *
 * What is estimated is G = d/dtheta loss(E[I(theta)]), the gradient of the
 * loss of the expected image. An adjoint that replays the render's own
 * paths with dL/dI of the render's whole image estimates instead
 * d/dtheta E[loss(I)], which for L2 adds the gradient of the image's
 * variance (large at a few samples per pixel). The step's reuse takes each
 * sample's dL/dI at the image without that sample, which removes it. The
 * reference is central finite differences, with common random numbers, of
 * the loss of renders at 256 spp: their own variance term is 64-128x
 * smaller than the naive estimate's at 2-4 spp. */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "adjoint/adjoint.h"
#include "adjoint/fd.h"
#include "adjoint/step.h"
#include "core/params.h"
#include "grad_util.h"
#include "pbdr.h"
#include "test.h"

/* A floor lit by a rectangle light, half shadowed by a block, with a back
 * wall bouncing light onto it: penumbra and indirect light make the 2-spp
 * image noisy. The floor's albedo is the parameter; `filter` the film's;
 * `medium` (NULL: none) defines a medium 'fog' the camera is in. */
static const char *step_scene(const char *filter, const char *medium)
{
    static char xml[4096];
    snprintf(xml, sizeof xml,
             "<scene version='3.0.0'>"
             "<integrator type='%s'><integer name='max_depth' value='4'/></integrator>%s"
             "<sensor type='perspective'><float name='fov' value='40'/>"
             "<transform name='to_world'><lookat origin='0,1.2,3.2' target='0,0.2,0' up='0,1,0'/></transform>"
             "%s"
             "<film type='hdrfilm'><integer name='width' value='20'/><integer name='height' value='16'/>"
             "<rfilter type='%s'/></film></sensor>"
             "<bsdf type='diffuse' id='floor'><rgb name='reflectance' value='0.6, 0.5, 0.4'/></bsdf>"
             "<shape type='rectangle'><transform name='to_world'><rotate x='1' angle='-90'/><scale value='2'/>"
             "</transform><ref id='floor'/></shape>"
             "<shape type='rectangle'><transform name='to_world'><scale value='2'/><translate z='-1.5'/>"
             "</transform><bsdf type='diffuse'><rgb name='reflectance' value='0.8'/></bsdf></shape>"
             "<shape type='cube'><transform name='to_world'><scale value='0.3'/><translate x='-0.3' y='0.3'/>"
             "</transform><bsdf type='diffuse'><rgb name='reflectance' value='0.3'/></bsdf></shape>"
             "<shape type='rectangle'><transform name='to_world'><rotate x='1' angle='90'/><scale value='0.4'/>"
             "<translate x='0.4' y='1.6' z='0.2'/></transform>"
             "<emitter type='area'><rgb name='radiance' value='12'/></emitter></shape>"
             "</scene>",
             medium ? "volpath" : "path", medium ? medium : "", medium ? "<ref id='fog'/>" : "", filter);
    return xml;
}

typedef enum step_kind { STEP_REUSE, STEP_INDEPENDENT, STEP_NAIVE } step_kind;


/* One step's d(loss)/d(s) for every entry of p moved by s (their gradients
 * summed: the albedo's three channels, a grid's voxels), L2 loss. */
static double step_once(pbdr_context *ctx, pbdr_scene *sc, param *p, const image *T, int spp, uint64_t seed,
                        step_kind kind, pbdr_density_estimator density, uint64_t *rays, uint64_t *render_rays)
{
    params_zero_grad(&sc->params);
    pbdr_render_stats ps = {0};
    adjoint_stats as = {0};
    if (kind == STEP_NAIVE) {
        /* The adjoint replays the render's paths with the whole image's dL/dI. */
        pbdr_render_options ro;
        pbdr_render_options_init(&ro);
        ro.spp = spp, ro.seed = seed, ro.seed_set = 1;
        double loss;
        image dI;
        REQUIRE_OK(ctx, primal_loss(ctx, sc, &ro, PBDR_LOSS_L2, T, &loss, &dI, &ps));
        adjoint_options ao = {.spp = spp, .seed = seed, .method = PBDR_GRAD_PRB, .density = density};
        REQUIRE_OK(ctx, adjoint_render(ctx, sc, &ao, &dI, &as));
        image_free(&dI);
    } else {
        grad_step_options g = {.adjoint = {.spp = spp, .seed = seed, .method = PBDR_GRAD_PRB, .density = density},
                               .loss = PBDR_LOSS_L2, .weight = 1.f, .independent = kind == STEP_INDEPENDENT,
                               .independent_seed = seed ^ 0x9e3779b97f4a7c15ull};
        CHECK(grad_step_reuses(sc, &g) == (kind == STEP_REUSE));
        double loss;
        REQUIRE_OK(ctx, grad_step(ctx, sc, &g, T, &loss, NULL, &ps, &as));
    }
    CHECK_MSG(as.nonfinite == 0, "%llu non-finite contributions", (unsigned long long)as.nonfinite);
    if (rays)
        *rays += ps.rays + as.rays;
    if (render_rays)
        *render_rays += ps.rays;
    double g = 0;
    for (size_t i = 0; i < p->size; i++)
        g += p->grad[i];
    return g;
}

static grad_estimate step_estimate(pbdr_context *ctx, pbdr_scene *sc, param *p, const image *T, int spp, int seeds,
                                   uint64_t seed0, step_kind kind, pbdr_density_estimator density)
{
    seeds = grad_seed_count(seeds);
    REQUIRE_OK(ctx, param_enable_grad(ctx, p));
    double s = 0, s2 = 0, t0 = grad_seconds_now();
    for (int k = 0; k < seeds; k++) {
        double v = step_once(ctx, sc, p, T, spp, seed0 + (uint64_t)k, kind, density, NULL, NULL);
        s += v, s2 += v * v;
    }
    grad_estimate g = {0};
    grad_estimate_finish(&g, s, s2, seeds, t0);
    return g;
}

/* Central differences of the L2 loss of renders at spp, every entry of p
 * moved by +-h together, one common seed per pair. */
static grad_estimate loss_fd(pbdr_context *ctx, pbdr_scene *sc, param *p, const image *T, float h, int spp,
                             int seeds, uint64_t seed0)
{
    seeds = grad_seed_count(seeds);
    double t0 = grad_seconds_now();
    float *v0 = malloc(p->size * sizeof *v0);
    memcpy(v0, p->data, p->size * sizeof *v0);
    double s = 0, s2 = 0;
    for (int k = 0; k < seeds; k++) {
        double l[2];
        for (int side = 0; side < 2; side++) {
            for (size_t c = 0; c < p->size; c++)
                p->data[c] = v0[c] + (side ? -h : h);
            REQUIRE_OK(ctx, param_changed(ctx, p));
            pbdr_render_options ro;
            pbdr_render_options_init(&ro);
            ro.spp = spp, ro.seed = seed0 + (uint64_t)k, ro.seed_set = 1;
            REQUIRE_OK(ctx, primal_loss(ctx, sc, &ro, PBDR_LOSS_L2, T, &l[side], NULL, NULL));
        }
        double v = (l[0] - l[1]) / (2.0 * h);
        s += v, s2 += v * v;
    }
    memcpy(p->data, v0, p->size * sizeof *v0);
    free(v0);
    REQUIRE_OK(ctx, param_changed(ctx, p));
    grad_estimate g = {0};
    grad_estimate_finish(&g, s, s2, seeds, t0);
    return g;
}

/* The target: the scene rendered at 512 spp with p at 0.6 of its values. */
static image dimmer_target(pbdr_context *ctx, pbdr_scene *sc, param *p)
{
    float *v0 = malloc(p->size * sizeof *v0);
    memcpy(v0, p->data, p->size * sizeof *v0);
    for (size_t c = 0; c < p->size; c++)
        p->data[c] = 0.6f * v0[c];
    REQUIRE_OK(ctx, param_changed(ctx, p));
    image T = grad_render(ctx, sc, 512, 777);
    memcpy(p->data, v0, p->size * sizeof *v0);
    free(v0);
    REQUIRE_OK(ctx, param_changed(ctx, p));
    return T;
}

static void check_unbiased_in(pbdr_context *ctx, pbdr_scene *sc, param *p, float h, int spp, int fd_seeds,
                              pbdr_density_estimator density)
{
    image T = dimmer_target(ctx, sc, p);
    grad_estimate fd = loss_fd(ctx, sc, p, &T, h, 256, fd_seeds, 100);
    grad_estimate reuse = step_estimate(ctx, sc, p, &T, spp, 800, 1000, STEP_REUSE, density);
    grad_estimate indep = step_estimate(ctx, sc, p, &T, spp, 800, 50000, STEP_INDEPENDENT, density);
    grad_estimate naive = step_estimate(ctx, sc, p, &T, spp, 400, 90000, STEP_NAIVE, density);
    grad_check("reuse (2 walks) vs FD of the 256-spp loss", "reuse", reuse, "fd", fd, 0.01, 0.10);
    grad_check("independent seeds (3 walks) vs FD", "independent", indep, "fd", fd, 0.01, 0.10);
    /* both sides are adjoint estimates: at most 12 % (the grid's is 11 %, the surfaces' 2 %) */
    grad_check("reuse vs independent seeds", "reuse", reuse, "independent", indep, 0.01, 0.12);
    /* The check could fail: the same paths without leaving the sample out
     * are off by the variance's gradient, many standard errors. */
    double gap = fabs(naive.mean - fd.mean), noise = sqrt(naive.sem * naive.sem + fd.sem * fd.sem);
    printf("    the render's paths with the whole image's dL/dI: %.5g +- %.2g, %.1f standard errors from FD\n",
           naive.mean, naive.sem, gap / noise);
    CHECK_MSG(gap > 6.0 * noise && gap > 0.04 * fabs(fd.mean),
              "the naive estimate %.5g is not clearly biased against FD %.5g: the test cannot tell", naive.mean,
              fd.mean);
    image_free(&T);
}

static void check_unbiased(const char *filter, const char *medium, int spp)
{
    pbdr_context *ctx = test_context(0);
    pbdr_scene *sc = grad_load_scene(ctx, step_scene(filter, medium));
    check_unbiased_in(ctx, sc, grad_param(sc, "floor.reflectance.value"), 0.02f, spp, 16, PBDR_DENSITY_DIFF_RATIO);
    pbdr_scene_release(sc);
    pbdr_context_release(ctx);
}

TEST(grad_step_reuse_is_unbiased_box_filter) { check_unbiased("box", NULL, 2); }

/* A Gaussian filter spreads each sample over 5 x 5 pixels: the sample is
 * left out of each of them. */
TEST(grad_step_reuse_is_unbiased_gaussian_filter) { check_unbiased("gaussian", NULL, 2); }

/* The camera looks through fog: PRB's kept radiance includes the medium's
 * collisions and transmittance. At 4 spp: at 2 the image without a sample
 * is one sample (box filter), and the fog's noise then needs more seeds. */
TEST(grad_step_reuse_is_unbiased_in_fog)
{
    check_unbiased("box", "<medium type='homogeneous' id='fog'><rgb name='sigma_t' value='0.25'/>"
                          "<rgb name='albedo' value='0.8'/></medium>",
                   4);
}

/* The step's cost in rays: reuse walks each path twice (the render, the
 * replay), the independent adjoint three times. Rays, not seconds: the
 * count does not depend on the machine's load. */
TEST(grad_step_reuse_walks_each_path_twice)
{
    pbdr_context *ctx = test_context(0);
    pbdr_scene *sc = grad_load_scene(ctx, step_scene("box", NULL));
    param *p = grad_param(sc, "floor.reflectance.value");
    REQUIRE_OK(ctx, param_enable_grad(ctx, p));
    image T = dimmer_target(ctx, sc, p);
    uint64_t rays[2] = {0, 0}, render[2] = {0, 0};
    for (int kind = 0; kind < 2; kind++)
        for (int k = 0; k < 4; k++)
            step_once(ctx, sc, p, &T, 8, 10 + (uint64_t)k, (step_kind)kind, PBDR_DENSITY_DIFF_RATIO, &rays[kind],
                      &render[kind]);
    double reuse = (double)rays[0] / (double)render[0], indep = (double)rays[1] / (double)render[1];
    printf("    rays of a step over the render's: reuse %.3f, independent %.3f\n", reuse, indep);
    CHECK_MSG(reuse < 2.05 && reuse > 1.95, "reuse: %.3f renders of rays (2 expected)", reuse);
    CHECK_MSG(indep > 2.9 && indep < 3.1, "independent: %.3f renders of rays (3 expected)", indep);
    /* A part of the samples renders a part of the image: no reuse. */
    pbdr_render_stats ps = {0};
    adjoint_stats as = {0};
    grad_step_options g = {.adjoint = {.spp = 8, .seed = 3, .method = PBDR_GRAD_PRB, .sample_first = 2,
                                       .sample_count = 4},
                           .loss = PBDR_LOSS_L2, .weight = 1.f, .independent_seed = 4};
    double loss;
    REQUIRE_OK(ctx, grad_step(ctx, sc, &g, &T, &loss, NULL, &ps, &as));
    double part = (double)(ps.rays + as.rays) / (double)ps.rays;
    CHECK_MSG(part > 2.8 && part < 3.2, "a part of the samples: %.3f renders of rays (3 expected)", part);
    image_free(&T);
    pbdr_scene_release(sc);
    pbdr_context_release(ctx);
}

/* Where reuse cannot work, the step gives the adjoint its own paths, and a
 * reused render that is not the pass's samples is refused. */
TEST(grad_step_reuse_only_where_it_holds)
{
    pbdr_context *ctx = test_context(0);
    pbdr_scene *sc = grad_load_scene(ctx, step_scene("box", NULL));
    param *p = grad_param(sc, "floor.reflectance.value");
    REQUIRE_OK(ctx, param_enable_grad(ctx, p));
    grad_step_options g = {.adjoint = {.spp = 1, .seed = 3, .method = PBDR_GRAD_PRB}, .loss = PBDR_LOSS_L2,
                           .weight = 1.f};
    CHECK(!grad_step_reuses(sc, &g)); /* one sample: the image without it is empty */
    g.adjoint.spp = 4;
    CHECK(grad_step_reuses(sc, &g));
    g.adjoint.method = PBDR_GRAD_RB;
    CHECK(!grad_step_reuses(sc, &g)); /* RB walks once anyway */

    pbdr_render_options ro;
    pbdr_render_options_init(&ro);
    ro.spp = 4, ro.seed = 3, ro.seed_set = 1;
    image I;
    sample_store kept;
    REQUIRE_OK(ctx, render_rgb_keep(ctx, sc, &ro, &I, NULL, &kept));
    double loss;
    image dI;
    REQUIRE_OK(ctx, loss_eval(ctx, PBDR_LOSS_L2, &I, &I, &loss, &dI));
    adjoint_reuse ru = {.samples = &kept, .image = &I, .target = &I, .loss = PBDR_LOSS_L2, .weight = 1.f};
    adjoint_options ao = {.spp = 4, .seed = 4, .method = PBDR_GRAD_PRB, .reuse = &ru};
    CHECK(adjoint_render(ctx, sc, &ao, &dI, NULL) == PBDR_ERROR_INVALID_ARGUMENT); /* another seed */
    CHECK(strstr(pbdr_last_error(ctx), "same sensor, seed") != NULL);
    ao.seed = 3, ao.spp = 8;
    CHECK(adjoint_render(ctx, sc, &ao, &dI, NULL) == PBDR_ERROR_INVALID_ARGUMENT); /* other samples */
    ao.spp = 4;
    REQUIRE_OK(ctx, adjoint_render(ctx, sc, &ao, &dI, NULL));
    sample_store_free(&kept);
    image_free(&dI);
    image_free(&I);
    pbdr_scene_release(sc);
    pbdr_context_release(ctx);
}

/* The cloud demo's configuration in small: a grid medium's density, with
 * differential ratio tracking, under a sky and a sun; the sky around the
 * cube is seen directly (its pixels' loss gradient is 0). */
static double lumpy_density(int x, int y, int z) { return 0.8 + 0.6 * ((x * 5 + y * 3 + z) % 3); }

TEST(grad_step_reuse_is_unbiased_grid_density_drt)
{
    if (test_sanitized())
        test_skip("statistical, 30 s in the release run; its code paths run in the other grad_step tests");
    pbdr_context *ctx = test_context(0);
    grad_write_vol(ctx, "density.vol", 6, lumpy_density);
    pbdr_scene *sc = grad_load_scene(
        ctx, "<scene version='3.0.0'>"
             "<integrator type='volpath'><integer name='max_depth' value='6'/></integrator>"
             "<sensor type='perspective'><float name='fov' value='35'/>"
             "<transform name='to_world'><lookat origin='0.5,0.8,3' target='0.5,0.5,0.5' up='0,1,0'/></transform>"
             "<film type='hdrfilm'><integer name='width' value='16'/><integer name='height' value='16'/>"
             "<rfilter type='box'/></film></sensor>"
             "<emitter type='constant'><rgb name='radiance' value='0.4, 0.5, 0.7'/></emitter>"
             "<emitter type='directional'><vector name='direction' value='-0.4,-1,-0.3'/>"
             "<rgb name='irradiance' value='3'/></emitter>"
             "<shape type='cube'><transform name='to_world'><scale value='0.5'/><translate x='0.5' y='0.5' z='0.5'/>"
             "</transform><bsdf type='null'/>"
             "<medium type='heterogeneous' name='interior' id='smoke'><float name='albedo' value='0.8'/>"
             "<volume type='gridvolume' name='sigma_t'><string name='filename' value='density.vol'/></volume>"
             "</medium></shape></scene>");
    param *p = grad_param(sc, "smoke.sigma_t.data");
    check_unbiased_in(ctx, sc, p, 0.05f, 8, 40, PBDR_DENSITY_DIFF_RATIO);
    pbdr_scene_release(sc);
    pbdr_context_release(ctx);
}

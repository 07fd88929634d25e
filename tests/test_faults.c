/* Numerical faults and concurrency: NaN/Inf written through the API are
 * rejected with a status (and never rendered), the optimiser refuses
 * non-finite gradients before changing anything, the adjoint pass counts and
 * drops the non-finite terms a majorant equal to sigma_t produces, and two
 * contexts rendering and differentiating different scenes on two threads at
 * once give exactly what each gives alone (scripts/tsan runs this last test
 * under ThreadSanitizer). */
#include <math.h>
#include <pthread.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "adjoint/adjoint.h"
#include "core/params.h"
#include "grad_util.h"
#include "media/grid.h"
#include "pbdr.h"
#include "test.h"
#include "transport/medium.h"
#include "transport/scene.h"

static const char surface_xml[] =
    "<scene version='3.0.0'>"
    "<integrator type='path'><integer name='max_depth' value='4'/></integrator>"
    "<sensor type='perspective'><float name='fov' value='40'/>"
    "<transform name='to_world'><lookat origin='0,0,4' target='0,0,0' up='0,1,0'/></transform>"
    "<film type='hdrfilm'><integer name='width' value='16'/><integer name='height' value='16'/></film></sensor>"
    "<emitter type='constant'><rgb name='radiance' value='1'/></emitter>"
    "<shape type='sphere'><bsdf type='diffuse' id='mat'><rgb name='reflectance' value='0.5, 0.4, 0.3'/></bsdf>"
    "</shape></scene>";

/* A cube of heterogeneous medium (the .vol in the test folder) under a
 * constant environment and a sun, so shadow rays cross the medium. */
static const char *medium_xml(const char *vol, int res)
{
    static char xml[4096];
    snprintf(xml, sizeof xml,
             "<scene version='3.0.0'>"
             "<integrator type='volpath'><integer name='max_depth' value='6'/></integrator>"
             "<sensor type='perspective'><float name='fov' value='30'/>"
             "<transform name='to_world'><lookat origin='0.5,0.7,3.2' target='0.5,0.5,0.5' up='0,1,0'/></transform>"
             "<film type='hdrfilm'><integer name='width' value='%d'/><integer name='height' value='%d'/>"
             "<rfilter type='box'/></film></sensor>"
             "<emitter type='constant'><rgb name='radiance' value='0.5, 0.6, 0.8'/></emitter>"
             "<emitter type='directional'><vector name='direction' value='-0.4,-1,-0.2'/>"
             "<rgb name='irradiance' value='3'/></emitter>"
             "<shape type='cube'><transform name='to_world'><scale value='0.5'/><translate x='0.5' y='0.5' z='0.5'/>"
             "</transform><bsdf type='null'/>"
             "<medium type='heterogeneous' name='interior' id='smoke'>"
             "<volume type='gridvolume' name='sigma_t'><string name='filename' value='%s'/></volume>"
             "<float name='albedo' value='0.8'/></medium></shape></scene>",
             res, res, vol);
    return xml;
}

static double two(int x, int y, int z)
{
    (void)x, (void)y, (void)z;
    return 2.0;
}

static double lumpy(int x, int y, int z)
{
    return 0.5 + 0.4 * x + 0.3 * ((y * 7 + z * 3) % 5);
}

static pbdr_scene *load(pbdr_context *ctx, const char *xml)
{
    pbdr_scene *sc = NULL;
    REQUIRE_OK(ctx, pbdr_scene_load_string(ctx, xml, test_tmpdir(), NULL, &sc));
    return sc;
}

static pbdr_param *find(pbdr_context *ctx, pbdr_scene *sc, const char *name)
{
    pbdr_param *p = NULL;
    REQUIRE_OK(ctx, pbdr_scene_find_param(ctx, sc, name, &p));
    return p;
}

static pbdr_image *render(pbdr_context *ctx, pbdr_scene *sc, int spp, uint64_t seed)
{
    pbdr_render_options ro;
    pbdr_render_options_init(&ro);
    ro.spp = spp;
    ro.seed = seed;
    ro.seed_set = 1;
    pbdr_image *img = NULL;
    REQUIRE_OK(ctx, pbdr_render(ctx, sc, &ro, &img, NULL));
    return img;
}

/* A constant image gradient of the sensor's size. */
static pbdr_image *constant_dloss(pbdr_context *ctx, int w, int h, float v)
{
    pbdr_image *g = NULL;
    REQUIRE_OK(ctx, pbdr_image_create(ctx, w, h, 3, &g));
    float *d = pbdr_image_data(g);
    for (int i = 0; i < 3 * w * h; i++)
        d[i] = v;
    return g;
}

static int all_finite(const float *v, size_t n)
{
    for (size_t i = 0; i < n; i++)
        if (!isfinite(v[i]))
            return 0;
    return 1;
}

/* ------------------------------------------------ NaN / Inf through the API */

TEST(fault_param_nonfinite_rejected)
{
    pbdr_context *ctx = test_context(1);
    grad_write_vol(ctx, "lumpy.vol", 4, lumpy);
    pbdr_scene *sc = load(ctx, surface_xml);
    pbdr_param *albedo = find(ctx, sc, "mat.reflectance.value");
    float *d = pbdr_param_data(albedo);
    const float saved[3] = {d[0], d[1], d[2]};
    pbdr_image *before = render(ctx, sc, 4, 7);

    const float bad[] = {NAN, INFINITY, -INFINITY};
    pbdr_image *dl = constant_dloss(ctx, 16, 16, 1.f);
    REQUIRE_OK(ctx, pbdr_param_enable_grad(ctx, albedo));
    for (int i = 0; i < 3; i++) {
        d[1] = bad[i];
        CHECK(pbdr_param_changed(ctx, albedo) == PBDR_ERROR_NUMERIC);
        CHECK_MSG(strstr(pbdr_last_error(ctx), "mat.reflectance.value") != NULL, "%s", pbdr_last_error(ctx));
        /* Neither pass may consume the rejected values. */
        pbdr_image *img = NULL;
        CHECK(pbdr_render(ctx, sc, NULL, &img, NULL) == PBDR_ERROR_NUMERIC && img == NULL);
        CHECK(strstr(pbdr_last_error(ctx), "mat.reflectance.value") != NULL);
        CHECK(pbdr_adjoint(ctx, sc, NULL, dl, NULL) == PBDR_ERROR_NUMERIC);
        CHECK(all_finite(pbdr_param_grad(albedo), 3));
    }
    d[1] = 1.5f; /* finite but outside [0, 1] */
    CHECK(pbdr_param_changed(ctx, albedo) == PBDR_ERROR_INVALID_ARGUMENT);
    pbdr_image *img = NULL;
    CHECK(pbdr_render(ctx, sc, NULL, &img, NULL) == PBDR_ERROR_NUMERIC);

    /* Valid values again: accepted, and the image is the one from before. */
    memcpy(d, saved, sizeof saved);
    REQUIRE_OK(ctx, pbdr_param_changed(ctx, albedo));
    pbdr_image *after = render(ctx, sc, 4, 7);
    CHECK(memcmp(pbdr_image_data(before), pbdr_image_data(after), 16 * 16 * 3 * sizeof(float)) == 0);
    pbdr_image_release(before);
    pbdr_image_release(after);
    pbdr_image_release(dl);
    pbdr_scene_release(sc);

    /* A grid voxel, through the same handle API. */
    sc = load(ctx, medium_xml("lumpy.vol", 8));
    pbdr_param *density = find(ctx, sc, "smoke.sigma_t.data");
    float *v = pbdr_param_data(density);
    size_t n = pbdr_param_size(density);
    CHECK(n >= 64);
    float old = v[n / 2];
    v[n / 2] = NAN;
    CHECK(pbdr_param_changed(ctx, density) == PBDR_ERROR_NUMERIC);
    CHECK(strstr(pbdr_last_error(ctx), "smoke.sigma_t.data") != NULL);
    CHECK(pbdr_render(ctx, sc, NULL, &img, NULL) == PBDR_ERROR_NUMERIC);
    v[n / 2] = old;
    REQUIRE_OK(ctx, pbdr_param_changed(ctx, density));
    img = render(ctx, sc, 2, 1);
    CHECK(all_finite(pbdr_image_data(img), 8 * 8 * 3));
    pbdr_image_release(img);
    pbdr_scene_release(sc);
    pbdr_context_release(ctx);
}

/* param_changed checks blocks of values without branches: an offender at
 * every position that matters (first, each side of a block edge, last, a
 * short tail) and of every kind is found, named by its index, and the
 * values accepted again once it is gone. */
TEST(fault_param_changed_finds_every_offender)
{
    pbdr_context *ctx = test_context(1);
    enum { N = 3001 };
    float *data = malloc(N * sizeof *data);
    for (size_t i = 0; i < N; i++)
        data[i] = (float)(i % 7) / 7.f;
    param_registry reg = {0};
    param *p = NULL;
    const int shape[3] = {N, 0, 0};
    REQUIRE_OK(ctx, params_add(ctx, &reg, "t.values", PBDR_PARAM_ARRAY, data, N, shape, NULL, 0.f, 1.f, NULL, NULL,
                               &p));
    REQUIRE_OK(ctx, param_changed(ctx, p));
    const size_t where[] = {0, 1023, 1024, 2047, 2048, 2999, 3000};
    const float bad[] = {NAN, INFINITY, -INFINITY, -1e-6f, 1.0001f, 3e38f};
    for (size_t w = 0; w < sizeof where / sizeof *where; w++)
        for (size_t b = 0; b < sizeof bad / sizeof *bad; b++) {
            float keep = data[where[w]];
            data[where[w]] = bad[b];
            pbdr_status st = param_changed(ctx, p);
            pbdr_status want = isfinite(bad[b]) ? PBDR_ERROR_INVALID_ARGUMENT : PBDR_ERROR_NUMERIC;
            char index[32];
            snprintf(index, sizeof index, "[%zu]", where[w]);
            CHECK_MSG(st == want && p->rejected && strstr(pbdr_last_error(ctx), index), "at %zu, %g: %d %s",
                      where[w], bad[b], (int)st, pbdr_last_error(ctx));
            data[where[w]] = keep;
            CHECK(param_changed(ctx, p) == PBDR_OK && !p->rejected);
        }
    /* The range's own ends are valid. */
    data[5] = 0.f;
    data[2050] = 1.f;
    CHECK(param_changed(ctx, p) == PBDR_OK);
    params_free(&reg);
    free(data);
    pbdr_context_release(ctx);
}

TEST(fault_optimizer_rejects_nonfinite)
{
    pbdr_context *ctx = test_context(1);
    pbdr_scene *sc = load(ctx, surface_xml);
    pbdr_param *albedo = find(ctx, sc, "mat.reflectance.value");
    REQUIRE_OK(ctx, pbdr_param_enable_grad(ctx, albedo));
    pbdr_optimizer *opt = NULL;
    REQUIRE_OK(ctx, pbdr_optimizer_create(ctx, &albedo, 1, NULL, &opt));
    float *d = pbdr_param_data(albedo), *g = pbdr_param_grad(albedo);
    const float start[3] = {d[0], d[1], d[2]};

    g[0] = 1.f, g[1] = NAN, g[2] = -1.f;
    CHECK(pbdr_optimizer_step(ctx, opt) == PBDR_ERROR_NUMERIC);
    CHECK_MSG(strstr(pbdr_last_error(ctx), "mat.reflectance.value") != NULL, "%s", pbdr_last_error(ctx));
    CHECK(memcmp(d, start, sizeof start) == 0);
    g[1] = INFINITY;
    CHECK(pbdr_optimizer_step(ctx, opt) == PBDR_ERROR_NUMERIC);
    CHECK(memcmp(d, start, sizeof start) == 0);

    /* The refused steps left no trace: the first real step is Adam's first
     * step, which moves every entry by lr * range (0.02) against its
     * gradient's sign (bias-corrected m / sqrt(v) = sign(g)). */
    g[0] = 1.f, g[1] = 0.25f, g[2] = -1.f;
    REQUIRE_OK(ctx, pbdr_optimizer_step(ctx, opt));
    CHECK_NEAR(d[0], start[0] - 0.02f, 1e-5);
    CHECK_NEAR(d[1], start[1] - 0.02f, 1e-5);
    CHECK_NEAR(d[2], start[2] + 0.02f, 1e-5);

    /* A NaN written into the values (without pbdr_param_changed) is refused too. */
    float keep = d[2];
    d[2] = NAN;
    CHECK(pbdr_optimizer_step(ctx, opt) == PBDR_ERROR_NUMERIC);
    d[2] = keep;
    pbdr_optimizer_release(opt);
    pbdr_scene_release(sc);
    pbdr_context_release(ctx);
}

/* ------------------------------------------- non-finite adjoint contributions */

TEST(fault_adjoint_counts_nonfinite_where_majorant_equals_sigma_t)
{
    /* A constant density-2 grid whose majorants are set to exactly 2: ratio
     * tracking's factors 1 - sigma_t / mu are then 0, and the null-collision
     * derivative of each, -dsigma_t / (mu - sigma_t), divides by zero. The
     * adjoint pass must count and drop those terms and keep the gradient
     * finite; with the ordinary majorants (headroom above sigma_t) there are
     * none. */
    pbdr_context *ctx = test_context(0);
    grad_write_vol(ctx, "two.vol", 4, two);
    pbdr_scene *sc = load(ctx, medium_xml("two.vol", 8));
    pbdr_param *density = find(ctx, sc, "smoke.sigma_t.data");
    REQUIRE_OK(ctx, pbdr_param_enable_grad(ctx, density));
    pbdr_image *dl = constant_dloss(ctx, 8, 8, 0.01f);
    pbdr_adjoint_options ao;
    pbdr_adjoint_options_init(&ao);
    ao.spp = 16;
    ao.density = PBDR_DENSITY_NULL_COLLISION;
    pbdr_adjoint_stats stats = {.size = sizeof stats};
    REQUIRE_OK(ctx, pbdr_adjoint(ctx, sc, &ao, dl, &stats));
    CHECK_MSG(stats.nonfinite == 0, "%llu non-finite with headroom", (unsigned long long)stats.nonfinite);

    medium *m = sc->media[0];
    REQUIRE_OK(ctx, scene_prepare(ctx, sc));
    m->majorants_frozen = 1;
    size_t cells = (size_t)m->majorants.res[0] * m->majorants.res[1] * m->majorants.res[2];
    /* and no minorants: plain ratio tracking (with the density as its
     * control, residual tracking would place no tentative collision) */
    for (size_t i = 0; i < cells; i++) {
        m->majorants.max[i] = 2.f;
        if (m->majorants.min)
            m->majorants.min[i] = 0.f;
    }
    m->majorants.outside = 2.f;
    pbdr_scene_zero_grad(sc);
    REQUIRE_OK(ctx, pbdr_adjoint(ctx, sc, &ao, dl, &stats));
    printf("    %llu non-finite contributions dropped\n", (unsigned long long)stats.nonfinite);
    CHECK(stats.nonfinite > 0);
    const float *g = pbdr_param_grad(density);
    size_t n = pbdr_param_size(density);
    CHECK(all_finite(g, n));
    double sum = 0;
    for (size_t i = 0; i < n; i++)
        sum += fabs(g[i]);
    CHECK(sum > 0); /* the real-collision terms are still there */
    pbdr_image_release(dl);
    pbdr_scene_release(sc);
    pbdr_context_release(ctx);
}

/* --------------------------------------------------- concurrent contexts */

typedef struct job {
    const char *xml;
    const char *param;
    int spp;
    float *image;  /* out: the render */
    float *grad;   /* out: the gradient */
    size_t pixels, grad_size;
    int threads;
    int ok;
} job;

/* Render, L2 loss against a darker copy, adjoint: all in its own context. */
static void *run_job(void *arg)
{
    job *j = arg;
    pbdr_context_options co;
    pbdr_context_options_init(&co);
    co.threads = j->threads;
    pbdr_context *ctx = NULL;
    j->ok = 0;
    if (pbdr_context_create(&co, &ctx) != PBDR_OK)
        return NULL;
    pbdr_scene *sc = NULL;
    pbdr_image *img = NULL, *target = NULL, *dl = NULL;
    pbdr_param *p = NULL;
    pbdr_render_options ro;
    pbdr_render_options_init(&ro);
    ro.spp = j->spp;
    ro.seed = 3;
    ro.seed_set = 1;
    pbdr_adjoint_options ao;
    pbdr_adjoint_options_init(&ao);
    ao.spp = j->spp;
    double loss;
    if (pbdr_scene_load_string(ctx, j->xml, test_tmpdir(), NULL, &sc) != PBDR_OK ||
        pbdr_scene_find_param(ctx, sc, j->param, &p) != PBDR_OK || pbdr_param_enable_grad(ctx, p) != PBDR_OK ||
        pbdr_render(ctx, sc, &ro, &img, NULL) != PBDR_OK)
        goto done;
    j->pixels = (size_t)pbdr_image_width(img) * pbdr_image_height(img);
    if (pbdr_image_create(ctx, pbdr_image_width(img), pbdr_image_height(img), 3, &target) != PBDR_OK)
        goto done;
    for (size_t i = 0; i < 3 * j->pixels; i++)
        pbdr_image_data(target)[i] = 0.7f * pbdr_image_data(img)[i];
    if (pbdr_loss(ctx, PBDR_LOSS_L2, img, target, &loss, &dl) != PBDR_OK ||
        pbdr_adjoint(ctx, sc, &ao, dl, NULL) != PBDR_OK)
        goto done;
    j->grad_size = pbdr_param_size(p);
    j->image = malloc(3 * j->pixels * sizeof(float));
    j->grad = malloc(j->grad_size * sizeof(float));
    if (j->image && j->grad) {
        memcpy(j->image, pbdr_image_data(img), 3 * j->pixels * sizeof(float));
        memcpy(j->grad, pbdr_param_grad(p), j->grad_size * sizeof(float));
        j->ok = 1;
    }
done:
    if (!j->ok)
        fprintf(stderr, "    job %s: %s\n", j->param, pbdr_last_error(ctx));
    pbdr_image_release(img);
    pbdr_image_release(target);
    pbdr_image_release(dl);
    pbdr_scene_release(sc);
    pbdr_context_release(ctx);
    return NULL;
}

TEST(fault_concurrent_contexts_match_sequential)
{
    /* Two scenes (a surface albedo, a medium's voxels), each rendered and
     * differentiated in its own context with two workers, first one after
     * the other, then both at once on two threads. Paths are pure functions
     * of (seed, pixel, sample), so the concurrent results must be bitwise the
     * sequential ones, images and gradients alike, up to the order of float
     * additions in the gradient scatter (atomic adds from several workers),
     * hence a relative tolerance there. */
    pbdr_context *ctx = test_context(1);
    grad_write_vol(ctx, "lumpy.vol", 4, lumpy);
    pbdr_context_release(ctx);
    int spp = test_sanitized() ? 2 : 8;
    char medium[4096];
    snprintf(medium, sizeof medium, "%s", medium_xml("lumpy.vol", 16));
    job seq[2] = {{surface_xml, "mat.reflectance.value", spp, .threads = 2},
                  {medium, "smoke.sigma_t.data", spp, .threads = 2}};
    job par[2] = {seq[0], seq[1]};
    for (int i = 0; i < 2; i++)
        run_job(&seq[i]);
    pthread_t t[2];
    for (int i = 0; i < 2; i++)
        CHECK(pthread_create(&t[i], NULL, run_job, &par[i]) == 0);
    for (int i = 0; i < 2; i++)
        pthread_join(t[i], NULL);
    for (int i = 0; i < 2; i++) {
        CHECK(seq[i].ok && par[i].ok);
        if (!seq[i].ok || !par[i].ok)
            continue;
        CHECK_MSG(memcmp(seq[i].image, par[i].image, 3 * seq[i].pixels * sizeof(float)) == 0,
                  "%s: concurrent image differs", seq[i].param);
        double norm = 0, diff = 0;
        for (size_t k = 0; k < seq[i].grad_size; k++) {
            norm += fabs(seq[i].grad[k]);
            diff += fabs(seq[i].grad[k] - par[i].grad[k]);
        }
        CHECK_MSG(norm > 0 && diff <= 1e-4 * norm, "%s: gradient |diff| %g of |g| %g", seq[i].param, diff, norm);
        free(seq[i].image), free(seq[i].grad), free(par[i].image), free(par[i].grad);
    }
}

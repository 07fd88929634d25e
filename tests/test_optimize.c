/* The optimisation loop (adjoint/optimize.h, adam.h) and `pbdr optimize`:
 * Adam against a step computed by hand, coarse-to-fine upsampling that keeps
 * the picture, a small cloud reconstruction, resuming a killed run, and the
 * same reconstruction shared by 1 and 3 MPI processes. */
#include <dirent.h>
#include <stddef.h>
#include <math.h>
#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <time.h>
#include <unistd.h>

#include "adjoint/adam.h"
#include "adjoint/fd.h"
#include "adjoint/optimize.h"
#include "checkpoint_util.h"
#include "core/fileio.h"
#include "core/mesh_io.h"
#include "media/grid_io.h"
#include "mpi_util.h"
#include "pbdr.h"
#include "test.h"
#include "transport/scene.h"

/* A dense res^3 grid over the unit cube from f(x, y, z), written as .vol. */
static void write_vol(pbdr_context *ctx, const char *path, int res, double (*f)(double, double, double))
{
    float *data = malloc(sizeof(float) * (size_t)res * res * res);
    CHECK(data != NULL);
    for (int z = 0; z < res; z++)
        for (int y = 0; y < res; y++)
            for (int x = 0; x < res; x++)
                data[((size_t)z * res + y) * res + x] = (float)f((x + 0.5) / res, (y + 0.5) / res, (z + 0.5) / res);
    grid g;
    int r3[3] = {res, res, res};
    float bg[3] = {0, 0, 0};
    REQUIRE_OK(ctx, grid_create_dense(ctx, &g, r3, 1, data, bg, GRID_OUTSIDE_CLAMP));
    REQUIRE_OK(ctx, grid_save_vol(ctx, path, &g, v3(0, 0, 0), v3(1, 1, 1)));
    grid_free(&g);
    free(data);
}

/* Two soft blobs: smooth, mostly empty at the cube's edges, peak about 4.5. */
static double blobs(double x, double y, double z)
{
    double a = (x - 0.4) * (x - 0.4) + (y - 0.45) * (y - 0.45) + (z - 0.5) * (z - 0.5);
    double b = (x - 0.65) * (x - 0.65) + (y - 0.6) * (y - 0.6) + (z - 0.45) * (z - 0.45);
    return 4.5 * exp(-a / (2 * 0.12 * 0.12)) + 3.0 * exp(-b / (2 * 0.09 * 0.09));
}

static double constant_start(double x, double y, double z)
{
    (void)x, (void)y, (void)z;
    return 2.0;
}

/* A scene around the unit cube filled by the grid file `grid`: `views`
 * sensors of size x size on a ring, sky and sun. */
static const char *cloud_xml(const char *grid, int views, int size, int spp)
{
    static char xml[16384];
    int n = snprintf(xml, sizeof xml,
                     "<scene version='3.0.0'><integrator type='volpath'><integer name='max_depth' value='6'/>"
                     "</integrator>");
    for (int v = 0; v < views; v++) {
        /* A Fibonacci sphere: views from every side, none straight down. */
        double y = 0.8 * (1 - 2 * (v + 0.5) / views), az = v * 2.399963, el = asin(y);
        n += snprintf(xml + n, sizeof xml - (size_t)n,
                      "<sensor type='perspective'><float name='fov' value='45'/>"
                      "<transform name='to_world'><lookat origin='%.4f,%.4f,%.4f' target='0.5,0.5,0.5' up='0,1,0'/>"
                      "</transform><sampler type='independent'><integer name='sample_count' value='%d'/></sampler>"
                      "<film type='hdrfilm'><integer name='width' value='%d'/><integer name='height' value='%d'/>"
                      "<rfilter type='box'/></film></sensor>",
                      0.5 + 2.3 * cos(el) * sin(az), 0.5 + 2.3 * sin(el), 0.5 + 2.3 * cos(el) * cos(az), spp, size,
                      size);
    }
    snprintf(xml + n, sizeof xml - (size_t)n,
             "<emitter type='constant'><rgb name='radiance' value='0.4,0.5,0.7'/></emitter>"
             "<emitter type='directional'><vector name='direction' value='-0.5,-1,-0.3'/>"
             "<rgb name='irradiance' value='4,3.8,3.4'/></emitter>"
             "<shape type='cube'><transform name='to_world'><scale value='0.5'/><translate x='0.5' y='0.5' z='0.5'/>"
             "</transform><bsdf type='null'/><medium type='heterogeneous' name='interior' id='cloud'>"
             "<volume type='gridvolume' name='sigma_t'><string name='filename' value='%s'/></volume>"
             "<float name='albedo' value='0.8'/><integer name='majorant_resolution_factor' value='4'/>"
             "</medium></shape></scene>",
             grid);
    return xml;
}

static pbdr_scene *load_xml(pbdr_context *ctx, const char *xml)
{
    pbdr_scene *sc = NULL;
    REQUIRE_OK(ctx, pbdr_scene_load_string(ctx, xml, test_tmpdir(), NULL, &sc));
    return sc;
}

static param *find_param(pbdr_scene *sc, const char *name)
{
    param *p = params_find(&sc->params, name);
    CHECK_MSG(p != NULL, "no parameter '%s'", name);
    if (!p)
        exit(1);
    return p;
}

static image render(pbdr_context *ctx, pbdr_scene *sc, int sensor, int spp, uint64_t seed)
{
    pbdr_render_options ro;
    pbdr_render_options_init(&ro);
    ro.sensor = sensor;
    ro.spp = spp;
    ro.seed = seed;
    ro.seed_set = 1;
    image img;
    REQUIRE_OK(ctx, render_rgb(ctx, sc, &ro, &img, NULL));
    return img;
}

static double image_rmse(const image *a, const image *b)
{
    double s = 0;
    size_t n = (size_t)a->width * a->height * 3;
    for (size_t i = 0; i < n; i++)
        s += ((double)a->data[i] - b->data[i]) * ((double)a->data[i] - b->data[i]);
    return sqrt(s / (double)n);
}

static double image_mean(const image *a)
{
    double s = 0;
    size_t n = (size_t)a->width * a->height * 3;
    for (size_t i = 0; i < n; i++)
        s += a->data[i];
    return s / (double)n;
}

/* ------------------------------------------------------------------ Adam */

TEST(optimize_adam_matches_hand_step)
{
    pbdr_context *ctx = test_context(1);
    float data[3] = {1.0f, 5.0f, 0.05f}, grad[3];
    uint64_t version = 0;
    param p = {.name = "x", .kind = PBDR_PARAM_ARRAY, .data = data, .size = 3, .grad = grad, .version = &version,
               .lo = 0.f, .hi = 10.f};
    param *list[1] = {&p};
    float lr_rel = 0.01f; /* of the range hi - lo = 10: an absolute rate of 0.1 */
    adam opt;
    REQUIRE_OK(ctx, adam_init(ctx, &opt, list, 1, &lr_rel));
    const double g[2][3] = {{0.5, -2.0, 3.0}, {-0.25, 1.0, 1.0}};
    /* Kingma & Ba, Algorithm 1, in double, with the projection onto [lo, hi]. */
    double x[3] = {1.0, 5.0, 0.05}, m[3] = {0}, v[3] = {0};
    const double b1 = 0.9, b2 = 0.999, eps = 1e-8, lr = 0.1;
    for (int t = 1; t <= 2; t++) {
        for (int k = 0; k < 3; k++) {
            grad[k] = (float)g[t - 1][k];
            m[k] = b1 * m[k] + (1 - b1) * g[t - 1][k];
            v[k] = b2 * v[k] + (1 - b2) * g[t - 1][k] * g[t - 1][k];
            double mhat = m[k] / (1 - pow(b1, t)), vhat = v[k] / (1 - pow(b2, t));
            x[k] -= lr * mhat / (sqrt(vhat) + eps);
            x[k] = x[k] < 0 ? 0 : (x[k] > 10 ? 10 : x[k]);
        }
        REQUIRE_OK(ctx, adam_step(ctx, &opt));
        for (int k = 0; k < 3; k++)
            CHECK_NEAR(data[k], x[k], 1e-6 * fmax(1.0, fabs(x[k])));
        CHECK(version == (uint64_t)t);
        if (t == 1) {
            /* The first step moves every entry by lr against its gradient's
             * sign (mhat / sqrt(vhat) = sign(g)); entry 2 is clamped at lo = 0. */
            CHECK_NEAR(x[0], 0.9, 1e-7);
            CHECK_NEAR(x[1], 5.1, 1e-7);
            CHECK_NEAR(x[2], 0.0, 0.0);
        }
    }
    CHECK(opt.step == 2);
    adam_free(&opt);
    pbdr_context_release(ctx);
}

/* One smooth blob of compact support in the cube's corner: the bricks
 * beyond it hold only zeros. */
static double corner_blob(double x, double y, double z)
{
    double a = (x - 0.35) * (x - 0.35) + (y - 0.35) * (y - 0.35) + (z - 0.35) * (z - 0.35), r2 = 0.09;
    return a < r2 ? 3.0 * (1.0 - a / r2) * (1.0 - a / r2) : 0.0;
}

/* The corner blob's 20^3 grid (sparse: most bricks empty) in a one-view
 * scene of size x size pixels; *out its density parameter. */
static pbdr_scene *load_corner_scene(pbdr_context *ctx, int size, int spp, pbdr_param **out)
{
    char vol[4096];
    snprintf(vol, sizeof vol, "%s/corner20.vol", test_tmpdir());
    write_vol(ctx, vol, 20, corner_blob);
    pbdr_scene *sc = load_xml(ctx, cloud_xml("corner20.vol", 1, size, spp));
    *out = NULL;
    REQUIRE_OK(ctx, pbdr_scene_find_param(ctx, sc, "cloud.sigma_t.data", out));
    return sc;
}

/* The public grid layout (pbdr.h) as an API user reads it: a sparse grid's
 * voxels found through the documented brick formula, and after
 * pbdr_param_grid_make_dense through the (z, y, x) formula -- the same
 * values, the same image bit for bit (dense storage reads as bricks); a
 * caller with an older, shorter pbdr_grid_layout is refused a dense grid;
 * make_dense after the gradient is enabled is refused. */
TEST(optimize_public_grid_layout_bricks_and_dense)
{
    pbdr_context *ctx = test_context(0);
    const int n = 20;
    pbdr_param *h;
    pbdr_scene *sc = load_corner_scene(ctx, 24, 16, &h);
    pbdr_grid_layout l = {.size = sizeof l};
    REQUIRE_OK(ctx, pbdr_param_grid_layout(ctx, h, &l));
    CHECK(!l.dense && l.res[0] == n && l.brick_size == 8 && l.bricks[0] == 3);
    CHECK(l.brick_count > 0 && l.brick_count < 27);
    float *bricks = malloc((size_t)n * n * n * sizeof *bricks);
    const float *data = pbdr_param_data(h);
    int b = l.brick_size;
    for (int z = 0; z < n; z++)
        for (int y = 0; y < n; y++)
            for (int x = 0; x < n; x++) {
                int32_t k = l.brick_index[x / b + l.bricks[0] * (y / b + l.bricks[1] * (z / b))];
                size_t off = ((size_t)k * b * b * b + x % b + b * (y % b + b * (z % b))) * l.channels;
                bricks[((size_t)z * n + y) * n + x] = k < 0 ? l.background[0] : data[off];
            }
    image before = render(ctx, sc, 0, 16, 3);
    /* an older caller: its struct ends before `dense` */
    pbdr_grid_layout old = {.size = offsetof(pbdr_grid_layout, dense)};
    REQUIRE_OK(ctx, pbdr_param_grid_layout(ctx, h, &old));

    REQUIRE_OK(ctx, pbdr_param_grid_make_dense(ctx, h));
    REQUIRE_OK(ctx, pbdr_param_grid_layout(ctx, h, &l));
    CHECK(l.dense && l.brick_count == 27 && pbdr_param_size(h) == (size_t)n * n * n);
    data = pbdr_param_data(h);
    int differ = 0, nonzero = 0;
    for (int z = 0; z < n; z++)
        for (int y = 0; y < n; y++)
            for (int x = 0; x < n; x++) {
                float v = data[(((size_t)z * l.res[1] + y) * l.res[0] + x) * l.channels];
                differ += v != bricks[((size_t)z * n + y) * n + x];
                nonzero += v != 0.f;
            }
    CHECK_MSG(differ == 0 && nonzero > 0, "%d voxels differ between the layouts (%d nonzero)", differ, nonzero);
    image after = render(ctx, sc, 0, 16, 3);
    CHECK_MSG(image_rmse(&before, &after) == 0.0, "the dense grid renders differently: rmse %g",
              image_rmse(&before, &after));
    old.size = offsetof(pbdr_grid_layout, dense);
    CHECK(pbdr_param_grid_layout(ctx, h, &old) == PBDR_ERROR_UNSUPPORTED);
    CHECK(strstr(pbdr_last_error(ctx), "stored densely") != NULL);

    pbdr_param *q;
    pbdr_scene *other = load_corner_scene(ctx, 24, 16, &q);
    REQUIRE_OK(ctx, pbdr_param_enable_grad(ctx, q));
    CHECK(pbdr_param_grid_make_dense(ctx, q) == PBDR_ERROR_INVALID_ARGUMENT);
    pbdr_param *albedo = NULL;
    if (pbdr_scene_find_param(ctx, other, "cloud.albedo.value", &albedo) == PBDR_OK)
        CHECK(pbdr_param_grid_make_dense(ctx, albedo) == PBDR_ERROR_INVALID_ARGUMENT);
    image_free(&before);
    image_free(&after);
    free(bricks);
    pbdr_scene_release(other);
    pbdr_scene_release(sc);
    pbdr_context_release(ctx);
}

/* The coarse-to-fine step through pbdr.h alone: pbdr_param_grid_resample
 * keeps the image (a resampled smooth field), gives a dense grid whose
 * voxel offsets pbdr_param_grid_voxel_offset reports as the layout says,
 * resamples the moments of the optimiser passed along (it steps on), and an
 * optimiser over the parameter not passed refuses its next step instead of
 * overrunning its moments. */
TEST(optimize_public_grid_resample_and_voxel_offset)
{
    pbdr_context *ctx = test_context(0);
    pbdr_param *h;
    pbdr_scene *sc = load_corner_scene(ctx, 24, 16, &h);
    pbdr_grid_layout l = {.size = sizeof l};
    REQUIRE_OK(ctx, pbdr_param_grid_layout(ctx, h, &l));
    /* sparse: offsets follow the brick formula, empty bricks and outside give -1 */
    int empty = 0, wrong = 0;
    for (int z = 0; z < 20; z++)
        for (int y = 0; y < 20; y++)
            for (int x = 0; x < 20; x++) {
                int32_t k = l.brick_index[x / 8 + l.bricks[0] * (y / 8 + l.bricks[1] * (z / 8))];
                int64_t want = k < 0 ? -1 : (int64_t)k * 512 + x % 8 + 8 * (y % 8 + 8 * (z % 8));
                int64_t got = pbdr_param_grid_voxel_offset(h, l.origin[0] + x, l.origin[1] + y, l.origin[2] + z);
                wrong += got != want;
                empty += got < 0;
            }
    CHECK_MSG(wrong == 0 && empty > 0, "%d offsets wrong (%d empty)", wrong, empty);
    CHECK(pbdr_param_grid_voxel_offset(h, l.origin[0] - 1, l.origin[1], l.origin[2]) == -1);
    CHECK(pbdr_param_grid_voxel_offset(h, l.origin[0], l.origin[1] + 20, l.origin[2]) == -1);

    REQUIRE_OK(ctx, pbdr_param_enable_grad(ctx, h));
    pbdr_optimizer *passed = NULL, *left = NULL;
    REQUIRE_OK(ctx, pbdr_optimizer_create(ctx, &h, 1, NULL, &passed));
    REQUIRE_OK(ctx, pbdr_optimizer_create(ctx, &h, 1, NULL, &left));
    image before = render(ctx, sc, 0, 256, 5), other = render(ctx, sc, 0, 256, 6);
    const int res[3] = {40, 40, 40}, bad[3] = {40, 0, 40};
    CHECK(pbdr_param_grid_resample(ctx, sc, h, bad, passed) == PBDR_ERROR_INVALID_ARGUMENT);
    CHECK(pbdr_param_size(h) < 20 * 20 * 20); /* a refused resampling leaves the grid as it was */
    REQUIRE_OK(ctx, pbdr_param_grid_resample(ctx, sc, h, res, passed));
    REQUIRE_OK(ctx, pbdr_param_grid_layout(ctx, h, &l));
    CHECK(l.dense && l.res[0] == 40 && pbdr_param_size(h) == 40 * 40 * 40 && pbdr_param_grad(h) != NULL);
    CHECK(pbdr_param_grid_voxel_offset(h, l.origin[0] + 5, l.origin[1] + 7, l.origin[2] + 11) ==
          (11 * 40 + 7) * 40 + 5);
    image after = render(ctx, sc, 0, 256, 5);
    double same = image_rmse(&before, &after), noise = image_rmse(&before, &other);
    CHECK_MSG(same < noise, "resampling changed the image: rmse %.4g vs noise %.4g", same, noise);
    float *grad = pbdr_param_grad(h);
    for (size_t e = 0; e < pbdr_param_size(h); e++)
        grad[e] = 0.01f;
    REQUIRE_OK(ctx, pbdr_optimizer_step(ctx, passed));
    CHECK(pbdr_optimizer_step(ctx, left) == PBDR_ERROR_INVALID_ARGUMENT);
    CHECK(strstr(pbdr_last_error(ctx), "resampled without this optimiser") != NULL);
    /* Refined: the blob's bricks and their neighbours only, the image kept. */
    const int fine[3] = {64, 64, 64};
    size_t kept = 0;
    CHECK(pbdr_param_grid_resample_refined(ctx, sc, h, fine, 1.5f, passed, &kept) == PBDR_ERROR_INVALID_ARGUMENT);
    image coarse = render(ctx, sc, 0, 256, 5);
    REQUIRE_OK(ctx, pbdr_param_grid_resample_refined(ctx, sc, h, fine, 0.02f, passed, &kept));
    REQUIRE_OK(ctx, pbdr_param_grid_layout(ctx, h, &l));
    CHECK_MSG(!l.dense && kept > 0 && kept < 8 * 8 * 8 && pbdr_param_size(h) == kept * 512,
              "%zu of 512 bricks kept, %zu values", kept, pbdr_param_size(h));
    image refined = render(ctx, sc, 0, 256, 5);
    same = image_rmse(&coarse, &refined);
    CHECK_MSG(same < noise, "refining changed the image: rmse %.4g vs noise %.4g", same, noise);
    REQUIRE_OK(ctx, pbdr_optimizer_step(ctx, passed));
    image_free(&coarse);
    image_free(&refined);
    pbdr_optimizer_release(passed);
    pbdr_optimizer_release(left);
    image_free(&before);
    image_free(&after);
    image_free(&other);
    pbdr_scene_release(sc);
    pbdr_context_release(ctx);
}

/* A caller's buffer lent as the gradient (pbdr_param_set_grad_buffer)
 * receives exactly what pbdr's own buffer would (same seed), pbdr's own
 * buffer is left as it was meanwhile and is back after NULL; lending needs
 * the gradient enabled. */
TEST(optimize_public_grad_buffer_lent_by_the_caller)
{
    pbdr_context *ctx = test_context(0);
    pbdr_param *h;
    pbdr_scene *sc = load_corner_scene(ctx, 16, 8, &h);
    float spare[1];
    CHECK(pbdr_param_set_grad_buffer(ctx, h, spare) == PBDR_ERROR_INVALID_ARGUMENT);
    REQUIRE_OK(ctx, pbdr_param_enable_grad(ctx, h));
    size_t n = pbdr_param_size(h);
    pbdr_image *dl = NULL;
    REQUIRE_OK(ctx, pbdr_image_create(ctx, 16, 16, 3, &dl));
    float *d = pbdr_image_data(dl);
    for (int i = 0; i < 16 * 16 * 3; i++)
        d[i] = 0.01f;
    pbdr_adjoint_options ao;
    pbdr_adjoint_options_init(&ao);
    ao.spp = 4;
    ao.seed = 3;
    REQUIRE_OK(ctx, pbdr_adjoint(ctx, sc, &ao, dl, NULL));
    float *own = pbdr_param_grad(h), *first = malloc(n * sizeof *first), *lent = malloc(n * sizeof *lent);
    memcpy(first, own, n * sizeof *first);
    REQUIRE_OK(ctx, pbdr_param_set_grad_buffer(ctx, h, lent));
    CHECK(pbdr_param_grad(h) == lent);
    pbdr_scene_zero_grad(sc);
    REQUIRE_OK(ctx, pbdr_adjoint(ctx, sc, &ao, dl, NULL));
    REQUIRE_OK(ctx, pbdr_param_set_grad_buffer(ctx, h, NULL));
    CHECK(pbdr_param_grad(h) == own);
    double nonzero = 0;
    int differ = 0, touched = 0;
    for (size_t i = 0; i < n; i++) {
        differ += lent[i] != first[i];
        touched += own[i] != first[i];
        nonzero += fabs(first[i]);
    }
    CHECK_MSG(differ == 0 && touched == 0 && nonzero > 0, "%d lent values differ, %d of pbdr's own changed", differ,
              touched);
    free(first);
    free(lent);
    pbdr_image_release(dl);
    pbdr_scene_release(sc);
    pbdr_context_release(ctx);
}

/* ------------------------------------------------------------ upsampling */

TEST(optimize_upsample_keeps_image)
{
    pbdr_context *ctx = test_context(0);
    char vol[4096];
    snprintf(vol, sizeof vol, "%s/blobs16.vol", test_tmpdir());
    write_vol(ctx, vol, 16, blobs);
    pbdr_scene *sc = load_xml(ctx, cloud_xml("blobs16.vol", 1, 32, 64));
    param *p = find_param(sc, "cloud.sigma_t.data");
    grid *g = p->owner;
    REQUIRE_OK(ctx, param_enable_grad(ctx, p));
    adam opt;
    REQUIRE_OK(ctx, adam_init(ctx, &opt, &p, 1, NULL));
    for (size_t i = 0; i < p->size; i++)
        p->grad[i] = 0.001f * (float)(i % 7);
    REQUIRE_OK(ctx, adam_step(ctx, &opt));
    image before = render(ctx, sc, 0, 256, 5), other = render(ctx, sc, 0, 256, 6);
    uint64_t version = g->version;
    int res[3] = {32, 32, 32};
    REQUIRE_OK(ctx, optimize_upsample_grid(ctx, sc, p, res, &opt));
    /* The medium keeps its grid; the parameter follows the new voxels. */
    CHECK(sc->media[0]->sigma_t_grid == g && p->owner == g);
    CHECK(g->res[0] == 32 && g->res[1] == 32 && g->res[2] == 32);
    CHECK(p->shape[0] == 32 && g->dense && p->size == grid_stored_floats(g) && p->size == 32 * 32 * 32);
    CHECK(p->data == g->brick_data && p->grad && g->grad == p->grad && g->version > version);
    CHECK(opt.slots[0].p == p);
    REQUIRE_OK(ctx, adam_step(ctx, &opt)); /* the moments have the new size (valgrind/asan would see otherwise) */
    image after = render(ctx, sc, 0, 256, 5);
    double same = image_rmse(&before, &after), noise = image_rmse(&before, &other);
    double mb = image_mean(&before), ma = image_mean(&after);
    printf("    rmse after upsampling %.4g (same seed), between seeds %.4g; means %.5f -> %.5f\n", same, noise, mb, ma);
    CHECK_MSG(same < noise, "upsampling changed the image: rmse %.4g vs noise %.4g", same, noise);
    CHECK_MSG(fabs(ma - mb) < 0.01 * mb, "upsampling changed the mean from %.5f to %.5f", mb, ma);
    /* Density values along a line agree (trilinear of trilinear, smooth field). */
    for (int i = 0; i < 20; i++) {
        vec3 q = v3(0.1f + 0.04f * i, 0.47f, 0.5f);
        float a, b;
        grid_eval(g, q, &a);
        b = (float)blobs(q.x, q.y, q.z);
        CHECK_MSG(fabsf(a - b) < 0.12f * 4.5f, "density at x = %.2f is %.3f, the field %.3f", q.x, a, b);
    }
    image_free(&before);
    image_free(&after);
    image_free(&other);
    adam_free(&opt);
    pbdr_scene_release(sc);
    pbdr_context_release(ctx);
}

/* ---------------------------------------------------------- reconstruction */

TEST(optimize_reconstructs_small_cloud)
{
    if (test_sanitized())
        test_skip("statistical, minutes under ASan; its code paths run in the other tests (scripts/test)");
    pbdr_context *ctx = test_context(0);
    char path[4096];
    snprintf(path, sizeof path, "%s/truth.vol", test_tmpdir());
    write_vol(ctx, path, 16, blobs);
    snprintf(path, sizeof path, "%s/init.vol", test_tmpdir());
    write_vol(ctx, path, 8, constant_start);
    const int views = 6;
    pbdr_scene *ref = load_xml(ctx, cloud_xml("truth.vol", views, 40, 4));
    pbdr_scene *sc = load_xml(ctx, cloud_xml("init.vol", views, 40, 4));
    image targets[6];
    for (int v = 0; v < views; v++)
        targets[v] = render(ctx, ref, v, 64, optimize_seed(3, -1, v, 2));
    param *p = find_param(sc, "cloud.sigma_t.data");
    grid truth;
    snprintf(path, sizeof path, "%s/truth.vol", test_tmpdir());
    REQUIRE_OK(ctx, grid_load_vol(ctx, path, &truth, NULL, NULL));

    optimize_options o;
    optimize_options_init(&o);
    float lr = 0.1f; /* of the initial range 2: 0.2 per step */
    o.params = &p;
    o.param_count = 1;
    o.lr_rel = &lr;
    o.iterations = 48;
    o.spp = 16;
    o.seed = 3;
    optimize_upsample up[1] = {{16, 16}}; /* 8^3 -> 16^3 before iteration 16 */
    o.upsample = up;
    o.upsample_count = 1;
    optimizer opt;
    REQUIRE_OK(ctx, optimizer_init(ctx, &opt, sc, &o, targets));
    double rmse0 = optimize_grid_rmse(p->owner, &truth), loss0 = 0, loss = 0;
    for (long it = 0; it < o.iterations; it++) {
        REQUIRE_OK(ctx, optimizer_step(ctx, &opt, &loss));
        if (it == 0)
            loss0 = loss;
    }
    double rmse1 = optimize_grid_rmse(p->owner, &truth);
    printf("    density rmse %.4f -> %.4f (%.2fx), loss %.5f -> %.5f, grid %d^3\n", rmse0, rmse1, rmse0 / rmse1, loss0,
           loss, ((grid *)p->owner)->res[0]);
    CHECK(((grid *)p->owner)->res[0] == 16);
    CHECK_MSG(rmse1 * 3.0 <= rmse0, "the density rmse went from %.4f to %.4f only", rmse0, rmse1);
    CHECK(loss < 0.5 * loss0);
    optimizer_free(&opt);
    grid_free(&truth);
    for (int v = 0; v < views; v++)
        image_free(&targets[v]);
    pbdr_scene_release(sc);
    pbdr_scene_release(ref);
    pbdr_context_release(ctx);
}

/* The cloud demo's problem in small (demos/cloud/run: constant start, coarse
 * to fine, a batch of views) with the options it runs with: density RMSE
 * and the share of the fitted mass where the truth is empty (below 1 % of
 * its peak) must fall by stated factors. */
static void small_demo_fit(pbdr_context *ctx, adam_map map, float lr_rel, float sparsity, float carve, double *rmse,
                           double *empty, double *seconds, double *carved_mass, size_t *carved_core)
{
    char path[4096];
    snprintf(path, sizeof path, "%s/truth.vol", test_tmpdir());
    write_vol(ctx, path, 16, blobs);
    snprintf(path, sizeof path, "%s/init.vol", test_tmpdir());
    write_vol(ctx, path, 8, constant_start);
    const int views = 6, size = 32;
    pbdr_scene *ref = load_xml(ctx, cloud_xml("truth.vol", views, size, 4));
    pbdr_scene *sc = load_xml(ctx, cloud_xml("init.vol", views, size, 4));
    image targets[6];
    for (int v = 0; v < views; v++)
        targets[v] = render(ctx, ref, v, 32, optimize_seed(5, -1, v, 2));
    param *p = find_param(sc, "cloud.sigma_t.data");
    grid truth;
    snprintf(path, sizeof path, "%s/truth.vol", test_tmpdir());
    REQUIRE_OK(ctx, grid_load_vol(ctx, path, &truth, NULL, NULL));
    optimize_options o;
    optimize_options_init(&o);
    o.params = &p;
    o.param_count = 1;
    o.lr_rel = &lr_rel;
    o.iterations = test_sanitized() ? 4 : 36;
    o.spp = 8;
    o.batch = 3;
    o.seed = 5;
    o.map = map;
    o.sparsity = sparsity;
    o.carve = carve;
    optimize_upsample up[1] = {{o.iterations / 3, 16}};
    o.upsample = up;
    o.upsample_count = 1;
    optimizer opt;
    struct timespec t0, t1;
    rmse[0] = optimize_grid_rmse(p->owner, &truth);
    empty[0] = optimize_grid_empty_share(p->owner, &truth, 0.045f);
    clock_gettime(CLOCK_MONOTONIC, &t0);
    REQUIRE_OK(ctx, optimizer_init(ctx, &opt, sc, &o, targets));
    for (long it = 0; it < o.iterations; it++)
        REQUIRE_OK(ctx, optimizer_step(ctx, &opt, NULL));
    clock_gettime(CLOCK_MONOTONIC, &t1);
    /* the share of the truth's mass (at the final grid's voxels) that
     * carving holds at 0 */
    *carved_mass = 0;
    *carved_core = 0;
    if (opt.carve_masks) {
        const grid *g = p->owner;
        double all = 0, held = 0;
        for (int k = 0; k < g->res[2]; k++)
            for (int j = 0; j < g->res[1]; j++)
                for (int i = 0; i < g->res[0]; i++) {
                    int64_t off = grid_voxel_offset(g, i, j, k);
                    float t[3];
                    grid_eval(&truth, mat4_point(&g->index_to_world, v3((float)i, (float)j, (float)k)), t);
                    all += t[0];
                    int held_here = off >= 0 && opt.carve_masks[0][off];
                    held += held_here ? t[0] : 0.0;
                    *carved_core += held_here && t[0] > 0.5f * truth.max_value;
                }
        *carved_mass = all > 0 ? held / all : 0;
    }
    rmse[1] = optimize_grid_rmse(p->owner, &truth);
    empty[1] = optimize_grid_empty_share(p->owner, &truth, 0.045f);
    *seconds = (double)(t1.tv_sec - t0.tv_sec) + 1e-9 * (double)(t1.tv_nsec - t0.tv_nsec);
    optimizer_free(&opt);
    grid_free(&truth);
    for (int v = 0; v < views; v++)
        image_free(&targets[v]);
    pbdr_scene_release(sc);
    pbdr_scene_release(ref);
}

TEST(optimize_small_demo_recovers_empty_space)
{
    /* Measured (2 cores, 6 views of 32^2, 36 iterations): without a prior
     * the density RMSE falls 1.62x and the empty-space share grows from
     * 0.74 to 0.85 (the haze; an older commit); with sparsity 0.003 the
     * RMSE falls 4.0x and the share to 0.08, in 3 s (this one). */
    pbdr_context *ctx = test_context(0);
    double rmse[2], empty[2], s;
    double carved;
    size_t core;
    small_demo_fit(ctx, ADAM_MAP_LINEAR, 0.15f, 0.003f, 0.f, rmse, empty, &s, &carved, &core);
    printf("    density rmse %.4f -> %.4f (%.2fx), empty-space share %.4f -> %.4f, %.1f s\n", rmse[0], rmse[1],
           rmse[0] / rmse[1], empty[0], empty[1], s);
    CHECK(isfinite(rmse[1]) && isfinite(empty[1]));
    if (!test_sanitized()) {
        CHECK_MSG(rmse[1] * 3.0 <= rmse[0], "the density rmse fell from %.4f to %.4f only", rmse[0], rmse[1]);
        CHECK_MSG(empty[1] * 1.4 <= empty[0], "the empty-space share fell from %.4f to %.4f only", empty[0],
                  empty[1]);
    }
    pbdr_context_release(ctx);
}

/* The same with silhouette carving (carve.h) and no prior: the voxels that
 * background pixels' rays cross are held at 0, so the haze cannot form:
 * the share must end below 5 % and the density RMSE fall 4x from the
 * constant start; no voxel of the cloud's core (above half its peak) is
 * carved. What is carved of the truth's mass is its faint tails (below the
 * tolerance's effect on a pixel; measured on 2 cores: 5.3x, share 0.016,
 * 20 % of the mass in such tails, in 3 s). */
TEST(optimize_small_demo_carved)
{
    pbdr_context *ctx = test_context(0);
    double rmse[2], empty[2], s, carved;
    size_t core;
    small_demo_fit(ctx, ADAM_MAP_LINEAR, 0.15f, 0.f, 0.02f, rmse, empty, &s, &carved, &core);
    printf("    density rmse %.4f -> %.4f (%.2fx), empty-space share %.4f -> %.4f, %.1f s, carved %.1f %% of the "
           "truth's mass, %zu core voxels\n",
           rmse[0], rmse[1], rmse[0] / rmse[1], empty[0], empty[1], s, 100.0 * carved, core);
    CHECK(isfinite(rmse[1]) && isfinite(empty[1]));
    CHECK_MSG(core == 0, "%zu voxels above half the truth's peak were carved", core);
    if (!test_sanitized()) {
        CHECK_MSG(rmse[1] * 4.0 <= rmse[0], "the density rmse fell from %.4f to %.4f only", rmse[0], rmse[1]);
        CHECK_MSG(empty[1] <= 0.05, "the empty-space share is %.4f (start %.4f)", empty[1], empty[0]);
    }
    pbdr_context_release(ctx);
}

/* ----------------------------------------------------------- kill, resume */

static int run_command(char *const argv[], const char *log)
{
    pid_t pid = fork();
    if (pid == 0) {
        FILE *f = freopen(log, "w", stdout);
        (void)f;
        dup2(STDOUT_FILENO, STDERR_FILENO);
        execv(argv[0], argv);
        _exit(127);
    }
    int status = 0;
    waitpid(pid, &status, 0);
    return WIFEXITED(status) ? WEXITSTATUS(status) : -1;
}

static char *read_text(const char *path)
{
    char *text = NULL;
    size_t size;
    if (file_read_all(NULL, path, 1 << 26, &text, &size) != PBDR_OK)
        return NULL;
    return text;
}

/* Complete progress.csv rows (after the header), or -1 if a line is cut. */
static int progress_rows(const char *path, int columns)
{
    char *text = read_text(path);
    if (!text)
        return 0;
    int rows = -1;
    for (char *line = text, *nl; *line; line = nl + 1) {
        nl = strchr(line, '\n');
        if (!nl) {
            rows = -1000000; /* a line without its end: truncated */
            break;
        }
        int fields = 1;
        for (char *c = line; c < nl; c++)
            fields += *c == ',';
        if (fields != columns) {
            rows = -1000000;
            break;
        }
        rows++;
    }
    free(text);
    return rows < 0 ? -1 : rows;
}

TEST(optimize_resume_after_kill_is_identical)
{
    char pbdr[4096], log[4096];
    snprintf(pbdr, sizeof pbdr, "%s/cli/pbdr", PBDR_BUILD_DIR);
    snprintf(log, sizeof log, "%s/help.txt", test_tmpdir());
    char *help_argv[] = {pbdr, "optimize", "--help", NULL};
    run_command(help_argv, log);
    char *text = read_text(log);
    int dispatched = text && !strstr(text, "unknown command");
    free(text);
    if (!dispatched)
        test_skip("build/cli/pbdr has no 'optimize' command yet (cli/pbdr.c must call cli_optimize)");

    pbdr_context *ctx = test_context(1);
    char path[4096];
    snprintf(path, sizeof path, "%s/truth.vol", test_tmpdir());
    write_vol(ctx, path, 16, blobs);
    snprintf(path, sizeof path, "%s/init.vol", test_tmpdir());
    write_vol(ctx, path, 8, constant_start);
    char scene[4096], reference[4096], truth[4096], out_a[4096], out_b[4096];
    snprintf(scene, sizeof scene, "%s/scene.xml", test_tmpdir());
    snprintf(reference, sizeof reference, "%s/reference.xml", test_tmpdir());
    snprintf(truth, sizeof truth, "cloud.sigma_t.data=%s/truth.vol", test_tmpdir());
    snprintf(out_a, sizeof out_a, "%s/a", test_tmpdir());
    snprintf(out_b, sizeof out_b, "%s/b", test_tmpdir());
    FILE *f = fopen(scene, "w");
    fputs(cloud_xml("init.vol", 2, 40, 4), f);
    fclose(f);
    f = fopen(reference, "w");
    fputs(cloud_xml("truth.vol", 2, 40, 4), f);
    fclose(f);
    const long iters = 40, every = 5;
    char *argv_run[] = {pbdr, "optimize", scene, "--target-scene", reference, "--target-spp", "16", "--param",
                        "cloud.sigma_t.data", "--iters", "40", "--spp", "4", "--lr", "0.2", "--upsample", "12:16",
                        "--checkpoint-every", "5", "--threads", "1", "--seed", "7", "--truth", truth, "--quiet",
                        "-o", out_a, NULL, NULL};
    size_t last = sizeof argv_run / sizeof argv_run[0] - 2;
    snprintf(log, sizeof log, "%s/a.log", test_tmpdir());
    CHECK_MSG(run_command(argv_run, log) == 0, "the uninterrupted run failed (see %s)", log);

    /* The same run, killed between two checkpoints. */
    argv_run[last - 1] = out_b;
    pid_t pid = fork();
    if (pid == 0) {
        FILE *o = freopen("/dev/null", "w", stdout);
        (void)o;
        execv(pbdr, argv_run);
        _exit(127);
    }
    char csv[4096];
    snprintf(csv, sizeof csv, "%s/progress.csv", out_b);
    int rows = 0, killed_at = -1;
    for (int wait_ms = 0; wait_ms < 60000; wait_ms++) {
        rows = progress_rows(csv, 4);
        if (rows >= 2 * every + 2) {
            kill(pid, SIGKILL);
            killed_at = rows;
            break;
        }
        int status;
        if (waitpid(pid, &status, WNOHANG) == pid) {
            pid = -1;
            break;
        }
        usleep(1000);
    }
    if (pid > 0)
        waitpid(pid, NULL, 0);
    CHECK_MSG(killed_at > 0 && killed_at < iters, "the run was not killed midway (%d rows)", rows);

    /* Nothing in OUTDIR is cut short: each file parses and is complete. */
    DIR *d = opendir(out_b);
    CHECK(d != NULL);
    struct dirent *e;
    int files = 0;
    long saved_iteration = -1;
    while (d && (e = readdir(d))) {
        if (e->d_name[0] == '.')
            continue;
        char file[8192];
        snprintf(file, sizeof file, "%s/%s", out_b, e->d_name);
        files++;
        if (strstr(e->d_name, ".tmp.")) {
            printf("    a temporary file was left by the kill: %s (removed on resume)\n", e->d_name);
        } else if (strncmp(e->d_name, "target_", 7) == 0) {
            image img;
            pbdr_status st = image_read(ctx, file, &img);
            CHECK_MSG(st == PBDR_OK && img.width == 40 && img.height == 40, "%s does not read back", file);
            if (st == PBDR_OK)
                image_free(&img);
        } else if (strcmp(e->d_name, "progress.csv") == 0) {
            CHECK_MSG(progress_rows(file, 4) >= 2 * every, "%s is cut or malformed", file);
        } else if (strcmp(e->d_name, "checkpoint.bin") == 0 || strcmp(e->d_name, "checkpoint.prev.bin") == 0) {
            size_t n;
            long it = -1;
            unsigned char *bytes = checkpoint_state(file, &n, &it);
            if (strcmp(e->d_name, "checkpoint.bin") == 0)
                saved_iteration = it;
            CHECK_MSG(bytes != NULL, "%s is truncated", file);
            free(bytes);
        } else {
            CHECK_MSG(0, "unexpected file %s in a killed run's folder", file);
        }
    }
    if (d)
        closedir(d);
    CHECK(files >= 4);
    CHECK_MSG(saved_iteration >= 2 * every && saved_iteration < iters && saved_iteration % every == 0,
              "the checkpoint is at iteration %ld", saved_iteration);
    printf("    killed after %d iterations; the checkpoint holds %ld\n", killed_at, saved_iteration);

    argv_run[last] = "--resume";
    snprintf(log, sizeof log, "%s/b.log", test_tmpdir());
    CHECK_MSG(run_command(argv_run, log) == 0, "the resumed run failed (see %s)", log);

    /* Parameters, Adam's state, iteration and seed: bitwise identical. */
    char ca[8192], cb[8192];
    snprintf(ca, sizeof ca, "%s/checkpoint.bin", out_a);
    snprintf(cb, sizeof cb, "%s/checkpoint.bin", out_b);
    size_t na = 0, nb = 0;
    long ia = -1, ib = -1;
    unsigned char *sa = checkpoint_state(ca, &na, &ia), *sb = checkpoint_state(cb, &nb, &ib);
    CHECK(sa && sb);
    CHECK(ia == iters && ib == iters);
    CHECK_MSG(sa && sb && na == nb && memcmp(sa, sb, na) == 0,
              "the resumed run's parameters or optimiser state differ from the uninterrupted run's");
    free(sa);
    free(sb);
    /* The final density grids agree voxel for voxel, and so do the losses. */
    char va[8192], vb[8192];
    snprintf(va, sizeof va, "%s/cloud.sigma_t.data.vdb", out_a);
    snprintf(vb, sizeof vb, "%s/cloud.sigma_t.data.vdb", out_b);
    grid ga, gb;
    REQUIRE_OK(ctx, grid_load_vdb(ctx, va, NULL, &ga));
    REQUIRE_OK(ctx, grid_load_vdb(ctx, vb, NULL, &gb));
    CHECK(ga.res[0] == 16 && gb.res[0] == 16 && ga.brick_count == gb.brick_count);
    CHECK(memcmp(ga.brick_data, gb.brick_data, grid_stored_floats(&ga) * sizeof(float)) == 0);
    grid_free(&ga);
    grid_free(&gb);
    snprintf(ca, sizeof ca, "%s/progress.csv", out_a);
    snprintf(cb, sizeof cb, "%s/progress.csv", out_b);
    CHECK(progress_rows(ca, 4) == iters && progress_rows(cb, 4) == iters);
    char *pa = read_text(ca), *pb = read_text(cb);
    CHECK(pa && pb);
    for (char *x = pa, *y = pb; x && y && *x && *y;) {
        /* iteration,loss,seconds,rmse: all but seconds must match. */
        char *xs = strchr(strchr(x, ',') + 1, ','), *ys = strchr(strchr(y, ',') + 1, ',');
        char *xr = xs ? strchr(xs + 1, ',') : NULL, *yr = ys ? strchr(ys + 1, ',') : NULL;
        char *xn = strchr(x, '\n'), *yn = strchr(y, '\n');
        if (!xs || !ys || !xr || !yr || !xn || !yn)
            break;
        CHECK_MSG(xs - x == ys - y && memcmp(x, y, (size_t)(xs - x)) == 0, "loss rows differ: %.40s vs %.40s", x, y);
        CHECK(xn - xr == yn - yr && memcmp(xr, yr, (size_t)(xn - xr)) == 0);
        x = xn + 1;
        y = yn + 1;
    }
    free(pa);
    free(pb);
    struct stat st;
    snprintf(ca, sizeof ca, "%s/contact.png", out_b);
    CHECK(stat(ca, &st) == 0 && st.st_size > 0);
    pbdr_context_release(ctx);
}

/* ------------------------------------------------------------------ MPI */

/* The small cloud fit (4 views of 32x32, 4 spp, 8^3 -> 16^3 voxels, 10
 * iterations) by one plain process, by `mpirun -n 1` and by `mpirun -n 3`,
 * whose shares split views 1 and 2 by samples. One process under mpirun is
 * the plain run bitwise. Three processes compute the same estimator, so they
 * differ only by the order of float additions: here by about 1e-6. Any
 * change of the estimator (another seed, a sample dropped or counted twice)
 * moves nearly every voxel by more than 1e-2 (RMS 0.2-0.3: Adam turns the
 * noise into steps of the learning rate). The bounds leave room for the
 * rare delta-tracking decision that rounding flips, which a run with two
 * threads instead of one meets as well: it moves a few percent of the voxels
 * by up to 1e-2 (RMS about 1e-4). */
TEST(optimize_mpi_matches_one_process)
{
    const char *why = mpi_unavailable();
    if (why)
        test_skip(why);
    pbdr_context *ctx = test_context(1);
    write_vol(ctx, test_path("truth.vol"), 16, blobs);
    write_vol(ctx, test_path("init.vol"), 8, constant_start);
    char pbdr[4096], scene[4096], reference[4096], out[3][4096], log[3][4096];
    snprintf(pbdr, sizeof pbdr, "%s/cli/pbdr", PBDR_BUILD_DIR);
    snprintf(scene, sizeof scene, "%s", test_path("scene.xml"));
    snprintf(reference, sizeof reference, "%s", test_path("reference.xml"));
    FILE *f = fopen(scene, "w");
    fputs(cloud_xml("init.vol", 4, 32, 4), f);
    fclose(f);
    f = fopen(reference, "w");
    fputs(cloud_xml("truth.vol", 4, 32, 4), f);
    fclose(f);
    static const char *const names[3] = {"plain", "n1", "n3"};
    for (int r = 0; r < 3; r++) {
        snprintf(out[r], sizeof out[r], "%s", test_path(names[r]));
        snprintf(log[r], sizeof log[r], "%s.log", out[r]);
        const char *args[] = {"-n", r == 2 ? "3" : "1", pbdr, "optimize", scene, "--target-scene", reference,
                              "--target-spp", "16", "--param", "cloud.sigma_t.data", "--iters", "10", "--spp", "4",
                              "--lr", "0.05", "--upsample", "4:16", "--threads", "1", "--seed", "11", "--quiet", "-o",
                              out[r], NULL};
        int rc = r == 0 ? run_command((char *const *)(args + 2), log[r]) : mpi_run(args, log[r], 240);
        REQUIRE_OK(ctx, rc == 0 ? PBDR_OK : pbdr_fail(ctx, PBDR_ERROR_INTERNAL, "the %s run exited with %d%s (see %s)",
                                                      names[r], rc, rc == -2 ? ", timed out" : "", log[r]));
    }
    char path[2][8192];
    /* mpirun -n 1: the plain run, bitwise (parameters, Adam's moments). */
    size_t na = 0, nb = 0;
    long ia = -1, ib = -1;
    snprintf(path[0], sizeof path[0], "%s/checkpoint.bin", out[0]);
    snprintf(path[1], sizeof path[1], "%s/checkpoint.bin", out[1]);
    unsigned char *sa = checkpoint_state(path[0], &na, &ia), *sb = checkpoint_state(path[1], &nb, &ib);
    CHECK(sa && sb && ia == 10 && ib == 10);
    CHECK_MSG(sa && sb && na == nb && memcmp(sa, sb, na) == 0, "mpirun -n 1 changed the result of the plain run");
    free(sa);
    free(sb);
    /* The targets, rendered by different ranks, are the same images. */
    for (int v = 0; v < 4; v++) {
        image t[2];
        for (int k = 0; k < 2; k++) {
            snprintf(path[k], sizeof path[k], "%s/target_%d.exr", out[2 * k], v);
            REQUIRE_OK(ctx, image_read(ctx, path[k], &t[k]));
        }
        CHECK_MSG(t[0].width == t[1].width && t[0].channels == t[1].channels &&
                      memcmp(t[0].data, t[1].data, (size_t)t[0].width * t[0].height * t[0].channels * 4) == 0,
                  "target %d differs between 1 and 3 processes", v);
        image_free(&t[0]);
        image_free(&t[1]);
    }
    /* Three processes: the final grids agree voxel by voxel up to rounding. */
    grid g[2];
    for (int k = 0; k < 2; k++) {
        snprintf(path[k], sizeof path[k], "%s/cloud.sigma_t.data.vdb", out[2 * k]);
        REQUIRE_OK(ctx, grid_load_vdb(ctx, path[k], NULL, &g[k]));
    }
    CHECK(g[0].res[0] == 16 && g[1].res[0] == 16);
    double worst = 0, moved = 0, sq = 0;
    size_t off = 0, voxels = 0;
    for (int z = 0; z < 16; z++)
        for (int y = 0; y < 16; y++)
            for (int x = 0; x < 16; x++) {
                float a[3], b[3];
                grid_voxel(&g[0], g[0].origin[0] + x, g[0].origin[1] + y, g[0].origin[2] + z, a);
                grid_voxel(&g[1], g[1].origin[0] + x, g[1].origin[1] + y, g[1].origin[2] + z, b);
                double d = fabs((double)a[0] - b[0]);
                worst = fmax(worst, d);
                sq += d * d;
                /* How far the fit moved the voxel from its start (2). */
                moved += fabs(a[0] - 2.0);
                off += d > 1e-4 * fmax(1.0, fabs(a[0]));
                voxels++;
            }
    double rms = sqrt(sq / (double)voxels);
    printf("    1 vs 3 processes: max |difference| %.3g, RMS %.3g over %zu voxels (%zu above 1e-4); mean move %.3g\n",
           worst, rms, voxels, off, moved / (double)voxels);
    CHECK(moved / (double)voxels > 0.05); /* the fit did something to compare */
    CHECK_MSG(off * 10 <= voxels && rms <= 2e-3,
              "1 and 3 processes differ by RMS %.3g, %zu of %zu voxels by more than 1e-4: not rounding", rms, off,
              voxels);
    grid_free(&g[0]);
    grid_free(&g[1]);
    /* And so do the losses of every iteration. */
    snprintf(path[0], sizeof path[0], "%s/progress.csv", out[0]);
    snprintf(path[1], sizeof path[1], "%s/progress.csv", out[2]);
    char *pa = read_text(path[0]), *pb = read_text(path[1]);
    CHECK(pa && pb);
    int rows = 0;
    for (char *x = pa, *y = pb; x && y;) {
        x = strchr(x, '\n');
        y = strchr(y, '\n');
        if (!x || !y || !x[1] || !y[1])
            break;
        x++, y++;
        double la = 0, lb = 0;
        long ra = -1, rb = -1;
        if (sscanf(x, "%ld,%lf", &ra, &la) != 2 || sscanf(y, "%ld,%lf", &rb, &lb) != 2)
            break;
        /* Before the first step the views' losses differ only by the order of their sum. */
        CHECK_MSG(ra == rb && fabs(la - lb) <= (ra == 0 ? 1e-6 : 1e-4) * fabs(la),
                  "iteration %ld: loss %.9g with 1 process, %.9g with 3", ra, la, lb);
        rows++;
    }
    CHECK(rows == 10);
    free(pa);
    free(pb);
    pbdr_context_release(ctx);
}

/* A process that fails (here rank 1 cannot read its scene; then rank 0
 * cannot create OUTDIR) ends the run on every process: exit status 1, its
 * message printed once by rank 0 with its rank, no output written, no hang. */
TEST(optimize_mpi_failing_rank_stops_all)
{
    const char *why = mpi_unavailable();
    if (why)
        test_skip(why);
    pbdr_context *ctx = test_context(1);
    write_vol(ctx, test_path("init.vol"), 8, constant_start);
    char pbdr[4096], scene[4096], missing[4096], out[4096], file[4096];
    snprintf(pbdr, sizeof pbdr, "%s/cli/pbdr", PBDR_BUILD_DIR);
    snprintf(scene, sizeof scene, "%s", test_path("scene.xml"));
    snprintf(missing, sizeof missing, "%s", test_path("no-such-scene.xml"));
    snprintf(out, sizeof out, "%s", test_path("out"));
    snprintf(file, sizeof file, "%s", test_path("a-file"));
    FILE *f = fopen(scene, "w");
    fputs(cloud_xml("init.vol", 2, 16, 4), f);
    fclose(f);
    f = fopen(file, "w");
    fclose(f);
#define OPT_ARGS(sc, o) pbdr, "optimize", sc, "--target-scene", scene, "--param", "cloud.sigma_t.data", "--iters", \
                        "3", "--threads", "1", "-o", o
    const char *args_load[] = {"-n", "1", OPT_ARGS(scene, out), ":", "-n", "1", OPT_ARGS(missing, out), NULL};
    const char *args_out[] = {"-n", "2", OPT_ARGS(scene, file), NULL};
#undef OPT_ARGS
    const char *const *cases[2] = {args_load, args_out};
    const char *expect[2] = {"rank 1: ", "rank 0: "}, *names[2] = {missing, file};
    for (int c = 0; c < 2; c++) {
        const char *log = test_path(c ? "out.log" : "load.log");
        int rc = mpi_run(cases[c], log, 120);
        char *text = read_text(log);
        CHECK_MSG(rc != -2, "case %d: the processes hung (killed after 120 s)", c);
        CHECK_MSG(rc == 1, "case %d: exit status %d, not 1", c, rc);
        char want[8192];
        snprintf(want, sizeof want, "pbdr: error: %s%s", expect[c], names[c]);
        const char *hit = text ? strstr(text, want) : NULL;
        CHECK_MSG(hit && !strstr(hit + 1, "pbdr: error:"), "case %d: expected one '%s...' in:\n%s", c, want,
                  text ? text : "(no output)");
        free(text);
    }
    struct stat st;
    CHECK_MSG(stat(out, &st) != 0, "rank 0 went on to create %s although rank 1 failed", out);
    pbdr_context_release(ctx);
}

/* `pbdr optimize` on a mesh's vertex positions: an emissive quad fitted to a
 * target where it sits 0.3 further right. The final positions come back as
 * a PLY with the mesh's faces, the quad has moved most of the way, and the
 * loss fell. */
TEST(optimize_cli_vertex_positions_ply)
{
    static const char *quad =
        "<scene version='3.0.0'>"
        "<sensor type='perspective'><float name='fov' value='40'/>"
        " <transform name='to_world'><lookat origin='0,0,-4' target='0,0,0' up='0,1,0'/></transform>"
        " <film type='hdrfilm'><integer name='width' value='32'/><integer name='height' value='24'/>"
        "  <rfilter type='box'/></film></sensor>"
        "<emitter type='constant'><rgb name='radiance' value='0.2'/></emitter>"
        "<shape type='rectangle' id='quad'>"
        " <transform name='to_world'><scale value='0.6,0.45,1'/><rotate y='1' angle='180'/><translate x='%s'/></transform>"
        " <emitter type='area'><rgb name='radiance' value='1.5,1.0,0.6'/></emitter></shape>"
        "</scene>";
    char xml[4096];
    snprintf(xml, sizeof xml, quad, "0");
    test_write_bytes(test_path("quad.xml"), xml, strlen(xml));
    snprintf(xml, sizeof xml, quad, "0.3");
    test_write_bytes(test_path("target.xml"), xml, strlen(xml));
    char pbdr[4096], out[4096], log[4096];
    snprintf(pbdr, sizeof pbdr, "%s/cli/pbdr", PBDR_BUILD_DIR);
    snprintf(out, sizeof out, "%s", test_path("fit"));
    snprintf(log, sizeof log, "%s", test_path("fit.log"));
    char *argv[] = {pbdr, "optimize", (char *)test_path("quad.xml"), "--target-scene", (char *)test_path("target.xml"),
                    "--param", "quad.vertex_positions", "--iters", "40", "--spp", "8", "--lr", "0.01",
                    "--quiet", "-o", out, NULL};
    int rc = run_command(argv, log);
    char *text = read_text(log);
    CHECK_MSG(rc == 0, "pbdr optimize exited %d: %s", rc, text ? text : "");
    free(text);
    pbdr_context *ctx = test_context(0);
    mesh_data md;
    char ply[4096];
    snprintf(ply, sizeof ply, "%s/quad.vertex_positions.ply", out);
    REQUIRE_OK(ctx, mesh_load_ply(ctx, ply, &md));
    CHECK(md.vertex_count == 4 && md.face_count == 2);
    double mean_x = 0;
    for (size_t i = 0; i < md.vertex_count; i++)
        mean_x += md.positions[3 * i] / (double)md.vertex_count;
    printf("    the quad's centre moved to x = %.3f (target 0.3)\n", mean_x);
    CHECK_MSG(mean_x > 0.2 && mean_x < 0.4, "the quad's centre is at x = %g, the target's at 0.3", mean_x);
    mesh_data_free(&md);
    pbdr_context_release(ctx);
}

/* --lr-decay: 1 until the last upsampling or the last quarter of the run,
 * whichever is later, then a half cosine down to the factor at the last
 * iteration; a factor outside (0, 1] is refused. */
TEST(optimize_lr_decay_schedule)
{
    optimize_options o;
    optimize_options_init(&o);
    CHECK(optimize_lr_factor(&o, 50) == 1.f); /* the default: constant */
    o.iterations = 101;
    o.lr_decay = 0.1f;
    optimize_upsample up[2] = {{80, 32}, {20, 16}};
    o.upsample = up;
    o.upsample_count = 2;
    CHECK(optimize_lr_factor(&o, 0) == 1.f);
    CHECK(optimize_lr_factor(&o, 80) == 1.f);
    CHECK_NEAR(optimize_lr_factor(&o, 90), 0.55, 1e-6); /* halfway from 80 to 100 */
    CHECK_NEAR(optimize_lr_factor(&o, 100), 0.1, 1e-6);
    for (long it = 81; it <= 100; it++)
        CHECK(optimize_lr_factor(&o, it) < optimize_lr_factor(&o, it - 1));
    up[0].iteration = 60; /* before the last quarter: from iteration 75 */
    CHECK(optimize_lr_factor(&o, 75) == 1.f);
    CHECK_NEAR(optimize_lr_factor(&o, 100), 0.1, 1e-6);
    o.upsample_count = 0; /* without a schedule, the last quarter too */
    CHECK(optimize_lr_factor(&o, 75) == 1.f);
    CHECK_NEAR(optimize_lr_factor(&o, 100), 0.1, 1e-6);
    CHECK(optimize_lr_factor(&o, 90) < 0.5f && optimize_lr_factor(&o, 80) > 0.5f);

    pbdr_context *ctx = test_context(1);
    write_vol(ctx, test_path("init.vol"), 8, constant_start);
    pbdr_scene *sc = load_xml(ctx, cloud_xml("init.vol", 1, 8, 2));
    param *p = find_param(sc, "cloud.sigma_t.data");
    REQUIRE_OK(ctx, param_enable_grad(ctx, p));
    o.params = &p;
    o.param_count = 1;
    image t = render(ctx, sc, 0, 1, 1);
    for (int k = 0; k < 2; k++) {
        o.lr_decay = k ? 1.5f : 0.f;
        optimizer opt;
        CHECK(optimizer_init(ctx, &opt, sc, &o, &t) == PBDR_ERROR_INVALID_ARGUMENT);
        CHECK(strstr(pbdr_last_error(ctx), "decay") != NULL);
    }
    image_free(&t);
    pbdr_scene_release(sc);
    pbdr_context_release(ctx);
}

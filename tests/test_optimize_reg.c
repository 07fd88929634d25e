/* The optimiser's density parameterisations and grid regularisers
 * (adjoint/adam.h maps, media/grid_reg.h): the gradient in theta is the
 * chain rule of the rendered gradient in sigma (against finite differences
 * of the render in theta), Adam steps theta, upsampling keeps theta and
 * sigma one state, and every regulariser's gradient matches finite
 * differences of its value and its value matches closed forms. */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "adjoint/adam.h"
#include "adjoint/optimize.h"
#include "core/params.h"
#include "core/rng.h"
#include "grad_util.h"
#include "media/grid.h"
#include "media/grid_reg.h"
#include "media/grid_resample.h"
#include "pbdr.h"
#include "test.h"
#include "transport/scene.h"

/* ------------------------------------------- the chain rule, rendered */

/* Densities from 0 (floored by the maps) to 6: empty voxels next to dense ones. */
static double fringe(int x, int y, int z) { return ((x + 2 * y + 3 * z) % 4 == 0) ? 0.0 : 1.0 + 1.6 * ((x + y) % 4); }

static const char *map_scene_xml(void)
{
    return "<scene version='3.0.0'>"
           "<integrator type='volpath'><integer name='max_depth' value='3'/></integrator>"
           "<sensor type='perspective'><float name='fov' value='30'/>"
           "<transform name='to_world'><lookat origin='0.5,0.7,3.2' target='0.5,0.5,0.5' up='0,1,0'/></transform>"
           "<film type='hdrfilm'><integer name='width' value='12'/><integer name='height' value='12'/>"
           "<rfilter type='box'/></film></sensor>"
           "<emitter type='constant'><rgb name='radiance' value='0.5, 0.6, 0.8'/></emitter>"
           "<emitter type='directional'><vector name='direction' value='-0.4,-1,-0.2'/>"
           "<rgb name='irradiance' value='3'/></emitter>"
           "<shape type='cube'><transform name='to_world'><scale value='0.5'/><translate x='0.5' y='0.5' z='0.5'/>"
           "</transform><bsdf type='null'/>"
           "<medium type='heterogeneous' name='interior' id='smoke'>"
           "<volume type='gridvolume' name='sigma_t'><string name='filename' value='fringe.vol'/></volume>"
           "<float name='albedo' value='0.7'/><integer name='majorant_resolution_factor' value='2'/>"
           "</medium></shape></scene>";
}

/* Central differences of sum_p w_p I_p in theta: every voxel's theta moves
 * by +-h together, sigma = map(theta), common random numbers. */
static grad_estimate fd_in_theta(pbdr_context *ctx, pbdr_scene *sc, param *p, adam_map map, const float *theta,
                                 float h, const image *w, int spp, int seeds, uint64_t seed0)
{
    grad_estimate g = {0};
    double s = 0, s2 = 0;
    float *saved = malloc(p->size * sizeof *saved);
    memcpy(saved, p->data, p->size * sizeof *saved);
    for (int k = 0; k < seeds; k++) {
        double side[2];
        for (int sgn = 0; sgn < 2; sgn++) {
            for (size_t i = 0; i < p->size; i++)
                p->data[i] = adam_map_value(map, theta[i] + (sgn ? -h : h));
            REQUIRE_OK(ctx, param_changed(ctx, p));
            image img = grad_render(ctx, sc, spp, seed0 + (uint64_t)k);
            side[sgn] = image_dot(w, &img);
            image_free(&img);
        }
        double v = (side[0] - side[1]) / (2.0 * h);
        s += v;
        s2 += v * v;
    }
    memcpy(p->data, saved, p->size * sizeof *saved);
    REQUIRE_OK(ctx, param_changed(ctx, p));
    free(saved);
    g.mean = s / seeds;
    g.sem = seeds > 1 ? sqrt(fmax(0.0, (s2 / seeds - g.mean * g.mean) / (seeds - 1))) : INFINITY;
    return g;
}

/* d/ds of the image (weighted by w) as every theta moves by s, two ways: the
 * adjoint's d/d sigma times adam_map_derivative (what adam_step applies) and
 * finite differences in theta. The derivatives in theta differ from voxel to
 * voxel by orders of magnitude (the floored voxels' barely count), so the
 * sum checks the weights, not just a common scale. */
static void check_map(pbdr_context *ctx, adam_map map, const char *name)
{
    pbdr_scene *sc = grad_load_scene(ctx, map_scene_xml());
    param *p = grad_param(sc, "smoke.sigma_t.data");
    medium *m = sc->media[0];
    m->majorant_factor = 1.5f; /* room for the steps (frozen below) */
    m->version++;
    image w = grad_mean_weighting(ctx, sc, 1, 1, 1);
    /* theta as adam_set_map takes it: the floor 1e-4 of the range (here 5.8). */
    REQUIRE_OK(ctx, param_enable_grad(ctx, p));
    adam opt;
    REQUIRE_OK(ctx, adam_init(ctx, &opt, &p, 1, NULL));
    REQUIRE_OK(ctx, adam_set_map(ctx, &opt, 0, map, 0.f));
    CHECK_NEAR(opt.slots[0].floor, ADAM_MAP_FLOOR_REL * 5.8f, 1e-6);
    size_t floored = 0;
    for (size_t i = 0; i < p->size; i++)
        floored += p->data[i] < 1e-3f;
    CHECK_MSG(floored > 5 && p->data[0] >= opt.slots[0].floor * 0.999f, "%zu voxels at the floor", floored);
    REQUIRE_OK(ctx, scene_prepare(ctx, sc));
    m->majorants_frozen = 1;
    float *chain = malloc(p->size * sizeof *chain);
    size_t *all = malloc(p->size * sizeof *all);
    for (size_t i = 0; i < p->size; i++) {
        chain[i] = adam_map_derivative(map, opt.slots[0].theta[i]);
        all[i] = i;
    }
    grad_entries e = {all, p->size};
    adjoint_options ao = {.sensor = 0, .spp = 32, .method = PBDR_GRAD_PRB, .density = PBDR_DENSITY_POISSON};
    int seeds = test_sanitized() ? 6 : 12;
    grad_estimate adj = grad_adjoint_along(ctx, sc, p, e, chain, &w, ao, seeds, 7000);
    /* Steps of about 10 % of the dense voxels' densities: 0.1 nats, 0.3 of softplus (linear there). */
    float h = map == ADAM_MAP_LOG ? 0.1f : 0.3f;
    grad_estimate fd = fd_in_theta(ctx, sc, p, map, opt.slots[0].theta, h, &w, 160, seeds, 100);
    char what[96];
    snprintf(what, sizeof what, "every voxel's theta, sigma = %s(theta)", name);
    grad_check(what, "prb x dsigma/dtheta", adj, "fd in theta", fd, 0.03, 0.10);
    free(chain);
    free(all);
    adam_free(&opt);
    image_free(&w);
    pbdr_scene_release(sc);
}

TEST(optimize_map_gradient_is_the_chain_rule)
{
    pbdr_context *ctx = test_context(0);
    grad_write_vol(ctx, "fringe.vol", 6, fringe);
    check_map(ctx, ADAM_MAP_LOG, "exp");
    check_map(ctx, ADAM_MAP_SOFTPLUS, "softplus");
    pbdr_context_release(ctx);
}

/* -------------------------------------------------- Adam in theta */

TEST(optimize_map_adam_steps_theta)
{
    pbdr_context *ctx = test_context(1);
    for (int map = ADAM_MAP_LOG; map <= ADAM_MAP_SOFTPLUS; map++) {
        float data[4] = {0.f, 0.5f, 3.f, 40.f}, grad[4];
        uint64_t version = 0;
        param p = {.name = "d", .kind = PBDR_PARAM_GRID, .data = data, .size = 4, .grad = grad,
                   .version = &version, .lo = 0.f, .hi = INFINITY};
        param *list[1] = {&p};
        float lr_rel = 0.1f;
        adam opt;
        REQUIRE_OK(ctx, adam_init(ctx, &opt, list, 1, &lr_rel));
        REQUIRE_OK(ctx, adam_set_map(ctx, &opt, 0, (adam_map)map, lr_rel));
        /* The range is the largest value, 40: floor 0.004; log steps 0.1 nats, softplus 4. */
        const float floor_ = 40.f * ADAM_MAP_FLOOR_REL, lr = map == ADAM_MAP_LOG ? 0.1f : 4.f;
        CHECK_NEAR(data[0], floor_, 1e-7);
        CHECK_NEAR(opt.slots[0].lr, lr, 1e-6);
        double theta[4], x0[4] = {floor_, 0.5, 3, 40};
        for (int k = 0; k < 4; k++) {
            theta[k] = map == ADAM_MAP_LOG ? log(x0[k]) : log(expm1(x0[k]));
            CHECK_NEAR(opt.slots[0].theta[k], theta[k], 1e-5 * fmax(1.0, fabs(theta[k])));
        }
        /* Gradients d loss / d sigma; the first Adam step moves each theta by
         * lr g / (|g| + eps) against the theta-gradient g = dL/dsigma dsigma/dtheta
         * (the chain rule keeps the sign), whatever its size. */
        const float g[4] = {-2.f, 1e-3f, -5.f, 0.25f};
        memcpy(grad, g, sizeof grad);
        REQUIRE_OK(ctx, adam_step(ctx, &opt));
        for (int k = 0; k < 4; k++) {
            double d = map == ADAM_MAP_LOG ? exp(theta[k]) : 1 / (1 + exp(-theta[k])), gt = g[k] * d;
            double t = theta[k] - lr * gt / (fabs(gt) + 1e-8);
            double x = map == ADAM_MAP_LOG ? exp(t) : log1p(exp(t));
            CHECK(x > floor_);
            CHECK_NEAR(opt.slots[0].theta[k], t, 1e-5 * fmax(1.0, fabs(t)));
            CHECK_NEAR(data[k], x, 1e-5 * fmax(1.0, x));
        }
        CHECK(version == 2); /* set_map raised a value to the floor, then the step */
        /* The second step: the moments in theta, by hand (Kingma & Ba). */
        double m[4], v[4];
        const double b1 = 0.9, b2 = 0.999;
        for (int k = 0; k < 4; k++) {
            /* step 1's theta-gradient, at the initial theta */
            double t0 = map == ADAM_MAP_LOG ? log(x0[k]) : log(expm1(x0[k]));
            double d0 = map == ADAM_MAP_LOG ? exp(t0) : 1 / (1 + exp(-t0));
            double g0 = g[k] * d0;
            m[k] = (1 - b1) * g0;
            v[k] = (1 - b2) * g0 * g0;
        }
        memcpy(grad, g, sizeof grad);
        float before[4];
        memcpy(before, opt.slots[0].theta, sizeof before);
        REQUIRE_OK(ctx, adam_step(ctx, &opt));
        for (int k = 0; k < 4; k++) {
            double t1 = before[k];
            double d1 = map == ADAM_MAP_LOG ? exp(t1) : 1 / (1 + exp(-t1));
            double g1 = g[k] * d1;
            double mk = b1 * m[k] + (1 - b1) * g1, vk = b2 * v[k] + (1 - b2) * g1 * g1;
            double t = t1 - lr * (mk / (1 - b1 * b1)) / (sqrt(vk / (1 - b2 * b2)) + 1e-8);
            double lo = map == ADAM_MAP_LOG ? log(floor_) : log(expm1(floor_));
            t = t < lo ? lo : t;
            CHECK_NEAR(opt.slots[0].theta[k], t, 2e-5 * fmax(1.0, fabs(t)));
        }
        adam_free(&opt);
    }
    pbdr_context_release(ctx);
}

/* A map is for non-negative parameters only, and is set before stepping. */
TEST(optimize_map_refuses_bounded_below)
{
    pbdr_context *ctx = test_context(1);
    float data[2] = {-1.f, 1.f}, grad[2] = {0, 0};
    param p = {.name = "signed", .kind = PBDR_PARAM_ARRAY, .data = data, .size = 2, .grad = grad, .lo = -5.f,
               .hi = 5.f};
    param *list[1] = {&p};
    adam opt;
    REQUIRE_OK(ctx, adam_init(ctx, &opt, list, 1, NULL));
    CHECK(adam_set_map(ctx, &opt, 0, ADAM_MAP_LOG, 0.f) == PBDR_ERROR_INVALID_ARGUMENT);
    CHECK(strstr(pbdr_last_error(ctx), "signed") != NULL);
    adam_free(&opt);
    pbdr_context_release(ctx);
}

/* Upsampling a mapped grid: theta, its moments and sigma = map(theta) stay
 * one state in either resampling space; in theta the new voxels between two
 * values interpolate log sigma (geometric), in sigma the values themselves. */
TEST(optimize_map_upsample_keeps_theta_and_sigma)
{
    pbdr_context *ctx = test_context(1);
    for (int space = 0; space < 2; space++) {
        float dense[2 * 2 * 2];
        for (int i = 0; i < 8; i++)
            dense[i] = (i & 1) ? 8.f : 0.5f; /* x = 0: 0.5, x = 1: 8 */
        grid g;
        int res[3] = {2, 2, 2};
        float bg[3] = {0, 0, 0};
        REQUIRE_OK(ctx, grid_create_dense(ctx, &g, res, 1, dense, bg, GRID_OUTSIDE_CLAMP));
        uint64_t version = 0;
        float *grad = calloc(grid_stored_floats(&g), sizeof *grad);
        param p = {.name = "d", .kind = PBDR_PARAM_GRID, .data = g.brick_data,
                   .size = grid_stored_floats(&g), .grad = grad, .version = &version, .lo = 0.f,
                   .hi = INFINITY, .owner = &g};
        g.grad = grad;
        param *list[1] = {&p};
        adam opt;
        REQUIRE_OK(ctx, adam_init(ctx, &opt, list, 1, NULL));
        REQUIRE_OK(ctx, adam_set_map(ctx, &opt, 0, ADAM_MAP_LOG, 0.f));
        int fine[3] = {4, 4, 4};
        REQUIRE_OK(ctx, optimize_upsample_grid_mapped(ctx, NULL, &p, fine, &opt, space, 0.f, NULL));
        CHECK(g.res[0] == 4 && p.size == grid_stored_floats(&g));
        for (size_t k = 0; k < p.size; k++)
            CHECK_NEAR(p.data[k], expf(opt.slots[0].theta[k]), 1e-6 * p.data[k]);
        /* Voxel x = 1 of 4 sits a quarter of the way from the old x = 0 to x = 1. */
        float at[1];
        grid_voxel(&g, 1, 1, 1, at);
        double want = !space ? 0.5 + 0.25 * 7.5 : exp(log(0.5) + 0.25 * (log(8.0) - log(0.5)));
        CHECK_NEAR(at[0], want, 1e-4 * want);
        adam_free(&opt);
        free(p.grad);
        grid_free(&g);
    }
    pbdr_context_release(ctx);
}

/* Refinement at an upsampling (optimize.h, refine): an 8^3 grid with one
 * dense voxel near a corner, upsampled to 64^3 (8^3 bricks of 8^3 voxels):
 * the bricks its density reaches and their neighbours are stored with the
 * dense resample's values, bit for bit; the far ones are not stored and
 * read 0; a brick with no density where Adam's first moment asks for
 * density (a negative mean gradient) is kept too; the moments follow the
 * new layout. */
TEST(optimize_refine_keeps_only_needed_bricks)
{
    pbdr_context *ctx = test_context(1);
    for (int with_moment = 0; with_moment < 2; with_moment++) {
        float dense[8 * 8 * 8] = {0};
        dense[(1 * 8 + 1) * 8 + 1] = 5.f; /* voxel (1, 1, 1) */
        grid g, ref;
        int res[3] = {8, 8, 8}, fine[3] = {64, 64, 64};
        float bg[3] = {0, 0, 0};
        REQUIRE_OK(ctx, grid_create_dense(ctx, &g, res, 1, dense, bg, GRID_OUTSIDE_CLAMP));
        REQUIRE_OK(ctx, grid_resample(ctx, &g, fine, &ref));
        uint64_t version = 0;
        float *grad = calloc(grid_stored_floats(&g), sizeof *grad);
        param p = {.name = "d", .kind = PBDR_PARAM_GRID, .data = g.brick_data, .size = grid_stored_floats(&g),
                   .grad = grad, .version = &version, .lo = 0.f, .hi = INFINITY, .owner = &g};
        g.grad = grad;
        param *list[1] = {&p};
        adam opt;
        REQUIRE_OK(ctx, adam_init(ctx, &opt, list, 1, NULL));
        if (with_moment) /* the loss wants density at old voxel (6, 6, 6) */
            opt.slots[0].m[(6 * 8 + 6) * 8 + 6] = -1.f;
        size_t kept = 0;
        REQUIRE_OK(ctx, optimize_upsample_grid_mapped(ctx, NULL, &p, fine, &opt, 0, 0.01f, &kept));
        CHECK(g.res[0] == 64 && !g.dense && p.size == grid_stored_floats(&g) && opt.slots[0].size == p.size);
        CHECK_MSG(kept == g.brick_count, "kept %zu, stored %zu", kept, g.brick_count);
        /* The density spreads (trilinearly) over fine voxels 4-19: bricks 0-2
         * per axis hold it, bricks 0-3 are stored (one more around); with the
         * moment, old voxel 6 (fine voxels 44-55, bricks 5-6) and its
         * neighbours 4-7 too. */
        size_t want = with_moment ? 4 * 4 * 4 + 4 * 4 * 4 : 4 * 4 * 4;
        CHECK_MSG(kept == want, "%zu bricks stored, want %zu", kept, want);
        int mismatched = 0, stored_far = 0;
        for (int k = 0; k < 64; k++)
            for (int j = 0; j < 64; j++)
                for (int i = 0; i < 64; i++) {
                    float a[1], b[1];
                    grid_voxel(&g, i, j, k, a);
                    grid_voxel(&ref, i, j, k, b);
                    int near = i < 32 && j < 32 && k < 32, near_m = with_moment && i >= 32 && j >= 32 && k >= 32;
                    if ((near || near_m) ? a[0] != b[0] : a[0] != 0.f)
                        mismatched++;
                    if (!near && !near_m && grid_voxel_offset(&g, i, j, k) >= 0)
                        stored_far++;
                }
        CHECK_MSG(mismatched == 0, "%d voxels differ from the dense resample", mismatched);
        CHECK_MSG(stored_far == 0, "%d far voxels stored", stored_far);
        /* a step runs on the new layout */
        REQUIRE_OK(ctx, adam_step(ctx, &opt));
        adam_free(&opt);
        free(p.grad);
        grid_free(&g);
        grid_free(&ref);
    }
    pbdr_context_release(ctx);
}

/* ------------------------------------------------------ regularisers */

/* A 13 x 10 x 9 grid (bricks cut by the extent) with one brick empty. */
static void reg_grid(pbdr_context *ctx, grid *g, uint64_t seed)
{
    int res[3] = {13, 10, 9};
    float *data = malloc(sizeof(float) * 13 * 10 * 9);
    rng r = rng_seed(seed, 1);
    for (int z = 0; z < 9; z++)
        for (int y = 0; y < 10; y++)
            for (int x = 0; x < 13; x++)
                data[(z * 10 + y) * 13 + x] = (x >= 8 && y < 8 && z < 8) ? 0.f : 3.f * rng_next(&r);
    float bg[3] = {0, 0, 0};
    REQUIRE_OK(ctx, grid_create_dense(ctx, g, res, 1, data, bg, GRID_OUTSIDE_CLAMP));
    free(data);
    CHECK(g->brick_count == 2 * 2 * 2 - 1 && grid_voxel_offset(g, 9, 1, 1) < 0);
}

TEST(grid_regularizers_match_finite_differences)
{
    pbdr_context *ctx = test_context(1);
    grid g;
    reg_grid(ctx, &g, 11);
    size_t n = grid_stored_floats(&g);
    float *grad = malloc(n * sizeof *grad);
    const grid_reg_weights terms[3] = {{.tv = 1.5f, .tv_eps = 0.5f}, {.laplacian = 0.7f}, {.sparsity = 2.f}};
    const char *names[3] = {"tv", "laplacian", "sparsity"};
    for (int t = 0; t < 3; t++) {
        memset(grad, 0, n * sizeof *grad);
        double r0 = grid_regularize(&g, g.brick_data, &terms[t], grad);
        CHECK(r0 > 0);
        int checked = 0;
        /* Stored voxels inside the extent, at the corners, edges and inside. */
        const int at[6][3] = {{0, 0, 0}, {12, 9, 8}, {5, 4, 3}, {7, 7, 7}, {8, 9, 2}, {12, 0, 8}};
        for (int v = 0; v < 6; v++) {
            int64_t off = grid_voxel_offset(&g, at[v][0], at[v][1], at[v][2]);
            CHECK(off >= 0);
            float x = g.brick_data[off], h = 1e-2f;
            g.brick_data[off] = x + h;
            double up = grid_regularize(&g, g.brick_data, &terms[t], NULL);
            g.brick_data[off] = x - h;
            double down = grid_regularize(&g, g.brick_data, &terms[t], NULL);
            g.brick_data[off] = x;
            double fd = (up - down) / (2.0 * h);
            CHECK_MSG(fabs(fd - grad[off]) <= 2e-3 * fabs(fd) + 1e-6 * fabs(r0),
                      "%s at (%d,%d,%d): analytic %.8g, finite differences %.8g", names[t], at[v][0], at[v][1],
                      at[v][2], (double)grad[off], fd);
            checked++;
        }
        printf("    %-9s value %.6g, %d voxel gradients against finite differences\n", names[t], r0, checked);
    }
    free(grad);
    grid_free(&g);
    pbdr_context_release(ctx);
}

/* Closed forms: a constant has no variation and its mean as mass; a ramp
 * c x / h along x (x = 0 .. R-1) has slope c R per unit length, so the
 * smoothness energy over the pairs is (c R)^2 times their share of the
 * cube, (R - 1) / R, and the TV the same with |slope| smoothed by eps. */
TEST(grid_regularizers_closed_forms)
{
    pbdr_context *ctx = test_context(1);
    const int R = 12;
    float *data = malloc(sizeof(float) * R * R * R);
    const grid_reg_weights all = {.tv = 1.f, .laplacian = 1.f, .sparsity = 1.f, .tv_eps = 0.1f};
    const grid_reg_weights tv = {.tv = 1.f, .tv_eps = 0.1f}, lap = {.laplacian = 1.f}, l1 = {.sparsity = 1.f};
    float bg[3] = {0, 0, 0};
    int res[3] = {R, R, R};
    for (int i = 0; i < R * R * R; i++)
        data[i] = 2.5f;
    grid g;
    REQUIRE_OK(ctx, grid_create_dense(ctx, &g, res, 1, data, bg, GRID_OUTSIDE_CLAMP));
    CHECK_NEAR(grid_regularize(&g, g.brick_data, &all, NULL), 2.5, 1e-9);
    grid_free(&g);
    const double c = 0.3;
    for (int z = 0; z < R; z++)
        for (int y = 0; y < R; y++)
            for (int x = 0; x < R; x++)
                data[(z * R + y) * R + x] = (float)(c * x);
    REQUIRE_OK(ctx, grid_create_dense(ctx, &g, res, 1, data, bg, GRID_OUTSIDE_CLAMP));
    double slope = c * R, share = (R - 1.0) / R;
    CHECK_NEAR(grid_regularize(&g, g.brick_data, &lap, NULL), slope * slope * share, 1e-5 * slope * slope);
    CHECK_NEAR(grid_regularize(&g, g.brick_data, &tv, NULL), (sqrt(slope * slope + 0.01) - 0.1) * share, 1e-5);
    CHECK_NEAR(grid_regularize(&g, g.brick_data, &l1, NULL), c * (R - 1) / 2.0, 1e-5);
    grid_free(&g);
    free(data);
    pbdr_context_release(ctx);
}

/* Through pbdr.h: a sparsity prior alone (no image gradient) pulls every
 * density down, in theta with the log map: about the same ratio exp(-lr)
 * per step whatever the density. */
TEST(optimize_public_regularizers_and_map)
{
    pbdr_context *ctx = test_context(1);
    grad_write_vol(ctx, "fringe.vol", 6, fringe);
    pbdr_scene *sc = grad_load_scene(ctx, map_scene_xml());
    pbdr_param *p = NULL;
    REQUIRE_OK(ctx, pbdr_scene_find_param(ctx, sc, "smoke.sigma_t.data", &p));
    REQUIRE_OK(ctx, pbdr_param_enable_grad(ctx, p));
    param *ip = (param *)p;
    float *before = malloc(ip->size * sizeof *before);
    pbdr_optimizer_options oo;
    pbdr_optimizer_options_init(&oo);
    oo.map = PBDR_MAP_LOG;
    oo.lr = 0.05f;
    oo.sparsity = 1.f;
    pbdr_optimizer *opt = NULL;
    REQUIRE_OK(ctx, pbdr_optimizer_create(ctx, &p, 1, &oo, &opt));
    memcpy(before, ip->data, ip->size * sizeof *before);
    for (int s = 0; s < 3; s++) {
        memset(ip->grad, 0, ip->size * sizeof *ip->grad);
        REQUIRE_OK(ctx, pbdr_optimizer_step(ctx, opt));
    }
    /* Adam by hand in double: the theta-gradient of sparsity V sum sigma is
     * V sigma (V = 1 / 6^3), so every voxel's steps are close to lr but not
     * exactly (the gradient shrinks with sigma). */
    const double floor_ = ADAM_MAP_FLOOR_REL * 5.8, V = 1.0 / 216, b1 = 0.9, b2 = 0.999;
    for (size_t i = 0; i < ip->size; i++) {
        double t = log(fmax(before[i], floor_)), m = 0, v = 0;
        for (int s = 1; s <= 3; s++) {
            double g = V * exp(t);
            m = b1 * m + (1 - b1) * g;
            v = b2 * v + (1 - b2) * g * g;
            t -= 0.05 * (m / (1 - pow(b1, s))) / (sqrt(v / (1 - pow(b2, s))) + 1e-8);
            t = fmax(t, log(floor_));
        }
        CHECK_NEAR(ip->data[i], exp(t), 2e-5 * exp(t));
        CHECK(ip->data[i] < 0.87 * fmax(before[i], floor_) || ip->data[i] <= floor_ * 1.0001);
    }
    pbdr_optimizer_release(opt);
    oo.map = (pbdr_param_map)7;
    CHECK(pbdr_optimizer_create(ctx, &p, 1, &oo, &opt) == PBDR_ERROR_INVALID_ARGUMENT);
    free(before);
    pbdr_scene_release(sc);
    pbdr_context_release(ctx);
}

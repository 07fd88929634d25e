/* Gradients of the adjoint integrators, second set: analytic answers,
 * unbiasedness (error against an independent reference falling as K^-1/2),
 * radiative against path replay backpropagation, density gradients where
 * the majorant equals the density, numerically hard media and views, bitmap
 * texels and albedo voxels.
 *
 * As in test_grad.c, every comparison is of G = sum_p w_p dI_p/dtheta for a
 * fixed pixel weighting w: the adjoint pass computes it directly, central
 * finite differences with common random numbers (the same seed at theta + h
 * and theta - h) estimate it from two renders. Each side is a mean over
 * independent seeds with its standard error; tolerances are a few combined
 * standard errors plus a small relative slack, and every finite difference
 * must be resolved (clearly non-zero) so a check can fail. */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "adjoint/adjoint.h"
#include "core/image.h"
#include "core/params.h"
#include "media/grid.h"
#include "media/grid_io.h"
#include "pbdr.h"
#include "grad_util.h"
#include "test.h"
#include "transport/render.h"
#include "transport/scene.h"

/* ----------------------------------------------------------------- helpers */

/* Multiplies every seed count (build with -DGRAD2_SEED_MULT=16 to check that
 * an agreement is not luck). */
#ifndef GRAD2_SEED_MULT
#define GRAD2_SEED_MULT 1
#endif

static double seconds_now(void)
{
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return (double)t.tv_sec + 1e-9 * (double)t.tv_nsec;
}

/* A set of parameter entries moved together: G of the set is the sum of the
 * entries' gradients (the chain rule of theta_i = theta_i0 + s). */
typedef struct entry_set {
    const size_t *index;
    size_t count;
} entry_set;

/* G by central differences with common random numbers over n seeds
 * (seed0 + k), moving every entry of the set by +-h. */
static void fd_projected_set(pbdr_context *ctx, pbdr_scene *sc, param *p, entry_set e, float h, const image *w, int spp,
                   int n, uint64_t seed0, double *mean, double *sem)
{
    double s = 0, s2 = 0;
    n *= GRAD2_SEED_MULT;
    float *v0 = malloc(sizeof(float) * e.count);
    for (size_t i = 0; i < e.count; i++)
        v0[i] = p->data[e.index[i]];
    for (int k = 0; k < n; k++) {
        for (size_t i = 0; i < e.count; i++)
            p->data[e.index[i]] = v0[i] + h;
        REQUIRE_OK(ctx, param_changed(ctx, p));
        image a = grad_render(ctx, sc, spp, seed0 + (uint64_t)k);
        for (size_t i = 0; i < e.count; i++)
            p->data[e.index[i]] = v0[i] - h;
        REQUIRE_OK(ctx, param_changed(ctx, p));
        image b = grad_render(ctx, sc, spp, seed0 + (uint64_t)k);
        double g = (image_dot(w, &a) - image_dot(w, &b)) / (2.0 * h);
        s += g;
        s2 += g * g;
        image_free(&a);
        image_free(&b);
    }
    for (size_t i = 0; i < e.count; i++)
        p->data[e.index[i]] = v0[i];
    REQUIRE_OK(ctx, param_changed(ctx, p));
    free(v0);
    *mean = s / n;
    *sem = sqrt(fmax(s2 / n - *mean * *mean, 0) / (n > 1 ? n - 1 : 1));
}

static void fd_one(pbdr_context *ctx, pbdr_scene *sc, param *p, size_t index, float h, const image *w, int spp,
                   int n, double *mean, double *sem)
{
    fd_projected_set(ctx, sc, p, (entry_set){&index, 1}, h, w, spp, n, 100, mean, sem);
}

/* G by the adjoint pass over n seeds (seed0 + k): the per-seed sum of the
 * set's gradients, its mean and standard error; *nonfinite totals the
 * dropped non-finite contributions. */
static void adjoint_projected_set(pbdr_context *ctx, pbdr_scene *sc, param *p, entry_set e, const image *w, int spp,
                                  int n, uint64_t seed0, pbdr_grad_method method, pbdr_density_estimator density,
                                  double *mean, double *sem, uint64_t *nonfinite)
{
    REQUIRE_OK(ctx, param_enable_grad(ctx, p));
    double s = 0, s2 = 0;
    n *= GRAD2_SEED_MULT;
    *nonfinite = 0;
    for (int k = 0; k < n; k++) {
        params_zero_grad(&sc->params);
        adjoint_options o = {.sensor = 0, .spp = spp, .seed = seed0 + (uint64_t)k, .method = method,
                             .density = density};
        adjoint_stats st;
        REQUIRE_OK(ctx, adjoint_render(ctx, sc, &o, w, &st));
        *nonfinite += st.nonfinite;
        double g = 0;
        for (size_t i = 0; i < e.count; i++)
            g += p->grad[e.index[i]];
        CHECK_MSG(isfinite(g), "%s: non-finite gradient %g", p->name, g);
        s += g;
        s2 += g * g;
    }
    *mean = s / n;
    *sem = sqrt(fmax(s2 / n - *mean * *mean, 0) / (n > 1 ? n - 1 : 1));
}

static void adjoint_one(pbdr_context *ctx, pbdr_scene *sc, param *p, size_t index, const image *w, int spp, int n,
                        pbdr_grad_method method, pbdr_density_estimator density, double *mean, double *sem,
                        uint64_t *nonfinite)
{
    adjoint_projected_set(ctx, sc, p, (entry_set){&index, 1}, w, spp, n, 5000, method, density, mean, sem, nonfinite);
}

/* |a - b| within 4 combined standard errors plus a relative slack, and b
 * clearly non-zero (so that the check can fail). */
static void check_agree_tol(const char *what, const char *bname, double a, double sa, double b, double sb,
                            double rel)
{
    double tol = 4.0 * sqrt(sa * sa + sb * sb) + rel * fabs(b);
    printf("    %-40s adjoint %.6g +- %.2g   %s %.6g +- %.2g\n", what, a, sa, bname, b, sb);
    CHECK_MSG(fabs(a - b) <= tol, "%s: adjoint %.6g vs %s %.6g (tolerance %.3g)", what, a, bname, b, tol);
    CHECK_MSG(fabs(b) > 4.0 * sb, "%s: the reference %.3g is not resolved (sem %.3g)", what, b, sb);
}

static void check_agree(const char *what, double a, double sa, double b, double sb)
{
    check_agree_tol(what, "fd", a, sa, b, sb, 0.03);
}

/* The offsets of every voxel of a grid's extent (the set "all voxels"). */
static size_t *all_voxels(const grid *g, size_t *count)
{
    size_t n = (size_t)g->res[0] * g->res[1] * g->res[2], c = 0;
    size_t *idx = malloc(sizeof(size_t) * n);
    for (int k = 0; k < g->res[2]; k++)
        for (int j = 0; j < g->res[1]; j++)
            for (int i = 0; i < g->res[0]; i++) {
                int64_t off = grid_voxel_offset(g, g->origin[0] + i, g->origin[1] + j, g->origin[2] + k);
                CHECK(off >= 0);
                if (off >= 0)
                    idx[c++] = (size_t)off;
            }
    *count = c;
    return idx;
}

/* Rebuilds a grid medium's majorants with the given safety factor; frozen
 * majorants stay as built while finite differences move voxels. */
static void set_majorants(pbdr_context *ctx, pbdr_scene *sc, medium *m, float factor, int frozen)
{
    m->majorants_frozen = 0;
    m->majorant_factor = factor;
    m->version++;
    REQUIRE_OK(ctx, scene_prepare(ctx, sc));
    m->majorants_frozen = frozen;
}

/* ------------------------------------------------------- 1. analytic slab */

/* A camera looking along -z through an absorbing slab |z| < d/2 (a null-BSDF
 * box holding the medium, much wider than the view) at a constant
 * environment of radiance 1; the pixel value is exp(-sigma_t L), L the
 * path length through the slab. */
#define SLAB_FOV_DEG 4.0
#define SLAB_RES 12
#define NSEEDS_SLAB 16
static const char *slab_xml(const char *medium, double d)
{
    static char xml[8192];
    snprintf(xml, sizeof xml,
             "<scene version='3.0.0'>"
             "<integrator type='volpath'><integer name='max_depth' value='-1'/></integrator>"
             "<sensor type='perspective'><float name='fov' value='%g'/>"
             "<transform name='to_world'><lookat origin='0,0,5' target='0,0,0' up='0,1,0'/></transform>"
             "<film type='hdrfilm'><integer name='width' value='%d'/><integer name='height' value='%d'/>"
             "<rfilter type='box'/></film></sensor>"
             "<emitter type='constant'><rgb name='radiance' value='1'/></emitter>"
             "<shape type='cube'><transform name='to_world'><scale x='50' y='50' z='%.9g'/></transform>"
             "<bsdf type='null'/>%s</shape>"
             "</scene>",
             SLAB_FOV_DEG, SLAB_RES, SLAB_RES, d / 2, medium);
    return xml;
}

/* A grid volume's unit cube placed over the whole slab of depth 0.5 (a
 * grid's density is 0 outside its cube, as in Mitsuba). */
#define SLAB_GRID_PLACE                                                                                              \
    "<transform name='to_world'><scale x='100' y='100' z='0.5'/><translate x='-50' y='-50' z='-0.25'/></transform>"

/* The exact mean over the film of dI/dsigma = -L exp(-sigma L), L = d / cos
 * of the ray's angle (box filter: film positions are uniform), by a midpoint
 * rule over the square film. For the tiny field of view it is within 0.1%
 * of -d exp(-sigma d). */
static double slab_exact_gradient(double sigma, double d)
{
    double t = tan(SLAB_FOV_DEG * 0.5 * M_PI / 180.0), s = 0;
    const int n = 400;
    for (int j = 0; j < n; j++)
        for (int i = 0; i < n; i++) {
            double x = t * (2.0 * (i + 0.5) / n - 1.0), y = t * (2.0 * (j + 0.5) / n - 1.0);
            double L = d * sqrt(1.0 + x * x + y * y);
            s += -L * exp(-sigma * L);
        }
    return s / ((double)n * n);
}

TEST(grad2_analytic_slab_homogeneous)
{
    /* Per-channel extinction (spectral MIS picks the flight distance from
     * the mixture of the three exponentials): each channel's gradient is
     * the mean of -L exp(-sigma_c L), for PRB and for RB. (An RB whose
     * radiance after the flight comes from a fresh walk from the flight's
     * start, which re-samples the distance, would give -E[min(t, L)]
     * exp(-sigma_c L): 0.70 of it here.) */
    const double sig[3] = {0.6, 1.5, 3.0}, d = 0.5;
    char med[512];
    snprintf(med, sizeof med,
             "<medium type='homogeneous' name='interior' id='smoke'><rgb name='sigma_t' value='%g, %g, %g'/>"
             "<float name='albedo' value='0'/></medium>",
             sig[0], sig[1], sig[2]);
    pbdr_context *ctx = test_context(0);
    pbdr_scene *sc = grad_load_scene(ctx, slab_xml(med, d));
    image w = grad_mean_weighting(ctx, sc, 1, 1, 1);
    param *p = grad_param(sc, "smoke.sigma_t.value");
    for (int method = 0; method < 2; method++)
        for (size_t c = 0; c < 3; c++) {
            double a, sa;
            uint64_t nonfinite;
            adjoint_projected_set(ctx, sc, p, (entry_set){&c, 1}, &w, 64, 16, 900,
                                  method ? PBDR_GRAD_RB : PBDR_GRAD_PRB, PBDR_DENSITY_NULL_COLLISION, &a, &sa,
                                  &nonfinite);
            CHECK(nonfinite == 0);
            double exact = slab_exact_gradient(sig[c], d);
            char what[128];
            snprintf(what, sizeof what, "slab %s sigma_t[%zu] (-d e^-sd = %.5g)", method ? "rb" : "prb", c,
                     -d * exp(-sig[c] * d));
            check_agree_tol(what, "exact", a, sa, exact, 0, 0.003);
        }
    image_free(&w);
    pbdr_scene_release(sc);
    pbdr_context_release(ctx);
}

static double constant_two(int x, int y, int z)
{
    (void)x, (void)y, (void)z;
    return 2.0;
}

TEST(grad2_analytic_slab_constant_grid)
{
    /* The same slab as a 4^3 grid of constant density 2 whose unit cube
     * is placed over the whole slab (density is 0 outside a grid's cube, as
     * in Mitsuba): moving all voxels together moves sigma_t everywhere in
     * the slab, so the sum of the voxel gradients is the mean of
     * -L exp(-sigma L), for both density estimators. Weight: green only
     * (a one-channel grid receives the sum over channels). */
    const double sigma = 2.0, d = 0.5;
    pbdr_context *ctx = test_context(0);
    grad_write_vol(ctx, "const2.vol", 4, constant_two);
    pbdr_scene *sc = grad_load_scene(ctx, slab_xml("<medium type='heterogeneous' name='interior' id='smoke'>"
                                        "<volume type='gridvolume' name='sigma_t'>"
                                        "<string name='filename' value='const2.vol'/>" SLAB_GRID_PLACE "</volume>"
                                        "<float name='albedo' value='0'/></medium>",
                                        d));
    image w = grad_mean_weighting(ctx, sc, 0, 1, 0);
    param *p = grad_param(sc, "smoke.sigma_t.data");
    size_t nv;
    size_t *vox = all_voxels(sc->media[0]->sigma_t_grid, &nv);
    double exact = slab_exact_gradient(sigma, d);
    const pbdr_density_estimator est[2] = {PBDR_DENSITY_POISSON, PBDR_DENSITY_NULL_COLLISION};
    const int spp[2] = {64, 256};
    for (int e = 0; e < 2; e++) {
        double a, sa;
        uint64_t nonfinite;
        double t0 = seconds_now();
        adjoint_projected_set(ctx, sc, p, (entry_set){vox, nv}, &w, spp[e], NSEEDS_SLAB, 1300, PBDR_GRAD_PRB, est[e],
                              &a, &sa, &nonfinite);
        CHECK(nonfinite == 0);
        char what[128];
        snprintf(what, sizeof what, "slab grid sum of voxels, %s (%d spp)", e == 0 ? "poisson" : "null",
                 spp[e] * NSEEDS_SLAB * GRAD2_SEED_MULT);
        check_agree_tol(what, "exact", a, sa, exact, 0, 0.003);
        printf("      per-sample sd %.3g, %.2fs\n",
               sa * sqrt((double)NSEEDS_SLAB * GRAD2_SEED_MULT * SLAB_RES * SLAB_RES * spp[e]),
               seconds_now() - t0);
    }
    free(vox);
    image_free(&w);
    pbdr_scene_release(sc);
    pbdr_context_release(ctx);
}

/* ----------------------------------------------- 2. unbiasedness (K^-1/2) */

/* A small Cornell box: white walls, a red left wall, a ceiling light. */
static const char *cbox_xml(const char *red, int res, int max_depth)
{
    static char xml[8192];
    snprintf(xml, sizeof xml,
             "<scene version='3.0.0'>"
             "<integrator type='path'><integer name='max_depth' value='%d'/></integrator>"
             "<sensor type='perspective'><string name='fov_axis' value='smaller'/><float name='fov' value='39.3'/>"
             "<transform name='to_world'><lookat origin='0,0,4' target='0,0,0' up='0,1,0'/></transform>"
             "<film type='hdrfilm'><integer name='width' value='%d'/><integer name='height' value='%d'/>"
             "<rfilter type='box'/></film></sensor>"
             "<bsdf type='diffuse' id='white'><rgb name='reflectance' value='0.8'/></bsdf>"
             "<bsdf type='diffuse' id='red'><rgb name='reflectance' value='%s'/></bsdf>"
             "<shape type='rectangle' id='light'><transform name='to_world'><scale value='0.3'/>"
             "<rotate x='1' angle='90'/><translate y='0.99'/></transform><ref id='white'/>"
             "<emitter type='area' id='lamp'><rgb name='radiance' value='15, 12, 8'/></emitter></shape>"
             "<shape type='rectangle'><transform name='to_world'><rotate x='1' angle='-90'/><translate y='-1'/>"
             "</transform><ref id='white'/></shape>"
             "<shape type='rectangle'><transform name='to_world'><rotate x='1' angle='90'/><translate y='1'/>"
             "</transform><ref id='white'/></shape>"
             "<shape type='rectangle'><transform name='to_world'><translate z='-1'/></transform>"
             "<ref id='white'/></shape>"
             "<shape type='rectangle' id='redwall'><transform name='to_world'><rotate y='1' angle='90'/>"
             "<translate x='-1'/></transform><ref id='red'/></shape>"
             "<shape type='cube'><transform name='to_world'><scale value='0.3'/><translate x='0.3' y='-0.7'/>"
             "</transform><ref id='white'/></shape>"
             "</scene>",
             max_depth, res, res, red);
    return xml;
}

TEST(grad2_unbiased_error_falls_as_inverse_sqrt_k)
{
    /* The mean of K independent 1-spp PRB gradients of the red wall's
     * reflectance must converge to the true value: the reference is an
     * independent high-precision estimate by central differences with
     * common random numbers (with max_depth 4 < rr_depth the CRN image is a
     * polynomial of degree <= 3 in the reflectance, so h = 0.02 leaves a
     * negligible h^2 bias). A biased adjoint would make the RMS error level
     * off at the bias instead of falling as K^-1/2. */
    pbdr_context *ctx = test_context(0);
    pbdr_scene *sc = grad_load_scene(ctx, cbox_xml("0.5, 0.2, 0.2", 8, 4));
    image w = grad_mean_weighting(ctx, sc, 1, 0, 0);
    param *p = grad_param(sc, "red.reflectance.value");
    double t0 = seconds_now();
    double ref, sref;
    size_t red = 0;
    fd_projected_set(ctx, sc, p, (entry_set){&red, 1}, 0.02f, &w, 512, 16, 100, &ref, &sref);
    double t_ref = seconds_now() - t0;
    const int Ks[3] = {4, 16, 64}, reps = 48;
    double rms[3], pooled = 0;
    size_t pooled_n = 0;
    REQUIRE_OK(ctx, param_enable_grad(ctx, p));
    uint64_t nonfinite = 0;
    t0 = seconds_now();
    for (int ki = 0; ki < 3; ki++) {
        double se = 0;
        for (int r = 0; r < reps; r++) {
            double s = 0;
            for (int j = 0; j < Ks[ki]; j++) {
                params_zero_grad(&sc->params);
                adjoint_options o = {.sensor = 0, .spp = 1,
                                     .seed = 1000000u + 100000u * (uint64_t)ki + 1000u * (uint64_t)r + (uint64_t)j,
                                     .method = PBDR_GRAD_PRB, .density = PBDR_DENSITY_NULL_COLLISION};
                adjoint_stats st;
                REQUIRE_OK(ctx, adjoint_render(ctx, sc, &o, &w, &st));
                nonfinite += st.nonfinite;
                double g = p->grad[0];
                s += g;
                pooled += (g - ref) * (g - ref);
                pooled_n++;
            }
            double e = s / Ks[ki] - ref;
            se += e * e;
        }
        rms[ki] = sqrt(se / reps);
    }
    double t_runs = seconds_now() - t0;
    CHECK(nonfinite == 0);
    double sd1 = sqrt(pooled / (double)pooled_n);
    /* Least-squares slope of log(rms) against log(K). */
    double mx = 0, my = 0, sxx = 0, sxy = 0;
    for (int ki = 0; ki < 3; ki++)
        mx += log(Ks[ki]) / 3, my += log(rms[ki]) / 3;
    for (int ki = 0; ki < 3; ki++) {
        sxx += (log(Ks[ki]) - mx) * (log(Ks[ki]) - mx);
        sxy += (log(Ks[ki]) - mx) * (log(rms[ki]) - my);
    }
    double slope = sxy / sxx;
    printf("    reference (fd, 8192 spp) %.6g +- %.2g (%.2fs); 1-spp sd %.3g\n", ref, sref, t_ref, sd1);
    for (int ki = 0; ki < 3; ki++)
        printf("    K = %2d: rms error %.4g (sd/sqrt(K) = %.4g)\n", Ks[ki], rms[ki], sd1 / sqrt(Ks[ki]));
    printf("    log-log slope %.3f, %d repetitions, %.2fs\n", slope, reps, t_runs);
    CHECK_MSG(fabs(ref) > 10 * sref, "reference %.4g not resolved (sem %.2g)", ref, sref);
    CHECK_MSG(fabs(slope + 0.5) <= 0.15, "error falls as K^%.3f, not K^-0.5", slope);
    CHECK_MSG(rms[2] < 0.05 * fabs(ref), "K = 64: rms error %.3g is not small against %.3g", rms[2], ref);
    image_free(&w);
    pbdr_scene_release(sc);
    pbdr_context_release(ctx);
}

/* ------------------------------------- 3. RB and PRB against each other */

/* A unit-cube medium (null boundary) lit by a sky and a sun, seen from
 * outside (test_grad.c's scene at a smaller film). */
static const char *medium_xml_sun(const char *medium_body, int max_depth, int res, double sun)
{
    static char xml[8192];
    snprintf(xml, sizeof xml,
             "<scene version='3.0.0'>"
             "<integrator type='volpath'><integer name='max_depth' value='%d'/></integrator>"
             "<sensor type='perspective'><float name='fov' value='30'/>"
             "<transform name='to_world'><lookat origin='0.5,0.7,3.2' target='0.5,0.5,0.5' up='0,1,0'/></transform>"
             "<film type='hdrfilm'><integer name='width' value='%d'/><integer name='height' value='%d'/>"
             "<rfilter type='box'/></film></sensor>"
             "<emitter type='constant'><rgb name='radiance' value='0.5, 0.6, 0.8'/></emitter>"
             "<emitter type='directional'><vector name='direction' value='-0.4,-1,-0.2'/>"
             "<rgb name='irradiance' value='%g'/></emitter>"
             "<shape type='cube'><transform name='to_world'><scale value='0.5'/><translate x='0.5' y='0.5' z='0.5'/>"
             "</transform><bsdf type='null'/>"
             "<medium type='%s' name='interior' id='smoke'>%s</medium></shape>"
             "</scene>",
             max_depth, res, res, sun, strstr(medium_body, "gridvolume") ? "heterogeneous" : "homogeneous",
             medium_body);
    return xml;
}

static const char *medium_xml(const char *medium_body, int max_depth, int res)
{
    return medium_xml_sun(medium_body, max_depth, res, 3.0);
}

/* PRB, RB and finite differences of one entry: each pair must agree. */
static void three_way(pbdr_context *ctx, pbdr_scene *sc, const char *name, size_t index, float h, const image *w,
                      int spp_adj, int n_adj, int spp_fd, int n_fd, pbdr_density_estimator density)
{
    param *p = grad_param(sc, name);
    double a[2], sa[2], f, sf;
    double t[3];
    for (int m = 0; m < 2; m++) {
        uint64_t nonfinite;
        double t0 = seconds_now();
        adjoint_projected_set(ctx, sc, p, (entry_set){&index, 1}, w, spp_adj, n_adj, 5000,
                              m == 0 ? PBDR_GRAD_PRB : PBDR_GRAD_RB, density, &a[m], &sa[m], &nonfinite);
        t[m] = seconds_now() - t0;
        CHECK_MSG(nonfinite == 0, "%s: %llu non-finite contributions", name, (unsigned long long)nonfinite);
    }
    double t0 = seconds_now();
    fd_one(ctx, sc, p, index, h, w, spp_fd, n_fd, &f, &sf);
    t[2] = seconds_now() - t0;
    char what[160];
    snprintf(what, sizeof what, "%s[%zu] prb", name, index);
    check_agree(what, a[0], sa[0], f, sf);
    snprintf(what, sizeof what, "%s[%zu] rb", name, index);
    check_agree(what, a[1], sa[1], f, sf);
    snprintf(what, sizeof what, "%s[%zu] rb vs prb", name, index);
    check_agree_tol(what, "prb", a[1], sa[1], a[0], sa[0], 0.03);
    printf("      prb %.2fs, rb %.2fs, fd %.2fs\n", t[0], t[1], t[2]);
}

TEST(grad2_rb_prb_fd_surface)
{
    pbdr_context *ctx = test_context(0);
    pbdr_scene *ts = grad_load_scene(ctx, cbox_xml("0.2, 0.6, 0.3", 12, 4));
    image T = grad_render(ctx, ts, 256, 1);
    pbdr_scene_release(ts);
    pbdr_scene *sc = grad_load_scene(ctx, cbox_xml("0.6, 0.1, 0.1", 12, 4));
    image w = grad_weighting(ctx, sc, &T, 64);
    three_way(ctx, sc, "red.reflectance.value", 0, 0.05f, &w, 16, 8, 64, 8, PBDR_DENSITY_NULL_COLLISION);
    three_way(ctx, sc, "red.reflectance.value", 1, 0.05f, &w, 16, 8, 64, 8, PBDR_DENSITY_NULL_COLLISION);
    image_free(&T);
    image_free(&w);
    pbdr_scene_release(sc);
    pbdr_context_release(ctx);
}

TEST(grad2_rb_prb_fd_homogeneous_medium)
{
    /* Sky and sun, then the sky alone: a directional light can only be
     * reached by next-event estimation, the sky also by phase sampling. */
    pbdr_context *ctx = test_context(0);
    const double suns[2] = {3.0, 0.0};
    for (int l = 0; l < 2; l++) {
        printf("    sun irradiance %g:\n", suns[l]);
        pbdr_scene *ts = grad_load_scene(ctx, medium_xml_sun("<rgb name='sigma_t' value='1.5, 3, 5'/>"
                                                  "<float name='albedo' value='0.6'/>", 6, 12, suns[l]));
        image T = grad_render(ctx, ts, 256, 1);
        pbdr_scene_release(ts);
        pbdr_scene *sc = grad_load_scene(ctx, medium_xml_sun("<rgb name='sigma_t' value='3, 2, 2.5'/>"
                                                  "<rgb name='albedo' value='0.8, 0.7, 0.9'/>", 6, 12, suns[l]));
        image w = grad_weighting(ctx, sc, &T, 64);
        three_way(ctx, sc, "smoke.sigma_t.value", 1, 0.3f, &w, 16, 8, 128, 8, PBDR_DENSITY_NULL_COLLISION);
        three_way(ctx, sc, "smoke.albedo.value", 2, 0.03f, &w, 16, 8, 64, 8, PBDR_DENSITY_NULL_COLLISION);
        image_free(&T);
        image_free(&w);
        pbdr_scene_release(sc);
    }
    pbdr_context_release(ctx);
}

static double lumpy(int x, int y, int z) { return 1.0 + 1.5 * ((x * 7 + y * 3 + z * 5) % 4); }
static double lumpy_target(int x, int y, int z) { return 3.5 - 0.8 * ((x + 2 * y + z) % 3); }

static const char *grid_body(const char *sigma_file, const char *albedo)
{
    static char b[1024];
    snprintf(b, sizeof b,
             "<volume type='gridvolume' name='sigma_t'><string name='filename' value='%s'/></volume>%s"
             "<integer name='majorant_resolution_factor' value='2'/>",
             sigma_file, albedo);
    return b;
}

TEST(grad2_rb_prb_fd_grid_voxel)
{
    pbdr_context *ctx = test_context(0);
    grad_write_vol(ctx, "lumpy.vol", 4, lumpy);
    grad_write_vol(ctx, "target.vol", 4, lumpy_target);
    const char *albedo = "<float name='albedo' value='0.7'/>";
    pbdr_scene *ts = grad_load_scene(ctx, medium_xml(grid_body("target.vol", albedo), 6, 12));
    image T = grad_render(ctx, ts, 256, 1);
    pbdr_scene_release(ts);
    pbdr_scene *sc = grad_load_scene(ctx, medium_xml(grid_body("lumpy.vol", albedo), 6, 12));
    image w = grad_weighting(ctx, sc, &T, 64);
    medium *m = sc->media[0];
    set_majorants(ctx, sc, m, 1.3f, 1);
    int64_t off = grid_voxel_offset(m->sigma_t_grid, 2, 1, 2);
    CHECK(off >= 0);
    three_way(ctx, sc, "smoke.sigma_t.data", (size_t)off, 0.5f, &w, 32, 8, 512, 8, PBDR_DENSITY_POISSON);
    image_free(&T);
    image_free(&w);
    pbdr_scene_release(sc);
    pbdr_context_release(ctx);
}

/* A camera in an unbounded grid medium (zero density on the grid's border,
 * so zero outside it too): its flights escape to the sky (t = infinity) and
 * no surface bounds them. RB's remaining radiance after such a flight is the
 * sky seen along it (it once was minus the radiance gathered so far). */
static double fog_ball(int x, int y, int z)
{
    if (x == 0 || y == 0 || z == 0 || x == 5 || y == 5 || z == 5)
        return 0.0;
    return 1.5 + 0.5 * ((x + y + z) % 2);
}

TEST(grad2_rb_prb_fd_escaping_flights)
{
    if (test_sanitized())
        test_skip("statistical, minutes under ASan; its code paths run in the other tests (scripts/test)");
    pbdr_context *ctx = test_context(0);
    grad_write_vol(ctx, "fog.vol", 6, fog_ball);
    pbdr_scene *sc = grad_load_scene(ctx,
        "<scene version='3.0.0'>"
        "<integrator type='volpath'><integer name='max_depth' value='6'/></integrator>"
        "<medium type='heterogeneous' id='fog'><volume type='gridvolume' name='sigma_t'>"
        "<string name='filename' value='fog.vol'/></volume><float name='albedo' value='0.8'/>"
        "<integer name='majorant_resolution_factor' value='2'/></medium>"
        "<sensor type='perspective'><float name='fov' value='40'/><ref id='fog'/>"
        "<transform name='to_world'><lookat origin='0.5,0.5,-1.2' target='0.5,0.5,0.5' up='0,1,0'/></transform>"
        "<film type='hdrfilm'><integer name='width' value='12'/><integer name='height' value='12'/>"
        "<rfilter type='box'/></film></sensor>"
        "<emitter type='constant'><rgb name='radiance' value='1, 0.8, 0.6'/></emitter>"
        "</scene>");
    image w = grad_mean_weighting(ctx, sc, 1, 1, 1);
    medium *m = sc->media[0];
    set_majorants(ctx, sc, m, 1.3f, 1);
    param *p = grad_param(sc, "fog.sigma_t.data");
    size_t nv, inner = 0;
    size_t *vox = all_voxels(m->sigma_t_grid, &nv);
    for (size_t i = 0; i < nv; i++)
        if (p->data[vox[i]] > 0.f)
            vox[inner++] = vox[i]; /* the fog's voxels; the empty border stays empty */
    grad_entries e = {vox, inner};
    grad_estimate fd = grad_fd(ctx, sc, p, e, 0.2f, &w, 256, 8, 100);
    grad_estimate prb = grad_adjoint(ctx, sc, p, e, &w, 64, 40, 20000, PBDR_GRAD_PRB, PBDR_DENSITY_POISSON);
    grad_estimate rb = grad_adjoint(ctx, sc, p, e, &w, 64, 40, 30000, PBDR_GRAD_RB, PBDR_DENSITY_POISSON);
    grad_check("escaping flights, all voxels prb", "prb", prb, "fd", fd, 0.03, 0.10);
    grad_check("escaping flights, all voxels rb", "rb", rb, "fd", fd, 0.03, 0.10);
    grad_check("escaping flights, all voxels rb vs prb", "rb", rb, "prb", prb, 0.0, 0.10);
    free(vox);
    image_free(&w);
    pbdr_scene_release(sc);
    pbdr_context_release(ctx);
}

/* ------------------ 4. a constant grid whose majorant equals its density */

static double constant_grid(int x, int y, int z)
{
    (void)x, (void)y, (void)z;
    return 2.0;
}

TEST(grad2_density_gradient_majorant_equals_density)
{
    /* A constant density-2 grid, optimised towards a denser non-constant
     * target. With majorant_factor 1 the majorant equals sigma_t: delta
     * tracking meets no null collisions, so differentiating the
     * null-collision factors cannot see the transmittance derivative at
     * all, while differential ratio tracking estimates it with independent
     * points. Finite differences use frozen majorants with headroom
     * (factor 1.3); their expectation does not depend on the majorant. */
    pbdr_context *ctx = test_context(0);
    grad_write_vol(ctx, "const.vol", 4, constant_grid);
    grad_write_vol(ctx, "target.vol", 4, lumpy_target);
    const char *albedo = "<float name='albedo' value='0.5'/>";
    pbdr_scene *ts = grad_load_scene(ctx, medium_xml(grid_body("target.vol", albedo), 6, 12));
    image T = grad_render(ctx, ts, 256, 1);
    pbdr_scene_release(ts);
    pbdr_scene *sc = grad_load_scene(ctx, medium_xml(grid_body("const.vol", albedo), 6, 12));
    image w = grad_weighting(ctx, sc, &T, 64);
    medium *m = sc->media[0];
    param *p = grad_param(sc, "smoke.sigma_t.data");
    size_t nv;
    size_t *vox = all_voxels(m->sigma_t_grid, &nv);
    size_t one = (size_t)grid_voxel_offset(m->sigma_t_grid, 1, 2, 1);
    const entry_set sets[2] = {{vox, nv}, {&one, 1}};
    const char *set_names[2] = {"sum of all voxels", "voxel (1,2,1)"};
    const float hs[2] = {0.25f, 0.5f};
    for (int s = 0; s < 2; s++) {
        double f, sf, a, sa;
        uint64_t nonfinite;
        set_majorants(ctx, sc, m, 1.3f, 1);
        double t0 = seconds_now();
        fd_projected_set(ctx, sc, p, sets[s], hs[s], &w, 256, 8, 100, &f, &sf);
        printf("    %s: fd %.2fs\n", set_names[s], seconds_now() - t0);
        char what[160];

        set_majorants(ctx, sc, m, 1.0f, 0);
        t0 = seconds_now();
        adjoint_projected_set(ctx, sc, p, sets[s], &w, 32, 8, 5000, PBDR_GRAD_PRB, PBDR_DENSITY_POISSON, &a, &sa,
                              &nonfinite);
        snprintf(what, sizeof what, "%s poisson, factor 1", set_names[s]);
        check_agree(what, a, sa, f, sf);
        CHECK(nonfinite == 0);
        printf("      %.2fs, %llu non-finite\n", seconds_now() - t0, (unsigned long long)nonfinite);

        set_majorants(ctx, sc, m, 1.01f, 0);
        t0 = seconds_now();
        adjoint_projected_set(ctx, sc, p, sets[s], &w, 128, 8, 7000, PBDR_GRAD_PRB, PBDR_DENSITY_NULL_COLLISION, &a,
                              &sa, &nonfinite);
        snprintf(what, sizeof what, "%s null, factor 1.01", set_names[s]);
        check_agree(what, a, sa, f, sf);
        CHECK(nonfinite == 0);
        printf("      %.2fs, %llu non-finite\n", seconds_now() - t0, (unsigned long long)nonfinite);

        /* Factor 1: no null collisions, so the null-collision estimator
         * keeps only the real-collision term dsigma_s / sigma_s (plus
         * shadow ratio-tracking factors 1 - sigma_t / mu = 0). */
        set_majorants(ctx, sc, m, 1.0f, 0);
        t0 = seconds_now();
        adjoint_projected_set(ctx, sc, p, sets[s], &w, 32, 8, 5000, PBDR_GRAD_PRB, PBDR_DENSITY_NULL_COLLISION, &a, &sa,
                              &nonfinite);
        printf("    %-40s adjoint %.6g +- %.2g   (fd %.6g): %.2fs, %llu non-finite dropped\n",
               s == 0 ? "sum null, factor 1" : "voxel null, factor 1", a, sa, f, seconds_now() - t0,
               (unsigned long long)nonfinite);
        /* That is the estimator which ignores the transmittance derivative:
         * here (a denser target, so w > 0 where density darkens the image)
         * it has the wrong sign. */
        CHECK_MSG(a * f < 0 && fabs(a) > 4 * sa,
                  "%s: without null collisions the estimate %.4g (+- %.2g) was expected to have the wrong sign "
                  "against fd %.4g",
                  set_names[s], a, sa, f);
    }
    free(vox);
    image_free(&T);
    image_free(&w);
    pbdr_scene_release(sc);
    pbdr_context_release(ctx);
}

/* -------------------------------------------------------- 5. stability */

/* One entry of a parameter: the adjoint against finite differences; `resolved` 0 marks a gradient that is legitimately ~0 (then
 * only finiteness and agreement within the noise are asserted). */
static void stability_check(pbdr_context *ctx, pbdr_scene *sc, const char *name, size_t index, float h,
                            const image *w, int spp_adj, int spp_fd, int n, pbdr_density_estimator density,
                            int resolved)
{
    param *p = grad_param(sc, name);
    double a, sa, f, sf;
    uint64_t nonfinite;
    adjoint_projected_set(ctx, sc, p, (entry_set){&index, 1}, w, spp_adj, n, 5000, PBDR_GRAD_PRB, density, &a, &sa,
                          &nonfinite);
    CHECK_MSG(nonfinite == 0, "%s: %llu non-finite contributions", name, (unsigned long long)nonfinite);
    CHECK_MSG(isfinite(a) && isfinite(sa), "%s: gradient %g +- %g", name, a, sa);
    fd_one(ctx, sc, p, index, h, w, spp_fd, n, &f, &sf);
    char what[160];
    snprintf(what, sizeof what, "%s[%zu]", name, index);
    if (resolved) {
        check_agree(what, a, sa, f, sf);
    } else {
        double tol = 4.0 * sqrt(sa * sa + sf * sf) + 0.03 * fabs(f);
        printf("    %-40s adjoint %.6g +- %.2g   fd %.6g +- %.2g (not resolved: agreement within noise)\n", what, a,
               sa, f, sf);
        CHECK_MSG(fabs(a - f) <= tol, "%s: adjoint %.6g vs fd %.6g (tolerance %.3g)", what, a, f, tol);
    }
}

TEST(grad2_stability_high_albedo)
{
    /* Albedo 0.99, unbounded depth (Russian roulette ends the paths). */
    pbdr_context *ctx = test_context(0);
    pbdr_scene *ts =
        grad_load_scene(ctx, medium_xml("<float name='sigma_t' value='3'/><float name='albedo' value='0.9'/>", -1, 10));
    image T = grad_render(ctx, ts, 128, 1);
    pbdr_scene_release(ts);
    pbdr_scene *sc =
        grad_load_scene(ctx, medium_xml("<float name='sigma_t' value='1.5'/><float name='albedo' value='0.99'/>", -1, 10));
    image w = grad_weighting(ctx, sc, &T, 32);
    stability_check(ctx, sc, "smoke.albedo.value", 1, 0.005f, &w, 16, 32, 8, PBDR_DENSITY_NULL_COLLISION, 1);
    stability_check(ctx, sc, "smoke.sigma_t.value", 1, 0.4f, &w, 16, 64, 8, PBDR_DENSITY_NULL_COLLISION, 1);
    image_free(&T);
    image_free(&w);
    pbdr_scene_release(sc);
    pbdr_context_release(ctx);
}

TEST(grad2_stability_dense_medium)
{
    /* Extinction 1e4 (scale): the medium acts like a surface; the albedo
     * gradient is large, the density gradient almost vanishes. Homogeneous
     * and a grid (differential ratio tracking). */
    pbdr_context *ctx = test_context(0);
    grad_write_vol(ctx, "lumpy.vol", 4, lumpy);
    pbdr_scene *ts = grad_load_scene(ctx, medium_xml("<float name='sigma_t' value='1'/><float name='scale' value='1e4'/>"
                                          "<float name='albedo' value='0.5'/>", 8, 10));
    image T = grad_render(ctx, ts, 64, 1);
    pbdr_scene_release(ts);
    pbdr_scene *sc = grad_load_scene(ctx, medium_xml("<float name='sigma_t' value='1'/><float name='scale' value='1e4'/>"
                                          "<float name='albedo' value='0.8'/>", 8, 10));
    image w = grad_weighting(ctx, sc, &T, 32);
    double t0 = seconds_now();
    stability_check(ctx, sc, "smoke.albedo.value", 0, 0.02f, &w, 16, 32, 8, PBDR_DENSITY_NULL_COLLISION, 1);
    stability_check(ctx, sc, "smoke.scale", 0, 1000.f, &w, 16, 32, 8, PBDR_DENSITY_NULL_COLLISION, 0);
    printf("      homogeneous %.2fs\n", seconds_now() - t0);
    pbdr_scene_release(sc);
    /* A grid of densities 2e3 to 1.1e4. The albedo first (no density
     * gradient enabled yet), then a voxel by null collisions; differential
     * ratio tracking only briefly: it places mu * t points on every shadow
     * segment even when ratio tracking has already returned 0 (see the
     * report), ~1e4 points per shadow ray here. */
    sc = grad_load_scene(ctx, medium_xml(grid_body("lumpy.vol", "<float name='scale' value='2e3'/>"
                                                     "<float name='albedo' value='0.8'/>"),
                              8, 10));
    medium *m = sc->media[0];
    set_majorants(ctx, sc, m, 1.3f, 1);
    t0 = seconds_now();
    stability_check(ctx, sc, "smoke.albedo.value", 0, 0.02f, &w, 16, 32, 8, PBDR_DENSITY_POISSON, 1);
    int64_t off = grid_voxel_offset(m->sigma_t_grid, 2, 2, 3);
    stability_check(ctx, sc, "smoke.sigma_t.data", (size_t)off, 0.5f, &w, 16, 32, 8, PBDR_DENSITY_NULL_COLLISION, 0);
    printf("      grid %.2fs\n", seconds_now() - t0);
    t0 = seconds_now();
    double a, sa;
    uint64_t nonfinite;
    size_t uoff = (size_t)off;
    adjoint_projected_set(ctx, sc, grad_param(sc, "smoke.sigma_t.data"), (entry_set){&uoff, 1}, &w, 2, 2, 5000,
                          PBDR_GRAD_PRB, PBDR_DENSITY_POISSON, &a, &sa, &nonfinite);
    CHECK(nonfinite == 0);
    printf("    %-40s adjoint %.6g +- %.2g (poisson, 4 spp: finite; %.2fs)\n", "smoke.sigma_t.data voxel", a, sa,
           seconds_now() - t0);
    image_free(&T);
    image_free(&w);
    pbdr_scene_release(sc);
    pbdr_context_release(ctx);
}

static double constant_thin(int x, int y, int z)
{
    (void)x, (void)y, (void)z;
    return 1e-4;
}

TEST(grad2_stability_thin_medium)
{
    /* Extinction 1e-4 through the analytic slab: dI/dsigma = mean of
     * -L exp(-sigma L) ~ -d. Homogeneous media integrate the transmittance
     * derivative exactly; for a constant grid both estimators place
     * points at the majorant's rate, ~1e-4 per unit length, each weighted
     * 1/mu (Poisson points) or 1/(mu - sigma_t) (null
     * collisions): the variance grows as 1/mu. Reported, asserted within
     * its own noise. */
    const double d = 0.5;
    pbdr_context *ctx = test_context(0);
    pbdr_scene *sc = grad_load_scene(ctx, slab_xml("<medium type='homogeneous' name='interior' id='smoke'>"
                                        "<float name='sigma_t' value='1e-4'/><float name='albedo' value='0'/></medium>",
                                        d));
    image w = grad_mean_weighting(ctx, sc, 0, 1, 0);
    double exact = slab_exact_gradient(1e-4, d);
    param *p = grad_param(sc, "smoke.sigma_t.value");
    size_t green = 1;
    double a, sa;
    uint64_t nonfinite;
    adjoint_projected_set(ctx, sc, p, (entry_set){&green, 1}, &w, 16, 8, 900, PBDR_GRAD_PRB,
                          PBDR_DENSITY_NULL_COLLISION, &a, &sa, &nonfinite);
    CHECK(nonfinite == 0);
    check_agree_tol("thin slab homogeneous sigma_t[1]", "exact", a, sa, exact, 0, 0.003);
    pbdr_scene_release(sc);

    grad_write_vol(ctx, "thin.vol", 4, constant_thin);
    sc = grad_load_scene(ctx, slab_xml("<medium type='heterogeneous' name='interior' id='smoke'>"
                            "<volume type='gridvolume' name='sigma_t'><string name='filename' value='thin.vol'/>"
                            SLAB_GRID_PLACE "</volume><float name='albedo' value='0'/></medium>",
                            d));
    p = grad_param(sc, "smoke.sigma_t.data");
    size_t nv;
    size_t *vox = all_voxels(sc->media[0]->sigma_t_grid, &nv);
    for (int e = 0; e < 2; e++) {
        adjoint_projected_set(ctx, sc, p, (entry_set){vox, nv}, &w, 64, 8, 1300, PBDR_GRAD_PRB,
                              e ? PBDR_DENSITY_NULL_COLLISION : PBDR_DENSITY_POISSON, &a, &sa, &nonfinite);
        CHECK(nonfinite == 0);
        CHECK(isfinite(a) && isfinite(sa));
        double sd1 = sa * sqrt(8.0 * GRAD2_SEED_MULT * 64 * SLAB_RES * SLAB_RES);
        printf("    thin slab grid %-4s sum of voxels      adjoint %.5g +- %.2g   exact %.5g; per-sample sd %.3g "
               "(%.0fx the value)\n",
               e ? "null" : "poisson", a, sa, exact, sd1, sd1 / fabs(exact));
        /* Per sample: points of rate mu (poisson) or null collisions of rate
         * mu - sigma_t (null) over L ~ d, each weighted 1 / rate: sd
         * sqrt(d / rate). */
        double rate = e ? 0.01e-4 : 1.01e-4;
        printf("      expected per-sample sd sqrt(d / rate) = %.3g: resolving 10%% at 4 sd needs %.2g samples\n",
               sqrt(d / rate), 1600.0 * d / rate / (exact * exact));
        if (e == 0)
            CHECK_MSG(fabs(a - exact) <= 4 * sa, "thin grid poisson: %.5g vs exact %.5g (sem %.2g)", a, exact, sa);
    }
    free(vox);
    image_free(&w);
    pbdr_scene_release(sc);
    pbdr_context_release(ctx);
}

/* A large diffuse plane y = 0 seen at a grazing angle (the camera 0.04
 * above it, looking 4 units ahead: about 0.6 degrees at the centre), lit by
 * a sky and a low sun. */
static const char *grazing_xml(const char *refl)
{
    static char xml[4096];
    snprintf(xml, sizeof xml,
             "<scene version='3.0.0'>"
             "<integrator type='path'><integer name='max_depth' value='3'/></integrator>"
             "<sensor type='perspective'><float name='fov' value='2'/>"
             "<transform name='to_world'><lookat origin='0,0.04,4' target='0,0,0' up='0,1,0'/></transform>"
             "<film type='hdrfilm'><integer name='width' value='12'/><integer name='height' value='12'/>"
             "<rfilter type='box'/></film></sensor>"
             "<emitter type='constant'><rgb name='radiance' value='0.4, 0.5, 0.7'/></emitter>"
             "<emitter type='directional'><vector name='direction' value='0.3,-0.2,-1'/>"
             "<rgb name='irradiance' value='4'/></emitter>"
             "<bsdf type='diffuse' id='ground'><rgb name='reflectance' value='%s'/></bsdf>"
             "<shape type='rectangle'><transform name='to_world'><scale value='40'/><rotate x='1' angle='-90'/>"
             "</transform><ref id='ground'/></shape>"
             "</scene>",
             refl);
    return xml;
}

TEST(grad2_stability_grazing_view)
{
    pbdr_context *ctx = test_context(0);
    pbdr_scene *ts = grad_load_scene(ctx, grazing_xml("0.3, 0.5, 0.2"));
    image T = grad_render(ctx, ts, 128, 1);
    pbdr_scene_release(ts);
    pbdr_scene *sc = grad_load_scene(ctx, grazing_xml("0.6, 0.3, 0.4"));
    image w = grad_weighting(ctx, sc, &T, 64);
    for (size_t c = 0; c < 3; c++)
        stability_check(ctx, sc, "ground.reflectance.value", c, 0.05f, &w, 16, 32, 8, PBDR_DENSITY_NULL_COLLISION, 1);
    image_free(&T);
    image_free(&w);
    pbdr_scene_release(sc);
    pbdr_context_release(ctx);
}

/* ------------------------------------------------ 6. bitmap texture texels */

/* Writes a 4x4 linear RGB .exr texture with texel (x, y) = f(x, y, channel). */
static void write_texture(pbdr_context *ctx, const char *name, double (*f)(int, int, int))
{
    char path[4096];
    snprintf(path, sizeof path, "%s/%s", test_tmpdir(), name);
    image img;
    REQUIRE_OK(ctx, image_alloc(ctx, &img, 4, 4, 3));
    for (int y = 0; y < 4; y++)
        for (int x = 0; x < 4; x++)
            for (int c = 0; c < 3; c++)
                img.data[3 * (y * 4 + x) + c] = (float)f(x, y, c);
    REQUIRE_OK(ctx, image_write(ctx, path, &img));
    image_free(&img);
}

static double texture_current(int x, int y, int c) { return 0.2 + 0.15 * ((x + 2 * y + c) % 4); }
static double texture_target(int x, int y, int c) { return 0.7 - 0.12 * ((3 * x + y + 2 * c) % 5); }

/* A textured diffuse square facing the camera (filling most of the view),
 * lit by a sky and a sun. */
static const char *textured_xml(const char *file)
{
    static char xml[4096];
    snprintf(xml, sizeof xml,
             "<scene version='3.0.0'>"
             "<integrator type='path'><integer name='max_depth' value='3'/></integrator>"
             "<sensor type='perspective'><float name='fov' value='40'/>"
             "<transform name='to_world'><lookat origin='0,0,3' target='0,0,0' up='0,1,0'/></transform>"
             "<film type='hdrfilm'><integer name='width' value='16'/><integer name='height' value='16'/>"
             "<rfilter type='box'/></film></sensor>"
             "<emitter type='constant'><rgb name='radiance' value='0.6'/></emitter>"
             "<emitter type='directional'><vector name='direction' value='0.2,-0.3,-1'/>"
             "<rgb name='irradiance' value='2'/></emitter>"
             "<bsdf type='diffuse' id='wall'><texture type='bitmap' name='reflectance'>"
             "<string name='filename' value='%s'/><string name='filter_type' value='bilinear'/></texture></bsdf>"
             "<shape type='rectangle'><ref id='wall'/></shape>"
             "</scene>",
             file);
    return xml;
}

TEST(grad2_bitmap_texels)
{
    pbdr_context *ctx = test_context(0);
    write_texture(ctx, "current.exr", texture_current);
    write_texture(ctx, "target.exr", texture_target);
    pbdr_scene *ts = grad_load_scene(ctx, textured_xml("target.exr"));
    image T = grad_render(ctx, ts, 128, 1);
    pbdr_scene_release(ts);
    pbdr_scene *sc = grad_load_scene(ctx, textured_xml("current.exr"));
    image w = grad_weighting(ctx, sc, &T, 64);
    param *p = grad_param(sc, "wall.reflectance.data");
    CHECK(p->kind == PBDR_PARAM_TEXTURE && p->size == 4 * 4 * 3 && p->shape[0] == 4 && p->shape[1] == 4);
    /* (x, y, channel): inner and edge texels (bilinear lookups with
     * repeat wrapping reach edge texels from both sides). */
    const int texels[4][3] = {{1, 1, 0}, {2, 1, 1}, {1, 2, 2}, {0, 3, 0}};
    for (int k = 0; k < 4; k++) {
        size_t index = (size_t)3 * (texels[k][1] * 4 + texels[k][0]) + (size_t)texels[k][2];
        double a, sa, f, sf;
        uint64_t nonfinite;
        adjoint_one(ctx, sc, p, index, &w, 16, 8, PBDR_GRAD_PRB, PBDR_DENSITY_NULL_COLLISION, &a, &sa, &nonfinite);
        CHECK(nonfinite == 0);
        fd_one(ctx, sc, p, index, 0.05f, &w, 32, 8, &f, &sf);
        char what[128];
        snprintf(what, sizeof what, "texel (%d,%d) channel %d", texels[k][0], texels[k][1], texels[k][2]);
        check_agree(what, a, sa, f, sf);
    }
    image_free(&T);
    image_free(&w);
    pbdr_scene_release(sc);
    pbdr_context_release(ctx);
}

/* ------------------------------------------------------ 7. albedo voxels */

static double albedo_current(int x, int y, int z) { return 0.3 + 0.2 * ((x + 3 * y + 2 * z) % 4); }
static double albedo_target(int x, int y, int z) { return 0.9 - 0.15 * ((2 * x + y + z) % 4); }

TEST(grad2_albedo_grid_voxels)
{
    /* sigma_t and albedo both 4^3 grids (smoke.albedo.data). */
    pbdr_context *ctx = test_context(0);
    grad_write_vol(ctx, "lumpy.vol", 4, lumpy);
    grad_write_vol(ctx, "albedo.vol", 4, albedo_current);
    grad_write_vol(ctx, "albedo_target.vol", 4, albedo_target);
    const char *a_cur = "<volume type='gridvolume' name='albedo'><string name='filename' value='albedo.vol'/></volume>";
    const char *a_tgt =
        "<volume type='gridvolume' name='albedo'><string name='filename' value='albedo_target.vol'/></volume>";
    pbdr_scene *ts = grad_load_scene(ctx, medium_xml(grid_body("lumpy.vol", a_tgt), 6, 12));
    image T = grad_render(ctx, ts, 256, 1);
    pbdr_scene_release(ts);
    pbdr_scene *sc = grad_load_scene(ctx, medium_xml(grid_body("lumpy.vol", a_cur), 6, 12));
    image w = grad_weighting(ctx, sc, &T, 64);
    medium *m = sc->media[0];
    CHECK(m->albedo_grid != NULL);
    param *p = grad_param(sc, "smoke.albedo.data");
    const int voxels[2][3] = {{1, 2, 2}, {2, 1, 1}};
    for (int v = 0; v < 2; v++) {
        int64_t off = grid_voxel_offset(m->albedo_grid, voxels[v][0], voxels[v][1], voxels[v][2]);
        CHECK(off >= 0);
        double a, sa, f, sf;
        uint64_t nonfinite;
        adjoint_one(ctx, sc, p, (size_t)off, &w, 32, 8, PBDR_GRAD_PRB, PBDR_DENSITY_NULL_COLLISION, &a, &sa,
                    &nonfinite);
        CHECK(nonfinite == 0);
        fd_one(ctx, sc, p, (size_t)off, 0.08f, &w, 128, 8, &f, &sf);
        char what[128];
        snprintf(what, sizeof what, "albedo voxel (%d,%d,%d)", voxels[v][0], voxels[v][1], voxels[v][2]);
        check_agree(what, a, sa, f, sf);
    }
    image_free(&T);
    image_free(&w);
    pbdr_scene_release(sc);
    pbdr_context_release(ctx);
}

/* -------------------------------- 8. a homogeneous medium's albedo grid */

TEST(grad2_homogeneous_albedo_grid_voxels)
{
    /* Mitsuba's homogeneous medium with a constant sigma_t and a 4^3 albedo
     * grid (smoke.albedo.data): PRB and RB against finite differences for a
     * voxel, and sigma_t's derivative beside the grid. */
    pbdr_context *ctx = test_context(0);
    grad_write_vol(ctx, "albedo.vol", 4, albedo_current);
    grad_write_vol(ctx, "albedo_target.vol", 4, albedo_target);
    static const char body[] = "<float name='sigma_t' value='2.5'/><volume type='gridvolume' name='albedo'>"
                               "<string name='filename' value='%s'/></volume>";
    char b_cur[512], b_tgt[512], xml[8192];
    snprintf(b_cur, sizeof b_cur, body, "albedo.vol");
    snprintf(b_tgt, sizeof b_tgt, body, "albedo_target.vol");
    /* medium_xml names a medium with a gridvolume heterogeneous: this one stays homogeneous */
    snprintf(xml, sizeof xml, "%s", medium_xml(b_tgt, 6, 12));
    char *type = strstr(xml, "type='heterogeneous'");
    CHECK(type != NULL);
    memcpy(type, "type='homogeneous'  ", strlen("type='homogeneous'  "));
    pbdr_scene *ts = grad_load_scene(ctx, xml);
    image T = grad_render(ctx, ts, 256, 1);
    pbdr_scene_release(ts);
    snprintf(xml, sizeof xml, "%s", medium_xml(b_cur, 6, 12));
    type = strstr(xml, "type='heterogeneous'");
    memcpy(type, "type='homogeneous'  ", strlen("type='homogeneous'  "));
    pbdr_scene *sc = grad_load_scene(ctx, xml);
    image w = grad_weighting(ctx, sc, &T, 64);
    medium *m = sc->media[0];
    CHECK(m->type == MEDIUM_HOMOGENEOUS && m->albedo_grid != NULL);
    int64_t off = grid_voxel_offset(m->albedo_grid, 1, 2, 2);
    CHECK(off >= 0);
    three_way(ctx, sc, "smoke.albedo.data", (size_t)off, 0.08f, &w, 16, 8, 64, 8, PBDR_DENSITY_NULL_COLLISION);
    three_way(ctx, sc, "smoke.sigma_t.value", 1, 0.05f, &w, 16, 8, 64, 8, PBDR_DENSITY_NULL_COLLISION);
    image_free(&T);
    image_free(&w);
    pbdr_scene_release(sc);
    pbdr_context_release(ctx);
}

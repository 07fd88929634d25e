/* Differential ratio tracking (PBDR_DENSITY_DIFF_RATIO, adjoint/prb.c)
 * against an analytic single-scattering slab and central finite
 * differences, and its variance against the Poisson-point estimator
 * (PBDR_DENSITY_POISSON) where the medium is thin. */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>

#include "adjoint/adjoint.h"
#include "core/params.h"
#include "grad_util.h"
#include "media/grid.h"
#include "pbdr.h"
#include "test.h"
#include "transport/scene.h"

/* A camera looking along -z through a scattering slab |z| < d/2 (a null-BSDF
 * box much wider than the view holding a constant 4^3 grid whose cube covers
 * the slab) under a constant environment of radiance 1, with single
 * scattering only (max_depth 2). */
#define SLAB_D 0.5
static const char *slab_xml(const char *vol, double albedo, int max_depth, int sun)
{
    static char xml[4096];
    snprintf(xml, sizeof xml,
             "<scene version='3.0.0'>"
             "<integrator type='volpath'><integer name='max_depth' value='%d'/></integrator>"
             "<sensor type='perspective'><float name='fov' value='4'/>"
             "<transform name='to_world'><lookat origin='0,0,5' target='0,0,0' up='0,1,0'/></transform>"
             "<film type='hdrfilm'><integer name='width' value='8'/><integer name='height' value='8'/>"
             "<rfilter type='box'/></film></sensor>"
             "%s"
             "<shape type='cube'><transform name='to_world'><scale x='50' y='50' z='%.9g'/></transform>"
             "<bsdf type='null'/>"
             "<medium type='heterogeneous' name='interior' id='smoke'>"
             "<volume type='gridvolume' name='sigma_t'><string name='filename' value='%s'/>"
             "<transform name='to_world'><scale x='100' y='100' z='%.9g'/><translate x='-50' y='-50' z='%.9g'/>"
             "</transform></volume><float name='albedo' value='%g'/></medium></shape>"
             "</scene>",
             max_depth,
             sun ? "<emitter type='directional'><vector name='direction' value='0.3, 0.2, -1'/>"
                   "<rgb name='irradiance' value='3'/></emitter>"
                 : "<emitter type='constant'><rgb name='radiance' value='1'/></emitter>",
             SLAB_D / 2, vol, SLAB_D, -SLAB_D / 2, albedo);
    return xml;
}

/* E2(x) = integral over mu in (0, 1] of exp(-x / mu), by the midpoint rule. */
static double expint2(double x)
{
    const int n = 400;
    double s = 0;
    for (int i = 0; i < n; i++)
        s += exp(-x / ((i + 0.5) / n));
    return s / n;
}

/* The pixel value at normal incidence with single scattering: exp(-sigma d)
 * plus integral over the depth s of exp(-sigma s) albedo sigma L_s, with the
 * isotropic in-scattered radiance L_s = (E2(sigma s) + E2(sigma (d - s))) / 2
 * (the unscattered environment seen through the slab both ways). */
static double slab_single_scatter(double sigma, double albedo)
{
    const int n = 1000;
    double s = 0;
    for (int i = 0; i < n; i++) {
        double z = SLAB_D * (i + 0.5) / n;
        s += exp(-sigma * z) * 0.5 * (expint2(sigma * z) + expint2(sigma * (SLAB_D - z)));
    }
    return exp(-sigma * SLAB_D) + albedo * sigma * s * SLAB_D / n;
}

/* Its derivative in sigma (central differences of the quadrature; the
 * 4-degree view's obliquity changes the path length by at most 0.12%). */
static double slab_exact_gradient(double sigma, double albedo)
{
    double h = 1e-3 * sigma;
    return (slab_single_scatter(sigma + h, albedo) - slab_single_scatter(sigma - h, albedo)) / (2 * h);
}

static double slab_sigma;
static double slab_constant(int x, int y, int z)
{
    (void)x, (void)y, (void)z;
    return slab_sigma;
}

static size_t *all_voxels(const grid *g, size_t *n)
{
    size_t *v = malloc(sizeof *v * (size_t)g->res[0] * g->res[1] * g->res[2]);
    *n = 0;
    for (int k = 0; k < g->res[2]; k++)
        for (int j = 0; j < g->res[1]; j++)
            for (int i = 0; i < g->res[0]; i++) {
                int64_t off = grid_voxel_offset(g, g->origin[0] + i, g->origin[1] + j, g->origin[2] + k);
                CHECK(off >= 0);
                v[(*n)++] = (size_t)off;
            }
    return v;
}

typedef struct slab_run {
    grad_estimate poisson, drt;
    double exact;
} slab_run;

/* The sum of all voxels' gradients (the derivative in a uniform sigma) by
 * both estimators, each over its own seeds. */
static slab_run slab_gradients(double sigma, double albedo, int spp, int seeds)
{
    pbdr_context *ctx = test_context(0);
    slab_sigma = sigma;
    grad_write_vol(ctx, "drt_slab.vol", 4, slab_constant);
    pbdr_scene *sc = grad_load_scene(ctx, slab_xml("drt_slab.vol", albedo, 2, 0));
    image w = grad_mean_weighting(ctx, sc, 0, 1, 0);
    param *p = grad_param(sc, "smoke.sigma_t.data");
    size_t nv;
    size_t *vox = all_voxels(sc->media[0]->sigma_t_grid, &nv);
    grad_entries e = {vox, nv};
    slab_run r;
    r.poisson = grad_adjoint(ctx, sc, p, e, &w, spp, seeds, 7100, PBDR_GRAD_PRB, PBDR_DENSITY_POISSON);
    r.drt = grad_adjoint(ctx, sc, p, e, &w, spp, seeds, 7300, PBDR_GRAD_PRB, PBDR_DENSITY_DIFF_RATIO);
    r.exact = slab_exact_gradient(sigma, albedo);
    free(vox);
    image_free(&w);
    pbdr_scene_release(sc);
    pbdr_context_release(ctx);
    return r;
}

TEST(density_drt_analytic_slab)
{
    /* Moderate density: both estimators agree with the exact derivative. */
    slab_run r = slab_gradients(2.0, 0.8, 16, 16);
    grad_estimate exact = {.mean = r.exact};
    grad_check("slab sigma 2, drt", "drt", r.drt, "exact", exact, 0.01, 0.10);
    grad_check("slab sigma 2, poisson", "poisson", r.poisson, "exact", exact, 0.01, 0.10);
}

TEST(density_drt_thin_slab_variance)
{
    /* Thin: sigma 0.05 over depth 0.5 (optical depth 0.025). Free-flight
     * scoring of dsigma_t / sigma_t has variance ~ 1 / sigma here, the
     * tracker's stays bounded; both are unbiased. Compared on independent
     * seeds at equal spp, variances from the seeds' spread. */
    slab_run r = slab_gradients(0.05, 0.9, 64, 16);
    grad_estimate exact = {.mean = r.exact};
    grad_check("thin slab, drt", "drt", r.drt, "exact", exact, 0.01, 0.10);
    double ratio = (r.drt.sem * r.drt.sem) / (r.poisson.sem * r.poisson.sem);
    printf("    thin slab: variance drt / poisson %.3g (time %.2fs / %.2fs)\n", ratio, r.drt.seconds,
           r.poisson.seconds);
    CHECK_MSG(fabs(r.poisson.mean - r.exact) <= 4 * r.poisson.sem + 0.01 * fabs(r.exact),
              "poisson %.5g vs exact %.5g", r.poisson.mean, r.exact);
    CHECK_MSG(ratio < 0.25, "the tracker's variance is %.3g of the Poisson estimator's (want < 0.25)", ratio);
}

/* Layers of a 4^3 grid through the slab's depth (the view sees the middle
 * of each layer): a thin layer beside a dense one, the fringe where
 * free-flight scoring is worst. */
#define FD_SPP 64
static const double layer_sigma[4] = {0.2, 1.2, 0.3, 2.5};
static double layers(int x, int y, int z)
{
    (void)x, (void)y;
    return layer_sigma[z];
}

TEST(density_drt_finite_differences)
{
    /* Multiple scattering (max_depth 4) of a sun through the layered slab:
     * the sum of the gradients of the thin layer's 16 voxels by the tracker
     * against central differences with common random numbers (majorants
     * frozen, built with room for the step). */
    pbdr_context *ctx = test_context(0);
    grad_write_vol(ctx, "drt_layers.vol", 4, layers);
    pbdr_scene *sc = grad_load_scene(ctx, slab_xml("drt_layers.vol", 0.9, 4, 1));
    image w = grad_mean_weighting(ctx, sc, 0, 1, 0);
    param *p = grad_param(sc, "smoke.sigma_t.data");
    medium *m = sc->media[0];
    m->majorant_factor = 1.5f;
    m->version++;
    REQUIRE_OK(ctx, scene_prepare(ctx, sc));
    m->majorants_frozen = 1;
    size_t vox[16], n = 0;
    for (int j = 0; j < 4; j++)
        for (int i = 0; i < 4; i++) {
            int64_t off = grid_voxel_offset(m->sigma_t_grid, i, j, 0);
            CHECK(off >= 0);
            vox[n++] = (size_t)off;
        }
    grad_entries e = {vox, n};
    grad_estimate f = grad_fd(ctx, sc, p, e, 0.15f, &w, FD_SPP, 24, 7500);
    grad_estimate d = grad_adjoint(ctx, sc, p, e, &w, 32, 16, 7700, PBDR_GRAD_PRB, PBDR_DENSITY_DIFF_RATIO);
    grad_check("thin layer (sigma 0.2), drt", "drt", d, "fd", f, 0.01, 0.10);
    image_free(&w);
    pbdr_scene_release(sc);
    pbdr_context_release(ctx);
}

/* Gradients of the adjoint integrators against central finite differences
 * with common random numbers.
 *
 * Both sides estimate the same number: G = sum_p w_p * dI_p/dtheta for a fixed
 * pixel weighting w (the image-space gradient of an L2 loss against a target,
 * evaluated once). The adjoint pass computes G directly; finite differences
 * render I(theta +- h) with the same seed and take the difference. */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "adjoint/adjoint.h"
#include "core/params.h"
#include "media/grid.h"
#include "media/grid_io.h"
#include "pbdr.h"
#include "grad_util.h"
#include "test.h"
#include "transport/render.h"
#include "transport/scene.h"

/* One entry of a parameter: PRB against finite differences, each over its
 * own independent seeds, the noise of both bounded (grad_check: tolerance at
 * most 10% of the value). */
static void check_entries(pbdr_context *ctx, pbdr_scene *sc, param *p, const size_t *index, size_t count, float h,
                          const image *w, int spp_adj, int seeds_adj, int spp_fd, int seeds_fd,
                          pbdr_density_estimator density)
{
    grad_entries e = {index, count};
    grad_estimate a = grad_adjoint(ctx, sc, p, e, w, spp_adj, seeds_adj, 5000, PBDR_GRAD_PRB, density);
    grad_estimate f = grad_fd(ctx, sc, p, e, h, w, spp_fd, seeds_fd, 100);
    char what[160];
    snprintf(what, sizeof what, "%s[%zu]%s%s", p->name, index[0], count > 1 ? " and block" : "",
             p->kind == PBDR_PARAM_GRID ? (density == PBDR_DENSITY_POISSON ? " poisson" : " null") : "");
    grad_check(what, "prb", a, "fd", f, 0.03, 0.10);
}

static void check_entry(pbdr_context *ctx, pbdr_scene *sc, param *p, size_t index, float h, const image *w,
                        int spp_adj, int seeds_adj, int spp_fd, int seeds_fd, pbdr_density_estimator density)
{
    check_entries(ctx, sc, p, &index, 1, h, w, spp_adj, seeds_adj, spp_fd, seeds_fd, density);
}

static const char *cbox_xml(const char *red, const char *lamp)
{
    static char xml[8192];
    snprintf(xml, sizeof xml,
             "<scene version='3.0.0'>"
             "<integrator type='path'><integer name='max_depth' value='4'/></integrator>"
             "<sensor type='perspective'><string name='fov_axis' value='smaller'/><float name='fov' value='39.3'/>"
             "<transform name='to_world'><lookat origin='0,0,4' target='0,0,0' up='0,1,0'/></transform>"
             "<film type='hdrfilm'><integer name='width' value='24'/><integer name='height' value='24'/>"
             "<rfilter type='box'/></film></sensor>"
             "<bsdf type='diffuse' id='white'><rgb name='reflectance' value='0.8'/></bsdf>"
             "<bsdf type='diffuse' id='red'><rgb name='reflectance' value='%s'/></bsdf>"
             "<shape type='rectangle' id='light'><transform name='to_world'><scale value='0.3'/>"
             "<rotate x='1' angle='90'/><translate y='0.99'/></transform><ref id='white'/>"
             "<emitter type='area' id='lamp'><rgb name='radiance' value='%s'/></emitter></shape>"
             "<shape type='rectangle'><transform name='to_world'><rotate x='1' angle='-90'/><translate y='-1'/>"
             "</transform><ref id='white'/></shape>"
             "<shape type='rectangle'><transform name='to_world'><rotate x='1' angle='90'/><translate y='1'/>"
             "</transform><ref id='white'/></shape>"
             "<shape type='rectangle'><transform name='to_world'><translate z='-1'/></transform><ref id='white'/></shape>"
             "<shape type='rectangle' id='redwall'><transform name='to_world'><rotate y='1' angle='90'/>"
             "<translate x='-1'/></transform><ref id='red'/></shape>"
             "<shape type='cube'><transform name='to_world'><scale value='0.3'/><translate x='0.3' y='-0.7'/>"
             "</transform><ref id='white'/></shape>"
             "</scene>",
             red, lamp);
    return xml;
}

TEST(grad_prb_cbox_wall_reflectance_and_light)
{
    /* The red wall's reflectance (all three channels) and the light's
     * radiance in a Cornell box with interreflections (max_depth 4). */
    pbdr_context *ctx = test_context(0);
    pbdr_scene *target_scene = grad_load_scene(ctx, cbox_xml("0.2, 0.6, 0.3", "10, 14, 9"));
    image T = grad_render(ctx, target_scene, 256, 1);
    pbdr_scene_release(target_scene);
    pbdr_scene *sc = grad_load_scene(ctx, cbox_xml("0.6, 0.1, 0.1", "15, 12, 8"));
    image w = grad_weighting(ctx, sc, &T, 64);
    const char *names[] = {"red.reflectance.value", "lamp.radiance.value"};
    const float hs[] = {0.05f, 0.5f};
    for (int n = 0; n < 2; n++)
        for (size_t c = 0; c < 3; c++)
            check_entry(ctx, sc, grad_param(sc, names[n]), c, hs[n], &w, 64, 8, 64, 8, PBDR_DENSITY_NULL_COLLISION);
    image_free(&T);
    image_free(&w);
    pbdr_scene_release(sc);
    pbdr_context_release(ctx);
}

/* A unit-cube medium (null boundary) lit by a sky and a sun, seen from outside. */
static const char *medium_xml(const char *medium_body, int max_depth)
{
    static char xml[8192];
    snprintf(xml, sizeof xml,
             "<scene version='3.0.0'>"
             "<integrator type='volpath'><integer name='max_depth' value='%d'/></integrator>"
             "<sensor type='perspective'><float name='fov' value='30'/>"
             "<transform name='to_world'><lookat origin='0.5,0.7,3.2' target='0.5,0.5,0.5' up='0,1,0'/></transform>"
             "<film type='hdrfilm'><integer name='width' value='16'/><integer name='height' value='16'/>"
             "<rfilter type='box'/></film></sensor>"
             "<emitter type='constant'><rgb name='radiance' value='0.5, 0.6, 0.8'/></emitter>"
             "<emitter type='directional'><vector name='direction' value='-0.4,-1,-0.2'/>"
             "<rgb name='irradiance' value='3'/></emitter>"
             "<shape type='cube'><transform name='to_world'><scale value='0.5'/><translate x='0.5' y='0.5' z='0.5'/>"
             "</transform><bsdf type='null'/>"
             "<medium type='%s' name='interior' id='smoke'>%s</medium></shape>"
             "</scene>",
             max_depth, strstr(medium_body, "gridvolume") ? "heterogeneous" : "homogeneous", medium_body);
    return xml;
}

TEST(grad_prb_homogeneous_medium)
{
    if (test_sanitized())
        test_skip("statistical, minutes under ASan; its code paths run in the other tests (scripts/test)");
    /* sigma_t (per channel), albedo and scale of a homogeneous medium with
     * multiple scattering. */
    pbdr_context *ctx = test_context(0);
    pbdr_scene *sc = grad_load_scene(ctx, medium_xml("<rgb name='sigma_t' value='3, 2, 2.5'/><rgb name='albedo' value='0.8, 0.7, 0.9'/>", 8));
    /* The image mean (an L2 loss's mixed-sign weighting is tested on the
     * Cornell box above): its derivative stands out of the noise. */
    image w = grad_mean_weighting(ctx, sc, 1, 1, 1);
    const char *names[] = {"smoke.sigma_t.value", "smoke.albedo.value", "smoke.scale"};
    const float hs[] = {0.3f, 0.03f, 0.1f};
    const int counts[] = {3, 3, 1};
    for (int n = 0; n < 3; n++)
        for (int c = 0; c < counts[n]; c++)
            check_entry(ctx, sc, grad_param(sc, names[n]), (size_t)c, hs[n], &w, 64, 48, 256, 8,
                        PBDR_DENSITY_NULL_COLLISION);
    image_free(&w);
    pbdr_scene_release(sc);
    pbdr_context_release(ctx);
}

static double lumpy(int x, int y, int z) { return 1.0 + 1.5 * ((x * 7 + y * 3 + z * 5) % 4); }

/* Voxel gradients of a coarse 4^3 grid: the 2x2x2 block of voxels around
 * its centre moved together (G of the block is the sum of its voxels'
 * gradients: the trilinear scatter and both density estimators), against
 * one finite-difference estimate shared by both; and the albedo. One voxel
 * alone needs about ten times the samples for a 10% tolerance (about two
 * minutes here): run this test with PBDR_TEST_SEED_MULT=6 and the single
 * voxel to check it (measured: PRB -0.00102 +- 1.8e-5, FD -0.00106 +-
 * 1.6e-5 for voxel (1,1,1)). */
TEST(grad_prb_grid_voxel_block)
{
    if (test_sanitized())
        test_skip("statistical, minutes under ASan; its code paths run in the other tests (scripts/test)");
    pbdr_context *ctx = test_context(0);
    grad_write_vol(ctx, "lumpy.vol", 4, lumpy);
    pbdr_scene *sc = grad_load_scene(ctx, medium_xml("<volume type='gridvolume' name='sigma_t'>"
                                                     "<string name='filename' value='lumpy.vol'/></volume>"
                                                     "<float name='albedo' value='0.7'/>"
                                                     "<integer name='majorant_resolution_factor' value='2'/>",
                                                     6));
    image w = grad_mean_weighting(ctx, sc, 1, 1, 1);
    param *p = grad_param(sc, "smoke.sigma_t.data");
    /* The majorant stays as built while finite differences move voxels:
     * the paths then change smoothly with the density. Build it with room
     * for the perturbation. */
    medium *m = sc->media[0];
    m->majorant_factor = 1.3f;
    m->version++;
    REQUIRE_OK(ctx, scene_prepare(ctx, sc));
    m->majorants_frozen = 1;
    size_t block[8];
    for (int k = 0; k < 8; k++) {
        int64_t off = grid_voxel_offset(m->sigma_t_grid, 1 + (k & 1), 1 + ((k >> 1) & 1), 1 + (k >> 2));
        CHECK(off >= 0);
        block[k] = (size_t)off;
    }
    grad_entries e = {block, 8};
    grad_estimate f = grad_fd(ctx, sc, p, e, 0.5f, &w, 512, 24, 100);
    grad_estimate null = grad_adjoint(ctx, sc, p, e, &w, 64, 48, 5000, PBDR_GRAD_PRB, PBDR_DENSITY_NULL_COLLISION);
    grad_estimate poisson = grad_adjoint(ctx, sc, p, e, &w, 64, 48, 6000, PBDR_GRAD_PRB, PBDR_DENSITY_POISSON);
    grad_check("centre block, null collisions", "prb", null, "fd", f, 0.03, 0.10);
    grad_check("centre block, Poisson points", "prb", poisson, "fd", f, 0.03, 0.10);
    for (size_t c = 0; c < 3; c++)
        check_entry(ctx, sc, grad_param(sc, "smoke.albedo.value"), c, 0.03f, &w, 64, 8, 64, 8,
                    PBDR_DENSITY_NULL_COLLISION);
    image_free(&w);
    pbdr_scene_release(sc);
    pbdr_context_release(ctx);
}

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

/* G by central differences with common random numbers: n independent seeds
 * give a mean and its standard error. */
static void fd_projected(pbdr_context *ctx, pbdr_scene *sc, param *p, size_t index, float h, const image *w,
                         int spp, int n, double *mean, double *sem)
{
    double s = 0, s2 = 0;
    float v0 = p->data[index];
    for (int k = 0; k < n; k++) {
        p->data[index] = v0 + h;
        REQUIRE_OK(ctx, param_changed(ctx, p));
        image a = grad_render(ctx, sc, spp, 100 + k);
        p->data[index] = v0 - h;
        REQUIRE_OK(ctx, param_changed(ctx, p));
        image b = grad_render(ctx, sc, spp, 100 + k);
        double g = (image_dot(w, &a) - image_dot(w, &b)) / (2.0 * h);
        s += g;
        s2 += g * g;
        image_free(&a);
        image_free(&b);
    }
    p->data[index] = v0;
    REQUIRE_OK(ctx, param_changed(ctx, p));
    *mean = s / n;
    *sem = sqrt(fmax(s2 / n - *mean * *mean, 0) / n);
}

/* G by the adjoint pass: n independent seeds, mean and standard error, for
 * `count` parameter entries starting at index. */
static void adjoint_projected(pbdr_context *ctx, pbdr_scene *sc, param *p, size_t index, size_t count,
                              const image *w, int spp, int n, grad_method method, density_estimator density,
                              double *mean, double *sem, uint64_t *nonfinite)
{
    REQUIRE_OK(ctx, param_enable_grad(ctx, p));
    for (size_t c = 0; c < count; c++)
        mean[c] = sem[c] = 0;
    *nonfinite = 0;
    for (int k = 0; k < n; k++) {
        params_zero_grad(&sc->params);
        adjoint_options o = {.sensor = 0, .spp = spp, .seed = 5000 + k, .method = method, .density = density};
        adjoint_stats st;
        REQUIRE_OK(ctx, adjoint_render(ctx, sc, &o, w, &st));
        *nonfinite += st.nonfinite;
        for (size_t c = 0; c < count; c++) {
            double g = p->grad[index + c];
            mean[c] += g;
            sem[c] += g * g;
        }
    }
    for (size_t c = 0; c < count; c++) {
        mean[c] /= n;
        sem[c] = sqrt(fmax(sem[c] / n - mean[c] * mean[c], 0) / n);
    }
}

/* Asserts two estimates agree: |a - b| within k combined standard errors plus
 * a small relative slack, and that the value is clearly non-zero. */
static void check_agree(const char *what, double a, double sa, double b, double sb)
{
    double tol = 4.0 * sqrt(sa * sa + sb * sb) + 0.03 * fabs(b);
    printf("    %-34s adjoint %.6g +- %.2g   fd %.6g +- %.2g\n", what, a, sa, b, sb);
    CHECK_MSG(fabs(a - b) <= tol, "%s: adjoint %.6g vs finite differences %.6g (tolerance %.3g)", what, a, b, tol);
    CHECK_MSG(fabs(b) > 4.0 * sb, "%s: the finite difference %.3g is not resolved (sem %.3g)", what, b, sb);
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
    for (int n = 0; n < 2; n++) {
        param *p = grad_param(sc, names[n]);
        double a[3], sa[3];
        uint64_t nonfinite;
        adjoint_projected(ctx, sc, p, 0, 3, &w, 64, 8, GRAD_PRB, DENSITY_NULL_COLLISION, a, sa, &nonfinite);
        CHECK(nonfinite == 0);
        for (int c = 0; c < 3; c++) {
            double f, sf;
            fd_projected(ctx, sc, p, c, hs[n], &w, 64, 8, &f, &sf);
            char what[128];
            snprintf(what, sizeof what, "%s[%d]", names[n], c);
            check_agree(what, a[c], sa[c], f, sf);
        }
    }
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
    pbdr_scene *ts = grad_load_scene(ctx, medium_xml("<rgb name='sigma_t' value='1.5, 3, 5'/><float name='albedo' value='0.6'/>", 8));
    image T = grad_render(ctx, ts, 256, 1);
    pbdr_scene_release(ts);
    pbdr_scene *sc = grad_load_scene(ctx, medium_xml("<rgb name='sigma_t' value='3, 2, 2.5'/><rgb name='albedo' value='0.8, 0.7, 0.9'/>", 8));
    image w = grad_weighting(ctx, sc, &T, 64);
    const char *names[] = {"smoke.sigma_t.value", "smoke.albedo.value", "smoke.scale"};
    const float hs[] = {0.3f, 0.03f, 0.1f};
    const int counts[] = {3, 3, 1};
    for (int n = 0; n < 3; n++) {
        param *p = grad_param(sc, names[n]);
        double a[3], sa[3];
        uint64_t nonfinite;
        adjoint_projected(ctx, sc, p, 0, (size_t)counts[n], &w, 64, 8, GRAD_PRB, DENSITY_NULL_COLLISION, a, sa,
                          &nonfinite);
        CHECK(nonfinite == 0);
        for (int c = 0; c < counts[n]; c++) {
            double f, sf;
            fd_projected(ctx, sc, p, (size_t)c, hs[n], &w, 256, 8, &f, &sf);
            char what[128];
            snprintf(what, sizeof what, "%s[%d]", names[n], c);
            check_agree(what, a[c], sa[c], f, sf);
        }
    }
    image_free(&T);
    image_free(&w);
    pbdr_scene_release(sc);
    pbdr_context_release(ctx);
}

static double lumpy(int x, int y, int z) { return 1.0 + 1.5 * ((x * 7 + y * 3 + z * 5) % 4); }
static double lumpy_target(int x, int y, int z) { return 3.5 - 0.8 * ((x + 2 * y + z) % 3); }

/* Voxel gradients of a coarse 4^3 grid (each voxel matters), for both
 * density estimators. */
static void grid_voxel_check(const char *grid_file, density_estimator density, int check_albedo)
{
    pbdr_context *ctx = test_context(0);
    grad_write_vol(ctx, "target.vol", 4, lumpy_target);
    const char *body = "<volume type='gridvolume' name='sigma_t'><string name='filename' value='%s'/></volume>"
                       "<float name='albedo' value='0.7'/><integer name='majorant_resolution_factor' value='2'/>";
    char tb[1024], cb[1024];
    snprintf(tb, sizeof tb, body, "target.vol");
    snprintf(cb, sizeof cb, body, grid_file);
    pbdr_scene *ts = grad_load_scene(ctx, medium_xml(tb, 6));
    image T = grad_render(ctx, ts, 256, 1);
    pbdr_scene_release(ts);
    pbdr_scene *sc = grad_load_scene(ctx, medium_xml(cb, 6));
    image w = grad_weighting(ctx, sc, &T, 64);
    param *p = grad_param(sc, "smoke.sigma_t.data");
    /* The majorant stays as built while finite differences move a voxel:
     * the paths then change smoothly with the density. Build it with room
     * for the perturbation. */
    medium *m = sc->media[0];
    m->majorant_factor = 1.3f;
    m->version++;
    REQUIRE_OK(ctx, scene_prepare(ctx, sc));
    m->majorants_frozen = 1;
    const grid *g = m->sigma_t_grid;
    const int voxels[3][3] = {{1, 1, 1}, {2, 1, 2}, {1, 2, 2}};
    for (int v = 0; v < 3; v++) {
        int64_t off = grid_voxel_offset(g, voxels[v][0], voxels[v][1], voxels[v][2]);
        CHECK(off >= 0);
        double a, sa, f, sf;
        uint64_t nonfinite;
        adjoint_projected(ctx, sc, p, (size_t)off, 1, &w, 64, 8, GRAD_PRB, density, &a, &sa, &nonfinite);
        CHECK(nonfinite == 0);
        fd_projected(ctx, sc, p, (size_t)off, 0.5f, &w, 512, 8, &f, &sf);
        char what[128];
        snprintf(what, sizeof what, "voxel (%d,%d,%d) %s", voxels[v][0], voxels[v][1], voxels[v][2],
                 density == DENSITY_DIFF_RATIO ? "drt" : "null");
        check_agree(what, a, sa, f, sf);
    }
    if (check_albedo) {
        param *pa = grad_param(sc, "smoke.albedo.value");
        double a[3], sa[3];
        uint64_t nonfinite;
        adjoint_projected(ctx, sc, pa, 0, 3, &w, 64, 8, GRAD_PRB, density, a, sa, &nonfinite);
        for (int c = 0; c < 3; c++) {
            double f, sf;
            fd_projected(ctx, sc, pa, (size_t)c, 0.03f, &w, 64, 8, &f, &sf);
            check_agree("albedo", a[c], sa[c], f, sf);
        }
    }
    image_free(&T);
    image_free(&w);
    pbdr_scene_release(sc);
    pbdr_context_release(ctx);
}

TEST(grad_prb_grid_voxels_null_collision)
{
    if (test_sanitized())
        test_skip("statistical, minutes under ASan; its code paths run in the other tests (scripts/test)");
    pbdr_context *ctx = test_context(0);
    grad_write_vol(ctx, "lumpy.vol", 4, lumpy);
    pbdr_context_release(ctx);
    grid_voxel_check("lumpy.vol", DENSITY_NULL_COLLISION, 1);
}

TEST(grad_prb_grid_voxels_differential_ratio_tracking)
{
    if (test_sanitized())
        test_skip("statistical, minutes under ASan; its code paths run in the other tests (scripts/test)");
    pbdr_context *ctx = test_context(0);
    grad_write_vol(ctx, "lumpy.vol", 4, lumpy);
    pbdr_context_release(ctx);
    grid_voxel_check("lumpy.vol", DENSITY_DIFF_RATIO, 0);
}

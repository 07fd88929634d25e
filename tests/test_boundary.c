/* Boundary (visibility) derivatives of vertex positions, by edge sampling.
 *
 * Each check moves a whole mesh along a motion field v (translation,
 * rotation, scaling) and compares sum_i grad_i . v_i, from the adjoint pass,
 * with the central finite difference of G = sum_p w_p I_p along v (the same
 * seed on both sides: common random numbers), w a smooth pixel weighting.
 * The scenes are built so that the interior term is zero (an emitter of
 * constant radiance under a constant environment, a static receiver), which
 * makes the boundary term the whole answer: with it switched off the
 * gradient is exactly zero, which is wrong by 100 %. */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "adjoint/adjoint.h"
#include "adjoint/fd.h"
#include "core/image.h"
#include "core/params.h"
#include "grad_util.h"
#include "pbdr.h"
#include "test.h"
#include "transport/camera.h"
#include "transport/scene.h"

typedef enum motion { MOVE_TRANSLATE, MOVE_LIFT, MOVE_ROTATE_Z, MOVE_ROTATE_Y, MOVE_SCALE, MOVE_STRETCH } motion;

/* The velocity of vertex p under a motion about centre c. */
static vec3 motion_velocity(motion m, vec3 p, vec3 c)
{
    /* Rotations about an axis off the centroid, so they also shift the mesh. */
    vec3 r = m == MOVE_SCALE || m == MOVE_STRETCH ? vsub(p, c) : vsub(p, vadd(c, v3(-1.2f, 0.9f, 0.1f)));
    switch (m) {
    case MOVE_TRANSLATE:
        return v3(1.f, 0.6f, 0.2f);
    case MOVE_LIFT: /* up, along a floor's normal */
        return v3(0.f, 1.f, 0.f);
    case MOVE_ROTATE_Z:
        return vcross(v3(0, 0, 1), r);
    case MOVE_ROTATE_Y:
        return vcross(v3(0, 1, 0), r);
    case MOVE_SCALE:
        return r;
    case MOVE_STRETCH: /* not rigid: normals turn by different amounts */
        return v3(r.x, 0.f, -0.5f * r.z);
    }
    return v3s(0.f);
}

/* A smooth pixel weighting (no edges of its own). */
static image smooth_weighting(pbdr_context *ctx, const pbdr_scene *sc)
{
    const sensor *s = &sc->sensors[0];
    image w;
    REQUIRE_OK(ctx, image_alloc(ctx, &w, s->crop_w, s->crop_h, 3));
    for (int y = 0; y < s->crop_h; y++)
        for (int x = 0; x < s->crop_w; x++) {
            float u = (x + 0.5f) / s->crop_w, v = (y + 0.5f) / s->crop_h;
            float *p = w.data + 3 * ((size_t)y * s->crop_w + x);
            /* Signed, so that a moving outline's gains on one side and
             * losses on the other add up instead of cancelling. */
            p[0] = 2.f * u - 1.f + 0.2f;
            p[1] = 2.f * v - 1.f;
            p[2] = u - v * v;
        }
    return w;
}

typedef struct motion_check {
    double adjoint, fd;
} motion_check;

/* The mesh's centroid. */
static vec3 mesh_centre(const param *p)
{
    vec3 c = v3s(0.f);
    size_t n = p->size / 3;
    for (size_t i = 0; i < n; i++)
        c = vadd(c, v3(p->data[3 * i], p->data[3 * i + 1], p->data[3 * i + 2]));
    return vscale(c, 1.f / (float)n);
}

static double weighted_render(pbdr_context *ctx, pbdr_scene *sc, const image *w, int spp, uint64_t seed)
{
    image I = grad_render(ctx, sc, spp, seed);
    double g = image_dot(&I, w);
    image_free(&I);
    return g;
}

/* Adjoint and finite-difference derivative of G along motion m of mesh `name`. */
static motion_check check_motion(pbdr_context *ctx, pbdr_scene *sc, const char *name, motion m, int spp,
                                 int edge_spp, int fd_spp, float h, int boundary)
{
    param *p = grad_param(sc, name);
    REQUIRE_OK(ctx, param_enable_grad(ctx, p));
    params_zero_grad(&sc->params);
    image w = smooth_weighting(ctx, sc);
    vec3 c = mesh_centre(p);
    size_t n = p->size / 3;
    float *v = malloc(p->size * sizeof *v), *orig = malloc(p->size * sizeof *orig);
    memcpy(orig, p->data, p->size * sizeof *orig);
    for (size_t i = 0; i < n; i++) {
        vec3 vel = motion_velocity(m, v3(orig[3 * i], orig[3 * i + 1], orig[3 * i + 2]), c);
        v[3 * i] = vel.x, v[3 * i + 1] = vel.y, v[3 * i + 2] = vel.z;
    }
    adjoint_options ao = {.sensor = 0, .spp = spp, .seed = 7, .no_boundary = !boundary, .boundary_spp = edge_spp};
    adjoint_stats st;
    REQUIRE_OK(ctx, adjoint_render(ctx, sc, &ao, &w, &st));
    CHECK_MSG(st.nonfinite == 0, "%llu non-finite contributions", (unsigned long long)st.nonfinite);
    motion_check r = {0, 0};
    for (size_t i = 0; i < p->size; i++) {
        CHECK(isfinite(p->grad[i]));
        r.adjoint += (double)p->grad[i] * v[i];
    }
    double G[2];
    for (int side = 0; side < 2; side++) {
        float s = side ? -h : h;
        for (size_t i = 0; i < p->size; i++)
            p->data[i] = orig[i] + s * v[i];
        REQUIRE_OK(ctx, param_changed(ctx, p));
        G[side] = weighted_render(ctx, sc, &w, fd_spp, 99);
    }
    memcpy(p->data, orig, p->size * sizeof *orig);
    REQUIRE_OK(ctx, param_changed(ctx, p));
    r.fd = (G[0] - G[1]) / (2.0 * h);
    free(v);
    free(orig);
    image_free(&w);
    return r;
}

/* Checks the adjoint derivative along m against the finite difference: the
 * difference must be resolved, and the two within a relative tol. */
static motion_check expect_match(pbdr_context *ctx, pbdr_scene *sc, const char *name, motion m, int spp,
                                 int edge_spp, int fd_spp, float h, double tol, const char *what)
{
    motion_check r = check_motion(ctx, sc, name, m, spp, edge_spp, fd_spp, h, 1);
    fprintf(stderr, "%s: adjoint %.6g fd %.6g\n", what, r.adjoint, r.fd);
    CHECK_MSG(fabs(r.fd) > 1e-3, "%s: the finite difference %.3g does not resolve the motion", what, r.fd);
    CHECK_MSG(fabs(r.adjoint - r.fd) <= tol * fabs(r.fd), "%s: adjoint %.6g vs finite differences %.6g", what,
              r.adjoint, r.fd);
    return r;
}

/* Without the boundary term the same derivative is wrong by more than 50 %. */
static void expect_wrong_without_boundary(pbdr_context *ctx, pbdr_scene *sc, const char *name, motion m, int spp,
                                          float h, const motion_check *with)
{
    motion_check off = check_motion(ctx, sc, name, m, spp, 0, spp, h, 0);
    CHECK_MSG(fabs(off.adjoint - with->fd) > 0.5 * fabs(with->fd), "without the boundary term: %.6g vs %.6g",
              off.adjoint, with->fd);
}

/* An emissive quad (constant radiance, front side towards the camera) over a
 * constant environment: its vertices change the image only through its
 * outline. */
static const char *primary_scene =
    "<scene version='3.0.0'>"
    "<integrator type='path'><integer name='max_depth' value='3'/></integrator>"
    "<sensor type='perspective'><float name='fov' value='40'/>"
    " <transform name='to_world'><lookat origin='0,0,-4' target='0,0,0' up='0,1,0'/></transform>"
    " <film type='hdrfilm'><integer name='width' value='48'/><integer name='height' value='40'/>"
    "  <rfilter type='box'/></film></sensor>"
    "<emitter type='constant'><rgb name='radiance' value='0.2'/></emitter>"
    "<shape type='rectangle' id='quad'>"
    " <transform name='to_world'><scale value='0.6,0.45,1'/><rotate z='1' angle='20'/>"
    "  <rotate y='1' angle='180'/><translate value='0.1,0,0'/></transform>"
    " <emitter type='area'><rgb name='radiance' value='1.5,1.0,0.6'/></emitter></shape>"
    "</scene>";

static void check_primary(motion m, float h)
{
    pbdr_context *ctx = test_context(0);
    pbdr_scene *sc = grad_load_scene(ctx, primary_scene);
    motion_check r = expect_match(ctx, sc, "quad.vertex_positions", m, 32, 0, 1024, h, 0.1, "primary visibility");
    expect_wrong_without_boundary(ctx, sc, "quad.vertex_positions", m, 16, h, &r);
    pbdr_scene_release(sc);
    pbdr_context_release(ctx);
}

/* Steps of a few hundredths: each finite difference must see many samples
 * change sides (a box-filtered Monte Carlo image is piecewise constant in
 * the vertex positions), and G is smooth at that scale. */
TEST(boundary_primary_translate) { check_primary(MOVE_TRANSLATE, 0.05f); }
TEST(boundary_primary_rotate_in_plane) { check_primary(MOVE_ROTATE_Z, 0.05f); }
TEST(boundary_primary_rotate_out_of_plane) { check_primary(MOVE_ROTATE_Y, 0.08f); }
TEST(boundary_primary_scale) { check_primary(MOVE_SCALE, 0.05f); }

/* The quad's left edge in the plane through the camera and its optical
 * axis: its image runs exactly along a pixel boundary (the film's middle
 * column). Edge samples there count for the pixel the film gives such a
 * point to (an open-ended box filter gave them to none: the edge's share
 * was lost). */
TEST(boundary_primary_edge_on_a_pixel_boundary)
{
    pbdr_context *ctx = test_context(0);
    pbdr_scene *sc = grad_load_scene(ctx,
        "<scene version='3.0.0'>"
        "<sensor type='perspective'><float name='fov' value='40'/>"
        " <transform name='to_world'><lookat origin='0,0,-4' target='0,0,0' up='0,1,0'/></transform>"
        " <film type='hdrfilm'><integer name='width' value='48'/><integer name='height' value='40'/>"
        "  <rfilter type='box'/></film></sensor>"
        "<emitter type='constant'><rgb name='radiance' value='0.2'/></emitter>"
        "<shape type='rectangle' id='quad'>"
        " <transform name='to_world'><scale value='0.6,0.45,1'/><rotate y='1' angle='180'/>"
        "  <translate value='0.6,0.1,0'/></transform>"
        " <emitter type='area'><rgb name='radiance' value='1.5,1.0,0.6'/></emitter></shape>"
        "</scene>");
    const param *p = grad_param(sc, "quad.vertex_positions");
    int on_axis = 0;
    for (size_t i = 0; i < p->size / 3; i++)
        on_axis += p->data[3 * i] == 0.f;
    CHECK_MSG(on_axis == 2, "%d vertices at x = 0", on_axis);
    expect_match(ctx, sc, "quad.vertex_positions", MOVE_TRANSLATE, 32, 0, 1024, 0.05f, 0.1,
                 "edge on a pixel boundary");
    pbdr_scene_release(sc);
    pbdr_context_release(ctx);
}

/* A cube emitter turned to show three faces: its outline is made of
 * silhouette edges of the welded mesh (Mitsuba's cube has a copy of each
 * corner per face), its inner creases carry no jump. */
TEST(boundary_primary_cube_silhouette)
{
    pbdr_context *ctx = test_context(0);
    pbdr_scene *sc = grad_load_scene(ctx,
        "<scene version='3.0.0'>"
        "<sensor type='perspective'><float name='fov' value='40'/>"
        " <transform name='to_world'><lookat origin='0,0,-4' target='0,0,0' up='0,1,0'/></transform>"
        " <film type='hdrfilm'><integer name='width' value='40'/><integer name='height' value='40'/>"
        "  <rfilter type='box'/></film></sensor>"
        "<emitter type='constant'><rgb name='radiance' value='0.2'/></emitter>"
        "<shape type='cube' id='box'>"
        " <transform name='to_world'><scale value='0.5'/><rotate y='1' angle='35'/><rotate x='1' angle='25'/></transform>"
        " <emitter type='area'><rgb name='radiance' value='1.2,0.9,0.5'/></emitter></shape>"
        "</scene>");
    expect_match(ctx, sc, "box.vertex_positions", MOVE_SCALE, 32, 0, 1024, 0.05f, 0.1, "cube scale");
    expect_match(ctx, sc, "box.vertex_positions", MOVE_ROTATE_Y, 32, 0, 1024, 0.08f, 0.1, "cube rotate");
    pbdr_scene_release(sc);
    pbdr_context_release(ctx);
}

/* Shadows. A floor lit by a small area light; an occluding cube between
 * them, above and behind the camera's field of view, so the camera never
 * sees it: only its shadow tells its position. Silhouette-guided projective
 * methods that look for edges in the camera's view (Mitsuba 3's projective
 * integrators) find nothing to sample here and return zero; the shadow
 * boundary term samples edges as seen from the shading points. The blocker
 * is black, so that its shadow is all it changes (the interior term of
 * light reflected off a moving surface is not part of this check). */
static const char *shadow_scene =
    "<scene version='3.0.0'>"
    "<integrator type='path'><integer name='max_depth' value='3'/></integrator>"
    "<sensor type='perspective'><float name='fov' value='30'/>"
    " <transform name='to_world'><lookat origin='0,1.2,-3' target='0,0,0' up='0,1,0'/></transform>"
    " <film type='hdrfilm'><integer name='width' value='40'/><integer name='height' value='32'/>"
    "  <rfilter type='box'/></film></sensor>"
    "<shape type='rectangle' id='floor'>"
    " <transform name='to_world'><scale value='3'/><rotate x='1' angle='-90'/></transform>"
    " <bsdf type='diffuse'><rgb name='reflectance' value='0.7'/></bsdf></shape>"
    "<shape type='rectangle' id='light'>"
    " <transform name='to_world'><scale value='0.4'/><rotate x='1' angle='90'/><translate value='0,3,0.3'/></transform>"
    " <emitter type='area'><rgb name='radiance' value='12'/></emitter></shape>"
    "<shape type='cube' id='blocker'>"
    " <transform name='to_world'><scale value='0.18'/><rotate y='1' angle='30'/><translate value='0.1,1.6,0.2'/></transform>"
    " <bsdf type='diffuse'><rgb name='reflectance' value='0.0'/></bsdf></shape>"
    "</scene>";

/* The blocker is outside the camera's view: every vertex projects off the film. */
static void check_unseen(pbdr_context *ctx, pbdr_scene *sc, const char *name)
{
    param *p = grad_param(sc, name);
    const sensor *s = &sc->sensors[0];
    mat4 to_camera;
    CHECK(mat4_inverse(&s->to_world, &to_camera));
    for (size_t i = 0; i < p->size / 3; i++) {
        float fx, fy;
        vec3 v = v3(p->data[3 * i], p->data[3 * i + 1], p->data[3 * i + 2]);
        int front = camera_project(s, &to_camera, v, &fx, &fy);
        CHECK_MSG(!front || fx < 0 || fy < 0 || fx > s->width || fy > s->height,
                  "vertex %zu of %s is in view at (%g, %g)", i, name, fx, fy);
    }
    (void)ctx;
}

static void check_shadow(motion m, float h)
{
    pbdr_context *ctx = test_context(0);
    pbdr_scene *sc = grad_load_scene(ctx, shadow_scene);
    check_unseen(ctx, sc, "blocker.vertex_positions");
    /* One edge sample per shading point rarely finds one of the few edges
     * that shadow the light: 1024 boundary samples per pixel (2.5 s). */
    motion_check r =
        expect_match(ctx, sc, "blocker.vertex_positions", m, 16, 1024, 1024, h, 0.1, "shadow of the unseen blocker");
    expect_wrong_without_boundary(ctx, sc, "blocker.vertex_positions", m, 8, h, &r);
    pbdr_scene_release(sc);
    pbdr_context_release(ctx);
}

TEST(boundary_shadow_unseen_translate) { check_shadow(MOVE_TRANSLATE, 0.05f); }
TEST(boundary_shadow_unseen_rotate) { check_shadow(MOVE_ROTATE_Y, 0.1f); }
TEST(boundary_shadow_unseen_scale) { check_shadow(MOVE_SCALE, 0.1f); }

/* The same unseen blocker under a point light and under a sun: the shadow's
 * outline has no extent in the directions a shading point integrates over,
 * so its term is sampled from the light (the whole answer here: the blocker
 * is black and out of view). */
static char *delta_shadow_scene(const char *light)
{
    const char *area = strstr(shadow_scene, "<shape type='rectangle' id='light'>");
    const char *end = strstr(area, "</shape>") + strlen("</shape>");
    size_t n = strlen(shadow_scene) + strlen(light) + 1;
    char *text = malloc(n);
    snprintf(text, n, "%.*s%s%s", (int)(area - shadow_scene), shadow_scene, light, end);
    return text;
}

static void check_delta_shadow(const char *light, motion m, float h, const char *what)
{
    pbdr_context *ctx = test_context(0);
    char *text = delta_shadow_scene(light);
    pbdr_scene *sc = grad_load_scene(ctx, text);
    free(text);
    check_unseen(ctx, sc, "blocker.vertex_positions");
    motion_check r = expect_match(ctx, sc, "blocker.vertex_positions", m, 16, 64, 256, h, 0.05, what);
    expect_wrong_without_boundary(ctx, sc, "blocker.vertex_positions", m, 4, h, &r);
    pbdr_scene_release(sc);
    pbdr_context_release(ctx);
}

static const char *point_light =
    "<emitter type='point'><point name='position' value='0.1,3,0.3'/><rgb name='intensity' value='20'/></emitter>";
static const char *sun =
    "<emitter type='directional'><vector name='direction' value='0.2,-1,0.3'/><rgb name='irradiance' value='2'/></emitter>";

TEST(boundary_point_light_shadow_translate) { check_delta_shadow(point_light, MOVE_TRANSLATE, 0.05f, "point-light shadow, translate"); }
TEST(boundary_point_light_shadow_rotate) { check_delta_shadow(point_light, MOVE_ROTATE_Y, 0.05f, "point-light shadow, rotate"); }
TEST(boundary_point_light_shadow_scale) { check_delta_shadow(point_light, MOVE_SCALE, 0.1f, "point-light shadow, scale"); }
TEST(boundary_sun_shadow_translate) { check_delta_shadow(sun, MOVE_TRANSLATE, 0.05f, "sun shadow, translate"); }
TEST(boundary_sun_shadow_scale) { check_delta_shadow(sun, MOVE_SCALE, 0.1f, "sun shadow, scale"); }

/* Spot and projector lights are point-like too: the shadow's outline is
 * mapped through their rays the same way, its contrast the light's falloff
 * or image where the shadow falls (here well inside the beam). */
static const char *spot =
    "<emitter type='spot'><rgb name='intensity' value='20'/><float name='cutoff_angle' value='50'/>"
    "<float name='beam_width' value='30'/><transform name='to_world'>"
    "<lookat origin='0.1,3,0.3' target='0.1,0,0.3' up='0,0,1'/></transform></emitter>";
static const char *projector =
    "<emitter type='projector'><float name='fov' value='70'/><float name='scale' value='6'/>"
    "<texture name='irradiance' type='bitmap'><string name='filename' value='slide.exr'/></texture>"
    "<transform name='to_world'><lookat origin='0.1,3,0.3' target='0.1,0,0.3' up='0,0,1'/></transform></emitter>";

TEST(boundary_spot_shadow_translate) { check_delta_shadow(spot, MOVE_TRANSLATE, 0.05f, "spot shadow, translate"); }

TEST(boundary_projector_shadow_rotate)
{
    /* a smooth image, black along its border */
    pbdr_context *ctx = test_context(0);
    image img;
    REQUIRE_OK(ctx, image_alloc(ctx, &img, 24, 20, 3));
    for (int y = 0; y < 20; y++)
        for (int x = 0; x < 24; x++)
            for (int c = 0; c < 3; c++) {
                double u = (x + 0.5) / 24, v = (y + 0.5) / 20;
                int border = x == 0 || y == 0 || x == 23 || y == 19;
                double f = (0.5 + 0.3 * sin(4.0 * u + c) * cos(3.0 * v)) * sin(M_PI * u) * sin(M_PI * v);
                img.data[3 * (y * 24 + x) + c] = border ? 0.f : (float)f;
            }
    REQUIRE_OK(ctx, image_write(ctx, test_path("slide.exr"), &img));
    image_free(&img);
    pbdr_context_release(ctx);
    check_delta_shadow(projector, MOVE_ROTATE_Y, 0.05f, "projector shadow, rotate");
}

/* text with its first `from` replaced by `to` (malloc'ed). */
static char *replace_once(char *text, const char *from, const char *to)
{
    char *at = strstr(text, from);
    size_t n = strlen(text) - strlen(from) + strlen(to) + 1;
    char *out = malloc(n);
    snprintf(out, n, "%.*s%s%s", (int)(at - text), text, to, at + strlen(from));
    free(text);
    return out;
}

/* A grey cube in view above the floor under a point light, seen from above:
 * its outline on the film, its shadow's outline and its turning faces all
 * move (little light reaches it from the floor, whose part the interior
 * term leaves out: see boundary.c). */
static void check_visible_blocker(motion m, float h, const char *what)
{
    pbdr_context *ctx = test_context(0);
    char *text = delta_shadow_scene(point_light);
    text = replace_once(text, "value='0.0'", "value='0.5'");
    text = replace_once(text, "origin='0,1.2,-3' target='0,0,0'", "origin='0,3.5,-2.5' target='0,0.6,0'");
    text = replace_once(text, "value='30'", "value='50'");
    pbdr_scene *sc = grad_load_scene(ctx, text);
    free(text);
    /* (Translating it changes this weighting by 2.0 out of terms of +-50:
     * resolving that takes ~10^5 finite-difference samples per pixel.) */
    expect_match(ctx, sc, "blocker.vertex_positions", m, 32, 64, 512, h, 0.1, what);
    pbdr_scene_release(sc);
    pbdr_context_release(ctx);
}

TEST(boundary_point_light_visible_blocker_rotate) { check_visible_blocker(MOVE_ROTATE_Y, 0.05f, "visible blocker, point light, rotate"); }

/* A diffuse cube under a sun: turning it changes both its outline (the
 * boundary term, with jumps at the creases between faces lit differently)
 * and the shading of each face (the interior term: the normals turn with
 * the triangles). */
TEST(boundary_shaded_cube_rotation)
{
    pbdr_context *ctx = test_context(0);
    pbdr_scene *sc = grad_load_scene(ctx,
        "<scene version='3.0.0'>"
        "<integrator type='path'><integer name='max_depth' value='3'/></integrator>"
        "<sensor type='perspective'><float name='fov' value='40'/>"
        " <transform name='to_world'><lookat origin='0,0,-4' target='0,0,0' up='0,1,0'/></transform>"
        " <film type='hdrfilm'><integer name='width' value='40'/><integer name='height' value='40'/>"
        "  <rfilter type='box'/></film></sensor>"
        "<emitter type='constant'><rgb name='radiance' value='0.1'/></emitter>"
        "<emitter type='directional'><vector name='direction' value='0.5,-1,0.8'/><rgb name='irradiance' value='3'/></emitter>"
        "<shape type='cube' id='box'>"
        " <transform name='to_world'><scale value='0.6'/><rotate y='1' angle='35'/><rotate x='1' angle='25'/></transform>"
        " <bsdf type='diffuse'><rgb name='reflectance' value='0.8,0.6,0.4'/></bsdf></shape>"
        "</scene>");
    motion_check full = check_motion(ctx, sc, "box.vertex_positions", MOVE_ROTATE_Z, 32, 0, 1024, 0.05f, 1);
    motion_check interior = check_motion(ctx, sc, "box.vertex_positions", MOVE_ROTATE_Z, 32, 0, 16, 0.05f, 0);
    fprintf(stderr, "shaded cube rotate: adjoint %.6g (interior %.6g) fd %.6g\n", full.adjoint, interior.adjoint,
            full.fd);
    CHECK_MSG(fabs(full.fd) > 1e-3, "the finite difference %.3g does not resolve the motion", full.fd);
    CHECK_MSG(fabs(full.adjoint - full.fd) <= 0.1 * fabs(full.fd), "adjoint %.6g vs finite differences %.6g",
              full.adjoint, full.fd);
    /* Both terms matter here: neither alone is within 10 %. */
    CHECK_MSG(fabs(interior.adjoint - full.fd) > 0.1 * fabs(full.fd), "interior only: %.6g vs %.6g",
              interior.adjoint, full.fd);
    CHECK_MSG(fabs(interior.adjoint) > 0.05 * fabs(full.fd), "the interior term %.6g is negligible", interior.adjoint);
    pbdr_scene_release(sc);
    pbdr_context_release(ctx);
}

/* The interior term alone: a plane filling the view (its edges out of
 * sight) turning under a sun changes only its shading. */
TEST(boundary_interior_turning_plane)
{
    pbdr_context *ctx = test_context(0);
    pbdr_scene *sc = grad_load_scene(ctx,
        "<scene version='3.0.0'>"
        "<integrator type='path'><integer name='max_depth' value='3'/></integrator>"
        "<sensor type='perspective'><float name='fov' value='40'/>"
        " <transform name='to_world'><lookat origin='0,0,-4' target='0,0,0' up='0,1,0'/></transform>"
        " <film type='hdrfilm'><integer name='width' value='40'/><integer name='height' value='40'/>"
        "  <rfilter type='box'/></film></sensor>"
        "<emitter type='directional'><vector name='direction' value='0.5,-1,0.8'/><rgb name='irradiance' value='3'/></emitter>"
        "<shape type='rectangle' id='quad'>"
        " <transform name='to_world'><scale value='5'/><rotate y='1' angle='180'/></transform>"
        " <bsdf type='diffuse'><rgb name='reflectance' value='0.8,0.6,0.4'/></bsdf></shape>"
        "</scene>");
    expect_match(ctx, sc, "quad.vertex_positions", MOVE_ROTATE_Y, 16, 0, 64, 0.02f, 0.05, "turning plane");
    pbdr_scene_release(sc);
    pbdr_context_release(ctx);
}

/* Degenerate geometry: a zero-area triangle, a triangle with two coincident
 * vertices, an edge pointing straight at the camera (its image is a point),
 * a triangle reaching behind the camera and across the image border, open
 * boundaries everywhere. The boundary terms must stay finite. */
TEST(boundary_degenerate_geometry)
{
    pbdr_context *ctx = test_context(0);
    const char *obj =
        "v -0.5 -0.5 0\nv 0.5 -0.5 0\nv 0 0.5 0\n"          /* an ordinary triangle */
        "v -1 0 0.5\nv 0 0 0.5\nv 1 0 0.5\n"                /* collinear: zero area */
        "v 0.3 0.3 -0.2\nv 0.3 0.3 -0.2\nv 0.6 0.2 -0.2\n"  /* two coincident vertices */
        "v 0 0 -2\nv 0 0 -1\nv 0.2 0.1 -1\n"                /* edge 10-11 along the optical axis */
        "v -3 -1 -6\nv 3 -1 -6\nv 0 -1 3\n"                 /* behind the camera and across the border */
        "f 1 2 3\nf 4 5 6\nf 7 8 9\nf 10 11 12\nf 13 14 15\n";
    test_write_bytes(test_path("degenerate.obj"), obj, strlen(obj));
    pbdr_scene *sc = grad_load_scene(ctx,
        "<scene version='3.0.0'>"
        "<sensor type='perspective'><float name='fov' value='50'/>"
        " <transform name='to_world'><lookat origin='0,0,-4' target='0,0,0' up='0,1,0'/></transform>"
        " <film type='hdrfilm'><integer name='width' value='32'/><integer name='height' value='24'/>"
        "  <rfilter type='gaussian'/></film></sensor>"
        "<emitter type='constant'><rgb name='radiance' value='0.3'/></emitter>"
        "<shape type='rectangle' id='light'><transform name='to_world'><scale value='0.5'/>"
        "  <rotate x='1' angle='90'/><translate value='0,2,0'/></transform>"
        " <emitter type='area'><rgb name='radiance' value='5'/></emitter></shape>"
        "<shape type='obj' id='junk'><string name='filename' value='degenerate.obj'/>"
        " <bsdf type='twosided'><bsdf type='diffuse'/></bsdf></shape>"
        /* delta lights: one at a vertex, one along the optical-axis edge; a
         * receiver behind, seen edge-on by the sun */
        "<emitter type='point'><point name='position' value='0,0.5,0'/><rgb name='intensity' value='2'/></emitter>"
        "<emitter type='directional'><vector name='direction' value='0,0,1'/><rgb name='irradiance' value='1'/></emitter>"
        "<shape type='rectangle'><transform name='to_world'><scale value='4'/><translate value='0,0,2'/></transform>"
        " <bsdf type='diffuse'/></shape>"
        "<shape type='rectangle'><transform name='to_world'><scale value='4'/><rotate y='1' angle='90'/>"
        "  <translate value='1.5,0,0'/></transform><bsdf type='diffuse'/></shape>"
        "</scene>");
    param *p = grad_param(sc, "junk.vertex_positions");
    REQUIRE_OK(ctx, param_enable_grad(ctx, p));
    image w = smooth_weighting(ctx, sc);
    adjoint_options ao = {.sensor = 0, .spp = 8, .seed = 3};
    adjoint_stats st;
    REQUIRE_OK(ctx, adjoint_render(ctx, sc, &ao, &w, &st));
    CHECK_MSG(st.nonfinite == 0, "%llu non-finite contributions", (unsigned long long)st.nonfinite);
    double norm = 0;
    for (size_t i = 0; i < p->size; i++) {
        CHECK_MSG(isfinite(p->grad[i]), "gradient %zu is %g", i, p->grad[i]);
        norm += fabs(p->grad[i]);
    }
    CHECK_MSG(norm > 0, "the ordinary triangle's outline gave no gradient");
    /* A non-finite vertex written through the registry is refused. */
    float saved = p->data[0];
    p->data[0] = NAN;
    CHECK(param_changed(ctx, p) != PBDR_OK);
    p->data[0] = saved;
    REQUIRE_OK(ctx, param_changed(ctx, p));
    image_free(&w);
    pbdr_scene_release(sc);
    pbdr_context_release(ctx);
}

/* volpath: the emissive quad in front of a scattering medium (a box of
 * homogeneous fog behind it, lit by the sky): both sides of each edge are
 * evaluated with the volumetric walk. */
TEST(boundary_primary_in_front_of_medium)
{
    pbdr_context *ctx = test_context(0);
    pbdr_scene *sc = grad_load_scene(ctx,
        "<scene version='3.0.0'>"
        "<integrator type='volpath'><integer name='max_depth' value='4'/></integrator>"
        "<sensor type='perspective'><float name='fov' value='40'/>"
        " <transform name='to_world'><lookat origin='0,0,-4' target='0,0,0' up='0,1,0'/></transform>"
        " <film type='hdrfilm'><integer name='width' value='40'/><integer name='height' value='32'/>"
        "  <rfilter type='box'/></film></sensor>"
        "<emitter type='constant'><rgb name='radiance' value='0.5'/></emitter>"
        "<shape type='cube'><transform name='to_world'><scale value='1.5,1.5,0.5'/><translate value='0,0,1.2'/></transform>"
        " <bsdf type='null'/>"
        " <medium type='homogeneous' name='interior'><rgb name='albedo' value='0.9'/>"
        "  <float name='sigma_t' value='1.5'/></medium></shape>"
        "<shape type='rectangle' id='quad'>"
        " <transform name='to_world'><scale value='0.6,0.45,1'/><rotate z='1' angle='20'/>"
        "  <rotate y='1' angle='180'/></transform>"
        " <emitter type='area'><rgb name='radiance' value='1.5,1.0,0.6'/></emitter></shape>"
        "</scene>");
    expect_match(ctx, sc, "quad.vertex_positions", MOVE_TRANSLATE, 16, 0, 256, 0.05f, 0.1, "volpath translate");
    pbdr_scene_release(sc);
    pbdr_context_release(ctx);
}

/* The hit point slides with its surface: a plane filling the view under a
 * point light close to it, moved along its normal and sideways, changes its
 * shading through the distances and angles to the light. */
TEST(boundary_interior_moving_point_light)
{
    pbdr_context *ctx = test_context(0);
    pbdr_scene *sc = grad_load_scene(ctx,
        "<scene version='3.0.0'>"
        "<integrator type='path'><integer name='max_depth' value='2'/></integrator>"
        "<sensor type='perspective'><float name='fov' value='40'/>"
        " <transform name='to_world'><lookat origin='0,0,-4' target='0,0,0' up='0,1,0'/></transform>"
        " <film type='hdrfilm'><integer name='width' value='32'/><integer name='height' value='32'/>"
        "  <rfilter type='box'/></film></sensor>"
        "<emitter type='point'><point name='position' x='0.4' y='0.3' z='-0.8'/><rgb name='intensity' value='3'/></emitter>"
        "<shape type='rectangle' id='quad'>"
        " <transform name='to_world'><scale value='6'/><rotate y='1' angle='180'/></transform>"
        " <bsdf type='diffuse'><rgb name='reflectance' value='0.8,0.6,0.4'/></bsdf></shape>"
        "</scene>");
    expect_match(ctx, sc, "quad.vertex_positions", MOVE_TRANSLATE, 8, 0, 32, 0.02f, 0.05,
                 "plane under a point light, translated");
    expect_match(ctx, sc, "quad.vertex_positions", MOVE_ROTATE_Y, 8, 0, 32, 0.02f, 0.05,
                 "plane under a point light, turned");
    pbdr_scene_release(sc);
    pbdr_context_release(ctx);
}

/* The same with a small area light: light samples are held fixed on the
 * light and carry the whole derivative with respect to the hit point (see
 * adjoint/prb.c). This check also found grazing shadow rays that stopped
 * short of the light they aimed at (transport/path.c). */
TEST(boundary_interior_moving_point_area_light)
{
    pbdr_context *ctx = test_context(0);
    pbdr_scene *sc = grad_load_scene(ctx,
        "<scene version='3.0.0'>"
        "<integrator type='path'><integer name='max_depth' value='2'/></integrator>"
        "<sensor type='perspective'><float name='fov' value='40'/>"
        " <transform name='to_world'><lookat origin='0,0,-4' target='0,0,0' up='0,1,0'/></transform>"
        " <film type='hdrfilm'><integer name='width' value='32'/><integer name='height' value='32'/>"
        "  <rfilter type='box'/></film></sensor>"
        "<shape type='rectangle'><transform name='to_world'><scale value='0.15'/><rotate x='1' angle='20'/>"
        "  <translate value='0.4,0.3,-0.8'/></transform>"
        " <emitter type='area'><rgb name='radiance' value='40'/></emitter></shape>"
        "<shape type='rectangle' id='quad'>"
        " <transform name='to_world'><scale value='6'/><rotate y='1' angle='180'/></transform>"
        " <bsdf type='diffuse'><rgb name='reflectance' value='0.8,0.6,0.4'/></bsdf></shape>"
        "</scene>");
    expect_match(ctx, sc, "quad.vertex_positions", MOVE_TRANSLATE, 16, 0, 64, 0.02f, 0.1,
                 "plane under an area light, translated");
    expect_match(ctx, sc, "quad.vertex_positions", MOVE_ROTATE_Y, 16, 0, 64, 0.02f, 0.1,
                 "plane under an area light, turned");
    pbdr_scene_release(sc);
    pbdr_context_release(ctx);
}

/* A smooth-shaded mesh (a UV sphere from an OBJ without normals, so the
 * loader computes angle-weighted vertex normals) under a sun, stretched:
 * the shading normals depend on all faces around each corner. */
TEST(boundary_smooth_normals_stretch)
{
    pbdr_context *ctx = test_context(0);
    char obj[65536];
    size_t len = 0;
    const int rings = 10, segs = 16;
    len += (size_t)snprintf(obj + len, sizeof obj - len, "v 0 1 0\nv 0 -1 0\n");
    for (int i = 1; i < rings; i++)
        for (int j = 0; j < segs; j++) {
            double th = M_PI * i / rings, ph = 2 * M_PI * j / segs;
            len += (size_t)snprintf(obj + len, sizeof obj - len, "v %.6f %.6f %.6f\n", sin(th) * cos(ph), cos(th),
                                    sin(th) * sin(ph));
        }
    /* vertex (ring i, segment j) is 3 + (i - 1) * segs + j in OBJ numbering */
    for (int j = 0; j < segs; j++) {
        int a = 3 + j, b = 3 + (j + 1) % segs;
        len += (size_t)snprintf(obj + len, sizeof obj - len, "f 1 %d %d\n", b, a);
        int c = 3 + (rings - 2) * segs + j, d = 3 + (rings - 2) * segs + (j + 1) % segs;
        len += (size_t)snprintf(obj + len, sizeof obj - len, "f 2 %d %d\n", c, d);
    }
    for (int i = 1; i < rings - 1; i++)
        for (int j = 0; j < segs; j++) {
            int a = 3 + (i - 1) * segs + j, b = 3 + (i - 1) * segs + (j + 1) % segs;
            int c = a + segs, d = b + segs;
            len += (size_t)snprintf(obj + len, sizeof obj - len, "f %d %d %d\nf %d %d %d\n", a, b, d, a, d, c);
        }
    test_write_bytes(test_path("ball.obj"), obj, len);
    pbdr_scene *sc = grad_load_scene(ctx,
        "<scene version='3.0.0'>"
        "<integrator type='path'><integer name='max_depth' value='3'/></integrator>"
        "<sensor type='perspective'><float name='fov' value='40'/>"
        " <transform name='to_world'><lookat origin='0,0,-4' target='0,0,0' up='0,1,0'/></transform>"
        " <film type='hdrfilm'><integer name='width' value='40'/><integer name='height' value='40'/>"
        "  <rfilter type='box'/></film></sensor>"
        "<emitter type='constant'><rgb name='radiance' value='0.1'/></emitter>"
        "<emitter type='directional'><vector name='direction' value='0.5,-1,0.8'/><rgb name='irradiance' value='3'/></emitter>"
        "<shape type='obj' id='ball'><string name='filename' value='ball.obj'/>"
        " <transform name='to_world'><scale value='0.8'/></transform>"
        " <bsdf type='diffuse'><rgb name='reflectance' value='0.8,0.6,0.4'/></bsdf></shape>"
        "</scene>");
    expect_match(ctx, sc, "ball.vertex_positions", MOVE_STRETCH, 32, 0, 1024, 0.03f, 0.1, "smooth ball stretched");
    pbdr_scene_release(sc);
    pbdr_context_release(ctx);
}

/* Distributed optimisation splits a view's samples: the boundary terms of
 * passes over disjoint sample ranges add up to the pass over all. */
TEST(boundary_sample_ranges_add_up)
{
    pbdr_context *ctx = test_context(0);
    pbdr_scene *sc = grad_load_scene(ctx, shadow_scene);
    param *p = grad_param(sc, "blocker.vertex_positions");
    REQUIRE_OK(ctx, param_enable_grad(ctx, p));
    image w = smooth_weighting(ctx, sc);
    float *full = malloc(p->size * sizeof *full);
    adjoint_options ao = {.sensor = 0, .spp = 16, .seed = 3, .boundary_spp = 32};
    params_zero_grad(&sc->params);
    REQUIRE_OK(ctx, adjoint_render(ctx, sc, &ao, &w, NULL));
    memcpy(full, p->grad, p->size * sizeof *full);
    params_zero_grad(&sc->params);
    const int cuts[3] = {0, 5, 16};
    for (int k = 0; k < 2; k++) {
        adjoint_options part = ao;
        part.sample_first = cuts[k];
        part.sample_count = cuts[k + 1] - cuts[k];
        REQUIRE_OK(ctx, adjoint_render(ctx, sc, &part, &w, NULL));
    }
    double peak = 0, diff = 0;
    for (size_t i = 0; i < p->size; i++) {
        peak = fmax(peak, fabs(full[i]));
        diff = fmax(diff, fabs(full[i] - p->grad[i]));
    }
    CHECK_MSG(peak > 0, "no gradient");
    CHECK_MSG(diff <= 1e-4 * peak, "ranges differ from the whole pass by %g (peak %g)", diff, peak);
    free(full);
    image_free(&w);
    pbdr_scene_release(sc);
    pbdr_context_release(ctx);
}

/* ------------------------------------------ shading points that move, fog
 *
 * These compare with the noise of both sides bounded (grad_check): PRB over
 * independent seeds against central differences with common random
 * numbers, within 10 %; then the same without the boundary term, which must
 * miss by far more than both estimates' noise. */

typedef struct bounded_check {
    int spp, boundary_spp, seeds;
    int fd_spp, fd_seeds;
    float h;
    int off_seeds;     /* passes without the boundary term */
    double off_missing; /* it must miss at least this fraction of the finite difference */
    double max_tolerance; /* the most the noise bound may be, relative (0: 10 %) */
} bounded_check;

static void check_motion_bounded(pbdr_context *ctx, pbdr_scene *sc, const char *name, motion m, const image *w,
                                 bounded_check c, const char *what)
{
    param *p = grad_param(sc, name);
    vec3 centre = mesh_centre(p);
    size_t *index = malloc(p->size * sizeof *index);
    float *weight = malloc(p->size * sizeof *weight);
    for (size_t i = 0; i < p->size / 3; i++) {
        vec3 v = motion_velocity(m, v3(p->data[3 * i], p->data[3 * i + 1], p->data[3 * i + 2]), centre);
        for (int k = 0; k < 3; k++)
            index[3 * i + k] = 3 * i + (size_t)k, weight[3 * i + k] = vcomp(v, k);
    }
    grad_entries e = {index, p->size};
    if (test_sanitized()) {
        /* the code paths, not the statistics (the estimates' noise needs minutes under ASan) */
        adjoint_options o = {.sensor = 0, .spp = 1, .boundary_spp = 16};
        grad_estimate with = grad_adjoint_along(ctx, sc, p, e, weight, w, o, 1, 200000);
        o.no_boundary = 1;
        grad_estimate off = grad_adjoint_along(ctx, sc, p, e, weight, w, o, 1, 300000);
        CHECK_MSG(with.nonfinite == 0 && off.nonfinite == 0, "%s: non-finite contributions", what);
        printf("    %-44s sanitized run: one pass each, %.4g, without the boundary term %.4g\n", what, with.mean,
               off.mean);
        free(index);
        free(weight);
        return;
    }
    adjoint_options o = {.sensor = 0, .spp = c.spp, .boundary_spp = c.boundary_spp};
    grad_estimate fd = grad_fd_along(ctx, sc, p, e, weight, c.h, w, c.fd_spp, c.fd_seeds, 100);
    grad_estimate prb = grad_adjoint_along(ctx, sc, p, e, weight, w, o, c.seeds, 200000);
    grad_check(what, "prb", prb, "fd", fd, 0.03, c.max_tolerance > 0 ? c.max_tolerance : 0.10);
    o.no_boundary = 1;
    grad_estimate off = grad_adjoint_along(ctx, sc, p, e, weight, w, o, c.off_seeds, 300000);
    double miss = fabs(off.mean - fd.mean), noise = 4.0 * sqrt(off.sem * off.sem + fd.sem * fd.sem);
    printf("    %-44s without the boundary term %.6g +- %.2g: misses %.0f%% of fd\n", what, off.mean, off.sem,
           100.0 * miss / fabs(fd.mean));
    CHECK_MSG(miss > noise && miss > c.off_missing * fabs(fd.mean),
              "%s: without the boundary term %.6g +- %.2g vs fd %.6g +- %.2g", what, off.mean, off.sem, fd.mean,
              fd.sem);
    free(index);
    free(weight);
}

/* A shadow scene (text: shadow_scene or delta_shadow_scene's, taken and
 * freed) at 20 x 16 with the camera inside a homogeneous fog of the given
 * albedo (volpath), its blocker translated against central differences. */
static void check_shadow_through_fog(char *text, const char *albedo, bounded_check c, const char *what)
{
    pbdr_context *ctx = test_context(0);
    char medium[256];
    snprintf(medium, sizeof medium,
             "  <rfilter type='box'/></film><medium type='homogeneous'><rgb name='albedo' value='%s'/>"
             "<float name='sigma_t' value='0.25'/></medium>",
             albedo);
    text = replace_once(text, "<integrator type='path'>", "<integrator type='volpath'>");
    text = replace_once(text, "  <rfilter type='box'/></film>", medium);
    text = replace_once(text, "<integer name='width' value='40'/><integer name='height' value='32'/>",
                        "<integer name='width' value='20'/><integer name='height' value='16'/>");
    pbdr_scene *sc = grad_load_scene(ctx, text);
    free(text);
    check_unseen(ctx, sc, "blocker.vertex_positions");
    image w = smooth_weighting(ctx, sc);
    check_motion_bounded(ctx, sc, "blocker.vertex_positions", MOVE_TRANSLATE, &w, c, what);
    image_free(&w);
    pbdr_scene_release(sc);
    pbdr_context_release(ctx);
}

/* The unseen blocker's soft shadow with the camera inside an absorbing fog
 * (albedo 0, so that the fog's own light shafts are nothing): the light
 * that crosses the shadow's edge reaches the film attenuated by the fog
 * between the camera and the floor (about 0.45 here), which the boundary
 * term must take, as the point-light term does. The interior term is
 * exactly 0 (the blocker is black and out of view), so a camera in a
 * medium is differentiated: it is refused only where its paths meet a
 * moving surface with weight. */
TEST(boundary_shadow_seen_through_fog)
{
    check_shadow_through_fog(strdup(shadow_scene), "0",
                             (bounded_check){.spp = 4, .boundary_spp = 1024, .seeds = 8, .fd_spp = 512, .fd_seeds = 8,
                                             .h = 0.05f, .off_seeds = 2, .off_missing = 0.9},
                             "shadow seen through fog");
}

/* The same with a fog that scatters (albedo 0.8): now the fog between the
 * camera and the floor in-scatters the area light too, and the blocker
 * casts a shaft through it: the shadow term at the paths' collisions
 * joins the one on the floor. */
TEST(boundary_shadow_and_shaft_seen_through_scattering_fog)
{
    check_shadow_through_fog(strdup(shadow_scene), "0.8",
                             (bounded_check){.spp = 4, .boundary_spp = 512, .seeds = 16, .fd_spp = 512, .fd_seeds = 8,
                                             .h = 0.05f, .off_seeds = 2, .off_missing = 0.9},
                             "shadow and shaft through scattering fog");
}

/* The unseen blocker under a point light with the camera in a scattering
 * fog: its hard shadow on the floor is seen directly (the film's term, the
 * fog's transmittance on the way) and from every collision in the fog (the
 * connection from the collision to the outline point, the phase function
 * in place of the BSDF), and its shaft crosses the camera rays. (The
 * collisions' part is 8 % of the derivative here: 20.6 +- 0.16 without it
 * against finite differences of 21.8 +- 0.25.) */
TEST(boundary_hard_shadow_seen_through_scattering_fog)
{
    check_shadow_through_fog(delta_shadow_scene(point_light), "0.8",
                             (bounded_check){.spp = 4, .boundary_spp = 64, .seeds = 32, .fd_spp = 512, .fd_seeds = 8,
                                             .h = 0.05f, .off_seeds = 2, .off_missing = 0.9},
                             "hard shadow through scattering fog");
}

/* 1 on the film's pixels [x0, x1) x [y0, y1) (c on channel c: 1, 0.8, 0.5), 0 elsewhere. */
static image region_weighting(pbdr_context *ctx, const pbdr_scene *sc, int x0, int y0, int x1, int y1)
{
    const sensor *s = &sc->sensors[0];
    image w;
    REQUIRE_OK(ctx, image_alloc(ctx, &w, s->crop_w, s->crop_h, 3));
    for (int y = 0; y < s->crop_h; y++)
        for (int x = 0; x < s->crop_w; x++) {
            float f = x >= x0 && x < x1 && y >= y0 && y < y1 ? 1.f : 0.f;
            float *p = w.data + 3 * ((size_t)y * s->crop_w + x);
            p[0] = f, p[1] = 0.8f * f, p[2] = 0.5f * f;
        }
    return w;
}

/* A floor lifted along its normal towards a fixed cube that shadows it from
 * an area light to one side: the shadow slides towards the point under the
 * cube and its penumbra narrows as the floor rises, while the floor's
 * shading changes with the distance to the light (the interior term). The
 * cube's edges move relative to the shading points, which slide along their
 * camera rays: the boundary term of a receiver moving under a fixed
 * occluder (about 90 % of the derivative in the weighted quarter of the
 * film, which holds most of the penumbra). The cube is black: light it
 * would bounce from the floor carries the shadow's motion past the first
 * bounce (issue 16 item 2, not here). The floor's own outline is out of
 * view.
 *
 * This scene also caught the side rays' origin: offset from the floor
 * (surface_offset) by about as much as the side offset moves their crossing
 * of the edge's line at these angles, both rays landed on one side and
 * the term lost half its samples (a third of the derivative). */
/* (a printf format: the light) */
static const char *lifted_floor_scene =
    "<scene version='3.0.0'>"
    "<integrator type='path'><integer name='max_depth' value='3'/></integrator>"
    "<sensor type='perspective'><float name='fov' value='35'/>"
    " <transform name='to_world'><lookat origin='-0.6,2.4,-1.4' target='-0.5,0,0.3' up='0,1,0'/></transform>"
    " <film type='hdrfilm'><integer name='width' value='24'/><integer name='height' value='20'/>"
    "  <rfilter type='box'/></film></sensor>"
    "<shape type='rectangle' id='floor'>"
    " <transform name='to_world'><scale value='4'/><rotate x='1' angle='-90'/></transform>"
    " <bsdf type='diffuse'><rgb name='reflectance' value='0.7'/></bsdf></shape>"
    "%s"
    "<shape type='cube' id='blocker'>"
    " <transform name='to_world'><scale value='0.35'/><rotate y='1' angle='30'/><translate value='0.1,0.8,0.3'/>"
    " </transform><bsdf type='diffuse'><rgb name='reflectance' value='0'/></bsdf></shape>"
    "</scene>";

static void check_floor_lifted(const char *light, const char *what)
{
    pbdr_context *ctx = test_context(0);
    char xml[4096];
    snprintf(xml, sizeof xml, lifted_floor_scene, light);
    pbdr_scene *sc = grad_load_scene(ctx, xml);
    image w = region_weighting(ctx, sc, 12, 10, 24, 20);
    bounded_check c = {.spp = 4, .boundary_spp = 256, .seeds = 16, .fd_spp = 256, .fd_seeds = 10, .h = 0.03f,
                       .off_seeds = 4, .off_missing = 0.5};
    check_motion_bounded(ctx, sc, "floor.vertex_positions", MOVE_LIFT, &w, c, what);
    image_free(&w);
    pbdr_scene_release(sc);
    pbdr_context_release(ctx);
}

TEST(boundary_receiver_lifted_under_a_fixed_cube)
{
    check_floor_lifted("<shape type='rectangle' id='light'><transform name='to_world'><scale value='0.5'/>"
                       "<rotate x='1' angle='90'/><translate value='1.2,2.4,0.3'/></transform>"
                       "<emitter type='area'><rgb name='radiance' value='10'/></emitter></shape>",
                       "floor lifted under a fixed cube");
}

/* The same under a point light: the hard shadow's outline, the plane
 * through the light and a fixed cube edge, crossed by the rising floor's
 * points (a term the delta-light samples of fixed meshes' edges carry). */
TEST(boundary_receiver_lifted_under_a_fixed_cube_point_light)
{
    check_floor_lifted("<emitter type='point'><point name='position' value='1.2,2.4,0.3'/>"
                       "<rgb name='intensity' value='10'/></emitter>",
                       "floor lifted under a fixed cube, point light");
}

/* A shadow seen only in a mirror (issue 16 item 2): the camera looks down
 * at a mirror that fills its view and sees, reflected, a ceiling lit from
 * below by a light to the side, and on it the soft shadow of a blocker that
 * neither the camera nor the mirror shows. The mirror vertex is a Dirac
 * one: the shadow's boundary term lives at the path's second vertex, the
 * ceiling point (sliding along the reflected ray). Without it the
 * derivative is lost entirely (the blocker is black and unseen: no
 * interior term). */
TEST(boundary_shadow_seen_in_a_mirror)
{
    pbdr_context *ctx = test_context(0);
    pbdr_scene *sc = grad_load_scene(ctx,
        "<scene version='3.0.0'>"
        "<integrator type='path'><integer name='max_depth' value='3'/></integrator>"
        "<sensor type='perspective'><float name='fov' value='20'/>"
        " <transform name='to_world'><lookat origin='0,1.2,-1.2' target='0,0,0' up='0,1,0'/></transform>"
        " <film type='hdrfilm'><integer name='width' value='20'/><integer name='height' value='16'/>"
        "  <rfilter type='box'/></film></sensor>"
        "<shape type='rectangle' id='mirror'>"
        " <transform name='to_world'><scale x='0.9' y='1.0'/><rotate x='1' angle='-90'/><translate value='0,0,0.05'/>"
        " </transform><bsdf type='conductor'/></shape>"
        "<shape type='rectangle' id='ceiling'>"
        " <transform name='to_world'><scale value='3'/><rotate x='1' angle='90'/><translate value='0,2,2'/></transform>"
        " <bsdf type='diffuse'><rgb name='reflectance' value='0.7'/></bsdf></shape>"
        "<shape type='rectangle' id='light'>"
        " <transform name='to_world'><scale value='0.3'/><rotate x='1' angle='-90'/><translate value='2,0.3,2.2'/>"
        " </transform><emitter type='area'><rgb name='radiance' value='30'/></emitter></shape>"
        "<shape type='cube' id='blocker'>"
        " <transform name='to_world'><scale value='0.15'/><rotate y='1' angle='30'/><translate value='1.2,1.1,2.2'/>"
        " </transform><bsdf type='diffuse'><rgb name='reflectance' value='0'/></bsdf></shape>"
        "</scene>");
    check_unseen(ctx, sc, "blocker.vertex_positions");
    image w = smooth_weighting(ctx, sc);
    /* h = 0.02: the image is curved enough in the blocker's position that
     * central differences with h = 0.04 fall 2.7 % short (Richardson from
     * 0.02 and 0.04 lands on the adjoint's value). */
    bounded_check c = {.spp = 4, .boundary_spp = 256, .seeds = 8, .fd_spp = 512, .fd_seeds = 8, .h = 0.02f,
                       .off_seeds = 2, .off_missing = 0.9};
    check_motion_bounded(ctx, sc, "blocker.vertex_positions", MOVE_TRANSLATE, &w, c, "shadow seen in a mirror");
    /* The ceiling lowered towards the blocker instead: its points, seen
     * behind the fixed mirror, slide along the reflected rays, and the
     * blocker's edges move relative to them (the receiver's own shading
     * changes too: the interior term). */
    c = (bounded_check){.spp = 4, .boundary_spp = 384, .seeds = 36, .fd_spp = 1024, .fd_seeds = 8, .h = 0.02f,
                        .off_seeds = 2, .off_missing = 0.3};
    check_motion_bounded(ctx, sc, "ceiling.vertex_positions", MOVE_LIFT, &w, c, "ceiling seen in a mirror, lifted");
    image_free(&w);
    pbdr_scene_release(sc);
    pbdr_context_release(ctx);
}

/* The unseen black blocker of `scene` (a printf format taking the light's
 * XML) translated, against central differences, over a film weighted
 * evenly (every pixel of these views sees about the same: no signs). */
static void check_unseen_blocker(const char *scene, const char *light, bounded_check c, const char *what)
{
    pbdr_context *ctx = test_context(0);
    char xml[4096];
    snprintf(xml, sizeof xml, scene, light);
    pbdr_scene *sc = grad_load_scene(ctx, xml);
    check_unseen(ctx, sc, "blocker.vertex_positions");
    const sensor *s = &sc->sensors[0];
    image w = region_weighting(ctx, sc, 0, 0, s->crop_w, s->crop_h);
    check_motion_bounded(ctx, sc, "blocker.vertex_positions", MOVE_TRANSLATE, &w, c, what);
    image_free(&w);
    pbdr_scene_release(sc);
    pbdr_context_release(ctx);
}

/* A wall lit indirectly (issue 16 item 2): the camera sees only a wall, lit
 * by a light above and by the floor in front of it, on which an unseen
 * blocker casts its shadow. The blocker hides nothing lit from the wall, so
 * its motion reaches the image through the shadow on the floor alone: a
 * boundary term at the paths' second vertex, a floor point attached to its
 * triangle (reached by a diffuse sample). A term at the camera's first
 * surface only gets none of it, nor does the interior term. */
static const char *wall_scene =
    "<scene version='3.0.0'>"
    "<integrator type='path'><integer name='max_depth' value='3'/></integrator>"
    "<sensor type='perspective'><float name='fov' value='30'/>"
    " <transform name='to_world'><lookat origin='1.8,1,0' target='2,1,0' up='0,1,0'/></transform>"
    " <film type='hdrfilm'><integer name='width' value='12'/><integer name='height' value='12'/>"
    "  <rfilter type='box'/></film></sensor>"
    "<shape type='rectangle' id='floor'>"
    " <transform name='to_world'><scale value='2'/><rotate x='1' angle='-90'/></transform>"
    " <bsdf type='diffuse'><rgb name='reflectance' value='0.8'/></bsdf></shape>"
    "<shape type='rectangle' id='wall'>"
    " <transform name='to_world'><scale value='2'/><rotate y='1' angle='-90'/><translate value='2,1,0'/></transform>"
    " <bsdf type='diffuse'><rgb name='reflectance' value='0.8'/></bsdf></shape>"
    "%s"
    "<shape type='cube' id='blocker'>"
    " <transform name='to_world'><scale value='0.25'/><rotate y='1' angle='30'/><translate value='1.15,1.05,0'/>"
    " </transform><bsdf type='diffuse'><rgb name='reflectance' value='0'/></bsdf></shape>"
    "</scene>";

/* A soft penumbra from an area light. It covers a small part of what the
 * wall sees, and each path takes one edge sample there: noisier than a
 * first-bounce shadow at equal samples, so the bound on the noise is
 * 12.5 % (4 standard errors of both sides plus 3 %; the means agree to 1 %
 * at these counts). */
TEST(boundary_penumbra_lighting_a_wall_indirectly)
{
    check_unseen_blocker(wall_scene,
                         "<shape type='rectangle' id='light'><transform name='to_world'><scale value='0.6'/>"
                         "<rotate x='1' angle='90'/><translate value='1.7,2.5,0'/></transform>"
                         "<emitter type='area'><rgb name='radiance' value='8'/></emitter></shape>",
                         (bounded_check){.spp = 4, .boundary_spp = 1024, .seeds = 16, .fd_spp = 2048, .fd_seeds = 8,
                                         .h = 0.05f, .off_seeds = 2, .off_missing = 0.9, .max_tolerance = 0.125},
                         "penumbra lighting a wall");
}

/* The same under a point light: the floor's hard shadow, seen from the
 * wall's points (the paths' first surface), moves with the blocker: the
 * delta-light term at the first surface has nothing there (the camera sees
 * no shadow), the one at later vertices carries it all. h = 0.035: with
 * 0.05 the finite differences fall 3 % short (curvature). */
TEST(boundary_hard_shadow_lighting_a_wall_indirectly)
{
    check_unseen_blocker(wall_scene,
                         "<emitter type='point'><point name='position' value='1.7,2.5,0'/>"
                         "<rgb name='intensity' value='12'/></emitter>",
                         (bounded_check){.spp = 4, .boundary_spp = 128, .seeds = 8, .fd_spp = 3072, .fd_seeds = 8,
                                         .h = 0.035f, .off_seeds = 2, .off_missing = 0.9},
                         "hard shadow lighting a wall");
}

/* Light shafts in fog (issue 16 item 3): a box of fog (albedo 0.9) lit from
 * the side, and between them a black blocker that the camera, which sees
 * only fog, never sees. The blocker's shadow is a shaft through the fog,
 * and its boundary term is all the derivative (the interior term has none:
 * the blocker is black). */
static const char *fog_box_scene =
    "<scene version='3.0.0'>"
    "<integrator type='volpath'><integer name='max_depth' value='3'/></integrator>"
    "<sensor type='perspective'><float name='fov' value='25'/>"
    " <transform name='to_world'><lookat origin='0,0.8,-3' target='0,0.8,0' up='0,1,0'/></transform>"
    " <film type='hdrfilm'><integer name='width' value='12'/><integer name='height' value='12'/>"
    "  <rfilter type='box'/></film></sensor>"
    "<shape type='cube' id='fog'>"
    " <transform name='to_world'><scale value='0.8'/><translate value='0,0.8,0'/></transform><bsdf type='null'/>"
    " <medium type='homogeneous' name='interior'><rgb name='albedo' value='0.9'/><float name='sigma_t' value='1.5'/>"
    " </medium></shape>"
    "%s"
    "<shape type='cube' id='blocker'>"
    " <transform name='to_world'><scale value='0.35'/><rotate y='1' angle='30'/><translate value='1.5,0.9,0.1'/>"
    " </transform><bsdf type='diffuse'><rgb name='reflectance' value='0'/></bsdf></shape>"
    "</scene>";

/* An area light: the light each collision in-scatters jumps across the
 * blocker's edges as seen from there (the term at real scattering events,
 * the fog's transmittance on both sides). */
TEST(boundary_light_shaft_in_fog)
{
    check_unseen_blocker(fog_box_scene,
                         "<shape type='rectangle' id='light'><transform name='to_world'><scale value='1'/>"
                         "<rotate y='1' angle='-90'/><translate value='3,0.8,0'/></transform>"
                         "<emitter type='area'><rgb name='radiance' value='8'/></emitter></shape>",
                         (bounded_check){.spp = 4, .boundary_spp = 512, .seeds = 24, .fd_spp = 1024, .fd_seeds = 8,
                                         .h = 0.05f, .off_seeds = 2, .off_missing = 0.9},
                         "light shaft in fog");
}

/* A point light: a hard-edged shaft, whose boundary (the half-planes
 * behind the blocker's outline edges, swept by the light's rays) the
 * camera rays and the paths' other segments through the fog cross
 * (shadow_shaft_sample). */
TEST(boundary_point_light_shaft_in_fog)
{
    check_unseen_blocker(fog_box_scene,
                         "<emitter type='point'><point name='position' value='3,0.8,0'/>"
                         "<rgb name='intensity' value='40'/></emitter>",
                         (bounded_check){.spp = 4, .boundary_spp = 128, .seeds = 16, .fd_spp = 1024, .fd_seeds = 8,
                                         .h = 0.05f, .off_seeds = 2, .off_missing = 0.9},
                         "point-light shaft in fog");
}

/* And a directional light (sun shafts: the shadow volume's boundary is
 * swept by parallel rays). */
TEST(boundary_sun_shaft_in_fog)
{
    check_unseen_blocker(fog_box_scene,
                         "<emitter type='directional'><vector name='direction' value='-1,-0.15,0.1'/>"
                         "<rgb name='irradiance' value='5'/></emitter>",
                         (bounded_check){.spp = 4, .boundary_spp = 256, .seeds = 16, .fd_spp = 1024, .fd_seeds = 8,
                                         .h = 0.08f, .off_seeds = 2, .off_missing = 0.9},
                         "sun shaft in fog");
}

/* Moving medium interfaces (issue 16 item 4, adjoint/interface.h): a cube
 * of fog with a `null` boundary, seen whole against black and lit from the
 * side. Its vertices change the image only through where the fog begins
 * and ends along every ray (the camera's, the bounces', the shadow rays'):
 * no path vertex lies on the cube, so the interior term is exactly zero and
 * the interface term is the whole derivative. */
static const char *fog_interface_scene =
    "<scene version='3.0.0'>"
    "<integrator type='volpath'><integer name='max_depth' value='4'/></integrator>"
    "<sensor type='perspective'><float name='fov' value='40'/>"
    " <transform name='to_world'><lookat origin='0,0.8,-3' target='0,0.8,0' up='0,1,0'/></transform>"
    " <film type='hdrfilm'><integer name='width' value='12'/><integer name='height' value='12'/>"
    "  <rfilter type='box'/></film></sensor>"
    "<shape type='cube' id='fog'>"
    " <transform name='to_world'><scale value='0.8'/><rotate y='1' angle='20'/><translate value='0,0.8,0'/>"
    " </transform><bsdf type='null'/>%s</shape>"
    "%s"
    "</scene>";

static const char *fog_side_light =
    "<shape type='rectangle'><transform name='to_world'><scale value='1'/>"
    "<rotate y='1' angle='-90'/><translate value='3,0.8,0'/></transform>"
    "<emitter type='area'><rgb name='radiance' value='8'/></emitter></shape>";

static const char *fog_homogeneous =
    "<medium type='homogeneous' name='interior'><rgb name='albedo' value='0.9'/>"
    "<float name='sigma_t' value='1.5'/></medium>";

static void check_fog_moved(const char *medium, const char *light, motion m, bounded_check c, const char *what)
{
    pbdr_context *ctx = test_context(0);
    char xml[4096];
    snprintf(xml, sizeof xml, fog_interface_scene, medium, light);
    pbdr_scene *sc = grad_load_scene(ctx, xml);
    /* scaled: every pixel the same weight; translated: the signed
     * weighting (the cube's image shifts: its gains and losses add up) */
    const sensor *s = &sc->sensors[0];
    image w = m == MOVE_SCALE ? region_weighting(ctx, sc, 0, 0, s->crop_w, s->crop_h) : smooth_weighting(ctx, sc);
    check_motion_bounded(ctx, sc, "fog.vertex_positions", m, &w, c, what);
    image_free(&w);
    pbdr_scene_release(sc);
    pbdr_context_release(ctx);
}

TEST(boundary_fog_cube_scaled)
{
    check_fog_moved(fog_homogeneous, fog_side_light, MOVE_SCALE,
                    (bounded_check){.spp = 4, .boundary_spp = 256, .seeds = 24, .fd_spp = 1024, .fd_seeds = 12,
                                    .h = 0.03f, .off_seeds = 1, .off_missing = 0.9},
                    "fog cube scaled");
}

TEST(boundary_fog_cube_translated)
{
    check_fog_moved(fog_homogeneous, fog_side_light, MOVE_TRANSLATE,
                    (bounded_check){.spp = 4, .boundary_spp = 256, .seeds = 12, .fd_spp = 1024, .fd_seeds = 8,
                                    .h = 0.03f, .off_seeds = 1, .off_missing = 0.9},
                    "fog cube translated");
}

/* A point light: its light reaches the fog only along shadow rays, whose
 * transmittance changes where they enter the cube (the light-sample term). */
TEST(boundary_fog_cube_scaled_point_light)
{
    check_fog_moved(fog_homogeneous,
                    "<emitter type='point'><point name='position' value='3,0.8,0'/>"
                    "<rgb name='intensity' value='40'/></emitter>",
                    MOVE_SCALE,
                    (bounded_check){.spp = 4, .boundary_spp = 256, .seeds = 24, .fd_spp = 1024, .fd_seeds = 12,
                                    .h = 0.03f, .off_seeds = 1, .off_missing = 0.9},
                    "fog cube scaled, point light");
}

/* The fog cube over a diffuse floor, lit from above: its soft shadow on
 * the floor moves too (the floor's light samples cross the cube; the
 * floor's bounces into the cube cross it without the light their line
 * reaches, which the light samples carry). */
TEST(boundary_fog_cube_shadow_on_a_floor)
{
    pbdr_context *ctx = test_context(0);
    pbdr_scene *sc = grad_load_scene(
        ctx, "<scene version='3.0.0'>"
             "<integrator type='volpath'><integer name='max_depth' value='4'/></integrator>"
             "<sensor type='perspective'><float name='fov' value='45'/>"
             " <transform name='to_world'><lookat origin='0,2.5,-3' target='0,0.4,0' up='0,1,0'/></transform>"
             " <film type='hdrfilm'><integer name='width' value='12'/><integer name='height' value='12'/>"
             "  <rfilter type='box'/></film></sensor>"
             "<shape type='cube' id='fog'>"
             " <transform name='to_world'><scale value='0.5'/><rotate y='1' angle='20'/><translate value='0,0.6,0'/>"
             " </transform><bsdf type='null'/>"
             " <medium type='homogeneous' name='interior'><rgb name='albedo' value='0.9'/>"
             " <float name='sigma_t' value='2'/></medium></shape>"
             "<shape type='rectangle'><transform name='to_world'><scale value='3'/><rotate x='1' angle='-90'/>"
             " </transform><bsdf type='diffuse'><rgb name='reflectance' value='0.6'/></bsdf></shape>"
             "<shape type='rectangle'><transform name='to_world'><scale value='0.5'/><rotate x='1' angle='90'/>"
             " <translate value='1.5,3,0.5'/></transform>"
             " <emitter type='area'><rgb name='radiance' value='20'/></emitter></shape>"
             "</scene>");
    const sensor *s = &sc->sensors[0];
    image w = region_weighting(ctx, sc, 0, 0, s->crop_w, s->crop_h);
    check_motion_bounded(ctx, sc, "fog.vertex_positions", MOVE_SCALE, &w,
                         (bounded_check){.spp = 4, .boundary_spp = 256, .seeds = 24, .fd_spp = 1024, .fd_seeds = 12,
                                         .h = 0.03f, .off_seeds = 1, .off_missing = 0.9},
                         "fog cube's shadow on a floor, scaled");
    image_free(&w);
    pbdr_scene_release(sc);
    pbdr_context_release(ctx);
}

/* A grid medium that the cube cuts out of a bigger lumpy grid: the density
 * at each crossing is the grid's there. */
static double fog_lumps(int x, int y, int z) { return 0.5 + 0.4 * ((x * 5 + y * 3 + z * 7) % 5); }

TEST(boundary_grid_fog_cube_translated)
{
    pbdr_context *ctx = test_context(0);
    grad_write_vol(ctx, "fog_lumps.vol", 6, fog_lumps);
    pbdr_context_release(ctx);
    check_fog_moved("<medium type='heterogeneous' name='interior'>"
                    "<volume type='gridvolume' name='sigma_t'><string name='filename' value='fog_lumps.vol'/>"
                    " <transform name='to_world'><translate value='-0.5,-0.5,-0.5'/><scale value='2.4'/>"
                    " <translate value='0,0.8,0'/></transform></volume>"
                    "<rgb name='albedo' value='0.8'/></medium>",
                    fog_side_light, MOVE_TRANSLATE,
                    (bounded_check){.spp = 4, .boundary_spp = 256, .seeds = 12, .fd_spp = 1024, .fd_seeds = 8,
                                    .h = 0.03f, .off_seeds = 1, .off_missing = 0.9},
                    "grid fog cube translated");
}

/* A point light's hard shadow seen only in a planar mirror: the outline
 * point's receiver is seen from the camera mirrored in the mirror's plane
 * (delta_shadow_task), against finite differences (steps of 0.01: at 0.05
 * the shadow's motion over the small mirror is visibly nonlinear), for the
 * blocker and for the mirror itself moving (the receiver then slides
 * behind it, and the mirror's own outline moves on the film); with
 * glass in front of the mirror the shadow is seen through refraction too,
 * which no term samples yet: counted in moving_dropped, while the area
 * light's soft shadow in the same mirror counts nothing. */
static const char *mirror_shadow_scene =
    "<scene version='3.0.0'>"
    "<integrator type='path'><integer name='max_depth' value='3'/></integrator>"
    "<sensor type='perspective'><float name='fov' value='20'/>"
    " <transform name='to_world'><lookat origin='0,1.2,-1.2' target='0,0,0' up='0,1,0'/></transform>"
    " <film type='hdrfilm'><integer name='width' value='%d'/><integer name='height' value='%d'/></film></sensor>"
    "<shape type='rectangle' id='mirror'>"
    " <transform name='to_world'><scale x='0.9' y='1.0'/><rotate x='1' angle='-90'/><translate value='0,0,0.05'/>"
    " </transform><bsdf type='conductor'/></shape>"
    "<shape type='rectangle' id='ceiling'>"
    " <transform name='to_world'><scale value='3'/><rotate x='1' angle='90'/><translate value='0,2,2'/></transform>"
    " <bsdf type='diffuse'><rgb name='reflectance' value='0.7'/></bsdf></shape>"
    "%s"
    "<shape type='cube' id='blocker'>"
    " <transform name='to_world'><scale value='0.15'/><translate value='1.2,1.1,2.2'/></transform>"
    " <bsdf type='diffuse'><rgb name='reflectance' value='0'/></bsdf></shape>"
    "</scene>";

/* mirror_shadow_scene at 24 x 18 with `extra` (the light, what it shows),
 * mesh `name` moved against central differences (steps of 0.01). */
static void check_in_mirror(const char *extra, const char *name, int unseen, bounded_check c, const char *what)
{
    pbdr_context *ctx = test_context(0);
    char xml[4096];
    snprintf(xml, sizeof xml, mirror_shadow_scene, 24, 18, extra);
    pbdr_scene *sc = grad_load_scene(ctx, xml);
    if (unseen)
        check_unseen(ctx, sc, name);
    image w = smooth_weighting(ctx, sc);
    check_motion_bounded(ctx, sc, name, MOVE_TRANSLATE, &w, c, what);
    image_free(&w);
    pbdr_scene_release(sc);
    pbdr_context_release(ctx);
}

#define MIRROR_POINT_LIGHT \
    "<emitter type='point'><point name='position' value='2,0.3,2.2'/><rgb name='intensity' value='3'/></emitter>"

TEST(boundary_hard_shadow_seen_only_in_a_mirror)
{
    check_in_mirror(MIRROR_POINT_LIGHT, "blocker.vertex_positions", 1,
                    (bounded_check){.spp = 4, .boundary_spp = 64, .seeds = 16, .fd_spp = 256, .fd_seeds = 8,
                                    .h = 0.01f, .off_seeds = 2, .off_missing = 0.9},
                    "hard shadow in a mirror, blocker moved");
    check_in_mirror(MIRROR_POINT_LIGHT, "mirror.vertex_positions", 0,
                    (bounded_check){.spp = 4, .boundary_spp = 64, .seeds = 16, .fd_spp = 256, .fd_seeds = 32,
                                    .h = 0.01f, .off_seeds = 2, .off_missing = 0.9},
                    "hard shadow in a mirror, mirror moved");
}

/* A lit cube seen only in the mirror: its silhouette there moves on the
 * film as it moves (the mirrored camera's primary term), and so does the
 * hard shadow it casts on the ceiling behind it; the interior term (its
 * shading, through the mirror) carries 60 %. With a cube half this size
 * the boundary terms carry all of it, the mirrored primary term three
 * quarters (-11.3 of -14.8). */
TEST(boundary_cube_seen_only_in_a_mirror)
{
    check_in_mirror("<emitter type='point'><point name='position' value='0.8,0.6,1.0'/><rgb name='intensity' value='3'/>"
                    "</emitter><shape type='cube' id='cube'><transform name='to_world'><scale value='0.3'/>"
                    "<rotate y='1' angle='25'/><translate value='0.1,1.4,1.5'/></transform>"
                    "<bsdf type='diffuse'><rgb name='reflectance' value='0.8'/></bsdf></shape>",
                    "cube.vertex_positions", 1,
                    (bounded_check){.spp = 4, .boundary_spp = 64, .seeds = 32, .fd_spp = 256, .fd_seeds = 16,
                                    .h = 0.01f, .off_seeds = 2, .off_missing = 0.3},
                    "cube seen only in a mirror, moved");
}

/* moving_dropped of one adjoint pass (2 spp) of scene xml with the
 * vertex positions of mesh `name` moving, max_depth set to 8 when deep. */
static uint64_t dropped_of(const char *xml, const char *name, int deep)
{
    pbdr_context *ctx = test_context(0);
    char *text = strdup(xml);
    if (deep)
        text = replace_once(text, "<integer name='max_depth' value='3'/>", "<integer name='max_depth' value='8'/>");
    pbdr_scene *sc = grad_load_scene(ctx, text);
    free(text);
    REQUIRE_OK(ctx, param_enable_grad(ctx, grad_param(sc, name)));
    image w = grad_mean_weighting(ctx, sc, 1, 1, 1);
    adjoint_options o = {.sensor = 0, .spp = 2, .seed = 1, .boundary_spp = 2};
    adjoint_stats st = {0};
    REQUIRE_OK(ctx, adjoint_render(ctx, sc, &o, &w, &st));
    image_free(&w);
    pbdr_scene_release(sc);
    pbdr_context_release(ctx);
    return st.moving_dropped;
}

/* The cube's silhouette seen through a glass pane over the mirror (under an
 * area light: no hard shadows to count): no boundary term samples it (glass
 * is not a planar mirror), so the carrier walks count the samples where
 * the chain of lobes from half a pixel away meets another surface; in the
 * mirror alone nothing is counted. */
TEST(boundary_silhouette_seen_through_glass_is_counted)
{
    for (int glass = 0; glass < 2; glass++) {
        char xml[4096], extra[1024];
        snprintf(extra, sizeof extra,
                 "<shape type='rectangle'><transform name='to_world'><scale value='0.3'/><rotate x='1' angle='90'/>"
                 "<translate value='0.8,2,1'/></transform><emitter type='area'><rgb name='radiance' value='20'/>"
                 "</emitter></shape><shape type='cube' id='cube'><transform name='to_world'><scale value='0.3'/>"
                 "<rotate y='1' angle='25'/><translate value='0.1,1.4,1.5'/></transform></shape>%s",
                 glass ? "<shape type='rectangle'><transform name='to_world'><scale value='0.8'/>"
                         "<rotate x='1' angle='-80'/><translate y='0.3'/></transform><bsdf type='dielectric'/></shape>"
                       : "");
        snprintf(xml, sizeof xml, mirror_shadow_scene, 24, 18, extra);
        uint64_t dropped = dropped_of(xml, "cube.vertex_positions", 1);
        printf("    %s: moving_dropped %llu\n", glass ? "through glass" : "in the mirror alone",
               (unsigned long long)dropped);
        CHECK_MSG(glass ? dropped > 0 : dropped == 0, "%s: moving_dropped %llu", glass ? "through glass" : "in the mirror",
                  (unsigned long long)dropped);
    }
}

TEST(boundary_hard_shadow_seen_through_glass_is_counted)
{
    const char *lights[2] = {"<emitter type='point'><point name='position' value='2,0.3,2.2'/></emitter>",
                             "<shape type='rectangle'><transform name='to_world'><scale value='0.3'/>"
                             "<rotate x='1' angle='-90'/><translate value='2,0.3,2.2'/></transform>"
                             "<emitter type='area'><rgb name='radiance' value='30'/></emitter></shape>"};
    for (int i = 0; i < 2; i++) {
        char xml[4096], extra[1024];
        snprintf(extra, sizeof extra,
                 "%s<shape type='cube'><transform name='to_world'><scale value='1.2,0.04,1.2'/>"
                 "<translate y='0.3'/></transform><bsdf type='dielectric'/></shape>",
                 lights[i]);
        snprintf(xml, sizeof xml, mirror_shadow_scene, 8, 6, extra);
        uint64_t dropped = dropped_of(xml, "blocker.vertex_positions", 0);
        CHECK_MSG(i == 0 ? dropped > 0 : dropped == 0, "%s light: moving_dropped %llu", i == 0 ? "point" : "area",
                  (unsigned long long)dropped);
    }
}

/* One concave mesh shadowing itself: a floor, a wall far behind it and a
 * roof strip out of the wall's top, turned about a vertical axis under an
 * area light. The camera sees only the floor, which turns in its own plane
 * (its shading stays), and the roof's shadow on it: the roof's edges, the
 * shading points on the floor and the far points they see (the light, the
 * wall) move with the mesh, the light stays. Little else changes (light
 * bounced off the wall: the interior term). */
TEST(boundary_self_shadowing_mesh_rotated)
{
    pbdr_context *ctx = test_context(0);
    FILE *f = fopen(test_path("roofed.obj"), "w");
    CHECK(f != NULL);
    if (!f)
        return;
    fputs("v -3 0 -3\nv 3 0 -3\nv 3 0 5\nv -3 0 5\nv 3 1.6 5\nv -3 1.6 5\n"
          "v -0.5 1.6 5\nv 0.5 1.6 5\nv 0.5 1.6 0\nv -0.5 1.6 0\n"
          "f 1 3 2\nf 1 4 3\nf 4 5 3\nf 4 6 5\nf 7 8 9\nf 7 9 10\n", f);
    fclose(f);
    pbdr_scene *sc = grad_load_scene(ctx,
        "<scene version='3.0.0'>"
        "<integrator type='path'><integer name='max_depth' value='3'/></integrator>"
        "<sensor type='perspective'><float name='fov' value='30'/>"
        " <transform name='to_world'><lookat origin='0,1.2,-3' target='0,0,0' up='0,1,0'/></transform>"
        " <film type='hdrfilm'><integer name='width' value='20'/><integer name='height' value='16'/>"
        "  <rfilter type='box'/></film></sensor>"
        "<shape type='obj' id='roofed'><string name='filename' value='roofed.obj'/>"
        " <bsdf type='diffuse'><rgb name='reflectance' value='0.6,0.5,0.4'/></bsdf></shape>"
        "<shape type='rectangle' id='light'>"
        " <transform name='to_world'><scale value='0.4'/><rotate x='1' angle='90'/><translate value='0.1,3,0.3'/>"
        " </transform><emitter type='area'><rgb name='radiance' value='12'/></emitter></shape>"
        "</scene>");
    image w = smooth_weighting(ctx, sc);
    bounded_check c = {.spp = 4, .boundary_spp = 1024, .seeds = 24, .fd_spp = 256, .fd_seeds = 8, .h = 0.03f,
                       .off_seeds = 4, .off_missing = 0.5};
    check_motion_bounded(ctx, sc, "roofed.vertex_positions", MOVE_ROTATE_Y, &w, c, "self-shadowing mesh rotated");
    image_free(&w);
    pbdr_scene_release(sc);
    pbdr_context_release(ctx);
}

/* The unseen blocker fixed, the area light moved: the penumbra moves over
 * the fixed floor because the far surface, the light, moves behind the
 * fixed edges (the light's own samples, attached to it, are the interior
 * term). */
TEST(boundary_moving_light_behind_a_fixed_blocker)
{
    pbdr_context *ctx = test_context(0);
    char *text = strdup(shadow_scene);
    text = replace_once(text, "<integer name='width' value='40'/><integer name='height' value='32'/>",
                        "<integer name='width' value='20'/><integer name='height' value='16'/>");
    pbdr_scene *sc = grad_load_scene(ctx, text);
    free(text);
    image w = smooth_weighting(ctx, sc);
    bounded_check c = {.spp = 4, .boundary_spp = 512, .seeds = 8, .fd_spp = 256, .fd_seeds = 8, .h = 0.03f,
                       .off_seeds = 4, .off_missing = 0.3};
    check_motion_bounded(ctx, sc, "light.vertex_positions", MOVE_TRANSLATE, &w, c,
                         "light moved behind a fixed blocker");
    image_free(&w);
    pbdr_scene_release(sc);
    pbdr_context_release(ctx);
}

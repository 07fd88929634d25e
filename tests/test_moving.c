/* The moving-geometry interior term of vertex-position derivatives
 * (adjoint/moving.c): the path vertices on a moving mesh move with it, on
 * every bounce. Each check moves a whole mesh along a velocity field
 * (translation, rotation, scaling, stretching) and compares PRB and RB
 * (independent seeds) with central finite differences of renders with
 * common random numbers, the noise of both sides bounded by grad_check (the
 * tolerance is at most 10% of the value). The scenes keep every edge that
 * could move a discontinuity out of sight, so that the interior term is the
 * whole answer, except where a check says which term carries what. */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "adjoint/adjoint.h"
#include "core/image.h"
#include "core/params.h"
#include "grad_util.h"
#include "pbdr.h"
#include "test.h"
#include "transport/scene.h"

typedef enum motion_kind { MOVE_TRANSLATE, MOVE_ROTATE, MOVE_SCALE, MOVE_STRETCH } motion_kind;

typedef struct motion {
    motion_kind kind;
    vec3 axis; /* translation, or rotation axis (through the mesh's centroid) */
} motion;

/* The velocity of a vertex at p of a mesh with centroid c. */
static vec3 motion_velocity(motion m, vec3 p, vec3 c)
{
    vec3 r = vsub(p, c);
    switch (m.kind) {
    case MOVE_TRANSLATE:
        return m.axis;
    case MOVE_ROTATE:
        return vcross(m.axis, r);
    case MOVE_SCALE:
        return r;
    case MOVE_STRETCH: /* not a similarity: the corner angles change */
        return v3(r.x, 0.f, -0.5f * r.z);
    }
    return v3s(0.f);
}

/* Every entry of a vertex_positions parameter, weighted by the motion's
 * velocity (grad_entries: moved together along it). */
typedef struct motion_entries {
    size_t *index;
    float *weight;
    grad_entries e;
} motion_entries;

static motion_entries motion_entries_of(const param *p, motion m)
{
    motion_entries me;
    size_t n = p->size / 3;
    me.index = malloc(p->size * sizeof *me.index);
    me.weight = malloc(p->size * sizeof *me.weight);
    vec3 c = v3s(0.f);
    for (size_t i = 0; i < n; i++)
        c = vadd(c, v3(p->data[3 * i], p->data[3 * i + 1], p->data[3 * i + 2]));
    c = vscale(c, 1.f / (float)n);
    for (size_t i = 0; i < n; i++) {
        vec3 v = motion_velocity(m, v3(p->data[3 * i], p->data[3 * i + 1], p->data[3 * i + 2]), c);
        for (int k = 0; k < 3; k++) {
            me.index[3 * i + k] = 3 * i + (size_t)k;
            me.weight[3 * i + k] = vcomp(v, k);
        }
    }
    me.e = (grad_entries){me.index, p->size};
    return me;
}

static void motion_entries_free(motion_entries *me)
{
    free(me->index);
    free(me->weight);
}

/* A smooth signed weighting (no edges of its own), so that motions which
 * shift the image's content do not average out. */
static image signed_weighting(pbdr_context *ctx, const pbdr_scene *sc)
{
    const sensor *s = &sc->sensors[0];
    image w;
    REQUIRE_OK(ctx, image_alloc(ctx, &w, s->crop_w, s->crop_h, 3));
    double n = (double)s->crop_w * s->crop_h;
    for (int y = 0; y < s->crop_h; y++)
        for (int x = 0; x < s->crop_w; x++) {
            double u = (x + 0.5) / s->crop_w, v = (y + 0.5) / s->crop_h;
            float *p = w.data + 3 * ((size_t)y * s->crop_w + x);
            p[0] = (float)((0.3 + sin(2.5 * u + 0.4)) / n);
            p[1] = (float)((1.2 * u - v) / n);
            p[2] = (float)(cos(3.0 * v) / n);
        }
    return w;
}

/* Zero outside a disk around film point (cx, cy) (fractions of the film)
 * of radius r, rising smoothly inside: only pixels well within an object's
 * outline count. */
static image disk_weighting(pbdr_context *ctx, const pbdr_scene *sc, double cx, double cy, double r)
{
    const sensor *s = &sc->sensors[0];
    image w;
    REQUIRE_OK(ctx, image_alloc(ctx, &w, s->crop_w, s->crop_h, 3));
    for (int y = 0; y < s->crop_h; y++)
        for (int x = 0; x < s->crop_w; x++) {
            double u = (x + 0.5) / s->crop_w - cx, v = (y + 0.5) / s->crop_h - cy;
            double q = 1.0 - (u * u + v * v) / (r * r), f = q > 0 ? q * q : 0.0;
            float *p = w.data + 3 * ((size_t)y * s->crop_w + x);
            p[0] = (float)(f * (1.0 + u)), p[1] = (float)(f * (1.0 - 2.0 * v)), p[2] = (float)(f * 0.5);
        }
    return w;
}

typedef struct moving_check {
    int spp, seeds;       /* adjoint passes */
    int fd_spp, fd_seeds; /* pairs of renders */
    float h;
    int boundary;         /* with the boundary terms (else --no-boundary) */
    int boundary_spp;
    int light_under_asan; /* the sanitized run (test_sanitized) takes one pass of each and compares nothing */
} moving_check;

/* PRB and RB against central differences along motion m of mesh `name`;
 * returns PRB's estimate and (through *fd_out) the finite differences. */
static grad_estimate check_motion(pbdr_context *ctx, pbdr_scene *sc, const char *what, const char *name, motion m,
                                  const image *w, moving_check c, grad_estimate *fd_out)
{
    param *p = grad_param(sc, name);
    motion_entries me = motion_entries_of(p, m);
    if (c.light_under_asan && test_sanitized()) {
        /* the code paths, not the statistics (minutes under ASan) */
        adjoint_options o = {.sensor = 0, .spp = 1, .no_boundary = !c.boundary, .boundary_spp = 1};
        grad_estimate prb = grad_adjoint_along(ctx, sc, p, me.e, me.weight, w, o, 1, 200000);
        o.method = PBDR_GRAD_RB;
        grad_estimate rb = grad_adjoint_along(ctx, sc, p, me.e, me.weight, w, o, 1, 300000);
        CHECK_MSG(prb.nonfinite == 0 && rb.nonfinite == 0, "%s: non-finite contributions", what);
        printf("    %-44s sanitized run: one pass each, prb %.4g, rb %.4g\n", what, prb.mean, rb.mean);
        motion_entries_free(&me);
        if (fd_out)
            *fd_out = prb;
        return prb;
    }
    grad_estimate fd = grad_fd_along(ctx, sc, p, me.e, me.weight, c.h, w, c.fd_spp, c.fd_seeds, 100);
    adjoint_options o = {.sensor = 0, .spp = c.spp, .no_boundary = !c.boundary, .boundary_spp = c.boundary_spp};
    grad_estimate prb = grad_adjoint_along(ctx, sc, p, me.e, me.weight, w, o, c.seeds, 200000);
    o.method = PBDR_GRAD_RB;
    grad_estimate rb = grad_adjoint_along(ctx, sc, p, me.e, me.weight, w, o, c.seeds, 300000);
    char label[256];
    snprintf(label, sizeof label, "%s prb", what);
    grad_check(label, "prb", prb, "fd", fd, 0.03, 0.10);
    snprintf(label, sizeof label, "%s rb", what);
    grad_check(label, "rb", rb, "fd", fd, 0.03, 0.10);
    snprintf(label, sizeof label, "%s rb vs prb", what);
    grad_check(label, "rb", rb, "prb", prb, 0.0, 0.10);
    motion_entries_free(&me);
    if (fd_out)
        *fd_out = fd;
    return prb;
}

/* PRB alone along m (e.g. without the boundary terms, to show what they carry). */
static grad_estimate prb_motion(pbdr_context *ctx, pbdr_scene *sc, const char *name, motion m, const image *w,
                                moving_check c)
{
    param *p = grad_param(sc, name);
    motion_entries me = motion_entries_of(p, m);
    adjoint_options o = {.sensor = 0, .spp = c.spp, .no_boundary = !c.boundary, .boundary_spp = c.boundary_spp};
    grad_estimate g = grad_adjoint_along(ctx, sc, p, me.e, me.weight, w, o, c.seeds, 400000);
    motion_entries_free(&me);
    return g;
}

/* ------------------------------------------------ light after a bounce */

/* A floor lit only by light bouncing off a small ceiling (a sun shines up
 * at the ceiling and reaches the floor's back only), moved along its
 * normal: the camera vertex slides along its ray, the ceiling vertex it
 * sampled stays attached to the ceiling, and the geometry term between them
 * changes. Before the moving-geometry term every bounce, PRB gave 0 here:
 * the per-vertex normal terms cancel. */
TEST(moving_floor_lit_indirectly)
{
    pbdr_context *ctx = test_context(0);
    pbdr_scene *sc = grad_load_scene(ctx,
        "<scene version='3.0.0'>"
        "<integrator type='path'><integer name='max_depth' value='3'/></integrator>"
        "<sensor type='perspective'><float name='fov' value='40'/>"
        " <transform name='to_world'><lookat origin='0,1.5,-1' target='0,0,0.5' up='0,1,0'/></transform>"
        " <film type='hdrfilm'><integer name='width' value='16'/><integer name='height' value='16'/>"
        "  <rfilter type='box'/></film></sensor>"
        "<shape type='rectangle' id='floor'><transform name='to_world'><scale value='4'/><rotate x='1' angle='-90'/>"
        " </transform><bsdf type='diffuse'><rgb name='reflectance' value='0.7,0.6,0.5'/></bsdf></shape>"
        "<shape type='rectangle' id='ceiling'><transform name='to_world'><scale value='1.5'/><rotate x='1' angle='90'/>"
        "  <translate y='2'/></transform><bsdf type='diffuse'><rgb name='reflectance' value='0.8'/></bsdf></shape>"
        "<emitter type='directional'><vector name='direction' value='1,0.3,0'/><rgb name='irradiance' value='10'/>"
        "</emitter></scene>");
    image w = grad_mean_weighting(ctx, sc, 1, 1, 1);
    moving_check c = {.spp = 16, .seeds = 16, .fd_spp = 64, .fd_seeds = 64, .h = 0.02f, .boundary = 1};
    grad_estimate fd;
    check_motion(ctx, sc, "floor along its normal", "floor.vertex_positions",
                 (motion){MOVE_TRANSLATE, v3(0.f, 1.f, 0.f)}, &w, c, &fd);
    CHECK_MSG(fd.mean > 0.0, "the floor brightens as it nears the ceiling: fd %g", fd.mean);
    image_free(&w);
    pbdr_scene_release(sc);
    pbdr_context_release(ctx);
}

/* ----------------------------------------------- texture at a moved uv */

/* A w x h RGB texture of smooth random values in [lo, hi] (EXR: linear). */
static void write_texture(pbdr_context *ctx, const char *name, int w, int h, float lo, float hi)
{
    image img;
    REQUIRE_OK(ctx, image_alloc(ctx, &img, w, h, 3));
    for (int i = 0; i < w * h * 3; i++)
        img.data[i] = lo + (hi - lo) * (float)((i * 7919 + 13) % 101) / 100.f;
    REQUIRE_OK(ctx, image_write(ctx, test_path(name), &img));
    image_free(&img);
}

/* A textured quad filling the view slides in its plane under a sun: only
 * the uv the camera vertex sees moves (its barycentrics slide), so without
 * the texture's derivative along the surface the gradient would be 0. */
TEST(moving_textured_quad_slides)
{
    pbdr_context *ctx = test_context(0);
    write_texture(ctx, "slide.exr", 6, 5, 0.1f, 0.9f);
    pbdr_scene *sc = grad_load_scene(ctx,
        "<scene version='3.0.0'>"
        "<integrator type='path'><integer name='max_depth' value='2'/></integrator>"
        "<sensor type='perspective'><float name='fov' value='30'/>"
        " <transform name='to_world'><lookat origin='0,0,-3' target='0,0,0' up='0,1,0'/></transform>"
        " <film type='hdrfilm'><integer name='width' value='16'/><integer name='height' value='16'/>"
        "  <rfilter type='box'/></film></sensor>"
        "<shape type='rectangle' id='quad'><transform name='to_world'><scale value='3'/><rotate y='1' angle='180'/>"
        " </transform><bsdf type='diffuse'><texture type='bitmap' name='reflectance'>"
        "  <string name='filename' value='slide.exr'/></texture></bsdf></shape>"
        "<emitter type='directional'><vector name='direction' value='0.2,-0.3,1'/><rgb name='irradiance' value='3'/>"
        "</emitter></scene>");
    image w = signed_weighting(ctx, sc);
    moving_check c = {.spp = 8, .seeds = 16, .fd_spp = 8, .fd_seeds = 16, .h = 0.02f, .boundary = 1};
    check_motion(ctx, sc, "textured quad, sideways", "quad.vertex_positions",
                 (motion){MOVE_TRANSLATE, v3(1.f, 0.f, 0.f)}, &w, c, NULL);
    check_motion(ctx, sc, "textured quad, turned in its plane", "quad.vertex_positions",
                 (motion){MOVE_ROTATE, v3(0.f, 0.f, 1.f)}, &w, c, NULL);
    image_free(&w);
    pbdr_scene_release(sc);
    pbdr_context_release(ctx);
}

/* ----------------------------------------------- behind a Dirac lobe */

/* A copper mirror fills the view and reflects a diffuse wall lit by a point
 * light close to it: the wall's vertex slides along the reflected ray, a
 * function of the camera ray, the mirror's point and its normal. Moving the
 * wall along its normal changes the distance to the light; turning the
 * mirror sweeps the reflected rays over the wall (and changes the Fresnel
 * factor of the reflection). */
static const char *mirror_scene =
    "<scene version='3.0.0'>"
    "<integrator type='path'><integer name='max_depth' value='3'/></integrator>"
    "<sensor type='perspective'><float name='fov' value='24'/>"
    " <transform name='to_world'><lookat origin='0,0,-3' target='0,0,0' up='0,1,0'/></transform>"
    " <film type='hdrfilm'><integer name='width' value='16'/><integer name='height' value='16'/>"
    "  <rfilter type='box'/></film></sensor>"
    "<shape type='rectangle' id='mirror'><transform name='to_world'><scale value='2'/><rotate y='1' angle='180'/>"
    "  <rotate y='1' angle='25'/></transform>"
    " <bsdf type='conductor'><string name='material' value='Cu'/></bsdf></shape>"
    "<shape type='rectangle' id='wall'><transform name='to_world'><scale value='4'/><rotate y='1' angle='90'/>"
    "  <translate x='-2'/></transform><bsdf type='diffuse'><rgb name='reflectance' value='0.8,0.7,0.6'/></bsdf></shape>"
    "<emitter type='point'><point name='position' value='-1.4,0.3,-1.4'/><rgb name='intensity' value='2'/></emitter>"
    "</scene>";

TEST(moving_wall_seen_in_a_mirror)
{
    pbdr_context *ctx = test_context(0);
    pbdr_scene *sc = grad_load_scene(ctx, mirror_scene);
    image w = signed_weighting(ctx, sc);
    moving_check c = {.spp = 8, .seeds = 32, .fd_spp = 8, .fd_seeds = 32, .h = 0.01f, .boundary = 1};
    check_motion(ctx, sc, "wall behind a mirror, along its normal", "wall.vertex_positions",
                 (motion){MOVE_TRANSLATE, v3(1.f, 0.f, 0.f)}, &w, c, NULL);
    check_motion(ctx, sc, "mirror turned", "mirror.vertex_positions", (motion){MOVE_ROTATE, v3(0.f, 1.f, 0.f)}, &w,
                 c, NULL);
    check_motion(ctx, sc, "mirror tilted", "mirror.vertex_positions", (motion){MOVE_ROTATE, v3(1.f, 0.f, 0.f)}, &w,
                 c, NULL);
    image_free(&w);
    pbdr_scene_release(sc);
    pbdr_context_release(ctx);
}

/* ------------------------------------------- a non-diffuse BSDF moving */

/* A rough copper quad filling the view, its highlight from a small area
 * light beside the camera: moving it along its normal and turning it
 * changes wi, wo and the half vector at every camera vertex (the direction
 * derivatives of roughconductor) and the light sample's geometry term. */
TEST(moving_rough_conductor_under_an_area_light)
{
    pbdr_context *ctx = test_context(0);
    pbdr_scene *sc = grad_load_scene(ctx,
        "<scene version='3.0.0'>"
        "<integrator type='path'><integer name='max_depth' value='2'/></integrator>"
        "<sensor type='perspective'><float name='fov' value='30'/>"
        " <transform name='to_world'><lookat origin='0,0,-3' target='0,0,0' up='0,1,0'/></transform>"
        " <film type='hdrfilm'><integer name='width' value='16'/><integer name='height' value='16'/>"
        "  <rfilter type='box'/></film></sensor>"
        "<shape type='rectangle' id='quad'><transform name='to_world'><scale value='3'/><rotate y='1' angle='180'/>"
        " </transform><bsdf type='roughconductor'><string name='material' value='Cu'/>"
        "  <string name='distribution' value='ggx'/><float name='alpha' value='0.25'/></bsdf></shape>"
        "<shape type='rectangle'><transform name='to_world'><scale value='0.2'/><translate value='0.5,0.4,-1.5'/>"
        " </transform><emitter type='area'><rgb name='radiance' value='30'/></emitter></shape>"
        "</scene>");
    image w = signed_weighting(ctx, sc);
    moving_check c = {.spp = 8, .seeds = 16, .fd_spp = 8, .fd_seeds = 16, .h = 0.01f, .boundary = 1};
    check_motion(ctx, sc, "rough conductor along its normal", "quad.vertex_positions",
                 (motion){MOVE_TRANSLATE, v3(0.f, 0.f, 1.f)}, &w, c, NULL);
    check_motion(ctx, sc, "rough conductor turned", "quad.vertex_positions", (motion){MOVE_ROTATE, v3(0.f, 1.f, 0.f)},
                 &w, c, NULL);
    image_free(&w);
    pbdr_scene_release(sc);
    pbdr_context_release(ctx);
}

/* --------------------------------------------- smooth normals, stretched */

/* A UV sphere from an OBJ without normals (the loader computes
 * angle-weighted vertex normals, and recomputes them after every write):
 * its shading normals depend on every face around each corner, through the
 * faces' normals and their corner angles. */
static void write_ball(const char *name, int rings, int segs)
{
    char *obj = malloc(1 << 16);
    size_t len = 0, cap = 1 << 16;
    len += (size_t)snprintf(obj + len, cap - len, "v 0 1 0\nv 0 -1 0\n");
    for (int i = 1; i < rings; i++)
        for (int j = 0; j < segs; j++) {
            double th = M_PI * i / rings, ph = 2 * M_PI * j / segs;
            len += (size_t)snprintf(obj + len, cap - len, "v %.6f %.6f %.6f\n", sin(th) * cos(ph), cos(th),
                                    sin(th) * sin(ph));
        }
    /* vertex (ring i, segment j) is 3 + (i - 1) * segs + j in OBJ numbering */
    for (int j = 0; j < segs; j++) {
        int a = 3 + j, b = 3 + (j + 1) % segs;
        len += (size_t)snprintf(obj + len, cap - len, "f 1 %d %d\n", b, a);
        int c = 3 + (rings - 2) * segs + j, d = 3 + (rings - 2) * segs + (j + 1) % segs;
        len += (size_t)snprintf(obj + len, cap - len, "f 2 %d %d\n", c, d);
    }
    for (int i = 1; i < rings - 1; i++)
        for (int j = 0; j < segs; j++) {
            int a = 3 + (i - 1) * segs + j, b = 3 + (i - 1) * segs + (j + 1) % segs, c = a + segs, d = b + segs;
            len += (size_t)snprintf(obj + len, cap - len, "f %d %d %d\nf %d %d %d\n", a, b, d, a, d, c);
        }
    test_write_bytes(test_path(name), obj, len);
    free(obj);
}

static const char *ball_scene =
    "<scene version='3.0.0'>"
    "<integrator type='path'><integer name='max_depth' value='2'/></integrator>"
    "<sensor type='perspective'><float name='fov' value='40'/>"
    " <transform name='to_world'><lookat origin='0,0,-3' target='0,0,0' up='0,1,0'/></transform>"
    " <film type='hdrfilm'><integer name='width' value='24'/><integer name='height' value='24'/>"
    "  <rfilter type='box'/></film></sensor>"
    "<shape type='obj' id='ball'><string name='filename' value='ball.obj'/>"
    " <transform name='to_world'><scale value='0.8'/></transform>"
    " <bsdf type='diffuse'><rgb name='reflectance' value='0.8,0.6,0.4'/></bsdf></shape>"
    "<shape type='rectangle'><transform name='to_world'><scale value='0.4'/>"
    "  <lookat origin='0.4,0.6,-2.6' target='0,0,0' up='0,1,0'/></transform>"
    " <emitter type='area'><rgb name='radiance' value='20'/></emitter></shape>"
    "</scene>";

/* Inside its outline (a weighting that vanishes well within it), the ball's
 * shading alone: the interior term is the whole answer. */
TEST(moving_smooth_ball_interior)
{
    pbdr_context *ctx = test_context(0);
    write_ball("ball.obj", 10, 16);
    pbdr_scene *sc = grad_load_scene(ctx, ball_scene);
    image w = disk_weighting(ctx, sc, 0.5, 0.5, 0.26);
    moving_check c = {.spp = 8, .seeds = 16, .fd_spp = 8, .fd_seeds = 16, .h = 0.01f, .boundary = 1};
    check_motion(ctx, sc, "smooth ball scaled", "ball.vertex_positions", (motion){MOVE_SCALE, v3s(0.f)}, &w, c, NULL);
    check_motion(ctx, sc, "smooth ball stretched", "ball.vertex_positions", (motion){MOVE_STRETCH, v3s(0.f)}, &w, c,
                 NULL);
    check_motion(ctx, sc, "smooth ball translated", "ball.vertex_positions",
                 (motion){MOVE_TRANSLATE, v3(1.f, 0.5f, 0.2f)}, &w, c, NULL);
    image_free(&w);
    pbdr_scene_release(sc);
    pbdr_context_release(ctx);
}

/* The whole image: the outline moves too, and the boundary term carries
 * that part (without it the gradient is off by far more than 10%). */
TEST(moving_smooth_ball_with_outline)
{
    pbdr_context *ctx = test_context(0);
    write_ball("ball.obj", 10, 16);
    pbdr_scene *sc = grad_load_scene(ctx, ball_scene);
    image w = signed_weighting(ctx, sc);
    moving_check c = {.spp = 8, .seeds = 16, .fd_spp = 64, .fd_seeds = 16, .h = 0.02f, .boundary = 1,
                      .boundary_spp = 16};
    motion m = {MOVE_STRETCH, v3s(0.f)};
    grad_estimate fd;
    check_motion(ctx, sc, "smooth ball stretched, whole image", "ball.vertex_positions", m, &w, c, &fd);
    c.boundary = 0;
    grad_estimate interior = prb_motion(ctx, sc, "ball.vertex_positions", m, &w, c);
    printf("    without the boundary term: prb %.6g +- %.2g\n", interior.mean, interior.sem);
    CHECK_MSG(fabs(interior.mean - fd.mean) > 0.1 * fabs(fd.mean) + 4 * interior.sem,
              "the outline's part is negligible: interior %g, fd %g", interior.mean, fd.mean);
    image_free(&w);
    pbdr_scene_release(sc);
    pbdr_context_release(ctx);
}

/* ------------------------------------------------------ a moving light */

/* A small area light (out of view) moves over a floor: next-event samples
 * attached to its triangles and BSDF-sampled hits on it, both in area
 * measure, carry the whole derivative. Its outline, as seen from the floor,
 * borders its own (attached) surface on one side and nothing on the other:
 * the shadow boundary term must add nothing, or it would count the light's
 * motion twice. */
TEST(moving_area_light_over_a_floor)
{
    pbdr_context *ctx = test_context(0);
    pbdr_scene *sc = grad_load_scene(ctx,
        "<scene version='3.0.0'>"
        "<integrator type='path'><integer name='max_depth' value='3'/></integrator>"
        "<sensor type='perspective'><float name='fov' value='35'/>"
        " <transform name='to_world'><lookat origin='0,2,-2' target='0,0,0' up='0,1,0'/></transform>"
        " <film type='hdrfilm'><integer name='width' value='16'/><integer name='height' value='16'/>"
        "  <rfilter type='box'/></film></sensor>"
        "<shape type='rectangle' id='floor'><transform name='to_world'><scale value='5'/><rotate x='1' angle='-90'/>"
        " </transform><bsdf type='diffuse'><rgb name='reflectance' value='0.7,0.6,0.5'/></bsdf></shape>"
        "<shape type='rectangle' id='light'><transform name='to_world'><scale value='0.3'/><rotate x='1' angle='90'/>"
        "  <translate value='0.3,1.2,0'/></transform><emitter type='area'><rgb name='radiance' value='10'/></emitter>"
        "</shape></scene>");
    image w = signed_weighting(ctx, sc);
    moving_check c = {.spp = 8, .seeds = 16, .fd_spp = 8, .fd_seeds = 16, .h = 0.01f, .boundary = 1,
                      .boundary_spp = 16};
    motion sideways = {MOVE_TRANSLATE, v3(1.f, 0.f, 0.2f)}, turned = {MOVE_ROTATE, v3(0.f, 0.f, 1.f)};
    grad_estimate fd;
    grad_estimate prb =
        check_motion(ctx, sc, "area light moved sideways", "light.vertex_positions", sideways, &w, c, &fd);
    check_motion(ctx, sc, "area light turned", "light.vertex_positions", turned, &w, c, NULL);
    /* The boundary term adds nothing here: the same without it. */
    c.boundary = 0;
    grad_estimate interior = prb_motion(ctx, sc, "light.vertex_positions", sideways, &w, c);
    grad_check("area light moved sideways, without the boundary term", "prb", interior, "prb with it", prb, 0.0, 0.10);
    image_free(&w);
    pbdr_scene_release(sc);
    pbdr_context_release(ctx);
}

/* ------------------------------------------------------------- media */

/* Moving surfaces in absorbing media: the transmittance of every segment
 * that ends at or leaves a moving vertex (camera rays, BSDF samples, shadow
 * rays), through the fixed interfaces a moving line crosses and a grid's
 * field. (A collision next to a moving vertex is refused: moving.h.) */

/* A floor lit by an area light above and by a wall beside it, lifted
 * through fog (the sensor's medium, or a shape the scene adds: printf
 * arguments), against central differences. */
#define FLOOR_AREA_LIGHT                                                                                         \
    "<shape type='rectangle'><transform name='to_world'><scale value='0.5'/><rotate x='1' angle='90'/>"          \
    "  <translate value='0.3,2,0.6'/></transform><emitter type='area'><rgb name='radiance' value='12'/>"        \
    " </emitter></shape>"
#define FLOOR_POINT_LIGHT "<emitter type='point'><point name='position' value='0.3,2,0.6'/><rgb name='intensity' value='3'/></emitter>"

static void check_floor_lifted_in(const char *sensor_medium, const char *fog_shape, const char *light, int seeds,
                                  const char *what)
{
    pbdr_context *ctx = test_context(0);
    char xml[4096];
    snprintf(xml, sizeof xml,
             "<scene version='3.0.0'>"
             "<integrator type='volpath'><integer name='max_depth' value='4'/></integrator>"
             "<sensor type='perspective'><float name='fov' value='40'/>"
             " <transform name='to_world'><lookat origin='0,1.5,-1' target='0,0,0.5' up='0,1,0'/></transform>"
             " <film type='hdrfilm'><integer name='width' value='12'/><integer name='height' value='12'/>"
             "  <rfilter type='box'/></film>%s</sensor>%s"
             "<shape type='rectangle' id='floor'><transform name='to_world'><scale value='4'/>"
             "  <rotate x='1' angle='-90'/><translate y='%s'/></transform>"
             " <bsdf type='diffuse'><rgb name='reflectance' value='0.7,0.6,0.5'/></bsdf></shape>"
             "<shape type='rectangle'><transform name='to_world'><scale value='3'/><rotate y='1' angle='-90'/>"
             "  <translate value='1.2,1,0'/></transform>"
             " <bsdf type='diffuse'><rgb name='reflectance' value='0.8'/></bsdf></shape>%s</scene>",
             sensor_medium, fog_shape, *fog_shape ? "0.3" : "0", light);
    pbdr_scene *sc = grad_load_scene(ctx, xml);
    image w = grad_mean_weighting(ctx, sc, 1, 1, 1);
    moving_check c = {.spp = 16, .seeds = seeds, .fd_spp = 64, .fd_seeds = seeds < 32 ? 2 * seeds : 64, .h = 0.02f,
                      .boundary = 1, .boundary_spp = 1, .light_under_asan = 1};
    check_motion(ctx, sc, what, "floor.vertex_positions", (motion){MOVE_TRANSLATE, v3(0.f, 1.f, 0.f)}, &w, c, NULL);
    image_free(&w);
    pbdr_scene_release(sc);
    pbdr_context_release(ctx);
}

/* The camera in the fog (extinction per channel): every camera ray's,
 * shadow ray's and bounce's length through it changes. */
TEST(moving_floor_lifted_in_absorbing_fog)
{
    check_floor_lifted_in("<medium type='homogeneous'><rgb name='albedo' value='0'/>"
                              "<rgb name='sigma_t' value='0.4,0.6,0.8'/></medium>",
                              "", FLOOR_AREA_LIGHT, 16, "floor lifted in absorbing fog");
}

/* The floor inside a layer of fog (a null box), the camera and the light
 * above it: the floor's shadow rays and bounces cross the layer's fixed top
 * where the floor's motion moves them. */
TEST(moving_floor_lifted_in_an_absorbing_fog_layer)
{
    check_floor_lifted_in("",
                              "<shape type='cube'><transform name='to_world'><scale value='5,0.5,5'/>"
                              "<translate y='0.5'/></transform><bsdf type='null'/>"
                              "<medium type='homogeneous' name='interior'><rgb name='albedo' value='0'/>"
                              "<rgb name='sigma_t' value='0.8,1,1.2'/></medium></shape>",
                              FLOOR_AREA_LIGHT, 16, "floor lifted in an absorbing fog layer");
}

/* The same layer holding a lumpy grid: the lines the floor's motion moves
 * also slide through the grid's field (one point per piece samples it). */
static double layer_lumps(int x, int y, int z) { return 0.3 + 0.5 * ((x * 3 + y * 5 + z * 7) % 4); }

TEST(moving_floor_lifted_in_an_absorbing_grid_layer)
{
    pbdr_context *ctx = test_context(0);
    grad_write_vol(ctx, "layer_lumps.vol", 6, layer_lumps);
    pbdr_context_release(ctx);
    check_floor_lifted_in("",
                              "<shape type='cube'><transform name='to_world'><scale value='5,0.5,5'/>"
                              "<translate y='0.5'/></transform><bsdf type='null'/>"
                              "<medium type='heterogeneous' name='interior'><volume type='gridvolume' name='sigma_t'>"
                              "<string name='filename' value='layer_lumps.vol'/><transform name='to_world'>"
                              "<scale value='10,1,10'/><translate value='-5,0,-5'/></transform></volume>"
                              "<rgb name='albedo' value='0'/></medium></shape>",
                              FLOOR_AREA_LIGHT, 40, "floor lifted in an absorbing grid layer");
}

/* The floor inside a layer of forward-scattering fog under the small area
 * light: the floor's collisions' light samples and the emission their
 * rays meet are attached to the light (area measure). Holding their
 * direction instead gave heavy-tailed noise here (a light sample sliding
 * on the light takes 1 / cos of its grazing rays): 0.035 at 256 seeds,
 * against 0.0096 at 64 now. */
TEST(moving_floor_lifted_in_a_scattering_fog_layer)
{
    check_floor_lifted_in("",
                          "<shape type='cube'><transform name='to_world'><scale value='5,0.5,5'/>"
                          "<translate y='0.5'/></transform><bsdf type='null'/>"
                          "<medium type='homogeneous' name='interior'><rgb name='albedo' value='0.9'/>"
                          "<phase type='hg'><float name='g' value='0.5'/></phase>"
                          "<rgb name='sigma_t' value='0.8,1,1.2'/></medium></shape>",
                          FLOOR_AREA_LIGHT, 96, "floor lifted in a scattering fog layer");
}

/* Moving surfaces in scattering media: a collision is held at its distance
 * along its ray, a surface reached from one slides along the collision's
 * held direction, and where a ray's end on the moving surface moves, the
 * in-scattering integral's limit moves with it (moving.c, "medium
 * vertices"). A textured quad inside a layer of forward-scattering fog (a
 * null box), lit by a point light in front of the layer; `medium` is the
 * layer's interior medium. */
#define FOG_POINT_LIGHT \
    "<emitter type='point'><point name='position' value='0.4,0.3,-0.8'/><rgb name='intensity' value='2'/></emitter>"

static pbdr_scene *quad_in_fog(pbdr_context *ctx, const char *medium, const char *light)
{
    write_texture(ctx, "fog_quad.exr", 5, 4, 0.2f, 0.9f);
    char xml[4096];
    snprintf(xml, sizeof xml,
             "<scene version='3.0.0'>"
             "<integrator type='volpath'><integer name='max_depth' value='6'/></integrator>"
             "<sensor type='perspective'><float name='fov' value='24'/>"
             " <transform name='to_world'><lookat origin='0,0,-3' target='0,0,0' up='0,1,0'/></transform>"
             " <film type='hdrfilm'><integer name='width' value='16'/><integer name='height' value='16'/>"
             "  <rfilter type='box'/></film></sensor>"
             "<shape type='cube'><transform name='to_world'><scale value='3,3,0.4'/></transform><bsdf type='null'/>"
             "%s</shape>"
             "<shape type='rectangle' id='quad'><transform name='to_world'><rotate y='1' angle='160'/></transform>"
             " <bsdf type='diffuse'><texture type='bitmap' name='reflectance'>"
             "  <string name='filename' value='fog_quad.exr'/></texture></bsdf></shape>"
             "%s</scene>",
             medium, light);
    return grad_load_scene(ctx, xml);
}

/* PRB and RB against central differences along m for quad_in_fog's quad
 * (64 adjoint seeds of 8 spp, fd_seeds pairs of 8-spp renders). */
static void check_quad_in_fog(pbdr_context *ctx, pbdr_scene *sc, motion m, int fd_seeds, const char *what,
                              grad_estimate *fd)
{
    image w = signed_weighting(ctx, sc);
    moving_check c = {.spp = 8, .seeds = 64, .fd_spp = 8, .fd_seeds = fd_seeds, .h = 0.01f, .boundary = 1,
                      .light_under_asan = 1};
    check_motion(ctx, sc, what, "quad.vertex_positions", m, &w, c, fd);
    image_free(&w);
}

#define HG_FOG                                                                                              \
    "<medium type='homogeneous' name='interior'><rgb name='albedo' value='0.9,0.8,0.7'/>"                  \
    "<phase type='hg'><float name='g' value='0.5'/></phase><float name='sigma_t' value='1'/></medium>"

TEST(moving_quad_in_scattering_fog)
{
    pbdr_context *ctx = test_context(0);
    pbdr_scene *sc = quad_in_fog(ctx, HG_FOG, FOG_POINT_LIGHT);
    motion pushed = {MOVE_TRANSLATE, v3(0.f, 0.f, 1.f)};
    check_quad_in_fog(ctx, sc, (motion){MOVE_TRANSLATE, v3(1.f, 0.3f, 0.f)}, 256, "quad in fog, sideways", NULL);
    grad_estimate fd;
    check_quad_in_fog(ctx, sc, pushed, 256, "quad in fog, pushed", &fd);
    if (!test_sanitized()) {
        /* Without the in-scattering limit (the fog in front of the quad
         * grows as it recedes) the estimate is far off. */
        image w = signed_weighting(ctx, sc);
        setenv("PBDR_MOVING_LIMIT", "0", 1);
        grad_estimate without =
            prb_motion(ctx, sc, "quad.vertex_positions", pushed, &w, (moving_check){.spp = 8, .seeds = 64, .boundary = 1});
        unsetenv("PBDR_MOVING_LIMIT");
        image_free(&w);
        double se = sqrt(without.sem * without.sem + fd.sem * fd.sem);
        printf("    without the in-scattering limit: prb %g +- %.2g against fd %g (%.0f standard errors)\n",
               without.mean, without.sem, fd.mean, fabs(without.mean - fd.mean) / se);
        CHECK_MSG(fabs(without.mean - fd.mean) > 6.0 * se, "the limit term carries nothing: %g vs %g", without.mean,
                  fd.mean);
    }
    pbdr_scene_release(sc);
    pbdr_context_release(ctx);
}

/* The same under a small area light in front of the layer. A collision's
 * light sample, and the emission its phase-sampled ray meets, are in area
 * measure over the light (attached to it); the rest of what such a ray
 * brings is in directions. Holding the light sample's direction instead
 * (and taking the light's outline as a boundary term at collisions) was
 * 9 % low here: -0.329 +- 0.005 against finite differences of -0.360. */
TEST(moving_quad_in_scattering_fog_under_an_area_light)
{
    pbdr_context *ctx = test_context(0);
    pbdr_scene *sc = quad_in_fog(ctx, HG_FOG,
                                 "<shape type='rectangle'><transform name='to_world'><scale value='0.3'/>"
                                 "<translate value='0.4,0.3,-0.8'/></transform><emitter type='area'>"
                                 "<rgb name='radiance' value='6'/></emitter></shape>");
    check_quad_in_fog(ctx, sc, (motion){MOVE_TRANSLATE, v3(0.f, 0.f, 1.f)}, 512,
                      "quad in fog under an area light, pushed", NULL);
    pbdr_scene_release(sc);
    pbdr_context_release(ctx);
}

/* The same layer holding a lumpy scattering grid: a collision that moves
 * with the quad slides through the grid's field (its sigma_s there, and the
 * transmittance of the segments it ends). */
static double fog_lumps(int x, int y, int z) { return 0.4 + 0.4 * ((x * 3 + y * 5 + z * 7) % 4); }

TEST(moving_quad_in_a_scattering_grid)
{
    pbdr_context *ctx = test_context(0);
    grad_write_vol(ctx, "fog_lumps.vol", 6, fog_lumps);
    pbdr_scene *sc = quad_in_fog(ctx, "<medium type='heterogeneous' name='interior'>"
                                      "<volume type='gridvolume' name='sigma_t'>"
                                      "<string name='filename' value='fog_lumps.vol'/><transform name='to_world'>"
                                      "<scale value='6,6,0.8'/><translate value='-3,-3,-0.4'/></transform></volume>"
                                      "<rgb name='albedo' value='0.8'/></medium>",
                                 FOG_POINT_LIGHT);
    check_quad_in_fog(ctx, sc, (motion){MOVE_TRANSLATE, v3(0.2f, 0.f, 1.f)}, 256, "quad in a grid, pushed", NULL);
    pbdr_scene_release(sc);
    pbdr_context_release(ctx);
}

/* A moving dielectric that bounds a scattering medium (glass holding fog):
 * the path's vertices on it refract, the collisions behind it move with
 * the refracted rays, and the surfaces seen from them slide. */
TEST(moving_foggy_glass_slab)
{
    pbdr_context *ctx = test_context(0);
    write_texture(ctx, "glass_fog.exr", 5, 4, 0.2f, 0.9f);
    pbdr_scene *sc = grad_load_scene(ctx,
        "<scene version='3.0.0'>"
        "<integrator type='volpath'><integer name='max_depth' value='8'/></integrator>"
        "<sensor type='perspective'><float name='fov' value='24'/>"
        " <transform name='to_world'><lookat origin='0,0,-3' target='0,0,0' up='0,1,0'/></transform>"
        " <film type='hdrfilm'><integer name='width' value='16'/><integer name='height' value='16'/>"
        "  <rfilter type='box'/></film></sensor>"
        "<shape type='cube' id='slab'><transform name='to_world'><scale value='2,2,0.4'/><rotate y='1' angle='20'/>"
        "  <rotate x='1' angle='10'/><translate z='-1.2'/></transform>"
        " <bsdf type='dielectric'><float name='int_ior' value='1.5'/></bsdf>"
        " <medium type='homogeneous' name='interior'><rgb name='albedo' value='0.9,0.8,0.7'/>"
        "  <phase type='hg'><float name='g' value='0.6'/></phase><float name='sigma_t' value='1'/></medium></shape>"
        "<shape type='rectangle' id='quad'><transform name='to_world'><scale value='3'/><rotate y='1' angle='180'/>"
        " </transform><bsdf type='diffuse'><texture type='bitmap' name='reflectance'>"
        "  <string name='filename' value='glass_fog.exr'/></texture></bsdf></shape>"
        "<emitter type='point'><point name='position' value='0.4,0.3,-0.5'/><rgb name='intensity' value='2'/></emitter>"
        "</scene>");
    image w = signed_weighting(ctx, sc);
    moving_check c = {.spp = 8, .seeds = 16, .fd_spp = 8, .fd_seeds = 64, .h = 0.01f, .boundary = 1,
                      .light_under_asan = 1};
    check_motion(ctx, sc, "quad behind foggy glass, sideways", "quad.vertex_positions",
                 (motion){MOVE_TRANSLATE, v3(1.f, 0.3f, 0.f)}, &w, c, NULL);
    c.seeds = 64;
    c.fd_seeds = 256;
    check_motion(ctx, sc, "foggy glass slab moved", "slab.vertex_positions",
                 (motion){MOVE_TRANSLATE, v3(0.3f, 0.2f, 1.f)}, &w, c, NULL);
    image_free(&w);
    pbdr_scene_release(sc);
    pbdr_context_release(ctx);
}

/* ------------------------------------------------------------- limits */

/* Refused scenes are refused before any work, never a silent wrong number. */
static void expect_refused(const char *xml, const char *param_name, const char *message)
{
    pbdr_context *ctx = test_context(0);
    pbdr_scene *sc = grad_load_scene(ctx, xml);
    param *p = grad_param(sc, param_name);
    REQUIRE_OK(ctx, param_enable_grad(ctx, p));
    image w = grad_mean_weighting(ctx, sc, 1, 1, 1);
    adjoint_options o = {.sensor = 0, .spp = 4, .seed = 1};
    pbdr_status st = adjoint_render(ctx, sc, &o, &w, NULL);
    CHECK_MSG(st == PBDR_ERROR_UNSUPPORTED, "status %d", (int)st);
    CHECK_MSG(strstr(pbdr_last_error(ctx), message) != NULL, "message: %s", pbdr_last_error(ctx));
    image_free(&w);
    pbdr_scene_release(sc);
    pbdr_context_release(ctx);
}

/* Between two mirrors a camera ray bounces more often than the window of
 * vertices holds: what the chain would pull back past it is counted, not
 * lost silently (bench/README.md measures how much it is). A single
 * reflection loses nothing. */
static uint64_t dropped_in(const char *xml, const char *param_name)
{
    pbdr_context *ctx = test_context(0);
    pbdr_scene *sc = grad_load_scene(ctx, xml);
    REQUIRE_OK(ctx, param_enable_grad(ctx, grad_param(sc, param_name)));
    image w = grad_mean_weighting(ctx, sc, 1, 1, 1);
    adjoint_options o = {.sensor = 0, .spp = 4, .seed = 1, .no_boundary = 1};
    adjoint_stats st;
    REQUIRE_OK(ctx, adjoint_render(ctx, sc, &o, &w, &st));
    image_free(&w);
    pbdr_scene_release(sc);
    pbdr_context_release(ctx);
    return st.moving_dropped;
}

TEST(moving_long_dirac_chains_are_counted)
{
    char xml[4096];
    const char *corridor =
        "<scene version='3.0.0'><integrator type='path'><integer name='max_depth' value='%d'/></integrator>"
        "<sensor type='perspective'><float name='fov' value='5'/>"
        " <transform name='to_world'><lookat origin='0,0,-3' target='0.6,0,0' up='0,1,0'/></transform>"
        " <film type='hdrfilm'><integer name='width' value='8'/><integer name='height' value='8'/></film></sensor>"
        "<shape type='rectangle' id='left'><transform name='to_world'><scale value='20'/><rotate y='1' angle='90'/>"
        "  <translate x='-0.1'/></transform><bsdf type='conductor'/></shape>"
        "<shape type='rectangle'><transform name='to_world'><scale value='20'/><rotate y='1' angle='-90'/>"
        "  <translate x='0.1'/></transform><bsdf type='conductor'/></shape>"
        "<shape type='rectangle'><transform name='to_world'><scale value='20'/><rotate y='1' angle='180'/>"
        "  <translate z='%s'/></transform><bsdf type='diffuse'/></shape>"
        "<emitter type='point'><point name='position' value='0,0.3,%s'/></emitter></scene>";
    snprintf(xml, sizeof xml, corridor, 40, "12", "11.5");
    uint64_t long_chain = dropped_in(xml, "left.vertex_positions");
    snprintf(xml, sizeof xml, corridor, 40, "-2", "-2.5");
    uint64_t short_chain = dropped_in(xml, "left.vertex_positions");
    printf("    dropped: %llu with about 12 reflections, %llu with one\n", (unsigned long long)long_chain,
           (unsigned long long)short_chain);
    CHECK(long_chain > 0);
    CHECK(short_chain == 0);
}

/* A textured, point-lit quad seen through a tilted glass slab: two
 * refractions (and the reflections inside) before the quad's vertex, which
 * slides along the refracted ray. Moving the quad, and turning the slab
 * (which moves every refracted ray). */
TEST(moving_quad_seen_through_glass)
{
    pbdr_context *ctx = test_context(0);
    write_texture(ctx, "glass.exr", 5, 4, 0.2f, 0.9f);
    pbdr_scene *sc = grad_load_scene(ctx,
        "<scene version='3.0.0'>"
        "<integrator type='path'><integer name='max_depth' value='6'/></integrator>"
        "<sensor type='perspective'><float name='fov' value='24'/>"
        " <transform name='to_world'><lookat origin='0,0,-3' target='0,0,0' up='0,1,0'/></transform>"
        " <film type='hdrfilm'><integer name='width' value='16'/><integer name='height' value='16'/>"
        "  <rfilter type='box'/></film></sensor>"
        "<shape type='cube' id='slab'><transform name='to_world'><scale value='2,2,0.4'/><rotate y='1' angle='20'/>"
        "  <rotate x='1' angle='10'/><translate z='-1.2'/></transform>"
        " <bsdf type='dielectric'><float name='int_ior' value='1.5'/></bsdf></shape>"
        "<shape type='rectangle' id='quad'><transform name='to_world'><scale value='3'/><rotate y='1' angle='180'/>"
        " </transform><bsdf type='diffuse'><texture type='bitmap' name='reflectance'>"
        "  <string name='filename' value='glass.exr'/></texture></bsdf></shape>"
        "<emitter type='point'><point name='position' value='0.4,0.3,-0.5'/><rgb name='intensity' value='2'/></emitter>"
        "</scene>");
    image w = signed_weighting(ctx, sc);
    moving_check c = {.spp = 8, .seeds = 16, .fd_spp = 8, .fd_seeds = 16, .h = 0.01f, .boundary = 1};
    check_motion(ctx, sc, "quad behind glass, sideways", "quad.vertex_positions",
                 (motion){MOVE_TRANSLATE, v3(1.f, 0.3f, 0.f)}, &w, c, NULL);
    /* Finite differences are noisier here: each sample's choice between
     * reflection and refraction (u < F) flips with the angle. */
    c.fd_seeds = 64;
    check_motion(ctx, sc, "glass slab turned", "slab.vertex_positions", (motion){MOVE_ROTATE, v3(0.f, 1.f, 0.f)}, &w,
                 c, NULL);
    image_free(&w);
    pbdr_scene_release(sc);
    pbdr_context_release(ctx);
}
/* Long chains, path by path: a one-pixel film and one sample per pass, so
 * that a pass is one camera path (its film position from the seed) down a
 * corridor of two parallel mirrors to a point-lit wall, about ten
 * reflections (within the window). The path is deterministic after its
 * film position, so the adjoint must match central differences of that one
 * path (common random numbers); a path whose differences at two small steps
 * disagree (a change of the reflection count within the step) is skipped. */
TEST(moving_mirror_corridor_path_by_path)
{
    pbdr_context *ctx = test_context(0);
    pbdr_scene *sc = grad_load_scene(ctx,
        "<scene version='3.0.0'><integrator type='path'><integer name='max_depth' value='64'/>"
        "<integer name='rr_depth' value='100'/></integrator>"
        "<sensor type='perspective'><float name='fov' value='5'/>"
        " <transform name='to_world'><lookat origin='0,0,-3' target='0.6,0,0' up='0,1,0'/></transform>"
        " <film type='hdrfilm'><integer name='width' value='1'/><integer name='height' value='1'/></film></sensor>"
        "<shape type='rectangle' id='left'><transform name='to_world'><scale value='40'/><rotate y='1' angle='90'/>"
        "  <translate x='-0.1'/></transform><bsdf type='conductor'/></shape>"
        "<shape type='rectangle'><transform name='to_world'><scale value='40'/><rotate y='1' angle='-90'/>"
        "  <translate x='0.1'/></transform><bsdf type='conductor'/></shape>"
        "<shape type='rectangle'><transform name='to_world'><scale value='40'/><rotate y='1' angle='180'/>"
        "  <translate z='6'/></transform><bsdf type='diffuse'/></shape>"
        "<emitter type='point'><point name='position' value='0,0.3,5.5'/></emitter></scene>");
    image w = grad_mean_weighting(ctx, sc, 1, 0.5, 0.25);
    param *p = grad_param(sc, "left.vertex_positions");
    motion_entries me = motion_entries_of(p, (motion){MOVE_ROTATE, v3(0.f, 1.f, 0.f)});
    adjoint_options o = {.sensor = 0, .spp = 1, .no_boundary = 1};
    int compared = 0;
    for (int k = 0; k < 16; k++) {
        grad_estimate g = grad_adjoint_along(ctx, sc, p, me.e, me.weight, &w, o, 1, 1000 + (uint64_t)k);
        grad_estimate f1 = grad_fd_along(ctx, sc, p, me.e, me.weight, 1e-4f, &w, 1, 1, 1000 + (uint64_t)k);
        grad_estimate f2 = grad_fd_along(ctx, sc, p, me.e, me.weight, 5e-5f, &w, 1, 1, 1000 + (uint64_t)k);
        /* the float image rounds the differences: about 0.1 here, as the two steps show */
        double rounding = fabs(f1.mean - f2.mean);
        if (rounding > 0.02 * fabs(f1.mean) + 0.1)
            continue;
        compared++;
        CHECK_MSG(fabs(g.mean - f1.mean) <= 2.0 * rounding + 0.01 * fabs(f1.mean) + 0.1,
                  "path %d: adjoint %g, central differences %g (and %g at half the step)", k, g.mean, f1.mean, f2.mean);
    }
    printf("    %d of 16 paths compared\n", compared);
    CHECK(compared >= 10);
    motion_entries_free(&me);
    image_free(&w);
    pbdr_scene_release(sc);
    pbdr_context_release(ctx);
}

/* --------------------------------- emitters and shapes at a moved point */

/* An emitter whose radiance is a bitmap fills the view and slides: the
 * camera vertex's uv moves over the radiance texture. */
TEST(moving_textured_emitter_slides)
{
    pbdr_context *ctx = test_context(0);
    write_texture(ctx, "glow.exr", 4, 5, 0.5f, 3.f);
    pbdr_scene *sc = grad_load_scene(ctx,
        "<scene version='3.0.0'>"
        "<sensor type='perspective'><float name='fov' value='30'/>"
        " <transform name='to_world'><lookat origin='0,0,-3' target='0,0,0' up='0,1,0'/></transform>"
        " <film type='hdrfilm'><integer name='width' value='16'/><integer name='height' value='16'/>"
        "  <rfilter type='box'/></film></sensor>"
        "<shape type='rectangle' id='panel'><transform name='to_world'><scale value='3'/><rotate y='1' angle='180'/>"
        " </transform><emitter type='area'><texture type='bitmap' name='radiance'>"
        "  <string name='filename' value='glow.exr'/></texture></emitter></shape>"
        "</scene>");
    image w = signed_weighting(ctx, sc);
    moving_check c = {.spp = 8, .seeds = 48, .fd_spp = 8, .fd_seeds = 48, .h = 0.02f, .boundary = 1};
    check_motion(ctx, sc, "textured emitter, sideways", "panel.vertex_positions",
                 (motion){MOVE_TRANSLATE, v3(1.f, 0.4f, 0.f)}, &w, c, NULL);
    image_free(&w);
    pbdr_scene_release(sc);
    pbdr_context_release(ctx);
}

/* A turning mirror reflects an environment map (the escaped ray's direction
 * follows the mirror), and, in front of it, textured analytic shapes (a
 * sphere, a disk) under a sun: the vertex on them slides along the
 * reflected ray, its normal (the sphere's curvature) and uv with it. */
static void check_mirror_reflecting(const char *what, const char *seen, float h, int fd_seeds)
{
    pbdr_context *ctx = test_context(0);
    write_texture(ctx, "sky.exr", 16, 8, 0.2f, 2.f);
    write_texture(ctx, "skin.exr", 6, 5, 0.2f, 0.9f);
    char xml[8192];
    snprintf(xml, sizeof xml,
             "<scene version='3.0.0'>"
             "<integrator type='path'><integer name='max_depth' value='3'/></integrator>"
             "<sensor type='perspective'><float name='fov' value='24'/>"
             " <transform name='to_world'><lookat origin='0,0,-3' target='0,0,0' up='0,1,0'/></transform>"
             " <film type='hdrfilm'><integer name='width' value='16'/><integer name='height' value='16'/>"
             "  <rfilter type='box'/></film></sensor>"
             "<shape type='rectangle' id='mirror'><transform name='to_world'><scale value='2'/>"
             "  <rotate y='1' angle='180'/><rotate y='1' angle='25'/></transform>"
             " <bsdf type='conductor'><string name='material' value='Cu'/></bsdf></shape>"
             "%s</scene>",
             seen);
    pbdr_scene *sc = grad_load_scene(ctx, xml);
    image w = signed_weighting(ctx, sc);
    moving_check c = {.spp = 8, .seeds = 16, .fd_spp = 8, .fd_seeds = fd_seeds, .h = h, .boundary = 1};
    check_motion(ctx, sc, what, "mirror.vertex_positions", (motion){MOVE_ROTATE, v3(0.2f, 1.f, 0.f)}, &w, c, NULL);
    image_free(&w);
    pbdr_scene_release(sc);
    pbdr_context_release(ctx);
}

TEST(moving_mirror_reflects_an_environment_map)
{
    check_mirror_reflecting("mirror turned under an environment map",
                            "<emitter type='envmap'><string name='filename' value='sky.exr'/></emitter>", 0.01f, 16);
}

TEST(moving_mirror_reflects_analytic_shapes)
{
    /* Suns from where the mirror casts no shadow on the shape (a shadow
     * seen through the mirror would move with it: a boundary term past the
     * first bounce, which adjoint/boundary.c does not sample). */
    const char *skin = "<bsdf type='diffuse'><texture type='bitmap' name='reflectance'>"
                       "<string name='filename' value='skin.exr'/></texture></bsdf>";
    char seen[2048];
    snprintf(seen, sizeof seen, "<shape type='sphere'><point name='center' value='-3.45,0,-2.9'/>"
                                "<float name='radius' value='3'/>%s</shape>"
                                "<emitter type='directional'><vector name='direction' value='-0.3,-1,0.4'/>"
                                "<rgb name='irradiance' value='3'/></emitter>", skin);
    check_mirror_reflecting("mirror turned before a textured sphere", seen, 0.01f, 16);
    /* the disk faces the mirror; its centre (where uv is singular) is out of the reflection */
    snprintf(seen, sizeof seen, "<shape type='disk'><transform name='to_world'><scale value='6'/>"
                                "<lookat origin='-2.3,-1.5,-2' target='0,-1.5,0' up='0,1,0'/></transform>%s</shape>"
                                "<emitter type='directional'><vector name='direction' value='-0.3,-0.9,-0.3'/>"
                                "<rgb name='irradiance' value='3'/></emitter>", skin);
    check_mirror_reflecting("mirror turned before a textured disk", seen, 0.01f, 16);
}

/* ------------------------------------- what a moving frame and lookups see */

/* A w x h RGB EXR image whose texel (x, y) holds f(x, y, c) in channel c. */
static void write_image(pbdr_context *ctx, const char *name, int w, int h, double (*f)(int, int, int, int, int))
{
    image img;
    REQUIRE_OK(ctx, image_alloc(ctx, &img, w, h, 3));
    for (int y = 0; y < h; y++)
        for (int x = 0; x < w; x++)
            for (int c = 0; c < 3; c++)
                img.data[3 * ((size_t)y * w + x) + c] = (float)f(x, y, c, w, h);
    REQUIRE_OK(ctx, image_write(ctx, test_path(name), &img));
    image_free(&img);
}

/* The unit normal of a planar mesh (its first triangle's). */
static vec3 mesh_normal(const param *p)
{
    vec3 a = v3(p->data[0], p->data[1], p->data[2]), b = v3(p->data[3], p->data[4], p->data[5]),
         c = v3(p->data[6], p->data[7], p->data[8]);
    return vnormalize(vcross(vsub(b, a), vsub(c, a)));
}

/* A tilted quad under a point light (no light edge, no sample noise past
 * the pixel), seen from in front (no edge in view), with the material
 * given: turned about the vertical axis, and spun about its own normal,
 * which turns dp/du and with it the shading frame's tangent. The spin moves
 * no camera vertex in the world: under an isotropic, untextured material it
 * would change nothing, so what it shows is the frame's turn (and, under a
 * map, the uv sliding). */
static void check_material_moving(const char *what, const char *material, int res, int spp, int seeds, int fd_spp)
{
    pbdr_context *ctx = test_context(0);
    char xml[8192];
    snprintf(xml, sizeof xml,
             "<scene version='3.0.0'>"
             "<integrator type='path'><integer name='max_depth' value='2'/></integrator>"
             "<sensor type='perspective'><float name='fov' value='30'/>"
             " <transform name='to_world'><lookat origin='0,0,-3' target='0,0,0' up='0,1,0'/></transform>"
             " <film type='hdrfilm'><integer name='width' value='%d'/><integer name='height' value='%d'/>"
             "  <rfilter type='box'/></film></sensor>"
             "<shape type='rectangle' id='quad'><transform name='to_world'><scale value='3'/>"
             "  <rotate y='1' angle='180'/><rotate x='1' angle='15'/></transform>%s</shape>"
             "<emitter type='point'><point name='position' value='0.5,0.4,-1.5'/><rgb name='intensity' value='3'/>"
             "</emitter></scene>",
             res, res, material);
    pbdr_scene *sc = grad_load_scene(ctx, xml);
    image w = signed_weighting(ctx, sc);
    moving_check c = {.spp = spp, .seeds = seeds, .fd_spp = fd_spp, .fd_seeds = seeds, .h = 0.01f, .boundary = 1,
                      .light_under_asan = 1};
    vec3 n = mesh_normal(grad_param(sc, "quad.vertex_positions"));
    char label[256];
    snprintf(label, sizeof label, "%s, spun about its normal", what);
    check_motion(ctx, sc, label, "quad.vertex_positions", (motion){MOVE_ROTATE, n}, &w, c, NULL);
    snprintf(label, sizeof label, "%s, turned", what);
    check_motion(ctx, sc, label, "quad.vertex_positions", (motion){MOVE_ROTATE, v3(0.f, 1.f, 0.f)}, &w, c, NULL);
    image_free(&w);
    pbdr_scene_release(sc);
    pbdr_context_release(ctx);
}

/* An anisotropic rough conductor (alpha_u != alpha_v): its highlight
 * stretches along the frame's tangent, which follows dp/du. */
TEST(moving_anisotropic_conductor)
{
    check_material_moving("anisotropic conductor",
                          "<bsdf type='roughconductor'><string name='material' value='Al'/>"
                          "<string name='distribution' value='ggx'/><float name='alpha_u' value='0.2'/>"
                          "<float name='alpha_v' value='0.5'/></bsdf>",
                          16, 8, 24, 8);
}

/* Tangent-space normals near (0, 0, 1) (rgb near (0.5, 0.5, 1)), smooth. */
static double normal_texels(int x, int y, int c, int w, int h)
{
    double u = (x + 0.5) / w, v = (y + 0.5) / h;
    if (c == 0)
        return 0.5 + 0.15 * sin(6.0 * u + 1.0) * cos(3.0 * v);
    if (c == 1)
        return 0.5 + 0.15 * cos(5.0 * v + 0.5) * sin(2.0 * u + 0.3);
    return 0.95;
}

/* A normal map tilts the frame in the hit's frame (its s axis along dp/du):
 * the lookup slides with the camera vertex's uv, and the tilt turns with
 * the spin. */
TEST(moving_normal_mapped_conductor)
{
    pbdr_context *ctx = test_context(0);
    write_image(ctx, "normals.exr", 8, 8, normal_texels);
    pbdr_context_release(ctx);
    check_material_moving("normal-mapped conductor",
                          "<bsdf type='normalmap'><texture type='bitmap' name='normalmap'>"
                          "<string name='filename' value='normals.exr'/><boolean name='raw' value='true'/></texture>"
                          "<bsdf type='roughconductor'><string name='material' value='Cu'/>"
                          "<float name='alpha' value='0.3'/></bsdf></bsdf>",
                          12, 8, 8, 8);
}

/* A smooth height field on a fine grid (its bilinear gradient's jumps at
 * texel boundaries are small). */
static double height_texels(int x, int y, int c, int w, int h)
{
    double u = (x + 0.5) / w, v = (y + 0.5) / h;
    (void)c;
    return 0.5 + 0.3 * sin(4.0 * u + 0.7) * cos(3.0 * v + 0.2) + 0.1 * u * v;
}

/* A bump map builds its frame from the world normal and dp/du, dp/dv. */
TEST(moving_bump_mapped_conductor)
{
    pbdr_context *ctx = test_context(0);
    write_image(ctx, "height.exr", 128, 128, height_texels);
    pbdr_context_release(ctx);
    check_material_moving("bump-mapped conductor",
                          "<bsdf type='bumpmap'><float name='scale' value='1.5'/><texture type='bitmap' name='bump'>"
                          "<string name='filename' value='height.exr'/><boolean name='raw' value='true'/></texture>"
                          "<bsdf type='roughconductor'><string name='material' value='Cu'/>"
                          "<float name='alpha' value='0.3'/></bsdf></bsdf>",
                          12, 4, 12, 8);
}

/* A quad (the PLY file `ply`) turned 180 degrees about y and tilted 10 about
 * x before a 16 x 16 camera, lit by a directional light, its diffuse
 * reflectance given by the XML `reflectance`. */
static pbdr_scene *load_turned_quad(pbdr_context *ctx, const char *ply, const char *reflectance)
{
    char xml[4096];
    snprintf(xml, sizeof xml,
             "<scene version='3.0.0'>"
             "<integrator type='path'><integer name='max_depth' value='2'/></integrator>"
             "<sensor type='perspective'><float name='fov' value='30'/>"
             " <transform name='to_world'><lookat origin='0,0,-3' target='0,0,0' up='0,1,0'/></transform>"
             " <film type='hdrfilm'><integer name='width' value='16'/><integer name='height' value='16'/>"
             "  <rfilter type='box'/></film></sensor>"
             "<shape type='ply' id='quad'><string name='filename' value='%s'/>"
             " <transform name='to_world'><scale value='1.5'/><rotate y='1' angle='180'/><rotate x='1' angle='10'/>"
             " </transform><bsdf type='diffuse'>%s</bsdf></shape>"
             "<emitter type='directional'><vector name='direction' value='0.2,-0.3,1'/>"
             "<rgb name='irradiance' value='3'/></emitter></scene>",
             ply, reflectance);
    return grad_load_scene(ctx, xml);
}

/* Vertex colours (a mesh_attribute texture: barycentric interpolation) on
 * a quad under a sun: the camera vertex's barycentrics slide as the quad
 * moves. */
TEST(moving_vertex_coloured_quad)
{
    pbdr_context *ctx = test_context(0);
    static const float colours[4][3] = {{0.9f, 0.2f, 0.4f}, {0.1f, 0.7f, 0.3f}, {0.5f, 0.3f, 0.9f}, {0.2f, 0.8f, 0.6f}};
    grad_write_attribute_quad("coloured.ply", colours);
    pbdr_scene *sc = load_turned_quad(ctx, "coloured.ply",
                                      "<texture type='mesh_attribute' name='reflectance'>"
                                      "<string name='name' value='vertex_color'/></texture>");
    image w = signed_weighting(ctx, sc);
    moving_check c = {.spp = 8, .seeds = 16, .fd_spp = 8, .fd_seeds = 16, .h = 0.01f, .boundary = 1,
                      .light_under_asan = 1};
    check_motion(ctx, sc, "vertex-coloured quad, turned in its plane", "quad.vertex_positions",
                 (motion){MOVE_ROTATE, mesh_normal(grad_param(sc, "quad.vertex_positions"))}, &w, c, NULL);
    check_motion(ctx, sc, "vertex-coloured quad, stretched", "quad.vertex_positions", (motion){MOVE_STRETCH, v3s(0.f)},
                 &w, c, NULL);
    image_free(&w);
    pbdr_scene_release(sc);
    pbdr_context_release(ctx);
}

/* A field that grows steeply with height near the ceiling (below: gently,
 * and a little sideways). */
static double volume_colour(int x, int y, int z)
{
    return 0.2 + 0.03 * y + (y >= 4 ? 0.25 * (y - 4) : 0.0) + 0.01 * x + 0.01 * ((x + 2 * z) % 3);
}

/* A volume texture (a grid looked up at world positions) on a ceiling,
 * lit by a low sun, above a floor that sees only the ceiling's light: the
 * ceiling's vertices, BSDF-sampled from the floor, are attached to it, and
 * lowered they move down through the grid (their lookups change; the
 * geometry terms' changes integrate to almost nothing over so wide a
 * ceiling). The ceiling's far outline, lit as brightly as the rest, makes
 * the finite differences noisy at small steps: h = 0.05 (the field is
 * linear there). */
TEST(moving_volume_textured_ceiling)
{
    pbdr_context *ctx = test_context(0);
    grad_write_vol3(ctx, "colour.vol", 6, volume_colour);
    const char *grid = "<texture type='volume' name='reflectance'><volume type='gridvolume' name='volume'>"
                       "<string name='filename' value='colour.vol'/><transform name='to_world'>"
                       "<translate value='-0.5,-0.5,-0.5'/><scale value='9,3,9'/><translate y='1'/></transform>"
                       "</volume></texture>";
    char xml[8192];
    snprintf(xml, sizeof xml,
             "<scene version='3.0.0'>"
             "<integrator type='path'><integer name='max_depth' value='3'/></integrator>"
             "<sensor type='perspective'><float name='fov' value='40'/>"
             " <transform name='to_world'><lookat origin='0,1.5,-1' target='0,0,0.5' up='0,1,0'/></transform>"
             " <film type='hdrfilm'><integer name='width' value='16'/><integer name='height' value='16'/>"
             "  <rfilter type='box'/></film></sensor>"
             "<shape type='rectangle' id='floor'><transform name='to_world'><scale value='4'/>"
             "  <rotate x='1' angle='-90'/></transform><bsdf type='diffuse'>%s</bsdf></shape>"
             "<shape type='rectangle' id='ceiling'><transform name='to_world'><scale value='30'/>"
             "  <rotate x='1' angle='90'/><translate y='2'/></transform><bsdf type='diffuse'>%s</bsdf></shape>"
             "<emitter type='directional'><vector name='direction' value='1,0.05,0'/>"
             "<rgb name='irradiance' value='60'/></emitter></scene>",
             grid, grid);
    pbdr_scene *sc = grad_load_scene(ctx, xml);
    image w = grad_mean_weighting(ctx, sc, 1, 0.8, 0.6);
    moving_check c = {.spp = 8, .seeds = 16, .fd_spp = 8, .fd_seeds = 16, .h = 0.05f, .boundary = 1,
                      .light_under_asan = 1};
    check_motion(ctx, sc, "volume-textured ceiling, lowered", "ceiling.vertex_positions",
                 (motion){MOVE_TRANSLATE, v3(0.f, -1.f, 0.f)}, &w, c, NULL);
    image_free(&w);
    pbdr_scene_release(sc);
    pbdr_context_release(ctx);
}

/* ---------------------------------------- spot and projector lights */

/* A floor seen from above, lit by a light whose pool lies well inside the
 * view: raised and tilted, the lit points move through the light's
 * falloff or image. */
static void check_floor_under(const char *what, const char *material, const char *light, vec3 tilt, int seeds)
{
    pbdr_context *ctx = test_context(0);
    char xml[8192];
    snprintf(xml, sizeof xml,
             "<scene version='3.0.0'>"
             "<integrator type='path'><integer name='max_depth' value='2'/></integrator>"
             "<sensor type='perspective'><float name='fov' value='45'/>"
             " <transform name='to_world'><lookat origin='0,3,-1' target='0,0,0' up='0,1,0'/></transform>"
             " <film type='hdrfilm'><integer name='width' value='16'/><integer name='height' value='16'/>"
             "  <rfilter type='box'/></film></sensor>"
             "<shape type='rectangle' id='floor'><transform name='to_world'><scale value='5'/>"
             "  <rotate x='1' angle='-90'/></transform>%s</shape>%s</scene>",
             material, light);
    pbdr_scene *sc = grad_load_scene(ctx, xml);
    image w = signed_weighting(ctx, sc);
    moving_check c = {.spp = 8, .seeds = seeds, .fd_spp = 8, .fd_seeds = seeds, .h = 0.01f, .boundary = 1,
                      .light_under_asan = 1};
    char label[256];
    snprintf(label, sizeof label, "%s, raised", what);
    check_motion(ctx, sc, label, "floor.vertex_positions", (motion){MOVE_TRANSLATE, v3(0.f, 1.f, 0.f)}, &w, c, NULL);
    snprintf(label, sizeof label, "%s, tilted", what);
    check_motion(ctx, sc, label, "floor.vertex_positions", (motion){MOVE_ROTATE, tilt}, &w, c, NULL);
    image_free(&w);
    pbdr_scene_release(sc);
    pbdr_context_release(ctx);
}

#define PLAIN_FLOOR "<bsdf type='diffuse'><rgb name='reflectance' value='0.7,0.6,0.5'/></bsdf>"

/* A spot's falloff ramps smoothly from beam_width to cutoff_angle. */
TEST(moving_floor_under_a_spot)
{
    check_floor_under("floor under a spot", PLAIN_FLOOR,
                      "<emitter type='spot'><rgb name='intensity' value='8'/><float name='cutoff_angle' value='35'/>"
                      "<float name='beam_width' value='15'/><transform name='to_world'>"
                      "<lookat origin='0.3,1.6,0.2' target='0,0,0' up='0,0,1'/></transform></emitter>",
                      v3(1.f, 0.f, 0.3f), 16);
}

/* A smooth image, black in its outer texels: its light has no edge. */
static double slide_texels(int x, int y, int c, int w, int h)
{
    if (x == 0 || y == 0 || x == w - 1 || y == h - 1)
        return 0.0;
    double u = (x + 0.5) / w, v = (y + 0.5) / h;
    return (0.4 + 0.3 * sin(5.0 * u + c) * cos(4.0 * v - c)) * sin(M_PI * u) * sin(M_PI * v);
}

TEST(moving_floor_under_a_projector)
{
    pbdr_context *ctx = test_context(0);
    write_image(ctx, "slide.exr", 40, 32, slide_texels);
    pbdr_context_release(ctx);
    check_floor_under("floor under a projector", PLAIN_FLOOR,
                      "<emitter type='projector'><float name='fov' value='70'/><float name='scale' value='6'/>"
                      "<texture name='irradiance' type='bitmap'><string name='filename' value='slide.exr'/></texture>"
                      "<transform name='to_world'><lookat origin='0.3,1.6,0.2' target='0,0,0' up='0,0,1'/>"
                      "</transform></emitter>",
                      v3(1.f, 0.f, 0.3f), 24);
}

static double lumpy_colour(int x, int y, int z) { return 0.2 + 0.1 * ((x * 5 + y * 3 + z * 7) % 5); }

/* A volume texture on the floor under a point light: the camera vertices
 * slide along their rays through the grid. (The floor's plane is off the
 * plane of voxel centres, where the trilinear value has a kink and no
 * derivative.) */
TEST(moving_volume_textured_floor)
{
    pbdr_context *ctx = test_context(0);
    grad_write_vol3(ctx, "lumpy.vol", 5, lumpy_colour);
    pbdr_context_release(ctx);
    check_floor_under("volume-textured floor",
                      "<bsdf type='diffuse'><texture type='volume' name='reflectance'><volume type='gridvolume' "
                      "name='volume'><string name='filename' value='lumpy.vol'/><transform name='to_world'>"
                      "<translate value='-0.5,-0.57,-0.5'/><scale value='4,1,4'/></transform></volume></texture>"
                      "</bsdf>",
                      "<emitter type='point'><point name='position' value='0.3,1.6,0.2'/>"
                      "<rgb name='intensity' value='4'/></emitter>",
                      v3(0.3f, 0.f, 1.f), 24);
}

/* What remains refused: a light whose emission has a hard edge (a spot
 * whose beam_width equals its cutoff_angle, a projector whose image is lit
 * at its border) throws an edge no mesh edge makes, which the boundary term
 * does not sample; without the boundary term, the interior term alone is
 * given. */
static void expect_light_refused(const char *light, const char *message)
{
    char xml[4096];
    snprintf(xml, sizeof xml,
             "<scene version='3.0.0'>"
             "<sensor type='perspective'><transform name='to_world'><lookat origin='0,3,-1' target='0,0,0' "
             "up='0,1,0'/></transform><film type='hdrfilm'><integer name='width' value='8'/>"
             "<integer name='height' value='8'/></film></sensor>"
             "<shape type='rectangle' id='floor'><transform name='to_world'><scale value='5'/>"
             "<rotate x='1' angle='-90'/></transform></shape>%s</scene>",
             light);
    expect_refused(xml, "floor.vertex_positions", message);
    pbdr_context *ctx = test_context(0);
    pbdr_scene *sc = grad_load_scene(ctx, xml);
    REQUIRE_OK(ctx, param_enable_grad(ctx, grad_param(sc, "floor.vertex_positions")));
    image w = grad_mean_weighting(ctx, sc, 1, 1, 1);
    adjoint_options o = {.sensor = 0, .spp = 2, .seed = 1, .no_boundary = 1};
    REQUIRE_OK(ctx, adjoint_render(ctx, sc, &o, &w, NULL));
    image_free(&w);
    pbdr_scene_release(sc);
    pbdr_context_release(ctx);
}

static double lit_border_texels(int x, int y, int c, int w, int h)
{
    (void)w, (void)h;
    return 0.3 + 0.1 * ((x + 2 * y + c) % 3);
}

TEST(moving_lights_with_hard_edges_are_refused)
{
    const char *tail = ", so its light has an edge that moves over a moving surface; the boundary term of "
                       "vertex-position gradients does not sample it yet (leave the boundary term out to get the "
                       "interior term alone)";
    char message[512];
    snprintf(message, sizeof message, "emitter 'hard': its beam_width equals its cutoff_angle%s", tail);
    expect_light_refused("<emitter type='spot' id='hard'><float name='cutoff_angle' value='30'/>"
                         "<float name='beam_width' value='30'/><transform name='to_world'>"
                         "<lookat origin='0,1.6,0' target='0,0,0' up='0,0,1'/></transform></emitter>",
                         message);
    pbdr_context *ctx = test_context(0);
    write_image(ctx, "lit.exr", 6, 4, lit_border_texels);
    pbdr_context_release(ctx);
    snprintf(message, sizeof message, "emitter 'slide': its image is not black along its border%s", tail);
    expect_light_refused("<emitter type='projector' id='slide'><float name='fov' value='50'/>"
                         "<texture name='irradiance' type='bitmap'><string name='filename' value='lit.exr'/>"
                         "</texture><transform name='to_world'><lookat origin='0,1.6,0' target='0,0,0' up='0,0,1'/>"
                         "</transform></emitter>",
                         message);
    /* a constant projector is lit everywhere in its frame */
    snprintf(message, sizeof message, "emitter 'flat': its image is not black along its border%s", tail);
    expect_light_refused("<emitter type='projector' id='flat'><rgb name='irradiance' value='0.5'/>"
                         "<transform name='to_world'><lookat origin='0,1.6,0' target='0,0,0' up='0,0,1'/>"
                         "</transform></emitter>",
                         message);
}


/* ------------------------------------ shading that jumps across an edge */

/* A quad whose two triangles map uv differently (the fourth corner's uv is
 * off the parallelogram): dp/du, and with it an anisotropic highlight's
 * orientation, turns across the diagonal. The camera vertices slide across
 * it as the quad moves: the primary boundary term carries that jump (the
 * interior term alone is far off). */
TEST(moving_anisotropic_frame_turns_across_an_edge)
{
    pbdr_context *ctx = test_context(0);
    const char *obj = "v -1 -1 0\nv 1 -1 0\nv 1 1 0\nv -1 1 0\nvt 0 0\nvt 1 0\nvt 1 1\nvt 0.6 1.3\n"
                      "f 1/1 2/2 3/3\nf 1/1 3/3 4/4\n";
    test_write_bytes(test_path("skew.obj"), obj, strlen(obj));
    pbdr_scene *sc = grad_load_scene(ctx,
        "<scene version='3.0.0'>"
        "<integrator type='path'><integer name='max_depth' value='2'/></integrator>"
        "<sensor type='perspective'><float name='fov' value='30'/>"
        " <transform name='to_world'><lookat origin='0,0,-3' target='0,0,0' up='0,1,0'/></transform>"
        " <film type='hdrfilm'><integer name='width' value='16'/><integer name='height' value='16'/>"
        "  <rfilter type='box'/></film></sensor>"
        "<shape type='obj' id='quad'><string name='filename' value='skew.obj'/>"
        " <transform name='to_world'><scale value='3'/><rotate y='1' angle='180'/><rotate x='1' angle='15'/>"
        " </transform><bsdf type='roughconductor'><string name='material' value='Al'/>"
        "  <string name='distribution' value='ggx'/><float name='alpha_u' value='0.1'/>"
        "  <float name='alpha_v' value='0.6'/></bsdf></shape>"
        "<emitter type='point'><point name='position' value='0.5,0.4,-1.5'/><rgb name='intensity' value='3'/>"
        "</emitter></scene>");
    image w = signed_weighting(ctx, sc);
    moving_check c = {.spp = 8, .seeds = 8, .fd_spp = 64, .fd_seeds = 16, .h = 0.02f, .boundary = 1,
                      .light_under_asan = 1};
    motion sideways = {MOVE_TRANSLATE, v3(1.f, 0.3f, 0.f)};
    grad_estimate fd;
    check_motion(ctx, sc, "skew-mapped anisotropic quad, sideways", "quad.vertex_positions", sideways, &w, c, &fd);
    if (!test_sanitized()) {
        c.boundary = 0;
        grad_estimate interior = prb_motion(ctx, sc, "quad.vertex_positions", sideways, &w, c);
        printf("    without the boundary term: prb %.6g +- %.2g\n", interior.mean, interior.sem);
        CHECK_MSG(fabs(interior.mean - fd.mean) > 0.1 * fabs(fd.mean) + 4 * interior.sem,
                  "the jump's part is negligible: interior %g, fd %g", interior.mean, fd.mean);
    }
    image_free(&w);
    pbdr_scene_release(sc);
    pbdr_context_release(ctx);
}

/* Face colours (a mesh_attribute texture of a face attribute) jump across
 * the quad's diagonal: the boundary term takes the jump. */
TEST(moving_face_coloured_quad)
{
    pbdr_context *ctx = test_context(0);
    grad_write_attribute_quad("coloured.ply", grad_quad_vertex_color);
    pbdr_scene *sc = load_turned_quad(ctx, "coloured.ply",
                                      "<texture type='mesh_attribute' name='reflectance'>"
                                      "<string name='name' value='face_color'/></texture>");
    image w = signed_weighting(ctx, sc);
    /* G bends over the step: 1.2% low at h = 0.05, 4.4% at 0.1 */
    moving_check c = {.spp = 8, .seeds = 4, .fd_spp = 128, .fd_seeds = 16, .h = 0.03f, .boundary = 1,
                      .light_under_asan = 1};
    check_motion(ctx, sc, "face-coloured quad, sideways", "quad.vertex_positions",
                 (motion){MOVE_TRANSLATE, v3(1.f, 0.4f, 0.f)}, &w, c, NULL);
    image_free(&w);
    pbdr_scene_release(sc);
    pbdr_context_release(ctx);
}

/* A mesh without uvs: its uv is each triangle's barycentrics, so a
 * bitmap restarts at the quad's diagonal, a jump the boundary term takes
 * (edges.c: every edge of a uv-less mesh under a uv lookup). */
TEST(moving_quad_without_uvs_under_a_bitmap)
{
    pbdr_context *ctx = test_context(0);
    write_texture(ctx, "slide.exr", 6, 5, 0.1f, 0.9f);
    FILE *f = fopen(test_path("plain.ply"), "w");
    CHECK(f != NULL);
    if (!f)
        return;
    fprintf(f, "ply\nformat ascii 1.0\nelement vertex 4\nproperty float x\nproperty float y\nproperty float z\n"
               "element face 2\nproperty list uchar int vertex_indices\nend_header\n"
               "-1 -1 0\n1 -1 0\n1 1 0\n-1 1 0\n3 0 1 2\n3 0 2 3\n");
    fclose(f);
    pbdr_scene *sc = load_turned_quad(ctx, "plain.ply",
                                      "<texture type='bitmap' name='reflectance'>"
                                      "<string name='filename' value='slide.exr'/></texture>");
    image w = signed_weighting(ctx, sc);
    moving_check c = {.spp = 32, .seeds = 24, .fd_spp = 128, .fd_seeds = 16, .h = 0.03f, .boundary = 1,
                      .light_under_asan = 1};
    check_motion(ctx, sc, "uv-less textured quad, sideways", "quad.vertex_positions",
                 (motion){MOVE_TRANSLATE, v3(1.f, 0.4f, 0.f)}, &w, c, NULL);
    image_free(&w);
    pbdr_scene_release(sc);
    pbdr_context_release(ctx);
}

/* A checkerboard's squares jump inside a face and move with it: no boundary
 * term samples them (PRB would give 0 where finite differences give
 * -0.036 on this quad), so vertex gradients are refused, with the boundary
 * term; without it the interior term alone is computed. */
TEST(moving_checkerboard_refused)
{
    pbdr_context *ctx = test_context(0);
    pbdr_scene *sc = grad_load_scene(ctx,
        "<scene version='3.0.0'>"
        "<sensor type='perspective'><transform name='to_world'><lookat origin='0,0,-3' target='0,0,0' up='0,1,0'/>"
        " </transform><film type='hdrfilm'><integer name='width' value='8'/><integer name='height' value='8'/>"
        " </film></sensor>"
        "<shape type='rectangle' id='quad'><bsdf type='diffuse'><texture type='checkerboard' name='reflectance'>"
        "  <transform name='to_uv'><scale value='3'/></transform></texture></bsdf></shape>"
        "<emitter type='constant'/></scene>");
    image w = signed_weighting(ctx, sc);
    REQUIRE_OK(ctx, param_enable_grad(ctx, grad_param(sc, "quad.vertex_positions")));
    adjoint_options o = {.sensor = 0, .spp = 1, .seed = 1};
    adjoint_stats st;
    CHECK(adjoint_render(ctx, sc, &o, &w, &st) == PBDR_ERROR_UNSUPPORTED);
    CHECK_MSG(strstr(pbdr_last_error(ctx), "shape 'quad': its BSDF (diffuse) has a checkerboard or nearest-filtered "
                                           "texture") != NULL,
              "message: %s", pbdr_last_error(ctx));
    o.no_boundary = 1;
    REQUIRE_OK(ctx, adjoint_render(ctx, sc, &o, &w, &st));
    image_free(&w);
    pbdr_scene_release(sc);
    pbdr_context_release(ctx);
}

/* A faceted ball seen from the plane of its equator: the far half of the
 * equator projects onto the near half, whose creases (face normals) carry
 * jumps. The boundary term samples only the edges the camera sees: the
 * ball's far side, which no path reaches (a point light in front, one
 * bounce), gets no gradient at all. (Before, a hidden edge's samples took
 * the visible crease's jump and moved it the hidden edge's way.) */
TEST(moving_hidden_edges_take_no_boundary_term)
{
    pbdr_context *ctx = test_context(0);
    write_ball("ball.obj", 10, 16);
    pbdr_scene *sc = grad_load_scene(ctx,
        "<scene version='3.0.0'>"
        "<integrator type='path'><integer name='max_depth' value='2'/></integrator>"
        "<sensor type='perspective'><float name='fov' value='40'/>"
        " <transform name='to_world'><lookat origin='0,0,-3' target='0.0123,0.0171,0' up='0,1,0'/></transform>"
        " <film type='hdrfilm'><integer name='width' value='24'/><integer name='height' value='24'/>"
        "  <rfilter type='box'/></film></sensor>"
        "<shape type='obj' id='ball'><string name='filename' value='ball.obj'/>"
        " <boolean name='face_normals' value='true'/><transform name='to_world'><scale value='0.8'/></transform>"
        " <bsdf type='diffuse'><rgb name='reflectance' value='0.8,0.6,0.4'/></bsdf></shape>"
        "<emitter type='point'><point name='position' value='0.5,0.4,-1.5'/><rgb name='intensity' value='3'/>"
        "</emitter></scene>");
    param *p = grad_param(sc, "ball.vertex_positions");
    REQUIRE_OK(ctx, param_enable_grad(ctx, p));
    image w = signed_weighting(ctx, sc);
    adjoint_options o = {.sensor = 0, .spp = 4, .seed = 3, .boundary_spp = 16};
    REQUIRE_OK(ctx, adjoint_render(ctx, sc, &o, &w, NULL));
    double far = 0, near = 0;
    int far_count = 0;
    for (size_t i = 0; i < p->size / 3; i++) {
        double g = fabs(p->grad[3 * i]) + fabs(p->grad[3 * i + 1]) + fabs(p->grad[3 * i + 2]);
        /* beyond z = 0.4 (the ball's radius is 0.8): faces turned away from the camera and the light */
        if (p->data[3 * i + 2] > 0.4f)
            far += g, far_count++;
        else
            near += g;
    }
    printf("    |gradient| on %d far vertices %g, on the others %g\n", far_count, far, near);
    CHECK(far_count > 0 && near > 0);
    CHECK_MSG(far == 0, "the ball's far side has a gradient: %g", far);
    image_free(&w);
    pbdr_scene_release(sc);
    pbdr_context_release(ctx);
}



/* The shape plugins of Mitsuba 3 beyond meshes and spheres: cylinder,
 * shapegroup + instance, sdfgrid, serialized meshes in scenes, and the
 * conventions of the others (sphere uv in its object frame, the default BSDF
 * of emitters). Each checked against an answer derived here: world-space
 * ray / cylinder algebra, the emitted power pi L A of a one-sided emitter,
 * copies of the geometry instead of instances, planes and spheres as SDFs. */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "core/context.h"
#include "core/mesh_io.h"
#include "core/rng.h"
#include "core/sampling.h"
#include "media/grid_io.h"
#include "pbdr.h"
#include "shape_util.h"
#include "test.h"
#include "transport/scene.h"
#include "transport/sdfgrid.h"

static vec3 dir(float x, float y, float z) { return vnormalize(v3(x, y, z)); }

static double ddot(const double a[3], const double b[3]) { return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]; }

#define CHECK_V3(v, ex, ey, ez, tol)                                                                  \
    do {                                                                                              \
        vec3 v_ = (v);                                                                                \
        CHECK_NEAR(v_.x, ex, tol);                                                                    \
        CHECK_NEAR(v_.y, ey, tol);                                                                    \
        CHECK_NEAR(v_.z, ez, tol);                                                                    \
    } while (0)

/* ---------------------------------------------------------------- cylinder */

/* Known hits of the tube p0 = (1, 2, 3), p1 = (1, 2, 5), radius 0.5: outside
 * and inside walls, open ends, the axis; its frame puts phi = 0 on world +x
 * (frame_from_normal(+z).s), so uv = (phi / 2 pi, (z - 3) / 2). */
TEST(shape_cylinder_known_hits)
{
    pbdr_context *ctx = test_context(1);
    pbdr_scene *sc = LOAD_OK(ctx, "<shape type='cylinder' id='tube'><point name='p0' value='1,2,3'/>"
                                  "<point name='p1' value='1,2,5'/><float name='radius' value='0.5'/></shape>\n"
                                  "<shape type='cylinder' id='flipped'><point name='p0' value='11,2,3'/>"
                                  "<point name='p1' value='11,2,5'/><float name='radius' value='0.5'/>"
                                  "<boolean name='flip_normals' value='true'/></shape>\n");
    surface_hit h;
    CHECK(sc->shapes[0].type == SHAPE_CYLINDER);
    CHECK_NEAR(sc->shapes[0].area, 2 * M_PI * 0.5 * 2, 1e-5);
    /* from +y, outside: p = (1, 2.5, 4), n = +y, phi = pi / 2 */
    CHECK(scene_intersect(sc, v3(1, 5, 4), v3(0, -1, 0), 0, 100, &h));
    CHECK_NEAR(h.t, 2.5, 1e-5);
    CHECK_V3(h.p, 1, 2.5, 4, 1e-5);
    CHECK_V3(h.ng, 0, 1, 0, 1e-6);
    CHECK_V3(h.sh.n, 0, 1, 0, 1e-6);
    CHECK_NEAR(h.uv.x, 0.25, 1e-6);
    CHECK_NEAR(h.uv.y, 0.5, 1e-6);
    CHECK(h.shape == &sc->shapes[0]);
    /* the shading tangent follows dp/du (increasing phi): -x at phi = pi / 2 */
    CHECK_V3(h.sh.s, -1, 0, 0, 1e-5);
    /* from -x at height 3.5: phi = pi, v = 0.25 */
    CHECK(scene_intersect(sc, v3(-3, 2, 3.5f), v3(1, 0, 0), 0, 100, &h));
    CHECK_V3(h.p, 0.5, 2, 3.5, 1e-5);
    CHECK_V3(h.ng, -1, 0, 0, 1e-6);
    CHECK_NEAR(h.uv.x, 0.5, 1e-6);
    CHECK_NEAR(h.uv.y, 0.25, 1e-6);
    /* from the axis: the inside of the wall, normal still outward */
    CHECK(scene_intersect(sc, v3(1, 2, 4), v3(1, 0, 0), 0, 100, &h));
    CHECK_NEAR(h.t, 0.5, 1e-6);
    CHECK_V3(h.ng, 1, 0, 0, 1e-6);
    /* through the open top onto the inner wall */
    CHECK(scene_intersect(sc, v3(1, 2, 6), dir(0.25f, 0, -1), 0, 100, &h));
    CHECK_V3(h.p, 1.5, 2, 4, 1e-5);
    /* open ends: along the axis, and just above the rim */
    CHECK(!scene_intersect(sc, v3(1, 2, 0), v3(0, 0, 1), 0, 100, &h));
    CHECK(!scene_intersect(sc, v3(4, 2, 5.01f), v3(-1, 0, 0), 0, 100, &h) || h.shape != &sc->shapes[0]);
    /* the ray's range: a hit beyond tmax or before tmin does not count */
    CHECK(!scene_intersect(sc, v3(1, 5, 4), v3(0, -1, 0), 0, 2.4f, &h));
    CHECK(scene_intersect(sc, v3(1, 5, 4), v3(0, -1, 0), 2.6f, 100, &h));
    CHECK_NEAR(h.t, 3.5, 1e-5); /* the far wall, from inside */
    CHECK(!scene_occluded(sc, v3(1, 5, 4), v3(0, -1, 0), 0, 2.4f));
    CHECK(scene_occluded(sc, v3(1, 5, 4), v3(0, -1, 0), 0, 2.6f));
    /* flip_normals turns both normals inwards */
    CHECK(scene_intersect(sc, v3(11, 5, 4), v3(0, -1, 0), 0, 100, &h));
    CHECK(h.shape == &sc->shapes[1]);
    CHECK_V3(h.ng, 0, -1, 0, 1e-6);
    CHECK_V3(h.sh.n, 0, -1, 0, 1e-6);
    pbdr_scene_release(sc);
    pbdr_context_release(ctx);
}

/* A cylinder under a rotation, uniform scale and translation, hit by random
 * rays: t, p and n against the world-space quadratic of the transformed
 * axis A -> B of radius R; a mirroring to_world keeps normals outward
 * (Mitsuba flips them back for det < 0). */
TEST(shape_cylinder_transformed_random_rays)
{
    pbdr_context *ctx = test_context(1);
    for (int mirror = 0; mirror < 2; mirror++) {
        char body[2048];
        snprintf(body, sizeof body,
                 "<shape type='cylinder'><point name='p0' value='0.2,-0.1,-1'/><point name='p1' value='-0.3,0.4,1.5'/>"
                 "<float name='radius' value='0.7'/><transform name='to_world'><scale value='%s'/>"
                 "<rotate x='1' y='2' z='0.5' angle='40'/><scale value='1.5'/><translate x='0.5' y='-1' z='2'/>"
                 "</transform></shape>\n",
                 mirror ? "-1, 1, 1" : "1");
        pbdr_scene *sc = LOAD_OK(ctx, body);
        const shape *s = &sc->shapes[0];
        /* the world axis and radius, by applying the same transform here */
        vec3 A = mat4_point(&s->to_world, v3(0, 0, 0)), B = mat4_point(&s->to_world, v3(0, 0, 1));
        vec3 D = vnormalize(vsub(B, A));
        double L = vlen(vsub(B, A)), R = 0.7 * 1.5;
        CHECK_NEAR(s->radius, R, 1e-5);
        CHECK_NEAR(L, 1.5 * sqrt(0.25 + 0.25 + 6.25), 1e-5);
        CHECK_NEAR(s->area, 2 * M_PI * R * L, 1e-3);
        rng r = rng_seed(7, 1);
        int hits = 0;
        for (int i = 0; i < 2000; i++) {
            vec3 target = vadd(A, vscale(vsub(B, A), rng_next(&r) * 1.2f - 0.1f));
            target = vadd(target, v3(rng_next(&r) * 3 - 1.5f, rng_next(&r) * 3 - 1.5f, rng_next(&r) * 3 - 1.5f));
            vec3 o = vadd(target, vscale(dir(rng_next(&r) - 0.5f, rng_next(&r) - 0.5f, rng_next(&r) - 0.5f), 8.f));
            vec3 d = vnormalize(vsub(target, o));
            /* |w - (w.D) D|^2 = R^2 for w = o + t d - A, in double */
            double w0[3] = {(double)o.x - A.x, (double)o.y - A.y, (double)o.z - A.z}, dv[3] = {d.x, d.y, d.z},
                   Dv[3] = {D.x, D.y, D.z};
            double dd = ddot(dv, Dv), wd = ddot(w0, Dv);
            double a = 1 - dd * dd, b = 2 * (ddot(w0, dv) - wd * dd), c = ddot(w0, w0) - wd * wd - R * R;
            double disc = b * b - 4 * a * c, t_want = -1;
            if (disc >= 0)
                for (int k = 0; k < 2 && t_want < 0; k++) {
                    double t = (-b + (k ? 1 : -1) * sqrt(disc)) / (2 * a);
                    double along = wd + t * dd;
                    if (t > 0 && along >= 0 && along <= L)
                        t_want = t;
                }
            surface_hit h;
            int hit = scene_intersect(sc, o, d, 0, 100, &h);
            /* grazing rays and rim hits may round either way */
            if (hit != (t_want > 0)) {
                double along = vdot(vsub(vmadd(o, d, hit ? h.t : (float)t_want), A), D);
                CHECK_MSG(fabs(disc) < 1e-3 || fabs(along) < 1e-3 || fabs(along - L) < 1e-3,
                          "ray %d: hit %d, expected t %g", i, hit, t_want);
                continue;
            }
            if (!hit)
                continue;
            hits++;
            vec3 w = vsub(h.p, A);
            vec3 radial = vsub(w, vscale(D, vdot(w, D)));
            /* t is ill-conditioned at grazing incidence: allow for it */
            double cos_in = fabs(vdot(d, vnormalize(radial)));
            CHECK_MSG(fabs(h.t - t_want) < 1e-5 + 1e-6 * t_want / (cos_in > 1e-3 ? cos_in : 1e-3),
                      "ray %d: t %.8g, expected %.8g (cos %g)", i, h.t, t_want, cos_in);
            CHECK_NEAR(vlen(radial), R, 1e-4);
            CHECK_NEAR(vdot(h.ng, vnormalize(radial)), 1.0, 1e-4);
            CHECK_NEAR(vdot(h.sh.n, h.ng), 1.0, 1e-5);
            CHECK_NEAR(h.uv.y, vdot(w, D) / L, 1e-4);
        }
        CHECK(hits > 400);
        pbdr_scene_release(sc);
    }
    pbdr_context_release(ctx);
}

/* A one-sided area emitter of radiance L on the outside of a tube emits
 * pi L A; all of it crosses an enclosing sphere (light leaving the outside of
 * a tube never meets the tube again). The flux through the sphere is
 * estimated from emitter_sample_direction at uniform points of the sphere;
 * the sampled density must also be the one emitter_pdf_area gives at the
 * point a ray in that direction hits. */
TEST(shape_cylinder_area_light_power)
{
    pbdr_context *ctx = test_context(1);
    pbdr_scene *sc = LOAD_OK(ctx, "<shape type='cylinder'><float name='radius' value='0.6'/>"
                                  "<point name='p0' value='0,0,-0.5'/><point name='p1' value='0.3,0.2,1'/>"
                                  "<emitter type='area'><rgb name='radiance' value='1, 2, 3'/></emitter></shape>\n");
    const shape *s = &sc->shapes[0];
    double area = 2 * M_PI * 0.6 * sqrt(0.09 + 0.04 + 2.25), Rs = 4.0;
    CHECK_NEAR(s->area, area, 1e-4);
    rng r = rng_seed(11, 3);
    double sum = 0, sum2 = 0;
    int n = 200000, pdf_checks = 0;
    for (int i = 0; i < n; i++) {
        vec3 x = vscale(warp_uniform_sphere((vec2){rng_next(&r), rng_next(&r)}), (float)Rs);
        surface_hit ref = {0};
        ref.p = x;
        emitter_sample es;
        double v = 0;
        if (emitter_sample_direction(sc, &ref, v3(rng_next(&r), rng_next(&r), rng_next(&r)), &es)) {
            double cos_in = -vdot(es.wo, x) / Rs;
            v = es.weight.y * (cos_in > 0 ? cos_in : 0);
            /* away from grazing angles, where the float hit point's error
             * dominates the cosine */
            if (i % 50 == 0 && -vdot(es.light_n, es.wo) > 0.1f) {
                surface_hit h;
                if (scene_intersect(sc, x, es.wo, 0, 100, &h)) {
                    CHECK_NEAR(h.t, es.dist, 1e-3 * es.dist);
                    CHECK_NEAR(emitter_pdf_area(sc, x, &h) / es.pdf, 1.0, 2e-3);
                    pdf_checks++;
                }
            }
        }
        sum += v;
        sum2 += v * v;
    }
    double mean = sum / n, sem = sqrt((sum2 / n - mean * mean) / n);
    double flux = 4 * M_PI * Rs * Rs * mean, flux_sem = 4 * M_PI * Rs * Rs * sem;
    double want = M_PI * 2.0 * area;
    CHECK_MSG(fabs(flux - want) < 4 * flux_sem + 1e-3 * want, "flux %g +- %g, expected pi L A = %g", flux, flux_sem,
              want);
    CHECK(flux_sem < 0.01 * want);
    CHECK(pdf_checks > 1000);
    pbdr_scene_release(sc);
    pbdr_context_release(ctx);
}

TEST(shape_cylinder_errors)
{
    pbdr_context *ctx = test_context(1);
    EXPECT_ERROR(ctx, "<shape type='cylinder'><point name='p0' value='1,1,1'/><point name='p1' value='1,1,1'/></shape>",
                 "p0 != p1");
    EXPECT_ERROR(ctx, "<shape type='cylinder'><float name='radius' value='0'/></shape>", "nonzero radius");
    EXPECT_ERROR(ctx, "<shape type='cylinder'><float name='length' value='2'/></shape>", "'length'");
    EXPECT_ERROR(ctx, "<shape type='cylinder'><transform name='to_world'><scale z='0'/></transform></shape>",
                 "singular");
    pbdr_context_release(ctx);
}

/* ------------------------------------------------------------------ sphere */

/* Mitsuba's sphere takes uv from its object frame (to_world's rotation
 * turns the parameterisation) and turns normals inwards for a mirroring
 * transform or a negative radius. */
TEST(shape_sphere_uv_in_object_frame)
{
    pbdr_context *ctx = test_context(1);
    pbdr_scene *sc = LOAD_OK(ctx, "<shape type='sphere'><float name='radius' value='2'/>"
                                  "<transform name='to_world'><rotate z='1' angle='90'/></transform></shape>\n"
                                  "<shape type='sphere'><point name='center' value='10,0,0'/>"
                                  "<float name='radius' value='-1'/></shape>\n"
                                  "<shape type='sphere'><transform name='to_world'><scale x='-1'/>"
                                  "<translate x='20'/></transform></shape>\n");
    surface_hit h;
    /* world +y is object +x: phi = 0 */
    CHECK(scene_intersect(sc, v3(0, 5, 0), v3(0, -1, 0), 0, 100, &h));
    CHECK_V3(h.p, 0, 2, 0, 1e-5);
    CHECK_NEAR(fmod(h.uv.x + 0.5, 1.0), 0.5, 1e-5);
    CHECK_NEAR(h.uv.y, 0.5, 1e-5);
    /* world +x is object -y: phi = 3 pi / 2 */
    CHECK(scene_intersect(sc, v3(5, 0, 0), v3(-1, 0, 0), 0, 100, &h));
    CHECK_NEAR(h.uv.x, 0.75, 1e-5);
    CHECK_V3(h.sh.n, 1, 0, 0, 1e-6);
    /* the tangent is dp/du: increasing phi, through the rotation */
    CHECK_V3(h.sh.s, 0, 1, 0, 1e-5);
    /* world +z: theta = 0 */
    CHECK(scene_intersect(sc, v3(0, 0, 5), v3(0, 0, -1), 0, 100, &h));
    CHECK_NEAR(h.uv.y, 0.0, 1e-3);
    /* negative radius and mirroring: inward normals */
    CHECK(scene_intersect(sc, v3(15, 0, 0), v3(-1, 0, 0), 0, 100, &h));
    CHECK(h.shape == &sc->shapes[1]);
    CHECK_V3(h.ng, -1, 0, 0, 1e-6);
    CHECK(scene_intersect(sc, v3(25, 0, 0), v3(-1, 0, 0), 0, 100, &h));
    CHECK(h.shape == &sc->shapes[2]);
    CHECK_V3(h.ng, -1, 0, 0, 1e-6);
    EXPECT_ERROR(ctx, "<shape type='sphere'><float name='radius' value='0'/></shape>", "radius must be nonzero");
    pbdr_scene_release(sc);
    pbdr_context_release(ctx);
}

/* Mitsuba gives an emitting shape without a BSDF a black diffuse one
 * (reflectance 0), other shapes diffuse 0.5; and an emitter's shape stays
 * its shape however many shapes follow (the array they live in grows). */
TEST(shape_default_bsdf_and_emitter_shape)
{
    pbdr_context *ctx = test_context(1);
    char body[16384] = "<shape type='rectangle'><emitter type='area'/></shape>\n";
    for (int i = 0; i < 40; i++) {
        char one[256];
        snprintf(one, sizeof one, "<shape type='sphere'><point name='center' value='%d,5,0'/></shape>\n", 3 * i);
        strcat(body, one);
    }
    pbdr_scene *sc = LOAD_OK(ctx, body);
    CHECK(sc->shape_count == 41);
    const shape *light = &sc->shapes[0];
    CHECK(light->emitter && light->emitter->shape == light);
    CHECK(light->bsdf->type == BSDF_DIFFUSE && light->bsdf->diffuse.reflectance->value.x == 0.f);
    CHECK(sc->shapes[7].bsdf->type == BSDF_DIFFUSE && sc->shapes[7].bsdf->diffuse.reflectance->value.x == 0.5f);
    surface_hit ref = {0};
    ref.p = v3(0, 0, 3);
    emitter_sample es;
    CHECK(emitter_sample_direction(sc, &ref, v3(0.5f, 0.3f, 0.6f), &es));
    CHECK_NEAR(es.pdf * (float)sc->emitter_count, es.dist * es.dist / (4.0 * -vdot(es.light_n, es.wo)), 1e-4);
    pbdr_scene_release(sc);
    pbdr_context_release(ctx);
}

/* -------------------------------------------------------------- instancing */

/* The members of the shapegroup, each with its own transform ops; the copies
 * scene puts the instance's ops after the member's (Mitsuba composes a
 * <transform>'s ops in order: the later ones act last). */
static const struct member {
    const char *type, *params, *ops, *color;
} members[] = {
    {"cube", "", "<scale value='0.4'/><translate x='-1'/>", "0.9, 0.1, 0.1"},
    {"sphere", "<point name='center' value='0.8, 0, 0'/><float name='radius' value='0.35'/>", "", "0.1, 0.9, 0.1"},
    {"cylinder",
     "<point name='p0' value='0,-1,0'/><point name='p1' value='0,-1,0.6'/><float name='radius' value='0.3'/>",
     "<rotate x='1' angle='20'/>", "0.1, 0.1, 0.9"},
    {"disk", "", "<scale value='0.5'/><rotate y='1' angle='30'/><translate y='1'/>", "0.5, 0.5, 0.1"},
    {"obj", "<string name='filename' value='tetra.obj'/>", "<translate x='0.2' y='0.3' z='0.5'/>", "0.1, 0.5, 0.5"},
};
static const char *const instance_ops[] = {
    "<rotate x='1' y='1' angle='30'/><translate x='-1.5' z='-1'/>",
    "<scale x='1.5' y='1.5' z='1.5'/><rotate z='1' angle='-50'/><translate x='1.6' y='0.4' z='0.5'/>",
};

/* With uvs: tangents follow dp/du, and a mesh without uvs gets one built
 * around its normal in the shape's own space (as Mitsuba), which for an
 * instanced copy is not the world copy's, so frames (and the random
 * directions sampled in them) would differ. */
static void write_tetra(void)
{
    const char *obj = "v 0 0 0\nv 0.5 0 0\nv 0 0.5 0\nv 0 0 0.5\nvt 0 0\nvt 1 0\nvt 0 1\nvt 1 1\n"
                      "f 1/1 3/3 2/2\nf 1/1 2/2 4/4\nf 1/1 4/4 3/3\nf 2/2 3/3 4/4\n";
    test_write_bytes(test_path("tetra.obj"), obj, strlen(obj));
}

static void append_member(char *out, size_t size, const struct member *m, const char *extra_ops)
{
    size_t len = strlen(out);
    snprintf(out + len, size - len,
             "<shape type='%s'>%s<transform name='to_world'>%s%s</transform>"
             "<bsdf type='diffuse'><rgb name='reflectance' value='%s'/></bsdf></shape>\n",
             m->type, m->params, m->ops, extra_ops, m->color);
}

/* body: the shapes either as a shapegroup instanced twice or as copies. */
static void instancing_scene(char *out, size_t size, int instanced)
{
    out[0] = '\0';
    int count = (int)(sizeof members / sizeof members[0]);
    if (instanced) {
        strcat(out, "<shape type='shapegroup' id='group'>\n");
        for (int i = 0; i < count; i++)
            append_member(out, size, &members[i], "");
        strcat(out, "</shape>\n");
        for (int k = 0; k < 2; k++) {
            size_t len = strlen(out);
            snprintf(out + len, size - len,
                     "<shape type='instance'><ref id='group'/><transform name='to_world'>%s</transform></shape>\n",
                     instance_ops[k]);
        }
    } else {
        for (int k = 0; k < 2; k++)
            for (int i = 0; i < count; i++)
                append_member(out, size, &members[i], instance_ops[k]);
    }
}

/* Every hit of an instanced group equals the hit of the same shapes copied
 * into the world: position, normals, uv and the member's BSDF. */
TEST(shape_instance_hits_match_copies)
{
    pbdr_context *ctx = test_context(1);
    write_tetra();
    char body[16384];
    instancing_scene(body, sizeof body, 1);
    pbdr_scene *inst = LOAD_OK(ctx, body);
    instancing_scene(body, sizeof body, 0);
    pbdr_scene *copies = LOAD_OK(ctx, body);
    CHECK(inst->shape_count == 2 && inst->group_count == 1 && inst->groups[0]->shape_count == 5);
    CHECK(copies->shape_count == 10);
    rng r = rng_seed(5, 9);
    int hits = 0, per_member[5] = {0};
    for (int i = 0; i < 4000; i++) {
        vec3 o = vscale(warp_uniform_sphere((vec2){rng_next(&r), rng_next(&r)}), 6.f);
        vec3 target = v3(rng_next(&r) * 5 - 2.5f, rng_next(&r) * 3 - 1.5f, rng_next(&r) * 3 - 1.5f);
        vec3 d = vnormalize(vsub(target, o));
        surface_hit a, b;
        int ha = scene_intersect(inst, o, d, 0, 100, &a), hb = scene_intersect(copies, o, d, 0, 100, &b);
        if (ha != hb) {
            /* only a grazing edge hit may round differently */
            surface_hit *h = ha ? &a : &b;
            CHECK_MSG(fabs(vdot(h->ng, d)) < 0.02f, "ray %d: instance hit %d, copies hit %d", i, ha, hb);
            continue;
        }
        if (!ha)
            continue;
        hits++;
        CHECK(a.instance == &inst->shapes[0] || a.instance == &inst->shapes[1]);
        CHECK(b.instance == NULL);
        CHECK_MSG(fabs(a.t - b.t) < 1e-4f * (1 + b.t), "ray %d: t %g vs %g", i, a.t, b.t);
        CHECK_MSG(vlen(vsub(a.p, b.p)) < 2e-4f, "ray %d: p differs by %g", i, vlen(vsub(a.p, b.p)));
        CHECK_MSG(vdot(a.ng, b.ng) > 0.9999f && vdot(a.sh.n, b.sh.n) > 0.9999f, "ray %d: normals differ", i);
        CHECK_MSG(vdot(a.sh.s, b.sh.s) > 0.999f, "ray %d: tangents differ", i);
        CHECK_NEAR(vdot(a.sh.s, a.sh.n), 0.0, 1e-5);
        CHECK_NEAR(vlen(a.sh.t), 1.0, 1e-5);
        CHECK_MSG(fabs(a.uv.x - b.uv.x) < 1e-3f && fabs(a.uv.y - b.uv.y) < 1e-3f, "ray %d: uv differs", i);
        CHECK(a.shape->type == b.shape->type);
        vec3 ra = a.shape->bsdf->diffuse.reflectance->value, rb = b.shape->bsdf->diffuse.reflectance->value;
        CHECK_MSG(ra.x == rb.x && ra.y == rb.y && ra.z == rb.z, "ray %d: the BSDF differs", i);
        per_member[(size_t)(a.shape - inst->groups[0]->shapes)]++;
    }
    CHECK(hits > 800);
    for (int m = 0; m < 5; m++)
        CHECK_MSG(per_member[m] > 20, "member %d hit %d times", m, per_member[m]);
    /* shadow rays see instances too */
    CHECK(scene_occluded(inst, v3(-1.5f - 1, 0, -1), v3(1, 0, 0), 0, 5) ==
          scene_occluded(copies, v3(-1.5f - 1, 0, -1), v3(1, 0, 0), 0, 5));
    pbdr_scene_release(inst);
    pbdr_scene_release(copies);
    pbdr_context_release(ctx);
}

/* A group instanced twice renders like the two copies (same seed): the
 * paths see the same geometry and frames up to float rounding, so the images
 * agree far below their noise (measured: mean |difference| 4e-9 of a mean
 * 0.26, no value off by 1e-3). */
TEST(shape_instance_renders_like_copies)
{
    pbdr_context *ctx = test_context(0);
    write_tetra();
    char body[16384], xml[20000];
    pbdr_image *img[2];
    for (int instanced = 0; instanced < 2; instanced++) {
        instancing_scene(body, sizeof body, instanced);
        snprintf(xml, sizeof xml,
                 "<scene version='3.0.0'><integrator type='path'><integer name='max_depth' value='4'/></integrator>"
                 "<sensor type='perspective'><float name='fov' value='45'/><transform name='to_world'>"
                 "<lookat origin='0,-3,7' target='0,0,0' up='0,1,0'/></transform><film type='hdrfilm'>"
                 "<integer name='width' value='48'/><integer name='height' value='32'/></film></sensor>\n"
                 "<emitter type='point'><point name='position' value='2,-4,5'/><rgb name='intensity' value='40'/>"
                 "</emitter><emitter type='constant'><rgb name='radiance' value='0.3'/></emitter>\n%s</scene>",
                 body);
        img[instanced] = test_render_xml(ctx, xml, test_tmpdir(), 16, 3);
    }
    const float *a = pbdr_image_data(img[0]), *b = pbdr_image_data(img[1]);
    size_t n = (size_t)48 * 32 * 3, far = 0;
    double diff = 0, mean = 0;
    for (size_t i = 0; i < n; i++) {
        diff += fabs(a[i] - b[i]);
        mean += a[i];
        far += fabs(a[i] - b[i]) > 1e-3 * (1 + fabs(a[i]));
    }
    mean /= n;
    printf("    mean abs diff %g, image mean %g, %zu of %zu values differ > 1e-3\n", diff / n, mean, far, n);
    CHECK(mean > 0.05);
    CHECK_MSG(diff / n < 1e-6 * mean, "mean |difference| %g (image mean %g)", diff / n, mean);
    CHECK_MSG(far <= n / 1000, "%zu of %zu values differ by more than 1e-3", far, n);
    pbdr_image_release(img[0]);
    pbdr_image_release(img[1]);
    pbdr_context_release(ctx);
}

TEST(shape_instance_errors)
{
    pbdr_context *ctx = test_context(1);
    EXPECT_ERROR(ctx, "<shape type='shapegroup' id='g'><shape type='sphere'><emitter type='area'/></shape></shape>",
                 "a shape inside a shapegroup cannot be an emitter");
    EXPECT_ERROR(ctx, "<shape type='shapegroup' id='g'><shape type='shapegroup'><shape type='sphere'/></shape></shape>",
                 "nested instancing");
    EXPECT_ERROR(ctx, "<shape type='shapegroup' id='g'><shape type='sphere'/></shape>"
                      "<shape type='shapegroup' id='h'><shape type='instance'><ref id='g'/></shape></shape>",
                 "nested instancing");
    EXPECT_ERROR(ctx, "<shape type='instance'/>", "an instance needs a shapegroup");
    EXPECT_ERROR(ctx, "<shape type='shapegroup' id='g'><shape type='sphere'/></shape>"
                      "<shape type='instance'><ref id='g'/><bsdf type='diffuse'/></shape>",
                 "an instance takes only a shapegroup, not a bsdf");
    EXPECT_ERROR(ctx, "<shape type='shapegroup' id='g'><shape type='sphere'/></shape>"
                      "<shape type='instance'><ref id='g'/><ref id='g'/></shape>",
                 "a single shapegroup");
    EXPECT_ERROR(ctx, "<shape type='sphere' id='s'/><shape type='instance'><ref id='s'/></shape>",
                 "an instance takes only a shapegroup");
    EXPECT_ERROR(ctx, "<shape type='shapegroup' id='g'><transform name='to_world'><scale value='2'/></transform>"
                      "<shape type='sphere'/></shape>",
                 "a shapegroup has no 'to_world'");
    EXPECT_ERROR(ctx, "<shape type='shapegroup' id='g'><bsdf type='diffuse'/></shape>",
                 "a shapegroup holds only nested shapes, not a bsdf");
    EXPECT_ERROR(ctx, "<shape type='shapegroup' id='g'><shape type='sphere'/></shape>"
                      "<shape type='instance'><ref id='g'/><transform name='to_world'><scale value='0'/></transform>"
                      "</shape>",
                 "singular");
    EXPECT_ERROR(ctx, "<shape type='shapegroup' id='g'><shape type='sphere'/></shape>"
                      "<shape type='instance'><ref id='g'/><transform name='to_world'>"
                      "<matrix value='1 0 0 0 0 1 0 0 0 0 1 0 0 0.5 0 1'/></transform></shape>",
                 "must be affine");
    pbdr_context_release(ctx);
}

/* Instanced meshes have no vertex_positions parameter (an instanced vertex
 * has as many world positions as instances); top-level meshes keep theirs. A
 * null BSDF inside a group still marks the scene for volpath's null
 * crossings. An unused shapegroup renders nothing. */
TEST(shape_instance_parameters)
{
    pbdr_context *ctx = test_context(1);
    pbdr_scene *sc = LOAD_OK(ctx, "<shape type='shapegroup' id='g'><shape type='rectangle' id='quad'>"
                                  "<bsdf type='null'/></shape></shape>\n"
                                  "<shape type='instance'><ref id='g'/></shape>\n"
                                  "<shape type='shapegroup' id='unused'><shape type='cube'/></shape>\n"
                                  "<shape type='rectangle' id='top'><transform name='to_world'>"
                                  "<translate z='-3'/></transform></shape>\n");
    pbdr_param *p = NULL;
    CHECK(pbdr_scene_find_param(ctx, sc, "top.vertex_positions", &p) == PBDR_OK);
    CHECK(pbdr_scene_find_param(ctx, sc, "quad.vertex_positions", &p) != PBDR_OK);
    CHECK(pbdr_scene_find_param(ctx, sc, "g.quad.vertex_positions", &p) != PBDR_OK);
    CHECK(sc->has_null_surfaces);
    surface_hit h;
    CHECK(scene_intersect(sc, v3(0, 0, 5), v3(0, 0, -1), 0, 100, &h));
    CHECK(h.shape->bsdf->type == BSDF_NULL && h.instance == &sc->shapes[0]);
    CHECK(!scene_intersect(sc, v3(5, 5, 5), vnormalize(v3(-1, -1, -1)), 0, 100, &h) || h.shape->type != SHAPE_MESH ||
          h.shape->face_count != 12);
    pbdr_scene_release(sc);
    pbdr_context_release(ctx);
}

/* ---------------------------------------------------------------- sdfgrid */

/* Writes a one-channel .vol of f at the grid's corner samples i / (res - 1). */
static void write_sdf_vol(pbdr_context *ctx, const char *name, const int res[3], double (*f)(double, double, double))
{
    size_t n = (size_t)res[0] * res[1] * res[2];
    float *v = malloc(n * sizeof *v);
    for (int z = 0; z < res[2]; z++)
        for (int y = 0; y < res[1]; y++)
            for (int x = 0; x < res[0]; x++)
                v[x + (size_t)res[0] * (y + (size_t)res[1] * z)] =
                    (float)f((double)x / (res[0] - 1), (double)y / (res[1] - 1), (double)z / (res[2] - 1));
    grid g;
    const float bg[3] = {0, 0, 0};
    REQUIRE_OK(ctx, grid_create_dense(ctx, &g, res, 1, v, bg, GRID_OUTSIDE_CLAMP));
    REQUIRE_OK(ctx, grid_save_vol(ctx, test_path(name), &g, v3(0, 0, 0), v3(1, 1, 1)));
    grid_free(&g);
    free(v);
}

static double plane_sdf(double x, double y, double z) { (void)x; (void)y; return z - 0.37; }
static double sphere_sdf(double x, double y, double z)
{
    return sqrt((x - 0.5) * (x - 0.5) + (y - 0.45) * (y - 0.45) + (z - 0.55) * (z - 0.55)) - 0.3;
}

/* A plane is exactly trilinear: every hit lies on it, with its normal, in
 * both normal modes, on a grid that is not a cube and under a non-uniform
 * scale (the axes must not be mixed up). */
TEST(shape_sdfgrid_plane_exact)
{
    pbdr_context *ctx = test_context(1);
    write_sdf_vol(ctx, "plane.vol", (const int[3]){9, 7, 5}, plane_sdf);
    for (int smooth = 0; smooth < 2; smooth++) {
        char body[1024];
        snprintf(body, sizeof body,
                 "<shape type='sdfgrid'><string name='filename' value='plane.vol'/>"
                 "<string name='normals' value='%s'/><transform name='to_world'><scale x='2' y='3' z='4'/>"
                 "<translate x='-1' y='-1.5' z='-2'/></transform></shape>\n",
                 smooth ? "smooth" : "analytic");
        pbdr_scene *sc = LOAD_OK(ctx, body);
        CHECK(sc->shapes[0].type == SHAPE_SDFGRID && sc->shapes[0].area == 0.f);
        CHECK(sc->shapes[0].sdf->voxel_count == 8 * 6); /* one layer: z samples 0.25 and 0.5 bracket 0.37 */
        rng r = rng_seed(3, smooth);
        double plane_z = 4 * 0.37 - 2;
        int hits = 0;
        for (int i = 0; i < 500; i++) {
            vec3 target = v3(rng_next(&r) * 1.8f - 0.9f, rng_next(&r) * 2.8f - 1.4f, (float)plane_z);
            vec3 o = vadd(target, vscale(dir(rng_next(&r) - 0.5f, rng_next(&r) - 0.5f, 1.f), 5.f));
            if (i % 2)
                o = vadd(target, vscale(dir(rng_next(&r) - 0.5f, rng_next(&r) - 0.5f, -1.f), 5.f));
            vec3 d = vnormalize(vsub(target, o));
            surface_hit h;
            if (!scene_intersect(sc, o, d, 0, 100, &h)) {
                test_fail(__FILE__, __LINE__, "ray %d misses the plane", i);
                continue;
            }
            hits++;
            CHECK_NEAR(h.p.z, plane_z, 1e-4);
            CHECK_NEAR(h.p.x, target.x, 1e-4);
            CHECK_NEAR(h.t, vlen(vsub(target, o)), 1e-4);
            CHECK_V3(h.ng, 0, 0, 1, 1e-4);
            CHECK_V3(h.sh.n, 0, 0, 1, 1e-4);
        }
        CHECK(hits == 500);
        pbdr_scene_release(sc);
    }
    pbdr_context_release(ctx);
}

/* A sphere's distance field on a 24^3 grid: hits within the trilinear
 * interpolation error of the sphere, both normal modes close to radial, and
 * the smooth normals continuous where the analytic ones jump at voxel faces. */
TEST(shape_sdfgrid_sphere)
{
    pbdr_context *ctx = test_context(1);
    write_sdf_vol(ctx, "sphere.vol", (const int[3]){24, 24, 24}, sphere_sdf);
    double worst_angle[2] = {0, 0};
    for (int smooth = 0; smooth < 2; smooth++) {
        char body[1024];
        snprintf(body, sizeof body,
                 "<shape type='sdfgrid'><string name='filename' value='sphere.vol'/>"
                 "<string name='normals' value='%s'/></shape>\n",
                 smooth ? "smooth" : "analytic");
        pbdr_scene *sc = LOAD_OK(ctx, body);
        rng r = rng_seed(8, 1);
        vec3 c = v3(0.5f, 0.45f, 0.55f);
        int hits = 0;
        for (int i = 0; i < 1000; i++) {
            vec3 o = vadd(c, vscale(warp_uniform_sphere((vec2){rng_next(&r), rng_next(&r)}), 2.f));
            vec3 offset = v3(rng_next(&r) * 0.4f - 0.2f, rng_next(&r) * 0.4f - 0.2f, rng_next(&r) * 0.4f - 0.2f);
            vec3 target = vadd(c, offset);
            vec3 d = vnormalize(vsub(target, o));
            surface_hit h;
            if (!scene_intersect(sc, o, d, 0, 100, &h))
                continue;
            hits++;
            vec3 radial = vnormalize(vsub(h.p, c));
            CHECK_NEAR(vlen(vsub(h.p, c)), 0.3, 2e-3);
            CHECK(vdot(h.ng, radial) > 0.995f);
            double angle = acos(fmin(1.0, vdot(h.sh.n, radial)));
            worst_angle[smooth] = fmax(worst_angle[smooth], angle);
            /* the first hit from outside faces the ray */
            CHECK(vdot(h.ng, d) < 0.f);
        }
        CHECK(hits > 900);
        pbdr_scene_release(sc);
    }
    CHECK_MSG(worst_angle[0] < 0.1 && worst_angle[1] < 0.1, "normals off radial by %g / %g rad", worst_angle[0],
              worst_angle[1]);
    pbdr_context_release(ctx);
}

static double constant_sdf(double x, double y, double z) { (void)x; (void)y; (void)z; return 0.5; }

TEST(shape_sdfgrid_errors)
{
    pbdr_context *ctx = test_context(1);
    write_sdf_vol(ctx, "sphere.vol", (const int[3]){6, 6, 6}, sphere_sdf);
    write_sdf_vol(ctx, "empty.vol", (const int[3]){4, 4, 4}, constant_sdf);
    write_sdf_vol(ctx, "flat.vol", (const int[3]){4, 1, 4}, plane_sdf);
    EXPECT_ERROR(ctx, "<shape type='sdfgrid'/>", "the parameter 'filename' is required");
    EXPECT_ERROR(ctx, "<shape type='sdfgrid'><string name='filename' value='empty.vol'/></shape>",
                 "no voxel with a sign change");
    EXPECT_ERROR(ctx, "<shape type='sdfgrid'><string name='filename' value='flat.vol'/></shape>",
                 "at least 2 per axis");
    EXPECT_ERROR(ctx, "<shape type='sdfgrid'><string name='filename' value='missing.vol'/></shape>", "missing.vol");
    EXPECT_ERROR(ctx, "<shape type='sdfgrid'><string name='filename' value='sphere.vol'/>"
                      "<string name='normals' value='bumpy'/></shape>", "normals");
    EXPECT_ERROR(ctx, "<shape type='sdfgrid'><string name='filename' value='sphere.vol'/>"
                      "<boolean name='flip_normals' value='true'/></shape>", "flip_normals");
    EXPECT_ERROR(ctx,
                 "<shape type='sdfgrid'><string name='filename' value='sphere.vol'/><emitter type='area'/></shape>",
                 "an sdfgrid cannot be an area emitter");
    /* three channels */
    grid g;
    float v[3 * 8] = {0};
    v[0] = -1;
    const float bg[3] = {0, 0, 0};
    REQUIRE_OK(ctx, grid_create_dense(ctx, &g, (const int[3]){2, 2, 2}, 3, v, bg, GRID_OUTSIDE_CLAMP));
    REQUIRE_OK(ctx, grid_save_vol(ctx, test_path("rgb.vol"), &g, v3(0, 0, 0), v3(1, 1, 1)));
    grid_free(&g);
    EXPECT_ERROR(ctx, "<shape type='sdfgrid'><string name='filename' value='rgb.vol'/></shape>",
                 "3 channels, an SDF grid has 1");
    pbdr_context_release(ctx);
}

/* ------------------------------------------- Mitsuba's own reference scenes */

static char *read_text(const char *path)
{
    FILE *f = fopen(path, "rb");
    if (!f)
        return NULL;
    fseek(f, 0, SEEK_END);
    long n = ftell(f);
    fseek(f, 0, SEEK_SET);
    char *s = malloc((size_t)n + 1);
    size_t got = fread(s, 1, (size_t)n, f);
    fclose(f);
    s[got] = '\0';
    return s;
}

/* Replaces the first occurrence of from (if any) by to; returns whether it did. */
static int replace_once(char **text, const char *from, const char *to)
{
    char *at = strstr(*text, from);
    if (!at)
        return 0;
    size_t n = strlen(*text) - strlen(from) + strlen(to) + 1, head = (size_t)(at - *text);
    char *out = malloc(n);
    memcpy(out, *text, head);
    strcpy(out + head, to);
    strcat(out, at + strlen(from));
    free(*text);
    *text = out;
    return 1;
}

/* Features of these scenes that other parts of pbdr are gaining while the
 * shapes are tested here: each stand-in is used only while pbdr refuses
 * the original (the scene is first tried unchanged). The moment integrator
 * gives the nested integrator's image; a checkerboard of colours c0, c1 is a
 * 2x2 nearest-filtered bitmap; <path> is the common folder spelled out. */
static char *with_stand_ins(pbdr_context *ctx, const char *scene_dir, char *text)
{
    const char *msg = pbdr_last_error(ctx);
    if (strstr(msg, "moment")) {
        replace_once(&text, "<integrator type=\"moment\">", "");
        replace_once(&text, "</integrator>\n    </integrator>", "</integrator>");
    } else if (strstr(msg, "<path>")) {
        replace_once(&text, "<path value=\"../../../common\"/>", "");
        char common[4200];
        snprintf(common, sizeof common, "value=\"%s/../../../common/meshes/", scene_dir);
        replace_once(&text, "value=\"meshes/", common);
    } else if (strstr(msg, "checkerboard")) {
        /* Mitsuba's checkerboard: color0 where (u mod 1 < 0.5) == (v mod 1 < 0.5) */
        float rgb[12];
        for (int i = 0; i < 4; i++)
            for (int c = 0; c < 3; c++)
                rgb[3 * i + c] = (i == 0 || i == 3) ? 0.8f : 0.1f;
        pbdr_image *img = NULL;
        REQUIRE_OK(ctx, pbdr_image_create(ctx, 2, 2, 3, &img));
        memcpy(pbdr_image_data(img), rgb, sizeof rgb);
        REQUIRE_OK(ctx, pbdr_image_write(ctx, img, test_path("checker.exr")));
        pbdr_image_release(img);
        char bitmap[4400];
        snprintf(bitmap, sizeof bitmap,
                 "type=\"bitmap\"><string name=\"filename\" value=\"%s\"/>"
                 "<string name=\"filter_type\" value=\"nearest\"/>",
                 test_path("checker.exr"));
        if (!strstr(text, "<rgb name=\"color0\" value=\"0.8\"/>") ||
            !strstr(text, "<rgb name=\"color1\" value=\"0.1\"/>"))
            return NULL;
        replace_once(&text, "type=\"checkerboard\">", bitmap);
        replace_once(&text, "<rgb name=\"color0\" value=\"0.8\"/>", "");
        replace_once(&text, "<rgb name=\"color1\" value=\"0.1\"/>", "");
    } else {
        return NULL;
    }
    return text;
}

/* x with erfc(x) = y, for y in (0, 1], by bisection (erfc decreases). */
static double erfcinv_approx(double y)
{
    double lo = 0, hi = 20;
    for (int i = 0; i < 200; i++) {
        double mid = 0.5 * (lo + hi);
        if (erfc(mid) > y)
            lo = mid;
        else
            hi = mid;
    }
    return 0.5 * (lo + hi);
}

/* Mitsuba's linear sRGB -> XYZ matrix (spectrum.h srgb_to_xyz). */
static void to_xyz(const float *rgb, double xyz[3])
{
    static const double m[9] = {0.412453, 0.357580, 0.180423, 0.212671, 0.715160,
                                0.072169, 0.019334, 0.119193, 0.950227};
    for (int i = 0; i < 3; i++)
        xyz[i] = m[3 * i] * rgb[0] + m[3 * i + 1] * rgb[1] + m[3 * i + 2] * rgb[2];
}

/* Renders a scene of mitsuba-data-tests at Mitsuba's test sample count
 * (2e6 / pixels, at least 8) and runs Mitsuba's test
 * (src/render/tests/test_renders.py): image, reference and variance go to
 * XYZ (the variance file holds XYZ variances written as RGB, hence its
 * negative values), z = |mean - ref| sqrt(spp / max(var, 1e-4)) per channel
 * against the threshold of a Sidak-corrected 1% over the pixels, and at
 * least 99.75% of the pixels' channels must pass. */
static void check_against_mitsuba(const char *group, const char *name)
{
    const char *scenes = test_shared_scenes();
    if (!scenes)
        test_skip("no shared scenes folder");
    char dir[4200], path[4400], ref_path[4400], var_path[4400];
    snprintf(dir, sizeof dir, "%s/mitsuba-data-tests/tests/scenes/%s", scenes, group);
    snprintf(path, sizeof path, "%s/%s_path.xml", dir, name);
    snprintf(ref_path, sizeof ref_path, "%s/refs/%s_ref_rgb.exr", dir, name);
    snprintf(var_path, sizeof var_path, "%s/refs/%s_ref_rgb_var.exr", dir, name);
    char *text = read_text(path);
    if (!text)
        test_skip("scene not in the shared folder");
    pbdr_context *ctx = test_context(0);
    pbdr_scene *sc = NULL;
    for (int attempt = 0; attempt < 4 && pbdr_scene_load_string(ctx, text, dir, NULL, &sc) != PBDR_OK; attempt++)
        if (!(text = with_stand_ins(ctx, dir, text))) {
            test_fail(__FILE__, __LINE__, "%s does not load: %s", name, pbdr_last_error(ctx));
            exit(1);
        }
    if (!sc) {
        test_fail(__FILE__, __LINE__, "%s does not load: %s", name, pbdr_last_error(ctx));
        exit(1);
    }
    pbdr_image *ref = NULL, *var = NULL, *img = NULL;
    REQUIRE_OK(ctx, pbdr_image_read(ctx, ref_path, &ref));
    REQUIRE_OK(ctx, pbdr_image_read(ctx, var_path, &var));
    int w = pbdr_image_width(ref), h = pbdr_image_height(ref);
    size_t pixels = (size_t)w * h, n = 3 * pixels, passed = 0;
    /* Mitsuba's budget (at least 8 spp); a quarter of it in the sanitized run */
    int spp = (int)(2e6 / (double)pixels);
    spp = spp < 8 ? 8 : spp;
    if (test_sanitized())
        spp = spp / 4 < 4 ? 4 : spp / 4;
    pbdr_render_options ro;
    pbdr_render_options_init(&ro);
    ro.spp = spp;
    ro.seed = 0;
    ro.seed_set = 1;
    REQUIRE_OK(ctx, pbdr_render(ctx, sc, &ro, &img, NULL));
    CHECK(pbdr_image_width(img) == w && pbdr_image_height(img) == h);
    /* two-sided p > alpha, alpha = 1 - (1 - 0.01)^(1 / pixels) */
    double alpha = 1 - pow(0.99, 1.0 / (double)pixels), z_max = sqrt(2) * erfcinv_approx(alpha);
    int cr = pbdr_image_channels(ref), cv = pbdr_image_channels(var), ci = pbdr_image_channels(img);
    const float *a = pbdr_image_data(img), *r = pbdr_image_data(ref), *v = pbdr_image_data(var);
    double mean[2][3] = {{0}};
    for (size_t p = 0; p < pixels; p++) {
        double x[3], y[3], s2[3];
        to_xyz(a + p * ci, x);
        to_xyz(r + p * cr, y);
        to_xyz(v + p * cv, s2);
        for (int c = 0; c < 3; c++) {
            double z = fabs(x[c] - y[c]) * sqrt(spp / (s2[c] > 1e-4 ? s2[c] : 1e-4));
            passed += z <= z_max;
            if (z > z_max && getenv("SHAPES_DEBUG"))
                printf("      pixel %zu,%zu XYZ %d: %g vs %g (var %g, z %.1f)\n", p % w, p / w, c, x[c], y[c],
                       s2[c], z);
            mean[0][c] += a[p * ci + c] / (double)pixels;
            mean[1][c] += r[p * cr + c] / (double)pixels;
        }
    }
    printf("    %s: %d spp, %.3f%% of pixel channels pass (z <= %.2f); RGB means %.4f %.4f %.4f vs %.4f %.4f %.4f\n",
           name, spp, 100.0 * passed / n, z_max, mean[0][0], mean[0][1], mean[0][2], mean[1][0], mean[1][1],
           mean[1][2]);
    CHECK_MSG(passed >= 0.9975 * n, "%s: only %zu of %zu pixel channels within Mitsuba's noise", name, passed, n);
    for (int c = 0; c < 3; c++)
        CHECK_NEAR(mean[0][c], mean[1][c], 0.01 * mean[1][c]);
    pbdr_image_release(img);
    pbdr_image_release(ref);
    pbdr_image_release(var);
    pbdr_scene_release(sc);
    free(text);
    pbdr_context_release(ctx);
}

TEST(shape_mitsuba_instancing_scene)
{
    check_against_mitsuba("instancing", "test_instancing");
}

TEST(shape_mitsuba_various_shapes_scene)
{
    check_against_mitsuba("various_shapes", "test_various_shapes");
}

/* --------------------------------------------------------- mesh attributes */

/* A PLY grid whose vertex attribute is the linear function g(p) = (x + 2y,
 * 3 - z, 0.5 - x) of the object-space position and whose face attribute is the face's
 * index: barycentric interpolation reproduces g exactly at every hit, the
 * face attribute is the hit triangle's, also through an instance. */
TEST(shape_mesh_attribute_eval)
{
    pbdr_context *ctx = test_context(1);
    char text[65536];
    int n = 6, len = snprintf(text, sizeof text,
                              "ply\nformat ascii 1.0\nelement vertex %d\nproperty float x\nproperty float y\n"
                              "property float z\nproperty float g_x\nproperty float g_y\nproperty float g_z\n"
                              "element face %d\nproperty list uchar int vertex_indices\nproperty float id_0\n"
                              "end_header\n",
                              (n + 1) * (n + 1), n * n);
    for (int j = 0; j <= n; j++)
        for (int i = 0; i <= n; i++) {
            double x = i / (double)n * 2 - 1, y = j / (double)n * 2 - 1, z = 0.3 * sin(3 * x) * cos(2 * y);
            len += snprintf(text + len, sizeof text - len, "%.9g %.9g %.9g %.9g %.9g %.9g\n", x, y, z, x + 2 * y, 3 - z,
                            0.5 - x);
        }
    for (int j = 0; j < n; j++)
        for (int i = 0; i < n; i++) {
            int v = j * (n + 1) + i;
            len += snprintf(text + len, sizeof text - len, "4 %d %d %d %d %d\n", v, v + 1, v + n + 2, v + n + 1,
                            j * n + i);
        }
    test_write_bytes(test_path("attr.ply"), text, (size_t)len);
    pbdr_scene *sc = LOAD_OK(ctx, "<shape type='ply' id='grid'><string name='filename' value='attr.ply'/></shape>\n"
                                  "<shape type='shapegroup' id='g'><shape type='ply'>"
                                  "<string name='filename' value='attr.ply'/></shape></shape>\n"
                                  "<shape type='instance'><ref id='g'/><transform name='to_world'>"
                                  "<rotate x='1' angle='30'/><translate x='5'/></transform></shape>\n");
    const mesh_attribute *g = shape_find_attribute(&sc->shapes[0], "vertex_g");
    const mesh_attribute *id = shape_find_attribute(&sc->shapes[0], "face_id");
    CHECK(g && g->channels == 3 && id && id->channels == 1);
    CHECK(!shape_find_attribute(&sc->shapes[0], "vertex_color"));
    rng r = rng_seed(21, 0);
    int hits = 0;
    for (int i = 0; i < 400 && g && id; i++) {
        int instanced = i & 1;
        float x = rng_next(&r) * 1.9f - 0.95f, y = rng_next(&r) * 1.9f - 0.95f;
        vec3 o = v3(x, y, 3), d = v3(0, 0, -1);
        mat4 to_world = instanced ? sc->shapes[1].to_world : mat4_identity(), to_object;
        mat4_inverse(&to_world, &to_object);
        o = mat4_point(&to_world, o);
        d = vnormalize(mat4_vector(&to_world, d));
        surface_hit h;
        if (!scene_intersect(sc, o, d, 0, 100, &h)) {
            test_fail(__FILE__, __LINE__, "ray %d misses", i);
            continue;
        }
        hits++;
        CHECK(h.shape->type == SHAPE_MESH && (h.instance != NULL) == instanced);
        const mesh_attribute *ga = shape_find_attribute(h.shape, "vertex_g"),
                             *ia = shape_find_attribute(h.shape, "face_id");
        float out[MESH_ATTRIBUTE_MAX_CHANNELS];
        CHECK(shape_attribute_eval(ga, &h, out) == 3);
        vec3 p = mat4_point(&to_object, h.p);
        CHECK_NEAR(out[0], p.x + 2 * p.y, 2e-5);
        CHECK_NEAR(out[1], 3 - p.z, 2e-5);
        CHECK_NEAR(out[2], 0.5 - p.x, 2e-5);
        CHECK(shape_attribute_eval(ia, &h, out) == 1);
        int cell = (int)floorf((p.y + 1) / 2 * n) * n + (int)floorf((p.x + 1) / 2 * n);
        CHECK_MSG(out[0] == (float)cell || fabsf(fmodf((p.x + 1) / 2 * n + 1e-3f, 1.f)) < 2e-3f ||
                      fabsf(fmodf((p.y + 1) / 2 * n + 1e-3f, 1.f)) < 2e-3f,
                  "ray %d: face %g, expected %d", i, out[0], cell);
    }
    CHECK(hits == 400);
    pbdr_scene_release(sc);
    pbdr_context_release(ctx);
}

/* ------------------------------------------------- mesh plugins' options */

/* Mitsuba's cube (cube.cpp): on +z, u = (y + 1) / 2, v = (x + 1) / 2; on -x,
 * u = (y + 1) / 2, v = (z + 1) / 2; on -y, u = (z + 1) / 2, v = (x + 1) / 2.
 * face_normals drops the vertex normals of rectangle and cube (Mitsuba's
 * Mesh reads it for every mesh); ply takes flip_tex_coords (default false). */
TEST(shape_mesh_plugin_options)
{
    pbdr_context *ctx = test_context(1);
    const char *ply = "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\n"
                      "property float u\nproperty float v\nelement face 1\nproperty list uchar int vertex_indices\n"
                      "end_header\n0 0 0 0.25 0.125\n1 0 0 1 0\n0 1 0 0 1\n3 0 1 2\n";
    test_write_bytes(test_path("uv.ply"), ply, strlen(ply));
    pbdr_scene *sc = LOAD_OK(ctx, "<shape type='cube'/>\n"
                                  "<shape type='rectangle'><boolean name='face_normals' value='true'/>"
                                  "<transform name='to_world'><translate z='-5'/></transform></shape>\n"
                                  "<shape type='cube'><boolean name='face_normals' value='true'/>"
                                  "<transform name='to_world'><translate x='10'/></transform></shape>\n"
                                  "<shape type='ply'><string name='filename' value='uv.ply'/></shape>\n"
                                  "<shape type='ply'><string name='filename' value='uv.ply'/>"
                                  "<boolean name='flip_tex_coords' value='true'/></shape>\n");
    surface_hit h;
    CHECK(scene_intersect(sc, v3(0.5f, -0.5f, 5), v3(0, 0, -1), 0, 100, &h));
    CHECK_NEAR(h.uv.x, 0.25, 1e-5);
    CHECK_NEAR(h.uv.y, 0.75, 1e-5);
    CHECK_V3(h.sh.n, 0, 0, 1, 1e-6);
    CHECK(scene_intersect(sc, v3(-5, 0.5f, -0.5f), v3(1, 0, 0), 0, 100, &h));
    CHECK_NEAR(h.uv.x, 0.75, 1e-5);
    CHECK_NEAR(h.uv.y, 0.25, 1e-5);
    CHECK_V3(h.sh.n, -1, 0, 0, 1e-6);
    CHECK(scene_intersect(sc, v3(0.5f, -5, -0.5f), v3(0, 1, 0), 0, 100, &h));
    CHECK_NEAR(h.uv.x, 0.25, 1e-5);
    CHECK_NEAR(h.uv.y, 0.75, 1e-5);
    CHECK(sc->shapes[0].normals && !sc->shapes[1].normals && !sc->shapes[2].normals);
    CHECK(sc->shapes[3].uvs && sc->shapes[4].uvs);
    if (sc->shapes[3].uvs && sc->shapes[4].uvs) {
        CHECK(sc->shapes[3].uvs[0] == 0.25f && sc->shapes[3].uvs[1] == 0.125f);
        CHECK(sc->shapes[4].uvs[0] == 0.25f && sc->shapes[4].uvs[1] == 0.875f);
    }
    EXPECT_ERROR(ctx, "<shape type='sphere'><boolean name='face_normals' value='true'/></shape>", "'face_normals'");
    EXPECT_ERROR(ctx, "<shape type='disk'><float name='radius' value='2'/></shape>", "'radius'");
    pbdr_scene_release(sc);
    pbdr_context_release(ctx);
}

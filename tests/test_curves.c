/* Mitsuba's curve shapes, linearcurve and bsplinecurve (transport/curve.h):
 * ray hits against the analytic capsule, round cone and tube they trace,
 * their uv and frames, seen from outside only, radii not scaled by
 * to_world, instancing, the loader's errors (FILE:LINE of the curve file),
 * the control_points parameter (written, never differentiated), and a
 * mitsuba-data scene with curves against Mitsuba's reference image. */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "core/image.h"
#include "core/xml.h"
#include "pbdr.h"
#include "shape_util.h"
#include "test.h"
#include "transport/scene.h"

static void put(const char *name, const char *text) { test_write_bytes(test_path(name), text, strlen(text)); }

#define CHECK_V3(v, ex, ey, ez, tol)                                                                  \
    do {                                                                                              \
        vec3 v_ = (v);                                                                                \
        CHECK_NEAR(v_.x, ex, tol);                                                                    \
        CHECK_NEAR(v_.y, ey, tol);                                                                    \
        CHECK_NEAR(v_.z, ez, tol);                                                                    \
    } while (0)

/* The nearest t > 0 where o + t d (d unit) meets the sphere (c, r), or -1. */
static double sphere_t(vec3 o, vec3 d, vec3 c, double r)
{
    double oc[3] = {o.x - c.x, o.y - c.y, o.z - c.z};
    double b = oc[0] * d.x + oc[1] * d.y + oc[2] * d.z, cc = oc[0] * oc[0] + oc[1] * oc[1] + oc[2] * oc[2] - r * r;
    double disc = b * b - cc;
    return disc < 0 ? -1.0 : -b - sqrt(disc);
}

/* A capsule (three collinear points of radius 0.25 along x) and a round cone
 * (radius 0.2 at x = -1 to 0.4 at x = 1, at z = 5), and the same file under
 * to_world = translate(0, 0, 10) scale(2): positions double, radii do not. */
TEST(shape_linearcurve_hits_capsules_and_cones)
{
    pbdr_context *ctx = test_context(1);
    put("lin.txt", "-1 0 0 0.25\n 0 0 0 0.25\n\t1 0 0 0.25\r\n\n\n-1 0 5 0.2\n1 0 5 0.4\n");
    pbdr_scene *sc = LOAD_OK(ctx, "<shape type='linearcurve' id='c'><string name='filename' value='lin.txt'/></shape>\n"
                                  "<shape type='linearcurve' id='big'><string name='filename' value='lin.txt'/>"
                                  "<transform name='to_world'><scale value='2'/><translate z='10'/></transform>"
                                  "</shape>\n");
    const shape *s = &sc->shapes[0];
    CHECK(s->type == SHAPE_LINEAR_CURVE && s->curve_point_count == 5 && s->curve_segment_count == 3);
    CHECK(s->curve_segments[0] == 0 && s->curve_segments[1] == 1 && s->curve_segments[2] == 3);
    surface_hit h;
    /* the tube's side, from +y at x = 0.3: segment 1 at v = 0.3 (uv.y over the shape's 3 segments);
     * the angle starts on v_rad = z x axis = +y, turns towards +z */
    CHECK(scene_intersect(sc, v3(0.3f, 5, 0), v3(0, -1, 0), 0, 100, &h));
    CHECK_NEAR(h.t, 4.75, 1e-5);
    CHECK(h.shape == s && h.prim == 1);
    CHECK_V3(h.ng, 0, 1, 0, 1e-5);
    CHECK_V3(h.sh.n, 0, 1, 0, 1e-5);
    CHECK_NEAR(h.uv.x, 0.0, 1e-5);
    CHECK_NEAR(h.uv.y, 1.3 / 3.0, 1e-5);
    CHECK_V3(h.sh.s, 0, 0, 1, 1e-5); /* dp/du = 2 pi axis x (p - c) */
    CHECK_NEAR(vlen(h.dp_du), 2 * M_PI * 0.25, 1e-4);
    CHECK_V3(h.dp_dv, 3, 0, 0, 1e-4); /* segments * (p1 - p0) at a constant radius */
    /* from +z and from -y: a quarter and half a turn */
    CHECK(scene_intersect(sc, v3(-0.6f, 0, 3), v3(0, 0, -1), 0, 100, &h));
    CHECK_NEAR(h.t, 2.75, 1e-5);
    CHECK_NEAR(h.uv.x, 0.25, 1e-5);
    CHECK_NEAR(h.uv.y, 0.4 / 3.0, 1e-5);
    CHECK(scene_intersect(sc, v3(0.5f, -3, 0), v3(0, 1, 0), 0, 100, &h));
    CHECK_V3(h.ng, 0, -1, 0, 1e-5);
    CHECK_NEAR(h.uv.x, 0.5, 1e-5);
    /* the spherical caps at both ends (rays not along the axis: Embree's
     * round-cone test misses rays exactly parallel to it) */
    vec3 o = v3(3, 0.1f, 0.05f), d = vnormalize(v3(-1, 0.01f, 0.003f));
    double want = sphere_t(o, d, v3(1, 0, 0), 0.25);
    CHECK(want > 0 && scene_intersect(sc, o, d, 0, 100, &h));
    CHECK_NEAR(h.t, want, 1e-4);
    CHECK_V3(h.ng, (h.p.x - 1) / 0.25, h.p.y / 0.25, h.p.z / 0.25, 1e-3);
    CHECK_NEAR(h.uv.y, 2.0 / 3.0, 1e-5); /* the end of segment 1 of 3 */
    o = v3(-3, -0.1f, 0.05f), d = vnormalize(v3(1, 0.01f, -0.02f));
    want = sphere_t(o, d, v3(-1, 0, 0), 0.25);
    CHECK(want > 0 && scene_intersect(sc, o, d, 0, 100, &h));
    CHECK_NEAR(h.t, want, 1e-4);
    CHECK_NEAR(h.uv.y, 0.0, 1e-5);
    /* seen from outside only: from inside, the wall is passed over, both for hits and shadow rays */
    CHECK(!scene_intersect(sc, v3(0.3f, 0, 0), v3(0, 1, 0), 0, 100, &h));
    CHECK(!scene_occluded(sc, v3(0.3f, 0, 0), vnormalize(v3(0.2f, 1, 0.1f)), 0, 100));
    CHECK(scene_occluded(sc, v3(0.3f, 5, 0), v3(0, -1, 0), 0, 100));
    /* the cone touching the spheres (x = -1, 0.2) and (1, 0.4): k = (r1 - r0) / L = 0.1, its surface at
     * y(x) = (r0 + k (x + 1)) / sqrt(1 - k^2), its normal (-k, sqrt(1 - k^2), 0) */
    double k = 0.1;
    for (int i = 0; i < 3; i++) {
        float x = -0.5f + 0.5f * (float)i;
        CHECK(scene_intersect(sc, v3(x, 5, 5), v3(0, -1, 0), 0, 100, &h));
        CHECK(h.prim == 2);
        CHECK_NEAR(h.t, 5 - (0.2 + k * (x + 1)) / sqrt(1 - k * k), 1e-5);
        CHECK_V3(h.ng, -k, sqrt(1 - k * k), 0, 1e-4);
    }
    /* to_world moves the points, not the radii */
    const shape *big = &sc->shapes[1];
    CHECK_NEAR(big->curve_points[4 * 2], 2.0, 1e-6);
    CHECK_NEAR(big->curve_points[4 * 2 + 3], 0.25, 1e-7);
    CHECK(scene_intersect(sc, v3(1.6f, 5, 10), v3(0, -1, 0), 0, 100, &h));
    CHECK(h.shape == big);
    CHECK_NEAR(h.t, 4.75, 1e-5);
    CHECK(scene_intersect(sc, v3(2.2f, 5, 10), v3(0, -1, 0), 0, 100, &h)); /* the end cap, at x = 2 */
    CHECK_NEAR(h.t, 5 - sqrt(0.25 * 0.25 - 0.2 * 0.2), 1e-4);
    CHECK(!scene_intersect(sc, v3(2.3f, 5, 10), v3(0, -1, 0), 0, 100, &h));
    pbdr_scene_release(sc);
    pbdr_context_release(ctx);
}

/* Uniform B-splines through evenly spaced collinear points are straight
 * tubes between c(0) = (p0 + 4 p1 + p2) / 6 and the last segment's c(1),
 * open at both ends, with v linear along them; a linearly growing radius
 * gives the cone of the swept spheres. */
TEST(shape_bsplinecurve_hits_open_tubes)
{
    pbdr_context *ctx = test_context(1);
    put("bs.txt", "-1.5 0 0 0.3\n-0.5 0 0 0.3\n0.5 0 0 0.3\n1.5 0 0 0.3\n2.5 0 0 0.3\n   \n"
                  "-1.5 0 5 0.2\n-0.5 0 5 0.3\n0.5 0 5 0.4\n1.5 0 5 0.5\n");
    pbdr_scene *sc = LOAD_OK(ctx, "<shape type='bsplinecurve' id='c'><string name='filename' value='bs.txt'/>"
                                  "</shape>\n");
    const shape *s = &sc->shapes[0];
    CHECK(s->type == SHAPE_BSPLINE_CURVE && s->curve_point_count == 9 && s->curve_segment_count == 3);
    CHECK(s->curve_segments[0] == 0 && s->curve_segments[1] == 1 && s->curve_segments[2] == 5);
    surface_hit h;
    static const float xs[4] = {-0.3f, 0.2f, 0.9f, 1.4f};
    for (int i = 0; i < 4; i++) {
        CHECK(scene_intersect(sc, v3(xs[i], 5, 0), v3(0, -1, 0), 0, 100, &h));
        CHECK_NEAR(h.t, 4.7, 1e-4);
        CHECK_V3(h.ng, 0, 1, 0, 1e-4);
        CHECK_NEAR(h.uv.x, 0.0, 1e-4);
        CHECK_NEAR(h.uv.y, (xs[i] + 0.5) / 3.0, 1e-4);
        CHECK_V3(h.sh.s, 0, 0, 1, 1e-4);
        CHECK_NEAR(vlen(h.dp_du), 2 * M_PI * 0.3, 1e-3);
        CHECK_V3(h.dp_dv, 3, 0, 0, 1e-3);
    }
    CHECK(scene_intersect(sc, v3(0.1f, 0, -4), v3(0, 0, 1), 0, 100, &h));
    CHECK_NEAR(h.t, 3.7, 1e-4);
    CHECK_NEAR(h.uv.x, 0.75, 1e-4);
    CHECK_V3(h.sh.s, 0, 1, 0, 1e-4);
    /* open ends: nothing beyond c(0) = -0.5 and c(1) = 1.5, no cap along the axis, and the inside is not seen */
    CHECK(!scene_intersect(sc, v3(-0.8f, 5, 0), v3(0, -1, 0), 0, 100, &h));
    CHECK(!scene_intersect(sc, v3(1.8f, 5, 0), v3(0, -1, 0), 0, 100, &h));
    CHECK(!scene_intersect(sc, v3(5, 0.02f, 0.01f), vnormalize(v3(-1, 0.001f, 0.002f)), 0, 100, &h));
    CHECK(!scene_intersect(sc, v3(0.3f, 0, 0), v3(0, 1, 0), 0, 100, &h));
    /* the growing tube: Embree's round B-spline is the circle of radius r(v) across the curve (not the envelope
     * of spheres), here the surface y = r(x) = 0.35 + k x with k = 0.1, whose normal (-k, 1, 0) / sqrt(1 + k^2)
     * Mitsuba's (|c'|^2 - (p - c) . c'') (p - c) - r r' c' gives */
    double k = 0.1;
    for (int i = 0; i < 3; i++) {
        float x = -0.25f + 0.25f * (float)i;
        CHECK(scene_intersect(sc, v3(x, 5, 5), v3(0, -1, 0), 0, 100, &h));
        CHECK(h.prim == 2);
        CHECK_NEAR(h.t, 5 - (0.35 + k * x), 1e-4);
        CHECK_V3(h.ng, -k / sqrt(1 + k * k), 1 / sqrt(1 + k * k), 0, 1e-4);
    }
    pbdr_scene_release(sc);
    pbdr_context_release(ctx);
}

/* On bent curves of varying radius, the normal, dp/du and dp/dv at a hit
 * agree with the surface Embree traces, seen through neighbouring hits:
 * rays offset by +-eps along two directions across the ray give points
 * whose differences span the tangent plane (normal = their cross product)
 * and whose uv differences map onto them through dp/du, dp/dv. */
TEST(shape_curve_frames_match_neighbouring_hits)
{
    pbdr_context *ctx = test_context(1);
    static const float cp[5][4] = {
        {-1.5f, 0, 0, 0.2f}, {-0.5f, 0.1f, 0.6f, 0.3f}, {0.5f, -0.2f, 0.2f, 0.25f}, {1.5f, 0.3f, 0.9f, 0.4f}, {2.5f, 0, 0, 0.2f}};
    put("bent.txt", "-1.5 0 0 0.2\n-0.5 0.1 0.6 0.3\n0.5 -0.2 0.2 0.25\n1.5 0.3 0.9 0.4\n2.5 0 0 0.2\n");
    static const char *const types[2] = {"linearcurve", "bsplinecurve"};
    /* aimed at the centre line: segment k at parameter v */
    static const struct { int k; float v; } at[3] = {{0, 0.4f}, {1, 0.5f}, {1, 0.8f}};
    for (int ty = 0; ty < 2; ty++) {
        char body[256];
        snprintf(body, sizeof body, "<shape type='%s'><string name='filename' value='bent.txt'/></shape>\n",
                 types[ty]);
        pbdr_scene *sc = LOAD_OK(ctx, body);
        for (int i = 0; i < 3; i++) {
            float v = at[i].v, w[4] = {1 - v, v, 0, 0};
            const float(*q)[4] = cp + at[i].k;
            if (ty == 1) {
                w[0] = (1 - v) * (1 - v) * (1 - v) / 6, w[1] = (3 * v * v * v - 6 * v * v + 4) / 6;
                w[2] = (-3 * v * v * v + 3 * v * v + 3 * v + 1) / 6, w[3] = v * v * v / 6;
            }
            vec3 c = v3s(0.f);
            for (int j = 0; j < 4; j++)
                c = vmadd(c, v3(q[j][0], q[j][1], q[j][2]), w[j]);
            vec3 d = vnormalize(v3(0.1f, -0.2f, -1)), o = vmadd(c, d, -4.f), ex = v3(1, 0, 0),
                 ey = vnormalize(vcross(d, ex));
            /* off the centre, so the hit is not where the tube faces the ray squarely */
            o = vmadd(o, ey, 0.07f);
            surface_hit h, hx[2], hy[2];
            CHECK(scene_intersect(sc, o, d, 0, 100, &h));
            if (h.shape != &sc->shapes[0])
                continue;
            const float eps = 1e-3f;
            int ok = 1;
            for (int s = 0; s < 2; s++) {
                float sg = s ? eps : -eps;
                ok &= scene_intersect(sc, vmadd(o, ex, sg), d, 0, 100, &hx[s]) && hx[s].prim == h.prim;
                ok &= scene_intersect(sc, vmadd(o, ey, sg), d, 0, 100, &hy[s]) && hy[s].prim == h.prim;
            }
            CHECK_MSG(ok, "%s x %g: a neighbouring ray left the segment", types[ty], at[i].k + at[i].v);
            if (!ok)
                continue;
            vec3 tx = vsub(hx[1].p, hx[0].p), tyv = vsub(hy[1].p, hy[0].p);
            vec3 n = vnormalize(vcross(tx, tyv));
            if (vdot(n, h.ng) < 0.f)
                n = vneg(n);
            CHECK_MSG(vdot(n, h.ng) > 0.9995f, "%s x %g: normal (%g %g %g), neighbours say (%g %g %g)", types[ty],
                      at[i].k + at[i].v, h.ng.x, h.ng.y, h.ng.z, n.x, n.y, n.z);
            /* p differences against dp/du du + dp/dv dv (u taken across its wrap) */
            const surface_hit *pair[2][2] = {{&hx[0], &hx[1]}, {&hy[0], &hy[1]}};
            for (int a = 0; a < 2; a++) {
                float du = pair[a][1]->uv.x - pair[a][0]->uv.x, dv = pair[a][1]->uv.y - pair[a][0]->uv.y;
                du -= roundf(du);
                vec3 dp = vsub(pair[a][1]->p, pair[a][0]->p);
                vec3 pred = vadd(vscale(h.dp_du, du), vscale(h.dp_dv, dv));
                CHECK_MSG(vlen(vsub(dp, pred)) < 0.02f * vlen(dp), "%s x %g: dp (%g %g %g), dp/du du + dp/dv dv "
                          "(%g %g %g)", types[ty], at[i].k + at[i].v, dp.x, dp.y, dp.z, pred.x, pred.y, pred.z);
            }
        }
        pbdr_scene_release(sc);
    }
    pbdr_context_release(ctx);
}

/* A curve in a shapegroup, instanced with a translation, is hit where a
 * translated copy would be. */
TEST(shape_curves_instanced)
{
    pbdr_context *ctx = test_context(1);
    put("bs.txt", "-1.5 0 0 0.3\n-0.5 0 0 0.3\n0.5 0 0.5 0.3\n1.5 0 0 0.3\n");
    pbdr_scene *sc = LOAD_OK(ctx, "<shape type='shapegroup' id='g'><shape type='bsplinecurve'>"
                                  "<string name='filename' value='bs.txt'/></shape></shape>\n"
                                  "<shape type='instance'><ref id='g'/><transform name='to_world'>"
                                  "<translate x='0' y='3' z='0'/></transform></shape>\n"
                                  "<shape type='bsplinecurve' id='copy'><string name='filename' value='bs.txt'/>"
                                  "<transform name='to_world'><translate x='10' y='3'/></transform></shape>\n");
    surface_hit a, b;
    CHECK(scene_intersect(sc, v3(0.1f, 8, 0.2f), v3(0, -1, 0), 0, 100, &a));
    CHECK(scene_intersect(sc, v3(10.1f, 8, 0.2f), v3(0, -1, 0), 0, 100, &b));
    CHECK(a.instance != NULL && b.instance == NULL);
    CHECK_NEAR(a.t, b.t, 1e-5);
    CHECK_V3(a.ng, b.ng.x, b.ng.y, b.ng.z, 1e-5);
    CHECK_V3(a.sh.s, b.sh.s.x, b.sh.s.y, b.sh.s.z, 1e-4);
    CHECK_NEAR(a.uv.x, b.uv.x, 1e-5);
    CHECK_NEAR(a.uv.y, b.uv.y, 1e-5);
    CHECK(a.t > 4.5 && a.t < 5);
    pbdr_scene_release(sc);
    pbdr_context_release(ctx);
}

TEST(shape_curve_errors_name_file_and_line)
{
    pbdr_context *ctx = test_context(1);
    char want[1024];
    put("ok.txt", "0 0 0 0.1\n1 0 0 0.1\n");
    EXPECT_ERROR(ctx, "<shape type='linearcurve'/>\n", "<string>:3: shape 'linearcurve': the parameter 'filename' is");
    EXPECT_ERROR(ctx, "<shape type='bsplinecurve'><string name='filename' value='none.txt'/></shape>\n",
                 "<string>:3: shape 'bsplinecurve': ");
    EXPECT_ERROR(ctx, "<shape type='bsplinecurve'><string name='filename' value='none.txt'/></shape>\n",
                 "none.txt: cannot open file");
    static const struct { const char *text, *type, *fragment; } bad[] = {
        {"0 0 0 0.1\n1 0 0\n", "linearcurve", "bad.txt:2: expected a control point 'x y z radius' (no radius)"},
        {"0 0 0 0.1\n0 1 0 0.1\n\n1 x 0 0.1\n", "linearcurve", "bad.txt:4: expected a control point 'x y z radius' (fewer than"},
        {"0 0 0 0.1\n1 0 0 0.1 7\n", "linearcurve", "bad.txt:2: text after the control point 'x y z radius': '7'"},
        {"0 0 0 0.1\n1 nan 0 0.1\n", "linearcurve", "bad.txt:2: non-finite control point position"},
        {"0 0 0 0.1\n1 0 0 1e40\n", "linearcurve", "bad.txt:2: non-finite radius"},
        {"0 0 0 0.1\n1 0 0 -0.1\n", "linearcurve", "bad.txt:2: negative radius -0.1"},
        {"0 0 0 0.1\n1 0 0 0.1\n\n\n2 0 0 0.1\n", "linearcurve",
         "bad.txt:5: a curve of 1 control point (this shape needs at least 2 per curve)"},
        {"0 0 0 0.1\n1 0 0 0.1\n2 0 0 0.1\n3 0 0 0.1\n\n4 0 0 1\n5 0 0 1\n6 0 0 1\n", "bsplinecurve",
         "bad.txt:6: a curve of 3 control points (this shape needs at least 4 per curve)"},
        {"\n \n\t\r\n", "linearcurve", "bad.txt: no control points (an empty curve file)"},
        {"", "bsplinecurve", "bad.txt: no control points (an empty curve file)"},
    };
    for (size_t i = 0; i < sizeof bad / sizeof bad[0]; i++) {
        put("bad.txt", bad[i].text);
        char body[512];
        snprintf(body, sizeof body, "<shape type='%s'>\n<string name='filename' value='bad.txt'/></shape>\n",
                 bad[i].type);
        snprintf(want, sizeof want, "<string>:3: shape '%s': %s/%s", bad[i].type, test_tmpdir(), bad[i].fragment);
        EXPECT_ERROR(ctx, body, want);
    }
    /* what Mitsuba's curves do not take: flip_normals, being an area emitter */
    EXPECT_ERROR(ctx, "<shape type='linearcurve'><string name='filename' value='ok.txt'/>"
                      "<boolean name='flip_normals' value='true'/></shape>\n",
                 "<string>:3: shape 'linearcurve' has no parameter 'flip_normals'");
    EXPECT_ERROR(ctx, "<shape type='linearcurve'><string name='filename' value='ok.txt'/>\n"
                      "<emitter type='area'><rgb name='radiance' value='1'/></emitter></shape>\n",
                 "<string>:4: a curve cannot be an area emitter (as in Mitsuba)");
    pbdr_context_release(ctx);
}

/* ------------------------------------------------ mitsuba-data's curves */

static float srgb_decode(float c) { return c <= 0.04045f ? c / 12.92f : powf((c + 0.055f) / 1.055f, 2.4f); }
static float srgb_encode(float c)
{
    c = clampf(c, 0.f, 1.f);
    return c <= 0.0031308f ? 12.92f * c : 1.055f * powf(c, 1.f / 2.4f) - 0.055f;
}

/* The mean over a block (bx, by) of an image cut into cols x rows blocks,
 * as an 8-bit image would show it: linear values clamped to [0, 1] (or
 * decoded from sRGB), averaged, encoded again. */
static void block_mean(const image *img, int cols, int rows, int bx, int by, float out[3])
{
    int bw = img->width / cols, bh = img->height / rows;
    double sum[3] = {0, 0, 0};
    for (int y = by * bh; y < (by + 1) * bh; y++)
        for (int x = bx * bw; x < (bx + 1) * bw; x++)
            for (int c = 0; c < 3; c++) {
                float v = img->data[((size_t)y * img->width + x) * img->channels + c];
                sum[c] += img->srgb_encoded ? srgb_decode(v) : clampf(v, 0.f, 1.f);
            }
    for (int c = 0; c < 3; c++)
        out[c] = srgb_encode((float)(sum[c] / (bw * bh)));
}

/* The largest and the mean difference of block means (sRGB, over channels). */
static void compare_blocks(const image *a, const image *b, int cols, int rows, double *max_diff, double *mean_diff)
{
    *max_diff = *mean_diff = 0;
    for (int by = 0; by < rows; by++)
        for (int bx = 0; bx < cols; bx++) {
            float ma[3], mb[3];
            block_mean(a, cols, rows, bx, by, ma);
            block_mean(b, cols, rows, bx, by, mb);
            double d = (fabs(ma[0] - mb[0]) + fabs(ma[1] - mb[1]) + fabs(ma[2] - mb[2])) / 3;
            *max_diff = fmax(*max_diff, d);
            *mean_diff += d / (cols * rows);
        }
}

/* The scene's first sensor's film made w x h (Mitsuba's docs render these
 * scenes at 960 x 720; a quarter of each side keeps the test quick). */
static void set_film_size(xml_document *doc, int w, int h)
{
    for (size_t i = 0; i < doc->root->child_count; i++) {
        xml_node *s = doc->root->children[i].node;
        if (strcmp(s->tag, "sensor") != 0)
            continue;
        for (size_t k = 0; k < s->child_count; k++) {
            xml_node *f = s->children[k].node;
            for (size_t j = 0; strcmp(f->tag, "film") == 0 && j < f->prop_count; j++) {
                if (strcmp(f->props[j].name, "width") == 0)
                    f->props[j].number = w;
                if (strcmp(f->props[j].name, "height") == 0)
                    f->props[j].number = h;
            }
        }
        return;
    }
}

/* The docs scenes of mitsuba-data with a textured linear and B-spline curve
 * (docs/scenes/shape_*curve_parameterization.xml, unchanged but for the
 * film's size) against Mitsuba's renders of them (docs/images/render/NAME.jpg,
 * 8-bit sRGB): block means of 30 x 30 reference pixels agree within noise
 * and JPEG error, and the comparison tells curves of 0.3 times the radii
 * apart. Skipped without a mitsuba-data checkout ($PBDR_MITSUBA_DATA, else
 * /tmp/mdata). */
TEST(shape_curve_mitsuba_data_scenes_match_references)
{
    const char *root = getenv("PBDR_MITSUBA_DATA") ? getenv("PBDR_MITSUBA_DATA") : "/tmp/mdata";
    static const char *const names[2] = {"shape_linearcurve_parameterization", "shape_bsplinecurve_parameterization"};
    char xml_path[1024], ref_path[1024];
    snprintf(ref_path, sizeof ref_path, "%s/docs/images/render/%s.jpg", root, names[0]);
    FILE *probe = fopen(ref_path, "rb");
    if (!probe) {
        test_skip("no mitsuba-data checkout with the docs images");
        return;
    }
    fclose(probe);
    pbdr_context *ctx = test_context(0);
    enum { W = 240, H = 180, COLS = 24, ROWS = 18 };
    for (int s = 0; s < 2; s++) {
        snprintf(xml_path, sizeof xml_path, "%s/docs/scenes/%s.xml", root, names[s]);
        snprintf(ref_path, sizeof ref_path, "%s/docs/images/render/%s.jpg", root, names[s]);
        image ref;
        REQUIRE_OK(ctx, image_read(ctx, ref_path, &ref));
        xml_document doc;
        REQUIRE_OK(ctx, xml_parse_file(ctx, xml_path, NULL, 0, &doc));
        set_film_size(&doc, W, H);
        pbdr_scene *sc = NULL;
        pbdr_status st = scene_build(ctx, &doc, &sc);
        xml_document_free(&doc);
        REQUIRE_OK(ctx, st);
        pbdr_render_options ro;
        pbdr_render_options_init(&ro);
        ro.spp = test_sanitized() ? 2 : 6;
        pbdr_image *img = NULL;
        REQUIRE_OK(ctx, pbdr_render(ctx, sc, &ro, &img, NULL));
        double max_d, mean_d;
        compare_blocks(&ref, image_of(img), COLS, ROWS, &max_d, &mean_d);
        printf("    %s: block means differ by %.4f on average, %.4f at most\n", names[s], mean_d, max_d);
        /* at 6 spp the mean difference is about 0.009 (noise of both, JPEG), the largest 0.03 */
        double max_tol = test_sanitized() ? 0.08 : 0.05;
        CHECK_MSG(mean_d < (test_sanitized() ? 0.02 : 0.012) && max_d < max_tol,
                  "%s: block means differ by %.4f on average, %.4f at most", names[s], mean_d, max_d);
        if (s == 0) {
            /* the same with every radius at 0.3 of its size: the comparison can tell */
            const shape *c = NULL;
            for (size_t i = 0; i < sc->shape_count; i++)
                if (shape_is_curve(&sc->shapes[i]))
                    c = &sc->shapes[i];
            char key[256];
            snprintf(key, sizeof key, "%s.control_points", c ? c->id : "?");
            pbdr_param *p = NULL;
            REQUIRE_OK(ctx, pbdr_scene_find_param(ctx, sc, key, &p));
            for (size_t i = 3; i < pbdr_param_size(p); i += 4)
                pbdr_param_data(p)[i] *= 0.3f;
            REQUIRE_OK(ctx, pbdr_param_changed(ctx, p));
            pbdr_image *thin = NULL;
            ro.spp = 2; /* the difference is far above the noise */
            REQUIRE_OK(ctx, pbdr_render(ctx, sc, &ro, &thin, NULL));
            double thin_max, thin_mean;
            compare_blocks(&ref, image_of(thin), COLS, ROWS, &thin_max, &thin_mean);
            printf("    radii at 0.3: %.4f on average, %.4f at most\n", thin_mean, thin_max);
            CHECK_MSG(thin_max > 2 * max_tol, "radii at 0.3: %.4f at most (full size: %.4f)", thin_max, max_d);
            pbdr_image_release(thin);
        }
        pbdr_image_release(img);
        pbdr_scene_release(sc);
        image_free(&ref);
    }
    pbdr_context_release(ctx);
}

/* `<id>.control_points` (N x 4, as Mitsuba's): gradients are refused with
 * the reason; written points move the curve (the BVH follows); a negative
 * radius written is refused at the next use. */
TEST(shape_curve_control_points_are_written_not_differentiated)
{
    pbdr_context *ctx = test_context(1);
    put("lin.txt", "-1 0 0 0.25\n1 0 0 0.25\n");
    pbdr_scene *sc = LOAD_OK(ctx, "<shape type='linearcurve' id='hair'><string name='filename' value='lin.txt'/>"
                                  "</shape>\n");
    pbdr_param *p = NULL;
    REQUIRE_OK(ctx, pbdr_scene_find_param(ctx, sc, "hair.control_points", &p));
    CHECK(pbdr_param_size(p) == 8);
    pbdr_status st = pbdr_param_enable_grad(ctx, p);
    CHECK_MSG(st == PBDR_ERROR_UNSUPPORTED && strstr(pbdr_last_error(ctx), "'hair.control_points' has no derivative: "
                                                     "pbdr differentiates neither the surface of a curve"),
              "%s", pbdr_last_error(ctx));
    CHECK(pbdr_param_grad(p) == NULL);
    float *data = pbdr_param_data(p);
    data[1] += 2.f, data[5] += 2.f; /* both points up by 2 */
    REQUIRE_OK(ctx, pbdr_param_changed(ctx, p));
    REQUIRE_OK(ctx, scene_prepare(ctx, sc));
    surface_hit h;
    CHECK(scene_intersect(sc, v3(0.3f, 5, 0), v3(0, -1, 0), 0, 100, &h));
    CHECK_NEAR(h.t, 2.75, 1e-5);
    CHECK(sc->bbox_max.y > 2.2f);
    data[3] = -0.5f;
    REQUIRE_OK(ctx, pbdr_param_changed(ctx, p));
    st = scene_prepare(ctx, sc);
    CHECK_MSG(st == PBDR_ERROR_INVALID_ARGUMENT &&
                  strstr(pbdr_last_error(ctx), "'hair.control_points': control point 0 has the negative radius -0.5"),
              "%s", pbdr_last_error(ctx));
    pbdr_scene_release(sc);
    /* a mesh's vertex gradients beside a curve (whose silhouettes no term samples) are refused */
    sc = LOAD_OK(ctx, "<shape type='linearcurve' id='hair'><string name='filename' value='lin.txt'/></shape>\n"
                      "<shape type='rectangle' id='card'/>\n");
    REQUIRE_OK(ctx, pbdr_scene_find_param(ctx, sc, "card.vertex_positions", &p));
    REQUIRE_OK(ctx, pbdr_param_enable_grad(ctx, p));
    pbdr_image *dI = NULL;
    REQUIRE_OK(ctx, pbdr_image_create(ctx, 8, 8, 3, &dI));
    pbdr_adjoint_options o;
    pbdr_adjoint_options_init(&o);
    o.spp = 1;
    st = pbdr_adjoint(ctx, sc, &o, dI, NULL);
    CHECK_MSG(st == PBDR_ERROR_UNSUPPORTED && strstr(pbdr_last_error(ctx), "shape 'hair': vertex-position gradients "
                                                     "in a scene with curves are not supported"),
              "%s", pbdr_last_error(ctx));
    pbdr_image_release(dI);
    pbdr_scene_release(sc);
    pbdr_context_release(ctx);
}

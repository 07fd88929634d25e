/* The moving-geometry interior term (see moving.h for the formulation).
 *
 * Each factor event adds the gradient of log(factor), weighted by what the
 * factor multiplies, into accumulators of the window vertices it depends on
 * (position, shading normal, geometric normal, uv, log area); one backward
 * sweep from the newest vertex to the oldest then turns them into vertex
 * position gradients: an attached vertex scatters them into its triangle's
 * vertices at fixed barycentrics, a sliding vertex first pulls the part that
 * moves it along its ray back into the vertices its ray came from. */
#include "moving.h"

#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "core/params.h"
#include "interface.h"
#include "transport/camera.h"
#include "transport/edges.h"
#include "transport/medium.h"

/* What started the segment being traced. */
enum { SEG_NONE, SEG_CAMERA, SEG_SAMPLE, SEG_MEDIUM };

static moving_vertex *vertex_at(moving_path *mp, int i)
{
    if (i < 0 || i < mp->count - MOVING_WINDOW || i >= mp->count)
        return NULL;
    return &mp->v[i % MOVING_WINDOW];
}

static void touch(moving_vertex *v) { v->touched = 1; }

static vec3 safe_div3(vec3 a, vec3 v)
{
    return v3(v.x != 0.f ? a.x / v.x : 0.f, v.y != 0.f ? a.y / v.y : 0.f, v.z != 0.f ? a.z / v.z : 0.f);
}

static float abs_sum(vec3 a) { return fabsf(a.x) + fabsf(a.y) + fabsf(a.z); }

/* ------------------------------------------------ mesh geometry adjoints */

static vec3 mesh_position(const shape *s, uint32_t i)
{
    const float *p = s->positions + 3 * (size_t)i;
    return v3(p[0], p[1], p[2]);
}

static void face_corners(const shape *s, uint32_t f, uint32_t idx[3], vec3 v[3])
{
    for (int k = 0; k < 3; k++) {
        idx[k] = s->indices[3 * (size_t)f + k];
        v[k] = mesh_position(s, idx[k]);
    }
}

static void add_position_grad(const shape *s, uint32_t i, vec3 g)
{


    float *d = s->grad_positions + 3 * (size_t)i;
    atomic_add_float(d, g.x);
    atomic_add_float(d + 1, g.y);
    atomic_add_float(d + 2, g.z);
}

/* g = d loss / d N for N = (V1 - V0) x (V2 - V0): q . (a x b) moves the
 * differential onto each vertex. */
static void face_cross_backward(const shape *s, uint32_t f, vec3 g)
{
    uint32_t idx[3];
    vec3 v[3];
    face_corners(s, f, idx, v);
    vec3 e1 = vsub(v[1], v[0]), e2 = vsub(v[2], v[0]);
    add_position_grad(s, idx[0], vcross(g, vsub(e2, e1)));
    add_position_grad(s, idx[1], vcross(e2, g));
    add_position_grad(s, idx[2], vcross(g, e1));
}

static vec3 face_cross(const shape *s, uint32_t f)
{
    uint32_t idx[3];
    vec3 v[3];
    face_corners(s, f, idx, v);
    return vcross(vsub(v[1], v[0]), vsub(v[2], v[0]));
}

/* g = d loss / d (the face's unit normal N / |N|). */
static void face_normal_backward(const shape *s, uint32_t f, vec3 g)
{
    vec3 N = face_cross(s, f);
    float len = vlen(N);
    if (!(len > 0.f))
        return;
    vec3 n = vscale(N, 1.f / len);
    face_cross_backward(s, f, vscale(vsub(g, vscale(n, vdot(n, g))), 1.f / len));
}

/* g = d loss / d log(area): d log |N| = N . dN / |N|^2. */
static void face_log_area_backward(const shape *s, uint32_t f, float g)
{
    vec3 N = face_cross(s, f);
    float len2 = vdot(N, N);
    if (len2 > 0.f)
        face_cross_backward(s, f, vscale(N, g / len2));
}

/* d loss / d n of the axes of frame_from_normal(n) (Duff et al. 2017), given
 * d loss / d s (g_s) and / d t (g_t): s = (1 + sg nx^2 a, sg b, -sg nx),
 * t = (b, sg + ny^2 a, -ny), a = -1 / (sg + nz), b = nx ny a, so da / dnz =
 * a^2 and db = ny a dnx + nx a dny + nx ny a^2 dnz. */
static vec3 frame_from_normal_backward(vec3 n, vec3 g_s, vec3 g_t)
{
    float sg = copysignf(1.f, n.z), a = -1.f / (sg + n.z), a2 = a * a;
    float gb = sg * g_s.y + g_t.x; /* what b collects */
    vec3 g;
    g.x = sg * g_s.x * 2.f * n.x * a - sg * g_s.z + gb * n.y * a;
    g.y = g_t.y * 2.f * n.y * a - g_t.z + gb * n.x * a;
    g.z = sg * g_s.x * n.x * n.x * a2 + g_t.y * n.y * n.y * a2 + gb * n.x * n.y * a2;
    return g;
}

/* g_du, g_dv = d loss / d (dp/du, dp/dv) of face f as shape_surface makes
 * them (transport/geometry.c, triangle_dp_duv): with uvs (e1 dv1 - e2 dv0)
 * / det and (e2 du0 - e1 du1) / det, linear in the edges e1 = V1 - V0,
 * e2 = V2 - V0; without uvs (or with degenerate ones) the axes of
 * frame_from_normal of the face's own normal (before any flip). */
static void mesh_tangents_backward(const shape *s, uint32_t f, vec3 g_du, vec3 g_dv)
{
    if (visblack(g_du) && visblack(g_dv))
        return;
    uint32_t idx[3];
    vec3 v[3];
    face_corners(s, f, idx, v);
    if (s->uvs) {
        const float *t0 = s->uvs + 2 * (size_t)idx[0], *t1 = s->uvs + 2 * (size_t)idx[1],
                    *t2 = s->uvs + 2 * (size_t)idx[2];
        float du0 = t1[0] - t0[0], dv0 = t1[1] - t0[1], du1 = t2[0] - t0[0], dv1 = t2[1] - t0[1];
        float det = du0 * dv1 - dv0 * du1;
        if (det != 0.f) {
            float inv = 1.f / det;
            vec3 g1 = vscale(vsub(vscale(g_du, dv1), vscale(g_dv, du1)), inv);
            vec3 g2 = vscale(vsub(vscale(g_dv, du0), vscale(g_du, dv0)), inv);
            add_position_grad(s, idx[1], g1);
            add_position_grad(s, idx[2], g2);
            add_position_grad(s, idx[0], vneg(vadd(g1, g2)));
            return;
        }
    }
    vec3 n = vnormalize(face_cross(s, f));
    if (visfinite(n))
        face_normal_backward(s, f, frame_from_normal_backward(n, g_du, g_dv));
}

/* g = d loss / d (the angle of face f at its corner c): theta = acos(u . w)
 * with u, w the unit edges from the corner, so d theta = -d(u . w) / sin. */
static void corner_angle_backward(const shape *s, uint32_t f, int c, float g)
{
    uint32_t idx[3];
    vec3 v[3];
    face_corners(s, f, idx, v);
    vec3 a = vsub(v[(c + 1) % 3], v[c]), b = vsub(v[(c + 2) % 3], v[c]);
    float la = vlen(a), lb = vlen(b);
    if (!(la > 0.f) || !(lb > 0.f))
        return;
    vec3 u = vscale(a, 1.f / la), w = vscale(b, 1.f / lb);
    float cs = clampf(vdot(u, w), -1.f, 1.f), sn = sqrtf(1.f - cs * cs);
    if (!(sn > 1e-6f))
        return;
    float k = -g / sn;
    vec3 ga = vscale(vsub(w, vscale(u, cs)), k / la), gb = vscale(vsub(u, vscale(w, cs)), k / lb);
    add_position_grad(s, idx[(c + 1) % 3], ga);
    add_position_grad(s, idx[(c + 2) % 3], gb);
    add_position_grad(s, idx[c], vneg(vadd(ga, gb)));
}

static float corner_angle(const shape *s, uint32_t f, int c)
{
    uint32_t idx[3];
    vec3 v[3];
    face_corners(s, f, idx, v);
    vec3 u = vnormalize(vsub(v[(c + 1) % 3], v[c])), w = vnormalize(vsub(v[(c + 2) % 3], v[c]));
    return acosf(clampf(vdot(u, w), -1.f, 1.f));
}

/* g = d loss / d (vertex k's unit normal), as the loader recomputes it after
 * every write of the positions (transport/load_shape.c: the normalised sum
 * of the faces' unit normals weighted by their corner angles): both the
 * faces' normals and the angles move. */
static void vertex_normal_backward(const shape *s, uint32_t k, vec3 g)
{
    const mesh_edges *e = s->edges;
    vec3 S = v3s(0.f);
    for (uint32_t i = e->vertex_face_start[k]; i < e->vertex_face_start[k + 1]; i++) {
        uint32_t f = e->vertex_faces[i];
        const uint32_t *t = s->indices + 3 * (size_t)f;
        int c = t[0] == k ? 0 : t[1] == k ? 1 : 2;
        vec3 fn = vnormalize(face_cross(s, f));
        if (visfinite(fn) && vlen(fn) > 0.f)
            S = vadd(S, vscale(fn, corner_angle(s, f, c)));
    }
    float len = vlen(S);
    if (!(len > 0.f))
        return;
    vec3 N = vscale(S, 1.f / len);
    vec3 gS = vscale(vsub(g, vscale(N, vdot(N, g))), 1.f / len);
    for (uint32_t i = e->vertex_face_start[k]; i < e->vertex_face_start[k + 1]; i++) {
        uint32_t f = e->vertex_faces[i];
        const uint32_t *t = s->indices + 3 * (size_t)f;
        int c = t[0] == k ? 0 : t[1] == k ? 1 : 2;
        vec3 fn = vnormalize(face_cross(s, f));
        if (!visfinite(fn) || !(vlen(fn) > 0.f))
            continue;
        face_normal_backward(s, f, vscale(gS, corner_angle(s, f, c)));
        corner_angle_backward(s, f, c, vdot(fn, gS));
    }
}

/* g = d loss / d (the shading normal of mesh vertex v). Face normals: the
 * triangle's (either side). Interpolated normals n_s = M / |M|, M = sum_j
 * b_j N_j: the vertex normals N_j move with the mesh, and when b moves
 * (*g_beta not NULL) the gradient with respect to (b1, b2) is added there. */
static void mesh_shading_normal_backward(const moving_vertex *v, vec3 g, vec2 *g_beta)
{
    const shape *s = v->hit.shape;
    const uint32_t *t = s->indices + 3 * (size_t)v->hit.prim;
    if (!s->normals) {
        if (s->grad_positions)
            face_normal_backward(s, v->hit.prim, vdot(face_cross(s, v->hit.prim), v->hit.sh.n) < 0.f ? vneg(g) : g);
        return;
    }
    vec3 nk[3], M = v3s(0.f);
    for (int j = 0; j < 3; j++) {
        const float *n = s->normals + 3 * (size_t)t[j];
        nk[j] = v3(n[0], n[1], n[2]);
        M = vmadd(M, nk[j], v->b[j]);
    }
    float len = vlen(M);
    if (!(len > 0.f))
        return;
    vec3 ns = vscale(M, 1.f / len);
    float sign = vdot(ns, v->hit.sh.n) < 0.f ? -1.f : 1.f;
    vec3 gM = vscale(vsub(g, vscale(ns, vdot(ns, g))), sign / len);
    if (g_beta) {
        g_beta->x += vdot(vsub(nk[1], nk[0]), gM);
        g_beta->y += vdot(vsub(nk[2], nk[0]), gM);
    }
    if (s->grad_positions && s->edges)
        for (int j = 0; j < 3; j++)
            vertex_normal_backward(s, t[j], vscale(gM, v->b[j]));
}

static void barycentrics(const shape *s, uint32_t f, vec3 p, float b[3])
{
    uint32_t idx[3];
    vec3 v[3];
    face_corners(s, f, idx, v);
    vec3 e1 = vsub(v[1], v[0]), e2 = vsub(v[2], v[0]), N = vcross(e1, e2), q = vsub(p, v[0]);
    float area2 = vdot(N, N);
    b[1] = area2 > 0.f ? vdot(vcross(q, e2), N) / area2 : 0.f;
    b[2] = area2 > 0.f ? vdot(vcross(e1, q), N) / area2 : 0.f;
    b[0] = 1.f - b[1] - b[2];
}

/* -------------------------------------------------------------- vertices */

static int vertex_finite(const moving_vertex *v)
{
    return visfinite(v->g_p) && visfinite(v->g_ns) && visfinite(v->g_ng) && visfinite(v->g_dpdu) &&
           visfinite(v->g_dpdv) && isfinite(v->g_uv.x) && isfinite(v->g_uv.y) && isfinite(v->g_bary.x) &&
           isfinite(v->g_bary.y) && isfinite(v->g_log_area);
}

/* An attached vertex: everything at fixed barycentrics, so its uv and
 * barycentrics do not move (texture lookups by position move with it) and
 * its accumulators go straight into its triangle. */
static void attached_backward(const moving_vertex *v)
{
    const shape *s = v->hit.shape;
    if (s->type != SHAPE_MESH || !s->grad_positions)
        return;
    const uint32_t *t = s->indices + 3 * (size_t)v->hit.prim;
    for (int j = 0; j < 3; j++)
        add_position_grad(s, t[j], vscale(v->g_p, v->b[j]));
    if (!visblack(v->g_ns))
        mesh_shading_normal_backward(v, v->g_ns, NULL);
    if (!visblack(v->g_ng))
        face_normal_backward(s, v->hit.prim, vdot(face_cross(s, v->hit.prim), v->hit.ng) < 0.f ? vneg(v->g_ng)
                                                                                             : v->g_ng);
    if (v->g_log_area != 0.f)
        face_log_area_backward(s, v->hit.prim, v->g_log_area);
    mesh_tangents_backward(s, v->hit.prim, v->g_dpdu, v->g_dpdv);
}

/* w = normalize(to - from): adds d loss / d w (g) into both positions. */
static void direction_backward(moving_path *mp, moving_vertex *from, moving_vertex *to, vec3 g)
{
    if (visblack(g))
        return;
    if (!from || !to) {
        mp->dropped += mp->lost_moving; /* a vertex that stays put loses nothing */
        return;
    }
    vec3 d = vsub(to->hit.p, from->hit.p);
    float r = vlen(d);
    if (!(r > 0.f))
        return;
    vec3 w = vscale(d, 1.f / r), gv = vscale(vsub(g, vscale(w, vdot(w, g))), 1.f / r);
    to->g_p = vadd(to->g_p, gv);
    from->g_p = vsub(from->g_p, gv);
    touch(to);
    touch(from);
}

/* wi at vertex k, towards the vertex its ray came from (wi = -ray_d, at
 * distance seg_t): adds d loss / d wi (g) into both positions. The earlier
 * vertex may have left the window: its share is lost then (counted when a
 * moving vertex has left). */
static void arrival_backward(moving_path *mp, int k, vec3 g)
{
    moving_vertex *x = vertex_at(mp, k), *prev = vertex_at(mp, k - 1);
    if (x->wi_fixed || visblack(g) || !(x->seg_t > 0.f))
        return;
    vec3 w = vneg(x->ray_d), gv = vscale(vsub(g, vscale(w, vdot(w, g))), 1.f / x->seg_t);
    x->g_p = vsub(x->g_p, gv);
    touch(x);
    if (prev) {
        prev->g_p = vadd(prev->g_p, gv);
        touch(prev);
    } else {
        mp->dropped += mp->lost_moving;
    }
}

/* The direction a Dirac lobe sends wi (world, unit) to about the shading
 * normal n, differentiated: d loss / d d (g_d) into *g_wi and *g_n.
 * Reflection d = 2 (wi . n) n - wi. Refraction d = -eta wi + k n with
 * k = eta c - sign(c) c_t, c = wi . n, c_t = sqrt(1 - eta^2 (1 - c^2))
 * (dk/dc = eta - sign(c) eta^2 c / c_t). A pass: d = -wi. */
static void lobe_backward(moving_lobe lobe, float eta, vec3 wi, vec3 n, vec3 g_d, vec3 *g_wi, vec3 *g_n)
{
    float c = vdot(wi, n), gn = vdot(n, g_d);
    *g_n = v3s(0.f);
    switch (lobe) {
    case LOBE_REFLECT:
        *g_wi = vsub(vscale(n, 2.f * gn), g_d);
        *g_n = vscale(vadd(vscale(g_d, c), vscale(wi, gn)), 2.f);
        return;
    case LOBE_REFRACT: {
        float sg = c >= 0.f ? 1.f : -1.f, ct = safe_sqrtf(1.f - eta * eta * (1.f - c * c));
        if (!(ct > 1e-6f)) {
            *g_wi = v3s(0.f);
            return;
        }
        float k = eta * c - sg * ct, dk = eta - sg * eta * eta * c / ct;
        *g_wi = vadd(vscale(g_d, -eta), vscale(n, gn * dk));
        *g_n = vadd(vscale(g_d, k), vscale(wi, gn * dk));
        return;
    }
    case LOBE_PASS:
        *g_wi = vneg(g_d);
        return;
    default:
        *g_wi = v3s(0.f);
        return;
    }
}

/* Pulls d loss / d (the direction of the ray that left vertex k through its
 * Dirac lobe) back into vertex k (its shading normal) and the two
 * vertices that define wi. */
static void lobe_ray_backward(moving_path *mp, int k, moving_lobe lobe, float eta, vec3 g_d)
{
    moving_vertex *o = vertex_at(mp, k);
    if (lobe == LOBE_CAMERA || lobe == LOBE_FIXED || visblack(g_d))
        return;
    if (lobe == LOBE_UNKNOWN || !o) {
        mp->dropped += lobe == LOBE_UNKNOWN || mp->lost_moving;
        return;
    }
    vec3 g_wi, g_n;
    lobe_backward(lobe, eta, vneg(o->ray_d), o->hit.sh.n, g_d, &g_wi, &g_n);
    o->g_ns = vadd(o->g_ns, g_n);
    touch(o);
    arrival_backward(mp, k, g_wi);
}

/* M^T v for the linear part of m. */
static vec3 linear_transpose(const mat4 *m, vec3 v) { return mat4_normal(m, v); }

/* d loss / d x of a sliding vertex on a sphere, from the gradients of what
 * depends on where on the sphere it lies (transport/geometry.c, sphere_uv):
 * the outward normal n = (x - c) / r, the object-space direction l = A n /
 * |A n| (A: to_object's linear part), uv = (phi / 2 pi, theta / pi) of l,
 * dp/du = M 2 pi (-ly, lx, 0) and dp/dv = M pi (lz lx / rd, lz ly / rd, -rd)
 * (M: to_world's linear part, rd = |l.xy|). */
static vec3 sphere_point_backward(const moving_vertex *v)
{
    const shape *s = v->hit.shape;
    vec3 c = vsub(v->hit.p, s->center);
    float r = vlen(c);
    vec3 n = vscale(c, 1.f / r);
    vec3 gn = vscale(v->g_ns, vdot(n, v->hit.sh.n) < 0.f ? -1.f : 1.f);
    vec3 An = mat4_vector(&s->to_object, n);
    float lenA = vlen(An);
    vec3 l = vscale(An, 1.f / lenA), gl = v3s(0.f);
    float rxy2 = l.x * l.x + l.y * l.y, rd = sqrtf(rxy2);
    if (rxy2 > 1e-12f) {
        gl = vadd(vscale(v3(-l.y, l.x, 0.f), v->g_uv.x / (rxy2 * 2.f * PI_F)),
                  vscale(v3(0.f, 0.f, -1.f), v->g_uv.y / (rd * PI_F)));
        vec3 gq = vscale(linear_transpose(&s->to_world, v->g_dpdu), 2.f * PI_F);
        gl = vadd(gl, v3(gq.y, -gq.x, 0.f));
        vec3 gw = vscale(linear_transpose(&s->to_world, v->g_dpdv), PI_F);
        float r3 = rxy2 * rd;
        gl.x += vdot(gw, v3(l.z * l.y * l.y / r3, -l.z * l.x * l.y / r3, -l.x / rd));
        gl.y += vdot(gw, v3(-l.z * l.x * l.y / r3, l.z * l.x * l.x / r3, -l.y / rd));
        gl.z += vdot(gw, v3(l.x / rd, l.y / rd, 0.f));
    }
    gn = vadd(gn, linear_transpose(&s->to_object, vscale(vsub(gl, vscale(l, vdot(l, gl))), 1.f / lenA)));
    return vscale(vsub(gn, vscale(n, vdot(n, gn))), 1.f / r);
}

/* The same on a disk (its normal is constant): the object-space point lp =
 * to_object x gives uv = (r, phi / 2 pi), dp/du = M (q, 0) and dp/dv =
 * M (q_perp, 0) with q = lp.xy / r, q_perp = (-q.y, q.x). */
static vec3 disk_point_backward(const moving_vertex *v)
{
    const shape *s = v->hit.shape;
    vec3 lp = mat4_point(&s->to_object, v->hit.p);
    float r2 = lp.x * lp.x + lp.y * lp.y, r = sqrtf(r2);
    if (!(r > 1e-6f))
        return v3s(0.f);
    vec3 q = v3(lp.x / r, lp.y / r, 0.f), qp = v3(-q.y, q.x, 0.f);
    vec3 gq = linear_transpose(&s->to_world, v->g_dpdu), gqp = linear_transpose(&s->to_world, v->g_dpdv);
    /* dq = q_perp (q_perp . dlp) / r, d q_perp = -q (q_perp . dlp) / r */
    vec3 gl = vadd(vadd(vscale(q, v->g_uv.x), vscale(qp, v->g_uv.y / (r * 2.f * PI_F))),
                   vscale(qp, (vdot(gq, qp) - vdot(gqp, q)) / r));
    return linear_transpose(&s->to_object, gl);
}

/* A sliding vertex i: x = o + t d on its surface, o the previous vertex,
 * d the ray's direction. With n the surface's (face) normal and m the
 * material point at the vertex's barycentrics, to first order
 *     dx = P (do + t dd) + d (n . dm) / (n . d),  P = I - d n^T / (n . d),
 * and the barycentrics change by E+ (dx - dm), E = [e1 e2], E+ its
 * pseudo-inverse (dx - dm lies in the plane). The shading normal, the uv
 * and mesh-attribute lookups depend on the barycentrics, so their
 * gradients join x's (a volume lookup's is x's already); then o, d and m
 * take P^T g, t P^T g and n (d . g) / (n . d) - E+^T g_beta. The tangents
 * dp/du, dp/dv of a triangle do not depend on where on it x lies: they go
 * to its vertices. */
static void slide_back(moving_path *mp, moving_vertex *v, int origin, int with_mesh)
{
    moving_vertex *o = vertex_at(mp, origin);
    if (!v->hit.shape) {
        /* a medium point held at its distance along the ray: dx = do + t dd */
        vec3 gx = v->g_p, d = v->ray_d;
        if (v->lobe == LOBE_CAMERA || visblack(gx))
            return;
        if (!o) {
            mp->dropped += mp->lost_moving;
            return;
        }
        o->g_p = vadd(o->g_p, gx);
        touch(o);
        lobe_ray_backward(mp, origin, v->lobe, v->eta, vscale(vsub(gx, vscale(d, vdot(d, gx))), v->seg_t));
        return;
    }
    const shape *s = v->hit.shape;
    vec3 d = v->ray_d;
    float t = v->seg_t;
    vec3 gx = v->g_p, n = v->hit.ng, gm = v3s(0.f);
    int along_surface = !visblack(v->g_ns) || !visblack(v->g_dpdu) || !visblack(v->g_dpdv) || v->g_uv.x != 0.f ||
                        v->g_uv.y != 0.f || v->g_bary.x != 0.f || v->g_bary.y != 0.f;
    if (s->type == SHAPE_MESH) {
        uint32_t idx[3];
        vec3 c[3];
        face_corners(s, v->hit.prim, idx, c);
        vec3 e1 = vsub(c[1], c[0]), e2 = vsub(c[2], c[0]);
        vec2 g_beta = v->g_bary;
        if (v->hit.instance) {
            /* an instanced (static) mesh: its edges in the world; its vertex
             * normals would need the instance's normal transform */
            e1 = mat4_vector(&v->hit.instance->to_world, e1);
            e2 = mat4_vector(&v->hit.instance->to_world, e2);
            if (s->normals && !visblack(v->g_ns))
                mp->dropped++;
        } else if (!visblack(v->g_ns)) {
            mesh_shading_normal_backward(v, v->g_ns, &g_beta);
        }
        if (s->uvs) {
            const float *u0 = s->uvs + 2 * (size_t)idx[0], *u1 = s->uvs + 2 * (size_t)idx[1],
                        *u2 = s->uvs + 2 * (size_t)idx[2];
            g_beta.x += v->g_uv.x * (u1[0] - u0[0]) + v->g_uv.y * (u1[1] - u0[1]);
            g_beta.y += v->g_uv.x * (u2[0] - u0[0]) + v->g_uv.y * (u2[1] - u0[1]);
        } else {
            g_beta.x += v->g_uv.x;
            g_beta.y += v->g_uv.y;
        }
        /* E+^T g_beta = E (E^T E)^-1 g_beta */
        float a11 = vdot(e1, e1), a12 = vdot(e1, e2), a22 = vdot(e2, e2), det = a11 * a22 - a12 * a12;
        if (det > 0.f) {
            float c1 = (a22 * g_beta.x - a12 * g_beta.y) / det, c2 = (a11 * g_beta.y - a12 * g_beta.x) / det;
            vec3 q = vadd(vscale(e1, c1), vscale(e2, c2));
            gx = vadd(gx, q);
            gm = vneg(q);
        }
        n = vnormalize(vcross(e1, e2));
    } else if (s->type == SHAPE_SPHERE) {
        gx = vadd(gx, sphere_point_backward(v));
    } else if (s->type == SHAPE_DISK) {
        gx = vadd(gx, disk_point_backward(v));
    } else if (along_surface) {
        mp->dropped++; /* a shape whose normal, uv and tangents along the surface are not differentiated here */
    }
    float nd = vdot(n, d);
    if (!(fabsf(nd) > 1e-7f))
        return; /* the ray grazes the surface */
    float dg = vdot(d, gx);
    vec3 gt = vsub(gx, vscale(n, dg / nd)); /* P^T g */

    if (s->type == SHAPE_MESH && s->grad_positions && with_mesh) {
        gm = vadd(gm, vscale(n, dg / nd));
        const uint32_t *tri = s->indices + 3 * (size_t)v->hit.prim;
        for (int j = 0; j < 3; j++)
            add_position_grad(s, tri[j], vscale(gm, v->b[j]));
        if (!visblack(v->g_ng))
            face_normal_backward(s, v->hit.prim, vdot(face_cross(s, v->hit.prim), v->hit.ng) < 0.f ? vneg(v->g_ng)
                                                                                                 : v->g_ng);
        mesh_tangents_backward(s, v->hit.prim, v->g_dpdu, v->g_dpdv);
    }
    if (v->lobe == LOBE_CAMERA || visblack(gt))
        return;
    if (!o) {
        mp->dropped += mp->lost_moving;
        return;
    }
    o->g_p = vadd(o->g_p, gt);
    touch(o);
    lobe_ray_backward(mp, origin, v->lobe, v->eta, vscale(gt, t));
}

static void sliding_backward(moving_path *mp, int i) { slide_back(mp, vertex_at(mp, i), i - 1, 1); }

static void vertex_clear(moving_vertex *v)
{
    v->g_p = v->g_ns = v->g_ng = v->g_dpdu = v->g_dpdv = v3s(0.f);
    v->g_uv = v->g_bary = (vec2){0.f, 0.f};
    v->g_log_area = 0.f;
    v->touched = 0;
}

/* Turns every accumulated gradient into vertex-position gradients: newest
 * first, since a sliding vertex adds into older ones. */
static void window_backward(moving_path *mp)
{
    for (int i = mp->count - 1; i >= 0 && i >= mp->count - MOVING_WINDOW; i--) {
        moving_vertex *v = vertex_at(mp, i);
        if (!v->touched)
            continue;
        if (!vertex_finite(v)) {
            (*mp->nonfinite)++;
        } else if (v->kind == MOVING_ATTACHED) {
            attached_backward(v);
        } else if (v->kind == MOVING_SLIDING) {
            sliding_backward(mp, i);
        }
        vertex_clear(v);
    }
}

static int shape_moves(const shape *s) { return s->type == SHAPE_MESH && s->grad_positions != NULL; }

static moving_vertex *push_vertex(moving_path *mp, const surface_hit *hit, moving_kind kind)
{
    moving_vertex *v = &mp->v[mp->count % MOVING_WINDOW];
    if (mp->count >= MOVING_WINDOW && v->moves)
        mp->lost_moving = 1;
    memset(v, 0, sizeof *v);
    v->hit = *hit;
    v->kind = kind;
    if (hit->shape && hit->shape->type == SHAPE_MESH)
        barycentrics(hit->shape, hit->prim, hit->p, v->b);
    mp->count++;
    return v;
}

/* --------------------------------------------------------------- factors */

/* The hit's shading frame is surface_shading_frame(ns, dp/du) (transport/
 * geometry.c: s = dp/du made orthogonal to ns and normalised, t = ns x s,
 * as Mitsuba's initialize_sh_frame; frame_from_normal(ns) where dp/du is
 * parallel to ns): d loss / d (its axes s, t, n) into d loss / d ns (*g_ns)
 * and d loss / d dp/du (*g_dpdu). So the frame turns with its normal and
 * spins with dp/du, which a rotation of a mesh about its own normal turns
 * (anisotropic materials see the spin; isotropic ones give g_dpdu = 0). */
static void shading_frame_backward(const surface_hit *h, vec3 g_s, vec3 g_t, vec3 g_n, vec3 *g_ns, vec3 *g_dpdu)
{
    vec3 n = h->sh.n, dpdu = h->dp_du;
    vec3 u = vsub(dpdu, vscale(n, vdot(n, dpdu)));
    float len2 = vdot(u, u);
    if (!(len2 > 0.f)) {
        *g_dpdu = v3s(0.f);
        *g_ns = vadd(g_n, frame_from_normal_backward(n, g_s, g_t));
        return;
    }
    float len = sqrtf(len2);
    vec3 s = vscale(u, 1.f / len);
    g_n = vadd(g_n, vcross(s, g_t)); /* t = n x s */
    g_s = vadd(g_s, vcross(g_t, n));
    vec3 g_u = vscale(vsub(g_s, vscale(s, vdot(s, g_s))), 1.f / len);
    /* u = dp/du - n (n . dp/du) */
    float n_dpdu = vdot(n, dpdu), n_gu = vdot(n, g_u);
    *g_dpdu = vsub(g_u, vscale(n, n_gu));
    *g_ns = vsub(vsub(g_n, vscale(g_u, n_dpdu)), vscale(dpdu, n_gu));
}

/* What a vertex's BSDF derivatives must cover beyond the directions and the
 * frame: a sliding vertex's lookups move over its surface (uv, and
 * barycentrics where the scene has mesh attributes); any vertex's position
 * moves (where the scene has volume textures). */
static unsigned vertex_wants(const moving_path *mp, const moving_vertex *x)
{
    unsigned want = BSDF_GRAD_FRAME | (mp->lookups & BSDF_GRAD_POSITION);
    if (x->kind == MOVING_SLIDING)
        want |= BSDF_GRAD_UV | (mp->lookups & BSDF_GRAD_BARY);
    return want;
}

/* Adds a lookup's gradient into vertex x: an attached vertex keeps its uv
 * and barycentrics, so only a lookup by position sees it move. */
static void lookup_into_vertex(moving_vertex *x, const texture_lookup_grad *at)
{
    x->g_p = vadd(x->g_p, at->p);
    if (x->kind == MOVING_SLIDING) {
        x->g_uv.x += at->uv.x;
        x->g_uv.y += at->uv.y;
        x->g_bary.x += at->bary.x;
        x->g_bary.y += at->bary.y;
    }
    touch(x);
}

/* The value of the BSDF at window vertex k, wi towards vertex k - 1, wo
 * towards `to` (NULL: held fixed in world space, or following wi through a
 * Dirac lobe): the gradient of <adj, value> into the vertices, the shading
 * frame (its normal and dp/du), the tangents and the lookups. */
static void bsdf_factor(moving_path *mp, int k, const bsdf *b, vec3 wi_l, vec3 wo_l, int delta, vec3 adj,
                        moving_vertex *to)
{
    moving_vertex *x = vertex_at(mp, k);
    bsdf_value_grad g;
    bsdf_eval_grad(b, &x->hit, wi_l, wo_l, delta, adj, vertex_wants(mp, x), &g);
    const frame *f = &x->hit.sh;
    vec3 wi = frame_to_world(f, wi_l), wo = frame_to_world(f, wo_l);
    /* wi_l = (s . wi, t . wi, n . wi), the same for wo */
    vec3 g_s = vadd(vadd(vscale(wi, g.wi.x), vscale(wo, g.wo.x)), g.sh_s);
    vec3 g_t = vadd(vadd(vscale(wi, g.wi.y), vscale(wo, g.wo.y)), g.sh_t);
    vec3 g_n = vadd(vadd(vscale(wi, g.wi.z), vscale(wo, g.wo.z)), g.sh_n);
    vec3 g_ns, g_dpdu;
    shading_frame_backward(&x->hit, g_s, g_t, g_n, &g_ns, &g_dpdu);
    x->g_ns = vadd(x->g_ns, g_ns);
    x->g_dpdu = vadd(x->g_dpdu, vadd(g_dpdu, g.dp_du));
    x->g_dpdv = vadd(x->g_dpdv, g.dp_dv);
    lookup_into_vertex(x, &g.at);
    arrival_backward(mp, k, frame_to_world(f, g.wi));
    if (to)
        direction_backward(mp, x, to, frame_to_world(f, g.wo));
}

/* The geometry term |n_y . w| / r^2 between x and y (w = (y - x) / r;
 * without the cosine for a point light), weighted by s. */
static void geometry_factor(moving_vertex *x, moving_vertex *y, vec3 ny, float s, int with_cosine)
{
    vec3 d = vsub(y->hit.p, x->hit.p);
    float r = vlen(d);
    if (!(r > 0.f))
        return;
    vec3 w = vscale(d, 1.f / r), gy = vscale(w, -2.f * s / r);
    float c = vdot(ny, w);
    if (with_cosine && c != 0.f) {
        y->g_ng = vadd(y->g_ng, vscale(w, s / c));
        vec3 gw = vscale(ny, s / c);
        gy = vadd(gy, vscale(vsub(gw, vscale(w, vdot(w, gw))), 1.f / r));
    }
    y->g_p = vadd(y->g_p, gy);
    x->g_p = vsub(x->g_p, gy);
    touch(x);
    touch(y);
}

static int factor_moves(moving_path *mp, int k)
{
    moving_vertex *x = vertex_at(mp, k), *prev = vertex_at(mp, k - 1);
    return (x && x->moves) || (prev && prev->moves);
}

/* ------------------------------------------------ transmittance factors
 *
 * A segment from x to y through media has the factor T = exp(-F),
 * F = sum over its pieces of the integral of sigma_t along the piece, the
 * pieces bounded by x, the medium interfaces (null surfaces) the line
 * crosses and y. With w = (y - x) / r, crossing i at distance t_i from x on
 * a fixed interface of normal n_i:
 *     dF = sigma(y) dr + sum_i J_i dt_i + sum_pieces int grad sigma . (dx + s dw) ds,
 *     dr = w . (dy - dx),  dw = (I - w w^T) (dy - dx) / r,
 *     dt_i = -n_i . (dx + t_i dw) / (n_i . w),
 * J_i the extinction just before crossing i minus just after it; the last
 * sum (a grid medium's field sliding past the moving line; 0 in a
 * homogeneous one) is estimated with one uniform point per piece. A y held
 * as a direction (a light at infinity, an escaped ray) gives dw = 0 and no
 * dr. The interfaces' own motion is the boundary pass's
 * (adjoint/interface.h). Per channel F_c uses sigma_c, so the loss's
 * derivative takes sigma weighted by what the factor multiplies (AR): one
 * scalar per point. */

enum { LINE_CROSSINGS = 16 };

typedef struct line_media {
    int count;
    float t[LINE_CROSSINGS], jump[LINE_CROSSINGS];
    vec3 n[LINE_CROSSINGS];
    float sigma_last;   /* the weighted extinction at y */
    /* the pieces in grid media: [a, b) along the line, in medium m */
    int grids;
    const medium *gm[LINE_CROSSINGS + 1];
    float ga[LINE_CROSSINGS + 1], gb[LINE_CROSSINGS + 1];
    int unsupported;    /* more crossings than kept, or an unbounded grid piece */
} line_media;

static float weighted_sigma(const medium *m, vec3 p, vec3 AR)
{
    return m ? vdot(AR, medium_sigma_t(m, p)) : 0.f;
}

static void line_add_crossing(line_media *lm, float t, vec3 n, float before, float after)
{
    if (lm->count == LINE_CROSSINGS) {
        lm->unsupported = 1;
        return;
    }
    lm->t[lm->count] = t, lm->n[lm->count] = n, lm->jump[lm->count] = before - after;
    lm->count++;
}

static void line_add_piece(line_media *lm, const medium *m, float a, float b)
{
    if (!m || m->type != MEDIUM_HETEROGENEOUS || !(b > a))
        return;
    if (!isfinite(b) || lm->grids > LINE_CROSSINGS) {
        lm->unsupported = 1;
        return;
    }
    lm->gm[lm->grids] = m, lm->ga[lm->grids] = a, lm->gb[lm->grids] = b;
    lm->grids++;
}

/* The pieces of the line from o along w (unit) over dist (INFINITY: to
 * the scene's end), starting in medium m: a shadow ray's. */
static void line_media_forward(const pbdr_scene *sc, const medium *m, vec3 o, vec3 w, float dist, vec3 AR,
                               line_media *lm)
{
    memset(lm, 0, sizeof *lm);
    vec3 q = o;
    float end = isinf(dist) ? INFINITY : dist * (1.f - 1e-4f), start = 0.f;
    for (int pass = 0; pass < 64; pass++) {
        float from = vdot(vsub(q, o), w);
        surface_hit h;
        if (!(end - from > 0.f) || !scene_intersect(sc, q, w, 0.f, end - from, &h))
            break;
        const medium *next = path_medium_after(&h, w, m);
        if (next != m) {
            line_add_crossing(lm, from + h.t, h.ng, weighted_sigma(m, h.p, AR), weighted_sigma(next, h.p, AR));
            line_add_piece(lm, m, start, from + h.t);
            start = from + h.t;
        }
        m = next;
        q = surface_offset(&h, w);
    }
    line_add_piece(lm, m, start, dist);
    lm->sigma_last = isinf(dist) ? 0.f : weighted_sigma(m, vmadd(o, w, dist), AR);
}

/* The pieces of the segment that reached y (at p, a surface hit yh or a
 * medium point) from x along w over r, the medium before y being m_end:
 * found from y back towards x. */
static void line_media_back(const pbdr_scene *sc, const surface_hit *yh, vec3 p, const medium *m_end, vec3 w,
                            float r, vec3 AR, line_media *lm)
{
    memset(lm, 0, sizeof *lm);
    vec3 back = vneg(w), q = yh ? surface_offset(yh, back) : p;
    const medium *m = m_end;
    lm->sigma_last = weighted_sigma(m, p, AR);
    float end = r * (1.f - 1e-4f), piece_end = r;
    for (int pass = 0; pass < 64; pass++) {
        float from = vdot(vsub(p, q), w); /* distance already walked back from y */
        surface_hit h;
        if (!(end - from > 0.f) || !scene_intersect(sc, q, back, 0.f, end - from, &h))
            break;
        const medium *far = path_medium_after(&h, back, m);
        if (far != m) {
            float t = r - (from + h.t);
            line_add_crossing(lm, t, h.ng, weighted_sigma(far, h.p, AR), weighted_sigma(m, h.p, AR));
            line_add_piece(lm, m, t, piece_end);
            piece_end = t;
        }
        m = far;
        q = surface_offset(&h, back);
    }
    line_add_piece(lm, m, 0.f, piece_end);
}

/* Adds the gradient of the weighted log T = -F into x and y (y NULL: a
 * direction held fixed); r the distance to y; AR the weights; aux draws
 * the grid pieces' points. */
static void transmittance_factor(moving_vertex *x, moving_vertex *y, vec3 w, float r, const line_media *lm, vec3 AR,
                                 rng *aux)
{
    vec3 gx = v3s(0.f), gy = v3s(0.f); /* dF/dx, dF/dy */
    if (y) {
        gx = vscale(w, -lm->sigma_last);
        gy = vscale(w, lm->sigma_last);
    }
    for (int i = 0; i < lm->count; i++) {
        vec3 n = lm->n[i];
        float nw = vdot(n, w);
        if (!(fabsf(nw) > 1e-6f))
            continue; /* along the interface: its pieces' lengths change continuously */
        gx = vadd(gx, vscale(n, -lm->jump[i] / nw));
        if (y && r > 0.f) {
            vec3 q = vscale(vsub(n, vscale(w, nw)), lm->jump[i] * lm->t[i] / (r * nw));
            gx = vadd(gx, q);
            gy = vsub(gy, q);
        }
    }
    for (int k = 0; k < lm->grids; k++) {
        const medium *m = lm->gm[k];
        float s = lm->ga[k] + rng_next(aux) * (lm->gb[k] - lm->ga[k]), len = lm->gb[k] - lm->ga[k];
        float d[9];
        if (!grid_eval_gradient(m->sigma_t_grid, vmadd(x->hit.p, w, s), d))
            continue;
        vec3 g;
        if (m->sigma_t_grid->channels == 1)
            g = vscale(v3(d[0], d[1], d[2]), (AR.x + AR.y + AR.z) * m->scale);
        else
            g = vscale(vadd(vadd(vscale(v3(d[0], d[1], d[2]), AR.x), vscale(v3(d[3], d[4], d[5]), AR.y)),
                            vscale(v3(d[6], d[7], d[8]), AR.z)),
                       m->scale);
        g = vscale(g, len);
        gx = vadd(gx, g);
        if (y && r > 0.f) {
            vec3 q = vscale(vsub(g, vscale(w, vdot(w, g))), s / r); /* (s / r) P g */
            gx = vsub(gx, q);
            gy = vadd(gy, q);
        }
    }
    x->g_p = vsub(x->g_p, gx);
    touch(x);
    if (y) {
        y->g_p = vsub(y->g_p, gy);
        touch(y);
    }
}

/* ------------------------------------------------ medium vertices
 *
 * A real collision is held at its distance along the ray that found it
 * (Zhang et al. 2019's differential RTE differentiates the ray integral at
 * fixed t), and the ray from a collision holds its world direction (a
 * phase sample), as does a non-Dirac BSDF sample's ray into a medium: so a
 * collision moves with the vertex its ray left (and turns with a Dirac
 * lobe's direction), and a surface reached from a collision slides along
 * that ray. No factor 1 / r^2 couples a collision to a moving surface (in
 * volume measure it would: its derivative has infinite variance near the
 * surface). The parts of the derivative this adds:
 *  - the phase function's value where the directions it joins turn;
 *  - sigma_s at a moving collision in a grid (sigma_s T is the factor, the
 *    free-flight pdf detached);
 *  - where a segment's ray ends on a surface, or crosses a boundary between
 *    media, and that point moves along the ray (the ray moves, or the
 *    surface does), the in-scattering integral's limit moves with it:
 *        dL / dt_c = T(t_c) (sigma_s- S- - sigma_s+ S+),
 *    S-/+ the radiance a collision just before / after would in-scatter
 *    (independent walks, interface.h). The transmittance's own change is
 *    transmittance_factor's, a moving `null` interface's motion the
 *    boundary pass's. */

static int scatters(const medium *m) { return m && (m->albedo_grid || !visblack(m->albedo)); }

/* The ray of the segment being traced from window vertex k: how it moves
 * (its lobe) and whether anything moves it. */
static moving_lobe segment_lobe(moving_path *mp, int k, float *eta, int *moves)
{
    moving_vertex *x = vertex_at(mp, k);
    *eta = 1.f;
    *moves = 0;
    if (!x)
        return LOBE_CAMERA;
    if (mp->seg == SEG_SAMPLE) {
        *eta = mp->seg_eta;
        *moves = x->moves || (mp->seg_delta && factor_moves(mp, k));
        return mp->seg_delta ? mp->seg_lobe : LOBE_FIXED;
    }
    if (mp->seg == SEG_MEDIUM) {
        *moves = x->moves;
        return LOBE_FIXED;
    }
    return LOBE_CAMERA;
}

/* A point of the segment's ray from vertex k (a surface hit, or with hit
 * NULL a point held at its distance along the ray) taking d loss / d (its
 * position) g: pulled back as the ray moves, with the surface's own motion
 * when with_mesh. */
static void ray_point_backward(moving_path *mp, int k, const surface_hit *hit, vec3 p, vec3 d, vec3 g, int with_mesh)
{
    float eta;
    int moves;
    moving_lobe lobe = segment_lobe(mp, k, &eta, &moves);
    moving_vertex *x = vertex_at(mp, k);
    moving_vertex c;
    memset(&c, 0, sizeof c);
    if (hit) {
        c.hit = *hit;
        if (hit->shape && hit->shape->type == SHAPE_MESH)
            barycentrics(hit->shape, hit->prim, hit->p, c.b);
    }
    c.hit.p = p;
    c.kind = MOVING_SLIDING;
    c.lobe = lobe;
    c.eta = eta;
    c.ray_d = d;
    c.seg_t = x ? vlen(vsub(p, x->hit.p)) : 0.f;
    c.g_p = g;
    if (!vertex_finite(&c)) {
        (*mp->nonfinite)++;
        return;
    }
    slide_back(mp, &c, k, with_mesh);
    window_backward(mp);
}

/* The phase function at medium vertex k for the world direction wo it sent
 * the path along, weighted by s (what it multiplies): Henyey-Greenstein's
 * value depends on c = d_in . wo, d log p / d c = 3 g / (1 + g^2 - 2 g c).
 * d_in turns where the vertex was reached through a Dirac lobe; wo where
 * it points at a vertex (to) rather than along a held direction. */
static void phase_factor(moving_path *mp, int k, vec3 wo, float s, moving_vertex *to)
{
    moving_vertex *x = vertex_at(mp, k);
    if (!x || !x->m || x->m->phase.type == PHASE_ISOTROPIC || s == 0.f)
        return;
    float g = x->m->phase.g, denom = 1.f + g * g - 2.f * g * vdot(x->arrive_d, wo);
    if (!(denom > 0.f))
        return;
    float kk = s * 3.f * g / denom;
    arrival_backward(mp, k, vscale(wo, -kk)); /* wi = -d_in */
    if (to)
        direction_backward(mp, x, to, vscale(x->arrive_d, kk));
}

static vec3 grid_log_gradient(const grid *gr, vec3 p, vec3 value, vec3 AR, float scale)
{
    float d[9];
    if (!gr || !grid_eval_gradient(gr, p, d))
        return v3s(0.f);
    vec3 w = v3(value.x > 0.f ? AR.x / value.x : 0.f, value.y > 0.f ? AR.y / value.y : 0.f,
                value.z > 0.f ? AR.z / value.z : 0.f);
    w = vscale(w, scale);
    if (gr->channels == 1)
        return vscale(v3(d[0], d[1], d[2]), w.x + w.y + w.z);
    return vadd(vadd(vscale(v3(d[0], d[1], d[2]), w.x), vscale(v3(d[3], d[4], d[5]), w.y)),
                vscale(v3(d[6], d[7], d[8]), w.z));
}

/* sigma_s = sigma_t albedo at a moving collision y: d log sigma_s =
 * grad sigma_t / sigma_t + grad albedo / albedo, per channel weighted by AR. */
static void collision_factor(moving_vertex *y, const medium *m, vec3 AR)
{
    vec3 p = y->hit.p;
    vec3 g = vadd(grid_log_gradient(m->sigma_t_grid, p, medium_sigma_t(m, p), AR, m->scale),
                  grid_log_gradient(m->albedo_grid, p, medium_albedo(m, p), AR, 1.f));
    if (visblack(g))
        return;
    y->g_p = vadd(y->g_p, g);
    touch(y);
}

/* The in-scattering integral's limit at hit (the end of the segment's
 * ray, or a crossing into another medium: is_null), with the throughput
 * st->beta that reached it. */
static void in_scatter_limit(moving_path *mp, const surface_hit *hit, const path_state *st, vec3 A, int is_null)
{
    if (!mp->cnt || !hit || mp->seg == SEG_NONE)
        return;
    const medium *before = st->m, *after = is_null ? path_medium_after(hit, st->d, before) : NULL;
    if (before == after || (!scatters(before) && !scatters(after)))
        return;
    int k = mp->count - 1;
    float eta;
    int moves;
    segment_lobe(mp, k, &eta, &moves);
    int end_moves = !is_null && shape_moves(hit->shape) && !hit->instance;
    if (!moves && !end_moves)
        return;
    vec3 Ab = vmul(A, st->beta);
    if (!(abs_sum(Ab) > 0.f))
        return;
    vec3 p = hit->p, dL = v3s(0.f);
    if (scatters(before))
        dL = vmul(vmul(medium_sigma_t(before, p), medium_albedo(before, p)),
                  interface_in_scattered(mp->sc, before, surface_offset(hit, vneg(st->d)), st, mp->aux, mp->cnt));
    if (scatters(after))
        dL = vsub(dL, vmul(vmul(medium_sigma_t(after, p), medium_albedo(after, p)),
                           interface_in_scattered(mp->sc, after, surface_offset(hit, st->d), st, mp->aux, mp->cnt)));
    float s = vdot(Ab, dL);
    if (s == 0.f)
        return;
    if (!isfinite(s)) {
        (*mp->nonfinite)++;
        return;
    }
    /* t_c = d . (c - x) for the point c where the ray meets the surface */
    moving_vertex *x = vertex_at(mp, k);
    x->g_p = vsub(x->g_p, vscale(st->d, s));
    touch(x);
    ray_point_backward(mp, k, hit, p, st->d, vscale(st->d, s), end_moves);
}

/* ------------------------------------------------------------------ API */

pbdr_status moving_check(pbdr_context *ctx, const pbdr_scene *sc, const sensor *s)
{
    /* Nothing is refused here any more: a scattering boundary of a medium
     * (a dielectric) has path vertices on it, and the collisions behind it
     * move with them (medium vertices above); what a path cannot
     * differentiate is counted where it meets it (moving_segment_end). */
    (void)ctx, (void)sc, (void)s;
    return PBDR_OK;
}

void moving_prepare(moving_path *mp, const pbdr_scene *sc)
{
    memset(mp, 0, sizeof *mp);
    mp->sc = sc;
    const char *env = getenv("PBDR_MOVING_LIMIT"); /* 0: leave the in-scattering limit out (tests, bench/) */
    mp->limit_terms = !(env && strcmp(env, "0") == 0);
    mp->lookups = 0;
    for (size_t i = 0; i < sc->texture_count; i++) {
        if (sc->textures[i]->kind == TEXTURE_MESH_ATTRIBUTE)
            mp->lookups |= BSDF_GRAD_BARY;
        if (sc->textures[i]->kind == TEXTURE_VOLUME)
            mp->lookups |= BSDF_GRAD_POSITION;
    }
}

void moving_begin(moving_path *mp, vec3 o, float negligible, uint64_t *nonfinite)
{
    mp->count = 0;
    mp->negligible = negligible;
    mp->nonfinite = nonfinite;
    surface_hit h;
    memset(&h, 0, sizeof h);
    h.p = o;
    push_vertex(mp, &h, MOVING_FIXED);
    mp->seg = SEG_CAMERA;
    mp->seg_medium = 0;
    mp->escaped = 0;
    mp->lost_moving = 0;
    mp->dropped = mp->unsupported = 0;
}

void moving_sampled(moving_path *mp, const bsdf *b, vec3 wi, const bsdf_sample *bs)
{
    mp->seg = SEG_SAMPLE;
    mp->seg_b = b;
    mp->seg_wi = wi;
    mp->seg_wo = bs->wo;
    mp->seg_delta = bs->delta;
    mp->seg_medium = 0;
    mp->seg_lobe = LOBE_UNKNOWN;
    mp->seg_eta = 1.f;
    if (!bs->delta)
        return;
    /* Which Dirac lobe: the next vertex's ray follows it. */
    if (fabsf(bs->eta - 1.f) > 1e-6f && bs->eta > 0.f) {
        mp->seg_lobe = LOBE_REFRACT;
        mp->seg_eta = 1.f / bs->eta;
    } else if (vdot(bs->wo, vneg(wi)) > 1.f - 1e-5f) {
        mp->seg_lobe = LOBE_PASS;
    } else if (vdot(bs->wo, v3(-wi.x, -wi.y, wi.z)) > 1.f - 1e-5f) {
        mp->seg_lobe = LOBE_REFLECT;
    }
}

void moving_segment_end(moving_path *mp, const surface_hit *hit, const path_state *st, vec3 A)
{
    const pbdr_scene *sc = mp->sc;
    int is_null = hit && sc->integrator.type == INTEGRATOR_VOLPATH && hit->shape->bsdf->type == BSDF_NULL;
    if (!mp->track_only && mp->limit_terms)
        in_scatter_limit(mp, hit, st, A, is_null);
    if (is_null)
        return; /* an index-matched boundary: the same ray goes on */
    int seg = mp->seg, k = mp->count - 1;
    mp->seg = SEG_NONE;
    mp->escaped = hit == NULL;
    mp->end_m = st->m;
    moving_vertex *x = vertex_at(mp, k), *y = NULL;
    if (hit) {
        int sliding = seg == SEG_CAMERA || seg == SEG_MEDIUM || (seg == SEG_SAMPLE && mp->seg_delta);
        y = push_vertex(mp, hit, sliding ? MOVING_SLIDING : MOVING_ATTACHED);
        y->moves = shape_moves(hit->shape);
        y->ray_d = st->d;
        y->seg_t = vlen(vsub(hit->p, x->hit.p));
        if (seg == SEG_CAMERA || seg == SEG_MEDIUM) {
            /* the camera ray; a collision's ray, along its held direction */
            y->lobe = seg == SEG_CAMERA ? LOBE_CAMERA : LOBE_FIXED;
            y->wi_fixed = 1;
            y->moves = y->moves || (seg == SEG_MEDIUM && x->moves);
        } else if (sliding) {
            y->lobe = mp->seg_lobe;
            y->eta = mp->seg_eta;
            y->moves = y->moves || factor_moves(mp, k);
        }
    }
    if (mp->track_only)
        return;
    /* Which factor this segment closes, and whether it has a derivative:
     * the camera ray's transmittance to a moving vertex; a BSDF sample's,
     * its transmittance included; a collision's phase function and
     * transmittance. */
    int closes;
    if (seg == SEG_CAMERA)
        closes = y && y->moves && mp->seg_medium;
    else if (seg == SEG_MEDIUM)
        closes = factor_moves(mp, k) || (y && y->moves);
    else if (seg == SEG_SAMPLE)
        closes = factor_moves(mp, k) || (y && y->moves && !mp->seg_delta);
    else
        closes = 0;
    if (!closes)
        return;
    vec3 AR = vmul(A, mp->remaining(mp->user, hit, st));
    if (!(abs_sum(AR) > mp->negligible))
        return;
    float s = AR.x + AR.y + AR.z;
    line_media lm = {0};
    if (mp->seg_medium) {
        if (!y && seg == SEG_SAMPLE && mp->seg_delta) {
            mp->unsupported++; /* a ray a Dirac lobe turned, out through a medium */
            return;
        }
        if (y)
            line_media_back(sc, hit, hit->p, st->m, st->d, y->seg_t, AR, &lm);
        else
            line_media_forward(sc, st->m, st->o, st->d, INFINITY, AR, &lm);
        if (lm.unsupported) {
            mp->unsupported++;
            return;
        }
        transmittance_factor(x, y, st->d, y ? y->seg_t : 0.f, &lm, AR, mp->aux);
    }
    if (seg == SEG_CAMERA || seg == SEG_MEDIUM) {
        if (seg == SEG_MEDIUM)
            phase_factor(mp, k, st->d, s, NULL);
        window_backward(mp);
        return;
    }

    const bsdf *b = mp->seg_b;
    vec3 adj = safe_div3(AR, bsdf_sample_value(b, &x->hit, mp->seg_wi,
                                               &(bsdf_sample){.wo = mp->seg_wo, .delta = mp->seg_delta}));
    if (!mp->seg_delta && y) {
        /* area measure at the attached y: value |ng_y . w| / r^2 J_y */
        bsdf_factor(mp, k, b, mp->seg_wi, mp->seg_wo, 0, adj, y);
        geometry_factor(x, y, y->hit.ng, s, 1);
        y->g_log_area += s;
    } else {
        /* an escaped non-Dirac sample holds its world direction; a Dirac
         * coefficient depends on wi (and the frame) alone */
        bsdf_factor(mp, k, b, mp->seg_wi, mp->seg_wo, mp->seg_delta, adj, NULL);
    }
    window_backward(mp);
}

/* Whether a shadow ray's replay crosses a medium. */
static void note_segment(void *user, const medium *m, vec3 o, vec3 d, float t)
{
    (void)m, (void)o, (void)d, (void)t;
    *(int *)user = 1;
}

static int shadow_crosses_medium(const pbdr_scene *sc, const nee_record *rec)
{
    if (rec->shadow_m)
        return 1;
    if (!(sc->integrator.type == INTEGRATOR_VOLPATH && sc->has_null_surfaces && sc->medium_count))
        return 0;
    int crossed = 0;
    medium_events mev = {.user = &crossed, .transmittance_segment = note_segment};
    shadow_events ev = {.user = &crossed, .media = &mev};
    path_shadow_replay(sc, rec, &ev);
    return crossed;
}

/* The light sample of an area light on a moving mesh, attached to its
 * triangle: the shadow ray was unoccluded, so it reaches the sample (past
 * null surfaces) and tells which triangle it lies on. */
static int find_light_vertex(const pbdr_scene *sc, const nee_record *rec, moving_vertex *y)
{
    vec3 o = rec->shadow_o, d = rec->shadow_d;
    float remaining = rec->shadow_dist * 1.001f + 1e-4f;
    for (int pass = 0; pass < 16; pass++) {
        surface_hit h;
        if (!scene_intersect(sc, o, d, 0.f, remaining, &h))
            return 0;
        if (h.shape == rec->es.emitter->shape) {
            y->hit = h;
            y->kind = MOVING_ATTACHED;
            barycentrics(h.shape, h.prim, h.p, y->b);
            return 1;
        }
        if (h.shape->bsdf->type != BSDF_NULL)
            return 0;
        o = surface_offset(&h, d);
        remaining -= h.t;
    }
    return 0;
}

void moving_nee(moving_path *mp, const nee_record *rec, vec3 A)
{
    const emitter *e = rec->es.emitter;
    int light_moves = e->type == EMITTER_AREA && shape_moves(e->shape);
    vec3 AC = vmul(A, rec->contrib);
    if (!(abs_sum(AC) > 0.f))
        return;
    int k = mp->count - 1;
    moving_vertex *x = vertex_at(mp, k), *y = NULL;
    if (!factor_moves(mp, k) && !light_moves)
        return;
    float s = AC.x + AC.y + AC.z;
    int point_like = e->type == EMITTER_POINT || e->type == EMITTER_SPOT || e->type == EMITTER_PROJECTOR;
    if (e->type == EMITTER_AREA || point_like) {
        y = &mp->light;
        memset(y, 0, sizeof *y);
        y->kind = MOVING_FIXED;
        y->hit.p = point_like ? e->position : vmadd(x->hit.p, rec->es.wo, rec->es.dist);
        if (light_moves && !find_light_vertex(mp->sc, rec, y))
            mp->dropped++;
    }
    /* the shadow ray's transmittance */
    if (shadow_crosses_medium(mp->sc, rec)) {
        line_media lm;
        line_media_forward(mp->sc, rec->shadow_m, rec->shadow_o, rec->shadow_d, rec->shadow_dist, AC, &lm);
        if (lm.unsupported) {
            mp->unsupported++;
            return;
        }
        transmittance_factor(x, y, rec->shadow_d, rec->shadow_dist, &lm, AC, mp->aux);
    }
    if (rec->hit) {
        vec3 adj = safe_div3(AC, bsdf_eval(rec->b, &x->hit, rec->wi, rec->wo));
        bsdf_factor(mp, k, rec->b, rec->wi, rec->wo, 0, adj, y);
    } else {
        phase_factor(mp, k, rec->es.wo, s, y); /* a medium vertex */
    }
    if (point_like) {
        /* the light's weight le factor as a function of x: C = <K, weight>,
         * K = A dC_dLe / factor */
        x->g_p = vadd(x->g_p, emitter_delta_weight_grad(e, x->hit.p, vscale(vmul(A, rec->dC_dLe),
                                                                              1.f / rec->es.factor)));
        touch(x);
    } else if (y) {
        geometry_factor(x, y, rec->es.light_n, s, 1);
        if (y->kind == MOVING_ATTACHED) {
            /* the radiance at the attached light sample: a lookup by position moves with it */
            texture_lookup_grad at;
            memset(&at, 0, sizeof at);
            texture_lookup_backward(e->radiance, &y->hit, vmul(A, rec->dC_dLe), &at);
            lookup_into_vertex(y, &at);
            y->g_log_area += s;
            if (vertex_finite(y))
                attached_backward(y);
            else
                (*mp->nonfinite)++;
        }
    }
    window_backward(mp);
}

/* d <aw, L(d)> / d d of an environment map along d: central differences on
 * the sphere (the map is bilinear in its lat-long uv; steps of 1e-3 rad
 * are a fraction of a texel of maps up to ~1000 texels around). */
static vec3 environment_direction_grad(const emitter *e, vec3 d, vec3 aw)
{
    const float h = 1e-3f;
    frame f = frame_from_normal(d);
    vec3 axes[2] = {f.s, f.t}, g = v3s(0.f);
    for (int k = 0; k < 2; k++) {
        vec3 up = emitter_eval_environment(e, vnormalize(vmadd(d, axes[k], h)));
        vec3 down = emitter_eval_environment(e, vnormalize(vmadd(d, axes[k], -h)));
        g = vmadd(g, axes[k], vdot(aw, vsub(up, down)) / (2.f * h));
    }
    return g;
}

/* The emission a collision's phase-sampled ray meets: its light is the
 * light sample's counterpart (NEE at a collision holds the light's point,
 * area measure), so this part of the segment's factor is differentiated
 * with the emitter's point attached, not sliding along the held direction
 * as the rest of what the ray brings is (moving_segment_end did that for
 * all of it: the emission's share is taken back, then added attached).
 * The boundary terms at collisions leave the emitters' own outlines out
 * to match (adjoint/boundary.c). */
static void emission_from_collision(moving_path *mp, const emitter *e, const surface_hit *hit, vec3 d, vec3 AR)
{
    int k = mp->count - 1;
    moving_vertex *y = vertex_at(mp, k), *x = vertex_at(mp, k - 1);
    float s = AR.x + AR.y + AR.z;
    if (!x || !(abs_sum(AR) > 0.f))
        return;
    line_media lm;
    for (int pass = 0; pass < 2; pass++) {
        vec3 w = pass ? AR : vneg(AR);
        y->kind = pass ? MOVING_ATTACHED : MOVING_SLIDING;
        if (mp->seg_medium) {
            line_media_back(mp->sc, hit, hit->p, mp->end_m, d, y->seg_t, w, &lm);
            if (lm.unsupported) {
                mp->unsupported++;
                y->kind = MOVING_SLIDING;
                return;
            }
            transmittance_factor(x, y, d, y->seg_t, &lm, w, mp->aux);
        }
        if (pass) {
            geometry_factor(x, y, y->hit.ng, s, 1);
            y->g_log_area += s;
            texture_lookup_grad at;
            memset(&at, 0, sizeof at);
            texture_lookup_backward(e->radiance, hit, AR, &at);
            lookup_into_vertex(y, &at);
            if (x->m && x->m->phase.type != PHASE_ISOTROPIC) {
                /* the phase function's wo now points at y */
                float g = x->m->phase.g, denom = 1.f + g * g - 2.f * g * vdot(x->arrive_d, d);
                if (denom > 0.f)
                    direction_backward(mp, x, y, vscale(x->arrive_d, s * 3.f * g / denom));
            }
        }
        window_backward(mp);
    }
    y->kind = MOVING_SLIDING;
}

void moving_emission(moving_path *mp, const emitter *e, const surface_hit *hit, vec3 d, vec3 aw, vec3 le)
{
    int k = mp->count - 1;
    moving_vertex *x = vertex_at(mp, k);
    if (hit && e->type == EMITTER_AREA && x->kind == MOVING_SLIDING && x->lobe == LOBE_FIXED && hit->shape == x->hit.shape &&
        hit->prim == x->hit.prim && vertex_at(mp, k - 1) && vertex_at(mp, k - 1)->m &&
        (x->moves || factor_moves(mp, k - 1))) {
        emission_from_collision(mp, e, hit, d, vmul(aw, le));
        return;
    }
    if (hit) {
        /* The radiance at the vertex's lookup: a sliding vertex's uv,
         * barycentrics and position move, an attached one's position.
         * (An emitting index-matched boundary is no path vertex.) */
        if (x->kind == MOVING_FIXED || !x->moves || e->type != EMITTER_AREA || hit->shape != x->hit.shape ||
            hit->prim != x->hit.prim)
            return;
        texture_lookup_grad at;
        memset(&at, 0, sizeof at);
        texture_lookup_backward(e->radiance, hit, aw, &at);
        if (visblack(at.p) && (x->kind != MOVING_SLIDING || (at.uv.x == 0.f && at.uv.y == 0.f && at.bary.x == 0.f &&
                                                             at.bary.y == 0.f)))
            return;
        lookup_into_vertex(x, &at);
        window_backward(mp);
        return;
    }
    /* The environment along a ray that a Dirac lobe at x turned. */
    if (!mp->escaped || !mp->seg_delta || e->type != EMITTER_ENVMAP || !factor_moves(mp, k))
        return;
    vec3 g_d = environment_direction_grad(e, d, aw);
    lobe_ray_backward(mp, k, mp->seg_lobe, mp->seg_eta, g_d);
    window_backward(mp);
}

void moving_flight(moving_path *mp, const medium *m, vec3 o, vec3 d, float t, int scattered, vec3 A)
{
    mp->seg_medium = 1;
    if (!scattered)
        return;
    int k = mp->count - 1, seg = mp->seg;
    moving_vertex *x = vertex_at(mp, k);
    vec3 p = vmadd(o, d, t);
    float eta;
    int moves;
    moving_lobe lobe = segment_lobe(mp, k, &eta, &moves);
    /* From a collision along a held direction the new one moves as that
     * one does: it takes that one's place (so a run of collisions keeps
     * one window vertex), once its factor is done. */
    int fold = seg == SEG_MEDIUM && x->m;
    moving_vertex folded, *y;
    if (fold) {
        y = &folded;
        memset(y, 0, sizeof *y);
        y->kind = x->kind;
    } else {
        surface_hit h;
        memset(&h, 0, sizeof h);
        h.p = p;
        y = push_vertex(mp, &h, moves ? MOVING_SLIDING : MOVING_FIXED);
        y->lobe = lobe;
        y->eta = eta;
        y->ray_d = d;
        y->wi_fixed = lobe == LOBE_CAMERA || lobe == LOBE_FIXED;
    }
    y->hit.p = p;
    y->m = m;
    y->moves = moves;
    y->arrive_d = d;
    y->seg_t = vlen(vsub(p, x->hit.p));
    if (!mp->track_only && seg != SEG_CAMERA && (moves || factor_moves(mp, k))) {
        vec3 AR = vmul(A, mp->remaining_scatter(mp->user, m, p));
        if (abs_sum(AR) > mp->negligible) {
            if (seg == SEG_SAMPLE) {
                const bsdf *b = mp->seg_b;
                vec3 adj = safe_div3(AR, bsdf_sample_value(b, &x->hit, mp->seg_wi,
                                                           &(bsdf_sample){.wo = mp->seg_wo, .delta = mp->seg_delta}));
                bsdf_factor(mp, k, b, mp->seg_wi, mp->seg_wo, mp->seg_delta, adj, NULL);
            } else {
                phase_factor(mp, k, d, AR.x + AR.y + AR.z, NULL);
            }
            line_media lm;
            line_media_back(mp->sc, NULL, p, m, d, y->seg_t, AR, &lm);
            if (lm.unsupported)
                mp->unsupported++;
            else
                transmittance_factor(x, y, d, y->seg_t, &lm, AR, mp->aux);
            if (moves)
                collision_factor(y, m, AR);
            if (fold) {
                x->g_p = vadd(x->g_p, y->g_p);
                touch(x);
            }
            window_backward(mp);
        }
    }
    if (fold) {
        x->hit.p = p;
        x->m = m;
        x->arrive_d = d;
        x->wi_fixed = 1;
    }
    mp->seg = SEG_MEDIUM;
    mp->seg_medium = 0;
}

int moving_newest_moves(const moving_path *mp)
{
    const moving_vertex *v = mp->count ? &mp->v[(mp->count - 1) % MOVING_WINDOW] : NULL;
    return v && v->moves && v->kind != MOVING_FIXED;
}

/* The first non-null surface along o + t d (volpath passes null ones). */
static int first_surface(const pbdr_scene *sc, vec3 o, vec3 d, surface_hit *h, path_counters *cnt)
{
    for (int pass = 0; pass < 16; pass++) {
        cnt->rays++;
        if (!scene_intersect(sc, o, d, 0.f, INFINITY, h))
            return 0;
        if (sc->integrator.type != INTEGRATOR_VOLPATH || h->shape->bsdf->type != BSDF_NULL)
            return 1;
        o = surface_offset(h, d);
    }
    return 0;
}

int moving_camera_chain_jumps(const moving_path *mp, const sensor *s, float fx, float fy, path_counters *cnt)
{
    const pbdr_scene *sc = mp->sc;
    int n = mp->count - 1; /* the newest vertex, behind the chain 1 .. n - 1 */
    if (n < 2 || n >= MOVING_WINDOW)
        return 0;
    const float offsets[2][2] = {{0.5f, 0.f}, {0.f, 0.5f}};
    for (int k = 0; k < 2; k++) {
        camera_ray cr = camera_generate_ray(s, fx + offsets[k][0], fy + offsets[k][1]);
        vec3 o = cr.o, d = cr.d;
        int moves = 0, jumps = 0;
        for (int j = 1; j <= n && !jumps; j++) {
            const moving_vertex *v = &mp->v[j % MOVING_WINDOW];
            surface_hit h;
            int found = first_surface(sc, o, d, &h, cnt);
            if (!found || h.shape != v->hit.shape) {
                if (j == 1)
                    break; /* the camera's own first surface: the film's term has its outline */
                jumps = 1;
                moves |= shape_moves(v->hit.shape) || (found && shape_moves(h.shape));
                break;
            }
            moves |= shape_moves(h.shape);
            if (j == n)
                break;
            /* the lobe the chain took there */
            const moving_vertex *next = &mp->v[(j + 1) % MOVING_WINDOW];
            vec3 wi = vneg(d), nrm = h.sh.n;
            float c = vdot(wi, nrm);
            if (next->lobe == LOBE_REFLECT) {
                d = vsub(vscale(nrm, 2.f * c), wi);
            } else if (next->lobe == LOBE_REFRACT) {
                float eta = next->eta, ct2 = 1.f - eta * eta * (1.f - c * c);
                if (!(ct2 > 0.f)) {
                    jumps = 1;
                    break;
                }
                d = vnormalize(vadd(vscale(wi, -eta), vscale(nrm, eta * c - (c >= 0.f ? 1.f : -1.f) * sqrtf(ct2))));
            } else if (next->lobe != LOBE_PASS) {
                return 0; /* a lobe the window does not know: nothing to compare */
            }
            o = surface_offset(&h, d);
        }
        if (jumps && (moves || mp->v[n % MOVING_WINDOW].moves))
            return 1;
    }
    return 0;
}

int moving_segment_moves(moving_path *mp)
{
    float eta;
    int moves;
    segment_lobe(mp, mp->count - 1, &eta, &moves);
    return moves;
}

void moving_newest_grad(moving_path *mp, vec3 g)
{
    moving_vertex *v = vertex_at(mp, mp->count - 1);
    if (!v || v->kind == MOVING_FIXED || visblack(g))
        return;
    v->g_p = vadd(v->g_p, g);
    touch(v);
    window_backward(mp);
}

void moving_far_point_grad(moving_path *mp, const surface_hit *hit, vec3 d, vec3 g)
{
    if (!visblack(g) && mp->count)
        ray_point_backward(mp, mp->count - 1, hit, hit->p, d, g, 1);
}

void moving_ray_point_grad(moving_path *mp, vec3 p, vec3 d, vec3 g)
{
    float eta;
    int moves;
    segment_lobe(mp, mp->count - 1, &eta, &moves);
    if (moves && !visblack(g))
        ray_point_backward(mp, mp->count - 1, NULL, p, d, g, 0);
}

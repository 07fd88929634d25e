/* Edge sampling for the boundary integral of Reynolds transport theorem.
 *
 * Seen from a point o (the camera centre, or a shading point), a mesh edge
 * V0 V1 spans the plane through o with normal m = (V0 - o) x (V1 - o); the
 * edge's image is the zero set of g(d) = m . d over viewing directions d.
 * Where the integrand h jumps across it, moving the edge changes the
 * integral by (course eq. 14-16)
 *     d/dtheta  int h = int_edge (h+ - h-) (dg/dtheta) / |grad g| dl,
 * with h+ on the side g > 0, and
 *     dg/dV0 = (V1 - o) x d,   dg/dV1 = d x (V0 - o).
 * Primary visibility integrates over the film (d linear in the film
 * position, so the edge's image is a straight segment sampled by length);
 * the shadow term integrates the light arriving at a shading point over
 * directions (eq. 20-21: the edge projects to an arc, |grad g| = |m|).
 * Both sides are evaluated with the full path walk from the same random
 * numbers, so h+ - h- includes indirect light and most of the noise cancels.
 * A point-like (point, spot, projector) or directional light casts shadows
 * whose outline has no extent in the directions a shading point integrates
 * over; their term is sampled from the light instead (delta_shadow_task).
 * Which edges can jump: open boundaries, silhouettes as seen from o,
 * creases of meshes shaded with face normals, and edges across which the
 * shading jumps (faces' tangents under a material that sees its tangent
 * frame, face attributes, split vertices' uvs: transport/edges.c). Primary
 * samples are taken only where the camera sees the edge (a hidden edge
 * whose image lies on a visible one would take that one's jump). Primary
 * and delta-light edges come from the meshes whose vertex-position gradient
 * is enabled; a shading point on such a mesh (any, when an area light's
 * mesh moves) also takes every other mesh's edges as occluders (they move
 * relative to it).
 *
 * The interior term these complete (adjoint/moving.h) holds the film
 * position fixed for the camera vertex (so the primary term integrates over
 * the film), and attaches the vertex a shading point's BSDF sample or light
 * sample reaches to its triangle (area measure). Over the light arriving at
 * a shading point, a discontinuity is then a curve on the far surface (the
 * edge's shadow cast from the shading point), moving relative to that
 * surface; the near side, the edge's own faces, is bounded by the edge
 * itself, which moves with its attached points: its part is in the
 * interior term. So the shadow term takes the far side's radiance only: a
 * side whose ray meets one of the edge's own faces counts as 0, and the
 * curve moves as the edge, the shading point (as the interior term moves
 * it) and the far surface (at its barycentrics) move (shadow_vertex). Every
 * surface vertex of a path takes this term (a shadow seen in a mirror, a
 * penumbra lighting a wall indirectly), weighted by the path's throughput
 * up to it, which includes a fogged camera's transmittance. Which edges a
 * shading point draws from: every mesh's where it moves or an area light
 * moves, else the moving meshes' (so a fixed point seeing a fixed edge
 * against a moving far surface that does not emit, light bounced off a
 * moving wall past a fixed occluder, is left out). Inside media the term is
 * taken at every real scattering event too (shadow_edge_sample). The
 * delta lights' hard shadows: at the camera's first surface through the
 * film (delta_shadow_task), at every later non-Dirac surface vertex by a
 * connection to an outline point (shadow_delta_sample), and in a medium
 * where a path segment crosses the shadow volume's boundary
 * (shadow_shaft_sample). The carrier paths also take the transport term
 * of moving medium interfaces (adjoint/interface.h) where their rays cross
 * one and at their light samples. Not yet here: a hard shadow seen only
 * behind a Dirac lobe (in a mirror). */
#include <math.h>
#include <stdatomic.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "boundary.h"
#include "edge_tree.h"
#include "interface.h"
#include "moving.h"
#include "scatter.h"
#include "core/distrib.h"
#include "core/parallel.h"
#include "transport/camera.h"
#include "transport/edges.h"
#include "transport/path.h"

/* Offsets that pick the two sides: a thousandth of a pixel on the film, a
 * small relative angle for directions. */
#define FILM_SIDE_OFFSET 1e-3f
#define DIRECTION_SIDE_OFFSET 2e-5f

typedef struct edge_ref {
    uint32_t shape, edge;
    float x0, y0, x1, y1; /* primary: the edge's image clipped to the sampled film area */
} edge_ref;

typedef struct edge_table {
    edge_ref *items;
    size_t count;
    distrib1d pick;       /* by image length (primary) or world length (shadow) */
    double total;         /* the sum of those lengths */
    size_t *shape_first;  /* shape i's items are [shape_first[i], shape_first[i + 1]) */
    uint8_t *planar;      /* shape i is a planar mesh: its edges cannot shadow its own points */
    edge_tree *tree;      /* shadows: picks by importance seen from the shading point (edge_tree.h), or NULL */
} edge_table;

static void edge_table_free(edge_table *t)
{
    free(t->items);
    free(t->shape_first);
    free(t->planar);
    distrib1d_free(&t->pick);
    edge_tree_free(t->tree);
    memset(t, 0, sizeof *t);
}

/* Whether every vertex of mesh s lies in the plane of its first face (to a
 * millionth of its extent, about the loader's rounding). */
static int mesh_is_planar(const shape *s)
{
    if (!s->face_count)
        return 1;
    const uint32_t *t = s->indices;
    const float *p0 = s->positions + 3 * (size_t)t[0], *p1 = s->positions + 3 * (size_t)t[1],
                *p2 = s->positions + 3 * (size_t)t[2];
    vec3 a = v3(p0[0], p0[1], p0[2]);
    vec3 n = vcross(vsub(v3(p1[0], p1[1], p1[2]), a), vsub(v3(p2[0], p2[1], p2[2]), a));
    float len = vlen(n);
    if (!(len > 0.f))
        return 0;
    n = vscale(n, 1.f / len);
    float extent = 0.f, off = 0.f;
    for (size_t i = 0; i < s->vertex_count; i++) {
        const float *q = s->positions + 3 * i;
        vec3 d = vsub(v3(q[0], q[1], q[2]), a);
        extent = maxf(extent, vlen(d));
        off = maxf(off, fabsf(vdot(d, n)));
    }
    return off <= 1e-6f * extent;
}

static vec3 face_normal_of(const shape *s, size_t f)
{
    const uint32_t *t = s->indices + 3 * f;
    const float *p0 = s->positions + 3 * (size_t)t[0], *p1 = s->positions + 3 * (size_t)t[1],
                *p2 = s->positions + 3 * (size_t)t[2];
    vec3 a = v3(p0[0], p0[1], p0[2]);
    return vcross(vsub(v3(p1[0], p1[1], p1[2]), a), vsub(v3(p2[0], p2[1], p2[2]), a));
}

/* A mesh whose Dirac reflection maps the camera to one virtual camera: a
 * planar smooth conductor or dielectric (its reflection lobe). */
static int planar_mirror(const shape *s)
{
    return s->type == SHAPE_MESH && (s->bsdf->type == BSDF_CONDUCTOR || s->bsdf->type == BSDF_DIELECTRIC) &&
           mesh_is_planar(s);
}

/* Picks an item from u, leaving out shape `skip`'s items (SIZE_MAX: none);
 * *pdf: the pick's probability. Returns SIZE_MAX when nothing is left. */
static size_t edge_table_pick(const edge_table *t, size_t skip, float u, float *u_reuse, float *pdf)
{
    float lo = 0.f, mass = 0.f;
    if (skip != SIZE_MAX && t->shape_first) {
        size_t a = t->shape_first[skip], b = t->shape_first[skip + 1];
        lo = t->pick.cdf[a];
        mass = t->pick.cdf[b] - lo;
    }
    if (!(mass < 1.f - 1e-6f))
        return SIZE_MAX;
    u *= 1.f - mass;
    if (mass > 0.f && u >= lo)
        u = minf(u + mass, 0x1.fffffep-1f);
    size_t k = distrib1d_sample(&t->pick, u, u_reuse);
    if (skip != SIZE_MAX && t->items[k].shape == skip)
        return SIZE_MAX; /* rounding */
    *pdf = t->pick.pmf[k] / (1.f - mass);
    return k;
}

/* Adds ga and gb into the gradients of edge k's two vertices. Where the two
 * faces keep their own copies of the edge's vertices, the copies share the
 * motion: half each. */
static void scatter_edge_vertices(const shape *s, uint32_t k, vec3 ga, vec3 gb, uint64_t *nonfinite)
{
    if (!visfinite(ga) || !visfinite(gb)) {
        (*nonfinite)++;
        return;
    }
    const uint32_t *v = s->edges->vertex + 4 * k;
    int copies = v[0] == v[2] && v[1] == v[3] ? 1 : 2;
    if (copies == 2)
        ga = vscale(ga, 0.5f), gb = vscale(gb, 0.5f);
    for (int c = 0; c < copies; c++) {
        float *g0 = s->grad_positions + 3 * (size_t)v[2 * c], *g1 = s->grad_positions + 3 * (size_t)v[2 * c + 1];
        atomic_add_float(g0, ga.x), atomic_add_float(g0 + 1, ga.y), atomic_add_float(g0 + 2, ga.z);
        atomic_add_float(g1, gb.x), atomic_add_float(g1 + 1, gb.y), atomic_add_float(g1 + 2, gb.z);
    }
}

/* Adds w * dg/dV into the edge's vertex gradients, given o and direction d. */
static void scatter_edge(const shape *s, uint32_t k, vec3 o, vec3 d, float w, uint64_t *nonfinite)
{
    vec3 a, b;
    mesh_edge_points(s, k, &a, &b);
    scatter_edge_vertices(s, k, vscale(vcross(vsub(b, o), d), w), vscale(vcross(d, vsub(a, o)), w), nonfinite);
}

/* Clips the segment p + t (q - p), t in [0, 1], to a rectangle (Liang-Barsky). */
static int clip_segment(float *px, float *py, float *qx, float *qy, float x0, float y0, float x1, float y1)
{
    float dx = *qx - *px, dy = *qy - *py, t0 = 0.f, t1 = 1.f;
    float p[4] = {-dx, dx, -dy, dy}, q[4] = {*px - x0, x1 - *px, *py - y0, y1 - *py};
    for (int i = 0; i < 4; i++) {
        if (p[i] == 0.f) {
            if (q[i] < 0.f)
                return 0;
            continue;
        }
        float r = q[i] / p[i];
        if (p[i] < 0.f)
            t0 = maxf(t0, r);
        else
            t1 = minf(t1, r);
        if (t0 > t1)
            return 0;
    }
    float ax = *px, ay = *py;
    *px = ax + t0 * dx, *py = ay + t0 * dy;
    *qx = ax + t1 * dx, *qy = ay + t1 * dy;
    return 1;
}

/* A table of the enabled meshes' edges (every mesh's with all_meshes),
 * each weighted by what `weigh` returns for it (0: left out); weigh may
 * fill in the edge_ref. */
typedef float (*edge_weigh_fn)(const shape *sh, size_t k, const void *user, edge_ref *e);

/* Which meshes' edges a table holds: the moving ones (0), every mesh's (1),
 * or the fixed ones (2). */
enum { EDGES_MOVING, EDGES_ALL, EDGES_FIXED };

static int takes_part(const pbdr_scene *sc, const shape *sh, int which)
{
    if (sh->type != SHAPE_MESH || !sh->edges)
        return 0;
    /* volpath passes through a null mesh: what it bounds (a medium) starts
     * and ends continuously across its outline (interface.h) */
    if (sc->integrator.type == INTEGRATOR_VOLPATH && sh->bsdf->type == BSDF_NULL)
        return 0;
    return which == EDGES_ALL || (which == EDGES_MOVING ? sh->grad_positions != NULL : sh->grad_positions == NULL);
}

static pbdr_status edge_table_build(pbdr_context *ctx, const pbdr_scene *sc, edge_weigh_fn weigh, const void *user,
                                    int all_meshes, edge_table *t)
{
    size_t cap = 0;
    for (size_t i = 0; i < sc->shape_count; i++)
        if (takes_part(sc, &sc->shapes[i], all_meshes))
            cap += sc->shapes[i].edges->count;
    t->items = malloc((cap ? cap : 1) * sizeof *t->items);
    t->shape_first = malloc((sc->shape_count + 1) * sizeof *t->shape_first);
    t->planar = calloc(sc->shape_count + 1, 1);
    float *w = malloc((cap ? cap : 1) * sizeof *w);
    if (!t->items || !t->shape_first || !t->planar || !w) {
        free(w);
        return pbdr_fail(ctx, PBDR_ERROR_OUT_OF_MEMORY, "boundary: out of memory for %zu edges", cap);
    }
    for (size_t i = 0; i < sc->shape_count; i++) {
        const shape *sh = &sc->shapes[i];
        t->shape_first[i] = t->count;
        if (!takes_part(sc, sh, all_meshes))
            continue;
        t->planar[i] = (uint8_t)mesh_is_planar(sh);
        for (size_t k = 0; k < sh->edges->count; k++) {
            edge_ref e = {(uint32_t)i, (uint32_t)k, 0, 0, 0, 0};
            float len = weigh(sh, k, user, &e);
            if (!(len > 0.f) || !isfinite(len))
                continue;
            w[t->count] = len;
            t->items[t->count++] = e;
            t->total += len;
        }
    }
    t->shape_first[sc->shape_count] = t->count;
    pbdr_status st = t->count ? distrib1d_build(ctx, &t->pick, w, t->count) : PBDR_OK;
    free(w);
    return st;
}

typedef struct camera_view {
    const sensor *s;
    mat4 to_camera;
    float near;
    float x0, y0, x1, y1; /* the sampled film area */
    const shape *skip;    /* a mirror seen through: its own edges lie in its plane */
} camera_view;

/* Primary visibility: a discontinuity edge seen from the camera, clipped to
 * the near plane and to the sampled film area, weighted by its image length. */
static float weigh_primary(const shape *sh, size_t k, const void *user, edge_ref *e)
{
    const camera_view *cv = user;
    if (sh == cv->skip || !mesh_edge_is_discontinuity(sh, k, cv->s->cam_o))
        return 0.f;
    vec3 a, b;
    mesh_edge_points(sh, k, &a, &b);
    vec3 la = mat4_point(&cv->to_camera, a), lb = mat4_point(&cv->to_camera, b);
    if (la.z < cv->near && lb.z < cv->near)
        return 0.f;
    if (la.z < cv->near || lb.z < cv->near) { /* clip to the near plane */
        float u = (cv->near - la.z) / (lb.z - la.z);
        vec3 c = vadd(la, vscale(vsub(lb, la), u));
        c.z = cv->near;
        if (la.z < cv->near)
            la = c;
        else
            lb = c;
    }
    camera_local_to_film(cv->s, la, &e->x0, &e->y0);
    camera_local_to_film(cv->s, lb, &e->x1, &e->y1);
    if (!clip_segment(&e->x0, &e->y0, &e->x1, &e->y1, cv->x0, cv->y0, cv->x1, cv->y1))
        return 0.f;
    return hypotf(e->x1 - e->x0, e->y1 - e->y0);
}

static pbdr_status primary_table(pbdr_context *ctx, const pbdr_scene *sc, const film_adjoint *fa, edge_table *t)
{
    camera_view cv = {.s = fa->s, .near = maxf(fa->s->near_clip, 1e-6f)};
    if (!mat4_inverse(&fa->s->to_world, &cv.to_camera))
        return pbdr_fail(ctx, PBDR_ERROR_INVALID_ARGUMENT, "sensor '%s': singular to_world", fa->s->id);
    cv.x0 = (float)fa->lay.sample_x0, cv.y0 = (float)fa->lay.sample_y0;
    cv.x1 = cv.x0 + (float)fa->lay.sample_w, cv.y1 = cv.y0 + (float)fa->lay.sample_h;
    return edge_table_build(ctx, sc, weigh_primary, &cv, 0, t);
}

/* Shadows: every edge by world length; shading points choose from it and
 * keep the edges that are discontinuities as seen from them. */
static float weigh_shadow(const shape *sh, size_t k, const void *user, edge_ref *e)
{
    vec3 a, b;
    mesh_edge_points(sh, k, &a, &b);
    (void)user, (void)e;
    return vlen(vsub(b, a));
}

/* Past this many edges shading points pick from a tree (edge_tree.h); the
 * environment's PBDR_EDGE_TREE=0 or 1 turns it off or on at any count (to
 * measure it: bench/boundary.c). */
#define EDGE_TREE_MIN_EDGES 64

static pbdr_status shadow_table(pbdr_context *ctx, const pbdr_scene *sc, int all_meshes, edge_table *t)
{
    pbdr_status st = edge_table_build(ctx, sc, weigh_shadow, NULL, all_meshes, t);
    const char *env = getenv("PBDR_EDGE_TREE");
    int use = env && *env ? atoi(env) != 0 : t->count > EDGE_TREE_MIN_EDGES;
    if (st == PBDR_OK && use && t->count)
        st = edge_tree_build(ctx, sc, t->items, sizeof *t->items, t->count, &t->tree);
    return st;
}

typedef struct boundary_job {
    const pbdr_scene *sc;
    const adjoint_options *opt;
    const film_adjoint *fa;
    edge_table primary, shadow;
    edge_table shadow_all;     /* every mesh's edges (for shading points that move), when some mesh is fixed */
    int light_moves;           /* an area light's mesh moves */
    size_t chunk;              /* primary samples per task */
    int shadow_spp;
    int shadow_first, shadow_end;      /* the share of each pixel's shadow samples */
    const struct delta_light *delta;   /* the light delta_shadow_task works on */
    mat4 to_camera;
    /* The scene as the shadow term's paths walk it: the same sampling, but
     * gathering no light (no next-event estimation) and stopping at the
     * last vertex that can still gather some (shadow_task). */
    pbdr_scene carrier;
    /* Point-like and directional lights' outlines for the shadows path
     * vertices past the camera's first surface see lit (shadow_delta_sample):
     * per light, the moving meshes' edges and the fixed meshes'. */
    struct delta_tables *delta_tables;
    size_t delta_table_count;
    int media_terms; /* the terms at medium collisions and interfaces (PBDR_BOUNDARY_MEDIA=0 leaves them out, for bench/) */
    uint32_t *mirrors;   /* planar mirrors (planar_mirror), for the hard shadows seen in them */
    size_t mirror_count;
    const struct primary_view *primary_view; /* what primary_task works on */
    int interfaces;  /* a moving null mesh bounds a medium (interface.h) */
    _Atomic uint64_t rays, nonfinite, dropped;
} boundary_job;

/* The parameter t of ray o + t d (d unit) where it passes closest to the
 * line of edge k (through the edge's image: where it meets the edge). */
static float ray_edge_t(const shape *sh, uint32_t k, vec3 o, vec3 d)
{
    vec3 a, b;
    mesh_edge_points(sh, k, &a, &b);
    vec3 e = vsub(b, a), w = vsub(o, a);
    float de = vdot(d, e), ee = vdot(e, e), den = ee - de * de;
    return den > 0.f ? (de * vdot(e, w) - ee * vdot(d, w)) / den : INFINITY;
}

/* Whether ray r meets an opaque surface (null ones let it through) before
 * tmax. */
static int blocked_before(const pbdr_scene *sc, const camera_ray *r, float tmax, path_counters *cnt)
{
    float t0 = r->tmin;
    for (int pass = 0; pass < 16; pass++) {
        surface_hit h;
        cnt->rays++;
        if (!scene_intersect(sc, r->o, r->d, t0, tmax, &h))
            return 0;
        if (h.shape->bsdf && h.shape->bsdf->type != BSDF_NULL)
            return 1;
        t0 = h.t * (1.f + 1e-5f) + 1e-6f;
    }
    return 0;
}

/* Whether the camera sees the edge where its two side rays pass it: a
 * hidden edge's own jump is nothing, but where its image lies on a visible
 * discontinuity (the far half of an edge loop in a plane through the
 * camera projects onto the near half) its side rays would see that one's
 * jump and move it the hidden edge's way. Both side rays are asked (not the
 * ray through the edge itself, which runs exactly along the visible edge
 * and can slip between its faces): the edge is seen if either reaches it,
 * give or take a thousandth of the distance (the faces it bounds are met
 * about there). */
static int edge_seen(const pbdr_scene *sc, const shape *sh, uint32_t k, const camera_ray *rp, const camera_ray *rm,
                     path_counters *cnt)
{
    const camera_ray *side[2] = {rp, rm};
    for (int i = 0; i < 2; i++) {
        float t = ray_edge_t(sh, k, side[i]->o, side[i]->d);
        if (!(t > side[i]->tmin))
            continue;
        if (!blocked_before(sc, side[i], minf(t * (1.f - 1e-3f), side[i]->tmax), cnt))
            return 1;
    }
    return 0;
}

/* Primary visibility: chunk `task` of the film's edge samples. */

/* Primary visibility in a planar mirror: the camera sees, through one
 * reflection, what the camera mirrored in the mirror's plane (c') sees
 * straight, past the plane. A virtual sensor (the real one's frame
 * reflected) maps edges to the film as the reflected rays see them; a film
 * point's side rays are the real camera's, which must meet the mirror first
 * and, reflected there, pass the edge unblocked. The edge moves relative
 * to the reflected ray (its origin s on the mirror, direction d_r): its
 * vertices take the term as for the camera's own rays, and where the
 * mirror moves, s and d_r take the rest (G = ((a - s) x (b - s)) . d_r:
 * dG/ds = -(dG/da + dG/db), dG/dd_r = (a - s) x (b - s)), pulled back
 * through the interior term's chain camera -> s (adjoint/moving.h). */

static vec3 reflect_point(vec3 p, vec3 q, vec3 n) { return vsub(p, vscale(n, 2.f * vdot(n, vsub(p, q)))); }
static vec3 reflect_vector(vec3 v, vec3 n) { return vsub(v, vscale(n, 2.f * vdot(n, v))); }

/* The real camera ray at a film point meets the mirror first (past null
 * surfaces) at *h; *dr is the reflected direction there. */
static int mirror_hit(const pbdr_scene *sc, const shape *mirror, const camera_ray *cr, surface_hit *h, vec3 *dr,
                      path_counters *cnt)
{
    vec3 o = cr->o;
    float tmin = cr->tmin;
    for (int pass = 0; pass < 16; pass++) {
        cnt->rays++;
        if (!scene_intersect(sc, o, cr->d, tmin, cr->tmax, h))
            return 0;
        if (sc->integrator.type == INTEGRATOR_VOLPATH && h->shape->bsdf->type == BSDF_NULL) {
            o = surface_offset(h, cr->d);
            tmin = 0.f;
            continue;
        }
        if (h->shape != mirror || h->instance)
            return 0;
        *dr = reflect_vector(cr->d, h->sh.n);
        return 1;
    }
    return 0;
}

static int edge_seen_in_mirror(const pbdr_scene *sc, const shape *mirror, const shape *sh, uint32_t k,
                               const camera_ray *rp, const camera_ray *rm, path_counters *cnt)
{
    const camera_ray *side[2] = {rp, rm};
    for (int i = 0; i < 2; i++) {
        surface_hit h;
        vec3 dr;
        if (!mirror_hit(sc, mirror, side[i], &h, &dr, cnt))
            continue;
        camera_ray r = {.o = surface_offset(&h, dr), .d = dr, .tmin = 0.f, .tmax = INFINITY};
        float t = ray_edge_t(sh, k, r.o, r.d);
        if (!(t > 0.f))
            continue;
        if (!blocked_before(sc, &r, t * (1.f - 1e-3f), cnt))
            return 1;
    }
    return 0;
}


/* What a primary pass samples: edges by their image length as a (real or
 * mirrored) sensor sees them, and the share of the samples this pass takes. */
typedef struct primary_view {
    const edge_table *edges;
    const sensor *vs;     /* the sensor that maps the edges to the film */
    const shape *mirror;  /* the planar mirror it sees them in (NULL: the camera's own view) */
    size_t samples, first, end;
    uint64_t salt;
} primary_view;

static void primary_task(void *user, size_t task, int thread)
{
    boundary_job *job = user;
    const primary_view *pv = job->primary_view;
    const sensor *s = job->fa->s, *vs = pv->vs;
    const pbdr_scene *sc = job->sc;
    path_counters cnt = {0};
    uint64_t nonfinite = 0, dropped = 0;
    size_t first = pv->first + task * job->chunk, last = first + job->chunk;
    if (last > pv->end)
        last = pv->end;
    /* (h+ - h-) / pdf with pdf = 1 / total length, averaged over the samples;
     * the film adjoint of a boundary point is spp times a sample's. */
    float scale = (float)(pv->edges->total / (double)pv->samples) * (float)job->fa->spp;
    int mirror_moves = pv->mirror && pv->mirror->grad_positions;
    moving_path chain; /* camera -> mirror, for the mirror's own motion */
    if (mirror_moves)
        moving_prepare(&chain, sc);
    for (size_t i = first; i < last; i++) {
        rng r = rng_seed(job->opt->seed ^ pv->salt, (uint64_t)i);
        /* Stratified along the total length: opposite edges of a moving
         * outline carry contributions of opposite sign that largely cancel,
         * and independent points would leave that cancellation to chance. */
        float u = (float)(((double)i + (double)rng_next(&r)) / (double)pv->samples);
        u = minf(u, 0x1.fffffep-1f);
        size_t pick = distrib1d_sample(&pv->edges->pick, u, &u);
        const edge_ref *e = &pv->edges->items[pick];
        float fx = e->x0 + u * (e->x1 - e->x0), fy = e->y0 + u * (e->y1 - e->y0);
        vec3 A = film_adjoint_at(job->fa, fx, fy);
        if (visblack(A))
            continue;
        const shape *sh = &sc->shapes[e->shape];
        vec3 a, b, d_dx, d_dy;
        mesh_edge_points(sh, e->edge, &a, &b);
        vec3 d = camera_film_direction(vs, fx, fy, &d_dx, &d_dy);
        vec3 m = vcross(vsub(a, vs->cam_o), vsub(b, vs->cam_o));
        float gx = vdot(m, d_dx), gy = vdot(m, d_dy), grad_len = hypotf(gx, gy);
        if (!(grad_len > 0.f))
            continue; /* the edge's plane holds the viewing ray: no image */
        float nx = gx / grad_len * FILM_SIDE_OFFSET, ny = gy / grad_len * FILM_SIDE_OFFSET;
        camera_ray rp = camera_generate_ray(s, fx + nx, fy + ny), rm = camera_generate_ray(s, fx - nx, fy - ny);
        if (pv->mirror ? !edge_seen_in_mirror(sc, pv->mirror, sh, e->edge, &rp, &rm, &cnt)
                       : !edge_seen(sc, sh, e->edge, &rp, &rm, &cnt))
            continue;
        rng r2 = r;
        vec3 hp = path_trace_in(sc, s->medium, rp.o, rp.d, rp.tmin, rp.tmax, &r, &cnt, NULL);
        vec3 hm = path_trace_in(sc, s->medium, rm.o, rm.d, rm.tmin, rm.tmax, &r2, &cnt, NULL);
        float w = vdot(A, vsub(hp, hm)) * scale / grad_len;
        if (!isfinite(w)) {
            nonfinite++;
            continue;
        }
        if (w == 0.f)
            continue;
        if (sh->grad_positions)
            scatter_edge(sh, e->edge, vs->cam_o, d, w, &nonfinite);
        if (!mirror_moves)
            continue;
        /* the reflected ray at the film point itself, as the mirror moves it */
        camera_ray cr = camera_generate_ray(s, fx, fy);
        surface_hit h;
        vec3 dr;
        if (!mirror_hit(sc, pv->mirror, &cr, &h, &dr, &cnt))
            continue;
        vec3 pa = vsub(a, h.p), pb = vsub(b, h.p);
        vec3 g_a = vscale(vcross(pb, dr), w), g_b = vscale(vcross(dr, pa), w);
        vec3 g_s = vneg(vadd(g_a, g_b)), g_d = vscale(vcross(pa, pb), w);
        moving_begin(&chain, cr.o, 0.f, &nonfinite);
        chain.track_only = 1;
        path_state ps = path_state_camera(NULL, cr.o, cr.d, 0.f, INFINITY);
        moving_segment_end(&chain, &h, &ps, v3s(0.f));
        moving_newest_grad(&chain, vsub(g_s, g_d));
        vec3 wi_l = frame_to_local(&h.sh, vneg(cr.d));
        bsdf_sample bs = {.wo = frame_to_local(&h.sh, dr), .delta = 1, .eta = 1.f};
        moving_sampled(&chain, pv->mirror->bsdf, wi_l, &bs);
        moving_ray_point_grad(&chain, vadd(h.p, dr), dr, g_d);
        dropped += chain.dropped;
    }
    atomic_fetch_add(&job->rays, cnt.rays + cnt.shadow_rays);
    atomic_fetch_add(&job->nonfinite, nonfinite);
    atomic_fetch_add(&job->dropped, dropped);
    (void)thread;
}

/* The mirrored primary terms: per planar mirror, the edges its virtual
 * camera sees (the moving meshes', or every mesh's when the mirror moves),
 * as many samples as the camera's own term takes. */
/* Runs primary_task over a view's share [first, first + count) of fa->spp
 * samples. */
static pbdr_status primary_run(pbdr_context *ctx, boundary_job *job, primary_view *pv, int first, int count,
                               size_t *samples_out)
{
    const film_adjoint *fa = job->fa;
    pv->first = pv->samples * (size_t)first / (size_t)fa->spp;
    pv->end = pv->samples * (size_t)(first + count) / (size_t)fa->spp;
    job->primary_view = pv;
    size_t n = pv->end - pv->first;
    *samples_out += n;
    return parallel_for(ctx, ctx->threads, (n + job->chunk - 1) / job->chunk, primary_task, job);
}

static pbdr_status primary_mirrors(pbdr_context *ctx, boundary_job *job, size_t samples, int first, int count,
                                   size_t *samples_out)
{
    const pbdr_scene *sc = job->sc;
    const film_adjoint *fa = job->fa;
    pbdr_status st = PBDR_OK;
    for (size_t i = 0; i < job->mirror_count && st == PBDR_OK; i++) {
        const shape *mirror = &sc->shapes[job->mirrors[i]];
        const float *p0 = mirror->positions;
        vec3 q = v3(p0[0], p0[1], p0[2]), n = vnormalize(face_normal_of(mirror, 0));
        sensor vs = *fa->s;
        /* x -> x - 2 n (n . (x - q)) applied after to_world */
        mat4 refl = mat4_identity();
        for (int r = 0; r < 3; r++) {
            for (int c = 0; c < 3; c++)
                refl.m[4 * r + c] -= 2.0 * vcomp(n, r) * vcomp(n, c);
            refl.m[4 * r + 3] = 2.0 * vdot(n, q) * vcomp(n, r);
        }
        vs.to_world = mat4_mul(&refl, &fa->s->to_world);
        vs.cam_o = reflect_point(fa->s->cam_o, q, n);
        vs.cam_x = reflect_vector(fa->s->cam_x, n);
        vs.cam_y = reflect_vector(fa->s->cam_y, n);
        vs.cam_z = reflect_vector(fa->s->cam_z, n);
        camera_view cv = {.s = &vs, .near = maxf(fa->s->near_clip, 1e-6f), .skip = mirror};
        if (!mat4_inverse(&vs.to_world, &cv.to_camera))
            continue;
        cv.x0 = (float)fa->lay.sample_x0, cv.y0 = (float)fa->lay.sample_y0;
        cv.x1 = cv.x0 + (float)fa->lay.sample_w, cv.y1 = cv.y0 + (float)fa->lay.sample_h;
        edge_table edges;
        memset(&edges, 0, sizeof edges);
        st = edge_table_build(ctx, sc, weigh_primary, &cv, mirror->grad_positions ? EDGES_ALL : EDGES_MOVING, &edges);
        if (st == PBDR_OK && edges.count) {
            primary_view pv = {.edges = &edges, .vs = &vs, .mirror = mirror, .samples = samples,
                               .salt = 0x452821e638d01377ull ^ (uint64_t)job->mirrors[i]};
            st = primary_run(ctx, job, &pv, first, count, samples_out);
        }
        edge_table_free(&edges);
    }
    return st;
}

/* The radiance arriving at x from direction w along the ray from o (x
 * itself, or off its surface: full walk, counting x as the path's
 * depth-th scattering event, so the walk keeps to what is left of
 * max_depth). With direct, also the part that is the emission the ray
 * meets at its first surface, unscattered on the way: at a medium collision
 * that part is in area measure over the emitter (the light sample's, and
 * the phase-sampled hit's, adjoint/moving.c), the rest in directions. */
static vec3 incident_radiance(const pbdr_scene *sc, const medium *m, vec3 x, vec3 o, int depth, vec3 w, rng *r,
                              path_counters *cnt, vec3 *direct)
{
    path_state st = path_state_camera(m, o, w, 0.f, INFINITY);
    st.depth = depth;
    st.prev_p = x;
    return direct ? interface_walk_split(sc, &st, r, cnt, direct) : path_walk(sc, &st, r, cnt, NULL, NULL);
}

/* The part of that radiance gathered before the ray, unscattered, reaches
 * its first surface past null ones (volpath): what a medium in between
 * in-scatters (and all that follows a collision there). On a side of an
 * edge whose ray meets the edge's own face, that surface's light moves
 * with the edge (the interior term's), but the medium's in front of it
 * does not: it belongs to the jump. The walk's listener sums what the walk
 * gathers (every contribution is reported) until that surface is met. */
typedef struct before_surface {
    vec3 L;
    int straight; /* no collision yet: still on the side ray's line */
    int stopped;  /* the line reached its first surface: nothing more counts */
} before_surface;

static void before_emission(void *user, const emitter *e, const surface_hit *hit, vec3 d, vec3 weight, vec3 le)
{
    before_surface *b = user;
    (void)e, (void)hit, (void)d;
    if (!b->stopped)
        b->L = vadd(b->L, vmul(weight, le));
}

static void before_nee(void *user, const nee_record *rec)
{
    before_surface *b = user;
    if (!b->stopped)
        b->L = vadd(b->L, rec->contrib);
}

static void before_segment_end(void *user, const surface_hit *hit, const path_state *st)
{
    before_surface *b = user;
    (void)st;
    if (b->straight && hit && hit->shape->bsdf->type != BSDF_NULL)
        b->stopped = 1;
}

static void before_flight(void *user, const medium *m, vec3 o, vec3 d, float t, int scattered)
{
    before_surface *b = user;
    (void)m, (void)o, (void)d, (void)t;
    if (scattered)
        b->straight = 0;
}

static vec3 incident_radiance_before_surface(const pbdr_scene *sc, const medium *m, vec3 x, vec3 o, int depth,
                                             vec3 w, rng *r, path_counters *cnt)
{
    before_surface b = {.L = v3s(0.f), .straight = 1};
    medium_events mev = {.user = &b, .flight = before_flight};
    path_events ev = {.user = &b, .emission = before_emission, .nee = before_nee, .segment_end = before_segment_end,
                      .flight = &mev};
    path_state st = path_state_camera(m, o, w, 0.f, INFINITY);
    st.depth = depth;
    st.prev_p = x;
    path_walk(sc, &st, r, cnt, &ev, NULL);
    return b.L;
}

/* What the ray from o along w meets first past null surfaces (volpath):
 * one of edge k's own faces (SIDE_NEAR: that side of the discontinuity is
 * the edge's own, attached, surface), another surface *y (SIDE_FAR), or
 * nothing (SIDE_ESCAPED). */
enum { SIDE_NEAR, SIDE_FAR, SIDE_ESCAPED };

static int side_seen(const pbdr_scene *sc, vec3 o, vec3 w, const shape *s, uint32_t k, surface_hit *y,
                     path_counters *cnt)
{
    for (int pass = 0; pass < 16; pass++) {
        cnt->rays++;
        if (!scene_intersect(sc, o, w, 0.f, INFINITY, y))
            return SIDE_ESCAPED;
        if (sc->integrator.type != INTEGRATOR_VOLPATH || y->shape->bsdf->type != BSDF_NULL)
            break;
        o = surface_offset(y, w);
    }
    const uint32_t *f = s->edges->face + 2 * (size_t)k;
    return y->shape == s && !y->instance && (y->prim == f[0] || y->prim == f[1]) ? SIDE_NEAR : SIDE_FAR;
}

/* Whether the hit lies on a mesh whose vertex positions are differentiated. */
static int hit_moves(const surface_hit *h)
{
    return h->shape->type == SHAPE_MESH && h->shape->grad_positions && !h->instance;
}

/* Shadows: at every surface vertex of a path from the camera, the boundary
 * of the light arriving there (eq. 20-21), one edge sample per vertex.
 *
 * Over the far surface (attached, area measure) the discontinuity is where
 * the segment from x to the far point y grazes the edge's line:
 *     G = ((a - x) x (b - x)) . (y - x) / |y - x| = 0,
 * and it moves relative to that surface as a, b, x and y move (y at its
 * barycentrics). With d = (y - x) / D, D = |y - x|, p = a - x, q = b - x,
 * m = p x q:
 *     dG/da = q x d,  dG/db = d x p,  dG/dy = m / D,
 *     dG/dx = -(q x d + d x p + m / D)
 * (a common translation of all four moves nothing). The far side's D is
 * its ray's hit (infinite when it escapes: no y term).
 *
 * The path carrying the vertices is walked as the interior pass walks
 * (same sampling, its own seed); at a vertex x its throughput beta (the
 * camera's medium and every BSDF sample before x, with Russian roulette's
 * weights) multiplies the term, and x moves as the interior term moves it
 * (adjoint/moving.h): the walk keeps the interior term's window of vertices
 * (track_only), and x's gradient is pulled back through it (a camera
 * vertex, one behind a moving mirror or glass, one reached from a
 * collision slide along their rays; one reached by a non-Dirac BSDF sample
 * is attached to its triangle; a collision moves with the ray it lies on).
 *
 * Inside a medium (issue 16 item 3, Zhang et al. 2019's in-scattering
 * boundary term), at each real collision p of the path: the light p
 * in-scatters is the phase function's integral over directions of the
 * radiance arriving there, which jumps across the curves that occluders'
 * edges make on p's sphere of directions (light shafts). The term is the
 * surface one with the phase function in place of the BSDF and its cosine,
 * and the side walks start at p in its medium (so both sides carry the
 * medium's transmittance and in-scattering). The interior term holds
 * directions at p for all but the emission a ray meets first (the far
 * surface slides along them: no far-surface term, both sides take all of
 * that, the edge's own faces too), and that emission is in area measure
 * over the emitter, as the light sample is (the far side's takes the
 * far-surface term, the edge's own faces' nothing); p moves with the ray it
 * lies on. */
typedef struct shadow_walk {
    boundary_job *job;
    const path_state *st; /* the carrier walk's state (updated in place by the walker) */
    vec3 A;              /* the camera sample's film adjoint times the share of samples */
    uint64_t pixel, sample;
    int vertices;        /* vertices taken so far (each has its own generator) */
    int segments;        /* medium segments taken so far (shafts: each has its own generator) */
    int crossings;       /* crossings of moving medium interfaces so far (each has its own generator) */
    int depth_at_sample; /* the walk's depth after its last BSDF sample */
    int camera_chain;    /* every scattering so far was a Dirac lobe: the next vertex is seen via the camera */
    int chain_lobes;     /* Dirac lobes in that chain so far */
    int chain_mirrored;  /* it is one reflection off a planar mirror (delta_shadow_task sees through it) */
    float film_x, film_y; /* the camera sample's film position */
    moving_path mv;      /* the walk's vertices as the interior term moves them (adjoint/moving.h) */
    path_counters *cnt;
    uint64_t nonfinite, dropped;
} shadow_walk;

/* The generator of one of a carrier path's terms: its own stream per kind
 * (salt) and per vertex or segment (index < 2^20), so that no term's
 * randomness depends on another's. */
static rng walk_rng(const shadow_walk *sw, uint64_t salt, int index)
{
    return rng_for_path(sw->job->opt->seed ^ salt, sw->pixel, (sw->sample << 20) | (uint64_t)index);
}

/* One edge sample for the light arriving at a path vertex: a surface point
 * (xh) or a medium collision at p in medium m (xh NULL), which the path
 * reached along st->d with throughput beta at depth st->depth (before the
 * vertex). */
static void shadow_edge_sample(shadow_walk *sw, const surface_hit *xh, vec3 p, const medium *m, vec3 beta,
                               const path_state *st)
{
    boundary_job *job = sw->job;
    const pbdr_scene *sc = job->sc;
    const bsdf *bx = xh ? xh->shape->bsdf : NULL;
    if (bx && (bx->type == BSDF_NULL || !bsdf_is_smooth(bx)))
        return;
    /* The light arriving at x counts only where max_depth lets the path
     * gather at x (the walk stops there otherwise). */
    const int max_depth = sc->integrator.max_depth;
    if (max_depth >= 0 && st->depth + 1 >= max_depth)
        return;
    if (sc->integrator.type == INTEGRATOR_DIRECT && st->depth > 0)
        return; /* `direct` gathers light at the camera vertex only */
    if (visblack(beta))
        return;
    rng r = walk_rng(sw, 0x5be0cd19137e2179ull, sw->vertices);
    /* A shading point that moves sees every mesh's edges move relative to
     * it; a fixed one the moving meshes', and every mesh's against a moving
     * light (the far surface moves). */
    int x_moves = moving_newest_moves(&sw->mv);
    const edge_table *table = (x_moves || job->light_moves) && job->shadow_all.count ? &job->shadow_all : &job->shadow;
    if (!table->count)
        return;
    /* A planar mesh's edges lie in the plane of its points: they shadow
     * nothing there (bsdf_eval would give 0). */
    size_t own = !xh || xh->instance ? SIZE_MAX : (size_t)(xh->shape - sc->shapes);
    if (own >= sc->shape_count || !table->planar[own])
        own = SIZE_MAX;
    float u = rng_next(&r), pdf;
    /* Big meshes: a tree that picks edges by what they can be seen as from
     * p (adjoint/edge_tree.h); inside a medium every direction counts. */
    size_t pick;
    if (table->tree) {
        pick = edge_tree_pick(table->tree, p, xh ? edge_tree_side(bx, &xh->sh, st->d) : v3s(0.f), own, u, &u, &pdf);
    } else {
        pick = edge_table_pick(table, own, u, &u, &pdf);
    }
    if (pick == SIZE_MAX)
        return;
    if (table->tree)
        u = rng_next(&r); /* the point along the edge: a fresh number (a deep descent leaves few bits of u) */
    const edge_ref *e = &table->items[pick];
    const shape *sh = &sc->shapes[e->shape];
    if (!mesh_edge_is_discontinuity(sh, e->edge, p))
        return;
    vec3 a, b;
    mesh_edge_points(sh, e->edge, &a, &b);
    vec3 P = vadd(a, vscale(vsub(b, a), u));
    vec3 w = vsub(P, p);
    float dist = vlen(w);
    if (!(dist > 0.f))
        return;
    w = vscale(w, 1.f / dist);
    vec3 f;
    if (xh)
        f = bsdf_eval(bx, xh, frame_to_local(&xh->sh, vneg(st->d)), frame_to_local(&xh->sh, w));
    else
        f = v3s(phase_eval(&m->phase, st->d, w));
    if (visblack(f))
        return;
    vec3 mv = vcross(vsub(a, p), vsub(b, p));
    float mlen = vlen(mv);
    if (!(mlen > 0.f))
        return;
    /* The side rays leave from the offset origin (surface_offset), which
     * moves their crossing of the edge's line by about as much as the side
     * offset: aimed from there, they straddle the edge (from x, at grazing
     * angles, both could land on one side and the sample's jump would be
     * lost). */
    vec3 xo = xh ? surface_offset(xh, w) : p, ws = vnormalize(vsub(P, xo));
    vec3 ms = vcross(vsub(a, xo), vsub(b, xo));
    float mslen = vlen(ms);
    if (!(mslen > 0.f) || !visfinite(ws))
        return;
    vec3 off = vscale(ms, DIRECTION_SIDE_OFFSET / mslen);
    vec3 wp = vnormalize(vadd(ws, off)), wm = vnormalize(vsub(ws, off));
    int volumetric = sc->integrator.type == INTEGRATOR_VOLPATH;
    const medium *med = m;
    if (xh && volumetric && xh->shape->is_medium_transition)
        med = vdot(w, xh->ng) > 0.f ? xh->shape->exterior : xh->shape->interior;
    vec3 op = xh ? surface_offset(xh, wp) : p, om = xh ? surface_offset(xh, wm) : p;
    rng r2 = r;
    /* The far side only (see the header). */
    path_counters *cnt = sw->cnt;
    surface_hit yp, ym;
    int side_p = side_seen(sc, op, wp, sh, e->edge, &yp, cnt);
    int side_m = side_seen(sc, om, wm, sh, e->edge, &ym, cnt);
    int depth = st->depth + 1;
    /* A near side keeps what a medium in front of the edge's face sends
     * (incident_radiance_before_surface); without media that is nothing.
     * At a collision see below. */
    int media = volumetric && sc->medium_count > 0;
    vec3 hp, hm, ep = v3s(0.f), em = v3s(0.f); /* at a collision: the sides' direct emission */
    if (xh) {
        hp = side_p != SIDE_NEAR ? incident_radiance(sc, med, p, op, depth, wp, &r, cnt, NULL)
             : media             ? incident_radiance_before_surface(sc, med, p, op, depth, wp, &r, cnt)
                                 : v3s(0.f);
        hm = side_m != SIDE_NEAR ? incident_radiance(sc, med, p, om, depth, wm, &r2, cnt, NULL)
             : media             ? incident_radiance_before_surface(sc, med, p, om, depth, wm, &r2, cnt)
                                 : v3s(0.f);
    } else {
        /* The direct emission is in area measure over the emitter: the
         * edge's own faces' moves with them (no term), a far side's moves
         * relative to its surface (the far-surface term); the rest is in
         * directions (no far-surface term). */
        hp = vsub(incident_radiance(sc, med, p, op, depth, wp, &r, cnt, &ep), ep);
        hm = vsub(incident_radiance(sc, med, p, om, depth, wm, &r2, cnt, &em), em);
        if (side_p == SIDE_NEAR)
            ep = v3s(0.f);
        if (side_m == SIDE_NEAR)
            em = v3s(0.f);
    }
    /* Arc length per unit of the edge parameter: |w x (b - a)| / dist;
     * pdf of the point: (its edge's share of the total length) per unit parameter. */
    float jac = vlen(vcross(w, vsub(b, a))) / dist;
    vec3 Abf = vmul(vmul(sw->A, beta), f);
    float wgt = vdot(Abf, vsub(hp, hm)) * jac / (pdf * mlen);
    float wgt_far = xh ? wgt : vdot(Abf, vsub(ep, em)) * jac / (pdf * mlen); /* what the far surface's motion takes */
    if (!xh)
        wgt += wgt_far;
    if (!isfinite(wgt) || !isfinite(wgt_far)) {
        sw->nonfinite++;
        return;
    }
    if (wgt == 0.f)
        return;
    if (sh->grad_positions)
        scatter_edge(sh, e->edge, p, w, wgt, &sw->nonfinite);
    /* The far point: the side whose ray does not meet the edge's faces
     * (attached; past a collision only its direct emission's share). */
    const surface_hit *y = side_p == SIDE_FAR ? &yp : side_m == SIDE_FAR ? &ym : NULL;
    float D = y ? vlen(vsub(y->p, p)) : INFINITY;
    vec3 m_D = D > 0.f && isfinite(D) ? vscale(mv, 1.f / D) : v3s(0.f);
    if (y && hit_moves(y))
        scatter_mesh_point_attached(y, vscale(m_D, wgt_far), &sw->nonfinite);
    /* The point itself, as the interior term moves it (through the Dirac
     * chain or the collisions it lies behind). */
    if (x_moves)
        moving_newest_grad(&sw->mv, vsub(vscale(vadd(vcross(vsub(b, p), w), vcross(w, vsub(a, p))), -wgt),
                                         vscale(m_D, wgt_far)));
}

/* A point on the outline a delta light l casts: the point u along mesh
 * sh's edge, the plane through it and the light's ray there (unit normal m,
 * the mesh on its `side`), the transmittance in medium cm from just off
 * the edge on the lit side (Pl) to the light, and the receiver x the
 * light's ray past the edge lands on (smooth BSDF). 0 where the edge
 * outlines nothing there or the light or a receiver is not reached. */
typedef struct outline_point {
    vec3 P, e, rd, m, Pl, T;
    float dist_lp;
    int side;
    surface_hit x;
} outline_point;

static int delta_ray(const emitter *l, vec3 P, vec3 *r, float *dist);

static int outline_point_find(const pbdr_scene *sc, const emitter *l, const shape *sh, uint32_t edge, float u,
                              const medium *cm, rng *r, path_counters *cnt, outline_point *op)
{
    vec3 a, b;
    mesh_edge_points(sh, edge, &a, &b);
    op->e = vsub(b, a);
    op->P = vmadd(a, op->e, u);
    if (!delta_ray(l, op->P, &op->rd, &op->dist_lp))
        return 0;
    vec3 m = vcross(op->e, op->rd);
    float mlen = vlen(m);
    if (!(mlen > 0.f))
        return 0;
    op->m = vscale(m, 1.f / mlen);
    if (!mesh_edge_is_shadow_outline(sh, edge, vneg(op->rd), op->m, &op->side))
        return 0;
    /* Just off the edge on the lit side, the light's ray passes the mesh:
     * it must reach there, and it lands on the receiver. */
    vec3 P = op->P;
    float eps = (1.f + maxf(fabsf(P.x), maxf(fabsf(P.y), fabsf(P.z)))) * 1e-4f;
    op->Pl = vmadd(P, op->m, -(float)op->side * eps);
    vec3 to_l = vneg(op->rd);
    float leg = op->dist_lp;
    if (l->type != EMITTER_DIRECTIONAL) {
        to_l = vsub(l->position, op->Pl);
        leg = vlen(to_l);
        to_l = vscale(to_l, 1.f / leg);
    }
    op->T = path_transmittance(sc, cm, op->Pl, to_l, leg, r, cnt);
    if (visblack(op->T))
        return 0;
    cnt->rays++;
    if (!scene_intersect(sc, op->Pl, op->rd, eps, INFINITY, &op->x))
        return 0;
    return bsdf_is_smooth(op->x.shape->bsdf);
}

typedef struct delta_tables {
    const emitter *e;
    edge_table moving, fixed;
} delta_tables;

/* A delta light's hard shadow seen from a path vertex v (a surface point
 * the path reached along st->d with throughput beta): the light v gathers
 * from the next vertex x, in area measure over x,
 *     f_v(wi, v->x) G(v, x) V(v, x) f_x(x->v, x->L) Le(x) V(x, L),
 * jumps across the outline the light casts on x's surface. As for the
 * camera's first surface (delta_shadow_task) an outline edge point P is
 * picked and the light's ray past it finds x; what the film's Jacobian
 * and adjoint do there, the connection v -> x does here, and x (attached)
 * takes -dG/dP / lambda when its mesh moves. v may be a medium collision
 * (vh NULL: the phase function in place of the BSDF; directions are held
 * there, so x slides along its ray, as the collision and x's mesh move).
 * Not here: v behind a Dirac lobe only (a hard shadow seen in a mirror). */
static void shadow_delta_sample(shadow_walk *sw, const surface_hit *v, vec3 vp, const medium *vmed,
                                const path_state *st)
{
    boundary_job *job = sw->job;
    const pbdr_scene *sc = job->sc;
    const bsdf *bv = v ? v->shape->bsdf : NULL;
    if (!job->delta_table_count || (bv && (bv->type == BSDF_NULL || !bsdf_is_smooth(bv))))
        return;
    const int max_depth = sc->integrator.max_depth;
    if ((max_depth >= 0 && st->depth + 2 >= max_depth) || sc->integrator.type == INTEGRATOR_DIRECT)
        return; /* x must still gather light */
    rng r = walk_rng(sw, 0x1f83d9abfb41bd6bull, sw->vertices);
    size_t li = (size_t)(rng_next(&r) * (float)job->delta_table_count);
    if (li >= job->delta_table_count)
        li = job->delta_table_count - 1;
    const delta_tables *dt = &job->delta_tables[li];
    const emitter *l = dt->e;
    float p_pick = 1.f / (float)job->delta_table_count;
    const edge_table *t = dt->moving.count ? &dt->moving : &dt->fixed;
    if (dt->moving.count && dt->fixed.count) {
        p_pick *= 0.5f;
        if (rng_next(&r) < 0.5f)
            t = &dt->fixed;
    }
    if (!t->count)
        return;
    float u = rng_next(&r);
    size_t pick = distrib1d_sample(&t->pick, u, &u);
    u = rng_next(&r);
    float pmf = t->pick.pmf[pick];
    const edge_ref *er = &t->items[pick];
    const shape *sh = &sc->shapes[er->shape];
    path_counters *cnt = sw->cnt;
    const medium *cm = sc->integrator.type == INTEGRATOR_VOLPATH ? job->fa->s->medium : NULL;
    outline_point op;
    if (!outline_point_find(sc, l, sh, er->edge, u, cm, &r, cnt, &op))
        return;
    const surface_hit x = op.x;
    const bsdf *bx = x.shape->bsdf;
    vec3 rd = op.rd, m = op.m, e = op.e, T = op.T;
    int side = op.side, positional = l->type != EMITTER_DIRECTIONAL;
    float dist_lp = op.dist_lp;
    if (cm)
        T = vmul(T, path_transmittance(sc, cm, op.Pl, rd, x.t, &r, cnt));
    /* The connection v -> x. */
    vec3 dvx = vsub(x.p, vp);
    float d2 = vdot(dvx, dvx), dv = sqrtf(d2);
    if (!(dv > 0.f))
        return;
    vec3 wv = vscale(dvx, 1.f / dv);
    vec3 fv = v ? bsdf_eval(bv, v, frame_to_local(&v->sh, vneg(st->d)), frame_to_local(&v->sh, wv))
                : v3s(phase_eval(&vmed->phase, st->d, wv));
    vec3 wl = vneg(rd);
    vec3 fx = bsdf_eval(bx, &x, frame_to_local(&x.sh, vneg(wv)), frame_to_local(&x.sh, wl));
    if (visblack(fv) || visblack(fx))
        return;
    vec3 vo = v ? surface_offset(v, wv) : vp, xo = surface_offset(&x, vneg(wv));
    vec3 seg = vsub(xo, vo);
    float sl = vlen(seg);
    if (!(sl > 0.f))
        return;
    const medium *vm = v ? cm : vmed;
    T = vmul(T, path_transmittance(sc, vm, vo, vscale(seg, 1.f / sl), sl, &r, cnt));
    if (visblack(T))
        return;
    emitter_sample ls;
    if (!emitter_sample_delta(l, x.p, &ls))
        return;
    float dist_xl = positional ? ls.dist : 1.f;
    vec3 Le = vscale(ls.weight, l->select_pdf);
    float G = fabsf(vdot(x.ng, wv)) / d2;
    float AD = vdot(vmul(sw->A, st->beta), vmul(vmul(fv, fx), vmul(Le, T))) * G;
    if (AD == 0.f)
        return;
    vec3 n = x.ng;
    float rn = vdot(rd, n), mn = vdot(m, n), mt = sqrtf(maxf(0.f, 1.f - mn * mn));
    if (!(fabsf(rn) > 1e-6f) || !(mt > 1e-6f))
        return;
    float lambda = positional ? dist_xl / dist_lp : 1.f;
    float dxds = lambda * vlen(vsub(e, vscale(rd, vdot(e, n) / rn)));
    float w = AD * (float)side * lambda * dxds / (mt * pmf * p_pick);
    if (!isfinite(w)) {
        sw->nonfinite++;
        return;
    }
    if (sh->grad_positions)
        scatter_edge_vertices(sh, er->edge, vscale(m, w * (1.f - u)), vscale(m, w * u), &sw->nonfinite);
    /* x: attached past a surface; past a collision it slides along the held
     * direction, as the collision moves and as its own mesh does. */
    if (v && hit_moves(&x))
        scatter_mesh_point_attached(&x, vscale(m, -w / lambda), &sw->nonfinite);
    else if (!v)
        moving_far_point_grad(&sw->mv, &x, wv, vscale(m, -w / lambda));
}

static void shadow_segment_end(void *user, const surface_hit *hit, const path_state *st)
{
    shadow_walk *sw = user;
    if (st->depth != sw->depth_at_sample) { /* a medium collision since */
        sw->camera_chain = 0;
        sw->depth_at_sample = st->depth;
    }
    moving_segment_end(&sw->mv, hit, st, sw->A);
    if (!hit || sw->vertices >= (1 << 20))
        return;
    if (sw->job->interfaces) {
        const pbdr_scene *sc = sw->job->sc;
        if (interface_hit_moves(sc, hit) && sw->crossings < (1 << 20)) {
            rng r = walk_rng(sw, 0x510e527fade682d1ull, sw->crossings++);
            interface_crossing(sc, hit, st, sw->A, &r, sw->cnt, &sw->nonfinite);
        } else {
            rng r = walk_rng(sw, 0x9b05688c2b3e6c1full, sw->vertices);
            interface_light_sample(sc, hit, hit->p, st->m, st->beta, st, sw->A, &r, sw->cnt, &sw->nonfinite);
        }
    }
    shadow_edge_sample(sw, hit, hit->p, st->m, st->beta, st);
    shadow_delta_sample(sw, hit, hit->p, NULL, st);
    /* Seen from the camera only through mirrors or glass, a delta light's
     * hard shadow here has neither the film's term (that maps the camera's
     * own first surface) nor a connection from a vertex before: left out,
     * and counted (moving_dropped). */
    const bsdf *b = hit->shape->bsdf;
    int max_depth = sw->job->sc->integrator.max_depth;
    int behind_chain = sw->camera_chain && st->depth > 0 && !(sw->chain_lobes == 1 && sw->chain_mirrored);
    if (behind_chain && sw->job->delta_table_count && b->type != BSDF_NULL && bsdf_is_smooth(b) &&
        (max_depth < 0 || st->depth + 1 < max_depth))
        sw->dropped++;
    /* Likewise a silhouette seen only through glass or a curved mirror
     * (the film's term maps the camera's own first surface and planar
     * mirrors): where the chain from half a pixel away meets another
     * surface and one of them moves, counted. */
    else if (behind_chain && moving_camera_chain_jumps(&sw->mv, sw->job->fa->s, sw->film_x, sw->film_y, sw->cnt))
        sw->dropped++;
    sw->vertices++;
}

/* A real collision in a medium ended the flight from o along d at t (the
 * walk's throughput already carries its weight; its depth does not count
 * it yet). */
static void shadow_flight(void *user, const medium *m, vec3 o, vec3 d, float t, int scattered)
{
    shadow_walk *sw = user;
    moving_flight(&sw->mv, m, o, d, t, scattered, sw->A);
    if (!scattered || sw->vertices >= (1 << 20))
        return;
    vec3 p = vmadd(o, d, t);
    if (sw->job->interfaces) {
        rng r = walk_rng(sw, 0x9b05688c2b3e6c1full, sw->vertices);
        interface_light_sample(sw->job->sc, NULL, p, m, sw->st->beta, sw->st, sw->A, &r, sw->cnt, &sw->nonfinite);
    }
    if (sw->job->media_terms) {
        shadow_edge_sample(sw, NULL, p, m, sw->st->beta, sw->st);
        shadow_delta_sample(sw, NULL, p, m, sw->st);
    }
    sw->vertices++;
}

/* A delta light's shaft crossed by a path segment through a medium: the
 * light the segment's points in-scatter from a point-like or directional
 * light jumps where the segment crosses the boundary of the light's shadow
 * volume, the half-plane behind an outline edge swept by the light's rays.
 * Along the segment o + t d the integrand T(t) sigma_s ph Le T_L V jumps at
 * the crossing t*; the edge's motion dP moves the plane there by
 * lambda m . dP (as on a receiver) and the crossing by that over m . d, so
 *     dI/dP = side (jump) lambda / |m . d| m
 * with side as in delta_shadow_task (the lit side is -side m). One outline
 * edge of one light per segment; the crossing is where the segment meets
 * the edge's plane, kept when it lies behind the edge as seen from the
 * light. Moving meshes' shadow volumes move; where the segment's ray moves
 * (its points held at their distance along it), every mesh's do relative
 * to it, and the crossing point takes the plane's motion the other way. */
enum { SHAFT_ALL_EDGES = 64 };

static void shaft_edge(shadow_walk *sw, const surface_hit *end, const path_state *st, const emitter *l,
                       const edge_ref *er, float pmf, rng *rp);

static void shadow_shaft_sample(shadow_walk *sw, const surface_hit *end, const path_state *st)
{
    boundary_job *job = sw->job;
    const pbdr_scene *sc = job->sc;
    const medium *m = st->m;
    if (!job->delta_table_count || !m || !job->media_terms)
        return;
    if (!m->albedo_grid && visblack(m->albedo))
        return; /* nothing in-scattered */
    const int max_depth = sc->integrator.max_depth;
    if (max_depth >= 0 && st->depth + 1 >= max_depth)
        return; /* a collision on this segment gathers nothing */
    rng r = walk_rng(sw, 0x6a09e667f3bcc908ull, sw->segments++);
    /* Every light; every outline edge of a small table (few of them cross
     * the segment: summing them all costs less noise than one pick), one
     * picked by length from a big one. */
    int line_moves = moving_segment_moves(&sw->mv); /* then the fixed meshes' shadow volumes move relative to it */
    for (size_t li = 0; li < job->delta_table_count; li++)
        for (int fixed = 0; fixed <= line_moves; fixed++) {
            const edge_table *t = fixed ? &job->delta_tables[li].fixed : &job->delta_tables[li].moving;
            if (t->count <= SHAFT_ALL_EDGES) {
                for (size_t k = 0; k < t->count; k++)
                    shaft_edge(sw, end, st, job->delta_tables[li].e, &t->items[k], 1.f, &r);
            } else if (t->count) {
                float u = rng_next(&r), unused;
                size_t pick = distrib1d_sample(&t->pick, u, &unused);
                shaft_edge(sw, end, st, job->delta_tables[li].e, &t->items[pick], t->pick.pmf[pick], &r);
            }
        }
}

/* shadow_shaft_sample's term for one outline edge of light l, picked with
 * probability pmf. */
static void shaft_edge(shadow_walk *sw, const surface_hit *end, const path_state *st, const emitter *l,
                       const edge_ref *er, float pmf, rng *rp)
{
    const pbdr_scene *sc = sw->job->sc;
    const medium *m = st->m;
    float u;
    const shape *sh = &sc->shapes[er->shape];
    vec3 a, b;
    mesh_edge_points(sh, er->edge, &a, &b);
    vec3 e = vsub(b, a);
    vec3 o = vmadd(st->o, st->d, st->tmin), d = st->d;
    float tmax = (end ? end->t : st->tmax) - st->tmin;
    int positional = l->type != EMITTER_DIRECTIONAL;
    /* The plane through the edge and the light (its rays past the edge). */
    vec3 n = positional ? vcross(e, vsub(a, l->position)) : vcross(e, vnormalize(l->direction));
    float nlen = vlen(n);
    if (!(nlen > 0.f))
        return;
    n = vscale(n, 1.f / nlen);
    float nd = vdot(n, d);
    if (!(fabsf(nd) > 1e-6f))
        return; /* the segment runs along the plane */
    float ts = vdot(n, vsub(a, o)) / nd;
    if (!(ts > 0.f && ts < tmax))
        return;
    vec3 ps = vmadd(o, d, ts);
    /* Where the light's ray to ps passes the edge's line: P = a + s e, and
     * ps must lie beyond it (lambda > 1). */
    vec3 rd, P;
    float lambda;
    if (positional) {
        vec3 q = vsub(ps, l->position);
        /* solve a + s e = L + k q in the plane: least squares on the two lines */
        vec3 w0 = vsub(a, l->position);
        float ee = vdot(e, e), eq = vdot(e, q), qq = vdot(q, q), ew = vdot(e, w0), qw = vdot(q, w0);
        float den = ee * qq - eq * eq;
        if (!(fabsf(den) > 1e-12f * ee * qq))
            return;
        float sp = (eq * qw - qq * ew) / den, k = (ee * qw - eq * ew) / den;
        if (!(sp >= 0.f && sp <= 1.f) || !(k > 0.f && k < 1.f))
            return;
        u = sp;
        P = vmadd(a, e, sp);
        lambda = 1.f / k;
        rd = vnormalize(q);
    } else {
        rd = vnormalize(l->direction);
        /* P = ps - k rd on the edge's line, k > 0 */
        vec3 w0 = vsub(ps, a);
        float ee = vdot(e, e), er_ = vdot(e, rd), ew = vdot(e, w0), rw = vdot(rd, w0);
        float den = ee - er_ * er_;
        if (!(den > 1e-12f * ee))
            return;
        float sp = (ew - er_ * rw) / den, k = (ee * rw - er_ * ew) / den;
        if (!(sp >= 0.f && sp <= 1.f) || !(k > 0.f))
            return;
        u = sp;
        P = vmadd(a, e, sp);
        lambda = 1.f;
    }
    vec3 mm = vcross(e, rd);
    float mlen = vlen(mm);
    if (!(mlen > 0.f))
        return;
    mm = vscale(mm, 1.f / mlen);
    int side;
    if (!mesh_edge_is_shadow_outline(sh, er->edge, vneg(rd), mm, &side))
        return;
    /* The lit side's value of the integrand at ps. */
    path_counters *cnt = sw->cnt;
    float eps = (1.f + maxf(fabsf(ps.x), maxf(fabsf(ps.y), fabsf(ps.z)))) * 1e-4f;
    vec3 pl = vmadd(ps, mm, -(float)side * eps);
    emitter_sample ls;
    if (!emitter_sample_delta(l, pl, &ls))
        return;
    vec3 Le = vscale(ls.weight, l->select_pdf);
    vec3 TL = path_transmittance(sc, m, pl, ls.wo, ls.dist, rp, cnt);
    if (visblack(TL))
        return;
    vec3 T = path_transmittance(sc, m, o, d, ts, rp, cnt);
    vec3 sigma_s = vmul(medium_sigma_t(m, ps), medium_albedo(m, ps));
    float ph = phase_eval(&m->phase, d, ls.wo);
    vec3 jump = vscale(vmul(vmul(T, sigma_s), vmul(Le, TL)), ph);
    float md = fabsf(vdot(mm, d));
    if (!(md > 1e-6f))
        return;
    float w = vdot(vmul(sw->A, st->beta), jump) * (float)side * lambda / (md * pmf);
    if (!isfinite(w)) {
        sw->nonfinite++;
        return;
    }
    if (w != 0.f && sh->grad_positions)
        scatter_edge_vertices(sh, er->edge, vscale(mm, w * (1.f - u)), vscale(mm, w * u), &sw->nonfinite);
    /* The segment's point at the crossing moves with its ray (the interior
     * term holds points at their distance along it): relative to it the
     * plane moves the other way, by m . dps there (lambda = 1). */
    if (w != 0.f)
        moving_ray_point_grad(&sw->mv, ps, d, vscale(mm, -w / lambda));
    (void)P;
}

static void shadow_medium_segment(void *user, const surface_hit *hit, const path_state *st)
{
    shadow_walk *sw = user;
    if (sw->segments < (1 << 20))
        shadow_shaft_sample(sw, hit, st);
}

static void shadow_bsdf_sampled(void *user, const bsdf *b, const surface_hit *hit, vec3 wi, const bsdf_sample *bs,
                                const path_state *next)
{
    shadow_walk *sw = user;
    moving_sampled(&sw->mv, b, wi, bs);
    if (bs->delta == BSDF_SAMPLE_NULL)
        return; /* straight through: the ray and what slides along it stay */
    if (!bs->delta) {
        sw->camera_chain = 0;
    } else if (sw->camera_chain) {
        sw->chain_lobes++;
        sw->chain_mirrored = !hit->instance && planar_mirror(hit->shape) &&
                             vdot(bs->wo, v3(-wi.x, -wi.y, wi.z)) > 1.f - 1e-5f;
    }
    sw->depth_at_sample = next->depth;
}

static void shadow_task(void *user, size_t tile, int thread)
{
    boundary_job *job = user;
    const sensor *s = job->fa->s;
    const pbdr_scene *sc = job->sc;
    path_counters cnt = {0};
    uint64_t nonfinite = 0, dropped = 0;
    int x0, y0, x1, y1;
    film_tile_bounds(&job->fa->lay, tile, &x0, &y0, &x1, &y1);
    float film_scale = (float)job->fa->spp / (float)job->shadow_spp;
    shadow_walk walk = {.job = job, .cnt = &cnt};
    moving_prepare(&walk.mv, sc);
    const medium *camera_medium = sc->integrator.type == INTEGRATOR_VOLPATH ? s->medium : NULL;
    for (int py = y0; py < y1; py++)
        for (int px = x0; px < x1; px++) {
            uint64_t pixel = film_pixel_index(s, px, py);
            for (int k = job->shadow_first; k < job->shadow_end; k++) {
                rng r = rng_for_path(job->opt->seed ^ 0x13198a2e03707344ull, pixel, (uint64_t)k);
                float fx = film_sample_position(px, rng_next(&r)), fy = film_sample_position(py, rng_next(&r));
                vec3 A = film_adjoint_at(job->fa, fx, fy);
                if (visblack(A))
                    continue;
                camera_ray cr = camera_generate_ray(s, fx, fy);
                path_state st = path_state_camera(camera_medium, cr.o, cr.d, cr.tmin, cr.tmax);
                walk.vertices = walk.segments = walk.crossings = walk.depth_at_sample = 0;
                walk.nonfinite = walk.dropped = 0;
                walk.st = &st;
                walk.A = vscale(A, film_scale);
                walk.pixel = pixel;
                walk.sample = (uint64_t)k;
                walk.camera_chain = 1;
                walk.chain_lobes = walk.chain_mirrored = 0;
                walk.film_x = fx, walk.film_y = fy;
                moving_begin(&walk.mv, cr.o, 0.f, &walk.nonfinite);
                walk.mv.track_only = 1;
                medium_events mev = {.user = &walk, .flight = shadow_flight};
                path_events ev = {.user = &walk, .segment_end = shadow_segment_end,
                                  .bsdf_sampled = shadow_bsdf_sampled, .flight = &mev,
                                  .medium_segment = shadow_medium_segment};
                path_walk(&job->carrier, &st, &r, &cnt, &ev, NULL);
                nonfinite += walk.nonfinite;
                dropped += walk.dropped + walk.mv.dropped;
            }
        }
    atomic_fetch_add(&job->rays, cnt.rays + cnt.shadow_rays);
    atomic_fetch_add(&job->nonfinite, nonfinite);
    atomic_fetch_add(&job->dropped, dropped);
    (void)thread;
}

/* ---------------------------------------------- shadows of delta lights
 *
 * A point light's shadow outline on a receiver is where the plane through the
 * light and an outline edge meets the surface; the camera sees it as a curve
 * on the film, and the boundary integral over the film becomes one over the
 * edge. Edge point P = V0 + s e (e = V1 - V0) maps to the receiver point x
 * the light's ray past P lands on: x = L + lambda (P - L), lambda =
 * |x - L| / |P - L| (a directional light: x = P + t d, lambda = 1). Moving
 * P by dP moves the plane at x by lambda m.dP along its unit normal m, so
 * the outline crosses the surface at lambda m.dP / |m_t| (m_t: m projected
 * onto the tangent plane), and the outline's length per unit s is |dx/ds|,
 * dx/ds = lambda (e - (e.n / r.n) r), r the light's direction at P. The
 * film area it sweeps is the surface area times the film's pixels per unit
 * area at x, J = k^2 cos_x / (cos^3 theta dist^2) (k: pixels per unit of the
 * image plane, theta: the ray's angle to the optical axis); what it sweeps
 * is the light's direct contribution towards the camera, D = f Le (f with
 * its cosine), gained where the shadow recedes. Per edge sample (pmf p):
 *     dG/dP = spp (A . D) side J lambda |dx/ds| / (|m_t| p) m,
 * shared by V0 and V1 as 1 - s and s; side = +1 when the mesh, and so its
 * shadow, lies on m's side of the plane. Media along the way: the camera's
 * medium on both legs. A moving receiver: x, sliding along its camera ray,
 * crosses the fixed plane by m . dx, the plane moving by -m . dx relative
 * to it, so x takes -dG/dP / lambda; the fixed meshes' outlines are
 * sampled too (a second pass) for the shadows they cast on moving
 * receivers. */

typedef struct delta_light {
    const emitter *e;
    edge_table edges;
    size_t samples, first, end; /* as for primary samples */
    uint64_t seed;
} delta_light;

/* The direction a delta light's rays travel at P (a point light: from it). */
static int delta_ray(const emitter *l, vec3 P, vec3 *r, float *dist)
{
    if (l->type == EMITTER_DIRECTIONAL) {
        *r = vnormalize(l->direction);
        *dist = INFINITY;
        return visfinite(*r);
    }
    vec3 t = vsub(P, l->position);
    *dist = vlen(t);
    if (!(*dist > 0.f))
        return 0;
    *r = vscale(t, 1.f / *dist);
    return 1;
}

static float weigh_delta(const shape *sh, size_t k, const void *user, edge_ref *er)
{
    const emitter *l = user;
    vec3 a, b, r;
    float dist;
    mesh_edge_points(sh, k, &a, &b);
    if (!delta_ray(l, vscale(vadd(a, b), 0.5f), &r, &dist))
        return 0.f;
    int side;
    if (!mesh_edge_is_shadow_outline(sh, k, vneg(r), vcross(vsub(b, a), r), &side))
        return 0.f;
    (void)er;
    return vlen(vsub(b, a));
}

/* How the camera sees a receiver point x: straight (mirror NULL), or
 * through one reflection off a planar mirror, as if from the camera
 * mirrored in its plane. The film position, the direction wc from x
 * towards what sees it, the unfolded distance D, the ray's cosine to the
 * optical axis, the mirror's reflection coefficient R and the media's
 * transmittance on the way (0: not seen). */
typedef struct film_view {
    float fx, fy, cos_t, D;
    vec3 wc, R, T;
    surface_hit mh;   /* the mirror's point */
    vec3 wi_l, wo_l;  /* the reflection there, in its shading frame (towards the camera, towards x) */
} film_view;

static int film_view_find(const boundary_job *job, const surface_hit *x, const shape *mirror, film_view *fv, rng *r,
                          path_counters *cnt)
{
    const sensor *s = job->fa->s;
    const pbdr_scene *sc = job->sc;
    vec3 c = s->cam_o;
    fv->R = v3s(1.f);
    if (!mirror) {
        vec3 lc = mat4_point(&job->to_camera, x->p);
        if (!(lc.z > s->near_clip) || !(lc.z < s->far_clip))
            return 0;
        camera_local_to_film(s, lc, &fv->fx, &fv->fy);
        vec3 to_cam = vsub(c, x->p);
        fv->D = vlen(to_cam);
        fv->wc = vscale(to_cam, 1.f / fv->D);
        fv->cos_t = lc.z / vlen(lc);
        vec3 xo = surface_offset(x, fv->wc);
        fv->T = path_transmittance(sc, s->medium, xo, fv->wc, vlen(vsub(c, xo)), r, cnt);
        return !visblack(fv->T);
    }
    const float *p0 = mirror->positions;
    vec3 q = v3(p0[0], p0[1], p0[2]), n = vnormalize(face_normal_of(mirror, 0));
    float hc = vdot(n, vsub(c, q)), hx = vdot(n, vsub(x->p, q));
    if (!(hc * hx > 0.f) || !visfinite(n))
        return 0; /* x and the camera on opposite sides of the mirror's plane */
    vec3 to = vsub(vsub(c, vscale(n, 2.f * hc)), x->p);
    fv->D = vlen(to);
    fv->wc = vscale(to, 1.f / fv->D);
    /* from x towards the mirrored camera: the mirror must be met first (past null surfaces) */
    vec3 o = surface_offset(x, fv->wc);
    surface_hit *h = &fv->mh;
    int found = 0;
    for (int pass = 0; pass < 16; pass++) {
        cnt->rays++;
        if (!scene_intersect(sc, o, fv->wc, 0.f, INFINITY, h))
            break;
        if (sc->integrator.type == INTEGRATOR_VOLPATH && h->shape->bsdf->type == BSDF_NULL) {
            o = surface_offset(h, fv->wc);
            continue;
        }
        found = h->shape == mirror && !h->instance;
        break;
    }
    if (!found)
        return 0;
    vec3 lc = mat4_point(&job->to_camera, h->p);
    if (!(lc.z > s->near_clip) || !(lc.z < s->far_clip))
        return 0;
    camera_local_to_film(s, lc, &fv->fx, &fv->fy);
    fv->cos_t = lc.z / vlen(lc);
    vec3 wcam = vnormalize(vsub(c, h->p));
    fv->wi_l = frame_to_local(&h->sh, wcam);
    fv->wo_l = frame_to_local(&h->sh, vneg(fv->wc));
    bsdf_sample bs = {.wo = fv->wo_l, .delta = 1, .eta = 1.f};
    fv->R = bsdf_sample_value(mirror->bsdf, h, fv->wi_l, &bs);
    if (visblack(fv->R) || !visfinite(fv->R))
        return 0;
    vec3 xo = surface_offset(x, fv->wc), ho = surface_offset(h, wcam);
    fv->T = path_transmittance(sc, s->medium, xo, fv->wc, vlen(vsub(h->p, xo)) * (1.f - 1e-4f), r, cnt);
    if (!visblack(fv->T))
        fv->T = vmul(fv->T, path_transmittance(sc, s->medium, ho, wcam, vlen(vsub(c, ho)), r, cnt));
    return !visblack(fv->T);
}

static void delta_shadow_task(void *user, size_t task, int thread)
{
    boundary_job *job = user;
    const delta_light *dl = job->delta;
    const emitter *l = dl->e;
    const sensor *s = job->fa->s;
    const pbdr_scene *sc = job->sc;
    const film_layout *lay = &job->fa->lay;
    path_counters cnt = {0};
    uint64_t nonfinite = 0, dropped = 0;
    const float k = (float)s->width / (2.f * s->tan_half_x); /* pixels per unit of the image plane */
    size_t first = dl->first + task * job->chunk, last = first + job->chunk;
    if (last > dl->end)
        last = dl->end;
    moving_path mv; /* the chain camera -> mirror -> x, for the motion of x behind a mirror */
    moving_prepare(&mv, sc);
    for (size_t i = first; i < last; i++) {
        rng r = rng_seed(dl->seed, (uint64_t)i);
        float u = (float)(((double)i + (double)rng_next(&r)) / (double)dl->samples); /* stratified, as primary */
        u = minf(u, 0x1.fffffep-1f);
        size_t pick = distrib1d_sample(&dl->edges.pick, u, &u);
        const edge_ref *er = &dl->edges.items[pick];
        const shape *sh = &sc->shapes[er->shape];
        outline_point op;
        if (!outline_point_find(sc, l, sh, er->edge, u, s->medium, &r, &cnt, &op))
            continue;
        const surface_hit x = op.x;
        const bsdf *bx = x.shape->bsdf;
        vec3 rd = op.rd, m = op.m, e = op.e, Pl = op.Pl;
        int side = op.side, positional = l->type != EMITTER_DIRECTIONAL;
        float dist_lp = op.dist_lp;
        /* what the light sends to x (a point light's intensity / dist^2, a
         * spot's falloff, a projector's image) */
        emitter_sample ls;
        if (!emitter_sample_delta(l, x.p, &ls))
            continue;
        float dist_xl = positional ? ls.dist : 1.f;
        vec3 Le = vscale(ls.weight, l->select_pdf), wl = vneg(rd);
        vec3 n = x.ng;
        float rn = vdot(rd, n), mn = vdot(m, n), mt = sqrtf(maxf(0.f, 1.f - mn * mn));
        if (!(fabsf(rn) > 1e-6f) || !(mt > 1e-6f))
            continue; /* the light grazes the receiver, or the outline runs along the light's rays */
        float lambda = positional ? dist_xl / dist_lp : 1.f;
        float dxds = lambda * vlen(vsub(e, vscale(rd, vdot(e, n) / rn)));
        /* media between the edge and x */
        vec3 T = op.T;
        if (s->medium)
            T = vmul(T, path_transmittance(sc, s->medium, Pl, rd, x.t, &r, &cnt));
        if (visblack(T))
            continue;
        /* Seen by the camera, and in each planar mirror. */
        for (size_t v = 0; v <= job->mirror_count; v++) {
            const shape *mirror = v ? &sc->shapes[job->mirrors[v - 1]] : NULL;
            if (mirror == x.shape)
                continue;
            film_view fv;
            if (!film_view_find(job, &x, mirror, &fv, &r, &cnt))
                continue;
            if (!(fv.fx >= (float)lay->sample_x0 && fv.fx < (float)(lay->sample_x0 + lay->sample_w) &&
                  fv.fy >= (float)lay->sample_y0 && fv.fy < (float)(lay->sample_y0 + lay->sample_h)))
                continue;
            vec3 A = film_adjoint_at(job->fa, fv.fx, fv.fy);
            if (visblack(A))
                continue;
            vec3 f = bsdf_eval(bx, &x, frame_to_local(&x.sh, fv.wc), frame_to_local(&x.sh, wl));
            float AD = vdot(A, vmul(vmul(vmul(f, Le), vmul(T, fv.T)), fv.R));
            if (AD == 0.f)
                continue;
            float J = k * k * fabsf(vdot(n, fv.wc)) / (fv.cos_t * fv.cos_t * fv.cos_t * fv.D * fv.D);
            float w = (float)job->fa->spp * AD * (float)side * J * lambda * dxds /
                      (mt * dl->edges.pick.pmf[pick] * (float)dl->samples);
            if (!isfinite(w)) {
                nonfinite++;
                continue;
            }
            if (sh->grad_positions)
                scatter_edge_vertices(sh, er->edge, vscale(m, w * (1.f - u)), vscale(m, w * u), &nonfinite);
            /* A moving receiver: x slides along the ray that sees it, and the
             * plane through the light and the edge stays, so x crossing it by
             * m . dx is the plane moving by -m . dx there (the edge's motion
             * moves it by lambda m . dP). Behind a mirror x moves with the
             * mirror too: the interior term's chain pulls that back. */
            if (!mirror) {
                if (hit_moves(&x))
                    scatter_mesh_point_sliding(&x, vscale(fv.wc, -1.f), vscale(m, -w / lambda), &nonfinite);
            } else if (hit_moves(&x) || hit_moves(&fv.mh)) {
                moving_begin(&mv, s->cam_o, 0.f, &nonfinite);
                mv.track_only = 1;
                path_state ps = path_state_camera(NULL, s->cam_o, vnormalize(vsub(fv.mh.p, s->cam_o)), 0.f, INFINITY);
                moving_segment_end(&mv, &fv.mh, &ps, v3s(0.f));
                bsdf_sample bs = {.wo = fv.wo_l, .delta = 1, .eta = 1.f};
                moving_sampled(&mv, mirror->bsdf, fv.wi_l, &bs);
                ps.d = vneg(fv.wc);
                moving_segment_end(&mv, &x, &ps, v3s(0.f));
                moving_newest_grad(&mv, vscale(m, -w / lambda));
                dropped += mv.dropped;
            }
        }
    }
    atomic_fetch_add(&job->rays, cnt.rays + cnt.shadow_rays);
    atomic_fetch_add(&job->nonfinite, nonfinite);
    atomic_fetch_add(&job->dropped, dropped);
    (void)thread;
}

static int is_delta_light(const emitter *l)
{
    return l->type == EMITTER_POINT || l->type == EMITTER_SPOT || l->type == EMITTER_PROJECTOR ||
           l->type == EMITTER_DIRECTIONAL;
}

/* The delta-light term: spp edge samples per sampled pixel, shared among the
 * point, spot, projector and directional lights. */
static pbdr_status delta_shadows(pbdr_context *ctx, boundary_job *job, int spp, int first, int count,
                                 size_t *samples_out)
{
    const pbdr_scene *sc = job->sc;
    const film_adjoint *fa = job->fa;
    size_t lights = 0;
    for (size_t j = 0; j < sc->emitter_count; j++)
        lights += is_delta_light(sc->emitters[j]);
    const int max_depth = sc->integrator.max_depth;
    if (!lights || (max_depth >= 0 && max_depth <= 1)) /* no direct light reaches the camera */
        return PBDR_OK;
    if (!mat4_inverse(&fa->s->to_world, &job->to_camera))
        return pbdr_fail(ctx, PBDR_ERROR_INVALID_ARGUMENT, "sensor '%s': singular to_world", fa->s->id);
    pbdr_status st = PBDR_OK;
    /* The planar mirrors: a hard shadow seen in one needs max_depth to let
     * the light reach the camera past one more vertex. */
    size_t mirrors = job->mirror_count;
    if (max_depth >= 0 && max_depth < 3)
        job->mirror_count = 0;
    for (size_t j = 0; j < sc->emitter_count && st == PBDR_OK; j++) {
        const emitter *l = sc->emitters[j];
        if (!is_delta_light(l))
            continue;
        /* The moving meshes' outlines (their shadows move), then the fixed
         * meshes' (their shadows move over moving receivers). */
        for (int which = EDGES_MOVING; which <= EDGES_FIXED && st == PBDR_OK; which += EDGES_FIXED - EDGES_MOVING) {
            delta_light dl = {.e = l, .seed = job->opt->seed ^ 0xa4093822299f31d0ull ^
                                              (0x9e3779b97f4a7c15ull * (2 * j + 1 + (size_t)(which == EDGES_FIXED)))};
            st = edge_table_build(ctx, sc, weigh_delta, l, which, &dl.edges);
            if (st == PBDR_OK && dl.edges.count) {
                dl.samples = (size_t)spp * (size_t)fa->lay.sample_w * (size_t)fa->lay.sample_h / lights + 1;
                dl.first = dl.samples * (size_t)first / (size_t)fa->spp;
                dl.end = dl.samples * (size_t)(first + count) / (size_t)fa->spp;
                job->delta = &dl;
                size_t n = dl.end - dl.first;
                st = parallel_for(ctx, ctx->threads, (n + job->chunk - 1) / job->chunk, delta_shadow_task, job);
                *samples_out += n;
            }
            edge_table_free(&dl.edges);
        }
    }
    job->mirror_count = mirrors;
    return st;
}

pbdr_status boundary_render(pbdr_context *ctx, const pbdr_scene *sc, const adjoint_options *opt,
                            const film_adjoint *fa, int first, int count, boundary_stats *stats)
{
    struct timespec t0, t1;
    clock_gettime(CLOCK_MONOTONIC, &t0);
    memset(stats, 0, sizeof *stats);
    pbdr_status st = PBDR_OK;
    for (size_t i = 0; i < sc->shape_count && st == PBDR_OK; i++)
        if (sc->shapes[i].grad_positions)
            st = mesh_edges_ensure(ctx, &((pbdr_scene *)sc)->shapes[i]);
    if (st != PBDR_OK)
        return st;
    boundary_job job;
    memset(&job, 0, sizeof job);
    job.sc = sc;
    job.opt = opt;
    job.fa = fa;
    job.chunk = 4096;
    int spp = opt->boundary_spp > 0 ? opt->boundary_spp : fa->spp;
    if ((st = primary_table(ctx, sc, fa, &job.primary)) == PBDR_OK && job.primary.count) {
        primary_view pv = {.edges = &job.primary, .vs = fa->s, .salt = 0x243f6a8885a308d3ull,
                           .samples = (size_t)spp * (size_t)fa->lay.sample_w * (size_t)fa->lay.sample_h};
        st = primary_run(ctx, &job, &pv, first, count, &stats->primary_samples);
    }
    /* Edges of fixed meshes move relative to shading points on moving ones. */
    int fixed_meshes = 0;
    for (size_t i = 0; i < sc->shape_count && st == PBDR_OK; i++) {
        const shape *sh = &sc->shapes[i];
        if (sh->type == SHAPE_MESH && sh->grad_positions && sh->emitter)
            job.light_moves = 1;
        if (sh->type == SHAPE_MESH && !sh->grad_positions) {
            fixed_meshes = 1;
            st = mesh_edges_ensure(ctx, &((pbdr_scene *)sc)->shapes[i]);
        }
    }
    /* Planar mirrors: what the camera sees in them (primary_mirrors), and
     * the hard shadows seen there (delta_shadows). */
    if (st == PBDR_OK && (sc->integrator.max_depth < 0 || sc->integrator.max_depth >= 2) &&
        sc->integrator.type != INTEGRATOR_DIRECT) {
        for (size_t i = 0; i < sc->shape_count; i++)
            job.mirror_count += planar_mirror(&sc->shapes[i]) && sc->shapes[i].face_count;
        if (job.mirror_count && !(job.mirrors = malloc(job.mirror_count * sizeof *job.mirrors)))
            st = pbdr_fail(ctx, PBDR_ERROR_OUT_OF_MEMORY, "boundary: out of memory");
        job.mirror_count = 0;
        for (size_t i = 0; i < sc->shape_count && st == PBDR_OK; i++)
            if (planar_mirror(&sc->shapes[i]) && sc->shapes[i].face_count)
                job.mirrors[job.mirror_count++] = (uint32_t)i;
        if (st == PBDR_OK && job.mirror_count)
            st = primary_mirrors(ctx, &job, (size_t)spp * (size_t)fa->lay.sample_w * (size_t)fa->lay.sample_h, first,
                                 count, &stats->primary_samples);
    }
    if (st == PBDR_OK)
        st = shadow_table(ctx, sc, 0, &job.shadow);
    /* (only shading points on moving meshes, or under a moving light, take them) */
    if (st == PBDR_OK && fixed_meshes && (job.shadow.count || job.light_moves))
        st = shadow_table(ctx, sc, 1, &job.shadow_all);
    const char *media_env = getenv("PBDR_BOUNDARY_MEDIA");
    job.media_terms = !(media_env && strcmp(media_env, "0") == 0);
    /* Delta lights' outlines for the vertices past the first (whose light
     * x gathers from v's next vertex: at least three segments). */
    const int max_depth = sc->integrator.max_depth;
    size_t delta_count = 0;
    for (size_t j = 0; j < sc->emitter_count; j++)
        delta_count += is_delta_light(sc->emitters[j]);
    if (st == PBDR_OK && delta_count && (max_depth < 0 || max_depth >= 2) &&
        sc->integrator.type != INTEGRATOR_DIRECT) {
        job.delta_tables = calloc(delta_count, sizeof *job.delta_tables);
        if (!job.delta_tables)
            st = pbdr_fail(ctx, PBDR_ERROR_OUT_OF_MEMORY, "boundary: out of memory");
        for (size_t j = 0; j < sc->emitter_count && st == PBDR_OK; j++) {
            const emitter *l = sc->emitters[j];
            if (!is_delta_light(l))
                continue;
            delta_tables *dt = &job.delta_tables[job.delta_table_count++];
            dt->e = l;
            st = edge_table_build(ctx, sc, weigh_delta, l, EDGES_MOVING, &dt->moving);
            if (st == PBDR_OK)
                st = edge_table_build(ctx, sc, weigh_delta, l, EDGES_FIXED, &dt->fixed);
        }
    }
    job.interfaces = job.media_terms && interface_scene_moves(sc);
    if (st == PBDR_OK && (job.shadow.count || job.shadow_all.count || job.interfaces)) {
        job.shadow_spp = spp;
        /* The carrier walk finds the same vertices as the interior pass's
         * paths (same BSDF sampling and Russian roulette), but its light is
         * not used: no emitter samples, and no segment past the last vertex
         * whose light may count (depth + 1 < max_depth, shadow_vertex). */
        memcpy(&job.carrier, sc, sizeof *sc);
        job.carrier.integrator.emitter_samples = 0;
        if (sc->integrator.type == INTEGRATOR_DIRECT)
            job.carrier.integrator.max_depth = 1;
        else if (sc->integrator.max_depth > 0 && !job.interfaces)
            job.carrier.integrator.max_depth = sc->integrator.max_depth - 1;
        /* (a moving interface's term is taken on every segment, the one
         * into the last vertex too) */
        job.shadow_first = (int)((int64_t)spp * first / fa->spp);
        job.shadow_end = (int)((int64_t)spp * (first + count) / fa->spp);
        st = parallel_for(ctx, ctx->threads, (size_t)fa->lay.tiles_x * fa->lay.tiles_y, shadow_task, &job);
        stats->shadow_samples =
            (size_t)(job.shadow_end - job.shadow_first) * (size_t)fa->lay.sample_w * (size_t)fa->lay.sample_h;
    }
    job.chunk = 4096;
    if (st == PBDR_OK)
        st = delta_shadows(ctx, &job, spp, first, count, &stats->delta_samples);
    edge_table_free(&job.primary);
    edge_table_free(&job.shadow);
    edge_table_free(&job.shadow_all);
    for (size_t j = 0; j < job.delta_table_count; j++) {
        edge_table_free(&job.delta_tables[j].moving);
        edge_table_free(&job.delta_tables[j].fixed);
    }
    free(job.delta_tables);
    free(job.mirrors);
    clock_gettime(CLOCK_MONOTONIC, &t1);
    stats->seconds = (double)(t1.tv_sec - t0.tv_sec) + 1e-9 * (double)(t1.tv_nsec - t0.tv_nsec);
    stats->rays = atomic_load(&job.rays);
    stats->nonfinite = atomic_load(&job.nonfinite);
    stats->dropped = atomic_load(&job.dropped);
    return st;
}

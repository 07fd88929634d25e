/* Mesh edge topology: every pair of (welded) vertices the index buffer
 * connects, with the one or two faces that share it. */
#include <stdlib.h>
#include <string.h>

#include "edges.h"

typedef struct half_edge {
    uint32_t a, b;       /* welded endpoints, a < b */
    uint32_t face;
    uint32_t va, vb;     /* the face's own vertex indices at a and b */
} half_edge;

static int half_edge_order(const void *x, const void *y)
{
    const half_edge *p = x, *q = y;
    if (p->a != q->a)
        return p->a < q->a ? -1 : 1;
    if (p->b != q->b)
        return p->b < q->b ? -1 : 1;
    return p->face < q->face ? -1 : p->face > q->face;
}

typedef struct weld_key {
    float p[3];
    uint32_t index;
} weld_key;

static int weld_order(const void *x, const void *y)
{
    const weld_key *p = x, *q = y;
    for (int k = 0; k < 3; k++)
        if (p->p[k] != q->p[k])
            return p->p[k] < q->p[k] ? -1 : 1;
    return p->index < q->index ? -1 : p->index > q->index;
}

/* weld[i]: the smallest index of a vertex at vertex i's position. */
static uint32_t *weld_vertices(const shape *s)
{
    size_t n = s->vertex_count;
    weld_key *keys = malloc(n * sizeof *keys);
    uint32_t *weld = malloc(n * sizeof *weld);
    if (!keys || !weld) {
        free(keys);
        free(weld);
        return NULL;
    }
    for (size_t i = 0; i < n; i++) {
        memcpy(keys[i].p, s->positions + 3 * i, sizeof keys[i].p);
        keys[i].index = (uint32_t)i;
    }
    qsort(keys, n, sizeof *keys, weld_order);
    for (size_t i = 0; i < n;) {
        size_t j = i;
        while (j < n && memcmp(keys[j].p, keys[i].p, sizeof keys[i].p) == 0)
            weld[keys[j++].index] = keys[i].index; /* sorted by index within equal positions */
        i = j;
    }
    free(keys);
    return weld;
}

pbdr_status mesh_edges_ensure(pbdr_context *ctx, shape *s)
{
    if (s->edges)
        return PBDR_OK;
    size_t n = 3 * s->face_count;
    half_edge *h = malloc(n * sizeof *h);
    mesh_edges *e = calloc(1, sizeof *e);
    uint32_t *weld = weld_vertices(s);
    if (!h || !e || !weld) {
        free(h);
        free(e);
        free(weld);
        return pbdr_fail(ctx, PBDR_ERROR_OUT_OF_MEMORY, "shape '%s': out of memory for its edges", s->id);
    }
    for (size_t f = 0; f < s->face_count; f++)
        for (int k = 0; k < 3; k++) {
            uint32_t va = s->indices[3 * f + k], vb = s->indices[3 * f + (k + 1) % 3];
            uint32_t a = weld[va], b = weld[vb];
            h[3 * f + k] = a < b ? (half_edge){a, b, (uint32_t)f, va, vb} : (half_edge){b, a, (uint32_t)f, vb, va};
        }
    free(weld);
    qsort(h, n, sizeof *h, half_edge_order);
    e->vertex = malloc(4 * n * sizeof *e->vertex);
    e->face = malloc(2 * n * sizeof *e->face);
    if (!e->vertex || !e->face) {
        free(h);
        mesh_edges_free(e);
        return pbdr_fail(ctx, PBDR_ERROR_OUT_OF_MEMORY, "shape '%s': out of memory for its edges", s->id);
    }
    for (size_t i = 0; i < n;) {
        if (h[i].a == h[i].b) { /* a degenerate face's collapsed edge bounds nothing */
            i++;
            continue;
        }
        size_t k = e->count++;
        int paired = i + 1 < n && h[i + 1].a == h[i].a && h[i + 1].b == h[i].b;
        const half_edge *g = &h[i + (paired ? 1 : 0)];
        uint32_t *v = e->vertex + 4 * k;
        v[0] = h[i].va, v[1] = h[i].vb, v[2] = g->va, v[3] = g->vb;
        e->face[2 * k] = h[i].face;
        e->face[2 * k + 1] = paired ? g->face : EDGE_NO_FACE;
        i += paired ? 2 : 1;
    }
    free(h);
    e->vertex_face_start = calloc(s->vertex_count + 1, sizeof(uint32_t));
    e->vertex_faces = malloc(3 * s->face_count * sizeof(uint32_t));
    uint32_t *fill = calloc(s->vertex_count, sizeof(uint32_t));
    if (!e->vertex_face_start || !e->vertex_faces || !fill) {
        free(fill);
        mesh_edges_free(e);
        return pbdr_fail(ctx, PBDR_ERROR_OUT_OF_MEMORY, "shape '%s': out of memory for its edges", s->id);
    }
    for (size_t i = 0; i < 3 * s->face_count; i++)
        e->vertex_face_start[s->indices[i] + 1]++;
    for (size_t v = 0; v < s->vertex_count; v++)
        e->vertex_face_start[v + 1] += e->vertex_face_start[v];
    for (size_t f = 0; f < s->face_count; f++)
        for (int k = 0; k < 3; k++) {
            uint32_t v = s->indices[3 * f + k];
            e->vertex_faces[e->vertex_face_start[v] + fill[v]++] = (uint32_t)f;
        }
    free(fill);
    s->edges = e;
    return PBDR_OK;
}

void mesh_edges_free(mesh_edges *e)
{
    if (!e)
        return;
    free(e->vertex);
    free(e->face);
    free(e->vertex_face_start);
    free(e->vertex_faces);
    free(e);
}

/* The unnormalised geometric normal of face f. */
static vec3 face_normal(const shape *s, uint32_t f)
{
    const uint32_t *t = s->indices + 3 * (size_t)f;
    const float *p0 = s->positions + 3 * (size_t)t[0], *p1 = s->positions + 3 * (size_t)t[1],
                *p2 = s->positions + 3 * (size_t)t[2];
    vec3 a = v3(p0[0], p0[1], p0[2]);
    return vcross(vsub(v3(p1[0], p1[1], p1[2]), a), vsub(v3(p2[0], p2[1], p2[2]), a));
}

static int same_normal(const shape *s, uint32_t i, uint32_t j)
{
    return i == j || memcmp(s->normals + 3 * (size_t)i, s->normals + 3 * (size_t)j, 3 * sizeof(float)) == 0;
}

static int same_floats(const float *a, const float *b, int n) { return memcmp(a, b, (size_t)n * sizeof(float)) == 0; }

static int same_vector(vec3 a, vec3 b)
{
    float scale = maxf(vlen(a), vlen(b));
    return vlen(vsub(a, b)) <= 1e-5f * scale;
}

/* Whether what the surface shows can jump across interior edge k where the
 * surface itself is continuous (beyond the shading normals): the two faces'
 * copies of the edge's vertices carry different uvs or vertex attributes,
 * the faces' attributes differ, the mesh has no uvs and its BSDF looks
 * something up by uv, or the mesh's BSDF sees its tangent frame
 * and the faces' tangents differ (dp/du is one per triangle: on a curved
 * mesh an anisotropic highlight, a normal or a bump map turns at every
 * edge). The camera vertex slides across such an edge as the mesh moves:
 * the primary boundary term takes the jump, the interior term cannot. */
static int shading_jumps(const shape *s, size_t k)
{
    const mesh_edges *e = s->edges;
    const uint32_t *v = e->vertex + 4 * k, f0 = e->face[2 * k], f1 = e->face[2 * k + 1];
    int split = v[0] != v[2] || v[1] != v[3];
    /* Without uvs a hit's uv is its triangle's barycentrics: a uv lookup
     * restarts at every edge. */
    if (!s->uvs && s->bsdf && bsdf_reads_uv(s->bsdf))
        return 1;
    if (split && s->uvs &&
        (!same_floats(s->uvs + 2 * (size_t)v[0], s->uvs + 2 * (size_t)v[2], 2) ||
         !same_floats(s->uvs + 2 * (size_t)v[1], s->uvs + 2 * (size_t)v[3], 2)))
        return 1;
    for (size_t i = 0; i < s->attribute_count; i++) {
        const mesh_attribute *a = &s->attributes[i];
        int c = a->channels;
        if (mesh_attribute_is_face(a)) {
            if (!same_floats(a->data + (size_t)c * f0, a->data + (size_t)c * f1, c))
                return 1;
        } else if (split && (!same_floats(a->data + (size_t)c * v[0], a->data + (size_t)c * v[2], c) ||
                             !same_floats(a->data + (size_t)c * v[1], a->data + (size_t)c * v[3], c))) {
            return 1;
        }
    }
    if (s->bsdf && bsdf_sees_tangent(s->bsdf)) {
        vec3 du0, dv0, du1, dv1;
        mesh_face_tangents(s, f0, &du0, &dv0);
        mesh_face_tangents(s, f1, &du1, &dv1);
        if (!same_vector(du0, du1) || !same_vector(dv0, dv1))
            return 1;
    }
    return 0;
}

int mesh_edge_is_discontinuity(const shape *s, size_t k, vec3 o)
{
    const mesh_edges *e = s->edges;
    uint32_t f1 = e->face[2 * k + 1];
    if (f1 == EDGE_NO_FACE)
        return 1;
    vec3 n0 = face_normal(s, e->face[2 * k]), n1 = face_normal(s, f1);
    vec3 a, b;
    mesh_edge_points(s, k, &a, &b);
    vec3 to_o = vsub(o, a);
    float d0 = vdot(n0, to_o), d1 = vdot(n1, to_o);
    if ((d0 > 0.f) != (d1 > 0.f))
        return 1;
    return mesh_edge_jumps_everywhere(s, k);
}

int mesh_edge_jumps_everywhere(const shape *s, size_t k)
{
    const mesh_edges *e = s->edges;
    uint32_t f1 = e->face[2 * k + 1];
    if (f1 == EDGE_NO_FACE)
        return 1;
    const uint32_t *v = e->vertex + 4 * k;
    if (s->normals) { /* shading normals are continuous where both faces interpolate the same ones */
        if (!same_normal(s, v[0], v[2]) || !same_normal(s, v[1], v[3]))
            return 1;
    } else {
        vec3 n0 = face_normal(s, e->face[2 * k]), n1 = face_normal(s, f1);
        float l0 = vlen(n0), l1 = vlen(n1);
        if (!(l0 > 0.f && l1 > 0.f) || vdot(n0, n1) < (1.f - 1e-6f) * l0 * l1)
            return 1;
    }
    return shading_jumps(s, k);
}

/* The vertex of face f that is not on edge k (face slot c: 0 or 1). */
static vec3 face_apex(const shape *s, size_t k, int c)
{
    const mesh_edges *e = s->edges;
    const uint32_t f = e->face[2 * k + c], *t = s->indices + 3 * (size_t)f, *v = e->vertex + 4 * k + 2 * c;
    uint32_t apex = t[0];
    for (int i = 0; i < 3; i++)
        if (t[i] != v[0] && t[i] != v[1])
            apex = t[i];
    const float *q = s->positions + 3 * (size_t)apex;
    return v3(q[0], q[1], q[2]);
}

int mesh_edge_is_shadow_outline(const shape *s, size_t k, vec3 to_light, vec3 m, int *side)
{
    const mesh_edges *e = s->edges;
    vec3 a, b;
    mesh_edge_points(s, k, &a, &b);
    float s0 = vdot(m, vsub(face_apex(s, k, 0), a));
    if (e->face[2 * k + 1] != EDGE_NO_FACE) {
        vec3 n0 = face_normal(s, e->face[2 * k]), n1 = face_normal(s, e->face[2 * k + 1]);
        if ((vdot(n0, to_light) > 0.f) == (vdot(n1, to_light) > 0.f))
            return 0;
        float s1 = vdot(m, vsub(face_apex(s, k, 1), a));
        if ((s0 > 0.f) != (s1 > 0.f)) /* the faces straddle the plane: no outline */
            return 0;
    }
    if (s0 == 0.f)
        return 0;
    *side = s0 > 0.f ? 1 : -1;
    return 1;
}

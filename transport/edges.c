/* Mesh edge topology: every (vertex pair) of the index buffer with the one
 * or two faces that share it. */
#include <stdlib.h>
#include <string.h>

#include "edges.h"

typedef struct half_edge {
    uint32_t a, b, face;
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

pbdr_status mesh_edges_ensure(pbdr_context *ctx, shape *s)
{
    if (s->edges)
        return PBDR_OK;
    size_t n = 3 * s->face_count;
    half_edge *h = malloc(n * sizeof *h);
    mesh_edges *e = calloc(1, sizeof *e);
    if (!h || !e) {
        free(h);
        free(e);
        return pbdr_fail(ctx, PBDR_ERROR_OUT_OF_MEMORY, "shape '%s': out of memory for its edges", s->id);
    }
    for (size_t f = 0; f < s->face_count; f++)
        for (int k = 0; k < 3; k++) {
            uint32_t a = s->indices[3 * f + k], b = s->indices[3 * f + (k + 1) % 3];
            h[3 * f + k] = (half_edge){a < b ? a : b, a < b ? b : a, (uint32_t)f};
        }
    qsort(h, n, sizeof *h, half_edge_order);
    e->vertex = malloc(2 * n * sizeof *e->vertex);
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
        e->vertex[2 * k] = h[i].a;
        e->vertex[2 * k + 1] = h[i].b;
        e->face[2 * k] = h[i].face;
        int paired = i + 1 < n && h[i + 1].a == h[i].a && h[i + 1].b == h[i].b;
        e->face[2 * k + 1] = paired ? h[i + 1].face : EDGE_NO_FACE;
        i += paired ? 2 : 1;
    }
    free(h);
    s->edges = e;
    return PBDR_OK;
}

void mesh_edges_free(mesh_edges *e)
{
    if (!e)
        return;
    free(e->vertex);
    free(e->face);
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
    if (s->normals)
        return 0; /* interpolated vertex normals: shading is continuous across the edge */
    float l0 = vlen(n0), l1 = vlen(n1);
    return !(l0 > 0.f && l1 > 0.f) || vdot(n0, n1) < (1.f - 1e-6f) * l0 * l1;
}

/* A hierarchy over mesh edges for the shadow boundary term (see edge_tree.h).
 *
 * Build: each item's midpoint gets a 30-bit Morton code within its shape's
 * bounds, the items of each shape are sorted by it (radix sort), and ranges
 * split top down: between shapes first (so a node holds one shape or whole
 * shapes, and the skipped shape's subtree weighs 0), then at the highest bit
 * in which the range's first and last codes differ (a linear BVH), or in the
 * middle where all codes agree. Leaves hold at most LEAF_SIZE edges. */
#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "edge_tree.h"
#include "transport/bsdf.h"
#include "transport/edges.h"

#define LEAF_SIZE 8
/* Radians the normal-cone tests keep clear of: the cones' own rounding
 * (angles from acosf, merged axes) and the silhouette test's. */
#define CONE_MARGIN 1e-3f
/* The least cosine factor a node or an edge above the tangent plane takes
 * (the bound is loose near the horizon; only culling needs to be exact). */
#define MIN_COSINE 0.05f

typedef struct et_node {
    float lo[3], hi[3];
    float axis[3], angle;    /* cone of the silhouette-only edges' face normals; angle < 0: none */
    float len_fixed, len_sil; /* lengths of the edges that jump from anywhere / only as silhouettes */
    uint32_t first, count;   /* items [first, first + count) in tree order */
    uint32_t right;          /* the right child (the left is the next node); 0: a leaf */
    uint32_t shape;          /* the one shape of its edges; UINT32_MAX: several */
} et_node;

struct edge_tree {
    const pbdr_scene *sc;
    et_node *nodes;
    size_t node_count, node_cap;
    size_t count;
    uint32_t *item;         /* tree position -> table item */
    uint32_t *shape, *edge; /* each tree position's shape and edge */
    uint32_t *pos;          /* table item -> tree position */
    uint32_t *code;         /* Morton codes in tree order (build only) */
};

typedef struct cone {
    vec3 axis;
    float angle; /* < 0: empty */
} cone;

/* The smallest cone found by merging (Conty Estevez and Kulla 2018's
 * union), widened a little for rounding. */
static cone cone_merge(cone a, cone b)
{
    if (b.angle < 0.f)
        return a;
    if (a.angle < 0.f)
        return b;
    if (b.angle > a.angle) {
        cone t = a;
        a = b, b = t;
    }
    float c = clampf(vdot(a.axis, b.axis), -1.f, 1.f), d = acosf(c);
    if (minf(d + b.angle, PI_F) <= a.angle)
        return a;
    float o = 0.5f * (a.angle + d + b.angle);
    if (o >= PI_F)
        return (cone){a.axis, PI_F};
    vec3 perp = vsub(b.axis, vscale(a.axis, c));
    float pl = vlen(perp);
    if (!(pl > 1e-6f)) /* axes (anti)parallel: keep a's axis, cover b */
        return (cone){a.axis, minf(PI_F, a.angle + d + b.angle + 1e-6f)};
    float r = o - a.angle;
    vec3 axis = vnormalize(vadd(vscale(a.axis, cosf(r)), vscale(perp, sinf(r) / pl)));
    return (cone){axis, minf(PI_F, o * (1.f + 1e-5f) + 1e-6f)};
}

/* The unnormalised geometric normal of face f (as transport/edges.c). */
static vec3 face_normal(const shape *s, uint32_t f)
{
    const uint32_t *t = s->indices + 3 * (size_t)f;
    const float *p0 = s->positions + 3 * (size_t)t[0], *p1 = s->positions + 3 * (size_t)t[1],
                *p2 = s->positions + 3 * (size_t)t[2];
    vec3 a = v3(p0[0], p0[1], p0[2]);
    return vcross(vsub(v3(p1[0], p1[1], p1[2]), a), vsub(v3(p2[0], p2[1], p2[2]), a));
}

static uint32_t spread_bits(uint32_t v) /* 10 bits to every third of 30 */
{
    v &= 0x3ffu;
    v = (v | (v << 16)) & 0x030000ffu;
    v = (v | (v << 8)) & 0x0300f00fu;
    v = (v | (v << 4)) & 0x030c30c3u;
    v = (v | (v << 2)) & 0x09249249u;
    return v;
}

static uint32_t morton(vec3 p, vec3 lo, vec3 scale)
{
    float c[3] = {(p.x - lo.x) * scale.x, (p.y - lo.y) * scale.y, (p.z - lo.z) * scale.z};
    uint32_t q[3];
    for (int i = 0; i < 3; i++)
        q[i] = c[i] > 0.f ? (uint32_t)minf(c[i], 1023.f) : 0u;
    return (spread_bits(q[0]) << 2) | (spread_bits(q[1]) << 1) | spread_bits(q[2]);
}

/* Sorts key[0..n) (code in the high half, item in the low) by code, stably. */
static void radix_sort(uint64_t *key, uint64_t *tmp, size_t n)
{
    for (int pass = 0; pass < 4; pass++) {
        int shift = 32 + 8 * pass;
        size_t count[257] = {0};
        for (size_t i = 0; i < n; i++)
            count[((key[i] >> shift) & 0xffu) + 1]++;
        for (int b = 0; b < 256; b++)
            count[b + 1] += count[b];
        for (size_t i = 0; i < n; i++)
            tmp[count[(key[i] >> shift) & 0xffu]++] = key[i];
        memcpy(key, tmp, n * sizeof *key);
    }
}

static void box_add(float *lo, float *hi, vec3 p)
{
    float q[3] = {p.x, p.y, p.z};
    for (int i = 0; i < 3; i++)
        lo[i] = minf(lo[i], q[i]), hi[i] = maxf(hi[i], q[i]);
}

static int build_leaf(edge_tree *t, et_node *nd)
{
    vec3 normals[2 * LEAF_SIZE], sum = v3s(0.f);
    int nn = 0;
    for (uint32_t i = nd->first; i < nd->first + nd->count; i++) {
        const shape *s = &t->sc->shapes[t->shape[i]];
        uint32_t k = t->edge[i];
        vec3 a, b;
        mesh_edge_points(s, k, &a, &b);
        box_add(nd->lo, nd->hi, a);
        box_add(nd->lo, nd->hi, b);
        float len = vlen(vsub(b, a));
        int fixed = mesh_edge_jumps_everywhere(s, k);
        vec3 n0 = v3s(0.f), n1 = v3s(0.f);
        if (!fixed) {
            n0 = face_normal(s, s->edges->face[2 * (size_t)k]);
            n1 = face_normal(s, s->edges->face[2 * (size_t)k + 1]);
            float l0 = vlen(n0), l1 = vlen(n1);
            /* A degenerate face has no side: count the edge everywhere. */
            if (!(l0 > 0.f) || !(l1 > 0.f) || !isfinite(l0) || !isfinite(l1))
                fixed = 1;
            else
                n0 = vscale(n0, 1.f / l0), n1 = vscale(n1, 1.f / l1);
        }
        if (fixed) {
            nd->len_fixed += len;
        } else {
            nd->len_sil += len;
            normals[nn++] = n0, normals[nn++] = n1;
            sum = vadd(sum, vadd(n0, n1));
        }
    }
    /* The cone about the normals' mean (one acosf, not a merge per normal). */
    cone c = {v3s(0.f), -1.f};
    float sl = vlen(sum);
    if (nn && sl > 1e-3f * (float)nn) {
        c.axis = vscale(sum, 1.f / sl);
        float least = 1.f;
        for (int i = 0; i < nn; i++)
            least = minf(least, vdot(c.axis, normals[i]));
        c.angle = minf(PI_F, acosf(clampf(least, -1.f, 1.f)) * (1.f + 1e-5f) + 1e-6f);
    } else if (nn) {
        c = (cone){normals[0], PI_F}; /* normals that cancel: every direction */
    }
    nd->axis[0] = c.axis.x, nd->axis[1] = c.axis.y, nd->axis[2] = c.axis.z, nd->angle = c.angle;
    for (int i = 0; i < 3; i++)
        if (!isfinite(nd->lo[i]) || !isfinite(nd->hi[i]))
            return 0;
    return 1;
}

/* The first position in [lo, hi) whose value is at least v (values sorted). */
static uint32_t lower_bound(const uint32_t *a, uint32_t lo, uint32_t hi, uint32_t v)
{
    while (lo < hi) {
        uint32_t mid = lo + (hi - lo) / 2;
        if (a[mid] < v)
            lo = mid + 1;
        else
            hi = mid;
    }
    return lo;
}

static uint32_t split_point(const edge_tree *t, uint32_t lo, uint32_t hi)
{
    uint32_t mid = lo + (hi - lo) / 2;
    if (t->shape[lo] != t->shape[hi - 1]) { /* the shape boundary nearest the middle */
        uint32_t s0 = lower_bound(t->shape, lo, hi, t->shape[mid]);
        uint32_t s1 = lower_bound(t->shape, lo, hi, t->shape[mid] + 1);
        if (s0 == lo)
            return s1;
        if (s1 == hi)
            return s0;
        return mid - s0 <= s1 - mid ? s0 : s1;
    }
    uint32_t a = t->code[lo], b = t->code[hi - 1];
    if (a == b)
        return mid;
    int bit = 31 - __builtin_clz(a ^ b);
    return lower_bound(t->code, lo, hi, ((a >> bit) | 1u) << bit);
}

/* Builds the subtree over [lo, hi); returns its index (UINT32_MAX: out of
 * memory or a non-finite vertex). */
static uint32_t build_node(edge_tree *t, uint32_t lo, uint32_t hi)
{
    if (t->node_count == t->node_cap) {
        size_t cap = t->node_cap ? 2 * t->node_cap : 64;
        et_node *n = realloc(t->nodes, cap * sizeof *n);
        if (!n)
            return UINT32_MAX;
        t->nodes = n, t->node_cap = cap;
    }
    uint32_t id = (uint32_t)t->node_count++;
    et_node nd = {{INFINITY, INFINITY, INFINITY}, {-INFINITY, -INFINITY, -INFINITY}, {0, 0, 0}, -1.f, 0, 0,
                  lo, hi - lo, 0, t->shape[lo] == t->shape[hi - 1] ? t->shape[lo] : UINT32_MAX};
    if (nd.shape != UINT32_MAX && hi - lo <= LEAF_SIZE) {
        if (!build_leaf(t, &nd))
            return UINT32_MAX;
        t->nodes[id] = nd;
        return id;
    }
    uint32_t s = split_point(t, lo, hi);
    uint32_t l = build_node(t, lo, s);
    if (l == UINT32_MAX)
        return UINT32_MAX;
    uint32_t r = build_node(t, s, hi);
    if (r == UINT32_MAX)
        return UINT32_MAX;
    const et_node *L = &t->nodes[l], *R = &t->nodes[r];
    for (int i = 0; i < 3; i++)
        nd.lo[i] = minf(L->lo[i], R->lo[i]), nd.hi[i] = maxf(L->hi[i], R->hi[i]);
    nd.len_fixed = L->len_fixed + R->len_fixed;
    nd.len_sil = L->len_sil + R->len_sil;
    cone c = cone_merge((cone){v3(L->axis[0], L->axis[1], L->axis[2]), L->angle},
                        (cone){v3(R->axis[0], R->axis[1], R->axis[2]), R->angle});
    nd.axis[0] = c.axis.x, nd.axis[1] = c.axis.y, nd.axis[2] = c.axis.z, nd.angle = c.angle;
    nd.right = r;
    t->nodes[id] = nd;
    return id;
}

void edge_tree_free(edge_tree *t)
{
    if (!t)
        return;
    free(t->nodes);
    free(t->item);
    free(t->shape);
    free(t->edge);
    free(t->pos);
    free(t->code);
    free(t);
}

pbdr_status edge_tree_build(pbdr_context *ctx, const pbdr_scene *sc, const void *items, size_t stride, size_t count,
                            edge_tree **out)
{
    *out = NULL;
    if (count >= UINT32_MAX / 2)
        return pbdr_fail(ctx, PBDR_ERROR_INVALID_ARGUMENT, "boundary: %zu edges are too many for the edge tree", count);
    edge_tree *t = calloc(1, sizeof *t);
    size_t n = count ? count : 1;
    uint64_t *key = malloc(n * sizeof *key), *tmp = malloc(n * sizeof *tmp);
    if (t) {
        t->sc = sc;
        t->count = count;
        t->item = malloc(n * sizeof *t->item);
        t->shape = malloc(n * sizeof *t->shape);
        t->edge = malloc(n * sizeof *t->edge);
        t->pos = malloc(n * sizeof *t->pos);
        t->code = malloc(n * sizeof *t->code);
    }
    if (!t || !key || !tmp || !t->item || !t->shape || !t->edge || !t->pos || !t->code) {
        free(key);
        free(tmp);
        edge_tree_free(t);
        return pbdr_fail(ctx, PBDR_ERROR_OUT_OF_MEMORY, "boundary: out of memory for the tree of %zu edges", count);
    }
    /* Each shape's run of items, sorted by the Morton code of the midpoints
     * within the run's bounds. */
    const char *base = items;
    for (size_t i = 0; i < count;) {
        uint32_t shape_i;
        memcpy(&shape_i, base + i * stride, sizeof shape_i);
        const shape *s = &sc->shapes[shape_i];
        size_t j = i;
        vec3 lo = v3s(INFINITY), hi = v3s(-INFINITY);
        for (; j < count; j++) {
            uint32_t ref[2];
            memcpy(ref, base + j * stride, sizeof ref);
            if (ref[0] != shape_i)
                break;
            vec3 a, b;
            mesh_edge_points(s, ref[1], &a, &b);
            vec3 m = vscale(vadd(a, b), 0.5f);
            lo = v3(minf(lo.x, m.x), minf(lo.y, m.y), minf(lo.z, m.z));
            hi = v3(maxf(hi.x, m.x), maxf(hi.y, m.y), maxf(hi.z, m.z));
        }
        vec3 ext = vsub(hi, lo);
        float e = maxf(ext.x, maxf(ext.y, ext.z));
        vec3 scale = v3s(e > 0.f && isfinite(e) ? 1024.f / e : 0.f);
        for (size_t k = i; k < j; k++) {
            uint32_t ref[2];
            memcpy(ref, base + k * stride, sizeof ref);
            vec3 a, b;
            mesh_edge_points(s, ref[1], &a, &b);
            key[k] = (uint64_t)morton(vscale(vadd(a, b), 0.5f), lo, scale) << 32 | (uint64_t)k;
        }
        radix_sort(key + i, tmp + i, j - i);
        for (size_t k = i; k < j; k++) {
            uint32_t item = (uint32_t)key[k], ref[2];
            memcpy(ref, base + (size_t)item * stride, sizeof ref);
            t->item[k] = item;
            t->shape[k] = ref[0];
            t->edge[k] = ref[1];
            t->code[k] = (uint32_t)(key[k] >> 32);
            t->pos[item] = (uint32_t)k;
        }
        i = j;
    }
    free(key);
    free(tmp);
    /* About 0.4 nodes per edge (leaves of 3-8 edges): one allocation. */
    t->node_cap = count / 2 + 64;
    t->nodes = malloc(t->node_cap * sizeof *t->nodes);
    if (!t->nodes)
        t->node_cap = 0;
    if (count && build_node(t, 0, (uint32_t)count) == UINT32_MAX) {
        edge_tree_free(t);
        return pbdr_fail(ctx, PBDR_ERROR_OUT_OF_MEMORY,
                         "boundary: out of memory for the tree of %zu edges (or a vertex is not finite)", count);
    }
    free(t->code);
    t->code = NULL;
    *out = t;
    return PBDR_OK;
}

size_t edge_tree_node_count(const edge_tree *t) { return t ? t->node_count : 0; }

vec3 edge_tree_side(const bsdf *b, const frame *sh, vec3 d)
{
    if (!b || (b->flags & (BSDF_FLAG_TRANSMISSION | BSDF_FLAG_NULL)))
        return v3s(0.f);
    switch (b->type) {
    /* These evaluate to 0 unless wi and wo both lie above the shading
     * frame's plane (transport/bsdf_*.c): wo on the viewer's side, or nothing. */
    case BSDF_DIFFUSE:
    case BSDF_PLASTIC:
    case BSDF_ROUGHPLASTIC:
    case BSDF_PPLASTIC:
    case BSDF_ROUGHCONDUCTOR:
        return vdot(d, sh->n) <= 0.f ? sh->n : vneg(sh->n);
    default:
        return v3s(0.f);
    }
}

/* A node's importance seen from x (edge_tree.h). */
static float node_importance(const et_node *nd, vec3 x, vec3 n, size_t skip)
{
    if (skip != SIZE_MAX && nd->shape == skip)
        return 0.f;
    vec3 lo = v3(nd->lo[0], nd->lo[1], nd->lo[2]), hi = v3(nd->hi[0], nd->hi[1], nd->hi[2]);
    vec3 c = vscale(vadd(lo, hi), 0.5f), h = vscale(vsub(hi, lo), 0.5f), v = vsub(c, x);
    float R = vlen(h), d2 = vdot(v, v), d = sqrtf(d2);
    float cosine = 1.f;
    if (n.x != 0.f || n.y != 0.f || n.z != 0.f) {
        /* the box's highest point over the tangent plane */
        float top = vdot(n, v) + fabsf(n.x) * h.x + fabsf(n.y) * h.y + fabsf(n.z) * h.z;
        if (top < -1e-6f * (d + R))
            return 0.f;
        if (d > R) { /* the largest cosine over the bounding sphere */
            float cb = vdot(n, v) / d, sb = R / d, ca = sqrtf(maxf(0.f, 1.f - sb * sb));
            if (cb < ca)
                cosine = maxf(MIN_COSINE, cb * ca + sqrtf(maxf(0.f, 1.f - cb * cb)) * sb);
        }
    }
    float len = nd->len_fixed;
    if (nd->angle >= 0.f) {
        int possible = 1;
        if (d > R && nd->angle < 0.5f * PI_F) {
            /* Every face normal n' and box point p: the angle between n' and
             * x - p is within spread of beta. */
            vec3 axis = v3(nd->axis[0], nd->axis[1], nd->axis[2]);
            float beta = acosf(clampf(-vdot(axis, v) / d, -1.f, 1.f));
            float spread = nd->angle + asinf(minf(1.f, R / d)) + CONE_MARGIN;
            if (beta + spread < 0.5f * PI_F || beta - spread > 0.5f * PI_F)
                possible = 0; /* all faces turn the same side to x */
        }
        if (possible)
            len += nd->len_sil;
    }
    if (!(len > 0.f))
        return 0.f;
    return len * cosine / maxf(maxf(d2, R * R), 1e-30f);
}

/* The probability of descending to the left child; 0 when both weigh 0. */
static int left_probability(const edge_tree *t, uint32_t id, vec3 x, vec3 n, size_t skip, double *pl)
{
    const et_node *nd = &t->nodes[id];
    double wl = node_importance(nd + 1, x, n, skip), wr = node_importance(&t->nodes[nd->right], x, n, skip);
    if (!(wl + wr > 0.0) || !isfinite(wl + wr))
        return 0;
    *pl = wl / (wl + wr);
    return 1;
}

/* Edge i's (tree position) exact weight seen from x. */
static float item_weight(const edge_tree *t, uint32_t i, vec3 x, vec3 n, size_t skip)
{
    if (skip != SIZE_MAX && t->shape[i] == skip)
        return 0.f;
    const shape *s = &t->sc->shapes[t->shape[i]];
    uint32_t k = t->edge[i];
    if (!mesh_edge_is_discontinuity(s, k, x))
        return 0.f;
    vec3 a, b;
    mesh_edge_points(s, k, &a, &b);
    vec3 m = vscale(vadd(a, b), 0.5f), va = vsub(a, x), vb = vsub(b, x), vm = vsub(m, x);
    float len = vlen(vsub(b, a)), dm2 = vdot(vm, vm);
    float cosine = 1.f;
    if (n.x != 0.f || n.y != 0.f || n.z != 0.f) {
        float la = vlen(va), lb = vlen(vb), lm = sqrtf(dm2);
        float ha = vdot(n, va), hb = vdot(n, vb), tol = 1e-6f * (la + lb);
        if (ha < -tol && hb < -tol)
            return 0.f; /* the whole edge below the tangent plane */
        float c = maxf(la > 0.f ? ha / la : 1.f, lb > 0.f ? hb / lb : 1.f);
        c = maxf(c, lm > 0.f ? vdot(n, vm) / lm : 1.f);
        cosine = maxf(MIN_COSINE, minf(c, 1.f));
    }
    float w = len * cosine / maxf(maxf(dm2, 0.25f * len * len), 1e-30f);
    return isfinite(w) ? w : 0.f;
}

size_t edge_tree_pick(const edge_tree *t, vec3 x, vec3 n, size_t skip, float u, float *u_reuse, float *pmf)
{
    if (!t || !t->count)
        return SIZE_MAX;
    double uu = u, p = 1.0, pl;
    uint32_t id = 0;
    while (t->nodes[id].right) {
        if (!left_probability(t, id, x, n, skip, &pl))
            return SIZE_MAX;
        if (uu < pl) {
            uu /= pl;
            p *= pl;
            id++;
        } else {
            uu = (uu - pl) / (1.0 - pl);
            p *= 1.0 - pl;
            id = t->nodes[id].right;
        }
        uu = fmin(fmax(uu, 0.0), 0x1.fffffffffffffp-1);
    }
    const et_node *nd = &t->nodes[id];
    float w[LEAF_SIZE];
    double total = 0.0;
    for (uint32_t i = 0; i < nd->count; i++)
        total += w[i] = item_weight(t, nd->first + i, x, n, skip);
    if (!(total > 0.0))
        return SIZE_MAX;
    double target = uu * total, below = 0.0;
    uint32_t pick = UINT32_MAX;
    for (uint32_t i = 0; i < nd->count; i++) {
        if (!(w[i] > 0.f))
            continue;
        pick = i;
        if (target < below + w[i])
            break;
        below += w[i];
    }
    if (pick == UINT32_MAX)
        return SIZE_MAX;
    double rest = (target - below) / w[pick];
    *u_reuse = (float)fmin(fmax(rest, 0.0), (double)0x1.fffffep-1f);
    *pmf = (float)(p * w[pick] / total);
    return t->item[nd->first + pick];
}

double edge_tree_pmf(const edge_tree *t, vec3 x, vec3 n, size_t skip, size_t item)
{
    if (!t || item >= t->count)
        return 0.0;
    uint32_t at = t->pos[item], id = 0;
    double p = 1.0, pl;
    while (t->nodes[id].right) {
        if (!left_probability(t, id, x, n, skip, &pl))
            return 0.0;
        const et_node *r = &t->nodes[t->nodes[id].right];
        if (at < r->first) {
            p *= pl;
            id++;
        } else {
            p *= 1.0 - pl;
            id = t->nodes[id].right;
        }
    }
    const et_node *nd = &t->nodes[id];
    double total = 0.0, mine = 0.0;
    for (uint32_t i = 0; i < nd->count; i++) {
        float w = item_weight(t, nd->first + i, x, n, skip);
        total += w;
        if (nd->first + i == at)
            mine = w;
    }
    return total > 0.0 ? p * mine / total : 0.0;
}

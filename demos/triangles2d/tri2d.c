/* Two box-filtered triangles: exact image and loss gradient, and its Monte
 * Carlo estimate by interior plus edge sampling (see tri2d.h). */
#include "tri2d.h"

#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "core/context.h"
#include "core/rng.h"

/* Coordinates beyond this many pixels are rejected: products of such values in
 * the clipping and the edge functions would keep no sub-pixel precision. */
#define TRI2D_MAX_COORD 1e9

/* ------------------------------------------------------------- parameters */

void tri2d_get_params(const tri2d_scene *s, double p[TRI2D_PARAMS])
{
    for (int t = 0; t < 2; t++) {
        for (int k = 0; k < 3; k++)
            for (int c = 0; c < 2; c++)
                p[6 * t + 2 * k + c] = s->vertex[t][k][c];
        for (int ch = 0; ch < 3; ch++)
            p[TRI2D_VERTEX_PARAMS + 3 * t + ch] = s->color[t][ch];
    }
}

void tri2d_set_params(tri2d_scene *s, const double p[TRI2D_PARAMS])
{
    for (int t = 0; t < 2; t++) {
        for (int k = 0; k < 3; k++)
            for (int c = 0; c < 2; c++)
                s->vertex[t][k][c] = p[6 * t + 2 * k + c];
        for (int ch = 0; ch < 3; ch++)
            s->color[t][ch] = p[TRI2D_VERTEX_PARAMS + 3 * t + ch];
    }
}

const char *tri2d_param_name(int i)
{
    static const char *const names[TRI2D_PARAMS] = {
        "t0.v0.x", "t0.v0.y", "t0.v1.x", "t0.v1.y", "t0.v2.x", "t0.v2.y",
        "t1.v0.x", "t1.v0.y", "t1.v1.x", "t1.v1.y", "t1.v2.x", "t1.v2.y",
        "t0.color.r", "t0.color.g", "t0.color.b", "t1.color.r", "t1.color.g", "t1.color.b",
    };
    return i >= 0 && i < TRI2D_PARAMS ? names[i] : "?";
}

pbdr_status tri2d_validate(pbdr_context *ctx, const tri2d_scene *s)
{
    if (!s)
        return pbdr_fail(ctx, PBDR_ERROR_INVALID_ARGUMENT, "tri2d: no scene");
    if (s->width < 1 || s->height < 1 || s->width > TRI2D_MAX_SIDE || s->height > TRI2D_MAX_SIDE)
        return pbdr_fail(ctx, PBDR_ERROR_INVALID_ARGUMENT, "tri2d: image size %d x %d outside 1..%d",
                         s->width, s->height, TRI2D_MAX_SIDE);
    double p[TRI2D_PARAMS];
    tri2d_get_params(s, p);
    for (int i = 0; i < TRI2D_PARAMS; i++) {
        if (!isfinite(p[i]))
            return pbdr_fail(ctx, PBDR_ERROR_NUMERIC, "tri2d: parameter %s is not finite", tri2d_param_name(i));
        if (i < TRI2D_VERTEX_PARAMS && fabs(p[i]) > TRI2D_MAX_COORD)
            return pbdr_fail(ctx, PBDR_ERROR_LIMIT, "tri2d: parameter %s = %g is beyond +-%g pixels",
                             tri2d_param_name(i), p[i], TRI2D_MAX_COORD);
    }
    for (int ch = 0; ch < 3; ch++)
        if (!isfinite(s->background[ch]))
            return pbdr_fail(ctx, PBDR_ERROR_NUMERIC, "tri2d: background channel %d is not finite", ch);
    return PBDR_OK;
}

/* ------------------------------------------------- forward-mode dual numbers
 *
 * Why duals: a pixel's coverage is the shoelace area of a convex polygon whose
 * vertices are triangle vertices, or intersections of triangle edges with
 * pixel sides or with the other triangle's edges; each is a rational function
 * of the 12 vertex coordinates, and which polygon arises is a piecewise
 * constant choice (the side tests of Sutherland-Hodgman). Carrying the value
 * and its 12 partial derivatives through exactly the arithmetic that computes
 * the area therefore differentiates the area exactly wherever the choice does
 * not change, i.e. everywhere but on a set of measure zero. This is the same
 * derivative the boundary integral of normal velocity gives (Reynolds
 * transport, course section 2), with no second code path to keep in step. */

typedef struct dual { double v, d[TRI2D_VERTEX_PARAMS]; } dual;

static inline dual dual_const(double v)
{
    dual r;
    r.v = v;
    memset(r.d, 0, sizeof r.d);
    return r;
}

static inline dual dual_var(double v, int i)
{
    dual r = dual_const(v);
    r.d[i] = 1;
    return r;
}

static inline dual dual_add(dual a, dual b)
{
    a.v += b.v;
    for (int k = 0; k < TRI2D_VERTEX_PARAMS; k++)
        a.d[k] += b.d[k];
    return a;
}

static inline dual dual_sub(dual a, dual b)
{
    a.v -= b.v;
    for (int k = 0; k < TRI2D_VERTEX_PARAMS; k++)
        a.d[k] -= b.d[k];
    return a;
}

static inline dual dual_mul(dual a, dual b)
{
    dual r;
    r.v = a.v * b.v;
    for (int k = 0; k < TRI2D_VERTEX_PARAMS; k++)
        r.d[k] = a.d[k] * b.v + a.v * b.d[k];
    return r;
}

static inline dual dual_div(dual a, dual b)
{
    dual r;
    r.v = a.v / b.v;
    for (int k = 0; k < TRI2D_VERTEX_PARAMS; k++)
        r.d[k] = (a.d[k] - r.v * b.d[k]) / b.v;
    return r;
}

static inline dual dual_scale(dual a, double s)
{
    a.v *= s;
    for (int k = 0; k < TRI2D_VERTEX_PARAMS; k++)
        a.d[k] *= s;
    return a;
}

/* ------------------------------------------------------- convex clipping */

/* A triangle clipped by 4 pixel sides has at most 7 vertices, and by 3 more
 * edges of the other triangle at most 10; each clip adds at most 2 more
 * points for vertices on its line (poly_clip), so 3 + 7 * 2 in all. */
#define POLY_MAX 17

typedef struct dpoly { int n; dual x[POLY_MAX], y[POLY_MAX]; } dpoly;

/* One Sutherland-Hodgman step: keeps the part of the convex polygon in where
 * dist >= 0, dist[k] being the signed distance (up to a positive factor) of
 * vertex k to the clipping line, affine in the vertex.
 *
 * A vertex exactly on the line (dist 0, as when a vertex or an edge meets a
 * pixel corner, common with integer coordinates) is kept, and its edge to an
 * outside neighbour still yields an intersection point: equal to the vertex
 * in value, but with the derivatives of a point sliding along the line.
 * Without it, moving the vertex inwards would be seen to drag the polygon's
 * edge along the line with it, a first-order error in the area's derivative;
 * with it the derivative is right from either side (the area is C1 there). */
static void poly_clip(const dpoly *in, const dual *dist, dpoly *out)
{
    out->n = 0;
    for (int k = 0; k < in->n; k++) {
        int l = k + 1 == in->n ? 0 : k + 1;
        double d0 = dist[k].v, d1 = dist[l].v;
        if (d0 >= 0 && out->n < POLY_MAX) {
            out->x[out->n] = in->x[k];
            out->y[out->n] = in->y[k];
            out->n++;
        }
        if (((d0 >= 0 && d1 < 0) || (d0 < 0 && d1 >= 0)) && out->n < POLY_MAX) {
            dual t = dual_div(dist[k], dual_sub(dist[k], dist[l]));
            out->x[out->n] = dual_add(in->x[k], dual_mul(t, dual_sub(in->x[l], in->x[k])));
            out->y[out->n] = dual_add(in->y[k], dual_mul(t, dual_sub(in->y[l], in->y[k])));
            out->n++;
        }
    }
    if (out->n < 3)
        out->n = 0;
}

/* Shoelace area; positive for the orientation tri_prepare gives. */
static dual poly_area(const dpoly *p)
{
    dual a = dual_const(0);
    for (int k = 0; k < p->n; k++) {
        int l = k + 1 == p->n ? 0 : k + 1;
        a = dual_add(a, dual_sub(dual_mul(p->x[k], p->y[l]), dual_mul(p->x[l], p->y[k])));
    }
    return dual_scale(a, 0.5);
}

/* A triangle made ready for clipping: its vertices as duals, ordered so that
 * its shoelace area is positive, and the lines of its edges as
 * a x + b y + c >= 0 inside. A zero-area triangle covers nothing. */
typedef struct dtri {
    int empty;
    int i0, i1, j0, j1; /* inclusive pixel range of its bounding box in the image */
    dpoly poly;
    dual a[3], b[3], c[3];
} dtri;

static void pixel_range(const double v[3][2], int width, int height, dtri *t)
{
    double lo[2] = {v[0][0], v[0][1]}, hi[2] = {v[0][0], v[0][1]};
    for (int k = 1; k < 3; k++)
        for (int c = 0; c < 2; c++) {
            lo[c] = fmin(lo[c], v[k][c]);
            hi[c] = fmax(hi[c], v[k][c]);
        }
    /* Clamped before the conversion so far-away vertices cannot overflow an int. */
    t->i0 = (int)floor(fmin(fmax(lo[0], 0), width));
    t->i1 = (int)ceil(fmin(fmax(hi[0], 0), width)) - 1;
    t->j0 = (int)floor(fmin(fmax(lo[1], 0), height));
    t->j1 = (int)ceil(fmin(fmax(hi[1], 0), height)) - 1;
}

static void tri_prepare(const tri2d_scene *s, int tri, dtri *t)
{
    const double (*v)[2] = s->vertex[tri];
    double twice_area = (v[1][0] - v[0][0]) * (v[2][1] - v[0][1]) - (v[2][0] - v[0][0]) * (v[1][1] - v[0][1]);
    pixel_range(v, s->width, s->height, t);
    t->empty = twice_area == 0 || t->i0 > t->i1 || t->j0 > t->j1;
    int order[3] = {0, 1, 2};
    if (twice_area < 0) {
        order[1] = 2;
        order[2] = 1;
    }
    t->poly.n = 3;
    for (int k = 0; k < 3; k++) {
        int o = order[k];
        t->poly.x[k] = dual_var(v[o][0], 6 * tri + 2 * o);
        t->poly.y[k] = dual_var(v[o][1], 6 * tri + 2 * o + 1);
    }
    for (int k = 0; k < 3; k++) {
        int l = k + 1 == 3 ? 0 : k + 1;
        t->a[k] = dual_sub(t->poly.y[k], t->poly.y[l]);
        t->b[k] = dual_sub(t->poly.x[l], t->poly.x[k]);
        t->c[k] = dual_scale(dual_add(dual_mul(t->a[k], t->poly.x[k]), dual_mul(t->b[k], t->poly.y[k])), -1);
    }
}

/* The triangle clipped to pixel (i, j)'s square. */
static void clip_to_pixel(const dtri *t, int i, int j, dpoly *out)
{
    dpoly tmp;
    dual dist[POLY_MAX];
    const dpoly *src = &t->poly;
    dpoly *dst[4] = {&tmp, out, &tmp, out};
    for (int side = 0; side < 4 && src->n > 0; side++) {
        for (int k = 0; k < src->n; k++) {
            switch (side) {
            case 0: dist[k] = dual_sub(src->x[k], dual_const(i)); break;
            case 1: dist[k] = dual_sub(dual_const(i + 1), src->x[k]); break;
            case 2: dist[k] = dual_sub(src->y[k], dual_const(j)); break;
            default: dist[k] = dual_sub(dual_const(j + 1), src->y[k]); break;
            }
        }
        poly_clip(src, dist, dst[side]);
        src = dst[side];
    }
    if (src != out)
        out->n = 0; /* emptied before the last side */
}

/* The polygon p (in place) clipped to the inside of triangle t. */
static void clip_to_triangle(const dtri *t, dpoly *p)
{
    dpoly tmp;
    dual dist[POLY_MAX];
    for (int e = 0; e < 3 && p->n > 0; e++) {
        for (int k = 0; k < p->n; k++)
            dist[k] = dual_add(dual_add(dual_mul(t->a[e], p->x[k]), dual_mul(t->b[e], p->y[k])), t->c[e]);
        poly_clip(p, dist, &tmp);
        *p = tmp;
    }
}

static inline int in_range(const dtri *t, int i, int j)
{
    return !t->empty && i >= t->i0 && i <= t->i1 && j >= t->j0 && j <= t->j1;
}

/* ------------------------------------------------------------ exact pass */

/* The exact image (rgb, optional), loss against target (optional) and its
 * gradient (optional). Pixel value, box filter over the unit square:
 *   I = bg + (c0 - bg) * (A0 - A01) + (c1 - bg) * A1,
 * A0 = |T0 n P|, A01 = |T0 n T1 n P| (the part of T0 the front triangle
 * hides), A1 = |T1 n P|; all three convex, so clipping suffices. */
static void exact_pass(const tri2d_scene *s, const double *target, double *rgb, double *loss,
                       double grad[TRI2D_PARAMS])
{
    dtri t0, t1;
    tri_prepare(s, 0, &t0);
    tri_prepare(s, 1, &t1);
    double sum = 0, g[TRI2D_PARAMS] = {0};
    dpoly p0, p1;
    for (int j = 0; j < s->height; j++)
        for (int i = 0; i < s->width; i++) {
            dual a0 = dual_const(0), a1 = dual_const(0);
            if (in_range(&t0, i, j)) {
                clip_to_pixel(&t0, i, j, &p0);
                if (p0.n > 0) {
                    a0 = poly_area(&p0);
                    if (in_range(&t1, i, j)) {
                        clip_to_triangle(&t1, &p0);
                        a0 = dual_sub(a0, poly_area(&p0));
                    }
                }
            }
            if (in_range(&t1, i, j)) {
                clip_to_pixel(&t1, i, j, &p1);
                if (p1.n > 0)
                    a1 = poly_area(&p1);
            }
            size_t px = ((size_t)j * s->width + i) * 3;
            for (int ch = 0; ch < 3; ch++) {
                double bg = s->background[ch];
                dual v = dual_add(dual_scale(a0, s->color[0][ch] - bg), dual_scale(a1, s->color[1][ch] - bg));
                double value = bg + v.v;
                if (rgb)
                    rgb[px + ch] = value;
                if (target) {
                    double r = value - target[px + ch];
                    sum += r * r;
                    for (int k = 0; k < TRI2D_VERTEX_PARAMS; k++)
                        g[k] += 2 * r * v.d[k];
                    g[TRI2D_VERTEX_PARAMS + ch] += 2 * r * a0.v;
                    g[TRI2D_VERTEX_PARAMS + 3 + ch] += 2 * r * a1.v;
                }
            }
        }
    if (loss)
        *loss = sum;
    if (grad)
        memcpy(grad, g, sizeof g);
}

pbdr_status tri2d_render(pbdr_context *ctx, const tri2d_scene *s, double *rgb)
{
    pbdr_status st = tri2d_validate(ctx, s);
    if (st != PBDR_OK)
        return st;
    if (!rgb)
        return pbdr_fail(ctx, PBDR_ERROR_INVALID_ARGUMENT, "tri2d_render: no output image");
    exact_pass(s, NULL, rgb, NULL, NULL);
    return PBDR_OK;
}

/* An image argument (width * height * 3 doubles) must be there and finite. */
static pbdr_status check_image(pbdr_context *ctx, const tri2d_scene *s, const double *img, const char *what)
{
    if (!img)
        return pbdr_fail(ctx, PBDR_ERROR_INVALID_ARGUMENT, "tri2d: no %s image", what);
    size_t n = (size_t)s->width * s->height * 3;
    for (size_t k = 0; k < n; k++)
        if (!isfinite(img[k]))
            return pbdr_fail(ctx, PBDR_ERROR_NUMERIC, "tri2d: %s pixel (%zu, %zu) is not finite", what,
                             k / 3 % s->width, k / 3 / s->width);
    return PBDR_OK;
}

pbdr_status tri2d_loss_grad(pbdr_context *ctx, const tri2d_scene *s, const double *target,
                            double *loss, double grad[TRI2D_PARAMS])
{
    pbdr_status st = tri2d_validate(ctx, s);
    if (st == PBDR_OK)
        st = check_image(ctx, s, target, "target");
    if (st != PBDR_OK)
        return st;
    if (!loss)
        return pbdr_fail(ctx, PBDR_ERROR_INVALID_ARGUMENT, "tri2d_loss_grad: no loss output");
    exact_pass(s, target, NULL, loss, grad);
    return PBDR_OK;
}

/* ------------------------------------------------------------ Monte Carlo */

/* Point queries: each triangle's edge functions, oriented so the inside is
 * where all three are >= 0; a zero-area triangle contains no point. */
typedef struct point_tri { int empty; double e[3][3]; } point_tri;

typedef struct point_scene {
    point_tri tri[2];
    const tri2d_scene *s;
} point_scene;

static void point_scene_prepare(const tri2d_scene *s, point_scene *ps)
{
    ps->s = s;
    for (int t = 0; t < 2; t++) {
        const double (*v)[2] = s->vertex[t];
        double twice_area = (v[1][0] - v[0][0]) * (v[2][1] - v[0][1]) - (v[2][0] - v[0][0]) * (v[1][1] - v[0][1]);
        double sign = twice_area < 0 ? -1 : 1;
        ps->tri[t].empty = twice_area == 0;
        for (int k = 0; k < 3; k++) {
            const double *p = v[k], *q = v[k + 1 == 3 ? 0 : k + 1];
            double a = sign * (p[1] - q[1]), b = sign * (q[0] - p[0]);
            ps->tri[t].e[k][0] = a;
            ps->tri[t].e[k][1] = b;
            ps->tri[t].e[k][2] = -(a * p[0] + b * p[1]);
        }
    }
}

static inline int point_in_tri(const point_tri *t, double x, double y)
{
    if (t->empty)
        return 0;
    for (int k = 0; k < 3; k++)
        if (t->e[k][0] * x + t->e[k][1] * y + t->e[k][2] < 0)
            return 0;
    return 1;
}

/* Which colour is seen at (x, y): 1 (front triangle), 0 (back), -1 (background). */
static inline int visible_at(const point_scene *ps, double x, double y)
{
    if (point_in_tri(&ps->tri[1], x, y))
        return 1;
    return point_in_tri(&ps->tri[0], x, y) ? 0 : -1;
}

static inline const double *color_of(const point_scene *ps, int which)
{
    return which < 0 ? ps->s->background : ps->s->color[which];
}

/* Uniform double in [0, 1) with 53 random bits. */
static inline double rng_next_double(rng *r)
{
    uint64_t hi = rng_next_u32(r), lo = rng_next_u32(r);
    return (double)(((hi << 32) | lo) >> 11) * 0x1p-53;
}

/* Separate random streams, so the interior samples do not depend on whether
 * the boundary term ran. */
enum { STREAM_INTERIOR = 1, STREAM_EDGE = 2 };

void tri2d_mc_options_init(tri2d_mc_options *o)
{
    memset(o, 0, sizeof *o);
    o->seed = 1;
    o->edge_samples = 1L << 20;
    o->interior_strata = 4;
    o->boundary = 1;
    o->eps = 0; /* 0: chosen from the image size */
}

/* dL/dI per pixel and channel, 2 (I - T), from the exact image: the toy
 * problem isolates the error of the derivative estimators. (A noisy primal
 * estimate from independent samples would keep the product unbiased but add
 * a noise that no number of gradient samples removes.) */
static void adjoint_image(const tri2d_scene *s, const double *target, double *dldi)
{
    exact_pass(s, NULL, dldi, NULL, NULL);
    for (size_t n = (size_t)s->width * s->height * 3, q = 0; q < n; q++)
        dldi[q] = 2 * (dldi[q] - target[q]);
}

/* Interior term: I depends on colour c_t through the area where t is visible,
 * dI/dc_t = |visible part of t in the pixel|, estimated from jittered points
 * (the pixel has unit area, so the mean of the indicator is the area). */
static void interior_term(const tri2d_scene *s, const point_scene *ps, const double *dldi,
                          const tri2d_mc_options *o, double grad[TRI2D_PARAMS])
{
    int w = s->width, h = s->height, k = o->interior_strata;
    double inv = 1.0 / ((double)k * k);
    for (int j = 0; j < h; j++)
        for (int i = 0; i < w; i++) {
            size_t pix = (size_t)j * w + i;
            rng r = rng_for_path(o->seed, pix, STREAM_INTERIOR);
            int hits[2] = {0, 0};
            for (int sy = 0; sy < k; sy++)
                for (int sx = 0; sx < k; sx++) {
                    double x = i + (sx + rng_next_double(&r)) / k;
                    double y = j + (sy + rng_next_double(&r)) / k;
                    int which = visible_at(ps, x, y);
                    if (which >= 0)
                        hits[which]++;
                }
            for (int t = 0; t < 2; t++)
                for (int ch = 0; ch < 3; ch++)
                    grad[TRI2D_VERTEX_PARAMS + 3 * t + ch] += dldi[pix * 3 + ch] * hits[t] * inv;
        }
}

/* Boundary term (Reynolds transport theorem, course section 2; edge sampling,
 * Li et al. 2018): for a vertex coordinate theta,
 *   dL/dtheta = sum over edges of  integral along the edge of
 *               dL/dI(pixel containing x) . (f(x - eps n) - f(x + eps n)) <n, dx/dtheta> ds,
 * with n the edge's unit normal (either one: both factors change sign), f the
 * colour seen (occlusion included, so a hidden edge has f- = f+ and adds
 * nothing), and x = (1 - u) a + u b, so <n, dx/da> = (1 - u) n and
 * <n, dx/db> = u n. The edge is chosen with probability proportional to its
 * length and the point uniformly on it: pdf = 1 / (total length). */
static void boundary_term(const tri2d_scene *s, const point_scene *ps, const double *dldi,
                          const tri2d_mc_options *o, double grad[TRI2D_PARAMS])
{
    struct edge {
        double ax, ay, dx, dy; /* x(u) = a + u d */
        double nx, ny;         /* unit normal */
        double cdf;            /* cumulative length up to and including this edge */
        int p0, p1;            /* parameter index of the x coordinate of a and of b */
    } edges[6];
    int count = 0;
    double total = 0;
    for (int t = 0; t < 2; t++)
        for (int k = 0; k < 3; k++) {
            int l = k + 1 == 3 ? 0 : k + 1;
            const double *a = s->vertex[t][k], *b = s->vertex[t][l];
            double dx = b[0] - a[0], dy = b[1] - a[1], len = hypot(dx, dy);
            if (!(len > 0))
                continue; /* a zero-length edge is never picked */
            total += len;
            edges[count++] = (struct edge){a[0], a[1], dx, dy, -dy / len, dx / len, total, 6 * t + 2 * k, 6 * t + 2 * l};
        }
    if (count == 0 || o->edge_samples <= 0)
        return;
    double eps = o->eps > 0 ? o->eps : 1e-7 * (s->width > s->height ? s->width : s->height);
    double acc[TRI2D_VERTEX_PARAMS] = {0};
    rng r = rng_for_path(o->seed, 0, STREAM_EDGE);
    for (long n = 0; n < o->edge_samples; n++) {
        double pick = rng_next_double(&r) * total, u = rng_next_double(&r);
        int e = 0;
        while (e < count - 1 && !(pick < edges[e].cdf))
            e++;
        const struct edge *E = &edges[e];
        double x = E->ax + u * E->dx, y = E->ay + u * E->dy;
        if (!(x >= 0 && x < s->width && y >= 0 && y < s->height))
            continue;
        const double *fm = color_of(ps, visible_at(ps, x - eps * E->nx, y - eps * E->ny));
        const double *fp = color_of(ps, visible_at(ps, x + eps * E->nx, y + eps * E->ny));
        if (fm == fp)
            continue;
        const double *adj = dldi + ((size_t)(int)y * s->width + (size_t)(int)x) * 3;
        double wgt = adj[0] * (fm[0] - fp[0]) + adj[1] * (fm[1] - fp[1]) + adj[2] * (fm[2] - fp[2]);
        acc[E->p0] += wgt * (1 - u) * E->nx;
        acc[E->p0 + 1] += wgt * (1 - u) * E->ny;
        acc[E->p1] += wgt * u * E->nx;
        acc[E->p1 + 1] += wgt * u * E->ny;
    }
    for (int k = 0; k < TRI2D_VERTEX_PARAMS; k++)
        grad[k] += acc[k] * total / (double)o->edge_samples;
}

static pbdr_status check_options(pbdr_context *ctx, const tri2d_mc_options *o)
{
    if (o->edge_samples < 0 || o->interior_strata < 0 || o->interior_strata > 64 || !(o->eps >= 0) || !isfinite(o->eps))
        return pbdr_fail(ctx, PBDR_ERROR_INVALID_ARGUMENT,
                         "tri2d: bad Monte Carlo options (edge_samples %ld, interior_strata %d, eps %g)",
                         o->edge_samples, o->interior_strata, o->eps);
    return PBDR_OK;
}

static void grad_mc(const tri2d_scene *s, const double *dldi, const tri2d_mc_options *o, double grad[TRI2D_PARAMS])
{
    point_scene ps;
    point_scene_prepare(s, &ps);
    memset(grad, 0, TRI2D_PARAMS * sizeof *grad);
    if (o->interior_strata > 0)
        interior_term(s, &ps, dldi, o, grad);
    /* Without the boundary term nothing else depends on a vertex: the interior
     * integrand of a box-filtered constant colour is the same at every point
     * that stays inside, so the vertex derivatives stay exactly zero. */
    if (o->boundary)
        boundary_term(s, &ps, dldi, o, grad);
}

pbdr_status tri2d_grad_mc_adjoint(pbdr_context *ctx, const tri2d_scene *s, const double *dldi,
                                  const tri2d_mc_options *options, double grad[TRI2D_PARAMS])
{
    tri2d_mc_options o;
    if (options)
        o = *options;
    else
        tri2d_mc_options_init(&o);
    pbdr_status st = tri2d_validate(ctx, s);
    if (st == PBDR_OK)
        st = check_image(ctx, s, dldi, "dL/dI");
    if (st == PBDR_OK)
        st = check_options(ctx, &o);
    if (st != PBDR_OK)
        return st;
    if (!grad)
        return pbdr_fail(ctx, PBDR_ERROR_INVALID_ARGUMENT, "tri2d: no gradient output");
    grad_mc(s, dldi, &o, grad);
    return PBDR_OK;
}

pbdr_status tri2d_grad_mc(pbdr_context *ctx, const tri2d_scene *s, const double *target,
                          const tri2d_mc_options *options, double grad[TRI2D_PARAMS])
{
    tri2d_mc_options o;
    if (options)
        o = *options;
    else
        tri2d_mc_options_init(&o);
    pbdr_status st = tri2d_validate(ctx, s);
    if (st == PBDR_OK)
        st = check_image(ctx, s, target, "target");
    if (st == PBDR_OK)
        st = check_options(ctx, &o);
    if (st != PBDR_OK)
        return st;
    if (!grad)
        return pbdr_fail(ctx, PBDR_ERROR_INVALID_ARGUMENT, "tri2d: no gradient output");
    double *dldi = malloc((size_t)s->width * s->height * 3 * sizeof *dldi);
    if (!dldi)
        return pbdr_fail(ctx, PBDR_ERROR_OUT_OF_MEMORY, "tri2d: no memory for %d x %d pixels", s->width, s->height);
    adjoint_image(s, target, dldi);
    grad_mc(s, dldi, &o, grad);
    free(dldi);
    return PBDR_OK;
}

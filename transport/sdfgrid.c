/* The sdfgrid shape's geometry (see sdfgrid.h): occupied voxels and their
 * tight boxes, the per-voxel cubic intersection and the two normal modes,
 * with the same definitions as Mitsuba 3's src/shapes/sdfgrid.cpp. Mitsuba
 * mixes up the x and z axes of the voxel size and texel offsets in its
 * normals for grids that are not cubes; pbdr uses each axis's own
 * resolution (identical on cubic grids). */
#include "sdfgrid.h"

#include <math.h>
#include <stdlib.h>
#include <string.h>

/* Regula falsi stops when its bracket is this narrow or after this many
 * steps (Mitsuba's num_solve_epsilon and num_solve_max_iter). */
#define SDF_SOLVE_EPSILON 1e-5
#define SDF_SOLVE_MAX_STEPS 50

static float sample(const struct sdf_grid *g, int x, int y, int z)
{
    return g->values[(size_t)x + (size_t)g->res[0] * ((size_t)y + (size_t)g->res[1] * (size_t)z)];
}

/* The trilinear interpolant at an object-space point, clamped to the grid
 * (Mitsuba's linear, clamped dr::Texture lookup at rescale_point(p)). */
static double sdf_eval(const struct sdf_grid *g, const double p[3])
{
    int i0[3];
    double w[3];
    for (int a = 0; a < 3; a++) {
        double top = g->res[a] - 1, c = p[a] * top;
        c = c > 0.0 ? (c < top ? c : top) : 0.0;
        int i = (int)c;
        if (i > g->res[a] - 2)
            i = g->res[a] - 2;
        i0[a] = i;
        w[a] = c - i;
    }
    double v = 0.0;
    for (int corner = 0; corner < 8; corner++) {
        int dx = corner & 1, dy = corner >> 1 & 1, dz = corner >> 2 & 1;
        double weight = (dx ? w[0] : 1.0 - w[0]) * (dy ? w[1] : 1.0 - w[1]) * (dz ? w[2] : 1.0 - w[2]);
        v += weight * sample(g, i0[0] + dx, i0[1] + dy, i0[2] + dz);
    }
    return v;
}

/* The gradient at p by differences across the faces of voxel vi (Mitsuba's voxel_grad). */
static void voxel_gradient(const struct sdf_grid *g, const double p[3], const int vi[3], double out[3])
{
    for (int a = 0; a < 3; a++) {
        double size = 1.0 / (g->res[a] - 1), lo = vi[a] * size;
        double q1[3] = {p[0], p[1], p[2]}, q0[3] = {p[0], p[1], p[2]};
        q1[a] = lo + size;
        q0[a] = lo;
        out[a] = (sdf_eval(g, q1) - sdf_eval(g, q0)) / size;
    }
}

vec3 sdf_grid_gradient(const struct sdf_grid *g, vec3 p)
{
    double q[3] = {p.x, p.y, p.z}, grad[3];
    int vi[3];
    for (int a = 0; a < 3; a++)
        vi[a] = (int)(q[a] * (g->res[a] - 1)); /* truncation, as Mitsuba's Point3i(p * resolution) */
    voxel_gradient(g, q, vi, grad);
    return v3((float)grad[0], (float)grad[1], (float)grad[2]);
}

/* Hansson-Söderlund et al. 2022, sec. 5: the normalised gradients of the 8
 * voxels around p blended trilinearly; voxels at negative indices are left
 * out, and an axis whose lower (upper) four are all out leans fully on the
 * other side. */
vec3 sdf_grid_smooth_normal(const struct sdf_grid *g, vec3 p)
{
    double q[3] = {p.x, p.y, p.z}, scaled[3], frac[3];
    int base[3];
    for (int a = 0; a < 3; a++) {
        scaled[a] = q[a] * (g->res[a] - 1);
        base[a] = (int)nearbyint(scaled[a]) - 1;
        frac[a] = scaled[a] - (base[a] + 1) + 0.5;
    }
    double n[8][3];
    int valid[8];
    for (int c = 0; c < 8; c++) {
        int vi[3] = {base[0] + (c & 1), base[1] + (c >> 1 & 1), base[2] + (c >> 2 & 1)};
        valid[c] = vi[0] >= 0 && vi[1] >= 0 && vi[2] >= 0;
        n[c][0] = n[c][1] = n[c][2] = 0.0;
        if (valid[c]) {
            voxel_gradient(g, q, vi, n[c]);
            double len = sqrt(n[c][0] * n[c][0] + n[c][1] * n[c][1] + n[c][2] * n[c][2]);
            for (int a = 0; a < 3 && len > 0.0; a++)
                n[c][a] /= len;
        }
    }
    for (int a = 0; a < 3; a++) {
        int bit = 1 << a, lower_valid = 0, upper_valid = 0;
        for (int c = 0; c < 8; c++) {
            if (c & bit)
                upper_valid |= valid[c];
            else
                lower_valid |= valid[c];
        }
        if (!lower_valid)
            frac[a] = 1.0;
        if (!upper_valid)
            frac[a] = 0.0;
    }
    double out[3] = {0.0, 0.0, 0.0};
    for (int c = 0; c < 8; c++) {
        double w = (c & 1 ? frac[0] : 1.0 - frac[0]) * (c & 2 ? frac[1] : 1.0 - frac[1]) *
                   (c & 4 ? frac[2] : 1.0 - frac[2]);
        for (int a = 0; a < 3; a++)
            out[a] += w * n[c][a];
    }
    return v3((float)out[0], (float)out[1], (float)out[2]);
}

typedef struct cubic { double c3, c2, c1, c0; } cubic;

/* The SDF along the ray; the coefficients hold its negative (Mitsuba's eval_sdf). */
static double cubic_sdf(const cubic *k, double t)
{
    return -(((k->c3 * t + k->c2) * t + k->c1) * t + k->c0);
}

/* The first root of the cubic in [t_beg, t_end]: the derivative's roots
 * split the interval into monotonic pieces, the first piece with a sign
 * change is bracketed and refined by regula falsi (Marmitt et al. 2004,
 * "Fast and accurate ray-voxel intersection techniques for iso-surface ray
 * tracing"). */
static int solve_cubic(const cubic *k, double t_beg, double t_end, double *t_out)
{
    double r0 = 0, r1 = 0;
    int has_roots = solve_quadratic(3.0 * k->c3, 2.0 * k->c2, k->c1, &r0, &r1);
    double t_near = t_beg, t_far = t_end;
    if (has_roots && t_near <= r0 && r0 <= t_far) {
        if (cubic_sdf(k, t_beg) * cubic_sdf(k, r0) <= 0.0)
            t_far = r0;
        else
            t_near = r0;
    }
    if (has_roots && t_near <= r1 && r1 <= t_far) {
        if (cubic_sdf(k, t_near) * cubic_sdf(k, r1) <= 0.0)
            t_far = r1;
        else
            t_near = r1;
    }
    double f_near = cubic_sdf(k, t_near), f_far = cubic_sdf(k, t_far);
    if (!(f_near * f_far <= 0.0))
        return 0;
    if (f_near == f_far) {
        /* both zero: the ray runs along the surface from t_near */
        *t_out = t_near;
        return 1;
    }
    double t = t_near;
    for (int i = 0;;) {
        t = t_near + (t_far - t_near) * (-f_near / (f_far - f_near));
        double f_t = cubic_sdf(k, t);
        if (f_t * f_near <= 0.0) {
            t_far = t;
            f_far = f_t;
        } else {
            t_near = t;
            f_near = f_t;
        }
        if (fabs(t_near - t_far) < SDF_SOLVE_EPSILON || SDF_SOLVE_MAX_STEPS < ++i)
            break;
        if (f_far == f_near)
            break;
    }
    *t_out = t;
    return 1;
}

static void voxel_position(const struct sdf_grid *g, uint32_t index, int v[3])
{
    uint32_t nx = (uint32_t)g->res[0] - 1, ny = (uint32_t)g->res[1] - 1;
    v[0] = (int)(index % nx);
    v[1] = (int)(index / nx % ny);
    v[2] = (int)(index / nx / ny);
}

double sdf_grid_intersect(const struct sdf_grid *g, size_t k, const double o[3], const double d[3], double tnear,
                          double tfar)
{
    int vp[3];
    voxel_position(g, g->voxels[k], vp);
    /* the ray against the voxel's box (object space) */
    double t_beg = -INFINITY, t_end = INFINITY;
    for (int a = 0; a < 3; a++) {
        double size = 1.0 / (g->res[a] - 1), lo = vp[a] * size, hi = lo + size;
        if (d[a] == 0.0) {
            if (o[a] < lo || o[a] > hi)
                return -1.0;
            continue;
        }
        double t0 = (lo - o[a]) / d[a], t1 = (hi - o[a]) / d[a];
        if (t0 > t1) {
            double t = t0;
            t0 = t1;
            t1 = t;
        }
        t_beg = t0 > t_beg ? t0 : t_beg;
        t_end = t1 < t_end ? t1 : t_end;
    }
    if (t_beg < tnear)
        t_beg = tnear;
    if (!(t_beg < t_end))
        return -1.0;
    /* the ray in voxel space ([0,1]^3 over this voxel) from its entry point */
    double ov[3], dv[3];
    for (int a = 0; a < 3; a++) {
        double scale = g->res[a] - 1;
        ov[a] = (o[a] + t_beg * d[a]) * scale - vp[a];
        dv[a] = d[a] * scale;
    }
    float s000 = sample(g, vp[0], vp[1], vp[2]), s100 = sample(g, vp[0] + 1, vp[1], vp[2]),
          s010 = sample(g, vp[0], vp[1] + 1, vp[2]), s110 = sample(g, vp[0] + 1, vp[1] + 1, vp[2]),
          s001 = sample(g, vp[0], vp[1], vp[2] + 1), s101 = sample(g, vp[0] + 1, vp[1], vp[2] + 1),
          s011 = sample(g, vp[0], vp[1] + 1, vp[2] + 1), s111 = sample(g, vp[0] + 1, vp[1] + 1, vp[2] + 1);
    /* The trilinear interpolant is (k0 + k1 x + k2 y + k3 x y) - z (k4 + k5 x
     * + k6 y + k7 x y); along the ray it is a cubic (the paper's eq. 4-6). */
    double a = (double)s101 - s001, k0 = s000, k1 = (double)s100 - s000, k2 = (double)s010 - s000,
           k3 = (double)s110 - s010 - k1, k4 = k0 - s001, k5 = k1 - a, k6 = k2 - ((double)s011 - s001),
           k7 = k3 - ((double)s111 - s011 - a);
    double m0 = ov[0] * ov[1], m1 = dv[0] * dv[1], m2 = ov[0] * dv[1] + ov[1] * dv[0], m3 = k5 * ov[2] - k1,
           m4 = k6 * ov[2] - k2, m5 = k7 * ov[2] - k3;
    cubic c;
    c.c0 = (k4 * ov[2] - k0) + (ov[0] * m3 + (ov[1] * m4 + m0 * m5));
    c.c1 = (dv[0] * m3 + dv[1] * m4) + m2 * m5 + dv[2] * (k4 + (k5 * ov[0] + (k6 * ov[1] + k7 * m0)));
    c.c2 = m1 * m5 + dv[2] * (k5 * dv[0] + (k6 * dv[1] + k7 * m2));
    c.c3 = k7 * m1 * dv[2];
    double s;
    if (!solve_cubic(&c, 0.0, t_end - t_beg, &s))
        return -1.0;
    double t = t_beg + s;
    return t > tnear && t < tfar ? t : -1.0;
}

/* The box of the surface inside voxel (x, y, z) in voxel units, or 0 when
 * the voxel holds no sign change: faces through zero corners, and every
 * crossing along the 12 edges (Hansson-Söderlund & Akenine-Möller 2023). */
static int voxel_tight_box(const struct sdf_grid *g, int x, int y, int z, double lo[3], double hi[3])
{
    float f[8];
    int positive = 1, negative = 1;
    for (int c = 0; c < 8; c++) {
        f[c] = sample(g, x + (c & 1), y + (c >> 1 & 1), z + (c >> 2 & 1));
        positive &= f[c] > 0.f;
        negative &= f[c] < 0.f;
    }
    if (positive || negative)
        return 0;
    for (int a = 0; a < 3; a++) {
        int zero_low = 0, zero_high = 0;
        for (int c = 0; c < 8; c++)
            if (f[c] == 0.f) {
                if (c >> a & 1)
                    zero_high = 1;
                else
                    zero_low = 1;
            }
        lo[a] = zero_low ? 0.0 : 1.0;
        hi[a] = zero_high ? 1.0 : 0.0;
    }
    for (int c1 = 0; c1 < 8; c1++)
        for (int a = 0; a < 3; a++) {
            if (c1 >> a & 1)
                continue;
            int c2 = c1 | 1 << a;
            if (!(f[c1] * f[c2] <= 0.f && f[c1] != f[c2]))
                continue;
            double w = f[c1] / ((double)f[c1] - f[c2]);
            for (int b = 0; b < 3; b++) {
                double p = (c1 >> b & 1) + (b == a ? w : 0.0);
                lo[b] = p < lo[b] ? p : lo[b];
                hi[b] = p > hi[b] ? p : hi[b];
            }
        }
    for (int b = 0; b < 3; b++) {
        int offset = b == 0 ? x : b == 1 ? y : z;
        lo[b] = (lo[b] + offset) / (g->res[b] - 1);
        hi[b] = (hi[b] + offset) / (g->res[b] - 1);
    }
    return 1;
}

pbdr_status sdf_grid_create(pbdr_context *ctx, const int res[3], const float *values, const mat4 *to_world,
                            int smooth_normals, struct sdf_grid **out)
{
    *out = NULL;
    for (int a = 0; a < 3; a++)
        if (res[a] < 2)
            return pbdr_fail(ctx, PBDR_ERROR_PARSE,
                             "the grid has %d x %d x %d samples; an SDF grid needs at least 2 per axis", res[0],
                             res[1], res[2]);
    struct sdf_grid *g = calloc(1, sizeof *g);
    size_t n = (size_t)res[0] * (size_t)res[1] * (size_t)res[2];
    if (!g || !(g->values = malloc(n * sizeof *g->values))) {
        free(g);
        return pbdr_fail(ctx, PBDR_ERROR_OUT_OF_MEMORY, "out of memory for the SDF grid");
    }
    memcpy(g->res, res, sizeof g->res);
    memcpy(g->values, values, n * sizeof *g->values);
    g->smooth_normals = smooth_normals;
    double lo[3], hi[3];
    size_t count = 0;
    for (int z = 0; z + 1 < res[2]; z++)
        for (int y = 0; y + 1 < res[1]; y++)
            for (int x = 0; x + 1 < res[0]; x++)
                count += (size_t)voxel_tight_box(g, x, y, z, lo, hi);
    if (count == 0) {
        sdf_grid_free(g);
        return pbdr_fail(ctx, PBDR_ERROR_PARSE, "the SDF grid has no voxel with a sign change (no surface)");
    }
    g->voxels = malloc(count * sizeof *g->voxels);
    g->bounds = malloc(count * 6 * sizeof *g->bounds);
    if (!g->voxels || !g->bounds) {
        sdf_grid_free(g);
        return pbdr_fail(ctx, PBDR_ERROR_OUT_OF_MEMORY, "out of memory for the SDF grid's %zu voxels", count);
    }
    for (int z = 0; z + 1 < res[2]; z++)
        for (int y = 0; y + 1 < res[1]; y++)
            for (int x = 0; x + 1 < res[0]; x++) {
                if (!voxel_tight_box(g, x, y, z, lo, hi))
                    continue;
                size_t k = g->voxel_count++;
                g->voxels[k] =
                    (uint32_t)x + (uint32_t)(res[0] - 1) * ((uint32_t)y + (uint32_t)(res[1] - 1) * (uint32_t)z);
                /* the box's corners through to_world (exact for the axis-aligned
                 * transforms Mitsuba expects, conservative otherwise) */
                float *b = g->bounds + 6 * k;
                b[0] = b[1] = b[2] = INFINITY;
                b[3] = b[4] = b[5] = -INFINITY;
                for (int c = 0; c < 8; c++) {
                    vec3 p = mat4_point(to_world, v3((float)(c & 1 ? hi[0] : lo[0]), (float)(c & 2 ? hi[1] : lo[1]),
                                                     (float)(c & 4 ? hi[2] : lo[2])));
                    float q[3] = {p.x, p.y, p.z};
                    for (int a = 0; a < 3; a++) {
                        b[a] = q[a] < b[a] ? q[a] : b[a];
                        b[3 + a] = q[a] > b[3 + a] ? q[a] : b[3 + a];
                    }
                }
            }
    *out = g;
    return PBDR_OK;
}

void sdf_grid_free(struct sdf_grid *g)
{
    if (!g)
        return;
    free(g->values);
    free(g->voxels);
    free(g->bounds);
    free(g);
}

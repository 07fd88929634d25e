/* Small vector and matrix maths shared by every module (header-only). */
#ifndef PBDR_CORE_VECMATH_H
#define PBDR_CORE_VECMATH_H

#include <math.h>
#include <stdint.h>

#define PI_F 3.14159265358979323846f
#define INV_PI_F 0.31830988618379067154f
#define INV_TWO_PI_F 0.15915494309189533577f
#define INV_FOUR_PI_F 0.07957747154594766788f

typedef struct vec3 { float x, y, z; } vec3;
typedef struct vec2 { float x, y; } vec2;

static inline vec3 v3(float x, float y, float z) { return (vec3){x, y, z}; }
static inline vec3 v3s(float s) { return (vec3){s, s, s}; }
static inline vec3 vadd(vec3 a, vec3 b) { return v3(a.x + b.x, a.y + b.y, a.z + b.z); }
static inline vec3 vsub(vec3 a, vec3 b) { return v3(a.x - b.x, a.y - b.y, a.z - b.z); }
static inline vec3 vmul(vec3 a, vec3 b) { return v3(a.x * b.x, a.y * b.y, a.z * b.z); }
static inline vec3 vdiv(vec3 a, vec3 b) { return v3(a.x / b.x, a.y / b.y, a.z / b.z); }
static inline vec3 vscale(vec3 a, float s) { return v3(a.x * s, a.y * s, a.z * s); }
static inline vec3 vneg(vec3 a) { return v3(-a.x, -a.y, -a.z); }
static inline vec3 vmadd(vec3 a, vec3 b, float s) { return v3(a.x + b.x * s, a.y + b.y * s, a.z + b.z * s); }
static inline float vdot(vec3 a, vec3 b) { return a.x * b.x + a.y * b.y + a.z * b.z; }
static inline vec3 vcross(vec3 a, vec3 b)
{
    return v3(a.y * b.z - a.z * b.y, a.z * b.x - a.x * b.z, a.x * b.y - a.y * b.x);
}
static inline float vlen(vec3 a) { return sqrtf(vdot(a, a)); }
static inline vec3 vnormalize(vec3 a)
{
    float l = vlen(a);
    return l > 0.f ? vscale(a, 1.f / l) : a;
}
/* max / min by comparison: they compile to maxss / minss, where fmaxf's NaN
 * rules make gcc call libm. Arguments are finite in every use. */
static inline float maxf(float a, float b) { return a > b ? a : b; }
static inline float minf(float a, float b) { return a < b ? a : b; }
static inline float vmax3(vec3 a) { return maxf(a.x, maxf(a.y, a.z)); }
static inline float vlum(vec3 a) { return 0.212671f * a.x + 0.715160f * a.y + 0.072169f * a.z; }
static inline int visblack(vec3 a) { return a.x == 0.f && a.y == 0.f && a.z == 0.f; }
static inline int visfinite(vec3 a) { return isfinite(a.x) && isfinite(a.y) && isfinite(a.z); }
static inline float vcomp(vec3 a, int i) { return i == 0 ? a.x : (i == 1 ? a.y : a.z); }
static inline float clampf(float v, float lo, float hi) { return v < lo ? lo : (v > hi ? hi : v); }
static inline float sqrf(float v) { return v * v; }
static inline float safe_sqrtf(float v) { return sqrtf(v > 0.f ? v : 0.f); }

/* Real roots of a x^2 + b x + c in increasing order, numerically stable
 * (Press et al., Numerical Recipes 5.6), with the linear case; returns 0
 * when there are none. As Mitsuba's math::solve_quadratic. */
static inline int solve_quadratic(double a, double b, double c, double *x0, double *x1)
{
    if (a == 0.0) {
        if (b == 0.0)
            return 0;
        *x0 = *x1 = -c / b;
        return 1;
    }
    double disc = b * b - 4.0 * a * c;
    if (disc < 0.0)
        return 0;
    double q = -0.5 * (b + copysign(sqrt(disc), b));
    double r0 = q / a, r1 = q != 0.0 ? c / q : r0;
    *x0 = r0 < r1 ? r0 : r1;
    *x1 = r0 < r1 ? r1 : r0;
    return 1;
}

/* An orthonormal basis around a unit normal (Duff et al. 2017, branchless). */
typedef struct frame { vec3 s, t, n; } frame;

static inline frame frame_from_normal(vec3 n)
{
    float sign = copysignf(1.f, n.z);
    float a = -1.f / (sign + n.z);
    float b = n.x * n.y * a;
    frame f;
    f.s = v3(1.f + sign * n.x * n.x * a, sign * b, -sign * n.x);
    f.t = v3(b, sign + n.y * n.y * a, -n.y);
    f.n = n;
    return f;
}
static inline vec3 frame_to_local(const frame *f, vec3 v) { return v3(vdot(v, f->s), vdot(v, f->t), vdot(v, f->n)); }
static inline vec3 frame_to_world(const frame *f, vec3 v)
{
    return vadd(vadd(vscale(f->s, v.x), vscale(f->t, v.y)), vscale(f->n, v.z));
}

/* 4x4 affine transforms in double precision, row-major, p' = M p. */
typedef struct mat4 { double m[16]; } mat4;

static inline mat4 mat4_identity(void)
{
    mat4 r = {{1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1}};
    return r;
}
static inline mat4 mat4_mul(const mat4 *a, const mat4 *b)
{
    mat4 r;
    for (int i = 0; i < 4; i++)
        for (int j = 0; j < 4; j++) {
            double s = 0;
            for (int k = 0; k < 4; k++)
                s += a->m[4 * i + k] * b->m[4 * k + j];
            r.m[4 * i + j] = s;
        }
    return r;
}
static inline vec3 mat4_point(const mat4 *a, vec3 p)
{
    const double *m = a->m;
    double x = m[0] * p.x + m[1] * p.y + m[2] * p.z + m[3];
    double y = m[4] * p.x + m[5] * p.y + m[6] * p.z + m[7];
    double z = m[8] * p.x + m[9] * p.y + m[10] * p.z + m[11];
    double w = m[12] * p.x + m[13] * p.y + m[14] * p.z + m[15];
    if (w != 1.0 && w != 0.0) { x /= w; y /= w; z /= w; }
    return v3((float)x, (float)y, (float)z);
}
static inline vec3 mat4_vector(const mat4 *a, vec3 v)
{
    const double *m = a->m;
    return v3((float)(m[0] * v.x + m[1] * v.y + m[2] * v.z), (float)(m[4] * v.x + m[5] * v.y + m[6] * v.z),
              (float)(m[8] * v.x + m[9] * v.y + m[10] * v.z));
}
/* Normals transform with the inverse transpose; pass the inverse matrix. */
static inline vec3 mat4_normal(const mat4 *inv, vec3 n)
{
    const double *m = inv->m;
    return v3((float)(m[0] * n.x + m[4] * n.y + m[8] * n.z), (float)(m[1] * n.x + m[5] * n.y + m[9] * n.z),
              (float)(m[2] * n.x + m[6] * n.y + m[10] * n.z));
}
/* General 4x4 inverse; returns 0 when singular. */
int mat4_inverse(const mat4 *a, mat4 *out);

/* The range [*t0, *t1] of t >= 0 over which o + t d lies in the box
 * [lo, hi] (slabs); returns whether it is not empty. */
int ray_box_range(vec3 o, vec3 d, vec3 lo, vec3 hi, float *t0, float *t1);

#endif

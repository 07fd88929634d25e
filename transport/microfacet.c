/* Microfacet distributions: Walter et al. 2007, "Microfacet models for
 * refraction through rough surfaces" (D, Smith G1, sampling all normals);
 * Heitz & d'Eon 2014 and Heitz 2018 (visible normals). */
#include "microfacet.h"

#include <math.h>

#include "core/sampling.h"
#include "scene.h"

#define SQRT_PI_D 1.7724538509055160273
#define INV_SQRT_PI_D 0.56418958354775628695

microfacet microfacet_at(const microfacet_params *p, const surface_hit *hit, int *clamped_u, int *clamped_v)
{
    float au = texture_eval1(p->alpha_u, hit);
    float av = p->alpha_v == p->alpha_u ? au : texture_eval1(p->alpha_v, hit);
    if (clamped_u)
        *clamped_u = !(au > 1e-4f);
    if (clamped_v)
        *clamped_v = !(av > 1e-4f);
    microfacet d = {p->distribution, maxf(au, 1e-4f), maxf(av, 1e-4f), p->sample_visible};
    return d;
}

/* ---------------------------------------------------- microfacet normal NDF */

/* Beckmann or GGX (Trowbridge-Reitz) normal distribution with anisotropic
 * roughness (Walter et al. 2007, "Microfacet models for refraction through
 * rough surfaces"), shadowing by Smith's separable approximation. */
/* D(m): Walter et al. eq. 25 (Beckmann) and eq. 33 (GGX), anisotropic form. */
float microfacet_D(const microfacet *d, vec3 m)
{
    float c2 = m.z * m.z;
    if (m.z <= 0.f)
        return 0.f;
    float x = m.x / d->au, y = m.y / d->av, r;
    if (d->kind == MICROFACET_BECKMANN)
        r = expf(-(x * x + y * y) / c2) / (PI_F * d->au * d->av * c2 * c2);
    else {
        float t = x * x + y * y + c2;
        r = 1.f / (PI_F * d->au * d->av * t * t);
    }
    /* As Mitsuba: drop denormal-level values that only cause trouble later. */
    return r * m.z > 1e-20f ? r : 0.f;
}

/* Smith's masking G1(v, m). The anisotropic case uses the roughness projected
 * onto v's azimuth: alpha^2 tan^2 = (au^2 vx^2 + av^2 vy^2) / vz^2.
 * GGX: 2 / (1 + sqrt(1 + alpha^2 tan^2)) (Walter eq. 34). Beckmann: the exact
 * 1 / (1 + Lambda(a)), a = 1 / (alpha tan), with Lambda = (erf(a) - 1) / 2 +
 * exp(-a^2) / (2 a sqrt(pi)) (Walter eq. 27 before its rational fit). Mitsuba
 * evaluates that fit (< 0.35% error); the exact form is used here so that the
 * visible-normal sampler below has exactly the density the pdf reports. */
float microfacet_G1(const microfacet *d, vec3 v, vec3 m)
{
    if (vdot(v, m) * v.z <= 0.f)
        return 0.f; /* a facet's back cannot be seen from the front, nor vice versa */
    float xy = sqrf(d->au * v.x) + sqrf(d->av * v.y);
    if (xy == 0.f)
        return 1.f;
    double tan2 = (double)xy / ((double)v.z * v.z);
    if (d->kind == MICROFACET_GGX)
        return (float)(2.0 / (1.0 + sqrt(1.0 + tan2)));
    double a = 1.0 / sqrt(tan2);
    double lambda = 0.5 * (erf(a) - 1.0) + exp(-a * a) / (2.0 * a * SQRT_PI_D);
    return (float)(1.0 / (1.0 + lambda));
}

/* Inverse error function: Giles' single-precision approximation (Giles 2010,
 * "Approximating the erfinv function") polished by Newton steps on erf, with
 * the residual written through erfc so the tails keep their precision. */
static double erfinv_d(double y)
{
    if (y <= -1.0)
        return -INFINITY;
    if (y >= 1.0)
        return INFINITY;
    double w = -log((1.0 - y) * (1.0 + y)), p;
    if (w < 5.0) {
        w -= 2.5;
        p = 2.81022636e-08;
        p = 3.43273939e-07 + p * w;
        p = -3.5233877e-06 + p * w;
        p = -4.39150654e-06 + p * w;
        p = 0.00021858087 + p * w;
        p = -0.00125372503 + p * w;
        p = -0.00417768164 + p * w;
        p = 0.246640727 + p * w;
        p = 1.50140941 + p * w;
    } else {
        w = sqrt(w) - 3.0;
        p = -0.000200214257;
        p = 0.000100950558 + p * w;
        p = 0.00134934322 + p * w;
        p = -0.00367342844 + p * w;
        p = 0.00573950773 + p * w;
        p = -0.0076224613 + p * w;
        p = 0.00943887047 + p * w;
        p = 1.00167406 + p * w;
        p = 2.83297682 + p * w;
    }
    double x = p * y;
    for (int i = 0; i < 2; i++) {
        double r = y >= 0.0 ? (1.0 - y) - erfc(x) : erfc(-x) - (1.0 + y); /* erf(x) - y */
        x -= r / (2.0 * INV_SQRT_PI_D * exp(-x * x));
    }
    return x;
}

/* Visible slopes of the unit-roughness Beckmann surface seen from elevation
 * cos_i at azimuth 0 (Heitz & d'Eon 2014, "Importance sampling microfacet-based
 * BSDFs using the distribution of visible normals"). The slope density is
 * P22(x, y) (cos_i - x sin_i)^+ with P22 = exp(-x^2 - y^2) / pi, so y is an
 * independent normal of variance 1/2 and x has the CDF (up to normalisation)
 *   C(x) = erfc(-x) + tan_i / sqrt(pi) exp(-x^2),   x <= cot_i,
 * which is inverted exactly by Newton iterations safeguarded with bisection
 * (the numerical inversion Jakob 2014 proposes for Mitsuba, here run to
 * convergence in double precision). */
static vec2 beckmann_visible_slopes(float cos_i, vec2 u)
{
    double c = fmin(fmax((double)cos_i, 1e-7), 1.0);
    double tan_i = sqrt(fmax(1.0 - c * c, 0.0)) / c;
    double hi = tan_i > 0.0 ? fmin(1.0 / tan_i, 12.0) : 12.0, lo = -12.0;
    double u1 = fmin(fmax((double)u.x, 1e-12), 1.0);
    double target = u1 * (erfc(-hi) + tan_i * INV_SQRT_PI_D * exp(-hi * hi));
    double x = fmin(fmax(erfinv_d(2.0 * u1 - 1.0), lo), hi);
    for (int i = 0; i < 100; i++) {
        double e = exp(-x * x);
        double g = erfc(-x) + tan_i * INV_SQRT_PI_D * e - target;
        if (g < 0.0)
            lo = x;
        else
            hi = x;
        double dg = 2.0 * INV_SQRT_PI_D * e * (1.0 - x * tan_i);
        double next = dg > 0.0 ? x - g / dg : 0.5 * (lo + hi);
        if (!(next > lo && next < hi))
            next = 0.5 * (lo + hi);
        if (fabs(next - x) <= 1e-13 * fmax(1.0, fabs(x)))
            break;
        x = next;
    }
    double y = erfinv_d(2.0 * fmin(fmax((double)u.y, 1e-12), 1.0 - 1e-12) - 1.0);
    return (vec2){(float)x, (float)y};
}

/* GGX visible normals: Heitz 2018, "Sampling the GGX distribution of visible
 * normals" (JCGT 7(4)) -- stretch wi to the unit-roughness configuration,
 * sample the projected hemisphere as a disk warped towards wi, unstretch.
 * The frame depends on wi only; a point (p1, p2) of the unit disk then
 * gives the normal. */
typedef struct ggx_visible_frame { vec3 vh, t1, t2; float s; } ggx_visible_frame;

static ggx_visible_frame ggx_visible_frame_at(const microfacet *d, vec3 wi)
{
    ggx_visible_frame f;
    f.vh = vnormalize(v3(d->au * wi.x, d->av * wi.y, wi.z));
    float len2 = f.vh.x * f.vh.x + f.vh.y * f.vh.y;
    f.t1 = len2 > 0.f ? vscale(v3(-f.vh.y, f.vh.x, 0.f), 1.f / sqrtf(len2)) : v3(1.f, 0.f, 0.f);
    f.t2 = vcross(f.vh, f.t1);
    f.s = 0.5f * (1.f + f.vh.z);
    return f;
}

static vec3 ggx_visible_normal(const microfacet *d, const ggx_visible_frame *f, float p1, float p2)
{
    p2 = (1.f - f->s) * safe_sqrtf(1.f - p1 * p1) + f->s * p2;
    vec3 nh = vadd(vadd(vscale(f->t1, p1), vscale(f->t2, p2)), vscale(f->vh, safe_sqrtf(1.f - p1 * p1 - p2 * p2)));
    return vnormalize(v3(d->au * nh.x, d->av * nh.y, maxf(nh.z, 0.f)));
}

static vec3 ggx_sample_visible(const microfacet *d, vec3 wi, vec2 u)
{
    ggx_visible_frame f = ggx_visible_frame_at(d, wi);
    float r = sqrtf(u.x), phi = 2.f * PI_F * u.y;
    return ggx_visible_normal(d, &f, r * cosf(phi), r * sinf(phi));
}

/* Beckmann visible normals: stretch, sample unit-roughness slopes at the
 * stretched elevation, rotate to wi's azimuth, unstretch (Heitz & d'Eon 2014). */
typedef struct beckmann_visible_frame { float cos_t, cos_phi, sin_phi; } beckmann_visible_frame;

static beckmann_visible_frame beckmann_visible_frame_at(const microfacet *d, vec3 wi)
{
    vec3 w = vnormalize(v3(d->au * wi.x, d->av * wi.y, wi.z));
    float sin_t = sqrtf(w.x * w.x + w.y * w.y);
    beckmann_visible_frame f = {w.z, sin_t > 0.f ? w.x / sin_t : 1.f, sin_t > 0.f ? w.y / sin_t : 0.f};
    return f;
}

static vec3 beckmann_visible_normal(const microfacet *d, const beckmann_visible_frame *f, vec2 sl)
{
    float sx = (f->cos_phi * sl.x - f->sin_phi * sl.y) * d->au;
    float sy = (f->sin_phi * sl.x + f->cos_phi * sl.y) * d->av;
    return vnormalize(v3(-sx, -sy, 1.f));
}

static vec3 beckmann_sample_visible(const microfacet *d, vec3 wi, vec2 u)
{
    beckmann_visible_frame f = beckmann_visible_frame_at(d, wi);
    return beckmann_visible_normal(d, &f, beckmann_visible_slopes(f.cos_t, u));
}

/* Microfacet normals with density D(m) cos(theta_m) (Walter et al. 2007,
 * eqs. 28-29 and 35-36). With anisotropy the azimuth follows
 * tan(phi) = (av / au) tan(2 pi u), and the elevation is sampled with the
 * roughness alpha(phi)^2 = 1 / (cos^2 phi / au^2 + sin^2 phi / av^2). */
static vec3 microfacet_sample_all(const microfacet *d, vec2 u)
{
    float cos_phi, sin_phi, alpha2;
    if (d->au == d->av) {
        cos_phi = cosf(2.f * PI_F * u.y);
        sin_phi = sinf(2.f * PI_F * u.y);
        alpha2 = d->au * d->au;
    } else {
        float phi = atanf(d->av / d->au * tanf(2.f * PI_F * u.y));
        if (u.y > 0.25f && u.y <= 0.75f)
            phi += PI_F; /* atan's branch covers only (-pi/2, pi/2) */
        cos_phi = cosf(phi);
        sin_phi = sinf(phi);
        alpha2 = 1.f / (sqrf(cos_phi / d->au) + sqrf(sin_phi / d->av));
    }
    float tan2 = d->kind == MICROFACET_BECKMANN ? -alpha2 * logf(1.f - u.x) : alpha2 * u.x / (1.f - u.x);
    float cos_t = 1.f / sqrtf(1.f + tan2), sin_t = safe_sqrtf(1.f - cos_t * cos_t);
    if (!isfinite(tan2)) {
        cos_t = 0.f;
        sin_t = 1.f;
    }
    return v3(cos_phi * sin_t, sin_phi * sin_t, cos_t);
}

vec3 microfacet_sample(const microfacet *d, vec3 wi, vec2 u)
{
    if (!d->visible)
        return microfacet_sample_all(d, u);
    return d->kind == MICROFACET_GGX ? ggx_sample_visible(d, wi, u) : beckmann_sample_visible(d, wi, u);
}

void microfacet_sample_grid(const microfacet *d, vec3 wi, int n, const float *u, vec3 *m)
{
    enum { MAX_N = 512 };
    if (!d->visible || n > MAX_N) {
        for (int i = 0; i < n; i++)
            for (int j = 0; j < n; j++)
                m[i * n + j] = microfacet_sample(d, wi, (vec2){u[i], u[j]});
        return;
    }
    if (d->kind == MICROFACET_GGX) {
        /* the disk point is (r_i cos phi_j, r_i sin phi_j) */
        ggx_visible_frame f = ggx_visible_frame_at(d, wi);
        float c[MAX_N], sn[MAX_N];
        for (int j = 0; j < n; j++) {
            float phi = 2.f * PI_F * u[j];
            c[j] = cosf(phi);
            sn[j] = sinf(phi);
        }
        for (int i = 0; i < n; i++) {
            float r = sqrtf(u[i]);
            for (int j = 0; j < n; j++)
                m[i * n + j] = ggx_visible_normal(d, &f, r * c[j], r * sn[j]);
        }
        return;
    }
    /* Beckmann's slope x depends on u.x only, slope y on u.y only */
    beckmann_visible_frame f = beckmann_visible_frame_at(d, wi);
    float x[MAX_N], y[MAX_N];
    for (int i = 0; i < n; i++) {
        x[i] = beckmann_visible_slopes(f.cos_t, (vec2){u[i], 0.5f}).x;
        y[i] = beckmann_visible_slopes(f.cos_t, (vec2){0.5f, u[i]}).y;
    }
    for (int i = 0; i < n; i++)
        for (int j = 0; j < n; j++)
            m[i * n + j] = beckmann_visible_normal(d, &f, (vec2){x[i], y[j]});
}

/* Density of microfacet_sample choosing m: the visible-normal distribution
 * D_wi(m) = G1(wi, m) max(0, wi.m) D(m) / cos(wi) (Heitz & d'Eon 2014), or
 * D(m) cos(theta_m). */
float microfacet_pdf(const microfacet *d, vec3 wi, vec3 m)
{
    float D = microfacet_D(d, m);
    if (d->visible)
        return D * microfacet_G1(d, wi, m) * fabsf(vdot(wi, m)) / wi.z;
    return D * m.z;
}

/* D's roughness enters through (x^2 + y^2) with x = m.x / au, y = m.y / av,
 * and through the normalisation 1 / (au av): for Beckmann
 * log D = -(x^2 + y^2) / cos^2 - log(au av) + const, so
 * d log D / d au = 2 x^2 / (au cos^2) - 1 / au; for GGX
 * log D = -2 log(x^2 + y^2 + cos^2) - log(au av) + const, so
 * d log D / d au = 4 x^2 / (au t) - 1 / au with t = x^2 + y^2 + cos^2. */
void microfacet_dlogD(const microfacet *d, vec3 m, float *du, float *dv)
{
    *du = *dv = 0.f;
    if (microfacet_D(d, m) == 0.f)
        return;
    double x2 = sqrf(m.x / d->au), y2 = sqrf(m.y / d->av), c2 = (double)m.z * m.z;
    double scale = d->kind == MICROFACET_BECKMANN ? 2.0 / c2 : 4.0 / (x2 + y2 + c2);
    *du = (float)((scale * x2 - 1.0) / d->au);
    *dv = (float)((scale * y2 - 1.0) / d->av);
}

/* G1 depends on the roughness through s = alpha^2 tan^2 = (au^2 vx^2 +
 * av^2 vy^2) / vz^2, with d s / d au = 2 au vx^2 / vz^2. GGX: G1 = 2 / (1 +
 * r), r = sqrt(1 + s), so d log G1 / d s = -1 / (2 r (1 + r)). Beckmann:
 * G1 = 1 / (1 + Lambda(a)), a = s^(-1/2), d Lambda / d a = -exp(-a^2) /
 * (2 sqrt(pi) a^2) (the erf terms cancel), d a / d s = -a^3 / 2. */
static double dlogG1_ds(const microfacet *d, double s)
{
    if (d->kind == MICROFACET_GGX) {
        double r = sqrt(1.0 + s);
        return -1.0 / (2.0 * r * (1.0 + r));
    }
    double a = 1.0 / sqrt(s);
    double lambda = 0.5 * (erf(a) - 1.0) + exp(-a * a) / (2.0 * a * SQRT_PI_D);
    double dlambda_da = -exp(-a * a) / (2.0 * SQRT_PI_D * a * a);
    double da_ds = -0.5 * a * a * a;
    return -dlambda_da * da_ds / (1.0 + lambda);
}

void microfacet_dlogG1(const microfacet *d, vec3 v, vec3 m, float *du, float *dv)
{
    *du = *dv = 0.f;
    if (vdot(v, m) * v.z <= 0.f)
        return;
    double vx2 = (double)v.x * v.x, vy2 = (double)v.y * v.y, vz2 = (double)v.z * v.z;
    double s = ((double)d->au * d->au * vx2 + (double)d->av * d->av * vy2) / vz2;
    if (!(s > 0.0))
        return;
    double dlog_ds = dlogG1_ds(d, s);
    *du = (float)(dlog_ds * 2.0 * d->au * vx2 / vz2);
    *dv = (float)(dlog_ds * 2.0 * d->av * vy2 / vz2);
}

void microfacet_backward(const microfacet_params *p, const surface_hit *hit, float g_u, float g_v, int clamped_u,
                         int clamped_v, uint64_t *nonfinite)
{
    if (clamped_u)
        g_u = 0.f;
    if (clamped_v)
        g_v = 0.f;
    if (p->alpha_v == p->alpha_u) {
        texture_backward(p->alpha_u, hit, v3s(g_u + g_v), nonfinite);
        return;
    }
    texture_backward(p->alpha_u, hit, v3s(g_u), nonfinite);
    texture_backward(p->alpha_v, hit, v3s(g_v), nonfinite);
}

/* GGX: log D = -log(pi au av) - 2 log t, t = x^2 + y^2 + c^2 (x = m.x / au,
 * y = m.y / av, c = m.z); Beckmann: log D = -(x^2 + y^2) / c^2 - 4 log c
 * + const. */
vec3 microfacet_dlogD_dm(const microfacet *d, vec3 m)
{
    if (microfacet_D(d, m) == 0.f)
        return v3s(0.f);
    double x = m.x / d->au, y = m.y / d->av, c = m.z;
    if (d->kind == MICROFACET_GGX) {
        double k = -4.0 / (x * x + y * y + c * c);
        return v3((float)(k * x / d->au), (float)(k * y / d->av), (float)(k * c));
    }
    double c2 = c * c;
    return v3((float)(-2.0 * x / (d->au * c2)), (float)(-2.0 * y / (d->av * c2)),
              (float)(2.0 * (x * x + y * y) / (c2 * c) - 4.0 / c));
}

/* G1 depends on v through s = (au^2 vx^2 + av^2 vy^2) / vz^2 (the sign test
 * against m is piecewise constant). */
vec3 microfacet_dlogG1_dv(const microfacet *d, vec3 v, vec3 m)
{
    if (vdot(v, m) * v.z <= 0.f)
        return v3s(0.f);
    double a2x = (double)d->au * d->au * v.x, a2y = (double)d->av * d->av * v.y, vz = v.z;
    double num = a2x * v.x + a2y * v.y, s = num / (vz * vz);
    if (!(s > 0.0))
        return v3s(0.f);
    double k = dlogG1_ds(d, s) * 2.0 / (vz * vz);
    return v3((float)(k * a2x), (float)(k * a2y), (float)(-k * num / vz));
}

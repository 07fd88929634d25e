/* BSDFs in the local shading frame (z = shading normal): diffuse, null,
 * smooth and rough conductors, smooth dielectric, and the two-sided adapter.
 *
 * Conventions follow Mitsuba 3 so that scenes written for it render the same:
 * wi points towards the previous vertex (the camera side), wo is sampled;
 * bsdf_eval returns f(wi, wo) |cos(wo)|; a sample's weight is
 * f |cos(wo)| / pdf, and Dirac lobes report their weight with pdf = 1. */
#include <string.h>
#include <strings.h>

#include "core/sampling.h"
#include "transport/scene.h"

#define SQRT_PI_D 1.7724538509055160273
#define INV_SQRT_PI_D 0.56418958354775628695

/* ------------------------------------------------------------ small helpers */

static vec3 texture_or(const texture *tex, const surface_hit *hit, vec3 fallback)
{
    if (!tex)
        return fallback;
    vec2 uv = hit ? hit->uv : (vec2){0.f, 0.f};
    return texture_eval(tex, uv);
}

/* Mitsuba's `twosided` adapter (same BSDF on both faces): a query from the
 * back face is mirrored through the surface plane, evaluated as a front-face
 * query, and (for sampling) the result is mirrored back. Dielectric and null
 * are already two-sided. Returns 1 when the query was mirrored. */
static int twosided_mirror(const bsdf *b, vec3 *wi, vec3 *wo)
{
    if (!b->twosided || wi->z >= 0.f || b->type == BSDF_DIELECTRIC || b->type == BSDF_NULL)
        return 0;
    wi->z = -wi->z;
    if (wo)
        wo->z = -wo->z;
    return 1;
}

static vec3 reflect_local(vec3 w) { return v3(-w.x, -w.y, w.z); }

/* Mirror reflection of w about the microfacet normal m. */
static vec3 reflect_about(vec3 w, vec3 m) { return vsub(vscale(m, 2.f * vdot(w, m)), w); }

/* ----------------------------------------------------------------- Fresnel */

/* Unpolarised Fresnel reflectance of a conductor with complex relative IOR
 * eta + i k, for 0 <= cos_i <= 1 (light arriving from the dielectric side).
 * Closed form of the average of |r_s|^2 and |r_p|^2, with a^2 + b^2 =
 * |eta_c^2 - sin^2| and a = Re sqrt(eta_c^2 - sin^2) (K. D. Moeller, Optics,
 * 1988; the same expression as Mitsuba's fresnel_conductor). Double precision
 * keeps the cancellation in (term1 - term2) harmless at normal incidence. */
static float fresnel_conductor(float cos_i, float eta, float k)
{
    double c = cos_i, c2 = c * c, s2 = 1.0 - c2, s4 = s2 * s2;
    double t = (double)eta * eta - (double)k * k - s2;
    double a2b2 = sqrt(fmax(t * t + 4.0 * (double)eta * eta * (double)k * k, 0.0));
    double a = sqrt(fmax(0.5 * (a2b2 + t), 0.0));
    double term1 = a2b2 + c2, term2 = 2.0 * c * a;
    double rs = (term1 - term2) / (term1 + term2);
    double term3 = a2b2 * c2 + s4, term4 = term2 * s2;
    double rp = rs * (term3 - term4) / (term3 + term4);
    return (float)(0.5 * (rs + rp));
}

static vec3 fresnel_conductor_rgb(float cos_i, vec3 eta, vec3 k)
{
    return v3(fresnel_conductor(cos_i, eta.x, k.x), fresnel_conductor(cos_i, eta.y, k.y),
              fresnel_conductor(cos_i, eta.z, k.z));
}

/* Unpolarised Fresnel reflectance of a dielectric interface with relative IOR
 * eta = n_inside / n_outside (the normal points outside). cos_i may be
 * negative (arriving from inside). Outputs, as in Mitsuba's fresnel():
 * cos_t, the signed cosine of the refracted direction (opposite side to wi;
 * 0 under total internal reflection), eta_it = n_t / n_i along the direction
 * of travel, and eta_ti = 1 / eta_it, which scales the tangential components
 * of the refracted direction (Snell: sin_t = eta_ti sin_i). */
static float fresnel_dielectric(float cos_i, float eta, float *cos_t, float *eta_it, float *eta_ti)
{
    int outside = cos_i >= 0.f;
    float it = outside ? eta : 1.f / eta, ti = outside ? 1.f / eta : eta;
    float cos_t2 = 1.f - ti * ti * (1.f - cos_i * cos_i);
    float ci = fabsf(cos_i), ct = safe_sqrtf(cos_t2);
    *eta_it = it;
    *eta_ti = ti;
    *cos_t = outside ? -ct : ct;
    if (eta == 1.f)
        return 0.f; /* index-matched: no reflection */
    if (ci == 0.f || cos_t2 <= 0.f)
        return 1.f; /* grazing incidence or total internal reflection */
    /* Fresnel amplitude ratios of the s- and p-polarised waves. */
    float rs = (ci - it * ct) / (ci + it * ct);
    float rp = (ct - it * ci) / (ct + it * ci);
    return 0.5f * (rs * rs + rp * rp);
}

/* ---------------------------------------------------- microfacet normal NDF */

/* Beckmann or GGX (Trowbridge-Reitz) normal distribution with anisotropic
 * roughness (Walter et al. 2007, "Microfacet models for refraction through
 * rough surfaces"), shadowing by Smith's separable approximation. */
typedef struct microfacet {
    microfacet_kind kind;
    float au, av;
    int visible;
} microfacet;

static microfacet microfacet_of(const bsdf *b)
{
    /* Mitsuba clamps the roughness to 1e-4 to keep D finite. */
    microfacet d = {b->distribution, maxf(b->alpha_u, 1e-4f), maxf(b->alpha_v, 1e-4f), b->sample_visible};
    return d;
}

/* D(m): Walter et al. eq. 25 (Beckmann) and eq. 33 (GGX), anisotropic form. */
static float microfacet_D(const microfacet *d, vec3 m)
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
static float microfacet_G1(const microfacet *d, vec3 v, vec3 m)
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
 * sample the projected hemisphere as a disk warped towards wi, unstretch. */
static vec3 ggx_sample_visible(const microfacet *d, vec3 wi, vec2 u)
{
    vec3 vh = vnormalize(v3(d->au * wi.x, d->av * wi.y, wi.z));
    float len2 = vh.x * vh.x + vh.y * vh.y;
    vec3 t1 = len2 > 0.f ? vscale(v3(-vh.y, vh.x, 0.f), 1.f / sqrtf(len2)) : v3(1.f, 0.f, 0.f);
    vec3 t2 = vcross(vh, t1);
    float r = sqrtf(u.x), phi = 2.f * PI_F * u.y;
    float p1 = r * cosf(phi), p2 = r * sinf(phi);
    float s = 0.5f * (1.f + vh.z);
    p2 = (1.f - s) * safe_sqrtf(1.f - p1 * p1) + s * p2;
    vec3 nh = vadd(vadd(vscale(t1, p1), vscale(t2, p2)), vscale(vh, safe_sqrtf(1.f - p1 * p1 - p2 * p2)));
    return vnormalize(v3(d->au * nh.x, d->av * nh.y, maxf(nh.z, 0.f)));
}

/* Beckmann visible normals: stretch, sample unit-roughness slopes at the
 * stretched elevation, rotate to wi's azimuth, unstretch (Heitz & d'Eon 2014). */
static vec3 beckmann_sample_visible(const microfacet *d, vec3 wi, vec2 u)
{
    vec3 w = vnormalize(v3(d->au * wi.x, d->av * wi.y, wi.z));
    float sin_t = sqrtf(w.x * w.x + w.y * w.y);
    float cos_phi = sin_t > 0.f ? w.x / sin_t : 1.f, sin_phi = sin_t > 0.f ? w.y / sin_t : 0.f;
    vec2 sl = beckmann_visible_slopes(w.z, u);
    float sx = (cos_phi * sl.x - sin_phi * sl.y) * d->au;
    float sy = (sin_phi * sl.x + cos_phi * sl.y) * d->av;
    return vnormalize(v3(-sx, -sy, 1.f));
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

static vec3 microfacet_sample(const microfacet *d, vec3 wi, vec2 u)
{
    if (!d->visible)
        return microfacet_sample_all(d, u);
    return d->kind == MICROFACET_GGX ? ggx_sample_visible(d, wi, u) : beckmann_sample_visible(d, wi, u);
}

/* Density of microfacet_sample choosing m: the visible-normal distribution
 * D_wi(m) = G1(wi, m) max(0, wi.m) D(m) / cos(wi) (Heitz & d'Eon 2014), or
 * D(m) cos(theta_m). */
static float microfacet_pdf(const microfacet *d, vec3 wi, vec3 m)
{
    float D = microfacet_D(d, m);
    if (d->visible)
        return D * microfacet_G1(d, wi, m) * fabsf(vdot(wi, m)) / wi.z;
    return D * m.z;
}

/* ------------------------------------------------------------------- lobes */

/* Rough conductor f cos(wo) = F(wi.m) D(m) G1(wi) G1(wo) / (4 cos_i), with m
 * the half vector (Walter et al. 2007 eq. 20); one-sided like Mitsuba. */
static vec3 roughconductor_eval(const bsdf *b, const surface_hit *hit, vec3 wi, vec3 wo)
{
    if (wi.z <= 0.f || wo.z <= 0.f)
        return v3s(0.f);
    microfacet d = microfacet_of(b);
    vec3 m = vnormalize(vadd(wi, wo));
    float D = microfacet_D(&d, m);
    if (D == 0.f)
        return v3s(0.f);
    float G = microfacet_G1(&d, wi, m) * microfacet_G1(&d, wo, m);
    vec3 F = fresnel_conductor_rgb(vdot(wi, m), b->eta, b->k);
    vec3 spec = texture_or(b->specular_reflectance, hit, v3s(1.f));
    return vscale(vmul(F, spec), D * G / (4.f * wi.z));
}

/* Density of wo: density of its half vector times the reflection Jacobian
 * d(omega_m) / d(omega_o) = 1 / (4 wo.m) (Walter et al. eq. 14). */
static float roughconductor_pdf(const bsdf *b, vec3 wi, vec3 wo)
{
    if (wi.z <= 0.f || wo.z <= 0.f)
        return 0.f;
    vec3 m = vnormalize(vadd(wi, wo));
    if (vdot(wi, m) <= 0.f || vdot(wo, m) <= 0.f)
        return 0.f;
    microfacet d = microfacet_of(b);
    return microfacet_pdf(&d, wi, m) / (4.f * vdot(wo, m));
}

static int roughconductor_sample(const bsdf *b, const surface_hit *hit, vec3 wi, vec2 u, bsdf_sample *out)
{
    if (wi.z <= 0.f)
        return 0;
    microfacet d = microfacet_of(b);
    vec3 m = microfacet_sample(&d, wi, u);
    vec3 wo = reflect_about(wi, m);
    float wom = vdot(wo, m);
    float pdf = microfacet_pdf(&d, wi, m);
    if (!(pdf > 0.f) || wo.z <= 0.f || wom <= 0.f)
        return 0;
    /* weight = f cos_o / pdf; with visible normals D, G1(wi) and cos_i cancel,
     * leaving F G1(wo) (Heitz & d'Eon 2014). */
    float w;
    if (d.visible)
        w = microfacet_G1(&d, wo, m);
    else
        w = microfacet_G1(&d, wi, m) * microfacet_G1(&d, wo, m) * vdot(wi, m) / (wi.z * m.z);
    vec3 F = fresnel_conductor_rgb(vdot(wi, m), b->eta, b->k);
    vec3 spec = texture_or(b->specular_reflectance, hit, v3s(1.f));
    out->wo = wo;
    out->weight = vscale(vmul(F, spec), w);
    out->pdf = pdf / (4.f * wom);
    out->eta = 1.f;
    out->delta = 0;
    return visfinite(out->weight);
}

/* Smooth dielectric: Dirac reflection and refraction, the lobe chosen with
 * probability F and 1 - F so that the Fresnel factors cancel in the weights.
 * Radiance is not conserved across the interface: L / n^2 is (Veach 1997,
 * sec. 5.2). Tracing importance-style from the camera, the radiance seen on
 * wi's side is T (n_i / n_t)^2 times the radiance arriving from the refracted
 * side, so the refraction weight carries eta_ti^2 = (n_i / n_t)^2: entering
 * glass of relative IOR eta it is T / eta^2, leaving it T eta^2 (Mitsuba's
 * `sqr(eta_ti)` factor in radiance mode). */
static int dielectric_sample(const bsdf *b, const surface_hit *hit, vec3 wi, float u1, bsdf_sample *out)
{
    float cos_t, eta_it, eta_ti;
    float F = fresnel_dielectric(wi.z, b->eta_rel, &cos_t, &eta_it, &eta_ti);
    out->pdf = 1.f;
    out->delta = 1;
    if (u1 < F || F >= 1.f) {
        out->wo = reflect_local(wi);
        out->weight = texture_or(b->specular_reflectance, hit, v3s(1.f));
        out->eta = 1.f;
    } else {
        out->wo = v3(-eta_ti * wi.x, -eta_ti * wi.y, cos_t);
        out->weight = vscale(texture_or(b->specular_transmittance, hit, v3s(1.f)), eta_ti * eta_ti);
        out->eta = eta_it; /* relative IOR crossed, as Mitsuba's bs.eta */
    }
    return 1;
}

/* --------------------------------------------------------------- interface */

int bsdf_is_smooth(const bsdf *b)
{
    return b->type == BSDF_DIFFUSE || b->type == BSDF_ROUGHCONDUCTOR;
}

vec3 bsdf_eval(const bsdf *b, const surface_hit *hit, vec3 wi, vec3 wo)
{
    twosided_mirror(b, &wi, &wo);
    switch (b->type) {
    case BSDF_DIFFUSE:
        /* Lambertian f = R / pi, one-sided (zero unless both directions are
         * above the surface), as Mitsuba's `diffuse`. */
        if (wi.z <= 0.f || wo.z <= 0.f)
            return v3s(0.f);
        return vscale(texture_or(b->reflectance, hit, v3s(0.5f)), INV_PI_F * wo.z);
    case BSDF_ROUGHCONDUCTOR:
        return roughconductor_eval(b, hit, wi, wo);
    case BSDF_NULL:
    case BSDF_CONDUCTOR:
    case BSDF_DIELECTRIC:
        break;
    }
    return v3s(0.f);
}

float bsdf_pdf(const bsdf *b, const surface_hit *hit, vec3 wi, vec3 wo)
{
    (void)hit;
    twosided_mirror(b, &wi, &wo);
    switch (b->type) {
    case BSDF_DIFFUSE:
        return wi.z > 0.f && wo.z > 0.f ? warp_cosine_hemisphere_pdf(wo) : 0.f;
    case BSDF_ROUGHCONDUCTOR:
        return roughconductor_pdf(b, wi, wo);
    case BSDF_NULL:
    case BSDF_CONDUCTOR:
    case BSDF_DIELECTRIC:
        break;
    }
    return 0.f;
}

int bsdf_sample_dir(const bsdf *b, const surface_hit *hit, vec3 wi, float u1, vec2 u2, bsdf_sample *out)
{
    memset(out, 0, sizeof *out);
    int mirrored = twosided_mirror(b, &wi, NULL);
    int ok = 0;
    switch (b->type) {
    case BSDF_DIFFUSE:
        if (wi.z <= 0.f)
            break;
        out->wo = warp_cosine_hemisphere(u2);
        out->pdf = warp_cosine_hemisphere_pdf(out->wo);
        out->weight = texture_or(b->reflectance, hit, v3s(0.5f)); /* (R / pi) cos / (cos / pi) */
        out->eta = 1.f;
        ok = out->pdf > 0.f;
        break;
    case BSDF_NULL:
        out->wo = vneg(wi);
        out->weight = v3s(1.f);
        out->pdf = 1.f;
        out->eta = 1.f;
        out->delta = 1;
        ok = 1;
        break;
    case BSDF_CONDUCTOR:
        if (wi.z <= 0.f)
            break;
        out->wo = reflect_local(wi);
        out->weight = vmul(texture_or(b->specular_reflectance, hit, v3s(1.f)),
                           fresnel_conductor_rgb(wi.z, b->eta, b->k));
        out->pdf = 1.f;
        out->eta = 1.f;
        out->delta = 1;
        ok = 1;
        break;
    case BSDF_ROUGHCONDUCTOR:
        ok = roughconductor_sample(b, hit, wi, u2, out);
        break;
    case BSDF_DIELECTRIC:
        ok = dielectric_sample(b, hit, wi, u1, out);
        break;
    }
    if (!ok) {
        memset(out, 0, sizeof *out);
        return 0;
    }
    if (mirrored)
        out->wo.z = -out->wo.z;
    return 1;
}

/* ------------------------------------------------------------ named tables */

/* Mitsuba 3's named IORs (include/mitsuba/render/ior.h; mostly Hecht, Optics,
 * 4th ed., 0-20 C at ~589 nm). Names are matched case-insensitively, as
 * Mitsuba lower-cases them. */
static const struct { const char *name; float ior; } ior_table[] = {
    {"vacuum", 1.0f},
    {"helium", 1.000036f},
    {"hydrogen", 1.000132f},
    {"air", 1.000277f},
    {"carbon dioxide", 1.00045f},
    {"water", 1.3330f},
    {"acetone", 1.36f},
    {"ethanol", 1.361f},
    {"carbon tetrachloride", 1.461f},
    {"glycerol", 1.4729f},
    {"benzene", 1.501f},
    {"silicone oil", 1.52045f},
    {"bromine", 1.661f},
    {"water ice", 1.31f},
    {"fused quartz", 1.458f},
    {"pyrex", 1.470f},
    {"acrylic glass", 1.49f},
    {"polypropylene", 1.49f},
    {"bk7", 1.5046f},
    {"sodium chloride", 1.544f},
    {"amber", 1.55f},
    {"pet", 1.5750f},
    {"diamond", 2.419f},
};

int bsdf_lookup_ior(const char *name, float *ior)
{
    for (size_t i = 0; i < sizeof ior_table / sizeof ior_table[0]; i++)
        if (strcasecmp(name, ior_table[i].name) == 0) {
            *ior = ior_table[i].ior;
            return 1;
        }
    return 0;
}

/* RGB complex IORs of Mitsuba's conductor presets. Mitsuba (like PBRT) ships
 * the Luxpop/Palik spectra (data/ior/<name>.{eta,k}.spd); these linear-sRGB
 * triples are those spectra integrated against the sRGB colour matching
 * functions, as tabulated by the Tungsten renderer (ComplexIorData.hpp) and
 * reused by Nori and other RGB renderers -- not point samples at one
 * wavelength per channel. Mitsuba's RGB mode does its own spectral-to-RGB
 * conversion and its spectral modes never reduce to three numbers, so
 * renders agree closely but not exactly. Mitsuba's "_palik" variants are
 * alternative measurements of the same materials; they map to the same
 * triple here. "none" is Mitsuba's default: eta 0, k 1, a perfect mirror. */
enum { CONDUCTOR_PLAIN = 1, CONDUCTOR_PALIK = 2 }; /* which of "X" and "X_palik" Mitsuba offers */
static const struct { const char *name; int variants; vec3 eta, k; } conductor_table[] = {
    {"none", CONDUCTOR_PLAIN, {0.f, 0.f, 0.f}, {1.f, 1.f, 1.f}},
    {"a-C", CONDUCTOR_PLAIN, {2.9440999183f, 2.2271502925f, 1.9681668794f}, {0.8874329109f, 0.7993216383f, 0.8152862927f}},
    {"Ag", CONDUCTOR_PLAIN, {0.1552646489f, 0.1167232965f, 0.1383806959f}, {4.8283433224f, 3.1222459278f, 2.1469504455f}},
    {"Al", CONDUCTOR_PLAIN, {1.6574599595f, 0.8803689579f, 0.5212287346f}, {9.2238691996f, 6.2695232477f, 4.8370012281f}},
    {"AlAs", CONDUCTOR_PLAIN | CONDUCTOR_PALIK, {3.6051023902f, 3.2329365777f, 2.2175611545f}, {0.0006670247f, -0.0004999400f, 0.0074261204f}},
    {"AlSb", CONDUCTOR_PLAIN | CONDUCTOR_PALIK, {-0.0485225705f, 4.1427547893f, 4.6697691348f}, {-0.0363741915f, 0.0937665154f, 1.3007390124f}},
    {"Au", CONDUCTOR_PLAIN, {0.1431189557f, 0.3749570432f, 1.4424785571f}, {3.9831604247f, 2.3857207478f, 1.6032152899f}},
    {"Be", CONDUCTOR_PLAIN | CONDUCTOR_PALIK, {4.1850592788f, 3.1850604423f, 2.7840913457f}, {3.8354398268f, 3.0101260162f, 2.8690088743f}},
    {"Cr", CONDUCTOR_PLAIN, {4.3696828663f, 2.9167024892f, 1.6547005413f}, {5.2064337956f, 4.2313645277f, 3.7549467933f}},
    {"CsI", CONDUCTOR_PLAIN | CONDUCTOR_PALIK, {2.1449030413f, 1.7023164587f, 1.6624194173f}, {0.f, 0.f, 0.f}},
    {"Cu", CONDUCTOR_PLAIN | CONDUCTOR_PALIK, {0.2004376970f, 0.9240334304f, 1.1022119527f}, {3.9129485033f, 2.4528477015f, 2.1421879552f}},
    {"Cu2O", CONDUCTOR_PLAIN | CONDUCTOR_PALIK, {3.5492833755f, 2.9520622449f, 2.7369202137f}, {0.1132179294f, 0.1946659670f, 0.6001681264f}},
    {"CuO", CONDUCTOR_PLAIN | CONDUCTOR_PALIK, {3.2453822204f, 2.4496293965f, 2.1974114493f}, {0.5202739621f, 0.5707372756f, 0.7172250613f}},
    {"d-C", CONDUCTOR_PLAIN | CONDUCTOR_PALIK, {2.7112524747f, 2.3185812849f, 2.2288565009f}, {0.f, 0.f, 0.f}},
    {"Hg", CONDUCTOR_PLAIN | CONDUCTOR_PALIK, {2.3989314904f, 1.4400254917f, 0.9095512090f}, {6.3276269444f, 4.3719414152f, 3.4217899270f}},
    {"HgTe", CONDUCTOR_PLAIN | CONDUCTOR_PALIK, {4.7795267752f, 3.2309984581f, 2.6600252401f}, {1.6319827058f, 1.5808189339f, 1.7295753852f}},
    {"Ir", CONDUCTOR_PLAIN | CONDUCTOR_PALIK, {3.0864098394f, 2.0821938440f, 1.6178866805f}, {5.5921510077f, 4.0671757150f, 3.2672611269f}},
    {"K", CONDUCTOR_PLAIN | CONDUCTOR_PALIK, {0.0640493070f, 0.0464100621f, 0.0381842017f}, {2.1042155920f, 1.3489364357f, 0.9132113889f}},
    {"Li", CONDUCTOR_PLAIN | CONDUCTOR_PALIK, {0.2657871942f, 0.1956102432f, 0.2209198538f}, {3.5401743407f, 2.3111306542f, 1.6685930000f}},
    {"MgO", CONDUCTOR_PLAIN | CONDUCTOR_PALIK, {2.0895885542f, 1.6507224525f, 1.5948759692f}, {0.f, 0.f, 0.f}},
    {"Mo", CONDUCTOR_PLAIN | CONDUCTOR_PALIK, {4.4837010280f, 3.5254578255f, 2.7760769438f}, {4.1111307988f, 3.4208716252f, 3.1506031404f}},
    {"Na", CONDUCTOR_PALIK, {0.0602665320f, 0.0561412435f, 0.0619909494f}, {3.1792906496f, 2.1124800781f, 1.5790940266f}},
    {"Nb", CONDUCTOR_PLAIN | CONDUCTOR_PALIK, {3.4201353595f, 2.7901921379f, 2.3955856658f}, {3.4413817900f, 2.7376437930f, 2.5799132708f}},
    {"Ni", CONDUCTOR_PALIK, {2.3672753521f, 1.6633583302f, 1.4670554172f}, {4.4988329911f, 3.0501643957f, 2.3454274399f}},
    {"Rh", CONDUCTOR_PLAIN | CONDUCTOR_PALIK, {2.5857954933f, 1.8601866068f, 1.5544279524f}, {6.7822927110f, 4.7029501026f, 3.9760892461f}},
    {"Se", CONDUCTOR_PLAIN | CONDUCTOR_PALIK, {4.0592611085f, 2.8426947380f, 2.8207582835f}, {0.7543791750f, 0.6385150558f, 0.5215872029f}},
    {"SiC", CONDUCTOR_PLAIN | CONDUCTOR_PALIK, {3.1723450205f, 2.5259677964f, 2.4793623897f}, {0.0000007284f, -0.0000006859f, 0.0000100150f}},
    {"SnTe", CONDUCTOR_PLAIN | CONDUCTOR_PALIK, {4.5251865890f, 1.9811525984f, 1.2816819226f}, {0.f, 0.f, 0.f}},
    {"Ta", CONDUCTOR_PLAIN | CONDUCTOR_PALIK, {2.0625846607f, 2.3930915569f, 2.6280684948f}, {2.4080467973f, 1.7413705864f, 1.9470377016f}},
    {"Te", CONDUCTOR_PLAIN | CONDUCTOR_PALIK, {7.3908396088f, 4.4821028985f, 2.6370708478f}, {3.2561412892f, 3.5273908133f, 3.2921683116f}},
    {"ThF4", CONDUCTOR_PLAIN | CONDUCTOR_PALIK, {1.8307187117f, 1.4422274283f, 1.3876488528f}, {0.f, 0.f, 0.f}},
    {"TiC", CONDUCTOR_PLAIN | CONDUCTOR_PALIK, {3.7004673762f, 2.8374356509f, 2.5823030278f}, {3.2656905818f, 2.3515586388f, 2.1727857800f}},
    {"TiN", CONDUCTOR_PLAIN | CONDUCTOR_PALIK, {1.6484691607f, 1.1504482522f, 1.3797795097f}, {3.3684596226f, 1.9434888540f, 1.1020123347f}},
    {"TiO2", CONDUCTOR_PLAIN | CONDUCTOR_PALIK, {3.4566203131f, 2.8017076558f, 2.9051485020f}, {0.0001026662f, -0.0000897534f, 0.0006356902f}},
    {"VC", CONDUCTOR_PLAIN | CONDUCTOR_PALIK, {3.6575665991f, 2.7527298065f, 2.5326814570f}, {3.0683516659f, 2.1986687713f, 1.9631816252f}},
    {"VN", CONDUCTOR_PLAIN | CONDUCTOR_PALIK, {2.8656011588f, 2.1191817791f, 1.9400767149f}, {3.0323264950f, 2.0561075580f, 1.6162930914f}},
    {"V", CONDUCTOR_PALIK, {4.2775126218f, 3.5131538236f, 2.7611257461f}, {3.4911844504f, 2.8893580874f, 3.1116965117f}},
    {"W", CONDUCTOR_PLAIN, {4.3707029924f, 3.3002972445f, 2.9982666528f}, {3.5006778591f, 2.6048652781f, 2.2731930614f}},
};

int bsdf_lookup_conductor(const char *name, vec3 *eta, vec3 *k)
{
    /* Mitsuba's preset names are data file names, so matching is case-sensitive. */
    size_t n = strlen(name);
    int palik = n > 6 && strcmp(name + n - 6, "_palik") == 0;
    size_t base = palik ? n - 6 : n;
    for (size_t i = 0; i < sizeof conductor_table / sizeof conductor_table[0]; i++) {
        const char *entry = conductor_table[i].name;
        if (strlen(entry) != base || strncmp(name, entry, base) != 0)
            continue;
        if (!(conductor_table[i].variants & (palik ? CONDUCTOR_PALIK : CONDUCTOR_PLAIN)))
            return 0;
        *eta = conductor_table[i].eta;
        *k = conductor_table[i].k;
        return 1;
    }
    return 0;
}

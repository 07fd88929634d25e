/* Fresnel equations of conductors and dielectrics. */
#include "fresnel.h"

#include <math.h>

/* Unpolarised Fresnel reflectance of a conductor with complex relative IOR
 * eta + i k, for 0 <= cos_i <= 1 (light arriving from the dielectric side).
 * Closed form of the average of |r_s|^2 and |r_p|^2, with a^2 + b^2 =
 * |eta_c^2 - sin^2| and a = Re sqrt(eta_c^2 - sin^2) (K. D. Moeller, Optics,
 * 1988; the same expression as Mitsuba's fresnel_conductor). Double precision
 * keeps the cancellation in (term1 - term2) harmless at normal incidence. */
float fresnel_conductor(float cos_i, float eta, float k)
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

vec3 fresnel_conductor_rgb(float cos_i, vec3 eta, vec3 k)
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
float fresnel_dielectric(float cos_i, float eta, float *cos_t, float *eta_it, float *eta_ti)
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

/* The derivative of fresnel_conductor's closed form, term by term: with
 * s2 = 1 - c^2, t = eta^2 - k^2 - s2 (dt/dc = 2c), a2b2 = sqrt(t^2 + 4 eta^2
 * k^2), a = sqrt((a2b2 + t) / 2), rs = (T1 - T2) / (T1 + T2) and rp = rs q,
 * q = (T3 - T4) / (T3 + T4); a ratio (X - Y) / (X + Y) has derivative
 * 2 (Y dX - X dY) / (X + Y)^2. */
float fresnel_conductor_dcos(float cos_i, float eta, float k)
{
    double c = cos_i, c2 = c * c, s2 = 1.0 - c2, s4 = s2 * s2;
    double t = (double)eta * eta - (double)k * k - s2, dt = 2.0 * c;
    double a2b2 = sqrt(fmax(t * t + 4.0 * (double)eta * eta * (double)k * k, 0.0));
    double da2b2 = a2b2 > 0.0 ? t * dt / a2b2 : 0.0;
    double a = sqrt(fmax(0.5 * (a2b2 + t), 0.0));
    double da = a > 1e-12 ? (da2b2 + dt) / (4.0 * a) : 0.0;
    double T1 = a2b2 + c2, dT1 = da2b2 + 2.0 * c;
    double T2 = 2.0 * c * a, dT2 = 2.0 * a + 2.0 * c * da;
    double rs = (T1 - T2) / (T1 + T2), drs = 2.0 * (T2 * dT1 - T1 * dT2) / ((T1 + T2) * (T1 + T2));
    double T3 = a2b2 * c2 + s4, dT3 = da2b2 * c2 + 2.0 * c * a2b2 - 4.0 * c * s2;
    double T4 = T2 * s2, dT4 = dT2 * s2 - 2.0 * c * T2;
    double q = (T3 - T4) / (T3 + T4), dq = 2.0 * (T4 * dT3 - T3 * dT4) / ((T3 + T4) * (T3 + T4));
    double d = 0.5 * (drs + drs * q + rs * dq);
    return isfinite(d) ? (float)d : 0.f;
}

/* The same closed form differentiated along the IOR at a fixed angle: with
 * x = eta or k, dt/dx = 2 eta or -2 k, d(a2b2)/dx = (t dt/dx + d(4 eta^2
 * k^2)/dx / 2) / a2b2, and the ratios as in fresnel_conductor_dcos (only
 * a2b2 and a vary; c and s2 are fixed). */
static double conductor_dior(double c, double eta, double k, double dt, double dprod)
{
    double c2 = c * c, s2 = 1.0 - c2, s4 = s2 * s2;
    double t = eta * eta - k * k - s2;
    double a2b2 = sqrt(fmax(t * t + 4.0 * eta * eta * k * k, 0.0));
    double da2b2 = a2b2 > 0.0 ? (t * dt + 0.5 * dprod) / a2b2 : 0.0;
    double a = sqrt(fmax(0.5 * (a2b2 + t), 0.0));
    double da = a > 1e-12 ? (da2b2 + dt) / (4.0 * a) : 0.0;
    double T1 = a2b2 + c2, dT1 = da2b2;
    double T2 = 2.0 * c * a, dT2 = 2.0 * c * da;
    double rs = (T1 - T2) / (T1 + T2), drs = 2.0 * (T2 * dT1 - T1 * dT2) / ((T1 + T2) * (T1 + T2));
    double T3 = a2b2 * c2 + s4, dT3 = da2b2 * c2;
    double T4 = T2 * s2, dT4 = dT2 * s2;
    double q = (T3 - T4) / (T3 + T4), dq = 2.0 * (T4 * dT3 - T3 * dT4) / ((T3 + T4) * (T3 + T4));
    double d = 0.5 * (drs + drs * q + rs * dq);
    return isfinite(d) ? d : 0.0;
}

void fresnel_conductor_dior(float cos_i, float eta, float k, float *dF_deta, float *dF_dk)
{
    double e = eta, kk = k;
    /* d(4 eta^2 k^2) = 8 eta k^2 deta + 8 eta^2 k dk */
    *dF_deta = (float)conductor_dior(cos_i, e, kk, 2.0 * e, 8.0 * e * kk * kk);
    *dF_dk = (float)conductor_dior(cos_i, e, kk, -2.0 * kk, 8.0 * e * e * kk);
}

/* F = (rs^2 + rp^2) / 2 with rs = (ci - it ct) / (ci + it ct), rp = (ct - it
 * ci) / (ct + it ci), ci = |cos_i|, ct = sqrt(1 - ti^2 (1 - ci^2)), so
 * d ct / d ci = ti^2 ci / ct. */
float fresnel_dielectric_dcos(float cos_i, float eta)
{
    if (eta == 1.f)
        return 0.f;
    int outside = cos_i >= 0.f;
    double it = outside ? eta : 1.0 / eta, ti = 1.0 / it;
    double ci = fabs((double)cos_i), ct2 = 1.0 - ti * ti * (1.0 - ci * ci);
    if (ci == 0.0 || ct2 <= 0.0)
        return 0.f;
    double ct = sqrt(ct2), dct = ti * ti * ci / ct;
    double xs = ci, ys = it * ct, rs = (xs - ys) / (xs + ys);
    double drs = 2.0 * (ys - xs * it * dct) / ((xs + ys) * (xs + ys));
    double xp = ct, yp = it * ci, rp = (xp - yp) / (xp + yp);
    double drp = 2.0 * (yp * dct - xp * it) / ((xp + yp) * (xp + yp));
    double d = rs * drs + rp * drp;
    return (float)(outside ? d : -d);
}

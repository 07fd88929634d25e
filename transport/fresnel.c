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

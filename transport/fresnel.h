/* Unpolarised Fresnel reflectance of conductor and dielectric interfaces. */
#ifndef PBDR_TRANSPORT_FRESNEL_H
#define PBDR_TRANSPORT_FRESNEL_H

#include "core/vecmath.h"

/* Conductor of complex relative IOR eta + i k, 0 <= cos_i <= 1 (light
 * arriving from the dielectric side). */
float fresnel_conductor(float cos_i, float eta, float k);
vec3 fresnel_conductor_rgb(float cos_i, vec3 eta, vec3 k);

/* Dielectric interface of relative IOR eta = n_inside / n_outside (the normal
 * points outside); cos_i may be negative (arriving from inside). Outputs, as
 * Mitsuba's fresnel(): cos_t, the signed cosine of the refracted direction
 * (0 under total internal reflection), eta_it = n_t / n_i along the
 * direction of travel and eta_ti = 1 / eta_it (Snell: sin_t = eta_ti sin_i). */
float fresnel_dielectric(float cos_i, float eta, float *cos_t, float *eta_it, float *eta_ti);

/* d F / d cos_i of fresnel_conductor and fresnel_dielectric (the signed
 * cos_i of the latter; 0 under total internal reflection), for the
 * derivatives of Fresnel-weighted values with respect to directions. */
float fresnel_conductor_dcos(float cos_i, float eta, float k);
float fresnel_dielectric_dcos(float cos_i, float eta);

/* d F / d eta and d F / d k of fresnel_conductor at a fixed cos_i (the
 * derivatives of a conductor's value with respect to its complex IOR). */
void fresnel_conductor_dior(float cos_i, float eta, float k, float *dF_deta, float *dF_dk);

#endif

/* Sampling warps: maps from [0,1)^2 to directions and points, with densities. */
#ifndef PBDR_CORE_SAMPLING_H
#define PBDR_CORE_SAMPLING_H

#include "vecmath.h"

/* Concentric map of the square onto the unit disk (Shirley & Chiu 1997). */
static inline vec2 warp_disk_concentric(vec2 u)
{
    float x = 2.f * u.x - 1.f, y = 2.f * u.y - 1.f;
    if (x == 0.f && y == 0.f)
        return (vec2){0.f, 0.f};
    float r, phi;
    if (fabsf(x) > fabsf(y)) {
        r = x;
        phi = (PI_F / 4.f) * (y / x);
    } else {
        r = y;
        phi = (PI_F / 2.f) - (PI_F / 4.f) * (x / y);
    }
    return (vec2){r * cosf(phi), r * sinf(phi)};
}

/* Cosine-weighted hemisphere around +z; pdf = cos(theta) / pi. */
static inline vec3 warp_cosine_hemisphere(vec2 u)
{
    vec2 d = warp_disk_concentric(u);
    float z = safe_sqrtf(1.f - d.x * d.x - d.y * d.y);
    return v3(d.x, d.y, z);
}
static inline float warp_cosine_hemisphere_pdf(vec3 v) { return v.z > 0.f ? v.z * INV_PI_F : 0.f; }

/* Uniform direction on the sphere; pdf = 1 / (4 pi). */
static inline vec3 warp_uniform_sphere(vec2 u)
{
    float z = 1.f - 2.f * u.y;
    float r = safe_sqrtf(1.f - z * z);
    float phi = 2.f * PI_F * u.x;
    return v3(r * cosf(phi), r * sinf(phi), z);
}

/* Uniform direction in a cone around +z with cos(apex half-angle) cos_max. */
static inline vec3 warp_uniform_cone(vec2 u, float cos_max)
{
    float cos_t = (1.f - u.x) + u.x * cos_max;
    float sin_t = safe_sqrtf(1.f - cos_t * cos_t);
    float phi = 2.f * PI_F * u.y;
    return v3(cosf(phi) * sin_t, sinf(phi) * sin_t, cos_t);
}
static inline float warp_uniform_cone_pdf(float cos_max) { return 1.f / (2.f * PI_F * (1.f - cos_max)); }

/* Uniform barycentrics (b1, b2) on a triangle (Heitz 2019's low-distortion map). */
static inline vec2 warp_uniform_triangle(vec2 u)
{
    float b0, b1;
    if (u.y > u.x) {
        b0 = u.x / 2.f;
        b1 = u.y - b0;
    } else {
        b1 = u.y / 2.f;
        b0 = u.x - b1;
    }
    return (vec2){b0, b1};
}

/* Power heuristic with exponent 2 (Veach 1997), as Mitsuba's integrators use. */
static inline float mis_power(float pdf_a, float pdf_b)
{
    /* As a ratio, so that densities near FLT_MAX (a point seen almost
     * edge-on) do not overflow to inf / inf. */
    if (!(pdf_a > 0.f))
        return 0.f;
    if (pdf_b > pdf_a) {
        float r = pdf_a / pdf_b;
        return r * r / (1.f + r * r);
    }
    float r = pdf_b / pdf_a;
    return 1.f / (1.f + r * r);
}

#endif

/* Microfacet normal distributions (Beckmann, GGX) with anisotropic
 * roughness, Smith masking, and their sampling routines (all normals or
 * visible normals), shared by every rough material; plus the derivatives of
 * D and G1 with respect to the two roughnesses, for the adjoint. */
#ifndef PBDR_TRANSPORT_MICROFACET_H
#define PBDR_TRANSPORT_MICROFACET_H

#include "bsdf.h"

typedef struct microfacet {
    microfacet_kind kind;
    float au, av; /* roughness along the frame's s and t axes, at least 1e-4 */
    int visible;  /* sample visible normals */
} microfacet;

/* The distribution a material's roughness textures give at a hit (Mitsuba
 * clamps the roughness to 1e-4 to keep D finite). *clamped_u / *clamped_v
 * (may be NULL) tell whether the clamp acted (its derivative is then 0). */
microfacet microfacet_at(const microfacet_params *p, const surface_hit *hit, int *clamped_u, int *clamped_v);

/* D(m): Walter et al. 2007, eq. 25 (Beckmann) and eq. 33 (GGX), anisotropic. */
float microfacet_D(const microfacet *d, vec3 m);

/* Smith's masking G1(v, m) for the distribution's own Lambda. */
float microfacet_G1(const microfacet *d, vec3 v, vec3 m);

/* A microfacet normal sampled with density microfacet_pdf(wi, m). */
vec3 microfacet_sample(const microfacet *d, vec3 wi, vec2 u);

/* microfacet_sample at every point (u[i], u[j]) of a tensor grid, into
 * m[i * n + j] (quadratures over the sampler's unit square, e.g.
 * roughplastic's tables): what depends on one coordinate is computed once
 * per row or column (GGX: the disk radius and angle; Beckmann: the visible
 * slopes, x from u.x and y from u.y). */
void microfacet_sample_grid(const microfacet *d, vec3 wi, int n, const float *u, vec3 *m);

/* Density of microfacet_sample choosing m: D_wi(m) = G1(wi, m) |wi.m| D(m) / cos(wi)
 * for visible normals (Heitz & d'Eon 2014), else D(m) cos(theta_m). */
float microfacet_pdf(const microfacet *d, vec3 wi, vec3 m);

/* d log D(m) / d au and / d av (0 where D is 0). */
void microfacet_dlogD(const microfacet *d, vec3 m, float *du, float *dv);

/* d log G1(v, m) / d au and / d av (0 where G1 is 0 or 1 exactly). */
void microfacet_dlogG1(const microfacet *d, vec3 v, vec3 m, float *du, float *dv);

/* Adds g_u and g_v (d loss / d au, d av) into the roughness textures'
 * gradients (one texture when isotropic), unless the clamp acted. */
void microfacet_backward(const microfacet_params *p, const surface_hit *hit, float g_u, float g_v, int clamped_u,
                         int clamped_v, uint64_t *nonfinite);

/* Gradients of log D(m) with respect to the (unit) microfacet normal and of
 * log G1(v, m) with respect to v (0 where D or G1 is 0, or G1 is exactly 1):
 * the direction derivatives of rough materials. */
vec3 microfacet_dlogD_dm(const microfacet *d, vec3 m);
vec3 microfacet_dlogG1_dv(const microfacet *d, vec3 v, vec3 m);

#endif

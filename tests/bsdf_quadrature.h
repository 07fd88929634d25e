/* Checks shared by the BSDF tests (tests/bsdf_quadrature.c): constant textures and
 * a test hit to build BSDFs by hand, the sampling routine against a
 * deterministic quadrature of eval and pdf, and a chi-square test of the
 * sampled directions against the pdf. */
#ifndef PBDR_TESTS_BSDF_QUADRATURE_H
#define PBDR_TESTS_BSDF_QUADRATURE_H

#include <stdint.h>

#include "transport/scene.h"

/* A constant texture that lives as long as the test (BSDFs keep pointers). */
const texture *tex_const(int channels, vec3 v);

/* A hit with uv (0.25, 0.75) and nothing else. */
surface_hit test_hit(void);

/* The direction of polar cosine cos_t and azimuth phi. */
vec3 dir_from(float cos_t, float phi);

/* Independent dielectric Fresnel reflectance: Snell's law and the s/p
 * amplitude coefficients, for light arriving at |cos_i| from the side of IOR
 * n1 towards IOR n2 (1 under total internal reflection). */
double fresnel_reference(double cos_i, double n1, double n2);

/* Integrals over the sphere of eval (per channel), pdf and pdf * wo, by the
 * midpoint rule in (t, phi) around a centre direction c with polar angle
 * theta = pi t^2: points crowd near c, where narrow lobes live. */
typedef struct quad_result { double albedo[3], pdf, pdf_wo[3]; } quad_result;
quad_result quadrature(const bsdf *b, vec3 wi, vec3 c, int nt, int nphi);

/* What check_sampling measured: the albedo of the non-Dirac lobes (the
 * quadrature of eval), and the mean weight the Dirac samples contribute per
 * sample drawn (the Dirac lobes' albedo) with the fraction of them. */
typedef struct sampling_check {
    double albedo[3];
    double dirac_albedo[3], dirac_fraction;
} sampling_check;

/* Checks one BSDF at one wi with n samples: (1) the mean weight of
 * non-Dirac samples equals the quadrature of eval, (2) a non-Dirac sample's
 * pdf equals bsdf_pdf and its weight eval / pdf, a Dirac sample's weight its
 * value (bsdf_sample_value) over its lobe probability, (3) the pdf
 * integrates to at most 1 and exactly to the fraction of non-Dirac samples,
 * whose mean direction matches the pdf's first moment. A sample may miss
 * the 2e-3 relative agreement of (2) by float rounding once in 10^4. */
sampling_check check_sampling(const char *what, const bsdf *b, vec3 wi, vec3 centre, int nt, int nphi, int n,
                              uint64_t seed);

/* check_sampling for a transmissive BSDF: the quadrature crowds its points
 * around c_reflect on wi's side of the surface and around c_transmit on the
 * other side (two narrow lobes at once). */
sampling_check check_sampling_two_lobes(const char *what, const bsdf *b, vec3 wi, vec3 c_reflect, vec3 c_transmit,
                                        int nt, int nphi, int n, uint64_t seed);

/* Pearson's chi-square test of n sampled directions (non-Dirac samples,
 * binned over the sphere in equal-area cells of (cos theta, phi)) against
 * n times the integral of bsdf_pdf over each cell; Dirac and failed samples
 * fill one more cell, expected n (1 - integral of the pdf). Cells expecting
 * fewer than 5 are pooled (as Mitsuba's chi2 test). Fails when the p-value
 * is below 1e-3 or when a cell of zero density receives samples. Returns
 * the p-value. */
double check_chi2(const char *what, const bsdf *b, vec3 wi, int n, uint64_t seed);

#endif

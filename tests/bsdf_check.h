/* Checks shared by the BSDF tests of the composite and principled materials
 * (tests/bsdf_check.c): a material's sampling routine against its own
 * evaluation, for materials mixing non-Dirac, Dirac and null lobes. */
#ifndef PBDR_TESTS_BSDF_CHECK_H
#define PBDR_TESTS_BSDF_CHECK_H

#include <stdint.h>

#include "transport/scene.h"

/* Loads <scene><shape type='rectangle' id='s'>bsdf_xml</shape></scene>, files
 * resolved in the test's temporary folder; the BSDF is sc->shapes[0].bsdf. */
pbdr_scene *bsdf_check_load(pbdr_context *ctx, const char *bsdf_xml);

/* A hit at uv on shape s with the identity shading frame (local = world),
 * geometric normal z, dp/du = x and dp/dv = y. */
surface_hit bsdf_check_hit(const shape *s, vec2 uv);

/* A BSDF loaded by bsdf_check_load in a context of its own, with a hit at
 * uv (0.37, 0.61) of its rectangle. */
typedef struct bsdf_check_loaded {
    pbdr_context *ctx;
    pbdr_scene *sc;
    const bsdf *b;
    surface_hit hit;
} bsdf_check_loaded;

bsdf_check_loaded bsdf_check_load_one(const char *bsdf_xml);
void bsdf_check_unload(bsdf_check_loaded *l);

typedef struct bsdf_check_result {
    double albedo[3];       /* quadrature of bsdf_eval over the sphere */
    double dirac[3];        /* sum of the Dirac and null coefficients of the directions sampled */
    double mean[3], sem[3]; /* mean sample weight (0 for failures) and its standard error */
    double smooth_fraction; /* share of the samples that came from non-Dirac lobes */
    double pdf_integral;    /* quadrature of bsdf_pdf */
    double chi2_p;          /* p-value of the chi-square test (1 without non-Dirac samples) */
} bsdf_check_result;

/* Samples b at (hit, wi) n times and checks, failing the test on any
 * mismatch:
 * (1) the mean weight equals the quadrature of bsdf_eval plus the Dirac and
 *     null coefficients of the directions sampled (the directional albedo);
 * (2) each non-Dirac sample's pdf is bsdf_pdf and its weight bsdf_eval / pdf;
 *     each Dirac or null sample's weight is bsdf_sample_value / pdf, its pdf
 *     is bsdf_pdf_delta, and each such direction is sampled with the
 *     frequency its pdf says;
 * (3) bsdf_pdf integrates to the share of non-Dirac samples (at most 1);
 * (4) a chi-square test of the non-Dirac directions against bsdf_pdf on
 *     32 x 32 bins around `centre` (polar angle pi t^2, bins pooled below 5
 *     expected samples as in Mitsuba's chi2 test) has p >= 1e-3.
 * The quadrature crowds its points around `centre`, where narrow lobes
 * live. */
bsdf_check_result bsdf_check_sampling(const char *what, const bsdf *b, const surface_hit *hit, vec3 wi, vec3 centre,
                                      int n, uint64_t seed);

/* Regularised upper incomplete gamma Q(a, x): the chi-square survival
 * function of x2 with k degrees of freedom is Q(k / 2, x2 / 2). */
double bsdf_check_gamma_q(double a, double x);

/* The unit direction of polar cosine cos_t and azimuth phi. */
vec3 bsdf_check_dir(float cos_t, float phi);

#endif

/* BSDFs: the interface the path walker and the adjoint use, and the plugin
 * parameters of every material. Each material lives in its own file
 * (transport/bsdf_<name>.c) with its evaluation, density, sampling routine
 * and derivative side by side; bsdf.c dispatches on the type.
 *
 * Conventions follow Mitsuba 3 so that scenes written for it render the
 * same: directions are in the local shading frame (z = shading normal), wi
 * points towards the previous path vertex (the camera side), wo towards the
 * next; bsdf_eval returns f(wi, wo) |cos(wo)|; a sample's weight is its value
 * over its density, where the value is bsdf_eval for a sample of a non-Dirac
 * lobe and the lobe's Dirac coefficient for a Dirac one (bsdf_sample_value). */
#ifndef PBDR_TRANSPORT_BSDF_H
#define PBDR_TRANSPORT_BSDF_H

#include <stdint.h>

#include "core/vecmath.h"
#include "texture.h"

typedef enum bsdf_type {
    BSDF_DIFFUSE,
    BSDF_NULL,           /* index-matched boundary: light passes unchanged */
    BSDF_CONDUCTOR,      /* smooth metal (Fresnel of complex IOR) */
    BSDF_ROUGHCONDUCTOR, /* microfacet metal (GGX or Beckmann) */
    BSDF_DIELECTRIC,     /* smooth glass */
    BSDF_TWOSIDED,       /* a BSDF for each face */
    BSDF_TYPE_COUNT
} bsdf_type;

typedef enum microfacet_kind { MICROFACET_BECKMANN, MICROFACET_GGX } microfacet_kind;

/* What a BSDF's lobes are (bsdf.flags): next-event estimation only helps
 * with non-Dirac lobes; only Dirac lobes make a sample's value a
 * coefficient; transmissive BSDFs let light through the surface. */
enum { BSDF_FLAG_SMOOTH = 1, BSDF_FLAG_DIRAC = 2, BSDF_FLAG_TRANSMISSION = 4 };

typedef struct bsdf bsdf;

/* Microfacet roughness shared by the rough materials: alpha_u along the
 * shading frame's s axis, alpha_v along t (the same texture when isotropic). */
typedef struct microfacet_params {
    microfacet_kind distribution;
    const texture *alpha_u, *alpha_v; /* scalar textures */
    int sample_visible;               /* sample visible normals (Heitz 2018) */
} microfacet_params;

struct bsdf {
    bsdf_type type;
    unsigned flags; /* BSDF_FLAG_*, set by the loader (composites: from their children) */
    union {
        struct {
            const texture *reflectance;
        } diffuse;
        struct { /* conductor, roughconductor */
            const texture *specular_reflectance;
            const texture *eta, *k;   /* complex IOR relative to the exterior, per channel */
            microfacet_params rough;  /* roughconductor */
        } conductor;
        struct {
            const texture *specular_reflectance, *specular_transmittance;
            float eta;                /* int_ior / ext_ior */
        } dielectric;
        struct {
            const bsdf *front, *back; /* back: the same as front unless two were given */
        } twosided;
    };
};

/* Directions are in the local shading frame (z = shading normal). */
typedef struct surface_hit surface_hit;

typedef struct bsdf_sample {
    vec3 wo;
    vec3 weight;   /* value / pdf (see bsdf_sample_value) */
    float pdf;     /* solid-angle density (with the lobe choice); for a Dirac lobe the lobe's probability */
    float eta;     /* relative IOR crossed (1 unless refracted) */
    int delta;     /* sampled from a Dirac lobe */
} bsdf_sample;

/* Whether the BSDF has a non-Dirac component (next-event estimation is useful). */
static inline int bsdf_is_smooth(const bsdf *b) { return (b->flags & BSDF_FLAG_SMOOTH) != 0; }

/* f(wi, wo) * |cos(wo)| of the non-Dirac lobes (0 for purely Dirac BSDFs). */
vec3 bsdf_eval(const bsdf *b, const surface_hit *hit, vec3 wi, vec3 wo);

/* Solid-angle density of bsdf_sample_dir choosing wo among the non-Dirac lobes. */
float bsdf_pdf(const bsdf *b, const surface_hit *hit, vec3 wi, vec3 wo);

/* Samples wo from two uniform numbers (u1 picks a lobe, u2 the direction).
 * Returns 0 when no direction was produced. */
int bsdf_sample_dir(const bsdf *b, const surface_hit *hit, vec3 wi, float u1, vec2 u2, bsdf_sample *out);

/* The value a sample's weight is made of (weight = value / pdf, the pdf
 * detached): bsdf_eval at s->wo for a non-Dirac sample, the sum of the Dirac
 * coefficients of the lobes reaching s->wo for a Dirac one (for a smooth
 * dielectric's refraction: (1 - F) T eta^2). So d log(weight) / d theta =
 * d log(value) / d theta, which is what the adjoint scatters. */
vec3 bsdf_sample_value(const bsdf *b, const surface_hit *hit, vec3 wi, const bsdf_sample *s);

/* The adjoint of the value: adds d <adj, value> / d theta into the gradient
 * of every enabled parameter theta of b (textures looked up at hit), where
 * value = bsdf_eval(wi, wo) for delta = 0 and the Dirac coefficient towards
 * wo for delta = 1. Parameters without a derivative are refused when their
 * gradient is enabled, so everything enabled receives its share here.
 * Non-finite contributions are dropped and counted in *nonfinite. */
void bsdf_backward(const bsdf *b, const surface_hit *hit, vec3 wi, vec3 wo, int delta, vec3 adj,
                   uint64_t *nonfinite);

/* Whether any parameter of b (or of the BSDFs it wraps) has a gradient enabled. */
int bsdf_wants_grad(const bsdf *b);

/* The gradient of <adj, value> with respect to the value's arguments, for
 * the moving-geometry derivatives (adjoint/moving.c): the local directions
 * wi and wo (tangent to the unit sphere: the radial parts are removed) and
 * the hit's uv, through the material's texture lookups. value is as in
 * bsdf_backward: bsdf_eval(wi, wo) for delta = 0; for a Dirac sample the
 * lobe's coefficient as a function of wi alone, the lobe's direction wo
 * following it (g->wo = 0). */
typedef struct bsdf_value_grad {
    vec3 wi, wo;
    vec2 uv;
} bsdf_value_grad;
void bsdf_eval_grad(const bsdf *b, const surface_hit *hit, vec3 wi, vec3 wo, int delta, vec3 adj,
                    bsdf_value_grad *g);

/* What bsdf_eval_grad falls back to for a material without an analytic
 * derivative: central differences of the value (public for its test). */
void bsdf_eval_grad_numeric(const bsdf *b, const surface_hit *hit, vec3 wi, vec3 wo, int delta, vec3 adj,
                            bsdf_value_grad *g);

/* Mitsuba's plugin name of the BSDF's type ("diffuse", "twosided", ...). */
const char *bsdf_name(const bsdf *b);

/* Mitsuba's named index-of-refraction table (e.g. "bk7", "water", "air");
 * returns 0 for an unknown name. */
int bsdf_lookup_ior(const char *name, float *ior);

/* RGB complex IOR (eta, k) of Mitsuba's named conductor materials (e.g. "Au",
 * "Cu", "Al", "none" = perfect mirror); returns 0 for an unknown name. */
int bsdf_lookup_conductor(const char *name, vec3 *eta, vec3 *k);

#endif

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

#include "core/context.h"
#include "core/vecmath.h"
#include "texture.h"

typedef enum bsdf_type {
    BSDF_DIFFUSE,
    BSDF_NULL,           /* index-matched boundary: light passes unchanged */
    BSDF_CONDUCTOR,      /* smooth metal (Fresnel of complex IOR) */
    BSDF_ROUGHCONDUCTOR, /* microfacet metal (GGX or Beckmann) */
    BSDF_DIELECTRIC,     /* smooth glass */
    BSDF_TWOSIDED,       /* a BSDF for each face */
    BSDF_BLEND,          /* a weighted mixture of two BSDFs */
    BSDF_MASK,           /* a BSDF made partly transparent by an opacity */
    BSDF_BUMPMAP,        /* a BSDF under a shading frame tilted by a height field */
    BSDF_NORMALMAP,      /* a BSDF under a shading frame given by a normal map */
    BSDF_PRINCIPLED,     /* Disney's principled BSDF, as Mitsuba implements it */
    BSDF_PRINCIPLEDTHIN, /* its thin-surface variant */
    /* the plastic family (bsdf_plastic.c) and the rough and thin dielectrics (bsdf_dielectric.c) */
    BSDF_PLASTIC,         /* smooth dielectric coating over a diffuse base */
    BSDF_ROUGHPLASTIC,    /* rough coating over a diffuse base, with precomputed interface albedos */
    BSDF_PPLASTIC,        /* Mitsuba's polarized plastic as its RGB (unpolarised) variants render it */
    BSDF_ROUGHDIELECTRIC, /* microfacet glass (Walter et al. 2007) */
    BSDF_THINDIELECTRIC,  /* thin slab: Dirac reflection and pass-through */
    BSDF_HAIR,            /* Chiang et al. 2016's hair fibre (bsdf_hair.c) */
    BSDF_TYPE_COUNT
} bsdf_type;

typedef enum microfacet_kind { MICROFACET_BECKMANN, MICROFACET_GGX } microfacet_kind;

/* What a BSDF's lobes are (bsdf.flags): next-event estimation only helps
 * with non-Dirac lobes; only Dirac lobes make a sample's value a
 * coefficient; transmissive BSDFs let light through the surface. A null
 * component (Mitsuba's BSDFFlags::Null: the `null` BSDF, the transparent
 * part of a `mask`, a thin dielectric's pass-through) passes light on along
 * -wi, weighted by its coefficient; `volpath` crosses it without
 * counting a bounce and lets shadow rays through it (bsdf_null_transmission).
 * BSDF_FLAG_DIRAC is about the other Dirac lobes only. */
enum { BSDF_FLAG_SMOOTH = 1, BSDF_FLAG_DIRAC = 2, BSDF_FLAG_TRANSMISSION = 4, BSDF_FLAG_NULL = 8 };

/* bsdf_sample.delta (and the delta argument of bsdf_backward): which kind of
 * lobe a direction belongs to; 0 is a non-Dirac lobe. */
enum { BSDF_SAMPLE_DIRAC = 1, BSDF_SAMPLE_NULL = 2 };

typedef struct bsdf bsdf;

/* Entries of roughplastic's transmittance table over cos(theta) (Mitsuba's
 * MI_ROUGH_TRANSMITTANCE_RES). */
#define BSDF_ROUGHPLASTIC_TABLE 64

/* roughplastic's rough interface for one alpha: its external transmittance
 * t(cos) at cos = k / (BSDF_ROUGHPLASTIC_TABLE - 1) and its internal diffuse
 * reflectance, with their derivatives with respect to alpha. */
typedef struct bsdf_roughplastic_tables {
    float alpha; /* the roughness they were built for (-1: not built) */
    float transmittance[BSDF_ROUGHPLASTIC_TABLE], dtransmittance[BSDF_ROUGHPLASTIC_TABLE];
    float internal_reflectance, dinternal_reflectance;
} bsdf_roughplastic_tables;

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
        struct {
            const texture *weight;    /* scalar: the share of child[1], clipped to [0, 1] */
            const bsdf *child[2];
        } blend;
        struct {
            const texture *opacity;   /* scalar, clipped to [0, 1]; the rest is a null pass-through */
            const bsdf *nested;
        } mask;
        struct { /* bumpmap, normalmap */
            const texture *map;       /* bumpmap: scalar height field; normalmap: RGB tangent-space normals */
            float scale;              /* bumpmap: gradient multiplier */
            int flip_invalid_normals; /* flip a perturbed normal that faces away from wi (Schuessler 2017) */
            int shadowing;            /* Estevez et al. 2019's shadowing term for the bump terminator */
            const bsdf *nested;
        } perturb;
        struct principled_params { /* principled, principledthin */
            const texture *base_color;                 /* RGB */
            const texture *roughness, *anisotropic, *spec_trans, *sheen, *sheen_tint, *flatness, *spec_tint;
            const texture *metallic, *clearcoat, *clearcoat_gloss; /* principled */
            const texture *specular;  /* principled: eta = 2 / (1 - sqrt(0.08 specular)) - 1 when given */
            const texture *eta;       /* principled: a constant (or NULL when specular is given); thin: a texture */
            const texture *diff_trans;                 /* thin: 0 to 2 */
            int spec_trans_given;     /* Mitsuba's m_has_spec_trans at load (it nudges eta off 1) */
            /* Lobe sampling rates; principled: spec_refl = main specular, spec_trans unused. */
            float srate_spec_refl, srate_spec_trans, srate_clearcoat, srate_diff_refl, srate_diff_trans;
        } principled;
        struct { /* plastic, roughplastic, pplastic */
            const texture *diffuse_reflectance, *specular_reflectance;
            const texture *eta_tex;   /* pplastic: the relative IOR as a scalar texture */
            float eta;                /* int_ior / ext_ior (plastic, roughplastic) */
            int nonlinear;            /* plastic, roughplastic: Mitsuba's `nonlinear` */
            microfacet_params rough;  /* roughplastic (isotropic), pplastic */
            /* Derived data (bsdf_prepare rebuilds it when its sources change). */
            float specular_sampling_weight; /* Mitsuba's: s_mean / (d_mean + s_mean) */
            float fdr_int;            /* plastic: diffuse Fresnel reflectance seen from inside */
            uint64_t weight_version;  /* the textures' versions the weight was computed for */
            /* roughplastic: the rough interface's tables for the current alpha
             * (tables[0]) and the two alphas used before it (finite
             * differences and line searches alternate between a few values). */
            bsdf_roughplastic_tables tables[3];
        } plastic;
        struct { /* roughdielectric, thindielectric */
            const texture *specular_reflectance, *specular_transmittance;
            float eta;                /* int_ior / ext_ior */
            microfacet_params rough;  /* roughdielectric */
        } rough_dielectric;
        struct { /* hair */
            float longitudinal_roughness, azimuthal_roughness; /* in [0, 1] */
            float scale_tilt;         /* the cuticle scales' angle, degrees */
            float eta;                /* int_ior / ext_ior */
            float eumelanin, pheomelanin; /* pigment concentrations (when sigma_a is NULL) */
            const texture *sigma_a;   /* the absorption given directly (times scale), or NULL */
            float scale;
            float *grad_eumelanin, *grad_pheomelanin, *grad_scale; /* when enabled */
            uint64_t version, prepared_version; /* the parameters' writes; what the derived data is for */
            /* Derived (bsdf_prepare): longitudinal variances per segment
             * count, the logistic scale, sin / cos of 2^k scale_tilt. */
            float v[4], s, sin_2k_alpha[3], cos_2k_alpha[3];
        } hair;
    };
};

/* Directions are in the local shading frame (z = shading normal). */
typedef struct surface_hit surface_hit;

typedef struct bsdf_sample {
    vec3 wo;
    vec3 weight;   /* value / pdf (see bsdf_sample_value) */
    float pdf;     /* solid-angle density (with the lobe choice); for a Dirac lobe the lobe's probability */
    float eta;     /* relative IOR crossed (1 unless refracted) */
    int delta;     /* sampled from a Dirac lobe: BSDF_SAMPLE_DIRAC or BSDF_SAMPLE_NULL (0: not) */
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
 * dielectric's refraction: (1 - F) T eta^2), bsdf_null_transmission for a
 * null one. So d log(weight) / d theta = d log(value) / d theta, which is
 * what the adjoint scatters. */
vec3 bsdf_sample_value(const bsdf *b, const surface_hit *hit, vec3 wi, const bsdf_sample *s);

/* The adjoint of the value: adds d <adj, value> / d theta into the gradient
 * of every enabled parameter theta of b (textures looked up at hit), where
 * value = bsdf_eval(wi, wo) for delta = 0, the Dirac coefficient towards
 * wo for BSDF_SAMPLE_DIRAC and the null transmission (broadcast to the
 * three channels) for BSDF_SAMPLE_NULL. Parameters without a derivative are
 * refused when their gradient is enabled, so everything enabled receives its
 * share here. Non-finite contributions are dropped and counted in *nonfinite. */
void bsdf_backward(const bsdf *b, const surface_hit *hit, vec3 wi, vec3 wo, int delta, vec3 adj,
                   uint64_t *nonfinite);

/* Whether any parameter of b (or of the BSDFs it wraps) has a gradient enabled. */
int bsdf_wants_grad(const bsdf *b);

/* What b lets pass straight through it along -wi (Mitsuba's
 * eval_null_transmission): 1 for `null`, 1 - opacity for a mask, a thin
 * dielectric's (1 - r) T, 0 for a BSDF without a null component. Shadow rays
 * of `volpath` are multiplied by it; a sample of kind BSDF_SAMPLE_NULL has it
 * as its value (towards -wi). */
vec3 bsdf_null_transmission(const bsdf *b, const surface_hit *hit, vec3 wi);

/* The probability that bsdf_sample_dir picks a lobe of the given kind
 * (BSDF_SAMPLE_DIRAC or BSDF_SAMPLE_NULL) that reaches wo; 0 if none does.
 * Mixtures need it: the Dirac coefficient of a mixture towards wo sums
 * every component reaching wo, and so does the probability of sampling it. */
float bsdf_pdf_delta(const bsdf *b, const surface_hit *hit, vec3 wi, vec3 wo, int kind);

/* Whether b's Dirac lobes can tell bsdf_pdf_delta where they go (every
 * material with Dirac lobes must; mixtures of two need it). */
int bsdf_has_pdf_delta(const bsdf *b);

/* Rebuilds the BSDF's derived data (sampling weights, precomputed tables)
 * when the parameters it comes from changed; called by scene_prepare and
 * once after loading. */
pbdr_status bsdf_prepare(pbdr_context *ctx, bsdf *b);

/* The gradient of <adj, value> with respect to the value's arguments, for
 * the moving-geometry derivatives (adjoint/moving.c): the local directions
 * wi and wo (tangent to the unit sphere: the radial parts are removed), the
 * coordinates the material's textures are looked up at (uv, barycentrics,
 * position: texture_lookup_grad), and the hit's shading frame and tangents
 * dp/du, dp/dv (world vectors) at fixed local directions, which only a
 * material that builds a frame of its own from them sees (a bump map). value
 * is as in bsdf_backward: bsdf_eval(wi, wo) for delta = 0; for a Dirac
 * sample the lobe's coefficient as a function of wi alone, the lobe's
 * direction wo following it (g->wo = 0).
 * The frame's part is given as gradients with respect to its three axes;
 * only their pairing with a rotation of the frame is meaningful (the axes
 * stay orthonormal). `want` (BSDF_GRAD_*) says which of the non-direction
 * parts the caller needs: the central-difference fallback computes only
 * those (analytic derivatives may fill more). */
enum { BSDF_GRAD_UV = 1, BSDF_GRAD_BARY = 2, BSDF_GRAD_POSITION = 4, BSDF_GRAD_FRAME = 8 };
typedef struct bsdf_value_grad {
    vec3 wi, wo;
    texture_lookup_grad at;
    vec3 sh_s, sh_t, sh_n, dp_du, dp_dv;
} bsdf_value_grad;
void bsdf_eval_grad(const bsdf *b, const surface_hit *hit, vec3 wi, vec3 wo, int delta, vec3 adj, unsigned want,
                    bsdf_value_grad *g);

/* What bsdf_eval_grad falls back to for a material without an analytic
 * derivative: central differences of the value (public for its test). */
void bsdf_eval_grad_numeric(const bsdf *b, const surface_hit *hit, vec3 wi, vec3 wo, int delta, vec3 adj,
                            unsigned want, bsdf_value_grad *g);

/* Whether b's value depends on the shading frame's tangent, not only on its
 * normal (anisotropic roughness, a principled BSDF's `anisotropic`, bump
 * and normal maps, or a BSDF it wraps that does): the frame follows dp/du,
 * one per mesh triangle, so on a curved mesh such a material's shading
 * jumps across its edges (transport/edges.c). Conservative: two roughness
 * textures count as anisotropic. */
int bsdf_sees_tangent(const bsdf *b);

/* Whether b looks anything up by uv (a bitmap or checkerboard texture on
 * any of its parameters, its children's included). */
int bsdf_reads_uv(const bsdf *b);

/* Whether a texture of b jumps inside a face (a checkerboard, a bitmap with
 * nearest filtering): edges that move with the surface, which no boundary
 * term samples. */
int bsdf_texture_jumps(const bsdf *b);

/* Mitsuba's plugin name of the BSDF's type ("diffuse", "twosided", ...). */
const char *bsdf_name(const bsdf *b);

/* Mitsuba's named index-of-refraction table (e.g. "bk7", "water", "air");
 * returns 0 for an unknown name. */
int bsdf_lookup_ior(const char *name, float *ior);

/* RGB complex IOR (eta, k) of Mitsuba's named conductor materials (e.g. "Au",
 * "Cu", "Al", "none" = perfect mirror); returns 0 for an unknown name. */
int bsdf_lookup_conductor(const char *name, vec3 *eta, vec3 *k);

#endif

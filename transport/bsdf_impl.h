/* What every material file (transport/bsdf_<name>.c) provides to the
 * dispatcher in bsdf.c: one table of entry points per bsdf_type, and small
 * helpers the materials share. Only transport/bsdf*.c include this. */
#ifndef PBDR_TRANSPORT_BSDF_IMPL_H
#define PBDR_TRANSPORT_BSDF_IMPL_H

#include "bsdf.h"
#include "scene.h"

/* A material's entry points, with the meaning of the public bsdf_* function
 * of the same name. Queries arrive in the material's own frame: wrappers
 * (twosided, ...) have already transformed them. eval_delta returns the
 * Dirac coefficient of the lobes reaching wo (NULL: no Dirac lobes);
 * backward adds d <adj, value> / d theta for every enabled parameter. */
typedef struct bsdf_ops {
    const char *name; /* Mitsuba's plugin name */
    vec3 (*eval)(const bsdf *b, const surface_hit *hit, vec3 wi, vec3 wo);
    float (*pdf)(const bsdf *b, const surface_hit *hit, vec3 wi, vec3 wo);
    int (*sample)(const bsdf *b, const surface_hit *hit, vec3 wi, float u1, vec2 u2, bsdf_sample *out);
    vec3 (*eval_delta)(const bsdf *b, const surface_hit *hit, vec3 wi, vec3 wo);
    void (*backward)(const bsdf *b, const surface_hit *hit, vec3 wi, vec3 wo, int delta, vec3 adj,
                     uint64_t *nonfinite);
    int (*wants_grad)(const bsdf *b);
    /* bsdf_pdf_delta for a material with Dirac lobes (NULL: it has none, or
     * only a null component, which null_transmission describes). */
    float (*pdf_delta)(const bsdf *b, const surface_hit *hit, vec3 wi, vec3 wo, int kind);
    /* bsdf_null_transmission (NULL: no null component). */
    vec3 (*null_transmission)(const bsdf *b, const surface_hit *hit, vec3 wi);
    /* bsdf_eval_grad (optional: NULL falls back to central differences).
     * Tables set it by name, `.eval_grad = ...`, after the other entries. */
    void (*eval_grad)(const bsdf *b, const surface_hit *hit, vec3 wi, vec3 wo, int delta, vec3 adj, unsigned want,
                      bsdf_value_grad *g);
} bsdf_ops;

extern const bsdf_ops bsdf_diffuse_ops, bsdf_null_ops, bsdf_conductor_ops, bsdf_roughconductor_ops,
    bsdf_dielectric_ops, bsdf_twosided_ops;
extern const bsdf_ops bsdf_blend_ops, bsdf_mask_ops, bsdf_bumpmap_ops, bsdf_normalmap_ops, bsdf_principled_ops,
    bsdf_principledthin_ops;

/* Whether two unit directions are the same Dirac direction (up to the
 * rounding of a frame change or two). */
static inline int same_direction(vec3 a, vec3 b) { return vdot(a, b) > 1.f - 1e-5f; }

extern const bsdf_ops bsdf_plastic_ops, bsdf_roughplastic_ops, bsdf_pplastic_ops, bsdf_roughdielectric_ops,
    bsdf_thindielectric_ops;

extern const bsdf_ops bsdf_hair_ops;

/* bsdf_prepare of hair (its roughness fits and tilted scale angles). */
pbdr_status bsdf_hair_prepare(bsdf *b);

/* bsdf_prepare of the plastic family (sampling weights, roughplastic's tables). */
pbdr_status bsdf_plastic_prepare(pbdr_context *ctx, bsdf *b);

/* Refraction of w through the microfacet normal m, given the signed cosine
 * cos_t and eta_ti = n_i / n_t that fresnel_dielectric(w.m) returned
 * (Walter et al. 2007, eq. 40). */
static inline vec3 refract_about(vec3 w, vec3 m, float cos_t, float eta_ti)
{
    return vsub(vscale(m, vdot(w, m) * eta_ti + cos_t), vscale(w, eta_ti));
}

static inline vec3 reflect_local(vec3 w) { return v3(-w.x, -w.y, w.z); }

/* Mirror reflection of w about the (unit) microfacet normal m. */
static inline vec3 reflect_about(vec3 w, vec3 m) { return vsub(vscale(m, 2.f * vdot(w, m)), w); }

/* adj / value per channel, 0 where the value is 0: turns d <adj, value> into
 * d log(value) weighted by adj. */
static inline vec3 bsdf_safe_div(vec3 a, vec3 v)
{
    return v3(v.x != 0.f ? a.x / v.x : 0.f, v.y != 0.f ? a.y / v.y : 0.f, v.z != 0.f ? a.z / v.z : 0.f);
}

#endif

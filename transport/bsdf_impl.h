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
    /* bsdf_eval_grad (optional: NULL falls back to central differences).
     * Tables set it by name, `.eval_grad = ...`, after the other entries. */
    void (*eval_grad)(const bsdf *b, const surface_hit *hit, vec3 wi, vec3 wo, int delta, vec3 adj,
                      bsdf_value_grad *g);
} bsdf_ops;

extern const bsdf_ops bsdf_diffuse_ops, bsdf_null_ops, bsdf_conductor_ops, bsdf_roughconductor_ops,
    bsdf_dielectric_ops, bsdf_twosided_ops;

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

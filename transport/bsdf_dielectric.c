/* Mitsuba's `dielectric`: a smooth interface between two dielectrics, with
 * Dirac reflection and refraction lobes chosen with probability F and 1 - F
 * so that the Fresnel factors cancel in the weights.
 *
 * Radiance is not conserved across the interface: L / n^2 is (Veach 1997,
 * sec. 5.2). Tracing importance-style from the camera, the radiance seen on
 * wi's side is T (n_i / n_t)^2 times the radiance arriving from the refracted
 * side, so the refraction coefficient carries eta_ti^2 = (n_i / n_t)^2:
 * entering glass of relative IOR eta it is T / eta^2, leaving it T eta^2
 * (Mitsuba's `sqr(eta_ti)` factor in radiance mode). */
#include "bsdf_impl.h"
#include "fresnel.h"

static vec3 dielectric_eval(const bsdf *b, const surface_hit *hit, vec3 wi, vec3 wo)
{
    (void)b, (void)hit, (void)wi, (void)wo;
    return v3s(0.f);
}

static float dielectric_pdf(const bsdf *b, const surface_hit *hit, vec3 wi, vec3 wo)
{
    (void)b, (void)hit, (void)wi, (void)wo;
    return 0.f;
}

/* The Dirac coefficients: F R towards the mirror direction, (1 - F) T eta_ti^2
 * towards the refracted one: *factor times the texture *tex. */
static vec3 dielectric_coefficient(const bsdf *b, const surface_hit *hit, vec3 wi, vec3 wo, float *factor,
                                   const texture **tex)
{
    float cos_t, eta_it, eta_ti;
    float F = fresnel_dielectric(wi.z, b->dielectric.eta, &cos_t, &eta_it, &eta_ti);
    if (wi.z * wo.z > 0.f) {
        *factor = F;
        *tex = b->dielectric.specular_reflectance;
    } else {
        *factor = (1.f - F) * eta_ti * eta_ti;
        *tex = b->dielectric.specular_transmittance;
    }
    return vscale(texture_eval(*tex, hit), *factor);
}

static vec3 dielectric_eval_delta(const bsdf *b, const surface_hit *hit, vec3 wi, vec3 wo)
{
    float factor;
    const texture *tex;
    return dielectric_coefficient(b, hit, wi, wo, &factor, &tex);
}

static int dielectric_sample(const bsdf *b, const surface_hit *hit, vec3 wi, float u1, vec2 u2, bsdf_sample *out)
{
    (void)u2;
    float cos_t, eta_it, eta_ti;
    float F = fresnel_dielectric(wi.z, b->dielectric.eta, &cos_t, &eta_it, &eta_ti);
    out->delta = 1;
    if (u1 < F || F >= 1.f) {
        out->wo = reflect_local(wi);
        out->weight = texture_eval(b->dielectric.specular_reflectance, hit);
        out->pdf = minf(F, 1.f);
        out->eta = 1.f;
    } else {
        out->wo = v3(-eta_ti * wi.x, -eta_ti * wi.y, cos_t);
        out->weight = vscale(texture_eval(b->dielectric.specular_transmittance, hit), eta_ti * eta_ti);
        out->pdf = 1.f - F;
        out->eta = eta_it; /* relative IOR crossed, as Mitsuba's bs.eta */
    }
    return 1;
}

static void dielectric_backward(const bsdf *b, const surface_hit *hit, vec3 wi, vec3 wo, int delta, vec3 adj,
                                uint64_t *nonfinite)
{
    if (!delta)
        return;
    float factor;
    const texture *tex;
    dielectric_coefficient(b, hit, wi, wo, &factor, &tex);
    texture_backward(tex, hit, vscale(adj, factor), nonfinite);
}

static int dielectric_wants_grad(const bsdf *b)
{
    return texture_wants_grad(b->dielectric.specular_reflectance) ||
           texture_wants_grad(b->dielectric.specular_transmittance);
}

/* The coefficient is F(cos_i) R towards the mirror direction and
 * (1 - F(cos_i)) T eta_ti^2 towards the refracted one (eta_ti is constant
 * on either side of the interface). */
static void dielectric_eval_grad(const bsdf *b, const surface_hit *hit, vec3 wi, vec3 wo, int delta, vec3 adj,
                                 bsdf_value_grad *g)
{
    if (!delta)
        return;
    float factor;
    const texture *tex;
    dielectric_coefficient(b, hit, wi, wo, &factor, &tex);
    float cos_t, eta_it, eta_ti;
    fresnel_dielectric(wi.z, b->dielectric.eta, &cos_t, &eta_it, &eta_ti);
    float dF = fresnel_dielectric_dcos(wi.z, b->dielectric.eta);
    float dfactor = wi.z * wo.z > 0.f ? dF : -dF * eta_ti * eta_ti;
    g->wi = v3(0.f, 0.f, dfactor * vdot(adj, texture_eval(tex, hit)));
    vec3 du, dv;
    texture_eval_uv_grad(tex, hit, &du, &dv);
    g->uv = (vec2){factor * vdot(adj, du), factor * vdot(adj, dv)};
}

const bsdf_ops bsdf_dielectric_ops = {"dielectric", dielectric_eval, dielectric_pdf, dielectric_sample,
                                      dielectric_eval_delta, dielectric_backward, dielectric_wants_grad,
                                      .eval_grad = dielectric_eval_grad};

/* Mitsuba's `conductor` (a smooth metal: one Dirac reflection lobe weighted
 * by the Fresnel reflectance of a complex IOR) and `roughconductor` (the
 * microfacet model of Walter et al. 2007, one-sided like Mitsuba's). */
#include "bsdf_impl.h"
#include "fresnel.h"
#include "microfacet.h"

static vec3 conductor_fresnel(const bsdf *b, const surface_hit *hit, float cos_i)
{
    return fresnel_conductor_rgb(cos_i, texture_eval(b->conductor.eta, hit), texture_eval(b->conductor.k, hit));
}

static int conductor_wants_grad(const bsdf *b)
{
    return texture_wants_grad(b->conductor.specular_reflectance);
}

/* ------------------------------------------------------------ conductor */

static vec3 conductor_eval(const bsdf *b, const surface_hit *hit, vec3 wi, vec3 wo)
{
    (void)b, (void)hit, (void)wi, (void)wo;
    return v3s(0.f);
}

static float conductor_pdf(const bsdf *b, const surface_hit *hit, vec3 wi, vec3 wo)
{
    (void)b, (void)hit, (void)wi, (void)wo;
    return 0.f;
}

static vec3 conductor_eval_delta(const bsdf *b, const surface_hit *hit, vec3 wi, vec3 wo)
{
    if (wi.z <= 0.f || wo.z <= 0.f)
        return v3s(0.f);
    return vmul(texture_eval(b->conductor.specular_reflectance, hit), conductor_fresnel(b, hit, wi.z));
}

static int conductor_sample(const bsdf *b, const surface_hit *hit, vec3 wi, float u1, vec2 u2, bsdf_sample *out)
{
    (void)u1, (void)u2;
    if (wi.z <= 0.f)
        return 0;
    out->wo = reflect_local(wi);
    out->weight = conductor_eval_delta(b, hit, wi, out->wo);
    out->pdf = 1.f;
    out->eta = 1.f;
    out->delta = BSDF_SAMPLE_DIRAC;
    return 1;
}

static float conductor_pdf_delta(const bsdf *b, const surface_hit *hit, vec3 wi, vec3 wo, int kind)
{
    (void)b, (void)hit;
    return kind == BSDF_SAMPLE_DIRAC && wi.z > 0.f && same_direction(wo, reflect_local(wi)) ? 1.f : 0.f;
}

/* value = R F(cos_i): d <adj, value> / dR = adj F. */
static void conductor_backward(const bsdf *b, const surface_hit *hit, vec3 wi, vec3 wo, int delta, vec3 adj,
                               uint64_t *nonfinite)
{
    if (!delta || wi.z <= 0.f || wo.z <= 0.f)
        return;
    texture_backward(b->conductor.specular_reflectance, hit, vmul(adj, conductor_fresnel(b, hit, wi.z)), nonfinite);
}

const bsdf_ops bsdf_conductor_ops = {"conductor", conductor_eval, conductor_pdf, conductor_sample,
                                     conductor_eval_delta, conductor_backward, conductor_wants_grad,
                                     conductor_pdf_delta, NULL};

/* ------------------------------------------------------- roughconductor */

/* f cos(wo) = R F(wi.m) D(m) G1(wi) G1(wo) / (4 cos_i), m the half vector
 * (Walter et al. 2007 eq. 20). */
static vec3 roughconductor_eval(const bsdf *b, const surface_hit *hit, vec3 wi, vec3 wo)
{
    if (wi.z <= 0.f || wo.z <= 0.f)
        return v3s(0.f);
    microfacet d = microfacet_at(&b->conductor.rough, hit, NULL, NULL);
    vec3 m = vnormalize(vadd(wi, wo));
    float D = microfacet_D(&d, m);
    if (D == 0.f)
        return v3s(0.f);
    float G = microfacet_G1(&d, wi, m) * microfacet_G1(&d, wo, m);
    vec3 F = conductor_fresnel(b, hit, vdot(wi, m));
    vec3 R = texture_eval(b->conductor.specular_reflectance, hit);
    return vscale(vmul(F, R), D * G / (4.f * wi.z));
}

/* Density of wo: density of its half vector times the reflection Jacobian
 * d(omega_m) / d(omega_o) = 1 / (4 wo.m) (Walter et al. eq. 14). */
static float roughconductor_pdf(const bsdf *b, const surface_hit *hit, vec3 wi, vec3 wo)
{
    if (wi.z <= 0.f || wo.z <= 0.f)
        return 0.f;
    vec3 m = vnormalize(vadd(wi, wo));
    if (vdot(wi, m) <= 0.f || vdot(wo, m) <= 0.f)
        return 0.f;
    microfacet d = microfacet_at(&b->conductor.rough, hit, NULL, NULL);
    return microfacet_pdf(&d, wi, m) / (4.f * vdot(wo, m));
}

static int roughconductor_sample(const bsdf *b, const surface_hit *hit, vec3 wi, float u1, vec2 u2,
                                 bsdf_sample *out)
{
    (void)u1;
    if (wi.z <= 0.f)
        return 0;
    microfacet d = microfacet_at(&b->conductor.rough, hit, NULL, NULL);
    vec3 m = microfacet_sample(&d, wi, u2);
    vec3 wo = reflect_about(wi, m);
    float wom = vdot(wo, m);
    float pdf = microfacet_pdf(&d, wi, m);
    if (!(pdf > 0.f) || wo.z <= 0.f || wom <= 0.f)
        return 0;
    /* weight = f cos_o / pdf; with visible normals D, G1(wi) and cos_i cancel,
     * leaving F G1(wo) (Heitz & d'Eon 2014). */
    float w;
    if (d.visible)
        w = microfacet_G1(&d, wo, m);
    else
        w = microfacet_G1(&d, wi, m) * microfacet_G1(&d, wo, m) * vdot(wi, m) / (wi.z * m.z);
    vec3 F = conductor_fresnel(b, hit, vdot(wi, m));
    vec3 R = texture_eval(b->conductor.specular_reflectance, hit);
    out->wo = wo;
    out->weight = vscale(vmul(F, R), w);
    out->pdf = pdf / (4.f * wom);
    out->eta = 1.f;
    return 1;
}

/* value = R F D G1(wi) G1(wo) / (4 cos_i): linear in R; the roughness enters
 * through log D + log G1(wi) + log G1(wo). */
static void roughconductor_backward(const bsdf *b, const surface_hit *hit, vec3 wi, vec3 wo, int delta, vec3 adj,
                                    uint64_t *nonfinite)
{
    if (delta || wi.z <= 0.f || wo.z <= 0.f)
        return;
    int cu, cv;
    microfacet d = microfacet_at(&b->conductor.rough, hit, &cu, &cv);
    vec3 m = vnormalize(vadd(wi, wo));
    float D = microfacet_D(&d, m);
    if (D == 0.f)
        return;
    float G = microfacet_G1(&d, wi, m) * microfacet_G1(&d, wo, m);
    vec3 base = vscale(conductor_fresnel(b, hit, vdot(wi, m)), D * G / (4.f * wi.z)); /* value / R */
    vec3 R = texture_eval(b->conductor.specular_reflectance, hit);
    texture_backward(b->conductor.specular_reflectance, hit, vmul(adj, base), nonfinite);
    const microfacet_params *rp = &b->conductor.rough;
    if (!texture_wants_grad(rp->alpha_u) && !texture_wants_grad(rp->alpha_v))
        return;
    float av = vdot(adj, vmul(base, R)); /* <adj, value> */
    float du[3], dv[3];
    microfacet_dlogD(&d, m, &du[0], &dv[0]);
    microfacet_dlogG1(&d, wi, m, &du[1], &dv[1]);
    microfacet_dlogG1(&d, wo, m, &du[2], &dv[2]);
    microfacet_backward(rp, hit, av * (du[0] + du[1] + du[2]), av * (dv[0] + dv[1] + dv[2]), cu, cv, nonfinite);
}

static int roughconductor_wants_grad(const bsdf *b)
{
    return conductor_wants_grad(b) || texture_wants_grad(b->conductor.rough.alpha_u) ||
           texture_wants_grad(b->conductor.rough.alpha_v);
}

const bsdf_ops bsdf_roughconductor_ops = {"roughconductor", roughconductor_eval, roughconductor_pdf,
                                          roughconductor_sample, NULL, roughconductor_backward,
                                          roughconductor_wants_grad, NULL, NULL};

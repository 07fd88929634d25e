/* Mitsuba's `conductor` (a smooth metal: one Dirac reflection lobe weighted
 * by the Fresnel reflectance of a complex IOR) and `roughconductor` (the
 * microfacet model of Walter et al. 2007, one-sided like Mitsuba's). */
#include <math.h>

#include "bsdf_impl.h"
#include "fresnel.h"
#include "microfacet.h"

static vec3 conductor_fresnel(const bsdf *b, const surface_hit *hit, float cos_i)
{
    return fresnel_conductor_rgb(cos_i, texture_eval(b->conductor.eta, hit), texture_eval(b->conductor.k, hit));
}

/* d F / d cos_i, per channel. */
static vec3 conductor_fresnel_dcos(const bsdf *b, const surface_hit *hit, float cos_i)
{
    vec3 eta = texture_eval(b->conductor.eta, hit), k = texture_eval(b->conductor.k, hit);
    return v3(fresnel_conductor_dcos(cos_i, eta.x, k.x), fresnel_conductor_dcos(cos_i, eta.y, k.y),
              fresnel_conductor_dcos(cos_i, eta.z, k.z));
}

/* Adds the lookup coordinates' gradient of <adj, R F(cos_i)> X (X: the
 * rest, independent of the lookups) through R and through textured eta and
 * k. F's dependence on eta and k is smooth: central differences of the
 * closed form with steps of 1e-3 of the value are accurate to ~1e-6. */
static void conductor_lookup_backward(const bsdf *b, const surface_hit *hit, float cos_i, vec3 adj, float X,
                                      texture_lookup_grad *at)
{
    const texture *R = b->conductor.specular_reflectance, *eta_t = b->conductor.eta, *k_t = b->conductor.k;
    texture_lookup_backward(R, hit, vscale(vmul(adj, conductor_fresnel(b, hit, cos_i)), X), at);
    if (eta_t->kind == TEXTURE_CONSTANT && k_t->kind == TEXTURE_CONSTANT)
        return;
    vec3 aR = vscale(vmul(adj, texture_eval(R, hit)), X);
    vec3 eta = texture_eval(eta_t, hit), k = texture_eval(k_t, hit);
    float ge[3], gk[3];
    for (int c = 0; c < 3; c++) {
        float e = vcomp(eta, c), kc = vcomp(k, c);
        float he = 1e-3f * maxf(fabsf(e), 1e-2f), hk = 1e-3f * maxf(fabsf(kc), 1e-2f);
        float dFde = (fresnel_conductor(cos_i, e + he, kc) - fresnel_conductor(cos_i, e - he, kc)) / (2.f * he);
        float dFdk = (fresnel_conductor(cos_i, e, kc + hk) - fresnel_conductor(cos_i, e, kc - hk)) / (2.f * hk);
        ge[c] = vcomp(aR, c) * dFde;
        gk[c] = vcomp(aR, c) * dFdk;
    }
    texture_lookup_backward(eta_t, hit, v3(ge[0], ge[1], ge[2]), at);
    texture_lookup_backward(k_t, hit, v3(gk[0], gk[1], gk[2]), at);
}

/* Scatters d <adj, R F(cos_i)> X / d (eta, k), texel by texel where they
 * are textured (X: the rest of the value, independent of the IOR). */
static void conductor_ior_backward(const bsdf *b, const surface_hit *hit, float cos_i, vec3 adj, float X,
                                   uint64_t *nonfinite)
{
    const texture *eta_t = b->conductor.eta, *k_t = b->conductor.k;
    if (!texture_wants_grad(eta_t) && !texture_wants_grad(k_t))
        return;
    vec3 aR = vscale(vmul(adj, texture_eval(b->conductor.specular_reflectance, hit)), X);
    vec3 eta = texture_eval(eta_t, hit), k = texture_eval(k_t, hit);
    float ge[3], gk[3];
    for (int c = 0; c < 3; c++) {
        float dFde, dFdk;
        fresnel_conductor_dior(cos_i, vcomp(eta, c), vcomp(k, c), &dFde, &dFdk);
        ge[c] = vcomp(aR, c) * dFde;
        gk[c] = vcomp(aR, c) * dFdk;
    }
    texture_backward(eta_t, hit, v3(ge[0], ge[1], ge[2]), nonfinite);
    texture_backward(k_t, hit, v3(gk[0], gk[1], gk[2]), nonfinite);
}

static int conductor_wants_grad(const bsdf *b)
{
    return texture_wants_grad(b->conductor.specular_reflectance) || texture_wants_grad(b->conductor.eta) ||
           texture_wants_grad(b->conductor.k);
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

/* value = R F(cos_i): d <adj, value> / dR = adj F, and d / d (eta, k) =
 * adj R dF / d (eta, k). */
static void conductor_backward(const bsdf *b, const surface_hit *hit, vec3 wi, vec3 wo, int delta, vec3 adj,
                               uint64_t *nonfinite)
{
    if (!delta || wi.z <= 0.f || wo.z <= 0.f)
        return;
    texture_backward(b->conductor.specular_reflectance, hit, vmul(adj, conductor_fresnel(b, hit, wi.z)), nonfinite);
    conductor_ior_backward(b, hit, wi.z, adj, 1.f, nonfinite);
}

/* coefficient = R F(wi.z): the mirror direction follows wi. */
static void conductor_eval_grad(const bsdf *b, const surface_hit *hit, vec3 wi, vec3 wo, int delta, vec3 adj,
                                unsigned want, bsdf_value_grad *g)
{
    (void)want;
    if (!delta || wi.z <= 0.f || wo.z <= 0.f)
        return;
    vec3 R = texture_eval(b->conductor.specular_reflectance, hit);
    g->wi = v3(0.f, 0.f, vdot(adj, vmul(R, conductor_fresnel_dcos(b, hit, wi.z))));
    conductor_lookup_backward(b, hit, wi.z, adj, 1.f, &g->at);
}

const bsdf_ops bsdf_conductor_ops = {"conductor", conductor_eval, conductor_pdf, conductor_sample,
                                     conductor_eval_delta, conductor_backward, conductor_wants_grad,
                                     conductor_pdf_delta, NULL,
                                     conductor_eval_grad};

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
    conductor_ior_backward(b, hit, vdot(wi, m), adj, D * G / (4.f * wi.z), nonfinite);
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

/* value = R F(wi.m) Q with Q = D(m) G1(wi) G1(wo) / (4 cos_i) and m =
 * (wi + wo) / |wi + wo|: with V = <adj, value>, dV = V dlog Q + Q <adj, R
 * dF/dcos> d(wi.m), and d m = (I - m m^T) d(wi + wo) / |wi + wo|. The uv
 * enters through R, eta, k and the roughness (dlog Q / d alpha as in
 * roughconductor_backward); so do the barycentrics and the position. */
static void roughconductor_eval_grad(const bsdf *b, const surface_hit *hit, vec3 wi, vec3 wo, int delta, vec3 adj,
                                     unsigned want, bsdf_value_grad *g)
{
    (void)want;
    if (delta || wi.z <= 0.f || wo.z <= 0.f)
        return;
    int cu, cv;
    const microfacet_params *rp = &b->conductor.rough;
    microfacet d = microfacet_at(rp, hit, &cu, &cv);
    vec3 h = vadd(wi, wo);
    float hl = vlen(h);
    vec3 m = vscale(h, 1.f / hl);
    float D = microfacet_D(&d, m), Gi = microfacet_G1(&d, wi, m), Go = microfacet_G1(&d, wo, m);
    if (D == 0.f || Gi == 0.f || Go == 0.f)
        return;
    float Q = D * Gi * Go / (4.f * wi.z), cos_im = vdot(wi, m);
    vec3 R = texture_eval(b->conductor.specular_reflectance, hit);
    float V = Q * vdot(adj, vmul(R, conductor_fresnel(b, hit, cos_im)));
    float V_cos = Q * vdot(adj, vmul(R, conductor_fresnel_dcos(b, hit, cos_im)));
    vec3 g_m = vadd(vscale(microfacet_dlogD_dm(&d, m), V), vscale(wi, V_cos));
    vec3 g_h = vscale(vsub(g_m, vscale(m, vdot(m, g_m))), 1.f / hl);
    vec3 g_wi = vadd(vscale(vsub(microfacet_dlogG1_dv(&d, wi, m), v3(0.f, 0.f, 1.f / wi.z)), V), vscale(m, V_cos));
    g->wi = vadd(g_wi, g_h);
    g->wo = vadd(vscale(microfacet_dlogG1_dv(&d, wo, m), V), g_h);
    conductor_lookup_backward(b, hit, cos_im, adj, Q, &g->at);
    /* The roughness where it is looked up (a constant axis has none). */
    float du[3], dv[3];
    microfacet_dlogD(&d, m, &du[0], &dv[0]);
    microfacet_dlogG1(&d, wi, m, &du[1], &dv[1]);
    microfacet_dlogG1(&d, wo, m, &du[2], &dv[2]);
    float dQ_dau = cu ? 0.f : V * (du[0] + du[1] + du[2]), dQ_dav = cv ? 0.f : V * (dv[0] + dv[1] + dv[2]);
    if (rp->alpha_v == rp->alpha_u) {
        texture_lookup_backward(rp->alpha_u, hit, v3(dQ_dau + dQ_dav, 0.f, 0.f), &g->at);
    } else {
        texture_lookup_backward(rp->alpha_u, hit, v3(dQ_dau, 0.f, 0.f), &g->at);
        texture_lookup_backward(rp->alpha_v, hit, v3(dQ_dav, 0.f, 0.f), &g->at);
    }
}

const bsdf_ops bsdf_roughconductor_ops = {"roughconductor", roughconductor_eval, roughconductor_pdf,
                                          roughconductor_sample, NULL, roughconductor_backward,
                                          roughconductor_wants_grad, NULL, NULL,
                                          roughconductor_eval_grad};

/* Mitsuba's dielectric family. `dielectric`: a smooth interface between two
 * dielectrics, with Dirac reflection and refraction lobes chosen with
 * probability F and 1 - F so that the Fresnel factors cancel in the weights.
 * `roughdielectric`: its microfacet version (Walter et al. 2007), two-sided.
 * `thindielectric`: a thin slab, Dirac reflection and pass-through.
 *
 * Radiance is not conserved across the interface: L / n^2 is (Veach 1997,
 * sec. 5.2). Tracing importance-style from the camera, the radiance seen on
 * wi's side is T (n_i / n_t)^2 times the radiance arriving from the refracted
 * side, so the refraction coefficient carries eta_ti^2 = (n_i / n_t)^2:
 * entering glass of relative IOR eta it is T / eta^2, leaving it T eta^2
 * (Mitsuba's `sqr(eta_ti)` factor in radiance mode). */
#include <math.h>

#include "bsdf_impl.h"
#include "fresnel.h"
#include "microfacet.h"

/* The Fresnel reflectance alone. */
static float fresnel_of_dielectric(float cos_i, float eta)
{
    float cos_t, eta_it, eta_ti;
    return fresnel_dielectric(cos_i, eta, &cos_t, &eta_it, &eta_ti);
}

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
    out->delta = BSDF_SAMPLE_DIRAC;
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

/* Reflection is chosen with probability F, refraction with 1 - F. */
static float dielectric_pdf_delta(const bsdf *b, const surface_hit *hit, vec3 wi, vec3 wo, int kind)
{
    (void)hit;
    if (kind != BSDF_SAMPLE_DIRAC)
        return 0.f;
    float cos_t, eta_it, eta_ti;
    float F = minf(fresnel_dielectric(wi.z, b->dielectric.eta, &cos_t, &eta_it, &eta_ti), 1.f);
    if (same_direction(wo, reflect_local(wi)))
        return F;
    if (F < 1.f && same_direction(wo, v3(-eta_ti * wi.x, -eta_ti * wi.y, cos_t)))
        return 1.f - F;
    return 0.f;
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
                                 unsigned want, bsdf_value_grad *g)
{
    (void)want;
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
    texture_lookup_backward(tex, hit, vscale(adj, factor), &g->at);
}

const bsdf_ops bsdf_dielectric_ops = {"dielectric", dielectric_eval, dielectric_pdf, dielectric_sample,
                                      dielectric_eval_delta, dielectric_backward, dielectric_wants_grad,
                                      dielectric_pdf_delta, NULL, dielectric_eval_grad};

/* ------------------------------------------------------ roughdielectric */

/* Mitsuba's `roughdielectric` (Walter et al. 2007, "Microfacet models for
 * refraction through rough surfaces"), for light arriving from either side.
 * With n_i, n_o the IORs on wi's and wo's sides and eta = n_o / n_i:
 *   reflection  f cos_o = S F D G / (4 |cos_i|), m = normalize(wi + wo) (eq. 13),
 *   refraction  f cos_o = T (1 - F) D G |wi.m| |wo.m| / (|cos_i| (wi.m + eta wo.m)^2),
 * m = normalize(wi + eta wo) (eq. 16), turned to the macro normal's side.
 * The refraction is Walter's eq. 21 times (n_i / n_o)^2, the radiance
 * compression across the interface that the smooth `dielectric` applies too
 * (Mitsuba's `sqr(inv_eta)` in radiance mode), which cancels its eta^2.
 * Sampling: a microfacet normal (visible normals, or D(m) cos(theta_m) with
 * Walter's roughness widening by 1.2 - 0.2 sqrt|cos_i|, sec. 5.3), then
 * reflection with probability F and refraction otherwise; the half-vector
 * Jacobians are eqs. 14 and 17. The weight is value / pdf exactly; with the
 * widened distribution that includes D / D_widened, which Mitsuba 3's
 * closed-form weight leaves out (its sample_visible = false weights are
 * biased by that ratio; with the default visible sampling they agree). */

/* Reflection or refraction between wi and wo, the relative IOR eta = n_o /
 * n_i of a refraction, and the half vector on the macro normal's side. */
static int rough_dielectric_half(const bsdf *b, vec3 wi, vec3 wo, float *eta, vec3 *m)
{
    int reflect = wi.z * wo.z > 0.f;
    *eta = wi.z > 0.f ? b->rough_dielectric.eta : 1.f / b->rough_dielectric.eta;
    vec3 h = vnormalize(vadd(wi, vscale(wo, reflect ? 1.f : *eta)));
    *m = h.z < 0.f ? vneg(h) : h;
    return reflect;
}

/* The distribution that samples microfacet normals at wi (Walter's widening
 * when not sampling visible normals). */
static microfacet rough_dielectric_sampler(microfacet d, vec3 wi)
{
    if (!d.visible) {
        float s = 1.2f - 0.2f * sqrtf(fabsf(wi.z));
        d.au *= s;
        d.av *= s;
    }
    return d;
}

/* f cos_o divided by the reflectance or transmittance texture, which *tex
 * receives; d log of it with respect to alpha_u, alpha_v when asked. */
static float rough_dielectric_value(const bsdf *b, const microfacet *d, vec3 wi, vec3 wo, const texture **tex,
                                    float *dlog_u, float *dlog_v)
{
    float eta;
    vec3 m;
    int reflect = rough_dielectric_half(b, wi, wo, &eta, &m);
    *tex = reflect ? b->rough_dielectric.specular_reflectance : b->rough_dielectric.specular_transmittance;
    if (dlog_u)
        *dlog_u = *dlog_v = 0.f;
    float D = microfacet_D(d, m);
    if (wi.z == 0.f || D == 0.f)
        return 0.f;
    float G = microfacet_G1(d, wi, m) * microfacet_G1(d, wo, m);
    float cos_t, eta_it, eta_ti;
    float F = fresnel_dielectric(vdot(wi, m), b->rough_dielectric.eta, &cos_t, &eta_it, &eta_ti);
    float value;
    if (reflect) {
        value = F * D * G / (4.f * fabsf(wi.z));
    } else {
        float wim = vdot(wi, m), wom = vdot(wo, m), denom = wim + eta * wom;
        value = fabsf((1.f - F) * D * G * wim * wom / (wi.z * denom * denom));
    }
    if (dlog_u && value != 0.f) {
        float du[3], dv[3];
        microfacet_dlogD(d, m, &du[0], &dv[0]);
        microfacet_dlogG1(d, wi, m, &du[1], &dv[1]);
        microfacet_dlogG1(d, wo, m, &du[2], &dv[2]);
        *dlog_u = du[0] + du[1] + du[2];
        *dlog_v = dv[0] + dv[1] + dv[2];
    }
    return isfinite(value) ? value : 0.f;
}

static vec3 roughdielectric_eval(const bsdf *b, const surface_hit *hit, vec3 wi, vec3 wo)
{
    microfacet d = microfacet_at(&b->rough_dielectric.rough, hit, NULL, NULL);
    const texture *tex;
    float value = rough_dielectric_value(b, &d, wi, wo, &tex, NULL, NULL);
    return value != 0.f ? vscale(texture_eval(tex, hit), value) : v3s(0.f);
}

static float roughdielectric_pdf(const bsdf *b, const surface_hit *hit, vec3 wi, vec3 wo)
{
    if (wi.z == 0.f)
        return 0.f;
    float eta;
    vec3 m;
    int reflect = rough_dielectric_half(b, wi, wo, &eta, &m);
    float wim = vdot(wi, m), wom = vdot(wo, m);
    if (wim * wi.z <= 0.f || wom * wo.z <= 0.f)
        return 0.f; /* the side tests G1 makes in eval */
    float dwh_dwo = reflect ? 1.f / (4.f * wom) : eta * eta * wom / sqrf(wim + eta * wom);
    microfacet d = rough_dielectric_sampler(microfacet_at(&b->rough_dielectric.rough, hit, NULL, NULL), wi);
    float F = fresnel_of_dielectric(wim, b->rough_dielectric.eta);
    float p = microfacet_pdf(&d, wi.z < 0.f ? vneg(wi) : wi, m) * (reflect ? F : 1.f - F) * fabsf(dwh_dwo);
    return isfinite(p) ? p : 0.f;
}

static int roughdielectric_sample(const bsdf *b, const surface_hit *hit, vec3 wi, float u1, vec2 u2,
                                  bsdf_sample *out)
{
    if (wi.z == 0.f)
        return 0;
    microfacet d = microfacet_at(&b->rough_dielectric.rough, hit, NULL, NULL);
    microfacet ds = rough_dielectric_sampler(d, wi);
    vec3 wi_up = wi.z < 0.f ? vneg(wi) : wi;
    vec3 m = microfacet_sample(&ds, wi_up, u2);
    float pdf_m = microfacet_pdf(&ds, wi_up, m);
    if (!(pdf_m > 0.f))
        return 0;
    float cos_t, eta_it, eta_ti;
    float wim = vdot(wi, m);
    float F = fresnel_dielectric(wim, b->rough_dielectric.eta, &cos_t, &eta_it, &eta_ti);
    int reflect = u1 <= F;
    float dwh_dwo, factor;
    const texture *tex;
    if (reflect) {
        out->wo = reflect_about(wi, m);
        dwh_dwo = 1.f / (4.f * vdot(out->wo, m));
        tex = b->rough_dielectric.specular_reflectance;
        factor = 1.f;
        out->eta = 1.f;
    } else {
        out->wo = refract_about(wi, m, cos_t, eta_ti);
        float wom = vdot(out->wo, m);
        dwh_dwo = eta_it * eta_it * wom / sqrf(wim + eta_it * wom);
        tex = b->rough_dielectric.specular_transmittance;
        factor = eta_ti * eta_ti; /* radiance compression, as the smooth dielectric */
        out->eta = eta_it;
    }
    float g_o = microfacet_G1(&d, out->wo, m);
    if (g_o == 0.f)
        return 0; /* wo on the wrong side of the macro or micro surface */
    /* weight = value / pdf: with visible normals D, G1(wi) and the
     * Jacobian cancel (Heitz & d'Eon 2014), leaving G1(wo). */
    float w;
    if (d.visible)
        w = g_o;
    else
        w = microfacet_D(&d, m) / microfacet_D(&ds, m) * microfacet_G1(&d, wi, m) * g_o * fabsf(wim) /
            (fabsf(wi.z) * m.z);
    out->pdf = pdf_m * (reflect ? F : 1.f - F) * fabsf(dwh_dwo);
    out->weight = vscale(texture_eval(tex, hit), w * factor);
    return isfinite(out->pdf) && out->pdf > 0.f && w > 0.f;
}

/* value = tex * base(alpha): d / dtex = base; the roughness enters through
 * log D + log G1(wi) + log G1(wo). */
static void roughdielectric_backward(const bsdf *b, const surface_hit *hit, vec3 wi, vec3 wo, int delta, vec3 adj,
                                     uint64_t *nonfinite)
{
    if (delta)
        return;
    int cu, cv;
    const microfacet_params *rp = &b->rough_dielectric.rough;
    microfacet d = microfacet_at(rp, hit, &cu, &cv);
    const texture *tex;
    float du, dv, value = rough_dielectric_value(b, &d, wi, wo, &tex, &du, &dv);
    if (value == 0.f)
        return;
    texture_backward(tex, hit, vscale(adj, value), nonfinite);
    if (!texture_wants_grad(rp->alpha_u) && !texture_wants_grad(rp->alpha_v))
        return;
    float av = vdot(adj, vscale(texture_eval(tex, hit), value)); /* <adj, value> */
    microfacet_backward(rp, hit, av * du, av * dv, cu, cv, nonfinite);
}

static int roughdielectric_wants_grad(const bsdf *b)
{
    return texture_wants_grad(b->rough_dielectric.specular_reflectance) ||
           texture_wants_grad(b->rough_dielectric.specular_transmittance) ||
           texture_wants_grad(b->rough_dielectric.rough.alpha_u) ||
           texture_wants_grad(b->rough_dielectric.rough.alpha_v);
}

const bsdf_ops bsdf_roughdielectric_ops = {"roughdielectric", roughdielectric_eval, roughdielectric_pdf,
                                           roughdielectric_sample, NULL, roughdielectric_backward,
                                           roughdielectric_wants_grad, NULL, NULL, NULL};

/* ------------------------------------------------------- thindielectric */

/* Mitsuba's `thindielectric`: a slab thin enough that both faces meet the
 * same ray. Light reflects with r = F + T^2 F (1 + F^2 + F^4 + ...) = 2F / (1
 * + F) summed over the internal bounces (F at the outer face's |cos_i|, the
 * inner face seeing the same angle), and passes straight through (wo = -wi,
 * Mitsuba's Null component) with 1 - r. Both Dirac lobes are chosen with
 * their own probability, so the weights are the textures. */
static float thin_reflectance(const bsdf *b, vec3 wi)
{
    float F = fresnel_of_dielectric(fabsf(wi.z), b->rough_dielectric.eta);
    return 2.f * F / (1.f + F);
}

static vec3 thindielectric_eval(const bsdf *b, const surface_hit *hit, vec3 wi, vec3 wo)
{
    (void)b, (void)hit, (void)wi, (void)wo;
    return v3s(0.f);
}

static float thindielectric_pdf(const bsdf *b, const surface_hit *hit, vec3 wi, vec3 wo)
{
    (void)b, (void)hit, (void)wi, (void)wo;
    return 0.f;
}

/* The Dirac coefficient towards wo: r S (reflection) or (1 - r) T (through),
 * as *factor times the texture *tex. */
static vec3 thin_coefficient(const bsdf *b, const surface_hit *hit, vec3 wi, vec3 wo, float *factor,
                             const texture **tex)
{
    float r = thin_reflectance(b, wi);
    int reflected = wi.z * wo.z > 0.f;
    *factor = reflected ? r : 1.f - r;
    *tex = reflected ? b->rough_dielectric.specular_reflectance : b->rough_dielectric.specular_transmittance;
    return vscale(texture_eval(*tex, hit), *factor);
}

static vec3 thindielectric_eval_delta(const bsdf *b, const surface_hit *hit, vec3 wi, vec3 wo)
{
    float factor;
    const texture *tex;
    return thin_coefficient(b, hit, wi, wo, &factor, &tex);
}

static int thindielectric_sample(const bsdf *b, const surface_hit *hit, vec3 wi, float u1, vec2 u2,
                                 bsdf_sample *out)
{
    (void)u2;
    float r = thin_reflectance(b, wi);
    out->delta = BSDF_SAMPLE_DIRAC;
    out->eta = 1.f;
    if (u1 <= r) {
        out->wo = reflect_local(wi);
        out->pdf = r;
        out->weight = texture_eval(b->rough_dielectric.specular_reflectance, hit);
    } else {
        out->wo = vneg(wi);
        out->pdf = 1.f - r;
        out->weight = texture_eval(b->rough_dielectric.specular_transmittance, hit);
        out->delta = BSDF_SAMPLE_NULL;
    }
    return out->pdf > 0.f;
}

static void thindielectric_backward(const bsdf *b, const surface_hit *hit, vec3 wi, vec3 wo, int delta, vec3 adj,
                                    uint64_t *nonfinite)
{
    if (!delta)
        return;
    float factor;
    const texture *tex;
    thin_coefficient(b, hit, wi, wo, &factor, &tex);
    texture_backward(tex, hit, vscale(adj, factor), nonfinite);
}

static int thindielectric_wants_grad(const bsdf *b)
{
    return texture_wants_grad(b->rough_dielectric.specular_reflectance) ||
           texture_wants_grad(b->rough_dielectric.specular_transmittance);
}

/* The reflection lobe is a Dirac lobe, the pass-through Mitsuba's Null one. */
static float thindielectric_pdf_delta(const bsdf *b, const surface_hit *hit, vec3 wi, vec3 wo, int kind)
{
    (void)hit;
    float r = thin_reflectance(b, wi);
    if (kind == BSDF_SAMPLE_DIRAC)
        return same_direction(wo, reflect_local(wi)) ? r : 0.f;
    return same_direction(wo, vneg(wi)) ? 1.f - r : 0.f;
}

static vec3 thindielectric_null_transmission(const bsdf *b, const surface_hit *hit, vec3 wi)
{
    return vscale(texture_eval(b->rough_dielectric.specular_transmittance, hit), 1.f - thin_reflectance(b, wi));
}

const bsdf_ops bsdf_thindielectric_ops = {"thindielectric", thindielectric_eval, thindielectric_pdf,
                                          thindielectric_sample, thindielectric_eval_delta,
                                          thindielectric_backward, thindielectric_wants_grad,
                                          thindielectric_pdf_delta, thindielectric_null_transmission, NULL};

/* Mitsuba's `hair`: the near-field fibre model of Chiang, Bitterli, Tappan
 * and Burley 2016 ("A Practical and Controllable Hair and Fur Model for
 * Production Path Tracing"), as src/bsdfs/hair.cpp implements it.
 *
 * The local frame is the fibre's: y along the fibre (a curve's shading
 * frame has s around it, t along it), x and z spanning its cross section,
 * z the surface normal. A direction has a longitudinal angle theta (sin
 * theta = w.y) and an azimuth phi = atan2(w.z, w.x); the hit's offset
 * across the fibre is h = sin(gamma_i), gamma_i the angle from the normal
 * to wi in the cross section. Light leaving after p = 0 (reflection),
 * 1 (transmission), 2 (one internal reflection) and p >= 3 (the rest,
 * summed) segments inside the fibre carries
 *   f cos = sum_p<3 M_p(theta_i', theta_o) 2 pi A_p N_p(dphi) + M_3(theta_i, theta_o) A_3,
 * where M_p is d'Eon et al.'s longitudinal lobe (a density over the sphere,
 * variance v_p from the longitudinal roughness; theta_i' is theta_i tilted
 * by the cuticle scales, 2^k times scale_tilt), N_p a trimmed logistic in
 * azimuth (scale s from the azimuthal roughness) around the ideal
 * deflection 2 p gamma_t - 2 gamma_i + p pi, and A_p the Fresnel
 * attenuation with absorption exp(-sigma_a 2 cos gamma_t / cos theta_t)
 * per internal segment. Sampling picks p by the luminance of A_p, then
 * theta_o from M_p and dphi from N_p (uniformly for p = 3), as Mitsuba.
 * sigma_a comes from the pigment concentrations (eumelanin and pheomelanin
 * times d'Eon et al.'s RGB coefficients) or is given (times `scale`).
 *
 * Derivatives: of the absorption (the pigment concentrations, sigma_a and
 * scale): the value is linear in each A_p, whose transmittance factors
 * differentiate in closed form. The roughnesses, the scale tilt and eta are
 * registered without a derivative (refused when enabled). */
#include <math.h>

#include "bsdf_impl.h"
#include "fresnel.h"

enum { HAIR_P_MAX = 3 };

/* d'Eon et al. 2011's absorption of the two pigments (per unit fibre radius). */
static const vec3 eumelanin_sigma_a = {0.419f, 0.697f, 1.37f};
static const vec3 pheomelanin_sigma_a = {0.187f, 0.4f, 1.05f};

pbdr_status bsdf_hair_prepare(bsdf *b)
{
    if (b->hair.prepared_version == b->hair.version)
        return PBDR_OK;
    float bm = b->hair.longitudinal_roughness, bn = b->hair.azimuthal_roughness;
    b->hair.sin_2k_alpha[0] = sinf(b->hair.scale_tilt * PI_F / 180.f);
    b->hair.cos_2k_alpha[0] = safe_sqrtf(1.f - sqrf(b->hair.sin_2k_alpha[0]));
    for (int i = 1; i < 3; i++) {
        b->hair.sin_2k_alpha[i] = 2.f * b->hair.cos_2k_alpha[i - 1] * b->hair.sin_2k_alpha[i - 1];
        b->hair.cos_2k_alpha[i] = sqrf(b->hair.cos_2k_alpha[i - 1]) - sqrf(b->hair.sin_2k_alpha[i - 1]);
    }
    /* Chiang et al.'s fits of the logistic scale and the longitudinal variances */
    b->hair.s = sqrtf(PI_F / 8.f) * (0.265f * bn + 1.194f * bn * bn + 5.372f * powf(bn, 22.f));
    b->hair.v[0] = sqrf(0.726f * bm + 0.812f * bm * bm + 3.7f * powf(bm, 20.f));
    b->hair.v[1] = 0.25f * b->hair.v[0];
    b->hair.v[2] = b->hair.v[3] = 4.f * b->hair.v[0];
    b->hair.prepared_version = b->hair.version;
    return PBDR_OK;
}

/* ---- the model's pieces */

/* The modified Bessel function I0 (series) and its logarithm (asymptotic
 * beyond 12), as Mitsuba's warp.h. */
static float bessel_i0(float x)
{
    float result = 1.f, x2 = x * x, xi = x2, denom = 4.f;
    for (int i = 1; i <= 10; i++) {
        float factor = (float)i + 1.f;
        result += xi / denom;
        xi *= x2;
        denom *= 4.f * factor * factor;
    }
    return result;
}

static float log_bessel_i0(float x)
{
    return x > 12.f ? x + 0.5f * (logf(1.f / (2.f * PI_F * x)) + 1.f / (8.f * x)) : logf(bessel_i0(x));
}

/* M_p: d'Eon et al.'s longitudinal lobe of variance v as a density over the
 * sphere (Mitsuba's square_to_rough_fiber_pdf, the fibre along y). */
static float longitudinal(float sin_i, float sin_o, float v)
{
    float kappa = 1.f / v, cos_i = safe_sqrtf(1.f - sin_i * sin_i), cos_o = safe_sqrtf(1.f - sin_o * sin_o);
    float c = cos_i * cos_o * kappa, s = sin_i * sin_o * kappa;
    if (kappa > 10.f)
        return expf(-s + log_bessel_i0(c) - kappa + 0.6931f + logf(0.5f * kappa)) * INV_TWO_PI_F;
    return expf(-s) * bessel_i0(c) * kappa / (2.f * sinhf(kappa)) * INV_TWO_PI_F;
}

static float logistic(float x, float s)
{
    x = fabsf(x);
    float e = expf(-x / s);
    return e / (s * sqrf(1.f + e));
}

static float logistic_cdf(float x, float s) { return 1.f / (1.f + expf(-x / s)); }

/* The deflection of the ideal path of p segments. */
static float ideal_dphi(int p, float gamma_i, float gamma_t)
{
    return 2.f * (float)p * gamma_t - 2.f * gamma_i + (float)p * PI_F;
}

/* N_p: the logistic of scale s trimmed to [-pi, pi] around the ideal deflection. */
static float azimuthal(float dphi, int p, float s, float gamma_i, float gamma_t)
{
    float phi = fmodf(dphi - ideal_dphi(p, gamma_i, gamma_t), 2.f * PI_F);
    if (phi < PI_F)
        phi += 2.f * PI_F;
    if (phi > PI_F)
        phi -= 2.f * PI_F;
    return logistic(phi, s) / (logistic_cdf(PI_F, s) - logistic_cdf(-PI_F, s));
}

static float trimmed_logistic_sample(float u, float s)
{
    float k = logistic_cdf(PI_F, s) - logistic_cdf(-PI_F, s);
    float x = -s * logf(1.f / (u * k + logistic_cdf(-PI_F, s)) - 1.f);
    return clampf(x, -PI_F, PI_F);
}

/* sin and |cos| of theta_i tilted by the scales for segment count p. */
static void tilt_by_scales(const bsdf *b, float sin_i, float cos_i, int p, float *sin_p, float *cos_p)
{
    const float *s2k = b->hair.sin_2k_alpha, *c2k = b->hair.cos_2k_alpha;
    switch (p) {
    case 0:
        *sin_p = sin_i * c2k[1] - cos_i * s2k[1], *cos_p = cos_i * c2k[1] + sin_i * s2k[1];
        break;
    case 1:
        *sin_p = sin_i * c2k[0] + cos_i * s2k[0], *cos_p = cos_i * c2k[0] - sin_i * s2k[0];
        break;
    case 2:
        *sin_p = sin_i * c2k[2] + cos_i * s2k[2], *cos_p = cos_i * c2k[2] - sin_i * s2k[2];
        break;
    default:
        *sin_p = sin_i, *cos_p = cos_i;
    }
    *cos_p = fabsf(*cos_p);
}

/* What depends on wi: its angles, the refracted angles, the per-segment
 * path length L (transmittance exp(-sigma_a L)) and the Fresnel factor. */
typedef struct hair_incidence {
    float sin_i, cos_i, phi_i, gamma_i, gamma_t, length, fresnel;
} hair_incidence;

static hair_incidence hair_incidence_of(const bsdf *b, vec3 wi)
{
    hair_incidence in;
    float eta = b->hair.eta;
    in.sin_i = wi.y;
    in.cos_i = safe_sqrtf(1.f - wi.y * wi.y);
    in.phi_i = atan2f(wi.z, wi.x);
    float proj = safe_sqrtf(wi.x * wi.x + wi.z * wi.z);
    float gamma = proj == 0.f ? 0.f : acosf(clampf(wi.z / proj, -1.f, 1.f));
    in.gamma_i = wi.x < 0.f ? gamma : -gamma;
    float h = sinf(in.gamma_i);
    float sin_t = in.sin_i / eta, cos_t = safe_sqrtf(1.f - sin_t * sin_t);
    float eta_p = safe_sqrtf(eta * eta - in.sin_i * in.sin_i) / in.cos_i;
    float sin_gamma_t = h / eta_p, cos_gamma_t = safe_sqrtf(1.f - sin_gamma_t * sin_gamma_t);
    in.gamma_t = asinf(clampf(sin_gamma_t, -1.f, 1.f));
    in.length = 2.f * cos_gamma_t / cos_t;
    float ct, eit, eti;
    in.fresnel = fresnel_dielectric(in.cos_i * safe_sqrtf(1.f - h * h), eta, &ct, &eit, &eti);
    return in;
}

static vec3 hair_sigma_a(const bsdf *b, const surface_hit *hit)
{
    if (b->hair.sigma_a)
        return vscale(texture_eval(b->hair.sigma_a, hit), b->hair.scale);
    return vadd(vscale(eumelanin_sigma_a, b->hair.eumelanin), vscale(pheomelanin_sigma_a, b->hair.pheomelanin));
}

static void vset(vec3 *v, int c, float x)
{
    if (c == 0)
        v->x = x;
    else if (c == 1)
        v->y = x;
    else
        v->z = x;
}

/* A_p per channel for transmittance t (one internal segment) and Fresnel
 * factor f: f, (1 - f)^2 t, (1 - f)^2 t^2 f and the rest of the geometric
 * series, (1 - f)^2 t^3 f^2 / (1 - t f); and (when da is not NULL) d A_p / d t. */
static void attenuation(float f, vec3 t, vec3 a[HAIR_P_MAX + 1], vec3 da[HAIR_P_MAX + 1])
{
    a[0] = v3s(f);
    if (da)
        da[0] = v3s(0.f);
    for (int c = 0; c < 3; c++) {
        float tc = vcomp(t, c), g = (1.f - f) * (1.f - f), tf = tc * f;
        vset(&a[1], c, g * tc);
        vset(&a[2], c, g * tc * tf);
        vset(&a[3], c, g * tc * tf * tf / (1.f - tf));
        if (da) {
            vset(&da[1], c, g);
            vset(&da[2], c, 2.f * g * tf);
            vset(&da[3], c, g * tf * tf * (3.f - 2.f * tf) / sqrf(1.f - tf));
        }
    }
}

/* The probability of each segment count: A_p's luminance over their sum. */
static void attenuation_pdf(const vec3 a[HAIR_P_MAX + 1], float pdf[HAIR_P_MAX + 1])
{
    float sum = 0.f;
    for (int p = 0; p <= HAIR_P_MAX; p++)
        sum += pdf[p] = vlum(a[p]);
    for (int p = 0; p <= HAIR_P_MAX; p++)
        pdf[p] /= sum;
}

/* The weights of A_p in the value (or of the segment probabilities in the
 * density) towards wo: M_p 2 pi N_p for p < 3, M_3 for the rest. */
static void lobe_weights(const bsdf *b, const hair_incidence *in, vec3 wo, float dphi, float w[HAIR_P_MAX + 1])
{
    for (int p = 0; p < HAIR_P_MAX; p++) {
        float sin_p, cos_p;
        tilt_by_scales(b, in->sin_i, in->cos_i, p, &sin_p, &cos_p);
        w[p] = longitudinal(sin_p, wo.y, b->hair.v[p]) * 2.f * PI_F *
               azimuthal(dphi, p, b->hair.s, in->gamma_i, in->gamma_t);
    }
    w[HAIR_P_MAX] = longitudinal(in->sin_i, wo.y, b->hair.v[HAIR_P_MAX]);
}

static float finite_or_zero(float v) { return isfinite(v) ? v : 0.f; }

/* The value and density towards wo with a deflection dphi (wo's azimuth
 * less wi's, up to 2 pi). */
static vec3 hair_value(const bsdf *b, const surface_hit *hit, vec3 wi, vec3 wo, float dphi, float *pdf_out)
{
    hair_incidence in = hair_incidence_of(b, wi);
    vec3 sigma = hair_sigma_a(b, hit), a[HAIR_P_MAX + 1];
    vec3 t = v3(expf(-sigma.x * in.length), expf(-sigma.y * in.length), expf(-sigma.z * in.length));
    attenuation(in.fresnel, t, a, NULL);
    float w[HAIR_P_MAX + 1];
    lobe_weights(b, &in, wo, dphi, w);
    vec3 value = v3s(0.f);
    for (int p = 0; p <= HAIR_P_MAX; p++)
        value = vmadd(value, a[p], w[p]);
    if (pdf_out) {
        float ap_pdf[HAIR_P_MAX + 1], pdf = 0.f;
        attenuation_pdf(a, ap_pdf);
        for (int p = 0; p <= HAIR_P_MAX; p++)
            pdf += ap_pdf[p] * w[p];
        *pdf_out = finite_or_zero(pdf);
    }
    return v3(finite_or_zero(value.x), finite_or_zero(value.y), finite_or_zero(value.z));
}

static float azimuth_of(vec3 w) { return atan2f(w.z, w.x); }

static vec3 hair_eval(const bsdf *b, const surface_hit *hit, vec3 wi, vec3 wo)
{
    return hair_value(b, hit, wi, wo, azimuth_of(wo) - azimuth_of(wi), NULL);
}

static float hair_pdf(const bsdf *b, const surface_hit *hit, vec3 wi, vec3 wo)
{
    float pdf;
    hair_value(b, hit, wi, wo, azimuth_of(wo) - azimuth_of(wi), &pdf);
    return pdf;
}

static int hair_sample(const bsdf *b, const surface_hit *hit, vec3 wi, float u1, vec2 u2, bsdf_sample *out)
{
    hair_incidence in = hair_incidence_of(b, wi);
    vec3 sigma = hair_sigma_a(b, hit), a[HAIR_P_MAX + 1];
    vec3 t = v3(expf(-sigma.x * in.length), expf(-sigma.y * in.length), expf(-sigma.z * in.length));
    attenuation(in.fresnel, t, a, NULL);
    float ap_pdf[HAIR_P_MAX + 1];
    attenuation_pdf(a, ap_pdf);
    /* the segment count, and u1 rescaled within its share for the azimuth */
    int p = 0;
    float u = u1, u_rest = u1 / ap_pdf[0];
    for (int i = 0; i < HAIR_P_MAX; i++) {
        int past = ap_pdf[i] < u;
        u -= ap_pdf[i];
        if (past)
            p = i + 1, u_rest = u / ap_pdf[i + 1];
    }
    u_rest = clampf(u_rest, 0.f, 1.f);
    float sin_p, cos_p, v = b->hair.v[p];
    tilt_by_scales(b, in.sin_i, in.cos_i, p, &sin_p, &cos_p);
    /* theta_o from M_p (Chiang et al. eq. (3)'s sampling; exp(-2 / v) underflows for small v) */
    float cos_th = clampf(1.f + v * logf(u2.x + (1.f - u2.x) * expf(-2.f / v)), -1.f, 1.f);
    float sin_th = safe_sqrtf(1.f - cos_th * cos_th), cos_phi = cosf(2.f * PI_F * u2.y);
    float sin_o = -cos_th * sin_p + sin_th * cos_phi * cos_p, cos_o = safe_sqrtf(1.f - sin_o * sin_o);
    float dphi = p < HAIR_P_MAX ? ideal_dphi(p, in.gamma_i, in.gamma_t) + trimmed_logistic_sample(u_rest, b->hair.s)
                                : 2.f * PI_F * u_rest;
    float phi_o = in.phi_i + dphi;
    out->wo = vnormalize(v3(cos_o * cosf(phi_o), sin_o, cos_o * sinf(phi_o)));
    float pdf;
    hair_value(b, hit, wi, out->wo, dphi, &pdf);
    if (!(pdf > 0.f))
        return 0;
    out->pdf = pdf;
    out->weight = vscale(hair_eval(b, hit, wi, out->wo), 1.f / pdf);
    out->eta = 1.f; /* the path crosses the whole fibre */
    out->delta = 0;
    return 1;
}

/* d <adj, value> / d sigma_a per channel: value = sum_p w_p A_p(t), t =
 * exp(-sigma_a L), so d value / d sigma_a = -L t sum_p w_p dA_p/dt. */
static void hair_backward(const bsdf *b, const surface_hit *hit, vec3 wi, vec3 wo, int delta, vec3 adj,
                          uint64_t *nonfinite)
{
    if (delta)
        return;
    hair_incidence in = hair_incidence_of(b, wi);
    vec3 sigma = hair_sigma_a(b, hit), a[HAIR_P_MAX + 1], da[HAIR_P_MAX + 1];
    vec3 t = v3(expf(-sigma.x * in.length), expf(-sigma.y * in.length), expf(-sigma.z * in.length));
    attenuation(in.fresnel, t, a, da);
    float w[HAIR_P_MAX + 1];
    lobe_weights(b, &in, wo, azimuth_of(wo) - azimuth_of(wi), w);
    vec3 value = v3s(0.f), dvalue = v3s(0.f);
    for (int p = 0; p <= HAIR_P_MAX; p++) {
        value = vmadd(value, a[p], w[p]);
        dvalue = vmadd(dvalue, da[p], w[p]);
    }
    vec3 g_sigma = vmul(adj, vscale(vmul(dvalue, t), -in.length));
    for (int c = 0; c < 3; c++)
        if (!isfinite(vcomp(value, c))) /* the value is 0 there (Mitsuba's guard) */
            vset(&g_sigma, c, 0.f);
    if (!visfinite(g_sigma)) {
        (*nonfinite)++;
        return;
    }
    if (b->hair.sigma_a) {
        texture_backward(b->hair.sigma_a, hit, vscale(g_sigma, b->hair.scale), nonfinite);
        if (b->hair.grad_scale)
            atomic_add_float(b->hair.grad_scale, vdot(g_sigma, texture_eval(b->hair.sigma_a, hit)));
        return;
    }
    if (b->hair.grad_eumelanin)
        atomic_add_float(b->hair.grad_eumelanin, vdot(g_sigma, eumelanin_sigma_a));
    if (b->hair.grad_pheomelanin)
        atomic_add_float(b->hair.grad_pheomelanin, vdot(g_sigma, pheomelanin_sigma_a));
}

static int hair_wants_grad(const bsdf *b)
{
    return b->hair.grad_eumelanin || b->hair.grad_pheomelanin || b->hair.grad_scale ||
           (b->hair.sigma_a && texture_wants_grad(b->hair.sigma_a));
}

const bsdf_ops bsdf_hair_ops = {"hair", hair_eval, hair_pdf, hair_sample, NULL, hair_backward, hair_wants_grad,
                                NULL, NULL, NULL};

/* Mitsuba's plastic family: a dielectric coating of relative IOR eta over a
 * diffuse base of reflectance R, one-sided (zero unless both directions are
 * above the surface), as Mitsuba 3's RGB variants evaluate them.
 *
 * `plastic` (smooth coating): a Dirac reflection of weight F(cos_i) S and a
 * diffuse lobe. Light refracts in (1 - F_i), scatters off the base, is
 * partly reflected back by the coating from inside (the diffuse Fresnel
 * reflectance Fdr_int; the bounces sum to 1 / (1 - R Fdr_int) with
 * `nonlinear`, Mitsuba's default 1 / (1 - Fdr_int) without), refracts out
 * (1 - F_o), and leaves with radiance compressed by 1 / eta^2:
 *   f cos_o = R / (1 - Fdr_int [R]) (1 - F_i) (1 - F_o) cos_o / (pi eta^2).
 * The specular lobe is chosen with probability F_i w / (F_i w + (1 - F_i)
 * (1 - w)), w = mean(S) / (mean(R) + mean(S)) (Mitsuba's specular sampling
 * weight), so that its Dirac coefficient F_i S over its probability is the
 * sample weight.
 *
 * `roughplastic`: a microfacet coating (Walter et al. 2007) over the same
 * base. The specular lobe is the rough dielectric's reflection S F D G /
 * (4 cos_i); the diffuse lobe replaces 1 - F by the rough interface's
 * directional transmittance t(cos), and Fdr_int by its internal diffuse
 * reflectance, both integrated once per roughness (Mitsuba precomputes the
 * same, microfacet.h's eval_transmittance / eval_reflectance):
 *   t(mu) = E_{m ~ D_wi} [G1(wo, m) (1 - F(wi.m))],     wo = refract(wi, m),
 *   r(mu) = E_{m ~ D_wi} [G1(wo, m) F(wi.m, 1 / eta)],  wo = reflect(wi, m),
 *   R_i   = 2 mean_k(r(mu_k) mu_k),
 * over the distribution of visible normals D_wi (Heitz & d'Eon 2014), by
 * Gauss-Legendre quadrature of the visible-normal sampler's unit square
 * with 128 x 128 nodes (Mitsuba: 32 x 32, or 128 x 128 where total internal
 * reflection puts a kink in the integrand), at mu_k = max(1e-6, k / 63),
 * k = 0..63 (Mitsuba's table; R_i is Mitsuba's plain mean over those 64
 * cosines, not the exact integral). Because
 * integral D_wi(m) dm = 1 for every alpha, the tables' derivatives with
 * respect to alpha are the same expectations weighted by the score
 * d log(D_wi(m) G1(wo, m)) / d alpha = d log D + d log G1(wi) + d log G1(wo),
 * integrated with the same nodes: the derivative of the model's integral,
 * so the gradient of `alpha` includes the diffuse lobe's dependence on it.
 * The tables are rebuilt (bsdf_prepare) when alpha changes, keeping those of
 * the last three alphas (finite differences alternate between two).
 *
 * `pplastic` (Mitsuba's polarized plastic, as its unpolarised RGB variants
 * compute it): S F(wi.h) D G / (4 cos_i) + R (1 - F_i) (1 - F_o) cos_o / pi,
 * no internal bounces and no 1 / eta^2, lobes chosen with the fixed
 * probability w; eta may be a texture and the roughness anisotropic.
 *
 * The IORs have no derivative (the loader refuses their gradients): they
 * enter through Fresnel terms and, for roughplastic, the tables' integrands;
 * that derivative is not implemented. The specular sampling weight only
 * shapes the sampling density, which the adjoint holds fixed. */
#include <math.h>
#include <stdlib.h>

#include "core/parallel.h"
#include "core/sampling.h"
#include "bsdf_impl.h"
#include "fresnel.h"
#include "microfacet.h"

/* Dielectric Fresnel reflectance at cos_i (either side) for relative IOR eta. */
static float fresnel_of(float cos_i, float eta)
{
    float cos_t, eta_it, eta_ti;
    return fresnel_dielectric(cos_i, eta, &cos_t, &eta_it, &eta_ti);
}

/* Mitsuba's fresnel_diffuse_reflectance: the hemispherical average of the
 * Fresnel reflectance for relative IOR eta, by the fit of Egan & Hilgeman
 * (1973) for eta < 1 and of d'Eon & Irving (2011) otherwise. */
static float fresnel_diffuse_reflectance(float eta)
{
    double e = eta, inv = 1.0 / e;
    if (eta < 1.f)
        return (float)(0.0636 * inv + e * (e * -1.4399 + 0.7099) + 0.6681);
    return (float)(0.919317 + inv * (-3.4793 + inv * (6.75335 + inv * (-7.80989 + inv * (4.98554 + inv * -1.36881)))));
}

/* Mitsuba's Texture::mean() in RGB mode: the mean of a constant's channels;
 * for a bitmap the mean of its texels' luminance (of the value, when scalar);
 * a checkerboard's the mean of its squares'. */
static double texture_mean(const texture *t)
{
    switch (t->kind) {
    case TEXTURE_CONSTANT:
        return t->channels == 1 ? t->value.x : ((double)t->value.x + t->value.y + t->value.z) / 3.0;
    case TEXTURE_BITMAP: {
        size_t n = (size_t)t->width * t->height;
        double sum = 0.0;
        for (size_t i = 0; i < n; i++) {
            const float *v = t->texels + i * (size_t)t->channels;
            sum += t->channels == 3 ? vlum(v3(v[0], v[1], v[2])) : v[0];
        }
        return n ? sum / (double)n : 0.0;
    }
    case TEXTURE_CHECKERBOARD:
        return 0.5 * (texture_mean(t->color0) + texture_mean(t->color1));
    case TEXTURE_MESH_ATTRIBUTE:
    case TEXTURE_VOLUME:
        break; /* no mean here: an even split (it only steers sampling) */
    }
    return 0.5;
}

/* ------------------------------------------------------------ shared parts */

/* Mitsuba's specular sampling weight, recomputed when the reflectances change
 * (it only steers sampling; a black material samples both lobes evenly). */
static void update_sampling_weight(bsdf *b)
{
    uint64_t v = b->plastic.diffuse_reflectance->version + b->plastic.specular_reflectance->version;
    if (v == b->plastic.weight_version)
        return;
    double d = texture_mean(b->plastic.diffuse_reflectance), s = texture_mean(b->plastic.specular_reflectance);
    b->plastic.specular_sampling_weight = d + s > 0.0 ? (float)(s / (d + s)) : 0.5f;
    b->plastic.weight_version = v;
}

static int plastic_wants_grad(const bsdf *b)
{
    return texture_wants_grad(b->plastic.diffuse_reflectance) || texture_wants_grad(b->plastic.specular_reflectance);
}

static int rough_plastic_wants_grad(const bsdf *b)
{
    return plastic_wants_grad(b) || texture_wants_grad(b->plastic.rough.alpha_u) ||
           texture_wants_grad(b->plastic.rough.alpha_v);
}

/* The diffuse base with its internal bounces: R / (1 - c R) with `nonlinear`,
 * R / (1 - c) otherwise, per channel; *dR gets its derivative in R and *dc
 * its derivative in c. */
static vec3 base_bounces(const bsdf *b, vec3 R, float c, vec3 *dR, vec3 *dc)
{
    float r[3] = {R.x, R.y, R.z}, v[3], d_r[3], d_c[3];
    for (int k = 0; k < 3; k++) {
        float inv = 1.f / (1.f - (b->plastic.nonlinear ? c * r[k] : c));
        v[k] = r[k] * inv;
        d_r[k] = b->plastic.nonlinear ? inv * inv : inv;
        d_c[k] = v[k] * inv * (b->plastic.nonlinear ? r[k] : 1.f);
    }
    *dR = v3(d_r[0], d_r[1], d_r[2]);
    *dc = v3(d_c[0], d_c[1], d_c[2]);
    return v3(v[0], v[1], v[2]);
}

/* The microfacet reflection of a rough coating: F(wi.h) D G / (4 cos_i) at
 * the half vector h, and d log of it with respect to alpha_u, alpha_v. */
static float coating_reflection(const microfacet *d, vec3 wi, vec3 wo, float eta, float *dlog_u, float *dlog_v)
{
    vec3 h = vnormalize(vadd(wi, wo));
    float D = microfacet_D(d, h);
    if (dlog_u)
        *dlog_u = *dlog_v = 0.f;
    if (D == 0.f)
        return 0.f;
    float G = microfacet_G1(d, wi, h) * microfacet_G1(d, wo, h);
    float value = fresnel_of(vdot(wi, h), eta) * D * G / (4.f * wi.z);
    if (dlog_u && value != 0.f) {
        float du[3], dv[3];
        microfacet_dlogD(d, h, &du[0], &dv[0]);
        microfacet_dlogG1(d, wi, h, &du[1], &dv[1]);
        microfacet_dlogG1(d, wo, h, &du[2], &dv[2]);
        *dlog_u = du[0] + du[1] + du[2];
        *dlog_v = dv[0] + dv[1] + dv[2];
    }
    return value;
}

/* Density of sampling wo by a microfacet reflection of wi (Walter et al. eq. 14). */
static float coating_pdf(const microfacet *d, vec3 wi, vec3 wo)
{
    vec3 h = vnormalize(vadd(wi, wo));
    if (vdot(wi, h) <= 0.f || vdot(wo, h) <= 0.f)
        return 0.f;
    return microfacet_pdf(d, wi, h) / (4.f * vdot(wo, h));
}

/* -------------------------------------------------------------- plastic */

/* The probability of choosing the Dirac reflection at cos_i. */
static float plastic_specular_probability(const bsdf *b, float F_i)
{
    float w = b->plastic.specular_sampling_weight;
    float ps = F_i * w, pd = (1.f - F_i) * (1.f - w);
    return ps + pd > 0.f ? ps / (ps + pd) : 0.f;
}

/* The diffuse lobe's value divided by the base term R / (1 - Fdr [R]). */
static float plastic_diffuse_factor(const bsdf *b, vec3 wi, vec3 wo)
{
    float eta = b->plastic.eta;
    return (1.f - fresnel_of(wi.z, eta)) * (1.f - fresnel_of(wo.z, eta)) * wo.z * INV_PI_F / (eta * eta);
}

static vec3 plastic_eval(const bsdf *b, const surface_hit *hit, vec3 wi, vec3 wo)
{
    if (wi.z <= 0.f || wo.z <= 0.f)
        return v3s(0.f);
    vec3 dR, dc;
    vec3 base = base_bounces(b, texture_eval(b->plastic.diffuse_reflectance, hit), b->plastic.fdr_int, &dR, &dc);
    return vscale(base, plastic_diffuse_factor(b, wi, wo));
}

static float plastic_pdf(const bsdf *b, const surface_hit *hit, vec3 wi, vec3 wo)
{
    (void)hit;
    if (wi.z <= 0.f || wo.z <= 0.f)
        return 0.f;
    float p_spec = plastic_specular_probability(b, fresnel_of(wi.z, b->plastic.eta));
    return (1.f - p_spec) * warp_cosine_hemisphere_pdf(wo);
}

/* The Dirac reflection's coefficient F_i S (towards the mirror direction). */
static vec3 plastic_eval_delta(const bsdf *b, const surface_hit *hit, vec3 wi, vec3 wo)
{
    if (wi.z <= 0.f || wo.z <= 0.f)
        return v3s(0.f);
    return vscale(texture_eval(b->plastic.specular_reflectance, hit), fresnel_of(wi.z, b->plastic.eta));
}

static int plastic_sample(const bsdf *b, const surface_hit *hit, vec3 wi, float u1, vec2 u2, bsdf_sample *out)
{
    if (wi.z <= 0.f)
        return 0;
    float F_i = fresnel_of(wi.z, b->plastic.eta);
    float p_spec = plastic_specular_probability(b, F_i);
    out->eta = 1.f;
    if (u1 < p_spec) {
        out->wo = reflect_local(wi);
        out->pdf = p_spec;
        out->delta = BSDF_SAMPLE_DIRAC;
        out->weight = vscale(texture_eval(b->plastic.specular_reflectance, hit), F_i / p_spec);
        return 1;
    }
    out->wo = warp_cosine_hemisphere(u2);
    out->pdf = (1.f - p_spec) * warp_cosine_hemisphere_pdf(out->wo);
    if (!(out->pdf > 0.f))
        return 0;
    out->weight = vscale(plastic_eval(b, hit, wi, out->wo), 1.f / out->pdf);
    return 1;
}

/* The specular lobe is the only Dirac one: chosen with probability p_spec. */
static float plastic_pdf_delta(const bsdf *b, const surface_hit *hit, vec3 wi, vec3 wo, int kind)
{
    (void)hit;
    if (kind != BSDF_SAMPLE_DIRAC || wi.z <= 0.f || !same_direction(wo, reflect_local(wi)))
        return 0.f;
    return plastic_specular_probability(b, fresnel_of(wi.z, b->plastic.eta));
}

/* Dirac: value = F_i S. Diffuse: value = base(R) * factor with base = R / (1
 * - Fdr [R]): d / dR = factor / (1 - Fdr) (linear) or factor / (1 - R Fdr)^2. */
static void plastic_backward(const bsdf *b, const surface_hit *hit, vec3 wi, vec3 wo, int delta, vec3 adj,
                             uint64_t *nonfinite)
{
    if (wi.z <= 0.f || wo.z <= 0.f)
        return;
    if (delta) {
        texture_backward(b->plastic.specular_reflectance, hit, vscale(adj, fresnel_of(wi.z, b->plastic.eta)),
                         nonfinite);
        return;
    }
    if (!texture_wants_grad(b->plastic.diffuse_reflectance))
        return;
    vec3 dR, dc;
    base_bounces(b, texture_eval(b->plastic.diffuse_reflectance, hit), b->plastic.fdr_int, &dR, &dc);
    texture_backward(b->plastic.diffuse_reflectance, hit, vmul(adj, vscale(dR, plastic_diffuse_factor(b, wi, wo))),
                     nonfinite);
}

const bsdf_ops bsdf_plastic_ops = {"plastic", plastic_eval, plastic_pdf, plastic_sample, plastic_eval_delta,
                                   plastic_backward, plastic_wants_grad, plastic_pdf_delta, NULL, NULL};

/* --------------------------------------------------------- roughplastic */

/* Gauss-Legendre nodes and weights of order n on [-1, 1]: the roots of the
 * Legendre polynomial P_n by Newton's method from Tricomi's approximation,
 * weights 2 / ((1 - x^2) P_n'(x)^2) (Abramowitz & Stegun 25.4.29). */
static void gauss_legendre(int n, double *x, double *w)
{
    for (int i = 0; i < n; i++) {
        double z = cos(M_PI * (i + 0.75) / (n + 0.5)), dp = 1.0;
        for (int it = 0; it < 100; it++) {
            double p0 = 1.0, p1 = z; /* P_0, P_1, then the three-term recurrence up to P_n */
            for (int k = 2; k <= n; k++) {
                double p2 = ((2.0 * k - 1.0) * z * p1 - (k - 1.0) * p0) / k;
                p0 = p1;
                p1 = p2;
            }
            dp = n * (z * p1 - p0) / (z * z - 1.0);
            double step = p1 / dp;
            z -= step;
            if (fabs(step) < 1e-15)
                break;
        }
        x[i] = z;
        w[i] = 2.0 / ((1.0 - z * z) * dp * dp);
    }
}

enum { QUAD_MAX = 128 };

/* Single-scattering albedo of a rough dielectric interface of relative IOR
 * eta seen from wi: the refracted part E[G1(wo, m) (1 - F)] or the reflected
 * part E[G1(wo, m) F] over visible normals m, by n x n Gauss-Legendre nodes u
 * (weights w) on the visible-normal sampler's unit square (Mitsuba's
 * eval_transmittance / eval_reflectance), and its derivative with respect to
 * an isotropic alpha (the score-weighted expectation, see the file comment).
 * m: room for the n x n normals. */
static void interface_albedo(const microfacet *d, vec3 wi, float eta, int refracted, int n, const float *u,
                             const double *w, vec3 *m, double *value, double *dvalue)
{
    microfacet_sample_grid(d, wi, n, u, m);
    /* G1(wi, m) is the same for every visible normal m */
    float gi_u, gi_v;
    microfacet_dlogG1(d, wi, v3(0.f, 0.f, 1.f), &gi_u, &gi_v);
    double sum = 0.0, dsum = 0.0;
    for (int i = 0; i < n; i++)
        for (int j = 0; j < n; j++) {
            vec3 mij = m[i * n + j];
            float cos_t, eta_it, eta_ti;
            float F = fresnel_dielectric(vdot(wi, mij), eta, &cos_t, &eta_it, &eta_ti);
            vec3 wo;
            float g;
            if (refracted) {
                wo = refract_about(wi, mij, cos_t, eta_ti);
                g = wo.z * wi.z >= 0.f ? 0.f : microfacet_G1(d, wo, mij) * (1.f - F);
            } else {
                wo = reflect_about(wi, mij);
                g = wo.z <= 0.f ? 0.f : microfacet_G1(d, wo, mij) * F;
            }
            if (g == 0.f)
                continue;
            float dD_u, dD_v, go_u, go_v;
            microfacet_dlogD(d, mij, &dD_u, &dD_v);
            microfacet_dlogG1(d, wo, mij, &go_u, &go_v);
            double score = (double)dD_u + dD_v + gi_u + gi_v + go_u + go_v;
            double wq = w[i] * w[j];
            sum += wq * g;
            dsum += wq * g * score;
        }
    *value = sum;
    *dvalue = dsum;
}

/* One entry of the tables: item k < 64 is t at cos_k, item 64 + k the
 * internal reflectance r at cos_k (summed into R_i afterwards). */
typedef struct table_job {
    microfacet d;
    float eta;
    float u[QUAD_MAX];
    double w[QUAD_MAX];
    vec3 *normals; /* QUAD_MAX^2 per thread */
    double value[2 * BSDF_ROUGHPLASTIC_TABLE], dvalue[2 * BSDF_ROUGHPLASTIC_TABLE];
} table_job;

static float table_cos(int k) { return fmaxf(1e-6f, (float)k / (BSDF_ROUGHPLASTIC_TABLE - 1)); }

static void table_entry(void *user, size_t item, int thread)
{
    table_job *job = user;
    int k = (int)(item % BSDF_ROUGHPLASTIC_TABLE), internal = item >= BSDF_ROUGHPLASTIC_TABLE;
    float mu = table_cos(k);
    vec3 wi = v3(sqrtf(1.f - mu * mu), 0.f, mu);
    interface_albedo(&job->d, wi, internal ? 1.f / job->eta : job->eta, !internal, QUAD_MAX, job->u, job->w,
                     job->normals + (size_t)thread * QUAD_MAX * QUAD_MAX, &job->value[item], &job->dvalue[item]);
}

/* Mitsuba's tables of the rough interface (roughplastic.cpp,
 * parameters_changed) for roughness alpha, with 128 x 128 nodes (Mitsuba
 * uses 32 x 32 outside total internal reflection): the alpha derivatives
 * then agree with differences of the tables to 1e-3, where 32 leaves 1e-2
 * for Beckmann. */
static pbdr_status build_tables(pbdr_context *ctx, const bsdf *b, float alpha, bsdf_roughplastic_tables *out)
{
    table_job *job = malloc(sizeof *job);
    vec3 *normals = malloc((size_t)ctx->threads * QUAD_MAX * QUAD_MAX * sizeof(vec3));
    if (!job || !normals) {
        free(job);
        free(normals);
        return pbdr_fail(ctx, PBDR_ERROR_OUT_OF_MEMORY, "out of memory");
    }
    job->normals = normals;
    /* the integrals run over visible normals whatever the material samples */
    float a = fmaxf(alpha, 1e-4f);
    job->d = (microfacet){b->plastic.rough.distribution, a, a, 1};
    job->eta = b->plastic.eta;
    double x[QUAD_MAX];
    gauss_legendre(QUAD_MAX, x, job->w);
    for (int i = 0; i < QUAD_MAX; i++) {
        job->u[i] = (float)(0.5 * x[i] + 0.5);
        job->w[i] *= 0.5;
    }
    pbdr_status st = parallel_for(ctx, ctx->threads, 2 * BSDF_ROUGHPLASTIC_TABLE, table_entry, job);
    if (st == PBDR_OK) {
        double ri = 0.0, dri = 0.0;
        for (int k = 0; k < BSDF_ROUGHPLASTIC_TABLE; k++) {
            out->transmittance[k] = (float)job->value[k];
            out->dtransmittance[k] = (float)job->dvalue[k];
            ri += job->value[BSDF_ROUGHPLASTIC_TABLE + k] * table_cos(k);
            dri += job->dvalue[BSDF_ROUGHPLASTIC_TABLE + k] * table_cos(k);
        }
        /* Mitsuba's mean over the table's cosines, not the exact integral */
        out->internal_reflectance = (float)(2.0 * ri / BSDF_ROUGHPLASTIC_TABLE);
        out->dinternal_reflectance = (float)(2.0 * dri / BSDF_ROUGHPLASTIC_TABLE);
        out->alpha = alpha;
    }
    free(normals);
    free(job);
    return st;
}

/* Brings the tables for the current alpha to tables[0]: from the two kept
 * from earlier alphas, or built. */
static pbdr_status roughplastic_tables(pbdr_context *ctx, bsdf *b)
{
    float alpha = b->plastic.rough.alpha_u->value.x; /* the loader takes a constant only, as Mitsuba */
    bsdf_roughplastic_tables *t = b->plastic.tables;
    if (t[0].alpha == alpha)
        return PBDR_OK;
    bsdf_roughplastic_tables keep = t[0];
    if (t[1].alpha == alpha) {
        t[0] = t[1];
        t[1] = keep;
        return PBDR_OK;
    }
    if (t[2].alpha == alpha) {
        t[0] = t[2];
        t[2] = t[1];
        t[1] = keep;
        return PBDR_OK;
    }
    pbdr_status st = build_tables(ctx, b, alpha, &t[2]);
    if (st != PBDR_OK) {
        t[2].alpha = -1.f;
        return st;
    }
    t[0] = t[2];
    t[2] = t[1];
    t[1] = keep;
    return PBDR_OK;
}

/* Linear interpolation in a table over cos in [0, 1] (Mitsuba's lerp_gather). */
static float table_lookup(const float *table, float cos)
{
    float x = cos * (BSDF_ROUGHPLASTIC_TABLE - 1);
    int i = (int)x;
    if (i > BSDF_ROUGHPLASTIC_TABLE - 2)
        i = BSDF_ROUGHPLASTIC_TABLE - 2;
    float a = x - (float)i;
    return (1.f - a) * table[i] + a * table[i + 1];
}

static float roughplastic_specular_probability(const bsdf *b, float t_i)
{
    float w = b->plastic.specular_sampling_weight;
    float ps = (1.f - t_i) * w, pd = t_i * (1.f - w);
    return ps + pd > 0.f ? ps / (ps + pd) : 0.f;
}

/* The two lobes at (wi, wo) (both above the surface): value = S * spec +
 * base(R) * diff_factor, with base = R / (1 - R_i [R]). */
typedef struct roughplastic_terms {
    microfacet d;
    int clamped_u, clamped_v;
    float spec, dspec_u, dspec_v;  /* F D G / (4 cos_i) and its d log / d alpha_u, alpha_v */
    float diff_factor;             /* t_i t_o cos_o / (pi eta^2) */
    float t_i, t_o;
    vec3 S, R, base, dbase_dR, dbase_dc;
} roughplastic_terms;

static roughplastic_terms roughplastic_terms_at(const bsdf *b, const surface_hit *hit, vec3 wi, vec3 wo,
                                                int derivatives)
{
    roughplastic_terms t;
    t.d = microfacet_at(&b->plastic.rough, hit, &t.clamped_u, &t.clamped_v);
    float eta = b->plastic.eta;
    t.spec = coating_reflection(&t.d, wi, wo, eta, derivatives ? &t.dspec_u : NULL, &t.dspec_v);
    t.t_i = table_lookup(b->plastic.tables[0].transmittance, wi.z);
    t.t_o = table_lookup(b->plastic.tables[0].transmittance, wo.z);
    t.diff_factor = t.t_i * t.t_o * wo.z * INV_PI_F / (eta * eta);
    t.S = texture_eval(b->plastic.specular_reflectance, hit);
    t.R = texture_eval(b->plastic.diffuse_reflectance, hit);
    t.base = base_bounces(b, t.R, b->plastic.tables[0].internal_reflectance, &t.dbase_dR, &t.dbase_dc);
    return t;
}

static vec3 roughplastic_eval(const bsdf *b, const surface_hit *hit, vec3 wi, vec3 wo)
{
    if (wi.z <= 0.f || wo.z <= 0.f)
        return v3s(0.f);
    roughplastic_terms t = roughplastic_terms_at(b, hit, wi, wo, 0);
    return vadd(vscale(t.S, t.spec), vscale(t.base, t.diff_factor));
}

static float roughplastic_pdf(const bsdf *b, const surface_hit *hit, vec3 wi, vec3 wo)
{
    if (wi.z <= 0.f || wo.z <= 0.f)
        return 0.f;
    float p_spec = roughplastic_specular_probability(b, table_lookup(b->plastic.tables[0].transmittance, wi.z));
    microfacet d = microfacet_at(&b->plastic.rough, hit, NULL, NULL);
    return p_spec * coating_pdf(&d, wi, wo) + (1.f - p_spec) * warp_cosine_hemisphere_pdf(wo);
}

static int roughplastic_sample(const bsdf *b, const surface_hit *hit, vec3 wi, float u1, vec2 u2,
                               bsdf_sample *out)
{
    if (wi.z <= 0.f)
        return 0;
    float p_spec = roughplastic_specular_probability(b, table_lookup(b->plastic.tables[0].transmittance, wi.z));
    if (u1 < p_spec) {
        microfacet d = microfacet_at(&b->plastic.rough, hit, NULL, NULL);
        out->wo = reflect_about(wi, microfacet_sample(&d, wi, u2));
    } else {
        out->wo = warp_cosine_hemisphere(u2);
    }
    out->pdf = roughplastic_pdf(b, hit, wi, out->wo);
    if (!(out->pdf > 0.f))
        return 0;
    out->weight = vscale(roughplastic_eval(b, hit, wi, out->wo), 1.f / out->pdf);
    out->eta = 1.f;
    return 1;
}

/* value = S spec + base(R, R_i) t_i t_o k, k = cos_o / (pi eta^2):
 *   d / dS = spec, d / dR = dbase/dR t_i t_o k,
 *   d / dalpha = <adj, S spec> dlog spec + <adj, k (base (dt_i t_o + t_i dt_o) + dbase/dc t_i t_o dR_i)>. */
static void roughplastic_backward(const bsdf *b, const surface_hit *hit, vec3 wi, vec3 wo, int delta, vec3 adj,
                                  uint64_t *nonfinite)
{
    if (delta || wi.z <= 0.f || wo.z <= 0.f)
        return;
    roughplastic_terms t = roughplastic_terms_at(b, hit, wi, wo, 1);
    texture_backward(b->plastic.specular_reflectance, hit, vscale(adj, t.spec), nonfinite);
    texture_backward(b->plastic.diffuse_reflectance, hit, vmul(adj, vscale(t.dbase_dR, t.diff_factor)), nonfinite);
    const microfacet_params *rp = &b->plastic.rough;
    if (!texture_wants_grad(rp->alpha_u))
        return;
    float spec_dot = vdot(adj, vscale(t.S, t.spec));
    float k = wo.z * INV_PI_F / (b->plastic.eta * b->plastic.eta);
    const float *dt = b->plastic.tables[0].dtransmittance;
    float dt_i = table_lookup(dt, wi.z), dt_o = table_lookup(dt, wo.z);
    vec3 ddiff = vadd(vscale(t.base, k * (dt_i * t.t_o + t.t_i * dt_o)),
                      vscale(t.dbase_dc, k * t.t_i * t.t_o * b->plastic.tables[0].dinternal_reflectance));
    float g = spec_dot * (t.dspec_u + t.dspec_v) + vdot(adj, ddiff);
    microfacet_backward(rp, hit, g, 0.f, t.clamped_u, t.clamped_u, nonfinite);
}

const bsdf_ops bsdf_roughplastic_ops = {"roughplastic", roughplastic_eval, roughplastic_pdf, roughplastic_sample,
                                        NULL, roughplastic_backward, rough_plastic_wants_grad, NULL, NULL, NULL};

/* Mitsuba's parameters_changed: the sampling weight for every member of the
 * family, plastic's Fdr_int, roughplastic's tables. */
pbdr_status bsdf_plastic_prepare(pbdr_context *ctx, bsdf *b)
{
    update_sampling_weight(b);
    if (b->type == BSDF_PLASTIC)
        b->plastic.fdr_int = fresnel_diffuse_reflectance(1.f / b->plastic.eta);
    if (b->type == BSDF_ROUGHPLASTIC)
        return roughplastic_tables(ctx, b);
    return PBDR_OK;
}

/* ------------------------------------------------------------- pplastic */

/* value = S spec + R diff: spec = F(wi.h) D G / (4 cos_i), diff = (1 - F_i) (1 - F_o) cos_o / pi. */
static float pplastic_terms(const bsdf *b, const surface_hit *hit, vec3 wi, vec3 wo, const microfacet *d,
                            float *diff, float *dlog_u, float *dlog_v)
{
    float eta = texture_eval1(b->plastic.eta_tex, hit);
    *diff = (1.f - fresnel_of(wi.z, eta)) * (1.f - fresnel_of(wo.z, eta)) * wo.z * INV_PI_F;
    return coating_reflection(d, wi, wo, eta, dlog_u, dlog_v);
}

static vec3 pplastic_eval(const bsdf *b, const surface_hit *hit, vec3 wi, vec3 wo)
{
    if (wi.z <= 0.f || wo.z <= 0.f)
        return v3s(0.f);
    microfacet d = microfacet_at(&b->plastic.rough, hit, NULL, NULL);
    float diff, spec = pplastic_terms(b, hit, wi, wo, &d, &diff, NULL, NULL);
    return vadd(vscale(texture_eval(b->plastic.specular_reflectance, hit), spec),
                vscale(texture_eval(b->plastic.diffuse_reflectance, hit), diff));
}

static float pplastic_pdf(const bsdf *b, const surface_hit *hit, vec3 wi, vec3 wo)
{
    if (wi.z <= 0.f || wo.z <= 0.f)
        return 0.f;
    float w = b->plastic.specular_sampling_weight;
    microfacet d = microfacet_at(&b->plastic.rough, hit, NULL, NULL);
    return w * coating_pdf(&d, wi, wo) + (1.f - w) * warp_cosine_hemisphere_pdf(wo);
}

static int pplastic_sample(const bsdf *b, const surface_hit *hit, vec3 wi, float u1, vec2 u2, bsdf_sample *out)
{
    if (wi.z <= 0.f)
        return 0;
    if (u1 < b->plastic.specular_sampling_weight) {
        microfacet d = microfacet_at(&b->plastic.rough, hit, NULL, NULL);
        out->wo = reflect_about(wi, microfacet_sample(&d, wi, u2));
    } else {
        out->wo = warp_cosine_hemisphere(u2);
    }
    out->pdf = pplastic_pdf(b, hit, wi, out->wo);
    if (!(out->pdf > 0.f))
        return 0;
    out->weight = vscale(pplastic_eval(b, hit, wi, out->wo), 1.f / out->pdf);
    out->eta = 1.f;
    return 1;
}

/* Linear in S and R; the roughness enters through log D + log G1(wi) + log G1(wo). */
static void pplastic_backward(const bsdf *b, const surface_hit *hit, vec3 wi, vec3 wo, int delta, vec3 adj,
                              uint64_t *nonfinite)
{
    if (delta || wi.z <= 0.f || wo.z <= 0.f)
        return;
    int cu, cv;
    microfacet d = microfacet_at(&b->plastic.rough, hit, &cu, &cv);
    float diff, du, dv, spec = pplastic_terms(b, hit, wi, wo, &d, &diff, &du, &dv);
    texture_backward(b->plastic.specular_reflectance, hit, vscale(adj, spec), nonfinite);
    texture_backward(b->plastic.diffuse_reflectance, hit, vscale(adj, diff), nonfinite);
    const microfacet_params *rp = &b->plastic.rough;
    if (!texture_wants_grad(rp->alpha_u) && !texture_wants_grad(rp->alpha_v))
        return;
    float spec_dot = vdot(adj, vscale(texture_eval(b->plastic.specular_reflectance, hit), spec));
    microfacet_backward(rp, hit, spec_dot * du, spec_dot * dv, cu, cv, nonfinite);
}

const bsdf_ops bsdf_pplastic_ops = {"pplastic", pplastic_eval, pplastic_pdf, pplastic_sample, NULL,
                                    pplastic_backward, rough_plastic_wants_grad, NULL, NULL, NULL};

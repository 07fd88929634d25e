/* Sampling checks for materials with non-Dirac, Dirac and null lobes. */
#include "bsdf_check.h"

#include <math.h>
#include <stdio.h>
#include <string.h>

#include "core/rng.h"
#include "pbdr.h"
#include "test.h"

pbdr_scene *bsdf_check_load(pbdr_context *ctx, const char *bsdf_xml)
{
    char xml[16384];
    snprintf(xml, sizeof xml, "<scene version='3.0.0'><shape type='rectangle' id='s'>%s</shape></scene>", bsdf_xml);
    pbdr_scene *sc = NULL;
    REQUIRE_OK(ctx, pbdr_scene_load_string(ctx, xml, test_tmpdir(), NULL, &sc));
    return sc;
}

bsdf_check_loaded bsdf_check_load_one(const char *bsdf_xml)
{
    bsdf_check_loaded l;
    l.ctx = test_context(1);
    l.sc = bsdf_check_load(l.ctx, bsdf_xml);
    l.b = l.sc->shapes[0].bsdf;
    l.hit = bsdf_check_hit(&l.sc->shapes[0], (vec2){0.37f, 0.61f});
    return l;
}

void bsdf_check_unload(bsdf_check_loaded *l)
{
    pbdr_scene_release(l->sc);
    pbdr_context_release(l->ctx);
}

surface_hit bsdf_check_hit(const shape *s, vec2 uv)
{
    surface_hit h;
    memset(&h, 0, sizeof h);
    h.uv = uv;
    h.shape = s;
    h.ng = v3(0.f, 0.f, 1.f);
    h.sh = (frame){v3(1.f, 0.f, 0.f), v3(0.f, 1.f, 0.f), v3(0.f, 0.f, 1.f)};
    h.dp_du = v3(1.f, 0.f, 0.f);
    h.dp_dv = v3(0.f, 1.f, 0.f);
    return h;
}

vec3 bsdf_check_dir(float cos_t, float phi)
{
    float s = sqrtf(fmaxf(0.f, 1.f - cos_t * cos_t));
    return v3(s * cosf(phi), s * sinf(phi), cos_t);
}

/* ln Gamma by Lanczos' approximation (g = 7, 9 terms). */
static double log_gamma(double x)
{
    static const double c[9] = {0.99999999999980993,  676.5203681218851,     -1259.1392167224028,
                                771.32342877765313,   -176.61502916214059,   12.507343278686905,
                                -0.13857109526572012, 9.9843695780195716e-6, 1.5056327351493116e-7};
    if (x < 0.5)
        return log(M_PI / sin(M_PI * x)) - log_gamma(1.0 - x);
    x -= 1.0;
    double a = c[0], t = x + 7.5;
    for (int i = 1; i < 9; i++)
        a += c[i] / (x + i);
    return 0.5 * log(2.0 * M_PI) + (x + 0.5) * log(t) - t + log(a);
}

/* Q(a, x) = Gamma(a, x) / Gamma(a): the power series of P for x < a + 1,
 * else the continued fraction of Q (modified Lentz). */
double bsdf_check_gamma_q(double a, double x)
{
    if (x <= 0.0)
        return 1.0;
    double lg = log_gamma(a);
    if (x < a + 1.0) {
        double term = 1.0 / a, sum = term;
        for (int n = 1; n < 10000 && fabs(term) > 1e-16 * fabs(sum); n++) {
            term *= x / (a + n);
            sum += term;
        }
        return 1.0 - sum * exp(-x + a * log(x) - lg);
    }
    double b = x + 1.0 - a, c = 1e300, d = 1.0 / b, h = d;
    for (int i = 1; i < 10000; i++) {
        double an = -i * (i - a);
        b += 2.0;
        d = an * d + b;
        if (fabs(d) < 1e-300)
            d = 1e-300;
        c = b + an / c;
        if (fabs(c) < 1e-300)
            c = 1e-300;
        d = 1.0 / d;
        double delta = d * c;
        h *= delta;
        if (fabs(delta - 1.0) < 1e-15)
            break;
    }
    return exp(-x + a * log(x) - lg) * h;
}

enum { BINS_T = 32, BINS_P = 32, SUB = 8, MAX_DELTA = 8 };

/* Bin coordinates of a direction around the frame f: t = sqrt(theta / pi), phi. */
static int bin_of(const frame *f, vec3 w)
{
    vec3 l = frame_to_local(f, w);
    double theta = acos(fmax(-1.0, fmin(1.0, (double)l.z))), phi = atan2((double)l.y, (double)l.x);
    if (phi < 0.0)
        phi += 2.0 * M_PI;
    int it = (int)(sqrt(theta / M_PI) * BINS_T), ip = (int)(phi / (2.0 * M_PI) * BINS_P);
    it = it < 0 ? 0 : (it >= BINS_T ? BINS_T - 1 : it);
    ip = ip < 0 ? 0 : (ip >= BINS_P ? BINS_P - 1 : ip);
    return it * BINS_P + ip;
}

typedef struct delta_dir {
    vec3 wo;
    int kind, count;
    float pdf;
} delta_dir;

bsdf_check_result bsdf_check_sampling(const char *what, const bsdf *b, const surface_hit *hit, vec3 wi, vec3 centre,
                                      int n, uint64_t seed)
{
    static double expected[BINS_T * BINS_P];
    static int observed[BINS_T * BINS_P];
    bsdf_check_result res;
    memset(&res, 0, sizeof res);
    memset(expected, 0, sizeof expected);
    memset(observed, 0, sizeof observed);
    frame f = frame_from_normal(vnormalize(centre));

    /* Quadrature: midpoints of SUB x SUB cells in each bin, theta = pi t^2. */
    for (int i = 0; i < BINS_T * SUB; i++) {
        double t = (i + 0.5) / (BINS_T * SUB), theta = M_PI * t * t;
        double jac = sin(theta) * 2.0 * M_PI * t / (BINS_T * SUB) * (2.0 * M_PI / (BINS_P * SUB));
        for (int j = 0; j < BINS_P * SUB; j++) {
            double phi = 2.0 * M_PI * (j + 0.5) / (BINS_P * SUB);
            vec3 l = v3((float)(sin(theta) * cos(phi)), (float)(sin(theta) * sin(phi)), (float)cos(theta));
            vec3 wo = vnormalize(frame_to_world(&f, l));
            vec3 e = bsdf_eval(b, hit, wi, wo);
            double p = bsdf_pdf(b, hit, wi, wo);
            res.albedo[0] += e.x * jac, res.albedo[1] += e.y * jac, res.albedo[2] += e.z * jac;
            res.pdf_integral += p * jac;
            expected[(i / SUB) * BINS_P + j / SUB] += p * jac * n;
        }
    }

    /* Monte Carlo. */
    rng r = rng_seed(seed, 11);
    double sum[3] = {0}, sum2[3] = {0};
    int smooth = 0, pdf_bad = 0, weight_bad = 0, delta_bad = 0, ndelta = 0;
    delta_dir deltas[MAX_DELTA];
    for (int k = 0; k < n; k++) {
        float u1 = rng_next(&r);
        vec2 u2 = {rng_next(&r), rng_next(&r)};
        bsdf_sample s;
        if (!bsdf_sample_dir(b, hit, wi, u1, u2, &s))
            continue;
        for (int c = 0; c < 3; c++) {
            double w = vcomp(s.weight, c);
            sum[c] += w;
            sum2[c] += w * w;
        }
        if (!s.delta) {
            smooth++;
            observed[bin_of(&f, s.wo)]++;
            float p = bsdf_pdf(b, hit, wi, s.wo);
            vec3 e = bsdf_eval(b, hit, wi, s.wo);
            if (!(fabsf(p - s.pdf) <= 2e-3f * s.pdf))
                pdf_bad++;
            for (int c = 0; c < 3; c++)
                if (!(fabsf(vcomp(e, c) / s.pdf - vcomp(s.weight, c)) <= 2e-3f * vcomp(s.weight, c) + 1e-7f)) {
                    weight_bad++;
                    break;
                }
            continue;
        }
        vec3 v = bsdf_sample_value(b, hit, wi, &s);
        float pd = bsdf_pdf_delta(b, hit, wi, s.wo, s.delta);
        int bad = !(fabsf(pd - s.pdf) <= 1e-4f * s.pdf);
        for (int c = 0; c < 3; c++)
            bad |= !(fabsf(vcomp(v, c) / s.pdf - vcomp(s.weight, c)) <= 1e-4f * vcomp(s.weight, c) + 1e-7f);
        if (bad && delta_bad++ == 0)
            printf("    %s: Dirac sample wo=(%.4f %.4f %.4f) kind %d: pdf %.6g, pdf_delta %.6g, weight %.6g, "
                   "value / pdf %.6g\n",
                   what, s.wo.x, s.wo.y, s.wo.z, s.delta, s.pdf, pd, s.weight.x, v.x / s.pdf);
        int d = 0;
        while (d < ndelta && !(deltas[d].kind == s.delta && vdot(deltas[d].wo, s.wo) > 1.f - 1e-5f))
            d++;
        if (d == ndelta && ndelta < MAX_DELTA)
            deltas[ndelta++] = (delta_dir){s.wo, s.delta, 0, s.pdf};
        if (d < ndelta)
            deltas[d].count++;
    }
    for (int c = 0; c < 3; c++) {
        res.mean[c] = sum[c] / n;
        res.sem[c] = sqrt(fmax(sum2[c] / n - res.mean[c] * res.mean[c], 0.0) / n);
    }
    res.smooth_fraction = (double)smooth / n;

    /* Each Dirac direction: its frequency is its pdf; its coefficient is
     * part of the albedo. */
    for (int d = 0; d < ndelta; d++) {
        double freq = (double)deltas[d].count / n, p = deltas[d].pdf;
        double tol = 5.0 * sqrt(p * (1.0 - p) / n) + 1e-3;
        CHECK_MSG(fabs(freq - p) <= tol, "%s: Dirac direction %d (kind %d) sampled with frequency %.5f, pdf %.5f",
                  what, d, deltas[d].kind, freq, p);
        bsdf_sample s = {.wo = deltas[d].wo, .delta = deltas[d].kind};
        vec3 v = bsdf_sample_value(b, hit, wi, &s);
        res.dirac[0] += v.x, res.dirac[1] += v.y, res.dirac[2] += v.z;
    }
    for (int c = 0; c < 3; c++) {
        double want = res.albedo[c] + res.dirac[c];
        double tol = 5.0 * res.sem[c] + 3e-3 * fmax(want, 1e-3);
        CHECK_MSG(fabs(res.mean[c] - want) <= tol,
                  "%s wi=(%.3f %.3f %.3f) ch %d: mean weight %.5f, quadrature %.5f + Dirac %.5f (tol %.5f)", what, wi.x,
                  wi.y, wi.z, c, res.mean[c], res.albedo[c], res.dirac[c], tol);
    }
    CHECK_MSG(pdf_bad == 0, "%s wi.z=%.3f: %d samples whose pdf differs from bsdf_pdf", what, wi.z, pdf_bad);
    CHECK_MSG(weight_bad == 0, "%s wi.z=%.3f: %d samples whose weight differs from eval / pdf", what, wi.z,
              weight_bad);
    CHECK_MSG(delta_bad == 0, "%s wi.z=%.3f: %d Dirac samples inconsistent with pdf_delta / sample value", what,
              wi.z, delta_bad);
    double pdf_tol = 4.0 * sqrt(res.smooth_fraction * (1.0 - res.smooth_fraction) / n) + 3e-3;
    CHECK_MSG(res.pdf_integral <= 1.0 + 3e-3, "%s wi.z=%.3f: pdf integrates to %.5f > 1", what, wi.z,
              res.pdf_integral);
    CHECK_MSG(fabs(res.pdf_integral - res.smooth_fraction) <= pdf_tol,
              "%s wi.z=%.3f: pdf integral %.5f, share of non-Dirac samples %.5f", what, wi.z, res.pdf_integral,
              res.smooth_fraction);

    /* Chi-square over the bins, those expecting fewer than 5 pooled. */
    double chi2 = 0.0, pooled_e = 0.0, pooled_o = 0.0;
    int dof = -1;
    for (int i = 0; i < BINS_T * BINS_P; i++) {
        if (expected[i] < 5.0) {
            pooled_e += expected[i];
            pooled_o += observed[i];
            continue;
        }
        double dev = observed[i] - expected[i];
        chi2 += dev * dev / expected[i];
        dof++;
    }
    /* The pooled bin (samples where the quadrature saw no density land here too). */
    if (pooled_e >= 5.0) {
        chi2 += (pooled_o - pooled_e) * (pooled_o - pooled_e) / pooled_e;
        dof++;
    } else {
        CHECK_MSG(pooled_o <= pooled_e + 5.0 * sqrt(pooled_e) + 5.0,
                  "%s wi.z=%.3f: %.0f samples in bins expecting %.2f in all", what, wi.z, pooled_o, pooled_e);
    }
    res.chi2_p = dof > 0 ? bsdf_check_gamma_q(0.5 * dof, 0.5 * chi2) : 1.0;
    CHECK_MSG(res.chi2_p >= 1e-3, "%s wi=(%.3f %.3f %.3f): chi-square %.1f with %d degrees of freedom, p = %.3g",
              what, wi.x, wi.y, wi.z, chi2, dof, res.chi2_p);
    return res;
}

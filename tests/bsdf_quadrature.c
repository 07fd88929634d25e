/* Checks shared by the BSDF tests: sampling against quadrature, chi-square. */
#include "bsdf_quadrature.h"

#include <math.h>
#include <string.h>

#include "core/rng.h"
#include "test.h"

const texture *tex_const(int channels, vec3 v)
{
    static texture pool[512];
    static int used;
    texture *t = &pool[used++ % 512];
    memset(t, 0, sizeof *t);
    t->kind = TEXTURE_CONSTANT;
    t->channels = channels;
    t->value = v;
    return t;
}

surface_hit test_hit(void)
{
    surface_hit h;
    memset(&h, 0, sizeof h);
    h.uv = (vec2){0.25f, 0.75f};
    return h;
}

vec3 dir_from(float cos_t, float phi)
{
    float s = sqrtf(fmaxf(0.f, 1.f - cos_t * cos_t));
    return v3(s * cosf(phi), s * sinf(phi), cos_t);
}

double fresnel_reference(double cos_i, double n1, double n2)
{
    cos_i = fabs(cos_i);
    double sin_t = n1 / n2 * sqrt(fmax(0.0, 1.0 - cos_i * cos_i));
    if (sin_t >= 1.0)
        return 1.0;
    double cos_t = sqrt(1.0 - sin_t * sin_t);
    double rs = (n1 * cos_i - n2 * cos_t) / (n1 * cos_i + n2 * cos_t);
    double rp = (n2 * cos_i - n1 * cos_t) / (n2 * cos_i + n1 * cos_t);
    return 0.5 * (rs * rs + rp * rp);
}

/* The quadrature of `quadrature`, counting only directions wo with
 * wo.z * side >= 0 (side 0: all). */
static quad_result quadrature_side(const bsdf *b, vec3 wi, vec3 c, int nt, int nphi, float side)
{
    surface_hit hit = test_hit();
    frame f = frame_from_normal(c);
    quad_result q;
    memset(&q, 0, sizeof q);
    for (int i = 0; i < nt; i++) {
        double t = (i + 0.5) / nt, theta = M_PI * t * t;
        double jac = sin(theta) * 2.0 * M_PI * t / nt * (2.0 * M_PI / nphi);
        for (int j = 0; j < nphi; j++) {
            double phi = 2.0 * M_PI * (j + 0.5) / nphi;
            vec3 l = v3((float)(sin(theta) * cos(phi)), (float)(sin(theta) * sin(phi)), (float)cos(theta));
            vec3 wo = vnormalize(frame_to_world(&f, l));
            if (wo.z * side < 0.f)
                continue;
            vec3 e = bsdf_eval(b, &hit, wi, wo);
            double p = bsdf_pdf(b, &hit, wi, wo);
            q.albedo[0] += e.x * jac;
            q.albedo[1] += e.y * jac;
            q.albedo[2] += e.z * jac;
            q.pdf += p * jac;
            q.pdf_wo[0] += p * wo.x * jac;
            q.pdf_wo[1] += p * wo.y * jac;
            q.pdf_wo[2] += p * wo.z * jac;
        }
    }
    return q;
}

quad_result quadrature(const bsdf *b, vec3 wi, vec3 c, int nt, int nphi)
{
    return quadrature_side(b, wi, c, nt, nphi, 0.f);
}

/* Monte Carlo with bsdf_sample_dir: the mean weight of non-Dirac samples
 * (zero for the others) and its standard error, the fraction of non-Dirac
 * samples, their mean direction (over all samples), the Dirac samples' mean
 * weight and fraction, and how many samples disagreed with bsdf_pdf /
 * bsdf_eval / bsdf_sample_value. */
typedef struct mc_result {
    double mean[3], stderr_[3], valid, mean_wo[3], dirac_mean[3], dirac;
    int pdf_mismatch, weight_mismatch;
} mc_result;

static mc_result monte_carlo(const bsdf *b, vec3 wi, int n, uint64_t seed)
{
    surface_hit hit = test_hit();
    rng r = rng_seed(seed, 7);
    mc_result m;
    memset(&m, 0, sizeof m);
    double sum[3] = {0}, sum2[3] = {0};
    for (int i = 0; i < n; i++) {
        float u1 = rng_next(&r);
        vec2 u2 = {rng_next(&r), rng_next(&r)};
        bsdf_sample s;
        if (!bsdf_sample_dir(b, &hit, wi, u1, u2, &s))
            continue;
        if (s.delta) {
            /* weight = value / lobe probability */
            vec3 value = bsdf_sample_value(b, &hit, wi, &s);
            m.dirac += 1.0;
            for (int c = 0; c < 3; c++) {
                m.dirac_mean[c] += vcomp(s.weight, c);
                if (!(fabsf(vcomp(s.weight, c) * s.pdf - vcomp(value, c)) <= 2e-3f * vcomp(value, c) + 1e-7f)) {
                    m.weight_mismatch++;
                    break;
                }
            }
            continue;
        }
        m.valid += 1.0;
        m.mean_wo[0] += s.wo.x;
        m.mean_wo[1] += s.wo.y;
        m.mean_wo[2] += s.wo.z;
        for (int c = 0; c < 3; c++) {
            double w = vcomp(s.weight, c);
            sum[c] += w;
            sum2[c] += w * w;
        }
        float p = bsdf_pdf(b, &hit, wi, s.wo);
        vec3 e = bsdf_eval(b, &hit, wi, s.wo);
        if (!(fabsf(p - s.pdf) <= 2e-3f * s.pdf))
            m.pdf_mismatch++;
        for (int c = 0; c < 3; c++)
            if (!(fabsf(vcomp(e, c) / s.pdf - vcomp(s.weight, c)) <= 2e-3f * vcomp(s.weight, c) + 1e-7f)) {
                m.weight_mismatch++;
                break;
            }
    }
    for (int c = 0; c < 3; c++) {
        m.mean[c] = sum[c] / n;
        m.stderr_[c] = sqrt(fmax(sum2[c] / n - m.mean[c] * m.mean[c], 0.0) / n);
        m.mean_wo[c] /= n;
        m.dirac_mean[c] /= n;
    }
    m.valid /= n;
    m.dirac /= n;
    return m;
}

/* check_sampling with the quadrature q. */
static sampling_check check_against(const char *what, const bsdf *b, vec3 wi, quad_result q, int n, uint64_t seed)
{
    mc_result m = monte_carlo(b, wi, n, seed);
    for (int c = 0; c < 3; c++) {
        double tol = 5.0 * m.stderr_[c] + 3e-3 * fmax(q.albedo[c], 1e-3) + 1e-4;
        CHECK_MSG(fabs(m.mean[c] - q.albedo[c]) <= tol,
                  "%s wi=(%.3f %.3f %.3f) ch %d: sampled albedo %.5f, quadrature %.5f (tol %.5f)", what, wi.x, wi.y,
                  wi.z, c, m.mean[c], q.albedo[c], tol);
    }
    /* Float rounding can exceed the 2e-3 relative bound on a rare sample
     * (near total internal reflection); a systematic error fails many. */
    int allowed = (int)(1e-4 * n);
    CHECK_MSG(m.pdf_mismatch <= allowed, "%s wi.z=%.3f: %d samples whose pdf differs from bsdf_pdf", what, wi.z,
              m.pdf_mismatch);
    CHECK_MSG(m.weight_mismatch <= allowed, "%s wi.z=%.3f: %d samples whose weight differs from value/pdf", what,
              wi.z, m.weight_mismatch);
    double pdf_tol = 4.0 * sqrt(m.valid * (1.0 - m.valid) / n) + 3e-3;
    CHECK_MSG(q.pdf <= 1.0 + 3e-3, "%s wi.z=%.3f: pdf integrates to %.5f > 1", what, wi.z, q.pdf);
    CHECK_MSG(fabs(q.pdf - m.valid) <= pdf_tol, "%s wi.z=%.3f: pdf integral %.5f, fraction of samples %.5f", what,
              wi.z, q.pdf, m.valid);
    for (int c = 0; c < 3; c++) {
        double tol = 5.0 / sqrt((double)n) + 3e-3;
        CHECK_MSG(fabs(q.pdf_wo[c] - m.mean_wo[c]) <= tol, "%s wi.z=%.3f: E[wo_%d] sampled %.5f, from pdf %.5f", what,
                  wi.z, c, m.mean_wo[c], q.pdf_wo[c]);
    }
    sampling_check out;
    memcpy(out.albedo, q.albedo, sizeof out.albedo);
    memcpy(out.dirac_albedo, m.dirac_mean, sizeof out.dirac_albedo);
    out.dirac_fraction = m.dirac;
    return out;
}

sampling_check check_sampling(const char *what, const bsdf *b, vec3 wi, vec3 centre, int nt, int nphi, int n,
                              uint64_t seed)
{
    return check_against(what, b, wi, quadrature(b, wi, centre, nt, nphi), n, seed);
}

sampling_check check_sampling_two_lobes(const char *what, const bsdf *b, vec3 wi, vec3 c_reflect, vec3 c_transmit,
                                        int nt, int nphi, int n, uint64_t seed)
{
    float side = wi.z >= 0.f ? 1.f : -1.f;
    quad_result r = quadrature_side(b, wi, c_reflect, nt, nphi, side);
    quad_result t = quadrature_side(b, wi, c_transmit, nt, nphi, -side);
    for (int c = 0; c < 3; c++) {
        r.albedo[c] += t.albedo[c];
        r.pdf_wo[c] += t.pdf_wo[c];
    }
    r.pdf += t.pdf;
    return check_against(what, b, wi, r, n, seed);
}

/* ------------------------------------------------------------ chi-square */

/* The regularised upper incomplete gamma function Q(a, x): its series below
 * x = a + 1, its continued fraction (modified Lentz) above (Abramowitz &
 * Stegun 6.5.29 and 6.5.31). */
static double gamma_q(double a, double x)
{
    if (x <= 0.0)
        return 1.0;
    double log_front = -x + a * log(x) - lgamma(a);
    if (x < a + 1.0) {
        double term = 1.0 / a, sum = term;
        for (int k = 1; k < 100000 && fabs(term) > 1e-16 * fabs(sum); k++) {
            term *= x / (a + k);
            sum += term;
        }
        return fmax(0.0, 1.0 - exp(log_front) * sum);
    }
    double tiny = 1e-300, b = x + 1.0 - a, c = 1.0 / tiny, d = 1.0 / b, h = d;
    for (int k = 1; k < 100000; k++) {
        double an = -k * (k - a);
        b += 2.0;
        d = an * d + b;
        if (fabs(d) < tiny)
            d = tiny;
        c = b + an / c;
        if (fabs(c) < tiny)
            c = tiny;
        d = 1.0 / d;
        double delta = d * c;
        h *= delta;
        if (fabs(delta - 1.0) < 1e-15)
            break;
    }
    return exp(log_front) * h;
}

enum { CHI2_NZ = 20, CHI2_NPHI = 40, CHI2_CELLS = CHI2_NZ * CHI2_NPHI };

/* The pdf's integral over the cell z in [z0, z1], phi in [p0, p1] (solid
 * angle dz dphi), by the midpoint rule refined until two successive
 * resolutions agree. */
static double cell_integral(const bsdf *b, const surface_hit *hit, vec3 wi, double z0, double z1, double p0,
                            double p1)
{
    double prev = -1.0;
    for (int sub = 8;; sub *= 2) {
        double sum = 0.0, dz = (z1 - z0) / sub, dp = (p1 - p0) / sub;
        for (int i = 0; i < sub; i++) {
            double z = z0 + (i + 0.5) * dz, s = sqrt(fmax(0.0, 1.0 - z * z));
            for (int j = 0; j < sub; j++) {
                double phi = p0 + (j + 0.5) * dp;
                vec3 wo = v3((float)(s * cos(phi)), (float)(s * sin(phi)), (float)z);
                sum += bsdf_pdf(b, hit, wi, wo);
            }
        }
        sum *= dz * dp;
        if (sub >= 256 || fabs(sum - prev) <= 1e-3 * sum + 1e-9)
            return sum;
        prev = sum;
    }
}

static int chi2_cell(vec3 w)
{
    int iz = (int)((w.z + 1.f) * 0.5f * CHI2_NZ);
    double phi = atan2(w.y, w.x);
    if (phi < 0.0)
        phi += 2.0 * M_PI;
    int ip = (int)(phi / (2.0 * M_PI) * CHI2_NPHI);
    iz = iz < 0 ? 0 : (iz >= CHI2_NZ ? CHI2_NZ - 1 : iz);
    ip = ip < 0 ? 0 : (ip >= CHI2_NPHI ? CHI2_NPHI - 1 : ip);
    return iz * CHI2_NPHI + ip;
}

double check_chi2(const char *what, const bsdf *b, vec3 wi, int n, uint64_t seed)
{
    static double observed[CHI2_CELLS + 1], expected[CHI2_CELLS + 1];
    memset(observed, 0, sizeof observed);
    surface_hit hit = test_hit();
    rng r = rng_seed(seed, 11);
    for (int i = 0; i < n; i++) {
        float u1 = rng_next(&r);
        vec2 u2 = {rng_next(&r), rng_next(&r)};
        bsdf_sample s;
        if (!bsdf_sample_dir(b, &hit, wi, u1, u2, &s) || s.delta)
            observed[CHI2_CELLS] += 1.0; /* Dirac or no sample */
        else
            observed[chi2_cell(s.wo)] += 1.0;
    }
    double total = 0.0;
    for (int iz = 0; iz < CHI2_NZ; iz++)
        for (int ip = 0; ip < CHI2_NPHI; ip++) {
            double z0 = -1.0 + 2.0 * iz / CHI2_NZ, z1 = -1.0 + 2.0 * (iz + 1) / CHI2_NZ;
            double p0 = 2.0 * M_PI * ip / CHI2_NPHI, p1 = 2.0 * M_PI * (ip + 1) / CHI2_NPHI;
            double e = n * cell_integral(b, &hit, wi, z0, z1, p0, p1);
            expected[iz * CHI2_NPHI + ip] = e;
            total += e;
        }
    expected[CHI2_CELLS] = fmax(0.0, n - total);
    double chi2 = 0.0, pooled_o = 0.0, pooled_e = 0.0;
    int cells = 0, empty_hit = 0;
    for (int k = 0; k <= CHI2_CELLS; k++) {
        if (expected[k] == 0.0 && observed[k] > 0.0 && k < CHI2_CELLS)
            empty_hit++;
        if (expected[k] < 5.0) {
            pooled_o += observed[k];
            pooled_e += expected[k];
            continue;
        }
        chi2 += (observed[k] - expected[k]) * (observed[k] - expected[k]) / expected[k];
        cells++;
    }
    if (pooled_e >= 5.0) {
        chi2 += (pooled_o - pooled_e) * (pooled_o - pooled_e) / pooled_e;
        cells++;
    } else if (pooled_o > pooled_e + 5.0 * sqrt(pooled_e + 1.0) + 5.0) {
        empty_hit++;
    }
    double p = cells > 1 ? gamma_q(0.5 * (cells - 1), 0.5 * chi2) : 1.0;
    printf("    chi2 %s wi=(%.2f %.2f %.2f): %.1f over %d cells, p = %.3g\n", what, wi.x, wi.y, wi.z, chi2, cells, p);
    CHECK_MSG(empty_hit == 0, "%s: samples where the pdf integrates to 0 (%d cells)", what, empty_hit);
    CHECK_MSG(p >= 1e-3, "%s wi=(%.3f %.3f %.3f): chi-square %.1f over %d cells, p-value %.3g < 1e-3", what, wi.x,
              wi.y, wi.z, chi2, cells, p);
    return p;
}

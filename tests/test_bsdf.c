/* BSDF tests: sampling against deterministic quadrature of eval and pdf,
 * pdf/weight consistency, reciprocity, energy, Fresnel (dielectric and
 * conductor, the latter against complex arithmetic), delta lobes, the
 * two-sided adapter and the named IOR tables. */
#include <complex.h>
#include <string.h>

#include "bsdf_quadrature.h"
#include "core/rng.h"
#include "core/sampling.h"
#include "test.h"
#include "transport/scene.h"

static texture constant(vec3 v)
{
    texture t;
    memset(&t, 0, sizeof t);
    t.kind = TEXTURE_CONSTANT;
    t.channels = 3;
    t.value = v;
    return t;
}

static const texture *tex_one(void) { return tex_const(3, v3s(1.f)); }

static bsdf diffuse_bsdf(const texture *reflectance)
{
    bsdf b;
    memset(&b, 0, sizeof b);
    b.type = BSDF_DIFFUSE;
    b.flags = BSDF_FLAG_SMOOTH;
    b.diffuse.reflectance = reflectance;
    return b;
}

static bsdf conductor_bsdf(vec3 eta, vec3 k)
{
    bsdf b;
    memset(&b, 0, sizeof b);
    b.type = BSDF_CONDUCTOR;
    b.flags = BSDF_FLAG_DIRAC;
    b.conductor.specular_reflectance = tex_one();
    b.conductor.eta = tex_const(3, eta);
    b.conductor.k = tex_const(3, k);
    return b;
}

static bsdf twosided_bsdf(const bsdf *inner)
{
    bsdf b;
    memset(&b, 0, sizeof b);
    b.type = BSDF_TWOSIDED;
    b.flags = inner->flags;
    b.twosided.front = b.twosided.back = inner;
    return b;
}

static bsdf rough_bsdf(microfacet_kind kind, float au, float av, int visible)
{
    /* Mitsuba's "none" (eta 0, k 1): F = 1, so the albedo is pure D and G. */
    bsdf b = conductor_bsdf(v3s(0.f), v3s(1.f));
    b.type = BSDF_ROUGHCONDUCTOR;
    b.flags = BSDF_FLAG_SMOOTH;
    b.conductor.rough.distribution = kind;
    b.conductor.rough.alpha_u = tex_const(1, v3s(au));
    b.conductor.rough.alpha_v = au == av ? b.conductor.rough.alpha_u : tex_const(1, v3s(av));
    b.conductor.rough.sample_visible = visible;
    return b;
}

static const float test_cos[3] = {0.98f, 0.6f, 0.2f};
static const float test_phi[3] = {0.3f, 1.1f, 2.5f};

TEST(bsdf_diffuse_sampling)
{
    texture refl = constant(v3(0.2f, 0.5f, 0.8f));
    bsdf b = diffuse_bsdf(&refl);
    for (int i = 0; i < 3; i++) {
        vec3 wi = dir_from(test_cos[i], test_phi[i]);
        check_sampling("diffuse", &b, wi, v3(0.f, 0.f, 1.f), 256, 128, 20000, 11 + i);
        quad_result q = quadrature(&b, wi, v3(0.f, 0.f, 1.f), 256, 128);
        CHECK_NEAR(q.albedo[0], 0.2, 1e-3);
        CHECK_NEAR(q.albedo[2], 0.8, 3e-3);
        CHECK_NEAR(q.pdf, 1.0, 3e-3);
    }
    CHECK(bsdf_is_smooth(&b));
}

/* Rough conductors at alpha 0.05, 0.3, 0.8 and anisotropic 0.1 / 0.5, with
 * visible-normal and full-distribution sampling; F = 1 so the albedo also
 * checks energy: <= 1 everywhere and > 0.95 at alpha 0.05. */
static void check_roughconductor(microfacet_kind kind, const char *name)
{
    static const float alphas[4][2] = {{0.05f, 0.05f}, {0.3f, 0.3f}, {0.8f, 0.8f}, {0.1f, 0.5f}};
    for (int a = 0; a < 4; a++)
        for (int i = 0; i < 3; i++) {
            vec3 wi = dir_from(test_cos[i], test_phi[i]);
            vec3 centre = v3(-wi.x, -wi.y, wi.z);
            for (int visible = 1; visible >= 0; visible--) {
                bsdf b = rough_bsdf(kind, alphas[a][0], alphas[a][1], visible);
                char what[96];
                snprintf(what, sizeof what, "%s alpha %.2f/%.2f %s", name, alphas[a][0], alphas[a][1],
                         visible ? "visible" : "all normals");
                int n = visible ? 40000 : 60000;
                double albedo = check_sampling(what, &b, wi, centre, 384, 192, n, 100 * a + 10 * i + visible).albedo[0];
                CHECK_MSG(albedo <= 1.0 + 3e-3, "%s wi.z=%.2f: albedo %.5f > 1", what, wi.z, albedo);
                if (a == 0)
                    CHECK_MSG(albedo > 0.95, "%s wi.z=%.2f: albedo %.5f <= 0.95", what, wi.z, albedo);
            }
        }
}

TEST(bsdf_roughconductor_beckmann_sampling) { check_roughconductor(MICROFACET_BECKMANN, "beckmann"); }
TEST(bsdf_roughconductor_ggx_sampling) { check_roughconductor(MICROFACET_GGX, "ggx"); }

/* With visible normals the weight is F G1(wo) <= 1 for F = 1: no sample may
 * gain energy. */
TEST(bsdf_roughconductor_visible_weights_bounded)
{
    surface_hit hit = test_hit();
    rng r = rng_seed(5, 5);
    for (int kind = 0; kind < 2; kind++) {
        bsdf b = rough_bsdf(kind ? MICROFACET_GGX : MICROFACET_BECKMANN, 0.4f, 0.15f, 1);
        for (int i = 0; i < 20000; i++) {
            vec3 wi = dir_from(fmaxf(rng_next(&r), 1e-3f), 2.f * PI_F * rng_next(&r));
            bsdf_sample s;
            if (!bsdf_sample_dir(&b, &hit, wi, 0.5f, (vec2){rng_next(&r), rng_next(&r)}, &s))
                continue;
            CHECK(s.weight.x <= 1.f + 1e-5f && s.weight.x >= 0.f);
            CHECK(s.wo.z > 0.f && fabsf(vlen(s.wo) - 1.f) < 1e-4f);
            CHECK(!s.delta && s.eta == 1.f);
        }
    }
}

TEST(bsdf_reciprocity)
{
    surface_hit hit = test_hit();
    texture refl = constant(v3(0.3f, 0.6f, 0.9f));
    bsdf list[5] = {diffuse_bsdf(&refl), rough_bsdf(MICROFACET_BECKMANN, 0.3f, 0.3f, 1),
                    rough_bsdf(MICROFACET_GGX, 0.1f, 0.5f, 1), rough_bsdf(MICROFACET_BECKMANN, 0.5f, 0.1f, 0),
                    rough_bsdf(MICROFACET_GGX, 0.8f, 0.8f, 0)};
    vec3 eta, k;
    bsdf_lookup_conductor("Cu", &eta, &k);
    list[2].conductor.eta = tex_const(3, eta);
    list[2].conductor.k = tex_const(3, k);
    rng r = rng_seed(3, 1);
    for (int k = 0; k < 5; k++)
        for (int i = 0; i < 2000; i++) {
            vec3 wi = dir_from(fmaxf(rng_next(&r), 0.02f), 2.f * PI_F * rng_next(&r));
            vec3 wo = dir_from(fmaxf(rng_next(&r), 0.02f), 2.f * PI_F * rng_next(&r));
            vec3 a = vscale(bsdf_eval(&list[k], &hit, wi, wo), wi.z);
            vec3 b = vscale(bsdf_eval(&list[k], &hit, wo, wi), wo.z);
            for (int c = 0; c < 3; c++) {
                double x = vcomp(a, c), y = vcomp(b, c);
                CHECK_MSG(fabs(x - y) <= 1e-4 * fmax(fabs(x), fabs(y)) + 1e-9,
                          "bsdf %d: f(wi,wo) cos_i cos_o = %.7g but swapped %.7g", k, x, y);
            }
        }
}

/* One-sided BSDFs are black from the back unless wrapped in `twosided`,
 * which mirrors the query (and the sampled direction) through the surface. */
TEST(bsdf_one_sided_and_twosided)
{
    surface_hit hit = test_hit();
    texture refl = constant(v3(0.5f, 0.5f, 0.5f));
    bsdf d = diffuse_bsdf(&refl);
    bsdf rc = rough_bsdf(MICROFACET_GGX, 0.3f, 0.3f, 1);
    bsdf sc = conductor_bsdf(v3s(0.f), v3s(1.f));
    bsdf *list[3] = {&d, &rc, &sc};
    vec3 wi = dir_from(0.7f, 0.4f), wo = dir_from(0.5f, 2.9f);
    vec3 wi_back = v3(wi.x, wi.y, -wi.z), wo_back = v3(wo.x, wo.y, -wo.z);
    for (int k = 0; k < 3; k++) {
        bsdf *one = list[k];
        bsdf_sample s;
        CHECK(visblack(bsdf_eval(one, &hit, wi_back, wo_back)));
        CHECK(bsdf_pdf(one, &hit, wi_back, wo_back) == 0.f);
        CHECK(!bsdf_sample_dir(one, &hit, wi_back, 0.3f, (vec2){0.4f, 0.6f}, &s));
        CHECK(visblack(bsdf_eval(one, &hit, wi, wo_back))); /* transmission is never reflected */
        bsdf two = twosided_bsdf(one);
        bsdf *b = &two;
        vec3 front = bsdf_eval(b, &hit, wi, wo), back = bsdf_eval(b, &hit, wi_back, wo_back);
        CHECK_NEAR(front.x, back.x, 1e-7);
        CHECK_NEAR(bsdf_pdf(b, &hit, wi, wo), bsdf_pdf(b, &hit, wi_back, wo_back), 1e-6);
        bsdf_sample sf;
        CHECK(bsdf_sample_dir(b, &hit, wi, 0.3f, (vec2){0.4f, 0.6f}, &sf));
        CHECK(bsdf_sample_dir(b, &hit, wi_back, 0.3f, (vec2){0.4f, 0.6f}, &s));
        CHECK(s.wo.z < 0.f);
        CHECK_NEAR(s.wo.z, -sf.wo.z, 1e-7);
        CHECK_NEAR(s.wo.x, sf.wo.x, 1e-7);
        CHECK_NEAR(s.weight.x, sf.weight.x, 1e-7);
    }
}

TEST(bsdf_null_passes_through)
{
    surface_hit hit = test_hit();
    bsdf b;
    memset(&b, 0, sizeof b);
    b.type = BSDF_NULL;
    b.flags = BSDF_FLAG_DIRAC | BSDF_FLAG_TRANSMISSION;
    vec3 wis[2] = {dir_from(0.3f, 1.f), v3(0.1f, -0.2f, -0.9746794f)};
    for (int i = 0; i < 2; i++) {
        bsdf_sample s;
        CHECK(bsdf_sample_dir(&b, &hit, wis[i], 0.7f, (vec2){0.1f, 0.9f}, &s));
        CHECK(s.wo.x == -wis[i].x && s.wo.y == -wis[i].y && s.wo.z == -wis[i].z);
        CHECK(s.weight.x == 1.f && s.weight.y == 1.f && s.weight.z == 1.f);
        CHECK(s.delta == BSDF_SAMPLE_NULL && s.pdf == 1.f && s.eta == 1.f);
        CHECK(visblack(bsdf_eval(&b, &hit, wis[i], s.wo)) && bsdf_pdf(&b, &hit, wis[i], s.wo) == 0.f);
    }
    CHECK(!bsdf_is_smooth(&b));
}

TEST(bsdf_dielectric_fresnel_and_weights)
{
    surface_hit hit = test_hit();
    texture trans = constant(v3(0.9f, 0.8f, 0.7f));
    texture refl = constant(v3(1.f, 0.95f, 0.9f));
    bsdf b;
    memset(&b, 0, sizeof b);
    b.type = BSDF_DIELECTRIC;
    b.flags = BSDF_FLAG_DIRAC | BSDF_FLAG_TRANSMISSION;
    b.dielectric.eta = 1.5f;
    b.dielectric.specular_reflectance = &refl;
    b.dielectric.specular_transmittance = &trans;
    CHECK(!bsdf_is_smooth(&b));
    const float cosines[4] = {1.f, 0.8f, 0.4f, 0.1f};
    rng r = rng_seed(9, 9);
    for (int side = 0; side < 2; side++)
        for (int i = 0; i < 4; i++) {
            float c = side ? -cosines[i] : cosines[i];
            if (side && sqrtf(1.f - c * c) * 1.5f >= 1.f)
                continue; /* TIR, tested below */
            vec3 wi = dir_from(fabsf(c), 0.7f);
            wi.z = c;
            double F = side ? fresnel_reference(fabs(c), 1.5, 1.0) : fresnel_reference(c, 1.0, 1.5);
            int n = 100000, reflected = 0;
            for (int k = 0; k < n; k++) {
                bsdf_sample s;
                CHECK(bsdf_sample_dir(&b, &hit, wi, rng_next(&r), (vec2){0.5f, 0.5f}, &s));
                CHECK(s.delta == 1);
                /* weight = value / pdf, the pdf being the lobe's probability. */
                vec3 value = bsdf_sample_value(&b, &hit, wi, &s);
                CHECK_NEAR(value.x, s.weight.x * s.pdf, 1e-6);
                CHECK_NEAR(s.pdf, s.wo.z * wi.z > 0.f ? F : 1.0 - F, 1e-5);
                if (s.wo.z * wi.z > 0.f) {
                    reflected++;
                    CHECK(s.wo.x == -wi.x && s.wo.y == -wi.y && s.wo.z == wi.z);
                    CHECK(s.weight.y == 0.95f && s.eta == 1.f);
                } else if (k % 97 == 0) {
                    /* Snell: n_i sin_i = n_t sin_t; radiance scales by (n_i / n_t)^2. */
                    float eta_t_over_i = side ? 1.f / 1.5f : 1.5f;
                    float sin_i = sqrtf(wi.x * wi.x + wi.y * wi.y), sin_t = sqrtf(s.wo.x * s.wo.x + s.wo.y * s.wo.y);
                    CHECK_NEAR(sin_t * eta_t_over_i, sin_i, 1e-6);
                    CHECK_NEAR(vlen(s.wo), 1.0, 1e-6);
                    CHECK_NEAR(s.weight.x, 0.9 / (eta_t_over_i * eta_t_over_i), 1e-6);
                    CHECK_NEAR(s.eta, eta_t_over_i, 1e-7);
                }
            }
            double frac = (double)reflected / n, tol = 5.0 * sqrt(F * (1.0 - F) / n) + 1e-6;
            CHECK_MSG(fabs(frac - F) <= tol, "cos_i %.2f: reflected fraction %.5f, Fresnel %.5f (F + T = 1)", c, frac,
                      F);
        }
    /* Normal incidence from outside: F = ((eta - 1) / (eta + 1))^2 = 0.04. */
    CHECK_NEAR(fresnel_reference(1.0, 1.0, 1.5), 0.04, 1e-12);
    /* Refraction into glass straight on: wo = -wi, weight T / eta^2. */
    bsdf_sample s;
    CHECK(bsdf_sample_dir(&b, &hit, v3(0.f, 0.f, 1.f), 0.5f, (vec2){0.f, 0.f}, &s));
    CHECK(s.wo.z == -1.f);
    CHECK_NEAR(s.weight.x, 0.9f / 2.25f, 1e-7);
    CHECK_NEAR(s.weight.z, 0.7f / 2.25f, 1e-7);
    CHECK_NEAR(s.eta, 1.5, 1e-7);
    CHECK(bsdf_sample_dir(&b, &hit, v3(0.f, 0.f, 1.f), 0.02f, (vec2){0.f, 0.f}, &s));
    CHECK(s.wo.z == 1.f && s.weight.x == 1.f); /* u1 < F = 0.04 picks reflection */
    /* Grazing from inside: total internal reflection whatever u1. */
    vec3 wi = dir_from(0.3f, 2.f);
    wi.z = -wi.z;
    for (int k = 0; k < 10; k++) {
        CHECK(bsdf_sample_dir(&b, &hit, wi, (k + 0.5f) / 10.f, (vec2){0.5f, 0.5f}, &s));
        CHECK(s.wo.z == wi.z && s.wo.x == -wi.x);
        CHECK(s.weight.x == 1.f && s.eta == 1.f);
    }
    CHECK(visblack(bsdf_eval(&b, &hit, wi, v3(-wi.x, -wi.y, wi.z))));
    CHECK(bsdf_pdf(&b, &hit, wi, v3(-wi.x, -wi.y, wi.z)) == 0.f);
}

/* Conductor Fresnel against complex arithmetic: r_s = (cos - w) / (cos + w),
 * r_p = (n^2 cos - w) / (n^2 cos + w), w = sqrt(n^2 - sin^2), n = eta + i k. */
static double fresnel_conductor_reference(double cos_i, double eta, double k)
{
    double complex n = eta + k * I, n2 = n * n;
    double complex w = csqrt(n2 - (1.0 - cos_i * cos_i));
    double complex rs = (cos_i - w) / (cos_i + w), rp = (n2 * cos_i - w) / (n2 * cos_i + w);
    return 0.5 * (creal(rs * conj(rs)) + creal(rp * conj(rp)));
}

TEST(bsdf_conductor_fresnel)
{
    surface_hit hit = test_hit();
    vec3 eta, k;
    CHECK(bsdf_lookup_conductor("Au", &eta, &k));
    bsdf b = conductor_bsdf(eta, k);
    CHECK(!bsdf_is_smooth(&b));
    bsdf_sample s;
    CHECK(bsdf_sample_dir(&b, &hit, v3(0.f, 0.f, 1.f), 0.5f, (vec2){0.5f, 0.5f}, &s));
    for (int c = 0; c < 3; c++) {
        double e = vcomp(eta, c), kc = vcomp(k, c);
        double f0 = ((e - 1) * (e - 1) + kc * kc) / ((e + 1) * (e + 1) + kc * kc);
        CHECK_NEAR(vcomp(s.weight, c), f0, 1e-5);
    }
    const char *metals[4] = {"Au", "Cu", "Al", "Cr"};
    for (int m = 0; m < 4; m++) {
        CHECK(bsdf_lookup_conductor(metals[m], &eta, &k));
        b = conductor_bsdf(eta, k);
        for (int i = 0; i <= 20; i++) {
            float cos_i = i == 0 ? 0.01f : i / 20.f;
            vec3 wi = dir_from(cos_i, 0.9f);
            CHECK(bsdf_sample_dir(&b, &hit, wi, 0.5f, (vec2){0.5f, 0.5f}, &s));
            CHECK(s.delta && s.pdf == 1.f && s.eta == 1.f);
            CHECK(s.wo.x == -wi.x && s.wo.y == -wi.y && s.wo.z == wi.z);
            for (int c = 0; c < 3; c++)
                CHECK_NEAR(vcomp(s.weight, c), fresnel_conductor_reference(wi.z, vcomp(eta, c), vcomp(k, c)),
                           2e-5);
            CHECK(visblack(bsdf_eval(&b, &hit, wi, s.wo)) && bsdf_pdf(&b, &hit, wi, s.wo) == 0.f);
        }
    }
    /* "none" (eta 0, k 1) is a perfect mirror at every angle. */
    CHECK(bsdf_lookup_conductor("none", &eta, &k));
    b = conductor_bsdf(eta, k);
    for (int i = 1; i <= 10; i++) {
        CHECK(bsdf_sample_dir(&b, &hit, dir_from(i / 10.f, 0.2f), 0.5f, (vec2){0.5f, 0.5f}, &s));
        CHECK_NEAR(s.weight.x, 1.0, 1e-6);
    }
    /* The rough conductor applies the same Fresnel at the half vector. */
    bsdf rc = rough_bsdf(MICROFACET_BECKMANN, 0.3f, 0.3f, 1), rau = rc;
    CHECK(bsdf_lookup_conductor("Au", &eta, &k));
    rau.conductor.eta = tex_const(3, eta);
    rau.conductor.k = tex_const(3, k);
    vec3 wi = dir_from(0.8f, 0.1f), wo = dir_from(0.3f, 2.5f);
    vec3 h = vnormalize(vadd(wi, wo));
    vec3 mirror = bsdf_eval(&rc, &hit, wi, wo), gold = bsdf_eval(&rau, &hit, wi, wo);
    CHECK(mirror.x > 0.f);
    for (int c = 0; c < 3; c++)
        CHECK_NEAR(vcomp(gold, c) / vcomp(mirror, c),
                   fresnel_conductor_reference(vdot(wi, h), vcomp(eta, c), vcomp(k, c)), 2e-5);
}

TEST(bsdf_named_tables)
{
    float ior = 0.f;
    CHECK(bsdf_lookup_ior("bk7", &ior) && ior == 1.5046f);
    CHECK(bsdf_lookup_ior("BK7", &ior) && ior == 1.5046f);
    CHECK(bsdf_lookup_ior("water", &ior) && ior == 1.3330f);
    CHECK(bsdf_lookup_ior("air", &ior) && ior == 1.000277f);
    CHECK(bsdf_lookup_ior("vacuum", &ior) && ior == 1.f);
    CHECK(bsdf_lookup_ior("diamond", &ior) && ior == 2.419f);
    CHECK(bsdf_lookup_ior("water ice", &ior) && ior == 1.31f);
    CHECK(bsdf_lookup_ior("carbon tetrachloride", &ior) && ior == 1.461f);
    CHECK(!bsdf_lookup_ior("unobtainium", &ior));
    CHECK(!bsdf_lookup_ior("", &ior));
    vec3 eta, k;
    CHECK(bsdf_lookup_conductor("none", &eta, &k) && eta.x == 0.f && k.y == 1.f);
    CHECK(bsdf_lookup_conductor("Au", &eta, &k));
    CHECK_NEAR(eta.x, 0.143, 1e-3);
    CHECK_NEAR(k.z, 1.603, 1e-3);
    CHECK(bsdf_lookup_conductor("Cu_palik", &eta, &k));
    CHECK(bsdf_lookup_conductor("Ni_palik", &eta, &k));
    CHECK(!bsdf_lookup_conductor("Ni", &eta, &k));       /* Mitsuba only has Ni_palik */
    CHECK(!bsdf_lookup_conductor("Au_palik", &eta, &k)); /* ... and no Au_palik */
    CHECK(!bsdf_lookup_conductor("au", &eta, &k));
    CHECK(!bsdf_lookup_conductor("Kryptonite", &eta, &k));
}

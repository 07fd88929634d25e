/* The plastic family (plastic, roughplastic, pplastic) and the rough and thin
 * dielectrics: sampling against quadrature and chi-square tests, energy
 * (white furnace) bounds, reciprocity, analytic references (Fresnel, the
 * diffuse Fresnel integrals, the smooth limits of the rough models, the
 * thin slab's geometric series), roughplastic's precomputed tables and their
 * alpha derivatives, the loader's defaults and errors, and thindielectric
 * under volpath (shadow rays pass, no bounce counted) against an analytic
 * render. Materials are loaded from XML, so Mitsuba's defaults are tested too. */
#include <math.h>
#include <stdio.h>
#include <string.h>

#include "bsdf_quadrature.h"
#include "core/rng.h"
#include "grad_util.h"
#include "pbdr.h"
#include "test.h"

/* The BSDF of a rectangle carrying bsdf_xml (the scene is the caller's to release). */
static pbdr_scene *load_material(pbdr_context *ctx, const char *bsdf_xml, const bsdf **out)
{
    char xml[4096];
    snprintf(xml, sizeof xml, "<scene version='3.0.0'><shape type='rectangle'>%s</shape></scene>", bsdf_xml);
    pbdr_scene *sc = grad_load_scene(ctx, xml);
    *out = sc->shapes[0].bsdf;
    return sc;
}

/* 2 * integral_0^1 F(mu) mu dmu for light going from IOR n1 towards n2: the
 * diffuse Fresnel reflectance, by the midpoint rule (independent of the
 * code under test). */
static double diffuse_fresnel(double n1, double n2)
{
    int n = 20000;
    double s = 0.0;
    for (int i = 0; i < n; i++) {
        double mu = (i + 0.5) / n;
        s += fresnel_reference(mu, n1, n2) * mu;
    }
    return 2.0 * s / n;
}

static const float test_cos[3] = {0.95f, 0.55f, 0.2f};
static const float test_phi[3] = {0.4f, 1.9f, 4.1f};

/* ---------------------------------------------------------------- plastic */

/* The diffuse lobe's albedo is R / (1 - Fdr_int [R]) (1 - F_i) (1 - Fdr_ext) /
 * eta^2 and the Dirac lobe's F_i S, with Mitsuba's fitted Fdr_int (within 1%
 * of the exact integral); with R = S = 1 they add up to 1 (the identity
 * 1 - Fdr_ext = eta^2 (1 - Fdr_int)). */
TEST(bsdf_plastic_sampling_and_energy)
{
    static const struct { const char *xml; double eta; vec3 R, S; int nonlinear; } cases[] = {
        {"<bsdf type='plastic'><rgb name='diffuse_reflectance' value='0.2, 0.5, 0.8'/></bsdf>", 1.49 / 1.000277,
         {0.2f, 0.5f, 0.8f}, {1.f, 1.f, 1.f}, 0},
        {"<bsdf type='plastic'><rgb name='diffuse_reflectance' value='0.9, 0.6, 0.3'/><float name='int_ior' "
         "value='1.9'/><boolean name='nonlinear' value='true'/><rgb name='specular_reflectance' "
         "value='0.8, 0.7, 0.6'/></bsdf>",
         1.9 / 1.000277, {0.9f, 0.6f, 0.3f}, {0.8f, 0.7f, 0.6f}, 1},
        {"<bsdf type='plastic'><rgb name='diffuse_reflectance' value='1'/><string name='ext_ior' "
         "value='vacuum'/><float name='int_ior' value='1.5'/></bsdf>",
         1.5, {1.f, 1.f, 1.f}, {1.f, 1.f, 1.f}, 0},
    };
    pbdr_context *ctx = test_context(1);
    for (size_t k = 0; k < sizeof cases / sizeof cases[0]; k++) {
        const bsdf *b;
        pbdr_scene *sc = load_material(ctx, cases[k].xml, &b);
        CHECK(b->type == BSDF_PLASTIC && bsdf_is_smooth(b) && (b->flags & BSDF_FLAG_DIRAC));
        double eta = cases[k].eta, fdr_int = diffuse_fresnel(eta, 1.0), fdr_ext = diffuse_fresnel(1.0, eta);
        for (int i = 0; i < 3; i++) {
            vec3 wi = dir_from(test_cos[i], test_phi[i]);
            char what[64];
            snprintf(what, sizeof what, "plastic case %zu", k);
            sampling_check c = check_sampling(what, b, wi, v3(0.f, 0.f, 1.f), 256, 128, 60000, 31 + 10 * k + i);
            double F_i = fresnel_reference(wi.z, 1.0, eta), total = 0.0;
            for (int ch = 0; ch < 3; ch++) {
                double R = vcomp(cases[k].R, ch), S = vcomp(cases[k].S, ch);
                double diffuse = R / (1.0 - fdr_int * (cases[k].nonlinear ? R : 1.0)) * (1.0 - F_i) * (1.0 - fdr_ext) /
                                 (eta * eta);
                CHECK_MSG(fabs(c.albedo[ch] - diffuse) <= 0.01 * diffuse, "%s wi.z=%.2f ch %d: diffuse albedo %.5f, "
                          "analytic %.5f", what, wi.z, ch, c.albedo[ch], diffuse);
                /* Dirac samples: weight F_i S / p with probability p. */
                double p = c.dirac_fraction, tol = 5.0 * F_i * S * sqrt((1.0 - p) / fmax(p, 1e-9) / 60000) + 1e-6;
                CHECK_MSG(fabs(c.dirac_albedo[ch] - F_i * S) <= tol, "%s wi.z=%.2f ch %d: Dirac albedo %.5f, F S %.5f",
                          what, wi.z, ch, c.dirac_albedo[ch], F_i * S);
                total = c.albedo[ch] + c.dirac_albedo[ch];
            }
            if (k == 2)
                CHECK_MSG(fabs(total - 1.0) <= 0.015, "white furnace: plastic albedo %.5f at wi.z=%.2f", total, wi.z);
            check_chi2(what, b, wi, 200000, 7 + i);
        }
        pbdr_scene_release(sc);
    }
    pbdr_context_release(ctx);
}

/* ----------------------------------------------------------- roughplastic */

/* Sampling against eval (the specular lobe by visible or all normals, the
 * diffuse lobe by the cosine), and energy: with R = S = 1 the albedo stays
 * at most 1 and close to it (single scattering on the coating loses little
 * at moderate roughness). */
TEST(bsdf_roughplastic_sampling_and_energy)
{
    static const char *dists[2] = {"beckmann", "ggx"};
    static const float alphas[3] = {0.08f, 0.3f, 0.7f};
    pbdr_context *ctx = test_context(0);
    for (int di = 0; di < 2; di++)
        for (int a = 0; a < 3; a++) {
            char xml[512], what[96];
            snprintf(xml, sizeof xml,
                     "<bsdf type='roughplastic'><string name='distribution' value='%s'/><float name='alpha' "
                     "value='%g'/><rgb name='diffuse_reflectance' value='1'/><boolean name='nonlinear' value='%s'/>"
                     "</bsdf>",
                     dists[di], alphas[a], a == 1 ? "true" : "false");
            bsdf *b;
            pbdr_scene *sc = load_material(ctx, xml, (const bsdf **)&b);
            for (int visible = 1; visible >= (test_sanitized() ? 1 : 0); visible--) {
                b->plastic.rough.sample_visible = visible; /* the tables do not depend on it */
                snprintf(what, sizeof what, "roughplastic %s alpha %.2f %s", dists[di], alphas[a],
                         visible ? "visible" : "all normals");
                for (int i = 0; i < 3; i++) {
                    vec3 wi = dir_from(test_cos[i], test_phi[i]);
                    double albedo = check_sampling(what, b, wi, v3(-wi.x, -wi.y, wi.z), 320, 160, 30000,
                                                   100 * di + 10 * a + i + 3 * visible).albedo[0];
                    CHECK_MSG(albedo <= 1.0 + 3e-3, "%s wi.z=%.2f: albedo %.5f > 1", what, wi.z, albedo);
                    /* Mitsuba's model darkens with roughness (the internal
                     * reflectance counts single scattering only); nearly
                     * smooth it keeps most of the energy */
                    if (a == 0)
                        CHECK_MSG(albedo >= 0.9, "%s wi.z=%.2f: albedo %.5f too low", what, wi.z, albedo);
                    if (i == 1)
                        check_chi2(what, b, wi, 150000, 17 + i + 5 * a + visible);
                }
            }
            pbdr_scene_release(sc);
        }
    pbdr_context_release(ctx);
}

/* The tables against analytic limits: at alpha = 1e-3 the interface is
 * smooth, t(mu) = 1 - F(mu) and r(mu) = F(mu) from inside (so R_i is
 * Mitsuba's mean over the table's cosines of 2 F_int(mu) mu); at any alpha
 * the internal reflectance lies in [0, 1] and t decreases towards grazing. */
TEST(bsdf_roughplastic_tables_smooth_limit)
{
    pbdr_context *ctx = test_context(0); /* the tables are built on every core */
    static const char *dists[2] = {"beckmann", "ggx"};
    for (int di = 0; di < 2; di++) {
        char xml[256];
        snprintf(xml, sizeof xml, "<bsdf type='roughplastic'><string name='distribution' value='%s'/>"
                 "<float name='alpha' value='0.001'/><float name='int_ior' value='1.5'/><string name='ext_ior' "
                 "value='vacuum'/></bsdf>", dists[di]);
        const bsdf *b;
        pbdr_scene *sc = load_material(ctx, xml, &b);
        double ri = 0.0, worst = 0.0;
        for (int k = 0; k < BSDF_ROUGHPLASTIC_TABLE; k++) {
            double mu = fmax(1e-6, k / (double)(BSDF_ROUGHPLASTIC_TABLE - 1));
            double t = 1.0 - fresnel_reference(mu, 1.0, 1.5);
            if (k > 0) /* at mu = 1e-6 the microfacet spread dominates */
                worst = fmax(worst, fabs(b->plastic.tables[0].transmittance[k] - t));
            ri += 2.0 * fresnel_reference(mu, 1.5, 1.0) * mu / BSDF_ROUGHPLASTIC_TABLE;
        }
        printf("    %s alpha 1e-3: max |t - (1 - F)| = %.2g, R_i %.5f (smooth %.5f, exact integral %.5f)\n",
               dists[di], worst, b->plastic.tables[0].internal_reflectance, ri, diffuse_fresnel(1.5, 1.0));
        CHECK_MSG(worst < 2e-3, "%s: transmittance table deviates from 1 - F by %.3g", dists[di], worst);
        CHECK_NEAR(b->plastic.tables[0].internal_reflectance, ri, 2e-3);
        pbdr_scene_release(sc);
    }
    /* A rough interface: t falls towards grazing, R_i grows with roughness. */
    const bsdf *smooth, *rough;
    pbdr_scene *s1 = load_material(ctx, "<bsdf type='roughplastic'><float name='alpha' value='0.05'/></bsdf>", &smooth);
    pbdr_scene *s2 = load_material(ctx, "<bsdf type='roughplastic'><float name='alpha' value='0.8'/></bsdf>", &rough);
    for (int k = 1; k < BSDF_ROUGHPLASTIC_TABLE; k++) {
        CHECK(rough->plastic.tables[0].transmittance[k] >= rough->plastic.tables[0].transmittance[k - 1] - 1e-4f);
        CHECK(rough->plastic.tables[0].transmittance[k] > 0.f && rough->plastic.tables[0].transmittance[k] < 1.f);
    }
    CHECK(rough->plastic.tables[0].internal_reflectance > 0.f && rough->plastic.tables[0].internal_reflectance < 1.f);
    CHECK(smooth->plastic.tables[0].internal_reflectance > 0.f && smooth->plastic.tables[0].internal_reflectance < 1.f);
    pbdr_scene_release(s1);
    pbdr_scene_release(s2);
    pbdr_context_release(ctx);
}

/* GGX with roughness a, written out independently of transport/microfacet.c:
 * D(m) = a^2 / (pi cos^4 (a^2 + tan^2)^2), G1(v) = 2 / (1 + sqrt(1 + a^2 tan^2 v)). */
static double ggx_D(double a, const double m[3])
{
    double c2 = m[2] * m[2], t2 = (1.0 - c2) / c2;
    return a * a / (M_PI * c2 * c2 * (a * a + t2) * (a * a + t2));
}

static double ggx_G1(double a, const double v[3], const double m[3])
{
    double vm = v[0] * m[0] + v[1] * m[1] + v[2] * m[2];
    if (vm * v[2] <= 0.0)
        return 0.0;
    double t2 = (1.0 - v[2] * v[2]) / (v[2] * v[2]);
    return 2.0 / (1.0 + sqrt(1.0 + a * a * t2));
}

/* The rough interface's single-scattering transmittance (refracted = 1,
 * relative IOR eta from wi's side) or reflectance (refracted = 0) seen from
 * wi = (sin, 0, mu): the integral over microfacet normals of the visible
 * normal density D(m) G1(wi, m) <wi, m> / mu times G1(wo, m) (1 - F) or
 * G1(wo, m) F, by the midpoint rule in (theta_m, phi_m) with tan(theta_m) =
 * a tan(pi u / 2) (GGX's tail reaches far). */
static double rough_interface_reference(double a, double mu, double eta, int refracted, int nu, int nphi)
{
    double wi[3] = {sqrt(1.0 - mu * mu), 0.0, mu}, sum = 0.0;
    for (int i = 0; i < nu; i++) {
        double u = (i + 0.5) / nu, tq = tan(0.5 * M_PI * u), theta = atan(a * tq);
        double dtheta = a * 0.5 * M_PI * (1.0 + tq * tq) / (1.0 + a * a * tq * tq) / nu;
        for (int j = 0; j < nphi; j++) {
            double phi = 2.0 * M_PI * (j + 0.5) / nphi;
            double m[3] = {sin(theta) * cos(phi), sin(theta) * sin(phi), cos(theta)};
            double c = wi[0] * m[0] + wi[2] * m[2];
            if (c <= 0.0)
                continue;
            double F = fresnel_reference(c, 1.0, eta), wo[3];
            if (refracted) {
                double s2 = (1.0 - c * c) / (eta * eta);
                if (s2 >= 1.0)
                    continue;
                double ct = sqrt(1.0 - s2);
                for (int k = 0; k < 3; k++) /* Walter et al. eq. 40 with eta_ti = 1 / eta */
                    wo[k] = (c / eta - ct) * m[k] - wi[k] / eta;
                if (wo[2] >= 0.0)
                    continue;
                F = 1.0 - F;
            } else {
                for (int k = 0; k < 3; k++)
                    wo[k] = 2.0 * c * m[k] - wi[k];
                if (wo[2] <= 0.0)
                    continue;
            }
            double visible = ggx_D(a, m) * ggx_G1(a, wi, m) * c / mu;
            sum += visible * ggx_G1(a, wo, m) * F * sin(theta) * dtheta * (2.0 * M_PI / nphi);
        }
    }
    return sum;
}

/* GGX alpha 0.3, eta 1.5: the tables against that independent integration. */
TEST(bsdf_roughplastic_tables_reference)
{
    pbdr_context *ctx = test_context(0); /* the tables are built on every core */
    const bsdf *b;
    pbdr_scene *sc = load_material(ctx, "<bsdf type='roughplastic'><string name='distribution' value='ggx'/>"
                                        "<float name='alpha' value='0.3'/><float name='int_ior' value='1.5'/>"
                                        "<string name='ext_ior' value='vacuum'/></bsdf>",
                                   &b);
    const bsdf_roughplastic_tables *t = &b->plastic.tables[0];
    static const int ks[4] = {5, 13, 35, 63};
    for (int i = 0; i < 4; i++) {
        double mu = ks[i] / 63.0, ref = rough_interface_reference(0.3, mu, 1.5, 1, 1200, 480);
        printf("    t(%.3f) = %.5f, reference %.5f\n", mu, t->transmittance[ks[i]], ref);
        CHECK_NEAR(t->transmittance[ks[i]], ref, 1e-3);
    }
    double ri = 0.0;
    for (int k = 0; k < BSDF_ROUGHPLASTIC_TABLE; k++) {
        double mu = fmax(1e-6, k / 63.0);
        ri += 2.0 * rough_interface_reference(0.3, mu, 1.0 / 1.5, 0, 300, 120) * mu / BSDF_ROUGHPLASTIC_TABLE;
    }
    printf("    R_i = %.5f, reference %.5f\n", t->internal_reflectance, ri);
    CHECK_NEAR(t->internal_reflectance, ri, 2e-3);
    pbdr_scene_release(sc);
    pbdr_context_release(ctx);
}

/* The tables' alpha derivatives (score-weighted quadrature) against central
 * differences of tables rebuilt at alpha +- h, after a parameter write (the
 * same path an optimiser's step takes: param_changed, then scene_prepare). */
TEST(bsdf_roughplastic_table_derivatives)
{
    static const char *dists[2] = {"beckmann", "ggx"};
    static const float alphas[2] = {0.15f, 0.5f};
    pbdr_context *ctx = test_context(0); /* the tables are built on every core */
    for (int di = 0; di < 2; di++)
        for (int a = 0; a < 2; a++) {
            if (test_sanitized() && di != a)
                continue; /* two of the four under the sanitizers */
            char xml[256];
            snprintf(xml, sizeof xml, "<bsdf type='roughplastic' id='m'><string name='distribution' value='%s'/>"
                     "<float name='alpha' value='%g'/></bsdf>", dists[di], alphas[a]);
            const bsdf *b;
            pbdr_scene *sc = load_material(ctx, xml, &b);
            param *p = grad_param(sc, "m.alpha.value");
            float dt[BSDF_ROUGHPLASTIC_TABLE], up[BSDF_ROUGHPLASTIC_TABLE];
            float dri = b->plastic.tables[0].dinternal_reflectance;
            memcpy(dt, b->plastic.tables[0].dtransmittance, sizeof dt);
            float a0 = p->data[0], h = 0.03f * a0, ri_up;
            p->data[0] = a0 + h;
            REQUIRE_OK(ctx, param_changed(ctx, p));
            REQUIRE_OK(ctx, scene_prepare(ctx, sc));
            memcpy(up, b->plastic.tables[0].transmittance, sizeof up);
            ri_up = b->plastic.tables[0].internal_reflectance;
            p->data[0] = a0 - h;
            REQUIRE_OK(ctx, param_changed(ctx, p));
            REQUIRE_OK(ctx, scene_prepare(ctx, sc));
            double worst = 0.0, scale = 0.0;
            for (int k = 1; k < BSDF_ROUGHPLASTIC_TABLE; k++)
                scale = fmax(scale, fabs(dt[k]));
            for (int k = 1; k < BSDF_ROUGHPLASTIC_TABLE; k++) {
                double fd = (up[k] - b->plastic.tables[0].transmittance[k]) / (2.0 * h);
                worst = fmax(worst, fabs(fd - dt[k]));
                CHECK_MSG(fabs(fd - dt[k]) <= 0.02 * fabs(fd) + 0.01 * scale,
                          "%s alpha %.2f: dt/dalpha at cos %.3f: %.5g, central differences %.5g", dists[di],
                          alphas[a], k / 63.0, dt[k], fd);
            }
            double fd_ri = (ri_up - b->plastic.tables[0].internal_reflectance) / (2.0 * h);
            printf("    %s alpha %.2f: max |dt - fd| %.3g (of max |dt| %.3g); dR_i %.5g, fd %.5g\n", dists[di],
                   alphas[a], worst, scale, dri, fd_ri);
            CHECK_MSG(fabs(fd_ri - dri) <= 0.02 * fabs(fd_ri) + 1e-3, "%s alpha %.2f: dR_i/dalpha %.5g, fd %.5g",
                      dists[di], alphas[a], dri, fd_ri);
            p->data[0] = a0;
            REQUIRE_OK(ctx, param_changed(ctx, p));
            REQUIRE_OK(ctx, scene_prepare(ctx, sc));
            CHECK(b->plastic.tables[0].dtransmittance[10] == dt[10]); /* rebuilt exactly as before */
            pbdr_scene_release(sc);
        }
    pbdr_context_release(ctx);
}

/* The diffuse lobe alone (S = 0) depends on alpha only through the tables:
 * bsdf_backward's d value / d alpha against central differences of the
 * value with the tables rebuilt at alpha +- 3% (smaller steps see the
 * quadrature's jitter, see above), linear and nonlinear. The transmittance
 * terms and the internal reflectance's pull in opposite directions at some
 * angles, so the tolerance is 1% of the difference plus 0.2% of the value
 * per unit alpha (Beckmann's tables differ from their differences by up to
 * 2e-3 at 128^2 nodes, GGX's by 2e-4). */
TEST(bsdf_roughplastic_alpha_derivative_through_tables)
{
    static const char *dists[2] = {"beckmann", "ggx"};
    pbdr_context *ctx = test_context(0); /* the tables are built on every core */
    surface_hit hit = test_hit();
    for (int di = 0; di < 2; di++) {
        int nonlinear = di; /* beckmann linear, ggx nonlinear */
        char xml[512];
        snprintf(xml, sizeof xml,
                 "<bsdf type='roughplastic' id='m'><string name='distribution' value='%s'/><float name='alpha' "
                 "value='0.25'/><rgb name='specular_reflectance' value='0'/><rgb name='diffuse_reflectance' "
                 "value='0.3, 0.6, 0.9'/><boolean name='nonlinear' value='%s'/></bsdf>",
                 dists[di], nonlinear ? "true" : "false");
        const bsdf *b;
        pbdr_scene *sc = load_material(ctx, xml, &b);
        param *p = grad_param(sc, "m.alpha.value");
        REQUIRE_OK(ctx, param_enable_grad(ctx, p));
        enum { PAIRS = 16 };
        vec3 wi[PAIRS], wo[PAIRS], adj = v3(0.7f, 1.f, 1.3f);
        double g[PAIRS], up[PAIRS], down[PAIRS];
        rng r = rng_seed(41, 2 * di + nonlinear);
        for (int k = 0; k < PAIRS; k++) {
            wi[k] = dir_from(0.05f + 0.95f * rng_next(&r), 2.f * PI_F * rng_next(&r));
            wo[k] = dir_from(0.05f + 0.95f * rng_next(&r), 2.f * PI_F * rng_next(&r));
            p->grad[0] = 0.f;
            uint64_t nonfinite = 0;
            bsdf_backward(b, &hit, wi[k], wo[k], 0, adj, &nonfinite);
            CHECK(nonfinite == 0);
            g[k] = p->grad[0];
        }
        float a0 = p->data[0], h = 0.03f * a0;
        for (int side = 0; side < 2; side++) {
            p->data[0] = side ? a0 - h : a0 + h;
            REQUIRE_OK(ctx, scene_prepare(ctx, sc));
            for (int k = 0; k < PAIRS; k++) {
                vec3 v = bsdf_eval(b, &hit, wi[k], wo[k]);
                (side ? down : up)[k] = vdot(adj, v);
            }
        }
        p->data[0] = a0;
        REQUIRE_OK(ctx, scene_prepare(ctx, sc));
        double worst = 0.0;
        for (int k = 0; k < PAIRS; k++) {
            double fd = (up[k] - down[k]) / (2.0 * h), value = vdot(adj, bsdf_eval(b, &hit, wi[k], wo[k]));
            double tol = 0.01 * fabs(fd) + 2e-3 * value;
            worst = fmax(worst, fabs(g[k] - fd) / tol);
            CHECK_MSG(fabs(g[k] - fd) <= tol, "%s%s: d value / d alpha %.6g, central differences %.6g (value %.4g) "
                      "at wi.z %.2f wo.z %.2f", dists[di], nonlinear ? " nonlinear" : "", g[k], fd, value, wi[k].z,
                      wo[k].z);
            CHECK(fd != 0.0 && value > 0.0);
        }
        printf("    %s%s: worst error %.2f of the tolerance\n", dists[di], nonlinear ? " nonlinear" : "", worst);
        pbdr_scene_release(sc);
    }
    pbdr_context_release(ctx);
}

/* --------------------------------------------------------------- pplastic */

/* With S = 0 the diffuse albedo is exactly R (1 - F_i) (1 - Fdr_ext) (no
 * internal bounces, no 1 / eta^2); with R = S = 1 it stays at most 1. */
TEST(bsdf_pplastic_sampling_and_energy)
{
    pbdr_context *ctx = test_context(1);
    const bsdf *diffuse_only, *full;
    pbdr_scene *s1 = load_material(ctx,
                                   "<bsdf type='pplastic'><rgb name='diffuse_reflectance' value='0.3, 0.6, 0.9'/>"
                                   "<rgb name='specular_reflectance' value='0'/>"
                                   "<float name='int_ior' value='1.7'/></bsdf>",
                                   &diffuse_only);
    pbdr_scene *s2 = load_material(ctx, "<bsdf type='pplastic'><rgb name='diffuse_reflectance' value='1'/>"
                                        "<string name='distribution' value='ggx'/><float name='alpha_u' value='0.1'/>"
                                        "<float name='alpha_v' value='0.4'/></bsdf>",
                                   &full);
    double eta = 1.7 / 1.000277, fdr_ext = diffuse_fresnel(1.0, eta);
    for (int i = 0; i < 3; i++) {
        vec3 wi = dir_from(test_cos[i], test_phi[i]);
        sampling_check c =
            check_sampling("pplastic S = 0", diffuse_only, wi, v3(0.f, 0.f, 1.f), 256, 128, 40000, 5 + i);
        double F_i = fresnel_reference(wi.z, 1.0, eta);
        static const double R[3] = {0.3, 0.6, 0.9};
        for (int ch = 0; ch < 3; ch++) {
            double expected = R[ch] * (1.0 - F_i) * (1.0 - fdr_ext);
            CHECK_MSG(fabs(c.albedo[ch] - expected) <= 1e-3 * R[ch], "pplastic ch %d: albedo %.5f, analytic %.5f", ch,
                      c.albedo[ch], expected);
        }
        double albedo = check_sampling("pplastic anisotropic", full, wi, v3(-wi.x, -wi.y, wi.z), 320, 160, 40000,
                                       50 + i).albedo[0];
        CHECK_MSG(albedo <= 1.0 + 3e-3, "pplastic wi.z=%.2f: albedo %.5f > 1", wi.z, albedo);
        check_chi2("pplastic anisotropic", full, wi, 150000, 70 + i);
    }
    pbdr_scene_release(s1);
    pbdr_scene_release(s2);
    pbdr_context_release(ctx);
}

/* -------------------------------------------------------- roughdielectric */

/* Sampling against eval from both sides (reflection and refraction lobes,
 * total internal reflection from inside), and energy: reflection plus
 * refraction, the latter undoing the radiance compression (n_t / n_i)^2,
 * stays at most 1; at alpha 0.01 they are F and 1 - F (the smooth limit).
 * Channel 0 carries both lobes, 1 only reflection, 2 only refraction. */
TEST(bsdf_roughdielectric_sampling_and_energy)
{
    static const struct { const char *dist; float au, av; int visible; } cases[] = {
        {"beckmann", 0.1f, 0.1f, 1}, {"ggx", 0.3f, 0.3f, 1}, {"beckmann", 0.6f, 0.6f, 0},
        {"ggx", 0.15f, 0.45f, 1},    {"ggx", 0.25f, 0.25f, 0}, {"beckmann", 0.01f, 0.01f, 1},
    };
    pbdr_context *ctx = test_context(1);
    for (size_t k = 0; k < sizeof cases / sizeof cases[0]; k++) {
        char xml[512], what[96];
        snprintf(xml, sizeof xml,
                 "<bsdf type='roughdielectric'><string name='distribution' value='%s'/><float name='alpha_u' "
                 "value='%g'/><float name='alpha_v' value='%g'/><boolean name='sample_visible' value='%s'/>"
                 "<rgb name='specular_reflectance' value='1, 1, 0'/><rgb name='specular_transmittance' "
                 "value='1, 0, 1'/><float name='int_ior' value='1.5'/><string name='ext_ior' value='vacuum'/></bsdf>",
                 cases[k].dist, cases[k].au, cases[k].av, cases[k].visible ? "true" : "false");
        snprintf(what, sizeof what, "roughdielectric %s %.2f/%.2f %s", cases[k].dist, cases[k].au, cases[k].av,
                 cases[k].visible ? "visible" : "all normals");
        const bsdf *b;
        pbdr_scene *sc = load_material(ctx, xml, &b);
        CHECK(bsdf_is_smooth(b) && (b->flags & BSDF_FLAG_TRANSMISSION) && !(b->flags & BSDF_FLAG_DIRAC));
        for (int side = 0; side < 2; side++)
            for (int i = 0; i < 3; i++) {
                vec3 wi = dir_from(test_cos[i], test_phi[i]);
                double n_i = side ? 1.5 : 1.0, n_t = side ? 1.0 : 1.5;
                if (side)
                    wi.z = -wi.z;
                double F = fresnel_reference(wi.z, n_i, n_t);
                vec3 mirror = v3(-wi.x, -wi.y, wi.z);
                float s = (float)(n_i / n_t);
                vec3 refr = F < 1.0 ? vnormalize(v3(-s * wi.x, -s * wi.y, (wi.z > 0 ? -1.f : 1.f) *
                                                    sqrtf(fmaxf(0.f, 1.f - s * s * (1.f - wi.z * wi.z)))))
                                    : mirror;
                int nt = cases[k].au < 0.05f ? 640 : 384;
                sampling_check c = check_sampling_two_lobes(what, b, wi, mirror, refr, nt, 192, 40000,
                                                            1000 + 20 * k + 3 * side + i);
                double A_R = c.albedo[1], A_T = c.albedo[2] * (n_t / n_i) * (n_t / n_i);
                CHECK_MSG(fabs(c.albedo[0] - c.albedo[1] - c.albedo[2]) <= 2e-3 * c.albedo[0] + 1e-4,
                          "%s: lobes do not add up", what);
                CHECK_MSG(A_R + A_T <= 1.0 + 3e-3, "%s wi.z=%.2f: reflected %.5f + refracted %.5f > 1", what, wi.z, A_R,
                          A_T);
                if (cases[k].au < 0.05f) {
                    CHECK_MSG(fabs(A_R - F) <= 0.01 * F + 2e-3, "%s wi.z=%.2f: reflected %.5f, Fresnel %.5f", what,
                              wi.z, A_R, F);
                    CHECK_MSG(fabs(A_T - (1.0 - F)) <= 0.01, "%s wi.z=%.2f: refracted %.5f, 1 - F %.5f", what, wi.z,
                              A_T, 1.0 - F);
                } else if (fabs(wi.z) > 0.5f && cases[k].au <= 0.3f && F < 1.0) {
                    /* single scattering loses a little, more from inside (the
                     * refracted lobe spreads towards grazing); beyond the
                     * critical angle far more (nothing bounded here) */
                    CHECK_MSG(A_R + A_T >= (side ? 0.8 : 0.93), "%s wi.z=%.2f: reflected %.5f + refracted %.5f lose "
                              "too much", what, wi.z, A_R, A_T);
                }
                if (cases[k].au >= 0.05f && i == 1)
                    check_chi2(what, b, wi, 150000, 300 + 20 * k + 3 * side + i);
            }
        pbdr_scene_release(sc);
    }
    pbdr_context_release(ctx);
}

/* Reflection is reciprocal, f(wi, wo) = f(wo, wi); refraction in radiance
 * units satisfies f(wi, wo) n_o^2 = f(wo, wi) n_i^2 (Veach 1997, 5.2), for
 * the rough dielectric; every plastic is reciprocal. */
TEST(bsdf_plastic_family_reciprocity)
{
    static const char *xmls[] = {
        "<bsdf type='plastic'><rgb name='diffuse_reflectance' value='0.3, 0.6, 0.9'/></bsdf>",
        "<bsdf type='plastic'><rgb name='diffuse_reflectance' value='0.3, 0.6, 0.9'/><boolean name='nonlinear' "
        "value='true'/></bsdf>",
        "<bsdf type='roughplastic'><string name='distribution' value='ggx'/><float name='alpha' value='0.3'/>"
        "<boolean name='nonlinear' value='true'/></bsdf>",
        "<bsdf type='roughplastic'><float name='alpha' value='0.12'/></bsdf>",
        "<bsdf type='pplastic'><float name='alpha_u' value='0.1'/><float name='alpha_v' value='0.5'/></bsdf>",
        "<bsdf type='roughdielectric'><string name='distribution' value='ggx'/><float name='alpha_u' value='0.2'/>"
        "<float name='alpha_v' value='0.4'/><float name='int_ior' value='1.33'/></bsdf>",
        "<bsdf type='roughdielectric'><float name='alpha' value='0.3'/><float name='int_ior' value='1.6'/>"
        "<boolean name='sample_visible' value='false'/></bsdf>",
    };
    pbdr_context *ctx = test_context(1);
    surface_hit hit = test_hit();
    for (size_t k = 0; k < sizeof xmls / sizeof xmls[0]; k++) {
        const bsdf *b;
        pbdr_scene *sc = load_material(ctx, xmls[k], &b);
        int transmissive = (b->flags & BSDF_FLAG_TRANSMISSION) != 0;
        float eta = transmissive ? b->rough_dielectric.eta : 1.f;
        rng r = rng_seed(13, k);
        int nonzero = 0;
        for (int i = 0; i < 3000; i++) {
            vec3 wi = dir_from(fmaxf(rng_next(&r), 0.02f), 2.f * PI_F * rng_next(&r));
            vec3 wo = dir_from(fmaxf(rng_next(&r), 0.02f), 2.f * PI_F * rng_next(&r));
            if (transmissive && (i & 1))
                wo.z = -wo.z; /* wi outside (IOR 1), wo inside (IOR eta) */
            double n_o2 = wo.z < 0.f ? (double)eta * eta : 1.0;
            vec3 a = vscale(bsdf_eval(b, &hit, wi, wo), 1.f / fabsf(wo.z));
            vec3 c = vscale(bsdf_eval(b, &hit, wo, wi), 1.f / fabsf(wi.z));
            /* refraction near the critical angle loses digits in float (cos_t) */
            double rel = wi.z * wo.z < 0.f ? 5e-3 : 2e-4;
            for (int ch = 0; ch < 3; ch++) {
                double x = vcomp(a, ch) * n_o2, y = vcomp(c, ch);
                nonzero += x > 0.0;
                CHECK_MSG(fabs(x - y) <= rel * fmax(fabs(x), fabs(y)) + 1e-7,
                          "case %zu: f(wi,wo) n_o^2 = %.7g but f(wo,wi) n_i^2 = %.7g", k, x, y);
            }
        }
        CHECK(nonzero > 3000);
        pbdr_scene_release(sc);
    }
    pbdr_context_release(ctx);
}

/* --------------------------------------------------------- thindielectric */

/* The slab reflects r = 2F / (1 + F) (F = 0.04 at normal incidence for eta
 * 1.5: r = 0.0769...) and passes 1 - r straight through, from either side;
 * samples choose the lobes with those probabilities and weigh the textures. */
TEST(bsdf_thindielectric_slab)
{
    pbdr_context *ctx = test_context(1);
    const bsdf *b;
    pbdr_scene *sc = load_material(ctx,
                                   "<bsdf type='thindielectric'><float name='int_ior' value='1.5'/><string "
                                   "name='ext_ior' value='vacuum'/><rgb name='specular_reflectance' value='0.9'/>"
                                   "<rgb name='specular_transmittance' value='0.8, 0.7, 0.6'/></bsdf>",
                                   &b);
    CHECK(!bsdf_is_smooth(b) && (b->flags & BSDF_FLAG_NULL) && (b->flags & BSDF_FLAG_TRANSMISSION));
    surface_hit hit = test_hit();
    const float cosines[4] = {1.f, 0.7f, 0.3f, 0.05f};
    rng r = rng_seed(21, 2);
    for (int side = 0; side < 2; side++)
        for (int i = 0; i < 4; i++) {
            vec3 wi = dir_from(cosines[i], 0.8f);
            if (side)
                wi.z = -wi.z;
            double F = fresnel_reference(wi.z, 1.0, 1.5), refl = 2.0 * F / (1.0 + F);
            if (i == 0)
                CHECK_NEAR(refl, 2.0 * 0.04 / 1.04, 1e-9);
            int n = 50000, reflected = 0;
            for (int k = 0; k < n; k++) {
                bsdf_sample s;
                CHECK(bsdf_sample_dir(b, &hit, wi, rng_next(&r), (vec2){0.5f, 0.5f}, &s));
                CHECK(s.delta && s.eta == 1.f);
                vec3 value = bsdf_sample_value(b, &hit, wi, &s);
                if (s.wo.z * wi.z > 0.f) {
                    reflected++;
                    CHECK(s.wo.x == -wi.x && s.wo.y == -wi.y && s.wo.z == wi.z && s.delta == BSDF_SAMPLE_DIRAC);
                    CHECK_NEAR(s.weight.x, 0.9, 1e-6);
                    CHECK_NEAR(value.x, 0.9 * refl, 1e-6);
                } else {
                    CHECK(s.wo.x == -wi.x && s.wo.y == -wi.y && s.wo.z == -wi.z && s.delta == BSDF_SAMPLE_NULL);
                    CHECK_NEAR(s.weight.z, 0.6, 1e-6);
                    CHECK_NEAR(value.y, 0.7 * (1.0 - refl), 1e-6);
                }
            }
            double frac = (double)reflected / n;
            CHECK_MSG(fabs(frac - refl) <= 5.0 * sqrt(refl * (1.0 - refl) / n) + 1e-6,
                      "cos %.2f: reflected fraction %.5f, 2F/(1+F) = %.5f", wi.z, frac, refl);
            vec3 pass = bsdf_null_transmission(b, &hit, wi);
            CHECK_NEAR(pass.x, 0.8 * (1.0 - refl), 1e-6);
            CHECK(visblack(bsdf_eval(b, &hit, wi, vneg(wi))) && bsdf_pdf(b, &hit, wi, vneg(wi)) == 0.f);
        }
    pbdr_scene_release(sc);
    pbdr_context_release(ctx);
}

/* Under volpath a thindielectric sheet between the camera and a diffuse
 * floor lit by a directional light is crossed twice without counting a
 * bounce (max_depth 2 still sees the floor's direct light) and lets the
 * shadow ray through: L = T (1 - r(1)) * rho / pi * E cos * T (1 - r(cos)).
 * Under path (Mitsuba's `path`: shadow rays are blocked, crossing is a
 * bounce) the floor is black. */
TEST(thindielectric_volpath_passes_light)
{
    const char *fmt =
        "<scene version='3.0.0'><integrator type='%s'><integer name='max_depth' value='2'/></integrator>"
        "<sensor type='perspective'><float name='fov' value='2'/>"
        "<transform name='to_world'><lookat origin='0,0,5' target='0,0,0' up='0,1,0'/></transform>"
        "<film type='hdrfilm'><integer name='width' value='4'/><integer name='height' value='4'/>"
        "<rfilter type='box'/></film></sensor>"
        "<shape type='rectangle'><transform name='to_world'><scale value='10'/></transform>"
        "<bsdf type='diffuse'><rgb name='reflectance' value='0.5'/></bsdf></shape>"
        "<shape type='rectangle'><transform name='to_world'><scale value='10'/><translate z='2'/></transform>"
        "<bsdf type='thindielectric'><float name='int_ior' value='1.5'/><string name='ext_ior' value='vacuum'/>"
        "<rgb name='specular_transmittance' value='0.8'/></bsdf></shape>"
        "<emitter type='directional'><vector name='direction' x='-0.6' y='0' z='-0.8'/>"
        "<rgb name='irradiance' value='3'/></emitter></scene>";
    pbdr_context *ctx = test_context(0);
    double F1 = fresnel_reference(1.0, 1.0, 1.5), F8 = fresnel_reference(0.8, 1.0, 1.5);
    double through_camera = 0.8 * (1.0 - 2.0 * F1 / (1.0 + F1)), through_light = 0.8 * (1.0 - 2.0 * F8 / (1.0 + F8));
    double expected = through_camera * 0.5 / M_PI * 3.0 * 0.8 * through_light;
    for (int volpath = 1; volpath >= 0; volpath--) {
        char xml[4096];
        snprintf(xml, sizeof xml, fmt, volpath ? "volpath" : "path");
        pbdr_image *img = test_render_xml(ctx, xml, test_tmpdir(), 1024, 3);
        size_t n = (size_t)pbdr_image_width(img) * pbdr_image_height(img) * pbdr_image_channels(img);
        const float *d = pbdr_image_data(img);
        double s = 0.0;
        for (size_t i = 0; i < n; i++)
            s += d[i];
        double mean = s / n;
        /* the only noise: the camera ray's choice between reflection (to
         * black) and passing, probability r = 0.077, 16 x 1024 samples */
        double rel = 5.0 * sqrt(0.077 / 0.923 / (16.0 * 1024.0));
        printf("    %s: mean %.6f, analytic %.6f\n", volpath ? "volpath" : "path", mean, volpath ? expected : 0.0);
        if (volpath)
            CHECK_MSG(fabs(mean - expected) <= rel * expected, "volpath: floor through the sheet %.6f, analytic %.6f",
                      mean, expected);
        else
            CHECK_MSG(mean == 0.0, "path: the sheet should block the light, got %.6g", mean);
        pbdr_image_release(img);
    }
    pbdr_context_release(ctx);
}

/* ----------------------------------------------------------------- loader */

static void expect_load_error(pbdr_context *ctx, const char *bsdf_xml, const char *message)
{
    char xml[4096];
    snprintf(xml, sizeof xml, "<scene version='3.0.0'><shape type='rectangle'>%s</shape></scene>", bsdf_xml);
    pbdr_scene *sc = NULL;
    pbdr_status st = pbdr_scene_load_string(ctx, xml, test_tmpdir(), NULL, &sc);
    CHECK_MSG(st != PBDR_OK, "loaded: %s", bsdf_xml);
    CHECK_MSG(strstr(pbdr_last_error(ctx), message) != NULL, "message '%s' lacks '%s'", pbdr_last_error(ctx),
              message);
    CHECK_MSG(strstr(pbdr_last_error(ctx), ":1: ") != NULL, "message '%s' names no line", pbdr_last_error(ctx));
    if (sc)
        pbdr_scene_release(sc);
}

/* Mitsuba's defaults (polypropylene / bk7 inside, air outside, diffuse 0.5,
 * beckmann 0.1 with visible normals), its parameter names, and clear errors
 * for what it refuses. */
TEST(bsdf_plastic_family_loader)
{
    pbdr_context *ctx = test_context(1);
    const bsdf *b;
    pbdr_scene *sc = load_material(ctx, "<bsdf type='plastic' id='p'/>", &b);
    CHECK_NEAR(b->plastic.eta, 1.49 / 1.000277, 1e-6);
    CHECK(b->plastic.diffuse_reflectance->value.y == 0.5f && b->plastic.specular_reflectance->value.z == 1.f);
    CHECK(!b->plastic.nonlinear);
    CHECK_NEAR(b->plastic.specular_sampling_weight, 1.0 / 1.5, 1e-6);
    CHECK(grad_param(sc, "p.diffuse_reflectance.value") && grad_param(sc, "p.specular_reflectance.value"));
    pbdr_scene_release(sc);
    sc = load_material(ctx, "<bsdf type='roughplastic' id='p'/>", &b);
    CHECK(b->plastic.rough.distribution == MICROFACET_BECKMANN && b->plastic.rough.sample_visible);
    CHECK(b->plastic.rough.alpha_u->value.x == 0.1f && b->plastic.rough.alpha_u == b->plastic.rough.alpha_v);
    CHECK(grad_param(sc, "p.alpha.value") != NULL);
    pbdr_scene_release(sc);
    sc = load_material(ctx, "<bsdf type='pplastic' id='p'><float name='eta' value='1.33'/></bsdf>", &b);
    param *eta = grad_param(sc, "p.eta.value");
    CHECK(eta->data[0] == 1.33f && param_enable_grad(ctx, eta) == PBDR_ERROR_UNSUPPORTED);
    pbdr_scene_release(sc);
    sc = load_material(ctx, "<bsdf type='roughdielectric' id='g'><float name='alpha_u' value='0.1'/>"
                            "<float name='alpha_v' value='0.2'/></bsdf>", &b);
    CHECK_NEAR(b->rough_dielectric.eta, 1.5046 / 1.000277, 1e-6);
    CHECK(grad_param(sc, "g.alpha_u.value") && grad_param(sc, "g.alpha_v.value"));
    CHECK(grad_param(sc, "g.specular_transmittance.value") != NULL);
    pbdr_scene_release(sc);
    sc = load_material(ctx, "<bsdf type='thindielectric'><string name='int_ior' value='air'/></bsdf>", &b);
    CHECK(b->rough_dielectric.eta == 1.f); /* index-matched: allowed, as Mitsuba (a pure pass-through) */
    pbdr_scene_release(sc);

    expect_load_error(ctx, "<bsdf type='roughplastic'><texture type='bitmap' name='alpha'><string name='filename' "
                           "value='a.exr'/></texture></bsdf>",
                      "'alpha' cannot be a texture");
    expect_load_error(ctx, "<bsdf type='roughplastic'><float name='alpha_u' value='0.1'/><float name='alpha_v' "
                           "value='0.2'/></bsdf>",
                      "roughplastic takes one isotropic 'alpha'");
    expect_load_error(ctx, "<bsdf type='roughplastic'><string name='int_ior' value='air'/></bsdf>",
                      "'int_ior' and 'ext_ior' must differ");
    expect_load_error(ctx, "<bsdf type='roughdielectric'><float name='int_ior' value='1.000277'/></bsdf>",
                      "'int_ior' and 'ext_ior' must differ");
    expect_load_error(ctx, "<bsdf type='pplastic'><float name='eta' value='1.5'/><float name='int_ior' value='1.5'/>"
                           "</bsdf>",
                      "give either 'eta' or 'int_ior'/'ext_ior', not both");
    expect_load_error(ctx, "<bsdf type='plastic'><float name='alpha' value='0.1'/></bsdf>", "alpha");
    expect_load_error(ctx, "<bsdf type='plastic'><string name='int_ior' value='unobtainium'/></bsdf>",
                      "unknown IOR material 'unobtainium'");
    expect_load_error(ctx, "<bsdf type='twosided'><bsdf type='thindielectric'/></bsdf>",
                      "only BSDFs without transmission can be nested");
    expect_load_error(ctx, "<bsdf type='roughdielectric'><string name='distribution' value='phong'/></bsdf>",
                      "distribution");
    pbdr_context_release(ctx);
}

/* Mitsuba's `hair` (transport/bsdf_hair.c): sampling against evaluation
 * (chi-square, densities, weights: tests/bsdf_check.c) over the whole
 * sphere for several roughnesses, tilts, pigmentations and incidences; the
 * white furnace (no absorption: every sample's weight is 1 and the
 * directional albedo is 1); pigments against the equal sigma_a; loader
 * errors and the parameters (written, refused or differentiated). The
 * absorption's derivatives are checked in tests/test_bsdf_grad.c. */
#include <math.h>
#include <stdio.h>
#include <string.h>

#include "bsdf_check.h"
#include "bsdf_quadrature.h"
#include "core/rng.h"
#include "pbdr.h"
#include "test.h"

/* Incident directions in the fibre frame (y along the fibre): near the
 * normal, grazing along the fibre, across the fibre's edge, from below. */
static const vec3 incidences[4] = {{0.1f, 0.2f, 0.97f}, {0.3f, -0.8f, 0.5f}, {-0.95f, 0.1f, 0.2f},
                                   {0.4f, 0.5f, -0.75f}};

static void check_hair(const char *what, const char *xml, int n, uint64_t seed)
{
    pbdr_context *ctx = test_context(1);
    pbdr_scene *sc = bsdf_check_load(ctx, xml);
    const bsdf *b = sc->shapes[0].bsdf;
    surface_hit hit = bsdf_check_hit(&sc->shapes[0], (vec2){0.3f, 0.6f});
    for (int i = 0; i < 4; i++) {
        vec3 wi = vnormalize(incidences[i]);
        char label[256];
        snprintf(label, sizeof label, "%s, wi %d", what, i);
        /* bins around the mirror direction across the fibre, where the R lobe lives */
        bsdf_check_result r = bsdf_check_sampling(label, b, &hit, wi, v3(-wi.x, -wi.y, -wi.z), n, seed + i);
        CHECK_MSG(r.smooth_fraction > 0.999, "%s: %.4f of the samples failed", label, 1 - r.smooth_fraction);
        for (int c = 0; c < 3; c++)
            CHECK_MSG(r.albedo[c] <= 1.0 + 5e-3, "%s: albedo[%d] = %.4f > 1", label, c, r.albedo[c]);
    }
    pbdr_scene_release(sc);
    pbdr_context_release(ctx);
}

TEST(bsdf_hair_sampling_matches_eval)
{
    int n = test_sanitized() ? 20000 : 60000;
    check_hair("hair defaults (brown)", "<bsdf type='hair'/>", n, 10);
    check_hair("hair blonde, smooth", "<bsdf type='hair'><float name='eumelanin' value='0.3'/>"
                                      "<float name='pheomelanin' value='0.2'/>"
                                      "<float name='longitudinal_roughness' value='0.12'/>"
                                      "<float name='azimuthal_roughness' value='0.2'/></bsdf>", n, 20);
    check_hair("hair sigma_a, rough, tilted", "<bsdf type='hair'><rgb name='sigma_a' value='0.2, 0.25, 0.7'/>"
                                              "<float name='scale' value='2'/>"
                                              "<float name='longitudinal_roughness' value='0.7'/>"
                                              "<float name='azimuthal_roughness' value='0.9'/>"
                                              "<float name='scale_tilt' value='6'/>"
                                              "<float name='int_ior' value='1.4'/></bsdf>", n, 30);
}

/* No absorption: the attenuations A_p sum to 1 and are grey, so sampling
 * picks the segment count with the share each carries and every sample's
 * weight is 1; the quadrature of the value over the sphere is 1 too (each
 * lobe is a density), up to the 10-term series of I0 in M_p that Mitsuba
 * (and pbrt) use, which runs up to 0.6% low just below the asymptotic
 * branch at 12. With pigments the albedo falls below 1, the more the darker
 * the hair. */
TEST(bsdf_hair_white_furnace)
{
    pbdr_context *ctx = test_context(1);
    static const char *const settings[3] = {
        "<bsdf type='hair'><rgb name='sigma_a' value='0'/></bsdf>",
        "<bsdf type='hair'><rgb name='sigma_a' value='0'/><float name='longitudinal_roughness' value='0.1'/>"
        "<float name='azimuthal_roughness' value='0.15'/><float name='scale_tilt' value='0'/></bsdf>",
        "<bsdf type='hair'><rgb name='sigma_a' value='0'/><float name='longitudinal_roughness' value='0.8'/>"
        "<float name='azimuthal_roughness' value='0.6'/><float name='int_ior' value='1.8'/></bsdf>",
    };
    for (int s = 0; s < 3; s++) {
        pbdr_scene *sc = bsdf_check_load(ctx, settings[s]);
        const bsdf *b = sc->shapes[0].bsdf;
        surface_hit hit = bsdf_check_hit(&sc->shapes[0], (vec2){0.5f, 0.5f});
        for (int i = 0; i < 4; i++) {
            vec3 wi = vnormalize(incidences[i]);
            char label[64];
            snprintf(label, sizeof label, "furnace %d, wi %d", s, i);
            quad_result q = quadrature(b, wi, v3(-wi.x, -wi.y, -wi.z), 384, 192);
            for (int c = 0; c < 3; c++)
                CHECK_MSG(fabs(q.albedo[c] - 1.0) < 0.01, "%s: albedo %.4f", label, q.albedo[c]);
            CHECK_MSG(fabs(q.pdf - 1.0) < 0.01, "%s: the pdf integrates to %.4f", label, q.pdf);
            rng g = rng_seed(7, (uint64_t)(10 * s + i));
            double worst = 0.0;
            for (int k = 0; k < 2000; k++) {
                bsdf_sample smp;
                if (!bsdf_sample_dir(b, &hit, wi, rng_next(&g), (vec2){rng_next(&g), rng_next(&g)}, &smp))
                    continue;
                worst = fmax(worst, fabs(smp.weight.x - 1.0) + fabs(smp.weight.z - 1.0));
            }
            CHECK_MSG(worst < 1e-3, "%s: a sample weight is off 1 by %.3g", label, worst);
        }
        pbdr_scene_release(sc);
    }
    /* absorbing: below 1, decreasing with the eumelanin concentration (every channel) */
    double prev[3] = {1.0, 1.0, 1.0};
    static const char *const darker[3] = {"0.1", "0.8", "3"};
    for (int s = 0; s < 3; s++) {
        char xml[256];
        snprintf(xml, sizeof xml, "<bsdf type='hair'><float name='eumelanin' value='%s'/>"
                                  "<float name='pheomelanin' value='0'/></bsdf>", darker[s]);
        pbdr_scene *sc = bsdf_check_load(ctx, xml);
        quad_result r = quadrature(sc->shapes[0].bsdf, vnormalize(incidences[0]), v3(0, 0, -1), 256, 128);
        for (int c = 0; c < 3; c++) {
            CHECK_MSG(r.albedo[c] < prev[c] - 1e-3, "eumelanin %s: albedo[%d] %.4f, lighter hair %.4f", darker[s],
                      c, r.albedo[c], prev[c]);
            prev[c] = r.albedo[c];
        }
        pbdr_scene_release(sc);
    }
    pbdr_context_release(ctx);
}

/* The pigments are d'Eon et al.'s absorption coefficients per unit of
 * concentration: the same hair with sigma_a = eu (0.419, 0.697, 1.37) + ph
 * (0.187, 0.4, 1.05) evaluates the same; the defaults are Mitsuba's
 * (eumelanin 1.3, pheomelanin 0.2, roughness 0.3 / 0.3, tilt 2, amber
 * in air). */
TEST(bsdf_hair_pigments_are_an_absorption)
{
    pbdr_context *ctx = test_context(1);
    pbdr_scene *a = bsdf_check_load(ctx, "<bsdf type='hair'/>");
    double eu = 1.3, ph = 0.2;
    char xml[512];
    snprintf(xml, sizeof xml, "<bsdf type='hair'><rgb name='sigma_a' value='%.9g, %.9g, %.9g'/>"
                              "<float name='longitudinal_roughness' value='0.3'/><float name='scale_tilt' value='2'/>"
                              "<float name='int_ior' value='1.55'/><float name='ext_ior' value='1.000277'/></bsdf>",
             eu * 0.419 + ph * 0.187, eu * 0.697 + ph * 0.4, eu * 1.37 + ph * 1.05);
    pbdr_scene *b = bsdf_check_load(ctx, xml);
    surface_hit ha = bsdf_check_hit(&a->shapes[0], (vec2){0.5f, 0.5f}), hb = bsdf_check_hit(&b->shapes[0], ha.uv);
    rng g = rng_seed(3, 3);
    for (int k = 0; k < 200; k++) {
        vec3 wi = bsdf_check_dir(2 * rng_next(&g) - 1, 2 * PI_F * rng_next(&g));
        vec3 wo = bsdf_check_dir(2 * rng_next(&g) - 1, 2 * PI_F * rng_next(&g));
        vec3 va = bsdf_eval(a->shapes[0].bsdf, &ha, wi, wo), vb = bsdf_eval(b->shapes[0].bsdf, &hb, wi, wo);
        CHECK_NEAR(va.x, vb.x, 1e-5 * (1 + va.x));
        CHECK_NEAR(va.z, vb.z, 1e-5 * (1 + va.z));
        CHECK_NEAR(bsdf_pdf(a->shapes[0].bsdf, &ha, wi, wo), bsdf_pdf(b->shapes[0].bsdf, &hb, wi, wo),
                   1e-5 * (1 + bsdf_pdf(a->shapes[0].bsdf, &ha, wi, wo)));
    }
    pbdr_scene_release(a);
    pbdr_scene_release(b);
    pbdr_context_release(ctx);
}

static void expect_load_error(pbdr_context *ctx, const char *bsdf_xml, const char *fragment)
{
    char xml[2048];
    snprintf(xml, sizeof xml, "<scene version='3.0.0'>\n<shape type='sphere'>\n%s</shape></scene>", bsdf_xml);
    pbdr_scene *sc = NULL;
    pbdr_status st = pbdr_scene_load_string(ctx, xml, test_tmpdir(), NULL, &sc);
    CHECK_MSG(st != PBDR_OK && strstr(pbdr_last_error(ctx), fragment), "%s: %s (wanted '%s')", bsdf_xml,
              st == PBDR_OK ? "loaded" : pbdr_last_error(ctx), fragment);
    if (sc)
        pbdr_scene_release(sc);
}

TEST(bsdf_hair_errors_and_parameters)
{
    pbdr_context *ctx = test_context(1);
    expect_load_error(ctx, "<bsdf type='hair'><float name='eumelanin' value='1'/><rgb name='sigma_a' value='1'/>"
                           "</bsdf>",
                      "<string>:3: bsdf 'hair': give either the pigments (eumelanin, pheomelanin) or the absorption "
                      "'sigma_a', not both (as in Mitsuba)");
    expect_load_error(ctx, "<bsdf type='hair'><float name='azimuthal_roughness' value='1.5'/></bsdf>",
                      "<string>:3: bsdf 'hair': 'azimuthal_roughness' must lie in [0, 1] (as in Mitsuba)");
    expect_load_error(ctx, "<bsdf type='hair'><float name='int_ior' value='1.3'/><float name='ext_ior' value='1.3'/>"
                           "</bsdf>",
                      "'int_ior' and 'ext_ior' must differ");
    expect_load_error(ctx, "<bsdf type='hair'><float name='eumelanin' value='-1'/></bsdf>", "must be non-negative");
    expect_load_error(ctx, "<bsdf type='hair'><texture type='checkerboard' name='eumelanin'/></bsdf>",
                      "eumelanin");
    expect_load_error(ctx, "<bsdf type='hair'><float name='roughness' value='0.2'/></bsdf>",
                      "bsdf 'hair' has no parameter 'roughness'");
    /* keys as Mitsuba's traverse; the absorption differentiable, the rest refused with the reason */
    pbdr_scene *sc = bsdf_check_load(ctx, "<bsdf type='hair' id='h'/>");
    pbdr_param *p = NULL;
    REQUIRE_OK(ctx, pbdr_scene_find_param(ctx, sc, "h.eumelanin", &p));
    REQUIRE_OK(ctx, pbdr_param_enable_grad(ctx, p));
    REQUIRE_OK(ctx, pbdr_scene_find_param(ctx, sc, "h.pheomelanin", &p));
    REQUIRE_OK(ctx, pbdr_param_enable_grad(ctx, p));
    static const char *const refused[4] = {"h.longitudinal_roughness", "h.azimuthal_roughness", "h.scale_tilt",
                                           "h.eta"};
    for (int i = 0; i < 4; i++) {
        REQUIRE_OK(ctx, pbdr_scene_find_param(ctx, sc, refused[i], &p));
        pbdr_status st = pbdr_param_enable_grad(ctx, p);
        CHECK_MSG(st == PBDR_ERROR_UNSUPPORTED && strstr(pbdr_last_error(ctx), "has no derivative: the derivative "
                                                         "of the hair model with respect to its roughness"),
                  "%s: %s", refused[i], pbdr_last_error(ctx));
    }
    /* a written roughness takes effect once the scene is prepared (the lobes' variances follow) */
    const bsdf *b = sc->shapes[0].bsdf;
    surface_hit hit = bsdf_check_hit(&sc->shapes[0], (vec2){0.5f, 0.5f});
    vec3 wi = vnormalize(v3(0.2f, 0.3f, 0.9f)), wo = vnormalize(v3(-0.2f, -0.3f, 0.9f));
    float before = bsdf_eval(b, &hit, wi, wo).x;
    REQUIRE_OK(ctx, pbdr_scene_find_param(ctx, sc, "h.longitudinal_roughness", &p));
    pbdr_param_data(p)[0] = 0.6f;
    REQUIRE_OK(ctx, pbdr_param_changed(ctx, p));
    REQUIRE_OK(ctx, scene_prepare(ctx, sc));
    float after = bsdf_eval(b, &hit, wi, wo).x;
    CHECK_MSG(fabsf(after - before) > 0.05f * before, "roughness 0.3 -> 0.6: %g -> %g", before, after);
    pbdr_scene_release(sc);
    /* with sigma_a: its value and scale are the parameters */
    sc = bsdf_check_load(ctx, "<bsdf type='hair' id='h'><rgb name='sigma_a' value='0.5'/></bsdf>");
    CHECK(pbdr_scene_find_param(ctx, sc, "h.eumelanin", &p) != PBDR_OK);
    REQUIRE_OK(ctx, pbdr_scene_find_param(ctx, sc, "h.sigma_a.value", &p));
    REQUIRE_OK(ctx, pbdr_param_enable_grad(ctx, p));
    REQUIRE_OK(ctx, pbdr_scene_find_param(ctx, sc, "h.scale", &p));
    REQUIRE_OK(ctx, pbdr_param_enable_grad(ctx, p));
    pbdr_scene_release(sc);
    pbdr_context_release(ctx);
}

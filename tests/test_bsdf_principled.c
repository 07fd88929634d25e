/* The principled BSDFs: Mitsuba's own reference values of eval and pdf
 * (src/bsdfs/tests/test_principled.py test05, test_principledthin.py
 * test03), sampling against evaluation on Mitsuba's chi-square
 * configurations and textured ones, the metallic limit against a GGX
 * conductor with Schlick's Fresnel of the base colour written out here, the
 * diffuse limit against Burley's diffuse, reciprocity of the reflection
 * lobes, the thin model's symmetry and energy bounds. */
#include <math.h>
#include <stdio.h>
#include <string.h>

#include "bsdf_check.h"
#include "core/image.h"
#include "core/rng.h"
#include "pbdr.h"
#include "test.h"

/* Mitsuba's values, for wi = (1, 0, 1) (not normalised, as in its test) and
 * wo = (sin theta, 0, cos theta), theta = i / 19 * pi / 2. */
static const double principled_pdf_ref[20] = {
    0.17007458209991455,  0.15398569405078888,  0.14061447978019714,  0.12924496829509735,  0.1193309798836708,
    0.1104581207036972,   0.10231398791074753,  0.09466464817523956,  0.08733665198087692,  0.08020336925983429,
    0.07317451387643814,  0.06618815660476685,  0.0592045858502388,   0.052201706916093826, 0.045171335339546204,
    0.03811638057231903,  0.031048627570271492, 0.02398696169257164,  0.016955917701125145, 0.009984553791582584};
static const double principled_eval_ref[20] = {
    0.06804995983839035,  0.06425636261701584,  0.060901228338479996, 0.057847555726766586, 0.05498623475432396,
    0.05223095044493675,  0.049513764679431915, 0.04678140580654144,  0.04399249702692032,  0.04111534729599953,
    0.03812596574425697,  0.03500543162226677,  0.031735487282276154, 0.02829158864915371,  0.024633212015032768,
    0.02069348469376564,  0.01637275144457817,  0.011544802226126194, 0.006091561634093523, 4.703659982886835e-18};
static const double thin_pdf_ref[20] = {
    0.18230389058589935, 0.17071931064128876, 0.1604636013507843,   0.15113641321659088,  0.1424213945865631,
    0.13407252728939056, 0.1259022206068039,  0.1177704930305481,   0.10957615822553635,  0.1012495756149292,
    0.09274674206972122, 0.0840444564819336,  0.07513649761676788,  0.06603056192398071,  0.05674567073583603,
    0.04731012135744095, 0.03775978833436966, 0.028136683627963066, 0.01848774217069149,  0.008863822557032108};
static const double thin_eval_ref[20] = {
    0.04944333806633949,  0.04872140288352966,  0.047846242785453796, 0.0468028225004673,  0.04557877406477928,
    0.04416417330503464,  0.042551249265670776, 0.04073421657085419,  0.03870923072099686, 0.036474503576755524,
    0.03403010591864586,  0.0313769206404686,   0.028513599187135696, 0.025431113317608833, 0.02210502326488495,
    0.01848825439810753,  0.014510626904666424, 0.01009628176689148,  0.005216196645051241, 3.899415020768372e-18};

static void check_reference(const char *what, const char *xml, const double *pdf_ref, const double *eval_ref)
{
    bsdf_check_loaded l = bsdf_check_load_one(xml);
    vec3 wi = v3(1.f, 0.f, 1.f);
    for (int i = 0; i < 20; i++) {
        /* In double, as Python computes it (cos(pi / 2) stays positive). */
        double theta = i / 19.0 * (M_PI / 2.0);
        vec3 wo = v3((float)sin(theta), 0.f, (float)cos(theta));
        double p = bsdf_pdf(l.b, &l.hit, wi, wo), e = bsdf_eval(l.b, &l.hit, wi, wo).x;
        /* dr.allclose's default tolerances: rtol 1e-5, atol 1e-8. */
        CHECK_MSG(fabs(p - pdf_ref[i]) <= 1e-5 * fabs(pdf_ref[i]) + 1e-8, "%s theta %d: pdf %.9g, Mitsuba %.9g", what,
                  i, p, pdf_ref[i]);
        CHECK_MSG(fabs(e - eval_ref[i]) <= 1e-5 * fabs(eval_ref[i]) + 1e-8, "%s theta %d: eval %.9g, Mitsuba %.9g",
                  what, i, e, eval_ref[i]);
    }
    bsdf_check_unload(&l);
}

TEST(bsdf_principled_matches_mitsuba_values)
{
    check_reference("principled",
                    "<bsdf type='principled'><float name='metallic' value='0.3'/><float name='spec_tint' value='0.6'/>"
                    "<float name='specular' value='0.4'/><float name='anisotropic' value='0.3'/>"
                    "<float name='clearcoat' value='0.3'/><float name='clearcoat_gloss' value='0.5'/>"
                    "<float name='sheen' value='0.9'/><float name='sheen_tint' value='0.9'/>"
                    "<float name='spec_trans' value='0.5'/><float name='flatness' value='0.5'/></bsdf>",
                    principled_pdf_ref, principled_eval_ref);
    check_reference("principledthin",
                    "<bsdf type='principledthin'><float name='eta' value='1.5'/><float name='anisotropic' value='0.5'/>"
                    "<float name='sheen' value='0.5'/><float name='sheen_tint' value='0.2'/>"
                    "<float name='spec_trans' value='0.5'/><float name='flatness' value='0.5'/>"
                    "<float name='diff_trans' value='0.6'/></bsdf>",
                    thin_pdf_ref, thin_eval_ref);
}

/* Sampling checks at wi and at two more incidences on the same side. */
static void check_sampling_of(const char *what, const char *xml, vec3 wi, int n)
{
    bsdf_check_loaded l = bsdf_check_load_one(xml);
    wi = vnormalize(wi);
    float side = wi.z > 0.f ? 1.f : -1.f;
    vec3 list[3] = {wi, bsdf_check_dir(0.9f, 2.1f), bsdf_check_dir(0.2f, 4.4f)};
    for (int i = 0; i < 3; i++) {
        vec3 w = list[i];
        w.z *= i ? side : 1.f;
        char label[160];
        snprintf(label, sizeof label, "%s (wi %d)", what, i);
        bsdf_check_result r = bsdf_check_sampling(label, l.b, &l.hit, w, v3(-w.x, -w.y, w.z), n, 300 + i);
        printf("    %s: albedo %.4f %.4f %.4f, mean weight %.4f, chi-square p %.3f\n", label, r.albedo[0],
               r.albedo[1], r.albedo[2], r.mean[0], r.chi2_p);
    }
    bsdf_check_unload(&l);
}

static double checker_texels(int x, int y, int c)
{
    return 0.1 + 0.8 * (double)(((x + y + c) % 3)) / 2.0;
}

TEST(bsdf_principled_sampling)
{
    /* Mitsuba's test_principled.py test01 to test04. */
    check_sampling_of("principled", "<bsdf type='principled'><float name='roughness' value='0.6'/>"
                                    "<float name='metallic' value='0.4'/><float name='anisotropic' value='0.4'/>"
                                    "<float name='clearcoat' value='0.8'/><float name='eta' value='1.33'/></bsdf>",
                      v3(1.f, 0.f, 1.f), 100000);
    check_sampling_of("principled spec_trans outside",
                      "<bsdf type='principled'><float name='roughness' value='0.6'/>"
                      "<float name='metallic' value='0.2'/><float name='anisotropic' value='0.4'/>"
                      "<float name='clearcoat' value='0.8'/><float name='spec_trans' value='0.7'/>"
                      "<float name='eta' value='1.3296'/></bsdf>",
                      v3(1.f, 0.f, 1.f), 100000);
    check_sampling_of("principled spec_trans inside",
                      "<bsdf type='principled'><float name='roughness' value='0.5'/>"
                      "<float name='anisotropic' value='0.4'/><float name='clearcoat' value='0.8'/>"
                      "<float name='spec_trans' value='0.7'/><float name='eta' value='1.5'/></bsdf>",
                      v3(1.f, 0.f, -1.f), 100000);
    check_sampling_of("principled eta < 1",
                      "<bsdf type='principled'><float name='roughness' value='0.8'/>"
                      "<float name='metallic' value='0.2'/><float name='clearcoat' value='1'/>"
                      "<float name='spec_trans' value='0.5'/><float name='eta' value='0.5'/></bsdf>",
                      v3(1.f, 0.f, 1.f), 100000);
    /* Every lobe at once, textured, and a glossy one. */
    pbdr_context *ctx = test_context(1);
    image img;
    REQUIRE_OK(ctx, image_alloc(ctx, &img, 4, 4, 3));
    for (int i = 0; i < 48; i++)
        img.data[i] = (float)checker_texels(i / 3 % 4, i / 12, i % 3);
    REQUIRE_OK(ctx, image_write(ctx, test_path("check.exr"), &img));
    image_free(&img);
    pbdr_context_release(ctx);
    check_sampling_of("principled textured",
                      "<bsdf type='principled'><texture type='bitmap' name='base_color'>"
                      "<string name='filename' value='check.exr'/></texture>"
                      "<texture type='bitmap' name='roughness'><string name='filename' value='check.exr'/></texture>"
                      "<float name='metallic' value='0.3'/><float name='spec_tint' value='0.5'/>"
                      "<float name='sheen' value='0.7'/><float name='sheen_tint' value='0.4'/>"
                      "<float name='clearcoat' value='0.5'/><float name='clearcoat_gloss' value='0.3'/>"
                      "<float name='flatness' value='0.6'/><float name='spec_trans' value='0.3'/></bsdf>",
                      v3(0.4f, 0.3f, 0.8f), 100000);
    check_sampling_of("principled glossy", "<bsdf type='principled'><float name='roughness' value='0.25'/>"
                                           "<float name='metallic' value='0.8'/></bsdf>",
                      v3(0.5f, -0.2f, 0.8f), 100000);
}

TEST(bsdf_principledthin_sampling)
{
    /* Mitsuba's test_principledthin.py test01 and test02. */
    check_sampling_of("thin front",
                      "<bsdf type='principledthin'><float name='roughness' value='0.6'/>"
                      "<float name='anisotropic' value='0.5'/><float name='spec_trans' value='0.4'/>"
                      "<float name='eta' value='1.3296'/><float name='diff_trans' value='0.6'/></bsdf>",
                      v3(1.f, 0.f, 1.f), 100000);
    check_sampling_of("thin back",
                      "<bsdf type='principledthin'><float name='roughness' value='0.6'/>"
                      "<float name='anisotropic' value='0.5'/><float name='spec_trans' value='0.6'/>"
                      "<float name='eta' value='1.3296'/><float name='diff_trans' value='0.9'/></bsdf>",
                      v3(1.f, 0.f, -1.f), 100000);
    check_sampling_of("thin all lobes",
                      "<bsdf type='principledthin'><rgb name='base_color' value='0.7, 0.2, 0.3'/>"
                      "<float name='roughness' value='0.3'/><float name='spec_trans' value='0.5'/>"
                      "<float name='sheen' value='0.6'/><float name='sheen_tint' value='0.5'/>"
                      "<float name='spec_tint' value='0.4'/><float name='flatness' value='0.3'/>"
                      "<float name='diff_trans' value='1.2'/><float name='eta' value='1.45'/></bsdf>",
                      v3(0.3f, 0.5f, 0.7f), 100000);
}

/* GGX with Smith masking and Schlick's Fresnel, written out independently. */
static double ggx_D(vec3 h, double a)
{
    double t = (h.x * h.x + h.y * h.y) / (a * a) + (double)h.z * h.z;
    return 1.0 / (M_PI * a * a * t * t);
}

static double ggx_G1(vec3 v, double a)
{
    double tan2 = (1.0 - (double)v.z * v.z) / ((double)v.z * v.z);
    return 2.0 / (1.0 + sqrt(1.0 + a * a * tan2));
}

/* metallic 1: a GGX conductor of alpha roughness^2 whose Fresnel term is
 * Schlick's of the base colour (Burley 2012). */
TEST(bsdf_principled_metallic_limit)
{
    bsdf_check_loaded l = bsdf_check_load_one("<bsdf type='principled'><rgb name='base_color' value='0.9, 0.6, 0.2'/>"
                    "<float name='roughness' value='0.45'/><float name='metallic' value='1'/>"
                    "<float name='sheen' value='0.8'/></bsdf>");
    double a = 0.45 * 0.45;
    const double c[3] = {0.9, 0.6, 0.2};
    rng r = rng_seed(21, 1);
    for (int k = 0; k < 2000; k++) {
        vec3 wi = bsdf_check_dir(0.05f + 0.95f * rng_next(&r), 6.28f * rng_next(&r));
        vec3 wo = bsdf_check_dir(0.05f + 0.95f * rng_next(&r), 6.28f * rng_next(&r));
        vec3 h = vnormalize(vadd(wi, wo));
        double w = pow(1.0 - vdot(wi, h), 5.0), K = ggx_D(h, a) * ggx_G1(wi, a) * ggx_G1(wo, a) / (4.0 * wi.z);
        vec3 e = bsdf_eval(l.b, &l.hit, wi, wo);
        for (int ch = 0; ch < 3; ch++) {
            double want = (c[ch] + (1.0 - c[ch]) * w) * K;
            CHECK_MSG(fabs(vcomp(e, ch) - want) <= 2e-5 * want + 1e-9, "channel %d: %.7g, GGX + Schlick %.7g", ch,
                      vcomp(e, ch), want);
        }
    }
    bsdf_check_unload(&l);
}

/* No specular (specular 0: eta 1, no dielectric reflection), roughness 0:
 * Burley's diffuse c / pi (1 - F_i / 2) (1 - F_o / 2) cos_o, F = (1 - cos)^5. */
TEST(bsdf_principled_diffuse_limit)
{
    bsdf_check_loaded l = bsdf_check_load_one("<bsdf type='principled'><rgb name='base_color' value='0.3, 0.5, 0.8'/>"
                    "<float name='roughness' value='0'/><float name='specular' value='0'/></bsdf>");
    rng r = rng_seed(22, 1);
    for (int k = 0; k < 2000; k++) {
        vec3 wi = bsdf_check_dir(0.02f + 0.98f * rng_next(&r), 6.28f * rng_next(&r));
        vec3 wo = bsdf_check_dir(0.02f + 0.98f * rng_next(&r), 6.28f * rng_next(&r));
        double fi = pow(1.0 - wi.z, 5.0), fo = pow(1.0 - wo.z, 5.0);
        double want = 0.5 / M_PI * (1.0 - 0.5 * fi) * (1.0 - 0.5 * fo) * wo.z;
        CHECK_NEAR(bsdf_eval(l.b, &l.hit, wi, wo).y, want, 1e-5 * want);
    }
    bsdf_check_unload(&l);
}

/* The reflection lobes are reciprocal: f(wi, wo) = f(wo, wi) (the
 * transmission ones are not: Mitsuba flags them NonSymmetric). The thin
 * model is symmetric under turning both directions over. */
TEST(bsdf_principled_reciprocity_and_symmetry)
{
    bsdf_check_loaded p = bsdf_check_load_one("<bsdf type='principled'><rgb name='base_color' value='0.6, 0.4, 0.2'/>"
                    "<float name='roughness' value='0.4'/><float name='metallic' value='0.3'/>"
                    "<float name='spec_tint' value='0.5'/><float name='anisotropic' value='0.6'/>"
                    "<float name='sheen' value='0.5'/><float name='sheen_tint' value='0.5'/>"
                    "<float name='clearcoat' value='0.7'/><float name='flatness' value='0.4'/></bsdf>");
    bsdf_check_loaded t = bsdf_check_load_one("<bsdf type='principledthin'><rgb name='base_color' value='0.6, 0.4, 0.2'/>"
                    "<float name='roughness' value='0.4'/><float name='spec_trans' value='0.4'/>"
                    "<float name='sheen' value='0.5'/><float name='diff_trans' value='0.8'/>"
                    "<float name='anisotropic' value='0.3'/></bsdf>");
    rng r = rng_seed(23, 1);
    for (int k = 0; k < 2000; k++) {
        vec3 wi = bsdf_check_dir(0.03f + 0.97f * rng_next(&r), 6.28f * rng_next(&r));
        vec3 wo = bsdf_check_dir(0.03f + 0.97f * rng_next(&r), 6.28f * rng_next(&r));
        const bsdf_check_loaded *list[2] = {&p, &t};
        for (int j = 0; j < 2; j++) {
            vec3 a = vscale(bsdf_eval(list[j]->b, &list[j]->hit, wi, wo), wi.z);
            vec3 b = vscale(bsdf_eval(list[j]->b, &list[j]->hit, wo, wi), wo.z);
            for (int c = 0; c < 3; c++)
                CHECK_MSG(fabs(vcomp(a, c) - vcomp(b, c)) <= 1e-4 * fmax(vcomp(a, c), vcomp(b, c)) + 1e-9,
                          "%s: f(wi, wo) cos_i cos_o = %.7g, swapped %.7g", j ? "thin" : "principled", vcomp(a, c),
                          vcomp(b, c));
        }
        vec3 wt = wo;
        wt.z = -wt.z;
        vec3 a = bsdf_eval(t.b, &t.hit, wi, wt), b = bsdf_eval(t.b, &t.hit, vneg(wi), vneg(wt));
        CHECK(fabsf(a.x - b.x) <= 1e-6f * a.x && fabsf(a.z - b.z) <= 1e-6f * a.z);
        CHECK_NEAR(bsdf_pdf(t.b, &t.hit, wi, wt), bsdf_pdf(t.b, &t.hit, vneg(wi), vneg(wt)),
                   1e-6 * bsdf_pdf(t.b, &t.hit, wi, wt));
    }
    bsdf_check_unload(&p), bsdf_check_unload(&t);
}

/* Energy: a white metal (F = 1) reflects at most what arrives, and nearly
 * all of it when smooth; a thin sheet with every lobe does not create
 * energy either. */
TEST(bsdf_principled_energy)
{
    bsdf_check_loaded m = bsdf_check_load_one("<bsdf type='principled'><rgb name='base_color' value='1'/><float name='roughness' value='0.2'/>"
                    "<float name='metallic' value='1'/></bsdf>");
    bsdf_check_loaded t = bsdf_check_load_one("<bsdf type='principledthin'><rgb name='base_color' value='1'/>"
                    "<float name='roughness' value='0.5'/>"
                    "<float name='spec_trans' value='0.5'/><float name='diff_trans' value='1'/></bsdf>");
    const float cosines[3] = {0.95f, 0.6f, 0.3f};
    for (int i = 0; i < 3; i++) {
        vec3 wi = bsdf_check_dir(cosines[i], 0.7f);
        vec3 c = v3(-wi.x, -wi.y, wi.z);
        bsdf_check_result a = bsdf_check_sampling("white metal", m.b, &m.hit, wi, c, 40000, 40 + i);
        bsdf_check_result b = bsdf_check_sampling("white thin", t.b, &t.hit, wi, c, 40000, 50 + i);
        printf("    cos_i %.2f: white metal albedo %.4f, white thin sheet %.4f\n", cosines[i], a.albedo[0],
               b.albedo[0]);
        CHECK_MSG(a.albedo[0] <= 1.0 + 3e-3 && a.albedo[0] > 0.95, "white metal albedo %.5f", a.albedo[0]);
        CHECK_MSG(b.albedo[0] <= 1.0 + 3e-3, "white thin albedo %.5f", b.albedo[0]);
    }
    bsdf_check_unload(&m), bsdf_check_unload(&t);
}

/* Mitsuba refuses eta together with specular, and neither is a texture. */
TEST(bsdf_principled_bad_input)
{
    pbdr_context *ctx = test_context(1);
    pbdr_scene *sc = NULL;
    static const char *bad[] = {
        "<bsdf type='principled'><float name='eta' value='1.5'/><float name='specular' value='0.5'/></bsdf>",
        "<bsdf type='principled'><texture type='bitmap' name='eta'><string name='filename' value='x.exr'/>"
        "</texture></bsdf>",
        "<bsdf type='principled'><float name='roughness' value='1.5'/></bsdf>",
        "<bsdf type='principledthin'><float name='metallic' value='0.5'/></bsdf>",
        "<bsdf type='principledthin'><float name='diff_trans' value='2.5'/></bsdf>",
        "<bsdf type='blendbsdf'><bsdf type='diffuse'/><bsdf type='diffuse'/></bsdf>",
        "<bsdf type='blendbsdf'><float name='weight' value='0.5'/><bsdf type='diffuse'/></bsdf>",
        "<bsdf type='mask'><bsdf type='diffuse'/><bsdf type='diffuse'/></bsdf>",
        "<bsdf type='normalmap'><bsdf type='diffuse'/></bsdf>",
        "<bsdf type='bumpmap'><bsdf type='diffuse'/></bsdf>",
    };
    static const char *expect[] = {
        "give either 'eta' or 'specular', not both",
        "'eta' must be a number, not a texture",
        "'roughness' must lie in [0, 1]",
        "has no parameter 'metallic'",
        "'diff_trans' must lie in [0, 2]",
        "the parameter 'weight' is required",
        "takes exactly 2 nested BSDFs (found 1)",
        "takes exactly 1 nested BSDF (found 2)",
        "the parameter 'normalmap' is required",
        "needs a nested texture (the height field)",
    };
    for (size_t i = 0; i < sizeof bad / sizeof bad[0]; i++) {
        char xml[2048];
        snprintf(xml, sizeof xml, "<scene version='3.0.0'><shape type='rectangle'>%s</shape></scene>", bad[i]);
        CHECK(pbdr_scene_load_string(ctx, xml, test_tmpdir(), NULL, &sc) != PBDR_OK);
        CHECK_MSG(strstr(pbdr_last_error(ctx), expect[i]) != NULL && strstr(pbdr_last_error(ctx), ":1:") != NULL,
                  "case %zu: message '%s'", i, pbdr_last_error(ctx));
    }
    pbdr_context_release(ctx);
}

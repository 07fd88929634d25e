/* Spectra -> sRGB (core/spectrum.c) against colorimetry computed here from
 * published data, and <spectrum> in scene files (core/xml.c): the forms
 * Mitsuba accepts, the conversion by use, and the errors with their exact
 * messages, through the library and through `pbdr info`. */
#include "test.h"

#include <math.h>
#include <string.h>
#include <sys/wait.h>

#include "core/context.h"
#include "core/spectrum.h"
#include "core/xml.h"
#include "pbdr.h"

/* IEC 61966-2-1 (sRGB): XYZ -> linear RGB and back, to 4 digits. */
static const double srgb_from_xyz[9] = {3.2406, -1.5372, -0.4986, -0.9689, 1.8758, 0.0415, 0.0557, -0.2040, 1.0570};
static const double xyz_from_srgb[9] = {0.4124, 0.3576, 0.1805, 0.2126, 0.7152, 0.0722, 0.0193, 0.1192, 0.9505};

static void mul3(const double m[9], const double v[3], double out[3])
{
    for (int i = 0; i < 3; i++)
        out[i] = m[3 * i] * v[0] + m[3 * i + 1] * v[1] + m[3 * i + 2] * v[2];
}

static spectrum sampled(size_t count, double *wavelengths, double *values)
{
    return (spectrum){.kind = SPECTRUM_SAMPLED, .count = count, .wavelengths = wavelengths, .values = values};
}

static double luminance(const double rgb[3])
{
    return xyz_from_srgb[3] * rgb[0] + xyz_from_srgb[4] * rgb[1] + xyz_from_srgb[5] * rgb[2];
}

/* Planck's law from the CODATA 2014 radiation constants c1L = 2 h c^2 and
 * c2 = h c / k, per nm. */
static double planck(double lambda_nm, double kelvin)
{
    const double c1l = 1.191042953e-16, c2 = 1.43877736e-2;
    double l = lambda_nm * 1e-9;
    return 1e-9 * c1l / (pow(l, 5) * (exp(c2 / (l * kelvin)) - 1.0));
}

TEST(spectrum_constant_reflectance_is_gray)
{
    /* sRGB's white is D65, and reflectances are lit by D65: a flat
     * reflectance is gray (to the rounding of the CIE tables and matrix) */
    double w[2] = {360, 830}, v[2] = {0.6, 0.6}, rgb[3];
    spectrum s = sampled(2, w, v);
    spectrum_to_srgb(&s, SPECTRUM_REFLECTANCE, rgb);
    for (int k = 0; k < 3; k++)
        CHECK_NEAR(rgb[k], 0.6, 2e-3 * 0.6);
    /* the 400-700 nm form of Mitsuba's test scenes misses a little of the
     * visible range, evenly */
    double w4[4] = {400, 500, 600, 700}, v4[4] = {0.78, 0.78, 0.78, 0.78};
    s = sampled(4, w4, v4);
    spectrum_to_srgb(&s, SPECTRUM_REFLECTANCE, rgb);
    for (int k = 0; k < 3; k++)
        CHECK_NEAR(rgb[k], 0.78, 0.01 * 0.78);
    /* a reflectance is clamped to [0, 1]; an unbounded quantity only at 0 */
    double v3[2] = {3, 3};
    s = sampled(2, w, v3);
    spectrum_to_srgb(&s, SPECTRUM_REFLECTANCE, rgb);
    CHECK(rgb[0] == 1 && rgb[1] == 1 && rgb[2] == 1);
    spectrum_to_srgb(&s, SPECTRUM_UNBOUNDED, rgb);
    for (int k = 0; k < 3; k++)
        CHECK_NEAR(rgb[k], 3, 2e-3 * 3);
    /* a uniform spectrum that is not light is its value, exactly */
    s = (spectrum){.kind = SPECTRUM_UNIFORM, .value = 0.25};
    spectrum_to_srgb(&s, SPECTRUM_REFLECTANCE, rgb);
    CHECK(rgb[0] == 0.25 && rgb[1] == 0.25 && rgb[2] == 0.25);
    spectrum_to_srgb(&s, SPECTRUM_UNBOUNDED, rgb);
    CHECK(rgb[0] == 0.25 && rgb[1] == 0.25 && rgb[2] == 0.25);
}

TEST(spectrum_uniform_light_is_xyz_white_not_srgb_white)
{
    /* A flat emission spectrum v has XYZ (v, v, v) (y-bar integrates to 1),
     * which sRGB shows as v times the row sums of its matrix. */
    double xyz[3] = {1, 1, 1}, want[3], rgb[3];
    mul3(srgb_from_xyz, xyz, want);
    spectrum s = {.kind = SPECTRUM_UNIFORM, .value = 2.5};
    spectrum_to_srgb(&s, SPECTRUM_EMISSION, rgb);
    for (int k = 0; k < 3; k++)
        CHECK_NEAR(rgb[k], 2.5 * want[k], 2.5 * 3e-4);
    CHECK(rgb[0] > 1.2 * 2.5 && rgb[2] < 0.91 * 2.5); /* light purple, as Mitsuba's documentation shows */
    /* the same light as a wavelength list: Mitsuba's two code paths agree */
    double w[2] = {360, 830}, v[2] = {2.5, 2.5}, listed[3];
    spectrum l = sampled(2, w, v);
    spectrum_to_srgb(&l, SPECTRUM_EMISSION, listed);
    for (int k = 0; k < 3; k++)
        CHECK_NEAR(listed[k], rgb[k], 1e-3 * rgb[k]);
}

TEST(spectrum_d65_light_is_srgb_white)
{
    /* CIE D65 (relative power, 10 nm steps from 360 to 830 nm, CIE 015): the
     * white point of sRGB, so as light it is gray */
    static const double d65[48] = {
        46.6383, 52.0891, 49.9755, 54.6482, 82.7549, 91.486,  93.4318, 86.6823, 104.865, 117.008, 117.812, 114.861,
        115.923, 108.811, 109.354, 107.802, 104.79,  107.689, 104.405, 104.046, 100.0,   96.3342, 95.788,  88.6856,
        90.0062, 89.5991, 87.6987, 83.2886, 83.6992, 80.0268, 80.2146, 82.2778, 78.2842, 69.7213, 71.6091, 74.349,
        61.604,  69.8856, 75.087,  63.5927, 46.4182, 66.8054, 63.3828, 64.304,  59.4519, 51.959,  57.4406, 60.3125};
    double w[48], v[48], rgb[3];
    for (int i = 0; i < 48; i++) {
        w[i] = 360 + 10 * i;
        v[i] = d65[i];
    }
    spectrum s = sampled(48, w, v);
    spectrum_to_srgb(&s, SPECTRUM_EMISSION, rgb);
    CHECK_NEAR(rgb[0] / rgb[1], 1, 1e-3);
    CHECK_NEAR(rgb[2] / rgb[1], 1, 1e-3);
    /* its luminance is about 100 (its value at 560 nm, near the peak of y-bar) */
    CHECK(luminance(rgb) > 95 && luminance(rgb) < 105);
}

/* A triangle of light peaking at centre (zero 10 nm either side) on a flat
 * pedestal that keeps the colour inside the sRGB gamut, against XYZ
 * integrated here from the CIE 1931 table rows around the peak (the pedestal
 * adds (p, p, p): equal energy is X = Y = Z by the CIE's construction). */
static void check_narrow_band(double centre, const double cie[5][3], double pedestal)
{
    double xyz[3] = {0, 0, 0};
    const int steps = 200000;
    for (int i = 0; i <= steps; i++) { /* trapezoid over [centre - 10, centre + 10] */
        double l = centre - 10 + 20.0 * i / steps, tri = 1 - fabs(l - centre) / 10;
        double t = (l - (centre - 10)) / 5;
        int j = t >= 4 ? 3 : (int)t;
        double f = t - j, weight = (i == 0 || i == steps ? 0.5 : 1.0) * 20.0 / steps;
        for (int k = 0; k < 3; k++)
            xyz[k] += weight * tri * ((1 - f) * cie[j][k] + f * cie[j + 1][k]);
    }
    const double y_integral = 106.857; /* y-bar summed over the 5 nm table, times 5 nm */
    for (int k = 0; k < 3; k++)
        xyz[k] = pedestal + xyz[k] / y_integral;
    double w[5] = {360, centre - 10, centre, centre + 10, 830};
    double v[5] = {pedestal, pedestal, pedestal + 1, pedestal, pedestal};
    double rgb[3], got[3];
    spectrum s = sampled(5, w, v);
    spectrum_to_srgb(&s, SPECTRUM_EMISSION, rgb);
    CHECK(rgb[0] > 0 && rgb[1] > 0 && rgb[2] > 0);
    mul3(xyz_from_srgb, rgb, got);
    for (int k = 0; k < 3; k++)
        CHECK_NEAR(got[k], xyz[k], 3e-3 * xyz[k]);
}

TEST(spectrum_narrow_bands_match_the_cie_1931_table)
{
    static const double blue[5][3] = {{0.34828, 0.023, 1.74706}, {0.34806, 0.0298, 1.7826}, {0.3362, 0.038, 1.77211},
                                      {0.3187, 0.048, 1.7441},   {0.2908, 0.06, 1.6692}};
    static const double orange[5][3] = {{1.0263, 0.757, 0.0011}, {1.0567, 0.6949, 0.001}, {1.0622, 0.631, 0.0008},
                                        {1.0456, 0.5668, 0.0006}, {1.0026, 0.503, 0.00034}};
    check_narrow_band(450, blue, 0.1);
    check_narrow_band(600, orange, 0.1);
    /* without the pedestal the blue band is outside the gamut: its green is
     * negative and clamped to 0, as Mitsuba clamps it */
    double w[3] = {440, 450, 460}, v[3] = {0, 1, 0}, rgb[3];
    spectrum s = sampled(3, w, v);
    spectrum_to_srgb(&s, SPECTRUM_EMISSION, rgb);
    CHECK(rgb[1] == 0 && rgb[0] > 0 && rgb[2] > 0);
}

TEST(spectrum_blackbody_is_planck_and_whitens_with_temperature)
{
    static const double points[][2] = {{500, 5000}, {700, 3000}, {400, 10000}, {830, 1000}, {360, 6504}};
    for (size_t i = 0; i < sizeof points / sizeof points[0]; i++) {
        double got = spectrum_blackbody(points[i][0], points[i][1]), want = planck(points[i][0], points[i][1]);
        CHECK_NEAR(got, want, 1e-7 * want);
    }
    /* its colour is that of the same Planck curve given as a 1 nm list */
    double w[471], v[471], rgb[3], listed[3];
    for (int i = 0; i < 471; i++) {
        w[i] = 360 + i;
        v[i] = planck(w[i], 4000);
    }
    spectrum l = sampled(471, w, v);
    spectrum_to_srgb(&l, SPECTRUM_EMISSION, listed);
    spectrum bb = {.kind = SPECTRUM_BLACKBODY, .temperature = 4000, .range = {360, 830}};
    spectrum_to_srgb(&bb, SPECTRUM_EMISSION, rgb);
    for (int k = 0; k < 3; k++)
        CHECK_NEAR(rgb[k], listed[k], 2e-4 * listed[k]);
    /* a range limits it: the colour of the list cut to [500, 600] */
    spectrum cut = sampled(101, w + 140, v + 140);
    spectrum_to_srgb(&cut, SPECTRUM_EMISSION, listed);
    bb.range[0] = 500;
    bb.range[1] = 600;
    spectrum_to_srgb(&bb, SPECTRUM_EMISSION, rgb);
    for (int k = 0; k < 3; k++)
        CHECK_NEAR(rgb[k], listed[k], 2e-4 * listed[k]);
    /* at D65's correlated colour temperature it is close to sRGB white, it
     * whitens towards it from below and turns blue above it */
    double prev_blue_red = 0, distance[3];
    const double kelvin[3] = {5000, 6504, 9000};
    for (int t = 2000; t <= 12000; t += 500) {
        spectrum b = {.kind = SPECTRUM_BLACKBODY, .temperature = t, .range = {360, 830}};
        spectrum_to_srgb(&b, SPECTRUM_EMISSION, rgb);
        CHECK_MSG(rgb[2] / rgb[0] > prev_blue_red, "blue/red at %d K: %g, below %g", t, rgb[2] / rgb[0],
                  prev_blue_red);
        prev_blue_red = rgb[2] / rgb[0];
    }
    for (int i = 0; i < 3; i++) {
        spectrum b = {.kind = SPECTRUM_BLACKBODY, .temperature = kelvin[i], .range = {360, 830}};
        spectrum_to_srgb(&b, SPECTRUM_EMISSION, rgb);
        double y = luminance(rgb);
        distance[i] = 0;
        for (int k = 0; k < 3; k++)
            distance[i] = fmax(distance[i], fabs(rgb[k] / y - 1));
    }
    CHECK_MSG(distance[1] < 0.05, "6504 K is %g from white", distance[1]);
    CHECK(distance[1] < distance[0] && distance[1] < distance[2]);
}

/* ---- <spectrum> in scene files ----------------------------------------- */

static int is(const char *a, const char *b)
{
    return a && b && strcmp(a, b) == 0;
}

static xml_node *child(const xml_node *node, size_t index)
{
    if (index >= node->child_count) {
        test_fail(__FILE__, __LINE__, "<%s> has %zu children, wanted #%zu", node->tag, node->child_count, index);
        exit(1);
    }
    return node->children[index].node;
}

TEST(xml_spectrum_forms_convert_by_use)
{
    test_write_bytes(test_path("flat.spd"), "# a flat spectrum\n400 0.5\n\n  500 0.5 # trailing comment\r\n700\t0.5\n",
                     strlen("# a flat spectrum\n400 0.5\n\n  500 0.5 # trailing comment\r\n700\t0.5\n"));
    const char *text =
        "<scene version='3.0.0'>\n"
        "<bsdf type='diffuse'>\n"
        "  <spectrum name='uniform' value='0.5'/>\n"
        "  <spectrum name='listed' value='400:0.5, 500:0.5 600:0.5,700:0.5'/>\n"
        "  <spectrum name='from_file' filename='flat.spd'/>\n"
        "  <spectrum name='bright' value='360:3, 830:3'/>\n"
        "</bsdf>\n"
        "<emitter type='area'>\n"
        "  <spectrum name='radiance' value='2'/>\n"
        "  <spectrum name='listed' value='360:2, 830:2'/>\n"
        "  <spectrum type='blackbody' name='sun'>\n"
        "    <float name='temperature' value='5800'/>\n"
        "    <integer name='wavelength_max' value='700'/>\n"
        "  </spectrum>\n"
        "  <rgb name='plain' value='0.1, 0.2, 0.3'/>\n"
        "  <float name='gray' value='4'/>\n"
        "</emitter>\n"
        "</scene>\n";
    pbdr_context *ctx = test_context(1);
    xml_document doc;
    REQUIRE_OK(ctx, xml_parse_string(ctx, text, test_tmpdir(), NULL, 0, &doc));
    xml_query q = xml_query_begin(ctx, &doc, child(doc.root, 0));
    double a[3], b[3], c[3];
    CHECK(xml_reflectance(&q, "uniform", NULL, a) == 1 && a[0] == 0.5 && a[1] == 0.5 && a[2] == 0.5);
    /* the inline list and the .spd file are the same spectrum */
    CHECK(xml_reflectance(&q, "listed", NULL, b) == 1 && xml_reflectance(&q, "from_file", NULL, c) == 1);
    for (int k = 0; k < 3; k++) {
        CHECK_NEAR(b[k], c[k], 1e-12);
        CHECK_NEAR(b[k], 0.5, 0.01 * 0.5);
    }
    /* a bright list: clamped as a reflectance, not as an unbounded value */
    CHECK(xml_reflectance(&q, "bright", NULL, a) == 1 && a[0] == 1 && a[1] == 1 && a[2] == 1);
    CHECK(xml_color(&q, "bright", NULL, a) == 1 && fabs(a[1] - 3) < 3 * 2e-3);
    CHECK(xml_query_end(&q) == PBDR_OK);

    /* on an emitter, xml_color reads light */
    q = xml_query_begin(ctx, &doc, child(doc.root, 1));
    double white[3] = {1, 1, 1}, want[3];
    mul3(srgb_from_xyz, white, want);
    CHECK(xml_color(&q, "radiance", NULL, a) == 1 && xml_color(&q, "listed", NULL, b) == 1);
    for (int k = 0; k < 3; k++) {
        CHECK_NEAR(a[k], 2 * want[k], 2 * 3e-4);
        CHECK_NEAR(b[k], a[k], 1e-3 * a[k]);
    }
    CHECK(xml_color(&q, "sun", NULL, a) == 1);
    spectrum sun = {.kind = SPECTRUM_BLACKBODY, .temperature = 5800, .range = {360, 700}};
    spectrum_to_srgb(&sun, SPECTRUM_EMISSION, b);
    CHECK(a[0] == b[0] && a[1] == b[1] && a[2] == b[2] && a[1] > 1e4);
    CHECK(xml_color(&q, "plain", NULL, a) == 1 && a[0] == 0.1 && a[1] == 0.2 && a[2] == 0.3);
    CHECK(xml_color(&q, "gray", NULL, a) == 1 && a[0] == 4 && a[1] == 4 && a[2] == 4);
    CHECK(xml_query_end(&q) == PBDR_OK);
    xml_document_free(&doc);
    pbdr_context_release(ctx);
}

/* A scene file's message through the library (the scene load) and, when cli
 * is set, through `pbdr info` (for a few cases: each run costs a quarter of a
 * second). */
static void expect_failure_in(const char *name, const char *text, pbdr_status status, const char *expected_tail,
                              int cli)
{
    const char *path = test_path(name);
    test_write_bytes(path, text, strlen(text));
    char expected[4096];
    snprintf(expected, sizeof expected, "%s:%s", path, expected_tail);
    pbdr_context *ctx = test_context(1);
    pbdr_scene *sc = NULL;
    pbdr_status got = pbdr_scene_load_file(ctx, path, NULL, &sc);
    CHECK_MSG(got == status, "%s: status %s, expected %s", name, pbdr_status_string(got), pbdr_status_string(status));
    CHECK_MSG(is(pbdr_last_error(ctx), expected), "%s:\n   got '%s'\nwanted '%s'", name, pbdr_last_error(ctx),
              expected);
    pbdr_scene_release(sc);
    pbdr_context_release(ctx);
    if (!cli)
        return;

    char cmd[8192], err_path[4096], err[4096] = "", want[4200];
    snprintf(err_path, sizeof err_path, "%s/stderr.txt", test_tmpdir());
    snprintf(cmd, sizeof cmd, "'%s/cli/pbdr' info '%s' > /dev/null 2> '%s'", PBDR_BUILD_DIR, path, err_path);
    int wstatus = system(cmd);
    CHECK_MSG(WIFEXITED(wstatus) && WEXITSTATUS(wstatus) == 1, "%s: pbdr info exit status %d", name, wstatus);
    FILE *fp = fopen(err_path, "rb");
    if (fp) {
        err[fread(err, 1, sizeof err - 1, fp)] = '\0';
        fclose(fp);
    }
    snprintf(want, sizeof want, "pbdr: error: %s\n", expected);
    CHECK_MSG(is(err, want), "%s: pbdr info printed '%s'", name, err);
}

static void expect_failure(const char *name, const char *text, pbdr_status status, const char *expected_tail)
{
    expect_failure_in(name, text, status, expected_tail, 0);
}

static void expect_cli_failure(const char *name, const char *text, pbdr_status status, const char *expected_tail)
{
    expect_failure_in(name, text, status, expected_tail, 1);
}

#define EMITTER(body) "<scene version='3.0.0'>\n<shape type='sphere'>\n<emitter type='area'>\n" body \
                      "\n</emitter>\n</shape>\n</scene>\n"

TEST(xml_spectrum_errors_name_file_and_line)
{
    expect_cli_failure("unsorted.xml", EMITTER("<spectrum name='radiance' value='400:1, 600:2, 500:3'/>"),
                   PBDR_ERROR_PARSE,
                   "4: <spectrum name='radiance'>: wavelengths must increase, but 500 nm follows 600 nm");
    expect_failure("repeated.xml", EMITTER("<spectrum name='radiance' value='400:1, 400:2'/>"), PBDR_ERROR_PARSE,
                   "4: <spectrum name='radiance'>: wavelengths must increase, but 400 nm follows 400 nm");
    expect_failure("one_pair.xml", EMITTER("<spectrum name='radiance' value='500:1'/>"), PBDR_ERROR_PARSE,
                   "4: <spectrum name='radiance'>: a spectrum needs at least two wavelength:value pairs");
    expect_cli_failure("negative.xml", EMITTER("<spectrum name='radiance' value='400:1, 500:-0.5'/>"), PBDR_ERROR_PARSE,
                   "4: <spectrum name='radiance'>: the value at 500 nm is negative (-0.5)");
    expect_failure("negative_uniform.xml", EMITTER("<spectrum name='radiance' value='-2'/>"), PBDR_ERROR_PARSE,
                   "4: <spectrum name='radiance'>: the value -2 is negative");
    expect_failure("zero_wavelength.xml", EMITTER("<spectrum name='radiance' value='0:1, 500:1'/>"),
                   PBDR_ERROR_PARSE, "4: <spectrum name='radiance'>: wavelength 0 nm is not positive");
    expect_cli_failure("bad_pair.xml", EMITTER("<spectrum name='radiance' value='400:1, 500 : 2'/>"), PBDR_ERROR_PARSE,
                   "4: <spectrum name='radiance'>: '500' is not a wavelength:value pair");
    expect_failure("bad_number.xml", EMITTER("<spectrum name='radiance' value='400:1, 500:2x'/>"), PBDR_ERROR_PARSE,
                   "4: <spectrum name='radiance'>: '500:2x' is not a wavelength:value pair");
    expect_failure("nan.xml", EMITTER("<spectrum name='radiance' value='400:1, 500:nan'/>"), PBDR_ERROR_NUMERIC,
                   "4: <spectrum name='radiance'>: '500:nan' is not finite");
    expect_failure("both.xml", EMITTER("<spectrum name='radiance' value='1' filename='a.spd'/>"), PBDR_ERROR_PARSE,
                   "4: <spectrum name='radiance'> needs exactly one of the value and filename attributes");

    test_write_bytes(test_path("bad.spd"), "400 1\n500 x\n", strlen("400 1\n500 x\n"));
    char tail[4096];
    snprintf(tail, sizeof tail, "4: <spectrum name='radiance'>: %s:2: expected a wavelength and a value, not '500 x'",
             test_path("bad.spd"));
    expect_cli_failure("bad_spd.xml", EMITTER("<spectrum name='radiance' filename='bad.spd'/>"), PBDR_ERROR_PARSE,
                       tail);
    test_write_bytes(test_path("down.spd"), "500 1\n400 1\n", strlen("500 1\n400 1\n"));
    snprintf(tail, sizeof tail, "4: <spectrum name='radiance'>: %s: wavelengths must increase, but 400 nm follows "
             "500 nm", test_path("down.spd"));
    expect_failure("down_spd.xml", EMITTER("<spectrum name='radiance' filename='down.spd'/>"), PBDR_ERROR_PARSE, tail);
    snprintf(tail, sizeof tail, "4: <spectrum name='radiance'>: spectrum file 'none.spd' not found (looked in '%s')",
             test_tmpdir());
    expect_failure("no_spd.xml", EMITTER("<spectrum name='radiance' filename='none.spd'/>"), PBDR_ERROR_IO, tail);

    expect_cli_failure("bb_no_temperature.xml", EMITTER("<spectrum type='blackbody' name='radiance'/>"),
                   PBDR_ERROR_PARSE, "4: spectrum 'blackbody': the parameter 'temperature' is required");
    expect_failure("bb_cold.xml", EMITTER("<spectrum type='blackbody' name='radiance'>\n"
                                          "<float name='temperature' value='-5'/></spectrum>"),
                   PBDR_ERROR_PARSE, "4: spectrum 'blackbody': 'temperature' must be positive (kelvin), not -5");
    expect_failure("bb_range.xml", EMITTER("<spectrum type='blackbody' name='radiance'>\n"
                                           "<float name='temperature' value='3000'/>\n"
                                           "<float name='wavelength_min' value='700'/>\n"
                                           "<float name='wavelength_max' value='400'/></spectrum>"),
                   PBDR_ERROR_PARSE, "4: spectrum 'blackbody': needs 0 < wavelength_min < wavelength_max, not 700 "
                   "and 400");
    expect_failure("bb_unknown.xml", EMITTER("<spectrum type='blackbody' name='radiance'>\n"
                                             "<float name='temperature' value='3000'/>\n"
                                             "<float name='scale' value='2'/></spectrum>"),
                   PBDR_ERROR_UNSUPPORTED, "6: spectrum 'blackbody' has no parameter 'scale'");
    expect_failure("bb_string.xml", EMITTER("<spectrum type='blackbody' name='radiance'>\n"
                                            "<string name='temperature' value='hot'/></spectrum>"),
                   PBDR_ERROR_PARSE, "5: spectrum 'blackbody': parameter 'temperature' must be a float, not a string");
    expect_failure("bb_nested.xml", EMITTER("<spectrum type='blackbody' name='radiance'>\n"
                                            "<float name='temperature' value='3000'/>\n"
                                            "<texture type='bitmap'/></spectrum>"),
                   PBDR_ERROR_PARSE, "6: <spectrum type='blackbody' name='radiance'> takes no nested objects");
    expect_cli_failure("other_plugin.xml", EMITTER("<spectrum type='d65' name='radiance'/>"), PBDR_ERROR_UNSUPPORTED,
                   "4: <spectrum type='d65' name='radiance'>: the only spectrum plugin pbdr reads is 'blackbody' "
                   "(give other spectra as value='wavelength:value, ...')");
    expect_cli_failure("bb_reflectance.xml", "<scene version='3.0.0'>\n<shape type='sphere'>\n<bsdf type='diffuse'>\n"
                   "<spectrum type='blackbody' name='reflectance'><float name='temperature' value='3000'/>"
                   "</spectrum>\n</bsdf>\n</shape>\n</scene>\n", PBDR_ERROR_PARSE,
                   "4: bsdf 'diffuse': parameter 'reflectance': a black body is a light spectrum; it can only be an "
                   "emitter's radiance, intensity or irradiance");
    expect_failure("bb_at_scene.xml", "<scene version='3.0.0'>\n<spectrum type='blackbody' name='x'/>\n</scene>\n",
                   PBDR_ERROR_PARSE, "2: <spectrum type='blackbody' name='x'> cannot occur directly inside <scene>: "
                   "parameters belong to an object");
}

static void param_rgb(pbdr_context *ctx, pbdr_scene *sc, const char *name, double out[3])
{
    pbdr_param *prm = NULL;
    REQUIRE_OK(ctx, pbdr_scene_find_param(ctx, sc, name, &prm));
    CHECK(pbdr_param_size(prm) == 3);
    const float *v = pbdr_param_data(prm);
    for (int k = 0; k < 3; k++)
        out[k] = v[k];
}

TEST(scene_spectra_reach_the_scene_converted_by_use)
{
    /* The scene builder reads a BSDF's reflectance as a reflectance and an
     * emitter's colours as light. */
    const char *text =
        "<scene version='3.0.0'>\n"
        "<shape type='sphere'>\n"
        "  <bsdf type='diffuse' id='gray'><spectrum name='reflectance' value='400:0.78, 500:0.78, 600:0.78, "
        "700:0.78'/></bsdf>\n"
        "  <emitter type='area' id='lamp'><spectrum name='radiance' value='2'/></emitter>\n"
        "</shape>\n"
        "<shape type='sphere'><bsdf type='diffuse' id='bright'><spectrum name='reflectance' value='360:3, 830:3'/>"
        "</bsdf></shape>\n"
        "<emitter type='point' id='bulb'><spectrum name='intensity' value='360:5, 830:5'/></emitter>\n"
        "<emitter type='constant' id='sky'><rgb name='radiance' value='0.5, 0.25, 2'/></emitter>\n"
        "</scene>\n";
    pbdr_context *ctx = test_context(1);
    pbdr_scene *sc = NULL;
    REQUIRE_OK(ctx, pbdr_scene_load_string(ctx, text, test_tmpdir(), NULL, &sc));
    double white[3] = {1, 1, 1}, xyz_white[3], rgb[3];
    mul3(srgb_from_xyz, white, xyz_white);
    param_rgb(ctx, sc, "gray.reflectance.value", rgb);
    for (int k = 0; k < 3; k++)
        CHECK_NEAR(rgb[k], 0.78, 0.01 * 0.78);
    param_rgb(ctx, sc, "bright.reflectance.value", rgb); /* clamped, as Mitsuba clamps a reflectance */
    CHECK(rgb[0] == 1 && rgb[1] == 1 && rgb[2] == 1);
    param_rgb(ctx, sc, "lamp.radiance.value", rgb);
    for (int k = 0; k < 3; k++)
        CHECK_NEAR(rgb[k], 2 * xyz_white[k], 2 * 3e-4);
    param_rgb(ctx, sc, "bulb.intensity.value", rgb);
    for (int k = 0; k < 3; k++)
        CHECK_NEAR(rgb[k], 5 * xyz_white[k], 5 * 1e-3);
    param_rgb(ctx, sc, "sky.radiance.value", rgb);
    CHECK(rgb[0] == 0.5 && rgb[1] == 0.25 && rgb[2] == 2);
    pbdr_scene_release(sc);
    pbdr_context_release(ctx);
}

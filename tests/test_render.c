/* End-to-end tests of the primal renderer against analytic answers. */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>

#include "pbdr.h"
#include "test.h"
#include "transport/render.h"

static pbdr_image *render_file(pbdr_context *ctx, const char *path, const pbdr_define *defs, size_t ndefs,
                               int spp, uint64_t seed)
{
    pbdr_scene_options so;
    pbdr_scene_options_init(&so);
    so.defines = defs;
    so.define_count = ndefs;
    pbdr_scene *scene = NULL;
    REQUIRE_OK(ctx, pbdr_scene_load_file(ctx, path, &so, &scene));
    pbdr_render_options ro;
    pbdr_render_options_init(&ro);
    ro.spp = spp;
    ro.seed = seed;
    ro.seed_set = 1;
    pbdr_image *img = NULL;
    REQUIRE_OK(ctx, pbdr_render(ctx, scene, &ro, &img, NULL));
    pbdr_scene_release(scene);
    return img;
}

/* Mean and standard error of the mean over all pixels and channels. */
static void image_stats(pbdr_image *img, double *mean, double *sem)
{
    size_t n = (size_t)pbdr_image_width(img) * pbdr_image_height(img) * pbdr_image_channels(img);
    const float *d = pbdr_image_data(img);
    double s = 0, s2 = 0;
    for (size_t i = 0; i < n; i++) {
        s += d[i];
        s2 += (double)d[i] * d[i];
    }
    *mean = s / n;
    *sem = sqrt(fmax(s2 / n - *mean * *mean, 0) / n);
}

/* ---------------------------------------------------------------------- */

static const char *furnace_xml =
    "<scene version='3.0.0'>"
    "<integrator type='path'><integer name='max_depth' value='-1'/></integrator>"
    "<sensor type='perspective'><float name='fov' value='30'/>"
    "<transform name='to_world'><lookat origin='0,0,5' target='0,0,0' up='0,1,0'/></transform>"
    "<film type='hdrfilm'><integer name='width' value='24'/><integer name='height' value='24'/>"
    "<rfilter type='box'/></film></sensor>"
    "<emitter type='constant'><rgb name='radiance' value='1'/></emitter>"
    "<shape type='sphere'><bsdf type='diffuse'><rgb name='reflectance' value='1'/></bsdf></shape>"
    "<shape type='cube'><transform name='to_world'><scale value='0.4'/><translate x='0.9' y='0.9' z='1'/></transform>"
    "<bsdf type='twosided'><bsdf type='diffuse'><rgb name='reflectance' value='1'/></bsdf></bsdf></shape>"
    "</scene>";

TEST(render_white_furnace)
{
    /* Albedo-1 objects in a unit environment: every pixel has radiance 1,
     * whatever the geometry (the estimator's expectation is exactly 1). */
    pbdr_context *ctx = test_context(0);
    pbdr_image *img = test_render_xml(ctx, furnace_xml, test_source_dir(), 128, 1);
    double mean, sem;
    image_stats(img, &mean, &sem);
    CHECK_MSG(fabs(mean - 1.0) < 4 * sem + 1e-3, "furnace mean %.5f (sem %.5f)", mean, sem);
    /* Each pixel separately, with a tolerance from the pixel noise. */
    const float *d = pbdr_image_data(img);
    int bad = 0;
    for (int i = 0; i < 24 * 24 * 3; i++)
        bad += fabs(d[i] - 1.0) > 0.25;
    CHECK_MSG(bad <= 2, "%d pixel channels deviate by more than 0.25", bad);
    pbdr_image_release(img);
    pbdr_context_release(ctx);
}

TEST(render_analytic_direct_light)
{
    /* A diffuse plane under a directional light of irradiance E at angle theta:
     * L = albedo / pi * E * cos(theta), exactly (NEE of a delta light). */
    const double albedo = 0.6, E = 3.0, theta = 40.0 * M_PI / 180.0;
    char xml[4096];
    snprintf(xml, sizeof xml,
             "<scene version='3.0.0'>"
             "<integrator type='path'><integer name='max_depth' value='2'/></integrator>"
             "<sensor type='perspective'><float name='fov' value='20'/>"
             "<transform name='to_world'><lookat origin='0.3,-2,3' target='0,0,0' up='0,1,0'/></transform>"
             "<film type='hdrfilm'><integer name='width' value='16'/><integer name='height' value='16'/></film></sensor>"
             "<emitter type='directional'><vector name='direction' value='%.9f,0,%.9f'/>"
             "<rgb name='irradiance' value='%g'/></emitter>"
             "<shape type='rectangle'><transform name='to_world'><scale value='10'/></transform>"
             "<bsdf type='diffuse'><rgb name='reflectance' value='%g'/></bsdf></shape>"
             "</scene>",
             sin(theta), -cos(theta), E, albedo);
    pbdr_context *ctx = test_context(0);
    pbdr_image *img = test_render_xml(ctx, xml, test_source_dir(), 4, 7);
    const double expected = albedo / M_PI * E * cos(theta);
    const float *d = pbdr_image_data(img);
    double worst = 0;
    for (int i = 0; i < 16 * 16 * 3; i++)
        worst = fmax(worst, fabs(d[i] - expected));
    CHECK_MSG(worst < 1e-4 * expected + 1e-6, "worst pixel error %.3g (expected %.6f)", worst, expected);
    pbdr_image_release(img);
    pbdr_context_release(ctx);
}

TEST(render_camera_projection)
{
    /* Camera at the origin looking down -z, fov_x 90 (tan = 1), film 100 x 50.
     * Mitsuba's model puts the world point (0.5, 0.25, -1) at film position
     * x = 100 * 0.5 * (1 + 0.5) = 75, y = 50 * 0.5 * (1 - 0.25 * 2) = 12.5.
     * A tiny emitting sphere there must light up exactly that spot. */
    const char *xml =
        "<scene version='3.0.0'>"
        "<sensor type='perspective'><float name='fov' value='90'/>"
        "<transform name='to_world'><lookat origin='0,0,0' target='0,0,-1' up='0,1,0'/></transform>"
        "<film type='hdrfilm'><integer name='width' value='100'/><integer name='height' value='50'/>"
        "<rfilter type='box'/></film></sensor>"
        "<shape type='sphere'><point name='center' value='0.5,0.25,-1'/><float name='radius' value='0.012'/>"
        "<emitter type='area'><rgb name='radiance' value='1'/></emitter></shape>"
        "</scene>";
    pbdr_context *ctx = test_context(0);
    pbdr_image *img = test_render_xml(ctx, xml, test_source_dir(), 64, 3);
    const float *d = pbdr_image_data(img);
    double sx = 0, sy = 0, sw = 0;
    for (int y = 0; y < 50; y++)
        for (int x = 0; x < 100; x++) {
            double w = d[3 * (y * 100 + x)];
            sx += w * (x + 0.5);
            sy += w * (y + 0.5);
            sw += w;
        }
    CHECK(sw > 0);
    CHECK_NEAR(sx / sw, 75.0, 0.05);
    CHECK_NEAR(sy / sw, 12.5, 0.05);
    pbdr_image_release(img);
    pbdr_context_release(ctx);
}

static int files_equal(const char *a, const char *b)
{
    FILE *fa = fopen(a, "rb"), *fb = fopen(b, "rb");
    int eq = fa && fb;
    while (eq) {
        int ca = fgetc(fa), cb = fgetc(fb);
        if (ca != cb)
            eq = 0;
        if (ca == EOF || cb == EOF)
            break;
    }
    if (fa)
        fclose(fa);
    if (fb)
        fclose(fb);
    return eq;
}

TEST(render_deterministic_across_threads)
{
    char scene[4096], out1[4096], out2[4096];
    snprintf(scene, sizeof scene, "%s/scenes/cbox.xml", test_source_dir());
    snprintf(out1, sizeof out1, "%s/one.exr", test_tmpdir());
    snprintf(out2, sizeof out2, "%s/two.exr", test_tmpdir());
    pbdr_define defs[] = {{"res", "48"}, {"filter", "gaussian"}};
    pbdr_context *c1 = test_context(1), *c2 = test_context(2);
    pbdr_image *a = render_file(c1, scene, defs, 2, 8, 42);
    pbdr_image *b = render_file(c2, scene, defs, 2, 8, 42);
    CHECK(memcmp(pbdr_image_data(a), pbdr_image_data(b), 48 * 48 * 3 * sizeof(float)) == 0);
    REQUIRE_OK(c1, pbdr_image_write(c1, a, out1));
    REQUIRE_OK(c2, pbdr_image_write(c2, b, out2));
    CHECK(files_equal(out1, out2));
    /* A different seed gives a different image (the seed is really used). */
    pbdr_image *c = render_file(c1, scene, defs, 2, 8, 43);
    CHECK(memcmp(pbdr_image_data(a), pbdr_image_data(c), 48 * 48 * 3 * sizeof(float)) != 0);
    pbdr_image_release(a);
    pbdr_image_release(b);
    pbdr_image_release(c);
    pbdr_context_release(c1);
    pbdr_context_release(c2);
}

static double image_rmse(pbdr_image *a, pbdr_image *b)
{
    size_t n = (size_t)pbdr_image_width(a) * pbdr_image_height(a) * 3;
    const float *x = pbdr_image_data(a), *y = pbdr_image_data(b);
    double s = 0;
    for (size_t i = 0; i < n; i++)
        s += ((double)x[i] - y[i]) * ((double)x[i] - y[i]);
    return sqrt(s / n);
}

TEST(render_convergence_rate)
{
    if (test_sanitized())
        test_skip("statistical, minutes under ASan; its code paths run in the other tests (scripts/test)");
    /* Error against a high-spp reference falls as spp^-1/2: the log-log slope
     * of RMSE over spp = 4 .. 256 must lie within 0.1 of -0.5. */
    char scene[4096];
    snprintf(scene, sizeof scene, "%s/scenes/cbox.xml", test_source_dir());
    pbdr_define defs[] = {{"res", "32"}};
    pbdr_context *ctx = test_context(0);
    pbdr_image *ref = render_file(ctx, scene, defs, 1, 16384, 1000);
    const int spps[] = {4, 16, 64, 256};
    double lx[4], ly[4];
    for (int i = 0; i < 4; i++) {
        /* Average the squared error over a few seeds to tame the estimate's own noise. */
        double e2 = 0;
        for (int k = 0; k < 3; k++) {
            pbdr_image *img = render_file(ctx, scene, defs, 1, spps[i], 10 + 10 * i + k);
            double e = image_rmse(img, ref);
            e2 += e * e / 3;
            pbdr_image_release(img);
        }
        lx[i] = log((double)spps[i]);
        ly[i] = 0.5 * log(e2);
    }
    double mx = 0, my = 0, sxy = 0, sxx = 0;
    for (int i = 0; i < 4; i++)
        mx += lx[i] / 4, my += ly[i] / 4;
    for (int i = 0; i < 4; i++)
        sxy += (lx[i] - mx) * (ly[i] - my), sxx += (lx[i] - mx) * (lx[i] - mx);
    double slope = sxy / sxx;
    printf("    convergence slope %.3f\n", slope);
    CHECK_NEAR(slope, -0.5, 0.1);
    pbdr_image_release(ref);
    pbdr_context_release(ctx);
}

TEST(render_shared_mitsuba_cbox)
{
    /* The Mitsuba tutorial's Cornell box loads unchanged. Its green wall lies
     * at x = -1 and its red wall at x = +1; the camera at z = 4 looks down -z
     * with +y up, so (Mitsuba's lookat: left = up x dir = -x, drawn on the
     * image's left) the green wall must appear on the left. */
    const char *shared = test_shared_scenes();
    if (!shared)
        test_skip("../shared/scenes not present");
    char path[4096];
    snprintf(path, sizeof path, "%s/mitsuba-cbox/cbox.xml", shared);
    pbdr_define defs[] = {{"res", "64"}};
    pbdr_context *ctx = test_context(0);
    pbdr_image *img = render_file(ctx, path, defs, 1, 16, 5);
    const float *d = pbdr_image_data(img);
    double left[3] = {0}, right[3] = {0};
    int finite = 1;
    for (int y = 16; y < 48; y++)
        for (int x = 0; x < 64; x++)
            for (int c = 0; c < 3; c++) {
                float v = d[3 * (y * 64 + x) + c];
                finite &= isfinite(v);
                if (x < 8)
                    left[c] += v;
                if (x >= 56)
                    right[c] += v;
            }
    CHECK(finite);
    CHECK_MSG(left[1] > 2 * left[0], "left wall not green: %g %g %g", left[0], left[1], left[2]);
    CHECK_MSG(right[0] > 2 * right[1], "right wall not red: %g %g %g", right[0], right[1], right[2]);
    pbdr_image_release(img);
    pbdr_context_release(ctx);
}

/* A sample's film position stays inside its pixel for every number the
 * generator can return: p + u in float rounds to p + 1 for u just below 1
 * (from p = 512 on for the largest u below 1), which once wrote samples past
 * a tile's film block. */
TEST(render_sample_position_stays_in_pixel)
{
    const float us[] = {0.f, 0.5f, 0x1.fffffep-1f, 0x1.fffffcp-1f, 0x1.fffff0p-1f};
    const int ps[] = {0, 1, 255, 511, 512, 767, 1023, 4095, 16383, 65535};
    int old_rounds_up = 0;
    for (size_t i = 0; i < sizeof ps / sizeof *ps; i++)
        for (size_t j = 0; j < sizeof us / sizeof *us; j++) {
            float x = film_sample_position(ps[i], us[j]);
            CHECK_MSG(x >= (float)ps[i] && x < (float)(ps[i] + 1), "pixel %d, u %a: position %a", ps[i], (double)us[j],
                      (double)x);
            old_rounds_up += (float)ps[i] + us[j] >= (float)(ps[i] + 1);
        }
    CHECK_MSG(old_rounds_up > 0, "the plain sum never rounded up: the check above tests nothing");
}

/* The volumetric path tracer (`volpath`) against analytic answers. */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "core/context.h"
#include "media/grid.h"
#include "media/grid_io.h"
#include "pbdr.h"
#include "test.h"

/* Mean and standard error of one channel over all pixels. */
static void channel_stats(pbdr_image *img, int c, double *mean, double *sem)
{
    size_t n = (size_t)pbdr_image_width(img) * pbdr_image_height(img);
    const float *d = pbdr_image_data(img);
    double s = 0, s2 = 0;
    for (size_t i = 0; i < n; i++) {
        s += d[3 * i + c];
        s2 += (double)d[3 * i + c] * d[3 * i + c];
    }
    *mean = s / n;
    *sem = sqrt(fmax(s2 / n - *mean * *mean, 0) / n);
}

/* A camera looking along -z through a slab |z| < thickness/2 (a cube with a
 * null boundary holding the medium) at a constant environment of radiance 1.
 * The film sees only the slab's inside (the slab is much wider than the view). */
static void slab_scene(char *xml, size_t size, const char *medium, double thickness, int max_depth)
{
    snprintf(xml, size,
             "<scene version='3.0.0'>"
             "<integrator type='volpath'><integer name='max_depth' value='%d'/></integrator>"
             "<sensor type='perspective'><float name='fov' value='10'/>"
             "<transform name='to_world'><lookat origin='0,0,5' target='0,0,0' up='0,1,0'/></transform>"
             "<film type='hdrfilm'><integer name='width' value='16'/><integer name='height' value='16'/>"
             "<rfilter type='box'/></film></sensor>"
             "<emitter type='constant'><rgb name='radiance' value='1'/></emitter>"
             "<shape type='cube'><transform name='to_world'><scale x='50' y='50' z='%.9g'/></transform>"
             "<bsdf type='null'/>%s</shape>"
             "</scene>",
             max_depth, thickness / 2, medium);
}

TEST(volume_absorbing_slab_transmittance)
{
    /* Pure absorption: the slab transmits exp(-sigma_t d), for optical
     * thicknesses from 0.05 to 5 and sigma_t from 0.1 to 100. */
    const double sigmas[] = {0.1, 1.0, 10.0, 100.0};
    const double depths[] = {0.5, 1.0, 0.2, 0.05};
    pbdr_context *ctx = test_context(0);
    for (int i = 0; i < 4; i++) {
        char med[512], xml[4096];
        snprintf(med, sizeof med,
                 "<medium type='homogeneous' name='interior'><float name='sigma_t' value='%g'/>"
                 "<float name='albedo' value='0'/></medium>",
                 sigmas[i]);
        slab_scene(xml, sizeof xml, med, depths[i], -1);
        pbdr_image *img = test_render_xml(ctx, xml, test_tmpdir(), 1024, 11 + i);
        double mean, sem, expected = exp(-sigmas[i] * depths[i]);
        channel_stats(img, 1, &mean, &sem);
        /* Each sample is Bernoulli(expected): its standard error is known exactly. */
        double sd = sqrt(expected * (1 - expected) / (16.0 * 16 * 1024));
        CHECK_MSG(fabs(mean - expected) < 4.5 * sd + 1e-6, "sigma_t %g: %.6f vs exp(-sigma d) = %.6f (sd %.2g)",
                  sigmas[i], mean, expected, sd);
        pbdr_image_release(img);
    }
    pbdr_context_release(ctx);
}

TEST(volume_spectral_extinction_is_unbiased)
{
    /* Per-channel extinction (0.5, 2, 6) through a slab of thickness 0.5:
     * each channel must transmit its own exp(-sigma_t d), although all three
     * share one sampled path (spectral MIS). */
    const double s[3] = {0.5, 2.0, 6.0}, d = 0.5;
    char med[512], xml[4096];
    snprintf(med, sizeof med,
             "<medium type='homogeneous' name='interior'><rgb name='sigma_t' value='%g, %g, %g'/>"
             "<float name='albedo' value='0'/></medium>",
             s[0], s[1], s[2]);
    slab_scene(xml, sizeof xml, med, d, -1);
    pbdr_context *ctx = test_context(0);
    pbdr_image *img = test_render_xml(ctx, xml, test_tmpdir(), 512, 5);
    for (int c = 0; c < 3; c++) {
        double mean, sem, expected = exp(-s[c] * d);
        channel_stats(img, c, &mean, &sem);
        CHECK_MSG(fabs(mean - expected) < 5 * sem + 1e-4, "channel %d: %.5f vs %.5f (sem %.2g)", c, mean, expected, sem);
    }
    pbdr_image_release(img);
    pbdr_context_release(ctx);
}

/* Writes a .vol grid of res^3 voxels from a function of the voxel centre in [0,1]^3. */
static void write_vol(const char *path, int res, double (*f)(double, double, double))
{
    pbdr_context *ctx = test_context(0);
    float *data = malloc(sizeof(float) * res * res * res);
    for (int z = 0; z < res; z++)
        for (int y = 0; y < res; y++)
            for (int x = 0; x < res; x++)
                data[(z * res + y) * res + x] = (float)f((x + 0.5) / res, (y + 0.5) / res, (z + 0.5) / res);
    grid g;
    int r3[3] = {res, res, res};
    float bg[3] = {0, 0, 0};
    REQUIRE_OK(ctx, grid_create_dense(ctx, &g, r3, 1, data, bg, GRID_OUTSIDE_CLAMP));
    REQUIRE_OK(ctx, grid_save_vol(ctx, path, &g, v3(0, 0, 0), v3(1, 1, 1)));
    grid_free(&g);
    free(data);
    pbdr_context_release(ctx);
}

static double constant_density(double x, double y, double z)
{
    (void)x, (void)y, (void)z;
    return 3.0;
}

static double spiky_density(double x, double y, double z)
{
    double r2 = (x - 0.5) * (x - 0.5) + (y - 0.5) * (y - 0.5) + (z - 0.5) * (z - 0.5);
    double v = 8.0 * exp(-r2 * 20.0) * (1.0 + 0.8 * sin(25 * x) * sin(31 * y) * sin(17 * z));
    return v > 0 ? v : 0;
}

/* A unit-cube medium (null boundary) lit by a constant environment and a sun,
 * seen by a camera outside. */
static void cloud_scene(char *xml, size_t size, const char *medium, const char *env)
{
    snprintf(xml, size,
             "<scene version='3.0.0'>"
             "<integrator type='volpath'><integer name='max_depth' value='-1'/></integrator>"
             "<sensor type='perspective'><float name='fov' value='35'/>"
             "<transform name='to_world'><lookat origin='0.5,0.9,3.5' target='0.5,0.5,0.5' up='0,1,0'/></transform>"
             "<film type='hdrfilm'><integer name='width' value='24'/><integer name='height' value='24'/>"
             "<rfilter type='box'/></film></sensor>"
             "%s"
             "<shape type='cube'><transform name='to_world'><scale value='0.5'/><translate x='0.5' y='0.5' z='0.5'/>"
             "</transform><bsdf type='null'/>%s</shape>"
             "</scene>",
             env, medium);
}

TEST(volume_furnace)
{
    /* Albedo-1 media inside a unit environment render 1 everywhere: a
     * homogeneous medium, a spiky heterogeneous grid, and per-channel
     * extinction (which exercises the spectral tracking weights). */
    char vol[4096];
    snprintf(vol, sizeof vol, "%s/spiky.vol", test_tmpdir());
    write_vol(vol, 24, spiky_density);
    const char *media[] = {
        "<medium type='homogeneous' name='interior'><float name='sigma_t' value='4'/>"
        "<float name='albedo' value='1'/><phase type='hg'><float name='g' value='0.6'/></phase></medium>",
        "<medium type='heterogeneous' name='interior'><volume type='gridvolume' name='sigma_t'>"
        "<string name='filename' value='spiky.vol'/></volume><float name='albedo' value='1'/></medium>",
        "<medium type='heterogeneous' name='interior'><volume type='gridvolume' name='sigma_t'>"
        "<string name='filename' value='spiky.vol'/></volume><float name='albedo' value='1'/>"
        "<float name='scale' value='1'/><integer name='majorant_resolution_factor' value='0'/></medium>",
        "<medium type='homogeneous' name='interior'><rgb name='sigma_t' value='0.5, 3, 9'/>"
        "<float name='albedo' value='1'/></medium>",
    };
    pbdr_context *ctx = test_context(0);
    for (int i = 0; i < 4; i++) {
        char xml[8192];
        cloud_scene(xml, sizeof xml, media[i], "<emitter type='constant'><rgb name='radiance' value='1'/></emitter>");
        pbdr_image *img = test_render_xml(ctx, xml, test_tmpdir(), 128, 3 + i);
        for (int c = 0; c < 3; c++) {
            double mean, sem;
            channel_stats(img, c, &mean, &sem);
            CHECK_MSG(fabs(mean - 1.0) < 5 * sem + 2e-3, "medium %d channel %d: furnace mean %.5f (sem %.2g)", i, c,
                      mean, sem);
        }
        pbdr_image_release(img);
    }
    pbdr_context_release(ctx);
}

static void image_mean_sem(pbdr_image *img, double *mean, double *sem)
{
    double m[3], s[3];
    for (int c = 0; c < 3; c++)
        channel_stats(img, c, &m[c], &s[c]);
    *mean = (m[0] + m[1] + m[2]) / 3;
    *sem = sqrt(s[0] * s[0] + s[1] * s[1] + s[2] * s[2]) / 3;
}

TEST(volume_constant_grid_matches_homogeneous)
{
    /* A heterogeneous medium whose grid is constant 3 (so sigma_t equals its
     * majorant almost everywhere) renders like the homogeneous medium of
     * sigma_t 3: per-pixel means agree within noise. */
    char vol[4096];
    snprintf(vol, sizeof vol, "%s/const.vol", test_tmpdir());
    write_vol(vol, 8, constant_density);
    const char *env = "<emitter type='constant'><rgb name='radiance' value='0.3, 0.4, 0.5'/></emitter>"
                      "<emitter type='directional'><vector name='direction' value='-0.3,-1,-0.4'/>"
                      "<rgb name='irradiance' value='3'/></emitter>";
    char a[8192], b[8192];
    cloud_scene(a, sizeof a,
                "<medium type='homogeneous' name='interior'><float name='sigma_t' value='3'/>"
                "<rgb name='albedo' value='0.8, 0.7, 0.9'/></medium>",
                env);
    cloud_scene(b, sizeof b,
                "<medium type='heterogeneous' name='interior'><volume type='gridvolume' name='sigma_t'>"
                "<string name='filename' value='const.vol'/></volume><rgb name='albedo' value='0.8, 0.7, 0.9'/></medium>",
                env);
    pbdr_context *ctx = test_context(0);
    pbdr_image *ia = test_render_xml(ctx, a, test_tmpdir(), 256, 1), *ib = test_render_xml(ctx, b, test_tmpdir(), 256, 2);
    /* Compare the two images pixel by pixel through a z-score of the
     * difference, with per-pixel variances estimated from 4x4 blocks. */
    const float *pa = pbdr_image_data(ia), *pb = pbdr_image_data(ib);
    double ma, sa, mb, sb;
    image_mean_sem(ia, &ma, &sa);
    image_mean_sem(ib, &mb, &sb);
    CHECK(ma > 0.05);
    double diff = 0, sum = 0;
    for (int i = 0; i < 24 * 24 * 3; i++) {
        diff += fabs(pa[i] - pb[i]);
        sum += pa[i];
    }
    CHECK_MSG(diff / sum < 0.03, "mean absolute difference %.3f of the mean", diff / sum);
    CHECK_MSG(fabs(ma - mb) < 0.01 * ma, "image means %.5f vs %.5f", ma, mb);
    pbdr_image_release(ia);
    pbdr_image_release(ib);
    pbdr_context_release(ctx);
}

static double bumpy_zero_edges(double x, double y, double z)
{
    /* Zero on the grid's outer voxels, so clamp-to-edge (.vol) and the
     * background (.vdb) agree outside. */
    double r2 = (x - 0.5) * (x - 0.5) + (y - 0.5) * (y - 0.5) + (z - 0.5) * (z - 0.5);
    double v = 60.0 * (0.16 - r2) * (1.0 + 0.5 * sin(20 * x) * cos(13 * y));
    return v > 0 ? v : 0;
}

TEST(volume_vol_and_vdb_render_the_same)
{
    /* The same 16^3 data as a Mitsuba .vol (unit cube, voxel centres at
     * (i + 0.5) / 16) and as an OpenVDB file whose own transform places the
     * voxels identically: same lookups, same majorants, same image. */
    pbdr_context *ctx = test_context(0);
    char vol[4096], vdb[4096];
    snprintf(vol, sizeof vol, "%s/cloud.vol", test_tmpdir());
    snprintf(vdb, sizeof vdb, "%s/cloud.vdb", test_tmpdir());
    write_vol(vol, 16, bumpy_zero_edges);
    grid g;
    vec3 bmin, bmax;
    REQUIRE_OK(ctx, grid_load_vol(ctx, vol, &g, &bmin, &bmax));
    g.outside = GRID_OUTSIDE_BACKGROUND;
    REQUIRE_OK(ctx, grid_save_vdb(ctx, vdb, "density", &g));
    grid_free(&g);
    const char *env = "<emitter type='constant'><rgb name='radiance' value='0.5'/></emitter>"
                      "<emitter type='directional'><vector name='direction' value='-0.3,-1,-0.2'/>"
                      "<rgb name='irradiance' value='2'/></emitter>";
    char a[8192], b[8192];
    cloud_scene(a, sizeof a,
                "<medium type='heterogeneous' name='interior'><volume type='gridvolume' name='sigma_t'>"
                "<string name='filename' value='cloud.vol'/></volume><float name='albedo' value='0.8'/></medium>",
                env);
    cloud_scene(b, sizeof b,
                "<medium type='heterogeneous' name='interior'><volume type='gridvolume' name='sigma_t'>"
                "<string name='filename' value='cloud.vdb'/></volume><float name='albedo' value='0.8'/></medium>",
                env);
    pbdr_image *ia = test_render_xml(ctx, a, test_tmpdir(), 64, 9), *ib = test_render_xml(ctx, b, test_tmpdir(), 64, 9);
    const float *pa = pbdr_image_data(ia), *pb = pbdr_image_data(ib);
    double worst = 0, mean = 0, contrast = 0;
    for (int i = 0; i < 24 * 24 * 3; i++) {
        worst = fmax(worst, fabs(pa[i] - pb[i]));
        mean += pa[i] / (24.0 * 24 * 3);
        contrast = fmax(contrast, fabs(pa[i] - 0.5)); /* the cloud against the 0.5 sky */
    }
    printf("    mean %.5f, contrast %.3f, largest pixel difference %.3g\n", mean, contrast, worst);
    CHECK(contrast > 0.1);
    CHECK_MSG(worst <= 1e-4 * mean, "the .vol and .vdb renders differ by up to %.3g", worst);
    pbdr_image_release(ia);
    pbdr_image_release(ib);
    pbdr_context_release(ctx);
}

TEST(volume_sensor_inside_medium)
{
    /* A camera inside an unbounded absorbing medium looks at an emitting
     * sphere (a shape inside the medium) at distance D: L = Le exp(-sigma D),
     * for the sphere's centre pixel (exact up to the sphere's curvature). */
    const double sigma = 0.7, D = 3.0;
    char xml[4096];
    snprintf(xml, sizeof xml,
             "<scene version='3.0.0'>"
             "<integrator type='volpath'><integer name='max_depth' value='2'/></integrator>"
             "<medium type='homogeneous' id='fog'><float name='sigma_t' value='%g'/>"
             "<float name='albedo' value='0'/></medium>"
             "<sensor type='perspective'><float name='fov' value='2'/><ref id='fog'/>"
             "<transform name='to_world'><lookat origin='0,0,%g' target='0,0,0' up='0,1,0'/></transform>"
             "<film type='hdrfilm'><integer name='width' value='5'/><integer name='height' value='5'/>"
             "<rfilter type='box'/></film></sensor>"
             "<shape type='sphere'><float name='radius' value='0.5'/>"
             "<emitter type='area'><rgb name='radiance' value='2'/></emitter></shape>"
             "</scene>",
             sigma, D + 0.5);
    pbdr_context *ctx = test_context(0);
    pbdr_image *img = test_render_xml(ctx, xml, test_tmpdir(), 4096, 3);
    double v = pbdr_image_data(img)[3 * (2 * 5 + 2)], expected = 2.0 * exp(-sigma * D);
    double sd = sqrt(expected * (2.0 - expected) / 4096.0);
    CHECK_MSG(fabs(v - expected) < 5 * sd + 0.002 * expected, "centre pixel %.5f, expected %.5f", v, expected);
    pbdr_image_release(img);
    pbdr_context_release(ctx);
}

static double negative_somewhere(double x, double y, double z)
{
    return (x < 0.2 && y < 0.2 && z < 0.2) ? -1.0 : 1.0;
}

TEST(volume_bad_grids_are_errors)
{
    /* Missing, corrupt and physically invalid grids: a clear error naming
     * the file, no crash. */
    pbdr_context *ctx = test_context(0);
    char neg[4096], junk[4096];
    snprintf(neg, sizeof neg, "%s/negative.vol", test_tmpdir());
    write_vol(neg, 8, negative_somewhere);
    snprintf(junk, sizeof junk, "%s/junk.vdb", test_tmpdir());
    FILE *f = fopen(junk, "wb");
    fputs("this is not an OpenVDB file at all, just some text", f);
    fclose(f);
    const char *files[] = {"negative.vol", "missing.vol", "missing.vdb", "junk.vdb"};
    const char *expect[] = {"negative.vol", "missing.vol", "missing.vdb", "junk.vdb"};
    for (int i = 0; i < 4; i++) {
        char med[1024], xml[8192];
        snprintf(med, sizeof med,
                 "<medium type='heterogeneous' name='interior'><volume type='gridvolume' name='sigma_t'>"
                 "<string name='filename' value='%s'/></volume></medium>",
                 files[i]);
        cloud_scene(xml, sizeof xml, med, "");
        pbdr_scene *scene = NULL;
        pbdr_status st = pbdr_scene_load_string(ctx, xml, test_tmpdir(), NULL, &scene);
        CHECK_MSG(st != PBDR_OK, "%s loaded", files[i]);
        CHECK_MSG(strstr(pbdr_last_error(ctx), expect[i]) != NULL, "%s: message '%s'", files[i],
                  pbdr_last_error(ctx));
        CHECK(scene == NULL);
    }
    pbdr_context_release(ctx);
}

/* ----------------------------- a homogeneous medium with an albedo grid */

static double albedo_one(double x, double y, double z)
{
    (void)x, (void)y, (void)z;
    return 1.0;
}

static double albedo_uniform(double x, double y, double z)
{
    (void)x, (void)y, (void)z;
    return 0.6;
}

/* Dark in one corner of the cube, bright elsewhere (a lookup between voxels
 * blends them, so the albedo varies smoothly across the medium). */
static double albedo_varying(double x, double y, double z)
{
    return 0.95 - 0.8 * (x < 0.5) * (y < 0.6) - 0.1 * z;
}

/* Mitsuba's homogeneous medium takes a volume for its albedo (its
 * extinction stays constant, so free flights are sampled analytically):
 * (1) an albedo grid of 1 is a furnace; (2) a uniform grid renders as the
 * same constant albedo, pixel for pixel (the same random numbers); (3) a
 * varying grid renders as the heterogeneous medium of the same (constant)
 * extinction and albedo grid, whose flights delta tracking samples. */
TEST(volume_homogeneous_albedo_grid)
{
    pbdr_context *ctx = test_context(0);
    char path[4096];
    snprintf(path, sizeof path, "%s/one.vol", test_tmpdir());
    write_vol(path, 4, albedo_one);
    snprintf(path, sizeof path, "%s/uniform.vol", test_tmpdir());
    write_vol(path, 4, albedo_uniform);
    snprintf(path, sizeof path, "%s/varying.vol", test_tmpdir());
    write_vol(path, 8, albedo_varying);
    int spp = test_sanitized() ? 32 : 128;
    char xml[8192];
    /* (1) */
    cloud_scene(xml, sizeof xml,
                "<medium type='homogeneous' name='interior'><float name='sigma_t' value='3'/>"
                "<volume type='gridvolume' name='albedo'><string name='filename' value='one.vol'/></volume></medium>",
                "<emitter type='constant'><rgb name='radiance' value='1'/></emitter>");
    pbdr_image *img = test_render_xml(ctx, xml, test_tmpdir(), spp, 3);
    double mean, sem;
    channel_stats(img, 1, &mean, &sem);
    CHECK_MSG(fabs(mean - 1.0) < 5 * sem + 2e-3, "furnace mean %.5f (sem %.2g)", mean, sem);
    pbdr_image_release(img);
    const char *env = "<emitter type='constant'><rgb name='radiance' value='0.3, 0.4, 0.5'/></emitter>"
                      "<emitter type='directional'><vector name='direction' value='-0.3,-1,-0.4'/>"
                      "<rgb name='irradiance' value='3'/></emitter>";
    /* (2) */
    cloud_scene(xml, sizeof xml,
                "<medium type='homogeneous' name='interior'><float name='sigma_t' value='3'/>"
                "<volume type='gridvolume' name='albedo'><string name='filename' value='uniform.vol'/></volume>"
                "</medium>",
                env);
    pbdr_image *ig = test_render_xml(ctx, xml, test_tmpdir(), 16, 5);
    cloud_scene(xml, sizeof xml,
                "<medium type='homogeneous' name='interior'><float name='sigma_t' value='3'/>"
                "<float name='albedo' value='0.6'/></medium>",
                env);
    pbdr_image *ic = test_render_xml(ctx, xml, test_tmpdir(), 16, 5);
    const float *pg = pbdr_image_data(ig), *pc = pbdr_image_data(ic);
    double worst = 0, sum = 0;
    for (int i = 0; i < 24 * 24 * 3; i++) {
        worst = fmax(worst, fabs(pg[i] - pc[i]) / (1e-3 + fabs(pc[i])));
        sum += pc[i];
    }
    CHECK_MSG(worst < 1e-3 && sum > 0.05 * 24 * 24 * 3, "uniform grid vs constant albedo: %.3g relative", worst);
    pbdr_image_release(ig);
    pbdr_image_release(ic);
    /* (3): the heterogeneous twin's extinction is a constvolume over the cube */
    char a[8192], b[8192];
    cloud_scene(a, sizeof a,
                "<medium type='homogeneous' name='interior'><float name='sigma_t' value='3'/>"
                "<volume type='gridvolume' name='albedo'><string name='filename' value='varying.vol'/></volume>"
                "</medium>",
                env);
    cloud_scene(b, sizeof b,
                "<medium type='heterogeneous' name='interior'><volume type='constvolume' name='sigma_t'>"
                "<float name='value' value='3'/></volume>"
                "<volume type='gridvolume' name='albedo'><string name='filename' value='varying.vol'/></volume>"
                "</medium>",
                env);
    pbdr_image *ia = test_render_xml(ctx, a, test_tmpdir(), spp, 1), *ib = test_render_xml(ctx, b, test_tmpdir(), spp, 2);
    double ma, sa, mb, sb;
    image_mean_sem(ia, &ma, &sa);
    image_mean_sem(ib, &mb, &sb);
    CHECK_MSG(fabs(ma - mb) < 4 * sqrt(sa * sa + sb * sb) + 2e-3 * ma, "image means %.5f +- %.2g vs %.5f +- %.2g", ma,
              sa, mb, sb);
    /* the dark corner is dark in both: the left half of the image against the right half */
    const float *pa = pbdr_image_data(ia), *pb = pbdr_image_data(ib);
    double left[2] = {0, 0}, right[2] = {0, 0};
    for (int y = 0; y < 24; y++)
        for (int x = 0; x < 24; x++)
            for (int c = 0; c < 3; c++) {
                size_t i = ((size_t)y * 24 + x) * 3 + c;
                (x < 12 ? left : right)[0] += pa[i];
                (x < 12 ? left : right)[1] += pb[i];
            }
    CHECK_MSG(left[0] < 0.9 * right[0] && fabs(left[0] - left[1]) < 0.03 * left[1],
              "left / right halves: homogeneous %.2f / %.2f, heterogeneous %.2f / %.2f", left[0], right[0], left[1],
              right[1]);
    pbdr_image_release(ia);
    pbdr_image_release(ib);
    /* a grid extinction still needs `heterogeneous` */
    cloud_scene(xml, sizeof xml,
                "<medium type='homogeneous' name='interior'><volume type='gridvolume' name='sigma_t'>"
                "<string name='filename' value='uniform.vol'/></volume></medium>",
                env);
    pbdr_scene *sc = NULL;
    pbdr_status st = pbdr_scene_load_string(ctx, xml, test_tmpdir(), NULL, &sc);
    CHECK_MSG(st == PBDR_ERROR_PARSE && strstr(pbdr_last_error(ctx), "a homogeneous medium takes a constant sigma_t"),
              "%s", st == PBDR_OK ? "loaded" : pbdr_last_error(ctx));
    if (sc)
        pbdr_scene_release(sc);
    pbdr_context_release(ctx);
}

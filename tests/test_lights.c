/* Emitters, sensors, samplers, integrators and media settings of real
 * Mitsuba 3 scenes, each checked against an answer derived here from
 * Mitsuba's definitions -- spot.cpp's falloff and texture mapping,
 * projector.cpp's normalisation, the projections of perspective.cpp,
 * orthographic.cpp and thinlens.cpp, each sampler's set_sample_count,
 * direct.cpp's estimator, Medium::sample_interaction clipping a medium to its
 * density volume's box -- and their error cases, with exact messages. */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "core/rng.h"
#include "media/grid.h"
#include "media/grid_io.h"
#include "pbdr.h"
#include "test.h"
#include "transport/camera.h"
#include "transport/medium.h"
#include "transport/scene.h"

/* ----------------------------------------------------------------- helpers */

static const char *scene_path(void) { return test_path("scene.xml"); }

/* Writes xml to test_tmpdir()/scene.xml and loads it (errors then name that file). */
static pbdr_status try_load(pbdr_context *ctx, const char *xml, pbdr_scene **out)
{
    test_write_bytes(scene_path(), xml, strlen(xml));
    *out = NULL;
    return pbdr_scene_load_file(ctx, scene_path(), NULL, out);
}

static pbdr_scene *load(pbdr_context *ctx, const char *xml)
{
    pbdr_scene *sc = NULL;
    REQUIRE_OK(ctx, try_load(ctx, xml, &sc));
    return sc;
}

/* The load fails with exactly "scene.xml:LINE: what". */
static void check_load_error(pbdr_context *ctx, const char *xml, pbdr_status status, int line, const char *what)
{
    pbdr_scene *sc = NULL;
    pbdr_status st = try_load(ctx, xml, &sc);
    char want[8192];
    snprintf(want, sizeof want, "%s:%d: %s", scene_path(), line, what);
    CHECK_MSG(st == status, "status %s, not %s (%s)", pbdr_status_string(st), pbdr_status_string(status),
              pbdr_last_error(ctx));
    CHECK_MSG(strcmp(pbdr_last_error(ctx), want) == 0, "message\n      '%s', not\n      '%s'", pbdr_last_error(ctx),
              want);
    if (sc)
        pbdr_scene_release(sc);
}

static pbdr_image *render(pbdr_context *ctx, pbdr_scene *sc, int spp, unsigned long long seed)
{
    pbdr_render_options ro;
    pbdr_render_options_init(&ro);
    ro.spp = spp;
    ro.seed = seed;
    ro.seed_set = 1;
    pbdr_image *img = NULL;
    REQUIRE_OK(ctx, pbdr_render(ctx, sc, &ro, &img, NULL));
    return img;
}

/* Writes a linear RGB EXR and returns its texels as pbdr reads them back. */
static float *write_exr(pbdr_context *ctx, const char *name, int w, int h, const float *rgb)
{
    pbdr_image *img = NULL;
    REQUIRE_OK(ctx, pbdr_image_create(ctx, w, h, 3, &img));
    memcpy(pbdr_image_data(img), rgb, sizeof(float) * 3 * (size_t)w * h);
    REQUIRE_OK(ctx, pbdr_image_write(ctx, img, test_path(name)));
    pbdr_image_release(img);
    REQUIRE_OK(ctx, pbdr_image_read(ctx, test_path(name), &img));
    float *back = malloc(sizeof(float) * 3 * (size_t)w * h);
    memcpy(back, pbdr_image_data(img), sizeof(float) * 3 * (size_t)w * h);
    pbdr_image_release(img);
    return back;
}

/* Writes a .vol grid (x fastest) filling the unit cube. */
static void write_vol(pbdr_context *ctx, const char *name, int nx, int ny, int nz, const float *data)
{
    grid g;
    int res[3] = {nx, ny, nz};
    REQUIRE_OK(ctx, grid_create_dense(ctx, &g, res, 1, data, NULL, GRID_OUTSIDE_CLAMP));
    REQUIRE_OK(ctx, grid_save_vol(ctx, test_path(name), &g, v3(0, 0, 0), v3(1, 1, 1)));
    grid_free(&g);
}

typedef struct dvec {
    double x, y, z;
} dvec;

static dvec dv(double x, double y, double z) { return (dvec){x, y, z}; }
static dvec dv_add(dvec a, dvec b) { return dv(a.x + b.x, a.y + b.y, a.z + b.z); }
static dvec dv_sub(dvec a, dvec b) { return dv(a.x - b.x, a.y - b.y, a.z - b.z); }
static dvec dv_scale(dvec a, double s) { return dv(a.x * s, a.y * s, a.z * s); }
static double dv_dot(dvec a, dvec b) { return a.x * b.x + a.y * b.y + a.z * b.z; }
static dvec dv_cross(dvec a, dvec b) { return dv(a.y * b.z - a.z * b.y, a.z * b.x - a.x * b.z, a.x * b.y - a.y * b.x); }
static dvec dv_normalize(dvec a) { return dv_scale(a, 1.0 / sqrt(dv_dot(a, a))); }
static dvec dv_of(vec3 v) { return dv(v.x, v.y, v.z); }
static double deg(double d) { return d * M_PI / 180.0; }

/* Transform4f::look_at: the frame's z is the view direction, x = up x z
 * (Mitsuba's "left"), y = z x x. */
typedef struct look_frame {
    dvec o, x, y, z;
} look_frame;

static look_frame look_at(dvec origin, dvec target, dvec up)
{
    look_frame f;
    f.o = origin;
    f.z = dv_normalize(dv_sub(target, origin));
    f.x = dv_normalize(dv_cross(up, f.z));
    f.y = dv_cross(f.z, f.x);
    return f;
}

static dvec frame_apply(const look_frame *f, dvec l) { return dv_add(dv_add(dv_scale(f->x, l.x), dv_scale(f->y, l.y)), dv_scale(f->z, l.z)); }

/* Radiance towards the camera along the world direction w from the camera
 * (one channel). */
typedef double (*field_fn)(const void *user, dvec w, int channel);

/* The mean of n squared z scores is 1 with standard deviation sqrt(2 / n)
 * when they are standard normal: it must lie within 4 of those (plus slack
 * for z scores whose standard error was itself estimated), which catches a
 * systematic error too small for any single score. */
static void check_mean_z2(const char *what, double mean_z2, int n, double slack)
{
    double band = 4.0 * sqrt(2.0 / n);
    CHECK_MSG(mean_z2 > 1.0 - band && mean_z2 < 1.0 + band + slack, "%s: mean z^2 %.3f over %d (band +-%.2f)", what,
              mean_z2, n, band);
}

/* The field's mean and variance over the film area of pixel (px, py) of a
 * pinhole at frame f (tan_x, film w x h), by a k x k midpoint rule. */
static void pixel_moments(const look_frame *f, double tan_x, int w, int h, int px, int py, int c, int k,
                          field_fn field, const void *user, double *mean, double *var)
{
    double aspect = (double)w / h, s = 0, s2 = 0;
    for (int j = 0; j < k; j++)
        for (int i = 0; i < k; i++) {
            double sx = (px + (i + 0.5) / k) / w, sy = (py + (j + 0.5) / k) / h;
            dvec l = dv(tan_x * (1 - 2 * sx), tan_x * (1 - 2 * sy) / aspect, 1);
            double v = field(user, dv_normalize(frame_apply(f, l)), c);
            s += v;
            s2 += v * v;
        }
    *mean = s / (k * k);
    *var = fmax(s2 / (k * k) - *mean * *mean, 0);
}

/* Compares every pixel of a render by a pinhole at frame f (tan_x, film
 * w x h, box filter) with the field's mean over the pixel, in units of the
 * estimator's standard error at spp (each sample's value is the field at the
 * sample's film position: its variance over the pixel / spp), widened by the
 * quadrature's own error (the difference between 24^2 and 48^2 points: an
 * edge crossing a pixel) and by 1e-4 relative. */
static void check_pixels(const char *what, pbdr_image *img, const look_frame *f, double tan_x, field_fn field,
                         const void *user, int spp)
{
    int w = pbdr_image_width(img), h = pbdr_image_height(img);
    const float *data = pbdr_image_data(img);
    double z2 = 0, worst = 0;
    int varying = 0, bad = 0;
    for (int py = 0; py < h; py++)
        for (int px = 0; px < w; px++)
            for (int c = 0; c < 3; c++) {
                double coarse, unused, mean, var;
                pixel_moments(f, tan_x, w, h, px, py, c, 24, field, user, &coarse, &unused);
                pixel_moments(f, tan_x, w, h, px, py, c, 48, field, user, &mean, &var);
                double got = data[3 * (py * w + px) + c];
                double floor = 1e-4 * fabs(mean) + 1e-6, quad = 2.0 * fabs(mean - coarse);
                double z = (got - mean) / sqrt(var / spp + floor * floor + quad * quad);
                if (var > 1e-12) {
                    varying++;
                    z2 += z * z;
                }
                if (fabs(z) > 5.0 && bad++ < 5)
                    test_fail(__FILE__, __LINE__, "%s: pixel (%d, %d) channel %d: %.6g, expected %.6g (sd %.3g)", what, px,
                              py, c, got, mean, sqrt(var / spp));
                worst = fmax(worst, fabs(z));
            }
    printf("    %-44s %d pixel channels vary in their pixel: mean z^2 %.3f, largest |z| %.2f\n", what, varying,
           varying ? z2 / varying : 0.0, worst);
    if (varying >= 30)
        check_mean_z2(what, z2 / varying, varying, 0.0);
}

/* ----------------------------------------------------------------- spot */

#define SPOT_SCENE                                                                                                   \
    "<scene version='3.0.0'><integrator type='direct'/>"                                                             \
    "<sensor type='perspective'><float name='fov' value='60'/>"                                                      \
    "<transform name='to_world'><lookat origin='0,0,0' target='0,0,1' up='0,1,0'/></transform>"                      \
    "<film type='hdrfilm'><integer name='width' value='32'/><integer name='height' value='32'/>"                     \
    "<rfilter type='box'/></film></sensor>"                                                                          \
    "<shape type='rectangle'><transform name='to_world'><scale value='10'/><rotate y='1' angle='180'/>"              \
    "<translate z='1'/></transform><bsdf type='diffuse'><rgb name='reflectance' value='0.5'/></bsdf></shape>"

typedef struct spot_field {
    double intensity[3], cutoff, beam, rho;
    const float *tex; /* nearest-filtered texture (NULL: none) */
    int tw, th;
} spot_field;

/* spot.cpp at the spot (at the camera, same frame) seen through direction w
 * on the plane z = 1: E = I falloff(theta) cos / r^2 with r = 1 / w.z and
 * cos = w.z, so L = rho / pi * I * falloff * texture(uv) * w.z^3, where
 * falloff is 1 within beam_width, (cutoff - theta) / (cutoff - beam) up to
 * cutoff_angle, 0 beyond, and uv = 1/2 + (x, y) / (2 z tan(cutoff)). */
static double spot_radiance(const void *user, dvec w, int c)
{
    const spot_field *s = user;
    double theta = acos(w.z), falloff;
    if (theta >= deg(s->cutoff))
        return 0.0;
    falloff = theta <= deg(s->beam) ? 1.0 : (deg(s->cutoff) - theta) / (deg(s->cutoff) - deg(s->beam));
    double tex = 1.0;
    if (s->tex) {
        double u = 0.5 + 0.5 * w.x / (w.z * tan(deg(s->cutoff))), v = 0.5 + 0.5 * w.y / (w.z * tan(deg(s->cutoff)));
        int x = (int)floor(u * s->tw), y = (int)floor(v * s->th);
        x = x < 0 ? 0 : (x >= s->tw ? s->tw - 1 : x);
        y = y < 0 ? 0 : (y >= s->th ? s->th - 1 : y);
        tex = s->tex[3 * (y * s->tw + x) + c];
    }
    return s->rho / M_PI * s->intensity[c] * falloff * tex * w.z * w.z * w.z;
}

TEST(lights_spot_falloff_on_a_plane)
{
    pbdr_context *ctx = test_context(0);
    pbdr_scene *sc = load(ctx, SPOT_SCENE "<emitter type='spot'><rgb name='intensity' value='2, 3, 4'/>"
                                          "<float name='cutoff_angle' value='20'/><float name='beam_width' value='12'/>"
                                          "<transform name='to_world'><lookat origin='0,0,0' target='0,0,1' "
                                          "up='0,1,0'/></transform></emitter></scene>");
    spot_field f = {{2, 3, 4}, 20, 12, 0.5, NULL, 0, 0};
    look_frame cam = look_at(dv(0, 0, 0), dv(0, 0, 1), dv(0, 1, 0));
    pbdr_image *img = render(ctx, sc, 256, 1);
    check_pixels("spot, cutoff 20, beam 12", img, &cam, tan(deg(30)), spot_radiance, &f, 256);
    pbdr_image_release(img);
    pbdr_scene_release(sc);
    /* The default beam width is 3/4 of the cutoff angle. */
    sc = load(ctx, SPOT_SCENE "<emitter type='spot'><rgb name='intensity' value='2, 3, 4'/>"
                              "<float name='cutoff_angle' value='24'/><transform name='to_world'>"
                              "<lookat origin='0,0,0' target='0,0,1' up='0,1,0'/></transform></emitter></scene>");
    f.cutoff = 24, f.beam = 18;
    img = render(ctx, sc, 256, 2);
    check_pixels("spot, cutoff 24, default beam", img, &cam, tan(deg(30)), spot_radiance, &f, 256);
    pbdr_image_release(img);
    pbdr_scene_release(sc);
    pbdr_context_release(ctx);
}

TEST(lights_spot_texture_orientation)
{
    /* A 4 x 2 texture of distinct colours, nearest filtered, over a cone
     * whose beam equals its cutoff (falloff 1 inside). */
    pbdr_context *ctx = test_context(0);
    float rgb[24];
    for (int i = 0; i < 8; i++)
        for (int c = 0; c < 3; c++)
            rgb[3 * i + c] = (float)(0.1 + 0.1 * i + 0.3 * c * (i % 3));
    float *tex = write_exr(ctx, "spot.exr", 4, 2, rgb);
    pbdr_scene *sc = load(ctx, SPOT_SCENE "<emitter type='spot'><rgb name='intensity' value='5'/>"
                                          "<float name='cutoff_angle' value='20'/><float name='beam_width' value='20'/>"
                                          "<texture name='texture' type='bitmap'><string name='filename' "
                                          "value='spot.exr'/><string name='filter_type' value='nearest'/></texture>"
                                          "<transform name='to_world'><lookat origin='0,0,0' target='0,0,1' "
                                          "up='0,1,0'/></transform></emitter></scene>");
    spot_field f = {{5, 5, 5}, 20, 20, 0.5, tex, 4, 2};
    look_frame cam = look_at(dv(0, 0, 0), dv(0, 0, 1), dv(0, 1, 0));
    pbdr_image *img = render(ctx, sc, 256, 3);
    check_pixels("textured spot", img, &cam, tan(deg(30)), spot_radiance, &f, 256);
    pbdr_image_release(img);
    pbdr_scene_release(sc);
    free(tex);
    pbdr_context_release(ctx);
}

/* ------------------------------------------------------------ projector */

TEST(lights_projector_pattern_and_normalisation)
{
    /* A projector and a camera at the same place with the same field of
     * view and aspect see the same image coordinates: each pixel of the
     * plane z = 1 shows one texel, with irradiance pi * scale * E there
     * (projector.cpp: pi scale E / (z^2 cos) towards a plane of normal cos),
     * so the pixel's radiance is rho * scale * E, constant in the pixel. */
    pbdr_context *ctx = test_context(0);
    float rgb[6 * 4 * 3];
    for (int i = 0; i < 24; i++)
        for (int c = 0; c < 3; c++)
            rgb[3 * i + c] = (float)(0.05 + 0.037 * ((7 * i + 3 * c) % 23));
    float *tex = write_exr(ctx, "proj.exr", 6, 4, rgb);
    pbdr_scene *sc = load(ctx, "<scene version='3.0.0'><integrator type='direct'/>"
                               "<sensor type='perspective'><float name='fov' value='50'/>"
                               "<transform name='to_world'><lookat origin='1,2,3' target='1,2,4' up='0,1,0'/></transform>"
                               "<film type='hdrfilm'><integer name='width' value='6'/><integer name='height' value='4'/>"
                               "<rfilter type='box'/></film></sensor>"
                               "<shape type='rectangle'><transform name='to_world'><scale value='10'/>"
                               "<rotate y='1' angle='180'/><translate x='1' y='2' z='4'/></transform>"
                               "<bsdf type='diffuse'><rgb name='reflectance' value='0.6'/></bsdf></shape>"
                               "<emitter type='projector'><float name='fov' value='50'/><float name='scale' value='2'/>"
                               "<texture name='irradiance' type='bitmap'><string name='filename' value='proj.exr'/>"
                               "<string name='filter_type' value='nearest'/></texture>"
                               "<transform name='to_world'><lookat origin='1,2,3' target='1,2,4' up='0,1,0'/></transform>"
                               "</emitter></scene>");
    pbdr_image *img = render(ctx, sc, 16, 1);
    const float *d = pbdr_image_data(img);
    for (int i = 0; i < 24; i++)
        for (int c = 0; c < 3; c++)
            CHECK_MSG(fabs(d[3 * i + c] - 0.6 * 2 * tex[3 * i + c]) <= 1e-4 * tex[3 * i + c], "pixel %d channel %d: %g, want %g",
                      i, c, d[3 * i + c], 0.6 * 2 * tex[3 * i + c]);
    pbdr_image_release(img);
    pbdr_scene_release(sc);
    free(tex);

    /* A constant image on a plane at depth 2: irradiance pi scale E / 4
     * inside the projector's (narrower) frustum, nothing outside. */
    sc = load(ctx, "<scene version='3.0.0'><integrator type='direct'/>"
                   "<sensor type='perspective'><float name='fov' value='60'/>"
                   "<transform name='to_world'><lookat origin='0,0,0' target='0,0,1' up='0,1,0'/></transform>"
                   "<film type='hdrfilm'><integer name='width' value='16'/><integer name='height' value='16'/>"
                   "<rfilter type='box'/></film></sensor>"
                   "<shape type='rectangle'><transform name='to_world'><scale value='10'/>"
                   "<rotate y='1' angle='180'/><translate z='2'/></transform>"
                   "<bsdf type='diffuse'><rgb name='reflectance' value='0.5'/></bsdf></shape>"
                   "<emitter type='projector'><float name='fov' value='30'/><float name='scale' value='3'/>"
                   "<rgb name='irradiance' value='0.4, 0.8, 1.2'/>"
                   "<transform name='to_world'><lookat origin='0,0,0' target='0,0,1' up='0,1,0'/></transform>"
                   "</emitter></scene>");
    img = render(ctx, sc, 16, 1);
    d = pbdr_image_data(img);
    const double E[3] = {0.4, 0.8, 1.2}, t_cam = tan(deg(30)), t_proj = tan(deg(15));
    int inside = 0, outside = 0;
    for (int py = 0; py < 16; py++)
        for (int px = 0; px < 16; px++) {
            /* The pixel's corners in the projector's image (same frame, aspect 1). */
            int in = 0, out = 0;
            for (int k = 0; k < 4; k++) {
                double sx = (px + (k & 1)) / 16.0, sy = (py + (k >> 1)) / 16.0;
                double x = t_cam * (1 - 2 * sx), y = t_cam * (1 - 2 * sy);
                double u = 0.5 * (1 - x / t_proj), v = 0.5 * (1 - y / t_proj);
                int corner_in = u > 0 && u < 1 && v > 0 && v < 1;
                in += corner_in, out += !corner_in;
            }
            for (int c = 0; c < 3; c++) {
                double got = d[3 * (py * 16 + px) + c];
                if (in == 4) {
                    CHECK_NEAR(got, 0.5 * 3 * E[c] / 4, 1e-4);
                    inside++;
                } else if (out == 4 && (px == 0 || py == 0 || px == 15 || py == 15)) {
                    CHECK_NEAR(got, 0.0, 0.0);
                    outside++;
                }
            }
        }
    CHECK(inside >= 3 * 16 && outside >= 3 * 16);
    pbdr_image_release(img);
    pbdr_scene_release(sc);
    pbdr_context_release(ctx);
}

/* -------------------------------------------------------------- sensors */

#define FILM_24x16                                                                                                   \
    "<film type='hdrfilm'><integer name='width' value='24'/><integer name='height' value='16'/>"                     \
    "<rfilter type='box'/></film>"

static void check_vec(const char *what, vec3 got, dvec want, double tol)
{
    double e = fmax(fabs(got.x - want.x), fmax(fabs(got.y - want.y), fabs(got.z - want.z)));
    CHECK_MSG(e <= tol, "%s: (%.6g, %.6g, %.6g), want (%.6g, %.6g, %.6g)", what, got.x, got.y, got.z, want.x, want.y,
              want.z);
}

TEST(lights_orthographic_rays)
{
    /* orthographic.cpp: film fraction (sx, sy) starts its ray at camera
     * point (1 - 2 sx, (1 - 2 sy) / aspect, near_clip), mapped by to_world
     * (here lookat * scale(1.5, 1.5)), along to_world's z, for far - near.
     * The data repository's orthographic_sensor scene uses this camera. */
    pbdr_context *ctx = test_context(1);
    pbdr_scene *sc = load(ctx, "<scene version='3.0.0'><sensor type='orthographic'>"
                               "<float name='near_clip' value='1'/><float name='far_clip' value='1000'/>"
                               "<transform name='to_world'><scale x='1.5' y='1.5'/>"
                               "<lookat target='0, 0, 1' origin='-5, 0, 3' up='0, 0, 1'/></transform>" FILM_24x16
                               "</sensor></scene>");
    const sensor *s = &sc->sensors[0];
    CHECK(s->type == SENSOR_ORTHOGRAPHIC);
    look_frame f = look_at(dv(-5, 0, 3), dv(0, 0, 1), dv(0, 0, 1));
    const float films[4][2] = {{0, 0}, {12, 8}, {24, 16}, {3.25f, 13.5f}};
    for (int i = 0; i < 4; i++) {
        camera_ray r = camera_generate_ray(s, films[i][0], films[i][1]);
        double sx = films[i][0] / 24.0, sy = films[i][1] / 16.0;
        dvec local = dv(1.5 * (1 - 2 * sx), 1.5 * (1 - 2 * sy) / 1.5, 1.0);
        check_vec("origin", r.o, dv_add(f.o, frame_apply(&f, local)), 1e-5);
        check_vec("direction", r.d, f.z, 1e-6);
        CHECK_NEAR(r.tmin, 0.0, 0.0);
        CHECK_NEAR(r.tmax, 999.0, 1e-3);
        float px, py;
        mat4 to_camera;
        CHECK(mat4_inverse(&s->to_world, &to_camera));
        CHECK(camera_project(s, &to_camera, vmadd(r.o, r.d, 5.f), &px, &py));
        CHECK_NEAR(px, films[i][0], 1e-3);
        CHECK_NEAR(py, films[i][1], 1e-3);
    }
    pbdr_scene_release(sc);
    pbdr_context_release(ctx);
}

TEST(lights_thinlens_rays)
{
    /* thinlens.cpp: the ray of film point (sx, sy) leaves a point a of the
     * aperture disk (radius r, the lens plane z = 0) towards the point the
     * pinhole would see at depth focus_distance, F = d * (x, y, 1) with
     * (x, y) = tan(fov_x / 2) (1 - 2 sx, (1 - 2 sy) / aspect); near and far
     * clip planes are depths. Every ray of one film point meets F, and the
     * aperture points are uniform on the disk (mean |a|^2 = r^2 / 2). */
    pbdr_context *ctx = test_context(1);
    pbdr_scene *sc = load(ctx, "<scene version='3.0.0'><sensor type='thinlens'><float name='fov' value='40'/>"
                               "<float name='aperture_radius' value='0.3'/><float name='focus_distance' value='4'/>"
                               "<float name='near_clip' value='0.5'/>"
                               "<transform name='to_world'><lookat origin='1,2,3' target='2,2,5' up='0,1,0'/></transform>"
                               FILM_24x16 "</sensor></scene>");
    const sensor *s = &sc->sensors[0];
    CHECK(s->type == SENSOR_THINLENS);
    look_frame f = look_at(dv(1, 2, 3), dv(2, 2, 5), dv(0, 1, 0));
    double t = tan(deg(20)), r2 = 0;
    rng r = rng_seed(7, 11);
    const int n = 4000;
    for (int i = 0; i < n; i++) {
        float fx = (float)(i % 24) + 0.5f, fy = (float)((i / 24) % 16) + 0.25f;
        camera_ray ray = camera_sample_ray(s, fx, fy, &r);
        double sx = fx / 24.0, sy = fy / 16.0;
        dvec F = dv_add(f.o, frame_apply(&f, dv_scale(dv(t * (1 - 2 * sx), t * (1 - 2 * sy) / 1.5, 1), 4.0)));
        dvec o = dv_of(ray.o), d = dv_of(ray.d), a = dv_sub(o, f.o);
        CHECK_MSG(fabs(dv_dot(a, f.z)) < 1e-5, "the ray does not start on the lens plane");
        r2 += dv_dot(a, a);
        CHECK_MSG(dv_dot(a, a) <= 0.09 * (1 + 1e-5), "aperture point beyond the radius");
        /* distance from F to the ray's line */
        dvec to_f = dv_sub(F, o);
        dvec perp = dv_sub(to_f, dv_scale(d, dv_dot(to_f, d)));
        CHECK_MSG(sqrt(dv_dot(perp, perp)) < 1e-4, "film (%g, %g): the ray misses the focus point by %g", fx, fy,
                  sqrt(dv_dot(perp, perp)));
        CHECK_NEAR(ray.tmin * dv_dot(d, f.z), 0.5, 1e-5);
        CHECK_NEAR(ray.tmax * dv_dot(d, f.z), 10000.0, 1e-1);
    }
    r2 /= n;
    /* |a|^2 of a uniform disk point has mean r^2 / 2 and sd r^2 / sqrt(12). */
    CHECK_NEAR(r2, 0.045, 4.0 * 0.09 / sqrt(12.0) / sqrt((double)n));
    /* The chief ray (camera_generate_ray) is the pinhole's. */
    camera_ray chief = camera_generate_ray(s, 6.f, 4.f);
    check_vec("chief ray origin", chief.o, f.o, 1e-6);
    check_vec("chief ray direction", chief.d,
              dv_normalize(frame_apply(&f, dv(t * (1 - 2 * 0.25), t * (1 - 2 * 0.25) / 1.5, 1))), 1e-6);
    pbdr_scene_release(sc);
    pbdr_context_release(ctx);
}

TEST(lights_perspective_principal_point)
{
    /* perspective.cpp adds the principal point offset to the position
     * sample (sample_ray) and subtracts it from the projection
     * (sample_direction): the optical axis meets the film at
     * (0.5 - offset_x, 0.5 - offset_y) of its size. */
    pbdr_context *ctx = test_context(1);
    pbdr_scene *sc = load(ctx, "<scene version='3.0.0'><sensor type='perspective'><float name='fov' value='50'/>"
                               "<float name='principal_point_offset_x' value='0.1'/>"
                               "<float name='principal_point_offset_y' value='-0.05'/>"
                               "<transform name='to_world'><lookat origin='1,2,3' target='1,2,4' up='0,1,0'/></transform>"
                               FILM_24x16 "</sensor></scene>");
    const sensor *s = &sc->sensors[0];
    camera_ray axis = camera_generate_ray(s, 0.4f * 24.f, 0.55f * 16.f);
    check_vec("axis ray", axis.d, dv(0, 0, 1), 1e-6);
    mat4 to_camera;
    CHECK(mat4_inverse(&s->to_world, &to_camera));
    float px, py;
    CHECK(camera_project(s, &to_camera, v3(1, 2, 10), &px, &py));
    CHECK_NEAR(px, 0.4 * 24, 1e-4);
    CHECK_NEAR(py, 0.55 * 16, 1e-4);
    /* A point seen at film position (3, 2) projects back there. */
    camera_ray r = camera_generate_ray(s, 3.f, 2.f);
    CHECK(camera_project(s, &to_camera, vmadd(r.o, r.d, 7.f), &px, &py));
    CHECK_NEAR(px, 3.0, 1e-4);
    CHECK_NEAR(py, 2.0, 1e-4);
    pbdr_scene_release(sc);
    pbdr_context_release(ctx);
}

TEST(lights_sensor_errors)
{
    pbdr_context *ctx = test_context(1);
    check_load_error(ctx,
                     "<scene version='3.0.0'>\n<sensor type='thinlens'><float name='fov' value='40'/>" FILM_24x16
                     "</sensor></scene>",
                     PBDR_ERROR_PARSE, 2, "sensor 'thinlens': the parameter 'aperture_radius' is required");
    check_load_error(ctx,
                     "<scene version='3.0.0'>\n<sensor type='thinlens'><float name='aperture_radius' value='0.1'/>"
                     "<transform name='to_world'><scale value='2'/></transform>" FILM_24x16 "</sensor></scene>",
                     PBDR_ERROR_PARSE, 2, "sensor 'thinlens': 'to_world' must not scale (as in Mitsuba)");
    check_load_error(ctx,
                     "<scene version='3.0.0'>\n<sensor type='orthographic'>\n<float name='fov' value='40'/>" FILM_24x16
                     "</sensor></scene>",
                     PBDR_ERROR_UNSUPPORTED, 3, "sensor 'orthographic' has no parameter 'fov'");
    check_load_error(ctx,
                     "<scene version='3.0.0'>\n<sensor type='orthographic'>\n"
                     "<float name='principal_point_offset_x' value='0.1'/>" FILM_24x16 "</sensor></scene>",
                     PBDR_ERROR_UNSUPPORTED, 3, "sensor 'orthographic' has no parameter 'principal_point_offset_x'");
    check_load_error(ctx,
                     "<scene version='3.0.0'>\n<sensor type='perspective'><float name='shutter_open' value='2'/>"
                     "<float name='shutter_close' value='1'/>" FILM_24x16 "</sensor></scene>",
                     PBDR_ERROR_PARSE, 2, "sensor 'perspective': 'shutter_close' must not come before 'shutter_open'");
    check_load_error(ctx,
                     "<scene version='3.0.0'>\n<sensor type='perspective'><spectrum name='srf' value='1'/>"
                     "</sensor></scene>",
                     PBDR_ERROR_UNSUPPORTED, 2,
                     "sensor 'perspective': spectral response functions ('srf') are not modelled: pbdr is an RGB "
                     "renderer");
    check_load_error(ctx, "<scene version='3.0.0'>\n<sensor type='radiancemeter'/></scene>", PBDR_ERROR_UNSUPPORTED, 2,
                     "sensor 'radiancemeter': unsupported sensor type (supported: perspective, thinlens, orthographic)");
    pbdr_context_release(ctx);
}

/* ------------------------------------------------------------- samplers */

static int loaded_spp(pbdr_context *ctx, const char *sampler, int requested)
{
    char xml[1024];
    snprintf(xml, sizeof xml,
             "<scene version='3.0.0'><sensor type='perspective'><sampler type='%s'><integer name='sample_count' "
             "value='%d'/></sampler>" FILM_24x16 "</sensor></scene>",
             sampler, requested);
    pbdr_scene *sc = load(ctx, xml);
    int spp = sc->sensors[0].spp;
    pbdr_scene_release(sc);
    return spp;
}

TEST(lights_sampler_sample_counts)
{
    /* Each sampler's set_sample_count: stratified the next square;
     * multijitter floor(sqrt(n)) rows of ceil(n / rows); orthogonal the
     * square of the next prime (from 2); ldsampler the square of the next
     * power of two (from 2). */
    static const struct {
        const char *sampler;
        int requested, taken;
    } cases[] = {
        {"independent", 5, 5},  {"stratified", 1, 1},   {"stratified", 5, 9},    {"stratified", 16, 16},
        {"stratified", 17, 25}, {"multijitter", 1, 1},  {"multijitter", 3, 3},   {"multijitter", 5, 6},
        {"multijitter", 10, 12}, {"multijitter", 17, 20}, {"orthogonal", 1, 4},  {"orthogonal", 5, 9},
        {"orthogonal", 10, 25}, {"orthogonal", 26, 49}, {"orthogonal", 50, 121}, {"ldsampler", 1, 4},
        {"ldsampler", 4, 4},    {"ldsampler", 5, 16},   {"ldsampler", 17, 64},   {"ldsampler", 65, 256},
    };
    pbdr_context *ctx = test_context(1);
    for (size_t i = 0; i < sizeof cases / sizeof *cases; i++) {
        int got = loaded_spp(ctx, cases[i].sampler, cases[i].requested);
        CHECK_MSG(got == cases[i].taken, "%s with %d samples takes %d, not %d", cases[i].sampler, cases[i].requested, got,
                  cases[i].taken);
    }
    /* A render's spp is rounded the same way (Integrator::render calls
     * set_sample_count): 5 samples of a stratified sampler are 9. */
    pbdr_scene *sc = load(ctx, "<scene version='3.0.0'><sensor type='perspective'><sampler type='stratified'>"
                               "<boolean name='jitter' value='false'/><integer name='seed' value='3'/></sampler>"
                               FILM_24x16 "</sensor></scene>");
    pbdr_render_options ro;
    pbdr_render_options_init(&ro);
    ro.spp = 5;
    pbdr_image *img = NULL;
    pbdr_render_stats stats = {.size = sizeof stats};
    REQUIRE_OK(ctx, pbdr_render(ctx, sc, &ro, &img, &stats));
    CHECK_MSG(stats.samples == 24 * 16 * 9, "%llu samples", (unsigned long long)stats.samples);
    pbdr_image_release(img);
    pbdr_scene_release(sc);
    /* orthogonal's strength, and every sampler's seed, are parameters;
     * independent has no jitter. */
    sc = load(ctx, "<scene version='3.0.0'><sensor type='perspective'><sampler type='orthogonal'>"
                   "<integer name='strength' value='3'/><integer name='sample_count' value='9'/></sampler>" FILM_24x16
                   "</sensor></scene>");
    CHECK(sc->sensors[0].spp == 9 && sc->sensors[0].sampler == SAMPLER_ORTHOGONAL);
    pbdr_scene_release(sc);
    check_load_error(ctx,
                     "<scene version='3.0.0'><sensor type='perspective'>\n<sampler type='independent'>\n"
                     "<boolean name='jitter' value='false'/></sampler>" FILM_24x16 "</sensor></scene>",
                     PBDR_ERROR_UNSUPPORTED, 3, "sampler 'independent' has no parameter 'jitter'");
    check_load_error(ctx,
                     "<scene version='3.0.0'><sensor type='perspective'>\n<sampler type='sobol'/>" FILM_24x16
                     "</sensor></scene>",
                     PBDR_ERROR_UNSUPPORTED, 2,
                     "sampler 'sobol': unsupported sampler (supported: independent, stratified, multijitter, "
                     "orthogonal, ldsampler)");
    pbdr_context_release(ctx);
}

TEST(lights_sampler_at_the_top_level)
{
    /* Declared in <scene> and referenced by a sensor, a sampler is that
     * sensor's; unreferenced, it changes nothing (Mitsuba's Scene keeps it as
     * a child and sensors default to independent with 4 samples), though its
     * parameters are still checked. */
    pbdr_context *ctx = test_context(1);
    pbdr_scene *sc = load(ctx, "<scene version='3.0.0'><sampler type='ldsampler' id='s'>"
                               "<integer name='sample_count' value='10'/></sampler>"
                               "<sensor type='perspective'><ref id='s'/>" FILM_24x16 "</sensor>"
                               "<sensor type='perspective'>" FILM_24x16 "</sensor></scene>");
    CHECK(sc->sensors[0].spp == 16 && sc->sensors[0].sampler == SAMPLER_LDSAMPLER);
    CHECK(sc->sensors[1].spp == 4 && sc->sensors[1].sampler == SAMPLER_INDEPENDENT);
    pbdr_scene_release(sc);
    check_load_error(ctx,
                     "<scene version='3.0.0'>\n<sampler type='stratified'>\n<integer name='sample_count' value='0'/>"
                     "</sampler></scene>",
                     PBDR_ERROR_PARSE, 2, "sampler 'stratified': sample_count 0 is out of range (1 .. 2^24)");
    check_load_error(ctx,
                     "<scene version='3.0.0'><sampler type='independent' id='s'/>\n<sensor type='perspective'>"
                     "<ref id='s'/><sampler type='independent'/>" FILM_24x16 "</sensor></scene>",
                     PBDR_ERROR_PARSE, 2, "a sensor takes one sampler");
    pbdr_context_release(ctx);
}

/* ---------------------------------------------------------- integrators */

/* Block means of a render over two seeds, with standard errors from the
 * seeds' per-pixel differences (var(x_p) ~ (x1 - x2)^2 / 2, pixels
 * independent): bs x bs blocks, channels interleaved. */
typedef struct block_stats {
    int nx, ny;
    double mean[64 * 3], se[64 * 3];
} block_stats;

static block_stats render_blocks(pbdr_context *ctx, pbdr_scene *sc, int spp, int bs, unsigned long long seed)
{
    pbdr_image *a = render(ctx, sc, spp, seed), *b = render(ctx, sc, spp, seed + 1000);
    int w = pbdr_image_width(a), h = pbdr_image_height(a);
    block_stats r;
    memset(&r, 0, sizeof r);
    r.nx = w / bs, r.ny = h / bs;
    const float *da = pbdr_image_data(a), *db = pbdr_image_data(b);
    for (int by = 0; by < r.ny; by++)
        for (int bx = 0; bx < r.nx; bx++)
            for (int c = 0; c < 3; c++) {
                double s = 0, v = 0;
                for (int y = by * bs; y < (by + 1) * bs; y++)
                    for (int x = bx * bs; x < (bx + 1) * bs; x++) {
                        double x1 = da[3 * (y * w + x) + c], x2 = db[3 * (y * w + x) + c];
                        s += 0.5 * (x1 + x2);
                        v += 0.25 * (x1 - x2) * (x1 - x2); /* var of the two-seed mean, per pixel */
                    }
                int n = bs * bs, k = 3 * (by * r.nx + bx) + c;
                r.mean[k] = s / n;
                r.se[k] = sqrt(v) / n;
            }
    pbdr_image_release(a);
    pbdr_image_release(b);
    return r;
}

/* Every block of a equals scale * b within 4.5 combined standard errors
 * (plus 1e-5 for blocks both estimators render exactly), and the blocks'
 * mean z^2 is that of noise. */
static void check_blocks(const char *what, const block_stats *a, const block_stats *b, double scale)
{
    double z2 = 0, worst = 0;
    int n = 3 * a->nx * a->ny;
    for (int k = 0; k < n; k++) {
        double se = sqrt(a->se[k] * a->se[k] + scale * scale * b->se[k] * b->se[k]) + 1e-5;
        double z = (a->mean[k] - scale * b->mean[k]) / se;
        z2 += z * z;
        worst = fmax(worst, fabs(z));
        CHECK_MSG(fabs(z) <= 4.5, "%s: block %d channel %d: %.6g vs %.6g (se %.2g)", what, k / 3, k % 3, a->mean[k],
                  scale * b->mean[k], se);
    }
    printf("    %-52s mean z^2 %.2f over %d blocks, largest |z| %.2f\n", what, z2 / n, n, worst);
    check_mean_z2(what, z2 / n, n, 0.2);
}

/* A diffuse floor under a rectangular area light (and its black BSDF), a
 * mirror plate leaning over the floor (Dirac reflections of the light). */
static const char *direct_scene(const char *integrator, int with_mirror)
{
    static char xml[4096];
    snprintf(xml, sizeof xml,
             "<scene version='3.0.0'>%s"
             "<sensor type='perspective'><float name='fov' value='45'/>"
             "<transform name='to_world'><lookat origin='0,3,4' target='0,0,0' up='0,1,0'/></transform>"
             "<film type='hdrfilm'><integer name='width' value='32'/><integer name='height' value='32'/>"
             "<rfilter type='box'/></film></sensor>"
             "<shape type='rectangle'><transform name='to_world'><scale value='3'/><rotate x='1' angle='-90'/>"
             "</transform><bsdf type='diffuse'><rgb name='reflectance' value='0.2, 0.5, 0.8'/></bsdf></shape>"
             "<shape type='rectangle'><transform name='to_world'><scale value='0.6'/><rotate x='1' angle='90'/>"
             "<translate y='1.5'/></transform><bsdf type='diffuse'><rgb name='reflectance' value='0'/></bsdf>"
             "<emitter type='area'><rgb name='radiance' value='4, 3, 2'/></emitter></shape>%s"
             "</scene>",
             integrator,
             with_mirror ? "<shape type='rectangle'><transform name='to_world'><scale value='0.5'/>"
                           "<rotate x='1' angle='-60'/><translate x='0.8' y='0.4'/></transform>"
                           "<bsdf type='conductor'/></shape>"
                         : "");
    return xml;
}

TEST(lights_direct_integrator_expectation)
{
    /* direct.cpp estimates the emitters seen directly plus one bounce of
     * direct light, combining emitter_samples and bsdf_samples by MIS with
     * fractions e / (e + b), b / (e + b): its expectation is `path` at
     * max_depth 2 for any counts, except that bsdf_samples = 0 loses what only
     * BSDF sampling can find (Dirac reflections: no mirror then). */
    pbdr_context *ctx = test_context(0);
    pbdr_scene *sc = load(ctx, direct_scene("<integrator type='path'><integer name='max_depth' value='2'/></integrator>", 1));
    block_stats path = render_blocks(ctx, sc, 64, 8, 1);
    pbdr_scene_release(sc);
    static const char *const variants[] = {"<integrator type='direct'/>",
                                           "<integrator type='direct'><integer name='emitter_samples' value='0'/>"
                                           "</integrator>",
                                           "<integrator type='direct'><integer name='emitter_samples' value='3'/>"
                                           "<integer name='bsdf_samples' value='2'/></integrator>",
                                           "<integrator type='direct'><integer name='shading_samples' value='4'/>"
                                           "</integrator>"};
    for (size_t i = 0; i < sizeof variants / sizeof *variants; i++) {
        sc = load(ctx, direct_scene(variants[i], 1));
        CHECK(sc->integrator.type == INTEGRATOR_DIRECT && sc->integrator.max_depth == 2);
        block_stats d = render_blocks(ctx, sc, 64, 8, 10 + i);
        check_blocks(variants[i] + 12, &d, &path, 1.0);
        pbdr_scene_release(sc);
    }
    sc = load(ctx, direct_scene("<integrator type='path'><integer name='max_depth' value='2'/></integrator>", 0));
    path = render_blocks(ctx, sc, 64, 8, 3);
    pbdr_scene_release(sc);
    sc = load(ctx, direct_scene("<integrator type='direct'><integer name='bsdf_samples' value='0'/></integrator>", 0));
    block_stats d = render_blocks(ctx, sc, 64, 8, 20);
    check_blocks("bsdf_samples 0, no mirror", &d, &path, 1.0);
    pbdr_scene_release(sc);
    pbdr_context_release(ctx);
}

/* A floor lit by a point light only. */
static const char *point_scene(const char *integrator)
{
    static char xml[4096];
    snprintf(xml, sizeof xml,
             "<scene version='3.0.0'>%s"
             "<sensor type='perspective'><float name='fov' value='45'/>"
             "<transform name='to_world'><lookat origin='0,3,4' target='0,0,0' up='0,1,0'/></transform>"
             "<film type='hdrfilm'><integer name='width' value='16'/><integer name='height' value='16'/>"
             "<rfilter type='box'/></film></sensor>"
             "<shape type='rectangle'><transform name='to_world'><scale value='3'/><rotate x='1' angle='-90'/>"
             "</transform><bsdf type='diffuse'><rgb name='reflectance' value='0.5'/></bsdf></shape>"
             "<emitter type='point'><point name='position' x='0.3' y='1.2' z='0.2'/>"
             "<rgb name='intensity' value='2, 3, 4'/></emitter></scene>",
             integrator);
    return xml;
}

TEST(lights_direct_integrator_delta_lights)
{
    /* direct.cpp gives a delta light's sample MIS weight 1 in each of its
     * emitter_samples samples (not 1 / emitter_samples): with 3 of them a
     * point light counts 3 times, with 0 it is not seen at all. */
    pbdr_context *ctx = test_context(0);
    pbdr_scene *sc = load(ctx, point_scene("<integrator type='path'><integer name='max_depth' value='2'/></integrator>"));
    block_stats path = render_blocks(ctx, sc, 64, 4, 1);
    pbdr_scene_release(sc);
    sc = load(ctx, point_scene("<integrator type='direct'><integer name='emitter_samples' value='3'/></integrator>"));
    block_stats d = render_blocks(ctx, sc, 64, 4, 5);
    check_blocks("direct, 3 emitter samples: 3 x path", &d, &path, 3.0);
    pbdr_scene_release(sc);
    sc = load(ctx, point_scene("<integrator type='direct'><integer name='emitter_samples' value='0'/>"
                               "<integer name='bsdf_samples' value='2'/></integrator>"));
    pbdr_image *img = render(ctx, sc, 8, 1);
    double sum = 0;
    for (int i = 0; i < 16 * 16 * 3; i++)
        sum += fabs(pbdr_image_data(img)[i]);
    CHECK_MSG(sum == 0.0, "a point light seen without emitter samples: %g", sum);
    pbdr_image_release(img);
    pbdr_scene_release(sc);
    pbdr_context_release(ctx);
}

/* A wall lit by a point light beside the camera's line of sight, and (with
 * emitter) a black emitting card between the camera and the wall, facing the
 * camera (it neither lights nor shadows the wall). */
static const char *card_scene(const char *integrator, int with_card)
{
    static char xml[4096];
    snprintf(xml, sizeof xml,
             "<scene version='3.0.0'>%s"
             "<sensor type='perspective'><float name='fov' value='40'/>"
             "<transform name='to_world'><lookat origin='0,0,0' target='0,0,1' up='0,1,0'/></transform>"
             "<film type='hdrfilm'><integer name='width' value='16'/><integer name='height' value='16'/>"
             "<rfilter type='box'/></film></sensor>"
             "<shape type='rectangle'><transform name='to_world'><scale value='4'/><rotate y='1' angle='180'/>"
             "<translate z='4'/></transform><bsdf type='diffuse'><rgb name='reflectance' value='0.5'/></bsdf></shape>"
             "<emitter type='point'><point name='position' x='3' y='0' z='2'/><rgb name='intensity' value='20'/>"
             "</emitter>%s</scene>",
             integrator,
             with_card ? "<shape type='rectangle'><transform name='to_world'><scale value='0.5'/>"
                         "<rotate y='1' angle='180'/><translate z='2'/></transform>"
                         "<bsdf type='diffuse'><rgb name='reflectance' value='0'/></bsdf>"
                         "<emitter type='area'><rgb name='radiance' value='7'/></emitter></shape>"
                       : "");
    return xml;
}

TEST(lights_direct_hide_emitters_looks_through_them)
{
    /* direct.cpp's hide_emitters skips emitting shapes along the camera ray
     * (Integrator::skip_area_emitters): the card's pixels show the wall
     * behind it, as if the card were not there. path's hide_emitters only
     * hides the emission: they show the card's black BSDF. */
    pbdr_context *ctx = test_context(0);
    pbdr_scene *sc = load(ctx, card_scene("<integrator type='direct'/>", 0));
    block_stats bare = render_blocks(ctx, sc, 16, 4, 1);
    pbdr_scene_release(sc);
    sc = load(ctx, card_scene("<integrator type='direct'><boolean name='hide_emitters' value='true'/></integrator>", 1));
    block_stats hidden = render_blocks(ctx, sc, 16, 4, 7);
    check_blocks("direct, hide_emitters: the card is not seen", &hidden, &bare, 1.0);
    pbdr_scene_release(sc);
    sc = load(ctx, card_scene("<integrator type='path'><boolean name='hide_emitters' value='true'/>"
                              "<integer name='max_depth' value='2'/></integrator>", 1));
    pbdr_image *img = render(ctx, sc, 16, 1);
    const float *d = pbdr_image_data(img);
    CHECK_MSG(d[3 * (8 * 16 + 8)] == 0.f && bare.mean[3 * (2 * 4 + 2)] > 0.01,
              "path, hide_emitters: the card's pixel is %g (the wall: %g)", d[3 * (8 * 16 + 8)],
              bare.mean[3 * (2 * 4 + 2)]);
    pbdr_image_release(img);
    pbdr_scene_release(sc);
    pbdr_context_release(ctx);
}

/* The image of a scene with the given integrator element. */
static pbdr_image *render_with(pbdr_context *ctx, const char *integrator, const char *rest)
{
    char xml[8192];
    snprintf(xml, sizeof xml, "<scene version='3.0.0'>%s%s</scene>", integrator, rest);
    pbdr_scene *sc = load(ctx, xml);
    pbdr_image *img = render(ctx, sc, 8, 5);
    pbdr_scene_release(sc);
    return img;
}

static int same_image(pbdr_image *a, pbdr_image *b)
{
    size_t n = (size_t)pbdr_image_width(a) * pbdr_image_height(a) * pbdr_image_channels(a);
    return pbdr_image_width(a) == pbdr_image_width(b) && pbdr_image_height(a) == pbdr_image_height(b) &&
           memcmp(pbdr_image_data(a), pbdr_image_data(b), n * sizeof(float)) == 0;
}

TEST(lights_wrapping_integrators_render_the_nested_one)
{
    /* moment and aov (without AOVs) only wrap a nested integrator: their
     * image is the nested one's. volpathmis has volpath's expectation, the
     * particle tracer path's at the same max_depth (Mitsuba's reference for
     * various_emitters/test_various_emitters_ptracer.xml is rendered with
     * path): pbdr renders them with those, bitwise the same images. A medium
     * tells volpath from path. */
    const char *rest = "<sensor type='perspective'><transform name='to_world'><lookat origin='0,0,3' target='0,0,0' "
                       "up='0,1,0'/></transform><film type='hdrfilm'><integer name='width' value='12'/>"
                       "<integer name='height' value='12'/></film></sensor>"
                       "<emitter type='constant'/><shape type='sphere'><bsdf type='null'/>"
                       "<medium type='homogeneous' name='interior'><float name='sigma_t' value='2'/></medium></shape>"
                       "<shape type='rectangle'><transform name='to_world'><translate z='-2'/></transform></shape>";
    pbdr_context *ctx = test_context(0);
    pbdr_image *path = render_with(ctx, "<integrator type='path'><integer name='max_depth' value='3'/></integrator>", rest);
    pbdr_image *vol = render_with(ctx, "<integrator type='volpath'><integer name='max_depth' value='3'/></integrator>", rest);
    CHECK(!same_image(path, vol));
    struct {
        const char *integrator;
        pbdr_image *same_as;
    } cases[] = {
        {"<integrator type='moment'><integrator type='path'><integer name='max_depth' value='3'/></integrator>"
         "</integrator>", path},
        {"<integrator type='aov'><string name='aovs' value=''/><integrator type='volpath' name='inner'>"
         "<integer name='max_depth' value='3'/></integrator></integrator>", vol},
        {"<integrator type='ptracer'><integer name='max_depth' value='3'/><integer name='samples_per_pass' value='4'/>"
         "</integrator>", path},
        {"<integrator type='volpathmis'><integer name='max_depth' value='3'/>"
         "<boolean name='use_spectral_mis' value='false'/></integrator>", vol},
        {"<integrator type='moment'><integrator type='moment'><integrator type='volpathmis'>"
         "<integer name='max_depth' value='3'/><integer name='block_size' value='16'/></integrator></integrator>"
         "</integrator>", vol},
    };
    for (size_t i = 0; i < sizeof cases / sizeof *cases; i++) {
        pbdr_image *img = render_with(ctx, cases[i].integrator, rest);
        CHECK_MSG(same_image(img, cases[i].same_as), "%s renders a different image", cases[i].integrator);
        pbdr_image_release(img);
    }
    pbdr_image_release(path);
    pbdr_image_release(vol);
    pbdr_context_release(ctx);
}

/* Mitsuba's differentiable integrators render as their primal ones, at
 * ADIntegrator's default max_depth 6 (bitwise the same images); their
 * projective-sampling settings are read and change nothing. */
TEST(lights_differentiable_integrators_render_as_their_primal)
{
    const char *rest = "<sensor type='perspective'><transform name='to_world'><lookat origin='0,0,3' target='0,0,0' "
                       "up='0,1,0'/></transform><film type='hdrfilm'><integer name='width' value='12'/>"
                       "<integer name='height' value='12'/></film></sensor>"
                       "<emitter type='constant'/><shape type='sphere'><bsdf type='null'/>"
                       "<medium type='homogeneous' name='interior'><float name='sigma_t' value='2'/></medium></shape>"
                       "<shape type='rectangle'><transform name='to_world'><translate z='-2'/></transform></shape>";
    pbdr_context *ctx = test_context(0);
    pbdr_image *path6 = render_with(ctx, "<integrator type='path'><integer name='max_depth' value='6'/></integrator>",
                                    rest);
    pbdr_image *path3 = render_with(ctx, "<integrator type='path'><integer name='max_depth' value='3'/></integrator>",
                                    rest);
    pbdr_image *vol6 = render_with(ctx, "<integrator type='volpath'><integer name='max_depth' value='6'/></integrator>",
                                   rest);
    pbdr_image *direct = render_with(ctx, "<integrator type='direct'/>", rest);
    CHECK(!same_image(path6, path3) && !same_image(path6, vol6));
    struct {
        const char *integrator;
        pbdr_image *same_as;
    } cases[] = {
        {"<integrator type='prb'/>", path6},
        {"<integrator type='prb_basic'><integer name='rr_depth' value='5'/></integrator>", path6},
        {"<integrator type='prb'><integer name='max_depth' value='3'/></integrator>", path3},
        {"<integrator type='prb_projective'><integer name='sppc' value='8'/><integer name='sppp' value='4'/>"
         "<string name='guiding' value='grid'/><boolean name='guiding_proj' value='false'/>"
         "<string name='project_seed' value='bsdf'/></integrator>", path6},
        {"<integrator type='prbvolpath'/>", vol6},
        {"<integrator type='direct_projective'><integer name='sppi' value='2'/></integrator>", direct},
    };
    for (size_t i = 0; i < sizeof cases / sizeof *cases; i++) {
        pbdr_image *img = render_with(ctx, cases[i].integrator, rest);
        CHECK_MSG(same_image(img, cases[i].same_as), "%s renders a different image", cases[i].integrator);
        pbdr_image_release(img);
    }
    char xml[4096];
    snprintf(xml, sizeof xml, "<scene version='3.0.0'><integrator type='prb_projective'>"
                              "<string name='guiding' value='kdtree'/></integrator>%s</scene>", rest);
    pbdr_scene *sc = NULL;
    CHECK(pbdr_scene_load_string(ctx, xml, test_tmpdir(), NULL, &sc) != PBDR_OK);
    CHECK_MSG(strstr(pbdr_last_error(ctx), "parameter 'guiding' must be one of 'none', 'grid', 'octree', not 'kdtree'"),
              "%s", pbdr_last_error(ctx));
    pbdr_image_release(path6);
    pbdr_image_release(path3);
    pbdr_image_release(vol6);
    pbdr_image_release(direct);
    pbdr_context_release(ctx);
}

TEST(lights_integrator_errors)
{
    pbdr_context *ctx = test_context(1);
    check_load_error(ctx,
                     "<scene version='3.0.0'>\n<integrator type='aov'><string name='aovs' value='dd.y:depth,nn:sh_normal'/>"
                     "<integrator type='path'/></integrator></scene>",
                     PBDR_ERROR_UNSUPPORTED, 2,
                     "integrator 'aov': pbdr writes the nested integrator's image only, not the AOV channels "
                     "'dd.y:depth,nn:sh_normal'");
    check_load_error(ctx,
                     "<scene version='3.0.0'>\n<integrator type='aov'><integrator type='path'/></integrator></scene>",
                     PBDR_ERROR_PARSE, 2, "integrator 'aov': the parameter 'aovs' is required");
    check_load_error(ctx,
                     "<scene version='3.0.0'><integrator type='moment'><integrator type='path'/>\n"
                     "<integrator type='direct'/></integrator></scene>",
                     PBDR_ERROR_UNSUPPORTED, 2,
                     "integrator 'moment': more than one nested integrator (the others would only fill extra "
                     "channels, which pbdr does not write)");
    check_load_error(ctx, "<scene version='3.0.0'>\n<integrator type='moment'/></scene>", PBDR_ERROR_PARSE, 2,
                     "integrator 'moment': a nested integrator is required");
    check_load_error(ctx,
                     "<scene version='3.0.0'>\n<integrator type='direct'>\n<integer name='max_depth' value='3'/>"
                     "</integrator></scene>",
                     PBDR_ERROR_UNSUPPORTED, 3, "integrator 'direct' has no parameter 'max_depth'");
    check_load_error(ctx,
                     "<scene version='3.0.0'>\n<integrator type='direct'><integer name='emitter_samples' value='0'/>"
                     "<integer name='bsdf_samples' value='0'/></integrator></scene>",
                     PBDR_ERROR_PARSE, 2, "integrator 'direct': at least one emitter or BSDF sample is needed");
    check_load_error(ctx,
                     "<scene version='3.0.0'>\n<integrator type='direct'><integer name='shading_samples' value='2'/>"
                     "<integer name='bsdf_samples' value='1'/></integrator></scene>",
                     PBDR_ERROR_PARSE, 2,
                     "integrator 'direct': give either 'shading_samples' or 'emitter_samples' / 'bsdf_samples'");
    check_load_error(ctx,
                     "<scene version='3.0.0'>\n<integrator type='path'><float name='timeout' value='10'/></integrator>"
                     "</scene>",
                     PBDR_ERROR_UNSUPPORTED, 2, "integrator 'path': 'timeout' is not supported: pbdr renders every sample");
    check_load_error(ctx, "<scene version='3.0.0'>\n<integrator type='stokes'><integrator type='path'/></integrator>"
                          "</scene>",
                     PBDR_ERROR_UNSUPPORTED, 2,
                     "integrator 'stokes': polarisation is not modelled: pbdr is an RGB renderer (this plugin needs "
                     "Mitsuba's polarized variants)");
    check_load_error(ctx,
                     "<scene version='3.0.0'><shape type='sphere'>\n<bsdf type='polarizer'/></shape></scene>",
                     PBDR_ERROR_UNSUPPORTED, 2,
                     "bsdf 'polarizer': polarisation is not modelled: pbdr is an RGB renderer (this plugin needs "
                     "Mitsuba's polarized variants)");
    check_load_error(ctx,
                     "<scene version='3.0.0'><bsdf type='twosided' id='m'>\n<bsdf type='measured_polarized'/></bsdf>"
                     "</scene>",
                     PBDR_ERROR_UNSUPPORTED, 2,
                     "bsdf 'measured_polarized': polarisation is not modelled: pbdr is an RGB renderer (this plugin "
                     "needs Mitsuba's polarized variants)");
    check_load_error(ctx,
                     "<scene version='3.0.0'><sensor type='perspective'>\n<film type='specfilm'/></sensor></scene>",
                     PBDR_ERROR_UNSUPPORTED, 2,
                     "film 'specfilm': spectral films are not modelled: pbdr is an RGB renderer (this plugin needs "
                     "Mitsuba's spectral variants)");
    pbdr_context_release(ctx);
}

/* ---------------------------------------------------------------- media */

/* An orthographic camera looking down -z at x, y in [-1, 2] (film 30 x 30:
 * pixel (px, py) covers x in -1 + [px, px + 1] / 10, y in 2 - [py + 1, py] / 10),
 * a unit environment, and a null-bounded box x, y in [-2, 3], z in [-1, 2]
 * holding a purely absorbing heterogeneous medium. */
static const char *slab_scene(const char *sigma_t)
{
    static char xml[4096];
    snprintf(xml, sizeof xml,
             "<scene version='3.0.0'><integrator type='volpath'/>"
             "<sensor type='orthographic'><transform name='to_world'><scale x='1.5' y='1.5'/>"
             "<lookat origin='0.5, 0.5, 5' target='0.5, 0.5, 0' up='0, 1, 0'/></transform>"
             "<film type='hdrfilm'><integer name='width' value='30'/><integer name='height' value='30'/>"
             "<rfilter type='box'/></film></sensor>"
             "<emitter type='constant'/>"
             "<shape type='cube'><transform name='to_world'><scale x='2.5' y='2.5' z='1.5'/>"
             "<translate x='0.5' y='0.5' z='0.5'/></transform><bsdf type='null'/>"
             "<medium type='heterogeneous' name='interior' id='smoke'>%s<float name='albedo' value='0'/></medium>"
             "</shape></scene>",
             sigma_t);
    return xml;
}

/* Transmittance along z through the medium at (x, y). */
typedef double (*transmittance_fn)(const void *user, double x, double y);

/* Each pixel's value is the probability that a ray through it crosses the
 * medium unscattered (albedo 0: a real collision ends the path): the mean
 * of T over the pixel, a Bernoulli of that mean per sample. */
static void check_slab(const char *what, pbdr_image *img, transmittance_fn T, const void *user, int spp)
{
    const float *d = pbdr_image_data(img);
    double z2 = 0, worst = 0;
    int n = 0;
    for (int py = 0; py < 30; py++)
        for (int px = 0; px < 30; px++) {
            double s = 0;
            const int k = 40;
            for (int j = 0; j < k; j++)
                for (int i = 0; i < k; i++)
                    s += T(user, -1.0 + (px + (i + 0.5) / k) / 10.0, 2.0 - (py + (j + 0.5) / k) / 10.0);
            double p = s / (k * k), got = d[3 * (py * 30 + px) + 1];
            double sd = sqrt(p * (1 - p) / spp) + 1e-5;
            double z = (got - p) / sd;
            if (p < 1 - 1e-9) {
                z2 += z * z;
                n++;
            }
            worst = fmax(worst, fabs(z));
            CHECK_MSG(fabs(z) <= 5.0, "%s: pixel (%d, %d): %.5g, expected %.5g (sd %.2g)", what, px, py, got, p, sd);
        }
    printf("    %-48s %d pixels in the medium: mean z^2 %.2f, largest |z| %.2f\n", what, n, n ? z2 / n : 0, worst);
    CHECK(n > 30);
    check_mean_z2(what, z2 / n, n, 0.0);
}

typedef struct two_voxels {
    double a, b; /* density of voxel 0 (x < 1/2) and 1 */
    int repeat;  /* wrap_mode repeat (else clamp or mirror, the same for two voxels) */
} two_voxels;

/* gridvolume.cpp: voxel centres at x = 1/4, 3/4 of the unit cube; between
 * them trilinear; towards the faces the wrap mode (clamp / mirror: the edge
 * voxel; repeat: the opposite voxel, one voxel out); outside the cube's box
 * nothing (the medium only sees its density volume's bounding box). */
static double two_voxel_transmittance(const void *user, double x, double y)
{
    const two_voxels *v = user;
    if (x < 0 || x > 1 || y < 0 || y > 1)
        return 1.0;
    double s;
    if (x < 0.25)
        s = v->repeat ? v->b + (v->a - v->b) * (x + 0.25) / 0.5 : v->a;
    else if (x > 0.75)
        s = v->repeat ? v->b + (v->a - v->b) * (x - 0.75) / 0.5 : v->b;
    else
        s = v->a + (v->b - v->a) * (x - 0.25) / 0.5;
    return exp(-s); /* z runs through the cube for length 1 */
}

typedef struct const_cube {
    double sigma, lo, hi; /* density in the box [lo, hi]^3 */
} const_cube;

static double const_cube_transmittance(const void *user, double x, double y)
{
    const const_cube *c = user;
    return x >= c->lo && x <= c->hi && y >= c->lo && y <= c->hi ? exp(-c->sigma * (c->hi - c->lo)) : 1.0;
}

TEST(lights_medium_density_is_zero_outside_its_volume)
{
    /* A box of medium three times the size of its grid: the density is
     * the grid's only inside the grid's cube, whatever the wrap mode (which
     * applies between the outer voxel centres and the cube's faces), 0
     * beyond it (clamping to the edge voxels everywhere would make every ray
     * through the box, not only those through the cube, lose light). */
    pbdr_context *ctx = test_context(0);
    const float voxels[2] = {1.5f, 0.5f};
    write_vol(ctx, "two.vol", 2, 1, 1, voxels);
    static const char *const modes[] = {"", "<string name='wrap_mode' value='clamp'/>",
                                        "<string name='wrap_mode' value='mirror'/>",
                                        "<string name='wrap_mode' value='repeat'/>"};
    for (int m = 0; m < 4; m++) {
        char sigma[512];
        snprintf(sigma, sizeof sigma,
                 "<volume type='gridvolume' name='sigma_t'><string name='filename' value='two.vol'/>%s</volume>",
                 modes[m]);
        pbdr_scene *sc = load(ctx, slab_scene(sigma));
        two_voxels v = {1.5, 0.5, m == 3};
        pbdr_image *img = render(ctx, sc, 256, 1 + m);
        char what[64];
        snprintf(what, sizeof what, "two-voxel grid, wrap mode %s", m == 0 ? "default" : (m == 1 ? "clamp" : (m == 2 ? "mirror" : "repeat")));
        check_slab(what, img, two_voxel_transmittance, &v, 256);
        pbdr_image_release(img);
        pbdr_scene_release(sc);
    }
    /* A constant extinction is a constvolume: its box is the unit cube, or
     * the cube its to_world places. */
    pbdr_scene *sc = load(ctx, slab_scene("<float name='sigma_t' value='1.2'/>"));
    const_cube c = {1.2, 0, 1};
    pbdr_image *img = render(ctx, sc, 256, 9);
    check_slab("constant sigma_t", img, const_cube_transmittance, &c, 256);
    pbdr_image_release(img);
    pbdr_scene_release(sc);
    sc = load(ctx, slab_scene("<volume type='constvolume' name='sigma_t'><float name='value' value='2'/>"
                              "<transform name='to_world'><scale value='0.5'/><translate x='0.25' y='0.25' z='0.25'/>"
                              "</transform></volume>"));
    const_cube c2 = {2, 0.25, 0.75};
    img = render(ctx, sc, 256, 10);
    check_slab("constvolume with to_world", img, const_cube_transmittance, &c2, 256);
    pbdr_image_release(img);
    pbdr_scene_release(sc);
    pbdr_context_release(ctx);
}

/* The density of sc's first medium at p. */
static double density_at(pbdr_scene *sc, vec3 p) { return medium_sigma_t(sc->media[0], p).x; }

TEST(lights_vdb_takes_wrap_mode_and_use_grid_bbox)
{
    /* The two-voxel grid as .vol and as .vdb (its transform putting the
     * voxels where the .vol has them). Given wrap_mode or use_grid_bbox, a
     * .vdb is that grid as a .vol would be: its box is the cube, placed by
     * its own transform (use_grid_bbox true) or in to_world's unit cube
     * (false), the wrap mode in the rim, nothing outside. Without them it
     * keeps OpenVDB's background (0) outside its voxels. */
    pbdr_context *ctx = test_context(1);
    const float voxels[2] = {1.5f, 0.5f};
    write_vol(ctx, "two.vol", 2, 1, 1, voxels);
    grid g;
    int res[3] = {2, 1, 1};
    REQUIRE_OK(ctx, grid_create_dense(ctx, &g, res, 1, voxels, NULL, GRID_OUTSIDE_BACKGROUND));
    mat4 itw = mat4_identity();
    itw.m[0] = 0.5, itw.m[3] = 0.25, itw.m[7] = 0.5, itw.m[11] = 0.5; /* voxel i at ((i + 1/2) / 2, 1/2, 1/2) */
    REQUIRE_OK(ctx, grid_set_transform(ctx, &g, &itw));
    REQUIRE_OK(ctx, grid_save_vdb(ctx, test_path("two.vdb"), "density", &g));
    grid_free(&g);
    const char *place = "<transform name='to_world'><scale x='2' y='3' z='1'/><translate x='-1'/></transform>";
    char xml[4][1024];
    snprintf(xml[0], sizeof xml[0], "<volume type='gridvolume' name='sigma_t'><string name='filename' value='two.vol'/>"
                                    "<string name='wrap_mode' value='repeat'/></volume>");
    snprintf(xml[1], sizeof xml[1], "<volume type='gridvolume' name='sigma_t'><string name='filename' value='two.vdb'/>"
                                    "<string name='wrap_mode' value='repeat'/>"
                                    "<boolean name='use_grid_bbox' value='true'/></volume>");
    snprintf(xml[2], sizeof xml[2], "<volume type='gridvolume' name='sigma_t'><string name='filename' value='two.vol'/>"
                                    "%s</volume>", place);
    snprintf(xml[3], sizeof xml[3], "<volume type='gridvolume' name='sigma_t'><string name='filename' value='two.vdb'/>"
                                    "<boolean name='use_grid_bbox' value='false'/>%s</volume>", place);
    rng r = rng_seed(3, 4);
    for (int pair = 0; pair < 2; pair++) {
        pbdr_scene *a = load(ctx, slab_scene(xml[2 * pair])), *b = load(ctx, slab_scene(xml[2 * pair + 1]));
        for (int i = 0; i < 2000; i++) {
            vec3 p = v3(4.f * rng_next(&r) - 1.5f, 4.f * rng_next(&r) - 1.5f, 3.f * rng_next(&r) - 1.f);
            CHECK_MSG(fabs(density_at(a, p) - density_at(b, p)) <= 1e-5, "%s: at (%g, %g, %g) %g vs .vdb %g",
                      pair ? "use_grid_bbox false" : "wrap_mode repeat", p.x, p.y, p.z, density_at(a, p),
                      density_at(b, p));
        }
        pbdr_scene_release(a);
        pbdr_scene_release(b);
    }
    /* OpenVDB semantics: x = 0.1 lies between the background (voxel -1 at
     * x = -1/4) and voxel 0 (x = 1/4): 0.7 of voxel 0. */
    pbdr_scene *sc = load(ctx, slab_scene("<volume type='gridvolume' name='sigma_t'>"
                                          "<string name='filename' value='two.vdb'/></volume>"));
    CHECK_NEAR(density_at(sc, v3(0.1f, 0.5f, 0.5f)), 0.7 * 1.5, 1e-5);
    CHECK_NEAR(density_at(sc, v3(-0.3f, 0.5f, 0.5f)), 0.0, 0.0);
    pbdr_scene_release(sc);
    /* Mitsuba's clamp in the rim, and nothing beyond the box. */
    sc = load(ctx, slab_scene("<volume type='gridvolume' name='sigma_t'><string name='filename' value='two.vdb'/>"
                              "<string name='wrap_mode' value='clamp'/></volume>"));
    CHECK_NEAR(density_at(sc, v3(0.1f, 0.5f, 0.5f)), 1.5, 1e-5);
    CHECK_NEAR(density_at(sc, v3(0.5f, 0.02f, 0.98f)), 1.0, 1e-5);
    CHECK_NEAR(density_at(sc, v3(-0.01f, 0.5f, 0.5f)), 0.0, 0.0);
    CHECK_NEAR(density_at(sc, v3(0.5f, 0.5f, 1.01f)), 0.0, 0.0);
    pbdr_scene_release(sc);
    pbdr_context_release(ctx);
}

TEST(lights_majorants_bound_a_bounded_grid)
{
    /* A grid read as zero outside its box keeps conservative majorants: on
     * random rays, every point's density is at most its segment's majorant.
     * Axis-aligned, the box lies inside the majorant cells, so the majorant
     * outside them is 0 (empty space costs no collisions); rotated, the
     * box's corners reach beyond the cells and it must stay the maximum. */
    pbdr_context *ctx = test_context(1);
    float data[6 * 5 * 7];
    rng r = rng_seed(5, 6);
    for (int i = 0; i < 6 * 5 * 7; i++)
        data[i] = 0.2f + 3.f * rng_next(&r);
    for (int rotated = 0; rotated < 2; rotated++) {
        grid g;
        int res[3] = {6, 5, 7};
        REQUIRE_OK(ctx, grid_create_dense(ctx, &g, res, 1, data, NULL, GRID_OUTSIDE_CLAMP));
        /* index -> unit cube -> world (a rotation about z by 30 degrees) */
        mat4 cube = mat4_identity(), vox = mat4_identity();
        for (int a = 0; a < 3; a++)
            vox.m[5 * a] = 1.0 / res[a], vox.m[4 * a + 3] = 0.5 / res[a];
        if (rotated) {
            double c = cos(deg(30)), s = sin(deg(30));
            cube.m[0] = c, cube.m[1] = -s, cube.m[4] = s, cube.m[5] = c;
        }
        cube.m[3] = 0.3, cube.m[7] = -0.2;
        mat4 itw = mat4_mul(&cube, &vox);
        REQUIRE_OK(ctx, grid_set_transform(ctx, &g, &itw));
        vec3 lo, hi;
        grid_unit_cube_bounds(&cube, &lo, &hi);
        REQUIRE_OK(ctx, grid_set_world_bounds(ctx, &g, lo, hi));
        majorant_grid m;
        REQUIRE_OK(ctx, majorant_grid_build(ctx, &m, &g, 2, 1.f));
        CHECK_MSG(rotated ? m.outside >= g.max_value : m.outside == 0.f, "%s: majorant outside the cells %g",
                  rotated ? "rotated" : "axis-aligned", m.outside);
        long points = 0;
        for (int ray = 0; ray < 4000; ray++) {
            vec3 o = v3(4.f * rng_next(&r) - 1.5f, 4.f * rng_next(&r) - 1.5f, 4.f * rng_next(&r) - 1.5f);
            vec3 d = vnormalize(v3(rng_next(&r) - 0.5f, rng_next(&r) - 0.5f, rng_next(&r) - 0.5f));
            majorant_iter it;
            majorant_iter_begin(&it, &m, o, d, 0.f, 6.f);
            float t0, t1, mu;
            while (majorant_iter_next(&it, &t0, &t1, &mu))
                for (int k = 0; k < 8; k++) {
                    float t = t0 + (t1 - t0) * rng_next(&r), v;
                    grid_eval(&g, vmadd(o, d, t), &v);
                    points++;
                    CHECK_MSG(v <= mu, "%s: density %g above the majorant %g", rotated ? "rotated" : "axis-aligned", v,
                              mu);
                }
        }
        CHECK_MSG(points > 20000, "%ld points", points);
        majorant_grid_free(&m);
        grid_free(&g);
    }
    pbdr_context_release(ctx);
}

TEST(lights_medium_errors)
{
    pbdr_context *ctx = test_context(1);
    const float voxels[2] = {1.5f, 0.5f};
    write_vol(ctx, "two.vol", 2, 1, 1, voxels);
    check_load_error(ctx,
                     "<scene version='3.0.0'><shape type='cube'><bsdf type='null'/>"
                     "<medium type='heterogeneous' name='interior'>\n<volume type='gridvolume' name='sigma_t'>"
                     "<string name='filename' value='two.vol'/><float name='max_value' value='1'/></volume>"
                     "</medium></shape></scene>",
                     PBDR_ERROR_PARSE, 2, "volume 'gridvolume': max_value 1 lies below the grid's largest value 1.5");
    check_load_error(ctx,
                     "<scene version='3.0.0'><shape type='cube'><bsdf type='null'/>"
                     "<medium type='heterogeneous' name='interior'>\n<volume type='constvolume' name='sigma_t'>"
                     "<transform name='to_world'><scale x='0'/></transform></volume></medium></shape></scene>",
                     PBDR_ERROR_PARSE, 2, "volume 'constvolume': 'to_world' is singular");
    check_load_error(ctx,
                     "<scene version='3.0.0'><shape type='cube'><bsdf type='null'/>"
                     "<medium type='heterogeneous' name='interior'>\n<volume type='gridvolume' name='sigma_t'>"
                     "<string name='filename' value='two.vol'/><string name='wrap_mode' value='wrap'/></volume>"
                     "</medium></shape></scene>",
                     PBDR_ERROR_UNSUPPORTED, 2,
                     "volume 'gridvolume': parameter 'wrap_mode' must be one of 'clamp', 'repeat', 'mirror', not 'wrap'");
    pbdr_context_release(ctx);
}

/* ------------------------------------------------------------- emitters */

static const char *lamp_scene(const char *declared, const char *attached)
{
    static char xml[4096];
    snprintf(xml, sizeof xml,
             "<scene version='3.0.0'>%s"
             "<sensor type='perspective'><transform name='to_world'><lookat origin='0,3,4' target='0,0,0' "
             "up='0,1,0'/></transform><film type='hdrfilm'><integer name='width' value='16'/>"
             "<integer name='height' value='16'/></film></sensor>"
             "<shape type='rectangle'><transform name='to_world'><scale value='3'/><rotate x='1' angle='-90'/>"
             "</transform></shape>"
             "<shape type='rectangle' id='panel'><transform name='to_world'><scale value='0.5'/>"
             "<rotate x='1' angle='90'/><translate y='1.5'/></transform>%s</shape></scene>",
             declared, attached);
    return xml;
}

TEST(lights_referenced_area_emitter)
{
    /* An area emitter declared in <scene> and attached by <ref> is the
     * nested one: the same image, its parameter under its id and the
     * shape's path. */
    pbdr_context *ctx = test_context(0);
    pbdr_scene *nested = load(ctx, lamp_scene("", "<emitter type='area' id='lamp'>"
                                                  "<rgb name='radiance' value='3, 2, 1'/></emitter>"));
    pbdr_scene *ref = load(ctx, lamp_scene("<emitter type='area' id='lamp'><rgb name='radiance' value='3, 2, 1'/>"
                                           "</emitter>", "<ref id='lamp'/>"));
    pbdr_image *a = render(ctx, nested, 8, 1), *b = render(ctx, ref, 8, 1);
    CHECK(same_image(a, b));
    CHECK(ref->emitter_count == 1 && ref->emitters[0]->shape == &ref->shapes[1] && ref->shapes[1].emitter);
    pbdr_param *p = NULL;
    REQUIRE_OK(ctx, pbdr_scene_find_param(ctx, ref, "lamp.radiance.value", &p));
    REQUIRE_OK(ctx, pbdr_scene_find_param(ctx, ref, "panel.emitter.radiance.value", &p));
    pbdr_image_release(a);
    pbdr_image_release(b);
    pbdr_scene_release(nested);
    pbdr_scene_release(ref);
    check_load_error(ctx, lamp_scene("\n<emitter type='area' id='lamp'/>", ""), PBDR_ERROR_PARSE, 2,
                     "emitter 'area': an area emitter must be attached to a shape: no shape references it "
                     "(<ref id=.../>)");
    check_load_error(ctx, lamp_scene("\n<emitter type='area'/>", ""), PBDR_ERROR_PARSE, 2,
                     "emitter 'area': an area emitter must be nested inside a shape, or have an id a shape references");
    check_load_error(ctx,
                     "<scene version='3.0.0'>\n<emitter type='area' id='lamp'/><shape type='sphere'><ref id='lamp'/>"
                     "</shape><shape type='disk'><ref id='lamp'/></shape></scene>",
                     PBDR_ERROR_PARSE, 2, "area emitter 'lamp' is attached to two shapes (Mitsuba allows one)");
    pbdr_context_release(ctx);
}

TEST(lights_area_emitters_point_at_their_shapes)
{
    /* Shapes live in one growing array: an area emitter on the first of
     * many shapes must point at that shape where it finally lies. */
    pbdr_context *ctx = test_context(1);
    char xml[16384] = "<scene version='3.0.0'><shape type='sphere'><emitter type='area'/></shape>";
    for (int i = 0; i < 40; i++)
        snprintf(xml + strlen(xml), sizeof xml - strlen(xml),
                 "<shape type='sphere'><point name='center' x='%d' y='0' z='0'/>%s</shape>", 3 * (i + 1),
                 i == 20 ? "<emitter type='area'/>" : "");
    strcat(xml, "</scene>");
    pbdr_scene *sc = load(ctx, xml);
    CHECK(sc->emitter_count == 2);
    CHECK(sc->emitters[0]->shape == &sc->shapes[0] && sc->emitters[1]->shape == &sc->shapes[21]);
    pbdr_scene_release(sc);
    pbdr_context_release(ctx);
}

TEST(lights_emitter_errors)
{
    pbdr_context *ctx = test_context(1);
    check_load_error(ctx, "<scene version='3.0.0'><emitter type='constant'/>\n<emitter type='constant'/></scene>",
                     PBDR_ERROR_PARSE, 2,
                     "emitter 'constant': only one environment emitter (constant or envmap) per scene, as in Mitsuba");
    check_load_error(ctx,
                     "<scene version='3.0.0'>\n<emitter type='spot'><rgb name='texture' value='0.5'/></emitter></scene>",
                     PBDR_ERROR_PARSE, 2, "emitter 'spot': 'texture' must be spatially varying (e.g. a bitmap)");
    check_load_error(ctx,
                     "<scene version='3.0.0'>\n<emitter type='spot'><float name='cutoff_angle' value='10'/>"
                     "<float name='beam_width' value='15'/></emitter></scene>",
                     PBDR_ERROR_PARSE, 2, "emitter 'spot': 'beam_width' must lie in (0, cutoff_angle]");
    float one[3] = {1, 1, 1};
    free(write_exr(ctx, "one.exr", 1, 1, one));
    check_load_error(ctx,
                     "<scene version='3.0.0'>\n<emitter type='spot'><float name='cutoff_angle' value='95'/>"
                     "<texture name='texture' type='bitmap'><string name='filename' value='one.exr'/></texture>"
                     "</emitter></scene>",
                     PBDR_ERROR_PARSE, 2, "emitter 'spot': 'cutoff_angle' must lie in (0, 90) degrees with a texture");
    check_load_error(ctx,
                     "<scene version='3.0.0'>\n<emitter type='spot'>\n<texture name='intensity' type='bitmap'>"
                     "<string name='filename' value='one.exr'/></texture></emitter></scene>",
                     PBDR_ERROR_PARSE, 2, "emitter 'spot': line 3: 'intensity' cannot be spatially varying (give a colour)");
    check_load_error(ctx, "<scene version='3.0.0'>\n<emitter type='projector'><float name='fov' value='190'/>"
                          "</emitter></scene>",
                     PBDR_ERROR_PARSE, 2, "emitter 'projector': the field of view must lie in (0, 180) degrees");
    check_load_error(ctx,
                     "<scene version='3.0.0'>\n<emitter type='point'><point name='position' x='1' y='0' z='0'/>"
                     "<transform name='to_world'><translate x='1'/></transform></emitter></scene>",
                     PBDR_ERROR_PARSE, 2, "emitter 'point': give either 'position' or 'to_world', not both");
    pbdr_context_release(ctx);
}

TEST(lights_unsupported_vertex_gradients_are_refused)
{
    /* The boundary term of vertex-position gradients projects edges through
     * a pinhole, and samples the edges meshes make, not the hard edge of a
     * spot whose beam_width equals its cutoff_angle: both are refused, not
     * returned wrong; without the boundary term the interior term is given.
     * A spot with its default falloff (beam_width 3/4 of the cutoff) is
     * differentiated (tests/test_moving.c checks it). */
    pbdr_context *ctx = test_context(0);
    static const char *const cases[][3] = {
        {"<sensor type='orthographic' id='ortho'>", "<emitter type='constant'/>",
         "sensor 'ortho': the boundary term of vertex-position gradients needs a perspective camera, not an "
         "orthographic one (leave the boundary term out to get the interior term alone)"},
        {"<sensor type='thinlens'><float name='aperture_radius' value='0.1'/>", "<emitter type='constant'/>",
         "sensor 'thinlens': the boundary term of vertex-position gradients needs a perspective camera, not a "
         "thinlens one (leave the boundary term out to get the interior term alone)"},
        {"<sensor type='perspective'>",
         "<emitter type='spot' id='s'><float name='cutoff_angle' value='25'/><float name='beam_width' value='25'/>"
         "</emitter>",
         "emitter 's': its beam_width equals its cutoff_angle, so its light has an edge that moves over a moving "
         "surface; the boundary term of vertex-position gradients does not sample it yet (leave the boundary term "
         "out to get the interior term alone)"},
        {"<sensor type='perspective'>", "<emitter type='spot' id='soft'/>", NULL},
    };
    for (int i = 0; i < 4; i++) {
        char xml[4096];
        snprintf(xml, sizeof xml,
                 "<scene version='3.0.0'>%s<transform name='to_world'><lookat origin='0,0,4' target='0,0,0' "
                 "up='0,1,0'/></transform><film type='hdrfilm'><integer name='width' value='8'/>"
                 "<integer name='height' value='8'/></film></sensor>%s"
                 "<shape type='rectangle' id='card'/></scene>",
                 cases[i][0], cases[i][1]);
        pbdr_scene *sc = load(ctx, xml);
        pbdr_param *p = NULL;
        REQUIRE_OK(ctx, pbdr_scene_find_param(ctx, sc, "card.vertex_positions", &p));
        REQUIRE_OK(ctx, pbdr_param_enable_grad(ctx, p));
        pbdr_image *dI = NULL;
        REQUIRE_OK(ctx, pbdr_image_create(ctx, 8, 8, 3, &dI));
        pbdr_adjoint_options o;
        pbdr_adjoint_options_init(&o);
        o.spp = 1;
        pbdr_status st = pbdr_adjoint(ctx, sc, &o, dI, NULL);
        if (!cases[i][2]) {
            CHECK_MSG(st == PBDR_OK, "%s: %s (%s)", cases[i][1], pbdr_status_string(st), pbdr_last_error(ctx));
        } else {
            CHECK_MSG(st == PBDR_ERROR_UNSUPPORTED && strcmp(pbdr_last_error(ctx), cases[i][2]) == 0, "%s: %s (%s)",
                      cases[i][0], pbdr_status_string(st), pbdr_last_error(ctx));
            /* without the boundary term the interior term is computed */
            o.boundary = 0;
            REQUIRE_OK(ctx, pbdr_adjoint(ctx, sc, &o, dI, NULL));
        }
        pbdr_image_release(dI);
        pbdr_scene_release(sc);
    }
    pbdr_context_release(ctx);
}

/* ------------------------------------- the data repository's test scenes */

/* A copy of one of Mitsuba's test scenes (mitsuba-data-tests/tests/scenes/
 * <dir>/<name>.xml) in the test's folder, its textures and meshes merged
 * with those of the repository's common/ folder, which the scene reaches
 * through <path value="../../../common"/>; the copy drops that line, so it
 * loads whether or not <path> is supported. Returns NULL without the shared
 * scenes. */
static const char *data_scene_copy(const char *dir, const char *name)
{
    const char *shared = test_shared_scenes();
    if (!shared)
        return NULL;
    static char xml_path[4096];
    char src[4096], cmd[16384];
    snprintf(src, sizeof src, "%s/mitsuba-data-tests", shared);
    snprintf(cmd, sizeof cmd,
             "cd '%s' && mkdir -p textures meshes && for f in '%s'/common/textures/* '%s'/tests/scenes/%s/textures/*; "
             "do [ -e \"$f\" ] && ln -sf \"$f\" textures/; done; for f in '%s'/common/meshes/* "
             "'%s'/tests/scenes/%s/meshes/*; do [ -e \"$f\" ] && ln -sf \"$f\" meshes/; done; "
             "[ -d '%s'/tests/scenes/%s/include ] && ln -sfn '%s'/tests/scenes/%s/include include; "
             "grep -v '<path value=' '%s'/tests/scenes/%s/%s.xml > '%s.xml'",
             test_tmpdir(), src, src, dir, src, src, dir, src, dir, src, dir, src, dir, name, name);
    CHECK_MSG(system(cmd) == 0, "could not copy %s/%s", dir, name);
    snprintf(xml_path, sizeof xml_path, "%s/%s.xml", test_tmpdir(), name);
    return xml_path;
}

/* Renders a data-repository scene twice (independent seeds) and compares
 * with Mitsuba's reference image: each channel's mean within 4 standard
 * errors (the renders' own, estimated from their per-pixel differences, and
 * as much again for the reference) plus 0.5%, and the mean squared
 * difference per pixel within 1.5 times the renders' own noise (the
 * references hold far more samples: a difference beyond the noise is a
 * different image). The reference's variance image is not used: it holds
 * negative values (an XYZ moment difference converted to RGB). */
static void check_data_scene(const char *dir, const char *name, const char *ref_name, int spp)
{
    const char *path = data_scene_copy(dir, name);
    if (!path)
        test_skip("../shared/scenes not present");
    pbdr_context *ctx = test_context(0);
    pbdr_scene *sc = NULL;
    pbdr_status st = pbdr_scene_load_file(ctx, path, NULL, &sc);
    /* Features other parts of issue 14 bring (includes, textures, image
     * formats, BSDFs): until they are there the scene cannot load. */
    static const char *const pending[] = {"<include> is not supported", "unsupported texture type",
                                          "not an EXR or PNG file", "unsupported BSDF type"};
    for (size_t i = 0; st != PBDR_OK && i < sizeof pending / sizeof *pending; i++)
        if (strstr(pbdr_last_error(ctx), pending[i])) {
            printf("    %s\n", pbdr_last_error(ctx));
            test_skip("the scene needs a feature pbdr does not have yet");
        }
    REQUIRE_OK(ctx, st);
    char ref_path[4096];
    snprintf(ref_path, sizeof ref_path, "%s/mitsuba-data-tests/tests/scenes/%s/refs/%s_ref_rgb.exr",
             test_shared_scenes(), dir, ref_name);
    pbdr_image *ref = NULL;
    REQUIRE_OK(ctx, pbdr_image_read(ctx, ref_path, &ref));
    pbdr_image *a = render(ctx, sc, spp, 1), *b = render(ctx, sc, spp, 2);
    int w = pbdr_image_width(ref), h = pbdr_image_height(ref), cr = pbdr_image_channels(ref);
    CHECK(pbdr_image_width(a) == w && pbdr_image_height(a) == h);
    const float *da = pbdr_image_data(a), *db = pbdr_image_data(b), *dr = pbdr_image_data(ref);
    double diff2 = 0, noise2 = 0;
    for (int c = 0; c < 3; c++) {
        double mo = 0, mr = 0, v = 0;
        for (int i = 0; i < w * h; i++) {
            double x1 = da[3 * i + c], x2 = db[3 * i + c], o = 0.5 * (x1 + x2), r = dr[cr * i + c];
            mo += o, mr += r, v += 0.25 * (x1 - x2) * (x1 - x2);
            diff2 += (o - r) * (o - r);
            noise2 += 0.25 * (x1 - x2) * (x1 - x2);
        }
        mo /= w * h, mr /= w * h;
        double se = sqrt(2.0 * v) / (w * h);
        printf("    %s channel %d: pbdr %.5f, Mitsuba %.5f (ratio %.4f, se %.2g)\n", name, c, mo, mr, mo / mr, se);
        CHECK_MSG(fabs(mo - mr) <= 4.0 * se + 0.005 * fabs(mr), "%s channel %d: mean %.5f, Mitsuba's %.5f", name, c, mo,
                  mr);
    }
    printf("    %s: mean squared difference %.3g, the renders' own noise %.3g (ratio %.2f)\n", name, diff2 / (3 * w * h),
           noise2 / (3 * w * h), diff2 / noise2);
    CHECK_MSG(diff2 <= 1.5 * noise2, "%s: the image differs beyond the noise (%.2f x)", name, diff2 / noise2);
    pbdr_image_release(a);
    pbdr_image_release(b);
    pbdr_image_release(ref);
    pbdr_scene_release(sc);
    pbdr_context_release(ctx);
}

TEST(lights_data_spot_light)
{
    check_data_scene("spot_light", "test_spot_direct", "test_spot", 256);
}

TEST(lights_data_projector)
{
    check_data_scene("projector", "test_projector_constant_direct", "test_projector_constant", 64);
    check_data_scene("projector", "test_projector_textured_direct", "test_projector_textured", 64);
}

TEST(lights_data_floating_sphere)
{
    check_data_scene("floating_sphere", "test_directional_direct", "test_directional", 64);
}

TEST(lights_data_orthographic_sensor)
{
    check_data_scene("orthographic_sensor", "test_orthographic_path", "test_orthographic", 32);
}

TEST(lights_data_various_emitters)
{
    /* Rendered with path at the ptracer's max_depth, as the reference is. */
    check_data_scene("various_emitters", "test_various_emitters_ptracer", "test_various_emitters", 32);
}

TEST(lights_data_heterogeneous_media)
{
    /* Media boxes larger than their density grids (zero density outside
     * the grid's cube), per-channel extinction, volpathmis. */
    check_data_scene("participating_media", "test_hetero_sigmat_volpath", "test_hetero_sigmat", 64);
    check_data_scene("participating_media", "test_hetero_sigmat_albedo_volpath", "test_hetero_sigmat_albedo", 64);
    check_data_scene("participating_media", "test_hetero_spectral_sigmat_volpathmis", "test_hetero_spectral_sigmat", 64);
}

TEST(lights_emitter_sampling_weight)
{
    /* sampling_weight only shares next-event samples out between emitters
     * (Mitsuba's emitter distribution): the image's expectation stays. */
    pbdr_context *ctx = test_context(0);
    const char *fmt = "<scene version='3.0.0'><integrator type='path'><integer name='max_depth' value='3'/></integrator>"
                      "<sensor type='perspective'><float name='fov' value='45'/>"
                      "<transform name='to_world'><lookat origin='0,3,4' target='0,0,0' up='0,1,0'/></transform>"
                      "<film type='hdrfilm'><integer name='width' value='16'/><integer name='height' value='16'/>"
                      "<rfilter type='box'/></film></sensor>"
                      "<shape type='rectangle'><transform name='to_world'><scale value='3'/><rotate x='1' angle='-90'/>"
                      "</transform></shape>"
                      "<shape type='rectangle'><transform name='to_world'><scale value='0.5'/><rotate x='1' angle='90'/>"
                      "<translate x='-1' y='1.5'/></transform><emitter type='area'>%s<rgb name='radiance' value='5'/>"
                      "</emitter></shape>"
                      "<emitter type='point'>%s<point name='position' x='1' y='1' z='0'/>"
                      "<rgb name='intensity' value='3'/></emitter>"
                      "<emitter type='constant'>%s<rgb name='radiance' value='0.2'/></emitter></scene>";
    char xml[4096];
    snprintf(xml, sizeof xml, fmt, "", "", "");
    pbdr_scene *sc = load(ctx, xml);
    CHECK(sc->emitter_pick.count == 0 && fabs(sc->emitters[1]->select_pdf - 1.0 / 3.0) < 1e-7);
    block_stats uniform = render_blocks(ctx, sc, 64, 4, 1);
    pbdr_scene_release(sc);
    snprintf(xml, sizeof xml, fmt, "<float name='sampling_weight' value='5'/>", "<float name='sampling_weight' value='0.5'/>",
             "<float name='sampling_weight' value='2'/>");
    sc = load(ctx, xml);
    CHECK_NEAR(sc->emitters[0]->select_pdf, 5 / 7.5, 1e-6);
    CHECK_NEAR(sc->emitters[1]->select_pdf, 0.5 / 7.5, 1e-6);
    block_stats weighted = render_blocks(ctx, sc, 64, 4, 50);
    check_blocks("sampling weights 5, 0.5, 2", &weighted, &uniform, 1.0);
    pbdr_scene_release(sc);
    check_load_error(ctx, "<scene version='3.0.0'>\n<emitter type='point'><float name='sampling_weight' value='-1'/>"
                          "</emitter></scene>",
                     PBDR_ERROR_PARSE, 2, "emitter 'point': 'sampling_weight' must be a non-negative number");
    pbdr_context_release(ctx);
}

/* Mitsuba 3 scene semantics and the renderer's estimators, each checked
 * against an answer computed here independently of pbdr: closed-form
 * irradiance (point, disk, rectangle, sphere), quadrature of an environment
 * map, geometric series of a closed emitting enclosure, furnaces of Dirac
 * BSDFs, and Mitsuba's camera, lat-long, texture and shape conventions
 * re-derived from its definitions (Transform4f::look_at and
 * perspective_projection, envmap.cpp's direction_to_uv and eval_spectrum,
 * bitmap row 0 at v = 0, rectangle uv = (p.xy + 1) / 2, sphere
 * to_world * translate(center) * scale(radius), parse_fov). */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "pbdr.h"
#include "test.h"

static const float *pixel(pbdr_image *img, int x, int y)
{
    return pbdr_image_data(img) + 3 * ((size_t)y * pbdr_image_width(img) + x);
}

/* Writes a linear RGB EXR named name into the test's temporary folder. */
static void write_exr(pbdr_context *ctx, const char *name, int w, int h, const float *rgb)
{
    char path[4096];
    snprintf(path, sizeof path, "%s/%s", test_tmpdir(), name);
    pbdr_image *img = NULL;
    REQUIRE_OK(ctx, pbdr_image_create(ctx, w, h, 3, &img));
    memcpy(pbdr_image_data(img), rgb, (size_t)w * h * 3 * sizeof(float));
    REQUIRE_OK(ctx, pbdr_image_write(ctx, img, path));
    pbdr_image_release(img);
}

static void write_text(const char *name, const char *text)
{
    char path[4096];
    snprintf(path, sizeof path, "%s/%s", test_tmpdir(), name);
    FILE *f = fopen(path, "w");
    if (!f) {
        test_fail(__FILE__, __LINE__, "cannot write %s", path);
        exit(1);
    }
    fputs(text, f);
    fclose(f);
}

/* Running mean and standard error of the mean. */
typedef struct stat_acc {
    double n, s, s2;
} stat_acc;

static void acc_add(stat_acc *a, double v)
{
    a->n += 1;
    a->s += v;
    a->s2 += v * v;
}
static double acc_mean(const stat_acc *a) { return a->n > 0 ? a->s / a->n : 0.0; }
static double acc_sem(const stat_acc *a)
{
    if (a->n < 2)
        return 0.0;
    double m = a->s / a->n;
    return sqrt(fmax(a->s2 / a->n - m * m, 0.0) / (a->n - 1));
}

typedef struct dvec {
    double x, y, z;
} dvec;

static dvec dv(double x, double y, double z) { return (dvec){x, y, z}; }
static dvec dv_add(dvec a, dvec b) { return dv(a.x + b.x, a.y + b.y, a.z + b.z); }
static dvec dv_sub(dvec a, dvec b) { return dv(a.x - b.x, a.y - b.y, a.z - b.z); }
static dvec dv_scale(dvec a, double s) { return dv(a.x * s, a.y * s, a.z * s); }
static double dv_dot(dvec a, dvec b) { return a.x * b.x + a.y * b.y + a.z * b.z; }
static dvec dv_cross(dvec a, dvec b)
{
    return dv(a.y * b.z - a.z * b.y, a.z * b.x - a.x * b.z, a.x * b.y - a.y * b.x);
}
static dvec dv_normalize(dvec a) { return dv_scale(a, 1.0 / sqrt(dv_dot(a, a))); }

/* Mitsuba's pinhole: Transform4f::look_at gives the camera frame (left =
 * normalize(up x dir), up' = dir x left, looking down +z), and
 * perspective_projection maps camera space to film fractions by
 * sx = (1 - x / (z tan_x)) / 2, sy = (1 - aspect y / (z tan_x)) / 2. */
typedef struct pinhole {
    dvec o, left, up, dir;
    double tan_x, aspect;
    int w, h;
} pinhole;

static pinhole pinhole_make(dvec origin, dvec target, dvec up, double tan_x, int w, int h)
{
    pinhole c;
    c.o = origin;
    c.dir = dv_normalize(dv_sub(target, origin));
    c.left = dv_normalize(dv_cross(up, c.dir));
    c.up = dv_cross(c.dir, c.left);
    c.tan_x = tan_x;
    c.w = w;
    c.h = h;
    c.aspect = (double)w / h;
    return c;
}

/* Unit world direction through film position (fx, fy), in pixels from the top-left. */
static dvec pinhole_dir(const pinhole *c, double fx, double fy)
{
    double lx = c->tan_x * (1.0 - 2.0 * fx / c->w);
    double ly = c->tan_x * (1.0 - 2.0 * fy / c->h) / c->aspect;
    return dv_normalize(dv_add(dv_add(dv_scale(c->left, lx), dv_scale(c->up, ly)), c->dir));
}

static double deg(double d) { return d * M_PI / 180.0; }

/* Per-pixel expectation of a function of the world direction, by a k x k
 * midpoint rule over the pixel (the box filter's footprint). */
typedef void (*radiance_fn)(const void *user, const pinhole *c, dvec d, double out[3]);

static void pixel_expectation(const pinhole *c, int px, int py, int k, radiance_fn f, const void *user,
                              double out[3])
{
    out[0] = out[1] = out[2] = 0;
    for (int j = 0; j < k; j++)
        for (int i = 0; i < k; i++) {
            double v[3];
            f(user, c, pinhole_dir(c, px + (i + 0.5) / k, py + (j + 0.5) / k), v);
            for (int ch = 0; ch < 3; ch++)
                out[ch] += v[ch] / (k * k);
        }
}

/* Residuals (render - expectation) are pure noise: checks the mean of the
 * residual over the whole image and over blocks of bs x bs pixels, per
 * channel, against z_max standard errors plus a relative slack rel of the
 * expected level (quadrature error). Returns the largest |z| seen. */
static double check_residuals(const char *what, pbdr_image *img, const pinhole *c, int k, radiance_fn f,
                              const void *user, int bs, double z_max, double rel)
{
    int w = pbdr_image_width(img), h = pbdr_image_height(img);
    double *expect = malloc((size_t)w * h * 3 * sizeof *expect);
    for (int y = 0; y < h; y++)
        for (int x = 0; x < w; x++)
            pixel_expectation(c, x, y, k, f, user, expect + 3 * ((size_t)y * w + x));
    double worst = 0;
    for (int by = -1; by < (h + bs - 1) / bs; by++)
        for (int bx = 0; bx < (by < 0 ? 1 : (w + bs - 1) / bs); bx++)
            for (int ch = 0; ch < 3; ch++) {
                /* by = -1: the whole image */
                int x0 = by < 0 ? 0 : bx * bs, y0 = by < 0 ? 0 : by * bs;
                int x1 = by < 0 ? w : x0 + bs, y1 = by < 0 ? h : y0 + bs;
                stat_acc r = {0, 0, 0}, e = {0, 0, 0};
                for (int y = y0; y < y1 && y < h; y++)
                    for (int x = x0; x < x1 && x < w; x++) {
                        double ex = expect[3 * ((size_t)y * w + x) + ch];
                        acc_add(&r, pixel(img, x, y)[ch] - ex);
                        acc_add(&e, ex);
                    }
                double slack = rel * fabs(acc_mean(&e)) + 1e-7;
                double z = fabs(acc_mean(&r)) / (acc_sem(&r) + 1e-12);
                if (fabs(acc_mean(&r)) > slack)
                    worst = fmax(worst, z);
                CHECK_MSG(fabs(acc_mean(&r)) <= z_max * acc_sem(&r) + slack,
                          "%s: block (%d,%d) channel %d: mean residual %.5g (expected level %.5g, sem %.3g, z %.1f)",
                          what, bx, by, ch, acc_mean(&r), acc_mean(&e), acc_sem(&r), z);
            }
    free(expect);
    return worst;
}

/* ---------------------------------------------- point light, inverse square */

typedef struct plane_point_light {
    double albedo, h, intensity[3];
} plane_point_light;

static void radiance_plane_point_light(const void *user, const pinhole *c, dvec d, double out[3])
{
    const plane_point_light *s = user;
    double t = -c->o.z / d.z; /* the plane z = 0 */
    double x = c->o.x + t * d.x, y = c->o.y + t * d.y;
    double r2 = x * x + y * y;
    /* E = I cos / dist^2 = I h / (h^2 + r^2)^(3/2); L = albedo / pi * E */
    for (int ch = 0; ch < 3; ch++)
        out[ch] = s->albedo / M_PI * s->intensity[ch] * s->h / pow(s->h * s->h + r2, 1.5);
}

TEST(scene_point_light_inverse_square)
{
    /* A diffuse plane z = 0 under a point light at height h, seen from
     * straight above: L(r) = a / pi * I h / (h^2 + r^2)^(3/2). A delta light
     * makes NEE deterministic, so the only noise is the sub-pixel position. */
    const plane_point_light s = {0.8, 1.0, {5.0, 2.5, 1.25}};
    const int W = 33, H = 33;
    const char *xml =
        "<scene version='3.0.0'>"
        "<sensor type='perspective'><float name='fov' value='40'/>"
        "<transform name='to_world'><lookat origin='0,0,3' target='0,0,0' up='0,1,0'/></transform>"
        "<film type='hdrfilm'><integer name='width' value='33'/><integer name='height' value='33'/>"
        "<rfilter type='box'/></film></sensor>"
        "<emitter type='point'><point name='position' value='0,0,1'/><rgb name='intensity' value='5,2.5,1.25'/></emitter>"
        "<shape type='rectangle'><transform name='to_world'><scale value='20'/></transform>"
        "<bsdf type='diffuse'><rgb name='reflectance' value='0.8'/></bsdf></shape>"
        "</scene>";
    pbdr_context *ctx = test_context(0);
    pbdr_image *img = test_render_xml(ctx, xml, test_tmpdir(), 256, 11);
    pinhole c = pinhole_make(dv(0, 0, 3), dv(0, 0, 0), dv(0, 1, 0), tan(deg(20)), W, H);
    double worst = 0;
    for (int y = 0; y < H; y++)
        for (int x = 0; x < W; x++) {
            double e[3];
            pixel_expectation(&c, x, y, 8, radiance_plane_point_light, &s, e);
            for (int ch = 0; ch < 3; ch++)
                worst = fmax(worst, fabs(pixel(img, x, y)[ch] / e[ch] - 1.0));
        }
    printf("    worst relative pixel error %.4f\n", worst);
    CHECK_MSG(worst < 0.01, "worst relative pixel error %.4f", worst);
    /* The centre pixel sees the foot point: a / pi * I / h^2 (its footprint
     * lowers the average by < 0.2%). */
    for (int ch = 0; ch < 3; ch++) {
        double foot = s.albedo / M_PI * s.intensity[ch] / (s.h * s.h);
        CHECK_NEAR(pixel(img, 16, 16)[ch], foot, 3e-3 * foot);
    }
    pbdr_image_release(img);
    pbdr_context_release(ctx);
}

/* ------------------------------------------------- area light irradiance */

typedef enum area_kind { AREA_DISK, AREA_RECTANGLE, AREA_SPHERE, AREA_RECTANGLE_HALVES } area_kind;

typedef struct plane_area_light {
    area_kind kind;
    double albedo, h, le[3];
    double radius;         /* disk, sphere */
    double half_x, half_y; /* rectangle */
    double le_right[3];    /* AREA_RECTANGLE_HALVES: radiance where x > 0 (le where x < 0) */
} plane_area_light;

/* Configuration factor from a receiver parallel to a rectangle of sides
 * (a, b), the receiver below one corner at distance c (Howell's catalogue,
 * C-11); odd in a and in b, so rectangles can be built from signed corners. */
static double rect_corner_factor(double a, double b, double c)
{
    double x = a / c, y = b / c;
    double sx = sqrt(1 + x * x), sy = sqrt(1 + y * y);
    return (x / sx * atan(y / sx) + y / sy * atan(x / sy)) / (2 * M_PI);
}

/* Factor from the receiver (x, y) to the rectangle [x1, x2] x [y1, y2] at height h, by signed corners. */
static double rect_factor(double x1, double x2, double y1, double y2, double x, double y, double h)
{
    return rect_corner_factor(x2 - x, y2 - y, h) - rect_corner_factor(x1 - x, y2 - y, h) -
           rect_corner_factor(x2 - x, y1 - y, h) + rect_corner_factor(x1 - x, y1 - y, h);
}

static void radiance_plane_area_light(const void *user, const pinhole *c, dvec d, double out[3])
{
    const plane_area_light *s = user;
    double t = -c->o.z / d.z;
    double x = c->o.x + t * d.x, y = c->o.y + t * d.y;
    double r2 = x * x + y * y, h = s->h, F = 0;
    switch (s->kind) {
    case AREA_DISK: {
        /* Parallel coaxial disk of radius R, receiver off-axis by rho (C-13). */
        double R2 = s->radius * s->radius, q = h * h + r2 + R2;
        F = 0.5 * (1.0 - (h * h + r2 - R2) / sqrt(q * q - 4.0 * R2 * r2));
        break;
    }
    case AREA_RECTANGLE:
        F = rect_factor(-s->half_x, s->half_x, -s->half_y, s->half_y, x, y, h);
        break;
    case AREA_RECTANGLE_HALVES: {
        double fl = rect_factor(-s->half_x, 0, -s->half_y, s->half_y, x, y, h);
        double fr = rect_factor(0, s->half_x, -s->half_y, s->half_y, x, y, h);
        for (int ch = 0; ch < 3; ch++)
            out[ch] = s->albedo * (s->le[ch] * fl + s->le_right[ch] * fr);
        return;
    }
    case AREA_SPHERE:
        /* A uniformly bright sphere entirely above the horizon irradiates
         * like a point source at its centre: E = pi Le R^2 cos / d^2. */
        F = s->radius * s->radius * h / pow(h * h + r2, 1.5);
        break;
    }
    for (int ch = 0; ch < 3; ch++)
        out[ch] = s->albedo / M_PI * M_PI * s->le[ch] * F;
}

TEST(scene_area_light_irradiance)
{
    /* A diffuse plane under a disk, a rectangle and a sphere emitter at
     * height h, seen from below the emitter looking straight down; max_depth
     * 2 keeps direct light only. Each pixel is compared with a / pi * E from
     * the closed-form configuration factor at the points it sees. */
    static const char *emitters[] = {
        /* disk of radius 0.8 turned to face down */
        "<shape type='disk'><transform name='to_world'><scale value='0.8'/><rotate x='1' angle='180'/>"
        "<translate z='1.5'/></transform><emitter type='area'><rgb name='radiance' value='2,1,0.5'/></emitter></shape>",
        /* 1.2 x 0.8 rectangle facing down through flip_normals */
        "<shape type='rectangle'><boolean name='flip_normals' value='true'/><transform name='to_world'>"
        "<scale x='0.6' y='0.4'/><translate z='1.5'/></transform>"
        "<emitter type='area'><rgb name='radiance' value='2,1,0.5'/></emitter></shape>",
        "<shape type='sphere'><point name='center' value='0,0,1.5'/><float name='radius' value='0.4'/>"
        "<emitter type='area'><rgb name='radiance' value='2,1,0.5'/></emitter></shape>",
    };
    const plane_area_light lights[] = {
        {AREA_DISK, 0.5, 1.5, {2, 1, 0.5}, 0.8, 0, 0, {0}},
        {AREA_RECTANGLE, 0.5, 1.5, {2, 1, 0.5}, 0, 0.6, 0.4, {0}},
        {AREA_SPHERE, 0.5, 1.5, {2, 1, 0.5}, 0.4, 0, 0, {0}},
    };
    static const char *names[] = {"disk", "rectangle", "sphere"};
    pbdr_context *ctx = test_context(0);
    const int W = 24, H = 24;
    pinhole c = pinhole_make(dv(0, 0, 0.5), dv(0, 0, 0), dv(0, 1, 0), tan(deg(35)), W, H);
    for (int i = 0; i < 3; i++) {
        char xml[4096];
        snprintf(xml, sizeof xml,
                 "<scene version='3.0.0'>"
                 "<integrator type='path'><integer name='max_depth' value='2'/></integrator>"
                 "<sensor type='perspective'><float name='fov' value='70'/>"
                 "<transform name='to_world'><lookat origin='0,0,0.5' target='0,0,0' up='0,1,0'/></transform>"
                 "<film type='hdrfilm'><integer name='width' value='24'/><integer name='height' value='24'/>"
                 "<rfilter type='box'/></film></sensor>"
                 "<shape type='rectangle'><transform name='to_world'><scale value='30'/></transform>"
                 "<bsdf type='diffuse'><rgb name='reflectance' value='0.5'/></bsdf></shape>"
                 "%s</scene>",
                 emitters[i]);
        pbdr_image *img = test_render_xml(ctx, xml, test_tmpdir(), 128, 21 + i);
        double z = check_residuals(names[i], img, &c, 4, radiance_plane_area_light, &lights[i], 6, 4.5, 2e-3);
        /* The foot point under the centre: pi Le R^2 / (h^2 + R^2) for the disk. */
        if (i == 0) {
            double E = M_PI * 2.0 * 0.64 / (1.5 * 1.5 + 0.64), centre = 0;
            for (int y = 10; y < 14; y++)
                for (int x = 10; x < 14; x++)
                    centre += pixel(img, x, y)[0] / 16;
            CHECK_NEAR(centre, 0.5 / M_PI * E, 0.02 * 0.5 / M_PI * E);
        }
        printf("    %s: largest block |z| %.2f\n", names[i], z);
        pbdr_image_release(img);
    }
    pbdr_context_release(ctx);
}

TEST(scene_textured_area_light)
{
    /* The area emitter's radiance may be a texture over the shape's uv: a
     * 2 x 1 nearest-filtered bitmap puts texel 0 on the rectangle's x < 0 half
     * (u < 1/2) and texel 1 on the other. The plane below receives
     * E = pi (Le0 F_left + Le1 F_right), each half's factor in closed form.
     * Next-event estimation and BSDF sampling must both see the texel of the
     * point they reach. */
    static const float tex[2 * 3] = {3.0f, 0.5f, 0.0f, 0.0f, 0.5f, 3.0f};
    const plane_area_light light = {AREA_RECTANGLE_HALVES, 0.5, 1.5, {3.0, 0.5, 0.0}, 0, 0.6, 0.4, {0.0, 0.5, 3.0}};
    pbdr_context *ctx = test_context(0);
    write_exr(ctx, "halves.exr", 2, 1, tex);
    const char *xml =
        "<scene version='3.0.0'>"
        "<integrator type='path'><integer name='max_depth' value='2'/></integrator>"
        "<sensor type='perspective'><float name='fov' value='70'/>"
        "<transform name='to_world'><lookat origin='0,0,0.5' target='0,0,0' up='0,1,0'/></transform>"
        "<film type='hdrfilm'><integer name='width' value='24'/><integer name='height' value='24'/>"
        "<rfilter type='box'/></film></sensor>"
        "<shape type='rectangle'><transform name='to_world'><scale value='30'/></transform>"
        "<bsdf type='diffuse'><rgb name='reflectance' value='0.5'/></bsdf></shape>"
        "<shape type='rectangle'><boolean name='flip_normals' value='true'/><transform name='to_world'>"
        "<scale x='0.6' y='0.4'/><translate z='1.5'/></transform>"
        "<emitter type='area'><texture type='bitmap' name='radiance'><string name='filename' value='halves.exr'/>"
        "<string name='filter_type' value='nearest'/></texture></emitter></shape>"
        "</scene>";
    pbdr_image *img = test_render_xml(ctx, xml, test_tmpdir(), 128, 25);
    pinhole c = pinhole_make(dv(0, 0, 0.5), dv(0, 0, 0), dv(0, 1, 0), tan(deg(35)), 24, 24);
    double z = check_residuals("textured rectangle", img, &c, 4, radiance_plane_area_light, &light, 6, 4.5, 2e-3);
    printf("    largest block |z| %.2f\n", z);
    pbdr_image_release(img);
    pbdr_context_release(ctx);
}

/* -------------------------------------------------- environment emitters */

/* Mitsuba's envmap lookup (envmap.cpp): u = atan2(x, -z) / 2pi, v =
 * acos(y) / pi in the emitter frame; texel column i centred at u = (i + 0.5)
 * / w with wrap-around, row j at v = j / (h - 1); bilinear. */
typedef struct latlong {
    int w, h;
    const float *texels;
    double to_local[9]; /* row-major rotation world -> emitter frame */
} latlong;

static void latlong_eval(const latlong *m, dvec d, double out[3])
{
    const double *r = m->to_local;
    dvec l = dv_normalize(dv(r[0] * d.x + r[1] * d.y + r[2] * d.z, r[3] * d.x + r[4] * d.y + r[5] * d.z,
                             r[6] * d.x + r[7] * d.y + r[8] * d.z));
    double u = atan2(l.x, -l.z) / (2 * M_PI), v = acos(fmax(-1.0, fmin(1.0, l.y))) / M_PI;
    u -= 0.5 / m->w;
    u -= floor(u);
    double x = u * m->w, y = v * (m->h - 1);
    int ix = (int)floor(x), iy = (int)floor(y);
    if (ix > m->w - 1)
        ix = m->w - 1;
    if (iy > m->h - 2)
        iy = m->h - 2;
    double ax = x - ix, ay = y - iy;
    int ix1 = (ix + 1) % m->w;
    for (int ch = 0; ch < 3; ch++) {
        const float *t = m->texels;
        double c00 = t[3 * (iy * m->w + ix) + ch], c10 = t[3 * (iy * m->w + ix1) + ch];
        double c01 = t[3 * ((iy + 1) * m->w + ix) + ch], c11 = t[3 * ((iy + 1) * m->w + ix1) + ch];
        out[ch] = (1 - ay) * ((1 - ax) * c00 + ax * c10) + ay * ((1 - ax) * c01 + ax * c11);
    }
}

static void radiance_latlong(const void *user, const pinhole *c, dvec d, double out[3])
{
    (void)c;
    latlong_eval(user, d, out);
}

static const double identity3[9] = {1, 0, 0, 0, 1, 0, 0, 0, 1};

/* Mitsuba's direction for lat-long (u, v): (sin phi sin theta, cos theta, -cos phi sin theta). */
static dvec latlong_direction(double u, double v)
{
    double phi = 2 * M_PI * u, theta = M_PI * v;
    return dv(sin(phi) * sin(theta), cos(theta), -cos(phi) * sin(theta));
}

TEST(scene_envmap_lat_long_convention)
{
    /* An envmap of a dark base with two bright texels, looked at directly:
     * the camera is aimed where Mitsuba's mapping puts each texel, and every
     * pixel must match the lookup re-implemented above (footprint-averaged).
     * A third render rotates the map with to_world (rotate y 90: local ->
     * world (x, y, z) -> (z, y, -x)). */
    enum { EW = 64, EH = 33 };
    static float tex[EW * EH * 3];
    for (int i = 0; i < EW * EH * 3; i++)
        tex[i] = 0.02f;
    const int ax = 40, ay = 8, bx = 10, by = 20;
    float *a = tex + 3 * (ay * EW + ax), *b = tex + 3 * (by * EW + bx);
    a[0] = 8, a[1] = 4, a[2] = 2;
    b[0] = 1, b[1] = 6, b[2] = 3;
    pbdr_context *ctx = test_context(0);
    write_exr(ctx, "env.exr", EW, EH, tex);
    latlong m = {EW, EH, tex, {0}};
    const double rot_y90_to_local[9] = {0, 0, -1, 0, 1, 0, 1, 0, 0}; /* inverse of (x,y,z) -> (z,y,-x) */
    struct {
        int tx, ty, rotated;
    } views[] = {{ax, ay, 0}, {bx, by, 0}, {ax, ay, 1}};
    const int W = 41, H = 41;
    for (int i = 0; i < 3; i++) {
        dvec d = latlong_direction((views[i].tx + 0.5) / EW, (double)views[i].ty / (EH - 1));
        if (views[i].rotated)
            d = dv(d.z, d.y, -d.x);
        memcpy(m.to_local, views[i].rotated ? rot_y90_to_local : identity3, sizeof m.to_local);
        char xml[4096];
        snprintf(xml, sizeof xml,
                 "<scene version='3.0.0'>"
                 "<sensor type='perspective'><float name='fov' value='24'/>"
                 "<transform name='to_world'><lookat origin='0,0,0' target='%.9f,%.9f,%.9f' up='0,1,0'/></transform>"
                 "<film type='hdrfilm'><integer name='width' value='41'/><integer name='height' value='41'/>"
                 "<rfilter type='box'/></film></sensor>"
                 "<emitter type='envmap'><string name='filename' value='env.exr'/>%s</emitter>"
                 "</scene>",
                 d.x, d.y, d.z,
                 views[i].rotated ? "<transform name='to_world'><rotate y='1' angle='90'/></transform>" : "");
        pbdr_image *img = test_render_xml(ctx, xml, test_tmpdir(), 256, 31 + i);
        pinhole c = pinhole_make(dv(0, 0, 0), d, dv(0, 1, 0), tan(deg(12)), W, H);
        double worst = 0, peak = 0;
        double cx = 0, cy = 0, cw = 0;
        for (int y = 0; y < H; y++)
            for (int x = 0; x < W; x++) {
                double e[3];
                pixel_expectation(&c, x, y, 6, radiance_latlong, &m, e);
                for (int ch = 0; ch < 3; ch++) {
                    worst = fmax(worst, fabs(pixel(img, x, y)[ch] - e[ch]));
                    peak = fmax(peak, e[ch]);
                }
                double wgt = pixel(img, x, y)[1] - 0.02;
                cx += wgt * (x + 0.5), cy += wgt * (y + 0.5), cw += wgt;
            }
        printf("    view %d: peak %.3f, worst pixel error %.4f, spot centroid (%.2f, %.2f)\n", i, peak, worst,
               cx / cw, cy / cw);
        /* The bright texel must be in view and every pixel must agree. */
        CHECK_MSG(peak > 1.0, "view %d: the bright texel is not in view of the reference", i);
        CHECK_MSG(worst < 0.02 * peak + 1e-3, "view %d: worst pixel error %.4f (peak %.3f)", i, worst, peak);
        /* The spot is centred where the camera looks (to within distortion). */
        CHECK_NEAR(cx / cw, W / 2.0, 1.0);
        CHECK_NEAR(cy / cw, H / 2.0, 1.0);
        pbdr_image_release(img);
    }
    pbdr_context_release(ctx);
}

TEST(scene_envmap_constant_matches_constant_emitter)
{
    /* An envmap whose texels are all c behaves as a `constant` emitter of
     * radiance c: background pixels are c, a convex diffuse sphere of albedo
     * rho is rho * c (its hemisphere sees only the environment), and with a
     * floor added (interreflection) the two renders agree within noise. */
    enum { EW = 64, EH = 32 };
    static float tex[EW * EH * 3];
    const double cval[3] = {0.7, 0.5, 0.3}, rho = 0.6;
    for (int i = 0; i < EW * EH; i++)
        for (int ch = 0; ch < 3; ch++)
            tex[3 * i + ch] = (float)cval[ch];
    pbdr_context *ctx = test_context(0);
    write_exr(ctx, "flat.exr", EW, EH, tex);
    static const char *envs[] = {
        "<emitter type='constant'><rgb name='radiance' value='0.7,0.5,0.3'/></emitter>",
        "<emitter type='envmap'><string name='filename' value='flat.exr'/></emitter>",
    };
    static const char *floor_xml =
        "<shape type='rectangle'><transform name='to_world'><scale value='4'/><rotate x='1' angle='-90'/>"
        "<translate y='-1'/></transform><bsdf type='diffuse'><rgb name='reflectance' value='0.8'/></bsdf></shape>";
    const int W = 32, H = 32;
    pinhole c = pinhole_make(dv(0, 0, 5), dv(0, 0, 0), dv(0, 1, 0), tan(deg(15)), W, H);
    pbdr_image *with_floor[2];
    for (int e = 0; e < 2; e++) {
        for (int fl = 0; fl < 2; fl++) {
            char xml[4096];
            snprintf(xml, sizeof xml,
                     "<scene version='3.0.0'>"
                     "<sensor type='perspective'><float name='fov' value='30'/>"
                     "<transform name='to_world'><lookat origin='0,0,5' target='0,0,0' up='0,1,0'/></transform>"
                     "<film type='hdrfilm'><integer name='width' value='32'/><integer name='height' value='32'/>"
                     "<rfilter type='box'/></film></sensor>"
                     "%s<shape type='sphere'><bsdf type='diffuse'><rgb name='reflectance' value='0.6'/></bsdf></shape>"
                     "%s</scene>",
                     envs[e], fl ? floor_xml : "");
            pbdr_image *img = test_render_xml(ctx, xml, test_tmpdir(), 64, 41 + fl);
            if (fl) {
                with_floor[e] = img;
                continue;
            }
            stat_acc in[3] = {{0}};
            double worst_bg = 0;
            int nbg = 0;
            for (int y = 0; y < H; y++)
                for (int x = 0; x < W; x++) {
                    /* distance of the pixel-centre ray from the sphere's centre */
                    dvec d = pinhole_dir(&c, x + 0.5, y + 0.5);
                    double t = -dv_dot(c.o, d);
                    dvec q = dv_add(c.o, dv_scale(d, t));
                    double dist = sqrt(dv_dot(q, q));
                    for (int ch = 0; ch < 3; ch++) {
                        if (dist < 0.9)
                            acc_add(&in[ch], pixel(img, x, y)[ch]);
                        else if (dist > 1.1)
                            worst_bg = fmax(worst_bg, fabs(pixel(img, x, y)[ch] - cval[ch]));
                    }
                    nbg += dist > 1.1;
                }
            CHECK(nbg > 100);
            CHECK_MSG(worst_bg < 1e-5, "%s: background deviates from c by %.3g", e ? "envmap" : "constant", worst_bg);
            for (int ch = 0; ch < 3; ch++) {
                printf("    %s: sphere channel %d mean %.5f (expected %.5f, sem %.5f)\n", e ? "envmap" : "constant",
                       ch, acc_mean(&in[ch]), rho * cval[ch], acc_sem(&in[ch]));
                CHECK(in[ch].n > 100);
                CHECK_MSG(fabs(acc_mean(&in[ch]) - rho * cval[ch]) < 4 * acc_sem(&in[ch]) + 1e-4,
                          "%s: sphere channel %d mean %.5f, expected %.5f (sem %.5f)", e ? "envmap" : "constant", ch,
                          acc_mean(&in[ch]), rho * cval[ch], acc_sem(&in[ch]));
            }
            pbdr_image_release(img);
        }
    }
    /* Same scene with a floor: same expectation, independent noise. */
    for (int ch = 0; ch < 3; ch++) {
        stat_acc diff = {0, 0, 0};
        for (int y = 0; y < H; y++)
            for (int x = 0; x < W; x++)
                acc_add(&diff, pixel(with_floor[0], x, y)[ch] - pixel(with_floor[1], x, y)[ch]);
        CHECK_MSG(fabs(acc_mean(&diff)) < 4 * acc_sem(&diff) + 1e-4,
                  "with floor, channel %d: constant - envmap = %.5f (sem %.5f)", ch, acc_mean(&diff), acc_sem(&diff));
    }
    pbdr_image_release(with_floor[0]);
    pbdr_image_release(with_floor[1]);
    pbdr_context_release(ctx);
}

TEST(scene_envmap_irradiance_quadrature)
{
    /* A diffuse plane (normal +z) under a strongly varying envmap: a soft
     * vertical gradient, a bright block above the plane's horizon and a
     * brighter one below it (which must not count). Every pixel's expectation
     * is a / pi * E with E = integral of L(w) max(0, w.z) dw, computed here by
     * a fine midpoint rule over the lat-long square (dw = 2 pi^2 sin(theta)
     * du dv). This checks envmap importance sampling, its pdf and the MIS
     * weights against BSDF sampling together. */
    enum { EW = 32, EH = 17 };
    static float tex[EW * EH * 3];
    for (int y = 0; y < EH; y++)
        for (int x = 0; x < EW; x++) {
            float *t = tex + 3 * (y * EW + x);
            double v = (double)y / (EH - 1);
            t[0] = (float)(0.05 + 0.1 * v), t[1] = (float)(0.08 - 0.05 * v), t[2] = 0.06f;
            if (x >= 14 && x <= 16 && y >= 5 && y <= 6) /* u ~ 0.47 (towards +z), theta 56-68 deg */
                t[0] = 40, t[1] = 10, t[2] = 2;
            if (x >= 1 && x <= 2 && y >= 8 && y <= 9) /* u ~ 0.06 (towards -z): below the horizon */
                t[0] = 0, t[1] = 200, t[2] = 0;
        }
    pbdr_context *ctx = test_context(0);
    write_exr(ctx, "sky.exr", EW, EH, tex);
    const char *xml =
        "<scene version='3.0.0'>"
        "<sensor type='perspective'><float name='fov' value='30'/>"
        "<transform name='to_world'><lookat origin='0,0,2' target='0,0,0' up='0,1,0'/></transform>"
        "<film type='hdrfilm'><integer name='width' value='24'/><integer name='height' value='24'/>"
        "<rfilter type='box'/></film></sensor>"
        "<emitter type='envmap'><string name='filename' value='sky.exr'/></emitter>"
        "<shape type='rectangle'><transform name='to_world'><scale value='100'/></transform>"
        "<bsdf type='diffuse'><rgb name='reflectance' value='0.5'/></bsdf></shape>"
        "</scene>";
    latlong m = {EW, EH, tex, {0}};
    memcpy(m.to_local, identity3, sizeof m.to_local);
    const int NU = 2048, NV = 1024;
    double E[3] = {0, 0, 0};
    for (int j = 0; j < NV; j++) {
        double v = (j + 0.5) / NV, st = sin(M_PI * v);
        for (int i = 0; i < NU; i++) {
            dvec d = latlong_direction((i + 0.5) / NU, v);
            if (d.z <= 0)
                continue;
            double L[3];
            latlong_eval(&m, d, L);
            for (int ch = 0; ch < 3; ch++)
                E[ch] += L[ch] * d.z * st * 2 * M_PI * M_PI / ((double)NU * NV);
        }
    }
    pbdr_image *img = test_render_xml(ctx, xml, test_tmpdir(), 256, 51);
    for (int ch = 0; ch < 3; ch++) {
        stat_acc a = {0, 0, 0};
        for (int y = 0; y < 24; y++)
            for (int x = 0; x < 24; x++)
                acc_add(&a, pixel(img, x, y)[ch]);
        double expected = 0.5 / M_PI * E[ch];
        printf("    channel %d: mean %.5f, expected %.5f (sem %.5f)\n", ch, acc_mean(&a), expected, acc_sem(&a));
        CHECK_MSG(fabs(acc_mean(&a) - expected) < 4 * acc_sem(&a) + 2e-3 * expected,
                  "channel %d: mean %.5f, expected %.5f (sem %.5f)", ch, acc_mean(&a), expected, acc_sem(&a));
    }
    pbdr_image_release(img);
    pbdr_context_release(ctx);
}

TEST(scene_envmap_lights_the_right_side)
{
    /* A bright block at u = 0.25, v = 0.5 is the direction +x (Mitsuba's
     * mapping). Seen from +z with up +y, world +x is on the image's right
     * (look_at's left = up x dir = -x), so the sphere's right half is lit. */
    enum { EW = 32, EH = 17 };
    static float tex[EW * EH * 3];
    for (int y = 0; y < EH; y++)
        for (int x = 0; x < EW; x++) {
            int lit = x >= 7 && x <= 8 && y >= 7 && y <= 9;
            for (int ch = 0; ch < 3; ch++)
                tex[3 * (y * EW + x) + ch] = lit ? 50.f : 0.f;
        }
    pbdr_context *ctx = test_context(0);
    write_exr(ctx, "side.exr", EW, EH, tex);
    const char *xml =
        "<scene version='3.0.0'>"
        "<sensor type='perspective'><float name='fov' value='30'/>"
        "<transform name='to_world'><lookat origin='0,0,5' target='0,0,0' up='0,1,0'/></transform>"
        "<film type='hdrfilm'><integer name='width' value='32'/><integer name='height' value='32'/>"
        "<rfilter type='box'/></film></sensor>"
        "<emitter type='envmap'><string name='filename' value='side.exr'/></emitter>"
        "<shape type='sphere'><bsdf type='diffuse'><rgb name='reflectance' value='0.8'/></bsdf></shape>"
        "</scene>";
    pbdr_image *img = test_render_xml(ctx, xml, test_tmpdir(), 16, 61);
    /* Columns x < 10 see sphere points with normal.x < -0.4, whose
     * hemisphere misses the block's whole bilinear footprint: exactly dark.
     * Columns x >= 22 face it. */
    double left = 0, right = 0, top = 0, bottom = 0;
    for (int y = 0; y < 32; y++)
        for (int x = 0; x < 32; x++) {
            double v = pixel(img, x, y)[0];
            if (x < 10)
                left += v;
            if (x >= 22)
                right += v;
            if (y < 16)
                top += v;
            else
                bottom += v;
        }
    CHECK_MSG(right > 1.0 && left < 1e-4 * right, "left %.4g, right %.4g", left, right);
    CHECK_MSG(fabs(top - bottom) < 0.1 * (top + bottom), "top %.4g, bottom %.4g", top, bottom);
    pbdr_image_release(img);
    pbdr_context_release(ctx);
}

/* ------------------------------------------------------------ max_depth */

TEST(scene_max_depth_closed_enclosure)
{
    /* Inside a closed shape that emits Le and reflects rho everywhere, the
     * radiance is Le (1 + rho + ... + rho^(k-1)) with max_depth k (Mitsuba:
     * 1 = directly visible emitters only, 0 = nothing at all, -1 = Le / (1 -
     * rho)), and hide_emitters removes only the first term. flip_normals
     * turns the sphere's and the cube's front sides (emission and the
     * one-sided diffuse BSDF) inwards. */
    static const char *shapes[] = {"sphere", "cube"};
    struct {
        int shape, max_depth, hide;
        double expected;
        int spp;
    } cases[] = {
        {0, 0, 0, 0.0, 4},  {0, 1, 0, 1.0, 4},  {0, 2, 0, 1.5, 64}, {0, 3, 0, 1.75, 64}, {0, -1, 0, 2.0, 64},
        {0, -1, 1, 1.0, 64}, {0, 1, 1, 0.0, 4}, {1, 2, 0, 1.5, 64}, {1, -1, 0, 2.0, 64},
    };
    pbdr_context *ctx = test_context(0);
    for (size_t i = 0; i < sizeof cases / sizeof cases[0]; i++) {
        char xml[4096];
        snprintf(xml, sizeof xml,
                 "<scene version='3.0.0'>"
                 "<integrator type='path'><integer name='max_depth' value='%d'/>"
                 "<boolean name='hide_emitters' value='%s'/></integrator>"
                 "<sensor type='perspective'><float name='fov' value='60'/>"
                 "<transform name='to_world'><lookat origin='0.1,0.05,0' target='0,0,-1' up='0,1,0'/></transform>"
                 "<film type='hdrfilm'><integer name='width' value='16'/><integer name='height' value='16'/>"
                 "<rfilter type='box'/></film></sensor>"
                 "<shape type='%s'><boolean name='flip_normals' value='true'/>"
                 "<bsdf type='diffuse'><rgb name='reflectance' value='0.5'/></bsdf>"
                 "<emitter type='area'><rgb name='radiance' value='1'/></emitter></shape>"
                 "</scene>",
                 cases[i].max_depth, cases[i].hide ? "true" : "false", shapes[cases[i].shape]);
        pbdr_image *img = test_render_xml(ctx, xml, test_tmpdir(), cases[i].spp, 71 + i);
        stat_acc a = {0, 0, 0};
        double lo = INFINITY, hi = -INFINITY;
        for (int y = 0; y < 16; y++)
            for (int x = 0; x < 16; x++)
                for (int ch = 0; ch < 3; ch++) {
                    double v = pixel(img, x, y)[ch];
                    acc_add(&a, v);
                    lo = fmin(lo, v);
                    hi = fmax(hi, v);
                }
        printf("    %s max_depth %d hide %d: mean %.5f (expected %.5f, sem %.5f)\n", shapes[cases[i].shape],
               cases[i].max_depth, cases[i].hide, acc_mean(&a), cases[i].expected, acc_sem(&a));
        if (cases[i].max_depth == 0 || cases[i].max_depth == 1) {
            /* Deterministic: every pixel exactly the expected value. */
            CHECK_MSG(fabs(lo - cases[i].expected) < 1e-6 && fabs(hi - cases[i].expected) < 1e-6,
                      "%s max_depth %d hide %d: pixels in [%.6g, %.6g], expected exactly %g", shapes[cases[i].shape],
                      cases[i].max_depth, cases[i].hide, lo, hi, cases[i].expected);
        } else {
            CHECK_MSG(fabs(acc_mean(&a) - cases[i].expected) < 4 * acc_sem(&a) + 1e-3,
                      "%s max_depth %d hide %d: mean %.5f, expected %.5f (sem %.5f)", shapes[cases[i].shape],
                      cases[i].max_depth, cases[i].hide, acc_mean(&a), cases[i].expected, acc_sem(&a));
        }
        pbdr_image_release(img);
    }
    pbdr_context_release(ctx);
}

TEST(scene_hide_emitters_keeps_environment_light)
{
    /* hide_emitters hides the directly seen constant environment (background
     * exactly 0) but not its light on a convex diffuse sphere (rho * Le). */
    const char *xml =
        "<scene version='3.0.0'>"
        "<integrator type='path'><boolean name='hide_emitters' value='true'/></integrator>"
        "<sensor type='perspective'><float name='fov' value='30'/>"
        "<transform name='to_world'><lookat origin='0,0,5' target='0,0,0' up='0,1,0'/></transform>"
        "<film type='hdrfilm'><integer name='width' value='32'/><integer name='height' value='32'/>"
        "<rfilter type='box'/></film></sensor>"
        "<emitter type='constant'><rgb name='radiance' value='2'/></emitter>"
        "<shape type='sphere'><bsdf type='diffuse'><rgb name='reflectance' value='0.6'/></bsdf></shape>"
        "</scene>";
    pbdr_context *ctx = test_context(0);
    pbdr_image *img = test_render_xml(ctx, xml, test_tmpdir(), 64, 81);
    pinhole c = pinhole_make(dv(0, 0, 5), dv(0, 0, 0), dv(0, 1, 0), tan(deg(15)), 32, 32);
    stat_acc in = {0, 0, 0};
    double bg = 0;
    for (int y = 0; y < 32; y++)
        for (int x = 0; x < 32; x++) {
            dvec d = pinhole_dir(&c, x + 0.5, y + 0.5);
            dvec q = dv_add(c.o, dv_scale(d, -dv_dot(c.o, d)));
            double dist = sqrt(dv_dot(q, q));
            for (int ch = 0; ch < 3; ch++) {
                if (dist < 0.9)
                    acc_add(&in, pixel(img, x, y)[ch]);
                else if (dist > 1.1)
                    bg = fmax(bg, fabs(pixel(img, x, y)[ch]));
            }
        }
    CHECK_MSG(bg == 0.0, "a hidden environment shows in the background: %g", bg);
    CHECK_MSG(fabs(acc_mean(&in) - 1.2) < 4 * acc_sem(&in) + 1e-3, "sphere mean %.5f, expected 1.2 (sem %.5f)",
              acc_mean(&in), acc_sem(&in));
    pbdr_image_release(img);
    pbdr_context_release(ctx);
}

/* --------------------------------------------------------------- film */

static const char *crop_scene_fmt =
    "<scene version='3.0.0'>"
    "<sensor type='perspective'><float name='fov' value='45'/>"
    "<transform name='to_world'><lookat origin='1,1.5,4' target='0,0,0' up='0,1,0'/></transform>"
    "<film type='hdrfilm'><integer name='width' value='48'/><integer name='height' value='36'/>%s"
    "<rfilter type='%s'/></film></sensor>"
    "<emitter type='constant'><rgb name='radiance' value='0.3'/></emitter>"
    "<emitter type='point'><point name='position' value='2,3,2'/><rgb name='intensity' value='10'/></emitter>"
    "<shape type='sphere'><bsdf type='diffuse'><rgb name='reflectance' value='0.7,0.4,0.2'/></bsdf></shape>"
    "<shape type='rectangle'><transform name='to_world'><scale value='3'/><rotate x='1' angle='-90'/>"
    "<translate y='-1'/></transform></shape>"
    "</scene>";

TEST(scene_crop_window_is_a_sub_rectangle)
{
    /* crop_offset_x/y + crop_width/height render exactly that window of the
     * full film: with the box filter bitwise (paths are seeded per film
     * pixel); with a gaussian and sample_border the window's edge pixels get
     * the same splats from outside it (equal up to summation order), and
     * without sample_border at least the interior matches. */
    const int CX = 7, CY = 5, CW = 21, CH = 17;
    char crop[512], xml[4096];
    snprintf(crop, sizeof crop,
             "<integer name='crop_offset_x' value='%d'/><integer name='crop_offset_y' value='%d'/>"
             "<integer name='crop_width' value='%d'/><integer name='crop_height' value='%d'/>",
             CX, CY, CW, CH);
    pbdr_context *ctx = test_context(0);
    for (int f = 0; f < 2; f++) {
        const char *filter = f ? "gaussian" : "box";
        snprintf(xml, sizeof xml, crop_scene_fmt, "", filter);
        pbdr_image *full = test_render_xml(ctx, xml, test_tmpdir(), 8, 91);
        for (int border = 0; border < (f ? 2 : 1); border++) {
            char opts[1024];
            snprintf(opts, sizeof opts, "%s%s", crop, border ? "<boolean name='sample_border' value='true'/>" : "");
            snprintf(xml, sizeof xml, crop_scene_fmt, opts, filter);
            pbdr_image *part = test_render_xml(ctx, xml, test_tmpdir(), 8, 91);
            CHECK(pbdr_image_width(part) == CW && pbdr_image_height(part) == CH);
            int margin = (f && !border) ? 2 : 0, mismatches = 0;
            double worst = 0;
            for (int y = margin; y < CH - margin; y++)
                for (int x = margin; x < CW - margin; x++)
                    for (int ch = 0; ch < 3; ch++) {
                        float a = pixel(part, x, y)[ch], b = pixel(full, CX + x, CY + y)[ch];
                        mismatches += a != b;
                        worst = fmax(worst, fabs(a - b) / (fabs(b) + 1e-6));
                    }
            if (!f)
                CHECK_MSG(mismatches == 0, "box filter: %d channel values differ from the full render", mismatches);
            else
                CHECK_MSG(worst < 1e-5, "gaussian, sample_border %d: worst relative difference %.3g", border, worst);
            pbdr_image_release(part);
        }
        pbdr_image_release(full);
    }
    pbdr_context_release(ctx);
}

TEST(scene_fov_axis_and_focal_length)
{
    /* Mitsuba's parse_fov: fov_axis x / y / diagonal, smaller = y and larger
     * = x on a landscape film (the reverse on a portrait one), focal_length
     * = diagonal fov of a 36 x 24 mm frame. The test computes tan(fov_x / 2)
     * by hand, puts a small emitting sphere where that predicts film position
     * (0.7 W, 0.35 H), and finds its centroid there. */
    static const char *axes[] = {"x", "y", "diagonal", "smaller", "larger", NULL};
    const double fov = 50.0, t = tan(deg(fov / 2));
    const int sizes[2][2] = {{90, 45}, {45, 90}};
    pbdr_context *ctx = test_context(0);
    for (int s = 0; s < 2; s++) {
        int W = sizes[s][0], H = sizes[s][1];
        double aspect = (double)W / H;
        for (int a = 0; a <= 5; a++) {
            double tx;
            char lens[256];
            if (a == 5) {
                tx = sqrt(36.0 * 36 + 24 * 24) / (2 * 35.0) / sqrt(1 + 1 / (aspect * aspect));
                snprintf(lens, sizeof lens, "<string name='focal_length' value='35mm'/>");
            } else {
                const char *axis = axes[a];
                if (a == 3)
                    axis = aspect > 1 ? "y" : "x";
                if (a == 4)
                    axis = aspect > 1 ? "x" : "y";
                if (strcmp(axis, "x") == 0)
                    tx = t;
                else if (strcmp(axis, "y") == 0)
                    tx = t * aspect;
                else
                    tx = t / sqrt(1 + 1 / (aspect * aspect));
                snprintf(lens, sizeof lens, "<float name='fov' value='%g'/><string name='fov_axis' value='%s'/>", fov,
                         axes[a]);
            }
            /* Camera at the origin looking down -z: camera x = world -x, so
             * film x = W/2 (1 + wx / tx), film y = H/2 (1 - wy aspect / tx). */
            double wx = 0.4 * tx, wy = 0.3 * tx / aspect, r = 1.5 * 2 * tx / W; /* 1.5 pixels */
            char xml[4096];
            snprintf(xml, sizeof xml,
                     "<scene version='3.0.0'>"
                     "<sensor type='perspective'>%s"
                     "<transform name='to_world'><lookat origin='0,0,0' target='0,0,-1' up='0,1,0'/></transform>"
                     "<film type='hdrfilm'><integer name='width' value='%d'/><integer name='height' value='%d'/>"
                     "<rfilter type='box'/></film></sensor>"
                     "<shape type='sphere'><point name='center' value='%.9f,%.9f,-1'/><float name='radius' value='%.9f'/>"
                     "<emitter type='area'><rgb name='radiance' value='1'/></emitter></shape>"
                     "</scene>",
                     lens, W, H, wx, wy, r);
            pbdr_image *img = test_render_xml(ctx, xml, test_tmpdir(), 32, 101);
            double sx = 0, sy = 0, sw = 0;
            for (int y = 0; y < H; y++)
                for (int x = 0; x < W; x++) {
                    double v = pixel(img, x, y)[0];
                    sx += v * (x + 0.5), sy += v * (y + 0.5), sw += v;
                }
            const char *name = a == 5 ? "focal_length" : axes[a];
            CHECK_MSG(sw > 0, "%dx%d %s: the sphere is not in view", W, H, name);
            if (sw > 0) {
                CHECK_MSG(fabs(sx / sw - 0.7 * W) < 0.15 && fabs(sy / sw - 0.35 * H) < 0.15,
                          "%dx%d %s: spot at (%.2f, %.2f), expected (%.2f, %.2f)", W, H, name, sx / sw, sy / sw,
                          0.7 * W, 0.35 * H);
            }
            pbdr_image_release(img);
        }
    }
    pbdr_context_release(ctx);
}

/* -------------------------------------------------------------- shapes */

TEST(scene_shape_areas_and_orientation)
{
    /* An emitter (Le = 1) facing a pinhole camera at distance D: the image's
     * sum of radiance times the pixel's area on the plane z = -D is the area
     * the shape projects onto that plane. Rectangle scale (0.5, 0.3): 0.6;
     * disk scale 0.4: 0.16 pi; sphere radius 2 with center (0,0,-40) under
     * to_world scale 0.25 (Mitsuba: to_world * translate(center) *
     * scale(radius), so R = 0.5 at z = -10): pi R^2 D^2 / (D^2 - R^2); cube
     * scale 0.3 with its front face on the plane: 0.36. Area lights emit on
     * the front side only: a rectangle facing away is dark, and flip_normals
     * makes it visible again (and a facing one dark). */
    const double D = 10.0, R = 0.5;
    struct {
        const char *shape;
        double area;
    } cases[] = {
        {"<shape type='rectangle'><transform name='to_world'><scale x='0.5' y='0.3'/><translate z='-10'/></transform>", 0.6},
        {"<shape type='disk'><transform name='to_world'><scale value='0.4'/><translate z='-10'/></transform>",
         0.16 * M_PI},
        {"<shape type='sphere'><point name='center' value='0,0,-40'/><float name='radius' value='2'/>"
         "<transform name='to_world'><scale value='0.25'/></transform>",
         M_PI * R * R * D * D / (D * D - R * R)},
        {"<shape type='cube'><transform name='to_world'><scale value='0.3'/><translate z='-10.3'/></transform>", 0.36},
        {"<shape type='rectangle'><transform name='to_world'><scale x='0.5' y='0.3'/><rotate y='1' angle='180'/>"
         "<translate z='-10'/></transform>",
         0.0},
        {"<shape type='rectangle'><boolean name='flip_normals' value='true'/><transform name='to_world'>"
         "<scale x='0.5' y='0.3'/><rotate y='1' angle='180'/><translate z='-10'/></transform>",
         0.6},
        {"<shape type='rectangle'><boolean name='flip_normals' value='true'/><transform name='to_world'>"
         "<scale x='0.5' y='0.3'/><translate z='-10'/></transform>",
         0.0},
    };
    const int W = 64;
    const double t = tan(deg(10)), pixel_area = (2 * t * D / W) * (2 * t * D / W);
    pbdr_context *ctx = test_context(0);
    for (size_t i = 0; i < sizeof cases / sizeof cases[0]; i++) {
        char xml[4096];
        snprintf(xml, sizeof xml,
                 "<scene version='3.0.0'>"
                 "<sensor type='perspective'><float name='fov' value='20'/>"
                 "<transform name='to_world'><lookat origin='0,0,0' target='0,0,-1' up='0,1,0'/></transform>"
                 "<film type='hdrfilm'><integer name='width' value='64'/><integer name='height' value='64'/>"
                 "<rfilter type='box'/></film></sensor>"
                 "%s<emitter type='area'><rgb name='radiance' value='1'/></emitter></shape>"
                 "</scene>",
                 cases[i].shape);
        pbdr_image *img = test_render_xml(ctx, xml, test_tmpdir(), 64, 111 + i);
        double sum = 0;
        for (int y = 0; y < W; y++)
            for (int x = 0; x < W; x++)
                sum += pixel(img, x, y)[0];
        double area = sum * pixel_area;
        printf("    case %zu: projected area %.5f (expected %.5f)\n", i, area, cases[i].area);
        CHECK_MSG(fabs(area - cases[i].area) < 0.01 * cases[i].area + 1e-9, "case %zu: projected area %.5f, expected %.5f",
                  i, area, cases[i].area);
        pbdr_image_release(img);
    }
    pbdr_context_release(ctx);
}

TEST(scene_twosided_lights_the_back_face)
{
    /* A diffuse rectangle (normal +z) seen and lit from behind by a
     * directional light of irradiance E: black when one-sided (Mitsuba's
     * diffuse), a / pi * E when wrapped in twosided; lit from the front and
     * seen from behind it stays black either way (no transmission). */
    struct {
        const char *bsdf;
        double light_z; /* direction the light travels, along z */
        double expected;
    } cases[] = {
        {"<bsdf type='diffuse'><rgb name='reflectance' value='0.6'/></bsdf>", 1, 0.0},
        {"<bsdf type='twosided'><bsdf type='diffuse'><rgb name='reflectance' value='0.6'/></bsdf></bsdf>", 1,
         0.6 / M_PI * 2.0},
        {"<bsdf type='twosided'><bsdf type='diffuse'><rgb name='reflectance' value='0.6'/></bsdf></bsdf>", -1, 0.0},
    };
    pbdr_context *ctx = test_context(0);
    for (int i = 0; i < 3; i++) {
        char xml[4096];
        snprintf(xml, sizeof xml,
                 "<scene version='3.0.0'>"
                 "<sensor type='perspective'><float name='fov' value='20'/>"
                 "<transform name='to_world'><lookat origin='0,0,-4' target='0,0,0' up='0,1,0'/></transform>"
                 "<film type='hdrfilm'><integer name='width' value='16'/><integer name='height' value='16'/>"
                 "<rfilter type='box'/></film></sensor>"
                 "<emitter type='directional'><vector name='direction' value='0,0,%g'/>"
                 "<rgb name='irradiance' value='2'/></emitter>"
                 "<shape type='rectangle'><transform name='to_world'><scale value='3'/></transform>%s</shape>"
                 "</scene>",
                 cases[i].light_z, cases[i].bsdf);
        pbdr_image *img = test_render_xml(ctx, xml, test_tmpdir(), 4, 121);
        double worst = 0;
        for (int y = 0; y < 16; y++)
            for (int x = 0; x < 16; x++)
                for (int ch = 0; ch < 3; ch++)
                    worst = fmax(worst, fabs(pixel(img, x, y)[ch] - cases[i].expected));
        CHECK_MSG(worst < 1e-5, "case %d: worst deviation %.3g from %.6f", i, worst, cases[i].expected);
        pbdr_image_release(img);
    }
    pbdr_context_release(ctx);
}

/* Renders the textured quad of scene_mesh_files_match_rectangle with the
 * given shape element opening (closed by the caller's bsdf). */
static pbdr_image *render_textured_quad(pbdr_context *ctx, const char *shape_open)
{
    char xml[4096];
    snprintf(xml, sizeof xml,
             "<scene version='3.0.0'>"
             "<integrator type='path'><integer name='max_depth' value='2'/></integrator>"
             "<sensor type='perspective'><float name='fov' value='40'/>"
             "<transform name='to_world'><lookat origin='0.7,-1.2,3' target='0,0,0' up='0,1,0'/></transform>"
             "<film type='hdrfilm'><integer name='width' value='40'/><integer name='height' value='32'/>"
             "<rfilter type='box'/></film></sensor>"
             "<emitter type='directional'><vector name='direction' value='-0.3,0.2,-1'/>"
             "<rgb name='irradiance' value='3'/></emitter>"
             "%s<transform name='to_world'><scale x='1.5' y='1'/><rotate z='1' angle='30'/><translate x='0.1'/></transform>"
             "<bsdf type='diffuse'><texture type='bitmap' name='reflectance'><string name='filename' value='tex.exr'/>"
             "</texture></bsdf></shape>"
             "</scene>",
             shape_open);
    return test_render_xml(ctx, xml, test_tmpdir(), 16, 131);
}

TEST(scene_mesh_files_match_rectangle)
{
    /* The canonical rectangle as an OBJ (vt stored OpenGL-style and flipped
     * by Mitsuba's default flip_tex_coords; or stored as uv with
     * flip_tex_coords false) and as an ASCII PLY (u, v taken as they are):
     * the same triangles, normals and uvs, so a bilinear-textured quad under
     * a directional light renders the same image. */
    static const float tex[4 * 3 * 3] = {
        0.9f, 0.1f, 0.1f, 0.1f, 0.9f, 0.1f, 0.1f, 0.1f, 0.9f, 0.9f, 0.9f, 0.1f,
        0.1f, 0.9f, 0.9f, 0.9f, 0.1f, 0.9f, 0.5f, 0.5f, 0.5f, 0.2f, 0.6f, 0.3f,
        0.7f, 0.3f, 0.1f, 0.3f, 0.3f, 0.8f, 0.05f, 0.05f, 0.05f, 0.95f, 0.95f, 0.95f,
    };
    pbdr_context *ctx = test_context(0);
    write_exr(ctx, "tex.exr", 4, 3, tex);
    write_text("quad.obj", "v -1 -1 0\nv 1 -1 0\nv 1 1 0\nv -1 1 0\n"
                           "vt 0 1\nvt 1 1\nvt 1 0\nvt 0 0\n"
                           "vn 0 0 1\n"
                           "f 1/1/1 2/2/1 3/3/1\nf 3/3/1 4/4/1 1/1/1\n");
    write_text("quad_uv.obj", "v -1 -1 0\nv 1 -1 0\nv 1 1 0\nv -1 1 0\n"
                              "vt 0 0\nvt 1 0\nvt 1 1\nvt 0 1\n"
                              "vn 0 0 1\n"
                              "f 1/1/1 2/2/1 3/3/1\nf 3/3/1 4/4/1 1/1/1\n");
    write_text("quad.ply", "ply\nformat ascii 1.0\nelement vertex 4\n"
                           "property float x\nproperty float y\nproperty float z\n"
                           "property float nx\nproperty float ny\nproperty float nz\n"
                           "property float u\nproperty float v\n"
                           "element face 2\nproperty list uchar int vertex_indices\nend_header\n"
                           "-1 -1 0 0 0 1 0 0\n1 -1 0 0 0 1 1 0\n1 1 0 0 0 1 1 1\n-1 1 0 0 0 1 0 1\n"
                           "3 0 1 2\n3 2 3 0\n");
    pbdr_image *ref = render_textured_quad(ctx, "<shape type='rectangle'>");
    static const char *variants[] = {
        "<shape type='obj'><string name='filename' value='quad.obj'/>",
        "<shape type='obj'><string name='filename' value='quad_uv.obj'/><boolean name='flip_tex_coords' value='false'/>",
        "<shape type='ply'><string name='filename' value='quad.ply'/>",
    };
    int lit = 0;
    for (int y = 0; y < 32; y++)
        for (int x = 0; x < 40; x++)
            lit += pixel(ref, x, y)[0] > 0.f;
    CHECK(lit > 200);
    for (int i = 0; i < 3; i++) {
        pbdr_image *img = render_textured_quad(ctx, variants[i]);
        double worst = 0;
        for (int y = 0; y < 32; y++)
            for (int x = 0; x < 40; x++)
                for (int ch = 0; ch < 3; ch++) {
                    double a = pixel(img, x, y)[ch], b = pixel(ref, x, y)[ch];
                    worst = fmax(worst, fabs(a - b) / (fabs(b) + 1e-3));
                }
        CHECK_MSG(worst < 1e-4, "%s: worst relative difference to the rectangle %.3g", variants[i], worst);
        pbdr_image_release(img);
    }
    pbdr_image_release(ref);
    pbdr_context_release(ctx);
}

TEST(scene_bitmap_texture_orientation)
{
    /* A 2x2 nearest-filtered bitmap on the canonical rectangle, seen head-on
     * and lit by a directional light of irradiance pi (so L = albedo).
     * Mitsuba: rectangle uv = ((x + 1) / 2, (y + 1) / 2), bitmap row 0 (the
     * file's top row) at v = 0, column 0 at u = 0. The camera at +z looking
     * at -z with up +y draws world -x on the left and -y at the bottom, so
     * the image's bottom-left quadrant shows texel (row 0, col 0), the
     * bottom-right (row 0, col 1), the top-left (row 1, col 0). */
    static const float tex[2 * 2 * 3] = {
        1.0f, 0.0f, 0.0f, /* row 0, col 0: red */
        0.0f, 1.0f, 0.0f, /* row 0, col 1: green */
        0.0f, 0.0f, 1.0f, /* row 1, col 0: blue */
        0.5f, 0.5f, 0.5f, /* row 1, col 1: grey */
    };
    pbdr_context *ctx = test_context(0);
    write_exr(ctx, "quads.exr", 2, 2, tex);
    const char *xml =
        "<scene version='3.0.0'>"
        "<integrator type='path'><integer name='max_depth' value='2'/></integrator>"
        "<sensor type='perspective'><float name='fov' value='40'/>"
        "<transform name='to_world'><lookat origin='0,0,4' target='0,0,0' up='0,1,0'/></transform>"
        "<film type='hdrfilm'><integer name='width' value='64'/><integer name='height' value='64'/>"
        "<rfilter type='box'/></film></sensor>"
        "<emitter type='directional'><vector name='direction' value='0,0,-1'/>"
        "<rgb name='irradiance' value='3.14159265358979'/></emitter>"
        "<shape type='rectangle'><bsdf type='diffuse'><texture type='bitmap' name='reflectance'>"
        "<string name='filename' value='quads.exr'/><string name='filter_type' value='nearest'/>"
        "</texture></bsdf></shape>"
        "</scene>";
    pbdr_image *img = test_render_xml(ctx, xml, test_tmpdir(), 4, 141);
    /* World point (wx, wy, 0) is at film x = 32 (1 - lx / t), lx = -wx / 4. */
    const double t = tan(deg(20));
    struct {
        double wx, wy;
        int texel;
        const char *where;
    } probes[] = {
        {-0.5, -0.5, 0, "bottom-left"}, {0.5, -0.5, 1, "bottom-right"}, {-0.5, 0.5, 2, "top-left"}, {0.5, 0.5, 3, "top-right"},
    };
    for (int i = 0; i < 4; i++) {
        int fx = (int)floor(32 * (1 + probes[i].wx / 4 / t)), fy = (int)floor(32 * (1 - probes[i].wy / 4 / t));
        const float *p = pixel(img, fx, fy), *e = tex + 3 * probes[i].texel;
        CHECK_MSG(fabs(p[0] - e[0]) < 1e-4 && fabs(p[1] - e[1]) < 1e-4 && fabs(p[2] - e[2]) < 1e-4,
                  "%s quadrant (pixel %d,%d) shows (%.3f, %.3f, %.3f), expected texel %d (%.3f, %.3f, %.3f)",
                  probes[i].where, fx, fy, p[0], p[1], p[2], probes[i].texel, e[0], e[1], e[2]);
    }
    pbdr_image_release(img);
    pbdr_context_release(ctx);
}

/* ------------------------------------------------------------- furnaces */

static void check_all_pixels(const char *what, pbdr_image *img, double expected, double tol)
{
    int w = pbdr_image_width(img), h = pbdr_image_height(img), bad = 0;
    double worst = 0;
    for (int y = 0; y < h; y++)
        for (int x = 0; x < w; x++)
            for (int ch = 0; ch < 3; ch++) {
                double d = fabs(pixel(img, x, y)[ch] - expected);
                worst = fmax(worst, d);
                bad += d > tol;
            }
    CHECK_MSG(bad == 0, "%s: %d channel values deviate from %g by more than %g (worst %.3g)", what, bad, expected, tol,
              worst);
}

TEST(scene_dielectric_furnace)
{
    /* Smooth glass (R + T = 1) in a unit environment: a path's weight is
     * T / eta^2 entering and T eta^2 leaving (radiance / n^2 is invariant),
     * the lobes are chosen with probability F and 1 - F, so every escaping
     * path carries exactly 1. With Russian roulette out of reach every pixel
     * is 1 up to rounding; with the default rr_depth the mean is 1. A sphere,
     * a rotated cube (total internal reflection) and a diamond sphere. */
    static const char *objects =
        "<shape type='sphere'><point name='center' value='-0.8,0,0'/><float name='radius' value='0.7'/>"
        "<bsdf type='dielectric'/></shape>"
        "<shape type='cube'><transform name='to_world'><scale value='0.5'/><rotate x='1' angle='30'/>"
        "<rotate y='1' angle='40'/><translate x='0.8'/></transform><bsdf type='dielectric'/></shape>"
        "<shape type='sphere'><point name='center' value='0,0.9,-0.5'/><float name='radius' value='0.4'/>"
        "<bsdf type='dielectric'><string name='int_ior' value='diamond'/></bsdf></shape>";
    pbdr_context *ctx = test_context(0);
    for (int rr = 0; rr < 2; rr++) {
        char xml[4096];
        snprintf(xml, sizeof xml,
                 "<scene version='3.0.0'>"
                 "<integrator type='path'><integer name='rr_depth' value='%d'/></integrator>"
                 "<sensor type='perspective'><float name='fov' value='50'/>"
                 "<transform name='to_world'><lookat origin='0,0.5,4' target='0,0.2,0' up='0,1,0'/></transform>"
                 "<film type='hdrfilm'><integer name='width' value='32'/><integer name='height' value='32'/>"
                 "<rfilter type='box'/></film></sensor>"
                 "<emitter type='constant'><rgb name='radiance' value='1'/></emitter>%s"
                 "</scene>",
                 rr ? 5 : 100000, objects);
        pbdr_image *img = test_render_xml(ctx, xml, test_tmpdir(), 32, 151 + rr);
        if (!rr) {
            check_all_pixels("glass furnace", img, 1.0, 1e-4);
        } else {
            stat_acc a = {0, 0, 0};
            for (int y = 0; y < 32; y++)
                for (int x = 0; x < 32; x++)
                    acc_add(&a, pixel(img, x, y)[0]);
            CHECK_MSG(fabs(acc_mean(&a) - 1.0) < 4 * acc_sem(&a) + 1e-4, "glass furnace with RR: mean %.5f (sem %.5f)",
                      acc_mean(&a), acc_sem(&a));
        }
        pbdr_image_release(img);
    }
    /* Seen from inside the glass, the unit environment has radiance eta^2
     * (radiance / n^2 is conserved; Mitsuba's refraction weight eta_ti^2 in
     * radiance mode), whatever the internal reflections on the way out. */
    const char *inside =
        "<scene version='3.0.0'>"
        "<integrator type='path'><integer name='rr_depth' value='100000'/></integrator>"
        "<sensor type='perspective'><float name='fov' value='60'/>"
        "<transform name='to_world'><lookat origin='0.3,0.2,0.1' target='0,0,-1' up='0,1,0'/></transform>"
        "<film type='hdrfilm'><integer name='width' value='16'/><integer name='height' value='16'/>"
        "<rfilter type='box'/></film></sensor>"
        "<emitter type='constant'><rgb name='radiance' value='1'/></emitter>"
        "<shape type='sphere'><bsdf type='dielectric'><float name='int_ior' value='1.5'/>"
        "<float name='ext_ior' value='1'/></bsdf></shape>"
        "</scene>";
    pbdr_image *img = test_render_xml(ctx, inside, test_tmpdir(), 16, 153);
    check_all_pixels("inside glass", img, 2.25, 1e-4);
    pbdr_image_release(img);
    pbdr_context_release(ctx);
}

TEST(scene_conductor_furnace)
{
    /* Mitsuba's conductor with material 'none' is a perfect mirror (eta 0,
     * k 1: Fresnel 1 at every angle): a mirror sphere and a mirror cube that
     * see each other in a unit environment render exactly 1. A conductor of
     * explicit eta, k seen at normal incidence reflects
     * specular_reflectance * ((n - 1)^2 + k^2) / ((n + 1)^2 + k^2). */
    const char *mirror =
        "<scene version='3.0.0'>"
        "<integrator type='path'><integer name='rr_depth' value='100000'/></integrator>"
        "<sensor type='perspective'><float name='fov' value='50'/>"
        "<transform name='to_world'><lookat origin='0,0.5,4' target='0,0,0' up='0,1,0'/></transform>"
        "<film type='hdrfilm'><integer name='width' value='32'/><integer name='height' value='32'/>"
        "<rfilter type='box'/></film></sensor>"
        "<emitter type='constant'><rgb name='radiance' value='1'/></emitter>"
        "<shape type='sphere'><point name='center' value='-0.6,0,0'/><float name='radius' value='0.6'/>"
        "<bsdf type='conductor'/></shape>"
        "<shape type='cube'><transform name='to_world'><scale value='0.5'/><rotate y='1' angle='30'/>"
        "<translate x='0.7'/></transform><bsdf type='conductor'><string name='material' value='none'/></bsdf></shape>"
        "</scene>";
    pbdr_context *ctx = test_context(0);
    pbdr_image *img = test_render_xml(ctx, mirror, test_tmpdir(), 16, 161);
    check_all_pixels("mirror furnace", img, 1.0, 1e-5);
    pbdr_image_release(img);

    const double n[3] = {0.2, 1.0, 1.5}, k[3] = {3.0, 2.0, 0.0}, spec = 0.5;
    const char *metal =
        "<scene version='3.0.0'>"
        "<sensor type='perspective'><float name='fov' value='10'/>"
        "<transform name='to_world'><lookat origin='0,0,5' target='0,0,0' up='0,1,0'/></transform>"
        "<film type='hdrfilm'><integer name='width' value='15'/><integer name='height' value='15'/>"
        "<rfilter type='box'/></film></sensor>"
        "<emitter type='constant'><rgb name='radiance' value='1'/></emitter>"
        "<shape type='sphere'><bsdf type='conductor'><rgb name='eta' value='0.2,1.0,1.5'/>"
        "<rgb name='k' value='3.0,2.0,0.0'/><rgb name='specular_reflectance' value='0.5'/></bsdf></shape>"
        "</scene>";
    img = test_render_xml(ctx, metal, test_tmpdir(), 16, 162);
    for (int ch = 0; ch < 3; ch++) {
        double F0 = ((n[ch] - 1) * (n[ch] - 1) + k[ch] * k[ch]) / ((n[ch] + 1) * (n[ch] + 1) + k[ch] * k[ch]);
        CHECK_NEAR(pixel(img, 7, 7)[ch], spec * F0, 2e-3 * spec * F0);
    }
    pbdr_image_release(img);
    pbdr_context_release(ctx);
}

/* Plugin names in any case, as Mitsuba 3 loads them where its plugin files
 * are found case-insensitively (macOS, Windows: mitsuba-data's
 * principled_blend_creation scenes use type="Rectangle" and "Sphere"): the
 * scene renders bitwise as its lower-case spelling; an unknown name stays
 * an error. */
TEST(scene_plugin_names_in_any_case)
{
    static const char scene[] =
        "<scene version='3.0.0'><integrator type='%s'/>"
        "<sensor type='%s'><transform name='to_world'><lookat origin='0,0,4' target='0,0,0' up='0,1,0'/></transform>"
        "<film type='hdrfilm'><integer name='width' value='12'/><integer name='height' value='10'/></film></sensor>"
        "<emitter type='constant'><rgb name='radiance' value='0.7'/></emitter>"
        "<shape type='%s'><bsdf type='%s'><rgb name='reflectance' value='0.3, 0.5, 0.7'/></bsdf></shape>"
        "<shape type='%s'><transform name='to_world'><translate z='-1'/><scale value='3'/></transform></shape>"
        "</scene>";
    char lower[2048], mixed[2048];
    snprintf(lower, sizeof lower, scene, "path", "perspective", "sphere", "diffuse", "rectangle");
    snprintf(mixed, sizeof mixed, scene, "Path", "Perspective", "Sphere", "DIFFUSE", "Rectangle");
    pbdr_context *ctx = test_context(1);
    pbdr_image *a = test_render_xml(ctx, lower, test_tmpdir(), 4, 9), *b = test_render_xml(ctx, mixed, test_tmpdir(), 4, 9);
    CHECK(memcmp(pbdr_image_data(a), pbdr_image_data(b), 12 * 10 * 3 * sizeof(float)) == 0);
    double sum = 0;
    for (int i = 0; i < 12 * 10 * 3; i++)
        sum += pbdr_image_data(a)[i];
    CHECK(sum > 1.0);
    pbdr_image_release(a);
    pbdr_image_release(b);
    snprintf(mixed, sizeof mixed, scene, "path", "perspective", "Spheroid", "diffuse", "rectangle");
    pbdr_scene *sc = NULL;
    pbdr_status st = pbdr_scene_load_string(ctx, mixed, test_tmpdir(), NULL, &sc);
    CHECK_MSG(st == PBDR_ERROR_UNSUPPORTED && strstr(pbdr_last_error(ctx), "shape 'spheroid': unsupported shape type"),
              "%s", st == PBDR_OK ? "loaded" : pbdr_last_error(ctx));
    if (sc)
        pbdr_scene_release(sc);
    pbdr_context_release(ctx);
}

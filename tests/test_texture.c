/* Textures as Mitsuba 3 looks them up (src/textures/ and Dr.Jit's Texture):
 * bitmap filters, wrap modes, to_uv, raw and format; checkerboard squares;
 * mesh attributes interpolated over the hit triangle, on a light sample
 * too; volumes looked up at world positions. Expected values are computed
 * here by hand from the texel values the test wrote (which texels a lookup
 * blends, with what weights), not by the code under test. Also: every
 * texture plugin reads exactly its properties, and a named texture that no
 * parameter reads is an error (issue 14, "silent mistakes"). Derivatives of
 * every textured parameter are checked in test_bsdf_grad.c. */
#include <math.h>
#include <stdio.h>
#include <string.h>

#include "core/image.h"
#include "core/rng.h"
#include "grad_util.h"
#include "pbdr.h"
#include "test.h"
#include "transport/render.h"
#include "transport/scene.h"

/* ----------------------------------------------------------------- helpers */

/* The value the test wrote at texel (x, y), channel c of its 4x3 image. */
static float texel_value(int x, int y, int c) { return 0.05f + 0.1f * (float)x + 0.25f * (float)y + 0.01f * (float)c; }

enum { TEX_W = 4, TEX_H = 3 };

static void write_texel_image(pbdr_context *ctx, const char *name)
{
    image img;
    REQUIRE_OK(ctx, image_alloc(ctx, &img, TEX_W, TEX_H, 3));
    for (int y = 0; y < TEX_H; y++)
        for (int x = 0; x < TEX_W; x++)
            for (int c = 0; c < 3; c++)
                img.data[(y * TEX_W + x) * 3 + c] = texel_value(x, y, c);
    REQUIRE_OK(ctx, image_write(ctx, test_path(name), &img));
    image_free(&img);
}

/* A one-pixel-per-value image file: EXR (linear) or 8-bit PNG holding the
 * codes given (srgb_encoded: written as they are). */
static void write_pixels(pbdr_context *ctx, const char *name, int w, int h, int channels, const float *values,
                         int png)
{
    image img;
    REQUIRE_OK(ctx, image_alloc(ctx, &img, w, h, channels));
    memcpy(img.data, values, sizeof(float) * (size_t)w * h * channels);
    img.srgb_encoded = png;
    REQUIRE_OK(ctx, image_write(ctx, test_path(name), &img));
    image_free(&img);
}

static pbdr_scene *load(pbdr_context *ctx, const char *body)
{
    char xml[16384];
    snprintf(xml, sizeof xml, "<scene version='3.0.0'>%s</scene>", body);
    return grad_load_scene(ctx, xml);
}

/* The scene must fail with a one-line message holding fragment. */
static void expect_error(pbdr_context *ctx, const char *body, const char *fragment, int line)
{
    char xml[16384];
    snprintf(xml, sizeof xml, "<scene version='3.0.0'>%s</scene>", body);
    pbdr_scene *sc = NULL;
    if (pbdr_scene_load_string(ctx, xml, test_tmpdir(), NULL, &sc) == PBDR_OK) {
        test_fail(__FILE__, line, "scene loaded, expected an error with \"%s\"", fragment);
        pbdr_scene_release(sc);
        return;
    }
    const char *msg = pbdr_last_error(ctx);
    if (!strstr(msg, fragment) || strchr(msg, '\n'))
        test_fail(__FILE__, line, "message \"%s\" is not one line with \"%s\"", msg, fragment);
}
#define EXPECT_ERROR(ctx, body, fragment) expect_error(ctx, body, fragment, __LINE__)

static surface_hit hit_at_uv(float u, float v)
{
    surface_hit h;
    memset(&h, 0, sizeof h);
    h.uv = (vec2){u, v};
    return h;
}

/* The reflectance of the diffuse BSDF of shape i. */
static const texture *reflectance_of(const pbdr_scene *sc, size_t i)
{
    CHECK(sc->shapes[i].bsdf->type == BSDF_DIFFUSE);
    return sc->shapes[i].bsdf->diffuse.reflectance;
}

#define CHECK_V3(v, ex, ey, ez, tol)                                                                  \
    do {                                                                                              \
        vec3 v_ = (v);                                                                                \
        CHECK_NEAR(v_.x, ex, tol);                                                                    \
        CHECK_NEAR(v_.y, ey, tol);                                                                    \
        CHECK_NEAR(v_.z, ez, tol);                                                                    \
    } while (0)

/* ------------------------------------------------------------------ bitmap */

/* One diffuse rectangle per wrap mode and filter, all reading tex.exr. */
static pbdr_scene *load_wrap_scene(pbdr_context *ctx)
{
    static const char *const wraps[] = {"repeat", "mirror", "clamp"};
    char body[8192] = "";
    for (int f = 0; f < 2; f++)
        for (int w = 0; w < 3; w++)
            snprintf(body + strlen(body), sizeof body - strlen(body),
                     "<shape type='rectangle'><bsdf type='diffuse'><texture type='bitmap' name='reflectance'>"
                     "<string name='filename' value='tex.exr'/><string name='wrap_mode' value='%s'/>"
                     "<string name='filter_type' value='%s'/></texture></bsdf></shape>",
                     wraps[w], f ? "nearest" : "bilinear");
    return load(ctx, body);
}

/* Texel (x, y) channel c as the test wrote it; a lookup blending texels
 * (x0, y) and (x1, y) with weights 1 - a and a. */
static vec3 texel(int x, int y) { return v3(texel_value(x, y, 0), texel_value(x, y, 1), texel_value(x, y, 2)); }
static vec3 blend(int x0, int x1, int y, float a)
{
    return vadd(vscale(texel(x0, y), 1.f - a), vscale(texel(x1, y), a));
}

TEST(texture_bitmap_bilinear_wraps_as_mitsuba)
{
    pbdr_context *ctx = test_context(1);
    write_texel_image(ctx, "tex.exr");
    pbdr_scene *sc = load_wrap_scene(ctx);
    /* v at row 1's centre: (1 + 0.5) / 3, so only row 1 is read */
    float v = 1.5f / 3.f;
    /* u -> x = 4u - 0.5; the texels by hand (Dr.Jit: mirror maps -1 to 0
     * and 4 to 3, period 8; clamp keeps the edge) */
    static const struct {
        float u;
        int x0[3], x1[3]; /* repeat, mirror, clamp */
        float a;
    } cases[] = {
        {0.375f, {1, 1, 1}, {2, 2, 2}, 0.0f},       /* x = 1: texel 1's centre */
        {0.4375f, {1, 1, 1}, {2, 2, 2}, 0.25f},     /* x = 1.25 */
        {0.0625f, {3, 0, 0}, {0, 0, 0}, 0.75f},     /* x = -0.25: texels -1, 0 */
        {1.0f, {3, 3, 3}, {0, 3, 3}, 0.5f},         /* x = 3.5: texels 3, 4 */
        {1.75f, {2, 1, 3}, {3, 0, 3}, 0.5f},        /* x = 6.5: texels 6, 7 */
        {-0.6f, {1, 2, 0}, {2, 1, 0}, 0.1f},        /* x = -2.9: texels -3, -2 */
    };
    for (size_t k = 0; k < sizeof cases / sizeof cases[0]; k++)
        for (int w = 0; w < 3; w++) {
            surface_hit h = hit_at_uv(cases[k].u, v);
            vec3 e = blend(cases[k].x0[w], cases[k].x1[w], 1, cases[k].a);
            CHECK_V3(texture_eval(reflectance_of(sc, (size_t)w), &h), e.x, e.y, e.z, 2e-6);
        }
    /* both axes at once: x = 0.75, y = 4 * 0.9 / ... (v = 0.4: y = 0.7) */
    surface_hit h = hit_at_uv(0.3125f, 0.4f);
    vec3 top = blend(0, 1, 0, 0.75f), bottom = blend(0, 1, 1, 0.75f);
    vec3 e = vadd(vscale(top, 0.3f), vscale(bottom, 0.7f));
    CHECK_V3(texture_eval(reflectance_of(sc, 0), &h), e.x, e.y, e.z, 2e-6);
    /* v beyond the last row's centre: rows 2 and 3 -> repeat 0, mirror 2, clamp 2 (v = 0.95: y = 2.35) */
    h = hit_at_uv(0.375f, 0.95f);
    vec3 r2 = texel(1, 2);
    vec3 rep = vadd(vscale(r2, 0.65f), vscale(texel(1, 0), 0.35f));
    CHECK_V3(texture_eval(reflectance_of(sc, 0), &h), rep.x, rep.y, rep.z, 2e-6);
    CHECK_V3(texture_eval(reflectance_of(sc, 1), &h), r2.x, r2.y, r2.z, 2e-6);
    CHECK_V3(texture_eval(reflectance_of(sc, 2), &h), r2.x, r2.y, r2.z, 2e-6);
    /* texture_eval_weights names the same texels */
    size_t idx[4];
    float wt[4];
    CHECK(texture_eval_weights(reflectance_of(sc, 1), (vec2){1.75f, 0.5f}, idx, wt) == 4);
    CHECK(idx[0] == 1 * TEX_W + 1 && idx[1] == 1 * TEX_W + 0);
    CHECK_NEAR(wt[0] + wt[2], 0.5, 1e-6);
    pbdr_scene_release(sc);
    pbdr_context_release(ctx);
}

TEST(texture_bitmap_nearest_reads_floor_uv_times_res)
{
    pbdr_context *ctx = test_context(1);
    write_texel_image(ctx, "tex.exr");
    pbdr_scene *sc = load_wrap_scene(ctx);
    /* Dr.Jit's nearest filter: texel floor(u * 4), no half-texel shift */
    static const struct {
        float u;
        int x[3]; /* repeat, mirror, clamp */
    } cases[] = {
        {0.25f, {1, 1, 1}},   {0.2499f, {0, 0, 0}}, {0.99f, {3, 3, 3}},
        {-0.01f, {3, 0, 0}},  {1.3f, {1, 2, 3}},    {-1.1f, {3, 3, 0}},
    };
    for (size_t k = 0; k < sizeof cases / sizeof cases[0]; k++)
        for (int w = 0; w < 3; w++) {
            surface_hit h = hit_at_uv(cases[k].u, 0.7f); /* row floor(2.1) = 2 */
            vec3 e = texel(cases[k].x[w], 2);
            CHECK_MSG(vlen(vsub(texture_eval(reflectance_of(sc, 3 + (size_t)w), &h), e)) < 1e-6,
                      "nearest at u = %g, wrap %d: texel %d expected", cases[k].u, w, cases[k].x[w]);
        }
    pbdr_scene_release(sc);
    pbdr_context_release(ctx);
}

/* to_uv: Mitsuba composes the transform's operations left to right into
 * uv' = M uv, and reads a 4x4 matrix's upper-left 2x2 block with its
 * translation column (Transform4f::extract). */
TEST(texture_bitmap_to_uv)
{
    pbdr_context *ctx = test_context(1);
    write_texel_image(ctx, "tex.exr");
    pbdr_scene *sc = load(ctx,
                          "<shape type='rectangle'><bsdf type='diffuse'><texture type='bitmap' name='reflectance'>"
                          "<string name='filename' value='tex.exr'/>"
                          "<transform name='to_uv'><scale value='2'/><translate value='-.5,-.5, 0'/></transform>"
                          "</texture></bsdf></shape>"
                          "<shape type='rectangle'><bsdf type='diffuse'><texture type='bitmap' name='reflectance'>"
                          "<string name='filename' value='tex.exr'/><string name='wrap_mode' value='clamp'/>"
                          "<transform name='to_uv'><matrix value='0 1 7 0.25  1 0 9 0  5 6 1 0  0 0 0 1'/>"
                          "</transform></texture></bsdf></shape>");
    /* uv' = 2 uv - 0.5: uv (0.4375, 0.5) -> (0.375, 0.5): texel (1, 1)'s centre */
    surface_hit h = hit_at_uv(0.4375f, 0.5f);
    vec3 e = texel(1, 1);
    CHECK_V3(texture_eval(reflectance_of(sc, 0), &h), e.x, e.y, e.z, 2e-6);
    /* u' = v + 0.25, v' = u (the z entries are ignored): uv (0.5 / 3, 0.125) -> (0.375, 0.5 / 3) */
    h = hit_at_uv(0.5f / 3.f, 0.125f);
    e = texel(1, 0);
    CHECK_V3(texture_eval(reflectance_of(sc, 1), &h), e.x, e.y, e.z, 2e-6);
    pbdr_scene_release(sc);
    pbdr_context_release(ctx);
}

static double srgb_decode(double v) { return v <= 0.04045 ? v / 12.92 : pow((v + 0.055) / 1.055, 2.4); }

/* PNG values are sRGB-decoded unless raw; a gray image is broadcast; a
 * scalar parameter reads an RGB image's luminance; format rounds as
 * Mitsuba's storage (uint8 quantises, float16 rounds to half precision). */
TEST(texture_bitmap_raw_format_and_channels)
{
    pbdr_context *ctx = test_context(1);
    float codes[3] = {128.f / 255.f, 64.f / 255.f, 250.f / 255.f}, gray[1] = {200.f / 255.f};
    write_pixels(ctx, "rgb.png", 1, 1, 3, codes, 1);
    write_pixels(ctx, "gray.png", 1, 1, 1, gray, 1);
    float lin[3] = {0.61f, 1.f / 3.f, 1e-6f}, big[3] = {0.5f, 70000.f, 0.5f};
    write_pixels(ctx, "lin.exr", 1, 1, 3, lin, 0);
    write_pixels(ctx, "big.exr", 1, 1, 3, big, 0);
    pbdr_scene *sc = load(ctx,
                          "<shape type='rectangle'><bsdf type='diffuse'><texture type='bitmap' name='reflectance'>"
                          "<string name='filename' value='rgb.png'/></texture></bsdf></shape>"
                          "<shape type='rectangle'><bsdf type='diffuse'><texture type='bitmap' name='reflectance'>"
                          "<string name='filename' value='rgb.png'/><boolean name='raw' value='true'/>"
                          "<boolean name='accel' value='false'/></texture></bsdf></shape>"
                          "<shape type='rectangle'><bsdf type='diffuse'><texture type='bitmap' name='reflectance'>"
                          "<string name='filename' value='gray.png'/></texture></bsdf></shape>"
                          "<shape type='rectangle'><bsdf type='diffuse'><texture type='bitmap' name='reflectance'>"
                          "<string name='filename' value='lin.exr'/><string name='format' value='uint8'/>"
                          "</texture></bsdf></shape>"
                          "<shape type='rectangle'><bsdf type='diffuse'><texture type='bitmap' name='reflectance'>"
                          "<string name='filename' value='lin.exr'/><string name='format' value='float16'/>"
                          "</texture></bsdf></shape>"
                          "<shape type='rectangle'><bsdf type='diffuse'><texture type='bitmap' name='reflectance'>"
                          "<string name='filename' value='rgb.png'/><string name='format' value='uint8'/>"
                          "</texture></bsdf></shape>"
                          "<shape type='rectangle'><bsdf type='roughconductor'><texture type='bitmap' name='alpha'>"
                          "<string name='filename' value='lin.exr'/></texture></bsdf></shape>");
    surface_hit h = hit_at_uv(0.3f, 0.6f);
    CHECK_V3(texture_eval(reflectance_of(sc, 0), &h), srgb_decode(128 / 255.0), srgb_decode(64 / 255.0),
             srgb_decode(250 / 255.0), 1e-5);
    CHECK_V3(texture_eval(reflectance_of(sc, 1), &h), 128 / 255.0, 64 / 255.0, 250 / 255.0, 1e-6);
    double g = srgb_decode(200 / 255.0);
    CHECK_V3(texture_eval(reflectance_of(sc, 2), &h), g, g, g, 1e-5);
    /* uint8: round(0.61 * 255) = 156, round(255 / 3) = 85, round(255e-6) = 0 */
    CHECK_V3(texture_eval(reflectance_of(sc, 3), &h), 156 / 255.0, 85 / 255.0, 0.0, 1e-7);
    /* float16: 1/3 -> 1365 / 4096; 1e-6 -> 17 * 2^-24 (subnormal); 0.61 -> 1249 / 2048 */
    CHECK_V3(texture_eval(reflectance_of(sc, 4), &h), 1249.0 / 2048.0, 1365.0 / 4096.0, 17.0 / 16777216.0, 1e-9);
    /* uint8 keeps an 8-bit file's codes (decoded on lookup) */
    CHECK_V3(texture_eval(reflectance_of(sc, 5), &h), srgb_decode(128 / 255.0), srgb_decode(64 / 255.0),
             srgb_decode(250 / 255.0), 1e-5);
    const texture *alpha = sc->shapes[6].bsdf->conductor.rough.alpha_u;
    CHECK(alpha->channels == 1);
    CHECK_NEAR(texture_eval1(alpha, &h), 0.212671 * 0.61 + 0.715160 / 3.0 + 0.072169e-6, 1e-6);
    pbdr_scene_release(sc);
    EXPECT_ERROR(ctx,
                 "<shape type='rectangle'><bsdf type='diffuse'><texture type='bitmap' name='reflectance'>"
                 "<string name='filename' value='big.exr'/><string name='format' value='fp16'/></texture></bsdf>"
                 "</shape>",
                 "texture 'bitmap': pixel 0 exceeds the range of format 'float16'");
    EXPECT_ERROR(ctx,
                 "<shape type='rectangle'><bsdf type='diffuse'><texture type='bitmap' name='reflectance'>"
                 "<string name='filename' value='big.exr'/><string name='format' value='half'/></texture></bsdf>"
                 "</shape>",
                 "parameter 'format' must be one of 'auto', 'variant', 'float16', 'fp16', 'uint8', not 'half'");
    EXPECT_ERROR(ctx,
                 "<shape type='rectangle'><bsdf type='diffuse'><texture type='bitmap' name='reflectance'>"
                 "<string name='filename' value='rgb.png'/><string name='wrap_mode' value='border'/></texture></bsdf>"
                 "</shape>",
                 "parameter 'wrap_mode' must be one of 'repeat', 'mirror', 'clamp', not 'border'");
    EXPECT_ERROR(ctx,
                 "<shape type='rectangle'><bsdf type='diffuse'><texture type='bitmap' name='reflectance'>"
                 "<string name='filename' value='rgb.png'/><float name='gamma' value='2'/></texture></bsdf></shape>",
                 "texture 'bitmap' has no parameter 'gamma'");
    pbdr_context_release(ctx);
}

/* ------------------------------------------------------------ checkerboard */

/* Mitsuba's checkerboard: per axis whether frac(uv') > 1/2; colours show
 * color0 where the axes agree, scalars (its eval_1) where they differ. */
TEST(texture_checkerboard_squares)
{
    pbdr_context *ctx = test_context(1);
    write_texel_image(ctx, "tex.exr");
    pbdr_scene *sc = load(ctx,
                          "<shape type='rectangle'><bsdf type='diffuse'>"
                          "<texture type='checkerboard' name='reflectance'>"
                          "<rgb name='color0' value='0.1, 0.2, 0.3'/><rgb name='color1' value='0.6, 0.5, 0.4'/>"
                          "<transform name='to_uv'><scale value='4'/></transform></texture></bsdf></shape>"
                          "<shape type='rectangle'><bsdf type='roughconductor'>"
                          "<texture type='checkerboard' name='alpha'>"
                          "<float name='color0' value='0.05'/><float name='color1' value='0.3'/>"
                          "<transform name='to_uv'><scale value='4'/></transform></texture></bsdf></shape>"
                          "<shape type='rectangle'><bsdf type='diffuse'>"
                          "<texture type='checkerboard' name='reflectance'>"
                          "</texture></bsdf></shape>"
                          "<shape type='rectangle'><bsdf type='diffuse'>"
                          "<texture type='checkerboard' name='reflectance'>"
                          "<texture type='bitmap' name='color1'><string name='filename' value='tex.exr'/></texture>"
                          "</texture></bsdf></shape>");
    static const struct {
        float u, v;
        int agree;
    } cases[] = {
        {0.1f, 0.1f, 1},    /* uv' (0.4, 0.4) */
        {0.2f, 0.1f, 0},    /* (0.8, 0.4) */
        {0.2f, 0.2f, 1},    /* (0.8, 0.8) */
        {-0.05f, 0.1f, 0},  /* (-0.2, 0.4): frac 0.8 */
        {0.36f, -0.2f, 1},  /* (1.44, -0.8): frac 0.44, 0.2 */
        {0.125f, 0.13f, 0}, /* (0.5, 0.52): 0.5 is not above 1/2 */
    };
    const texture *rough = sc->shapes[1].bsdf->conductor.rough.alpha_u;
    for (size_t k = 0; k < sizeof cases / sizeof cases[0]; k++) {
        surface_hit h = hit_at_uv(cases[k].u, cases[k].v);
        vec3 c = texture_eval(reflectance_of(sc, 0), &h);
        if (cases[k].agree)
            CHECK_V3(c, 0.1, 0.2, 0.3, 1e-7);
        else
            CHECK_V3(c, 0.6, 0.5, 0.4, 1e-7);
        CHECK_NEAR(texture_eval1(rough, &h), cases[k].agree ? 0.3 : 0.05, 1e-7);
    }
    /* defaults 0.4 and 0.2, no to_uv: squares of half the uv square */
    surface_hit h = hit_at_uv(0.1f, 0.1f);
    CHECK_V3(texture_eval(reflectance_of(sc, 2), &h), 0.4, 0.4, 0.4, 1e-7);
    h = hit_at_uv(0.7f, 0.1f);
    CHECK_V3(texture_eval(reflectance_of(sc, 2), &h), 0.2, 0.2, 0.2, 1e-7);
    /* a textured square reads its texture at the hit's own uv */
    h = hit_at_uv(0.625f, 0.5f); /* squares differ -> color1: texel (2, 1)'s centre */
    vec3 e = blend(2, 3, 1, 0.0f);
    CHECK_V3(texture_eval(reflectance_of(sc, 3), &h), e.x, e.y, e.z, 2e-6);
    /* parameters as Mitsuba's traverse(): <key>.color0.value, a nested texture's data */
    size_t names = 0;
    for (size_t i = 0; i < sc->params.count; i++)
        names += strstr(sc->params.items[i].name, ".reflectance.color0.value") != NULL ||
                 strstr(sc->params.items[i].name, ".reflectance.color1.data") != NULL ||
                 strstr(sc->params.items[i].name, ".alpha.color1.value") != NULL;
    CHECK_MSG(names == 5, "%zu of the checkerboards' 5 parameters found", names);
    pbdr_scene_release(sc);
    EXPECT_ERROR(ctx,
                 "<shape type='rectangle'><bsdf type='diffuse'><texture type='checkerboard' name='reflectance'>"
                 "<rgb name='color0' value='1.5'/></texture></bsdf></shape>",
                 "texture 'checkerboard': 'color0' must lie in [0, 1]");
    EXPECT_ERROR(ctx,
                 "<shape type='rectangle'><bsdf type='diffuse'><texture type='checkerboard' name='reflectance'>"
                 "<float name='scale' value='2'/></texture></bsdf></shape>",
                 "texture 'checkerboard' has no parameter 'scale'");
    pbdr_context_release(ctx);
}

/* ---------------------------------------------------------- mesh attribute */

static surface_hit hit_on(const shape *s, uint32_t prim, float b1, float b2)
{
    surface_hit h;
    memset(&h, 0, sizeof h);
    h.shape = s;
    h.prim = prim;
    h.bary = (vec2){b1, b2};
    return h;
}

TEST(texture_mesh_attribute_interpolates_vertices_and_reads_faces)
{
    pbdr_context *ctx = test_context(1);
    grad_write_attribute_quad("quad.ply", grad_quad_vertex_color);
    pbdr_scene *sc = load(ctx,
                          "<texture type='mesh_attribute' id='vc'><string name='name' value='vertex_color'/>"
                          "<float name='scale' value='0.5'/></texture>"
                          "<shape type='ply' id='quad'><string name='filename' value='quad.ply'/>"
                          "<bsdf type='diffuse'><ref name='reflectance' id='vc'/></bsdf></shape>"
                          "<shape type='ply' id='quad2'><string name='filename' value='quad.ply'/>"
                          "<bsdf type='diffuse'><texture type='mesh_attribute' name='reflectance'>"
                          "<string name='name' value='face_color'/></texture></bsdf></shape>"
                          "<shape type='ply' id='quad3'><string name='filename' value='quad.ply'/>"
                          "<bsdf type='diffuse'><texture type='mesh_attribute' name='reflectance'>"
                          "<string name='name' value='vertex_weight'/></texture></bsdf></shape>"
                          "<shape type='ply' id='quad4'><string name='filename' value='quad.ply'/>"
                          "<bsdf type='roughconductor'><texture type='mesh_attribute' name='alpha'>"
                          "<string name='name' value='face_weight'/><float name='scale' value='2'/></texture>"
                          "</bsdf></shape>"
                          "<shape type='sphere' id='ball'><bsdf type='diffuse'><ref name='reflectance' id='vc'/></bsdf>"
                          "</shape>");
    /* triangle 1 = vertices 0 2 3; barycentrics (b1, b2) = (0.2, 0.3): weights 0.5, 0.2, 0.3 */
    surface_hit h = hit_on(&sc->shapes[0], 1, 0.2f, 0.3f);
    vec3 e;
    float ev[3];
    for (int c = 0; c < 3; c++)
        ev[c] = 0.5f * (0.5f * grad_quad_vertex_color[0][c] + 0.2f * grad_quad_vertex_color[2][c] +
                        0.3f * grad_quad_vertex_color[3][c]);
    CHECK_V3(texture_eval(reflectance_of(sc, 0), &h), ev[0], ev[1], ev[2], 1e-6);
    h.shape = &sc->shapes[1];
    e = v3(grad_quad_face_color[1][0], grad_quad_face_color[1][1], grad_quad_face_color[1][2]);
    CHECK_V3(texture_eval(reflectance_of(sc, 1), &h), e.x, e.y, e.z, 1e-7);
    /* a 1-channel attribute is broadcast to a colour */
    h = hit_on(&sc->shapes[2], 0, 0.6f, 0.1f); /* triangle 0 = 0 1 2: weights 0.3, 0.6, 0.1 */
    float w = 0.3f * grad_quad_vertex_weight[0] + 0.6f * grad_quad_vertex_weight[1] + 0.1f * grad_quad_vertex_weight[2];
    CHECK_V3(texture_eval(reflectance_of(sc, 2), &h), w, w, w, 1e-6);
    h.shape = &sc->shapes[3];
    CHECK_NEAR(texture_eval1(sc->shapes[3].bsdf->conductor.rough.alpha_u, &h), 2 * grad_quad_face_weight[0], 1e-7);
    /* the same texture on a shape without the attribute reads 0, as in Mitsuba */
    h = hit_on(&sc->shapes[4], 0, 0.2f, 0.3f);
    CHECK_V3(texture_eval(reflectance_of(sc, 4), &h), 0, 0, 0, 0);
    /* the attributes are the mesh's parameters (Mitsuba's Mesh::traverse) */
    static const struct {
        const char *name;
        int rows, channels;
    } expect[] = {{"quad.vertex_color", 4, 3}, {"quad.vertex_weight", 4, 1}, {"quad.face_color", 2, 3},
                  {"quad.face_weight", 2, 1}, {"quad4.face_weight", 2, 1}};
    for (size_t k = 0; k < sizeof expect / sizeof expect[0]; k++) {
        const param *p = params_find(&sc->params, expect[k].name);
        CHECK_MSG(p && p->shape[0] == expect[k].rows && p->shape[1] == expect[k].channels && p->no_grad == NULL,
                  "parameter %s", expect[k].name);
    }
    CHECK(params_find(&sc->params, "quad.vertex_color")->data[3 * 2 + 1] == grad_quad_vertex_color[2][1]);
    pbdr_scene_release(sc);
    pbdr_context_release(ctx);
}

TEST(texture_mesh_attribute_errors)
{
    pbdr_context *ctx = test_context(1);
    grad_write_attribute_quad("quad.ply", grad_quad_vertex_color);
    EXPECT_ERROR(ctx,
                 "<shape type='ply'><string name='filename' value='quad.ply'/><bsdf type='diffuse'>"
                 "<texture type='mesh_attribute' name='reflectance'><string name='name' value='vertex_colour'/>"
                 "</texture></bsdf></shape>",
                 "texture 'mesh_attribute': no mesh of the scene has this attribute (it would read 0)");
    EXPECT_ERROR(ctx,
                 "<shape type='ply'><string name='filename' value='quad.ply'/><bsdf type='roughconductor'>"
                 "<texture type='mesh_attribute' name='alpha'><string name='name' value='vertex_color'/>"
                 "</texture></bsdf></shape>",
                 "a scalar reads an attribute of 1 channel; the meshes' have more (it would read 0)");
    EXPECT_ERROR(ctx,
                 "<shape type='ply'><string name='filename' value='quad.ply'/><bsdf type='diffuse'>"
                 "<texture type='mesh_attribute' name='reflectance'><string name='name' value='color'/>"
                 "</texture></bsdf></shape>",
                 "the attribute name must start with 'vertex_' or 'face_', not 'color'");
    EXPECT_ERROR(ctx,
                 "<shape type='ply'><string name='filename' value='quad.ply'/><bsdf type='diffuse'>"
                 "<texture type='mesh_attribute' name='reflectance'></texture></bsdf></shape>",
                 "texture 'mesh_attribute': the parameter 'name' is required");
    pbdr_context_release(ctx);
}

/* A light sample on a mesh carries its triangle and barycentrics, so a
 * mesh_attribute radiance is looked up where the point is (Mitsuba's
 * area emitter builds its light-sample interaction without a shape). */
TEST(texture_mesh_attribute_on_light_samples)
{
    pbdr_context *ctx = test_context(1);
    grad_write_attribute_quad("quad.ply", grad_quad_vertex_color);
    pbdr_scene *sc = load(ctx,
                          "<shape type='ply' id='light'><string name='filename' value='quad.ply'/>"
                          "<transform name='to_world'><rotate x='1' angle='180'/><translate z='2'/></transform>"
                          "<emitter type='area'><texture type='mesh_attribute' name='radiance'>"
                          "<string name='name' value='vertex_color'/><float name='scale' value='3'/></texture>"
                          "</emitter></shape>");
    const shape *s = &sc->shapes[0];
    surface_hit ref;
    memset(&ref, 0, sizeof ref);
    ref.p = v3(0.1f, -0.2f, 0.f);
    rng r = rng_seed(5, 0);
    int sampled = 0;
    for (int i = 0; i < 200; i++) {
        emitter_sample es;
        if (!emitter_sample_direction(sc, &ref, v3(rng_next(&r), rng_next(&r), rng_next(&r)), &es))
            continue;
        sampled++;
        const surface_hit *l = &es.light;
        CHECK(l->shape == s && l->prim < 2);
        const uint32_t *t = s->indices + 3 * l->prim;
        float b[3] = {1.f - l->bary.x - l->bary.y, l->bary.x, l->bary.y};
        vec3 p = v3s(0.f), le = v3s(0.f);
        for (int k = 0; k < 3; k++) {
            const float *v = s->positions + 3 * t[k];
            p = vadd(p, vscale(v3(v[0], v[1], v[2]), b[k]));
            const float *c = grad_quad_vertex_color[t[k]];
            le = vadd(le, vscale(v3(c[0], c[1], c[2]), 3.f * b[k]));
        }
        CHECK(vlen(vsub(p, vadd(ref.p, vscale(es.wo, es.dist)))) < 1e-4f);
        CHECK(vlen(vsub(es.le, le)) < 1e-5f);
    }
    CHECK(sampled > 150);
    pbdr_scene_release(sc);
    pbdr_context_release(ctx);
}

/* An emitter whose every vertex has the colour c renders as one of
 * radiance c: by light samples and by rays that hit it alike. */
TEST(texture_mesh_attribute_emitter_renders_as_its_constant)
{
    pbdr_context *ctx = test_context(0);
    static const float uniform[4][3] = {{0.7f, 0.4f, 0.2f}, {0.7f, 0.4f, 0.2f}, {0.7f, 0.4f, 0.2f},
                                        {0.7f, 0.4f, 0.2f}};
    grad_write_attribute_quad("quad.ply", uniform);
    const char *fmt = "<scene version='3.0.0'>"
                      "<integrator type='path'><integer name='max_depth' value='3'/></integrator>"
                      "<sensor type='perspective'><float name='fov' value='60'/>"
                      "<transform name='to_world'><lookat origin='0,-3,1.5' target='0,0,0.5' up='0,0,1'/></transform>"
                      "<film type='hdrfilm'><integer name='width' value='16'/><integer name='height' value='16'/>"
                      "<rfilter type='box'/></film></sensor>"
                      "<shape type='rectangle'><transform name='to_world'><scale value='3'/></transform>"
                      "<bsdf type='diffuse'/></shape>"
                      "<shape type='ply'><string name='filename' value='quad.ply'/>"
                      "<transform name='to_world'><scale value='0.5'/><rotate x='1' angle='150'/>"
                      "<translate z='1.5'/></transform><emitter type='area'>%s</emitter></shape></scene>";
    char a[4096], b[4096];
    snprintf(a, sizeof a, fmt,
             "<texture type='mesh_attribute' name='radiance'><string name='name' value='vertex_color'/>"
             "<float name='scale' value='4'/></texture>");
    snprintf(b, sizeof b, fmt, "<rgb name='radiance' value='2.8, 1.6, 0.8'/>");
    pbdr_scene *sa = grad_load_scene(ctx, a), *sb = grad_load_scene(ctx, b);
    image ia = grad_render(ctx, sa, 16, 3), ib = grad_render(ctx, sb, 16, 3);
    double sum = 0, worst = 0;
    for (size_t i = 0; i < (size_t)16 * 16 * 3; i++) {
        sum += ib.data[i];
        worst = fmax(worst, fabs(ia.data[i] - ib.data[i]) / (fabs(ib.data[i]) + 1e-3));
    }
    CHECK(sum > 1.0); /* the floor is lit */
    CHECK_MSG(worst < 1e-4, "the attribute-lit image differs by %.3g (relative)", worst);
    image_free(&ia);
    image_free(&ib);
    pbdr_scene_release(sa);
    pbdr_scene_release(sb);
    pbdr_context_release(ctx);
}

/* ------------------------------------------------------------------ volume */

static double linear_field(int x, int y, int z) { return 0.1 + 0.02 * x + 0.05 * y + 0.1 * z; }

/* Mitsuba's volume texture: the gridvolume at the hit's world position
 * (voxel centres at (i + 0.5) / 4 of to_world's unit cube, clamped
 * outside), broadcast or as luminance by use; a constvolume's value. */
TEST(texture_volume_looks_up_world_positions)
{
    pbdr_context *ctx = test_context(1);
    grad_write_vol(ctx, "grid.vol", 4, linear_field);
    grad_write_vol3(ctx, "rgb.vol", 4, linear_field);
    write_texel_image(ctx, "tex.exr");
    const char *place = "<transform name='to_world'><scale value='2'/><translate x='1' y='2' z='3'/></transform>";
    char body[8192];
    snprintf(body, sizeof body,
             "<shape type='rectangle'><bsdf type='diffuse'><texture type='volume' name='reflectance'>"
             "<volume type='gridvolume' name='volume'><string name='filename' value='grid.vol'/>%s</volume>"
             "</texture></bsdf></shape>"
             "<shape type='rectangle'><bsdf type='roughconductor' id='m'><texture type='volume' name='alpha'>"
             "<volume type='gridvolume' name='volume'><string name='filename' value='grid.vol'/>%s</volume>"
             "</texture></bsdf></shape>"
             "<shape type='rectangle'><bsdf type='diffuse'><texture type='volume' name='reflectance'>"
             "<volume type='gridvolume' name='volume'><string name='filename' value='rgb.vol'/>%s</volume>"
             "</texture></bsdf></shape>"
             "<shape type='rectangle'><bsdf type='roughconductor'><texture type='volume' name='alpha'>"
             "<volume type='gridvolume' name='volume'><string name='filename' value='rgb.vol'/>%s</volume>"
             "</texture></bsdf></shape>"
             "<shape type='rectangle'><bsdf type='diffuse' id='c'><texture type='volume' name='reflectance'>"
             "<volume type='constvolume' name='volume'><rgb name='value' value='0.3, 0.2, 0.1'/>%s</volume>"
             "</texture></bsdf></shape>",
             place, place, place, place, place);
    pbdr_scene *sc = load(ctx, body);
    static const struct {
        float q[3];  /* point in the grid's unit cube */
        float i[3];  /* its index coordinates, clamped to [0, 3] */
    } cases[] = {
        {{0.4f, 0.5f, 0.6f}, {1.1f, 1.5f, 1.9f}},
        {{0.125f, 0.875f, 0.3f}, {0.f, 3.f, 0.7f}},
        {{-0.2f, 0.5f, 1.4f}, {0.f, 1.5f, 3.f}}, /* outside: the edge voxels (clamp) */
    };
    for (size_t k = 0; k < sizeof cases / sizeof cases[0]; k++) {
        surface_hit h;
        memset(&h, 0, sizeof h);
        h.p = v3(1.f + 2.f * cases[k].q[0], 2.f + 2.f * cases[k].q[1], 3.f + 2.f * cases[k].q[2]);
        double f = 0.1 + 0.02 * cases[k].i[0] + 0.05 * cases[k].i[1] + 0.1 * cases[k].i[2];
        CHECK_V3(texture_eval(reflectance_of(sc, 0), &h), f, f, f, 2e-6);
        CHECK_NEAR(texture_eval1(sc->shapes[1].bsdf->conductor.rough.alpha_u, &h), f, 2e-6);
        CHECK_V3(texture_eval(reflectance_of(sc, 2), &h), f, f + 0.1, f + 0.2, 2e-6);
        CHECK_NEAR(texture_eval1(sc->shapes[3].bsdf->conductor.rough.alpha_u, &h),
                   0.212671 * f + 0.715160 * (f + 0.1) + 0.072169 * (f + 0.2), 2e-6);
        CHECK_V3(texture_eval(reflectance_of(sc, 4), &h), 0.3, 0.2, 0.1, 1e-7);
    }
    const param *p = params_find(&sc->params, "m.alpha.volume.data");
    CHECK(p && p->kind == PBDR_PARAM_GRID && p->shape[0] == 4);
    CHECK(params_find(&sc->params, "c.reflectance.volume.value.value") != NULL);
    pbdr_scene_release(sc);
    EXPECT_ERROR(ctx, "<shape type='rectangle'><bsdf type='diffuse'><texture type='volume' name='reflectance'/>"
                      "</bsdf></shape>",
                 "texture 'volume': needs a nested volume named 'volume'");
    EXPECT_ERROR(ctx, "<shape type='rectangle'><bsdf type='diffuse'><texture type='volume' name='reflectance'>"
                      "<volume type='gridvolume' name='volume'><string name='filename' value='grid.vol'/></volume>"
                      "<volume type='gridvolume' name='grid'><string name='filename' value='grid.vol'/></volume>"
                      "</texture></bsdf></shape>",
                 "texture 'volume' does not take a nested volume named 'grid'");
    EXPECT_ERROR(ctx, "<shape type='rectangle'><bsdf type='diffuse'><texture type='volume' name='reflectance'>"
                      "<volume type='procedural' name='volume'/></texture></bsdf></shape>",
                 "volume 'procedural': unsupported volume type (supported: gridvolume, constvolume)");
    EXPECT_ERROR(ctx, "<shape type='rectangle'><bsdf type='diffuse'><texture type='volume' name='reflectance'>"
                      "<volume type='constvolume' name='volume'><texture type='bitmap' name='value'>"
                      "<string name='filename' value='tex.exr'/></texture></volume></texture></bsdf></shape>",
                 "a constvolume in a volume texture takes a constant 'value', not a texture");
    pbdr_context_release(ctx);
}

/* ------------------------------------------------ named textures are read */

/* Issue 14: a nested texture on a parameter that does not take one, or
 * with an unknown name, was accepted and ignored. Each plugin now takes
 * exactly the named textures it reads. */
TEST(texture_unread_named_texture_is_an_error)
{
    pbdr_context *ctx = test_context(1);
    write_texel_image(ctx, "tex.exr");
    const char *tex = "<string name='filename' value='tex.exr'/>";
    char body[4096];
    snprintf(body, sizeof body,
             "<shape type='rectangle'><bsdf type='diffuse'>\n<texture type='bitmap' name='alpha'>%s</texture>"
             "</bsdf></shape>",
             tex);
    EXPECT_ERROR(ctx, body, "<string>:2: bsdf 'diffuse' does not take a nested texture named 'alpha'");
    snprintf(body, sizeof body,
             "<shape type='rectangle'><bsdf type='conductor'><texture type='bitmap' name='alpha'>%s</texture>"
             "</bsdf></shape>",
             tex);
    EXPECT_ERROR(ctx, body, "bsdf 'conductor' does not take a nested texture named 'alpha'");
    snprintf(body, sizeof body,
             "<shape type='rectangle'><bsdf type='diffuse'><texture type='bitmap' name='reflectance'>%s</texture>"
             "<texture type='bitmap' name='reflectance'>%s</texture></bsdf></shape>",
             tex, tex);
    EXPECT_ERROR(ctx, body, "duplicate parameter 'reflectance' in bsdf 'diffuse'"); /* the XML layer's check */
    snprintf(body, sizeof body,
             "<shape type='rectangle'><bsdf type='twosided'><bsdf type='diffuse'/>"
             "<texture type='bitmap' name='reflectance'>%s</texture></bsdf></shape>",
             tex);
    EXPECT_ERROR(ctx, body, "bsdf 'twosided' does not take a nested texture named 'reflectance'");
    snprintf(body, sizeof body, "<emitter type='point'><texture type='bitmap' name='intensity'>%s</texture></emitter>",
             tex);
    EXPECT_ERROR(ctx, body, "emitter 'point' does not take a nested texture named 'intensity'");
    snprintf(body, sizeof body,
             "<shape type='rectangle'><emitter type='area'><texture type='bitmap' name='irradiance'>%s</texture>"
             "</emitter></shape>",
             tex);
    EXPECT_ERROR(ctx, body, "emitter 'area' does not take a nested texture named 'irradiance'");
    snprintf(body, sizeof body,
             "<shape type='rectangle'><bsdf type='diffuse'><texture type='checkerboard' name='reflectance'>"
             "<texture type='bitmap' name='color2'>%s</texture></texture></bsdf></shape>",
             tex);
    EXPECT_ERROR(ctx, body, "texture 'checkerboard' does not take a nested texture named 'color2'");
    snprintf(body, sizeof body,
             "<shape type='rectangle'><bsdf type='diffuse'><texture type='bitmap' name='reflectance'>%s"
             "<texture type='bitmap' name='mask'>%s</texture></texture></bsdf></shape>",
             tex, tex);
    EXPECT_ERROR(ctx, body, "texture 'bitmap' does not take a nested texture named 'mask'");
    snprintf(body, sizeof body,
             "<texture type='bitmap' id='t'>%s</texture>"
             "<shape type='rectangle'><bsdf type='diffuse'><ref name='reflectance' id='t'/></bsdf></shape>"
             "<shape type='rectangle'><bsdf type='diffuse'><ref name='diffuse_reflectance' id='t'/></bsdf></shape>",
             tex);
    EXPECT_ERROR(ctx, body, "bsdf 'diffuse' does not take a nested texture named 'diffuse_reflectance'");
    snprintf(body, sizeof body,
             "<shape type='rectangle'><bsdf type='diffuse'><texture type='bitmap'>%s</texture></bsdf></shape>", tex);
    EXPECT_ERROR(ctx, body, "bsdf 'diffuse' does not take a nested texture");
    snprintf(body, sizeof body,
             "<shape type='rectangle'><bsdf type='diffuse'><texture type='noise' name='reflectance'/></bsdf></shape>");
    EXPECT_ERROR(ctx, body,
                 "texture 'noise': unsupported texture type (supported: bitmap, checkerboard, mesh_attribute, volume, rawconstant)");
    /* the same hole for a medium's volumes */
    EXPECT_ERROR(ctx,
                 "<medium type='heterogeneous'><volume type='constvolume' name='density'>"
                 "<float name='value' value='2'/></volume></medium>",
                 "medium 'heterogeneous' does not take a nested volume named 'density'");
    /* what is read loads: a referenced texture on two parameters of two plugins */
    snprintf(body, sizeof body,
             "<texture type='bitmap' id='t'>%s</texture>"
             "<shape type='rectangle'><bsdf type='diffuse'><ref name='reflectance' id='t'/></bsdf></shape>"
             "<shape type='rectangle'><bsdf type='dielectric'><ref name='specular_reflectance' id='t'/>"
             "<ref name='specular_transmittance' id='t'/></bsdf></shape>",
             tex);
    pbdr_scene *sc = load(ctx, body);
    CHECK(sc->shapes[1].bsdf->dielectric.specular_reflectance == sc->shapes[0].bsdf->diffuse.reflectance);
    pbdr_scene_release(sc);
    pbdr_context_release(ctx);
}

/* Mitsuba's rawconstant: the value as given (no spectral conversion), a float
 * broadcast to colours, a 3-vector for colours only; a parameter `value`. */
TEST(texture_rawconstant)
{
    pbdr_context *ctx = test_context(1);
    pbdr_scene *sc = load(ctx, "<shape type='rectangle'><bsdf type='diffuse'>"
                               "<texture type='rawconstant' name='reflectance'><vector name='value' value='0.1, 0.5, 0.9'/>"
                               "</texture></bsdf></shape>"
                               "<shape type='rectangle'><bsdf type='diffuse' id='g'>"
                               "<texture type='rawconstant' name='reflectance'><float name='value' value='0.3'/>"
                               "</texture></bsdf></shape>"
                               "<shape type='rectangle'><bsdf type='roughconductor'>"
                               "<texture type='rawconstant' name='alpha'><float name='value' value='0.2'/></texture>"
                               "</bsdf></shape>");
    surface_hit h = hit_at_uv(0.3f, 0.7f);
    CHECK_V3(texture_eval(reflectance_of(sc, 0), &h), 0.1f, 0.5f, 0.9f, 0.0);
    CHECK_V3(texture_eval(reflectance_of(sc, 1), &h), 0.3f, 0.3f, 0.3f, 0.0);
    CHECK_NEAR(texture_eval1(sc->shapes[2].bsdf->conductor.rough.alpha_u, &h), 0.2f, 0.0);
    pbdr_param *p = NULL;
    REQUIRE_OK(ctx, pbdr_scene_find_param(ctx, sc, "g.reflectance.value", &p));
    CHECK(pbdr_param_size(p) == 3 && pbdr_param_data(p)[2] == 0.3f);
    pbdr_scene_release(sc);
    EXPECT_ERROR(ctx, "<shape type='rectangle'><bsdf type='roughconductor'><texture type='rawconstant' name='alpha'>"
                      "<vector name='value' value='0.1, 0.2, 0.3'/></texture></bsdf></shape>",
                 "a 3D 'value' cannot feed a scalar parameter");
    EXPECT_ERROR(ctx, "<shape type='rectangle'><bsdf type='diffuse'><texture type='rawconstant' name='reflectance'>"
                      "</texture></bsdf></shape>",
                 "the parameter 'value' is required");
    EXPECT_ERROR(ctx, "<shape type='rectangle'><bsdf type='diffuse'><texture type='rawconstant' name='reflectance'>"
                      "<float name='value' value='1.5'/></texture></bsdf></shape>",
                 "'value' must lie in [0, 1]");
    pbdr_context_release(ctx);
}

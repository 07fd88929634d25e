/* Texture and environment-map formats read through OpenImageIO
 * (core/image_oiio.cpp): BMP, TGA, Radiance HDR, PFM and PPM files written
 * here byte by byte with known pixels, JPEG files written by libjpeg (and
 * decoded by libjpeg for reference), 16-bit PNG precision, and Mitsuba's
 * semantics: integer formats are sRGB-encoded (a bitmap texture decodes
 * them unless raw), floating-point ones linear, gray / alpha kept as
 * stored, rows top first. Real scenes' textures (wood.jpg, flower.bmp) when
 * ../shared is present. Corrupt and truncated files fail naming the file. */
#include "test.h"

#include <stdint.h>
#include <stdio.h>
#include <string.h>

#include <jpeglib.h>
#include <png.h>

#include "core/fileio.h"
#include "core/image.h"
#include "pbdr.h"

/* ------------------------------------------------------ writing by hand */

typedef struct bytes {
    unsigned char data[1 << 16];
    size_t n;
} bytes;

static void put(bytes *b, const void *p, size_t n)
{
    memcpy(b->data + b->n, p, n);
    b->n += n;
}
static void put8(bytes *b, unsigned v)
{
    b->data[b->n++] = (unsigned char)v;
}
static void put16(bytes *b, unsigned v)
{
    put8(b, v & 0xff), put8(b, (v >> 8) & 0xff);
}
static void put32(bytes *b, uint32_t v)
{
    put16(b, v & 0xffff), put16(b, v >> 16);
}

/* The 8-bit sample of pixel (x, y) channel c of the test pattern. */
static unsigned pattern(int x, int y, int c)
{
    return (unsigned)(x * 37 + y * 91 + c * 53 + 7) % 256u;
}

static void read_ok(pbdr_context *ctx, const char *path, image *img, int w, int h, int channels, int srgb)
{
    REQUIRE_OK(ctx, image_read(ctx, path, img));
    CHECK_MSG(img->width == w && img->height == h && img->channels == channels && img->srgb_encoded == srgb,
              "%s: %dx%d, %d channels, srgb %d; expected %dx%d, %d, %d", path, img->width, img->height,
              img->channels, img->srgb_encoded, w, h, channels, srgb);
    if (img->width != w || img->height != h || img->channels != channels)
        exit(1);
}

/* Every sample equals pattern / 255 exactly (top row first). */
static void check_pattern(const image *img, const char *what)
{
    int bad = 0;
    for (int y = 0; y < img->height; y++)
        for (int x = 0; x < img->width; x++)
            for (int c = 0; c < img->channels; c++) {
                float want = (float)pattern(x, y, c) / 255.0f;
                float got = img->data[((size_t)y * img->width + x) * img->channels + c];
                if (got != want && bad++ < 3)
                    test_fail(__FILE__, __LINE__, "%s: pixel (%d, %d) channel %d is %.9g, not %.9g", what, x, y, c,
                              (double)got, (double)want);
            }
    CHECK(bad == 0);
}

/* A Windows BMP (BITMAPINFOHEADER, uncompressed): rows bottom-up, padded to
 * 4 bytes, BGR(A); 8 bits through a gray or a colour palette. */
static void write_bmp(const char *path, int w, int h, int bpp, int gray_palette)
{
    static bytes b;
    b.n = 0;
    size_t row = ((size_t)w * bpp / 8 + 3) / 4 * 4, palette = bpp == 8 ? 256 * 4 : 0;
    uint32_t offset = 14 + 40 + (uint32_t)palette, size = (uint32_t)(row * h);
    put(&b, "BM", 2), put32(&b, offset + size), put32(&b, 0), put32(&b, offset);
    put32(&b, 40), put32(&b, (uint32_t)w), put32(&b, (uint32_t)h), put16(&b, 1), put16(&b, (unsigned)bpp);
    put32(&b, 0), put32(&b, size), put32(&b, 2835), put32(&b, 2835), put32(&b, bpp == 8 ? 256 : 0), put32(&b, 0);
    for (int i = 0; i < (bpp == 8 ? 256 : 0); i++) /* B, G, R, 0 */
        put8(&b, gray_palette ? i : 255 - i), put8(&b, i), put8(&b, gray_palette ? i : (i * 7) % 256), put8(&b, 0);
    for (int y = h - 1; y >= 0; y--) {
        size_t start = b.n;
        for (int x = 0; x < w; x++) {
            if (bpp == 8)
                put8(&b, pattern(x, y, 0));
            else {
                put8(&b, pattern(x, y, 2)), put8(&b, pattern(x, y, 1)), put8(&b, pattern(x, y, 0));
                if (bpp == 32)
                    put8(&b, pattern(x, y, 3));
            }
        }
        while (b.n - start < row)
            put8(&b, 0);
    }
    test_write_bytes(path, b.data, b.n);
}

/* A TGA: type 2 (RGB[A]), 3 (gray) or 10 (run-length RGB), rows
 * bottom-up or (descriptor bit 5) top-down, BGR(A), with the TGA 2.0 footer
 * when asked. The run-length file codes each row as one run of its first
 * pixel's repeats (none: a run of 1) and one raw packet of the rest. */
static void write_tga(const char *path, int w, int h, int type, int bpp, int top_down, int footer)
{
    static bytes b;
    b.n = 0;
    put8(&b, 0), put8(&b, 0), put8(&b, (unsigned)type), put16(&b, 0), put16(&b, 0), put8(&b, 0);
    put16(&b, 0), put16(&b, 0), put16(&b, (unsigned)w), put16(&b, (unsigned)h), put8(&b, (unsigned)bpp);
    put8(&b, (bpp == 32 ? 8u : 0u) | (top_down ? 0x20u : 0u));
    for (int r = 0; r < h; r++) {
        int y = top_down ? r : h - 1 - r;
        for (int x = 0; x < w; x++) {
            if (type == 10 && x == 0)
                put8(&b, 0x80); /* a run of one pixel */
            if (type == 10 && x == 1)
                put8(&b, (unsigned)(w - 2)); /* a raw packet of w - 1 pixels */
            if (bpp == 8)
                put8(&b, pattern(x, y, 0));
            else {
                put8(&b, pattern(x, y, 2)), put8(&b, pattern(x, y, 1)), put8(&b, pattern(x, y, 0));
                if (bpp == 32)
                    put8(&b, pattern(x, y, 3));
            }
        }
    }
    if (footer)
        put32(&b, 0), put32(&b, 0), put(&b, "TRUEVISION-XFILE.", 18);
    test_write_bytes(path, b.data, b.n);
}

/* RGBE of pixel (x, y): mantissas and exponent chosen from the pattern. */
static void rgbe_of(int x, int y, unsigned char out[4])
{
    for (int c = 0; c < 3; c++)
        out[c] = (unsigned char)(pattern(x, y, c) | 0x80);
    out[3] = (unsigned char)(120 + (x + 2 * y) % 16);
}

/* Mitsuba's decoding (src/core/bitmap.cpp, rgbe_to_float): m * 2^(e - 136). */
static float rgbe_value(int x, int y, int c)
{
    unsigned char p[4];
    rgbe_of(x, y, p);
    return (float)p[c] * ldexpf(1.0f, (int)p[3] - 136);
}

/* A Radiance HDR: flat RGBE pixels, or (run_length) the new run-length
 * scanlines: per row 2, 2, width, then each component as runs (count >
 * 128: a repeated byte) and literals (count <= 128: that many bytes). */
static void write_hdr(const char *path, int w, int h, int run_length)
{
    static bytes b;
    b.n = 0;
    char head[128];
    int len = snprintf(head, sizeof head, "#?RADIANCE\nFORMAT=32-bit_rle_rgbe\n\n-Y %d +X %d\n", h, w);
    put(&b, head, (size_t)len);
    for (int y = 0; y < h; y++) {
        if (!run_length) {
            for (int x = 0; x < w; x++) {
                unsigned char p[4];
                rgbe_of(x, y, p);
                put(&b, p, 4);
            }
            continue;
        }
        put8(&b, 2), put8(&b, 2), put8(&b, (unsigned)w >> 8), put8(&b, (unsigned)w & 0xff);
        for (int c = 0; c < 4; c++)
            for (int x = 0; x < w; x++) {
                unsigned char p[4];
                rgbe_of(x, y, p);
                put8(&b, 1), put8(&b, p[c]); /* literals of one byte */
            }
    }
    test_write_bytes(path, b.data, b.n);
}

/* ----------------------------------------------------------------- BMP */

TEST(image_formats_bmp)
{
    pbdr_context *ctx = test_context(1);
    image img;
    const char *p24 = test_path("rgb.bmp"), *p32 = test_path("rgba.bmp"), *p8 = test_path("gray.bmp");
    write_bmp(p24, 7, 5, 24, 0); /* 21-byte rows: padded */
    read_ok(ctx, p24, &img, 7, 5, 3, 1);
    check_pattern(&img, p24);
    image_free(&img);
    write_bmp(p32, 6, 4, 32, 0);
    read_ok(ctx, p32, &img, 6, 4, 4, 1);
    check_pattern(&img, p32); /* alpha as stored, colour not premultiplied */
    image_free(&img);
    write_bmp(p8, 9, 3, 8, 1);
    read_ok(ctx, p8, &img, 9, 3, 1, 1); /* a gray palette reads as gray, as Mitsuba has it */
    check_pattern(&img, p8);
    image_free(&img);
    /* A colour palette gives its colours (Mitsuba would take the indices for gray). */
    const char *pc = test_path("palette.bmp");
    write_bmp(pc, 4, 2, 8, 0);
    read_ok(ctx, pc, &img, 4, 2, 3, 1);
    unsigned i = pattern(1, 1, 0);
    CHECK(img.data[(4 + 1) * 3 + 0] == (float)((i * 7) % 256) / 255.0f);
    CHECK(img.data[(4 + 1) * 3 + 1] == (float)i / 255.0f && img.data[(4 + 1) * 3 + 2] == (float)(255 - i) / 255.0f);
    image_free(&img);
    pbdr_context_release(ctx);
}

/* ----------------------------------------------------------------- TGA */

TEST(image_formats_tga)
{
    pbdr_context *ctx = test_context(1);
    image img;
    static const struct {
        int type, bpp, top_down, channels;
    } kinds[] = {{2, 24, 0, 3}, {2, 32, 1, 4}, {3, 8, 0, 1}, {10, 24, 0, 3}, {10, 32, 1, 4}};
    for (size_t k = 0; k < sizeof kinds / sizeof kinds[0]; k++) {
        char name[64];
        snprintf(name, sizeof name, "t%zu.tga", k);
        const char *path = test_path(name);
        write_tga(path, 6, 4, kinds[k].type, kinds[k].bpp, kinds[k].top_down, 1);
        read_ok(ctx, path, &img, 6, 4, kinds[k].channels, 1);
        check_pattern(&img, path);
        image_free(&img);
    }
    /* TGA 1.0 has no signature: known by the extension .tga, else not an image. */
    const char *v1 = test_path("v1.tga"), *renamed = test_path("v1.dat");
    write_tga(v1, 5, 3, 2, 24, 0, 0);
    read_ok(ctx, v1, &img, 5, 3, 3, 1);
    check_pattern(&img, v1);
    image_free(&img);
    write_tga(renamed, 5, 3, 2, 24, 0, 0);
    CHECK(image_read(ctx, renamed, &img) == PBDR_ERROR_PARSE);
    CHECK(strstr(pbdr_last_error(ctx), "not an image file pbdr reads") != NULL);
    pbdr_context_release(ctx);
}

/* ---------------------------------------------------- HDR, PFM, PPM */

TEST(image_formats_radiance_hdr)
{
    pbdr_context *ctx = test_context(1);
    for (int rle = 0; rle < 2; rle++) {
        const char *path = test_path(rle ? "rle.hdr" : "flat.hdr");
        int w = rle ? 19 : 5, h = 4; /* run-length scanlines need 8 <= width < 32768 */
        write_hdr(path, w, h, rle);
        image img;
        read_ok(ctx, path, &img, w, h, 3, 0); /* linear */
        int bad = 0;
        for (int y = 0; y < h; y++)
            for (int x = 0; x < w; x++)
                for (int c = 0; c < 3; c++)
                    bad += img.data[(y * w + x) * 3 + c] != rgbe_value(x, y, c);
        CHECK_MSG(bad == 0, "%s: %d samples differ from m * 2^(e - 136)", path, bad);
        image_free(&img);
    }
    pbdr_context_release(ctx);
}

TEST(image_formats_pfm_and_ppm)
{
    pbdr_context *ctx = test_context(1);
    /* PFM: rows bottom to top, the scale's sign the byte order (negative:
     * little-endian), its magnitude multiplies the values (Mitsuba's read_pfm). */
    static bytes b;
    b.n = 0;
    const char head[] = "PF\n3 2\n-2.0\n";
    put(&b, head, sizeof head - 1);
    for (int y = 1; y >= 0; y--)
        for (int x = 0; x < 3; x++)
            for (int c = 0; c < 3; c++) {
                float v = (float)(x + 3 * y) + 0.25f * (float)c - 1.5f;
                put(&b, &v, 4);
            }
    const char *pfm = test_path("t.pfm");
    test_write_bytes(pfm, b.data, b.n);
    image img;
    read_ok(ctx, pfm, &img, 3, 2, 3, 0);
    int bad = 0;
    for (int y = 0; y < 2; y++)
        for (int x = 0; x < 3; x++)
            for (int c = 0; c < 3; c++)
                bad += img.data[(y * 3 + x) * 3 + c] != 2.0f * ((float)(x + 3 * y) + 0.25f * (float)c - 1.5f);
    CHECK_MSG(bad == 0, "%d PFM samples differ", bad);
    image_free(&img);

    /* PPM (P6), maxval 255: sRGB-encoded, as stored. */
    b.n = 0;
    const char p6[] = "P6\n4 3\n255\n";
    put(&b, p6, sizeof p6 - 1);
    for (int y = 0; y < 3; y++)
        for (int x = 0; x < 4; x++)
            for (int c = 0; c < 3; c++)
                put8(&b, pattern(x, y, c));
    const char *ppm = test_path("t.ppm");
    test_write_bytes(ppm, b.data, b.n);
    read_ok(ctx, ppm, &img, 4, 3, 3, 1);
    check_pattern(&img, ppm);
    image_free(&img);
    /* Other maxvals are refused: OpenImageIO rescales them (and rounds 16-bit
     * samples off by one), Mitsuba takes them as stored. */
    for (int k = 0; k < 2; k++) {
        b.n = 0;
        const char *head16 = k ? "P6\n1 1\n65535\n" : "P6\n1 1\n100\n";
        put(&b, head16, strlen(head16));
        put(&b, "\xc8\xc9\xca\xcb\xcc\xcd", k ? 6 : 3);
        const char *odd = test_path(k ? "t16.ppm" : "t100.ppm");
        test_write_bytes(odd, b.data, b.n);
        CHECK(image_read(ctx, odd, &img) == PBDR_ERROR_UNSUPPORTED);
        CHECK(strstr(pbdr_last_error(ctx), odd) && strstr(pbdr_last_error(ctx), "maxval other than 255"));
    }
    pbdr_context_release(ctx);
}

/* ---------------------------------------------------------------- JPEG */

/* A JPEG of the smooth pattern (quality 100, no chroma subsampling) by libjpeg. */
static void write_jpeg(const char *path, int w, int h, int components)
{
    struct jpeg_compress_struct c;
    struct jpeg_error_mgr err;
    c.err = jpeg_std_error(&err);
    jpeg_create_compress(&c);
    FILE *fp = fopen(path, "wb");
    CHECK(fp != NULL);
    jpeg_stdio_dest(&c, fp);
    c.image_width = (JDIMENSION)w;
    c.image_height = (JDIMENSION)h;
    c.input_components = components;
    c.in_color_space = components == 3 ? JCS_RGB : JCS_GRAYSCALE;
    jpeg_set_defaults(&c);
    jpeg_set_quality(&c, 100, TRUE);
    for (int k = 0; k < c.num_components; k++)
        c.comp_info[k].h_samp_factor = c.comp_info[k].v_samp_factor = 1;
    jpeg_start_compress(&c, TRUE);
    unsigned char *row = malloc((size_t)w * components);
    for (int y = 0; y < h; y++) {
        for (int x = 0; x < w; x++)
            for (int k = 0; k < components; k++)
                row[x * components + k] = (unsigned char)(40 + x * 3 + y * 2 + k * 30);
        JSAMPROW r = row;
        jpeg_write_scanlines(&c, &r, 1);
    }
    jpeg_finish_compress(&c);
    jpeg_destroy_compress(&c);
    fclose(fp);
    free(row);
}

/* libjpeg's own decoding (its defaults), as bytes. */
static unsigned char *decode_jpeg(const char *path, int *w, int *h, int *components)
{
    struct jpeg_decompress_struct d;
    struct jpeg_error_mgr err;
    d.err = jpeg_std_error(&err);
    jpeg_create_decompress(&d);
    FILE *fp = fopen(path, "rb");
    if (!fp)
        return NULL;
    jpeg_stdio_src(&d, fp);
    jpeg_read_header(&d, TRUE);
    jpeg_start_decompress(&d);
    *w = (int)d.output_width, *h = (int)d.output_height, *components = d.output_components;
    unsigned char *px = malloc((size_t)*w * *h * *components);
    while (d.output_scanline < d.output_height) {
        JSAMPROW r = px + (size_t)d.output_scanline * *w * *components;
        jpeg_read_scanlines(&d, &r, 1);
    }
    jpeg_finish_decompress(&d);
    jpeg_destroy_decompress(&d);
    fclose(fp);
    return px;
}

/* pbdr's decoding equals libjpeg's bit for bit (same library, same
 * settings), and the pattern within quality 100's error. */
static void check_jpeg(pbdr_context *ctx, const char *path, int pattern_bound)
{
    int w, h, n;
    unsigned char *ref = decode_jpeg(path, &w, &h, &n);
    CHECK(ref != NULL);
    if (!ref)
        return;
    image img;
    read_ok(ctx, path, &img, w, h, n, 1);
    int bad = 0, worst = 0;
    for (int i = 0; i < w * h * n; i++) {
        bad += img.data[i] != (float)ref[i] / 255.0f;
        int x = (i / n) % w, y = (i / n) / w, k = i % n;
        int d = abs((int)ref[i] - (40 + x * 3 + y * 2 + k * 30));
        worst = d > worst ? d : worst;
    }
    CHECK_MSG(bad == 0, "%s: %d samples differ from libjpeg's decoding", path, bad);
    if (pattern_bound)
        CHECK_MSG(worst <= pattern_bound, "%s: off the pattern by %d levels", path, worst);
    image_free(&img);
    free(ref);
}

TEST(image_formats_jpeg)
{
    pbdr_context *ctx = test_context(1);
    write_jpeg(test_path("rgb.jpg"), 33, 21, 3);
    check_jpeg(ctx, test_path("rgb.jpg"), 3);
    write_jpeg(test_path("gray.jpg"), 17, 9, 1);
    check_jpeg(ctx, test_path("gray.jpg"), 3);
    pbdr_context_release(ctx);
}

/* Mitsuba's own test textures. */
TEST(image_formats_shared_scene_textures)
{
    const char *shared = test_shared_scenes();
    if (!shared)
        test_skip("../shared/scenes is absent");
    char wood[4096], flower[4096];
    snprintf(wood, sizeof wood, "%s/mitsuba-data-tests/common/textures/wood.jpg", shared);
    snprintf(flower, sizeof flower, "%s/mitsuba-data-tests/common/textures/flower.bmp", shared);
    pbdr_context *ctx = test_context(1);
    check_jpeg(ctx, wood, 0);
    /* flower.bmp: 100 x 67, 24 bits, BI_RGB, bottom-up: parsed here. */
    size_t n = 0;
    unsigned char *raw = NULL;
    REQUIRE_OK(ctx, file_read_all(ctx, flower, 1 << 20, (char **)&raw, &n));
    uint32_t offset = (uint32_t)raw[10] | (uint32_t)raw[11] << 8;
    int32_t w = (int32_t)(raw[18] | raw[19] << 8), h = (int32_t)(raw[22] | raw[23] << 8);
    CHECK(w == 100 && h == 67 && raw[28] == 24);
    image img;
    read_ok(ctx, flower, &img, 100, 67, 3, 1);
    size_t row = ((size_t)w * 3 + 3) / 4 * 4;
    int bad = 0;
    for (int y = 0; y < h; y++)
        for (int x = 0; x < w; x++)
            for (int c = 0; c < 3; c++) {
                unsigned char v = raw[offset + (size_t)(h - 1 - y) * row + (size_t)x * 3 + (2 - c)];
                bad += img.data[((size_t)y * w + x) * 3 + c] != (float)v / 255.0f;
            }
    CHECK_MSG(bad == 0, "flower.bmp: %d samples differ", bad);
    image_free(&img);
    free(raw);
    pbdr_context_release(ctx);
}

/* ------------------------------------------------------- 16-bit PNG */

/* Every 16-bit value, in RGB, written by libpng: each comes back as v / 65535. */
TEST(image_formats_png_16bit_every_value)
{
    enum { W = 256, H = 86 }; /* 256 * 86 * 3 >= 65536 samples */
    const char *path = test_path("rgb16.png");
    FILE *fp = fopen(path, "wb");
    png_structp png = png_create_write_struct(PNG_LIBPNG_VER_STRING, NULL, NULL, NULL);
    png_infop info = png_create_info_struct(png);
    CHECK(fp && png && info);
    if (setjmp(png_jmpbuf(png))) {
        CHECK(!"libpng failed");
        return;
    }
    png_init_io(png, fp);
    png_set_IHDR(png, info, W, H, 16, PNG_COLOR_TYPE_RGB, PNG_INTERLACE_NONE, PNG_COMPRESSION_TYPE_DEFAULT,
                 PNG_FILTER_TYPE_DEFAULT);
    png_write_info(png, info);
    static unsigned char rows[H][W * 6];
    for (int y = 0; y < H; y++) {
        for (int i = 0; i < W * 3; i++) {
            unsigned v = (unsigned)(y * W * 3 + i) % 65536u;
            rows[y][2 * i] = (unsigned char)(v >> 8), rows[y][2 * i + 1] = (unsigned char)v; /* big-endian */
        }
        png_write_row(png, rows[y]);
    }
    png_write_end(png, NULL);
    png_destroy_write_struct(&png, &info);
    fclose(fp);
    pbdr_context *ctx = test_context(1);
    image img;
    read_ok(ctx, path, &img, W, H, 3, 1);
    int bad = 0;
    for (int i = 0; i < W * H * 3; i++)
        bad += img.data[i] != (float)((unsigned)i % 65536u) / 65535.0f;
    CHECK_MSG(bad == 0, "%d of %d 16-bit samples differ from v / 65535", bad, W * H * 3);
    /* Neighbouring codes stay apart: 16 bits survive, not 8. */
    CHECK(img.data[1] > img.data[0] && img.data[65535] == 1.0f);
    image_free(&img);
    pbdr_context_release(ctx);
}

/* ------------------------------------------------ sRGB, as textures */

/* A 2x2 BMP and a 2x2 HDR as bitmap textures: the BMP decoded from sRGB
 * (or, with raw, taken as it is), the HDR as it is. */
TEST(image_formats_texture_srgb_semantics)
{
    write_bmp(test_path("tex.bmp"), 2, 2, 24, 0);
    write_hdr(test_path("tex.hdr"), 2, 2, 0);
    pbdr_context *ctx = test_context(1);
    static const struct {
        const char *file, *raw;
    } cases[] = {{"tex.bmp", "false"}, {"tex.bmp", "true"}, {"tex.hdr", "false"}};
    for (size_t k = 0; k < 3; k++) {
        char xml[2048];
        snprintf(xml, sizeof xml,
                 "<scene version='3.0.0'><integrator type='path'/>"
                 "<sensor type='perspective'><film type='hdrfilm'><integer name='width' value='4'/>"
                 "<integer name='height' value='4'/></film></sensor>"
                 "<bsdf type='diffuse' id='X'><texture type='bitmap' name='reflectance'>"
                 "<string name='filename' value='%s'/><boolean name='raw' value='%s'/></texture></bsdf>"
                 "<shape type='rectangle'><ref id='X'/></shape></scene>",
                 cases[k].file, cases[k].raw);
        pbdr_scene *sc = NULL;
        REQUIRE_OK(ctx, pbdr_scene_load_string(ctx, xml, test_tmpdir(), NULL, &sc));
        pbdr_param *p = NULL;
        REQUIRE_OK(ctx, pbdr_scene_find_param(ctx, sc, "X.reflectance.data", &p));
        CHECK(pbdr_param_size(p) == 12);
        const float *t = pbdr_param_data(p);
        int bad = 0;
        for (int y = 0; y < 2; y++)
            for (int x = 0; x < 2; x++)
                for (int c = 0; c < 3; c++) {
                    float v = (float)pattern(x, y, c) / 255.0f, want;
                    if (k == 0)
                        want = srgb_to_linear(v);
                    else if (k == 1)
                        want = v;
                    else
                        want = rgbe_value(x, y, c);
                    if (fabsf(t[(y * 2 + x) * 3 + c] - want) > 1e-6f * fmaxf(1.0f, want) && bad++ < 3)
                        printf("    %s raw=%s: texel (%d, %d) %d is %.9g, not %.9g\n", cases[k].file, cases[k].raw, x,
                               y, c, (double)t[(y * 2 + x) * 3 + c], (double)want);
                }
        CHECK_MSG(bad == 0, "%s raw=%s: %d texels differ", cases[k].file, cases[k].raw, bad);
        pbdr_scene_release(sc);
    }
    pbdr_context_release(ctx);
}

/* -------------------------------------------------- corrupt files */

/* A read that must fail: non-OK, one line naming the file, nothing allocated. */
static void check_refused(pbdr_context *ctx, const char *path, pbdr_status want)
{
    image img;
    memset(&img, 0xab, sizeof img);
    pbdr_status st = image_read(ctx, path, &img);
    const char *msg = pbdr_last_error(ctx);
    CHECK_MSG(st == want, "%s: status %s, not %s (%s)", path, pbdr_status_string(st), pbdr_status_string(want), msg);
    CHECK_MSG(strstr(msg, path) && !strchr(msg, '\n'), "%s: message '%s'", path, msg);
    if (st == PBDR_OK)
        image_free(&img);
    printf("    %s\n", msg);
}

static void truncate_copy(const char *from, const char *to, double keep)
{
    size_t n = 0;
    char *data = NULL;
    CHECK(file_read_all(NULL, from, 1 << 20, &data, &n) == PBDR_OK);
    test_write_bytes(to, data, (size_t)((double)n * keep));
    free(data);
}

TEST(image_formats_corrupt_files_refused)
{
    pbdr_context *ctx = test_context(1);
    write_jpeg(test_path("full.jpg"), 64, 48, 3);
    truncate_copy(test_path("full.jpg"), test_path("cut.jpg"), 0.6);
    check_refused(ctx, test_path("cut.jpg"), PBDR_ERROR_PARSE);
    write_bmp(test_path("full.bmp"), 30, 20, 24, 0);
    truncate_copy(test_path("full.bmp"), test_path("cut.bmp"), 0.5);
    check_refused(ctx, test_path("cut.bmp"), PBDR_ERROR_PARSE);
    write_tga(test_path("full.tga"), 30, 20, 10, 24, 0, 0);
    truncate_copy(test_path("full.tga"), test_path("cut.tga"), 0.5);
    check_refused(ctx, test_path("cut.tga"), PBDR_ERROR_PARSE);
    write_hdr(test_path("full.hdr"), 30, 20, 1);
    truncate_copy(test_path("full.hdr"), test_path("cut.hdr"), 0.5);
    check_refused(ctx, test_path("cut.hdr"), PBDR_ERROR_PARSE);
    /* A 54-byte BMP announcing 60000 x 60000 pixels: refused before allocating. */
    static bytes b;
    b.n = 0;
    put(&b, "BM", 2), put32(&b, 54), put32(&b, 0), put32(&b, 54);
    put32(&b, 40), put32(&b, 60000), put32(&b, 60000), put16(&b, 1), put16(&b, 24);
    for (int i = 0; i < 6; i++)
        put32(&b, 0);
    test_write_bytes(test_path("huge.bmp"), b.data, b.n);
    check_refused(ctx, test_path("huge.bmp"), PBDR_ERROR_LIMIT);
    /* The magic alone. */
    test_write_bytes(test_path("magic.jpg"), "\xff\xd8\xff", 3);
    check_refused(ctx, test_path("magic.jpg"), PBDR_ERROR_PARSE);
    test_write_bytes(test_path("magic.hdr"), "#?RADIANCE\n", 11);
    check_refused(ctx, test_path("magic.hdr"), PBDR_ERROR_PARSE);
    pbdr_context_release(ctx);
}

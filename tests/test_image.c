/* Image files: EXR and PNG round trips, files written independently with the
 * OpenEXR core API and libpng, and corrupt or unwritable files. */
#include "test.h"

#include <dirent.h>
#include <errno.h>
#include <fcntl.h>
#include <stdint.h>
#include <string.h>
#include <sys/stat.h>
#include <unistd.h>

#include <openexr.h>
#include <png.h>

#include "core/context.h"
#include "core/image.h"

/* Deterministic, so failures reproduce. */
static uint32_t rng_state = 12345u;
static uint32_t rng_next(void)
{
    rng_state ^= rng_state << 13;
    rng_state ^= rng_state >> 17;
    rng_state ^= rng_state << 5;
    return rng_state;
}
static float rng_uniform(void)
{
    return (float)(rng_next() >> 8) / 16777216.0f;
}

static int count_dir_entries(const char *dir)
{
    DIR *d = opendir(dir);
    if (!d)
        return -1;
    int n = 0;
    struct dirent *e;
    while ((e = readdir(d)))
        if (strcmp(e->d_name, ".") != 0 && strcmp(e->d_name, "..") != 0)
            n++;
    closedir(d);
    return n;
}

static unsigned char *load_bytes(const char *path, size_t *size)
{
    FILE *fp = fopen(path, "rb");
    CHECK(fp != NULL);
    if (!fp)
        exit(1);
    fseek(fp, 0, SEEK_END);
    long n = ftell(fp);
    fseek(fp, 0, SEEK_SET);
    unsigned char *buf = malloc((size_t)n + 1);
    CHECK(fread(buf, 1, (size_t)n, fp) == (size_t)n);
    fclose(fp);
    *size = (size_t)n;
    return buf;
}

/* A read that must fail: non-OK, the path in the message, nothing allocated. */
static void check_read_fails(pbdr_context *ctx, const char *path)
{
    image img;
    memset(&img, 0xab, sizeof img);
    pbdr_status st = image_read(ctx, path, &img);
    CHECK_MSG(st != PBDR_OK, "%s read without error", path);
    CHECK_MSG(strstr(pbdr_last_error(ctx), path) != NULL, "message '%s' does not name %s",
              pbdr_last_error(ctx), path);
    CHECK(img.data == NULL);
    if (st == PBDR_OK)
        image_free(&img);
}

static void fill_random(image *img, float lo, float hi)
{
    size_t n = (size_t)img->width * img->height * img->channels;
    for (size_t i = 0; i < n; i++)
        img->data[i] = lo + (hi - lo) * rng_uniform();
}

/* ------------------------------------------------------------ basics */

TEST(image_alloc_limits)
{
    pbdr_context *ctx = test_context(0);
    image img;
    CHECK(image_alloc(ctx, &img, 1000000, 1000000, 3) == PBDR_ERROR_LIMIT);
    CHECK(img.data == NULL);
    CHECK(image_alloc(ctx, &img, IMAGE_MAX_SIDE + 1, 1, 1) == PBDR_ERROR_LIMIT);
    /* Both sides within the limit, the product beyond it. */
    CHECK(image_alloc(ctx, &img, IMAGE_MAX_SIDE, IMAGE_MAX_SIDE, 1) == PBDR_ERROR_LIMIT);
    CHECK(image_alloc(ctx, &img, 0, 10, 3) == PBDR_ERROR_INVALID_ARGUMENT);
    CHECK(image_alloc(ctx, &img, 10, -1, 3) == PBDR_ERROR_INVALID_ARGUMENT);
    CHECK(image_alloc(ctx, &img, 10, 10, 0) == PBDR_ERROR_INVALID_ARGUMENT);
    CHECK(image_alloc(ctx, &img, 10, 10, 5) == PBDR_ERROR_INVALID_ARGUMENT);
    REQUIRE_OK(ctx, image_alloc(ctx, &img, 7, 5, 4));
    CHECK(img.width == 7 && img.height == 5 && img.channels == 4 && img.srgb_encoded == 0);
    for (int i = 0; i < 7 * 5 * 4; i++)
        CHECK(img.data[i] == 0.0f);
    image_free(&img);
    CHECK(img.data == NULL);
    pbdr_context_release(ctx);
}

TEST(image_srgb_curves)
{
    CHECK(srgb_to_linear(0.0f) == 0.0f);
    CHECK_NEAR(srgb_to_linear(1.0f), 1.0, 1e-6);
    CHECK_NEAR(srgb_to_linear(0.5f), 0.214041140, 1e-6);
    CHECK_NEAR(srgb_to_linear(0.04045f), 0.04045 / 12.92, 1e-8);
    CHECK_NEAR(srgb_to_linear(0.02f), 0.02 / 12.92, 1e-8);
    CHECK(linear_to_srgb(0.0f) == 0.0f);
    CHECK_NEAR(linear_to_srgb(1.0f), 1.0, 1e-6);
    CHECK_NEAR(linear_to_srgb(0.214041140f), 0.5, 1e-6);
    CHECK_NEAR(linear_to_srgb(0.001f), 0.01292, 1e-8);
    /* The two pieces meet at the breakpoint (continuity of the standard curve). */
    CHECK_NEAR(linear_to_srgb(0.0031308f), 0.04045, 1e-5);
    CHECK_NEAR(srgb_to_linear(0.0404501f), srgb_to_linear(0.0404499f), 1e-6);
    for (int i = 0; i <= 1000; i++) {
        float v = i / 1000.0f;
        CHECK_NEAR(linear_to_srgb(srgb_to_linear(v)), v, 2e-6);
        CHECK_NEAR(srgb_to_linear(linear_to_srgb(v)), v, 2e-6);
        if (i > 0)
            CHECK(srgb_to_linear(v) > srgb_to_linear((i - 1) / 1000.0f));
    }
}

/* ------------------------------------------------------------- EXR round trip */

static void exr_roundtrip(int width, int height, int channels)
{
    pbdr_context *ctx = test_context(0);
    image img, back;
    REQUIRE_OK(ctx, image_alloc(ctx, &img, width, height, channels));
    fill_random(&img, -1000.0f, 1000.0f);
    /* Values a lossy or half-float path would alter. */
    img.data[0] = 1e-40f; /* denormal */
    img.data[1 % (width * height * channels)] = -0.0f;
    img.data[2 % (width * height * channels)] = INFINITY;
    img.data[3 % (width * height * channels)] = 3.14159274f;
    char name[64];
    snprintf(name, sizeof name, "rt%d.exr", channels);
    const char *path = test_path(name);
    REQUIRE_OK(ctx, image_write(ctx, path, &img));
    CHECK(!test_dir_has_temp_file(test_tmpdir()));
    REQUIRE_OK(ctx, image_read(ctx, path, &back));
    CHECK(back.width == width && back.height == height && back.channels == channels);
    CHECK(back.srgb_encoded == 0);
    size_t bytes = (size_t)width * height * channels * sizeof(float);
    CHECK_MSG(memcmp(img.data, back.data, bytes) == 0, "%d-channel EXR not bitwise equal",
              channels);
    image_free(&img);
    image_free(&back);
    pbdr_context_release(ctx);
}

/* 37 rows: two full 16-line ZIP chunks and a partial one. */
TEST(image_exr_roundtrip_1ch) { exr_roundtrip(29, 37, 1); }
TEST(image_exr_roundtrip_2ch) { exr_roundtrip(13, 17, 2); }
TEST(image_exr_roundtrip_3ch) { exr_roundtrip(31, 37, 3); }
TEST(image_exr_roundtrip_4ch) { exr_roundtrip(40, 33, 4); }
TEST(image_exr_roundtrip_1x1) { exr_roundtrip(1, 1, 4); }

TEST(image_exr_overwrites_existing)
{
    pbdr_context *ctx = test_context(0);
    image a, b, back;
    const char *path = test_path("over.exr");
    REQUIRE_OK(ctx, image_alloc(ctx, &a, 8, 8, 3));
    REQUIRE_OK(ctx, image_alloc(ctx, &b, 5, 3, 1));
    fill_random(&a, 0, 1);
    fill_random(&b, 0, 1);
    REQUIRE_OK(ctx, image_write(ctx, path, &a));
    REQUIRE_OK(ctx, image_write(ctx, path, &b));
    REQUIRE_OK(ctx, image_read(ctx, path, &back));
    CHECK(back.width == 5 && back.height == 3 && back.channels == 1);
    CHECK(memcmp(back.data, b.data, 15 * sizeof(float)) == 0);
    CHECK(count_dir_entries(test_tmpdir()) == 1);
    image_free(&a);
    image_free(&b);
    image_free(&back);
    pbdr_context_release(ctx);
}

/* ------------------------------------- EXR files written with the core API */

/* Half-float bit patterns and the values they encode exactly. */
static const uint16_t half_bits[10] = {0x0000, 0x3c00, 0x3800, 0x4000, 0xbc00,
                                       0x3400, 0x7bff, 0x4200, 0x0001, 0xfc00};
static const float half_values[10] = {0.0f, 1.0f, 0.5f,     2.0f,       -1.0f,
                                      0.25f, 65504.0f, 3.0f, 0x1p-24f, -INFINITY};

/* The value stored at file pixel (x, y) of channel c, exact in its type. */
static float sample_value(exr_pixel_type_t type, int x, int y, int c)
{
    switch (type) {
    case EXR_PIXEL_HALF: return half_values[(unsigned)(x * 3 + y * 5 + c) % 10u];
    case EXR_PIXEL_FLOAT: return (x - 7.25f) * 0.5f + (float)y * 1000.0f + (float)c * 0.125f;
    case EXR_PIXEL_UINT: return (float)((unsigned)(x - 100) + 1000u * (unsigned)(y + 100) + 7u * c);
    default: return 0.0f;
    }
}

static void store_sample(exr_pixel_type_t type, int x, int y, int c, uint8_t *dst)
{
    if (type == EXR_PIXEL_HALF) {
        uint16_t h = half_bits[(unsigned)(x * 3 + y * 5 + c) % 10u];
        memcpy(dst, &h, 2);
    } else if (type == EXR_PIXEL_FLOAT) {
        float f = sample_value(type, x, y, c);
        memcpy(dst, &f, 4);
    } else {
        uint32_t u = (uint32_t)(x - 100) + 1000u * (uint32_t)(y + 100) + 7u * (uint32_t)c;
        memcpy(dst, &u, 4);
    }
}

typedef struct test_exr {
    exr_storage_t storage;
    exr_compression_t compression;
    exr_attr_box2i_t window;
    int tile_w, tile_h;
    int channel_count;
    const char *names[5];
    exr_pixel_type_t types[5];
    int sampling[5]; /* x and y subsampling of each channel; 0 means 1 */
} test_exr;

static int test_sampling(const test_exr *t, int k)
{
    return t->sampling[k] > 0 ? t->sampling[k] : 1;
}

/* Encodes one chunk from planar per-channel buffers covering the window. */
static void encode_test_chunk(exr_context_t f, const test_exr *t, const exr_chunk_info_t *cinfo,
                              int x0, int y0, uint8_t *const *planes, exr_encode_pipeline_t *enc,
                              int *ready)
{
    int width = t->window.max.x - t->window.min.x + 1;
    exr_result_t rv = *ready ? exr_encoding_update(f, 0, cinfo, enc)
                             : exr_encoding_initialize(f, 0, cinfo, enc);
    CHECK(rv == EXR_ERR_SUCCESS);
    *ready = 1;
    for (int c = 0; c < enc->channel_count; c++) {
        exr_coding_channel_info_t *ch = &enc->channels[c];
        int k = 0;
        while (k < t->channel_count && strcmp(t->names[k], ch->channel_name) != 0)
            k++;
        CHECK(k < t->channel_count);
        int bpe = t->types[k] == EXR_PIXEL_HALF ? 2 : 4, sub = test_sampling(t, k);
        ch->encode_from_ptr = planes[k] + ((size_t)(y0 / sub) * (width / sub) + x0 / sub) * bpe;
        ch->user_pixel_stride = bpe;
        ch->user_line_stride = width / sub * bpe;
        ch->user_data_type = (uint16_t)t->types[k];
        ch->user_bytes_per_element = (int16_t)bpe;
    }
    CHECK(exr_encoding_choose_default_routines(f, 0, enc) == EXR_ERR_SUCCESS);
    CHECK(exr_encoding_run(f, 0, enc) == EXR_ERR_SUCCESS);
}

static void write_test_exr(const char *path, const test_exr *t)
{
    int width = t->window.max.x - t->window.min.x + 1;
    int height = t->window.max.y - t->window.min.y + 1;
    uint8_t *planes[5];
    for (int k = 0; k < t->channel_count; k++) {
        int bpe = t->types[k] == EXR_PIXEL_HALF ? 2 : 4, sub = test_sampling(t, k);
        int plane_w = width / sub, plane_h = height / sub;
        planes[k] = malloc((size_t)plane_w * plane_h * bpe);
        for (int y = 0; y < plane_h; y++)
            for (int x = 0; x < plane_w; x++)
                store_sample(t->types[k], x, y, k, planes[k] + ((size_t)y * plane_w + x) * bpe);
    }
    exr_context_t f = NULL;
    exr_context_initializer_t init = EXR_DEFAULT_CONTEXT_INITIALIZER;
    CHECK(exr_start_write(&f, path, EXR_WRITE_FILE_DIRECTLY, &init) == EXR_ERR_SUCCESS);
    int part = -1;
    CHECK(exr_add_part(f, "", t->storage, &part) == EXR_ERR_SUCCESS);
    exr_attr_v2f_t center = {{{0.0f, 0.0f}}};
    CHECK(exr_initialize_required_attr(f, part, &t->window, &t->window, 1.0f, &center, 1.0f,
                                       EXR_LINEORDER_INCREASING_Y, t->compression) ==
          EXR_ERR_SUCCESS);
    for (int k = 0; k < t->channel_count; k++)
        CHECK(exr_add_channel(f, part, t->names[k], t->types[k], EXR_PERCEPTUALLY_LINEAR,
                              test_sampling(t, k), test_sampling(t, k)) == EXR_ERR_SUCCESS);
    if (t->storage == EXR_STORAGE_TILED)
        CHECK(exr_set_tile_descriptor(f, part, (uint32_t)t->tile_w, (uint32_t)t->tile_h,
                                      EXR_TILE_ONE_LEVEL, EXR_TILE_ROUND_DOWN) == EXR_ERR_SUCCESS);
    CHECK(exr_write_header(f) == EXR_ERR_SUCCESS);

    exr_encode_pipeline_t enc = EXR_ENCODE_PIPELINE_INITIALIZER;
    int ready = 0;
    exr_chunk_info_t cinfo;
    if (t->storage == EXR_STORAGE_SCANLINE) {
        int32_t lines = 0;
        CHECK(exr_get_scanlines_per_chunk(f, part, &lines) == EXR_ERR_SUCCESS);
        for (int y = t->window.min.y; y <= t->window.max.y; y += lines) {
            CHECK(exr_write_scanline_chunk_info(f, part, y, &cinfo) == EXR_ERR_SUCCESS);
            encode_test_chunk(f, t, &cinfo, 0, y - t->window.min.y, planes, &enc, &ready);
        }
    } else {
        for (int ty = 0; ty * t->tile_h < height; ty++)
            for (int tx = 0; tx * t->tile_w < width; tx++) {
                CHECK(exr_write_tile_chunk_info(f, part, tx, ty, 0, 0, &cinfo) == EXR_ERR_SUCCESS);
                encode_test_chunk(f, t, &cinfo, tx * t->tile_w, ty * t->tile_h, planes, &enc,
                                  &ready);
            }
    }
    if (ready)
        exr_encoding_destroy(f, &enc);
    CHECK(exr_finish(&f) == EXR_ERR_SUCCESS);
    for (int k = 0; k < t->channel_count; k++)
        free(planes[k]);
}

/* Reads the file and compares with sample_value; `order` maps image channel
 * to the test_exr channel it must come from. */
static void check_test_exr(const char *path, const test_exr *t, int channels, const int *order)
{
    pbdr_context *ctx = test_context(0);
    image img;
    REQUIRE_OK(ctx, image_read(ctx, path, &img));
    int width = t->window.max.x - t->window.min.x + 1;
    int height = t->window.max.y - t->window.min.y + 1;
    CHECK(img.width == width && img.height == height && img.channels == channels);
    CHECK(img.srgb_encoded == 0);
    int bad = 0;
    for (int y = 0; y < height && img.width == width && img.height == height; y++)
        for (int x = 0; x < width; x++)
            for (int c = 0; c < channels && c < img.channels; c++) {
                int k = order[c];
                float want = sample_value(t->types[k], x, y, k);
                float got = img.data[((size_t)y * width + x) * img.channels + c];
                if (got != want && bad++ < 5)
                    test_fail(__FILE__, __LINE__, "pixel (%d,%d) channel %d: %.9g, want %.9g", x,
                              y, c, got, want);
            }
    CHECK(bad == 0);
    image_free(&img);
    pbdr_context_release(ctx);
}

TEST(image_exr_half_scanline_data_window)
{
    /* Channels added B, A, R, G; the window starts off the origin and below zero. */
    test_exr t = {
        .storage = EXR_STORAGE_SCANLINE, .compression = EXR_COMPRESSION_RLE,
        .window = {.min = {.x = 10, .y = -5}, .max = {.x = 30, .y = 20}}, .channel_count = 4,
        .names = {"B", "A", "R", "G"},
        .types = {EXR_PIXEL_HALF, EXR_PIXEL_HALF, EXR_PIXEL_HALF, EXR_PIXEL_HALF},
    };
    const char *path = test_path("half.exr");
    write_test_exr(path, &t);
    const int order[4] = {2, 3, 0, 1};
    check_test_exr(path, &t, 4, order);
}

TEST(image_exr_piz_mixed_types)
{
    /* A float R, half G and B, and a channel the reader must skip. */
    test_exr t = {
        .storage = EXR_STORAGE_SCANLINE, .compression = EXR_COMPRESSION_PIZ,
        .window = {.min = {.x = 0, .y = 0}, .max = {.x = 40, .y = 70}}, .channel_count = 4,
        .names = {"R", "G", "B", "Z"},
        .types = {EXR_PIXEL_FLOAT, EXR_PIXEL_HALF, EXR_PIXEL_HALF, EXR_PIXEL_FLOAT},
    };
    const char *path = test_path("piz.exr");
    write_test_exr(path, &t);
    const int order[3] = {0, 1, 2};
    check_test_exr(path, &t, 3, order);
}

TEST(image_exr_tiled)
{
    /* 19x13 in 8x8 tiles: partial tiles on the right and bottom. */
    test_exr t = {
        .storage = EXR_STORAGE_TILED, .compression = EXR_COMPRESSION_ZIP,
        .window = {.min = {.x = -3, .y = 2}, .max = {.x = 15, .y = 14}},
        .tile_w = 8, .tile_h = 8, .channel_count = 3,
        .names = {"R", "G", "B"},
        .types = {EXR_PIXEL_HALF, EXR_PIXEL_FLOAT, EXR_PIXEL_HALF},
    };
    const char *path = test_path("tiled.exr");
    write_test_exr(path, &t);
    const int order[3] = {0, 1, 2};
    check_test_exr(path, &t, 3, order);
}

TEST(image_exr_uint_luminance_alpha)
{
    test_exr t = {
        .storage = EXR_STORAGE_SCANLINE, .compression = EXR_COMPRESSION_NONE,
        .window = {.min = {.x = 0, .y = 0}, .max = {.x = 9, .y = 4}}, .channel_count = 2,
        .names = {"Y", "A"}, .types = {EXR_PIXEL_UINT, EXR_PIXEL_HALF},
    };
    const char *path = test_path("uint.exr");
    write_test_exr(path, &t);
    const int order[2] = {0, 1};
    check_test_exr(path, &t, 2, order);
}

/* A 2x2-subsampled chroma channel sorted between B and G must be stepped
 * over on exactly the lines that carry it. */
TEST(image_exr_skips_subsampled_channel)
{
    test_exr t = {
        .storage = EXR_STORAGE_SCANLINE, .compression = EXR_COMPRESSION_ZIP,
        .window = {.min = {.x = 0, .y = 0}, .max = {.x = 15, .y = 37}}, .channel_count = 4,
        .names = {"R", "G", "B", "BY"},
        .types = {EXR_PIXEL_HALF, EXR_PIXEL_FLOAT, EXR_PIXEL_HALF, EXR_PIXEL_HALF},
        .sampling = {1, 1, 1, 2},
    };
    const char *path = test_path("chroma.exr");
    write_test_exr(path, &t);
    const int order[3] = {0, 1, 2};
    check_test_exr(path, &t, 3, order);
}

TEST(image_exr_rejects_subsampled_color)
{
    test_exr t = {
        .storage = EXR_STORAGE_SCANLINE, .compression = EXR_COMPRESSION_NONE,
        .window = {.min = {.x = 0, .y = 0}, .max = {.x = 7, .y = 7}}, .channel_count = 3,
        .names = {"R", "G", "B"},
        .types = {EXR_PIXEL_HALF, EXR_PIXEL_HALF, EXR_PIXEL_HALF},
        .sampling = {2, 1, 1},
    };
    const char *path = test_path("sub.exr");
    write_test_exr(path, &t);
    pbdr_context *ctx = test_context(0);
    image img;
    CHECK(image_read(ctx, path, &img) == PBDR_ERROR_UNSUPPORTED);
    CHECK(strstr(pbdr_last_error(ctx), path) != NULL);
    pbdr_context_release(ctx);
}

TEST(image_exr_without_known_channels)
{
    test_exr t = {
        .storage = EXR_STORAGE_SCANLINE, .compression = EXR_COMPRESSION_ZIPS,
        .window = {.min = {.x = 0, .y = 0}, .max = {.x = 3, .y = 3}}, .channel_count = 2,
        .names = {"Z", "R"}, .types = {EXR_PIXEL_FLOAT, EXR_PIXEL_FLOAT},
    };
    const char *path = test_path("depth.exr");
    write_test_exr(path, &t);
    pbdr_context *ctx = test_context(0);
    image img;
    CHECK(image_read(ctx, path, &img) == PBDR_ERROR_UNSUPPORTED);
    CHECK(strstr(pbdr_last_error(ctx), path) != NULL);
    pbdr_context_release(ctx);
}

/* ---------------------------------------------------------- PNG round trip */

static void png_roundtrip(int channels)
{
    pbdr_context *ctx = test_context(0);
    image img, back;
    REQUIRE_OK(ctx, image_alloc(ctx, &img, 23, 11, channels));
    fill_random(&img, 0.0f, 1.0f);
    img.data[0] = -0.5f; /* clamped */
    img.data[channels] = 7.0f;
    char name[64];
    snprintf(name, sizeof name, "rt%d.png", channels);
    const char *path = test_path(name);
    REQUIRE_OK(ctx, image_write(ctx, path, &img));
    CHECK(!test_dir_has_temp_file(test_tmpdir()));
    REQUIRE_OK(ctx, image_read(ctx, path, &back));
    CHECK(back.width == 23 && back.height == 11 && back.channels == channels);
    CHECK(back.srgb_encoded == 1);
    int color = channels >= 3 ? 3 : 1;
    size_t n = (size_t)23 * 11 * channels;
    for (size_t i = 0; i < n && back.channels == channels; i++) {
        float v = img.data[i] < 0 ? 0 : img.data[i] > 1 ? 1 : img.data[i];
        float want = (int)(i % channels) < color ? linear_to_srgb(v) : v;
        CHECK_NEAR(back.data[i], want, 0.5 / 255 + 1e-6);
    }
    image_free(&img);
    image_free(&back);
    pbdr_context_release(ctx);
}

TEST(image_png_roundtrip_gray) { png_roundtrip(1); }
TEST(image_png_roundtrip_gray_alpha) { png_roundtrip(2); }
TEST(image_png_roundtrip_rgb) { png_roundtrip(3); }
TEST(image_png_roundtrip_rgba) { png_roundtrip(4); }

TEST(image_png_srgb_encoded_written_as_is)
{
    pbdr_context *ctx = test_context(0);
    image img, back;
    REQUIRE_OK(ctx, image_alloc(ctx, &img, 256, 1, 3));
    for (int i = 0; i < 256 * 3; i++)
        img.data[i] = (float)((i / 3 + 85 * (i % 3)) % 256) / 255.0f;
    img.srgb_encoded = 1;
    const char *path = test_path("enc.png");
    REQUIRE_OK(ctx, image_write(ctx, path, &img));
    REQUIRE_OK(ctx, image_read(ctx, path, &back));
    CHECK(back.channels == 3);
    for (int i = 0; i < 256 * 3 && back.channels == 3; i++)
        CHECK(back.data[i] == img.data[i]);
    image_free(&img);
    image_free(&back);
    pbdr_context_release(ctx);
}

/* 16-bit gray written by libpng itself: values must come back as stored. */
TEST(image_png_16bit)
{
    enum { W = 300, H = 2 };
    uint16_t pixels[W * H];
    for (int i = 0; i < W * H; i++)
        pixels[i] = (uint16_t)(i * 217 + 3);
    png_image pi;
    memset(&pi, 0, sizeof pi);
    pi.version = PNG_IMAGE_VERSION;
    pi.width = W;
    pi.height = H;
    pi.format = PNG_FORMAT_LINEAR_Y;
    const char *path = test_path("g16.png");
    CHECK(png_image_write_to_file(&pi, path, 0, pixels, 0, NULL));
    pbdr_context *ctx = test_context(0);
    image img;
    REQUIRE_OK(ctx, image_read(ctx, path, &img));
    CHECK(img.width == W && img.height == H && img.channels == 1 && img.srgb_encoded == 1);
    for (int i = 0; i < W * H && img.channels == 1; i++)
        CHECK_NEAR(img.data[i], pixels[i] / 65535.0, 1e-7);
    image_free(&img);
    pbdr_context_release(ctx);
}

static void check_palette(int alpha)
{
    /* A four-entry palette; 8-bit RGB(A) colormap entries. */
    const unsigned char colormap[4][4] = {
        {255, 0, 0, 255}, {0, 128, 0, 64}, {10, 20, 30, 0}, {200, 201, 202, 255}};
    unsigned char cmap[16];
    int nc = alpha ? 4 : 3;
    for (int e = 0; e < 4; e++)
        for (int c = 0; c < nc; c++)
            cmap[e * nc + c] = colormap[e][c];
    enum { W = 9, H = 7 };
    unsigned char index[W * H];
    for (int i = 0; i < W * H; i++)
        index[i] = (unsigned char)((i * 7) % 4);
    png_image pi;
    memset(&pi, 0, sizeof pi);
    pi.version = PNG_IMAGE_VERSION;
    pi.width = W;
    pi.height = H;
    pi.format = alpha ? PNG_FORMAT_RGBA_COLORMAP : PNG_FORMAT_RGB_COLORMAP;
    pi.colormap_entries = 4;
    const char *path = test_path(alpha ? "pal4.png" : "pal3.png");
    CHECK(png_image_write_to_file(&pi, path, 0, index, 0, cmap));
    pbdr_context *ctx = test_context(0);
    image img;
    REQUIRE_OK(ctx, image_read(ctx, path, &img));
    CHECK(img.width == W && img.height == H && img.channels == nc);
    for (int i = 0; i < W * H && img.channels == nc; i++)
        for (int c = 0; c < nc; c++)
            CHECK(img.data[i * nc + c] == colormap[index[i]][c] / 255.0f);
    image_free(&img);
    pbdr_context_release(ctx);
}

TEST(image_png_palette_rgb) { check_palette(0); }
TEST(image_png_palette_rgba) { check_palette(1); }

/* ---------------------------------------------------------- corrupt inputs */

static void write_small_exr(pbdr_context *ctx, const char *path)
{
    image img;
    REQUIRE_OK(ctx, image_alloc(ctx, &img, 20, 40, 3));
    fill_random(&img, 0.0f, 4.0f);
    REQUIRE_OK(ctx, image_write(ctx, path, &img));
    image_free(&img);
}

TEST(image_exr_truncated)
{
    pbdr_context *ctx = test_context(0);
    const char *path = test_path("trunc.exr");
    write_small_exr(ctx, path);
    struct stat st;
    CHECK(stat(path, &st) == 0);
    CHECK(truncate(path, st.st_size / 2) == 0);
    check_read_fails(ctx, path);
    pbdr_context_release(ctx);
}

/* Every proper prefix of a valid file is missing part of its last chunk. */
TEST(image_exr_every_truncation_fails)
{
    pbdr_context *ctx = test_context(0);
    const char *good = test_path("good.exr"), *cut = test_path("cut.exr");
    write_small_exr(ctx, good);
    size_t size;
    unsigned char *bytes = load_bytes(good, &size);
    for (size_t n = 0; n < size; n += (n < 400 ? 1 : 7)) {
        test_write_bytes(cut, bytes, n);
        check_read_fails(ctx, cut);
    }
    free(bytes);
    pbdr_context_release(ctx);
}

/* Damaged bytes anywhere must give an error or an image, never a crash
 * (ASan checks the memory side). */
TEST(image_exr_corrupted_bytes_do_not_crash)
{
    pbdr_context *ctx = test_context(0);
    const char *good = test_path("good.exr"), *bad = test_path("bad.exr");
    write_small_exr(ctx, good);
    size_t size;
    unsigned char *bytes = load_bytes(good, &size);
    for (size_t i = 4; i < size; i += (i < 400 ? 1 : 5)) {
        unsigned char saved = bytes[i];
        bytes[i] ^= (unsigned char)(0x5a | (i & 0x81));
        test_write_bytes(bad, bytes, size);
        bytes[i] = saved;
        image img;
        pbdr_status s = image_read(ctx, bad, &img);
        if (s == PBDR_OK) {
            CHECK(img.data != NULL && img.channels >= 1 && img.channels <= 4);
            image_free(&img);
        } else {
            CHECK_MSG(strstr(pbdr_last_error(ctx), bad) != NULL, "message '%s'",
                      pbdr_last_error(ctx));
        }
    }
    free(bytes);
    pbdr_context_release(ctx);
}

TEST(image_exr_garbage_after_magic)
{
    pbdr_context *ctx = test_context(0);
    unsigned char junk[4096] = {0x76, 0x2f, 0x31, 0x01};
    for (size_t i = 4; i < sizeof junk; i++)
        junk[i] = (unsigned char)rng_next();
    const char *path = test_path("junk.exr");
    test_write_bytes(path, junk, sizeof junk);
    check_read_fails(ctx, path);
    /* A plausible version field followed by nonsense. */
    junk[4] = 2;
    junk[5] = junk[6] = junk[7] = 0;
    test_write_bytes(path, junk, sizeof junk);
    check_read_fails(ctx, path);
    /* Only the magic. */
    test_write_bytes(path, junk, 4);
    check_read_fails(ctx, path);
    pbdr_context_release(ctx);
}

TEST(image_read_zero_byte_and_unknown_files)
{
    pbdr_context *ctx = test_context(0);
    const char *empty = test_path("empty.exr");
    test_write_bytes(empty, "", 0);
    check_read_fails(ctx, empty);
    image img;
    CHECK(image_read(ctx, empty, &img) == PBDR_ERROR_PARSE);
    CHECK(strstr(pbdr_last_error(ctx), "not an image file pbdr reads") != NULL);
    /* Named .png but holding text: the content decides. */
    const char *text = test_path("text.png");
    test_write_bytes(text, "hello, world\n", 13);
    CHECK(image_read(ctx, text, &img) == PBDR_ERROR_PARSE);
    CHECK(strstr(pbdr_last_error(ctx), text) != NULL);
    check_read_fails(ctx, test_tmpdir()); /* a folder */
    pbdr_context_release(ctx);
}

TEST(image_read_by_content_not_name)
{
    pbdr_context *ctx = test_context(0);
    image img, back;
    REQUIRE_OK(ctx, image_alloc(ctx, &img, 4, 4, 3));
    fill_random(&img, 0, 1);
    const char *path = test_path("a.exr"), *renamed = test_path("a.png");
    REQUIRE_OK(ctx, image_write(ctx, path, &img));
    CHECK(rename(path, renamed) == 0);
    REQUIRE_OK(ctx, image_read(ctx, renamed, &back));
    CHECK(back.srgb_encoded == 0 && memcmp(back.data, img.data, 48 * sizeof(float)) == 0);
    image_free(&img);
    image_free(&back);
    pbdr_context_release(ctx);
}

TEST(image_read_missing_file)
{
    pbdr_context *ctx = test_context(0);
    const char *path = test_path("does-not-exist.exr");
    image img;
    CHECK(image_read(ctx, path, &img) == PBDR_ERROR_IO);
    CHECK(strstr(pbdr_last_error(ctx), path) != NULL);
    CHECK(strstr(pbdr_last_error(ctx), strerror(ENOENT)) != NULL);
    pbdr_context_release(ctx);
}

TEST(image_png_truncated)
{
    pbdr_context *ctx = test_context(0);
    image img;
    REQUIRE_OK(ctx, image_alloc(ctx, &img, 30, 20, 4));
    fill_random(&img, 0, 1);
    const char *good = test_path("good.png"), *cut = test_path("cut.png");
    REQUIRE_OK(ctx, image_write(ctx, good, &img));
    image_free(&img);
    struct stat st;
    CHECK(stat(good, &st) == 0);
    CHECK(truncate(good, st.st_size / 2) == 0);
    check_read_fails(ctx, good);
    REQUIRE_OK(ctx, image_alloc(ctx, &img, 30, 20, 4));
    fill_random(&img, 0, 1);
    REQUIRE_OK(ctx, image_write(ctx, good, &img));
    image_free(&img);
    size_t size;
    unsigned char *bytes = load_bytes(good, &size);
    for (size_t n = 0; n < size; n += 3) {
        test_write_bytes(cut, bytes, n);
        check_read_fails(ctx, cut);
    }
    /* Damage inside IDAT: the CRC or zlib check must catch it. */
    bytes[size / 2] ^= 0x40;
    test_write_bytes(cut, bytes, size);
    check_read_fails(ctx, cut);
    free(bytes);
    pbdr_context_release(ctx);
}

/* ---------------------------------------------------------- failing writes */

TEST(image_write_into_missing_folder)
{
    pbdr_context *ctx = test_context(0);
    image img;
    REQUIRE_OK(ctx, image_alloc(ctx, &img, 4, 4, 3));
    const char *exr = test_path("no/such/dir/out.exr"), *png = test_path("no/such/dir/out.png");
    CHECK(image_write(ctx, exr, &img) == PBDR_ERROR_IO);
    CHECK(strstr(pbdr_last_error(ctx), exr) != NULL);
    CHECK(image_write(ctx, png, &img) == PBDR_ERROR_IO);
    CHECK(strstr(pbdr_last_error(ctx), png) != NULL);
    CHECK(count_dir_entries(test_tmpdir()) == 0);
    image_free(&img);
    pbdr_context_release(ctx);
}

/* The destination is a folder, so the final rename fails after the whole
 * file was written: the temporary file must be removed. */
TEST(image_write_failure_leaves_no_temp_file)
{
    pbdr_context *ctx = test_context(0);
    image img;
    REQUIRE_OK(ctx, image_alloc(ctx, &img, 64, 64, 4));
    fill_random(&img, 0, 1);
    const char *exr = test_path("out.exr"), *png = test_path("out.png");
    CHECK(mkdir(exr, 0700) == 0);
    CHECK(mkdir(png, 0700) == 0);
    CHECK(image_write(ctx, exr, &img) != PBDR_OK);
    CHECK(strstr(pbdr_last_error(ctx), exr) != NULL);
    CHECK(image_write(ctx, png, &img) != PBDR_OK);
    CHECK(strstr(pbdr_last_error(ctx), png) != NULL);
    CHECK(!test_dir_has_temp_file(test_tmpdir()));
    CHECK(count_dir_entries(test_tmpdir()) == 2);
    CHECK(count_dir_entries(exr) == 0 && count_dir_entries(png) == 0);
    image_free(&img);
    pbdr_context_release(ctx);
}

TEST(image_write_rejects_bad_arguments)
{
    pbdr_context *ctx = test_context(0);
    image img;
    REQUIRE_OK(ctx, image_alloc(ctx, &img, 4, 4, 3));
    const char *tif = test_path("out.tif"), *none = test_path("out");
    CHECK(image_write(ctx, tif, &img) == PBDR_ERROR_INVALID_ARGUMENT);
    CHECK(strstr(pbdr_last_error(ctx), tif) != NULL);
    CHECK(image_write(ctx, none, &img) == PBDR_ERROR_INVALID_ARGUMENT);
    image broken = img;
    broken.channels = 5;
    const char *exr = test_path("out.exr");
    CHECK(image_write(ctx, exr, &broken) == PBDR_ERROR_INVALID_ARGUMENT);
    CHECK(strstr(pbdr_last_error(ctx), exr) != NULL);
    CHECK(count_dir_entries(test_tmpdir()) == 0);
    /* Upper-case extensions are still recognised. */
    REQUIRE_OK(ctx, image_write(ctx, test_path("UP.EXR"), &img));
    CHECK(count_dir_entries(test_tmpdir()) == 1);
    image_free(&img);
    pbdr_context_release(ctx);
}

/* ------------------------------------------------------------- public API */

TEST(image_public_api)
{
    pbdr_context *ctx = test_context(0);
    pbdr_image *im = NULL, *back = NULL;
    CHECK(pbdr_image_create(ctx, 0, 4, 3, &im) == PBDR_ERROR_INVALID_ARGUMENT && im == NULL);
    REQUIRE_OK(ctx, pbdr_image_create(ctx, 12, 9, 4, &im));
    CHECK(pbdr_image_width(im) == 12 && pbdr_image_height(im) == 9 && pbdr_image_channels(im) == 4);
    float *px = pbdr_image_data(im);
    for (int i = 0; i < 12 * 9 * 4; i++)
        px[i] = rng_uniform();
    const char *exr = test_path("api.exr"), *png = test_path("api.png");
    REQUIRE_OK(ctx, pbdr_image_write(ctx, im, exr));
    REQUIRE_OK(ctx, pbdr_image_read(ctx, exr, &back));
    CHECK(memcmp(pbdr_image_data(back), px, 12 * 9 * 4 * sizeof(float)) == 0);
    pbdr_image_release(back);

    /* PNG through the public API comes back linear: colour within the
     * quantisation step mapped through the curve, alpha untouched by it. */
    REQUIRE_OK(ctx, pbdr_image_write(ctx, im, png));
    REQUIRE_OK(ctx, pbdr_image_read(ctx, png, &back));
    CHECK(pbdr_image_channels(back) == 4);
    const float *got = pbdr_image_data(back);
    for (int i = 0; i < 12 * 9 * 4; i++)
        CHECK_NEAR(got[i], px[i], i % 4 == 3 ? 0.5 / 255 + 1e-6 : 0.006);
    pbdr_image_release(back);
    pbdr_image_release(im);

    CHECK(pbdr_image_read(ctx, test_path("missing.png"), &back) == PBDR_ERROR_IO && back == NULL);
    pbdr_image_release(NULL);
    pbdr_context_release(ctx);
}

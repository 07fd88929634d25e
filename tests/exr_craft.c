/* EXR files with hand-made chunks (see exr_craft.h). */
#include "exr_craft.h"

#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include <openexr.h>
#include <zlib.h>

/* Small multiples of 1/8: exact in 24-bit floats too (PXR24 keeps the top
 * 24 bits of a float), so every crafted file has one exact image. */
float exr_craft_value(int x, int y, int c)
{
    return (float)(x + EXR_CRAFT_WIDTH * y) * 0.5f + (float)c * 0.125f + 0.25f;
}

const char *exr_craft_name(exr_craft_case c)
{
    static const char *const names[EXR_CRAFT_COUNT] = {
        "exr_valid_zip.exr",         "exr_valid_pxr24.exr",         "exr_none_short_chunk.exr",
        "exr_zip_short_inflate.exr", "exr_zips_short_inflate.exr", "exr_pxr24_short_inflate.exr",
    };
    return (unsigned)c < EXR_CRAFT_COUNT ? names[c] : "?";
}

void exr_craft_zip_predict(const uint8_t *raw, uint8_t *out, size_t n)
{
    size_t half = (n + 1) / 2;
    for (size_t i = 0; i < n; i++)
        out[i % 2 ? half + i / 2 : i / 2] = raw[i];
    uint8_t prev = out[0];
    for (size_t i = 1; i < n; i++) {
        uint8_t cur = out[i];
        out[i] = (uint8_t)(cur - prev + 128);
        prev = cur;
    }
}

/* The file's channels in their (alphabetical) order, and the image channel each is. */
static const char *const channel_names[3] = {"B", "G", "R"};
static const int channel_source[3] = {2, 1, 0};

/* The unpacked bytes of lines [y0, y0 + rows): per line, per channel, the
 * width little-endian floats. */
static size_t raw_chunk(int y0, int rows, uint8_t *out)
{
    size_t n = 0;
    for (int y = y0; y < y0 + rows; y++)
        for (int c = 0; c < 3; c++)
            for (int x = 0; x < EXR_CRAFT_WIDTH; x++, n += 4) {
                float v = exr_craft_value(x, y, channel_source[c]);
                uint32_t u;
                memcpy(&u, &v, 4);
                out[n] = (uint8_t)u, out[n + 1] = (uint8_t)(u >> 8), out[n + 2] = (uint8_t)(u >> 16),
                out[n + 3] = (uint8_t)(u >> 24);
            }
    return n;
}

/* PXR24's packed form of lines [y0, y0 + rows), before zlib: per line and
 * channel, the differences of successive 24-bit floats as three byte planes
 * (high byte first). The values are exact in 24 bits, so no rounding. */
static size_t pxr24_chunk(int y0, int rows, uint8_t *out)
{
    size_t n = 0;
    for (int y = y0; y < y0 + rows; y++)
        for (int c = 0; c < 3; c++) {
            uint32_t prev = 0;
            for (int x = 0; x < EXR_CRAFT_WIDTH; x++) {
                float v = exr_craft_value(x, y, channel_source[c]);
                uint32_t u;
                memcpy(&u, &v, 4);
                uint32_t t = u >> 8, diff = t - prev;
                prev = t;
                out[n + x] = (uint8_t)(diff >> 16);
                out[n + EXR_CRAFT_WIDTH + x] = (uint8_t)(diff >> 8);
                out[n + 2 * EXR_CRAFT_WIDTH + x] = (uint8_t)diff;
            }
            n += 3 * EXR_CRAFT_WIDTH;
        }
    return n;
}

static size_t deflate_bytes(const uint8_t *src, size_t n, uint8_t *out, size_t cap)
{
    uLongf size = cap;
    return compress2(out, &size, src, n, 9) == Z_OK ? size : 0;
}

int exr_craft_write(const char *path, exr_craft_case c)
{
    static const exr_compression_t compression[EXR_CRAFT_COUNT] = {
        EXR_COMPRESSION_ZIP, EXR_COMPRESSION_PXR24, EXR_COMPRESSION_NONE,
        EXR_COMPRESSION_ZIP, EXR_COMPRESSION_ZIPS,  EXR_COMPRESSION_PXR24,
    };
    if ((unsigned)c >= EXR_CRAFT_COUNT)
        return -1;
    exr_context_t f = NULL;
    exr_context_initializer_t init = EXR_DEFAULT_CONTEXT_INITIALIZER;
    int part = 0, lines = 0;
    exr_result_t rv = exr_start_write(&f, path, EXR_WRITE_FILE_DIRECTLY, &init);
    if (rv == EXR_ERR_SUCCESS)
        rv = exr_add_part(f, "", EXR_STORAGE_SCANLINE, &part);
    if (rv == EXR_ERR_SUCCESS)
        rv = exr_initialize_required_attr_simple(f, part, EXR_CRAFT_WIDTH, EXR_CRAFT_HEIGHT, compression[c]);
    for (int k = 0; k < 3 && rv == EXR_ERR_SUCCESS; k++)
        rv = exr_add_channel(f, part, channel_names[k], EXR_PIXEL_FLOAT, EXR_PERCEPTUALLY_LINEAR, 1, 1);
    if (rv == EXR_ERR_SUCCESS)
        rv = exr_write_header(f);
    if (rv == EXR_ERR_SUCCESS)
        rv = exr_get_scanlines_per_chunk(f, part, &lines);
    enum { MOST = 16 * 3 * EXR_CRAFT_WIDTH * 4 };
    uint8_t raw[MOST], coded[MOST], packed[MOST + 1024];
    for (int y = 0; y < EXR_CRAFT_HEIGHT && rv == EXR_ERR_SUCCESS; y += lines) {
        int rows = EXR_CRAFT_HEIGHT - y < lines ? EXR_CRAFT_HEIGHT - y : lines;
        size_t n = raw_chunk(y, rows, raw), size = n;
        const uint8_t *bytes = raw; /* raw (packed == unpacked): valid in every compression */
        if (y == 0) {
            switch (c) {
            case EXR_CRAFT_VALID_ZIP:
                exr_craft_zip_predict(raw, coded, n);
                size = deflate_bytes(coded, n, packed, sizeof packed);
                bytes = packed;
                break;
            case EXR_CRAFT_VALID_PXR24:
                size = deflate_bytes(coded, pxr24_chunk(y, rows, coded), packed, sizeof packed);
                bytes = packed;
                break;
            case EXR_CRAFT_NONE_SHORT:
                size = n / 2;
                break;
            case EXR_CRAFT_ZIP_SHORT:
            case EXR_CRAFT_ZIPS_SHORT:
                exr_craft_zip_predict(raw, coded, n / 2);
                size = deflate_bytes(coded, n / 2, packed, sizeof packed);
                bytes = packed;
                break;
            case EXR_CRAFT_PXR24_SHORT:
                size = deflate_bytes(coded, pxr24_chunk(y, rows - 1, coded), packed, sizeof packed);
                bytes = packed;
                break;
            default:
                break;
            }
            if (size == 0 || (bytes != raw && size >= n)) {
                fprintf(stderr, "exr_craft: chunk 0 of %s came out %zu bytes\n", exr_craft_name(c), size);
                rv = EXR_ERR_UNKNOWN;
                break;
            }
        }
        rv = exr_write_scanline_chunk(f, part, y, bytes, size);
    }
    exr_result_t frv = f ? exr_finish(&f) : rv;
    if (rv == EXR_ERR_SUCCESS)
        rv = frv;
    if (rv != EXR_ERR_SUCCESS)
        fprintf(stderr, "exr_craft: %s: %s\n", path, exr_get_default_error_message(rv));
    return rv == EXR_ERR_SUCCESS ? 0 : -1;
}

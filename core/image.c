#include "image.h"

#include <errno.h>
#include <fcntl.h>
#include <limits.h>
#include <math.h>
#include <pthread.h>
#include <setjmp.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <unistd.h>

#include <openexr.h>
#include <png.h>
#include <zlib.h>

#include "fileio.h"
#include "image_oiio.h"
#include "module.h"

struct pbdr_image {
    pbdr_context *ctx;
    image img;
};

/* ------------------------------------------------------------------ basics */

pbdr_status image_alloc(pbdr_context *ctx, image *img, int width, int height, int channels)
{
    memset(img, 0, sizeof *img);
    if (width < 1 || height < 1)
        return pbdr_fail(ctx, PBDR_ERROR_INVALID_ARGUMENT, "image size %dx%d is invalid", width,
                         height);
    if (channels < 1 || channels > 4)
        return pbdr_fail(ctx, PBDR_ERROR_INVALID_ARGUMENT,
                         "%d channels is invalid (1 to 4 allowed)", channels);
    if (width > IMAGE_MAX_SIDE || height > IMAGE_MAX_SIDE ||
        (size_t)width * (size_t)height > IMAGE_MAX_PIXELS)
        return pbdr_fail(ctx, PBDR_ERROR_LIMIT,
                         "image size %dx%d exceeds the limit (%d per side, %zu pixels)", width,
                         height, IMAGE_MAX_SIDE, IMAGE_MAX_PIXELS);
    img->data = calloc((size_t)width * (size_t)height * (size_t)channels, sizeof(float));
    if (!img->data)
        return pbdr_fail(ctx, PBDR_ERROR_OUT_OF_MEMORY, "out of memory for a %dx%d image", width,
                         height);
    img->width = width;
    img->height = height;
    img->channels = channels;
    return PBDR_OK;
}

void image_free(image *img)
{
    if (!img)
        return;
    free(img->data);
    memset(img, 0, sizeof *img);
}

float srgb_to_linear(float v)
{
    return v <= 0.04045f ? v / 12.92f : powf((v + 0.055f) / 1.055f, 2.4f);
}

float linear_to_srgb(float v)
{
    return v <= 0.0031308f ? v * 12.92f : 1.055f * powf(v, 1.0f / 2.4f) - 0.055f;
}

/* Alpha is coverage, not light: only the colour channels carry the transfer curve. */
static int image_color_channels(int channels)
{
    return channels >= 3 ? 3 : 1;
}

/* -------------------------------------------------------------- EXR stream */

/* Our own streams rather than the library's file I/O: the default stream
 * keeps its descriptor in the user data slot, and we need that slot to
 * collect error messages. Reading preads from fd; writing collects the file
 * in memory (the library writes the header and chunks in order, then goes
 * back for the chunk offset table), which then goes to the output file
 * through atomic_file's fp, so that its every byte is checked. */
typedef struct exr_stream {
    int fd;
    uint8_t *bytes;    /* writing: the file so far */
    size_t size, capacity;
    char message[512]; /* first error the library reported */
} exr_stream;

static void exr_record_error(exr_const_context_t f, exr_result_t code, const char *msg)
{
    (void)code;
    void *user = NULL;
    if (!f || exr_get_user_data(f, &user) != EXR_ERR_SUCCESS || !user)
        return;
    exr_stream *s = user;
    if (!s->message[0])
        snprintf(s->message, sizeof s->message, "%s", msg);
}

/* A write context reports errors while holding its mutex, which
 * exr_get_user_data takes too, so a write handler cannot reach our state;
 * write failures are described from their result codes instead. */
static void exr_ignore_error(exr_const_context_t f, exr_result_t code, const char *msg)
{
    (void)f; (void)code; (void)msg;
}

static int64_t exr_stream_read(exr_const_context_t f, void *user, void *buffer, uint64_t size,
                               uint64_t offset, exr_stream_error_func_ptr_t error_cb)
{
    exr_stream *s = user;
    uint64_t done = 0;
    while (done < size) {
        ssize_t n = pread(s->fd, (char *)buffer + done, size - done, (off_t)(offset + done));
        if (n < 0 && errno == EINTR)
            continue;
        if (n < 0) {
            error_cb(f, EXR_ERR_READ_IO, "read error: %s", strerror(errno));
            return -1;
        }
        if (n == 0)
            break;
        done += (uint64_t)n;
    }
    return (int64_t)done;
}

static int64_t exr_stream_size(exr_const_context_t f, void *user)
{
    (void)f;
    exr_stream *s = user;
    struct stat st;
    return fstat(s->fd, &st) == 0 ? (int64_t)st.st_size : -1;
}

static int64_t exr_stream_write(exr_const_context_t f, void *user, const void *buffer,
                                uint64_t size, uint64_t offset,
                                exr_stream_error_func_ptr_t error_cb)
{
    exr_stream *s = user;
    if (offset > SIZE_MAX - size) {
        error_cb(f, EXR_ERR_WRITE_IO, "write past the addressable size");
        return -1;
    }
    size_t end = (size_t)(offset + size);
    if (end > s->capacity) {
        size_t cap = s->capacity ? s->capacity : 1 << 16;
        while (cap < end)
            cap = cap > SIZE_MAX / 2 ? end : 2 * cap;
        uint8_t *grown = realloc(s->bytes, cap);
        if (!grown) {
            error_cb(f, EXR_ERR_OUT_OF_MEMORY, "out of memory");
            return -1;
        }
        s->bytes = grown;
        s->capacity = cap;
    }
    if (offset > s->size)
        memset(s->bytes + s->size, 0, (size_t)offset - s->size);
    memcpy(s->bytes + offset, buffer, (size_t)size);
    if (end > s->size)
        s->size = end;
    return (int64_t)size;
}

/* ---------------------------------------------------------------- EXR read */

static pbdr_status exr_fail(pbdr_context *ctx, const char *path, const exr_stream *s,
                            exr_result_t rv)
{
    pbdr_status st = rv == EXR_ERR_OUT_OF_MEMORY ? PBDR_ERROR_OUT_OF_MEMORY
                   : rv == EXR_ERR_READ_IO || rv == EXR_ERR_FILE_ACCESS ? PBDR_ERROR_IO
                                                                        : PBDR_ERROR_PARSE;
    return pbdr_fail(ctx, st, "%s: %s", path,
                     s->message[0] ? s->message : exr_get_default_error_message(rv));
}

typedef struct exr_layout {
    exr_attr_box2i_t window;
    const char *names[4]; /* file channel feeding each image channel */
} exr_layout;

/* Where the chunk being decoded lands; reached by exr_unpack_chunk and
 * exr_checked_decompress through decoding_user_data. */
typedef struct exr_chunk_target {
    const exr_layout *layout;
    image *img;
    float *dst;   /* image pixel at the chunk's top-left corner */
    int unpacked; /* set by the unpacker: the library skips it for empty blocks */
    exr_compression_t compression;
    exr_result_t (*library_decompress)(exr_decode_pipeline_t *dec);
    char refused[256]; /* why exr_checked_decompress refused the chunk */
} exr_chunk_target;

static uint32_t read_le32(const uint8_t *p)
{
    return (uint32_t)p[0] | (uint32_t)p[1] << 8 | (uint32_t)p[2] << 16 | (uint32_t)p[3] << 24;
}

static float half_to_float(uint16_t h)
{
    uint32_t sign = (uint32_t)(h & 0x8000u) << 16, bits;
    uint32_t exponent = (h >> 10) & 0x1fu, mantissa = h & 0x3ffu;
    if (exponent == 0x1f)
        bits = sign | 0x7f800000u | mantissa << 13; /* inf, NaN */
    else if (exponent != 0)
        bits = sign | (exponent + 112u) << 23 | mantissa << 13; /* rebias 15 -> 127 */
    else if (mantissa == 0)
        bits = sign;
    else /* subnormal: mantissa * 2^-24, exact in float */
        return (sign ? -1.0f : 1.0f) * ldexpf((float)mantissa, -24);
    float f;
    memcpy(&f, &bits, sizeof f);
    return f;
}

static float exr_sample_to_float(const uint8_t *p, uint16_t type)
{
    if (type == EXR_PIXEL_HALF)
        return half_to_float((uint16_t)(p[0] | p[1] << 8));
    uint32_t u = read_le32(p);
    if (type == EXR_PIXEL_UINT)
        return (float)u;
    float f;
    memcpy(&f, &u, sizeof f);
    return f;
}

/* Our own unpack stage: OpenEXR 3.1.5's fast half->float paths for four
 * interleaved channels write them in reversed order (found by
 * image_exr_half_scanline_data_window), so we only let the library read
 * and decompress. The unpacked block holds, line by line, each channel's
 * little-endian samples in channel-list order; subsampled channels (never
 * ours, see exr_choose_channels) appear only on lines y % y_samples == 0. */
static exr_result_t exr_unpack_chunk(exr_decode_pipeline_t *dec)
{
    exr_chunk_target *t = dec->decoding_user_data;
    const uint8_t *src = dec->unpacked_buffer;
    const uint8_t *end = src ? src + dec->chunk.unpacked_size : NULL;
    image *img = t->img;
    size_t nc = (size_t)img->channels, line_floats = (size_t)img->width * nc;
    for (int y = 0; y < dec->chunk.height; y++) {
        for (int c = 0; c < dec->channel_count; c++) {
            const exr_coding_channel_info_t *ch = &dec->channels[c];
            if (ch->height == 0 || (ch->y_samples > 1 && (dec->chunk.start_y + y) % ch->y_samples))
                continue;
            size_t bytes = (size_t)ch->width * (size_t)ch->bytes_per_element;
            if (!src || ch->width < 0 || (size_t)(end - src) < bytes)
                return EXR_ERR_CORRUPT_CHUNK;
            size_t k = 0;
            while (k < nc && strcmp(ch->channel_name, t->layout->names[k]) != 0)
                k++;
            if (k < nc) {
                float *dst = t->dst + (size_t)y * line_floats + k;
                for (int x = 0; x < ch->width; x++)
                    dst[(size_t)x * nc] =
                        exr_sample_to_float(src + (size_t)x * ch->bytes_per_element, ch->data_type);
            }
            src += bytes;
        }
    }
    t->unpacked = 1;
    return EXR_ERR_SUCCESS;
}

/* ------------------------------------------------- EXR chunk checks (read)
 *
 * OpenEXR fixed three ways a corrupt chunk decodes "successfully" after
 * 3.1.5, the version Debian 12 ships; pbdr checks each itself before the
 * library decodes a chunk, whatever version is installed (as
 * media/vdb_scan.cpp does for OpenVDB):
 *  - ZIP/ZIPS: a complete zlib stream that inflates to fewer bytes than the
 *    chunk's pixels was accepted, leaving the rest of the buffer as it was
 *    (upstream PR #2547);
 *  - NO_COMPRESSION: a scanline chunk whose packed size is smaller than its
 *    pixels was accepted and its pixels read from a buffer nothing filled
 *    (PR #2548);
 *  - PXR24: a short zlib stream was accepted while the decoder walked on
 *    through the scratch buffer as if the full block were there (PR #2310).
 * So a compressed ZIP, ZIPS or PXR24 chunk must inflate to exactly the bytes
 * its channels need (PXR24 keeps 3 bytes per float sample, 2 per half, 4 per
 * uint), and an uncompressed chunk must hold exactly its pixels. The same
 * PR #2547 fixed DWA's zlib block; OpenEXR 3.1.5's core API has no DWA
 * decoder at all, so such files fail in the library. */

/* The byte count a complete zlib stream inflates to, or -1 when src is not
 * one. Only the count is kept: the output goes through a small window, and
 * inflating stops once more than limit bytes have come out (the count so
 * far, above limit, is returned then). */
static int64_t zlib_inflated_size(const uint8_t *src, uint64_t size, uint64_t limit)
{
    z_stream z;
    memset(&z, 0, sizeof z);
    if (size > UINT32_MAX || inflateInit(&z) != Z_OK)
        return -1;
    uint8_t window[1 << 15];
    z.next_in = (Bytef *)src;
    z.avail_in = (uInt)size;
    uint64_t total = 0;
    int rv;
    do {
        z.next_out = window;
        z.avail_out = sizeof window;
        rv = inflate(&z, Z_NO_FLUSH);
        total += sizeof window - z.avail_out;
    } while (rv == Z_OK && total <= limit);
    inflateEnd(&z);
    if (total > limit)
        return (int64_t)total;
    return rv == Z_STREAM_END ? (int64_t)total : -1;
}

/* The bytes a chunk's zlib stream must inflate to: its unpacked size, or
 * for PXR24 the packed samples (floats cut to 24 bits). */
static uint64_t exr_inflated_chunk_bytes(const exr_decode_pipeline_t *dec, exr_compression_t compression)
{
    if (compression != EXR_COMPRESSION_PXR24)
        return dec->chunk.unpacked_size;
    uint64_t total = 0;
    for (int y = 0; y < dec->chunk.height; y++)
        for (int c = 0; c < dec->channel_count; c++) {
            const exr_coding_channel_info_t *ch = &dec->channels[c];
            if (ch->height == 0 || (ch->y_samples > 1 && (dec->chunk.start_y + y) % ch->y_samples))
                continue;
            uint64_t per = ch->data_type == EXR_PIXEL_HALF ? 2 : ch->data_type == EXR_PIXEL_FLOAT ? 3 : 4;
            total += (uint64_t)(ch->width > 0 ? ch->width : 0) * per;
        }
    return total;
}

/* Stands in for the library's decompress step: checks the zlib-based
 * chunks, then lets the library decompress them. */
static exr_result_t exr_checked_decompress(exr_decode_pipeline_t *dec)
{
    exr_chunk_target *t = dec->decoding_user_data;
    int zlib_coded = t->compression == EXR_COMPRESSION_ZIP || t->compression == EXR_COMPRESSION_ZIPS ||
                     t->compression == EXR_COMPRESSION_PXR24;
    /* packed == unpacked: stored raw, which every compression allows. */
    if (zlib_coded && dec->chunk.packed_size != dec->chunk.unpacked_size) {
        uint64_t want = exr_inflated_chunk_bytes(dec, t->compression);
        int64_t got = dec->packed_buffer ? zlib_inflated_size(dec->packed_buffer, dec->chunk.packed_size, want)
                                         : -1;
        if (got != (int64_t)want) {
            if (got < 0)
                snprintf(t->refused, sizeof t->refused, "chunk %d is not a complete zlib stream", dec->chunk.idx);
            else if ((uint64_t)got > want)
                snprintf(t->refused, sizeof t->refused, "chunk %d inflates to more than the %llu bytes its pixels "
                         "need", dec->chunk.idx, (unsigned long long)want);
            else
                snprintf(t->refused, sizeof t->refused, "chunk %d inflates to %lld bytes, not the %llu its pixels "
                         "need", dec->chunk.idx, (long long)got, (unsigned long long)want);
            return EXR_ERR_CORRUPT_CHUNK;
        }
    }
    return t->library_decompress ? t->library_decompress(dec) : EXR_ERR_SUCCESS;
}

/* Decodes one chunk (a scanline block or a tile) into img at pixel (x0, y0). */
static pbdr_status exr_decode_chunk(pbdr_context *ctx, const char *path, exr_context_t f,
                                    const exr_stream *s, exr_chunk_target *target,
                                    exr_decode_pipeline_t *dec, int *dec_ready,
                                    const exr_chunk_info_t *cinfo, int64_t x0, int64_t y0)
{
    image *img = target->img;
    if (x0 < 0 || y0 < 0 || cinfo->width < 1 || cinfo->height < 1 ||
        x0 + cinfo->width > img->width || y0 + cinfo->height > img->height)
        return pbdr_fail(ctx, PBDR_ERROR_PARSE, "%s: chunk %d lies outside the data window", path,
                         cinfo->idx);
    exr_result_t rv;
    if (*dec_ready) {
        rv = exr_decoding_update(f, 0, cinfo, dec);
    } else {
        /* No channel has a destination when the default routines are
         * chosen, so the library keeps its read-then-decompress path and
         * never reads straight into our pixels; then our unpacker goes in. */
        rv = exr_decoding_initialize(f, 0, cinfo, dec);
        if (rv == EXR_ERR_SUCCESS) {
            *dec_ready = 1;
            for (int c = 0; c < dec->channel_count; c++)
                dec->channels[c].decode_to_ptr = NULL;
            rv = exr_decoding_choose_default_routines(f, 0, dec);
            dec->unpack_and_convert_fn = exr_unpack_chunk;
            target->library_decompress = dec->decompress_fn;
            dec->decompress_fn = exr_checked_decompress;
            dec->decoding_user_data = target;
        }
    }
    if (rv != EXR_ERR_SUCCESS)
        return exr_fail(ctx, path, s, rv);
    if (target->compression == EXR_COMPRESSION_NONE && cinfo->packed_size != cinfo->unpacked_size)
        return pbdr_fail(ctx, PBDR_ERROR_PARSE, "%s: chunk %d is stored uncompressed but holds %llu bytes, not the "
                         "%llu its pixels need (corrupt)", path, cinfo->idx, (unsigned long long)cinfo->packed_size,
                         (unsigned long long)cinfo->unpacked_size);
    for (int c = 0; c < dec->channel_count; c++)
        if (dec->channels[c].x_samples == 1 && dec->channels[c].y_samples == 1 &&
            (dec->channels[c].width != cinfo->width || dec->channels[c].height != cinfo->height))
            return pbdr_fail(ctx, PBDR_ERROR_PARSE, "%s: channel %s has a %dx%d block in a %dx%d "
                             "chunk", path, dec->channels[c].channel_name, dec->channels[c].width,
                             dec->channels[c].height, cinfo->width, cinfo->height);
    target->dst = img->data + ((size_t)y0 * (size_t)img->width + (size_t)x0) *
                                  (size_t)img->channels;
    target->unpacked = 0;
    target->refused[0] = '\0';
    rv = exr_decoding_run(f, 0, dec);
    if (rv != EXR_ERR_SUCCESS && target->refused[0])
        return pbdr_fail(ctx, PBDR_ERROR_PARSE, "%s: %s (corrupt)", path, target->refused);
    if (rv != EXR_ERR_SUCCESS)
        return exr_fail(ctx, path, s, rv);
    if (!target->unpacked)
        return pbdr_fail(ctx, PBDR_ERROR_PARSE, "%s: chunk %d holds no pixel data", path,
                         cinfo->idx);
    return PBDR_OK;
}

/* Picks R,G,B[,A] or else Y[,A] from the channel list; every channel used must
 * be sampled at full resolution, since image has no subsampled layout. */
static pbdr_status exr_choose_channels(pbdr_context *ctx, const char *path,
                                       const exr_attr_chlist_t *list, exr_layout *layout,
                                       int *channels)
{
    const exr_attr_chlist_entry_t *r = NULL, *g = NULL, *b = NULL, *a = NULL, *y = NULL;
    for (int i = 0; i < list->num_channels; i++) {
        const exr_attr_chlist_entry_t *e = &list->entries[i];
        const char *n = e->name.str;
        if (!n)
            continue;
        if (strcmp(n, "R") == 0) r = e;
        else if (strcmp(n, "G") == 0) g = e;
        else if (strcmp(n, "B") == 0) b = e;
        else if (strcmp(n, "A") == 0) a = e;
        else if (strcmp(n, "Y") == 0) y = e;
    }
    const exr_attr_chlist_entry_t *used[4];
    int n = 0;
    if (r && g && b) {
        used[n++] = r;
        used[n++] = g;
        used[n++] = b;
    } else if (y) {
        used[n++] = y;
    } else {
        return pbdr_fail(ctx, PBDR_ERROR_UNSUPPORTED,
                         "%s: no R,G,B or Y channels (only these channel sets are read)", path);
    }
    if (a)
        used[n++] = a;
    for (int k = 0; k < n; k++) {
        if (used[k]->x_sampling != 1 || used[k]->y_sampling != 1)
            return pbdr_fail(ctx, PBDR_ERROR_UNSUPPORTED, "%s: channel %s is subsampled", path,
                             used[k]->name.str);
        layout->names[k] = used[k]->name.str;
    }
    *channels = n;
    return PBDR_OK;
}

static pbdr_status exr_read_part(pbdr_context *ctx, const char *path, exr_context_t f,
                                 const exr_stream *s, image *out)
{
    exr_storage_t storage;
    exr_layout layout = {0};
    const exr_attr_chlist_t *list = NULL;
    exr_compression_t compression = EXR_COMPRESSION_NONE;
    exr_result_t rv = exr_get_storage(f, 0, &storage);
    if (rv == EXR_ERR_SUCCESS)
        rv = exr_get_compression(f, 0, &compression);
    if (rv == EXR_ERR_SUCCESS)
        rv = exr_get_data_window(f, 0, &layout.window);
    if (rv == EXR_ERR_SUCCESS)
        rv = exr_get_channels(f, 0, &list);
    if (rv != EXR_ERR_SUCCESS)
        return exr_fail(ctx, path, s, rv);
    if (storage != EXR_STORAGE_SCANLINE && storage != EXR_STORAGE_TILED)
        return pbdr_fail(ctx, PBDR_ERROR_UNSUPPORTED, "%s: deep EXR images are not supported",
                         path);
    if (!list)
        return pbdr_fail(ctx, PBDR_ERROR_PARSE, "%s: no channel list", path);

    int channels = 0;
    pbdr_status st = exr_choose_channels(ctx, path, list, &layout, &channels);
    if (st != PBDR_OK)
        return st;
    int64_t width = (int64_t)layout.window.max.x - layout.window.min.x + 1;
    int64_t height = (int64_t)layout.window.max.y - layout.window.min.y + 1;
    if (width < 1 || height < 1)
        return pbdr_fail(ctx, PBDR_ERROR_PARSE, "%s: empty data window", path);
    if (width > IMAGE_MAX_SIDE || height > IMAGE_MAX_SIDE)
        return pbdr_fail(ctx, PBDR_ERROR_LIMIT, "%s: image size %lldx%lld exceeds the limit of "
                         "%d per side", path, (long long)width, (long long)height, IMAGE_MAX_SIDE);
    /* A header is only a few bytes, so before allocating check that the
     * file could hold the announced pixels: no EXR compression packs more
     * than about 10^5 half-float samples into a byte (zlib tops out near
     * 1000:1; DWA on constant blocks near 10^4-10^5), so 2^20 is generous. */
    struct stat fst;
    double samples = (double)width * (double)height * channels;
    if (fstat(s->fd, &fst) == 0 && samples * 2.0 > (double)fst.st_size * 1048576.0)
        return pbdr_fail(ctx, PBDR_ERROR_LIMIT, "%s: the header announces %lldx%lld pixels, more than a file "
                         "of %lld bytes can hold (truncated or corrupt)", path, (long long)width,
                         (long long)height, (long long)fst.st_size);
    st = image_alloc(ctx, out, (int)width, (int)height, channels);
    if (st != PBDR_OK) {
        pbdr_error_prefix(ctx, "%s", path);
        return st;
    }

    exr_decode_pipeline_t dec = EXR_DECODE_PIPELINE_INITIALIZER;
    exr_chunk_target target = {.layout = &layout, .img = out, .compression = compression};
    int dec_ready = 0;
    exr_chunk_info_t cinfo;
    if (storage == EXR_STORAGE_SCANLINE) {
        int32_t lines = 0;
        rv = exr_get_scanlines_per_chunk(f, 0, &lines);
        if (rv == EXR_ERR_SUCCESS && lines < 1)
            rv = EXR_ERR_INVALID_ATTR;
        for (int64_t y = layout.window.min.y; rv == EXR_ERR_SUCCESS && st == PBDR_OK &&
                                              y <= layout.window.max.y; y += lines) {
            rv = exr_read_scanline_chunk_info(f, 0, (int)y, &cinfo);
            if (rv == EXR_ERR_SUCCESS)
                st = exr_decode_chunk(ctx, path, f, s, &target, &dec, &dec_ready, &cinfo, 0,
                                      (int64_t)cinfo.start_y - layout.window.min.y);
        }
    } else {
        /* Level (0, 0) is the full-resolution image of a mip- or rip-mapped file. */
        int32_t tile_w = 0, tile_h = 0, level_w = 0, level_h = 0;
        rv = exr_get_tile_sizes(f, 0, 0, 0, &tile_w, &tile_h);
        if (rv == EXR_ERR_SUCCESS)
            rv = exr_get_level_sizes(f, 0, 0, 0, &level_w, &level_h);
        if (rv == EXR_ERR_SUCCESS && (tile_w < 1 || tile_h < 1 || level_w != width ||
                                      level_h != height))
            rv = EXR_ERR_INVALID_ATTR;
        int tiles_x = rv == EXR_ERR_SUCCESS ? (int)((width + tile_w - 1) / tile_w) : 0;
        int tiles_y = rv == EXR_ERR_SUCCESS ? (int)((height + tile_h - 1) / tile_h) : 0;
        for (int ty = 0; ty < tiles_y && rv == EXR_ERR_SUCCESS && st == PBDR_OK; ty++)
            for (int tx = 0; tx < tiles_x && rv == EXR_ERR_SUCCESS && st == PBDR_OK; tx++) {
                rv = exr_read_tile_chunk_info(f, 0, tx, ty, 0, 0, &cinfo);
                if (rv == EXR_ERR_SUCCESS)
                    st = exr_decode_chunk(ctx, path, f, s, &target, &dec, &dec_ready, &cinfo,
                                          (int64_t)tx * tile_w, (int64_t)ty * tile_h);
            }
    }
    if (dec_ready)
        exr_decoding_destroy(f, &dec);
    if (st == PBDR_OK && rv != EXR_ERR_SUCCESS)
        st = exr_fail(ctx, path, s, rv);
    if (st != PBDR_OK)
        image_free(out);
    return st;
}

/* Takes ownership of fd. */
static pbdr_status exr_read_file(pbdr_context *ctx, const char *path, int fd, image *out)
{
    exr_stream s = {.fd = fd};
    exr_context_initializer_t init = EXR_DEFAULT_CONTEXT_INITIALIZER;
    init.error_handler_fn = exr_record_error;
    init.user_data = &s;
    init.read_fn = exr_stream_read;
    init.size_fn = exr_stream_size;
    exr_context_t f = NULL;
    exr_result_t rv = exr_start_read(&f, path, &init);
    pbdr_status st;
    if (rv == EXR_ERR_SUCCESS) {
        st = exr_read_part(ctx, path, f, &s, out);
        exr_finish(&f);
    } else {
        st = exr_fail(ctx, path, &s, rv);
    }
    close(fd);
    out->srgb_encoded = 0;
    return st;
}

/* ------------------------------------------------------ read-back checks */

/* What was read back against what was meant: the size, then every value,
 * bit for bit (a NaN must come back as the same NaN). */
static pbdr_status verify_same_pixels(pbdr_context *ctx, const char *path, const image *want, const image *got)
{
    if (got->width != want->width || got->height != want->height || got->channels != want->channels)
        return pbdr_fail(ctx, PBDR_ERROR_IO, "%s: read-back check failed: the file holds %dx%d pixels of %d "
                         "channels, %dx%d of %d were written; nothing was put in place", path, got->width,
                         got->height, got->channels, want->width, want->height, want->channels);
    size_t n = (size_t)want->width * (size_t)want->height * (size_t)want->channels;
    if (memcmp(got->data, want->data, n * sizeof(float)) == 0)
        return PBDR_OK;
    size_t i = 0;
    while (i < n && memcmp(&got->data[i], &want->data[i], sizeof(float)) == 0)
        i++;
    size_t px = i / (size_t)want->channels;
    return pbdr_fail(ctx, PBDR_ERROR_IO, "%s: read-back check failed: pixel (%zu, %zu) channel %zu reads as %.9g, "
                     "%.9g was written; nothing was put in place", path, px % (size_t)want->width,
                     px / (size_t)want->width, i % (size_t)want->channels, (double)got->data[i],
                     (double)want->data[i]);
}

static pbdr_status image_read_as(pbdr_context *ctx, const char *path, const char *display_path, image *out);

/* atomic_file_verify_fn of both image formats: user is the image the file
 * must decode to (for PNG, the 8-bit values as image_read returns them). */
static pbdr_status image_verify_written(pbdr_context *ctx, const char *written, const char *path, void *user)
{
    image back;
    pbdr_status st = image_read_as(ctx, written, path, &back);
    if (st != PBDR_OK)
        return atomic_file_verify_failed(ctx, written, path, st);
    st = verify_same_pixels(ctx, path, user, &back);
    image_free(&back);
    return st;
}

/* --------------------------------------------------------------- EXR write
 *
 * pbdr compresses every chunk itself, in the ZIP coding of the EXR format
 * (16 scanlines per chunk, the bytes OpenEXR's ZIP writes), and hands
 * OpenEXR finished chunks (exr_write_scanline_chunk): the library writes the
 * header, the chunk framing and the offset table, never pixel data. A chunk
 * that zlib does not make strictly smaller is stored raw, as the format
 * wants (a reader takes packed size == unpacked size to mean raw). OpenEXR
 * 3.1.5's own ZIP/ZIPS encoder gets exactly that case wrong: when the zlib
 * stream comes out exactly as long as the raw chunk it stores the zlib
 * bytes, which every reader then takes as raw pixels (openexr#2306, fixed by
 * PR #2307 after 3.1.5; about one chunk in 300 of real renders). With the
 * compression done here the files are right whatever OpenEXR is installed,
 * and image_write reads every file back before it is put in place. */

static const char *const exr_channel_names[4][4] = {
    {"Y"}, {"Y", "A"}, {"R", "G", "B"}, {"R", "G", "B", "A"},
};

/* The ZIP coding's two reversible steps before zlib (they make float data
 * compress better): the bytes are split into the even-indexed then the
 * odd-indexed ones, then each byte is replaced by its difference to the one
 * before it, plus 128, modulo 256. */
static void exr_zip_predict(const uint8_t *raw, uint8_t *out, size_t n)
{
    uint8_t *even = out, *odd = out + (n + 1) / 2;
    for (size_t i = 0; i < n; i += 2) {
        *even++ = raw[i];
        if (i + 1 < n)
            *odd++ = raw[i + 1];
    }
    uint8_t prev = out[0];
    for (size_t i = 1; i < n; i++) {
        uint8_t cur = out[i];
        out[i] = (uint8_t)(cur - prev + 128);
        prev = cur;
    }
}

static void put_le32(uint8_t *dst, float v)
{
    uint32_t u;
    memcpy(&u, &v, sizeof u);
    dst[0] = (uint8_t)u, dst[1] = (uint8_t)(u >> 8), dst[2] = (uint8_t)(u >> 16), dst[3] = (uint8_t)(u >> 24);
}

/* Packs, compresses and writes every scanline chunk. A chunk holds its
 * lines one after another, each line its channels in the file's
 * (alphabetical) channel order, each channel width little-endian floats. */
static exr_result_t exr_write_chunks(exr_context_t f, const image *img)
{
    int32_t lines = 0;
    int level = -1;
    const exr_attr_chlist_t *list = NULL;
    exr_result_t rv = exr_get_scanlines_per_chunk(f, 0, &lines);
    if (rv == EXR_ERR_SUCCESS)
        rv = exr_get_zip_compression_level(f, 0, &level);
    if (rv == EXR_ERR_SUCCESS)
        rv = exr_get_channels(f, 0, &list);
    if (rv != EXR_ERR_SUCCESS)
        return rv;
    size_t nc = (size_t)img->channels, width = (size_t)img->width;
    if (lines < 1 || !list || list->num_channels != img->channels)
        return EXR_ERR_INVALID_ARGUMENT;
    size_t source[4]; /* file channel -> image channel */
    for (int c = 0; c < list->num_channels; c++) {
        size_t k = 0;
        while (k < nc && strcmp(list->entries[c].name.str, exr_channel_names[nc - 1][k]) != 0)
            k++;
        if (k == nc)
            return EXR_ERR_INVALID_ARGUMENT;
        source[c] = k;
    }
    size_t line_bytes = width * nc * sizeof(float), most = (size_t)lines * line_bytes;
    uLong bound = compressBound((uLong)most);
    uint8_t *raw = malloc(most), *predicted = malloc(most), *zipped = malloc(bound);
    if (!raw || !predicted || !zipped)
        rv = EXR_ERR_OUT_OF_MEMORY;
    for (int y = 0; y < img->height && rv == EXR_ERR_SUCCESS; y += lines) {
        int rows = img->height - y < lines ? img->height - y : lines;
        size_t size = (size_t)rows * line_bytes;
        uint8_t *p = raw;
        for (int r = 0; r < rows; r++) {
            const float *line = img->data + (size_t)(y + r) * width * nc;
            for (int c = 0; c < list->num_channels; c++)
                for (size_t x = 0; x < width; x++, p += 4)
                    put_le32(p, line[x * nc + source[c]]);
        }
        exr_zip_predict(raw, predicted, size);
        uLongf zipped_size = bound;
        if (compress2(zipped, &zipped_size, predicted, (uLong)size, level < 0 ? Z_DEFAULT_COMPRESSION : level) !=
            Z_OK) {
            rv = EXR_ERR_OUT_OF_MEMORY;
            break;
        }
        if (zipped_size < size)
            rv = exr_write_scanline_chunk(f, 0, y, zipped, zipped_size);
        else
            rv = exr_write_scanline_chunk(f, 0, y, raw, size);
    }
    free(raw);
    free(predicted);
    free(zipped);
    return rv;
}

static pbdr_status exr_write_file(pbdr_context *ctx, const char *path, const image *img)
{
    atomic_file af;
    pbdr_status st = atomic_file_open(ctx, path, &af);
    if (st != PBDR_OK)
        return st;
    exr_stream s = {.fd = -1};
    exr_context_initializer_t init = EXR_DEFAULT_CONTEXT_INITIALIZER;
    init.error_handler_fn = exr_ignore_error;
    init.user_data = &s;
    init.write_fn = exr_stream_write;
    exr_context_t f = NULL;
    exr_result_t rv = exr_start_write(&f, path, EXR_WRITE_FILE_DIRECTLY, &init);
    int started = rv == EXR_ERR_SUCCESS, part = 0;
    if (rv == EXR_ERR_SUCCESS)
        rv = exr_add_part(f, "", EXR_STORAGE_SCANLINE, &part);
    if (rv == EXR_ERR_SUCCESS)
        rv = exr_initialize_required_attr_simple(f, part, img->width, img->height,
                                                 EXR_COMPRESSION_ZIP);
    for (int c = 0; c < img->channels && rv == EXR_ERR_SUCCESS; c++)
        rv = exr_add_channel(f, part, exr_channel_names[img->channels - 1][c], EXR_PIXEL_FLOAT,
                             EXR_PERCEPTUALLY_LINEAR, 1, 1);
    if (rv == EXR_ERR_SUCCESS)
        rv = exr_write_header(f);
    if (rv == EXR_ERR_SUCCESS)
        rv = exr_write_chunks(f, img);
    if (started) {
        /* finish writes the chunk offset table, so its result matters too. */
        exr_result_t frv = exr_finish(&f);
        if (rv == EXR_ERR_SUCCESS)
            rv = frv;
    }
    if (rv == EXR_ERR_SUCCESS && (fwrite(s.bytes, 1, s.size, af.fp) != s.size || fflush(af.fp) != 0))
        rv = EXR_ERR_WRITE_IO;
    free(s.bytes);
    if (rv != EXR_ERR_SUCCESS) {
        atomic_file_abort(&af);
        return pbdr_fail(ctx, rv == EXR_ERR_OUT_OF_MEMORY ? PBDR_ERROR_OUT_OF_MEMORY
                                                          : PBDR_ERROR_IO,
                         "%s: cannot write EXR: %s", path, exr_get_default_error_message(rv));
    }
    /* Its bytes are checked by atomic_file; its content must decode to
     * exactly the floats it was given (image_read returns what an EXR
     * holds, bit for bit). */
    image want = *img;
    want.srgb_encoded = 0;
    return atomic_file_commit_verified(ctx, &af, image_verify_written, &want);
}

/* ---------------------------------------------------------------- PNG read */

/* libpng reports errors by longjmp; everything that must survive one lives
 * here, reached through a pointer, never in a local of the setjmp frame. */
typedef struct png_reader {
    const char *path;
    FILE *fp;
    png_structp png;
    png_infop info;
    unsigned char *pixels;
    png_bytep *rows;
    char message[256];
} png_reader;

static void png_reader_error(png_structp png, png_const_charp msg)
{
    png_reader *r = png_get_error_ptr(png);
    snprintf(r->message, sizeof r->message, "%s", msg);
    png_longjmp(png, 1);
}

static void png_reader_warning(png_structp png, png_const_charp msg)
{
    (void)png; (void)msg;
}

static pbdr_status png_decode(pbdr_context *ctx, png_reader *r, image *out)
{
    if (setjmp(png_jmpbuf(r->png)))
        return pbdr_fail(ctx, PBDR_ERROR_PARSE, "%s: corrupt or truncated PNG (libpng: %s)", r->path, r->message);
    png_init_io(r->png, r->fp);
    /* The 8-byte signature was consumed when sniffing the format. */
    png_set_sig_bytes(r->png, 8);
    png_read_info(r->png, r->info);
    /* Palette -> RGB, gray below 8 bits -> 8 bits, tRNS -> alpha; 16 bits stay. */
    png_set_expand(r->png);
    png_set_interlace_handling(r->png);
    png_read_update_info(r->png, r->info);
    png_uint_32 width = png_get_image_width(r->png, r->info);
    png_uint_32 height = png_get_image_height(r->png, r->info);
    int channels = png_get_channels(r->png, r->info);
    int bytes = png_get_bit_depth(r->png, r->info) == 16 ? 2 : 1;
    if (width > IMAGE_MAX_SIDE || height > IMAGE_MAX_SIDE)
        return pbdr_fail(ctx, PBDR_ERROR_LIMIT, "%s: image size %ux%u exceeds the limit of %d "
                         "per side", r->path, (unsigned)width, (unsigned)height, IMAGE_MAX_SIDE);
    pbdr_status st = image_alloc(ctx, out, (int)width, (int)height, channels);
    if (st != PBDR_OK) {
        pbdr_error_prefix(ctx, "%s", r->path);
        return st;
    }
    size_t row_bytes = png_get_rowbytes(r->png, r->info);
    if (row_bytes != (size_t)width * (size_t)channels * (size_t)bytes)
        return pbdr_fail(ctx, PBDR_ERROR_INTERNAL, "%s: unexpected PNG row size", r->path);
    r->pixels = malloc(row_bytes * height);
    r->rows = malloc(height * sizeof *r->rows);
    if (!r->pixels || !r->rows)
        return pbdr_fail(ctx, PBDR_ERROR_OUT_OF_MEMORY, "%s: out of memory", r->path);
    for (png_uint_32 y = 0; y < height; y++)
        r->rows[y] = r->pixels + (size_t)y * row_bytes;
    png_read_image(r->png, r->rows);
    png_read_end(r->png, NULL);

    size_t count = (size_t)width * height * (size_t)channels;
    const unsigned char *p = r->pixels;
    if (bytes == 2)
        for (size_t i = 0; i < count; i++, p += 2)
            out->data[i] = (float)((p[0] << 8) | p[1]) / 65535.0f; /* PNG is big-endian */
    else
        for (size_t i = 0; i < count; i++)
            out->data[i] = (float)p[i] / 255.0f;
    out->srgb_encoded = 1;
    return PBDR_OK;
}

/* Takes ownership of fp. */
static pbdr_status png_read_file(pbdr_context *ctx, const char *path, FILE *fp, image *out)
{
    png_reader r = {.path = path, .fp = fp};
    pbdr_status st = PBDR_ERROR_OUT_OF_MEMORY;
    r.png = png_create_read_struct(PNG_LIBPNG_VER_STRING, &r, png_reader_error,
                                   png_reader_warning);
    if (r.png)
        r.info = png_create_info_struct(r.png);
    if (r.info)
        st = png_decode(ctx, &r, out);
    else
        pbdr_fail(ctx, st, "%s: out of memory", path);
    png_destroy_read_struct(&r.png, r.info ? &r.info : NULL, NULL);
    free(r.rows);
    free(r.pixels);
    fclose(fp);
    if (st != PBDR_OK)
        image_free(out);
    return st;
}

/* --------------------------------------------------------------- PNG write */

static pbdr_status png_write_file(pbdr_context *ctx, const char *path, const image *img)
{
    static const png_uint_32 formats[4] = {PNG_FORMAT_GRAY, PNG_FORMAT_GA, PNG_FORMAT_RGB,
                                           PNG_FORMAT_RGBA};
    size_t nc = (size_t)img->channels;
    size_t count = (size_t)img->width * (size_t)img->height * nc;
    int color = image_color_channels(img->channels);
    unsigned char *bytes = malloc(count);
    if (!bytes)
        return pbdr_fail(ctx, PBDR_ERROR_OUT_OF_MEMORY, "%s: out of memory", path);
    for (size_t i = 0; i < count; i++) {
        float v = img->data[i];
        if (!img->srgb_encoded && (int)(i % nc) < color)
            v = linear_to_srgb(v);
        if (!(v > 0.0f)) /* also maps NaN to black */
            v = 0.0f;
        if (v > 1.0f)
            v = 1.0f;
        bytes[i] = (unsigned char)lrintf(v * 255.0f);
    }

    atomic_file af;
    pbdr_status st = atomic_file_open(ctx, path, &af);
    if (st != PBDR_OK) {
        free(bytes);
        return st;
    }
    png_image pi;
    memset(&pi, 0, sizeof pi);
    pi.version = PNG_IMAGE_VERSION;
    pi.width = (png_uint_32)img->width;
    pi.height = (png_uint_32)img->height;
    pi.format = formats[img->channels - 1];
    int ok = png_image_write_to_stdio(&pi, af.fp, 0, bytes, 0, NULL);
    if (!ok) {
        free(bytes);
        st = pbdr_fail(ctx, PBDR_ERROR_IO, "%s: cannot write PNG: %s", path, pi.message);
        png_image_free(&pi);
        atomic_file_abort(&af);
        return st;
    }
    /* The file must decode to exactly these 8-bit values, as image_read
     * returns them (v / 255). */
    image want = {.width = img->width, .height = img->height, .channels = img->channels, .srgb_encoded = 1};
    want.data = malloc(count * sizeof(float));
    if (!want.data) {
        free(bytes);
        atomic_file_abort(&af);
        return pbdr_fail(ctx, PBDR_ERROR_OUT_OF_MEMORY, "%s: out of memory", path);
    }
    for (size_t i = 0; i < count; i++)
        want.data[i] = (float)bytes[i] / 255.0f;
    free(bytes);
    st = atomic_file_commit_verified(ctx, &af, image_verify_written, &want);
    free(want.data);
    return st;
}

/* ------------------------------------------------------------- entry points */

pbdr_status image_check_finite(pbdr_context *ctx, const char *path, const image *img)
{
    size_t n = (size_t)img->width * (size_t)img->height * (size_t)img->channels;
    for (size_t i = 0; i < n; i++)
        if (!isfinite(img->data[i])) {
            size_t px = i / (size_t)img->channels;
            return pbdr_fail(ctx, PBDR_ERROR_NUMERIC, "%s: pixel (%zu, %zu) channel %zu is %g; images used as scene "
                             "data must be finite", path, px % (size_t)img->width, px / (size_t)img->width,
                             i % (size_t)img->channels, (double)img->data[i]);
        }
    return PBDR_OK;
}

/* ------------------------------------------------ other formats (module) */

/* The OpenImageIO module (core/image_oiio.h), loaded once per process the
 * first time a JPEG, BMP, TGA, HDR or PNM file is read (core/module.h says
 * from where; $PBDR_OIIO_MODULE names another file). */
typedef struct oiio_module {
    image_oiio_read_fn read;
    char why_not[1024];
} oiio_module;

static oiio_module oiio_loaded;
static pthread_once_t oiio_once = PTHREAD_ONCE_INIT;

static void oiio_load(void)
{
    static const module_spec spec = {.env = "PBDR_OIIO_MODULE", .file = IMAGE_OIIO_MODULE,
                                      .build_path = "core/" IMAGE_OIIO_MODULE, .entry = IMAGE_OIIO_ENTRY};
    void *fn = module_open(&spec, oiio_loaded.why_not, sizeof oiio_loaded.why_not);
    if (fn)
        memcpy(&oiio_loaded.read, &fn, sizeof fn); /* object to function pointer, as dlsym needs */
}

/* No image coding packs more than about 100 pixels into a byte (run-length
 * coded TGA and HDR, JPEG of a flat image), so a header announcing more
 * than 1024 per byte of file is corrupt, and refused before allocating. */
#define OIIO_MAX_PIXELS_PER_BYTE 1024.0

static pbdr_status image_read_oiio(pbdr_context *ctx, const char *path, const char *display_path,
                                   const char *format, image *out)
{
    pthread_once(&oiio_once, oiio_load);
    if (!oiio_loaded.read)
        return pbdr_fail(ctx, PBDR_ERROR_UNSUPPORTED, "%s: reading %s files needs pbdr's OpenImageIO module, "
                         "which did not load: %s", display_path, format, oiio_loaded.why_not);
    image_oiio_request rq = {.abi = IMAGE_OIIO_ABI, .path = path, .format = format, .max_side = IMAGE_MAX_SIDE,
                             .max_pixels = IMAGE_MAX_PIXELS, .max_pixels_per_byte = OIIO_MAX_PIXELS_PER_BYTE};
    image_oiio_result r;
    oiio_loaded.read(&rq, &r);
    if (r.status != PBDR_OK)
        return pbdr_fail(ctx, r.status, "%s: %s", display_path, r.message);
    out->width = r.width;
    out->height = r.height;
    out->channels = r.channels;
    out->data = r.data;
    out->srgb_encoded = r.integer_samples;
    return PBDR_OK;
}

/* Formats read through OpenImageIO (core/image_oiio.h), told apart by
 * content as Mitsuba's Bitmap does: JPEG (FF D8), BMP ("BM"), Radiance
 * RGBE ("#?"), PFM ("PF"/"Pf"), binary PPM/PGM ("P6"/"P5") and TGA (the
 * TGA 2.0 footer "TRUEVISION-XFILE.", or, as TGA 1.0 has no signature,
 * the extension .tga). */
static const char *oiio_format_of(int fd, const unsigned char *magic, ssize_t got, const char *path)
{
    if (got >= 3 && magic[0] == 0xff && magic[1] == 0xd8 && magic[2] == 0xff)
        return "jpeg";
    if (got >= 2 && magic[0] == 'B' && magic[1] == 'M')
        return "bmp";
    if (got >= 2 && magic[0] == '#' && magic[1] == '?')
        return "hdr";
    if (got >= 3 && magic[0] == 'P' && (magic[1] == 'F' || magic[1] == 'f' || magic[1] == '5' || magic[1] == '6') &&
        (magic[2] == '\n' || magic[2] == '\r' || magic[2] == ' ' || magic[2] == '\t'))
        return "pnm";
    struct stat st;
    char footer[18];
    if (fstat(fd, &st) == 0 && st.st_size >= 44 &&
        pread(fd, footer, sizeof footer, st.st_size - (off_t)sizeof footer) == (ssize_t)sizeof footer &&
        memcmp(footer, "TRUEVISION-XFILE.", 18) == 0)
        return "targa";
    char ext[8];
    if (strcmp(path_extension(path, ext, sizeof ext), "tga") == 0)
        return "targa";
    return NULL;
}

/* Reads the file at path; messages name display_path (the final name of a
 * file being checked before it is renamed into place). */
static pbdr_status image_read_as(pbdr_context *ctx, const char *path, const char *display_path, image *out)
{
    memset(out, 0, sizeof *out);
    int fd = open(path, O_RDONLY | O_CLOEXEC);
    if (fd < 0)
        return pbdr_fail(ctx, PBDR_ERROR_IO, "%s: cannot open file: %s", display_path, strerror(errno));
    struct stat st;
    if (fstat(fd, &st) != 0 || !S_ISREG(st.st_mode)) {
        close(fd);
        return pbdr_fail(ctx, PBDR_ERROR_IO, "%s: not a regular file", display_path);
    }
    unsigned char magic[8] = {0};
    ssize_t got = read(fd, magic, sizeof magic);
    if (got < 0) {
        int e = errno;
        close(fd);
        return pbdr_fail(ctx, PBDR_ERROR_IO, "%s: read error: %s", display_path, strerror(e));
    }
    static const unsigned char exr_magic[4] = {0x76, 0x2f, 0x31, 0x01};
    static const unsigned char png_magic[8] = {0x89, 'P', 'N', 'G', '\r', '\n', 0x1a, '\n'};
    if (got >= 4 && memcmp(magic, exr_magic, 4) == 0)
        return exr_read_file(ctx, display_path, fd, out);
    if (got == 8 && memcmp(magic, png_magic, 8) == 0) {
        FILE *fp = fdopen(fd, "rb");
        if (!fp) {
            int e = errno;
            close(fd);
            return pbdr_fail(ctx, PBDR_ERROR_IO, "%s: cannot open file: %s", display_path, strerror(e));
        }
        return png_read_file(ctx, display_path, fp, out);
    }
    const char *format = oiio_format_of(fd, magic, got, display_path);
    close(fd);
    if (format)
        return image_read_oiio(ctx, path, display_path, format, out);
    return pbdr_fail(ctx, PBDR_ERROR_PARSE, "%s: not an image file pbdr reads (EXR, PNG, JPEG, BMP, TGA, "
                     "Radiance HDR, PFM, PPM)", display_path);
}

pbdr_status image_read(pbdr_context *ctx, const char *path, image *out)
{
    return image_read_as(ctx, path, path, out);
}

pbdr_status image_write(pbdr_context *ctx, const char *path, const image *img)
{
    if (!img || !img->data || img->width < 1 || img->height < 1 || img->channels < 1 ||
        img->channels > 4)
        return pbdr_fail(ctx, PBDR_ERROR_INVALID_ARGUMENT, "%s: image to write is invalid", path);
    char ext[8];
    path_extension(path, ext, sizeof ext);
    if (strcmp(ext, "exr") == 0)
        return exr_write_file(ctx, path, img);
    if (strcmp(ext, "png") == 0)
        return png_write_file(ctx, path, img);
    return pbdr_fail(ctx, PBDR_ERROR_INVALID_ARGUMENT,
                     "%s: unknown image extension (use .exr or .png)", path);
}

/* --------------------------------------------------------------- public API */

pbdr_status pbdr_image_create(pbdr_context *ctx, int width, int height, int channels,
                              pbdr_image **out)
{
    if (!out)
        return pbdr_fail(ctx, PBDR_ERROR_INVALID_ARGUMENT, "pbdr_image_create: out is NULL");
    *out = NULL;
    pbdr_image *im = calloc(1, sizeof *im);
    if (!im)
        return pbdr_fail(ctx, PBDR_ERROR_OUT_OF_MEMORY, "pbdr_image_create: out of memory");
    pbdr_status st = image_alloc(ctx, &im->img, width, height, channels);
    if (st != PBDR_OK) {
        free(im);
        return st;
    }
    im->ctx = ctx;
    *out = im;
    return PBDR_OK;
}

pbdr_status pbdr_image_read(pbdr_context *ctx, const char *path, pbdr_image **out)
{
    if (!out || !path)
        return pbdr_fail(ctx, PBDR_ERROR_INVALID_ARGUMENT, "pbdr_image_read: %s is NULL",
                         out ? "path" : "out");
    *out = NULL;
    pbdr_image *im = calloc(1, sizeof *im);
    if (!im)
        return pbdr_fail(ctx, PBDR_ERROR_OUT_OF_MEMORY, "%s: out of memory", path);
    pbdr_status st = image_read(ctx, path, &im->img);
    if (st != PBDR_OK) {
        free(im);
        return st;
    }
    image *img = &im->img;
    if (img->srgb_encoded) {
        size_t nc = (size_t)img->channels, pixels = (size_t)img->width * (size_t)img->height;
        int color = image_color_channels(img->channels);
        for (size_t i = 0; i < pixels; i++)
            for (int c = 0; c < color; c++)
                img->data[i * nc + (size_t)c] = srgb_to_linear(img->data[i * nc + (size_t)c]);
        img->srgb_encoded = 0;
    }
    im->ctx = ctx;
    *out = im;
    return PBDR_OK;
}

pbdr_status pbdr_image_write(pbdr_context *ctx, const pbdr_image *im, const char *path)
{
    if (!im || !path)
        return pbdr_fail(ctx, PBDR_ERROR_INVALID_ARGUMENT, "pbdr_image_write: %s is NULL",
                         im ? "path" : "image");
    return image_write(ctx, path, &im->img);
}

int pbdr_image_width(const pbdr_image *im)
{
    return im ? im->img.width : 0;
}

int pbdr_image_height(const pbdr_image *im)
{
    return im ? im->img.height : 0;
}

int pbdr_image_channels(const pbdr_image *im)
{
    return im ? im->img.channels : 0;
}

float *pbdr_image_data(pbdr_image *im)
{
    return im ? im->img.data : NULL;
}

void pbdr_image_release(pbdr_image *im)
{
    if (!im)
        return;
    image_free(&im->img);
    free(im);
}

void image_wrap_into(pbdr_image *dst, image *img)
{
    image_free(&dst->img);
    dst->img = *img;
    memset(img, 0, sizeof *img);
}

const image *image_of(const pbdr_image *img)
{
    return &img->img;
}

#include "image.h"

#include <errno.h>
#include <fcntl.h>
#include <limits.h>
#include <math.h>
#include <setjmp.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <unistd.h>

#include <openexr.h>
#include <png.h>

#include "fileio.h"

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

/* Our own pread-based stream rather than the library's file I/O: the default
 * stream keeps its descriptor in the user data slot, and we need that slot to
 * collect error messages. */
typedef struct exr_stream {
    int fd;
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
    uint64_t done = 0;
    while (done < size) {
        ssize_t n = pwrite(s->fd, (const char *)buffer + done, size - done, (off_t)(offset + done));
        if (n < 0 && errno == EINTR)
            continue;
        if (n <= 0) {
            error_cb(f, EXR_ERR_WRITE_IO, "write error: %s", n < 0 ? strerror(errno) : "no space");
            return -1;
        }
        done += (uint64_t)n;
    }
    return (int64_t)done;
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

/* Where the chunk being decoded lands; reached by exr_unpack_chunk through
 * decoding_user_data. */
typedef struct exr_chunk_target {
    const exr_layout *layout;
    image *img;
    float *dst;   /* image pixel at the chunk's top-left corner */
    int unpacked; /* set by the unpacker: the library skips it for empty blocks */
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
            dec->decoding_user_data = target;
        }
    }
    if (rv != EXR_ERR_SUCCESS)
        return exr_fail(ctx, path, s, rv);
    for (int c = 0; c < dec->channel_count; c++)
        if (dec->channels[c].x_samples == 1 && dec->channels[c].y_samples == 1 &&
            (dec->channels[c].width != cinfo->width || dec->channels[c].height != cinfo->height))
            return pbdr_fail(ctx, PBDR_ERROR_PARSE, "%s: channel %s has a %dx%d block in a %dx%d "
                             "chunk", path, dec->channels[c].channel_name, dec->channels[c].width,
                             dec->channels[c].height, cinfo->width, cinfo->height);
    target->dst = img->data + ((size_t)y0 * (size_t)img->width + (size_t)x0) *
                                  (size_t)img->channels;
    target->unpacked = 0;
    rv = exr_decoding_run(f, 0, dec);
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
    exr_result_t rv = exr_get_storage(f, 0, &storage);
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
    exr_chunk_target target = {.layout = &layout, .img = out};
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

/* --------------------------------------------------------------- EXR write */

static const char *const exr_channel_names[4][4] = {
    {"Y"}, {"Y", "A"}, {"R", "G", "B"}, {"R", "G", "B", "A"},
};

/* Encodes every scanline chunk; the pipeline hands its channels back in the
 * file's (alphabetical) order, so each is matched to its source by name. */
static exr_result_t exr_write_chunks(exr_context_t f, const image *img)
{
    int32_t lines = 0;
    exr_result_t rv = exr_get_scanlines_per_chunk(f, 0, &lines);
    if (rv != EXR_ERR_SUCCESS)
        return rv;
    const char *const *names = exr_channel_names[img->channels - 1];
    size_t nc = (size_t)img->channels;
    exr_encode_pipeline_t enc = EXR_ENCODE_PIPELINE_INITIALIZER;
    int enc_ready = 0;
    for (int y = 0; y < img->height && rv == EXR_ERR_SUCCESS; y += lines) {
        exr_chunk_info_t cinfo;
        rv = exr_write_scanline_chunk_info(f, 0, y, &cinfo);
        if (rv != EXR_ERR_SUCCESS)
            break;
        rv = enc_ready ? exr_encoding_update(f, 0, &cinfo, &enc)
                       : exr_encoding_initialize(f, 0, &cinfo, &enc);
        if (rv != EXR_ERR_SUCCESS)
            break;
        enc_ready = 1;
        for (int c = 0; c < enc.channel_count; c++) {
            exr_coding_channel_info_t *ch = &enc.channels[c];
            size_t k = 0;
            while (k < nc && strcmp(ch->channel_name, names[k]) != 0)
                k++;
            if (k == nc) {
                rv = EXR_ERR_INVALID_ARGUMENT;
                break;
            }
            const float *src = img->data + (size_t)cinfo.start_y * (size_t)img->width * nc + k;
            ch->encode_from_ptr = (const uint8_t *)src;
            ch->user_pixel_stride = (int32_t)(nc * sizeof(float));
            ch->user_line_stride = (int32_t)((size_t)img->width * nc * sizeof(float));
            ch->user_data_type = EXR_PIXEL_FLOAT;
            ch->user_bytes_per_element = (int16_t)sizeof(float);
        }
        if (rv == EXR_ERR_SUCCESS)
            rv = exr_encoding_choose_default_routines(f, 0, &enc);
        if (rv == EXR_ERR_SUCCESS)
            rv = exr_encoding_run(f, 0, &enc);
    }
    if (enc_ready) {
        exr_result_t drv = exr_encoding_destroy(f, &enc);
        if (rv == EXR_ERR_SUCCESS)
            rv = drv;
    }
    return rv;
}

static pbdr_status exr_write_file(pbdr_context *ctx, const char *path, const image *img)
{
    atomic_file af;
    pbdr_status st = atomic_file_open(ctx, path, &af);
    if (st != PBDR_OK)
        return st;
    /* The library writes with pwrite through the temp file's descriptor;
     * nothing goes through af.fp's buffer, so commit's fflush has no
     * stale data to interleave. */
    exr_stream s = {.fd = fileno(af.fp)};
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
    if (rv != EXR_ERR_SUCCESS) {
        atomic_file_abort(&af);
        return pbdr_fail(ctx, rv == EXR_ERR_OUT_OF_MEMORY ? PBDR_ERROR_OUT_OF_MEMORY
                                                          : PBDR_ERROR_IO,
                         "%s: cannot write EXR: %s", path, exr_get_default_error_message(rv));
    }
    return atomic_file_commit(ctx, &af);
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
    free(bytes);
    if (!ok) {
        st = pbdr_fail(ctx, PBDR_ERROR_IO, "%s: cannot write PNG: %s", path, pi.message);
        png_image_free(&pi);
        atomic_file_abort(&af);
        return st;
    }
    return atomic_file_commit(ctx, &af);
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

pbdr_status image_read(pbdr_context *ctx, const char *path, image *out)
{
    memset(out, 0, sizeof *out);
    int fd = open(path, O_RDONLY | O_CLOEXEC);
    if (fd < 0)
        return pbdr_fail(ctx, PBDR_ERROR_IO, "%s: cannot open file: %s", path, strerror(errno));
    struct stat st;
    if (fstat(fd, &st) != 0 || !S_ISREG(st.st_mode)) {
        close(fd);
        return pbdr_fail(ctx, PBDR_ERROR_IO, "%s: not a regular file", path);
    }
    unsigned char magic[8] = {0};
    ssize_t got = read(fd, magic, sizeof magic);
    if (got < 0) {
        int e = errno;
        close(fd);
        return pbdr_fail(ctx, PBDR_ERROR_IO, "%s: read error: %s", path, strerror(e));
    }
    static const unsigned char exr_magic[4] = {0x76, 0x2f, 0x31, 0x01};
    static const unsigned char png_magic[8] = {0x89, 'P', 'N', 'G', '\r', '\n', 0x1a, '\n'};
    if (got >= 4 && memcmp(magic, exr_magic, 4) == 0)
        return exr_read_file(ctx, path, fd, out);
    if (got == 8 && memcmp(magic, png_magic, 8) == 0) {
        FILE *fp = fdopen(fd, "rb");
        if (!fp) {
            int e = errno;
            close(fd);
            return pbdr_fail(ctx, PBDR_ERROR_IO, "%s: cannot open file: %s", path, strerror(e));
        }
        return png_read_file(ctx, path, fp, out);
    }
    close(fd);
    return pbdr_fail(ctx, PBDR_ERROR_PARSE, "%s: not an EXR or PNG file", path);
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

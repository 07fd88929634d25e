/* Mitsuba .vol grid files (media/grid_io.h). Layout, all little-endian:
 *   bytes 0-2   'V' 'O' 'L'
 *   byte  3     version (3)
 *   int32       encoding (1 = float32; Mitsuba's others are not supported)
 *   int32 x3    xres, yres, zres
 *   int32       channels
 *   float32 x6  bounding box xmin, ymin, zmin, xmax, ymax, zmax
 *   float32     xres * yres * zres * channels values, x fastest, channels interleaved */
#include "grid_io.h"

#include <errno.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>

#include "core/fileio.h"

#define VOL_HEADER_BYTES 48
#define VOL_VERSION 3
#define VOL_ENCODING_FLOAT32 1

static uint32_t read_u32le(const unsigned char *b)
{
    return (uint32_t)b[0] | (uint32_t)b[1] << 8 | (uint32_t)b[2] << 16 | (uint32_t)b[3] << 24;
}

static int32_t read_i32le(const unsigned char *b)
{
    uint32_t u = read_u32le(b);
    int32_t v;
    memcpy(&v, &u, sizeof v);
    return v;
}

static float read_f32le(const unsigned char *b)
{
    uint32_t u = read_u32le(b);
    float v;
    memcpy(&v, &u, sizeof v);
    return v;
}

static void put_u32le(unsigned char *b, uint32_t u)
{
    b[0] = (unsigned char)u;
    b[1] = (unsigned char)(u >> 8);
    b[2] = (unsigned char)(u >> 16);
    b[3] = (unsigned char)(u >> 24);
}

static void put_f32le(unsigned char *b, float v)
{
    uint32_t u;
    memcpy(&u, &v, sizeof u);
    put_u32le(b, u);
}

/* Floats as they lie in the file, converted in place to host order. */
static void floats_from_le(float *v, size_t n)
{
#if defined(__BYTE_ORDER__) && __BYTE_ORDER__ == __ORDER_BIG_ENDIAN__
    for (size_t i = 0; i < n; i++)
        v[i] = read_f32le((const unsigned char *)&v[i]);
#else
    (void)v;
    (void)n;
#endif
}

/* Index space to the unit cube with voxel centres at (i + 0.5) / res. */
static mat4 vol_index_to_world(const int res[3])
{
    mat4 m = mat4_identity();
    for (int a = 0; a < 3; a++) {
        m.m[5 * a] = 1.0 / res[a];
        m.m[4 * a + 3] = 0.5 / res[a];
    }
    return m;
}

pbdr_status grid_load_vol(pbdr_context *ctx, const char *path, grid *g, vec3 *bbox_min, vec3 *bbox_max)
{
    memset(g, 0, sizeof *g);
    FILE *fp = fopen(path, "rb");
    if (!fp)
        return pbdr_fail(ctx, PBDR_ERROR_IO, "%s: cannot open: %s", path, strerror(errno));
    struct stat st;
    if (fstat(fileno(fp), &st) != 0 || !S_ISREG(st.st_mode)) {
        fclose(fp);
        return pbdr_fail(ctx, PBDR_ERROR_IO, "%s: not a regular file", path);
    }
    size_t file_size = (size_t)st.st_size;
    unsigned char h[VOL_HEADER_BYTES];
    if (file_size < VOL_HEADER_BYTES || fread(h, 1, sizeof h, fp) != sizeof h) {
        fclose(fp);
        return pbdr_fail(ctx, PBDR_ERROR_PARSE, "%s: truncated .vol file (%zu bytes, the header alone is %d)",
                         path, file_size, VOL_HEADER_BYTES);
    }
    pbdr_status status = PBDR_ERROR_PARSE;
    if (memcmp(h, "VOL", 3) != 0) {
        pbdr_fail(ctx, status, "%s: not a .vol file (bad magic, expected \"VOL\")", path);
        goto fail;
    }
    if (h[3] != VOL_VERSION) {
        status = PBDR_ERROR_UNSUPPORTED;
        pbdr_fail(ctx, status, "%s: unsupported .vol version %d (only %d)", path, h[3], VOL_VERSION);
        goto fail;
    }
    int32_t encoding = read_i32le(h + 4);
    if (encoding != VOL_ENCODING_FLOAT32) {
        status = PBDR_ERROR_UNSUPPORTED;
        pbdr_fail(ctx, status, "%s: unsupported encoding %d (only 1 = float32)", path, (int)encoding);
        goto fail;
    }
    int res[3];
    for (int a = 0; a < 3; a++)
        res[a] = read_i32le(h + 8 + 4 * a);
    int channels = read_i32le(h + 20);
    if (res[0] <= 0 || res[1] <= 0 || res[2] <= 0) {
        pbdr_fail(ctx, status, "%s: resolution %d x %d x %d is not positive", path, res[0], res[1], res[2]);
        goto fail;
    }
    if (channels != 1 && channels != 3) {
        status = PBDR_ERROR_UNSUPPORTED;
        pbdr_fail(ctx, status, "%s: %d channels (1 or 3 supported)", path, channels);
        goto fail;
    }
    /* The announced voxel count against the bytes present, by division so
     * no product can overflow: x*y*z <= A iff z <= (A / x) / y. */
    size_t fit = (file_size - VOL_HEADER_BYTES) / (sizeof(float) * (size_t)channels);
    if ((size_t)res[0] > fit || (size_t)res[1] > fit / (size_t)res[0] ||
        (size_t)res[2] > fit / (size_t)res[0] / (size_t)res[1]) {
        pbdr_fail(ctx, status, "%s: truncated .vol file: header announces %d x %d x %d x %d values, file holds %zu",
                  path, res[0], res[1], res[2], channels, fit);
        goto fail;
    }
    size_t count = (size_t)res[0] * (size_t)res[1] * (size_t)res[2] * (size_t)channels;
    if (res[0] > GRID_MAX_SIDE || res[1] > GRID_MAX_SIDE || res[2] > GRID_MAX_SIDE ||
        count / (size_t)channels > GRID_MAX_VOXELS) {
        status = PBDR_ERROR_LIMIT;
        pbdr_fail(ctx, status, "%s: resolution %d x %d x %d exceeds the grid limits (%d per axis, %zu voxels)", path,
                  res[0], res[1], res[2], GRID_MAX_SIDE, (size_t)GRID_MAX_VOXELS);
        goto fail;
    }
    float *data = malloc(count * sizeof(float));
    if (!data) {
        status = PBDR_ERROR_OUT_OF_MEMORY;
        pbdr_fail(ctx, status, "%s: out of memory for %zu values", path, count);
        goto fail;
    }
    if (fread(data, sizeof(float), count, fp) != count) {
        free(data);
        status = PBDR_ERROR_IO;
        pbdr_fail(ctx, status, "%s: read error", path);
        goto fail;
    }
    fclose(fp);
    fp = NULL;
    floats_from_le(data, count);

    /* grid_create_dense checks every value for finiteness (NUMERIC). */
    const float zero[3] = {0.f, 0.f, 0.f};
    status = grid_create_dense(ctx, g, res, channels, data, zero, GRID_OUTSIDE_CLAMP);
    free(data);
    if (status == PBDR_OK) {
        mat4 m = vol_index_to_world(res);
        status = grid_set_transform(ctx, g, &m);
        if (status != PBDR_OK)
            grid_free(g);
    }
    if (status != PBDR_OK) {
        pbdr_error_prefix(ctx, "%s", path);
        return status;
    }
    if (bbox_min)
        *bbox_min = v3(read_f32le(h + 24), read_f32le(h + 28), read_f32le(h + 32));
    if (bbox_max)
        *bbox_max = v3(read_f32le(h + 36), read_f32le(h + 40), read_f32le(h + 44));
    return PBDR_OK;

fail:
    if (fp)
        fclose(fp);
    return status;
}

pbdr_status grid_save_vol(pbdr_context *ctx, const char *path, const grid *g, vec3 bbox_min, vec3 bbox_max)
{
    const int ch = g->channels;
    unsigned char h[VOL_HEADER_BYTES];
    memcpy(h, "VOL", 3);
    h[3] = VOL_VERSION;
    put_u32le(h + 4, VOL_ENCODING_FLOAT32);
    for (int a = 0; a < 3; a++)
        put_u32le(h + 8 + 4 * a, (uint32_t)g->res[a]);
    put_u32le(h + 20, (uint32_t)ch);
    const float box[6] = {bbox_min.x, bbox_min.y, bbox_min.z, bbox_max.x, bbox_max.y, bbox_max.z};
    for (int e = 0; e < 6; e++)
        put_f32le(h + 24 + 4 * e, box[e]);

    size_t row_bytes = (size_t)g->res[0] * ch * sizeof(float);
    unsigned char *row = malloc(row_bytes);
    if (!row)
        return pbdr_fail(ctx, PBDR_ERROR_OUT_OF_MEMORY, "%s: out of memory", path);
    atomic_file af;
    pbdr_status st = atomic_file_open(ctx, path, &af);
    if (st != PBDR_OK) {
        free(row);
        return st;
    }
    int ok = fwrite(h, 1, sizeof h, af.fp) == sizeof h;
    for (int k = 0; k < g->res[2] && ok; k++)
        for (int j = 0; j < g->res[1] && ok; j++) {
            for (int i = 0; i < g->res[0]; i++) {
                float v[3];
                grid_voxel(g, g->origin[0] + i, g->origin[1] + j, g->origin[2] + k, v);
                for (int c = 0; c < ch; c++)
                    put_f32le(row + ((size_t)i * ch + c) * sizeof(float), v[c]);
            }
            ok = fwrite(row, 1, row_bytes, af.fp) == row_bytes;
        }
    free(row);
    if (!ok) {
        int e = errno;
        atomic_file_abort(&af);
        return pbdr_fail(ctx, PBDR_ERROR_IO, "%s: cannot write file: %s", path, strerror(e));
    }
    return atomic_file_commit(ctx, &af);
}

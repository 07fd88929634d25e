/* Sparse brick grids, trilinear lookups and their weights, and the coarse
 * majorant grid with its 3D DDA (media/grid.h).
 *
 * Storage: the extent is cut into bricks of GRID_BRICK^3 voxels; a dense
 * int32 index over the bricks names each brick's slot in brick_data, or -1
 * for a brick whose voxels all equal the background (empty space costs four
 * bytes per brick). A dense grid (grid.dense) stores every brick, and its
 * data is the extent as one x-fastest array instead of brick after brick:
 * the brick index still says where each brick is (all stored), and the
 * helpers below (local_offset, brick_origin) hide which layout a grid uses.
 * Voxel coordinates below are relative to the grid origin ("local") unless a
 * name says otherwise. */
#include "grid.h"

#include <float.h>
#include <math.h>
#include <stdlib.h>
#include <string.h>

#define BRICK_SHIFT 3
#define BRICK_MASK (GRID_BRICK - 1)
_Static_assert(GRID_BRICK == 1 << BRICK_SHIFT, "GRID_BRICK must be 1 << BRICK_SHIFT");

/* Index coordinates are clamped to +-INDEX_LIMIT before conversion to int,
 * so far-away (or infinite) points cannot overflow; origins are bounded so
 * that (index - origin) still fits an int. Beyond 2^24 a float has no
 * fractional part anyway. */
#define INDEX_LIMIT 536870912.f /* 2^29 */
#define ORIGIN_LIMIT (1 << 28)

/* Majorant cells start MAJORANT_PAD voxels before the grid extent; see
 * majorant_grid_build for why. */
#define MAJORANT_PAD 2

/* ------------------------------------------------------------ storage */

/* Allocated bricks for a count of n: n rounded up to its top four bits, so
 * growth by grid_set_voxel is geometric (amortised O(1) per brick) while a
 * grid built densely wastes at most 1/8. grid_reserve_bricks can allocate
 * more up front (brick_alloc). */
static size_t brick_capacity(size_t n)
{
    if (n <= 16)
        return n;
    int top = 0;
    while ((n >> top) > 1)
        top++;
    size_t quantum = (size_t)1 << (top - 3);
    return (n + quantum - 1) / quantum * quantum;
}

static size_t brick_floats(const grid *g) { return (size_t)GRID_BRICK_VOXELS * (size_t)g->channels; }

static size_t brick_index_count(const grid *g)
{
    return (size_t)g->bricks[0] * (size_t)g->bricks[1] * (size_t)g->bricks[2];
}

static size_t extent_voxels(const grid *g) { return (size_t)g->res[0] * (size_t)g->res[1] * (size_t)g->res[2]; }

size_t grid_stored_floats(const grid *g)
{
    return (g->dense ? extent_voxels(g) : g->brick_count * (size_t)GRID_BRICK_VOXELS) * (size_t)g->channels;
}

/* Offset (in floats) of a stored local voxel in [0, res), or -1 if its brick is empty. */
static inline __attribute__((always_inline)) int64_t local_offset(const grid *g, int x, int y, int z)
{
    if (g->dense)
        return (((int64_t)z * g->res[1] + y) * g->res[0] + x) * g->channels;
    int32_t b = g->brick_index[(x >> BRICK_SHIFT) +
                               g->bricks[0] * ((y >> BRICK_SHIFT) + g->bricks[1] * (z >> BRICK_SHIFT))];
    if (b < 0)
        return -1;
    int in_brick = (x & BRICK_MASK) + ((y & BRICK_MASK) << BRICK_SHIFT) + ((z & BRICK_MASK) << (2 * BRICK_SHIFT));
    return ((int64_t)b * GRID_BRICK_VOXELS + in_brick) * g->channels;
}

/* The first voxel of stored brick `b` at brick coordinates (bx, by, bz), and
 * the float strides between its rows (y) and slices (z); x steps by the
 * channel count in both layouts. */
static float *brick_origin(const grid *g, int32_t b, int bx, int by, int bz, size_t *sy, size_t *sz)
{
    const size_t ch = (size_t)g->channels;
    if (!g->dense) {
        *sy = GRID_BRICK * ch;
        *sz = GRID_BRICK * GRID_BRICK * ch;
        return g->brick_data + (size_t)b * GRID_BRICK_VOXELS * ch;
    }
    *sy = (size_t)g->res[0] * ch;
    *sz = (size_t)g->res[1] * *sy;
    return g->brick_data + ((size_t)bx * GRID_BRICK) * ch + ((size_t)by * GRID_BRICK) * *sy +
           ((size_t)bz * GRID_BRICK) * *sz;
}


static float max_channel(const float *v, int channels)
{
    float m = v[0];
    for (int c = 1; c < channels; c++)
        m = maxf(m, v[c]);
    return m;
}

static void widen_range(grid *g, const float *v)
{
    for (int c = 0; c < g->channels; c++) {
        g->min_value = v[c] < g->min_value ? v[c] : g->min_value;
        g->max_value = maxf(g->max_value, v[c]);
    }
}

static pbdr_status check_shape(pbdr_context *ctx, const int origin[3], const int res[3], int channels,
                               const float background[3], grid_outside outside)
{
    if (channels != 1 && channels != 3)
        return pbdr_fail(ctx, PBDR_ERROR_INVALID_ARGUMENT, "grid: %d channels (1 or 3 supported)", channels);
    for (int a = 0; a < 3; a++) {
        if (res[a] < 1)
            return pbdr_fail(ctx, PBDR_ERROR_INVALID_ARGUMENT, "grid: resolution %d x %d x %d is not positive",
                             res[0], res[1], res[2]);
        if (res[a] > GRID_MAX_SIDE)
            return pbdr_fail(ctx, PBDR_ERROR_LIMIT, "grid: resolution %d x %d x %d exceeds %d per axis", res[0],
                             res[1], res[2], GRID_MAX_SIDE);
        if (origin && (origin[a] < -ORIGIN_LIMIT || origin[a] > ORIGIN_LIMIT))
            return pbdr_fail(ctx, PBDR_ERROR_LIMIT, "grid: origin %d %d %d exceeds +-%d", origin[0], origin[1],
                             origin[2], ORIGIN_LIMIT);
    }
    size_t voxels = (size_t)res[0] * (size_t)res[1] * (size_t)res[2];
    if (voxels > GRID_MAX_VOXELS)
        return pbdr_fail(ctx, PBDR_ERROR_LIMIT, "grid: %d x %d x %d = %zu voxels exceeds the limit of %zu", res[0],
                         res[1], res[2], voxels, (size_t)GRID_MAX_VOXELS);
    if (outside < GRID_OUTSIDE_CLAMP || outside > GRID_OUTSIDE_BACKGROUND)
        return pbdr_fail(ctx, PBDR_ERROR_INVALID_ARGUMENT, "grid: unknown outside mode %d", (int)outside);
    if (background)
        for (int c = 0; c < channels; c++)
            if (!isfinite(background[c]))
                return pbdr_fail(ctx, PBDR_ERROR_NUMERIC, "grid: background channel %d is not finite (%g)", c,
                                 (double)background[c]);
    return PBDR_OK;
}

/* Fills everything but the storage; every brick starts empty. */
static pbdr_status grid_init(pbdr_context *ctx, grid *g, const int origin[3], const int res[3], int channels,
                             const float background[3], grid_outside outside)
{
    memset(g, 0, sizeof *g);
    g->channels = channels;
    for (int a = 0; a < 3; a++) {
        g->origin[a] = origin ? origin[a] : 0;
        g->res[a] = res[a];
        g->bricks[a] = (res[a] + GRID_BRICK - 1) >> BRICK_SHIFT;
    }
    for (int c = 0; c < channels; c++)
        g->background[c] = background ? background[c] : 0.f;
    g->outside = outside;
    g->index_to_world = g->world_to_index = mat4_identity();
    g->version = 1;
    size_t n = brick_index_count(g);
    g->brick_index = malloc(n * sizeof *g->brick_index);
    if (!g->brick_index)
        return pbdr_fail(ctx, PBDR_ERROR_OUT_OF_MEMORY, "grid: out of memory for a %zu-brick index", n);
    for (size_t b = 0; b < n; b++)
        g->brick_index[b] = -1;
    g->min_value = g->max_value = g->background[0];
    widen_range(g, g->background);
    return PBDR_OK;
}

/* Switches an initialised grid without storage to dense storage, filled
 * from data (x fastest, channels interleaved) or with the background. */
static pbdr_status dense_storage(pbdr_context *ctx, grid *g, const float *data)
{
    size_t n = extent_voxels(g), ch = (size_t)g->channels;
    g->brick_data = malloc(n * ch * sizeof(float));
    if (!g->brick_data)
        return pbdr_fail(ctx, PBDR_ERROR_OUT_OF_MEMORY, "grid: out of memory for %d x %d x %d voxels", g->res[0],
                         g->res[1], g->res[2]);
    if (data)
        memcpy(g->brick_data, data, n * ch * sizeof(float));
    else
        for (size_t v = 0; v < n; v++)
            for (size_t c = 0; c < ch; c++)
                g->brick_data[v * ch + c] = g->background[c];
    size_t nb = brick_index_count(g);
    for (size_t b = 0; b < nb; b++)
        g->brick_index[b] = (int32_t)b;
    g->brick_count = g->brick_alloc = nb;
    g->dense = 1;
    return PBDR_OK;
}

pbdr_status grid_create_dense(pbdr_context *ctx, grid *g, const int res[3], int channels, const float *data,
                              const float background[3], grid_outside outside)
{
    memset(g, 0, sizeof *g);
    pbdr_status st = check_shape(ctx, NULL, res, channels, background, outside);
    if (st != PBDR_OK)
        return st;
    if (!data)
        return pbdr_fail(ctx, PBDR_ERROR_INVALID_ARGUMENT, "grid: no voxel data");
    if ((st = grid_init(ctx, g, NULL, res, channels, background, outside)) != PBDR_OK)
        return st;
    const int nx = res[0], ny = res[1], nz = res[2], ch = channels;
    const int bx = g->bricks[0], by = g->bricks[1];

    /* Pass 1, in the data's own order: finiteness of every value (before the
     * big allocation) and which bricks differ from the background. The
     * brick index holds 0/1 flags until the slots are numbered. */
    const float *row = data;
    for (int k = 0; k < nz; k++)
        for (int j = 0; j < ny; j++, row += (size_t)nx * ch) {
            int32_t *brick_row = g->brick_index + (size_t)bx * ((size_t)(j >> BRICK_SHIFT) + (size_t)by * (k >> BRICK_SHIFT));
            for (int i = 0; i < nx; i++)
                for (int c = 0; c < ch; c++) {
                    float v = row[(size_t)i * ch + c];
                    if (!isfinite(v)) {
                        grid_free(g);
                        return pbdr_fail(ctx, PBDR_ERROR_NUMERIC,
                                         "grid: value at voxel (%d, %d, %d) channel %d is not finite (%g)", i, j,
                                         k, c, (double)v);
                    }
                    if (v != g->background[c])
                        brick_row[i >> BRICK_SHIFT] = 0; /* 0 = non-empty (numbered below) */
                }
        }
    size_t nb = brick_index_count(g), count = 0;
    for (size_t b = 0; b < nb; b++)
        count += g->brick_index[b] == 0;
    if (count == nb) {
        /* No brick to leave out: the data is already the dense layout. */
        if ((st = dense_storage(ctx, g, data)) != PBDR_OK) {
            grid_free(g);
            return st;
        }
        g->min_value = INFINITY;
        g->max_value = -INFINITY;
        if (outside == GRID_OUTSIDE_BACKGROUND)
            widen_range(g, g->background);
        for (size_t v = 0; v < extent_voxels(g); v++)
            widen_range(g, data + v * (size_t)ch);
        return PBDR_OK;
    }
    count = 0;
    for (size_t b = 0; b < nb; b++)
        g->brick_index[b] = g->brick_index[b] == 0 ? (int32_t)count++ : -1;

    size_t cap = brick_capacity(count), bf = brick_floats(g);
    if (cap) {
        g->brick_data = malloc(cap * bf * sizeof(float));
        if (!g->brick_data) {
            grid_free(g);
            return pbdr_fail(ctx, PBDR_ERROR_OUT_OF_MEMORY, "grid: out of memory for %zu bricks", count);
        }
        /* Voxels of a brick that hang past the extent are never read (the
         * outside rule maps first); give them the background anyway. */
        for (size_t s = 0; s < count * GRID_BRICK_VOXELS; s++)
            memcpy(g->brick_data + s * ch, g->background, ch * sizeof(float));
    }
    g->brick_count = count;
    g->brick_alloc = cap;

    /* Pass 2: copy into the bricks; the value range covers stored voxels of
     * the extent, plus the background if it can still be read. */
    int background_readable = outside == GRID_OUTSIDE_BACKGROUND || count < nb;
    g->min_value = INFINITY;
    g->max_value = -INFINITY;
    if (background_readable)
        widen_range(g, g->background);
    row = data;
    for (int k = 0; k < nz; k++)
        for (int j = 0; j < ny; j++, row += (size_t)nx * ch) {
            const int32_t *brick_row =
                g->brick_index + (size_t)bx * ((size_t)(j >> BRICK_SHIFT) + (size_t)by * (k >> BRICK_SHIFT));
            size_t in_brick = (size_t)(((j & BRICK_MASK) << BRICK_SHIFT) + ((k & BRICK_MASK) << (2 * BRICK_SHIFT)));
            for (int i = 0; i < nx; i++) {
                int32_t b = brick_row[i >> BRICK_SHIFT];
                if (b < 0)
                    continue;
                float *dst = g->brick_data + ((size_t)b * GRID_BRICK_VOXELS + in_brick + (i & BRICK_MASK)) * ch;
                memcpy(dst, row + (size_t)i * ch, ch * sizeof(float));
                widen_range(g, dst);
            }
        }
    return PBDR_OK;
}

pbdr_status grid_create_empty(pbdr_context *ctx, grid *g, const int origin[3], const int res[3], int channels,
                              const float background[3], grid_outside outside)
{
    memset(g, 0, sizeof *g);
    pbdr_status st = check_shape(ctx, origin, res, channels, background, outside);
    if (st != PBDR_OK)
        return st;
    return grid_init(ctx, g, origin, res, channels, background, outside);
}

pbdr_status grid_create_filled(pbdr_context *ctx, grid *g, const int origin[3], const int res[3], int channels,
                               const float background[3], grid_outside outside)
{
    pbdr_status st = grid_create_empty(ctx, g, origin, res, channels, background, outside);
    if (st == PBDR_OK && (st = dense_storage(ctx, g, NULL)) != PBDR_OK)
        grid_free(g);
    return st;
}

/* min_value/max_value only widen here: narrowing would need a rescan of the
 * whole grid, and a wider range is still a valid bound for every user. */
/* Stores the brick of slot `slot` (filled with the background) if it is
 * empty; a dense grid has every brick already. */
static pbdr_status ensure_brick(pbdr_context *ctx, grid *g, size_t slot)
{
    int32_t b = g->brick_index[slot];
    size_t bf = brick_floats(g);
    if (b < 0) {
        size_t n = g->brick_count;
        if (n >= (size_t)INT32_MAX)
            return pbdr_fail(ctx, PBDR_ERROR_LIMIT, "grid: too many bricks");
        if (n + 1 > g->brick_alloc) {
            float *grown = realloc(g->brick_data, brick_capacity(n + 1) * bf * sizeof(float));
            if (!grown)
                return pbdr_fail(ctx, PBDR_ERROR_OUT_OF_MEMORY, "grid: out of memory for %zu bricks", n + 1);
            g->brick_data = grown;
            g->brick_alloc = brick_capacity(n + 1);
        }
        float *brick = g->brick_data + n * bf;
        const int ch = g->channels; /* plain loops: memcpy of a variable 4 or 12 bytes is a libc call */
        for (size_t v = 0; v < bf; v += (size_t)ch)
            for (int c = 0; c < ch; c++)
                brick[v + (size_t)c] = g->background[c];
        g->brick_index[slot] = (int32_t)n;
        g->brick_count = n + 1;
    }
    return PBDR_OK;
}

static pbdr_status check_value(pbdr_context *ctx, const grid *g, int i, int j, int k, const float *value)
{
    for (int c = 0; c < g->channels; c++)
        if (!isfinite(value[c]))
            return pbdr_fail(ctx, PBDR_ERROR_NUMERIC, "grid: value for voxel (%d, %d, %d) channel %d is not finite",
                             i, j, k, c);
    return PBDR_OK;
}

pbdr_status grid_set_voxel(pbdr_context *ctx, grid *g, int i, int j, int k, const float *value)
{
    long long x = (long long)i - g->origin[0], y = (long long)j - g->origin[1], z = (long long)k - g->origin[2];
    if (x < 0 || y < 0 || z < 0 || x >= g->res[0] || y >= g->res[1] || z >= g->res[2])
        return pbdr_fail(ctx, PBDR_ERROR_INVALID_ARGUMENT, "grid: voxel (%d, %d, %d) is outside the extent", i, j,
                         k);
    pbdr_status st = check_value(ctx, g, i, j, k, value);
    if (st != PBDR_OK)
        return st;
    size_t slot = (size_t)(x >> BRICK_SHIFT) +
                  (size_t)g->bricks[0] * ((size_t)(y >> BRICK_SHIFT) + (size_t)g->bricks[1] * (size_t)(z >> BRICK_SHIFT));
    if ((st = ensure_brick(ctx, g, slot)) != PBDR_OK)
        return st;
    float *dst = g->brick_data + local_offset(g, (int)x, (int)y, (int)z);
    for (int c = 0; c < g->channels; c++)
        dst[c] = value[c];
    widen_range(g, value);
    g->version++;
    return PBDR_OK;
}

pbdr_status grid_fill_box(pbdr_context *ctx, grid *g, const int lo[3], const int hi[3], const float *value)
{
    long long l[3], h[3];
    for (int a = 0; a < 3; a++) {
        l[a] = (long long)lo[a] - g->origin[a], h[a] = (long long)hi[a] - g->origin[a];
        if (l[a] > h[a] || l[a] < 0 || h[a] >= g->res[a])
            return pbdr_fail(ctx, PBDR_ERROR_INVALID_ARGUMENT,
                             "grid: box (%d, %d, %d) - (%d, %d, %d) is empty or outside the extent", lo[0], lo[1],
                             lo[2], hi[0], hi[1], hi[2]);
    }
    pbdr_status st = check_value(ctx, g, lo[0], lo[1], lo[2], value);
    if (st != PBDR_OK)
        return st;
    const int ch = g->channels;
    for (long long bz = l[2] >> BRICK_SHIFT; bz <= h[2] >> BRICK_SHIFT; bz++)
        for (long long by = l[1] >> BRICK_SHIFT; by <= h[1] >> BRICK_SHIFT; by++)
            for (long long bx = l[0] >> BRICK_SHIFT; bx <= h[0] >> BRICK_SHIFT; bx++) {
                size_t slot = (size_t)bx + (size_t)g->bricks[0] * ((size_t)by + (size_t)g->bricks[1] * (size_t)bz);
                if ((st = ensure_brick(ctx, g, slot)) != PBDR_OK)
                    return st;
                size_t sy, sz;
                float *brick = brick_origin(g, g->brick_index[slot], (int)bx, (int)by, (int)bz, &sy, &sz);
                /* the box's part of this brick, in brick coordinates */
                long long x0 = l[0] - (bx << BRICK_SHIFT), x1 = h[0] - (bx << BRICK_SHIFT);
                long long y0 = l[1] - (by << BRICK_SHIFT), y1 = h[1] - (by << BRICK_SHIFT);
                long long z0 = l[2] - (bz << BRICK_SHIFT), z1 = h[2] - (bz << BRICK_SHIFT);
                x0 = x0 < 0 ? 0 : x0, y0 = y0 < 0 ? 0 : y0, z0 = z0 < 0 ? 0 : z0;
                x1 = x1 > BRICK_MASK ? BRICK_MASK : x1, y1 = y1 > BRICK_MASK ? BRICK_MASK : y1;
                z1 = z1 > BRICK_MASK ? BRICK_MASK : z1;
                for (long long z = z0; z <= z1; z++)
                    for (long long y = y0; y <= y1; y++) {
                        float *row = brick + (size_t)y * sy + (size_t)z * sz;
                        for (long long x = x0; x <= x1; x++)
                            for (int c = 0; c < ch; c++)
                                row[x * ch + c] = value[c];
                    }
            }
    widen_range(g, value);
    g->version++;
    return PBDR_OK;
}

/* The version also moves with the transform: a majorant grid copies
 * world_to_index, so it is stale after either change. */
pbdr_status grid_set_transform(pbdr_context *ctx, grid *g, const mat4 *index_to_world)
{
    for (int e = 0; e < 16; e++)
        if (!isfinite(index_to_world->m[e]))
            return pbdr_fail(ctx, PBDR_ERROR_NUMERIC, "grid: transform entry %d is not finite", e);
    mat4 inv;
    if (!mat4_inverse(index_to_world, &inv))
        return pbdr_fail(ctx, PBDR_ERROR_INVALID_ARGUMENT, "grid: singular index-to-world transform");
    g->index_to_world = *index_to_world;
    g->world_to_index = inv;
    g->version++;
    return PBDR_OK;
}

pbdr_status grid_set_world_bounds(pbdr_context *ctx, grid *g, vec3 lo, vec3 hi)
{
    if (!visfinite(lo) || !visfinite(hi) || !(lo.x <= hi.x && lo.y <= hi.y && lo.z <= hi.z))
        return pbdr_fail(ctx, PBDR_ERROR_INVALID_ARGUMENT, "grid: bounds (%g, %g, %g) - (%g, %g, %g) are not a box",
                         (double)lo.x, (double)lo.y, (double)lo.z, (double)hi.x, (double)hi.y, (double)hi.z);
    g->bounded = 1;
    g->bounds_min = lo;
    g->bounds_max = hi;
    g->version++;
    return PBDR_OK;
}

void grid_unit_cube_bounds(const mat4 *m, vec3 *lo, vec3 *hi)
{
    *lo = v3s(INFINITY);
    *hi = v3s(-INFINITY);
    for (int c = 0; c < 8; c++) {
        vec3 p = mat4_point(m, v3((float)(c & 1), (float)((c >> 1) & 1), (float)(c >> 2)));
        *lo = v3(minf(lo->x, p.x), minf(lo->y, p.y), minf(lo->z, p.z));
        *hi = v3(maxf(hi->x, p.x), maxf(hi->y, p.y), maxf(hi->z, p.z));
    }
}

void grid_free(grid *g)
{
    free(g->brick_index);
    free(g->brick_data);
    memset(g, 0, sizeof *g);
}

pbdr_status grid_make_dense(pbdr_context *ctx, grid *g)
{
    if (g->dense)
        return PBDR_OK;
    grid d = *g;
    d.brick_data = NULL;
    d.brick_index = malloc(brick_index_count(g) * sizeof *d.brick_index);
    if (!d.brick_index)
        return pbdr_fail(ctx, PBDR_ERROR_OUT_OF_MEMORY, "grid: out of memory for a %zu-brick index",
                         brick_index_count(g));
    pbdr_status st = dense_storage(ctx, &d, NULL);
    if (st != PBDR_OK) {
        free(d.brick_index);
        return st;
    }
    const size_t ch = (size_t)g->channels;
    float *dst = d.brick_data;
    for (int z = 0; z < g->res[2]; z++)
        for (int y = 0; y < g->res[1]; y++)
            for (int x = 0; x < g->res[0]; x++, dst += ch) {
                int64_t off = local_offset(g, x, y, z);
                if (off >= 0)
                    memcpy(dst, g->brick_data + off, ch * sizeof(float));
            }
    free(g->brick_index);
    free(g->brick_data);
    *g = d;
    g->version++;
    return PBDR_OK;
}

pbdr_status grid_reserve_bricks(pbdr_context *ctx, grid *g, size_t n)
{
    if (n <= g->brick_alloc || g->dense)
        return PBDR_OK;
    if (n > brick_index_count(g))
        return pbdr_fail(ctx, PBDR_ERROR_INVALID_ARGUMENT, "grid: %zu bricks reserved, the extent holds %zu", n,
                         brick_index_count(g));
    float *grown = realloc(g->brick_data, n * brick_floats(g) * sizeof(float));
    if (!grown)
        return pbdr_fail(ctx, PBDR_ERROR_OUT_OF_MEMORY, "grid: out of memory for %zu bricks", n);
    g->brick_data = grown;
    g->brick_alloc = n;
    return PBDR_OK;
}

size_t grid_memory_bytes(const grid *g)
{
    size_t stored = g->dense ? grid_stored_floats(g) : g->brick_alloc * brick_floats(g);
    return stored * sizeof(float) + brick_index_count(g) * sizeof(int32_t);
}

/* ------------------------------------------------------------ lookups */

/* The outside rule along one axis: a local coordinate to a stored one in
 * [0, n), or -1 for the background. Mirror reflects about the edge, so -1
 * reads 0 and n reads n - 1 (period 2n). The in-range test comes first:
 * the modulo only runs outside the extent. */
static inline __attribute__((always_inline)) int outside_rule(int x, int n, grid_outside mode)
{
    if ((unsigned)x < (unsigned)n)
        return x;
    switch (mode) {
    case GRID_OUTSIDE_CLAMP:
        return x < 0 ? 0 : n - 1;
    case GRID_OUTSIDE_REPEAT: {
        int r = x % n;
        return r < 0 ? r + n : r;
    }
    case GRID_OUTSIDE_MIRROR: {
        int period = 2 * n, r = x % period;
        if (r < 0)
            r += period;
        return r < n ? r : period - 1 - r;
    }
    default:
        return -1;
    }
}


/* Offset of the voxel a local coordinate reads after the outside rule, or -1 (background). */
static inline __attribute__((always_inline)) int64_t resolve_offset(const grid *g, int x, int y, int z)
{
    x = outside_rule(x, g->res[0], g->outside);
    y = outside_rule(y, g->res[1], g->outside);
    z = outside_rule(z, g->res[2], g->outside);
    if ((x | y | z) < 0)
        return -1;
    return local_offset(g, x, y, z);
}

static inline const float *resolve_voxel(const grid *g, int x, int y, int z)
{
    int64_t off = resolve_offset(g, x, y, z);
    return off < 0 ? g->background : g->brick_data + off;
}

/* Unsigned subtraction: defined for any int input, exact for every
 * coordinate the limits above allow. */
static inline int to_local(int index, int origin) { return (int)((unsigned)index - (unsigned)origin); }

void grid_voxel(const grid *g, int i, int j, int k, float *out)
{
    const float *v = resolve_voxel(g, to_local(i, g->origin[0]), to_local(j, g->origin[1]), to_local(k, g->origin[2]));
    for (int c = 0; c < g->channels; c++)
        out[c] = v[c];
}

int64_t grid_voxel_offset(const grid *g, int i, int j, int k)
{
    return resolve_offset(g, to_local(i, g->origin[0]), to_local(j, g->origin[1]), to_local(k, g->origin[2]));
}

/* The lookup both grid_eval and grid_eval_weights perform: index-space
 * point x = world_to_index(p); trilinear reads local voxels base .. base+1
 * with fractions frac; nearest reads round(x) (frac unused). */
static inline __attribute__((always_inline)) void lookup_site(const grid *g, vec3 p_world, int base[3], float frac[3])
{
    vec3 x = mat4_point(&g->world_to_index, p_world);
    float xs[3] = {x.x, x.y, x.z};
    for (int a = 0; a < 3; a++) {
        /* Written as compares (minss/maxss, not libm calls); a NaN fails the
         * first compare and becomes a bound: no UB, no extra test. */
        float v = xs[a] > -INDEX_LIMIT ? xs[a] : -INDEX_LIMIT;
        v = v < INDEX_LIMIT ? v : INDEX_LIMIT;
        if (g->nearest)
            v += 0.5f;
        /* floor without a libm call: truncate, then step down for negatives */
        int i = (int)v;
        i -= (float)i > v;
        base[a] = to_local(i, g->origin[a]);
        frac[a] = v - (float)i;
    }
}

static inline float lerp(float a, float b, float t) { return a + t * (b - a); }

/* Whether a world point lies outside a bounded grid's box (closed, as
 * Mitsuba's ray-box clipping keeps both end points; NaN is outside). */
static inline int outside_bounds(const grid *g, vec3 p)
{
    return g->bounded && !(p.x >= g->bounds_min.x && p.x <= g->bounds_max.x && p.y >= g->bounds_min.y &&
                           p.y <= g->bounds_max.y && p.z >= g->bounds_min.z && p.z <= g->bounds_max.z);
}

/* Whether the eight voxels of a trilinear lookup at local base (x, y, z)
 * are all inside the extent and in one brick (or anywhere in a dense
 * grid), the common case; then they lie at the strides sx, sy, sz (floats)
 * from the first. */
static inline __attribute__((always_inline)) int corners_in_one_brick(const grid *g, int x, int y, int z, size_t *sx,
                                                                     size_t *sy, size_t *sz)
{
    if (!((unsigned)x < (unsigned)(g->res[0] - 1) && (unsigned)y < (unsigned)(g->res[1] - 1) &&
          (unsigned)z < (unsigned)(g->res[2] - 1) &&
          (g->dense || ((x & BRICK_MASK) != BRICK_MASK && (y & BRICK_MASK) != BRICK_MASK &&
                        (z & BRICK_MASK) != BRICK_MASK))))
        return 0;
    *sx = (size_t)g->channels;
    *sy = g->dense ? (size_t)g->res[0] * *sx : GRID_BRICK * *sx;
    *sz = g->dense ? (size_t)g->res[1] * *sy : GRID_BRICK * *sy;
    return 1;
}

void grid_eval(const grid *g, vec3 p_world, float *out)
{
    if (outside_bounds(g, p_world)) {
        for (int c = 0; c < g->channels; c++)
            out[c] = 0.f;
        return;
    }
    int base[3];
    float f[3];
    lookup_site(g, p_world, base, f);
    const int ch = g->channels;
    if (g->nearest) {
        const float *v = resolve_voxel(g, base[0], base[1], base[2]);
        for (int c = 0; c < ch; c++)
            out[c] = v[c];
        return;
    }
    const float *v[8];
    int x = base[0], y = base[1], z = base[2];
    size_t sx, sy, sz;
    if (corners_in_one_brick(g, x, y, z, &sx, &sy, &sz)) {
        int64_t o = local_offset(g, x, y, z);
        if (o < 0) {
            for (int c = 0; c < ch; c++)
                out[c] = g->background[c];
            return;
        }
        const float *p = g->brick_data + o;
        v[0] = p;
        v[1] = p + sx;
        v[2] = p + sy;
        v[3] = p + sx + sy;
        v[4] = p + sz;
        v[5] = p + sx + sz;
        v[6] = p + sy + sz;
        v[7] = p + sx + sy + sz;
    } else {
        for (int n = 0; n < 8; n++)
            v[n] = resolve_voxel(g, x + (n & 1), y + ((n >> 1) & 1), z + (n >> 2));
    }
    for (int c = 0; c < ch; c++) {
        float c00 = lerp(v[0][c], v[1][c], f[0]), c10 = lerp(v[2][c], v[3][c], f[0]);
        float c01 = lerp(v[4][c], v[5][c], f[0]), c11 = lerp(v[6][c], v[7][c], f[0]);
        out[c] = lerp(lerp(c00, c10, f[1]), lerp(c01, c11, f[1]), f[2]);
    }
}

int grid_eval_weights(const grid *g, vec3 p_world, int64_t offset[8], float weight[8])
{
    if (outside_bounds(g, p_world))
        return 0;
    int base[3];
    float f[3];
    lookup_site(g, p_world, base, f);
    if (g->nearest) {
        offset[0] = resolve_offset(g, base[0], base[1], base[2]);
        weight[0] = 1.f;
        return 1;
    }
    size_t sx, sy, sz;
    int64_t o = corners_in_one_brick(g, base[0], base[1], base[2], &sx, &sy, &sz)
                    ? local_offset(g, base[0], base[1], base[2])
                    : -2;
    for (int n = 0; n < 8; n++) {
        int dx = n & 1, dy = (n >> 1) & 1, dz = n >> 2;
        if (o == -2)
            offset[n] = resolve_offset(g, base[0] + dx, base[1] + dy, base[2] + dz);
        else /* one brick, stored (o >= 0) or empty (o == -1: every corner reads the background) */
            offset[n] = o < 0 ? -1 : o + (int64_t)(dx * sx + dy * sy + dz * sz);
        weight[n] = (dx ? f[0] : 1.f - f[0]) * (dy ? f[1] : 1.f - f[1]) * (dz ? f[2] : 1.f - f[2]);
    }
    return 8;
}

int grid_eval_gradient(const grid *g, vec3 p_world, float *out)
{
    if (g->nearest || outside_bounds(g, p_world))
        return 0;
    int base[3];
    float f[3];
    lookup_site(g, p_world, base, f);
    const float *v[8];
    for (int n = 0; n < 8; n++)
        v[n] = resolve_voxel(g, base[0] + (n & 1), base[1] + ((n >> 1) & 1), base[2] + (n >> 2));
    const double *W = g->world_to_index.m; /* row a: d (index coordinate a) / d p_world */
    for (int c = 0; c < g->channels; c++) {
        /* the trilinear blend's partials along the index axes */
        float d[3] = {0.f, 0.f, 0.f};
        for (int n = 0; n < 8; n++) {
            int b[3] = {n & 1, (n >> 1) & 1, n >> 2};
            for (int a = 0; a < 3; a++) {
                float w = b[a] ? 1.f : -1.f;
                for (int o = 0; o < 3; o++)
                    if (o != a)
                        w *= b[o] ? f[o] : 1.f - f[o];
                d[a] += w * v[n][c];
            }
        }
        for (int j = 0; j < 3; j++)
            out[3 * c + j] = (float)(d[0] * W[j] + d[1] * W[4 + j] + d[2] * W[8 + j]);
    }
    return 1;
}

/* ------------------------------------------------------ majorant grid */

/* Along one axis, for each stored local voxel v: the majorant cells whose
 * read range holds an index that the outside rule maps to v (CSR lists,
 * ascending). Also per brick column (the union over its voxels, for empty
 * bricks) and per cell whether its range reads the background. */
typedef struct axis_cells {
    int *voxel_start, *voxel_cell;   /* res + 1 starts */
    int *brick_start, *brick_cell;   /* bricks + 1 starts */
    unsigned char *reads_background; /* per cell */
} axis_cells;

static void axis_cells_free(axis_cells *ac)
{
    free(ac->voxel_start);
    free(ac->voxel_cell);
    free(ac->brick_start);
    free(ac->brick_cell);
    free(ac->reads_background);
    memset(ac, 0, sizeof *ac);
}

/* First and last local voxel index that cell a reads: see majorant_grid_build. */
static void cell_read_range(int a, int cell_size, int *first, int *last)
{
    int lo = a * cell_size - MAJORANT_PAD, hi = lo + cell_size - 1;
    *first = lo - 1;
    *last = hi + 2;
}

static int axis_cells_build(axis_cells *ac, int n, int nbricks, int ncells, int cell_size, grid_outside mode)
{
    memset(ac, 0, sizeof *ac);
    int span = cell_size + 4;
    size_t pairs = (size_t)ncells * (size_t)span;
    int *last = malloc((size_t)n * sizeof *last);
    ac->voxel_start = calloc((size_t)n + 1, sizeof *ac->voxel_start);
    ac->voxel_cell = malloc(pairs * sizeof *ac->voxel_cell);
    ac->brick_start = calloc((size_t)nbricks + 1, sizeof *ac->brick_start);
    ac->reads_background = calloc((size_t)ncells, 1);
    if (!last || !ac->voxel_start || !ac->voxel_cell || !ac->brick_start || !ac->reads_background) {
        free(last);
        axis_cells_free(ac);
        return 0;
    }
    /* Two passes over (cell, read index): count per voxel, then fill. A
     * voxel reached twice from one cell (repeat/mirror on small grids) is
     * listed once: cells come in ascending order, so last[v] == a spots it. */
    for (int pass = 0; pass < 2; pass++) {
        for (int v = 0; v < n; v++)
            last[v] = -1;
        for (int a = 0; a < ncells; a++) {
            int first, final;
            cell_read_range(a, cell_size, &first, &final);
            for (int u = first; u <= final; u++) {
                int v = outside_rule(u, n, mode);
                if (v < 0) {
                    ac->reads_background[a] = 1;
                    continue;
                }
                if (last[v] == a)
                    continue;
                last[v] = a;
                if (pass == 0)
                    ac->voxel_start[v + 1]++;
                else
                    ac->voxel_cell[ac->voxel_start[v]++] = a;
            }
        }
        if (pass == 0)
            for (int v = 0; v < n; v++)
                ac->voxel_start[v + 1] += ac->voxel_start[v];
        else /* the fill advanced each start to the next one's: shift back */
            for (int v = n; v > 0; v--)
                ac->voxel_start[v] = ac->voxel_start[v - 1];
    }
    ac->voxel_start[0] = 0;

    /* Per brick column: the union of its voxels' lists. */
    size_t total = (size_t)ac->voxel_start[n];
    ac->brick_cell = malloc((total ? total : 1) * sizeof *ac->brick_cell);
    int *seen = malloc((size_t)ncells * sizeof *seen);
    if (!ac->brick_cell || !seen) {
        free(last);
        free(seen);
        axis_cells_free(ac);
        return 0;
    }
    for (int a = 0; a < ncells; a++)
        seen[a] = -1;
    int filled = 0;
    for (int b = 0; b < nbricks; b++) {
        ac->brick_start[b] = filled;
        int v_end = (b + 1) * GRID_BRICK < n ? (b + 1) * GRID_BRICK : n;
        for (int v = b * GRID_BRICK; v < v_end; v++)
            for (int e = ac->voxel_start[v]; e < ac->voxel_start[v + 1]; e++) {
                int a = ac->voxel_cell[e];
                if (seen[a] != b) {
                    seen[a] = b;
                    ac->brick_cell[filled++] = a;
                }
            }
    }
    ac->brick_start[nbricks] = filled;
    free(seen);
    free(last);
    return 1;
}

/* The read range of a cell. Cell a of an axis covers index-space points
 * [lo, hi + 1) with lo = origin + a * cell_size, hi = lo + cell_size - 1. A
 * trilinear lookup at x reads floor(x) and floor(x) + 1, so points of the
 * cell read exactly voxels lo .. hi + 1. The iterator finds a point's cell
 * from t, and the caller recomputes the point as o + t d and maps it again,
 * so the point can land a hair outside its cell in index space. We take one
 * whole voxel of slack on each side: the bound holds for every point in
 * [lo - 1, hi + 2), which reads lo - 1 .. hi + 2 -- that is the range
 * cell_read_range returns (cell_size + 4 voxels per axis).
 *
 * The cells start MAJORANT_PAD = 2 voxels before the extent and end at least
 * one voxel past index res (R = ceil((res + 3) / cell_size) cells), so a point
 * outside the cells, even a voxel off, reads only voxels below -1 or above
 * res: pure outside-rule territory. Its bound `outside` is then the
 * background for GRID_OUTSIDE_BACKGROUND and the grid maximum otherwise
 * (clamp/repeat/mirror only ever read stored voxels or empty bricks).
 *
 * Cost: every stored voxel scatters its value to the cells whose range
 * holds it (about (1 + 3 / cell_size)^3 cells on average), every empty
 * brick its background to the union of its voxels' cells: O(voxels stored +
 * bricks + cells). Each stored value is finally multiplied by the scale and
 * given a few ulps of headroom, so float rounding in the trilinear lerp can
 * never poke above it. */
static float with_headroom(float v) { return v + fabsf(v) * (4.f * FLT_EPSILON); }

/* Whether a bounded grid's world box, mapped to index space (its 8 corners:
 * the image of a box under an affine map is their hull), lies inside the
 * majorant cells with a voxel to spare on every side -- the same slack as
 * the cells' read ranges, for points that land a hair off their segment. */
static int bounds_inside_cells(const majorant_grid *m, const grid *g)
{
    for (int c = 0; c < 8; c++) {
        vec3 w = v3((c & 1) ? g->bounds_max.x : g->bounds_min.x, (c & 2) ? g->bounds_max.y : g->bounds_min.y,
                    (c & 4) ? g->bounds_max.z : g->bounds_min.z);
        vec3 x = mat4_point(&g->world_to_index, w);
        float xs[3] = {x.x, x.y, x.z};
        for (int a = 0; a < 3; a++) {
            float lo = (float)m->origin[a] + 1.f, hi = (float)m->origin[a] + (float)(m->res[a] * m->cell_size) - 1.f;
            if (!(xs[a] >= lo && xs[a] <= hi))
                return 0;
        }
    }
    return 1;
}

/* Below v by a few ulps: a minorant that float rounding in the trilinear
 * lerp never dips under. */
static float with_footroom(float v) { return v - fabsf(v) * (4.f * FLT_EPSILON); }

static float min_channel(const float *v, int channels)
{
    float m = v[0];
    for (int c = 1; c < channels; c++)
        m = minf(m, v[c]);
    return m;
}

pbdr_status majorant_grid_build(pbdr_context *ctx, majorant_grid *m, const grid *g, int cell_size, float scale)
{
    return majorant_grid_build_bounds(ctx, m, g, cell_size, scale, -1.f);
}

pbdr_status majorant_grid_build_bounds(pbdr_context *ctx, majorant_grid *m, const grid *g, int cell_size,
                                       float scale, float min_scale)
{
    memset(m, 0, sizeof *m);
    if (cell_size < 1 || cell_size > GRID_MAX_SIDE)
        return pbdr_fail(ctx, PBDR_ERROR_INVALID_ARGUMENT, "majorant grid: cell size %d outside [1, %d]", cell_size,
                         GRID_MAX_SIDE);
    if (!isfinite(scale) || scale < 0.f)
        return pbdr_fail(ctx, PBDR_ERROR_INVALID_ARGUMENT, "majorant grid: scale %g must be finite and >= 0",
                         (double)scale);
    m->cell_size = cell_size;
    for (int a = 0; a < 3; a++) {
        m->res[a] = (g->res[a] + 3 + cell_size - 1) / cell_size;
        m->origin[a] = g->origin[a] - MAJORANT_PAD;
    }
    m->world_to_index = g->world_to_index;
    m->version = g->version;
    const int rx = m->res[0], ry = m->res[1], rz = m->res[2];
    size_t ncells = (size_t)rx * (size_t)ry * (size_t)rz;

    axis_cells ax[3];
    memset(ax, 0, sizeof ax);
    int ok = 1;
    for (int a = 0; a < 3 && ok; a++)
        ok = axis_cells_build(&ax[a], g->res[a], g->bricks[a], m->res[a], cell_size, g->outside);
    const int want_min = min_scale >= 0.f;
    float *mx = ok ? malloc(ncells * sizeof *mx) : NULL;
    float *mn = ok && want_min ? malloc(ncells * sizeof *mn) : NULL;
    if (!mx || (want_min && !mn)) {
        for (int a = 0; a < 3; a++)
            axis_cells_free(&ax[a]);
        free(mx);
        free(mn);
        return pbdr_fail(ctx, PBDR_ERROR_OUT_OF_MEMORY, "majorant grid: out of memory for %zu cells", ncells);
    }
    for (size_t c = 0; c < ncells; c++)
        mx[c] = -INFINITY;
    for (size_t c = 0; want_min && c < ncells; c++)
        mn[c] = INFINITY;

    const float background = max_channel(g->background, g->channels);
    const float background_lo = min_channel(g->background, g->channels);
    for (int bz = 0; bz < g->bricks[2]; bz++)
        for (int by = 0; by < g->bricks[1]; by++)
            for (int bx = 0; bx < g->bricks[0]; bx++) {
                int32_t b = g->brick_index[bx + g->bricks[0] * (by + g->bricks[1] * bz)];
                if (b < 0) {
                    for (int ez = ax[2].brick_start[bz]; ez < ax[2].brick_start[bz + 1]; ez++)
                        for (int ey = ax[1].brick_start[by]; ey < ax[1].brick_start[by + 1]; ey++) {
                            float *cells = mx + (size_t)rx * (ax[1].brick_cell[ey] + (size_t)ry * ax[2].brick_cell[ez]);
                            for (int ex = ax[0].brick_start[bx]; ex < ax[0].brick_start[bx + 1]; ex++)
                                cells[ax[0].brick_cell[ex]] = maxf(cells[ax[0].brick_cell[ex]], background);
                            if (!want_min)
                                continue;
                            float *lows = mn + (cells - mx);
                            for (int ex = ax[0].brick_start[bx]; ex < ax[0].brick_start[bx + 1]; ex++)
                                lows[ax[0].brick_cell[ex]] = minf(lows[ax[0].brick_cell[ex]], background_lo);
                        }
                    continue;
                }
                size_t sy, sz;
                const float *brick = brick_origin(g, b, bx, by, bz, &sy, &sz);
                int x0 = bx * GRID_BRICK, y0 = by * GRID_BRICK, z0 = bz * GRID_BRICK;
                int x1 = x0 + GRID_BRICK < g->res[0] ? x0 + GRID_BRICK : g->res[0];
                int y1 = y0 + GRID_BRICK < g->res[1] ? y0 + GRID_BRICK : g->res[1];
                int z1 = z0 + GRID_BRICK < g->res[2] ? z0 + GRID_BRICK : g->res[2];
                for (int z = z0; z < z1; z++)
                    for (int y = y0; y < y1; y++) {
                        const float *vrow = brick + (size_t)(z - z0) * sz + (size_t)(y - y0) * sy;
                        for (int x = x0; x < x1; x++) {
                            float v = max_channel(vrow + (size_t)(x - x0) * g->channels, g->channels);
                            for (int ez = ax[2].voxel_start[z]; ez < ax[2].voxel_start[z + 1]; ez++)
                                for (int ey = ax[1].voxel_start[y]; ey < ax[1].voxel_start[y + 1]; ey++) {
                                    float *cells =
                                        mx + (size_t)rx * (ax[1].voxel_cell[ey] + (size_t)ry * ax[2].voxel_cell[ez]);
                                    for (int ex = ax[0].voxel_start[x]; ex < ax[0].voxel_start[x + 1]; ex++)
                                        cells[ax[0].voxel_cell[ex]] = maxf(cells[ax[0].voxel_cell[ex]], v);
                                    if (!want_min)
                                        continue;
                                    float *lows = mn + (cells - mx), lo = min_channel(vrow + (size_t)(x - x0) *
                                                                                      g->channels, g->channels);
                                    for (int ex = ax[0].voxel_start[x]; ex < ax[0].voxel_start[x + 1]; ex++)
                                        lows[ax[0].voxel_cell[ex]] = minf(lows[ax[0].voxel_cell[ex]], lo);
                                }
                        }
                    }
            }

    float all = -INFINITY;
    for (int cz = 0; cz < rz; cz++)
        for (int cy = 0; cy < ry; cy++)
            for (int cx = 0; cx < rx; cx++) {
                float *cell = mx + cx + (size_t)rx * (cy + (size_t)ry * cz);
                int reads_background =
                    ax[0].reads_background[cx] || ax[1].reads_background[cy] || ax[2].reads_background[cz];
                if (reads_background)
                    *cell = maxf(*cell, background);
                all = maxf(all, *cell);
                if (want_min) {
                    float *lo = mn + (cell - mx);
                    if (reads_background)
                        *lo = minf(*lo, background_lo);
                    if (!isfinite(*lo))
                        *lo = 0.f;
                    *lo = maxf(0.f, with_footroom(min_scale * *lo));
                }
            }
    for (int a = 0; a < 3; a++)
        axis_cells_free(&ax[a]);
    /* Every cell reads at least one stored index (its range overlaps the
     * extent), so none is left at -inf; `all` is the grid's maximum. */
    for (size_t c = 0; c < ncells; c++)
        mx[c] = with_headroom(scale * (isfinite(mx[c]) ? mx[c] : all));
    m->max = mx;
    m->min = mn;
    m->bounded = g->bounded;
    m->bounds_min = g->bounds_min;
    m->bounds_max = g->bounds_max;
    m->outside = with_headroom(scale * (g->outside == GRID_OUTSIDE_BACKGROUND ? background : all));
    if (g->bounded && bounds_inside_cells(m, g))
        m->outside = 0.f; /* every point outside the cells is outside the bounds: it reads 0 */
    return PBDR_OK;
}

void majorant_grid_free(majorant_grid *m)
{
    free(m->max);
    free(m->min);
    memset(m, 0, sizeof *m);
}

/* ---------------------------------------------------------------- DDA */

/* Iterator states, kept in it->inside. Before the first call the ray is
 * clipped lazily: t_next and t_delta then hold the ray's origin and
 * direction in cell coordinates (index space, divided by the cell size). */
enum { ITER_START = 2, ITER_INSIDE = 1, ITER_AFTER = 3, ITER_DONE = 0 };

void majorant_iter_begin(majorant_iter *it, const majorant_grid *m, vec3 o, vec3 d, float tmin, float tmax)
{
    memset(it, 0, sizeof *it);
    it->m = m;
    it->t = tmin;
    it->tmax = tmax;
    it->inside = tmin < tmax ? ITER_START : ITER_DONE; /* also false for NaN */
    const double *w = m->world_to_index.m;
    const double o3[3] = {o.x, o.y, o.z}, d3[3] = {d.x, d.y, d.z};
    for (int a = 0; a < 3; a++) {
        double oi = w[4 * a] * o3[0] + w[4 * a + 1] * o3[1] + w[4 * a + 2] * o3[2] + w[4 * a + 3];
        double di = w[4 * a] * d3[0] + w[4 * a + 1] * d3[1] + w[4 * a + 2] * d3[2];
        it->t_next[a] = (float)((oi - m->origin[a]) / m->cell_size);
        it->t_delta[a] = (float)(di / m->cell_size);
        if (!isfinite(it->t_next[a]) || !isfinite(it->t_delta[a]))
            it->inside = it->inside == ITER_DONE ? ITER_DONE : ITER_AFTER; /* no sane cell: all outside */
    }
}

/* Slab test against the cell box [0, res) in cell coordinates. Returns 0 on a miss. */
static int clip_to_cells(const majorant_grid *m, const double p[3], const double dp[3], double *t_enter,
                         double *t_exit)
{
    double t0 = -INFINITY, t1 = INFINITY;
    for (int a = 0; a < 3; a++) {
        if (dp[a] == 0.0) {
            if (p[a] < 0.0 || p[a] > m->res[a])
                return 0;
            continue;
        }
        double ta = (0.0 - p[a]) / dp[a], tb = (m->res[a] - p[a]) / dp[a];
        if (ta > tb) {
            double s = ta;
            ta = tb;
            tb = s;
        }
        t0 = ta > t0 ? ta : t0;
        t1 = tb < t1 ? tb : t1;
    }
    *t_enter = t0;
    *t_exit = t1;
    return t0 < t1;
}

/* Sets up the walk from the point at t (inside the box up to rounding). */
static void dda_setup(majorant_iter *it, const double p[3], const double dp[3], double t)
{
    for (int a = 0; a < 3; a++) {
        double q = floor(p[a] + t * dp[a]);
        int c = q < 0.0 ? 0 : (q > it->m->res[a] - 1 ? it->m->res[a] - 1 : (int)q);
        it->cell[a] = c;
        if (dp[a] > 0.0) {
            it->step[a] = 1;
            it->t_next[a] = (float)((c + 1 - p[a]) / dp[a]);
            it->t_delta[a] = (float)(1.0 / dp[a]);
        } else if (dp[a] < 0.0) {
            it->step[a] = -1;
            it->t_next[a] = (float)((c - p[a]) / dp[a]);
            it->t_delta[a] = (float)(-1.0 / dp[a]);
        } else {
            it->step[a] = 0;
            it->t_next[a] = INFINITY;
            it->t_delta[a] = INFINITY;
        }
    }
}

/* The current cell's majorant; its minorant goes to it->minorant. */
static float cell_majorant(majorant_iter *it)
{
    const majorant_grid *m = it->m;
    size_t c = it->cell[0] + (size_t)m->res[0] * (it->cell[1] + (size_t)m->res[1] * it->cell[2]);
    it->minorant = m->min ? m->min[c] : 0.f;
    return m->max[c];
}

int majorant_iter_next(majorant_iter *it, float *t0, float *t1, float *majorant)
{
    if (it->inside == ITER_START) {
        double p[3], dp[3], te, tx;
        for (int a = 0; a < 3; a++) {
            p[a] = it->t_next[a];
            dp[a] = it->t_delta[a];
        }
        if (!clip_to_cells(it->m, p, dp, &te, &tx) || !(tx > it->t) || !((float)te < it->tmax)) {
            it->inside = ITER_AFTER; /* misses the cells within [t, tmax) */
        } else if ((float)te > it->t) {
            dda_setup(it, p, dp, te);
            it->inside = ITER_INSIDE;
            *t0 = it->t;
            *t1 = it->t = (float)te;
            *majorant = it->m->outside;
            it->minorant = 0.f;
            return 1;
        } else {
            dda_setup(it, p, dp, it->t);
            it->inside = ITER_INSIDE;
        }
    }
    if (it->inside == ITER_INSIDE) {
        /* Each pass steps one cell along one axis, monotonically per axis,
         * so the loop ends within res[0] + res[1] + res[2] passes. Crossings
         * at or before t (a start on a face or corner, rounding) are stepped
         * over without yielding an empty segment. */
        for (;;) {
            int a = it->t_next[0] <= it->t_next[1] ? 0 : 1;
            a = it->t_next[2] < it->t_next[a] ? 2 : a;
            float t_cross = it->t_next[a];
            float value = cell_majorant(it);
            if (t_cross >= it->tmax) {
                *t0 = it->t;
                *t1 = it->tmax;
                *majorant = value;
                it->inside = ITER_DONE;
                return 1;
            }
            it->cell[a] += it->step[a];
            it->t_next[a] += it->t_delta[a];
            int left = it->cell[a] < 0 || it->cell[a] >= it->m->res[a];
            if (t_cross > it->t) {
                *t0 = it->t;
                *t1 = it->t = t_cross;
                *majorant = value;
                if (left)
                    it->inside = ITER_AFTER;
                return 1;
            }
            if (left) {
                it->inside = ITER_AFTER;
                break;
            }
        }
    }
    if (it->inside == ITER_AFTER) {
        it->inside = ITER_DONE;
        if (it->t < it->tmax) {
            *t0 = it->t;
            *t1 = it->tmax;
            *majorant = it->m->outside;
            it->minorant = 0.f;
            return 1;
        }
    }
    return 0;
}

int majorant_track(const majorant_grid *m, vec3 o, vec3 d, float tmin, float tmax, rng *r, float min_per_cell,
                   unsigned max_points, majorant_point_fn point, void *user)
{
    majorant_iter it;
    majorant_iter_begin(&it, m, o, d, tmin, tmax);
    float t0, t1, mu;
    unsigned points = 0;
    while (majorant_iter_next(&it, &t0, &t1, &mu)) {
        float rate = mu;
        if (min_per_cell > 0.f) {
            if (isinf(t1))
                continue;
            rate = fmaxf(mu, min_per_cell / (t1 - t0));
        }
        if (!(rate > 0.f))
            continue;
        for (float t = t0;;) {
            t -= logf(1.f - rng_next(r)) / rate;
            if (t >= t1)
                break;
            if (++points > max_points)
                return MAJORANT_CAPPED;
            if (point(user, t, mu, rate))
                return MAJORANT_STOPPED;
        }
    }
    return MAJORANT_END;
}

int majorant_track_residual(const majorant_grid *m, vec3 o, vec3 d, float tmin, float tmax, rng *r,
                            unsigned max_points, majorant_point_fn point, void *user, float *control)
{
    majorant_iter it;
    majorant_iter_begin(&it, m, o, d, tmin, tmax);
    /* The part of the ray inside the grid's bounds, where the minorants hold. */
    float in0 = -INFINITY, in1 = INFINITY;
    if (m->bounded && m->min) {
        const float os[3] = {o.x, o.y, o.z}, ds[3] = {d.x, d.y, d.z};
        const float lo3[3] = {m->bounds_min.x, m->bounds_min.y, m->bounds_min.z};
        const float hi3[3] = {m->bounds_max.x, m->bounds_max.y, m->bounds_max.z};
        for (int a = 0; a < 3; a++) {
            if (ds[a] == 0.f) {
                if (!(os[a] >= lo3[a] && os[a] <= hi3[a]))
                    in0 = INFINITY, in1 = -INFINITY;
                continue;
            }
            float ta = (lo3[a] - os[a]) / ds[a], tb = (hi3[a] - os[a]) / ds[a];
            in0 = fmaxf(in0, fminf(ta, tb));
            in1 = fminf(in1, fmaxf(ta, tb));
        }
    }
    /* One exponential draw per point, carried across pieces and cells (the
     * optical distance left over at a piece's end moves on to the next):
     * the walk then draws the same numbers however the ray is cut, so a
     * minorant appearing in a cell, or the bounds splitting it, moves the
     * points continuously instead of reshuffling the random stream. */
    float s0, s1, mu;
    unsigned points = 0;
    double depth = 0.0;
    double tau = -log(1.0 - (double)rng_next(r));
    while (majorant_iter_next(&it, &s0, &s1, &mu)) {
        /* Up to three pieces: before, inside and after the bounds. */
        float cut[4] = {s0, fminf(fmaxf(in0, s0), s1), fmaxf(fminf(in1, s1), s0), s1};
        if (!(cut[2] >= cut[1]))
            cut[1] = cut[2] = s1; /* the bounds miss this segment */
        for (int piece = 0; piece < 3; piece++) {
            float t0 = cut[piece], t1 = cut[piece + 1];
            if (!(t1 > t0))
                continue;
            float lo = piece == 1 ? it.minorant : 0.f;
            if (lo > 0.f) {
                if (isinf(t1)) {
                    *control = INFINITY;
                    return MAJORANT_END;
                }
                depth += (double)lo * (double)(t1 - t0);
            }
            float rate = mu - lo;
            if (!(rate > 0.f))
                continue;
            for (double t = t0;;) {
                double left = (double)rate * ((double)t1 - t); /* optical distance to the piece's end */
                if (!(tau < left)) {
                    tau -= left;
                    break;
                }
                t += tau / rate;
                if (++points > max_points) {
                    *control = (float)depth;
                    return MAJORANT_CAPPED;
                }
                if (point(user, (float)t, mu, rate)) {
                    *control = (float)depth;
                    return MAJORANT_STOPPED;
                }
                tau = -log(1.0 - (double)rng_next(r));
            }
        }
    }
    *control = (float)depth;
    return MAJORANT_END;
}

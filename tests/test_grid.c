/* Sparse brick grids: trilinear and nearest lookups against a dense
 * reference written here, sparse storage, derivative weights, the majorant
 * grid (brute-force cell maxima and the bound at a million points reached
 * through the DDA), DDA tiling, and .vol files (round trip, bad input). */
#include "test.h"

#include <float.h>
#include <math.h>
#include <stdint.h>
#include <string.h>
#include <time.h>

#include "core/context.h"
#include "media/grid.h"
#include "media/grid_io.h"
#include "media/grid_resample.h"

/* Deterministic, so failures reproduce. */
static uint64_t rng_state = 0x9e3779b97f4a7c15ull;
static uint32_t test_rng_next(void)
{
    rng_state ^= rng_state << 13;
    rng_state ^= rng_state >> 7;
    rng_state ^= rng_state << 17;
    return (uint32_t)(rng_state >> 32);
}
static float rng_float(void) { return (test_rng_next() >> 8) * (1.f / 16777216.f); }
static float rng_range(float a, float b) { return a + (b - a) * rng_float(); }
static vec3 rng_direction(void)
{
    float z = rng_range(-1.f, 1.f), phi = rng_range(0.f, 6.2831853f), s = sqrtf(fmaxf(0.f, 1.f - z * z));
    return v3(s * cosf(phi), s * sinf(phi), z);
}

static const grid_outside all_modes[4] = {GRID_OUTSIDE_CLAMP, GRID_OUTSIDE_REPEAT, GRID_OUTSIDE_MIRROR,
                                          GRID_OUTSIDE_BACKGROUND};
static const char *mode_name(grid_outside m)
{
    static const char *names[] = {"clamp", "repeat", "mirror", "background"};
    return names[m];
}

/* ------------------------------------------------ dense reference */

typedef struct dense_ref {
    int res[3], channels, origin[3];
    const float *data;
    float background[3];
    grid_outside mode;
} dense_ref;

/* The outside rule written independently of media/grid.c: floor-mod. */
static int ref_axis(long long x, int n, grid_outside mode)
{
    if (x >= 0 && x < n)
        return (int)x;
    long long r;
    switch (mode) {
    case GRID_OUTSIDE_CLAMP:
        return x < 0 ? 0 : n - 1;
    case GRID_OUTSIDE_REPEAT:
        r = ((x % n) + n) % n;
        return (int)r;
    case GRID_OUTSIDE_MIRROR:
        r = ((x % (2 * n)) + 2 * n) % (2 * n); /* 0..n-1 forward, n..2n-1 backward */
        return (int)(r < n ? r : 2 * n - 1 - r);
    default:
        return -1;
    }
}

static const float *ref_voxel(const dense_ref *r, long long i, long long j, long long k)
{
    int x = ref_axis(i - r->origin[0], r->res[0], r->mode), y = ref_axis(j - r->origin[1], r->res[1], r->mode),
        z = ref_axis(k - r->origin[2], r->res[2], r->mode);
    if (x < 0 || y < 0 || z < 0)
        return r->background;
    return r->data + ((size_t)x + (size_t)r->res[0] * ((size_t)y + (size_t)r->res[1] * z)) * r->channels;
}

/* Trilinear at an index-space point, in double. */
static void ref_trilinear(const dense_ref *r, const double x[3], double *out)
{
    long long i0[3];
    double f[3];
    for (int a = 0; a < 3; a++) {
        double fl = floor(x[a]);
        i0[a] = (long long)fl;
        f[a] = x[a] - fl;
    }
    for (int c = 0; c < r->channels; c++)
        out[c] = 0.0;
    for (int n = 0; n < 8; n++) {
        int dx = n & 1, dy = (n >> 1) & 1, dz = n >> 2;
        double w = (dx ? f[0] : 1 - f[0]) * (dy ? f[1] : 1 - f[1]) * (dz ? f[2] : 1 - f[2]);
        const float *v = ref_voxel(r, i0[0] + dx, i0[1] + dy, i0[2] + dz);
        for (int c = 0; c < r->channels; c++)
            out[c] += w * v[c];
    }
}

/* index_to_world = T * R * S with its inverse built by hand (not by mat4_inverse). */
static void make_transform(mat4 *fwd, double inv[12], const double scale[3], double angle, const double shift[3])
{
    double cs = cos(angle), sn = sin(angle);
    double R[3][3] = {{cs, -sn, 0}, {sn, cs, 0}, {0, 0, 1}};
    *fwd = mat4_identity();
    for (int i = 0; i < 3; i++) {
        for (int j = 0; j < 3; j++)
            fwd->m[4 * i + j] = R[i][j] * scale[j];
        fwd->m[4 * i + 3] = shift[i];
    }
    /* inverse: S^-1 R^T (p - shift) */
    for (int i = 0; i < 3; i++) {
        double t = 0;
        for (int j = 0; j < 3; j++) {
            inv[4 * i + j] = R[j][i] / scale[i];
            t += R[j][i] * shift[j];
        }
        inv[4 * i + 3] = -t / scale[i];
    }
}

static void apply_inv(const double inv[12], vec3 p, double x[3])
{
    for (int i = 0; i < 3; i++)
        x[i] = inv[4 * i] * p.x + inv[4 * i + 1] * p.y + inv[4 * i + 2] * p.z + inv[4 * i + 3];
}

/* Random values with a background slab (x < 8, so whole bricks are empty). */
static float *make_data(const int res[3], int channels, const float *background)
{
    size_t n = (size_t)res[0] * res[1] * res[2];
    float *d = malloc(n * channels * sizeof *d);
    for (int k = 0; k < res[2]; k++)
        for (int j = 0; j < res[1]; j++)
            for (int i = 0; i < res[0]; i++)
                for (int c = 0; c < channels; c++)
                    d[(i + (size_t)res[0] * (j + (size_t)res[1] * k)) * channels + c] =
                        i < 8 ? background[c] : rng_float();
    return d;
}

TEST(grid_trilinear_matches_dense_reference)
{
    pbdr_context *ctx = test_context(0);
    const int res[3] = {21, 13, 17};
    const double scale[3] = {0.05, 0.08, 0.03}, shift[3] = {-0.4, 0.3, 0.1};
    for (int channels = 1; channels <= 3; channels += 2)
        for (int mi = 0; mi < 4; mi++) {
            grid_outside mode = all_modes[mi];
            float bg[3] = {0.f, 0.f, 0.f};
            if (mode == GRID_OUTSIDE_BACKGROUND)
                bg[0] = 0.25f, bg[1] = 0.5f, bg[2] = 0.75f;
            float *data = make_data(res, channels, bg);
            grid g;
            REQUIRE_OK(ctx, grid_create_dense(ctx, &g, res, channels, data, bg, mode));
            CHECK(g.brick_count < (size_t)g.bricks[0] * g.bricks[1] * g.bricks[2]);
            mat4 fwd;
            double inv[12];
            make_transform(&fwd, inv, scale, 0.3, shift);
            REQUIRE_OK(ctx, grid_set_transform(ctx, &g, &fwd));
            dense_ref r = {{res[0], res[1], res[2]}, channels, {0, 0, 0}, data, {bg[0], bg[1], bg[2]}, mode};
            double worst = 0;
            for (int n = 0; n < 100000; n++) {
                /* index coordinates in [-1.5 res, 2.5 res]: inside and well outside */
                vec3 xi = v3(rng_range(-1.5f, 2.5f) * res[0], rng_range(-1.5f, 2.5f) * res[1],
                             rng_range(-1.5f, 2.5f) * res[2]);
                if (n % 4 == 0) /* a quarter strictly near the extent, where the data is */
                    xi = v3(rng_range(-1.f, res[0]), rng_range(-1.f, res[1]), rng_range(-1.f, res[2]));
                vec3 p = mat4_point(&fwd, xi);
                double x[3], want[3];
                apply_inv(inv, p, x);
                ref_trilinear(&r, x, want);
                float got[3];
                grid_eval(&g, p, got);
                for (int c = 0; c < channels; c++)
                    worst = fmax(worst, fabs(got[c] - want[c]));
            }
            CHECK_MSG(worst < 2e-4, "%s, %d channels: worst |eval - reference| = %g", mode_name(mode), channels,
                      worst);
            grid_free(&g);
            free(data);
        }
    pbdr_context_release(ctx);
}

TEST(grid_nearest_matches_dense_reference)
{
    pbdr_context *ctx = test_context(0);
    const int res[3] = {19, 10, 12};
    for (int mi = 0; mi < 4; mi++) {
        grid_outside mode = all_modes[mi];
        float bg[3] = {0.5f, 0.f, 0.f};
        float *data = make_data(res, 3, bg);
        grid g;
        const float bg3[3] = {0.5f, 0.f, 0.f};
        REQUIRE_OK(ctx, grid_create_dense(ctx, &g, res, 3, data, bg3, mode));
        g.nearest = 1;
        mat4 fwd;
        double inv[12];
        const double scale[3] = {0.1, 0.2, 0.15}, shift[3] = {1, 2, 3};
        make_transform(&fwd, inv, scale, -0.7, shift);
        REQUIRE_OK(ctx, grid_set_transform(ctx, &g, &fwd));
        dense_ref r = {{res[0], res[1], res[2]}, 3, {0, 0, 0}, data, {bg3[0], bg3[1], bg3[2]}, mode};
        int bad = 0;
        for (int n = 0; n < 100000; n++) {
            vec3 p = mat4_point(&fwd, v3(rng_range(-2.f, 3.f) * res[0], rng_range(-2.f, 3.f) * res[1],
                                         rng_range(-2.f, 3.f) * res[2]));
            vec3 x = mat4_point(&g.world_to_index, p);
            const float *want = ref_voxel(&r, (long long)floorf(x.x + 0.5f), (long long)floorf(x.y + 0.5f),
                                          (long long)floorf(x.z + 0.5f));
            float got[3];
            grid_eval(&g, p, got);
            bad += memcmp(got, want, sizeof got) != 0;
            int64_t off[8];
            float w[8];
            CHECK(grid_eval_weights(&g, p, off, w) == 1);
            const float *via = off[0] < 0 ? g.background : g.brick_data + off[0];
            bad += memcmp(via, want, sizeof got) != 0 || w[0] != 1.f;
        }
        CHECK_MSG(bad == 0, "%s: %d nearest lookups differ from the reference", mode_name(mode), bad);
        grid_free(&g);
        free(data);
    }
    pbdr_context_release(ctx);
}

TEST(grid_sparse_storage)
{
    pbdr_context *ctx = test_context(0);
    const int res[3] = {200, 160, 120};
    size_t n = (size_t)res[0] * res[1] * res[2];
    float *data = calloc(n, sizeof *data);
    const float cx = 101.5f, cy = 80.2f, cz = 60.7f, radius = 6.f;
    int nonzero = 0;
    for (int k = 0; k < res[2]; k++)
        for (int j = 0; j < res[1]; j++)
            for (int i = 0; i < res[0]; i++) {
                float d2 = sqrf(i - cx) + sqrf(j - cy) + sqrf(k - cz);
                if (d2 < radius * radius) {
                    data[i + (size_t)res[0] * (j + (size_t)res[1] * k)] = 1.f + 0.01f * (float)(i + j + k);
                    nonzero++;
                }
            }
    /* Expected bricks, counted straight from the dense data. */
    int bx = (res[0] + 7) / 8, by = (res[1] + 7) / 8, bz = (res[2] + 7) / 8;
    char *touched = calloc((size_t)bx * by * bz, 1);
    for (int k = 0; k < res[2]; k++)
        for (int j = 0; j < res[1]; j++)
            for (int i = 0; i < res[0]; i++)
                if (data[i + (size_t)res[0] * (j + (size_t)res[1] * k)] != 0.f)
                    touched[i / 8 + bx * (j / 8 + by * (k / 8))] = 1;
    size_t expect = 0;
    for (int b = 0; b < bx * by * bz; b++)
        expect += touched[b];
    const float zero[3] = {0, 0, 0};
    grid g;
    REQUIRE_OK(ctx, grid_create_dense(ctx, &g, res, 1, data, zero, GRID_OUTSIDE_CLAMP));
    CHECK_MSG(g.brick_count == expect, "%zu bricks stored, %zu expected", g.brick_count, expect);
    CHECK_MSG(expect > 0 && expect <= 27, "a radius-6 blob should touch at most 27 bricks, got %zu", expect);
    CHECK_MSG(grid_memory_bytes(&g) < n * sizeof(float) / 50, "%zu bytes for %zu dense", grid_memory_bytes(&g),
              n * sizeof(float));
    CHECK(g.min_value == 0.f);
    CHECK_NEAR(g.max_value, 1.f + 0.01f * (101 + 80 + 60 + 6), 0.05);

    /* The same grid voxel by voxel through grid_set_voxel. */
    grid h;
    const int origin[3] = {0, 0, 0};
    REQUIRE_OK(ctx, grid_create_empty(ctx, &h, origin, res, 1, zero, GRID_OUTSIDE_CLAMP));
    CHECK(h.brick_count == 0 && h.min_value == 0.f && h.max_value == 0.f);
    uint64_t v0 = h.version;
    for (int k = 0; k < res[2]; k++)
        for (int j = 0; j < res[1]; j++)
            for (int i = 0; i < res[0]; i++) {
                const float *v = &data[i + (size_t)res[0] * (j + (size_t)res[1] * k)];
                if (*v != 0.f)
                    REQUIRE_OK(ctx, grid_set_voxel(ctx, &h, i, j, k, v));
            }
    CHECK(h.brick_count == expect);
    CHECK(h.version == v0 + (uint64_t)nonzero);
    CHECK(h.max_value == g.max_value && h.min_value == 0.f);
    int bad = 0;
    for (int s = 0; s < 200000; s++) {
        int i = (int)(test_rng_next() % 240) - 20, j = (int)(test_rng_next() % 200) - 20, k = (int)(test_rng_next() % 160) - 20;
        if (s % 2)
            i = 90 + (int)(test_rng_next() % 24), j = 70 + (int)(test_rng_next() % 22), k = 50 + (int)(test_rng_next() % 22);
        int ci = i < 0 ? 0 : (i >= res[0] ? res[0] - 1 : i), cj = j < 0 ? 0 : (j >= res[1] ? res[1] - 1 : j),
            ck = k < 0 ? 0 : (k >= res[2] ? res[2] - 1 : k);
        float want = data[ci + (size_t)res[0] * (cj + (size_t)res[1] * ck)], a, b;
        grid_voxel(&g, i, j, k, &a);
        grid_voxel(&h, i, j, k, &b);
        bad += a != want || b != want;
    }
    CHECK_MSG(bad == 0, "%d voxels differ", bad);
    /* Out-of-extent writes are refused. */
    float one = 1.f;
    CHECK(grid_set_voxel(ctx, &h, -1, 0, 0, &one) == PBDR_ERROR_INVALID_ARGUMENT);
    CHECK(grid_set_voxel(ctx, &h, 0, 0, res[2], &one) == PBDR_ERROR_INVALID_ARGUMENT);
    float nan = NAN;
    CHECK(grid_set_voxel(ctx, &h, 0, 0, 0, &nan) == PBDR_ERROR_NUMERIC);
    grid_free(&g);
    grid_free(&h);
    free(touched);
    free(data);
    pbdr_context_release(ctx);
}

/* grid_fill_box (with grid_reserve_bricks) stores exactly what setting each
 * voxel of the box one by one stores: same values everywhere, same bricks,
 * same value range; boxes off the brick lattice, 3 channels, overlaps. */
TEST(grid_fill_box_matches_voxel_writes)
{
    pbdr_context *ctx = test_context(1);
    const int origin[3] = {-13, 5, 2}, res[3] = {37, 21, 30};
    const float bg[3] = {0.25f, -1.f, 2.f};
    grid a, b;
    REQUIRE_OK(ctx, grid_create_empty(ctx, &a, origin, res, 3, bg, GRID_OUTSIDE_BACKGROUND));
    REQUIRE_OK(ctx, grid_create_empty(ctx, &b, origin, res, 3, bg, GRID_OUTSIDE_BACKGROUND));
    REQUIRE_OK(ctx, grid_reserve_bricks(ctx, &b, 40));
    uint32_t seed = 12345;
    for (int box = 0; box < 12; box++) {
        int lo[3], hi[3];
        for (int ax = 0; ax < 3; ax++) {
            seed = seed * 1664525u + 1013904223u;
            int x0 = (int)(seed >> 8) % res[ax];
            seed = seed * 1664525u + 1013904223u;
            int x1 = x0 + (int)(seed >> 8) % (res[ax] - x0);
            lo[ax] = origin[ax] + x0, hi[ax] = origin[ax] + x1;
        }
        const float v[3] = {(float)box, 0.5f * (float)box - 3.f, 1.f / (1.f + (float)box)};
        for (int k = lo[2]; k <= hi[2]; k++)
            for (int j = lo[1]; j <= hi[1]; j++)
                for (int i = lo[0]; i <= hi[0]; i++)
                    REQUIRE_OK(ctx, grid_set_voxel(ctx, &a, i, j, k, v));
        REQUIRE_OK(ctx, grid_fill_box(ctx, &b, lo, hi, v));
    }
    int differ = 0;
    for (int k = origin[2] - 1; k <= origin[2] + res[2]; k++)
        for (int j = origin[1] - 1; j <= origin[1] + res[1]; j++)
            for (int i = origin[0] - 1; i <= origin[0] + res[0]; i++) {
                float va[3], vb[3];
                grid_voxel(&a, i, j, k, va);
                grid_voxel(&b, i, j, k, vb);
                differ += memcmp(va, vb, sizeof va) != 0;
            }
    CHECK_MSG(differ == 0, "%d voxels differ", differ);
    CHECK_MSG(a.brick_count == b.brick_count, "%zu bricks by voxels, %zu by boxes", a.brick_count, b.brick_count);
    CHECK(a.min_value == b.min_value && a.max_value == b.max_value);
    /* Outside the extent, and non-finite values, are refused. */
    const int out_lo[3] = {origin[0] - 1, origin[1], origin[2]}, in_hi[3] = {origin[0] + 2, origin[1], origin[2]};
    const float nan3[3] = {0.f, NAN, 0.f};
    CHECK(grid_fill_box(ctx, &b, out_lo, in_hi, bg) == PBDR_ERROR_INVALID_ARGUMENT);
    CHECK(grid_fill_box(ctx, &b, origin, in_hi, nan3) == PBDR_ERROR_NUMERIC);
    grid_free(&a);
    grid_free(&b);
    pbdr_context_release(ctx);
}

TEST(grid_value_range)
{
    pbdr_context *ctx = test_context(0);
    const int res[3] = {16, 8, 8}; /* two bricks */
    float data[16 * 8 * 8];
    for (int v = 0; v < 16 * 8 * 8; v++)
        data[v] = (v % 16) < 8 ? 2.f : 3.f + (float)(v % 5); /* brick 0 all 2, brick 1 in [3, 7] */
    const float bg2[3] = {2.f, 0, 0}, bg0[3] = {0, 0, 0}, bg9[3] = {9.f, 0, 0};
    grid g;
    REQUIRE_OK(ctx, grid_create_dense(ctx, &g, res, 1, data, bg2, GRID_OUTSIDE_CLAMP));
    CHECK(g.brick_count == 1 && g.min_value == 2.f && g.max_value == 7.f);
    grid_free(&g);
    REQUIRE_OK(ctx, grid_create_dense(ctx, &g, res, 1, data, bg0, GRID_OUTSIDE_CLAMP));
    CHECK(g.brick_count == 2 && g.min_value == 2.f && g.max_value == 7.f);
    grid_free(&g);
    REQUIRE_OK(ctx, grid_create_dense(ctx, &g, res, 1, data, bg9, GRID_OUTSIDE_BACKGROUND));
    CHECK(g.brick_count == 2 && g.min_value == 2.f && g.max_value == 9.f);
    grid_free(&g);
    /* Negative values are legal at this level. */
    data[5] = -4.f;
    REQUIRE_OK(ctx, grid_create_dense(ctx, &g, res, 1, data, bg2, GRID_OUTSIDE_CLAMP));
    CHECK(g.brick_count == 2 && g.min_value == -4.f);
    grid_free(&g);
    pbdr_context_release(ctx);
}

TEST(grid_create_rejects_bad_input)
{
    pbdr_context *ctx = test_context(0);
    float small[27];
    for (int v = 0; v < 27; v++)
        small[v] = 1.f;
    const float zero[3] = {0, 0, 0};
    grid g;
    struct { int res[3]; int channels; pbdr_status want; } cases[] = {
        {{0, 3, 3}, 1, PBDR_ERROR_INVALID_ARGUMENT},
        {{3, -1, 3}, 1, PBDR_ERROR_INVALID_ARGUMENT},
        {{8193, 1, 1}, 1, PBDR_ERROR_LIMIT},
        {{8192, 8192, 64}, 1, PBDR_ERROR_LIMIT}, /* 2^32 voxels: fails before touching data */
        {{3, 3, 3}, 2, PBDR_ERROR_INVALID_ARGUMENT},
    };
    for (size_t c = 0; c < sizeof cases / sizeof cases[0]; c++) {
        pbdr_status st = grid_create_dense(ctx, &g, cases[c].res, cases[c].channels, small, zero, GRID_OUTSIDE_CLAMP);
        CHECK_MSG(st == cases[c].want, "case %zu: %s (%s)", c, pbdr_status_string(st), pbdr_last_error(ctx));
        CHECK(strlen(pbdr_last_error(ctx)) > 0);
        CHECK(g.brick_index == NULL && g.brick_data == NULL);
    }
    const int r3[3] = {3, 3, 3};
    small[13] = NAN;
    CHECK(grid_create_dense(ctx, &g, r3, 1, small, zero, GRID_OUTSIDE_CLAMP) == PBDR_ERROR_NUMERIC);
    CHECK_MSG(strstr(pbdr_last_error(ctx), "(1, 1, 1)") != NULL, "%s", pbdr_last_error(ctx));
    small[13] = INFINITY;
    CHECK(grid_create_dense(ctx, &g, r3, 1, small, zero, GRID_OUTSIDE_CLAMP) == PBDR_ERROR_NUMERIC);
    small[13] = 1.f;
    const float bad_bg[3] = {NAN, 0, 0};
    CHECK(grid_create_dense(ctx, &g, r3, 1, small, bad_bg, GRID_OUTSIDE_CLAMP) == PBDR_ERROR_NUMERIC);
    REQUIRE_OK(ctx, grid_create_dense(ctx, &g, r3, 1, small, zero, GRID_OUTSIDE_CLAMP));
    mat4 singular = mat4_identity();
    singular.m[10] = 0;
    CHECK(grid_set_transform(ctx, &g, &singular) == PBDR_ERROR_INVALID_ARGUMENT);
    grid_free(&g);
    pbdr_context_release(ctx);
}

TEST(grid_eval_weights_reproduce_eval)
{
    pbdr_context *ctx = test_context(0);
    const int res[3] = {18, 11, 9};
    for (int channels = 1; channels <= 3; channels += 2)
        for (int mi = 0; mi < 4; mi++) {
            grid_outside mode = all_modes[mi];
            float bg[3] = {0.f, 0.f, 0.f};
            if (mode == GRID_OUTSIDE_BACKGROUND)
                bg[0] = 0.3f, bg[1] = 0.6f, bg[2] = 0.9f;
            float *data = make_data(res, channels, bg);
            grid g;
            REQUIRE_OK(ctx, grid_create_dense(ctx, &g, res, channels, data, bg, mode));
            mat4 fwd;
            double inv[12];
            const double scale[3] = {0.1, 0.1, 0.2}, shift[3] = {0, 0, 0};
            make_transform(&fwd, inv, scale, 0.2, shift);
            REQUIRE_OK(ctx, grid_set_transform(ctx, &g, &fwd));
            double worst = 0, worst_w = 0;
            int bad_offsets = 0;
            for (int n = 0; n < 100000; n++) {
                vec3 xi = v3(rng_range(-0.5f, 1.5f) * res[0], rng_range(-0.5f, 1.5f) * res[1],
                             rng_range(-0.5f, 1.5f) * res[2]);
                vec3 p = mat4_point(&fwd, xi);
                int64_t off[8];
                float w[8], ev[3];
                CHECK(grid_eval_weights(&g, p, off, w) == 8);
                grid_eval(&g, p, ev);
                double sum[3] = {0, 0, 0}, wsum = 0;
                vec3 x = mat4_point(&g.world_to_index, p);
                for (int e = 0; e < 8; e++) {
                    const float *v = off[e] < 0 ? g.background : g.brick_data + off[e];
                    for (int c = 0; c < channels; c++)
                        sum[c] += w[e] * v[c];
                    wsum += w[e];
                    /* the offset is the one grid_voxel_offset resolves for that corner */
                    int i = (int)floorf(x.x) + (e & 1), j = (int)floorf(x.y) + ((e >> 1) & 1),
                        k = (int)floorf(x.z) + (e >> 2);
                    bad_offsets += grid_voxel_offset(&g, i, j, k) != off[e];
                    if (mode != GRID_OUTSIDE_BACKGROUND && off[e] < 0) {
                        /* clamp/repeat/mirror only read background from empty bricks */
                        float want[3];
                        grid_voxel(&g, i, j, k, want);
                        bad_offsets += memcmp(want, bg, channels * sizeof(float)) != 0;
                    }
                }
                for (int c = 0; c < channels; c++)
                    worst = fmax(worst, fabs(sum[c] - ev[c]));
                worst_w = fmax(worst_w, fabs(wsum - 1));
            }
            CHECK_MSG(worst < 1e-5, "%s: sum w v differs from eval by %g", mode_name(mode), worst);
            CHECK_MSG(worst_w < 1e-6, "%s: weights sum to 1 +- %g", mode_name(mode), worst_w);
            CHECK_MSG(bad_offsets == 0, "%s: %d offsets differ", mode_name(mode), bad_offsets);
            /* clamp: far outside still reaches a stored edge voxel */
            if (mode == GRID_OUTSIDE_CLAMP) {
                int64_t off[8];
                float w[8];
                grid_eval_weights(&g, mat4_point(&fwd, v3(100.f, 5.f, 4.f)), off, w);
                for (int e = 0; e < 8; e++)
                    CHECK(off[e] >= 0);
            }
            if (mode == GRID_OUTSIDE_BACKGROUND) {
                int64_t off[8];
                float w[8];
                grid_eval_weights(&g, mat4_point(&fwd, v3(100.f, 5.f, 4.f)), off, w);
                for (int e = 0; e < 8; e++)
                    CHECK(off[e] == -1);
            }
            grid_free(&g);
            free(data);
        }
    pbdr_context_release(ctx);
}

/* ------------------------------------------------------ majorants */

/* Noise in [0, 1), background slabs (empty bricks) and a few huge spikes. */
static float *spiky_data(const int res[3], int channels, float background)
{
    size_t n = (size_t)res[0] * res[1] * res[2];
    float *d = malloc(n * channels * sizeof *d);
    for (size_t v = 0; v < n * channels; v++)
        d[v] = rng_float();
    for (int k = 0; k < res[2]; k++)
        for (int j = 0; j < res[1]; j++)
            for (int i = 0; i < res[0]; i++)
                if (i < 16 || k >= res[2] - 8)
                    for (int c = 0; c < channels; c++)
                        d[(i + (size_t)res[0] * (j + (size_t)res[1] * k)) * channels + c] = background;
    for (int s = 0; s < 6; s++) {
        size_t v = 16 + test_rng_next() % (n - 16);
        d[v * channels + (size_t)(test_rng_next() % channels)] = 500.f + 1000.f * rng_float();
    }
    /* one spike on the edge voxel (x = 0 is background: use the x = res-1 face) */
    d[((size_t)res[0] - 1 + (size_t)res[0] * 3) * channels] = 2000.f;
    return d;
}

TEST(grid_majorant_cells_match_brute_force)
{
    pbdr_context *ctx = test_context(0);
    const int shapes[][3] = {{1, 1, 1}, {2, 3, 1}, {7, 9, 5}, {17, 8, 13}};
    const int sizes[] = {1, 2, 3, 4, 5, 16};
    const float scale = 1.7f;
    for (size_t si = 0; si < sizeof shapes / sizeof shapes[0]; si++)
        for (int mi = 0; mi < 4; mi++)
            for (int channels = 1; channels <= 3; channels += 2) {
                grid_outside mode = all_modes[mi];
                const float bg[3] = {0.1f, 0.2f, 0.05f};
                size_t n = (size_t)shapes[si][0] * shapes[si][1] * shapes[si][2] * channels;
                float *data = malloc(n * sizeof *data);
                for (size_t v = 0; v < n; v++)
                    data[v] = rng_float() < 0.8f ? bg[v % channels] : rng_float();
                grid g;
                REQUIRE_OK(ctx, grid_create_dense(ctx, &g, shapes[si], channels, data, bg, mode));
                dense_ref r = {{shapes[si][0], shapes[si][1], shapes[si][2]}, channels, {0, 0, 0}, data,
                               {bg[0], bg[1], bg[2]}, mode};
                for (size_t ci = 0; ci < sizeof sizes / sizeof sizes[0]; ci++) {
                    int cs = sizes[ci];
                    majorant_grid m;
                    REQUIRE_OK(ctx, majorant_grid_build(ctx, &m, &g, cs, scale));
                    int bad = 0;
                    float all = -INFINITY;
                    for (int cz = 0; cz < m.res[2]; cz++)
                        for (int cy = 0; cy < m.res[1]; cy++)
                            for (int cx = 0; cx < m.res[0]; cx++) {
                                /* cell [lo, hi] reads lo - 1 .. hi + 2 (one voxel of slack per side) */
                                int lo[3] = {m.origin[0] + cx * cs, m.origin[1] + cy * cs, m.origin[2] + cz * cs};
                                float want = -INFINITY;
                                for (int k = lo[2] - 1; k <= lo[2] + cs + 1; k++)
                                    for (int j = lo[1] - 1; j <= lo[1] + cs + 1; j++)
                                        for (int i = lo[0] - 1; i <= lo[0] + cs + 1; i++) {
                                            const float *v = ref_voxel(&r, i, j, k);
                                            for (int c = 0; c < channels; c++)
                                                want = fmaxf(want, v[c]);
                                        }
                                all = fmaxf(all, want);
                                float got = m.max[cx + m.res[0] * (cy + m.res[1] * cz)];
                                bad += !(got >= scale * want && got <= scale * want * (1 + 1e-6f));
                            }
                    CHECK_MSG(bad == 0, "res %d %d %d, %s, %d ch, cells of %d: %d cells wrong", shapes[si][0],
                              shapes[si][1], shapes[si][2], mode_name(mode), channels, cs, bad);
                    float want_out = mode == GRID_OUTSIDE_BACKGROUND ? fmaxf(bg[0], channels == 3 ? 0.2f : bg[0])
                                                                     : all;
                    CHECK_MSG(m.outside >= scale * want_out && m.outside <= scale * want_out * (1 + 1e-6f),
                              "outside %g, want %g", m.outside, scale * want_out);
                    CHECK(m.version == g.version);
                    majorant_grid_free(&m);
                }
                grid_free(&g);
                free(data);
            }
    pbdr_context_release(ctx);
}

/* Walks one ray and checks that the segments tile [tmin, tmax]. Calls
 * visit(segment) for each. Returns the number of segments. */
typedef struct segment_check { int count, gaps, empty; double length; float first_t0, last_t1; } segment_check;

static void walk_ray(const majorant_grid *m, vec3 o, vec3 d, float tmin, float tmax, segment_check *sc,
                     void (*visit)(void *, vec3, vec3, float, float, float), void *user)
{
    majorant_iter it;
    majorant_iter_begin(&it, m, o, d, tmin, tmax);
    float t0, t1, maj, prev = tmin;
    memset(sc, 0, sizeof *sc);
    sc->first_t0 = NAN;
    sc->last_t1 = tmin;
    while (majorant_iter_next(&it, &t0, &t1, &maj)) {
        if (sc->count == 0)
            sc->first_t0 = t0;
        sc->gaps += t0 != prev;
        sc->empty += !(t1 > t0);
        if (isfinite(t1))
            sc->length += (double)t1 - t0;
        prev = t1;
        sc->last_t1 = t1;
        if (visit)
            visit(user, o, d, t0, t1, maj);
        if (++sc->count > 100000)
            break;
    }
}

typedef struct bound_check {
    const grid *g;
    float scale;
    long long points, violations, low_majorant_segments, segments;
    double worst_excess;
    int channels;
} bound_check;

static void check_segment_bound(void *user, vec3 o, vec3 d, float t0, float t1, float maj)
{
    bound_check *bc = user;
    bc->segments++;
    bc->low_majorant_segments += maj < bc->scale * 1.01f;
    for (int s = 0; s < 8; s++) {
        float t = isfinite(t1) ? t0 + (t1 - t0) * rng_float() : t0 - logf(1.f - rng_float()) * 2.f;
        if (s == 0)
            t = t0; /* segment starts: points on cell faces */
        vec3 p = vmadd(o, d, t);
        float v[3];
        grid_eval(bc->g, p, v);
        float density = v[0];
        for (int c = 1; c < bc->channels; c++)
            density = fmaxf(density, v[c]);
        density *= bc->scale;
        bc->points++;
        if (!(maj >= density)) {
            bc->violations++;
            bc->worst_excess = fmax(bc->worst_excess, density - maj);
        }
    }
}

TEST(grid_majorant_bounds_trilinear_along_dda)
{
    pbdr_context *ctx = test_context(0);
    const int res[3] = {48, 40, 36};
    const int sizes[3] = {4, 8, 16};
    const float scale = 3.5f;
    long long total_points = 0;
    for (int ci = 0; ci < 3; ci++) {
        long long points_this_size = 0;
        for (int mi = 0; mi < 4; mi++) {
            grid_outside mode = all_modes[mi];
            int channels = mi == 2 ? 3 : 1;
            const float bg[3] = {mode == GRID_OUTSIDE_BACKGROUND ? 0.5f : 0.f, 0.f, 0.f};
            float *data = spiky_data(res, channels, bg[0]);
            grid g;
            REQUIRE_OK(ctx, grid_create_dense(ctx, &g, res, channels, data, bg, mode));
            CHECK(g.brick_count < (size_t)g.bricks[0] * g.bricks[1] * g.bricks[2]);
            /* a rotated, anisotropic box around the origin: world extent about 2 x 1.6 x 1.4 */
            mat4 fwd;
            double inv[12];
            const double sc[3] = {2.0 / res[0], 1.6 / res[1], 1.4 / res[2]}, shift[3] = {-1.0, -0.8, -0.7};
            make_transform(&fwd, inv, sc, 0.4, shift);
            REQUIRE_OK(ctx, grid_set_transform(ctx, &g, &fwd));
            majorant_grid m;
            REQUIRE_OK(ctx, majorant_grid_build(ctx, &m, &g, sizes[ci], scale));
            bound_check bc = {&g, scale, 0, 0, 0, 0, 0, channels};
            int tiling_bad = 0;
            while (bc.points < 260000) {
                vec3 o = v3(rng_range(-2.f, 2.f), rng_range(-2.f, 2.f), rng_range(-2.f, 2.f));
                vec3 d = rng_direction();
                float tmin = rng_float() < 0.5f ? 0.f : rng_range(0.f, 1.f);
                float tmax = rng_float() < 0.3f ? INFINITY : tmin + rng_range(0.f, 5.f);
                segment_check s;
                walk_ray(&m, o, d, tmin, tmax, &s, check_segment_bound, &bc);
                tiling_bad += s.gaps || s.empty || s.last_t1 != tmax || (s.count && s.first_t0 != tmin);
            }
            CHECK_MSG(bc.violations == 0, "cells of %d, %s: %lld of %lld points above the majorant (by up to %g)",
                      sizes[ci], mode_name(mode), bc.violations, bc.points, bc.worst_excess);
            CHECK(tiling_bad == 0);
            /* Not one global maximum: most segments see only the noise. */
            CHECK_MSG(bc.low_majorant_segments * 50 > bc.segments, "cells of %d: only %lld of %lld segments below 1.01",
                      sizes[ci], bc.low_majorant_segments, bc.segments);
            points_this_size += bc.points;
            majorant_grid_free(&m);
            grid_free(&g);
            free(data);
        }
        CHECK(points_this_size >= 1000000);
        total_points += points_this_size;
    }
    printf("    %lld points checked against their cell majorant\n", total_points);
    pbdr_context_release(ctx);
}

/* The cell the DDA claims for a segment is the cell of its midpoint. */
typedef struct cell_check { const majorant_grid *m; long long checked, wrong; } cell_check;

static void check_segment_cell(void *user, vec3 o, vec3 d, float t0, float t1, float maj)
{
    cell_check *cc = user;
    const majorant_grid *m = cc->m;
    if (!isfinite(t1))
        t1 = t0 + 1000.f;
    vec3 x = mat4_point(&m->world_to_index, vmadd(o, d, 0.5f * (t0 + t1)));
    float xs[3] = {x.x, x.y, x.z};
    int cell[3], outside = 0;
    for (int a = 0; a < 3; a++) {
        float u = (xs[a] - m->origin[a]) / m->cell_size;
        if (fabsf(u - roundf(u)) < 1e-3f)
            return; /* on a face: either answer is right */
        cell[a] = (int)floorf(u);
        outside |= cell[a] < 0 || cell[a] >= m->res[a];
    }
    float want = outside ? m->outside : m->max[cell[0] + m->res[0] * (cell[1] + m->res[1] * cell[2])];
    cc->checked++;
    cc->wrong += maj != want;
}

TEST(grid_dda_tiles_rays)
{
    pbdr_context *ctx = test_context(0);
    const int res[3] = {30, 20, 10};
    float *data = malloc(sizeof(float) * 30 * 20 * 10);
    for (int v = 0; v < 30 * 20 * 10; v++)
        data[v] = (float)v; /* distinct cell maxima */
    const float zero[3] = {0, 0, 0};
    grid g;
    REQUIRE_OK(ctx, grid_create_dense(ctx, &g, res, 1, data, zero, GRID_OUTSIDE_BACKGROUND));
    majorant_grid m;
    REQUIRE_OK(ctx, majorant_grid_build(ctx, &m, &g, 4, 1.f));
    /* identity transform: cell faces at index -2 + 4 k; the cell box is [-2, 34) x [-2, 22) x [-2, 14) */
    CHECK(m.origin[0] == -2 && m.res[0] * 4 - 2 >= res[0] + 1);
    struct { vec3 o, d; float tmin, tmax; int min_segments; } rays[] = {
        {{-10, 1, 1}, {1, 0, 0}, 0, INFINITY, 11},       /* axis-aligned through the whole box */
        {{-10, 1, 1}, {1, 0, 0}, 0, 100, 11},
        {{40, 1, 1}, {-1, 0, 0}, 0, INFINITY, 11},
        {{2, 2, 2}, {1, 0, 0}, 0, INFINITY, 2},          /* starting on a cell corner */
        {{2, 2, 2}, {-1, 0, 0}, 0, INFINITY, 2},
        {{2, 2, 2}, {0.57735027f, 0.57735027f, 0.57735027f}, 0, INFINITY, 2},
        {{2, 2, 2}, {-0.57735027f, -0.57735027f, -0.57735027f}, 0, INFINITY, 2},
        {{-2, 5, 5}, {1, 0, 0}, 0, INFINITY, 2},         /* on the box face, entering */
        {{-2, 5, 5}, {-1, 0, 0}, 0, INFINITY, 1},        /* on the box face, leaving */
        {{-2, 5, 5}, {0, 1, 0}, 0, INFINITY, 1},         /* sliding along the box face */
        {{34, 5, 5}, {0, 0, 1}, 0, INFINITY, 1},         /* sliding along the far face */
        {{-10, -10, 5}, {-1, 0, 0}, 0, INFINITY, 1},     /* misses */
        {{-10, -10, 5}, {0, 1, 0}, 0, 3, 1},             /* misses within [tmin, tmax] */
        {{-10, 50, 5}, {0.6f, 0.8f, 0}, 0, INFINITY, 1}, /* passes by a corner */
        {{10, 10, 5}, {0, 0, 1}, 3, 7, 1},               /* tmin > 0, inside */
        {{10, 10, 5}, {0, 0, 1}, -30, 30, 5},            /* negative tmin */
        {{10, 10, 5}, {0.6f, 0, 0.8f}, 0, 0, 0},         /* empty interval */
        {{10.5f, 10.5f, 5.5f}, {0, 1, 0}, 1e-7f, 1e30f, 4},
    };
    cell_check cc = {&m, 0, 0};
    for (size_t r = 0; r < sizeof rays / sizeof rays[0]; r++) {
        segment_check s;
        walk_ray(&m, rays[r].o, rays[r].d, rays[r].tmin, rays[r].tmax, &s, check_segment_cell, &cc);
        CHECK_MSG(s.count >= rays[r].min_segments && s.count < 200, "ray %zu: %d segments", r, s.count);
        CHECK_MSG(s.gaps == 0 && s.empty == 0, "ray %zu: %d gaps, %d empty", r, s.gaps, s.empty);
        if (s.count) {
            CHECK_MSG(s.first_t0 == rays[r].tmin && s.last_t1 == rays[r].tmax, "ray %zu: [%g, %g]", r, s.first_t0,
                      s.last_t1);
            if (isfinite(rays[r].tmax))
                CHECK_NEAR(s.length, (double)rays[r].tmax - rays[r].tmin, 1e-5 * (rays[r].tmax - rays[r].tmin));
        }
    }
    /* The axis-aligned ray sees exactly the 9 cells plus 2 outside pieces. */
    segment_check s;
    walk_ray(&m, v3(-10, 1, 1), v3(1, 0, 0), 0, INFINITY, &s, NULL, NULL);
    CHECK_MSG(s.count == m.res[0] + 2, "%d segments, %d cells", s.count, m.res[0]);
    /* Many random rays, from inside and outside, with a scaled and rotated transform too. */
    for (int pass = 0; pass < 2; pass++) {
        if (pass == 1) {
            mat4 fwd;
            double inv[12];
            const double sc[3] = {0.1, 0.05, 0.2}, shift[3] = {1, -1, 0.5};
            make_transform(&fwd, inv, sc, 1.1, shift);
            REQUIRE_OK(ctx, grid_set_transform(ctx, &g, &fwd));
            majorant_grid_free(&m);
            REQUIRE_OK(ctx, majorant_grid_build(ctx, &m, &g, 4, 1.f));
            cc.m = &m;
        }
        int bad = 0;
        for (int r = 0; r < 50000; r++) {
            vec3 c = mat4_point(&g.index_to_world, v3(15, 10, 5));
            float extent = pass ? 3.f : 40.f;
            vec3 o = vadd(c, v3(rng_range(-extent, extent), rng_range(-extent, extent), rng_range(-extent, extent)));
            vec3 d = rng_direction();
            if (r % 5 == 0) { /* axis-aligned */
                d = v3(0, 0, 0);
                float sgn = rng_float() < 0.5f ? -1.f : 1.f;
                if (r % 3 == 0) d.x = sgn; else if (r % 3 == 1) d.y = sgn; else d.z = sgn;
                if (pass == 0) /* and on cell faces */
                    o = v3(-2.f + 4.f * (float)(test_rng_next() % 12), -2.f + 4.f * (float)(test_rng_next() % 8), o.z);
            }
            float tmin = rng_float() < 0.5f ? 0.f : rng_range(-5.f, 5.f);
            float tmax = rng_float() < 0.3f ? INFINITY : tmin + rng_range(0.f, 2.f * extent);
            walk_ray(&m, o, d, tmin, tmax, &s, check_segment_cell, &cc);
            bad += s.count == 0 || s.count > 300 || s.gaps || s.empty || s.first_t0 != tmin || s.last_t1 != tmax;
            if (isfinite(tmax) && fabs(s.length - ((double)tmax - tmin)) > 1e-4 * (tmax - tmin) + 1e-6)
                bad++;
        }
        CHECK_MSG(bad == 0, "pass %d: %d rays with bad tiling", pass, bad);
    }
    CHECK_MSG(cc.wrong == 0 && cc.checked > 100000, "%lld of %lld segments name the wrong cell", cc.wrong,
              cc.checked);
    majorant_grid_free(&m);
    grid_free(&g);
    free(data);
    pbdr_context_release(ctx);
}

/* ---------------------------------------------------------- .vol */

static void put_le32(unsigned char *b, uint32_t u)
{
    for (int i = 0; i < 4; i++)
        b[i] = (unsigned char)(u >> (8 * i));
}

/* A .vol file written byte by byte, independently of media/vol_io.c. */
static void write_vol(const char *path, const char *magic, int version, int encoding, const int res[3], int channels,
                      const float *data, size_t values, size_t cut)
{
    size_t size = 48 + values * 4;
    unsigned char *b = calloc(size, 1);
    memcpy(b, magic, 3);
    b[3] = (unsigned char)version;
    put_le32(b + 4, (uint32_t)encoding);
    for (int a = 0; a < 3; a++)
        put_le32(b + 8 + 4 * a, (uint32_t)res[a]);
    put_le32(b + 20, (uint32_t)channels);
    const float box[6] = {-1.f, -2.f, -3.f, 1.f, 2.5f, 3.f};
    for (int e = 0; e < 6; e++) {
        uint32_t u;
        memcpy(&u, &box[e], 4);
        put_le32(b + 24 + 4 * e, u);
    }
    for (size_t v = 0; v < values; v++) {
        uint32_t u;
        memcpy(&u, &data[v], 4);
        put_le32(b + 48 + 4 * v, u);
    }
    FILE *fp = fopen(path, "wb");
    fwrite(b, 1, size > cut ? size - cut : 0, fp);
    fclose(fp);
    free(b);
}

static unsigned char *slurp(const char *path, size_t *size)
{
    FILE *fp = fopen(path, "rb");
    if (!fp)
        return NULL;
    fseek(fp, 0, SEEK_END);
    *size = (size_t)ftell(fp);
    fseek(fp, 0, SEEK_SET);
    unsigned char *b = malloc(*size ? *size : 1);
    if (fread(b, 1, *size, fp) != *size)
        *size = 0;
    fclose(fp);
    return b;
}

TEST(grid_vol_round_trip)
{
    pbdr_context *ctx = test_context(0);
    for (int channels = 1; channels <= 3; channels += 2) {
        const int res[3] = {13, 9, 20};
        size_t values = (size_t)res[0] * res[1] * res[2] * channels;
        float *data = malloc(values * sizeof *data);
        for (size_t v = 0; v < values; v++)
            data[v] = rng_float() < 0.5f ? 0.f : rng_range(-1.f, 10.f); /* negatives are allowed here */
        const char *a = test_path("a.vol"), *b = test_path("b.vol");
        write_vol(a, "VOL", 3, 1, res, channels, data, values, 0);
        grid g, h;
        vec3 lo, hi, lo2, hi2;
        REQUIRE_OK(ctx, grid_load_vol(ctx, a, &g, &lo, &hi));
        CHECK(g.channels == channels && g.res[0] == 13 && g.res[1] == 9 && g.res[2] == 20);
        CHECK(g.outside == GRID_OUTSIDE_CLAMP && g.background[0] == 0.f);
        CHECK(lo.x == -1.f && lo.y == -2.f && lo.z == -3.f && hi.x == 1.f && hi.y == 2.5f && hi.z == 3.f);
        int bad = 0;
        for (int k = 0; k < res[2]; k++)
            for (int j = 0; j < res[1]; j++)
                for (int i = 0; i < res[0]; i++) {
                    float v[3];
                    grid_voxel(&g, i, j, k, v);
                    bad += memcmp(v, data + (i + (size_t)res[0] * (j + (size_t)res[1] * k)) * channels,
                                  channels * sizeof(float)) != 0;
                }
        CHECK_MSG(bad == 0, "%d voxels differ from the file", bad);
        /* voxel centres at (i + 0.5) / res of the unit cube */
        vec3 c = mat4_point(&g.index_to_world, v3(0, 4, 19));
        CHECK_NEAR(c.x, 0.5 / 13, 1e-7);
        CHECK_NEAR(c.y, 4.5 / 9, 1e-7);
        CHECK_NEAR(c.z, 19.5 / 20, 1e-7);
        vec3 back = mat4_point(&g.world_to_index, v3(1.f, 1.f, 0.f));
        CHECK_NEAR(back.x, 12.5, 1e-5);
        CHECK_NEAR(back.z, -0.5, 1e-5);

        REQUIRE_OK(ctx, grid_save_vol(ctx, b, &g, lo, hi));
        REQUIRE_OK(ctx, grid_load_vol(ctx, b, &h, &lo2, &hi2));
        CHECK(memcmp(&g.index_to_world, &h.index_to_world, sizeof(mat4)) == 0);
        CHECK(memcmp(&g.world_to_index, &h.world_to_index, sizeof(mat4)) == 0);
        CHECK(memcmp(&lo, &lo2, sizeof lo) == 0 && memcmp(&hi, &hi2, sizeof hi) == 0);
        CHECK(g.brick_count == h.brick_count && g.min_value == h.min_value && g.max_value == h.max_value);
        bad = 0;
        for (int k = -1; k <= res[2]; k++)
            for (int j = -1; j <= res[1]; j++)
                for (int i = -1; i <= res[0]; i++) {
                    float u[3], v[3];
                    grid_voxel(&g, i, j, k, u);
                    grid_voxel(&h, i, j, k, v);
                    bad += memcmp(u, v, channels * sizeof(float)) != 0;
                }
        CHECK_MSG(bad == 0, "%d voxels differ after the round trip", bad);
        /* Byte for byte the file the test wrote. */
        size_t sa = 0, sb = 0;
        unsigned char *fa = slurp(a, &sa), *fb = slurp(b, &sb);
        CHECK(sa == sb && sa == 48 + values * 4 && memcmp(fa, fb, sa) == 0);
        free(fa);
        free(fb);
        grid_free(&g);
        grid_free(&h);
        free(data);
    }
    pbdr_context_release(ctx);
}

TEST(grid_vol_bad_inputs)
{
    pbdr_context *ctx = test_context(0);
    const int res[3] = {4, 3, 2}, zero_res[3] = {0, 3, 2}, neg_res[3] = {4, -3, 2}, huge[3] = {100000, 100000, 100000};
    float data[24 * 3];
    for (int v = 0; v < 24 * 3; v++)
        data[v] = 0.5f;
    float nan_data[24], inf_data[24];
    memcpy(nan_data, data, sizeof nan_data);
    memcpy(inf_data, data, sizeof inf_data);
    nan_data[17] = NAN;
    inf_data[3] = -INFINITY;
    struct { const char *name, *magic; int version, encoding; const int *res; int channels; const float *data;
             size_t values, cut; pbdr_status want; } cases[] = {
        {"truncated.vol", "VOL", 3, 1, res, 1, data, 24, 4, PBDR_ERROR_PARSE},
        {"truncated_header.vol", "VOL", 3, 1, res, 1, data, 0, 30, PBDR_ERROR_PARSE},
        {"magic.vol", "VOX", 3, 1, res, 1, data, 24, 0, PBDR_ERROR_PARSE},
        {"version2.vol", "VOL", 2, 1, res, 1, data, 24, 0, PBDR_ERROR_UNSUPPORTED},
        {"encoding2.vol", "VOL", 3, 2, res, 1, data, 24, 0, PBDR_ERROR_UNSUPPORTED},
        {"zero_res.vol", "VOL", 3, 1, zero_res, 1, data, 24, 0, PBDR_ERROR_PARSE},
        {"negative_res.vol", "VOL", 3, 1, neg_res, 1, data, 24, 0, PBDR_ERROR_PARSE},
        {"channels2.vol", "VOL", 3, 1, res, 2, data, 48, 0, PBDR_ERROR_UNSUPPORTED},
        {"huge.vol", "VOL", 3, 1, huge, 1, data, 13, 0, PBDR_ERROR_PARSE}, /* 48 + 52 = 100 bytes */
        {"nan.vol", "VOL", 3, 1, res, 1, nan_data, 24, 0, PBDR_ERROR_NUMERIC},
        {"inf.vol", "VOL", 3, 1, res, 1, inf_data, 24, 0, PBDR_ERROR_NUMERIC},
        {"empty.vol", "VOL", 3, 1, res, 1, data, 0, 48, PBDR_ERROR_PARSE},
    };
    for (size_t c = 0; c < sizeof cases / sizeof cases[0]; c++) {
        const char *path = test_path(cases[c].name);
        write_vol(path, cases[c].magic, cases[c].version, cases[c].encoding, cases[c].res, cases[c].channels,
                  cases[c].data, cases[c].values, cases[c].cut);
        grid g;
        memset(&g, 0xab, sizeof g);
        struct timespec t0, t1;
        clock_gettime(CLOCK_MONOTONIC, &t0);
        pbdr_status st = grid_load_vol(ctx, path, &g, NULL, NULL);
        clock_gettime(CLOCK_MONOTONIC, &t1);
        double secs = (t1.tv_sec - t0.tv_sec) + 1e-9 * (t1.tv_nsec - t0.tv_nsec);
        CHECK_MSG(st == cases[c].want, "%s: %s, want %s (%s)", cases[c].name, pbdr_status_string(st),
                  pbdr_status_string(cases[c].want), pbdr_last_error(ctx));
        CHECK_MSG(strstr(pbdr_last_error(ctx), path) != NULL, "%s: message lacks the path: %s", cases[c].name,
                  pbdr_last_error(ctx));
        CHECK_MSG(secs < 0.05, "%s took %.3f s", cases[c].name, secs);
        CHECK(g.brick_index == NULL && g.brick_data == NULL);
        if (c == 0 || c == 8)
            CHECK_MSG(strstr(pbdr_last_error(ctx), "truncated") != NULL, "%s", pbdr_last_error(ctx));
        if (c == 4)
            CHECK_MSG(strstr(pbdr_last_error(ctx), "unsupported encoding") != NULL, "%s", pbdr_last_error(ctx));
    }
    size_t size = 0;
    unsigned char *b = slurp(test_path("huge.vol"), &size);
    CHECK(size == 100);
    free(b);
    const char *missing = test_path("missing.vol");
    grid g;
    CHECK(grid_load_vol(ctx, missing, &g, NULL, NULL) == PBDR_ERROR_IO);
    CHECK(strstr(pbdr_last_error(ctx), missing) != NULL);
    /* A folder is not a file. */
    CHECK(grid_load_vol(ctx, test_tmpdir(), &g, NULL, NULL) == PBDR_ERROR_IO);
    /* Saving into a missing folder fails cleanly. */
    REQUIRE_OK(ctx, grid_create_dense(ctx, &g, res, 1, data, NULL, GRID_OUTSIDE_CLAMP));
    char bad_dir[4200];
    snprintf(bad_dir, sizeof bad_dir, "%s/no/such/dir/x.vol", test_tmpdir());
    CHECK(grid_save_vol(ctx, bad_dir, &g, v3s(0), v3s(1)) == PBDR_ERROR_IO);
    CHECK(strstr(pbdr_last_error(ctx), bad_dir) != NULL);
    grid_free(&g);
    pbdr_context_release(ctx);
}

/* majorant_track's points along a ray are a Poisson process: their number
 * over many walks averages the integral of the rate (mu per cell, or
 * max(mu, floor / length) with a floor), the variance of a count equals its
 * mean, points come in increasing t within [tmin, tmax), and a callback's
 * stop and the point cap end the walk as documented. */
typedef struct track_count {
    unsigned n, stop_at;
    float last_t, tmin, tmax;
    int ordered;
} track_count;

static int count_point(void *user, float t, float mu, float rate)
{
    track_count *c = user;
    c->ordered &= t >= c->last_t && t >= c->tmin && t < c->tmax && rate >= mu && rate > 0.f;
    c->last_t = t;
    return ++c->n == c->stop_at;
}

TEST(grid_majorant_track_is_a_poisson_process)
{
    pbdr_context *ctx = test_context(0);
    const int res[3] = {16, 12, 8};
    float *data = malloc(sizeof(float) * 16 * 12 * 8);
    for (int v = 0; v < 16 * 12 * 8; v++)
        data[v] = (v % 16) < 8 ? 0.f : 0.5f * (float)(v % 7); /* empty cells beside dense ones */
    const float zero[3] = {0, 0, 0};
    grid g;
    REQUIRE_OK(ctx, grid_create_dense(ctx, &g, res, 1, data, zero, GRID_OUTSIDE_BACKGROUND));
    majorant_grid m;
    REQUIRE_OK(ctx, majorant_grid_build(ctx, &m, &g, 4, 1.f));
    vec3 o = v3(-3.f, 5.3f, 3.7f), d = vnormalize(v3(1.f, 0.1f, 0.05f));
    const float tmin = 0.5f, tmax = 22.f;
    for (int floor_ = 0; floor_ <= 1; floor_++) {
        float per_cell = floor_ ? 4.f : 0.f;
        double expect = 0.0;
        majorant_iter it;
        majorant_iter_begin(&it, &m, o, d, tmin, tmax);
        float t0, t1, mu;
        while (majorant_iter_next(&it, &t0, &t1, &mu))
            expect += (t1 - t0) * (floor_ ? fmax(mu, per_cell / (t1 - t0)) : mu);
        rng r = rng_seed(17, (uint64_t)floor_);
        const int walks = 20000;
        double s = 0, s2 = 0;
        int ordered = 1;
        for (int w = 0; w < walks; w++) {
            track_count c = {0, 0, -INFINITY, tmin, tmax, 1};
            CHECK(majorant_track(&m, o, d, tmin, tmax, &r, per_cell, 1u << 20, count_point, &c) == MAJORANT_END);
            ordered &= c.ordered;
            s += c.n;
            s2 += (double)c.n * c.n;
        }
        double mean = s / walks, var = s2 / walks - mean * mean;
        printf("    floor %g: %.4f points a walk (expected %.4f), variance %.4f\n", per_cell, mean, expect, var);
        CHECK(expect > 1.0);
        CHECK_MSG(fabs(mean - expect) <= 4.0 * sqrt(expect / walks), "mean %g vs %g", mean, expect);
        CHECK_MSG(fabs(var - expect) <= 0.1 * expect, "variance %g vs %g", var, expect);
        CHECK(ordered);
    }
    rng r = rng_seed(3, 0);
    track_count c = {0, 2, -INFINITY, tmin, tmax, 1};
    int stopped = 0, capped = 0;
    for (int w = 0; w < 200; w++) {
        c.n = 0;
        stopped += majorant_track(&m, o, d, tmin, tmax, &r, 4.f, 1u << 20, count_point, &c) == MAJORANT_STOPPED;
        CHECK(c.n <= 2);
        c.n = 0;
        c.stop_at = 0;
        capped += majorant_track(&m, o, d, tmin, tmax, &r, 4.f, 1, count_point, &c) == MAJORANT_CAPPED;
        CHECK(c.n <= 1);
        c.stop_at = 2;
    }
    CHECK(stopped > 100 && capped > 100);
    majorant_grid_free(&m);
    grid_free(&g);
    free(data);
    pbdr_context_release(ctx);
}

/* The value a lookup's weights reconstruct from a grid's own storage. */
static void weights_value(const grid *g, vec3 p, float *out)
{
    int64_t off[8];
    float w[8];
    int n = grid_eval_weights(g, p, off, w);
    for (int c = 0; c < g->channels; c++) {
        double sum = 0;
        for (int e = 0; e < n; e++)
            sum += (double)w[e] * (off[e] < 0 ? g->background[c] : g->brick_data[off[e] + c]);
        out[c] = (float)sum;
    }
}

/* Counts lookups (value, weights, spatial gradient, voxel) that differ
 * bitwise between two grids holding the same voxels, at random points
 * spread a few voxels past the extent. */
static int count_lookup_differences(const grid *a, const grid *b, int points)
{
    int differ = 0;
    for (int s = 0; s < points; s++) {
        vec3 x = v3(rng_range(-3.f, (float)a->res[0] + 3.f), rng_range(-3.f, (float)a->res[1] + 3.f),
                    rng_range(-3.f, (float)a->res[2] + 3.f));
        vec3 p = mat4_point(&a->index_to_world, v3((float)a->origin[0] + x.x, (float)a->origin[1] + x.y,
                                                     (float)a->origin[2] + x.z));
        float va[3], vb[3], wa[3], wb[3], ga[9] = {0}, gb[9] = {0};
        grid_eval(a, p, va);
        grid_eval(b, p, vb);
        weights_value(a, p, wa);
        weights_value(b, p, wb);
        int ha = grid_eval_gradient(a, p, ga), hb = grid_eval_gradient(b, p, gb);
        int n = a->channels;
        differ += memcmp(va, vb, n * sizeof *va) != 0 || memcmp(wa, wb, n * sizeof *wa) != 0 || ha != hb ||
                  memcmp(ga, gb, sizeof ga) != 0;
        int i = a->origin[0] + (int)floorf(x.x), j = a->origin[1] + (int)floorf(x.y), k = a->origin[2] + (int)floorf(x.z);
        grid_voxel(a, i, j, k, va);
        grid_voxel(b, i, j, k, vb);
        differ += memcmp(va, vb, n * sizeof *va) != 0;
    }
    return differ;
}

static int majorants_equal(pbdr_context *ctx, const grid *a, const grid *b, int cell_size)
{
    majorant_grid ma, mb;
    if (majorant_grid_build(ctx, &ma, a, cell_size, 1.3f) != PBDR_OK)
        return 0;
    if (majorant_grid_build(ctx, &mb, b, cell_size, 1.3f) != PBDR_OK) {
        majorant_grid_free(&ma);
        return 0;
    }
    size_t n = (size_t)ma.res[0] * ma.res[1] * ma.res[2];
    int same = memcmp(ma.res, mb.res, sizeof ma.res) == 0 && ma.outside == mb.outside &&
               memcmp(ma.max, mb.max, n * sizeof *ma.max) == 0;
    majorant_grid_free(&ma);
    majorant_grid_free(&mb);
    return same;
}

/* Dense storage (grid.dense) holds the extent as one (z, y, x[, c]) array
 * and reads exactly as brick storage of the same voxels: every lookup, its
 * weights and spatial gradient, the voxel reads after each outside rule and
 * the majorant cells agree bit for bit; writes (voxels, boxes) land alike.
 * Grids whose bricks all hold data are stored densely when built, others on
 * request (grid_make_dense), and a resampled grid is dense. */
TEST(grid_dense_storage_reads_as_bricks)
{
    pbdr_context *ctx = test_context(0);
    const int origin[3] = {-13, 5, 2}, res[3] = {37, 21, 30};
    const double scale[3] = {0.3, 0.2, 0.25}, shift[3] = {1.0, -2.0, 0.5};
    mat4 itw;
    double inv[12];
    make_transform(&itw, inv, scale, 0.4, shift);
    int points = test_sanitized() ? 300 : 3000;
    for (int mi = 0; mi < 4; mi++)
        for (int channels = 1; channels <= 3; channels += 2) {
            const float bg[3] = {0.25f, 0.5f, 0.125f};
            float *data = make_data(res, channels, bg); /* x < 8 is background: empty bricks */
            grid sparse, dense;
            REQUIRE_OK(ctx, grid_create_dense(ctx, &sparse, res, channels, data, bg, all_modes[mi]));
            REQUIRE_OK(ctx, grid_create_dense(ctx, &dense, res, channels, data, bg, all_modes[mi]));
            CHECK(!sparse.dense && sparse.brick_count < (size_t)sparse.bricks[0] * sparse.bricks[1] * sparse.bricks[2]);
            REQUIRE_OK(ctx, grid_make_dense(ctx, &dense));
            CHECK(dense.dense && grid_stored_floats(&dense) == (size_t)res[0] * res[1] * res[2] * channels);
            /* The layout is the input's own: x fastest, then y, then z. */
            CHECK(memcmp(dense.brick_data, data, grid_stored_floats(&dense) * sizeof(float)) == 0);
            CHECK(dense.min_value == sparse.min_value && dense.max_value == sparse.max_value);
            for (int e = 0; e < 2; e++) {
                grid *g = e ? &dense : &sparse;
                g->origin[0] = origin[0], g->origin[1] = origin[1], g->origin[2] = origin[2];
                REQUIRE_OK(ctx, grid_set_transform(ctx, g, &itw));
            }
            int differ = count_lookup_differences(&sparse, &dense, points);
            CHECK_MSG(differ == 0, "%s, %d channels: %d of %d lookups differ", mode_name(all_modes[mi]), channels,
                      differ, points);
            CHECK_MSG(majorants_equal(ctx, &sparse, &dense, 4) && majorants_equal(ctx, &sparse, &dense, 5),
                      "%s, %d channels: majorant cells differ", mode_name(all_modes[mi]), channels);
            /* Writes: a box across brick borders and single voxels. */
            const float v[3] = {7.f, -2.f, 3.5f};
            const int lo[3] = {origin[0] + 3, origin[1] + 6, origin[2] + 7},
                      hi[3] = {origin[0] + 20, origin[1] + 20, origin[2] + 9};
            for (int e = 0; e < 2; e++) {
                grid *g = e ? &dense : &sparse;
                REQUIRE_OK(ctx, grid_fill_box(ctx, g, lo, hi, v));
                REQUIRE_OK(ctx, grid_set_voxel(ctx, g, origin[0], origin[1] + 20, origin[2] + 29, v));
                REQUIRE_OK(ctx, grid_set_voxel(ctx, g, origin[0] + 36, origin[1], origin[2], v));
            }
            differ = count_lookup_differences(&sparse, &dense, points);
            CHECK_MSG(differ == 0, "after writes, %s, %d channels: %d lookups differ", mode_name(all_modes[mi]),
                      channels, differ);
            CHECK(dense.min_value == sparse.min_value && dense.max_value == sparse.max_value);
            grid_free(&sparse);
            grid_free(&dense);
            free(data);
        }

    /* Every brick holding data: dense when built, and reading as a grid that
     * stored the same voxels brick by brick. */
    const float bg[3] = {0.f, 0.f, 0.f};
    size_t n = (size_t)res[0] * res[1] * res[2];
    float *full = malloc(n * sizeof *full);
    for (size_t e = 0; e < n; e++)
        full[e] = 0.1f + rng_float();
    grid d, b, up;
    REQUIRE_OK(ctx, grid_create_dense(ctx, &d, res, 1, full, bg, GRID_OUTSIDE_CLAMP));
    REQUIRE_OK(ctx, grid_create_empty(ctx, &b, NULL, res, 1, bg, GRID_OUTSIDE_CLAMP));
    for (int k = 0; k < res[2]; k++)
        for (int j = 0; j < res[1]; j++)
            for (int i = 0; i < res[0]; i++)
                REQUIRE_OK(ctx, grid_set_voxel(ctx, &b, i, j, k, full + i + (size_t)res[0] * (j + (size_t)res[1] * k)));
    CHECK(d.dense && !b.dense);
    CHECK(grid_memory_bytes(&d) < grid_memory_bytes(&b)); /* no padding past the extent */
    int differ = count_lookup_differences(&b, &d, points);
    CHECK_MSG(differ == 0, "full grid: %d lookups differ", differ);
    const int coarse[3] = {19, 11, 15};
    REQUIRE_OK(ctx, grid_resample(ctx, &b, coarse, &up));
    CHECK(up.dense && grid_stored_floats(&up) == (size_t)19 * 11 * 15);
    grid_free(&up);
    grid_free(&d);
    grid_free(&b);
    free(full);
    pbdr_context_release(ctx);
}

/* Residual ratio tracking's estimate from majorant_track_residual, as
 * transport/medium.c forms it: exp(-control) * product of (mu - sigma) / rate. */
typedef struct residual_ratio {
    const grid *g;
    vec3 o, d;
    double T;
    int above_mu;
} residual_ratio;

static int residual_point(void *user, float t, float mu, float rate)
{
    residual_ratio *rr = user;
    float s;
    grid_eval(rr->g, vmadd(rr->o, rr->d, t), &s);
    rr->above_mu |= s > mu;
    rr->T *= (mu - s) / rate;
    return 0;
}

static double residual_estimate(const grid *g, const majorant_grid *m, vec3 o, vec3 d, float tmax, rng *r,
                                int residual, int *above_mu)
{
    residual_ratio rr = {g, o, d, 1.0, 0};
    float control = 0.f;
    if (residual)
        majorant_track_residual(m, o, d, 0.f, tmax, r, 1u << 20, residual_point, &rr, &control);
    else
        majorant_track(m, o, d, 0.f, tmax, r, 0.f, 1u << 20, residual_point, &rr);
    *above_mu |= rr.above_mu;
    return rr.T * exp(-(double)control);
}

/* Optical depth along o + t d, t in [0, tmax], by the midpoint rule. */
static double optical_depth(const grid *g, vec3 o, vec3 d, float tmax)
{
    const int n = 20000;
    double sum = 0;
    for (int k = 0; k < n; k++) {
        float s;
        grid_eval(g, vmadd(o, d, (k + 0.5f) * tmax / n), &s);
        sum += s;
    }
    return sum * tmax / n;
}

/* The residual walk's transmittance (the minorants as ratio tracking's
 * control) is exact where the density is constant, unbiased against the
 * quadrature of a smooth heterogeneous grid inside a world box (the rays
 * leave the box, where lookups read 0), and of lower variance than plain
 * ratio tracking on the same majorants; minorants bound every lookup. */
TEST(grid_residual_ratio_tracking_exact_unbiased_and_lower_variance)
{
    pbdr_context *ctx = test_context(0);
    const int res[3] = {24, 24, 24};
    size_t n = 24 * 24 * 24;
    float *flat = malloc(n * sizeof *flat), *wavy = malloc(n * sizeof *wavy);
    for (int k = 0; k < 24; k++)
        for (int j = 0; j < 24; j++)
            for (int i = 0; i < 24; i++) {
                size_t v = (size_t)i + 24 * ((size_t)j + 24 * (size_t)k);
                flat[v] = 0.3f;
                wavy[v] = 0.25f + 0.1f * sinf(0.5f * (float)i) * cosf(0.3f * (float)j) + 0.004f * (float)k;
            }
    const float zero[3] = {0, 0, 0};
    /* index_to_world: voxel centres at (i + 0.5) / 24 * 10 of a 10-unit box */
    mat4 itw = mat4_identity();
    for (int a = 0; a < 3; a++) {
        itw.m[5 * a] = 10.0 / 24;
        itw.m[4 * a + 3] = 0.5 * 10.0 / 24;
    }
    grid gf, gw;
    REQUIRE_OK(ctx, grid_create_dense(ctx, &gf, res, 1, flat, zero, GRID_OUTSIDE_CLAMP));
    REQUIRE_OK(ctx, grid_create_dense(ctx, &gw, res, 1, wavy, zero, GRID_OUTSIDE_CLAMP));
    for (int e = 0; e < 2; e++) {
        grid *g = e ? &gw : &gf;
        REQUIRE_OK(ctx, grid_set_transform(ctx, g, &itw));
        REQUIRE_OK(ctx, grid_set_world_bounds(ctx, g, v3(0, 0, 0), v3(10, 10, 10)));
    }
    majorant_grid mf, mw;
    REQUIRE_OK(ctx, majorant_grid_build_bounds(ctx, &mf, &gf, 4, 1.01f, 1.f));
    REQUIRE_OK(ctx, majorant_grid_build_bounds(ctx, &mw, &gw, 4, 1.01f, 1.f));
    CHECK(mf.min && mw.min);

    /* Minorants bound the lookups of their cells (random points inside the box). */
    int below = 0;
    for (int s = 0; s < 20000; s++) {
        vec3 p = v3(rng_range(0.f, 10.f), rng_range(0.f, 10.f), rng_range(0.f, 10.f));
        vec3 x = mat4_point(&mw.world_to_index, p);
        int c[3] = {(int)floorf((x.x - mw.origin[0]) / 4), (int)floorf((x.y - mw.origin[1]) / 4),
                    (int)floorf((x.z - mw.origin[2]) / 4)};
        float v;
        grid_eval(&gw, p, &v);
        below += v < mw.min[c[0] + mw.res[0] * (c[1] + mw.res[1] * c[2])];
    }
    CHECK_MSG(below == 0, "%d lookups below their cell's minorant", below);

    int above = 0;
    /* Constant density, a ray through the box (it starts and ends outside): exact. */
    vec3 o = v3(-2.f, 3.1f, 4.3f), d = vnormalize(v3(1.f, 0.2f, 0.1f));
    float tmax = 16.f;
    double want = exp(-optical_depth(&gf, o, d, tmax)), worst = 0;
    rng r = rng_seed(5, 0);
    for (int s = 0; s < 200; s++)
        worst = fmax(worst, fabs(residual_estimate(&gf, &mf, o, d, tmax, &r, 1, &above) - want));
    printf("    constant density: T = %.5f, largest error of 200 estimates %.2g\n", want, worst);
    CHECK_MSG(worst < 2e-3 * want, "residual tracking of a constant density is off by %g (T %g)", worst, want);

    /* Heterogeneous: mean within 4 standard errors, variance below plain ratio tracking's. */
    want = exp(-optical_depth(&gw, o, d, tmax));
    int count = test_sanitized() ? 4000 : 40000;
    double sum[2] = {0, 0}, sq[2] = {0, 0};
    for (int method = 0; method < 2; method++) {
        rng rm = rng_seed(11, (uint64_t)method);
        for (int s = 0; s < count; s++) {
            double t = residual_estimate(&gw, &mw, o, d, tmax, &rm, method, &above);
            sum[method] += t;
            sq[method] += t * t;
        }
    }
    double var[2];
    for (int method = 0; method < 2; method++) {
        double mean = sum[method] / count;
        var[method] = sq[method] / count - mean * mean;
        double se = sqrt(var[method] / count);
        printf("    %s: mean %.5f (quadrature %.5f, se %.2g), variance %.3g\n", method ? "residual" : "plain",
               mean, want, se, var[method]);
        CHECK_MSG(fabs(mean - want) < 4 * se + 1e-6, "%s ratio tracking: mean %g, quadrature %g (se %g)",
                  method ? "residual" : "plain", mean, want, se);
    }
    CHECK_MSG(var[1] < 0.5 * var[0], "residual variance %g not below half of plain ratio tracking's %g", var[1],
              var[0]);
    CHECK(!above);
    majorant_grid_free(&mf);
    majorant_grid_free(&mw);
    grid_free(&gf);
    grid_free(&gw);
    free(flat);
    free(wavy);
    pbdr_context_release(ctx);
}

/* The same offsets from a sparse grid: stored and empty bricks side by side,
 * lookups inside one brick (grid_eval_weights' fast path), across bricks
 * and outside the extent; every corner's offset must be the one
 * grid_voxel_offset resolves, and the weighted values grid_eval's. */
TEST(grid_eval_weights_sparse_offsets)
{
    pbdr_context *ctx = test_context(1);
    const int origin[3] = {-3, 2, 5}, res[3] = {29, 20, 17};
    for (int channels = 1; channels <= 3; channels += 2)
        for (int mi = 0; mi < 4; mi++) {
            float bg[3] = {0.25f, 0.5f, 0.75f};
            grid g;
            REQUIRE_OK(ctx, grid_create_empty(ctx, &g, origin, res, channels, bg, all_modes[mi]));
            /* every other brick column along x holds data (a checker of stored and empty bricks) */
            for (int k = 0; k < res[2]; k++)
                for (int j = 0; j < res[1]; j++)
                    for (int i = 0; i < res[0]; i++)
                        if (((i / 8) + (j / 8) + (k / 8)) % 2 == 0) {
                            float v[3] = {0.1f * (float)(i % 7), 0.2f * (float)(j % 5), 0.3f * (float)(k % 3)};
                            REQUIRE_OK(ctx, grid_set_voxel(ctx, &g, origin[0] + i, origin[1] + j, origin[2] + k, v));
                        }
            int bad = 0;
            double worst = 0;
            for (int n = 0; n < 50000; n++) {
                vec3 xi = v3((float)origin[0] + rng_range(-2.f, (float)res[0] + 2.f),
                             (float)origin[1] + rng_range(-2.f, (float)res[1] + 2.f),
                             (float)origin[2] + rng_range(-2.f, (float)res[2] + 2.f));
                vec3 p = mat4_point(&g.index_to_world, xi);
                int64_t off[8];
                float w[8], ev[3];
                CHECK(grid_eval_weights(&g, p, off, w) == 8);
                grid_eval(&g, p, ev);
                vec3 x = mat4_point(&g.world_to_index, p);
                double sum[3] = {0, 0, 0};
                for (int e = 0; e < 8; e++) {
                    int i = (int)floorf(x.x) + (e & 1), j = (int)floorf(x.y) + ((e >> 1) & 1),
                        k = (int)floorf(x.z) + (e >> 2);
                    bad += grid_voxel_offset(&g, i, j, k) != off[e];
                    const float *v = off[e] < 0 ? g.background : g.brick_data + off[e];
                    for (int c = 0; c < channels; c++)
                        sum[c] += w[e] * v[c];
                }
                for (int c = 0; c < channels; c++)
                    worst = fmax(worst, fabs(sum[c] - ev[c]));
            }
            CHECK_MSG(bad == 0, "%d corner offsets differ from grid_voxel_offset (channels %d, mode %d)", bad,
                      channels, mi);
            CHECK_MSG(worst < 1e-5, "weighted values differ from grid_eval by %g (channels %d, mode %d)", worst,
                      channels, mi);
            grid_free(&g);
        }
    pbdr_context_release(ctx);
}

/* OpenVDB I/O (media/vdb_io.cpp, in the module of media/vdb_module.h): round
 * trips through .vdb files, sampling against OpenVDB's own trilinear sampler,
 * OpenVDB's tools reading our files, and bad input that must fail with the
 * file's name and no crash. */
#include "test.h"

#include <dirent.h>
#include <stdint.h>
#include <string.h>
#include <sys/stat.h>
#include <time.h>
#include <unistd.h>

#include "core/context.h"
#include "core/rng.h"
#include "media/grid.h"
#include "media/grid_io.h"
/* test support through the module: .vdb files grid_save_vdb cannot write,
 * OpenVDB's own reading of a file */
#include "media/vdb_module.h"

static long file_size(const char *path)
{
    struct stat st;
    return stat(path, &st) == 0 ? (long)st.st_size : -1;
}

/* index_to_world = translate(t) * rotate(axis, angle) * scale(voxel). */
static mat4 blob_transform(void)
{
    const double s = 0.05, angle = 0.7;
    double ax = 1, ay = 2, az = -0.5, len = sqrt(ax * ax + ay * ay + az * az);
    ax /= len, ay /= len, az /= len;
    const double c = cos(angle), sn = sin(angle), t = 1 - c;
    const double r[9] = {t * ax * ax + c,      t * ax * ay - sn * az, t * ax * az + sn * ay,
                         t * ax * ay + sn * az, t * ay * ay + c,      t * ay * az - sn * ax,
                         t * ax * az - sn * ay, t * ay * az + sn * ax, t * az * az + c};
    const double tr[3] = {0.3, -1.25, 2.5};
    mat4 m = mat4_identity();
    for (int i = 0; i < 3; i++) {
        for (int j = 0; j < 3; j++)
            m.m[4 * i + j] = r[3 * i + j] * s;
        m.m[4 * i + 3] = tr[i];
    }
    return m;
}

/* A sparse smooth blob (two Gaussians) with negative origin indices; voxels
 * below a threshold stay unset, so whole bricks are empty. The two extent
 * corners are set so the active bounding box equals the extent. */
static void make_blob(pbdr_context *ctx, grid *g, int channels, const float background[3])
{
    const int origin[3] = {-13, -7, -21}, res[3] = {37, 29, 41};
    REQUIRE_OK(ctx, grid_create_empty(ctx, g, origin, res, channels, background, GRID_OUTSIDE_BACKGROUND));
    const mat4 m = blob_transform();
    REQUIRE_OK(ctx, grid_set_transform(ctx, g, &m));
    for (int z = 0; z < res[2]; z++)
        for (int y = 0; y < res[1]; y++)
            for (int x = 0; x < res[0]; x++) {
                const int i = origin[0] + x, j = origin[1] + y, k = origin[2] + z;
                double d0 = (i + 2.0) * (i + 2.0) + (j - 5.0) * (j - 5.0) + (k + 3.0) * (k + 3.0);
                double d1 = (i - 12.0) * (i - 12.0) + (j + 1.0) * (j + 1.0) + (k - 10.0) * (k - 10.0);
                float v = (float)(3.0 * exp(-d0 / 60.0) + 1.5 * exp(-d1 / 20.0));
                if (v < 0.05f)
                    continue;
                float val[3] = {v, 0.5f * v, 2.0f - v};
                REQUIRE_OK(ctx, grid_set_voxel(ctx, g, i, j, k, val));
            }
    const float corner[3] = {0.01f, 0.02f, 0.03f};
    REQUIRE_OK(ctx, grid_set_voxel(ctx, g, origin[0], origin[1], origin[2], corner));
    REQUIRE_OK(ctx, grid_set_voxel(ctx, g, origin[0] + res[0] - 1, origin[1] + res[1] - 1, origin[2] + res[2] - 1,
                                   corner));
}

static void check_same_grid(const grid *a, const grid *b)
{
    CHECK(a->channels == b->channels);
    for (int i = 0; i < 3; i++) {
        CHECK(a->origin[i] == b->origin[i]);
        CHECK(a->res[i] == b->res[i]);
    }
    for (int c = 0; c < a->channels; c++)
        CHECK(a->background[c] == b->background[c]);
    CHECK(b->outside == GRID_OUTSIDE_BACKGROUND);
    for (int i = 0; i < 16; i++)
        CHECK_NEAR(a->index_to_world.m[i], b->index_to_world.m[i], 1e-15);
    int mismatches = 0, stored_a = 0, stored_b = 0;
    for (int k = a->origin[2] - 1; k <= a->origin[2] + a->res[2]; k++)
        for (int j = a->origin[1] - 1; j <= a->origin[1] + a->res[1]; j++)
            for (int i = a->origin[0] - 1; i <= a->origin[0] + a->res[0]; i++) {
                float va[3], vb[3];
                grid_voxel(a, i, j, k, va);
                grid_voxel(b, i, j, k, vb);
                for (int c = 0; c < a->channels; c++)
                    mismatches += va[c] != vb[c];
                stored_a += grid_voxel_offset(a, i, j, k) >= 0;
                stored_b += grid_voxel_offset(b, i, j, k) >= 0;
            }
    CHECK_MSG(mismatches == 0, "%d voxel values differ after the round trip", mismatches);
    CHECK_MSG(stored_a == stored_b, "stored voxels: %d saved, %d loaded", stored_a, stored_b);
}

/* The largest |value| among the 8 voxels a trilinear lookup at p reads: the
 * scale of a float interpolation's rounding error (a small result between
 * large neighbours carries their absolute error). */
static float lookup_magnitude(const grid *g, vec3 p, int c)
{
    vec3 q = mat4_point(&g->world_to_index, p);
    int i = (int)floorf(q.x), j = (int)floorf(q.y), k = (int)floorf(q.z);
    float m = 0;
    for (int n = 0; n < 8; n++) {
        float v[3];
        grid_voxel(g, i + (n & 1), j + ((n >> 1) & 1), k + (n >> 2), v);
        m = fmaxf(m, fabsf(v[c]));
    }
    return m;
}

/* Samples g with grid_eval and the file with OpenVDB's BoxSampler at n world
 * points drawn in the index box [lo, hi]^3 (per axis), and checks agreement to
 * 1e-5 relative to the interpolated values' magnitude. Returns how many points
 * read exactly the background. */
static int compare_with_openvdb(pbdr_context *ctx, const grid *g, const char *path, const char *name, int n,
                                const double lo[3], const double hi[3], uint64_t seed)
{
    const int ch = g->channels;
    float *pts = calloc((size_t)3 * n, sizeof(float)), *ref = calloc((size_t)ch * n, sizeof(float));
    rng r = rng_seed(seed, 1);
    for (int i = 0; i < n; i++) {
        vec3 q = v3((float)(lo[0] + (hi[0] - lo[0]) * rng_next(&r)), (float)(lo[1] + (hi[1] - lo[1]) * rng_next(&r)),
                    (float)(lo[2] + (hi[2] - lo[2]) * rng_next(&r)));
        vec3 p = mat4_point(&g->index_to_world, q);
        pts[3 * i] = p.x, pts[3 * i + 1] = p.y, pts[3 * i + 2] = p.z;
    }
    REQUIRE_OK(ctx, grid_vdb_reference_sample(ctx, path, name, pts, (size_t)n, ref));
    int bad = 0, background = 0;
    double worst = 0;
    for (int i = 0; i < n; i++) {
        float ours[3];
        grid_eval(g, v3(pts[3 * i], pts[3 * i + 1], pts[3 * i + 2]), ours);
        int all_bg = 1;
        for (int c = 0; c < ch; c++) {
            vec3 p = v3(pts[3 * i], pts[3 * i + 1], pts[3 * i + 2]);
            double want = ref[ch * i + c];
            double err = fabs(ours[c] - want) / fmax(fmax(fabs(want), lookup_magnitude(g, p, c)), 1e-30);
            worst = fmax(worst, err);
            if (err > 1e-5 && bad++ < 5)
                test_fail(__FILE__, __LINE__, "point %d channel %d: grid_eval %.9g, OpenVDB %.9g", i, c, ours[c],
                          want);
            all_bg &= want == g->background[c];
        }
        background += all_bg;
    }
    CHECK_MSG(bad == 0, "%d of %d samples differ from OpenVDB's BoxSampler (worst relative %.3g)", bad, n, worst);
    if (getenv("PBDR_TEST_VERBOSE"))
        fprintf(stderr, "    %d samples: worst relative difference %.3g\n", n, worst);
    free(pts);
    free(ref);
    return background;
}

static void round_trip(int channels, const float background[3])
{
    pbdr_context *ctx = test_context(0);
    grid g, back;
    make_blob(ctx, &g, channels, background);
    const char *path = test_path("blob.vdb");
    REQUIRE_OK(ctx, grid_save_vdb(ctx, path, "density", &g));
    CHECK(!test_dir_has_temp_file(test_tmpdir()));
    REQUIRE_OK(ctx, grid_load_vdb(ctx, path, "density", &back));
    check_same_grid(&g, &back);

    /* Inside the extent and one voxel beyond it (the trilinear fringe). */
    const double lo[3] = {g.origin[0] - 1.5, g.origin[1] - 1.5, g.origin[2] - 1.5};
    const double hi[3] = {g.origin[0] + g.res[0] + 0.5, g.origin[1] + g.res[1] + 0.5, g.origin[2] + g.res[2] + 0.5};
    compare_with_openvdb(ctx, &back, path, "density", 10000, lo, hi, 7);
    compare_with_openvdb(ctx, &g, path, NULL, 10000, lo, hi, 8);

    /* Well outside the active box: both read the background. */
    const double far_lo[3] = {g.origin[0] + g.res[0] + 3.0, -200, 40}, far_hi[3] = {400, 300, 90};
    int bg = compare_with_openvdb(ctx, &back, path, "density", 1000, far_lo, far_hi, 9);
    CHECK_MSG(bg == 1000, "%d of 1000 far points read the background", bg);
    grid_free(&g);
    grid_free(&back);
    pbdr_context_release(ctx);
}

TEST(vdb_round_trip_float)
{
    const float bg[3] = {0, 0, 0};
    round_trip(1, bg);
}

TEST(vdb_round_trip_float_background)
{
    const float bg[3] = {0.125f, 0, 0};
    round_trip(1, bg);
}

TEST(vdb_round_trip_vec3)
{
    const float bg[3] = {0.1f, 0.2f, 0.3f};
    round_trip(3, bg);
}

/* OpenVDB's own command-line tool reads what we write. */
TEST(vdb_print_reads_saved_file)
{
    if (access("/usr/bin/vdb_print", X_OK) != 0)
        test_skip("/usr/bin/vdb_print not installed (libopenvdb-tools)");
    pbdr_context *ctx = test_context(0);
    grid g;
    const float bg[3] = {0, 0, 0};
    make_blob(ctx, &g, 1, bg);
    const char *path = test_path("printed.vdb"), *out = test_path("vdb_print.txt");
    REQUIRE_OK(ctx, grid_save_vdb(ctx, path, "smoke_density", &g));
    char cmd[16384];
    snprintf(cmd, sizeof cmd, "/usr/bin/vdb_print -l '%s' > '%s' 2>&1", path, out);
    int rc = system(cmd);
    CHECK_MSG(rc == 0, "vdb_print exited with %d", rc);
    char text[8192] = {0};
    FILE *fp = fopen(out, "rb");
    CHECK(fp != NULL);
    if (fp) {
        size_t n = fread(text, 1, sizeof text - 1, fp);
        text[n] = '\0';
        fclose(fp);
    }
    CHECK_MSG(strstr(text, "smoke_density") != NULL, "vdb_print output lacks the grid name:\n%s", text);
    CHECK_MSG(strstr(text, "float") != NULL, "vdb_print output lacks the value type:\n%s", text);
    grid_free(&g);
    pbdr_context_release(ctx);
}

/* Active tiles (from fill) expand to voxels; the tile-backed region samples
 * like OpenVDB's sampler. */
TEST(vdb_load_active_tiles)
{
    pbdr_context *ctx = test_context(0);
    const char *path = test_path("tiles.vdb");
    REQUIRE_OK(ctx, grid_vdb_write_test_file(ctx, path, "tiles"));
    grid g;
    REQUIRE_OK(ctx, grid_load_vdb(ctx, path, NULL, &g));
    CHECK(g.channels == 1);
    CHECK(g.origin[0] == -20 && g.origin[1] == -9 && g.origin[2] == 0);
    CHECK(g.res[0] == 24 && g.res[1] == 17 && g.res[2] == 18);
    CHECK(g.background[0] == 0.25f);
    float v;
    grid_voxel(&g, -16, -8, 0, &v);
    CHECK(v == 2.f);
    grid_voxel(&g, -1, 7, 15, &v);
    CHECK(v == 2.f);
    grid_voxel(&g, -9, 0, 7, &v);
    CHECK(v == 2.f);
    grid_voxel(&g, 3, 4, 5, &v);
    CHECK(v == 5.f);
    grid_voxel(&g, -20, -9, 17, &v);
    CHECK(v == -1.f);
    grid_voxel(&g, 0, 0, 0, &v);
    CHECK(v == 0.25f);
    grid_voxel(&g, -17, -8, 0, &v);
    CHECK(v == 0.25f);
    CHECK_NEAR(g.index_to_world.m[0], 0.1, 1e-15);
    CHECK_NEAR(g.index_to_world.m[5], 0.1, 1e-15);
    const double lo[3] = {-22, -11, -2}, hi[3] = {6, 10, 20};
    compare_with_openvdb(ctx, &g, path, NULL, 10000, lo, hi, 3);
    grid_free(&g);
    pbdr_context_release(ctx);
}

/* Name selection: no name falls back to the only float grid; an explicit name
 * must exist; with two float grids and no "density" the name is required. */
TEST(vdb_grid_names)
{
    pbdr_context *ctx = test_context(0);
    grid g;
    const char *one = test_path("one.vdb"), *two = test_path("two.vdb");
    REQUIRE_OK(ctx, grid_vdb_write_test_file(ctx, one, "one_float"));
    REQUIRE_OK(ctx, grid_vdb_write_test_file(ctx, two, "two_float"));

    REQUIRE_OK(ctx, grid_load_vdb(ctx, one, NULL, &g));
    float v;
    grid_voxel(&g, 0, 0, 0, &v);
    CHECK(v == 1.f);
    grid_free(&g);
    REQUIRE_OK(ctx, grid_load_vdb(ctx, one, "smoke", &g));
    grid_free(&g);
    CHECK(grid_load_vdb(ctx, one, "density", &g) != PBDR_OK);
    CHECK(strstr(pbdr_last_error(ctx), one) && strstr(pbdr_last_error(ctx), "'smoke'"));

    CHECK(grid_load_vdb(ctx, two, NULL, &g) != PBDR_OK);
    const char *msg = pbdr_last_error(ctx);
    CHECK_MSG(strstr(msg, two) && strstr(msg, "'a'") && strstr(msg, "'b'"), "message: %s", msg);
    REQUIRE_OK(ctx, grid_load_vdb(ctx, two, "b", &g));
    CHECK(g.origin[0] == 1 && g.res[0] == 1);
    grid_voxel(&g, 1, 0, 0, &v);
    CHECK(v == 2.f);
    grid_free(&g);
    pbdr_context_release(ctx);
}

/* Half-float storage ("_HalfFloat" grid types) reads back as float. */
TEST(vdb_half_float_file)
{
    pbdr_context *ctx = test_context(0);
    const char *path = test_path("half.vdb");
    REQUIRE_OK(ctx, grid_vdb_write_test_file(ctx, path, "half"));
    grid g;
    float v;
    REQUIRE_OK(ctx, grid_load_vdb(ctx, path, NULL, &g));
    CHECK(g.origin[0] == -3 && g.res[0] == 8);
    grid_voxel(&g, -3, 0, 2, &v);
    CHECK(v == 0.5f);
    grid_voxel(&g, 4, 1, 2, &v);
    CHECK(v == 0.333251953125f);
    grid_free(&g);
    pbdr_context_release(ctx);
}

/* Files written by io::Stream have no grid offsets and are read front to back. */
TEST(vdb_stream_written_file)
{
    pbdr_context *ctx = test_context(0);
    const char *path = test_path("stream.vdb");
    REQUIRE_OK(ctx, grid_vdb_write_test_file(ctx, path, "stream"));
    grid g;
    float v;
    REQUIRE_OK(ctx, grid_load_vdb(ctx, path, NULL, &g));
    grid_voxel(&g, 0, 0, 0, &v);
    CHECK(v == 1.f);
    grid_free(&g);
    REQUIRE_OK(ctx, grid_load_vdb(ctx, path, "b", &g));
    grid_voxel(&g, 1, 0, 0, &v);
    CHECK(v == 2.f);
    grid_free(&g);
    /* Truncated: the reading stream throws on the short read. */
    long size = file_size(path);
    CHECK(truncate(path, size - 3) == 0);
    CHECK(grid_load_vdb(ctx, path, "b", &g) != PBDR_OK);
    CHECK_MSG(strstr(pbdr_last_error(ctx), path) != NULL, "message: %s", pbdr_last_error(ctx));
    pbdr_context_release(ctx);
}

static void expect_load_failure(pbdr_context *ctx, const char *path, const char *name, pbdr_status want,
                                const char *must_contain)
{
    grid g;
    pbdr_status st = grid_load_vdb(ctx, path, name, &g);
    const char *msg = pbdr_last_error(ctx);
    CHECK_MSG(st != PBDR_OK, "%s: loaded a bad file", path);
    if (st == PBDR_OK) {
        grid_free(&g);
        return;
    }
    CHECK_MSG(want == PBDR_OK || st == want, "%s: status %s, expected %s (%s)", path, pbdr_status_string(st),
              pbdr_status_string(want), msg);
    CHECK_MSG(strstr(msg, path) != NULL, "message does not name the file: %s", msg);
    CHECK_MSG(!must_contain || strstr(msg, must_contain), "message lacks '%s': %s", must_contain, msg);
    grid_free(&g); /* a failed load leaves a freeable (empty) grid */
    if (want == PBDR_ERROR_NUMERIC || want == PBDR_ERROR_LIMIT)
        return; /* pbdr's limits: OpenVDB's own sampler reads such grids */
    float out;
    const float p[3] = {0, 0, 0};
    CHECK(grid_vdb_reference_sample(ctx, path, name, p, 1, &out) != PBDR_OK);
    CHECK_MSG(strstr(pbdr_last_error(ctx), path) != NULL, "message does not name the file: %s",
              pbdr_last_error(ctx));
}

TEST(vdb_bad_files)
{
    pbdr_context *ctx = test_context(0);
    expect_load_failure(ctx, test_path("missing.vdb"), NULL, PBDR_ERROR_IO, NULL);
    expect_load_failure(ctx, test_tmpdir(), NULL, PBDR_ERROR_IO, NULL);

    const char *empty = test_path("empty.vdb");
    test_write_bytes(empty, "", 0);
    expect_load_failure(ctx, empty, NULL, PBDR_ERROR_PARSE, NULL);

    rng r = rng_seed(99, 2);
    unsigned char noise[4096];
    for (size_t i = 0; i < sizeof noise; i++)
        noise[i] = (unsigned char)rng_next_u32(&r);
    const char *random = test_path("random.vdb");
    test_write_bytes(random, noise, sizeof noise);
    expect_load_failure(ctx, random, NULL, PBDR_ERROR_PARSE, NULL);

    /* A good file, then every kind of truncation and a header with a garbage tail. */
    grid g;
    const float bg[3] = {0, 0, 0};
    make_blob(ctx, &g, 1, bg);
    const char *good = test_path("good.vdb");
    REQUIRE_OK(ctx, grid_save_vdb(ctx, good, NULL, &g));
    grid_free(&g);
    long size = file_size(good);
    CHECK(size > 1000);
    unsigned char *bytes = malloc((size_t)size);
    FILE *fp = fopen(good, "rb");
    CHECK(fp && fread(bytes, 1, (size_t)size, fp) == (size_t)size);
    if (fp)
        fclose(fp);
    const long cuts[] = {4, 8, 16, 40, 100, 200, size / 4, size / 2, size - 100, size - 8, size - 1};
    for (size_t i = 0; i < sizeof cuts / sizeof cuts[0]; i++) {
        char name[64];
        snprintf(name, sizeof name, "truncated_%ld.vdb", cuts[i]);
        const char *cut = test_path(name);
        test_write_bytes(cut, bytes, (size_t)cuts[i]);
        expect_load_failure(ctx, cut, NULL, PBDR_OK, NULL);
    }
    /* The real header followed by noise. */
    memcpy(noise, bytes, 64);
    const char *tail = test_path("noise_tail.vdb");
    test_write_bytes(tail, noise, sizeof noise);
    expect_load_failure(ctx, tail, NULL, PBDR_OK, NULL);
    free(bytes);
    pbdr_context_release(ctx);
}

TEST(vdb_bad_grids)
{
    pbdr_context *ctx = test_context(0);
    static const struct { const char *kind, *name; pbdr_status status; const char *text; } cases[] = {
        {"double", NULL, PBDR_ERROR_UNSUPPORTED, "is a double grid; expected float"},
        {"int", NULL, PBDR_ERROR_UNSUPPORTED, "is a int32 grid; expected float"},
        {"two_float", "nope", PBDR_ERROR_INVALID_ARGUMENT, "no grid named 'nope'"},
        {"one_float", "nope", PBDR_ERROR_INVALID_ARGUMENT, "'smoke' (float)"},
        {"nan", NULL, PBDR_ERROR_NUMERIC, "non-finite"},
        {"huge", NULL, PBDR_ERROR_LIMIT, "100001"},
        {"frustum", NULL, PBDR_ERROR_UNSUPPORTED, "non-affine"},
    };
    for (size_t i = 0; i < sizeof cases / sizeof cases[0]; i++) {
        char name[64];
        snprintf(name, sizeof name, "%s.vdb", cases[i].kind);
        const char *path = test_path(name);
        REQUIRE_OK(ctx, grid_vdb_write_test_file(ctx, path, cases[i].kind));
        expect_load_failure(ctx, path, cases[i].name, cases[i].status, cases[i].text);
    }
    pbdr_context_release(ctx);
}

/* Every file OpenVDB's writers produce (each compression, half floats, vec3
 * grids, every linear map, tiles at every level, every active-mask node flag,
 * instances, stream files with other value types first) passes pbdr's walk,
 * and pbdr's grid holds exactly the active voxels OpenVDB itself reads. */
TEST(vdb_walk_accepts_every_writer_variant)
{
    pbdr_context *ctx = test_context(0);
    const char *path = test_path("variant.vdb");
    int failed = 0;
    for (int v = 0; v < grid_vdb_variant_count(); v++) {
        REQUIRE_OK(ctx, grid_vdb_write_variant(ctx, path, v));
        grid g;
        if (grid_load_vdb(ctx, path, "density", &g) != PBDR_OK) {
            test_fail(__FILE__, __LINE__, "variant %d: %s", v, pbdr_last_error(ctx));
            failed++;
            continue;
        }
        size_t n = 0;
        int *ijk = NULL, channels = 0;
        float *want = NULL;
        REQUIRE_OK(ctx, grid_vdb_openvdb_active(ctx, path, "density", &n, &ijk, &want, &channels));
        CHECK_MSG(g.channels == channels, "variant %d: %d channels, OpenVDB %d", v, g.channels, channels);
        CHECK_MSG(n > 500, "variant %d: only %zu active voxels", v, n);
        size_t differ = 0;
        for (size_t i = 0; i < n && g.channels == channels; i++) {
            float got[3];
            grid_voxel(&g, ijk[3 * i], ijk[3 * i + 1], ijk[3 * i + 2], got);
            for (int c = 0; c < channels; c++)
                differ += got[c] != want[(size_t)channels * i + c];
        }
        CHECK_MSG(differ == 0, "variant %d: %zu of %zu active values differ from OpenVDB's", v, differ, n);
        free(ijk);
        free(want);
        grid_free(&g);
    }
    CHECK_MSG(failed == 0, "%d of %d valid files refused", failed, grid_vdb_variant_count());
    pbdr_context_release(ctx);
}

/* A grid whose active tiles would take more than the context's
 * max_grid_bytes is refused before its bricks are allocated, naming the
 * file and the limit; under the default limit the same file loads. */
TEST(vdb_grid_memory_limit)
{
    const char *path = test_path("tiles.vdb");
    pbdr_context *ctx = test_context(0);
    REQUIRE_OK(ctx, grid_vdb_write_variant(ctx, path, 0)); /* full tree: ~0.5 MB of bricks */
    grid g;
    REQUIRE_OK(ctx, grid_load_vdb(ctx, path, "density", &g));
    const size_t stored = g.brick_count * GRID_BRICK_VOXELS * sizeof(float);
    grid_free(&g);
    pbdr_context_release(ctx);

    pbdr_context_options o;
    pbdr_context_options_init(&o);
    o.max_grid_bytes = stored - 1;
    REQUIRE_OK(NULL, pbdr_context_create(&o, &ctx));
    expect_load_failure(ctx, path, "density", PBDR_ERROR_LIMIT, "max_grid_bytes");
    o.max_grid_bytes = stored;
    pbdr_context_release(ctx);
    REQUIRE_OK(NULL, pbdr_context_create(&o, &ctx));
    REQUIRE_OK(ctx, grid_load_vdb(ctx, path, "density", &g));
    grid_free(&g);
    pbdr_context_release(ctx);
}

/* A corrupted byte anywhere, or a cut anywhere, in files of several writer
 * settings: every load either succeeds or fails with a message naming the
 * file, and (in the sanitized run) touches no memory it should not. */
TEST(vdb_mutated_files_fail_cleanly)
{
    pbdr_context *ctx = test_context(0);
    const char *path = test_path("variant.vdb"), *bad = test_path("mutated.vdb");
    const int variants[] = {29, 31, 40, 48, 49}; /* blosc+mask, zip half, zip+mask vec3, instance, stream */
    rng r = rng_seed(11, 0);
    long loads = 0, refused = 0, unnamed = 0;
    for (size_t vi = 0; vi < sizeof variants / sizeof variants[0]; vi++) {
        REQUIRE_OK(ctx, grid_vdb_write_variant(ctx, path, variants[vi]));
        const long size = file_size(path);
        unsigned char *bytes = malloc((size_t)size), *copy = malloc((size_t)size);
        FILE *f = fopen(path, "rb");
        const int read_all = f && fread(bytes, 1, (size_t)size, f) == (size_t)size;
        if (f)
            fclose(f);
        if (!read_all) {
            test_fail(__FILE__, __LINE__, "cannot read back %s", path);
            exit(1);
        }
        /* every byte of the first 640 (header, metadata, transform, root), then a
         * sample; half of that in the (4x slower) sanitized run */
        const int head = test_sanitized() ? 320 : 640, tries = head + (test_sanitized() ? 200 : 400);
        for (int t = 0; t < tries; t++) {
            const long at = t < head ? t : (long)(rng_next(&r) * (float)size);
            if (at >= size)
                continue;
            const int cut = t % 7 == 6; /* some tries truncate instead */
            memcpy(copy, bytes, (size_t)size);
            static const unsigned char patterns[] = {0xff, 0x00, 0x80, 0x7f, 0x01, 0x40};
            copy[at] = t % 3 == 0 ? (unsigned char)(bytes[at] ^ 0xff) : patterns[(t / 3) % 6];
            test_write_bytes(bad, copy, (size_t)(cut ? at : size));
            grid g;
            loads++;
            if (grid_load_vdb(ctx, bad, "density", &g) == PBDR_OK) {
                grid_free(&g);
            } else {
                refused++;
                unnamed += strncmp(pbdr_last_error(ctx), bad, strlen(bad)) != 0;
            }
        }
        free(bytes);
        free(copy);
    }
    printf("    %ld mutated loads, %ld refused\n", loads, refused);
    CHECK_MSG(unnamed == 0, "%ld failures without the file's name", unnamed);
    CHECK_MSG(refused > loads / 4, "only %ld of %ld corrupted files refused", refused, loads);
    remove(bad);
    pbdr_context_release(ctx);
}

/* A failed save leaves neither a temporary nor a partial file, and keeps an
 * existing file as it was. */
TEST(vdb_save_failures)
{
    pbdr_context *ctx = test_context(0);
    grid g;
    const float bg[3] = {0, 0, 0};
    make_blob(ctx, &g, 1, bg);

    const char *nodir = test_path("no/such/folder/x.vdb");
    CHECK(grid_save_vdb(ctx, nodir, NULL, &g) == PBDR_ERROR_IO);
    CHECK_MSG(strstr(pbdr_last_error(ctx), nodir) != NULL, "message: %s", pbdr_last_error(ctx));

    const char *path = test_path("keep.vdb");
    REQUIRE_OK(ctx, grid_save_vdb(ctx, path, NULL, &g));
    long size = file_size(path);
    mat4 projective = g.index_to_world;
    projective.m[12] = 0.5; /* not affine */
    g.index_to_world = projective;
    CHECK(grid_save_vdb(ctx, path, NULL, &g) == PBDR_ERROR_INVALID_ARGUMENT);
    CHECK_MSG(strstr(pbdr_last_error(ctx), path) != NULL, "message: %s", pbdr_last_error(ctx));
    CHECK(file_size(path) == size);
    CHECK(!test_dir_has_temp_file(test_tmpdir()));
    grid back;
    REQUIRE_OK(ctx, grid_load_vdb(ctx, path, NULL, &back));
    grid_free(&back);

    g.channels = 2;
    CHECK(grid_save_vdb(ctx, path, NULL, &g) == PBDR_ERROR_UNSUPPORTED);
    g.channels = 1;
    grid_free(&g);
    pbdr_context_release(ctx);
}

/* Timing of a 128^3 grid with every voxel active (printed, not asserted). */
TEST(vdb_load_dense_128)
{
    pbdr_context *ctx = test_context(0);
    grid g, back;
    const int origin[3] = {-64, -64, -64}, res[3] = {128, 128, 128};
    const float bg[3] = {0, 0, 0};
    REQUIRE_OK(ctx, grid_create_empty(ctx, &g, origin, res, 1, bg, GRID_OUTSIDE_BACKGROUND));
    for (int k = 0; k < 128; k++)
        for (int j = 0; j < 128; j++)
            for (int i = 0; i < 128; i++) {
                float v = 1.0f + 0.001f * (float)(i + 2 * j + 3 * k);
                REQUIRE_OK(ctx, grid_set_voxel(ctx, &g, i - 64, j - 64, k - 64, &v));
            }
    const char *path = test_path("dense.vdb");
    struct timespec t0, t1, t2;
    clock_gettime(CLOCK_MONOTONIC, &t0);
    REQUIRE_OK(ctx, grid_save_vdb(ctx, path, NULL, &g));
    clock_gettime(CLOCK_MONOTONIC, &t1);
    REQUIRE_OK(ctx, grid_load_vdb(ctx, path, NULL, &back));
    clock_gettime(CLOCK_MONOTONIC, &t2);
    fprintf(stderr, "    128^3 dense: save %.3f s, load %.3f s (%ld bytes)\n",
            (t1.tv_sec - t0.tv_sec) + 1e-9 * (t1.tv_nsec - t0.tv_nsec),
            (t2.tv_sec - t1.tv_sec) + 1e-9 * (t2.tv_nsec - t1.tv_nsec), file_size(path));
    CHECK(back.res[0] == 128 && back.res[1] == 128 && back.res[2] == 128);
    CHECK(back.brick_count == 16 * 16 * 16);
    float v;
    grid_voxel(&back, 63, 63, 63, &v);
    CHECK(v == 1.0f + 0.001f * (float)(127 + 2 * 127 + 3 * 127));
    grid_free(&g);
    grid_free(&back);
    pbdr_context_release(ctx);
}

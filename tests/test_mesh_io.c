/* OBJ / PLY loading and PLY writing (core/mesh_io.c). */
#include "test.h"

#include <stdbool.h>
#include <stdint.h>
#include <string.h>
#include <sys/stat.h>
#include <unistd.h>

#include "core/context.h"
#include "core/image.h"
#include "core/mesh_io.h"

/* Writes bytes to <tmpdir>/name and returns the path (static storage, one per slot). */
static const char *write_file(const char *name, const void *data, size_t size)
{
    static char paths[8][4096];
    static int next;
    char *path = paths[next++ % 8];
    snprintf(path, 4096, "%s/%s", test_tmpdir(), name);
    FILE *fp = fopen(path, "wb");
    if (!fp || fwrite(data, 1, size, fp) != size || fclose(fp) != 0) {
        test_fail(__FILE__, __LINE__, "cannot write %s", path);
        exit(1);
    }
    return path;
}

static const char *write_text(const char *name, const char *text)
{
    return write_file(name, text, strlen(text));
}

typedef pbdr_status (*mesh_loader)(pbdr_context *, const char *, mesh_data *);

/* Loads a file that must be rejected: status st (or any failure when st is
 * PBDR_OK), a message naming the file and containing `expect` (may be NULL). */
static void expect_failure_at(int line, mesh_loader load, const char *name, const void *data, size_t size,
                              pbdr_status st, const char *expect)
{
    pbdr_context *ctx = test_context(0);
    const char *path = write_file(name, data, size);
    mesh_data mesh;
    memset(&mesh, 0xAB, sizeof mesh);
    pbdr_status got = load(ctx, path, &mesh);
    const char *msg = pbdr_last_error(ctx);
    if (got == PBDR_OK)
        test_fail(__FILE__, line, "%s: loaded, expected a failure", name);
    else if (st != PBDR_OK && got != st)
        test_fail(__FILE__, line, "%s: status %s, expected %s (%s)", name, pbdr_status_string(got),
                  pbdr_status_string(st), msg);
    if (!strstr(msg, name))
        test_fail(__FILE__, line, "%s: message does not name the file: %s", name, msg);
    if (expect && !strstr(msg, expect))
        test_fail(__FILE__, line, "%s: message lacks \"%s\": %s", name, expect, msg);
    if (got != PBDR_OK && (mesh.positions || mesh.indices || mesh.vertex_count))
        test_fail(__FILE__, line, "%s: failed load left data in the output", name);
    mesh_data_free(&mesh);
    pbdr_context_release(ctx);
}

#define EXPECT_FAILURE(load, name, text, st, expect) \
    expect_failure_at(__LINE__, load, name, text, strlen(text), st, expect)

static void check_triangle(const mesh_data *m, size_t f, uint32_t a, uint32_t b, uint32_t c, int line)
{
    if (f >= m->face_count || m->indices[3 * f] != a || m->indices[3 * f + 1] != b || m->indices[3 * f + 2] != c)
        test_fail(__FILE__, line, "triangle %zu is (%u %u %u), expected (%u %u %u)", f,
                  f < m->face_count ? m->indices[3 * f] : 0, f < m->face_count ? m->indices[3 * f + 1] : 0,
                  f < m->face_count ? m->indices[3 * f + 2] : 0, a, b, c);
}
#define CHECK_TRIANGLE(m, f, a, b, c) check_triangle(m, f, a, b, c, __LINE__)

static void check_vec(const float *got, const float *want, int n, int line)
{
    for (int i = 0; i < n; i++)
        if (got[i] != want[i])
            test_fail(__FILE__, line, "component %d is %.9g, expected %.9g", i, got[i], want[i]);
}
#define CHECK_VEC3(got, x, y, z) check_vec(got, (const float[]){x, y, z}, 3, __LINE__)
#define CHECK_VEC2(got, x, y) check_vec(got, (const float[]){x, y}, 2, __LINE__)

/* ----------------------------------------------------------------------- OBJ */

TEST(mesh_obj_quad_fan)
{
    pbdr_context *ctx = test_context(0);
    const char *path = write_text("quad.obj", "# a unit quad\n"
                                              "v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\n"
                                              "f 1 2 3 4\n");
    mesh_data m;
    REQUIRE_OK(ctx, mesh_load_obj(ctx, path, &m));
    CHECK(m.vertex_count == 4);
    CHECK(m.face_count == 2);
    CHECK_TRIANGLE(&m, 0, 0, 1, 2);
    CHECK_TRIANGLE(&m, 1, 0, 2, 3);
    CHECK_VEC3(m.positions + 0, 0, 0, 0);
    CHECK_VEC3(m.positions + 3, 1, 0, 0);
    CHECK_VEC3(m.positions + 6, 1, 1, 0);
    CHECK_VEC3(m.positions + 9, 0, 1, 0);
    CHECK(!m.normals && !m.uvs && !m.colors);
    mesh_data_free(&m);
    CHECK(!m.positions && !m.indices && m.vertex_count == 0);
    pbdr_context_release(ctx);
}

TEST(mesh_obj_pentagon_fan)
{
    pbdr_context *ctx = test_context(0);
    const char *path = write_text("penta.obj", "v 0 0 0\nv 1 0 0\nv 2 1 0\nv 1 2 0\nv 0 1 0\nf 1 2 3 4 5\n");
    mesh_data m;
    REQUIRE_OK(ctx, mesh_load_obj(ctx, path, &m));
    CHECK(m.face_count == 3);
    CHECK_TRIANGLE(&m, 0, 0, 1, 2);
    CHECK_TRIANGLE(&m, 1, 0, 2, 3);
    CHECK_TRIANGLE(&m, 2, 0, 3, 4);
    mesh_data_free(&m);
    pbdr_context_release(ctx);
}

/* One output vertex per distinct (v, vt, vn), numbered in order of first use
 * in faces; v entries no face uses are dropped. */
TEST(mesh_obj_dedup_first_use_order)
{
    pbdr_context *ctx = test_context(0);
    const char *path = write_text("dedup.obj", "v 9 9 9\n" /* v1: never used */
                                               "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 1 1 0\n"
                                               "vn 0 0 1\nvn 0 0 -1\n"
                                               "f 3//1 2//1 4//1\n"  /* new: 0 1 2 */
                                               "f 3//2 4//2 5//2\n"  /* new: 3 4 5 (other vn) */
                                               "f 2//1 3//1 5//1\n"); /* 1 0 again, 6 new */
    mesh_data m;
    REQUIRE_OK(ctx, mesh_load_obj(ctx, path, &m));
    CHECK(m.vertex_count == 7);
    CHECK(m.face_count == 3);
    CHECK_TRIANGLE(&m, 0, 0, 1, 2);
    CHECK_TRIANGLE(&m, 1, 3, 4, 5);
    CHECK_TRIANGLE(&m, 2, 1, 0, 6);
    CHECK(m.normals != NULL);
    if (m.vertex_count == 7 && m.normals) {
        CHECK_VEC3(m.positions + 0, 1, 0, 0);
        CHECK_VEC3(m.positions + 3, 0, 0, 0);
        CHECK_VEC3(m.positions + 9, 1, 0, 0);
        CHECK_VEC3(m.normals + 0, 0, 0, 1);
        CHECK_VEC3(m.normals + 9, 0, 0, -1);
        CHECK_VEC3(m.positions + 18, 1, 1, 0);
        CHECK_VEC3(m.normals + 18, 0, 0, 1);
    }
    mesh_data_free(&m);
    pbdr_context_release(ctx);
}

TEST(mesh_obj_same_position_two_normals)
{
    pbdr_context *ctx = test_context(0);
    const char *path = write_text("twonormals.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\n"
                                                    "vn 0 0 1\nvn 1 0 0\n"
                                                    "f 1//1 2//1 3//1\n"
                                                    "f 1//2 3//2 2//2\n");
    mesh_data m;
    REQUIRE_OK(ctx, mesh_load_obj(ctx, path, &m));
    CHECK(m.vertex_count == 6);
    CHECK_TRIANGLE(&m, 0, 0, 1, 2);
    CHECK_TRIANGLE(&m, 1, 3, 4, 5);
    CHECK(m.normals != NULL);
    if (m.normals) {
        CHECK_VEC3(m.positions + 0, 0, 0, 0);
        CHECK_VEC3(m.positions + 9, 0, 0, 0); /* vertex 3 is v1 again, with vn2 */
        CHECK_VEC3(m.normals + 0, 0, 0, 1);
        CHECK_VEC3(m.normals + 9, 1, 0, 0);
        CHECK_VEC3(m.positions + 12, 0, 1, 0); /* first use order: 1, 3, 2 */
        CHECK_VEC3(m.positions + 15, 1, 0, 0);
    }
    mesh_data_free(&m);
    pbdr_context_release(ctx);
}

TEST(mesh_obj_negative_indices)
{
    pbdr_context *ctx = test_context(0);
    const char *path = write_text("neg.obj", "v 5 5 5\n"
                                             "v 0 0 0\nv 1 0 0\nv 1 1 0\n"
                                             "vt 0 0\nvt 1 0\nvt 1 1\n"
                                             "f -3/-3 -2/-2 -1/-1\n"
                                             "v 0 1 0\n"
                                             "f 2 4 -1\n");
    mesh_data m;
    REQUIRE_OK(ctx, mesh_load_obj(ctx, path, &m));
    CHECK(m.face_count == 2);
    CHECK(m.vertex_count == 6); /* (2,1),(3,2),(4,3) and (2,-),(4,-),(5,-) */
    CHECK_TRIANGLE(&m, 0, 0, 1, 2);
    CHECK_TRIANGLE(&m, 1, 3, 4, 5);
    CHECK_VEC3(m.positions + 0, 0, 0, 0);
    CHECK_VEC3(m.positions + 6, 1, 1, 0);
    CHECK_VEC3(m.positions + 15, 0, 1, 0);
    mesh_data_free(&m);
    pbdr_context_release(ctx);
}

/* The loader keeps vt as stored; Mitsuba's flip_tex_coords (v -> 1 - v,
 * default true) is applied by the obj plugin in the scene builder. */
TEST(mesh_obj_texcoords_as_stored)
{
    pbdr_context *ctx = test_context(0);
    const char *path = write_text("uv.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\n"
                                            "vt 0.25 0.125\nvt 0.5 1\nvt 0.75\n"
                                            "vn 0 0 1\n"
                                            "f 1/1/1 2/2/1 3/3/1\n");
    mesh_data m;
    REQUIRE_OK(ctx, mesh_load_obj(ctx, path, &m));
    CHECK(m.uvs && m.normals);
    if (m.uvs) {
        CHECK_VEC2(m.uvs + 0, 0.25f, 0.125f);
        CHECK_VEC2(m.uvs + 2, 0.5f, 1.0f);
        CHECK_VEC2(m.uvs + 4, 0.75f, 0.0f); /* missing v defaults to 0 */
    }
    mesh_data_free(&m);
    pbdr_context_release(ctx);
}

TEST(mesh_obj_mixed_normals_dropped)
{
    pbdr_context *ctx = test_context(0);
    const char *path = write_text("mixed.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nvn 0 0 1\nvt 0.5 0.5\n"
                                               "f 1//1 2//1 3//1\n"
                                               "f 1/1 3 2\n");
    mesh_data m;
    REQUIRE_OK(ctx, mesh_load_obj(ctx, path, &m));
    CHECK(m.face_count == 2);
    CHECK(m.normals == NULL); /* one corner lacks a normal: all are dropped */
    CHECK(m.uvs != NULL);     /* any vt keeps uvs; corners without get (0, 0) */
    if (m.uvs) {
        CHECK_VEC2(m.uvs + 0, 0, 0);
        CHECK_VEC2(m.uvs + 6, 0.5f, 0.5f);
    }
    mesh_data_free(&m);
    pbdr_context_release(ctx);
}

TEST(mesh_obj_skips_other_statements)
{
    pbdr_context *ctx = test_context(0);
    const char *path = write_text("misc.obj", "# comment\r\n"
                                              "mtllib scene.mtl\r\n"
                                              "o thing\r\n"
                                              "g group one\r\n"
                                              "\r\n"
                                              "   \t\r\n"
                                              "v\t0 0 0 1\r\n"       /* w ignored */
                                              "  v 1 0 0 0.5 0.5 0.5\r\n" /* vertex colours ignored */
                                              "v 0 1e0 0\r\n"
                                              "v 1 1 -0\r\n"
                                              "vp 0.5 0.5\r\n"
                                              "s off\r\n"
                                              "usemtl red\r\n"
                                              "l 1 2\r\n"
                                              "p 1\r\n"
                                              "curv 0 1 1 2\r\n"
                                              "f 1 2 3\r\n"
                                              "f\t2 4 3"); /* no final newline */
    mesh_data m;
    REQUIRE_OK(ctx, mesh_load_obj(ctx, path, &m));
    CHECK(m.face_count == 2);
    CHECK(m.vertex_count == 4);
    CHECK_TRIANGLE(&m, 1, 1, 3, 2);
    CHECK_VEC3(m.positions + 6, 0, 1, 0);
    mesh_data_free(&m);
    pbdr_context_release(ctx);
}

TEST(mesh_obj_number_formats)
{
    pbdr_context *ctx = test_context(0);
    const char *path = write_text("numbers.obj", "v 1.5e2 -2.5E-1 +.5\nv 3. 0.000001 123456789\n"
                                                 "v -0.1 1e-40 12345678901234567890123\nf 1 2 3\n");
    mesh_data m;
    REQUIRE_OK(ctx, mesh_load_obj(ctx, path, &m));
    CHECK_VEC3(m.positions, 150.0f, -0.25f, 0.5f);
    CHECK(m.positions[3] == 3.0f && m.positions[4] == 0.000001f && m.positions[5] == 123456789.0f);
    CHECK(m.positions[6] == -0.1f);
    CHECK(m.positions[7] == 1e-40f);
    CHECK_NEAR(m.positions[8], 1.2345678901234568e22, 1e16);
    mesh_data_free(&m);
    pbdr_context_release(ctx);
}

/* A (N x N)-cell grid of quads, i.e. 2 N^2 triangles. */
static char *grid_obj_text(int n, size_t *size)
{
    size_t cap = (size_t)(n + 1) * (n + 1) * 40 + (size_t)n * n * 48 + 64, len = 0;
    char *text = malloc(cap);
    for (int y = 0; y <= n; y++)
        for (int x = 0; x <= n; x++)
            len += (size_t)snprintf(text + len, cap - len, "v %d %d %.4f\n", x, y, 0.25 * ((x + y) % 4));
    for (int y = 0; y < n; y++)
        for (int x = 0; x < n; x++) {
            int a = y * (n + 1) + x + 1;
            len += (size_t)snprintf(text + len, cap - len, "f %d %d %d %d\n", a, a + 1, a + n + 2, a + n + 1);
        }
    *size = len;
    return text;
}

static void check_grid(const mesh_data *m, int n)
{
    CHECK(m->face_count == 2 * (size_t)n * n);
    CHECK(m->vertex_count == (size_t)(n + 1) * (n + 1));
    if (m->face_count != 2 * (size_t)n * n)
        return;
    size_t bad = 0;
    for (size_t f = 0; f < m->face_count; f++) {
        int cell = (int)(f / 2), x = cell % n, y = cell / n;
        /* quad corners (x,y) (x+1,y) (x+1,y+1) (x,y+1), fanned from the first */
        int cx[3] = {x, x + 1, x + (f % 2 ? 0 : 1)}, cy[3] = {y, y + (f % 2), y + 1};
        if (f % 2) {
            cx[1] = x + 1;
            cy[1] = y + 1;
            cx[2] = x;
            cy[2] = y + 1;
        }
        for (int k = 0; k < 3; k++) {
            uint32_t i = m->indices[3 * f + k];
            const float *p = m->positions + 3 * (size_t)i;
            float z = 0.25f * (float)((cx[k] + cy[k]) % 4);
            if (i >= m->vertex_count || p[0] != (float)cx[k] || p[1] != (float)cy[k] || p[2] != z)
                bad++;
        }
    }
    CHECK_MSG(bad == 0, "%zu triangle corners have wrong positions", bad);
}

TEST(mesh_obj_large_grid)
{
    pbdr_context *ctx = test_context(0);
    const int n = 317; /* 200978 triangles */
    size_t size;
    char *text = grid_obj_text(n, &size);
    const char *path = write_file("grid.obj", text, size);
    free(text);
    mesh_data m;
    REQUIRE_OK(ctx, mesh_load_obj(ctx, path, &m));
    check_grid(&m, n);
    mesh_data_free(&m);
    pbdr_context_release(ctx);
}

TEST(mesh_obj_errors)
{
    EXPECT_FAILURE(mesh_load_obj, "range.obj", "v 0 0 0\nv 1 0 0\n# c\nf 1 2 9\n", PBDR_ERROR_PARSE,
                   "range.obj:4: face vertex index 9 out of range (2 vertices)");
    EXPECT_FAILURE(mesh_load_obj, "zero.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 0 1 2\n", PBDR_ERROR_PARSE,
                   "zero.obj:4:");
    EXPECT_FAILURE(mesh_load_obj, "negrange.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nf -1 -2 -4\n", PBDR_ERROR_PARSE,
                   "negrange.obj:4:");
    EXPECT_FAILURE(mesh_load_obj, "vtrange.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nvt 0 0\nf 1/1 2/2 3/1\n",
                   PBDR_ERROR_PARSE, "vtrange.obj:5:");
    EXPECT_FAILURE(mesh_load_obj, "vnrange.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1//1 2//1 3//1\n",
                   PBDR_ERROR_PARSE, "vnrange.obj:4:");
    EXPECT_FAILURE(mesh_load_obj, "nan.obj", "v 0 0 0\nv nan 0 0\nv 0 1 0\nf 1 2 3\n", PBDR_ERROR_NUMERIC,
                   "nan.obj:2:");
    EXPECT_FAILURE(mesh_load_obj, "inf.obj", "v 0 0 0\nv 1 1e39 0\nv 0 1 0\nf 1 2 3\n", PBDR_ERROR_NUMERIC,
                   "inf.obj:2:");
    EXPECT_FAILURE(mesh_load_obj, "two.obj", "v 0 0 0\nv 1 0 0\nf 1 2\n", PBDR_ERROR_PARSE, "two.obj:3:");
    EXPECT_FAILURE(mesh_load_obj, "short.obj", "v 0 0\n", PBDR_ERROR_PARSE, "short.obj:1:");
    EXPECT_FAILURE(mesh_load_obj, "word.obj", "v 0 0 zero\n", PBDR_ERROR_PARSE, "word.obj:1:");
    EXPECT_FAILURE(mesh_load_obj, "corner.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3x\n", PBDR_ERROR_PARSE,
                   "corner.obj:4:");
    EXPECT_FAILURE(mesh_load_obj, "slashes.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1/ 2/ 3/\n", PBDR_ERROR_PARSE,
                   "slashes.obj:4:");
    EXPECT_FAILURE(mesh_load_obj, "empty.obj", "", PBDR_ERROR_PARSE, NULL);
    EXPECT_FAILURE(mesh_load_obj, "nofaces.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\n", PBDR_ERROR_PARSE, "no faces");
    static const char garbage[] = "\x7f" "ELF\x02\x01\x01\0\0\0\xff\xfe garbage\n\0\0f \x01\nf 1 2 3";
    expect_failure_at(__LINE__, mesh_load_obj, "garbage.obj", garbage, sizeof garbage - 1, PBDR_OK, NULL);

    pbdr_context *ctx = test_context(0);
    mesh_data m;
    char path[4200];
    snprintf(path, sizeof path, "%s/missing.obj", test_tmpdir());
    CHECK(mesh_load_obj(ctx, path, &m) == PBDR_ERROR_IO);
    CHECK(strstr(pbdr_last_error(ctx), "missing.obj") != NULL);
    CHECK(mesh_load_obj(ctx, test_tmpdir(), &m) == PBDR_ERROR_IO); /* a folder */
    pbdr_context_release(ctx);
}

/* ----------------------------------------------------------------------- PLY */

typedef struct byte_buffer { unsigned char *data; size_t len, cap; } byte_buffer;

static void put_bytes(byte_buffer *b, const void *p, size_t n)
{
    if (b->len + n > b->cap) {
        b->cap = 2 * (b->len + n) + 256;
        b->data = realloc(b->data, b->cap);
    }
    memcpy(b->data + b->len, p, n);
    b->len += n;
}

static void put_text(byte_buffer *b, const char *s)
{
    put_bytes(b, s, strlen(s));
}

enum { ASCII, BIN_LE, BIN_BE };

/* One value of PLY type t ("float", "double", "uchar", "char", "short",
 * "ushort", "int", "uint") in the given format. */
static void put_value(byte_buffer *b, int format, const char *t, double v)
{
    if (format == ASCII) {
        char s[64];
        if (!strcmp(t, "float") || !strcmp(t, "double"))
            snprintf(s, sizeof s, "%.9g ", v);
        else
            snprintf(s, sizeof s, "%lld ", (long long)v);
        put_text(b, s);
        return;
    }
    unsigned char raw[8];
    size_t n;
    if (!strcmp(t, "float")) { float f = (float)v; memcpy(raw, &f, n = 4); }
    else if (!strcmp(t, "double")) { memcpy(raw, &v, n = 8); }
    else if (!strcmp(t, "uchar")) { uint8_t x = (uint8_t)v; memcpy(raw, &x, n = 1); }
    else if (!strcmp(t, "char")) { int8_t x = (int8_t)v; memcpy(raw, &x, n = 1); }
    else if (!strcmp(t, "short")) { int16_t x = (int16_t)v; memcpy(raw, &x, n = 2); }
    else if (!strcmp(t, "ushort")) { uint16_t x = (uint16_t)v; memcpy(raw, &x, n = 2); }
    else if (!strcmp(t, "int")) { int32_t x = (int32_t)v; memcpy(raw, &x, n = 4); }
    else { uint32_t x = (uint32_t)v; memcpy(raw, &x, n = 4); }
    /* the tests run on little-endian hosts; big endian is the reverse */
    if (format == BIN_BE)
        for (size_t i = 0; i < n / 2; i++) {
            unsigned char c = raw[i];
            raw[i] = raw[n - 1 - i];
            raw[n - 1 - i] = c;
        }
    put_bytes(b, raw, n);
}

static void end_record(byte_buffer *b, int format)
{
    if (format == ASCII)
        put_text(b, "\n");
}

static const char *const format_names[] = {"ascii", "binary_little_endian", "binary_big_endian"};

static const float sample_pos[5][3] = {{0, 0, 0}, {1, 0, 0}, {1, 1, 0}, {0, 1, 0}, {2, 0.5f, -0.25f}};
static const float sample_nrm[5][3] = {{0, 0, 1}, {0, 0, 1}, {0, 0.5f, 0.75f}, {0, 0, 1}, {0.125f, 0, -1}};
static const int sample_rgb[5][3] = {{255, 0, 51}, {0, 255, 0}, {0, 0, 255}, {10, 20, 30}, {128, 64, 32}};

/* Five vertices, a quad and a triangle, with normals, s/t uvs, uchar colours,
 * and properties / elements the loader must skip (including lists). */
static byte_buffer sample_ply(int format)
{
    byte_buffer b = {0};
    char line[128];
    put_text(&b, "ply\n");
    snprintf(line, sizeof line, "format %s 1.0\n", format_names[format]);
    put_text(&b, line);
    put_text(&b, "comment made by test_mesh_io.c\n"
                 "obj_info nothing to see\n"
                 "element vertex 5\n"
                 "property float x\nproperty float y\nproperty float z\n"
                 "property short quality\n"
                 "property float nx\nproperty float ny\nproperty float nz\n"
                 "property list uchar int extra_list\n"
                 "property float s\nproperty float t\n"
                 "property uchar red\nproperty uchar green\nproperty uchar blue\n"
                 "element edge 2\nproperty int vertex1\nproperty int vertex2\n"
                 "element face 2\n"
                 "property uchar flags\n"
                 "property list uchar int vertex_indices\n"
                 "property list uchar float texcoord\n"
                 "end_header\n");
    for (int i = 0; i < 5; i++) {
        for (int k = 0; k < 3; k++)
            put_value(&b, format, "float", sample_pos[i][k]);
        put_value(&b, format, "short", i * 10 - 20);
        for (int k = 0; k < 3; k++)
            put_value(&b, format, "float", sample_nrm[i][k]);
        put_value(&b, format, "uchar", i);
        for (int k = 0; k < i; k++)
            put_value(&b, format, "int", 1000 + k);
        put_value(&b, format, "float", 0.25 * i);
        put_value(&b, format, "float", 1 - 0.125 * i);
        for (int k = 0; k < 3; k++)
            put_value(&b, format, "uchar", sample_rgb[i][k]);
        end_record(&b, format);
    }
    for (int i = 0; i < 2; i++) {
        put_value(&b, format, "int", i);
        put_value(&b, format, "int", i + 1);
        end_record(&b, format);
    }
    static const int quad[] = {0, 1, 2, 3}, tri[] = {1, 4, 2};
    put_value(&b, format, "uchar", 7);
    put_value(&b, format, "uchar", 4);
    for (int k = 0; k < 4; k++)
        put_value(&b, format, "int", quad[k]);
    put_value(&b, format, "uchar", 8);
    for (int k = 0; k < 8; k++)
        put_value(&b, format, "float", 0.5 * k);
    end_record(&b, format);
    put_value(&b, format, "uchar", 1);
    put_value(&b, format, "uchar", 3);
    for (int k = 0; k < 3; k++)
        put_value(&b, format, "int", tri[k]);
    put_value(&b, format, "uchar", 0);
    end_record(&b, format);
    return b;
}

static bool same_floats(const float *a, const float *b, size_t n)
{
    return (!a && !b) || (a && b && memcmp(a, b, n * sizeof(float)) == 0);
}

static bool same_mesh(const mesh_data *a, const mesh_data *b)
{
    return a->vertex_count == b->vertex_count && a->face_count == b->face_count &&
           same_floats(a->positions, b->positions, 3 * a->vertex_count) &&
           same_floats(a->normals, b->normals, 3 * a->vertex_count) &&
           same_floats(a->uvs, b->uvs, 2 * a->vertex_count) &&
           same_floats(a->colors, b->colors, 3 * a->vertex_count) &&
           memcmp(a->indices, b->indices, 3 * a->face_count * sizeof(uint32_t)) == 0;
}

TEST(mesh_ply_formats_agree)
{
    pbdr_context *ctx = test_context(0);
    mesh_data m[3];
    for (int f = 0; f < 3; f++) {
        byte_buffer b = sample_ply(f);
        char name[32];
        snprintf(name, sizeof name, "sample_%d.ply", f);
        const char *path = write_file(name, b.data, b.len);
        free(b.data);
        REQUIRE_OK(ctx, mesh_load_ply(ctx, path, &m[f]));
    }
    mesh_data *a = &m[0];
    CHECK(a->vertex_count == 5);
    CHECK(a->face_count == 3);
    CHECK_TRIANGLE(a, 0, 0, 1, 2);
    CHECK_TRIANGLE(a, 1, 0, 2, 3);
    CHECK_TRIANGLE(a, 2, 1, 4, 2);
    CHECK(a->normals && a->uvs && a->colors);
    if (a->normals && a->uvs && a->colors)
        for (int i = 0; i < 5; i++) {
            check_vec(a->positions + 3 * i, sample_pos[i], 3, __LINE__);
            check_vec(a->normals + 3 * i, sample_nrm[i], 3, __LINE__);
            CHECK_VEC2(a->uvs + 2 * i, 0.25f * i, 1 - 0.125f * i); /* kept as stored */
            for (int k = 0; k < 3; k++)
                CHECK_NEAR(a->colors[3 * i + k], srgb_to_linear(sample_rgb[i][k] / 255.f), 1e-7);
        }
    if (a->colors)
        CHECK(a->colors[0] == 1.0f && a->colors[1] == 0.0f);
    CHECK_MSG(same_mesh(&m[0], &m[1]), "ascii and binary_little_endian differ");
    CHECK_MSG(same_mesh(&m[0], &m[2]), "ascii and binary_big_endian differ");
    for (int f = 0; f < 3; f++)
        mesh_data_free(&m[f]);
    pbdr_context_release(ctx);
}

TEST(mesh_ply_attribute_names_and_types)
{
    pbdr_context *ctx = test_context(0);
    static const char *const uv_names[][2] = {{"u", "v"}, {"s", "t"}, {"texture_u", "texture_v"},
                                              {"texture_s", "texture_t"}};
    for (int n = 0; n < 4; n++)
        for (int f = 0; f < 3; f++) {
            byte_buffer b = {0};
            char text[512];
            snprintf(text, sizeof text,
                     "ply\nformat %s 1.0\nelement vertex 3\n"
                     "property double x\nproperty float32 y\nproperty int16 z\n"
                     "property float64 %s\nproperty float %s\n"
                     "property float r\nproperty float g\nproperty float b\n"
                     "element face 1\nproperty list uint8 uint32 vertex_index\nend_header\n",
                     format_names[f], uv_names[n][0], uv_names[n][1]);
            put_text(&b, text);
            for (int i = 0; i < 3; i++) {
                put_value(&b, f, "double", 0.5 * i);
                put_value(&b, f, "float", -i);
                put_value(&b, f, "short", -300 * i);
                put_value(&b, f, "double", 0.125 * i);
                put_value(&b, f, "float", 0.75);
                put_value(&b, f, "float", 2.0); /* float colours kept as they are */
                put_value(&b, f, "float", 0.5);
                put_value(&b, f, "float", 0);
                end_record(&b, f);
            }
            put_value(&b, f, "uchar", 3);
            for (int k = 0; k < 3; k++)
                put_value(&b, f, "uint", 2 - k);
            end_record(&b, f);
            const char *path = write_file("names.ply", b.data, b.len);
            free(b.data);
            mesh_data m;
            REQUIRE_OK(ctx, mesh_load_ply(ctx, path, &m));
            CHECK(m.uvs && m.colors && !m.normals);
            CHECK_TRIANGLE(&m, 0, 2, 1, 0);
            if (m.uvs && m.colors) {
                CHECK_VEC3(m.positions + 6, 1.0f, -2.0f, -600.0f);
                CHECK_VEC2(m.uvs + 4, 0.25f, 0.75f);
                CHECK_VEC3(m.colors + 3, 2.0f, 0.5f, 0.0f);
            }
            mesh_data_free(&m);
        }
    pbdr_context_release(ctx);
}

/* Deterministic pseudo-random bits for generated data. */
static uint32_t lcg_next(uint64_t *state)
{
    *state = *state * 6364136223846793005ull + 1442695040888963407ull;
    return (uint32_t)(*state >> 33);
}

static float random_float(uint64_t *state)
{
    /* finite floats of all magnitudes, including -0 and denormals */
    for (;;) {
        uint32_t bits = lcg_next(state) ^ (lcg_next(state) << 16);
        float f;
        memcpy(&f, &bits, 4);
        if (isfinite(f))
            return f;
    }
}

static void fill_random_mesh(mesh_data *m, size_t vc, size_t fc, bool normals, bool uvs, bool colors)
{
    uint64_t s = 12345;
    m->vertex_count = vc;
    m->face_count = fc;
    m->positions = malloc(3 * vc * sizeof(float));
    m->normals = normals ? malloc(3 * vc * sizeof(float)) : NULL;
    m->uvs = uvs ? malloc(2 * vc * sizeof(float)) : NULL;
    m->colors = colors ? malloc(3 * vc * sizeof(float)) : NULL;
    m->indices = malloc(3 * fc * sizeof(uint32_t));
    for (size_t i = 0; i < 3 * vc; i++) {
        m->positions[i] = random_float(&s);
        if (normals)
            m->normals[i] = random_float(&s);
        if (colors)
            m->colors[i] = (float)(lcg_next(&s) % 1000) / 999.0f;
    }
    for (size_t i = 0; uvs && i < 2 * vc; i++)
        m->uvs[i] = random_float(&s);
    for (size_t i = 0; i < 3 * fc; i++)
        m->indices[i] = lcg_next(&s) % vc;
}

TEST(mesh_ply_write_read_roundtrip)
{
    pbdr_context *ctx = test_context(0);
    for (int variant = 0; variant < 4; variant++) {
        mesh_data src = {0}, got;
        fill_random_mesh(&src, 1000, 3000, variant & 1, variant & 2, variant == 3);
        char path[4200];
        snprintf(path, sizeof path, "%s/roundtrip.ply", test_tmpdir());
        REQUIRE_OK(ctx, mesh_write_ply(ctx, path, &src));
        REQUIRE_OK(ctx, mesh_load_ply(ctx, path, &got));
        CHECK_MSG(same_mesh(&src, &got), "variant %d: mesh read back differs", variant);
        mesh_data_free(&src);
        mesh_data_free(&got);
    }
    /* only the final file is left behind, no temporary */
    char cmd[4300];
    snprintf(cmd, sizeof cmd, "test \"$(ls -A '%s')\" = roundtrip.ply", test_tmpdir());
    CHECK(system(cmd) == 0);
    pbdr_context_release(ctx);
}

TEST(mesh_ply_write_failures)
{
    pbdr_context *ctx = test_context(0);
    mesh_data m = {0};
    fill_random_mesh(&m, 10, 5, false, false, false);
    char path[4200];
    snprintf(path, sizeof path, "%s/no/such/folder/out.ply", test_tmpdir());
    CHECK(mesh_write_ply(ctx, path, &m) == PBDR_ERROR_IO);
    CHECK(strstr(pbdr_last_error(ctx), "out.ply") != NULL);
    snprintf(path, sizeof path, "%s/bad.ply", test_tmpdir());
    m.indices[7] = 10; /* out of range: nothing is written */
    CHECK(mesh_write_ply(ctx, path, &m) == PBDR_ERROR_INVALID_ARGUMENT);
    CHECK(strstr(pbdr_last_error(ctx), "bad.ply") != NULL);
    struct stat st;
    CHECK(stat(path, &st) != 0);
    mesh_data_free(&m);
    pbdr_context_release(ctx);
}

TEST(mesh_ply_large_grid)
{
    pbdr_context *ctx = test_context(0);
    const int n = 317; /* 200978 triangles */
    size_t size;
    char *text = grid_obj_text(n, &size);
    const char *obj = write_file("grid.obj", text, size);
    free(text);
    mesh_data from_obj, from_ply;
    REQUIRE_OK(ctx, mesh_load_obj(ctx, obj, &from_obj));
    char path[4200];
    snprintf(path, sizeof path, "%s/grid.ply", test_tmpdir());
    REQUIRE_OK(ctx, mesh_write_ply(ctx, path, &from_obj));
    REQUIRE_OK(ctx, mesh_load_ply(ctx, path, &from_ply));
    check_grid(&from_ply, n);
    CHECK(same_mesh(&from_obj, &from_ply));
    mesh_data_free(&from_obj);
    mesh_data_free(&from_ply);
    pbdr_context_release(ctx);
}

static const char *const tri_header_ascii = "ply\nformat ascii 1.0\nelement vertex 3\n"
                                            "property float x\nproperty float y\nproperty float z\n"
                                            "element face 1\nproperty list uchar int vertex_indices\n"
                                            "end_header\n";

TEST(mesh_ply_errors)
{
    /* header: lines 1-9, data from line 10 */
    char text[1024];
    snprintf(text, sizeof text, "%s0 0 0\n1 0 0\n0 1 0\n3 0 1 3\n", tri_header_ascii);
    EXPECT_FAILURE(mesh_load_ply, "range.ply", text, PBDR_ERROR_PARSE, "range.ply:13:");
    EXPECT_FAILURE(mesh_load_ply, "range.ply", text, PBDR_ERROR_PARSE, "out of range (3 vertices)");
    snprintf(text, sizeof text, "%s0 0 0\n1 0 0\n0 1 0\n3 0 -1 2\n", tri_header_ascii);
    EXPECT_FAILURE(mesh_load_ply, "negative.ply", text, PBDR_ERROR_PARSE, "negative.ply:13:");
    snprintf(text, sizeof text, "%s0 0 0\nnan 0 0\n0 1 0\n3 0 1 2\n", tri_header_ascii);
    EXPECT_FAILURE(mesh_load_ply, "nan.ply", text, PBDR_ERROR_NUMERIC, "nan.ply:11:");
    snprintf(text, sizeof text, "%s0 0 0\n1 0 0\n0 1 0\n2 0 1\n", tri_header_ascii);
    EXPECT_FAILURE(mesh_load_ply, "two.ply", text, PBDR_ERROR_PARSE, "two.ply:13:");
    snprintf(text, sizeof text, "%s0 0 0\n1 0 0\n0 1 0\n3 0 1\n", tri_header_ascii);
    EXPECT_FAILURE(mesh_load_ply, "short.ply", text, PBDR_ERROR_PARSE, "truncated");
    snprintf(text, sizeof text, "%s0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n3 0 1 2\n", tri_header_ascii);
    EXPECT_FAILURE(mesh_load_ply, "trailing.ply", text, PBDR_ERROR_PARSE, "trailing.ply:14:");
    snprintf(text, sizeof text, "%s0 0 0\n1 0 0\n0 1 0\n300 0 1 2\n", tri_header_ascii);
    EXPECT_FAILURE(mesh_load_ply, "uchar.ply", text, PBDR_ERROR_PARSE, "uchar.ply:13:");
    snprintf(text, sizeof text, "%s0 0 0\n1 0 0\n0 1 0x\n3 0 1 2\n", tri_header_ascii);
    EXPECT_FAILURE(mesh_load_ply, "word.ply", text, PBDR_ERROR_PARSE, "word.ply:12:");

    EXPECT_FAILURE(mesh_load_ply, "huge.ply",
                   "ply\nformat binary_little_endian 1.0\nelement vertex 1000000000\nproperty float x\n"
                   "property float y\nproperty float z\nelement face 1\n"
                   "property list uchar int vertex_indices\nend_header\n0123456789",
                   PBDR_ERROR_LIMIT, "1000000000");
    EXPECT_FAILURE(mesh_load_ply, "big.ply",
                   "ply\nformat binary_little_endian 1.0\nelement vertex 100000000\nproperty float x\n"
                   "property float y\nproperty float z\nelement face 100000000\n"
                   "property list uchar int vertex_indices\nend_header\n0123456789",
                   PBDR_ERROR_PARSE, "follow the header");
    EXPECT_FAILURE(mesh_load_ply, "bigother.ply",
                   "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\n"
                   "property float y\nproperty float z\nelement face 1\n"
                   "property list uchar int vertex_indices\nelement junk 9223372036854775807\n"
                   "property double a\nend_header\n0 0 0 1 0 0 0 1 0 3 0 1 2\n",
                   PBDR_ERROR_PARSE, "follow the header");
    EXPECT_FAILURE(mesh_load_ply, "type.ply",
                   "ply\nformat ascii 1.0\nelement vertex 3\nproperty half x\nend_header\n",
                   PBDR_ERROR_PARSE, "type.ply:4:");
    EXPECT_FAILURE(mesh_load_ply, "format.ply", "ply\nformat binary_middle_endian 1.0\nend_header\n",
                   PBDR_ERROR_PARSE, "format.ply:2:");
    EXPECT_FAILURE(mesh_load_ply, "noend.ply", "ply\nformat ascii 1.0\nelement vertex 3\n", PBDR_ERROR_PARSE,
                   "end_header");
    EXPECT_FAILURE(mesh_load_ply, "noxyz.ply",
                   "ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\n"
                   "element face 1\nproperty list uchar int vertex_indices\nend_header\n0 0\n3 0 0 0\n",
                   PBDR_ERROR_PARSE, "x, y, z");
    EXPECT_FAILURE(mesh_load_ply, "noface.ply",
                   "ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\n"
                   "property float z\nend_header\n0 0 0\n",
                   PBDR_ERROR_PARSE, "no faces");
    EXPECT_FAILURE(mesh_load_ply, "floatindex.ply",
                   "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\n"
                   "property float z\nelement face 1\nproperty list uchar float vertex_indices\nend_header\n",
                   PBDR_ERROR_PARSE, "integers");
    EXPECT_FAILURE(mesh_load_ply, "empty.ply", "", PBDR_ERROR_PARSE, NULL);
    EXPECT_FAILURE(mesh_load_ply, "notply.ply", "solid cube\nfacet normal 0 0 1\n", PBDR_ERROR_PARSE, "not a PLY");

    /* binary: truncated data, out-of-range index, NaN */
    byte_buffer b = sample_ply(BIN_LE);
    expect_failure_at(__LINE__, mesh_load_ply, "truncated.ply", b.data, b.len - 3, PBDR_ERROR_PARSE, "truncated");
    expect_failure_at(__LINE__, mesh_load_ply, "truncated2.ply", b.data, b.len - 60, PBDR_ERROR_PARSE, NULL);
    size_t header = (size_t)(strstr((char *)b.data, "end_header\n") - (char *)b.data) + 11;
    size_t last_index = b.len - 1 - 4 * 1 - 4; /* last face: uchar 1, uchar 3, int, int, int, uchar 0 */
    int32_t bad = 5;
    memcpy(b.data + last_index, &bad, 4);
    expect_failure_at(__LINE__, mesh_load_ply, "binrange.ply", b.data, b.len, PBDR_ERROR_PARSE, "out of range");
    bad = -1;
    memcpy(b.data + last_index, &bad, 4);
    expect_failure_at(__LINE__, mesh_load_ply, "binneg.ply", b.data, b.len, PBDR_ERROR_PARSE, "out of range");
    free(b.data);
    b = sample_ply(BIN_BE);
    header = (size_t)(strstr((char *)b.data, "end_header\n") - (char *)b.data) + 11;
    memcpy(b.data + header + 4, "\x7f\xc0\x00\x00", 4); /* vertex 0's y = NaN (big endian) */
    expect_failure_at(__LINE__, mesh_load_ply, "binnan.ply", b.data, b.len, PBDR_ERROR_NUMERIC, "non-finite");
    memcpy(b.data + header + 4, "\x7f\x80\x00\x00", 4); /* +Inf */
    expect_failure_at(__LINE__, mesh_load_ply, "bininf.ply", b.data, b.len, PBDR_ERROR_NUMERIC, "non-finite");
    free(b.data);

    pbdr_context *ctx = test_context(0);
    mesh_data m;
    char path[4200];
    snprintf(path, sizeof path, "%s/missing.ply", test_tmpdir());
    CHECK(mesh_load_ply(ctx, path, &m) == PBDR_ERROR_IO);
    CHECK(strstr(pbdr_last_error(ctx), "missing.ply") != NULL);
    pbdr_context_release(ctx);
}

/* Random corruption of valid files must give an error or a valid mesh, never
 * a crash or an out-of-bounds access (run under ASan). */
TEST(mesh_corrupted_inputs_do_not_crash)
{
    pbdr_context *ctx = test_context(0);
    uint64_t s = 777;
    byte_buffer sources[4];
    for (int f = 0; f < 3; f++)
        sources[f] = sample_ply(f);
    sources[3] = (byte_buffer){0};
    put_text(&sources[3], "v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nvt 0 0\nvt 1 1\nvn 0 0 1\n"
                          "f 1/1/1 2/2/1 3/1/1 4/2/1\nf -1//1 -2//1 -3//1\n");
    unsigned char *buf = malloc(4096);
    int loaded = 0;
    for (int iter = 0; iter < 3000; iter++) {
        byte_buffer *src = &sources[iter % 4];
        size_t len = src->len;
        memcpy(buf, src->data, len);
        int edits = 1 + (int)(lcg_next(&s) % 4);
        for (int e = 0; e < edits; e++) {
            size_t at = lcg_next(&s) % len;
            switch (lcg_next(&s) % 4) {
            case 0: buf[at] = (unsigned char)lcg_next(&s); break;
            case 1: buf[at] = "0123456789-./ \n"[lcg_next(&s) % 15]; break;
            case 2: len = at + 1; break;
            default: buf[at] ^= (unsigned char)(1u << (lcg_next(&s) % 8)); break;
            }
        }
        const char *path = write_file(iter % 4 == 3 ? "fuzz.obj" : "fuzz.ply", buf, len);
        mesh_data m;
        pbdr_status st = iter % 4 == 3 ? mesh_load_obj(ctx, path, &m) : mesh_load_ply(ctx, path, &m);
        if (st == PBDR_OK) {
            loaded++;
            for (size_t i = 0; i < 3 * m.face_count; i++)
                if (m.indices[i] >= m.vertex_count) {
                    test_fail(__FILE__, __LINE__, "iteration %d: index out of range accepted", iter);
                    break;
                }
            for (size_t i = 0; i < 3 * m.vertex_count; i++)
                if (!isfinite(m.positions[i])) {
                    test_fail(__FILE__, __LINE__, "iteration %d: non-finite position accepted", iter);
                    break;
                }
        } else if (!strstr(pbdr_last_error(ctx), "fuzz.")) {
            test_fail(__FILE__, __LINE__, "iteration %d: message without file name: %s", iter,
                      pbdr_last_error(ctx));
        }
        mesh_data_free(&m);
    }
    CHECK(loaded > 0); /* some edits are harmless (e.g. inside comments or skipped values) */
    free(buf);
    for (int f = 0; f < 4; f++)
        free(sources[f].data);
    pbdr_context_release(ctx);
}

TEST(mesh_mitsuba_cbox_largebox)
{
    const char *scenes = test_shared_scenes();
    if (!scenes)
        test_skip("no shared scenes folder");
    char path[4200];
    snprintf(path, sizeof path, "%s/mitsuba-cbox/meshes/cbox_largebox.obj", scenes);
    struct stat st;
    if (stat(path, &st) != 0)
        test_skip("no mitsuba-cbox/meshes/cbox_largebox.obj");
    pbdr_context *ctx = test_context(0);
    mesh_data m;
    REQUIRE_OK(ctx, mesh_load_obj(ctx, path, &m));
    /* 6 quads written as 12 triangles over 24 v, each v with one vn */
    CHECK(m.face_count == 12);
    CHECK(m.vertex_count == 24);
    CHECK(m.normals != NULL && m.uvs == NULL);
    CHECK_VEC3(m.positions, 423, 330, 247);
    float lo[3] = {1e30f, 1e30f, 1e30f}, hi[3] = {-1e30f, -1e30f, -1e30f};
    for (size_t i = 0; i < m.vertex_count; i++)
        for (int k = 0; k < 3; k++) {
            lo[k] = fminf(lo[k], m.positions[3 * i + k]);
            hi[k] = fmaxf(hi[k], m.positions[3 * i + k]);
        }
    CHECK_VEC3(lo, 265, 0, 247);
    CHECK_VEC3(hi, 472, 330, 456);
    for (size_t i = 0; m.normals && i < m.vertex_count; i++) {
        const float *n = m.normals + 3 * i;
        CHECK_NEAR(n[0] * n[0] + n[1] * n[1] + n[2] * n[2], 1.0, 1e-5);
    }
    if (m.normals)
        CHECK_VEC3(m.normals + 3 * 23, 0, -1, 0); /* last face group: the bottom */
    mesh_data_free(&m);
    pbdr_context_release(ctx);
}

/* ---------------------------------------------------------------- serialized */

#include <zlib.h>

/* One mesh to write as Mitsuba's .serialized: counts, arrays (NULL: absent)
 * and the flag bits beyond the arrays present. */
typedef struct ser_mesh {
    size_t vc, fc;
    const float *p, *n, *uv, *col;
    const uint32_t *idx;
    bool dp;            /* store the floats as doubles (flag 0x2000, else 0x1000) */
    uint32_t extra_flags;
} ser_mesh;

static void put_u16(byte_buffer *b, uint16_t v) { put_bytes(b, &v, 2); }
static void put_u32(byte_buffer *b, uint32_t v) { put_bytes(b, &v, 4); }
static void put_u64(byte_buffer *b, uint64_t v) { put_bytes(b, &v, 8); }

static void put_reals(byte_buffer *b, const float *v, size_t n, bool dp)
{
    for (size_t i = 0; i < n; i++) {
        if (dp) {
            double d = v[i];
            put_bytes(b, &d, 8);
        } else {
            put_bytes(b, &v[i], 4);
        }
    }
}

/* The file layout of Mitsuba's serialized.cpp (little endian; the tests
 * run on little-endian hosts): per mesh the uint16 magic 0x041C and version,
 * then a zlib stream; then the dictionary of mesh offsets (uint64, version
 * 3: uint32) and the uint32 mesh count, unless with_dictionary is false. */
static byte_buffer serialized_file(const ser_mesh *meshes, int count, int version, bool with_dictionary)
{
    byte_buffer file = {0};
    uint64_t offsets[16];
    for (int k = 0; k < count; k++) {
        const ser_mesh *m = &meshes[k];
        offsets[k] = file.len;
        put_u16(&file, 0x041C);
        put_u16(&file, (uint16_t)version);
        byte_buffer raw = {0};
        uint32_t flags = (m->n ? 0x1u : 0) | (m->uv ? 0x2u : 0) | (m->col ? 0x8u : 0) |
                         (m->dp ? 0x2000u : 0x1000u) | m->extra_flags;
        put_u32(&raw, flags);
        if (version == 4)
            put_bytes(&raw, "mesh name\0", 10);
        put_u64(&raw, m->vc);
        put_u64(&raw, m->fc);
        put_reals(&raw, m->p, 3 * m->vc, m->dp);
        if (m->n)
            put_reals(&raw, m->n, 3 * m->vc, m->dp);
        if (m->uv)
            put_reals(&raw, m->uv, 2 * m->vc, m->dp);
        if (m->col)
            put_reals(&raw, m->col, 3 * m->vc, m->dp);
        put_bytes(&raw, m->idx, 12 * m->fc);
        uLongf zlen = compressBound(raw.len);
        unsigned char *z = malloc(zlen);
        if (compress2(z, &zlen, raw.data, raw.len, 6) != Z_OK) {
            test_fail(__FILE__, __LINE__, "zlib compress2 failed");
            exit(1);
        }
        put_bytes(&file, z, zlen);
        free(z);
        free(raw.data);
    }
    if (with_dictionary) {
        for (int k = 0; k < count; k++) {
            if (version == 3)
                put_u32(&file, (uint32_t)offsets[k]);
            else
                put_u64(&file, offsets[k]);
        }
        put_u32(&file, (uint32_t)count);
    }
    return file;
}

/* A grid mesh of (n+1)^2 vertices with every attribute; values that float
 * and double both hold exactly (multiples of 1/64). */
typedef struct ser_arrays {
    float p[3 * 64], nrm[3 * 64], uv[2 * 64], col[3 * 64];
    uint32_t idx[3 * 98];
    size_t vc, fc;
} ser_arrays;

static void ser_grid(ser_arrays *a, int n, float z)
{
    a->vc = (size_t)(n + 1) * (n + 1);
    a->fc = 2 * (size_t)n * n;
    for (int j = 0, v = 0; j <= n; j++)
        for (int i = 0; i <= n; i++, v++) {
            float *p = a->p + 3 * v;
            p[0] = (float)i / 4, p[1] = (float)j / 8, p[2] = z + (float)((i * j) % 5) / 64;
            float *q = a->nrm + 3 * v;
            q[0] = 0, q[1] = (float)(i % 2) / 2, q[2] = 1;
            a->uv[2 * v] = (float)i / n, a->uv[2 * v + 1] = (float)j / n;
            float *c = a->col + 3 * v;
            c[0] = (float)i / 64, c[1] = (float)j / 64, c[2] = 0.5f;
        }
    for (int j = 0, f = 0; j < n; j++)
        for (int i = 0; i < n; i++, f += 2) {
            uint32_t v0 = (uint32_t)(j * (n + 1) + i), v1 = v0 + 1, v2 = v0 + (uint32_t)n + 2,
                     v3 = v0 + (uint32_t)n + 1;
            uint32_t *t = a->idx + 3 * f;
            t[0] = v0, t[1] = v1, t[2] = v2, t[3] = v0, t[4] = v2, t[5] = v3;
        }
}

static void check_ser_mesh(const mesh_data *m, const ser_mesh *want, int line)
{
    if (m->vertex_count != want->vc || m->face_count != want->fc) {
        test_fail(__FILE__, line, "read %zu vertices / %zu faces, wrote %zu / %zu", m->vertex_count, m->face_count,
                  want->vc, want->fc);
        return;
    }
    if (!same_floats(m->positions, want->p, 3 * want->vc) || !same_floats(m->normals, want->n, 3 * want->vc) ||
        !same_floats(m->uvs, want->uv, 2 * want->vc) || !same_floats(m->colors, want->col, 3 * want->vc) ||
        memcmp(m->indices, want->idx, 12 * want->fc) != 0)
        test_fail(__FILE__, line, "the mesh read back differs from the one written");
    const mesh_attribute *col = mesh_find_attribute(m, "vertex_color");
    if ((col != NULL) != (want->col != NULL) ||
        (col && (col->channels != 3 || !same_floats(col->data, want->col, 3 * want->vc))))
        test_fail(__FILE__, line, "vertex_color attribute %s", col ? "differs from the colours" : "missing or extra");
}

static pbdr_status load_serialized_index(pbdr_context *ctx, const char *path, int64_t index, mesh_data *m)
{
    return mesh_load_serialized(ctx, path, index, m);
}

static pbdr_status load_serialized_0(pbdr_context *ctx, const char *path, mesh_data *m)
{
    return load_serialized_index(ctx, path, 0, m);
}
static pbdr_status load_serialized_1(pbdr_context *ctx, const char *path, mesh_data *m)
{
    return load_serialized_index(ctx, path, 1, m);
}

/* Every combination of normals, uvs, colours and precision, in versions 3 and 4. */
TEST(mesh_serialized_flag_combinations)
{
    pbdr_context *ctx = test_context(0);
    ser_arrays a;
    ser_grid(&a, 3, 0.5f);
    for (int version = 3; version <= 4; version++)
        for (int combo = 0; combo < 16; combo++) {
            ser_mesh m = {a.vc, a.fc, a.p, combo & 1 ? a.nrm : NULL, combo & 2 ? a.uv : NULL,
                          combo & 4 ? a.col : NULL, a.idx, (combo & 8) != 0, 0};
            byte_buffer f = serialized_file(&m, 1, version, combo % 3 != 0);
            const char *path = write_file("combo.serialized", f.data, f.len);
            mesh_data got;
            pbdr_status st = mesh_load_serialized(ctx, path, 0, &got);
            CHECK_MSG(st == PBDR_OK, "version %d combination %d: %s", version, combo, pbdr_last_error(ctx));
            if (st == PBDR_OK) {
                check_ser_mesh(&got, &m, __LINE__);
                CHECK(!got.face_normals);
            }
            mesh_data_free(&got);
            free(f.data);
        }
    pbdr_context_release(ctx);
}

/* shape_index picks a mesh through the end-of-file dictionary (uint64
 * offsets in version 4, uint32 in version 3); the flag 0x10 is reported. */
TEST(mesh_serialized_shape_index)
{
    pbdr_context *ctx = test_context(0);
    ser_arrays a[3];
    for (int k = 0; k < 3; k++)
        ser_grid(&a[k], k + 1, (float)k);
    ser_mesh meshes[3] = {
        {a[0].vc, a[0].fc, a[0].p, a[0].nrm, NULL, NULL, a[0].idx, false, 0},
        {a[1].vc, a[1].fc, a[1].p, NULL, a[1].uv, NULL, a[1].idx, true, 0x10},
        {a[2].vc, a[2].fc, a[2].p, a[2].nrm, a[2].uv, a[2].col, a[2].idx, false, 0},
    };
    for (int version = 3; version <= 4; version++) {
        byte_buffer f = serialized_file(meshes, 3, version, true);
        const char *path = write_file("three.serialized", f.data, f.len);
        for (int k = 0; k < 3; k++) {
            mesh_data got;
            REQUIRE_OK(ctx, mesh_load_serialized(ctx, path, k, &got));
            check_ser_mesh(&got, &meshes[k], __LINE__);
            CHECK(got.face_normals == (k == 1));
            mesh_data_free(&got);
        }
        mesh_data got;
        CHECK(mesh_load_serialized(ctx, path, 3, &got) == PBDR_ERROR_INVALID_ARGUMENT);
        CHECK(strstr(pbdr_last_error(ctx), "three.serialized: shape_index 3 is out of range: the file holds 3 meshes"));
        CHECK(mesh_load_serialized(ctx, path, -1, &got) == PBDR_ERROR_INVALID_ARGUMENT);
        CHECK(strstr(pbdr_last_error(ctx), "three.serialized") && strstr(pbdr_last_error(ctx), "nonnegative"));
        free(f.data);
    }
    pbdr_context_release(ctx);
}

/* Mitsuba's own file (tests/serialized of the data repository), decoded
 * independently: a v4 mesh with normals and uvs, the uvs stored already
 * flipped (they equal the OBJ's with Mitsuba's default flip_tex_coords). */
TEST(mesh_serialized_mitsuba_file)
{
    const char *scenes = test_shared_scenes();
    if (!scenes)
        test_skip("no shared scenes folder");
    char path[4200], obj[4200];
    snprintf(path, sizeof path, "%s/mitsuba-data-tests/tests/serialized/rectangle_normals_uv.serialized", scenes);
    snprintf(obj, sizeof obj, "%s/mitsuba-data-tests/tests/obj/rectangle_normals_uv.obj", scenes);
    struct stat sb;
    if (stat(path, &sb) != 0 || stat(obj, &sb) != 0)
        test_skip("no mitsuba-data-tests/tests/serialized or obj");
    pbdr_context *ctx = test_context(0);
    mesh_data m, o;
    REQUIRE_OK(ctx, mesh_load_serialized(ctx, path, 0, &m));
    CHECK(m.vertex_count == 4 && m.face_count == 2 && m.normals && m.uvs && !m.colors && !m.face_normals);
    if (m.vertex_count == 4 && m.normals && m.uvs) {
        CHECK_VEC3(m.positions, -2.85f, 0, -7.6f);
        CHECK_VEC3(m.positions + 9, 2.85f, 0, -7.6f);
        CHECK_VEC3(m.normals + 6, 0, 1, 0);
        CHECK_TRIANGLE(&m, 1, 0, 2, 3);
        REQUIRE_OK(ctx, mesh_load_obj(ctx, obj, &o));
        for (size_t i = 0; i < 4 && o.vertex_count == 4; i++) {
            for (int k = 0; k < 3; k++)
                CHECK_NEAR(m.positions[3 * i + k], o.positions[3 * i + k], 2e-6);
            CHECK_NEAR(m.uvs[2 * i], o.uvs[2 * i], 1e-6);
            CHECK_NEAR(m.uvs[2 * i + 1], 1.0 - o.uvs[2 * i + 1], 1e-6);
        }
        mesh_data_free(&o);
    }
    mesh_data_free(&m);
    CHECK(mesh_load_serialized(ctx, path, 1, &m) != PBDR_OK); /* one mesh: index 1 is out of range */
    CHECK(strstr(pbdr_last_error(ctx), "out of range"));
    pbdr_context_release(ctx);
}

/* Corrupt, truncated and lying files: each a one-line error naming the file. */
TEST(mesh_serialized_errors)
{
    ser_arrays a;
    ser_grid(&a, 2, 0.f);
    ser_mesh m = {a.vc, a.fc, a.p, a.nrm, a.uv, NULL, a.idx, false, 0};
    byte_buffer good = serialized_file(&m, 1, 4, true);
    unsigned char buf[8192];
    CHECK(good.len < sizeof buf);

    memcpy(buf, good.data, good.len);
    buf[0] = 0x1d;
    expect_failure_at(__LINE__, load_serialized_0, "magic.serialized", buf, good.len, PBDR_ERROR_PARSE,
                      "not a serialized mesh (magic 0x041d");
    memcpy(buf, good.data, good.len);
    buf[2] = 5;
    expect_failure_at(__LINE__, load_serialized_0, "v5.serialized", buf, good.len, PBDR_ERROR_UNSUPPORTED,
                      "version 5 is not supported");
    expect_failure_at(__LINE__, load_serialized_0, "short.serialized", good.data, 3, PBDR_ERROR_PARSE,
                      "not a serialized mesh");
    /* the compressed stream cut short, inside the vertex data */
    expect_failure_at(__LINE__, load_serialized_0, "cut.serialized", good.data, good.len / 2, PBDR_ERROR_PARSE,
                      "truncated");
    /* a flipped byte in the deflate data: zlib's error or its checksum */
    memcpy(buf, good.data, good.len);
    buf[40] ^= 0x55;
    expect_failure_at(__LINE__, load_serialized_0, "bitflip.serialized", buf, good.len, PBDR_OK, NULL);
    /* the dictionary lies: too many meshes, or an offset off any mesh */
    memcpy(buf, good.data, good.len);
    buf[good.len - 4] = 200;
    expect_failure_at(__LINE__, load_serialized_1, "count.serialized", buf, good.len, PBDR_ERROR_PARSE,
                      "announces 200 meshes");
    ser_mesh two[2] = {m, m};
    byte_buffer pair = serialized_file(two, 2, 4, true);
    CHECK(pair.len < sizeof buf);
    memcpy(buf, pair.data, pair.len);
    buf[pair.len - 12] = 7; /* mesh 1's offset */
    expect_failure_at(__LINE__, load_serialized_1, "offset.serialized", buf, pair.len, PBDR_ERROR_PARSE,
                      "offset 7 for mesh 1 does not point at a mesh header");
    buf[pair.len - 12] = 0xff;
    buf[pair.len - 11] = 0xff;
    expect_failure_at(__LINE__, load_serialized_1, "offset2.serialized", buf, pair.len, PBDR_ERROR_PARSE,
                      "outside the file's mesh data");
    free(pair.data);
    /* no dictionary at all, asked for mesh 1 */
    byte_buffer bare = serialized_file(&m, 1, 4, false);
    expect_failure_at(__LINE__, load_serialized_1, "bare.serialized", bare.data, bare.len, PBDR_OK, NULL);
    free(bare.data);

    /* counts no compressed data could hold, before anything is allocated */
    ser_mesh huge = m;
    huge.vc = (size_t)1 << 27;
    huge.fc = 1;
    huge.n = huge.uv = NULL;
    byte_buffer hb = {0};
    put_u16(&hb, 0x041C);
    put_u16(&hb, 4);
    {
        byte_buffer raw = {0};
        put_u32(&raw, 0x1000);
        put_bytes(&raw, "\0", 1);
        put_u64(&raw, huge.vc);
        put_u64(&raw, 1);
        uLongf zlen = compressBound(raw.len);
        unsigned char *z = malloc(zlen);
        CHECK(compress2(z, &zlen, raw.data, raw.len, 6) == Z_OK);
        put_bytes(&hb, z, zlen);
        free(z);
        free(raw.data);
    }
    expect_failure_at(__LINE__, load_serialized_0, "huge.serialized", hb.data, hb.len, PBDR_ERROR_PARSE,
                      "more than its");
    free(hb.data);

    /* out-of-range vertex index; non-finite position; unknown flags */
    uint32_t bad_idx[3 * 8];
    memcpy(bad_idx, a.idx, 12 * a.fc);
    bad_idx[5] = (uint32_t)a.vc;
    ser_mesh bi = m;
    bi.idx = bad_idx;
    byte_buffer f = serialized_file(&bi, 1, 3, true);
    expect_failure_at(__LINE__, load_serialized_0, "index.serialized", f.data, f.len, PBDR_ERROR_PARSE,
                      "triangle 1: vertex index 9 out of range (9 vertices)");
    free(f.data);
    float bad_p[3 * 64];
    memcpy(bad_p, a.p, 12 * a.vc);
    bad_p[7] = NAN;
    ser_mesh bp = m;
    bp.p = bad_p;
    bp.dp = true;
    f = serialized_file(&bp, 1, 4, true);
    expect_failure_at(__LINE__, load_serialized_0, "nan.serialized", f.data, f.len, PBDR_ERROR_NUMERIC,
                      "non-finite value in the vertex positions (entry 7)");
    free(f.data);
    ser_mesh bf = m;
    bf.extra_flags = 0x40;
    f = serialized_file(&bf, 1, 4, true);
    expect_failure_at(__LINE__, load_serialized_0, "flags.serialized", f.data, f.len, PBDR_ERROR_PARSE,
                      "unknown flags 0x40");
    free(f.data);

    pbdr_context *ctx = test_context(0);
    mesh_data got;
    CHECK(mesh_load_serialized(ctx, test_path("missing.serialized"), 0, &got) == PBDR_ERROR_IO);
    CHECK(strstr(pbdr_last_error(ctx), "missing.serialized"));
    pbdr_context_release(ctx);
    free(good.data);
}

/* Random edits of a valid two-mesh file: an error naming the file or a
 * valid mesh, never a crash (run under ASan too). */
TEST(mesh_serialized_corrupted_inputs_do_not_crash)
{
    pbdr_context *ctx = test_context(0);
    ser_arrays a[2];
    ser_grid(&a[0], 2, 0.f);
    ser_grid(&a[1], 3, 1.f);
    ser_mesh meshes[2] = {{a[0].vc, a[0].fc, a[0].p, a[0].nrm, a[0].uv, a[0].col, a[0].idx, false, 0},
                          {a[1].vc, a[1].fc, a[1].p, NULL, a[1].uv, NULL, a[1].idx, true, 0}};
    byte_buffer src = serialized_file(meshes, 2, 4, true);
    unsigned char *buf = malloc(src.len);
    uint64_t s = 4242;
    int loaded = 0, iters = test_sanitized() ? 600 : 2000;
    for (int iter = 0; iter < iters; iter++) {
        size_t len = src.len;
        memcpy(buf, src.data, len);
        int edits = 1 + (int)(lcg_next(&s) % 3);
        for (int e = 0; e < edits; e++) {
            size_t at = lcg_next(&s) % len;
            switch (lcg_next(&s) % 3) {
            case 0: buf[at] = (unsigned char)lcg_next(&s); break;
            case 1: len = at + 1; break;
            default: buf[at] ^= (unsigned char)(1u << (lcg_next(&s) % 8)); break;
            }
        }
        const char *path = write_file("fuzz.serialized", buf, len);
        mesh_data m;
        pbdr_status st = mesh_load_serialized(ctx, path, iter % 2, &m);
        if (st == PBDR_OK) {
            loaded++;
            for (size_t i = 0; i < 3 * m.face_count; i++)
                if (m.indices[i] >= m.vertex_count) {
                    test_fail(__FILE__, __LINE__, "iteration %d: index out of range accepted", iter);
                    break;
                }
        } else if (!strstr(pbdr_last_error(ctx), "fuzz.serialized") || strchr(pbdr_last_error(ctx), '\n')) {
            test_fail(__FILE__, __LINE__, "iteration %d: message not one line naming the file: %s", iter,
                      pbdr_last_error(ctx));
        }
        mesh_data_free(&m);
    }
    CHECK(loaded > 0); /* edits of the other mesh or of unused dictionary bytes are harmless */
    free(buf);
    free(src.data);
    pbdr_context_release(ctx);
}

/* The bound on announced counts lets through what DEFLATE can really do:
 * 10^5 zero vertices and degenerate triangles compress about 1000:1. */
TEST(mesh_serialized_highly_compressed)
{
    pbdr_context *ctx = test_context(0);
    size_t n = 100000;
    float *p = calloc(3 * n, sizeof *p);
    uint32_t *idx = calloc(3 * n, sizeof *idx);
    ser_mesh m = {n, n, p, NULL, NULL, NULL, idx, false, 0};
    byte_buffer f = serialized_file(&m, 1, 4, true);
    CHECK_MSG(f.len * 500 < 24 * n, "compressed to %zu bytes", f.len);
    const char *path = write_file("zeros.serialized", f.data, f.len);
    mesh_data got;
    REQUIRE_OK(ctx, mesh_load_serialized(ctx, path, 0, &got));
    check_ser_mesh(&got, &m, __LINE__);
    mesh_data_free(&got);
    free(f.data);
    free(p);
    free(idx);
    pbdr_context_release(ctx);
}

/* ------------------------------------------------------- PLY mesh attributes */

static const mesh_attribute *expect_attribute(const mesh_data *m, const char *name, int channels, int line)
{
    const mesh_attribute *a = mesh_find_attribute(m, name);
    if (!a)
        test_fail(__FILE__, line, "no attribute '%s'", name);
    else if (a->channels != channels)
        test_fail(__FILE__, line, "attribute '%s' has %d channels, expected %d", name, a->channels, channels);
    return a && a->channels == channels ? a : NULL;
}

/* Mitsuba's grouping (ply.h find_other_fields): r g b a -> vertex_color
 * with integers normalised and sRGB-decoded, <prefix>_x y z -> vertex_<prefix>,
 * _r g b -> vertex_<prefix>_color, _0 1 2 and _1 2 3 and single members; groups
 * of 2 or 4 members, out-of-sequence members and names without a postfix are
 * skipped. Face attributes follow each triangle of a fanned polygon. */
TEST(mesh_ply_attributes_as_mitsuba_groups)
{
    pbdr_context *ctx = test_context(0);
    for (int f = 0; f < 3; f++) {
        byte_buffer b = {0};
        char text[2048];
        snprintf(text, sizeof text,
                 "ply\nformat %s 1.0\nelement vertex 4\n"
                 "property float x\nproperty float y\nproperty float z\n"
                 "property uchar red\nproperty uchar green\nproperty uchar blue\nproperty uchar alpha\n"
                 "property float dir_x\nproperty float dir_y\nproperty float dir_z\n"
                 "property float tint_r\nproperty float tint_g\nproperty float tint_b\n"
                 "property double w_0\n"
                 "property float pair_x\nproperty float pair_y\n"
                 "property float quad_x\nproperty float quad_y\nproperty float quad_z\nproperty float quad_w\n"
                 "property float bad_x\nproperty float bad_z\nproperty float bad_y\n"
                 "property float confidence\n"
                 "property ushort idx_1\nproperty ushort idx_2\nproperty ushort idx_3\n"
                 "element face 2\nproperty list uchar int vertex_indices\nproperty float label_0\n"
                 "property float n_x\nproperty float n_y\nproperty float n_z\nend_header\n",
                 format_names[f]);
        put_text(&b, text);
        for (int i = 0; i < 4; i++) {
            put_value(&b, f, "float", i & 1);
            put_value(&b, f, "float", i >> 1);
            put_value(&b, f, "float", 0);
            for (int k = 0; k < 4; k++)
                put_value(&b, f, "uchar", 60 * i + 10 * k);
            for (int k = 0; k < 3; k++)
                put_value(&b, f, "float", i + 0.25 * k);
            for (int k = 0; k < 3; k++)
                put_value(&b, f, "float", -i - 0.5 * k);
            put_value(&b, f, "double", 0.125 * i);
            for (int k = 0; k < 9; k++)
                put_value(&b, f, "float", 7);
            put_value(&b, f, "float", 9);
            for (int k = 0; k < 3; k++)
                put_value(&b, f, "ushort", 65535 * (k == i % 3));
            end_record(&b, f);
        }
        /* a quad (two triangles) and a triangle */
        put_value(&b, f, "uchar", 4);
        for (int k = 0; k < 4; k++)
            put_value(&b, f, "int", (int[]){0, 1, 3, 2}[k]);
        put_value(&b, f, "float", 0.5);
        for (int k = 0; k < 3; k++)
            put_value(&b, f, "float", k);
        end_record(&b, f);
        put_value(&b, f, "uchar", 3);
        for (int k = 0; k < 3; k++)
            put_value(&b, f, "int", k);
        put_value(&b, f, "float", -2);
        for (int k = 0; k < 3; k++)
            put_value(&b, f, "float", 10 + k);
        end_record(&b, f);
        const char *path = write_file("attributes.ply", b.data, b.len);
        free(b.data);
        mesh_data m;
        REQUIRE_OK(ctx, mesh_load_ply(ctx, path, &m));
        CHECK(m.face_count == 3);
        CHECK_MSG(m.attribute_count == 7, "%zu attributes", m.attribute_count);
        const mesh_attribute *a;
        if ((a = expect_attribute(&m, "vertex_color", 4, __LINE__))) {
            for (int k = 0; k < 4; k++)
                CHECK_NEAR(a->data[4 * 2 + k], srgb_to_linear((120 + 10 * k) / 255.f), 1e-7);
            CHECK_NEAR(a->data[4 * 2], m.colors[3 * 2], 0); /* colors and vertex_color agree */
        }
        if ((a = expect_attribute(&m, "vertex_dir", 3, __LINE__)))
            CHECK_VEC3(a->data + 9, 3.0f, 3.25f, 3.5f);
        if ((a = expect_attribute(&m, "vertex_tint_color", 3, __LINE__)))
            CHECK_VEC3(a->data + 3, -1.0f, -1.5f, -2.0f);
        if ((a = expect_attribute(&m, "vertex_w", 1, __LINE__)))
            CHECK(a->data[3] == 0.375f);
        if ((a = expect_attribute(&m, "vertex_idx", 3, __LINE__)))
            CHECK_VEC3(a->data + 3, 0.0f, 1.0f, 0.0f); /* 65535 normalised, sRGB-decoded: 1 */
        CHECK(!mesh_find_attribute(&m, "vertex_pair") && !mesh_find_attribute(&m, "vertex_quad") &&
              !mesh_find_attribute(&m, "vertex_bad") && !mesh_find_attribute(&m, "vertex_confidence"));
        if ((a = expect_attribute(&m, "face_label", 1, __LINE__))) {
            CHECK(a->data[0] == 0.5f && a->data[1] == 0.5f && a->data[2] == -2.0f);
        }
        if ((a = expect_attribute(&m, "face_n", 3, __LINE__))) {
            CHECK_VEC3(a->data + 3, 0.0f, 1.0f, 2.0f);
            CHECK_VEC3(a->data + 6, 10.0f, 11.0f, 12.0f);
        }
        mesh_data_free(&m);
    }
    /* a name twice (r g b and color_0 1 2 both make vertex_color), a non-finite value */
    EXPECT_FAILURE(mesh_load_ply, "twice.ply",
                   "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\n"
                   "property float r\nproperty float g\nproperty float b\n"
                   "property float color_0\nproperty float color_1\nproperty float color_2\n"
                   "element face 1\nproperty list uchar int vertex_indices\nend_header\n"
                   "0 0 0 1 1 1 1 1 1\n1 0 0 1 1 1 1 1 1\n0 1 0 1 1 1 1 1 1\n3 0 1 2\n",
                   PBDR_ERROR_PARSE, "mesh attribute 'vertex_color' is defined twice");
    EXPECT_FAILURE(mesh_load_ply, "attrnan.ply",
                   "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\n"
                   "element face 1\nproperty list uchar int vertex_indices\nproperty float weight_0\nend_header\n"
                   "0 0 0\n1 0 0\n0 1 0\n3 0 1 2 nan\n",
                   PBDR_ERROR_NUMERIC, "face 0 has a non-finite 'face_weight'");
    pbdr_context_release(ctx);
}

/* Mitsuba's own attribute mesh (the data repository's mesh_attributes scenes). */
TEST(mesh_ply_mitsuba_attribute_mesh)
{
    const char *scenes = test_shared_scenes();
    if (!scenes)
        test_skip("no shared scenes folder");
    char path[4200];
    snprintf(path, sizeof path, "%s/mitsuba-data-tests/tests/scenes/mesh_attributes/meshes/sphere_attribute.ply",
             scenes);
    struct stat sb;
    if (stat(path, &sb) != 0)
        test_skip("no sphere_attribute.ply");
    pbdr_context *ctx = test_context(0);
    mesh_data m;
    REQUIRE_OK(ctx, mesh_load_ply(ctx, path, &m));
    CHECK(m.vertex_count == 1192 && m.face_count == 528 && m.attribute_count == 3);
    expect_attribute(&m, "vertex_color", 3, __LINE__);
    expect_attribute(&m, "face_color", 3, __LINE__);
    const mesh_attribute *w = expect_attribute(&m, "face_weight", 1, __LINE__);
    for (size_t i = 0; w && i < m.face_count; i++)
        if (!(w->data[i] >= 0.f && w->data[i] <= 1.f)) {
            test_fail(__FILE__, __LINE__, "face %zu weight %g", i, w->data[i]);
            break;
        }
    mesh_data_free(&m);
    pbdr_context_release(ctx);
}

/* --------------------------------------------------- serialized in a scene */

#include "pbdr.h"
#include "transport/scene.h"

static pbdr_scene *load_shapes(pbdr_context *ctx, const char *shapes)
{
    char xml[8192];
    snprintf(xml, sizeof xml,
             "<scene version='3.0.0'><sensor type='perspective'><film type='hdrfilm'>"
             "<integer name='width' value='4'/><integer name='height' value='4'/></film></sensor>%s</scene>",
             shapes);
    pbdr_scene *sc = NULL;
    return pbdr_scene_load_string(ctx, xml, test_tmpdir(), NULL, &sc) == PBDR_OK ? sc : NULL;
}

/* The serialized plugin: shape_index, to_world, flip_normals, face_normals
 * (the file's face-normals flag is not applied, as in Mitsuba 3), and the
 * same shape as the mesh written as PLY. */
TEST(mesh_serialized_in_scene)
{
    pbdr_context *ctx = test_context(1);
    ser_arrays a[2];
    ser_grid(&a[0], 2, 0.f);
    ser_grid(&a[1], 5, 0.25f);
    ser_mesh meshes[2] = {{a[0].vc, a[0].fc, a[0].p, a[0].nrm, a[0].uv, NULL, a[0].idx, false, 0},
                          {a[1].vc, a[1].fc, a[1].p, a[1].nrm, a[1].uv, NULL, a[1].idx, true, 0x10}};
    byte_buffer f = serialized_file(meshes, 2, 4, true);
    write_file("pair.serialized", f.data, f.len);
    free(f.data);
    mesh_data ply = {a[1].vc, a[1].fc, (float *)a[1].p, (float *)a[1].nrm, (float *)a[1].uv, NULL,
                     (uint32_t *)a[1].idx, NULL, 0, 0};
    REQUIRE_OK(ctx, mesh_write_ply(ctx, test_path("second.ply"), &ply));
    const char *tf = "<transform name='to_world'><rotate x='1' angle='20'/><translate z='-1'/></transform>";
    char shapes[4096];
    snprintf(shapes, sizeof shapes,
             "<shape type='serialized' id='s1'><string name='filename' value='pair.serialized'/>"
             "<integer name='shape_index' value='1'/>%s</shape>"
             "<shape type='serialized' id='s1n'><string name='filename' value='pair.serialized'/>"
             "<integer name='shape_index' value='1'/><boolean name='face_normals' value='true'/>"
             "<boolean name='flip_normals' value='true'/>%s</shape>"
             "<shape type='ply' id='p1'><string name='filename' value='second.ply'/>%s</shape>"
             "<shape type='serialized' id='s0'><string name='filename' value='pair.serialized'/></shape>",
             tf, tf, tf);
    pbdr_scene *sc = load_shapes(ctx, shapes);
    if (!sc) {
        test_fail(__FILE__, __LINE__, "%s", pbdr_last_error(ctx));
        exit(1);
    }
    const shape *s1 = &sc->shapes[0], *s1n = &sc->shapes[1], *p1 = &sc->shapes[2], *s0 = &sc->shapes[3];
    CHECK(s1->vertex_count == 36 && s1->face_count == 50 && s0->vertex_count == 9);
    CHECK(s1->normals && !s1n->normals && p1->normals && s1->uvs); /* the file's flag 0x10 is not applied */
    CHECK(s1n->flip_normals && !s1->flip_normals);
    CHECK(memcmp(s1->positions, p1->positions, 3 * 36 * sizeof(float)) == 0);
    CHECK(memcmp(s1->normals, p1->normals, 3 * 36 * sizeof(float)) == 0);
    CHECK(memcmp(s1->uvs, p1->uvs, 2 * 36 * sizeof(float)) == 0);
    CHECK(s1->positions[2] != a[1].p[2] || s1->positions[1] != a[1].p[1]); /* to_world applied */
    CHECK(pbdr_scene_find_param(ctx, sc, "s1.vertex_positions", &(pbdr_param *){NULL}) == PBDR_OK);
    pbdr_scene_release(sc);

    static const struct { const char *shape, *message; } bad[] = {
        {"<shape type='serialized'><string name='filename' value='pair.serialized'/>"
         "<integer name='shape_index' value='2'/></shape>",
         "pair.serialized: shape_index 2 is out of range: the file holds 2 meshes"},
        {"<shape type='serialized'><string name='filename' value='pair.serialized'/>"
         "<integer name='shape_index' value='-1'/></shape>",
         "shape_index must be nonnegative"},
        {"<shape type='serialized'><string name='filename' value='pair.serialized'/>"
         "<boolean name='flip_tex_coords' value='true'/></shape>",
         "'flip_tex_coords'"},
        {"<shape type='serialized'><string name='filename' value='pair.serialized'/>"
         "<float name='max_smooth_angle' value='30'/></shape>",
         "'max_smooth_angle'"},
        {"<shape type='serialized'/>", "the parameter 'filename' is required"},
        {"<shape type='serialized'><string name='filename' value='missing.serialized'/></shape>",
         "missing.serialized: cannot open file"},
    };
    for (size_t i = 0; i < sizeof bad / sizeof bad[0]; i++) {
        pbdr_scene *s = load_shapes(ctx, bad[i].shape);
        const char *msg = pbdr_last_error(ctx);
        CHECK_MSG(!s && strstr(msg, bad[i].message) && strstr(msg, "<string>:1:") && !strchr(msg, '\n'),
                  "case %zu: %s", i, s ? "loaded" : msg);
        pbdr_scene_release(s);
    }
    pbdr_context_release(ctx);
}

/* The generated bench meshes (build/scenes/gen-scenes, run by
 * scripts/bootstrap) are closed surfaces wound counter-clockwise seen from
 * outside: their signed volume, the sum of V0 . (V1 x V2) / 6 over the
 * triangles, is positive (wound inwards, one-sided BSDFs would render them
 * black). Skipped where they have not been generated. */
TEST(mesh_generated_blobs_face_outwards)
{
    pbdr_context *ctx = test_context(1);
    const char *names[] = {"blob.ply", "blob1m.ply"};
    int checked = 0;
    for (int n = 0; n < 2; n++) {
        char path[4096];
        snprintf(path, sizeof path, "%s/scenes/generated/%s", test_source_dir(), names[n]);
        if (access(path, R_OK) != 0)
            continue;
        mesh_data m;
        REQUIRE_OK(ctx, mesh_load_ply(ctx, path, &m));
        double volume = 0;
        for (size_t f = 0; f < m.face_count; f++) {
            const float *a = m.positions + 3 * (size_t)m.indices[3 * f];
            const float *b = m.positions + 3 * (size_t)m.indices[3 * f + 1];
            const float *c = m.positions + 3 * (size_t)m.indices[3 * f + 2];
            volume += (a[0] * ((double)b[1] * c[2] - (double)b[2] * c[1]) +
                       a[1] * ((double)b[2] * c[0] - (double)b[0] * c[2]) +
                       a[2] * ((double)b[0] * c[1] - (double)b[1] * c[0])) / 6.0;
        }
        /* a sphere of radius about 0.9: 4/3 pi 0.9^3 = 3.05 */
        CHECK_MSG(volume > 2.0 && volume < 4.0, "%s: signed volume %.3f", names[n], volume);
        mesh_data_free(&m);
        checked++;
    }
    pbdr_context_release(ctx);
    if (!checked)
        test_skip("scenes/generated/ holds no blob (scripts/bootstrap generates them)");
}

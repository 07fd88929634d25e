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

/* Every file pbdr writes is read back before it is renamed into place
 * (core/fileio.h, issue 19). With the test hook pbdr_context
 * .test_corrupt_outputs, atomic_file flips one byte of each finished file
 * before checking it, as a failing disk or a wrong encoder would: every
 * writer must then fail with a message naming the file, leave no file at
 * the destination (or the old one untouched) and no temporary file. The
 * same writes without the hook succeed. Also the rules of atomic_file
 * itself: bytes written past fp need a verify function, and a replaced file
 * can be kept as the previous one. */
#include "test.h"

#include <fcntl.h>
#include <string.h>
#include <sys/stat.h>
#include <unistd.h>

#include "adjoint/grad_io.h"
#include "core/context.h"
#include "core/fileio.h"
#include "core/image.h"
#include "core/mesh_io.h"
#include "media/grid_io.h"

typedef enum written_format { W_EXR, W_PNG, W_NPY, W_PLY, W_VDB, W_VOL, W_TEXT, W_COUNT } written_format;
static const char *const format_names[W_COUNT] = {"out.exr", "out.png", "out.npy", "out.ply", "out.vdb", "out.vol",
                                                  "out.txt"};

enum { SMALL = 48, LARGE = 3 * 1024 };

/* Writes the format's test content of n values (SMALL or LARGE; variant
 * selects one of two contents, so a failed overwrite can be told from a
 * successful one) to path. */
static pbdr_status write_format(pbdr_context *ctx, written_format f, const char *path, int variant, int n)
{
    static float values[LARGE];
    static uint32_t indices[LARGE];
    for (int i = 0; i < n; i++)
        values[i] = (float)((i * 13 + variant * 7) % 17) / 16.0f + (float)(i % 5) * 0.001f;
    switch (f) {
    case W_EXR:
    case W_PNG: {
        int side = n == SMALL ? 4 : 32;
        image img = {.width = side, .height = side, .channels = 3, .data = values};
        return image_write(ctx, path, &img);
    }
    case W_NPY: {
        size_t shape[2] = {(size_t)n / 3, 3};
        return write_npy(ctx, path, values, (size_t)n, shape, 2);
    }
    case W_PLY: {
        size_t vertices = (size_t)n / 5; /* 3 floats of position and 2 of uv each */
        for (size_t i = 0; i + 3 <= 3 * (vertices - 2); i += 3)
            for (size_t k = 0; k < 3; k++)
                indices[i + k] = (uint32_t)(i / 3 + k);
        mesh_data m = {.vertex_count = vertices, .face_count = vertices - 2, .positions = values,
                       .uvs = values + 3 * vertices, .indices = indices};
        return mesh_write_ply(ctx, path, &m);
    }
    case W_VDB:
    case W_VOL: {
        grid g;
        const int res[3] = {n == SMALL ? 4 : 16, n == SMALL ? 4 : 16, n == SMALL ? 3 : 12};
        pbdr_status st = grid_create_dense(ctx, &g, res, 1, values, NULL, GRID_OUTSIDE_CLAMP);
        if (st != PBDR_OK)
            return st;
        st = f == W_VDB ? grid_save_vdb(ctx, path, "density", &g) : grid_save_vol(ctx, path, &g, v3(0, 0, 0),
                                                                                    v3(1, 1, 1));
        grid_free(&g);
        return st;
    }
    case W_TEXT:
    default: {
        atomic_file af;
        pbdr_status st = atomic_file_open(ctx, path, &af);
        if (st != PBDR_OK)
            return st;
        fprintf(af.fp, "{\"variant\": %d, \"text\": \"a JSON or CSV file, written through fp\"}\n", variant);
        return atomic_file_commit(ctx, &af);
    }
    }
}

static char *file_bytes(const char *path, size_t *size)
{
    char *bytes = NULL;
    *size = 0;
    if (file_read_all(NULL, path, 1 << 24, &bytes, size) != PBDR_OK)
        return NULL;
    return bytes;
}

TEST(verified_writes_catch_a_flipped_byte)
{
    pbdr_context *ctx = test_context(1);
    for (int f = 0; f < W_COUNT; f++) {
        const char *path = test_path(format_names[f]);
        /* Control: without the hook every write lands. */
        ctx->test_corrupt_outputs = 0;
        REQUIRE_OK(ctx, write_format(ctx, (written_format)f, path, 0, SMALL));
        size_t old_size;
        char *old = file_bytes(path, &old_size);
        CHECK(old != NULL && old_size > 0);

        /* Overwriting with the hook: refused, the old file untouched. */
        ctx->test_corrupt_outputs = 1;
        pbdr_status st = write_format(ctx, (written_format)f, path, 1, SMALL);
        const char *msg = pbdr_last_error(ctx);
        CHECK_MSG(st == PBDR_ERROR_IO, "%s: the corrupted write returned %s", path, pbdr_status_string(st));
        CHECK_MSG(strncmp(msg, path, strlen(path)) == 0 && msg[strlen(path)] == ':' &&
                      strstr(msg, "read-back check failed") && strstr(msg, "nothing was put in place") &&
                      !strstr(msg, ".tmp."),
                  "%s: message '%s'", path, msg);
        printf("    %s\n", msg);
        size_t now_size;
        char *now = file_bytes(path, &now_size);
        CHECK_MSG(now && now_size == old_size && memcmp(now, old, old_size) == 0, "%s was changed", path);
        free(old);
        free(now);

        /* A new file: refused, nothing at the destination. */
        char fresh[4096];
        snprintf(fresh, sizeof fresh, "%s/new_%s", test_tmpdir(), format_names[f]);
        CHECK(write_format(ctx, (written_format)f, fresh, 1, SMALL) == PBDR_ERROR_IO);
        struct stat sb;
        CHECK_MSG(stat(fresh, &sb) != 0, "%s exists after a failed write", fresh);
    }
    CHECK(!test_dir_has_temp_file(test_tmpdir()));
    pbdr_context_release(ctx);
}

/* Bytes that went through fp as they are but hold something else than was
 * meant (a wrong encoder, as OpenEXR 3.1.5's ZIP: openexr#2306): hook mode 2
 * flips a byte the byte check takes for written, so only the format's
 * content check (decoding the file and comparing with the data) can see
 * it. Plain text and .vol files have no content check beyond their bytes. */
TEST(verified_writes_content_checks_catch_wrong_encoding)
{
    pbdr_context *ctx = test_context(1);
    const written_format checked[] = {W_EXR, W_PNG, W_NPY, W_PLY, W_VDB};
    for (size_t k = 0; k < sizeof checked / sizeof checked[0]; k++) {
        const char *path = test_path(format_names[checked[k]]);
        ctx->test_corrupt_outputs = 0;
        REQUIRE_OK(ctx, write_format(ctx, checked[k], path, 0, LARGE));
        ctx->test_corrupt_outputs = 2;
        pbdr_status st = write_format(ctx, checked[k], path, 1, LARGE);
        const char *msg = pbdr_last_error(ctx);
        CHECK_MSG(st != PBDR_OK && strstr(msg, path) && strstr(msg, "read-back check failed") &&
                      !strstr(msg, "bytes differ from those written"),
                  "%s: %s, '%s'", path, pbdr_status_string(st), msg);
        printf("    %s\n", msg);
    }
    /* Without a content check the same flip goes unseen: the hook works as meant. */
    ctx->test_corrupt_outputs = 2;
    REQUIRE_OK(ctx, write_format(ctx, W_TEXT, test_path("plain.txt"), 0, SMALL));
    CHECK(!test_dir_has_temp_file(test_tmpdir()));
    pbdr_context_release(ctx);
}

/* The byte check alone: a file whose bytes differ from those that went
 * through fp is refused even without a format's verify function. */
TEST(verified_writes_byte_check_sees_other_writes)
{
    pbdr_context *ctx = test_context(1);
    const char *path = test_path("bytes.bin");
    atomic_file af;
    REQUIRE_OK(ctx, atomic_file_open(ctx, path, &af));
    fputs("twelve bytes", af.fp);
    fflush(af.fp);
    /* a byte changed behind fp's back */
    CHECK(pwrite(af.fd, "T", 1, 0) == 1);
    CHECK(atomic_file_commit(ctx, &af) == PBDR_ERROR_IO);
    CHECK(strstr(pbdr_last_error(ctx), "differ from those written") != NULL);
    /* bytes that never went through fp, with no verify function to vouch for them */
    REQUIRE_OK(ctx, atomic_file_open(ctx, path, &af));
    CHECK(pwrite(af.fd, "raw bytes", 9, 0) == 9);
    CHECK(atomic_file_commit(ctx, &af) == PBDR_ERROR_IO);
    CHECK(strstr(pbdr_last_error(ctx), "the file has 9 bytes, 0 were written") != NULL);
    struct stat sb;
    CHECK(stat(path, &sb) != 0);
    CHECK(!test_dir_has_temp_file(test_tmpdir()));
    pbdr_context_release(ctx);
}

static void write_text_file(pbdr_context *ctx, const char *path, const char *previous, const char *text)
{
    atomic_file af;
    REQUIRE_OK(ctx, atomic_file_open(ctx, path, &af));
    if (previous)
        REQUIRE_OK(ctx, atomic_file_keep_previous(ctx, &af, previous));
    fputs(text, af.fp);
    REQUIRE_OK(ctx, atomic_file_commit(ctx, &af));
}

static int file_is(const char *path, const char *text)
{
    size_t n;
    char *bytes = file_bytes(path, &n);
    int same = bytes && n == strlen(text) && memcmp(bytes, text, n) == 0;
    free(bytes);
    return same;
}

TEST(verified_writes_keep_previous)
{
    pbdr_context *ctx = test_context(1);
    const char *path = test_path("state.bin"), *prev = test_path("state.prev.bin");
    write_text_file(ctx, path, prev, "first");
    struct stat sb;
    CHECK(file_is(path, "first") && stat(prev, &sb) != 0); /* nothing to keep yet */
    write_text_file(ctx, path, prev, "second");
    CHECK(file_is(path, "second") && file_is(prev, "first"));
    write_text_file(ctx, path, prev, "third");
    CHECK(file_is(path, "third") && file_is(prev, "second"));
    /* A write that fails its check keeps both as they were. */
    ctx->test_corrupt_outputs = 1;
    atomic_file af;
    REQUIRE_OK(ctx, atomic_file_open(ctx, path, &af));
    REQUIRE_OK(ctx, atomic_file_keep_previous(ctx, &af, prev));
    fputs("fourth", af.fp);
    CHECK(atomic_file_commit(ctx, &af) == PBDR_ERROR_IO);
    CHECK(file_is(path, "third") && file_is(prev, "second"));
    CHECK(!test_dir_has_temp_file(test_tmpdir()));
    pbdr_context_release(ctx);
}

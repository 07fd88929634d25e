/* A small test harness: TEST(name) registers a function; CHECK* record
 * failures with file:line. Each test runs in its own process, so a crash
 * fails that test alone. */
#ifndef PBDR_TEST_H
#define PBDR_TEST_H

#include <math.h>
#include <stdio.h>
#include <stdlib.h>

typedef void (*test_fn)(void);
void test_register(const char *name, const char *file, test_fn fn);
void test_fail(const char *file, int line, const char *fmt, ...) __attribute__((format(printf, 3, 4)));
void test_skip(const char *why);
/* Folder of the test data (the build's scenes/ and tests/ copies): see test_main.c. */
const char *test_source_dir(void);
/* Path of ../shared/scenes next to the source tree, or NULL when absent. */
const char *test_shared_scenes(void);
/* A fresh temporary folder for this test (removed after it). */
const char *test_tmpdir(void);
/* "<test_tmpdir()>/name" in one of 8 rotating static buffers. */
const char *test_path(const char *name);
/* Writes bytes to a file (the test stops if it cannot). */
void test_write_bytes(const char *path, const void *data, size_t size);
/* Whether a folder holds a leftover temporary file ("*.tmp.*") of atomic_file. */
int test_dir_has_temp_file(const char *dir);

/* Whether this run is the sanitized one (scripts/test sets
 * PBDR_TEST_SANITIZE=1 for the ASan + UBSan build): slow tests then scale
 * their work down where their tolerances allow. */
int test_sanitized(void);

/* Shared fixtures (tests/test_main.c). They stop the test on failure. */
typedef struct pbdr_context pbdr_context;
typedef struct pbdr_image pbdr_image;
/* A context with the given thread count (0: all cores). */
pbdr_context *test_context(int threads);
/* Loads a scene from XML (relative files resolved in base_dir) and renders
 * sensor 0 with spp samples and the given seed. */
pbdr_image *test_render_xml(pbdr_context *ctx, const char *xml, const char *base_dir, int spp, unsigned long long seed);

#define TEST(name)                                                         \
    static void test_##name(void);                                         \
    __attribute__((constructor)) static void test_register_##name(void)    \
    { test_register(#name, __FILE__, test_##name); }                       \
    static void test_##name(void)

#define CHECK(cond)                                                        \
    do { if (!(cond)) test_fail(__FILE__, __LINE__, "CHECK(%s)", #cond); } while (0)
#define CHECK_MSG(cond, ...)                                               \
    do { if (!(cond)) test_fail(__FILE__, __LINE__, __VA_ARGS__); } while (0)
#define CHECK_NEAR(a, b, tol)                                              \
    do { double a_ = (a), b_ = (b), t_ = (tol);                            \
         if (!(fabs(a_ - b_) <= t_))                                      \
             test_fail(__FILE__, __LINE__, "%s = %.9g, %s = %.9g, |diff| %.3g > %.3g", \
                       #a, a_, #b, b_, fabs(a_ - b_), t_); } while (0)
/* Stops the test when a call does not return PBDR_OK, printing the context's message. */
#define REQUIRE_OK(ctx, call)                                              \
    do { pbdr_status st_ = (call);                                         \
         if (st_ != PBDR_OK) {                                             \
             test_fail(__FILE__, __LINE__, "%s -> %s: %s", #call,         \
                       pbdr_status_string(st_), pbdr_last_error(ctx));     \
             exit(1); } } while (0)

#endif

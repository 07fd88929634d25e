/* Runs every registered test in a child process and prints
 * "N passed, N failed[, N skipped]". Usage: pbdr-tests [substring...] */
#include "test.h"

#include "pbdr.h"

#include <dirent.h>
#include <ftw.h>
#include <stdarg.h>
#include <string.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <time.h>
#include <unistd.h>

typedef struct test_case { const char *name, *file; test_fn fn; } test_case;
static test_case tests[1024];
static int test_count;
static int failures_in_child;
static char tmpdir[4096];

void test_register(const char *name, const char *file, test_fn fn)
{
    if (test_count < (int)(sizeof tests / sizeof tests[0]))
        tests[test_count++] = (test_case){name, file, fn};
}

void test_fail(const char *file, int line, const char *fmt, ...)
{
    va_list ap;
    va_start(ap, fmt);
    fprintf(stderr, "    %s:%d: ", file, line);
    vfprintf(stderr, fmt, ap);
    fputc('\n', stderr);
    va_end(ap);
    failures_in_child++;
}

void test_skip(const char *why)
{
    fprintf(stderr, "    skipped: %s\n", why);
    exit(77);
}

const char *test_source_dir(void)
{
    const char *d = getenv("PBDR_SOURCE_DIR");
    return d ? d : PBDR_SOURCE_DIR;
}

const char *test_shared_scenes(void)
{
    static char path[4096];
    snprintf(path, sizeof path, "%s/../shared/scenes", test_source_dir());
    struct stat st;
    return stat(path, &st) == 0 && S_ISDIR(st.st_mode) ? path : NULL;
}

int test_sanitized(void)
{
    const char *s = getenv("PBDR_TEST_SANITIZE");
    return s && *s && strcmp(s, "0") != 0;
}

const char *test_tmpdir(void)
{
    return tmpdir;
}

const char *test_path(const char *name)
{
    static char paths[8][4096];
    static int next;
    char *p = paths[next++ % 8];
    snprintf(p, sizeof paths[0], "%s/%s", tmpdir, name);
    return p;
}

void test_write_bytes(const char *path, const void *data, size_t size)
{
    FILE *fp = fopen(path, "wb");
    if (!fp || fwrite(data, 1, size, fp) != size) {
        test_fail(__FILE__, __LINE__, "cannot write %s", path);
        exit(1);
    }
    fclose(fp);
}

int test_dir_has_temp_file(const char *dir)
{
    DIR *d = opendir(dir);
    if (!d)
        return 0;
    int found = 0;
    struct dirent *e;
    while ((e = readdir(d)))
        if (strstr(e->d_name, ".tmp."))
            found = 1;
    closedir(d);
    return found;
}

pbdr_context *test_context(int threads)
{
    pbdr_context_options o;
    pbdr_context_options_init(&o);
    o.threads = threads;
    pbdr_context *ctx = NULL;
    if (pbdr_context_create(&o, &ctx) != PBDR_OK) {
        test_fail(__FILE__, __LINE__, "cannot create a context");
        exit(1);
    }
    return ctx;
}

pbdr_image *test_render_xml(pbdr_context *ctx, const char *xml, const char *base_dir, int spp, unsigned long long seed)
{
    pbdr_scene *scene = NULL;
    REQUIRE_OK(ctx, pbdr_scene_load_string(ctx, xml, base_dir, NULL, &scene));
    pbdr_render_options ro;
    pbdr_render_options_init(&ro);
    ro.spp = spp;
    ro.seed = seed;
    ro.seed_set = 1;
    pbdr_image *img = NULL;
    REQUIRE_OK(ctx, pbdr_render(ctx, scene, &ro, &img, NULL));
    pbdr_scene_release(scene);
    return img;
}

static int remove_entry(const char *path, const struct stat *st, int flag, struct FTW *ftw)
{
    (void)st; (void)flag; (void)ftw;
    return remove(path);
}

static int selected(const char *name, int argc, char **argv)
{
    if (argc <= 1)
        return 1;
    for (int i = 1; i < argc; i++)
        if (strstr(name, argv[i]))
            return 1;
    return 0;
}

/* Runs one test in this process (the child side of main). */
static int run_one(const char *name, const char *dir)
{
    for (int i = 0; i < test_count; i++)
        if (strcmp(tests[i].name, name) == 0) {
            snprintf(tmpdir, sizeof tmpdir, "%s", dir);
            failures_in_child = 0;
            tests[i].fn();
            fflush(stdout);
            fflush(stderr);
            return failures_in_child ? 1 : 0;
        }
    fprintf(stderr, "no test named %s\n", name);
    return 2;
}

int main(int argc, char **argv)
{
    int passed = 0, failed = 0, skipped = 0;
    setvbuf(stdout, NULL, _IOLBF, 0);
    /* Each test runs in a freshly exec'd copy of this program: libraries that
     * start threads when loaded (OpenVDB's logging, TBB) make a plain fork
     * unsafe. */
    if (argc == 4 && strcmp(argv[1], "--run-one") == 0)
        return run_one(argv[2], argv[3]);
    for (int i = 0; i < test_count; i++) {
        if (!selected(tests[i].name, argc, argv))
            continue;
        snprintf(tmpdir, sizeof tmpdir, "/tmp/pbdr-test-%d-%s", (int)getpid(), tests[i].name);
        mkdir(tmpdir, 0700);
        struct timespec t0, t1;
        clock_gettime(CLOCK_MONOTONIC, &t0);
        fflush(stdout);
        pid_t pid = fork();
        if (pid == 0) {
            execl("/proc/self/exe", argv[0], "--run-one", tests[i].name, tmpdir, (char *)NULL);
            _exit(127);
        }
        int status = 0;
        waitpid(pid, &status, 0);
        clock_gettime(CLOCK_MONOTONIC, &t1);
        double secs = (t1.tv_sec - t0.tv_sec) + 1e-9 * (t1.tv_nsec - t0.tv_nsec);
        nftw(tmpdir, remove_entry, 16, FTW_DEPTH | FTW_PHYS);
        const char *verdict;
        if (WIFEXITED(status) && WEXITSTATUS(status) == 0) {
            verdict = "ok";
            passed++;
        } else if (WIFEXITED(status) && WEXITSTATUS(status) == 77) {
            verdict = "skip";
            skipped++;
        } else {
            verdict = WIFSIGNALED(status) ? "CRASH" : "FAIL";
            failed++;
        }
        printf("%-5s %-40s %7.2fs  (%s)\n", verdict, tests[i].name, secs, tests[i].file);
    }
    printf("%d passed, %d failed, %d skipped\n", passed, failed, skipped);
    return failed ? 1 : 0;
}

/* The bad-input corpus (tests/bad/, described in tests/bad/README.md): every
 * file listed in tests/bad/MANIFEST is run through the `pbdr` command as a
 * user would (directly for scenes, inside a small wrapper scene for meshes,
 * images and grids, as `grad --target` for target images) and through the
 * library in this process. Each must give: a non-zero exit that is not a
 * signal, exactly one line on stderr naming the file (and FILE:LINE: for
 * scenes), no output file and no temporary file left behind, and a failing
 * pbdr_status with the same kind of message from the library. Malformed
 * command lines are checked the same way from the table below. */
#include <errno.h>
#include <fcntl.h>
#include <signal.h>
#include <spawn.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <time.h>
#include <unistd.h>

#include "media/grid.h"
#include "media/grid_io.h"
#include "pbdr.h"
#include "test.h"

extern char **environ;

/* Runs argv with stderr into err_path (stdout discarded). Returns the wait
 * status; a child still running after 120 s is killed (and then reads as a
 * signal). */
static int run_cli(char *const argv[], const char *err_path)
{
    posix_spawn_file_actions_t fa;
    posix_spawn_file_actions_init(&fa);
    posix_spawn_file_actions_addopen(&fa, 1, "/dev/null", O_WRONLY, 0);
    posix_spawn_file_actions_addopen(&fa, 2, err_path, O_WRONLY | O_CREAT | O_TRUNC, 0644);
    pid_t pid;
    int rc = posix_spawn(&pid, argv[0], &fa, NULL, argv, environ);
    posix_spawn_file_actions_destroy(&fa);
    if (rc != 0) {
        test_fail(__FILE__, __LINE__, "cannot run %s: %s", argv[0], strerror(rc));
        exit(1);
    }
    int status = 0;
    for (int waited = 0;; waited++) {
        pid_t r = waitpid(pid, &status, WNOHANG);
        if (r == pid)
            break;
        if (waited == 12000) {
            kill(pid, SIGKILL);
            waitpid(pid, &status, 0);
            break;
        }
        nanosleep(&(struct timespec){0, 10 * 1000 * 1000}, NULL);
    }
    return status;
}

static char *read_text(const char *path)
{
    FILE *f = fopen(path, "rb");
    char *s = calloc(1, 65537);
    if (f) {
        size_t n = fread(s, 1, 65536, f);
        s[n] = '\0';
        fclose(f);
    }
    return s;
}

/* The message must name `where` and be exactly one line. */
static void check_message(const char *label, const char *msg, const char *where, int want_newline)
{
    CHECK_MSG(strstr(msg, where) != NULL, "%s: message does not name '%s': %s", label, where, msg);
    size_t n = strlen(msg);
    const char *nl = strchr(msg, '\n');
    if (want_newline)
        CHECK_MSG(n > 0 && nl == msg + n - 1, "%s: message is not one line: '%s'", label, msg);
    else
        CHECK_MSG(n > 0 && !nl, "%s: library message is empty or has a newline: '%s'", label, msg);
}

static void check_exit(const char *label, int status)
{
    CHECK_MSG(!WIFSIGNALED(status), "%s: killed by signal %d", label, WIFSIGNALED(status) ? WTERMSIG(status) : 0);
    CHECK_MSG(WIFEXITED(status) && WEXITSTATUS(status) != 0, "%s: exit status %d (wanted a failure)", label,
              WIFEXITED(status) ? WEXITSTATUS(status) : -1);
}

static int exists(const char *path)
{
    struct stat st;
    return stat(path, &st) == 0;
}

static void write_text(const char *path, const char *text)
{
    test_write_bytes(path, text, strlen(text));
}

/* A scene that puts a corpus file where its kind is read. */
static void write_wrapper(const char *path, const char *kind, const char *file)
{
    static const char head[] =
        "<scene version='3.0.0'>\n"
        "<sensor type='perspective'><transform name='to_world'><lookat origin='0,0,4' target='0,0,0' "
        "up='0,1,0'/></transform>\n"
        "<film type='hdrfilm'><integer name='width' value='8'/><integer name='height' value='8'/></film></sensor>\n";
    char body[8192];
    if (strcmp(kind, "obj") == 0 || strcmp(kind, "ply") == 0 || strcmp(kind, "serialized") == 0)
        snprintf(body, sizeof body, "<shape type='%s'><string name='filename' value='%s'/></shape>\n", kind, file);
    else if (strcmp(kind, "bitmap") == 0)
        snprintf(body, sizeof body,
                 "<shape type='sphere'><bsdf type='diffuse'><texture type='bitmap' name='reflectance'>"
                 "<string name='filename' value='%s'/></texture></bsdf></shape>\n", file);
    else if (strcmp(kind, "envmap") == 0)
        snprintf(body, sizeof body, "<emitter type='envmap'><string name='filename' value='%s'/></emitter>\n", file);
    else if (strcmp(kind, "target") == 0) /* the tiny valid scene `grad --target` differentiates */
        snprintf(body, sizeof body,
                 "<shape type='sphere'><bsdf type='diffuse' id='mat'/></shape>\n<emitter type='constant'/>\n");
    else /* vol, vdb */
        snprintf(body, sizeof body,
                 "<shape type='cube'><bsdf type='null'/><medium type='heterogeneous' name='interior'>"
                 "<volume type='gridvolume' name='sigma_t'><string name='filename' value='%s'/></volume>"
                 "</medium></shape>\n<emitter type='constant'/>\n", file);
    char text[16384];
    snprintf(text, sizeof text, "%s%s</scene>\n", head, body);
    write_text(path, text);
}

/* One corpus entry: the library side in this process. */
static void check_library(const char *label, const char *scene, const char *kind, const char *where)
{
    pbdr_context *ctx = test_context(1);
    pbdr_status st;
    if (strcmp(kind, "target") == 0) {
        pbdr_image *img = NULL;
        st = pbdr_image_read(ctx, scene, &img);
        if (st == PBDR_OK) {
            /* image_read accepts what it can decode; the gradient target
             * path then rejects sizes and non-finite pixels (the CLI side). */
            pbdr_image_release(img);
            pbdr_context_release(ctx);
            return;
        }
    } else {
        pbdr_scene *sc = NULL;
        st = pbdr_scene_load_file(ctx, scene, NULL, &sc);
        if (st == PBDR_OK) {
            pbdr_render_options ro;
            pbdr_render_options_init(&ro);
            ro.spp = 1;
            pbdr_image *img = NULL;
            st = pbdr_render(ctx, sc, &ro, &img, NULL);
            pbdr_image_release(img);
            pbdr_scene_release(sc);
            if (st != PBDR_OK) {
                /* The library names no file for a scene it already loaded. */
                CHECK_MSG(pbdr_last_error(ctx)[0] != '\0', "%s: no message", label);
                pbdr_context_release(ctx);
                return;
            }
        }
    }
    CHECK_MSG(st != PBDR_OK, "%s: the library accepted it", label);
    if (st != PBDR_OK)
        check_message(label, pbdr_last_error(ctx), where, 0);
    pbdr_context_release(ctx);
}

/* One corpus entry: the command side. */
static void check_cli(const char *label, const char *scene, const char *kind, const char *target, const char *where)
{
    char pbdr[4096], out[4096], err[4096], outdir[4096];
    snprintf(pbdr, sizeof pbdr, "%s/cli/pbdr", PBDR_BUILD_DIR);
    snprintf(out, sizeof out, "%s/out.exr", test_tmpdir());
    snprintf(outdir, sizeof outdir, "%s/grad-out", test_tmpdir());
    snprintf(err, sizeof err, "%s/stderr.txt", test_tmpdir());
    int status;
    if (strcmp(kind, "target") == 0) {
        char *argv[] = {pbdr, "grad", (char *)scene, "--target", (char *)target, "--param", "mat.reflectance.value",
                        "--spp", "1", "--threads", "1", "--quiet", "-o", outdir, NULL};
        status = run_cli(argv, err);
    } else {
        char *argv[] = {pbdr, "render", (char *)scene, "-o", out, "--spp", "1", "--threads", "1", "--quiet", NULL};
        status = run_cli(argv, err);
    }
    check_exit(label, status);
    char *msg = read_text(err);
    check_message(label, msg, where, 1);
    free(msg);
    CHECK_MSG(!exists(out), "%s: an output file was left behind", label);
    CHECK_MSG(!exists(outdir) || !test_dir_has_temp_file(outdir), "%s: a temporary file was left in the output folder",
              label);
    CHECK_MSG(!test_dir_has_temp_file(test_tmpdir()), "%s: a temporary file was left behind", label);
    remove(out);
}

TEST(bad_input_corpus)
{
    char dir[4096], manifest[4096];
    snprintf(dir, sizeof dir, "%s/tests/bad", test_source_dir());
    snprintf(manifest, sizeof manifest, "%s/MANIFEST", dir);
    FILE *f = fopen(manifest, "r");
    if (!f) {
        test_fail(__FILE__, __LINE__, "cannot open %s", manifest);
        return;
    }
    char line[1024];
    int cases = 0, lineno = 0, skipped = 0, cli_skipped = 0;
    while (fgets(line, sizeof line, f)) {
        lineno++;
        char name[256], kind[32], at[32] = "-", flag[32] = "";
        if (line[0] == '#' || sscanf(line, "%255s %31s %31s %31s", name, kind, at, flag) < 2)
            continue;
        if (strcmp(flag, "nosan") == 0 && test_sanitized()) {
            skipped++;
            continue;
        }
        char file[4096], scene[4096], where[4200], label[512];
        snprintf(file, sizeof file, "%s/%s", dir, name);
        snprintf(label, sizeof label, "MANIFEST:%d %s", lineno, name);
        CHECK_MSG(exists(file), "%s: listed but missing", label);
        if (strcmp(kind, "xml") == 0) {
            snprintf(scene, sizeof scene, "%s", file);
            if (strcmp(at, "-") == 0)
                snprintf(where, sizeof where, "%s: ", file);
            else
                snprintf(where, sizeof where, "%s:%s: ", file, at);
        } else {
            snprintf(scene, sizeof scene, "%s/wrapper.xml", test_tmpdir());
            write_wrapper(scene, kind, file);
            /* "FILE: ..." or, from the mesh readers, "FILE:LINE: ..." */
            snprintf(where, sizeof where, "%s:", file);
        }
        /* The sanitized run starts the command (a second or more per
         * process under ASan) for every third file; the library sees all. */
        if (!test_sanitized() || cases % 3 == 0)
            check_cli(label, scene, kind, file, where);
        else
            cli_skipped++;
        check_library(label, strcmp(kind, "target") == 0 ? file : scene, kind, where);
        cases++;
    }
    fclose(f);
    printf("    %d corpus files (%d skipped in this build; %d through the library only)\n", cases, skipped,
           cli_skipped);
    CHECK(cases >= 60);
}

/* Malformed command lines: each message must name the offending option. */
TEST(bad_input_command_lines)
{
    char pbdr[4096], scene[4096], err[4096], out[4096];
    snprintf(pbdr, sizeof pbdr, "%s/cli/pbdr", PBDR_BUILD_DIR);
    snprintf(scene, sizeof scene, "%s/scenes/cbox.xml", test_source_dir());
    snprintf(err, sizeof err, "%s/stderr.txt", test_tmpdir());
    snprintf(out, sizeof out, "%s/out.exr", test_tmpdir());
    struct {
        const char *args[10];
        const char *expect;
    } cases[] = {
        {{"render", scene, "--spp", "-4", "-o", out}, "--spp"},
        {{"render", scene, "--spp", "0", "-o", out}, "--spp"},
        {{"render", scene, "--spp", "12abc", "-o", out}, "--spp"},
        {{"render", scene, "--spp", "99999999999999999999", "-o", out}, "--spp"},
        {{"render", scene, "-o", out, "--spp"}, "--spp"},
        {{"render", scene, "-o"}, "-o"},
        {{"render", scene, "--threads", "-1", "-o", out}, "--threads"},
        {{"render", scene, "--seed", "-3", "-o", out}, "--seed"},
        {{"render", scene, "-D", "res", "-o", out}, "-D"},
        {{"render", scene, "-o", out, "-D"}, "-D"},
        {{"render", scene, "--frobnicate", "-o", out}, "--frobnicate"},
        {{"render", "-o", out}, "scene"},
        {{"render", "/nonexistent/scene.xml", "-o", out}, "/nonexistent/scene.xml"},
        {{"render", scene, "extra.xml", "-o", out}, "extra.xml"},
        {{"render", scene, "-o", "/nonexistent-dir/out.exr", "--spp", "1", "-Dres=8"}, "/nonexistent-dir/out.exr"},
        {{"render", scene, "-o", out, "--spp", "1", "-Dres=0"}, "cbox.xml"},
        {{"frobnicate", scene}, "frobnicate"},
        {{"grad", scene, "--param", "x", "-o", out}, "--target"},
        {{"grad", scene, "--target", out, "-o", out}, "--param"},
        {{"grad", scene, "--target", out, "--param"}, "--param"},
        {{"grad", scene, "--target", out, "--param", "x", "--loss", "l3", "-o", out}, "--loss"},
        {{"optimize", scene, "--iters", "-5", "-o", out}, "--iters"},
        {{"optimize", scene, "--lr", "nan", "-o", out}, "--lr"},
        {{"info"}, "scene"},
        {{"render", scene, "--max-grid-mb", "0", "-o", out}, "--max-grid-mb"},
        {{"optimize", scene, "--max-grid-mb", "lots", "-o", out}, "--max-grid-mb"},
        {{"optimize", scene, "--refine", "1", "-o", out}, "--refine"},
        {{"optimize", scene, "--carve", "-0.1", "-o", out}, "--carve"},
        {{"optimize", scene, "--lr-decay", "0", "-o", out}, "--lr-decay"},
        {{"optimize", scene, "--lr-decay", "1.5", "-o", out}, "--lr-decay"},
        {{"optimize", scene, "--targets", out, "--refine", "0.1", "--resume", "-o", out}, "--resume with --refine"},
    };
    for (size_t i = 0; i < sizeof cases / sizeof cases[0]; i++) {
        char *argv[14] = {pbdr};
        char label[256] = "pbdr";
        int n = 1;
        for (int k = 0; k < 10 && cases[i].args[k]; k++) {
            argv[n++] = (char *)cases[i].args[k];
            snprintf(label + strlen(label), sizeof label - strlen(label), " %.40s", cases[i].args[k]);
        }
        argv[n] = NULL;
        int status = run_cli(argv, err);
        check_exit(label, status);
        char *msg = read_text(err);
        /* usage text may follow on a bare `pbdr`; every case here is one line */
        check_message(label, msg, cases[i].expect, 1);
        free(msg);
        CHECK_MSG(!exists(out), "%s: an output file was left behind", label);
        CHECK_MSG(!test_dir_has_temp_file(test_tmpdir()), "%s: a temporary file was left behind", label);
    }
}

/* `--max-grid-mb`: a .vdb grid that expands past the limit is refused with a
 * message naming the file and the option's library name; the same scene
 * loads under a larger limit. */
TEST(bad_input_grid_memory_limit_option)
{
    pbdr_context *ctx = test_context(1);
    const int res[3] = {80, 80, 80}; /* 1000 bricks: 2 MB of stored voxels */
    float *data = malloc(sizeof(float) * 80 * 80 * 80);
    for (int i = 0; i < 80 * 80 * 80; i++)
        data[i] = 0.5f + 0.001f * (float)(i % 97);
    grid g;
    const float zero[3] = {0, 0, 0};
    REQUIRE_OK(ctx, grid_create_dense(ctx, &g, res, 1, data, zero, GRID_OUTSIDE_BACKGROUND));
    free(data);
    char vdb[4096], scene[4096], err[4096], pbdr[4096];
    snprintf(vdb, sizeof vdb, "%s/dense80.vdb", test_tmpdir());
    snprintf(scene, sizeof scene, "%s/wrapper.xml", test_tmpdir());
    snprintf(err, sizeof err, "%s/stderr.txt", test_tmpdir());
    snprintf(pbdr, sizeof pbdr, "%s/cli/pbdr", PBDR_BUILD_DIR);
    REQUIRE_OK(ctx, grid_save_vdb(ctx, vdb, "density", &g));
    grid_free(&g);
    pbdr_context_release(ctx);
    write_wrapper(scene, "vdb", vdb);
    char *small[] = {pbdr, "info", scene, "--max-grid-mb", "1", "--quiet", NULL};
    int status = run_cli(small, err);
    check_exit("--max-grid-mb 1", status);
    char *msg = read_text(err);
    check_message("--max-grid-mb 1", msg, vdb, 1);
    CHECK_MSG(strstr(msg, "max_grid_bytes") != NULL, "the message does not name the limit: %s", msg);
    free(msg);
    char *large[] = {pbdr, "info", scene, "--max-grid-mb", "4", "--quiet", NULL};
    status = run_cli(large, err);
    CHECK_MSG(WIFEXITED(status) && WEXITSTATUS(status) == 0, "--max-grid-mb 4: exit status %d",
              WIFEXITED(status) ? WEXITSTATUS(status) : -1);
}

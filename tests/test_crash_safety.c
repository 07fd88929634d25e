/* Crash safety of outputs: the `pbdr` command is killed with SIGKILL at
 * random moments while it writes the same outputs again and again, and after
 * every kill each output path must hold either nothing, the previous file, or
 * a complete new one, never a torn file (core/fileio.h: every output goes to
 * a temporary name and is renamed). Torn files are caught by reading them
 * back in full: EXR and VDB through the library's readers, whose truncation
 * checks the corpus tests cover, JSON by its closing brace. (NPY files, for
 * array parameters, go through the same atomic_file writer; no bundled
 * scene has an array parameter yet.) */
#include <dirent.h>
#include <fcntl.h>
#include <signal.h>
#include <spawn.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <time.h>
#include <unistd.h>

#include "core/image.h"
#include "grad_util.h"
#include "media/grid_io.h"
#include "pbdr.h"
#include "test.h"

extern char **environ;

static double now(void)
{
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return (double)t.tv_sec + 1e-9 * (double)t.tv_nsec;
}

static pid_t spawn_quiet(char *const argv[])
{
    posix_spawn_file_actions_t fa;
    posix_spawn_file_actions_init(&fa);
    posix_spawn_file_actions_addopen(&fa, 1, "/dev/null", O_WRONLY, 0);
    posix_spawn_file_actions_addopen(&fa, 2, "/dev/null", O_WRONLY, 0);
    pid_t pid;
    int rc = posix_spawn(&pid, argv[0], &fa, NULL, argv, environ);
    posix_spawn_file_actions_destroy(&fa);
    if (rc != 0) {
        test_fail(__FILE__, __LINE__, "cannot run %s", argv[0]);
        exit(1);
    }
    return pid;
}

static int has_temp_file(const char *dir)
{
    return test_dir_has_temp_file(dir);
}

/* Runs argv to the end (kill_after < 0) or kills it: after kill_after
 * seconds, or, when after_temp is set, kill_after seconds after a temporary
 * output file first appears in dir (the middle of a write). Returns 1 when
 * it exited by itself with status 0; *temp_seen (may be NULL) gets the time
 * from start to the first temporary file, or -1. */
static int run(char *const argv[], const char *dir, double kill_after, int after_temp, double *temp_seen)
{
    double t0 = now(), seen = -1;
    pid_t pid = spawn_quiet(argv);
    int status = 0;
    for (;;) {
        if (waitpid(pid, &status, WNOHANG) == pid)
            break;
        double t = now() - t0;
        if (seen < 0 && has_temp_file(dir))
            seen = t;
        if (kill_after >= 0 && (after_temp ? seen >= 0 && t - seen >= kill_after : t >= kill_after)) {
            kill(pid, SIGKILL);
            waitpid(pid, &status, 0);
            break;
        }
        nanosleep(&(struct timespec){0, 100 * 1000}, NULL);
    }
    if (temp_seen)
        *temp_seen = seen;
    return WIFEXITED(status) && WEXITSTATUS(status) == 0;
}

static long file_size(const char *path)
{
    struct stat st;
    return stat(path, &st) == 0 ? (long)st.st_size : -1;
}

/* Whether a file is complete and valid for its kind. */
static int complete(pbdr_context *ctx, const char *path)
{
    char ext[16];
    const char *dot = strrchr(path, '.');
    snprintf(ext, sizeof ext, "%s", dot ? dot + 1 : "");
    if (strcmp(ext, "exr") == 0 || strcmp(ext, "png") == 0) {
        image img;
        if (image_read(ctx, path, &img) != PBDR_OK)
            return 0;
        image_free(&img);
        return 1;
    }
    if (strcmp(ext, "vdb") == 0) {
        grid g;
        if (grid_load_vdb(ctx, path, NULL, &g) != PBDR_OK)
            return 0;
        grid_free(&g);
        return 1;
    }
    FILE *f = fopen(path, "rb");
    if (!f)
        return 0;
    long n = file_size(path);
    char *buf = malloc((size_t)n + 1);
    size_t got = fread(buf, 1, (size_t)n, f);
    fclose(f);
    buf[got] = '\0';
    int ok = 0;
    if (strcmp(ext, "json") == 0) {
        /* grad.json closes its top-level object last */
        long i = (long)got - 1;
        while (i >= 0 && (buf[i] == '\n' || buf[i] == ' '))
            i--;
        ok = buf[0] == '{' && i > 0 && buf[i] == '}';
    } else {
        ok = 1; /* other outputs are not checked */
    }
    free(buf);
    return ok;
}

/* Checks every output file in dir (temporary files excepted: a killed
 * writer cannot remove its own). Returns the number of temporary files. */
static int check_outputs(pbdr_context *ctx, const char *dir, int round)
{
    DIR *d = opendir(dir);
    if (!d)
        return 0;
    int temps = 0;
    struct dirent *e;
    while ((e = readdir(d))) {
        if (e->d_name[0] == '.')
            continue;
        if (strstr(e->d_name, ".tmp.")) {
            temps++;
            continue;
        }
        char path[4096];
        snprintf(path, sizeof path, "%s/%s", dir, e->d_name);
        CHECK_MSG(complete(ctx, path), "round %d: %s is torn or invalid (%ld bytes)", round, path, file_size(path));
    }
    closedir(d);
    return temps;
}

static void remove_temp_files(const char *dir)
{
    DIR *d = opendir(dir);
    struct dirent *e;
    while (d && (e = readdir(d)))
        if (strstr(e->d_name, ".tmp.")) {
            char path[4096];
            snprintf(path, sizeof path, "%s/%s", dir, e->d_name);
            remove(path);
        }
    if (d)
        closedir(d);
}

/* Runs argv once to the end (timing it and its writes), then `rounds` more
 * times killed: alternately at a random moment of the whole run and at a
 * random moment of its writes (after a temporary file appeared), checking
 * dir's outputs after each. */
static void kill_repeatedly(pbdr_context *ctx, char *const argv[], const char *dir, int rounds, unsigned seed,
                            int one_big_file)
{
    double t0 = now(), temp_at;
    CHECK_MSG(run(argv, dir, -1, 0, &temp_at), "%s %s did not succeed", argv[0], argv[1]);
    double full = now() - t0;
    double writing = temp_at >= 0 ? full - temp_at : 0.01;
    check_outputs(ctx, dir, 0);
    srand(seed);
    int completed = 0, temps = 0;
    for (int r = 1; r <= rounds; r++) {
        double u = (double)rand() / RAND_MAX;
        int mid_write = r % 2 == 0;
        completed += run(argv, dir, mid_write ? u * writing : u * full * 1.1, mid_write, NULL);
        temps += check_outputs(ctx, dir, r);
        remove_temp_files(dir);
    }
    printf("    %s: %.2f s a run, %.3f s of it writing; %d kills (half of them mid-write), %d runs finished first, "
           "%d temporary files left by killed writers\n",
           argv[1], full, writing, rounds - completed, completed, temps);
    CHECK(completed < rounds); /* the kills did land */
    /* With one large output, some kills land inside its write for sure; with
     * several small ones they may all fall between files. */
    if (one_big_file)
        CHECK(temps > 0);
}

TEST(crash_safety_render_exr_killed_mid_write)
{
    /* A 1024 x 768 noisy render: about 9 MB of EXR whose ZIP compression
     * takes a good part of each run. */
    static const char xml[] =
        "<scene version='3.0.0'>"
        "<sensor type='perspective'><transform name='to_world'><lookat origin='0,0,4' target='0,0,0' up='0,1,0'/>"
        "</transform><film type='hdrfilm'><integer name='width' value='1024'/><integer name='height' value='768'/>"
        "</film><sampler type='independent'><integer name='sample_count' value='1'/></sampler></sensor>"
        "<emitter type='constant'><rgb name='radiance' value='1'/></emitter>"
        "<shape type='sphere'><bsdf type='diffuse'/></shape></scene>";
    char scene[4096], out_dir[4096], out[4096], pbdr[4096];
    snprintf(scene, sizeof scene, "%s/scene.xml", test_tmpdir());
    test_write_bytes(scene, xml, strlen(xml));
    snprintf(out_dir, sizeof out_dir, "%s/out", test_tmpdir());
    mkdir(out_dir, 0755);
    snprintf(out, sizeof out, "%s/image.exr", out_dir);
    snprintf(pbdr, sizeof pbdr, "%s/cli/pbdr", PBDR_BUILD_DIR);
    char *argv[] = {pbdr, "render", scene, "-o", out, "--threads", "2", "--quiet", NULL};
    pbdr_context *ctx = test_context(1);
    kill_repeatedly(ctx, argv, out_dir, test_sanitized() ? 6 : 10, 12345, 1);
    CHECK(file_size(out) > 1000000);
    pbdr_context_release(ctx);
}

static double lumpy(int x, int y, int z)
{
    return 0.5 + 0.3 * ((x * 5 + y * 3 + z) % 7);
}

TEST(crash_safety_grad_outputs_killed_mid_write)
{
    /* pbdr grad writes grad.json (the RGB albedo's gradient among others)
     * and a .vdb of the density grid's gradient. */
    pbdr_context *ctx = test_context(1);
    grad_write_vol(ctx, "grid.vol", 48, lumpy);
    char xml[4096];
    snprintf(xml, sizeof xml,
             "<scene version='3.0.0'><integrator type='volpath'><integer name='max_depth' value='3'/></integrator>"
             "<sensor type='perspective'><transform name='to_world'><lookat origin='0.5,0.5,3' target='0.5,0.5,0.5' "
             "up='0,1,0'/></transform><film type='hdrfilm'><integer name='width' value='24'/>"
             "<integer name='height' value='24'/></film></sensor>"
             "<emitter type='constant'><rgb name='radiance' value='1'/></emitter>"
             "<shape type='cube'><transform name='to_world'><scale value='0.5'/><translate x='0.5' y='0.5' z='0.5'/>"
             "</transform><bsdf type='null'/><medium type='heterogeneous' name='interior' id='smoke'>"
             "<volume type='gridvolume' name='sigma_t'><string name='filename' value='%s/grid.vol'/></volume>"
             "<rgb name='albedo' value='0.8'/></medium></shape></scene>",
             test_tmpdir());
    char scene[4096], target[4096], out_dir[4096], pbdr[4096];
    snprintf(scene, sizeof scene, "%s/scene.xml", test_tmpdir());
    test_write_bytes(scene, xml, strlen(xml));
    snprintf(target, sizeof target, "%s/target.xml", test_tmpdir());
    test_write_bytes(target, xml, strlen(xml));
    snprintf(out_dir, sizeof out_dir, "%s/grad", test_tmpdir());
    snprintf(pbdr, sizeof pbdr, "%s/cli/pbdr", PBDR_BUILD_DIR);
    char *argv[] = {pbdr, "grad", scene, "--target-scene", target, "--target-spp", "2", "--spp", "2",
                    "--param", "smoke.sigma_t.data", "--param", "smoke.albedo.value", "--threads", "2",
                    "--quiet", "-o", out_dir, NULL};
    kill_repeatedly(ctx, argv, out_dir, test_sanitized() ? 6 : 10, 777, 0);
    pbdr_context_release(ctx);
}

/* The Python package (python/pbdr) in the suite: its test scripts
 * (python/tests/test_api.py and test_torch.py, one process each, so that
 * torch is imported once), the Python albedo example against the C one,
 * and the installed package.
 * Each script prints a line per check and exits 0 when all passed, 77 when
 * what it needs (torch) is missing. */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/wait.h>

#include "pbdr.h"
#include "test.h"

#ifndef PBDR_PYTHON
#define PBDR_PYTHON ""
#endif

/* Runs a shell command (stderr joined), its output into out; the exit code,
 * or -1 if it did not exit. */
static int run(const char *cmd, char *out, size_t size)
{
    FILE *p = popen(cmd, "r");
    if (!p)
        return -1;
    size_t n = fread(out, 1, size - 1, p);
    out[n] = '\0';
    int status = pclose(p);
    return WIFEXITED(status) ? WEXITSTATUS(status) : -1;
}

/* Prints a child's output indented, so that its summary line is not taken
 * for the runner's. */
static void print_indented(const char *out)
{
    for (const char *l = out; *l;) {
        const char *e = strchr(l, '\n');
        size_t n = e ? (size_t)(e - l) : strlen(l);
        printf("    %.*s\n", (int)n, l);
        l += n + (e ? 1 : 0);
    }
}

static void need_python(void)
{
    if (test_sanitized())
        test_skip("the uninstrumented Python would load the ASan-built library");
    if (!PBDR_PYTHON[0])
        test_skip("no python3 with NumPy was found when configuring");
}

/* The environment a script runs in: the build tree's package, the build
 * tree's library (as configured, not $PBDR_LIBRARY), the pbdr command. */
static void env_prefix(char *buf, size_t size)
{
    snprintf(buf, size,
             "cd '%s' && env -u PBDR_LIBRARY PYTHONPATH='%s/python' PBDR_CLI='%s/cli/pbdr' PYTHONDONTWRITEBYTECODE=1",
             test_tmpdir(), PBDR_BUILD_DIR, PBDR_BUILD_DIR);
}

static void run_script(const char *script, const char *args)
{
    need_python();
    static char out[1 << 18];
    char cmd[8192], env[4096];
    env_prefix(env, sizeof env);
    snprintf(cmd, sizeof cmd, "%s '%s' '%s/python/tests/%s' %s 2>&1", env, PBDR_PYTHON, PBDR_SOURCE_DIR, script,
             args);
    int rc = run(cmd, out, sizeof out);
    print_indented(out);
    if (rc == 77)
        test_skip("the script's requirements are missing (see its output)");
    CHECK_MSG(rc == 0, "%s exited with %d", script, rc);
    CHECK_MSG(strstr(out, " passed, 0 failed") != NULL, "%s: no summary line", script);
}

TEST(python_api_entry_points_errors_and_zero_copy)
{
    run_script("test_api.py", "");
}

TEST(python_torch_autograd_function)
{
    run_script("test_torch.py", "");
}

TEST(python_albedo_fit_matches_the_c_example)
{
    /* Same scene, seeds, loss and Adam: the Python loop must reach the C
     * example's loss and albedo (printed to 3 digits), which fell >= 10x. */
    need_python();
    static char py[16384], c[16384];
    char cmd[8192], env[4096];
    env_prefix(env, sizeof env);
    snprintf(cmd, sizeof cmd, "%s '%s' '%s/examples/python/fit_albedo.py' 2>&1", env, PBDR_PYTHON, PBDR_SOURCE_DIR);
    int rc = run(cmd, py, sizeof py);
    print_indented(py);
    CHECK_MSG(rc == 0, "fit_albedo.py exited with %d", rc);
    snprintf(cmd, sizeof cmd, "'%s/examples/example-fit-albedo' 2>&1", PBDR_BUILD_DIR);
    rc = run(cmd, c, sizeof c);
    print_indented(c);
    CHECK_MSG(rc == 0, "example-fit-albedo exited with %d", rc);
    const char *e = strchr(c, '\n');
    size_t n = e ? (size_t)(e - c) : strlen(c);
    CHECK_MSG(n > 10 && strncmp(py, c, n) == 0, "Python and C fits differ:\n  %.*s\n  %.*s", (int)n, py, (int)n, c);
}

TEST(python_package_installed_by_meson)
{
    /* meson install into a staging folder; the staged package imports
     * from the site directory and loads the staged library (its
     * configured path is the final prefix, so $PBDR_LIBRARY points at the
     * staged copy). */
    need_python();
    const char *stage = test_path("stage");
    static char out[16384];
    char cmd[8192];
    snprintf(cmd, sizeof cmd, "meson install -C '%s' --no-rebuild --quiet --destdir '%s' 2>&1", PBDR_BUILD_DIR, stage);
    int rc = run(cmd, out, sizeof out);
    CHECK_MSG(rc == 0, "meson install failed (%d): %s", rc, out);
    snprintf(cmd, sizeof cmd,
             "init=$(find '%s' -path '*/pbdr/__init__.py' | head -n 1); "
             "lib=$(find '%s' -name 'libpbdr.so.*' | head -n 1); "
             "cd '%s' && PYTHONPATH=$(dirname \"$(dirname \"$init\")\") PBDR_LIBRARY=\"$lib\" '%s' -c \""
             "import pbdr, pbdr._config as c, os; "
             "import sys; assert pbdr.__file__.startswith('%s'), pbdr.__file__; "
             "site = os.path.dirname(os.path.dirname(pbdr.__file__))[len('%s'):]; "
             "assert site in sys.path, (site, 'is not on sys.path: import pbdr would fail once installed'); "
             "assert c.LIBRARY.endswith('libpbdr.so.%d.%d'), c.LIBRARY; "
             "s = pbdr.Context(threads=1).load_scene_string(\\\"<scene version='3.0.0'><sensor type='perspective'>"
             "<film type='hdrfilm'><integer name='width' value='4'/><integer name='height' value='3'/></film>"
             "</sensor><emitter type='constant'/></scene>\\\"); "
             "img = s.render(spp=2); assert img.shape == (3, 4, 3) and abs(img.mean() - 1) < 1e-5, img.mean(); "
             "print('installed', pbdr.__file__, pbdr.version())\" 2>&1",
             stage, stage, test_tmpdir(), PBDR_PYTHON, stage, stage, PBDR_VERSION_MAJOR, PBDR_VERSION_MINOR);
    rc = run(cmd, out, sizeof out);
    print_indented(out);
    CHECK_MSG(rc == 0 && strstr(out, "installed "), "the installed package failed (%d)", rc);
}

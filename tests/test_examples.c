/* The example programs build against an installed pbdr with nothing but
 * `cc $(pkg-config --cflags --libs pbdr)`, and do what they say. */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/wait.h>

#include "test.h"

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

TEST(example_fit_albedo_against_installed_library)
{
    if (test_sanitized())
        test_skip("links an uninstrumented program against the ASan-built library");
    /* Install into a staging folder, compile the example with pkg-config
     * only, run it: it fits a wall's albedo and succeeds when its loss fell
     * at least 10x. */
    if (system("command -v pkg-config >/dev/null 2>&1 && command -v cc >/dev/null 2>&1") != 0)
        test_skip("pkg-config or cc missing");
    const char *stage = test_path("stage");
    char cmd[8192], out[8192];
    snprintf(cmd, sizeof cmd, "meson install -C '%s' --no-rebuild --quiet --destdir '%s' 2>&1", PBDR_BUILD_DIR, stage);
    int rc = run(cmd, out, sizeof out);
    CHECK_MSG(rc == 0, "meson install failed (%d): %s", rc, out);
    snprintf(cmd, sizeof cmd,
             "pc=$(find '%s' -name pbdr.pc | head -n 1); "
             "PKG_CONFIG_PATH=$(dirname \"$pc\") PKG_CONFIG_SYSROOT_DIR='%s' "
             "cc '%s/examples/fit_albedo.c' $(PKG_CONFIG_PATH=$(dirname \"$pc\") PKG_CONFIG_SYSROOT_DIR='%s' "
             "pkg-config --cflags --libs pbdr) -o '%s/fit_albedo' 2>&1 && "
             "LD_LIBRARY_PATH=$(dirname $(find '%s' -name 'libpbdr.so' | head -n 1)) '%s/fit_albedo' 2>&1",
             stage, stage, test_source_dir(), stage, test_tmpdir(), stage, test_tmpdir());
    rc = run(cmd, out, sizeof out);
    printf("    %s", out);
    CHECK_MSG(rc == 0, "the example failed (%d): %s", rc, out);
    double first = 0, last = 1;
    const char *l = strstr(out, "loss ");
    CHECK(l && sscanf(l, "loss %lf -> %lf", &first, &last) == 2);
    CHECK_MSG(last * 10 <= first, "loss %.3g -> %.3g: not 10x lower", first, last);
}

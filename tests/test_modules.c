/* The run-time modules (core/module.h): a surface scene renders without
 * mapping OpenVDB (media/vdb_module.h), the first .vdb file maps it, and a
 * module that cannot be opened is an error naming the .vdb file and the
 * module's file. Each test runs in a process of its own (tests/test_main.c),
 * so each sees the module loaded at most by itself. */
#include <dlfcn.h>
#include <limits.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/wait.h>
#include <unistd.h>
#include <zlib.h>

#include "core/context.h"
#include "core/fileio.h"
#include "media/grid.h"
#include "media/grid_io.h"
#include "media/vdb_module.h"
#include "pbdr.h"
#include "test.h"

/* The first line of /proc/self/maps that contains needle, copied into line
 * (NULL when there is none). */
static const char *mapped(const char *needle, char *line, size_t size)
{
    FILE *f = fopen("/proc/self/maps", "r");
    CHECK(f != NULL);
    if (!f)
        return NULL;
    const char *found = NULL;
    while (!found && fgets(line, (int)size, f))
        if (strstr(line, needle))
            found = line;
    fclose(f);
    return found;
}

/* Libraries only the OpenVDB module needs (Embree brings TBB itself). */
static const char *const vdb_only[] = {"libopenvdb", "libboost_iostreams", "libblosc", VDB_MODULE_FILE};

TEST(module_surface_render_maps_no_openvdb)
{
    pbdr_context *ctx = test_context(1);
    char scene_path[4096];
    snprintf(scene_path, sizeof scene_path, "%s/scenes/cbox.xml", test_source_dir());
    const pbdr_define defs[] = {{"res", "24"}, {"spp", "2"}};
    pbdr_scene_options so;
    pbdr_scene_options_init(&so);
    so.defines = defs;
    so.define_count = 2;
    pbdr_scene *scene = NULL;
    REQUIRE_OK(ctx, pbdr_scene_load_file(ctx, scene_path, &so, &scene));
    pbdr_image *img = NULL;
    REQUIRE_OK(ctx, pbdr_render(ctx, scene, NULL, &img, NULL));
    double sum = 0;
    const size_t n = (size_t)pbdr_image_width(img) * pbdr_image_height(img) * pbdr_image_channels(img);
    for (size_t i = 0; i < n; i++)
        sum += pbdr_image_data(img)[i];
    CHECK_MSG(sum > 0, "the Cornell box rendered black");
    pbdr_image_release(img);
    pbdr_scene_release(scene);

    char line[4096];
    CHECK(!vdb_module_loaded());
    for (size_t i = 0; i < sizeof vdb_only / sizeof vdb_only[0]; i++)
        CHECK_MSG(!mapped(vdb_only[i], line, sizeof line), "a surface render mapped %s", line);

    /* The same look-up finds OpenVDB once a .vdb file is written and read,
     * and the module is the build tree's (core/module.h: this program runs
     * from the build tree). */
    grid g, back;
    const int res[3] = {2, 1, 1};
    const float voxels[2] = {1.5f, 0.25f};
    REQUIRE_OK(ctx, grid_create_dense(ctx, &g, res, 1, voxels, NULL, GRID_OUTSIDE_BACKGROUND));
    const char *path = test_path("two.vdb");
    REQUIRE_OK(ctx, grid_save_vdb(ctx, path, "density", &g));
    REQUIRE_OK(ctx, grid_load_vdb(ctx, path, "density", &back));
    float v = 0;
    grid_voxel(&back, 1, 0, 0, &v);
    CHECK_MSG(v == 0.25f, "voxel (1, 0, 0) read back as %g", (double)v);
    CHECK(vdb_module_loaded());
    CHECK_MSG(mapped("libopenvdb", line, sizeof line), "libopenvdb is not in /proc/self/maps after a .vdb load");
    char build[PATH_MAX], want[PATH_MAX + 32];
    CHECK(realpath(PBDR_BUILD_DIR, build) != NULL);
    snprintf(want, sizeof want, "%s/media/%s", build, VDB_MODULE_FILE);
    CHECK_MSG(mapped(want, line, sizeof line), "%s is not mapped", want);
    grid_free(&g);
    grid_free(&back);
    pbdr_context_release(ctx);
}

/* grid_load_vdb with $PBDR_VDB_MODULE set to module: fails, naming the .vdb
 * file, the module's file and expect (part of the loader's reason). */
static void check_module_refused(const char *module, const char *expect)
{
    setenv(VDB_MODULE_ENV, module, 1);
    pbdr_context *ctx = test_context(1);
    const char *path = test_path("cloud.vdb");
    grid g;
    pbdr_status st = grid_load_vdb(ctx, path, NULL, &g);
    CHECK_MSG(st == PBDR_ERROR_UNSUPPORTED, "status %d", (int)st);
    const char *msg = pbdr_last_error(ctx);
    CHECK_MSG(strncmp(msg, path, strlen(path)) == 0, "the message does not start with the .vdb file: %s", msg);
    CHECK_MSG(strstr(msg, module) != NULL, "the message does not name the module %s: %s", module, msg);
    CHECK_MSG(strstr(msg, expect) != NULL, "the message does not say '%s': %s", expect, msg);
    CHECK(!vdb_module_loaded());
    /* a second use reports the same, without another attempt */
    CHECK(grid_save_vdb(ctx, path, NULL, &g) == PBDR_ERROR_UNSUPPORTED);
    CHECK_MSG(strstr(pbdr_last_error(ctx), module) != NULL, "%s", pbdr_last_error(ctx));
    pbdr_context_release(ctx);
}

TEST(module_vdb_missing_file_names_vdb_and_module)
{
    check_module_refused(test_path("nowhere/pbdr-vdb.so"), "no such file");
}

TEST(module_vdb_not_a_shared_object)
{
    const char *module = test_path("pbdr-vdb.so");
    test_write_bytes(module, "not an ELF file\n", 16);
    check_module_refused(module, "did not load");
}

/* A real shared library (zlib, already mapped) that is not the module. */
TEST(module_vdb_library_without_entry_point)
{
    Dl_info info;
    CHECK(dladdr((void *)zlibVersion, &info) && info.dli_fname);
    char zlib[PATH_MAX];
    CHECK(realpath(info.dli_fname, zlib) != NULL);
    check_module_refused(zlib, "no symbol " VDB_MODULE_ENTRY);
}

/* What the command prints for a scene whose medium is a .vdb file when the
 * module cannot be opened: the scene's file:line, the .vdb file, the module. */
TEST(module_vdb_missing_cli_error)
{
    FILE *f = fopen(test_path("scene.xml"), "w");
    CHECK(f != NULL);
    if (!f)
        return;
    fprintf(f, "<scene version='3.0.0'>\n"
               "<sensor type='perspective'><film type='hdrfilm'><integer name='width' value='4'/>"
               "<integer name='height' value='4'/></film></sensor>\n"
               "<shape type='cube'><bsdf type='null'/><medium type='heterogeneous' name='interior'>\n"
               "<volume type='gridvolume' name='sigma_t'><string name='filename' value='smoke.vdb'/></volume>\n"
               "</medium></shape>\n</scene>\n");
    fclose(f);
    char module[4096], cmd[16384];
    snprintf(module, sizeof module, "%s", test_path("nowhere/pbdr-vdb.so"));
    snprintf(cmd, sizeof cmd, "cd '%s' && %s='%s' '%s/cli/pbdr' render scene.xml -o out.exr --quiet 2> err.txt",
             test_tmpdir(), VDB_MODULE_ENV, module, PBDR_BUILD_DIR);
    int status = system(cmd);
    CHECK_MSG(WIFEXITED(status) && WEXITSTATUS(status) != 0, "pbdr render succeeded without its OpenVDB module");
    char *err = NULL;
    pbdr_context *ctx = test_context(1);
    REQUIRE_OK(ctx, file_read_all(ctx, test_path("err.txt"), 1 << 16, &err, NULL));
    CHECK_MSG(strstr(err, "scene.xml:4") != NULL, "no file:line: %s", err);
    CHECK_MSG(strstr(err, "smoke.vdb") != NULL, "the .vdb file is not named: %s", err);
    CHECK_MSG(strstr(err, module) != NULL, "the module is not named: %s", err);
    CHECK(access(test_path("out.exr"), F_OK) != 0);
    free(err);
    pbdr_context_release(ctx);
}

/* The module exports its entry point and nothing else (media/vdb_module.map):
 * OpenVDB's inline members that vdb_io.cpp instantiates stay local to it. */
TEST(module_vdb_exports_only_its_entry_point)
{
    if (system("command -v nm >/dev/null 2>&1") != 0)
        test_skip("nm missing");
    char cmd[8192];
    snprintf(cmd, sizeof cmd, "nm -D --defined-only '%s/media/%s'", PBDR_BUILD_DIR, VDB_MODULE_FILE);
    FILE *p = popen(cmd, "r");
    CHECK(p != NULL);
    if (!p)
        return;
    char line[1024];
    int entry = 0, other = 0;
    while (fgets(line, sizeof line, p)) {
        line[strcspn(line, "\n")] = '\0';
        const char *name = strrchr(line, ' ');
        name = name ? name + 1 : line;
        if (strcmp(name, VDB_MODULE_ENTRY) == 0)
            entry++;
        else if (other++ < 5)
            test_fail(__FILE__, __LINE__, "%s exports %s", VDB_MODULE_FILE, name);
    }
    CHECK(pclose(p) == 0);
    CHECK_MSG(entry == 1 && other == 0, "%d entry points, %d other symbols", entry, other);
}

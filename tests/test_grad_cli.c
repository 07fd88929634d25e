/* `pbdr grad` end to end: the command is run as a user would run it
 * (build/cli/pbdr through system()), its grad.json is parsed with a tiny
 * number extractor, and its gradient files are read back through the
 * library: PRB against finite differences on a surface, a density grid's
 * .vdb, a texture's .exr, and the errors that must leave nothing behind. */
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>

#include "core/image.h"
#include "media/grid.h"
#include "media/grid_io.h"
#include "pbdr.h"
#include "test.h"

/* ------------------------------------------------------------ helpers */

static void write_text(const char *name, const char *text)
{
    FILE *f = fopen(test_path(name), "w");
    CHECK(f != NULL);
    if (!f)
        exit(1);
    fputs(text, f);
    fclose(f);
}

static char *read_text(const char *path)
{
    FILE *f = fopen(path, "rb");
    if (!f)
        return NULL;
    fseek(f, 0, SEEK_END);
    long n = ftell(f);
    fseek(f, 0, SEEK_SET);
    char *s = malloc((size_t)n + 1);
    size_t got = fread(s, 1, (size_t)n, f);
    s[got] = '\0';
    fclose(f);
    return s;
}

static int file_exists(const char *path)
{
    struct stat st;
    return stat(path, &st) == 0;
}

/* Runs `pbdr grad <args>` in the test folder; stderr goes to grad.err.
 * Returns the exit status (-1 when it did not exit normally). */
static int run_grad(const char *fmt, ...)
{
    char args[8192], cmd[16384];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(args, sizeof args, fmt, ap);
    va_end(ap);
    snprintf(cmd, sizeof cmd, "cd '%s' && '%s/cli/pbdr' grad %s --quiet 2> grad.err", test_tmpdir(), PBDR_BUILD_DIR,
             args);
    int status = system(cmd);
    return WIFEXITED(status) ? WEXITSTATUS(status) : -1;
}

/* The text after `"key":` at or after from (NULL if absent). */
static const char *json_key(const char *from, const char *key)
{
    char quoted[512];
    snprintf(quoted, sizeof quoted, "\"%s\"", key);
    const char *p = from ? strstr(from, quoted) : NULL;
    if (!p)
        return NULL;
    p += strlen(quoted);
    while (*p == ' ')
        p++;
    return *p == ':' ? p + 1 : NULL;
}

/* A number, or element i of an array of numbers, after a key. */
static double json_number_at(const char *from, const char *key, int i)
{
    const char *p = json_key(from, key);
    CHECK_MSG(p != NULL, "grad.json has no \"%s\"", key);
    if (!p)
        return NAN;
    while (*p == ' ')
        p++;
    if (*p == '[') {
        p++;
        for (int k = 0; k < i; k++) {
            p = strchr(p, ',');
            if (!p)
                return NAN;
            p++;
        }
    }
    char *end;
    double v = strtod(p, &end);
    return end == p ? NAN : v;
}

/* The object of one parameter inside "params". */
static const char *json_param(const char *json, const char *name)
{
    const char *params = json_key(json, "params");
    const char *p = json_key(params, name);
    CHECK_MSG(p != NULL, "grad.json has no parameter \"%s\"", name);
    return p;
}

/* Renders XML through the library and writes it as an EXR in the test folder. */
static void write_render(pbdr_context *ctx, const char *xml, int spp, const char *name)
{
    pbdr_image *img = test_render_xml(ctx, xml, test_tmpdir(), spp, 3);
    REQUIRE_OK(ctx, pbdr_image_write(ctx, img, test_path(name)));
    pbdr_image_release(img);
}

/* A diffuse rectangle (bsdf id X) lit by a tilted area light, 16x16, path
 * tracing to depth 3; `reflectance` is the BSDF's reflectance element. */
static const char *surface_xml(const char *reflectance)
{
    static char xml[4096];
    snprintf(xml, sizeof xml,
             "<scene version='3.0.0'>"
             "<integrator type='path'><integer name='max_depth' value='3'/></integrator>"
             "<sensor type='perspective'><float name='fov' value='40'/>"
             "<transform name='to_world'><lookat origin='0,0,3' target='0,0,0' up='0,1,0'/></transform>"
             "<film type='hdrfilm'><integer name='width' value='16'/><integer name='height' value='16'/>"
             "<rfilter type='box'/></film></sensor>"
             "<bsdf type='diffuse' id='X'>%s</bsdf>"
             "<shape type='rectangle'><ref id='X'/></shape>"
             "<shape type='rectangle'><transform name='to_world'><scale value='0.5'/><rotate x='1' angle='150'/>"
             "<translate y='1.2' z='1.5'/></transform>"
             "<emitter type='area'><rgb name='radiance' value='8'/></emitter></shape>"
             "</scene>",
             reflectance);
    return xml;
}

/* ---------------------------------------------------------------- tests */

TEST(grad_cli_prb_matches_finite_differences)
{
    pbdr_context *ctx = test_context(0);
    write_text("scene.xml", surface_xml("<rgb name='reflectance' value='0.6, 0.5, 0.4'/>"));
    write_text("target.xml", surface_xml("<rgb name='reflectance' value='0.3, 0.25, 0.2'/>"));
    write_render(ctx, surface_xml("<rgb name='reflectance' value='0.3, 0.25, 0.2'/>"), 256, "target.exr");

    /* Per seed, PRB (adjoint seed S + 1) and central differences (seed S on
     * both sides) estimate the same gradient; at 512 spp on this directly lit
     * surface their spread is well below 10 %. */
    for (int seed = 1; seed <= 2; seed++) {
        double prb[3], fd[3];
        const char *methods[2] = {"prb", "fd"};
        for (int m = 0; m < 2; m++) {
            int rc = run_grad("scene.xml --target target.exr --param X.reflectance.value --spp 512 --seed %d "
                              "--method %s -o out_%s_%d",
                              seed, methods[m], methods[m], seed);
            char json_name[64];
            snprintf(json_name, sizeof json_name, "out_%s_%d/grad.json", methods[m], seed);
            char *err = read_text(test_path("grad.err"));
            CHECK_MSG(rc == 0, "pbdr grad --method %s exited %d: %s", methods[m], rc, err ? err : "");
            free(err);
            char *json = read_text(test_path(json_name));
            CHECK_MSG(json != NULL, "no %s", json_name);
            if (!json)
                return;
            CHECK(strstr(json, "\"kind\": \"rgb\"") != NULL);
            CHECK(json_number_at(json, "loss", 0) > 0);
            CHECK(json_number_at(json, "spp", 0) == 512);
            CHECK(json_number_at(json, "nonfinite_dropped", 0) == 0);
            const char *p = json_param(json, "X.reflectance.value");
            for (int c = 0; c < 3; c++) {
                double *dst = m ? fd : prb;
                dst[c] = json_number_at(p, "value", c);
                /* for an rgb parameter the per-channel sum is the value */
                CHECK_NEAR(json_number_at(p, "sum", c), dst[c], 1e-6 * fabs(dst[c]));
            }
            free(json);
        }
        for (int c = 0; c < 3; c++) {
            printf("    seed %d channel %d: prb %.6g fd %.6g\n", seed, c, prb[c], fd[c]);
            /* The scene is brighter than the target: raising the reflectance raises the L2 loss. */
            CHECK_MSG(prb[c] > 0 && fd[c] > 0, "channel %d: gradient should be positive (prb %g, fd %g)", c, prb[c],
                      fd[c]);
            CHECK_MSG(fabs(prb[c] - fd[c]) <= 0.1 * fabs(fd[c]), "channel %d: prb %g vs fd %g", c, prb[c], fd[c]);
        }
    }

    /* The target may also be a scene, rendered through the same sensor size. */
    CHECK(run_grad("scene.xml --target-scene target.xml --target-spp 64 --param X.reflectance.value --spp 64 "
                   "--loss rel_l2 --method rb -o out_scene") == 0);
    char *json = read_text(test_path("out_scene/grad.json"));
    CHECK(json != NULL);
    if (json) {
        const char *p = json_param(json, "X.reflectance.value");
        CHECK(json_number_at(p, "value", 0) > 0);
        CHECK(strstr(json, "\"loss_type\": \"rel_l2\"") != NULL);
        CHECK(strstr(json, "\"method\": \"rb\"") != NULL);
    }
    free(json);
    pbdr_context_release(ctx);
}

/* A unit-cube medium (null boundary) under a sky, with a 5 x 4 x 3 density grid. */
static const char *medium_xml(const char *scale)
{
    static char xml[4096];
    snprintf(xml, sizeof xml,
             "<scene version='3.0.0'>"
             "<integrator type='volpath'><integer name='max_depth' value='4'/></integrator>"
             "<sensor type='perspective'><float name='fov' value='35'/>"
             "<transform name='to_world'><lookat origin='0.5,0.6,3' target='0.5,0.5,0.5' up='0,1,0'/></transform>"
             "<film type='hdrfilm'><integer name='width' value='16'/><integer name='height' value='16'/>"
             "<rfilter type='box'/></film></sensor>"
             "<emitter type='constant'><rgb name='radiance' value='0.5, 0.6, 0.8'/></emitter>"
             "<shape type='cube'><transform name='to_world'><scale value='0.5'/><translate x='0.5' y='0.5' z='0.5'/>"
             "</transform><bsdf type='null'/>"
             "<medium type='heterogeneous' name='interior' id='smoke'>"
             "<volume type='gridvolume' name='sigma_t'><string name='filename' value='density.vol'/></volume>"
             "<float name='scale' value='%s'/><float name='albedo' value='0.7'/></medium></shape>"
             "</scene>",
             scale);
    return xml;
}

TEST(grad_cli_grid_gradient_is_a_vdb)
{
    pbdr_context *ctx = test_context(0);
    const int res[3] = {5, 4, 3};
    float data[60];
    for (int i = 0; i < 60; i++)
        data[i] = 1.f + (float)((i * 7) % 5);
    grid g;
    REQUIRE_OK(ctx, grid_create_dense(ctx, &g, res, 1, data, NULL, GRID_OUTSIDE_CLAMP));
    REQUIRE_OK(ctx, grid_save_vol(ctx, test_path("density.vol"), &g, v3(0, 0, 0), v3(1, 1, 1)));
    grid_free(&g);
    write_text("smoke.xml", medium_xml("1"));
    write_render(ctx, medium_xml("0.4"), 64, "target.exr");

    CHECK(run_grad("smoke.xml --target target.exr --param smoke.sigma_t.data --spp 16 -o out") == 0);
    char *json = read_text(test_path("out/grad.json"));
    CHECK(json != NULL);
    if (!json)
        return;
    const char *p = json_param(json, "smoke.sigma_t.data");
    CHECK(strstr(p, "\"kind\": \"grid\"") != NULL);
    CHECK(strstr(p, "\"shape\": [5, 4, 3]") != NULL);
    CHECK(strstr(p, "\"file\": \"smoke.sigma_t.data.vdb\"") != NULL);
    double json_sum = json_number_at(p, "sum", 0);
    free(json);

    grid dg;
    REQUIRE_OK(ctx, grid_load_vdb(ctx, test_path("out/smoke.sigma_t.data.vdb"), "smoke.sigma_t.data", &dg));
    for (int a = 0; a < 3; a++) {
        CHECK(dg.origin[a] == 0);
        CHECK(dg.res[a] == res[a]);
    }
    double sum = 0;
    float v;
    for (int k = 0; k < res[2]; k++)
        for (int j = 0; j < res[1]; j++)
            for (int i = 0; i < res[0]; i++) {
                grid_voxel(&dg, i, j, k, &v);
                sum += v;
            }
    grid_free(&dg);
    printf("    voxel sum %.9g, grad.json sum %.9g\n", sum, json_sum);
    /* The scene's density is 2.5 times the target's: the loss moves with it. */
    CHECK(fabs(json_sum) > 0);
    CHECK_NEAR(sum, json_sum, 1e-5 * fabs(json_sum) + 1e-12);

    /* Finite differences on a grid take the chosen entries only. */
    CHECK(run_grad("smoke.xml --target target.exr --param smoke.sigma_t.data --spp 16 --method fd "
                   "--fd-indices 0,9 -o out_fd") == 0);
    json = read_text(test_path("out_fd/grad.json"));
    CHECK(json != NULL);
    if (json) {
        p = json_param(json, "smoke.sigma_t.data");
        CHECK(strstr(p, "\"indices\": [0, 9]") != NULL);
        CHECK(strstr(p, "\"file\": null") != NULL);
        CHECK(isfinite(json_number_at(p, "value", 1)));
    }
    free(json);
    CHECK(!file_exists(test_path("out_fd/smoke.sigma_t.data.vdb")));
    pbdr_context_release(ctx);
}

TEST(grad_cli_texture_gradient_is_an_exr)
{
    pbdr_context *ctx = test_context(0);
    image tex;
    REQUIRE_OK(ctx, image_alloc(ctx, &tex, 4, 2, 3));
    for (int i = 0; i < 24; i++)
        tex.data[i] = 0.3f + 0.05f * (float)(i % 7);
    REQUIRE_OK(ctx, image_write(ctx, test_path("tex.exr"), &tex));
    image_free(&tex);
    write_text("scene.xml", surface_xml("<texture type='bitmap' name='reflectance'>"
                                        "<string name='filename' value='tex.exr'/></texture>"));
    write_render(ctx, surface_xml("<rgb name='reflectance' value='0.2'/>"), 64, "target.exr");

    CHECK(run_grad("scene.xml --target target.exr --param X.reflectance.data --spp 16 -o out") == 0);
    char *json = read_text(test_path("out/grad.json"));
    CHECK(json != NULL);
    if (!json)
        return;
    const char *p = json_param(json, "X.reflectance.data");
    CHECK(strstr(p, "\"kind\": \"texture\"") != NULL);
    CHECK(strstr(p, "\"shape\": [2, 4, 3]") != NULL);
    CHECK(strstr(p, "\"file\": \"X.reflectance.data.exr\"") != NULL);
    double json_sum[3];
    for (int c = 0; c < 3; c++)
        json_sum[c] = json_number_at(p, "sum", c);
    free(json);

    image G;
    REQUIRE_OK(ctx, image_read(ctx, test_path("out/X.reflectance.data.exr"), &G));
    CHECK(G.width == 4 && G.height == 2 && G.channels == 3);
    for (int c = 0; c < 3 && G.channels == 3; c++) {
        double s = 0;
        for (int i = 0; i < G.width * G.height; i++)
            s += G.data[3 * i + c];
        CHECK(json_sum[c] > 0); /* brighter than the target */
        CHECK_NEAR(s, json_sum[c], 1e-5 * fabs(json_sum[c]));
    }
    image_free(&G);

    /* Finite differences on an array without --fd-indices is an error. */
    CHECK(run_grad("scene.xml --target target.exr --param X.reflectance.data --method fd -o out_fd") != 0);
    char *err = read_text(test_path("grad.err"));
    CHECK(err && strstr(err, "--fd-indices") != NULL);
    free(err);
    CHECK(!file_exists(test_path("out_fd/grad.json")));
    pbdr_context_release(ctx);
}

TEST(grad_cli_errors_leave_no_output)
{
    pbdr_context *ctx = test_context(0);
    write_text("scene.xml", surface_xml("<rgb name='reflectance' value='0.6, 0.5, 0.4'/>"));
    write_render(ctx, surface_xml("<rgb name='reflectance' value='0.3'/>"), 16, "target.exr");
    image small;
    REQUIRE_OK(ctx, image_alloc(ctx, &small, 8, 8, 3));
    REQUIRE_OK(ctx, image_write(ctx, test_path("small.exr"), &small));
    image_free(&small);
    write_text("afile", "not a folder");

    static const struct {
        const char *what, *args, *outdir, *message;
    } cases[] = {
        {"unknown param", "scene.xml --target target.exr --param X.reflectanc.value -o out1", "out1",
         "X.reflectance.value"},
        {"missing target", "scene.xml --param X.reflectance.value -o out2", "out2", "--target"},
        {"wrong target size", "scene.xml --target small.exr --param X.reflectance.value -o out3", "out3",
         "small.exr"},
        {"unwritable outdir", "scene.xml --target target.exr --param X.reflectance.value -o afile/out4",
         "afile/out4", "afile/out4"},
        {"missing outdir", "scene.xml --target target.exr --param X.reflectance.value", NULL, "-o"},
        {"bad method", "scene.xml --target target.exr --param X.reflectance.value --method adam -o out5", "out5",
         "adam"},
    };
    for (size_t i = 0; i < sizeof cases / sizeof cases[0]; i++) {
        int rc = run_grad("%s", cases[i].args);
        CHECK_MSG(rc > 0 && rc < 128, "%s: exit status %d", cases[i].what, rc);
        char *err = read_text(test_path("grad.err"));
        CHECK_MSG(err != NULL, "%s: no stderr", cases[i].what);
        if (!err)
            continue;
        size_t n = strlen(err);
        CHECK_MSG(n > 0 && strchr(err, '\n') == err + n - 1, "%s: not one line: %s", cases[i].what, err);
        CHECK_MSG(strncmp(err, "pbdr: error: ", 13) == 0, "%s: %s", cases[i].what, err);
        CHECK_MSG(strstr(err, cases[i].message) != NULL, "%s: message does not mention '%s': %s", cases[i].what,
                  cases[i].message, err);
        printf("    %-18s %s", cases[i].what, err);
        free(err);
        if (cases[i].outdir) {
            char json[512];
            snprintf(json, sizeof json, "%s/grad.json", cases[i].outdir);
            CHECK_MSG(!file_exists(test_path(json)), "%s: %s was left behind", cases[i].what, json);
        }
    }
    pbdr_context_release(ctx);
}

/* Vertex positions through the CLI: an emissive quad against a target where
 * it sits further right. The x-column sum of the gradient is the derivative
 * along an x translation; PRB with the boundary term matches central
 * differences of the four x coordinates, and --no-boundary gives zero (the
 * quad's radiance does not depend on where it is, only its outline does). */
TEST(grad_cli_vertex_positions_boundary)
{
    static const char *quad =
        "<scene version='3.0.0'>"
        "<default name='x' value='0'/>"   /* tenths: the target has 2 */
        "<sensor type='perspective'><float name='fov' value='40'/>"
        " <transform name='to_world'><lookat origin='0,0,-4' target='0,0,0' up='0,1,0'/></transform>"
        " <film type='hdrfilm'><integer name='width' value='32'/><integer name='height' value='24'/>"
        "  <rfilter type='box'/></film></sensor>"
        "<emitter type='constant'><rgb name='radiance' value='0.2'/></emitter>"
        "<shape type='rectangle' id='quad'>"
        " <transform name='to_world'><scale value='0.6,0.45,1'/><rotate y='1' angle='180'/><translate x='0.$x'/></transform>"
        " <emitter type='area'><rgb name='radiance' value='1.5,1.0,0.6'/></emitter></shape>"
        "</scene>";
    write_text("quad.xml", quad);
    /* The target: the same file with the quad's default shift changed. */
    char target[4096];
    snprintf(target, sizeof target, "%s", quad);
    memcpy(strstr(target, "value='0'"), "value='2'", 9);
    write_text("target.xml", target);
    double sum[3];
    const char *runs[3] = {"--spp 64", "--spp 64 --no-boundary", "--spp 512 --method fd --fd-indices 0,3,6,9"};
    for (int k = 0; k < 3; k++) {
        int rc = run_grad("quad.xml --target-scene target.xml --target-spp 256 --param quad.vertex_positions "
                          "--seed 5 %s -o out_%d", runs[k], k);
        char *err = read_text(test_path("grad.err"));
        CHECK_MSG(rc == 0, "pbdr grad %s exited %d: %s", runs[k], rc, err ? err : "");
        free(err);
        char name[32];
        snprintf(name, sizeof name, "out_%d/grad.json", k);
        char *json = read_text(test_path(name));
        CHECK_MSG(json != NULL, "no %s", name);
        if (!json)
            return;
        sum[k] = json_number_at(json_param(json, "quad.vertex_positions"), "sum", 0);
        free(json);
    }
    printf("    d loss / d x: prb %.6g, no boundary %.6g, fd %.6g\n", sum[0], sum[1], sum[2]);
    CHECK_MSG(fabs(sum[2]) > 1e-4, "the finite difference %g does not resolve the shift", sum[2]);
    CHECK_MSG(fabs(sum[0] - sum[2]) <= 0.15 * fabs(sum[2]), "prb %g vs fd %g", sum[0], sum[2]);
    CHECK_MSG(fabs(sum[1]) <= 1e-3 * fabs(sum[2]), "without the boundary term %g (fd %g)", sum[1], sum[2]);
}

/* `pbdr info --params` says which parameters have a derivative, and `pbdr
 * grad` refuses one that has none with a one-line error naming it (a
 * principled BSDF's index of refraction: no derivative yet). */
TEST(grad_cli_parameter_without_derivative)
{
    pbdr_context *ctx = test_context(0);
    char xml[4096];
    snprintf(xml, sizeof xml, "%s", surface_xml("<rgb name='reflectance' value='0.5'/>"));
    char *at = strstr(xml, "<bsdf type='diffuse' id='X'>");
    CHECK(at != NULL);
    const char *mirror = "<bsdf type='principled' id='M'><float name='eta' value='1.4'/></bsdf>"
                         "<shape type='rectangle'><transform name='to_world'><translate z='-1'/></transform>"
                         "<ref id='M'/></shape>";
    char patched[8192];
    snprintf(patched, sizeof patched, "%.*s%s%s", (int)(at - xml), xml, mirror, at);
    write_text("scene.xml", patched);
    write_render(ctx, patched, 4, "target.exr");
    char cmd[8192];
    snprintf(cmd, sizeof cmd, "cd '%s' && '%s/cli/pbdr' info scene.xml --params > info.txt 2>&1", test_tmpdir(),
             PBDR_BUILD_DIR);
    CHECK(system(cmd) == 0);
    char *info = read_text(test_path("info.txt"));
    CHECK(info != NULL);
    if (info) {
        const char *eta = strstr(info, "M.eta.value"), *spec = strstr(info, "M.base_color.value");
        const char *refl = strstr(info, "X.reflectance.value");
        CHECK_MSG(eta && spec && refl, "info --params: %s", info);
        if (eta && spec && refl) {
            CHECK_MSG(strncmp(strchr(eta, ' ') + strspn(strchr(eta, ' '), " "), "float    fixed", 14) == 0,
                      "M.eta.value is not marked fixed: %.120s", eta);
            CHECK(strstr(eta, "index of refraction") && strchr(eta, '\n') > strstr(eta, "index of refraction"));
            CHECK_MSG(strncmp(strchr(spec, ' ') + strspn(strchr(spec, ' '), " "), "rgb      diff", 13) == 0,
                      "M.base_color.value is not marked differentiable: %.120s", spec);
            CHECK_MSG(strncmp(strchr(refl, ' ') + strspn(strchr(refl, ' '), " "), "rgb      diff", 13) == 0,
                      "X.reflectance.value is not marked differentiable: %.120s", refl);
        }
        free(info);
    }
    int rc = run_grad("scene.xml --target target.exr --param M.eta.value -o out");
    CHECK_MSG(rc == 1, "exit status %d", rc);
    char *err = read_text(test_path("grad.err"));
    CHECK_MSG(err && strstr(err, "pbdr: error: ") == err && strstr(err, "'M.eta.value' has no derivative") &&
                  strchr(err, '\n') == err + strlen(err) - 1,
              "stderr: %s", err ? err : "(none)");
    CHECK(!file_exists(test_path("out/grad.json")));
    free(err);
    pbdr_context_release(ctx);
}

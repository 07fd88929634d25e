/* The texture demo in small (demos/texture): `pbdr optimize` recovers a
 * 64x64 albedo texture on a rectangle from 3 views, with --truth reading
 * the ground truth as an EXR, and the demo's metrics (texmetrics.h) count
 * the texels the views can see. Only the first 48 texel columns are mapped
 * onto the rectangle (to_uv scales u by 47.5/64, so u = 1 lands on the
 * centre of column 47 and bilinear lookups never reach column 48): the
 * visibility count is known exactly, the other 16 columns must keep their
 * initial value bit for bit, and the error over the visible texels must
 * fall while the error over all of them cannot fall as far. */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/wait.h>
#include <unistd.h>

#include "core/fileio.h"
#include "core/image.h"
#include "demos/texture/texmetrics.h"
#include "pbdr.h"
#include "test.h"

#define TEX 64
#define INIT 0.5f

/* Stops the test when cond is false. */
#define STOP_UNLESS(cond)  \
    do {                   \
        if (!(cond)) {     \
            CHECK(cond);   \
            exit(1);       \
        }                  \
    } while (0)

/* The truth: 8-texel checkers over a smooth colour ramp, in [0.1, 0.9]. */
static void truth_texel(int x, int y, float rgb[3])
{
    double s = (x + 0.5) / TEX, t = (y + 0.5) / TEX;
    double check = ((x / 8 + y / 8) & 1) ? 0.3 : 1.0;
    double base[3] = {0.4 + 0.5 * s, 0.9 - 0.5 * t, 0.5 + 0.4 * sin(6.0 * s * t)};
    for (int c = 0; c < 3; c++) {
        double v = base[c] * check;
        rgb[c] = (float)(v < 0.1 ? 0.1 : (v > 0.9 ? 0.9 : v));
    }
}

static void write_texture(pbdr_context *ctx, const char *path, int w, int h, int constant)
{
    image img;
    REQUIRE_OK(ctx, image_alloc(ctx, &img, w, h, 3));
    for (int y = 0; y < h; y++)
        for (int x = 0; x < w; x++) {
            float *t = img.data + 3 * ((size_t)y * w + x);
            if (constant)
                t[0] = t[1] = t[2] = INIT;
            else
                truth_texel(x, y, t);
        }
    REQUIRE_OK(ctx, image_write(ctx, path, &img));
    image_free(&img);
}

/* A rectangle under a sky and a sun, seen by 3 views of 64x64 (one head-on,
 * two 30 degrees off axis), its albedo the bitmap `tex`. */
static const char *rect_xml(const char *tex)
{
    static char xml[8192];
    static const char *const eyes[3] = {"0,0,3.2", "-1.6,0.2,2.77", "0.3,1.6,2.77"};
    int n = snprintf(xml, sizeof xml,
                     "<scene version='3.0.0'><integrator type='path'><integer name='max_depth' value='2'/>"
                     "</integrator>");
    for (int v = 0; v < 3; v++)
        n += snprintf(xml + n, sizeof xml - (size_t)n,
                      "<sensor type='perspective'><float name='fov' value='42'/>"
                      "<transform name='to_world'><lookat origin='%s' target='0,0,0' up='0,1,0'/></transform>"
                      "<sampler type='independent'><integer name='sample_count' value='4'/></sampler>"
                      "<film type='hdrfilm'><integer name='width' value='64'/><integer name='height' value='64'/>"
                      "<rfilter type='box'/></film></sensor>",
                      eyes[v]);
    snprintf(xml + n, sizeof xml - (size_t)n,
             "<emitter type='constant'><rgb name='radiance' value='0.6,0.6,0.6'/></emitter>"
             "<emitter type='directional'><vector name='direction' value='0.3,-0.4,-1'/>"
             "<rgb name='irradiance' value='2,2,2'/></emitter>"
             "<shape type='rectangle' id='rect'><bsdf type='diffuse'><texture type='bitmap' name='reflectance'>"
             "<string name='filename' value='%s'/><string name='wrap_mode' value='clamp'/>"
             "<transform name='to_uv'><scale x='0.7421875' y='1'/></transform></texture></bsdf></shape></scene>",
             tex);
    return xml;
}

static void write_text(const char *path, const char *text)
{
    test_write_bytes(path, text, strlen(text));
}

/* Runs argv (argv[0] a path) with stdout and stderr into log; the exit code. */
static int run_logged(char *const argv[], const char *log)
{
    pid_t pid = fork();
    if (pid == 0) {
        if (!freopen(log, "w", stdout))
            _exit(126);
        dup2(STDOUT_FILENO, STDERR_FILENO);
        execv(argv[0], argv);
        _exit(127);
    }
    int status = 0;
    waitpid(pid, &status, 0);
    return WIFEXITED(status) ? WEXITSTATUS(status) : -1;
}

static char *read_text(const char *path)
{
    char *text = NULL;
    size_t size;
    return file_read_all(NULL, path, 1 << 24, &text, &size) == PBDR_OK ? text : NULL;
}

TEST(texture_demo_recovers_visible_texels)
{
    pbdr_context *ctx = test_context(0);
    write_texture(ctx, test_path("truth.exr"), TEX, TEX, 0);
    write_texture(ctx, test_path("init.exr"), TEX, TEX, 1);
    write_texture(ctx, test_path("small.exr"), TEX / 2, TEX, 0);
    write_text(test_path("scene.xml"), rect_xml("init.exr"));
    write_text(test_path("reference.xml"), rect_xml("truth.exr"));

    char pbdr[4096], scene[4096], reference[4096], out[4096], log[4096], truth_arg[4096], bad_arg[4096];
    snprintf(pbdr, sizeof pbdr, "%s/cli/pbdr", PBDR_BUILD_DIR);
    snprintf(scene, sizeof scene, "%s", test_path("scene.xml"));
    snprintf(reference, sizeof reference, "%s", test_path("reference.xml"));
    snprintf(out, sizeof out, "%s", test_path("fit"));
    snprintf(log, sizeof log, "%s", test_path("optimize.log"));
    snprintf(truth_arg, sizeof truth_arg, "rect.bsdf.reflectance.data=%s", test_path("truth.exr"));
    snprintf(bad_arg, sizeof bad_arg, "rect.bsdf.reflectance.data=%s", test_path("small.exr"));

    /* A truth of the wrong size is refused, naming the file, before any work. */
    char *bad[] = {pbdr, "optimize", scene, "--target-scene", reference, "--param", "rect.bsdf.reflectance.data",
                   "--truth", bad_arg, "-o", out, NULL};
    CHECK(run_logged(bad, log) != 0);
    char *text = read_text(log);
    CHECK_MSG(text && strstr(text, "small.exr") && strstr(text, "32x64"), "unexpected message: %s",
              text ? text : "(none)");
    free(text);

    char *argv[] = {pbdr, "optimize", scene, "--target-scene", reference, "--target-spp", "32", "--param",
                    "rect.bsdf.reflectance.data", "--iters", "80", "--spp", "4", "--lr", "0.01", "--seed", "5",
                    "--truth", truth_arg, "--checkpoint-every", "0", "-o", out, NULL};
    int rc = run_logged(argv, log);
    text = read_text(log);
    CHECK_MSG(rc == 0, "pbdr optimize failed:\n%s", text ? text : "");
    const char *line = text ? strstr(text, "rmse rect.bsdf.reflectance.data: initial ") : NULL;
    double reported0 = NAN, reported1 = NAN;
    CHECK_MSG(line && sscanf(line, "rmse rect.bsdf.reflectance.data: initial %lf, final %lf", &reported0,
                             &reported1) == 2,
              "no rmse line in the output of pbdr optimize:\n%s", text ? text : "");
    free(text);

    image truth, init, final;
    REQUIRE_OK(ctx, image_read(ctx, test_path("truth.exr"), &truth));
    REQUIRE_OK(ctx, image_read(ctx, test_path("init.exr"), &init));
    char final_path[4096];
    snprintf(final_path, sizeof final_path, "%s/rect.bsdf.reflectance.data.exr", out);
    REQUIRE_OK(ctx, image_read(ctx, final_path, &final));
    STOP_UNLESS(final.width == TEX && final.height == TEX && final.channels == 3);

    /* --truth's numbers are the RMSE over all texels, before and after. */
    double sum = 0;
    for (size_t i = 0; i < 3 * (size_t)TEX * TEX; i++)
        sum += ((double)truth.data[i] - INIT) * ((double)truth.data[i] - INIT);
    CHECK_NEAR(reported0, sqrt(sum / (3.0 * TEX * TEX)), 1e-5);
    CHECK_NEAR(reported1, texmetrics_rmse(&final, &truth, NULL, 1, NULL), 1e-5);

    /* Visible: exactly the texel columns 0 .. 47, every row. */
    pbdr_scene *sc = NULL;
    REQUIRE_OK(ctx, pbdr_scene_load_string(ctx, rect_xml("init.exr"), test_tmpdir(), NULL, &sc));
    const texture *tex = texmetrics_find_texture(ctx, sc, "rect.bsdf.reflectance.data");
    STOP_UNLESS(tex != NULL);
    float *weight = calloc((size_t)TEX * TEX, sizeof *weight);
    REQUIRE_OK(ctx, texmetrics_visibility(ctx, sc, tex, 2, weight));
    size_t seen = 0, changed_unseen = 0;
    int max_column = -1;
    for (int y = 0; y < TEX; y++)
        for (int x = 0; x < TEX; x++) {
            size_t i = (size_t)y * TEX + x;
            if (weight[i] > 0.f) {
                seen++;
                max_column = x > max_column ? x : max_column;
            } else {
                for (int c = 0; c < 3; c++)
                    changed_unseen += final.data[3 * i + c] != INIT;
            }
        }
    printf("    %zu of %d texels seen (last column %d)\n", seen, TEX * TEX, max_column);
    CHECK_MSG(seen == 48 * TEX && max_column == 47, "%zu texels seen, up to column %d", seen, max_column);
    CHECK_MSG(changed_unseen == 0, "%zu values of texels no lookup reads changed", changed_unseen);

    size_t tiles = 0;
    double vis0 = texmetrics_rmse(&init, &truth, weight, 1, &tiles);
    double vis1 = texmetrics_rmse(&final, &truth, weight, 1, NULL);
    double coarse0 = texmetrics_rmse(&init, &truth, weight, 8, NULL);
    double coarse1 = texmetrics_rmse(&final, &truth, weight, 8, NULL);
    printf("    texture rmse: all texels %.4f -> %.4f, visible %.4f -> %.4f (%.2fx), 8x8 blocks %.4f -> %.4f\n",
           reported0, reported1, vis0, vis1, vis0 / vis1, coarse0, coarse1);
    CHECK(tiles == seen);
    CHECK_MSG(vis1 * 3.0 <= vis0, "the visible texels' rmse went from %.4f to %.4f only", vis0, vis1);
    /* The unseen quarter keeps its error, so the error over all texels stays higher. */
    CHECK(reported1 > 1.5 * vis1);

    free(weight);
    pbdr_scene_release(sc);
    image_free(&truth);
    image_free(&init);
    image_free(&final);
    pbdr_context_release(ctx);
}

/* The error by scale on differences known in closed form: a constant offset
 * d is d at every block size; a one-texel checkerboard of +-d vanishes in
 * 2x2 blocks; a masked texel removes exactly the blocks containing it. */
TEST(texture_metrics_rmse_by_block)
{
    pbdr_context *ctx = test_context(1);
    image a, b;
    REQUIRE_OK(ctx, image_alloc(ctx, &a, 16, 8, 3));
    REQUIRE_OK(ctx, image_alloc(ctx, &b, 16, 8, 3));
    for (size_t i = 0; i < 16 * 8; i++)
        for (int c = 0; c < 3; c++) {
            a.data[3 * i + c] = 0.5f;
            b.data[3 * i + c] = 0.5f + 0.125f;
        }
    for (int block = 1; block <= 8; block *= 2)
        CHECK_NEAR(texmetrics_rmse(&b, &a, NULL, block, NULL), 0.125, 1e-7);
    for (int y = 0; y < 8; y++)
        for (int x = 0; x < 16; x++)
            for (int c = 0; c < 3; c++)
                b.data[3 * ((size_t)y * 16 + x) + c] = ((x + y) & 1) ? 0.5f - 0.125f : 0.5f + 0.125f;
    CHECK_NEAR(texmetrics_rmse(&b, &a, NULL, 1, NULL), 0.125, 1e-7);
    CHECK_NEAR(texmetrics_rmse(&b, &a, NULL, 2, NULL), 0.0, 1e-9);
    float weight[16 * 8];
    for (int i = 0; i < 16 * 8; i++)
        weight[i] = 1.f;
    weight[3 * 16 + 5] = 0.f; /* texel (5, 3): in 4x4 block (1, 0) */
    size_t tiles = 0;
    CHECK_NEAR(texmetrics_rmse(&b, &a, weight, 1, &tiles), 0.125, 1e-7);
    CHECK(tiles == 16 * 8 - 1);
    texmetrics_rmse(&b, &a, weight, 4, &tiles);
    CHECK(tiles == 8 - 1);
    for (int i = 0; i < 16 * 8; i++)
        weight[i] = 0.f;
    CHECK(isnan(texmetrics_rmse(&b, &a, weight, 1, &tiles)) && tiles == 0);
    image_free(&a);
    image_free(&b);
    pbdr_context_release(ctx);
}

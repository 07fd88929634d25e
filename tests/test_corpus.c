/* The real-scene corpus: every render-test scene of Mitsuba 3's data
 * repository (../shared/scenes/mitsuba-data-tests/tests/scenes/<group>/NAME.xml,
 * unchanged) must load, render, and agree with Mitsuba's reference image
 * beside it (refs/<name>_ref_rgb.exr) within the noise of both renders.
 *
 * The comparison follows Mitsuba's own render test (src/render/tests/
 * test_renders.py): images are compared in XYZ (the reference and, as that
 * test does, the variance file converted from RGB to XYZ), a per-pixel,
 * per-channel z test of our mean against the reference, Sidak-corrected at
 * 1% over the pixels, passing when at least 99.75% of the pixel channels
 * are accepted. The variance of our pixel means comes
 * from our own render (8 independent batches), floored by the per-sample
 * variance Mitsuba stored beside the reference (refs/<name>_ref_rgb_var.exr)
 * divided by our sample count, so a lucky low-variance batch estimate cannot
 * make the test stricter than Mitsuba's. Channel means are also compared
 * within 4 standard errors plus 1%.
 *
 * Sample budget: about PBDR_CORPUS_SAMPLES samples per scene (default 2e5;
 * Mitsuba's test renders 2e6), spread over the film's pixels. Scenes listed
 * in known_failures are reported and skipped, each with the reason; every
 * other scene must pass, and the share that passes must reach the goal of
 * issue 14 (85% of the scenes with a reference). */
#include <dirent.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <time.h>

#include "core/image.h"
#include "pbdr.h"
#include "test.h"
#include "transport/render.h"
#include "transport/scene.h"

/* Scenes that do not pass yet, and why (a scene listed here that passes is
 * reported too, so that the list only shrinks). */
static const struct { const char *scene, *why; } known_failures[] = {
    {NULL, NULL},
};

static const char *known_failure(const char *rel)
{
    for (size_t i = 0; known_failures[i].scene; i++)
        if (strcmp(known_failures[i].scene, rel) == 0)
            return known_failures[i].why;
    return NULL;
}

typedef struct corpus_result {
    int has_ref, loaded, rendered, compared, passed;
    double accepted;        /* fraction of pixel channels the z test accepted */
    double mean[3], ref_mean[3], mean_sem[3];
    double seconds;
    char message[512];
} corpus_result;

/* The reference of scenes/<group>/<name>_<integrator>.xml:
 * scenes/<group>/refs/<name>_ref_rgb.exr (and _var). */
static int reference_paths(const char *xml_path, char *ref, char *var, size_t size)
{
    const char *slash = strrchr(xml_path, '/');
    const char *under = strrchr(xml_path, '_');
    if (!slash || !under || under < slash)
        return 0;
    snprintf(ref, size, "%.*s/refs/%.*s_ref_rgb.exr", (int)(slash - xml_path), xml_path, (int)(under - slash - 1),
             slash + 1);
    snprintf(var, size, "%.*s/refs/%.*s_ref_rgb_var.exr", (int)(slash - xml_path), xml_path,
             (int)(under - slash - 1), slash + 1);
    struct stat st;
    return stat(ref, &st) == 0;
}

static double samples_budget(void)
{
    const char *s = getenv("PBDR_CORPUS_SAMPLES");
    double v = s ? atof(s) : 2e5;
    return v > 0 ? v : 2e5;
}

/* Linear sRGB to CIE XYZ (D65), as Mitsuba's Bitmap conversion. */
static void rgb_to_xyz(const double rgb[3], double xyz[3])
{
    xyz[0] = 0.412453 * rgb[0] + 0.357580 * rgb[1] + 0.180423 * rgb[2];
    xyz[1] = 0.212671 * rgb[0] + 0.715160 * rgb[1] + 0.072169 * rgb[2];
    xyz[2] = 0.019334 * rgb[0] + 0.119193 * rgb[1] + 0.950227 * rgb[2];
}

/* Pixel i of an image as RGB (a gray image broadcast), converted to XYZ. */
static void pixel_xyz(const image *img, size_t i, double xyz[3])
{
    double rgb[3];
    for (int c = 0; c < 3; c++)
        rgb[c] = img->data[i * img->channels + (img->channels >= 3 ? c : 0)];
    rgb_to_xyz(rgb, xyz);
}

/* Renders batch b of `batches` (spp each) with its own seed. */
static pbdr_status render_batch(pbdr_context *ctx, pbdr_scene *sc, int spp, int b, image *out)
{
    pbdr_render_options ro;
    pbdr_render_options_init(&ro);
    ro.spp = spp;
    ro.seed = 1000 + (uint64_t)b;
    ro.seed_set = 1;
    return render_image(ctx, sc, &ro, out, NULL);
}

static void corpus_run_one(const char *xml_path, corpus_result *res)
{
    memset(res, 0, sizeof *res);
    char ref_path[4096], var_path[4096];
    res->has_ref = reference_paths(xml_path, ref_path, var_path, sizeof ref_path);
    pbdr_context *ctx = test_context(0);
    pbdr_scene *sc = NULL;
    if (pbdr_scene_load_file(ctx, xml_path, NULL, &sc) != PBDR_OK) {
        snprintf(res->message, sizeof res->message, "load: %s", pbdr_last_error(ctx));
        pbdr_context_release(ctx);
        return;
    }
    res->loaded = 1;
    image ref = {0}, var = {0};
    int have_ref = res->has_ref;
    if (have_ref && (image_read(ctx, ref_path, &ref) != PBDR_OK || image_read(ctx, var_path, &var) != PBDR_OK)) {
        snprintf(res->message, sizeof res->message, "reference: %s", pbdr_last_error(ctx));
        have_ref = 0;
    }
    const sensor *s = &sc->sensors[0];
    size_t pixels = (size_t)s->crop_w * s->crop_h;
    enum { BATCHES = 8 };
    int spp = (int)ceil(samples_budget() / (double)pixels / BATCHES);
    if (spp < 1)
        spp = 1;
    double *sum = calloc(pixels * 3, sizeof *sum), *sum2 = calloc(pixels * 3, sizeof *sum2);
    struct timespec t0, t1;
    clock_gettime(CLOCK_MONOTONIC, &t0);
    int ok = 1;
    for (int b = 0; b < BATCHES && ok; b++) {
        image img;
        if (render_batch(ctx, sc, spp, b, &img) != PBDR_OK) {
            snprintf(res->message, sizeof res->message, "render: %s", pbdr_last_error(ctx));
            ok = 0;
            break;
        }
        for (size_t i = 0; i < pixels; i++) {
            double xyz[3];
            pixel_xyz(&img, i, xyz);
            for (int c = 0; c < 3; c++) {
                sum[3 * i + c] += xyz[c];
                sum2[3 * i + c] += xyz[c] * xyz[c];
            }
        }
        image_free(&img);
    }
    clock_gettime(CLOCK_MONOTONIC, &t1);
    res->seconds = (double)(t1.tv_sec - t0.tv_sec) + 1e-9 * (double)(t1.tv_nsec - t0.tv_nsec);
    res->rendered = ok;
    if (ok && have_ref && (ref.width != s->crop_w || ref.height != s->crop_h)) {
        snprintf(res->message, sizeof res->message, "reference is %dx%d, the film %dx%d", ref.width, ref.height,
                 s->crop_w, s->crop_h);
        have_ref = 0;
    }
    if (ok && have_ref) {
        res->compared = 1;
        size_t n = pixels * 3, accepted = 0;
        /* Sidak over the pixels, as Mitsuba's test. */
        double alpha = 1.0 - pow(0.99, 1.0 / (double)pixels);
        double total_spp = (double)spp * BATCHES;
        double ch_sum[3] = {0}, ch_ref[3] = {0};
        for (size_t i = 0; i < pixels; i++) {
            double rv_xyz[3], r_xyz[3];
            pixel_xyz(&var, i, rv_xyz);
            pixel_xyz(&ref, i, r_xyz);
            for (int c = 0; c < 3; c++) {
                double m = sum[3 * i + c] / BATCHES;
                double bvar = fmax(sum2[3 * i + c] / BATCHES - m * m, 0.0) * BATCHES / (BATCHES - 1) / BATCHES;
                double rv = rv_xyz[c], r = r_xyz[c];
                double sigma2 = fmax(bvar, fmax(rv, 1e-4) / total_spp);
                double z = fabs(m - r) / sqrt(sigma2);
                if (erfc(z / sqrt(2.0)) > alpha)
                    accepted++;
                ch_sum[c] += m;
                ch_ref[c] += r;
            }
        }
        res->accepted = (double)accepted / (double)n;
        /* Channel means (X, Y, Z) and their standard error from the batch spread. */
        for (int c = 0; c < 3; c++) {
            res->mean[c] = ch_sum[c] / pixels;
            res->ref_mean[c] = ch_ref[c] / pixels;
            double se2 = 0;
            for (size_t i = 0; i < pixels; i++) {
                double m = sum[3 * i + c] / BATCHES;
                se2 += fmax(sum2[3 * i + c] / BATCHES - m * m, 0.0) / (BATCHES - 1);
            }
            /* pixel errors are independent: var of the mean of pixel means */
            res->mean_sem[c] = sqrt(se2) / pixels;
        }
        int means_ok = 1;
        for (int c = 0; c < 3; c++)
            if (fabs(res->mean[c] - res->ref_mean[c]) > 4.0 * res->mean_sem[c] + 0.01 * fabs(res->ref_mean[c]) + 1e-6)
                means_ok = 0;
        res->passed = res->accepted >= 0.9975 && means_ok;
        if (!res->passed)
            snprintf(res->message, sizeof res->message,
                     "z test accepts %.2f%% of pixel channels (needs 99.75%%); XYZ means %.4g %.4g %.4g, "
                     "reference %.4g %.4g %.4g",
                     100.0 * res->accepted, res->mean[0], res->mean[1], res->mean[2], res->ref_mean[0],
                     res->ref_mean[1], res->ref_mean[2]);
    }
    free(sum);
    free(sum2);
    image_free(&ref);
    image_free(&var);
    pbdr_scene_release(sc);
    pbdr_context_release(ctx);
}

static int compare_names(const void *a, const void *b)
{
    return strcmp(*(char *const *)a, *(char *const *)b);
}

/* Every scenes/<group>/<name>.xml, sorted; caller frees. */
static char **list_scenes(const char *root, size_t *count)
{
    char **out = NULL;
    size_t n = 0, cap = 0;
    DIR *d = opendir(root);
    struct dirent *g;
    while (d && (g = readdir(d))) {
        if (g->d_name[0] == '.')
            continue;
        char group[4096];
        snprintf(group, sizeof group, "%s/%s", root, g->d_name);
        DIR *gd = opendir(group);
        struct dirent *f;
        while (gd && (f = readdir(gd))) {
            size_t len = strlen(f->d_name);
            if (len < 5 || strcmp(f->d_name + len - 4, ".xml") != 0)
                continue;
            if (n == cap)
                out = realloc(out, (cap = cap ? 2 * cap : 64) * sizeof *out);
            char rel[4096];
            snprintf(rel, sizeof rel, "%s/%s", g->d_name, f->d_name);
            out[n++] = strdup(rel);
        }
        if (gd)
            closedir(gd);
    }
    if (d)
        closedir(d);
    qsort(out, n, sizeof *out, compare_names);
    *count = n;
    return out;
}

TEST(corpus_mitsuba_data_tests_match_references)
{
    const char *shared = test_shared_scenes();
    if (!shared)
        test_skip("../shared/scenes is absent");
    if (test_sanitized())
        test_skip("renders the whole corpus: release build only");
    char root[4096];
    snprintf(root, sizeof root, "%s/mitsuba-data-tests/tests/scenes", shared);
    size_t count;
    char **scenes = list_scenes(root, &count);
    CHECK_MSG(count >= 41, "%zu scenes found in %s", count, root);
    int loaded = 0, with_ref = 0, passed = 0, known = 0;
    double seconds = 0;
    for (size_t i = 0; i < count; i++) {
        char path[8192];
        snprintf(path, sizeof path, "%s/%s", root, scenes[i]);
        corpus_result r;
        corpus_run_one(path, &r);
        loaded += r.loaded;
        with_ref += r.has_ref;
        passed += r.passed;
        seconds += r.seconds;
        const char *why = known_failure(scenes[i]);
        int good = r.loaded && r.rendered && (!r.compared || r.passed);
        printf("    %-62s %s %5.2fs  %s%s%s\n", scenes[i],
               good ? (r.compared ? "pass" : "load") : (why ? "KNOWN" : "FAIL"), r.seconds, r.message,
               why && !good ? " -- known: " : "", why && !good ? why : "");
        if (good && why)
            printf("    (%s passes now: remove it from known_failures)\n", scenes[i]);
        if (!good && why)
            known++;
        CHECK_MSG(good || why, "%s: %s", scenes[i], r.message);
        free(scenes[i]);
    }
    free(scenes);
    printf("    %d of %zu scenes load; %d of %d with a reference match it; %d known failures; %.1fs rendering\n",
           loaded, count, passed, with_ref, known, seconds);
    CHECK_MSG(passed >= 0.85 * (double)with_ref, "%d of %d scenes with a reference match it (goal 85%%)", passed,
              with_ref);
}

/* The texture demo's numbers: how far the initial and the recovered
 * textures are from the truth, over all texels and over the texels the
 * fitting views see (texmetrics.h), at the texel scale and averaged over
 * coarser blocks, and per quadrant of the texture.
 * Usage: demo-texture-compare SCENE.xml PARAM TRUTH.exr INIT.exr FINAL.exr
 *                             [-D name=value]...
 * SCENE.xml gives the sensors (the fitting views) and the surface whose
 * diffuse bitmap PARAM is (e.g. sheet.bsdf.reflectance.data).
 *
 * With --strip, it compares images instead (held-out renders, textures):
 *        demo-texture-compare --strip OUT.png A.exr B.exr [C.exr]...
 * prints the RMSE of B, C, ... against A (linear RGB, on one line) and
 * writes them side by side, in that order, to OUT.png. */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "core/image.h"
#include "pbdr.h"
#include "texmetrics.h"

#define MAX_DEFINES 64
#define BLOCKS 6 /* 1, 2, 4, ... 32 texels */

static int usage(void)
{
    fprintf(stderr, "usage: demo-texture-compare SCENE.xml PARAM TRUTH.exr INIT.exr FINAL.exr [-D name=value]...\n"
                    "       demo-texture-compare --strip OUT.png A.exr B.exr [C.exr]...\n");
    return 2;
}

#define MAX_STRIP 8

static int strip(int count, char **paths, const char *out_path)
{
    pbdr_context *ctx;
    if (pbdr_context_create(NULL, &ctx) != PBDR_OK)
        return 1;
    image img[MAX_STRIP] = {{0}}, out = {0};
    pbdr_status st = PBDR_OK;
    for (int k = 0; k < count && st == PBDR_OK; k++) {
        st = image_read(ctx, paths[k], &img[k]);
        if (st == PBDR_OK && (img[k].width != img[0].width || img[k].height != img[0].height || img[k].channels < 3))
            st = pbdr_fail(ctx, PBDR_ERROR_INVALID_ARGUMENT, "%s is %dx%d with %d channels, not %dx%d RGB like %s",
                           paths[k], img[k].width, img[k].height, img[k].channels, img[0].width, img[0].height,
                           paths[0]);
    }
    int w = img[0].width, h = img[0].height;
    if (st == PBDR_OK)
        st = image_alloc(ctx, &out, count * w, h, 3);
    for (int k = 0; k < count && st == PBDR_OK; k++) {
        for (int y = 0; y < h; y++)
            for (int x = 0; x < w; x++)
                for (int c = 0; c < 3; c++)
                    out.data[3 * ((size_t)y * out.width + (size_t)k * w + x) + c] =
                        img[k].data[((size_t)y * w + x) * img[k].channels + c];
        if (k > 0)
            printf("%s%.6g", k > 1 ? " " : "", texmetrics_rmse(&img[k], &img[0], NULL, 1, NULL));
    }
    if (st == PBDR_OK) {
        printf("\n");
        st = image_write(ctx, out_path, &out);
    }
    if (st != PBDR_OK)
        fprintf(stderr, "demo-texture-compare: %s\n", pbdr_last_error(ctx));
    for (int k = 0; k < count; k++)
        image_free(&img[k]);
    image_free(&out);
    pbdr_context_release(ctx);
    return st == PBDR_OK ? 0 : 1;
}

/* The quadrant (0 = top left, 1 = top right, 2 = bottom left, 3 = bottom
 * right) of a texture as an image of its own (copied). */
static pbdr_status quadrant(pbdr_context *ctx, const image *src, int q, image *out)
{
    int w = src->width / 2, h = src->height / 2, x0 = (q & 1) * w, y0 = (q >> 1) * h;
    pbdr_status st = image_alloc(ctx, out, w, h, 3);
    for (int y = 0; y < h && st == PBDR_OK; y++)
        for (int x = 0; x < w; x++)
            for (int c = 0; c < 3; c++)
                out->data[3 * ((size_t)y * w + x) + c] =
                    src->data[((size_t)(y0 + y) * src->width + x0 + x) * src->channels + c];
    return st;
}

static float *quadrant_weights(const float *weight, int width, int height, int q)
{
    int w = width / 2, h = height / 2, x0 = (q & 1) * w, y0 = (q >> 1) * h;
    float *out = malloc(sizeof(float) * (size_t)w * h);
    for (int y = 0; out && y < h; y++)
        memcpy(out + (size_t)y * w, weight + (size_t)(y0 + y) * width + x0, sizeof(float) * (size_t)w);
    return out;
}

static int report(pbdr_context *ctx, const char *scene_path, image tex[3], const float *weight, size_t texels)
{
    size_t seen = 0;
    for (size_t i = 0; i < texels; i++)
        seen += weight[i] > 0.f;
    printf("texels seen by the views of %s: %zu of %zu (%.2f%%)\n", scene_path, seen, texels,
           100.0 * (double)seen / (double)texels);
    double all[2], vis[2];
    for (int k = 0; k < 2; k++) {
        all[k] = texmetrics_rmse(&tex[k + 1], &tex[0], NULL, 1, NULL);
        vis[k] = texmetrics_rmse(&tex[k + 1], &tex[0], weight, 1, NULL);
    }
    printf("texture RMSE, all texels:     initial %.4f -> final %.4f (%.2fx lower)\n", all[0], all[1],
           all[0] / all[1]);
    printf("texture RMSE, visible texels: initial %.4f -> final %.4f (%.2fx lower)\n", vis[0], vis[1],
           vis[0] / vis[1]);
    printf("by scale (visible texels; the error averaged over blocks of B x B texels):\n  B       ");
    for (int b = 0; b < BLOCKS; b++)
        printf("%8d", 1 << b);
    for (int k = 0; k < 2; k++) {
        printf("\n  %-8s", k ? "final" : "initial");
        for (int b = 0; b < BLOCKS; b++)
            printf("%8.4f", texmetrics_rmse(&tex[k + 1], &tex[0], weight, 1 << b, NULL));
    }
    static const char *const names[4] = {"top left", "top right", "bottom left", "bottom right"};
    printf("\nby quadrant (visible texels): initial -> final\n");
    for (int q = 0; q < 4; q++) {
        image part[3] = {{0}};
        float *qw = quadrant_weights(weight, tex[0].width, tex[0].height, q);
        pbdr_status st = qw ? PBDR_OK : pbdr_fail(ctx, PBDR_ERROR_OUT_OF_MEMORY, "out of memory");
        for (int k = 0; k < 3 && st == PBDR_OK; k++)
            st = quadrant(ctx, &tex[k], q, &part[k]);
        if (st == PBDR_OK)
            printf("  %-13s %.4f -> %.4f\n", names[q], texmetrics_rmse(&part[1], &part[0], qw, 1, NULL),
                   texmetrics_rmse(&part[2], &part[0], qw, 1, NULL));
        for (int k = 0; k < 3; k++)
            image_free(&part[k]);
        free(qw);
        if (st != PBDR_OK)
            return 1;
    }
    return 0;
}

int main(int argc, char **argv)
{
    if (argc > 1 && strcmp(argv[1], "--strip") == 0)
        return argc >= 5 && argc - 3 <= MAX_STRIP ? strip(argc - 3, argv + 3, argv[2]) : usage();
    const char *pos[5];
    int npos = 0;
    pbdr_define defines[MAX_DEFINES];
    size_t ndef = 0;
    for (int i = 1; i < argc; i++) {
        if (strncmp(argv[i], "-D", 2) == 0) {
            const char *def = argv[i][2] ? argv[i] + 2 : (i + 1 < argc ? argv[++i] : NULL);
            const char *eq = def ? strchr(def, '=') : NULL;
            if (!eq || eq == def || ndef == MAX_DEFINES)
                return usage();
            defines[ndef].name = strndup(def, (size_t)(eq - def));
            defines[ndef++].value = eq + 1;
        } else if (npos < 5) {
            pos[npos++] = argv[i];
        } else {
            return usage();
        }
    }
    if (npos != 5)
        return usage();
    pbdr_context *ctx;
    if (pbdr_context_create(NULL, &ctx) != PBDR_OK)
        return 1;
    pbdr_scene_options sopt;
    pbdr_scene_options_init(&sopt);
    sopt.defines = defines;
    sopt.define_count = ndef;
    pbdr_scene *sc = NULL;
    image tex[3] = {{0}};
    float *weight = NULL;
    int rc = 1;
    pbdr_status st = pbdr_scene_load_file(ctx, pos[0], &sopt, &sc);
    const texture *t = st == PBDR_OK ? texmetrics_find_texture(ctx, sc, pos[1]) : NULL;
    for (int k = 0; k < 3 && t; k++) {
        if (image_read(ctx, pos[2 + k], &tex[k]) != PBDR_OK) {
            t = NULL;
        } else if (tex[k].width != t->width || tex[k].height != t->height || tex[k].channels < 3) {
            pbdr_fail(ctx, PBDR_ERROR_INVALID_ARGUMENT, "%s is %dx%d with %d channels; the texture is %dx%d RGB",
                      pos[2 + k], tex[k].width, tex[k].height, tex[k].channels, t->width, t->height);
            t = NULL;
        }
    }
    if (t) {
        size_t texels = (size_t)t->width * t->height;
        weight = calloc(texels, sizeof *weight);
        st = weight ? texmetrics_visibility(ctx, sc, t, 2, weight)
                    : pbdr_fail(ctx, PBDR_ERROR_OUT_OF_MEMORY, "out of memory");
        if (st == PBDR_OK)
            rc = report(ctx, pos[0], tex, weight, texels);
    }
    if (rc)
        fprintf(stderr, "demo-texture-compare: %s\n", pbdr_last_error(ctx));
    free(weight);
    for (int k = 0; k < 3; k++)
        image_free(&tex[k]);
    pbdr_scene_release(sc);
    pbdr_context_release(ctx);
    for (size_t i = 0; i < ndef; i++)
        free((char *)defines[i].name);
    return rc;
}

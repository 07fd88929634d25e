/* Fixtures shared by the gradient tests. */
#include "grad_util.h"

#include <stdio.h>
#include <stdlib.h>

#include "adjoint/adjoint.h"
#include "media/grid_io.h"
#include "pbdr.h"
#include "test.h"
#include "transport/render.h"

pbdr_scene *grad_load_scene(pbdr_context *ctx, const char *xml)
{
    pbdr_scene *sc = NULL;
    REQUIRE_OK(ctx, pbdr_scene_load_string(ctx, xml, test_tmpdir(), NULL, &sc));
    return sc;
}

image grad_render(pbdr_context *ctx, pbdr_scene *sc, int spp, uint64_t seed)
{
    pbdr_render_options ro;
    pbdr_render_options_init(&ro);
    ro.spp = spp;
    ro.seed = seed;
    ro.seed_set = 1;
    image img;
    REQUIRE_OK(ctx, scene_prepare(ctx, sc));
    REQUIRE_OK(ctx, render_image(ctx, sc, &ro, &img, NULL));
    return img;
}

double image_dot(const image *a, const image *b)
{
    double s = 0;
    for (size_t i = 0; i < (size_t)a->width * a->height * 3; i++)
        s += (double)a->data[i] * b->data[i];
    return s;
}

image grad_weighting(pbdr_context *ctx, pbdr_scene *sc, const image *target, int spp)
{
    image I = grad_render(ctx, sc, spp, 777), w;
    double value;
    REQUIRE_OK(ctx, loss_eval(ctx, LOSS_L2, &I, target, &value, &w));
    image_free(&I);
    return w;
}

param *grad_param(pbdr_scene *sc, const char *name)
{
    param *p = params_find(&sc->params, name);
    CHECK_MSG(p != NULL, "no parameter '%s'", name);
    if (!p)
        exit(1);
    return p;
}

void grad_write_vol(pbdr_context *ctx, const char *name, int res, double (*f)(int, int, int))
{
    char path[4096];
    snprintf(path, sizeof path, "%s/%s", test_tmpdir(), name);
    float *data = malloc(sizeof(float) * res * res * res);
    for (int z = 0; z < res; z++)
        for (int y = 0; y < res; y++)
            for (int x = 0; x < res; x++)
                data[(z * res + y) * res + x] = (float)f(x, y, z);
    grid g;
    int r3[3] = {res, res, res};
    REQUIRE_OK(ctx, grid_create_dense(ctx, &g, r3, 1, data, NULL, GRID_OUTSIDE_CLAMP));
    REQUIRE_OK(ctx, grid_save_vol(ctx, path, &g, v3(0, 0, 0), v3(1, 1, 1)));
    grid_free(&g);
    free(data);
}


/* Texture error and texel visibility (see texmetrics.h). */
#include "texmetrics.h"

#include <math.h>
#include <stdlib.h>

#include "core/parallel.h"
#include "transport/camera.h"

typedef struct visibility_job {
    const pbdr_scene *sc;
    const sensor *s;
    const texture *tex;
    int side;
    float *weight;
} visibility_job;

/* One row of the crop window. Weights are summed with atomic adds: rows of
 * different threads see the same texels. */
static void visibility_row(void *user, size_t item, int thread)
{
    (void)thread;
    const visibility_job *job = user;
    const sensor *s = job->s;
    int py = s->crop_y + (int)item;
    for (int px = s->crop_x; px < s->crop_x + s->crop_w; px++)
        for (int k = 0; k < job->side * job->side; k++) {
            float fx = (float)px + ((float)(k % job->side) + 0.5f) / (float)job->side;
            float fy = (float)py + ((float)(k / job->side) + 0.5f) / (float)job->side;
            camera_ray r = camera_generate_ray(s, fx, fy);
            surface_hit hit;
            if (!scene_intersect(job->sc, r.o, r.d, r.tmin, r.tmax, &hit))
                continue;
            const bsdf *b = hit.shape->bsdf;
            /* A one-sided BSDF seen from behind shows nothing of its texture. */
            int back = vdot(r.d, hit.sh.n) >= 0.f;
            if (b && b->type == BSDF_TWOSIDED)
                b = back ? b->twosided.back : b->twosided.front;
            else if (back)
                continue;
            if (!b || b->type != BSDF_DIFFUSE || b->diffuse.reflectance != job->tex)
                continue;
            size_t idx[4];
            float w[4];
            int n = texture_eval_weights(job->tex, hit.uv, idx, w);
            for (int i = 0; i < n; i++)
                if (w[i] > 0.f)
                    atomic_add_float(&job->weight[idx[i]], w[i]);
        }
}

pbdr_status texmetrics_visibility(pbdr_context *ctx, const pbdr_scene *sc, const texture *tex, int side,
                                  float *weight)
{
    if (!tex || tex->kind != TEXTURE_BITMAP || side < 1)
        return pbdr_fail(ctx, PBDR_ERROR_INVALID_ARGUMENT, "texture visibility needs a bitmap and side >= 1");
    pbdr_status st = PBDR_OK;
    for (size_t v = 0; v < sc->sensor_count && st == PBDR_OK; v++) {
        visibility_job job = {sc, &sc->sensors[v], tex, side, weight};
        st = parallel_for(ctx, ctx->threads, (size_t)job.s->crop_h, visibility_row, &job);
    }
    return st;
}

const texture *texmetrics_find_texture(pbdr_context *ctx, const pbdr_scene *sc, const char *name)
{
    const param *p = params_find(&sc->params, name);
    if (!p) {
        pbdr_fail(ctx, PBDR_ERROR_INVALID_ARGUMENT, "no parameter '%s' (see pbdr info --params)", name);
        return NULL;
    }
    for (size_t i = 0; i < sc->texture_count; i++)
        if (p->owner == sc->textures[i] && sc->textures[i]->kind == TEXTURE_BITMAP)
            return sc->textures[i];
    pbdr_fail(ctx, PBDR_ERROR_INVALID_ARGUMENT, "parameter '%s' is not a bitmap texture", name);
    return NULL;
}

double texmetrics_rmse(const image *a, const image *b, const float *weight, int block, size_t *tiles)
{
    size_t counted = 0;
    double sum = 0;
    if (a->width == b->width && a->height == b->height && a->channels >= 3 && b->channels >= 3 && block >= 1) {
        for (int ty = 0; ty + block <= a->height; ty += block)
            for (int tx = 0; tx + block <= a->width; tx += block) {
                double d[3] = {0, 0, 0};
                int seen = 1;
                for (int y = ty; y < ty + block && seen; y++)
                    for (int x = tx; x < tx + block; x++) {
                        size_t i = (size_t)y * a->width + x;
                        if (weight && !(weight[i] > 0.f)) {
                            seen = 0;
                            break;
                        }
                        for (int c = 0; c < 3; c++)
                            d[c] += (double)a->data[i * a->channels + c] - b->data[i * b->channels + c];
                    }
                if (!seen)
                    continue;
                for (int c = 0; c < 3; c++)
                    sum += d[c] * d[c] / ((double)block * block * block * block);
                counted++;
            }
    }
    if (tiles)
        *tiles = counted;
    return counted ? sqrt(sum / (3.0 * (double)counted)) : NAN;
}

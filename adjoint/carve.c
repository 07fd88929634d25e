/* Silhouette carving (see carve.h). */
#include "carve.h"

#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "fd.h"
#include "media/grid.h"
#include "transport/camera.h"

void carve_views_free(carve_views *cv)
{
    for (size_t v = 0; cv->background && v < cv->count; v++)
        free(cv->background[v]);
    free(cv->background);
    memset(cv, 0, sizeof *cv);
}

/* Sets every grid parameter among params to 0 (saved: their values into
 * *saved) or back. */
static pbdr_status grids_emptied(pbdr_context *ctx, param **params, size_t count, float **saved, int restore)
{
    pbdr_status st = PBDR_OK;
    for (size_t i = 0; i < count && st == PBDR_OK; i++) {
        param *p = params[i];
        if (p->kind != PBDR_PARAM_GRID)
            continue;
        if (restore) {
            memcpy(p->data, saved[i], p->size * sizeof *p->data);
        } else {
            if (!(saved[i] = malloc((p->size ? p->size : 1) * sizeof *p->data)))
                return pbdr_fail(ctx, PBDR_ERROR_OUT_OF_MEMORY, "carve: out of memory for '%s'", p->name);
            memcpy(saved[i], p->data, p->size * sizeof *p->data);
            memset(p->data, 0, p->size * sizeof *p->data);
        }
        st = param_changed(ctx, p);
    }
    return st;
}

pbdr_status carve_classify(pbdr_context *ctx, pbdr_scene *sc, param **params, size_t count, const image *targets,
                           float tol, int spp, uint64_t seed, carve_views *out)
{
    memset(out, 0, sizeof *out);
    float **saved = calloc(count ? count : 1, sizeof *saved);
    out->background = calloc(sc->sensor_count ? sc->sensor_count : 1, sizeof *out->background);
    out->count = sc->sensor_count;
    if (!saved || !out->background) {
        free(saved);
        carve_views_free(out);
        return pbdr_fail(ctx, PBDR_ERROR_OUT_OF_MEMORY, "carve: out of memory");
    }
    pbdr_status st = grids_emptied(ctx, params, count, saved, 0);
    for (size_t v = 0; v < sc->sensor_count && st == PBDR_OK; v++) {
        pbdr_render_options ro;
        pbdr_render_options_init(&ro);
        ro.sensor = (int)v;
        ro.spp = spp;
        ro.seed = seed + v;
        ro.seed_set = 1;
        image empty = {0};
        if ((st = render_rgb(ctx, sc, &ro, &empty, NULL)) != PBDR_OK)
            break;
        const image *t = &targets[v];
        size_t n = (size_t)empty.width * empty.height;
        double mean = 0;
        for (size_t k = 0; k < 3 * n; k++)
            mean += empty.data[k];
        float floor_level = 0.01f * (float)(mean / (3.0 * (double)(n ? n : 1)));
        if (!(out->background[v] = calloc(n ? n : 1, 1))) {
            image_free(&empty);
            st = pbdr_fail(ctx, PBDR_ERROR_OUT_OF_MEMORY, "carve: out of memory");
            break;
        }
        uint8_t *same = calloc(n ? n : 1, 1);
        if (!same) {
            image_free(&empty);
            st = pbdr_fail(ctx, PBDR_ERROR_OUT_OF_MEMORY, "carve: out of memory");
            break;
        }
        for (size_t k = 0; k < n; k++) {
            int bg = 1;
            for (int c = 0; c < 3; c++) {
                float e = empty.data[3 * k + c], x = t->data[(size_t)t->channels * k + (size_t)c];
                bg &= fabsf(x - e) <= tol * (e + floor_level);
            }
            same[k] = (uint8_t)bg;
        }
        for (size_t k = 0; k < n; k++) {
            out->background[v][k] = same[k];
            out->background_pixels += same[k];
        }
        free(same);
        image_free(&empty);
    }
    pbdr_status restored = grids_emptied(ctx, params, count, saved, 1);
    for (size_t i = 0; i < count; i++)
        free(saved[i]);
    free(saved);
    if (st == PBDR_OK)
        st = restored;
    if (st != PBDR_OK)
        carve_views_free(out);
    return st;
}

/* How close (in voxels, per axis) to a voxel's centre a background ray
 * must pass to carve it; the march's half-voxel steps land inside that
 * window along the ray's main axis. */
#define CARVE_NEAR 0.3f

pbdr_status carve_mask(pbdr_context *ctx, const carve_views *cv, const pbdr_scene *sc, const param *p,
                       uint8_t **mask, size_t *carved)
{
    const grid *g = p->owner;
    size_t voxels = p->size / (size_t)g->channels;
    uint8_t *m = calloc(voxels ? voxels : 1, 1);
    if (!m)
        return pbdr_fail(ctx, PBDR_ERROR_OUT_OF_MEMORY, "carve: out of memory for '%s'", p->name);
    vec3 lo = v3(g->origin[0] - 0.5f, g->origin[1] - 0.5f, g->origin[2] - 0.5f);
    vec3 hi = v3(g->origin[0] + g->res[0] - 0.5f, g->origin[1] + g->res[1] - 0.5f, g->origin[2] + g->res[2] - 0.5f);
    size_t count = 0;
    for (size_t v = 0; v < cv->count && v < sc->sensor_count; v++) {
        const sensor *s = &sc->sensors[v];
        for (int y = 0; y < s->crop_h; y++)
            for (int x = 0; x < s->crop_w; x++) {
                if (!cv->background[v][(size_t)y * s->crop_w + x])
                    continue;
                for (int sub = 0; sub < 4; sub++) {
                    float fx = (float)(s->crop_x + x) + 0.25f + 0.5f * (float)(sub & 1);
                    float fy = (float)(s->crop_y + y) + 0.25f + 0.5f * (float)(sub >> 1);
                    camera_ray r = camera_generate_ray(s, fx, fy);
                    vec3 o = mat4_point(&g->world_to_index, r.o), d = mat4_vector(&g->world_to_index, r.d);
                    float t0, t1, speed = maxf(fabsf(d.x), maxf(fabsf(d.y), fabsf(d.z)));
                    if (!(speed > 0.f) || !ray_box_range(o, d, lo, hi, &t0, &t1))
                        continue;
                    float dt = 0.5f / speed; /* half a voxel along the main axis */
                    for (float t = t0 + 0.5f * dt; t < t1; t += dt) {
                        vec3 q = vmadd(o, d, t);
                        int i = (int)floorf(q.x + 0.5f), j = (int)floorf(q.y + 0.5f), k = (int)floorf(q.z + 0.5f);
                        /* only near the voxel's centre: a voxel the silhouette's edge cuts keeps its part
                         * inside */
                        if (fabsf(q.x - (float)i) > CARVE_NEAR || fabsf(q.y - (float)j) > CARVE_NEAR ||
                            fabsf(q.z - (float)k) > CARVE_NEAR)
                            continue;
                        if (i < g->origin[0] || j < g->origin[1] || k < g->origin[2] || i >= g->origin[0] + g->res[0] ||
                            j >= g->origin[1] + g->res[1] || k >= g->origin[2] + g->res[2])
                            continue;
                        int64_t off = grid_voxel_offset(g, i, j, k);
                        if (off < 0)
                            continue;
                        size_t at = (size_t)off / (size_t)g->channels;
                        count += !m[at];
                        m[at] = 1;
                    }
                }
            }
    }
    *mask = m;
    *carved = count;
    return PBDR_OK;
}

pbdr_status carve_apply(pbdr_context *ctx, param *p, adam *opt, const uint8_t *mask)
{
    const grid *g = p->owner;
    size_t C = (size_t)g->channels, voxels = p->size / C;
    adam_slot *slot = adam_slot_of(opt, p);
    for (size_t k = 0; k < voxels; k++) {
        if (!mask[k])
            continue;
        for (size_t c = 0; c < C; c++) {
            p->data[k * C + c] = 0.f;
            if (slot)
                slot->m[k * C + c] = slot->v[k * C + c] = 0.f;
        }
    }
    return param_changed(ctx, p);
}

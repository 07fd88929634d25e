/* Resampling grids to a new resolution over the same region of space (the
 * coarse-to-fine schedule of an optimisation). */
#include <stdlib.h>
#include <string.h>

#include "grid_resample.h"

/* Index coordinates of the stored voxel at brick-relative position v of
 * brick slot b (x fastest within the brick and across bricks). */
static void stored_voxel_coords(const grid *g, size_t brick_slot, int v, int ijk[3])
{
    size_t nbx = (size_t)g->bricks[0], nby = (size_t)g->bricks[1];
    int bx = (int)(brick_slot % nbx), by = (int)((brick_slot / nbx) % nby), bz = (int)(brick_slot / (nbx * nby));
    ijk[0] = g->origin[0] + bx * GRID_BRICK + v % GRID_BRICK;
    ijk[1] = g->origin[1] + by * GRID_BRICK + (v / GRID_BRICK) % GRID_BRICK;
    ijk[2] = g->origin[2] + bz * GRID_BRICK + v / (GRID_BRICK * GRID_BRICK);
}

pbdr_status grid_resample(pbdr_context *ctx, const grid *src, const int res[3], grid *out)
{
    /* The new voxels tile the same box: in src's index space it spans
     * [origin - 1/2, origin + res - 1/2); new voxel i sits at
     * origin - 1/2 + (i + 1/2) * s with s = res_src / res_new per axis. */
    mat4 place = mat4_identity();
    for (int a = 0; a < 3; a++) {
        double s = (double)src->res[a] / res[a];
        place.m[5 * a] = s;
        place.m[4 * a + 3] = src->origin[a] - 0.5 + 0.5 * s;
    }
    int origin[3] = {0, 0, 0};
    /* Every voxel is written below (even background values): the topology
     * of a resampled parameter must not depend on its values, so that
     * optimiser moments resampled later land on the same voxels. So the new
     * grid is dense from the start. */
    pbdr_status st = grid_create_filled(ctx, out, origin, res, src->channels, src->background, src->outside);
    if (st != PBDR_OK)
        return st;
    mat4 itw = mat4_mul(&src->index_to_world, &place);
    if ((st = grid_set_transform(ctx, out, &itw)) != PBDR_OK) {
        grid_free(out);
        return st;
    }
    out->nearest = src->nearest;
    if (src->bounded && (st = grid_set_world_bounds(ctx, out, src->bounds_min, src->bounds_max)) != PBDR_OK) {
        grid_free(out);
        return st;
    }
    float v[3];
    for (int k = 0; k < res[2]; k++)
        for (int j = 0; j < res[1]; j++)
            for (int i = 0; i < res[0]; i++) {
                vec3 p = mat4_point(&itw, v3((float)i, (float)j, (float)k));
                grid_eval(src, p, v);
                if ((st = grid_set_voxel(ctx, out, i, j, k, v)) != PBDR_OK) {
                    grid_free(out);
                    return st;
                }
            }
    return PBDR_OK;
}

pbdr_status grid_resample_values(pbdr_context *ctx, const grid *src, const float *src_values, const grid *dst,
                                 float *dst_values)
{
    /* Evaluate a copy of src whose voxels hold src_values at dst's stored voxels. */
    grid tmp = *src;
    tmp.brick_data = (float *)src_values;
    if (dst->dense) {
        float *out = dst_values;
        for (int k = 0; k < dst->res[2]; k++)
            for (int j = 0; j < dst->res[1]; j++)
                for (int i = 0; i < dst->res[0]; i++, out += dst->channels) {
                    vec3 p = mat4_point(&dst->index_to_world, v3((float)(dst->origin[0] + i),
                                                                 (float)(dst->origin[1] + j),
                                                                 (float)(dst->origin[2] + k)));
                    grid_eval(&tmp, p, out);
                }
        (void)ctx;
        return PBDR_OK;
    }
    size_t per_brick = (size_t)GRID_BRICK_VOXELS * dst->channels;
    size_t slots = (size_t)dst->bricks[0] * dst->bricks[1] * dst->bricks[2];
    for (size_t b = 0; b < slots; b++) {
        int32_t idx = dst->brick_index[b];
        if (idx < 0)
            continue;
        for (int v = 0; v < GRID_BRICK_VOXELS; v++) {
            int ijk[3];
            stored_voxel_coords(dst, b, v, ijk);
            vec3 p = mat4_point(&dst->index_to_world, v3((float)ijk[0], (float)ijk[1], (float)ijk[2]));
            grid_eval(&tmp, p, dst_values + (size_t)idx * per_brick + (size_t)v * dst->channels);
        }
    }
    (void)ctx;
    return PBDR_OK;
}

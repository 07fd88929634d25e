/* Resampling grids over the same region of space. */
#ifndef PBDR_MEDIA_GRID_RESAMPLE_H
#define PBDR_MEDIA_GRID_RESAMPLE_H

#include "grid.h"

/* A new grid of resolution res covering the same box as src (voxel
 * boundaries to voxel boundaries), its voxels trilinear samples of src. All
 * of its voxels are stored, whatever their values. */
pbdr_status grid_resample(pbdr_context *ctx, const grid *src, const int res[3], grid *out);

/* Samples values laid out like src's brick data (e.g. an optimiser's
 * moments) at dst's stored voxels, into dst_values (dst's layout). */
pbdr_status grid_resample_values(pbdr_context *ctx, const grid *src, const float *src_values, const grid *dst,
                                 float *dst_values);

#endif

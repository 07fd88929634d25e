/* Grid files: Mitsuba's .vol format (media/vol_io.c) and OpenVDB .vdb files
 * (media/vdb_io.cpp, the project's only C++ unit). */
#ifndef PBDR_MEDIA_GRID_IO_H
#define PBDR_MEDIA_GRID_IO_H

#include "grid.h"

#ifdef __cplusplus
extern "C" {
#endif

/* Reads a Mitsuba .vol file ("VOL", version 3, float32 encoding, x/y/z
 * resolution, channels, bounding box, data x fastest). The grid gets
 * index_to_world = scale(1 / res) * translate(0.5): the unit cube, as Mitsuba's
 * gridvolume uses it; the file's bounding box goes to bbox_min/bbox_max (may
 * be NULL) for use_grid_bbox. The header is checked against the file size
 * before anything is allocated. */
pbdr_status grid_load_vol(pbdr_context *ctx, const char *path, grid *g, vec3 *bbox_min, vec3 *bbox_max);

/* Writes a .vol file (float32) of the grid's extent through atomic_file. */
pbdr_status grid_save_vol(pbdr_context *ctx, const char *path, const grid *g, vec3 bbox_min, vec3 bbox_max);

/* Reads the FloatGrid (or Vec3SGrid when channels 3 are wanted... see the
 * implementation) named grid_name (NULL: "density"; if absent and the file
 * holds exactly one float grid, that one) from a .vdb file: active voxels
 * become stored voxels, the grid's background its background, its affine
 * index-to-world transform the grid's index_to_world; outside = BACKGROUND.
 * Non-float grids, non-affine transforms, missing names and corrupt files are
 * errors naming the file. */
pbdr_status grid_load_vdb(pbdr_context *ctx, const char *path, const char *grid_name, grid *g);

/* Writes the grid as a FloatGrid named grid_name (channel 0; Vec3SGrid for 3
 * channels) with its transform, one active voxel per stored voxel, readable
 * by OpenVDB's tools (vdb_print). Through a temporary file that is read
 * back as grid_load_vdb reads files and compared with g (name, background,
 * transform, every voxel) before it is renamed. */
pbdr_status grid_save_vdb(pbdr_context *ctx, const char *path, const char *grid_name, const grid *g);

/* Test support: samples the named float grid of a .vdb file at n world
 * points with OpenVDB's own trilinear sampler (BoxSampler). */
pbdr_status grid_vdb_reference_sample(pbdr_context *ctx, const char *path, const char *grid_name,
                                      const float *points_xyz, size_t n, float *out);

#ifdef __cplusplus
}
#endif
#endif

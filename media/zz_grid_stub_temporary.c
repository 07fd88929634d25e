/* TEMPORARY build stub while media/grid.c, vol_io.c and vdb_io.cpp are written. */
#include "media/grid_io.h"
#include <string.h>
pbdr_status grid_create_dense(pbdr_context *ctx, grid *g, const int res[3], int channels, const float *data, const float background[3], grid_outside outside) { memset(g,0,sizeof *g); return pbdr_fail(ctx, PBDR_ERROR_UNSUPPORTED, "grids not built yet"); }
pbdr_status grid_create_empty(pbdr_context *ctx, grid *g, const int origin[3], const int res[3], int channels, const float background[3], grid_outside outside) { memset(g,0,sizeof *g); return pbdr_fail(ctx, PBDR_ERROR_UNSUPPORTED, "grids not built yet"); }
pbdr_status grid_set_voxel(pbdr_context *ctx, grid *g, int i, int j, int k, const float *value) { return PBDR_ERROR_UNSUPPORTED; }
pbdr_status grid_set_transform(pbdr_context *ctx, grid *g, const mat4 *m) { return PBDR_ERROR_UNSUPPORTED; }
void grid_free(grid *g) {}
void grid_voxel(const grid *g, int i, int j, int k, float *out) { out[0] = 0; }
void grid_eval(const grid *g, vec3 p, float *out) { out[0] = 0; }
int grid_eval_weights(const grid *g, vec3 p, int64_t o[8], float w[8]) { return 0; }
int64_t grid_voxel_offset(const grid *g, int i, int j, int k) { return -1; }
size_t grid_memory_bytes(const grid *g) { return 0; }
pbdr_status majorant_grid_build(pbdr_context *ctx, majorant_grid *m, const grid *g, int c, float s) { return PBDR_ERROR_UNSUPPORTED; }
void majorant_grid_free(majorant_grid *m) {}
void majorant_iter_begin(majorant_iter *it, const majorant_grid *m, vec3 o, vec3 d, float a, float b) {}
int majorant_iter_next(majorant_iter *it, float *a, float *b, float *c) { return 0; }
pbdr_status grid_load_vol(pbdr_context *ctx, const char *p, grid *g, vec3 *a, vec3 *b) { return pbdr_fail(ctx, PBDR_ERROR_UNSUPPORTED, "%s: grids not built yet", p); }
pbdr_status grid_save_vol(pbdr_context *ctx, const char *p, const grid *g, vec3 a, vec3 b) { return PBDR_ERROR_UNSUPPORTED; }
pbdr_status grid_load_vdb(pbdr_context *ctx, const char *p, const char *n, grid *g) { return pbdr_fail(ctx, PBDR_ERROR_UNSUPPORTED, "%s: grids not built yet", p); }

/* Sparse voxel grids: bricks of 8^3 voxels over a coarse index, trilinear
 * lookup in world space, and the coarse majorant grid that delta tracking
 * walks with a 3D DDA.
 *
 * Index space: voxel (i, j, k) has its centre at integer index coordinates
 * (i, j, k) — OpenVDB's convention. A Mitsuba .vol grid of resolution R has
 * index_to_world = to_world * scale(1/R) * translate(0.5), so voxel centres
 * sit at (i + 0.5) / R of the unit cube (Mitsuba's gridvolume). */
#ifndef PBDR_MEDIA_GRID_H
#define PBDR_MEDIA_GRID_H

#include <stddef.h>
#include <stdint.h>

#include "core/context.h"
#include "core/rng.h"
#include "core/vecmath.h"

#define GRID_BRICK 8                     /* voxels per brick side */
#define GRID_BRICK_VOXELS (GRID_BRICK * GRID_BRICK * GRID_BRICK)
#define GRID_MAX_SIDE 8192               /* largest extent per axis */
#define GRID_MAX_VOXELS ((size_t)1 << 31) /* largest dense extent (voxels) */

/* What a lookup outside the grid's extent returns. */
typedef enum grid_outside {
    GRID_OUTSIDE_CLAMP,      /* the nearest edge voxel (Mitsuba gridvolume default) */
    GRID_OUTSIDE_REPEAT,
    GRID_OUTSIDE_MIRROR,
    GRID_OUTSIDE_BACKGROUND  /* the background value (OpenVDB) */
} grid_outside;

typedef struct grid {
    int channels;             /* 1 or 3 */
    int origin[3];            /* index of the first voxel along each axis */
    int res[3];               /* extent in voxels */
    int bricks[3];            /* ceil(res / GRID_BRICK) */
    int32_t *brick_index;     /* bricks[0]*bricks[1]*bricks[2], x fastest; -1 = empty brick */
    float *brick_data;        /* brick_count * GRID_BRICK_VOXELS * channels; voxel x fastest, channels interleaved
                                 (dense: res[0] * res[1] * res[2] * channels, see below) */
    size_t brick_count;
    /* Dense storage: every brick is stored (brick_index[b] = b) and
     * brick_data holds the extent as one array, x fastest, then y, then z
     * (voxel (x, y, z) local at ((z * res[1] + y) * res[0] + x) * channels),
     * without padding -- a (z, y, x[, c]) array for callers such as NumPy.
     * Chosen when every brick holds data (grid_create_dense) or on request
     * (grid_make_dense). */
    int dense;
    size_t brick_alloc;       /* bricks brick_data has room for (>= brick_count) */
    float background[3];      /* value of empty bricks (and outside, for GRID_OUTSIDE_BACKGROUND) */
    grid_outside outside;
    /* A world-space box outside of which every lookup reads 0, whatever the
     * outside rule: Mitsuba's heterogeneous medium only sees its density
     * volume inside the volume's bounding box (Medium::intersect_aabb clips
     * every ray to it), so the outside rule only applies between the voxel
     * centres and that box. bounded = 0: no box. */
    int bounded;
    vec3 bounds_min, bounds_max;
    int nearest;              /* nearest-neighbour instead of trilinear filtering */
    mat4 index_to_world, world_to_index;
    float min_value, max_value; /* over all channels of all stored voxels and the background */
    uint64_t version;         /* bumped whenever voxel data changes */
    float *grad;              /* gradient with brick_data's layout when enabled (not owned) */
} grid;

/* Makes room for at least n stored bricks, so that grid_set_voxel adds
 * bricks up to that count without growing the storage (for loaders that
 * know how many bricks they will fill). */
pbdr_status grid_reserve_bricks(pbdr_context *ctx, grid *g, size_t n);

/* Builds a grid from dense data (x fastest, then y, then z; channels
 * interleaved). Bricks whose voxels all equal the background are not stored.
 * index_to_world starts as the identity. Rejects res outside
 * [1, GRID_MAX_SIDE], more than GRID_MAX_VOXELS voxels, and non-finite values. */
pbdr_status grid_create_dense(pbdr_context *ctx, grid *g, const int res[3], int channels, const float *data,
                              const float background[3], grid_outside outside);

/* Builds an empty grid (every voxel = background) of the given extent, ready
 * for grid_set_voxel. */
pbdr_status grid_create_empty(pbdr_context *ctx, grid *g, const int origin[3], const int res[3], int channels,
                              const float background[3], grid_outside outside);
/* The same with dense storage (grid.dense): every voxel stored from the
 * start, holding the background. */
pbdr_status grid_create_filled(pbdr_context *ctx, grid *g, const int origin[3], const int res[3], int channels,
                               const float background[3], grid_outside outside);

/* Converts a grid to dense storage in place (empty bricks become stored
 * voxels holding the background); the data moves, so pointers into
 * brick_data and buffers laid out like it (gradients) are stale after it.
 * No-op for a dense grid. */
pbdr_status grid_make_dense(pbdr_context *ctx, grid *g);

/* Floats of stored voxel data (the length of brick_data, and of a gradient
 * buffer laid out like it). */
size_t grid_stored_floats(const grid *g);

/* Writes one voxel (index coordinates, inside the extent), allocating its
 * brick when needed. Not thread-safe. */
pbdr_status grid_set_voxel(pbdr_context *ctx, grid *g, int i, int j, int k, const float *value);
/* Sets every voxel of the index box [lo, hi] (inclusive, inside the extent)
 * to value, brick by brick. */
pbdr_status grid_fill_box(pbdr_context *ctx, grid *g, const int lo[3], const int hi[3], const float *value);

/* Sets index_to_world (and its inverse); fails on a singular matrix. */
pbdr_status grid_set_transform(pbdr_context *ctx, grid *g, const mat4 *index_to_world);

/* Bounds the grid by the world-space box [lo, hi] (see grid.bounded); fails
 * on an empty or non-finite box. */
pbdr_status grid_set_world_bounds(pbdr_context *ctx, grid *g, vec3 lo, vec3 hi);

/* The world-space box (axis-aligned) around the image of [0, 1]^3 under m,
 * i.e. Mitsuba's Volume::bbox() of a volume whose unit cube m places. */
void grid_unit_cube_bounds(const mat4 *m, vec3 *lo, vec3 *hi);

void grid_free(grid *g);

/* The value of voxel (i, j, k) after the outside rule; out receives channels floats. */
void grid_voxel(const grid *g, int i, int j, int k, float *out);

/* Interpolated value at a world point (trilinear, or nearest if g->nearest);
 * 0 outside the grid's bounds (when bounded). */
void grid_eval(const grid *g, vec3 p_world, float *out);

/* The 8 voxels a trilinear lookup at p_world reads and their weights (for
 * scattering derivatives): offsets into brick_data (in floats, pointing at the
 * voxel's first channel; -1 for voxels not stored, i.e. background or outside)
 * and weights summing to 1. Returns the number of entries (8, or 1 for
 * nearest; 0 outside the grid's bounds, where the value does not depend on
 * any voxel). */
int grid_eval_weights(const grid *g, vec3 p_world, int64_t offset[8], float weight[8]);

/* The gradient of grid_eval's trilinear value with respect to the world
 * point, per channel (out[3 c + j] = d value_c / d p_j). Returns 0 (out
 * untouched) where the value is piecewise constant: nearest filtering, or
 * outside the grid's bounds. */
int grid_eval_gradient(const grid *g, vec3 p_world, float *out);

/* Resolves an index coordinate to the offset of its stored voxel (after the
 * outside rule), or -1. */
int64_t grid_voxel_offset(const grid *g, int i, int j, int k);

/* Bytes of voxel storage (bricks plus index). */
size_t grid_memory_bytes(const grid *g);

/* ---------------------------------------------------------- majorant grid */

/* Conservative maxima of a grid's first channel (or of the max over its
 * channels) times a scale, over coarse cells of cell_size^3 voxels. A cell's
 * majorant bounds every trilinear lookup whose point lies inside the cell, so
 * it is the max over the cell's voxels and their neighbours one voxel out. */
typedef struct majorant_grid {
    int cell_size;
    int res[3];               /* cells per axis */
    int origin[3];            /* index coordinate of cell (0,0,0)'s first voxel */
    float *max;               /* res[0]*res[1]*res[2] cells, x fastest */
    float *min;               /* the cells' minorants (a lower bound of every lookup in
                                 the cell inside the grid's bounds, times min_scale), or
                                 NULL: majorant_grid_build_bounds */
    int bounded;              /* the grid's world box (grid.bounded): lookups outside read 0 */
    vec3 bounds_min, bounds_max;
    float outside;            /* majorant for points outside the cells (0 when the
                                 grid's bounds lie inside the cells) */
    mat4 world_to_index;
    uint64_t version;         /* the grid version it was built from */
} majorant_grid;

pbdr_status majorant_grid_build(pbdr_context *ctx, majorant_grid *m, const grid *g, int cell_size, float scale);
/* The same with minorants too: each cell's min over the voxels it reads (the
 * min over their channels) times min_scale; it bounds the lookups inside
 * the grid's bounds (outside them every lookup reads 0, and
 * majorant_track_residual uses no control there). */
pbdr_status majorant_grid_build_bounds(pbdr_context *ctx, majorant_grid *m, const grid *g, int cell_size,
                                       float scale, float min_scale);
void majorant_grid_free(majorant_grid *m);

/* Walks the cells a world-space ray o + t d (|d| = 1) crosses for t in
 * [tmin, tmax]: each call yields one segment [*t0, *t1) and its majorant.
 * Returns 0 when the segment is exhausted. */
typedef struct majorant_iter {
    const majorant_grid *m;
    float t, tmax;
    int cell[3], step[3];
    float t_next[3], t_delta[3];
    int inside;               /* currently within the cell grid */
    float minorant;           /* of the segment majorant_iter_next returned last (0 without minorants) */
} majorant_iter;

void majorant_iter_begin(majorant_iter *it, const majorant_grid *m, vec3 o, vec3 d, float tmin, float tmax);
int majorant_iter_next(majorant_iter *it, float *t0, float *t1, float *majorant);

/* The one walk through the majorant cells that delta tracking, ratio
 * tracking and the density estimators share (pbrt-v4's SampleT_maj in
 * spirit): the points of a Poisson process along o + t d, t in [tmin,
 * tmax), whose rate in each cell is that cell's majorant mu or, with
 * min_per_cell > 0, max(mu, min_per_cell / cell length) (then cells of
 * infinite length are skipped: their floor would be zero). Each point's
 * distance is drawn from r as t -= log(1 - u) / rate, and point(user, t,
 * mu, rate) is called in order of t; it may draw from r itself. Returns
 * MAJORANT_STOPPED when point returned nonzero, MAJORANT_CAPPED after
 * max_points points (point is not called for the one over), else
 * MAJORANT_END. */
enum { MAJORANT_END = 0, MAJORANT_STOPPED = 1, MAJORANT_CAPPED = 2 };
typedef int (*majorant_point_fn)(void *user, float t, float mu, float rate);
int majorant_track(const majorant_grid *m, vec3 o, vec3 d, float tmin, float tmax, rng *r, float min_per_cell,
                   unsigned max_points, majorant_point_fn point, void *user);

/* The walk of residual ratio tracking (Novak et al. 2014): as majorant_track
 * without a floor, but each cell's points come at rate mu - lo, lo the
 * cell's minorant (0 where the grid has none), and *control receives the
 * control's optical depth, the sum of lo times the length over the cells
 * walked (infinite for a positive minorant over an infinite segment: then no
 * point is visited). With the control sigma_c = lo, transmittance is
 *   exp(-control) * product over the points of (mu - sigma_t) / (mu - lo),
 * exact where the density is constant, unbiased for any lo. */
int majorant_track_residual(const majorant_grid *m, vec3 o, vec3 d, float tmin, float tmax, rng *r,
                            unsigned max_points, majorant_point_fn point, void *user, float *control);

#endif

/* Inverse rendering: Adam over a scene's enabled parameters against target
 * images of several sensors, with coarse-to-fine grids and crash-safe
 * checkpoints.
 *
 * One iteration renders a batch of the scene's sensors (all of them, or a
 * subset drawn from (seed, iteration)), each with its own seed for the primal
 * render and another for the adjoint pass, accumulates d(loss)/d(theta) over
 * the batch (the loss is the batch mean) and takes one Adam step. Every
 * random choice is a pure function of (seed, iteration, view), so a run is
 * reproducible, and one resumed from a checkpoint continues exactly as the
 * uninterrupted run would have (bitwise with one thread: gradients are
 * summed by atomic adds, whose order varies between threads).
 *
 * Distributed (opt.distributed, under mpirun in an MPI build; see
 * distributed.h): every process holds the scene and the parameters; the
 * iteration's work, its views times spp samples, is cut into one contiguous
 * share per process (optimize_share), so a process renders whole views, or
 * a sample range of a view when views are fewer than processes or do not
 * divide evenly. Paths depend on (seed, iteration, view, global sample
 * index) only, the images of a view's sample ranges are summed across the
 * processes before its loss, the gradients are summed before the Adam step,
 * and every process takes the same step: K processes compute the estimator
 * of one, up to the order of float additions. */
#ifndef PBDR_ADJOINT_OPTIMIZE_H
#define PBDR_ADJOINT_OPTIMIZE_H

#include <stddef.h>
#include <stdint.h>

#include "adam.h"
#include "adjoint.h"
#include "carve.h"
#include "media/grid_reg.h"

/* Before iteration `iteration` (0-based), every grid parameter is resampled
 * (trilinearly, over the same box) to res^3 voxels. */
typedef struct optimize_upsample {
    long iteration;
    int res;
} optimize_upsample;

typedef struct optimize_options {
    param **params;           /* what to optimise (required) */
    size_t param_count;
    const float *lr_rel;      /* per parameter, relative to its range (adam.h); NULL or <= 0: the default */
    long iterations;          /* default 100 */
    int spp;                  /* per view, primal and adjoint; default 4 */
    int batch;                /* views per iteration; 0 (default): every sensor */
    uint64_t seed;            /* default 0 */
    pbdr_loss_type loss;           /* default PBDR_LOSS_L2 */
    pbdr_grad_method method;       /* default PBDR_GRAD_PRB */
    pbdr_density_estimator density;/* default PBDR_DENSITY_POISSON */
    const optimize_upsample *upsample; /* the coarse-to-fine schedule (any order); default none */
    size_t upsample_count;
    float upsample_lr_scale;  /* a grid's learning rate is multiplied by this at each upsampling
                                 (finer voxels see noisier gradients); default 1 */
    int distributed;          /* nonzero: share the work with the other MPI processes
                                 (distributed.h); default 0, this process alone */
    adam_map map;             /* how Adam steps the non-negative unbounded grid parameters (densities; see
                                 optimize_set_maps); default ADAM_MAP_LINEAR */
    int resample_theta;       /* mapped grids: the coarse-to-fine schedule resamples theta (sigma follows as
                                 map(theta)) instead of sigma; default 0 (see optimize_upsample_grid_mapped) */
    float tv, laplacian, sparsity; /* the regularisers' weights on every grid parameter (media/grid_reg.h,
                                 optimize_regularize), added to the loss; default 0: off */
    float refine;             /* in [0, 1): at each scheduled upsampling a grid keeps only the bricks the
                                 scene needs (optimize_upsample_grid_mapped); default 0: every brick */
    float carve;              /* > 0: silhouette carving (carve.h) with this tolerance; grid parameters
                                 stepped linearly only; default 0: off */
    float lr_decay;           /* in (0, 1]: over the last quarter of the iterations, or from the schedule's
                                 last upsampling if that comes later, the learning rate falls along a half
                                 cosine to lr_decay times its value at the last iteration, so the noise of
                                 the final steps shrinks; default 1: constant */
    int independent;          /* the adjoint walks paths of its own seed (three walks per sample with PRB)
                                 instead of replaying the loss's render (two, adjoint/step.h); default 0 */
} optimize_options;

/* A process's part of one view of the batch: samples [first, first + count). */
typedef struct optimize_piece {
    int batch_index;          /* into the iteration's views */
    int first, count;
} optimize_piece;

/* Where the time of the steps went, accumulated over the steps. */
typedef struct optimize_timing {
    double upsample_seconds;  /* the scheduled resampling of grids */
    double update_seconds;    /* what every process does whole each step: zeroing the gradients,
                                 rebuilding derived data (majorant grids), the Adam step */
    double wait_seconds;      /* distributed: agreeing on the status before each exchange, i.e.
                                 waiting for the slowest process */
    double sum_seconds;       /* distributed: the all-reduces of images, gradients and the loss */
    double compute_seconds;   /* this process's renders and adjoint passes (its share) */
    double compute_cpu_seconds; /* the same in CPU time of all its threads: the work, whatever
                                   else runs on the machine */
} optimize_timing;

/* Fills options with defaults. */
void optimize_options_init(optimize_options *o);

/* The learning rate's factor at iteration it (lr_decay's half cosine). */
float optimize_lr_factor(const optimize_options *opt, long it);

typedef struct optimizer {
    pbdr_scene *sc;
    optimize_options opt;     /* a copy; params and lr_rel are not owned, the schedule is (sorted) */
    optimize_upsample *schedule;
    const image *targets;     /* one per sensor, RGB, not owned */
    adam adam;
    long iteration;           /* iterations completed */
    int *views;               /* scratch: the current batch */
    int rank, size;           /* this process among the distributed ones (0 of 1 alone) */
    optimize_piece *pieces;   /* scratch: this process's share of the batch */
    optimize_timing timing;   /* accumulated over the steps */
    double regularizer;       /* the regularisers' value at the last step (not in its loss) */
    size_t bricks_kept, bricks_all; /* the last scheduled upsampling's stored bricks, of all its grid's */
    carve_views carve;        /* the targets' background pixels (opt.carve > 0) */
    uint8_t **carve_masks;    /* per parameter (grids; else NULL): its voxels held at 0 */
    size_t carved;            /* voxels held at 0 over every grid, at the last (re)computation */
} optimizer;

/* Sets up an optimiser over opt->params of sc (enabling their gradients)
 * against targets[0 .. sensor_count-1], which must outlive it. */
pbdr_status optimizer_init(pbdr_context *ctx, optimizer *o, pbdr_scene *sc, const optimize_options *opt,
                           const image *targets);

/* Runs iteration o->iteration: the scheduled upsampling, the batch's renders
 * and adjoint passes, one Adam step. *loss (may be NULL) receives the batch's
 * mean loss before the step. */
pbdr_status optimizer_step(pbdr_context *ctx, optimizer *o, double *loss);

/* The sensors iteration `it` renders: batch indices in increasing order
 * (all sensors when batch is 0 or at least sensor_count); returns the count. */
int optimize_batch(uint64_t seed, long it, int sensor_count, int batch, int *views);

/* Process `rank` of `size`'s share of n views times spp samples: the slice
 * [rank T / size, (rank + 1) T / size) of the T = n spp samples in view order,
 * as up to n pieces (written to out); returns the piece count (0 when the
 * share is empty). The shares of all ranks cover every sample exactly once. */
int optimize_share(int n, int spp, int rank, int size, optimize_piece *out);

/* Whether the samples of view b (0 .. n-1) are shared by several processes. */
int optimize_view_is_split(int n, int spp, int size, int b);

/* A hash of the state every process must hold identically (iteration,
 * parameters, Adam's moments); optimizer_check_same compares it across the
 * processes and fails if they drifted apart. */
uint64_t optimizer_state_hash(const optimizer *o);
pbdr_status optimizer_check_same(pbdr_context *ctx, const optimizer *o);

/* The seed of view v at iteration it: pass 0 the primal render, 1 the
 * adjoint pass, 2 the target render (it = -1). */
uint64_t optimize_seed(uint64_t seed, long it, int view, int pass);

/* Writes the state (iteration, seed, each parameter's values and grid
 * resolution, Adam's moments and step, then `extra`: caller's bytes, e.g. a
 * loss history) to path through atomic_file, every section with a CRC-32
 * (see optimize.c), and reads it back before it is put in place. With
 * previous_path (may be NULL), the checkpoint it replaces is kept there. */
pbdr_status optimizer_checkpoint_save(pbdr_context *ctx, const optimizer *o, const char *path,
                                      const char *previous_path, const void *extra, size_t extra_size);

/* Checks every section's checksum of the checkpoint at path (it fails,
 * naming the file and the section, on any mismatch, a truncation or a
 * checkpoint without checksums) and returns the iteration and seed it was
 * written at (either may be NULL), to set up a resumed run before its
 * optimiser exists. */
pbdr_status optimizer_checkpoint_verify(pbdr_context *ctx, const char *path, long *iteration, uint64_t *seed);

/* Restores a checkpoint written for the same scene, parameters and schedule:
 * checks every checksum first (as optimizer_checkpoint_verify; nothing is
 * changed when one fails), replays the schedule's upsampling up to the
 * saved iteration, then loads the values and Adam's state. *extra (caller
 * frees; may be NULL) receives the caller's bytes. */
pbdr_status optimizer_checkpoint_load(pbdr_context *ctx, optimizer *o, const char *path, void **extra,
                                      size_t *extra_size);

void optimizer_free(optimizer *o);

/* Maps the slots of opt whose parameters are grids with values in [0, inf)
 * (densities) through map (adam_set_map; lr_rel[i] as adam_init's, may be
 * NULL); other parameters stay linear. */
pbdr_status optimize_set_maps(pbdr_context *ctx, adam *opt, adam_map map, const float *lr_rel);

/* The regularisers (weights w; tv_eps is chosen here: 1 % of the largest
 * |value| or 1, per unit length) of every grid parameter among params,
 * summed; with add_grad, their gradients are added into the parameters'. */
double optimize_regularize(param *const *params, size_t count, const grid_reg_weights *w, int add_grad);

/* The share of a grid's mass (the sum of its channel-0 values over its
 * voxels) in voxels where truth is empty (its trilinear lookup at the voxel's
 * world position is at most empty_level): how much of a reconstruction is
 * haze where there should be nothing. NAN for a grid without mass. */
double optimize_grid_empty_share(const grid *current, const grid *truth, float empty_level);

/* Resamples the grid parameter p (p->owner is its grid) to new_res voxels over
 * the same box, in place: the grid struct keeps its address (media point at
 * it), p's data, size and shape follow the new voxels, its gradient is
 * reallocated (zeroed), and, if opt is not NULL, Adam's moments of p are
 * resampled the same way. Derived data (majorant grids) rebuild at the next
 * scene_prepare. */
pbdr_status optimize_upsample_grid(pbdr_context *ctx, pbdr_scene *sc, param *p, const int new_res[3], adam *opt);

/* The same, choosing for a parameter Adam maps (adam_set_map) what is
 * resampled trilinearly: sigma (resample_theta = 0; theta = map^-1 of the new
 * values) or theta (sigma = map(theta): a geometric interpolation for the log
 * map). optimize_upsample_grid resamples sigma: the trilinear field the
 * renderer saw is then unchanged at the new voxels' centres, and so is the
 * image (tests/test_optimize.c), where resampling theta darkens the voxels
 * between dense and empty ones; on the small cloud demo sigma also ended
 * lower in density RMSE (2.14 against 2.19) and haze (0.66 against 0.71),
 * one run each. The moments are in theta either way.
 *
 * refine > 0 refines only where the scene needs voxels (issue 17 item 3,
 * "model no more than a scene needs"): of the new grid's bricks of
 * GRID_BRICK^3 voxels, one is stored where a voxel's density exceeds refine
 * times the grid's largest, or where Adam's first moment (the mean
 * gradient) says the loss falls as the density grows (below -refine times
 * its largest magnitude), and so are its 26 neighbours (the support may
 * grow by a brick per level); the others read the background (0) and take
 * no gradient, so empty space stays empty and costs neither memory nor
 * tracking (its majorant is 0). *bricks_kept (may be NULL) receives the
 * stored bricks. */
pbdr_status optimize_upsample_grid_mapped(pbdr_context *ctx, pbdr_scene *sc, param *p, const int new_res[3],
                                          adam *opt, int resample_theta, float refine, size_t *bricks_kept);

/* Root-mean-square difference between two grids (channel 0) sampled at the
 * world positions of current's voxels (its extent): current's voxel values
 * against truth's trilinear lookups. */
double optimize_grid_rmse(const grid *current, const grid *truth);

/* Root-mean-square difference over the RGB texels of a texture parameter
 * (shape {h, w, 3}) and an image of the same size (its first 3 channels);
 * NAN when the sizes differ. */
double optimize_texture_rmse(const param *p, const image *truth);

#endif

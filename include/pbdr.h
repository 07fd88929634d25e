/*
 * pbdr.h — the public C API of pbdr, a physics-based differentiable renderer.
 *
 * This is the only header a user includes. Objects are opaque handles created
 * with pbdr_X_create / pbdr_X_load and released with pbdr_X_release. Every
 * fallible call returns a pbdr_status; on failure pbdr_last_error(ctx) holds
 * a one-line message (with file:line for scene errors). The library never
 * exits or aborts on bad input and keeps no global mutable state: separate
 * contexts may be used from separate threads at the same time.
 *
 * Options are passed as structs that the caller first fills with defaults
 * through the matching pbdr_X_options_init(), so that options can grow
 * without breaking callers.
 *
 * ABI. libpbdr exports exactly the functions declared here (PBDR_API);
 * everything else in it is hidden. Every struct that crosses the API (but
 * pbdr_define, which is frozen) starts with `size_t size`, the size of the
 * caller's version of the struct:
 *   - options (read by the library): pbdr_X_options_init(&o) passes
 *     sizeof o to pbdr_X_options_init_size, which fills that many bytes with
 *     defaults and sets o.size. The library reads only the fields that lie
 *     within o.size; the fields a later pbdr.h added keep their defaults. A
 *     struct larger than the library's own (a program built against a newer
 *     pbdr.h) is refused with PBDR_ERROR_UNSUPPORTED.
 *   - results (written by the library: pbdr_scene_info, pbdr_param_info,
 *     pbdr_grid_layout, the stats): the caller sets .size = sizeof before
 *     the call; the library writes only the fields within it and sets .size
 *     to the bytes it wrote (smaller when the library is older).
 * A size below sizeof(size_t) is refused with PBDR_ERROR_INVALID_ARGUMENT.
 * A later pbdr.h adds fields only after the end (sizeof) of the earlier
 * struct, never into its tail padding, so that a size tells which fields a
 * caller knows. A program checks the library it runs against with
 * pbdr_version().
 */
#ifndef PBDR_H
#define PBDR_H

#include <stddef.h>
#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

/* Marks the exported functions. libpbdr is built with hidden visibility,
 * so nothing else in it is reachable from outside. */
#if defined(__GNUC__)
#define PBDR_API __attribute__((visibility("default")))
#else
#define PBDR_API
#endif

#define PBDR_VERSION_MAJOR 0
#define PBDR_VERSION_MINOR 2
#define PBDR_VERSION_PATCH 0
/* The version as one number, major * 10000 + minor * 100 + patch (200 for 0.2.0). */
#define PBDR_VERSION (PBDR_VERSION_MAJOR * 10000 + PBDR_VERSION_MINOR * 100 + PBDR_VERSION_PATCH)

typedef enum pbdr_status {
    PBDR_OK = 0,
    PBDR_ERROR_INVALID_ARGUMENT, /* a caller passed something meaningless */
    PBDR_ERROR_IO,               /* a file could not be opened, read or written */
    PBDR_ERROR_PARSE,            /* a file is malformed (XML, PLY, OBJ, EXR, ...) */
    PBDR_ERROR_UNSUPPORTED,      /* valid input that pbdr does not implement */
    PBDR_ERROR_LIMIT,            /* input exceeds a size limit (checked before allocation) */
    PBDR_ERROR_OUT_OF_MEMORY,
    PBDR_ERROR_NUMERIC,          /* NaN / Inf where a finite value is required */
    PBDR_ERROR_INTERNAL          /* an Embree or library failure */
} pbdr_status;

typedef struct pbdr_context pbdr_context;
typedef struct pbdr_scene pbdr_scene;
typedef struct pbdr_image pbdr_image;

/* Returns a static, human-readable name for a status code. */
PBDR_API const char *pbdr_status_string(pbdr_status status);

/* The version of the library loaded at run time (PBDR_VERSION of the pbdr.h
 * it was built from): a program or binding built against another pbdr.h
 * compares it with its own PBDR_VERSION. Within 0.x, a different minor
 * version means a different ABI. */
PBDR_API int pbdr_version(void);

/* ------------------------------------------------------------------ context */

typedef struct pbdr_context_options {
    size_t size; /* sizeof the caller's struct: set by pbdr_context_options_init */
    int threads; /* worker threads for rendering; 0 (default) = all cores */
    /* The most memory one grid read from a file may take: a sparse .vdb file
     * of a few KB can announce active tiles that expand to gigabytes, and
     * such a file is refused (PBDR_ERROR_LIMIT) before anything is
     * allocated. 0 (default) = half the machine's physical memory. */
    size_t max_grid_bytes;
} pbdr_context_options;

/* Fills the first `size` bytes of *options with defaults and sets
 * options->size = size (see "ABI" above); pbdr_context_options_init passes
 * the caller's sizeof. */
PBDR_API void pbdr_context_options_init_size(pbdr_context_options *options, size_t size);
#define pbdr_context_options_init(options) pbdr_context_options_init_size((options), sizeof *(options))

/* Creates a context. options may be NULL for defaults. The caller owns *out
 * and releases it with pbdr_context_release. */
PBDR_API pbdr_status pbdr_context_create(const pbdr_context_options *options, pbdr_context **out);

/* Releases a context; every scene and image made with it must be released first. */
PBDR_API void pbdr_context_release(pbdr_context *ctx);

/* The message of the last failed call on this context ("" if none). The
 * string is owned by the context and valid until its next failing call. */
PBDR_API const char *pbdr_last_error(const pbdr_context *ctx);

/* -------------------------------------------------------------------- scene */

/* Frozen: an element of an array, it carries no size and never grows. */
typedef struct pbdr_define {
    const char *name;  /* a scene's $name */
    const char *value; /* its value, overriding the scene's <default> */
} pbdr_define;

typedef struct pbdr_scene_options {
    size_t size;                /* sizeof the caller's struct: set by pbdr_scene_options_init */
    const pbdr_define *defines; /* -D name=value substitutions; default none */
    size_t define_count;
} pbdr_scene_options;

/* Fills the first `size` bytes of *options with defaults and sets options->size. */
PBDR_API void pbdr_scene_options_init_size(pbdr_scene_options *options, size_t size);
#define pbdr_scene_options_init(options) pbdr_scene_options_init_size((options), sizeof *(options))

/* Loads a Mitsuba 3 XML scene file. Relative file names inside it are resolved
 * against the scene file's folder. options may be NULL. The caller owns *out. */
PBDR_API pbdr_status pbdr_scene_load_file(pbdr_context *ctx, const char *path, const pbdr_scene_options *options,
                                          pbdr_scene **out);

/* Loads a scene from an XML string; relative file names are resolved against
 * base_dir (NULL = current directory). The caller owns *out. */
PBDR_API pbdr_status pbdr_scene_load_string(pbdr_context *ctx, const char *xml, const char *base_dir,
                                            const pbdr_scene_options *options, pbdr_scene **out);

/* Releases a scene. */
PBDR_API void pbdr_scene_release(pbdr_scene *scene);

typedef struct pbdr_scene_info {
    size_t size;           /* set by the caller to sizeof (pbdr_scene_info) */
    size_t shapes, triangles, emitters, sensors, bsdfs;
    size_t memory_bytes;   /* geometry, textures and acceleration structure */
    int width, height;     /* film of sensor 0 */
    int spp;               /* sample_count of sensor 0 */
    int max_depth;         /* integrator max_depth (-1 = unbounded) */
    const char *integrator;/* e.g. "path"; owned by the scene */
} pbdr_scene_info;

/* Fills *info (up to info->size) with a summary of what was loaded;
 * PBDR_ERROR_INVALID_ARGUMENT if info->size is below sizeof(size_t). */
PBDR_API pbdr_status pbdr_scene_get_info(const pbdr_scene *scene, pbdr_scene_info *info);

/* Writes a multi-line, human-readable description of the loaded scene
 * (shapes, triangles, emitters, sensors, memory) into buf (truncated to size).
 * Returns the length the full text needs, like snprintf. */
PBDR_API size_t pbdr_scene_describe(const pbdr_scene *scene, char *buf, size_t size);

/* --------------------------------------------------------------- parameters */

/* What kind of data a differentiable parameter holds. */
typedef enum pbdr_param_kind {
    PBDR_PARAM_FLOAT,   /* one value */
    PBDR_PARAM_RGB,     /* three values */
    PBDR_PARAM_TEXTURE, /* height x width x 3 texels */
    PBDR_PARAM_GRID,    /* the stored voxels of a grid, brick by brick or dense
                           (pbdr_param_grid_layout; the extent x, y, z in shape) */
    PBDR_PARAM_ARRAY    /* a plain array, e.g. N x 3 vertex positions */
} pbdr_param_kind;

typedef struct pbdr_param_info {
    size_t size;               /* set by the caller to sizeof (pbdr_param_info) */
    const char *name;          /* Mitsuba 3 traverse() key; owned by the scene */
    pbdr_param_kind kind;
    size_t value_count;        /* number of floats (pbdr_param_size) */
    int shape[3];              /* logical shape (trailing zeros unused): textures
                                  {height, width, channels}, arrays {rows, columns},
                                  grids their extent {x, y, z} */
    size_t alias_count;        /* further keys reaching the same data */
    const char *const *aliases;
    /* NULL when the parameter has a derivative; otherwise why not (then
     * pbdr_param_enable_grad refuses it with PBDR_ERROR_UNSUPPORTED). The
     * parameter can still be written, e.g. to edit the scene. */
    const char *no_derivative;
} pbdr_param_info;

/* Number of differentiable parameters of the scene. */
PBDR_API size_t pbdr_scene_param_count(const pbdr_scene *scene);

/* Describes parameter `index` (0 .. count-1) up to out->size; strings are
 * owned by the scene. PBDR_ERROR_INVALID_ARGUMENT for an index out of range
 * or out->size below sizeof(size_t). */
PBDR_API pbdr_status pbdr_scene_param_info(const pbdr_scene *scene, size_t index, pbdr_param_info *out);

/* A handle to one parameter, owned by its scene (valid until the scene is
 * released; never freed by the caller). */
typedef struct pbdr_param pbdr_param;

/* Finds a parameter by key or alias; PBDR_ERROR_INVALID_ARGUMENT if absent. */
PBDR_API pbdr_status pbdr_scene_find_param(pbdr_context *ctx, pbdr_scene *scene, const char *name, pbdr_param **out);

/* The parameter at index (0 .. count-1), or NULL. */
PBDR_API pbdr_param *pbdr_scene_param(pbdr_scene *scene, size_t index);

/* Copy-free access to a parameter's values (size floats; grids: the stored
 * voxels, see pbdr_grid_layout; textures: rows of RGB texels). Writable: after
 * writing, call pbdr_param_changed. Owned by the scene. */
PBDR_API float *pbdr_param_data(pbdr_param *param);
PBDR_API size_t pbdr_param_size(const pbdr_param *param);
PBDR_API const char *pbdr_param_name(const pbdr_param *param);

/* Where the voxels of a PBDR_PARAM_GRID parameter are stored. A grid is
 * sparse: its extent is divided into bricks of brick_size^3 voxels, and only
 * bricks holding a voxel other than the background are stored, one after
 * the other in pbdr_param_data. Voxel (i, j, k) (index coordinates, inside
 * the extent [origin, origin + res)) with local coordinates
 * (x, y, z) = (i, j, k) - origin lies in brick
 *   b = brick_index[x / brick_size + bricks[0] * (y / brick_size + bricks[1] * (z / brick_size))]
 * (-1: not stored, the voxel is `background`), at float offset
 *   (b * brick_size^3 + x % brick_size + brick_size * (y % brick_size + brick_size * (z % brick_size)))
 *   * channels
 * of the data (and of the gradient). Voxels of a stored brick beyond the
 * extent are padding that no lookup reads. The set of stored bricks is
 * fixed when the scene is loaded.
 *
 * A dense grid (`dense` nonzero: every brick is stored) is laid out as one
 * array instead, without padding: voxel (x, y, z) at float offset
 *   ((z * res[1] + y) * res[0] + x) * channels,
 * i.e. a C-order (z, y, x[, channel]) array. Grids whose bricks all hold
 * data are dense when loaded (and after a coarse-to-fine upsampling);
 * pbdr_param_grid_make_dense converts any other. */
typedef struct pbdr_grid_layout {
    size_t size;               /* set by the caller to sizeof (pbdr_grid_layout) */
    int channels;              /* 1 or 3, interleaved */
    int brick_size;            /* voxels per brick side */
    int origin[3];             /* index coordinates of the extent's first voxel (x, y, z) */
    int res[3];                /* the extent in voxels (x, y, z) */
    int bricks[3];             /* bricks per axis, ceil(res / brick_size) */
    size_t brick_count;        /* stored bricks */
    const int32_t *brick_index;/* bricks[0] * bricks[1] * bricks[2] entries, x fastest:
                                  the stored brick's number, or -1; owned by the scene */
    float background[3];       /* the value of every voxel not stored (channels used) */
    /* Row-major 4x4 affine map from index coordinates to world space: voxel
     * (i, j, k)'s centre is at index_to_world * (i, j, k, 1) (for a Mitsuba
     * .vol grid of resolution R in its unit cube: to_world * scale(1 / R) *
     * translate(0.5)). */
    double index_to_world[16];
    int dense;                 /* the dense (z, y, x[, c]) layout above */
} pbdr_grid_layout;

/* Describes the storage of a grid parameter (up to out->size);
 * PBDR_ERROR_INVALID_ARGUMENT for a parameter of another kind. A caller
 * whose struct ends before `dense` (built against an older pbdr) cannot
 * read a dense grid: PBDR_ERROR_UNSUPPORTED for one. */
PBDR_API pbdr_status pbdr_param_grid_layout(pbdr_context *ctx, const pbdr_param *param, pbdr_grid_layout *out);

/* Stores every voxel of a grid parameter in the dense (z, y, x[, c]) layout
 * (pbdr_grid_layout), the voxels of empty bricks holding the background, so
 * that pbdr_param_data is a plain 3-D array. The data moves: earlier
 * pointers from pbdr_param_data (and pbdr_param_grad) are stale afterwards.
 * Call it before pbdr_param_enable_grad and before creating an optimiser
 * over the parameter (PBDR_ERROR_INVALID_ARGUMENT otherwise). No-op on a
 * dense grid. */
PBDR_API pbdr_status pbdr_param_grid_make_dense(pbdr_context *ctx, pbdr_param *param);

/* The float offset into pbdr_param_data (and pbdr_param_grad) of voxel
 * (i, j, k) (index coordinates) of a grid parameter, or -1 when that voxel
 * is not stored (outside the extent, or in an empty brick: it reads the
 * background). -1 also for a parameter of another kind. */
PBDR_API int64_t pbdr_param_grid_voxel_offset(const pbdr_param *param, int i, int j, int k);

/* Validates written values (finite, within the parameter's range) and marks
 * derived data (majorant grids, sampling tables) for rebuilding. A NaN or Inf
 * gives PBDR_ERROR_NUMERIC, a value out of range PBDR_ERROR_INVALID_ARGUMENT;
 * the parameter is then marked rejected, and pbdr_render and pbdr_adjoint
 * fail with PBDR_ERROR_NUMERIC until valid values are written and this call
 * succeeds. */
PBDR_API pbdr_status pbdr_param_changed(pbdr_context *ctx, pbdr_param *param);

/* Allocates the parameter's gradient buffer (zeroed); only enabled
 * parameters receive gradients. Idempotent. A parameter without a
 * derivative (pbdr_param_info.no_derivative) is refused with
 * PBDR_ERROR_UNSUPPORTED and a message naming it: no gradient pbdr returns
 * is a silent zero. */
PBDR_API pbdr_status pbdr_param_enable_grad(pbdr_context *ctx, pbdr_param *param);

/* The gradient buffer (same layout as the data), or NULL if not enabled.
 * Owned by the scene; accumulates over adjoint passes until zeroed. */
PBDR_API float *pbdr_param_grad(pbdr_param *param);

/* Lets the caller's buffer (pbdr_param_size floats, owned by the caller, e.g.
 * a fresh tensor for an autograd framework) stand in as the gradient buffer:
 * pbdr_param_grad returns it, zeroing and adjoint passes write into it, until
 * the next call; NULL goes back to pbdr's own buffer (as it was left). The
 * gradient must be enabled (PBDR_ERROR_INVALID_ARGUMENT otherwise); a
 * resampling of the grid (pbdr_param_grid_resample) also goes back. */
PBDR_API pbdr_status pbdr_param_set_grad_buffer(pbdr_context *ctx, pbdr_param *param, float *buffer);

/* Zeroes every enabled gradient of the scene. */
PBDR_API void pbdr_scene_zero_grad(pbdr_scene *scene);

/* ------------------------------------------------------------------- render */

/* Called from the rendering thread that finished a tile; done/total in tiles. */
typedef void (*pbdr_progress_fn)(void *user, size_t done, size_t total);

typedef struct pbdr_render_options {
    size_t size;         /* sizeof the caller's struct: set by pbdr_render_options_init */
    int sensor;          /* index of the sensor to render; default 0 */
    int spp;             /* samples per pixel; 0 (default) = the scene's sample_count */
    uint64_t seed;       /* default: the scene sampler's seed (0 if none) */
    int seed_set;        /* nonzero: use seed instead of the scene's */
    pbdr_progress_fn progress; /* default NULL */
    void *progress_user;
    /* A part of the samples: trace only samples [sample_first, sample_first +
     * sample_count) of the spp (sample_count 0, the default: all of them).
     * Each pixel is still divided by the filter weight of all spp samples, so
     * the images of disjoint ranges add up to the image of all spp samples
     * (up to float rounding): how processes share one view (pbdr_distributed_sum). */
    int sample_first;
    int sample_count;
} pbdr_render_options;

typedef struct pbdr_render_stats {
    size_t size;           /* set by the caller to sizeof (pbdr_render_stats) */
    double seconds;        /* wall time of the render */
    uint64_t samples;      /* camera samples traced */
    uint64_t rays;         /* closest-hit + occlusion queries */
} pbdr_render_stats;

/* Fills the first `size` bytes of *options with defaults and sets options->size. */
PBDR_API void pbdr_render_options_init_size(pbdr_render_options *options, size_t size);
#define pbdr_render_options_init(options) pbdr_render_options_init_size((options), sizeof *(options))

/* Renders one sensor of the scene into a new RGB image (caller owns *out).
 * The image is a pure function of (scene, spp, seed): bitwise identical for
 * any thread count. stats may be NULL. */
PBDR_API pbdr_status pbdr_render(pbdr_context *ctx, pbdr_scene *scene, const pbdr_render_options *options,
                                 pbdr_image **out, pbdr_render_stats *stats);

/* ------------------------------------------------------------------ adjoint */

typedef enum pbdr_loss_type {
    PBDR_LOSS_L2,     /* mean((I - T)^2) over pixels and channels (the default) */
    PBDR_LOSS_L1,     /* mean(|I - T|) */
    PBDR_LOSS_REL_L2  /* mean((I - T)^2 / (T^2 + 0.01)) */
} pbdr_loss_type;

/* Computes a loss between an RGB image and a target of the same size, and
 * (if grad is not NULL) its gradient d(loss)/d(image) as a new image owned by
 * the caller. The gradient is 0 where a pixel's value and the target's
 * differ by less than 2^-20 of their size: that is float rounding (e.g. a
 * sky seen at different spp), and it would cost an adjoint walk per sample. */
PBDR_API pbdr_status pbdr_loss(pbdr_context *ctx, pbdr_loss_type type, const pbdr_image *image,
                               const pbdr_image *target, double *value, pbdr_image **grad);

typedef enum pbdr_grad_method {
    PBDR_GRAD_PRB, /* Path Replay Backpropagation (Vicini et al. 2021; the default) */
    PBDR_GRAD_RB   /* Radiative Backpropagation (Nimier-David et al. 2020) */
} pbdr_grad_method;

/* How derivatives of the extinction of grids are estimated (homogeneous
 * media are differentiated exactly whichever is chosen). */
typedef enum pbdr_density_estimator {
    PBDR_DENSITY_POISSON,        /* -T * integral of d sigma_t along each delta-tracked segment, by the points
                                    of a Poisson process of rate max(mu, 4 / cell length), each weighted
                                    1 / rate; real collisions score d sigma_t / sigma_t */
    PBDR_DENSITY_NULL_COLLISION, /* differentiate the null-collision factors (mu - sigma_t) / mu */
    PBDR_DENSITY_DIFF_RATIO      /* differential ratio tracking (Nimier-David et al. 2022): the in-scattering
                                    term's distances drawn in proportion to the transmittance (ratio tracking
                                    with reservoir sampling, one point and one in-scattered estimate per path),
                                    MIS-combined with the real collisions' d sigma_t / sigma_t, whose variance
                                    is unbounded where sigma_t nears 0; the transmittance term as POISSON's.
                                    The default: the lowest whole-gradient error per unit time on the cloud
                                    (bench/README.md) */
} pbdr_density_estimator;

typedef struct pbdr_adjoint_options {
    size_t size;           /* sizeof the caller's struct: set by pbdr_adjoint_options_init */
    int sensor;            /* default 0 */
    int spp;               /* 0 (default): the scene's */
    uint64_t seed;         /* default 1; use a seed other than the forward render's */
    pbdr_grad_method method;
    pbdr_density_estimator density; /* default PBDR_DENSITY_DIFF_RATIO */
    int boundary;          /* default 1: add the boundary (edge-sampling) terms of
                              vertex positions when any mesh's gradient is enabled;
                              0: interior terms only (wrong at silhouettes and shadows) */
    int edge_spp;          /* boundary samples per pixel; 0 (default): spp */
    /* Replay only samples [sample_first, sample_first + sample_count) of the
     * spp (sample_count 0, the default: all). Paths depend on the global
     * sample index and the film's normalisation on all spp samples, so
     * passes over disjoint ranges add up to the pass over all of them. */
    int sample_first;
    int sample_count;
} pbdr_adjoint_options;

typedef struct pbdr_adjoint_stats {
    size_t size;           /* set by the caller to sizeof (pbdr_adjoint_stats) */
    double seconds;
    uint64_t rays;
    uint64_t nonfinite;    /* non-finite contributions (NaN/Inf derivative terms or
                              primal estimates) counted and dropped, so the
                              gradient stays finite; 0 in a healthy run, > 0 e.g.
                              where a majorant equals sigma_t (1 / (mu - sigma_t)) */
    double boundary_seconds; /* the part of seconds spent on boundary terms */
    uint64_t moving_dropped; /* vertex-position gradient parts of paths with long
                                chains of mirror or glass vertices that the
                                moving-geometry term's window of vertices could
                                not pull back, shadow-edge terms at a moving
                                shading point seen through a moving mirror or
                                glass vertex, and path vertices seen from the
                                camera only through mirrors or glass where a
                                point-like or directional light's hard shadow
                                has no boundary term yet (0 unless such
                                chains occur) */
} pbdr_adjoint_stats;

/* Fills the first `size` bytes of *options with defaults and sets options->size. */
PBDR_API void pbdr_adjoint_options_init_size(pbdr_adjoint_options *options, size_t size);
#define pbdr_adjoint_options_init(options) pbdr_adjoint_options_init_size((options), sizeof *(options))

/* Back-propagates an image gradient d(loss)/d(image) (the sensor's size,
 * RGB) through the renderer, adding d(loss)/d(theta) into the gradient of
 * every enabled parameter. Memory is independent of spp and path depth. */
PBDR_API pbdr_status pbdr_adjoint(pbdr_context *ctx, pbdr_scene *scene, const pbdr_adjoint_options *options,
                                  const pbdr_image *dloss_dimage, pbdr_adjoint_stats *stats);

/* One gradient step of a sensor, in fewer walks than pbdr_render +
 * pbdr_loss + pbdr_adjoint: renders it (options->spp, options->seed), takes
 * the loss against target, and adds weight times the loss's gradient into
 * the enabled parameters' gradients. With PRB the adjoint replays the
 * render's own paths, each sample carrying d(loss)/d(image) at the image
 * without that sample: the L2 gradient stays unbiased (the leave-one-out
 * image is independent of the sample's path), and a step walks each path
 * twice, not three times. This keeps 12 bytes per sample for the duration of
 * the call (up to 1 GiB; beyond it, below 2 spp, with RB and for a part of
 * the samples (sample_count > 0), whose image is not the view's, the adjoint
 * walks paths of a seed of its own, as pbdr_adjoint would). *loss_value (may be
 * NULL) gets weight times the loss, *image (may be NULL) the render (the
 * caller releases it). */
PBDR_API pbdr_status pbdr_grad_step(pbdr_context *ctx, pbdr_scene *scene, const pbdr_adjoint_options *options,
                                    pbdr_loss_type loss, const pbdr_image *target, float weight, double *loss_value,
                                    pbdr_image **image, pbdr_adjoint_stats *stats);

/* ---------------------------------------------------------------- optimiser */

typedef struct pbdr_optimizer pbdr_optimizer;

/* How the optimiser steps density grids (grid parameters with values in
 * [0, inf)): on sigma itself, or on theta with sigma = exp(theta) or
 * log(1 + exp(theta)). Adam's moments and steps are then in theta, and the
 * gradient pbdr_adjoint adds, d loss / d sigma, is multiplied by d sigma /
 * d theta (sigma, or 1 - exp(-sigma)), which cancels the 1 / sigma that makes
 * the density gradient of nearly empty voxels heavy-tailed. The mapped values
 * stay at or above 1e-4 of the parameter's range (its largest initial value,
 * at least 1): empty voxels start there. */
typedef enum pbdr_param_map {
    PBDR_MAP_LINEAR = 0,
    PBDR_MAP_LOG = 1,
    PBDR_MAP_SOFTPLUS = 2
} pbdr_param_map;

typedef struct pbdr_optimizer_options {
    size_t size; /* sizeof the caller's struct: set by pbdr_optimizer_options_init */
    float lr;   /* Adam's step relative to each parameter's range (hi - lo, or its
                   largest initial magnitude when unbounded); 0 (default): 0.02. With
                   PBDR_MAP_LOG a density grid's step is lr in theta (a relative change of
                   about lr), with PBDR_MAP_SOFTPLUS lr times its range */
    int distributed; /* nonzero: pbdr_optimizer_step first sums the gradients over
                        the MPI processes (see "distributed" below); default 0 */
    pbdr_param_map map; /* density grids' parameterisation; default PBDR_MAP_LINEAR */
    /* Regularisers on every grid parameter, added to the loss by
     * pbdr_optimizer_step (their gradients go into the parameters' before the
     * step), each an integral over the grid taken as the unit cube so that a
     * weight means the same at any resolution: tv the total variation
     * (anisotropic, smoothed), laplacian the smoothness energy
     * int |grad sigma|^2 (its gradient is the Laplacian), sparsity the L1
     * norm int |sigma| (for a density, its mass: empty space stays empty).
     * Default 0: off. */
    float tv, laplacian, sparsity;
} pbdr_optimizer_options;

/* Fills the first `size` bytes of *options with defaults and sets options->size. */
PBDR_API void pbdr_optimizer_options_init_size(pbdr_optimizer_options *options, size_t size);
#define pbdr_optimizer_options_init(options) pbdr_optimizer_options_init_size((options), sizeof *(options))

/* Creates an Adam optimiser over parameters whose gradients are enabled.
 * options may be NULL for defaults. The caller owns *out. */
PBDR_API pbdr_status pbdr_optimizer_create(pbdr_context *ctx, pbdr_param *const *params, size_t count,
                                           const pbdr_optimizer_options *options, pbdr_optimizer **out);

/* One Adam step from the parameters' current gradients (plus the
 * regularisers' of the options), in place, within each parameter's bounds
 * (densities >= 0, albedos in [0, 1]). A NaN or Inf
 * in a gradient or a value gives PBDR_ERROR_NUMERIC before anything (values,
 * moments, step count) changes. A distributed optimiser's step is
 * collective: the gradients are first replaced by their sum over the
 * processes, so every process takes the same step. */
PBDR_API pbdr_status pbdr_optimizer_step(pbdr_context *ctx, pbdr_optimizer *opt);

/* Multiplies every parameter's learning rate in the following steps by
 * scale (> 0; 1 at creation), e.g. a decay over the last iterations, which
 * shrinks the random walk the gradient's noise makes of the final steps. */
PBDR_API pbdr_status pbdr_optimizer_set_lr_scale(pbdr_context *ctx, pbdr_optimizer *opt, float scale);

PBDR_API void pbdr_optimizer_release(pbdr_optimizer *opt);

/* Resamples a grid parameter to res (x, y, z) voxels over the same box, each
 * new voxel a trilinear sample of the current grid (a coarse-to-fine
 * schedule's upsampling step). The new grid is dense; the data moves (earlier
 * pbdr_param_data / pbdr_param_grad pointers are stale); an enabled gradient
 * is reallocated, zeroed. opt (may be NULL) is an optimiser over the
 * parameter whose Adam moments are resampled alike; an optimiser over it not
 * passed here refuses its next step. */
PBDR_API pbdr_status pbdr_param_grid_resample(pbdr_context *ctx, pbdr_scene *scene, pbdr_param *param,
                                              const int res[3], pbdr_optimizer *opt);

/* The same, storing only the bricks (8^3 voxels) the scene needs: where a
 * new voxel's density exceeds refine times the grid's largest, or where the
 * Adam moments of opt (if given) say the loss falls as the density grows,
 * and the bricks around those; the others read the background (0), take no
 * gradient and cost no memory. refine in [0, 1) (0: every brick, as
 * pbdr_param_grid_resample). *bricks_kept (may be NULL) receives the stored
 * bricks (pbdr_grid_layout tells them apart). */
PBDR_API pbdr_status pbdr_param_grid_resample_refined(pbdr_context *ctx, pbdr_scene *scene, pbdr_param *param,
                                                      const int res[3], float refine, pbdr_optimizer *opt,
                                                      size_t *bricks_kept);

/* -------------------------------------------------------------- distributed */

/* An optimisation shared by MPI processes (builds configured with
 * -Dmpi=enabled; started by mpirun): every process loads the scene, renders
 * and back-propagates its share of the views, or of a view's samples
 * (sample_first / sample_count of the render and adjoint options), and a
 * distributed optimiser sums the gradients before the identical step on
 * every process. Paths depend on the global sample index only, so K
 * processes compute the estimator of one, up to float rounding. Without MPI,
 * or when not started by a launcher, the process is rank 0 of 1 and the
 * calls below cost nothing. The collective calls go through MPI_COMM_WORLD:
 * every process makes them in the same order. */

/* Initialises MPI if an MPI launcher started this process and MPI is not
 * initialised yet (a program may call MPI_Init itself instead), and writes
 * this process's rank and the process count (either may be NULL). argc and
 * argv are main's (may be NULL). */
PBDR_API pbdr_status pbdr_distributed_init(pbdr_context *ctx, int *argc, char ***argv, int *rank, int *size);

/* Finalises MPI if pbdr_distributed_init initialised it (PBDR_ERROR_INTERNAL
 * with MPI's message if that fails). */
PBDR_API pbdr_status pbdr_distributed_finalize(pbdr_context *ctx);

/* Collective: replaces data[0 .. count-1] by its sum over the processes, on
 * every process (in pieces below 2 GiB): e.g. the images of a view's sample
 * ranges into the view's image. */
PBDR_API pbdr_status pbdr_distributed_sum(pbdr_context *ctx, float *data, size_t count);

/* Collective: PBDR_OK if status is PBDR_OK on every process; otherwise, on
 * every process, the status of the lowest failing rank with its message
 * (pbdr_last_error). Call it before the next collective call, so that a
 * failure on one process ends the loop on all of them. */
PBDR_API pbdr_status pbdr_distributed_agree(pbdr_context *ctx, pbdr_status status);

/* -------------------------------------------------------------------- image */

/* Creates a zeroed width x height image with the given channel count (1..4). */
PBDR_API pbdr_status pbdr_image_create(pbdr_context *ctx, int width, int height, int channels, pbdr_image **out);

/* Reads an EXR (linear float) or PNG (8/16-bit, converted to linear from
 * sRGB) file into a new image owned by the caller. */
PBDR_API pbdr_status pbdr_image_read(pbdr_context *ctx, const char *path, pbdr_image **out);

/* Writes an image: .exr as float32 RGB(A), .png as an 8-bit sRGB preview.
 * The file is written under a temporary name and renamed, so a failure never
 * leaves a partial file behind. */
PBDR_API pbdr_status pbdr_image_write(pbdr_context *ctx, const pbdr_image *image, const char *path);

PBDR_API int pbdr_image_width(const pbdr_image *image);
PBDR_API int pbdr_image_height(const pbdr_image *image);
PBDR_API int pbdr_image_channels(const pbdr_image *image);

/* Pixel data: row-major from the top row, channels interleaved. Owned by the
 * image, writable, valid until the image is released. */
PBDR_API float *pbdr_image_data(pbdr_image *image);

/* Releases an image. */
PBDR_API void pbdr_image_release(pbdr_image *image);

#ifdef __cplusplus
}
#endif
#endif /* PBDR_H */

/* What `pbdr grad` reads and writes: parameter names resolved against the
 * scene's registry, the target image, the output folder, and the results:
 * OUTDIR/grad.json plus one file per array-like parameter (grids as .vdb
 * with the parameter grid's topology, textures as float32 RGB .exr, other
 * arrays as NumPy .npy). Every file goes through atomic_file; grad.json is
 * written last, so its presence means the whole set is complete. */
#ifndef PBDR_ADJOINT_GRAD_IO_H
#define PBDR_ADJOINT_GRAD_IO_H

#include <stddef.h>
#include <stdint.h>

#include "core/image.h"
#include "core/params.h"
#include "transport/scene.h"

/* The gradient of one parameter. Either grad holds all p->size derivatives
 * (the adjoint methods), or values holds count derivatives (finite
 * differences) at indices (NULL: entries 0 .. count-1, for float and rgb). */
typedef struct grad_result {
    const char *name;        /* the key the user gave: the JSON key and the file's stem */
    const param *p;
    const float *grad;
    const size_t *indices;
    const double *values;
    size_t count;
    int one_sided;           /* finite differences: some entry used a one-sided difference */
} grad_result;

/* The run as grad.json reports it. */
typedef struct grad_summary {
    double loss;
    const char *loss_name;   /* "l2", "l1", "rel_l2" */
    int spp;
    uint64_t seed;           /* of the primal render (the adjoint pass uses seed + 1) */
    const char *method;      /* "prb", "rb", "fd" */
    const char *density;     /* "null", "drt" */
    double fd_step;          /* --fd-step, or 0 for the default rule (method fd) */
    uint64_t nonfinite_dropped;
    double seconds;
} grad_summary;

/* Finds each name (key or alias) in the registry. An unknown name fails with
 * a message listing the closest names (all of them when the scene has few);
 * a parameter named twice fails too. */
pbdr_status grad_resolve_params(pbdr_context *ctx, const pbdr_scene *sc, const char *const *names, size_t n,
                                param **out);

/* Reads a target image (EXR linear; PNG decoded from sRGB) that must be
 * width x height with at least 3 channels; errors name the file. */
pbdr_status grad_read_target(pbdr_context *ctx, const char *path, int width, int height, image *out);

/* Creates the output folder if missing (one level) and checks it is a
 * writable folder. */
pbdr_status grad_prepare_outdir(pbdr_context *ctx, const char *outdir);

/* Per-channel sums of a result's derivatives (3 channels for rgb, textures,
 * 3-channel grids and N x 3 arrays, else 1); grids sum the voxels of their
 * extent, as the .vdb file stores them. Returns the channel count. */
int grad_channel_sums(const grad_result *r, double sums[3]);

/* Removes an old OUTDIR/grad.json, writes the per-parameter files, then
 * grad.json. On failure the files this call wrote are removed again and no
 * grad.json is left. Fails (PBDR_ERROR_NUMERIC) on a non-finite number. */
pbdr_status grad_write_outputs(pbdr_context *ctx, const char *outdir, const grad_result *results, size_t n,
                               const grad_summary *summary);

/* Writes n float32 values as a NumPy .npy (version 1.0, little-endian) file
 * of the given shape (rank dimensions), through a temporary file that is
 * read back (header and every value, bit for bit) before it is renamed. */
pbdr_status write_npy(pbdr_context *ctx, const char *path, const float *data, size_t n, const size_t *shape,
                      int rank);

#endif

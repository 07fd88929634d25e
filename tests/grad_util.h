/* Fixtures shared by the gradient tests (tests/grad_util.c). */
#ifndef PBDR_TESTS_GRAD_UTIL_H
#define PBDR_TESTS_GRAD_UTIL_H

#include <stdint.h>

#include "adjoint/adjoint.h"
#include "core/image.h"
#include "core/params.h"
#include "transport/scene.h"

/* Loads a scene from XML, files resolved in the test's temporary folder. */
pbdr_scene *grad_load_scene(pbdr_context *ctx, const char *xml);

/* Renders sensor 0 at spp with a fixed seed (majorants prepared first). */
image grad_render(pbdr_context *ctx, pbdr_scene *sc, int spp, uint64_t seed);

/* Sum over pixels and channels of a * b. */
double image_dot(const image *a, const image *b);

/* A fixed pixel weighting: the L2 loss's image gradient 2 (I - T) / N of a
 * render at spp against target. */
image grad_weighting(pbdr_context *ctx, pbdr_scene *sc, const image *target, int spp);

/* A hand-built weighting: c[k] / N on channel k of every pixel, so that G
 * is the derivative of the channel-weighted image mean. */
image grad_mean_weighting(pbdr_context *ctx, const pbdr_scene *sc, double c0, double c1, double c2);

/* The parameter of that name (the test stops if there is none). */
param *grad_param(pbdr_scene *sc, const char *name);

/* ---- gradient checks: G = sum_p w_p dI_p / dtheta for a fixed pixel
 * weighting w, estimated by the adjoint pass and by central differences
 * with common random numbers (the same seed at theta + h and theta - h),
 * each a mean over independent seeds with its standard error. */

typedef struct grad_estimate {
    double mean, sem;   /* mean over seeds and its standard error */
    double seconds;     /* wall time of the estimate */
    uint64_t nonfinite; /* non-finite contributions the adjoint dropped */
} grad_estimate;

/* Entries of a parameter moved together: G of the set is the sum of the
 * entries' gradients (the chain rule of theta_i = theta_i0 + s). */
typedef struct grad_entries {
    const size_t *index;
    size_t count;
} grad_entries;

/* The seed count a check draws: seeds times $PBDR_TEST_SEED_MULT, a quarter
 * of it (at least 6) in the sanitized run. */
int grad_seed_count(int seeds);

/* Seconds on CLOCK_MONOTONIC. */
double grad_seconds_now(void);

/* Mean, standard error (from the sums s and s2 of n values) and the wall
 * time since t0 (grad_seconds_now). */
void grad_estimate_finish(grad_estimate *g, double s, double s2, int n, double t0);

/* The adjoint estimate over `seeds` passes of spp samples (seeds seed0, seed0 + 1, ...). */
grad_estimate grad_adjoint(pbdr_context *ctx, pbdr_scene *sc, param *p, grad_entries e, const image *w, int spp,
                           int seeds, uint64_t seed0, pbdr_grad_method method, pbdr_density_estimator density);

/* Central differences moving every entry by +-h, `seeds` pairs of renders. */
grad_estimate grad_fd(pbdr_context *ctx, pbdr_scene *sc, param *p, grad_entries e, float h, const image *w, int spp,
                      int seeds, uint64_t seed0);

/* The same along a velocity field: entry e.index[k] moves by s weight[k]
 * (G is the weighted sum of the entries' gradients), the adjoint with the
 * other options of `base` (its seed replaced). */
grad_estimate grad_adjoint_along(pbdr_context *ctx, pbdr_scene *sc, param *p, grad_entries e, const float *weight,
                                 const image *w, adjoint_options base, int seeds, uint64_t seed0);
grad_estimate grad_fd_along(pbdr_context *ctx, pbdr_scene *sc, param *p, grad_entries e, const float *weight, float h,
                            const image *w, int spp, int seeds, uint64_t seed0);

/* Checks that a agrees with the reference b: |a - b| <= tol with tol = 4
 * sqrt(sa^2 + sb^2) + slack |b|, and that the check could fail: tol is at
 * most max_rel |b| (both estimators' noise is bounded; the relative
 * tolerance is printed). Compare two methods on independent seeds. In the
 * sanitized run the estimates draw a quarter of the seeds (at least 6) and
 * max_rel is doubled: that run looks for memory errors, the release run
 * holds the stated tolerances. */
void grad_check(const char *what, const char *aname, grad_estimate a, const char *bname, grad_estimate b,
                double slack, double max_rel);

/* Writes test_tmpdir()/name: a res^3 .vol grid whose voxel (x, y, z) holds f. */
void grad_write_vol(pbdr_context *ctx, const char *name, int res, double (*f)(int, int, int));

/* Writes test_tmpdir()/name: a 3-channel res^3 .vol grid whose voxel
 * (x, y, z) holds f + 0.1 c in channel c. */
void grad_write_vol3(pbdr_context *ctx, const char *name, int res, double (*f)(int, int, int));

/* The rectangle's unit quad as a PLY mesh (corners (-1,-1,0), (1,-1,0),
 * (1,1,0), (-1,1,0); triangles 0 1 2 and 0 2 3, facing +z) with the mesh
 * attributes vertex_color (the colours given), vertex_weight, face_color
 * and face_weight (the values below), at test_tmpdir()/name. */
extern const float grad_quad_vertex_color[4][3], grad_quad_vertex_weight[4], grad_quad_face_color[2][3],
    grad_quad_face_weight[2];
void grad_write_attribute_quad(const char *name, const float vertex_color[4][3]);

#endif

/* Boundary terms of vertex-position derivatives, by edge sampling (Li et
 * al. 2018): what the interior terms of PRB cannot see, because the
 * integrand jumps across an edge that moves (Reynolds transport theorem;
 * course eq. 14-16 for primary visibility, eq. 20-22 for shadows). */
#ifndef PBDR_ADJOINT_BOUNDARY_H
#define PBDR_ADJOINT_BOUNDARY_H

#include "adjoint.h"
#include "film_adjoint.h"

typedef struct boundary_stats {
    double seconds;
    uint64_t rays;
    uint64_t nonfinite;
    uint64_t primary_samples, shadow_samples, delta_samples; /* delta: point and directional lights */
    uint64_t dropped;    /* shadow terms' shading-point motion behind a moving Dirac chain, left out */
} boundary_stats;

/* Adds the primary-visibility terms (the camera's, and the camera's
 * mirrored in each planar mirror) and the shadow terms (at every surface
 * vertex and medium collision of a path; the hard shadows of point-like
 * and directional lights where the camera sees them, straight or in a
 * planar mirror, and where path vertices and collisions connect to them)
 * into
 * the gradients of every mesh whose vertex_positions gradient is enabled.
 * fa: the interior pass's film adjoint (its weight sums normalise both).
 * [first, first + count) of the interior pass's fa->spp samples: the same
 * share of the boundary samples is taken, so passes over disjoint ranges
 * add up to the pass over all (distributed optimisation). */
pbdr_status boundary_render(pbdr_context *ctx, const pbdr_scene *sc, const adjoint_options *opt,
                            const film_adjoint *fa, int first, int count, boundary_stats *stats);

#endif

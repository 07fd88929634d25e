/* Regularisers on a grid's values, for reconstruction: total variation and
 * the Laplacian's smoothness energy (both over the differences of
 * neighbouring voxels) and an L1 sparsity prior, with their gradients.
 *
 * The grid is taken to span the unit cube, voxel spacing h_a = 1 / res_a
 * along axis a and voxel volume V = h_0 h_1 h_2, so that each term
 * approximates an integral and a weight means the same at every resolution
 * of a coarse-to-fine schedule (an image loss's gradient per voxel shrinks
 * with the voxel's volume too):
 *
 *   tv        = V sum_v sum_a (sqrt((D_a x_v / h_a)^2 + eps^2) - eps)   ~ int |grad x|_1  (anisotropic TV,
 *                                                                        Charbonnier-smoothed at slope eps)
 *   laplacian = V sum_v sum_a (D_a x_v / h_a)^2                         ~ int |grad x|^2  (its gradient is
 *                                                                        -2 V times the discrete Laplacian)
 *   sparsity  = V sum_v |x_v|                                           ~ int |x|         (the mass, for densities)
 *
 * with D_a x_v = x_{v + e_a} - x_v over the pairs of neighbours inside the
 * extent. Every channel is regularised on its own. Voxels of empty bricks
 * hold the background value: they count in the sums but receive no
 * gradient (there is no storage for it). */
#ifndef PBDR_MEDIA_GRID_REG_H
#define PBDR_MEDIA_GRID_REG_H

#include "grid.h"

typedef struct grid_reg_weights {
    float tv, laplacian, sparsity; /* 0: the term is off */
    float tv_eps;                  /* the TV's smoothing slope (values per unit length); > 0 when tv is on */
} grid_reg_weights;

/* The weighted sum of the regularisers of the values `values` (laid out as
 * g's brick data) over g's voxels; when grad is not NULL, adds its gradient
 * with respect to each stored value into grad (the same layout). */
double grid_regularize(const grid *g, const float *values, const grid_reg_weights *w, float *grad);

#endif

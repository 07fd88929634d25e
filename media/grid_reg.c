/* Total variation, Laplacian smoothness and L1 sparsity on grids (see grid_reg.h). */
#include "grid_reg.h"

#include <math.h>

/* Voxel (i, j, k) (local to the extent) channel c: its value and its offset
 * into the values (-1 for the background of an empty brick). */
static inline float voxel_value(const grid *g, const float *values, int i, int j, int k, int c, int64_t *off)
{
    *off = grid_voxel_offset(g, g->origin[0] + i, g->origin[1] + j, g->origin[2] + k);
    return *off >= 0 ? values[*off + c] : g->background[c];
}

double grid_regularize(const grid *g, const float *values, const grid_reg_weights *w, float *grad)
{
    if (!(w->tv > 0.f) && !(w->laplacian > 0.f) && !(w->sparsity > 0.f))
        return 0.0;
    double h[3], volume = 1.0;
    for (int a = 0; a < 3; a++) {
        h[a] = 1.0 / g->res[a];
        volume *= h[a];
    }
    const double eps = w->tv_eps > 0.f ? w->tv_eps : 1.0;
    double total = 0;
    for (int c = 0; c < g->channels; c++)
        for (int k = 0; k < g->res[2]; k++)
            for (int j = 0; j < g->res[1]; j++)
                for (int i = 0; i < g->res[0]; i++) {
                    int64_t off;
                    double x = voxel_value(g, values, i, j, k, c, &off), dx = 0;
                    if (w->sparsity > 0.f) {
                        total += w->sparsity * volume * fabs(x);
                        dx += w->sparsity * volume * (x > 0 ? 1.0 : x < 0 ? -1.0 : 0.0);
                    }
                    if (w->tv > 0.f || w->laplacian > 0.f) {
                        const int at[3] = {i, j, k};
                        for (int a = 0; a < 3; a++) {
                            if (at[a] + 1 >= g->res[a])
                                continue;
                            int64_t noff;
                            double y = voxel_value(g, values, i + (a == 0), j + (a == 1), k + (a == 2), c, &noff);
                            double s = (y - x) / h[a], dd = 0; /* d term / d (y - x) */
                            if (w->tv > 0.f) {
                                double r = sqrt(s * s + eps * eps);
                                total += w->tv * volume * (r - eps);
                                dd += w->tv * volume * s / (r * h[a]);
                            }
                            if (w->laplacian > 0.f) {
                                total += w->laplacian * volume * s * s;
                                dd += w->laplacian * volume * 2.0 * s / h[a];
                            }
                            if (grad && noff >= 0)
                                grad[noff + c] += (float)dd;
                            dx -= dd;
                        }
                    }
                    if (grad && off >= 0)
                        grad[off + c] += (float)dx;
                }
    return total;
}

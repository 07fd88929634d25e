/* The adjoint of the film: how much of d(loss)/d(image) a sample at a film
 * position carries. The film normalises each pixel by its accumulated filter
 * weight W_p, so a sample's adjoint radiance is sum_p w_p(sample) / W_p *
 * dloss/dI_p (the interior pass), and a point of a boundary integral over
 * the film carries spp times that (W_p / spp estimates the filter's
 * integral over the sampled area). */
#ifndef PBDR_ADJOINT_FILM_ADJOINT_H
#define PBDR_ADJOINT_FILM_ADJOINT_H

#include "adjoint.h"
#include "core/image.h"
#include "transport/render.h"

typedef struct film_adjoint {
    const sensor *s;
    film_layout lay;
    const image *dI;     /* d loss / d image over the crop window */
    float *weight_sum;   /* accumulated filter weight per crop pixel of the spp samples */
    int spp;
} film_adjoint;

/* Computes the weight sums of the interior pass's spp samples per pixel
 * (their film positions are the first two numbers of each path's seed). */
pbdr_status film_adjoint_init(pbdr_context *ctx, film_adjoint *fa, const sensor *s, const image *dI, int spp,
                              uint64_t seed);
void film_adjoint_free(film_adjoint *fa);

/* sum_p w_p(fx, fy) / W_p * dloss/dI_p. */
vec3 film_adjoint_at(const film_adjoint *fa, float fx, float fy);

/* The same for a sample of radiance L whose image was rendered with it
 * (adjoint_reuse): dloss/dI_p taken at the image without the sample,
 * (W_p I_p - w_p L) / (W_p - w_p). A pixel no other sample reaches
 * contributes 0. */
vec3 film_adjoint_leave_one_out(const film_adjoint *fa, const adjoint_reuse *ru, float fx, float fy, vec3 L);

#endif

/* The primal renderer and the film's geometry, shared with the adjoint pass. */
#ifndef PBDR_TRANSPORT_RENDER_H
#define PBDR_TRANSPORT_RENDER_H

#include <math.h>
#include <stdint.h>

#include "scene.h"

/* Which film pixels get camera samples and how they are cut into tiles. */
typedef struct film_layout {
    int border;                  /* pixels a sample's filter reaches beyond its own */
    int sample_x0, sample_y0;    /* first sampled pixel (film coordinates) */
    int sample_w, sample_h;      /* the crop window, grown by border when sample_border */
    int tiles_x, tiles_y;
} film_layout;

void film_layout_init(const sensor *s, film_layout *lay);
void film_tile_bounds(const film_layout *lay, size_t tile, int *x0, int *y0, int *x1, int *y1);

/* The pixel number that seeds a pixel's paths (independent of the crop). */
uint64_t film_pixel_index(const sensor *s, int px, int py);

/* A sample's film position in pixel p from a uniform number u in [0, 1):
 * p + u rounds up to p + 1 for u close to 1 once p >= 2^24 * (1 - u), which
 * would put the sample in the next pixel (and past a tile's film block), so
 * the sum is kept below p + 1. */
static inline float film_sample_position(int p, float u)
{
    float x = (float)p + u, limit = nextafterf((float)(p + 1), (float)p);
    return x < limit ? x : limit;
}

/* Filter weights of a sample at film coordinate pos along one axis: writes up
 * to 2 * border + 2 weights for consecutive pixels from *first; returns the count. */
int film_filter_weights(const sensor *s, float pos, int border, int *first, float *w);

/* The crop pixels (indices y * crop_w + x) the filter of a sample at film
 * position (fx, fy) reaches, and their weights: at most 16 x 16. */
int film_crop_footprint(const sensor *s, int border, float fx, float fy, size_t *pix, float *w);

/* Each crop pixel's filter weight accumulated over the film positions of
 * samples 0 .. spp-1 (the first two numbers of every path), computed without
 * tracing in a fixed order (deterministic); crop_w x crop_h floats, caller
 * frees; NULL when out of memory. */
float *film_weight_sums(const sensor *s, const film_layout *lay, int spp, uint64_t seed);

/* Checks a sample range of pbdr_render_options / adjoint_options against spp
 * and resolves it: count 0 (with first 0) is all spp samples. */
pbdr_status film_sample_range(pbdr_context *ctx, int spp, int first, int count, int *out_first, int *out_count);

/* Renders a sensor into a linear RGB image (the crop window). */
pbdr_status render_image(pbdr_context *ctx, const pbdr_scene *sc, const pbdr_render_options *opt,
                         image *out, pbdr_render_stats *stats);

/* Every camera sample's radiance estimate, kept by a render so that the
 * adjoint pass of the same seed need not walk its paths a first time
 * (adjoint_options.reuse). 12 bytes per sample: the pass that keeps them
 * costs memory in proportion to spp, unlike the rest of the adjoint. */
typedef struct sample_store {
    int sensor, spp, first, count; /* the samples [first, first + count) of spp */
    uint64_t seed;
    int x0, y0, w, h;              /* the sampled pixels (film_layout's window) */
    float *L;                      /* 3 floats per sample, pixel-major then sample; NaN where the
                                      estimate was not finite (the film dropped it) */
} sample_store;

/* The bytes a store of count samples per pixel of the sensor takes. */
double sample_store_bytes(const sensor *s, int count);
void sample_store_free(sample_store *st);
static inline const float *sample_store_at(const sample_store *st, int px, int py, int k)
{
    return st->L + 3 * (((size_t)(py - st->y0) * (size_t)st->w + (size_t)(px - st->x0)) * (size_t)st->count +
                        (size_t)(k - st->first));
}

/* render_image that also fills *keep (NULL: keeps nothing). */
pbdr_status render_image_keep(pbdr_context *ctx, const pbdr_scene *sc, const pbdr_render_options *opt,
                              image *out, pbdr_render_stats *stats, sample_store *keep);

#endif

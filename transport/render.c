/* The primal renderer: tiles over the film, each pixel's samples traced by
 * the path walker and splatted through the reconstruction filter.
 *
 * Determinism: each tile accumulates into its own block (the tile plus the
 * filter's border); blocks are added into the film in tile order after all
 * tiles finished. Together with per-path seeds this makes the image bitwise
 * identical for any thread count. */
#include <math.h>
#include <stdatomic.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "camera.h"
#include "core/parallel.h"
#include "path.h"
#include "render.h"

#define TILE_SIZE 16
#define BLOCK_CHANNELS 5 /* r, g, b, alpha, filter weight */

typedef struct render_job {
    const pbdr_scene *sc;
    const sensor *s;
    film_layout lay;
    int spp;
    int first, count;         /* the samples [first, first + count) of spp are traced */
    uint64_t seed;
    float **blocks;           /* per tile: (tile + 2 border)^2 * BLOCK_CHANNELS floats */
    path_counters *counters;  /* per thread */
    atomic_size_t tiles_done;
    pbdr_progress_fn progress;
    void *progress_user;
    sample_store *keep;       /* NULL, or where each sample's radiance goes */
} render_job;

void film_layout_init(const sensor *s, film_layout *lay)
{
    lay->border = (int)ceilf(s->filter_radius - 0.5f);
    if (lay->border < 0)
        lay->border = 0;
    int extra = s->sample_border ? lay->border : 0;
    lay->sample_x0 = s->crop_x - extra;
    lay->sample_y0 = s->crop_y - extra;
    lay->sample_w = s->crop_w + 2 * extra;
    lay->sample_h = s->crop_h + 2 * extra;
    lay->tiles_x = (lay->sample_w + TILE_SIZE - 1) / TILE_SIZE;
    lay->tiles_y = (lay->sample_h + TILE_SIZE - 1) / TILE_SIZE;
}

void film_tile_bounds(const film_layout *lay, size_t tile, int *x0, int *y0, int *x1, int *y1)
{
    int tx = (int)(tile % (size_t)lay->tiles_x), ty = (int)(tile / (size_t)lay->tiles_x);
    *x0 = lay->sample_x0 + tx * TILE_SIZE;
    *y0 = lay->sample_y0 + ty * TILE_SIZE;
    *x1 = *x0 + TILE_SIZE;
    *y1 = *y0 + TILE_SIZE;
    if (*x1 > lay->sample_x0 + lay->sample_w)
        *x1 = lay->sample_x0 + lay->sample_w;
    if (*y1 > lay->sample_y0 + lay->sample_h)
        *y1 = lay->sample_y0 + lay->sample_h;
}

uint64_t film_pixel_index(const sensor *s, int px, int py)
{
    /* Index over the whole film (plus a generous margin for sample_border) so
     * a pixel's paths do not depend on the crop window. */
    int margin = 64;
    return (uint64_t)(py + margin) * (uint64_t)(s->width + 2 * margin) + (uint64_t)(px + margin);
}

int film_filter_weights(const sensor *s, float pos, int border, int *first, float *w)
{
    /* Pixel i (centre i + 0.5) receives filter(i + 0.5 - pos) when |.| < radius. */
    int lo = (int)ceilf(pos - 0.5f - s->filter_radius);
    int n = 0;
    for (int i = lo; i <= lo + 2 * border + 1; i++) {
        float x = (float)i + 0.5f - pos;
        if (x <= -s->filter_radius || x > s->filter_radius)
            continue;
        if (n == 0)
            *first = i;
        w[n++] = filter_eval_1d(s, x);
    }
    return n;
}

int film_crop_footprint(const sensor *s, int border, float fx, float fy, size_t *pix, float *w)
{
    float wx[16], wy[16];
    int x0 = 0, y0 = 0, n = 0; /* set when a weight is nonzero */
    int nx = film_filter_weights(s, fx, border, &x0, wx);
    int ny = film_filter_weights(s, fy, border, &y0, wy);
    for (int j = 0; j < ny; j++) {
        int y = y0 + j - s->crop_y;
        if (y < 0 || y >= s->crop_h)
            continue;
        for (int i = 0; i < nx; i++) {
            int x = x0 + i - s->crop_x;
            if (x < 0 || x >= s->crop_w)
                continue;
            pix[n] = (size_t)y * s->crop_w + x;
            w[n++] = wx[i] * wy[j];
        }
    }
    return n;
}

float *film_weight_sums(const sensor *s, const film_layout *lay, int spp, uint64_t seed)
{
    float *W = calloc((size_t)s->crop_w * s->crop_h, sizeof *W);
    if (!W)
        return NULL;
    size_t pix[256];
    float w[256];
    for (int py = lay->sample_y0; py < lay->sample_y0 + lay->sample_h; py++)
        for (int px = lay->sample_x0; px < lay->sample_x0 + lay->sample_w; px++) {
            uint64_t pixel = film_pixel_index(s, px, py);
            for (int k = 0; k < spp; k++) {
                rng r = rng_for_path(seed, pixel, (uint64_t)k);
                float fx = film_sample_position(px, rng_next(&r)), fy = film_sample_position(py, rng_next(&r));
                int n = film_crop_footprint(s, lay->border, fx, fy, pix, w);
                for (int i = 0; i < n; i++)
                    W[pix[i]] += w[i];
            }
        }
    return W;
}

pbdr_status film_sample_range(pbdr_context *ctx, int spp, int first, int count, int *out_first, int *out_count)
{
    if (first < 0 || count < 0 || (count == 0 && first != 0) || (long long)first + count > spp)
        return pbdr_fail(ctx, PBDR_ERROR_INVALID_ARGUMENT,
                         "sample range [%d, %d + %d) is not within the %d samples per pixel", first, first, count, spp);
    *out_first = first;
    *out_count = count ? count : spp;
    return PBDR_OK;
}

static void render_tile(void *user, size_t tile, int thread)
{
    render_job *job = user;
    const sensor *s = job->s;
    const film_layout *lay = &job->lay;
    int x0, y0, x1, y1;
    film_tile_bounds(lay, tile, &x0, &y0, &x1, &y1);
    int b = lay->border;
    int bw = TILE_SIZE + 2 * b;
    float *block = calloc((size_t)bw * bw * BLOCK_CHANNELS, sizeof *block);
    if (!block)
        return; /* the caller sees the NULL block and reports out of memory */
    /* Count locally: neighbouring threads' counters share a cache line. */
    path_counters local = {0}, *cnt = &local;
    float wx[16], wy[16];
    for (int py = y0; py < y1; py++)
        for (int px = x0; px < x1; px++) {
            uint64_t pixel = film_pixel_index(s, px, py);
            for (int k = job->first; k < job->first + job->count; k++) {
                rng r = rng_for_path(job->seed, pixel, (uint64_t)k);
                float fx = film_sample_position(px, rng_next(&r)), fy = film_sample_position(py, rng_next(&r));
                camera_ray cr = camera_sample_ray(s, fx, fy, &r);
                int valid;
                vec3 L = path_trace_in(job->sc, s->medium, cr.o, cr.d, cr.tmin, cr.tmax, &r, cnt, &valid);
                if (job->keep) {
                    float *kept = (float *)sample_store_at(job->keep, px, py, k);
                    kept[0] = L.x, kept[1] = L.y, kept[2] = L.z;
                    if (!visfinite(L))
                        kept[0] = kept[1] = kept[2] = NAN;
                }
                if (!visfinite(L))
                    continue; /* a NaN would poison its pixel forever */
                int fx0, fy0;
                int nx = film_filter_weights(s, fx, b, &fx0, wx);
                int ny = film_filter_weights(s, fy, b, &fy0, wy);
                for (int j = 0; j < ny; j++) {
                    int by = fy0 + j - (y0 - b);
                    for (int i = 0; i < nx; i++) {
                        int bx = fx0 + i - (x0 - b);
                        float w = wx[i] * wy[j];
                        float *dst = block + BLOCK_CHANNELS * ((size_t)by * bw + bx);
                        dst[0] += w * L.x;
                        dst[1] += w * L.y;
                        dst[2] += w * L.z;
                        dst[3] += w * (float)valid;
                        dst[4] += w;
                    }
                }
            }
        }
    job->counters[thread].rays += local.rays;
    job->counters[thread].shadow_rays += local.shadow_rays;
    job->blocks[tile] = block;
    size_t done = atomic_fetch_add(&job->tiles_done, 1) + 1;
    if (job->progress)
        job->progress(job->progress_user, done, (size_t)lay->tiles_x * lay->tiles_y);
}

double sample_store_bytes(const sensor *s, int count)
{
    film_layout lay;
    film_layout_init(s, &lay);
    return 3.0 * sizeof(float) * (double)lay.sample_w * (double)lay.sample_h * (double)count;
}

void sample_store_free(sample_store *st)
{
    free(st->L);
    st->L = NULL;
}

pbdr_status render_image(pbdr_context *ctx, const pbdr_scene *sc, const pbdr_render_options *opt,
                         image *out, pbdr_render_stats *stats)
{
    return render_image_keep(ctx, sc, opt, out, stats, NULL);
}

pbdr_status render_image_keep(pbdr_context *ctx, const pbdr_scene *sc, const pbdr_render_options *opt,
                              image *out, pbdr_render_stats *stats, sample_store *keep)
{
    if (opt->sensor < 0 || (size_t)opt->sensor >= sc->sensor_count)
        return pbdr_fail(ctx, PBDR_ERROR_INVALID_ARGUMENT, "sensor index %d out of range (%zu sensors)",
                         opt->sensor, sc->sensor_count);
    if (opt->spp < 0 || opt->spp > (1 << 24))
        return pbdr_fail(ctx, PBDR_ERROR_INVALID_ARGUMENT, "spp %d out of range (1 .. 2^24)", opt->spp);
    const sensor *s = &sc->sensors[opt->sensor];
    render_job job;
    memset(&job, 0, sizeof job);
    job.sc = sc;
    job.s = s;
    job.spp = sensor_sample_count(s, opt->spp > 0 ? opt->spp : s->spp); /* rounded as the scene's sampler rounds */
    if (job.spp > (1 << 24))
        return pbdr_fail(ctx, PBDR_ERROR_INVALID_ARGUMENT, "spp %d rounds to %d for the sensor's sampler, beyond 2^24",
                         opt->spp, job.spp);
    job.seed = opt->seed_set ? opt->seed : s->seed;
    pbdr_status st = film_sample_range(ctx, job.spp, opt->sample_first, opt->sample_count, &job.first, &job.count);
    if (st != PBDR_OK)
        return st;
    job.progress = opt->progress;
    job.progress_user = opt->progress_user;
    film_layout_init(s, &job.lay);
    if (keep) {
        *keep = (sample_store){.sensor = opt->sensor, .spp = job.spp, .first = job.first, .count = job.count,
                               .seed = job.seed, .x0 = job.lay.sample_x0, .y0 = job.lay.sample_y0,
                               .w = job.lay.sample_w, .h = job.lay.sample_h};
        if (sample_store_bytes(s, job.count) > (double)SIZE_MAX / 2 ||
            !(keep->L = malloc((size_t)sample_store_bytes(s, job.count))))
            return pbdr_fail(ctx, PBDR_ERROR_OUT_OF_MEMORY, "render: out of memory for %.0f MB of kept samples",
                             sample_store_bytes(s, job.count) / 1e6);
        job.keep = keep;
    }
    size_t tiles = (size_t)job.lay.tiles_x * job.lay.tiles_y;
    job.blocks = calloc(tiles, sizeof *job.blocks);
    job.counters = calloc((size_t)ctx->threads, sizeof *job.counters);
    static const int format_channels[] = {3, 4, 1, 2};
    int channels = format_channels[s->format];
    st = image_alloc(ctx, out, s->crop_w, s->crop_h, channels);
    if (st != PBDR_OK || !job.blocks || !job.counters) {
        free(job.blocks);
        free(job.counters);
        if (keep)
            sample_store_free(keep);
        if (st == PBDR_OK)
            image_free(out);
        return st != PBDR_OK ? st : pbdr_fail(ctx, PBDR_ERROR_OUT_OF_MEMORY, "render: out of memory");
    }
    atomic_init(&job.tiles_done, 0);
    struct timespec t0, t1;
    clock_gettime(CLOCK_MONOTONIC, &t0);
    st = parallel_for(ctx, ctx->threads, tiles, render_tile, &job);

    /* Merge the blocks in tile order (determinism), then normalise by the
     * accumulated filter weight as Mitsuba's film does. A part of the
     * samples is normalised by the weight of all spp samples instead (the
     * film positions alone decide it), so that the images of disjoint
     * ranges add up to the image of all samples. */
    float *acc = calloc((size_t)s->crop_w * s->crop_h * BLOCK_CHANNELS, sizeof *acc);
    float *W = NULL;
    if (st == PBDR_OK && job.count < job.spp && !(W = film_weight_sums(s, &job.lay, job.spp, job.seed)))
        st = pbdr_fail(ctx, PBDR_ERROR_OUT_OF_MEMORY, "render: out of memory");
    int b = job.lay.border, bw = TILE_SIZE + 2 * b;
    for (size_t t = 0; t < tiles && st == PBDR_OK; t++) {
        if (!job.blocks[t] || !acc) {
            st = pbdr_fail(ctx, PBDR_ERROR_OUT_OF_MEMORY, "render: out of memory");
            break;
        }
        int x0, y0, x1, y1;
        film_tile_bounds(&job.lay, t, &x0, &y0, &x1, &y1);
        for (int by = 0; by < bw; by++) {
            int y = y0 - b + by - s->crop_y;
            if (y < 0 || y >= s->crop_h)
                continue;
            for (int bx = 0; bx < bw; bx++) {
                int x = x0 - b + bx - s->crop_x;
                if (x < 0 || x >= s->crop_w)
                    continue;
                const float *src = job.blocks[t] + BLOCK_CHANNELS * ((size_t)by * bw + bx);
                float *dst = acc + BLOCK_CHANNELS * ((size_t)y * s->crop_w + x);
                for (int c = 0; c < BLOCK_CHANNELS; c++)
                    dst[c] += src[c];
            }
        }
    }
    if (st == PBDR_OK)
        for (size_t i = 0; i < (size_t)s->crop_w * s->crop_h; i++) {
            const float *a = acc + BLOCK_CHANNELS * i;
            float weight = W ? W[i] : a[4];
            float inv = weight > 0.f ? 1.f / weight : 0.f;
            float *o = out->data + (size_t)channels * i;
            vec3 rgb = vscale(v3(a[0], a[1], a[2]), inv);
            if (s->format == PIXEL_Y || s->format == PIXEL_YA) {
                o[0] = vlum(rgb);
            } else {
                o[0] = rgb.x, o[1] = rgb.y, o[2] = rgb.z;
            }
            if (s->format == PIXEL_RGBA || s->format == PIXEL_YA)
                o[channels - 1] = a[3] * inv;
        }
    clock_gettime(CLOCK_MONOTONIC, &t1);
    if (stats) {
        memset(stats, 0, sizeof *stats);
        stats->size = sizeof *stats;
        stats->seconds = (double)(t1.tv_sec - t0.tv_sec) + 1e-9 * (double)(t1.tv_nsec - t0.tv_nsec);
        stats->samples = (uint64_t)job.lay.sample_w * job.lay.sample_h * job.count;
        for (int i = 0; i < ctx->threads; i++)
            stats->rays += job.counters[i].rays + job.counters[i].shadow_rays;
    }
    for (size_t t = 0; t < tiles; t++)
        free(job.blocks[t]);
    free(job.blocks);
    free(job.counters);
    free(acc);
    free(W);
    if (st != PBDR_OK) {
        image_free(out);
        if (keep)
            sample_store_free(keep);
    }
    return st;
}

#include <stdlib.h>

#include "core/rng.h"
#include "film_adjoint.h"

vec3 film_adjoint_at(const film_adjoint *fa, float fx, float fy)
{
    const sensor *s = fa->s;
    float wx[16], wy[16];
    int x0, y0;
    int nx = film_filter_weights(s, fx, fa->lay.border, &x0, wx);
    int ny = film_filter_weights(s, fy, fa->lay.border, &y0, wy);
    vec3 A = v3s(0.f);
    for (int j = 0; j < ny; j++) {
        int y = y0 + j - s->crop_y;
        if (y < 0 || y >= s->crop_h)
            continue;
        for (int i = 0; i < nx; i++) {
            int x = x0 + i - s->crop_x;
            if (x < 0 || x >= s->crop_w)
                continue;
            size_t p = (size_t)y * s->crop_w + x;
            float W = fa->weight_sum[p];
            if (W > 0.f) {
                const float *g = fa->dI->data + 3 * p;
                A = vadd(A, vscale(v3(g[0], g[1], g[2]), wx[i] * wy[j] / W));
            }
        }
    }
    return A;
}

/* Computed without tracing, in a fixed order (deterministic). */
pbdr_status film_adjoint_init(pbdr_context *ctx, film_adjoint *fa, const sensor *s, const image *dI, int spp,
                              uint64_t seed)
{
    fa->s = s;
    fa->dI = dI;
    fa->spp = spp;
    film_layout_init(s, &fa->lay);
    const film_layout *lay = &fa->lay;
    float *W = calloc((size_t)s->crop_w * s->crop_h, sizeof *W);
    fa->weight_sum = W;
    if (!W)
        return pbdr_fail(ctx, PBDR_ERROR_OUT_OF_MEMORY, "adjoint: out of memory");
    float wx[16], wy[16];
    for (int py = lay->sample_y0; py < lay->sample_y0 + lay->sample_h; py++)
        for (int px = lay->sample_x0; px < lay->sample_x0 + lay->sample_w; px++) {
            uint64_t pixel = film_pixel_index(s, px, py);
            for (int k = 0; k < spp; k++) {
                rng r = rng_for_path(seed, pixel, (uint64_t)k);
                float fx = film_sample_position(px, rng_next(&r)), fy = film_sample_position(py, rng_next(&r));
                int x0, y0;
                int nx = film_filter_weights(s, fx, lay->border, &x0, wx);
                int ny = film_filter_weights(s, fy, lay->border, &y0, wy);
                for (int j = 0; j < ny; j++) {
                    int y = y0 + j - s->crop_y;
                    if (y < 0 || y >= s->crop_h)
                        continue;
                    for (int i = 0; i < nx; i++) {
                        int x = x0 + i - s->crop_x;
                        if (x >= 0 && x < s->crop_w)
                            W[(size_t)y * s->crop_w + x] += wx[i] * wy[j];
                    }
                }
            }
        }
    return PBDR_OK;
}

void film_adjoint_free(film_adjoint *fa)
{
    free(fa->weight_sum);
    fa->weight_sum = NULL;
}

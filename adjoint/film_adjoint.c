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

pbdr_status film_adjoint_init(pbdr_context *ctx, film_adjoint *fa, const sensor *s, const image *dI, int spp,
                              uint64_t seed)
{
    fa->s = s;
    fa->dI = dI;
    fa->spp = spp;
    film_layout_init(s, &fa->lay);
    /* The same sums the film normalises a partial render with. */
    fa->weight_sum = film_weight_sums(s, &fa->lay, spp, seed);
    if (!fa->weight_sum)
        return pbdr_fail(ctx, PBDR_ERROR_OUT_OF_MEMORY, "adjoint: out of memory");
    return PBDR_OK;
}

void film_adjoint_free(film_adjoint *fa)
{
    free(fa->weight_sum);
    fa->weight_sum = NULL;
}

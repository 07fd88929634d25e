#include <stdlib.h>

#include "core/rng.h"
#include "film_adjoint.h"

vec3 film_adjoint_at(const film_adjoint *fa, float fx, float fy)
{
    size_t pix[256];
    float w[256];
    int n = film_crop_footprint(fa->s, fa->lay.border, fx, fy, pix, w);
    vec3 A = v3s(0.f);
    for (int k = 0; k < n; k++) {
        float W = fa->weight_sum[pix[k]];
        if (W > 0.f) {
            const float *g = fa->dI->data + 3 * pix[k];
            A = vadd(A, vscale(v3(g[0], g[1], g[2]), w[k] / W));
        }
    }
    return A;
}

vec3 film_adjoint_leave_one_out(const film_adjoint *fa, const adjoint_reuse *ru, float fx, float fy, vec3 L)
{
    const sensor *s = fa->s;
    const image *I = ru->image, *T = ru->target;
    size_t pix[256];
    float wp[256];
    int n = film_crop_footprint(fa->s, fa->lay.border, fx, fy, pix, wp);
    double scale = (double)ru->weight * loss_mean_factor(s->crop_w, s->crop_h);
    float l[3] = {L.x, L.y, L.z}, a[3] = {0.f, 0.f, 0.f};
    for (int k = 0; k < n; k++) {
        size_t p = pix[k];
        float W = fa->weight_sum[p], w = wp[k], rest = W - w;
        if (!(W > 0.f) || !(rest > 1e-6f * W))
            continue;
        for (int c = 0; c < 3; c++) {
            double x = I->data[3 * p + c], t = T->data[(size_t)T->channels * p + c];
            double without = x + (double)w * (x - (double)l[c]) / rest;
            double g = loss_pixel_gradient(ru->loss, without, t);
            a[c] += (float)(g * scale * (double)(w / W));
        }
    }
    return v3(a[0], a[1], a[2]);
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

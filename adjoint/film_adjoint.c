#include <math.h>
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

vec3 film_adjoint_leave_one_out(const film_adjoint *fa, const adjoint_reuse *ru, float fx, float fy, vec3 L)
{
    const sensor *s = fa->s;
    const image *I = ru->image, *T = ru->target;
    float wx[16], wy[16];
    int x0, y0;
    int nx = film_filter_weights(s, fx, fa->lay.border, &x0, wx);
    int ny = film_filter_weights(s, fy, fa->lay.border, &y0, wy);
    double scale = (double)ru->weight / (3.0 * (double)s->crop_w * (double)s->crop_h); /* the loss's mean */
    float l[3] = {L.x, L.y, L.z}, a[3] = {0.f, 0.f, 0.f};
    for (int j = 0; j < ny; j++) {
        int y = y0 + j - s->crop_y;
        if (y < 0 || y >= s->crop_h)
            continue;
        for (int i = 0; i < nx; i++) {
            int x = x0 + i - s->crop_x;
            if (x < 0 || x >= s->crop_w)
                continue;
            size_t p = (size_t)y * s->crop_w + x;
            float W = fa->weight_sum[p], w = wx[i] * wy[j], rest = W - w;
            if (!(W > 0.f) || !(rest > 1e-6f * W))
                continue;
            for (int c = 0; c < 3; c++) {
                double x = I->data[3 * p + c], t = T->data[(size_t)T->channels * p + c];
                double without = x + (double)w * (x - (double)l[c]) / rest;
                /* Differences below the float image's own precision are its
                 * rounding (a sky pixel's mean of identical samples against
                 * the target's), not signal: they would make every such
                 * sample's replay scatter noise. */
                if (fabs(without - t) <= 0x1p-20 * fmax(fabs(x), fabs(t)))
                    without = t;
                double g = loss_pixel_gradient(ru->loss, without, t);
                a[c] += (float)(g * scale * (double)(w / W));
            }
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

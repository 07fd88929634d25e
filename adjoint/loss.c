/* Image losses and their image-space gradients. */
#include <math.h>

#include "adjoint.h"

double loss_pixel_gradient(pbdr_loss_type type, double x, double t)
{
    double d = x - t;
    /* A difference below the float image's own precision is rounding (a sky
     * pixel's mean of identical samples against the target's mean of more),
     * not signal: it would send every sample of such pixels through an
     * adjoint walk that scatters noise. */
    if (fabs(d) <= 0x1p-20 * fmax(fabs(x), fabs(t)))
        return 0.0;
    switch (type) {
    case PBDR_LOSS_L1:
        return d > 0 ? 1.0 : (d < 0 ? -1.0 : 0.0);
    case PBDR_LOSS_REL_L2:
        return 2.0 * d / (t * t + 0.01);
    case PBDR_LOSS_L2:
    default:
        return 2.0 * d;
    }
}

pbdr_status loss_eval(pbdr_context *ctx, pbdr_loss_type type, const image *I, const image *T, double *value,
                      image *grad)
{
    if (I->width != T->width || I->height != T->height)
        return pbdr_fail(ctx, PBDR_ERROR_INVALID_ARGUMENT, "the target is %dx%d but the image is %dx%d", T->width,
                         T->height, I->width, I->height);
    if (I->channels != 3 || T->channels < 3)
        return pbdr_fail(ctx, PBDR_ERROR_INVALID_ARGUMENT, "losses compare RGB images (target has %d channels)",
                         T->channels);
    if (grad) {
        pbdr_status st = image_alloc(ctx, grad, I->width, I->height, 3);
        if (st != PBDR_OK)
            return st;
    }
    size_t n = (size_t)I->width * I->height;
    double inv_n = loss_mean_factor(I->width, I->height), sum = 0;
    for (size_t i = 0; i < n; i++)
        for (int c = 0; c < 3; c++) {
            double x = I->data[3 * i + c], t = T->data[(size_t)T->channels * i + c], d = x - t;
            sum += type == PBDR_LOSS_L1 ? fabs(d) : type == PBDR_LOSS_REL_L2 ? d * d / (t * t + 0.01) : d * d;
            if (grad)
                grad->data[3 * i + c] = (float)(loss_pixel_gradient(type, x, t) * inv_n);
        }
    *value = sum * inv_n;
    if (!isfinite(*value)) {
        if (grad)
            image_free(grad);
        return pbdr_fail(ctx, PBDR_ERROR_NUMERIC, "the loss is not finite (non-finite pixels in the image or target)");
    }
    return PBDR_OK;
}

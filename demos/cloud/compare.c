/* Image error of the cloud demo's held-out views: the root-mean-square
 * difference of two RGB images of the same size (linear values).
 * Usage: demo-cloud-compare A.exr B.exr   (prints the RMSE) */
#include <math.h>
#include <stdio.h>

#include "core/image.h"

int main(int argc, char **argv)
{
    if (argc != 3) {
        fprintf(stderr, "usage: demo-cloud-compare A.exr B.exr\n");
        return 2;
    }
    pbdr_context *ctx;
    if (pbdr_context_create(NULL, &ctx) != PBDR_OK)
        return 1;
    image a = {0}, b = {0};
    int rc = 1;
    if (image_read(ctx, argv[1], &a) != PBDR_OK || image_read(ctx, argv[2], &b) != PBDR_OK) {
        fprintf(stderr, "demo-cloud-compare: %s\n", pbdr_last_error(ctx));
    } else if (a.width != b.width || a.height != b.height || a.channels < 3 || b.channels < 3) {
        fprintf(stderr, "demo-cloud-compare: %s and %s differ in size or are not RGB\n", argv[1], argv[2]);
    } else {
        double sum = 0;
        size_t n = (size_t)a.width * a.height;
        for (size_t i = 0; i < n; i++)
            for (int c = 0; c < 3; c++) {
                double d = (double)a.data[i * a.channels + c] - b.data[i * b.channels + c];
                sum += d * d;
            }
        printf("%.6g\n", sqrt(sum / (3.0 * (double)n)));
        rc = 0;
    }
    image_free(&a);
    image_free(&b);
    pbdr_context_release(ctx);
    return rc;
}

#include "distrib.h"

#include <stdlib.h>
#include <string.h>

pbdr_status distrib1d_build(pbdr_context *ctx, distrib1d *d, const float *weights, size_t count)
{
    memset(d, 0, sizeof *d);
    if (count == 0)
        return pbdr_fail(ctx, PBDR_ERROR_INVALID_ARGUMENT, "empty distribution");
    d->cdf = malloc((count + 1) * sizeof *d->cdf);
    d->pmf = malloc(count * sizeof *d->pmf);
    if (!d->cdf || !d->pmf) {
        distrib1d_free(d);
        return pbdr_fail(ctx, PBDR_ERROR_OUT_OF_MEMORY, "out of memory building a distribution");
    }
    double sum = 0;
    for (size_t i = 0; i < count; i++)
        sum += weights[i] > 0.f ? weights[i] : 0.f;
    d->count = count;
    d->sum = sum;
    double acc = 0;
    d->cdf[0] = 0.f;
    for (size_t i = 0; i < count; i++) {
        double w = sum > 0 ? (weights[i] > 0.f ? weights[i] / sum : 0.0) : 1.0 / (double)count;
        d->pmf[i] = (float)w;
        acc += w;
        d->cdf[i + 1] = (float)acc;
    }
    d->cdf[count] = 1.f;
    return PBDR_OK;
}

void distrib1d_free(distrib1d *d)
{
    free(d->cdf);
    free(d->pmf);
    memset(d, 0, sizeof *d);
}

size_t distrib1d_sample(const distrib1d *d, float u, float *u_reuse)
{
    /* Largest i with cdf[i] <= u, skipping zero-probability bins. */
    size_t lo = 0, hi = d->count;
    while (hi - lo > 1) {
        size_t mid = (lo + hi) / 2;
        if (d->cdf[mid] <= u)
            lo = mid;
        else
            hi = mid;
    }
    while (lo + 1 < d->count && d->pmf[lo] == 0.f)
        lo++;
    while (lo > 0 && d->pmf[lo] == 0.f)
        lo--;
    if (u_reuse) {
        float p = d->pmf[lo];
        float r = p > 0.f ? (u - d->cdf[lo]) / p : 0.5f;
        *u_reuse = clampf(r, 0.f, 0x1.fffffep-1f);
    }
    return lo;
}

pbdr_status distrib2d_build(pbdr_context *ctx, distrib2d *d, const float *weights, int width, int height)
{
    memset(d, 0, sizeof *d);
    d->conditional = calloc((size_t)height, sizeof *d->conditional);
    float *row_sums = malloc((size_t)height * sizeof *row_sums);
    if (!d->conditional || !row_sums) {
        free(row_sums);
        free(d->conditional);
        d->conditional = NULL;
        return pbdr_fail(ctx, PBDR_ERROR_OUT_OF_MEMORY, "out of memory building a distribution");
    }
    d->width = width;
    d->height = height;
    for (int y = 0; y < height; y++) {
        pbdr_status st = distrib1d_build(ctx, &d->conditional[y], weights + (size_t)y * width, (size_t)width);
        if (st != PBDR_OK) {
            free(row_sums);
            distrib2d_free(d);
            return st;
        }
        row_sums[y] = (float)d->conditional[y].sum;
    }
    pbdr_status st = distrib1d_build(ctx, &d->marginal, row_sums, (size_t)height);
    free(row_sums);
    if (st != PBDR_OK)
        distrib2d_free(d);
    return st;
}

void distrib2d_free(distrib2d *d)
{
    if (d->conditional)
        for (int y = 0; y < d->height; y++)
            distrib1d_free(&d->conditional[y]);
    free(d->conditional);
    distrib1d_free(&d->marginal);
    memset(d, 0, sizeof *d);
}

vec2 distrib2d_sample(const distrib2d *d, vec2 u, float *pdf)
{
    float uy, ux;
    size_t row = distrib1d_sample(&d->marginal, u.y, &uy);
    size_t col = distrib1d_sample(&d->conditional[row], u.x, &ux);
    *pdf = d->marginal.pmf[row] * d->conditional[row].pmf[col] * (float)d->width * (float)d->height;
    return (vec2){((float)col + ux) / (float)d->width, ((float)row + uy) / (float)d->height};
}

float distrib2d_pdf(const distrib2d *d, vec2 p)
{
    int col = (int)(p.x * (float)d->width), row = (int)(p.y * (float)d->height);
    col = col < 0 ? 0 : (col >= d->width ? d->width - 1 : col);
    row = row < 0 ? 0 : (row >= d->height ? d->height - 1 : row);
    return d->marginal.pmf[row] * d->conditional[row].pmf[col] * (float)d->width * (float)d->height;
}

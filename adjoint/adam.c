#include "adam.h"

#include <math.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

static float param_range(const param *p)
{
    if (isfinite(p->lo) && isfinite(p->hi) && p->hi > p->lo)
        return p->hi - p->lo;
    float m = 1.f;
    for (size_t i = 0; i < p->size; i++)
        m = fabsf(p->data[i]) > m ? fabsf(p->data[i]) : m;
    return m;
}

float adam_map_value(adam_map map, float theta)
{
    switch (map) {
    case ADAM_MAP_LOG:
        return expf(theta);
    case ADAM_MAP_SOFTPLUS:
        /* log(1 + e^theta) = theta + log(1 + e^-theta): theta itself to float precision above 20. */
        return theta > 20.f ? theta : log1pf(expf(theta));
    default:
        return theta;
    }
}

float adam_map_derivative(adam_map map, float theta)
{
    switch (map) {
    case ADAM_MAP_LOG:
        return expf(theta);
    case ADAM_MAP_SOFTPLUS:
        return 1.f / (1.f + expf(-theta));
    default:
        return 1.f;
    }
}

float adam_map_inverse(adam_map map, float sigma)
{
    switch (map) {
    case ADAM_MAP_LOG:
        return logf(sigma);
    case ADAM_MAP_SOFTPLUS:
        return sigma > 20.f ? sigma : logf(expm1f(sigma));
    default:
        return sigma;
    }
}

/* The range of theta a mapped slot may take: sigma in [max(lo, floor), hi],
 * and below 80 (e^80 ~ 5.5e34, far from float overflow) for unbounded ones. */
static void map_bounds(const adam_slot *s, float *tlo, float *thi)
{
    const param *p = s->p;
    float lo = p->lo > s->floor ? p->lo : s->floor;
    *tlo = adam_map_inverse(s->map, lo);
    *thi = isfinite(p->hi) && p->hi < 1e30f ? adam_map_inverse(s->map, p->hi) : 80.f;
    if (*thi < *tlo)
        *thi = *tlo;
}

pbdr_status adam_init(pbdr_context *ctx, adam *opt, param **params, size_t count, const float *lr_rel)
{
    memset(opt, 0, sizeof *opt);
    opt->beta1 = 0.9f;
    opt->lr_scale = 1.f;
    opt->beta2 = 0.999f;
    opt->eps = 1e-8f;
    opt->slots = calloc(count ? count : 1, sizeof *opt->slots);
    if (!opt->slots)
        return pbdr_fail(ctx, PBDR_ERROR_OUT_OF_MEMORY, "adam: out of memory");
    for (size_t i = 0; i < count; i++) {
        param *p = params[i];
        if (!p->grad) {
            adam_free(opt);
            return pbdr_fail(ctx, PBDR_ERROR_INVALID_ARGUMENT, "adam: '%s' has no gradient enabled", p->name);
        }
        adam_slot *s = &opt->slots[i];
        s->p = p;
        s->size = p->size;
        s->m = calloc(p->size ? p->size : 1, sizeof *s->m);
        s->v = calloc(p->size ? p->size : 1, sizeof *s->v);
        opt->count = i + 1;
        if (!s->m || !s->v) {
            adam_free(opt);
            return pbdr_fail(ctx, PBDR_ERROR_OUT_OF_MEMORY, "adam: out of memory for '%s'", p->name);
        }
        float rel = lr_rel && lr_rel[i] > 0.f ? lr_rel[i] : ADAM_DEFAULT_LR_REL;
        s->lr = rel * param_range(p);
    }
    return PBDR_OK;
}

pbdr_status adam_set_map(pbdr_context *ctx, adam *opt, size_t i, adam_map map, float lr_rel)
{
    if (i >= opt->count)
        return pbdr_fail(ctx, PBDR_ERROR_INVALID_ARGUMENT, "adam: no slot %zu", i);
    adam_slot *s = &opt->slots[i];
    param *p = s->p;
    if (map == s->map)
        return PBDR_OK;
    if (s->map != ADAM_MAP_LINEAR || opt->step > 0)
        return pbdr_fail(ctx, PBDR_ERROR_INVALID_ARGUMENT, "adam: the map of '%s' is set once, before the first step",
                         p->name);
    if (p->lo != 0.f)
        return pbdr_fail(ctx, PBDR_ERROR_INVALID_ARGUMENT,
                         "adam: '%s' has values from %g: only non-negative parameters (lower bound 0) map through "
                         "log or softplus", p->name, (double)p->lo);
    float range = param_range(p), rel = lr_rel > 0.f ? lr_rel : ADAM_DEFAULT_LR_REL;
    float *theta = malloc((p->size ? p->size : 1) * sizeof *theta);
    if (!theta)
        return pbdr_fail(ctx, PBDR_ERROR_OUT_OF_MEMORY, "adam: out of memory for '%s'", p->name);
    s->map = map;
    s->theta = theta;
    s->floor = ADAM_MAP_FLOOR_REL * range;
    s->lr = map == ADAM_MAP_LOG ? rel : rel * range;
    float tlo, thi;
    map_bounds(s, &tlo, &thi);
    for (size_t k = 0; k < p->size; k++) {
        float x = p->data[k];
        float t = x > s->floor ? adam_map_inverse(map, x) : tlo;
        theta[k] = t < tlo ? tlo : (t > thi ? thi : t);
        if (x < s->floor)
            p->data[k] = adam_map_value(map, theta[k]);
    }
    return param_changed(ctx, p);
}

pbdr_status adam_step(pbdr_context *ctx, adam *opt)
{
    /* Refuse non-finite gradients or values before touching any state: one
     * NaN folded into the moments would poison every later step. */
    for (size_t i = 0; i < opt->count; i++) {
        const param *p = opt->slots[i].p;
        if (opt->slots[i].size != p->size)
            return pbdr_fail(ctx, PBDR_ERROR_INVALID_ARGUMENT,
                             "adam: '%s' now holds %zu values, its moments %zu: it was resampled without this "
                             "optimiser (pass it along)",
                             p->name, p->size, opt->slots[i].size);
        for (size_t k = 0; k < p->size; k++) {
            if (!isfinite(p->grad[k]))
                return pbdr_fail(ctx, PBDR_ERROR_NUMERIC, "adam: the gradient of '%s'[%zu] is %g", p->name, k,
                                 (double)p->grad[k]);
            if (!isfinite(p->data[k]))
                return pbdr_fail(ctx, PBDR_ERROR_NUMERIC, "adam: '%s'[%zu] is %g", p->name, k, (double)p->data[k]);
        }
    }
    opt->step++;
    /* Bias corrections of the moment estimates (Kingma & Ba, Algorithm 1). */
    double c1 = 1.0 - pow(opt->beta1, (double)opt->step), c2 = 1.0 - pow(opt->beta2, (double)opt->step);
    for (size_t i = 0; i < opt->count; i++) {
        adam_slot *s = &opt->slots[i];
        param *p = s->p;
        float step = (float)(s->lr * opt->lr_scale * sqrt(c2) / c1);
        if (s->map != ADAM_MAP_LINEAR) {
            float tlo, thi;
            map_bounds(s, &tlo, &thi);
            for (size_t k = 0; k < p->size; k++) {
                float g = p->grad[k] * adam_map_derivative(s->map, s->theta[k]);
                s->m[k] = opt->beta1 * s->m[k] + (1.f - opt->beta1) * g;
                s->v[k] = opt->beta2 * s->v[k] + (1.f - opt->beta2) * g * g;
                float t = s->theta[k] - step * s->m[k] / (sqrtf(s->v[k]) + opt->eps * (float)sqrt(c2));
                s->theta[k] = t < tlo ? tlo : (t > thi ? thi : t);
                p->data[k] = adam_map_value(s->map, s->theta[k]);
            }
            pbdr_status st = param_changed(ctx, p);
            if (st != PBDR_OK)
                return st;
            continue;
        }
        for (size_t k = 0; k < p->size; k++) {
            float g = p->grad[k];
            s->m[k] = opt->beta1 * s->m[k] + (1.f - opt->beta1) * g;
            s->v[k] = opt->beta2 * s->v[k] + (1.f - opt->beta2) * g * g;
            float x = p->data[k] - step * s->m[k] / (sqrtf(s->v[k]) + opt->eps * (float)sqrt(c2));
            p->data[k] = x < p->lo ? p->lo : (x > p->hi ? p->hi : x);
        }
        pbdr_status st = param_changed(ctx, p);
        if (st != PBDR_OK)
            return st;
    }
    return PBDR_OK;
}

pbdr_status adam_resize(pbdr_context *ctx, adam *opt, param *p, size_t new_size, adam_resample_fn fn, void *user,
                        float *new_data, int theta_space)
{
    for (size_t i = 0; i < opt->count; i++) {
        adam_slot *s = &opt->slots[i];
        if (s->p != p)
            continue;
        size_t n = new_size ? new_size : 1;
        int mapped = s->map != ADAM_MAP_LINEAR;
        if (mapped && !new_data)
            return pbdr_fail(ctx, PBDR_ERROR_INVALID_ARGUMENT, "adam: resizing '%s' needs its new values", p->name);
        float *m = calloc(n, sizeof *m), *v = calloc(n, sizeof *v), *theta = mapped ? calloc(n, sizeof *theta) : NULL;
        pbdr_status st = (!m || !v || (mapped && !theta))
                             ? pbdr_fail(ctx, PBDR_ERROR_OUT_OF_MEMORY, "adam: out of memory")
                             : PBDR_OK;
        if (st == PBDR_OK)
            st = fn(ctx, user, s->m, m);
        if (st == PBDR_OK)
            st = fn(ctx, user, s->v, v);
        if (st == PBDR_OK && mapped && theta_space)
            st = fn(ctx, user, s->theta, theta);
        if (st != PBDR_OK) {
            free(m);
            free(v);
            free(theta);
            return st;
        }
        /* Resampled second moments can dip below zero between samples. */
        for (size_t k = 0; k < new_size; k++)
            v[k] = v[k] > 0.f ? v[k] : 0.f;
        if (mapped) {
            float tlo, thi;
            map_bounds(s, &tlo, &thi);
            for (size_t k = 0; k < new_size; k++) {
                float t = theta_space ? theta[k] : new_data[k] > s->floor ? adam_map_inverse(s->map, new_data[k]) : tlo;
                theta[k] = t < tlo ? tlo : (t > thi ? thi : t);
                new_data[k] = adam_map_value(s->map, theta[k]);
            }
            free(s->theta);
            s->theta = theta;
        }
        free(s->m);
        free(s->v);
        s->m = m;
        s->v = v;
        s->size = new_size;
    }
    return PBDR_OK;
}

pbdr_status adam_save(pbdr_context *ctx, const adam *opt, FILE *fp)
{
    int64_t header[2] = {opt->step, (int64_t)opt->count};
    if (fwrite(header, sizeof header, 1, fp) != 1)
        return pbdr_fail(ctx, PBDR_ERROR_IO, "adam: write error");
    for (size_t i = 0; i < opt->count; i++) {
        const adam_slot *s = &opt->slots[i];
        uint64_t n = s->p->size;
        if (fwrite(&n, sizeof n, 1, fp) != 1 || fwrite(s->m, sizeof(float), n, fp) != n ||
            fwrite(s->v, sizeof(float), n, fp) != n ||
            (s->map != ADAM_MAP_LINEAR && fwrite(s->theta, sizeof(float), n, fp) != n))
            return pbdr_fail(ctx, PBDR_ERROR_IO, "adam: write error");
    }
    return PBDR_OK;
}

pbdr_status adam_load(pbdr_context *ctx, adam *opt, FILE *fp, const char *path)
{
    int64_t header[2];
    if (fread(header, sizeof header, 1, fp) != 1 || header[1] != (int64_t)opt->count || header[0] < 0)
        return pbdr_fail(ctx, PBDR_ERROR_PARSE, "%s: the optimiser state does not match the parameters", path);
    opt->step = header[0];
    for (size_t i = 0; i < opt->count; i++) {
        adam_slot *s = &opt->slots[i];
        uint64_t n;
        if (fread(&n, sizeof n, 1, fp) != 1 || n != s->p->size || n != s->size ||
            fread(s->m, sizeof(float), n, fp) != n || fread(s->v, sizeof(float), n, fp) != n ||
            (s->map != ADAM_MAP_LINEAR && fread(s->theta, sizeof(float), n, fp) != n))
            return pbdr_fail(ctx, PBDR_ERROR_PARSE, "%s: truncated or mismatched optimiser state for '%s'", path,
                             s->p->name);
    }
    return PBDR_OK;
}

void adam_free(adam *opt)
{
    for (size_t i = 0; i < opt->count; i++) {
        free(opt->slots[i].m);
        free(opt->slots[i].v);
        free(opt->slots[i].theta);
    }
    free(opt->slots);
    memset(opt, 0, sizeof *opt);
}

adam_slot *adam_slot_of(adam *opt, const param *p)
{
    for (size_t s = 0; opt && s < opt->count; s++)
        if (opt->slots[s].p == p && opt->slots[s].size == p->size)
            return &opt->slots[s];
    return NULL;
}

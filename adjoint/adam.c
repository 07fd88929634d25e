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

pbdr_status adam_init(pbdr_context *ctx, adam *opt, param **params, size_t count, const float *lr_rel)
{
    memset(opt, 0, sizeof *opt);
    opt->beta1 = 0.9f;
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
        float step = (float)(s->lr * sqrt(c2) / c1);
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

pbdr_status adam_resize(pbdr_context *ctx, adam *opt, param *p, size_t new_size, adam_resample_fn fn, void *user)
{
    for (size_t i = 0; i < opt->count; i++) {
        adam_slot *s = &opt->slots[i];
        if (s->p != p)
            continue;
        float *m = calloc(new_size ? new_size : 1, sizeof *m), *v = calloc(new_size ? new_size : 1, sizeof *v);
        pbdr_status st = (!m || !v) ? pbdr_fail(ctx, PBDR_ERROR_OUT_OF_MEMORY, "adam: out of memory") : PBDR_OK;
        if (st == PBDR_OK)
            st = fn(ctx, user, s->m, m);
        if (st == PBDR_OK)
            st = fn(ctx, user, s->v, v);
        if (st != PBDR_OK) {
            free(m);
            free(v);
            return st;
        }
        /* Resampled second moments can dip below zero between samples. */
        for (size_t k = 0; k < new_size; k++)
            v[k] = v[k] > 0.f ? v[k] : 0.f;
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
            fwrite(s->v, sizeof(float), n, fp) != n)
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
        if (fread(&n, sizeof n, 1, fp) != 1 || n != s->p->size || n != s->size || fread(s->m, sizeof(float), n, fp) != n ||
            fread(s->v, sizeof(float), n, fp) != n)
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
    }
    free(opt->slots);
    memset(opt, 0, sizeof *opt);
}

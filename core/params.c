#include "params.h"

#include <float.h>
#include <math.h>
#include <stdlib.h>
#include <string.h>

pbdr_status params_add(pbdr_context *ctx, param_registry *reg, const char *name, pbdr_param_kind kind, float *data,
                       size_t size, const int shape[3], uint64_t *version, float lo, float hi, void *owner,
                       float **grad_slot, param **out)
{
    if (params_find(reg, name))
        return pbdr_fail(ctx, PBDR_ERROR_PARSE, "two parameters would be called '%s'", name);
    if (reg->count == reg->capacity) {
        size_t cap = reg->capacity ? 2 * reg->capacity : 16;
        param *items = realloc(reg->items, cap * sizeof *items);
        if (!items)
            return pbdr_fail(ctx, PBDR_ERROR_OUT_OF_MEMORY, "out of memory");
        reg->items = items;
        reg->capacity = cap;
    }
    param *p = &reg->items[reg->count];
    memset(p, 0, sizeof *p);
    p->name = strdup(name);
    if (!p->name)
        return pbdr_fail(ctx, PBDR_ERROR_OUT_OF_MEMORY, "out of memory");
    p->kind = kind;
    p->data = data;
    p->size = size;
    if (shape)
        memcpy(p->shape, shape, sizeof p->shape);
    p->version = version;
    p->lo = lo;
    p->hi = hi;
    p->owner = owner;
    p->grad_slot = grad_slot;
    reg->count++;
    if (out)
        *out = p;
    return PBDR_OK;
}

pbdr_status param_add_alias(pbdr_context *ctx, param *p, const char *name)
{
    char **a = realloc(p->aliases, (p->alias_count + 1) * sizeof *a);
    if (!a)
        return pbdr_fail(ctx, PBDR_ERROR_OUT_OF_MEMORY, "out of memory");
    p->aliases = a;
    if (!(a[p->alias_count] = strdup(name)))
        return pbdr_fail(ctx, PBDR_ERROR_OUT_OF_MEMORY, "out of memory");
    p->alias_count++;
    return PBDR_OK;
}

param *params_find(const param_registry *reg, const char *name)
{
    for (size_t i = 0; i < reg->count; i++) {
        param *p = &reg->items[i];
        if (strcmp(p->name, name) == 0)
            return p;
        for (size_t k = 0; k < p->alias_count; k++)
            if (strcmp(p->aliases[k], name) == 0)
                return p;
    }
    return NULL;
}

pbdr_status param_enable_grad(pbdr_context *ctx, param *p)
{
    if (p->grad)
        return PBDR_OK;
    if (p->no_grad)
        return pbdr_fail(ctx, PBDR_ERROR_UNSUPPORTED, "'%s' has no derivative: %s", p->name, p->no_grad);
    p->grad = calloc(p->size ? p->size : 1, sizeof *p->grad);
    if (!p->grad)
        return pbdr_fail(ctx, PBDR_ERROR_OUT_OF_MEMORY, "'%s': out of memory for %zu gradient values", p->name,
                         p->size);
    if (p->grad_slot)
        *p->grad_slot = p->grad;
    return PBDR_OK;
}

void params_zero_grad(param_registry *reg)
{
    for (size_t i = 0; i < reg->count; i++)
        if (reg->items[i].grad)
            memset(reg->items[i].grad, 0, reg->items[i].size * sizeof(float));
}

/* Whether data[0..n) holds a value that is not finite or lies outside
 * [lo, hi]: branch-free over blocks so the compiler vectorises it (a
 * million-value texture is checked on every pbdr_param_changed). */
static int params_any_invalid(const float *data, size_t n, float lo, float hi)
{
    enum { BLOCK = 1024 };
    for (size_t start = 0; start < n; start += BLOCK) {
        size_t end = n - start < BLOCK ? n : start + BLOCK;
        int bad = 0;
        for (size_t i = start; i < end; i++) {
            float v = data[i];
            bad |= !(fabsf(v) <= FLT_MAX) | (v < lo) | (v > hi);
        }
        if (bad)
            return 1;
    }
    return 0;
}

pbdr_status param_changed(pbdr_context *ctx, param *p)
{
    if (!params_any_invalid(p->data, p->size, p->lo, p->hi)) {
        p->rejected = 0;
        if (p->version)
            (*p->version)++;
        return PBDR_OK;
    }
    for (size_t i = 0; i < p->size; i++) { /* name the first offender */
        float v = p->data[i];
        if (!isfinite(v)) {
            p->rejected = 1;
            return pbdr_fail(ctx, PBDR_ERROR_NUMERIC, "'%s'[%zu] is %g; parameters must be finite", p->name, i, v);
        }
        if (v < p->lo || v > p->hi) {
            p->rejected = 1;
            return pbdr_fail(ctx, PBDR_ERROR_INVALID_ARGUMENT, "'%s'[%zu] = %g lies outside [%g, %g]", p->name, i,
                             v, p->lo, p->hi);
        }
    }
    p->rejected = 0;
    if (p->version)
        (*p->version)++;
    return PBDR_OK;
}

pbdr_status params_check_accepted(pbdr_context *ctx, const param_registry *reg)
{
    for (size_t i = 0; i < reg->count; i++)
        if (reg->items[i].rejected)
            return pbdr_fail(ctx, PBDR_ERROR_NUMERIC,
                             "'%s' holds values that pbdr_param_changed rejected; write valid values and call it again",
                             reg->items[i].name);
    return PBDR_OK;
}

void params_free(param_registry *reg)
{
    for (size_t i = 0; i < reg->count; i++) {
        param *p = &reg->items[i];
        free(p->name);
        for (size_t k = 0; k < p->alias_count; k++)
            free(p->aliases[k]);
        free(p->aliases);
        free(p->own_grad ? p->own_grad : p->grad);
    }
    free(reg->items);
    memset(reg, 0, sizeof *reg);
}

/* The parameter registry: every differentiable quantity of a loaded scene,
 * under its Mitsuba 3 traverse() key (e.g. `red.reflectance.value`,
 * `smoke.sigma_t.data`). A parameter points at the owning object's storage
 * (no copies); gradient storage exists only once a caller enables it. */
#ifndef PBDR_CORE_PARAMS_H
#define PBDR_CORE_PARAMS_H

#include <stddef.h>
#include <stdint.h>

#include "context.h"

typedef struct param {
    char *name;          /* Mitsuba key */
    char **aliases;      /* further keys reaching the same data (objects with their own id) */
    size_t alias_count;
    pbdr_param_kind kind; /* pbdr.h's: float, rgb, texture, grid (bricks), array */
    float *data;         /* the values, owned by the scene object */
    size_t size;         /* number of floats in data */
    int shape[3];        /* logical shape, e.g. {h, w, 3}; unused trailing dims are 0 */
    float *grad;         /* NULL until enabled; same layout as data; owned by the registry,
                            unless a caller's buffer stands in (own_grad then holds ours) */
    float *own_grad;     /* pbdr's buffer while a caller's is grad (pbdr_param_set_grad_buffer), else NULL */
    uint64_t *version;   /* the owner's version counter, bumped by param_changed */
    float lo, hi;        /* the valid range (checked on writes, used for optimiser bounds) */
    void *owner;         /* the object (texture, grid, medium, emitter, ...) */
    float **grad_slot;   /* the owner's gradient pointer, set when the gradient is enabled */
    int rejected;        /* the last param_changed failed: the data holds values not to be used */
    const char *no_grad; /* why the gradient cannot be enabled (no derivative yet), or NULL */
} param;

typedef struct param_registry {
    param *items;
    size_t count, capacity;
} param_registry;

/* Adds a parameter; the name is copied. Fails on a duplicate name. */
pbdr_status params_add(pbdr_context *ctx, param_registry *reg, const char *name, pbdr_param_kind kind, float *data,
                       size_t size, const int shape[3], uint64_t *version, float lo, float hi, void *owner,
                       float **grad_slot, param **out);

/* Adds a further key for an existing parameter. */
pbdr_status param_add_alias(pbdr_context *ctx, param *p, const char *name);

/* The parameter with this key or alias, or NULL. */
param *params_find(const param_registry *reg, const char *name);

/* Allocates (zeroed) gradient storage. Idempotent. A parameter without a
 * derivative (no_grad set) is refused with PBDR_ERROR_UNSUPPORTED, so that
 * no gradient is ever silently zero. */
pbdr_status param_enable_grad(pbdr_context *ctx, param *p);

/* Zeroes every enabled gradient. */
void params_zero_grad(param_registry *reg);

/* Checks the data is finite and within [lo, hi] and bumps the version
 * (call after writing a parameter's data). On failure (NUMERIC for NaN/Inf,
 * INVALID_ARGUMENT out of range) the parameter is marked rejected until a
 * later call succeeds. */
pbdr_status param_changed(pbdr_context *ctx, param *p);

/* PBDR_ERROR_NUMERIC naming the first parameter marked rejected, so that a
 * render or gradient pass never consumes values param_changed refused. */
pbdr_status params_check_accepted(pbdr_context *ctx, const param_registry *reg);

void params_free(param_registry *reg);

/* Adds v to *dst atomically (gradient scatter from several threads). */
static inline void atomic_add_float(float *dst, float v)
{
    float old, want;
    __atomic_load(dst, &old, __ATOMIC_RELAXED);
    do {
        want = old + v;
    } while (!__atomic_compare_exchange(dst, &old, &want, 1, __ATOMIC_RELAXED, __ATOMIC_RELAXED));
}

#endif

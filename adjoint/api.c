/* The public parameter and adjoint entry points of pbdr.h. */
#include <string.h>

#include <stdlib.h>

#include "adam.h"
#include "adjoint.h"
#include "distributed.h"
#include "core/params.h"
#include "transport/scene.h"

/* pbdr_param is the registry's param; the handle is a plain pointer. */
struct pbdr_param {
    param p;
};

static param *P(pbdr_param *h) { return (param *)h; }

pbdr_status pbdr_scene_find_param(pbdr_context *ctx, pbdr_scene *scene, const char *name, pbdr_param **out)
{
    if (!scene || !name || !out)
        return PBDR_ERROR_INVALID_ARGUMENT;
    param *p = params_find(&scene->params, name);
    *out = (pbdr_param *)p;
    return p ? PBDR_OK : pbdr_fail(ctx, PBDR_ERROR_INVALID_ARGUMENT, "the scene has no parameter '%s'", name);
}

pbdr_param *pbdr_scene_param(pbdr_scene *scene, size_t index)
{
    return scene && index < scene->params.count ? (pbdr_param *)&scene->params.items[index] : NULL;
}

float *pbdr_param_data(pbdr_param *h) { return P(h)->data; }
size_t pbdr_param_size(const pbdr_param *h) { return ((const param *)h)->size; }
const char *pbdr_param_name(const pbdr_param *h) { return ((const param *)h)->name; }
float *pbdr_param_grad(pbdr_param *h) { return P(h)->grad; }

pbdr_status pbdr_param_changed(pbdr_context *ctx, pbdr_param *h)
{
    return param_changed(ctx, P(h));
}

pbdr_status pbdr_param_enable_grad(pbdr_context *ctx, pbdr_param *h)
{
    return param_enable_grad(ctx, P(h));
}

void pbdr_scene_zero_grad(pbdr_scene *scene)
{
    params_zero_grad(&scene->params);
}

pbdr_status pbdr_loss(pbdr_context *ctx, pbdr_loss_type type, const pbdr_image *img, const pbdr_image *target,
                      double *value, pbdr_image **grad)
{
    if (!ctx || !img || !target || !value)
        return PBDR_ERROR_INVALID_ARGUMENT;
    image g;
    pbdr_status st = loss_eval(ctx, (loss_type)type, image_of(img), image_of(target), value, grad ? &g : NULL);
    if (st != PBDR_OK || !grad)
        return st;
    if ((st = pbdr_image_create(ctx, 1, 1, 3, grad)) != PBDR_OK) {
        image_free(&g);
        return st;
    }
    image_wrap_into(*grad, &g);
    return PBDR_OK;
}

void pbdr_adjoint_options_init(pbdr_adjoint_options *o)
{
    memset(o, 0, sizeof *o);
    o->seed = 1;
    o->method = PBDR_GRAD_PRB;
    o->density = PBDR_DENSITY_DIFF_RATIO;
    o->boundary = 1;
}

pbdr_status pbdr_adjoint(pbdr_context *ctx, pbdr_scene *scene, const pbdr_adjoint_options *options,
                         const pbdr_image *dloss_dimage, pbdr_adjoint_stats *stats)
{
    if (!ctx || !scene || !dloss_dimage)
        return PBDR_ERROR_INVALID_ARGUMENT;
    pbdr_adjoint_options defaults;
    if (!options) {
        pbdr_adjoint_options_init(&defaults);
        options = &defaults;
    }
    adjoint_options o = {.sensor = options->sensor, .spp = options->spp, .sample_first = options->sample_first,
                         .sample_count = options->sample_count, .seed = options->seed,
                         .method = options->method == PBDR_GRAD_RB ? GRAD_RB : GRAD_PRB,
                         .density = options->density == PBDR_DENSITY_NULL_COLLISION ? DENSITY_NULL_COLLISION
                                                                                    : DENSITY_DIFF_RATIO,
                         .no_boundary = !options->boundary, .boundary_spp = options->edge_spp};
    adjoint_stats s;
    pbdr_status st = params_check_accepted(ctx, &scene->params);
    if (st != PBDR_OK)
        return st;
    st = adjoint_render(ctx, scene, &o, image_of(dloss_dimage), &s);
    if (st == PBDR_OK && stats) {
        stats->seconds = s.seconds;
        stats->rays = s.rays;
        stats->nonfinite = s.nonfinite;
        stats->boundary_seconds = s.boundary_seconds;
        stats->moving_dropped = s.moving_dropped;
    }
    return st;
}

struct pbdr_optimizer {
    adam adam;
    int distributed;
};

void pbdr_optimizer_options_init(pbdr_optimizer_options *o)
{
    memset(o, 0, sizeof *o);
}

pbdr_status pbdr_optimizer_create(pbdr_context *ctx, pbdr_param *const *params, size_t count,
                                  const pbdr_optimizer_options *options, pbdr_optimizer **out)
{
    if (!ctx || !out || (count && !params))
        return PBDR_ERROR_INVALID_ARGUMENT;
    *out = NULL;
    pbdr_optimizer *o = calloc(1, sizeof *o);
    float *lr = calloc(count ? count : 1, sizeof *lr);
    if (!o || !lr) {
        free(o);
        free(lr);
        return pbdr_fail(ctx, PBDR_ERROR_OUT_OF_MEMORY, "optimizer: out of memory");
    }
    for (size_t i = 0; i < count; i++)
        lr[i] = options ? options->lr : 0.f;
    pbdr_status st = adam_init(ctx, &o->adam, (param **)params, count, lr);
    free(lr);
    if (st != PBDR_OK) {
        free(o);
        return st;
    }
    o->distributed = options && options->distributed;
    *out = o;
    return PBDR_OK;
}

pbdr_status pbdr_optimizer_step(pbdr_context *ctx, pbdr_optimizer *opt)
{
    if (!opt)
        return PBDR_ERROR_INVALID_ARGUMENT;
    pbdr_status st = PBDR_OK;
    for (size_t i = 0; opt->distributed && i < opt->adam.count && st == PBDR_OK; i++)
        st = distributed_sum_floats(ctx, opt->adam.slots[i].p->grad, opt->adam.slots[i].p->size);
    return st == PBDR_OK ? adam_step(ctx, &opt->adam) : st;
}

pbdr_status pbdr_distributed_init(pbdr_context *ctx, int *argc, char ***argv, int *rank, int *size)
{
    pbdr_status st = distributed_init(ctx, argc, argv);
    if (rank)
        *rank = distributed_rank();
    if (size)
        *size = distributed_size();
    return st;
}

void pbdr_distributed_finalize(void)
{
    distributed_finalize();
}

pbdr_status pbdr_distributed_sum(pbdr_context *ctx, float *data, size_t count)
{
    if (!data && count)
        return pbdr_fail(ctx, PBDR_ERROR_INVALID_ARGUMENT, "pbdr_distributed_sum: no data");
    return distributed_sum_floats(ctx, data, count);
}

pbdr_status pbdr_distributed_agree(pbdr_context *ctx, pbdr_status status)
{
    return distributed_agree(ctx, status);
}

void pbdr_optimizer_release(pbdr_optimizer *opt)
{
    if (!opt)
        return;
    adam_free(&opt->adam);
    free(opt);
}

/* The public parameter and adjoint entry points of pbdr.h. */
#include <math.h>
#include <stddef.h>
#include <string.h>

#include <stdlib.h>

#include "adam.h"
#include "adjoint.h"
#include "distributed.h"
#include "optimize.h"
#include "step.h"
#include "core/abi.h"
#include "core/params.h"
#include "core/rng.h"
#include "media/grid.h"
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

pbdr_status pbdr_param_grid_layout(pbdr_context *ctx, const pbdr_param *h, pbdr_grid_layout *out)
{
    if (!h || !out)
        return pbdr_fail(ctx, PBDR_ERROR_INVALID_ARGUMENT, "pbdr_param_grid_layout: no parameter or no result");
    const param *p = (const param *)h;
    if (p->kind != PBDR_PARAM_GRID)
        return pbdr_fail(ctx, PBDR_ERROR_INVALID_ARGUMENT, "'%s' is not a grid parameter", p->name);
    pbdr_status st = abi_check_result(ctx, "pbdr_grid_layout", out);
    if (st != PBDR_OK)
        return st;
    /* Every grid parameter's owner is its grid (transport/load_medium.c,
     * load_texture.c). */
    const grid *g = p->owner;
    if (g->dense && out->size < offsetof(pbdr_grid_layout, dense) + sizeof out->dense)
        return pbdr_fail(ctx, PBDR_ERROR_UNSUPPORTED,
                         "'%s' is stored densely, which a pbdr_grid_layout of %zu bytes (an older pbdr.h) cannot "
                         "describe; rebuild against this pbdr.h",
                         p->name, out->size);
    pbdr_grid_layout l = {.size = sizeof l, .channels = g->channels, .brick_size = GRID_BRICK,
                          .brick_count = g->brick_count, .brick_index = g->brick_index, .dense = g->dense};
    for (int a = 0; a < 3; a++) {
        l.origin[a] = g->origin[a];
        l.res[a] = g->res[a];
        l.bricks[a] = g->bricks[a];
        l.background[a] = g->background[a];
    }
    memcpy(l.index_to_world, g->index_to_world.m, sizeof l.index_to_world);
    abi_write(out, &l, sizeof l);
    return PBDR_OK;
}

pbdr_status pbdr_param_set_grad_buffer(pbdr_context *ctx, pbdr_param *h, float *buffer)
{
    if (!h)
        return pbdr_fail(ctx, PBDR_ERROR_INVALID_ARGUMENT, "pbdr_param_set_grad_buffer: no parameter");
    param *p = P(h);
    if (!p->grad)
        return pbdr_fail(ctx, PBDR_ERROR_INVALID_ARGUMENT, "'%s': enable its gradient before lending it a buffer",
                         p->name);
    if (!p->own_grad)
        p->own_grad = p->grad;
    p->grad = buffer ? buffer : p->own_grad;
    if (!buffer)
        p->own_grad = NULL;
    if (p->grad_slot)
        *p->grad_slot = p->grad;
    return PBDR_OK;
}

pbdr_status pbdr_param_grid_make_dense(pbdr_context *ctx, pbdr_param *h)
{
    if (!h)
        return pbdr_fail(ctx, PBDR_ERROR_INVALID_ARGUMENT, "pbdr_param_grid_make_dense: no parameter");
    param *p = P(h);
    if (p->kind != PBDR_PARAM_GRID)
        return pbdr_fail(ctx, PBDR_ERROR_INVALID_ARGUMENT, "'%s' is not a grid parameter", p->name);
    grid *g = p->owner;
    if (g->dense)
        return PBDR_OK;
    if (p->grad)
        return pbdr_fail(ctx, PBDR_ERROR_INVALID_ARGUMENT,
                         "'%s': make the grid dense before enabling its gradient (the gradient and any optimiser "
                         "state are laid out like the stored voxels)",
                         p->name);
    pbdr_status st = grid_make_dense(ctx, g);
    if (st != PBDR_OK)
        return st;
    p->data = g->brick_data;
    p->size = grid_stored_floats(g);
    return PBDR_OK;
}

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
    pbdr_status st = loss_eval(ctx, type, image_of(img), image_of(target), value, grad ? &g : NULL);
    if (st != PBDR_OK || !grad)
        return st;
    if ((st = pbdr_image_create(ctx, 1, 1, 3, grad)) != PBDR_OK) {
        image_free(&g);
        return st;
    }
    image_wrap_into(*grad, &g);
    return PBDR_OK;
}

void pbdr_adjoint_options_init_size(pbdr_adjoint_options *options, size_t size)
{
    const pbdr_adjoint_options defaults = {.size = sizeof defaults, .seed = 1, .method = PBDR_GRAD_PRB,
                                           .density = PBDR_DENSITY_DIFF_RATIO, .boundary = 1};
    abi_init(options, size, &defaults, sizeof defaults);
}

/* Reads and checks the caller's pbdr_adjoint_options (NULL: the defaults)
 * and that stats (if given) is a result struct, into the internal options. */
static pbdr_status read_adjoint_options(pbdr_context *ctx, const pbdr_adjoint_options *options,
                                        const pbdr_adjoint_stats *stats, adjoint_options *o)
{
    pbdr_adjoint_options ao;
    pbdr_adjoint_options_init(&ao);
    pbdr_status st = options ? abi_read(ctx, "pbdr_adjoint_options", options, &ao, sizeof ao) : PBDR_OK;
    if (st == PBDR_OK && stats)
        st = abi_check_result(ctx, "pbdr_adjoint_stats", stats);
    if (st != PBDR_OK)
        return st;
    if (ao.method != PBDR_GRAD_PRB && ao.method != PBDR_GRAD_RB)
        return pbdr_fail(ctx, PBDR_ERROR_INVALID_ARGUMENT, "pbdr_adjoint_options.method %d is not a pbdr_grad_method",
                         (int)ao.method);
    if (ao.density != PBDR_DENSITY_POISSON && ao.density != PBDR_DENSITY_NULL_COLLISION &&
        ao.density != PBDR_DENSITY_DIFF_RATIO)
        return pbdr_fail(ctx, PBDR_ERROR_INVALID_ARGUMENT,
                         "pbdr_adjoint_options.density %d is not a pbdr_density_estimator", (int)ao.density);
    *o = (adjoint_options){.sensor = ao.sensor, .spp = ao.spp, .sample_first = ao.sample_first,
                           .sample_count = ao.sample_count, .seed = ao.seed, .method = ao.method,
                           .density = ao.density, .no_boundary = !ao.boundary, .boundary_spp = ao.edge_spp};
    return PBDR_OK;
}

static void write_adjoint_stats(pbdr_adjoint_stats *stats, const adjoint_stats *s)
{
    pbdr_adjoint_stats full = {.size = sizeof full, .seconds = s->seconds, .rays = s->rays,
                               .nonfinite = s->nonfinite, .boundary_seconds = s->boundary_seconds,
                               .moving_dropped = s->moving_dropped};
    abi_write(stats, &full, sizeof full);
}

pbdr_status pbdr_adjoint(pbdr_context *ctx, pbdr_scene *scene, const pbdr_adjoint_options *options,
                         const pbdr_image *dloss_dimage, pbdr_adjoint_stats *stats)
{
    if (!ctx || !scene || !dloss_dimage)
        return PBDR_ERROR_INVALID_ARGUMENT;
    adjoint_options o;
    pbdr_status st = read_adjoint_options(ctx, options, stats, &o);
    if (st == PBDR_OK)
        st = params_check_accepted(ctx, &scene->params);
    if (st != PBDR_OK)
        return st;
    adjoint_stats s;
    st = adjoint_render(ctx, scene, &o, image_of(dloss_dimage), &s);
    if (st == PBDR_OK && stats)
        write_adjoint_stats(stats, &s);
    return st;
}

pbdr_status pbdr_grad_step(pbdr_context *ctx, pbdr_scene *scene, const pbdr_adjoint_options *options,
                           pbdr_loss_type loss, const pbdr_image *target, float weight, double *loss_value,
                           pbdr_image **image_out, pbdr_adjoint_stats *stats)
{
    if (!ctx || !scene || !target)
        return PBDR_ERROR_INVALID_ARGUMENT;
    if (image_out)
        *image_out = NULL;
    grad_step_options g = {.loss = loss, .weight = weight};
    pbdr_status st = read_adjoint_options(ctx, options, stats, &g.adjoint);
    if (st != PBDR_OK)
        return st;
    if (loss != PBDR_LOSS_L2 && loss != PBDR_LOSS_L1 && loss != PBDR_LOSS_REL_L2)
        return pbdr_fail(ctx, PBDR_ERROR_INVALID_ARGUMENT, "pbdr_grad_step: loss %d is not a pbdr_loss_type",
                         (int)loss);
    if (!isfinite(weight))
        return pbdr_fail(ctx, PBDR_ERROR_NUMERIC, "pbdr_grad_step: the loss's weight is not finite");
    if ((st = params_check_accepted(ctx, &scene->params)) != PBDR_OK)
        return st;
    g.independent_seed = splitmix64(g.adjoint.seed ^ 0x6a09e667f3bcc908ull);
    double value = 0;
    image I = {0};
    adjoint_stats s = {0};
    st = grad_step(ctx, scene, &g, image_of(target), &value, image_out ? &I : NULL, NULL, &s);
    if (st == PBDR_OK && image_out) {
        if ((st = pbdr_image_create(ctx, 1, 1, 3, image_out)) != PBDR_OK)
            image_free(&I);
        else
            image_wrap_into(*image_out, &I);
    }
    if (st == PBDR_OK && loss_value)
        *loss_value = value;
    if (st == PBDR_OK && stats)
        write_adjoint_stats(stats, &s);
    return st;
}

struct pbdr_optimizer {
    adam adam;
    int distributed;
    grid_reg_weights reg;
};

void pbdr_optimizer_options_init_size(pbdr_optimizer_options *options, size_t size)
{
    /* lr 0: adam.h's default step */
    const pbdr_optimizer_options defaults = {.size = sizeof defaults, .lr = 0.f, .distributed = 0,
                                             .map = PBDR_MAP_LINEAR};
    abi_init(options, size, &defaults, sizeof defaults);
}

pbdr_status pbdr_optimizer_create(pbdr_context *ctx, pbdr_param *const *params, size_t count,
                                  const pbdr_optimizer_options *options, pbdr_optimizer **out)
{
    if (!ctx || !out || (count && !params))
        return PBDR_ERROR_INVALID_ARGUMENT;
    *out = NULL;
    pbdr_optimizer_options oo;
    pbdr_optimizer_options_init(&oo);
    pbdr_status st = options ? abi_read(ctx, "pbdr_optimizer_options", options, &oo, sizeof oo) : PBDR_OK;
    if (st != PBDR_OK)
        return st;
    pbdr_optimizer *o = calloc(1, sizeof *o);
    float *lr = calloc(count ? count : 1, sizeof *lr);
    if (!o || !lr) {
        free(o);
        free(lr);
        return pbdr_fail(ctx, PBDR_ERROR_OUT_OF_MEMORY, "optimizer: out of memory");
    }
    for (size_t i = 0; i < count; i++)
        lr[i] = oo.lr;
    if (oo.map != PBDR_MAP_LINEAR && oo.map != PBDR_MAP_LOG && oo.map != PBDR_MAP_SOFTPLUS)
        st = pbdr_fail(ctx, PBDR_ERROR_INVALID_ARGUMENT, "pbdr_optimizer_create: unknown map %d", (int)oo.map);
    else if (!(oo.tv >= 0.f) || !(oo.laplacian >= 0.f) || !(oo.sparsity >= 0.f))
        st = pbdr_fail(ctx, PBDR_ERROR_INVALID_ARGUMENT, "pbdr_optimizer_create: regulariser weights must be >= 0");
    if (st == PBDR_OK)
        st = adam_init(ctx, &o->adam, (param **)params, count, lr);
    if (st == PBDR_OK && (st = optimize_set_maps(ctx, &o->adam, (adam_map)oo.map, lr)) != PBDR_OK)
        adam_free(&o->adam);
    free(lr);
    if (st != PBDR_OK) {
        free(o);
        return st;
    }
    o->distributed = oo.distributed != 0;
    o->reg = (grid_reg_weights){.tv = oo.tv, .laplacian = oo.laplacian, .sparsity = oo.sparsity};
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
    for (size_t i = 0; i < opt->adam.count && st == PBDR_OK; i++)
        optimize_regularize(&opt->adam.slots[i].p, 1, &opt->reg, 1);
    return st == PBDR_OK ? adam_step(ctx, &opt->adam) : st;
}

pbdr_status pbdr_optimizer_set_lr_scale(pbdr_context *ctx, pbdr_optimizer *opt, float scale)
{
    if (!opt)
        return PBDR_ERROR_INVALID_ARGUMENT;
    if (!(scale > 0.f) || !isfinite(scale))
        return pbdr_fail(ctx, PBDR_ERROR_INVALID_ARGUMENT, "pbdr_optimizer_set_lr_scale: scale %g is not > 0",
                         (double)scale);
    opt->adam.lr_scale = scale;
    return PBDR_OK;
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

pbdr_status pbdr_distributed_finalize(pbdr_context *ctx)
{
    return distributed_finalize(ctx);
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

pbdr_status pbdr_param_grid_resample(pbdr_context *ctx, pbdr_scene *sc, pbdr_param *h, const int res[3],
                                     pbdr_optimizer *opt)
{
    if (!sc || !h || !res)
        return pbdr_fail(ctx, PBDR_ERROR_INVALID_ARGUMENT, "pbdr_param_grid_resample: no scene, parameter or "
                                                           "resolution");
    return optimize_upsample_grid(ctx, sc, P(h), res, opt ? &opt->adam : NULL);
}

pbdr_status pbdr_param_grid_resample_refined(pbdr_context *ctx, pbdr_scene *sc, pbdr_param *h, const int res[3],
                                             float refine, pbdr_optimizer *opt, size_t *bricks_kept)
{
    if (!sc || !h || !res)
        return pbdr_fail(ctx, PBDR_ERROR_INVALID_ARGUMENT, "pbdr_param_grid_resample_refined: no scene, parameter or "
                                                           "resolution");
    adam *a = opt ? &opt->adam : NULL;
    return optimize_upsample_grid_mapped(ctx, sc, P(h), res, a, 0, refine, bricks_kept);
}

int64_t pbdr_param_grid_voxel_offset(const pbdr_param *h, int i, int j, int k)
{
    const param *p = (const param *)h;
    if (!p || p->kind != PBDR_PARAM_GRID)
        return -1;
    const grid *g = p->owner;
    for (int a = 0; a < 3; a++) {
        int v = a == 0 ? i : a == 1 ? j : k;
        if ((long long)v < g->origin[a] || (long long)v >= (long long)g->origin[a] + g->res[a])
            return -1;
    }
    return grid_voxel_offset(g, i, j, k);
}

/* The optimisation loop: batches of views, Adam, coarse-to-fine grids and
 * checkpoints (see optimize.h). */
#include "optimize.h"

#include <errno.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <time.h>

#include <zlib.h>

#include "core/fileio.h"
#include "core/rng.h"
#include "distributed.h"
#include "fd.h"
#include "media/grid_resample.h"
#include "step.h"

/* The public map names (pbdr.h) are adam.h's maps. */
_Static_assert((int)ADAM_MAP_LINEAR == (int)PBDR_MAP_LINEAR && (int)ADAM_MAP_LOG == (int)PBDR_MAP_LOG &&
                   (int)ADAM_MAP_SOFTPLUS == (int)PBDR_MAP_SOFTPLUS,
               "adam_map and pbdr_param_map differ");

void optimize_options_init(optimize_options *o)
{
    memset(o, 0, sizeof *o);
    o->iterations = 100;
    o->spp = 4;
    o->loss = PBDR_LOSS_L2;
    o->method = PBDR_GRAD_PRB;
    o->density = PBDR_DENSITY_POISSON;
    o->upsample_lr_scale = 1.f;
    o->lr_decay = 1.f;
}

uint64_t optimize_seed(uint64_t seed, long it, int view, int pass)
{
    return splitmix64(splitmix64(splitmix64(seed) ^ (uint64_t)it) ^ ((uint64_t)view << 2 | (uint64_t)pass));
}

float optimize_lr_factor(const optimize_options *opt, long it)
{
    if (!(opt->lr_decay < 1.f) || opt->iterations < 2)
        return 1.f;
    long start = opt->iterations * 3 / 4;
    for (size_t k = 0; k < opt->upsample_count; k++)
        if (opt->upsample[k].iteration > start && opt->upsample[k].iteration < opt->iterations)
            start = opt->upsample[k].iteration;
    if (it <= start)
        return 1.f;
    double u = (double)(it - start) / (double)(opt->iterations - 1 - start);
    if (u > 1.0)
        u = 1.0;
    return (float)(opt->lr_decay + (1.0 - opt->lr_decay) * 0.5 * (1.0 + cos(3.14159265358979323846 * u)));
}

/* A piece's step (adjoint/step.h): its render's seed is pass 0 of the
 * view's, an adjoint of its own seed takes pass 1. */
static grad_step_options piece_step(const optimizer *o, const optimize_piece *pc, long it, int n)
{
    int v = o->views[pc->batch_index];
    return (grad_step_options){
        .adjoint = {.sensor = v, .spp = o->opt.spp, .sample_first = pc->first, .sample_count = pc->count,
                    .seed = optimize_seed(o->opt.seed, it, v, 0), .method = o->opt.method,
                    .density = o->opt.density},
        .loss = o->opt.loss, .weight = 1.f / (float)n, .independent = o->opt.independent,
        .independent_seed = optimize_seed(o->opt.seed, it, v, 1)};
}

int optimize_batch(uint64_t seed, long it, int sensor_count, int batch, int *views)
{
    if (batch <= 0 || batch >= sensor_count) {
        for (int v = 0; v < sensor_count; v++)
            views[v] = v;
        return sensor_count;
    }
    /* A partial Fisher-Yates shuffle from (seed, it), then sorted so views
     * render in a fixed order. */
    for (int v = 0; v < sensor_count; v++)
        views[v] = v;
    rng r = rng_seed(optimize_seed(seed, it, 0, 3), (uint64_t)it);
    for (int k = 0; k < batch; k++) {
        int j = k + (int)(rng_next_u32(&r) % (uint32_t)(sensor_count - k));
        int t = views[k];
        views[k] = views[j];
        views[j] = t;
    }
    for (int a = 1; a < batch; a++)
        for (int b = a; b > 0 && views[b - 1] > views[b]; b--) {
            int t = views[b];
            views[b] = views[b - 1];
            views[b - 1] = t;
        }
    return batch;
}

/* The first sample of the slice of rank r: floor(r T / size). */
static uint64_t share_start(int n, int spp, int r, int size)
{
    return (uint64_t)n * (uint64_t)spp * (uint64_t)r / (uint64_t)size;
}

int optimize_share(int n, int spp, int rank, int size, optimize_piece *out)
{
    uint64_t lo = share_start(n, spp, rank, size), hi = share_start(n, spp, rank + 1, size);
    int count = 0;
    for (int b = 0; b < n; b++) {
        uint64_t v0 = (uint64_t)b * (uint64_t)spp, v1 = v0 + (uint64_t)spp;
        uint64_t a = lo > v0 ? lo : v0, e = hi < v1 ? hi : v1;
        if (a < e)
            out[count++] = (optimize_piece){b, (int)(a - v0), (int)(e - a)};
    }
    return count;
}

int optimize_view_is_split(int n, int spp, int size, int b)
{
    uint64_t v0 = (uint64_t)b * (uint64_t)spp, v1 = v0 + (uint64_t)spp;
    for (int r = 1; r < size; r++) {
        uint64_t cut = share_start(n, spp, r, size);
        if (cut > v0 && cut < v1)
            return 1;
    }
    return 0;
}

static int compare_upsample(const void *a, const void *b)
{
    const optimize_upsample *x = a, *y = b;
    return x->iteration < y->iteration ? -1 : (x->iteration > y->iteration);
}

/* (Re)computes parameter i's carving mask on its current voxels and holds
 * them at 0. */
static pbdr_status carve_param(pbdr_context *ctx, optimizer *o, size_t i)
{
    param *p = o->opt.params[i];
    if (!o->carve_masks || p->kind != PBDR_PARAM_GRID)
        return PBDR_OK;
    free(o->carve_masks[i]);
    o->carve_masks[i] = NULL;
    size_t carved = 0;
    pbdr_status st = carve_mask(ctx, &o->carve, o->sc, p, &o->carve_masks[i], &carved);
    if (st == PBDR_OK)
        st = carve_apply(ctx, p, &o->adam, o->carve_masks[i]);
    o->carved = carved;
    return st;
}

pbdr_status optimizer_init(pbdr_context *ctx, optimizer *o, pbdr_scene *sc, const optimize_options *opt,
                           const image *targets)
{
    memset(o, 0, sizeof *o);
    if (!opt->params || opt->param_count == 0)
        return pbdr_fail(ctx, PBDR_ERROR_INVALID_ARGUMENT, "optimize: no parameters to optimise");
    if (sc->sensor_count == 0)
        return pbdr_fail(ctx, PBDR_ERROR_INVALID_ARGUMENT, "optimize: the scene has no sensor");
    if (opt->spp < 1 || opt->iterations < 0)
        return pbdr_fail(ctx, PBDR_ERROR_INVALID_ARGUMENT, "optimize: spp must be >= 1 and iterations >= 0");
    if (!(opt->lr_decay > 0.f && opt->lr_decay <= 1.f))
        return pbdr_fail(ctx, PBDR_ERROR_INVALID_ARGUMENT, "optimize: the learning rate's decay %g is not in (0, 1]",
                         (double)opt->lr_decay);
    for (size_t i = 0; i < sc->sensor_count; i++) {
        const sensor *s = &sc->sensors[i];
        if (targets[i].width != s->crop_w || targets[i].height != s->crop_h || targets[i].channels < 3)
            return pbdr_fail(ctx, PBDR_ERROR_INVALID_ARGUMENT,
                             "optimize: the target of view %zu is %dx%d with %d channels; the sensor renders %dx%d RGB",
                             i, targets[i].width, targets[i].height, targets[i].channels, s->crop_w, s->crop_h);
    }
    for (size_t i = 0; i < opt->upsample_count; i++)
        if (opt->upsample[i].res < 1 || opt->upsample[i].res > GRID_MAX_SIDE || opt->upsample[i].iteration < 0)
            return pbdr_fail(ctx, PBDR_ERROR_INVALID_ARGUMENT, "optimize: bad upsampling step %ld:%d",
                             opt->upsample[i].iteration, opt->upsample[i].res);
    o->sc = sc;
    o->opt = *opt;
    o->targets = targets;
    o->rank = opt->distributed ? distributed_rank() : 0;
    o->size = opt->distributed ? distributed_size() : 1;
    o->schedule = malloc((opt->upsample_count ? opt->upsample_count : 1) * sizeof *o->schedule);
    o->views = malloc(sc->sensor_count * sizeof *o->views);
    o->pieces = malloc(sc->sensor_count * sizeof *o->pieces);
    if (!o->schedule || !o->views || !o->pieces) {
        optimizer_free(o);
        return pbdr_fail(ctx, PBDR_ERROR_OUT_OF_MEMORY, "optimize: out of memory");
    }
    if (opt->upsample_count) {
        memcpy(o->schedule, opt->upsample, opt->upsample_count * sizeof *o->schedule);
        qsort(o->schedule, opt->upsample_count, sizeof *o->schedule, compare_upsample);
    }
    o->opt.upsample = o->schedule;
    pbdr_status st = PBDR_OK;
    for (size_t i = 0; i < opt->param_count && st == PBDR_OK; i++)
        st = param_enable_grad(ctx, opt->params[i]);
    if (st == PBDR_OK)
        st = adam_init(ctx, &o->adam, opt->params, opt->param_count, opt->lr_rel);
    if (st == PBDR_OK)
        st = optimize_set_maps(ctx, &o->adam, opt->map, opt->lr_rel);
    if (st == PBDR_OK && opt->carve > 0.f) {
        if (opt->map != ADAM_MAP_LINEAR)
            st = pbdr_fail(ctx, PBDR_ERROR_UNSUPPORTED, "optimize: carving holds voxels at 0, which a %s map "
                                                        "cannot reach: carve with the linear map",
                           opt->map == ADAM_MAP_LOG ? "log" : "softplus");
        else if (!(o->carve_masks = calloc(opt->param_count, sizeof *o->carve_masks)))
            st = pbdr_fail(ctx, PBDR_ERROR_OUT_OF_MEMORY, "optimize: out of memory");
        if (st == PBDR_OK)
            st = carve_classify(ctx, sc, opt->params, opt->param_count, targets, opt->carve, opt->spp > 8 ? opt->spp : 8,
                                opt->seed ^ 0xca7e5eedull, &o->carve);
        for (size_t i = 0; i < opt->param_count && st == PBDR_OK; i++)
            st = carve_param(ctx, o, i);
    }
    if (st != PBDR_OK)
        optimizer_free(o);
    return st;
}

pbdr_status optimize_set_maps(pbdr_context *ctx, adam *opt, adam_map map, const float *lr_rel)
{
    for (size_t i = 0; i < opt->count && map != ADAM_MAP_LINEAR; i++) {
        const param *p = opt->slots[i].p;
        if (p->kind != PBDR_PARAM_GRID || p->lo != 0.f || isfinite(p->hi))
            continue;
        pbdr_status st = adam_set_map(ctx, opt, i, map, lr_rel ? lr_rel[i] : 0.f);
        if (st != PBDR_OK)
            return st;
    }
    return PBDR_OK;
}

double optimize_regularize(param *const *params, size_t count, const grid_reg_weights *w, int add_grad)
{
    double total = 0;
    for (size_t i = 0; i < count; i++) {
        param *p = params[i];
        if (p->kind != PBDR_PARAM_GRID || !p->owner)
            continue;
        float top = 1.f;
        for (size_t k = 0; k < p->size; k++)
            top = fabsf(p->data[k]) > top ? fabsf(p->data[k]) : top;
        grid_reg_weights wi = *w;
        wi.tv_eps = 0.01f * top;
        total += grid_regularize(p->owner, p->data, &wi, add_grad ? p->grad : NULL);
    }
    return total;
}

/* Resamples every grid parameter for the schedule's entries at iteration it. */
static pbdr_status apply_schedule(pbdr_context *ctx, optimizer *o, long it)
{
    for (size_t k = 0; k < o->opt.upsample_count; k++) {
        if (o->schedule[k].iteration != it)
            continue;
        int res[3] = {o->schedule[k].res, o->schedule[k].res, o->schedule[k].res};
        for (size_t i = 0; i < o->opt.param_count; i++) {
            param *p = o->opt.params[i];
            if (p->kind != PBDR_PARAM_GRID)
                continue;
            const grid *g = p->owner;
            if (g->res[0] == res[0] && g->res[1] == res[1] && g->res[2] == res[2])
                continue;
            size_t kept = 0;
            pbdr_status st = optimize_upsample_grid_mapped(ctx, o->sc, p, res, &o->adam, o->opt.resample_theta,
                                                           o->opt.refine, &kept);
            if (st != PBDR_OK)
                return st;
            const grid *ng = p->owner;
            size_t all = (size_t)ng->bricks[0] * ng->bricks[1] * ng->bricks[2];
            o->bricks_kept = kept, o->bricks_all = all;
            if ((st = carve_param(ctx, o, i)) != PBDR_OK)
                return st;
            for (size_t s = 0; s < o->adam.count; s++)
                if (o->adam.slots[s].p == p)
                    o->adam.slots[s].lr *= o->opt.upsample_lr_scale;
        }
    }
    return PBDR_OK;
}

static double clock_seconds(clockid_t id)
{
    struct timespec t;
    clock_gettime(id, &t);
    return (double)t.tv_sec + 1e-9 * (double)t.tv_nsec;
}

static double seconds_now(void) { return clock_seconds(CLOCK_MONOTONIC); }

/* The processes agree on st before an exchange (distributed.h), so that a
 * failure on one of them ends the step everywhere instead of leaving the
 * others waiting in the exchange. */
static pbdr_status agree(pbdr_context *ctx, optimizer *o, pbdr_status st)
{
    if (o->size == 1)
        return st;
    double t0 = seconds_now();
    st = distributed_agree(ctx, st);
    o->timing.wait_seconds += seconds_now() - t0;
    return st;
}

/* Completes the images of views whose samples several processes share: each
 * holds its range's image (normalised by the film weight of all samples, see
 * pbdr_render_options), and their sum over the processes is the view's image.
 * Collective: every process calls it, st carrying how its renders went. */
static pbdr_status sum_split_images(pbdr_context *ctx, optimizer *o, int n, int pieces, image *images,
                                    pbdr_status st)
{
    size_t total = 0, *offset = malloc((size_t)n * sizeof *offset);
    if (!offset && st == PBDR_OK)
        st = pbdr_fail(ctx, PBDR_ERROR_OUT_OF_MEMORY, "optimize: out of memory");
    for (int b = 0; offset && b < n; b++) {
        const sensor *s = &o->sc->sensors[o->views[b]];
        offset[b] = total;
        if (optimize_view_is_split(n, o->opt.spp, o->size, b))
            total += (size_t)s->crop_w * s->crop_h * 3;
    }
    float *buf = total ? calloc(total, sizeof *buf) : NULL;
    if (total && !buf && st == PBDR_OK)
        st = pbdr_fail(ctx, PBDR_ERROR_OUT_OF_MEMORY, "optimize: out of memory for the shared images");
    for (int k = 0; k < pieces && buf && st == PBDR_OK; k++) {
        int b = o->pieces[k].batch_index;
        if (optimize_view_is_split(n, o->opt.spp, o->size, b))
            memcpy(buf + offset[b], images[k].data, (size_t)images[k].width * images[k].height * 3 * sizeof *buf);
    }
    st = agree(ctx, o, st);
    if (st == PBDR_OK && total) {
        double t0 = seconds_now();
        st = distributed_sum_floats(ctx, buf, total);
        o->timing.sum_seconds += seconds_now() - t0;
    }
    for (int k = 0; k < pieces && st == PBDR_OK && total; k++) {
        int b = o->pieces[k].batch_index;
        if (optimize_view_is_split(n, o->opt.spp, o->size, b))
            memcpy(images[k].data, buf + offset[b], (size_t)images[k].width * images[k].height * 3 * sizeof *buf);
    }
    free(buf);
    free(offset);
    return st;
}

pbdr_status optimizer_step(pbdr_context *ctx, optimizer *o, double *loss)
{
    long it = o->iteration;
    double t0 = seconds_now();
    pbdr_status st = apply_schedule(ctx, o, it);
    o->timing.upsample_seconds += seconds_now() - t0;
    t0 = seconds_now();
    params_zero_grad(&o->sc->params);
    /* Derived data now rather than in the first render, to time it here. */
    if (st == PBDR_OK)
        st = scene_prepare(ctx, o->sc);
    o->timing.update_seconds += seconds_now() - t0;
    if ((st = agree(ctx, o, st)) != PBDR_OK)
        return st;
    int n = optimize_batch(o->opt.seed, it, (int)o->sc->sensor_count, o->opt.batch, o->views);
    int pieces = optimize_share(n, o->opt.spp, o->rank, o->size, o->pieces);
    image *images = calloc(pieces ? (size_t)pieces : 1, sizeof *images);
    sample_store *kept = calloc(pieces ? (size_t)pieces : 1, sizeof *kept);
    double wall0 = seconds_now(), cpu0 = clock_seconds(CLOCK_PROCESS_CPUTIME_ID);
    if (!images || !kept)
        st = pbdr_fail(ctx, PBDR_ERROR_OUT_OF_MEMORY, "optimize: out of memory");
    /* The primal renders of this process's pieces first: a view whose
     * samples are shared needs the others' ranges before its loss. */
    for (int k = 0; k < pieces && st == PBDR_OK; k++) {
        grad_step_options g = piece_step(o, &o->pieces[k], it, n);
        st = grad_step_render(ctx, o->sc, &g, grad_step_reuses(o->sc, &g), &images[k], &kept[k], NULL);
    }
    if (o->size > 1) {
        o->timing.compute_seconds += seconds_now() - wall0;
        o->timing.compute_cpu_seconds += clock_seconds(CLOCK_PROCESS_CPUTIME_ID) - cpu0;
        st = sum_split_images(ctx, o, n, pieces, images, st);
        wall0 = seconds_now();
        cpu0 = clock_seconds(CLOCK_PROCESS_CPUTIME_ID);
    }
    double total = 0;
    for (int k = 0; k < pieces && st == PBDR_OK; k++) {
        /* The loss is the batch mean, so each view's image gradient carries
         * 1/n (the step's weight); a shared view's loss counts once. */
        const optimize_piece *pc = &o->pieces[k];
        grad_step_options g = piece_step(o, pc, it, n);
        double value = 0;
        st = grad_step_adjoint(ctx, o->sc, &g, &images[k], &kept[k], &o->targets[o->views[pc->batch_index]], &value,
                               NULL);
        if (st == PBDR_OK && pc->first == 0)
            total += value;
    }
    o->timing.compute_seconds += seconds_now() - wall0;
    o->timing.compute_cpu_seconds += clock_seconds(CLOCK_PROCESS_CPUTIME_ID) - cpu0;
    for (int k = 0; images && k < pieces; k++)
        image_free(&images[k]);
    for (int k = 0; kept && k < pieces; k++)
        sample_store_free(&kept[k]);
    free(images);
    free(kept);
    if (o->size > 1) {
        st = agree(ctx, o, st);
        t0 = seconds_now();
        for (size_t i = 0; i < o->opt.param_count && st == PBDR_OK; i++)
            st = distributed_sum_floats(ctx, o->opt.params[i]->grad, o->opt.params[i]->size);
        if (st == PBDR_OK)
            st = distributed_sum_doubles(ctx, &total, 1);
        o->timing.sum_seconds += seconds_now() - t0;
    }
    t0 = seconds_now();
    /* The regularisers are deterministic: every process adds the same
     * gradient after the sum, so the steps stay identical. */
    grid_reg_weights reg = {.tv = o->opt.tv, .laplacian = o->opt.laplacian, .sparsity = o->opt.sparsity};
    if (st == PBDR_OK)
        o->regularizer = optimize_regularize(o->opt.params, o->opt.param_count, &reg, 1);
    o->adam.lr_scale = optimize_lr_factor(&o->opt, it);
    if (st == PBDR_OK)
        st = adam_step(ctx, &o->adam);
    for (size_t i = 0; o->carve_masks && i < o->opt.param_count && st == PBDR_OK; i++)
        if (o->carve_masks[i])
            st = carve_apply(ctx, o->opt.params[i], &o->adam, o->carve_masks[i]);
    o->timing.update_seconds += seconds_now() - t0;
    if (st != PBDR_OK)
        return st;
    if (loss)
        *loss = total / n;
    o->iteration++;
    return PBDR_OK;
}

uint64_t optimizer_state_hash(const optimizer *o)
{
    /* 64-bit FNV-1a over 8-byte words: the check runs at checkpoints, on
     * grids of up to 10^8 voxels. */
    uint64_t h = 0xcbf29ce484222325ull;
    const uint64_t prime = 0x100000001b3ull;
    h = (h ^ (uint64_t)o->iteration) * prime;
    h = (h ^ (uint64_t)o->adam.step) * prime;
    for (size_t i = 0; i < o->adam.count; i++) {
        const adam_slot *sl = &o->adam.slots[i];
        const float *arrays[4] = {sl->p->data, sl->m, sl->v, sl->theta};
        for (int a = 0; a < (sl->theta ? 4 : 3); a++) {
            size_t n = sl->p->size, k = 0;
            for (; k + 2 <= n; k += 2) {
                uint64_t w;
                memcpy(&w, arrays[a] + k, sizeof w);
                h = (h ^ w) * prime;
            }
            if (k < n) {
                uint32_t w;
                memcpy(&w, arrays[a] + k, sizeof w);
                h = (h ^ w) * prime;
            }
            h = (h ^ n) * prime;
        }
    }
    return h;
}

pbdr_status optimizer_check_same(pbdr_context *ctx, const optimizer *o)
{
    if (o->size == 1)
        return PBDR_OK;
    return distributed_check_same(ctx, optimizer_state_hash(o), "the parameters or Adam's moments");
}

/* ------------------------------------------------------------ upsampling */

typedef struct moment_resample {
    const grid *from, *to;
} moment_resample;

static pbdr_status resample_moment(pbdr_context *ctx, void *user, const float *old, float *out)
{
    const moment_resample *m = user;
    return grid_resample_values(ctx, m->from, old, m->to, out);
}

pbdr_status optimize_upsample_grid(pbdr_context *ctx, pbdr_scene *sc, param *p, const int new_res[3], adam *opt)
{
    return optimize_upsample_grid_mapped(ctx, sc, p, new_res, opt, 0, 0.f, NULL);
}

/* The brick (x fastest) holding local voxel (i, j, k) of a grid with nb bricks per axis. */
static size_t brick_of(const int nb[3], int i, int j, int k)
{
    return (size_t)(i / GRID_BRICK) + (size_t)nb[0] * ((size_t)(j / GRID_BRICK) + (size_t)nb[1] * (size_t)(k / GRID_BRICK));
}

/* Which bricks of the resampled (dense) grid fresh the scene needs
 * (optimize.h, refine): a brick is wanted where a voxel's density exceeds
 * refine times the grid's largest, or where Adam's first moment m
 * (resampled onto fresh's voxels; NULL: none) says the loss falls as the
 * density grows (m below -refine times its largest magnitude); the wanted
 * bricks and their 26 neighbours are stored. The stored voxels keep
 * fresh's values; the others read the background. */
static pbdr_status refine_bricks(pbdr_context *ctx, const grid *fresh, const float *m, float refine, grid *out,
                                 size_t *kept)
{
    const int *nb = fresh->bricks, C = fresh->channels;
    size_t nbricks = (size_t)nb[0] * nb[1] * nb[2], voxels = (size_t)fresh->res[0] * fresh->res[1] * fresh->res[2];
    uint8_t *want = calloc(nbricks, 1), *keep = calloc(nbricks, 1);
    if (!want || !keep) {
        free(want), free(keep);
        return pbdr_fail(ctx, PBDR_ERROR_OUT_OF_MEMORY, "refine: out of memory for %zu bricks", nbricks);
    }
    float vmax = 0.f, mmax = 0.f;
    for (size_t v = 0; v < voxels; v++) {
        vmax = maxf(vmax, fresh->brick_data[v * C]);
        if (m)
            mmax = maxf(mmax, fabsf(m[v * C]));
    }
    const float *d = fresh->brick_data;
    for (int k = 0; k < fresh->res[2]; k++)
        for (int j = 0; j < fresh->res[1]; j++)
            for (int i = 0; i < fresh->res[0]; i++) {
                size_t v = ((size_t)k * fresh->res[1] + j) * fresh->res[0] + i;
                if (d[v * C] > refine * vmax || (m && m[v * C] < -refine * mmax))
                    want[brick_of(nb, i, j, k)] = 1;
            }
    *kept = 0;
    for (int z = 0; z < nb[2]; z++)
        for (int y = 0; y < nb[1]; y++)
            for (int x = 0; x < nb[0]; x++) {
                int any = 0;
                for (int dz = -1; dz <= 1 && !any; dz++)
                    for (int dy = -1; dy <= 1 && !any; dy++)
                        for (int dx = -1; dx <= 1 && !any; dx++) {
                            int a = x + dx, b = y + dy, c = z + dz;
                            any = a >= 0 && b >= 0 && c >= 0 && a < nb[0] && b < nb[1] && c < nb[2] &&
                                  want[(size_t)a + nb[0] * ((size_t)b + (size_t)nb[1] * c)];
                        }
                keep[(size_t)x + nb[0] * ((size_t)y + (size_t)nb[1] * z)] = (uint8_t)any;
                *kept += (size_t)any;
            }
    free(want);
    pbdr_status st = grid_create_empty(ctx, out, fresh->origin, fresh->res, C, fresh->background, fresh->outside);
    if (st == PBDR_OK)
        st = grid_reserve_bricks(ctx, out, *kept);
    if (st == PBDR_OK)
        st = grid_set_transform(ctx, out, &fresh->index_to_world);
    if (st == PBDR_OK && fresh->bounded)
        st = grid_set_world_bounds(ctx, out, fresh->bounds_min, fresh->bounds_max);
    out->nearest = fresh->nearest;
    for (int k = 0; k < fresh->res[2] && st == PBDR_OK; k++)
        for (int j = 0; j < fresh->res[1] && st == PBDR_OK; j++)
            for (int i = 0; i < fresh->res[0] && st == PBDR_OK; i++) {
                if (!keep[brick_of(nb, i, j, k)])
                    continue;
                size_t v = ((size_t)k * fresh->res[1] + j) * fresh->res[0] + i;
                st = grid_set_voxel(ctx, out, fresh->origin[0] + i, fresh->origin[1] + j, fresh->origin[2] + k,
                                    d + v * C);
            }
    free(keep);
    if (st != PBDR_OK)
        grid_free(out);
    return st;
}

pbdr_status optimize_upsample_grid_mapped(pbdr_context *ctx, pbdr_scene *sc, param *p, const int new_res[3],
                                          adam *opt, int resample_theta, float refine, size_t *bricks_kept)
{
    (void)sc;
    if (p->kind != PBDR_PARAM_GRID || !p->owner)
        return pbdr_fail(ctx, PBDR_ERROR_INVALID_ARGUMENT, "'%s' is not a grid parameter", p->name);
    if (!(refine >= 0.f && refine < 1.f))
        return pbdr_fail(ctx, PBDR_ERROR_INVALID_ARGUMENT, "'%s': refine %g is not in [0, 1)", p->name,
                         (double)refine);
    grid *g = p->owner;
    grid fresh;
    pbdr_status st = grid_resample(ctx, g, new_res, &fresh);
    if (st != PBDR_OK)
        return st;
    if (refine > 0.f) {
        /* Adam's first moment, on the new voxels, says where the loss wants density. */
        const adam_slot *slot = adam_slot_of(opt, p);
        float *m = NULL;
        if (slot && !(m = malloc(grid_stored_floats(&fresh) * sizeof *m)))
            st = pbdr_fail(ctx, PBDR_ERROR_OUT_OF_MEMORY, "'%s': out of memory", p->name);
        if (st == PBDR_OK && m)
            st = grid_resample_values(ctx, g, slot->m, &fresh, m);
        grid sparse;
        size_t kept = 0;
        if (st == PBDR_OK)
            st = refine_bricks(ctx, &fresh, m, refine, &sparse, &kept);
        free(m);
        grid_free(&fresh);
        if (st != PBDR_OK)
            return st;
        fresh = sparse;
        if (bricks_kept)
            *bricks_kept = kept;
    } else if (bricks_kept) {
        *bricks_kept = fresh.brick_count;
    }
    size_t new_size = grid_stored_floats(&fresh);
    /* The moments are resampled from the old grid's layout while it still exists. */
    moment_resample mr = {g, &fresh};
    if (opt && (st = adam_resize(ctx, opt, p, new_size, resample_moment, &mr, fresh.brick_data, resample_theta)) !=
                   PBDR_OK) {
        grid_free(&fresh);
        return st;
    }
    float *grad = calloc(new_size ? new_size : 1, sizeof *grad);
    if (!grad) {
        grid_free(&fresh);
        return pbdr_fail(ctx, PBDR_ERROR_OUT_OF_MEMORY, "'%s': out of memory for %zu gradient values", p->name,
                         new_size);
    }
    /* Swap the contents, keeping the struct (and so every pointer to it). */
    uint64_t version = g->version;
    if (p->own_grad) { /* a caller's buffer stood in: back to ours (then replaced) */
        p->grad = p->own_grad;
        p->own_grad = NULL;
    }
    int had_grad = p->grad != NULL;
    grid_free(g);
    *g = fresh;
    g->version = version + 1;
    free(p->grad);
    p->grad = had_grad ? grad : NULL;
    if (!had_grad)
        free(grad);
    g->grad = p->grad;
    if (p->grad_slot)
        *p->grad_slot = p->grad;
    p->data = g->brick_data;
    p->size = new_size;
    memcpy(p->shape, g->res, sizeof p->shape);
    return PBDR_OK;
}

double optimize_grid_rmse(const grid *current, const grid *truth)
{
    double sum = 0;
    size_t n = 0;
    float a[3], b[3];
    for (int k = 0; k < current->res[2]; k++)
        for (int j = 0; j < current->res[1]; j++)
            for (int i = 0; i < current->res[0]; i++) {
                int x = current->origin[0] + i, y = current->origin[1] + j, z = current->origin[2] + k;
                grid_voxel(current, x, y, z, a);
                grid_eval(truth, mat4_point(&current->index_to_world, v3((float)x, (float)y, (float)z)), b);
                double d = (double)a[0] - b[0];
                sum += d * d;
                n++;
            }
    return n ? sqrt(sum / (double)n) : 0.0;
}

double optimize_grid_empty_share(const grid *current, const grid *truth, float empty_level)
{
    double mass = 0, empty = 0;
    float a[3], b[3];
    for (int k = 0; k < current->res[2]; k++)
        for (int j = 0; j < current->res[1]; j++)
            for (int i = 0; i < current->res[0]; i++) {
                int x = current->origin[0] + i, y = current->origin[1] + j, z = current->origin[2] + k;
                grid_voxel(current, x, y, z, a);
                grid_eval(truth, mat4_point(&current->index_to_world, v3((float)x, (float)y, (float)z)), b);
                mass += a[0];
                if (b[0] <= empty_level)
                    empty += a[0];
            }
    return mass > 0 ? empty / mass : NAN;
}

double optimize_texture_rmse(const param *p, const image *truth)
{
    size_t n = (size_t)p->shape[0] * p->shape[1];
    if (p->kind != PBDR_PARAM_TEXTURE || truth->height != p->shape[0] || truth->width != p->shape[1] ||
        truth->channels < 3 || n == 0)
        return NAN;
    double sum = 0;
    for (size_t i = 0; i < n; i++)
        for (int c = 0; c < 3; c++) {
            double d = (double)p->data[3 * i + c] - truth->data[i * truth->channels + c];
            sum += d * d;
        }
    return sqrt(sum / (3.0 * (double)n));
}

/* ------------------------------------------------------------ checkpoints
 *
 * A checkpoint is a magic, then sections, each
 *     char tag[4]; uint64 length; length bytes of payload; uint32 crc
 * where crc is the CRC-32 of the tag, the length and the payload (host byte
 * order, as the payload's numbers: checkpoints resume on the machine, or
 * the cluster, that wrote them). The sections are HEAD (iteration, seed,
 * parameter count, extra size), one PARM per parameter (its size, kind,
 * grid resolution, name and values), ADAM (the optimiser's moments and
 * step, as adam_save writes them), XTRA (the caller's bytes) and END.
 * (empty). A checkpoint is read only after every section's CRC has been
 * recomputed and found equal, so a flipped bit anywhere is refused before
 * any of it is used; optimizer_checkpoint_save reads each file back the
 * same way before it is put in place. */

static const char checkpoint_magic[8] = {'P', 'B', 'D', 'R', 'O', 'P', 'T', '2'};
static const char checkpoint_magic_v1[8] = {'P', 'B', 'D', 'R', 'O', 'P', 'T', '1'};

typedef struct checkpoint_header {
    int64_t iteration;
    uint64_t seed;
    uint64_t param_count;
    uint64_t extra_size;
} checkpoint_header;

typedef struct checkpoint_param {
    uint64_t size;
    int32_t kind;
    int32_t res[3];           /* grids: the resolution; else 0 */
    uint32_t name_len;
} checkpoint_param;

#define CHECKPOINT_TAG_BYTES 4
#define CHECKPOINT_SECTION_HEAD (CHECKPOINT_TAG_BYTES + sizeof(uint64_t))
/* HEAD, a PARM per parameter (at most OPT_MAX_PARAMS of the CLI's 64, and
 * then some), ADAM, XTRA, END. */
#define CHECKPOINT_MAX_SECTIONS 1024

/* The stream sections are written through: every byte goes on to the
 * checkpoint file (out; NULL only counts) and into the running CRC. */
typedef struct checkpoint_sink {
    FILE *out;
    uint32_t crc;
    uint64_t bytes;
    int failed;
} checkpoint_sink;

static ssize_t checkpoint_sink_write(void *cookie, const char *buf, size_t size)
{
    checkpoint_sink *s = cookie;
    for (size_t k = 0; k < size;) {
        uInt part = size - k > (1u << 30) ? (1u << 30) : (uInt)(size - k);
        s->crc = (uint32_t)crc32(s->crc, (const Bytef *)buf + k, part);
        k += part;
    }
    s->bytes += size;
    if (s->out && fwrite(buf, 1, size, s->out) != size) {
        s->failed = 1;
        return -1;
    }
    return (ssize_t)size;
}

static FILE *checkpoint_sink_open(checkpoint_sink *s, FILE *out)
{
    memset(s, 0, sizeof *s);
    s->out = out;
    s->crc = (uint32_t)crc32(0L, Z_NULL, 0);
    cookie_io_functions_t io = {.read = NULL, .write = checkpoint_sink_write, .seek = NULL, .close = NULL};
    return fopencookie(s, "w", io);
}

typedef struct checkpoint_writer {
    FILE *fp;                 /* through sink, onto the checkpoint file */
    checkpoint_sink sink;
    uint64_t section_start, section_length;
    uint32_t crcs[CHECKPOINT_MAX_SECTIONS]; /* each section's CRC, for the read-back check */
    size_t sections;
    int ok;
} checkpoint_writer;

static void checkpoint_section_begin(checkpoint_writer *w, const char *tag, uint64_t length)
{
    if (!w->ok || w->sections == CHECKPOINT_MAX_SECTIONS) {
        w->ok = 0;
        return;
    }
    w->ok = fflush(w->fp) == 0;
    w->sink.crc = (uint32_t)crc32(0L, Z_NULL, 0);
    w->section_start = w->sink.bytes;
    w->section_length = length;
    w->ok = w->ok && fwrite(tag, 1, CHECKPOINT_TAG_BYTES, w->fp) == CHECKPOINT_TAG_BYTES &&
            fwrite(&length, sizeof length, 1, w->fp) == 1;
}

static void checkpoint_section_data(checkpoint_writer *w, const void *data, size_t size, size_t count)
{
    w->ok = w->ok && (count == 0 || fwrite(data, size, count, w->fp) == count);
}

/* The section must have exactly the length its head announced. */
static void checkpoint_section_end(checkpoint_writer *w)
{
    w->ok = w->ok && fflush(w->fp) == 0 &&
            w->sink.bytes - w->section_start == CHECKPOINT_SECTION_HEAD + w->section_length;
    uint32_t crc = w->sink.crc;
    w->ok = w->ok && fwrite(&crc, sizeof crc, 1, w->fp) == 1 && fflush(w->fp) == 0;
    if (w->ok)
        w->crcs[w->sections++] = crc;
}

/* The section tags in the order a checkpoint of n parameters has them. */
static const char *checkpoint_expected_tag(size_t section, uint64_t params)
{
    if (section == 0)
        return "HEAD";
    if (section <= params)
        return "PARM";
    static const char *const tail[3] = {"ADAM", "XTRA", "END."};
    return section - params - 1 < 3 ? tail[section - params - 1] : NULL;
}

/* Walks every section of the checkpoint at path, recomputing its CRC, and
 * fills *h from HEAD; messages name shown. With expect, the CRCs must also
 * be the ones recorded while writing (the read-back check of a new file). */
static pbdr_status checkpoint_walk(pbdr_context *ctx, const char *path, const char *shown, checkpoint_header *h,
                                   const checkpoint_writer *expect)
{
    FILE *fp = fopen(path, "rb");
    if (!fp)
        return pbdr_fail(ctx, PBDR_ERROR_IO, "%s: cannot open the checkpoint: %s", shown, strerror(errno));
    struct stat sb;
    char magic[8];
    pbdr_status st = PBDR_OK;
    if (fstat(fileno(fp), &sb) != 0 || fread(magic, sizeof magic, 1, fp) != 1)
        st = pbdr_fail(ctx, PBDR_ERROR_PARSE, "%s: not a pbdr optimisation checkpoint", shown);
    else if (memcmp(magic, checkpoint_magic_v1, sizeof magic) == 0)
        st = pbdr_fail(ctx, PBDR_ERROR_PARSE, "%s: a checkpoint of an older pbdr, without checksums; it cannot be "
                       "verified, so it is not resumed from", shown);
    else if (memcmp(magic, checkpoint_magic, sizeof magic) != 0)
        st = pbdr_fail(ctx, PBDR_ERROR_PARSE, "%s: not a pbdr optimisation checkpoint", shown);
    enum { BLOCK = 1 << 20 };
    unsigned char *buf = st == PBDR_OK ? malloc(BLOCK) : NULL;
    if (st == PBDR_OK && !buf)
        st = pbdr_fail(ctx, PBDR_ERROR_OUT_OF_MEMORY, "%s: out of memory", shown);
    uint64_t remaining = (uint64_t)sb.st_size - sizeof magic, params = 0;
    memset(h, 0, sizeof *h);
    for (size_t k = 0; st == PBDR_OK; k++) {
        const char *want = checkpoint_expected_tag(k, params);
        char tag[CHECKPOINT_TAG_BYTES + 1] = {0};
        uint64_t length = 0;
        if (!want) {
            if (remaining)
                st = pbdr_fail(ctx, PBDR_ERROR_PARSE, "%s: %llu bytes after the checkpoint's end (corrupt)", shown,
                               (unsigned long long)remaining);
            break;
        }
        if (remaining < CHECKPOINT_SECTION_HEAD + sizeof(uint32_t) ||
            fread(tag, 1, CHECKPOINT_TAG_BYTES, fp) != CHECKPOINT_TAG_BYTES ||
            fread(&length, sizeof length, 1, fp) != 1) {
            st = pbdr_fail(ctx, PBDR_ERROR_PARSE, "%s: truncated checkpoint (section %s missing)", shown, want);
            break;
        }
        remaining -= CHECKPOINT_SECTION_HEAD;
        if (memcmp(tag, want, CHECKPOINT_TAG_BYTES) != 0 || length > remaining - sizeof(uint32_t)) {
            st = pbdr_fail(ctx, PBDR_ERROR_PARSE, "%s: corrupt checkpoint (section %zu should be %s of at most %llu "
                           "bytes)", shown, k, want, (unsigned long long)(remaining - sizeof(uint32_t)));
            break;
        }
        uint32_t crc = (uint32_t)crc32(0L, Z_NULL, 0);
        crc = (uint32_t)crc32(crc, (const Bytef *)tag, CHECKPOINT_TAG_BYTES);
        crc = (uint32_t)crc32(crc, (const Bytef *)&length, sizeof length);
        unsigned char head[sizeof(checkpoint_header)];
        for (uint64_t done = 0; done < length;) {
            size_t n = length - done < BLOCK ? (size_t)(length - done) : BLOCK;
            if (fread(buf, 1, n, fp) != n) {
                st = pbdr_fail(ctx, PBDR_ERROR_IO, "%s: read error in section %s", shown, want);
                break;
            }
            if (k == 0 && done == 0)
                memcpy(head, buf, n < sizeof head ? n : sizeof head);
            crc = (uint32_t)crc32(crc, buf, (uInt)n);
            done += n;
        }
        uint32_t stored = 0;
        if (st == PBDR_OK && fread(&stored, sizeof stored, 1, fp) != 1)
            st = pbdr_fail(ctx, PBDR_ERROR_IO, "%s: read error in section %s", shown, want);
        if (st != PBDR_OK)
            break;
        remaining -= length + sizeof(uint32_t);
        if (stored != crc || (expect && (k >= expect->sections || expect->crcs[k] != crc))) {
            st = pbdr_fail(ctx, PBDR_ERROR_PARSE, "%s: checksum mismatch in section %zu (%s): the checkpoint is "
                           "corrupt", shown, k, want);
            break;
        }
        if (k == 0) {
            if (length != sizeof head) {
                st = pbdr_fail(ctx, PBDR_ERROR_PARSE, "%s: corrupt checkpoint (its head has %llu bytes)", shown,
                               (unsigned long long)length);
                break;
            }
            memcpy(h, head, sizeof *h);
            if (h->iteration < 0 || h->param_count >= CHECKPOINT_MAX_SECTIONS - 4) {
                st = pbdr_fail(ctx, PBDR_ERROR_PARSE, "%s: corrupt checkpoint (iteration %lld, %llu parameters)",
                               shown, (long long)h->iteration, (unsigned long long)h->param_count);
                break;
            }
            params = h->param_count;
        }
    }
    free(buf);
    fclose(fp);
    return st;
}

/* atomic_file_verify_fn: the new checkpoint must walk with the CRCs its
 * writer computed. */
static pbdr_status checkpoint_verify_written(pbdr_context *ctx, const char *written, const char *path, void *user)
{
    checkpoint_header h;
    pbdr_status st = checkpoint_walk(ctx, written, path, &h, user);
    if (st != PBDR_OK)
        return atomic_file_verify_failed(ctx, written, path, st);
    return PBDR_OK;
}

/* Bytes adam_save writes for o's optimiser (a dry run into a counting sink). */
static pbdr_status checkpoint_adam_bytes(pbdr_context *ctx, const optimizer *o, uint64_t *bytes)
{
    checkpoint_sink count;
    FILE *fp = checkpoint_sink_open(&count, NULL);
    if (!fp)
        return pbdr_fail(ctx, PBDR_ERROR_OUT_OF_MEMORY, "out of memory");
    pbdr_status st = adam_save(ctx, &o->adam, fp);
    fclose(fp);
    *bytes = count.bytes;
    return st;
}

pbdr_status optimizer_checkpoint_save(pbdr_context *ctx, const optimizer *o, const char *path,
                                      const char *previous_path, const void *extra, size_t extra_size)
{
    uint64_t adam_bytes = 0;
    pbdr_status st = checkpoint_adam_bytes(ctx, o, &adam_bytes);
    if (st != PBDR_OK)
        return st;
    checkpoint_writer *w = calloc(1, sizeof *w);
    if (!w)
        return pbdr_fail(ctx, PBDR_ERROR_OUT_OF_MEMORY, "%s: out of memory", path);
    atomic_file af;
    if ((st = atomic_file_open(ctx, path, &af)) != PBDR_OK) {
        free(w);
        return st;
    }
    if (previous_path && (st = atomic_file_keep_previous(ctx, &af, previous_path)) != PBDR_OK) {
        atomic_file_abort(&af);
        free(w);
        return st;
    }
    w->ok = fwrite(checkpoint_magic, sizeof checkpoint_magic, 1, af.fp) == 1;
    w->fp = w->ok ? checkpoint_sink_open(&w->sink, af.fp) : NULL;
    w->ok = w->fp != NULL;

    checkpoint_header h = {o->iteration, o->opt.seed, o->opt.param_count, extra_size};
    checkpoint_section_begin(w, "HEAD", sizeof h);
    checkpoint_section_data(w, &h, sizeof h, 1);
    checkpoint_section_end(w);
    for (size_t i = 0; i < o->opt.param_count && w->ok; i++) {
        const param *p = o->opt.params[i];
        /* memset: the struct's tail padding is written too, and must not
         * carry stack garbage (checkpoints of identical runs are identical). */
        checkpoint_param cp;
        memset(&cp, 0, sizeof cp);
        cp.size = p->size;
        cp.kind = p->kind;
        cp.name_len = (uint32_t)strlen(p->name);
        if (p->kind == PBDR_PARAM_GRID)
            memcpy(cp.res, ((const grid *)p->owner)->res, sizeof cp.res);
        checkpoint_section_begin(w, "PARM", sizeof cp + cp.name_len + p->size * sizeof(float));
        checkpoint_section_data(w, &cp, sizeof cp, 1);
        checkpoint_section_data(w, p->name, 1, cp.name_len);
        checkpoint_section_data(w, p->data, sizeof(float), p->size);
        checkpoint_section_end(w);
    }
    checkpoint_section_begin(w, "ADAM", adam_bytes);
    if (w->ok && (st = adam_save(ctx, &o->adam, w->fp)) != PBDR_OK)
        w->ok = 0;
    checkpoint_section_end(w);
    checkpoint_section_begin(w, "XTRA", extra_size);
    checkpoint_section_data(w, extra, 1, extra_size);
    checkpoint_section_end(w);
    checkpoint_section_begin(w, "END.", 0);
    checkpoint_section_end(w);
    if (w->fp && fclose(w->fp) != 0)
        w->ok = 0;
    if (!w->ok || w->sink.failed || ferror(af.fp)) {
        atomic_file_abort(&af);
        free(w);
        return st != PBDR_OK ? st : pbdr_fail(ctx, PBDR_ERROR_IO, "%s: cannot write the checkpoint", path);
    }
    st = atomic_file_commit_verified(ctx, &af, checkpoint_verify_written, w);
    free(w);
    return st;
}

pbdr_status optimizer_checkpoint_verify(pbdr_context *ctx, const char *path, long *iteration, uint64_t *seed)
{
    checkpoint_header h;
    pbdr_status st = checkpoint_walk(ctx, path, path, &h, NULL);
    if (st != PBDR_OK)
        return st;
    if (iteration)
        *iteration = (long)h.iteration;
    if (seed)
        *seed = h.seed;
    return PBDR_OK;
}

static pbdr_status checkpoint_mismatch(pbdr_context *ctx, const char *path, const char *what)
{
    return pbdr_fail(ctx, PBDR_ERROR_PARSE, "%s: %s", path, what);
}

/* Reads the head of the next section (whose CRC checkpoint_walk checked)
 * and checks its tag; *end receives the offset its payload ends at. */
static int checkpoint_section_open(FILE *fp, const char *tag, long *end)
{
    char got[CHECKPOINT_TAG_BYTES];
    uint64_t length;
    if (fread(got, 1, sizeof got, fp) != sizeof got || fread(&length, sizeof length, 1, fp) != 1 ||
        memcmp(got, tag, sizeof got) != 0)
        return 0;
    long at = ftell(fp);
    *end = at + (long)length;
    return at >= 0;
}

/* The payload was read exactly; steps over the CRC. */
static int checkpoint_section_close(FILE *fp, long end)
{
    uint32_t crc;
    return ftell(fp) == end && fread(&crc, sizeof crc, 1, fp) == 1;
}

pbdr_status optimizer_checkpoint_load(pbdr_context *ctx, optimizer *o, const char *path, void **extra,
                                      size_t *extra_size)
{
    if (extra)
        *extra = NULL;
    if (extra_size)
        *extra_size = 0;
    /* Nothing is used before every section has been checked. */
    checkpoint_header h;
    pbdr_status st = checkpoint_walk(ctx, path, path, &h, NULL);
    if (st != PBDR_OK)
        return st;
    if (h.param_count != o->opt.param_count)
        return checkpoint_mismatch(ctx, path, "the checkpoint holds other parameters than this run optimises");
    if (h.extra_size > ((uint64_t)1 << 30))
        return checkpoint_mismatch(ctx, path, "corrupt checkpoint");
    FILE *fp = fopen(path, "rb");
    if (!fp)
        return pbdr_fail(ctx, PBDR_ERROR_IO, "%s: cannot open the checkpoint", path);
    long end = 0;
    if (fseek(fp, (long)(sizeof checkpoint_magic + CHECKPOINT_SECTION_HEAD + sizeof h + sizeof(uint32_t)),
              SEEK_SET) != 0)
        st = checkpoint_mismatch(ctx, path, "truncated checkpoint");
    /* Bring the grids to the resolution the run had reached; their values
     * and the moments are then overwritten by the checkpoint's. */
    for (long it = 0; it < h.iteration && st == PBDR_OK; it++)
        st = apply_schedule(ctx, o, it);
    for (size_t i = 0; i < o->opt.param_count && st == PBDR_OK; i++) {
        param *p = o->opt.params[i];
        checkpoint_param cp;
        char name[1024];
        if (!checkpoint_section_open(fp, "PARM", &end) || fread(&cp, sizeof cp, 1, fp) != 1 ||
            cp.name_len >= sizeof name || fread(name, 1, cp.name_len, fp) != cp.name_len) {
            st = checkpoint_mismatch(ctx, path, "corrupt checkpoint (a parameter section)");
            break;
        }
        name[cp.name_len] = '\0';
        int same_res = p->kind != PBDR_PARAM_GRID || memcmp(cp.res, ((const grid *)p->owner)->res, sizeof cp.res) == 0;
        if (strcmp(name, p->name) != 0 || cp.kind != (int32_t)p->kind || cp.size != p->size || !same_res) {
            st = pbdr_fail(ctx, PBDR_ERROR_PARSE,
                           "%s: parameter %zu is '%s' with %llu values in the checkpoint, but '%s' with %zu values "
                           "here (same scene, --param and --upsample needed to resume)",
                           path, i, name, (unsigned long long)cp.size, p->name, p->size);
            break;
        }
        if (fread(p->data, sizeof(float), p->size, fp) != p->size || !checkpoint_section_close(fp, end))
            st = checkpoint_mismatch(ctx, path, "corrupt checkpoint (a parameter section)");
        else
            st = param_changed(ctx, p);
    }
    if (st == PBDR_OK && !checkpoint_section_open(fp, "ADAM", &end))
        st = checkpoint_mismatch(ctx, path, "corrupt checkpoint (the optimiser section)");
    if (st == PBDR_OK)
        st = adam_load(ctx, &o->adam, fp, path);
    if (st == PBDR_OK && !checkpoint_section_close(fp, end))
        st = checkpoint_mismatch(ctx, path, "the checkpoint's optimiser state does not match the parameters");
    char *bytes = NULL;
    if (st == PBDR_OK && !(bytes = malloc(h.extra_size ? h.extra_size : 1)))
        st = pbdr_fail(ctx, PBDR_ERROR_OUT_OF_MEMORY, "%s: out of memory", path);
    if (st == PBDR_OK && (!checkpoint_section_open(fp, "XTRA", &end) ||
                          (h.extra_size && fread(bytes, 1, h.extra_size, fp) != h.extra_size) ||
                          !checkpoint_section_close(fp, end)))
        st = checkpoint_mismatch(ctx, path, "corrupt checkpoint (the caller's section)");
    fclose(fp);
    if (st != PBDR_OK) {
        free(bytes);
        return st;
    }
    o->iteration = h.iteration;
    o->opt.seed = h.seed;
    if (extra) {
        *extra = bytes;
        *extra_size = h.extra_size;
    } else {
        free(bytes);
    }
    return PBDR_OK;
}

void optimizer_free(optimizer *o)
{
    for (size_t i = 0; o->carve_masks && i < o->opt.param_count; i++)
        free(o->carve_masks[i]);
    free(o->carve_masks);
    carve_views_free(&o->carve);
    adam_free(&o->adam);
    free(o->schedule);
    free(o->views);
    free(o->pieces);
    memset(o, 0, sizeof *o);
}

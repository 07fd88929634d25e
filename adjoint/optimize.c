/* The optimisation loop: batches of views, Adam, coarse-to-fine grids and
 * checkpoints (see optimize.h). */
#include "optimize.h"

#include <math.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "core/fileio.h"
#include "core/rng.h"
#include "distributed.h"
#include "fd.h"
#include "media/grid_resample.h"

void optimize_options_init(optimize_options *o)
{
    memset(o, 0, sizeof *o);
    o->iterations = 100;
    o->spp = 4;
    o->loss = LOSS_L2;
    o->method = GRAD_PRB;
    o->density = DENSITY_DIFF_RATIO;
    o->upsample_lr_scale = 1.f;
}

uint64_t optimize_seed(uint64_t seed, long it, int view, int pass)
{
    return splitmix64(splitmix64(splitmix64(seed) ^ (uint64_t)it) ^ ((uint64_t)view << 2 | (uint64_t)pass));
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
    memcpy(o->schedule, opt->upsample, opt->upsample_count * sizeof *o->schedule);
    qsort(o->schedule, opt->upsample_count, sizeof *o->schedule, compare_upsample);
    o->opt.upsample = o->schedule;
    pbdr_status st = PBDR_OK;
    for (size_t i = 0; i < opt->param_count && st == PBDR_OK; i++)
        st = param_enable_grad(ctx, opt->params[i]);
    if (st == PBDR_OK)
        st = adam_init(ctx, &o->adam, opt->params, opt->param_count, opt->lr_rel);
    if (st != PBDR_OK)
        optimizer_free(o);
    return st;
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
            if (p->kind != PARAM_GRID)
                continue;
            const grid *g = p->owner;
            if (g->res[0] == res[0] && g->res[1] == res[1] && g->res[2] == res[2])
                continue;
            pbdr_status st = optimize_upsample_grid(ctx, o->sc, p, res, &o->adam);
            if (st != PBDR_OK)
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
    double wall0 = seconds_now(), cpu0 = clock_seconds(CLOCK_PROCESS_CPUTIME_ID);
    if (!images)
        st = pbdr_fail(ctx, PBDR_ERROR_OUT_OF_MEMORY, "optimize: out of memory");
    /* The primal renders of this process's pieces first: a view whose
     * samples are shared needs the others' ranges before its loss. */
    for (int k = 0; k < pieces && st == PBDR_OK; k++) {
        const optimize_piece *pc = &o->pieces[k];
        pbdr_render_options ropt;
        pbdr_render_options_init(&ropt);
        ropt.sensor = o->views[pc->batch_index];
        ropt.spp = o->opt.spp;
        ropt.seed = optimize_seed(o->opt.seed, it, ropt.sensor, 0);
        ropt.seed_set = 1;
        ropt.sample_first = pc->first;
        ropt.sample_count = pc->count;
        st = render_rgb(ctx, o->sc, &ropt, &images[k], NULL);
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
        const optimize_piece *pc = &o->pieces[k];
        int v = o->views[pc->batch_index];
        image dI = {0};
        double value = 0;
        st = loss_eval(ctx, o->opt.loss, &images[k], &o->targets[v], &value, &dI);
        if (st == PBDR_OK) {
            /* The loss is the batch mean, so each view's image gradient
             * carries 1/n; a shared view's loss counts once. */
            if (pc->first == 0)
                total += value;
            for (size_t i = 0; i < (size_t)dI.width * dI.height * 3; i++)
                dI.data[i] *= 1.f / (float)n;
            /* The adjoint pass gets its own seed: an unbiased gradient of the
             * expected loss needs dL/dI and dI/dtheta estimated independently. */
            adjoint_options aopt = {.sensor = v, .spp = o->opt.spp, .sample_first = pc->first,
                                    .sample_count = pc->count, .seed = optimize_seed(o->opt.seed, it, v, 1),
                                    .method = o->opt.method, .density = o->opt.density};
            st = adjoint_render(ctx, o->sc, &aopt, &dI, NULL);
        }
        image_free(&dI);
    }
    o->timing.compute_seconds += seconds_now() - wall0;
    o->timing.compute_cpu_seconds += clock_seconds(CLOCK_PROCESS_CPUTIME_ID) - cpu0;
    for (int k = 0; images && k < pieces; k++)
        image_free(&images[k]);
    free(images);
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
    if (st == PBDR_OK)
        st = adam_step(ctx, &o->adam);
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
        const float *arrays[3] = {sl->p->data, sl->m, sl->v};
        for (int a = 0; a < 3; a++) {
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
    (void)sc;
    if (p->kind != PARAM_GRID || !p->owner)
        return pbdr_fail(ctx, PBDR_ERROR_INVALID_ARGUMENT, "'%s' is not a grid parameter", p->name);
    grid *g = p->owner;
    grid fresh;
    pbdr_status st = grid_resample(ctx, g, new_res, &fresh);
    if (st != PBDR_OK)
        return st;
    size_t new_size = fresh.brick_count * GRID_BRICK_VOXELS * (size_t)fresh.channels;
    /* The moments are resampled from the old grid's layout while it still exists. */
    moment_resample mr = {g, &fresh};
    if (opt && (st = adam_resize(ctx, opt, p, new_size, resample_moment, &mr)) != PBDR_OK) {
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

double optimize_texture_rmse(const param *p, const image *truth)
{
    size_t n = (size_t)p->shape[0] * p->shape[1];
    if (p->kind != PARAM_TEXTURE || truth->height != p->shape[0] || truth->width != p->shape[1] ||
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

/* ------------------------------------------------------------ checkpoints */

static const char checkpoint_magic[8] = {'P', 'B', 'D', 'R', 'O', 'P', 'T', '1'};
static const char checkpoint_end[8] = {'P', 'B', 'D', 'R', 'E', 'N', 'D', '1'};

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

pbdr_status optimizer_checkpoint_save(pbdr_context *ctx, const optimizer *o, const char *path, const void *extra,
                                      size_t extra_size)
{
    atomic_file af;
    pbdr_status st = atomic_file_open(ctx, path, &af);
    if (st != PBDR_OK)
        return st;
    checkpoint_header h = {o->iteration, o->opt.seed, o->opt.param_count, extra_size};
    int ok = fwrite(checkpoint_magic, sizeof checkpoint_magic, 1, af.fp) == 1 && fwrite(&h, sizeof h, 1, af.fp) == 1;
    for (size_t i = 0; i < o->opt.param_count && ok; i++) {
        const param *p = o->opt.params[i];
        /* memset: the struct's tail padding is written too, and must not
         * carry stack garbage (checkpoints of identical runs are identical). */
        checkpoint_param cp;
        memset(&cp, 0, sizeof cp);
        cp.size = p->size;
        cp.kind = p->kind;
        cp.name_len = (uint32_t)strlen(p->name);
        if (p->kind == PARAM_GRID)
            memcpy(cp.res, ((const grid *)p->owner)->res, sizeof cp.res);
        ok = fwrite(&cp, sizeof cp, 1, af.fp) == 1 && fwrite(p->name, 1, cp.name_len, af.fp) == cp.name_len &&
             fwrite(p->data, sizeof(float), p->size, af.fp) == p->size;
    }
    if (ok && (st = adam_save(ctx, &o->adam, af.fp)) != PBDR_OK) {
        atomic_file_abort(&af);
        return st;
    }
    ok = ok && (extra_size == 0 || fwrite(extra, 1, extra_size, af.fp) == extra_size) &&
         fwrite(checkpoint_end, sizeof checkpoint_end, 1, af.fp) == 1 && !ferror(af.fp);
    if (!ok) {
        atomic_file_abort(&af);
        return pbdr_fail(ctx, PBDR_ERROR_IO, "%s: cannot write the checkpoint", path);
    }
    return atomic_file_commit(ctx, &af);
}

pbdr_status optimizer_checkpoint_info(pbdr_context *ctx, const char *path, long *iteration, uint64_t *seed)
{
    FILE *fp = fopen(path, "rb");
    if (!fp)
        return pbdr_fail(ctx, PBDR_ERROR_IO, "%s: cannot open the checkpoint", path);
    char magic[8];
    checkpoint_header h;
    int ok = fread(magic, sizeof magic, 1, fp) == 1 && memcmp(magic, checkpoint_magic, sizeof magic) == 0 &&
             fread(&h, sizeof h, 1, fp) == 1 && h.iteration >= 0;
    fclose(fp);
    if (!ok)
        return pbdr_fail(ctx, PBDR_ERROR_PARSE, "%s: not a pbdr optimisation checkpoint", path);
    *iteration = (long)h.iteration;
    *seed = h.seed;
    return PBDR_OK;
}

static pbdr_status checkpoint_mismatch(pbdr_context *ctx, const char *path, const char *what)
{
    return pbdr_fail(ctx, PBDR_ERROR_PARSE, "%s: %s", path, what);
}

pbdr_status optimizer_checkpoint_load(pbdr_context *ctx, optimizer *o, const char *path, void **extra,
                                      size_t *extra_size)
{
    if (extra)
        *extra = NULL;
    if (extra_size)
        *extra_size = 0;
    FILE *fp = fopen(path, "rb");
    if (!fp)
        return pbdr_fail(ctx, PBDR_ERROR_IO, "%s: cannot open the checkpoint", path);
    char magic[8];
    checkpoint_header h;
    pbdr_status st = PBDR_OK;
    if (fread(magic, sizeof magic, 1, fp) != 1 || memcmp(magic, checkpoint_magic, sizeof magic) != 0 ||
        fread(&h, sizeof h, 1, fp) != 1)
        st = checkpoint_mismatch(ctx, path, "not a pbdr optimisation checkpoint");
    else if (h.param_count != o->opt.param_count || h.iteration < 0)
        st = checkpoint_mismatch(ctx, path, "the checkpoint holds other parameters than this run optimises");
    /* Bring the grids to the resolution the run had reached; their values
     * and the moments are then overwritten by the checkpoint's. */
    for (long it = 0; it < h.iteration && st == PBDR_OK; it++)
        st = apply_schedule(ctx, o, it);
    for (size_t i = 0; i < o->opt.param_count && st == PBDR_OK; i++) {
        param *p = o->opt.params[i];
        checkpoint_param cp;
        char name[1024];
        if (fread(&cp, sizeof cp, 1, fp) != 1 || cp.name_len >= sizeof name ||
            fread(name, 1, cp.name_len, fp) != cp.name_len) {
            st = checkpoint_mismatch(ctx, path, "truncated checkpoint");
            break;
        }
        name[cp.name_len] = '\0';
        int same_res = p->kind != PARAM_GRID || memcmp(cp.res, ((const grid *)p->owner)->res, sizeof cp.res) == 0;
        if (strcmp(name, p->name) != 0 || cp.kind != (int32_t)p->kind || cp.size != p->size || !same_res) {
            st = pbdr_fail(ctx, PBDR_ERROR_PARSE,
                           "%s: parameter %zu is '%s' with %llu values in the checkpoint, but '%s' with %zu values "
                           "here (same scene, --param and --upsample needed to resume)",
                           path, i, name, (unsigned long long)cp.size, p->name, p->size);
            break;
        }
        if (fread(p->data, sizeof(float), p->size, fp) != p->size)
            st = checkpoint_mismatch(ctx, path, "truncated checkpoint");
        else
            st = param_changed(ctx, p);
    }
    if (st == PBDR_OK)
        st = adam_load(ctx, &o->adam, fp, path);
    char *bytes = NULL;
    if (st == PBDR_OK && h.extra_size > ((uint64_t)1 << 30))
        st = checkpoint_mismatch(ctx, path, "corrupt checkpoint");
    if (st == PBDR_OK && !(bytes = malloc(h.extra_size ? h.extra_size : 1)))
        st = pbdr_fail(ctx, PBDR_ERROR_OUT_OF_MEMORY, "%s: out of memory", path);
    if (st == PBDR_OK && ((h.extra_size && fread(bytes, 1, h.extra_size, fp) != h.extra_size) ||
                          fread(magic, sizeof magic, 1, fp) != 1 || memcmp(magic, checkpoint_end, sizeof magic)))
        st = checkpoint_mismatch(ctx, path, "truncated checkpoint");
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
    adam_free(&o->adam);
    free(o->schedule);
    free(o->views);
    free(o->pieces);
    memset(o, 0, sizeof *o);
}

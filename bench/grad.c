/* bench-grad: what a gradient costs next to a primal render, how much memory
 * it takes, and what scattering into a voxel grid costs.
 *
 *   bench-grad cost    SCENE.xml --param NAME [-D name=value]... [--spp N] [--repeat R]
 *                      [--density LIST] [--no-rb] [--rb-max-s S] [--threads T] [--csv FILE]
 *   bench-grad memory  SCENE.xml --param NAME [-D name=value]... [--spp N] [--repeat R] [--threads T]
 *                      [--reuse] [--csv FILE]
 *   bench-grad scatter SCENE.xml [--res LIST] [--density LIST] [--spp N] [--repeat R] [--threads T]
 *                      [--csv FILE]
 *   bench-grad profile SCENE.xml --param NAME [-D name=value]... [--spp N] [--passes N]
 *                      [--density D] [--rb | --primal]
 *
 * Every mode first renders a target image with the parameter scaled by 0.5
 * (16 spp), so d(loss)/d(image) is an L2 loss gradient that is non-zero in
 * nearly every pixel, as in an optimisation step.
 *
 * cost: R rounds. Each round renders the primal once at its start and once
 *   at its end (the reference is their mean), and between them runs, per
 *   density estimator: the PRB adjoint pass alone (given d(loss)/d(image):
 *   PRB's own primal pass 1, the replay pass 2 and the scatter), the whole
 *   gradient (primal render for the loss, loss_eval, adjoint pass with its
 *   own seed), the whole gradient as grad_step takes it (the adjoint replays
 *   the render's paths: adjoint/step.h) and the RB adjoint pass. A ratio is the median over rounds of that round's time
 *   over the round's primal time, so both sides see the same load. RB is run
 *   in the first round only when its first pass took longer than --rb-max-s.
 * memory: R rounds of one whole gradient and one primal render in a fresh
 *   process: the median times, their paired ratio and the peak RSS
 *   (getrusage) before and after (--reuse: grad_step's gradient). bench/run calls it once per
 *   configuration (spp, max_depth, threads).
 * scatter: scenes/cloud.xml's grid resampled (trilinearly, the same cloud)
 *   to each resolution of --res, built voxel by voxel with grid_create_empty
 *   and grid_set_voxel so empty bricks are never stored, and swapped into
 *   the medium (the original goes back before release); the majorant cell
 *   grows with the resolution so the majorants cover the same world size.
 *   Per round: the adjoint pass with no parameter enabled (no scatter, no
 *   shadow replay) before and after, and the pass with the grid's gradient
 *   enabled per density estimator between them.
 * profile: the adjoint pass only (or with --primal the primal render), N
 *   times, for perf record. */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/resource.h>
#include <time.h>
#include <unistd.h>

#include "adjoint/adjoint.h"
#include "adjoint/step.h"
#include "core/parallel.h"
#include "core/params.h"
#include "media/grid.h"
#include "bench_util.h"
#include "pbdr.h"
#include "transport/medium.h"
#include "transport/render.h"
#include "transport/scene.h"

#define MAX_DEFINES 64
#define MAX_LIST 16
#define MAX_ROUNDS 64
#define TARGET_SPP 16
#define TARGET_FACTOR 0.5f   /* the target image's parameter values, relative */

typedef enum bench_mode { MODE_COST, MODE_MEMORY, MODE_SCATTER, MODE_PROFILE } bench_mode;

typedef struct bench_options {
    bench_mode mode;
    const char *scene, *param, *csv;
    pbdr_define defines[MAX_DEFINES];
    size_t define_count;
    int spp, repeat, threads, passes;
    pbdr_density_estimator density[3];
    int density_count;        /* 0: by the parameter (grids: both; else one, unused) */
    int rb;                   /* cost: also RB; profile: profile RB instead of PRB */
    int reuse;                /* memory: the step replays the render's paths (grad_step) */
    int profile_primal;       /* profile: primal renders instead of adjoint passes */
    double rb_max_s;
    int res[MAX_LIST], res_count;
} bench_options;

static const char *density_name(pbdr_density_estimator d)
{
    return d == PBDR_DENSITY_POISSON ? "poisson" : (d == PBDR_DENSITY_DIFF_RATIO ? "drt" : "null");
}

/* ------------------------------------------------------------ the CSV */

typedef struct machine_info {
    char commit[64], cpu[256], command[4096];
    long cores;
    int threads;
    double rss_start_mb;
} machine_info;

/* One measurement: `seconds` of the thing measured against `base_seconds`
 * of its reference (`base`: primal render, or the adjoint pass with no
 * parameter enabled); ratio is the median of per-round ratios. */
typedef struct result_row {
    const char *bench;        /* grad_primal, grad_adjoint, grad_total, grad_memory, grad_scatter */
    const char *method;       /* prb, rb or - */
    const char *density;      /* null, poisson, drt or - */
    const char *base;         /* primal, adjoint_no_param or - */
    int spp, width, height, max_depth;
    int grid_res;             /* scatter: the grid's resolution; else 0 */
    size_t enabled_values;    /* floats of enabled gradient */
    int rounds;
    double base_seconds, seconds, ratio;
    double seconds_min;       /* the fastest round: the best guess at an idle machine's time */
    uint64_t rays, nonfinite; /* rays of one pass; non-finite contributions over every pass */
    double grad_sum;          /* sum of the gradient after the last pass (a sanity check) */
    double rss_start_mb;      /* peak RSS when main began: the loaded shared libraries */
    double rss_before_mb, peak_rss_mb;
} result_row;

static int write_csv(const char *path, const result_row *rows, int count, const char *scene, const char *param,
                     const machine_info *mi)
{
    FILE *f = fopen(path, "a");
    if (!f)
        return 0;
    fseek(f, 0, SEEK_END);
    if (ftell(f) == 0)
        fprintf(f, "bench,scene,param,commit,machine_cores,cpu_model,threads,method,density,spp,width,height,"
                   "max_depth,grid_res,enabled_values,rounds,base,base_s_median,s_median,ratio_median,s_min,rays,"
                   "nonfinite,grad_sum,rss_start_mb,rss_before_mb,peak_rss_mb,command\n");
    for (int i = 0; i < count; i++) {
        const result_row *r = &rows[i];
        fprintf(f, "%s,%s,%s,%s,%ld,%s,%d,%s,%s,%d,%d,%d,%d,%d,%zu,%d,%s,%.4f,%.4f,%.4f,%.4f,%llu,%llu,%.6g,%.1f,%.1f,%.1f,",
                r->bench, scene, param ? param : "-", mi->commit, mi->cores, mi->cpu, mi->threads, r->method,
                r->density, r->spp, r->width, r->height, r->max_depth, r->grid_res, r->enabled_values, r->rounds,
                r->base, r->base_seconds, r->seconds, r->ratio, r->seconds_min, (unsigned long long)r->rays,
                (unsigned long long)r->nonfinite, r->grad_sum, mi->rss_start_mb, r->rss_before_mb, r->peak_rss_mb);
        csv_quoted(f, mi->command);
        fputc('\n', f);
    }
    fclose(f);
    return 1;
}

/* ------------------------------------------------------------ the passes */

typedef struct bench_scene {
    pbdr_context *ctx;
    pbdr_scene *sc;
    param *p;                 /* the differentiated parameter (NULL in scatter mode) */
    const sensor *s;
    int spp;
    image target, dI;         /* the loss's target, and d(loss)/d(image) of a primal at spp */
} bench_scene;

static pbdr_status primal(bench_scene *b, uint64_t seed, image *out, double *seconds)
{
    pbdr_render_options ro;
    pbdr_render_options_init(&ro);
    ro.spp = b->spp;
    ro.seed = seed;
    ro.seed_set = 1;
    double t0 = now_seconds();
    pbdr_status st = scene_prepare(b->ctx, b->sc);
    if (st == PBDR_OK)
        st = render_image(b->ctx, b->sc, &ro, out, NULL);
    *seconds = now_seconds() - t0;
    return st;
}

static pbdr_status adjoint_pass(bench_scene *b, pbdr_grad_method method, pbdr_density_estimator density,
                                const image *dI, double *seconds, adjoint_stats *stats)
{
    adjoint_options o = {.sensor = 0, .spp = b->spp, .seed = 2, .method = method, .density = density};
    double t0 = now_seconds();
    pbdr_status st = adjoint_render(b->ctx, b->sc, &o, dI, stats);
    *seconds = now_seconds() - t0;
    return st;
}

/* One optimisation step's gradient: zero the gradients, render, the loss and
 * its image gradient, the adjoint pass. With `reuse`, grad_step's: PRB
 * replays the render's paths (adjoint/step.h). */
static pbdr_status whole_grad(bench_scene *b, pbdr_grad_method method, pbdr_density_estimator density, int reuse,
                              double *seconds, adjoint_stats *stats)
{
    double t0 = now_seconds(), t;
    if (reuse) {
        params_zero_grad(&b->sc->params);
        grad_step_options g = {.adjoint = {.sensor = 0, .spp = b->spp, .seed = 1, .method = method,
                                           .density = density},
                               .loss = PBDR_LOSS_L2, .weight = 1.f, .independent_seed = 2};
        double value;
        pbdr_status st = grad_step(b->ctx, b->sc, &g, &b->target, &value, NULL, NULL, stats);
        *seconds = now_seconds() - t0;
        return st;
    }
    params_zero_grad(&b->sc->params);
    image I, dI;
    pbdr_status st = primal(b, 1, &I, &t);
    if (st != PBDR_OK)
        return st;
    double value;
    st = loss_eval(b->ctx, PBDR_LOSS_L2, &I, &b->target, &value, &dI);
    image_free(&I);
    if (st != PBDR_OK)
        return st;
    st = adjoint_pass(b, method, density, &dI, &t, stats);
    image_free(&dI);
    *seconds = now_seconds() - t0;
    return st;
}

/* The sum of a gradient's entries: the loss's derivative for adding the same
 * amount to every enabled value (a sanity check that is not swamped by
 * per-voxel noise, as a sum of magnitudes would be). */
static double grad_sum(const float *g, size_t n)
{
    double s = 0;
    for (size_t i = 0; i < n; i++)
        s += (double)g[i];
    return s;
}

/* Renders the target with the parameter scaled by TARGET_FACTOR (then puts
 * the values back) and, if want_dI, d(loss)/d(image) of a primal at the
 * bench's spp. */
static pbdr_status prepare_loss(bench_scene *b, param *p, int want_dI)
{
    pbdr_status st;
    float *saved = malloc(p->size * sizeof *saved);
    if (!saved)
        return pbdr_fail(b->ctx, PBDR_ERROR_OUT_OF_MEMORY, "out of memory");
    memcpy(saved, p->data, p->size * sizeof *saved);
    for (size_t i = 0; i < p->size; i++)
        p->data[i] = fmaxf(p->lo, fminf(p->hi, p->data[i] * TARGET_FACTOR));
    int spp = b->spp;
    b->spp = TARGET_SPP;
    double t;
    if ((st = param_changed(b->ctx, p)) == PBDR_OK)
        st = primal(b, 99, &b->target, &t);
    b->spp = spp;
    memcpy(p->data, saved, p->size * sizeof *saved);
    free(saved);
    pbdr_status st2 = param_changed(b->ctx, p);
    if (st != PBDR_OK || (st = st2) != PBDR_OK || !want_dI)
        return st;
    image I;
    if ((st = primal(b, 1, &I, &t)) != PBDR_OK)
        return st;
    double value;
    st = loss_eval(b->ctx, PBDR_LOSS_L2, &I, &b->target, &value, &b->dI);
    image_free(&I);
    return st;
}

static pbdr_status open_scene(pbdr_context *ctx, const bench_options *o, bench_scene *b)
{
    memset(b, 0, sizeof *b);
    b->ctx = ctx;
    pbdr_scene_options sopt;
    pbdr_scene_options_init(&sopt);
    sopt.defines = o->defines;
    sopt.define_count = o->define_count;
    pbdr_status st = pbdr_scene_load_file(ctx, o->scene, &sopt, &b->sc);
    if (st != PBDR_OK)
        return st;
    if (b->sc->sensor_count == 0)
        return pbdr_fail(ctx, PBDR_ERROR_INVALID_ARGUMENT, "%s has no sensor", o->scene);
    b->s = &b->sc->sensors[0];
    b->spp = o->spp > 0 ? o->spp : b->s->spp;
    if (o->param) {
        b->p = params_find(&b->sc->params, o->param);
        if (!b->p)
            return pbdr_fail(ctx, PBDR_ERROR_INVALID_ARGUMENT, "%s has no parameter '%s' (see pbdr info --params)",
                             o->scene, o->param);
    }
    return PBDR_OK;
}

static void close_scene(bench_scene *b)
{
    image_free(&b->target);
    image_free(&b->dI);
    pbdr_scene_release(b->sc);
}

static result_row row_for(const bench_scene *b, const char *bench)
{
    return (result_row){.bench = bench, .method = "-", .density = "-", .base = "-", .spp = b->spp,
                        .width = b->s->crop_w, .height = b->s->crop_h, .max_depth = b->sc->integrator.max_depth,
                        .enabled_values = b->p && b->p->grad ? b->p->size : 0, .ratio = NAN, .base_seconds = NAN};
}

/* ------------------------------------------------------------ cost */

typedef struct cost_series {
    result_row row;
    pbdr_grad_method method;
    pbdr_density_estimator density;
    int whole;                /* the whole gradient rather than the adjoint pass alone */
    int rounds;
    double t[MAX_ROUNDS], ratio[MAX_ROUNDS];
} cost_series;

static pbdr_status run_series(bench_scene *b, cost_series *c, double *seconds)
{
    adjoint_stats as = {0};
    pbdr_status st;
    if (c->whole) {
        st = whole_grad(b, c->method, c->density, c->whole == 2, seconds, &as);
    } else {
        params_zero_grad(&b->sc->params);
        st = adjoint_pass(b, c->method, c->density, &b->dI, seconds, &as);
    }
    c->row.rays = as.rays;
    c->row.nonfinite += as.nonfinite;
    return st;
}

static pbdr_status mode_cost(pbdr_context *ctx, const bench_options *o, bench_scene *b, result_row *rows, int *nrows)
{
    pbdr_status st;
    pbdr_density_estimator dens[3] = {PBDR_DENSITY_NULL_COLLISION, PBDR_DENSITY_POISSON, PBDR_DENSITY_DIFF_RATIO};
    int nd = b->p->kind == PBDR_PARAM_GRID ? 2 : 1;
    if (o->density_count) {
        memcpy(dens, o->density, sizeof dens);
        nd = o->density_count;
    }
    int grid_param = b->p->kind == PBDR_PARAM_GRID;
    cost_series series[12];
    int ns = 0;
    for (int d = 0; d < nd; d++) {
        for (int k = 0; k < 4; k++) {
            if (k == 2 && !o->rb)
                continue;
            cost_series *c = &series[ns++];
            memset(c, 0, sizeof *c);
            c->method = k == 2 ? PBDR_GRAD_RB : PBDR_GRAD_PRB;
            c->density = dens[d];
            c->whole = k == 1 ? 1 : k == 3 ? 2 : 0;
            c->row = row_for(b, k == 1 ? "grad_total" : k == 3 ? "grad_step_reuse" : "grad_adjoint");
            c->row.method = k == 2 ? "rb" : "prb";
            c->row.density = grid_param ? density_name(dens[d]) : "-";
            c->row.base = "primal";
        }
    }
    double primal_t[MAX_ROUNDS];
    uint64_t primal_rays = 0;
    for (int r = 0; r < o->repeat; r++) {
        double t0, t1;
        image I;
        if ((st = primal(b, 1, &I, &t0)) != PBDR_OK)
            return st;
        image_free(&I);
        for (int i = 0; i < ns; i++) {
            cost_series *c = &series[i];
            if (c->method == PBDR_GRAD_RB && r > 0 && c->rounds == 1 && c->t[0] > o->rb_max_s)
                continue;
            if ((st = run_series(b, c, &c->t[c->rounds])) != PBDR_OK)
                return st;
            c->rounds++;
            printf("  round %d: %-5s %-4s %-8s %.3f s\n", r + 1, c->row.method, c->row.density,
                   c->whole == 2 ? "reuse" : c->whole ? "whole" : "adjoint", c->t[c->rounds - 1]);
            fflush(stdout);
        }
        if ((st = primal(b, 1, &I, &t1)) != PBDR_OK)
            return st;
        image_free(&I);
        primal_t[r] = 0.5 * (t0 + t1);
        for (int i = 0; i < ns; i++)
            if (series[i].rounds == r + 1)
                series[i].ratio[r] = series[i].t[r] / primal_t[r];
        printf("  round %d: primal %.3f s, %.3f s\n", r + 1, t0, t1);
        fflush(stdout);
    }
    {
        pbdr_render_options ro;
        pbdr_render_options_init(&ro);
        ro.spp = b->spp;
        ro.seed = 1;
        ro.seed_set = 1;
        image I;
        pbdr_render_stats rs = {0};
        if ((st = render_image(ctx, b->sc, &ro, &I, &rs)) != PBDR_OK)
            return st;
        image_free(&I);
        primal_rays = rs.rays;
    }
    double rss = peak_rss_mb();
    result_row *pr = &rows[(*nrows)++];
    *pr = row_for(b, "grad_primal");
    pr->rounds = o->repeat;
    pr->seconds = median(primal_t, o->repeat);
    pr->seconds_min = minimum(primal_t, o->repeat);
    pr->rays = primal_rays;
    pr->peak_rss_mb = rss;
    pr->enabled_values = 0;
    for (int i = 0; i < ns; i++) {
        cost_series *c = &series[i];
        c->row.rounds = c->rounds;
        c->row.seconds = median(c->t, c->rounds);
        c->row.seconds_min = minimum(c->t, c->rounds);
        c->row.ratio = median(c->ratio, c->rounds);
        c->row.base_seconds = pr->seconds;
        c->row.peak_rss_mb = rss;
        rows[(*nrows)++] = c->row;
    }
    /* One more PRB pass per density for the gradient's size (a sanity check). */
    for (int i = 0; i < *nrows; i++)
        if (strcmp(rows[i].bench, "grad_adjoint") == 0 && strcmp(rows[i].method, "prb") == 0) {
            adjoint_stats as;
            double t;
            params_zero_grad(&b->sc->params);
            pbdr_density_estimator d = strcmp(rows[i].density, "poisson") == 0 ? PBDR_DENSITY_POISSON
                                       : strcmp(rows[i].density, "drt") == 0   ? PBDR_DENSITY_DIFF_RATIO
                                                                               : PBDR_DENSITY_NULL_COLLISION;
            if ((st = adjoint_pass(b, PBDR_GRAD_PRB, d, &b->dI, &t, &as)) != PBDR_OK)
                return st;
            rows[i].grad_sum = grad_sum(b->p->grad, b->p->size);
        }

    printf("\n%s, %s: %dx%d, %d spp, max_depth %d, %d threads; medians of %d paired rounds "
           "(ratio = time / that round's primal)\n",
           b->sc->integrator.name, b->p->name, b->s->crop_w, b->s->crop_h, b->spp, b->sc->integrator.max_depth,
           ctx->threads, o->repeat);
    printf("  %-22s %-6s %-8s %7s %8s %8s %9s %10s %12s\n", "measurement", "method", "density", "rounds", "s", "min s",
           "ratio", "nonfinite", "sum grad");
    printf("  %-22s %-6s %-8s %7d %8.3f %8.3f %9s %10s %12s\n", "primal render", "-", "-", pr->rounds, pr->seconds,
           pr->seconds_min, "1", "-", "-");
    for (int i = 1; i < *nrows; i++) {
        const result_row *r = &rows[i];
        char gs[32] = "-";
        if (r->grad_sum != 0)
            snprintf(gs, sizeof gs, "%.4g", r->grad_sum);
        printf("  %-22s %-6s %-8s %7d %8.3f %8.3f %9.2f %10llu %12s\n",
               strcmp(r->bench, "grad_total") == 0        ? "whole grad"
               : strcmp(r->bench, "grad_step_reuse") == 0 ? "whole grad, reuse"
                                                          : "adjoint pass alone",
               r->method, r->density,
               r->rounds, r->seconds, r->seconds_min, r->ratio, (unsigned long long)r->nonfinite, gs);
    }
    printf("  peak RSS %.1f MB; %llu rays per primal\n", rss, (unsigned long long)primal_rays);
    return PBDR_OK;
}

/* ------------------------------------------------------------ memory */

static pbdr_status mode_memory(const bench_options *o, bench_scene *b, result_row *rows, int *nrows)
{
    pbdr_density_estimator d = o->density_count ? o->density[0] : PBDR_DENSITY_NULL_COLLISION;
    double before = peak_rss_mb();
    double t[MAX_ROUNDS], pt[MAX_ROUNDS], ratio[MAX_ROUNDS];
    adjoint_stats as = {0};
    uint64_t nonfinite = 0;
    /* R rounds of one whole gradient then one primal render, so each
     * round's ratio compares two runs under the same load. */
    for (int r = 0; r < o->repeat; r++) {
        pbdr_status st = whole_grad(b, PBDR_GRAD_PRB, d, o->reuse, &t[r], &as);
        if (st != PBDR_OK)
            return st;
        nonfinite += as.nonfinite;
        image I;
        if ((st = primal(b, 1, &I, &pt[r])) != PBDR_OK)
            return st;
        image_free(&I);
        ratio[r] = t[r] / pt[r];
    }
    result_row *r = &rows[(*nrows)++];
    *r = row_for(b, "grad_memory");
    r->method = "prb";
    r->density = b->p->kind == PBDR_PARAM_GRID ? density_name(d) : "-";
    r->base = "primal";
    r->rounds = o->repeat;
    r->seconds = median(t, o->repeat);
    r->seconds_min = minimum(t, o->repeat);
    r->base_seconds = median(pt, o->repeat);
    r->ratio = median(ratio, o->repeat);
    r->rays = as.rays;
    r->nonfinite = nonfinite;
    r->grad_sum = grad_sum(b->p->grad, b->p->size);
    r->rss_before_mb = before;
    r->peak_rss_mb = peak_rss_mb();
    printf("%s %s: %dx%d, %d spp, max_depth %d, %d threads: whole grad %.3f s (median of %d), primal %.3f s, "
           "ratio %.2f, %llu rays, %llu non-finite; peak RSS %.1f MB before the grad, %.1f MB after\n",
           o->scene, b->p->name, b->s->crop_w, b->s->crop_h, b->spp, b->sc->integrator.max_depth, b->ctx->threads,
           r->seconds, o->repeat, r->base_seconds, r->ratio, (unsigned long long)as.rays,
           (unsigned long long)nonfinite, before, r->peak_rss_mb);
    return PBDR_OK;
}

/* ------------------------------------------------------------ scatter */

static medium *first_heterogeneous(pbdr_scene *sc)
{
    for (size_t i = 0; i < sc->medium_count; i++)
        if (sc->media[i]->type == MEDIUM_HETEROGENEOUS)
            return sc->media[i];
    return NULL;
}

typedef struct resample_job {
    const grid *src;
    mat4 to_world;            /* the new grid's index_to_world */
    int res[3], z0, nz;
    float *out;               /* res[0] * res[1] * nz, x fastest */
} resample_job;

static void resample_slice(void *user, size_t z, int thread)
{
    (void)thread;
    resample_job *j = user;
    for (int y = 0; y < j->res[1]; y++)
        for (int x = 0; x < j->res[0]; x++) {
            vec3 p = mat4_point(&j->to_world, v3((float)x, (float)y, (float)(j->z0 + (int)z)));
            float v[3];
            grid_eval(j->src, p, v);
            j->out[((size_t)z * j->res[1] + y) * j->res[0] + x] = v[0];
        }
}

/* src (one channel) resampled trilinearly to res^3 voxels over the same
 * world box: voxel centres at (i + 0.5) / res of it, as a .vol grid. Only
 * voxels above the background are written. */
static pbdr_status resample_grid(pbdr_context *ctx, const grid *src, int res, grid *g)
{
    const int origin[3] = {0, 0, 0}, r3[3] = {res, res, res};
    pbdr_status st = grid_create_empty(ctx, g, origin, r3, 1, src->background, src->outside);
    if (st != PBDR_OK)
        return st;
    /* new index -> source index: i_src = (i + 0.5) * R_src / res - 0.5 per axis */
    mat4 a = mat4_identity();
    for (int k = 0; k < 3; k++) {
        double s = (double)src->res[k] / res;
        a.m[5 * k] = s;
        a.m[4 * k + 3] = 0.5 * s - 0.5 + src->origin[k];
    }
    mat4 itw = mat4_mul(&src->index_to_world, &a);
    if ((st = grid_set_transform(ctx, g, &itw)) != PBDR_OK)
        return st;
    resample_job j = {.src = src, .to_world = itw, .res = {res, res, res}};
    int slab = GRID_BRICK;
    j.out = malloc((size_t)res * res * slab * sizeof *j.out);
    if (!j.out)
        return pbdr_fail(ctx, PBDR_ERROR_OUT_OF_MEMORY, "resample: out of memory");
    for (int z0 = 0; z0 < res && st == PBDR_OK; z0 += slab) {
        j.z0 = z0;
        j.nz = res - z0 < slab ? res - z0 : slab;
        if ((st = parallel_for(ctx, ctx->threads, (size_t)j.nz, resample_slice, &j)) != PBDR_OK)
            break;
        for (int z = 0; z < j.nz && st == PBDR_OK; z++)
            for (int y = 0; y < res && st == PBDR_OK; y++)
                for (int x = 0; x < res && st == PBDR_OK; x++) {
                    float v = j.out[((size_t)z * res + y) * res + x];
                    if (v > src->background[0])
                        st = grid_set_voxel(ctx, g, x, y, z0 + z, &v);
                }
    }
    free(j.out);
    return st;
}

static pbdr_status mode_scatter(pbdr_context *ctx, const bench_options *o, bench_scene *b, result_row *rows, int *nrows)
{
    pbdr_status st;
    medium *m = first_heterogeneous(b->sc);
    if (!m)
        return pbdr_fail(ctx, PBDR_ERROR_INVALID_ARGUMENT, "%s has no grid medium", o->scene);
    grid *orig = m->sigma_t_grid;
    const int orig_cell = m->majorant_cell;
    pbdr_density_estimator dens[3] = {PBDR_DENSITY_NULL_COLLISION, PBDR_DENSITY_POISSON, PBDR_DENSITY_DIFF_RATIO};
    int nd = 2;
    if (o->density_count) {
        memcpy(dens, o->density, sizeof dens);
        nd = o->density_count;
    }
    printf("%s: %dx%d, %d spp, max_depth %d, %d threads; %d^3 source grid, majorant cell %d at that resolution\n",
           o->scene, b->s->crop_w, b->s->crop_h, b->spp, b->sc->integrator.max_depth, ctx->threads, orig->res[0],
           orig_cell);
    int first = *nrows;
    for (int ri = 0; ri < o->res_count; ri++) {
        int res = o->res[ri];
        grid *g = calloc(1, sizeof *g);
        if (!g)
            return pbdr_fail(ctx, PBDR_ERROR_OUT_OF_MEMORY, "out of memory");
        double t0 = now_seconds();
        if ((st = resample_grid(ctx, orig, res, g)) != PBDR_OK)
            return st;
        double build_s = now_seconds() - t0;
        size_t values = g->brick_count * GRID_BRICK_VOXELS * (size_t)g->channels;
        float *grad = calloc(values ? values : 1, sizeof *grad);
        if (!grad)
            return pbdr_fail(ctx, PBDR_ERROR_OUT_OF_MEMORY, "out of memory for %zu gradient values", values);
        m->sigma_t_grid = g;
        int cell = (int)lround((double)orig_cell * res / orig->res[0]);
        m->majorant_cell = cell < 1 ? 1 : cell;
        m->version++;
        size_t total_bricks = (size_t)g->bricks[0] * g->bricks[1] * g->bricks[2];
        printf("\n%d^3: %zu of %zu bricks stored, %zu gradient values (%.1f MB each for data and gradient); "
               "built in %.2f s; majorant cell %d\n",
               res, g->brick_count, total_bricks, values, (double)values * 4 / 1048576.0, build_s,
               m->majorant_cell);
        fflush(stdout);

        double base_t[MAX_ROUNDS], t[3][MAX_ROUNDS], ratio[3][MAX_ROUNDS];
        uint64_t nonfinite[3] = {0, 0, 0}, rays[3] = {0, 0, 0}, base_rays = 0;
        double sum[3] = {0, 0, 0};
        for (int r = 0; r < o->repeat; r++) {
            double a0, a1;
            adjoint_stats as;
            g->grad = NULL;
            if ((st = adjoint_pass(b, PBDR_GRAD_PRB, PBDR_DENSITY_NULL_COLLISION, &b->dI, &a0, &as)) != PBDR_OK)
                return st;
            base_rays = as.rays;
            for (int d = 0; d < nd; d++) {
                memset(grad, 0, values * sizeof *grad);
                g->grad = grad;
                st = adjoint_pass(b, PBDR_GRAD_PRB, dens[d], &b->dI, &t[d][r], &as);
                g->grad = NULL;
                if (st != PBDR_OK)
                    return st;
                nonfinite[d] += as.nonfinite;
                rays[d] = as.rays;
                sum[d] = grad_sum(grad, values);
            }
            if ((st = adjoint_pass(b, PBDR_GRAD_PRB, PBDR_DENSITY_NULL_COLLISION, &b->dI, &a1, &as)) != PBDR_OK)
                return st;
            base_t[r] = 0.5 * (a0 + a1);
            for (int d = 0; d < nd; d++)
                ratio[d][r] = t[d][r] / base_t[r];
            printf("  round %d: no parameter %.3f s / %.3f s", r + 1, a0, a1);
            for (int d = 0; d < nd; d++)
                printf(", %s %.3f s", density_name(dens[d]), t[d][r]);
            printf("\n");
            fflush(stdout);
        }
        for (int d = 0; d < nd; d++) {
            result_row *row = &rows[(*nrows)++];
            *row = row_for(b, "grad_scatter");
            row->method = "prb";
            row->density = density_name(dens[d]);
            row->base = "adjoint_no_param";
            row->grid_res = res;
            row->enabled_values = values;
            row->rounds = o->repeat;
            row->base_seconds = median(base_t, o->repeat);
            row->seconds = median(t[d], o->repeat);
            row->seconds_min = minimum(t[d], o->repeat);
            row->ratio = median(ratio[d], o->repeat);
            row->rays = rays[d];
            row->nonfinite = nonfinite[d];
            row->grad_sum = sum[d];
        }
        (void)base_rays;
        m->sigma_t_grid = orig;
        m->majorant_cell = orig_cell;
        m->version++;
        grid_free(g);
        free(g);
        free(grad);
    }
    double rss = peak_rss_mb();
    printf("\nscatter into the grid (PRB): medians of %d paired rounds; ratio = pass with the grid's gradient / "
           "pass with no parameter enabled\n",
           o->repeat);
    printf("  %5s  %12s  %-7s  %11s  %9s  %7s  %10s  %12s\n", "res", "grad values", "density", "no-param s", "grad s",
           "ratio", "nonfinite", "sum grad");
    for (int i = first; i < *nrows; i++) {
        rows[i].peak_rss_mb = rss;
        printf("  %5d  %12zu  %-7s  %11.3f  %9.3f  %7.2f  %10llu  %12.4g\n", rows[i].grid_res,
               rows[i].enabled_values, rows[i].density, rows[i].base_seconds, rows[i].seconds, rows[i].ratio,
               (unsigned long long)rows[i].nonfinite, rows[i].grad_sum);
    }
    printf("  peak RSS %.1f MB\n", rss);
    return PBDR_OK;
}

/* ------------------------------------------------------------ profile */

static pbdr_status mode_profile(const bench_options *o, bench_scene *b)
{
    pbdr_density_estimator d = o->density_count ? o->density[0] : PBDR_DENSITY_NULL_COLLISION;
    for (int i = 0; i < o->passes; i++) {
        double t;
        adjoint_stats as = {0};
        pbdr_status st;
        if (o->profile_primal) {
            image I;
            if ((st = primal(b, 1, &I, &t)) == PBDR_OK)
                image_free(&I);
        } else {
            st = adjoint_pass(b, o->rb ? PBDR_GRAD_RB : PBDR_GRAD_PRB, d, &b->dI, &t, &as);
        }
        if (st != PBDR_OK)
            return st;
        if (o->profile_primal)
            printf("  primal %d: %.3f s\n", i + 1, t);
        else
            printf("  adjoint pass %d: %.3f s, %llu rays, %llu non-finite\n", i + 1, t, (unsigned long long)as.rays,
                   (unsigned long long)as.nonfinite);
    }
    return PBDR_OK;
}

/* -------------------------------------------------------------------- main */

static void usage(FILE *f)
{
    fprintf(f,
            "usage: bench-grad cost    SCENE.xml --param NAME [-D name=value]... [--spp N] [--repeat R]\n"
            "                          [--density LIST] [--no-rb] [--rb-max-s S] [--threads T] [--csv FILE]\n"
            "       bench-grad memory  SCENE.xml --param NAME [-D name=value]... [--spp N] [--density D]\n"
            "                          [--repeat R] [--threads T] [--csv FILE]\n"
            "       bench-grad scatter SCENE.xml [--res LIST] [--density LIST] [--spp N] [--repeat R]\n"
            "                          [--threads T] [--csv FILE]\n"
            "       bench-grad profile SCENE.xml --param NAME [-D name=value]... [--spp N] [--passes N]\n"
            "                          [--density D] [--rb | --primal]\n"
            "--density: null (null-collision factors), poisson (Poisson points along the flights) and/or drt\n"
            "(differential ratio tracking), comma-separated; default null,poisson.\n");
}

static int parse_int(const char *s, int lo, int hi, int *out)
{
    char *end;
    long v = strtol(s, &end, 10);
    if (end == s || *end || v < lo || v > hi)
        return 0;
    *out = (int)v;
    return 1;
}

static int parse_args(int argc, char **argv, bench_options *o)
{
    memset(o, 0, sizeof *o);
    o->repeat = 5;
    o->passes = 5;
    o->rb = 1;
    o->rb_max_s = 20;
    o->res_count = 5;
    memcpy(o->res, (int[]){32, 64, 128, 256, 512}, 5 * sizeof(int));
    if (argc < 3)
        return 0;
    static const char *modes[] = {"cost", "memory", "scatter", "profile"};
    int found = 0;
    for (int m = 0; m < 4; m++)
        if (strcmp(argv[1], modes[m]) == 0)
            o->mode = (bench_mode)m, found = 1;
    if (!found)
        return 0;
    o->scene = argv[2];
    for (int i = 3; i < argc; i++) {
        const char *a = argv[i];
        if (strcmp(a, "--no-rb") == 0) {
            o->rb = 0;
            continue;
        }
        if (strcmp(a, "--reuse") == 0) {
            o->reuse = 1;
            continue;
        }
        if (strcmp(a, "--rb") == 0) {
            o->rb = 1;
            continue;
        }
        if (strcmp(a, "--primal") == 0) {
            o->profile_primal = 1;
            continue;
        }
        const char *val = i + 1 < argc ? argv[i + 1] : NULL;
        if (!val) {
            fprintf(stderr, "bench-grad: error: %s needs a value\n", a);
            return 0;
        }
        i++;
        if (strcmp(a, "--param") == 0) {
            o->param = val;
        } else if (strcmp(a, "--csv") == 0) {
            o->csv = val;
        } else if (strcmp(a, "-D") == 0) {
            char *eq = strchr(val, '=');
            if (!eq || o->define_count == MAX_DEFINES)
                goto bad;
            *eq = 0;
            o->defines[o->define_count++] = (pbdr_define){val, eq + 1};
        } else if (strcmp(a, "--spp") == 0) {
            if (!parse_int(val, 1, 1 << 20, &o->spp))
                goto bad;
        } else if (strcmp(a, "--repeat") == 0) {
            if (!parse_int(val, 1, MAX_ROUNDS, &o->repeat))
                goto bad;
        } else if (strcmp(a, "--passes") == 0) {
            if (!parse_int(val, 1, 1000, &o->passes))
                goto bad;
        } else if (strcmp(a, "--threads") == 0) {
            if (!parse_int(val, 0, 4096, &o->threads))
                goto bad;
        } else if (strcmp(a, "--rb-max-s") == 0) {
            char *end;
            o->rb_max_s = strtod(val, &end);
            if (end == val || *end || !(o->rb_max_s >= 0))
                goto bad;
        } else if (strcmp(a, "--density") == 0) {
            char buf[64];
            snprintf(buf, sizeof buf, "%s", val);
            o->density_count = 0;
            for (char *tok = strtok(buf, ","); tok; tok = strtok(NULL, ",")) {
                if (o->density_count == 3)
                    goto bad;
                if (strcmp(tok, "null") == 0)
                    o->density[o->density_count++] = PBDR_DENSITY_NULL_COLLISION;
                else if (strcmp(tok, "poisson") == 0)
                    o->density[o->density_count++] = PBDR_DENSITY_POISSON;
                else if (strcmp(tok, "drt") == 0)
                    o->density[o->density_count++] = PBDR_DENSITY_DIFF_RATIO;
                else
                    goto bad;
            }
        } else if (strcmp(a, "--res") == 0) {
            char buf[256];
            snprintf(buf, sizeof buf, "%s", val);
            o->res_count = 0;
            for (char *tok = strtok(buf, ","); tok; tok = strtok(NULL, ",")) {
                if (o->res_count == MAX_LIST || !parse_int(tok, 1, 1024, &o->res[o->res_count++]))
                    goto bad;
            }
            if (!o->res_count)
                goto bad;
        } else {
            fprintf(stderr, "bench-grad: error: unexpected argument '%s'\n", a);
            return 0;
        }
        continue;
    bad:
        fprintf(stderr, "bench-grad: error: bad value '%s' for %s\n", val, a);
        return 0;
    }
    if (o->mode != MODE_SCATTER && !o->param) {
        fprintf(stderr, "bench-grad: error: --param is required\n");
        return 0;
    }
    return 1;
}

static int fail(pbdr_context *ctx, pbdr_status st)
{
    const char *msg = pbdr_last_error(ctx);
    fprintf(stderr, "bench-grad: error: %s\n", msg && *msg ? msg : pbdr_status_string(st));
    return 1;
}

int main(int argc, char **argv)
{
    machine_info mi;
    mi.rss_start_mb = peak_rss_mb();
    size_t used = 0;
    mi.command[0] = 0;
    for (int i = 0; i < argc && used + 2 < sizeof mi.command; i++)
        used += (size_t)snprintf(mi.command + used, sizeof mi.command - used, "%s%s", i ? " " : "", argv[i]);
    bench_options o;
    if (!parse_args(argc, argv, &o)) {
        usage(stderr);
        return 2;
    }
    pbdr_context_options copt;
    pbdr_context_options_init(&copt);
    copt.threads = o.threads;
    pbdr_context *ctx;
    if (pbdr_context_create(&copt, &ctx) != PBDR_OK) {
        fprintf(stderr, "bench-grad: error: cannot create a context\n");
        return 1;
    }
    git_commit(mi.commit, sizeof mi.commit);
    cpu_model(mi.cpu, sizeof mi.cpu);
    mi.cores = sysconf(_SC_NPROCESSORS_ONLN);
    mi.threads = ctx->threads;
    if (o.mode != MODE_MEMORY)
        printf("bench-grad %s %s: %d threads; commit %s; %s (%ld cores)\n", argv[1], o.scene, ctx->threads,
               mi.commit, mi.cpu, mi.cores);

    bench_scene b;
    pbdr_status st = open_scene(ctx, &o, &b);
    if (st != PBDR_OK)
        return fail(ctx, st);
    param *loss_param = b.p;
    medium *m = first_heterogeneous(b.sc);
    if (o.mode == MODE_SCATTER) {
        if (!m)
            return fail(ctx, pbdr_fail(ctx, PBDR_ERROR_INVALID_ARGUMENT, "%s has no grid medium", o.scene));
        /* The loss's target: the cloud at half its density (registry
         * parameter of the loaded grid, which no gradient is enabled for). */
        for (size_t i = 0; i < b.sc->params.count && !loss_param; i++)
            if (b.sc->params.items[i].owner == m->sigma_t_grid && b.sc->params.items[i].kind == PBDR_PARAM_GRID)
                loss_param = &b.sc->params.items[i];
        if (!loss_param)
            return fail(ctx, pbdr_fail(ctx, PBDR_ERROR_INTERNAL, "no registry parameter for the medium's grid"));
    }
    if ((st = prepare_loss(&b, loss_param, o.mode != MODE_MEMORY)) != PBDR_OK)
        return fail(ctx, st);
    if (b.p && (st = param_enable_grad(ctx, b.p)) != PBDR_OK)
        return fail(ctx, st);

    result_row rows[64];
    int nrows = 0;
    switch (o.mode) {
    case MODE_COST: st = mode_cost(ctx, &o, &b, rows, &nrows); break;
    case MODE_MEMORY: st = mode_memory(&o, &b, rows, &nrows); break;
    case MODE_SCATTER: st = mode_scatter(ctx, &o, &b, rows, &nrows); break;
    case MODE_PROFILE: st = mode_profile(&o, &b); break;
    }
    if (st != PBDR_OK)
        return fail(ctx, st);
    if (o.csv && nrows && !write_csv(o.csv, rows, nrows, o.scene, b.p ? b.p->name : NULL, &mi)) {
        fprintf(stderr, "bench-grad: error: cannot write %s\n", o.csv);
        return 1;
    }
    close_scene(&b);
    pbdr_context_release(ctx);
    return 0;
}

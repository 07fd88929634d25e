/* bench-accuracy: how far a gradient estimate is from the true gradient, and
 * what it costs to get close: relative gradient error against wall time, per
 * method (PRB, RB, finite differences) and density estimator.
 *
 *   bench-accuracy SCENE.xml --param NAME [-D name=value]... [--methods LIST] [--spp LIST]
 *                  [--seeds K] [--dirs M] [--ref-spp N] [--ref-chunk N] [--ref-max-s S] [--ref-method M]
 *                  [--ref-define name=value]... [--cache DIR] [--label TEXT] [--max-s S]
 *                  [--fd-max-entries N] [--threads T] [--csv FILE]
 *
 * What is differentiated. Every method estimates the same number: the
 * gradient of the linear functional L_w(theta) = sum_pixels w . I(theta),
 * where w is a fixed image, d(L2 loss)/d(image) of a 64-spp render against a
 * target with the parameter at half its value. With w fixed, the gradient is
 * a plain expectation (no product of two noisy estimates), so a reference
 * can be averaged to any precision and every method's error against it is
 * its own. The adjoint methods get w as d(loss)/d(image); finite differences
 * difference L_w itself.
 *
 * The reference. The --ref-method (default prb, grids prb-drt: the lowest variance) at --ref-spp
 * samples per pixel, as G independent batches (8, or 2 for parameters of
 * more than 1024 values), each the double-precision mean of passes of
 * --ref-chunk spp (default 16): one pass of thousands of spp would add
 * millions of contributions into each float of a scalar parameter's
 * gradient and lose them to rounding.
 * ref is the mean of the batches; its own noise, the batch-means standard
 * error relative to |ref|, is reported as ref_noise_rel so a reader can tell
 * when a curve reaches the reference's noise floor. --ref-max-s stops adding
 * chunks after S seconds, checked after each round of one chunk per batch
 * (all batches the same size; ref_spp says how many it got). References are cached in --cache DIR (bench/results/ref) under
 * a key hashing the scene file, the data of every scene parameter, the
 * settings (-D, with --ref-define overriding), the parameter and the
 * reference method; a cached reference of at least --ref-spp samples (or
 * one that asked for that many and ran out of time) is reused, ref_cached 1
 * and ref_commit the commit that computed it. --ref-define changes a setting
 * for the reference only (the majorant-factor sweep: the true gradient does
 * not depend on the majorant, so every factor shares one reference).
 *
 * The metrics, per (method, spp), over --seeds K independent seeds:
 *   rel_rmse     sqrt(mean_k |g_k - ref|^2) / |ref|          (the headline)
 *   rel_std      sqrt(sum_i var_k(g_k,i)) / |ref|             (noise alone)
 *   rel_bias     |mean_k g_k - ref| / |ref|                   (includes std / sqrt(K))
 *   rel_rmse_vs_true  sqrt(rel_rmse^2 - ref_noise_rel^2): the error against
 *                the true gradient, since E|g - ref|^2 = E|g - true|^2 +
 *                E|ref - true|^2 (empty unless rel_rmse > 2 ref_noise_rel)
 *   worst_share  the largest single entry's share of |g_k - ref|^2: near 1
 *                when a few entries with heavy-tailed estimates dominate
 *   dir_rel_err  the same as rel_rmse for M directional derivatives <g, v_j>,
 *                v_j,i = s_j,i * theta_i with random signs s = +-1: a 1 %
 *                multiplicative perturbation of every entry at once, which
 *                keeps empty voxels empty and albedos in range.
 * The adjoint methods give every entry, so both metrics. Finite differences
 * (central, common random numbers, majorants frozen with room for the step)
 * give every entry only for parameters of at most --fd-max-entries values
 * (2 renders per entry, step fd_default_step); for larger parameters they
 * give the M directional derivatives, (L_w(theta + h v) - L_w(theta - h v)) /
 * 2h with h = 0.01, 2 renders each, and only dir_rel_err. wall_s is the time
 * of one estimate: one adjoint pass (the primal render that produces w is
 * the same for every method and not counted), all 2n renders of a full
 * finite difference, or the 2 renders of one directional derivative.
 *
 * Seeds: repetition k at the i-th spp uses seed 1 + 1000 i + k for every
 * method, so methods meet the same random numbers (PRB's pass 1 and a
 * finite difference's renders trace the same camera paths) and their
 * difference is less noisy than two independent runs'.
 *
 * --map log|softplus: the error of the gradient in theta, sigma = map(theta)
 * (adjoint/adam.h, what `pbdr optimize --param-map` steps): every entry of
 * the estimates and of the reference is multiplied by d sigma / d theta at
 * the parameter's values (floored as the optimiser floors them). The
 * reference is the same (cached) sigma-gradient, and so is the time of an
 * estimate: the chain rule is one multiplication per entry. Directional
 * derivatives are unchanged (a direction +-theta_i of sigma is +-1 of log's
 * theta).
 *
 * --max-s S: once a method's median time at one spp exceeds S seconds, its
 * larger spp values are skipped (and printed as such), to bound a run. */
#include <errno.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <unistd.h>

#include "adjoint/adam.h"
#include "adjoint/adjoint.h"
#include "adjoint/fd.h"
#include "bench_util.h"
#include "core/params.h"
#include "core/rng.h"
#include "pbdr.h"
#include "transport/scene.h"

#define MAX_DEFINES 64
#define MAX_LIST 16
#define MAX_SEEDS 64
#define MAX_DIRS 64
#define REF_CHUNK 16         /* default spp of each reference pass (--ref-chunk) */
#define W_SPP 64             /* spp of the renders that define w */
#define TARGET_FACTOR 0.5f   /* the target's parameter values, relative */
#define DIR_STEP 0.01        /* finite-difference step along a direction (relative) */
#define CACHE_MAGIC "PBDRREF2"

/* A gradient method and, for media, a density estimator. */
typedef struct method_spec {
    char name[16];           /* as given: prb, rb, fd, prb-null, prb-poisson, prb-drt, rb-null, ... */
    int fd;
    pbdr_grad_method method;
    pbdr_density_estimator density;
    int density_given;       /* the name chose an estimator (grids) */
} method_spec;

typedef struct acc_options {
    const char *scene, *param, *csv, *cache, *label;
    pbdr_define defines[MAX_DEFINES], ref_defines[MAX_DEFINES];
    size_t define_count, ref_define_count;
    method_spec methods[MAX_LIST];
    int method_count;
    method_spec ref_method;
    int ref_method_given;
    int spp[MAX_LIST], spp_count;
    int seeds, dirs, ref_spp, ref_chunk, threads, fd_max_entries;
    double max_s, ref_max_s;
    adam_map map;
} acc_options;

static const char *density_name(pbdr_density_estimator d)
{
    return d == PBDR_DENSITY_POISSON ? "poisson" : (d == PBDR_DENSITY_DIFF_RATIO ? "drt" : "null");
}

/* The estimator's name in a cached reference's key: the Poisson-point
 * estimator was called drt when the references in bench/results/ref were
 * computed (it is the same estimator, so they stay valid). */
static const char *density_cache_name(pbdr_density_estimator d)
{
    return d == PBDR_DENSITY_POISSON ? "drt" : (d == PBDR_DENSITY_DIFF_RATIO ? "diff-ratio-tracking" : "null");
}

/* "prb", "rb", "fd", optionally "-null" / "-poisson" / "-drt". */
static int parse_method(const char *s, method_spec *m)
{
    memset(m, 0, sizeof *m);
    snprintf(m->name, sizeof m->name, "%s", s);
    m->density = PBDR_DENSITY_POISSON;
    const char *dash = strchr(s, '-');
    size_t base = dash ? (size_t)(dash - s) : strlen(s);
    if (base == 3 && strncmp(s, "prb", 3) == 0)
        m->method = PBDR_GRAD_PRB;
    else if (base == 2 && strncmp(s, "rb", 2) == 0)
        m->method = PBDR_GRAD_RB;
    else if (base == 2 && strncmp(s, "fd", 2) == 0 && !dash)
        m->fd = 1;
    else
        return 0;
    /* TODO(visibility issue): vertex positions with and without the boundary
     * term: a "-noboundary" suffix mapping to the adjoint option that
     * disables edge sampling, once `vertex_positions` and `--no-boundary`
     * land; bench/run's vertex_accuracy section then runs prb,prb-noboundary,fd. */
    if (dash) {
        if (strcmp(dash + 1, "null") == 0)
            m->density = PBDR_DENSITY_NULL_COLLISION;
        else if (strcmp(dash + 1, "drt") == 0)
            m->density = PBDR_DENSITY_DIFF_RATIO;
        else if (strcmp(dash + 1, "poisson") != 0)
            return 0;
        m->density_given = 1;
    }
    return 1;
}

/* ------------------------------------------------------------ the scene */

typedef struct acc_scene {
    pbdr_context *ctx;
    pbdr_scene *sc;
    param *p;
    const sensor *s;
    size_t n;                /* entries of the parameter */
    float *chain;            /* --map: d sigma / d theta per entry (NULL: sigma itself) */
    float *dir_theta;        /* --map: the entries' values, over chain (the directions' scale) */
} acc_scene;

static pbdr_status open_scene(pbdr_context *ctx, const acc_options *o, const pbdr_define *defines,
                              size_t define_count, acc_scene *a)
{
    memset(a, 0, sizeof *a);
    a->ctx = ctx;
    pbdr_scene_options sopt;
    pbdr_scene_options_init(&sopt);
    sopt.defines = defines;
    sopt.define_count = define_count;
    pbdr_status st = pbdr_scene_load_file(ctx, o->scene, &sopt, &a->sc);
    if (st != PBDR_OK)
        return st;
    if (a->sc->sensor_count == 0)
        return pbdr_fail(ctx, PBDR_ERROR_INVALID_ARGUMENT, "%s has no sensor", o->scene);
    a->s = &a->sc->sensors[0];
    a->p = params_find(&a->sc->params, o->param);
    if (!a->p)
        return pbdr_fail(ctx, PBDR_ERROR_INVALID_ARGUMENT, "%s has no parameter '%s' (see pbdr info --params)",
                         o->scene, o->param);
    a->n = a->p->size;
    return param_enable_grad(ctx, a->p);
}

static void close_scene(acc_scene *a)
{
    if (a->sc)
        pbdr_scene_release(a->sc);
    free(a->chain);
    free(a->dir_theta);
    memset(a, 0, sizeof *a);
}

static pbdr_status render(acc_scene *a, int spp, uint64_t seed, image *out)
{
    pbdr_render_options ro;
    pbdr_render_options_init(&ro);
    ro.spp = spp;
    ro.seed = seed;
    ro.seed_set = 1;
    return render_rgb(a->ctx, a->sc, &ro, out, NULL);
}

/* L_w of one render: sum over pixels and channels of w * I. */
static pbdr_status linear_loss(acc_scene *a, const image *w, int spp, uint64_t seed, double *value)
{
    image I;
    pbdr_status st = render(a, spp, seed, &I);
    if (st != PBDR_OK)
        return st;
    double s = 0;
    for (size_t i = 0; i < (size_t)I.width * I.height * 3; i++)
        s += (double)w->data[i] * (double)I.data[i];
    image_free(&I);
    *value = s;
    return PBDR_OK;
}

/* w = d(L2)/d(image) of a render against a target with the parameter at
 * TARGET_FACTOR of its value (clamped to its range). */
static pbdr_status loss_weights(acc_scene *a, image *w)
{
    param *p = a->p;
    float *saved = malloc(a->n * sizeof *saved);
    if (!saved)
        return pbdr_fail(a->ctx, PBDR_ERROR_OUT_OF_MEMORY, "out of memory");
    memcpy(saved, p->data, a->n * sizeof *saved);
    for (size_t i = 0; i < a->n; i++)
        p->data[i] = fmaxf(p->lo, fminf(p->hi, p->data[i] * TARGET_FACTOR));
    image T = {0}, I = {0};
    pbdr_status st = param_changed(a->ctx, p);
    if (st == PBDR_OK)
        st = render(a, W_SPP, 99, &T);
    memcpy(p->data, saved, a->n * sizeof *saved);
    free(saved);
    pbdr_status restored = param_changed(a->ctx, p);
    if (st == PBDR_OK)
        st = restored;
    if (st == PBDR_OK)
        st = render(a, W_SPP, 98, &I);
    double value;
    if (st == PBDR_OK)
        st = loss_eval(a->ctx, PBDR_LOSS_L2, &I, &T, &value, w);
    image_free(&T);
    image_free(&I);
    return st;
}

static pbdr_status adjoint_pass(acc_scene *a, const method_spec *m, const image *w, int spp, uint64_t seed,
                                double *seconds, adjoint_stats *stats)
{
    params_zero_grad(&a->sc->params);
    adjoint_options ao = {.sensor = 0, .spp = spp, .seed = seed, .method = m->method, .density = m->density};
    double t0 = now_seconds();
    pbdr_status st = adjoint_render(a->ctx, a->sc, &ao, w, stats);
    *seconds = now_seconds() - t0;
    return st;
}

/* ------------------------------------------------------------ the reference */

static void project(const float *g, const float *theta, size_t n, int dirs, double *out);

typedef struct reference {
    image w;                 /* the loss weights */
    int groups;              /* G independent batches */
    float *group;            /* G x n: each batch's mean */
    float *ref;              /* the mean of the batches */
    int spp;                 /* total of both halves */
    int spp_requested;       /* what was asked for (more than spp when --ref-max-s ran out) */
    int cached;
    double seconds;          /* to compute it (0 when read from the cache) */
    char commit[64];         /* that computed it */
    char method[16];
    uint64_t nonfinite;
} reference;

static void reference_free(reference *r)
{
    image_free(&r->w);
    free(r->group);
    free(r->ref);
    memset(r, 0, sizeof *r);
}

/* The cache key: what determines the reference apart from its spp. */
static int reference_key(const acc_options *o, const acc_scene *a, const method_spec *rm, uint64_t *key,
                         char *desc, size_t desc_size)
{
    uint64_t scene_hash = FNV_OFFSET, data_hash = FNV_OFFSET;
    if (!fnv1a_file(o->scene, &scene_hash))
        return 0;
    for (size_t i = 0; i < a->sc->params.count; i++) {
        const param *q = &a->sc->params.items[i];
        data_hash = fnv1a(q->name, strlen(q->name), data_hash);
        data_hash = fnv1a(q->data, q->size * sizeof(float), data_hash);
    }
    size_t used = (size_t)snprintf(desc, desc_size,
                                   "bench-accuracy reference v1\nscene %s (fnv1a %016llx)\nparameter data fnv1a %016llx\n"
                                   "param %s\nmethod %s density %s\nw: L2 at %d spp vs target x%g\ndefines",
                                   o->scene, (unsigned long long)scene_hash, (unsigned long long)data_hash, o->param,
                                   rm->fd ? "fd" : (rm->method == PBDR_GRAD_RB ? "rb" : "prb"),
                                   density_cache_name(rm->density), W_SPP, (double)TARGET_FACTOR);
    /* The settings the reference is computed with: -D, with a --ref-define
     * of the same name replacing it, then the other --ref-defines. */
    for (size_t i = 0; i < o->define_count + o->ref_define_count && used < desc_size; i++) {
        const pbdr_define *d = i < o->define_count ? &o->defines[i] : &o->ref_defines[i - o->define_count];
        int replaced = 0, duplicate = 0;
        for (size_t k = 0; k < o->ref_define_count; k++) {
            if (i < o->define_count && strcmp(o->ref_defines[k].name, d->name) == 0)
                replaced = 1;
            if (i >= o->define_count && k > i - o->define_count && strcmp(o->ref_defines[k].name, d->name) == 0)
                duplicate = 1;
        }
        if (replaced || duplicate)
            continue;
        used += (size_t)snprintf(desc + used, desc_size - used, " %s=%s", d->name, d->value);
    }
    if (used < desc_size)
        snprintf(desc + used, desc_size - used, "\n");
    *key = fnv1a(desc, strlen(desc), FNV_OFFSET) ^ scene_hash;
    return 1;
}

typedef struct cache_header {
    char magic[8];
    uint64_t key;
    int32_t spp, width, height, spp_requested, groups, pad;
    uint64_t n;
    double seconds;
    uint64_t nonfinite;
    char commit[64];
    char method[16];
} cache_header;

static int reference_alloc(reference *r, size_t n)
{
    r->group = malloc((size_t)r->groups * n * sizeof *r->group);
    r->ref = malloc(n * sizeof *r->ref);
    return r->group && r->ref;
}

/* ref = the mean of the batches. */
static void reference_mean(reference *r, size_t n)
{
    for (size_t i = 0; i < n; i++) {
        double m = 0;
        for (int g = 0; g < r->groups; g++)
            m += r->group[(size_t)g * n + i];
        r->ref[i] = (float)(m / r->groups);
    }
}

static int cache_read(pbdr_context *ctx, const char *path, uint64_t key, size_t n, int width, int height,
                      int min_spp, reference *r)
{
    FILE *f = fopen(path, "rb");
    if (!f)
        return 0;
    cache_header h;
    int ok = fread(&h, sizeof h, 1, f) == 1 && memcmp(h.magic, CACHE_MAGIC, 8) == 0 && h.key == key &&
             h.n == n && h.width == width && h.height == height && h.groups >= 2 && h.groups <= 64 &&
             (h.spp >= min_spp || h.spp_requested >= min_spp);
    size_t np = (size_t)width * height * 3, ng = (size_t)h.groups * n;
    r->groups = h.groups;
    ok = ok && image_alloc(ctx, &r->w, width, height, 3) == PBDR_OK && reference_alloc(r, n) &&
         fread(r->w.data, sizeof(float), np, f) == np && fread(r->group, sizeof(float), ng, f) == ng;
    fclose(f);
    if (!ok) {
        reference_free(r);
        return 0;
    }
    reference_mean(r, n);
    r->spp = h.spp;
    r->spp_requested = h.spp_requested;
    r->cached = 1;
    r->nonfinite = h.nonfinite;
    r->seconds = h.seconds;
    memcpy(r->commit, h.commit, sizeof r->commit);
    r->commit[sizeof r->commit - 1] = 0;
    memcpy(r->method, h.method, sizeof r->method);
    r->method[sizeof r->method - 1] = 0;
    return 1;
}

/* Written under a temporary name and renamed, so an interrupted run leaves no
 * truncated reference behind. */
static int cache_write(const char *path, uint64_t key, size_t n, const reference *r, const char *desc)
{
    char tmp[4200];
    snprintf(tmp, sizeof tmp, "%s.tmp.%ld", path, (long)getpid());
    FILE *f = fopen(tmp, "wb");
    if (!f)
        return 0;
    cache_header h;
    memset(&h, 0, sizeof h);
    memcpy(h.magic, CACHE_MAGIC, 8);
    h.key = key;
    h.spp = r->spp;
    h.spp_requested = r->spp_requested;
    h.groups = r->groups;
    h.width = r->w.width;
    h.height = r->w.height;
    h.n = n;
    h.seconds = r->seconds;
    h.nonfinite = r->nonfinite;
    snprintf(h.commit, sizeof h.commit, "%s", r->commit);
    snprintf(h.method, sizeof h.method, "%s", r->method);
    size_t np = (size_t)r->w.width * r->w.height * 3, ng = (size_t)r->groups * n;
    int ok = fwrite(&h, sizeof h, 1, f) == 1 && fwrite(r->w.data, sizeof(float), np, f) == np &&
             fwrite(r->group, sizeof(float), ng, f) == ng;
    ok = fclose(f) == 0 && ok;
    if (ok)
        ok = rename(tmp, path) == 0;
    if (!ok) {
        remove(tmp);
        return 0;
    }
    /* A readable description beside it. */
    char txt[4200];
    snprintf(txt, sizeof txt, "%.*s.txt", (int)(strlen(path) - 4), path);
    FILE *t = fopen(txt, "w");
    if (t) {
        fprintf(t, "%sspp %d of %d asked for (%d batches)\ncomputed by commit %s in %.1f s; %llu non-finite contributions\n", desc,
                r->spp, r->spp_requested, r->groups, r->commit, r->seconds, (unsigned long long)r->nonfinite);
        fclose(t);
    }
    return 1;
}

/* Computes the reference: G batches, each the double-precision mean of
 * chunk-spp passes. The batches take turns chunk by chunk, so that when
 * max_s runs out first they all stop at the same size. */
static pbdr_status reference_compute(acc_scene *a, const method_spec *rm, int ref_spp, int chunk, double max_s,
                                     reference *r)
{
    pbdr_status st = loss_weights(a, &r->w);
    if (st != PBDR_OK)
        return st;
    /* Enough batches for a steady noise estimate of a small parameter (G - 1
     * degrees of freedom per entry); two suffice for a large one, where the
     * entries supply the degrees of freedom, and keep the cache small. */
    r->groups = a->n <= 1024 ? 8 : 2;
    int G = r->groups;
    int chunks = ref_spp / G / chunk;
    if (chunks < 1)
        chunks = 1;
    r->spp_requested = G * chunks * chunk;
    double *acc = calloc((size_t)G * a->n, sizeof *acc);
    if (!acc || !reference_alloc(r, a->n)) {
        free(acc);
        return pbdr_fail(a->ctx, PBDR_ERROR_OUT_OF_MEMORY, "out of memory for the reference");
    }
    double t0 = now_seconds();
    int done = 0; /* chunks per batch */
    for (; done < chunks && st == PBDR_OK; done++) {
        if (done > 0 && now_seconds() - t0 > max_s) {
            printf("  reference: stopped at %d spp after %.1f s (--ref-max-s)\n", G * done * chunk,
                   now_seconds() - t0);
            break;
        }
        for (int g = 0; g < G && st == PBDR_OK; g++) {
            double t;
            adjoint_stats as = {0};
            /* Seeds far from the measured ones (1 + ...), distinct per chunk. */
            st = adjoint_pass(a, rm, &r->w, chunk, 1000000u * (uint64_t)(g + 1) + (uint64_t)done, &t, &as);
            r->nonfinite += as.nonfinite;
            double *dst = acc + (size_t)g * a->n;
            for (size_t i = 0; i < a->n && st == PBDR_OK; i++)
                dst[i] += (double)a->p->grad[i];
        }
        if (done % 4 == 3 || done + 1 == chunks) {
            printf("  reference: %d / %d spp, %.1f s\n", G * (done + 1) * chunk, G * chunks * chunk,
                   now_seconds() - t0);
            fflush(stdout);
        }
    }
    r->spp = G * done * chunk;
    for (size_t i = 0; i < (size_t)G * a->n; i++)
        r->group[i] = (float)(acc[i] / done);
    free(acc);
    reference_mean(r, a->n);
    r->seconds = now_seconds() - t0;
    return st;
}

/* The reference's own noise relative to its size: the batch-means estimate
 * of the standard error of the mean, sum_i sum_g (A_g,i - ref_i)^2 / (G (G-1)),
 * over |ref|^2; and the same for the directional derivatives. */
static void reference_noise(const reference *r, const float *theta, size_t n, int dirs, double ref_norm2,
                            const double *ref_dir, double *noise, double *dir_noise)
{
    int G = r->groups;
    double v = 0, vd = 0, rd2 = 0, proj[MAX_DIRS];
    float *dev = malloc(n * sizeof *dev);
    for (int g = 0; g < G; g++) {
        const float *A = r->group + (size_t)g * n;
        for (size_t i = 0; i < n; i++) {
            double d = (double)A[i] - (double)r->ref[i];
            v += d * d;
            if (dev)
                dev[i] = (float)d;
        }
        if (dev) {
            project(dev, theta, n, dirs, proj);
            for (int j = 0; j < dirs; j++)
                vd += proj[j] * proj[j];
        }
    }
    free(dev);
    for (int j = 0; j < dirs; j++)
        rd2 += ref_dir[j] * ref_dir[j];
    *noise = sqrt(v / (G * (G - 1.0)) / ref_norm2);
    *dir_noise = sqrt(vd / (G * (G - 1.0)) / rd2);
}

/* ------------------------------------------------------------ directions */

/* v_j,i = s_j,i theta_i with s = +-1 from a hash of (j, i). */
static double dir_component(int j, size_t i, float theta)
{
    return (splitmix64(((uint64_t)j << 40) ^ (uint64_t)i) >> 63) ? (double)theta : -(double)theta;
}

static void project(const float *g, const float *theta, size_t n, int dirs, double *out)
{
    for (int j = 0; j < dirs; j++) {
        double s = 0;
        for (size_t i = 0; i < n; i++)
            s += (double)g[i] * dir_component(j, i, theta[i]);
        out[j] = s;
    }
}

/* ------------------------------------------------------------ measurements */

typedef struct acc_row {
    const method_spec *m;
    int spp, seeds, passes, dirs;
    double wall_median, wall_min;
    double rel_rmse, rel_std, rel_bias, dir_rel_err;
    double worst_share;      /* mean over seeds of the worst entry's share of |g - ref|^2 */
    uint64_t nonfinite, rays;
    int skipped;
} acc_row;

/* The statistics of K full-gradient estimates against the reference. */
typedef struct grad_stats {
    double *sum, *sum2;      /* per entry: sum_k g and sum_k g^2 */
    double err2[MAX_SEEDS];  /* |g_k - ref|^2 */
    double worst[MAX_SEEDS]; /* the largest entry's share of err2 */
    double dir[MAX_SEEDS][MAX_DIRS];
    int k;
} grad_stats;

static void stats_add(grad_stats *gs, const float *g, const reference *r, const float *theta, size_t n, int dirs)
{
    double e = 0, worst = 0;
    for (size_t i = 0; i < n; i++) {
        double d = (double)g[i] - (double)r->ref[i];
        e += d * d;
        worst = fmax(worst, d * d);
        gs->sum[i] += g[i];
        gs->sum2[i] += (double)g[i] * g[i];
    }
    gs->err2[gs->k] = e;
    gs->worst[gs->k] = e > 0 ? worst / e : 0;
    project(g, theta, n, dirs, gs->dir[gs->k]);
    gs->k++;
}

static void stats_finish(const grad_stats *gs, const reference *r, size_t n, double ref_norm2, acc_row *row)
{
    int K = gs->k;
    double e = 0, var = 0, bias = 0, worst = 0;
    for (int k = 0; k < K; k++) {
        e += gs->err2[k];
        worst += gs->worst[k] / K;
    }
    for (size_t i = 0; i < n; i++) {
        double mean = gs->sum[i] / K;
        if (K > 1)
            var += fmax(0.0, (gs->sum2[i] - K * mean * mean) / (K - 1));
        double d = mean - r->ref[i];
        bias += d * d;
    }
    row->rel_rmse = sqrt(e / K / ref_norm2);
    row->rel_std = K > 1 ? sqrt(var / ref_norm2) : NAN;
    row->rel_bias = sqrt(bias / ref_norm2);
    row->worst_share = worst;
}

static double dir_error(double (*dir)[MAX_DIRS], int K, int dirs, const double *ref_dir)
{
    double e = 0, norm = 0;
    for (int j = 0; j < dirs; j++) {
        norm += ref_dir[j] * ref_dir[j];
        for (int k = 0; k < K; k++)
            e += (dir[k][j] - ref_dir[j]) * (dir[k][j] - ref_dir[j]);
    }
    return sqrt(e / K / norm);
}

/* Seeds of (spp index si, repetition k): distinct for every point so that
 * points at different spp do not share their first samples. */
static uint64_t point_seed(int si, int k) { return 1u + 1000u * (uint64_t)si + (uint64_t)k; }

static pbdr_status measure_adjoint(acc_scene *a, const acc_options *o, const method_spec *m, const reference *r,
                                   int si, const double *ref_dir, double ref_norm2, acc_row *row)
{
    grad_stats gs = {0};
    gs.sum = calloc(a->n, sizeof(double));
    gs.sum2 = calloc(a->n, sizeof(double));
    if (!gs.sum || !gs.sum2) {
        free(gs.sum);
        free(gs.sum2);
        return pbdr_fail(a->ctx, PBDR_ERROR_OUT_OF_MEMORY, "out of memory");
    }
    double t[MAX_SEEDS];
    pbdr_status st = PBDR_OK;
    for (int k = 0; k < o->seeds && st == PBDR_OK; k++) {
        adjoint_stats as = {0};
        st = adjoint_pass(a, m, &r->w, row->spp, point_seed(si, k), &t[k], &as);
        if (st != PBDR_OK)
            break;
        row->nonfinite += as.nonfinite;
        row->rays = as.rays;
        for (size_t i = 0; a->chain && i < a->n; i++)
            a->p->grad[i] *= a->chain[i];
        stats_add(&gs, a->p->grad, r, a->dir_theta ? a->dir_theta : a->p->data, a->n, o->dirs);
    }
    if (st == PBDR_OK) {
        stats_finish(&gs, r, a->n, ref_norm2, row);
        row->dir_rel_err = dir_error(gs.dir, gs.k, o->dirs, ref_dir);
        row->wall_median = median(t, o->seeds);
        row->wall_min = minimum(t, o->seeds);
        row->passes = 1;
    }
    free(gs.sum);
    free(gs.sum2);
    return st;
}

/* Central differences of L_w for every entry (small parameters). */
static pbdr_status measure_fd_full(acc_scene *a, const acc_options *o, const reference *r, int si,
                                   const double *ref_dir, double ref_norm2, acc_row *row)
{
    param *p = a->p;
    float relative = 0.f, density = 0.f;
    for (size_t i = 0; i < a->n; i++)
        fd_majorant_margins(a->sc, p, i, fd_default_step(p->data[i]), &relative, &density);
    fd_majorant_state saved = {0};
    pbdr_status st = fd_freeze_majorants(a->ctx, a->sc, relative, density, &saved);
    if (st != PBDR_OK)
        return st;
    grad_stats gs = {0};
    gs.sum = calloc(a->n, sizeof(double));
    gs.sum2 = calloc(a->n, sizeof(double));
    float *g = calloc(a->n, sizeof *g);
    if (!gs.sum || !gs.sum2 || !g)
        st = pbdr_fail(a->ctx, PBDR_ERROR_OUT_OF_MEMORY, "out of memory");
    double t[MAX_SEEDS];
    for (int k = 0; k < o->seeds && st == PBDR_OK; k++) {
        double t0 = now_seconds();
        uint64_t seed = point_seed(si, k);
        for (size_t i = 0; i < a->n && st == PBDR_OK; i++) {
            const float v0 = p->data[i], h = fd_default_step(v0);
            float up = v0 + h, down = v0 - h;
            if (up > p->hi || down < p->lo) {
                st = pbdr_fail(a->ctx, PBDR_ERROR_INVALID_ARGUMENT, "'%s'[%zu] = %g: a step of %g leaves [%g, %g]",
                               p->name, i, (double)v0, (double)h, (double)p->lo, (double)p->hi);
                break;
            }
            double lu = 0, ld = 0;
            p->data[i] = up;
            if ((st = param_changed(a->ctx, p)) == PBDR_OK)
                st = linear_loss(a, &r->w, row->spp, seed, &lu);
            p->data[i] = down;
            if (st == PBDR_OK && (st = param_changed(a->ctx, p)) == PBDR_OK)
                st = linear_loss(a, &r->w, row->spp, seed, &ld);
            p->data[i] = v0;
            pbdr_status restored = param_changed(a->ctx, p);
            if (st == PBDR_OK)
                st = restored;
            g[i] = (float)((lu - ld) / ((double)up - (double)down));
        }
        t[k] = now_seconds() - t0;
        if (st == PBDR_OK)
            stats_add(&gs, g, r, p->data, a->n, o->dirs);
    }
    pbdr_status unfrozen = fd_unfreeze_majorants(a->ctx, a->sc, &saved);
    if (st == PBDR_OK)
        st = unfrozen;
    if (st == PBDR_OK) {
        stats_finish(&gs, r, a->n, ref_norm2, row);
        row->dir_rel_err = dir_error(gs.dir, gs.k, o->dirs, ref_dir);
        row->wall_median = median(t, o->seeds);
        row->wall_min = minimum(t, o->seeds);
        row->passes = (int)(2 * a->n);
    }
    free(gs.sum);
    free(gs.sum2);
    free(g);
    return st;
}

/* Central differences of L_w along each direction v_j (large parameters). */
static pbdr_status measure_fd_dirs(acc_scene *a, const acc_options *o, const reference *r, int si,
                                   const double *ref_dir, acc_row *row)
{
    param *p = a->p;
    float *theta = malloc(a->n * sizeof *theta);
    if (!theta)
        return pbdr_fail(a->ctx, PBDR_ERROR_OUT_OF_MEMORY, "out of memory");
    memcpy(theta, p->data, a->n * sizeof *theta);
    for (size_t i = 0; i < a->n; i++)
        if (theta[i] * (1 + DIR_STEP) > p->hi || theta[i] * (1 - DIR_STEP) < p->lo) {
            free(theta);
            return pbdr_fail(a->ctx, PBDR_ERROR_INVALID_ARGUMENT, "'%s'[%zu] = %g: a 1 %% step leaves [%g, %g]",
                             p->name, i, (double)theta[i], (double)p->lo, (double)p->hi);
        }
    float relative = 0.f, density = 0.f;
    for (size_t i = 0; i < a->n; i++)
        if (theta[i] != 0.f)
            fd_majorant_margins(a->sc, p, i, (float)DIR_STEP * fabsf(theta[i]), &relative, &density);
    fd_majorant_state saved = {0};
    pbdr_status st = fd_freeze_majorants(a->ctx, a->sc, relative, 0.f, &saved);
    double dir[MAX_SEEDS][MAX_DIRS], t[MAX_SEEDS * MAX_DIRS];
    int nt = 0;
    for (int k = 0; k < o->seeds && st == PBDR_OK; k++)
        for (int j = 0; j < o->dirs && st == PBDR_OK; j++) {
            double t0 = now_seconds(), l[2] = {0, 0};
            uint64_t seed = point_seed(si, k);
            for (int side = 0; side < 2 && st == PBDR_OK; side++) {
                double h = side == 0 ? DIR_STEP : -DIR_STEP;
                for (size_t i = 0; i < a->n; i++)
                    p->data[i] = (float)((double)theta[i] + h * dir_component(j, i, theta[i]));
                if ((st = param_changed(a->ctx, p)) == PBDR_OK)
                    st = linear_loss(a, &r->w, row->spp, seed, &l[side]);
            }
            t[nt++] = now_seconds() - t0;
            dir[k][j] = (l[0] - l[1]) / (2 * DIR_STEP);
        }
    memcpy(p->data, theta, a->n * sizeof *theta);
    free(theta);
    pbdr_status restored = param_changed(a->ctx, p);
    pbdr_status unfrozen = fd_unfreeze_majorants(a->ctx, a->sc, &saved);
    if (st == PBDR_OK)
        st = restored != PBDR_OK ? restored : unfrozen;
    if (st == PBDR_OK) {
        row->dir_rel_err = dir_error(dir, o->seeds, o->dirs, ref_dir);
        row->rel_rmse = row->rel_std = row->rel_bias = row->worst_share = NAN;
        row->wall_median = median(t, nt);
        row->wall_min = minimum(t, nt);
        row->passes = 2;
    }
    return st;
}

/* ------------------------------------------------------------ the CSV */

typedef struct machine_info {
    char commit[64], cpu[256], command[8192];
    long cores;
    int threads;
} machine_info;

static void csv_number(FILE *f, double v)
{
    if (isfinite(v))
        fprintf(f, ",%.6g", v);
    else
        fprintf(f, ",");
}

static int write_csv(const acc_options *o, const acc_scene *a, const reference *r, double ref_noise,
                     double ref_dir_noise, const acc_row *rows, int nrows, const machine_info *mi, double peak_rss)
{
    FILE *f = fopen(o->csv, "a");
    if (!f)
        return 0;
    fseek(f, 0, SEEK_END);
    if (ftell(f) == 0)
        fprintf(f, "bench,scene,param,label,commit,machine_cores,cpu_model,threads,width,height,max_depth,"
                   "enabled_values,method,density,spp,seeds,passes_per_grad,wall_s_median,wall_s_min,rel_rmse,"
                   "rel_std,rel_bias,dir_rel_err,rel_rmse_vs_true,worst_share,dirs,ref_method,ref_spp,ref_noise_rel,ref_dir_noise_rel,"
                   "ref_commit,ref_cached,ref_s,nonfinite,rays_per_pass,peak_rss_mb,command\n");
    int grid = a->p->kind == PBDR_PARAM_GRID;
    for (int i = -1; i < nrows; i++) {
        const acc_row *row = i >= 0 ? &rows[i] : NULL;
        if (row && row->skipped)
            continue;
        fprintf(f, "%s,%s,%s,", row ? "accuracy" : "accuracy_ref", o->scene, o->param);
        csv_quoted(f, o->label ? o->label : "");
        fprintf(f, ",%s,%ld,%s,%d,%d,%d,%d,%zu", mi->commit, mi->cores, mi->cpu, mi->threads, a->s->crop_w,
                a->s->crop_h, a->sc->integrator.max_depth, a->n);
        if (row) {
            const method_spec *m = row->m;
            fprintf(f, ",%s,%s,%d,%d,%d", m->fd ? "fd" : (m->method == PBDR_GRAD_RB ? "rb" : "prb"),
                    grid && !m->fd ? density_name(m->density) : "-", row->spp, row->seeds, row->passes);
            csv_number(f, row->wall_median);
            csv_number(f, row->wall_min);
            csv_number(f, row->rel_rmse);
            csv_number(f, row->rel_std);
            csv_number(f, row->rel_bias);
            csv_number(f, row->dir_rel_err);
            /* E|g - ref|^2 = E|g - true|^2 + E|ref - true|^2 for independent
             * estimates: the error against the true gradient, when the
             * reference's noise is small enough to subtract. */
            double d = row->rel_rmse * row->rel_rmse - ref_noise * ref_noise;
            csv_number(f, row->rel_rmse > 2 * ref_noise ? sqrt(d) : NAN);
            csv_number(f, row->worst_share);
        } else {
            fprintf(f, ",%s,%s,%d,%d,%d", r->method, "-", r->spp, r->groups, r->spp / o->ref_chunk);
            csv_number(f, r->cached ? NAN : r->seconds);
            fprintf(f, ",,,,,,,");
        }
        fprintf(f, ",%d,%s,%d", o->dirs, r->method, r->spp);
        csv_number(f, ref_noise);
        csv_number(f, ref_dir_noise);
        fprintf(f, ",%s,%d", r->commit, r->cached);
        csv_number(f, r->seconds);
        fprintf(f, ",%llu,%llu,%.1f,", (unsigned long long)(row ? row->nonfinite : r->nonfinite),
                (unsigned long long)(row ? row->rays : 0), peak_rss);
        csv_quoted(f, mi->command);
        fputc('\n', f);
    }
    return fclose(f) == 0;
}

/* ------------------------------------------------------------ main */

static void usage(FILE *f)
{
    fprintf(f,
            "usage: bench-accuracy SCENE.xml --param NAME [-D name=value]... [--methods LIST] [--spp LIST]\n"
            "                      [--seeds K] [--dirs M] [--ref-spp N] [--ref-chunk N] [--ref-max-s S] [--ref-method M]\n"
            "                      [--ref-define name=value]... [--cache DIR] [--label TEXT] [--max-s S] [--fd-max-entries N] [--threads T]\n"
            "                      [--map linear|log|softplus]\n"
            "                      [--csv FILE]\n"
            "methods: prb, rb, fd; for grids prb-null, prb-poisson, prb-drt, rb-null, rb-poisson, rb-drt\n"
            "(null-collision factors, Poisson points along the flights, or differential ratio tracking).\n"
            "Defaults: --methods prb,rb,fd (grids prb-null,prb-poisson,prb-drt,rb-poisson,fd),\n"
            "--spp 1,4,16,64, --seeds 3, --dirs 4, --ref-spp 4096, --ref-method prb (grids prb-drt),\n"
            "--cache bench/results/ref, --fd-max-entries 16.\n");
}

static int parse_int(const char *s, int lo, int hi, int *out)
{
    char *end;
    errno = 0;
    long v = strtol(s, &end, 10);
    if (errno || end == s || *end || v < lo || v > hi)
        return 0;
    *out = (int)v;
    return 1;
}

static int parse_define(char *val, pbdr_define *list, size_t *count)
{
    char *eq = strchr(val, '=');
    if (!eq || eq == val || *count == MAX_DEFINES)
        return 0;
    *eq = 0;
    list[(*count)++] = (pbdr_define){val, eq + 1};
    return 1;
}

static int parse_args(int argc, char **argv, acc_options *o)
{
    memset(o, 0, sizeof *o);
    o->seeds = 3;
    o->dirs = 4;
    o->ref_spp = 4096;
    o->ref_chunk = REF_CHUNK;
    o->cache = "bench/results/ref";
    o->fd_max_entries = 16;
    o->max_s = INFINITY;
    o->ref_max_s = INFINITY;
    o->spp_count = 4;
    memcpy(o->spp, (int[]){1, 4, 16, 64}, 4 * sizeof(int));
    if (argc < 2 || argv[1][0] == '-')
        return 0;
    o->scene = argv[1];
    for (int i = 2; i < argc; i++) {
        const char *a = argv[i];
        char *val = i + 1 < argc ? argv[i + 1] : NULL;
        if (!val) {
            fprintf(stderr, "bench-accuracy: error: %s needs a value\n", a);
            return 0;
        }
        i++;
        if (strcmp(a, "--param") == 0) {
            o->param = val;
        } else if (strcmp(a, "--csv") == 0) {
            o->csv = val;
        } else if (strcmp(a, "--cache") == 0) {
            o->cache = val;
        } else if (strcmp(a, "--label") == 0) {
            o->label = val;
        } else if (strcmp(a, "--map") == 0) {
            if (strcmp(val, "log") == 0)
                o->map = ADAM_MAP_LOG;
            else if (strcmp(val, "softplus") == 0)
                o->map = ADAM_MAP_SOFTPLUS;
            else if (strcmp(val, "linear") != 0)
                goto bad;
        } else if (strcmp(a, "-D") == 0) {
            if (!parse_define(val, o->defines, &o->define_count))
                goto bad;
        } else if (strcmp(a, "--ref-define") == 0) {
            if (!parse_define(val, o->ref_defines, &o->ref_define_count))
                goto bad;
        } else if (strcmp(a, "--seeds") == 0) {
            if (!parse_int(val, 1, MAX_SEEDS, &o->seeds))
                goto bad;
        } else if (strcmp(a, "--dirs") == 0) {
            if (!parse_int(val, 1, MAX_DIRS, &o->dirs))
                goto bad;
        } else if (strcmp(a, "--ref-spp") == 0) {
            if (!parse_int(val, 1, 1 << 24, &o->ref_spp))
                goto bad;
        } else if (strcmp(a, "--ref-chunk") == 0) {
            if (!parse_int(val, 1, 1 << 16, &o->ref_chunk))
                goto bad;
        } else if (strcmp(a, "--fd-max-entries") == 0) {
            if (!parse_int(val, 0, 1 << 20, &o->fd_max_entries))
                goto bad;
        } else if (strcmp(a, "--threads") == 0) {
            if (!parse_int(val, 0, 4096, &o->threads))
                goto bad;
        } else if (strcmp(a, "--max-s") == 0) {
            char *end;
            o->max_s = strtod(val, &end);
            if (end == val || *end || !(o->max_s > 0))
                goto bad;
        } else if (strcmp(a, "--ref-max-s") == 0) {
            char *end;
            o->ref_max_s = strtod(val, &end);
            if (end == val || *end || !(o->ref_max_s > 0))
                goto bad;
        } else if (strcmp(a, "--ref-method") == 0) {
            if (!parse_method(val, &o->ref_method) || o->ref_method.fd)
                goto bad;
            o->ref_method_given = 1;
        } else if (strcmp(a, "--methods") == 0) {
            char buf[256];
            snprintf(buf, sizeof buf, "%s", val);
            o->method_count = 0;
            for (char *tok = strtok(buf, ","); tok; tok = strtok(NULL, ","))
                if (o->method_count == MAX_LIST || !parse_method(tok, &o->methods[o->method_count++]))
                    goto bad;
        } else if (strcmp(a, "--spp") == 0) {
            char buf[256];
            snprintf(buf, sizeof buf, "%s", val);
            o->spp_count = 0;
            for (char *tok = strtok(buf, ","); tok; tok = strtok(NULL, ","))
                if (o->spp_count == MAX_LIST || !parse_int(tok, 1, 1 << 20, &o->spp[o->spp_count++]))
                    goto bad;
            if (!o->spp_count)
                goto bad;
        } else {
            fprintf(stderr, "bench-accuracy: error: unexpected argument '%s'\n", a);
            return 0;
        }
        continue;
    bad:
        fprintf(stderr, "bench-accuracy: error: bad value '%s' for %s\n", val, a);
        return 0;
    }
    if (!o->param) {
        fprintf(stderr, "bench-accuracy: error: --param is required\n");
        return 0;
    }
    return 1;
}

static int fail(pbdr_context *ctx, pbdr_status st)
{
    const char *msg = pbdr_last_error(ctx);
    fprintf(stderr, "bench-accuracy: error: %s\n", msg && *msg ? msg : pbdr_status_string(st));
    return 1;
}

/* Finds the reference in the cache or computes it (in a scene loaded with the
 * --ref-define overrides when there are any) and caches it. */
static pbdr_status get_reference(pbdr_context *ctx, const acc_options *o, acc_scene *a, const method_spec *rm,
                                 const char *commit, reference *r)
{
    uint64_t key;
    char desc[4096];
    if (!reference_key(o, a, rm, &key, desc, sizeof desc))
        return pbdr_fail(ctx, PBDR_ERROR_IO, "cannot read %s", o->scene);
    char path[4096];
    snprintf(path, sizeof path, "%s/%016llx.ref", o->cache, (unsigned long long)key);
    if (cache_read(ctx, path, key, a->n, a->s->crop_w, a->s->crop_h, o->ref_spp, r)) {
        printf("reference: %s (%d spp by %s, computed by commit %s)\n", path, r->spp, r->method, r->commit);
        return PBDR_OK;
    }
    printf("reference: computing %d spp with %s into %s\n", o->ref_spp, rm->name, path);
    fflush(stdout);
    pbdr_status st;
    if (o->ref_define_count) {
        pbdr_define all[2 * MAX_DEFINES];
        memcpy(all, o->defines, o->define_count * sizeof *all);
        memcpy(all + o->define_count, o->ref_defines, o->ref_define_count * sizeof *all);
        acc_scene ra;
        st = open_scene(ctx, o, all, o->define_count + o->ref_define_count, &ra);
        if (st == PBDR_OK && (ra.n != a->n || ra.s->crop_w != a->s->crop_w || ra.s->crop_h != a->s->crop_h))
            st = pbdr_fail(ctx, PBDR_ERROR_INVALID_ARGUMENT, "--ref-define changed the parameter or the film size");
        if (st == PBDR_OK)
            st = reference_compute(&ra, rm, o->ref_spp, o->ref_chunk, o->ref_max_s, r);
        close_scene(&ra);
    } else {
        st = reference_compute(a, rm, o->ref_spp, o->ref_chunk, o->ref_max_s, r);
    }
    if (st != PBDR_OK)
        return st;
    snprintf(r->commit, sizeof r->commit, "%s", commit);
    snprintf(r->method, sizeof r->method, "%s", rm->name);
    mkdir(o->cache, 0755);
    if (!cache_write(path, key, a->n, r, desc))
        fprintf(stderr, "bench-accuracy: warning: cannot write %s (the reference is used but not cached)\n", path);
    printf("reference: %d spp in %.1f s\n", r->spp, r->seconds);
    return PBDR_OK;
}

int main(int argc, char **argv)
{
    machine_info mi;
    command_line(argc, argv, mi.command, sizeof mi.command);
    acc_options o;
    if (!parse_args(argc, argv, &o)) {
        usage(stderr);
        return 2;
    }
    pbdr_context_options copt;
    pbdr_context_options_init(&copt);
    copt.threads = o.threads;
    pbdr_context *ctx;
    if (pbdr_context_create(&copt, &ctx) != PBDR_OK) {
        fprintf(stderr, "bench-accuracy: error: cannot create a context\n");
        return 1;
    }
    git_commit(mi.commit, sizeof mi.commit);
    cpu_model(mi.cpu, sizeof mi.cpu);
    mi.cores = sysconf(_SC_NPROCESSORS_ONLN);
    mi.threads = ctx->threads;

    acc_scene a;
    pbdr_status st = open_scene(ctx, &o, o.defines, o.define_count, &a);
    if (st != PBDR_OK)
        return fail(ctx, st);
    int grid = a.p->kind == PBDR_PARAM_GRID;
    if (!o.method_count) {
        const char *defaults = grid ? "prb-null,prb-poisson,prb-drt,rb-poisson,fd" : "prb,rb,fd";
        char buf[64];
        snprintf(buf, sizeof buf, "%s", defaults);
        for (char *tok = strtok(buf, ","); tok; tok = strtok(NULL, ","))
            parse_method(tok, &o.methods[o.method_count++]);
    }
    if (!o.ref_method_given)
        parse_method(grid ? "prb-drt" : "prb", &o.ref_method);
    printf("bench-accuracy %s %s%s%s: %zu values, %dx%d, max_depth %d, %d threads; commit %s; %s (%ld cores)\n",
           o.scene, o.param, o.label ? " " : "", o.label ? o.label : "", a.n, a.s->crop_w, a.s->crop_h,
           a.sc->integrator.max_depth, ctx->threads, mi.commit, mi.cpu, mi.cores);
    fflush(stdout);

    reference r = {0};
    if ((st = get_reference(ctx, &o, &a, &o.ref_method, mi.commit, &r)) != PBDR_OK)
        return fail(ctx, st);
    if (o.map != ADAM_MAP_LINEAR) {
        /* theta-space: the chain rule on every entry, as adam_step applies it. */
        a.chain = malloc(a.n * sizeof *a.chain);
        a.dir_theta = malloc(a.n * sizeof *a.dir_theta);
        if (!a.chain || !a.dir_theta)
            return fail(ctx, pbdr_fail(ctx, PBDR_ERROR_OUT_OF_MEMORY, "out of memory"));
        float top = 1.f;
        for (size_t i = 0; i < a.n; i++)
            top = fabsf(a.p->data[i]) > top ? fabsf(a.p->data[i]) : top;
        float floor_ = ADAM_MAP_FLOOR_REL * top;
        for (size_t i = 0; i < a.n; i++) {
            float x = a.p->data[i] > floor_ ? a.p->data[i] : floor_;
            a.chain[i] = adam_map_derivative(o.map, adam_map_inverse(o.map, x));
            a.dir_theta[i] = a.p->data[i] / a.chain[i];
        }
        for (size_t i = 0; i < a.n; i++)
            r.ref[i] *= a.chain[i];
        for (int g = 0; g < r.groups; g++)
            for (size_t i = 0; i < a.n; i++)
                r.group[(size_t)g * a.n + i] *= a.chain[i];
        printf("gradients in theta, sigma = %s(theta), floor %g\n", o.map == ADAM_MAP_LOG ? "exp" : "softplus",
               (double)floor_);
    }
    double ref_norm2 = 0;
    for (size_t i = 0; i < a.n; i++)
        ref_norm2 += (double)r.ref[i] * r.ref[i];
    if (!(ref_norm2 > 0))
        return fail(ctx, pbdr_fail(ctx, PBDR_ERROR_NUMERIC, "the reference gradient is zero: nothing to compare"));
    double ref_dir[MAX_DIRS], ref_noise, ref_dir_noise;
    const float *dir_scale = a.dir_theta ? a.dir_theta : a.p->data;
    project(r.ref, dir_scale, a.n, o.dirs, ref_dir);
    reference_noise(&r, dir_scale, a.n, o.dirs, ref_norm2, ref_dir, &ref_noise, &ref_dir_noise);
    printf("reference noise (standard error of its %d batch means, relative to |ref|): %.3g, directional %.3g\n",
           r.groups, ref_noise, ref_dir_noise);
    fflush(stdout);

    acc_row rows[MAX_LIST * MAX_LIST];
    int nrows = 0;
    printf("  %-9s %6s %6s %10s %10s %9s %9s %9s %9s %9s %9s\n", "method", "spp", "seeds", "s median", "s min",
           "rel rmse", "rel std", "rel bias", "dir err", "worst", "nonfinite");
    for (int mi_ = 0; mi_ < o.method_count && st == PBDR_OK; mi_++) {
        const method_spec *m = &o.methods[mi_];
        int skip = 0;
        for (int si = 0; si < o.spp_count && st == PBDR_OK; si++) {
            acc_row *row = &rows[nrows++];
            memset(row, 0, sizeof *row);
            row->m = m;
            row->spp = o.spp[si];
            row->seeds = o.seeds;
            row->dirs = o.dirs;
            if (skip) {
                row->skipped = 1;
                printf("  %-9s %6d  skipped (the previous spp took more than --max-s %.0f s)\n", m->name, row->spp,
                       o.max_s);
                continue;
            }
            if (!m->fd)
                st = measure_adjoint(&a, &o, m, &r, si, ref_dir, ref_norm2, row);
            else if (a.n <= (size_t)o.fd_max_entries)
                st = measure_fd_full(&a, &o, &r, si, ref_dir, ref_norm2, row);
            else
                st = measure_fd_dirs(&a, &o, &r, si, ref_dir, row);
            if (st != PBDR_OK)
                break;
            printf("  %-9s %6d %6d %10.3f %10.3f %9.4g %9.4g %9.4g %9.4g %9.3g %9llu\n", m->name, row->spp,
                   row->seeds, row->wall_median, row->wall_min, row->rel_rmse, row->rel_std, row->rel_bias,
                   row->dir_rel_err, row->worst_share, (unsigned long long)row->nonfinite);
            fflush(stdout);
            skip = row->wall_median > o.max_s;
        }
    }
    if (st != PBDR_OK)
        return fail(ctx, st);
    double rss = peak_rss_mb();
    printf("  peak RSS %.1f MB\n", rss);
    if (o.csv && !write_csv(&o, &a, &r, ref_noise, ref_dir_noise, rows, nrows, &mi, rss)) {
        fprintf(stderr, "bench-accuracy: error: cannot write %s\n", o.csv);
        return 1;
    }
    reference_free(&r);
    close_scene(&a);
    pbdr_context_release(ctx);
    return 0;
}

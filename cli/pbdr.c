/* The `pbdr` command: render, differentiate and inspect Mitsuba 3 scenes.
 *
 *   pbdr render SCENE.xml [-o OUT.exr|OUT.png] [--spp N] [--seed S] [--threads T]
 *               [-D name=value]... [--quiet]
 *   pbdr grad SCENE.xml (--target REF.exr | --target-scene REF.xml [--target-spp N])
 *             --param NAME [--param NAME]... [--loss l2|l1|rel_l2] [--spp N] [--seed S]
 *             [--method prb|rb|fd] [--density null|poisson|drt] [--fd-indices i,j,k] [--fd-step H]
 *             [-D name=value]... [--threads T] [--quiet] -o OUTDIR
 *   pbdr info SCENE.xml [--params] [-D name=value]...
 *
 * grad renders the scene at --spp with seed S (default: the scene's), takes
 * the loss against the target (a file, or --target-scene rendered at
 * --target-spp with seed S + 2; -D applies to both scenes) and writes
 * OUTDIR/grad.json plus a .vdb / .exr / .npy per array parameter (see
 * adjoint/grad_io.h). --fd-indices are flat indices into a parameter's stored
 * data (grids: their brick storage), the layout of its gradient buffer.
 *
 * Exit status 0 on success; otherwise one line "pbdr: error: ..." on stderr. */
#include <errno.h>
#include <limits.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#include <unistd.h>

#include "adjoint/adjoint.h"
#include "adjoint/fd.h"
#include "adjoint/grad_io.h"
#include "adjoint/step.h"
#include "pbdr.h"
#include "transport/scene.h"

#define MAX_DEFINES 256
#define MAX_GRAD_PARAMS 64

typedef struct cli_options {
    const char *command;
    const char *scene;
    const char *output;
    int spp;
    int threads;
    long long max_grid_mb;    /* 0: the library's default */
    unsigned long long seed;
    int seed_set;
    int quiet;
    int list_params;
    pbdr_define defines[MAX_DEFINES];
    size_t define_count;
    /* grad */
    const char *target, *target_scene;
    int target_spp;
    const char *param_names[MAX_GRAD_PARAMS];
    size_t param_count;
    pbdr_loss_type loss;
    const char *loss_name;
    const char *method_name; /* "prb", "rb", "fd" */
    pbdr_density_estimator density;
    const char *density_name;
    size_t *fd_indices;
    size_t fd_index_count;
    float fd_step;           /* 0: fd_default_step */
    int no_boundary;         /* --no-boundary: interior terms only */
    int independent;         /* --independent: the adjoint walks paths of its own seed (S + 1) */
    int edge_spp;            /* --edge-spp: boundary samples per pixel (0: spp) */
} cli_options;

static int cli_error(const char *fmt, const char *arg)
{
    fprintf(stderr, "pbdr: error: ");
    fprintf(stderr, fmt, arg);
    fputc('\n', stderr);
    return 2;
}

static void usage(FILE *f)
{
    fprintf(f, "usage: pbdr render SCENE.xml [-o OUT.exr|OUT.png] [--spp N] [--seed S] [--threads T]\n"
               "                   [-D name=value]... [--quiet]\n"
               "       pbdr grad SCENE.xml (--target REF.exr | --target-scene REF.xml [--target-spp N])\n"
               "                 --param NAME [--param NAME]... [--loss l2|l1|rel_l2] [--spp N] [--seed S]\n"
               "                 [--method prb|rb|fd] [--density null|poisson|drt] [--fd-indices i,j,k] [--fd-step H]\n"
               "                 [--no-boundary] [--edge-spp N] [--independent]\n"
               "                 [-D name=value]... [--threads T] [--quiet] -o OUTDIR\n"
               "       pbdr info SCENE.xml [--params] [-D name=value]... [--threads T] [--seed S] [--quiet]\n"
               "  every command: --max-grid-mb N   refuse grid files that expand past N MB\n"
               "                                   (default: half the physical memory)\n");
}

/* Parses a whole decimal integer in [lo, hi]. */
static int parse_int(const char *s, long long lo, long long hi, long long *out)
{
    char *end;
    errno = 0;
    long long v = strtoll(s, &end, 10);
    if (errno || end == s || *end || v < lo || v > hi)
        return 0;
    *out = v;
    return 1;
}

/* Parses "i,j,k": non-negative whole numbers separated by commas. */
static int parse_index_list(const char *s, size_t **out, size_t *count)
{
    size_t n = 1;
    for (const char *c = s; *c; c++)
        n += *c == ',';
    size_t *idx = malloc(n * sizeof *idx);
    if (!idx)
        return 0;
    const char *c = s;
    for (size_t i = 0; i < n; i++) {
        char *end;
        errno = 0;
        if (*c < '0' || *c > '9') {
            free(idx);
            return 0;
        }
        unsigned long long v = strtoull(c, &end, 10);
        if (errno || (*end != ',' && *end != '\0') || (*end == '\0') != (i + 1 == n)) {
            free(idx);
            return 0;
        }
        idx[i] = (size_t)v;
        c = end + 1;
    }
    free(*out);
    *out = idx;
    *count = n;
    return 1;
}

/* Looks up a word in a NULL-terminated list; returns its index or -1. */
static int parse_choice(const char *s, const char *const *words)
{
    for (int i = 0; s && words[i]; i++)
        if (strcmp(s, words[i]) == 0)
            return i;
    return -1;
}

static int parse_args(int argc, char **argv, cli_options *o)
{
    memset(o, 0, sizeof *o);
    if (argc < 2) {
        usage(stderr);
        return 2;
    }
    o->command = argv[1];
    if (strcmp(o->command, "-h") == 0 || strcmp(o->command, "--help") == 0) {
        usage(stdout);
        exit(0);
    }
    /* `optimize` is dispatched before parse_args. */
    if (strcmp(o->command, "render") != 0 && strcmp(o->command, "info") != 0 && strcmp(o->command, "grad") != 0)
        return cli_error("unknown command '%s' (expected render, grad, optimize or info)", o->command);
    int grad = strcmp(o->command, "grad") == 0;
    o->target_spp = 256;
    o->loss = PBDR_LOSS_L2;
    o->loss_name = "l2";
    o->method_name = "prb";
    o->density = PBDR_DENSITY_DIFF_RATIO; /* the lowest error per unit time (bench/README.md) */
    o->density_name = "drt";
    static const char *const losses[] = {"l2", "l1", "rel_l2", NULL};
    static const char *const methods[] = {"prb", "rb", "fd", NULL};
    static const char *const densities[] = {"null", "poisson", "drt", NULL};
    static const pbdr_density_estimator density_kinds[] = {PBDR_DENSITY_NULL_COLLISION, PBDR_DENSITY_POISSON,
                                                           PBDR_DENSITY_DIFF_RATIO};
    for (int i = 2; i < argc; i++) {
        const char *a = argv[i];
        const char *val = i + 1 < argc ? argv[i + 1] : NULL;
        long long v;
        int k;
        if (grad && (strcmp(a, "--target") == 0 || strcmp(a, "--target-scene") == 0)) {
            if (!val)
                return cli_error("%s needs a file name", a);
            if (strcmp(a, "--target") == 0)
                o->target = val;
            else
                o->target_scene = val;
            i++;
        } else if (grad && strcmp(a, "--target-spp") == 0) {
            if (!val || !parse_int(val, 1, 1 << 24, &v))
                return cli_error("--target-spp needs a whole number from 1 to 16777216, not '%s'", val ? val : "");
            o->target_spp = (int)v;
            i++;
        } else if (grad && strcmp(a, "--param") == 0) {
            if (!val)
                return cli_error("%s", "--param needs a parameter name (see pbdr info --params)");
            if (o->param_count == MAX_GRAD_PARAMS)
                return cli_error("%s", "too many --param options");
            o->param_names[o->param_count++] = val;
            i++;
        } else if (grad && strcmp(a, "--loss") == 0) {
            if ((k = parse_choice(val, losses)) < 0)
                return cli_error("--loss needs l2, l1 or rel_l2, not '%s'", val ? val : "");
            o->loss = (pbdr_loss_type)k;
            o->loss_name = losses[k];
            i++;
        } else if (grad && strcmp(a, "--method") == 0) {
            if ((k = parse_choice(val, methods)) < 0)
                return cli_error("--method needs prb, rb or fd, not '%s'", val ? val : "");
            o->method_name = methods[k];
            i++;
        } else if (grad && strcmp(a, "--density") == 0) {
            if ((k = parse_choice(val, densities)) < 0)
                return cli_error("--density needs null, poisson or drt, not '%s'", val ? val : "");
            o->density = density_kinds[k];
            o->density_name = densities[k];
            i++;
        } else if (grad && strcmp(a, "--fd-indices") == 0) {
            if (!val || !parse_index_list(val, &o->fd_indices, &o->fd_index_count))
                return cli_error("--fd-indices needs whole numbers separated by commas, not '%s'", val ? val : "");
            i++;
        } else if (grad && strcmp(a, "--no-boundary") == 0) {
            o->no_boundary = 1;
        } else if (grad && strcmp(a, "--independent") == 0) {
            o->independent = 1;
        } else if (grad && strcmp(a, "--edge-spp") == 0) {
            if (!val || !parse_int(val, 1, 1 << 24, &v))
                return cli_error("--edge-spp needs a whole number from 1 to 16777216, not '%s'", val ? val : "");
            o->edge_spp = (int)v;
            i++;
        } else if (grad && strcmp(a, "--fd-step") == 0) {
            char *end;
            double h = val ? strtod(val, &end) : 0;
            if (!val || end == val || *end || !(h > 0) || !(h < 1e30))
                return cli_error("--fd-step needs a positive number, not '%s'", val ? val : "");
            o->fd_step = (float)h;
            i++;
        } else if (strcmp(a, "-o") == 0 || strcmp(a, "--output") == 0) {
            if (!val)
                return cli_error("%s needs a file name", a);
            o->output = val;
            i++;
        } else if (strcmp(a, "--spp") == 0) {
            if (!val || !parse_int(val, 1, 1 << 24, &v))
                return cli_error("--spp needs a whole number from 1 to 16777216, not '%s'", val ? val : "");
            o->spp = (int)v;
            i++;
        } else if (strcmp(a, "--threads") == 0) {
            if (!val || !parse_int(val, 1, 4096, &v))
                return cli_error("--threads needs a whole number from 1 to 4096, not '%s'", val ? val : "");
            o->threads = (int)v;
            i++;
        } else if (strcmp(a, "--max-grid-mb") == 0) {
            if (!val || !parse_int(val, 1, (long long)1 << 40, &v))
                return cli_error("--max-grid-mb needs a positive whole number of megabytes, not '%s'", val ? val : "");
            o->max_grid_mb = v;
            i++;
        } else if (strcmp(a, "--seed") == 0) {
            if (!val || !parse_int(val, 0, LLONG_MAX, &v))
                return cli_error("--seed needs a non-negative whole number, not '%s'", val ? val : "");
            o->seed = (unsigned long long)v;
            o->seed_set = 1;
            i++;
        } else if (strcmp(a, "--quiet") == 0 || strcmp(a, "-q") == 0) {
            o->quiet = 1;
        } else if (strcmp(a, "--params") == 0 && strcmp(o->command, "info") == 0) {
            o->list_params = 1;
        } else if (strncmp(a, "-D", 2) == 0) {
            const char *def = a[2] ? a + 2 : val;
            if (!a[2])
                i++;
            if (!def)
                return cli_error("%s", "-D needs name=value");
            const char *eq = strchr(def, '=');
            if (!eq || eq == def)
                return cli_error("-D needs name=value, not '%s'", def);
            if (o->define_count == MAX_DEFINES)
                return cli_error("%s", "too many -D definitions");
            char *name = strndup(def, (size_t)(eq - def));
            if (!name)
                return cli_error("%s", "out of memory");
            o->defines[o->define_count].name = name;
            o->defines[o->define_count].value = eq + 1;
            o->define_count++;
        } else if (a[0] == '-' && a[1]) {
            return cli_error("unknown option '%s'", a);
        } else if (!o->scene) {
            o->scene = a;
        } else {
            return cli_error("unexpected argument '%s'", a);
        }
    }
    if (!o->scene)
        return cli_error("%s needs a scene file", o->command);
    if (grad) {
        if (!o->target == !o->target_scene)
            return cli_error("%s", o->target ? "give --target or --target-scene, not both"
                                             : "grad needs --target REF.exr or --target-scene REF.xml");
        if (o->param_count == 0)
            return cli_error("%s", "grad needs at least one --param NAME (see pbdr info --params)");
        if (!o->output)
            return cli_error("%s", "grad needs -o OUTDIR");
    }
    return 0;
}

static void progress_bar(void *user, size_t done, size_t total)
{
    (void)user;
    int width = 40, filled = (int)((double)done / (double)total * width);
    char bar[64];
    for (int i = 0; i < width; i++)
        bar[i] = i < filled ? '#' : '.';
    bar[width] = '\0';
    fprintf(stderr, "\r[%s] %3d%%", bar, (int)(100.0 * (double)done / (double)total));
    if (done == total)
        fputc('\n', stderr);
    fflush(stderr);
}

static void print_params(const pbdr_scene *scene)
{
    static const char *const kinds[] = {"float", "rgb", "texture", "grid", "array"};
    size_t n = pbdr_scene_param_count(scene), fixed = 0;
    for (size_t i = 0; i < n; i++) {
        pbdr_param_info p = {.size = sizeof p};
        fixed += pbdr_scene_param_info(scene, i, &p) == PBDR_OK && p.no_derivative;
    }
    printf("parameters (%zu, %zu differentiable; 'fixed': no derivative, writable only):\n", n, n - fixed);
    for (size_t i = 0; i < n; i++) {
        pbdr_param_info p = {.size = sizeof p};
        if (pbdr_scene_param_info(scene, i, &p) != PBDR_OK)
            continue;
        printf("  %-48s %-8s %-5s %10zu floats", p.name, kinds[p.kind], p.no_derivative ? "fixed" : "diff",
               p.value_count);
        if (p.kind == PBDR_PARAM_TEXTURE || p.kind == PBDR_PARAM_GRID)
            printf("  [%d x %d x %d]", p.shape[0], p.shape[1], p.shape[2]);
        for (size_t k = 0; k < p.alias_count; k++)
            printf("%s%s", k ? ", " : "  also ", p.aliases[k]);
        if (p.no_derivative)
            printf("  (%s)", p.no_derivative);
        putchar('\n');
    }
}

static int fail(pbdr_context *ctx, pbdr_status st)
{
    const char *msg = pbdr_last_error(ctx);
    fprintf(stderr, "pbdr: error: %s\n", msg && *msg ? msg : pbdr_status_string(st));
    return 1;
}

static double seconds_since(const struct timespec *t0)
{
    struct timespec t1;
    clock_gettime(CLOCK_MONOTONIC, &t1);
    return (double)(t1.tv_sec - t0->tv_sec) + 1e-9 * (double)(t1.tv_nsec - t0->tv_nsec);
}

/* The target image: a file, or a render of another scene through its own
 * first sensor (which must have the same crop size). */
static pbdr_status grad_target(pbdr_context *ctx, const cli_options *o, const sensor *s, uint64_t seed, image *T)
{
    if (o->target)
        return grad_read_target(ctx, o->target, s->crop_w, s->crop_h, T);
    pbdr_scene_options sopt;
    pbdr_scene_options_init(&sopt);
    sopt.defines = o->defines;
    sopt.define_count = o->define_count;
    pbdr_scene *ts = NULL;
    pbdr_status st = pbdr_scene_load_file(ctx, o->target_scene, &sopt, &ts);
    if (st != PBDR_OK)
        return st;
    if (ts->sensor_count == 0 || ts->sensors[0].crop_w != s->crop_w || ts->sensors[0].crop_h != s->crop_h) {
        st = pbdr_fail(ctx, PBDR_ERROR_INVALID_ARGUMENT, "%s: the target scene's sensor does not render %dx%d",
                       o->target_scene, s->crop_w, s->crop_h);
    } else {
        pbdr_render_options ropt;
        pbdr_render_options_init(&ropt);
        ropt.spp = o->target_spp;
        ropt.seed = seed;
        ropt.seed_set = 1;
        st = render_rgb(ctx, ts, &ropt, T, NULL);
    }
    pbdr_scene_release(ts);
    return st;
}

/* Finite differences for every entry of scalar and rgb parameters and for
 * the --fd-indices of the others, against frozen majorants. */
static pbdr_status grad_fd(pbdr_context *ctx, pbdr_scene *sc, const cli_options *o, const pbdr_render_options *ropt,
                           const image *T, param **params, grad_result *res, double *loss, size_t *renders)
{
    float relative = 0.f, density = 0.f;
    for (size_t i = 0; i < o->param_count; i++) {
        param *p = params[i];
        int all = p->kind == PBDR_PARAM_FLOAT || p->kind == PBDR_PARAM_RGB;
        size_t n = all ? p->size : o->fd_index_count;
        double *values = calloc(n ? n : 1, sizeof *values);
        if (!values)
            return pbdr_fail(ctx, PBDR_ERROR_OUT_OF_MEMORY, "out of memory");
        res[i].values = values;
        res[i].count = n;
        res[i].indices = all ? NULL : o->fd_indices;
        for (size_t k = 0; k < n; k++) {
            size_t idx = all ? k : o->fd_indices[k];
            float h = o->fd_step > 0 ? o->fd_step : fd_default_step(p->data[idx]);
            fd_majorant_margins(sc, p, idx, h, &relative, &density);
        }
    }
    fd_majorant_state saved = {0};
    pbdr_status st = fd_freeze_majorants(ctx, sc, relative, density, &saved);
    if (st != PBDR_OK)
        return st;
    st = primal_loss(ctx, sc, ropt, o->loss, T, loss, NULL, NULL);
    *renders = 1;
    for (size_t i = 0; i < o->param_count && st == PBDR_OK; i++) {
        param *p = params[i];
        double *values = (double *)res[i].values;
        for (size_t k = 0; k < res[i].count && st == PBDR_OK; k++) {
            size_t idx = res[i].indices ? res[i].indices[k] : k;
            float h = o->fd_step > 0 ? o->fd_step : fd_default_step(p->data[idx]);
            int one_sided = 0;
            st = fd_loss_gradient(ctx, sc, ropt, o->loss, T, p, idx, h, &values[k], &one_sided);
            res[i].one_sided |= one_sided;
            *renders += 2;
        }
    }
    pbdr_status unfrozen = fd_unfreeze_majorants(ctx, sc, &saved);
    return st != PBDR_OK ? st : unfrozen;
}

/* pbdr grad: the loss of a render at --spp with seed S against the target,
 * and its gradient with respect to each --param, into OUTDIR. */
static int run_grad(pbdr_context *ctx, pbdr_scene *sc, const cli_options *o)
{
    param *params[MAX_GRAD_PARAMS];
    grad_result res[MAX_GRAD_PARAMS];
    memset(res, 0, sizeof res);
    image T = {0};
    int fd = strcmp(o->method_name, "fd") == 0;
    pbdr_status st = PBDR_OK;
    if (sc->sensor_count == 0)
        st = pbdr_fail(ctx, PBDR_ERROR_INVALID_ARGUMENT, "%s: the scene has no sensor", o->scene);
    if (st == PBDR_OK)
        st = grad_resolve_params(ctx, sc, o->param_names, o->param_count, params);
    for (size_t i = 0; i < o->param_count && st == PBDR_OK && fd; i++) {
        const param *p = params[i];
        if (p->kind == PBDR_PARAM_FLOAT || p->kind == PBDR_PARAM_RGB)
            continue;
        if (!o->fd_indices)
            st = pbdr_fail(ctx, PBDR_ERROR_INVALID_ARGUMENT,
                           "'%s' has %zu entries: --method fd needs --fd-indices i,j,k to choose some",
                           o->param_names[i], p->size);
        for (size_t k = 0; k < o->fd_index_count && st == PBDR_OK; k++)
            if (o->fd_indices[k] >= p->size)
                st = pbdr_fail(ctx, PBDR_ERROR_INVALID_ARGUMENT, "--fd-indices %zu is out of range for '%s' (%zu entries)",
                               o->fd_indices[k], o->param_names[i], p->size);
    }
    if (st == PBDR_OK)
        st = grad_prepare_outdir(ctx, o->output);
    if (st != PBDR_OK)
        return fail(ctx, st);

    const sensor *s = &sc->sensors[0];
    uint64_t seed = o->seed_set ? o->seed : s->seed;
    int spp = o->spp > 0 ? o->spp : s->spp;
    /* The target render gets seed S + 2: independent of the primal (S) and
     * adjoint (S + 1) passes, so its noise does not cancel against theirs. */
    st = grad_target(ctx, o, s, seed + 2, &T);
    if (st != PBDR_OK)
        return fail(ctx, st);

    pbdr_render_options ropt;
    pbdr_render_options_init(&ropt);
    ropt.spp = spp;
    ropt.seed = seed;
    ropt.seed_set = 1;
    grad_summary sum = {.loss_name = o->loss_name, .spp = spp, .seed = seed, .method = o->method_name,
                        .density = o->density_name, .fd_step = o->fd_step};
    uint64_t rays = 0;
    size_t renders = 0;
    struct timespec t0;
    clock_gettime(CLOCK_MONOTONIC, &t0);
    for (size_t i = 0; i < o->param_count; i++) {
        res[i].name = o->param_names[i];
        res[i].p = params[i];
    }
    if (fd) {
        st = grad_fd(ctx, sc, o, &ropt, &T, params, res, &sum.loss, &renders);
    } else {
        for (size_t i = 0; i < o->param_count && st == PBDR_OK; i++)
            st = param_enable_grad(ctx, params[i]);
        params_zero_grad(&sc->params);
        pbdr_render_stats pstats = {0};
        /* The gradient of the expected loss is E[dL/dI . dI/dtheta]: an
         * unbiased estimate of that product needs dL/dI and dI/dtheta
         * estimated independently. PRB's adjoint replays the render's own
         * paths (seed S), each sample carrying dL/dI at the image without it
         * (adjoint/step.h); --independent (and RB) gives the adjoint paths of
         * its own, seed S + 1. */
        grad_step_options gopt = {
            .adjoint = {.sensor = 0, .spp = spp, .seed = seed,
                        .method = strcmp(o->method_name, "rb") == 0 ? PBDR_GRAD_RB : PBDR_GRAD_PRB,
                        .density = o->density, .no_boundary = o->no_boundary, .boundary_spp = o->edge_spp},
            .loss = o->loss, .weight = 1.f, .independent = o->independent, .independent_seed = seed + 1};
        adjoint_stats astats = {0};
        if (st == PBDR_OK)
            st = grad_step(ctx, sc, &gopt, &T, &sum.loss, NULL, &pstats, &astats);
        if (st == PBDR_OK && astats.moving_dropped && !o->quiet)
            fprintf(stderr, "pbdr: warning: %llu vertex-gradient parts behind mirror or glass chains were dropped "
                            "(past the moving-geometry term's window of vertices, or a point-like light's hard "
                            "shadow seen only through them: pbdr_adjoint_stats.moving_dropped)\n",
                    (unsigned long long)astats.moving_dropped);
        for (size_t i = 0; i < o->param_count; i++)
            res[i].grad = params[i]->grad;
        rays = pstats.rays + astats.rays;
        sum.nonfinite_dropped = astats.nonfinite;
    }
    sum.seconds = seconds_since(&t0);
    if (st == PBDR_OK)
        st = grad_write_outputs(ctx, o->output, res, o->param_count, &sum);
    int rc = st == PBDR_OK ? 0 : fail(ctx, st);
    if (st == PBDR_OK && !o->quiet) {
        printf("loss %.6g (%s, %d spp, %s)\n", sum.loss, o->loss_name, spp, o->method_name);
        for (size_t i = 0; i < o->param_count; i++) {
            double sums[3];
            int channels = grad_channel_sums(&res[i], sums);
            printf("  %-40s sum", res[i].name);
            for (int c = 0; c < channels; c++)
                printf(" %.6g", sums[c]);
            printf("%s\n", res[i].one_sided ? "  (one-sided)" : "");
        }
        if (fd)
            printf("%s/grad.json: %.3f s, %zu renders\n", o->output, sum.seconds, renders);
        else
            printf("%s/grad.json: %.3f s, %.3g rays/s%s\n", o->output, sum.seconds,
                   sum.seconds > 0 ? (double)rays / sum.seconds : 0.0,
                   sum.nonfinite_dropped ? ", some non-finite contributions dropped" : "");
    }
    for (size_t i = 0; i < o->param_count; i++)
        free((double *)res[i].values);
    image_free(&T);
    return rc;
}

/* `pbdr optimize` (cli/optimize.c). */
int cli_optimize(int argc, char **argv);

int main(int argc, char **argv)
{
    if (argc >= 2 && strcmp(argv[1], "optimize") == 0)
        return cli_optimize(argc, argv);
    cli_options o;
    int rc = parse_args(argc, argv, &o);
    if (rc)
        return rc;
    pbdr_context_options copt;
    pbdr_context_options_init(&copt);
    copt.threads = o.threads;
    copt.max_grid_bytes = (size_t)o.max_grid_mb << 20;
    pbdr_context *ctx;
    if (pbdr_context_create(&copt, &ctx) != PBDR_OK) {
        fprintf(stderr, "pbdr: error: cannot create a context\n");
        return 1;
    }
    pbdr_scene_options sopt;
    pbdr_scene_options_init(&sopt);
    sopt.defines = o.defines;
    sopt.define_count = o.define_count;
    pbdr_scene *scene = NULL;
    pbdr_status st = pbdr_scene_load_file(ctx, o.scene, &sopt, &scene);
    if (st != PBDR_OK) {
        rc = fail(ctx, st);
        goto done;
    }
    if (strcmp(o.command, "info") == 0) {
        size_t n = pbdr_scene_describe(scene, NULL, 0);
        char *text = malloc(n + 1);
        if (text) {
            pbdr_scene_describe(scene, text, n + 1);
            fputs(text, stdout);
            free(text);
        }
        if (o.list_params)
            print_params(scene);
        goto done;
    }
    if (strcmp(o.command, "grad") == 0) {
        rc = run_grad(ctx, scene, &o);
        goto done;
    }
    const char *output = o.output ? o.output : "out.exr";
    pbdr_scene_info info = {.size = sizeof info};
    pbdr_scene_get_info(scene, &info);
    if (info.sensors == 0) {
        fprintf(stderr, "pbdr: error: %s: the scene has no sensor to render\n", o.scene);
        rc = 1;
        goto done;
    }
    pbdr_render_options ropt;
    pbdr_render_options_init(&ropt);
    ropt.spp = o.spp;
    ropt.seed = o.seed;
    ropt.seed_set = o.seed_set;
    if (!o.quiet && isatty(STDERR_FILENO))
        ropt.progress = progress_bar;
    pbdr_image *img = NULL;
    pbdr_render_stats stats = {.size = sizeof stats};
    st = pbdr_render(ctx, scene, &ropt, &img, &stats);
    if (st == PBDR_OK)
        st = pbdr_image_write(ctx, img, output);
    pbdr_image_release(img);
    if (st != PBDR_OK) {
        rc = fail(ctx, st);
        goto done;
    }
    if (!o.quiet)
        printf("%s: %.3f s, %.3g samples/s, %.3g rays/s\n", output, stats.seconds,
               (double)stats.samples / stats.seconds, (double)stats.rays / stats.seconds);
done:
    pbdr_scene_release(scene);
    pbdr_context_release(ctx);
    for (size_t i = 0; i < o.define_count; i++)
        free((char *)o.defines[i].name);
    free(o.fd_indices);
    return rc;
}

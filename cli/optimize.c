/* `pbdr optimize`: fits scene parameters to target images of several views.
 *
 *   pbdr optimize SCENE.xml (--target-scene REF.xml [--target-spp N] | --targets DIR)
 *                 --param NAME [--param NAME]... [--iters N] [--spp N] [--lr X]
 *                 [--upsample ITER:RES ...] [--batch K] [--seed S] [--loss l2|l1|rel_l2]
 *                 [--param-map linear|log|softplus] [--tv W] [--laplacian W] [--sparsity W] [--independent]
 *                 [--checkpoint-every K] [--resume] [--truth NAME=FILE.vol|.vdb|.exr]...
 *                 [-D name=value]... [--threads T] [--quiet] -o OUTDIR
 *
 * OUTDIR receives target_<i>.exr (the targets, rendered once or read from
 * DIR/target_<i>.exr), progress.csv (iteration, loss, seconds, and rmse_<NAME>
 * for every --truth), checkpoint.bin (every K iterations and at the end; what
 * --resume continues from, after checking its checksums) and checkpoint.prev.bin
 * (the one before, which --resume falls back on), the final parameters (<NAME>.vdb for grids, .exr
 * for textures, .ply for a mesh's vertex_positions, .npy otherwise), loss.png (through gnuplot, when installed)
 * and contact.png (per view: target left, current right). Every file is
 * written under a temporary name and renamed.
 *
 * Distributed (an MPI build started by mpirun; adjoint/distributed.h): every
 * process loads the scenes and holds the parameters, the iterations' work is
 * shared (adjoint/optimize.h), and so are the target and contact-sheet
 * renders (view v on rank v mod P); rank 0 alone writes OUTDIR and prints.
 * Every step that can fail is followed by an agreement on its status, so a
 * failure on any process ends the run on all of them with its message. */
#include <dirent.h>
#include <errno.h>
#include <limits.h>
#include <math.h>
#include <signal.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <time.h>
#include <unistd.h>

#include "adjoint/distributed.h"
#include "adjoint/fd.h"
#include "adjoint/grad_io.h"
#include "adjoint/optimize.h"
#include "core/fileio.h"
#include "core/mesh_io.h"
#include "media/grid_io.h"
#include "pbdr.h"
#include "transport/scene.h"

#define OPT_MAX_PARAMS 64
#define OPT_MAX_DEFINES 256
#define OPT_MAX_UPSAMPLE 64
/* Measured: log alone (no prior) ended at density RMSE 3.45 against linear's
 * 2.02 on the small cloud demo (its multiplicative random walk grows some
 * voxels to 244, 24x the truth's peak); see adjoint/adam.h. */
#define OPT_DEFAULT_MAP ADAM_MAP_LINEAR
/* The optimiser's density-gradient estimator: differential ratio tracking,
 * as pbdr grad's (its demo measurement is in bench/README.md). */
#define OPT_DEFAULT_DENSITY PBDR_DENSITY_DIFF_RATIO
#define OPT_DEFAULT_DENSITY_NAME "drt"
/* Grids' default step: 0.02 of the range reached a density RMSE of 6.57
 * from 8.80 in 60 iterations on a held-out problem (4 views, a 32^3 grid
 * from a constant start, 8 spp), 0.1 reached 5.13 (issue 17); the cloud
 * demo runs at 0.15. Other parameters keep adam.h's 0.02. */
#define OPT_DEFAULT_GRID_LR 0.1f
/* The learning rate's decay after the last upsampling (--lr-decay): on the
 * cloud demo 0.1 took the density RMSE from 0.728 to 0.673 and the haze from
 * 9.0 % to 4.9 % at 8 spp (bench/README.md); a constant rate leaves the
 * fit a random walk of the gradient's noise. */
#define OPT_DEFAULT_LR_DECAY 0.1f

typedef struct truth_spec {
    const char *name;        /* a --param name */
    const char *file;
    grid g;                  /* the truth of a grid parameter */
    image img;               /* the truth of a texture parameter */
    int loaded;              /* g or img holds the file (rank 0 only) */
    const param *p;
} truth_spec;

typedef struct optimize_cli {
    const char *scene, *target_scene, *targets_dir, *output;
    int target_spp, spp, batch, threads, quiet, resume;
    long long max_grid_mb; /* 0: the library's default */
    long iters, checkpoint_every;
    float lr;
    unsigned long long seed;
    pbdr_loss_type loss;
    const char *param_names[OPT_MAX_PARAMS];
    size_t param_count;
    optimize_upsample upsample[OPT_MAX_UPSAMPLE];
    size_t upsample_count;
    float upsample_lr;
    adam_map map;
    pbdr_density_estimator density;
    int resample_theta;
    float tv, laplacian, sparsity;
    float refine, carve;
    int independent;         /* --independent: the adjoint walks paths of its own seed */
    float lr_decay;          /* --lr-decay F (1: constant) */
    truth_spec truth[OPT_MAX_PARAMS];
    size_t truth_count;
    pbdr_define defines[OPT_MAX_DEFINES];
    size_t define_count;
} optimize_cli;

/* One progress.csv row. */
typedef struct history_row {
    double loss, seconds;
    double rmse[OPT_MAX_PARAMS];
} history_row;

typedef struct history {
    history_row *rows;
    size_t count, capacity;
    double initial_rmse[OPT_MAX_PARAMS];
    size_t truth_count;
} history;

static const char *const map_names[] = {"linear", "log", "softplus", NULL};

static void optimize_usage(FILE *f)
{
    fprintf(f,
            "usage: pbdr optimize SCENE.xml (--target-scene REF.xml [--target-spp N] | --targets DIR)\n"
            "                     --param NAME [--param NAME]... [--iters N] [--spp N] [--lr X]\n"
            "                     [--upsample ITER:RES ...] [--upsample-lr F] [--batch K] [--seed S] [--loss l2|l1|rel_l2]\n"
            "                     [--param-map linear|log|softplus] [--upsample-space sigma|theta]\n"
            "                     [--tv W] [--laplacian W] [--sparsity W] [--density poisson|null|drt] [--refine F]\n"
            "                     [--carve T] [--independent] [--lr-decay F]\n"
            "                     [--checkpoint-every K] [--resume] [--truth NAME=FILE.vol|.vdb|.exr]...\n"
            "                     [-D name=value]... [--threads T] [--max-grid-mb N] [--quiet] -o OUTDIR\n"
            "  --iters N             iterations (default 100)\n"
            "  --spp N               samples per pixel of each view's primal and adjoint pass (default 4)\n"
            "  --lr X                Adam's learning rate relative to each parameter's range (default %g for\n"
            "                        grids, %g otherwise; with --param-map log a grid's is in nats)\n"
            "  --upsample ITER:RES   before iteration ITER, resample every grid parameter to RES^3 (trilinear)\n"
            "  --lr-decay F          over the last quarter of the iterations (from the last --upsample if later)\n"
            "                        the learning rate falls along a half cosine to F times its value at the\n"
            "                        last iteration (0 < F <= 1, 1: constant; default %g)\n"
            "  --batch K             views per iteration, drawn at random (default: all sensors)\n"
            "  --param-map M         how Adam steps density grids: linear (sigma itself), log (sigma = exp(theta))\n"
            "                        or softplus (sigma = log(1 + e^theta)); the maps bound the variance of the\n"
            "                        gradient of nearly empty voxels and keep sigma >= 1e-4 of the grid's range\n"
            "                        (default %s)\n"
            "  --upsample-space S    mapped grids: --upsample resamples sigma (default) or theta\n"
            "  --density E           the density-gradient estimator (pbdr grad's --density; default %s)\n"
            "  --tv W, --laplacian W, --sparsity W\n"
            "                        weights of regularisers on grid parameters (default 0, off): total\n"
            "                        variation, the smoothness energy int |grad sigma|^2 and the L1 norm int |sigma|\n"
            "                        (the mass: keeps empty space empty), over the grid as the unit cube\n"
            "  --refine F            at each --upsample keep only the grid bricks (8^3 voxels) the scene needs:\n"
            "                        where a voxel's density exceeds F times the grid's largest or the mean\n"
            "                        gradient asks for density, and their neighbours; the rest stays empty\n"
            "                        (0 <= F < 1; default 0: every brick; not with --resume)\n"
            "  --carve T             silhouette carving: voxels that the rays of a target pixel showing only\n"
            "                        the background cross (the view rendered with the grids empty, within a\n"
            "                        relative tolerance T, e.g. 0.02) are held at 0 (default 0: off; linear map)\n"
            "  --independent         the adjoint walks paths of its own seed (three walks per sample) instead of\n"
            "                        replaying the render's paths, each sample with the loss's gradient at the\n"
            "                        image without it (two walks; both unbiased)\n"
            "  --target-spp N        samples per pixel of the target renders and the contact sheet (default 64)\n"
            "  --checkpoint-every K  write OUTDIR/checkpoint.bin every K iterations (default 10; 0: at the end only)\n"
            "  --resume              continue from OUTDIR/checkpoint.bin (same scene, --param and --upsample);\n"
            "                        if its checksums fail, from the previous one, OUTDIR/checkpoint.prev.bin\n"
            "  --truth NAME=FILE     the ground truth of parameter NAME (a grid: .vol/.vdb; a texture: an image\n"
            "                        of its size): progress.csv reports the parameter's RMSE against it\n"
            "Resumed runs are bitwise identical to uninterrupted ones with --threads 1.\n"
            "\n"
            "Distributed: mpirun -n P [--bind-to none] pbdr optimize ... shares every iteration's views (or a\n"
            "view's samples) among P processes, on one machine or several, with the same result as one process\n"
            "up to float rounding; rank 0 writes OUTDIR (which --resume needs on a filesystem every process\n"
            "sees). Without --threads each process takes its share of the machine's cores. Without mpirun this\n"
            "is one process. This build: %s.\n",
            (double)OPT_DEFAULT_GRID_LR, (double)ADAM_DEFAULT_LR_REL, (double)OPT_DEFAULT_LR_DECAY,
            map_names[OPT_DEFAULT_MAP], OPT_DEFAULT_DENSITY_NAME,
            distributed_available() ? "with MPI" : "without MPI (configure with -Dmpi=enabled for it)");
}

static int opt_error(const char *fmt, const char *arg)
{
    fprintf(stderr, "pbdr: error: ");
    fprintf(stderr, fmt, arg);
    fputc('\n', stderr);
    return 2;
}

static int parse_long(const char *s, long long lo, long long hi, long long *out)
{
    char *end;
    errno = 0;
    long long v = s ? strtoll(s, &end, 10) : 0;
    if (!s || errno || end == s || *end || v < lo || v > hi)
        return 0;
    *out = v;
    return 1;
}

/* The index of val in a NULL-terminated list of names, or -1 (also for val NULL). */
static int name_index(const char *const *names, const char *val)
{
    for (int c = 0; val && names[c]; c++)
        if (strcmp(val, names[c]) == 0)
            return c;
    return -1;
}

/* "ITER:RES" with whole numbers. */
static int parse_upsample(const char *s, optimize_upsample *out)
{
    const char *colon = s ? strchr(s, ':') : NULL;
    if (!colon || colon == s)
        return 0;
    char head[32];
    size_t n = (size_t)(colon - s);
    if (n >= sizeof head)
        return 0;
    memcpy(head, s, n);
    head[n] = '\0';
    long long it, res;
    if (!parse_long(head, 0, LONG_MAX, &it) || !parse_long(colon + 1, 1, GRID_MAX_SIDE, &res))
        return 0;
    out->iteration = (long)it;
    out->res = (int)res;
    return 1;
}

static int parse_cli(int argc, char **argv, optimize_cli *o)
{
    memset(o, 0, sizeof *o);
    o->target_spp = 64;
    o->spp = 4;
    o->iters = 100;
    o->checkpoint_every = 10;
    o->loss = PBDR_LOSS_L2;
    o->map = OPT_DEFAULT_MAP;
    o->density = OPT_DEFAULT_DENSITY;
    static const char *const losses[] = {"l2", "l1", "rel_l2", NULL};
    /* argv is main's: argv[1] is "optimize" (also accepted without it). */
    int first = argc > 1 && strcmp(argv[1], "optimize") == 0 ? 2 : 1;
    for (int i = first; i < argc; i++) {
        const char *a = argv[i], *val = i + 1 < argc ? argv[i + 1] : NULL;
        long long v;
        if (strcmp(a, "-h") == 0 || strcmp(a, "--help") == 0) {
            optimize_usage(stdout);
            exit(0);
        } else if (strcmp(a, "--target-scene") == 0 || strcmp(a, "--targets") == 0 || strcmp(a, "-o") == 0 ||
                   strcmp(a, "--output") == 0) {
            if (!val)
                return opt_error("%s needs a file or folder name", a);
            if (strcmp(a, "--target-scene") == 0)
                o->target_scene = val;
            else if (strcmp(a, "--targets") == 0)
                o->targets_dir = val;
            else
                o->output = val;
            i++;
        } else if (strcmp(a, "--param") == 0) {
            if (!val)
                return opt_error("%s", "--param needs a parameter name (see pbdr info --params)");
            if (o->param_count == OPT_MAX_PARAMS)
                return opt_error("%s", "too many --param options");
            o->param_names[o->param_count++] = val;
            i++;
        } else if (strcmp(a, "--iters") == 0 || strcmp(a, "--checkpoint-every") == 0) {
            if (!parse_long(val, 0, 1L << 40, &v))
                return opt_error("%s needs a non-negative whole number", a);
            if (a[2] == 'i')
                o->iters = (long)v;
            else
                o->checkpoint_every = (long)v;
            i++;
        } else if (strcmp(a, "--spp") == 0 || strcmp(a, "--target-spp") == 0) {
            if (!parse_long(val, 1, 1 << 24, &v))
                return opt_error("%s needs a whole number from 1 to 16777216", a);
            *(a[2] == 's' ? &o->spp : &o->target_spp) = (int)v;
            i++;
        } else if (strcmp(a, "--batch") == 0) {
            if (!parse_long(val, 1, 1 << 20, &v))
                return opt_error("%s", "--batch needs a positive whole number");
            o->batch = (int)v;
            i++;
        } else if (strcmp(a, "--threads") == 0) {
            if (!parse_long(val, 1, 4096, &v))
                return opt_error("%s", "--threads needs a whole number from 1 to 4096");
            o->threads = (int)v;
            i++;
        } else if (strcmp(a, "--max-grid-mb") == 0) {
            if (!parse_long(val, 1, (long)1 << 40, &v))
                return opt_error("%s", "--max-grid-mb needs a positive whole number of megabytes");
            o->max_grid_mb = v;
            i++;
        } else if (strcmp(a, "--seed") == 0) {
            if (!parse_long(val, 0, LLONG_MAX, &v))
                return opt_error("--seed needs a non-negative whole number, not '%s'", val ? val : "");
            o->seed = (unsigned long long)v;
            i++;
        } else if (strcmp(a, "--lr") == 0) {
            char *end;
            double x = val ? strtod(val, &end) : 0;
            if (!val || end == val || *end || !(x > 0) || !(x < 1e6))
                return opt_error("--lr needs a positive number, not '%s'", val ? val : "");
            o->lr = (float)x;
            i++;
        } else if (strcmp(a, "--loss") == 0) {
            int k = name_index(losses, val);
            if (k < 0)
                return opt_error("--loss needs l2, l1 or rel_l2, not '%s'", val ? val : "");
            o->loss = (pbdr_loss_type)k;
            i++;
        } else if (strcmp(a, "--density") == 0) {
            static const char *const names[] = {"poisson", "null", "drt", NULL};
            static const pbdr_density_estimator kinds[] = {PBDR_DENSITY_POISSON, PBDR_DENSITY_NULL_COLLISION,
                                                           PBDR_DENSITY_DIFF_RATIO};
            int k = name_index(names, val);
            if (k < 0)
                return opt_error("--density needs poisson, null or drt, not '%s'", val ? val : "");
            o->density = kinds[k];
            i++;
        } else if (strcmp(a, "--param-map") == 0 || strcmp(a, "--upsample-space") == 0) {
            static const char *const spaces[] = {"sigma", "theta", NULL};
            const char *const *names = a[2] == 'p' ? map_names : spaces;
            int k = name_index(names, val);
            if (k < 0)
                return opt_error(a[2] == 'p' ? "--param-map needs linear, log or softplus, not '%s'"
                                             : "--upsample-space needs sigma or theta, not '%s'",
                                 val ? val : "");
            if (a[2] == 'p')
                o->map = (adam_map)k;
            else
                o->resample_theta = k;
            i++;
        } else if (strcmp(a, "--tv") == 0 || strcmp(a, "--laplacian") == 0 || strcmp(a, "--sparsity") == 0) {
            char *end;
            double x = val ? strtod(val, &end) : -1;
            if (!val || end == val || *end || !(x >= 0) || !(x < 1e12)) {
                fprintf(stderr, "pbdr: error: %s needs a weight >= 0, not '%s'\n", a, val ? val : "");
                return 2;
            }
            *(a[2] == 't' ? &o->tv : a[2] == 'l' ? &o->laplacian : &o->sparsity) = (float)x;
            i++;
        } else if (strcmp(a, "--independent") == 0) {
            o->independent = 1;
        } else if (strcmp(a, "--refine") == 0 || strcmp(a, "--carve") == 0) {
            char *end;
            double x = val ? strtod(val, &end) : -1;
            if (!val || end == val || *end || !(x >= 0) || !(x < 1)) {
                fprintf(stderr, "pbdr: error: %s needs a fraction in [0, 1), not '%s'\n", a, val ? val : "");
                return 2;
            }
            *(a[2] == 'r' ? &o->refine : &o->carve) = (float)x;
            i++;
        } else if (strcmp(a, "--upsample-lr") == 0 || strcmp(a, "--lr-decay") == 0) {
            char *end;
            double x = val ? strtod(val, &end) : 0;
            if (!val || end == val || *end || !(x > 0) || !(x <= 1)) {
                fprintf(stderr, "pbdr: error: %s needs a number in (0, 1], not '%s'\n", a, val ? val : "");
                return 2;
            }
            *(a[2] == 'u' ? &o->upsample_lr : &o->lr_decay) = (float)x;
            i++;
        } else if (strcmp(a, "--upsample") == 0) {
            int n = 0;
            while (i + 1 < argc && argv[i + 1][0] != '-' && strchr(argv[i + 1], ':')) {
                if (o->upsample_count == OPT_MAX_UPSAMPLE)
                    return opt_error("%s", "too many --upsample steps");
                if (!parse_upsample(argv[i + 1], &o->upsample[o->upsample_count]))
                    return opt_error("--upsample needs ITER:RES (whole numbers), not '%s'", argv[i + 1]);
                o->upsample_count++;
                i++;
                n++;
            }
            if (n == 0)
                return opt_error("%s", "--upsample needs one or more ITER:RES");
        } else if (strcmp(a, "--truth") == 0) {
            const char *eq = val ? strchr(val, '=') : NULL;
            if (!eq || eq == val || !eq[1])
                return opt_error("--truth needs NAME=FILE.vol|.vdb|.exr, not '%s'", val ? val : "");
            if (o->truth_count == OPT_MAX_PARAMS)
                return opt_error("%s", "too many --truth options");
            truth_spec *t = &o->truth[o->truth_count++];
            t->name = strndup(val, (size_t)(eq - val));
            t->file = eq + 1;
            if (!t->name)
                return opt_error("%s", "out of memory");
            i++;
        } else if (strcmp(a, "--resume") == 0) {
            o->resume = 1;
        } else if (strcmp(a, "--quiet") == 0 || strcmp(a, "-q") == 0) {
            o->quiet = 1;
        } else if (strncmp(a, "-D", 2) == 0) {
            const char *def = a[2] ? a + 2 : val;
            if (!a[2])
                i++;
            const char *eq = def ? strchr(def, '=') : NULL;
            if (!eq || eq == def)
                return opt_error("-D needs name=value, not '%s'", def ? def : "");
            if (o->define_count == OPT_MAX_DEFINES)
                return opt_error("%s", "too many -D definitions");
            char *name = strndup(def, (size_t)(eq - def));
            if (!name)
                return opt_error("%s", "out of memory");
            o->defines[o->define_count].name = name;
            o->defines[o->define_count++].value = eq + 1;
        } else if (a[0] == '-' && a[1]) {
            return opt_error("unknown option '%s' (see pbdr optimize --help)", a);
        } else if (!o->scene) {
            o->scene = a;
        } else {
            return opt_error("unexpected argument '%s'", a);
        }
    }
    if (o->resume && o->refine > 0.f)
        return opt_error("%s", "--resume with --refine: a checkpoint does not keep which bricks were refined, so "
                               "the run cannot be continued (run it whole, or without --refine)");
    if (!o->scene)
        return opt_error("%s", "optimize needs a scene file (see pbdr optimize --help)");
    if (!o->target_scene == !o->targets_dir)
        return opt_error("%s", o->target_scene ? "give --target-scene or --targets, not both"
                                               : "optimize needs --target-scene REF.xml or --targets DIR");
    if (o->param_count == 0)
        return opt_error("%s", "optimize needs at least one --param NAME (see pbdr info --params)");
    if (!o->output)
        return opt_error("%s", "optimize needs -o OUTDIR");
    return 0;
}

/* Prints the error (on rank 0 only: the processes agreed on it, see
 * distributed_agree) and returns the exit status. */
static int report_failure(pbdr_context *ctx, pbdr_status st)
{
    const char *msg = pbdr_last_error(ctx);
    if (distributed_rank() == 0)
        fprintf(stderr, "pbdr: error: %s\n", msg && *msg ? msg : pbdr_status_string(st));
    return 1;
}

/* Rank 0's values on every process (the others pass zeros). */
static pbdr_status from_rank0(pbdr_context *ctx, double *values, size_t n)
{
    if (distributed_rank() != 0)
        for (size_t i = 0; i < n; i++)
            values[i] = 0;
    return distributed_sum_doubles(ctx, values, n);
}

/* Renders every sensor of sc at spp samples with the seeds of iteration
 * `it` (optimize_seed), view v on rank v mod P, into out[v] (3 channels) on
 * every process: the others contribute zeros to the sum, so each image is
 * bitwise the one its process rendered. Collective. */
static pbdr_status render_views(pbdr_context *ctx, pbdr_scene *sc, int spp, uint64_t seed, long it, image *out)
{
    int rank = distributed_rank(), size = distributed_size();
    pbdr_status st = PBDR_OK;
    for (size_t v = 0; v < sc->sensor_count && st == PBDR_OK; v++) {
        if ((int)(v % (size_t)size) == rank) {
            pbdr_render_options ropt;
            pbdr_render_options_init(&ropt);
            ropt.sensor = (int)v;
            ropt.spp = spp;
            ropt.seed = optimize_seed(seed, it, (int)v, 2);
            ropt.seed_set = 1;
            st = render_rgb(ctx, sc, &ropt, &out[v], NULL);
        } else {
            st = image_alloc(ctx, &out[v], sc->sensors[v].crop_w, sc->sensors[v].crop_h, 3);
        }
    }
    st = distributed_agree(ctx, st);
    for (size_t v = 0; v < sc->sensor_count && st == PBDR_OK; v++)
        st = distributed_sum_floats(ctx, out[v].data, (size_t)out[v].width * out[v].height * 3);
    return st;
}

static double now_seconds(void)
{
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return (double)t.tv_sec + 1e-9 * (double)t.tv_nsec;
}

static char *outdir_path(const char *outdir, const char *fmt, ...) __attribute__((format(printf, 2, 3)));
static char *outdir_path(const char *outdir, const char *fmt, ...)
{
    char name[1024];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(name, sizeof name, fmt, ap);
    va_end(ap);
    return path_join(outdir, name);
}

/* Removes temporary files ("<name>.tmp.<pid>.<n>", see core/fileio.h) that a
 * killed run left in OUTDIR: their writer is gone, so they can never be
 * completed. Files of live processes are left alone. */
static void remove_stale_temporaries(const char *outdir)
{
    DIR *d = opendir(outdir);
    if (!d)
        return;
    struct dirent *e;
    while ((e = readdir(d))) {
        const char *tmp = strstr(e->d_name, ".tmp.");
        if (!tmp)
            continue;
        char *end;
        long pid = strtol(tmp + 5, &end, 10);
        if (end == tmp + 5 || *end != '.' || pid <= 0)
            continue;
        if (kill((pid_t)pid, 0) == 0 || errno != ESRCH)
            continue;
        char *path = path_join(outdir, e->d_name);
        if (path)
            remove(path);
        free(path);
    }
    closedir(d);
}

/* ------------------------------------------------------------ targets */

static pbdr_status load_targets(pbdr_context *ctx, const optimize_cli *o, const pbdr_scene *sc, uint64_t seed,
                                image *targets)
{
    size_t n = sc->sensor_count;
    pbdr_status st = PBDR_OK;
    if (o->targets_dir) {
        for (size_t i = 0; i < n && st == PBDR_OK; i++) {
            char *path = outdir_path(o->targets_dir, "target_%zu.exr", i);
            st = path ? grad_read_target(ctx, path, sc->sensors[i].crop_w, sc->sensors[i].crop_h, &targets[i])
                      : pbdr_fail(ctx, PBDR_ERROR_OUT_OF_MEMORY, "out of memory");
            free(path);
        }
        return st;
    }
    /* Resumed runs reuse the cached renders (they are pure functions of the
     * reference scene and the seed), when every process can read them. */
    int cached = o->resume;
    for (size_t i = 0; i < n && cached; i++) {
        char *path = outdir_path(o->output, "target_%zu.exr", i);
        struct stat sb;
        cached = path && stat(path, &sb) == 0;
        if (cached && grad_read_target(ctx, path, sc->sensors[i].crop_w, sc->sensors[i].crop_h, &targets[i]) != PBDR_OK)
            cached = 0;
        free(path);
    }
    double all_cached = cached;
    if ((st = distributed_sum_doubles(ctx, &all_cached, 1)) != PBDR_OK)
        return st;
    if (all_cached == distributed_size())
        return PBDR_OK;
    for (size_t i = 0; i < n; i++)
        image_free(&targets[i]);
    pbdr_scene_options sopt;
    pbdr_scene_options_init(&sopt);
    sopt.defines = o->defines;
    sopt.define_count = o->define_count;
    pbdr_scene *ref = NULL;
    st = pbdr_scene_load_file(ctx, o->target_scene, &sopt, &ref);
    if (st == PBDR_OK && ref->sensor_count != n)
        st = pbdr_fail(ctx, PBDR_ERROR_INVALID_ARGUMENT, "%s has %zu sensors but %s has %zu", o->target_scene,
                       ref->sensor_count, o->scene, n);
    for (size_t i = 0; i < n && st == PBDR_OK; i++) {
        const sensor *a = &ref->sensors[i], *b = &sc->sensors[i];
        if (a->crop_w != b->crop_w || a->crop_h != b->crop_h)
            st = pbdr_fail(ctx, PBDR_ERROR_INVALID_ARGUMENT, "%s: sensor %zu renders %dx%d, not %dx%d",
                           o->target_scene, i, a->crop_w, a->crop_h, b->crop_w, b->crop_h);
    }
    if ((st = distributed_agree(ctx, st)) == PBDR_OK)
        st = render_views(ctx, ref, o->target_spp, seed, -1, targets);
    for (size_t i = 0; i < n && st == PBDR_OK && distributed_rank() == 0; i++) {
        char *path = outdir_path(o->output, "target_%zu.exr", i);
        st = path ? image_write(ctx, path, &targets[i]) : pbdr_fail(ctx, PBDR_ERROR_OUT_OF_MEMORY, "out of memory");
        free(path);
    }
    pbdr_scene_release(ref);
    return distributed_agree(ctx, st);
}

/* ------------------------------------------------------------ history */

static pbdr_status history_push(pbdr_context *ctx, history *h, const history_row *row)
{
    if (h->count == h->capacity) {
        size_t cap = h->capacity ? 2 * h->capacity : 64;
        history_row *r = realloc(h->rows, cap * sizeof *r);
        if (!r)
            return pbdr_fail(ctx, PBDR_ERROR_OUT_OF_MEMORY, "out of memory");
        h->rows = r;
        h->capacity = cap;
    }
    h->rows[h->count++] = *row;
    return PBDR_OK;
}

/* The history as the checkpoint's extra bytes: truth count, initial RMSEs,
 * row count, then per row loss, seconds and the RMSEs (doubles). */
static void *history_pack(const history *h, size_t *size)
{
    size_t per = 2 + h->truth_count;
    *size = sizeof(uint64_t) * 2 + sizeof(double) * (h->truth_count + per * h->count);
    unsigned char *buf = malloc(*size), *c = buf;
    if (!buf)
        return NULL;
    uint64_t head[2] = {h->truth_count, h->count};
    memcpy(c, head, sizeof head);
    c += sizeof head;
    memcpy(c, h->initial_rmse, h->truth_count * sizeof(double));
    c += h->truth_count * sizeof(double);
    for (size_t i = 0; i < h->count; i++) {
        double row[2 + OPT_MAX_PARAMS] = {h->rows[i].loss, h->rows[i].seconds};
        memcpy(row + 2, h->rows[i].rmse, h->truth_count * sizeof(double));
        memcpy(c, row, per * sizeof(double));
        c += per * sizeof(double);
    }
    return buf;
}

static pbdr_status history_unpack(pbdr_context *ctx, history *h, const unsigned char *buf, size_t size,
                                  long iterations, const char *path)
{
    uint64_t head[2];
    if (size < sizeof head)
        return pbdr_fail(ctx, PBDR_ERROR_PARSE, "%s: no loss history in the checkpoint", path);
    memcpy(head, buf, sizeof head);
    size_t per = 2 + h->truth_count;
    if (head[0] != h->truth_count || head[1] != (uint64_t)iterations ||
        size != sizeof head + sizeof(double) * (h->truth_count + per * head[1]))
        return pbdr_fail(ctx, PBDR_ERROR_PARSE, "%s: the checkpoint's history does not match (same --truth needed)",
                         path);
    const unsigned char *c = buf + sizeof head;
    memcpy(h->initial_rmse, c, h->truth_count * sizeof(double));
    c += h->truth_count * sizeof(double);
    h->count = 0;
    for (uint64_t i = 0; i < head[1]; i++) {
        double row[2 + OPT_MAX_PARAMS];
        memcpy(row, c, per * sizeof(double));
        c += per * sizeof(double);
        history_row r = {row[0], row[1], {0}};
        memcpy(r.rmse, row + 2, h->truth_count * sizeof(double));
        pbdr_status st = history_push(ctx, h, &r);
        if (st != PBDR_OK)
            return st;
    }
    return PBDR_OK;
}

/* progress.csv, rewritten whole (atomically) after every iteration. */
static pbdr_status write_progress(pbdr_context *ctx, const optimize_cli *o, const history *h)
{
    char *path = outdir_path(o->output, "progress.csv");
    atomic_file af;
    pbdr_status st = path ? atomic_file_open(ctx, path, &af) : pbdr_fail(ctx, PBDR_ERROR_OUT_OF_MEMORY, "out of memory");
    free(path);
    if (st != PBDR_OK)
        return st;
    fprintf(af.fp, "iteration,loss,seconds");
    for (size_t t = 0; t < o->truth_count; t++)
        fprintf(af.fp, ",rmse_%s", o->truth[t].name);
    fputc('\n', af.fp);
    for (size_t i = 0; i < h->count; i++) {
        fprintf(af.fp, "%zu,%.9g,%.4f", i, h->rows[i].loss, h->rows[i].seconds);
        for (size_t t = 0; t < o->truth_count; t++)
            fprintf(af.fp, ",%.9g", h->rows[i].rmse[t]);
        fputc('\n', af.fp);
    }
    if (ferror(af.fp)) {
        atomic_file_abort(&af);
        return pbdr_fail(ctx, PBDR_ERROR_IO, "%s/progress.csv: write error", o->output);
    }
    return atomic_file_commit(ctx, &af);
}

/* OUTDIR/checkpoint.bin, and the one it replaced, kept as
 * OUTDIR/checkpoint.prev.bin for --resume to fall back on. */
#define CHECKPOINT_NAME "checkpoint.bin"
#define CHECKPOINT_PREVIOUS_NAME "checkpoint.prev.bin"

static pbdr_status save_checkpoint(pbdr_context *ctx, const optimize_cli *o, const optimizer *opt, const history *h)
{
    size_t size;
    void *extra = history_pack(h, &size);
    char *path = outdir_path(o->output, CHECKPOINT_NAME), *previous = outdir_path(o->output, CHECKPOINT_PREVIOUS_NAME);
    pbdr_status st = extra && path && previous ? optimizer_checkpoint_save(ctx, opt, path, previous, extra, size)
                                               : pbdr_fail(ctx, PBDR_ERROR_OUT_OF_MEMORY, "out of memory");
    free(extra);
    free(path);
    free(previous);
    return st;
}

/* Which checkpoint --resume continues from (rank 0 alone calls this):
 * paths[0] (checkpoint.bin) when it verifies, else paths[1] (the previous
 * one), with a warning saying why (the failed one is renamed
 * <paths[0]>.corrupt); *which is 0 for paths[0], 1 for paths[1], -1 when
 * neither exists (the run starts from the beginning). Fails, naming the
 * files, when checkpoints exist but none verifies. */
static pbdr_status choose_checkpoint(pbdr_context *ctx, char *const paths[2], int *which)
{
    struct stat sb;
    int exists[2] = {stat(paths[0], &sb) == 0, stat(paths[1], &sb) == 0};
    char why[2][PBDR_ERROR_SIZE] = {"", ""};
    *which = -1;
    for (int k = 0; k < 2; k++) {
        if (!exists[k])
            continue;
        if (optimizer_checkpoint_verify(ctx, paths[k], NULL, NULL) == PBDR_OK) {
            *which = k;
            break;
        }
        snprintf(why[k], sizeof why[k], "%s", pbdr_last_error(ctx));
    }
    if (*which == 1 && exists[0]) {
        /* Moved aside, so that the next checkpoint does not keep it as the
         * previous one in place of the good one. */
        char aside[4096];
        snprintf(aside, sizeof aside, "%s.corrupt", paths[0]);
        int moved = rename(paths[0], aside) == 0;
        fprintf(stderr, "pbdr: warning: %s; resuming from the previous checkpoint, %s%s%s%s\n", why[0], paths[1],
                moved ? " (the corrupt one is now " : "", moved ? aside : "", moved ? ")" : "");
    }
    if (*which >= 0 || (!exists[0] && !exists[1]))
        return PBDR_OK;
    if (exists[0] && exists[1])
        return pbdr_fail(ctx, PBDR_ERROR_PARSE, "%s; and the previous checkpoint: %s", why[0], why[1]);
    return pbdr_fail(ctx, PBDR_ERROR_PARSE, "%s (no previous checkpoint to fall back on)", exists[0] ? why[0] : why[1]);
}

/* ------------------------------------------------------------ outputs */

/* A file stem from a parameter name: letters, digits, '.', '-', '_' only. */
static void file_stem(const char *name, char *out, size_t size)
{
    size_t n = 0;
    for (const char *c = name; *c && n + 1 < size; c++, n++) {
        int keep = (*c >= 'a' && *c <= 'z') || (*c >= 'A' && *c <= 'Z') || (*c >= '0' && *c <= '9') || *c == '-' ||
                   *c == '_' || (*c == '.' && n > 0);
        out[n] = keep ? *c : '_';
    }
    out[n] = '\0';
}

/* A mesh's vertex_positions (its owner is the shape, see scene_load.c). */
static const shape *vertex_positions_owner(const param *p)
{
    const char *suffix = ".vertex_positions";
    size_t n = strlen(p->name), k = strlen(suffix);
    return p->kind == PBDR_PARAM_ARRAY && n > k && strcmp(p->name + n - k, suffix) == 0 ? p->owner : NULL;
}

static pbdr_status write_parameters(pbdr_context *ctx, const optimize_cli *o, param **params)
{
    pbdr_status st = PBDR_OK;
    for (size_t i = 0; i < o->param_count && st == PBDR_OK; i++) {
        const param *p = params[i];
        char stem[512];
        file_stem(o->param_names[i], stem, sizeof stem);
        const shape *mesh = vertex_positions_owner(p);
        const char *ext = p->kind == PBDR_PARAM_GRID      ? "vdb"
                          : p->kind == PBDR_PARAM_TEXTURE ? "exr"
                          : mesh                          ? "ply"
                                                          : "npy";
        char *path = outdir_path(o->output, "%s.%s", stem, ext);
        if (!path)
            return pbdr_fail(ctx, PBDR_ERROR_OUT_OF_MEMORY, "out of memory");
        if (p->kind == PBDR_PARAM_GRID) {
            st = grid_save_vdb(ctx, path, "density", p->owner);
        } else if (p->kind == PBDR_PARAM_TEXTURE) {
            image img = {.width = p->shape[1], .height = p->shape[0], .channels = 3, .data = p->data};
            st = image_write(ctx, path, &img);
        } else if (mesh) {
            mesh_data md = {.vertex_count = mesh->vertex_count, .face_count = mesh->face_count,
                            .positions = p->data, .indices = mesh->indices};
            st = mesh_write_ply(ctx, path, &md);
        } else {
            size_t shape[1] = {p->size};
            st = write_npy(ctx, path, p->data, p->size, shape, 1);
        }
        free(path);
    }
    return st;
}

/* contact.png: one row per view, the target on the left, the current render
 * (at --target-spp) on the right. Collective: the renders are shared, rank 0
 * writes the sheet. */
static pbdr_status write_contact_sheet(pbdr_context *ctx, const optimize_cli *o, pbdr_scene *sc,
                                       const image *targets, uint64_t seed)
{
    int w = 0, h = 0;
    for (size_t v = 0; v < sc->sensor_count; v++) {
        w = targets[v].width > w ? targets[v].width : w;
        h += targets[v].height;
    }
    image *cur = calloc(sc->sensor_count, sizeof *cur);
    pbdr_status st = distributed_agree(ctx, cur ? PBDR_OK : pbdr_fail(ctx, PBDR_ERROR_OUT_OF_MEMORY, "out of memory"));
    if (st == PBDR_OK)
        st = render_views(ctx, sc, o->target_spp, seed, -2, cur);
    image sheet = {0};
    if (st == PBDR_OK && distributed_rank() == 0)
        st = image_alloc(ctx, &sheet, 2 * w, h, 3);
    int y0 = 0;
    for (size_t v = 0; v < sc->sensor_count && st == PBDR_OK && sheet.data; v++) {
        const image *t = &targets[v];
        for (int y = 0; y < t->height; y++)
            for (int x = 0; x < t->width; x++)
                for (int c = 0; c < 3; c++) {
                    size_t row = (size_t)(y0 + y) * sheet.width;
                    sheet.data[3 * (row + x) + c] = t->data[((size_t)y * t->width + x) * t->channels + c];
                    sheet.data[3 * (row + w + x) + c] = cur[v].data[3 * ((size_t)y * cur[v].width + x) + c];
                }
        y0 += t->height;
    }
    char *path = st == PBDR_OK && sheet.data ? outdir_path(o->output, "contact.png") : NULL;
    if (st == PBDR_OK && sheet.data)
        st = path ? image_write(ctx, path, &sheet) : pbdr_fail(ctx, PBDR_ERROR_OUT_OF_MEMORY, "out of memory");
    free(path);
    image_free(&sheet);
    for (size_t v = 0; cur && v < sc->sensor_count; v++)
        image_free(&cur[v]);
    free(cur);
    return distributed_agree(ctx, st);
}

/* Writes s between single quotes, each quote inside replaced by `quote`
 * ("'\\''" for a shell, "''" for gnuplot). */
static void put_single_quoted(FILE *f, const char *s, const char *quote)
{
    fputc('\'', f);
    for (; *s; s++) {
        if (*s == '\'')
            fputs(quote, f);
        else
            fputc(*s, f);
    }
    fputc('\'', f);
}

/* loss.png through gnuplot (skipped with a note when it is not installed). */
static void write_loss_curve(const optimize_cli *o)
{
    if (system("command -v gnuplot >/dev/null 2>&1") != 0) {
        if (!o->quiet)
            printf("note: gnuplot is not installed; %s/loss.png was not drawn\n", o->output);
        return;
    }
    char *script = outdir_path(o->output, "loss.gp"), *csv = outdir_path(o->output, "progress.csv");
    char *png = outdir_path(o->output, "loss.png"), *tmp = outdir_path(o->output, "loss.png.tmp.%ld", (long)getpid());
    /* The script is an output too (kept to redraw the curve): atomic. */
    atomic_file af = {0};
    FILE *f = NULL;
    if (script && atomic_file_open(NULL, script, &af) == PBDR_OK)
        f = af.fp;
    if (f && csv && tmp && png) {
        fprintf(f, "set terminal pngcairo size 900,500 noenhanced\nset output ");
        put_single_quoted(f, tmp, "''");
        fprintf(f, "\nset datafile separator ','\nset key autotitle columnhead\nset logscale y\n"
                   "set xlabel 'iteration'\nset ylabel 'loss'\nset grid\n");
        if (o->truth_count)
            fprintf(f, "set y2label 'rmse'\nset y2tics\nset logscale y2\nset ytics nomirror\n");
        fprintf(f, "plot ");
        put_single_quoted(f, csv, "''");
        fprintf(f, " using 1:2 with lines lw 2");
        for (size_t t = 0; t < o->truth_count; t++)
            fprintf(f, ", '' using 1:%zu axes x1y2 with lines lw 2", 4 + t);
        fputc('\n', f);
        f = NULL;
        pbdr_status written = PBDR_ERROR_IO;
        if (ferror(af.fp))
            atomic_file_abort(&af);
        else
            written = atomic_file_commit(NULL, &af);
        char cmd[8192];
        FILE *c = written == PBDR_OK ? fmemopen(cmd, sizeof cmd, "w") : NULL;
        if (c) {
            fputs("gnuplot ", c);
            put_single_quoted(c, script, "'\\''");
            fputs(" 2>/dev/null", c);
            fclose(c);
            if (system(cmd) == 0 && rename(tmp, png) == 0) {
                if (!o->quiet)
                    printf("%s: the loss curve\n", png);
            } else {
                remove(tmp);
                if (!o->quiet)
                    printf("note: gnuplot failed; %s was not drawn\n", png);
            }
        }
    }
    if (f)
        atomic_file_abort(&af);
    free(script);
    free(csv);
    free(png);
    free(tmp);
}

/* ------------------------------------------------------------ the run */

static void show_progress(const optimize_cli *o, long it, long total, double loss, const history_row *row,
                          int tty)
{
    if (o->quiet)
        return;
    if (tty) {
        int width = 30, filled = total ? (int)((double)it / (double)total * width) : width;
        char bar[64];
        for (int i = 0; i < width; i++)
            bar[i] = i < filled ? '#' : '.';
        bar[width] = '\0';
        fprintf(stderr, "\r[%s] %ld/%ld  loss %.4g", bar, it, total, loss);
        if (o->truth_count)
            fprintf(stderr, "  rmse %.4g", row->rmse[0]);
        fprintf(stderr, "  %.1f s   ", row->seconds);
        if (it == total)
            fputc('\n', stderr);
        fflush(stderr);
    } else if (it % 10 == 0 || it == total) {
        printf("iteration %ld/%ld  loss %.6g", it, total, loss);
        for (size_t t = 0; t < o->truth_count; t++)
            printf("  rmse_%s %.6g", o->truth[t].name, row->rmse[t]);
        printf("  %.1f s\n", row->seconds);
        fflush(stdout);
    }
}

/* The share of each grid --truth's parameter's mass in voxels the truth
 * leaves empty (optimize_grid_empty_share; rank 0 only, NAN elsewhere and
 * for textures; on resumed runs the initial share is the resumed state's). */
static void fill_empty_share(const optimize_cli *o, double *share)
{
    for (size_t t = 0; t < o->truth_count; t++)
        share[t] = o->truth[t].loaded && o->truth[t].p->kind == PBDR_PARAM_GRID
                       ? optimize_grid_empty_share(o->truth[t].p->owner, &o->truth[t].g, 0.f)
                       : NAN;
}

/* Finds each --truth's parameter and, if `load`, reads its grid. */
static pbdr_status resolve_truth(pbdr_context *ctx, optimize_cli *o, param **params, int load)
{
    for (size_t t = 0; t < o->truth_count; t++) {
        truth_spec *ts = &o->truth[t];
        for (size_t i = 0; i < o->param_count && !ts->p; i++)
            if (strcmp(ts->name, o->param_names[i]) == 0)
                ts->p = params[i];
        if (!ts->p)
            return pbdr_fail(ctx, PBDR_ERROR_INVALID_ARGUMENT, "--truth %s: not one of the --param names", ts->name);
        if (ts->p->kind == PBDR_PARAM_TEXTURE) {
            pbdr_status st = image_read(ctx, ts->file, &ts->img);
            if (st != PBDR_OK)
                return st;
            if (ts->img.width != ts->p->shape[1] || ts->img.height != ts->p->shape[0] || ts->img.channels < 3)
                return pbdr_fail(ctx, PBDR_ERROR_INVALID_ARGUMENT,
                                 "--truth %s: %s is %dx%d with %d channel(s); the texture is %dx%d RGB", ts->name,
                                 ts->file, ts->img.width, ts->img.height, ts->img.channels, ts->p->shape[1],
                                 ts->p->shape[0]);
            if (ts->img.srgb_encoded) /* as a bitmap texture decodes it */
                for (size_t i = 0; i < (size_t)ts->img.width * ts->img.height * ts->img.channels; i++)
                    ts->img.data[i] = srgb_to_linear(ts->img.data[i]);
            ts->loaded = 1;
            continue;
        }
        if (ts->p->kind != PBDR_PARAM_GRID)
            return pbdr_fail(ctx, PBDR_ERROR_INVALID_ARGUMENT,
                             "--truth %s: only grid and texture parameters have a ground truth", ts->name);
        if (!load)
            continue;
        char ext[16];
        path_extension(ts->file, ext, sizeof ext);
        pbdr_status st = strcmp(ext, "vdb") == 0 ? grid_load_vdb(ctx, ts->file, NULL, &ts->g)
                                                 : grid_load_vol(ctx, ts->file, &ts->g, NULL, NULL);
        if (st != PBDR_OK)
            return st;
        ts->loaded = 1;
    }
    return PBDR_OK;
}

/* The RMSE of each --truth (on rank 0, which loaded them; 0 elsewhere). */
static void fill_rmse(const optimize_cli *o, double *rmse)
{
    for (size_t t = 0; t < o->truth_count; t++)
        rmse[t] = !o->truth[t].loaded ? 0.0
                  : o->truth[t].p->kind == PBDR_PARAM_TEXTURE ? optimize_texture_rmse(o->truth[t].p, &o->truth[t].img)
                                                         : optimize_grid_rmse(o->truth[t].p->owner, &o->truth[t].g);
}

/* Rank 0 does `call` (an output, a print), then every process learns how it went. */
#define ON_RANK0(st, call) distributed_agree(ctx, (st) == PBDR_OK && distributed_rank() == 0 ? (call) : (st))

static int run(pbdr_context *ctx, pbdr_scene *sc, optimize_cli *o)
{
    param *params[OPT_MAX_PARAMS];
    size_t nviews = sc->sensor_count;
    int root = distributed_rank() == 0;
    image *targets = calloc(nviews ? nviews : 1, sizeof *targets);
    history hist = {.truth_count = o->truth_count};
    optimizer opt = {0};
    int have_opt = 0;
    pbdr_status st = targets ? PBDR_OK : pbdr_fail(ctx, PBDR_ERROR_OUT_OF_MEMORY, "out of memory");
    if (st == PBDR_OK && nviews == 0)
        st = pbdr_fail(ctx, PBDR_ERROR_INVALID_ARGUMENT, "%s: the scene has no sensor", o->scene);
    if (st == PBDR_OK)
        st = grad_resolve_params(ctx, sc, o->param_names, o->param_count, params);
    /* Every process checks the --truth names; rank 0 alone reports the RMSEs. */
    if (st == PBDR_OK)
        st = resolve_truth(ctx, o, params, root);
    if (st == PBDR_OK && root && (st = grad_prepare_outdir(ctx, o->output)) == PBDR_OK)
        remove_stale_temporaries(o->output);
    st = distributed_agree(ctx, st);

    float lr[OPT_MAX_PARAMS];
    for (size_t i = 0; i < o->param_count; i++)
        lr[i] = o->lr > 0.f ? o->lr : params[i]->kind == PBDR_PARAM_GRID ? OPT_DEFAULT_GRID_LR : 0.f;
    optimize_options oo;
    optimize_options_init(&oo);
    oo.params = params;
    oo.param_count = o->param_count;
    oo.lr_rel = lr;
    oo.iterations = o->iters;
    oo.spp = o->spp;
    oo.batch = o->batch;
    oo.seed = o->seed;
    oo.loss = o->loss;
    oo.upsample = o->upsample;
    oo.upsample_count = o->upsample_count;
    oo.upsample_lr_scale = o->upsample_lr > 0.f ? o->upsample_lr : 1.f;
    oo.distributed = 1;
    oo.map = o->map;
    oo.density = o->density;
    oo.resample_theta = o->resample_theta;
    oo.tv = o->tv;
    oo.laplacian = o->laplacian;
    oo.sparsity = o->sparsity;
    oo.refine = o->refine;
    oo.carve = o->carve;
    oo.independent = o->independent;
    oo.lr_decay = o->lr_decay > 0.f ? o->lr_decay : OPT_DEFAULT_LR_DECAY;

    /* A resumed run takes the seed it was started with. Rank 0 decides
     * which checkpoint verifies (or that there is none); every process then
     * reads that one. */
    char *ckpts[2] = {NULL, NULL}, *ckpt = NULL;
    if (st == PBDR_OK && (!(ckpts[0] = outdir_path(o->output, CHECKPOINT_NAME)) ||
                          !(ckpts[1] = outdir_path(o->output, CHECKPOINT_PREVIOUS_NAME))))
        st = pbdr_fail(ctx, PBDR_ERROR_OUT_OF_MEMORY, "out of memory");
    int chosen = -1;
    if (st == PBDR_OK && o->resume)
        st = ON_RANK0(st, choose_checkpoint(ctx, ckpts, &chosen));
    double which = chosen;
    if (st == PBDR_OK)
        st = from_rank0(ctx, &which, 1);
    int resuming = o->resume && st == PBDR_OK && which >= 0;
    if (resuming)
        ckpt = ckpts[which > 0];
    if (o->resume && !resuming && st == PBDR_OK && !o->quiet)
        printf("note: no %s yet; starting from the beginning\n", ckpts[0]);
    uint64_t seed = o->seed;
    long saved_iteration = 0;
    if (resuming && st == PBDR_OK) {
        st = distributed_agree(ctx, optimizer_checkpoint_verify(ctx, ckpt, &saved_iteration, &seed));
        if (st == PBDR_OK)
            oo.seed = seed;
    }
    if (st == PBDR_OK)
        st = distributed_agree(ctx, load_targets(ctx, o, sc, seed, targets));
    /* The starting point's errors, before carving holds any voxel at 0. */
    double initial_empty[OPT_MAX_PARAMS];
    fill_empty_share(o, initial_empty);
    if (st == PBDR_OK && !resuming)
        fill_rmse(o, hist.initial_rmse);
    if (st == PBDR_OK && (st = distributed_agree(ctx, optimizer_init(ctx, &opt, sc, &oo, targets))) == PBDR_OK)
        have_opt = 1;
    if (st == PBDR_OK && o->carve > 0.f && !o->quiet)
        printf("carving: %zu background pixels in %zu views; %zu voxels held at 0\n", opt.carve.background_pixels,
               opt.carve.count, opt.carved);
    if (st == PBDR_OK && resuming) {
        void *extra = NULL;
        size_t size = 0;
        st = optimizer_checkpoint_load(ctx, &opt, ckpt, &extra, &size);
        if (st == PBDR_OK)
            st = history_unpack(ctx, &hist, extra, size, opt.iteration, ckpt);
        free(extra);
        /* The processes must continue from one state. */
        if ((st = distributed_agree(ctx, st)) == PBDR_OK)
            st = optimizer_check_same(ctx, &opt);
        if (st == PBDR_OK && !o->quiet)
            printf("resuming %s at iteration %ld\n", ckpt, opt.iteration);
    }
    free(ckpts[0]);
    free(ckpts[1]);
    if (st != PBDR_OK)
        goto done;

    int tty = isatty(STDERR_FILENO);
    double t_offset = hist.count ? hist.rows[hist.count - 1].seconds : 0.0, t0 = now_seconds();
    while (opt.iteration < o->iters) {
        long it = opt.iteration;
        for (size_t k = 0; k < o->upsample_count && !o->quiet; k++)
            if (o->upsample[k].iteration == it && !tty)
                printf("iteration %ld: upsampling grids to %d^3\n", it, o->upsample[k].res);
        history_row row = {0};
        if ((st = optimizer_step(ctx, &opt, &row.loss)) != PBDR_OK)
            break;
        for (size_t k = 0; k < o->upsample_count && !o->quiet && o->refine > 0.f; k++)
            if (o->upsample[k].iteration == it && opt.bricks_all)
                printf("iteration %ld: refined to %zu of %zu bricks (%.1f %% of a dense grid)\n", it, opt.bricks_kept,
                       opt.bricks_all, 100.0 * (double)opt.bricks_kept / (double)opt.bricks_all);
        fill_rmse(o, row.rmse);
        row.seconds = t_offset + now_seconds() - t0;
        st = history_push(ctx, &hist, &row);
        if ((st = ON_RANK0(st, write_progress(ctx, o, &hist))) != PBDR_OK)
            break;
        if (o->checkpoint_every > 0 && opt.iteration % o->checkpoint_every == 0 && opt.iteration < o->iters &&
            ((st = optimizer_check_same(ctx, &opt)) != PBDR_OK ||
             (st = ON_RANK0(st, save_checkpoint(ctx, o, &opt, &hist))) != PBDR_OK))
            break;
        show_progress(o, opt.iteration, o->iters, row.loss, &row, tty);
    }
    double run_seconds = now_seconds() - t0;
    /* The work of all processes, for the scaling report below. */
    double work[2] = {opt.timing.compute_cpu_seconds, opt.timing.compute_seconds};
    if (st == PBDR_OK && distributed_active())
        st = distributed_sum_doubles(ctx, work, 2);
    if (st == PBDR_OK)
        st = optimizer_check_same(ctx, &opt);
    if (st == PBDR_OK)
        st = ON_RANK0(st, save_checkpoint(ctx, o, &opt, &hist));
    if (st == PBDR_OK && hist.count == 0)
        st = ON_RANK0(st, write_progress(ctx, o, &hist));
    if (st == PBDR_OK)
        st = ON_RANK0(st, write_parameters(ctx, o, params));
    if (st == PBDR_OK)
        st = write_contact_sheet(ctx, o, sc, targets, opt.opt.seed);
    if (st == PBDR_OK && root)
        write_loss_curve(o);
    if (st == PBDR_OK && !o->quiet) {
        double final_rmse[OPT_MAX_PARAMS];
        fill_rmse(o, final_rmse);
        printf("%ld iterations in %.1f s; final loss %.6g\n", opt.iteration,
               hist.count ? hist.rows[hist.count - 1].seconds : 0.0, hist.count ? hist.rows[hist.count - 1].loss : 0.0);
        for (size_t t = 0; t < o->truth_count; t++)
            printf("rmse %s: initial %.6g, final %.6g (%.2fx lower)\n", o->truth[t].name, hist.initial_rmse[t],
                   final_rmse[t], final_rmse[t] > 0 ? hist.initial_rmse[t] / final_rmse[t] : INFINITY);
        double final_empty[OPT_MAX_PARAMS];
        fill_empty_share(o, final_empty);
        for (size_t t = 0; t < o->truth_count; t++)
            if (!isnan(final_empty[t]))
                printf("empty-space share %s: initial %.4g, final %.4g (of the mass, in voxels empty in the truth)\n",
                       o->truth[t].name, initial_empty[t], final_empty[t]);
        /* Started by mpirun (also with one process): where rank 0's time went. */
        if (distributed_active())
            printf("distributed: %d processes x %d threads; of %.3f s in the iterations: all-reduce %.3f s, "
                   "waiting for the slowest %.3f s, updates done by every process %.3f s, renders and adjoint "
                   "passes %.3f s; all processes: %.3f s of those, %.3f CPU-seconds\n",
                   opt.size, ctx->threads, run_seconds, opt.timing.sum_seconds, opt.timing.wait_seconds,
                   opt.timing.update_seconds, opt.timing.compute_seconds, work[1], work[0]);
        printf("%s: progress.csv, checkpoint.bin, contact.png and the parameters\n", o->output);
    }
done:;
    int rc = st == PBDR_OK ? 0 : report_failure(ctx, st);
    if (have_opt)
        optimizer_free(&opt);
    for (size_t i = 0; targets && i < nviews; i++)
        image_free(&targets[i]);
    free(targets);
    free(hist.rows);
    return rc;
}

int cli_optimize(int argc, char **argv)
{
    optimize_cli *o = calloc(1, sizeof *o);
    if (!o)
        return opt_error("%s", "out of memory");
    int rc = parse_cli(argc, argv, o);
    if (rc == 0) {
        pbdr_context_options copt;
        pbdr_context_options_init(&copt);
        copt.threads = o->threads;
        copt.max_grid_bytes = (size_t)o->max_grid_mb << 20;
        pbdr_context *ctx = NULL;
        pbdr_status st = PBDR_OK;
        if (pbdr_context_create(&copt, &ctx) != PBDR_OK) {
            fprintf(stderr, "pbdr: error: cannot create a context\n");
            rc = 1;
        } else if ((st = distributed_init(ctx, &argc, &argv)) != PBDR_OK) {
            rc = report_failure(ctx, st);
        } else {
            /* Processes sharing a machine share its cores. */
            int local = distributed_local_size();
            if (!o->threads && local > 1)
                ctx->threads = ctx->threads / local > 1 ? ctx->threads / local : 1;
            if (distributed_rank() != 0)
                o->quiet = 1;
            pbdr_scene_options sopt;
            pbdr_scene_options_init(&sopt);
            sopt.defines = o->defines;
            sopt.define_count = o->define_count;
            pbdr_scene *sc = NULL;
            st = distributed_agree(ctx, pbdr_scene_load_file(ctx, o->scene, &sopt, &sc));
            rc = st == PBDR_OK ? run(ctx, sc, o) : report_failure(ctx, st);
            pbdr_scene_release(sc);
            pbdr_status fin = distributed_finalize(ctx);
            if (fin != PBDR_OK && rc == 0)
                rc = report_failure(ctx, fin);
        }
        pbdr_context_release(ctx);
    }
    for (size_t i = 0; i < o->define_count; i++)
        free((char *)o->defines[i].name);
    for (size_t t = 0; t < o->truth_count; t++) {
        free((char *)o->truth[t].name);
        grid_free(&o->truth[t].g);
        image_free(&o->truth[t].img);
    }
    free(o);
    return rc;
}

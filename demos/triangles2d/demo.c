/* The two-triangle toy problem (tri2d.h) as a demo: the 18 exact derivatives
 * against their Monte Carlo estimates with and without the boundary term,
 * a sweep of edge-sample budgets (error against time), and a short Adam fit
 * of all 18 parameters from a perturbed start, with and without the
 * boundary term.
 *
 * Usage: demo-triangles2d [--edge-samples N] [--seed S] [--sweep OUT.csv]
 *                         [--optimize OUT.png] [--iters N] */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "core/fileio.h"
#include "core/image.h"
#include "tri2d.h"

#define WIDTH 64
#define HEIGHT 48

static double now_seconds(void)
{
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return (double)t.tv_sec + 1e-9 * (double)t.tv_nsec;
}

/* The target: two overlapping triangles, the front one crossing the right
 * border. */
static tri2d_scene scene_target(void)
{
    tri2d_scene s = {
        .width = WIDTH, .height = HEIGHT,
        .vertex = {{{8.5, 6.5}, {46.5, 2.5}, {28.5, 40.5}}, {{28, 16.5}, {32, 48.5}, {70, 26.5}}},
        .color = {{0.8, 0.45, 0.3}, {0.25, 0.5, 0.8}},
        .background = {0.05, 0.05, 0.1},
    };
    return s;
}

/* The start: every vertex moved by up to 4 pixels, the colours by up to 0.15. */
static tri2d_scene scene_start(void)
{
    tri2d_scene s = scene_target();
    const double dv[2][3][2] = {{{-2.5, 1.5}, {-2.5, 1.5}, {-2.5, 1.5}}, {{2, -2.5}, {2, -2.5}, {2, -2.5}}};
    const double wobble[2][3][2] = {{{1, -1.5}, {-1.5, 1}, {1.5, 1.5}}, {{-1, 1}, {1.5, -1}, {-1, 1.5}}};
    for (int t = 0; t < 2; t++)
        for (int k = 0; k < 3; k++)
            for (int c = 0; c < 2; c++)
                s.vertex[t][k][c] += dv[t][k][c] + wobble[t][k][c];
    const double c[2][3] = {{0.9, 0.3, 0.2}, {0.15, 0.6, 0.9}};
    memcpy(s.color, c, sizeof c);
    return s;
}

static int fail(pbdr_context *ctx, const char *what)
{
    fprintf(stderr, "demo-triangles2d: %s: %s\n", what, pbdr_last_error(ctx));
    return 1;
}

/* The table: exact vs. Monte Carlo, boundary term on and off. */
static int print_table(pbdr_context *ctx, const tri2d_scene *s, const double *target, long edge_samples, uint64_t seed)
{
    double exact[TRI2D_PARAMS], on[TRI2D_PARAMS], off[TRI2D_PARAMS], loss;
    double t0 = now_seconds();
    if (tri2d_loss_grad(ctx, s, target, &loss, exact) != PBDR_OK)
        return fail(ctx, "exact gradient");
    double t1 = now_seconds();
    tri2d_mc_options o;
    tri2d_mc_options_init(&o);
    o.seed = seed;
    o.edge_samples = edge_samples;
    o.interior_strata = 8;
    if (tri2d_grad_mc(ctx, s, target, &o, on) != PBDR_OK)
        return fail(ctx, "Monte Carlo gradient");
    double t2 = now_seconds();
    o.boundary = 0;
    if (tri2d_grad_mc(ctx, s, target, &o, off) != PBDR_OK)
        return fail(ctx, "Monte Carlo gradient");
    double t3 = now_seconds();

    double vmax = 0, cmax = 0;
    for (int i = 0; i < TRI2D_VERTEX_PARAMS; i++)
        vmax = fmax(vmax, fabs(exact[i]));
    for (int i = TRI2D_VERTEX_PARAMS; i < TRI2D_PARAMS; i++)
        cmax = fmax(cmax, fabs(exact[i]));
    printf("loss (sum of squared pixel differences, %d x %d RGB): %.6g\n\n", s->width, s->height, loss);
    printf("%-11s %12s %12s %9s %12s\n", "parameter", "exact", "MC", "rel.err", "MC no-edge");
    double worst = 0;
    for (int i = 0; i < TRI2D_PARAMS; i++) {
        /* relative to the exact value, floored at 5% of the group's largest */
        double ref = fmax(fabs(exact[i]), 0.05 * (i < TRI2D_VERTEX_PARAMS ? vmax : cmax));
        double rel = fabs(on[i] - exact[i]) / ref;
        worst = fmax(worst, rel);
        printf("%-11s %12.5f %12.5f %8.3f%% %12.5f\n", tri2d_param_name(i), exact[i], on[i], 100 * rel, off[i]);
    }
    printf("\nmax relative error of MC vs exact: %.3f%% (%ld edge samples, %d x %d interior samples per pixel)\n",
           100 * worst, edge_samples, o.interior_strata, o.interior_strata);
    printf("time: exact %.4f s, MC %.4f s, MC without edge sampling %.4f s\n\n", t1 - t0, t2 - t1, t3 - t2);
    return 0;
}

/* The sweep: per edge-sample budget, the wall time of the boundary term alone
 * (dL/dI given, no interior samples; the fastest of the seeds' runs, as the
 * machine is shared) and the relative RMS error of the 12 vertex
 * derivatives, sqrt(sum |g - exact|^2 / sum |exact|^2), its square averaged
 * over several seeds. */
static int run_sweep(pbdr_context *ctx, const tri2d_scene *s, const double *target, const char *path)
{
    double exact[TRI2D_PARAMS], loss, norm2 = 0;
    size_t n = (size_t)s->width * s->height * 3;
    double *dldi = malloc(n * sizeof *dldi);
    if (!dldi || tri2d_render(ctx, s, dldi) != PBDR_OK || tri2d_loss_grad(ctx, s, target, &loss, exact) != PBDR_OK) {
        free(dldi);
        return dldi ? fail(ctx, "sweep") : 1;
    }
    for (size_t k = 0; k < n; k++)
        dldi[k] = 2 * (dldi[k] - target[k]);
    for (int i = 0; i < TRI2D_VERTEX_PARAMS; i++)
        norm2 += exact[i] * exact[i];
    atomic_file af;
    if (atomic_file_open(ctx, path, &af) != PBDR_OK) {
        free(dldi);
        return fail(ctx, "sweep");
    }
    FILE *fp = af.fp;
    fprintf(fp, "edge_samples,seconds,rel_rmse\n");
    printf("%12s %12s %12s\n", "edge_samples", "seconds", "rel_rmse");
    tri2d_mc_options o;
    tri2d_mc_options_init(&o);
    o.interior_strata = 0;
    enum { SEEDS = 8 };
    for (long budget = 256; budget <= (1L << 22); budget *= 4) {
        double err2 = 0, seconds = INFINITY, g[TRI2D_PARAMS];
        for (int r = 0; r < SEEDS; r++) {
            o.seed = 1000 + r;
            o.edge_samples = budget;
            double t0 = now_seconds();
            if (tri2d_grad_mc_adjoint(ctx, s, dldi, &o, g) != PBDR_OK) {
                atomic_file_abort(&af);
                free(dldi);
                return fail(ctx, "sweep");
            }
            seconds = fmin(seconds, now_seconds() - t0);
            for (int i = 0; i < TRI2D_VERTEX_PARAMS; i++)
                err2 += (g[i] - exact[i]) * (g[i] - exact[i]);
        }
        double rel = sqrt(err2 / SEEDS / norm2);
        fprintf(fp, "%ld,%.6g,%.6g\n", budget, seconds, rel);
        printf("%12ld %12.6f %12.6f\n", budget, seconds, rel);
    }
    free(dldi);
    if (atomic_file_commit(ctx, &af) != PBDR_OK)
        return fail(ctx, "sweep");
    double t0 = now_seconds();
    if (tri2d_loss_grad(ctx, s, target, &loss, exact) != PBDR_OK)
        return fail(ctx, "exact gradient");
    printf("(the exact gradient, for comparison: %.6f s, no error)\nsweep written to %s\n\n", now_seconds() - t0, path);
    return 0;
}

/* Adam over the 18 parameters with the Monte Carlo gradient; the loss
 * printed is the exact one. Steps are in pixels for the vertices and in
 * colour units for the colours. Returns the final exact loss in *loss_out. */
static int fit(pbdr_context *ctx, tri2d_scene *s, const double *target, int iters, int boundary, uint64_t seed,
               double *loss_out)
{
    const double lr_vertex = 0.25, lr_color = 0.01, beta1 = 0.9, beta2 = 0.99, eps = 1e-12;
    double p[TRI2D_PARAMS], m[TRI2D_PARAMS] = {0}, v[TRI2D_PARAMS] = {0}, g[TRI2D_PARAMS], loss;
    tri2d_mc_options o;
    tri2d_mc_options_init(&o);
    o.edge_samples = 1L << 15;
    o.interior_strata = 2;
    o.boundary = boundary;
    printf("fit, boundary term %s (%ld edge samples, %d x %d interior samples per pixel per step):\n",
           boundary ? "on" : "off", o.edge_samples, o.interior_strata, o.interior_strata);
    for (int it = 0; it <= iters; it++) {
        if (it % 20 == 0 || it == iters) {
            if (tri2d_loss_grad(ctx, s, target, &loss, NULL) != PBDR_OK)
                return fail(ctx, "loss");
            printf("  iteration %3d  loss %.4g\n", it, loss);
        }
        if (it == iters)
            break;
        o.seed = seed + (uint64_t)it;
        if (tri2d_grad_mc(ctx, s, target, &o, g) != PBDR_OK)
            return fail(ctx, "Monte Carlo gradient");
        tri2d_get_params(s, p);
        double c1 = 1 - pow(beta1, it + 1), c2 = 1 - pow(beta2, it + 1);
        for (int i = 0; i < TRI2D_PARAMS; i++) {
            m[i] = beta1 * m[i] + (1 - beta1) * g[i];
            v[i] = beta2 * v[i] + (1 - beta2) * g[i] * g[i];
            double lr = i < TRI2D_VERTEX_PARAMS ? lr_vertex : lr_color;
            p[i] -= lr * (m[i] / c1) / (sqrt(v[i] / c2) + eps);
        }
        tri2d_set_params(s, p);
    }
    *loss_out = loss;
    return 0;
}

static double param_rmse(const tri2d_scene *a, const tri2d_scene *b, int first, int last)
{
    double pa[TRI2D_PARAMS], pb[TRI2D_PARAMS], sum = 0;
    tri2d_get_params(a, pa);
    tri2d_get_params(b, pb);
    for (int i = first; i < last; i++)
        sum += (pa[i] - pb[i]) * (pa[i] - pb[i]);
    return sqrt(sum / (last - first));
}

/* A PNG of the panels side by side, each scaled up by an integer factor. */
static int write_panels(pbdr_context *ctx, const char *path, const tri2d_scene *const *scenes, int count)
{
    enum { SCALE = 4, GAP = 4 };
    int pw = WIDTH * SCALE, ph = HEIGHT * SCALE;
    image img;
    if (image_alloc(ctx, &img, count * pw + (count - 1) * GAP, ph, 3) != PBDR_OK)
        return fail(ctx, "panels");
    for (size_t k = 0; k < (size_t)img.width * img.height * 3; k++)
        img.data[k] = 1; /* white gaps */
    double *rgb = malloc((size_t)WIDTH * HEIGHT * 3 * sizeof *rgb);
    int rc = rgb ? 0 : 1;
    for (int n = 0; n < count && rc == 0; n++) {
        if (tri2d_render(ctx, scenes[n], rgb) != PBDR_OK) {
            rc = fail(ctx, "render");
            break;
        }
        for (int y = 0; y < ph; y++)
            for (int x = 0; x < pw; x++)
                for (int ch = 0; ch < 3; ch++)
                    img.data[((size_t)y * img.width + n * (pw + GAP) + x) * 3 + ch] =
                        (float)rgb[((size_t)(y / SCALE) * WIDTH + x / SCALE) * 3 + ch];
    }
    if (rc == 0 && image_write(ctx, path, &img) != PBDR_OK)
        rc = fail(ctx, "panels");
    free(rgb);
    image_free(&img);
    return rc;
}

static int run_fit(pbdr_context *ctx, const tri2d_scene *target_scene, const double *target, int iters,
                   uint64_t seed, const char *png)
{
    tri2d_scene start = scene_start(), with = start, without = start;
    double loss_with, loss_without;
    double t0 = now_seconds();
    if (fit(ctx, &with, target, iters, 1, seed, &loss_with))
        return 1;
    double t1 = now_seconds();
    if (fit(ctx, &without, target, iters, 0, seed, &loss_without))
        return 1;
    printf("\nfit with edge sampling: %.1f s; vertex RMSE %.3f -> %.2g px, colour RMSE %.3f -> %.2g\n", t1 - t0,
           param_rmse(&start, target_scene, 0, TRI2D_VERTEX_PARAMS),
           param_rmse(&with, target_scene, 0, TRI2D_VERTEX_PARAMS),
           param_rmse(&start, target_scene, TRI2D_VERTEX_PARAMS, TRI2D_PARAMS),
           param_rmse(&with, target_scene, TRI2D_VERTEX_PARAMS, TRI2D_PARAMS));
    printf("fit without it: vertices never move (vertex RMSE %.3f px), final loss %.4g vs %.4g\n",
           param_rmse(&without, target_scene, 0, TRI2D_VERTEX_PARAMS), loss_without, loss_with);
    const tri2d_scene *panels[4] = {target_scene, &start, &with, &without};
    if (write_panels(ctx, png, panels, 4))
        return 1;
    printf("%s: target | start | fitted | fitted without the boundary term\n", png);
    return 0;
}

static int usage(void)
{
    fprintf(stderr, "usage: demo-triangles2d [--edge-samples N] [--seed S] [--sweep OUT.csv] "
                    "[--optimize OUT.png] [--iters N]\n");
    return 2;
}

int main(int argc, char **argv)
{
    long edge_samples = 1L << 23;
    unsigned long long seed = 1;
    int iters = 200;
    const char *sweep = NULL, *png = NULL;
    for (int i = 1; i < argc; i++) {
        char *end = NULL;
        if (i + 1 >= argc)
            return usage();
        if (!strcmp(argv[i], "--edge-samples")) {
            edge_samples = strtol(argv[++i], &end, 10);
            if (*end || edge_samples < 1)
                return usage();
        } else if (!strcmp(argv[i], "--seed")) {
            seed = strtoull(argv[++i], &end, 10);
            if (*end)
                return usage();
        } else if (!strcmp(argv[i], "--iters")) {
            iters = (int)strtol(argv[++i], &end, 10);
            if (*end || iters < 1 || iters > 100000)
                return usage();
        } else if (!strcmp(argv[i], "--sweep")) {
            sweep = argv[++i];
        } else if (!strcmp(argv[i], "--optimize")) {
            png = argv[++i];
        } else {
            return usage();
        }
    }
    pbdr_context *ctx;
    if (pbdr_context_create(NULL, &ctx) != PBDR_OK)
        return 1;
    tri2d_scene target_scene = scene_target(), start = scene_start();
    double *target = malloc((size_t)WIDTH * HEIGHT * 3 * sizeof *target);
    int rc = target ? 0 : 1;
    if (rc == 0 && tri2d_render(ctx, &target_scene, target) != PBDR_OK)
        rc = fail(ctx, "target");
    if (rc == 0)
        rc = print_table(ctx, &start, target, edge_samples, seed);
    if (rc == 0 && sweep)
        rc = run_sweep(ctx, &start, target, sweep);
    if (rc == 0 && png)
        rc = run_fit(ctx, &target_scene, target, iters, seed, png);
    free(target);
    pbdr_context_release(ctx);
    return rc;
}

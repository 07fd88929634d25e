/* bench-moving: what the moving-geometry interior term (adjoint/moving.c)
 * costs, and what its window of path vertices loses.
 *
 *   bench-moving [--res N] [--spp N] [--repeat R] [--threads T] [--csv FILE]
 *
 * cost rows: bench-boundary's scene (a diffuse cube on a floor under a
 * small area light and a sky, max_depth 4), one PRB pass at --spp without
 * the boundary terms, with gradients enabled for (a) the cube's reflectance
 * only (no vertex gradients: the moving-geometry term is off) and (b) the
 * cube's vertex positions; the median of R passes. (bench-boundary's
 * interior_only row is (b) too, for comparing builds.)
 *
 * chain rows: a camera looking down a corridor of two parallel mirrors at a
 * point-lit diffuse wall; the left mirror turns. The farther the wall, the
 * more reflections a camera ray makes before it (about one per unit of
 * distance; MOVING_WINDOW vertices are kept, and a chain longer than the
 * window loses the part of its gradient that would reach back past it,
 * when a moving vertex is among those it forgot). Per wall
 * distance: PRB (16 seeds) against central differences with common random
 * numbers (64 pairs), each with its standard error, and the dropped count
 * per camera sample. */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "adjoint/adjoint.h"
#include "adjoint/moving.h"
#include "bench_util.h"
#include "core/image.h"
#include "core/params.h"
#include "pbdr.h"
#include "transport/render.h"
#include "transport/scene.h"

static const char *cube_xml =
    "<scene version='3.0.0'>"
    "<integrator type='path'><integer name='max_depth' value='4'/></integrator>"
    "<sensor type='perspective'><float name='fov' value='35'/>"
    " <transform name='to_world'><lookat origin='0,2.2,-4' target='0,0.3,0' up='0,1,0'/></transform>"
    " <film type='hdrfilm'><integer name='width' value='%d'/><integer name='height' value='%d'/>"
    "  <rfilter type='box'/></film></sensor>"
    "<emitter type='constant'><rgb name='radiance' value='0.15'/></emitter>"
    "<shape type='rectangle' id='floor'>"
    " <transform name='to_world'><scale value='4'/><rotate x='1' angle='-90'/></transform>"
    " <bsdf type='diffuse'><rgb name='reflectance' value='0.6'/></bsdf></shape>"
    "<shape type='rectangle' id='light'>"
    " <transform name='to_world'><scale value='0.5'/><rotate x='1' angle='90'/><translate value='1,3,0.5'/></transform>"
    " <emitter type='area'><rgb name='radiance' value='15'/></emitter></shape>"
    "<shape type='cube' id='box'>"
    " <transform name='to_world'><scale value='0.45'/><rotate y='1' angle='30'/><translate value='0,0.45,0'/>"
    " </transform>"
    " <bsdf type='diffuse' id='boxbsdf'><rgb name='reflectance' value='0.8,0.5,0.3'/></bsdf></shape>"
    "</scene>";

static const char *corridor_xml =
    "<scene version='3.0.0'><integrator type='path'><integer name='max_depth' value='64'/>"
    "<integer name='rr_depth' value='100'/></integrator>"
    "<sensor type='perspective'><float name='fov' value='5'/>"
    " <transform name='to_world'><lookat origin='0,0,-3' target='0.6,0,0' up='0,1,0'/></transform>"
    " <film type='hdrfilm'><integer name='width' value='%d'/><integer name='height' value='%d'/>"
    "  <rfilter type='box'/></film></sensor>"
    "<shape type='rectangle' id='left'><transform name='to_world'><scale value='40'/><rotate y='1' angle='90'/>"
    "  <translate x='-0.1'/></transform><bsdf type='conductor'/></shape>"
    "<shape type='rectangle'><transform name='to_world'><scale value='40'/><rotate y='1' angle='-90'/>"
    "  <translate x='0.1'/></transform><bsdf type='conductor'/></shape>"
    "<shape type='rectangle'><transform name='to_world'><scale value='40'/><rotate y='1' angle='180'/>"
    "  <translate z='%g'/></transform><bsdf type='diffuse'/></shape>"
    "<emitter type='point'><point name='position' value='0,0.3,%g'/><rgb name='intensity' value='3'/></emitter>"
    "</scene>";

static void die(pbdr_context *ctx, const char *what)
{
    fprintf(stderr, "bench-moving: %s: %s\n", what, ctx ? pbdr_last_error(ctx) : "");
    exit(1);
}

static pbdr_scene *load(pbdr_context *ctx, const char *xml)
{
    pbdr_scene *sc;
    if (pbdr_scene_load_string(ctx, xml, NULL, NULL, &sc) != PBDR_OK)
        die(ctx, "scene");
    return sc;
}

static param *enable(pbdr_context *ctx, pbdr_scene *sc, const char *name)
{
    param *p = params_find(&sc->params, name);
    if (!p || param_enable_grad(ctx, p) != PBDR_OK)
        die(ctx, name);
    return p;
}

/* A smooth signed pixel weighting. */
static image weighting(pbdr_context *ctx, const pbdr_scene *sc)
{
    const sensor *s = &sc->sensors[0];
    image w;
    if (image_alloc(ctx, &w, s->crop_w, s->crop_h, 3) != PBDR_OK)
        die(ctx, "image");
    for (int y = 0; y < s->crop_h; y++)
        for (int x = 0; x < s->crop_w; x++) {
            float u = (x + 0.5f) / s->crop_w, v = (y + 0.5f) / s->crop_h, *q = w.data + 3 * ((size_t)y * s->crop_w + x);
            q[0] = 2.f * u - 0.8f, q[1] = 2.f * v - 1.f, q[2] = u - v * v;
        }
    return w;
}

static double pass_seconds(pbdr_context *ctx, pbdr_scene *sc, const image *w, int spp, uint64_t seed,
                           adjoint_stats *st)
{
    params_zero_grad(&sc->params);
    adjoint_options o = {.sensor = 0, .spp = spp, .seed = seed, .no_boundary = 1};
    if (adjoint_render(ctx, sc, &o, w, st) != PBDR_OK)
        die(ctx, "adjoint pass");
    return st->seconds;
}

/* sum_p w_p I_p at spp, seed. */
static double weighted_render(pbdr_context *ctx, pbdr_scene *sc, const image *w, int spp, uint64_t seed)
{
    pbdr_render_options ro;
    pbdr_render_options_init(&ro);
    ro.spp = spp;
    ro.seed = seed;
    ro.seed_set = 1;
    image I;
    if (scene_prepare(ctx, sc) != PBDR_OK || render_image(ctx, sc, &ro, &I, NULL) != PBDR_OK)
        die(ctx, "render");
    double g = 0;
    for (size_t i = 0; i < (size_t)I.width * I.height * 3; i++)
        g += (double)I.data[i] * w->data[i];
    image_free(&I);
    return g;
}

/* The left mirror's vertices turning about the y axis through its centre. */
static void turn_velocity(const param *p, float *v)
{
    size_t n = p->size / 3;
    double cx = 0, cz = 0;
    for (size_t i = 0; i < n; i++)
        cx += p->data[3 * i], cz += p->data[3 * i + 2];
    cx /= (double)n, cz /= (double)n;
    for (size_t i = 0; i < n; i++) {
        /* (0, 1, 0) x (p - c) */
        v[3 * i] = (float)(p->data[3 * i + 2] - cz);
        v[3 * i + 1] = 0.f;
        v[3 * i + 2] = (float)-(p->data[3 * i] - cx);
    }
}

static void mean_sem(const double *x, int n, double *mean, double *sem)
{
    double s = 0, s2 = 0;
    for (int i = 0; i < n; i++)
        s += x[i], s2 += x[i] * x[i];
    *mean = s / n;
    *sem = sqrt(fmax(s2 / n - *mean * *mean, 0) / (n - 1));
}

int main(int argc, char **argv)
{
    int res = 96, spp = 16, repeat = 5, threads = 0;
    const char *csv = NULL;
    for (int i = 1; i < argc; i++) {
        const char *a = argv[i], *v = i + 1 < argc ? argv[i + 1] : NULL;
        if (!v) {
            fprintf(stderr, "bench-moving: %s needs a value\n", a);
            return 2;
        }
        if (strcmp(a, "--res") == 0)
            res = atoi(v);
        else if (strcmp(a, "--spp") == 0)
            spp = atoi(v);
        else if (strcmp(a, "--repeat") == 0)
            repeat = atoi(v);
        else if (strcmp(a, "--threads") == 0)
            threads = atoi(v);
        else if (strcmp(a, "--csv") == 0)
            csv = v;
        else {
            fprintf(stderr, "bench-moving: unknown option %s\n", a);
            return 2;
        }
        i++;
    }
    if (res < 8 || spp < 1 || repeat < 1 || repeat > 64) {
        fprintf(stderr, "bench-moving: --res >= 8, --spp >= 1, 1 <= --repeat <= 64\n");
        return 2;
    }
    pbdr_context_options co;
    pbdr_context_options_init(&co);
    co.threads = threads;
    pbdr_context *ctx;
    if (pbdr_context_create(&co, &ctx) != PBDR_OK)
        die(NULL, "context");
    char commit[64], cpu[256], cmd[1024];
    git_commit(commit, sizeof commit);
    cpu_model(cpu, sizeof cpu);
    command_line(argc, argv, cmd, sizeof cmd);
    FILE *f = csv ? fopen(csv, "w") : stdout;
    if (!f)
        die(NULL, "cannot write the CSV");
    fprintf(f, "part,label,res,spp,seconds,value,sem,fd,fd_sem,dropped_per_sample,window,threads,cpu,commit,command\n");

    /* --- cost */
    char xml[4096];
    snprintf(xml, sizeof xml, cube_xml, res, res);
    const char *labels[2] = {"reflectance only", "vertex positions"};
    const char *params[2] = {"boxbsdf.reflectance.value", "box.vertex_positions"};
    for (int k = 0; k < 2; k++) {
        pbdr_scene *sc = load(ctx, xml);
        enable(ctx, sc, params[k]);
        image w = weighting(ctx, sc);
        double secs[64];
        adjoint_stats st;
        pass_seconds(ctx, sc, &w, spp, 99, &st); /* warm-up: edge tables, BVH */
        for (int r = 0; r < repeat; r++)
            secs[r] = pass_seconds(ctx, sc, &w, spp, 1 + (uint64_t)r, &st);
        fprintf(f, "cost,%s,%d,%d,%.4f,,,,,,%d,%d,", labels[k], res, spp, median(secs, repeat), MOVING_WINDOW,
                co.threads);
        csv_quoted(f, cpu);
        fprintf(f, ",%s,", commit);
        csv_quoted(f, cmd);
        fprintf(f, "\n");
        fflush(f);
        image_free(&w);
        pbdr_scene_release(sc);
    }

    /* --- chain */
    const float walls[] = {-1.5f, 2.f, 6.f, 9.f, 12.f, 15.f, 18.f};
    enum { SEEDS = 16, FD_PAIRS = 64 };
    const int chain_res = 16;
    for (size_t k = 0; k < sizeof walls / sizeof walls[0]; k++) {
        snprintf(xml, sizeof xml, corridor_xml, chain_res, chain_res, walls[k], walls[k] - 0.5f);
        pbdr_scene *sc = load(ctx, xml);
        param *p = enable(ctx, sc, "left.vertex_positions");
        image w = weighting(ctx, sc);
        float *v = malloc(p->size * sizeof *v), *orig = malloc(p->size * sizeof *orig);
        turn_velocity(p, v);
        memcpy(orig, p->data, p->size * sizeof *orig);
        double g[SEEDS], fd[FD_PAIRS], dropped = 0, secs = 0;
        for (int s = 0; s < SEEDS; s++) {
            adjoint_stats st;
            secs += pass_seconds(ctx, sc, &w, spp, 500 + (uint64_t)s, &st);
            g[s] = 0;
            for (size_t i = 0; i < p->size; i++)
                g[s] += (double)p->grad[i] * v[i];
            dropped += (double)st.moving_dropped;
        }
        /* Small: the image's dependence on the turn curves fast once rays
         * reflect many times (a step of 1e-3 is already biased at ten
         * reflections, where 1e-4 matches the adjoint sample by sample). */
        const float h = 2e-4f;
        for (int s = 0; s < FD_PAIRS; s++) {
            double side[2];
            for (int sg = 0; sg < 2; sg++) {
                for (size_t i = 0; i < p->size; i++)
                    p->data[i] = orig[i] + (sg ? -h : h) * v[i];
                if (param_changed(ctx, p) != PBDR_OK)
                    die(ctx, "param");
                side[sg] = weighted_render(ctx, sc, &w, spp, 900 + (uint64_t)s);
            }
            fd[s] = (side[0] - side[1]) / (2.0 * h);
        }
        memcpy(p->data, orig, p->size * sizeof *orig);
        if (param_changed(ctx, p) != PBDR_OK)
            die(ctx, "param");
        double gm, gs, fm, fs;
        mean_sem(g, SEEDS, &gm, &gs);
        mean_sem(fd, FD_PAIRS, &fm, &fs);
        char label[64];
        snprintf(label, sizeof label, "wall at z=%g", walls[k]);
        fprintf(f, "chain,%s,%d,%d,%.4f,%.6g,%.3g,%.6g,%.3g,%.4f,%d,%d,", label, chain_res, spp, secs / SEEDS, gm, gs,
                fm, fs, dropped / ((double)SEEDS * spp * chain_res * chain_res), MOVING_WINDOW, co.threads);
        csv_quoted(f, cpu);
        fprintf(f, ",%s,", commit);
        csv_quoted(f, cmd);
        fprintf(f, "\n");
        fflush(f);
        free(v);
        free(orig);
        image_free(&w);
        pbdr_scene_release(sc);
    }
    if (csv)
        fclose(f);
    pbdr_context_release(ctx);
    return 0;
}

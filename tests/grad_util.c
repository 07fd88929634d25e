/* Fixtures shared by the gradient tests. */
#include "grad_util.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <time.h>

#include "adjoint/adjoint.h"
#include "media/grid_io.h"
#include "pbdr.h"
#include "test.h"
#include "transport/render.h"

pbdr_scene *grad_load_scene(pbdr_context *ctx, const char *xml)
{
    pbdr_scene *sc = NULL;
    REQUIRE_OK(ctx, pbdr_scene_load_string(ctx, xml, test_tmpdir(), NULL, &sc));
    return sc;
}

image grad_render(pbdr_context *ctx, pbdr_scene *sc, int spp, uint64_t seed)
{
    pbdr_render_options ro;
    pbdr_render_options_init(&ro);
    ro.spp = spp;
    ro.seed = seed;
    ro.seed_set = 1;
    image img;
    REQUIRE_OK(ctx, scene_prepare(ctx, sc));
    REQUIRE_OK(ctx, render_image(ctx, sc, &ro, &img, NULL));
    return img;
}

double image_dot(const image *a, const image *b)
{
    double s = 0;
    for (size_t i = 0; i < (size_t)a->width * a->height * 3; i++)
        s += (double)a->data[i] * b->data[i];
    return s;
}

image grad_weighting(pbdr_context *ctx, pbdr_scene *sc, const image *target, int spp)
{
    image I = grad_render(ctx, sc, spp, 777), w;
    double value;
    REQUIRE_OK(ctx, loss_eval(ctx, PBDR_LOSS_L2, &I, target, &value, &w));
    image_free(&I);
    return w;
}

image grad_mean_weighting(pbdr_context *ctx, const pbdr_scene *sc, double c0, double c1, double c2)
{
    const sensor *s = &sc->sensors[0];
    image w;
    REQUIRE_OK(ctx, image_alloc(ctx, &w, s->crop_w, s->crop_h, 3));
    double n = (double)s->crop_w * s->crop_h;
    for (size_t i = 0; i < (size_t)s->crop_w * s->crop_h; i++) {
        w.data[3 * i] = (float)(c0 / n);
        w.data[3 * i + 1] = (float)(c1 / n);
        w.data[3 * i + 2] = (float)(c2 / n);
    }
    return w;
}

param *grad_param(pbdr_scene *sc, const char *name)
{
    param *p = params_find(&sc->params, name);
    CHECK_MSG(p != NULL, "no parameter '%s'", name);
    if (!p)
        exit(1);
    return p;
}

void grad_write_vol(pbdr_context *ctx, const char *name, int res, double (*f)(int, int, int))
{
    char path[4096];
    snprintf(path, sizeof path, "%s/%s", test_tmpdir(), name);
    float *data = malloc(sizeof(float) * res * res * res);
    for (int z = 0; z < res; z++)
        for (int y = 0; y < res; y++)
            for (int x = 0; x < res; x++)
                data[(z * res + y) * res + x] = (float)f(x, y, z);
    grid g;
    int r3[3] = {res, res, res};
    REQUIRE_OK(ctx, grid_create_dense(ctx, &g, r3, 1, data, NULL, GRID_OUTSIDE_CLAMP));
    REQUIRE_OK(ctx, grid_save_vol(ctx, path, &g, v3(0, 0, 0), v3(1, 1, 1)));
    grid_free(&g);
    free(data);
}

void grad_write_vol3(pbdr_context *ctx, const char *name, int res, double (*f)(int, int, int))
{
    float *data = malloc(sizeof(float) * 3 * res * res * res);
    for (int z = 0; z < res; z++)
        for (int y = 0; y < res; y++)
            for (int x = 0; x < res; x++)
                for (int c = 0; c < 3; c++)
                    data[((z * res + y) * res + x) * 3 + c] = (float)(f(x, y, z) + 0.1 * c);
    grid g;
    int r3[3] = {res, res, res};
    REQUIRE_OK(ctx, grid_create_dense(ctx, &g, r3, 3, data, NULL, GRID_OUTSIDE_CLAMP));
    REQUIRE_OK(ctx, grid_save_vol(ctx, test_path(name), &g, v3(0, 0, 0), v3(1, 1, 1)));
    grid_free(&g);
    free(data);
}

const float grad_quad_vertex_color[4][3] = {{0.1f, 0.2f, 0.3f}, {0.4f, 0.5f, 0.6f}, {0.7f, 0.8f, 0.9f},
                                            {0.2f, 0.6f, 0.4f}};
const float grad_quad_vertex_weight[4] = {0.15f, 0.25f, 0.35f, 0.45f};
const float grad_quad_face_color[2][3] = {{0.9f, 0.1f, 0.5f}, {0.2f, 0.3f, 0.8f}};
const float grad_quad_face_weight[2] = {0.3f, 0.6f};

void grad_write_attribute_quad(const char *name, const float vertex_color[4][3])
{
    char text[4096];
    int n = snprintf(text, sizeof text,
                     "ply\nformat ascii 1.0\nelement vertex 4\nproperty float x\nproperty float y\nproperty float z\n"
                     "property float r\nproperty float g\nproperty float b\nproperty float weight_0\n"
                     "element face 2\nproperty list uchar int vertex_indices\nproperty float r\nproperty float g\n"
                     "property float b\nproperty float weight_0\nend_header\n");
    static const float xy[4][2] = {{-1, -1}, {1, -1}, {1, 1}, {-1, 1}};
    for (int i = 0; i < 4; i++)
        n += snprintf(text + n, sizeof text - (size_t)n, "%g %g 0 %.9g %.9g %.9g %.9g\n", xy[i][0], xy[i][1],
                      vertex_color[i][0], vertex_color[i][1], vertex_color[i][2], grad_quad_vertex_weight[i]);
    for (int f = 0; f < 2; f++)
        n += snprintf(text + n, sizeof text - (size_t)n, "3 0 %d %d %.9g %.9g %.9g %.9g\n", 1 + f, 2 + f,
                      grad_quad_face_color[f][0], grad_quad_face_color[f][1], grad_quad_face_color[f][2],
                      grad_quad_face_weight[f]);
    test_write_bytes(test_path(name), text, (size_t)n);
}


double grad_seconds_now(void)
{
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return (double)t.tv_sec + 1e-9 * (double)t.tv_nsec;
}

/* PBDR_TEST_SEED_MULT=k multiplies every seed count of the gradient checks
 * (to confirm that an agreement, or a disagreement, is not luck). */
static int seed_mult(void)
{
    const char *s = getenv("PBDR_TEST_SEED_MULT");
    int k = s ? atoi(s) : 1;
    return k >= 1 ? k : 1;
}

/* The sanitized run (4x slower and there for memory errors; the release run
 * holds the tolerances) draws a quarter of the seeds, at least 6, and
 * grad_check allows twice the relative noise (sqrt(4)). */
int grad_seed_count(int seeds)
{
    seeds *= seed_mult();
    if (!test_sanitized())
        return seeds;
    int quarter = seeds / 4, floor_ = seeds < 6 ? seeds : 6;
    return quarter > floor_ ? quarter : floor_;
}

void grad_estimate_finish(grad_estimate *g, double s, double s2, int n, double t0)
{
    g->mean = s / n;
    g->sem = sqrt(fmax(s2 / n - g->mean * g->mean, 0) / (n > 1 ? n - 1 : 1));
    g->seconds = grad_seconds_now() - t0;
}

static double entry_weight(const float *weight, size_t i) { return weight ? (double)weight[i] : 1.0; }

grad_estimate grad_adjoint(pbdr_context *ctx, pbdr_scene *sc, param *p, grad_entries e, const image *w, int spp,
                           int seeds, uint64_t seed0, pbdr_grad_method method, pbdr_density_estimator density)
{
    adjoint_options o = {.sensor = 0, .spp = spp, .method = method, .density = density};
    return grad_adjoint_along(ctx, sc, p, e, NULL, w, o, seeds, seed0);
}

grad_estimate grad_adjoint_along(pbdr_context *ctx, pbdr_scene *sc, param *p, grad_entries e, const float *weight,
                                 const image *w, adjoint_options base, int seeds, uint64_t seed0)
{
    grad_estimate g = {0};
    double t0 = grad_seconds_now(), s = 0, s2 = 0;
    seeds = grad_seed_count(seeds);
    REQUIRE_OK(ctx, param_enable_grad(ctx, p));
    for (int k = 0; k < seeds; k++) {
        params_zero_grad(&sc->params);
        adjoint_options o = base;
        o.seed = seed0 + (uint64_t)k;
        adjoint_stats st;
        REQUIRE_OK(ctx, adjoint_render(ctx, sc, &o, w, &st));
        g.nonfinite += st.nonfinite;
        double v = 0;
        for (size_t i = 0; i < e.count; i++)
            v += entry_weight(weight, i) * p->grad[e.index[i]];
        CHECK_MSG(isfinite(v), "%s: non-finite gradient %g", p->name, v);
        s += v;
        s2 += v * v;
    }
    grad_estimate_finish(&g, s, s2, seeds, t0);
    return g;
}

grad_estimate grad_fd(pbdr_context *ctx, pbdr_scene *sc, param *p, grad_entries e, float h, const image *w, int spp,
                      int seeds, uint64_t seed0)
{
    return grad_fd_along(ctx, sc, p, e, NULL, h, w, spp, seeds, seed0);
}

grad_estimate grad_fd_along(pbdr_context *ctx, pbdr_scene *sc, param *p, grad_entries e, const float *weight, float h,
                            const image *w, int spp, int seeds, uint64_t seed0)
{
    grad_estimate g = {0};
    double t0 = grad_seconds_now(), s = 0, s2 = 0;
    seeds = grad_seed_count(seeds);
    float *v0 = malloc(sizeof(float) * e.count);
    for (size_t i = 0; i < e.count; i++)
        v0[i] = p->data[e.index[i]];
    for (int k = 0; k < seeds; k++) {
        for (size_t i = 0; i < e.count; i++)
            p->data[e.index[i]] = v0[i] + h * (float)entry_weight(weight, i);
        REQUIRE_OK(ctx, param_changed(ctx, p));
        image a = grad_render(ctx, sc, spp, seed0 + (uint64_t)k);
        for (size_t i = 0; i < e.count; i++)
            p->data[e.index[i]] = v0[i] - h * (float)entry_weight(weight, i);
        REQUIRE_OK(ctx, param_changed(ctx, p));
        image b = grad_render(ctx, sc, spp, seed0 + (uint64_t)k);
        double v = (image_dot(w, &a) - image_dot(w, &b)) / (2.0 * h);
        s += v;
        s2 += v * v;
        image_free(&a);
        image_free(&b);
    }
    for (size_t i = 0; i < e.count; i++)
        p->data[e.index[i]] = v0[i];
    REQUIRE_OK(ctx, param_changed(ctx, p));
    free(v0);
    grad_estimate_finish(&g, s, s2, seeds, t0);
    return g;
}

void grad_check(const char *what, const char *aname, grad_estimate a, const char *bname, grad_estimate b,
                double slack, double max_rel)
{
    if (test_sanitized())
        max_rel *= 2.0; /* a quarter of the seeds (seed_count) */
    double tol = 4.0 * sqrt(a.sem * a.sem + b.sem * b.sem) + slack * fabs(b.mean);
    double rel = fabs(b.mean) > 0 ? tol / fabs(b.mean) : INFINITY;
    printf("    %-44s %s %.6g +- %.2g (%.2fs)  %s %.6g +- %.2g (%.2fs)  tolerance %.1f%%\n", what, aname, a.mean, a.sem,
           a.seconds, bname, b.mean, b.sem, b.seconds, 100.0 * rel);
    CHECK_MSG(a.nonfinite == 0 && b.nonfinite == 0, "%s: %llu non-finite contributions", what,
              (unsigned long long)(a.nonfinite + b.nonfinite));
    CHECK_MSG(rel <= max_rel, "%s: the noise is not bounded: tolerance %.3g is %.1f%% of %s %.4g (at most %.0f%%)",
              what, tol, 100.0 * rel, bname, b.mean, 100.0 * max_rel);
    CHECK_MSG(fabs(a.mean - b.mean) <= tol, "%s: %s %.6g vs %s %.6g (tolerance %.3g)", what, aname, a.mean, bname,
              b.mean, tol);
}

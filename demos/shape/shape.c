/* demo-shape: recover a mesh's shape from silhouettes and shading.
 *
 *   demo-shape OUTDIR [--iters N] [--spp N] [--res N] [--lr X] [--smooth L]
 *              [--precondition LAMBDA] [--no-boundary] [--threads T]
 *
 * The truth is an icosphere (2562 vertices) displaced by a smooth bumpy
 * field; the fit starts from the plain sphere with the same connectivity,
 * and the truth is star-shaped: the shape error is the RMSE of each
 * vertex's radius against the truth's radius in its direction. Six views under a
 * sky and a sun. Each iteration renders every view, takes the L2 loss
 * against the target images, runs the adjoint pass (interior and boundary
 * terms of the vertex positions), adds the gradient of a Laplacian
 * smoothness energy smooth * sum_i |v_i - mean of its neighbours|^2,
 * spreads the gradient over the surface ((I + LAMBDA L)^-1, 0 turns it off)
 * and takes an Adam step through the public optimiser. With --no-boundary the
 * silhouettes cannot move and the fit stalls: that is the point of the
 * boundary term.
 *
 * The mesh is shaded with face normals: with interpolated vertex normals
 * the same fit folds the surface after ~20 iterations (see README.md). The
 * sun's hard shadows have no boundary term (delta lights); the sky's and the
 * silhouettes' do.
 *
 * Writes OUTDIR/{truth,init,final}.ply, OUTDIR/scene.xml, OUTDIR/log.csv
 * (iteration, seconds, loss, shape RMSE) and OUTDIR/sheet.png (per view:
 * target, start, result). Uses the public API (pbdr.h) for everything but
 * the mesh files. */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <time.h>

#include "core/fileio.h"
#include "core/mesh_io.h"
#include "pbdr.h"

#define VIEWS 6

static double now(void)
{
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return (double)t.tv_sec + 1e-9 * (double)t.tv_nsec;
}

static void die(pbdr_context *ctx, const char *what)
{
    fprintf(stderr, "demo-shape: %s%s%s\n", what, ctx ? ": " : "", ctx ? pbdr_last_error(ctx) : "");
    exit(1);
}

/* ------------------------------------------------------------ icosphere */

typedef struct mesh {
    size_t nv, nf, cap_v, cap_f;
    float *p;
    uint32_t *f;
} mesh;

static uint32_t add_vertex(mesh *m, float x, float y, float z)
{
    if (m->nv == m->cap_v) {
        m->cap_v = m->cap_v ? 2 * m->cap_v : 64;
        m->p = realloc(m->p, 3 * m->cap_v * sizeof *m->p);
        if (!m->p)
            die(NULL, "out of memory");
    }
    float l = sqrtf(x * x + y * y + z * z);
    m->p[3 * m->nv] = x / l, m->p[3 * m->nv + 1] = y / l, m->p[3 * m->nv + 2] = z / l;
    return (uint32_t)m->nv++;
}

static void add_face(mesh *m, uint32_t a, uint32_t b, uint32_t c)
{
    if (m->nf == m->cap_f) {
        m->cap_f = m->cap_f ? 2 * m->cap_f : 64;
        m->f = realloc(m->f, 3 * m->cap_f * sizeof *m->f);
        if (!m->f)
            die(NULL, "out of memory");
    }
    m->f[3 * m->nf] = a, m->f[3 * m->nf + 1] = b, m->f[3 * m->nf + 2] = c;
    m->nf++;
}

/* The midpoint vertex of edge (a, b), created once (a small open-addressed table). */
typedef struct midpoints {
    uint64_t *key;
    uint32_t *value;
    size_t size;
} midpoints;

static uint32_t midpoint(mesh *m, midpoints *t, uint32_t a, uint32_t b)
{
    uint64_t k = a < b ? ((uint64_t)a << 32 | b) : ((uint64_t)b << 32 | a);
    size_t h = (size_t)((k * 0x9e3779b97f4a7c15ull) >> 20) % t->size;
    while (t->key[h] != UINT64_MAX && t->key[h] != k)
        h = (h + 1) % t->size;
    if (t->key[h] == k)
        return t->value[h];
    t->key[h] = k;
    const float *p = m->p + 3 * a, *q = m->p + 3 * b;
    return t->value[h] = add_vertex(m, p[0] + q[0], p[1] + q[1], p[2] + q[2]);
}

static mesh icosphere(int subdivisions)
{
    mesh m = {0};
    float g = (1.f + sqrtf(5.f)) / 2.f;
    float v[12][3] = {{-1, g, 0}, {1, g, 0}, {-1, -g, 0}, {1, -g, 0}, {0, -1, g}, {0, 1, g},
                      {0, -1, -g}, {0, 1, -g}, {g, 0, -1}, {g, 0, 1}, {-g, 0, -1}, {-g, 0, 1}};
    static const uint32_t f[20][3] = {{0, 11, 5}, {0, 5, 1}, {0, 1, 7}, {0, 7, 10}, {0, 10, 11},
                                      {1, 5, 9}, {5, 11, 4}, {11, 10, 2}, {10, 7, 6}, {7, 1, 8},
                                      {3, 9, 4}, {3, 4, 2}, {3, 2, 6}, {3, 6, 8}, {3, 8, 9},
                                      {4, 9, 5}, {2, 4, 11}, {6, 2, 10}, {8, 6, 7}, {9, 8, 1}};
    for (int i = 0; i < 12; i++)
        add_vertex(&m, v[i][0], v[i][1], v[i][2]);
    for (int i = 0; i < 20; i++)
        add_face(&m, f[i][0], f[i][1], f[i][2]);
    for (int s = 0; s < subdivisions; s++) {
        mesh n = {0};
        n.p = malloc(3 * m.nv * sizeof *n.p);
        memcpy(n.p, m.p, 3 * m.nv * sizeof *n.p);
        n.nv = n.cap_v = m.nv;
        midpoints t = {malloc(6 * m.nf * sizeof(uint64_t)), malloc(6 * m.nf * sizeof(uint32_t)), 6 * m.nf};
        memset(t.key, 0xff, t.size * sizeof *t.key);
        for (size_t i = 0; i < m.nf; i++) {
            uint32_t a = m.f[3 * i], b = m.f[3 * i + 1], c = m.f[3 * i + 2];
            uint32_t ab = midpoint(&n, &t, a, b), bc = midpoint(&n, &t, b, c), ca = midpoint(&n, &t, c, a);
            add_face(&n, a, ab, ca), add_face(&n, b, bc, ab), add_face(&n, c, ca, bc), add_face(&n, ab, bc, ca);
        }
        free(t.key);
        free(t.value);
        free(m.p);
        free(m.f);
        m = n;
    }
    return m;
}

/* The truth: the unit sphere pushed in and out along its normals. */
static float bump(const float *p)
{
    return 1.f + 0.18f * sinf(3.f * p[0] + 1.f) * cosf(2.f * p[1]) + 0.12f * sinf(4.f * p[2] + 2.f * p[0]);
}

static void write_mesh(pbdr_context *ctx, const char *path, const mesh *m, const float *positions)
{
    mesh_data md = {.vertex_count = m->nv, .face_count = m->nf, .positions = (float *)positions,
                    .indices = m->f};
    if (mesh_write_ply((struct pbdr_context *)ctx, path, &md) != PBDR_OK)
        die(ctx, path);
}

/* ------------------------------------------------------------ regulariser */

/* Neighbour lists from the faces (each edge seen from both ends). */
typedef struct adjacency {
    uint32_t *start, *list;
} adjacency;

static adjacency build_adjacency(const mesh *m)
{
    adjacency a = {calloc(m->nv + 1, sizeof(uint32_t)), NULL};
    for (size_t i = 0; i < 3 * m->nf; i++)
        a.start[m->f[i] + 1] += 2;
    for (size_t i = 0; i < m->nv; i++)
        a.start[i + 1] += a.start[i];
    a.list = malloc(a.start[m->nv] * sizeof(uint32_t));
    uint32_t *fill = calloc(m->nv, sizeof(uint32_t));
    for (size_t f = 0; f < m->nf; f++)
        for (int k = 0; k < 3; k++) {
            uint32_t v = m->f[3 * f + k], w = m->f[3 * f + (k + 1) % 3], u = m->f[3 * f + (k + 2) % 3];
            a.list[a.start[v] + fill[v]++] = w;
            a.list[a.start[v] + fill[v]++] = u;
        }
    free(fill);
    return a; /* neighbours appear twice each: the mean is unaffected */
}

/* E = smooth * sum_i |L v_i|^2 with L v_i = v_i - mean of neighbours; adds
 * dE/dv into grad and returns E. */
static double laplacian_energy(const adjacency *a, size_t nv, const float *v, float smooth, float *grad)
{
    float *lv = malloc(3 * nv * sizeof *lv);
    double e = 0;
    for (size_t i = 0; i < nv; i++) {
        uint32_t n = a->start[i + 1] - a->start[i];
        for (int c = 0; c < 3; c++) {
            double mean = 0;
            for (uint32_t k = a->start[i]; k < a->start[i + 1]; k++)
                mean += v[3 * a->list[k] + c];
            lv[3 * i + c] = v[3 * i + c] - (float)(mean / n);
            e += (double)lv[3 * i + c] * lv[3 * i + c];
        }
    }
    for (size_t i = 0; i < nv; i++) {
        uint32_t n = a->start[i + 1] - a->start[i];
        for (int c = 0; c < 3; c++) {
            grad[3 * i + c] += 2.f * smooth * lv[3 * i + c];
            for (uint32_t k = a->start[i]; k < a->start[i + 1]; k++)
                grad[3 * a->list[k] + c] -= 2.f * smooth * lv[3 * i + c] / (float)n;
        }
    }
    free(lv);
    return smooth * e;
}

/* Preconditions the gradient with (I + lambda L)^-1, L the graph Laplacian
 * (a few Jacobi sweeps): each vertex's noisy gradient is spread over its
 * neighbourhood, so steps move smooth patches of the surface instead of
 * single vertices (the idea of Nicolet et al. 2021, "Large steps in inverse
 * rendering of geometry", here without their exact solve). */
static void precondition(const adjacency *a, size_t nv, float *g, float lambda, int sweeps)
{
    float *x = malloc(3 * nv * sizeof *x), *y = malloc(3 * nv * sizeof *y);
    memcpy(x, g, 3 * nv * sizeof *x);
    for (int s = 0; s < sweeps; s++) {
        for (size_t i = 0; i < nv; i++) {
            uint32_t deg = a->start[i + 1] - a->start[i];
            for (int c = 0; c < 3; c++) {
                double sum = 0;
                for (uint32_t k = a->start[i]; k < a->start[i + 1]; k++)
                    sum += x[3 * a->list[k] + c];
                y[3 * i + c] = (float)((g[3 * i + c] + lambda * sum) / (1.0 + lambda * deg));
            }
        }
        float *t = x;
        x = y;
        y = t;
    }
    memcpy(g, x, 3 * nv * sizeof *g);
    free(x);
    free(y);
}

/* ------------------------------------------------------------------ scene */

static void write_scene(pbdr_context *ctx, const char *path, int res)
{
    atomic_file af;
    if (atomic_file_open((struct pbdr_context *)ctx, path, &af) != PBDR_OK)
        die(ctx, path);
    FILE *f = af.fp;
    fprintf(f, "<scene version='3.0.0'>\n"
               "  <default name='mesh' value='init.ply'/>\n"
               "  <integrator type='path'><integer name='max_depth' value='3'/></integrator>\n"
               "  <emitter type='constant'><rgb name='radiance' value='0.25,0.3,0.4'/></emitter>\n"
               "  <emitter type='directional'><vector name='direction' value='-0.4,-1,0.6'/>"
               "<rgb name='irradiance' value='2.5,2.3,2.0'/></emitter>\n"
               "  <shape type='ply' id='shape'><string name='filename' value='$mesh'/>"
               "<boolean name='face_normals' value='true'/>\n"
               "    <bsdf type='diffuse'><rgb name='reflectance' value='0.75,0.7,0.6'/></bsdf></shape>\n");
    for (int v = 0; v < VIEWS; v++) {
        double a = 2.0 * 3.14159265 * v / VIEWS, el = (v % 2 ? 0.5 : -0.2);
        fprintf(f, "  <sensor type='perspective'><float name='fov' value='38'/>\n"
                   "    <transform name='to_world'><lookat origin='%.4f,%.4f,%.4f' target='0,0,0' up='0,1,0'/></transform>\n"
                   "    <film type='hdrfilm'><integer name='width' value='%d'/><integer name='height' value='%d'/>"
                   "<rfilter type='box'/></film></sensor>\n",
                4.0 * cos(a) * cos(el), 4.0 * sin(el), 4.0 * sin(a) * cos(el), res, res);
    }
    fprintf(f, "</scene>\n");
    if (atomic_file_commit((struct pbdr_context *)ctx, &af) != PBDR_OK)
        die(ctx, path);
}

static pbdr_scene *load(pbdr_context *ctx, const char *path, const char *mesh_file)
{
    pbdr_define def = {"mesh", mesh_file};
    pbdr_scene_options so;
    pbdr_scene_options_init(&so);
    so.defines = &def;
    so.define_count = 1;
    pbdr_scene *sc;
    if (pbdr_scene_load_file(ctx, path, &so, &sc) != PBDR_OK)
        die(ctx, path);
    return sc;
}

static pbdr_image *render(pbdr_context *ctx, pbdr_scene *sc, int view, int spp, uint64_t seed)
{
    pbdr_render_options ro;
    pbdr_render_options_init(&ro);
    ro.sensor = view;
    ro.spp = spp;
    ro.seed = seed;
    ro.seed_set = 1;
    pbdr_image *img;
    if (pbdr_render(ctx, sc, &ro, &img, NULL) != PBDR_OK)
        die(ctx, "render");
    return img;
}

/* Copies a res x res RGB image into column `col`, row `row` of the sheet. */
static void blit(pbdr_image *sheet, int sheet_w, pbdr_image *img, int res, int col, int row)
{
    float *dst = pbdr_image_data(sheet), *src = pbdr_image_data(img);
    for (int y = 0; y < res; y++)
        for (int x = 0; x < res; x++)
            for (int c = 0; c < 3; c++)
                dst[3 * ((size_t)(row * res + y) * sheet_w + col * res + x) + c] = src[3 * ((size_t)y * res + x) + c];
}

/* The shape error: the truth is star-shaped, so each vertex's distance from
 * the centre is compared with the truth's radius along the same direction
 * (vertices sliding along the surface are not an error). */
static double shape_rmse(const float *v, size_t nv)
{
    double e = 0;
    for (size_t i = 0; i < nv; i++) {
        const float *p = v + 3 * i;
        float r = sqrtf(p[0] * p[0] + p[1] * p[1] + p[2] * p[2]);
        float dir[3] = {p[0] / r, p[1] / r, p[2] / r};
        double d = r - bump(dir);
        e += d * d;
    }
    return sqrt(e / nv);
}

int main(int argc, char **argv)
{
    if (argc < 2 || argv[1][0] == '-') {
        fprintf(stderr, "usage: demo-shape OUTDIR [--iters N] [--spp N] [--res N] [--lr X] [--smooth L] "
                        "[--precondition LAMBDA] [--no-boundary] [--threads T]\n");
        return 2;
    }
    const char *out = argv[1];
    int iters = 80, spp = 16, res = 64, threads = 0, boundary = 1;
    float lr = 0.005f, smooth = 0.01f, lambda = 30.f;
    for (int i = 2; i < argc; i++) {
        const char *a = argv[i], *v = i + 1 < argc ? argv[i + 1] : NULL;
        if (strcmp(a, "--no-boundary") == 0) {
            boundary = 0;
            continue;
        }
        if (!v) {
            fprintf(stderr, "demo-shape: %s needs a value\n", a);
            return 2;
        }
        if (strcmp(a, "--iters") == 0)
            iters = atoi(v);
        else if (strcmp(a, "--spp") == 0)
            spp = atoi(v);
        else if (strcmp(a, "--res") == 0)
            res = atoi(v);
        else if (strcmp(a, "--lr") == 0)
            lr = (float)atof(v);
        else if (strcmp(a, "--smooth") == 0)
            smooth = (float)atof(v);
        else if (strcmp(a, "--precondition") == 0)
            lambda = (float)atof(v);
        else if (strcmp(a, "--threads") == 0)
            threads = atoi(v);
        else {
            fprintf(stderr, "demo-shape: unknown option %s\n", a);
            return 2;
        }
        i++;
    }
    if (iters < 0 || spp < 1 || res < 8 || res > 1024 || !(lr > 0) || !(smooth >= 0) || !(lambda >= 0)) {
        fprintf(stderr, "demo-shape: --iters >= 0, --spp >= 1, --res 8..1024, --lr > 0, --smooth >= 0\n");
        return 2;
    }
    mkdir(out, 0777);
    pbdr_context_options co;
    pbdr_context_options_init(&co);
    co.threads = threads;
    pbdr_context *ctx;
    if (pbdr_context_create(&co, &ctx) != PBDR_OK)
        die(NULL, "context");

    char path[4096], scene_path[4096];
    mesh m = icosphere(4);
    float *truth = malloc(3 * m.nv * sizeof *truth), *init = malloc(3 * m.nv * sizeof *init);
    for (size_t i = 0; i < m.nv; i++) {
        float r = bump(m.p + 3 * i);
        for (int c = 0; c < 3; c++) {
            truth[3 * i + c] = r * m.p[3 * i + c];
            init[3 * i + c] = 0.95f * m.p[3 * i + c];
        }
    }
    snprintf(path, sizeof path, "%s/truth.ply", out);
    write_mesh(ctx, path, &m, truth);
    snprintf(path, sizeof path, "%s/init.ply", out);
    write_mesh(ctx, path, &m, init);
    snprintf(scene_path, sizeof scene_path, "%s/scene.xml", out);
    write_scene(ctx, scene_path, res);

    /* Targets at 8x the spp. */
    pbdr_scene *ref = load(ctx, scene_path, "truth.ply");
    pbdr_image *target[VIEWS], *start[VIEWS];
    for (int v = 0; v < VIEWS; v++)
        target[v] = render(ctx, ref, v, 8 * spp, 1000 + (uint64_t)v);
    pbdr_scene_release(ref);

    pbdr_scene *sc = load(ctx, scene_path, "init.ply");
    pbdr_param *p;
    if (pbdr_scene_find_param(ctx, sc, "shape.vertex_positions", &p) != PBDR_OK ||
        pbdr_param_enable_grad(ctx, p) != PBDR_OK)
        die(ctx, "shape.vertex_positions");
    for (int v = 0; v < VIEWS; v++)
        start[v] = render(ctx, sc, v, 8 * spp, 2000 + (uint64_t)v);
    pbdr_optimizer_options oo;
    pbdr_optimizer_options_init(&oo);
    oo.lr = lr;
    pbdr_optimizer *opt;
    if (pbdr_optimizer_create(ctx, &p, 1, &oo, &opt) != PBDR_OK)
        die(ctx, "optimizer");
    adjacency adj = build_adjacency(&m);
    snprintf(path, sizeof path, "%s/log.csv", out);
    atomic_file log_file; /* lands when the fit is done */
    if (atomic_file_open((struct pbdr_context *)ctx, path, &log_file) != PBDR_OK)
        die(ctx, path);
    FILE *log = log_file.fp;
    fprintf(log, "iteration,seconds,loss,smoothness,shape_rmse\n");
    double t0 = now(), rmse0 = shape_rmse(pbdr_param_data(p), m.nv);
    printf("demo-shape: %zu vertices, %d views of %dx%d, %d spp, %d iterations%s\n", m.nv, VIEWS, res, res, spp,
           iters, boundary ? "" : " (no boundary term)");
    printf("iteration 0: shape RMSE %.4f\n", rmse0);
    for (int it = 0; it < iters; it++) {
        pbdr_scene_zero_grad(sc);
        double loss = 0;
        for (int v = 0; v < VIEWS; v++) {
            uint64_t seed = 1 + (uint64_t)it * 2 * VIEWS + 2 * (uint64_t)v;
            pbdr_image *img = render(ctx, sc, v, spp, seed), *dI;
            double l;
            if (pbdr_loss(ctx, PBDR_LOSS_L2, img, target[v], &l, &dI) != PBDR_OK)
                die(ctx, "loss");
            loss += l;
            pbdr_adjoint_options ao;
            pbdr_adjoint_options_init(&ao);
            ao.sensor = v;
            ao.spp = spp;
            ao.seed = seed + 1;
            ao.boundary = boundary;
            if (pbdr_adjoint(ctx, sc, &ao, dI, NULL) != PBDR_OK)
                die(ctx, "adjoint");
            pbdr_image_release(img);
            pbdr_image_release(dI);
        }
        double e = laplacian_energy(&adj, m.nv, pbdr_param_data(p), smooth,
                                    pbdr_param_grad(p));
        if (lambda > 0)
            precondition(&adj, m.nv, pbdr_param_grad(p), lambda, 40);
        if (pbdr_optimizer_step(ctx, opt) != PBDR_OK)
            die(ctx, "step");
        double rmse = shape_rmse(pbdr_param_data(p), m.nv);
        fprintf(log, "%d,%.3f,%.6g,%.6g,%.6g\n", it + 1, now() - t0, loss, e, rmse);
        if ((it + 1) % 10 == 0 || it + 1 == iters)
            printf("iteration %d: loss %.5g, shape RMSE %.4f, %.1f s\n", it + 1, loss, rmse, now() - t0);
    }
    if (atomic_file_commit((struct pbdr_context *)ctx, &log_file) != PBDR_OK)
        die(ctx, "log.csv");
    double rmse1 = shape_rmse(pbdr_param_data(p), m.nv);
    snprintf(path, sizeof path, "%s/final.ply", out);
    write_mesh(ctx, path, &m, pbdr_param_data(p));
    pbdr_image *sheet;
    if (pbdr_image_create(ctx, 3 * res, VIEWS * res, 3, &sheet) != PBDR_OK)
        die(ctx, "sheet");
    for (int v = 0; v < VIEWS; v++) {
        pbdr_image *fin = render(ctx, sc, v, 8 * spp, 3000 + (uint64_t)v);
        blit(sheet, 3 * res, target[v], res, 0, v);
        blit(sheet, 3 * res, start[v], res, 1, v);
        blit(sheet, 3 * res, fin, res, 2, v);
        pbdr_image_release(fin);
        pbdr_image_release(target[v]);
        pbdr_image_release(start[v]);
    }
    snprintf(path, sizeof path, "%s/sheet.png", out);
    if (pbdr_image_write(ctx, sheet, path) != PBDR_OK)
        die(ctx, path);
    pbdr_image_release(sheet);
    printf("shape RMSE %.4f -> %.4f (%.1fx lower) in %.0f s\n", rmse0, rmse1, rmse0 / rmse1, now() - t0);
    pbdr_optimizer_release(opt);
    pbdr_scene_release(sc);
    pbdr_context_release(ctx);
    free(adj.start);
    free(adj.list);
    free(truth);
    free(init);
    free(m.p);
    free(m.f);
    return 0;
}

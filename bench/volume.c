/* bench-volume: delta tracking against a majorant grid versus one global
 * majorant, on a sparse cloud and on scenes/cloud.xml.
 *
 *   bench-volume [--res LIST] [--cells LIST] [--scales LIST] [--scale-cells LIST]
 *                [--global-max-scale S] [--max-frame-s S] [--spp N] [--repeat R]
 *                [--threads T] [--cloud SCENE.xml] [--cloud-spp N] [--csv FILE]
 *
 * 1. The sparse cloud: six fBm-eroded blobs filling about 2 % of the unit
 *    cube, built voxel by voxel with grid_set_voxel at each resolution of
 *    --res (default 128,512), so bricks that stay empty are never stored.
 *    The scene (cloud.xml's camera, lights and volpath settings at 128x128,
 *    max_depth 16, albedo 0.8) is loaded from an XML string whose gridvolume
 *    is a 1-voxel placeholder .vol; the bench then points the medium's
 *    sigma_t_grid at the sparse grid (and back before release, so the scene's
 *    parameter registry never sees a freed grid).
 * 2. Configurations (density scale, majorant cell size): every cell size of
 *    --cells (default 0,4,8,16,32; 0 = one global majorant) at scale 1, and
 *    every scale of --scales (1,10,100,1000) with the cells of --scale-cells
 *    (4,16), plus the global majorant up to --global-max-scale (10; beyond it
 *    a frame takes minutes: a ray through the empty cube makes ~23 * scale
 *    tentative collisions). Each configuration's majorant grid is built once
 *    (timed) and swapped in before its renders.
 * 3. Per configuration: one counting walk (the render's paths, same seeds and
 *    camera samples as render_tile, on all threads, with no film) for closest-
 *    hit rays and delta-tracking null collisions, which pbdr_render does not
 *    report; then R rounds, each one pbdr_render of every configuration of
 *    the resolution, so a speedup (global time / this time) is taken within a
 *    round and a noisy neighbour slows both sides of it. A configuration
 *    whose walk took over --max-frame-s (5) is rendered in one round only.
 * 4. Null collisions of next-event ratio tracking are not counted by the
 *    walker; as a camera-independent proxy for them the bench integrates the
 *    majorant and the real extinction along 2048 fixed random lines through
 *    the cube: majorant_od / real_od is the expected number of tentative
 *    collisions per unit of real optical depth (ratio tracking without its
 *    roulette), 1 for a perfect majorant.
 * 5. scenes/cloud.xml (64^3 cloud, the bar: Mitsuba 3 LLVM 0.77 s)
 *    with -D majorant=0, 8 and 16, measured the same way. */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/resource.h>
#include <time.h>
#include <unistd.h>

#include "core/parallel.h"
#include "core/rng.h"
#include "core/sampling.h"
#include "media/grid_io.h"
#include "bench_util.h"
#include "scenes/noise.h"
#include "pbdr.h"
#include "transport/camera.h"
#include "transport/path.h"
#include "transport/render.h"
#include "transport/scene.h"

#define MAX_LIST 16
#define OD_LINES 2048       /* random lines for the optical-depth proxy */
#define CLOUD_PEAK 23.0     /* densest voxel, as scenes/cloud.xml's cloud */

typedef struct int_list { int v[MAX_LIST]; int n; } int_list;
typedef struct float_list { double v[MAX_LIST]; int n; } float_list;

typedef struct bench_options {
    int_list res, cells, scale_cells;
    float_list scales;
    double global_max_scale, max_frame_s;
    int spp, cloud_spp, repeat, threads;
    const char *cloud, *csv;
} bench_options;

/* ------------------------------------------------------------ sparse cloud */

typedef struct blob { double c[3], r; } blob;

/* Six blobs, apart from each other and from the cube's faces. */
static const blob blobs[] = {
    {{0.25, 0.30, 0.30}, 0.10}, {{0.70, 0.25, 0.60}, 0.08}, {{0.50, 0.65, 0.45}, 0.12},
    {{0.20, 0.75, 0.70}, 0.07}, {{0.78, 0.70, 0.25}, 0.09}, {{0.45, 0.35, 0.80}, 0.06},
};
enum { BLOB_COUNT = sizeof blobs / sizeof blobs[0] };

/* cloud_density of scenes/gen_scenes.c shrunk to one blob: a squashed sphere
 * whose edge is eroded by five octaves of fBm with features scaled to the
 * radius. Zero beyond 1.45 r (the fBm term is at most +1.03). */
static double blob_density(const blob *b, int index, double x, double y, double z)
{
    double dx = x - b->c[0], dy = y - b->c[1], dz = z - b->c[2];
    double rr = sqrt(dx * dx + dy * dy * 1.6 + dz * dz) / b->r;
    if (rr > 1.45)
        return 0;
    double fbm = 0, amp = 0.5, freq = 1.6 / b->r, off = 17.31 * index;
    for (int o = 0; o < 5; o++, amp *= 0.5, freq *= 2)
        fbm += amp * value_noise(x * freq + off, y * freq + off, z * freq - off);
    double d = (1 - rr) * 2.4 + (fbm - 0.5) * 2.2;
    return d > 0 ? (d < 1 ? d : 1) : 0;
}

typedef struct blob_job {
    const blob *b;
    int index, res;
    int lo[3], n[3];
    float *out;              /* n[0] * n[1] * n[2], x fastest */
} blob_job;

static void blob_slice(void *user, size_t z, int thread)
{
    (void)thread;
    blob_job *j = user;
    double inv = 1.0 / j->res;
    for (int y = 0; y < j->n[1]; y++)
        for (int x = 0; x < j->n[0]; x++)
            j->out[((size_t)z * j->n[1] + y) * j->n[0] + x] =
                (float)(CLOUD_PEAK * blob_density(j->b, j->index, (j->lo[0] + x + 0.5) * inv,
                                                  (j->lo[1] + y + 0.5) * inv, (j->lo[2] + (int)z + 0.5) * inv));
}

/* The sparse cloud at res^3 over the unit cube (voxel centres at
 * (i + 0.5) / res, as a .vol gridvolume); only voxels inside the blobs are
 * written. *nonzero receives the number of non-zero voxels. */
static pbdr_status sparse_cloud_build(pbdr_context *ctx, int res, grid *g, size_t *nonzero)
{
    const int origin[3] = {0, 0, 0}, r3[3] = {res, res, res};
    const float bg[3] = {0, 0, 0};
    pbdr_status st = grid_create_empty(ctx, g, origin, r3, 1, bg, GRID_OUTSIDE_CLAMP);
    if (st != PBDR_OK)
        return st;
    mat4 itw = mat4_identity();
    itw.m[0] = itw.m[5] = itw.m[10] = 1.0 / res;
    itw.m[3] = itw.m[7] = itw.m[11] = 0.5 / res;
    if ((st = grid_set_transform(ctx, g, &itw)) != PBDR_OK)
        return st;
    *nonzero = 0;
    for (int bi = 0; bi < BLOB_COUNT && st == PBDR_OK; bi++) {
        const blob *b = &blobs[bi];
        blob_job j = {.b = b, .index = bi, .res = res};
        size_t count = 1;
        for (int a = 0; a < 3; a++) {
            double ext = 1.46 * b->r / (a == 1 ? sqrt(1.6) : 1.0);
            int lo = (int)floor((b->c[a] - ext) * res - 0.5), hi = (int)ceil((b->c[a] + ext) * res - 0.5);
            j.lo[a] = lo < 0 ? 0 : lo;
            j.n[a] = (hi >= res ? res - 1 : hi) - j.lo[a] + 1;
            count *= (size_t)j.n[a];
        }
        j.out = malloc(count * sizeof *j.out);
        if (!j.out)
            return pbdr_fail(ctx, PBDR_ERROR_OUT_OF_MEMORY, "sparse cloud: out of memory");
        st = parallel_for(ctx, ctx->threads, (size_t)j.n[2], blob_slice, &j);
        for (int z = 0; z < j.n[2] && st == PBDR_OK; z++)
            for (int y = 0; y < j.n[1] && st == PBDR_OK; y++)
                for (int x = 0; x < j.n[0] && st == PBDR_OK; x++) {
                    float v = j.out[((size_t)z * j.n[1] + y) * j.n[0] + x], old;
                    if (!(v > 0.f))
                        continue;
                    int i = j.lo[0] + x, jj = j.lo[1] + y, k = j.lo[2] + z;
                    grid_voxel(g, i, jj, k, &old);
                    if (old == 0.f)
                        ++*nonzero;
                    if (v > old)
                        st = grid_set_voxel(ctx, g, i, jj, k, &v);
                }
        free(j.out);
    }
    return st;
}

/* A 1-voxel placeholder .vol for the scene's gridvolume. */
static pbdr_status placeholder_vol(pbdr_context *ctx, char *path, size_t size)
{
    snprintf(path, size, "/tmp/pbdr-bench-volume-XXXXXX.vol");
    int fd = mkstemps(path, 4);
    if (fd < 0)
        return pbdr_fail(ctx, PBDR_ERROR_IO, "cannot create a file in /tmp");
    close(fd);
    grid g;
    const int r3[3] = {1, 1, 1};
    const float zero[3] = {0, 0, 0};
    pbdr_status st = grid_create_dense(ctx, &g, r3, 1, zero, zero, GRID_OUTSIDE_CLAMP);
    if (st == PBDR_OK) {
        st = grid_save_vol(ctx, path, &g, v3(0, 0, 0), v3(1, 1, 1));
        grid_free(&g);
    }
    return st;
}

/* scenes/cloud.xml with the grid file and spp filled in. */
static const char sparse_scene_xml[] =
    "<scene version=\"3.0.0\">\n"
    "  <integrator type=\"volpath\"><integer name=\"max_depth\" value=\"16\"/></integrator>\n"
    "  <sensor type=\"perspective\">\n"
    "    <float name=\"fov\" value=\"40\"/>\n"
    "    <transform name=\"to_world\"><lookat origin=\"0.5, 0.6, 2.2\" target=\"0.5, 0.5, 0.5\" up=\"0, 1, 0\"/></transform>\n"
    "    <sampler type=\"independent\"><integer name=\"sample_count\" value=\"%d\"/></sampler>\n"
    "    <film type=\"hdrfilm\"><integer name=\"width\" value=\"128\"/><integer name=\"height\" value=\"128\"/>\n"
    "      <rfilter type=\"box\"/></film>\n"
    "  </sensor>\n"
    "  <emitter type=\"constant\"><rgb name=\"radiance\" value=\"0.4, 0.5, 0.7\"/></emitter>\n"
    "  <emitter type=\"directional\"><vector name=\"direction\" value=\"-0.5, -1, -0.3\"/>\n"
    "    <rgb name=\"irradiance\" value=\"4, 3.8, 3.4\"/></emitter>\n"
    "  <shape type=\"cube\">\n"
    "    <transform name=\"to_world\"><scale value=\"0.5\"/><translate x=\"0.5\" y=\"0.5\" z=\"0.5\"/></transform>\n"
    "    <bsdf type=\"null\"/>\n"
    "    <medium type=\"heterogeneous\" name=\"interior\">\n"
    "      <volume type=\"gridvolume\" name=\"sigma_t\"><string name=\"filename\" value=\"%s\"/></volume>\n"
    "      <float name=\"albedo\" value=\"0.8\"/>\n"
    "    </medium>\n"
    "  </shape>\n"
    "</scene>\n";

/* ------------------------------------------------------------ measurements */

/* The render's paths without the film: per-thread counters, padded apart. */
typedef struct walk_tally {
    _Alignas(64) path_counters c;
} walk_tally;

typedef struct walk_job {
    const pbdr_scene *sc;
    const sensor *s;
    film_layout lay;
    int spp;
    walk_tally *tally;
} walk_job;

static void walk_tile(void *user, size_t tile, int thread)
{
    walk_job *job = user;
    const sensor *s = job->s;
    int x0, y0, x1, y1;
    film_tile_bounds(&job->lay, tile, &x0, &y0, &x1, &y1);
    path_counters local = {0};
    for (int py = y0; py < y1; py++)
        for (int px = x0; px < x1; px++) {
            uint64_t pixel = film_pixel_index(s, px, py);
            for (int k = 0; k < job->spp; k++) {
                rng r = rng_for_path(s->seed, pixel, (uint64_t)k);
                float fx = film_sample_position(px, rng_next(&r)), fy = film_sample_position(py, rng_next(&r));
                camera_ray cr = camera_generate_ray(s, fx, fy);
                int valid;
                path_trace_in(job->sc, s->medium, cr.o, cr.d, cr.tmin, cr.tmax, &r, &local, &valid);
            }
        }
    path_counters *c = &job->tally[thread].c;
    c->rays += local.rays;
    c->shadow_rays += local.shadow_rays;
    c->null_collisions += local.null_collisions;
}

static pbdr_status count_walk(pbdr_context *ctx, const pbdr_scene *sc, int spp, path_counters *out, double *seconds)
{
    walk_job job = {.sc = sc, .s = &sc->sensors[0], .spp = spp};
    film_layout_init(job.s, &job.lay);
    job.tally = aligned_alloc(64, (size_t)ctx->threads * sizeof *job.tally);
    if (!job.tally)
        return pbdr_fail(ctx, PBDR_ERROR_OUT_OF_MEMORY, "walk: out of memory");
    memset(job.tally, 0, (size_t)ctx->threads * sizeof *job.tally);
    double t0 = now_seconds();
    pbdr_status st = parallel_for(ctx, ctx->threads, (size_t)job.lay.tiles_x * job.lay.tiles_y, walk_tile, &job);
    *seconds = now_seconds() - t0;
    memset(out, 0, sizeof *out);
    for (int i = 0; i < ctx->threads; i++) {
        out->rays += job.tally[i].c.rays;
        out->shadow_rays += job.tally[i].c.shadow_rays;
        out->null_collisions += job.tally[i].c.null_collisions;
    }
    free(job.tally);
    return st;
}

/* The proxy for ratio tracking's cost: over OD_LINES fixed random chords of
 * the unit cube, the summed integral of the majorant and of the real
 * extinction (midpoint rule, half-voxel steps). */
static void optical_depths(const medium *m, double *majorant_od, double *real_od)
{
    rng r = rng_for_path(0x5eed, 0, 0);
    const grid *g = m->sigma_t_grid;
    int res = g->res[0] > g->res[1] ? g->res[0] : g->res[1];
    res = res > g->res[2] ? res : g->res[2];
    float h = 0.5f / (float)res;
    *majorant_od = *real_od = 0;
    for (int l = 0; l < OD_LINES; l++) {
        vec3 p = v3(rng_next(&r), rng_next(&r), rng_next(&r));
        vec3 d = warp_uniform_sphere((vec2){rng_next(&r), rng_next(&r)});
        /* Slab test against [0, 1]^3 for the chord through p. */
        float t_in = -INFINITY, t_out = INFINITY;
        for (int a = 0; a < 3; a++) {
            float pa = vcomp(p, a), da = vcomp(d, a);
            float t0 = (0.f - pa) / da, t1 = (1.f - pa) / da;
            if (t0 > t1) {
                float t = t0;
                t0 = t1, t1 = t;
            }
            t_in = fmaxf(t_in, t0);
            t_out = fminf(t_out, t1);
        }
        vec3 o = vmadd(p, d, t_in);
        float len = t_out - t_in;
        majorant_iter it;
        majorant_iter_begin(&it, &m->majorants, o, d, 0.f, len);
        float s0, s1, mu;
        while (majorant_iter_next(&it, &s0, &s1, &mu))
            *majorant_od += (double)mu * (double)(s1 - s0);
        int steps = (int)ceilf(len / h);
        double sum = 0;
        for (int i = 0; i < steps; i++)
            sum += vcomp(medium_sigma_t(m, vmadd(o, d, ((float)i + 0.5f) * len / (float)steps)), 0);
        *real_od += sum * (double)len / steps;
    }
}

/* ------------------------------------------------------------ configurations */

typedef struct config {
    const char *bench;      /* CSV: volume_cell, volume_scale or volume_cloud */
    const char *scene;      /* for the CSV */
    pbdr_scene *owner;      /* the scene rendered */
    medium *m;
    int grid_res;
    double occupancy;       /* non-zero voxels / voxels (NAN for the cloud scene) */
    size_t grid_bytes, dense_bytes;
    int cell;               /* 0 = global */
    double scale;
    majorant_grid majorants;/* owned here while not in use */
    double build_s;
    int global_index;       /* config with the same scene and scale and cell 0, or -1 */
    int in_cell_table, in_scale_table;
    path_counters walk;
    double walk_s;
    double majorant_od, real_od;
    int rounds;             /* renders made: R, or 1 when the walk took over --max-frame-s */
    double t[64], speedup[64];
    uint64_t samples, render_rays;
} config;

/* Makes c's scale and majorants the medium's, such that medium_prepare (in
 * pbdr_render) sees them as current. */
static void config_use(config *c)
{
    medium *m = c->m;
    m->scale = (float)c->scale;
    m->majorant_cell = c->cell;
    m->majorants = c->majorants;
    m->majorant_version = m->sigma_t_grid->version + m->version;
}

static void config_release(config *c) { memset(&c->m->majorants, 0, sizeof c->m->majorants); }

/* Builds c's majorant grid through medium_prepare (timed). */
static pbdr_status config_prepare(pbdr_context *ctx, config *c)
{
    medium *m = c->m;
    m->scale = (float)c->scale;
    m->majorant_cell = c->cell;
    majorant_grid_free(&m->majorants); /* the load's, never a config's: config_release clears those */
    m->version++; /* scale and cell are not tracked by the grid's version */
    double t0 = now_seconds();
    pbdr_status st = medium_prepare(ctx, m);
    c->build_s = now_seconds() - t0;
    c->majorants = m->majorants;
    if (st == PBDR_OK)
        optical_depths(m, &c->majorant_od, &c->real_od);
    config_release(c);
    return st;
}

static pbdr_status render_config(pbdr_context *ctx, config *c, int spp, double *seconds)
{
    config_use(c);
    pbdr_render_options ropt;
    pbdr_render_options_init(&ropt);
    ropt.spp = spp;
    pbdr_image *img = NULL;
    pbdr_render_stats stats = {.size = sizeof stats};
    pbdr_status st = pbdr_render(ctx, c->owner, &ropt, &img, &stats);
    pbdr_image_release(img);
    config_release(c);
    *seconds = stats.seconds;
    c->samples = stats.samples;
    c->render_rays = stats.rays;
    return st;
}

/* One counting walk then R paired rounds over configs [first, last); a
 * configuration whose walk took longer than max_frame_s is rendered in the
 * first round only. */
static pbdr_status measure(pbdr_context *ctx, config *cfg, int first, int last, int spp, int repeat,
                           double max_frame_s)
{
    pbdr_status st;
    for (int i = first; i < last; i++) {
        config *c = &cfg[i];
        config_use(c);
        st = count_walk(ctx, c->owner, spp, &c->walk, &c->walk_s);
        config_release(c);
        if (st != PBDR_OK)
            return st;
        c->rounds = c->walk_s > max_frame_s ? 1 : repeat;
        printf("  walk  res %4d  cell %2d  scale %6g: %.3f s, %.2f null collisions / ray\n", c->grid_res, c->cell,
               c->scale, c->walk_s, (double)c->walk.null_collisions / (double)c->walk.rays);
        fflush(stdout);
    }
    for (int r = 0; r < repeat; r++) {
        for (int i = first; i < last; i++)
            if (r < cfg[i].rounds && (st = render_config(ctx, &cfg[i], spp, &cfg[i].t[r])) != PBDR_OK)
                return st;
        for (int i = first; i < last; i++)
            if (r < cfg[i].rounds)
                cfg[i].speedup[r] = cfg[i].global_index >= 0 && r < cfg[cfg[i].global_index].rounds
                                  ? cfg[cfg[i].global_index].t[r] / cfg[i].t[r] : NAN;
    }
    for (int i = first; i < last; i++) {
        uint64_t walker = cfg[i].walk.rays + cfg[i].walk.shadow_rays;
        if (walker != cfg[i].render_rays)
            return pbdr_fail(ctx, PBDR_ERROR_INTERNAL, "the counting walk made %llu rays, the render %llu",
                             (unsigned long long)walker, (unsigned long long)cfg[i].render_rays);
    }
    return PBDR_OK;
}

/* ------------------------------------------------------------------ output */

static void print_row(const config *c)
{
    double t = median(c->t, c->rounds);
    double sp = c->global_index >= 0 ? median(c->speedup, c->rounds) : NAN;
    char cell[16];
    if (c->cell)
        snprintf(cell, sizeof cell, "%d", c->cell);
    else
        snprintf(cell, sizeof cell, "global");
    char speedup[16] = "-";
    if (isfinite(sp))
        snprintf(speedup, sizeof speedup, "%.2f", sp);
    printf("  %5d  %6s  %7g  %8.3f  %7s  %9.2f  %10.3f  %8.2f  %8.3f  %9.1f  %d\n", c->grid_res, cell, c->scale, t,
           speedup,
           (double)c->walk.null_collisions / (double)c->walk.rays,
           (double)c->walk.shadow_rays / (double)c->walk.rays, c->majorant_od / c->real_od,
           c->build_s, (double)c->majorants.res[0] * c->majorants.res[1] * c->majorants.res[2] * 4 / 1024.0,
           c->rounds);
}

static void print_header(void)
{
    printf("  %5s  %6s  %7s  %8s  %7s  %9s  %10s  %8s  %8s  %9s  %s\n", "res", "cell", "scale", "frame s", "speedup",
           "null/ray", "shadow/ray", "maj/real", "build s", "maj KB", "renders");
}

static int write_csv(const char *path, const config *cfg, int count, const char *commit, long cores,
                     const char *cpu, int threads, const char *command)
{
    FILE *f = fopen(path, "a");
    if (!f)
        return 0;
    fseek(f, 0, SEEK_END);
    if (ftell(f) == 0)
        fprintf(f, "bench,scene,commit,machine_cores,cpu_model,threads,spp,width,height,max_depth,grid_res,"
                   "occupancy,grid_bytes,dense_bytes,majorant_cell,majorant_cells,density_scale,wall_s_median,"
                   "speedup_vs_global,rays,null_collisions,null_per_ray,shadow_rays,majorant_od_over_real_od,"
                   "majorant_build_s,renders,peak_rss_mb,command\n");
    double rss = peak_rss_mb();
    for (int i = 0; i < count; i++) {
        const config *c = &cfg[i];
        const pbdr_scene *sc = c->owner;
        const sensor *s = &sc->sensors[0];
        int spp = (int)(c->samples / ((uint64_t)s->crop_w * s->crop_h));
        for (int k = 0; k < 2; k++) {
            if (!(k == 0 ? c->in_cell_table : c->in_scale_table))
                continue;
            const char *bench = c->bench ? c->bench : (k == 0 ? "volume_cell" : "volume_scale");
            fprintf(f, "%s,%s,%s,%ld,%s,%d,%d,%d,%d,%d,%d,%.4g,%zu,%zu,%d,%d,%g,%.4f,%.4f,%llu,%llu,%.4f,%llu,%.4f,"
                       "%.4f,%d,%.1f,",
                    bench, c->scene, commit, cores, cpu, threads, spp, s->crop_w, s->crop_h,
                    sc->integrator.max_depth, c->grid_res, c->occupancy, c->grid_bytes, c->dense_bytes, c->cell,
                    c->majorants.res[0] * c->majorants.res[1] * c->majorants.res[2], c->scale, median(c->t, c->rounds),
                    c->global_index >= 0 ? median(c->speedup, c->rounds) : NAN, (unsigned long long)c->walk.rays,
                    (unsigned long long)c->walk.null_collisions,
                    (double)c->walk.null_collisions / (double)c->walk.rays,
                    (unsigned long long)c->walk.shadow_rays, c->majorant_od / c->real_od, c->build_s, c->rounds, rss);
            csv_quoted(f, command);
            fputc('\n', f);
            if (c->bench)
                break;
        }
    }
    fclose(f);
    return 1;
}

/* -------------------------------------------------------------------- main */

static void usage(FILE *f)
{
    fprintf(f, "usage: bench-volume [--res LIST] [--cells LIST] [--scales LIST] [--scale-cells LIST]\n"
               "                    [--global-max-scale S] [--max-frame-s S]\n"
               "                    [--spp N] [--repeat R] [--threads T] [--cloud SCENE.xml] [--cloud-spp N]\n"
               "                    [--csv FILE]\n"
               "LIST is comma-separated; --res 0 or --cloud none skips that part.\n");
}

static int parse_list(const char *s, double *v, int *n)
{
    *n = 0;
    while (s && *s) {
        char *end;
        double x = strtod(s, &end);
        if (end == s || *n == MAX_LIST || !(x >= 0))
            return 0;
        v[(*n)++] = x;
        s = *end == ',' ? end + 1 : end;
        if (*end && *end != ',')
            return 0;
    }
    return *n > 0;
}

static int parse_args(int argc, char **argv, bench_options *o)
{
    memset(o, 0, sizeof *o);
    double d[MAX_LIST];
    o->res = (int_list){{128, 512}, 2};
    o->cells = (int_list){{0, 4, 8, 16, 32}, 5};
    o->scale_cells = (int_list){{4, 16}, 2};
    o->scales = (float_list){{1, 10, 100, 1000}, 4};
    o->global_max_scale = 10;
    o->max_frame_s = 5;
    o->spp = 16;
    o->cloud_spp = 64;
    o->repeat = 5;
    o->cloud = "scenes/cloud.xml";
    for (int i = 1; i < argc; i++) {
        const char *a = argv[i], *val = i + 1 < argc ? argv[i + 1] : NULL;
        int n = 0;
        if (strcmp(a, "-h") == 0 || strcmp(a, "--help") == 0) {
            usage(stdout);
            exit(0);
        }
        if (!val) {
            fprintf(stderr, "bench-volume: error: %s needs a value\n", a);
            return 0;
        }
        i++;
        if (strcmp(a, "--csv") == 0) {
            o->csv = val;
        } else if (strcmp(a, "--cloud") == 0) {
            o->cloud = strcmp(val, "none") == 0 ? NULL : val;
        } else if (strcmp(a, "--res") == 0 || strcmp(a, "--cells") == 0 || strcmp(a, "--scale-cells") == 0) {
            int_list *l = a[2] == 'r' ? &o->res : a[3] == 'e' ? &o->cells : &o->scale_cells;
            if (!parse_list(val, d, &n))
                goto bad;
            l->n = 0;
            for (int k = 0; k < n; k++)
                if (d[k] >= 1 || a[2] == 'c')
                    l->v[l->n++] = (int)d[k];
        } else if (strcmp(a, "--scales") == 0) {
            if (!parse_list(val, o->scales.v, &o->scales.n))
                goto bad;
        } else if (strcmp(a, "--global-max-scale") == 0 || strcmp(a, "--max-frame-s") == 0) {
            if (!parse_list(val, d, &n) || n != 1)
                goto bad;
            *(a[2] == 'g' ? &o->global_max_scale : &o->max_frame_s) = d[0];
        } else if (strcmp(a, "--spp") == 0 || strcmp(a, "--cloud-spp") == 0 || strcmp(a, "--repeat") == 0
                   || strcmp(a, "--threads") == 0) {
            if (!parse_list(val, d, &n) || n != 1 || d[0] > 1 << 20 || d[0] != floor(d[0]))
                goto bad;
            int v = (int)d[0];
            if (strcmp(a, "--spp") == 0 && v >= 1)
                o->spp = v;
            else if (strcmp(a, "--cloud-spp") == 0 && v >= 1)
                o->cloud_spp = v;
            else if (strcmp(a, "--repeat") == 0 && v >= 1 && v <= 64)
                o->repeat = v;
            else if (strcmp(a, "--threads") == 0)
                o->threads = v;
            else
                goto bad;
        } else {
            fprintf(stderr, "bench-volume: error: unexpected argument '%s'\n", a);
            usage(stderr);
            return 0;
        }
        continue;
    bad:
        fprintf(stderr, "bench-volume: error: bad value '%s' for %s\n", val, a);
        return 0;
    }
    return 1;
}

static int fail(pbdr_context *ctx, pbdr_status st)
{
    const char *msg = pbdr_last_error(ctx);
    fprintf(stderr, "bench-volume: error: %s\n", msg && *msg ? msg : pbdr_status_string(st));
    return 1;
}

static medium *first_heterogeneous(pbdr_scene *sc)
{
    for (size_t i = 0; i < sc->medium_count; i++)
        if (sc->media[i]->type == MEDIUM_HETEROGENEOUS)
            return sc->media[i];
    return NULL;
}

int main(int argc, char **argv)
{
    bench_options o;
    if (!parse_args(argc, argv, &o))
        return 2;
    pbdr_context_options copt;
    pbdr_context_options_init(&copt);
    copt.threads = o.threads;
    pbdr_context *ctx;
    if (pbdr_context_create(&copt, &ctx) != PBDR_OK) {
        fprintf(stderr, "bench-volume: error: cannot create a context\n");
        return 1;
    }
    char commit[64], cpu[256], command[4096];
    git_commit(commit, sizeof commit);
    cpu_model(cpu, sizeof cpu);
    long cores = sysconf(_SC_NPROCESSORS_ONLN);
    size_t used = 0;
    for (int i = 0; i < argc && used + 2 < sizeof command; i++)
        used += (size_t)snprintf(command + used, sizeof command - used, "%s%s", i ? " " : "", argv[i]);
    printf("bench-volume: 128x128, max_depth 16, albedo 0.8, constant env + sun; %d threads; %d rounds; "
           "commit %s; %s (%ld cores)\n",
           ctx->threads, o.repeat, commit, cpu, cores);

    enum { MAX_CONFIGS = 256 };
    static config cfg[MAX_CONFIGS];
    int ncfg = 0;
    pbdr_status st = PBDR_OK;
    char vol[256];
    if ((st = placeholder_vol(ctx, vol, sizeof vol)) != PBDR_OK)
        return fail(ctx, st);

    /* Each sparse scene keeps its loaded placeholder grid to get it back
     * before release. */
    typedef struct sparse_scene { pbdr_scene *scene; medium *m; grid *placeholder, *sparse; } sparse_scene;
    sparse_scene owned[MAX_LIST];
    int nowned = 0;
    pbdr_scene *clouds[3] = {NULL, NULL, NULL};

    /* ---- the sparse cloud, one resolution at a time */
    for (int ri = 0; ri < o.res.n; ri++) {
        int res = o.res.v[ri];
        grid *sparse = calloc(1, sizeof *sparse);
        size_t nonzero = 0;
        double t0 = now_seconds();
        if (!sparse || (st = sparse_cloud_build(ctx, res, sparse, &nonzero)) != PBDR_OK)
            return fail(ctx, st ? st : PBDR_ERROR_OUT_OF_MEMORY);
        double build_s = now_seconds() - t0;
        size_t dense = 4 * (size_t)res * res * res, bytes = grid_memory_bytes(sparse);
        size_t total_bricks = (size_t)sparse->bricks[0] * sparse->bricks[1] * sparse->bricks[2];
        printf("\nsparse cloud %d^3: %zu non-zero voxels (%.2f %%), %zu of %zu bricks stored; "
               "%.1f MB sparse vs %.1f MB dense (%.1f %%); built in %.2f s\n",
               res, nonzero, 100.0 * (double)nonzero / ((double)res * res * res), sparse->brick_count, total_bricks,
               (double)bytes / 1048576.0, (double)dense / 1048576.0, 100.0 * (double)bytes / (double)dense, build_s);

        char xml[4096];
        snprintf(xml, sizeof xml, sparse_scene_xml, o.spp, vol);
        pbdr_scene *scene = NULL;
        if ((st = pbdr_scene_load_string(ctx, xml, NULL, NULL, &scene)) != PBDR_OK)
            return fail(ctx, st);
        medium *m = first_heterogeneous(scene);
        grid *placeholder = m->sigma_t_grid;
        m->sigma_t_grid = sparse;

        char name[64];
        snprintf(name, sizeof name, "sparse-cloud-%d", res);
        int first = ncfg;
        /* Unique (scale, cell) pairs: the cell sweep at scale 1, then the scale sweep. */
        for (int pass = 0; pass < 2; pass++) {
            int ns = pass == 0 ? 1 : o.scales.n;
            for (int si = 0; si < ns; si++) {
                double scale = pass == 0 ? 1.0 : o.scales.v[si];
                int cells[MAX_LIST + 1], nc = 0;
                if (pass == 0) {
                    memcpy(cells, o.cells.v, sizeof o.cells.v);
                    nc = o.cells.n;
                } else {
                    if (scale <= o.global_max_scale)
                        cells[nc++] = 0;
                    for (int k = 0; k < o.scale_cells.n; k++)
                        cells[nc++] = o.scale_cells.v[k];
                }
                for (int ci = 0; ci < nc; ci++) {
                    int found = -1;
                    for (int k = first; k < ncfg; k++)
                        if (cfg[k].scale == scale && cfg[k].cell == cells[ci])
                            found = k;
                    if (found < 0) {
                        if (ncfg == MAX_CONFIGS)
                            return fail(ctx, PBDR_ERROR_LIMIT);
                        config *c = &cfg[found = ncfg++];
                        *c = (config){.scene = strdup(name), .owner = scene, .m = m, .grid_res = res,
                                      .occupancy = (double)nonzero / ((double)res * res * res), .grid_bytes = bytes,
                                      .dense_bytes = dense, .cell = cells[ci], .scale = scale, .global_index = -1};
                        if ((st = config_prepare(ctx, c)) != PBDR_OK)
                            return fail(ctx, st);
                    }
                    if (pass == 0)
                        cfg[found].in_cell_table = 1;
                    else
                        cfg[found].in_scale_table = 1;
                }
            }
        }
        for (int i = first; i < ncfg; i++)
            for (int k = first; k < ncfg; k++)
                if (cfg[k].cell == 0 && cfg[k].scale == cfg[i].scale)
                    cfg[i].global_index = k;
        if ((st = measure(ctx, cfg, first, ncfg, o.spp, o.repeat, o.max_frame_s)) != PBDR_OK)
            return fail(ctx, st);

        printf("sparse cloud %d^3, %d spp: medians of %d paired rounds; speedup = global majorant's frame time / "
               "this one's, per round\n",
               res, o.spp, o.repeat);
        printf(" majorant cell size at density scale 1:\n");
        print_header();
        for (int i = first; i < ncfg; i++)
            if (cfg[i].in_cell_table)
                print_row(&cfg[i]);
        printf(" density scale:\n");
        print_header();
        for (int i = first; i < ncfg; i++)
            if (cfg[i].in_scale_table)
                print_row(&cfg[i]);
        fflush(stdout);
        owned[nowned++] = (sparse_scene){scene, m, placeholder, sparse};
    }

    /* ---- scenes/cloud.xml at majorant 0, 8, 16 */
    if (o.cloud) {
        static const int cloud_cells[] = {0, 8, 16};
        int first = ncfg;
        for (int k = 0; k < 3; k++) {
            char cell[16], spp[16];
            snprintf(cell, sizeof cell, "%d", cloud_cells[k]);
            snprintf(spp, sizeof spp, "%d", o.cloud_spp);
            pbdr_define defs[2] = {{"majorant", cell}, {"spp", spp}};
            pbdr_scene_options sopt;
            pbdr_scene_options_init(&sopt);
            sopt.defines = defs;
            sopt.define_count = 2;
            pbdr_scene *scene = NULL;
            if ((st = pbdr_scene_load_file(ctx, o.cloud, &sopt, &scene)) != PBDR_OK)
                return fail(ctx, st);
            clouds[k] = scene;
            medium *m = first_heterogeneous(scene);
            if (!m)
                return fail(ctx, pbdr_fail(ctx, PBDR_ERROR_INVALID_ARGUMENT, "%s has no grid medium", o.cloud));
            const grid *g = m->sigma_t_grid;
            config *c = &cfg[ncfg++];
            *c = (config){.bench = "volume_cloud", .scene = o.cloud, .owner = scene, .m = m, .grid_res = g->res[0],
                          .occupancy = NAN, .grid_bytes = grid_memory_bytes(g),
                          .dense_bytes = 4 * (size_t)g->res[0] * g->res[1] * g->res[2], .cell = cloud_cells[k],
                          .scale = m->scale, .global_index = first, .in_cell_table = 1};
            if ((st = config_prepare(ctx, c)) != PBDR_OK)
                return fail(ctx, st);
        }
        printf("\n%s (%d^3, %.1f MB sparse vs %.1f MB dense), %d spp:\n", o.cloud, cfg[first].grid_res,
               (double)cfg[first].grid_bytes / 1048576.0, (double)cfg[first].dense_bytes / 1048576.0, o.cloud_spp);
        if ((st = measure(ctx, cfg, first, ncfg, o.cloud_spp, o.repeat, o.max_frame_s)) != PBDR_OK)
            return fail(ctx, st);
        printf("%s: medians of %d paired rounds (bar: Mitsuba 3 LLVM 0.77 s, goal 0.385 s)\n", o.cloud, o.repeat);
        print_header();
        for (int i = first; i < ncfg; i++)
            print_row(&cfg[i]);
    }

    if (o.csv && !write_csv(o.csv, cfg, ncfg, commit, cores, cpu, ctx->threads, command)) {
        fprintf(stderr, "bench-volume: error: cannot write %s\n", o.csv);
        return 1;
    }
    printf("\npeak RSS %.1f MB\n", peak_rss_mb());

    for (int i = 0; i < ncfg; i++)
        majorant_grid_free(&cfg[i].majorants);
    for (int i = 0; i < nowned; i++) {
        owned[i].m->sigma_t_grid = owned[i].placeholder;
        pbdr_scene_release(owned[i].scene);
        grid_free(owned[i].sparse);
        free(owned[i].sparse);
    }
    for (int k = 0; k < 3; k++)
        pbdr_scene_release(clouds[k]);
    for (int i = 0; i < ncfg; i++)
        if (!cfg[i].bench)
            free((char *)cfg[i].scene);
    unlink(vol);
    pbdr_context_release(ctx);
    return 0;
}

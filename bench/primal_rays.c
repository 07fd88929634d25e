/* bench-primal: the path tracer's ray throughput against Embree's bare
 * traversal of the same rays.
 *
 *   bench-primal SCENE.xml [--spp N] [--threads T] [-D name=value]... [--repeat R]
 *                [--max-rays M] [--csv FILE]
 *
 * 1. Renders the scene R times with pbdr_render and takes the median wall
 *    time; peak RSS is read here, before anything below allocates.
 * 2. Re-walks the same paths single-threaded (same seeds, same camera
 *    sampling as render_tile) with a ray log attached, recording every
 *    closest-hit and occlusion query. When the render made more than M rays
 *    (default 30M), only every S-th pixel in x and in y is recorded, with all
 *    its samples, S the smallest stride that fits.
 * 3. Re-traces the recorded rays through the scene's Embree BVH with no
 *    shading, on the same thread count: one ray at a time (the headline),
 *    closest-hit only, occlusion only, and as 4/8/16-wide packets of
 *    consecutive rays of one kind. This runs in R rounds of one render then
 *    every variant; a ratio is the median over rounds of that round's render
 *    rays/s over the variant's, so a noisy neighbour slows both sides of it.
 *
 * pbdr rays/s divided by bare rays/s is the fraction of the render's time
 * that is Embree traversal: 1 would mean shading, sampling and film cost
 * nothing. */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/resource.h>
#include <time.h>
#include <unistd.h>

#include "core/parallel.h"
#include "core/rng.h"
#include "bench_util.h"
#include "pbdr.h"
#include "transport/camera.h"
#include "transport/path.h"
#include "transport/render.h"
#include "transport/scene.h"

#define MAX_DEFINES 256
#define RETRACE_CHUNK 4096 /* rays per parallel_for item */
#define MAX_PACKET 16

typedef struct bench_options {
    const char *scene;
    const char *csv;
    int spp;       /* 0 = the scene's */
    int threads;   /* 0 = all cores */
    int repeat;
    size_t max_rays;
    pbdr_define defines[MAX_DEFINES];
    size_t define_count;
} bench_options;

/* ------------------------------------------------------------------ render */

/* One pbdr_render of the scene's sensor 0; the image is thrown away. */
static pbdr_status render_once(pbdr_context *ctx, pbdr_scene *scene, int spp, pbdr_render_stats *stats)
{
    pbdr_render_options ropt;
    pbdr_render_options_init(&ropt);
    ropt.spp = spp;
    pbdr_image *img = NULL;
    pbdr_status st = pbdr_render(ctx, scene, &ropt, &img, stats);
    pbdr_image_release(img);
    return st;
}

/* ------------------------------------------------------------ ray recording */

typedef struct record_result {
    int stride;             /* every stride-th pixel in x and y */
    size_t pixels;
    uint64_t walker_rays;   /* what the walker counted for those pixels */
    size_t closest, shadow;
    double seconds;
} record_result;

/* Grows the log so that one more path always fits (a path makes at most two
 * queries per bounce); unbounded paths get a generous margin and the caller
 * checks the walker's own count against the log afterwards. */
static int ray_log_reserve(ray_log *log, size_t room)
{
    if (log->capacity - log->count >= room)
        return 1;
    size_t cap = log->capacity + log->capacity / 2 + room;
    float *rays = realloc(log->rays, cap * 8 * sizeof *rays);
    if (!rays)
        return 0;
    log->rays = rays;
    uint8_t *shadow = realloc(log->is_shadow, cap);
    if (!shadow)
        return 0;
    log->is_shadow = shadow;
    log->capacity = cap;
    return 1;
}

/* The renderer's paths for a pixel subset, exactly as render_tile makes
 * them: tiles in order, the same per-path generator and film position. */
static pbdr_status record_rays(pbdr_context *ctx, const pbdr_scene *sc, int spp, uint64_t expected_rays,
                               size_t max_rays, ray_log *log, record_result *out)
{
    const sensor *s = &sc->sensors[0];
    film_layout lay;
    film_layout_init(s, &lay);
    int stride = 1;
    while ((double)expected_rays / ((double)stride * stride) > (double)max_rays)
        stride++;
    int max_depth = sc->integrator.max_depth;
    size_t room = max_depth > 0 ? 2 * (size_t)max_depth + 2 : 4096;
    size_t expected = (size_t)((double)expected_rays / ((double)stride * stride) * 1.05) + room;
    memset(log, 0, sizeof *log);
    if (!ray_log_reserve(log, expected))
        return pbdr_fail(ctx, PBDR_ERROR_OUT_OF_MEMORY, "ray log of %zu rays: out of memory", expected);

    path_counters cnt = {.log = log};
    size_t pixels = 0;
    double t0 = now_seconds();
    size_t tiles = (size_t)lay.tiles_x * lay.tiles_y;
    for (size_t t = 0; t < tiles; t++) {
        int x0, y0, x1, y1;
        film_tile_bounds(&lay, t, &x0, &y0, &x1, &y1);
        for (int py = y0; py < y1; py++) {
            if ((py - lay.sample_y0) % stride)
                continue;
            for (int px = x0; px < x1; px++) {
                if ((px - lay.sample_x0) % stride)
                    continue;
                pixels++;
                uint64_t pixel = film_pixel_index(s, px, py);
                for (int k = 0; k < spp; k++) {
                    if (!ray_log_reserve(log, room))
                        return pbdr_fail(ctx, PBDR_ERROR_OUT_OF_MEMORY, "ray log: out of memory");
                    rng r = rng_for_path(s->seed, pixel, (uint64_t)k);
                    float fx = film_sample_position(px, rng_next(&r)), fy = film_sample_position(py, rng_next(&r));
                    camera_ray cr = camera_generate_ray(s, fx, fy);
                    path_trace(sc, cr.o, cr.d, cr.tmin, cr.tmax, &r, &cnt);
                }
            }
        }
    }
    out->seconds = now_seconds() - t0;
    out->stride = stride;
    out->pixels = pixels;
    out->walker_rays = cnt.rays + cnt.shadow_rays;
    out->shadow = 0;
    for (size_t i = 0; i < log->count; i++)
        out->shadow += log->is_shadow[i];
    out->closest = log->count - out->shadow;
    if (out->walker_rays != log->count)
        return pbdr_fail(ctx, PBDR_ERROR_INTERNAL, "ray log holds %zu rays, the walker made %llu",
                         log->count, (unsigned long long)out->walker_rays);
    return PBDR_OK;
}

/* --------------------------------------------------------------- re-tracing */

typedef enum retrace_mode {
    RETRACE_SINGLE,        /* rtcIntersect1 + rtcOccluded1, in recorded order */
    RETRACE_CLOSEST_ONLY,  /* rtcIntersect1 on the closest-hit rays */
    RETRACE_SHADOW_ONLY,   /* rtcOccluded1 on the shadow rays */
    RETRACE_PACKET         /* rtcIntersectN / rtcOccludedN, N = width */
} retrace_mode;

typedef struct retrace_tally {
    _Alignas(64) uint64_t hits, occluded;
} retrace_tally;

typedef struct retrace_job {
    RTCScene rtc;
    const ray_log *log;
    retrace_mode mode;
    int width;
    retrace_tally *tally; /* per thread */
} retrace_job;

/* A packet viewed as Embree's SoA layout: field f of lane i at soa[f * N + i].
 * RTCRayN is the first 12 fields of RTCRayHitN, so one buffer serves both. */
enum { F_ORG_X, F_ORG_Y, F_ORG_Z, F_TNEAR, F_DIR_X, F_DIR_Y, F_DIR_Z, F_TIME, F_TFAR, F_MASK, F_ID,
       F_FLAGS, F_NG_X, F_NG_Y, F_NG_Z, F_U, F_V, F_PRIM, F_GEOM, F_INST };
_Static_assert(sizeof(struct RTCRayHit8) * 2 == sizeof(struct RTCRayHit16)
               && sizeof(struct RTCRayHit4) * 2 == sizeof(struct RTCRayHit8), "dense SoA packets");

typedef struct ray_packet {
    _Alignas(64) float soa[sizeof(struct RTCRayHit16) / sizeof(float)];
    int valid[MAX_PACKET];
    int fill;
} ray_packet;

static void packet_add(ray_packet *p, int n, const float *ray)
{
    int i = p->fill++;
    float *f = p->soa;
    for (int k = 0; k < 3; k++) {
        f[(F_ORG_X + k) * n + i] = ray[k];
        f[(F_DIR_X + k) * n + i] = ray[3 + k];
    }
    f[F_TNEAR * n + i] = ray[6];
    f[F_TFAR * n + i] = ray[7];
    f[F_TIME * n + i] = 0.f;
    unsigned *u = (unsigned *)f;
    u[F_MASK * n + i] = 0xffffffffu;
    u[F_ID * n + i] = 0;
    u[F_FLAGS * n + i] = 0;
    u[F_GEOM * n + i] = RTC_INVALID_GEOMETRY_ID;
    u[F_INST * n + i] = RTC_INVALID_GEOMETRY_ID;
}

static void packet_flush(const retrace_job *job, ray_packet *p, int shadow, retrace_tally *t)
{
    int n = job->width;
    if (p->fill == 0)
        return;
    for (int i = 0; i < n; i++)
        p->valid[i] = i < p->fill ? -1 : 0;
    struct RTCIntersectContext ictx;
    rtcInitIntersectContext(&ictx);
    if (shadow) {
        switch (n) {
        case 4: rtcOccluded4(p->valid, job->rtc, &ictx, (struct RTCRay4 *)p->soa); break;
        case 8: rtcOccluded8(p->valid, job->rtc, &ictx, (struct RTCRay8 *)p->soa); break;
        default: rtcOccluded16(p->valid, job->rtc, &ictx, (struct RTCRay16 *)p->soa); break;
        }
        for (int i = 0; i < p->fill; i++)
            t->occluded += p->soa[F_TFAR * n + i] < 0.f;
    } else {
        switch (n) {
        case 4: rtcIntersect4(p->valid, job->rtc, &ictx, (struct RTCRayHit4 *)p->soa); break;
        case 8: rtcIntersect8(p->valid, job->rtc, &ictx, (struct RTCRayHit8 *)p->soa); break;
        default: rtcIntersect16(p->valid, job->rtc, &ictx, (struct RTCRayHit16 *)p->soa); break;
        }
        const unsigned *u = (const unsigned *)p->soa;
        for (int i = 0; i < p->fill; i++)
            t->hits += u[F_GEOM * n + i] != RTC_INVALID_GEOMETRY_ID;
    }
    p->fill = 0;
}

/* Packets of consecutive recorded rays of one kind within the chunk. */
static void retrace_chunk_packets(const retrace_job *job, size_t first, size_t last, retrace_tally *t)
{
    static _Thread_local ray_packet packets[2]; /* closest, shadow; 64-byte aligned */
    int n = job->width;
    packets[0].fill = packets[1].fill = 0;
    for (size_t i = first; i < last; i++) {
        int shadow = job->log->is_shadow[i];
        ray_packet *p = &packets[shadow];
        packet_add(p, n, job->log->rays + 8 * i);
        if (p->fill == n)
            packet_flush(job, p, shadow, t);
    }
    packet_flush(job, &packets[0], 0, t);
    packet_flush(job, &packets[1], 1, t);
}

/* One query per ray, set up as scene_intersect / scene_occluded do. */
static void retrace_chunk_single(const retrace_job *job, size_t first, size_t last, retrace_tally *t)
{
    struct RTCIntersectContext ictx;
    rtcInitIntersectContext(&ictx);
    for (size_t i = first; i < last; i++) {
        int shadow = job->log->is_shadow[i];
        if ((job->mode == RETRACE_CLOSEST_ONLY && shadow) || (job->mode == RETRACE_SHADOW_ONLY && !shadow))
            continue;
        const float *ray = job->log->rays + 8 * i;
        struct RTCRayHit rh;
        rh.ray.org_x = ray[0], rh.ray.org_y = ray[1], rh.ray.org_z = ray[2];
        rh.ray.dir_x = ray[3], rh.ray.dir_y = ray[4], rh.ray.dir_z = ray[5];
        rh.ray.tnear = ray[6];
        rh.ray.tfar = ray[7];
        rh.ray.time = 0.f;
        rh.ray.mask = 0xffffffffu;
        rh.ray.id = 0;
        rh.ray.flags = 0;
        if (shadow) {
            rtcOccluded1(job->rtc, &ictx, &rh.ray);
            t->occluded += rh.ray.tfar < 0.f;
        } else {
            rh.hit.geomID = RTC_INVALID_GEOMETRY_ID;
            rh.hit.instID[0] = RTC_INVALID_GEOMETRY_ID;
            rtcIntersect1(job->rtc, &ictx, &rh);
            t->hits += rh.hit.geomID != RTC_INVALID_GEOMETRY_ID;
        }
    }
}

static void retrace_chunk(void *user, size_t chunk, int thread)
{
    const retrace_job *job = user;
    size_t first = chunk * RETRACE_CHUNK, last = first + RETRACE_CHUNK;
    if (last > job->log->count)
        last = job->log->count;
    if (job->mode == RETRACE_PACKET)
        retrace_chunk_packets(job, first, last, &job->tally[thread]);
    else
        retrace_chunk_single(job, first, last, &job->tally[thread]);
}

/* Wall time of one multi-threaded pass over the whole log. */
static pbdr_status retrace_once(pbdr_context *ctx, retrace_job *job, int threads, double *seconds)
{
    memset(job->tally, 0, (size_t)threads * sizeof *job->tally);
    size_t chunks = (job->log->count + RETRACE_CHUNK - 1) / RETRACE_CHUNK;
    double t0 = now_seconds();
    pbdr_status st = parallel_for(ctx, threads, chunks, retrace_chunk, job);
    *seconds = now_seconds() - t0;
    return st;
}

/* -------------------------------------------------------------------- main */

static void usage(FILE *f)
{
    fprintf(f, "usage: bench-primal SCENE.xml [--spp N] [--threads T] [-D name=value]... [--repeat R]\n"
               "                    [--max-rays M] [--csv FILE]\n");
}

static int parse_args(int argc, char **argv, bench_options *o)
{
    memset(o, 0, sizeof *o);
    o->repeat = 5;
    o->max_rays = 30000000;
    for (int i = 1; i < argc; i++) {
        const char *a = argv[i], *val = i + 1 < argc ? argv[i + 1] : NULL;
        if (strcmp(a, "-h") == 0 || strcmp(a, "--help") == 0) {
            usage(stdout);
            exit(0);
        } else if (strcmp(a, "--spp") == 0 || strcmp(a, "--threads") == 0 || strcmp(a, "--repeat") == 0
                   || strcmp(a, "--max-rays") == 0) {
            char *end = NULL;
            long long v = val ? strtoll(val, &end, 10) : -1;
            if (!val || *end || v < (strcmp(a, "--spp") && strcmp(a, "--threads") ? 1 : 0) || v > (1ll << 40)) {
                fprintf(stderr, "bench-primal: error: %s needs a number\n", a);
                return 0;
            }
            if (a[2] == 's')
                o->spp = (int)v;
            else if (a[2] == 't')
                o->threads = (int)v;
            else if (a[2] == 'r')
                o->repeat = (int)v;
            else
                o->max_rays = (size_t)v;
            i++;
        } else if (strcmp(a, "--csv") == 0 && val) {
            o->csv = val;
            i++;
        } else if (strncmp(a, "-D", 2) == 0) {
            const char *def = a[2] ? a + 2 : val;
            if (!a[2])
                i++;
            const char *eq = def ? strchr(def, '=') : NULL;
            if (!eq || eq == def || o->define_count == MAX_DEFINES) {
                fprintf(stderr, "bench-primal: error: -D needs name=value\n");
                return 0;
            }
            o->defines[o->define_count].name = strndup(def, (size_t)(eq - def));
            o->defines[o->define_count].value = eq + 1;
            o->define_count++;
        } else if (a[0] != '-' && !o->scene) {
            o->scene = a;
        } else {
            fprintf(stderr, "bench-primal: error: unexpected argument '%s'\n", a);
            usage(stderr);
            return 0;
        }
    }
    if (!o->scene) {
        usage(stderr);
        return 0;
    }
    return 1;
}

static int fail(pbdr_context *ctx, pbdr_status st)
{
    const char *msg = pbdr_last_error(ctx);
    fprintf(stderr, "bench-primal: error: %s\n", msg && *msg ? msg : pbdr_status_string(st));
    return 1;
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
        fprintf(stderr, "bench-primal: error: cannot create a context\n");
        return 1;
    }
    pbdr_scene_options sopt;
    pbdr_scene_options_init(&sopt);
    sopt.defines = o.defines;
    sopt.define_count = o.define_count;
    pbdr_scene *scene = NULL;
    pbdr_status st = pbdr_scene_load_file(ctx, o.scene, &sopt, &scene);
    if (st != PBDR_OK)
        return fail(ctx, st);
    const pbdr_scene *sc = scene; /* the opaque handle is the internal scene */
    const sensor *s = &sc->sensors[0];
    int spp = o.spp > 0 ? o.spp : s->spp;
    int threads = ctx->threads;

    char commit[64], cpu[256], command[4096];
    git_commit(commit, sizeof commit);
    cpu_model(cpu, sizeof cpu);
    long cores = sysconf(_SC_NPROCESSORS_ONLN);
    size_t used = 0;
    for (int i = 0; i < argc && used + 2 < sizeof command; i++)
        used += (size_t)snprintf(command + used, sizeof command - used, "%s%s", i ? " " : "", argv[i]);
    if (used >= sizeof command)
        used = sizeof command - 1;

    printf("bench-primal %s: %dx%d, %d spp, max_depth %d, %d threads; commit %s; %s (%ld cores)\n", o.scene,
           s->crop_w, s->crop_h, spp, sc->integrator.max_depth, threads, commit, cpu, cores);

    /* (a) The render alone, so peak RSS is the renderer's. R more renders
     * are interleaved with the re-traces below, and each round's ratio uses
     * its own render: load from other processes on a shared machine then
     * moves both sides of a ratio together. */
    int repeat = o.repeat;
    double *render_s = calloc(2 * (size_t)repeat, sizeof *render_s);
    if (!render_s)
        return fail(ctx, PBDR_ERROR_OUT_OF_MEMORY);
    pbdr_render_stats stats = {.size = sizeof stats};
    for (int i = 0; i < repeat; i++) {
        if ((st = render_once(ctx, scene, o.spp, &stats)) != PBDR_OK)
            return fail(ctx, st);
        render_s[i] = stats.seconds;
    }
    double rss_mb = peak_rss_mb();
    uint64_t samples = stats.samples, rays = stats.rays;
    {
        /* The second half of render_s is scratch until the rounds fill it. */
        memcpy(render_s + repeat, render_s, (size_t)repeat * sizeof *render_s);
        double t = median(render_s + repeat, repeat);
        printf("render   pbdr_render, median of %d: %.3f s, %.3g samples/s, %.3g rays/s (%.2f rays/sample), "
               "peak RSS %.1f MB\n",
               repeat, t, (double)samples / t, (double)rays / t, (double)rays / (double)samples, rss_mb);
        fflush(stdout);
    }

    /* (b) The same paths, recorded. */
    ray_log log = {0};
    record_result rec = {0};
    st = record_rays(ctx, sc, spp, rays, o.max_rays, &log, &rec);
    if (st != PBDR_OK)
        return fail(ctx, st);
    if (rec.stride == 1)
        printf("record   all %zu pixels x %d spp: %zu rays (%zu closest, %zu shadow; the render made %llu), "
               "%.2f s on 1 thread\n",
               rec.pixels, spp, log.count, rec.closest, rec.shadow, (unsigned long long)rays, rec.seconds);
    else
        printf("record   every %d-th pixel in x and y (%zu pixels) x %d spp: %zu rays (%zu closest, %zu shadow; "
               "%.1f%% of the render's %llu), %.2f s on 1 thread\n",
               rec.stride, rec.pixels, spp, log.count, rec.closest, rec.shadow,
               100.0 * (double)log.count / (double)rays, (unsigned long long)rays, rec.seconds);

    /* (c) Bare Embree on the recorded rays, R rounds of (render, every variant). */
    static const struct { retrace_mode mode; int width; const char *name, *bench; } variants[] = {
        {RETRACE_SINGLE, 1, "rtcIntersect1 + rtcOccluded1", "primal"},
        {RETRACE_CLOSEST_ONLY, 1, "rtcIntersect1 only", "embree_intersect1"},
        {RETRACE_SHADOW_ONLY, 1, "rtcOccluded1 only", "embree_occluded1"},
        {RETRACE_PACKET, 4, "rtcIntersect4 + rtcOccluded4", "embree_packet4"},
        {RETRACE_PACKET, 8, "rtcIntersect8 + rtcOccluded8", "embree_packet8"},
        {RETRACE_PACKET, 16, "rtcIntersect16 + rtcOccluded16", "embree_packet16"},
    };
    enum { VARIANTS = sizeof variants / sizeof variants[0] };
    retrace_job jobs[VARIANTS];
    size_t variant_rays[VARIANTS];
    double *times = calloc((size_t)VARIANTS * repeat, sizeof *times);
    double *ratios = calloc((size_t)VARIANTS * repeat, sizeof *ratios);
    if (!times || !ratios)
        return fail(ctx, PBDR_ERROR_OUT_OF_MEMORY);
    for (int v = 0; v < VARIANTS; v++) {
        jobs[v] = (retrace_job){sc->rtc, &log, variants[v].mode, variants[v].width, NULL};
        jobs[v].tally = aligned_alloc(64, (size_t)threads * sizeof *jobs[v].tally);
        if (!jobs[v].tally)
            return fail(ctx, PBDR_ERROR_OUT_OF_MEMORY);
        variant_rays[v] = variants[v].mode == RETRACE_CLOSEST_ONLY ? rec.closest
                        : variants[v].mode == RETRACE_SHADOW_ONLY  ? rec.shadow
                                                                   : log.count;
    }
    for (int r = 0; r < repeat; r++) {
        if ((st = render_once(ctx, scene, o.spp, &stats)) != PBDR_OK)
            return fail(ctx, st);
        render_s[repeat + r] = stats.seconds;
        for (int v = 0; v < VARIANTS; v++) {
            double *t = &times[v * repeat + r];
            if ((st = retrace_once(ctx, &jobs[v], threads, t)) != PBDR_OK)
                return fail(ctx, st);
            /* (render rays / render time) / (variant rays / variant time) */
            ratios[v * repeat + r] = (double)rays * *t / (stats.seconds * (double)variant_rays[v]);
        }
    }
    double wall_s = median(render_s, 2 * repeat);
    double pbdr_rays_per_s = (double)rays / wall_s;
    double rate[VARIANTS], ratio[VARIANTS];
    printf("retrace  %d threads, no shading; medians of %d rounds, each one render then every variant;\n"
           "         ratio = median over rounds of (that round's pbdr rays/s) / (variant rays/s):\n",
           threads, repeat);
    printf("  %-30s %10s %9s %11s %8s %10s %s\n", "", "rays", "time s", "rays/s", "ratio", "hits", "occluded");
    for (int v = 0; v < VARIANTS; v++) {
        double t = median(&times[v * repeat], repeat);
        rate[v] = (double)variant_rays[v] / t;
        ratio[v] = median(&ratios[v * repeat], repeat);
        uint64_t hits = 0, occluded = 0;
        for (int i = 0; i < threads; i++) {
            hits += jobs[v].tally[i].hits;
            occluded += jobs[v].tally[i].occluded;
        }
        char native[32] = "";
        if (variants[v].width > 1) {
            int prop = variants[v].width == 4 ? RTC_DEVICE_PROPERTY_NATIVE_RAY4_SUPPORTED
                     : variants[v].width == 8 ? RTC_DEVICE_PROPERTY_NATIVE_RAY8_SUPPORTED
                                              : RTC_DEVICE_PROPERTY_NATIVE_RAY16_SUPPORTED;
            snprintf(native, sizeof native, " (%s)",
                     rtcGetDeviceProperty(sc->device, (enum RTCDeviceProperty)prop) ? "native" : "emulated");
        }
        printf("  %-30s %10zu %9.3f %11.3g %8.3f %10llu %llu%s\n", variants[v].name, variant_rays[v], t, rate[v],
               ratio[v], (unsigned long long)hits, (unsigned long long)occluded, native);
        free(jobs[v].tally);
    }
    printf("render   pbdr_render, median of all %d: %.3f s, %.3g samples/s, %.3g rays/s\n", 2 * repeat, wall_s,
           (double)samples / wall_s, pbdr_rays_per_s);
    printf("headline pbdr rays/s / bare Embree rays/s = %.3f (paired; aim >= 0.6)\n", ratio[0]);

    if (o.csv) {
        FILE *f = fopen(o.csv, "a");
        if (!f) {
            fprintf(stderr, "bench-primal: error: cannot open %s\n", o.csv);
            return 1;
        }
        fseek(f, 0, SEEK_END);
        if (ftell(f) == 0)
            fprintf(f, "bench,scene,commit,machine_cores,cpu_model,threads,spp,width,height,max_depth,"
                       "wall_s_median,samples_per_s,rays_per_s,bare_rays_per_s,ratio,peak_rss_mb,command\n");
        for (int v = 0; v < VARIANTS; v++) {
            /* Every row carries the render's figures; wall_s_median is the render's. */
            fprintf(f, "%s,%s,%s,%ld,%s,%d,%d,%d,%d,%d,%.4f,%.4g,%.4g,%.4g,%.4f,%.1f,", variants[v].bench, o.scene,
                    commit, cores, cpu, threads, spp, s->crop_w, s->crop_h, sc->integrator.max_depth, wall_s,
                    (double)samples / wall_s, pbdr_rays_per_s, rate[v], ratio[v], rss_mb);
            csv_quoted(f, command);
            fputc('\n', f);
        }
        fclose(f);
    }

    free(times);
    free(ratios);
    free(render_s);
    free(log.rays);
    free(log.is_shadow);
    pbdr_scene_release(scene);
    pbdr_context_release(ctx);
    for (size_t i = 0; i < o.define_count; i++)
        free((char *)o.defines[i].name);
    return 0;
}

/* The path walker: unidirectional path tracing with next-event estimation and
 * MIS, following Mitsuba 3's `path`, `volpath` and `direct` integrators
 * (max_depth, rr_depth, hide_emitters; direct's two sample counts). Every random number comes from the path's own
 * generator, so a path is a pure function of its seed and can be replayed.
 *
 * The primal renderer and the adjoint integrators run this same walker
 * (DESIGN.md, "one walker"): the adjoint passes a path_events listener that
 * is told about every factor the path's estimate is built from, in order;
 * the primal passes NULL, and that instance compiles without the calls. */
#ifndef PBDR_TRANSPORT_PATH_H
#define PBDR_TRANSPORT_PATH_H

#include <stdint.h>

#include "core/rng.h"
#include "scene.h"

/* A log of the ray queries a walk makes (for bench/: re-tracing the same
 * rays through bare Embree). */
typedef struct ray_log {
    float *rays;        /* 8 floats per ray: o, d, tmin, tmax */
    uint8_t *is_shadow; /* 1 for occlusion queries */
    size_t count, capacity;
} ray_log;

typedef struct path_counters {
    uint64_t rays;      /* closest-hit queries */
    uint64_t shadow_rays;
    ray_log *log;       /* NULL except when benchmarking */
    uint64_t null_collisions; /* delta-tracking null collisions on real-scattering flights */
} path_counters;

/* Where a walk stands: the next ray and the state MIS and Russian roulette
 * need. A camera ray is one such state; the adjoint's radiative
 * backpropagation starts independent walks from states in mid-path. */
typedef struct path_state {
    vec3 o, d;
    float tmin, tmax;
    const medium *m;   /* the medium the ray travels in */
    vec3 beta;         /* path throughput so far */
    float eta;         /* relative IOR crossed so far (for Russian roulette) */
    int depth;         /* real scattering events so far (Mitsuba's depth) */
    float prev_pdf;    /* solid-angle density of the direction taken */
    int prev_delta;    /* that direction came from a Dirac lobe (no MIS) */
    vec3 prev_p;       /* the last real scattering vertex */
} path_state;

/* The state of a camera ray starting in medium m (the sensor's). */
path_state path_state_camera(const medium *m, vec3 o, vec3 d, float tmin, float tmax);

/* A next-event estimate as it entered the path's radiance: C = contrib. */
typedef struct nee_record {
    vec3 contrib;            /* what was added to the radiance */
    float mis;               /* the MIS weight contrib includes (1 for delta lights) */
    emitter_sample es;       /* the light sample (emitter, le, uv, factor) */
    vec3 dC_dLe;             /* contrib = dC_dLe * es.le, per channel */
    const surface_hit *hit;  /* the surface vertex, or NULL at a medium vertex */
    const bsdf *b;
    vec3 wi, wo;             /* local directions at the surface vertex */
    vec3 dC_df;              /* contrib = dC_df * bsdf_eval(wi, wo), per channel */
    /* The shadow path, for transmittance derivatives (path_shadow_replay). */
    const medium *shadow_m;
    vec3 shadow_o, shadow_d;
    float shadow_dist;
    rng shadow_rng;          /* the generator's state before the shadow ray */
} nee_record;

typedef struct path_events {
    void *user;
    /* Emission met by the path: radiance weight * le was added (surface
     * emitter: hit != NULL; environment: hit NULL, d the ray direction). */
    void (*emission)(void *user, const emitter *e, const surface_hit *hit, vec3 d, vec3 weight, vec3 le);
    void (*nee)(void *user, const nee_record *rec);
    /* The BSDF at hit scattered wi into bs->wo; everything the path gathers
     * from now on carries the factor bs->weight. `next` is the state the
     * walk continues from. Also called when `volpath` passes through the
     * null component of a surface that has other lobes (a `mask`): that
     * sample (bs->delta = BSDF_SAMPLE_NULL) counts no bounce. */
    void (*bsdf_sampled)(void *user, const bsdf *b, const surface_hit *hit, vec3 wi, const bsdf_sample *bs,
                         const path_state *next);
    /* Free-flight factors inside a medium (see medium_events). Listeners that
     * need the walk's state (radiative backpropagation) keep a pointer to the
     * path_state they passed to path_walk: the walker updates it in place,
     * throughput included, before each event. */
    const medium_events *flight;
    /* The ray from st->o along st->d ended at a surface (hit) or left the
     * scene (hit NULL), before anything is gathered there; not called when
     * a medium interaction ended it first. The moving-geometry derivatives
     * (adjoint/moving.c) follow each path vertex from here. */
    void (*segment_end)(void *user, const surface_hit *hit, const path_state *st);
    /* A ray through a medium (st->m, volpath) is about to take its free
     * flight from st->o + st->tmin st->d, towards hit (NULL: up to
     * st->tmax), with throughput st->beta: the boundary terms of light
     * shafts integrate along it (adjoint/boundary.c). */
    void (*medium_segment)(void *user, const surface_hit *hit, const path_state *st);
} path_events;

/* The medium a ray leaving hit along dir travels in (Mitsuba's
 * target_medium): the interior or exterior one of a medium transition,
 * else current. */
const medium *path_medium_after(const surface_hit *hit, vec3 dir, const medium *current);

/* Walks a path from st (updated as it goes); returns its radiance estimate.
 * *valid (may be NULL) receives Mitsuba's alpha: whether the path met
 * anything (a surface, a medium interaction, or a visible environment). */
vec3 path_walk(const pbdr_scene *sc, path_state *st, rng *r, path_counters *count, const path_events *ev,
               int *valid);

/* The radiance scattered at p inside st->m towards -st->d (st: the walk's
 * state at a real collision, its throughput already weighted and its depth
 * counting the collision): a next-event estimate plus a phase-sampled walk.
 * For radiative backpropagation's independent estimates. */
vec3 path_scatter_estimate(const pbdr_scene *sc, path_state *st, vec3 p, rng *r, path_counters *count);

/* The transmittance from o along d over dist (INFINITY: to the end), starting
 * in medium m, as a shadow ray of next-event estimation sees it: 0 behind an
 * opaque surface; for `volpath`, through media and times the null
 * transmission of each surface it meets (Mitsuba's eval_null_transmission:
 * 1 for `null`, 1 - opacity for a `mask`, (1 - r) T for a thin dielectric).
 * `path` lets no shadow ray through any surface, as Mitsuba's `path` does. */
vec3 path_transmittance(const pbdr_scene *sc, const medium *m, vec3 o, vec3 d, float dist, rng *r,
                        path_counters *count);
/* What the replay of a shadow path reports: the factors of the media it
 * crosses (media), and each surface it passes through the null component of
 * (`volpath`: a mask's transparent part, a thin dielectric's pass-through;
 * not the `null` BSDF, which has no parameters), whose null transmission
 * `pass` (bsdf_null_transmission along -wi, wi local) multiplied the
 * transmittance. */
typedef struct shadow_events {
    void *user;
    const medium_events *media;
    void (*null_surface)(void *user, const bsdf *b, const surface_hit *hit, vec3 wi, vec3 pass);
    /* The ray passed from medium `before` into `after` at hit (a medium
     * transition it went through; volpath). */
    void (*crossing)(void *user, const surface_hit *hit, const medium *before, const medium *after);
} shadow_events;

/* path_transmittance, telling ev about every factor and crossing. */
vec3 path_transmittance_events(const pbdr_scene *sc, const medium *m, vec3 o, vec3 d, float dist, rng *r,
                               path_counters *count, const shadow_events *ev);

/* Replays the shadow path of a next-event estimate with the generator state
 * it had, telling ev about every factor of its transmittance. */
void path_shadow_replay(const pbdr_scene *sc, const nee_record *rec, const shadow_events *ev);

/* Radiance arriving at o along d (from the camera), between tmin and tmax
 * for the first segment (the sensor's clip planes), starting in medium m. */
vec3 path_trace_in(const pbdr_scene *sc, const medium *m, vec3 o, vec3 d, float tmin, float tmax, rng *r,
                   path_counters *count, int *valid);

/* path_trace_in from outside any medium. */
vec3 path_trace(const pbdr_scene *sc, vec3 o, vec3 d, float tmin, float tmax, rng *r,
                path_counters *count);

#endif

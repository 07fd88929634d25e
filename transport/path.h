/* The path walker: unidirectional path tracing with next-event estimation and
 * MIS, following Mitsuba 3's `path` integrator (max_depth, rr_depth,
 * hide_emitters). Every random number comes from the path's own generator, so
 * a path is a pure function of its seed and can be replayed. */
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

/* Radiance arriving at o along d (from the camera), traced between tmin and
 * tmax for the first segment (the sensor's clip planes), starting in medium
 * m (the sensor's; ignored by the `path` integrator). *valid (may be NULL)
 * receives Mitsuba's alpha: whether the path met anything (a surface, a
 * medium interaction, or a visible environment). */
vec3 path_trace_in(const pbdr_scene *sc, const medium *m, vec3 o, vec3 d, float tmin, float tmax, rng *r,
                   path_counters *count, int *valid);

/* path_trace_in from outside any medium. */
vec3 path_trace(const pbdr_scene *sc, vec3 o, vec3 d, float tmin, float tmax, rng *r,
                path_counters *count);

#endif

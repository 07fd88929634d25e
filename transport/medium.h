/* Participating media: homogeneous (constant extinction, the albedo
 * constant or a grid, as Mitsuba's) and grid-based heterogeneous media with
 * isotropic or Henyey-Greenstein phase functions, free-flight sampling by
 * delta tracking against a majorant grid, and transmittance by ratio tracking.
 *
 * RGB extinction that differs per channel is handled without bias by
 * spectral MIS (the balance heuristic over the three channels' free-flight
 * densities, Miller et al. 2019) for homogeneous media, and by spectral
 * tracking with a common majorant (Kutz et al. 2017) for grids. */
#ifndef PBDR_TRANSPORT_MEDIUM_H
#define PBDR_TRANSPORT_MEDIUM_H

#include "core/rng.h"
#include "core/vecmath.h"
#include "media/grid.h"

typedef struct bsdf bsdf;
typedef struct surface_hit surface_hit;

typedef enum phase_type { PHASE_ISOTROPIC, PHASE_HG } phase_type;

typedef struct phase_function {
    phase_type type;
    float g; /* HG asymmetry: > 0 scatters forward */
} phase_function;

typedef enum medium_type { MEDIUM_HOMOGENEOUS, MEDIUM_HETEROGENEOUS } medium_type;

typedef struct medium {
    medium_type type;
    char *id;
    float scale;               /* multiplies sigma_t (Mitsuba's `scale`) */
    vec3 sigma_t;              /* HOMOGENEOUS: extinction (before scale) */
    vec3 albedo;               /* constant albedo (when albedo_grid is NULL) */
    grid *sigma_t_grid;        /* HETEROGENEOUS: extinction (before scale); owned */
    grid *albedo_grid;         /* optional; owned */
    majorant_grid majorants;   /* of scale * sigma_t_grid */
    int majorant_cell;         /* voxels per majorant cell side (0: one global majorant) */
    float majorant_factor;     /* safety factor on the majorants (Mitsuba: 1.01) */
    phase_function phase;
    int sample_emitters;
    int has_spectral_extinction;
    uint64_t version;          /* bumped when sigma_t, albedo or scale change */
    uint64_t majorant_version; /* sigma_t_grid->version + version when majorants were built */
    int majorants_frozen;      /* keep the majorants as built (finite differences) */
    float *grad_sigma_t;       /* gradients when enabled: homogeneous sigma_t value (rgb) */
    float *grad_albedo;        /* constant albedo (rgb) */
    float *grad_scale;
} medium;

/* Listeners for the factors free-flight sampling and transmittance
 * estimation multiply a path's estimate by (the adjoint integrators). All
 * callbacks may be NULL. */
typedef struct medium_events {
    void *user;
    /* Delta tracking met a null collision at p: what follows carries
     * (mu - sigma_t) / (mu (1 - P)). */
    void (*null_collision)(void *user, const medium *m, vec3 p, vec3 sigma_t, float mu, vec3 o, vec3 d, float t);
    /* A real collision at p = o + t d: what follows carries sigma_s / (mu P)
     * (grids) or sigma_s T(t) / pdf(t) (homogeneous). */
    void (*real_collision)(void *user, const medium *m, vec3 p, vec3 sigma_t, vec3 albedo, float t);
    /* A free flight along o + s d ended at s = t, by a real collision
     * (scattered) or by reaching the segment's end; called after the
     * throughput took the flight's weight. */
    void (*flight)(void *user, const medium *m, vec3 o, vec3 d, float t, int scattered);
    /* Ratio tracking (transmittance) met a tentative collision at p. */
    void (*ratio_collision)(void *user, const medium *m, vec3 p, vec3 sigma_t, float mu);
    /* Transmittance was estimated over o + s d, s in [0, t]. */
    void (*transmittance_segment)(void *user, const medium *m, vec3 o, vec3 d, float t);
} medium_events;

/* Extinction and albedo at a point. */
vec3 medium_sigma_t(const medium *m, vec3 p);
vec3 medium_albedo(const medium *m, vec3 p);

/* (Re)builds the majorant grid when the density grid's version changed. */
pbdr_status medium_prepare(pbdr_context *ctx, medium *m);

/* Samples a free flight along o + t d for t < tmax. On a real scattering
 * event returns 1 with *t_out set and *beta multiplied by the event's weight
 * (albedo for gray media); otherwise returns 0 with *beta multiplied by the
 * weight of passing the whole segment (1 for gray media). */
int medium_sample_flight(const medium *m, vec3 o, vec3 d, float tmax, rng *r, vec3 *beta, float *t_out,
                         uint64_t *null_collisions, const medium_events *ev);

/* An unbiased estimate of the transmittance along o + t d, t in [0, tmax]:
 * exact for homogeneous media, ratio tracking for grids. */
vec3 medium_transmittance(const medium *m, vec3 o, vec3 d, float tmax, rng *r, const medium_events *ev);

/* Phase function value (= its sampling density) for the incoming ray
 * direction d_in (travel direction) and outgoing direction wo. */
float phase_eval(const phase_function *ph, vec3 d_in, vec3 wo);

/* Samples wo; the weight is 1 because sampling is exact. */
vec3 phase_sample(const phase_function *ph, vec3 d_in, vec2 u, float *pdf);

void medium_free(medium *m);

#endif

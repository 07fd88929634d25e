/* Moving medium interfaces (issue 16 item 4; the transport operator's
 * boundary term in the differential radiative transfer equation of Zhang et
 * al. 2019): when the vertices of a `null` mesh that bounds a medium move,
 * where along each ray the medium begins or ends moves with them.
 *
 * A ray o + t d crosses the interface at t_c, from medium m- into m+ (either
 * may be vacuum), with extinction sigma-/+ and scattering coefficient
 * sigma_s-/+ = sigma-/+ albedo-/+ there. Moving the crossing by dt_c turns a
 * sliver of length dt_c from one medium into the other; with L the radiance
 * arriving at the crossing from beyond it and S-/+ the radiance a collision
 * at the crossing would in-scatter (the phase function's integral), the
 * radiance that reaches o changes by
 *     dL_o / dt_c = T(o, t_c) [(sigma+ - sigma-) L - sigma_s+ S+ + sigma_s- S-]
 * (entering a medium: sigma+ (L - albedo S), the sliver no longer
 * attenuates or in-scatters). A shadow ray's transmittance T changes by
 *     dT / dt_c = (sigma+ - sigma-) T.
 * The crossing moves as the point at its barycentrics moves, dx: dt_c =
 * n . dx / (n . d), n the face's normal.
 *
 * Every ray of a path crosses such interfaces, and the derivative is the
 * sum over all of them. Which rays: the paths are the boundary pass's
 * carrier walks (adjoint/boundary.c: the interior pass's sampling, their
 * throughput carrying T(o, t_c)); the light a path gathers from a light
 * sample at a vertex is split from the light its next segment reaches
 * directly: a crossing on a segment that left a vertex where the walk takes
 * a light sample (a non-Dirac surface sample, a medium collision that
 * samples emitters) takes L without the light the rest of that straight
 * line reaches unscattered, and each such vertex takes one light sample of
 * its own whose shadow ray's crossings take the transmittance's term (full
 * weight: no MIS between the two, so no light is counted twice or missed).
 * A segment from the camera or a Dirac lobe takes all of L. L and S-/+ are
 * independent walks started at the crossing.
 *
 * The interior term (adjoint/moving.c) has nothing at a `null` interface:
 * no path vertex lies on it. A moving `dielectric` (or other scattering)
 * boundary of a medium is refused (moving_check). */
#ifndef PBDR_ADJOINT_INTERFACE_H
#define PBDR_ADJOINT_INTERFACE_H

#include "core/rng.h"
#include "transport/path.h"

/* Whether the scene (volpath) has a moving mesh with a null BSDF that bounds
 * a medium. */
int interface_scene_moves(const pbdr_scene *sc);

/* Whether hit lies on such a mesh. */
int interface_hit_moves(const pbdr_scene *sc, const surface_hit *hit);

/* The ray st (its throughput st->beta up to the crossing, st->m the medium
 * before it) crossed the moving interface at hit: adds <A beta, dL/dt_c>
 * dt_c/dV into the mesh's vertex gradients. The light along the rest of
 * the line counts when st->prev_delta (the ray left the camera or a Dirac
 * lobe). */
void interface_crossing(const pbdr_scene *sc, const surface_hit *hit, const path_state *st, vec3 A, rng *r,
                        path_counters *cnt, uint64_t *nonfinite);

/* The light sample of a path vertex: a surface point xh, or a medium
 * collision at p in medium m (xh NULL), reached along st->d with throughput
 * beta (a collision's weight included) at depth st->depth (the vertex not
 * counted). Its shadow ray's crossings of moving interfaces take the
 * transmittance's term. Nothing where the walk takes no light sample. */
void interface_light_sample(const pbdr_scene *sc, const surface_hit *xh, vec3 p, const medium *m, vec3 beta,
                            const path_state *st, vec3 A, rng *r, path_counters *cnt, uint64_t *nonfinite);

/* A walk from s (path_walk) that also tells (*direct) the emission it met
 * before its first real scattering event (a BSDF sample other than a
 * mask's pass-through, a medium collision): what the straight line sends. */
vec3 interface_walk_split(const pbdr_scene *sc, path_state *s, rng *r, path_counters *cnt, vec3 *direct);

/* S: what a collision at p in medium m would in-scatter towards -st->d
 * (the phase function's integral of the arriving radiance, one walk; 0
 * where max_depth lets such a collision gather nothing). */
vec3 interface_in_scattered(const pbdr_scene *sc, const medium *m, vec3 p, const path_state *st, rng *r,
                            path_counters *cnt);

#endif

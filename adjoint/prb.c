/* Path Replay Backpropagation and Radiative Backpropagation.
 *
 * Per camera sample, PRB runs the walker twice from the same seed: pass 1 is
 * the primal walk and returns the sample's radiance L; pass 2 replays the
 * identical path with a listener that carries the adjoint radiance A (the
 * loss gradient reaching this sample through the film) and the remaining
 * radiance R = L minus what the path has gathered so far. Each factor the
 * walker reports scatters A * (what it multiplies) * dlog(factor)/dtheta:
 *   emission Le:           A * weight              into dLe
 *   next-event estimate C: A * C * dlog(f Le T)
 *   BSDF sample (weight w): A * R * dlog w          (R: all gathered after it)
 *   real collision:        A * R * dlog sigma_s(x)
 *   null collision:        A * R * -dsigma_t(y) / (mu - sigma_t(y))
 *   transmittance:         -A * R * integral of dsigma_t (homogeneous: exact;
 *                          grids, PBDR_DENSITY_POISSON and _DIFF_RATIO:
 *                          independent points of rate max(mu, 4 / cell length))
 *   differential ratio tracking (grids, PBDR_DENSITY_DIFF_RATIO): the
 *                          in-scattering term of each flight from o along d,
 *                          beta0 * integral over [0, ts] of T(y) dsigma_s(y)
 *                          L_s(y) dy, also by one distance y drawn in
 *                          proportion to T (below), MIS-combined with the
 *                          real collision's dsigma_t / sigma_t
 *   null surface on a shadow path (volpath: a mask's transparent part, a
 *   thin dielectric's pass-through) with coefficient c:
 *                          A * C * dlog c, through bsdf_backward of its null
 *                          component (a BSDF sample of that component, on the
 *                          path itself, is a BSDF sample like any other)
 * Radiative Backpropagation replaces R by an independent estimate of the
 * radiance after the factor (a fresh sub-path from the same state), so it
 * needs no pass 1 but costs a sub-path per vertex.
 * Vertex positions (adjoint/moving.c, moving.h): every factor above that
 * depends on a path vertex is also differentiated through it, each vertex a
 * function of the positions at fixed coordinates: the camera vertex slides
 * along its fixed camera ray (direction measure at the camera), a vertex
 * found by a non-Dirac BSDF sample and an area light's sample are attached
 * to their triangles (barycentrics fixed: area measure; the sample's factor
 * is value |n . w| / r^2 J with J the triangle's area), a vertex behind a
 * Dirac lobe slides along the ray the lobe sends, rays that leave the scene
 * and directional or environment samples keep their world direction; pdfs
 * and MIS weights are detached. Each factor follows its vertices through
 * normals, the shading frame's spin with dp/du, texture lookups by uv,
 * barycentrics and position, bump maps' frames and spot and projector
 * weights (moving.h lists what is covered and what is not). The boundary
 * terms (boundary.c) integrate the same coordinates, and take what jumps as
 * a camera vertex slides across an edge (creases, faces' tangents, face
 * attributes, uv seams). Refused before any work
 * (check_vertex_gradients_supported): a non-perspective camera and lights
 * whose emission has a hard edge, while the boundary term is on.
 * Nothing about a path is stored between the passes (tape-free). */
#include <math.h>
#include <stdatomic.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "adjoint.h"
#include "core/parallel.h"
#include "core/sampling.h"
#include "boundary.h"
#include "film_adjoint.h"
#include "moving.h"
#include "scatter.h"
#include "transport/camera.h"
#include "transport/edges.h"
#include "transport/path.h"
#include "transport/render.h"

/* A flight through a grid whose in-scattering term differential ratio
 * tracking may estimate: the walk's state at its start (throughput beta0,
 * depth), the medium, and the segment o + t d, t in [0, ts), up to the
 * surface (or the end of the ray) the flight would reach. */
typedef struct drt_flight {
    path_state st;
    const medium *m;
    vec3 o, d;
    float ts;
    float w;             /* the reservoir weight it was picked with */
} drt_flight;

typedef struct adjoint_path {
    const pbdr_scene *sc;
    const adjoint_options *opt;
    vec3 A;              /* adjoint radiance of this sample */
    vec3 R;              /* remaining radiance (PRB) */
    vec3 shadow_C;       /* the next-event estimate whose shadow path is being replayed */
    rng aux;             /* independent numbers: transmittance points, DRT, RB sub-paths */
    path_counters *count;
    uint64_t nonfinite;
    const path_state *live; /* the state the replayed walk updates in place */
    vec3 rb_scatter;        /* RB: the in-scattered estimate at the last real collision */
    int null_surface_grads; /* shadow rays pass surfaces whose null transmission has a gradient */
    moving_path *mv;        /* vertex positions have gradients: follows the path's vertices (else NULL) */
    /* Differential ratio tracking: the factor the current flight has put
     * on the throughput so far (delta tracking's weights), to recover the
     * throughput beta0 the flight started with; and the reservoir of the
     * path's flights, of which one gets the tracker (drt_flight). */
    vec3 flight_w;
    float flight_ts;        /* where a flight that scattered would have ended (on_real_collision) */
    float drt_wsum;
    int drt_have;
    drt_flight drt;
} adjoint_path;

/* Radiative backpropagation's independent estimate of what a walk from
 * `from` gathers. */
static vec3 rb_estimate(adjoint_path *ap, const path_state *from)
{
    path_state s = *from;
    return path_walk(ap->sc, &s, &ap->aux, ap->count, NULL, NULL);
}

/* ------------------------------------------------------- walker listener */

static void on_emission(void *user, const emitter *e, const surface_hit *hit, vec3 d, vec3 weight, vec3 le)
{
    adjoint_path *ap = user;
    vec2 uv = hit ? hit->uv : (e->type == EMITTER_ENVMAP ? emitter_env_uv(e, d) : (vec2){0.f, 0.f});
    scatter_emitter(e, hit, uv, d, vmul(ap->A, weight), &ap->nonfinite);
    if (ap->mv)
        moving_emission(ap->mv, e, hit, d, vmul(ap->A, weight), le);
    ap->R = vsub(ap->R, vmul(weight, le));
}

/* Shadow-path replay: derivatives of the transmittance T in C = ... T. */
static void on_shadow_ratio_collision(void *user, const medium *m, vec3 p, vec3 sigma_t, float mu)
{
    adjoint_path *ap = user;
    if (ap->opt->density != PBDR_DENSITY_NULL_COLLISION || m->type != MEDIUM_HETEROGENEOUS)
        return;
    /* T holds the factor 1 - sigma_t / mu: dlog = -dsigma_t / (mu - sigma_t). */
    vec3 g = vmul(vmul(ap->A, ap->shadow_C), vdiv(v3s(-1.f), vsub(v3s(mu), sigma_t)));
    scatter_sigma_t(m, p, g, &ap->nonfinite);
}

typedef struct poisson_points {
    adjoint_path *ap;
    const medium *m;
    vec3 o, d, AK;
} poisson_points;

static int poisson_point(void *user, float t, float mu, float rate)
{
    (void)mu;
    poisson_points *dp = user;
    scatter_sigma_t(dp->m, vmadd(dp->o, dp->d, t), vscale(dp->AK, -1.f / rate), &dp->ap->nonfinite);
    return 0;
}

/* -A * K * integral over [0, t] of d sigma_t: exact for homogeneous media;
 * for grids (PBDR_DENSITY_POISSON, and the transmittance term of
 * PBDR_DENSITY_DIFF_RATIO) an unbiased sum over the points of a Poisson
 * process of rate max(mu, 4 / cell length), each weighted 1 / rate. */
static void scatter_transmittance_integral(adjoint_path *ap, const medium *m, vec3 o, vec3 d, float t, vec3 K)
{
    vec3 AK = vmul(ap->A, K);
    if (!medium_wants_sigma_t(m) || !(t > 0.f) || visblack(AK))
        return;
    if (m->type == MEDIUM_HOMOGENEOUS) {
        if (isinf(t))
            return; /* an infinite homogeneous flight carries no radiance */
        scatter_sigma_t(m, o, vscale(AK, -t), &ap->nonfinite);
        return;
    }
    if (ap->opt->density == PBDR_DENSITY_NULL_COLLISION)
        return;
    /* Any rate gives an unbiased estimate; the majorant's keeps the points
     * where density is, and the floor of a few points per cell reaches thin
     * and empty cells, whose voxels have derivatives too (an optimisation
     * may need to grow density there). */
    poisson_points dp = {ap, m, o, d, AK};
    majorant_track(&m->majorants, o, d, 0.f, t, &ap->aux, 4.f, 1u << 20, poisson_point, &dp);
}

/* ------------------------------------------- differential ratio tracking
 *
 * Nimier-David, Mueller, Keller and Jakob 2022. A flight from o along d
 * (throughput beta0) through a grid contributes beta0 * integral over [0,
 * ts] of T(y) sigma_s(y) L_s(y) dy (L_s: the radiance scattered at y
 * towards -d); its derivative holds the in-scattering term beta0 *
 * integral of T dsigma_s L_s. Free-flight sampling draws y with density T
 * sigma_t and scores dsigma_t / sigma_t, unbounded where sigma_t nears 0
 * (a cloud's fringe). The tracker draws y in proportion to T instead: ratio
 * tracking along [0, ts) at rate max(mu, 4 / cell length) (the one
 * majorant walk), whose tentative collision i carries the transmittance
 * estimate T_i = prod over j < i of (1 - sigma_t(x_j) / rate_j), so that
 * sum_i T_i f(x_i) / rate_i estimates integral of T f; a reservoir keeps
 * one point with probability proportional to T_i / rate_i, and only there
 * the integrand is evaluated, with an independent estimate of L_s (a
 * next-event estimate and phase-sampled walk from y, as RB's). One flight
 * per path gets the tracker (the paper's subsampling): a reservoir over
 * the path's flights weighted by mean(beta0) picks it, so the cost stays
 * linear in the path's length. */

static float mean3f(vec3 a) { return (a.x + a.y + a.z) * (1.f / 3.f); }

/* The length of o + t d, t in [0, ts], inside the grid's world box. */
static float grid_ray_length(const medium *m, vec3 o, vec3 d, float ts)
{
    const grid *g = m->sigma_t_grid;
    vec3 lo = g->bounds_min, hi = g->bounds_max;
    if (!g->bounded) {
        lo = v3s(INFINITY);
        hi = v3s(-INFINITY);
        for (int c = 0; c < 8; c++) {
            vec3 q = v3((float)g->origin[0] - 0.5f + (c & 1 ? (float)g->res[0] : 0.f),
                        (float)g->origin[1] - 0.5f + (c & 2 ? (float)g->res[1] : 0.f),
                        (float)g->origin[2] - 0.5f + (c & 4 ? (float)g->res[2] : 0.f));
            vec3 w = mat4_point(&g->index_to_world, q);
            lo = v3(minf(lo.x, w.x), minf(lo.y, w.y), minf(lo.z, w.z));
            hi = v3(maxf(hi.x, w.x), maxf(hi.y, w.y), maxf(hi.z, w.z));
        }
    }
    float t0, t1;
    if (!ray_box_range(o, d, lo, hi, &t0, &t1))
        return 0.f;
    t1 = minf(t1, ts);
    return t1 > t0 ? t1 - t0 : 0.f;
}

/* The free flight's MIS weight against the tracker at a point of extinction
 * sigma_t on the flight (o, d, ts) (the paper's power heuristic): the two
 * densities are about T sigma_t and T / Z, Z = integral of T, which is at
 * most the flight's length len inside the grid; with kappa = 1 / len for
 * 1 / Z the free flight gets sigma^2 / (sigma^2 + kappa^2) and the tracker
 * the rest. The free flight's score dsigma_t / sigma_t times it stays below
 * len / 2: where it would be unbounded, the tracker takes over. Both
 * weights depend on the flight and y alone, so they sum to 1 at every y. */
static float drt_mis_free_flight(const medium *m, vec3 o, vec3 d, float ts, vec3 sigma_t)
{
    float len = grid_ray_length(m, o, d, ts);
    if (!(len > 0.f) || isinf(len))
        return 1.f;
    float s = mean3f(sigma_t) * len;
    return s * s / (s * s + 1.f);
}

typedef struct drt_tracker {
    const medium *m;
    vec3 o, d;
    rng *r;
    vec3 T;          /* the ratio-tracking estimate of T up to the current point */
    float sum;       /* sum of the reservoir weights mean(T_i) / rate_i */
    float t, s;      /* the point kept and its reservoir weight */
    vec3 w;          /* its T_i / rate_i */
} drt_tracker;

static int drt_point(void *user, float t, float mu, float rate)
{
    (void)mu;
    drt_tracker *tr = user;
    float s = mean3f(tr->T) / rate;
    if (s > 0.f) {
        tr->sum += s;
        if (rng_next(tr->r) * tr->sum < s) {
            tr->t = t;
            tr->s = s;
            tr->w = vscale(tr->T, 1.f / rate);
        }
    }
    vec3 st = medium_sigma_t(tr->m, vmadd(tr->o, tr->d, t));
    vec3 f = vsub(v3s(1.f), vscale(st, 1.f / rate));
    tr->T = vmul(tr->T, v3(maxf(f.x, 0.f), maxf(f.y, 0.f), maxf(f.z, 0.f)));
    /* Russian roulette once T is small, as ratio tracking's (unbiased for the sum). */
    float tm = vmax3(tr->T);
    if (tm <= 0.f)
        return 1;
    if (tm < 0.1f) {
        if (rng_next(tr->r) >= tm)
            return 1;
        tr->T = vscale(tr->T, 1.f / tm);
    }
    return 0;
}

/* A flight through a grid ended (on_flight): offers it to the path's
 * reservoir of flights for the tracker, with the throughput it started with
 * (the walk's now, over the weights delta tracking put on it). */
static void drt_offer(adjoint_path *ap, const medium *m, vec3 o, vec3 d, float ts)
{
    vec3 b = ap->live->beta, fw = ap->flight_w;
    /* (A channel whose flight weight is 0, an albedo or extinction of 0 at
     * the collision, has lost its throughput; it is dropped.) */
    vec3 b0 = v3(fw.x != 0.f ? b.x / fw.x : 0.f, fw.y != 0.f ? b.y / fw.y : 0.f, fw.z != 0.f ? b.z / fw.z : 0.f);
    float w = mean3f(b0);
    if (!(w > 0.f) || !isfinite(w) || !(ts > 0.f))
        return;
    ap->drt_wsum += w;
    if (rng_next(&ap->aux) * ap->drt_wsum < w) {
        ap->drt = (drt_flight){.st = *ap->live, .m = m, .o = o, .d = d, .ts = ts, .w = w};
        ap->drt.st.beta = b0;
        ap->drt_have = 1;
    }
}

/* Runs the tracker on the flight the reservoir kept (after the path's walk):
 * A * W * dsigma_t(y) * (beta0 albedo(y) L_s(y)) * (the tracker's MIS
 * weight), W the ratio-tracking weight of y times the flight reservoir's
 * sum over its weight. */
static void drt_run(adjoint_path *ap)
{
    if (!ap->drt_have)
        return;
    const drt_flight *f = &ap->drt;
    const medium *m = f->m;
    drt_tracker tr = {.m = m, .o = f->o, .d = f->d, .r = &ap->aux, .T = v3s(1.f)};
    majorant_track(&m->majorants, f->o, f->d, 0.f, f->ts, &ap->aux, 4.f, 1u << 20, drt_point, &tr);
    if (!(tr.sum > 0.f) || !(tr.s > 0.f))
        return;
    vec3 y = vmadd(f->o, f->d, tr.t);
    float w_drt = 1.f - drt_mis_free_flight(m, f->o, f->d, f->ts, medium_sigma_t(m, y));
    path_state s = f->st;
    s.depth++;
    s.m = m;
    if (!(w_drt > 0.f) || (ap->sc->integrator.max_depth >= 0 && s.depth >= ap->sc->integrator.max_depth))
        return;
    s.beta = vmul(s.beta, medium_albedo(m, y));
    if (visblack(s.beta))
        return;
    vec3 C = path_scatter_estimate(ap->sc, &s, y, &ap->aux, ap->count);
    vec3 W = vscale(tr.w, tr.sum / tr.s * (ap->drt_wsum / f->w) * w_drt);
    scatter_sigma_t(m, y, vmul(vmul(ap->A, C), W), &ap->nonfinite);
}

static void on_shadow_segment(void *user, const medium *m, vec3 o, vec3 d, float t)
{
    adjoint_path *ap = user;
    scatter_transmittance_integral(ap, m, o, d, t, ap->shadow_C);
}

/* Whether shadow rays of this scene pass surfaces whose null transmission
 * (a mask's opacity, a thin dielectric's transmittance) has a gradient. */
static int scene_wants_null_surfaces(const pbdr_scene *sc)
{
    if (sc->integrator.type != INTEGRATOR_VOLPATH || !sc->has_null_surfaces)
        return 0;
    for (size_t i = 0; i < sc->bsdf_count; i++)
        if ((sc->bsdfs[i]->flags & BSDF_FLAG_NULL) && bsdf_wants_grad(sc->bsdfs[i]))
            return 1;
    return 0;
}

static int scene_wants_media(const pbdr_scene *sc)
{
    for (size_t i = 0; i < sc->medium_count; i++)
        if (medium_wants_sigma_t(sc->media[i]))
            return 1;
    return 0;
}

/* A volpath shadow ray crossed a surface through its null component (a
 * mask's transparent part, a thin dielectric's pass-through): the estimate
 * carries that component's coefficient `pass`, so its parameters get
 * A * C / pass * d pass / dtheta (bsdf_backward of the null sample). */
static void on_shadow_null_surface(void *user, const bsdf *b, const surface_hit *hit, vec3 wi, vec3 pass)
{
    adjoint_path *ap = user;
    if (!bsdf_wants_grad(b))
        return;
    vec3 C = ap->shadow_C;
    vec3 adj = v3(pass.x != 0.f ? ap->A.x * C.x / pass.x : 0.f, pass.y != 0.f ? ap->A.y * C.y / pass.y : 0.f,
                  pass.z != 0.f ? ap->A.z * C.z / pass.z : 0.f);
    bsdf_backward(b, hit, wi, vneg(wi), BSDF_SAMPLE_NULL, adj, &ap->nonfinite);
}

static void on_nee(void *user, const nee_record *rec)
{
    adjoint_path *ap = user;
    const emitter *e = rec->es.emitter;
    scatter_emitter(e, &rec->es.light, rec->es.uv, vneg(rec->es.wo), vmul(ap->A, rec->dC_dLe), &ap->nonfinite);
    if (ap->mv)
        moving_nee(ap->mv, rec, ap->A);
    /* C = dC_df * f: the BSDF's parameters get A * dC_df * df/dtheta. */
    if (rec->hit && bsdf_wants_grad(rec->b))
        bsdf_backward(rec->b, rec->hit, rec->wi, rec->wo, 0, vmul(ap->A, rec->dC_df), &ap->nonfinite);
    int media = (rec->shadow_m || ap->sc->has_null_surfaces) && scene_wants_media(ap->sc);
    if (media || ap->null_surface_grads) {
        ap->shadow_C = rec->contrib;
        medium_events mev = {.user = ap, .ratio_collision = on_shadow_ratio_collision,
                             .transmittance_segment = on_shadow_segment};
        shadow_events sev = {.user = ap, .media = media ? &mev : NULL,
                             .null_surface = ap->null_surface_grads ? on_shadow_null_surface : NULL};
        path_shadow_replay(ap->sc, rec, &sev);
    }
    ap->R = vsub(ap->R, rec->contrib);
}

static void on_bsdf_sampled(void *user, const bsdf *b, const surface_hit *hit, vec3 wi, const bsdf_sample *bs,
                            const path_state *next)
{
    adjoint_path *ap = user;
    if (ap->mv)
        moving_sampled(ap->mv, b, wi, bs); /* its factor is differentiated where the segment ends */
    if (!bsdf_wants_grad(b))
        return;
    vec3 R = ap->opt->method == PBDR_GRAD_RB ? rb_estimate(ap, next) : ap->R;
    /* weight = value / pdf with the pdf detached: dlog w = dlog value,
     * so the parameters get A * R * d value / value. */
    vec3 value = bsdf_sample_value(b, hit, wi, bs);
    vec3 adj = v3(value.x != 0.f ? ap->A.x * R.x / value.x : 0.f, value.y != 0.f ? ap->A.y * R.y / value.y : 0.f,
                  value.z != 0.f ? ap->A.z * R.z / value.z : 0.f);
    bsdf_backward(b, hit, wi, bs->wo, bs->delta, adj, &ap->nonfinite);
}

/* What the factor of the segment the walk is on multiplies: PRB's remaining
 * radiance, or for RB an independent walk along it (from the state after
 * Russian roulette, whose 1/q the throughput carries) that starts at the
 * segment's end: the factor carries the segment's transmittance, so the
 * estimate must not take it again. */
static vec3 moving_remaining(void *user, const surface_hit *hit, const path_state *st)
{
    adjoint_path *ap = user;
    if (ap->opt->method != PBDR_GRAD_RB)
        return ap->R;
    path_state s = *st;
    if (hit) {
        s.tmin = maxf(st->tmin, hit->t * (1.f - 1e-4f));
    } else {
        if (st->m)
            return v3s(0.f); /* out through an unbounded medium: nothing arrives */
        s.tmin = isinf(st->tmax) ? 1e30f : st->tmax;
    }
    return rb_estimate(ap, &s);
}

/* The same for a real collision at p in m (the walk's state not yet
 * counting it): RB's estimate is the walker's own next-event estimate and
 * phase-sampled continuation from p. */
static vec3 moving_remaining_scatter(void *user, const medium *m, vec3 p)
{
    adjoint_path *ap = user;
    if (ap->opt->method != PBDR_GRAD_RB)
        return ap->R;
    path_state s = *ap->live;
    s.depth++;
    s.m = m;
    if (ap->sc->integrator.max_depth >= 0 && s.depth >= ap->sc->integrator.max_depth)
        return v3s(0.f);
    return path_scatter_estimate(ap->sc, &s, p, &ap->aux, ap->count);
}

static void on_segment_end(void *user, const surface_hit *hit, const path_state *st)
{
    adjoint_path *ap = user;
    moving_segment_end(ap->mv, hit, st, ap->A);
}

/* The radiance after a flight event at distance t: PRB's remaining radiance,
 * or for RB an independent walk continuing from o + t d along d. */
static vec3 flight_remaining(adjoint_path *ap, const path_state *state, vec3 p)
{
    if (ap->opt->method != PBDR_GRAD_RB)
        return ap->R;
    path_state s = *state;
    s.o = p;
    s.tmin = 0.f;
    s.tmax = INFINITY;
    return rb_estimate(ap, &s);
}

static void on_null_collision(void *user, const medium *m, vec3 p, vec3 sigma_t, float mu, vec3 o, vec3 d, float t)
{
    adjoint_path *ap = user;
    if (ap->opt->density == PBDR_DENSITY_DIFF_RATIO && m->type == MEDIUM_HETEROGENEOUS) {
        /* the flight's factor (mu - sigma_t) / (mu (1 - P)), for drt_offer */
        float p_real = minf(mean3f(sigma_t) / mu, 1.f);
        ap->flight_w = vmul(ap->flight_w, vscale(vsub(v3s(mu), sigma_t), 1.f / (mu * (1.f - p_real))));
    }
    if (ap->opt->density != PBDR_DENSITY_NULL_COLLISION || !medium_wants_sigma_t(m))
        return;
    (void)o, (void)d, (void)t;
    vec3 R = flight_remaining(ap, ap->live, p);
    vec3 g = vmul(vmul(ap->A, R), vdiv(v3s(-1.f), vsub(v3s(mu), sigma_t)));
    scatter_sigma_t(m, p, g, &ap->nonfinite);
}

static void on_real_collision(void *user, const medium *m, vec3 p, vec3 sigma_t, vec3 albedo, float t)
{
    adjoint_path *ap = user;
    int drt = ap->opt->density == PBDR_DENSITY_DIFF_RATIO && m->type == MEDIUM_HETEROGENEOUS;
    float w_ff = 1.f; /* the free flight's MIS weight against differential ratio tracking */
    if (drt) {
        /* The flight's factor sigma_s / (mu P) (majorants bound the mean
         * extinction: mu P = mean(sigma_t)), and where it would have ended
         * without the collision (the tracker's segment). */
        ap->flight_w = vmul(ap->flight_w, vscale(vmul(sigma_t, albedo), 1.f / mean3f(sigma_t)));
        if (medium_wants_sigma_t(m)) {
            const path_state *l = ap->live;
            surface_hit hit;
            ap->count->rays++;
            ap->flight_ts = scene_intersect(ap->sc, l->o, l->d, l->tmin, l->tmax, &hit) ? hit.t - l->tmin
                                                                                         : l->tmax - l->tmin;
            w_ff = drt_mis_free_flight(m, vmadd(l->o, l->d, l->tmin), l->d, ap->flight_ts, sigma_t);
        }
    }
    int want_s = medium_wants_sigma_t(m), want_a = medium_wants_albedo(m);
    if (!want_s && !want_a)
        return;
    vec3 R = ap->R;
    if (ap->opt->method == PBDR_GRAD_RB) {
        /* An independent estimate of what the path gathers from p on: the
         * walker's own next-event estimate and phase-sampled continuation. */
        path_state s = *ap->live;
        s.depth++;
        s.m = m;
        if (ap->sc->integrator.max_depth >= 0 && s.depth >= ap->sc->integrator.max_depth)
            R = v3s(0.f);
        else
            R = path_scatter_estimate(ap->sc, &s, p, &ap->aux, ap->count);
    }
    ap->rb_scatter = R; /* the flight event that follows reuses it */
    vec3 AR = vmul(ap->A, R);
    /* sigma_s = albedo * sigma_t: dlog sigma_s = dsigma_t / sigma_t + dalbedo / albedo. */
    if (want_s)
        scatter_sigma_t(m, p, vscale(vdiv(AR, sigma_t), w_ff), &ap->nonfinite);
    if (want_a)
        scatter_albedo(m, p, v3(albedo.x > 0.f ? AR.x / albedo.x : 0.f, albedo.y > 0.f ? AR.y / albedo.y : 0.f,
                                albedo.z > 0.f ? AR.z / albedo.z : 0.f),
                       &ap->nonfinite);
    (void)t;
}

static void on_flight(void *user, const medium *m, vec3 o, vec3 d, float t, int scattered)
{
    adjoint_path *ap = user;
    /* (RB keeps no remaining radiance: any weight is taken as nonzero.) */
    if (ap->mv)
        moving_flight(ap->mv, m, o, d, t, scattered, ap->A);
    if (!medium_wants_sigma_t(m)) {
        ap->flight_w = v3s(1.f);
        return;
    }
    if (m->type == MEDIUM_HETEROGENEOUS && ap->opt->density == PBDR_DENSITY_DIFF_RATIO)
        drt_offer(ap, m, o, d, scattered ? ap->flight_ts : t);
    ap->flight_w = v3s(1.f); /* the next flight starts */
    if (m->type == MEDIUM_HETEROGENEOUS && ap->opt->density == PBDR_DENSITY_NULL_COLLISION)
        return;
    /* The flight's transmittance multiplies everything gathered after it.
     * RB estimates that conditionally on how the flight ended: the
     * in-scattered radiance at a real collision, a walk continuing from the
     * segment's end (just before the surface it reached), or for a flight
     * that escaped, the environment seen along it (the same walk outside
     * the medium: it meets nothing and takes the emission with its MIS
     * weight). PRB's remaining radiance already is all of that. */
    vec3 R = ap->R;
    if (ap->opt->method == PBDR_GRAD_RB) {
        path_state s = *ap->live;
        s.tmin = 0.f;
        s.tmax = INFINITY;
        if (scattered) {
            R = ap->rb_scatter;
        } else if (!isinf(t)) {
            s.o = vmadd(o, d, t * (1.f - 1e-4f));
            R = rb_estimate(ap, &s);
        } else {
            s.o = o;
            s.d = d;
            s.m = NULL;
            R = rb_estimate(ap, &s);
        }
    }
    scatter_transmittance_integral(ap, m, o, d, t, R);
}

/* ------------------------------------------------------------------ driver */

typedef struct adjoint_job {
    const pbdr_scene *sc;
    const sensor *s;
    const adjoint_options *opt;
    film_adjoint fa;
    int spp;
    int first, count;         /* the samples [first, first + count) of spp are replayed */
    int null_surface_grads;   /* scene_wants_null_surfaces */
    int moving;               /* vertex positions have gradients */
    _Atomic uint64_t rays, nonfinite, moving_dropped, moving_unsupported;
} adjoint_job;

static void adjoint_tile(void *user, size_t tile, int thread)
{
    adjoint_job *job = user;
    const sensor *s = job->s;
    const pbdr_scene *sc = job->sc;
    int x0, y0, x1, y1;
    film_tile_bounds(&job->fa.lay, tile, &x0, &y0, &x1, &y1);
    path_counters cnt = {0};
    uint64_t nonfinite = 0, dropped = 0, unsupported = 0;
    moving_path mv; /* the window of vertices, reused by each path (moving.h) */
    if (job->moving)
        moving_prepare(&mv, sc);
    for (int py = y0; py < y1; py++)
        for (int px = x0; px < x1; px++) {
            uint64_t pixel = film_pixel_index(s, px, py);
            for (int k = job->first; k < job->first + job->count; k++) {
                rng r = rng_for_path(job->opt->seed, pixel, (uint64_t)k);
                float fx = film_sample_position(px, rng_next(&r)), fy = film_sample_position(py, rng_next(&r));
                const adjoint_reuse *ru = job->opt->reuse;
                vec3 kept = v3s(0.f);
                if (ru) {
                    const float *l = sample_store_at(ru->samples, px, py, k);
                    kept = v3(l[0], l[1], l[2]);
                    if (!visfinite(kept))
                        continue; /* the film dropped it: no image, no gradient */
                }
                vec3 A = ru ? film_adjoint_leave_one_out(&job->fa, ru, fx, fy, kept) : film_adjoint_at(&job->fa, fx, fy);
                if (visblack(A))
                    continue; /* nothing to propagate: the replay would scatter zeros */
                camera_ray cr = camera_sample_ray(s, fx, fy, &r);
                adjoint_path ap;
                memset(&ap, 0, sizeof ap);
                ap.sc = sc;
                ap.opt = job->opt;
                ap.A = A;
                ap.count = &cnt;
                ap.null_surface_grads = job->null_surface_grads;
                ap.flight_w = v3s(1.f);
                ap.aux = rng_seed(job->opt->seed ^ 0x5bd1e995a5a5a5a5ull, pixel * 0x100000001b3ull + (uint64_t)k);
                rng replay = r;
                if (job->opt->method == PBDR_GRAD_PRB && ru) {
                    ap.R = kept; /* pass 1 was the loss's render */
                } else if (job->opt->method == PBDR_GRAD_PRB) {
                    /* Pass 1: the primal walk, for the radiance to hand back. */
                    ap.R = path_trace_in(sc, s->medium, cr.o, cr.d, cr.tmin, cr.tmax, &r, &cnt, NULL);
                    if (!visfinite(ap.R)) {
                        nonfinite++;
                        continue;
                    }
                }
                /* Pass 2: the same path again, from the same generator state. */
                medium_events flight = {.user = &ap, .null_collision = on_null_collision,
                                        .real_collision = on_real_collision, .flight = on_flight};
                path_events ev = {.user = &ap, .emission = on_emission, .nee = on_nee,
                                  .bsdf_sampled = on_bsdf_sampled, .flight = &flight,
                                  .segment_end = job->moving ? on_segment_end : NULL};
                if (job->moving) {
                    /* PRB's R is L minus float sums: below 1e-5 of L it is rounding. */
                    vec3 AL = vmul(A, ap.R);
                    moving_begin(&mv, cr.o, 1e-5f * (fabsf(AL.x) + fabsf(AL.y) + fabsf(AL.z)), &ap.nonfinite);
                    mv.remaining = moving_remaining;
                    mv.remaining_scatter = moving_remaining_scatter;
                    mv.aux = &ap.aux;
                    mv.cnt = &cnt;
                    mv.user = &ap;
                    ap.mv = &mv;
                }
                path_state st = path_state_camera(s->medium, cr.o, cr.d, cr.tmin, cr.tmax);
                ap.live = &st;
                path_walk(sc, &st, &replay, &cnt, &ev, NULL);
                drt_run(&ap);
                nonfinite += ap.nonfinite;
                if (ap.mv) {
                    dropped += mv.dropped;
                    unsupported += mv.unsupported;
                }
            }
        }
    atomic_fetch_add(&job->rays, cnt.rays + cnt.shadow_rays);
    atomic_fetch_add(&job->nonfinite, nonfinite);
    atomic_fetch_add(&job->moving_dropped, dropped);
    atomic_fetch_add(&job->moving_unsupported, unsupported);
    (void)thread;
}

/* Whether a projector's image is black all along the border of its frame
 * (then the light it throws has no edge). Bilinear lookups are linear
 * between texel centres along an edge, so a few samples per texel (times
 * the uv transform's stretch) see any light there; a checkerboard counts
 * as lit unless both its squares are black constants. */
static int image_border_black(const texture *t)
{
    switch (t->kind) {
    case TEXTURE_CONSTANT:
        return visblack(t->value);
    case TEXTURE_CHECKERBOARD:
        return image_border_black(t->color0) && image_border_black(t->color1) &&
               t->color0->kind == TEXTURE_CONSTANT && t->color1->kind == TEXTURE_CONSTANT;
    case TEXTURE_BITMAP: {
        const float *m = t->uv_transform;
        double stretch = fmax(fabs(m[0]) + fabs(m[1]), fabs(m[3]) + fabs(m[4]));
        double n = fmin(4.0 * (t->width + t->height + 2) * fmax(stretch, 1.0), 1 << 20);
        for (int edge = 0; edge < 4; edge++)
            for (int i = 0; i <= (int)n; i++) {
                float a = (float)(i / n), c = edge & 1 ? 1.f : 0.f;
                vec2 uv = edge < 2 ? (vec2){a, c} : (vec2){c, a};
                if (!visblack(texture_eval_uv(t, uv)))
                    return 0;
            }
        return 1;
    }
    default:
        return 0;
    }
}

/* Vertex-position gradients pbdr cannot compute yet are refused before any
 * work, never returned wrong. The boundary term (adjoint/boundary.c)
 * projects edges through a pinhole and samples the discontinuities that
 * mesh edges make; a light whose own emission jumps (a spot whose
 * beam_width equals its cutoff_angle, a projector whose image is lit at its
 * border) throws an edge of light no mesh edge makes, which moves over a
 * moving receiver: not sampled; nor are the jumps inside a moving face of
 * a checkerboard or a nearest-filtered bitmap. The interior term (adjoint/moving.c) covers
 * every light and material and the textures' lookups; moving.h says what
 * it leaves out (jumps behind Dirac chains), and what it drops on a path is counted (moving_dropped). */
static pbdr_status check_vertex_gradients_supported(pbdr_context *ctx, const pbdr_scene *sc, const sensor *s,
                                                    const adjoint_options *opt)
{
    if (!scene_has_vertex_grads(sc) || opt->no_boundary)
        return PBDR_OK;
    static const char *const sensor_names[] = {"perspective", "thinlens", "orthographic"};
    if (s->type != SENSOR_PERSPECTIVE)
        return pbdr_fail(ctx, PBDR_ERROR_UNSUPPORTED,
                         "sensor '%s': the boundary term of vertex-position gradients needs a perspective camera, "
                         "not a%s %s one (leave the boundary term out to get the interior term alone)",
                         s->id ? s->id : sensor_names[s->type], s->type == SENSOR_ORTHOGRAPHIC ? "n" : "",
                         sensor_names[s->type]);
    for (size_t i = 0; i < sc->emitter_count; i++) {
        const emitter *e = sc->emitters[i];
        int spot_edge = e->type == EMITTER_SPOT && !(e->beam_width < e->cutoff_angle);
        int projector_edge = e->type == EMITTER_PROJECTOR && !image_border_black(e->projector_image);
        if (spot_edge || projector_edge)
            return pbdr_fail(ctx, PBDR_ERROR_UNSUPPORTED,
                             "emitter '%s': %s, so its light has an edge that moves over a moving surface; the "
                             "boundary term of vertex-position gradients does not sample it yet (leave the boundary "
                             "term out to get the interior term alone)",
                             e->id ? e->id : (spot_edge ? "spot" : "projector"),
                             spot_edge ? "its beam_width equals its cutoff_angle"
                                       : "its image is not black along its border");
    }
    for (size_t i = 0; i < sc->shape_count; i++) {
        const shape *c = &sc->shapes[i];
        if (c->grad_positions && c->bsdf && bsdf_texture_jumps(c->bsdf))
            return pbdr_fail(ctx, PBDR_ERROR_UNSUPPORTED,
                             "shape '%s': its BSDF (%s) has a checkerboard or nearest-filtered texture, whose jumps "
                             "inside a face move with the mesh; the boundary term of vertex-position gradients does "
                             "not sample them (a bilinear bitmap, or leaving the boundary term out, works)",
                             c->id, bsdf_name(c->bsdf));
        for (size_t k = 0; k < (c->type == SHAPE_INSTANCE ? c->group->shape_count : 1); k++) {
            const shape *m = c->type == SHAPE_INSTANCE ? &c->group->shapes[k] : c;
            if (shape_is_curve(m))
                return pbdr_fail(ctx, PBDR_ERROR_UNSUPPORTED,
                                 "shape '%s': vertex-position gradients in a scene with curves are not supported "
                                 "(the boundary term samples no curve silhouettes, the interior term follows no "
                                 "vertex across a curve)",
                                 m->id);
        }
    }
    return PBDR_OK;
}

/* A reused render must be this pass's samples, image and loss. */
static pbdr_status check_reuse(pbdr_context *ctx, const sensor *s, const adjoint_options *opt, int spp, int first,
                               int count)
{
    const adjoint_reuse *ru = opt->reuse;
    const sample_store *ks = ru->samples;
    film_layout lay;
    film_layout_init(s, &lay);
    if (!ks || !ks->L || ks->sensor != opt->sensor || ks->seed != opt->seed || ks->spp != spp ||
        ks->first != first || ks->count != count || ks->x0 != lay.sample_x0 || ks->y0 != lay.sample_y0 ||
        ks->w != lay.sample_w || ks->h != lay.sample_h)
        return pbdr_fail(ctx, PBDR_ERROR_INVALID_ARGUMENT,
                         "adjoint: the reused render is not this pass's samples (it needs the same sensor, seed, "
                         "spp and sample range)");
    if (spp < 2)
        return pbdr_fail(ctx, PBDR_ERROR_INVALID_ARGUMENT,
                         "adjoint: reusing the loss's render needs at least 2 samples per pixel (the image without "
                         "a pixel's one sample is empty); give the adjoint its own seed instead");
    if (!ru->image || !ru->target || ru->image->width != s->crop_w || ru->image->height != s->crop_h ||
        ru->image->channels != 3 || ru->target->width != s->crop_w || ru->target->height != s->crop_h ||
        ru->target->channels < 3 || !isfinite(ru->weight))
        return pbdr_fail(ctx, PBDR_ERROR_INVALID_ARGUMENT,
                         "adjoint: the reused render's image and target must be %dx%d RGB", s->crop_w, s->crop_h);
    return PBDR_OK;
}

pbdr_status adjoint_render(pbdr_context *ctx, pbdr_scene *sc, const adjoint_options *opt, const image *dI,
                           adjoint_stats *stats)
{
    if (opt->sensor < 0 || (size_t)opt->sensor >= sc->sensor_count)
        return pbdr_fail(ctx, PBDR_ERROR_INVALID_ARGUMENT, "sensor index %d out of range (%zu sensors)", opt->sensor,
                         sc->sensor_count);
    const sensor *s = &sc->sensors[opt->sensor];
    if (!dI || dI->width != s->crop_w || dI->height != s->crop_h || dI->channels != 3)
        return pbdr_fail(ctx, PBDR_ERROR_INVALID_ARGUMENT, "the image gradient must be %dx%d with 3 channels",
                         s->crop_w, s->crop_h);
    for (size_t i = 0; i < (size_t)dI->width * dI->height * 3; i++)
        if (!isfinite(dI->data[i]))
            return pbdr_fail(ctx, PBDR_ERROR_NUMERIC, "the image gradient has a non-finite value at %zu", i / 3);
    if (opt->spp < 0 || opt->spp > (1 << 24))
        return pbdr_fail(ctx, PBDR_ERROR_INVALID_ARGUMENT, "spp %d out of range", opt->spp);
    pbdr_status st = check_vertex_gradients_supported(ctx, sc, s, opt);
    if (st == PBDR_OK)
        st = moving_check(ctx, sc, s);
    if (st == PBDR_OK)
        st = scene_prepare(ctx, sc);
    if (st != PBDR_OK)
        return st;
    adjoint_job job;
    memset(&job, 0, sizeof job);
    job.sc = sc;
    job.s = s;
    job.opt = opt;
    job.spp = sensor_sample_count(s, opt->spp > 0 ? opt->spp : s->spp); /* rounded as the scene's sampler rounds */
    if (job.spp > (1 << 24))
        return pbdr_fail(ctx, PBDR_ERROR_INVALID_ARGUMENT, "spp %d rounds to %d for the sensor's sampler, beyond 2^24",
                         opt->spp, job.spp);
    job.null_surface_grads = scene_wants_null_surfaces(sc);
    job.moving = scene_has_vertex_grads(sc);
    if ((st = film_sample_range(ctx, job.spp, opt->sample_first, opt->sample_count, &job.first, &job.count)) !=
        PBDR_OK)
        return st;
    if (opt->reuse && (st = check_reuse(ctx, s, opt, job.spp, job.first, job.count)) != PBDR_OK)
        return st;
    struct timespec t0, t1;
    clock_gettime(CLOCK_MONOTONIC, &t0);
    /* Moving meshes: the interior term of smooth normals needs the faces
     * around each vertex, the boundary terms the edges. */
    for (size_t i = 0; i < sc->shape_count && st == PBDR_OK; i++)
        if (sc->shapes[i].grad_positions)
            st = mesh_edges_ensure(ctx, &sc->shapes[i]);
    if (st != PBDR_OK)
        return st;
    /* The film's weights over all spp samples, also for a part of them: the
     * passes over disjoint sample ranges then add up to the pass over all. */
    if ((st = film_adjoint_init(ctx, &job.fa, s, dI, job.spp, opt->seed)) != PBDR_OK) {
        film_adjoint_free(&job.fa);
        return st;
    }
    st = parallel_for(ctx, ctx->threads, (size_t)job.fa.lay.tiles_x * job.fa.lay.tiles_y, adjoint_tile, &job);
    if (st == PBDR_OK && atomic_load(&job.moving_unsupported))
        st = pbdr_fail(ctx, PBDR_ERROR_UNSUPPORTED,
                       "vertex-position gradients: %llu path factors between a moving surface and a medium carried "
                       "weight that the moving-geometry term does not differentiate yet (a ray that a moving "
                       "mirror or glass turns out of the scene through a medium, or a line through more than 16 "
                       "medium boundaries)",
                       (unsigned long long)atomic_load(&job.moving_unsupported));
    boundary_stats bs = {0};
    if (st == PBDR_OK && !opt->no_boundary && scene_has_vertex_grads(sc))
        st = boundary_render(ctx, sc, opt, &job.fa, job.first, job.count, &bs);
    film_adjoint_free(&job.fa);
    clock_gettime(CLOCK_MONOTONIC, &t1);
    if (stats) {
        stats->seconds = (double)(t1.tv_sec - t0.tv_sec) + 1e-9 * (double)(t1.tv_nsec - t0.tv_nsec);
        stats->rays = atomic_load(&job.rays) + bs.rays;
        stats->nonfinite = atomic_load(&job.nonfinite) + bs.nonfinite;
        stats->boundary_seconds = bs.seconds;
        stats->moving_dropped = atomic_load(&job.moving_dropped) + bs.dropped;
    }
    return st;
}

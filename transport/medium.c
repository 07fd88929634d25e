#include "medium.h"

#include <math.h>
#include <stdlib.h>

#include "core/sampling.h"

static vec3 grid_eval_vec3(const grid *g, vec3 p)
{
    float v[3];
    grid_eval(g, p, v);
    return g->channels == 3 ? v3(v[0], v[1], v[2]) : v3s(v[0]);
}

vec3 medium_sigma_t(const medium *m, vec3 p)
{
    if (m->type == MEDIUM_HOMOGENEOUS)
        return vscale(m->sigma_t, m->scale);
    return vscale(grid_eval_vec3(m->sigma_t_grid, p), m->scale);
}

vec3 medium_albedo(const medium *m, vec3 p)
{
    return m->albedo_grid ? grid_eval_vec3(m->albedo_grid, p) : m->albedo;
}

pbdr_status medium_prepare(pbdr_context *ctx, medium *m)
{
    if (m->type != MEDIUM_HETEROGENEOUS)
        return PBDR_OK;
    const grid *g = m->sigma_t_grid;
    uint64_t v = g->version + m->version; /* the scale is part of the majorant too */
    if (m->majorants.max && (m->majorant_version == v || m->majorants_frozen))
        return PBDR_OK;
    majorant_grid_free(&m->majorants);
    /* One global majorant is a majorant grid with a single cell. */
    int cell = m->majorant_cell;
    if (cell <= 0) {
        cell = g->res[0];
        if (g->res[1] > cell)
            cell = g->res[1];
        if (g->res[2] > cell)
            cell = g->res[2];
    }
    /* Minorants too: ratio tracking uses them as its control (residual
     * ratio tracking), see medium_transmittance. */
    pbdr_status st = majorant_grid_build_bounds(ctx, &m->majorants, g, cell, m->scale * m->majorant_factor, m->scale);
    if (st == PBDR_OK)
        m->majorant_version = v;
    return st;
}

/* Tracking gives up after this many tentative collisions on one ray: it only
 * happens when a majorant far above the density meets an unbounded segment
 * (a clamp-to-edge grid seen from outside), and the path is then absorbed. */
#define TRACKING_MAX_COLLISIONS (1u << 20)

static float mean3(vec3 v) { return (v.x + v.y + v.z) * (1.f / 3.f); }

static vec3 vexp_neg(vec3 v) { return v3(expf(-v.x), expf(-v.y), expf(-v.z)); }

/* Homogeneous media: distances are sampled from the mixture of the three
 * channels' exponentials (pick a channel uniformly, then sample it); the
 * weight divides by the mixture density (the balance heuristic). For gray
 * media this is plain exponential sampling with weight albedo / 1. */
static int homogeneous_sample_flight(const medium *m, vec3 o, vec3 d, float tmax, rng *r, vec3 *beta, float *t_out,
                                     const medium_events *ev)
{
    vec3 st = vscale(m->sigma_t, m->scale);
    float u_channel = rng_next(r), u_dist = rng_next(r);
    float s = vcomp(st, u_channel < 1.f / 3.f ? 0 : (u_channel < 2.f / 3.f ? 1 : 2));
    float t = s > 0.f ? -logf(1.f - u_dist) / s : INFINITY;
    if (t < tmax) {
        vec3 tr = vexp_neg(vscale(st, t));
        float pdf = mean3(vmul(st, tr));
        if (!(pdf > 0.f)) {
            *beta = v3s(0.f);
            return 0;
        }
        /* the albedo may vary in space (a grid), the extinction does not */
        vec3 p = vmadd(o, d, t), albedo = medium_albedo(m, p);
        *beta = vmul(*beta, vscale(vmul(vmul(st, albedo), tr), 1.f / pdf));
        *t_out = t;
        if (ev && ev->real_collision)
            ev->real_collision(ev->user, m, p, st, albedo, t);
        if (ev && ev->flight)
            ev->flight(ev->user, m, o, d, t, 1);
        return 1;
    }
    if (!isinf(tmax)) { /* escaping to infinity is only possible where sigma_t is 0 */
        vec3 tr = vexp_neg(vscale(st, tmax));
        float prob = mean3(tr);
        *beta = prob > 0.f ? vmul(*beta, vscale(tr, 1.f / prob)) : v3s(0.f);
    }
    if (ev && ev->flight)
        ev->flight(ev->user, m, o, d, tmax, 0);
    return 0;
}

/* Grids: delta tracking against the majorant of each DDA cell. At a tentative
 * collision the real-scattering probability is P = mean(sigma_t) / mu; the
 * weights sigma_s / (mu P) and (mu - sigma_t) / (mu (1 - P)) keep the
 * estimator unbiased per channel (spectral tracking; for gray media they are
 * the albedo and 1). */
typedef struct delta_tracking {
    const medium *m;
    vec3 o, d;
    rng *r;
    vec3 *beta;
    float t;
    uint64_t *null_collisions;
    const medium_events *ev;
} delta_tracking;

static int delta_tracking_point(void *user, float t, float mu, float rate)
{
    (void)rate;
    delta_tracking *dt = user;
    vec3 p = vmadd(dt->o, dt->d, t);
    vec3 st = medium_sigma_t(dt->m, p);
    float p_real = minf(mean3(st) / mu, 1.f);
    const medium_events *ev = dt->ev;
    if (rng_next(dt->r) < p_real) {
        vec3 albedo = medium_albedo(dt->m, p);
        *dt->beta = vmul(*dt->beta, vscale(vmul(st, albedo), 1.f / (mu * p_real)));
        dt->t = t;
        if (ev && ev->real_collision)
            ev->real_collision(ev->user, dt->m, p, st, albedo, t);
        return 1;
    }
    (*dt->null_collisions)++;
    vec3 sn = vsub(v3s(mu), st);
    *dt->beta = vmul(*dt->beta, vscale(sn, 1.f / (mu * (1.f - p_real))));
    if (ev && ev->null_collision)
        ev->null_collision(ev->user, dt->m, p, st, mu, dt->o, dt->d, t);
    return 0;
}

static int heterogeneous_sample_flight(const medium *m, vec3 o, vec3 d, float tmax, rng *r, vec3 *beta,
                                       float *t_out, uint64_t *null_collisions, const medium_events *ev)
{
    delta_tracking dt = {m, o, d, r, beta, tmax, null_collisions, ev};
    int end = majorant_track(&m->majorants, o, d, 0.f, tmax, r, 0.f, TRACKING_MAX_COLLISIONS, delta_tracking_point,
                             &dt);
    if (end == MAJORANT_CAPPED) {
        *beta = v3s(0.f);
        return 0;
    }
    if (end == MAJORANT_STOPPED)
        *t_out = dt.t;
    if (ev && ev->flight)
        ev->flight(ev->user, m, o, d, dt.t, end == MAJORANT_STOPPED);
    return end == MAJORANT_STOPPED;
}

int medium_sample_flight(const medium *m, vec3 o, vec3 d, float tmax, rng *r, vec3 *beta, float *t_out,
                         uint64_t *null_collisions, const medium_events *ev)
{
    if (m->type == MEDIUM_HOMOGENEOUS)
        return homogeneous_sample_flight(m, o, d, tmax, r, beta, t_out, ev);
    return heterogeneous_sample_flight(m, o, d, tmax, r, beta, t_out, null_collisions, ev);
}

/* Residual ratio tracking (Novak et al. 2014): with each majorant cell's
 * minorant lo as the control, the transmittance is exp(-integral of lo)
 * times the product of (mu - sigma_t) / (mu - lo) over tentative collisions
 * at rate mu - lo (plain ratio tracking where lo = 0: the product of
 * 1 - sigma_t / mu), with Russian roulette once the product is small so that
 * long or unbounded segments terminate. Where the density is constant over
 * a cell the control is all of it and the estimate exact; in the demo's
 * starting grid this halves the NEE transmittance's share of the pixel
 * variance (bench/README.md). The derivative of a factor's log is still
 * -1 / (mu - sigma_t) (the null-collision estimator's weight). */
typedef struct ratio_tracking {
    const medium *m;
    vec3 o, d;
    rng *r;
    vec3 T;
    const medium_events *ev;
} ratio_tracking;

static int ratio_tracking_point(void *user, float t, float mu, float rate)
{
    ratio_tracking *rt = user;
    vec3 p = vmadd(rt->o, rt->d, t);
    vec3 st = medium_sigma_t(rt->m, p);
    rt->T = vmul(rt->T, vscale(vsub(v3s(mu), st), 1.f / rate));
    if (rt->ev && rt->ev->ratio_collision)
        rt->ev->ratio_collision(rt->ev->user, rt->m, p, st, mu);
    float tmax_c = vmax3(rt->T);
    if (tmax_c <= 0.f)
        return 1;
    if (tmax_c < 0.1f) {
        if (rng_next(rt->r) >= tmax_c)
            return 1;
        rt->T = vscale(rt->T, 1.f / tmax_c);
    }
    return 0;
}

vec3 medium_transmittance(const medium *m, vec3 o, vec3 d, float tmax, rng *r, const medium_events *ev)
{
    if (ev && ev->transmittance_segment)
        ev->transmittance_segment(ev->user, m, o, d, tmax);
    if (m->type == MEDIUM_HOMOGENEOUS)
        return isinf(tmax) ? (vmax3(m->sigma_t) * m->scale > 0.f ? v3s(0.f) : v3s(1.f))
                           : vexp_neg(vscale(m->sigma_t, m->scale * tmax));
    ratio_tracking rt = {m, o, d, r, v3s(1.f), ev};
    float control = 0.f;
    if (majorant_track_residual(&m->majorants, o, d, 0.f, tmax, r, TRACKING_MAX_COLLISIONS, ratio_tracking_point,
                                &rt, &control) != MAJORANT_END)
        return v3s(0.f); /* ended by roulette, or over the collision cap */
    return control > 0.f ? vscale(rt.T, expf(-control)) : rt.T;
}

float phase_eval(const phase_function *ph, vec3 d_in, vec3 wo)
{
    if (ph->type == PHASE_ISOTROPIC)
        return INV_FOUR_PI_F;
    float g = ph->g, cos_t = vdot(d_in, wo);
    float denom = 1.f + g * g - 2.f * g * cos_t;
    return INV_FOUR_PI_F * (1.f - g * g) / (denom * sqrtf(denom));
}

vec3 phase_sample(const phase_function *ph, vec3 d_in, vec2 u, float *pdf)
{
    if (ph->type == PHASE_ISOTROPIC) {
        *pdf = INV_FOUR_PI_F;
        return warp_uniform_sphere(u);
    }
    /* Invert the HG CDF of cos(theta) measured from the travel direction. */
    float g = ph->g, cos_t;
    if (fabsf(g) < 1e-3f) {
        cos_t = 1.f - 2.f * u.x;
    } else {
        float sq = (1.f - g * g) / (1.f + g - 2.f * g * u.x);
        cos_t = (1.f + g * g - sq * sq) / (2.f * g);
    }
    cos_t = clampf(cos_t, -1.f, 1.f);
    float sin_t = safe_sqrtf(1.f - cos_t * cos_t), phi = 2.f * PI_F * u.y;
    frame f = frame_from_normal(d_in);
    vec3 wo = frame_to_world(&f, v3(sin_t * cosf(phi), sin_t * sinf(phi), cos_t));
    *pdf = phase_eval(ph, d_in, wo);
    return wo;
}

void medium_free(medium *m)
{
    if (!m)
        return;
    free(m->id);
    if (m->sigma_t_grid) {
        grid_free(m->sigma_t_grid);
        free(m->sigma_t_grid);
    }
    if (m->albedo_grid) {
        grid_free(m->albedo_grid);
        free(m->albedo_grid);
    }
    majorant_grid_free(&m->majorants);
    free(m);
}

#include "path.h"

#include <math.h>

#include "core/sampling.h"

/* Russian roulette survival probability, as Mitsuba: the throughput's largest
 * channel times eta^2 (radiance is compressed by eta^2 inside a dielectric,
 * which must not count as loss), capped at 0.95. */
static float path_rr_survival(vec3 beta, float eta)
{
    return minf(vmax3(beta) * eta * eta, 0.95f);
}

static void ray_log_add(ray_log *log, vec3 o, vec3 d, float tmin, float tmax, int shadow)
{
    if (log->count == log->capacity)
        return; /* a full log simply stops recording */
    float *r = log->rays + 8 * log->count;
    r[0] = o.x, r[1] = o.y, r[2] = o.z, r[3] = d.x, r[4] = d.y, r[5] = d.z, r[6] = tmin, r[7] = tmax;
    log->is_shadow[log->count++] = (uint8_t)shadow;
}

const medium *path_medium_after(const surface_hit *hit, vec3 dir, const medium *current)
{
    if (!hit->shape->is_medium_transition)
        return current;
    return vdot(dir, hit->ng) > 0.f ? hit->shape->exterior : hit->shape->interior;
}

static int shadow_needs_tracking(const pbdr_scene *sc)
{
    return sc->integrator.type == INTEGRATOR_VOLPATH && (sc->medium_count > 0 || sc->has_null_surfaces);
}

/* Visibility of an emitter sample from o (in medium m): 0/1 for `path`; for
 * `volpath` the transmittance through media (ratio tracking) and the null
 * transmission of the surfaces met (Mitsuba's volpath: eval_null_transmission
 * at each, 0 for opaque ones). */
static vec3 shadow_transmittance(const pbdr_scene *sc, const medium *m, vec3 o, vec3 d, float dist, rng *r,
                                 path_counters *count, const shadow_events *ev)
{
    float remaining = isinf(dist) ? INFINITY : dist * (1.f - 1e-4f);
    if (!shadow_needs_tracking(sc)) {
        count->shadow_rays++;
        if (count->log)
            ray_log_add(count->log, o, d, 0.f, remaining, 1);
        return scene_occluded(sc, o, d, 0.f, remaining) ? v3s(0.f) : v3s(1.f);
    }
    vec3 T = v3s(1.f);
    for (;;) {
        surface_hit h;
        count->shadow_rays++;
        if (count->log)
            ray_log_add(count->log, o, d, 0.f, remaining, 0);
        int found = scene_intersect(sc, o, d, 0.f, remaining, &h);
        if (m)
            T = vmul(T, medium_transmittance(m, o, d, found ? h.t : remaining, r, ev ? ev->media : NULL));
        if (!found || visblack(T))
            return T;
        /* Null surfaces and null lobes (mask, thindielectric) let the ray
         * through, weighted by their coefficient (Mitsuba's
         * eval_null_transmission). */
        vec3 wi = frame_to_local(&h.sh, vneg(d));
        vec3 pass = bsdf_null_transmission(h.shape->bsdf, &h, wi);
        if (visblack(pass))
            return v3s(0.f);
        T = vmul(T, pass);
        if (ev && ev->null_surface && h.shape->bsdf->type != BSDF_NULL)
            ev->null_surface(ev->user, h.shape->bsdf, &h, wi, pass);
        const medium *next = path_medium_after(&h, d, m);
        if (ev && ev->crossing && next != m)
            ev->crossing(ev->user, &h, m, next);
        m = next;
        o = surface_offset(&h, d);
        remaining -= h.t;
    }
}

vec3 path_transmittance(const pbdr_scene *sc, const medium *m, vec3 o, vec3 d, float dist, rng *r,
                        path_counters *count)
{
    return shadow_transmittance(sc, m, o, d, dist, r, count, NULL);
}

vec3 path_transmittance_events(const pbdr_scene *sc, const medium *m, vec3 o, vec3 d, float dist, rng *r,
                               path_counters *count, const shadow_events *ev)
{
    return shadow_transmittance(sc, m, o, d, dist, r, count, ev);
}

void path_shadow_replay(const pbdr_scene *sc, const nee_record *rec, const shadow_events *ev)
{
    rng r = rec->shadow_rng;
    path_counters unused = {0};
    shadow_transmittance(sc, rec->shadow_m, rec->shadow_o, rec->shadow_d, rec->shadow_dist, &r, &unused, ev);
}

path_state path_state_camera(const medium *m, vec3 o, vec3 d, float tmin, float tmax)
{
    path_state s;
    s.o = o, s.d = d, s.tmin = tmin, s.tmax = tmax;
    s.m = m;
    s.beta = v3s(1.f);
    s.eta = 1.f;
    s.depth = 0;
    s.prev_pdf = 1.f;
    s.prev_delta = 1; /* the camera ray counts as a Dirac sample: no MIS */
    s.prev_p = o;
    return s;
}

/* A real scattering event at p inside medium m (st->beta already carries
 * its weight, st->depth counts it): next-event estimation, weighted against
 * phase sampling, then the phase-sampled direction for the walk to continue.
 * Returns the next-event contribution. */
static inline __attribute__((always_inline)) vec3 medium_scatter(const pbdr_scene *sc, path_state *st,
                                                                 const medium *m, vec3 p, rng *r,
                                                                 path_counters *count, const path_events *ev)
{
    vec3 C = v3s(0.f);
    vec3 u_light = v3(rng_next(r), rng_next(r), rng_next(r));
    if (m->sample_emitters) {
        surface_hit ref = {.p = p};
        emitter_sample es;
        if (emitter_sample_direction(sc, &ref, u_light, &es)) {
            float ph = phase_eval(&m->phase, st->d, es.wo);
            rng shadow_rng = *r;
            vec3 T = shadow_transmittance(sc, m, p, es.wo, es.dist, r, count, NULL);
            float w = es.delta ? 1.f : mis_power(es.pdf, ph);
            vec3 dC_dLe = vscale(vmul(st->beta, T), ph * w * es.factor);
            C = vmul(dC_dLe, es.le);
            if (ev && ev->nee) {
                nee_record rec = {.contrib = C, .mis = w, .es = es, .dC_dLe = dC_dLe, .shadow_m = m, .shadow_o = p,
                                  .shadow_d = es.wo, .shadow_dist = es.dist, .shadow_rng = shadow_rng};
                ev->nee(ev->user, &rec);
            }
        }
    }
    vec2 u_dir = {rng_next(r), rng_next(r)};
    st->d = phase_sample(&m->phase, st->d, u_dir, &st->prev_pdf);
    st->prev_delta = !m->sample_emitters;
    st->prev_p = p;
    st->o = p;
    st->tmin = 0.f;
    st->tmax = INFINITY;
    return C;
}

/* The walk itself. `ev` is NULL for the primal instance (path_trace_in) and
 * the compiler removes every listener call from it. */
static inline __attribute__((always_inline)) vec3 walk(const pbdr_scene *sc, path_state *st, rng *r,
                                                       path_counters *count, const path_events *ev, int *valid)
{
    const integrator_settings *in = &sc->integrator;
    int volumetric = in->type == INTEGRATOR_VOLPATH;
    const medium *m = volumetric ? st->m : NULL; /* Mitsuba's `path` ignores media */
    vec3 L = v3s(0.f);
    /* Mitsuba's alpha: `direct` counts surface hits only. */
    int met = sc->environment && !in->hide_emitters && in->type != INTEGRATOR_DIRECT;
    /* The two techniques' MIS fractions (direct.cpp's sample counts; 1 and 1
     * otherwise, where they cancel). */
    const float n_lum = (float)in->emitter_samples, n_bsdf = (float)in->bsdf_samples;
    int skipped = 0;
    surface_hit hit;
    if (in->max_depth == 0) { /* Mitsuba: nothing at all, not even emitters */
        if (valid)
            *valid = 0;
        return L;
    }

    for (;;) {
        count->rays++;
        if (count->log)
            ray_log_add(count->log, st->o, st->d, st->tmin, st->tmax, 0);
        int found = scene_intersect(sc, st->o, st->d, st->tmin, st->tmax, &hit);
        int show_emitter = !(in->hide_emitters && st->depth == 0);
        if (found && !show_emitter && hit.shape->emitter && in->type == INTEGRATOR_DIRECT && skipped++ < 1024) {
            /* direct.cpp's hide_emitters passes the camera ray through
             * emitting shapes (skip_area_emitters) to what lies behind
             * (a bounded number of them, should an offset fail to leave one). */
            st->o = surface_offset(&hit, st->d);
            st->tmin = 0.f;
            st->tmax = INFINITY;
            continue;
        }

        /* Free flight through the current medium up to the surface. */
        if (m) {
            if (ev && ev->medium_segment)
                ev->medium_segment(ev->user, found ? &hit : NULL, st);
            vec3 mo = vmadd(st->o, st->d, st->tmin);
            float ts;
            if (medium_sample_flight(m, mo, st->d, (found ? hit.t : st->tmax) - st->tmin, r, &st->beta, &ts,
                                     &count->null_collisions, ev ? ev->flight : NULL)) {
                st->depth++;
                met = 1;
                if (in->max_depth >= 0 && st->depth >= in->max_depth)
                    break;
                L = vadd(L, medium_scatter(sc, st, m, vmadd(mo, st->d, ts), r, count, ev));
                if (st->depth >= in->rr_depth) {
                    float q = path_rr_survival(st->beta, st->eta);
                    if (rng_next(r) >= q)
                        break;
                    st->beta = vscale(st->beta, 1.f / q);
                }
                continue;
            }
            if (visblack(st->beta))
                break;
        }

        if (ev && ev->segment_end)
            ev->segment_end(ev->user, found ? &hit : NULL, st);

        /* Emission found by the direction sample, weighted against NEE. */
        if (!found) {
            if (sc->environment && show_emitter) {
                vec3 le = emitter_eval_environment(sc->environment, st->d);
                float w = st->prev_delta ? 1.f
                                         : mis_power(st->prev_pdf * n_bsdf, emitter_pdf_environment(sc, st->d) * n_lum);
                vec3 weight = vscale(st->beta, w);
                L = vadd(L, vmul(weight, le));
                if (ev && ev->emission)
                    ev->emission(ev->user, sc->environment, NULL, st->d, weight, le);
            }
            break;
        }
        if (hit.shape->emitter && show_emitter) {
            vec3 le = emitter_eval_area(hit.shape->emitter, &hit, vneg(st->d));
            if (!visblack(le)) {
                float w = st->prev_delta ? 1.f
                                         : mis_power(st->prev_pdf * n_bsdf, emitter_pdf_area(sc, st->prev_p, &hit) * n_lum);
                vec3 weight = vscale(st->beta, w);
                L = vadd(L, vmul(weight, le));
                if (ev && ev->emission)
                    ev->emission(ev->user, hit.shape->emitter, &hit, st->d, weight, le);
            }
        }

        const bsdf *b = hit.shape->bsdf;
        if (volumetric && b->type == BSDF_NULL) {
            /* An index-matched boundary: cross it without counting a bounce. */
            m = path_medium_after(&hit, st->d, m);
            st->m = m;
            st->o = surface_offset(&hit, st->d);
            st->tmin = 0.f;
            st->tmax = INFINITY;
            continue;
        }
        /* `volpath` passes through the null component of a partly
         * transparent surface (a mask) without counting a bounce, even when
         * the depth allows no more (Mitsuba's volpath samples the BSDF there
         * and only stops after a real bounce). */
        int null_crossing = volumetric && (b->flags & BSDF_FLAG_NULL);
        int last = in->max_depth >= 0 && st->depth + 1 >= in->max_depth;
        if (!null_crossing)
            met = 1;
        if (last && !null_crossing)
            break;

        vec3 wi = frame_to_local(&hit.sh, vneg(st->d));

        /* Next-event estimation, weighted against BSDF sampling. */
        vec3 u_light = v3(rng_next(r), rng_next(r), rng_next(r));
        if (bsdf_is_smooth(b) && !last && in->emitter_samples > 0) {
            emitter_sample es;
            if (emitter_sample_direction(sc, &hit, u_light, &es)) {
                if (es.delta && in->emitter_samples != 1) {
                    /* direct.cpp gives a delta light MIS weight 1 in each of
                     * its emitter samples: it counts emitter_samples times. */
                    es.factor *= n_lum;
                    es.weight = vscale(es.weight, n_lum);
                }
                vec3 wo = frame_to_local(&hit.sh, es.wo);
                vec3 f = bsdf_eval(b, &hit, wi, wo);
                if (!visblack(f)) {
                    const medium *sm = path_medium_after(&hit, es.wo, m);
                    vec3 so = surface_offset(&hit, es.wo), sd = es.wo;
                    float sdist = es.dist;
                    if (!isinf(es.dist)) {
                        /* Aim from the offset origin at the light point itself:
                         * a ray shifted in parallel would meet a light seen at
                         * a grazing angle short of the point (and count it as
                         * its own blocker). */
                        vec3 to = vsub(vmadd(hit.p, es.wo, es.dist), so);
                        sdist = vlen(to);
                        sd = vscale(to, 1.f / sdist);
                    }
                    rng shadow_rng = *r;
                    vec3 T = shadow_transmittance(sc, sm, so, sd, sdist, r, count, NULL);
                    if (!visblack(T)) {
                        float w = es.delta ? 1.f : mis_power(es.pdf * n_lum, bsdf_pdf(b, &hit, wi, wo) * n_bsdf);
                        vec3 bTw = vscale(vmul(st->beta, T), w);
                        vec3 C = vmul(vmul(bTw, f), es.weight);
                        L = vadd(L, C);
                        if (ev && ev->nee) {
                            nee_record rec = {.contrib = C, .mis = w, .es = es,
                                              .dC_dLe = vscale(vmul(bTw, f), es.factor), .hit = &hit, .b = b,
                                              .wi = wi, .wo = wo, .dC_df = vmul(bTw, es.weight), .shadow_m = sm,
                                              .shadow_o = so, .shadow_d = sd, .shadow_dist = sdist, .shadow_rng = shadow_rng};
                            ev->nee(ev->user, &rec);
                        }
                    }
                }
            }
        }

        /* Continue the path by sampling the BSDF. */
        if (in->bsdf_samples == 0)
            break;
        float u_lobe = rng_next(r);
        vec2 u_dir = {rng_next(r), rng_next(r)};
        bsdf_sample bs;
        if (!bsdf_sample_dir(b, &hit, wi, u_lobe, u_dir, &bs) || visblack(bs.weight))
            break;
        if (null_crossing && bs.delta == BSDF_SAMPLE_NULL) {
            st->beta = vmul(st->beta, bs.weight);
            m = path_medium_after(&hit, st->d, m);
            st->m = m;
            st->o = surface_offset(&hit, st->d);
            st->tmin = 0.f;
            st->tmax = INFINITY;
            if (ev && ev->bsdf_sampled)
                ev->bsdf_sampled(ev->user, b, &hit, wi, &bs, st);
            continue;
        }
        met = 1;
        if (last)
            break;
        st->depth++;
        st->beta = vmul(st->beta, bs.weight);
        st->eta *= bs.eta;
        st->prev_pdf = bs.pdf;
        st->prev_delta = bs.delta;
        st->prev_p = hit.p;
        st->d = frame_to_world(&hit.sh, bs.wo);
        m = volumetric ? path_medium_after(&hit, st->d, m) : NULL;
        st->m = m;
        /* A shading-normal sample can point below the geometric surface. */
        st->o = surface_offset(&hit, st->d);
        st->tmin = 0.f;
        st->tmax = INFINITY;
        if (ev && ev->bsdf_sampled)
            ev->bsdf_sampled(ev->user, b, &hit, wi, &bs, st);

        if (st->depth >= in->rr_depth) {
            float q = path_rr_survival(st->beta, st->eta);
            if (rng_next(r) >= q)
                break;
            st->beta = vscale(st->beta, 1.f / q);
        }
    }
    if (valid)
        *valid = met;
    return L;
}

vec3 path_walk(const pbdr_scene *sc, path_state *st, rng *r, path_counters *count, const path_events *ev,
               int *valid)
{
    return walk(sc, st, r, count, ev, valid);
}

vec3 path_trace_in(const pbdr_scene *sc, const medium *m, vec3 o, vec3 d, float tmin, float tmax, rng *r,
                   path_counters *count, int *valid)
{
    path_state st = path_state_camera(m, o, d, tmin, tmax);
    return walk(sc, &st, r, count, NULL, valid);
}

vec3 path_trace(const pbdr_scene *sc, vec3 o, vec3 d, float tmin, float tmax, rng *r, path_counters *count)
{
    return path_trace_in(sc, NULL, o, d, tmin, tmax, r, count, NULL);
}

vec3 path_scatter_estimate(const pbdr_scene *sc, path_state *st, vec3 p, rng *r, path_counters *count)
{
    vec3 C = medium_scatter(sc, st, st->m, p, r, count, NULL);
    return vadd(C, walk(sc, st, r, count, NULL, NULL));
}

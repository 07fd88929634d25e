#include "path.h"

#include <math.h>

#include "core/sampling.h"

/* Russian roulette survival probability, as Mitsuba: the throughput's largest
 * channel times eta^2 (radiance is compressed by eta^2 inside a dielectric,
 * which must not count as loss), capped at 0.95. */
static float path_rr_survival(vec3 beta, float eta)
{
    return fminf(vmax3(beta) * eta * eta, 0.95f);
}

static void ray_log_add(ray_log *log, vec3 o, vec3 d, float tmin, float tmax, int shadow)
{
    if (log->count == log->capacity)
        return; /* a full log simply stops recording */
    float *r = log->rays + 8 * log->count;
    r[0] = o.x, r[1] = o.y, r[2] = o.z, r[3] = d.x, r[4] = d.y, r[5] = d.z, r[6] = tmin, r[7] = tmax;
    log->is_shadow[log->count++] = (uint8_t)shadow;
}

/* The medium a direction leaves a surface into (Mitsuba's target_medium). */
static const medium *medium_after(const surface_hit *hit, vec3 dir, const medium *current)
{
    if (!hit->shape->is_medium_transition)
        return current;
    return vdot(dir, hit->ng) > 0.f ? hit->shape->exterior : hit->shape->interior;
}

/* Visibility of an emitter sample from o (in medium m): 0/1 for `path`; for
 * `volpath` the transmittance through media and null (index-matched)
 * surfaces, estimated by ratio tracking. */
static vec3 shadow_transmittance(const pbdr_scene *sc, const medium *m, vec3 o, vec3 d, float dist, rng *r,
                                 path_counters *count)
{
    float remaining = isinf(dist) ? INFINITY : dist * (1.f - 1e-4f);
    if (sc->integrator.type != INTEGRATOR_VOLPATH || (sc->medium_count == 0 && !sc->has_null_surfaces)) {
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
            T = vmul(T, medium_transmittance(m, o, d, found ? h.t : remaining, r));
        if (!found || visblack(T))
            return T;
        if (h.shape->bsdf->type != BSDF_NULL)
            return v3s(0.f);
        m = medium_after(&h, d, m);
        o = surface_offset(&h, d);
        remaining -= h.t;
    }
}

vec3 path_trace_in(const pbdr_scene *sc, const medium *m, vec3 o, vec3 d, float tmin, float tmax, rng *r,
                   path_counters *count, int *valid)
{
    const integrator_settings *in = &sc->integrator;
    int volumetric = in->type == INTEGRATOR_VOLPATH;
    if (!volumetric)
        m = NULL; /* Mitsuba's `path` ignores media */
    vec3 L = v3s(0.f), beta = v3s(1.f);
    float eta = 1.f;
    float prev_pdf = 1.f;   /* solid-angle density of the direction just taken */
    int prev_delta = 1;     /* the camera ray counts as a Dirac sample: no MIS */
    vec3 prev_p = o;        /* the last real scattering vertex */
    int depth = 0;          /* real scattering events so far (Mitsuba's depth) */
    int met = sc->environment && !in->hide_emitters;
    surface_hit hit;
    if (in->max_depth == 0) { /* Mitsuba: nothing at all, not even emitters */
        if (valid)
            *valid = 0;
        return L;
    }

    for (;;) {
        count->rays++;
        if (count->log)
            ray_log_add(count->log, o, d, tmin, tmax, 0);
        int found = scene_intersect(sc, o, d, tmin, tmax, &hit);
        int show_emitter = !(in->hide_emitters && depth == 0);

        /* Free flight through the current medium up to the surface. */
        if (m) {
            vec3 mo = vmadd(o, d, tmin);
            float ts;
            if (medium_sample_flight(m, mo, d, (found ? hit.t : tmax) - tmin, r, &beta, &ts,
                                     &count->null_collisions)) {
                depth++;
                met = 1;
                if (in->max_depth >= 0 && depth >= in->max_depth)
                    break;
                vec3 p = vmadd(mo, d, ts);
                vec3 u_light = v3(rng_next(r), rng_next(r), rng_next(r));
                if (m->sample_emitters) {
                    surface_hit ref = {.p = p};
                    emitter_sample es;
                    if (emitter_sample_direction(sc, &ref, u_light, &es)) {
                        float ph = phase_eval(&m->phase, d, es.wo);
                        vec3 T = shadow_transmittance(sc, m, p, es.wo, es.dist, r, count);
                        float w = es.delta ? 1.f : mis_power(es.pdf, ph);
                        L = vadd(L, vscale(vmul(beta, vmul(es.weight, T)), ph * w));
                    }
                }
                vec2 u_dir = {rng_next(r), rng_next(r)};
                d = phase_sample(&m->phase, d, u_dir, &prev_pdf);
                prev_delta = !m->sample_emitters;
                prev_p = p;
                o = p;
                tmin = 0.f;
                tmax = INFINITY;
                if (depth >= in->rr_depth) {
                    float q = path_rr_survival(beta, eta);
                    if (rng_next(r) >= q)
                        break;
                    beta = vscale(beta, 1.f / q);
                }
                continue;
            }
            if (visblack(beta))
                break;
        }

        /* Emission found by the direction sample, weighted against NEE. */
        if (!found) {
            if (sc->environment && show_emitter) {
                vec3 le = emitter_eval_environment(sc->environment, d);
                float w = prev_delta ? 1.f : mis_power(prev_pdf, emitter_pdf_environment(sc, d));
                L = vadd(L, vscale(vmul(beta, le), w));
            }
            break;
        }
        if (hit.shape->emitter && show_emitter) {
            vec3 le = emitter_eval_area(hit.shape->emitter, &hit, vneg(d));
            if (!visblack(le)) {
                float w = prev_delta ? 1.f : mis_power(prev_pdf, emitter_pdf_area(sc, prev_p, &hit));
                L = vadd(L, vscale(vmul(beta, le), w));
            }
        }

        const bsdf *b = hit.shape->bsdf;
        if (volumetric && b->type == BSDF_NULL) {
            /* An index-matched boundary: cross it without counting a bounce. */
            m = medium_after(&hit, d, m);
            o = surface_offset(&hit, d);
            tmin = 0.f;
            tmax = INFINITY;
            continue;
        }
        met = 1;
        if (in->max_depth >= 0 && depth + 1 >= in->max_depth)
            break;

        vec3 wi = frame_to_local(&hit.sh, vneg(d));

        /* Next-event estimation, weighted against BSDF sampling. */
        vec3 u_light = v3(rng_next(r), rng_next(r), rng_next(r));
        if (bsdf_is_smooth(b)) {
            emitter_sample es;
            if (emitter_sample_direction(sc, &hit, u_light, &es)) {
                vec3 wo = frame_to_local(&hit.sh, es.wo);
                vec3 f = bsdf_eval(b, &hit, wi, wo);
                if (!visblack(f)) {
                    vec3 T = shadow_transmittance(sc, medium_after(&hit, es.wo, m), surface_offset(&hit, es.wo),
                                                  es.wo, es.dist, r, count);
                    if (!visblack(T)) {
                        float w = es.delta ? 1.f : mis_power(es.pdf, bsdf_pdf(b, &hit, wi, wo));
                        L = vadd(L, vscale(vmul(vmul(beta, T), vmul(f, es.weight)), w));
                    }
                }
            }
        }

        /* Continue the path by sampling the BSDF. */
        float u_lobe = rng_next(r);
        vec2 u_dir = {rng_next(r), rng_next(r)};
        bsdf_sample bs;
        if (!bsdf_sample_dir(b, &hit, wi, u_lobe, u_dir, &bs) || visblack(bs.weight))
            break;
        depth++;
        beta = vmul(beta, bs.weight);
        eta *= bs.eta;
        prev_pdf = bs.pdf;
        prev_delta = bs.delta;
        prev_p = hit.p;
        d = frame_to_world(&hit.sh, bs.wo);
        m = volumetric ? medium_after(&hit, d, m) : NULL;
        /* A shading-normal sample can point below the geometric surface. */
        o = surface_offset(&hit, d);
        tmin = 0.f;
        tmax = INFINITY;

        if (depth >= in->rr_depth) {
            float q = path_rr_survival(beta, eta);
            if (rng_next(r) >= q)
                break;
            beta = vscale(beta, 1.f / q);
        }
    }
    if (valid)
        *valid = met;
    return L;
}

vec3 path_trace(const pbdr_scene *sc, vec3 o, vec3 d, float tmin, float tmax, rng *r, path_counters *count)
{
    return path_trace_in(sc, NULL, o, d, tmin, tmax, r, count, NULL);
}

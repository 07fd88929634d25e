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

vec3 path_trace(const pbdr_scene *sc, vec3 o, vec3 d, float tmin, float tmax, rng *r,
                path_counters *count)
{
    const integrator_settings *in = &sc->integrator;
    vec3 L = v3s(0.f), beta = v3s(1.f);
    float eta = 1.f;
    float prev_pdf = 1.f;   /* solid-angle density of the direction just taken */
    int prev_delta = 1;     /* the camera ray counts as a Dirac sample: no MIS */
    vec3 prev_p = o;
    surface_hit hit;

    for (int depth = 0;; depth++) {
        count->rays++;
        if (count->log)
            ray_log_add(count->log, o, d, tmin, tmax, 0);
        int found = scene_intersect(sc, o, d, tmin, tmax, &hit);
        int show_emitter = !(in->hide_emitters && depth == 0);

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
        if (in->max_depth >= 0 && depth + 1 >= in->max_depth)
            break;

        const bsdf *b = hit.shape->bsdf;
        vec3 wi = frame_to_local(&hit.sh, vneg(d));

        /* Next-event estimation, weighted against BSDF sampling. */
        vec3 u_light = v3(rng_next(r), rng_next(r), rng_next(r));
        if (bsdf_is_smooth(b)) {
            emitter_sample es;
            if (emitter_sample_direction(sc, &hit, u_light, &es)) {
                vec3 wo = frame_to_local(&hit.sh, es.wo);
                vec3 f = bsdf_eval(b, &hit, wi, wo);
                if (!visblack(f)) {
                    count->shadow_rays++;
                    vec3 so = surface_offset(&hit, es.wo);
                    float smax = isinf(es.dist) ? INFINITY : es.dist * (1.f - 1e-4f);
                    if (count->log)
                        ray_log_add(count->log, so, es.wo, 0.f, smax, 1);
                    if (!scene_occluded(sc, so, es.wo, 0.f, smax)) {
                        float w = es.delta ? 1.f : mis_power(es.pdf, bsdf_pdf(b, &hit, wi, wo));
                        L = vadd(L, vscale(vmul(beta, vmul(f, es.weight)), w));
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
        beta = vmul(beta, bs.weight);
        eta *= bs.eta;
        prev_pdf = bs.pdf;
        prev_delta = bs.delta;
        prev_p = hit.p;
        d = frame_to_world(&hit.sh, bs.wo);
        /* A shading-normal sample can point below the geometric surface. */
        o = surface_offset(&hit, d);
        tmin = 0.f;
        tmax = INFINITY;

        if (depth + 1 >= in->rr_depth) {
            float q = path_rr_survival(beta, eta);
            if (rng_next(r) >= q)
                break;
            beta = vscale(beta, 1.f / q);
        }
    }
    return L;
}

/* The transport term at moving medium interfaces (see interface.h). */
#include "interface.h"

#include <math.h>
#include <string.h>

#include "scatter.h"
#include "transport/medium.h"

int interface_scene_moves(const pbdr_scene *sc)
{
    if (sc->integrator.type != INTEGRATOR_VOLPATH)
        return 0;
    for (size_t i = 0; i < sc->shape_count; i++) {
        const shape *s = &sc->shapes[i];
        if (s->type == SHAPE_MESH && s->grad_positions && s->is_medium_transition && s->bsdf->type == BSDF_NULL)
            return 1;
    }
    return 0;
}

int interface_hit_moves(const pbdr_scene *sc, const surface_hit *hit)
{
    const shape *s = hit->shape;
    return sc->integrator.type == INTEGRATOR_VOLPATH && s->type == SHAPE_MESH && s->grad_positions &&
           !hit->instance && s->is_medium_transition && s->bsdf->type == BSDF_NULL;
}

static vec3 extinction(const medium *m, vec3 p) { return m ? medium_sigma_t(m, p) : v3s(0.f); }

static vec3 scattering(const medium *m, vec3 p)
{
    return m ? vmul(medium_sigma_t(m, p), medium_albedo(m, p)) : v3s(0.f);
}

/* g = d loss / d t_c of the crossing of the ray along d at hit: the point
 * at the hit's barycentrics moves by dx and t_c by n . dx / (n . d), which
 * is the sliding hit's motion along d (adjoint/scatter.h). A grazing ray's
 * chord through the medium vanishes continuously: nothing there. */
static void scatter_crossing(const surface_hit *hit, vec3 d, float g, uint64_t *nonfinite)
{
    if (g != 0.f)
        scatter_mesh_point_sliding(hit, d, vscale(d, g), nonfinite);
}

/* What the rest of a straight line sends unscattered is told apart from the
 * rest: emission met before the walk's first real scattering event (a
 * BSDF sample other than a mask's pass-through, a medium collision). */
typedef struct line_light {
    vec3 direct;
    int straight;
} line_light;

static void line_emission(void *user, const emitter *e, const surface_hit *hit, vec3 d, vec3 weight, vec3 le)
{
    line_light *ll = user;
    (void)e, (void)hit, (void)d;
    if (ll->straight)
        ll->direct = vadd(ll->direct, vmul(weight, le));
}

static void line_bsdf_sampled(void *user, const bsdf *b, const surface_hit *hit, vec3 wi, const bsdf_sample *bs,
                              const path_state *next)
{
    line_light *ll = user;
    (void)b, (void)hit, (void)wi, (void)next;
    if (bs->delta != BSDF_SAMPLE_NULL)
        ll->straight = 0;
}

static void line_flight(void *user, const medium *m, vec3 o, vec3 d, float t, int scattered)
{
    line_light *ll = user;
    (void)m, (void)o, (void)d, (void)t;
    if (scattered)
        ll->straight = 0;
}

vec3 interface_walk_split(const pbdr_scene *sc, path_state *s, rng *r, path_counters *cnt, vec3 *direct)
{
    line_light ll = {.direct = v3s(0.f), .straight = 1};
    medium_events mev = {.user = &ll, .flight = line_flight};
    path_events ev = {.user = &ll, .emission = line_emission, .bsdf_sampled = line_bsdf_sampled, .flight = &mev};
    vec3 L = path_walk(sc, s, r, cnt, &ev, NULL);
    *direct = ll.direct;
    return L;
}

/* L: the radiance arriving at the crossing from beyond it (a walk from p,
 * just past it, in medium m along st->d, continuing st's depth), without
 * the straight line's own light unless with_line. */
static vec3 radiance_past(const pbdr_scene *sc, const medium *m, vec3 p, const path_state *st, int with_line, rng *r,
                          path_counters *cnt)
{
    path_state s = path_state_camera(m, p, st->d, 0.f, INFINITY);
    s.depth = st->depth;
    s.eta = st->eta;
    s.prev_p = st->prev_p;
    if (with_line)
        return path_walk(sc, &s, r, cnt, NULL, NULL);
    vec3 direct, L = interface_walk_split(sc, &s, r, cnt, &direct);
    return vsub(L, direct);
}

vec3 interface_in_scattered(const pbdr_scene *sc, const medium *m, vec3 p, const path_state *st, rng *r,
                            path_counters *cnt)
{
    const int max_depth = sc->integrator.max_depth;
    if (max_depth >= 0 && st->depth + 1 >= max_depth)
        return v3s(0.f);
    path_state s = path_state_camera(m, p, st->d, 0.f, INFINITY);
    s.depth = st->depth + 1;
    s.eta = st->eta;
    s.prev_p = p;
    return path_scatter_estimate(sc, &s, p, r, cnt);
}

void interface_crossing(const pbdr_scene *sc, const surface_hit *hit, const path_state *st, vec3 A, rng *r,
                        path_counters *cnt, uint64_t *nonfinite)
{
    const vec3 d = st->d, x = hit->p;
    const medium *before = st->m, *after = path_medium_after(hit, d, before);
    vec3 Ab = vmul(A, st->beta);
    if (before == after || visblack(Ab))
        return;
    vec3 jump = vsub(extinction(after, x), extinction(before, x));
    vec3 ss_before = scattering(before, x), ss_after = scattering(after, x);
    vec3 dL = v3s(0.f);
    if (!visblack(jump))
        dL = vmul(jump, radiance_past(sc, after, surface_offset(hit, d), st, st->prev_delta, r, cnt));
    if (!visblack(ss_after))
        dL = vsub(dL, vmul(ss_after, interface_in_scattered(sc, after, surface_offset(hit, d), st, r, cnt)));
    if (!visblack(ss_before))
        dL = vadd(dL, vmul(ss_before, interface_in_scattered(sc, before, surface_offset(hit, vneg(d)), st, r, cnt)));
    scatter_crossing(hit, d, vdot(Ab, dL), nonfinite);
}

/* The most crossings of moving interfaces one shadow ray keeps. */
enum { SHADOW_CROSSINGS = 16 };

typedef struct crossings {
    const pbdr_scene *sc;
    int count;
    surface_hit hit[SHADOW_CROSSINGS];
    vec3 jump[SHADOW_CROSSINGS]; /* sigma+ - sigma- there */
} crossings;

static void on_crossing(void *user, const surface_hit *hit, const medium *before, const medium *after)
{
    crossings *c = user;
    if (!interface_hit_moves(c->sc, hit) || c->count == SHADOW_CROSSINGS)
        return;
    c->hit[c->count] = *hit;
    c->jump[c->count++] = vsub(extinction(after, hit->p), extinction(before, hit->p));
}

void interface_light_sample(const pbdr_scene *sc, const surface_hit *xh, vec3 p, const medium *m, vec3 beta,
                            const path_state *st, vec3 A, rng *r, path_counters *cnt, uint64_t *nonfinite)
{
    const int max_depth = sc->integrator.max_depth;
    if (max_depth >= 0 && st->depth + 1 >= max_depth)
        return; /* the walk takes no light sample here */
    const bsdf *b = xh ? xh->shape->bsdf : NULL;
    surface_hit ref;
    if (xh) {
        if (b->type == BSDF_NULL || !bsdf_is_smooth(b))
            return;
        ref = *xh;
    } else {
        if (!m || !m->sample_emitters)
            return;
        memset(&ref, 0, sizeof ref);
        ref.p = p;
    }
    vec3 Ab = vmul(A, beta);
    if (visblack(Ab))
        return;
    vec3 u = v3(rng_next(r), rng_next(r), rng_next(r));
    emitter_sample es;
    if (!emitter_sample_direction(sc, &ref, u, &es))
        return;
    /* The shadow ray as the walker aims it (transport/path.c). */
    vec3 f, o = p, d = es.wo;
    float dist = es.dist;
    const medium *cm = m;
    if (xh) {
        vec3 wi = frame_to_local(&xh->sh, vneg(st->d)), wo = frame_to_local(&xh->sh, es.wo);
        f = bsdf_eval(b, xh, wi, wo);
        cm = path_medium_after(xh, es.wo, st->m);
        o = surface_offset(xh, es.wo);
        if (!isinf(es.dist)) {
            vec3 to = vsub(vmadd(xh->p, es.wo, es.dist), o);
            dist = vlen(to);
            d = vscale(to, 1.f / dist);
        }
    } else {
        f = v3s(phase_eval(&m->phase, st->d, es.wo));
    }
    if (visblack(f))
        return;
    crossings xs = {.sc = sc};
    shadow_events ev = {.user = &xs, .crossing = on_crossing};
    vec3 T = path_transmittance_events(sc, cm, o, d, dist, r, cnt, &ev);
    if (visblack(T))
        return;
    vec3 AC = vmul(vmul(Ab, f), vmul(es.weight, T));
    for (int i = 0; i < xs.count; i++)
        scatter_crossing(&xs.hit[i], d, vdot(AC, xs.jump[i]), nonfinite);
}

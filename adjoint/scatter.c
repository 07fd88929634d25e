#include "scatter.h"

#include <math.h>
#include <string.h>

#include "core/params.h"

static int finite_or_count(vec3 g, uint64_t *nonfinite)
{
    if (visfinite(g))
        return 1;
    (*nonfinite)++;
    return 0;
}

static void add3(float *dst, vec3 g)
{
    atomic_add_float(dst, g.x);
    atomic_add_float(dst + 1, g.y);
    atomic_add_float(dst + 2, g.z);
}

/* A spot's or projector's image, looked up by uv alone (no surface: the
 * loader gives them bitmaps or constants only). */
static void scatter_uv_texture(const texture *t, vec2 uv, vec3 g, uint64_t *nonfinite)
{
    surface_hit at;
    memset(&at, 0, sizeof at);
    at.uv = uv;
    texture_backward(t, &at, g, nonfinite);
}

void scatter_emitter(const emitter *e, const surface_hit *at, vec2 uv, vec3 d, vec3 g, uint64_t *nonfinite)
{
    if (!finite_or_count(g, nonfinite))
        return;
    switch (e->type) {
    case EMITTER_SPOT: {
        /* le = intensity * texture(uv) * falloff(d; cutoff, beam). */
        float d_cutoff, d_beam;
        vec2 tex_uv;
        float falloff = emitter_spot_falloff(e, d, &tex_uv, &d_cutoff, &d_beam);
        vec3 tex = e->spot_texture ? texture_eval_uv(e->spot_texture, tex_uv) : v3s(1.f);
        if (e->grad_value)
            add3(e->grad_value, vscale(vmul(g, tex), falloff));
        if (e->spot_texture)
            scatter_uv_texture(e->spot_texture, tex_uv, vscale(vmul(g, e->intensity), falloff), nonfinite);
        float gi = vdot(g, vmul(e->intensity, tex));
        if (e->grad_cutoff)
            atomic_add_float(e->grad_cutoff, gi * d_cutoff);
        if (e->grad_beam)
            atomic_add_float(e->grad_beam, gi * d_beam);
        return;
    }
    case EMITTER_PROJECTOR: {
        /* le = scale * image(uv). */
        scatter_uv_texture(e->projector_image, uv, vscale(g, e->env_scale), nonfinite);
        if (e->grad_scale)
            atomic_add_float(e->grad_scale, vdot(g, texture_eval_uv(e->projector_image, uv)));
        return;
    }
    case EMITTER_AREA:
        texture_backward(e->radiance, at, g, nonfinite);
        return;
    case EMITTER_POINT:
    case EMITTER_DIRECTIONAL:
    case EMITTER_CONSTANT:
        if (e->grad_value)
            add3(e->grad_value, g);
        return;
    case EMITTER_ENVMAP: {
        size_t idx[4];
        float w[4];
        int n = envmap_eval_weights(e, uv, idx, w);
        vec3 le = v3s(0.f);
        for (int k = 0; k < n; k++) {
            const float *t = e->env_texels + 3 * idx[k];
            le = vadd(le, vscale(v3(t[0], t[1], t[2]), w[k]));
            /* radiance = scale * sum_k w_k texel_k */
            if (e->grad_env && w[k] != 0.f)
                add3(e->grad_env + 3 * idx[k], vscale(g, w[k] * e->env_scale));
        }
        if (e->grad_scale)
            atomic_add_float(e->grad_scale, vdot(g, le));
        return;
    }
    }
}

/* Adds g (per channel, with respect to the looked-up grid value) into a
 * grid's gradient through the trilinear weights of the lookup at p. */
static void scatter_grid(const grid *gr, vec3 p, vec3 g)
{
    int64_t off[8];
    float w[8];
    int n = grid_eval_weights(gr, p, off, w);
    for (int k = 0; k < n; k++) {
        if (off[k] < 0 || w[k] == 0.f)
            continue;
        if (gr->channels == 1)
            atomic_add_float(gr->grad + off[k], w[k] * (g.x + g.y + g.z));
        else
            add3(gr->grad + off[k], vscale(g, w[k]));
    }
}

int medium_wants_sigma_t(const medium *m)
{
    return m->grad_scale || (m->type == MEDIUM_HOMOGENEOUS ? m->grad_sigma_t != NULL : m->sigma_t_grid->grad != NULL);
}

int medium_wants_albedo(const medium *m)
{
    return m->albedo_grid ? m->albedo_grid->grad != NULL : m->grad_albedo != NULL;
}

void scatter_sigma_t(const medium *m, vec3 p, vec3 g, uint64_t *nonfinite)
{
    if (!medium_wants_sigma_t(m) || !finite_or_count(g, nonfinite))
        return;
    /* sigma_t = scale * (value or grid lookup) */
    if (m->type == MEDIUM_HOMOGENEOUS) {
        if (m->grad_sigma_t)
            add3(m->grad_sigma_t, vscale(g, m->scale));
        if (m->grad_scale)
            atomic_add_float(m->grad_scale, vdot(g, m->sigma_t));
        return;
    }
    const grid *gr = m->sigma_t_grid;
    if (gr->grad)
        scatter_grid(gr, p, vscale(g, m->scale));
    if (m->grad_scale) {
        float v[3];
        grid_eval(gr, p, v);
        atomic_add_float(m->grad_scale, gr->channels == 3 ? g.x * v[0] + g.y * v[1] + g.z * v[2]
                                                          : (g.x + g.y + g.z) * v[0]);
    }
}

void scatter_albedo(const medium *m, vec3 p, vec3 g, uint64_t *nonfinite)
{
    if (!medium_wants_albedo(m) || !finite_or_count(g, nonfinite))
        return;
    if (m->albedo_grid)
        scatter_grid(m->albedo_grid, p, g);
    else
        add3(m->grad_albedo, g);
}

/* Adds g, a gradient with respect to a point held at the hit's barycentrics
 * (attached to its triangle), into the triangle's vertices. */
void scatter_mesh_point_attached(const surface_hit *h, vec3 g, uint64_t *nonfinite)
{
    if (!visfinite(g)) {
        (*nonfinite)++;
        return;
    }
    const shape *s = h->shape;
    const uint32_t *t = s->indices + 3 * (size_t)h->prim;
    float b[3] = {1.f - h->bary.x - h->bary.y, h->bary.x, h->bary.y};
    for (int j = 0; j < 3; j++) {
        float *d = s->grad_positions + 3 * (size_t)t[j];
        atomic_add_float(d, b[j] * g.x), atomic_add_float(d + 1, b[j] * g.y), atomic_add_float(d + 2, b[j] * g.z);
    }
}

/* The same for the camera ray's hit, which slides along the ray (d) as its
 * triangle moves: dx = d (n . dm) / (n . d), dm the motion of the point at
 * the hit's barycentrics, n the face's normal (adjoint/moving.c,
 * sliding_backward), so m takes n (d . g) / (n . d). */
void scatter_mesh_point_sliding(const surface_hit *h, vec3 d, vec3 g, uint64_t *nonfinite)
{
    const shape *s = h->shape;
    const uint32_t *t = s->indices + 3 * (size_t)h->prim;
    vec3 c[3];
    for (int j = 0; j < 3; j++) {
        const float *q = s->positions + 3 * (size_t)t[j];
        c[j] = v3(q[0], q[1], q[2]);
    }
    vec3 n = vnormalize(vcross(vsub(c[1], c[0]), vsub(c[2], c[0])));
    float nd = vdot(n, d);
    if (!(fabsf(nd) > 1e-7f))
        return; /* the ray grazes the surface */
    scatter_mesh_point_attached(h, vscale(n, vdot(d, g) / nd), nonfinite);
}

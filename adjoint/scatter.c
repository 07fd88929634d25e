#include "scatter.h"

#include <math.h>
#include <string.h>

#include "core/params.h"
#include "transport/edges.h"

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

/* Adds the gradient of a face's unit normal (g) into its vertices:
 * n = N / |N|, N = e1 x e2, dn = (I - n n^T) dN / |N|, and q . (a x b)
 * moves the differential onto each vertex. */
static void scatter_face_normal(const shape *s, uint32_t face, vec3 g)
{
    const uint32_t *t = s->indices + 3 * (size_t)face;
    vec3 v[3];
    for (int k = 0; k < 3; k++)
        v[k] = v3(s->positions[3 * t[k]], s->positions[3 * t[k] + 1], s->positions[3 * t[k] + 2]);
    vec3 e1 = vsub(v[1], v[0]), e2 = vsub(v[2], v[0]), N = vcross(e1, e2);
    float len = vlen(N);
    if (!(len > 0.f))
        return;
    vec3 n = vscale(N, 1.f / len);
    vec3 q = vscale(vsub(g, vscale(n, vdot(n, g))), 1.f / len);
    vec3 gv[3] = {vcross(q, vsub(e2, e1)), vcross(e2, q), vcross(q, e1)};
    for (int k = 0; k < 3; k++)
        add3(s->grad_positions + 3 * (size_t)t[k], gv[k]);
}

/* The angle of face f at its corner c (the weight of its normal in the
 * vertex normal there, as transport/scene_load.c computes them). */
static float corner_angle(const shape *s, uint32_t f, int c)
{
    const uint32_t *t = s->indices + 3 * (size_t)f;
    const float *p = s->positions + 3 * (size_t)t[c], *a = s->positions + 3 * (size_t)t[(c + 1) % 3],
                *b = s->positions + 3 * (size_t)t[(c + 2) % 3];
    vec3 u = vnormalize(v3(a[0] - p[0], a[1] - p[1], a[2] - p[2]));
    vec3 w = vnormalize(v3(b[0] - p[0], b[1] - p[1], b[2] - p[2]));
    return acosf(clampf(vdot(u, w), -1.f, 1.f));
}

void scatter_surface_normal(const surface_hit *hit, vec3 g, uint64_t *nonfinite)
{
    const shape *s = hit->shape;
    if (s->type != SHAPE_MESH || !s->grad_positions || !finite_or_count(g, nonfinite))
        return;
    const uint32_t *t = s->indices + 3 * (size_t)hit->prim;
    if (!s->normals || !s->edges) {
        /* Face normals: the shading normal is the triangle's (or its reverse). */
        vec3 v[3];
        for (int k = 0; k < 3; k++)
            v[k] = v3(s->positions[3 * t[k]], s->positions[3 * t[k] + 1], s->positions[3 * t[k] + 2]);
        vec3 N = vcross(vsub(v[1], v[0]), vsub(v[2], v[0]));
        scatter_face_normal(s, hit->prim, vdot(N, hit->sh.n) < 0.f ? vneg(g) : g);
        return;
    }
    /* Interpolated vertex normals: n_s = m / |m|, m = sum_k b_k n_k, each
     * n_k the normalised angle-weighted sum of its faces' normals (angles
     * held fixed: exact for rigid motions, first order otherwise). */
    if (s->flip_normals)
        g = vneg(g);
    vec3 v[3], nk[3];
    for (int k = 0; k < 3; k++) {
        v[k] = v3(s->positions[3 * t[k]], s->positions[3 * t[k] + 1], s->positions[3 * t[k] + 2]);
        nk[k] = v3(s->normals[3 * t[k]], s->normals[3 * t[k] + 1], s->normals[3 * t[k] + 2]);
    }
    vec3 N = vcross(vsub(v[1], v[0]), vsub(v[2], v[0]));
    float area2 = vdot(N, N);
    if (!(area2 > 0.f))
        return;
    float b1 = vdot(vcross(vsub(hit->p, v[0]), vsub(v[2], v[0])), N) / area2;
    float b2 = vdot(vcross(vsub(v[1], v[0]), vsub(hit->p, v[0])), N) / area2;
    float b[3] = {1.f - b1 - b2, b1, b2};
    vec3 m = vadd(vadd(vscale(nk[0], b[0]), vscale(nk[1], b[1])), vscale(nk[2], b[2]));
    float mlen = vlen(m);
    if (!(mlen > 0.f))
        return;
    vec3 ns = vscale(m, 1.f / mlen);
    vec3 gm = vscale(vsub(g, vscale(ns, vdot(ns, g))), 1.f / mlen);
    const mesh_edges *e = s->edges;
    for (int k = 0; k < 3; k++) {
        uint32_t vk = t[k];
        /* The unnormalised vertex normal, rebuilt from its faces. */
        vec3 Nk = v3s(0.f);
        for (uint32_t i = e->vertex_face_start[vk]; i < e->vertex_face_start[vk + 1]; i++) {
            uint32_t f = e->vertex_faces[i];
            const uint32_t *tf = s->indices + 3 * (size_t)f;
            int c = tf[0] == vk ? 0 : tf[1] == vk ? 1 : 2;
            const float *p0 = s->positions + 3 * (size_t)tf[0], *p1 = s->positions + 3 * (size_t)tf[1],
                        *p2 = s->positions + 3 * (size_t)tf[2];
            vec3 fn = vnormalize(vcross(v3(p1[0] - p0[0], p1[1] - p0[1], p1[2] - p0[2]),
                                        v3(p2[0] - p0[0], p2[1] - p0[1], p2[2] - p0[2])));
            if (visfinite(fn))
                Nk = vadd(Nk, vscale(fn, corner_angle(s, f, c)));
        }
        float Nlen = vlen(Nk);
        if (!(Nlen > 0.f))
            continue;
        vec3 n = vscale(Nk, 1.f / Nlen);
        vec3 gnk = vscale(gm, b[k]);
        vec3 gN = vscale(vsub(gnk, vscale(n, vdot(n, gnk))), 1.f / Nlen);
        for (uint32_t i = e->vertex_face_start[vk]; i < e->vertex_face_start[vk + 1]; i++) {
            uint32_t f = e->vertex_faces[i];
            const uint32_t *tf = s->indices + 3 * (size_t)f;
            int c = tf[0] == vk ? 0 : tf[1] == vk ? 1 : 2;
            scatter_face_normal(s, f, vscale(gN, corner_angle(s, f, c)));
        }
    }
}

void scatter_surface_point(const surface_hit *hit, vec3 d, vec3 g, uint64_t *nonfinite)
{
    const shape *s = hit->shape;
    if (s->type != SHAPE_MESH || !s->grad_positions || !finite_or_count(g, nonfinite))
        return;
    const uint32_t *t = s->indices + 3 * (size_t)hit->prim;
    vec3 v[3];
    for (int k = 0; k < 3; k++)
        v[k] = v3(s->positions[3 * t[k]], s->positions[3 * t[k] + 1], s->positions[3 * t[k] + 2]);
    vec3 N = vcross(vsub(v[1], v[0]), vsub(v[2], v[0]));
    float area2 = vdot(N, N), nd = vdot(N, d);
    if (!(area2 > 0.f) || nd == 0.f)
        return;
    /* Barycentrics of the hit from sub-triangle areas. */
    float b1 = vdot(vcross(vsub(hit->p, v[0]), vsub(v[2], v[0])), N) / area2;
    float b2 = vdot(vcross(vsub(v[1], v[0]), vsub(hit->p, v[0])), N) / area2;
    float b[3] = {1.f - b1 - b2, b1, b2};
    /* With N unnormalised, d n^T / (n . d) = d N^T / (N . d). */
    vec3 gn = vscale(N, vdot(g, d) / nd);
    for (int k = 0; k < 3; k++)
        add3(s->grad_positions + 3 * (size_t)t[k], vscale(gn, b[k]));
}

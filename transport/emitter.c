/* Emitters with Mitsuba 3's conventions: area lights on shapes (front side
 * only), point, spot, projector, directional, constant and lat-long
 * environment maps. Next-event estimation picks an emitter by its
 * sampling_weight, as Mitsuba does (uniformly by default). */
#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "core/sampling.h"
#include "scene.h"

/* ---------------------------------------------------------------- envmap */

/* Mitsuba's lat-long mapping: u = phi / 2pi with phi = atan2(x, -z),
 * v = theta / pi with theta = acos(y), in the emitter's local frame. */
static vec2 envmap_direction_to_uv(vec3 d)
{
    float u = atan2f(d.x, -d.z) * INV_TWO_PI_F;
    float v = acosf(clampf(d.y, -1.f, 1.f)) * INV_PI_F;
    return (vec2){u - floorf(u), v};
}

static vec3 envmap_uv_to_direction(vec2 uv, float *sin_theta)
{
    float theta = uv.y * PI_F, phi = uv.x * 2.f * PI_F;
    float st = sinf(theta);
    *sin_theta = st;
    return v3(sinf(phi) * st, cosf(theta), -cosf(phi) * st);
}

static vec3 envmap_texel(const emitter *e, int x, int y)
{
    x %= e->env_width;
    const float *t = e->env_texels + 3 * ((size_t)y * e->env_width + x);
    return vscale(v3(t[0], t[1], t[2]), e->env_scale);
}

/* Bilinear lookup as Mitsuba's envmap: texel x is centred at u = (x + 0.5) / w
 * and wraps around; rows sit at v = y / (h - 1), so the first and last rows
 * lie on the poles. */
static vec3 envmap_lookup(const emitter *e, vec2 uv)
{
    int w = e->env_width, h = e->env_height;
    float x = uv.x * (float)w - 0.5f;
    x -= floorf(x / (float)w) * (float)w;
    float y = clampf(uv.y, 0.f, 1.f) * (float)(h - 1);
    int ix = (int)x, iy = (int)y;
    if (ix >= w)
        ix = w - 1;
    if (iy > h - 2)
        iy = h - 2;
    float ax = x - (float)ix, ay = y - (float)iy;
    vec3 c00 = envmap_texel(e, ix, iy), c10 = envmap_texel(e, ix + 1, iy);
    vec3 c01 = envmap_texel(e, ix, iy + 1), c11 = envmap_texel(e, ix + 1, iy + 1);
    vec3 top = vadd(vscale(c00, 1.f - ax), vscale(c10, ax));
    vec3 bottom = vadd(vscale(c01, 1.f - ax), vscale(c11, ax));
    return vadd(vscale(top, 1.f - ay), vscale(bottom, ay));
}

vec2 emitter_env_uv(const emitter *e, vec3 d)
{
    return envmap_direction_to_uv(vnormalize(mat4_vector(&e->to_local, d)));
}

int envmap_eval_weights(const emitter *e, vec2 uv, size_t idx[4], float w[4])
{
    /* The texels and weights envmap_lookup blends (before the scale). */
    int width = e->env_width, h = e->env_height;
    float x = uv.x * (float)width - 0.5f;
    x -= floorf(x / (float)width) * (float)width;
    float y = clampf(uv.y, 0.f, 1.f) * (float)(h - 1);
    int ix = (int)x, iy = (int)y;
    if (ix >= width)
        ix = width - 1;
    if (iy > h - 2)
        iy = h - 2;
    float ax = x - (float)ix, ay = y - (float)iy;
    for (int k = 0; k < 4; k++) {
        int tx = (ix + (k & 1)) % width, ty = iy + (k >> 1);
        idx[k] = (size_t)ty * width + tx;
        w[k] = ((k & 1) ? ax : 1.f - ax) * ((k >> 1) ? ay : 1.f - ay);
    }
    return 4;
}

pbdr_status emitter_envmap_prepare(pbdr_context *ctx, emitter *e)
{
    /* Piecewise-constant sampling over w x h cells of the uv square. A cell's
     * weight bounds the bilinear radiance inside it (max over the texels that
     * touch it) times sin(theta) at its centre, so the density is positive
     * wherever the radiance is: unbiased whatever the map. */
    int w = e->env_width, h = e->env_height;
    float *weights = malloc((size_t)w * h * sizeof *weights);
    if (!weights)
        return pbdr_fail(ctx, PBDR_ERROR_OUT_OF_MEMORY, "envmap: out of memory");
    for (int y = 0; y < h; y++) {
        float v0 = (float)y / (float)h, v1 = (float)(y + 1) / (float)h;
        int r0 = (int)floorf(v0 * (float)(h - 1)), r1 = (int)ceilf(v1 * (float)(h - 1));
        float sin_theta = sinf(((float)y + 0.5f) / (float)h * PI_F);
        for (int x = 0; x < w; x++) {
            float lum = 0.f;
            for (int r = r0; r <= r1 && r < h; r++)
                for (int dx = -1; dx <= 1; dx++)
                    lum = maxf(lum, vlum(envmap_texel(e, (x + dx + w) % w, r)));
            weights[(size_t)y * w + x] = lum * sin_theta;
        }
    }
    distrib2d_free(&e->env_distrib);
    pbdr_status st = distrib2d_build(ctx, &e->env_distrib, weights, w, h);
    free(weights);
    if (st == PBDR_OK)
        e->env_distrib_version = e->version;
    return st;
}

/* ------------------------------------------------------ spot, projector */

float emitter_spot_falloff(const emitter *e, vec3 d, vec2 *uv, float *d_cutoff, float *d_beam)
{
    const float deg = PI_F / 180.f;
    float c = e->cutoff_angle * deg, bw = e->beam_width * deg;
    vec3 l = vnormalize(mat4_vector(&e->to_local, d));
    float cos_theta = l.z;
    if (uv) {
        float k = 0.5f / (l.z * tanf(c));
        *uv = (vec2){0.5f + l.x * k, 0.5f + l.y * k};
    }
    float falloff = 0.f, dc = 0.f, db = 0.f;
    if (cos_theta > cosf(c)) {
        if (cos_theta >= cosf(bw)) {
            falloff = 1.f;
        } else {
            /* The linear ramp in angle between beam_width and cutoff_angle. */
            float theta = acosf(clampf(cos_theta, -1.f, 1.f)), w = c - bw;
            falloff = (c - theta) / w;
            dc = (theta - bw) / (w * w) * deg;
            db = (c - theta) / (w * w) * deg;
        }
    }
    if (d_cutoff)
        *d_cutoff = dc;
    if (d_beam)
        *d_beam = db;
    return falloff;
}

/* The intensity a spot sends along d: intensity * texture(uv) * falloff. */
static vec3 spot_intensity(const emitter *e, vec3 d, vec2 *uv)
{
    float falloff = emitter_spot_falloff(e, d, uv, NULL, NULL);
    if (!(falloff > 0.f))
        return v3s(0.f);
    vec3 le = vscale(e->intensity, falloff);
    return e->spot_texture ? vmul(le, texture_eval_uv(e->spot_texture, *uv)) : le;
}

/* A projector's image coordinates of the camera-space point l (z > 0), as
 * projector.cpp's perspective projection of its texture: u = (1 - x / (z t))
 * / 2, v = (1 - a y / (z t)) / 2. Returns 0 outside [0, 1]^2. */
static int projector_uv(const emitter *e, vec3 l, vec2 *uv)
{
    if (!(l.z > 0.f))
        return 0;
    float t = e->projector_tan_half_x;
    uv->x = 0.5f * (1.f - l.x / (l.z * t));
    uv->y = 0.5f * (1.f - e->projector_aspect * l.y / (l.z * t));
    return uv->x >= 0.f && uv->x <= 1.f && uv->y >= 0.f && uv->y <= 1.f;
}

/* ------------------------------------------------------------ evaluation */

vec3 emitter_eval_area(const emitter *e, const surface_hit *hit, vec3 w)
{
    if (vdot(hit->sh.n, w) <= 0.f)
        return v3s(0.f);
    return texture_eval(e->radiance, hit);
}

vec3 emitter_eval_environment(const emitter *e, vec3 d)
{
    if (e->type == EMITTER_CONSTANT)
        return e->constant_radiance;
    vec3 local = vnormalize(mat4_vector(&e->to_local, d));
    return envmap_lookup(e, envmap_direction_to_uv(local));
}

static float envmap_pdf_local(const emitter *e, vec3 local)
{
    vec2 uv = envmap_direction_to_uv(local);
    float sin_theta = sqrtf(maxf(local.x * local.x + local.z * local.z, 1e-12f));
    return distrib2d_pdf(&e->env_distrib, uv) / (2.f * PI_F * PI_F * sin_theta);
}

float emitter_pdf_environment(const pbdr_scene *sc, vec3 d)
{
    const emitter *e = sc->environment;
    if (!e)
        return 0.f;
    float select = e->select_pdf;
    if (e->type == EMITTER_CONSTANT)
        return select * INV_FOUR_PI_F;
    return select * envmap_pdf_local(e, vnormalize(mat4_vector(&e->to_local, d)));
}

float emitter_pdf_area(const pbdr_scene *sc, vec3 ref_p, const surface_hit *hit)
{
    vec3 d = vsub(hit->p, ref_p);
    float dist2 = vdot(d, d);
    float cos_l = fabsf(vdot(hit->ng, d)) / sqrtf(dist2);
    if (cos_l <= 0.f)
        return 0.f;
    return dist2 * hit->shape->emitter->select_pdf / (cos_l * hit->shape->area);
}

int emitter_sample_delta(const emitter *e, vec3 x, emitter_sample *out)
{
    memset(out, 0, sizeof *out);
    out->emitter = e;
    float select = e->select_pdf;
    switch (e->type) {
    case EMITTER_POINT: {
        vec3 d = vsub(e->position, x);
        float dist2 = vdot(d, d), dist = sqrtf(dist2);
        if (!(dist > 0.f))
            return 0;
        out->wo = vscale(d, 1.f / dist);
        out->dist = dist;
        out->pdf = select;
        out->delta = 1;
        out->le = e->intensity;
        out->factor = 1.f / (dist2 * select);
        out->weight = vscale(e->intensity, out->factor);
        return 1;
    }
    case EMITTER_SPOT: {
        vec3 d = vsub(e->position, x);
        float dist2 = vdot(d, d), dist = sqrtf(dist2);
        if (!(dist > 0.f))
            return 0;
        out->wo = vscale(d, 1.f / dist);
        vec3 le = spot_intensity(e, vneg(out->wo), &out->uv);
        out->dist = dist;
        out->pdf = select;
        out->delta = 1;
        out->le = le;
        out->factor = 1.f / (dist2 * select);
        out->weight = vscale(le, out->factor);
        return !visblack(le);
    }
    case EMITTER_PROJECTOR: {
        /* projector.cpp: irradiance E(uv) on the image plane z = 1 becomes
         * pi scale E / (z^2 cos) at a point of depth z seen at angle theta
         * off the axis (dist^2 cos^3 = z^2 cos: the inverse of a pinhole's
         * importance, so that a constant image lights a plane at z = 1 with
         * irradiance pi scale E). The axis n is to_world's z column, as
         * projector.cpp takes it (unnormalised). */
        vec3 l = mat4_point(&e->to_local, x);
        if (!projector_uv(e, l, &out->uv))
            return 0;
        vec3 d = vsub(e->position, x);
        float dist = vlen(d);
        if (!(dist > 0.f))
            return 0;
        out->wo = vscale(d, 1.f / dist);
        vec3 n = mat4_vector(&e->to_world, v3(0, 0, 1));
        float cos_axis = -vdot(n, out->wo);
        out->dist = dist;
        out->pdf = select;
        out->delta = 1;
        out->le = vscale(texture_eval_uv(e->projector_image, out->uv), e->env_scale);
        out->factor = PI_F / (l.z * l.z * cos_axis * select);
        out->weight = vscale(out->le, out->factor);
        return isfinite(out->factor) && out->factor > 0.f && !visblack(out->le);
    }
    case EMITTER_DIRECTIONAL:
        out->wo = vneg(e->direction);
        out->dist = INFINITY;
        out->pdf = select;
        out->delta = 1;
        out->le = e->irradiance;
        out->factor = 1.f / select;
        out->weight = vscale(e->irradiance, out->factor);
        return 1;
    default:
        return 0;
    }
}

/* -------------------------------------- derivatives with respect to x */

/* d <g, texture(uv)> / d uv of a spot's or projector's image at a bare uv. */
static vec2 image_uv_grad(const texture *t, vec2 uv, vec3 g)
{
    surface_hit at;
    memset(&at, 0, sizeof at);
    at.uv = uv;
    texture_lookup_grad acc;
    memset(&acc, 0, sizeof acc);
    texture_lookup_backward(t, &at, g, &acc);
    return acc.uv;
}

/* d <K, le(d)> / d d of a spot's intensity * texture(uv) * falloff along
 * the world direction d the light travels: both see d in the spot's frame,
 * l = A d / |A d| (A: to_local). The falloff ramp is (c - theta) / (c - bw),
 * theta = acos(l.z); the texture's uv = 1/2 + l.xy / (2 l.z tan c). */
static vec3 spot_direction_grad(const emitter *e, vec3 d, vec3 K)
{
    const float deg = PI_F / 180.f;
    vec2 uv;
    float falloff = emitter_spot_falloff(e, d, &uv, NULL, NULL);
    if (!(falloff > 0.f))
        return v3s(0.f);
    vec3 Ad = mat4_vector(&e->to_local, d);
    float len = vlen(Ad);
    vec3 l = vscale(Ad, 1.f / len), g_l = v3s(0.f);
    vec3 tex = e->spot_texture ? texture_eval_uv(e->spot_texture, uv) : v3s(1.f);
    float c = e->cutoff_angle * deg, bw = e->beam_width * deg;
    if (falloff < 1.f && l.z < cosf(bw)) {
        float sin_theta = safe_sqrtf(1.f - l.z * l.z);
        if (sin_theta > 0.f)
            g_l.z += vdot(K, vmul(e->intensity, tex)) / ((c - bw) * sin_theta);
    }
    if (e->spot_texture) {
        vec2 g_uv = image_uv_grad(e->spot_texture, uv, vscale(vmul(K, e->intensity), falloff));
        float k = 0.5f / (l.z * tanf(c));
        g_l = vadd(g_l, v3(g_uv.x * k, g_uv.y * k, -(g_uv.x * l.x + g_uv.y * l.y) * k / l.z));
    }
    vec3 g_Ad = vscale(vsub(g_l, vscale(l, vdot(l, g_l))), 1.f / len);
    return mat4_normal(&e->to_local, g_Ad); /* A^T g */
}

vec3 emitter_delta_weight_grad(const emitter *e, vec3 x, vec3 K)
{
    emitter_sample es;
    if (!emitter_sample_delta(e, x, &es) || e->type == EMITTER_DIRECTIONAL)
        return v3s(0.f);
    float S = vdot(K, es.weight), dist = es.dist;
    vec3 wo = es.wo; /* from x to the light */
    if (e->type == EMITTER_POINT || e->type == EMITTER_SPOT) {
        /* factor = 1 / (select dist^2): d log / d x = 2 wo / dist */
        vec3 g = vscale(wo, 2.f * S / dist);
        if (e->type == EMITTER_SPOT) {
            /* the light travels along d = -wo: d d / d x = (I - wo wo^T) / dist */
            vec3 g_d = spot_direction_grad(e, vneg(wo), vscale(K, es.factor));
            g = vadd(g, vscale(vsub(g_d, vscale(wo, vdot(wo, g_d))), 1.f / dist));
        }
        return g;
    }
    /* projector: weight = scale image(uv(l)) pi / (select l.z^2 cos_axis),
     * l = to_local x (affine), cos_axis = -n . wo with n to_world's z column;
     * uv = ((1 - l.x / (l.z t)) / 2, (1 - a l.y / (l.z t)) / 2). */
    vec3 l = mat4_point(&e->to_local, x), n = mat4_vector(&e->to_world, v3(0, 0, 1));
    float t = e->projector_tan_half_x, a = e->projector_aspect, cos_axis = -vdot(n, wo);
    vec2 g_uv = image_uv_grad(e->projector_image, es.uv, vscale(K, e->env_scale * es.factor));
    vec3 g_l = v3(-0.5f * g_uv.x / (l.z * t), -0.5f * a * g_uv.y / (l.z * t),
                  0.5f * (g_uv.x * l.x + a * g_uv.y * l.y) / (l.z * l.z * t) - 2.f * S / l.z);
    /* d cos_axis / d x = (I - wo wo^T) n / dist (wo = (position - x) / dist) */
    vec3 g = vscale(vsub(n, vscale(wo, vdot(wo, n))), -S / (cos_axis * dist));
    return vadd(g, mat4_normal(&e->to_local, g_l));
}

int emitter_sample_direction(const pbdr_scene *sc, const surface_hit *ref, vec3 u, emitter_sample *out)
{
    memset(out, 0, sizeof *out);
    if (sc->emitter_count == 0)
        return 0;
    float u_reuse;
    size_t n = sc->emitter_count, idx;
    if (sc->emitter_pick.count) {
        idx = distrib1d_sample(&sc->emitter_pick, u.x, &u_reuse);
    } else { /* equal weights */
        idx = (size_t)(u.x * (float)n);
        if (idx >= n)
            idx = n - 1;
        u_reuse = u.x * (float)n - (float)idx;
    }
    const emitter *e = sc->emitters[idx];
    out->emitter = e;
    float select = e->select_pdf;
    if (!(select > 0.f))
        return 0;
    switch (e->type) {
    case EMITTER_AREA: {
        vec3 nl;
        vec2 uv;
        float pdf_area;
        surface_hit *lh = &out->light;
        vec3 p = shape_sample_point(e->shape, (vec2){u.y, u.z}, u_reuse, &nl, &uv, &lh->prim, &lh->bary, &pdf_area);
        vec3 d = vsub(p, ref->p);
        float dist2 = vdot(d, d), dist = sqrtf(dist2);
        if (!(dist > 0.f))
            return 0;
        d = vscale(d, 1.f / dist);
        float cos_l = -vdot(nl, d);
        if (cos_l <= 0.f)
            return 0;
        lh->p = p;
        lh->ng = nl;
        lh->sh = frame_from_normal(nl);
        lh->shape = e->shape;
        lh->uv = uv;
        vec3 le = emitter_eval_area(e, lh, vneg(d));
        out->wo = d;
        out->dist = dist;
        out->pdf = select * pdf_area * dist2 / cos_l;
        /* A point seen edge-on (e.g. from the emitter's own plane): its
         * density overflows and the MIS weight would be inf / inf. */
        if (!(out->pdf < INFINITY))
            return 0;
        out->le = le;
        out->factor = 1.f / out->pdf;
        out->uv = uv;
        out->light_n = nl;
        out->weight = vscale(le, out->factor);
        return !visblack(le);
    }
    case EMITTER_POINT:
    case EMITTER_SPOT:
    case EMITTER_PROJECTOR:
    case EMITTER_DIRECTIONAL:
        return emitter_sample_delta(e, ref->p, out);
    case EMITTER_CONSTANT: {
        vec3 d = warp_uniform_sphere((vec2){u.y, u.z});
        out->wo = d;
        out->dist = INFINITY;
        out->pdf = select * INV_FOUR_PI_F;
        out->le = e->constant_radiance;
        out->factor = 1.f / out->pdf;
        out->weight = vscale(e->constant_radiance, out->factor);
        return 1;
    }
    case EMITTER_ENVMAP: {
        float pdf_uv, sin_theta;
        vec2 uv = distrib2d_sample(&e->env_distrib, (vec2){u.y, u.z}, &pdf_uv);
        vec3 local = envmap_uv_to_direction(uv, &sin_theta);
        if (pdf_uv <= 0.f || sin_theta <= 1e-6f)
            return 0;
        out->wo = vnormalize(mat4_vector(&e->to_world, local));
        out->dist = INFINITY;
        out->pdf = select * envmap_pdf_local(e, local);
        vec3 le = envmap_lookup(e, uv);
        out->le = le;
        out->factor = 1.f / out->pdf;
        out->uv = uv;
        out->weight = vscale(le, out->factor);
        return out->pdf > 0.f && !visblack(le);
    }
    }
    return 0;
}

void emitter_free(emitter *e)
{
    if (!e)
        return;
    free(e->id);
    free(e->env_texels);
    distrib2d_free(&e->env_distrib);
    free(e);
}

/* Textures: constants and bitmaps looked up by surface uv (Mitsuba's
 * `bitmap`: texel centres at (i + 0.5) / width, row 0 at v = 0). */
#include "texture.h"

#include <math.h>

#include "core/params.h"
#include "scene.h"

static int texture_wrap_index(int i, int n, texture_wrap wrap)
{
    switch (wrap) {
    case TEXTURE_CLAMP:
        return i < 0 ? 0 : (i >= n ? n - 1 : i);
    case TEXTURE_MIRROR: {
        int period = 2 * n;
        int m = i % period;
        if (m < 0)
            m += period;
        return m < n ? m : period - 1 - m;
    }
    case TEXTURE_REPEAT:
    default: {
        int m = i % n;
        return m < 0 ? m + n : m;
    }
    }
}

static vec3 texture_texel(const texture *tex, int x, int y)
{
    x = texture_wrap_index(x, tex->width, tex->wrap);
    y = texture_wrap_index(y, tex->height, tex->wrap);
    const float *t = tex->texels + (size_t)tex->channels * ((size_t)y * tex->width + x);
    return tex->channels == 1 ? v3s(t[0]) : v3(t[0], t[1], t[2]);
}

static vec3 bitmap_eval(const texture *tex, vec2 uv)
{
    const float *m = tex->uv_transform;
    float u = m[0] * uv.x + m[1] * uv.y + m[2];
    float v = m[3] * uv.x + m[4] * uv.y + m[5];
    float x = u * (float)tex->width - 0.5f, y = v * (float)tex->height - 0.5f;
    if (tex->filter == TEXTURE_NEAREST)
        return texture_texel(tex, (int)floorf(x + 0.5f), (int)floorf(y + 0.5f));
    float fx = floorf(x), fy = floorf(y);
    float ax = x - fx, ay = y - fy;
    int ix = (int)fx, iy = (int)fy;
    vec3 c00 = texture_texel(tex, ix, iy), c10 = texture_texel(tex, ix + 1, iy);
    vec3 c01 = texture_texel(tex, ix, iy + 1), c11 = texture_texel(tex, ix + 1, iy + 1);
    vec3 top = vadd(vscale(c00, 1.f - ax), vscale(c10, ax));
    vec3 bottom = vadd(vscale(c01, 1.f - ax), vscale(c11, ax));
    return vadd(vscale(top, 1.f - ay), vscale(bottom, ay));
}

vec3 texture_eval(const texture *tex, const surface_hit *hit)
{
    if (tex->kind == TEXTURE_CONSTANT)
        return tex->channels == 1 ? v3s(tex->value.x) : tex->value;
    return bitmap_eval(tex, hit->uv);
}

float texture_eval1(const texture *tex, const surface_hit *hit)
{
    if (tex->kind == TEXTURE_CONSTANT)
        return tex->value.x;
    return bitmap_eval(tex, hit->uv).x;
}

int texture_eval_weights(const texture *tex, vec2 uv, size_t idx[4], float w[4])
{
    if (tex->kind == TEXTURE_CONSTANT)
        return 0;
    const float *m = tex->uv_transform;
    float u = m[0] * uv.x + m[1] * uv.y + m[2];
    float v = m[3] * uv.x + m[4] * uv.y + m[5];
    float x = u * (float)tex->width - 0.5f, y = v * (float)tex->height - 0.5f;
    if (tex->filter == TEXTURE_NEAREST) {
        int ix = texture_wrap_index((int)floorf(x + 0.5f), tex->width, tex->wrap);
        int iy = texture_wrap_index((int)floorf(y + 0.5f), tex->height, tex->wrap);
        idx[0] = (size_t)iy * tex->width + ix;
        w[0] = 1.f;
        return 1;
    }
    float fx = floorf(x), fy = floorf(y);
    float ax = x - fx, ay = y - fy;
    for (int k = 0; k < 4; k++) {
        int ix = texture_wrap_index((int)fx + (k & 1), tex->width, tex->wrap);
        int iy = texture_wrap_index((int)fy + (k >> 1), tex->height, tex->wrap);
        idx[k] = (size_t)iy * tex->width + ix;
        w[k] = ((k & 1) ? ax : 1.f - ax) * ((k >> 1) ? ay : 1.f - ay);
    }
    return 4;
}

static void add_channels(float *dst, int channels, vec3 g)
{
    atomic_add_float(dst, g.x);
    if (channels == 3) {
        atomic_add_float(dst + 1, g.y);
        atomic_add_float(dst + 2, g.z);
    }
}

void texture_backward(const texture *tex, const surface_hit *hit, vec3 g, uint64_t *nonfinite)
{
    if (!texture_wants_grad(tex))
        return;
    if (!(tex->channels == 1 ? isfinite(g.x) : visfinite(g))) {
        (*nonfinite)++;
        return;
    }
    if (tex->kind == TEXTURE_CONSTANT) {
        add_channels(tex->grad, tex->channels, g);
        return;
    }
    size_t idx[4];
    float w[4];
    int n = texture_eval_weights(tex, hit->uv, idx, w);
    for (int k = 0; k < n; k++)
        if (w[k] != 0.f)
            add_channels(tex->grad + (size_t)tex->channels * idx[k], tex->channels, vscale(g, w[k]));
}

void texture_eval_uv_grad(const texture *tex, const surface_hit *hit, vec3 *d_du, vec3 *d_dv)
{
    *d_du = *d_dv = v3s(0.f);
    if (tex->kind == TEXTURE_CONSTANT || tex->filter == TEXTURE_NEAREST)
        return;
    const float *m = tex->uv_transform;
    vec2 uv = hit->uv;
    float u = m[0] * uv.x + m[1] * uv.y + m[2];
    float v = m[3] * uv.x + m[4] * uv.y + m[5];
    float x = u * (float)tex->width - 0.5f, y = v * (float)tex->height - 0.5f;
    float fx = floorf(x), fy = floorf(y);
    float ax = x - fx, ay = y - fy;
    int ix = (int)fx, iy = (int)fy;
    vec3 c00 = texture_texel(tex, ix, iy), c10 = texture_texel(tex, ix + 1, iy);
    vec3 c01 = texture_texel(tex, ix, iy + 1), c11 = texture_texel(tex, ix + 1, iy + 1);
    /* d/dx and d/dy of the bilinear blend, then x = width u', y = height v'
     * with (u', v') the transformed uv. */
    vec3 dx = vadd(vscale(vsub(c10, c00), 1.f - ay), vscale(vsub(c11, c01), ay));
    vec3 dy = vadd(vscale(vsub(c01, c00), 1.f - ax), vscale(vsub(c11, c10), ax));
    dx = vscale(dx, (float)tex->width);
    dy = vscale(dy, (float)tex->height);
    *d_du = vadd(vscale(dx, m[0]), vscale(dy, m[3]));
    *d_dv = vadd(vscale(dx, m[1]), vscale(dy, m[4]));
}

/* Textures as Mitsuba 3 looks them up: constants; bitmaps by surface uv
 * (Dr.Jit's Texture: texel centres at (i + 0.5) / width, row 0 at v = 0;
 * nearest filtering reads texel floor(uv * res)); checkerboards choose one of
 * two textures by the square of uv; mesh attributes interpolate the hit
 * triangle's vertex values or read its face's; volumes look a grid up at the
 * hit's world position. */
#include "texture.h"

#include <math.h>
#include <string.h>
#include <stdlib.h>

#include "core/params.h"
#include "media/grid.h"
#include "scene.h"

/* Dr.Jit's tex_wrap: repeat is the Euclidean modulo; mirror reflects every
 * other period, so index -1 reads texel 0 and index n texel n - 1 (the edge
 * texel is repeated at the mirror line); clamp keeps the edge texel. */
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

/* floor(x) as an int; coordinates beyond +-2^30 texels (where float uv has
 * no sub-texel precision left) are clamped so that the conversion and the
 * wrap arithmetic cannot overflow. */
static int floor_to_int(float x)
{
    return (int)floorf(fminf(fmaxf(x, -1073741824.f), 1073741824.f));
}

static vec2 texture_to_uv(const texture *tex, vec2 uv)
{
    const float *m = tex->uv_transform;
    return (vec2){m[0] * uv.x + m[1] * uv.y + m[2], m[3] * uv.x + m[4] * uv.y + m[5]};
}

/* ----------------------------------------------------------------- bitmap */

static vec3 texture_texel(const texture *tex, int x, int y)
{
    x = texture_wrap_index(x, tex->width, tex->wrap);
    y = texture_wrap_index(y, tex->height, tex->wrap);
    const float *t = tex->texels + (size_t)tex->channels * ((size_t)y * tex->width + x);
    return tex->channels == 1 ? v3s(t[0]) : v3(t[0], t[1], t[2]);
}

/* Where a bilinear lookup at uv lands: the texel (ix, iy) below and left
 * of the transformed point (texel centres at (i + 0.5) / res) and the
 * fractions (ax, ay) towards the next ones. */
typedef struct bilinear_site {
    int ix, iy;
    float ax, ay;
} bilinear_site;

static bilinear_site bitmap_site(const texture *tex, vec2 uv)
{
    vec2 p = texture_to_uv(tex, uv);
    float x = p.x * (float)tex->width - 0.5f, y = p.y * (float)tex->height - 0.5f;
    float fx = floorf(x), fy = floorf(y);
    return (bilinear_site){floor_to_int(x), floor_to_int(y), x - fx, y - fy};
}

/* The texel a nearest-filtered lookup at uv reads. */
static void nearest_texel(const texture *tex, vec2 uv, int *ix, int *iy)
{
    vec2 p = texture_to_uv(tex, uv);
    *ix = floor_to_int(p.x * (float)tex->width);
    *iy = floor_to_int(p.y * (float)tex->height);
}

static vec3 bitmap_eval(const texture *tex, vec2 uv)
{
    if (tex->filter == TEXTURE_NEAREST) {
        int ix, iy;
        nearest_texel(tex, uv, &ix, &iy);
        return texture_texel(tex, ix, iy);
    }
    bilinear_site b = bitmap_site(tex, uv);
    vec3 c00 = texture_texel(tex, b.ix, b.iy), c10 = texture_texel(tex, b.ix + 1, b.iy);
    vec3 c01 = texture_texel(tex, b.ix, b.iy + 1), c11 = texture_texel(tex, b.ix + 1, b.iy + 1);
    vec3 top = vadd(vscale(c00, 1.f - b.ax), vscale(c10, b.ax));
    vec3 bottom = vadd(vscale(c01, 1.f - b.ax), vscale(c11, b.ax));
    return vadd(vscale(top, 1.f - b.ay), vscale(bottom, b.ay));
}

/* ----------------------------------------------------------- checkerboard */

/* Mitsuba's checkerboard: per axis, whether the fractional part of the
 * transformed uv exceeds 1/2. Its eval (colours) shows color0 where both
 * axes agree, its eval_1 (scalars) where they differ — so a scalar
 * checkerboard has its squares swapped against a colour one; pbdr follows
 * Mitsuba's code. */
static const texture *checkerboard_square(const texture *tex, vec2 uv)
{
    vec2 p = texture_to_uv(tex, uv);
    int same = (p.x - floorf(p.x) > 0.5f) == (p.y - floorf(p.y) > 0.5f);
    return (tex->channels == 3 ? same : !same) ? tex->color0 : tex->color1;
}

/* --------------------------------------------------------- mesh attribute */

/* The attribute a lookup at hit reads, or NULL when it reads zero: as
 * Mitsuba's Mesh::eval_attribute(_1), a shape without the attribute (or not
 * a mesh) reads zero, a colour reads a 1-channel (broadcast) or 3-channel
 * attribute, a scalar a 1-channel one; other channel counts read zero. */
static const mesh_attribute *attribute_read(const texture *tex, const surface_hit *hit)
{
    if (!hit->shape)
        return NULL;
    const mesh_attribute *a = shape_find_attribute(hit->shape, tex->attribute);
    if (!a || !(a->channels == 1 || (a->channels == 3 && tex->channels == 3)))
        return NULL;
    return a;
}

static vec3 mesh_attribute_eval(const texture *tex, const surface_hit *hit)
{
    const mesh_attribute *a = attribute_read(tex, hit);
    if (!a)
        return v3s(0.f);
    float v[MESH_ATTRIBUTE_MAX_CHANNELS];
    shape_attribute_eval(a, hit, v);
    return vscale(a->channels == 1 ? v3s(v[0]) : v3(v[0], v[1], v[2]), tex->scale);
}

/* ----------------------------------------------------------------- volume */

/* Mitsuba's gridvolume eval (colours) and eval_1 (scalars): a 1-channel grid
 * is broadcast, a 3-channel one read as RGB or as its luminance. */
static vec3 volume_eval(const texture *tex, const surface_hit *hit)
{
    float v[3];
    grid_eval(tex->volume, hit->p, v);
    if (tex->volume->channels == 1)
        return v3s(v[0]);
    vec3 c = v3(v[0], v[1], v[2]);
    return tex->channels == 1 ? v3s(vlum(c)) : c;
}

/* ------------------------------------------------------------- evaluation */

/* The kinds looked up by more than the hit's uv. */
static vec3 texture_eval_at_hit(const texture *tex, const surface_hit *hit)
{
    switch (tex->kind) {
    case TEXTURE_CHECKERBOARD:
        return texture_eval(checkerboard_square(tex, hit->uv), hit);
    case TEXTURE_MESH_ATTRIBUTE:
        return mesh_attribute_eval(tex, hit);
    case TEXTURE_VOLUME:
        return volume_eval(tex, hit);
    default:
        return bitmap_eval(tex, hit->uv);
    }
}

vec3 texture_eval(const texture *tex, const surface_hit *hit)
{
    if (tex->kind == TEXTURE_CONSTANT)
        return tex->channels == 1 ? v3s(tex->value.x) : tex->value;
    if (tex->kind != TEXTURE_BITMAP)
        return texture_eval_at_hit(tex, hit);
    return bitmap_eval(tex, hit->uv);
}

vec3 texture_eval_uv(const texture *tex, vec2 uv)
{
    surface_hit at;
    memset(&at, 0, sizeof at);
    at.uv = uv;
    return texture_eval(tex, &at);
}

float texture_eval1(const texture *tex, const surface_hit *hit)
{
    if (tex->kind == TEXTURE_CONSTANT)
        return tex->value.x;
    if (tex->kind != TEXTURE_BITMAP)
        return texture_eval_at_hit(tex, hit).x;
    return bitmap_eval(tex, hit->uv).x;
}

/* The bilinear blend's partial derivatives along the texel axes (x = u' W
 * - 1/2, y = v' H - 1/2 with (u', v') the transformed uv) at a hit's uv,
 * per channel: what both the uv gradient of a lookup and Mitsuba's
 * eval_1_grad are made of. */
static void bitmap_texel_partials(const texture *tex, vec2 uv, vec3 *dx, vec3 *dy)
{
    bilinear_site b = bitmap_site(tex, uv);
    vec3 c00 = texture_texel(tex, b.ix, b.iy), c10 = texture_texel(tex, b.ix + 1, b.iy);
    vec3 c01 = texture_texel(tex, b.ix, b.iy + 1), c11 = texture_texel(tex, b.ix + 1, b.iy + 1);
    *dx = vadd(vscale(vsub(c10, c00), 1.f - b.ay), vscale(vsub(c11, c01), b.ay));
    *dy = vadd(vscale(vsub(c01, c00), 1.f - b.ax), vscale(vsub(c11, c10), b.ax));
}

static int bitmap_is_smooth(const texture *tex)
{
    return tex->kind == TEXTURE_BITMAP && tex->filter == TEXTURE_BILINEAR;
}

vec2 texture_eval1_grad(const texture *tex, const surface_hit *hit)
{
    if (!bitmap_is_smooth(tex))
        return (vec2){0.f, 0.f};
    vec3 dx, dy;
    bitmap_texel_partials(tex, hit->uv, &dx, &dy);
    /* Mitsuba's order: through the uv transform by its transpose, then
     * scaled by the resolution (the chain rule, texture_lookup_backward,
     * scales first: the two differ only when the transform mixes the axes
     * of a non-square texture). */
    const float *m = tex->uv_transform;
    return (vec2){(float)tex->width * (m[0] * dx.x + m[3] * dy.x), (float)tex->height * (m[1] * dx.x + m[4] * dy.x)};
}

int texture_eval_weights(const texture *tex, vec2 uv, size_t idx[4], float w[4])
{
    if (tex->kind != TEXTURE_BITMAP)
        return 0;
    if (tex->filter == TEXTURE_NEAREST) {
        int ix, iy;
        nearest_texel(tex, uv, &ix, &iy);
        idx[0] = (size_t)texture_wrap_index(iy, tex->height, tex->wrap) * tex->width +
                 texture_wrap_index(ix, tex->width, tex->wrap);
        w[0] = 1.f;
        return 1;
    }
    bilinear_site b = bitmap_site(tex, uv);
    for (int k = 0; k < 4; k++) {
        int ix = texture_wrap_index(b.ix + (k & 1), tex->width, tex->wrap);
        int iy = texture_wrap_index(b.iy + (k >> 1), tex->height, tex->wrap);
        idx[k] = (size_t)iy * tex->width + ix;
        w[k] = ((k & 1) ? b.ax : 1.f - b.ax) * ((k >> 1) ? b.ay : 1.f - b.ay);
    }
    return 4;
}

/* --------------------------------------------------------------- gradients */

int texture_wants_grad(const texture *tex)
{
    if (!tex)
        return 0;
    switch (tex->kind) {
    case TEXTURE_CHECKERBOARD:
        return texture_wants_grad(tex->color0) || texture_wants_grad(tex->color1);
    case TEXTURE_MESH_ATTRIBUTE:
        for (size_t i = 0; i < tex->attribute_grad_count; i++)
            if (*tex->attribute_grads[i])
                return 1;
        return 0;
    case TEXTURE_VOLUME:
        return tex->volume->grad != NULL;
    default:
        return tex->grad != NULL;
    }
}

static void add_channels(float *dst, int channels, vec3 g)
{
    atomic_add_float(dst, g.x);
    if (channels == 3) {
        atomic_add_float(dst + 1, g.y);
        atomic_add_float(dst + 2, g.z);
    }
}

/* d value / d (attribute values): scale times the barycentric weight of each
 * corner (vertex attributes) or 1 (face attributes); a 1-channel attribute
 * broadcast to a colour collects the three channels' derivatives. */
static void mesh_attribute_backward(const texture *tex, const surface_hit *hit, vec3 g)
{
    const mesh_attribute *a = attribute_read(tex, hit);
    const shape *s = hit->shape;
    float *grad = a && s->attribute_grad ? s->attribute_grad[a - s->attributes] : NULL;
    if (!grad)
        return;
    int ch = a->channels;
    vec3 ga = vscale(ch == 3 || tex->channels == 1 ? g : v3s(g.x + g.y + g.z), tex->scale);
    if (mesh_attribute_is_face(a)) {
        add_channels(grad + (size_t)ch * hit->prim, ch, ga);
        return;
    }
    const uint32_t *tri = s->indices + 3 * (size_t)hit->prim;
    float w[3] = {1.f - hit->bary.x - hit->bary.y, hit->bary.x, hit->bary.y};
    for (int k = 0; k < 3; k++)
        if (w[k] != 0.f)
            add_channels(grad + (size_t)ch * tri[k], ch, vscale(ga, w[k]));
}

/* d value / d voxel: the trilinear weight, per channel; a scalar lookup of
 * a 3-channel grid is its luminance, so each channel takes its luminance
 * coefficient. */
static void volume_backward(const texture *tex, const surface_hit *hit, vec3 g)
{
    const grid *gr = tex->volume;
    int64_t off[8];
    float w[8];
    int n = grid_eval_weights(gr, hit->p, off, w);
    vec3 gv;
    if (gr->channels == 1)
        gv = v3s(tex->channels == 3 ? g.x + g.y + g.z : g.x);
    else
        gv = tex->channels == 3 ? g : vscale(v3(0.212671f, 0.715160f, 0.072169f), g.x);
    for (int k = 0; k < n; k++)
        if (off[k] >= 0 && w[k] != 0.f)
            add_channels(gr->grad + off[k], gr->channels, vscale(gv, w[k]));
}

void texture_backward(const texture *tex, const surface_hit *hit, vec3 g, uint64_t *nonfinite)
{
    if (!texture_wants_grad(tex))
        return;
    if (!(tex->channels == 1 ? isfinite(g.x) : visfinite(g))) {
        (*nonfinite)++;
        return;
    }
    switch (tex->kind) {
    case TEXTURE_CONSTANT:
        add_channels(tex->grad, tex->channels, g);
        return;
    case TEXTURE_CHECKERBOARD:
        texture_backward(checkerboard_square(tex, hit->uv), hit, g, nonfinite);
        return;
    case TEXTURE_MESH_ATTRIBUTE:
        mesh_attribute_backward(tex, hit, g);
        return;
    case TEXTURE_VOLUME:
        volume_backward(tex, hit, g);
        return;
    case TEXTURE_BITMAP:
        break;
    }
    size_t idx[4];
    float w[4];
    int n = texture_eval_weights(tex, hit->uv, idx, w);
    for (int k = 0; k < n; k++)
        if (w[k] != 0.f)
            add_channels(tex->grad + (size_t)tex->channels * idx[k], tex->channels, vscale(g, w[k]));
}

/* texture_eval1_grad is grad = (W (m0 dx + m3 dy), H (m1 dx + m4 dy)) with
 * dx, dy linear in the four texels f00, f10, f01, f11 (in the order of
 * texture_eval_weights). */
void texture_grad_backward(const texture *tex, const surface_hit *hit, vec2 g, uint64_t *nonfinite)
{
    if (!texture_wants_grad(tex) || !bitmap_is_smooth(tex))
        return;
    if (!isfinite(g.x) || !isfinite(g.y)) {
        (*nonfinite)++;
        return;
    }
    size_t idx[4];
    float w[4];
    texture_eval_weights(tex, hit->uv, idx, w);
    bilinear_site b = bitmap_site(tex, hit->uv);
    const float *m = tex->uv_transform;
    float gdx = (float)tex->width * m[0] * g.x + (float)tex->height * m[1] * g.y;
    float gdy = (float)tex->width * m[3] * g.x + (float)tex->height * m[4] * g.y;
    float ax = b.ax, ay = b.ay;
    float d[4] = {-(1.f - ay) * gdx - (1.f - ax) * gdy, (1.f - ay) * gdx - ax * gdy, -ay * gdx + (1.f - ax) * gdy,
                  ay * gdx + ax * gdy};
    for (int k = 0; k < 4; k++)
        add_channels(tex->grad + (size_t)tex->channels * idx[k], tex->channels, v3s(d[k]));
}

void texture_free(texture *tex)
{
    if (!tex)
        return;
    free(tex->texels);
    free(tex->attribute);
    free(tex->attribute_grads);
    if (tex->volume) {
        grid_free(tex->volume);
        free(tex->volume);
    }
    free(tex);
}

/* d value / d voxel position of a volume lookup at p, per channel of the
 * value texture_eval returns, contracted with g (the luminance of a
 * 3-channel grid for a scalar texture, as volume_eval). */
static vec3 volume_position_grad(const texture *tex, const surface_hit *hit, vec3 g)
{
    const grid *gr = tex->volume;
    float d[3 * 3];
    if (!grid_eval_gradient(gr, hit->p, d))
        return v3s(0.f);
    vec3 gc; /* d <g, value> / d (grid channel c) */
    if (gr->channels == 1)
        gc = v3(tex->channels == 3 ? g.x + g.y + g.z : g.x, 0.f, 0.f);
    else
        gc = tex->channels == 3 ? g : vscale(v3(0.212671f, 0.715160f, 0.072169f), g.x);
    vec3 out = v3s(0.f);
    for (int c = 0; c < gr->channels; c++)
        out = vmadd(out, v3(d[3 * c], d[3 * c + 1], d[3 * c + 2]), vcomp(gc, c));
    return out;
}

void texture_lookup_backward(const texture *tex, const surface_hit *hit, vec3 g, texture_lookup_grad *acc)
{
    switch (tex->kind) {
    case TEXTURE_CONSTANT:
        return;
    case TEXTURE_CHECKERBOARD:
        /* the square is piecewise constant in uv: its own texture's lookup moves */
        texture_lookup_backward(checkerboard_square(tex, hit->uv), hit, g, acc);
        return;
    case TEXTURE_MESH_ATTRIBUTE: {
        const mesh_attribute *a = attribute_read(tex, hit);
        if (!a || mesh_attribute_is_face(a))
            return;
        /* value = scale (b0 v0 + b1 v1 + b2 v2), b0 = 1 - b1 - b2 */
        const uint32_t *tri = hit->shape->indices + 3 * (size_t)hit->prim;
        int ch = a->channels;
        const float *v0 = a->data + (size_t)ch * tri[0], *v1 = a->data + (size_t)ch * tri[1],
                    *v2 = a->data + (size_t)ch * tri[2];
        vec3 d1, d2;
        if (ch == 1) {
            d1 = v3s(v1[0] - v0[0]), d2 = v3s(v2[0] - v0[0]);
        } else {
            d1 = v3(v1[0] - v0[0], v1[1] - v0[1], v1[2] - v0[2]);
            d2 = v3(v2[0] - v0[0], v2[1] - v0[1], v2[2] - v0[2]);
        }
        vec3 gs = vscale(tex->channels == 1 ? v3(g.x, 0.f, 0.f) : g, tex->scale);
        acc->bary.x += vdot(gs, d1);
        acc->bary.y += vdot(gs, d2);
        return;
    }
    case TEXTURE_VOLUME:
        acc->p = vadd(acc->p, volume_position_grad(tex, hit, g));
        return;
    case TEXTURE_BITMAP:
        break;
    }
    if (!bitmap_is_smooth(tex))
        return;
    vec3 dx, dy;
    bitmap_texel_partials(tex, hit->uv, &dx, &dy);
    if (tex->channels == 1)
        g = v3(g.x, 0.f, 0.f);
    /* x = W u' - 1/2, y = H v' - 1/2, (u', v') = M uv + c */
    const float *m = tex->uv_transform;
    float gx = (float)tex->width * vdot(g, dx), gy = (float)tex->height * vdot(g, dy);
    acc->uv.x += m[0] * gx + m[3] * gy;
    acc->uv.y += m[1] * gx + m[4] * gy;
}

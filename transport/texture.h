/* Textures: the spatially varying inputs of BSDFs and area emitters.
 * A texture is looked up at a surface hit (uv today; mesh attributes and
 * volumes need the hit's other fields) and is either RGB (colours) or
 * scalar (roughness, blend weights): its use decides its channel count when
 * the scene is built. The adjoint scatters d loss / d (looked-up value)
 * back through the same lookup (texture_backward). */
#ifndef PBDR_TRANSPORT_TEXTURE_H
#define PBDR_TRANSPORT_TEXTURE_H

#include <stddef.h>
#include <stdint.h>

#include "core/vecmath.h"

typedef struct surface_hit surface_hit;

typedef enum texture_kind { TEXTURE_CONSTANT, TEXTURE_BITMAP } texture_kind;
typedef enum texture_filter { TEXTURE_BILINEAR, TEXTURE_NEAREST } texture_filter;
typedef enum texture_wrap { TEXTURE_REPEAT, TEXTURE_MIRROR, TEXTURE_CLAMP } texture_wrap;

typedef struct texture {
    texture_kind kind;
    int channels;            /* 3 (RGB) or 1 (scalar: value.x, one texel value) */
    vec3 value;              /* TEXTURE_CONSTANT */
    int width, height;       /* TEXTURE_BITMAP: linear texels, row 0 at v = 0 */
    float *texels;           /* channels * width * height */
    texture_filter filter;
    texture_wrap wrap;
    float uv_transform[6];   /* 2x3 affine map applied to uv before lookup */
    uint64_t version;        /* bumped when value or texels change */
    float *grad;             /* gradient of value / texels when enabled, else NULL */
} texture;

/* The RGB value at a hit (a scalar texture is broadcast). */
vec3 texture_eval(const texture *tex, const surface_hit *hit);

/* The value of a scalar texture at a hit. */
float texture_eval1(const texture *tex, const surface_hit *hit);

/* The texels (indices into texels / channels) and weights a lookup at uv
 * blends: 4 for bilinear, 1 for nearest filtering; 0 for constants. */
int texture_eval_weights(const texture *tex, vec2 uv, size_t idx[4], float w[4]);

/* Whether the texture's gradient is enabled. */
static inline int texture_wants_grad(const texture *tex) { return tex && tex->grad; }

/* Adds g = d loss / d (the value looked up at hit) into the texture's
 * gradient through the lookup's own weights (atomic: threads share it).
 * Scalar textures take g.x. Non-finite g is dropped and counted in
 * *nonfinite. No-op when the gradient is not enabled. */
void texture_backward(const texture *tex, const surface_hit *hit, vec3 g, uint64_t *nonfinite);

/* The derivatives of texture_eval with respect to the hit's uv (for a point
 * that slides over its surface): of the bilinear interpolation, through the
 * texture's uv transform, into *d_du and *d_dv (a scalar texture is
 * broadcast); 0 for constants and nearest filtering (piecewise constant). */
void texture_eval_uv_grad(const texture *tex, const surface_hit *hit, vec3 *d_du, vec3 *d_dv);

#endif

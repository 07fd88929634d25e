/* Textures: the spatially varying inputs of BSDFs and area emitters, as
 * Mitsuba 3's texture plugins (src/textures/): constants, `bitmap` (looked
 * up by the hit's uv), `checkerboard` (two textures in alternating squares of
 * uv), `mesh_attribute` (a vertex or face attribute of the mesh hit, by the
 * hit's triangle and barycentrics) and `volume` (a grid looked up at the
 * hit's world position). A texture is either RGB (colours) or scalar
 * (roughness, blend weights): its use decides its channel count when the
 * scene is built. The adjoint scatters d loss / d (looked-up value) back
 * through the same lookup (texture_backward): into the texels, the
 * checkerboard square's own texture, the mesh's attribute values, or the
 * grid's voxels. */
#ifndef PBDR_TRANSPORT_TEXTURE_H
#define PBDR_TRANSPORT_TEXTURE_H

#include <stddef.h>
#include <stdint.h>

#include "core/vecmath.h"

typedef struct surface_hit surface_hit;
typedef struct grid grid;

typedef enum texture_kind {
    TEXTURE_CONSTANT, TEXTURE_BITMAP, TEXTURE_CHECKERBOARD, TEXTURE_MESH_ATTRIBUTE, TEXTURE_VOLUME
} texture_kind;
typedef enum texture_filter { TEXTURE_BILINEAR, TEXTURE_NEAREST } texture_filter;
typedef enum texture_wrap { TEXTURE_REPEAT, TEXTURE_MIRROR, TEXTURE_CLAMP } texture_wrap;

typedef struct texture {
    texture_kind kind;
    int channels;            /* 3 (RGB) or 1 (scalar: value.x, one texel value) */
    vec3 value;              /* TEXTURE_CONSTANT */
    int width, height;       /* TEXTURE_BITMAP: linear texels, row 0 (the file's top row) at v = 0 */
    float *texels;           /* channels * width * height */
    texture_filter filter;
    texture_wrap wrap;
    float uv_transform[6];   /* BITMAP, CHECKERBOARD: `to_uv`, a 2x3 affine map applied to uv before lookup */
    const struct texture *color0, *color1; /* CHECKERBOARD: the squares' textures (same channels) */
    char *attribute;         /* MESH_ATTRIBUTE: the attribute's name (vertex_... or face_...) */
    float scale;             /* MESH_ATTRIBUTE: Mitsuba's `scale` */
    /* MESH_ATTRIBUTE: the gradient slots of every mesh attribute of that
     * name (shape.attribute_grad entries), for texture_wants_grad */
    float ***attribute_grads;
    size_t attribute_grad_count;
    grid *volume;            /* TEXTURE_VOLUME: the gridvolume (owned) */
    uint64_t version;        /* bumped when value or texels change */
    float *grad;             /* gradient of value / texels when enabled, else NULL */
} texture;

/* The RGB value at a hit (a scalar texture is broadcast). */
vec3 texture_eval(const texture *tex, const surface_hit *hit);

/* The RGB value at a bare uv, for lookups that have no surface (spot and
 * projector images): only for textures looked up by uv alone. */
vec3 texture_eval_uv(const texture *tex, vec2 uv);

/* Whether a lookup needs more of a hit than its uv (mesh attributes: the
 * triangle and barycentrics; volumes: the position). */
static inline int texture_needs_surface(const texture *tex)
{
    return tex->kind == TEXTURE_MESH_ATTRIBUTE || tex->kind == TEXTURE_VOLUME;
}

/* The value of a scalar texture at a hit. */
float texture_eval1(const texture *tex, const surface_hit *hit);

/* d value / d uv of a scalar texture at a hit as Mitsuba's eval_1_grad
 * computes it (which bump maps need): the derivative of a bitmap's bilinear
 * interpolation, through its uv transform and then scaled by the resolution
 * (the chain rule of texture_lookup_backward scales first; they differ only
 * when the transform mixes the axes of a non-square texture); 0 for
 * constants and nearest filtering (bump maps take bitmaps and constants
 * only, as Mitsuba's eval_1_grad exists only for those). */
vec2 texture_eval1_grad(const texture *tex, const surface_hit *hit);

/* The adjoint of texture_eval1_grad: adds g . d(uv gradient) / d(texel)
 * into the gradient of the texels the lookup at hit reads. */
void texture_grad_backward(const texture *tex, const surface_hit *hit, vec2 g, uint64_t *nonfinite);

/* The texels (indices into texels / channels) and weights a bitmap lookup
 * at uv blends: 4 for bilinear, 1 for nearest filtering; 0 for textures
 * without texels of their own (constants, checkerboards, mesh attributes,
 * volumes). */
int texture_eval_weights(const texture *tex, vec2 uv, size_t idx[4], float w[4]);

/* Whether any gradient the texture's lookups feed is enabled (its own, a
 * checkerboard square's, a mesh attribute's, its grid's). */
int texture_wants_grad(const texture *tex);

/* Adds g = d loss / d (the value looked up at hit) into the gradients of
 * what the lookup read, through its own weights (atomic: threads share
 * them): a constant's value, the blended texels, the texture of the
 * checkerboard square hit, the attribute values of the triangle's vertices
 * (barycentric weights) or of its face, the grid's voxels (trilinear
 * weights; voxels a sparse grid does not store have no gradient). Scalar
 * textures take g.x. Non-finite g is dropped and counted in *nonfinite.
 * No-op when no gradient is enabled. */
void texture_backward(const texture *tex, const surface_hit *hit, vec3 g, uint64_t *nonfinite);

/* Frees what a texture owns and the texture itself. */
void texture_free(texture *tex);

/* Where a lookup at a hit looks: its uv (bitmaps, checkerboards), its
 * barycentric coordinates (b1, b2) on its triangle (mesh attributes) and its
 * world position (volumes). A point that slides over its surface changes all
 * three; one attached to a moving triangle keeps uv and barycentrics and
 * moves its position (adjoint/moving.c). */
typedef struct texture_lookup_grad {
    vec2 uv, bary;
    vec3 p;
} texture_lookup_grad;

/* Adds the gradient of <g, texture_eval(tex, hit)> with respect to the
 * lookup's coordinates into *acc (a scalar texture takes g.x, as in
 * texture_backward): a bitmap's bilinear interpolation through its uv
 * transform (0 for nearest filtering, piecewise constant), the texture of
 * the checkerboard square hit (the choice of square is piecewise constant),
 * a vertex attribute's interpolation (a face attribute is constant on its
 * triangle), a volume's trilinear interpolation; 0 for constants. */
void texture_lookup_backward(const texture *tex, const surface_hit *hit, vec3 g, texture_lookup_grad *acc);

#endif

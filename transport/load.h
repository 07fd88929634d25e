/* The scene builder's internals, shared by the loaders of each plugin kind
 * (transport/load_*.c): the builder state, parameter keys (Mitsuba's
 * traverse() paths) and the helpers every plugin uses. Only transport/
 * includes this. */
#ifndef PBDR_TRANSPORT_LOAD_H
#define PBDR_TRANSPORT_LOAD_H

#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "core/params.h"
#include "core/xml.h"
#include "scene.h"

typedef struct builder {
    pbdr_context *ctx;
    xml_document *doc;
    pbdr_scene *sc;
    size_t shape_cap, bsdf_cap, texture_cap, emitter_cap, sensor_cap, medium_cap, group_cap;
    bsdf *default_bsdf;          /* Mitsuba's default: diffuse 0.5 */
    bsdf *default_emitter_bsdf;  /* ... and for emitting shapes: diffuse 0 */
    char key[512];      /* parameter key of the object being built (Mitsuba traverse path) */
    size_t unnamed;     /* counter for objects without id or parent */
    /* Named children a plugin read (claim_child), until check_children
     * looks at their parent. */
    const xml_child **claimed;
    size_t claimed_count, claimed_cap;
    /* mesh_attribute textures and their nodes, matched with the meshes'
     * attributes once every shape is built (mesh_attributes_add_params). */
    struct attribute_texture { texture *tex; const xml_node *node; } *attribute_textures;
    size_t attribute_texture_count, attribute_texture_cap;
} builder;

#define GROW(arr, count, cap)                                                      \
    do {                                                                           \
        if ((count) == (cap)) {                                                    \
            size_t ncap_ = (cap) ? 2 * (cap) : 8;                                  \
            void *p_ = realloc((arr), ncap_ * sizeof *(arr));                      \
            if (!p_)                                                               \
                return pbdr_fail(b->ctx, PBDR_ERROR_OUT_OF_MEMORY, "out of memory"); \
            (arr) = p_;                                                            \
            (cap) = ncap_;                                                         \
        }                                                                          \
    } while (0)

static inline vec3 to_vec3(const double v[3]) { return v3((float)v[0], (float)v[1], (float)v[2]); }
static inline mat4 to_mat4(const double m[16])
{
    mat4 r;
    memcpy(r.m, m, sizeof r.m);
    return r;
}

/* ---- parameter keys and errors (scene_load.c) ---- */

/* Registers a parameter under "<current key>.<suffix>". */
pbdr_status add_param(builder *b, const char *suffix, pbdr_param_kind kind, float *data, size_t size,
                      const int shape[3], uint64_t *version, float lo, float hi, void *owner, float **grad_slot);
/* Marks the parameter registered last as one whose gradient is refused
 * (why: a static string, e.g. "the Fresnel term's derivative is not implemented"). */
void refuse_grad_of_last_param(builder *b, const char *why);
/* Enters an object (sets the builder's key from its id or its role in the
 * parent, remembering the parent's key in saved) and leaves it again; an
 * object with an id nested under a parent also answers to the parent's path. */
void key_push(builder *b, const xml_node *n, const char *role, char *saved);
pbdr_status key_pop(builder *b, const xml_node *n, const char *role, const char *saved);
/* Builds a top-level object under its own key: its id, or "<name>_<index>". */
pbdr_status build_top_level(builder *b, xml_node *n, const char *name, size_t index,
                            pbdr_status (*build)(builder *, xml_node *));
/* "FILE:LINE: <tag> '<type>': what" */
pbdr_status node_fail(builder *b, const xml_node *n, pbdr_status st, const char *what);
/* Records that the plugin read child c (a named texture, through
 * texture_param). */
pbdr_status claim_child(builder *b, const xml_child *c);
/* Every child must be one of allowed_tags or a named child the plugin read
 * (claim_child); this reports the first other one, e.g. a texture on a
 * parameter the plugin does not take as a texture, or of an unknown name. */
pbdr_status check_children(builder *b, xml_node *n, const char *const *allowed_tags);

/* ---- textures (load_texture.c) ---- */
/* channels: 3 for colours, 1 for scalars (value.x). */
pbdr_status constant_texture(builder *b, int channels, vec3 value, const texture **out);
/* A top-level texture no plugin referenced: built as a colour texture, so
 * that its file and properties are checked all the same. */
pbdr_status build_unused_texture(builder *b, xml_node *n);
/* Once every shape is built: each mesh's attributes as parameters
 * `<id>.<name>` (as Mitsuba's Mesh::traverse; not for shapegroup members,
 * which have no parameters), and each mesh_attribute texture linked to them;
 * a mesh_attribute texture no mesh can feed (no attribute of that name with
 * channels its use reads) is an error. */
pbdr_status mesh_attributes_add_params(builder *b);
/* A parameter that may be given as a value (rgb / spectrum / float for
 * colours, float for scalars) or as a nested (or referenced) texture with
 * that name (claimed for check_children); values must lie in [lo, hi].
 * Registered as `<name>.value`, or as the texture's own parameters
 * (`<name>.data` of a bitmap, `<name>.color0.value` of a checkerboard, ...);
 * no_grad (NULL: differentiable) says why its gradient is refused. */
pbdr_status texture_param(builder *b, xml_query *q, const char *name, int channels, vec3 def, float lo, float hi,
                          const char *no_grad, const texture **out);
/* texture_param for a given nested (or referenced) texture child, whatever
 * its name: registered under `role` (Mitsuba's traverse name). */
pbdr_status texture_param_node(builder *b, xml_query *q, xml_child *c, const char *role, int channels, float lo,
                               float hi, const char *no_grad, const texture **out);
/* Whether the plugin gives the parameter, as a property or a nested texture. */
int param_given(const xml_query *q, const char *name);
/* A colour parameter that may be given as rgb / spectrum / float or as a
 * nested (or referenced) texture with that name; values must lie in [0, hi].
 * A spectrum is converted as a reflectance when hi <= 1, as light on an
 * emitter, else as an unbounded quantity (xml_reflectance, xml_color). */
pbdr_status color_param(builder *b, xml_query *q, const char *name, vec3 def, float hi, const texture **out);
/* A scalar parameter (roughness, weights): a float or a nested texture
 * (an RGB image gives its luminance); values must lie in [lo, hi]. */
pbdr_status float_param(builder *b, xml_query *q, const char *name, float def, float lo, float hi,
                        const texture **out);

/* ---- plugins (load_bsdf.c, load_emitter.c, load_medium.c, load_shape.c, load_sensor.c) ---- */
pbdr_status add_bsdf(builder *b, bsdf **out);
pbdr_status build_bsdf(builder *b, xml_node *n, const char *role, const bsdf **out);
/* The roughness of a microfacet material (alpha; alpha_u / alpha_v too when
 * anisotropic), its distribution and visible-normal sampling flag. */
pbdr_status microfacet_param(builder *b, xml_query *q, int anisotropic, microfacet_params *out);
/* attached: the shape an area emitter is nested in (NULL at top level). */
pbdr_status build_emitter(builder *b, xml_node *n, shape *attached);
/* Once every shape is built: points area emitters at their (final) shapes
 * and reports top-level area emitters no shape referenced. */
pbdr_status emitters_finish(builder *b);
pbdr_status build_medium(builder *b, xml_node *n, const char *role, const medium **out);
/* A `gridvolume` node's grid, placed in the world (media and volume
 * textures); bounded: a heterogeneous medium's sigma_t, zero outside the
 * world box of the volume's cube (see load_medium.c). */
pbdr_status build_gridvolume(builder *b, xml_node *n, int bounded, grid **out);
pbdr_status build_shape(builder *b, xml_node *n);
pbdr_status build_sensor(builder *b, xml_node *n);
/* A <sampler> directly in <scene>: its parameters are checked; it takes
 * effect where a sensor references it (<ref id=.../>), as in Mitsuba. */
pbdr_status build_top_level_sampler(builder *b, xml_node *n);
/* Mitsuba's parse_fov: fov (with fov_axis) or focal_length of a projective
 * camera or projector whose image has the given aspect, as tan(fov_x / 2). */
pbdr_status parse_fov(xml_query *q, double aspect, double *tan_half_x);
/* Once the shape array no longer moves: has_null_surfaces, and every mesh's vertex positions as
 * `<id>.vertex_positions`; and the shapes' derived data after a write. */
pbdr_status shapes_add_params(builder *b);
pbdr_status shapes_prepare(pbdr_context *ctx, pbdr_scene *sc);
/* Frees what a shape owns (not the shape itself), and a shapegroup. */
void shape_release(shape *s);
void shape_group_free(shape_group *g);

#endif

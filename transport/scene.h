/* The loaded scene: shapes in an Embree BVH, BSDFs, textures, emitters,
 * sensors and the integrator settings, built from a Mitsuba XML tree. */
#ifndef PBDR_TRANSPORT_SCENE_H
#define PBDR_TRANSPORT_SCENE_H

#include <embree3/rtcore.h>
#include <stddef.h>
#include <stdint.h>

#include "core/context.h"
#include "core/distrib.h"
#include "core/image.h"
#include "core/mesh_io.h"
#include "core/params.h"
#include "core/vecmath.h"
#include "bsdf.h"
#include "medium.h"
#include "texture.h"

/* ------------------------------------------------------------------ shapes */

typedef enum shape_type {
    SHAPE_MESH, SHAPE_SPHERE, SHAPE_DISK, SHAPE_CYLINDER, SHAPE_SDFGRID, SHAPE_LINEAR_CURVE, SHAPE_BSPLINE_CURVE,
    SHAPE_INSTANCE
} shape_type;

typedef struct emitter emitter;
typedef struct shape_group shape_group;
typedef struct sdf_grid sdf_grid;

typedef struct shape {
    shape_type type;
    char *id;                 /* id attribute or a generated name */
    /* SHAPE_MESH (world space, or the group's space for a shapegroup member) */
    size_t vertex_count, face_count;
    float *positions;         /* 3N */
    float *normals;           /* 3N or NULL (face normals) */
    float *uvs;               /* 2N or NULL */
    uint32_t *indices;        /* 3F */
    mesh_attribute *attributes; /* Mitsuba's mesh attributes (vertex_color, face_weight, ...) */
    size_t attribute_count;
    float **attribute_grad;   /* per attribute: the gradient of `<id>.<name>` when enabled, else NULL */
    uint64_t attribute_version; /* bumped when attribute values are written */
    /* SHAPE_SPHERE */
    vec3 center;
    float radius;             /* also SHAPE_CYLINDER */
    float length;             /* SHAPE_CYLINDER: axis length */
    /* The analytic shapes' object space: SHAPE_SPHERE the unit sphere (its
     * uv frame), SHAPE_DISK the unit disk at z = 0, SHAPE_CYLINDER the open
     * tube x^2 + y^2 = 1, 0 <= z <= 1, SHAPE_SDFGRID the unit cube,
     * SHAPE_INSTANCE the group's space. */
    mat4 to_world, to_object;
    vec3 disk_normal;
    int flip_normals;         /* analytic shapes: after Mitsuba's flip for mirroring transforms */
    sdf_grid *sdf;            /* SHAPE_SDFGRID (transport/sdfgrid.h) */
    /* SHAPE_LINEAR_CURVE, SHAPE_BSPLINE_CURVE (transport/curve.h): Embree
     * round curves through control points (x, y, z, radius): positions in
     * the world (or the group's space), radii as the file gives them
     * (Mitsuba does not scale them by to_world); segment k starts at
     * control point curve_segments[k] and uses 2 (linear) or 4 (B-spline)
     * consecutive points. `control_points` as a parameter (no derivative). */
    size_t curve_point_count, curve_segment_count;
    float *curve_points;      /* 4 per control point */
    uint32_t *curve_segments;
    float *rtc_curve_points;  /* Embree's copy of curve_points */
    const shape_group *group; /* SHAPE_INSTANCE: the instanced shapegroup */
    const bsdf *bsdf;         /* NULL for SHAPE_INSTANCE (its members have theirs) */
    const medium *interior, *exterior; /* media on either side (NULL: none / vacuum) */
    int is_medium_transition; /* has an interior or exterior medium */
    emitter *emitter;         /* area emitter on this shape, or NULL */
    distrib1d area_distrib;   /* meshes with an emitter: triangles by area */
    float area;               /* total surface area */
    unsigned geom_id;         /* Embree geometry id */
    /* SHAPE_MESH: `vertex_positions` as a parameter (curves: `control_points`).
     * After a write, derived data (normals, areas, the Embree BVH) is rebuilt
     * by scene_prepare. */
    uint64_t version, built_version;
    float *grad_positions;    /* 3N gradient when enabled, else NULL */
    float *rtc_vertices;      /* Embree's copy of the positions */
    int smooth_normals;       /* normals are the angle-weighted vertex normals (recomputed after a write) */
    struct mesh_edges *edges; /* edge topology for boundary terms (adjoint/edge.c), built on first use */
} shape;

static inline int shape_is_curve(const shape *s)
{
    return s->type == SHAPE_LINEAR_CURVE || s->type == SHAPE_BSPLINE_CURVE;
}

/* A `shapegroup`: shapes in their own space, intersected only through
 * `instance` shapes (Embree instances of the group's scene). */
struct shape_group {
    char *id;
    shape *shapes;            /* owned; Embree geometry ids index this array */
    size_t shape_count;
    RTCScene rtc;
};

struct surface_hit {
    float t;
    vec3 p;          /* world position */
    vec3 ng;         /* geometric normal (unit) */
    frame sh;        /* shading frame */
    vec2 uv;
    vec2 bary;       /* meshes: barycentrics (b1, b2) of the point in triangle prim */
    const shape *shape;    /* the shape hit (for instances: the group's member) */
    const shape *instance; /* the instance the hit lies in, or NULL */
    uint32_t prim;
    /* Partial derivatives of the position with respect to uv, as Mitsuba's
     * shapes define them (meshes without uvs: an orthonormal pair around the
     * face normal). The shading frame's s axis is dp_du made orthogonal to
     * the shading normal (Mitsuba's SurfaceInteraction::initialize_sh_frame),
     * so anisotropic and normal-mapped materials are oriented as in Mitsuba;
     * a hit without them (both 0) has an arbitrary frame around the normal. */
    vec3 dp_du, dp_dv;
};

/* The mesh attribute of that name on the shape, or NULL. */
const mesh_attribute *shape_find_attribute(const shape *s, const char *name);

/* An attribute's value at a mesh hit (hit->shape must own it): a vertex
 * attribute interpolated with the hit's barycentrics, a face attribute the
 * triangle's value. Writes a->channels floats to out and returns the count. */
int shape_attribute_eval(const mesh_attribute *a, const surface_hit *hit, float out[MESH_ATTRIBUTE_MAX_CHANNELS]);

/* The shading frame of normal n whose s axis follows the tangent dp_du
 * (Gram-Schmidt); frame_from_normal(n) when dp_du is parallel to n or 0. */
frame surface_shading_frame(vec3 n, vec3 dp_du);

/* A uniformly sampled point on a shape (area density 1/area) with its
 * normal (on the side of the shading normal) and surface uv; for meshes also
 * its triangle and barycentrics (b1, b2) as a hit has them (0 and (0, 0)
 * for other shapes). */
vec3 shape_sample_point(const shape *s, vec2 u, float u_tri, vec3 *normal_out, vec2 *uv_out, uint32_t *prim_out,
                        vec2 *bary_out, float *pdf_area);

/* ---------------------------------------------------------------- emitters */

typedef enum emitter_type {
    EMITTER_AREA, EMITTER_POINT, EMITTER_DIRECTIONAL, EMITTER_CONSTANT, EMITTER_ENVMAP, EMITTER_SPOT, EMITTER_PROJECTOR
} emitter_type;

struct emitter {
    emitter_type type;
    char *id;
    const texture *radiance;   /* AREA: radiance (texture over the shape's uv) */
    const shape *shape;        /* AREA */
    vec3 intensity;            /* POINT, SPOT: W/sr */
    vec3 position;             /* POINT; SPOT, PROJECTOR: to_world's origin */
    vec3 irradiance;           /* DIRECTIONAL: W/m^2 */
    vec3 direction;            /* DIRECTIONAL: direction the light travels */
    vec3 constant_radiance;    /* CONSTANT */
    /* ENVMAP: lat-long radiance with its sampling table */
    int env_width, env_height;
    float *env_texels;         /* 3 * w * h, linear RGB (before scale) */
    float env_scale;           /* Mitsuba's `scale` (ENVMAP, PROJECTOR) */
    distrib2d env_distrib;     /* by luminance * sin(theta) */
    uint64_t version, env_distrib_version; /* the table is rebuilt when they differ */
    float *grad_value;         /* gradients (when enabled): intensity / irradiance / constant radiance */
    float *grad_env;           /* envmap texels */
    float *grad_scale;         /* envmap / projector scale */
    mat4 to_world, to_local;
    /* SPOT (spot.cpp): a cone along to_world's +z; full intensity within
     * beam_width of the axis, falling linearly in angle to 0 at cutoff_angle
     * (degrees); an optional texture over the cone (uv = 1/2 + x / (2 z
     * tan(cutoff)), same for y). */
    float cutoff_angle, beam_width;
    const texture *spot_texture;   /* NULL: none */
    float *grad_cutoff, *grad_beam;
    /* PROJECTOR (projector.cpp): a perspective projection of the irradiance
     * texture (aspect from its resolution, 1 for a constant) along +z. */
    const texture *projector_image;
    float projector_tan_half_x, projector_aspect;
    /* Mitsuba's sampling_weight: next-event estimation picks this emitter
     * with probability select_pdf = sampling_weight / (the scene's sum). */
    float sampling_weight, select_pdf;
};

/* A direction sampled towards an emitter from a reference point. */
typedef struct emitter_sample {
    vec3 wo;          /* world direction from the reference point to the emitter */
    float dist;       /* distance (INFINITY for infinite emitters) */
    vec3 weight;      /* Le / pdf (pdf includes the emitter choice); = le * factor */
    float pdf;        /* solid-angle density (including emitter choice); 0 if delta */
    int delta;        /* point or directional: no MIS */
    vec3 le;          /* the emitter's own quantity: radiance, intensity or irradiance */
    float factor;     /* weight / le: 1 / pdf, or the inverse-square falloff over the choice */
    vec2 uv;          /* area: the surface uv of the sampled point; envmap: its lat-long uv;
                         spot, projector: the uv of the direction in their texture */
    vec3 light_n;     /* area: the emitter's surface normal at the sampled point */
    surface_hit light; /* area: the sampled point as a hit (what its radiance texture was looked up at) */
    const emitter *emitter; /* the emitter chosen */
} emitter_sample;

/* ------------------------------------------------------------------ sensor */

/* Mitsuba's reconstruction filters (src/rfilters/): box, tent, gaussian,
 * and the cubic mitchell (B, C) and catmullrom (B = 0, C = 1/2) of radius 2,
 * and lanczos (radius = lobes). */
typedef enum filter_type {
    FILTER_BOX, FILTER_TENT, FILTER_GAUSSIAN, FILTER_MITCHELL, FILTER_CATMULLROM, FILTER_LANCZOS
} filter_type;

/* hdrfilm pixel formats: what the rendered image holds. */
typedef enum pixel_format { PIXEL_RGB, PIXEL_RGBA, PIXEL_Y, PIXEL_YA } pixel_format;

typedef enum sensor_type { SENSOR_PERSPECTIVE, SENSOR_THINLENS, SENSOR_ORTHOGRAPHIC } sensor_type;

/* The sampler plugin a sensor names (transport/camera.c: the sample count
 * each one takes; the paths themselves always use pbdr's own generator). */
typedef enum sampler_type {
    SAMPLER_INDEPENDENT, SAMPLER_STRATIFIED, SAMPLER_MULTIJITTER, SAMPLER_ORTHOGONAL, SAMPLER_LDSAMPLER
} sampler_type;

typedef struct sensor {
    char *id;
    sensor_type type;
    mat4 to_world;
    float tan_half_x;          /* tan(fov_x / 2) (perspective, thinlens) */
    float aperture_radius;     /* thinlens: radius of the lens disk at z = 0 */
    float focus_distance;      /* thinlens: depth (along z) of the plane in focus */
    sampler_type sampler;
    float near_clip, far_clip;
    float principal_x, principal_y; /* principal point offsets (fractions of the film) */
    int width, height;
    int crop_x, crop_y, crop_w, crop_h;
    int sample_border;
    pixel_format format;
    filter_type filter;
    float filter_radius;
    float filter_stddev;       /* gaussian */
    float filter_b, filter_c;  /* mitchell, catmullrom: Mitchell and Netravali's B and C */
    int spp;
    uint64_t seed;
    const medium *medium;      /* the medium the camera sits in, or NULL */
    vec3 cam_o, cam_x, cam_y, cam_z; /* to_world's origin and axes, in float for ray generation */
} sensor;

/* Evaluates the reconstruction filter at an offset (in pixels) along one axis. */
float filter_eval_1d(const sensor *s, float x);

/* ------------------------------------------------------------------- scene */

/* The walker's three modes: Mitsuba's `path` (surfaces only; also what
 * `ptracer` scenes render as), `volpath` (also `volpathmis`) and `direct`
 * (max_depth 2, with direct.cpp's sample counts and hide_emitters). */
typedef enum integrator_type { INTEGRATOR_PATH, INTEGRATOR_VOLPATH, INTEGRATOR_DIRECT } integrator_type;

typedef struct integrator_settings {
    integrator_type type;
    const char *name; /* what the scene asked for, e.g. "moment(direct)" */
    int max_depth;    /* -1 = unbounded */
    int rr_depth;
    int hide_emitters;
    /* direct.cpp's emitter_samples / bsdf_samples (1 / 1 otherwise): they
     * weight the two techniques' MIS (fractions e / (e + b), b / (e + b)),
     * 0 turns a technique off, and a delta light's estimate counts e times
     * (direct.cpp gives it MIS weight 1 in each of its e samples). */
    int emitter_samples, bsdf_samples;
    char name_storage[96]; /* where name points when it is built from several plugins */
} integrator_settings;

struct pbdr_scene {
    pbdr_context *ctx;
    RTCDevice device;
    RTCScene rtc;
    shape *shapes;     size_t shape_count;
    shape_group **groups; size_t group_count;  /* owned; shapegroups */
    bsdf **bsdfs;      size_t bsdf_count;      /* owned */
    texture **textures; size_t texture_count;  /* owned */
    emitter **emitters; size_t emitter_count;  /* owned; sampled by sampling_weight */
    distrib1d emitter_pick;                    /* by sampling_weight, when the weights differ */
    const emitter *environment;                /* the constant or envmap emitter, or NULL */
    sensor *sensors;   size_t sensor_count;
    medium **media;    size_t medium_count;    /* owned */
    int has_null_surfaces;                     /* volpath: shadow rays may pass surfaces (BSDF_FLAG_NULL) */
    param_registry params;
    int freeze_majorants;      /* keep majorant grids as built (finite differences) */
    integrator_settings integrator;
    vec3 bbox_min, bbox_max;
    size_t memory_bytes;
    _Atomic long long embree_bytes; /* reported by Embree's memory monitor */
};

/* Closest hit along a ray within (tmin, tmax); returns 0 on a miss. */
int scene_intersect(const pbdr_scene *sc, vec3 o, vec3 d, float tmin, float tmax, surface_hit *hit);

/* Whether anything blocks the segment o + t d, t in (tmin, tmax). */
int scene_occluded(const pbdr_scene *sc, vec3 o, vec3 d, float tmin, float tmax);

/* A ray origin pushed off the surface towards dir, so it cannot re-hit it. */
vec3 surface_offset(const surface_hit *hit, vec3 dir);

/* The tangents dp/du, dp/dv of mesh triangle f as its hits carry them
 * (constant over the triangle: from its uvs, or without usable uvs the
 * axes of frame_from_normal of its normal). */
void mesh_face_tangents(const shape *s, uint32_t f, vec3 *dp_du, vec3 *dp_dv);

/* Emitters (transport/emitter.c). */
/* Radiance leaving an area emitter's surface towards the direction w (world). */
vec3 emitter_eval_area(const emitter *e, const surface_hit *hit, vec3 w);
/* Radiance arriving from an infinite emitter along -d (d = ray direction). */
vec3 emitter_eval_environment(const emitter *e, vec3 d);
/* Samples one emitter (uniformly) and a direction to it from hit.p. */
int emitter_sample_direction(const pbdr_scene *sc, const surface_hit *ref, vec3 u, emitter_sample *out);
/* The sample emitter_sample_direction makes of a point, spot, projector or
 * directional light e from point x (select_pdf in its pdf and factor);
 * returns 0 when e sends nothing to x. */
int emitter_sample_delta(const emitter *e, vec3 x, emitter_sample *out);
/* The gradient with respect to x of <K, weight> of that sample, for the
 * moving-geometry derivatives: the inverse-square falloff, a spot's falloff
 * and texture along the direction from it, a projector's image at x's
 * projection and its pi / (z^2 cos) factor (0 for a directional light). */
vec3 emitter_delta_weight_grad(const emitter *e, vec3 x, vec3 K);
/* Solid-angle density (with emitter choice) of sampling the area emitter
 * point `hit` from ref_p, and of sampling direction d of the environment. */
float emitter_pdf_area(const pbdr_scene *sc, vec3 ref_p, const surface_hit *hit);
float emitter_pdf_environment(const pbdr_scene *sc, vec3 d);
pbdr_status emitter_envmap_prepare(pbdr_context *ctx, emitter *e);
/* A spot light's falloff (in [0, 1]) along the world direction d (the way
 * the light travels), the texture uv of that direction, and the falloff's
 * derivatives with respect to cutoff_angle and beam_width (per degree).
 * Any output may be NULL. */
float emitter_spot_falloff(const emitter *e, vec3 d, vec2 *uv, float *d_cutoff, float *d_beam);
/* The lat-long uv an envmap shows along world direction d, and the 4 texels
 * (indices into env_texels / 3) and weights its bilinear lookup blends. */
vec2 emitter_env_uv(const emitter *e, vec3 d);
int envmap_eval_weights(const emitter *e, vec2 uv, size_t idx[4], float w[4]);
void emitter_free(emitter *e);

/* Building a scene from XML (transport/scene_load.c). */
typedef struct xml_document xml_document;
pbdr_status scene_build(pbdr_context *ctx, xml_document *doc, pbdr_scene **out);
void scene_free(pbdr_scene *sc);

/* Rebuilds derived data (majorant grids, environment sampling tables) whose
 * source parameters changed since they were built. */
pbdr_status scene_prepare(pbdr_context *ctx, pbdr_scene *sc);

/* Embree geometry (transport/geometry.c). */
pbdr_status scene_commit_geometry(pbdr_context *ctx, pbdr_scene *sc);

/* Refits the Embree scene to meshes whose vertex positions changed (after
 * the shapes' own derived data was updated), and recomputes the bounds. */
pbdr_status scene_update_geometry(pbdr_context *ctx, pbdr_scene *sc);

/* Whether any mesh's vertex positions have gradients enabled (the boundary
 * terms run only then). */
int scene_has_vertex_grads(const pbdr_scene *sc);

#endif

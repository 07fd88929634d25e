/* The moving-geometry interior term of vertex-position derivatives (issue
 * 15 item 3; DESIGN.md, "Visibility (boundary) term"): when a mesh's
 * vertices move, the path vertices on it move too, and every factor of a
 * path's contribution is differentiated through every vertex it depends on
 * (directions, geometry terms, shading frames, texture lookups at a moved
 * uv, the next segment's origin). PRB and RB (adjoint/prb.c) call it at the
 * walker's events; it scatters into the meshes' vertex_positions gradients.
 *
 * The formulation: which measure is held fixed for which vertex. A path's
 * contribution is a product of local factors once each vertex is a function
 * of the parameters at fixed coordinates:
 *  - the camera origin x0 is fixed, and so is a medium collision point;
 *  - the camera vertex x1 slides along the fixed camera ray (the film
 *    position is the fixed coordinate: direction measure at x0), as do its
 *    barycentrics, uv and interpolated shading normal;
 *  - a vertex reached by a non-Dirac BSDF sample is attached to its
 *    triangle: its barycentric coordinates are fixed (product area
 *    measure; its uv is fixed, its shading normal turns with the triangle's
 *    vertex normals). The sample's factor is
 *        value_k(wi, wo) |ng_{k+1} . w| / r^2 * J_{k+1} / pdf,
 *    value_k = bsdf_eval at x_k in its shading frame, J the triangle's area
 *    (the area element of fixed barycentrics), the solid-angle pdf detached;
 *  - a vertex reached through a Dirac lobe (mirror reflection, refraction,
 *    a pass straight through) slides along the ray the lobe sends: it is a
 *    function of the two vertices before it, the shading normal where the
 *    lobe turned, and its own triangle; the lobe's coefficient is a
 *    function of wi and that normal;
 *  - a next-event light sample on an area light is attached to the light's
 *    triangle (area measure, p_A and the MIS weights detached); a point
 *    light is a fixed point; directional lights, environment samples and
 *    rays that leave the scene after a non-Dirac sample hold their world
 *    direction (direction measure at the shading point).
 * A BSDF-sampled hit on a light is attached too, so both MIS strategies
 * differentiate the same area-measure integrand and detached MIS weights
 * are consistent. PRB scatters A * (what a factor multiplies) * dlog(factor)
 * at each event.
 *
 * What each vertex's factors are differentiated through: its position;
 * its shading normal (interpolated vertex normals, which the loader
 * recomputes from the faces and their corner angles) and geometric normal;
 * its shading frame as shape_surface builds it (s = dp/du made orthogonal
 * to the shading normal, so the frame turns with the normal and spins with
 * dp/du, which the triangle's vertices and uvs define: an anisotropic
 * roughness, a normal map's tangent space and a nested BSDF see the spin);
 * a bump map's frame (from the normal, dp/du and dp/dv); texture lookups by
 * uv and by barycentrics (mesh attributes) where the vertex slides, by
 * position (volume textures) wherever it moves; an area light's radiance at
 * its sample; a spot's falloff and a projector's image at the lit point.
 * Materials without an analytic derivative are differentiated by central
 * differences (bsdf_eval_grad).
 *
 * What a vertex meets as it slides across an edge is no derivative but a
 * jump: a crease of face normals, faces' different dp/du under a material
 * that sees its tangent frame (dp/du is one per triangle: on a curved mesh
 * the frame turns at every edge), different face attributes, a seam of
 * split vertices' uvs, every edge of a mesh without uvs under a texture
 * read by uv (its uv is each triangle's own barycentrics). At the camera
 * vertex those are the primary boundary term's (transport/edges.c,
 * mesh_edge_is_discontinuity). Not covered: such jumps behind a Dirac chain
 * (as for silhouettes there, below); the jumps inside a face of a
 * checkerboard or a nearest-filtered bitmap (refused, adjoint/prb.c); the
 * kink of a trilinear volume lookup on a plane of voxel centres (one side's
 * slope is taken); a
 * bilinear bump map's gradient, which jumps at texel boundaries (the
 * central differences straddle them in proportion: right on average, but
 * noisy where texels are large on screen).
 *
 * The boundary terms (adjoint/boundary.c) must integrate over the same
 * coordinates: over the film for the camera vertex (primary visibility,
 * and through one reflection off a planar mirror, as the mirrored camera
 * sees it; through other Dirac chains from it, glass or curved mirrors:
 * not yet done, and not counted); over the attached far
 * surface for a BSDF or light sample, i.e. across an edge the side that is
 * the edge's own faces carries nothing and the far side moves relative to
 * its own surface, seen from a shading point that itself moves (done: at
 * every surface vertex of a path, with the edge's, the shading point's and
 * the far surface's motion, every mesh's edges where the shading point or a
 * light moves; the shading point moves as this window moves it, since
 * the boundary pass's carrier walks keep one in track_only mode: a point
 * behind a moving mirror or glass pulls its motion back through the
 * chain). At a medium collision directions are held for what a ray
 * brings beyond the emission it meets first: the far surface slides (no
 * far-surface term) and both sides of an edge take all of that; the direct
 * emission is in area measure over the emitter, as the light sample is
 * (the far side's takes the far-surface term, the edge's own faces'
 * nothing).
 *
 * Tape-free: the last MOVING_WINDOW vertices of a path are kept (constant
 * memory, 16 x ~230 bytes). A factor's gradient with respect to its
 * vertices is pulled back through the chains of sliding vertices inside the
 * window; what a chain would pull back past its oldest vertex is dropped,
 * and counted (adjoint_stats.moving_dropped) when a vertex that moves has
 * left the window. A chain of n Dirac vertices in a row needs n + 3 window
 * vertices (the vertex before the chain's first, its start, the chain, the
 * vertex after it; n + 1 from the camera), so only chains of more than 13
 * (15 from the camera) can lose anything (bench/README.md: the bias of
 * longer ones).
 *
 * Refused before any work (adjoint/prb.c, check_vertex_gradients_supported):
 * a light whose emission has a hard edge while the boundary term is on (a
 * spot with beam_width equal to cutoff_angle, a projector whose image is
 * lit along its border: that edge moves over a moving receiver, and no
 * mesh edge makes it).
 *
 * Media (issue 16): a segment's transmittance through homogeneous and
 * grid media is differentiated wherever the segment ends at or leaves a
 * moving vertex (camera rays, BSDF samples between surfaces, Dirac lobes,
 * shadow rays), with the fixed interfaces the moving line crosses and a
 * grid's field sliding past it (moving.c, transmittance_factor). In
 * scattering media a real collision is held at its distance along the ray
 * that found it, the rays it sends hold their world direction (moving.c,
 * "medium vertices"): collisions move with the vertex their ray left (and
 * turn with a Dirac lobe: fog behind moving glass), a surface reached from
 * a collision slides along that ray (but the emission it meets there, like
 * the collision's light sample, is attached to the emitter: the two
 * strategies of one integral share area measure), and where a ray's end
 * moves along it the in-scattering integral's limit moves
 * (T sigma_s S, an independent walk). The boundary pass takes the same
 * parametrisation at collisions (adjoint/boundary.c). Counted as
 * unsupported when they carry weight (adjoint_render then refuses the
 * pass): a ray that a moving Dirac chain turns out of the scene through a
 * medium, a line through more media boundaries than line_media keeps. A
 * moving `null` boundary of a medium has no path vertex on it: where it
 * moves the medium's extent along each ray, that is the boundary pass's
 * interface term (adjoint/interface.h). */
#ifndef PBDR_ADJOINT_MOVING_H
#define PBDR_ADJOINT_MOVING_H

#include "transport/path.h"

#define MOVING_WINDOW 16

typedef enum moving_kind {
    MOVING_FIXED,    /* does not move: the camera origin, a medium collision, a point light */
    MOVING_ATTACHED, /* barycentric coordinates held fixed on its triangle */
    MOVING_SLIDING   /* the hit of a ray that earlier vertices determine */
} moving_kind;

/* How the ray of a sliding vertex came about. */
typedef enum moving_lobe {
    LOBE_CAMERA,  /* the camera ray: origin and direction fixed */
    LOBE_REFLECT, /* mirror reflection of wi about the shading normal */
    LOBE_REFRACT, /* refraction with tangential scale eta_ti */
    LOBE_PASS,    /* straight through: wo = -wi */
    LOBE_FIXED,   /* its world direction held (a non-Dirac or a phase sample), from an origin that may move */
    LOBE_UNKNOWN  /* a Dirac lobe none of these: the vertex's derivatives stop there (counted) */
} moving_lobe;

typedef struct moving_vertex {
    surface_hit hit;  /* MOVING_FIXED: only hit.p */
    const medium *m;  /* a medium collision's medium (NULL: a surface vertex, the camera, a light) */
    moving_kind kind;
    moving_lobe lobe; /* MOVING_SLIDING */
    float eta;        /* LOBE_REFRACT: eta_ti */
    vec3 ray_d;       /* the direction of the ray that found it (wi = -ray_d) */
    float seg_t;      /* its distance from the vertex that ray left */
    int wi_fixed;     /* it was reached along a held direction (LOBE_CAMERA, LOBE_FIXED): wi does not turn */
    vec3 arrive_d;    /* a medium vertex: the direction it was last reached along (its phase function's) */
    int moves;        /* an enabled parameter moves it (or its frame) */
    float b[3];       /* barycentric coordinates on a mesh triangle */
    /* d loss / d (position, shading normal, geometric normal, dp/du, dp/dv,
     * uv, barycentrics, log of the triangle's area), gathered during one
     * backward sweep */
    vec3 g_p, g_ns, g_ng, g_dpdu, g_dpdv;
    vec2 g_uv, g_bary;
    float g_log_area;
    int touched;
} moving_vertex;

typedef struct moving_path {
    const pbdr_scene *sc;
    unsigned lookups;               /* BSDF_GRAD_BARY, _POSITION: the scene has mesh-attribute, volume textures */
    moving_vertex v[MOVING_WINDOW]; /* path vertex i in v[i % MOVING_WINDOW] */
    int count;                      /* vertices so far; the newest is count - 1 */
    /* The segment being traced from the newest vertex. */
    int seg;                        /* what started it (moving.c) */
    const bsdf *seg_b;
    vec3 seg_wi, seg_wo;            /* local directions of the BSDF sample */
    int seg_delta;
    moving_lobe seg_lobe;
    float seg_eta;
    int seg_medium;                 /* a medium on the way */
    const medium *end_m;            /* the medium just before the last segment's end */
    int escaped;                    /* the last segment left the scene */
    moving_vertex light;            /* a next-event estimate's light sample */
    /* What a segment's factor multiplies (PRB: the remaining radiance; RB:
     * an independent estimate of what arrives along st from its end, hit
     * or NULL: escaped), asked only when it is needed. */
    vec3 (*remaining)(void *user, const surface_hit *hit, const path_state *st);
    /* The same for a real collision at p in medium m (PRB: the remaining
     * radiance; RB: an independent next-event estimate and walk from p). */
    vec3 (*remaining_scatter)(void *user, const medium *m, vec3 p);
    void *user;
    rng *aux;                       /* draws the points of grid media's transmittance derivatives */
    float negligible;               /* |<A, R>| below this is rounding (PRB's subtractions) */
    int lost_moving;                /* a vertex that moves has left the window */
    int track_only;                 /* only keep the vertices (the boundary pass's carrier walks) */
    int limit_terms;                /* the in-scattering limit's terms (PBDR_MOVING_LIMIT=0: left out) */
    path_counters *cnt;             /* the in-scattering walks' rays (NULL: not taken) */
    uint64_t *nonfinite;
    uint64_t dropped, unsupported;
} moving_path;

/* Where the moving-geometry term would certainly meet what it cannot
 * differentiate, refuses before any work (PBDR_ERROR_UNSUPPORTED): nothing
 * at present; what is not differentiated is counted where a path meets it. */
pbdr_status moving_check(pbdr_context *ctx, const pbdr_scene *sc, const sensor *s);

/* Readies a window for the paths of scene sc (once, before moving_begin). */
void moving_prepare(moving_path *mp, const pbdr_scene *sc);

/* Starts a path at camera origin o. */
void moving_begin(moving_path *mp, vec3 o, float negligible, uint64_t *nonfinite);

/* The walker's events (path.h), with A the sample's adjoint radiance. */
void moving_segment_end(moving_path *mp, const surface_hit *hit, const path_state *st, vec3 A);
void moving_sampled(moving_path *mp, const bsdf *b, vec3 wi, const bsdf_sample *bs);
void moving_nee(moving_path *mp, const nee_record *rec, vec3 A);
/* Emission met: radiance weight * le (aw = A * weight). */
void moving_emission(moving_path *mp, const emitter *e, const surface_hit *hit, vec3 d, vec3 aw, vec3 le);
/* A free flight through medium m along o + s d on the current segment
 * ended at s = t (scattered: at a real collision there). */
void moving_flight(moving_path *mp, const medium *m, vec3 o, vec3 d, float t, int scattered, vec3 A);

/* For the boundary pass's carrier walks (track_only): whether the newest
 * vertex moves; g = d loss / d (its position), pulled back through the
 * vertices it slides behind into the meshes. */
int moving_newest_moves(const moving_path *mp);
/* The newest vertex seen from the camera through Dirac lobes only (film
 * point fx, fy of sensor s): whether the same chain of lobes from half a
 * pixel away (along x, along y) meets another surface on the way, where
 * one of the surfaces moves: a silhouette seen through the chain, which no
 * boundary term samples (the boundary pass counts it). */
int moving_camera_chain_jumps(const moving_path *mp, const sensor *s, float fx, float fy, path_counters *cnt);

/* Whether the ray of the segment being traced from it moves. */
int moving_segment_moves(moving_path *mp);
void moving_newest_grad(moving_path *mp, vec3 g);

/* g = d loss / d (the point p on the segment being traced along d from
 * the newest vertex, held at its distance along that ray): pulled back as
 * the ray's origin and direction move. */
void moving_ray_point_grad(moving_path *mp, vec3 p, vec3 d, vec3 g);

/* The same for the surface point hit that a ray along d from the newest
 * vertex reaches: it slides along that ray, also as its own mesh moves. */
void moving_far_point_grad(moving_path *mp, const surface_hit *hit, vec3 d, vec3 g);

#endif

/* The edges of a triangle mesh with their adjacent faces: the curves along
 * which a mesh's image (or its shadow) can be discontinuous, for the
 * boundary terms of vertex-position derivatives (adjoint/boundary.c). */
#ifndef PBDR_TRANSPORT_EDGES_H
#define PBDR_TRANSPORT_EDGES_H

#include <stdint.h>

#include "scene.h"

#define EDGE_NO_FACE UINT32_MAX

/* Edges are found on the welded mesh: vertices at the same position are one
 * (Mitsuba's cube keeps four copies of each corner, one per face normal), so
 * a crease shared by two faces is one edge, not two coincident open ones
 * whose boundary terms would each count the whole jump. */
typedef struct mesh_edges {
    size_t count;
    uint32_t *vertex;   /* 4 per edge: face 0's two vertex indices, then face 1's
                           (the same pair when the faces share vertices) */
    uint32_t *face;     /* 2 per edge; the second is EDGE_NO_FACE on an open boundary */
    /* The faces around each vertex (by index, not welded): the faces whose
     * normals a smooth vertex normal averages. */
    uint32_t *vertex_face_start; /* vertex_count + 1 offsets into vertex_faces */
    uint32_t *vertex_faces;
} mesh_edges;

/* Builds s->edges from the index buffer once (topology never changes; a
 * third face on a non-manifold edge starts a new edge). */
pbdr_status mesh_edges_ensure(pbdr_context *ctx, shape *s);

void mesh_edges_free(mesh_edges *e);

/* Whether edge k of s can carry a discontinuity seen from point o: an open
 * boundary, a silhouette (its faces turn opposite sides towards o), on a
 * mesh shaded with face normals a crease between faces of different normals,
 * or an edge across which the shading jumps (the faces' copies of its
 * vertices differ in normal, uv or vertex attribute, the faces' attributes
 * differ, or the BSDF sees its tangent frame and the faces' dp/du, dp/dv
 * differ). */
int mesh_edge_is_discontinuity(const shape *s, size_t k, vec3 o);

/* Whether edge k is a discontinuity seen from anywhere: all of the above
 * but the silhouette (which depends on o), so mesh_edge_is_discontinuity
 * is this or the faces turning opposite sides towards o. */
int mesh_edge_jumps_everywhere(const shape *s, size_t k);

/* Whether edge k can outline the shadow of a light seen in direction
 * to_light from the edge (a point light: its position minus the edge's first
 * vertex; a directional light: minus its direction): an open boundary or a
 * silhouette, with the mesh on one side of the plane through the edge with
 * normal m (containing the light's rays past the edge). *side: that side,
 * +1 or -1. */
int mesh_edge_is_shadow_outline(const shape *s, size_t k, vec3 to_light, vec3 m, int *side);

/* The world positions of edge k's two vertices. */
static inline void mesh_edge_points(const shape *s, size_t k, vec3 *a, vec3 *b)
{
    const float *p = s->positions + 3 * (size_t)s->edges->vertex[4 * k];
    const float *q = s->positions + 3 * (size_t)s->edges->vertex[4 * k + 1];
    *a = v3(p[0], p[1], p[2]);
    *b = v3(q[0], q[1], q[2]);
}

#endif

/* A hierarchy over mesh edges for the shadow boundary term
 * (adjoint/boundary.c, shadow_task): picks an edge with probability in
 * proportion to a bound of its importance as seen from a shading point x,
 * so that on meshes of 10^5-10^6 edges the few that can be discontinuities
 * from x (silhouettes seen from x, creases, open boundaries, shading jumps:
 * transport/edges.c) take the samples, rather than every edge by length.
 *
 * A bounding volume hierarchy over the edges in Morton order, one subtree
 * per shape; each node bounds its edges' positions (a box) and the face
 * normals of its edges that are discontinuities only where they are
 * silhouettes (a normal cone). A node's importance seen from x is
 *     (L_fixed + L_silhouette [if some edge can be a silhouette from x])
 *       * cosine bound [reflective BSDFs] / max(dist^2, radius^2),
 * L_* the sums of its edges' lengths: zero when every face of its
 * silhouette-only edges turns the same side towards x and it holds no other
 * edge, when the box lies wholly below the shading point's tangent plane
 * (only for BSDFs that reflect and do not transmit), or when it holds only
 * the skipped shape's edges. A leaf weighs its few edges exactly
 * (mesh_edge_is_discontinuity, length / distance^2, the cosine). The pick
 * descends choosing each child in proportion to its importance; its
 * probability is the product of those choices, and an edge that can be a
 * discontinuity seen from x keeps a nonzero one (the culling is
 * conservative). A descent can end in a node whose children all weigh 0 (the
 * parent's bound was loose): the sample is then lost, which keeps the
 * estimator unbiased (the lost mass is nobody's pmf). */
#ifndef PBDR_ADJOINT_EDGE_TREE_H
#define PBDR_ADJOINT_EDGE_TREE_H

#include <stddef.h>
#include <stdint.h>

#include "pbdr.h"
#include "transport/scene.h"

typedef struct edge_tree edge_tree;

/* Builds the tree over `count` items, item i at (const char *)items + i *
 * stride, each starting with two uint32_t: the shape's index in sc and the
 * edge's index in that shape's s->edges (boundary.c's edge_ref), sorted
 * by shape (as boundary.c's tables are: one run per shape, in order). */
pbdr_status edge_tree_build(pbdr_context *ctx, const pbdr_scene *sc, const void *items, size_t stride, size_t count,
                            edge_tree **out);

void edge_tree_free(edge_tree *t);

/* The side of a shading point a BSDF reaches, for the hemisphere culling:
 * the unit shading normal turned towards the viewer (incoming direction
 * -d) when the BSDF only reflects (diffuse, plastics, rough conductor),
 * else the zero vector (no culling). */
vec3 edge_tree_side(const bsdf *b, const frame *sh, vec3 d);

/* Picks an item seen from x, n as edge_tree_side gives it, leaving out shape
 * `skip`'s items (SIZE_MAX: none). *pmf: its probability; *u_reuse: what is
 * left of u, uniform in [0, 1). Returns SIZE_MAX when no item is picked. */
size_t edge_tree_pick(const edge_tree *t, vec3 x, vec3 n, size_t skip, float u, float *u_reuse, float *pmf);

/* The probability edge_tree_pick picks `item` from the same x, n, skip. */
double edge_tree_pmf(const edge_tree *t, vec3 x, vec3 n, size_t skip, size_t item);

/* Nodes and items, for tests. */
size_t edge_tree_node_count(const edge_tree *t);

#endif

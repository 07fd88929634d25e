/* Mitsuba's curve shapes, `linearcurve` and `bsplinecurve`, traced as
 * Embree's round curves (RTC_GEOMETRY_TYPE_ROUND_LINEAR_CURVE: cones
 * between control points joined and capped by spheres; ROUND_BSPLINE_CURVE:
 * open tubes around uniform cubic B-splines, of radius r(v) across the
 * curve, one segment per four consecutive control points). As in Mitsuba (whose Embree is built with
 * EMBREE_BACKFACE_CULLING_CURVES), a curve is seen from outside only: a hit
 * whose normal faces along the ray is passed over. The surface at a hit
 * follows src/shapes/linearcurve.cpp and bsplinecurve.cpp:
 *  - the normal: linear, from the centre line point c(v) of Embree's curve
 *    parameter v to the hit; B-spline, Mitsuba's (|c'|^2 - (p - c) . c'')
 *    (p - c) - r r' c', the normal of that tube with its correction for the
 *    centre line's curvature;
 *  - uv: u the angle around the centre line (from a frame that turns
 *    towards world +z, local_frame in Mitsuba) over 2 pi, v = (segment +
 *    v) / segments, over all the shape's curves;
 *  - dp/du, dp/dv of that parameterisation (B-spline: through the Frenet
 *    frame), the shading frame's tangent along dp/du. */
#ifndef PBDR_TRANSPORT_CURVE_H
#define PBDR_TRANSPORT_CURVE_H

#include <stdint.h>

#include "scene.h"

/* Completes a hit on curve segment prim at curve parameter v (Embree's u)
 * whose position hit->p is set: ng, sh, uv, dp_du, dp_dv. */
void curve_surface(const shape *s, uint32_t prim, float v, surface_hit *hit);

#endif

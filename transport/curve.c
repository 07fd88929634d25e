/* The surface of Mitsuba's curve shapes at a hit (see curve.h). */
#include <math.h>

#include "curve.h"

static vec3 point_at(const float *cp) { return v3(cp[0], cp[1], cp[2]); }

/* Mitsuba's local_frame: the axis of rotation v_rot is world +z made
 * orthogonal to the tangent (+y where the tangent is +-z), and v_rad =
 * v_rot x tangent; the angle u is measured from v_rad towards v_rot. */
static void curve_local_frame(vec3 tangent, vec3 *v_rot, vec3 *v_rad)
{
    vec3 guide = v3(0.f, 0.f, 1.f);
    *v_rot = fabsf(vdot(guide, tangent)) == 1.f ? v3(0.f, 1.f, 0.f)
                                                 : vnormalize(vsub(guide, vscale(tangent, vdot(tangent, guide))));
    *v_rad = vcross(*v_rot, tangent);
}

/* The angle of the unit radial direction rn around the centre line, over 2 pi, in [0, 1). */
static float curve_angle(vec3 v_rot, vec3 v_rad, vec3 rn)
{
    float u = atan2f(vdot(v_rot, rn), vdot(v_rad, rn));
    if (u < 0.f)
        u += 2.f * PI_F;
    return u * INV_TWO_PI_F;
}

static void linear_surface(const shape *s, uint32_t prim, float v, surface_hit *hit)
{
    const float *c0 = s->curve_points + 4 * (size_t)s->curve_segments[prim], *c1 = c0 + 4;
    vec3 p0 = point_at(c0), p1 = point_at(c1);
    vec3 axis = vnormalize(vsub(p1, p0)), v_rot, v_rad;
    curve_local_frame(axis, &v_rot, &v_rad);
    /* Embree's v already places c where the sphere of radius r(v) touches the hit */
    vec3 c = vadd(vscale(p0, 1.f - v), vscale(p1, v));
    vec3 rad = vsub(hit->p, c), n = vnormalize(rad);
    float segments = (float)s->curve_segment_count;
    hit->ng = n;
    hit->uv = (vec2){curve_angle(v_rot, v_rad, n), ((float)prim + v) / segments};
    hit->dp_du = vscale(vcross(axis, rad), 2.f * PI_F);
    hit->dp_dv = vscale(vadd(vsub(p1, p0), vscale(n, c1[3] - c0[3])), segments);
}

/* The uniform cubic B-spline of the segment's four control points at v:
 * centre line c and its first two derivatives, radius r and its first. */
typedef struct bspline_eval {
    vec3 c, dc, ddc;
    float r, dr;
} bspline_eval;

static bspline_eval bspline_at(const float *cp, float v)
{
    float v2 = v * v, v3 = v2 * v;
    /* the basis, and its derivatives, times 6 */
    float b[4] = {-v3 + 3.f * v2 - 3.f * v + 1.f, 3.f * v3 - 6.f * v2 + 4.f, -3.f * v3 + 3.f * v2 + 3.f * v + 1.f, v3};
    float db[4] = {-3.f * v2 + 6.f * v - 3.f, 9.f * v2 - 12.f * v, -9.f * v2 + 6.f * v + 3.f, 3.f * v2};
    float ddb[4] = {6.f * (1.f - v), 6.f * (3.f * v - 2.f), 6.f * (1.f - 3.f * v), 6.f * v};
    bspline_eval e = {v3s(0.f), v3s(0.f), v3s(0.f), 0.f, 0.f};
    for (int k = 0; k < 4; k++) {
        const float *q = cp + 4 * k;
        vec3 p = point_at(q);
        e.c = vmadd(e.c, p, b[k] / 6.f);
        e.dc = vmadd(e.dc, p, db[k] / 6.f);
        e.ddc = vmadd(e.ddc, p, ddb[k] / 6.f);
        e.r += q[3] * b[k] / 6.f;
        e.dr += q[3] * db[k] / 6.f;
    }
    return e;
}

static void bspline_surface(const shape *s, uint32_t prim, float v, surface_hit *hit)
{
    bspline_eval e = bspline_at(s->curve_points + 4 * (size_t)s->curve_segments[prim], v);
    vec3 rad = vsub(hit->p, e.c);
    /* Mitsuba's normal of the tube, with its correction for the centre line's curvature */
    hit->ng = vnormalize(vsub(vscale(rad, vdot(e.dc, e.dc) - vdot(rad, e.ddc)), vscale(e.dc, e.dr * e.r)));
    float len_dc = vlen(e.dc);
    vec3 t = vscale(e.dc, 1.f / len_dc), v_rot, v_rad;
    curve_local_frame(t, &v_rot, &v_rad);
    float u = curve_angle(v_rot, v_rad, vnormalize(rad)), segments = (float)s->curve_segment_count;
    hit->uv = (vec2){u, ((float)prim + v) / segments};
    /* dp/du and dp/dv of the parameterisation the uv follows, p(u, v) =
     * c(v) + r(v) (cos(2 pi u) v_rad(v) + sin(2 pi u) v_rot(v)), with the
     * derivative of the local frame along the curve. (Mitsuba's partials
     * turn the radial direction with the Frenet frame instead, whose angle
     * is not its uv's: its dp/dv is not the derivative of its own uv map
     * where the curve bends out of its plane.) */
    vec3 dt = vscale(vsub(e.ddc, vscale(t, vdot(t, e.ddc))), 1.f / len_dc), dv_rot = v3s(0.f);
    if (fabsf(t.z) != 1.f) {
        /* v_rot = w / |w| with w = z - t t.z */
        vec3 w = vsub(v3(0.f, 0.f, 1.f), vscale(t, t.z));
        vec3 dw = vneg(vadd(vscale(dt, t.z), vscale(t, dt.z)));
        dv_rot = vscale(vsub(dw, vscale(v_rot, vdot(v_rot, dw))), 1.f / vlen(w));
    }
    vec3 dv_rad = vadd(vcross(dv_rot, t), vcross(v_rot, dt));
    float su = sinf(2.f * PI_F * u), cu = cosf(2.f * PI_F * u);
    vec3 dir = vadd(vscale(v_rad, cu), vscale(v_rot, su));
    vec3 ddir = vadd(vscale(dv_rad, cu), vscale(dv_rot, su));
    hit->dp_du = vscale(vsub(vscale(v_rot, cu), vscale(v_rad, su)), 2.f * PI_F * e.r);
    hit->dp_dv = vscale(vadd(vadd(e.dc, vscale(dir, e.dr)), vscale(ddir, e.r)), segments);
}

void curve_surface(const shape *s, uint32_t prim, float v, surface_hit *hit)
{
    if (s->type == SHAPE_LINEAR_CURVE)
        linear_surface(s, prim, v, hit);
    else
        bspline_surface(s, prim, v, hit);
    hit->sh = surface_shading_frame(hit->ng, hit->dp_du);
}

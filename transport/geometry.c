/* Embree geometry: triangle meshes as Embree triangles, Mitsuba's analytic
 * sphere, disk and cylinder and the SDF grid (sdfgrid.c) as user geometry
 * with double-precision intersection, curves as Embree's round curves
 * (curve.c), shapegroups as Embree scenes of their own that instances
 * reference, and the ray queries every integrator goes through. */
#include <float.h>
#include <stdio.h>
#include <math.h>
#include <stdatomic.h>
#include <string.h>

#include "core/sampling.h"
#include "curve.h"
#include "scene.h"
#include "sdfgrid.h"

/* Embree's SoA ray/hit layouts for N-wide packets, in C (the header's
 * accessors are C++ references): the ray has 12 float-sized fields, then the hit. */
static float *ray_field(void *ray, unsigned n, unsigned field, unsigned i) { return (float *)ray + field * n + i; }
enum { RAY_OX, RAY_OY, RAY_OZ, RAY_TNEAR, RAY_DX, RAY_DY, RAY_DZ, RAY_TIME, RAY_TFAR, RAY_MASK, RAY_ID, RAY_FLAGS };
enum { HIT_NGX = 12, HIT_NGY, HIT_NGZ, HIT_U, HIT_V, HIT_PRIM, HIT_GEOM, HIT_INST };

static void bounds_set(struct RTCBounds *b, vec3 lo, vec3 hi)
{
    /* Padded so that float rounding of the box never culls a true hit. */
    float pad = 1e-5f * (1.f + maxf(vmax3(vneg(lo)), vmax3(hi)));
    b->lower_x = lo.x - pad, b->lower_y = lo.y - pad, b->lower_z = lo.z - pad;
    b->upper_x = hi.x + pad, b->upper_y = hi.y + pad, b->upper_z = hi.z + pad;
}

static void user_bounds(const struct RTCBoundsFunctionArguments *args)
{
    const shape *s = args->geometryUserPtr;
    struct RTCBounds *b = args->bounds_o;
    if (s->type == SHAPE_SPHERE) {
        float r = s->radius * (1.f + 1e-5f);
        b->lower_x = s->center.x - r, b->lower_y = s->center.y - r, b->lower_z = s->center.z - r;
        b->upper_x = s->center.x + r, b->upper_y = s->center.y + r, b->upper_z = s->center.z + r;
        return;
    }
    if (s->type == SHAPE_SDFGRID) {
        const float *v = s->sdf->bounds + 6 * (size_t)args->primID;
        bounds_set(b, v3(v[0], v[1], v[2]), v3(v[3], v[4], v[5]));
        return;
    }
    vec3 lo = v3s(INFINITY), hi = v3s(-INFINITY);
    if (s->type == SHAPE_CYLINDER) {
        /* The two end circles' boxes: centre +- sqrt(ex^2 + ey^2) per axis
         * (the circle of axes ex, ey), as Mitsuba's cylinder bbox(). */
        vec3 ex = mat4_vector(&s->to_world, v3(1, 0, 0)), ey = mat4_vector(&s->to_world, v3(0, 1, 0));
        vec3 r = v3(sqrtf(ex.x * ex.x + ey.x * ey.x), sqrtf(ex.y * ex.y + ey.y * ey.y),
                    sqrtf(ex.z * ex.z + ey.z * ey.z));
        for (int c = 0; c < 2; c++) {
            vec3 p = mat4_point(&s->to_world, v3(0, 0, (float)c));
            lo = v3(minf(lo.x, p.x - r.x), minf(lo.y, p.y - r.y), minf(lo.z, p.z - r.z));
            hi = v3(maxf(hi.x, p.x + r.x), maxf(hi.y, p.y + r.y), maxf(hi.z, p.z + r.z));
        }
        bounds_set(b, lo, hi);
        return;
    }
    /* Disk: bound the transformed unit square's corners. */
    for (int c = 0; c < 4; c++) {
        vec3 p = mat4_point(&s->to_world, v3(c & 1 ? 1.f : -1.f, c & 2 ? 1.f : -1.f, 0.f));
        lo = v3(minf(lo.x, p.x), minf(lo.y, p.y), minf(lo.z, p.z));
        hi = v3(maxf(hi.x, p.x), maxf(hi.y, p.y), maxf(hi.z, p.z));
    }
    bounds_set(b, lo, hi);
}

/* p = M p for a double-precision point or direction (w = 1 or 0). */
static void mat4_apply(const mat4 *m, const double v[3], double w, double out[3])
{
    for (int i = 0; i < 3; i++)
        out[i] = m->m[4 * i] * v[0] + m->m[4 * i + 1] * v[1] + m->m[4 * i + 2] * v[2] + m->m[4 * i + 3] * w;
}

/* Nearest t in (tnear, tfar) where the ray meets primitive prim of the shape, or -1. */
static double user_hit_t(const shape *s, unsigned prim, const double o[3], const double d[3], double tnear,
                         double tfar)
{
    if (s->type == SHAPE_SPHERE) {
        double oc[3] = {o[0] - s->center.x, o[1] - s->center.y, o[2] - s->center.z};
        double A = d[0] * d[0] + d[1] * d[1] + d[2] * d[2];
        double B = 2.0 * (oc[0] * d[0] + oc[1] * d[1] + oc[2] * d[2]);
        double C = oc[0] * oc[0] + oc[1] * oc[1] + oc[2] * oc[2] - (double)s->radius * s->radius;
        double t0, t1;
        if (!solve_quadratic(A, B, C, &t0, &t1))
            return -1.0;
        if (t0 > tnear && t0 < tfar)
            return t0;
        if (t1 > tnear && t1 < tfar)
            return t1;
        return -1.0;
    }
    double lo[3], ld[3];
    mat4_apply(&s->to_object, o, 1.0, lo);
    mat4_apply(&s->to_object, d, 0.0, ld);
    if (s->type == SHAPE_CYLINDER) {
        /* The unit tube x^2 + y^2 = 1 in object space (t is shared with the
         * world ray); a root counts when its z lies on [0, 1] (open ends). */
        double t0, t1;
        if (!solve_quadratic(ld[0] * ld[0] + ld[1] * ld[1], 2.0 * (ld[0] * lo[0] + ld[1] * lo[1]),
                             lo[0] * lo[0] + lo[1] * lo[1] - 1.0, &t0, &t1))
            return -1.0;
        double z0 = lo[2] + ld[2] * t0, z1 = lo[2] + ld[2] * t1;
        if (t0 > tnear && t0 < tfar && z0 >= 0.0 && z0 <= 1.0)
            return t0;
        if (t1 > tnear && t1 < tfar && z1 >= 0.0 && z1 <= 1.0)
            return t1;
        return -1.0;
    }
    if (s->type == SHAPE_SDFGRID)
        return sdf_grid_intersect(s->sdf, prim, lo, ld, tnear, tfar);
    /* disk: the plane z = 0, inside the unit circle */
    if (ld[2] == 0.0)
        return -1.0;
    double t = -lo[2] / ld[2];
    if (!(t > tnear && t < tfar))
        return -1.0;
    double lx = lo[0] + t * ld[0], ly = lo[1] + t * ld[1];
    return lx * lx + ly * ly <= 1.0 ? t : -1.0;
}

static void user_intersect(const struct RTCIntersectFunctionNArguments *args)
{
    const shape *s = args->geometryUserPtr;
    void *rh = args->rayhit;
    unsigned n = args->N;
    for (unsigned i = 0; i < n; i++) {
        if (!args->valid[i])
            continue;
        double o[3] = {*ray_field(rh, n, RAY_OX, i), *ray_field(rh, n, RAY_OY, i), *ray_field(rh, n, RAY_OZ, i)};
        double d[3] = {*ray_field(rh, n, RAY_DX, i), *ray_field(rh, n, RAY_DY, i), *ray_field(rh, n, RAY_DZ, i)};
        double t = user_hit_t(s, args->primID, o, d, *ray_field(rh, n, RAY_TNEAR, i), *ray_field(rh, n, RAY_TFAR, i));
        if (t < 0.0)
            continue;
        *ray_field(rh, n, RAY_TFAR, i) = (float)t;
        *ray_field(rh, n, HIT_NGX, i) = 0.f;
        *ray_field(rh, n, HIT_NGY, i) = 0.f;
        *ray_field(rh, n, HIT_NGZ, i) = 1.f;
        *ray_field(rh, n, HIT_U, i) = 0.f;
        *ray_field(rh, n, HIT_V, i) = 0.f;
        *(unsigned *)ray_field(rh, n, HIT_PRIM, i) = args->primID;
        *(unsigned *)ray_field(rh, n, HIT_GEOM, i) = args->geomID;
        *(unsigned *)ray_field(rh, n, HIT_INST, i) = args->context->instID[0];
    }
}

static void user_occluded(const struct RTCOccludedFunctionNArguments *args)
{
    const shape *s = args->geometryUserPtr;
    void *r = args->ray;
    unsigned n = args->N;
    for (unsigned i = 0; i < n; i++) {
        if (!args->valid[i])
            continue;
        double o[3] = {*ray_field(r, n, RAY_OX, i), *ray_field(r, n, RAY_OY, i), *ray_field(r, n, RAY_OZ, i)};
        double d[3] = {*ray_field(r, n, RAY_DX, i), *ray_field(r, n, RAY_DY, i), *ray_field(r, n, RAY_DZ, i)};
        if (user_hit_t(s, args->primID, o, d, *ray_field(r, n, RAY_TNEAR, i), *ray_field(r, n, RAY_TFAR, i)) >= 0.0)
            *ray_field(r, n, RAY_TFAR, i) = -INFINITY;
    }
}

/* Curves are seen from outside only (curve.h): a hit whose normal faces
 * along the ray is passed over, so the ray goes on to the next one, as
 * Embree built with EMBREE_BACKFACE_CULLING_CURVES (Mitsuba's) would. */
static void curve_cull_backface(const struct RTCFilterFunctionNArguments *args)
{
    unsigned n = args->N;
    for (unsigned i = 0; i < n; i++) {
        if (args->valid[i] != -1)
            continue;
        float *ray = (float *)args->ray, *h = (float *)args->hit;
        /* RTCHitN: Ng_x, Ng_y, Ng_z come first, N floats each */
        float dot = *ray_field(ray, n, RAY_DX, i) * h[i] + *ray_field(ray, n, RAY_DY, i) * h[n + i] +
                    *ray_field(ray, n, RAY_DZ, i) * h[2 * n + i];
        if (dot > 0.f)
            args->valid[i] = 0;
    }
}

static void embree_error(void *user, enum RTCError code, const char *message)
{
    pbdr_context *ctx = user;
    pbdr_fail(ctx, PBDR_ERROR_INTERNAL, "embree error %d: %s", (int)code, message ? message : "");
}

static bool embree_memory(void *user, ssize_t bytes, bool post)
{
    pbdr_scene *sc = user;
    (void)post;
    atomic_fetch_add(&sc->embree_bytes, (long long)bytes);
    return true;
}

/* Attaches one shape's geometry to an Embree scene; its geometry id is its
 * index in the array the scene is built from. */
static pbdr_status attach_shape(pbdr_context *ctx, RTCDevice device, RTCScene scene, shape *s)
{
    RTCGeometry g;
    if (s->type == SHAPE_MESH) {
        g = rtcNewGeometry(device, RTC_GEOMETRY_TYPE_TRIANGLE);
        float *vb = rtcSetNewGeometryBuffer(g, RTC_BUFFER_TYPE_VERTEX, 0, RTC_FORMAT_FLOAT3, 3 * sizeof(float),
                                            s->vertex_count);
        unsigned *ib = rtcSetNewGeometryBuffer(g, RTC_BUFFER_TYPE_INDEX, 0, RTC_FORMAT_UINT3, 3 * sizeof(unsigned),
                                               s->face_count);
        if (!vb || !ib) {
            rtcReleaseGeometry(g);
            return pbdr_fail(ctx, PBDR_ERROR_OUT_OF_MEMORY, "shape '%s': Embree buffers", s->id);
        }
        memcpy(vb, s->positions, 3 * sizeof(float) * s->vertex_count);
        memcpy(ib, s->indices, 3 * sizeof(unsigned) * s->face_count);
        s->rtc_vertices = vb;
        s->built_version = s->version;
    } else if (s->type == SHAPE_LINEAR_CURVE || s->type == SHAPE_BSPLINE_CURVE) {
        g = rtcNewGeometry(device, s->type == SHAPE_LINEAR_CURVE ? RTC_GEOMETRY_TYPE_ROUND_LINEAR_CURVE
                                                                 : RTC_GEOMETRY_TYPE_ROUND_BSPLINE_CURVE);
        float *vb = rtcSetNewGeometryBuffer(g, RTC_BUFFER_TYPE_VERTEX, 0, RTC_FORMAT_FLOAT4, 4 * sizeof(float),
                                            s->curve_point_count);
        unsigned *ib = rtcSetNewGeometryBuffer(g, RTC_BUFFER_TYPE_INDEX, 0, RTC_FORMAT_UINT, sizeof(unsigned),
                                               s->curve_segment_count);
        if (!vb || !ib) {
            rtcReleaseGeometry(g);
            return pbdr_fail(ctx, PBDR_ERROR_OUT_OF_MEMORY, "shape '%s': Embree buffers", s->id);
        }
        memcpy(vb, s->curve_points, 4 * sizeof(float) * s->curve_point_count);
        memcpy(ib, s->curve_segments, sizeof(unsigned) * s->curve_segment_count);
        rtcSetGeometryIntersectFilterFunction(g, curve_cull_backface);
        rtcSetGeometryOccludedFilterFunction(g, curve_cull_backface);
        s->rtc_curve_points = vb;
        s->built_version = s->version;
    } else if (s->type == SHAPE_INSTANCE) {
        g = rtcNewGeometry(device, RTC_GEOMETRY_TYPE_INSTANCE);
        rtcSetGeometryInstancedScene(g, s->group->rtc);
        float xfm[12];
        for (int i = 0; i < 12; i++)
            xfm[i] = (float)s->to_world.m[i];
        rtcSetGeometryTransform(g, 0, RTC_FORMAT_FLOAT3X4_ROW_MAJOR, xfm);
    } else {
        g = rtcNewGeometry(device, RTC_GEOMETRY_TYPE_USER);
        rtcSetGeometryUserPrimitiveCount(g, s->type == SHAPE_SDFGRID ? (unsigned)s->sdf->voxel_count : 1);
        rtcSetGeometryUserData(g, s);
        rtcSetGeometryBoundsFunction(g, user_bounds, s);
        rtcSetGeometryIntersectFunction(g, user_intersect);
        rtcSetGeometryOccludedFunction(g, user_occluded);
    }
    rtcCommitGeometry(g);
    s->geom_id = rtcAttachGeometry(scene, g);
    rtcReleaseGeometry(g);
    return PBDR_OK;
}

static RTCScene new_rtc_scene(RTCDevice device)
{
    RTCScene scene = rtcNewScene(device);
    rtcSetSceneFlags(scene, RTC_SCENE_FLAG_NONE);
    rtcSetSceneBuildQuality(scene, RTC_BUILD_QUALITY_HIGH);
    return scene;
}

pbdr_status scene_commit_geometry(pbdr_context *ctx, pbdr_scene *sc)
{
    char config[64];
    snprintf(config, sizeof config, "threads=%d", ctx->threads);
    sc->device = rtcNewDevice(config);
    if (!sc->device)
        return pbdr_fail(ctx, PBDR_ERROR_INTERNAL, "cannot create an Embree device (error %d)",
                         (int)rtcGetDeviceError(NULL));
    rtcSetDeviceErrorFunction(sc->device, embree_error, ctx);
    rtcSetDeviceMemoryMonitorFunction(sc->device, embree_memory, sc);
    /* Each shapegroup is a scene of its own, which instances reference. */
    pbdr_status st = PBDR_OK;
    for (size_t i = 0; i < sc->group_count && st == PBDR_OK; i++) {
        shape_group *grp = sc->groups[i];
        grp->rtc = new_rtc_scene(sc->device);
        for (size_t k = 0; k < grp->shape_count && st == PBDR_OK; k++)
            st = attach_shape(ctx, sc->device, grp->rtc, &grp->shapes[k]);
        rtcCommitScene(grp->rtc);
    }
    sc->rtc = new_rtc_scene(sc->device);
    for (size_t i = 0; i < sc->shape_count && st == PBDR_OK; i++)
        st = attach_shape(ctx, sc->device, sc->rtc, &sc->shapes[i]);
    if (st != PBDR_OK)
        return st;
    rtcCommitScene(sc->rtc);
    enum RTCError err = rtcGetDeviceError(sc->device);
    if (err != RTC_ERROR_NONE)
        return pbdr_fail(ctx, PBDR_ERROR_INTERNAL, "building the Embree scene failed (error %d)", (int)err);
    long long used = atomic_load(&sc->embree_bytes);
    sc->memory_bytes += used > 0 ? (size_t)used : 0;
    struct RTCBounds b;
    rtcGetSceneBounds(sc->rtc, &b);
    sc->bbox_min = v3(b.lower_x, b.lower_y, b.lower_z);
    sc->bbox_max = v3(b.upper_x, b.upper_y, b.upper_z);
    return PBDR_OK;
}

pbdr_status scene_update_geometry(pbdr_context *ctx, pbdr_scene *sc)
{
    int changed = 0;
    for (size_t i = 0; i < sc->shape_count; i++) {
        shape *s = &sc->shapes[i];
        int curve = shape_is_curve(s);
        if ((s->type != SHAPE_MESH && !curve) || s->built_version == s->version)
            continue;
        if (curve)
            memcpy(s->rtc_curve_points, s->curve_points, 4 * sizeof(float) * s->curve_point_count);
        else
            memcpy(s->rtc_vertices, s->positions, 3 * sizeof(float) * s->vertex_count);
        RTCGeometry g = rtcGetGeometry(sc->rtc, s->geom_id);
        rtcUpdateGeometryBuffer(g, RTC_BUFFER_TYPE_VERTEX, 0);
        rtcCommitGeometry(g);
        s->built_version = s->version;
        changed = 1;
    }
    if (!changed)
        return PBDR_OK;
    rtcCommitScene(sc->rtc);
    enum RTCError err = rtcGetDeviceError(sc->device);
    if (err != RTC_ERROR_NONE)
        return pbdr_fail(ctx, PBDR_ERROR_INTERNAL, "rebuilding the Embree scene failed (error %d)", (int)err);
    struct RTCBounds b;
    rtcGetSceneBounds(sc->rtc, &b);
    sc->bbox_min = v3(b.lower_x, b.lower_y, b.lower_z);
    sc->bbox_max = v3(b.upper_x, b.upper_y, b.upper_z);
    return PBDR_OK;
}

int scene_has_vertex_grads(const pbdr_scene *sc)
{
    for (size_t i = 0; i < sc->shape_count; i++)
        if (sc->shapes[i].grad_positions)
            return 1;
    return 0;
}

frame surface_shading_frame(vec3 n, vec3 dp_du)
{
    vec3 s = vsub(dp_du, vscale(n, vdot(n, dp_du)));
    float len2 = vdot(s, s);
    if (!(len2 > 0.f))
        return frame_from_normal(n);
    frame f;
    f.n = n;
    f.s = vscale(s, 1.f / sqrtf(len2));
    f.t = vcross(n, f.s);
    return f;
}

/* Mitsuba's cylinder surface at object-space point local (on the tube):
 * dp/du = to_world (2 pi (-y, x, 0)), dp/dv = to_world (0, 0, 1), the normal
 * their cross product (outward; flip_normals already holds the flip for a
 * mirroring to_world), uv = (phi / 2 pi, z). */
static vec3 cylinder_frame(const shape *s, vec3 local, vec3 *dp_du, vec3 *dp_dv, vec2 *uv)
{
    *dp_du = mat4_vector(&s->to_world, v3(-2.f * PI_F * local.y, 2.f * PI_F * local.x, 0.f));
    *dp_dv = mat4_vector(&s->to_world, v3(0.f, 0.f, 1.f));
    vec3 n = vnormalize(vcross(*dp_du, *dp_dv));
    float phi = atan2f(local.y, local.x);
    if (phi < 0.f)
        phi += 2.f * PI_F;
    *uv = (vec2){phi * INV_TWO_PI_F, local.z};
    return s->flip_normals ? vneg(n) : n;
}

/* The sphere's uv (phi / 2 pi, theta / pi) of an object-space unit direction,
 * and dp/du, dp/dv (Mitsuba's sphere) through to_world, which maps the unit
 * sphere onto it (radius included). */
static vec2 sphere_uv(const shape *s, vec3 local, vec3 *dp_du, vec3 *dp_dv)
{
    float phi = atan2f(local.y, local.x);
    if (phi < 0.f)
        phi += 2.f * PI_F;
    float rd = sqrtf(local.x * local.x + local.y * local.y);
    *dp_du = mat4_vector(&s->to_world, vscale(v3(-local.y, local.x, 0.f), 2.f * PI_F));
    *dp_dv = mat4_vector(&s->to_world, rd > 0.f ? vscale(v3(local.z * local.x / rd, local.z * local.y / rd, -rd), PI_F)
                                                : v3(PI_F, 0.f, 0.f));
    return (vec2){phi * INV_TWO_PI_F, acosf(clampf(local.z, -1.f, 1.f)) * INV_PI_F};
}

/* dp/du and dp/dv of a triangle from its edges e1 = p1 - p0, e2 = p2 - p0
 * and uv differences (Mitsuba's mesh: the change of variables from
 * barycentrics to uv); without uvs, or with degenerate ones, Mitsuba's
 * coordinate system around the face normal. */
static void triangle_dp_duv(vec3 e1, vec3 e2, vec3 face_n, const float *uv0, const float *uv1, const float *uv2,
                            surface_hit *hit)
{
    if (uv0) {
        float du0 = uv1[0] - uv0[0], dv0 = uv1[1] - uv0[1], du1 = uv2[0] - uv0[0], dv1 = uv2[1] - uv0[1];
        float det = du0 * dv1 - dv0 * du1;
        if (det != 0.f) {
            float inv = 1.f / det;
            hit->dp_du = vscale(vsub(vscale(e1, dv1), vscale(e2, dv0)), inv);
            hit->dp_dv = vscale(vsub(vscale(e2, du0), vscale(e1, du1)), inv);
            return;
        }
    }
    frame f = frame_from_normal(face_n);
    hit->dp_du = f.s;
    hit->dp_dv = f.t;
}

void mesh_face_tangents(const shape *s, uint32_t f, vec3 *dp_du, vec3 *dp_dv)
{
    const uint32_t *tri = s->indices + 3 * (size_t)f;
    const float *p0 = s->positions + 3 * tri[0], *p1 = s->positions + 3 * tri[1], *p2 = s->positions + 3 * tri[2];
    vec3 a = v3(p0[0], p0[1], p0[2]), b = v3(p1[0], p1[1], p1[2]), c = v3(p2[0], p2[1], p2[2]);
    surface_hit h;
    vec3 e1 = vsub(b, a), e2 = vsub(c, a);
    if (s->uvs)
        triangle_dp_duv(e1, e2, vnormalize(vcross(e1, e2)), s->uvs + 2 * tri[0], s->uvs + 2 * tri[1],
                        s->uvs + 2 * tri[2], &h);
    else
        triangle_dp_duv(e1, e2, vnormalize(vcross(e1, e2)), NULL, NULL, NULL, &h);
    *dp_du = h.dp_du;
    *dp_dv = h.dp_dv;
}

/* The hit on shape s (in the space its data lives in: the world, or its
 * group's space) of the ray o + t d found by Embree (prim, barycentrics u, v).
 * The shading frame's s axis follows dp/du, as in Mitsuba 3. */
static void shape_surface(const shape *s, uint32_t prim, float u, float v, vec3 o, vec3 d, float t,
                          surface_hit *hit)
{
    hit->shape = s;
    hit->prim = prim;
    hit->p = vmadd(o, d, t);
    hit->bary = (vec2){u, v};
    hit->dp_du = hit->dp_dv = v3s(0.f); /* a shape that leaves them gets an arbitrary frame around ns */
    vec3 ns;
    if (s->type == SHAPE_MESH) {
        const uint32_t *tri = s->indices + 3 * (size_t)prim;
        const float *p0 = s->positions + 3 * tri[0], *p1 = s->positions + 3 * tri[1],
                    *p2 = s->positions + 3 * tri[2];
        vec3 a = v3(p0[0], p0[1], p0[2]), b = v3(p1[0], p1[1], p1[2]), c = v3(p2[0], p2[1], p2[2]);
        float b1 = u, b2 = v, b0 = 1.f - b1 - b2;
        /* Interpolate the position from the vertices: more precise than o + t d. */
        hit->p = vadd(vadd(vscale(a, b0), vscale(b, b1)), vscale(c, b2));
        hit->ng = vnormalize(vcross(vsub(b, a), vsub(c, a)));
        if (s->uvs) {
            const float *t0 = s->uvs + 2 * tri[0], *t1 = s->uvs + 2 * tri[1], *t2 = s->uvs + 2 * tri[2];
            hit->uv = (vec2){b0 * t0[0] + b1 * t1[0] + b2 * t2[0], b0 * t0[1] + b1 * t1[1] + b2 * t2[1]};
            triangle_dp_duv(vsub(b, a), vsub(c, a), hit->ng, t0, t1, t2, hit);
        } else {
            hit->uv = (vec2){b1, b2};
            triangle_dp_duv(vsub(b, a), vsub(c, a), hit->ng, NULL, NULL, NULL, hit);
        }
        if (s->normals) {
            const float *n0 = s->normals + 3 * tri[0], *n1 = s->normals + 3 * tri[1],
                        *n2 = s->normals + 3 * tri[2];
            ns = vnormalize(v3(b0 * n0[0] + b1 * n1[0] + b2 * n2[0], b0 * n0[1] + b1 * n1[1] + b2 * n2[1],
                               b0 * n0[2] + b1 * n1[2] + b2 * n2[2]));
            /* Keep the geometric normal on the side of the shading normal (as Mitsuba). */
            if (vdot(ns, hit->ng) < 0.f)
                hit->ng = vneg(hit->ng);
        } else {
            ns = hit->ng;
        }
        if (s->flip_normals) {
            hit->ng = vneg(hit->ng);
            ns = vneg(ns);
        }
    } else if (s->type == SHAPE_SPHERE) {
        vec3 n = vnormalize(vsub(hit->p, s->center));
        /* Re-project onto the surface to remove the error of o + t d. */
        hit->p = vmadd(s->center, n, s->radius);
        hit->uv = sphere_uv(s, vnormalize(mat4_vector(&s->to_object, n)), &hit->dp_du, &hit->dp_dv);
        if (s->flip_normals)
            n = vneg(n);
        hit->ng = ns = n;
    } else if (s->type == SHAPE_CYLINDER) {
        vec3 local = mat4_point(&s->to_object, hit->p);
        /* Re-project onto the tube (Mitsuba rescales x, y to unit length). */
        float inv_r = 1.f / sqrtf(local.x * local.x + local.y * local.y);
        local.x *= inv_r;
        local.y *= inv_r;
        hit->p = mat4_point(&s->to_world, local);
        hit->ng = ns = cylinder_frame(s, local, &hit->dp_du, &hit->dp_dv, &hit->uv);
    } else if (shape_is_curve(s)) {
        curve_surface(s, prim, u, hit);
        return;
    } else if (s->type == SHAPE_SDFGRID) {
        /* Mitsuba: the geometric normal is the SDF's gradient, the shading
         * normal that or the smooth blend; no uv. */
        vec3 local = mat4_point(&s->to_object, hit->p);
        hit->ng = vnormalize(mat4_normal(&s->to_object, sdf_grid_gradient(s->sdf, local)));
        ns = s->sdf->smooth_normals ? vnormalize(mat4_normal(&s->to_object, sdf_grid_smooth_normal(s->sdf, local)))
                                    : hit->ng;
        hit->uv = (vec2){0.f, 0.f};
    } else {
        vec3 lp = mat4_point(&s->to_object, hit->p);
        float r = sqrtf(lp.x * lp.x + lp.y * lp.y);
        float phi = atan2f(lp.y, lp.x);
        if (phi < 0.f)
            phi += 2.f * PI_F;
        hit->uv = (vec2){r, phi * INV_TWO_PI_F};
        ns = s->flip_normals ? vneg(s->disk_normal) : s->disk_normal;
        hit->ng = ns;
        /* Mitsuba's disk: unit radial and azimuthal directions of the object space, transformed. */
        float cos_phi = r > 0.f ? lp.x / r : 1.f, sin_phi = r > 0.f ? lp.y / r : 0.f;
        hit->dp_du = mat4_vector(&s->to_world, v3(cos_phi, sin_phi, 0.f));
        hit->dp_dv = mat4_vector(&s->to_world, v3(-sin_phi, cos_phi, 0.f));
    }
    hit->sh = surface_shading_frame(ns, hit->dp_du);
}

/* Maps a hit computed in an instance's group space to the world: positions
 * and tangents by to_world, normals by its inverse transpose, as Mitsuba's
 * instance does; the shading frame is rebuilt from them, so that an
 * instance shades exactly like a copy of its shapes. */
static void instance_to_world(const shape *inst, surface_hit *hit)
{
    hit->p = mat4_point(&inst->to_world, hit->p);
    hit->ng = vnormalize(mat4_normal(&inst->to_object, hit->ng));
    hit->dp_du = mat4_vector(&inst->to_world, hit->dp_du);
    hit->dp_dv = mat4_vector(&inst->to_world, hit->dp_dv);
    vec3 n = vnormalize(mat4_normal(&inst->to_object, hit->sh.n));
    hit->sh = surface_shading_frame(n, hit->dp_du);
    hit->instance = inst;
}

/* Fills the surface frame of a hit found by Embree. Geometry ids are
 * assigned in shape order, so they index sc->shapes, or the instanced
 * group's shapes for a hit inside an instance. */
static void surface_hit_complete(const pbdr_scene *sc, const struct RTCRayHit *rh, vec3 o, vec3 d,
                                 surface_hit *hit)
{
    hit->t = rh->ray.tfar;
    hit->instance = NULL;
    unsigned inst_id = rh->hit.instID[0];
    if (inst_id == RTC_INVALID_GEOMETRY_ID) {
        shape_surface(&sc->shapes[rh->hit.geomID], rh->hit.primID, rh->hit.u, rh->hit.v, o, d, hit->t, hit);
        return;
    }
    const shape *inst = &sc->shapes[inst_id];
    vec3 lo = mat4_point(&inst->to_object, o), ld = mat4_vector(&inst->to_object, d);
    shape_surface(&inst->group->shapes[rh->hit.geomID], rh->hit.primID, rh->hit.u, rh->hit.v, lo, ld, hit->t, hit);
    instance_to_world(inst, hit);
}

int scene_intersect(const pbdr_scene *sc, vec3 o, vec3 d, float tmin, float tmax, surface_hit *hit)
{
    struct RTCIntersectContext ictx;
    rtcInitIntersectContext(&ictx);
    struct RTCRayHit rh;
    rh.ray.org_x = o.x, rh.ray.org_y = o.y, rh.ray.org_z = o.z;
    rh.ray.dir_x = d.x, rh.ray.dir_y = d.y, rh.ray.dir_z = d.z;
    rh.ray.tnear = tmin;
    rh.ray.tfar = tmax;
    rh.ray.time = 0.f;
    rh.ray.mask = 0xffffffffu;
    rh.ray.id = 0;
    rh.ray.flags = 0;
    rh.hit.geomID = RTC_INVALID_GEOMETRY_ID;
    rh.hit.instID[0] = RTC_INVALID_GEOMETRY_ID;
    rtcIntersect1(sc->rtc, &ictx, &rh);
    if (rh.hit.geomID == RTC_INVALID_GEOMETRY_ID)
        return 0;
    surface_hit_complete(sc, &rh, o, d, hit);
    return 1;
}

int scene_occluded(const pbdr_scene *sc, vec3 o, vec3 d, float tmin, float tmax)
{
    struct RTCIntersectContext ictx;
    rtcInitIntersectContext(&ictx);
    struct RTCRay r;
    r.org_x = o.x, r.org_y = o.y, r.org_z = o.z;
    r.dir_x = d.x, r.dir_y = d.y, r.dir_z = d.z;
    r.tnear = tmin;
    r.tfar = tmax;
    r.time = 0.f;
    r.mask = 0xffffffffu;
    r.id = 0;
    r.flags = 0;
    rtcOccluded1(sc->rtc, &ictx, &r);
    return r.tfar < 0.f;
}

vec3 surface_offset(const surface_hit *hit, vec3 dir)
{
    /* Push along the geometric normal by an amount relative to the position's
     * magnitude (float spacing grows with it). */
    float mag = maxf(fabsf(hit->p.x), maxf(fabsf(hit->p.y), fabsf(hit->p.z)));
    float eps = (1.f + mag) * 2e-5f;
    return vmadd(hit->p, hit->ng, vdot(dir, hit->ng) >= 0.f ? eps : -eps);
}

vec3 shape_sample_point(const shape *s, vec2 u, float u_tri, vec3 *normal_out, vec2 *uv_out, uint32_t *prim_out,
                        vec2 *bary_out, float *pdf_area)
{
    vec3 p, n;
    vec2 uv;
    *prim_out = 0;
    *bary_out = (vec2){0.f, 0.f};
    if (s->type == SHAPE_MESH) {
        size_t f = distrib1d_sample(&s->area_distrib, u_tri, NULL);
        const uint32_t *tri = s->indices + 3 * f;
        const float *p0 = s->positions + 3 * tri[0], *p1 = s->positions + 3 * tri[1],
                    *p2 = s->positions + 3 * tri[2];
        vec3 a = v3(p0[0], p0[1], p0[2]), b = v3(p1[0], p1[1], p1[2]), c = v3(p2[0], p2[1], p2[2]);
        vec2 bc = warp_uniform_triangle(u);
        float b0 = 1.f - bc.x - bc.y;
        *prim_out = (uint32_t)f;
        *bary_out = bc;
        p = vadd(vadd(vscale(a, b0), vscale(b, bc.x)), vscale(c, bc.y));
        n = vnormalize(vcross(vsub(b, a), vsub(c, a)));
        if (s->normals) {
            const float *n0 = s->normals + 3 * tri[0], *n1 = s->normals + 3 * tri[1],
                        *n2 = s->normals + 3 * tri[2];
            vec3 ns = v3(b0 * n0[0] + bc.x * n1[0] + bc.y * n2[0], b0 * n0[1] + bc.x * n1[1] + bc.y * n2[1],
                         b0 * n0[2] + bc.x * n1[2] + bc.y * n2[2]);
            if (vdot(ns, n) < 0.f)
                n = vneg(n);
        }
        if (s->uvs) {
            const float *t0 = s->uvs + 2 * tri[0], *t1 = s->uvs + 2 * tri[1], *t2 = s->uvs + 2 * tri[2];
            uv = (vec2){b0 * t0[0] + bc.x * t1[0] + bc.y * t2[0], b0 * t0[1] + bc.x * t1[1] + bc.y * t2[1]};
        } else {
            uv = bc;
        }
        if (s->flip_normals)
            n = vneg(n);
    } else if (s->type == SHAPE_SPHERE) {
        vec3 local = warp_uniform_sphere(u);
        p = mat4_point(&s->to_world, local);
        n = vnormalize(vsub(p, s->center));
        vec3 dp_du, dp_dv;
        uv = sphere_uv(s, local, &dp_du, &dp_dv);
        if (s->flip_normals)
            n = vneg(n);
    } else if (s->type == SHAPE_CYLINDER) {
        /* Mitsuba: uniform in (phi, z) of the tube, uv = (u.y, u.x); the
         * normal is the one a ray hitting that point gets. */
        float phi = 2.f * PI_F * u.y;
        vec3 local = v3(cosf(phi), sinf(phi), u.x), dp_du, dp_dv;
        p = mat4_point(&s->to_world, local);
        n = cylinder_frame(s, local, &dp_du, &dp_dv, &uv);
        uv = (vec2){u.y, u.x};
    } else {
        vec2 d = warp_disk_concentric(u);
        p = mat4_point(&s->to_world, v3(d.x, d.y, 0.f));
        n = s->flip_normals ? vneg(s->disk_normal) : s->disk_normal;
        float phi = atan2f(d.y, d.x);
        if (phi < 0.f)
            phi += 2.f * PI_F;
        uv = (vec2){sqrtf(d.x * d.x + d.y * d.y), phi * INV_TWO_PI_F};
    }
    *normal_out = n;
    *uv_out = uv;
    *pdf_area = 1.f / s->area;
    return p;
}

const mesh_attribute *shape_find_attribute(const shape *s, const char *name)
{
    for (size_t i = 0; i < s->attribute_count; i++)
        if (strcmp(s->attributes[i].name, name) == 0)
            return &s->attributes[i];
    return NULL;
}

int shape_attribute_eval(const mesh_attribute *a, const surface_hit *hit, float out[MESH_ATTRIBUTE_MAX_CHANNELS])
{
    const shape *s = hit->shape;
    int ch = a->channels;
    if (mesh_attribute_is_face(a)) {
        memcpy(out, a->data + (size_t)ch * hit->prim, (size_t)ch * sizeof *out);
        return ch;
    }
    /* Mitsuba's interpolate_attribute: barycentric over the triangle's corners. */
    const uint32_t *tri = s->indices + 3 * (size_t)hit->prim;
    float b1 = hit->bary.x, b2 = hit->bary.y, b0 = 1.f - b1 - b2;
    const float *v0 = a->data + (size_t)ch * tri[0], *v1 = a->data + (size_t)ch * tri[1],
                *v2 = a->data + (size_t)ch * tri[2];
    for (int c = 0; c < ch; c++)
        out[c] = b0 * v0[c] + b1 * v1[c] + b2 * v2[c];
    return ch;
}

/* Embree geometry: triangle meshes as Embree triangles, Mitsuba's analytic
 * sphere and disk as user geometry with double-precision intersection, and
 * the ray queries every integrator goes through. */
#include <float.h>
#include <stdio.h>
#include <math.h>
#include <stdatomic.h>
#include <string.h>

#include "core/sampling.h"
#include "scene.h"

/* Embree's SoA ray/hit layouts for N-wide packets, in C (the header's
 * accessors are C++ references): the ray has 12 float-sized fields, then the hit. */
static float *ray_field(void *ray, unsigned n, unsigned field, unsigned i) { return (float *)ray + field * n + i; }
enum { RAY_OX, RAY_OY, RAY_OZ, RAY_TNEAR, RAY_DX, RAY_DY, RAY_DZ, RAY_TIME, RAY_TFAR, RAY_MASK, RAY_ID, RAY_FLAGS };
enum { HIT_NGX = 12, HIT_NGY, HIT_NGZ, HIT_U, HIT_V, HIT_PRIM, HIT_GEOM, HIT_INST };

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
    /* Disk: bound the transformed unit square's corners. */
    vec3 lo = v3s(INFINITY), hi = v3s(-INFINITY);
    for (int c = 0; c < 4; c++) {
        vec3 p = mat4_point(&s->to_world, v3(c & 1 ? 1.f : -1.f, c & 2 ? 1.f : -1.f, 0.f));
        lo = v3(minf(lo.x, p.x), minf(lo.y, p.y), minf(lo.z, p.z));
        hi = v3(maxf(hi.x, p.x), maxf(hi.y, p.y), maxf(hi.z, p.z));
    }
    float pad = 1e-5f * (1.f + maxf(vmax3(vneg(lo)), vmax3(hi)));
    b->lower_x = lo.x - pad, b->lower_y = lo.y - pad, b->lower_z = lo.z - pad;
    b->upper_x = hi.x + pad, b->upper_y = hi.y + pad, b->upper_z = hi.z + pad;
}

/* Nearest t in (tnear, tfar) where the ray meets the shape, or -1. */
static double user_hit_t(const shape *s, const double o[3], const double d[3], double tnear, double tfar)
{
    if (s->type == SHAPE_SPHERE) {
        /* Stable quadratic (Press et al.) in double precision, as Mitsuba does. */
        double oc[3] = {o[0] - s->center.x, o[1] - s->center.y, o[2] - s->center.z};
        double A = d[0] * d[0] + d[1] * d[1] + d[2] * d[2];
        double B = 2.0 * (oc[0] * d[0] + oc[1] * d[1] + oc[2] * d[2]);
        double C = oc[0] * oc[0] + oc[1] * oc[1] + oc[2] * oc[2] - (double)s->radius * s->radius;
        double disc = B * B - 4.0 * A * C;
        if (disc < 0.0)
            return -1.0;
        double q = B < 0.0 ? -0.5 * (B - sqrt(disc)) : -0.5 * (B + sqrt(disc));
        double t0 = q / A, t1 = q != 0.0 ? C / q : t0;
        if (t0 > t1) {
            double t = t0;
            t0 = t1;
            t1 = t;
        }
        if (t0 > tnear && t0 < tfar)
            return t0;
        if (t1 > tnear && t1 < tfar)
            return t1;
        return -1.0;
    }
    const double *m = s->to_object.m;
    double lo_z = m[8] * o[0] + m[9] * o[1] + m[10] * o[2] + m[11];
    double ld_z = m[8] * d[0] + m[9] * d[1] + m[10] * d[2];
    if (ld_z == 0.0)
        return -1.0;
    double t = -lo_z / ld_z;
    if (!(t > tnear && t < tfar))
        return -1.0;
    double p[3] = {o[0] + t * d[0], o[1] + t * d[1], o[2] + t * d[2]};
    double lx = m[0] * p[0] + m[1] * p[1] + m[2] * p[2] + m[3];
    double ly = m[4] * p[0] + m[5] * p[1] + m[6] * p[2] + m[7];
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
        double t = user_hit_t(s, o, d, *ray_field(rh, n, RAY_TNEAR, i), *ray_field(rh, n, RAY_TFAR, i));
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
        if (user_hit_t(s, o, d, *ray_field(r, n, RAY_TNEAR, i), *ray_field(r, n, RAY_TFAR, i)) >= 0.0)
            *ray_field(r, n, RAY_TFAR, i) = -INFINITY;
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
    sc->rtc = rtcNewScene(sc->device);
    rtcSetSceneFlags(sc->rtc, RTC_SCENE_FLAG_NONE);
    rtcSetSceneBuildQuality(sc->rtc, RTC_BUILD_QUALITY_HIGH);
    for (size_t i = 0; i < sc->shape_count; i++) {
        shape *s = &sc->shapes[i];
        RTCGeometry g;
        if (s->type == SHAPE_MESH) {
            g = rtcNewGeometry(sc->device, RTC_GEOMETRY_TYPE_TRIANGLE);
            float *vb = rtcSetNewGeometryBuffer(g, RTC_BUFFER_TYPE_VERTEX, 0, RTC_FORMAT_FLOAT3,
                                                3 * sizeof(float), s->vertex_count);
            unsigned *ib = rtcSetNewGeometryBuffer(g, RTC_BUFFER_TYPE_INDEX, 0, RTC_FORMAT_UINT3,
                                                   3 * sizeof(unsigned), s->face_count);
            if (!vb || !ib) {
                rtcReleaseGeometry(g);
                return pbdr_fail(ctx, PBDR_ERROR_OUT_OF_MEMORY, "shape '%s': Embree buffers", s->id);
            }
            memcpy(vb, s->positions, 3 * sizeof(float) * s->vertex_count);
            memcpy(ib, s->indices, 3 * sizeof(unsigned) * s->face_count);
            s->rtc_vertices = vb;
            s->built_version = s->version;
        } else {
            g = rtcNewGeometry(sc->device, RTC_GEOMETRY_TYPE_USER);
            rtcSetGeometryUserPrimitiveCount(g, 1);
            rtcSetGeometryUserData(g, s);
            rtcSetGeometryBoundsFunction(g, user_bounds, s);
            rtcSetGeometryIntersectFunction(g, user_intersect);
            rtcSetGeometryOccludedFunction(g, user_occluded);
        }
        rtcCommitGeometry(g);
        s->geom_id = rtcAttachGeometry(sc->rtc, g);
        rtcReleaseGeometry(g);
    }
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
        if (s->type != SHAPE_MESH || s->built_version == s->version)
            continue;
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

/* Fills the surface frame of a hit found by Embree. */
static void surface_hit_complete(const pbdr_scene *sc, const struct RTCRayHit *rh, vec3 o, vec3 d,
                                 surface_hit *hit)
{
    const shape *s = NULL;
    /* Geometry ids are assigned in shape order, so they index sc->shapes. */
    s = &sc->shapes[rh->hit.geomID];
    hit->t = rh->ray.tfar;
    hit->shape = s;
    hit->prim = rh->hit.primID;
    hit->p = vmadd(o, d, hit->t);
    hit->dp_du = hit->dp_dv = v3s(0.f); /* a shape that leaves them gets an arbitrary frame around ns */
    vec3 ns;
    if (s->type == SHAPE_MESH) {
        const uint32_t *tri = s->indices + 3 * (size_t)hit->prim;
        const float *p0 = s->positions + 3 * tri[0], *p1 = s->positions + 3 * tri[1],
                    *p2 = s->positions + 3 * tri[2];
        vec3 a = v3(p0[0], p0[1], p0[2]), b = v3(p1[0], p1[1], p1[2]), c = v3(p2[0], p2[1], p2[2]);
        float b1 = rh->hit.u, b2 = rh->hit.v, b0 = 1.f - b1 - b2;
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
    } else if (s->type == SHAPE_SPHERE) {
        vec3 local = vscale(vsub(hit->p, s->center), 1.f / s->radius);
        local = vnormalize(local);
        /* Re-project onto the surface to remove the error of o + t d. */
        hit->p = vmadd(s->center, local, s->radius);
        float phi = atan2f(local.y, local.x);
        if (phi < 0.f)
            phi += 2.f * PI_F;
        hit->uv = (vec2){phi * INV_TWO_PI_F, acosf(clampf(local.z, -1.f, 1.f)) * INV_PI_F};
        hit->ng = local;
        ns = local;
        /* Mitsuba's sphere: u = phi / 2 pi, v = theta / pi. */
        float rd = sqrtf(local.x * local.x + local.y * local.y);
        hit->dp_du = vscale(v3(-local.y, local.x, 0.f), 2.f * PI_F * s->radius);
        hit->dp_dv = rd > 0.f ? vscale(v3(local.z * local.x / rd, local.z * local.y / rd, -rd), PI_F * s->radius)
                              : v3(PI_F * s->radius, 0.f, 0.f);
    } else {
        vec3 lp = mat4_point(&s->to_object, hit->p);
        float r = sqrtf(lp.x * lp.x + lp.y * lp.y);
        float phi = atan2f(lp.y, lp.x);
        if (phi < 0.f)
            phi += 2.f * PI_F;
        hit->uv = (vec2){r, phi * INV_TWO_PI_F};
        hit->ng = s->disk_normal;
        ns = s->disk_normal;
        /* Mitsuba's disk: unit radial and azimuthal directions of the object space, transformed. */
        float cos_phi = r > 0.f ? lp.x / r : 1.f, sin_phi = r > 0.f ? lp.y / r : 0.f;
        hit->dp_du = mat4_vector(&s->to_world, v3(cos_phi, sin_phi, 0.f));
        hit->dp_dv = mat4_vector(&s->to_world, v3(-sin_phi, cos_phi, 0.f));
    }
    if (s->flip_normals) {
        hit->ng = vneg(hit->ng);
        ns = vneg(ns);
    }
    hit->sh = surface_shading_frame(ns, hit->dp_du);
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

vec3 shape_sample_point(const shape *s, vec2 u, float u_tri, vec3 *normal_out, vec2 *uv_out, float *pdf_area)
{
    vec3 p, n;
    vec2 uv;
    if (s->type == SHAPE_MESH) {
        size_t f = distrib1d_sample(&s->area_distrib, u_tri, NULL);
        const uint32_t *tri = s->indices + 3 * f;
        const float *p0 = s->positions + 3 * tri[0], *p1 = s->positions + 3 * tri[1],
                    *p2 = s->positions + 3 * tri[2];
        vec3 a = v3(p0[0], p0[1], p0[2]), b = v3(p1[0], p1[1], p1[2]), c = v3(p2[0], p2[1], p2[2]);
        vec2 bc = warp_uniform_triangle(u);
        float b0 = 1.f - bc.x - bc.y;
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
    } else if (s->type == SHAPE_SPHERE) {
        n = warp_uniform_sphere(u);
        p = vmadd(s->center, n, s->radius);
        float phi = atan2f(n.y, n.x);
        if (phi < 0.f)
            phi += 2.f * PI_F;
        uv = (vec2){phi * INV_TWO_PI_F, acosf(clampf(n.z, -1.f, 1.f)) * INV_PI_F};
    } else {
        vec2 d = warp_disk_concentric(u);
        p = mat4_point(&s->to_world, v3(d.x, d.y, 0.f));
        n = s->disk_normal;
        float phi = atan2f(d.y, d.x);
        if (phi < 0.f)
            phi += 2.f * PI_F;
        uv = (vec2){sqrtf(d.x * d.x + d.y * d.y), phi * INV_TWO_PI_F};
    }
    if (s->flip_normals)
        n = vneg(n);
    *normal_out = n;
    *uv_out = uv;
    *pdf_area = 1.f / s->area;
    return p;
}

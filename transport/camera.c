/* The perspective, thin-lens and orthographic sensors and the reconstruction
 * filters, with Mitsuba 3's conventions: the camera looks down +z of its
 * to_world frame, +x of that frame points to the image's left, film position
 * (0,0) is the top-left.
 *
 * Mitsuba's perspective_projection / orthographic_projection map camera
 * space to the film's fractions (sx, sy) in [0, 1]^2 (of the whole film; the
 * crop window only selects pixels, see transport/render.c):
 *     pinhole / thin lens:  sx = (1 - x / (z t)) / 2,  sy = (1 - a y / (z t)) / 2
 *     orthographic:         sx = (1 - x) / 2,          sy = (1 - a y) / 2
 * with t = tan(fov_x / 2) and a = width / height. A perspective camera's
 * principal point offset (ox, oy) shifts the film: the ray of film point
 * (sx, sy) is the one that projects to (sx + ox, sy + oy) (perspective.cpp
 * adds the offset to the position sample, sample_direction subtracts it). */
#include <math.h>

#include "camera.h"
#include "core/sampling.h"

/* The camera-space point on the z = 1 plane (pinhole, thin lens) or the
 * z = 0 plane (orthographic) that film position (fx, fy) looks through. */
static vec2 film_to_plane(const sensor *s, float fx, float fy)
{
    float aspect = (float)s->width / (float)s->height;
    float sx = fx / (float)s->width, sy = fy / (float)s->height;
    if (s->type == SENSOR_ORTHOGRAPHIC)
        return (vec2){1.f - 2.f * sx, (1.f - 2.f * sy) / aspect};
    sx += s->principal_x;
    sy += s->principal_y;
    return (vec2){s->tan_half_x * (1.f - 2.f * sx), s->tan_half_x * (1.f - 2.f * sy) / aspect};
}

static vec3 camera_to_world_vector(const sensor *s, vec3 l)
{
    return vadd(vadd(vscale(s->cam_x, l.x), vscale(s->cam_y, l.y)), vscale(s->cam_z, l.z));
}

/* A ray leaving camera-space point a (on the z = 0 plane) along the
 * camera-space direction l (z > 0), clipped to the planes z = near, far as
 * perspective.cpp and thinlens.cpp clip it (distances along the optical axis). */
static camera_ray lens_ray(const sensor *s, vec3 a, vec3 l)
{
    vec3 d = vnormalize(l);
    camera_ray r;
    r.o = vadd(s->cam_o, camera_to_world_vector(s, a));
    r.d = vnormalize(camera_to_world_vector(s, d));
    float inv_z = 1.f / d.z;
    r.tmin = s->near_clip * inv_z;
    r.tmax = s->far_clip * inv_z;
    return r;
}

camera_ray camera_generate_ray(const sensor *s, float film_x, float film_y)
{
    vec2 q = film_to_plane(s, film_x, film_y);
    if (s->type == SENSOR_ORTHOGRAPHIC) {
        /* orthographic.cpp: the ray starts on the near plane, runs along the
         * camera's z axis, and ends far - near later. */
        camera_ray r;
        r.o = mat4_point(&s->to_world, v3(q.x, q.y, s->near_clip));
        r.d = vnormalize(s->cam_z);
        r.tmin = 0.f;
        r.tmax = s->far_clip - s->near_clip;
        return r;
    }
    return lens_ray(s, v3s(0.f), v3(q.x, q.y, 1.f));
}

camera_ray camera_sample_ray(const sensor *s, float film_x, float film_y, rng *r)
{
    if (s->type != SENSOR_THINLENS)
        return camera_generate_ray(s, film_x, film_y);
    /* thinlens.cpp: a point a of the aperture disk (concentric mapping) and
     * the point the film position sees in focus, at depth focus_distance on
     * the chief ray; the ray joins the two. */
    vec2 u = {rng_next(r), rng_next(r)};
    vec2 disk = warp_disk_concentric(u);
    vec3 a = v3(s->aperture_radius * disk.x, s->aperture_radius * disk.y, 0.f);
    vec2 q = film_to_plane(s, film_x, film_y);
    vec3 focus = vscale(v3(q.x, q.y, 1.f), s->focus_distance);
    return lens_ray(s, a, vsub(focus, a));
}

vec3 camera_film_direction(const sensor *s, float film_x, float film_y, vec3 *d_dx, vec3 *d_dy)
{
    float aspect = (float)s->width / (float)s->height;
    float t = s->tan_half_x;
    *d_dx = vscale(s->cam_x, -2.f * t / (float)s->width);
    *d_dy = vscale(s->cam_y, -2.f * t / ((float)s->height * aspect));
    vec2 q = film_to_plane(s, film_x, film_y);
    return camera_to_world_vector(s, v3(q.x, q.y, 1.f));
}

void camera_local_to_film(const sensor *s, vec3 l, float *film_x, float *film_y)
{
    float aspect = (float)s->width / (float)s->height;
    float sx, sy;
    if (s->type == SENSOR_ORTHOGRAPHIC) {
        sx = 0.5f * (1.f - l.x);
        sy = 0.5f * (1.f - l.y * aspect);
    } else {
        sx = 0.5f * (1.f - l.x / l.z / s->tan_half_x) - s->principal_x;
        sy = 0.5f * (1.f - l.y / l.z * aspect / s->tan_half_x) - s->principal_y;
    }
    *film_x = sx * (float)s->width;
    *film_y = sy * (float)s->height;
}

int camera_project(const sensor *s, const mat4 *to_camera, vec3 p, float *film_x, float *film_y)
{
    vec3 local = mat4_point(to_camera, p);
    if (s->type == SENSOR_ORTHOGRAPHIC ? local.z < s->near_clip : local.z <= 0.f)
        return 0;
    camera_local_to_film(s, local, film_x, film_y);
    return 1;
}

static int is_prime(int x)
{
    for (int i = 2; i <= x / 2; i++)
        if (x % i == 0)
            return 0;
    return 1;
}

int sensor_sample_count(const sensor *s, int spp)
{
    int res = 1;
    switch (s->sampler) {
    case SAMPLER_INDEPENDENT:
        return spp;
    case SAMPLER_STRATIFIED: /* stratified.cpp: the next square */
        while (res * res < spp)
            res++;
        return res * res;
    case SAMPLER_MULTIJITTER: { /* multijitter.cpp: rows of floor(sqrt(spp)) (float sqrt, as Mitsuba) */
        int rows = (int)sqrtf((float)spp);
        if (rows < 1)
            rows = 1;
        return rows * ((spp + rows - 1) / rows);
    }
    case SAMPLER_ORTHOGONAL: /* orthogonal.cpp: the square of the next prime, from 2 on */
        res = 2;
        while (res * res < spp || !is_prime(res))
            res++;
        return res * res;
    case SAMPLER_LDSAMPLER: /* ldsampler.cpp: the square of the next power of two, from 2 on */
        res = 2;
        while (res * res < spp) {
            int p = 1;
            while (p < res + 1)
                p <<= 1;
            res = p;
        }
        return res * res;
    }
    return spp;
}

float filter_eval_1d(const sensor *s, float x)
{
    switch (s->filter) {
    case FILTER_BOX:
        /* x = pixel centre - position: a position in [i, i + 1) is pixel
         * i's, as film_filter_weights's window (-r, r] takes it (a point
         * exactly on a pixel boundary, such as an edge sample of the
         * boundary term, must weigh in somewhere) */
        return x > -0.5f && x <= 0.5f ? 1.f : 0.f;
    case FILTER_TENT:
        return maxf(0.f, 1.f - fabsf(x) / s->filter_radius);
    case FILTER_GAUSSIAN: {
        /* Mitsuba subtracts the value at the radius so the filter reaches 0 there. */
        float alpha = -1.f / (2.f * s->filter_stddev * s->filter_stddev);
        float bias = expf(alpha * s->filter_radius * s->filter_radius);
        return maxf(0.f, expf(alpha * x * x) - bias);
    }
    case FILTER_MITCHELL:
    case FILTER_CATMULLROM: {
        /* Mitchell and Netravali 1988, eq. 8: a cubic on [0, 1) and [1, 2) of
         * |x| (catmullrom is B = 0, C = 1/2); the radius is 2. */
        float B = s->filter_b, C = s->filter_c, a = fabsf(x), a2 = a * a, a3 = a2 * a;
        if (a < 1.f)
            return ((12.f - 9.f * B - 6.f * C) * a3 + (-18.f + 12.f * B + 6.f * C) * a2 + (6.f - 2.f * B)) / 6.f;
        if (a < 2.f)
            return ((-B - 6.f * C) * a3 + (6.f * B + 30.f * C) * a2 + (-12.f * B - 48.f * C) * a + (8.f * B + 24.f * C)) /
                   6.f;
        return 0.f;
    }
    case FILTER_LANCZOS: {
        /* sinc(x) sinc(x / lobes), sinc(y) = sin(pi y) / (pi y), zero beyond the lobes (the radius) */
        float a = fabsf(x);
        if (a < 0x1p-24f)
            return 1.f;
        if (a > s->filter_radius)
            return 0.f;
        float x1 = PI_F * a, x2 = x1 / s->filter_radius;
        return sinf(x1) * sinf(x2) / (x1 * x2);
    }
    }
    return 0.f;
}

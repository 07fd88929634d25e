/* The perspective sensor and reconstruction filters, with Mitsuba 3's
 * conventions: the camera looks down +z of its to_world frame, +x of that
 * frame points to the image's left, film position (0,0) is the top-left. */
#include <math.h>

#include "camera.h"

camera_ray camera_generate_ray(const sensor *s, float film_x, float film_y)
{
    /* Mitsuba's camera_to_sample map inverted: a film point (sx, sy) in
     * [0,1]^2 lies on the z = 1 plane at x = t (1 - 2 sx), y = t (1 - 2 sy) / aspect,
     * t = tan(fov_x / 2), aspect = width / height. */
    float aspect = (float)s->width / (float)s->height;
    float sx = film_x / (float)s->width - s->principal_x;
    float sy = film_y / (float)s->height - s->principal_y;
    vec3 local = v3(s->tan_half_x * (1.f - 2.f * sx), s->tan_half_x * (1.f - 2.f * sy) / aspect, 1.f);
    float inv_len = 1.f / vlen(local);
    camera_ray r;
    r.d = vnormalize(vadd(vadd(vscale(s->cam_x, local.x), vscale(s->cam_y, local.y)), s->cam_z));
    /* Near and far clip planes are distances along the optical axis: the
     * local direction's z is 1 * inv_len. */
    float inv_z = 1.f / inv_len;
    r.tmin = s->near_clip * inv_z;
    r.tmax = s->far_clip * inv_z;
    r.o = s->cam_o;
    return r;
}

int camera_project(const sensor *s, const mat4 *to_camera, vec3 p, float *film_x, float *film_y)
{
    vec3 local = mat4_point(to_camera, p);
    if (local.z <= 0.f)
        return 0;
    float aspect = (float)s->width / (float)s->height;
    float x = local.x / local.z, y = local.y / local.z;
    float sx = 0.5f * (1.f - x / s->tan_half_x) + s->principal_x;
    float sy = 0.5f * (1.f - y * aspect / s->tan_half_x) + s->principal_y;
    *film_x = sx * (float)s->width;
    *film_y = sy * (float)s->height;
    return 1;
}

float filter_eval_1d(const sensor *s, float x)
{
    switch (s->filter) {
    case FILTER_BOX:
        return x >= -0.5f && x < 0.5f ? 1.f : 0.f;
    case FILTER_TENT:
        return maxf(0.f, 1.f - fabsf(x) / s->filter_radius);
    case FILTER_GAUSSIAN: {
        /* Mitsuba subtracts the value at the radius so the filter reaches 0 there. */
        float alpha = -1.f / (2.f * s->filter_stddev * s->filter_stddev);
        float bias = expf(alpha * s->filter_radius * s->filter_radius);
        return maxf(0.f, expf(alpha * x * x) - bias);
    }
    }
    return 0.f;
}

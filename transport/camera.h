/* Camera rays from film positions, the inverse projection, and the sample
 * count each sampler plugin gives a sensor. */
#ifndef PBDR_TRANSPORT_CAMERA_H
#define PBDR_TRANSPORT_CAMERA_H

#include "core/rng.h"
#include "scene.h"

typedef struct camera_ray {
    vec3 o, d;
    float tmin, tmax; /* the near / far clip planes along this ray */
} camera_ray;

/* The primary ray through a film position in pixels ((0,0) = top-left corner
 * of the full film, (width, height) = bottom-right) that leaves the centre
 * of the sensor's aperture: every ray of a pinhole or orthographic camera,
 * the chief ray of a thin lens. */
camera_ray camera_generate_ray(const sensor *s, float film_x, float film_y);

/* The primary ray a camera sample takes: camera_generate_ray for sensors
 * without an aperture (drawing nothing from r), and for a thin lens a point
 * of its aperture from the next two numbers of r. Renderers use this one, so
 * that the path's numbers after the film position are the same for the
 * primal and the adjoint walk. */
camera_ray camera_sample_ray(const sensor *s, float film_x, float film_y, rng *r);

/* The unnormalised world direction of a pinhole camera's ray through a film
 * point, and its derivatives along film x and y (it is linear in the film
 * position). SENSOR_PERSPECTIVE only. */
vec3 camera_film_direction(const sensor *s, float film_x, float film_y, vec3 *d_dx, vec3 *d_dy);

/* Camera-space point (to_camera applied, z > 0) to film pixels: the
 * perspective projection, its principal point included (SENSOR_PERSPECTIVE
 * and SENSOR_THINLENS, whose lens centre images a point where it is in
 * focus), or the orthographic one. */
void camera_local_to_film(const sensor *s, vec3 local, float *film_x, float *film_y);

/* Projects a world point to a film position in pixels; returns 0 behind the
 * camera (before the near plane, for an orthographic one). to_camera is the
 * inverse of the sensor's to_world. */
int camera_project(const sensor *s, const mat4 *to_camera, vec3 p, float *film_x, float *film_y);

/* The samples per pixel a sensor's sampler takes when asked for spp, rounded
 * as Mitsuba's plugin rounds it (set_sample_count): stratified to the next
 * square, multijitter to floor(sqrt(spp)) * its cofactor rounded up,
 * orthogonal to the square of the next prime, ldsampler to the next square
 * of a power of two; independent keeps spp. */
int sensor_sample_count(const sensor *s, int spp);

#endif

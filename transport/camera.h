/* Camera rays from film positions, and the inverse projection. */
#ifndef PBDR_TRANSPORT_CAMERA_H
#define PBDR_TRANSPORT_CAMERA_H

#include "scene.h"

typedef struct camera_ray {
    vec3 o, d;
    float tmin, tmax; /* the near / far clip planes along this ray */
} camera_ray;

/* The primary ray through a film position in pixels ((0,0) = top-left corner
 * of the full film, (width, height) = bottom-right). */
camera_ray camera_generate_ray(const sensor *s, float film_x, float film_y);

/* Projects a world point to a film position in pixels; returns 0 behind the
 * camera. to_camera is the inverse of the sensor's to_world. */
int camera_project(const sensor *s, const mat4 *to_camera, vec3 p, float *film_x, float *film_y);

#endif

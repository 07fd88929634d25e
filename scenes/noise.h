/* Procedural noise for the scenes generated from code (gen-scenes, bench-volume). */
#ifndef PBDR_SCENES_NOISE_H
#define PBDR_SCENES_NOISE_H

/* Value noise in [0, 1]: smoothstep-interpolated hashed values on the integer lattice. */
double value_noise(double x, double y, double z);

#endif

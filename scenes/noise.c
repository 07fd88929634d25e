/* Procedural noise for the scenes made from code (scenes/, bench/). */
#include "noise.h"

#include <math.h>
#include <stdint.h>

/* Value noise on an integer lattice with smooth interpolation. */
static double lattice(int x, int y, int z)
{
    uint32_t h = (uint32_t)x * 374761393u + (uint32_t)y * 668265263u + (uint32_t)z * 2147483647u;
    h = (h ^ (h >> 13)) * 1274126177u;
    return (double)((h ^ (h >> 16)) & 0xffffff) / (double)0xffffff;
}

double value_noise(double x, double y, double z)
{
    int ix = (int)floor(x), iy = (int)floor(y), iz = (int)floor(z);
    double fx = x - ix, fy = y - iy, fz = z - iz;
    fx = fx * fx * (3 - 2 * fx), fy = fy * fy * (3 - 2 * fy), fz = fz * fz * (3 - 2 * fz);
    double v = 0;
    for (int c = 0; c < 8; c++) {
        double w = (c & 1 ? fx : 1 - fx) * (c & 2 ? fy : 1 - fy) * (c & 4 ? fz : 1 - fz);
        v += w * lattice(ix + (c & 1), iy + ((c >> 1) & 1), iz + ((c >> 2) & 1));
    }
    return v;
}

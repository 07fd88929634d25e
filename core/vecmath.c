#include "vecmath.h"

#include <math.h>

int mat4_inverse(const mat4 *a, mat4 *out)
{
    /* Gauss-Jordan elimination with partial pivoting. */
    double m[4][8];
    for (int i = 0; i < 4; i++)
        for (int j = 0; j < 4; j++) {
            m[i][j] = a->m[4 * i + j];
            m[i][j + 4] = i == j;
        }
    for (int c = 0; c < 4; c++) {
        int piv = c;
        for (int r = c + 1; r < 4; r++)
            if (fabs(m[r][c]) > fabs(m[piv][c]))
                piv = r;
        if (fabs(m[piv][c]) < 1e-300)
            return 0;
        if (piv != c)
            for (int j = 0; j < 8; j++) {
                double t = m[c][j];
                m[c][j] = m[piv][j];
                m[piv][j] = t;
            }
        double inv = 1.0 / m[c][c];
        for (int j = 0; j < 8; j++)
            m[c][j] *= inv;
        for (int r = 0; r < 4; r++)
            if (r != c) {
                double f = m[r][c];
                for (int j = 0; j < 8; j++)
                    m[r][j] -= f * m[c][j];
            }
    }
    for (int i = 0; i < 4; i++)
        for (int j = 0; j < 4; j++)
            out->m[4 * i + j] = m[i][j + 4];
    return 1;
}

int ray_box_range(vec3 o, vec3 d, vec3 lo, vec3 hi, float *t0, float *t1)
{
    float a = 0.f, b = INFINITY;
    for (int k = 0; k < 3; k++) {
        float ok = vcomp(o, k), dk = vcomp(d, k), l = vcomp(lo, k), h = vcomp(hi, k);
        if (dk == 0.f) {
            if (ok < l || ok > h)
                return 0;
            continue;
        }
        float u = (l - ok) / dk, w = (h - ok) / dk;
        a = maxf(a, minf(u, w));
        b = minf(b, maxf(u, w));
    }
    *t0 = a, *t1 = b;
    return a < b;
}

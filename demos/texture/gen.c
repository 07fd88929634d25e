/* Generates the texture demo's data:
 *   OUTDIR/truth.exr   the ground-truth albedo, RES x RES texels (default
 *                      1024), values in [0.05, 0.95]: a smooth colour field
 *                      under four quadrants of detail at several scales
 *                      (text, a zone plate, checkerboards, noise)
 *   OUTDIR/init.exr    the starting point: constant grey 0.5, same size
 *   OUTDIR/sheet.ply   the surface: a 2 x 2 sheet bent around the y axis
 *                      (a 60 degree arc of a cylinder, convex towards +z),
 *                      u along the arc (left to right), v down the sheet, so
 *                      a camera on +z sees the texture as the file shows it
 * Usage: demo-texture-gen OUTDIR [--res RES] [--init VALUE] */
#include <errno.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>

#include "core/image.h"
#include "core/mesh_io.h"
#include "scenes/noise.h"

#define TWO_PI 6.28318530717958647692

/* The letters P, B, D, R as 5 x 7 bitmaps, one row per byte (bit 4 = left). */
static const unsigned char glyphs[4][7] = {
    {0x1e, 0x11, 0x11, 0x1e, 0x10, 0x10, 0x10}, /* P */
    {0x1e, 0x11, 0x11, 0x1e, 0x11, 0x11, 0x1e}, /* B */
    {0x1e, 0x11, 0x11, 0x11, 0x11, 0x11, 0x1e}, /* D */
    {0x1e, 0x11, 0x11, 0x1e, 0x14, 0x12, 0x11}, /* R */
};

/* Whether the texel at (x, y) of a line of `letters` letters of "PBDRPBDR..."
 * starting at (0, 0), with cell x cell texels per glyph dot, is ink (glyphs 6
 * cells apart). */
static int text_ink(int x, int y, int cell, int letters)
{
    if (x < 0 || y < 0)
        return 0;
    int cx = x / cell, cy = y / cell;
    int letter = cx / 6, col = cx % 6;
    if (col == 5 || cy >= 7 || letter >= letters)
        return 0;
    return (glyphs[letter % 4][cy] >> (4 - col)) & 1;
}

/* fBm of value noise over octaves from `lo` to `hi` cycles per texel. */
static double noise2d(double x, double y, double lo, double hi)
{
    double sum = 0, norm = 0, amp = 1;
    for (double f = lo; f <= hi; f *= 2, amp *= 0.7) {
        sum += amp * value_noise(x * f, y * f, 7.1 * f);
        norm += amp;
    }
    return sum / norm;
}

/* The albedo of texel (x, y) (row y from the top) of a res x res texture:
 * the smooth colour base times a pattern in [0.1, 1] that depends on the
 * quadrant, each with detail from tens of texels down to one. */
static void truth_texel(int x, int y, int res, float rgb[3])
{
    double s = (x + 0.5) / res, t = (y + 0.5) / res;
    double base[3] = {0.62 + 0.28 * sin(TWO_PI * (0.7 * s + 0.2 * t) + 0.3),
                      0.62 + 0.28 * sin(TWO_PI * (0.3 * s - 0.8 * t) + 1.7),
                      0.62 + 0.28 * cos(TWO_PI * (0.5 * s + 0.5 * t))};
    int q = res / 2, qx = x % q, qy = y % q;
    double m[3] = {1, 1, 1};
    if (x < q && y < q) {
        /* Text: one line of large letters, then lines with dots of 8, 4, 2
         * and 1 texels (at 1024^2; sizes scale with res). */
        int big = q / 26 > 1 ? q / 26 : 1, y0 = q / 16;
        int ink = text_ink(qx - q / 20, qy - y0, big, 4);
        y0 += 9 * big;
        for (int k = 0; k < 4; k++) {
            int cell = (q / 64) >> k;
            if (cell < 1)
                break;
            for (int line = 0; line < 2; line++) {
                ink |= text_ink(qx - q / 20 - 3 * line * cell, qy - y0, cell, 1 << 20);
                y0 += 9 * cell;
            }
            y0 += 4 * cell;
        }
        m[0] = m[1] = m[2] = ink ? 0.12 : 1.0;
    } else if (x >= q && y < q) {
        /* A zone plate: rings whose frequency grows with the radius, 1/4
         * cycle per texel at the quadrant's edge midpoints. */
        double dx = qx + 0.5 - 0.5 * q, dy = qy + 0.5 - 0.5 * q, r0 = 0.5 * q;
        double z = 0.5 + 0.5 * cos(M_PI * 0.25 * (dx * dx + dy * dy) / r0);
        m[0] = m[1] = m[2] = 0.15 + 0.85 * z;
    } else if (x < q) {
        /* Checkerboards in four bands: squares of q/8, q/32, q/128 and 1 texel. */
        int band = qy * 4 / q, side = band == 3 ? 1 : q / (8 << (2 * band));
        side = side < 1 ? 1 : side;
        int dark = ((qx / side) + (qy / side)) & 1;
        m[0] = m[1] = m[2] = dark ? 0.2 : 1.0;
    } else {
        /* Coloured noise from 1/64 to 1/2 cycles per texel (at 1024^2). */
        double f = 1024.0 / res;
        for (int c = 0; c < 3; c++)
            m[c] = 0.15 + 0.85 * noise2d(x * f + 31.7 * c, y * f - 11.3 * c, 1.0 / 64, 0.5);
    }
    for (int c = 0; c < 3; c++) {
        double v = base[c] * m[c];
        rgb[c] = (float)(v < 0.05 ? 0.05 : (v > 0.95 ? 0.95 : v));
    }
}

static pbdr_status write_truth(pbdr_context *ctx, const char *path, int res)
{
    image img;
    pbdr_status st = image_alloc(ctx, &img, res, res, 3);
    if (st != PBDR_OK)
        return st;
    for (int y = 0; y < res; y++)
        for (int x = 0; x < res; x++)
            truth_texel(x, y, res, img.data + 3 * ((size_t)y * res + x));
    st = image_write(ctx, path, &img);
    image_free(&img);
    return st;
}

static pbdr_status write_constant(pbdr_context *ctx, const char *path, int res, float value)
{
    image img;
    pbdr_status st = image_alloc(ctx, &img, res, res, 3);
    if (st != PBDR_OK)
        return st;
    for (size_t i = 0; i < 3 * (size_t)res * res; i++)
        img.data[i] = value;
    st = image_write(ctx, path, &img);
    image_free(&img);
    return st;
}

/* The bent sheet: (n + 1)^2 vertices on the cylinder x = R sin(phi),
 * z = R (cos(phi) - 1), y in [-1, 1], with the arc 2 long (phi over 60
 * degrees), smooth normals; counter-clockwise seen from +z. */
static pbdr_status write_sheet(pbdr_context *ctx, const char *path, int n)
{
    const double span = M_PI / 3, radius = 2.0 / span;
    size_t nv = (size_t)(n + 1) * (n + 1), nf = 2 * (size_t)n * n;
    mesh_data m = {.vertex_count = nv, .face_count = nf};
    m.positions = malloc(3 * nv * sizeof(float));
    m.normals = malloc(3 * nv * sizeof(float));
    m.uvs = malloc(2 * nv * sizeof(float));
    m.indices = malloc(3 * nf * sizeof(uint32_t));
    if (!m.positions || !m.normals || !m.uvs || !m.indices) {
        mesh_data_free(&m);
        return pbdr_fail(ctx, PBDR_ERROR_OUT_OF_MEMORY, "%s: out of memory", path);
    }
    for (int j = 0; j <= n; j++)
        for (int i = 0; i <= n; i++) {
            size_t k = (size_t)j * (n + 1) + i;
            double u = (double)i / n, v = (double)j / n, phi = (u - 0.5) * span;
            m.positions[3 * k] = (float)(radius * sin(phi));
            m.positions[3 * k + 1] = (float)(1.0 - 2.0 * v);
            m.positions[3 * k + 2] = (float)(radius * (cos(phi) - 1.0));
            m.normals[3 * k] = (float)sin(phi);
            m.normals[3 * k + 1] = 0.f;
            m.normals[3 * k + 2] = (float)cos(phi);
            m.uvs[2 * k] = (float)u;
            m.uvs[2 * k + 1] = (float)v;
        }
    uint32_t *f = m.indices;
    for (int j = 0; j < n; j++)
        for (int i = 0; i < n; i++) {
            uint32_t a = (uint32_t)(j * (n + 1) + i), b = a + 1, c = a + (uint32_t)(n + 1), d = c + 1;
            /* v grows downwards (y falls), so (a, c, b) winds counter-clockwise from +z. */
            *f++ = a, *f++ = c, *f++ = b;
            *f++ = b, *f++ = c, *f++ = d;
        }
    pbdr_status st = mesh_write_ply(ctx, path, &m);
    mesh_data_free(&m);
    return st;
}

int main(int argc, char **argv)
{
    int res = 1024;
    float init = 0.5f;
    const char *outdir = NULL;
    for (int i = 1; i < argc; i++) {
        if (strcmp(argv[i], "--res") == 0 && i + 1 < argc)
            res = atoi(argv[++i]);
        else if (strcmp(argv[i], "--init") == 0 && i + 1 < argc)
            init = (float)atof(argv[++i]);
        else if (!outdir && argv[i][0] != '-')
            outdir = argv[i];
        else
            outdir = NULL, argc = 0;
    }
    if (!outdir || res < 16 || res > 8192 || !(init >= 0.f && init <= 1.f)) {
        fprintf(stderr, "usage: demo-texture-gen OUTDIR [--res RES (16..8192)] [--init VALUE (0..1)]\n");
        return 2;
    }
    if (mkdir(outdir, 0755) != 0 && errno != EEXIST) {
        fprintf(stderr, "demo-texture-gen: cannot create %s: %s\n", outdir, strerror(errno));
        return 1;
    }
    pbdr_context *ctx;
    if (pbdr_context_create(NULL, &ctx) != PBDR_OK)
        return 1;
    char path[4096];
    snprintf(path, sizeof path, "%s/truth.exr", outdir);
    pbdr_status st = write_truth(ctx, path, res);
    if (st == PBDR_OK) {
        snprintf(path, sizeof path, "%s/init.exr", outdir);
        st = write_constant(ctx, path, res, init);
    }
    if (st == PBDR_OK) {
        snprintf(path, sizeof path, "%s/sheet.ply", outdir);
        st = write_sheet(ctx, path, 64);
    }
    if (st != PBDR_OK)
        fprintf(stderr, "demo-texture-gen: %s\n", pbdr_last_error(ctx));
    pbdr_context_release(ctx);
    return st == PBDR_OK ? 0 : 1;
}

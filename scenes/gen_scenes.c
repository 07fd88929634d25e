/* Generates the scene assets that are made from code instead of committed:
 *   OUTDIR/blob.ply        a 200k-triangle sphere with a smooth radial displacement
 *   OUTDIR/cloud64.vol     a 64^3 fBm-modulated cloud, densities up to 23
 *   OUTDIR/cloud128.vol    the same cloud at 128^3
 *   OUTDIR/cloud32.vol     the same cloud at 32^3 (bench-accuracy's stability sweeps)
 *   OUTDIR/texture1k.exr   a 1024x1024 RGB albedo texture (1M texels, bench-accuracy)
 * Usage: gen-scenes OUTDIR */
#include <errno.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>

#include "core/image.h"
#include "core/mesh_io.h"
#include "media/grid_io.h"
#include "noise.h"

/* A UV sphere of rings x segments quads, displaced along the normal by a sum
 * of a few spherical waves; vertex normals from the analytic gradient are not
 * needed: pbdr recomputes smooth normals when a PLY has none. */
static int write_blob(pbdr_context *ctx, const char *path)
{
    const int rings = 250, segments = 400;
    mesh_data m;
    memset(&m, 0, sizeof m);
    m.vertex_count = (size_t)(rings + 1) * (segments + 1);
    m.face_count = (size_t)rings * segments * 2;
    m.positions = malloc(3 * m.vertex_count * sizeof(float));
    m.uvs = malloc(2 * m.vertex_count * sizeof(float));
    m.indices = malloc(3 * m.face_count * sizeof(uint32_t));
    if (!m.positions || !m.uvs || !m.indices) {
        mesh_data_free(&m);
        return 1;
    }
    size_t v = 0;
    for (int i = 0; i <= rings; i++) {
        double theta = M_PI * i / rings;
        for (int j = 0; j <= segments; j++, v++) {
            double phi = 2.0 * M_PI * j / segments;
            double x = sin(theta) * cos(phi), y = cos(theta), z = sin(theta) * sin(phi);
            double r = 0.9 + 0.08 * sin(5.0 * x + 1.0) * sin(4.0 * y + 0.5) * sin(6.0 * z)
                       + 0.04 * sin(17.0 * x * y + 3.0 * z);
            m.positions[3 * v] = (float)(r * x);
            m.positions[3 * v + 1] = (float)(r * y);
            m.positions[3 * v + 2] = (float)(r * z);
            m.uvs[2 * v] = (float)j / segments;
            m.uvs[2 * v + 1] = (float)i / rings;
        }
    }
    size_t f = 0;
    for (int i = 0; i < rings; i++)
        for (int j = 0; j < segments; j++) {
            uint32_t a = (uint32_t)(i * (segments + 1) + j), b = a + 1;
            uint32_t c = a + (uint32_t)(segments + 1), d = c + 1;
            uint32_t *t = m.indices + 6 * f++;
            t[0] = a, t[1] = c, t[2] = b;
            t[3] = b, t[4] = c, t[5] = d;
        }
    pbdr_status st = mesh_write_ply(ctx, path, &m);
    mesh_data_free(&m);
    if (st != PBDR_OK) {
        fprintf(stderr, "gen-scenes: %s\n", pbdr_last_error(ctx));
        return 1;
    }
    return 0;
}

/* A cloud: a sphere of radius 0.4 in the unit cube whose edge is eroded by
 * five octaves of fBm, scaled so the densest voxel is 23. */
double cloud_density(double x, double y, double z)
{
    double fbm = 0, amp = 0.5, freq = 4;
    for (int o = 0; o < 5; o++, amp *= 0.5, freq *= 2)
        fbm += amp * value_noise(x * freq, y * freq, z * freq);
    double r = sqrt((x - 0.5) * (x - 0.5) + (y - 0.5) * (y - 0.5) * 1.6 + (z - 0.5) * (z - 0.5));
    double d = (0.4 - r) * 6 + (fbm - 0.5) * 2.2;
    return d > 0 ? (d < 1 ? d : 1) : 0;
}

static int write_cloud(pbdr_context *ctx, const char *path, int res)
{
    float *data = malloc(sizeof(float) * (size_t)res * res * res);
    if (!data)
        return 1;
    for (int z = 0; z < res; z++)
        for (int y = 0; y < res; y++)
            for (int x = 0; x < res; x++)
                data[((size_t)z * res + y) * res + x] =
                    (float)(23.0 * cloud_density((x + 0.5) / res, (y + 0.5) / res, (z + 0.5) / res));
    grid g;
    int r3[3] = {res, res, res};
    float bg[3] = {0, 0, 0};
    pbdr_status st = grid_create_dense(ctx, &g, r3, 1, data, bg, GRID_OUTSIDE_CLAMP);
    free(data);
    if (st == PBDR_OK) {
        st = grid_save_vol(ctx, path, &g, v3(0, 0, 0), v3(1, 1, 1));
        grid_free(&g);
    }
    if (st != PBDR_OK) {
        fprintf(stderr, "gen-scenes: %s\n", pbdr_last_error(ctx));
        return 1;
    }
    return 0;
}

/* A 1024^2 albedo texture: tiles of two fBm colours whose contrast varies
 * over the texture, every texel in [0.05, 0.9] so that a +-1 % perturbation
 * (bench-accuracy's finite differences) stays a valid albedo. */
static int write_texture(pbdr_context *ctx, const char *path)
{
    const int side = 1024;
    image img;
    if (image_alloc(ctx, &img, side, side, 3) != PBDR_OK)
        return 1;
    for (int y = 0; y < side; y++)
        for (int x = 0; x < side; x++) {
            double u = (x + 0.5) / side, v = (y + 0.5) / side, n = 0, amp = 0.5;
            for (int o = 0, f = 8; o < 4; o++, amp *= 0.5, f *= 2)
                n += amp * value_noise(u * f, v * f, 0.5 + o);
            int tile = ((x >> 6) + (y >> 6)) & 1;
            double c = 0.25 + 0.45 * u * v;
            float *t = img.data + 3 * ((size_t)y * side + x);
            t[0] = (float)(0.05 + 0.85 * (tile ? n : c * n));
            t[1] = (float)(0.05 + 0.85 * (tile ? c * n : n * n));
            t[2] = (float)(0.05 + 0.85 * (tile ? n * n : c));
        }
    pbdr_status st = image_write(ctx, path, &img);
    image_free(&img);
    if (st != PBDR_OK) {
        fprintf(stderr, "gen-scenes: %s\n", pbdr_last_error(ctx));
        return 1;
    }
    return 0;
}

int main(int argc, char **argv)
{
    if (argc != 2) {
        fprintf(stderr, "usage: gen-scenes OUTDIR\n");
        return 2;
    }
    if (mkdir(argv[1], 0755) != 0 && errno != EEXIST) {
        fprintf(stderr, "gen-scenes: cannot create %s: %s\n", argv[1], strerror(errno));
        return 1;
    }
    pbdr_context *ctx;
    if (pbdr_context_create(NULL, &ctx) != PBDR_OK)
        return 1;
    char path[4096];
    snprintf(path, sizeof path, "%s/blob.ply", argv[1]);
    int rc = 0;
    struct stat st;
    if (stat(path, &st) != 0)
        rc = write_blob(ctx, path);
    for (int res = 32; res <= 128 && rc == 0; res *= 2) {
        snprintf(path, sizeof path, "%s/cloud%d.vol", argv[1], res);
        if (stat(path, &st) != 0)
            rc = write_cloud(ctx, path, res);
    }
    snprintf(path, sizeof path, "%s/texture1k.exr", argv[1]);
    if (rc == 0 && stat(path, &st) != 0)
        rc = write_texture(ctx, path);
    pbdr_context_release(ctx);
    return rc;
}

/* Generates the cloud demo's grids:
 *   OUTDIR/truth.vdb   the ground truth: an fBm-eroded cloud in the unit cube
 *                      (RES^3 voxels, default 128; densities up to 10)
 *   OUTDIR/init.vol    the starting point: a constant density over the unit
 *                      cube (INIT^3 voxels, default 16, density 2)
 * Usage: demo-cloud-gen OUTDIR [--res RES] [--init-res INIT] [--init-density D] */
#include <errno.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>

#include "media/grid_io.h"

/* Hash of a lattice point to [0, 1] (a 32-bit integer mix). */
static double lattice_value(int x, int y, int z)
{
    uint32_t h = (uint32_t)x * 0x8da6b343u ^ (uint32_t)y * 0xd8163841u ^ (uint32_t)z * 0xcb1ab31fu;
    h ^= h >> 16;
    h *= 0x7feb352du;
    h ^= h >> 15;
    h *= 0x846ca68bu;
    h ^= h >> 16;
    return (double)(h & 0xffffffu) / (double)0xffffffu;
}

/* Value noise: quintic-smoothed trilinear interpolation of lattice values. */
static double value_noise(double x, double y, double z)
{
    double fx = floor(x), fy = floor(y), fz = floor(z);
    int ix = (int)fx, iy = (int)fy, iz = (int)fz;
    double u[3] = {x - fx, y - fy, z - fz};
    for (int a = 0; a < 3; a++)
        u[a] = u[a] * u[a] * u[a] * (u[a] * (u[a] * 6 - 15) + 10);
    double v = 0;
    for (int c = 0; c < 8; c++) {
        double w = (c & 1 ? u[0] : 1 - u[0]) * (c & 2 ? u[1] : 1 - u[1]) * (c & 4 ? u[2] : 1 - u[2]);
        v += w * lattice_value(ix + (c & 1), iy + ((c >> 1) & 1), iz + ((c >> 2) & 1));
    }
    return v;
}

/* Fractional Brownian motion: four octaves, lacunarity 2, gain 1/2, in [0, 1). */
static double fbm(double x, double y, double z)
{
    double sum = 0, amp = 0.5, freq = 3.0, norm = 0;
    for (int o = 0; o < 4; o++, amp *= 0.5, freq *= 2.0) {
        sum += amp * value_noise(x * freq + 17.3 * o, y * freq, z * freq);
        norm += amp;
    }
    return sum / norm;
}

/* A flattened ellipsoid (radii 0.38, 0.26, 0.34 around the cube's centre)
 * whose edge the fBm erodes; the density ramps up over ~0.15 inside it. */
static double cloud(double x, double y, double z)
{
    double dx = (x - 0.5) / 0.38, dy = (y - 0.47) / 0.26, dz = (z - 0.5) / 0.34;
    double r = sqrt(dx * dx + dy * dy + dz * dz);
    double d = (1.0 - r) * 2.5 + (fbm(x, y, z) - 0.5) * 2.4;
    return d <= 0 ? 0 : (d >= 1 ? 1 : d * d * (3 - 2 * d));
}

static int write_truth(pbdr_context *ctx, const char *path, int res)
{
    float *data = malloc(sizeof(float) * (size_t)res * res * res);
    if (!data)
        return 1;
    for (int z = 0; z < res; z++)
        for (int y = 0; y < res; y++)
            for (int x = 0; x < res; x++)
                data[((size_t)z * res + y) * res + x] =
                    (float)(10.0 * cloud((x + 0.5) / res, (y + 0.5) / res, (z + 0.5) / res));
    grid g;
    int r3[3] = {res, res, res};
    float bg[3] = {0, 0, 0};
    pbdr_status st = grid_create_dense(ctx, &g, r3, 1, data, bg, GRID_OUTSIDE_BACKGROUND);
    free(data);
    /* Voxel centres at (i + 1/2) / res: the unit cube, as a .vol gridvolume. */
    mat4 itw = mat4_identity();
    for (int a = 0; a < 3; a++) {
        itw.m[5 * a] = 1.0f / (float)res;
        itw.m[4 * a + 3] = 0.5f / (float)res;
    }
    if (st == PBDR_OK && (st = grid_set_transform(ctx, &g, &itw)) == PBDR_OK)
        st = grid_save_vdb(ctx, path, "density", &g);
    if (st == PBDR_OK)
        grid_free(&g);
    return st == PBDR_OK ? 0 : 1;
}

static int write_init(pbdr_context *ctx, const char *path, int res, float density)
{
    size_t n = (size_t)res * res * res;
    float *data = malloc(sizeof(float) * n);
    if (!data)
        return 1;
    for (size_t i = 0; i < n; i++)
        data[i] = density;
    grid g;
    int r3[3] = {res, res, res};
    float bg[3] = {0, 0, 0};
    pbdr_status st = grid_create_dense(ctx, &g, r3, 1, data, bg, GRID_OUTSIDE_CLAMP);
    free(data);
    if (st == PBDR_OK) {
        st = grid_save_vol(ctx, path, &g, v3(0, 0, 0), v3(1, 1, 1));
        grid_free(&g);
    }
    return st == PBDR_OK ? 0 : 1;
}

int main(int argc, char **argv)
{
    int res = 128, init_res = 16;
    float init_density = 2.0f;
    const char *outdir = NULL;
    for (int i = 1; i < argc; i++) {
        if (strcmp(argv[i], "--res") == 0 && i + 1 < argc)
            res = atoi(argv[++i]);
        else if (strcmp(argv[i], "--init-res") == 0 && i + 1 < argc)
            init_res = atoi(argv[++i]);
        else if (strcmp(argv[i], "--init-density") == 0 && i + 1 < argc)
            init_density = (float)atof(argv[++i]);
        else if (!outdir && argv[i][0] != '-')
            outdir = argv[i];
        else
            outdir = NULL, argc = 0;
    }
    if (!outdir || res < 8 || res > 1024 || init_res < 1 || init_res > 1024 || !(init_density >= 0)) {
        fprintf(stderr, "usage: demo-cloud-gen OUTDIR [--res RES] [--init-res INIT] [--init-density D]\n");
        return 2;
    }
    if (mkdir(outdir, 0755) != 0 && errno != EEXIST) {
        fprintf(stderr, "demo-cloud-gen: cannot create %s: %s\n", outdir, strerror(errno));
        return 1;
    }
    pbdr_context *ctx;
    if (pbdr_context_create(NULL, &ctx) != PBDR_OK)
        return 1;
    char path[4096];
    snprintf(path, sizeof path, "%s/truth.vdb", outdir);
    int rc = write_truth(ctx, path, res);
    if (rc == 0) {
        snprintf(path, sizeof path, "%s/init.vol", outdir);
        rc = write_init(ctx, path, init_res, init_density);
    }
    if (rc)
        fprintf(stderr, "demo-cloud-gen: %s\n", pbdr_last_error(ctx));
    pbdr_context_release(ctx);
    return rc;
}

/* Generates the scene assets that are made from code instead of committed:
 *   OUTDIR/blob.ply  a 200k-triangle sphere with a smooth radial displacement.
 * Usage: gen-scenes OUTDIR */
#include <errno.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>

#include "core/mesh_io.h"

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
    pbdr_context_release(ctx);
    return rc;
}

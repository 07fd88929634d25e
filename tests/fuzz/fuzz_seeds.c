/* Writes small valid files of every format the harnesses read into a folder,
 * through the library's own writers, as seeds for the fuzz corpora
 * (scripts/fuzz). Usage: fuzz-seeds DIR */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <zlib.h>

#include "core/image.h"
#include "core/mesh_io.h"
#include "media/grid_io.h"
#include "pbdr.h"

/* Test support in media/vdb_io.cpp: .vdb files of every OpenVDB writer setting. */
int grid_vdb_variant_count(void);
pbdr_status grid_vdb_write_variant(pbdr_context *ctx, const char *path, int variant);

static pbdr_context *ctx;
static const char *dir;

static const char *out(const char *name)
{
    static char path[4096];
    snprintf(path, sizeof path, "%s/%s", dir, name);
    return path;
}

static void check(pbdr_status st)
{
    if (st != PBDR_OK) {
        fprintf(stderr, "fuzz-seeds: %s\n", pbdr_last_error(ctx));
        exit(1);
    }
}

static void write_text(const char *name, const char *text)
{
    FILE *f = fopen(out(name), "wb");
    if (!f || fputs(text, f) < 0 || fclose(f) != 0) {
        fprintf(stderr, "fuzz-seeds: cannot write %s\n", out(name));
        exit(1);
    }
}

/* Mitsuba's .serialized layout (core/mesh_serialized.c): the quad twice, as
 * a version 4 file with normals and uvs (single precision) and its
 * end-of-file dictionary, so that the corpus reaches shape_index 1. */
static void write_serialized_quads(const char *path, const float *pos, const float *nrm, const float *uv,
                                   const uint32_t *idx)
{
    unsigned char raw[512], file[1024];
    size_t n = 0, len = 0;
    uint32_t flags = 0x1003;
    uint64_t counts[2] = {4, 2}, offsets[2];
    memcpy(raw + n, &flags, 4), n += 4;
    memcpy(raw + n, "quad", 5), n += 5;
    memcpy(raw + n, counts, 16), n += 16;
    memcpy(raw + n, pos, 48), n += 48;
    memcpy(raw + n, nrm, 48), n += 48;
    memcpy(raw + n, uv, 32), n += 32;
    memcpy(raw + n, idx, 24), n += 24;
    for (int k = 0; k < 2; k++) {
        static const uint16_t header[2] = {0x041C, 4};
        offsets[k] = len;
        memcpy(file + len, header, 4), len += 4;
        uLongf z = sizeof file - len - 32;
        if (compress2(file + len, &z, raw, n, 9) != Z_OK) {
            fprintf(stderr, "fuzz-seeds: zlib failed\n");
            exit(1);
        }
        len += z;
    }
    uint32_t count = 2;
    memcpy(file + len, offsets, 16), len += 16;
    memcpy(file + len, &count, 4), len += 4;
    FILE *f = fopen(path, "wb");
    if (!f || fwrite(file, 1, len, f) != len || fclose(f) != 0) {
        fprintf(stderr, "fuzz-seeds: cannot write %s\n", path);
        exit(1);
    }
}

int main(int argc, char **argv)
{
    if (argc != 2) {
        fprintf(stderr, "usage: fuzz-seeds DIR\n");
        return 2;
    }
    dir = argv[1];
    check(pbdr_context_create(NULL, &ctx));

    /* grids: a dense 4^3 ramp and a sparse 3-channel grid */
    float dense[64];
    for (int i = 0; i < 64; i++)
        dense[i] = (float)(i % 7) * 0.25f;
    grid g;
    const float bg[3] = {0, 0, 0};
    check(grid_create_dense(ctx, &g, (const int[3]){4, 4, 4}, 1, dense, bg, GRID_OUTSIDE_CLAMP));
    check(grid_save_vol(ctx, out("ramp.vol"), &g, v3(0, 0, 0), v3(1, 1, 1)));
    check(grid_save_vdb(ctx, out("ramp.vdb"), "density", &g));
    grid_free(&g);
    check(grid_create_empty(ctx, &g, (const int[3]){-3, 0, 5}, (const int[3]){12, 3, 9}, 3, bg,
                            GRID_OUTSIDE_BACKGROUND));
    check(grid_set_voxel(ctx, &g, 0, 1, 6, (const float[3]){1, 2, 3}));
    check(grid_set_voxel(ctx, &g, 8, 2, 12, (const float[3]){0.5f, 0, 4}));
    check(grid_save_vol(ctx, out("sparse3.vol"), &g, v3(-1, -1, -1), v3(1, 2, 3)));
    check(grid_save_vdb(ctx, out("sparse3.vdb"), "albedo", &g));
    grid_free(&g);

    /* .vdb files of each compression, half floats, vec3, every linear map, an
     * instance and a stream file (the small-tree variants, 24 and up) */
    for (int v = 24; v < grid_vdb_variant_count(); v++) {
        char name[32];
        snprintf(name, sizeof name, "variant%02d.vdb", v);
        check(grid_vdb_write_variant(ctx, out(name), v));
    }

    /* images: EXR with 1, 3 and 4 channels, PNG gray and RGBA */
    static const int channels[] = {1, 3, 4};
    for (int k = 0; k < 3; k++) {
        image img;
        check(image_alloc(ctx, &img, 5, 3, channels[k]));
        for (int i = 0; i < 15 * channels[k]; i++)
            img.data[i] = (float)i / 10.f;
        char name[32];
        snprintf(name, sizeof name, "img%d.exr", channels[k]);
        check(image_write(ctx, out(name), &img));
        snprintf(name, sizeof name, "img%d.png", channels[k]);
        check(image_write(ctx, out(name), &img));
        image_free(&img);
    }

    /* meshes: binary PLY through the writer, ASCII PLY, OBJ and serialized by hand */
    float pos[] = {0, 0, 0, 1, 0, 0, 1, 1, 0, 0, 1, 0};
    float nrm[] = {0, 0, 1, 0, 0, 1, 0, 0, 1, 0, 0, 1};
    float uv[] = {0, 0, 1, 0, 1, 1, 0, 1};
    uint32_t idx[] = {0, 1, 2, 0, 2, 3};
    mesh_data m = {.vertex_count = 4, .face_count = 2, .positions = pos, .normals = nrm, .uvs = uv,
                   .indices = idx};
    check(mesh_write_ply(ctx, out("quad.ply"), &m));
    write_text("quad_ascii.ply", "ply\nformat ascii 1.0\nelement vertex 4\nproperty float x\nproperty float y\n"
                                 "property float z\nproperty uchar red\nproperty uchar green\nproperty uchar blue\n"
                                 "element face 1\nproperty list uchar int vertex_indices\nend_header\n"
                                 "0 0 0 255 0 0\n1 0 0 0 255 0\n1 1 0 0 0 255\n0 1 0 9 9 9\n4 0 1 2 3\n");
    write_text("quad.obj", "# quad\nv 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nvt 0 0\nvt 1 0\nvt 1 1\nvt 0 1\n"
                           "vn 0 0 1\ng quad\nf 1/1/1 2/2/1 3/3/1 4/4/1\nf -4//1 -2//1 -1//1\n");
    write_serialized_quads(out("quads.serialized"), pos, nrm, uv, idx);
    pbdr_context_release(ctx);
    return 0;
}

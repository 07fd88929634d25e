/* Writes small valid files of every format the harnesses read into a folder,
 * through the library's own writers (or by hand, or libjpeg, for formats
 * pbdr only reads), plus the EXR chunk corruptions of tests/exr_craft.h, as
 * seeds for the fuzz corpora (scripts/fuzz). Usage: fuzz-seeds DIR */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <zlib.h>

#include <jpeglib.h>

#include "core/image.h"
#include "core/mesh_io.h"
#include "media/grid_io.h"
#include "media/vdb_module.h" /* test support: .vdb files of every OpenVDB writer setting */
#include "exr_craft.h"
#include "pbdr.h"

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

static void write_bytes(const char *name, const void *data, size_t size)
{
    FILE *f = fopen(out(name), "wb");
    if (!f || fwrite(data, 1, size, f) != size || fclose(f) != 0) {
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

static void write_text(const char *name, const char *text)
{
    write_bytes(name, text, strlen(text));
}

/* A small RGB JPEG (libjpeg), for the formats image_read hands to OpenImageIO. */
static void write_jpeg(const char *name)
{
    struct jpeg_compress_struct c;
    struct jpeg_error_mgr err;
    c.err = jpeg_std_error(&err);
    jpeg_create_compress(&c);
    FILE *fp = fopen(out(name), "wb");
    if (!fp)
        exit(1);
    jpeg_stdio_dest(&c, fp);
    c.image_width = 16;
    c.image_height = 8;
    c.input_components = 3;
    c.in_color_space = JCS_RGB;
    jpeg_set_defaults(&c);
    jpeg_start_compress(&c, TRUE);
    unsigned char row[16 * 3];
    for (int y = 0; y < 8; y++) {
        for (int i = 0; i < 16 * 3; i++)
            row[i] = (unsigned char)(i * 5 + y * 30);
        JSAMPROW r = row;
        jpeg_write_scanlines(&c, &r, 1);
    }
    jpeg_finish_compress(&c);
    jpeg_destroy_compress(&c);
    fclose(fp);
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

    /* EXR files with hand-made chunks: well-formed ZIP and PXR24 ones, and
     * the short chunks OpenEXR fixed after 3.1.5 (tests/exr_craft.h) */
    for (int c = 0; c < EXR_CRAFT_COUNT; c++)
        if (exr_craft_write(out(exr_craft_name((exr_craft_case)c)), (exr_craft_case)c) != 0)
            return 1;

    /* the formats read through OpenImageIO: JPEG, and BMP, TGA (2.0, run
     * length), Radiance HDR (run length) and PFM by hand */
    write_jpeg("img3.jpg");
    static const unsigned char bmp[54 + 16] = {
        'B', 'M', 70, 0, 0, 0, 0, 0, 0, 0, 54, 0, 0, 0, 40, 0, 0, 0, 2, 0, 0, 0, 2, 0, 0, 0, 1, 0, 24, 0,
        0, 0, 0, 0, 16, 0, 0, 0, 0x13, 0x0b, 0, 0, 0x13, 0x0b, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0,
        10, 20, 30, 40, 50, 60, 0, 0, 70, 80, 90, 100, 110, 120, 0, 0};
    write_bytes("img3.bmp", bmp, sizeof bmp);
    static const unsigned char tga[18 + 2 * 4 + 26] = {
        0, 0, 10, 0, 0, 0, 0, 0, 0, 0, 0, 0, 2, 0, 2, 0, 24, 0x20, 0x81, 200, 100, 50, 0x81, 10, 20, 30, 0, 0, 0,
        0, 0, 0, 0, 0, 'T', 'R', 'U', 'E', 'V', 'I', 'S', 'I', 'O', 'N', '-', 'X', 'F', 'I', 'L', 'E', '.', 0};
    write_bytes("img3.tga", tga, sizeof tga);
    static const char hdr_head[] = "#?RADIANCE\nFORMAT=32-bit_rle_rgbe\n\n-Y 1 +X 8\n";
    unsigned char hdr[sizeof hdr_head - 1 + 4 + 4 * 2];
    memcpy(hdr, hdr_head, sizeof hdr_head - 1);
    unsigned char *p = hdr + sizeof hdr_head - 1;
    const unsigned char line[12] = {2, 2, 0, 8, 136, 200, 136, 100, 136, 50, 136, 129};
    memcpy(p, line, sizeof line);
    write_bytes("img3.hdr", hdr, sizeof hdr);
    static const char pfm_head[] = "PF\n2 1\n-1.0\n";
    unsigned char pfm[sizeof pfm_head - 1 + 24];
    memcpy(pfm, pfm_head, sizeof pfm_head - 1);
    const float pfm_values[6] = {0.5f, 1.5f, 2.5f, 3.5f, 4.5f, 5.5f};
    memcpy(pfm + sizeof pfm_head - 1, pfm_values, sizeof pfm_values);
    write_bytes("img3.pfm", pfm, sizeof pfm);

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

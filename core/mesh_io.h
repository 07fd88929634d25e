/* Triangle mesh files: Wavefront OBJ and Stanford PLY (ASCII and binary). */
#ifndef PBDR_CORE_MESH_IO_H
#define PBDR_CORE_MESH_IO_H

#include <stddef.h>
#include <stdint.h>

#include "context.h"

/* Largest vertex / face counts accepted (checked before allocation, also
 * against the file's size). */
#define MESH_MAX_VERTICES ((size_t)1 << 28)
#define MESH_MAX_FACES ((size_t)1 << 28)

typedef struct mesh_data {
    size_t vertex_count, face_count;
    float *positions;  /* 3 * vertex_count */
    float *normals;    /* 3 * vertex_count, or NULL when the file has none */
    float *uvs;        /* 2 * vertex_count, or NULL */
    float *colors;     /* 3 * vertex_count (linear RGB in [0,1]), or NULL */
    uint32_t *indices; /* 3 * face_count, counter-clockwise triangles */
} mesh_data;

/* OBJ with Mitsuba 3's semantics: v / vt / vn / f (v, v/t, v//n, v/t/n,
 * negative relative indices), polygons fan-triangulated (0,i,i+1); a vertex is
 * created for each distinct (v,vt,vn) triple in order of first use; o, g, s,
 * usemtl, mtllib and comments are skipped. vt is kept as stored (the obj
 * plugin's flip_tex_coords belongs to the scene builder). Errors give file:line. */
pbdr_status mesh_load_obj(pbdr_context *ctx, const char *path, mesh_data *out);

/* PLY: ascii, binary_little_endian, binary_big_endian; element vertex with
 * x,y,z [nx,ny,nz] [u,v | s,t | texture_u,texture_v] [red,green,blue (uchar
 * scaled by 1/255 then
 * sRGB-decoded as Mitsuba does, or float as stored)] of any scalar type; element face with a list
 * property vertex_indices / vertex_index, polygons fan-triangulated; other
 * elements and properties are skipped. Indices out of range, NaN/Inf
 * coordinates and truncated data are errors. */
pbdr_status mesh_load_ply(pbdr_context *ctx, const char *path, mesh_data *out);

/* Writes a binary little-endian PLY (positions, normals/uvs/colors when
 * present, faces) through atomic_file, after reading it back with
 * mesh_load_ply and comparing every value and index with mesh. */
pbdr_status mesh_write_ply(pbdr_context *ctx, const char *path, const mesh_data *mesh);

void mesh_data_free(mesh_data *mesh);

#endif

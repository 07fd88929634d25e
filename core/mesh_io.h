/* Triangle mesh files: Wavefront OBJ, Stanford PLY (ASCII and binary) and
 * Mitsuba's compressed .serialized meshes. */
#ifndef PBDR_CORE_MESH_IO_H
#define PBDR_CORE_MESH_IO_H

#include <stddef.h>
#include <stdint.h>

#include "context.h"

/* Largest vertex / face counts accepted (checked before allocation, also
 * against the file's size). */
#define MESH_MAX_VERTICES ((size_t)1 << 28)
#define MESH_MAX_FACES ((size_t)1 << 28)

/* Largest number of channels of a mesh attribute (Mitsuba: 1 to 4). */
#define MESH_ATTRIBUTE_MAX_CHANNELS 4

/* A named per-vertex or per-face quantity under Mitsuba's attribute name:
 * "vertex_<name>" holds channels values per vertex, "face_<name>" per
 * triangle (PLY `vertex_color`, `face_weight`, ...). */
typedef struct mesh_attribute {
    char *name;
    int channels;      /* 1 .. MESH_ATTRIBUTE_MAX_CHANNELS */
    float *data;       /* channels * (vertex_count or face_count) */
} mesh_attribute;

/* Whether an attribute holds one value per triangle ("face_" prefix). */
static inline int mesh_attribute_is_face(const mesh_attribute *a) { return a->name[0] == 'f'; }

typedef struct mesh_data {
    size_t vertex_count, face_count;
    float *positions;  /* 3 * vertex_count */
    float *normals;    /* 3 * vertex_count, or NULL when the file has none */
    float *uvs;        /* 2 * vertex_count, or NULL */
    float *colors;     /* 3 * vertex_count (linear RGB in [0,1]), or NULL */
    uint32_t *indices; /* 3 * face_count, counter-clockwise triangles */
    mesh_attribute *attributes; /* the file's vertex and face attributes (PLY, serialized colours) */
    size_t attribute_count;
    int face_normals;  /* the file's face-normals flag (serialized 0x10; Mitsuba 3 does not apply it) */
} mesh_data;

/* OBJ with Mitsuba 3's semantics: v / vt / vn / f (v, v/t, v//n, v/t/n,
 * negative relative indices), polygons fan-triangulated (0,i,i+1); a vertex is
 * created for each distinct (v,vt,vn) triple in order of first use; o, g, s,
 * usemtl, mtllib and comments are skipped. vt is kept as stored (the obj
 * plugin's flip_tex_coords belongs to the scene builder). Errors give file:line. */
pbdr_status mesh_load_obj(pbdr_context *ctx, const char *path, mesh_data *out);

/* PLY: ascii, binary_little_endian, binary_big_endian; element vertex with
 * x,y,z [nx,ny,nz] [u,v | s,t | texture_u,texture_v] [red,green,blue | r,g,b
 * (integers scaled by their type's maximum then sRGB-decoded, as Mitsuba
 * does; floats as stored)] of any scalar type; element face with a list
 * property vertex_indices / vertex_index, polygons fan-triangulated. The
 * other vertex and face properties become attributes under Mitsuba's names
 * (ply.h find_other_fields): r,g,b[,a] -> <element>_color, <p>_x,y,z ->
 * <element>_<p>, <p>_r,g,b -> <element>_<p>_color, <p>_0,1,2 / <p>_1,2,3 and
 * single members (<p>_x, _r, _0, _1) likewise, integers converted as colours
 * are; groups of 2 or 4 members and other names are skipped, as are other
 * elements. A face attribute holds one row per triangle (a fanned polygon's
 * triangles share it). Indices out of range, NaN/Inf values and truncated
 * data are errors. */
pbdr_status mesh_load_ply(pbdr_context *ctx, const char *path, mesh_data *out);

/* Mitsuba's .serialized format, versions 3 and 4 (core/mesh_serialized.c):
 * mesh shape_index of the file (found through the end-of-file dictionary
 * when > 0), single or double precision, with its normals, texture
 * coordinates and colours when flagged (colours also as the vertex_color
 * attribute), and face_normals reporting the file's face-normals flag. Counts
 * are checked against MESH_MAX_* and against what the compressed bytes can
 * hold before anything is allocated; truncated or corrupt files,
 * out-of-range indices and non-finite values are errors naming the file. */
pbdr_status mesh_load_serialized(pbdr_context *ctx, const char *path, int64_t shape_index, mesh_data *out);

/* Adds a copy of an attribute (name must start with "vertex_" or "face_",
 * 1 to 4 channels, one row per vertex or face); a duplicate name is an error. */
pbdr_status mesh_add_attribute(pbdr_context *ctx, mesh_data *mesh, const char *name, int channels,
                               const float *data);

/* The attribute of that name, or NULL. */
const mesh_attribute *mesh_find_attribute(const mesh_data *mesh, const char *name);

/* Writes a binary little-endian PLY (positions, normals/uvs/colors when
 * present, faces) through atomic_file, after reading it back with
 * mesh_load_ply and comparing every value and index with mesh. */
pbdr_status mesh_write_ply(pbdr_context *ctx, const char *path, const mesh_data *mesh);

void mesh_data_free(mesh_data *mesh);

#endif

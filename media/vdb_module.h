/* The OpenVDB module (pbdr-vdb.so: media/vdb_io.cpp and media/vdb_scan.cpp)
 * and its interface with libpbdr. libpbdr's grid_load_vdb and friends
 * (media/grid_io.h) are defined in media/vdb_module.c, which opens the
 * module (core/module.h) the first time one of them runs, so that a
 * process maps OpenVDB, TBB and Boost only once it reads or writes a .vdb
 * file. Plain C in both directions: the module gets every libpbdr function
 * it calls from vdb_host, and offers its functions in vdb_module. */
#ifndef PBDR_MEDIA_VDB_MODULE_H
#define PBDR_MEDIA_VDB_MODULE_H

#include <stddef.h>
#include <stdint.h>

#include "core/fileio.h"
#include "media/grid.h"
#include "pbdr.h"

#ifdef __cplusplus
extern "C" {
#endif

/* Changed whenever the structs below change. The module also refuses a
 * host of another PBDR_VERSION or with grid or atomic_file structs of
 * another size (a module left from another build). */
#define VDB_MODULE_ABI 1

#define VDB_MODULE_FILE "pbdr-vdb.so"
#define VDB_MODULE_ENTRY "pbdr_vdb_module_open"
/* Names the module's file instead of the search of core/module.h. */
#define VDB_MODULE_ENV "PBDR_VDB_MODULE"

/* libpbdr's functions the module calls (core/context.h, core/fileio.h,
 * media/grid.h), with their meanings there. */
typedef struct vdb_host {
    int abi;         /* VDB_MODULE_ABI */
    int pbdr_version; /* PBDR_VERSION */
    size_t grid_size, atomic_file_size;
    pbdr_status (*fail)(pbdr_context *ctx, pbdr_status st, const char *fmt, ...) __attribute__((format(printf, 3, 4)));
    void (*error_prefix)(pbdr_context *ctx, const char *fmt, ...) __attribute__((format(printf, 2, 3)));
    const char *(*last_error)(const pbdr_context *ctx);
    size_t (*max_grid_bytes)(const pbdr_context *ctx);
    pbdr_status (*grid_create_empty)(pbdr_context *ctx, grid *g, const int origin[3], const int res[3], int channels,
                                     const float *background, grid_outside outside);
    pbdr_status (*grid_set_transform)(pbdr_context *ctx, grid *g, const mat4 *index_to_world);
    pbdr_status (*grid_reserve_bricks)(pbdr_context *ctx, grid *g, size_t n);
    pbdr_status (*grid_set_voxel)(pbdr_context *ctx, grid *g, int i, int j, int k, const float *value);
    pbdr_status (*grid_fill_box)(pbdr_context *ctx, grid *g, const int lo[3], const int hi[3], const float *value);
    void (*grid_free)(grid *g);
    int64_t (*grid_voxel_offset)(const grid *g, int i, int j, int k);
    pbdr_status (*atomic_file_open)(pbdr_context *ctx, const char *path, atomic_file *af);
    pbdr_status (*atomic_file_commit_verified)(pbdr_context *ctx, atomic_file *af, atomic_file_verify_fn verify,
                                               void *user);
    void (*atomic_file_abort)(atomic_file *af);
    pbdr_status (*atomic_file_verify_failed)(pbdr_context *ctx, const char *written_path, const char *final_path,
                                             pbdr_status st);
} vdb_host;

/* The module's functions: media/grid_io.h's .vdb functions and the test
 * support below, with the same arguments. */
typedef struct vdb_module {
    int abi; /* VDB_MODULE_ABI */
    pbdr_status (*load)(pbdr_context *ctx, const char *path, const char *grid_name, grid *g);
    pbdr_status (*save)(pbdr_context *ctx, const char *path, const char *grid_name, const grid *g);
    pbdr_status (*reference_sample)(pbdr_context *ctx, const char *path, const char *grid_name,
                                    const float *points_xyz, size_t n, float *out);
    pbdr_status (*write_test_file)(pbdr_context *ctx, const char *path, const char *kind);
    int (*variant_count)(void);
    pbdr_status (*write_variant)(pbdr_context *ctx, const char *path, int variant);
    pbdr_status (*openvdb_active)(pbdr_context *ctx, const char *path, const char *name, size_t *n, int **ijk,
                                  float **values, int *channels);
} vdb_module;

/* The entry point (VDB_MODULE_ENTRY): the module's table, or NULL when host
 * does not match the module (why then says how). host must outlive every
 * call into the module. */
typedef const vdb_module *(*vdb_module_open_fn)(const vdb_host *host, char *why, size_t why_size);

/* Test support (tests/test_vdb.c, tests/fuzz/fuzz_seeds.c), through the
 * module: .vdb files the C tests cannot build with grid_save_vdb
 * (media/vdb_io.cpp lists the kinds and the writer variants), and OpenVDB's
 * own reading of a grid's active voxels (malloc'ed arrays). */
pbdr_status grid_vdb_write_test_file(pbdr_context *ctx, const char *path, const char *kind);
int grid_vdb_variant_count(void);
pbdr_status grid_vdb_write_variant(pbdr_context *ctx, const char *path, int variant);
pbdr_status grid_vdb_openvdb_active(pbdr_context *ctx, const char *path, const char *name, size_t *n, int **ijk,
                                    float **values, int *channels);

/* Whether the module is loaded in this process (tests: a surface scene
 * must not load it). */
int vdb_module_loaded(void);

#ifdef __cplusplus
}
#endif
#endif

/* libpbdr's side of the OpenVDB module (media/vdb_module.h): media/grid_io.h's
 * .vdb functions, each opening the module on first use and calling through
 * its table. */
#include "vdb_module.h"

#include <pthread.h>
#include <stdio.h>
#include <string.h>

#include "core/context.h"
#include "core/module.h"
#include "media/grid_io.h"

static const char *vdb_host_last_error(const pbdr_context *ctx)
{
    return ctx ? ctx->error : "";
}

static size_t vdb_host_max_grid_bytes(const pbdr_context *ctx)
{
    return ctx ? ctx->max_grid_bytes : (size_t)-1;
}

static const vdb_host vdb_host_table = {
    .abi = VDB_MODULE_ABI,
    .pbdr_version = PBDR_VERSION,
    .grid_size = sizeof(grid),
    .atomic_file_size = sizeof(atomic_file),
    .fail = pbdr_fail,
    .error_prefix = pbdr_error_prefix,
    .last_error = vdb_host_last_error,
    .max_grid_bytes = vdb_host_max_grid_bytes,
    .grid_create_empty = grid_create_empty,
    .grid_set_transform = grid_set_transform,
    .grid_reserve_bricks = grid_reserve_bricks,
    .grid_set_voxel = grid_set_voxel,
    .grid_fill_box = grid_fill_box,
    .grid_free = grid_free,
    .grid_voxel_offset = grid_voxel_offset,
    .atomic_file_open = atomic_file_open,
    .atomic_file_commit_verified = atomic_file_commit_verified,
    .atomic_file_abort = atomic_file_abort,
    .atomic_file_verify_failed = atomic_file_verify_failed,
};

static const vdb_module *vdb_loaded;
static char vdb_why_not[1536];
static pthread_once_t vdb_once = PTHREAD_ONCE_INIT;

static void vdb_module_load(void)
{
    static const module_spec spec = {.env = VDB_MODULE_ENV, .file = VDB_MODULE_FILE,
                                      .build_path = "media/" VDB_MODULE_FILE, .entry = VDB_MODULE_ENTRY};
    void *entry = module_open(&spec, vdb_why_not, sizeof vdb_why_not);
    if (!entry)
        return;
    vdb_module_open_fn open;
    memcpy(&open, &entry, sizeof entry); /* object to function pointer, as dlsym needs */
    const vdb_module *m = open(&vdb_host_table, vdb_why_not, sizeof vdb_why_not);
    if (m && m->abi == VDB_MODULE_ABI)
        vdb_loaded = m;
    else if (m)
        snprintf(vdb_why_not, sizeof vdb_why_not, "the module's interface is version %d, not %d (another build)",
                 m->abi, VDB_MODULE_ABI);
}

/* The module, or NULL after a failure naming path (the .vdb file). */
static const vdb_module *vdb_module_get(pbdr_context *ctx, const char *path)
{
    pthread_once(&vdb_once, vdb_module_load);
    if (!vdb_loaded)
        pbdr_fail(ctx, PBDR_ERROR_UNSUPPORTED, "%s: .vdb files need pbdr's OpenVDB module (%s), which did not load: %s",
                  path ? path : "(null)", VDB_MODULE_FILE, vdb_why_not);
    return vdb_loaded;
}

int vdb_module_loaded(void)
{
    return vdb_loaded != NULL;
}

pbdr_status grid_load_vdb(pbdr_context *ctx, const char *path, const char *grid_name, grid *g)
{
    if (!path || !g)
        return pbdr_fail(ctx, PBDR_ERROR_INVALID_ARGUMENT, "grid_load_vdb: path and grid are required");
    memset(g, 0, sizeof *g);
    const vdb_module *m = vdb_module_get(ctx, path);
    return m ? m->load(ctx, path, grid_name, g) : PBDR_ERROR_UNSUPPORTED;
}

pbdr_status grid_save_vdb(pbdr_context *ctx, const char *path, const char *grid_name, const grid *g)
{
    const vdb_module *m = vdb_module_get(ctx, path);
    return m ? m->save(ctx, path, grid_name, g) : PBDR_ERROR_UNSUPPORTED;
}

pbdr_status grid_vdb_reference_sample(pbdr_context *ctx, const char *path, const char *grid_name,
                                      const float *points_xyz, size_t n, float *out)
{
    const vdb_module *m = vdb_module_get(ctx, path);
    return m ? m->reference_sample(ctx, path, grid_name, points_xyz, n, out) : PBDR_ERROR_UNSUPPORTED;
}

pbdr_status grid_vdb_write_test_file(pbdr_context *ctx, const char *path, const char *kind)
{
    const vdb_module *m = vdb_module_get(ctx, path);
    return m ? m->write_test_file(ctx, path, kind) : PBDR_ERROR_UNSUPPORTED;
}

int grid_vdb_variant_count(void)
{
    const vdb_module *m = vdb_module_get(NULL, "(writer variants)");
    return m ? m->variant_count() : 0;
}

pbdr_status grid_vdb_write_variant(pbdr_context *ctx, const char *path, int variant)
{
    const vdb_module *m = vdb_module_get(ctx, path);
    return m ? m->write_variant(ctx, path, variant) : PBDR_ERROR_UNSUPPORTED;
}

pbdr_status grid_vdb_openvdb_active(pbdr_context *ctx, const char *path, const char *name, size_t *n, int **ijk,
                                    float **values, int *channels)
{
    *n = 0, *ijk = NULL, *values = NULL, *channels = 0;
    const vdb_module *m = vdb_module_get(ctx, path);
    return m ? m->openvdb_active(ctx, path, name, n, ijk, values, channels) : PBDR_ERROR_UNSUPPORTED;
}

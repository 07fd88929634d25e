/* libFuzzer harness: the mesh loading path, every reader on every input
 * (OBJ and PLY, core/mesh_io.c; serialized meshes 0 and 1, core/mesh_serialized.c). */
#include <stdlib.h>

#include "core/mesh_io.h"
#include "fuzz_input.h"
#include "pbdr.h"

static void check_mesh(pbdr_context *ctx, pbdr_status st, mesh_data *m)
{
    if (st != PBDR_OK) {
        if (!pbdr_last_error(ctx)[0])
            abort();
        return;
    }
    /* What the loaders promise the scene builder: indices in range. */
    for (size_t i = 0; i < 3 * m->face_count; i++)
        if (m->indices[i] >= m->vertex_count)
            abort();
    mesh_data_free(m);
}

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    pbdr_context *ctx = fuzz_context();
    const char *path = fuzz_input_path(data, size);
    mesh_data m;
    check_mesh(ctx, mesh_load_obj(ctx, path, &m), &m);
    check_mesh(ctx, mesh_load_ply(ctx, path, &m), &m);
    check_mesh(ctx, mesh_load_serialized(ctx, path, 0, &m), &m);
    check_mesh(ctx, mesh_load_serialized(ctx, path, 1, &m), &m);
    return 0;
}

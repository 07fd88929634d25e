/* libFuzzer harness: OpenVDB .vdb grid files (media/vdb_io.cpp, in the
 * module of media/vdb_module.h). */
#include <stdio.h>
#include <stdlib.h>

#include "fuzz_input.h"
#include "media/grid_io.h"
#include "media/vdb_module.h"

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    pbdr_context *ctx = fuzz_context();
    grid g;
    pbdr_status st = grid_load_vdb(ctx, fuzz_input_path(data, size), NULL, &g);
    if (!vdb_module_loaded()) { /* every input would be refused unread */
        fprintf(stderr, "%s\n", pbdr_last_error(ctx));
        abort();
    }
    if (st == PBDR_OK)
        grid_free(&g);
    else if (!pbdr_last_error(ctx)[0])
        abort();
    return 0;
}

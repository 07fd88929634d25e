/* libFuzzer harness: Mitsuba .vol grid files (media/vol_io.c). */
#include <stdlib.h>

#include "fuzz_input.h"
#include "media/grid_io.h"

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    pbdr_context *ctx = fuzz_context();
    grid g;
    vec3 lo, hi;
    pbdr_status st = grid_load_vol(ctx, fuzz_input_path(data, size), &g, &lo, &hi);
    if (st == PBDR_OK)
        grid_free(&g);
    else if (!pbdr_last_error(ctx)[0])
        abort();
    return 0;
}

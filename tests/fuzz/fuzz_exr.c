/* libFuzzer harness: the image reading path (EXR through OpenEXR's core C
 * API, and PNG, chosen by content as image_read does; core/image.c). */
#include <stdlib.h>

#include "core/image.h"
#include "fuzz_input.h"

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    pbdr_context *ctx = fuzz_context();
    image img;
    pbdr_status st = image_read(ctx, fuzz_input_path(data, size), &img);
    if (st == PBDR_OK)
        image_free(&img);
    else if (!pbdr_last_error(ctx)[0])
        abort();
    return 0;
}

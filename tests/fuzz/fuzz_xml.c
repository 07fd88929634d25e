/* libFuzzer harness: the Mitsuba XML scene loader end to end (parse,
 * substitution, scene building, Embree geometry). File references resolve in
 * a folder that does not exist, so every referenced file is a clean error;
 * the other harnesses cover the file readers. */
#include <stdlib.h>
#include <string.h>

#include "fuzz_input.h"
#include "pbdr.h"

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    char *text = malloc(size + 1);
    if (!text)
        return 0;
    memcpy(text, data, size);
    text[size] = '\0';
    pbdr_context *ctx = fuzz_context();
    pbdr_scene *scene = NULL;
    pbdr_status st = pbdr_scene_load_string(ctx, text, "/nonexistent-pbdr-fuzz", NULL, &scene);
    /* A failure must leave a message and no scene. */
    if (st != PBDR_OK && (scene || !pbdr_last_error(ctx)[0]))
        abort();
    pbdr_scene_release(scene);
    free(text);
    return 0;
}

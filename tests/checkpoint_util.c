/* Reading pbdr optimisation checkpoints in tests (see checkpoint_util.h). */
#include "checkpoint_util.h"

#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#include "core/fileio.h"

unsigned char *checkpoint_state(const char *path, size_t *size, long *iteration)
{
    char *text = NULL;
    size_t n = 0;
    if (file_read_all(NULL, path, 1 << 28, &text, &n) != PBDR_OK)
        return NULL;
    unsigned char *state = malloc(n + 1);
    size_t at = 8, kept = 0;
    int complete = 0;
    if (state && n >= 8 && memcmp(text, "PBDROPT2", 8) == 0) {
        while (at + 16 <= n) {
            uint64_t length;
            memcpy(&length, text + at + 4, sizeof length);
            if (length > n - at - 16)
                break;
            if (at == 8 && length >= sizeof(int64_t)) {
                int64_t it;
                memcpy(&it, text + at + 12, sizeof it);
                *iteration = (long)it;
            }
            if (memcmp(text + at, "XTRA", 4) != 0) {
                memcpy(state + kept, text + at, 16 + (size_t)length);
                kept += 16 + (size_t)length;
            }
            complete = memcmp(text + at, "END.", 4) == 0 && at + 16 + length == n;
            at += 16 + (size_t)length;
        }
    }
    free(text);
    if (!complete) {
        free(state);
        return NULL;
    }
    *size = kept;
    return state;
}


#include "fuzz_input.h"

#include <stdio.h>
#include <stdlib.h>
#include <sys/mman.h>
#include <unistd.h>

#include "core/context.h"

const char *fuzz_input_path(const uint8_t *data, size_t size)
{
    static int fd = -1;
    static char path[64];
    if (fd < 0) {
        fd = memfd_create("pbdr-fuzz-input", MFD_CLOEXEC);
        if (fd < 0) {
            perror("memfd_create");
            abort();
        }
        snprintf(path, sizeof path, "/proc/self/fd/%d", fd);
    }
    if (ftruncate(fd, 0) != 0 || pwrite(fd, data, size, 0) != (ssize_t)size) {
        perror("fuzz input");
        abort();
    }
    return path;
}

pbdr_context *fuzz_context(void)
{
    static pbdr_context *ctx;
    if (!ctx) {
        pbdr_context_options o;
        pbdr_context_options_init(&o);
        o.threads = 1;
        o.max_grid_bytes = (size_t)256 << 20; /* below -rss_limit_mb: a grid that big is a refusal, not an OOM */
        if (pbdr_context_create(&o, &ctx) != PBDR_OK)
            abort();
    }
    /* Cleared per input, so a failure without a message is noticed. */
    ctx->error[0] = '\0';
    return ctx;
}

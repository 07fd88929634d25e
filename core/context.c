#include "context.h"

#include "abi.h"

#include <stdarg.h>
#include <stdlib.h>
#include <stdio.h>
#include <string.h>
#include <unistd.h>

pbdr_status pbdr_fail(pbdr_context *ctx, pbdr_status st, const char *fmt, ...)
{
    if (ctx) {
        va_list ap;
        va_start(ap, fmt);
        vsnprintf(ctx->error, sizeof ctx->error, fmt, ap);
        va_end(ap);
    }
    return st;
}

void pbdr_error_prefix(pbdr_context *ctx, const char *fmt, ...)
{
    if (!ctx)
        return;
    char prefix[512], old[PBDR_ERROR_SIZE];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(prefix, sizeof prefix, fmt, ap);
    va_end(ap);
    memcpy(old, ctx->error, sizeof old);
    snprintf(ctx->error, sizeof ctx->error, "%s: %s", prefix, old);
}

const char *pbdr_status_string(pbdr_status status)
{
    switch (status) {
    case PBDR_OK: return "ok";
    case PBDR_ERROR_INVALID_ARGUMENT: return "invalid argument";
    case PBDR_ERROR_IO: return "i/o error";
    case PBDR_ERROR_PARSE: return "parse error";
    case PBDR_ERROR_UNSUPPORTED: return "unsupported";
    case PBDR_ERROR_LIMIT: return "size limit exceeded";
    case PBDR_ERROR_OUT_OF_MEMORY: return "out of memory";
    case PBDR_ERROR_NUMERIC: return "non-finite value";
    case PBDR_ERROR_INTERNAL: return "internal error";
    }
    return "unknown status";
}

int pbdr_version(void)
{
    return PBDR_VERSION;
}

void pbdr_context_options_init_size(pbdr_context_options *options, size_t size)
{
    const pbdr_context_options defaults = {.size = sizeof defaults, .threads = 0, .max_grid_bytes = 0};
    abi_init(options, size, &defaults, sizeof defaults);
}

pbdr_status pbdr_context_create(const pbdr_context_options *options, pbdr_context **out)
{
    if (!out)
        return PBDR_ERROR_INVALID_ARGUMENT;
    *out = NULL;
    pbdr_context_options o;
    pbdr_context_options_init(&o);
    /* No context exists yet to hold a message: a bad size or thread count
     * is a bare status. */
    pbdr_status st = options ? abi_read(NULL, "pbdr_context_options", options, &o, sizeof o) : PBDR_OK;
    if (st != PBDR_OK)
        return st;
    if (o.threads < 0 || o.threads > 4096)
        return PBDR_ERROR_INVALID_ARGUMENT;
    pbdr_context *ctx = calloc(1, sizeof *ctx);
    if (!ctx)
        return PBDR_ERROR_OUT_OF_MEMORY;
    long cores = sysconf(_SC_NPROCESSORS_ONLN);
    ctx->threads = o.threads > 0 ? o.threads : (cores > 0 ? (int)cores : 1);
    long pages = sysconf(_SC_PHYS_PAGES), page = sysconf(_SC_PAGESIZE);
    ctx->max_grid_bytes = o.max_grid_bytes ? o.max_grid_bytes
                          : pages > 0 && page > 0 ? (size_t)pages / 2 * (size_t)page
                                                  : (size_t)1 << 32;
    *out = ctx;
    return PBDR_OK;
}

void pbdr_context_release(pbdr_context *ctx)
{
    free(ctx);
}

const char *pbdr_last_error(const pbdr_context *ctx)
{
    return ctx ? ctx->error : "no context";
}

#include "abi.h"

#include <string.h>

/* The size field, read and written through memcpy: the caller's struct is
 * only known to start with a size_t. */
static size_t stated_size(const void *s)
{
    size_t size;
    memcpy(&size, s, sizeof size);
    return size;
}

void abi_init(void *dst, size_t size, const void *defaults, size_t defaults_size)
{
    if (!dst || size < sizeof(size_t))
        return;
    size_t known = size < defaults_size ? size : defaults_size;
    memcpy(dst, defaults, known);
    memset((char *)dst + known, 0, size - known);
    memcpy(dst, &size, sizeof size);
}

pbdr_status abi_read(pbdr_context *ctx, const char *type, const void *given, void *out, size_t out_size)
{
    size_t size = stated_size(given);
    if (size < sizeof(size_t))
        return pbdr_fail(ctx, PBDR_ERROR_INVALID_ARGUMENT, "%s.size is %zu: fill the struct with %s_init", type, size,
                         type);
    if (size > out_size)
        return pbdr_fail(ctx, PBDR_ERROR_UNSUPPORTED,
                         "%s of %zu bytes comes from a newer pbdr.h than this library's (%zu bytes, pbdr %d.%d.%d)",
                         type, size, out_size, PBDR_VERSION_MAJOR, PBDR_VERSION_MINOR, PBDR_VERSION_PATCH);
    memcpy((char *)out + sizeof size, (const char *)given + sizeof size, size - sizeof size);
    return PBDR_OK;
}

pbdr_status abi_check_result(pbdr_context *ctx, const char *type, const void *dst)
{
    size_t size = stated_size(dst);
    if (size < sizeof(size_t))
        return pbdr_fail(ctx, PBDR_ERROR_INVALID_ARGUMENT, "%s.size is %zu: set it to sizeof (%s)", type, size, type);
    return PBDR_OK;
}

void abi_write(void *dst, const void *full, size_t full_size)
{
    size_t size = stated_size(dst);
    if (size < sizeof(size_t))
        return;
    size_t written = size < full_size ? size : full_size;
    memcpy((char *)dst + sizeof written, (const char *)full + sizeof written, written - sizeof written);
    memcpy(dst, &written, sizeof written);
}

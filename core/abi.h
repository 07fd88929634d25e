/* The versioned structs of pbdr.h (see its "ABI" paragraph): every options
 * and result struct starts with `size_t size`, the size of the caller's
 * version of it. These functions read, fill and write such structs up to
 * the caller's size, so that a program built against an older pbdr.h keeps
 * working and one built against a newer pbdr.h is refused, never misread. */
#ifndef PBDR_CORE_ABI_H
#define PBDR_CORE_ABI_H

#include <stddef.h>

#include "context.h"

/* Fills a caller's struct of `size` bytes from a complete struct of
 * defaults (defaults_size bytes, its own size field included): the first
 * min(size, defaults_size) bytes are copied, the rest up to size (fields of
 * a newer pbdr.h this library does not know) zeroed, and the size field set
 * to size. Nothing is written when size < sizeof(size_t). */
void abi_init(void *dst, size_t size, const void *defaults, size_t defaults_size);

/* Reads a caller's options struct `given` into `out` (out_size bytes,
 * already holding the defaults): the caller's fields are copied over the
 * defaults, the fields beyond the caller's size keep them. `type` names the
 * struct in messages. PBDR_ERROR_INVALID_ARGUMENT when given's size is
 * below sizeof(size_t) (not filled by its _init), PBDR_ERROR_UNSUPPORTED
 * when it exceeds out_size (a newer pbdr.h). out's size field keeps
 * out_size. */
pbdr_status abi_read(pbdr_context *ctx, const char *type, const void *given, void *out, size_t out_size);

/* Checks that a caller's result struct states a usable size (before any
 * work is done): PBDR_ERROR_INVALID_ARGUMENT when it is below
 * sizeof(size_t). */
pbdr_status abi_check_result(pbdr_context *ctx, const char *type, const void *dst);

/* Writes a complete result struct (full_size bytes) into a caller's struct
 * up to the size it states, and sets its size field to the bytes written. */
void abi_write(void *dst, const void *full, size_t full_size);

#endif

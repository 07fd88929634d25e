/* The library context: error channel and settings shared by every module. */
#ifndef PBDR_CORE_CONTEXT_H
#define PBDR_CORE_CONTEXT_H

#include "pbdr.h"

#define PBDR_ERROR_SIZE 2048

struct pbdr_context {
    char error[PBDR_ERROR_SIZE]; /* message of the last failure */
    int threads;                 /* resolved worker count (>= 1) */
    size_t max_grid_bytes;       /* resolved pbdr_context_options.max_grid_bytes */
    int test_corrupt_outputs;    /* test hook (core/fileio.c): 1, atomic_file_commit flips a byte
                                    of every file it is about to check and rename; 2, it also
                                    takes the flipped byte for written, as if the writer had
                                    produced it, so that only the format's content check can
                                    catch it */
};

/* Records a printf-style message as the context's last error and returns st,
 * so that failures read `return pbdr_fail(ctx, PBDR_ERROR_IO, "%s: ...", path);`.
 * ctx may be NULL (the message is then dropped). */
pbdr_status pbdr_fail(pbdr_context *ctx, pbdr_status st, const char *fmt, ...)
    __attribute__((format(printf, 3, 4)));

/* Prefixes the context's current message with printf-style text plus ": ". */
void pbdr_error_prefix(pbdr_context *ctx, const char *fmt, ...) __attribute__((format(printf, 2, 3)));

#endif

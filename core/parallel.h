/* A parallel for-loop over work items on a fixed number of pthreads. Items
 * are handed out through an atomic counter; results must not depend on which
 * thread ran which item (callers write per-item outputs). */
#ifndef PBDR_CORE_PARALLEL_H
#define PBDR_CORE_PARALLEL_H

#include <stddef.h>

#include "context.h"

/* Runs fn(user, item, thread) for item in [0, count) on `threads` threads
 * (thread in [0, threads)). Returns when all items are done. */
typedef void (*parallel_fn)(void *user, size_t item, int thread);
pbdr_status parallel_for(pbdr_context *ctx, int threads, size_t count, parallel_fn fn, void *user);

#endif

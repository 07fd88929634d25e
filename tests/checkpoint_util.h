/* Reading pbdr optimisation checkpoints in tests (the format: adjoint/optimize.c). */
#ifndef PBDR_TESTS_CHECKPOINT_UTIL_H
#define PBDR_TESTS_CHECKPOINT_UTIL_H

#include <stddef.h>

/* The checkpoint's sections (tag, length, payload, CRC) but the caller's
 * extra (XTRA: the history, whose seconds differ between runs): the
 * parameters, Adam's state, the iteration and the seed, for comparing two
 * runs byte for byte. *iteration receives the saved iteration. NULL when
 * the file is not a complete checkpoint. Caller frees. */
unsigned char *checkpoint_state(const char *path, size_t *size, long *iteration);

#endif

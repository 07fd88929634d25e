/* Shared by the libFuzzer harnesses (tests/fuzz/): most loaders take a file
 * path, so each input is written to one anonymous in-memory file per process
 * and handed over as /proc/self/fd/N. */
#ifndef PBDR_FUZZ_INPUT_H
#define PBDR_FUZZ_INPUT_H

#include <stddef.h>
#include <stdint.h>

/* Replaces the in-memory file's contents with data and returns its path
 * (static storage); aborts if the file cannot be made, which is a harness
 * failure, not a finding. */
const char *fuzz_input_path(const uint8_t *data, size_t size);

/* A context with one worker thread, made on first use and kept; its last
 * error is cleared on every call. */
typedef struct pbdr_context pbdr_context;
pbdr_context *fuzz_context(void);

#endif

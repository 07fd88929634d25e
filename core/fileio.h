/* Crash-safe output files: write under a temporary name in the destination's
 * folder, then rename over the destination, so a reader (or a crash) only
 * ever sees the old file or the complete new one. */
#ifndef PBDR_CORE_FILEIO_H
#define PBDR_CORE_FILEIO_H

#include <stdio.h>

#include "context.h"

typedef struct atomic_file {
    FILE *fp;             /* write through this */
    char *final_path;     /* where the file lands on commit */
    char *temp_path;      /* "<final>.tmp.<pid>.<n>" in the same folder */
} atomic_file;

/* Opens a temporary file beside path for writing. */
pbdr_status atomic_file_open(pbdr_context *ctx, const char *path, atomic_file *af);

/* Flushes, fsyncs and renames the temporary file onto its final path.
 * On any failure the temporary file is removed. Always frees af's members. */
pbdr_status atomic_file_commit(pbdr_context *ctx, atomic_file *af);

/* Closes and removes the temporary file; the destination is untouched. */
void atomic_file_abort(atomic_file *af);

/* Reads a whole file into a NUL-terminated buffer (caller frees). Fails with
 * PBDR_ERROR_LIMIT, before allocating, when the file exceeds max_bytes. */
pbdr_status file_read_all(pbdr_context *ctx, const char *path, size_t max_bytes,
                          char **out, size_t *out_size);

/* Joins a relative file name onto a folder (absolute names are returned as
 * they are). Caller frees. */
char *path_join(const char *dir, const char *name);

/* The folder part of a path ("." when there is none). Caller frees. */
char *path_dirname(const char *path);

/* The lower-case extension of path without the dot ("" when none), written into buf. */
const char *path_extension(const char *path, char *buf, size_t size);

#endif

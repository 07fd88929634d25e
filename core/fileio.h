/* Crash-safe, verified output files: write under a temporary name in the
 * destination's folder, read the complete file back and compare it with what
 * was meant to be written, then rename it over the destination. A reader (or
 * a crash) only ever sees the old file or the complete new one, and a file
 * that does not read back as written is an error naming it, never put in
 * place.
 *
 * Two checks run at commit, before the rename:
 *  - bytes: everything written through af->fp is counted and CRC-32-summed
 *    as it goes; the file on disk must have exactly that length and sum
 *    (this catches what happens to bytes on their way to the disk). Writers
 *    whose library wants to seek (OpenEXR, OpenVDB) collect the file in
 *    memory first and then write it through fp.
 *  - content: a writer whose format can be decoded again passes a verify
 *    function to atomic_file_commit_verified, which decodes the temporary
 *    file and compares it with the data the writer was given (this catches
 *    an encoder that writes the wrong bytes, as OpenEXR 3.1.5's ZIP does:
 *    core/image.c). A file with bytes that went neither through fp nor past
 *    a verify function is refused. */
#ifndef PBDR_CORE_FILEIO_H
#define PBDR_CORE_FILEIO_H

#include <stdio.h>

#include "context.h"

typedef struct atomic_file_sum atomic_file_sum; /* length and CRC-32 of what went through fp */

typedef struct atomic_file {
    FILE *fp;             /* write through this (counted and summed) */
    int fd;               /* the temporary file's descriptor (bytes written past fp
                             need a verify function to vouch for them) */
    char *final_path;     /* where the file lands on commit */
    char *temp_path;      /* "<final>.tmp.<pid>.<n>" in the same folder */
    char *previous_path;  /* atomic_file_keep_previous: where the replaced file goes */
    atomic_file_sum *sum;
} atomic_file;

/* Reads the complete, closed temporary file `written_path` back and compares
 * it with what the writer meant to write (user carries that); on a mismatch
 * fails with a message naming `final_path`. */
typedef pbdr_status (*atomic_file_verify_fn)(pbdr_context *ctx, const char *written_path, const char *final_path,
                                             void *user);

/* For verify functions whose reader failed: turns the reader's message
 * (naming written_path or final_path) into "final_path: read-back check
 * failed: <reason>; nothing was put in place" and returns PBDR_ERROR_IO
 * (PBDR_ERROR_OUT_OF_MEMORY stays as it is). */
pbdr_status atomic_file_verify_failed(pbdr_context *ctx, const char *written_path, const char *final_path,
                                      pbdr_status reader_status);

/* Opens a temporary file beside path for writing. */
pbdr_status atomic_file_open(pbdr_context *ctx, const char *path, atomic_file *af);

/* On commit, an existing file at the final path is kept as previous_path
 * (replacing what was there) instead of being replaced outright: the last
 * two versions survive, e.g. checkpoints. Call after atomic_file_open. */
pbdr_status atomic_file_keep_previous(pbdr_context *ctx, atomic_file *af, const char *previous_path);

/* Flushes and fsyncs the temporary file, checks its bytes against those
 * written through fp, runs verify (if not NULL) on it, and only then renames
 * it onto its final path. On any failure the temporary file is removed and
 * the destination is untouched. Always frees af's members. */
pbdr_status atomic_file_commit_verified(pbdr_context *ctx, atomic_file *af, atomic_file_verify_fn verify,
                                        void *user);

/* atomic_file_commit_verified without a content check (the byte check still runs). */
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

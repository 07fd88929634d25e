/* The processes of a distributed optimisation: rank and count, in-place sums
 * of float and double buffers, agreement on a status, a barrier.
 *
 * Two implementations share this header: distributed_mpi.c (meson
 * -Dmpi=enabled, over MPI_COMM_WORLD) and distributed_single.c (one process:
 * rank 0 of 1, every sum the identity). Code above it reads the same in both
 * builds. Every function but distributed_init, _finalize, _rank and _size is
 * collective: every process calls it, in the same order, with the same sizes.
 *
 * MPI is used only when this process was started by an MPI launcher (mpirun,
 * srun) or the caller initialised MPI itself; otherwise the process is rank 0
 * of 1 and nothing here costs anything. */
#ifndef PBDR_ADJOINT_DISTRIBUTED_H
#define PBDR_ADJOINT_DISTRIBUTED_H

#include <stddef.h>
#include <stdint.h>

#include "core/context.h"

/* The most elements one MPI call is given: 4M floats, 16 MiB. MPI counts
 * are ints and some transports mishandle messages of 2 GiB and more, so
 * large buffers must go in pieces anyway (a 1024^3 grid's gradient is
 * 4 GiB); pieces this small also keep Open MPI's temporary buffer of each
 * call below glibc's largest mmap threshold (32 MiB), so it is reused from
 * the heap instead of mapped and faulted in afresh every call: on the
 * development VM one 64 MiB all-reduce took 0.6-0.9 s, four of 16 MiB
 * 0.06-0.13 s (bench-allreduce). Per-call overhead is microseconds. */
#define DISTRIBUTED_CHUNK ((size_t)1 << 22)

/* Nonzero when the library was built with MPI. */
int distributed_available(void);

/* Initialises MPI (once per process) when an MPI launcher started this
 * process, else does nothing (a single process); argc/argv may be NULL. The
 * thread pool never calls MPI: the main thread makes every call. */
pbdr_status distributed_init(pbdr_context *ctx, int *argc, char ***argv);

/* Finalises MPI if distributed_init initialised it (PBDR_ERROR_INTERNAL
 * with MPI's message if MPI_Finalize fails). */
pbdr_status distributed_finalize(pbdr_context *ctx);

/* Whether MPI is in use in this process (initialised, by distributed_init
 * or the caller, and not finalised). */
int distributed_active(void);

/* This process's rank (0 .. size-1) and the process count (1 without MPI). */
int distributed_rank(void);
int distributed_size(void);

/* How many of the processes run on this machine (for the thread count); collective. */
int distributed_local_size(void);

/* Replaces data[0 .. n-1] on every process by the sum over processes, in
 * place, in calls of at most `chunk` elements (0: DISTRIBUTED_CHUNK). Every
 * process receives the same bits. */
pbdr_status distributed_sum_floats_chunked(pbdr_context *ctx, float *data, size_t n, size_t chunk);
pbdr_status distributed_sum_floats(pbdr_context *ctx, float *data, size_t n);
pbdr_status distributed_sum_doubles(pbdr_context *ctx, double *data, size_t n);

/* Agrees on the outcome of a step that may have failed on some processes:
 * returns PBDR_OK if st is PBDR_OK everywhere; otherwise, on every process,
 * the status of the lowest failing rank with its message (prefixed "rank R: "
 * when there are several processes) in ctx. So a failure on one process
 * ends the run on all of them instead of leaving them waiting. */
pbdr_status distributed_agree(pbdr_context *ctx, pbdr_status st);

/* Checks that `value` (e.g. a hash of state that must be identical) is the
 * same on every process; fails with a message naming `what` otherwise. */
pbdr_status distributed_check_same(pbdr_context *ctx, uint64_t value, const char *what);

void distributed_barrier(void);

#endif

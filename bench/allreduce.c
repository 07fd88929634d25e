/* bench-allreduce: the time of distributed_sum_floats (MPI_Allreduce, in
 * place) over buffers from 4 bytes to a 256^3 gradient, run under mpirun by
 * bench/mpi.sh. Prints CSV: processes, bytes, repeats, min and median
 * seconds, and the ring algorithm's bus bandwidth 2 (P - 1) / P * bytes / min.
 * The minimum is the figure to read on a shared machine: the other runs only
 * ever make a repeat slower.
 *
 *   mpirun -n P bench-allreduce [CHUNK]   (CHUNK: floats per MPI call; default the library's) */
#include <stdio.h>
#include <stdlib.h>

#include "adjoint/distributed.h"
#include "bench_util.h"
#include "pbdr.h"

int main(int argc, char **argv)
{
    pbdr_context *ctx = NULL;
    if (pbdr_context_create(NULL, &ctx) != PBDR_OK || distributed_init(ctx, &argc, &argv) != PBDR_OK) {
        fprintf(stderr, "bench-allreduce: cannot start MPI\n");
        return 1;
    }
    int rank = distributed_rank(), size = distributed_size();
    size_t chunk = argc > 1 ? (size_t)atoll(argv[1]) : 0;
    const size_t largest = (size_t)256 * 256 * 256;
    float *buf = calloc(largest, sizeof *buf);
    double *times = malloc(64 * sizeof *times);
    if (!buf || !times)
        return 1;
    if (rank == 0)
        printf("processes,bytes,repeats,min_seconds,median_seconds,bus_gbytes_per_second\n");
    for (size_t n = 1; n <= largest; n *= 4) {
        int repeats = n >= ((size_t)1 << 22) ? 12 : 40;
        for (int r = -2; r < repeats; r++) {
            distributed_barrier();
            double t0 = now_seconds();
            if (distributed_sum_floats_chunked(ctx, buf, n, chunk) != PBDR_OK) {
                fprintf(stderr, "bench-allreduce: %s\n", pbdr_last_error(ctx));
                return 1;
            }
            double t = now_seconds() - t0;
            /* The slowest process decides when the sum is complete everywhere. */
            double worst[1] = {t};
            for (int k = 0; k < size; k++) {
                double mine[1] = {rank == k ? t : 0};
                distributed_sum_doubles(ctx, mine, 1);
                worst[0] = mine[0] > worst[0] ? mine[0] : worst[0];
            }
            if (r >= 0)
                times[r] = worst[0];
        }
        double lo = minimum(times, repeats), med = median(times, repeats);
        double bytes = (double)n * sizeof(float);
        if (rank == 0)
            printf("%d,%.0f,%d,%.3e,%.3e,%.3f\n", size, bytes, repeats, lo, med,
                   size > 1 ? 2.0 * (size - 1) / size * bytes / lo / 1e9 : 0.0);
        fflush(stdout);
    }
    free(buf);
    free(times);
    pbdr_status st = distributed_finalize(ctx);
    if (st != PBDR_OK)
        fprintf(stderr, "bench-allreduce: %s\n", pbdr_last_error(ctx));
    pbdr_context_release(ctx);
    return 0;
}

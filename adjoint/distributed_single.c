/* The processes of a distributed optimisation in a build without MPI: this
 * process alone, rank 0 of 1 (see distributed.h). */
#include "distributed.h"

int distributed_available(void) { return 0; }

pbdr_status distributed_init(pbdr_context *ctx, int *argc, char ***argv)
{
    (void)ctx, (void)argc, (void)argv;
    return PBDR_OK;
}

pbdr_status distributed_finalize(pbdr_context *ctx)
{
    (void)ctx;
    return PBDR_OK;
}

int distributed_active(void) { return 0; }
int distributed_rank(void) { return 0; }
int distributed_size(void) { return 1; }
int distributed_local_size(void) { return 1; }

pbdr_status distributed_sum_floats_chunked(pbdr_context *ctx, float *data, size_t n, size_t chunk)
{
    (void)ctx, (void)data, (void)n, (void)chunk;
    return PBDR_OK;
}

pbdr_status distributed_sum_floats(pbdr_context *ctx, float *data, size_t n)
{
    (void)ctx, (void)data, (void)n;
    return PBDR_OK;
}

pbdr_status distributed_sum_doubles(pbdr_context *ctx, double *data, size_t n)
{
    (void)ctx, (void)data, (void)n;
    return PBDR_OK;
}

pbdr_status distributed_agree(pbdr_context *ctx, pbdr_status st)
{
    (void)ctx;
    return st;
}

pbdr_status distributed_check_same(pbdr_context *ctx, uint64_t value, const char *what)
{
    (void)ctx, (void)value, (void)what;
    return PBDR_OK;
}

void distributed_barrier(void) {}

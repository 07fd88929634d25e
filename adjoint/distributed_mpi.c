/* The processes of a distributed optimisation over MPI (see distributed.h).
 * Everything goes through MPI_COMM_WORLD from the calling (main) thread. */
#include "distributed.h"

#include <mpi.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

/* Whether distributed_init called MPI_Init (and so distributed_finalize owes
 * the MPI_Finalize): per process, like MPI's own state. */
static int initialised_here;

int distributed_available(void) { return 1; }

/* Set by the launchers: Open MPI's mpirun, PMIx (srun --mpi=pmix, Open MPI
 * 5), PMI-1/2 (MPICH's Hydra, srun --mpi=pmi2). */
static int launched_by_mpi(void)
{
    static const char *const vars[] = {"OMPI_COMM_WORLD_SIZE", "PMIX_RANK", "PMI_RANK", "PMI_SIZE"};
    for (size_t i = 0; i < sizeof vars / sizeof vars[0]; i++)
        if (getenv(vars[i]))
            return 1;
    return 0;
}

static int mpi_active(void)
{
    int init = 0, fin = 0;
    MPI_Initialized(&init);
    MPI_Finalized(&fin);
    return init && !fin;
}

int distributed_active(void) { return mpi_active(); }

static pbdr_status mpi_failed(pbdr_context *ctx, const char *call, int code)
{
    char text[MPI_MAX_ERROR_STRING];
    int len = 0;
    if (MPI_Error_string(code, text, &len) != MPI_SUCCESS)
        snprintf(text, sizeof text, "error %d", code);
    return pbdr_fail(ctx, PBDR_ERROR_INTERNAL, "%s failed: %s", call, text);
}

pbdr_status distributed_init(pbdr_context *ctx, int *argc, char ***argv)
{
    if (mpi_active() || !launched_by_mpi())
        return PBDR_OK;
    /* Worker threads render; only the main thread talks to MPI. */
    int provided = 0;
    int rc = MPI_Init_thread(argc, argv, MPI_THREAD_FUNNELED, &provided);
    if (rc != MPI_SUCCESS)
        return pbdr_fail(ctx, PBDR_ERROR_INTERNAL, "MPI_Init_thread failed (error %d)", rc);
    initialised_here = 1;
    /* Report communication failures as statuses instead of aborting the job
     * (only on a world we initialised: a caller's handler is theirs). */
    MPI_Comm_set_errhandler(MPI_COMM_WORLD, MPI_ERRORS_RETURN);
    return PBDR_OK;
}

pbdr_status distributed_finalize(pbdr_context *ctx)
{
    int rc = initialised_here && mpi_active() ? MPI_Finalize() : MPI_SUCCESS;
    initialised_here = 0;
    return rc == MPI_SUCCESS ? PBDR_OK : mpi_failed(ctx, "MPI_Finalize", rc);
}

int distributed_rank(void)
{
    int r = 0;
    if (mpi_active())
        MPI_Comm_rank(MPI_COMM_WORLD, &r);
    return r;
}

int distributed_size(void)
{
    int n = 1;
    if (mpi_active())
        MPI_Comm_size(MPI_COMM_WORLD, &n);
    return n;
}

int distributed_local_size(void)
{
    if (distributed_size() == 1)
        return 1;
    MPI_Comm local;
    int n = 1;
    if (MPI_Comm_split_type(MPI_COMM_WORLD, MPI_COMM_TYPE_SHARED, 0, MPI_INFO_NULL, &local) == MPI_SUCCESS) {
        MPI_Comm_size(local, &n);
        MPI_Comm_free(&local);
    }
    return n;
}

static pbdr_status sum_chunked(pbdr_context *ctx, void *data, size_t n, size_t chunk, MPI_Datatype type,
                               size_t elem)
{
    if (distributed_size() == 1 || n == 0)
        return PBDR_OK;
    if (chunk == 0 || chunk > DISTRIBUTED_CHUNK)
        chunk = DISTRIBUTED_CHUNK;
    for (size_t at = 0; at < n; at += chunk) {
        size_t len = n - at < chunk ? n - at : chunk;
        int rc = MPI_Allreduce(MPI_IN_PLACE, (char *)data + at * elem, (int)len, type, MPI_SUM, MPI_COMM_WORLD);
        if (rc != MPI_SUCCESS)
            return mpi_failed(ctx, "MPI_Allreduce", rc);
    }
    return PBDR_OK;
}

pbdr_status distributed_sum_floats_chunked(pbdr_context *ctx, float *data, size_t n, size_t chunk)
{
    return sum_chunked(ctx, data, n, chunk, MPI_FLOAT, sizeof(float));
}

pbdr_status distributed_sum_floats(pbdr_context *ctx, float *data, size_t n)
{
    return sum_chunked(ctx, data, n, 0, MPI_FLOAT, sizeof(float));
}

pbdr_status distributed_sum_doubles(pbdr_context *ctx, double *data, size_t n)
{
    return sum_chunked(ctx, data, n, 0, MPI_DOUBLE, sizeof(double));
}

pbdr_status distributed_agree(pbdr_context *ctx, pbdr_status st)
{
    int size = distributed_size();
    if (size == 1)
        return st;
    int rank = distributed_rank();
    /* The lowest failing rank (size when none failed) tells the others its
     * status and message. */
    int mine = st != PBDR_OK ? rank : size, first = size;
    int rc = MPI_Allreduce(&mine, &first, 1, MPI_INT, MPI_MIN, MPI_COMM_WORLD);
    if (rc != MPI_SUCCESS)
        return mpi_failed(ctx, "MPI_Allreduce", rc);
    if (first == size)
        return PBDR_OK;
    struct {
        int status;
        char message[PBDR_ERROR_SIZE];
    } report;
    memset(&report, 0, sizeof report);
    if (rank == first) {
        report.status = (int)st;
        snprintf(report.message, sizeof report.message, "%s", ctx ? pbdr_last_error(ctx) : "");
    }
    if ((rc = MPI_Bcast(&report, (int)sizeof report, MPI_BYTE, first, MPI_COMM_WORLD)) != MPI_SUCCESS)
        return mpi_failed(ctx, "MPI_Bcast", rc);
    pbdr_status agreed = (pbdr_status)report.status;
    if (!report.message[0])
        snprintf(report.message, sizeof report.message, "%s", pbdr_status_string(agreed));
    pbdr_fail(ctx, agreed, "rank %d: %s", first, report.message);
    return agreed;
}

pbdr_status distributed_check_same(pbdr_context *ctx, uint64_t value, const char *what)
{
    if (distributed_size() == 1)
        return PBDR_OK;
    /* max(v) and max(~v) = ~min(v) in one call: equal everywhere iff max == min. */
    uint64_t in[2] = {value, ~value}, out[2];
    int rc = MPI_Allreduce(in, out, 2, MPI_UINT64_T, MPI_MAX, MPI_COMM_WORLD);
    if (rc != MPI_SUCCESS)
        return mpi_failed(ctx, "MPI_Allreduce", rc);
    if (out[0] != ~out[1])
        return pbdr_fail(ctx, PBDR_ERROR_INTERNAL, "%s differ between the %d processes (rank %d has %016llx)", what,
                         distributed_size(), distributed_rank(), (unsigned long long)value);
    return PBDR_OK;
}

void distributed_barrier(void)
{
    if (distributed_size() > 1)
        MPI_Barrier(MPI_COMM_WORLD);
}

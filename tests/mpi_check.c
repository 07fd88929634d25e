/* pbdr-mpi-check: the distributed primitives (adjoint/distributed.h) and the
 * public distributed optimiser step, run by the test distributed_primitives
 * under `mpirun -n 3`. Each rank checks what it received against sums known
 * in closed form; the exit status is 0 only if every check passed on every
 * rank. */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "adjoint/distributed.h"
#include "pbdr.h"

static int failures;

#define EXPECT(cond, ...)                                                  \
    do {                                                                   \
        if (!(cond)) {                                                     \
            fprintf(stderr, "rank %d: %s:%d: ", distributed_rank(), __FILE__, __LINE__); \
            fprintf(stderr, __VA_ARGS__);                                  \
            fputc('\n', stderr);                                           \
            failures++;                                                    \
        }                                                                  \
    } while (0)

/* Sums of small whole numbers are exact in float, whatever the order. */
static void check_sums(pbdr_context *ctx, int rank, int size)
{
    const size_t n = 1000;
    const size_t chunks[] = {1, 7, 999, 1000, 0};
    float *x = malloc(n * sizeof *x);
    for (size_t c = 0; c < sizeof chunks / sizeof chunks[0]; c++) {
        for (size_t i = 0; i < n; i++)
            x[i] = (float)((rank + 1) * (int)(i % 13));
        pbdr_status st = distributed_sum_floats_chunked(ctx, x, n, chunks[c]);
        EXPECT(st == PBDR_OK, "sum with chunk %zu: %s", chunks[c], pbdr_last_error(ctx));
        size_t bad = 0;
        for (size_t i = 0; i < n; i++)
            bad += x[i] != (float)(size * (size + 1) / 2 * (int)(i % 13));
        EXPECT(bad == 0, "chunk %zu: %zu of %zu sums wrong", chunks[c], bad, n);
    }
    double d[3] = {0.5 * rank, 1.0, -2.0 * rank};
    EXPECT(distributed_sum_doubles(ctx, d, 3) == PBDR_OK, "double sum failed");
    double r = size * (size - 1) / 2.0;
    EXPECT(d[0] == 0.5 * r && d[1] == size && d[2] == -2.0 * r, "double sums %g %g %g", d[0], d[1], d[2]);
    free(x);
}

static void check_agree(pbdr_context *ctx, int rank, int size)
{
    EXPECT(distributed_agree(ctx, PBDR_OK) == PBDR_OK, "all ranks succeeded, yet the agreement failed");
    /* The last rank fails alone: everyone learns its status and message. */
    pbdr_status st = rank == size - 1 ? pbdr_fail(ctx, PBDR_ERROR_IO, "disk %d is full", rank) : PBDR_OK;
    st = distributed_agree(ctx, st);
    char want[128];
    snprintf(want, sizeof want, "rank %d: disk %d is full", size - 1, size - 1);
    EXPECT(st == PBDR_ERROR_IO, "agreed status %d, not PBDR_ERROR_IO", (int)st);
    EXPECT(strcmp(pbdr_last_error(ctx), want) == 0, "message '%s', not '%s'", pbdr_last_error(ctx), want);
    /* Two fail: the lowest failing rank's report wins. */
    st = rank >= 1 ? pbdr_fail(ctx, rank == 1 ? PBDR_ERROR_PARSE : PBDR_ERROR_LIMIT, "bad input on %d", rank)
                   : PBDR_OK;
    st = distributed_agree(ctx, st);
    EXPECT(st == PBDR_ERROR_PARSE && strcmp(pbdr_last_error(ctx), "rank 1: bad input on 1") == 0,
           "two failures agreed on %d '%s'", (int)st, pbdr_last_error(ctx));
    EXPECT(distributed_check_same(ctx, 12345, "a constant") == PBDR_OK, "equal values reported as different");
    EXPECT(distributed_check_same(ctx, rank == 1 ? 7 : 12345, "a value") != PBDR_OK,
           "rank 1's different value went unnoticed");
}

/* The public distributed Adam step: each rank holds gradient (rank + 1) * g;
 * the step must equal a one-process step on the summed gradient, bitwise. */
static void check_optimizer(pbdr_context *ctx, int rank, int size)
{
    const char *xml = "<scene version='3.0.0'><bsdf type='diffuse' id='wall'><rgb name='reflectance' "
                      "value='0.5,0.4,0.3'/></bsdf><shape type='rectangle'><ref id='wall'/></shape></scene>";
    pbdr_scene *a = NULL, *b = NULL;
    pbdr_param *pa = NULL, *pb = NULL;
    pbdr_optimizer *oa = NULL, *ob = NULL;
    pbdr_optimizer_options dist, local;
    pbdr_optimizer_options_init(&dist);
    pbdr_optimizer_options_init(&local);
    dist.distributed = 1;
    if (pbdr_scene_load_string(ctx, xml, NULL, NULL, &a) || pbdr_scene_load_string(ctx, xml, NULL, NULL, &b) ||
        pbdr_scene_find_param(ctx, a, "wall.reflectance.value", &pa) ||
        pbdr_scene_find_param(ctx, b, "wall.reflectance.value", &pb) || pbdr_param_enable_grad(ctx, pa) ||
        pbdr_param_enable_grad(ctx, pb) || pbdr_optimizer_create(ctx, &pa, 1, &dist, &oa) ||
        pbdr_optimizer_create(ctx, &pb, 1, &local, &ob)) {
        EXPECT(0, "setting up the optimisers: %s", pbdr_last_error(ctx));
        exit(1);
    }
    static const float g[3] = {0.25f, -1.0f, 0.0625f};
    for (int step = 0; step < 3; step++) {
        for (int c = 0; c < 3; c++) {
            pbdr_param_grad(pa)[c] = (float)(rank + 1) * g[c];
            pbdr_param_grad(pb)[c] = (float)(size * (size + 1) / 2) * g[c];
        }
        EXPECT(pbdr_optimizer_step(ctx, oa) == PBDR_OK && pbdr_optimizer_step(ctx, ob) == PBDR_OK, "step: %s",
               pbdr_last_error(ctx));
        EXPECT(memcmp(pbdr_param_data(pa), pbdr_param_data(pb), 3 * sizeof(float)) == 0,
               "step %d: distributed %.9g %.9g %.9g, one process %.9g %.9g %.9g", step, pbdr_param_data(pa)[0],
               pbdr_param_data(pa)[1], pbdr_param_data(pa)[2], pbdr_param_data(pb)[0], pbdr_param_data(pb)[1],
               pbdr_param_data(pb)[2]);
    }
    pbdr_optimizer_release(oa);
    pbdr_optimizer_release(ob);
    pbdr_scene_release(a);
    pbdr_scene_release(b);
}

int main(int argc, char **argv)
{
    pbdr_context *ctx = NULL;
    int rank = 0, size = 1;
    if (pbdr_context_create(NULL, &ctx) != PBDR_OK ||
        pbdr_distributed_init(ctx, &argc, &argv, &rank, &size) != PBDR_OK) {
        fprintf(stderr, "pbdr-mpi-check: cannot start: %s\n", ctx ? pbdr_last_error(ctx) : "no context");
        return 1;
    }
    if (argc > 1 && size != atoi(argv[1]))
        EXPECT(0, "%d processes, expected %s (was this started by mpirun?)", size, argv[1]);
    check_sums(ctx, rank, size);
    if (size > 1)
        check_agree(ctx, rank, size);
    check_optimizer(ctx, rank, size);
    double total = failures;
    distributed_sum_doubles(ctx, &total, 1);
    if (rank == 0)
        printf("pbdr-mpi-check: %d processes, %.0f failed checks\n", size, total);
    if (pbdr_distributed_finalize(ctx) != PBDR_OK) {
        fprintf(stderr, "pbdr-mpi-check: %s\n", pbdr_last_error(ctx));
        total += 1;
    }
    pbdr_context_release(ctx);
    return total == 0 ? 0 : 1;
}

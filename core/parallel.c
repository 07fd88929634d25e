#include "parallel.h"

#include <pthread.h>
#include <stdatomic.h>
#include <stdlib.h>

typedef struct parallel_job {
    atomic_size_t next;
    size_t count;
    parallel_fn fn;
    void *user;
} parallel_job;

typedef struct parallel_worker {
    parallel_job *job;
    int thread;
} parallel_worker;

static void *parallel_worker_main(void *arg)
{
    parallel_worker *w = arg;
    parallel_job *job = w->job;
    for (;;) {
        size_t item = atomic_fetch_add(&job->next, 1);
        if (item >= job->count)
            break;
        job->fn(job->user, item, w->thread);
    }
    return NULL;
}

pbdr_status parallel_for(pbdr_context *ctx, int threads, size_t count, parallel_fn fn, void *user)
{
    if (threads < 1)
        threads = 1;
    if ((size_t)threads > count)
        threads = count > 0 ? (int)count : 1;
    parallel_job job = {.count = count, .fn = fn, .user = user};
    atomic_init(&job.next, 0);
    parallel_worker *workers = calloc((size_t)threads, sizeof *workers);
    pthread_t *tids = calloc((size_t)threads, sizeof *tids);
    if (!workers || !tids) {
        free(workers);
        free(tids);
        return pbdr_fail(ctx, PBDR_ERROR_OUT_OF_MEMORY, "out of memory starting threads");
    }
    int started = 0;
    for (int t = 1; t < threads; t++) {
        workers[t] = (parallel_worker){&job, t};
        if (pthread_create(&tids[t], NULL, parallel_worker_main, &workers[t]) != 0)
            break;
        started = t;
    }
    /* The calling thread works too; if some threads failed to start, the
     * remaining ones simply take more items. */
    workers[0] = (parallel_worker){&job, 0};
    parallel_worker_main(&workers[0]);
    for (int t = 1; t <= started; t++)
        pthread_join(tids[t], NULL);
    free(workers);
    free(tids);
    return PBDR_OK;
}

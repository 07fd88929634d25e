/* Running programs under mpirun from the tests. */
#include "mpi_util.h"
#include "test.h"

#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <sys/wait.h>
#include <time.h>
#include <unistd.h>

const char *mpi_unavailable(void)
{
    /* The sanitized build (scripts/test's second run) builds only the suite
     * and the CLI, and Open MPI's own start-up allocations would trip LSan:
     * the MPI tests belong to the release run. */
    if (test_sanitized())
        return "MPI tests run in the release build only (scripts/test)";
#ifdef PBDR_MPIRUN
    return access(PBDR_MPIRUN, X_OK) == 0 ? NULL : "mpirun (" PBDR_MPIRUN ") is not executable";
#else
    return "built without MPI (install libopenmpi-dev and openmpi-bin, configure with -Dmpi=enabled; "
           "scripts/bootstrap does both)";
#endif
}

int mpi_run(const char *const *args, const char *log, int timeout_seconds)
{
#ifdef PBDR_MPIRUN
    const char *argv[256];
    int n = 0;
    argv[n++] = PBDR_MPIRUN;
    if (geteuid() == 0)
        argv[n++] = "--allow-run-as-root";
    argv[n++] = "--oversubscribe";
    argv[n++] = "--bind-to";
    argv[n++] = "none";
    for (int i = 0; args[i] && n < 255; i++)
        argv[n++] = args[i];
    argv[n] = NULL;
    pid_t pid = fork();
    if (pid == 0) {
        /* A process group of its own, so a hung job can be killed whole. */
        setpgid(0, 0);
        if (!freopen(log, "w", stdout))
            _exit(126);
        dup2(STDOUT_FILENO, STDERR_FILENO);
        execv(argv[0], (char *const *)argv);
        _exit(127);
    }
    if (pid < 0)
        return -1;
    struct timespec start, now;
    clock_gettime(CLOCK_MONOTONIC, &start);
    for (;;) {
        int status = 0;
        if (waitpid(pid, &status, WNOHANG) == pid)
            return WIFEXITED(status) ? WEXITSTATUS(status) : -1;
        clock_gettime(CLOCK_MONOTONIC, &now);
        if (now.tv_sec - start.tv_sec >= timeout_seconds) {
            kill(-pid, SIGTERM);
            usleep(500000);
            kill(-pid, SIGKILL);
            waitpid(pid, &status, 0);
            return -2;
        }
        usleep(20000);
    }
#else
    (void)args, (void)log, (void)timeout_seconds;
    return -1;
#endif
}

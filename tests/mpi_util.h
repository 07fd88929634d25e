/* Running programs under mpirun from the tests (builds with MPI only). */
#ifndef PBDR_TESTS_MPI_UTIL_H
#define PBDR_TESTS_MPI_UTIL_H

/* NULL when the tests can start MPI jobs, else why not (for test_skip). */
const char *mpi_unavailable(void);

/* Runs mpirun with `args` (NULL-terminated: "-n", "3", program, ... and
 * more app contexts after ":"), after the options a test machine needs:
 * oversubscription (3 ranks on 2 cores), no core binding (a rank may run
 * threads) and, as root (containers, CI), --allow-run-as-root. stdout and
 * stderr go to `log`. Returns the exit status, or -2 if the job did not
 * finish within timeout_seconds (it is then killed): a hang fails the test
 * instead of the suite. */
int mpi_run(const char *const *args, const char *log, int timeout_seconds);

#endif

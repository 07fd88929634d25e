/* Helpers shared by the benchmark programs. */
#ifndef PBDR_BENCH_UTIL_H
#define PBDR_BENCH_UTIL_H

#include <stddef.h>
#include <stdio.h>

/* Monotonic wall-clock seconds. */
double now_seconds(void);

/* Median and minimum of n values (v is not modified). */
double median(const double *v, int n);
double minimum(const double *v, int n);

/* This process's peak resident memory so far, in MB. */
double peak_rss_mb(void);

/* The short git commit of the working directory ("unknown" outside a checkout). */
void git_commit(char *out, size_t size);

/* The CPU model name, with commas and quotes replaced (CSV-safe). */
void cpu_model(char *out, size_t size);

/* Writes s as a quoted CSV field. */
void csv_quoted(FILE *f, const char *s);

#endif

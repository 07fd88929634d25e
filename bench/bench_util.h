/* Helpers shared by the benchmark programs. */
#ifndef PBDR_BENCH_UTIL_H
#define PBDR_BENCH_UTIL_H

#include <stddef.h>
#include <stdint.h>
#include <stdio.h>

/* Monotonic wall-clock seconds. */
double now_seconds(void);

/* Median and minimum of n values (v is not modified). */
double median(const double *v, int n);
double minimum(const double *v, int n);

/* This process's peak resident memory so far, in MB. */
double peak_rss_mb(void);

/* The short git commit of the working directory, with "-dirty" appended
 * when tracked files differ from it ("unknown" outside a checkout). */
void git_commit(char *out, size_t size);

/* The CPU model name, with commas and quotes replaced (CSV-safe). */
void cpu_model(char *out, size_t size);

/* Writes s as a quoted CSV field. */
void csv_quoted(FILE *f, const char *s);

/* The command line as one string, arguments separated by spaces (truncated to size). */
void command_line(int argc, char **argv, char *out, size_t size);

/* 64-bit FNV-1a hash of n bytes, continuing from h (start with FNV_OFFSET). */
#define FNV_OFFSET 0xcbf29ce484222325ull
uint64_t fnv1a(const void *data, size_t n, uint64_t h);

/* Hashes a file's bytes into *h (continuing from its value); 0 if it cannot be read. */
int fnv1a_file(const char *path, uint64_t *h);

#endif

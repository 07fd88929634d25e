/* Curve files of Mitsuba 3's linearcurve and bsplinecurve shapes: text, one
 * control point "x y z radius" per line, curves separated by blank lines. */
#ifndef PBDR_CORE_CURVE_IO_H
#define PBDR_CORE_CURVE_IO_H

#include <stddef.h>

#include "context.h"

/* Largest number of control points accepted (checked as the file is read). */
#define CURVE_MAX_POINTS ((size_t)1 << 28)

typedef struct curve_data {
    size_t point_count;
    float *points;        /* 4 * point_count: x, y, z, radius as the file gives them */
    size_t curve_count;
    size_t *curve_first;  /* curve_count + 1 entries: curve k is points [curve_first[k], curve_first[k + 1]) */
} curve_data;

/* Reads a curve file as Mitsuba's curve plugins do: leading spaces, tabs
 * and carriage returns are skipped, a line with nothing else ends the
 * current curve, any other line is a control point. Numbers are read in the
 * "C" locale whatever the host's. Stricter than Mitsuba where Mitsuba would
 * go on with data it cannot mean: every error is "PATH:LINE: message" for
 * a line that is not four finite numbers (text after the fourth included),
 * a negative radius, a curve of fewer than min_points points (linear 2,
 * B-spline 4; the line of its first point), a file with no point at all,
 * or more than CURVE_MAX_POINTS points. */
pbdr_status curve_load_text(pbdr_context *ctx, const char *path, size_t min_points, curve_data *out);

void curve_data_free(curve_data *cd);

#endif

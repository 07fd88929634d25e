/* Curve files (see curve_io.h): read line by line, so that memory holds the
 * control points only, however large the file. */
#ifndef _GNU_SOURCE
#define _GNU_SOURCE /* strtod_l, getline */
#endif
#include <errno.h>
#include <locale.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "curve_io.h"

typedef struct curve_reader {
    pbdr_context *ctx;
    const char *path;
    curve_data *cd;
    size_t point_cap, curve_cap;
    size_t curve_line; /* the line of the current curve's first point (0: between curves) */
    size_t min_points;
} curve_reader;

static int grow(void **arr, size_t *cap, size_t need, size_t elem)
{
    if (need <= *cap)
        return 1;
    size_t ncap = *cap ? 2 * *cap : 256;
    while (ncap < need)
        ncap *= 2;
    void *p = realloc(*arr, ncap * elem);
    if (!p)
        return 0;
    *arr = p;
    *cap = ncap;
    return 1;
}

/* Closes the current curve (if one is open), checking its length. */
static pbdr_status finish_curve(curve_reader *r)
{
    if (!r->curve_line)
        return PBDR_OK;
    curve_data *cd = r->cd;
    size_t n = cd->point_count - cd->curve_first[cd->curve_count];
    if (n < r->min_points)
        return pbdr_fail(r->ctx, PBDR_ERROR_PARSE, "%s:%zu: a curve of %zu control point%s (this shape needs at "
                         "least %zu per curve)", r->path, r->curve_line, n, n == 1 ? "" : "s", r->min_points);
    cd->curve_count++;
    r->curve_line = 0;
    return PBDR_OK;
}

static pbdr_status read_point(curve_reader *r, char *s, size_t line, locale_t c_locale)
{
    curve_data *cd = r->cd;
    float v[4];
    for (int i = 0; i < 4; i++) {
        char *end;
        double x = strtod_l(s, &end, c_locale);
        if (end == s)
            return pbdr_fail(r->ctx, PBDR_ERROR_PARSE, "%s:%zu: expected a control point 'x y z radius' (%s)",
                             r->path, line, i < 3 ? "fewer than four numbers" : "no radius");
        s = end;
        v[i] = (float)x;
        if (!isfinite(v[i]))
            return pbdr_fail(r->ctx, PBDR_ERROR_NUMERIC, "%s:%zu: non-finite %s", r->path, line,
                             i < 3 ? "control point position" : "radius");
    }
    s += strspn(s, " \t\r\n");
    if (*s) {
        int len = (int)strcspn(s, "\r\n");
        return pbdr_fail(r->ctx, PBDR_ERROR_PARSE, "%s:%zu: text after the control point 'x y z radius': '%.*s'",
                         r->path, line, len < 40 ? len : 40, s);
    }
    if (v[3] < 0.f)
        return pbdr_fail(r->ctx, PBDR_ERROR_PARSE, "%s:%zu: negative radius %g", r->path, line, (double)v[3]);
    if (cd->point_count >= CURVE_MAX_POINTS)
        return pbdr_fail(r->ctx, PBDR_ERROR_LIMIT, "%s:%zu: more than %zu control points", r->path, line,
                         CURVE_MAX_POINTS);
    if (!r->curve_line) {
        /* curve_first keeps one slot beyond the curves for the end mark */
        if (!grow((void **)&cd->curve_first, &r->curve_cap, cd->curve_count + 2, sizeof *cd->curve_first))
            return pbdr_fail(r->ctx, PBDR_ERROR_OUT_OF_MEMORY, "%s: out of memory", r->path);
        cd->curve_first[cd->curve_count] = cd->point_count;
        r->curve_line = line;
    }
    if (!grow((void **)&cd->points, &r->point_cap, 4 * (cd->point_count + 1), sizeof *cd->points))
        return pbdr_fail(r->ctx, PBDR_ERROR_OUT_OF_MEMORY, "%s: out of memory", r->path);
    memcpy(cd->points + 4 * cd->point_count++, v, sizeof v);
    return PBDR_OK;
}

pbdr_status curve_load_text(pbdr_context *ctx, const char *path, size_t min_points, curve_data *out)
{
    memset(out, 0, sizeof *out);
    FILE *f = fopen(path, "rb");
    if (!f)
        return pbdr_fail(ctx, PBDR_ERROR_IO, "%s: cannot open file: %s", path, strerror(errno));
    locale_t c_locale = newlocale(LC_NUMERIC_MASK, "C", (locale_t)0);
    if (c_locale == (locale_t)0) {
        fclose(f);
        return pbdr_fail(ctx, PBDR_ERROR_OUT_OF_MEMORY, "%s: cannot create the C locale", path);
    }
    curve_reader r = {ctx, path, out, 0, 0, 0, min_points};
    pbdr_status st = PBDR_OK;
    char *buf = NULL;
    size_t cap = 0, line = 0;
    ssize_t len;
    errno = 0;
    while (st == PBDR_OK && (len = getline(&buf, &cap, f)) >= 0) {
        line++;
        if (memchr(buf, '\0', (size_t)len))
            st = pbdr_fail(ctx, PBDR_ERROR_PARSE, "%s:%zu: a NUL byte (not a text curve file)", path, line);
        else if (buf[strspn(buf, " \t\r\n")] == '\0')
            st = finish_curve(&r);
        else
            st = read_point(&r, buf, line, c_locale);
    }
    if (st == PBDR_OK && ferror(f))
        st = pbdr_fail(ctx, PBDR_ERROR_IO, "%s: read error: %s", path, strerror(errno ? errno : EIO));
    if (st == PBDR_OK)
        st = finish_curve(&r);
    if (st == PBDR_OK && out->point_count == 0)
        st = pbdr_fail(ctx, PBDR_ERROR_PARSE, "%s: no control points (an empty curve file)", path);
    if (st == PBDR_OK)
        out->curve_first[out->curve_count] = out->point_count;
    free(buf);
    freelocale(c_locale);
    fclose(f);
    if (st != PBDR_OK)
        curve_data_free(out);
    return st;
}

void curve_data_free(curve_data *cd)
{
    free(cd->points);
    free(cd->curve_first);
    memset(cd, 0, sizeof *cd);
}

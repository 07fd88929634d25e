/* Triangle mesh files: Wavefront OBJ (with Mitsuba 3's semantics) and
 * Stanford PLY (ascii, binary little / big endian). Files are read whole into
 * memory and parsed in place; numbers are parsed by hand (locale-independent,
 * no sscanf), so a million-triangle file loads in a fraction of a second. */
#include "mesh_io.h"

#include <math.h>
#include <stdarg.h>
#include <stdbool.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fileio.h"
#include "image.h"

/* Meshes are read whole; this bounds the buffer. A 2^28-vertex binary PLY with
 * every attribute is about 12 GiB, so the bound does not cut MESH_MAX_* short. */
#define MESH_MAX_FILE_BYTES (sizeof(size_t) >= 8 ? (size_t)1 << 36 : (size_t)1 << 30)

/* ------------------------------------------------------------ growable arrays */

typedef struct float_array { float *data; size_t count, cap; } float_array;
typedef struct u32_array { uint32_t *data; size_t count, cap; } u32_array;

/* Smallest power-of-two capacity >= need (from at least 256), or 0 on overflow. */
static size_t grown_capacity(size_t cap, size_t need, size_t elem_size)
{
    size_t n = cap ? cap : 256;
    while (n < need) {
        if (n > SIZE_MAX / 2)
            return 0;
        n *= 2;
    }
    return n > SIZE_MAX / elem_size ? 0 : n;
}

static bool float_array_reserve(float_array *a, size_t extra)
{
    if (a->count + extra <= a->cap)
        return true;
    size_t n = grown_capacity(a->cap, a->count + extra, sizeof *a->data);
    float *p = n ? realloc(a->data, n * sizeof *p) : NULL;
    if (!p)
        return false;
    a->data = p;
    a->cap = n;
    return true;
}

static bool u32_array_reserve(u32_array *a, size_t extra)
{
    if (a->count + extra <= a->cap)
        return true;
    size_t n = grown_capacity(a->cap, a->count + extra, sizeof *a->data);
    uint32_t *p = n ? realloc(a->data, n * sizeof *p) : NULL;
    if (!p)
        return false;
    a->data = p;
    a->cap = n;
    return true;
}

/* --------------------------------------------------------------- number text */

static bool is_blank(char c)
{
    return c == ' ' || c == '\t' || c == '\r' || c == '\f' || c == '\v';
}

static const char *skip_blanks(const char *p, const char *end)
{
    while (p < end && is_blank(*p))
        p++;
    return p;
}

static bool is_digit(char c)
{
    return c >= '0' && c <= '9';
}

/* Case-insensitive match of the lower-case word w at p. */
static bool match_word(const char *p, const char *end, const char *w)
{
    for (; *w; w++, p++)
        if (p >= end || (*p | 0x20) != *w)
            return false;
    return true;
}

/* Decimal float ("-1.5e3", "inf", "nan"), independent of the C locale. Returns
 * the first character after the number, or NULL when there is none at p.
 * Mantissas beyond 19 digits lose digits that a float cannot hold anyway. */
static const char *parse_double(const char *p, const char *end, double *out)
{
    static const double pow10[] = {1e0,  1e1,  1e2,  1e3,  1e4,  1e5,  1e6,  1e7,
                                   1e8,  1e9,  1e10, 1e11, 1e12, 1e13, 1e14, 1e15,
                                   1e16, 1e17, 1e18, 1e19, 1e20, 1e21, 1e22};
    bool negative = false;
    if (p < end && (*p == '+' || *p == '-'))
        negative = *p++ == '-';
    uint64_t mantissa = 0;
    int exponent = 0;
    bool any_digit = false;
    for (; p < end && is_digit(*p); p++) {
        any_digit = true;
        if (mantissa < 1000000000000000000ull)
            mantissa = mantissa * 10 + (uint64_t)(*p - '0');
        else
            exponent++;
    }
    if (p < end && *p == '.') {
        p++;
        for (; p < end && is_digit(*p); p++) {
            any_digit = true;
            if (mantissa < 1000000000000000000ull) {
                mantissa = mantissa * 10 + (uint64_t)(*p - '0');
                exponent--;
            }
        }
    }
    if (!any_digit) {
        double special;
        if (match_word(p, end, "infinity")) {
            p += 8;
            special = INFINITY;
        } else if (match_word(p, end, "inf")) {
            p += 3;
            special = INFINITY;
        } else if (match_word(p, end, "nan")) {
            p += 3;
            special = NAN;
        } else {
            return NULL;
        }
        *out = negative ? -special : special;
        return p;
    }
    if (p < end && (*p == 'e' || *p == 'E')) {
        const char *q = p + 1;
        bool exp_negative = false;
        if (q < end && (*q == '+' || *q == '-'))
            exp_negative = *q++ == '-';
        if (q < end && is_digit(*q)) {
            int e = 0;
            for (; q < end && is_digit(*q); q++)
                if (e < 100000)
                    e = e * 10 + (*q - '0');
            exponent += exp_negative ? -e : e;
            p = q;
        }
    }
    double value = (double)mantissa;
    if (mantissa == 0)
        value = 0.0;
    else if (exponent >= 0 && exponent <= 22)
        value *= pow10[exponent];
    else if (exponent < 0 && exponent >= -22)
        value /= pow10[-exponent];
    else
        value *= pow(10.0, exponent);
    *out = negative ? -value : value;
    return p;
}

/* Decimal integer with optional sign; saturates at +-INT64_MAX (which every
 * range check then rejects). Returns the end of the number or NULL. */
static const char *parse_integer(const char *p, const char *end, int64_t *out)
{
    bool negative = false;
    if (p < end && (*p == '+' || *p == '-'))
        negative = *p++ == '-';
    if (p >= end || !is_digit(*p))
        return NULL;
    int64_t value = 0;
    for (; p < end && is_digit(*p); p++) {
        int d = *p - '0';
        value = value > (INT64_MAX - d) / 10 ? INT64_MAX : value * 10 + d;
    }
    *out = negative ? -value : value;
    return p;
}

/* ----------------------------------------------------------------------- OBJ */

/* A (position, texcoord + 1, normal + 1) triple names one output vertex; 0 in
 * the last two means "absent". keys holds the triples in order of first use
 * and table maps them to their index (stored + 1, 0 = empty slot). */
typedef struct obj_parser {
    pbdr_context *ctx;
    const char *path;
    size_t line;
    float_array v, vt, vn;
    u32_array keys;
    uint32_t *table;
    size_t table_cap; /* power of two */
    u32_array triangles;
    bool any_uv, any_normal, missing_normal;
} obj_parser;

static pbdr_status obj_fail(obj_parser *op, pbdr_status st, const char *fmt, ...)
    __attribute__((format(printf, 3, 4)));

static pbdr_status obj_fail(obj_parser *op, pbdr_status st, const char *fmt, ...)
{
    char msg[1024];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(msg, sizeof msg, fmt, ap);
    va_end(ap);
    return pbdr_fail(op->ctx, st, "%s:%zu: %s", op->path, op->line, msg);
}

static size_t obj_key_slot(const obj_parser *op, uint32_t v, uint32_t t, uint32_t n)
{
    uint64_t h = v * 0x9E3779B97F4A7C15ull ^ t * 0xC2B2AE3D27D4EB4Full ^ n * 0x165667B19E3779F9ull;
    h ^= h >> 31;
    h *= 0xBF58476D1CE4E5B9ull;
    h ^= h >> 29;
    return (size_t)h & (op->table_cap - 1);
}

/* Doubles the table and re-inserts every key (the keys array is the truth). */
static bool obj_table_grow(obj_parser *op)
{
    size_t cap = op->table_cap ? op->table_cap * 2 : 4096;
    uint32_t *table = calloc(cap, sizeof *table);
    if (!table)
        return false;
    free(op->table);
    op->table = table;
    op->table_cap = cap;
    size_t count = op->keys.count / 3;
    for (size_t id = 0; id < count; id++) {
        const uint32_t *k = op->keys.data + 3 * id;
        size_t i = obj_key_slot(op, k[0], k[1], k[2]);
        while (table[i])
            i = (i + 1) & (cap - 1);
        table[i] = (uint32_t)id + 1;
    }
    return true;
}

static pbdr_status obj_vertex_id(obj_parser *op, uint32_t v, uint32_t t, uint32_t n, uint32_t *id)
{
    size_t count = op->keys.count / 3;
    if ((count + 1) * 2 > op->table_cap && !obj_table_grow(op))
        return obj_fail(op, PBDR_ERROR_OUT_OF_MEMORY, "out of memory");
    size_t mask = op->table_cap - 1, i = obj_key_slot(op, v, t, n);
    for (uint32_t e; (e = op->table[i]) != 0; i = (i + 1) & mask) {
        const uint32_t *k = op->keys.data + 3 * (size_t)(e - 1);
        if (k[0] == v && k[1] == t && k[2] == n) {
            *id = e - 1;
            return PBDR_OK;
        }
    }
    if (count >= MESH_MAX_VERTICES)
        return obj_fail(op, PBDR_ERROR_LIMIT, "more than %zu distinct vertices", MESH_MAX_VERTICES);
    if (!u32_array_reserve(&op->keys, 3))
        return obj_fail(op, PBDR_ERROR_OUT_OF_MEMORY, "out of memory");
    uint32_t *k = op->keys.data + op->keys.count;
    k[0] = v;
    k[1] = t;
    k[2] = n;
    op->keys.count += 3;
    op->table[i] = (uint32_t)count + 1;
    *id = (uint32_t)count;
    return PBDR_OK;
}

/* The OBJ parsers run on the whole buffer and stop at the line's '\n', so
 * that lines are scanned once. */
static bool at_line_end(const char *p, const char *end)
{
    return p >= end || *p == '\n';
}

/* Reads `want` floats (and up to `optional` more, defaulting to 0) from a v,
 * vt or vn line; any further numbers (w, vertex colours) are ignored. */
static pbdr_status obj_parse_floats(obj_parser *op, const char **cursor, const char *end, const char *what,
                                    int want, int optional, float_array *dst)
{
    const char *p = *cursor;
    float value[4] = {0, 0, 0, 0};
    for (int i = 0; i < want + optional; i++) {
        p = skip_blanks(p, end);
        if (at_line_end(p, end) && i >= want)
            break;
        double d;
        const char *q = at_line_end(p, end) ? NULL : parse_double(p, end, &d);
        if (!q || !(at_line_end(q, end) || is_blank(*q)))
            return obj_fail(op, PBDR_ERROR_PARSE, "expected %d numbers after '%s'", want, what);
        value[i] = (float)d;
        if (!isfinite(value[i]))
            return obj_fail(op, PBDR_ERROR_NUMERIC, "non-finite value in '%s' line", what);
        p = q;
    }
    *cursor = p;
    size_t dim = (size_t)(want + optional);
    if (dst->count / dim >= MESH_MAX_VERTICES)
        return obj_fail(op, PBDR_ERROR_LIMIT, "more than %zu '%s' entries", MESH_MAX_VERTICES, what);
    if (!float_array_reserve(dst, dim))
        return obj_fail(op, PBDR_ERROR_OUT_OF_MEMORY, "out of memory");
    memcpy(dst->data + dst->count, value, dim * sizeof *value);
    dst->count += dim;
    return PBDR_OK;
}

/* Maps a 1-based (or negative, relative to the end so far) OBJ index to 0-based. */
static pbdr_status obj_resolve_index(obj_parser *op, int64_t index, size_t count, const char *what,
                                     const char *plural, uint32_t *out)
{
    if (index == 0)
        return obj_fail(op, PBDR_ERROR_PARSE, "face %s index 0 is invalid (OBJ indices start at 1)", what);
    if (index > 0 && (uint64_t)index <= count)
        *out = (uint32_t)(index - 1);
    else if (index < 0 && (uint64_t)-index <= count)
        *out = (uint32_t)(count - (uint64_t)-index);
    else
        return obj_fail(op, PBDR_ERROR_PARSE, "face %s index %lld out of range (%zu %s)", what,
                        (long long)index, count, count == 1 ? what : plural);
    return PBDR_OK;
}

/* "f a b c ..." with corners v, v/t, v//n or v/t/n; the polygon is fanned into
 * (0, i, i+1) triangles as Mitsuba does. Indices are checked against the
 * entries read so far, which also resolves negative (relative) indices. */
static pbdr_status obj_parse_face(obj_parser *op, const char **cursor, const char *end)
{
    const char *p = *cursor;
    size_t corners = 0;
    uint32_t first = 0, previous = 0;
    for (;;) {
        p = skip_blanks(p, end);
        if (at_line_end(p, end))
            break;
        const char *start = p;
        int64_t index[3] = {0, 0, 0};
        bool has_t = false, has_n = false;
        const char *q = parse_integer(p, end, &index[0]);
        if (q && q < end && *q == '/') {
            q++;
            if (q < end && *q != '/') {
                q = parse_integer(q, end, &index[1]);
                has_t = true;
            }
            if (q && q < end && *q == '/') {
                q = parse_integer(q + 1, end, &index[2]);
                has_n = true;
            }
        }
        if (!q || !(at_line_end(q, end) || is_blank(*q))) {
            const char *e = start;
            while (!at_line_end(e, end) && !is_blank(*e) && e - start < 40)
                e++;
            return obj_fail(op, PBDR_ERROR_PARSE, "malformed face corner '%.*s'", (int)(e - start), start);
        }
        p = q;
        uint32_t v = 0, t = 0, n = 0;
        pbdr_status st = obj_resolve_index(op, index[0], op->v.count / 3, "vertex", "vertices", &v);
        if (st == PBDR_OK && has_t) {
            st = obj_resolve_index(op, index[1], op->vt.count / 2, "texture coordinate",
                                   "texture coordinates", &t);
            t++;
        }
        if (st == PBDR_OK && has_n) {
            st = obj_resolve_index(op, index[2], op->vn.count / 3, "normal", "normals", &n);
            n++;
        }
        if (st != PBDR_OK)
            return st;
        op->any_uv |= has_t;
        op->any_normal |= has_n;
        op->missing_normal |= !has_n;
        uint32_t id = 0;
        if ((st = obj_vertex_id(op, v, t, n, &id)) != PBDR_OK)
            return st;
        if (corners == 0) {
            first = id;
        } else if (corners >= 2) {
            if (op->triangles.count / 3 >= MESH_MAX_FACES)
                return obj_fail(op, PBDR_ERROR_LIMIT, "more than %zu triangles", MESH_MAX_FACES);
            if (!u32_array_reserve(&op->triangles, 3))
                return obj_fail(op, PBDR_ERROR_OUT_OF_MEMORY, "out of memory");
            uint32_t *tri = op->triangles.data + op->triangles.count;
            tri[0] = first;
            tri[1] = previous;
            tri[2] = id;
            op->triangles.count += 3;
        }
        previous = id;
        corners++;
    }
    if (corners < 3)
        return obj_fail(op, PBDR_ERROR_PARSE, "face with %zu vertices (at least 3 needed)", corners);
    *cursor = p;
    return PBDR_OK;
}

static pbdr_status obj_parse(obj_parser *op, const char *text, size_t size)
{
    const char *p = text, *end = text + size;
    while (p < end) {
        op->line++;
        p = skip_blanks(p, end);
        const char *word = p;
        while (!at_line_end(p, end) && !is_blank(*p))
            p++;
        size_t len = (size_t)(p - word);
        pbdr_status st = PBDR_OK;
        if (len == 1 && word[0] == 'v')
            st = obj_parse_floats(op, &p, end, "v", 3, 0, &op->v);
        else if (len == 2 && word[0] == 'v' && word[1] == 't')
            st = obj_parse_floats(op, &p, end, "vt", 1, 1, &op->vt);
        else if (len == 2 && word[0] == 'v' && word[1] == 'n')
            st = obj_parse_floats(op, &p, end, "vn", 3, 0, &op->vn);
        else if (len == 1 && word[0] == 'f')
            st = obj_parse_face(op, &p, end);
        /* Everything else (comments, o, g, s, usemtl, mtllib, l, p, unknown
         * keywords) is ignored, as by Mitsuba. */
        if (st != PBDR_OK)
            return st;
        const char *newline = memchr(p, '\n', (size_t)(end - p));
        p = newline ? newline + 1 : end;
    }
    return PBDR_OK;
}

/* Gathers the per-key attributes into mesh arrays. Normals are kept only when
 * every corner of every face names one: Mitsuba would otherwise leave the
 * missing ones undefined, and without normals the renderer recomputes smooth
 * ones for the whole mesh. Texture coordinates are kept when any corner names
 * one; corners without are given (0, 0). */
static pbdr_status obj_build_mesh(obj_parser *op, mesh_data *out)
{
    size_t vc = op->keys.count / 3;
    bool with_normals = op->any_normal && !op->missing_normal;
    out->positions = malloc(vc * 3 * sizeof(float));
    out->normals = with_normals ? malloc(vc * 3 * sizeof(float)) : NULL;
    out->uvs = op->any_uv ? malloc(vc * 2 * sizeof(float)) : NULL;
    if (!out->positions || (with_normals && !out->normals) || (op->any_uv && !out->uvs))
        return pbdr_fail(op->ctx, PBDR_ERROR_OUT_OF_MEMORY, "%s: out of memory", op->path);
    for (size_t i = 0; i < vc; i++) {
        const uint32_t *k = op->keys.data + 3 * i;
        memcpy(out->positions + 3 * i, op->v.data + 3 * (size_t)k[0], 3 * sizeof(float));
        if (with_normals)
            memcpy(out->normals + 3 * i, op->vn.data + 3 * (size_t)(k[2] - 1), 3 * sizeof(float));
        if (out->uvs) {
            float *uv = out->uvs + 2 * i;
            if (k[1]) {
                /* As stored: the obj plugin's flip_tex_coords is the scene builder's. */
                uv[0] = op->vt.data[2 * (size_t)(k[1] - 1)];
                uv[1] = op->vt.data[2 * (size_t)(k[1] - 1) + 1];
            } else {
                uv[0] = uv[1] = 0.0f;
            }
        }
    }
    out->vertex_count = vc;
    out->face_count = op->triangles.count / 3;
    out->indices = op->triangles.data;
    op->triangles.data = NULL;
    return PBDR_OK;
}

pbdr_status mesh_load_obj(pbdr_context *ctx, const char *path, mesh_data *out)
{
    if (!path || !out)
        return pbdr_fail(ctx, PBDR_ERROR_INVALID_ARGUMENT, "mesh_load_obj: NULL argument");
    memset(out, 0, sizeof *out);
    char *text;
    size_t size;
    pbdr_status st = file_read_all(ctx, path, MESH_MAX_FILE_BYTES, &text, &size);
    if (st != PBDR_OK)
        return st;
    obj_parser op = {.ctx = ctx, .path = path};
    st = obj_parse(&op, text, size);
    if (st == PBDR_OK && op.triangles.count == 0)
        st = pbdr_fail(ctx, PBDR_ERROR_PARSE, "%s: no faces (%zu lines)", path, op.line);
    if (st == PBDR_OK)
        st = obj_build_mesh(&op, out);
    free(text);
    free(op.v.data);
    free(op.vt.data);
    free(op.vn.data);
    free(op.keys.data);
    free(op.table);
    free(op.triangles.data);
    if (st != PBDR_OK)
        mesh_data_free(out);
    return st;
}

/* ----------------------------------------------------------------------- PLY */

typedef enum ply_type {
    PLY_INT8, PLY_UINT8, PLY_INT16, PLY_UINT16, PLY_INT32, PLY_UINT32, PLY_FLOAT32, PLY_FLOAT64
} ply_type;

static const size_t ply_type_size[] = {1, 1, 2, 2, 4, 4, 4, 8};

static const struct { const char *name; ply_type type; } ply_type_names[] = {
    {"char", PLY_INT8},     {"int8", PLY_INT8},       {"uchar", PLY_UINT8},    {"uint8", PLY_UINT8},
    {"short", PLY_INT16},   {"int16", PLY_INT16},     {"ushort", PLY_UINT16},  {"uint16", PLY_UINT16},
    {"int", PLY_INT32},     {"int32", PLY_INT32},     {"uint", PLY_UINT32},    {"uint32", PLY_UINT32},
    {"float", PLY_FLOAT32}, {"float32", PLY_FLOAT32}, {"double", PLY_FLOAT64}, {"float64", PLY_FLOAT64},
};

typedef enum ply_format { PLY_ASCII, PLY_BINARY_LE, PLY_BINARY_BE } ply_format;

/* Where a vertex property lands in a record's values (vertex_slot). */
enum {
    SLOT_X, SLOT_Y, SLOT_Z, SLOT_NX, SLOT_NY, SLOT_NZ, SLOT_U, SLOT_V, SLOT_R, SLOT_G, SLOT_B,
    SLOT_COUNT, SLOT_NONE = -1
};

typedef struct ply_property {
    const char *name; /* points into the file buffer; not NUL-terminated */
    size_t name_len;
    bool is_list;
    ply_type count_type; /* lists only */
    ply_type type;       /* the value type, or the list's item type */
    int slot;            /* vertex element: SLOT_* */
    int attr, channel;   /* the mesh attribute this property feeds (index into ply_file.attrs), or -1 */
} ply_property;

typedef struct ply_element {
    const char *name;
    size_t name_len;
    uint64_t count;
    size_t line; /* of the header's "element" line */
    ply_property *props;
    size_t prop_count, prop_cap;
} ply_element;

typedef struct ply_file {
    pbdr_context *ctx;
    const char *path;
    ply_format format;
    bool swap; /* binary data in the other byte order than the host's */
    ply_element *elements;
    size_t element_count, element_cap;
    const ply_element *vertex, *face;
    size_t face_list; /* index of vertex_indices / vertex_index in face */
    const char *p, *end;
    size_t line; /* header, and ascii body: current line for messages */
    struct ply_attribute *attrs; /* the vertex and face attributes being read */
    size_t attr_count;
} ply_file;

/* A mesh attribute gathered from PLY properties: one row per vertex, or
 * one per triangle (a fanned polygon's triangles share its values). */
typedef struct ply_attribute {
    char *name;
    int channels;
    bool face;
    float_array values;
    float row[MESH_ATTRIBUTE_MAX_CHANNELS]; /* faces: the polygon being read */
} ply_attribute;

static bool name_is(const char *name, size_t len, const char *word)
{
    return strlen(word) == len && memcmp(name, word, len) == 0;
}

static pbdr_status ply_fail(ply_file *pf, pbdr_status st, const char *fmt, ...)
    __attribute__((format(printf, 3, 4)));

/* Names the file, plus the line for the header and ascii data. */
static pbdr_status ply_fail(ply_file *pf, pbdr_status st, const char *fmt, ...)
{
    char msg[1024];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(msg, sizeof msg, fmt, ap);
    va_end(ap);
    if (pf->line)
        return pbdr_fail(pf->ctx, st, "%s:%zu: %s", pf->path, pf->line, msg);
    return pbdr_fail(pf->ctx, st, "%s: %s", pf->path, msg);
}

static bool next_word(const char **p, const char *eol, const char **word, size_t *len)
{
    const char *s = skip_blanks(*p, eol), *e = s;
    while (e < eol && !is_blank(*e))
        e++;
    *word = s;
    *len = (size_t)(e - s);
    *p = e;
    return e > s;
}

static bool ply_lookup_type(const char *word, size_t len, ply_type *out)
{
    for (size_t i = 0; i < sizeof ply_type_names / sizeof ply_type_names[0]; i++)
        if (name_is(word, len, ply_type_names[i].name)) {
            *out = ply_type_names[i].type;
            return true;
        }
    return false;
}

static bool ply_is_integer(ply_type t)
{
    return t != PLY_FLOAT32 && t != PLY_FLOAT64;
}

static pbdr_status ply_parse_property(ply_file *pf, const char *p, const char *eol)
{
    if (pf->element_count == 0)
        return ply_fail(pf, PBDR_ERROR_PARSE, "'property' before any 'element'");
    ply_element *el = &pf->elements[pf->element_count - 1];
    ply_property prop = {.slot = SLOT_NONE, .attr = -1};
    const char *word;
    size_t len;
    if (!next_word(&p, eol, &word, &len))
        return ply_fail(pf, PBDR_ERROR_PARSE, "missing type after 'property'");
    if (name_is(word, len, "list")) {
        prop.is_list = true;
        if (!next_word(&p, eol, &word, &len) || !ply_lookup_type(word, len, &prop.count_type))
            return ply_fail(pf, PBDR_ERROR_PARSE, "unknown list count type '%.*s'", (int)len, word);
        if (!ply_is_integer(prop.count_type))
            return ply_fail(pf, PBDR_ERROR_PARSE, "list count type '%.*s' is not an integer type",
                            (int)len, word);
        if (!next_word(&p, eol, &word, &len))
            return ply_fail(pf, PBDR_ERROR_PARSE, "missing item type in 'property list'");
    }
    if (!ply_lookup_type(word, len, &prop.type))
        return ply_fail(pf, PBDR_ERROR_PARSE, "unknown property type '%.*s'", (int)(len > 40 ? 40 : len),
                        word);
    if (!next_word(&p, eol, &prop.name, &prop.name_len))
        return ply_fail(pf, PBDR_ERROR_PARSE, "missing property name");
    if (next_word(&p, eol, &word, &len))
        return ply_fail(pf, PBDR_ERROR_PARSE, "unexpected '%.*s' after property name",
                        (int)(len > 40 ? 40 : len), word);
    if (el->prop_count == el->prop_cap) {
        size_t cap = el->prop_cap ? 2 * el->prop_cap : 8;
        ply_property *props = realloc(el->props, cap * sizeof *props);
        if (!props)
            return ply_fail(pf, PBDR_ERROR_OUT_OF_MEMORY, "out of memory");
        el->props = props;
        el->prop_cap = cap;
    }
    el->props[el->prop_count++] = prop;
    return PBDR_OK;
}

static pbdr_status ply_parse_element(ply_file *pf, const char *p, const char *eol)
{
    ply_element el = {.line = pf->line};
    const char *word;
    size_t len;
    if (!next_word(&p, eol, &el.name, &el.name_len))
        return ply_fail(pf, PBDR_ERROR_PARSE, "missing name after 'element'");
    int64_t count;
    if (!next_word(&p, eol, &word, &len) || parse_integer(word, word + len, &count) != word + len ||
        count < 0)
        return ply_fail(pf, PBDR_ERROR_PARSE, "invalid count '%.*s' for element '%.*s'",
                        (int)(len > 40 ? 40 : len), word, (int)el.name_len, el.name);
    el.count = (uint64_t)count;
    if (next_word(&p, eol, &word, &len))
        return ply_fail(pf, PBDR_ERROR_PARSE, "unexpected '%.*s' after element count",
                        (int)(len > 40 ? 40 : len), word);
    if (pf->element_count == pf->element_cap) {
        size_t cap = pf->element_cap ? 2 * pf->element_cap : 4;
        ply_element *els = realloc(pf->elements, cap * sizeof *els);
        if (!els)
            return ply_fail(pf, PBDR_ERROR_OUT_OF_MEMORY, "out of memory");
        pf->elements = els;
        pf->element_cap = cap;
    }
    pf->elements[pf->element_count++] = el;
    return PBDR_OK;
}

/* Reads the header lines up to end_header and leaves pf->p on the data. */
static pbdr_status ply_parse_header(ply_file *pf, const char *text, size_t size)
{
    const char *p = text, *end = text + size;
    bool have_format = false;
    for (;;) {
        if (p >= end)
            return ply_fail(pf, PBDR_ERROR_PARSE, "header has no 'end_header'");
        pf->line++;
        const char *eol = memchr(p, '\n', (size_t)(end - p));
        if (!eol)
            eol = end;
        const char *next = eol < end ? eol + 1 : end;
        const char *word;
        size_t len;
        bool any = next_word(&p, eol, &word, &len);
        if (pf->line == 1) {
            if (!any || !name_is(word, len, "ply") || next_word(&p, eol, &word, &len))
                return ply_fail(pf, PBDR_ERROR_PARSE, "not a PLY file (no 'ply' magic line)");
        } else if (!any || name_is(word, len, "comment") || name_is(word, len, "obj_info")) {
            /* nothing */
        } else if (name_is(word, len, "format")) {
            const char *version;
            size_t version_len;
            if (!next_word(&p, eol, &word, &len) || !next_word(&p, eol, &version, &version_len))
                return ply_fail(pf, PBDR_ERROR_PARSE, "'format' needs a type and a version");
            if (name_is(word, len, "ascii"))
                pf->format = PLY_ASCII;
            else if (name_is(word, len, "binary_little_endian"))
                pf->format = PLY_BINARY_LE;
            else if (name_is(word, len, "binary_big_endian"))
                pf->format = PLY_BINARY_BE;
            else
                return ply_fail(pf, PBDR_ERROR_PARSE, "unknown format '%.*s'", (int)(len > 40 ? 40 : len),
                                word);
            if (!name_is(version, version_len, "1.0"))
                return ply_fail(pf, PBDR_ERROR_UNSUPPORTED, "unsupported PLY version '%.*s'",
                                (int)(version_len > 40 ? 40 : version_len), version);
            have_format = true;
        } else if (name_is(word, len, "element")) {
            pbdr_status st = ply_parse_element(pf, p, eol);
            if (st != PBDR_OK)
                return st;
        } else if (name_is(word, len, "property")) {
            pbdr_status st = ply_parse_property(pf, p, eol);
            if (st != PBDR_OK)
                return st;
        } else if (name_is(word, len, "end_header")) {
            if (!have_format)
                return ply_fail(pf, PBDR_ERROR_PARSE, "header has no 'format' line");
            pf->p = next;
            pf->end = end;
            return PBDR_OK;
        } else {
            return ply_fail(pf, PBDR_ERROR_PARSE, "unknown header keyword '%.*s'",
                            (int)(len > 40 ? 40 : len), word);
        }
        p = next;
    }
}

static ply_property *ply_find(ply_element *el, const char *name)
{
    for (size_t i = 0; i < el->prop_count; i++)
        if (name_is(el->props[i].name, el->props[i].name_len, name))
            return &el->props[i];
    return NULL;
}

/* Assigns vertex slots when a whole group (x,y,z; nx,ny,nz; a uv pair;
 * red,green,blue) is present as scalars; returns false if x,y,z are not. */
static bool ply_assign_vertex_slots(ply_element *el, bool *has_normals, bool *has_uvs, bool *has_colors)
{
    static const char *const groups[][3] = {
        {"x", "y", "z"},
        {"nx", "ny", "nz"},
        {"u", "v", NULL},
        {"texture_u", "texture_v", NULL},
        {"s", "t", NULL},
        {"texture_s", "texture_t", NULL},
        {"red", "green", "blue"},
        {"r", "g", "b"},
    };
    static const int first_slot[] = {SLOT_X, SLOT_NX, SLOT_U, SLOT_U, SLOT_U, SLOT_U, SLOT_R, SLOT_R};
    bool found[SLOT_COUNT] = {false};
    for (size_t g = 0; g < sizeof groups / sizeof groups[0]; g++) {
        ply_property *props[3] = {NULL, NULL, NULL};
        int n = groups[g][2] ? 3 : 2;
        bool complete = !found[first_slot[g]];
        for (int i = 0; i < n && complete; i++) {
            props[i] = ply_find(el, groups[g][i]);
            complete = props[i] && !props[i]->is_list;
        }
        if (!complete)
            continue;
        for (int i = 0; i < n; i++) {
            props[i]->slot = first_slot[g] + i;
            found[first_slot[g] + i] = true;
        }
    }
    *has_normals = found[SLOT_NX];
    *has_uvs = found[SLOT_U];
    *has_colors = found[SLOT_R];
    return found[SLOT_X];
}

/* ---- mesh attributes from the remaining properties (Mitsuba's ply.h find_other_fields) ---- */

static bool ply_has_scalar(ply_element *el, const char *name)
{
    ply_property *p = ply_find(el, name);
    return p && !p->is_list;
}

/* The name Mitsuba gives a property: the vertex element's texture_u/v or
 * s/t become u/v, and red/green/blue/alpha become r/g/b/a when red, green
 * and blue are all there. */
static void ply_effective_name(ply_element *el, const ply_property *prop, bool vertex, const char **name, size_t *len)
{
    static const char *const from[] = {"texture_u", "texture_v", "s", "t", "red", "green", "blue", "alpha"};
    static const char *const to[] = {"u", "v", "u", "v", "r", "g", "b", "a"};
    bool tex_uv = vertex && ply_has_scalar(el, "texture_u") && ply_has_scalar(el, "texture_v");
    bool st = vertex && !tex_uv && ply_has_scalar(el, "s") && ply_has_scalar(el, "t");
    bool rgb = ply_has_scalar(el, "red") && ply_has_scalar(el, "green") && ply_has_scalar(el, "blue");
    *name = prop->name;
    *len = prop->name_len;
    for (int i = 0; i < 8; i++)
        if (((i < 2 && tex_uv) || (i >= 2 && i < 4 && st) || (i >= 4 && rgb)) &&
            name_is(prop->name, prop->name_len, from[i])) {
            *name = to[i];
            *len = strlen(to[i]);
        }
}

static pbdr_status ply_new_attribute(ply_file *pf, bool face, const char *name, size_t name_len, const char *suffix,
                                     int channels, int *out)
{
    ply_attribute *list = realloc(pf->attrs, (pf->attr_count + 1) * sizeof *list);
    if (!list)
        return ply_fail(pf, PBDR_ERROR_OUT_OF_MEMORY, "out of memory");
    pf->attrs = list;
    ply_attribute *a = &list[pf->attr_count];
    memset(a, 0, sizeof *a);
    size_t n = strlen(face ? "face_" : "vertex_") + name_len + strlen(suffix) + 1;
    if (!(a->name = malloc(n)))
        return ply_fail(pf, PBDR_ERROR_OUT_OF_MEMORY, "out of memory");
    snprintf(a->name, n, "%s%.*s%s", face ? "face_" : "vertex_", (int)name_len, name, suffix);
    for (size_t i = 0; i < pf->attr_count; i++)
        if (strcmp(pf->attrs[i].name, a->name) == 0) {
            pbdr_status st = ply_fail(pf, PBDR_ERROR_PARSE, "mesh attribute '%s' is defined twice", a->name);
            free(a->name);
            return st;
        }
    a->channels = channels;
    a->face = face;
    *out = (int)pf->attr_count++;
    return PBDR_OK;
}

/* Groups the element's properties into attributes as Mitsuba does: r, g, b
 * (and a) form <element>_color; other scalars named <prefix>_<c> with c
 * running through x y z w, r g b a, 0 1 2 3 or 1 2 3 4, consecutively and
 * with 1 or 3 members, form <element>_<prefix> (with "_color" appended for
 * r g b). Properties that fit none of this are skipped, as Mitsuba skips them
 * (with a warning). */
static pbdr_status ply_plan_attributes(ply_file *pf, ply_element *el, bool vertex)
{
    static const char *const reserved[] = {"x", "y", "z", "nx", "ny", "nz", "u", "v", "r", "g", "b", "a"};
    static const char *const postfixes[4] = {"xr01", "yg12", "zb23", "wa34"};
    pbdr_status st;
    /* colour */
    ply_property *rgba[4] = {NULL, NULL, NULL, NULL};
    for (size_t i = 0; i < el->prop_count; i++) {
        const char *name;
        size_t len;
        ply_effective_name(el, &el->props[i], vertex, &name, &len);
        for (int c = 0; c < 4; c++)
            if (!el->props[i].is_list && !rgba[c] && name_is(name, len, reserved[8 + c]))
                rgba[c] = &el->props[i];
    }
    if (rgba[0] && rgba[1] && rgba[2]) {
        int a;
        if ((st = ply_new_attribute(pf, !vertex, "color", 5, "", rgba[3] ? 4 : 3, &a)) != PBDR_OK)
            return st;
        for (int c = 0; c < 4; c++)
            if (rgba[c]) {
                rgba[c]->attr = a;
                rgba[c]->channel = c;
            }
    }
    /* prefix_postfix groups */
    ply_property *group[4];
    const char *prefix = NULL;
    size_t prefix_len = 0, level = 0, category = 0;
    const char *seen[256];
    size_t seen_len[256], seen_count = 0;
    bool reading = false;
    for (size_t i = 0; i <= el->prop_count; i++) {
        ply_property *prop = i < el->prop_count ? &el->props[i] : NULL;
        const char *name = NULL, *us = NULL;
        size_t len = 0;
        bool candidate = false;
        if (prop && !prop->is_list && prop->slot == SLOT_NONE && prop->attr < 0) {
            ply_effective_name(el, prop, vertex, &name, &len);
            candidate = true;
            for (size_t r = 0; r < sizeof reserved / sizeof reserved[0]; r++)
                candidate &= !name_is(name, len, reserved[r]);
            for (size_t k = len; candidate && k > 0; k--)
                if (name[k - 1] == '_') {
                    us = name + k - 1;
                    break;
                }
        }
        bool member = candidate && us && (size_t)(name + len - us) == 2;
        size_t plen = member ? (size_t)(us - name) : 0;
        bool continues = reading && member && plen == prefix_len && memcmp(name, prefix, plen) == 0;
        if (reading && (!continues || level == 4)) {
            /* flush: Mitsuba keeps groups of 1 or 3 */
            if (level == 1 || level == 3) {
                int a;
                if ((st = ply_new_attribute(pf, !vertex, prefix, prefix_len, category == 1 ? "_color" : "",
                                            (int)level, &a)) != PBDR_OK)
                    return st;
                for (size_t k = 0; k < level; k++) {
                    group[k]->attr = a;
                    group[k]->channel = (int)k;
                }
            }
            if (seen_count < 256) {
                seen[seen_count] = prefix;
                seen_len[seen_count++] = prefix_len;
            }
            reading = false;
            if (continues)
                continue; /* a fifth member: the group is over */
        }
        if (!member)
            continue;
        char c = us[1];
        if (continues) {
            if (c != postfixes[level][category]) {
                level = 0; /* an out-of-sequence member: the whole group is skipped */
                for (; i + 1 < el->prop_count; i++) {
                    const ply_property *next = &el->props[i + 1];
                    if (next->name_len <= plen || memcmp(next->name, prefix, plen) != 0 || next->name[plen] != '_')
                        break;
                }
                continue;
            }
            group[level++] = prop;
            continue;
        }
        bool was_seen = false;
        for (size_t k = 0; k < seen_count; k++)
            was_seen |= seen_len[k] == plen && memcmp(seen[k], name, plen) == 0;
        const char *at = strchr(postfixes[0], c);
        if (was_seen || !at || c == '\0')
            continue;
        reading = true;
        prefix = name;
        prefix_len = plen;
        category = (size_t)(at - postfixes[0]);
        level = 0;
        group[level++] = prop;
    }
    return PBDR_OK;
}

/* The value an integer property contributes to an attribute: Mitsuba
 * normalises integers by their type's maximum and decodes them from sRGB. */
static float ply_attribute_value(ply_type t, double v)
{
    static const double max[] = {127.0, 255.0, 32767.0, 65535.0, 2147483647.0, 4294967295.0};
    if (!ply_is_integer(t))
        return (float)v;
    return srgb_to_linear((float)(v / max[t]));
}

/* Bytes (binary) or tokens (ascii) one record needs at the very least. */
static uint64_t ply_min_record_size(const ply_file *pf, const ply_element *el)
{
    uint64_t n = 0;
    for (size_t i = 0; i < el->prop_count; i++) {
        const ply_property *prop = &el->props[i];
        if (pf->format == PLY_ASCII)
            n += 1;
        else
            n += ply_type_size[prop->is_list ? prop->count_type : prop->type];
    }
    return n;
}

/* Rejects headers whose element counts cannot fit in the bytes that follow
 * (e.g. 10^8 vertices announced in a 1 kB file), before anything is allocated. */
static pbdr_status ply_check_sizes(ply_file *pf)
{
    uint64_t remaining = (uint64_t)(pf->end - pf->p), needed = 0;
    for (size_t i = 0; i < pf->element_count; i++) {
        const ply_element *el = &pf->elements[i];
        uint64_t unit = ply_min_record_size(pf, el), total;
        if (__builtin_mul_overflow(unit, el->count, &total) || __builtin_add_overflow(needed, total, &needed))
            needed = UINT64_MAX;
    }
    /* ascii: n tokens take at least 2n - 1 characters */
    if (pf->format == PLY_ASCII && needed > 0)
        needed = needed > UINT64_MAX / 2 ? UINT64_MAX : 2 * needed - 1;
    if (needed > remaining)
        return ply_fail(pf, PBDR_ERROR_PARSE,
                        "header announces %llu vertices and %llu faces, needing at least %llu %s, "
                        "but only %llu bytes follow the header (truncated or corrupt file)",
                        (unsigned long long)pf->vertex->count,
                        (unsigned long long)(pf->face ? pf->face->count : 0), (unsigned long long)needed,
                        pf->format == PLY_ASCII ? "characters" : "bytes", (unsigned long long)remaining);
    return PBDR_OK;
}

/* Reads one value of type t at the cursor. */
static pbdr_status ply_read_value(ply_file *pf, ply_type t, const char *what, double *out)
{
    if (pf->format != PLY_ASCII) {
        size_t size = ply_type_size[t];
        if ((size_t)(pf->end - pf->p) < size)
            return ply_fail(pf, PBDR_ERROR_PARSE, "file ends in the middle of %s (truncated)", what);
        unsigned char b[8];
        if (size == 4)
            memcpy(b, pf->p, 4);
        else if (size == 1)
            b[0] = (unsigned char)pf->p[0];
        else
            memcpy(b, pf->p, size);
        pf->p += size;
        if (pf->swap)
            for (size_t i = 0; i < size / 2; i++) {
                unsigned char c = b[i];
                b[i] = b[size - 1 - i];
                b[size - 1 - i] = c;
            }
        switch (t) {
        case PLY_INT8: { int8_t v; memcpy(&v, b, 1); *out = v; break; }
        case PLY_UINT8: { uint8_t v; memcpy(&v, b, 1); *out = v; break; }
        case PLY_INT16: { int16_t v; memcpy(&v, b, 2); *out = v; break; }
        case PLY_UINT16: { uint16_t v; memcpy(&v, b, 2); *out = v; break; }
        case PLY_INT32: { int32_t v; memcpy(&v, b, 4); *out = v; break; }
        case PLY_UINT32: { uint32_t v; memcpy(&v, b, 4); *out = v; break; }
        case PLY_FLOAT32: { float v; memcpy(&v, b, 4); *out = v; break; }
        case PLY_FLOAT64: { double v; memcpy(&v, b, 8); *out = v; break; }
        }
        return PBDR_OK;
    }
    const char *p = pf->p, *end = pf->end;
    for (; p < end && (is_blank(*p) || *p == '\n'); p++)
        if (*p == '\n')
            pf->line++;
    if (p >= end) {
        pf->p = p;
        return ply_fail(pf, PBDR_ERROR_PARSE, "file ends in the middle of %s (truncated)", what);
    }
    const char *e = p;
    while (e < end && !is_blank(*e) && *e != '\n')
        e++;
    pf->p = e;
    if (ply_is_integer(t)) {
        static const int64_t lo[] = {INT8_MIN, 0, INT16_MIN, 0, INT32_MIN, 0};
        static const int64_t hi[] = {INT8_MAX, UINT8_MAX, INT16_MAX, UINT16_MAX, INT32_MAX, UINT32_MAX};
        int64_t v;
        if (parse_integer(p, e, &v) != e || v < lo[t] || v > hi[t])
            return ply_fail(pf, PBDR_ERROR_PARSE, "invalid %s value '%.*s' in %s", ply_type_names[2 * t].name,
                            (int)(e - p > 40 ? 40 : e - p), p, what);
        *out = (double)v;
    } else if (parse_double(p, e, out) != e) {
        return ply_fail(pf, PBDR_ERROR_PARSE, "invalid number '%.*s' in %s", (int)(e - p > 40 ? 40 : e - p),
                        p, what);
    }
    return PBDR_OK;
}

/* Skips an element we do not use: whole fixed-size binary records at once,
 * everything else value by value. */
static pbdr_status ply_skip_element(ply_file *pf, const ply_element *el, const char *what)
{
    bool fixed = pf->format != PLY_ASCII;
    for (size_t i = 0; i < el->prop_count; i++)
        fixed &= !el->props[i].is_list;
    if (el->prop_count == 0)
        return PBDR_OK;
    if (fixed) {
        uint64_t size = ply_min_record_size(pf, el), total;
        if (__builtin_mul_overflow(size, el->count, &total) || total > (uint64_t)(pf->end - pf->p))
            return ply_fail(pf, PBDR_ERROR_PARSE, "file ends inside %s (truncated)", what);
        pf->p += total;
        return PBDR_OK;
    }
    for (uint64_t r = 0; r < el->count; r++)
        for (size_t i = 0; i < el->prop_count; i++) {
            const ply_property *prop = &el->props[i];
            double v, n = 1;
            pbdr_status st;
            if (prop->is_list && (st = ply_read_value(pf, prop->count_type, what, &n)) != PBDR_OK)
                return st;
            if (n < 0)
                return ply_fail(pf, PBDR_ERROR_PARSE, "negative list length in %s", what);
            if (pf->format != PLY_ASCII) {
                if (n * (double)ply_type_size[prop->type] > (double)(pf->end - pf->p))
                    return ply_fail(pf, PBDR_ERROR_PARSE, "file ends inside %s (truncated)", what);
                pf->p += (size_t)n * ply_type_size[prop->type];
                continue;
            }
            for (double j = 0; j < n; j++)
                if ((st = ply_read_value(pf, prop->type, what, &v)) != PBDR_OK)
                    return st;
        }
    return PBDR_OK;
}

static pbdr_status ply_read_vertices(ply_file *pf, mesh_data *out)
{
    const ply_element *el = pf->vertex;
    size_t vc = out->vertex_count;
    for (size_t r = 0; r < vc; r++) {
        float value[SLOT_COUNT] = {0};
        for (size_t i = 0; i < el->prop_count; i++) {
            const ply_property *prop = &el->props[i];
            double v;
            pbdr_status st;
            if (prop->is_list || (prop->slot == SLOT_NONE && prop->attr < 0)) {
                /* an unused property: skip it like a one-property element */
                ply_element one = {.count = 1, .props = (ply_property *)prop, .prop_count = 1};
                if ((st = ply_skip_element(pf, &one, "element 'vertex'")) != PBDR_OK)
                    return st;
                continue;
            }
            if ((st = ply_read_value(pf, prop->type, "element 'vertex'", &v)) != PBDR_OK)
                return st;
            if (prop->attr >= 0) {
                ply_attribute *a = &pf->attrs[prop->attr];
                float x = ply_attribute_value(prop->type, v);
                if (!isfinite(x))
                    return ply_fail(pf, PBDR_ERROR_NUMERIC, "vertex %zu has a non-finite '%s'", r, a->name);
                a->values.data[r * (size_t)a->channels + (size_t)prop->channel] = x;
            }
            if (prop->slot == SLOT_NONE)
                continue;
            /* Integer colours are sRGB-encoded (Mitsuba loads them with gamma):
             * scaled to [0,1] by their type's maximum, then linearised. */
            value[prop->slot] = prop->slot >= SLOT_R ? ply_attribute_value(prop->type, v) : (float)v;
        }
        for (int s = 0; s < SLOT_COUNT; s++) {
            bool used = s <= SLOT_Z || (s <= SLOT_NZ && out->normals) || (s <= SLOT_V && s >= SLOT_U && out->uvs) ||
                        (s >= SLOT_R && out->colors);
            if (used && !isfinite(value[s]))
                return ply_fail(pf, PBDR_ERROR_NUMERIC, "vertex %zu has a non-finite %s", r,
                                s <= SLOT_Z ? "position" : s <= SLOT_NZ ? "normal" : s <= SLOT_V ? "uv" : "colour");
        }
        memcpy(out->positions + 3 * r, value + SLOT_X, 3 * sizeof(float));
        if (out->normals)
            memcpy(out->normals + 3 * r, value + SLOT_NX, 3 * sizeof(float));
        if (out->uvs)
            memcpy(out->uvs + 2 * r, value + SLOT_U, 2 * sizeof(float));
        if (out->colors)
            memcpy(out->colors + 3 * r, value + SLOT_R, 3 * sizeof(float));
    }
    return PBDR_OK;
}

/* Reads the face element, fanning each polygon into (0, i, i+1) triangles;
 * the polygon's face attributes go to each of its triangles. */
static pbdr_status ply_read_faces(ply_file *pf, u32_array *triangles, size_t vertex_count)
{
    const ply_element *el = pf->face;
    for (uint64_t r = 0; r < el->count; r++) {
        size_t first_triangle = triangles->count / 3;
        for (size_t i = 0; i < el->prop_count; i++) {
            const ply_property *prop = &el->props[i];
            pbdr_status st;
            if (i != pf->face_list && prop->attr >= 0) {
                double v;
                if ((st = ply_read_value(pf, prop->type, "element 'face'", &v)) != PBDR_OK)
                    return st;
                ply_attribute *a = &pf->attrs[prop->attr];
                a->row[prop->channel] = ply_attribute_value(prop->type, v);
                if (!isfinite(a->row[prop->channel]))
                    return ply_fail(pf, PBDR_ERROR_NUMERIC, "face %llu has a non-finite '%s'", (unsigned long long)r,
                                    a->name);
                continue;
            }
            if (i != pf->face_list) {
                ply_element one = {.count = 1, .props = (ply_property *)prop, .prop_count = 1};
                if ((st = ply_skip_element(pf, &one, "element 'face'")) != PBDR_OK)
                    return st;
                continue;
            }
            double n;
            if ((st = ply_read_value(pf, prop->count_type, "element 'face'", &n)) != PBDR_OK)
                return st;
            if (n < 3)
                return ply_fail(pf, PBDR_ERROR_PARSE, "face %llu has %.0f vertices (at least 3 needed)",
                                (unsigned long long)r, n);
            uint32_t first = 0, previous = 0;
            for (double j = 0; j < n; j++) {
                double v;
                if ((st = ply_read_value(pf, prop->type, "element 'face'", &v)) != PBDR_OK)
                    return st;
                if (v < 0 || v >= (double)vertex_count || v != floor(v))
                    return ply_fail(pf, PBDR_ERROR_PARSE, "face %llu: vertex index %.0f out of range (%zu vertices)",
                                    (unsigned long long)r, v, vertex_count);
                uint32_t id = (uint32_t)v;
                if (j == 0) {
                    first = id;
                } else if (j >= 2) {
                    if (triangles->count / 3 >= MESH_MAX_FACES)
                        return ply_fail(pf, PBDR_ERROR_LIMIT, "more than %zu triangles", MESH_MAX_FACES);
                    if (!u32_array_reserve(triangles, 3))
                        return ply_fail(pf, PBDR_ERROR_OUT_OF_MEMORY, "out of memory");
                    uint32_t *tri = triangles->data + triangles->count;
                    tri[0] = first;
                    tri[1] = previous;
                    tri[2] = id;
                    triangles->count += 3;
                }
                previous = id;
            }
        }
        size_t made = triangles->count / 3 - first_triangle;
        for (size_t k = 0; k < pf->attr_count; k++) {
            ply_attribute *a = &pf->attrs[k];
            if (!a->face)
                continue;
            if (!float_array_reserve(&a->values, made * (size_t)a->channels))
                return ply_fail(pf, PBDR_ERROR_OUT_OF_MEMORY, "out of memory");
            for (size_t t = 0; t < made; t++) {
                memcpy(a->values.data + a->values.count, a->row, (size_t)a->channels * sizeof(float));
                a->values.count += (size_t)a->channels;
            }
        }
    }
    return PBDR_OK;
}

static bool host_is_little_endian(void)
{
    const uint16_t one = 1;
    unsigned char first;
    memcpy(&first, &one, 1);
    return first == 1;
}

static pbdr_status ply_load(ply_file *pf, const char *text, size_t size, mesh_data *out)
{
    pbdr_status st = ply_parse_header(pf, text, size);
    if (st != PBDR_OK)
        return st;
    pf->swap = pf->format != PLY_ASCII && (pf->format == PLY_BINARY_LE) != host_is_little_endian();
    size_t header_lines = pf->line;

    bool has_normals = false, has_uvs = false, has_colors = false;
    for (size_t i = 0; i < pf->element_count; i++) {
        ply_element *el = &pf->elements[i];
        if (!pf->vertex && name_is(el->name, el->name_len, "vertex")) {
            pf->vertex = el;
            if (!ply_assign_vertex_slots(el, &has_normals, &has_uvs, &has_colors))
                return ply_fail(pf, PBDR_ERROR_PARSE, "element 'vertex' lacks scalar x, y, z properties");
        } else if (!pf->face && name_is(el->name, el->name_len, "face")) {
            pf->face = el;
            pf->face_list = SIZE_MAX;
            for (size_t j = 0; j < el->prop_count && pf->face_list == SIZE_MAX; j++) {
                const ply_property *prop = &el->props[j];
                if (name_is(prop->name, prop->name_len, "vertex_indices") ||
                    name_is(prop->name, prop->name_len, "vertex_index")) {
                    if (!prop->is_list || !ply_is_integer(prop->type))
                        return ply_fail(pf, PBDR_ERROR_PARSE, "'%.*s' must be a list of integers",
                                        (int)prop->name_len, prop->name);
                    pf->face_list = j;
                }
            }
            if (pf->face_list == SIZE_MAX)
                return ply_fail(pf, PBDR_ERROR_PARSE, "element 'face' has no vertex_indices list");
        }
    }
    if (!pf->vertex)
        return ply_fail(pf, PBDR_ERROR_PARSE, "no 'vertex' element");
    if (!pf->face || pf->face->count == 0)
        return ply_fail(pf, PBDR_ERROR_PARSE, "no faces");
    pf->line = pf->vertex->line;
    if (pf->vertex->count > MESH_MAX_VERTICES)
        return ply_fail(pf, PBDR_ERROR_LIMIT, "header announces %llu vertices, more than the %zu supported",
                        (unsigned long long)pf->vertex->count, MESH_MAX_VERTICES);
    pf->line = pf->face->line;
    if (pf->face->count > MESH_MAX_FACES)
        return ply_fail(pf, PBDR_ERROR_LIMIT, "header announces %llu faces, more than the %zu supported",
                        (unsigned long long)pf->face->count, MESH_MAX_FACES);
    pf->line = 0;
    if ((st = ply_check_sizes(pf)) != PBDR_OK)
        return st;

    size_t vc = (size_t)pf->vertex->count;
    out->vertex_count = vc;
    out->positions = malloc((vc ? vc : 1) * 3 * sizeof(float));
    out->normals = has_normals ? malloc((vc ? vc : 1) * 3 * sizeof(float)) : NULL;
    out->uvs = has_uvs ? malloc((vc ? vc : 1) * 2 * sizeof(float)) : NULL;
    out->colors = has_colors ? malloc((vc ? vc : 1) * 3 * sizeof(float)) : NULL;
    u32_array triangles = {0};
    if (!out->positions || (has_normals && !out->normals) || (has_uvs && !out->uvs) ||
        (has_colors && !out->colors) || !u32_array_reserve(&triangles, 3 * (size_t)pf->face->count))
        return ply_fail(pf, PBDR_ERROR_OUT_OF_MEMORY, "out of memory");

    /* Mitsuba's mesh attributes: vertex ones filled in place, face ones
     * grown as polygons are fanned. */
    if ((st = ply_plan_attributes(pf, (ply_element *)pf->vertex, true)) != PBDR_OK ||
        (st = ply_plan_attributes(pf, (ply_element *)pf->face, false)) != PBDR_OK) {
        free(triangles.data);
        return st;
    }
    for (size_t k = 0; k < pf->attr_count; k++) {
        ply_attribute *a = &pf->attrs[k];
        size_t n = a->face ? 0 : vc * (size_t)a->channels;
        if (!a->face && !float_array_reserve(&a->values, n ? n : 1)) {
            free(triangles.data);
            return ply_fail(pf, PBDR_ERROR_OUT_OF_MEMORY, "out of memory");
        }
        if (n)
            memset(a->values.data, 0, n * sizeof(float));
        a->values.count = n;
    }

    /* Binary data has no lines; ascii data starts on the line after end_header. */
    if (pf->format == PLY_ASCII)
        pf->line = header_lines + (pf->p > text && pf->p[-1] == '\n');
    for (size_t i = 0; i < pf->element_count && st == PBDR_OK; i++) {
        const ply_element *el = &pf->elements[i];
        if (el == pf->vertex)
            st = ply_read_vertices(pf, out);
        else if (el == pf->face)
            st = ply_read_faces(pf, &triangles, vc);
        else {
            char what[64];
            snprintf(what, sizeof what, "element '%.*s'", (int)(el->name_len > 40 ? 40 : el->name_len),
                     el->name);
            st = ply_skip_element(pf, el, what);
        }
    }
    if (st == PBDR_OK && pf->format == PLY_ASCII) {
        /* Left-over numbers mean the header's counts do not match the data. */
        const char *p = pf->p;
        for (; p < pf->end && (is_blank(*p) || *p == '\n' || *p == '\0'); p++)
            if (*p == '\n')
                pf->line++;
        if (p < pf->end)
            st = ply_fail(pf, PBDR_ERROR_PARSE, "unexpected data after the last element");
    }
    if (st == PBDR_OK && triangles.count == 0)
        st = ply_fail(pf, PBDR_ERROR_PARSE, "no faces");
    if (st != PBDR_OK) {
        free(triangles.data);
        return st;
    }
    out->indices = triangles.data;
    out->face_count = triangles.count / 3;
    /* the attributes move to the mesh */
    if (pf->attr_count && !(out->attributes = calloc(pf->attr_count, sizeof *out->attributes)))
        return ply_fail(pf, PBDR_ERROR_OUT_OF_MEMORY, "out of memory");
    for (size_t k = 0; k < pf->attr_count; k++) {
        ply_attribute *a = &pf->attrs[k];
        out->attributes[k] = (mesh_attribute){a->name, a->channels, a->values.data};
        a->name = NULL;
        a->values.data = NULL;
        out->attribute_count++;
    }
    return PBDR_OK;
}

pbdr_status mesh_load_ply(pbdr_context *ctx, const char *path, mesh_data *out)
{
    if (!path || !out)
        return pbdr_fail(ctx, PBDR_ERROR_INVALID_ARGUMENT, "mesh_load_ply: NULL argument");
    memset(out, 0, sizeof *out);
    char *text;
    size_t size;
    pbdr_status st = file_read_all(ctx, path, MESH_MAX_FILE_BYTES, &text, &size);
    if (st != PBDR_OK)
        return st;
    ply_file pf = {.ctx = ctx, .path = path};
    st = ply_load(&pf, text, size, out);
    for (size_t i = 0; i < pf.element_count; i++)
        free(pf.elements[i].props);
    free(pf.elements);
    for (size_t k = 0; k < pf.attr_count; k++) {
        free(pf.attrs[k].name);
        free(pf.attrs[k].values.data);
    }
    free(pf.attrs);
    free(text);
    if (st != PBDR_OK)
        mesh_data_free(out);
    return st;
}

/* ---------------------------------------------------------------- attributes */

pbdr_status mesh_add_attribute(pbdr_context *ctx, mesh_data *mesh, const char *name, int channels,
                               const float *data)
{
    bool face = strncmp(name, "face_", 5) == 0;
    if (!face && strncmp(name, "vertex_", 7) != 0)
        return pbdr_fail(ctx, PBDR_ERROR_INVALID_ARGUMENT,
                         "mesh attribute '%s': the name must start with 'vertex_' or 'face_'", name);
    if (channels < 1 || channels > MESH_ATTRIBUTE_MAX_CHANNELS)
        return pbdr_fail(ctx, PBDR_ERROR_INVALID_ARGUMENT, "mesh attribute '%s': %d channels (1 to %d supported)",
                         name, channels, MESH_ATTRIBUTE_MAX_CHANNELS);
    if (mesh_find_attribute(mesh, name))
        return pbdr_fail(ctx, PBDR_ERROR_PARSE, "mesh attribute '%s' is defined twice", name);
    size_t rows = face ? mesh->face_count : mesh->vertex_count, n = rows * (size_t)channels;
    mesh_attribute *list = realloc(mesh->attributes, (mesh->attribute_count + 1) * sizeof *list);
    if (!list)
        return pbdr_fail(ctx, PBDR_ERROR_OUT_OF_MEMORY, "out of memory");
    mesh->attributes = list;
    mesh_attribute *a = &list[mesh->attribute_count];
    a->name = strdup(name);
    a->channels = channels;
    a->data = malloc((n ? n : 1) * sizeof *a->data);
    if (!a->name || !a->data) {
        free(a->name);
        free(a->data);
        return pbdr_fail(ctx, PBDR_ERROR_OUT_OF_MEMORY, "out of memory");
    }
    if (data)
        memcpy(a->data, data, n * sizeof *a->data);
    else
        memset(a->data, 0, n * sizeof *a->data);
    mesh->attribute_count++;
    return PBDR_OK;
}

const mesh_attribute *mesh_find_attribute(const mesh_data *mesh, const char *name)
{
    for (size_t i = 0; i < mesh->attribute_count; i++)
        if (strcmp(mesh->attributes[i].name, name) == 0)
            return &mesh->attributes[i];
    return NULL;
}

/* ---------------------------------------------------------------- PLY writer */

static void put_le32(unsigned char *dst, const void *src)
{
    uint32_t v;
    memcpy(&v, src, 4);
    for (int i = 0; i < 4; i++)
        dst[i] = (unsigned char)(v >> (8 * i));
}

/* Whether two optional per-vertex arrays hold the same floats, bit for bit. */
static bool same_floats(const float *a, const float *b, size_t n)
{
    return (!a && !b) || (a && b && memcmp(a, b, n * sizeof(float)) == 0);
}

/* Reads the written file back with mesh_load_ply and compares it with the
 * mesh that was meant: counts, which attributes are present, every value
 * bit for bit, every index. */
static pbdr_status ply_verify(pbdr_context *ctx, const char *written, const char *path, void *user)
{
    const mesh_data *want = user;
    mesh_data got;
    pbdr_status st = mesh_load_ply(ctx, written, &got);
    if (st != PBDR_OK)
        return atomic_file_verify_failed(ctx, written, path, st);
    size_t vc = want->vertex_count;
    const char *what = NULL;
    if (got.vertex_count != vc || got.face_count != want->face_count)
        what = "its vertex or face count";
    else if (!same_floats(got.positions, want->positions, 3 * vc))
        what = "a position";
    else if (!same_floats(got.normals, want->normals, 3 * vc))
        what = "a normal";
    else if (!same_floats(got.uvs, want->uvs, 2 * vc))
        what = "a uv";
    else if (!same_floats(got.colors, want->colors, 3 * vc))
        what = "a colour";
    else if (want->face_count && memcmp(got.indices, want->indices, 3 * want->face_count * sizeof(uint32_t)) != 0)
        what = "a face";
    mesh_data_free(&got);
    if (what)
        return pbdr_fail(ctx, PBDR_ERROR_IO, "%s: read-back check failed: %s differs from what was written; nothing "
                         "was put in place", path, what);
    return PBDR_OK;
}

pbdr_status mesh_write_ply(pbdr_context *ctx, const char *path, const mesh_data *mesh)
{
    if (!path || !mesh || (mesh->vertex_count && !mesh->positions) || (mesh->face_count && !mesh->indices))
        return pbdr_fail(ctx, PBDR_ERROR_INVALID_ARGUMENT, "%s: mesh to write is incomplete",
                         path ? path : "mesh_write_ply");
    if (mesh->vertex_count > MESH_MAX_VERTICES || mesh->face_count > MESH_MAX_FACES)
        return pbdr_fail(ctx, PBDR_ERROR_LIMIT, "%s: mesh has %zu vertices and %zu faces, more than supported",
                         path, mesh->vertex_count, mesh->face_count);
    for (size_t i = 0; i < 3 * mesh->face_count; i++)
        if (mesh->indices[i] >= mesh->vertex_count)
            return pbdr_fail(ctx, PBDR_ERROR_INVALID_ARGUMENT,
                             "%s: face %zu: vertex index %u out of range (%zu vertices)", path, i / 3,
                             (unsigned)mesh->indices[i], mesh->vertex_count);
    atomic_file af;
    pbdr_status st = atomic_file_open(ctx, path, &af);
    if (st != PBDR_OK)
        return st;
    FILE *fp = af.fp;
    bool ok = fprintf(fp, "ply\nformat binary_little_endian 1.0\ncomment written by pbdr\n"
                          "element vertex %zu\nproperty float x\nproperty float y\nproperty float z\n",
                      mesh->vertex_count) > 0;
    if (mesh->normals)
        ok &= fputs("property float nx\nproperty float ny\nproperty float nz\n", fp) >= 0;
    if (mesh->uvs)
        ok &= fputs("property float u\nproperty float v\n", fp) >= 0;
    if (mesh->colors)
        ok &= fputs("property float red\nproperty float green\nproperty float blue\n", fp) >= 0;
    ok &= fprintf(fp, "element face %zu\nproperty list uchar int vertex_indices\nend_header\n",
                  mesh->face_count) > 0;
    for (size_t i = 0; i < mesh->vertex_count && ok; i++) {
        unsigned char record[11 * 4];
        size_t n = 0;
        for (int k = 0; k < 3; k++, n += 4)
            put_le32(record + n, mesh->positions + 3 * i + k);
        for (int k = 0; k < 3 && mesh->normals; k++, n += 4)
            put_le32(record + n, mesh->normals + 3 * i + k);
        for (int k = 0; k < 2 && mesh->uvs; k++, n += 4)
            put_le32(record + n, mesh->uvs + 2 * i + k);
        for (int k = 0; k < 3 && mesh->colors; k++, n += 4)
            put_le32(record + n, mesh->colors + 3 * i + k);
        ok = fwrite(record, 1, n, fp) == n;
    }
    for (size_t f = 0; f < mesh->face_count && ok; f++) {
        unsigned char record[13] = {3};
        for (int k = 0; k < 3; k++)
            put_le32(record + 1 + 4 * k, mesh->indices + 3 * f + k);
        ok = fwrite(record, 1, sizeof record, fp) == sizeof record;
    }
    if (!ok) {
        atomic_file_abort(&af);
        return pbdr_fail(ctx, PBDR_ERROR_IO, "%s: write error", path);
    }
    return atomic_file_commit_verified(ctx, &af, ply_verify, (void *)mesh);
}

void mesh_data_free(mesh_data *mesh)
{
    if (!mesh)
        return;
    free(mesh->positions);
    free(mesh->normals);
    free(mesh->uvs);
    free(mesh->colors);
    free(mesh->indices);
    for (size_t i = 0; i < mesh->attribute_count; i++) {
        free(mesh->attributes[i].name);
        free(mesh->attributes[i].data);
    }
    free(mesh->attributes);
    memset(mesh, 0, sizeof *mesh);
}

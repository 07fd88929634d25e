/* Mitsuba's .serialized meshes (versions 3 and 4, as Mitsuba 3's
 * `serialized` plugin reads them).
 *
 * Layout (little endian): every mesh is a uint16 magic 0x041C and a uint16
 * version, then one zlib stream holding a uint32 flag word, the shape's name
 * (version 4: NUL-terminated), uint64 vertex and triangle counts, the
 * vertex positions, normals (flag 0x1), texture coordinates (0x2) and colours
 * (0x8) in single (0x1000) or double (0x2000) precision, and 3 uint32
 * indices per triangle. Meshes are concatenated; the file ends with a
 * dictionary of each mesh's file offset (uint64, version 3: uint32) and the
 * mesh count (uint32), through which `shape_index` > 0 is found.
 *
 * The file is streamed: only the requested mesh's bytes are read, and
 * decompressed by zlib straight into the arrays. Every count is checked
 * before it is allocated for: against MESH_MAX_*, and against what the
 * compressed bytes can expand to (DEFLATE's output is at most ~1032 times its
 * input), so a 1 kB file cannot announce a gigabyte of vertices. */
#include "mesh_io.h"

#include <errno.h>
#include <math.h>
#include <stdarg.h>
#include <stdbool.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <zlib.h>

#define SERIALIZED_MAGIC 0x041C

enum {
    SERIALIZED_HAS_NORMALS = 0x0001,
    SERIALIZED_HAS_TEXCOORDS = 0x0002,
    SERIALIZED_HAS_TANGENTS = 0x0004, /* never written; Mitsuba reads no tangent data either */
    SERIALIZED_HAS_COLORS = 0x0008,
    SERIALIZED_FACE_NORMALS = 0x0010,
    SERIALIZED_SINGLE_PRECISION = 0x1000,
    SERIALIZED_DOUBLE_PRECISION = 0x2000,
    SERIALIZED_KNOWN_FLAGS = 0x301F,
};

/* The most a DEFLATE stream can expand (1032:1 in theory), with slack for
 * zlib's header and a short stream. */
#define DEFLATE_MAX_RATIO 1040u

#define CHUNK_BYTES ((size_t)1 << 16)
#define MAX_NAME_BYTES ((size_t)1 << 16)

typedef struct serialized_reader {
    pbdr_context *ctx;
    const char *path;
    FILE *fp;
    uint64_t file_size;
    uint64_t compressed_left; /* bytes of this mesh's stream still in the file */
    z_stream zs;
    bool zs_ready, stream_end;
    unsigned char in[CHUNK_BYTES];
    unsigned char out[CHUNK_BYTES];
    size_t out_pos, out_len; /* decompressed bytes buffered in out */
} serialized_reader;

static pbdr_status serialized_fail(serialized_reader *r, pbdr_status st, const char *fmt, ...)
    __attribute__((format(printf, 3, 4)));

static pbdr_status serialized_fail(serialized_reader *r, pbdr_status st, const char *fmt, ...)
{
    char msg[1024];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(msg, sizeof msg, fmt, ap);
    va_end(ap);
    return pbdr_fail(r->ctx, st, "%s: %s", r->path, msg);
}

static uint16_t le16(const unsigned char *b) { return (uint16_t)(b[0] | b[1] << 8); }
static uint32_t le32(const unsigned char *b)
{
    return (uint32_t)b[0] | (uint32_t)b[1] << 8 | (uint32_t)b[2] << 16 | (uint32_t)b[3] << 24;
}
static uint64_t le64(const unsigned char *b) { return le32(b) | (uint64_t)le32(b + 4) << 32; }

/* Reads n raw (uncompressed) bytes at a file offset. */
static pbdr_status read_at(serialized_reader *r, uint64_t offset, void *dst, size_t n, const char *what)
{
    if (offset > r->file_size || n > r->file_size - offset)
        return serialized_fail(r, PBDR_ERROR_PARSE, "file ends inside %s (truncated or corrupt)", what);
    if (fseeko(r->fp, (off_t)offset, SEEK_SET) != 0 || fread(dst, 1, n, r->fp) != n)
        return serialized_fail(r, PBDR_ERROR_IO, "read error in %s", what);
    return PBDR_OK;
}

/* Refills the output buffer from the zlib stream. */
static pbdr_status inflate_more(serialized_reader *r, const char *what)
{
    r->out_pos = r->out_len = 0;
    r->zs.next_out = r->out;
    r->zs.avail_out = (uInt)CHUNK_BYTES;
    while (r->zs.avail_out == CHUNK_BYTES) {
        if (r->stream_end)
            return serialized_fail(r, PBDR_ERROR_PARSE, "the compressed data ends inside %s (truncated or corrupt)",
                                   what);
        if (r->zs.avail_in == 0) {
            if (r->compressed_left == 0)
                return serialized_fail(r, PBDR_ERROR_PARSE, "file ends inside %s (truncated)", what);
            size_t n = r->compressed_left < CHUNK_BYTES ? (size_t)r->compressed_left : CHUNK_BYTES;
            if (fread(r->in, 1, n, r->fp) != n)
                return serialized_fail(r, PBDR_ERROR_IO, "read error in %s", what);
            r->compressed_left -= n;
            r->zs.next_in = r->in;
            r->zs.avail_in = (uInt)n;
        }
        int ret = inflate(&r->zs, Z_NO_FLUSH);
        if (ret == Z_STREAM_END)
            r->stream_end = true;
        else if (ret == Z_MEM_ERROR)
            return serialized_fail(r, PBDR_ERROR_OUT_OF_MEMORY, "out of memory in zlib");
        else if (ret != Z_OK && ret != Z_BUF_ERROR)
            return serialized_fail(r, PBDR_ERROR_PARSE, "corrupt compressed data in %s (zlib: %s)", what,
                                   r->zs.msg ? r->zs.msg : "error");
    }
    r->out_len = CHUNK_BYTES - r->zs.avail_out;
    return PBDR_OK;
}

/* Copies the next n decompressed bytes to dst (NULL: discards them). */
static pbdr_status zread(serialized_reader *r, void *dst, size_t n, const char *what)
{
    unsigned char *d = dst;
    while (n > 0) {
        if (r->out_pos == r->out_len) {
            pbdr_status st = inflate_more(r, what);
            if (st != PBDR_OK)
                return st;
        }
        size_t k = r->out_len - r->out_pos < n ? r->out_len - r->out_pos : n;
        if (d) {
            memcpy(d, r->out + r->out_pos, k);
            d += k;
        }
        r->out_pos += k;
        n -= k;
    }
    return PBDR_OK;
}

static bool host_little_endian(void)
{
    const uint16_t one = 1;
    unsigned char first;
    memcpy(&first, &one, 1);
    return first == 1;
}

static void swap_bytes(unsigned char *p, size_t count, size_t size)
{
    for (size_t i = 0; i < count; i++, p += size)
        for (size_t j = 0; j < size / 2; j++) {
            unsigned char c = p[j];
            p[j] = p[size - 1 - j];
            p[size - 1 - j] = c;
        }
}

/* Reads count floats stored in single or double precision into dst as
 * floats (NULL: skips them); every value must be finite. */
static pbdr_status read_floats(serialized_reader *r, bool dp, float *dst, size_t count, const char *what)
{
    unsigned char chunk[CHUNK_BYTES];
    size_t size = dp ? 8 : 4, per_chunk = CHUNK_BYTES / size;
    for (size_t done = 0; done < count;) {
        size_t n = count - done < per_chunk ? count - done : per_chunk;
        pbdr_status st = zread(r, chunk, n * size, what);
        if (st != PBDR_OK)
            return st;
        if (!host_little_endian())
            swap_bytes(chunk, n, size);
        for (size_t i = 0; i < n; i++) {
            float v;
            if (dp) {
                double d;
                memcpy(&d, chunk + 8 * i, 8);
                v = (float)d;
            } else {
                memcpy(&v, chunk + 4 * i, 4);
            }
            if (!isfinite(v))
                return serialized_fail(r, PBDR_ERROR_NUMERIC, "non-finite value in %s (entry %zu)", what, done + i);
            if (dst)
                dst[done + i] = v;
        }
        done += n;
    }
    return PBDR_OK;
}

/* Finds where mesh shape_index starts (its magic) and where its data may end. */
static pbdr_status locate_mesh(serialized_reader *r, int version, int64_t shape_index, uint64_t *begin,
                               uint64_t *end)
{
    *begin = 0;
    *end = r->file_size;
    /* Like Mitsuba, the first mesh is read from the start without the
     * dictionary (a file of one mesh needs none). */
    if (shape_index == 0)
        return PBDR_OK;
    unsigned char b[8];
    pbdr_status st;
    if (r->file_size < 8 || (st = read_at(r, r->file_size - 4, b, 4, "the end-of-file dictionary")) != PBDR_OK)
        return r->file_size < 8 ? serialized_fail(r, PBDR_ERROR_PARSE, "no end-of-file dictionary (file too short)")
                                : st;
    uint64_t count = le32(b);
    size_t entry = version == 3 ? 4 : 8;
    if (count == 0 || count * entry > r->file_size - 4)
        return serialized_fail(r, PBDR_ERROR_PARSE,
                               "the end-of-file dictionary announces %llu meshes, which do not fit in the %llu-byte "
                               "file (corrupt dictionary)",
                               (unsigned long long)count, (unsigned long long)r->file_size);
    if ((uint64_t)shape_index >= count)
        return serialized_fail(r, PBDR_ERROR_INVALID_ARGUMENT,
                               "shape_index %lld is out of range: the file holds %llu meshes (0..%llu)",
                               (long long)shape_index, (unsigned long long)count, (unsigned long long)count - 1);
    uint64_t dict = r->file_size - 4 - count * entry;
    uint64_t at = dict + (uint64_t)shape_index * entry;
    if ((st = read_at(r, at, b, entry, "the end-of-file dictionary")) != PBDR_OK)
        return st;
    *begin = entry == 4 ? le32(b) : le64(b);
    *end = dict;
    if ((uint64_t)shape_index + 1 < count) {
        if ((st = read_at(r, at + entry, b, entry, "the end-of-file dictionary")) != PBDR_OK)
            return st;
        uint64_t next = entry == 4 ? le32(b) : le64(b);
        if (next > *begin && next < *end)
            *end = next;
    }
    if (*begin + 4 > *end)
        return serialized_fail(r, PBDR_ERROR_PARSE,
                               "the dictionary places mesh %lld at offset %llu, outside the file's mesh data "
                               "(corrupt dictionary)",
                               (long long)shape_index, (unsigned long long)*begin);
    return PBDR_OK;
}

/* Every count must fit in what the compressed bytes can expand to. */
static pbdr_status check_counts(serialized_reader *r, uint64_t vc, uint64_t fc, uint32_t flags)
{
    if (vc > MESH_MAX_VERTICES)
        return serialized_fail(r, PBDR_ERROR_LIMIT, "the mesh announces %llu vertices, more than the %zu supported",
                               (unsigned long long)vc, MESH_MAX_VERTICES);
    if (fc > MESH_MAX_FACES)
        return serialized_fail(r, PBDR_ERROR_LIMIT, "the mesh announces %llu triangles, more than the %zu supported",
                               (unsigned long long)fc, MESH_MAX_FACES);
    uint64_t lanes = 3 + (flags & SERIALIZED_HAS_NORMALS ? 3 : 0) + (flags & SERIALIZED_HAS_TEXCOORDS ? 2 : 0) +
                     (flags & SERIALIZED_HAS_COLORS ? 3 : 0);
    uint64_t need = vc * lanes * (flags & SERIALIZED_DOUBLE_PRECISION ? 8 : 4) + fc * 12;
    uint64_t compressed = r->compressed_left + r->zs.avail_in, buffered = r->out_len - r->out_pos;
    /* zlib may also hold up to a match (258 bytes) of output it has not written yet */
    if (need > buffered + 4096 && (need - buffered - 4096) / DEFLATE_MAX_RATIO > compressed)
        return serialized_fail(r, PBDR_ERROR_PARSE,
                               "the mesh announces %llu vertices and %llu triangles (%llu bytes), more than its %llu "
                               "compressed bytes can hold (truncated or corrupt file)",
                               (unsigned long long)vc, (unsigned long long)fc, (unsigned long long)need,
                               (unsigned long long)compressed);
    return PBDR_OK;
}

static pbdr_status read_mesh(serialized_reader *r, int version, mesh_data *out)
{
    unsigned char b[16];
    pbdr_status st = zread(r, b, 4, "the mesh header");
    if (st != PBDR_OK)
        return st;
    uint32_t flags = le32(b);
    if (flags & ~(uint32_t)SERIALIZED_KNOWN_FLAGS)
        return serialized_fail(r, PBDR_ERROR_PARSE, "unknown flags 0x%x in the mesh header (corrupt file?)",
                               flags & ~(uint32_t)SERIALIZED_KNOWN_FLAGS);
    if (version == 4) {
        /* the shape's name: pbdr names shapes by their XML id */
        size_t len = 0;
        for (;;) {
            if ((st = zread(r, b, 1, "the shape name")) != PBDR_OK)
                return st;
            if (b[0] == 0)
                break;
            if (++len > MAX_NAME_BYTES)
                return serialized_fail(r, PBDR_ERROR_PARSE, "the shape name is longer than %zu bytes (corrupt file?)",
                                       MAX_NAME_BYTES);
        }
    }
    if ((st = zread(r, b, 16, "the mesh header")) != PBDR_OK)
        return st;
    uint64_t vc = le64(b), fc = le64(b + 8);
    if ((st = check_counts(r, vc, fc, flags)) != PBDR_OK)
        return st;
    bool dp = (flags & SERIALIZED_DOUBLE_PRECISION) != 0;
    size_t n = (size_t)vc, f = (size_t)fc, alloc_n = n ? n : 1;
    out->vertex_count = n;
    out->face_count = f;
    out->face_normals = (flags & SERIALIZED_FACE_NORMALS) != 0;
    out->positions = malloc(alloc_n * 3 * sizeof(float));
    out->normals = flags & SERIALIZED_HAS_NORMALS ? malloc(alloc_n * 3 * sizeof(float)) : NULL;
    out->uvs = flags & SERIALIZED_HAS_TEXCOORDS ? malloc(alloc_n * 2 * sizeof(float)) : NULL;
    out->colors = flags & SERIALIZED_HAS_COLORS ? malloc(alloc_n * 3 * sizeof(float)) : NULL;
    out->indices = malloc((f ? f : 1) * 3 * sizeof(uint32_t));
    if (!out->positions || !out->indices || (flags & SERIALIZED_HAS_NORMALS && !out->normals) ||
        (flags & SERIALIZED_HAS_TEXCOORDS && !out->uvs) || (flags & SERIALIZED_HAS_COLORS && !out->colors))
        return serialized_fail(r, PBDR_ERROR_OUT_OF_MEMORY, "out of memory for %zu vertices and %zu triangles", n,
                               f);
    if ((st = read_floats(r, dp, out->positions, 3 * n, "the vertex positions")) != PBDR_OK ||
        (out->normals && (st = read_floats(r, dp, out->normals, 3 * n, "the vertex normals")) != PBDR_OK) ||
        (out->uvs && (st = read_floats(r, dp, out->uvs, 2 * n, "the texture coordinates")) != PBDR_OK) ||
        (out->colors && (st = read_floats(r, dp, out->colors, 3 * n, "the vertex colours")) != PBDR_OK))
        return st;
    /* Indices are 32-bit: the format's 64-bit variant (for more than 2^32
     * vertices) lies beyond MESH_MAX_VERTICES. */
    if ((st = zread(r, out->indices, 12 * f, "the triangle indices")) != PBDR_OK)
        return st;
    if (!host_little_endian())
        swap_bytes((unsigned char *)out->indices, 3 * f, 4);
    for (size_t i = 0; i < 3 * f; i++)
        if (out->indices[i] >= n)
            return serialized_fail(r, PBDR_ERROR_PARSE, "triangle %zu: vertex index %u out of range (%zu vertices)",
                                   i / 3, (unsigned)out->indices[i], n);
    if (out->colors) {
        /* Mitsuba 3 reads and drops a serialized mesh's colours; pbdr keeps
         * them as the vertex_color attribute (as PLY colours are). */
        pbdr_status st2 = mesh_add_attribute(r->ctx, out, "vertex_color", 3, out->colors);
        if (st2 != PBDR_OK)
            return st2;
    }
    return PBDR_OK;
}

pbdr_status mesh_load_serialized(pbdr_context *ctx, const char *path, int64_t shape_index, mesh_data *out)
{
    if (!path || !out)
        return pbdr_fail(ctx, PBDR_ERROR_INVALID_ARGUMENT, "mesh_load_serialized: NULL argument");
    memset(out, 0, sizeof *out);
    if (shape_index < 0)
        return pbdr_fail(ctx, PBDR_ERROR_INVALID_ARGUMENT, "%s: shape_index %lld must be nonnegative", path,
                         (long long)shape_index);
    serialized_reader *r = calloc(1, sizeof *r);
    if (!r)
        return pbdr_fail(ctx, PBDR_ERROR_OUT_OF_MEMORY, "%s: out of memory", path);
    r->ctx = ctx;
    r->path = path;
    pbdr_status st = PBDR_OK;
    struct stat sb;
    if (!(r->fp = fopen(path, "rb")))
        st = pbdr_fail(ctx, PBDR_ERROR_IO, "%s: cannot open file: %s", path, strerror(errno));
    else if (fstat(fileno(r->fp), &sb) != 0 || !S_ISREG(sb.st_mode))
        st = pbdr_fail(ctx, PBDR_ERROR_IO, "%s: not a regular file", path);
    unsigned char head[4];
    int version = 0;
    if (st == PBDR_OK) {
        r->file_size = (uint64_t)sb.st_size;
        if (r->file_size < 4)
            st = serialized_fail(r, PBDR_ERROR_PARSE, "not a serialized mesh (file of %llu bytes)",
                                 (unsigned long long)r->file_size);
        else
            st = read_at(r, 0, head, 4, "the file header");
    }
    if (st == PBDR_OK) {
        version = le16(head + 2);
        if (le16(head) != SERIALIZED_MAGIC)
            st = serialized_fail(r, PBDR_ERROR_PARSE, "not a serialized mesh (magic 0x%04x, expected 0x%04x)",
                                 le16(head), SERIALIZED_MAGIC);
        else if (version != 3 && version != 4)
            st = serialized_fail(r, PBDR_ERROR_UNSUPPORTED,
                                 "serialized format version %d is not supported (Mitsuba 3 reads versions 3 and 4)",
                                 version);
    }
    uint64_t begin = 0, end = 0;
    if (st == PBDR_OK)
        st = locate_mesh(r, version, shape_index, &begin, &end);
    if (st == PBDR_OK && shape_index != 0) {
        /* Each mesh repeats the file's header. */
        unsigned char sub[4];
        if ((st = read_at(r, begin, sub, 4, "a mesh header")) == PBDR_OK && memcmp(sub, head, 4) != 0)
            st = serialized_fail(r, PBDR_ERROR_PARSE,
                                 "the dictionary's offset %llu for mesh %lld does not point at a mesh header "
                                 "(corrupt dictionary)",
                                 (unsigned long long)begin, (long long)shape_index);
    }
    if (st == PBDR_OK) {
        r->compressed_left = end - begin - 4;
        if (fseeko(r->fp, (off_t)(begin + 4), SEEK_SET) != 0)
            st = serialized_fail(r, PBDR_ERROR_IO, "cannot seek to mesh %lld", (long long)shape_index);
        else if (inflateInit(&r->zs) != Z_OK)
            st = serialized_fail(r, PBDR_ERROR_OUT_OF_MEMORY, "cannot initialise zlib");
        else
            r->zs_ready = true;
    }
    if (st == PBDR_OK)
        st = read_mesh(r, version, out);
    if (r->zs_ready)
        inflateEnd(&r->zs);
    if (r->fp)
        fclose(r->fp);
    free(r);
    if (st != PBDR_OK)
        mesh_data_free(out);
    return st;
}

/* `pbdr grad`'s inputs and outputs (see grad_io.h). */
#include "grad_io.h"

#include <errno.h>
#include <math.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <unistd.h>

#include "core/fileio.h"
#include "media/grid_io.h"

/* --------------------------------------------------------------- names */

/* Edit distance (insertions, deletions, substitutions) between two names. */
static size_t edit_distance(const char *a, const char *b)
{
    size_t na = strlen(a), nb = strlen(b);
    size_t *row = malloc((nb + 1) * sizeof *row);
    if (!row)
        return na > nb ? na : nb;
    for (size_t j = 0; j <= nb; j++)
        row[j] = j;
    for (size_t i = 1; i <= na; i++) {
        size_t diag = row[0];
        row[0] = i;
        for (size_t j = 1; j <= nb; j++) {
            size_t up = row[j], best = diag + (a[i - 1] != b[j - 1]);
            if (up + 1 < best)
                best = up + 1;
            if (row[j - 1] + 1 < best)
                best = row[j - 1] + 1;
            row[j] = best;
            diag = up;
        }
    }
    size_t d = row[nb];
    free(row);
    return d;
}

/* Scenes with at most this many parameters list them all in the error. */
#define LIST_ALL_NAMES 8
#define CLOSE_NAMES 5

static pbdr_status unknown_param(pbdr_context *ctx, const param_registry *reg, const char *name)
{
    if (reg->count == 0)
        return pbdr_fail(ctx, PBDR_ERROR_INVALID_ARGUMENT, "no parameter '%s': the scene has no parameters", name);
    char list[1024] = "";
    size_t len = 0;
    const char *how = "the scene's parameters are";
    if (reg->count <= LIST_ALL_NAMES) {
        for (size_t i = 0; i < reg->count && len < sizeof list; i++)
            len += (size_t)snprintf(list + len, sizeof list - len, "%s%s", i ? ", " : "", reg->items[i].name);
    } else {
        /* The CLOSE_NAMES nearest keys (aliases count as the parameter's key). */
        size_t best[CLOSE_NAMES], dist[CLOSE_NAMES], found = 0;
        for (size_t i = 0; i < reg->count; i++) {
            const param *p = &reg->items[i];
            size_t d = edit_distance(name, p->name);
            for (size_t k = 0; k < p->alias_count; k++) {
                size_t da = edit_distance(name, p->aliases[k]);
                d = da < d ? da : d;
            }
            size_t at = found < CLOSE_NAMES ? found++ : CLOSE_NAMES;
            if (at == CLOSE_NAMES) {
                if (d >= dist[CLOSE_NAMES - 1])
                    continue;
                at = CLOSE_NAMES - 1;
            }
            while (at > 0 && dist[at - 1] > d) {
                best[at] = best[at - 1];
                dist[at] = dist[at - 1];
                at--;
            }
            best[at] = i;
            dist[at] = d;
        }
        for (size_t i = 0; i < found && len < sizeof list; i++)
            len += (size_t)snprintf(list + len, sizeof list - len, "%s%s", i ? ", " : "", reg->items[best[i]].name);
        how = "closest names";
    }
    return pbdr_fail(ctx, PBDR_ERROR_INVALID_ARGUMENT, "no parameter '%s' (%s: %s; see pbdr info --params)", name,
                     how, list);
}

pbdr_status grad_resolve_params(pbdr_context *ctx, const pbdr_scene *sc, const char *const *names, size_t n,
                                param **out)
{
    for (size_t i = 0; i < n; i++) {
        out[i] = params_find(&sc->params, names[i]);
        if (!out[i])
            return unknown_param(ctx, &sc->params, names[i]);
        for (size_t k = 0; k < i; k++)
            if (out[k] == out[i])
                return pbdr_fail(ctx, PBDR_ERROR_INVALID_ARGUMENT, "--param '%s' names the same parameter as '%s'",
                                 names[i], names[k]);
    }
    return PBDR_OK;
}

/* ------------------------------------------------------- target, folder */

pbdr_status grad_read_target(pbdr_context *ctx, const char *path, int width, int height, image *out)
{
    pbdr_status st = image_read(ctx, path, out);
    if (st != PBDR_OK)
        return st;
    if (out->width != width || out->height != height) {
        st = pbdr_fail(ctx, PBDR_ERROR_INVALID_ARGUMENT, "%s: the target is %dx%d but the sensor renders %dx%d",
                       path, out->width, out->height, width, height);
    } else if (out->channels < 3) {
        st = pbdr_fail(ctx, PBDR_ERROR_INVALID_ARGUMENT, "%s: the target has %d channel%s; RGB is needed", path,
                       out->channels, out->channels == 1 ? "" : "s");
    } else if (out->srgb_encoded) {
        for (size_t i = 0; i < (size_t)out->width * out->height; i++)
            for (int c = 0; c < 3; c++)
                out->data[i * (size_t)out->channels + (size_t)c] =
                    srgb_to_linear(out->data[i * (size_t)out->channels + (size_t)c]);
        out->srgb_encoded = 0;
    }
    if (st == PBDR_OK)
        st = image_check_finite(ctx, path, out);
    if (st != PBDR_OK)
        image_free(out);
    return st;
}

pbdr_status grad_prepare_outdir(pbdr_context *ctx, const char *outdir)
{
    struct stat s;
    if (stat(outdir, &s) != 0) {
        if (mkdir(outdir, 0777) != 0)
            return pbdr_fail(ctx, PBDR_ERROR_IO, "%s: cannot create the output folder: %s", outdir, strerror(errno));
        return PBDR_OK;
    }
    if (!S_ISDIR(s.st_mode))
        return pbdr_fail(ctx, PBDR_ERROR_IO, "%s: the output folder is not a folder", outdir);
    if (access(outdir, W_OK | X_OK) != 0)
        return pbdr_fail(ctx, PBDR_ERROR_IO, "%s: cannot write into the output folder: %s", outdir, strerror(errno));
    return PBDR_OK;
}

/* ------------------------------------------------------------- shapes */

/* Grid parameters are owned by their grid (transport/scene_load.c registers
 * sigma_t.data and albedo.data with the grid as owner). */
static int param_channels(const param *p)
{
    switch (p->kind) {
    case PBDR_PARAM_RGB:
    case PBDR_PARAM_TEXTURE:
        return 3;
    case PBDR_PARAM_GRID:
        return ((const grid *)p->owner)->channels;
    case PBDR_PARAM_ARRAY: {
        int last = 0;
        for (int a = 0; a < 3; a++)
            if (p->shape[a] > 0)
                last = p->shape[a];
        return last == 3 && p->size % 3 == 0 ? 3 : 1;
    }
    case PBDR_PARAM_FLOAT:
    default:
        return 1;
    }
}

/* The logical shape (as .npy and grad.json give it); returns the rank. */
static int param_shape(const param *p, size_t shape[4])
{
    switch (p->kind) {
    case PBDR_PARAM_FLOAT:
        shape[0] = 1;
        return 1;
    case PBDR_PARAM_RGB:
        shape[0] = 3;
        return 1;
    case PBDR_PARAM_GRID: {
        const grid *g = p->owner;
        for (int a = 0; a < 3; a++)
            shape[a] = (size_t)g->res[a];
        if (g->channels == 1)
            return 3;
        shape[3] = (size_t)g->channels;
        return 4;
    }
    default: {
        int rank = 0;
        size_t total = 1;
        for (int a = 0; a < 3; a++)
            if (p->shape[a] > 0) {
                shape[rank++] = (size_t)p->shape[a];
                total *= (size_t)p->shape[a];
            }
        if (rank == 0 || total != p->size) {
            shape[0] = p->size;
            rank = 1;
        }
        return rank;
    }
    }
}

/* Calls fn(offset, user) for each stored voxel of g's extent, in the order
 * grid_save_vdb visits them (offsets into brick_data of the voxel's first channel). */
static void grid_for_each_voxel(const grid *g, void (*fn)(int64_t, void *), void *user)
{
    for (int bz = 0; bz < g->bricks[2]; bz++)
        for (int by = 0; by < g->bricks[1]; by++)
            for (int bx = 0; bx < g->bricks[0]; bx++) {
                if (g->brick_index[bx + (size_t)g->bricks[0] * (by + (size_t)g->bricks[1] * bz)] < 0)
                    continue;
                int x0 = bx * GRID_BRICK, y0 = by * GRID_BRICK, z0 = bz * GRID_BRICK;
                int x1 = x0 + GRID_BRICK < g->res[0] ? x0 + GRID_BRICK : g->res[0];
                int y1 = y0 + GRID_BRICK < g->res[1] ? y0 + GRID_BRICK : g->res[1];
                int z1 = z0 + GRID_BRICK < g->res[2] ? z0 + GRID_BRICK : g->res[2];
                for (int z = z0; z < z1; z++)
                    for (int y = y0; y < y1; y++)
                        for (int x = x0; x < x1; x++) {
                            int64_t off = grid_voxel_offset(g, g->origin[0] + x, g->origin[1] + y, g->origin[2] + z);
                            if (off >= 0)
                                fn(off, user);
                        }
            }
}

typedef struct voxel_sum {
    const float *grad;
    int channels;
    double *sums;
} voxel_sum;

static void add_voxel(int64_t off, void *user)
{
    voxel_sum *v = user;
    for (int c = 0; c < v->channels; c++)
        v->sums[c] += v->grad[off + c];
}

int grad_channel_sums(const grad_result *r, double sums[3])
{
    const param *p = r->p;
    int channels = param_channels(p);
    sums[0] = sums[1] = sums[2] = 0;
    if (r->grad && p->kind == PBDR_PARAM_GRID) {
        voxel_sum v = {r->grad, channels, sums};
        grid_for_each_voxel(p->owner, add_voxel, &v);
    } else if (r->grad) {
        for (size_t i = 0; i < p->size; i++)
            sums[i % (size_t)channels] += r->grad[i];
    } else {
        for (size_t i = 0; i < r->count; i++)
            sums[(r->indices ? r->indices[i] : i) % (size_t)channels] += r->values[i];
    }
    return channels;
}

/* -------------------------------------------------------------- files */

/* A file stem from a parameter name: keeps letters, digits, '.', '-', '_'
 * (so a key cannot point outside the folder). Caller frees. */
static char *file_stem(const char *name)
{
    char *s = strdup(name);
    if (!s)
        return NULL;
    for (char *c = s; *c; c++)
        if (!((*c >= 'a' && *c <= 'z') || (*c >= 'A' && *c <= 'Z') || (*c >= '0' && *c <= '9') || *c == '.' ||
              *c == '-' || *c == '_'))
            *c = '_';
    if (s[0] == '.')
        s[0] = '_';
    return s;
}

/* NumPy's .npy format, version 1.0: magic, version, a little-endian uint16
 * header length, a Python dict literal padded with spaces to a multiple of
 * 64 bytes (ending in '\n'), then the raw little-endian float32 data. */
typedef struct npy_written {
    const char *dict;         /* the dict literal, unpadded */
    size_t dict_len, header_len;
    const float *data;
    size_t n;
} npy_written;

static uint32_t float_bits(float v)
{
    uint32_t bits;
    memcpy(&bits, &v, sizeof bits);
    return bits;
}

/* Reads the file back as a .npy reader would and compares it with what was
 * meant: the header (magic, version, length, dict, padding) and every
 * value, bit for bit. */
static pbdr_status npy_verify(pbdr_context *ctx, const char *written, const char *path, void *user)
{
    const npy_written *w = user;
    size_t expect = 10 + w->header_len + 4 * w->n;
    char *bytes = NULL;
    size_t size = 0;
    pbdr_status st = file_read_all(ctx, written, expect, &bytes, &size);
    if (st != PBDR_OK)
        return pbdr_fail(ctx, PBDR_ERROR_IO, "%s: read-back check failed: the file is not %zu bytes long; nothing "
                         "was put in place", path, expect);
    const unsigned char *u = (const unsigned char *)bytes;
    const char *why = NULL;
    size_t header_len = size >= 10 ? (size_t)u[8] | (size_t)u[9] << 8 : 0;
    if (size != expect)
        why = "its length differs from what was written";
    else if (memcmp(bytes, "\x93NUMPY\x01\x00", 8) != 0)
        why = "no .npy 1.0 signature";
    else if (header_len != w->header_len || (10 + header_len) % 64 != 0 || bytes[10 + header_len - 1] != '\n')
        why = "the header length or its end is wrong";
    else if (memcmp(bytes + 10, w->dict, w->dict_len) != 0 ||
             strspn(bytes + 10 + w->dict_len, " ") != header_len - w->dict_len - 1)
        why = "the header differs from what was written";
    for (size_t i = 0; !why && i < w->n; i++) {
        const unsigned char *p = u + 10 + header_len + 4 * i;
        uint32_t got = (uint32_t)p[0] | (uint32_t)p[1] << 8 | (uint32_t)p[2] << 16 | (uint32_t)p[3] << 24;
        if (got != float_bits(w->data[i])) {
            float v;
            memcpy(&v, &got, sizeof v);
            st = pbdr_fail(ctx, PBDR_ERROR_IO, "%s: read-back check failed: value %zu reads as %.9g, %.9g was "
                           "written; nothing was put in place", path, i, (double)v, (double)w->data[i]);
            free(bytes);
            return st;
        }
    }
    free(bytes);
    if (why)
        return pbdr_fail(ctx, PBDR_ERROR_IO, "%s: read-back check failed: %s; nothing was put in place", path, why);
    return PBDR_OK;
}

pbdr_status write_npy(pbdr_context *ctx, const char *path, const float *data, size_t n, const size_t *shape,
                      int rank)
{
    char dict[256];
    int len = snprintf(dict, sizeof dict, "{'descr': '<f4', 'fortran_order': False, 'shape': (");
    for (int a = 0; a < rank; a++)
        len += snprintf(dict + len, sizeof dict - (size_t)len, "%zu%s", shape[a], rank == 1 || a + 1 < rank ? ", " : "");
    len += snprintf(dict + len, sizeof dict - (size_t)len, "), }");
    size_t total = 10 + (size_t)len + 1;
    size_t padded = (total + 63) / 64 * 64;
    size_t header_len = padded - 10;
    unsigned char head[10] = {0x93, 'N', 'U', 'M', 'P', 'Y', 1, 0, (unsigned char)(header_len & 0xff),
                              (unsigned char)(header_len >> 8)};
    atomic_file af;
    pbdr_status st = atomic_file_open(ctx, path, &af);
    if (st != PBDR_OK)
        return st;
    fwrite(head, 1, sizeof head, af.fp);
    fwrite(dict, 1, (size_t)len, af.fp);
    for (size_t i = 10 + (size_t)len; i + 1 < padded; i++)
        fputc(' ', af.fp);
    fputc('\n', af.fp);
    for (size_t i = 0; i < n; i++) {
        uint32_t bits = float_bits(data[i]);
        unsigned char le[4] = {(unsigned char)bits, (unsigned char)(bits >> 8), (unsigned char)(bits >> 16),
                               (unsigned char)(bits >> 24)};
        fwrite(le, 1, 4, af.fp);
    }
    if (ferror(af.fp)) {
        atomic_file_abort(&af);
        return pbdr_fail(ctx, PBDR_ERROR_IO, "%s: cannot write file", path);
    }
    npy_written w = {dict, (size_t)len, header_len, data, n};
    return atomic_file_commit_verified(ctx, &af, npy_verify, &w);
}

/* The gradient as a grid with the parameter grid's topology. */
static pbdr_status write_grid_vdb(pbdr_context *ctx, const char *path, const char *name, const param *p,
                                  const float *grad)
{
    grid g = *(const grid *)p->owner; /* shares brick_index; never freed */
    g.brick_data = (float *)grad;
    g.background[0] = g.background[1] = g.background[2] = 0.f;
    g.grad = NULL;
    return grid_save_vdb(ctx, path, name, &g);
}

static pbdr_status write_texture_exr(pbdr_context *ctx, const char *path, const param *p, const float *grad)
{
    image img = {.width = p->shape[1], .height = p->shape[0], .channels = 3, .data = (float *)grad};
    return image_write(ctx, path, &img);
}

/* --------------------------------------------------------------- JSON */

typedef struct json_out {
    FILE *fp;
    int nonfinite; /* a non-finite number was asked for */
} json_out;

static void json_string(json_out *j, const char *s)
{
    fputc('"', j->fp);
    for (const unsigned char *c = (const unsigned char *)s; *c; c++) {
        if (*c == '"' || *c == '\\')
            fprintf(j->fp, "\\%c", *c);
        else if (*c == '\n')
            fputs("\\n", j->fp);
        else if (*c == '\t')
            fputs("\\t", j->fp);
        else if (*c < 0x20 || *c == 0x7f)
            fprintf(j->fp, "\\u%04x", *c);
        else
            fputc(*c, j->fp);
    }
    fputc('"', j->fp);
}

static void json_number(json_out *j, double v)
{
    if (!isfinite(v)) {
        j->nonfinite = 1;
        fputs("0", j->fp);
        return;
    }
    fprintf(j->fp, "%.9g", v);
}

static const char *kind_name(pbdr_param_kind k)
{
    static const char *const names[] = {"float", "rgb", "texture", "grid", "array"};
    return (unsigned)k < sizeof names / sizeof names[0] ? names[k] : "array";
}

static void json_param(json_out *j, const grad_result *r, const char *file)
{
    const param *p = r->p;
    FILE *f = j->fp;
    fputs("    ", f);
    json_string(j, r->name);
    fprintf(f, ": {\"kind\": \"%s\", \"shape\": [", kind_name(p->kind));
    size_t shape[4];
    int rank = param_shape(p, shape);
    for (int a = 0; a < rank; a++)
        fprintf(f, "%s%zu", a ? ", " : "", shape[a]);
    fputs("]", f);
    int scalar = p->kind == PBDR_PARAM_FLOAT || p->kind == PBDR_PARAM_RGB;
    if (r->indices) {
        fputs(", \"indices\": [", f);
        for (size_t i = 0; i < r->count; i++)
            fprintf(f, "%s%zu", i ? ", " : "", r->indices[i]);
        fputs("]", f);
    }
    if (scalar || r->indices) {
        fputs(", \"value\": [", f);
        size_t n = r->grad ? p->size : r->count;
        for (size_t i = 0; i < n; i++) {
            fputs(i ? ", " : "", f);
            json_number(j, r->grad ? (double)r->grad[i] : r->values[i]);
        }
        fputs("]", f);
    }
    double sums[3];
    int channels = grad_channel_sums(r, sums);
    fputs(", \"sum\": [", f);
    for (int c = 0; c < channels; c++) {
        fputs(c ? ", " : "", f);
        json_number(j, sums[c]);
    }
    fputs("], \"file\": ", f);
    if (file)
        json_string(j, file);
    else
        fputs("null", f);
    if (!r->grad)
        fprintf(f, ", \"one_sided\": %s", r->one_sided ? "true" : "false");
    fputs("}", f);
}

static pbdr_status write_json(pbdr_context *ctx, const char *path, const grad_result *results, size_t n,
                              char *const *files, const grad_summary *s)
{
    atomic_file af;
    pbdr_status st = atomic_file_open(ctx, path, &af);
    if (st != PBDR_OK)
        return st;
    json_out j = {af.fp, 0};
    FILE *f = af.fp;
    fputs("{\n  \"loss\": ", f);
    json_number(&j, s->loss);
    fputs(",\n  \"loss_type\": ", f);
    json_string(&j, s->loss_name);
    fprintf(f, ",\n  \"spp\": %d,\n  \"seed\": %llu,\n  \"method\": ", s->spp, (unsigned long long)s->seed);
    json_string(&j, s->method);
    fputs(",\n  \"density\": ", f);
    json_string(&j, s->density);
    if (strcmp(s->method, "fd") == 0) {
        fputs(",\n  \"fd_step\": ", f);
        if (s->fd_step > 0)
            json_number(&j, s->fd_step);
        else
            fputs("null", f);
    }
    fputs(",\n  \"params\": {\n", f);
    for (size_t i = 0; i < n; i++) {
        json_param(&j, &results[i], files[i]);
        fputs(i + 1 < n ? ",\n" : "\n", f);
    }
    fprintf(f, "  },\n  \"nonfinite_dropped\": %llu,\n  \"seconds\": ", (unsigned long long)s->nonfinite_dropped);
    json_number(&j, s->seconds);
    fputs("\n}\n", f);
    if (j.nonfinite) {
        atomic_file_abort(&af);
        return pbdr_fail(ctx, PBDR_ERROR_NUMERIC, "%s: a gradient or the loss is not finite", path);
    }
    if (ferror(f)) {
        atomic_file_abort(&af);
        return pbdr_fail(ctx, PBDR_ERROR_IO, "%s: cannot write file", path);
    }
    return atomic_file_commit(ctx, &af);
}

pbdr_status grad_write_outputs(pbdr_context *ctx, const char *outdir, const grad_result *results, size_t n,
                               const grad_summary *summary)
{
    char *json_path = path_join(outdir, "grad.json");
    char **files = calloc(n ? n : 1, sizeof *files);   /* names inside outdir */
    char **written = calloc(n ? n : 1, sizeof *written); /* full paths, to undo */
    pbdr_status st = PBDR_OK;
    if (!json_path || !files || !written) {
        st = pbdr_fail(ctx, PBDR_ERROR_OUT_OF_MEMORY, "out of memory");
        goto done;
    }
    /* An old grad.json would describe the files about to be replaced. */
    if (unlink(json_path) != 0 && errno != ENOENT) {
        st = pbdr_fail(ctx, PBDR_ERROR_IO, "%s: cannot remove the old file: %s", json_path, strerror(errno));
        goto done;
    }
    for (size_t i = 0; i < n && st == PBDR_OK; i++) {
        const grad_result *r = &results[i];
        const param *p = r->p;
        if (!r->grad || p->kind == PBDR_PARAM_FLOAT || p->kind == PBDR_PARAM_RGB)
            continue;
        const char *ext = p->kind == PBDR_PARAM_GRID ? ".vdb" : (p->kind == PBDR_PARAM_TEXTURE ? ".exr" : ".npy");
        char *stem = file_stem(r->name);
        size_t len = stem ? strlen(stem) + 5 : 0;
        files[i] = stem ? malloc(len) : NULL;
        if (!files[i]) {
            free(stem);
            st = pbdr_fail(ctx, PBDR_ERROR_OUT_OF_MEMORY, "out of memory");
            break;
        }
        snprintf(files[i], len, "%s%s", stem, ext);
        free(stem);
        for (size_t k = 0; k < i; k++)
            if (files[k] && strcmp(files[k], files[i]) == 0) {
                /* Two keys that differ only in characters a file name cannot hold. */
                st = pbdr_fail(ctx, PBDR_ERROR_INVALID_ARGUMENT, "'%s' and '%s' would both be written to %s",
                               results[k].name, r->name, files[i]);
                break;
            }
        if (st != PBDR_OK)
            break;
        char *path = path_join(outdir, files[i]);
        if (!path) {
            st = pbdr_fail(ctx, PBDR_ERROR_OUT_OF_MEMORY, "out of memory");
            break;
        }
        for (size_t k = 0; k < p->size; k++)
            if (!isfinite(r->grad[k])) {
                st = pbdr_fail(ctx, PBDR_ERROR_NUMERIC, "'%s': the gradient is not finite at entry %zu", r->name, k);
                break;
            }
        if (st == PBDR_OK) {
            if (p->kind == PBDR_PARAM_GRID) {
                st = write_grid_vdb(ctx, path, r->name, p, r->grad);
            } else if (p->kind == PBDR_PARAM_TEXTURE) {
                st = write_texture_exr(ctx, path, p, r->grad);
            } else {
                size_t shape[4];
                int rank = param_shape(p, shape);
                st = write_npy(ctx, path, r->grad, p->size, shape, rank);
            }
        }
        if (st == PBDR_OK)
            written[i] = path;
        else
            free(path);
    }
    if (st == PBDR_OK)
        st = write_json(ctx, json_path, results, n, files, summary);
    if (st != PBDR_OK)
        for (size_t i = 0; i < n; i++)
            if (written[i])
                unlink(written[i]);
done:
    for (size_t i = 0; files && i < n; i++)
        free(files[i]);
    for (size_t i = 0; written && i < n; i++)
        free(written[i]);
    free(files);
    free(written);
    free(json_path);
    return st;
}

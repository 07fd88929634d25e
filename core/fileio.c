#include "fileio.h"

#include <ctype.h>
#include <errno.h>
#include <fcntl.h>
#include <stdatomic.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <unistd.h>

static atomic_uint temp_counter;

pbdr_status atomic_file_open(pbdr_context *ctx, const char *path, atomic_file *af)
{
    memset(af, 0, sizeof *af);
    size_t n = strlen(path) + 64;
    af->final_path = strdup(path);
    af->temp_path = malloc(n);
    if (!af->final_path || !af->temp_path) {
        atomic_file_abort(af);
        return pbdr_fail(ctx, PBDR_ERROR_OUT_OF_MEMORY, "%s: out of memory", path);
    }
    snprintf(af->temp_path, n, "%s.tmp.%ld.%u", path, (long)getpid(),
             atomic_fetch_add(&temp_counter, 1));
    int fd = open(af->temp_path, O_WRONLY | O_CREAT | O_EXCL | O_CLOEXEC, 0644);
    if (fd < 0 || !(af->fp = fdopen(fd, "wb"))) {
        int e = errno;
        if (fd >= 0)
            close(fd);
        free(af->final_path);
        free(af->temp_path);
        memset(af, 0, sizeof *af);
        return pbdr_fail(ctx, PBDR_ERROR_IO, "%s: cannot create file: %s", path, strerror(e));
    }
    return PBDR_OK;
}

static void atomic_file_clear(atomic_file *af)
{
    free(af->final_path);
    free(af->temp_path);
    memset(af, 0, sizeof *af);
}

pbdr_status atomic_file_commit(pbdr_context *ctx, atomic_file *af)
{
    int ok = af->fp != NULL;
    if (ok && fflush(af->fp) != 0)
        ok = 0;
    if (ok && fsync(fileno(af->fp)) != 0)
        ok = 0;
    int e = errno;
    if (af->fp && fclose(af->fp) != 0 && ok) {
        ok = 0;
        e = errno;
    }
    af->fp = NULL;
    if (ok && rename(af->temp_path, af->final_path) != 0) {
        ok = 0;
        e = errno;
    }
    if (!ok) {
        unlink(af->temp_path);
        pbdr_fail(ctx, PBDR_ERROR_IO, "%s: cannot write file: %s", af->final_path, strerror(e));
        atomic_file_clear(af);
        return PBDR_ERROR_IO;
    }
    atomic_file_clear(af);
    return PBDR_OK;
}

void atomic_file_abort(atomic_file *af)
{
    if (af->fp)
        fclose(af->fp);
    if (af->temp_path)
        unlink(af->temp_path);
    atomic_file_clear(af);
}

pbdr_status file_read_all(pbdr_context *ctx, const char *path, size_t max_bytes, char **out,
                          size_t *out_size)
{
    *out = NULL;
    if (out_size)
        *out_size = 0;
    FILE *fp = fopen(path, "rb");
    if (!fp)
        return pbdr_fail(ctx, PBDR_ERROR_IO, "%s: cannot open file: %s", path, strerror(errno));
    struct stat st;
    if (fstat(fileno(fp), &st) != 0 || !S_ISREG(st.st_mode)) {
        fclose(fp);
        return pbdr_fail(ctx, PBDR_ERROR_IO, "%s: not a regular file", path);
    }
    if ((unsigned long long)st.st_size > max_bytes) {
        fclose(fp);
        return pbdr_fail(ctx, PBDR_ERROR_LIMIT, "%s: file is %lld bytes, more than the %zu allowed",
                         path, (long long)st.st_size, max_bytes);
    }
    size_t size = (size_t)st.st_size;
    char *buf = malloc(size + 1);
    if (!buf) {
        fclose(fp);
        return pbdr_fail(ctx, PBDR_ERROR_OUT_OF_MEMORY, "%s: out of memory", path);
    }
    size_t got = fread(buf, 1, size, fp);
    int err = ferror(fp);
    fclose(fp);
    if (got != size || err) {
        free(buf);
        return pbdr_fail(ctx, PBDR_ERROR_IO, "%s: read error", path);
    }
    buf[size] = '\0';
    *out = buf;
    if (out_size)
        *out_size = size;
    return PBDR_OK;
}

char *path_join(const char *dir, const char *name)
{
    if (name[0] == '/' || !dir || !dir[0] || strcmp(dir, ".") == 0)
        return strdup(name);
    size_t n = strlen(dir) + strlen(name) + 2;
    char *p = malloc(n);
    if (p)
        snprintf(p, n, "%s/%s", dir, name);
    return p;
}

char *path_dirname(const char *path)
{
    const char *slash = strrchr(path, '/');
    if (!slash)
        return strdup(".");
    if (slash == path)
        return strdup("/");
    return strndup(path, (size_t)(slash - path));
}

const char *path_extension(const char *path, char *buf, size_t size)
{
    const char *slash = strrchr(path, '/');
    const char *dot = strrchr(slash ? slash : path, '.');
    size_t i = 0;
    if (dot && size > 0)
        for (dot++; *dot && i + 1 < size; dot++)
            buf[i++] = (char)tolower((unsigned char)*dot);
    if (size > 0)
        buf[i] = '\0';
    return buf;
}

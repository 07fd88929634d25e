#include "fileio.h"

#include <ctype.h>
#include <errno.h>
#include <fcntl.h>
#include <stdatomic.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <unistd.h>

#include <zlib.h>

static atomic_uint temp_counter;

struct atomic_file_sum {
    int fd;
    uint64_t bytes;
    uint32_t crc;
};

/* fp is a stdio stream over the descriptor whose writes pass through here,
 * so that commit knows the exact bytes a writer produced. */
static ssize_t sum_write(void *cookie, const char *buf, size_t size)
{
    atomic_file_sum *s = cookie;
    size_t done = 0;
    while (done < size) {
        ssize_t n = write(s->fd, buf + done, size - done);
        if (n < 0 && errno == EINTR)
            continue;
        if (n <= 0)
            return done ? (ssize_t)done : -1;
        /* zlib's crc32 takes uInt lengths; n is at most SSIZE_MAX. */
        for (size_t k = 0; k < (size_t)n;) {
            uInt part = (size_t)n - k > (1u << 30) ? (1u << 30) : (uInt)((size_t)n - k);
            s->crc = (uint32_t)crc32(s->crc, (const Bytef *)buf + done + k, part);
            k += part;
        }
        s->bytes += (uint64_t)n;
        done += (size_t)n;
    }
    return (ssize_t)done;
}

/* The descriptor outlives the stream: commit fsyncs and re-reads it. */
static int sum_close(void *cookie)
{
    (void)cookie;
    return 0;
}

static void atomic_file_clear(atomic_file *af)
{
    if (af->sum && af->fd >= 0) /* only a file atomic_file_open made has a descriptor */
        close(af->fd);
    free(af->final_path);
    free(af->temp_path);
    free(af->previous_path);
    free(af->sum);
    memset(af, 0, sizeof *af);
    af->fd = -1;
}

pbdr_status atomic_file_open(pbdr_context *ctx, const char *path, atomic_file *af)
{
    memset(af, 0, sizeof *af);
    af->fd = -1;
    size_t n = strlen(path) + 64;
    af->final_path = strdup(path);
    af->temp_path = malloc(n);
    af->sum = calloc(1, sizeof *af->sum);
    if (!af->final_path || !af->temp_path || !af->sum) {
        atomic_file_clear(af);
        return pbdr_fail(ctx, PBDR_ERROR_OUT_OF_MEMORY, "%s: out of memory", path);
    }
    snprintf(af->temp_path, n, "%s.tmp.%ld.%u", path, (long)getpid(),
             atomic_fetch_add(&temp_counter, 1));
    af->fd = open(af->temp_path, O_RDWR | O_CREAT | O_EXCL | O_CLOEXEC, 0644);
    if (af->fd < 0) {
        int e = errno;
        atomic_file_clear(af);
        return pbdr_fail(ctx, PBDR_ERROR_IO, "%s: cannot create file: %s", path, strerror(e));
    }
    af->sum->fd = af->fd;
    af->sum->crc = (uint32_t)crc32(0L, Z_NULL, 0);
    cookie_io_functions_t io = {.read = NULL, .write = sum_write, .seek = NULL, .close = sum_close};
    af->fp = fopencookie(af->sum, "w", io);
    if (!af->fp) {
        unlink(af->temp_path);
        atomic_file_clear(af);
        return pbdr_fail(ctx, PBDR_ERROR_OUT_OF_MEMORY, "%s: out of memory", path);
    }
    /* Large writes (grids, checkpoints) go through in few system calls. */
    setvbuf(af->fp, NULL, _IOFBF, (size_t)1 << 16);
    return PBDR_OK;
}

pbdr_status atomic_file_keep_previous(pbdr_context *ctx, atomic_file *af, const char *previous_path)
{
    free(af->previous_path);
    af->previous_path = strdup(previous_path);
    if (!af->previous_path)
        return pbdr_fail(ctx, PBDR_ERROR_OUT_OF_MEMORY, "%s: out of memory", af->final_path);
    return PBDR_OK;
}

/* Test hook (pbdr_context.test_corrupt_outputs): flips the bits of the
 * middle byte of the finished file, as a failing disk would (mode 1), or as
 * a wrong encoder would, whose bytes went through fp as they are (mode 2:
 * the sum is updated too), so that the tests see the checks catch it. */
static void corrupt_for_test(atomic_file_sum *sum, int mode)
{
    struct stat st;
    unsigned char b;
    if (fstat(sum->fd, &st) != 0 || st.st_size == 0)
        return;
    off_t at = st.st_size / 2;
    if (pread(sum->fd, &b, 1, at) != 1)
        return;
    b ^= 0xff;
    if (pwrite(sum->fd, &b, 1, at) != 1 || mode != 2 || (uint64_t)st.st_size != sum->bytes)
        return;
    unsigned char *all = malloc((size_t)st.st_size);
    if (all && pread(sum->fd, all, (size_t)st.st_size, 0) == st.st_size)
        sum->crc = (uint32_t)crc32(crc32(0L, Z_NULL, 0), all, (uInt)st.st_size);
    free(all);
}

/* The file must hold exactly the bytes that went through fp. */
static pbdr_status check_bytes(pbdr_context *ctx, const atomic_file *af, int have_verify)
{
    struct stat st;
    if (fstat(af->fd, &st) != 0)
        return pbdr_fail(ctx, PBDR_ERROR_IO, "%s: cannot read the file back: %s", af->final_path, strerror(errno));
    uint64_t size = (uint64_t)st.st_size;
    if (af->sum->bytes == 0 && have_verify)
        return PBDR_OK; /* written past fp (pwrite, another stream); verify checks it */
    if (size != af->sum->bytes)
        return pbdr_fail(ctx, PBDR_ERROR_IO, "%s: read-back check failed: the file has %llu bytes, %llu were "
                         "written; nothing was put in place", af->final_path, (unsigned long long)size,
                         (unsigned long long)af->sum->bytes);
    enum { BLOCK = 1 << 20 };
    unsigned char *buf = malloc(BLOCK);
    if (!buf)
        return pbdr_fail(ctx, PBDR_ERROR_OUT_OF_MEMORY, "%s: out of memory", af->final_path);
    uint32_t crc = (uint32_t)crc32(0L, Z_NULL, 0);
    uint64_t off = 0;
    while (off < size) {
        size_t want = size - off < BLOCK ? (size_t)(size - off) : BLOCK;
        ssize_t n = pread(af->fd, buf, want, (off_t)off);
        if (n < 0 && errno == EINTR)
            continue;
        if (n <= 0) {
            free(buf);
            return pbdr_fail(ctx, PBDR_ERROR_IO, "%s: cannot read the file back: %s", af->final_path,
                             n < 0 ? strerror(errno) : "it is shorter than written");
        }
        crc = (uint32_t)crc32(crc, buf, (uInt)n);
        off += (uint64_t)n;
    }
    free(buf);
    if (crc != af->sum->crc)
        return pbdr_fail(ctx, PBDR_ERROR_IO, "%s: read-back check failed: the file's bytes differ from those "
                         "written (CRC-32 %08x, written %08x); nothing was put in place", af->final_path,
                         (unsigned)crc, (unsigned)af->sum->crc);
    return PBDR_OK;
}

/* Keeps the file at final_path as previous_path: a hard link, so that
 * final_path exists at every moment (a filesystem without links gets a
 * rename, leaving a moment with only previous_path, which readers accept). */
static int keep_previous(const atomic_file *af)
{
    struct stat st;
    if (!af->previous_path || stat(af->final_path, &st) != 0)
        return 0;
    if (unlink(af->previous_path) != 0 && errno != ENOENT)
        return -1;
    if (link(af->final_path, af->previous_path) == 0)
        return 0;
    return rename(af->final_path, af->previous_path);
}

pbdr_status atomic_file_commit_verified(pbdr_context *ctx, atomic_file *af, atomic_file_verify_fn verify,
                                        void *user)
{
    if (!af->final_path)
        return pbdr_fail(ctx, PBDR_ERROR_INVALID_ARGUMENT, "atomic_file_commit: the file is not open");
    int ok = af->fp != NULL, e = 0;
    if (ok && (fflush(af->fp) != 0 || ferror(af->fp))) {
        ok = 0;
        e = errno;
    }
    if (af->fp)
        fclose(af->fp);
    af->fp = NULL;
    if (ok && fsync(af->fd) != 0) {
        ok = 0;
        e = errno;
    }
    pbdr_status st = PBDR_OK;
    if (!ok) {
        st = pbdr_fail(ctx, PBDR_ERROR_IO, "%s: cannot write file: %s", af->final_path,
                       e ? strerror(e) : "write error");
    } else {
        if (ctx && ctx->test_corrupt_outputs)
            corrupt_for_test(af->sum, ctx->test_corrupt_outputs);
        st = check_bytes(ctx, af, verify != NULL);
        if (st == PBDR_OK && verify)
            st = verify(ctx, af->temp_path, af->final_path, user);
    }
    if (st == PBDR_OK && keep_previous(af) != 0)
        st = pbdr_fail(ctx, PBDR_ERROR_IO, "%s: cannot keep the previous file as %s: %s", af->final_path,
                       af->previous_path, strerror(errno));
    if (st == PBDR_OK && rename(af->temp_path, af->final_path) != 0)
        st = pbdr_fail(ctx, PBDR_ERROR_IO, "%s: cannot write file: %s", af->final_path, strerror(errno));
    if (st != PBDR_OK)
        unlink(af->temp_path);
    atomic_file_clear(af);
    return st;
}

pbdr_status atomic_file_verify_failed(pbdr_context *ctx, const char *written_path, const char *final_path,
                                      pbdr_status reader_status)
{
    char reason[PBDR_ERROR_SIZE] = "it cannot be read";
    if (ctx && ctx->error[0]) {
        const char *msg = ctx->error;
        for (int k = 0; k < 2; k++) {
            const char *name = k ? final_path : written_path;
            size_t n = strlen(name);
            if (strncmp(msg, name, n) == 0 && msg[n] == ':' && msg[n + 1] == ' ')
                msg += n + 2;
        }
        snprintf(reason, sizeof reason, "%s", msg);
    }
    return pbdr_fail(ctx, reader_status == PBDR_ERROR_OUT_OF_MEMORY ? reader_status : PBDR_ERROR_IO,
                     "%s: read-back check failed: %s; nothing was put in place", final_path, reason);
}

pbdr_status atomic_file_commit(pbdr_context *ctx, atomic_file *af)
{
    return atomic_file_commit_verified(ctx, af, NULL, NULL);
}

void atomic_file_abort(atomic_file *af)
{
    if (af->fp)
        fclose(af->fp);
    af->fp = NULL;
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

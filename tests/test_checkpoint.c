/* Checkpoints carry a CRC-32 per section (adjoint/optimize.c, issue 19):
 * a checkpoint round-trips bit for bit; every flipped byte and every
 * truncation is refused, naming the file, before anything is loaded; the
 * writer's read-back check refuses a corrupted file; and `pbdr optimize
 * --resume` falls back on the previous checkpoint when the last one is
 * corrupt, continuing exactly as an uninterrupted run, or fails with one
 * clear line when no checkpoint verifies. */
#include "test.h"

#include <stdint.h>
#include <string.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>

#include "adjoint/optimize.h"
#include "checkpoint_util.h"
#include "core/context.h"
#include "core/fileio.h"
#include "pbdr.h"
#include "transport/scene.h"

/* A diffuse rectangle (bsdf X) under a tilted area light, 12x12. */
static const char *surface_xml(const char *reflectance)
{
    static char xml[4096];
    snprintf(xml, sizeof xml,
             "<scene version='3.0.0'>"
             "<integrator type='path'><integer name='max_depth' value='3'/></integrator>"
             "<sensor type='perspective'><float name='fov' value='40'/>"
             "<transform name='to_world'><lookat origin='0,0,3' target='0,0,0' up='0,1,0'/></transform>"
             "<film type='hdrfilm'><integer name='width' value='12'/><integer name='height' value='12'/>"
             "<rfilter type='box'/></film></sensor>"
             "<bsdf type='diffuse' id='X'><rgb name='reflectance' value='%s'/></bsdf>"
             "<shape type='rectangle'><ref id='X'/></shape>"
             "<shape type='rectangle'><transform name='to_world'><scale value='0.5'/><rotate x='1' angle='150'/>"
             "<translate y='1.2' z='1.5'/></transform>"
             "<emitter type='area'><rgb name='radiance' value='8'/></emitter></shape>"
             "</scene>",
             reflectance);
    return xml;
}

typedef struct fit {
    pbdr_context *ctx;
    pbdr_scene *sc;
    image target;
    param *p;
    optimizer o;
} fit;

/* An optimiser over the rectangle's reflectance after two Adam steps. */
static void fit_start(fit *f)
{
    f->ctx = test_context(1);
    REQUIRE_OK(f->ctx, pbdr_scene_load_string(f->ctx, surface_xml("0.3, 0.4, 0.5"), test_tmpdir(), NULL, &f->sc));
    REQUIRE_OK(f->ctx, image_alloc(f->ctx, &f->target, 12, 12, 3));
    for (int i = 0; i < 12 * 12 * 3; i++)
        f->target.data[i] = 0.5f;
    f->p = params_find(&f->sc->params, "X.reflectance.value");
    CHECK(f->p != NULL);
    if (!f->p)
        exit(1);
    optimize_options oo;
    optimize_options_init(&oo);
    oo.params = &f->p;
    oo.param_count = 1;
    oo.spp = 1;
    oo.seed = 11;
    oo.iterations = 4;
    REQUIRE_OK(f->ctx, optimizer_init(f->ctx, &f->o, f->sc, &oo, &f->target));
    for (int k = 0; k < 2; k++)
        REQUIRE_OK(f->ctx, optimizer_step(f->ctx, &f->o, NULL));
}

static void fit_end(fit *f)
{
    optimizer_free(&f->o);
    image_free(&f->target);
    pbdr_scene_release(f->sc);
    pbdr_context_release(f->ctx);
}

static const char history[] = "the caller's bytes";

TEST(checkpoint_round_trip_and_every_corruption_refused)
{
    fit f;
    fit_start(&f);
    const char *path = test_path("checkpoint.bin");
    REQUIRE_OK(f.ctx, optimizer_checkpoint_save(f.ctx, &f.o, path, NULL, history, sizeof history));
    long it = -1;
    uint64_t seed = 0;
    REQUIRE_OK(f.ctx, optimizer_checkpoint_verify(f.ctx, path, &it, &seed));
    CHECK(it == 2 && seed == 11);

    /* Round trip: the values, Adam's moments and the extra bytes come back. */
    float saved[3], m[3], v[3];
    memcpy(saved, f.p->data, sizeof saved);
    memcpy(m, f.o.adam.slots[0].m, sizeof m);
    memcpy(v, f.o.adam.slots[0].v, sizeof v);
    const float sentinel[3] = {0.125f, 0.25f, 0.375f};
    memcpy(f.p->data, sentinel, sizeof sentinel);
    f.o.iteration = 0;
    void *extra = NULL;
    size_t extra_size = 0;
    REQUIRE_OK(f.ctx, optimizer_checkpoint_load(f.ctx, &f.o, path, &extra, &extra_size));
    CHECK(memcmp(f.p->data, saved, sizeof saved) == 0 && f.o.iteration == 2 && f.o.adam.step == 2);
    CHECK(memcmp(f.o.adam.slots[0].m, m, sizeof m) == 0 && memcmp(f.o.adam.slots[0].v, v, sizeof v) == 0);
    CHECK(extra_size == sizeof history && extra && memcmp(extra, history, sizeof history) == 0);
    free(extra);

    /* Every byte flipped, one at a time: refused, naming the file, and
     * nothing loaded. */
    size_t size = 0;
    char *bytes = NULL;
    REQUIRE_OK(f.ctx, file_read_all(f.ctx, path, 1 << 20, &bytes, &size));
    const char *bad = test_path("bad.bin");
    int accepted = 0, unnamed = 0, changed = 0;
    for (size_t i = 0; i < size; i++) {
        bytes[i] ^= 0x5a;
        test_write_bytes(bad, bytes, size);
        bytes[i] ^= 0x5a;
        memcpy(f.p->data, sentinel, sizeof sentinel);
        pbdr_status st = optimizer_checkpoint_verify(f.ctx, bad, NULL, NULL);
        accepted += st == PBDR_OK;
        unnamed += !strstr(pbdr_last_error(f.ctx), bad);
        st = optimizer_checkpoint_load(f.ctx, &f.o, bad, NULL, NULL);
        accepted += st == PBDR_OK;
        changed += memcmp(f.p->data, sentinel, sizeof sentinel) != 0;
        if (i == size / 2)
            printf("    byte %zu of %zu flipped: %s\n", i, size, pbdr_last_error(f.ctx));
    }
    CHECK_MSG(accepted == 0 && unnamed == 0 && changed == 0,
              "%d flipped checkpoints accepted, %d messages without the file, %d loads changed the values", accepted,
              unnamed, changed);
    /* Every truncation: refused too. */
    accepted = 0;
    for (size_t n = 0; n < size; n++) {
        test_write_bytes(bad, bytes, n);
        accepted += optimizer_checkpoint_verify(f.ctx, bad, NULL, NULL) == PBDR_OK;
    }
    CHECK_MSG(accepted == 0, "%d truncated checkpoints accepted", accepted);
    free(bytes);
    fit_end(&f);
}

TEST(checkpoint_save_checks_and_keeps_previous)
{
    fit f;
    fit_start(&f);
    const char *path = test_path("checkpoint.bin"), *prev = test_path("checkpoint.prev.bin");
    REQUIRE_OK(f.ctx, optimizer_checkpoint_save(f.ctx, &f.o, path, prev, history, sizeof history));
    struct stat sb;
    CHECK(stat(prev, &sb) != 0);
    REQUIRE_OK(f.ctx, optimizer_step(f.ctx, &f.o, NULL));
    REQUIRE_OK(f.ctx, optimizer_checkpoint_save(f.ctx, &f.o, path, prev, history, sizeof history));
    long it_now = -1, it_prev = -1;
    REQUIRE_OK(f.ctx, optimizer_checkpoint_verify(f.ctx, path, &it_now, NULL));
    REQUIRE_OK(f.ctx, optimizer_checkpoint_verify(f.ctx, prev, &it_prev, NULL));
    CHECK(it_now == 3 && it_prev == 2);
    /* A corrupted write is refused (mode 2: only the checksums can see it)
     * and both files stay as they were. */
    REQUIRE_OK(f.ctx, optimizer_step(f.ctx, &f.o, NULL));
    for (int mode = 1; mode <= 2; mode++) {
        f.ctx->test_corrupt_outputs = mode;
        pbdr_status st = optimizer_checkpoint_save(f.ctx, &f.o, path, prev, history, sizeof history);
        const char *msg = pbdr_last_error(f.ctx);
        CHECK_MSG(st == PBDR_ERROR_IO && strstr(msg, path) && strstr(msg, "read-back check failed"),
                  "mode %d: %s, '%s'", mode, pbdr_status_string(st), msg);
        printf("    mode %d: %s\n", mode, msg);
    }
    f.ctx->test_corrupt_outputs = 0;
    REQUIRE_OK(f.ctx, optimizer_checkpoint_verify(f.ctx, path, &it_now, NULL));
    REQUIRE_OK(f.ctx, optimizer_checkpoint_verify(f.ctx, prev, &it_prev, NULL));
    CHECK(it_now == 3 && it_prev == 2);
    CHECK(!test_dir_has_temp_file(test_tmpdir()));
    fit_end(&f);
}

/* ------------------------------------------------------------ --resume */

static int run_pbdr(const char *args, const char *log)
{
    char cmd[16384];
    snprintf(cmd, sizeof cmd, "cd '%s' && '%s/cli/pbdr' optimize %s > '%s' 2>&1", test_tmpdir(), PBDR_BUILD_DIR, args,
             log);
    int status = system(cmd);
    return WIFEXITED(status) ? WEXITSTATUS(status) : -1;
}

static char *read_log(const char *name)
{
    char *text = NULL;
    size_t n;
    if (file_read_all(NULL, test_path(name), 1 << 20, &text, &n) != PBDR_OK)
        return NULL;
    return text;
}

static void flip_middle_byte(const char *path)
{
    char *bytes = NULL;
    size_t n = 0;
    CHECK(file_read_all(NULL, path, 1 << 24, &bytes, &n) == PBDR_OK && n > 0);
    if (!bytes)
        return;
    bytes[n / 2] ^= 0x01;
    test_write_bytes(path, bytes, n);
    free(bytes);
}

static int progress_rows(const char *path)
{
    char *text = NULL;
    size_t n;
    if (file_read_all(NULL, path, 1 << 20, &text, &n) != PBDR_OK)
        return -1;
    int lines = 0;
    for (size_t i = 0; i < n; i++)
        lines += text[i] == '\n';
    free(text);
    return lines - 1;
}

#define FIT_ARGS "scene.xml --target-scene reference.xml --target-spp 4 --param X.reflectance.value --spp 2 " \
                 "--checkpoint-every 2 --threads 1 --seed 3 --quiet"

TEST(checkpoint_resume_falls_back_to_previous)
{
    test_write_bytes(test_path("scene.xml"), surface_xml("0.3"), strlen(surface_xml("0.3")));
    test_write_bytes(test_path("reference.xml"), surface_xml("0.7"), strlen(surface_xml("0.7")));
    /* A: 6 iterations straight. B: 4, then its last checkpoint corrupted,
     * then resumed to 6: from the previous checkpoint (iteration 2). */
    CHECK(run_pbdr(FIT_ARGS " --iters 6 -o A", test_path("a.log")) == 0);
    CHECK(run_pbdr(FIT_ARGS " --iters 4 -o B", test_path("b.log")) == 0);
    char ckpt[4096], prev[4096];
    snprintf(ckpt, sizeof ckpt, "%s/B/checkpoint.bin", test_tmpdir());
    snprintf(prev, sizeof prev, "%s/B/checkpoint.prev.bin", test_tmpdir());
    flip_middle_byte(ckpt);
    int rc = run_pbdr(FIT_ARGS " --iters 6 --resume -o B", test_path("resume.log"));
    char *log = read_log("resume.log");
    CHECK_MSG(rc == 0, "the resumed run failed: %s", log ? log : "");
    CHECK_MSG(log && strstr(log, "pbdr: warning: B/checkpoint.bin: checksum mismatch in section") &&
                  strstr(log, "resuming from the previous checkpoint, B/checkpoint.prev.bin (the corrupt one is "
                              "now B/checkpoint.bin.corrupt)"),
              "no warning naming the corrupt checkpoint: %s", log ? log : "");
    printf("    %s", log ? log : "\n");
    free(log);

    /* It continued exactly as the uninterrupted run. */
    char a[4096];
    snprintf(a, sizeof a, "%s/A/checkpoint.bin", test_tmpdir());
    size_t na = 0, nb = 0;
    long ia = -1, ib = -1;
    unsigned char *sa = checkpoint_state(a, &na, &ia), *sb = checkpoint_state(ckpt, &nb, &ib);
    CHECK(sa && sb && ia == 6 && ib == 6);
    CHECK_MSG(sa && sb && na == nb && memcmp(sa, sb, na) == 0,
              "resumed from the previous checkpoint, the run ends elsewhere than the uninterrupted one");
    free(sa);
    free(sb);
    char csv[4096];
    snprintf(csv, sizeof csv, "%s/B/progress.csv", test_tmpdir());
    CHECK(progress_rows(csv) == 6);
    /* The corrupt checkpoint was moved aside, not kept as the previous one:
     * that is the checkpoint of iteration 4 the resumed run wrote. */
    long ip = -1;
    unsigned char *sp = checkpoint_state(prev, &nb, &ip);
    CHECK_MSG(sp && ip == 4, "the previous checkpoint holds iteration %ld", ip);
    free(sp);

    /* Both checkpoints corrupt: one line naming both, exit status 1. */
    flip_middle_byte(ckpt);
    flip_middle_byte(prev);
    rc = run_pbdr(FIT_ARGS " --iters 8 --resume -o B", test_path("both.log"));
    log = read_log("both.log");
    CHECK_MSG(rc == 1, "exit status %d", rc);
    static const char first[] = "pbdr: error: B/checkpoint.bin: checksum mismatch";
    CHECK_MSG(log && strncmp(log, first, strlen(first)) == 0 &&
                  strstr(log, "and the previous checkpoint: B/checkpoint.prev.bin: checksum mismatch") &&
                  strchr(log, '\n') == log + strlen(log) - 1,
              "message: %s", log ? log : "");
    printf("    %s", log ? log : "\n");
    free(log);

    /* No previous checkpoint to fall back on. */
    CHECK(unlink(prev) == 0);
    rc = run_pbdr(FIT_ARGS " --iters 8 --resume -o B", test_path("none.log"));
    log = read_log("none.log");
    CHECK_MSG(rc == 1 && log && strstr(log, "B/checkpoint.bin: checksum mismatch") &&
                  strstr(log, "(no previous checkpoint to fall back on)"),
              "exit status %d, message: %s", rc, log ? log : "");
    free(log);
    CHECK(progress_rows(csv) == 6);
}

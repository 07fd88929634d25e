/* The `pbdr` command: render and inspect Mitsuba 3 scenes.
 *
 *   pbdr render SCENE.xml [-o OUT.exr|OUT.png] [--spp N] [--seed S] [--threads T]
 *               [-D name=value]... [--quiet]
 *   pbdr info SCENE.xml [-D name=value]...
 *
 * Exit status 0 on success; otherwise one line "pbdr: error: ..." on stderr. */
#include <errno.h>
#include <limits.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#include "pbdr.h"

#define MAX_DEFINES 256

typedef struct cli_options {
    const char *command;
    const char *scene;
    const char *output;
    int spp;
    int threads;
    unsigned long long seed;
    int seed_set;
    int quiet;
    int list_params;
    pbdr_define defines[MAX_DEFINES];
    size_t define_count;
} cli_options;

static int cli_error(const char *fmt, const char *arg)
{
    fprintf(stderr, "pbdr: error: ");
    fprintf(stderr, fmt, arg);
    fputc('\n', stderr);
    return 2;
}

static void usage(FILE *f)
{
    fprintf(f, "usage: pbdr render SCENE.xml [-o OUT.exr|OUT.png] [--spp N] [--seed S] [--threads T]\n"
               "                   [-D name=value]... [--quiet]\n"
               "       pbdr info SCENE.xml [--params] [-D name=value]... [--threads T] [--seed S] [--quiet]\n");
}

/* Parses a whole decimal integer in [lo, hi]. */
static int parse_int(const char *s, long long lo, long long hi, long long *out)
{
    char *end;
    errno = 0;
    long long v = strtoll(s, &end, 10);
    if (errno || end == s || *end || v < lo || v > hi)
        return 0;
    *out = v;
    return 1;
}

static int parse_args(int argc, char **argv, cli_options *o)
{
    memset(o, 0, sizeof *o);
    if (argc < 2) {
        usage(stderr);
        return 2;
    }
    o->command = argv[1];
    if (strcmp(o->command, "-h") == 0 || strcmp(o->command, "--help") == 0) {
        usage(stdout);
        exit(0);
    }
    if (strcmp(o->command, "render") != 0 && strcmp(o->command, "info") != 0)
        return cli_error("unknown command '%s' (expected render or info)", o->command);
    for (int i = 2; i < argc; i++) {
        const char *a = argv[i];
        const char *val = i + 1 < argc ? argv[i + 1] : NULL;
        long long v;
        if (strcmp(a, "-o") == 0 || strcmp(a, "--output") == 0) {
            if (!val)
                return cli_error("%s needs a file name", a);
            o->output = val;
            i++;
        } else if (strcmp(a, "--spp") == 0) {
            if (!val || !parse_int(val, 1, 1 << 24, &v))
                return cli_error("--spp needs a whole number from 1 to 16777216, not '%s'", val ? val : "");
            o->spp = (int)v;
            i++;
        } else if (strcmp(a, "--threads") == 0) {
            if (!val || !parse_int(val, 1, 4096, &v))
                return cli_error("--threads needs a whole number from 1 to 4096, not '%s'", val ? val : "");
            o->threads = (int)v;
            i++;
        } else if (strcmp(a, "--seed") == 0) {
            if (!val || !parse_int(val, 0, LLONG_MAX, &v))
                return cli_error("--seed needs a non-negative whole number, not '%s'", val ? val : "");
            o->seed = (unsigned long long)v;
            o->seed_set = 1;
            i++;
        } else if (strcmp(a, "--quiet") == 0 || strcmp(a, "-q") == 0) {
            o->quiet = 1;
        } else if (strcmp(a, "--params") == 0 && strcmp(o->command, "info") == 0) {
            o->list_params = 1;
        } else if (strncmp(a, "-D", 2) == 0) {
            const char *def = a[2] ? a + 2 : val;
            if (!a[2])
                i++;
            if (!def)
                return cli_error("%s", "-D needs name=value");
            const char *eq = strchr(def, '=');
            if (!eq || eq == def)
                return cli_error("-D needs name=value, not '%s'", def);
            if (o->define_count == MAX_DEFINES)
                return cli_error("%s", "too many -D definitions");
            char *name = strndup(def, (size_t)(eq - def));
            if (!name)
                return cli_error("%s", "out of memory");
            o->defines[o->define_count].name = name;
            o->defines[o->define_count].value = eq + 1;
            o->define_count++;
        } else if (a[0] == '-' && a[1]) {
            return cli_error("unknown option '%s'", a);
        } else if (!o->scene) {
            o->scene = a;
        } else {
            return cli_error("unexpected argument '%s'", a);
        }
    }
    if (!o->scene)
        return cli_error("%s needs a scene file", o->command);
    return 0;
}

static void progress_bar(void *user, size_t done, size_t total)
{
    (void)user;
    int width = 40, filled = (int)((double)done / (double)total * width);
    char bar[64];
    for (int i = 0; i < width; i++)
        bar[i] = i < filled ? '#' : '.';
    bar[width] = '\0';
    fprintf(stderr, "\r[%s] %3d%%", bar, (int)(100.0 * (double)done / (double)total));
    if (done == total)
        fputc('\n', stderr);
    fflush(stderr);
}

static void print_params(const pbdr_scene *scene)
{
    static const char *const kinds[] = {"float", "rgb", "texture", "grid", "array"};
    size_t n = pbdr_scene_param_count(scene);
    printf("parameters (%zu):\n", n);
    for (size_t i = 0; i < n; i++) {
        pbdr_param_info p;
        if (pbdr_scene_param_info(scene, i, &p) != PBDR_OK)
            continue;
        printf("  %-48s %-8s %10zu floats", p.name, kinds[p.kind], p.size);
        if (p.kind == PBDR_PARAM_TEXTURE || p.kind == PBDR_PARAM_GRID)
            printf("  [%d x %d x %d]", p.shape[0], p.shape[1], p.shape[2]);
        for (size_t k = 0; k < p.alias_count; k++)
            printf("%s%s", k ? ", " : "  also ", p.aliases[k]);
        putchar('\n');
    }
}

static int fail(pbdr_context *ctx, pbdr_status st)
{
    const char *msg = pbdr_last_error(ctx);
    fprintf(stderr, "pbdr: error: %s\n", msg && *msg ? msg : pbdr_status_string(st));
    return 1;
}

int main(int argc, char **argv)
{
    cli_options o;
    int rc = parse_args(argc, argv, &o);
    if (rc)
        return rc;
    pbdr_context_options copt;
    pbdr_context_options_init(&copt);
    copt.threads = o.threads;
    pbdr_context *ctx;
    if (pbdr_context_create(&copt, &ctx) != PBDR_OK) {
        fprintf(stderr, "pbdr: error: cannot create a context\n");
        return 1;
    }
    pbdr_scene_options sopt;
    pbdr_scene_options_init(&sopt);
    sopt.defines = o.defines;
    sopt.define_count = o.define_count;
    pbdr_scene *scene = NULL;
    pbdr_status st = pbdr_scene_load_file(ctx, o.scene, &sopt, &scene);
    if (st != PBDR_OK) {
        rc = fail(ctx, st);
        goto done;
    }
    if (strcmp(o.command, "info") == 0) {
        size_t n = pbdr_scene_describe(scene, NULL, 0);
        char *text = malloc(n + 1);
        if (text) {
            pbdr_scene_describe(scene, text, n + 1);
            fputs(text, stdout);
            free(text);
        }
        if (o.list_params)
            print_params(scene);
        goto done;
    }
    const char *output = o.output ? o.output : "out.exr";
    pbdr_render_options ropt;
    pbdr_render_options_init(&ropt);
    ropt.spp = o.spp;
    ropt.seed = o.seed;
    ropt.seed_set = o.seed_set;
    if (!o.quiet && isatty(STDERR_FILENO))
        ropt.progress = progress_bar;
    pbdr_image *img = NULL;
    pbdr_render_stats stats;
    st = pbdr_render(ctx, scene, &ropt, &img, &stats);
    if (st == PBDR_OK)
        st = pbdr_image_write(ctx, img, output);
    pbdr_image_release(img);
    if (st != PBDR_OK) {
        rc = fail(ctx, st);
        goto done;
    }
    if (!o.quiet)
        printf("%s: %.3f s, %.3g samples/s, %.3g rays/s\n", output, stats.seconds,
               (double)stats.samples / stats.seconds, (double)stats.rays / stats.seconds);
done:
    pbdr_scene_release(scene);
    pbdr_context_release(ctx);
    for (size_t i = 0; i < o.define_count; i++)
        free((char *)o.defines[i].name);
    return rc;
}

/* A program built against an older pbdr.h, linked with libpbdr.so: its
 * options and stats structs end before the fields a later pbdr.h added
 * (pbdr.h, "ABI"). It renders and runs an adjoint pass with them and with
 * today's structs, and exits 0 when
 *   - the older structs give bitwise the same image and gradient (the
 *     fields they lack keep the library's defaults),
 *   - the library never writes past an older struct's size (a canary after
 *     each stays intact), and reports the size it wrote,
 *   - a struct larger than the library's is refused as unsupported and one
 *     without a size as an invalid argument.
 * tests/test_abi.c runs it. */
#include <stdio.h>
#include <string.h>

#include <pbdr.h>

/* pbdr_render_options, pbdr_adjoint_options and pbdr_adjoint_stats as an
 * older pbdr.h had them: without progress, sample ranges, boundary_seconds
 * and moving_dropped. */
typedef struct old_render_options {
    size_t size;
    int sensor;
    int spp;
    uint64_t seed;
    int seed_set;
} old_render_options;

typedef struct old_adjoint_options {
    size_t size;
    int sensor;
    int spp;
    uint64_t seed;
    pbdr_grad_method method;
    pbdr_density_estimator density;
    int boundary;
    int edge_spp;
} old_adjoint_options;

typedef struct old_adjoint_stats {
    size_t size;
    double seconds;
    uint64_t rays;
    uint64_t nonfinite;
} old_adjoint_stats;

#define CANARY 0x5a

/* A struct followed by canary bytes the library must not touch. */
#define GUARDED(type) struct { type s; unsigned char canary[64]; }

static int canary_intact(const unsigned char *c, size_t n)
{
    for (size_t i = 0; i < n; i++)
        if (c[i] != CANARY)
            return 0;
    return 1;
}

static const char *scene_xml =
    "<scene version='3.0.0'><integrator type='path'><integer name='max_depth' value='3'/></integrator>"
    "<sensor type='perspective'><float name='fov' value='40'/>"
    "<transform name='to_world'><lookat origin='0,0,3' target='0,0,0' up='0,1,0'/></transform>"
    "<film type='hdrfilm'><integer name='width' value='16'/><integer name='height' value='12'/></film></sensor>"
    "<shape type='rectangle'><bsdf type='diffuse' id='wall'><rgb name='reflectance' value='0.3, 0.5, 0.7'/></bsdf>"
    "</shape><emitter type='constant'><rgb name='radiance' value='1'/></emitter></scene>";

static int failures;

static void expect(int cond, const char *what)
{
    if (!cond) {
        printf("FAIL: %s\n", what);
        failures++;
    }
}

int main(void)
{
    pbdr_context *ctx = NULL;
    pbdr_scene *sc = NULL;
    pbdr_param *wall = NULL;
    if (pbdr_version() != PBDR_VERSION)
        printf("note: library %d, header %d\n", pbdr_version(), PBDR_VERSION);
    if (pbdr_context_create(NULL, &ctx) != PBDR_OK || pbdr_scene_load_string(ctx, scene_xml, NULL, NULL, &sc) ||
        pbdr_scene_find_param(ctx, sc, "wall.reflectance.value", &wall) || pbdr_param_enable_grad(ctx, wall)) {
        printf("error: %s\n", ctx ? pbdr_last_error(ctx) : "no context");
        return 2;
    }

    /* Render with an older render-options struct and with today's. */
    GUARDED(old_render_options) old_ro;
    memset(&old_ro, CANARY, sizeof old_ro);
    pbdr_render_options_init_size((pbdr_render_options *)&old_ro.s, sizeof old_ro.s);
    expect(old_ro.s.size == sizeof old_ro.s, "init sets the older struct's size");
    expect(old_ro.s.sensor == 0 && old_ro.s.spp == 0 && old_ro.s.seed_set == 0, "init fills the older fields");
    expect(canary_intact(old_ro.canary, sizeof old_ro.canary), "init writes nothing past the older struct");
    old_ro.s.spp = 4;
    old_ro.s.seed = 7;
    old_ro.s.seed_set = 1;
    pbdr_render_options ro;
    pbdr_render_options_init(&ro);
    ro.spp = 4;
    ro.seed = 7;
    ro.seed_set = 1;
    pbdr_image *a = NULL, *b = NULL;
    if (pbdr_render(ctx, sc, (const pbdr_render_options *)&old_ro.s, &a, NULL) != PBDR_OK ||
        pbdr_render(ctx, sc, &ro, &b, NULL) != PBDR_OK) {
        printf("error: %s\n", pbdr_last_error(ctx));
        return 2;
    }
    size_t n = (size_t)pbdr_image_width(a) * pbdr_image_height(a) * pbdr_image_channels(a);
    expect(pbdr_image_width(a) == 16 && pbdr_image_height(a) == 12, "the older options render the sensor");
    expect(memcmp(pbdr_image_data(a), pbdr_image_data(b), n * sizeof(float)) == 0,
           "older and current render options give the same image");

    /* The adjoint pass with older options and older stats. */
    pbdr_image *dI = NULL;
    pbdr_image_create(ctx, 16, 12, 3, &dI);
    for (size_t i = 0; i < 16 * 12 * 3; i++)
        pbdr_image_data(dI)[i] = (float)(i % 7) / 7.f;
    GUARDED(old_adjoint_options) old_ao;
    memset(&old_ao, CANARY, sizeof old_ao);
    pbdr_adjoint_options_init_size((pbdr_adjoint_options *)&old_ao.s, sizeof old_ao.s);
    expect(old_ao.s.seed == 1 && old_ao.s.boundary == 1 && old_ao.s.method == PBDR_GRAD_PRB,
           "adjoint defaults in the older struct");
    expect(canary_intact(old_ao.canary, sizeof old_ao.canary), "adjoint init writes nothing past the older struct");
    old_ao.s.spp = 4;
    old_ao.s.seed = 9;
    GUARDED(old_adjoint_stats) old_as;
    memset(&old_as, CANARY, sizeof old_as);
    old_as.s.size = sizeof old_as.s;
    float g_old[3], g_new[3];
    pbdr_scene_zero_grad(sc);
    pbdr_status st = pbdr_adjoint(ctx, sc, (const pbdr_adjoint_options *)&old_ao.s, dI,
                                  (pbdr_adjoint_stats *)&old_as.s);
    memcpy(g_old, pbdr_param_grad(wall), sizeof g_old);
    pbdr_adjoint_options ao;
    pbdr_adjoint_options_init(&ao);
    ao.spp = 4;
    ao.seed = 9;
    pbdr_adjoint_stats as = {.size = sizeof as};
    pbdr_scene_zero_grad(sc);
    if (st != PBDR_OK || pbdr_adjoint(ctx, sc, &ao, dI, &as) != PBDR_OK) {
        printf("error: %s\n", pbdr_last_error(ctx));
        return 2;
    }
    memcpy(g_new, pbdr_param_grad(wall), sizeof g_new);
    expect(memcmp(g_old, g_new, sizeof g_old) == 0, "older and current adjoint options give the same gradient");
    expect(g_new[0] != 0.f, "the gradient is not zero");
    expect(old_as.s.size == sizeof old_as.s && old_as.s.rays == as.rays && old_as.s.nonfinite == 0,
           "older stats are filled up to their size");
    expect(canary_intact(old_as.canary, sizeof old_as.canary), "nothing is written past the older stats");

    /* A newer program's struct (larger than the library's) and a struct
     * that was never initialised (size 0). */
    GUARDED(pbdr_render_options) newer;
    memset(&newer, 0, sizeof newer);
    pbdr_render_options_init_size(&newer.s, sizeof newer);
    pbdr_image *c = NULL;
    expect(pbdr_render(ctx, sc, &newer.s, &c, NULL) == PBDR_ERROR_UNSUPPORTED && !c,
           "a struct from a newer pbdr.h is refused");
    expect(strstr(pbdr_last_error(ctx), "newer") != NULL, "the refusal says why");
    pbdr_render_options zero;
    memset(&zero, 0, sizeof zero);
    expect(pbdr_render(ctx, sc, &zero, &c, NULL) == PBDR_ERROR_INVALID_ARGUMENT && !c,
           "a struct without a size is refused");

    pbdr_image_release(a);
    pbdr_image_release(b);
    pbdr_image_release(dI);
    pbdr_scene_release(sc);
    pbdr_context_release(ctx);
    printf("%s: %d failures\n", failures ? "abi FAILED" : "abi ok", failures);
    return failures ? 1 : 0;
}

/* Mitsuba's reconstruction filters mitchell, catmullrom and lanczos: their
 * weights against the formulas of their papers written independently here
 * (Catmull-Rom as Keys' cubic with a = -1/2, not through Mitchell and
 * Netravali's B and C), the cubics' partition of unity, the loader's
 * parameters and errors, and the film and the adjoint using the same filter:
 * the gradient of pixels that a box filter would not reach (next to an
 * object's edge, reached only through the filter's support) agrees with
 * finite differences of renders. */
#include <math.h>
#include <stdio.h>
#include <string.h>

#include "grad_util.h"
#include "pbdr.h"
#include "test.h"
#include "transport/render.h"
#include "transport/scene.h"

/* A 16 x 16 orthographic view of a diffuse quad of half-width 0.4 under a
 * white sky: the quad's edges lie at 0.2 of pixels 4 and 11. */
static const char *filter_scene(const char *rfilter)
{
    static char xml[4096];
    snprintf(xml, sizeof xml,
             "<scene version='3.0.0'><integrator type='direct'/>"
             "<sensor type='orthographic'><transform name='to_world'><lookat origin='0, 0, 5' target='0, 0, 0' "
             "up='0, 1, 0'/></transform><film type='hdrfilm'><integer name='width' value='16'/>"
             "<integer name='height' value='16'/>%s</film></sensor>"
             "<emitter type='constant'><rgb name='radiance' value='1'/></emitter>"
             "<shape type='rectangle' id='quad'><transform name='to_world'><scale value='0.4'/></transform>"
             "<bsdf type='diffuse'><rgb name='reflectance' value='0.5'/></bsdf></shape></scene>",
             rfilter);
    return xml;
}

static double mitchell_reference(double x, double B, double C)
{
    double a = fabs(x);
    if (a < 1.0)
        return ((12.0 - 9.0 * B - 6.0 * C) * a * a * a + (-18.0 + 12.0 * B + 6.0 * C) * a * a + (6.0 - 2.0 * B)) / 6.0;
    if (a < 2.0)
        return ((-B - 6.0 * C) * a * a * a + (6.0 * B + 30.0 * C) * a * a + (-12.0 * B - 48.0 * C) * a +
                (8.0 * B + 24.0 * C)) /
               6.0;
    return 0.0;
}

/* Keys 1981's cubic convolution kernel with a = -1/2. */
static double keys_reference(double x)
{
    double a = fabs(x);
    if (a < 1.0)
        return 1.5 * a * a * a - 2.5 * a * a + 1.0;
    if (a < 2.0)
        return -0.5 * a * a * a + 2.5 * a * a - 4.0 * a + 2.0;
    return 0.0;
}

static double lanczos_reference(double x, int lobes)
{
    double a = fabs(x);
    if (a == 0.0)
        return 1.0;
    if (a > lobes)
        return 0.0;
    double px = M_PI * a;
    return sin(px) / px * sin(px / lobes) / (px / lobes);
}

TEST(filter_weights_match_their_formulas)
{
    static const struct { const char *xml; int kind; double B, C, radius; int lobes; } cases[] = {
        {"<rfilter type='mitchell'/>", 0, 1.0 / 3.0, 1.0 / 3.0, 2.0, 0},
        {"<rfilter type='mitchell'><float name='B' value='0.2'/><float name='C' value='0.7'/></rfilter>", 0, 0.2,
         0.7, 2.0, 0},
        {"<rfilter type='catmullrom'/>", 1, 0.0, 0.5, 2.0, 0},
        {"<rfilter type='lanczos'/>", 2, 0, 0, 3.0, 3},
        {"<rfilter type='lanczos'><integer name='lobes' value='2'/></rfilter>", 2, 0, 0, 2.0, 2},
    };
    pbdr_context *ctx = test_context(1);
    for (size_t k = 0; k < sizeof cases / sizeof cases[0]; k++) {
        pbdr_scene *sc = grad_load_scene(ctx, filter_scene(cases[k].xml));
        const sensor *s = &sc->sensors[0];
        CHECK_NEAR(s->filter_radius, cases[k].radius, 0.0);
        double worst = 0.0;
        for (int i = -300; i <= 300; i++) {
            double x = i * 0.0107, ref;
            if (cases[k].kind == 0)
                ref = mitchell_reference(x, cases[k].B, cases[k].C);
            else if (cases[k].kind == 1)
                ref = keys_reference(x);
            else
                ref = lanczos_reference(x, cases[k].lobes);
            worst = fmax(worst, fabs(filter_eval_1d(s, (float)x) - ref));
        }
        CHECK_MSG(worst < 5e-6, "%s: weights differ from the formula by %.3g", cases[k].xml, worst);
        /* The cubics reproduce a constant (they sum to 1 over integer shifts, for any B and C). */
        if (cases[k].kind < 2)
            for (int i = 0; i < 10; i++) {
                double x = 0.1 * i + 0.013, sum = 0.0;
                for (int j = -3; j <= 3; j++)
                    sum += filter_eval_1d(s, (float)(x + j));
                CHECK_MSG(fabs(sum - 1.0) < 1e-5, "%s: weights at %.3f + k sum to %.7f", cases[k].xml, x, sum);
            }
        /* The film reads every pixel the support reaches (the lobes outside the centre pixel included). */
        float w[16];
        int first = 0, border = (int)ceilf(s->filter_radius - 0.5f);
        int n = film_filter_weights(s, 7.3f, border, &first, w);
        CHECK_MSG(n == (int)(2.f * s->filter_radius + 0.5f), "%s: %d pixels weighted", cases[k].xml, n);
        pbdr_scene_release(sc);
    }
    CHECK(keys_reference(0.5) == 0.5625); /* the reference itself: Catmull-Rom halfway between samples */
    pbdr_context_release(ctx);
}

TEST(filter_parameters_are_checked)
{
    static const struct { const char *xml, *message; } cases[] = {
        {"<rfilter type='lanczos'><integer name='lobes' value='7'/></rfilter>", "the filter radius must lie in (0, 6]"},
        {"<rfilter type='lanczos'><float name='lobes' value='2.5'/></rfilter>", "lobes"},
        {"<rfilter type='mitchell'><float name='b' value='0.5'/></rfilter>", "has no parameter 'b'"},
        {"<rfilter type='catmullrom'><float name='C' value='0.5'/></rfilter>", "has no parameter 'C'"},
        {"<rfilter type='mitchel'/>", "supported: box, tent, gaussian, mitchell, catmullrom, lanczos"},
    };
    pbdr_context *ctx = test_context(1);
    for (size_t k = 0; k < sizeof cases / sizeof cases[0]; k++) {
        pbdr_scene *sc = NULL;
        pbdr_status st = pbdr_scene_load_string(ctx, filter_scene(cases[k].xml), test_tmpdir(), NULL, &sc);
        CHECK_MSG(st != PBDR_OK && strstr(pbdr_last_error(ctx), cases[k].message) &&
                      strstr(pbdr_last_error(ctx), "<string>:1:"),
                  "%s: %s", cases[k].xml, st == PBDR_OK ? "loaded" : pbdr_last_error(ctx));
        if (sc)
            pbdr_scene_release(sc);
    }
    pbdr_context_release(ctx);
}

/* The pixels of columns 3 and 12 (rows 6 to 9) lie next to the quad's
 * edges but see none of it: with a box filter their derivative with
 * respect to the quad's reflectance is 0; with a wider filter it is what
 * the filter's tails (negative lobes included) carry over from the quad.
 * The adjoint splats its adjoint radiance through its own copy of the
 * filter (adjoint/film_adjoint.c), finite differences through the film's:
 * they agree only if both use the same filter. */
TEST(filter_adjoint_matches_the_film)
{
    static const char *const filters[] = {"<rfilter type='mitchell'/>", "<rfilter type='catmullrom'/>",
                                          "<rfilter type='lanczos'/>", "<rfilter type='box'/>"};
    pbdr_context *ctx = test_context(0);
    for (size_t f = 0; f < sizeof filters / sizeof filters[0]; f++) {
        pbdr_scene *sc = grad_load_scene(ctx, filter_scene(filters[f]));
        image w;
        REQUIRE_OK(ctx, image_alloc(ctx, &w, 16, 16, 3));
        memset(w.data, 0, 16 * 16 * 3 * sizeof(float));
        for (int y = 6; y <= 9; y++)
            for (int c = 0; c < 3; c++) {
                w.data[3 * (16 * y + 3) + c] = 1.f;
                w.data[3 * (16 * y + 12) + c] = 1.f;
            }
        param *p = grad_param(sc, "quad.bsdf.reflectance.value");
        size_t idx[3] = {0, 1, 2};
        grad_entries e = {idx, 3};
        grad_estimate fd = grad_fd(ctx, sc, p, e, 0.05f, &w, 256, 16, 1000);
        grad_estimate prb = grad_adjoint(ctx, sc, p, e, &w, 256, 16, 2000, PBDR_GRAD_PRB, PBDR_DENSITY_NULL_COLLISION);
        char what[96];
        snprintf(what, sizeof what, "%s, edge pixels", filters[f]);
        if (f == 3) {
            /* the box reaches no pixel beyond the one a sample lies in */
            printf("    %s: fd %.3g, prb %.3g\n", what, fd.mean, prb.mean);
            CHECK(fd.mean == 0.0 && prb.mean == 0.0);
        } else {
            CHECK_MSG(fabs(fd.mean) > 0.05, "%s: the filter reaches no edge pixel (%.3g)", what, fd.mean);
            grad_check(what, "prb", prb, "fd", fd, 0.01, 0.1);
        }
        image_free(&w);
        pbdr_scene_release(sc);
    }
    pbdr_context_release(ctx);
}

/* Emitter gradients (issue 15, item 4): every differentiable parameter of
 * every emitter -- area radiance, point intensity, directional irradiance,
 * constant radiance, envmap texels and scale, spot intensity, cutoff angle,
 * beam width and texels, projector scale and texels -- by PRB and by RB
 * against central finite differences with common random numbers, and PRB
 * against RB.
 *
 * Every comparison is of G = sum_p w_p dI_p/dtheta for a fixed pixel
 * weighting w. Each side is the mean over independent seeds with its
 * standard error; the tolerance is 4 combined standard errors (no slack
 * added), and the test requires enough samples that this tolerance is at
 * most 10% of the finite difference's value, so that an error of 10% is
 * always caught. Finite differences, PRB and RB use disjoint seeds. */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "adjoint/adjoint.h"
#include "core/params.h"
#include "grad_util.h"
#include "pbdr.h"
#include "test.h"
#include "transport/scene.h"

/* Mean and standard error of n values. */
typedef struct estimate {
    double mean, sem;
} estimate;

static estimate estimate_of(const double *v, int n)
{
    double s = 0, s2 = 0;
    for (int i = 0; i < n; i++)
        s += v[i], s2 += v[i] * v[i];
    estimate e = {s / n, 0};
    e.sem = sqrt(fmax(s2 / n - e.mean * e.mean, 0) / (n - 1));
    return e;
}

#define MAX_SEEDS 64

/* G by central differences with common random numbers (the same seed at
 * theta + h and theta - h), over n seeds from seed0. */
static estimate fd_estimate(pbdr_context *ctx, pbdr_scene *sc, param *p, size_t index, float h, const image *w,
                            int spp, int n, uint64_t seed0)
{
    double g[MAX_SEEDS];
    float v0 = p->data[index];
    for (int k = 0; k < n; k++) {
        p->data[index] = v0 + h;
        REQUIRE_OK(ctx, param_changed(ctx, p));
        image a = grad_render(ctx, sc, spp, seed0 + (uint64_t)k);
        p->data[index] = v0 - h;
        REQUIRE_OK(ctx, param_changed(ctx, p));
        image b = grad_render(ctx, sc, spp, seed0 + (uint64_t)k);
        g[k] = (image_dot(w, &a) - image_dot(w, &b)) / (2.0 * h);
        image_free(&a);
        image_free(&b);
    }
    p->data[index] = v0;
    REQUIRE_OK(ctx, param_changed(ctx, p));
    return estimate_of(g, n);
}

/* G by the adjoint pass over n seeds from seed0. */
static estimate adjoint_estimate(pbdr_context *ctx, pbdr_scene *sc, param *p, size_t index, const image *w, int spp,
                                 int n, uint64_t seed0, pbdr_grad_method method)
{
    double g[MAX_SEEDS];
    REQUIRE_OK(ctx, param_enable_grad(ctx, p));
    for (int k = 0; k < n; k++) {
        params_zero_grad(&sc->params);
        adjoint_options o = {.sensor = 0, .spp = spp, .seed = seed0 + (uint64_t)k, .method = method};
        adjoint_stats st;
        REQUIRE_OK(ctx, adjoint_render(ctx, sc, &o, w, &st));
        CHECK_MSG(st.nonfinite == 0, "%s: %llu non-finite contributions", p->name, (unsigned long long)st.nonfinite);
        g[k] = p->grad[index];
    }
    return estimate_of(g, n);
}

/* |a - b| within 4 combined standard errors, that tolerance at most 10% of
 * |b| (else the samples cannot tell a 10% error: the test is too weak). */
static void check_agree(const char *what, const char *aname, estimate a, const char *bname, estimate b)
{
    double tol = 4.0 * sqrt(a.sem * a.sem + b.sem * b.sem);
    printf("    %-34s %s %.6g +- %.2g   %s %.6g +- %.2g   tolerance %.1f%%\n", what, aname, a.mean, a.sem, bname, b.mean,
           b.sem, 100.0 * tol / fabs(b.mean));
    CHECK_MSG(fabs(a.mean - b.mean) <= tol, "%s: %s %.6g vs %s %.6g (tolerance %.3g)", what, aname, a.mean, bname,
              b.mean, tol);
    CHECK_MSG(tol <= 0.1 * fabs(b.mean), "%s: tolerance %.3g is more than 10%% of %.3g: more samples needed", what, tol,
              b.mean);
}

typedef struct grad_case {
    const char *param;
    size_t index;
    float h;          /* finite-difference step */
    int spp, n;       /* adjoint: samples per pixel and seeds */
    int fd_spp, fd_n; /* finite differences */
} grad_case;

/* PRB and RB against finite differences, and against each other. */
static void check_parameter(pbdr_context *ctx, pbdr_scene *sc, const image *w, grad_case c)
{
    param *p = grad_param(sc, c.param);
    estimate fd = fd_estimate(ctx, sc, p, c.index, c.h, w, c.fd_spp, c.fd_n, 100);
    estimate prb = adjoint_estimate(ctx, sc, p, c.index, w, c.spp, c.n, 5000, PBDR_GRAD_PRB);
    estimate rb = adjoint_estimate(ctx, sc, p, c.index, w, c.spp, c.n, 9000, PBDR_GRAD_RB);
    char what[160];
    snprintf(what, sizeof what, "%s[%zu]", c.param, c.index);
    check_agree(what, "prb", prb, "fd", fd);
    check_agree(what, "rb", rb, "fd", fd);
    check_agree(what, "rb", rb, "prb", prb);
}

/* A fixed weighting that varies over the image and between channels (a
 * wrong gradient in one part of the image cannot hide behind another). */
static image pattern_weighting(pbdr_context *ctx, const pbdr_scene *sc)
{
    const sensor *s = &sc->sensors[0];
    image w;
    REQUIRE_OK(ctx, image_alloc(ctx, &w, s->crop_w, s->crop_h, 3));
    for (int y = 0; y < s->crop_h; y++)
        for (int x = 0; x < s->crop_w; x++)
            for (int c = 0; c < 3; c++)
                w.data[3 * (y * s->crop_w + x) + c] =
                    (float)((1.0 + 0.6 * sin(0.7 * x + 1.3 * c) * cos(0.5 * y)) / (s->crop_w * s->crop_h));
    return w;
}

/* A floor and a back wall (diffuse), seen from the front, lit by `lights`;
 * max_depth 3, so that light also arrives after a bounce. */
static const char *room(const char *lights)
{
    static char xml[8192];
    snprintf(xml, sizeof xml,
             "<scene version='3.0.0'><integrator type='path'><integer name='max_depth' value='3'/></integrator>"
             "<sensor type='perspective'><float name='fov' value='55'/>"
             "<transform name='to_world'><lookat origin='0,1.2,4' target='0,0.6,0' up='0,1,0'/></transform>"
             "<film type='hdrfilm'><integer name='width' value='16'/><integer name='height' value='12'/>"
             "<rfilter type='box'/></film></sensor>"
             "<shape type='rectangle'><transform name='to_world'><scale value='2'/><rotate x='1' angle='-90'/>"
             "</transform><bsdf type='diffuse'><rgb name='reflectance' value='0.6, 0.5, 0.4'/></bsdf></shape>"
             "<shape type='rectangle'><transform name='to_world'><scale value='2'/><translate y='2' z='-2'/>"
             "</transform><bsdf type='diffuse'><rgb name='reflectance' value='0.3, 0.5, 0.7'/></bsdf></shape>"
             "%s</scene>",
             lights);
    return xml;
}

TEST(grad_emitters_area_point_directional_constant)
{
    pbdr_context *ctx = test_context(0);
    pbdr_scene *sc = grad_load_scene(
        ctx, room("<emitter type='point' id='light'><point name='position' x='0.6' y='1.5' z='0.8'/>"
                  "<rgb name='intensity' value='3, 2.5, 2'/></emitter>"
                  "<emitter type='directional' id='sun'><vector name='direction' x='-0.4' y='-1' z='-0.5'/>"
                  "<rgb name='irradiance' value='0.8, 0.9, 1'/></emitter>"
                  "<emitter type='constant' id='sky'><rgb name='radiance' value='0.3, 0.4, 0.5'/></emitter>"
                  "<shape type='rectangle'><transform name='to_world'><scale value='0.4'/><rotate x='1' angle='90'/>"
                  "<translate x='-1' y='1.6' z='0.5'/></transform>"
                  "<emitter type='area' id='lamp'><rgb name='radiance' value='2, 2, 3'/></emitter></shape>"));
    image w = pattern_weighting(ctx, sc);
    const grad_case cases[] = {
        {"light.intensity.value", 0, 0.5f, 32, 16, 32, 16},
        {"sun.irradiance.value", 2, 0.2f, 16, 16, 16, 16},
        {"sky.radiance.value", 1, 0.1f, 16, 16, 16, 16},
        {"lamp.radiance.value", 0, 0.5f, 96, 16, 96, 16},
    };
    for (size_t i = 0; i < sizeof cases / sizeof *cases; i++)
        check_parameter(ctx, sc, &w, cases[i]);
    image_free(&w);
    pbdr_scene_release(sc);
    pbdr_context_release(ctx);
}

/* Writes a linear RGB EXR into the test folder. */
static void write_exr(pbdr_context *ctx, const char *name, int w, int h, double (*f)(int x, int y, int c))
{
    pbdr_image *img = NULL;
    REQUIRE_OK(ctx, pbdr_image_create(ctx, w, h, 3, &img));
    float *d = pbdr_image_data(img);
    for (int y = 0; y < h; y++)
        for (int x = 0; x < w; x++)
            for (int c = 0; c < 3; c++)
                d[3 * (y * w + x) + c] = (float)f(x, y, c);
    REQUIRE_OK(ctx, pbdr_image_write(ctx, img, test_path(name)));
    pbdr_image_release(img);
}

static double sky_texels(int x, int y, int c) { return 0.2 + 0.15 * ((x + 2 * y + c) % 5) + (y == 1 && x == 3 ? 2.0 : 0.0); }

TEST(grad_emitters_envmap)
{
    /* An 8 x 4 lat-long sky with one bright texel above the room: its
     * texel (row 1, column 3) and the map's scale. The sampling table
     * follows the texels (finite differences re-sample; the adjoint holds
     * the sampling fixed, as it must: the expectation does not depend on it). */
    pbdr_context *ctx = test_context(0);
    write_exr(ctx, "sky.exr", 8, 4, sky_texels);
    pbdr_scene *sc = grad_load_scene(ctx, room("<emitter type='envmap' id='env'><string name='filename' value='sky.exr'/>"
                                               "<float name='scale' value='0.7'/></emitter>"));
    image w = pattern_weighting(ctx, sc);
    const grad_case cases[] = {
        {"env.data", 3 * (1 * 8 + 3) + 1, 0.5f, 16, 16, 16, 16},
        {"env.data", 3 * (1 * 8 + 5) + 0, 0.1f, 32, 16, 32, 16},
        {"env.scale", 0, 0.1f, 16, 16, 16, 16},
    };
    for (size_t i = 0; i < sizeof cases / sizeof *cases; i++)
        check_parameter(ctx, sc, &w, cases[i]);
    image_free(&w);
    pbdr_scene_release(sc);
    pbdr_context_release(ctx);
}

static double spot_texels(int x, int y, int c) { return 0.3 + 0.2 * ((3 * x + y + 2 * c) % 4); }

TEST(grad_emitters_spot)
{
    /* A spot whose cone's edge lies on the floor: intensity (linear),
     * cutoff_angle and beam_width (the falloff's ramp between them, whose
     * ends move), and, for a textured spot, a texel. */
    pbdr_context *ctx = test_context(0);
    pbdr_scene *sc = grad_load_scene(ctx, room("<emitter type='spot' id='spot'><rgb name='intensity' value='6, 5, 4'/>"
                                               "<float name='cutoff_angle' value='30'/>"
                                               "<float name='beam_width' value='18'/>"
                                               "<transform name='to_world'><lookat origin='0.2,1.8,0.5' "
                                               "target='0,0,0' up='0,0,1'/></transform></emitter>"));
    image w = pattern_weighting(ctx, sc);
    const grad_case cases[] = {
        {"spot.intensity.value", 1, 1.f, 16, 16, 16, 16},
        {"spot.cutoff_angle", 0, 0.5f, 32, 16, 32, 16},
        {"spot.beam_width", 0, 0.5f, 48, 16, 48, 16},
    };
    for (size_t i = 0; i < sizeof cases / sizeof *cases; i++)
        check_parameter(ctx, sc, &w, cases[i]);
    image_free(&w);
    pbdr_scene_release(sc);

    write_exr(ctx, "spot.exr", 4, 4, spot_texels);
    sc = grad_load_scene(ctx, room("<emitter type='spot' id='tspot'><rgb name='intensity' value='8'/>"
                                   "<float name='cutoff_angle' value='35'/>"
                                   "<texture name='texture' type='bitmap'><string name='filename' value='spot.exr'/>"
                                   "</texture><transform name='to_world'><lookat origin='0.2,1.8,0.5' "
                                   "target='0,0,0' up='0,0,1'/></transform></emitter>"));
    CHECK_MSG(params_find(&sc->params, "tspot.cutoff_angle") == NULL,
              "a textured spot's angles have no derivative (the lookup moves): they must not be offered");
    w = pattern_weighting(ctx, sc);
    check_parameter(ctx, sc, &w, (grad_case){"tspot.texture.data", 3 * (1 * 4 + 2) + 0, 0.2f, 128, 16, 64, 16});
    check_parameter(ctx, sc, &w, (grad_case){"tspot.intensity.value", 2, 1.f, 16, 16, 16, 16});
    image_free(&w);
    pbdr_scene_release(sc);
    pbdr_context_release(ctx);
}

static double slide_texels(int x, int y, int c) { return 0.2 + 0.25 * ((x + 3 * y + c) % 4); }

TEST(grad_emitters_projector)
{
    /* A projector casting a 4 x 3 image on the floor and the wall: its
     * scale and a texel, and the scale of a constant projector. */
    pbdr_context *ctx = test_context(0);
    write_exr(ctx, "slide.exr", 4, 3, slide_texels);
    pbdr_scene *sc = grad_load_scene(ctx, room("<emitter type='projector' id='proj'><float name='fov' value='50'/>"
                                               "<float name='scale' value='1.5'/>"
                                               "<texture name='irradiance' type='bitmap'>"
                                               "<string name='filename' value='slide.exr'/></texture>"
                                               "<transform name='to_world'><lookat origin='0.3,1.5,3' "
                                               "target='0,0.6,0' up='0,1,0'/></transform></emitter>"));
    image w = pattern_weighting(ctx, sc);
    const grad_case cases[] = {
        {"proj.scale", 0, 0.3f, 16, 16, 16, 16},
        {"proj.irradiance.data", 3 * (1 * 4 + 1) + 2, 0.1f, 16, 16, 16, 16},
    };
    for (size_t i = 0; i < sizeof cases / sizeof *cases; i++)
        check_parameter(ctx, sc, &w, cases[i]);
    image_free(&w);
    pbdr_scene_release(sc);
    sc = grad_load_scene(ctx, room("<emitter type='projector' id='proj'><float name='fov' value='40'/>"
                                   "<rgb name='irradiance' value='0.5, 0.7, 0.9'/>"
                                   "<transform name='to_world'><lookat origin='0.3,1.5,3' "
                                   "target='0,0.6,0' up='0,1,0'/></transform></emitter>"));
    w = pattern_weighting(ctx, sc);
    check_parameter(ctx, sc, &w, (grad_case){"proj.irradiance.value", 1, 0.2f, 16, 16, 16, 16});
    check_parameter(ctx, sc, &w, (grad_case){"proj.scale", 0, 0.2f, 16, 16, 16, 16});
    image_free(&w);
    pbdr_scene_release(sc);
    pbdr_context_release(ctx);
}

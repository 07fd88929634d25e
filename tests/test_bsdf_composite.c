/* The composite materials: blendbsdf, mask, bumpmap, normalmap. Sampling
 * against evaluation (quadrature, Dirac frequencies, chi-square), energy,
 * reciprocity, the analytic limits (a blend of two identical BSDFs is that
 * BSDF; a mask of opacity 1 is its nested BSDF, of opacity 0 a null
 * pass-through; an identity normal map is its nested BSDF), perturbed frames
 * built by hand, the texture's uv gradient against central differences, and
 * a masked surface in whole renders (`volpath`: invisible at opacity 0). */
#include <math.h>
#include <stdio.h>
#include <string.h>

#include "bsdf_check.h"
#include "core/image.h"
#include "core/rng.h"
#include "grad_util.h"
#include "pbdr.h"
#include "test.h"

static const float test_cos[3] = {0.95f, 0.55f, 0.15f};
static const float test_phi[3] = {0.3f, 1.9f, 4.2f};

/* Sampling checks at three incidences (and from below when two-sided or
 * transmissive); returns the largest albedo (quadrature + Dirac) seen from
 * above (from inside a dielectric radiance grows by eta^2 when it leaves). */
static double check_at_three_angles(const char *what, const char *xml, int below, int n)
{
    bsdf_check_loaded l = bsdf_check_load_one(xml);
    double worst = 0.0;
    for (int side = 0; side <= below; side++)
        for (int i = 0; i < 3; i++) {
            vec3 wi = bsdf_check_dir(test_cos[i], test_phi[i]);
            if (side)
                wi.z = -wi.z;
            vec3 centre = v3(-wi.x, -wi.y, wi.z);
            char label[160];
            snprintf(label, sizeof label, "%s (wi %d%s)", what, i, side ? ", below" : "");
            bsdf_check_result r = bsdf_check_sampling(label, l.b, &l.hit, wi, centre, n, 1000 + 10 * i + side);
            printf("    %s: albedo %.4f + Dirac %.4f (red), mean weight %.4f, non-Dirac share %.3f, "
                   "chi-square p %.3f\n",
                   label, r.albedo[0], r.dirac[0], r.mean[0], r.smooth_fraction, r.chi2_p);
            for (int c = 0; c < 3 && !side; c++)
                worst = fmax(worst, r.albedo[c] + r.dirac[c]);
        }
    bsdf_check_unload(&l);
    return worst;
}

static void write_texture(const char *name, int w, int h, int channels, double (*f)(int, int, int))
{
    pbdr_context *ctx = test_context(1);
    image img;
    REQUIRE_OK(ctx, image_alloc(ctx, &img, w, h, channels));
    for (int y = 0; y < h; y++)
        for (int x = 0; x < w; x++)
            for (int c = 0; c < channels; c++)
                img.data[((size_t)y * w + x) * channels + c] = (float)f(x, y, c);
    REQUIRE_OK(ctx, image_write(ctx, test_path(name), &img));
    image_free(&img);
    pbdr_context_release(ctx);
}

static double weight_texels(int x, int y, int c)
{
    (void)c;
    return 0.15 + 0.7 * (double)((x * 5 + y * 3) % 7) / 6.0;
}

/* --------------------------------------------------------------- blend */

TEST(bsdf_blend_sampling)
{
    write_texture("weight.exr", 6, 5, 3, weight_texels);
    double a = check_at_three_angles("blend diffuse + ggx",
                                     "<bsdf type='blendbsdf'><float name='weight' value='0.4'/>"
                                     "<bsdf type='diffuse'><rgb name='reflectance' value='0.8, 0.3, 0.2'/></bsdf>"
                                     "<bsdf type='roughconductor'><string name='distribution' value='ggx'/>"
                                     "<float name='alpha' value='0.3'/></bsdf></bsdf>",
                                     0, 60000);
    CHECK_MSG(a <= 1.0 + 3e-3, "albedo %.5f > 1", a);
    a = check_at_three_angles("blend diffuse + mirror (textured weight)",
                              "<bsdf type='blendbsdf'><texture type='bitmap' name='weight'>"
                              "<string name='filename' value='weight.exr'/></texture>"
                              "<bsdf type='diffuse'/><bsdf type='conductor'><string name='material' value='Au'/>"
                              "</bsdf></bsdf>",
                              0, 60000);
    CHECK_MSG(a <= 1.0 + 3e-3, "albedo %.5f > 1", a);
    /* Both reflect into the mirror direction: the coefficients and the
     * probabilities of the two lobes add up there. */
    a = check_at_three_angles("blend conductor + dielectric",
                              "<bsdf type='blendbsdf'><float name='weight' value='0.35'/>"
                              "<bsdf type='conductor'><string name='material' value='Cu'/></bsdf>"
                              "<bsdf type='dielectric'><float name='int_ior' value='1.7'/></bsdf></bsdf>",
                              1, 40000);
    CHECK_MSG(a <= 1.0 + 3e-3, "albedo %.5f > 1", a);
    a = check_at_three_angles("blend of blends",
                              "<bsdf type='blendbsdf'><float name='weight' value='0.7'/>"
                              "<bsdf type='blendbsdf'><float name='weight' value='0.5'/><bsdf type='diffuse'/>"
                              "<bsdf type='conductor'/></bsdf>"
                              "<bsdf type='roughconductor'><float name='alpha' value='0.5'/></bsdf></bsdf>",
                              0, 60000);
    CHECK_MSG(a <= 1.0 + 3e-3, "albedo %.5f > 1", a);
}

/* A blend of two identical BSDFs is that BSDF, whatever the weight; a
 * weight of 0 or 1 is one child exactly. */
TEST(bsdf_blend_limits)
{
    static const char *inner = "<bsdf type='roughconductor'><string name='distribution' value='ggx'/>"
                               "<float name='alpha_u' value='0.2'/><float name='alpha_v' value='0.4'/></bsdf>";
    char xml[2048];
    snprintf(xml, sizeof xml, "<bsdf type='blendbsdf'><float name='weight' value='0.37'/>%s%s</bsdf>", inner, inner);
    bsdf_check_loaded l = bsdf_check_load_one(xml), ref = bsdf_check_load_one(inner);
    char xml0[2048], xml1[2048];
    static const char *other = "<bsdf type='diffuse'><rgb name='reflectance' value='0.3'/></bsdf>";
    snprintf(xml0, sizeof xml0, "<bsdf type='blendbsdf'><float name='weight' value='0'/>%s%s</bsdf>", inner, other);
    snprintf(xml1, sizeof xml1, "<bsdf type='blendbsdf'><float name='weight' value='1'/>%s%s</bsdf>", other, inner);
    bsdf_check_loaded w0 = bsdf_check_load_one(xml0), w1 = bsdf_check_load_one(xml1);
    rng r = rng_seed(4, 4);
    for (int k = 0; k < 500; k++) {
        vec3 wi = bsdf_check_dir(0.05f + 0.95f * rng_next(&r), 6.28f * rng_next(&r));
        vec3 wo = bsdf_check_dir(0.05f + 0.95f * rng_next(&r), 6.28f * rng_next(&r));
        vec3 e = bsdf_eval(ref.b, &ref.hit, wi, wo);
        float p = bsdf_pdf(ref.b, &ref.hit, wi, wo);
        const bsdf_check_loaded *list[3] = {&l, &w0, &w1};
        for (int j = 0; j < 3; j++) {
            vec3 f = bsdf_eval(list[j]->b, &list[j]->hit, wi, wo);
            CHECK_NEAR(f.x, e.x, 1e-6 * fabs(e.x) + 1e-9);
            CHECK_NEAR(f.z, e.z, 1e-6 * fabs(e.z) + 1e-9);
            CHECK_NEAR(bsdf_pdf(list[j]->b, &list[j]->hit, wi, wo), p, 1e-6 * p + 1e-9);
        }
        float u1 = rng_next(&r);
        vec2 u2 = {rng_next(&r), rng_next(&r)};
        bsdf_sample a, b;
        int ok_a = bsdf_sample_dir(ref.b, &ref.hit, wi, u1, u2, &a);
        int ok_b = bsdf_sample_dir(w1.b, &w1.hit, wi, u1, u2, &b);
        CHECK(ok_a == ok_b);
        if (ok_a && ok_b) {
            CHECK_NEAR(a.wo.x, b.wo.x, 1e-6);
            CHECK_NEAR(a.weight.y, b.weight.y, 1e-5 * a.weight.y);
        }
    }
    bsdf_check_unload(&l), bsdf_check_unload(&ref), bsdf_check_unload(&w0), bsdf_check_unload(&w1);
}

TEST(bsdf_blend_reciprocity)
{
    bsdf_check_loaded l = bsdf_check_load_one("<bsdf type='blendbsdf'><float name='weight' value='0.6'/>"
                    "<bsdf type='diffuse'><rgb name='reflectance' value='0.2, 0.5, 0.7'/></bsdf>"
                    "<bsdf type='roughconductor'><string name='material' value='Al'/>"
                    "<float name='alpha_u' value='0.1'/><float name='alpha_v' value='0.3'/></bsdf></bsdf>");
    rng r = rng_seed(8, 2);
    for (int k = 0; k < 2000; k++) {
        vec3 wi = bsdf_check_dir(fmaxf(rng_next(&r), 0.02f), 6.28f * rng_next(&r));
        vec3 wo = bsdf_check_dir(fmaxf(rng_next(&r), 0.02f), 6.28f * rng_next(&r));
        vec3 a = vscale(bsdf_eval(l.b, &l.hit, wi, wo), wi.z), b = vscale(bsdf_eval(l.b, &l.hit, wo, wi), wo.z);
        for (int c = 0; c < 3; c++)
            CHECK_MSG(fabs(vcomp(a, c) - vcomp(b, c)) <= 1e-4 * fmax(fabs(vcomp(a, c)), fabs(vcomp(b, c))) + 1e-9,
                      "f(wi, wo) cos_i cos_o = %.7g, swapped %.7g", vcomp(a, c), vcomp(b, c));
    }
    bsdf_check_unload(&l);
}

/* ---------------------------------------------------------------- mask */

TEST(bsdf_mask_sampling)
{
    double a = check_at_three_angles("mask diffuse", "<bsdf type='mask'><float name='opacity' value='0.3'/>"
                                                     "<bsdf type='diffuse'/></bsdf>",
                                     1, 60000);
    CHECK_MSG(a <= 1.0 + 3e-3, "albedo %.5f > 1", a);
    a = check_at_three_angles("mask rough ggx", "<bsdf type='mask'><float name='opacity' value='0.8'/>"
                                                "<bsdf type='roughconductor'><string name='distribution' value='ggx'/>"
                                                "<float name='alpha' value='0.25'/></bsdf></bsdf>",
                              0, 60000);
    CHECK_MSG(a <= 1.0 + 3e-3, "albedo %.5f > 1", a);
    a = check_at_three_angles("mask dielectric", "<bsdf type='mask'><float name='opacity' value='0.5'/>"
                                                 "<bsdf type='dielectric'/></bsdf>",
                              1, 40000);
    CHECK_MSG(a <= 1.0 + 3e-3, "albedo %.5f > 1", a);
    /* Two null components (the outer mask's and the inner one's) pass
     * through in the same direction: their shares add up. */
    a = check_at_three_angles("mask of a mask of a blend",
                              "<bsdf type='mask'><float name='opacity' value='0.6'/>"
                              "<bsdf type='mask'><float name='opacity' value='0.5'/>"
                              "<bsdf type='blendbsdf'><float name='weight' value='0.5'/><bsdf type='diffuse'/>"
                              "<bsdf type='conductor'/></bsdf></bsdf></bsdf>",
                              0, 60000);
    CHECK_MSG(a <= 1.0 + 3e-3, "albedo %.5f > 1", a);
}

/* Opacity 1 is the nested BSDF; opacity 0 a null pass-through (weight 1,
 * towards -wi, null transmission 1); in between the null transmission is
 * 1 - opacity (Mitsuba's eval_null_transmission). */
TEST(bsdf_mask_limits)
{
    static const char *inner = "<bsdf type='roughconductor'><float name='alpha' value='0.3'/></bsdf>";
    char x1[1024], x0[1024], xh[1024];
    snprintf(x1, sizeof x1, "<bsdf type='mask'><float name='opacity' value='1'/>%s</bsdf>", inner);
    snprintf(x0, sizeof x0, "<bsdf type='mask'><float name='opacity' value='0'/>%s</bsdf>", inner);
    snprintf(xh, sizeof xh, "<bsdf type='mask'><float name='opacity' value='0.25'/>%s</bsdf>", inner);
    bsdf_check_loaded one = bsdf_check_load_one(x1), zero = bsdf_check_load_one(x0), quarter = bsdf_check_load_one(xh), ref = bsdf_check_load_one(inner);
    CHECK(one.b->flags & BSDF_FLAG_NULL);
    CHECK_NEAR(bsdf_null_transmission(one.b, &one.hit, v3(0.f, 0.f, 1.f)).x, 0.0, 0.0);
    CHECK_NEAR(bsdf_null_transmission(zero.b, &zero.hit, v3(0.f, 0.f, 1.f)).x, 1.0, 0.0);
    CHECK_NEAR(bsdf_null_transmission(quarter.b, &quarter.hit, v3(0.f, 0.f, 1.f)).x, 0.75, 1e-7);
    CHECK_NEAR(bsdf_null_transmission(ref.b, &ref.hit, v3(0.f, 0.f, 1.f)).x, 0.0, 0.0);
    rng r = rng_seed(5, 6);
    for (int k = 0; k < 500; k++) {
        vec3 wi = bsdf_check_dir(0.05f + 0.95f * rng_next(&r), 6.28f * rng_next(&r));
        vec3 wo = bsdf_check_dir(0.05f + 0.95f * rng_next(&r), 6.28f * rng_next(&r));
        vec3 e = bsdf_eval(ref.b, &ref.hit, wi, wo), f = bsdf_eval(one.b, &one.hit, wi, wo);
        CHECK(e.x == f.x && e.y == f.y && bsdf_pdf(ref.b, &ref.hit, wi, wo) == bsdf_pdf(one.b, &one.hit, wi, wo));
        CHECK(visblack(bsdf_eval(zero.b, &zero.hit, wi, wo)) && bsdf_pdf(zero.b, &zero.hit, wi, wo) == 0.f);
        vec3 q = bsdf_eval(quarter.b, &quarter.hit, wi, wo);
        CHECK_NEAR(q.y, 0.25 * e.y, 1e-6 * e.y + 1e-9);
        float u1 = rng_next(&r);
        vec2 u2 = {rng_next(&r), rng_next(&r)};
        bsdf_sample s;
        CHECK(bsdf_sample_dir(zero.b, &zero.hit, wi, u1, u2, &s));
        CHECK(s.delta == BSDF_SAMPLE_NULL && s.wo.x == -wi.x && s.wo.z == -wi.z && s.weight.x == 1.f &&
              s.pdf == 1.f && s.eta == 1.f);
        bsdf_sample a, b;
        int ok_a = bsdf_sample_dir(ref.b, &ref.hit, wi, u1, u2, &a);
        int ok_b = bsdf_sample_dir(one.b, &one.hit, wi, u1, u2, &b);
        CHECK(ok_a == ok_b);
        if (ok_a && ok_b)
            CHECK(a.wo.x == b.wo.x && fabsf(a.weight.x - b.weight.x) <= 1e-5f * a.weight.x);
    }
    bsdf_check_unload(&one), bsdf_check_unload(&zero), bsdf_check_unload(&quarter), bsdf_check_unload(&ref);
}

/* ------------------------------------------------- bump and normal maps */

/* The uv gradient of a bitmap (bsdf bump maps read it) against central
 * differences of its lookup, through a uv transform with a rotation. */
static double height_texels(int x, int y, int c)
{
    (void)c;
    return sin(0.9 * x) * cos(0.7 * y) + 0.05 * x * y;
}

TEST(texture_uv_gradient_matches_central_differences)
{
    write_texture("height.exr", 9, 9, 1, height_texels);
    bsdf_check_loaded l = bsdf_check_load_one("<bsdf type='bumpmap'><texture type='bitmap' name='h'><string name='filename' value='height.exr'/>"
                    "<transform name='to_uv'><rotate z='1' angle='25'/><scale x='1.3' y='0.8'/></transform>"
                    "</texture><bsdf type='diffuse'/></bsdf>");
    const texture *t = l.b->perturb.map;
    rng r = rng_seed(9, 1);
    int compared = 0;
    for (int k = 0; k < 300; k++) {
        surface_hit h = l.hit;
        h.uv = (vec2){0.2f + 0.6f * rng_next(&r), 0.2f + 0.6f * rng_next(&r)};
        vec2 g = texture_eval1_grad(t, &h);
        float eps = 1e-3f;
        surface_hit p[4] = {h, h, h, h};
        p[0].uv.x += eps, p[1].uv.x -= eps, p[2].uv.y += eps, p[3].uv.y -= eps;
        double fx = (texture_eval1(t, &p[0]) - texture_eval1(t, &p[1])) / (2.0 * eps);
        double fy = (texture_eval1(t, &p[2]) - texture_eval1(t, &p[3])) / (2.0 * eps);
        /* Skip lookups whose stencil crosses a texel boundary (a kink). */
        size_t i0[4], i1[4];
        float w[4];
        texture_eval_weights(t, h.uv, i0, w);
        int same = 1;
        for (int j = 0; j < 4; j++) {
            texture_eval_weights(t, p[j].uv, i1, w);
            same &= i1[0] == i0[0];
        }
        if (!same)
            continue;
        CHECK_MSG(fabs(g.x - fx) <= 2e-3 * fmax(fabs(fx), 1.0) && fabs(g.y - fy) <= 2e-3 * fmax(fabs(fy), 1.0),
                  "uv (%.4f %.4f): gradient (%.5f %.5f), central differences (%.5f %.5f)", h.uv.x, h.uv.y, g.x, g.y,
                  fx, fy);
        compared++;
    }
    CHECK(compared > 150);
    bsdf_check_unload(&l);
}

/* Estevez et al. 2019's shadowing term, written out independently. */
static double terminator(vec3 n, vec3 w)
{
    double tn = (1.0 - (double)n.z * n.z) / ((double)n.z * n.z), tw = (1.0 - (double)w.z * w.z) / ((double)w.z * w.z);
    double a2 = fmin(0.125 * tn, 1.0);
    return 2.0 / (1.0 + sqrt(1.0 + a2 * tw));
}

/* An identity normal map reproduces its nested BSDF exactly, anisotropy
 * included; a tilted one evaluates the nested BSDF in the frame built by
 * hand (n, s = x orthogonalised, t = n x s) times the shadowing term. */
TEST(bsdf_normalmap_identity_and_tilt)
{
    static const char *inner = "<bsdf type='roughconductor'><string name='distribution' value='ggx'/>"
                               "<string name='material' value='Al'/><float name='alpha_u' value='0.25'/>"
                               "<float name='alpha_v' value='0.05'/></bsdf>";
    char xi[1024], xt[1024], xs[1024];
    vec3 n = vnormalize(v3(0.5f, -0.2f, 0.84f));
    snprintf(xi, sizeof xi, "<bsdf type='normalmap'><rgb name='normalmap' value='0.5, 0.5, 1'/>%s</bsdf>", inner);
    snprintf(xt, sizeof xt,
             "<bsdf type='normalmap'><rgb name='normalmap' value='%.8f, %.8f, %.8f'/>"
             "<boolean name='use_shadowing_function' value='false'/>%s</bsdf>",
             0.5 * n.x + 0.5, 0.5 * n.y + 0.5, 0.5 * n.z + 0.5, inner);
    snprintf(xs, sizeof xs, "<bsdf type='normalmap'><rgb name='normalmap' value='%.8f, %.8f, %.8f'/>%s</bsdf>",
             0.5 * n.x + 0.5, 0.5 * n.y + 0.5, 0.5 * n.z + 0.5, inner);
    bsdf_check_loaded id = bsdf_check_load_one(xi), tilt = bsdf_check_load_one(xt), shad = bsdf_check_load_one(xs), ref = bsdf_check_load_one(inner);
    vec3 s = vnormalize(vsub(v3(1.f, 0.f, 0.f), vscale(n, n.x)));
    frame f = {s, vcross(n, s), n};
    rng r = rng_seed(12, 3);
    int tilted = 0;
    for (int k = 0; k < 1000; k++) {
        vec3 wi = bsdf_check_dir(0.05f + 0.95f * rng_next(&r), 6.28f * rng_next(&r));
        vec3 wo = bsdf_check_dir(0.05f + 0.95f * rng_next(&r), 6.28f * rng_next(&r));
        vec3 e = bsdf_eval(ref.b, &ref.hit, wi, wo), g = bsdf_eval(id.b, &id.hit, wi, wo);
        CHECK(fabsf(e.x - g.x) <= 1e-6f * e.x && fabsf(e.z - g.z) <= 1e-6f * e.z);
        float p = bsdf_pdf(ref.b, &ref.hit, wi, wo);
        CHECK_NEAR(bsdf_pdf(id.b, &id.hit, wi, wo), p, 1e-6 * p);
        float u1 = rng_next(&r);
        vec2 u2 = {rng_next(&r), rng_next(&r)};
        bsdf_sample a, b;
        int ok_a = bsdf_sample_dir(ref.b, &ref.hit, wi, u1, u2, &a);
        int ok_b = bsdf_sample_dir(id.b, &id.hit, wi, u1, u2, &b);
        CHECK(ok_a == ok_b);
        if (ok_a && ok_b)
            CHECK(fabsf(a.wo.x - b.wo.x) <= 1e-6f && fabsf(a.weight.y - b.weight.y) <= 1e-5f * a.weight.y);
        /* The tilted map: wi faces the tilted normal here (no flip). */
        vec3 li = frame_to_local(&f, wi), lo = frame_to_local(&f, wo);
        if (li.z <= 0.f || lo.z <= 0.f)
            continue;
        vec3 want = bsdf_eval(ref.b, &ref.hit, li, lo), got = bsdf_eval(tilt.b, &tilt.hit, wi, wo);
        vec3 got_s = bsdf_eval(shad.b, &shad.hit, wi, wo);
        double T = terminator(n, wo);
        for (int c = 0; c < 3; c++) {
            CHECK_NEAR(vcomp(got, c), vcomp(want, c), 2e-5 * vcomp(want, c) + 1e-9);
            CHECK_NEAR(vcomp(got_s, c), T * vcomp(want, c), 2e-5 * vcomp(want, c) + 1e-9);
        }
        CHECK_NEAR(bsdf_pdf(tilt.b, &tilt.hit, wi, wo), bsdf_pdf(ref.b, &ref.hit, li, lo),
                   2e-5 * bsdf_pdf(ref.b, &ref.hit, li, lo) + 1e-9);
        tilted++;
    }
    CHECK(tilted > 200);
    bsdf_check_unload(&id), bsdf_check_unload(&tilt), bsdf_check_unload(&shad), bsdf_check_unload(&ref);
}

/* A height field rising along u, h = k u: the bump-mapped normal is that of
 * the surface p + h n, normalize((-k, 0, 1)) with dp/du = x, dp/dv = y
 * (scale 0.5 halves k). */
static double ramp_texels(int x, int y, int c)
{
    (void)y, (void)c;
    return 0.25 * x;
}

static double flat_texels(int x, int y, int c)
{
    (void)x, (void)y, (void)c;
    return 0.4;
}

TEST(bsdf_bumpmap_frame)
{
    write_texture("ramp.exr", 8, 4, 1, ramp_texels);
    bsdf_check_loaded l = bsdf_check_load_one("<bsdf type='bumpmap'><float name='scale' value='0.5'/><texture type='bitmap' name='bump'>"
                    "<string name='filename' value='ramp.exr'/></texture>"
                    "<bsdf type='diffuse'><rgb name='reflectance' value='0.6'/></bsdf></bsdf>");
    bsdf_check_loaded ref = bsdf_check_load_one("<bsdf type='diffuse'><rgb name='reflectance' value='0.6'/></bsdf>");
    float k = 0.5f * 0.25f * 8.f; /* dh/du = 0.25 per texel, 8 texels per unit u */
    vec3 n = vnormalize(v3(-k, 0.f, 1.f));
    rng r = rng_seed(13, 3);
    int compared = 0;
    for (int i = 0; i < 500; i++) {
        vec3 wi = bsdf_check_dir(0.05f + 0.95f * rng_next(&r), 6.28f * rng_next(&r));
        vec3 wo = bsdf_check_dir(0.05f + 0.95f * rng_next(&r), 6.28f * rng_next(&r));
        if (vdot(wi, n) <= 0.f || vdot(wo, n) <= 0.f)
            continue;
        /* Diffuse: f cos = R / pi (n . wo), times the shadowing term. */
        vec3 got = bsdf_eval(l.b, &l.hit, wi, wo);
        double want = 0.6 / M_PI * vdot(n, wo) * terminator(n, wo);
        CHECK_NEAR(got.y, want, 1e-4 * want);
        compared++;
    }
    CHECK(compared > 100);
    /* A constant height field does nothing. */
    write_texture("flat.exr", 4, 4, 1, flat_texels);
    bsdf_check_loaded flat = bsdf_check_load_one("<bsdf type='bumpmap'><texture type='bitmap' name='bump'>"
                       "<string name='filename' value='flat.exr'/></texture>"
                       "<bsdf type='diffuse'><rgb name='reflectance' value='0.6'/></bsdf></bsdf>");
    vec3 wi = bsdf_check_dir(0.7f, 1.f), wo = bsdf_check_dir(0.4f, 3.f);
    CHECK_NEAR(bsdf_eval(flat.b, &flat.hit, wi, wo).x, bsdf_eval(ref.b, &ref.hit, wi, wo).x, 1e-7);
    bsdf_check_unload(&l), bsdf_check_unload(&ref), bsdf_check_unload(&flat);
}

TEST(bsdf_bump_and_normal_map_sampling)
{
    write_texture("ramp.exr", 8, 4, 1, ramp_texels);
    double a = check_at_three_angles("bumpmap diffuse",
                                     "<bsdf type='bumpmap'><float name='scale' value='0.3'/>"
                                     "<texture type='bitmap' name='bump'><string name='filename' value='ramp.exr'/>"
                                     "</texture><bsdf type='diffuse'/></bsdf>",
                                     0, 60000);
    CHECK_MSG(a <= 1.0 + 3e-3, "albedo %.5f > 1", a);
    a = check_at_three_angles("normalmap ggx",
                              "<bsdf type='normalmap'><rgb name='normalmap' value='0.7, 0.4, 0.9'/>"
                              "<bsdf type='roughconductor'><string name='distribution' value='ggx'/>"
                              "<float name='alpha_u' value='0.2'/><float name='alpha_v' value='0.35'/></bsdf></bsdf>",
                              0, 60000);
    CHECK_MSG(a <= 1.0 + 3e-3, "albedo %.5f > 1", a);
    a = check_at_three_angles("normalmap mirror",
                              "<bsdf type='normalmap'><rgb name='normalmap' value='0.6, 0.45, 0.95'/>"
                              "<bsdf type='conductor'/></bsdf>",
                              0, 20000);
    CHECK_MSG(a <= 1.0 + 3e-3, "albedo %.5f > 1", a);
}

/* -------------------------------------------------- masks in whole renders */

/* A wall under an area light, seen through a masked quad that covers the
 * view and shades part of the wall. */
static const char *masked_scene(const char *integrator, const char *quad_bsdf)
{
    static char xml[8192];
    snprintf(xml, sizeof xml,
             "<scene version='3.0.0'>"
             "<integrator type='%s'><integer name='max_depth' value='12'/></integrator>"
             "<sensor type='perspective'><float name='fov' value='40'/>"
             "<transform name='to_world'><lookat origin='0,0,4' target='0,0,0' up='0,1,0'/></transform>"
             "<film type='hdrfilm'><integer name='width' value='16'/><integer name='height' value='16'/>"
             "<rfilter type='box'/></film></sensor>"
             "<shape type='rectangle'><bsdf type='diffuse'><rgb name='reflectance' value='0.7, 0.5, 0.3'/></bsdf>"
             "</shape>"
             "%s"
             "<shape type='rectangle'><transform name='to_world'><scale value='0.5'/><rotate x='1' angle='150'/>"
             "<translate y='1.5' z='2'/></transform><emitter type='area'><rgb name='radiance' value='8'/></emitter>"
             "</shape></scene>",
             integrator, quad_bsdf);
    return xml;
}

static double mean_brightness(const char *xml, int spp, uint64_t seed, double *sem)
{
    pbdr_context *ctx = test_context(0);
    pbdr_scene *sc = grad_load_scene(ctx, xml);
    enum { BATCHES = 8 };
    double m[BATCHES], sum = 0.0, sum2 = 0.0;
    for (int b = 0; b < BATCHES; b++) {
        image img = grad_render(ctx, sc, spp, seed + (uint64_t)b);
        double s = 0.0;
        for (size_t i = 0; i < (size_t)img.width * img.height * 3; i++)
            s += img.data[i];
        m[b] = s / ((double)img.width * img.height * 3);
        sum += m[b], sum2 += m[b] * m[b];
        image_free(&img);
    }
    double mean = sum / BATCHES;
    *sem = sqrt(fmax(sum2 / BATCHES - mean * mean, 0.0) / (BATCHES - 1));
    pbdr_scene_release(sc);
    pbdr_context_release(ctx);
    return mean;
}

/* Opacity 0: `volpath` crosses the quad as if it were not there (shadow
 * rays included); `path` samples the pass-through as a Dirac bounce and
 * lets no shadow ray through, as Mitsuba's does, which still converges to
 * the same image with an area light and depth to spare. Opacity 1: the
 * nested BSDF. */
TEST(mask_in_renders)
{
    static const char quad[] = "<shape type='rectangle'><transform name='to_world'><scale value='1.4'/>"
                               "<translate z='1'/></transform>%s</shape>";
    char masked0[1024], masked1[1024], plain[1024];
    snprintf(masked0, sizeof masked0, quad,
             "<bsdf type='mask'><float name='opacity' value='0'/><bsdf type='diffuse'/></bsdf>");
    snprintf(masked1, sizeof masked1, quad,
             "<bsdf type='mask'><float name='opacity' value='1'/><bsdf type='twosided'><bsdf type='diffuse'/></bsdf>"
             "</bsdf>");
    snprintf(plain, sizeof plain, quad, "<bsdf type='twosided'><bsdf type='diffuse'/></bsdf>");
    double s_ref, s_vol, s_path;
    double ref = mean_brightness(masked_scene("volpath", ""), 16, 10, &s_ref);
    double vol = mean_brightness(masked_scene("volpath", masked0), 16, 20, &s_vol);
    double path = mean_brightness(masked_scene("path", masked0), 256, 30, &s_path);
    printf("    without the quad %.5f +- %.5f; opacity 0: volpath %.5f +- %.5f, path %.5f +- %.5f\n", ref, s_ref, vol,
           s_vol, path, s_path);
    CHECK(ref > 0.01);
    CHECK_MSG(fabs(vol - ref) <= 4.0 * sqrt(s_ref * s_ref + s_vol * s_vol) + 2e-3 * ref, "volpath %.5f vs %.5f", vol,
              ref);
    CHECK_MSG(fabs(path - ref) <= 4.0 * sqrt(s_ref * s_ref + s_path * s_path) + 2e-3 * ref, "path %.5f vs %.5f", path,
              ref);
    double s_m, s_p;
    double m1 = mean_brightness(masked_scene("volpath", masked1), 16, 40, &s_m);
    double p1 = mean_brightness(masked_scene("volpath", plain), 16, 50, &s_p);
    printf("    opacity 1 %.5f +- %.5f; the nested BSDF alone %.5f +- %.5f\n", m1, s_m, p1, s_p);
    CHECK(fabs(m1 - ref) > 0.05 * ref);
    CHECK_MSG(fabs(m1 - p1) <= 4.0 * sqrt(s_m * s_m + s_p * s_p) + 2e-3 * p1, "opacity 1: %.5f vs %.5f", m1, p1);
}

/* The tangent frame normal maps and anisotropic BSDFs see: dp/du and dp/dv
 * as Mitsuba's shapes define them, and the shading frame's s axis along
 * dp/du (a rectangle: to_world's x axis, twice over for uv in [0, 1]; a
 * sphere: 2 pi r (-y, x, 0) and pi r (z cos phi, z sin phi, -sin theta)). */
TEST(surface_hit_tangents)
{
    pbdr_context *ctx = test_context(1);
    pbdr_scene *sc = grad_load_scene(ctx, "<scene version='3.0.0'>"
                                          "<shape type='rectangle'><transform name='to_world'><scale x='1.5'/>"
                                          "<rotate z='1' angle='30'/></transform></shape>"
                                          "<shape type='sphere'><point name='center' x='0' y='0' z='5'/>"
                                          "<float name='radius' value='0.5'/></shape></scene>");
    surface_hit h;
    CHECK(scene_intersect(sc, v3(0.2f, 0.1f, -2.f), v3(0.f, 0.f, 1.f), 0.f, INFINITY, &h) && h.shape == &sc->shapes[0]);
    float c = cosf(PI_F / 6.f), s = sinf(PI_F / 6.f);
    CHECK_NEAR(h.dp_du.x, 3.f * c, 1e-5);
    CHECK_NEAR(h.dp_du.y, 3.f * s, 1e-5);
    CHECK_NEAR(h.dp_dv.x, -2.f * s, 1e-5);
    CHECK_NEAR(h.dp_dv.y, 2.f * c, 1e-5);
    CHECK_NEAR(h.sh.s.x, c, 1e-5);
    CHECK_NEAR(h.sh.s.y, s, 1e-5);
    CHECK_NEAR(vdot(vcross(h.sh.s, h.sh.t), h.sh.n), 1.0, 1e-5);
    /* A point on the sphere at polar angle 60 degrees, azimuth 45. */
    vec3 dir = bsdf_check_dir(0.5f, PI_F / 4.f), centre = v3(0.f, 0.f, 5.f);
    CHECK(scene_intersect(sc, vmadd(centre, dir, 2.f), vneg(dir), 0.f, INFINITY, &h) && h.shape == &sc->shapes[1]);
    vec3 want_u = vscale(v3(-dir.y, dir.x, 0.f), 2.f * PI_F * 0.5f);
    float st = sqrtf(1.f - 0.25f);
    vec3 want_v = vscale(v3(0.5f * dir.x / st, 0.5f * dir.y / st, -st), PI_F * 0.5f);
    CHECK(vlen(vsub(h.dp_du, want_u)) < 1e-4f && vlen(vsub(h.dp_dv, want_v)) < 1e-4f);
    CHECK(vdot(h.sh.s, vnormalize(want_u)) > 1.f - 1e-5f);
    pbdr_scene_release(sc);
    pbdr_context_release(ctx);
}

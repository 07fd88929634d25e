/* The two-triangle toy problem (demos/triangles2d): the exact image against
 * areas known in closed form, the exact gradient against finite differences,
 * the Monte Carlo gradient (interior + edge sampling) against the exact one,
 * its N^-1/2 convergence, and degenerate inputs. */
#include "test.h"

#include <string.h>

#include "core/rng.h"
#include "demos/triangles2d/tri2d.h"

#define W 64
#define H 48

/* Triangles overlapping (the front one hides part of the back one), of
 * opposite orientations, and the front one's vertex 2 beyond the right
 * border, so two of its edges cross it. The vertices sit on pixel corners and
 * edges pass through others: the special case of the clipping (poly_clip's
 * vertices on the line) that a generic position would never reach. */
static tri2d_scene config_start(void)
{
    tri2d_scene s = {
        .width = W, .height = H,
        .vertex = {{{6, 8}, {44, 4}, {26, 42}}, {{30, 14}, {34, 46}, {72, 24}}},
        .color = {{0.9, 0.35, 0.2}, {0.15, 0.55, 0.9}},
        .background = {0.05, 0.05, 0.1},
    };
    return s;
}

/* The target: each triangle moved by a few pixels, other colours. Moved
 * rather than reshaped, so that along each edge dL/dI mostly keeps its sign
 * and no vertex derivative is a near-cancellation of large terms (those need
 * far more edge samples for the same relative error). */
static tri2d_scene config_target(void)
{
    tri2d_scene s = config_start();
    for (int k = 0; k < 3; k++) {
        s.vertex[0][k][0] += 2.5;
        s.vertex[0][k][1] -= 1.5;
        s.vertex[1][k][0] -= 2;
        s.vertex[1][k][1] += 2.5;
    }
    const double c[2][3] = {{0.8, 0.45, 0.3}, {0.25, 0.5, 0.8}};
    memcpy(s.color, c, sizeof c);
    return s;
}

static double *render(pbdr_context *ctx, const tri2d_scene *s)
{
    double *img = malloc((size_t)s->width * s->height * 3 * sizeof *img);
    REQUIRE_OK(ctx, tri2d_render(ctx, s, img));
    return img;
}

static double exact_grad(pbdr_context *ctx, const tri2d_scene *s, const double *target, double g[TRI2D_PARAMS])
{
    double loss;
    REQUIRE_OK(ctx, tri2d_loss_grad(ctx, s, target, &loss, g));
    return loss;
}

/* Largest |g| among the vertex (first) or colour (second) derivatives. */
static double group_max(const double g[TRI2D_PARAMS], int colours)
{
    double m = 0;
    for (int i = colours ? TRI2D_VERTEX_PARAMS : 0; i < (colours ? TRI2D_PARAMS : TRI2D_VERTEX_PARAMS); i++)
        m = fmax(m, fabs(g[i]));
    return m;
}

/* |a - b| <= rel * max(|b|, floor_frac * group max of b), b the reference:
 * a relative error for the derivatives that matter, an absolute floor for
 * the nearly zero ones (vertex and colour derivatives have different units,
 * so each group has its own floor). */
static void check_grads(const char *what, const double a[TRI2D_PARAMS], const double b[TRI2D_PARAMS],
                        double rel, double floor_frac, int first, int last)
{
    for (int i = first; i < last; i++) {
        double ref = fmax(fabs(b[i]), floor_frac * group_max(b, i >= TRI2D_VERTEX_PARAMS));
        CHECK_MSG(fabs(a[i] - b[i]) <= rel * ref, "%s %s: %.9g vs %.9g (relative %.3g > %.3g)", what,
                  tri2d_param_name(i), a[i], b[i], fabs(a[i] - b[i]) / ref, rel);
    }
}

TEST(tri2d_image_areas)
{
    pbdr_context *ctx = test_context(1);
    /* One right triangle with legs 2 at the origin, nothing in front: pixel
     * (0,0) fully covered, (1,0) and (0,1) half, (1,1) not at all. */
    tri2d_scene s = {.width = 3, .height = 3, .vertex = {{{0, 0}, {2, 0}, {0, 2}}, {{0, 0}, {0, 0}, {0, 0}}},
                     .color = {{1, 0, 0}, {0, 1, 0}}, .background = {0, 0, 1}};
    double img[3 * 3 * 3];
    REQUIRE_OK(ctx, tri2d_render(ctx, &s, img));
    const double red[3][3] = {{1, 0.5, 0}, {0.5, 0, 0}, {0, 0, 0}};
    for (int j = 0; j < 3; j++)
        for (int i = 0; i < 3; i++) {
            CHECK_NEAR(img[(j * 3 + i) * 3 + 0], red[j][i], 1e-14);
            CHECK_NEAR(img[(j * 3 + i) * 3 + 1], 0, 1e-14);
            CHECK_NEAR(img[(j * 3 + i) * 3 + 2], 1 - red[j][i], 1e-14);
        }

    /* Area is conserved: summed over pixels, a triangle inside the image
     * covers its shoelace area, whether its vertices run clockwise or not;
     * a front triangle wholly covering the back one hides it entirely. */
    tri2d_scene c = {.width = W, .height = H, .vertex = {{{10.3, 5.7}, {50.1, 12.9}, {20.6, 40.2}}, {{0, 0}, {0, 0}, {0, 0}}},
                     .color = {{1, 0, 0}, {0, 1, 0}}, .background = {0, 0, 0}};
    double area = 0.5 * fabs((50.1 - 10.3) * (40.2 - 5.7) - (20.6 - 10.3) * (12.9 - 5.7));
    for (int flip = 0; flip < 2; flip++) {
        if (flip) {
            double t[2];
            memcpy(t, c.vertex[0][1], sizeof t);
            memcpy(c.vertex[0][1], c.vertex[0][2], sizeof t);
            memcpy(c.vertex[0][2], t, sizeof t);
        }
        double *im = render(ctx, &c);
        double sum = 0;
        for (int p = 0; p < W * H; p++)
            sum += im[3 * p];
        CHECK_NEAR(sum, area, 1e-9 * area);
        free(im);
    }
    const double big[3][2] = {{-100, -100}, {400, -100}, {-100, 400}};
    memcpy(c.vertex[1], big, sizeof big);
    double *im = render(ctx, &c);
    for (int p = 0; p < W * H; p++) {
        CHECK_NEAR(im[3 * p], 0, 1e-12);
        CHECK_NEAR(im[3 * p + 1], 1, 1e-12);
    }
    free(im);
    pbdr_context_release(ctx);
}

TEST(tri2d_exact_grad_vs_finite_differences)
{
    pbdr_context *ctx = test_context(1);
    tri2d_scene target_scene = config_target(), s = config_start();
    double *target = render(ctx, &target_scene);
    double g[TRI2D_PARAMS], fd[TRI2D_PARAMS], p[TRI2D_PARAMS];
    exact_grad(ctx, &s, target, g);
    tri2d_get_params(&s, p);
    /* The loss is piecewise smooth with C1 seams (a vertex crossing a pixel
     * line): a small step keeps the truncation error there well below the
     * tolerance, and double precision keeps the round-off far below it. */
    const double h = 1e-6;
    for (int i = 0; i < TRI2D_PARAMS; i++) {
        double q[TRI2D_PARAMS], lp, lm;
        tri2d_scene sp = s, sm = s;
        memcpy(q, p, sizeof q);
        q[i] = p[i] + h;
        tri2d_set_params(&sp, q);
        q[i] = p[i] - h;
        tri2d_set_params(&sm, q);
        REQUIRE_OK(ctx, tri2d_loss_grad(ctx, &sp, target, &lp, NULL));
        REQUIRE_OK(ctx, tri2d_loss_grad(ctx, &sm, target, &lm, NULL));
        fd[i] = (lp - lm) / (2 * h);
    }
    check_grads("exact vs FD", g, fd, 1e-4, 1e-3, 0, TRI2D_PARAMS);
    for (int i = 0; i < TRI2D_VERTEX_PARAMS; i++)
        CHECK_MSG(fabs(g[i]) > 1e-3 * group_max(g, 0), "%s: derivative %g too small to test", tri2d_param_name(i), g[i]);
    free(target);
    pbdr_context_release(ctx);
}

static double cross3(const double *a, const double *b, const double *c)
{
    return (b[0] - a[0]) * (c[1] - a[1]) - (c[0] - a[0]) * (b[1] - a[1]);
}

/* Whether the loss is differentiable at s: no zero-area triangle (the area
 * of a triangle has a kink there), no edge along a pixel line, no two edges
 * on one line. Vertices on pixel corners and on the other triangle's edges
 * are allowed: there the areas are still C1. */
static int lattice_generic(const tri2d_scene *s)
{
    for (int t = 0; t < 2; t++) {
        const double (*v)[2] = s->vertex[t];
        if (cross3(v[0], v[1], v[2]) == 0)
            return 0;
        for (int k = 0; k < 3; k++) {
            const double *a = v[k], *b = v[(k + 1) % 3];
            if (a[0] == b[0] || a[1] == b[1])
                return 0;
            for (int l = 0; l < 3; l++) {
                const double *c = s->vertex[1 - t][l], *d = s->vertex[1 - t][(l + 1) % 3];
                if (cross3(a, b, c) == 0 && cross3(a, b, d) == 0)
                    return 0;
            }
        }
    }
    return 1;
}

TEST(tri2d_exact_grad_lattice_vertices)
{
    /* Random triangles with integer vertices in a 4 x 4 image: vertices on
     * pixel corners and edges through them everywhere, against finite
     * differences. Edges along a pixel line are left out: there the area of
     * a pixel has a kink and no derivative. */
    pbdr_context *ctx = test_context(1);
    rng r = rng_seed(5, 0);
    double target[4 * 4 * 3] = {0};
    int tested = 0;
    for (int trial = 0; trial < 400; trial++) {
        tri2d_scene s = {.width = 4, .height = 4, .color = {{1, 0.5, 0}, {0, 0.5, 1}}, .background = {0.2, 0.2, 0.2}};
        for (int t = 0; t < 2; t++)
            for (int k = 0; k < 3; k++)
                for (int c = 0; c < 2; c++)
                    s.vertex[t][k][c] = (double)(rng_next_u32(&r) % 7) - 1;
        if (!lattice_generic(&s))
            continue;
        tested++;
        double g[TRI2D_PARAMS], p[TRI2D_PARAMS];
        exact_grad(ctx, &s, target, g);
        tri2d_get_params(&s, p);
        for (int i = 0; i < TRI2D_VERTEX_PARAMS; i++) {
            double q[TRI2D_PARAMS], lp, lm, h = 1e-7;
            tri2d_scene sp = s, sm = s;
            memcpy(q, p, sizeof q);
            q[i] = p[i] + h;
            tri2d_set_params(&sp, q);
            q[i] = p[i] - h;
            tri2d_set_params(&sm, q);
            REQUIRE_OK(ctx, tri2d_loss_grad(ctx, &sp, target, &lp, NULL));
            REQUIRE_OK(ctx, tri2d_loss_grad(ctx, &sm, target, &lm, NULL));
            double fd = (lp - lm) / (2 * h);
            CHECK_MSG(fabs(fd - g[i]) <= 1e-5 * fmax(1, fabs(fd)), "trial %d %s: exact %.9g, FD %.9g", trial,
                      tri2d_param_name(i), g[i], fd);
        }
    }
    CHECK_MSG(tested >= 20, "only %d usable random configurations", tested);
    pbdr_context_release(ctx);
}

TEST(tri2d_exact_grad_orientation_invariant)
{
    /* Reversing a triangle's vertex order changes nothing but which index
     * names which vertex. */
    pbdr_context *ctx = test_context(1);
    tri2d_scene target_scene = config_target(), s = config_start(), r = s;
    double *target = render(ctx, &target_scene);
    for (int t = 0; t < 2; t++) {
        memcpy(r.vertex[t][1], s.vertex[t][2], sizeof r.vertex[t][1]);
        memcpy(r.vertex[t][2], s.vertex[t][1], sizeof r.vertex[t][2]);
    }
    double g[TRI2D_PARAMS], gr[TRI2D_PARAMS];
    double l = exact_grad(ctx, &s, target, g), lr = exact_grad(ctx, &r, target, gr);
    CHECK_NEAR(lr, l, 1e-12 * l);
    for (int t = 0; t < 2; t++)
        for (int c = 0; c < 2; c++) {
            CHECK_NEAR(gr[6 * t + c], g[6 * t + c], 1e-9);
            CHECK_NEAR(gr[6 * t + 2 + c], g[6 * t + 4 + c], 1e-9);
            CHECK_NEAR(gr[6 * t + 4 + c], g[6 * t + 2 + c], 1e-9);
        }
    for (int i = TRI2D_VERTEX_PARAMS; i < TRI2D_PARAMS; i++)
        CHECK_NEAR(gr[i], g[i], 1e-9);
    free(target);
    pbdr_context_release(ctx);
}

TEST(tri2d_mc_grad_vs_exact)
{
    pbdr_context *ctx = test_context(1);
    tri2d_scene target_scene = config_target(), s = config_start();
    double *target = render(ctx, &target_scene);
    double g[TRI2D_PARAMS], mc[TRI2D_PARAMS];
    exact_grad(ctx, &s, target, g);
    tri2d_mc_options o;
    tri2d_mc_options_init(&o);
    o.seed = 7;
    /* Measured over 20 seeds at 2^20 samples, the largest relative standard
     * deviation of a vertex derivative here is 1.2%: at 2^23 it is 0.45%, so
     * 2% is over 4 standard deviations for every derivative. */
    o.edge_samples = 1L << 23;
    o.interior_strata = 8;
    REQUIRE_OK(ctx, tri2d_grad_mc(ctx, &s, target, &o, mc));
    check_grads("MC vs exact", mc, g, 0.02, 0.05, 0, TRI2D_PARAMS);
    free(target);
    pbdr_context_release(ctx);
}

TEST(tri2d_mc_adjoint_area_derivative)
{
    /* With dL/dI = (1, 0, 0) everywhere the "loss" is the integral of the red
     * channel, bg + (c - bg) |T| for a lone triangle inside the image, so its
     * vertex derivatives are (c - bg) times those of the shoelace area,
     * dA/dx_k = (y_{k+1} - y_{k-1}) / 2 and dA/dy_k = (x_{k-1} - x_{k+1}) / 2
     * (counter-clockwise, here in y-down pixel coordinates). */
    pbdr_context *ctx = test_context(1);
    tri2d_scene s = {.width = W, .height = H, .vertex = {{{10.3, 5.7}, {50.1, 12.9}, {20.6, 40.2}}, {{-9, -9}, {-5, -9}, {-9, -5}}},
                     .color = {{0.9, 0, 0}, {0.5, 0.5, 0.5}}, .background = {0.1, 0, 0}};
    double *dldi = calloc(W * H * 3, sizeof *dldi);
    for (int p = 0; p < W * H; p++)
        dldi[3 * p] = 1;
    tri2d_mc_options o;
    tri2d_mc_options_init(&o);
    o.edge_samples = 1L << 20;
    double mc[TRI2D_PARAMS];
    REQUIRE_OK(ctx, tri2d_grad_mc_adjoint(ctx, &s, dldi, &o, mc));
    const double (*v)[2] = s.vertex[0];
    double dc = s.color[0][0] - s.background[0], amax = 0, a[6];
    for (int k = 0; k < 3; k++) {
        const double *next = v[(k + 1) % 3], *prev = v[(k + 2) % 3];
        a[2 * k] = dc * 0.5 * (next[1] - prev[1]);
        a[2 * k + 1] = dc * 0.5 * (prev[0] - next[0]);
    }
    for (int i = 0; i < 6; i++)
        amax = fmax(amax, fabs(a[i]));
    for (int i = 0; i < 6; i++)
        CHECK_MSG(fabs(mc[i] - a[i]) <= 0.01 * amax, "%s: MC %.6g, analytic %.6g", tri2d_param_name(i), mc[i], a[i]);
    /* The colour derivative is the area (the pixels are fully or partly
     * covered, the jittered samples estimate each part). */
    double area = 0.5 * fabs((v[1][0] - v[0][0]) * (v[2][1] - v[0][1]) - (v[2][0] - v[0][0]) * (v[1][1] - v[0][1]));
    CHECK_NEAR(mc[TRI2D_VERTEX_PARAMS], area, 0.005 * area);
    for (int i = 6; i < TRI2D_VERTEX_PARAMS; i++)
        CHECK_MSG(mc[i] == 0, "%s = %g for a triangle outside the image", tri2d_param_name(i), mc[i]);
    free(dldi);
    pbdr_context_release(ctx);
}

TEST(tri2d_mc_boundary_off)
{
    /* Interior samples alone see no vertex dependence (a box-filtered constant
     * colour has none inside): the vertex derivatives are exactly zero, the
     * colour derivatives unchanged and still right. */
    pbdr_context *ctx = test_context(1);
    tri2d_scene target_scene = config_target(), s = config_start();
    double *target = render(ctx, &target_scene);
    double g[TRI2D_PARAMS], on[TRI2D_PARAMS], off[TRI2D_PARAMS];
    exact_grad(ctx, &s, target, g);
    tri2d_mc_options o;
    tri2d_mc_options_init(&o);
    o.edge_samples = 1L << 12;
    o.interior_strata = 8;
    REQUIRE_OK(ctx, tri2d_grad_mc(ctx, &s, target, &o, on));
    o.boundary = 0;
    REQUIRE_OK(ctx, tri2d_grad_mc(ctx, &s, target, &o, off));
    for (int i = 0; i < TRI2D_VERTEX_PARAMS; i++) {
        CHECK_MSG(off[i] == 0, "%s = %g with the boundary term off", tri2d_param_name(i), off[i]);
        CHECK_MSG(on[i] != 0, "%s = 0 with the boundary term on", tri2d_param_name(i));
    }
    for (int i = TRI2D_VERTEX_PARAMS; i < TRI2D_PARAMS; i++)
        CHECK_MSG(off[i] == on[i], "%s: %.17g off vs %.17g on", tri2d_param_name(i), off[i], on[i]);
    check_grads("boundary off vs exact", off, g, 0.02, 0.05, TRI2D_VERTEX_PARAMS, TRI2D_PARAMS);
    free(target);
    pbdr_context_release(ctx);
}

TEST(tri2d_mc_convergence_rate)
{
    /* Independent edge samples: the vertex gradient's RMS error falls like
     * N^-1/2. Estimated over several seeds per budget, then the slope of
     * log(error) against log(N) by least squares. */
    pbdr_context *ctx = test_context(1);
    tri2d_scene target_scene = config_target(), s = config_start();
    double *target = render(ctx, &target_scene);
    double g[TRI2D_PARAMS], mc[TRI2D_PARAMS];
    exact_grad(ctx, &s, target, g);
    tri2d_mc_options o;
    tri2d_mc_options_init(&o);
    o.interior_strata = 0;
    enum { BUDGETS = 5, SEEDS = 8 };
    double lx[BUDGETS], ly[BUDGETS];
    for (int b = 0; b < BUDGETS; b++) {
        o.edge_samples = 1000L << (2 * b);
        double err2 = 0;
        for (int r = 0; r < SEEDS; r++) {
            o.seed = 100 + 1000 * b + r;
            REQUIRE_OK(ctx, tri2d_grad_mc(ctx, &s, target, &o, mc));
            for (int i = 0; i < TRI2D_VERTEX_PARAMS; i++)
                err2 += (mc[i] - g[i]) * (mc[i] - g[i]);
        }
        lx[b] = log((double)o.edge_samples);
        ly[b] = 0.5 * log(err2 / SEEDS);
    }
    double mx = 0, my = 0, sxy = 0, sxx = 0;
    for (int b = 0; b < BUDGETS; b++) {
        mx += lx[b] / BUDGETS;
        my += ly[b] / BUDGETS;
    }
    for (int b = 0; b < BUDGETS; b++) {
        sxy += (lx[b] - mx) * (ly[b] - my);
        sxx += (lx[b] - mx) * (lx[b] - mx);
    }
    double slope = sxy / sxx;
    CHECK_MSG(fabs(slope + 0.5) <= 0.15, "log-log slope of the error %.3f, expected -0.5 +- 0.15", slope);
    free(target);
    pbdr_context_release(ctx);
}

static int all_finite(const double *v, size_t n)
{
    for (size_t i = 0; i < n; i++)
        if (!isfinite(v[i]))
            return 0;
    return 1;
}

TEST(tri2d_degenerate_inputs)
{
    pbdr_context *ctx = test_context(1);
    tri2d_scene target_scene = config_target();
    double *target = render(ctx, &target_scene);
    tri2d_mc_options o;
    tri2d_mc_options_init(&o);
    o.edge_samples = 1L << 14;
    const double cases[4][3][2] = {
        {{5, 5}, {20, 20}, {35, 35}},        /* collinear: zero area */
        {{12, 30}, {12, 30}, {40, 10}},      /* two coincident vertices */
        {{7, 7}, {7, 7}, {7, 7}},            /* all three coincident: zero-length edges */
        {{-50, -40}, {-10, -45}, {-30, -5}}, /* entirely outside the image */
    };
    for (int c = 0; c < 4; c++)
        for (int t = 0; t < 2; t++) {
            tri2d_scene s = config_start();
            memcpy(s.vertex[t], cases[c], sizeof cases[c]);
            double *img = render(ctx, &s), g[TRI2D_PARAMS], mc[TRI2D_PARAMS], loss;
            CHECK_MSG(all_finite(img, W * H * 3), "case %d triangle %d: image not finite", c, t);
            loss = exact_grad(ctx, &s, target, g);
            CHECK_MSG(isfinite(loss) && all_finite(g, TRI2D_PARAMS), "case %d triangle %d: exact not finite", c, t);
            REQUIRE_OK(ctx, tri2d_grad_mc(ctx, &s, target, &o, mc));
            CHECK_MSG(all_finite(mc, TRI2D_PARAMS), "case %d triangle %d: MC not finite", c, t);
            /* A triangle that shows nothing has no colour derivative, and the
             * same image as the background would give. */
            CHECK_MSG(g[TRI2D_VERTEX_PARAMS + 3 * t] == 0 && mc[TRI2D_VERTEX_PARAMS + 3 * t] == 0,
                      "case %d triangle %d: colour derivative %g (exact), %g (MC)", c, t,
                      g[TRI2D_VERTEX_PARAMS + 3 * t], mc[TRI2D_VERTEX_PARAMS + 3 * t]);
            /* Its edges separate nothing, so the MC boundary term gives its
             * vertices no derivative. */
            for (int k = 0; k < 6; k++)
                CHECK_MSG(mc[6 * t + k] == 0, "case %d triangle %d: %s = %g", c, t, tri2d_param_name(6 * t + k),
                          mc[6 * t + k]);
            free(img);
        }
    free(target);
    pbdr_context_release(ctx);
}

TEST(tri2d_bad_input)
{
    pbdr_context *ctx = test_context(1);
    tri2d_scene s = config_start();
    double img[4];
    s.vertex[1][2][0] = NAN;
    CHECK(tri2d_render(ctx, &s, img) == PBDR_ERROR_NUMERIC);
    CHECK(strstr(pbdr_last_error(ctx), "t1.v2.x") != NULL);
    s = config_start();
    s.width = 0;
    CHECK(tri2d_render(ctx, &s, img) == PBDR_ERROR_INVALID_ARGUMENT);
    s = config_start();
    s.vertex[0][0][1] = 1e300;
    CHECK(tri2d_render(ctx, &s, img) == PBDR_ERROR_LIMIT);
    s = config_start();
    tri2d_mc_options o;
    tri2d_mc_options_init(&o);
    o.edge_samples = -1;
    double *target = render(ctx, &s), g[TRI2D_PARAMS];
    CHECK(tri2d_grad_mc(ctx, &s, target, &o, g) == PBDR_ERROR_INVALID_ARGUMENT);
    target[5] = INFINITY;
    tri2d_mc_options_init(&o);
    CHECK(tri2d_grad_mc(ctx, &s, target, &o, g) == PBDR_ERROR_NUMERIC);
    free(target);
    pbdr_context_release(ctx);
}

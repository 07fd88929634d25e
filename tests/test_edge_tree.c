/* The edge hierarchy of the shadow boundary term (adjoint/edge_tree.c):
 * its picks follow the pmf it reports, the pmf is a distribution, every
 * edge that can be a discontinuity seen from the shading point keeps a
 * nonzero probability, and the shadow term on a tessellated occluder (which
 * takes the tree) matches central differences. */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "adjoint/edge_tree.h"
#include "core/rng.h"
#include "grad_util.h"
#include "pbdr.h"
#include "test.h"
#include "transport/edges.h"
#include "transport/scene.h"

/* A bumpy UV sphere (rings x segs quads, poles fanned) as an OBJ without
 * normals (the loader computes smooth vertex normals, so its interior
 * edges are discontinuities only as silhouettes). */
static void write_bumpy_sphere(const char *path, int rings, int segs)
{
    FILE *f = fopen(path, "w");
    if (!f) {
        test_fail(__FILE__, __LINE__, "cannot write %s", path);
        exit(1);
    }
    fprintf(f, "v 0 1 0\nv 0 -1 0\n");
    for (int i = 1; i < rings; i++)
        for (int j = 0; j < segs; j++) {
            double th = M_PI * i / rings, ph = 2 * M_PI * j / segs;
            double r = 1.0 + 0.06 * sin(5 * th) * cos(3 * ph);
            fprintf(f, "v %.7f %.7f %.7f\n", r * sin(th) * cos(ph), r * cos(th), r * sin(th) * sin(ph));
        }
    for (int j = 0; j < segs; j++) {
        int a = 3 + j, b = 3 + (j + 1) % segs;
        fprintf(f, "f 1 %d %d\n", b, a);
        int c = 3 + (rings - 2) * segs + j, d = 3 + (rings - 2) * segs + (j + 1) % segs;
        fprintf(f, "f 2 %d %d\n", c, d);
    }
    for (int i = 1; i < rings - 1; i++)
        for (int j = 0; j < segs; j++) {
            int a = 3 + (i - 1) * segs + j, b = 3 + (i - 1) * segs + (j + 1) % segs;
            int c = a + segs, d = b + segs;
            fprintf(f, "f %d %d %d\nf %d %d %d\n", a, b, d, a, d, c);
        }
    fclose(f);
}

typedef struct item {
    uint32_t shape, edge;
} item;

/* Every edge of every mesh of sc, shape by shape (as boundary.c's tables). */
static item *all_edges(pbdr_context *ctx, pbdr_scene *sc, size_t *count)
{
    size_t n = 0;
    for (size_t i = 0; i < sc->shape_count; i++)
        if (sc->shapes[i].type == SHAPE_MESH) {
            REQUIRE_OK(ctx, mesh_edges_ensure(ctx, &sc->shapes[i]));
            n += sc->shapes[i].edges->count;
        }
    item *it = malloc(n * sizeof *it);
    *count = 0;
    for (size_t i = 0; i < sc->shape_count; i++)
        if (sc->shapes[i].type == SHAPE_MESH)
            for (size_t k = 0; k < sc->shapes[i].edges->count; k++)
                it[(*count)++] = (item){(uint32_t)i, (uint32_t)k};
    return it;
}

static const char *sphere_scene =
    "<scene version='3.0.0'>"
    "<sensor type='perspective'><transform name='to_world'><lookat origin='0,0,-5' target='0,0,0' up='0,1,0'/>"
    "</transform><film type='hdrfilm'><integer name='width' value='8'/><integer name='height' value='8'/></film>"
    "</sensor>"
    "<shape type='obj' id='ball'><string name='filename' value='ball.obj'/>"
    " <bsdf type='diffuse'/></shape>"
    "<shape type='rectangle' id='floor'><transform name='to_world'><scale value='3'/><rotate x='1' angle='-90'/>"
    " <translate value='0,-1.2,0'/></transform><bsdf type='diffuse'/></shape>"
    "</scene>";

/* Picks from shading points around and on the ball, with and without the
 * hemisphere culling and the skipped (planar) floor: the pick frequencies
 * follow pmf() (chi-square), pmf sums to at most 1 (the rest: descents that
 * end in a node whose children weigh nothing), is nonzero on every edge
 * that is a discontinuity seen from x above x's tangent plane, and zero on
 * the others. */
TEST(edge_tree_pmf_matches_picks)
{
    pbdr_context *ctx = test_context(1);
    write_bumpy_sphere(test_path("ball.obj"), 24, 40);
    pbdr_scene *sc = grad_load_scene(ctx, sphere_scene);
    size_t n;
    item *it = all_edges(ctx, sc, &n);
    CHECK_MSG(n > 2000, "%zu edges", n);
    edge_tree *t;
    REQUIRE_OK(ctx, edge_tree_build(ctx, sc, it, sizeof *it, n, &t));
    size_t floor_index = 0;
    for (size_t i = 0; i < sc->shape_count; i++)
        if (strcmp(sc->shapes[i].id, "floor") == 0)
            floor_index = i;
    struct {
        vec3 x, n;
        size_t skip;
    } views[] = {
        {{0.3f, 0.4f, -4.f}, {0, 0, 0}, SIZE_MAX},            /* far, no culling */
        {{0.5f, -1.2f, -0.4f}, {0, 1, 0}, SIZE_MAX},          /* on the floor, reflective */
        {{0.5f, -1.2f, -0.4f}, {0, 1, 0}, 0},                 /* the same, skipping the floor (set below) */
        {{1.5f, 0.2f, 0.1f}, {0, 0, 0}, SIZE_MAX},            /* near */
        {{0.f, 1.03f, 0.f}, {0, 1, 0}, SIZE_MAX},             /* on the ball's top, looking up */
        {{0.98f, 0.05f, 0.f}, {-1, 0, 0}, SIZE_MAX},          /* inside the ball, looking in */
    };
    views[2].skip = floor_index;
    int picks = test_sanitized() ? 20000 : 200000;
    double *pmf = malloc(n * sizeof *pmf);
    size_t *hits = malloc(n * sizeof *hits);
    for (size_t v = 0; v < sizeof views / sizeof *views; v++) {
        vec3 x = views[v].x, nv = views[v].n;
        size_t skip = views[v].skip;
        double sum = 0;
        size_t disc = 0, nonzero = 0, missed = 0, spurious = 0;
        for (size_t i = 0; i < n; i++) {
            pmf[i] = edge_tree_pmf(t, x, nv, skip, i);
            sum += pmf[i];
            nonzero += pmf[i] > 0;
            const shape *s = &sc->shapes[it[i].shape];
            int d = mesh_edge_is_discontinuity(s, it[i].edge, x) && it[i].shape != skip;
            if (d && (nv.x != 0 || nv.y != 0 || nv.z != 0)) { /* reachable: some of it above the plane */
                vec3 a, b;
                mesh_edge_points(s, it[i].edge, &a, &b);
                d = vdot(nv, vsub(a, x)) > 0 || vdot(nv, vsub(b, x)) > 0;
            }
            disc += d;
            missed += d && !(pmf[i] > 0);
            spurious += !d && pmf[i] > 0 && !(it[i].shape != skip && mesh_edge_is_discontinuity(s, it[i].edge, x));
        }
        CHECK_MSG(missed == 0, "view %zu: %zu of %zu discontinuity edges have pmf 0", v, missed, disc);
        CHECK_MSG(spurious == 0, "view %zu: %zu edges that are no discontinuity have pmf > 0", v, spurious);
        CHECK_MSG(sum <= 1 + 1e-6 && (sum > 0.01 || disc == 0), "view %zu: pmf sums to %.6f", v, sum);
        memset(hits, 0, n * sizeof *hits);
        rng r = rng_seed(17, v);
        size_t none = 0, bad_pmf = 0;
        double ureuse = 0;
        for (int k = 0; k < picks; k++) {
            float u = rng_next(&r), ur = -1, p = -1;
            size_t i = edge_tree_pick(t, x, nv, skip, u, &ur, &p);
            if (i == SIZE_MAX) {
                none++;
                continue;
            }
            hits[i]++;
            bad_pmf += !(fabs(p - pmf[i]) <= 1e-4 * pmf[i]) || !(ur >= 0 && ur < 1);
            ureuse += ur;
        }
        CHECK_MSG(bad_pmf == 0, "view %zu: %zu picks report a pmf other than pmf() or u_reuse outside [0, 1)", v,
                  bad_pmf);
        /* Chi-square over the edges expected at least 5 times (the rest
         * pooled) and the lost descents. */
        double chi2 = 0, pool_e = 0, pool_o = 0;
        int dof = 0;
        for (size_t i = 0; i < n; i++) {
            double e = pmf[i] * picks;
            if (e >= 5) {
                chi2 += (hits[i] - e) * (hits[i] - e) / e;
                dof++;
            } else {
                pool_e += e;
                pool_o += (double)hits[i];
            }
        }
        double e_none = (1 - sum) * picks;
        if (pool_e >= 5)
            chi2 += (pool_o - pool_e) * (pool_o - pool_e) / pool_e, dof++;
        if (e_none >= 5)
            chi2 += (none - e_none) * (none - e_none) / e_none, dof++;
        else
            CHECK_MSG(none <= 10, "view %zu: %zu picks lost, %.3g expected", v, none, e_none);
        dof--;
        fprintf(stderr, "view %zu: %zu edges, %zu discontinuities, %zu with pmf > 0, pmf sum %.4f, chi2 %.1f (%d dof), "
                        "mean u_reuse %.3f\n", v, n, disc, nonzero, sum, chi2, dof,
                (size_t)picks > none ? ureuse / (double)((size_t)picks - none) : 0.0);
        CHECK_MSG(dof <= 0 || chi2 < dof + 6 * sqrt(2.0 * dof), "view %zu: chi2 %.1f with %d dof", v, chi2, dof);
        CHECK_MSG(picks - none < 1000 || fabs(ureuse / (picks - none) - 0.5) < 0.02, "view %zu: mean u_reuse %.4f", v,
                  ureuse / (picks - none));
        CHECK_MSG(disc > 0 || none == (size_t)picks, "view %zu: %zu picks with no discontinuity in sight", v,
                  picks - none);
    }
    free(pmf);
    free(hits);
    edge_tree_free(t);
    free(it);
    pbdr_scene_release(sc);
    pbdr_context_release(ctx);
}

/* The shadow of a tessellated ball (960 triangles, unseen by the camera,
 * black) on a floor under an area light, the ball translated: the shadow
 * term, which picks the ball's edges from the tree, against central
 * differences. (At 40 x 48 rings and segments, 3840 triangles, the adjoint
 * comes out 3-5 % above the finite differences, 0.0645-0.0683 over eight
 * seeds against 0.0633 +- 0.0004 at h = 0.0075 and 0.015, with the table
 * as with the tree; at 10 x 12 and 20 x 24 the two agree to 0.5 %. The
 * excess follows the side rays' angular offset, about linearly: +34 % at
 * 2e-4, +4 % at 2e-5 (boundary.c's), +0.6-2.3 % at 4e-6; but at 4e-6 the
 * light-shaft test loses two thirds of its derivative (rays that close to
 * an edge are below Embree's precision there). Open: the boundary term on
 * fine meshes, not the tree.) */
TEST(edge_tree_shadow_of_a_tessellated_ball)
{
    pbdr_context *ctx = test_context(0);
    write_bumpy_sphere(test_path("ball.obj"), 20, 24);
    pbdr_scene *sc = grad_load_scene(ctx,
        "<scene version='3.0.0'>"
        "<integrator type='path'><integer name='max_depth' value='2'/></integrator>"
        "<sensor type='perspective'><float name='fov' value='20'/>"
        " <transform name='to_world'><lookat origin='0,1.2,-3' target='0.2,0,0.1' up='0,1,0'/></transform>"
        " <film type='hdrfilm'><integer name='width' value='32'/><integer name='height' value='24'/>"
        "  <rfilter type='box'/></film></sensor>"
        "<shape type='rectangle' id='floor'>"
        " <transform name='to_world'><scale value='3'/><rotate x='1' angle='-90'/></transform>"
        " <bsdf type='diffuse'><rgb name='reflectance' value='0.7'/></bsdf></shape>"
        "<shape type='rectangle' id='light'>"
        " <transform name='to_world'><scale value='0.4'/><rotate x='1' angle='90'/><translate value='0,3,0.3'/>"
        " </transform><emitter type='area'><rgb name='radiance' value='12'/></emitter></shape>"
        "<shape type='obj' id='ball'><string name='filename' value='ball.obj'/>"
        " <transform name='to_world'><scale value='0.2'/><translate value='0.1,1.6,0.2'/></transform>"
        " <bsdf type='diffuse'><rgb name='reflectance' value='0.0'/></bsdf></shape>"
        "</scene>");
    param *p = grad_param(sc, "ball.vertex_positions");
    size_t nv = p->size / 3;
    size_t *index = malloc(p->size * sizeof *index);
    float *weight = malloc(p->size * sizeof *weight);
    const float vel[3] = {1.f, 0.f, 0.3f};
    for (size_t i = 0; i < p->size; i++)
        index[i] = i, weight[i] = vel[i % 3];
    grad_entries e = {index, p->size};
    image w = grad_mean_weighting(ctx, sc, 1.0, -0.5, 0.8);
    /* The weighting must not be flat in the film: a smooth ramp. */
    for (int y = 0; y < w.height; y++)
        for (int x = 0; x < w.width; x++)
            for (int c = 0; c < 3; c++)
                w.data[3 * ((size_t)y * w.width + x) + c] *= 0.3f + (float)x / (float)w.width;
    adjoint_options o = {.sensor = 0, .spp = 1, .boundary_spp = 256};
    grad_estimate a = grad_adjoint_along(ctx, sc, p, e, weight, &w, o, 18, 100);
    /* h = 0.015: the shadow's response is curved enough that h = 0.03
     * falls 4 % short (Richardson from the two lands at 0.064). */
    grad_estimate f = grad_fd_along(ctx, sc, p, e, weight, 0.015f, &w, 512, 8, 300);
    CHECK(a.nonfinite == 0);
    CHECK_MSG(fabs(f.mean) > 4 * f.sem, "the finite difference %.4g +- %.2g does not resolve the motion", f.mean, f.sem);
    grad_check("tessellated ball's shadow, translated", "adjoint", a, "fd", f, 0.0, 0.1);
    (void)nv;
    image_free(&w);
    free(index);
    free(weight);
    pbdr_scene_release(sc);
    pbdr_context_release(ctx);
}

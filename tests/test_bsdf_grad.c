/* BSDF derivatives. Two levels:
 *
 * 1. bsdf_backward against central differences of the BSDF's own value, for
 *    every differentiable parameter of a BSDF loaded from XML (constants and
 *    the texels a lookup reads), at random direction pairs: the derivative
 *    each material keeps beside its evaluation must be the derivative of that
 *    evaluation. Deterministic, so the tolerance is a small relative one
 *    (float evaluation, step 1e-3).
 * 2. Whole gradients of an image loss: PRB and RB against finite
 *    differences of renders with common random numbers, noise of both sides
 *    bounded (grad_check: the tolerance is at most 10% of the value), on a
 *    small scene where the material is seen directly and through a bounce.
 *
 * Each material adds its cases to the tables below; a parameter that is
 * registered but refused by param_enable_grad (no derivative yet) is listed
 * by the first level and skipped, so no derivative is ever silently zero. */
#include <math.h>
#include <stdio.h>
#include <string.h>

#include "core/image.h"
#include "core/params.h"
#include "core/rng.h"
#include "media/grid.h"
#include "grad_util.h"
#include "pbdr.h"
#include "test.h"
#include "transport/scene.h"

/* ------------------------------------------------------ level 1: backward */

/* A 5x4 RGB texture with values in [0.2, 0.8] at test_tmpdir()/name (EXR:
 * linear, read back exactly). */
static void write_test_texture(pbdr_context *ctx, const char *name, float lo, float hi)
{
    image img;
    REQUIRE_OK(ctx, image_alloc(ctx, &img, 5, 4, 3));
    for (int i = 0; i < 5 * 4 * 3; i++)
        img.data[i] = lo + (hi - lo) * (float)((i * 7919) % 97) / 96.f;
    REQUIRE_OK(ctx, image_write(ctx, test_path(name), &img));
    image_free(&img);
}

/* The opening tag of a shape for a material: the rectangle, or the
 * attribute quad (its corners as a PLY mesh, test_tmpdir()/quad.ply) when
 * the material reads mesh attributes. */
static const char *shape_for(const char *bsdf_xml, const char *id)
{
    static char open[256];
    if (strstr(bsdf_xml, "mesh_attribute"))
        snprintf(open, sizeof open, "<shape type='ply' id='%s'><string name='filename' value='quad.ply'/>", id);
    else
        snprintf(open, sizeof open, "<shape type='rectangle' id='%s'>", id);
    return open;
}

static pbdr_scene *load_bsdf(pbdr_context *ctx, const char *bsdf_xml)
{
    char xml[16384];
    snprintf(xml, sizeof xml, "<scene version='3.0.0'>%s%s</shape></scene>", shape_for(bsdf_xml, "s"), bsdf_xml);
    return grad_load_scene(ctx, xml);
}

/* <adj, value> of the BSDF at (wi, wo): bsdf_eval for a non-Dirac pair, the
 * Dirac coefficient otherwise. */
static double value_dot(const bsdf *b, const surface_hit *hit, vec3 wi, vec3 wo, int delta, vec3 adj)
{
    bsdf_sample s;
    memset(&s, 0, sizeof s);
    s.wo = wo;
    s.delta = delta;
    vec3 v = bsdf_sample_value(b, hit, wi, &s);
    return (double)adj.x * v.x + (double)adj.y * v.y + (double)adj.z * v.z;
}

static vec3 random_direction(rng *r, int lower_too)
{
    float z = lower_too ? 2.f * rng_next(r) - 1.f : 0.05f + 0.95f * rng_next(r);
    if (fabsf(z) < 0.05f)
        z = z < 0.f ? -0.05f : 0.05f;
    float phi = 2.f * PI_F * rng_next(r), s = sqrtf(1.f - z * z);
    return v3(s * cosf(phi), s * sinf(phi), z);
}

/* The entries of p a lookup at hit may read (at most 64): all of a
 * constant's and of a mesh attribute's (the quad has 4 vertices), the
 * blended texels of a bitmap, the voxels a grid lookup at hit->p weighs. */
static size_t entries_read(const param *p, const surface_hit *hit, size_t *out)
{
    size_t n = 0;
    if (p->kind == PARAM_TEXTURE) {
        const texture *t = p->owner;
        size_t idx[4];
        float w[4];
        int k = texture_eval_weights(t, hit->uv, idx, w);
        for (int j = 0; j < k; j++)
            for (int c = 0; c < t->channels; c++)
                if (w[j] != 0.f)
                    out[n++] = idx[j] * (size_t)t->channels + (size_t)c;
        return n;
    }
    if (p->kind == PARAM_GRID) {
        const grid *g = p->owner;
        int64_t off[8];
        float w[8];
        int k = grid_eval_weights(g, hit->p, off, w);
        for (int j = 0; j < k; j++)
            for (int c = 0; c < g->channels; c++)
                if (off[j] >= 0 && w[j] != 0.f)
                    out[n++] = (size_t)off[j] + (size_t)c;
        return n;
    }
    for (size_t i = 0; i < p->size && i < 64; i++)
        out[n++] = i;
    return n;
}

/* Checks bsdf_backward for every differentiable parameter of the BSDF
 * described by bsdf_xml; returns the number of (parameter entry, direction
 * pair) comparisons that were made. */
static int check_backward(const char *what, const char *bsdf_xml)
{
    pbdr_context *ctx = test_context(1);
    pbdr_scene *sc = load_bsdf(ctx, bsdf_xml);
    const bsdf *b = sc->shapes[0].bsdf;
    surface_hit hit;
    memset(&hit, 0, sizeof hit);
    hit.uv = (vec2){0.37f, 0.61f};
    hit.shape = &sc->shapes[0];
    /* what mesh attributes and volumes read: triangle 1 (vertices 0 2 3)
     * of the quad, a point inside the grids' unit cube */
    hit.prim = 1;
    hit.bary = (vec2){0.2f, 0.3f};
    hit.p = v3(0.37f, 0.61f, 0.45f);
    int transmissive = (b->flags & BSDF_FLAG_TRANSMISSION) != 0, compared = 0;
    for (size_t pi = 0; pi < sc->params.count; pi++) {
        param *p = &sc->params.items[pi];
        if (strstr(p->name, "vertex_positions"))
            continue;
        if (p->no_grad) {
            printf("    %s: %s has no derivative (%s)\n", what, p->name, p->no_grad);
            CHECK(param_enable_grad(ctx, p) == PBDR_ERROR_UNSUPPORTED);
            continue;
        }
        REQUIRE_OK(ctx, param_enable_grad(ctx, p));
        rng r = rng_seed(17, pi);
        size_t idx[64];
        size_t n = entries_read(p, &hit, idx);
        double worst = 0.0;
        for (int trial = 0; trial < 24; trial++) {
            vec3 wi = random_direction(&r, transmissive || b->type == BSDF_TWOSIDED), wo;
            int delta = 0;
            if (bsdf_is_smooth(b) && (!(b->flags & BSDF_FLAG_DIRAC) || trial % 2)) {
                wo = random_direction(&r, transmissive);
                if (b->type == BSDF_TWOSIDED && !transmissive && wo.z * wi.z < 0.f)
                    wo.z = -wo.z;
            } else {
                bsdf_sample s;
                if (!bsdf_sample_dir(b, &hit, wi, rng_next(&r), (vec2){rng_next(&r), rng_next(&r)}, &s))
                    continue;
                wo = s.wo;
                delta = s.delta;
            }
            vec3 adj = v3(0.3f + rng_next(&r), 0.3f + rng_next(&r), 0.3f + rng_next(&r));
            memset(p->grad, 0, p->size * sizeof(float));
            uint64_t nonfinite = 0;
            bsdf_backward(b, &hit, wi, wo, delta, adj, &nonfinite);
            CHECK(nonfinite == 0);
            double scale = fabs(value_dot(b, &hit, wi, wo, delta, adj));
            for (size_t j = 0; j < n; j++) {
                float v0 = p->data[idx[j]], h = 1e-3f * fmaxf(fabsf(v0), 0.1f);
                p->data[idx[j]] = v0 + h;
                double up = value_dot(b, &hit, wi, wo, delta, adj);
                p->data[idx[j]] = v0 - h;
                double down = value_dot(b, &hit, wi, wo, delta, adj);
                p->data[idx[j]] = v0;
                double fd = (up - down) / (2.0 * h), g = p->grad[idx[j]];
                /* |d value / d theta| h is what the step resolves; float
                 * evaluation leaves about 1e-6 of the value. */
                double tol = 3e-3 * fmax(fabs(fd), fabs(g)) + 2e-5 * scale / h + 1e-7;
                worst = fmax(worst, fabs(g - fd) / fmax(tol, 1e-30));
                CHECK_MSG(fabs(g - fd) <= tol,
                          "%s: d/d %s[%zu] at wi=(%.3f %.3f %.3f) wo=(%.3f %.3f %.3f)%s: backward %.7g, "
                          "central differences %.7g",
                          what, p->name, idx[j], wi.x, wi.y, wi.z, wo.x, wo.y, wo.z, delta ? " (Dirac)" : "", g, fd);
                compared++;
            }
        }
        printf("    %s: %s, %zu entries, worst error %.2f of the tolerance\n", what, p->name, n, worst);
    }
    pbdr_scene_release(sc);
    pbdr_context_release(ctx);
    return compared;
}

/* The materials and parameter settings level 1 covers (values away from
 * kinks such as the roughness clamp). */
static const struct { const char *what, *xml; } backward_cases[] = {
    {"diffuse", "<bsdf type='diffuse'><rgb name='reflectance' value='0.2, 0.5, 0.7'/></bsdf>"},
    {"diffuse bitmap", "<bsdf type='diffuse'><texture type='bitmap' name='reflectance'>"
                       "<string name='filename' value='tex.exr'/></texture></bsdf>"},
    {"twosided diffuse", "<bsdf type='twosided'><bsdf type='diffuse'><rgb name='reflectance' value='0.3'/></bsdf>"
                         "</bsdf>"},
    {"twosided two sides", "<bsdf type='twosided'><bsdf type='diffuse'><rgb name='reflectance' value='0.3'/></bsdf>"
                           "<bsdf type='roughconductor'><float name='alpha' value='0.3'/></bsdf></bsdf>"},
    {"conductor", "<bsdf type='conductor'><string name='material' value='Au'/>"
                  "<rgb name='specular_reflectance' value='0.9, 0.7, 0.5'/></bsdf>"},
    {"roughconductor beckmann", "<bsdf type='roughconductor'><string name='material' value='Cu'/>"
                                "<float name='alpha' value='0.25'/><rgb name='specular_reflectance' value='0.8'/></bsdf>"},
    {"roughconductor ggx anisotropic", "<bsdf type='roughconductor'><string name='distribution' value='ggx'/>"
                                       "<float name='alpha_u' value='0.15'/><float name='alpha_v' value='0.45'/></bsdf>"},
    {"roughconductor beckmann anisotropic", "<bsdf type='roughconductor'><float name='alpha_u' value='0.35'/>"
                                            "<float name='alpha_v' value='0.12'/></bsdf>"},
    {"roughconductor alpha bitmap", "<bsdf type='roughconductor'><string name='distribution' value='ggx'/>"
                                    "<texture type='bitmap' name='alpha'><string name='filename' value='tex.exr'/>"
                                    "</texture></bsdf>"},
    {"dielectric", "<bsdf type='dielectric'><float name='int_ior' value='1.6'/>"
                   "<rgb name='specular_reflectance' value='0.9'/><rgb name='specular_transmittance' value='0.8, 0.6, 0.4'/>"
                   "</bsdf>"},
    /* textured parameters: the derivative reaches the texture the lookup read */
    {"diffuse checkerboard", "<bsdf type='diffuse'><texture type='checkerboard' name='reflectance'>"
                             "<rgb name='color0' value='0.2, 0.4, 0.6'/><rgb name='color1' value='0.7, 0.5, 0.3'/>"
                             "<transform name='to_uv'><scale value='2'/></transform></texture></bsdf>"},
    {"diffuse checkerboard of a bitmap",
     "<bsdf type='diffuse'><texture type='checkerboard' name='reflectance'>"
     "<texture type='bitmap' name='color0'><string name='filename' value='tex.exr'/></texture></texture></bsdf>"},
    {"roughconductor checkerboard alpha", "<bsdf type='roughconductor'><texture type='checkerboard' name='alpha'>"
                                          "<float name='color0' value='0.3'/><float name='color1' value='0.1'/>"
                                          "</texture></bsdf>"},
    {"diffuse vertex_color", "<bsdf type='diffuse'><texture type='mesh_attribute' name='reflectance'>"
                             "<string name='name' value='vertex_color'/><float name='scale' value='0.9'/></texture>"
                             "</bsdf>"},
    {"diffuse vertex_weight broadcast", "<bsdf type='diffuse'><texture type='mesh_attribute' name='reflectance'>"
                                        "<string name='name' value='vertex_weight'/></texture></bsdf>"},
    {"diffuse face_color", "<bsdf type='diffuse'><texture type='mesh_attribute' name='reflectance'>"
                           "<string name='name' value='face_color'/></texture></bsdf>"},
    {"roughconductor face_weight alpha", "<bsdf type='roughconductor'><texture type='mesh_attribute' name='alpha'>"
                                         "<string name='name' value='face_weight'/><float name='scale' value='0.5'/>"
                                         "</texture></bsdf>"},
    {"diffuse volume", "<bsdf type='diffuse'><texture type='volume' name='reflectance'>"
                       "<volume type='gridvolume' name='volume'><string name='filename' value='grid.vol'/></volume>"
                       "</texture></bsdf>"},
    {"diffuse volume rgb", "<bsdf type='diffuse'><texture type='volume' name='reflectance'>"
                           "<volume type='gridvolume' name='volume'><string name='filename' value='rgb.vol'/></volume>"
                           "</texture></bsdf>"},
    {"roughconductor volume rgb alpha (luminance)",
     "<bsdf type='roughconductor'><texture type='volume' name='alpha'>"
     "<volume type='gridvolume' name='volume'><string name='filename' value='rgb.vol'/></volume></texture></bsdf>"},
    {"roughconductor constvolume alpha", "<bsdf type='roughconductor'><texture type='volume' name='alpha'>"
                                         "<volume type='constvolume' name='volume'><float name='value' value='0.2'/>"
                                         "</volume></texture></bsdf>"},
};

/* Voxel values of the grids of the volume cases, away from the roughness clamp. */
static double grid_field(int x, int y, int z) { return 0.15 + 0.05 * x + 0.03 * y + 0.02 * z; }

TEST(bsdf_backward_matches_central_differences)
{
    pbdr_context *ctx = test_context(1);
    write_test_texture(ctx, "tex.exr", 0.2f, 0.8f);
    grad_write_attribute_quad("quad.ply", grad_quad_vertex_color);
    grad_write_vol(ctx, "grid.vol", 4, grid_field);
    grad_write_vol3(ctx, "rgb.vol", 4, grid_field);
    pbdr_context_release(ctx);
    for (size_t i = 0; i < sizeof backward_cases / sizeof backward_cases[0]; i++) {
        int compared = check_backward(backward_cases[i].what, backward_cases[i].xml);
        CHECK_MSG(compared > 0, "%s: no derivative was compared", backward_cases[i].what);
    }
}

/* The conductor's complex IOR has no derivative yet: enabling it is an
 * error naming the parameter, never a silent zero. */
TEST(bsdf_parameter_without_derivative_is_refused)
{
    pbdr_context *ctx = test_context(1);
    pbdr_scene *sc = load_bsdf(ctx, "<bsdf type='conductor' id='m'><string name='material' value='Au'/></bsdf>");
    pbdr_param *p = NULL;
    REQUIRE_OK(ctx, pbdr_scene_find_param(ctx, sc, "m.eta.value", &p));
    CHECK(pbdr_param_enable_grad(ctx, p) == PBDR_ERROR_UNSUPPORTED);
    CHECK_MSG(strstr(pbdr_last_error(ctx), "'m.eta.value' has no derivative") != NULL, "message: %s",
              pbdr_last_error(ctx));
    REQUIRE_OK(ctx, pbdr_scene_find_param(ctx, sc, "m.specular_reflectance.value", &p));
    REQUIRE_OK(ctx, pbdr_param_enable_grad(ctx, p));
    pbdr_scene_release(sc);
    pbdr_context_release(ctx);
}

/* ------------------------------------------------- level 2: whole gradients */

/* A 24x24 view of a quad of the material under test, lit by a small area
 * light, beside a diffuse wall that sees the quad (light reaching the camera
 * through the material after a bounce, and the material seen directly). */
static const char *material_scene(const char *bsdf_xml)
{
    static char xml[16384];
    snprintf(xml, sizeof xml,
             "<scene version='3.0.0'>"
             "<integrator type='path'><integer name='max_depth' value='4'/></integrator>"
             "<sensor type='perspective'><float name='fov' value='50'/>"
             "<transform name='to_world'><lookat origin='0,1.2,3' target='0,0,0' up='0,1,0'/></transform>"
             "<film type='hdrfilm'><integer name='width' value='24'/><integer name='height' value='24'/>"
             "<rfilter type='box'/></film></sensor>"
             "%s<transform name='to_world'><rotate x='1' angle='-70'/></transform>"
             "%s</shape>"
             "<shape type='rectangle' id='wall'><transform name='to_world'><translate z='-1.2'/></transform>"
             "<bsdf type='diffuse'><rgb name='reflectance' value='0.7, 0.6, 0.5'/></bsdf></shape>"
             "<shape type='rectangle'><transform name='to_world'><scale value='0.4'/><rotate x='1' angle='120'/>"
             "<translate x='0.6' y='1.6' z='1.2'/></transform>"
             "<emitter type='area'><rgb name='radiance' value='12'/></emitter></shape>"
             "<emitter type='constant'><rgb name='radiance' value='0.2'/></emitter>"
             "</scene>",
             shape_for(bsdf_xml, "probe"), bsdf_xml);
    return xml;
}

/* PRB and RB (independent seeds) against central differences for one entry
 * of a parameter; the weighting is the mean of the image (all channels), so
 * that G is the derivative of the mean brightness. */
static void check_whole_gradient(const char *bsdf_xml, const char *name, size_t index, float h, int spp, int seeds)
{
    pbdr_context *ctx = test_context(0);
    pbdr_scene *sc = grad_load_scene(ctx, material_scene(bsdf_xml));
    image w = grad_mean_weighting(ctx, sc, 1, 1, 1);
    param *p = grad_param(sc, name);
    grad_entries e = {&index, 1};
    grad_estimate fd = grad_fd(ctx, sc, p, e, h, &w, spp, seeds, 100);
    grad_estimate prb = grad_adjoint(ctx, sc, p, e, &w, spp, seeds, 200000, GRAD_PRB, DENSITY_NULL_COLLISION);
    grad_estimate rb = grad_adjoint(ctx, sc, p, e, &w, spp, seeds, 300000, GRAD_RB, DENSITY_NULL_COLLISION);
    char what[256];
    snprintf(what, sizeof what, "%s[%zu] prb", name, index);
    grad_check(what, "prb", prb, "fd", fd, 0.03, 0.10);
    snprintf(what, sizeof what, "%s[%zu] rb", name, index);
    grad_check(what, "rb", rb, "fd", fd, 0.03, 0.10);
    snprintf(what, sizeof what, "%s[%zu] rb vs prb", name, index);
    grad_check(what, "rb", rb, "prb", prb, 0.0, 0.10);
    image_free(&w);
    pbdr_scene_release(sc);
    pbdr_context_release(ctx);
}

TEST(grad_mirror_specular_reflectance)
{
    check_whole_gradient("<bsdf type='conductor' id='m'><rgb name='specular_reflectance' value='0.8, 0.6, 0.4'/></bsdf>",
                         "m.specular_reflectance.value", 1, 0.05f, 16, 48);
}

TEST(grad_roughconductor_alpha)
{
    check_whole_gradient("<bsdf type='roughconductor' id='m'><string name='distribution' value='ggx'/>"
                         "<float name='alpha' value='0.2'/></bsdf>",
                         "m.alpha.value", 0, 0.02f, 16, 48);
}

TEST(grad_roughconductor_alpha_bitmap)
{
    pbdr_context *ctx = test_context(1);
    write_test_texture(ctx, "alpha.exr", 0.1f, 0.4f);
    pbdr_context_release(ctx);
    /* texel (2, 1) of a 5x4 texture: seen over about a 20th of the quad */
    check_whole_gradient("<bsdf type='roughconductor' id='m'><string name='distribution' value='ggx'/>"
                         "<texture type='bitmap' name='alpha' id='rough'><string name='filename' value='alpha.exr'/>"
                         "</texture></bsdf>",
                         "rough.data", 1 * 5 + 2, 0.03f, 32, 64);
}

TEST(grad_dielectric_specular_transmittance)
{
    check_whole_gradient("<bsdf type='dielectric' id='m'><rgb name='specular_transmittance' value='0.7'/></bsdf>",
                         "m.specular_transmittance.value", 0, 0.05f, 16, 48);
}

/* A checkerboard colour: the derivative reaches the colour of the squares
 * it shades (3 x 3 squares over the quad). */
TEST(grad_checkerboard_color)
{
    check_whole_gradient("<bsdf type='diffuse' id='m'><texture type='checkerboard' name='reflectance'>"
                         "<rgb name='color0' value='0.3, 0.5, 0.7'/><rgb name='color1' value='0.6'/>"
                         "<transform name='to_uv'><scale value='1.5'/></transform></texture></bsdf>",
                         "m.reflectance.color0.value", 1, 0.05f, 16, 48);
}

/* A mesh attribute: vertex 2's green channel, spread over the triangles
 * around it by barycentric weights. */
TEST(grad_mesh_attribute_vertex_color)
{
    grad_write_attribute_quad("quad.ply", grad_quad_vertex_color);
    check_whole_gradient("<bsdf type='diffuse'><texture type='mesh_attribute' name='reflectance'>"
                         "<string name='name' value='vertex_color'/></texture></bsdf>",
                         "probe.vertex_color", 2 * 3 + 1, 0.05f, 16, 48);
}

/* An area light whose radiance is a mesh attribute: seen directly and by
 * light samples from a floor, whose points carry the light's triangle and
 * barycentrics (scatter_emitter). */
TEST(grad_area_light_mesh_attribute)
{
    grad_write_attribute_quad("quad.ply", grad_quad_vertex_color);
    pbdr_context *ctx = test_context(0);
    pbdr_scene *sc = grad_load_scene(
        ctx, "<scene version='3.0.0'><integrator type='path'><integer name='max_depth' value='3'/></integrator>"
             "<sensor type='perspective'><float name='fov' value='60'/>"
             "<transform name='to_world'><lookat origin='0,-3.5,0.8' target='0,0,0.6' up='0,0,1'/></transform>"
             "<film type='hdrfilm'><integer name='width' value='24'/><integer name='height' value='24'/>"
             "<rfilter type='box'/></film></sensor>"
             "<shape type='rectangle'><transform name='to_world'><scale value='2.5'/></transform>"
             "<bsdf type='diffuse'><rgb name='reflectance' value='0.6'/></bsdf></shape>"
             "<shape type='ply' id='light'><string name='filename' value='quad.ply'/>"
             "<transform name='to_world'><scale value='0.6'/><rotate x='1' angle='160'/><translate z='1.4'/>"
             "</transform><emitter type='area'><texture type='mesh_attribute' name='radiance'>"
             "<string name='name' value='vertex_color'/><float name='scale' value='8'/></texture></emitter></shape>"
             "</scene>");
    image w = grad_mean_weighting(ctx, sc, 1, 1, 1);
    param *p = grad_param(sc, "light.vertex_color");
    size_t index = 2 * 3 + 0;
    grad_entries e = {&index, 1};
    grad_estimate fd = grad_fd(ctx, sc, p, e, 0.05f, &w, 16, 48, 100);
    grad_estimate prb = grad_adjoint(ctx, sc, p, e, &w, 16, 48, 200000, GRAD_PRB, DENSITY_NULL_COLLISION);
    grad_estimate rb = grad_adjoint(ctx, sc, p, e, &w, 16, 48, 300000, GRAD_RB, DENSITY_NULL_COLLISION);
    grad_check("light.vertex_color[6] prb", "prb", prb, "fd", fd, 0.03, 0.10);
    grad_check("light.vertex_color[6] rb", "rb", rb, "fd", fd, 0.03, 0.10);
    image_free(&w);
    pbdr_scene_release(sc);
    pbdr_context_release(ctx);
}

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
    if (p->kind == PBDR_PARAM_TEXTURE) {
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
    if (p->kind == PBDR_PARAM_GRID) {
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
        /* The direction pairs first, with backward's answer for each entry;
         * then each entry is moved by +-h once for all pairs, with the
         * BSDF's derived data (roughplastic's tables) rebuilt after each move. */
        enum { TRIALS = 24 };
        struct { vec3 wi, wo, adj; int delta; double scale, g[64]; } t[TRIALS];
        int trials = 0;
        for (int trial = 0; trial < TRIALS; trial++) {
            vec3 wi = random_direction(&r, transmissive || b->type == BSDF_TWOSIDED), wo;
            int delta = 0;
            if (bsdf_is_smooth(b) && (!(b->flags & (BSDF_FLAG_DIRAC | BSDF_FLAG_NULL)) || trial % 2)) {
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
            t[trials].wi = wi, t[trials].wo = wo, t[trials].adj = adj, t[trials].delta = delta;
            t[trials].scale = fabs(value_dot(b, &hit, wi, wo, delta, adj));
            for (size_t j = 0; j < n; j++)
                t[trials].g[j] = p->grad[idx[j]];
            trials++;
        }
        for (size_t j = 0; j < n; j++) {
            float v0 = p->data[idx[j]], h = 1e-3f * fmaxf(fabsf(v0), 0.1f);
            double up[TRIALS], down[TRIALS];
            p->data[idx[j]] = v0 + h;
            REQUIRE_OK(ctx, scene_prepare(ctx, sc));
            for (int k = 0; k < trials; k++)
                up[k] = value_dot(b, &hit, t[k].wi, t[k].wo, t[k].delta, t[k].adj);
            p->data[idx[j]] = v0 - h;
            REQUIRE_OK(ctx, scene_prepare(ctx, sc));
            for (int k = 0; k < trials; k++)
                down[k] = value_dot(b, &hit, t[k].wi, t[k].wo, t[k].delta, t[k].adj);
            p->data[idx[j]] = v0;
            REQUIRE_OK(ctx, scene_prepare(ctx, sc));
            for (int k = 0; k < trials; k++) {
                double fd = (up[k] - down[k]) / (2.0 * h), g = t[k].g[j];
                /* |d value / d theta| h is what the step resolves; float
                 * evaluation leaves about 1e-6 of the value. */
                double tol = 3e-3 * fmax(fabs(fd), fabs(g)) + 2e-5 * t[k].scale / h + 1e-7;
                worst = fmax(worst, fabs(g - fd) / fmax(tol, 1e-30));
                vec3 wi = t[k].wi, wo = t[k].wo;
                CHECK_MSG(fabs(g - fd) <= tol,
                          "%s: d/d %s[%zu] at wi=(%.3f %.3f %.3f) wo=(%.3f %.3f %.3f)%s: backward %.7g, "
                          "central differences %.7g",
                          what, p->name, idx[j], wi.x, wi.y, wi.z, wo.x, wo.y, wo.z, t[k].delta ? " (Dirac)" : "", g,
                          fd);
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
    /* blendbsdf, mask, bumpmap, normalmap, principled, principledthin */
    {"blendbsdf", "<bsdf type='blendbsdf'><float name='weight' value='0.3'/>"
                  "<bsdf type='diffuse'><rgb name='reflectance' value='0.6, 0.4, 0.2'/></bsdf>"
                  "<bsdf type='roughconductor'><string name='distribution' value='ggx'/>"
                  "<float name='alpha' value='0.3'/><rgb name='specular_reflectance' value='0.9'/></bsdf></bsdf>"},
    {"blendbsdf weight bitmap, Dirac lobes", "<bsdf type='blendbsdf'><texture type='bitmap' name='weight'>"
                                             "<string name='filename' value='tex.exr'/></texture>"
                                             "<bsdf type='conductor'>"
                                             "<rgb name='specular_reflectance' value='0.7'/></bsdf>"
                                             "<bsdf type='dielectric'><rgb name='specular_reflectance' value='0.8'/>"
                                             "</bsdf></bsdf>"},
    {"mask", "<bsdf type='mask'><float name='opacity' value='0.6'/>"
             "<bsdf type='diffuse'><rgb name='reflectance' value='0.5, 0.3, 0.6'/></bsdf></bsdf>"},
    {"mask opacity bitmap over a mirror", "<bsdf type='mask'><texture type='bitmap' name='opacity'>"
                                          "<string name='filename' value='tex.exr'/></texture>"
                                          "<bsdf type='conductor'><rgb name='specular_reflectance' value='0.8'/></bsdf>"
                                          "</bsdf>"},
    {"bumpmap", "<bsdf type='bumpmap'><float name='scale' value='0.2'/><texture type='bitmap' name='h'>"
                "<string name='filename' value='tex.exr'/></texture><bsdf type='roughconductor'>"
                "<float name='alpha' value='0.3'/><rgb name='specular_reflectance' value='0.7, 0.8, 0.9'/>"
                "</bsdf></bsdf>"},
    {"normalmap", "<bsdf type='normalmap'><rgb name='normalmap' value='0.6, 0.45, 0.9'/>"
                  "<bsdf type='roughconductor'><string name='distribution' value='ggx'/>"
                  "<float name='alpha_u' value='0.2'/><float name='alpha_v' value='0.4'/></bsdf></bsdf>"},
    {"normalmap bitmap", "<bsdf type='normalmap'><texture type='bitmap' name='normalmap'>"
                         "<string name='filename' value='tex.exr'/><boolean name='raw' value='true'/></texture>"
                         "<bsdf type='diffuse'><rgb name='reflectance' value='0.7'/></bsdf></bsdf>"},
    {"bumpmap over a mirror", "<bsdf type='bumpmap'><texture type='bitmap' name='h'>"
                              "<string name='filename' value='tex.exr'/></texture><bsdf type='conductor'/></bsdf>"},
    {"principled", "<bsdf type='principled'><rgb name='base_color' value='0.7, 0.4, 0.2'/>"
                   "<float name='roughness' value='0.4'/><float name='anisotropic' value='0.5'/>"
                   "<float name='metallic' value='0.3'/><float name='spec_tint' value='0.4'/>"
                   "<float name='sheen' value='0.6'/><float name='sheen_tint' value='0.5'/>"
                   "<float name='clearcoat' value='0.7'/><float name='clearcoat_gloss' value='0.4'/>"
                   "<float name='flatness' value='0.3'/><float name='specular' value='0.6'/></bsdf>"},
    {"principled spec_trans", "<bsdf type='principled'><rgb name='base_color' value='0.7, 0.4, 0.2'/>"
                              "<float name='roughness' value='0.35'/><float name='metallic' value='0.2'/>"
                              "<float name='spec_trans' value='0.6'/><float name='spec_tint' value='0.3'/>"
                              "<float name='eta' value='1.45'/><float name='anisotropic' value='0.3'/></bsdf>"},
    {"principled bitmaps", "<bsdf type='principled'><texture type='bitmap' name='base_color'>"
                           "<string name='filename' value='tex.exr'/></texture>"
                           "<texture type='bitmap' name='roughness'><string name='filename' value='tex.exr'/></texture>"
                           "<texture type='bitmap' name='metallic'><string name='filename' value='tex.exr'/></texture>"
                           "<float name='spec_tint' value='0.5'/><float name='sheen' value='0.4'/></bsdf>"},
    {"principledthin", "<bsdf type='principledthin'><rgb name='base_color' value='0.6, 0.5, 0.3'/>"
                       "<float name='roughness' value='0.45'/><float name='anisotropic' value='0.4'/>"
                       "<float name='spec_trans' value='0.5'/><float name='spec_tint' value='0.4'/>"
                       "<float name='sheen' value='0.6'/><float name='sheen_tint' value='0.5'/>"
                       "<float name='flatness' value='0.3'/><float name='diff_trans' value='0.8'/></bsdf>"},
    /* the plastic family, the rough and thin dielectrics */
    {"plastic", "<bsdf type='plastic'><rgb name='diffuse_reflectance' value='0.2, 0.5, 0.7'/>"
                "<rgb name='specular_reflectance' value='0.9, 0.8, 0.7'/></bsdf>"},
    {"plastic nonlinear bitmap", "<bsdf type='plastic'><boolean name='nonlinear' value='true'/>"
                                 "<texture type='bitmap' name='diffuse_reflectance'><string name='filename' "
                                 "value='tex.exr'/></texture></bsdf>"},
    {"roughplastic beckmann", "<bsdf type='roughplastic'><float name='alpha' value='0.2'/>"
                              "<rgb name='diffuse_reflectance' value='0.3, 0.5, 0.7'/>"
                              "<rgb name='specular_reflectance' value='0.9'/></bsdf>"},
    {"roughplastic ggx nonlinear", "<bsdf type='roughplastic'><string name='distribution' value='ggx'/>"
                                   "<float name='alpha' value='0.35'/><boolean name='nonlinear' value='true'/>"
                                   "<rgb name='diffuse_reflectance' value='0.8, 0.5, 0.2'/></bsdf>"},
    {"roughplastic bitmap", "<bsdf type='roughplastic'><string name='distribution' value='ggx'/>"
                            "<float name='alpha' value='0.15'/><texture type='bitmap' name='diffuse_reflectance'>"
                            "<string name='filename' value='tex.exr'/></texture></bsdf>"},
    {"pplastic anisotropic", "<bsdf type='pplastic'><string name='distribution' value='ggx'/>"
                             "<float name='alpha_u' value='0.15'/><float name='alpha_v' value='0.4'/>"
                             "<rgb name='diffuse_reflectance' value='0.4, 0.5, 0.6'/>"
                             "<rgb name='specular_reflectance' value='0.8'/></bsdf>"},
    {"pplastic alpha bitmap", "<bsdf type='pplastic'><texture type='bitmap' name='alpha'>"
                              "<string name='filename' value='tex.exr'/></texture></bsdf>"},
    {"roughdielectric beckmann", "<bsdf type='roughdielectric'><float name='alpha' value='0.25'/>"
                                 "<rgb name='specular_reflectance' value='0.9'/>"
                                 "<rgb name='specular_transmittance' value='0.8, 0.6, 0.4'/></bsdf>"},
    {"roughdielectric ggx anisotropic", "<bsdf type='roughdielectric'><string name='distribution' value='ggx'/>"
                                        "<float name='alpha_u' value='0.15'/><float name='alpha_v' value='0.4'/>"
                                        "<float name='int_ior' value='1.33'/></bsdf>"},
    {"roughdielectric all normals", "<bsdf type='roughdielectric'><float name='alpha' value='0.3'/>"
                                    "<boolean name='sample_visible' value='false'/></bsdf>"},
    {"roughdielectric alpha bitmap", "<bsdf type='roughdielectric'><string name='distribution' value='ggx'/>"
                                     "<texture type='bitmap' name='alpha'><string name='filename' value='tex.exr'/>"
                                     "</texture></bsdf>"},
    {"thindielectric", "<bsdf type='thindielectric'><rgb name='specular_reflectance' value='0.9'/>"
                       "<rgb name='specular_transmittance' value='0.8, 0.6, 0.4'/></bsdf>"},
    /* hair: the absorption (pigments, or sigma_a and its scale); roughness, tilt and eta are refused */
    {"hair pigments", "<bsdf type='hair'><float name='eumelanin' value='0.6'/><float name='pheomelanin' value='0.4'/>"
                      "</bsdf>"},
    {"hair sigma_a", "<bsdf type='hair'><rgb name='sigma_a' value='0.3, 0.5, 0.9'/><float name='scale' value='1.5'/>"
                     "<float name='longitudinal_roughness' value='0.5'/></bsdf>"},
    {"hair sigma_a bitmap", "<bsdf type='hair'><texture type='bitmap' name='sigma_a'>"
                            "<string name='filename' value='tex.exr'/></texture></bsdf>"},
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

/* -------------------------------------- direction and uv derivatives
 *
 * bsdf_eval_grad (what the moving-geometry term differentiates through)
 * against central differences of the same value computed here: directions
 * turned about two axes orthogonal to them, uv moved along u and v. For a
 * Dirac sample the direction of the same lobe follows wi (resampled with the
 * same random numbers). The central-difference fallback that materials
 * without an analytic derivative get is held to the analytic ones. */

static double value_dot_at(const bsdf *b, const surface_hit *hit, vec3 wi, vec3 wo, int delta, vec3 adj)
{
    return value_dot(b, hit, wi, wo, delta, adj);
}

/* The direction of the lobe a Dirac sample from wi took, from wi2. */
static int follow_lobe(const bsdf *b, const surface_hit *hit, vec3 wi, vec3 wo, vec3 wi2, float u1, vec2 u2,
                       vec3 *out)
{
    bsdf_sample s;
    if (!bsdf_sample_dir(b, hit, wi2, u1, u2, &s) || !s.delta || (s.wo.z > 0.f) != (wo.z > 0.f))
        return 0;
    *out = s.wo;
    return 1;
}

typedef struct grad_case {
    const bsdf *b;
    surface_hit hit;
    vec3 wi, wo, adj;
    int delta;
    float u1;
    vec2 u2;
} grad_case;

/* Central difference of <adj, value> along tangent axis e of wi (which 0)
 * or wo (which 1); 0 when a step leaves the hemisphere or changes lobe. */
static int fd_direction(const grad_case *c, int which, vec3 e, double h, double *out)
{
    double v[2];
    for (int k = 0; k < 2; k++) {
        vec3 w = vnormalize(vmadd(which ? c->wo : c->wi, e, (float)(k ? -h : h)));
        if ((w.z > 0.f) != ((which ? c->wo : c->wi).z > 0.f))
            return 0;
        vec3 wi = which ? c->wi : w, wo = which ? w : c->wo;
        if (c->delta && !follow_lobe(c->b, &c->hit, c->wi, c->wo, wi, c->u1, c->u2, &wo))
            return 0;
        v[k] = value_dot_at(c->b, &c->hit, wi, wo, c->delta, c->adj);
    }
    *out = (v[0] - v[1]) / (2.0 * h);
    return 1;
}

static int check_eval_grad(const char *what, const char *bsdf_xml)
{
    pbdr_context *ctx = test_context(1);
    pbdr_scene *sc = load_bsdf(ctx, bsdf_xml);
    grad_case c;
    memset(&c, 0, sizeof c);
    c.b = sc->shapes[0].bsdf;
    c.hit.uv = (vec2){0.37f, 0.61f};
    c.hit.shape = &sc->shapes[0];
    int transmissive = (c.b->flags & BSDF_FLAG_TRANSMISSION) != 0, compared = 0;
    rng r = rng_seed(29, 3);
    const double h = 1e-3, h_uv = 1e-3;
    double worst = 0.0, worst_numeric = 0.0;
    for (int trial = 0; trial < 48; trial++) {
        c.wi = random_direction(&r, transmissive || c.b->type == BSDF_TWOSIDED);
        c.delta = 0;
        c.u1 = rng_next(&r);
        c.u2 = (vec2){rng_next(&r), rng_next(&r)};
        if (bsdf_is_smooth(c.b) && (!(c.b->flags & BSDF_FLAG_DIRAC) || trial % 2)) {
            c.wo = random_direction(&r, transmissive);
            if (c.b->type == BSDF_TWOSIDED && !transmissive && c.wo.z * c.wi.z < 0.f)
                c.wo.z = -c.wo.z;
        } else {
            bsdf_sample s;
            if (!bsdf_sample_dir(c.b, &c.hit, c.wi, c.u1, c.u2, &s))
                continue;
            c.wo = s.wo;
            c.delta = s.delta;
        }
        c.adj = v3(0.3f + rng_next(&r), 0.3f + rng_next(&r), 0.3f + rng_next(&r));
        double scale = fabs(value_dot_at(c.b, &c.hit, c.wi, c.wo, c.delta, c.adj));
        if (scale == 0.0)
            continue;
        bsdf_value_grad g, gn;
        bsdf_eval_grad(c.b, &c.hit, c.wi, c.wo, c.delta, c.adj, BSDF_GRAD_UV, &g);
        bsdf_eval_grad_numeric(c.b, &c.hit, c.wi, c.wo, c.delta, c.adj, BSDF_GRAD_UV, &gn);
        CHECK_MSG(fabsf(vdot(g.wi, c.wi)) <= 1e-5f * (1.f + vlen(g.wi)), "%s: g.wi is not tangent", what);
        for (int which = 0; which < (c.delta ? 1 : 2); which++) {
            frame f = frame_from_normal(which ? c.wo : c.wi);
            vec3 axes[2] = {f.s, f.t}, ga = which ? g.wo : g.wi, gnum = which ? gn.wo : gn.wi;
            for (int k = 0; k < 2; k++) {
                double fd;
                if (!fd_direction(&c, which, axes[k], h, &fd))
                    continue;
                double a = vdot(ga, axes[k]), n = vdot(gnum, axes[k]);
                /* float rounding (~1e-7 of the value) over the step, and
                 * the O(h^2) truncation of narrow lobes */
                double tol = 5e-3 * fmax(fabs(fd), fabs(a)) + 2e-5 * scale / h + 1e-7;
                worst = fmax(worst, fabs(a - fd) / tol);
                worst_numeric = fmax(worst_numeric, fabs(n - a) / (tol + 1e-3 * fabs(a)));
                CHECK_MSG(fabs(a - fd) <= tol,
                          "%s: d/d %s at wi=(%.3f %.3f %.3f) wo=(%.3f %.3f %.3f)%s axis %d: analytic %.7g, "
                          "central differences %.7g",
                          what, which ? "wo" : "wi", c.wi.x, c.wi.y, c.wi.z, c.wo.x, c.wo.y, c.wo.z,
                          c.delta ? " (Dirac)" : "", k, a, fd);
                CHECK_MSG(fabs(n - a) <= tol + 1e-3 * fabs(a), "%s: the fallback's d/d %s %.7g vs analytic %.7g",
                          what, which ? "wo" : "wi", n, a);
                compared++;
            }
        }
        for (int k = 0; k < 2; k++) {
            surface_hit hp = c.hit, hm = c.hit;
            if (k)
                hp.uv.y += (float)h_uv, hm.uv.y -= (float)h_uv;
            else
                hp.uv.x += (float)h_uv, hm.uv.x -= (float)h_uv;
            double fd = (value_dot_at(c.b, &hp, c.wi, c.wo, c.delta, c.adj) -
                         value_dot_at(c.b, &hm, c.wi, c.wo, c.delta, c.adj)) /
                        (2.0 * h_uv);
            double a = k ? g.at.uv.y : g.at.uv.x;
            double tol = 5e-3 * fmax(fabs(fd), fabs(a)) + 2e-5 * scale / h_uv + 1e-7;
            CHECK_MSG(fabs(a - fd) <= tol, "%s: d/d uv[%d]: analytic %.7g, central differences %.7g", what, k, a, fd);
            compared++;
        }
    }
    printf("    %s: %d comparisons, worst error %.2f of the tolerance (fallback %.2f)\n", what, compared, worst,
           worst_numeric);
    pbdr_scene_release(sc);
    pbdr_context_release(ctx);
    return compared;
}

static const struct { const char *what, *xml; } eval_grad_cases[] = {
    {"diffuse bitmap", "<bsdf type='diffuse'><texture type='bitmap' name='reflectance'>"
                       "<string name='filename' value='tex.exr'/></texture></bsdf>"},
    {"twosided two sides", "<bsdf type='twosided'><bsdf type='diffuse'><rgb name='reflectance' value='0.3'/></bsdf>"
                           "<bsdf type='roughconductor'><float name='alpha' value='0.3'/></bsdf></bsdf>"},
    {"conductor", "<bsdf type='conductor'><string name='material' value='Au'/>"
                  "<texture type='bitmap' name='specular_reflectance'><string name='filename' value='tex.exr'/>"
                  "</texture></bsdf>"},
    {"conductor textured ior", "<bsdf type='conductor'><texture type='bitmap' name='eta'>"
                               "<string name='filename' value='tex.exr'/></texture><rgb name='k' value='2.5'/></bsdf>"},
    {"roughconductor beckmann", "<bsdf type='roughconductor'><string name='material' value='Cu'/>"
                                "<float name='alpha' value='0.25'/><rgb name='specular_reflectance' value='0.8'/></bsdf>"},
    {"roughconductor ggx anisotropic", "<bsdf type='roughconductor'><string name='distribution' value='ggx'/>"
                                       "<float name='alpha_u' value='0.15'/><float name='alpha_v' value='0.45'/></bsdf>"},
    {"roughconductor beckmann anisotropic", "<bsdf type='roughconductor'><float name='alpha_u' value='0.35'/>"
                                            "<float name='alpha_v' value='0.12'/></bsdf>"},
    {"roughconductor alpha bitmap", "<bsdf type='roughconductor'><string name='distribution' value='ggx'/>"
                                    "<texture type='bitmap' name='alpha'><string name='filename' value='tex.exr'/>"
                                    "</texture><texture type='bitmap' name='specular_reflectance'>"
                                    "<string name='filename' value='tex.exr'/></texture></bsdf>"},
    {"dielectric", "<bsdf type='dielectric'><float name='int_ior' value='1.6'/>"
                   "<rgb name='specular_reflectance' value='0.9'/><texture type='bitmap' name='specular_transmittance'>"
                   "<string name='filename' value='tex.exr'/></texture></bsdf>"},
};

TEST(bsdf_eval_grad_matches_central_differences)
{
    pbdr_context *ctx = test_context(1);
    write_test_texture(ctx, "tex.exr", 0.2f, 0.8f);
    pbdr_context_release(ctx);
    for (size_t i = 0; i < sizeof eval_grad_cases / sizeof eval_grad_cases[0]; i++) {
        int compared = check_eval_grad(eval_grad_cases[i].what, eval_grad_cases[i].xml);
        CHECK_MSG(compared > 0, "%s: no derivative was compared", eval_grad_cases[i].what);
    }
}

/* The principled BSDF's index of refraction has no derivative yet:
 * enabling it is an error naming the parameter, never a silent zero. */
TEST(bsdf_parameter_without_derivative_is_refused)
{
    pbdr_context *ctx = test_context(1);
    pbdr_scene *sc = load_bsdf(ctx, "<bsdf type='principled' id='m'><float name='eta' value='1.4'/></bsdf>");
    pbdr_param *p = NULL;
    REQUIRE_OK(ctx, pbdr_scene_find_param(ctx, sc, "m.eta.value", &p));
    CHECK(pbdr_param_enable_grad(ctx, p) == PBDR_ERROR_UNSUPPORTED);
    CHECK_MSG(strstr(pbdr_last_error(ctx), "'m.eta.value' has no derivative") != NULL, "message: %s",
              pbdr_last_error(ctx));
    REQUIRE_OK(ctx, pbdr_scene_find_param(ctx, sc, "m.base_color.value", &p));
    REQUIRE_OK(ctx, pbdr_param_enable_grad(ctx, p));
    pbdr_scene_release(sc);
    pbdr_context_release(ctx);
}

/* ------------------------------------------------- level 2: whole gradients */

/* A 24x24 view of a quad of the material under test, lit by a small area
 * light, beside a diffuse wall that sees the quad (light reaching the camera
 * through the material after a bounce, and the material seen directly). */
static const char *material_scene(const char *integrator, const char *bsdf_xml)
{
    static char xml[16384];
    snprintf(xml, sizeof xml,
             "<scene version='3.0.0'>"
             "<integrator type='%s'><integer name='max_depth' value='4'/></integrator>"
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
             integrator, shape_for(bsdf_xml, "probe"), bsdf_xml);
    return xml;
}

/* PRB and RB (independent seeds) against central differences for one entry
 * of a parameter; the weighting is the mean of the image (all channels), so
 * that G is the derivative of the mean brightness. */
/* PRB and RB (independent seeds) against central differences for one entry
 * of a parameter of the scene scene_xml; the weighting is the mean over the
 * pixels [x0, x1) x [y0, y1) (all channels), so that G is the derivative of
 * that window's mean brightness (x1 = 0: the whole image). */
static void check_gradient(const char *scene_xml, const char *name, size_t index, float h, int spp, int seeds,
                           int x0, int y0, int x1, int y1)
{
    pbdr_context *ctx = test_context(0);
    pbdr_scene *sc = grad_load_scene(ctx, scene_xml);
    const sensor *s = &sc->sensors[0];
    if (x1 == 0)
        x0 = y0 = 0, x1 = s->crop_w, y1 = s->crop_h;
    image w;
    REQUIRE_OK(ctx, image_alloc(ctx, &w, s->crop_w, s->crop_h, 3));
    for (int y = 0; y < s->crop_h; y++)
        for (int x = 0; x < s->crop_w; x++)
            for (int c = 0; c < 3; c++)
                w.data[((size_t)y * s->crop_w + x) * 3 + c] =
                    x >= x0 && x < x1 && y >= y0 && y < y1 ? 1.f / (float)((x1 - x0) * (y1 - y0)) : 0.f;
    param *p = grad_param(sc, name);
    grad_entries e = {&index, 1};
    grad_estimate fd = grad_fd(ctx, sc, p, e, h, &w, spp, seeds, 100);
    grad_estimate prb = grad_adjoint(ctx, sc, p, e, &w, spp, seeds, 200000, PBDR_GRAD_PRB, PBDR_DENSITY_NULL_COLLISION);
    grad_estimate rb = grad_adjoint(ctx, sc, p, e, &w, spp, seeds, 300000, PBDR_GRAD_RB, PBDR_DENSITY_NULL_COLLISION);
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

/* check_gradient on material_scene (the whole image). */
static void check_whole_gradient_in(const char *integrator, const char *bsdf_xml, const char *name, size_t index,
                                    float h, int spp, int seeds)
{
    check_gradient(material_scene(integrator, bsdf_xml), name, index, h, spp, seeds, 0, 0, 0, 0);
}

static void check_whole_gradient(const char *bsdf_xml, const char *name, size_t index, float h, int spp, int seeds)
{
    check_whole_gradient_in("path", bsdf_xml, name, index, h, spp, seeds);
}

TEST(grad_mirror_specular_reflectance)
{
    check_whole_gradient("<bsdf type='conductor' id='m'><rgb name='specular_reflectance' value='0.8, 0.6, 0.4'/></bsdf>",
                         "m.specular_reflectance.value", 1, 0.05f, 16, 48);
}

/* The complex IOR of gold (eta < 1, k > 2): the red channel's eta and the
 * blue channel's k, for a smooth and a rough conductor. */
TEST(grad_conductor_ior)
{
    check_whole_gradient("<bsdf type='conductor' id='m'><string name='material' value='Au'/></bsdf>",
                         "m.eta.value", 0, 0.02f, 16, 48);
    check_whole_gradient("<bsdf type='roughconductor' id='m'><string name='material' value='Au'/>"
                         "<string name='distribution' value='ggx'/><float name='alpha' value='0.25'/></bsdf>",
                         "m.k.value", 2, 0.05f, 16, 48);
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

/* blendbsdf, mask, principled. The blend's weight moves light between a
 * diffuse and a glossy lobe; a sample from either reports the mixture's
 * value and pdf, or PRB's dlog would be off. */
TEST(grad_blendbsdf_weight)
{
    check_whole_gradient("<bsdf type='blendbsdf' id='m'><float name='weight' value='0.4'/>"
                         "<bsdf type='diffuse'><rgb name='reflectance' value='0.8, 0.7, 0.6'/></bsdf>"
                         "<bsdf type='roughconductor'><string name='distribution' value='ggx'/>"
                         "<float name='alpha' value='0.15'/></bsdf></bsdf>",
                         "m.weight.value", 0, 0.05f, 16, 48);
}

/* The mask's opacity: seen directly (the probe quad in front of the wall)
 * and, with `volpath`, through the shadow rays that cross the quad. */
TEST(grad_mask_opacity)
{
    check_whole_gradient("<bsdf type='mask' id='m'><float name='opacity' value='0.6'/>"
                         "<bsdf type='twosided'><bsdf type='diffuse'><rgb name='reflectance' value='0.9'/></bsdf>"
                         "</bsdf></bsdf>",
                         "m.opacity.value", 0, 0.05f, 16, 48);
}

TEST(grad_mask_opacity_volpath_shadows)
{
    check_whole_gradient_in("volpath",
                              "<bsdf type='mask' id='m'><float name='opacity' value='0.6'/>"
                              "<bsdf type='twosided'><bsdf type='diffuse'><rgb name='reflectance' value='0.9'/>"
                              "</bsdf></bsdf></bsdf>",
                              "m.opacity.value", 0, 0.05f, 16, 48);
}

static const char principled_probe[] = "<bsdf type='principled' id='m'><rgb name='base_color' value='0.7, 0.5, 0.3'/>"
                                       "<float name='roughness' value='0.35'/><float name='metallic' value='0.4'/>"
                                       "<float name='sheen' value='0.5'/><float name='clearcoat' value='0.5'/></bsdf>";

TEST(grad_principled_base_color)
{
    check_whole_gradient(principled_probe, "m.base_color.value", 1, 0.05f, 16, 48);
}

TEST(grad_principled_roughness)
{
    check_whole_gradient(principled_probe, "m.roughness.value", 0, 0.03f, 16, 48);
}

TEST(grad_principled_metallic)
{
    check_whole_gradient(principled_probe, "m.metallic.value", 0, 0.05f, 16, 48);
}

/* A normal map's tilt over a glossy probe and a bump map's texel over a
 * diffuse one: the frame turns with them (bsdf_normal.c, map_backward). */
TEST(grad_normalmap_normal)
{
    check_whole_gradient("<bsdf type='normalmap' id='m'><rgb name='normalmap' value='0.6, 0.45, 0.9'/>"
                         "<bsdf type='roughconductor'><string name='distribution' value='ggx'/>"
                         "<float name='alpha' value='0.3'/></bsdf></bsdf>",
                         "m.normalmap.value", 0, 0.03f, 16, 128);
}

static double bump_texel_value(int x, int y, int z)
{
    (void)z;
    return 0.3 * sin(1.3 * x + 0.4) * cos(0.9 * y);
}

TEST(grad_bumpmap_height_texel)
{
    pbdr_context *ctx = test_context(1);
    image img;
    REQUIRE_OK(ctx, image_alloc(ctx, &img, 3, 3, 3));
    for (int i = 0; i < 3 * 3 * 3; i++)
        img.data[i] = (float)bump_texel_value(i / 3 % 3, i / 9, 0);
    REQUIRE_OK(ctx, image_write(ctx, test_path("height.exr"), &img));
    image_free(&img);
    pbdr_context_release(ctx);
    /* the centre texel of a 3x3 height field, which tilts a large part of the quad */
    check_whole_gradient("<bsdf type='bumpmap' id='m'><float name='scale' value='0.3'/>"
                         "<texture type='bitmap' name='h' id='height'><string name='filename' value='height.exr'/>"
                         "<string name='wrap_mode' value='clamp'/></texture>"
                         "<bsdf type='diffuse'><rgb name='reflectance' value='0.8'/></bsdf></bsdf>",
                         "height.data", 1 * 3 + 1, 0.12f, 16, 128);
}

/* ---- the plastic family, the rough and thin dielectrics */

TEST(grad_plastic_diffuse_reflectance)
{
    check_whole_gradient("<bsdf type='plastic' id='m'><rgb name='diffuse_reflectance' value='0.3, 0.5, 0.7'/></bsdf>",
                         "m.diffuse_reflectance.value", 1, 0.05f, 16, 48);
}

TEST(grad_roughplastic_diffuse_reflectance)
{
    check_whole_gradient("<bsdf type='roughplastic' id='m'><string name='distribution' value='ggx'/>"
                         "<float name='alpha' value='0.2'/><rgb name='diffuse_reflectance' value='0.4, 0.5, 0.6'/>"
                         "</bsdf>",
                         "m.diffuse_reflectance.value", 2, 0.05f, 16, 48);
}

/* alpha moves the specular lobe and, through the rebuilt tables, the diffuse
 * lobe's transmittance and internal reflectance: both are in the gradient */
TEST(grad_roughplastic_alpha)
{
    check_whole_gradient("<bsdf type='roughplastic' id='m'><string name='distribution' value='ggx'/>"
                         "<float name='alpha' value='0.2'/><rgb name='diffuse_reflectance' value='0.6'/></bsdf>",
                         "m.alpha.value", 0, 0.02f, 16, 48);
}

/* A small area light seen through a rough glass sheet: alpha blurs the
 * light's image, so the brightness of the pixels on it falls as alpha grows
 * (the camera sees only the light's image; the mean over a wide view would
 * barely move, the light being spread rather than lost). */
TEST(grad_roughdielectric_alpha)
{
    const char *xml =
        "<scene version='3.0.0'><integrator type='path'><integer name='max_depth' value='4'/></integrator>"
        "<sensor type='perspective'><float name='fov' value='11'/>"
        "<transform name='to_world'><lookat origin='0,0,4' target='0,0,0' up='0,1,0'/></transform>"
        "<film type='hdrfilm'><integer name='width' value='6'/><integer name='height' value='6'/>"
        "<rfilter type='box'/></film></sensor>"
        "<shape type='rectangle'><transform name='to_world'><scale value='3'/><translate z='1'/></transform>"
        "<bsdf type='roughdielectric' id='m'><string name='distribution' value='ggx'/>"
        "<float name='alpha' value='0.3'/></bsdf></shape>"
        "<shape type='rectangle'><transform name='to_world'><scale value='0.3'/></transform>"
        "<emitter type='area'><rgb name='radiance' value='10'/></emitter></shape>"
        "<emitter type='constant'><rgb name='radiance' value='0.1'/></emitter></scene>";
    check_gradient(xml, "m.alpha.value", 0, 0.06f, 128, 48, 0, 0, 0, 0);
}

TEST(grad_roughdielectric_specular_transmittance)
{
    check_whole_gradient("<bsdf type='roughdielectric' id='m'><float name='alpha' value='0.15'/>"
                         "<rgb name='specular_transmittance' value='0.7'/></bsdf>",
                         "m.specular_transmittance.value", 0, 0.05f, 16, 48);
}

/* volpath: the sheet passes light to the wall behind it both along camera
 * paths and along shadow rays, whose crossing carries (1 - r) T too */
TEST(grad_thindielectric_specular_transmittance_volpath)
{
    check_whole_gradient_in("volpath", "<bsdf type='thindielectric' id='m'><rgb name='specular_transmittance' "
                            "value='0.7'/></bsdf>",
                            "m.specular_transmittance.value", 0, 0.05f, 16, 48);
}

/* A checkerboard colour: the derivative reaches the colour of the squares
 * it shades (3 x 3 squares over the quad). */
/* A hair probe's eumelanin: darker hair reflects less through every lobe
 * but the first (R, which no absorption reaches). */
TEST(grad_hair_eumelanin)
{
    check_whole_gradient("<bsdf type='hair' id='m'><float name='eumelanin' value='0.4'/>"
                         "<float name='pheomelanin' value='0.3'/></bsdf>",
                         "m.eumelanin", 0, 0.04f, 8, 32);
}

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
    grad_estimate prb = grad_adjoint(ctx, sc, p, e, &w, 16, 48, 200000, PBDR_GRAD_PRB, PBDR_DENSITY_NULL_COLLISION);
    grad_estimate rb = grad_adjoint(ctx, sc, p, e, &w, 16, 48, 300000, PBDR_GRAD_RB, PBDR_DENSITY_NULL_COLLISION);
    grad_check("light.vertex_color[6] prb", "prb", prb, "fd", fd, 0.03, 0.10);
    grad_check("light.vertex_color[6] rb", "rb", rb, "fd", fd, 0.03, 0.10);
    image_free(&w);
    pbdr_scene_release(sc);
    pbdr_context_release(ctx);
}

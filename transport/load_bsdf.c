/* Loading BSDF plugins. */
#include <math.h>
#include <stddef.h>
#include <stdlib.h>
#include <string.h>

#include "load.h"

/* ------------------------------------------------------------------- BSDFs */

pbdr_status add_bsdf(builder *b, bsdf **out)
{
    pbdr_scene *sc = b->sc;
    GROW(sc->bsdfs, sc->bsdf_count, b->bsdf_cap);
    bsdf *x = calloc(1, sizeof *x);
    if (!x)
        return pbdr_fail(b->ctx, PBDR_ERROR_OUT_OF_MEMORY, "out of memory");
    sc->bsdfs[sc->bsdf_count++] = x;
    *out = x;
    return PBDR_OK;
}

static pbdr_status ior_param(builder *b, xml_query *q, const char *name, const char *def, float *out)
{
    if (xml_has(q, name)) {
        /* A number, or one of Mitsuba's named materials. */
        for (size_t i = 0; i < q->node->prop_count; i++) {
            xml_prop *p = &q->node->props[i];
            if (strcmp(p->name, name) == 0 && p->type == XML_PROP_STRING) {
                const char *s = xml_string(q, name, def);
                if (!bsdf_lookup_ior(s, out))
                    return xml_query_fail(q, PBDR_ERROR_UNSUPPORTED, "unknown IOR material '%s' for '%s'", s, name);
                return PBDR_OK;
            }
        }
        *out = (float)xml_float(q, name, 1.0);
        if (q->status == PBDR_OK && !(*out > 0.f))
            return xml_query_fail(q, PBDR_ERROR_PARSE, "'%s' must be positive", name);
        return q->status;
    }
    bsdf_lookup_ior(def, out);
    return PBDR_OK;
}

/* The roughness of the microfacet materials: `alpha`, or `alpha_u` and
 * `alpha_v` together (anisotropic), each a float or a scalar texture;
 * `distribution` and `sample_visible` as Mitsuba's. */
pbdr_status microfacet_param(builder *b, xml_query *q, int anisotropic, microfacet_params *out)
{
    static const char *const dists[] = {"beckmann", "ggx", NULL};
    out->distribution = xml_enum(q, "distribution", dists, "beckmann") == 1 ? MICROFACET_GGX : MICROFACET_BECKMANN;
    out->sample_visible = xml_bool(q, "sample_visible", 1);
    int has_u = param_given(q, "alpha_u"), has_v = param_given(q, "alpha_v");
    if (anisotropic && (has_u || has_v)) {
        if (param_given(q, "alpha"))
            return xml_query_fail(q, PBDR_ERROR_PARSE, "give either 'alpha' or 'alpha_u'/'alpha_v', not both");
        if (!has_u || !has_v)
            return xml_query_fail(q, PBDR_ERROR_PARSE, "'alpha_u' and 'alpha_v' go together");
        float_param(b, q, "alpha_u", 0.1f, 0.f, 4.f, &out->alpha_u);
        return float_param(b, q, "alpha_v", 0.1f, 0.f, 4.f, &out->alpha_v);
    }
    pbdr_status st = float_param(b, q, "alpha", 0.1f, 0.f, 4.f, &out->alpha_u);
    out->alpha_v = out->alpha_u;
    return st;
}

/* The complex IOR of a conductor: a named `material` (default "none", a
 * perfect mirror) or `eta` and `k` given directly (values or textures). */
static pbdr_status build_conductor(builder *b, xml_query *q, bsdf *x, int rough)
{
    const char *material = xml_string(q, "material", "none");
    vec3 eta = v3s(0.f), k = v3s(1.f);
    if (q->status == PBDR_OK && !bsdf_lookup_conductor(material, &eta, &k))
        return xml_query_fail(q, PBDR_ERROR_UNSUPPORTED, "unknown conductor material '%s'", material);
    texture_param(b, q, "eta", 3, eta, -INFINITY, INFINITY, NULL, &x->conductor.eta);
    texture_param(b, q, "k", 3, k, -INFINITY, INFINITY, NULL, &x->conductor.k);
    pbdr_status st = color_param(b, q, "specular_reflectance", v3s(1.f), 1.f, &x->conductor.specular_reflectance);
    if (st != PBDR_OK || !rough)
        return st;
    return microfacet_param(b, q, 1, &x->conductor.rough);
}

/* Mitsuba's `twosided`: one nested BSDF for both faces, or two (front,
 * back). Transmissive BSDFs cannot be nested, as in Mitsuba. */
static pbdr_status build_twosided(builder *b, xml_node *n, bsdf *x)
{
    const bsdf *side[2] = {NULL, NULL};
    size_t nested = 0;
    for (size_t i = 0; i < n->child_count; i++) {
        if (strcmp(n->children[i].node->tag, "bsdf") != 0)
            continue;
        if (nested == 2)
            return node_fail(b, n, PBDR_ERROR_PARSE, "takes one or two nested BSDFs");
        char role[16];
        snprintf(role, sizeof role, "brdf_%zu", nested);
        pbdr_status st = build_bsdf(b, n->children[i].node, role, &side[nested++]);
        if (st != PBDR_OK)
            return st;
    }
    if (nested == 0)
        return node_fail(b, n, PBDR_ERROR_PARSE, "needs a nested BSDF");
    for (size_t i = 0; i < nested; i++)
        if (side[i]->flags & BSDF_FLAG_TRANSMISSION)
            return node_fail(b, n, PBDR_ERROR_PARSE, "only BSDFs without transmission can be nested (as in Mitsuba)");
    x->twosided.front = side[0];
    x->twosided.back = side[nested - 1];
    x->flags = side[0]->flags | side[nested - 1]->flags;
    return PBDR_OK;
}

/* ---- blendbsdf, mask, bumpmap, normalmap, principled, principledthin ---- */

/* The nested BSDFs of a wrapper, in order: exactly `count` of them, built
 * under Mitsuba's traverse names (roles[i]). */
static pbdr_status nested_bsdfs(builder *b, xml_node *n, size_t count, const char *const *roles, const bsdf **out)
{
    size_t found = 0;
    for (size_t i = 0; i < n->child_count; i++) {
        if (strcmp(n->children[i].node->tag, "bsdf") != 0)
            continue;
        if (found == count)
            break;
        pbdr_status st = build_bsdf(b, n->children[i].node, roles[found], &out[found]);
        if (st != PBDR_OK)
            return st;
        found++;
    }
    size_t all = 0;
    for (size_t i = 0; i < n->child_count; i++)
        all += strcmp(n->children[i].node->tag, "bsdf") == 0;
    if (all != count) {
        char what[64];
        snprintf(what, sizeof what, "takes exactly %zu nested BSDF%s (found %zu)", count, count > 1 ? "s" : "", all);
        return node_fail(b, n, PBDR_ERROR_PARSE, what);
    }
    return PBDR_OK;
}

/* Mitsuba's `blendbsdf`: `weight` (required) and two nested BSDFs. Mixing
 * two BSDFs with Dirac lobes needs both to say where their lobes go. */
static pbdr_status build_blend(builder *b, xml_node *n, xml_query *q, bsdf *x)
{
    static const char *const roles[] = {"bsdf_0", "bsdf_1"};
    if (!param_given(q, "weight"))
        return xml_query_fail(q, PBDR_ERROR_PARSE, "the parameter 'weight' is required");
    if (float_param(b, q, "weight", 0.5f, 0.f, 1.f, &x->blend.weight) != PBDR_OK)
        return q->status;
    pbdr_status st = nested_bsdfs(b, n, 2, roles, x->blend.child);
    if (st != PBDR_OK)
        return st;
    const bsdf *c0 = x->blend.child[0], *c1 = x->blend.child[1];
    if ((c0->flags & c1->flags & BSDF_FLAG_DIRAC) && (!bsdf_has_pdf_delta(c0) || !bsdf_has_pdf_delta(c1)))
        return node_fail(b, n, PBDR_ERROR_UNSUPPORTED,
                         "cannot mix two BSDFs with Dirac lobes when one cannot report their probabilities "
                         "(bsdf_pdf_delta)");
    x->flags = c0->flags | c1->flags;
    return PBDR_OK;
}

/* Mitsuba's `mask`: `opacity` (default 0.5) and one nested BSDF; the rest
 * is a null pass-through. */
static pbdr_status build_mask(builder *b, xml_node *n, xml_query *q, bsdf *x)
{
    static const char *const roles[] = {"nested_bsdf"};
    if (float_param(b, q, "opacity", 0.5f, 0.f, 1.f, &x->mask.opacity) != PBDR_OK)
        return q->status;
    pbdr_status st = nested_bsdfs(b, n, 1, roles, &x->mask.nested);
    if (st != PBDR_OK)
        return st;
    x->flags = x->mask.nested->flags | BSDF_FLAG_NULL | BSDF_FLAG_TRANSMISSION;
    return PBDR_OK;
}

/* Mitsuba's `bumpmap` (one nested texture of any name, the height field;
 * `scale`) and `normalmap` (the texture `normalmap`), each with one nested
 * BSDF, `flip_invalid_normals` and `use_shadowing_function`. */
static pbdr_status build_perturb(builder *b, xml_node *n, xml_query *q, bsdf *x)
{
    static const char *const roles[] = {"nested_bsdf"};
    static const char no_map_grad[] = "the derivative of a bump or normal map over a BSDF with Dirac or null lobes "
                                      "(whose directions the map turns) is not implemented";
    pbdr_status st = nested_bsdfs(b, n, 1, roles, &x->perturb.nested);
    if (st != PBDR_OK)
        return st;
    x->flags = x->perturb.nested->flags;
    const char *no_grad = x->flags & (BSDF_FLAG_DIRAC | BSDF_FLAG_NULL) ? no_map_grad : NULL;
    x->perturb.flip_invalid_normals = xml_bool(q, "flip_invalid_normals", 1);
    x->perturb.shadowing = xml_bool(q, "use_shadowing_function", 1);
    if (x->type == BSDF_NORMALMAP) {
        if (!param_given(q, "normalmap"))
            return xml_query_fail(q, PBDR_ERROR_PARSE, "the parameter 'normalmap' is required");
        texture_param(b, q, "normalmap", 3, v3(0.5f, 0.5f, 1.f), 0.f, 1.f, no_grad, &x->perturb.map);
        return q->status;
    }
    x->perturb.scale = (float)xml_float(q, "scale", 1.0);
    if (q->status == PBDR_OK && !isfinite(x->perturb.scale))
        return xml_query_fail(q, PBDR_ERROR_PARSE, "'scale' must be finite");
    xml_child *tex = NULL;
    for (size_t i = 0; i < n->child_count; i++) {
        xml_child *c = &n->children[i];
        if (strcmp(c->node->tag, "texture") != 0)
            continue;
        if (tex)
            return pbdr_fail(b->ctx, PBDR_ERROR_PARSE, "%s:%d: bsdf 'bumpmap' takes one nested texture", n->file,
                             c->line);
        tex = c;
    }
    if (!tex)
        return node_fail(b, n, PBDR_ERROR_PARSE, "needs a nested texture (the height field)");
    if (q->status == PBDR_OK)
        texture_param_node(b, q, tex, "nested_texture", 1, -INFINITY, INFINITY, no_grad, &x->perturb.map);
    if (q->status == PBDR_OK && x->perturb.map->kind != TEXTURE_BITMAP && x->perturb.map->kind != TEXTURE_CONSTANT)
        return xml_query_fail(q, PBDR_ERROR_UNSUPPORTED, "line %d: the height field must be a bitmap (Mitsuba "
                              "differentiates only those over uv)", tex->line);
    return q->status;
}

/* A plain number of Mitsuba's principled (`eta`, `specular`): registered
 * like a texture constant, but a nested texture is refused as by Mitsuba. */
static pbdr_status principled_number(builder *b, xml_query *q, const char *name, float def, float lo, float hi,
                                     const char *no_grad, const texture **out)
{
    if (param_given(q, name) && !xml_has(q, name))
        return xml_query_fail(q, PBDR_ERROR_PARSE, "'%s' must be a number, not a texture", name);
    return texture_param(b, q, name, 1, v3s(def), lo, hi, no_grad, out);
}

/* Mitsuba's get_flag: the parameter is given, and not as the number 0. */
static int principled_flag(xml_query *q, const char *name)
{
    if (!param_given(q, name))
        return 0;
    return !xml_has(q, name) || xml_float(q, name, 0.0) != 0.0;
}

static pbdr_status sampling_rate(xml_query *q, const char *name, float *out)
{
    *out = (float)xml_float(q, name, 1.0);
    if (q->status == PBDR_OK && !(*out >= 0.f && isfinite(*out)))
        return xml_query_fail(q, PBDR_ERROR_PARSE, "'%s' must be a non-negative number", name);
    return q->status;
}

/* Mitsuba's `principled` and `principledthin`: every parameter a float or a
 * scalar texture in [0, 1] (base_color a colour, diff_trans in [0, 2]). */
static pbdr_status build_principled(builder *b, xml_query *q, bsdf *x)
{
    static const char no_eta_grad[] = "the derivative through the index of refraction (Fresnel terms and the "
                                      "refracted half vector) is not implemented";
    struct principled_params *p = &x->principled;
    int thin = x->type == BSDF_PRINCIPLEDTHIN;
    p->spec_trans_given = principled_flag(q, "spec_trans");
    color_param(b, q, "base_color", v3s(0.5f), 1.f, &p->base_color);
    float_param(b, q, "roughness", 0.5f, 0.f, 1.f, &p->roughness);
    float_param(b, q, "anisotropic", 0.f, 0.f, 1.f, &p->anisotropic);
    float_param(b, q, "spec_trans", 0.f, 0.f, 1.f, &p->spec_trans);
    float_param(b, q, "sheen", 0.f, 0.f, 1.f, &p->sheen);
    float_param(b, q, "sheen_tint", 0.f, 0.f, 1.f, &p->sheen_tint);
    float_param(b, q, "flatness", 0.f, 0.f, 1.f, &p->flatness);
    float_param(b, q, "spec_tint", 0.f, 0.f, 1.f, &p->spec_tint);
    if (q->status != PBDR_OK)
        return q->status;
    if (thin) {
        texture_param(b, q, "eta", 1, v3s(1.5f), 1e-3f, INFINITY, no_eta_grad, &p->eta);
        float_param(b, q, "diff_trans", 0.f, 0.f, 2.f, &p->diff_trans);
        sampling_rate(q, "specular_reflectance_sampling_rate", &p->srate_spec_refl);
        sampling_rate(q, "specular_transmittance_sampling_rate", &p->srate_spec_trans);
        sampling_rate(q, "diffuse_transmittance_sampling_rate", &p->srate_diff_trans);
        sampling_rate(q, "diffuse_reflectance_sampling_rate", &p->srate_diff_refl);
        x->flags = BSDF_FLAG_SMOOTH | BSDF_FLAG_TRANSMISSION;
        return q->status;
    }
    float_param(b, q, "metallic", 0.f, 0.f, 1.f, &p->metallic);
    float_param(b, q, "clearcoat", 0.f, 0.f, 1.f, &p->clearcoat);
    float_param(b, q, "clearcoat_gloss", 0.f, 0.f, 1.f, &p->clearcoat_gloss);
    if (q->status != PBDR_OK)
        return q->status;
    /* `eta` and `specular` say the same thing (eta = 2 / (1 - sqrt(0.08 specular)) - 1). */
    if (param_given(q, "eta") && param_given(q, "specular"))
        return xml_query_fail(q, PBDR_ERROR_PARSE, "give either 'eta' or 'specular', not both");
    if (param_given(q, "eta"))
        principled_number(b, q, "eta", 1.5f, 1e-3f, INFINITY, no_eta_grad, &p->eta);
    else
        principled_number(b, q, "specular", 0.5f, 0.f, 12.f, no_eta_grad, &p->specular);
    sampling_rate(q, "main_specular_sampling_rate", &p->srate_spec_refl);
    sampling_rate(q, "clearcoat_sampling_rate", &p->srate_clearcoat);
    sampling_rate(q, "diffuse_reflectance_sampling_rate", &p->srate_diff_refl);
    x->flags = BSDF_FLAG_SMOOTH | (p->spec_trans_given ? BSDF_FLAG_TRANSMISSION : 0u);
    return q->status;
}

/* ---------------------------- plastic family, rough and thin dielectrics */

static const char no_ior_grad[] = "the derivative with respect to an index of refraction is not implemented";

/* The relative IOR int_ior / ext_ior of a dielectric interface (ext_ior
 * defaults to air); Mitsuba refuses int_ior = ext_ior for some plugins. */
static float interface_eta(builder *b, xml_query *q, const char *int_default, int index_matched_ok)
{
    float int_ior = 1.f, ext_ior = 1.f;
    ior_param(b, q, "int_ior", int_default, &int_ior);
    ior_param(b, q, "ext_ior", "air", &ext_ior);
    if (q->status == PBDR_OK && !index_matched_ok && int_ior == ext_ior)
        xml_query_fail(q, PBDR_ERROR_PARSE, "'int_ior' and 'ext_ior' must differ (as in Mitsuba)");
    return int_ior / ext_ior;
}

/* A parameter the plugin takes as a number only: a nested texture is an error. */
static void refuse_texture(xml_query *q, const char *name, const char *why)
{
    for (size_t i = 0; i < q->node->child_count && q->status == PBDR_OK; i++) {
        xml_child *c = &q->node->children[i];
        if (c->name && strcmp(c->name, name) == 0 && strcmp(c->node->tag, "texture") == 0)
            xml_query_fail(q, PBDR_ERROR_UNSUPPORTED, "line %d: '%s' cannot be a texture (%s)", c->line, name, why);
    }
}

/* Mitsuba's `plastic`, `roughplastic` and `pplastic` (transport/bsdf_plastic.c). */
static void build_plastic(builder *b, xml_query *q, bsdf *x, bsdf_type type)
{
    x->type = type;
    x->flags = type == BSDF_PLASTIC ? BSDF_FLAG_SMOOTH | BSDF_FLAG_DIRAC : BSDF_FLAG_SMOOTH;
    color_param(b, q, "diffuse_reflectance", v3s(0.5f), 1.f, &x->plastic.diffuse_reflectance);
    color_param(b, q, "specular_reflectance", v3s(1.f), 1.f, &x->plastic.specular_reflectance);
    if (type == BSDF_PPLASTIC) {
        /* `eta` (a value or texture) or int_ior / ext_ior, as Mitsuba's pplastic. */
        float eta = 1.f;
        if (param_given(q, "eta") && (xml_has(q, "int_ior") || xml_has(q, "ext_ior")))
            xml_query_fail(q, PBDR_ERROR_PARSE, "give either 'eta' or 'int_ior'/'ext_ior', not both");
        else if (!param_given(q, "eta"))
            eta = interface_eta(b, q, "polypropylene", 0);
        if (q->status == PBDR_OK)
            texture_param(b, q, "eta", 1, v3s(eta), 1e-6f, INFINITY, no_ior_grad, &x->plastic.eta_tex);
        microfacet_param(b, q, 1, &x->plastic.rough);
    } else {
        x->plastic.eta = interface_eta(b, q, "polypropylene", type == BSDF_PLASTIC);
        x->plastic.nonlinear = xml_bool(q, "nonlinear", 0);
        if (type == BSDF_ROUGHPLASTIC) {
            if (param_given(q, "alpha_u") || param_given(q, "alpha_v"))
                xml_query_fail(q, PBDR_ERROR_UNSUPPORTED,
                               "roughplastic takes one isotropic 'alpha' (anisotropic roughness is not "
                               "supported, as in Mitsuba)");
            refuse_texture(q, "alpha", "roughplastic precomputes its interface tables for one roughness, as Mitsuba");
            if (q->status == PBDR_OK)
                microfacet_param(b, q, 0, &x->plastic.rough);
        }
    }
    x->plastic.weight_version = UINT64_MAX; /* nothing derived yet */
    for (int k = 0; k < 3; k++)
        x->plastic.tables[k].alpha = -1.f;
    if (q->status == PBDR_OK)
        q->status = bsdf_prepare(b->ctx, x);
}

/* Mitsuba's `roughdielectric` and `thindielectric` (transport/bsdf_dielectric.c). */
static void build_rough_dielectric(builder *b, xml_query *q, bsdf *x, bsdf_type type)
{
    x->type = type;
    x->flags = type == BSDF_ROUGHDIELECTRIC ? BSDF_FLAG_SMOOTH | BSDF_FLAG_TRANSMISSION
                                            : BSDF_FLAG_DIRAC | BSDF_FLAG_TRANSMISSION | BSDF_FLAG_NULL;
    color_param(b, q, "specular_reflectance", v3s(1.f), 1.f, &x->rough_dielectric.specular_reflectance);
    color_param(b, q, "specular_transmittance", v3s(1.f), 1.f, &x->rough_dielectric.specular_transmittance);
    x->rough_dielectric.eta = interface_eta(b, q, "bk7", type == BSDF_THINDIELECTRIC);
    if (type == BSDF_ROUGHDIELECTRIC)
        microfacet_param(b, q, 1, &x->rough_dielectric.rough);
}

/* Mitsuba's `hair` (transport/bsdf_hair.c): numbers for the roughnesses,
 * the scale tilt and the pigment concentrations, or the absorption sigma_a
 * (a colour or texture, times scale) instead of the pigments. Its keys are
 * Mitsuba's traverse names; the absorption is differentiable, the rest is
 * refused. */
static void build_hair(builder *b, xml_query *q, bsdf *x)
{
    static const char no_grad[] = "the derivative of the hair model with respect to its roughness, scale tilt and "
                                  "index of refraction is not implemented (its absorption is differentiable)";
    x->type = BSDF_HAIR;
    x->flags = BSDF_FLAG_SMOOTH | BSDF_FLAG_TRANSMISSION;
    x->hair.longitudinal_roughness = (float)xml_float(q, "longitudinal_roughness", 0.3);
    x->hair.azimuthal_roughness = (float)xml_float(q, "azimuthal_roughness", 0.3);
    x->hair.scale_tilt = (float)xml_float(q, "scale_tilt", 2.0);
    float int_ior = 1.55f, ext_ior = 1.000277f;
    ior_param(b, q, "int_ior", "amber", &int_ior);
    ior_param(b, q, "ext_ior", "air", &ext_ior);
    x->hair.eta = int_ior / ext_ior;
    int pigments = xml_has(q, "eumelanin") || xml_has(q, "pheomelanin");
    x->hair.eumelanin = (float)xml_float(q, "eumelanin", 1.3);
    x->hair.pheomelanin = (float)xml_float(q, "pheomelanin", 0.2);
    x->hair.scale = (float)xml_float(q, "scale", 1.0); /* read with pigments too (it only scales sigma_a), as Mitsuba */
    if (q->status != PBDR_OK)
        return;
    const float rough[2] = {x->hair.longitudinal_roughness, x->hair.azimuthal_roughness};
    for (int i = 0; i < 2; i++)
        if (!(rough[i] >= 0.f && rough[i] <= 1.f)) {
            xml_query_fail(q, PBDR_ERROR_PARSE, "'%s' must lie in [0, 1] (as in Mitsuba)",
                           i ? "azimuthal_roughness" : "longitudinal_roughness");
            return;
        }
    if (int_ior == ext_ior) {
        xml_query_fail(q, PBDR_ERROR_PARSE, "'int_ior' and 'ext_ior' must differ (as in Mitsuba)");
        return;
    }
    if (!(fabsf(x->hair.scale_tilt) <= 90.f)) {
        xml_query_fail(q, PBDR_ERROR_PARSE, "'scale_tilt' must lie in [-90, 90] degrees");
        return;
    }
    if (param_given(q, "sigma_a") && pigments) {
        xml_query_fail(q, PBDR_ERROR_PARSE, "give either the pigments (eumelanin, pheomelanin) or the absorption "
                                            "'sigma_a', not both (as in Mitsuba)");
        return;
    }
    if (!(x->hair.eumelanin >= 0.f && x->hair.pheomelanin >= 0.f && x->hair.scale >= 0.f)) {
        xml_query_fail(q, PBDR_ERROR_PARSE, "'eumelanin', 'pheomelanin' and 'scale' must be non-negative");
        return;
    }
    uint64_t *v = &x->hair.version;
    static const struct { const char *name; size_t offset; float lo, hi; } fixed[] = {
        {"longitudinal_roughness", offsetof(bsdf, hair.longitudinal_roughness), 0.f, 1.f},
        {"azimuthal_roughness", offsetof(bsdf, hair.azimuthal_roughness), 0.f, 1.f},
        {"scale_tilt", offsetof(bsdf, hair.scale_tilt), -90.f, 90.f},
        {"eta", offsetof(bsdf, hair.eta), 1e-3f, INFINITY},
    };
    for (size_t i = 0; i < sizeof fixed / sizeof fixed[0] && q->status == PBDR_OK; i++) {
        q->status = add_param(b, fixed[i].name, PBDR_PARAM_FLOAT, (float *)((char *)x + fixed[i].offset), 1, NULL, v,
                              fixed[i].lo, fixed[i].hi, x, NULL);
        refuse_grad_of_last_param(b, no_grad);
    }
    if (q->status != PBDR_OK)
        return;
    if (param_given(q, "sigma_a")) {
        color_param(b, q, "sigma_a", v3s(0.f), INFINITY, &x->hair.sigma_a);
        if (q->status == PBDR_OK)
            q->status = add_param(b, "scale", PBDR_PARAM_FLOAT, &x->hair.scale, 1, NULL, v, 0.f, INFINITY, x,
                                  &x->hair.grad_scale);
    } else {
        q->status = add_param(b, "eumelanin", PBDR_PARAM_FLOAT, &x->hair.eumelanin, 1, NULL, v, 0.f, INFINITY, x,
                              &x->hair.grad_eumelanin);
        if (q->status == PBDR_OK)
            q->status = add_param(b, "pheomelanin", PBDR_PARAM_FLOAT, &x->hair.pheomelanin, 1, NULL, v, 0.f, INFINITY, x,
                                  &x->hair.grad_pheomelanin);
    }
    x->hair.prepared_version = UINT64_MAX;
    if (q->status == PBDR_OK)
        q->status = bsdf_prepare(b->ctx, x);
}

static pbdr_status build_bsdf_plugin(builder *b, xml_node *n, bsdf **out)
{
    pbdr_status st = add_bsdf(b, out);
    if (st != PBDR_OK)
        return st;
    bsdf *x = *out;
    xml_query q = xml_query_begin(b->ctx, b->doc, n);
    const char *type = n->type ? n->type : "";
    static const char *const no_children[] = {NULL};
    static const char *const bsdf_children[] = {"bsdf", NULL};
    const char *const *children = no_children;
    if (strcmp(type, "diffuse") == 0) {
        x->type = BSDF_DIFFUSE;
        x->flags = BSDF_FLAG_SMOOTH;
        color_param(b, &q, "reflectance", v3s(0.5f), 1.f, &x->diffuse.reflectance);
    } else if (strcmp(type, "null") == 0) {
        x->type = BSDF_NULL;
        x->flags = BSDF_FLAG_NULL | BSDF_FLAG_TRANSMISSION;
    } else if (strcmp(type, "conductor") == 0) {
        x->type = BSDF_CONDUCTOR;
        x->flags = BSDF_FLAG_DIRAC;
        build_conductor(b, &q, x, 0);
    } else if (strcmp(type, "roughconductor") == 0) {
        x->type = BSDF_ROUGHCONDUCTOR;
        x->flags = BSDF_FLAG_SMOOTH;
        build_conductor(b, &q, x, 1);
    } else if (strcmp(type, "dielectric") == 0) {
        float int_ior = 1.5046f, ext_ior = 1.000277f;
        x->type = BSDF_DIELECTRIC;
        x->flags = BSDF_FLAG_DIRAC | BSDF_FLAG_TRANSMISSION;
        ior_param(b, &q, "int_ior", "bk7", &int_ior);
        ior_param(b, &q, "ext_ior", "air", &ext_ior);
        x->dielectric.eta = int_ior / ext_ior;
        color_param(b, &q, "specular_reflectance", v3s(1.f), 1.f, &x->dielectric.specular_reflectance);
        color_param(b, &q, "specular_transmittance", v3s(1.f), 1.f, &x->dielectric.specular_transmittance);
        if (q.status == PBDR_OK && fabsf(x->dielectric.eta - 1.f) < 1e-6f) {
            /* index-matched: Mitsuba treats this as a null boundary too */
            x->type = BSDF_NULL;
            x->flags = BSDF_FLAG_NULL | BSDF_FLAG_TRANSMISSION;
        }
    } else if (strcmp(type, "twosided") == 0) {
        x->type = BSDF_TWOSIDED;
        children = bsdf_children;
        if ((st = build_twosided(b, n, x)) != PBDR_OK)
            return st;
    } else if (strcmp(type, "blendbsdf") == 0 || strcmp(type, "mask") == 0) {
        x->type = type[0] == 'b' ? BSDF_BLEND : BSDF_MASK;
        children = bsdf_children;
        if ((st = (x->type == BSDF_BLEND ? build_blend : build_mask)(b, n, &q, x)) != PBDR_OK)
            return st;
    } else if (strcmp(type, "bumpmap") == 0 || strcmp(type, "normalmap") == 0) {
        static const char *const bump_children[] = {"bsdf", "texture", NULL};
        x->type = type[0] == 'b' ? BSDF_BUMPMAP : BSDF_NORMALMAP;
        children = x->type == BSDF_BUMPMAP ? bump_children : bsdf_children;
        if ((st = build_perturb(b, n, &q, x)) != PBDR_OK)
            return st;
    } else if (strcmp(type, "principled") == 0 || strcmp(type, "principledthin") == 0) {
        x->type = strcmp(type, "principled") == 0 ? BSDF_PRINCIPLED : BSDF_PRINCIPLEDTHIN;
        if ((st = build_principled(b, &q, x)) != PBDR_OK)
            return st;
    } else if (strcmp(type, "plastic") == 0) {
        build_plastic(b, &q, x, BSDF_PLASTIC);
    } else if (strcmp(type, "roughplastic") == 0) {
        build_plastic(b, &q, x, BSDF_ROUGHPLASTIC);
    } else if (strcmp(type, "pplastic") == 0) {
        build_plastic(b, &q, x, BSDF_PPLASTIC);
    } else if (strcmp(type, "roughdielectric") == 0) {
        build_rough_dielectric(b, &q, x, BSDF_ROUGHDIELECTRIC);
    } else if (strcmp(type, "thindielectric") == 0) {
        build_rough_dielectric(b, &q, x, BSDF_THINDIELECTRIC);
    } else if (strcmp(type, "hair") == 0) {
        build_hair(b, &q, x);
    } else {
        return node_fail(b, n, PBDR_ERROR_UNSUPPORTED,
                         "unsupported BSDF type (supported: diffuse, null, conductor, roughconductor, "
                         "dielectric, twosided, blendbsdf, mask, bumpmap, normalmap, principled, principledthin, "
                         "plastic, roughplastic, pplastic, roughdielectric, thindielectric, hair)");
    }
    st = xml_query_end(&q);
    if (st == PBDR_OK)
        st = check_children(b, n, children);
    return st;
}

pbdr_status build_bsdf(builder *b, xml_node *n, const char *role, const bsdf **out)
{
    char saved[512];
    key_push(b, n, role, saved);
    if (n->object) {
        *out = n->object;
        return key_pop(b, n, role, saved);
    }
    bsdf *x;
    pbdr_status st = build_bsdf_plugin(b, n, &x);
    if (st != PBDR_OK)
        return st;
    n->object = x;
    n->used = 1;
    *out = x;
    return key_pop(b, n, role, saved);
}

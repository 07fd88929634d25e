/* Loading BSDF plugins. */
#include <math.h>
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
    static const char no_fresnel_grad[] = "the derivative of the conductor Fresnel term is not implemented";
    const char *material = xml_string(q, "material", "none");
    vec3 eta = v3s(0.f), k = v3s(1.f);
    if (q->status == PBDR_OK && !bsdf_lookup_conductor(material, &eta, &k))
        return xml_query_fail(q, PBDR_ERROR_UNSUPPORTED, "unknown conductor material '%s'", material);
    texture_param(b, q, "eta", 3, eta, -INFINITY, INFINITY, no_fresnel_grad, &x->conductor.eta);
    texture_param(b, q, "k", 3, k, -INFINITY, INFINITY, no_fresnel_grad, &x->conductor.k);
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
        x->flags = BSDF_FLAG_DIRAC | BSDF_FLAG_TRANSMISSION;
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
        if (q.status == PBDR_OK && fabsf(x->dielectric.eta - 1.f) < 1e-6f)
            x->type = BSDF_NULL; /* index-matched: Mitsuba treats this as a null boundary too */
    } else if (strcmp(type, "twosided") == 0) {
        x->type = BSDF_TWOSIDED;
        children = bsdf_children;
        if ((st = build_twosided(b, n, x)) != PBDR_OK)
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
    } else {
        return node_fail(b, n, PBDR_ERROR_UNSUPPORTED,
                         "unsupported BSDF type (supported: diffuse, null, conductor, roughconductor, "
                         "dielectric, twosided, plastic, roughplastic, pplastic, roughdielectric, "
                         "thindielectric)");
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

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

pbdr_status build_bsdf(builder *b, xml_node *n, const char *role, const bsdf **out);

static pbdr_status build_conductor(builder *b, xml_query *q, bsdf *x, int rough)
{
    const char *material = xml_string(q, "material", "none");
    vec3 eta = v3s(0.f), k = v3s(1.f);
    if (q->status == PBDR_OK && !bsdf_lookup_conductor(material, &eta, &k))
        return xml_query_fail(q, PBDR_ERROR_UNSUPPORTED, "unknown conductor material '%s'", material);
    if (xml_has(q, "eta") || xml_has(q, "k")) {
        double de[3] = {eta.x, eta.y, eta.z}, dk[3] = {k.x, k.y, k.z}, ve[3], vk[3];
        xml_color(q, "eta", de, ve);
        xml_color(q, "k", dk, vk);
        eta = to_vec3(ve);
        k = to_vec3(vk);
    }
    x->eta = eta;
    x->k = k;
    pbdr_status st = color_param(b, q, "specular_reflectance", v3s(1.f), 1.f, &x->specular_reflectance);
    if (st != PBDR_OK || !rough)
        return st;
    static const char *const dists[] = {"beckmann", "ggx", NULL};
    x->distribution = xml_enum(q, "distribution", dists, "beckmann") == 1 ? MICROFACET_GGX : MICROFACET_BECKMANN;
    x->sample_visible = xml_bool(q, "sample_visible", 1);
    if (xml_has(q, "alpha")) {
        x->alpha_u = x->alpha_v = (float)xml_float(q, "alpha", 0.1);
        if (xml_has(q, "alpha_u") || xml_has(q, "alpha_v"))
            return xml_query_fail(q, PBDR_ERROR_PARSE, "give either 'alpha' or 'alpha_u'/'alpha_v', not both");
    } else if (xml_has(q, "alpha_u") || xml_has(q, "alpha_v")) {
        if (!xml_has(q, "alpha_u") || !xml_has(q, "alpha_v"))
            return xml_query_fail(q, PBDR_ERROR_PARSE, "'alpha_u' and 'alpha_v' go together");
        x->alpha_u = (float)xml_float(q, "alpha_u", 0.1);
        x->alpha_v = (float)xml_float(q, "alpha_v", 0.1);
    } else {
        x->alpha_u = x->alpha_v = 0.1f;
    }
    if (q->status == PBDR_OK && !(x->alpha_u > 0.f && x->alpha_v > 0.f && x->alpha_u <= 4.f && x->alpha_v <= 4.f))
        return xml_query_fail(q, PBDR_ERROR_PARSE, "roughness must lie in (0, 4]");
    return q->status;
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
        color_param(b, &q, "reflectance", v3s(0.5f), 1.f, &x->reflectance);
    } else if (strcmp(type, "null") == 0) {
        x->type = BSDF_NULL;
    } else if (strcmp(type, "conductor") == 0) {
        x->type = BSDF_CONDUCTOR;
        build_conductor(b, &q, x, 0);
    } else if (strcmp(type, "roughconductor") == 0) {
        x->type = BSDF_ROUGHCONDUCTOR;
        build_conductor(b, &q, x, 1);
    } else if (strcmp(type, "dielectric") == 0) {
        float int_ior = 1.5046f, ext_ior = 1.000277f;
        x->type = BSDF_DIELECTRIC;
        ior_param(b, &q, "int_ior", "bk7", &int_ior);
        ior_param(b, &q, "ext_ior", "air", &ext_ior);
        x->eta_rel = int_ior / ext_ior;
        color_param(b, &q, "specular_reflectance", v3s(1.f), 1.f, &x->specular_reflectance);
        color_param(b, &q, "specular_transmittance", v3s(1.f), 1.f, &x->specular_transmittance);
        if (q.status == PBDR_OK && fabsf(x->eta_rel - 1.f) < 1e-6f)
            x->type = BSDF_NULL; /* index-matched: Mitsuba treats this as a null boundary too */
    } else if (strcmp(type, "twosided") == 0) {
        children = bsdf_children;
        const bsdf *inner = NULL;
        size_t nested = 0;
        for (size_t i = 0; i < n->child_count; i++)
            if (strcmp(n->children[i].node->tag, "bsdf") == 0) {
                nested++;
                if (!inner && (st = build_bsdf(b, n->children[i].node, "brdf_0", &inner)) != PBDR_OK)
                    return st;
            }
        if (nested != 1)
            return node_fail(b, n, nested ? PBDR_ERROR_UNSUPPORTED : PBDR_ERROR_PARSE,
                             nested ? "two different BSDFs for the two sides are not supported"
                                    : "needs one nested BSDF");
        if (inner->twosided)
            return node_fail(b, n, PBDR_ERROR_PARSE, "nested twosided BSDFs");
        *x = *inner;
        x->twosided = 1;
    } else {
        return node_fail(b, n, PBDR_ERROR_UNSUPPORTED,
                         "unsupported BSDF type (supported: diffuse, null, conductor, roughconductor, "
                         "dielectric, twosided)");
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

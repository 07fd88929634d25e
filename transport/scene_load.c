/* Builds a pbdr_scene from a parsed Mitsuba 3 XML document: one function per
 * plugin, each reading exactly the parameters Mitsuba 3 gives that plugin (with
 * its defaults) through an xml_query, so that anything else is reported. */
#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "core/fileio.h"
#include "core/mesh_io.h"
#include "core/xml.h"
#include "media/grid_io.h"
#include "edges.h"
#include "scene.h"

typedef struct builder {
    pbdr_context *ctx;
    xml_document *doc;
    pbdr_scene *sc;
    size_t shape_cap, bsdf_cap, texture_cap, emitter_cap, sensor_cap, medium_cap;
    bsdf *default_bsdf;
    char key[512];      /* parameter key of the object being built (Mitsuba traverse path) */
    size_t unnamed;     /* counter for objects without id or parent */
} builder;

/* An object's parameter key: its id, else the parent's key and the object's
 * role in it (Mitsuba's traverse() path, e.g. "floor.bsdf"). */
static void object_key(builder *b, const xml_node *n, const char *role, char *out, size_t size)
{
    if (n->id)
        snprintf(out, size, "%s", n->id);
    else if (role && b->key[0])
        snprintf(out, size, "%s.%s", b->key, role);
    else
        snprintf(out, size, "%s_%zu", n->type ? n->type : n->tag, b->unnamed++);
}

/* Registers a parameter under "<current key>.<suffix>"; an object with its own
 * id reached through a parent also answers to the parent's path
 * (e.g. volume_bounds.interior_medium.sigma_t.data for <medium id="smoke">). */
static pbdr_status add_param(builder *b, const char *suffix, param_kind kind, float *data, size_t size,
                             const int shape[3], uint64_t *version, float lo, float hi, void *owner,
                             float **grad_slot)
{
    char name[768];
    snprintf(name, sizeof name, "%s.%s", b->key, suffix);
    return params_add(b->ctx, &b->sc->params, name, kind, data, size, shape, version, lo, hi, owner, grad_slot,
                      NULL);
}

static pbdr_status add_path_aliases(builder *b, const char *id, const char *path)
{
    size_t n = strlen(id);
    for (size_t i = 0; i < b->sc->params.count; i++) {
        param *p = &b->sc->params.items[i];
        if (strncmp(p->name, id, n) == 0 && p->name[n] == '.') {
            char alias[1024];
            snprintf(alias, sizeof alias, "%s%s", path, p->name + n);
            if (!params_find(&b->sc->params, alias)) {
                pbdr_status st = param_add_alias(b->ctx, p, alias);
                if (st != PBDR_OK)
                    return st;
            }
        }
    }
    return PBDR_OK;
}

/* Enters an object: sets the builder's key, remembering the parent's. */
static void key_push(builder *b, const xml_node *n, const char *role, char *saved)
{
    memcpy(saved, b->key, sizeof b->key);
    char k[512];
    object_key(b, n, role, k, sizeof k);
    memcpy(b->key, k, sizeof b->key);
}

/* Leaves it; an object with an id nested under a parent gets path aliases. */
static pbdr_status key_pop(builder *b, const xml_node *n, const char *role, const char *saved)
{
    pbdr_status st = PBDR_OK;
    if (n->id && role && saved[0]) {
        char path[768];
        snprintf(path, sizeof path, "%s.%s", saved, role);
        st = add_path_aliases(b, n->id, path);
    }
    memcpy(b->key, saved, sizeof b->key);
    return st;
}

#define GROW(arr, count, cap)                                                      \
    do {                                                                           \
        if ((count) == (cap)) {                                                    \
            size_t ncap_ = (cap) ? 2 * (cap) : 8;                                  \
            void *p_ = realloc((arr), ncap_ * sizeof *(arr));                      \
            if (!p_)                                                               \
                return pbdr_fail(b->ctx, PBDR_ERROR_OUT_OF_MEMORY, "out of memory"); \
            (arr) = p_;                                                            \
            (cap) = ncap_;                                                         \
        }                                                                          \
    } while (0)

static vec3 to_vec3(const double v[3]) { return v3((float)v[0], (float)v[1], (float)v[2]); }
static mat4 to_mat4(const double m[16])
{
    mat4 r;
    memcpy(r.m, m, sizeof r.m);
    return r;
}

static pbdr_status node_fail(builder *b, const xml_node *n, pbdr_status st, const char *what)
{
    return pbdr_fail(b->ctx, st, "%s:%d: %s '%s': %s", n->file, n->line, n->tag, n->type ? n->type : "", what);
}

/* ---------------------------------------------------------------- textures */

static pbdr_status add_texture(builder *b, texture **out)
{
    pbdr_scene *sc = b->sc;
    GROW(sc->textures, sc->texture_count, b->texture_cap);
    texture *t = calloc(1, sizeof *t);
    if (!t)
        return pbdr_fail(b->ctx, PBDR_ERROR_OUT_OF_MEMORY, "out of memory");
    t->uv_transform[0] = t->uv_transform[4] = 1.f;
    sc->textures[sc->texture_count++] = t;
    *out = t;
    return PBDR_OK;
}

static pbdr_status constant_texture(builder *b, vec3 value, const texture **out)
{
    texture *t;
    pbdr_status st = add_texture(b, &t);
    if (st != PBDR_OK)
        return st;
    t->kind = TEXTURE_CONSTANT;
    t->value = value;
    *out = t;
    return PBDR_OK;
}

static pbdr_status build_bitmap(builder *b, xml_node *n, const texture **out)
{
    xml_query q = xml_query_begin(b->ctx, b->doc, n);
    const char *filename = xml_string(&q, "filename", NULL);
    static const char *const filters[] = {"bilinear", "nearest", NULL};
    static const char *const wraps[] = {"repeat", "mirror", "clamp", NULL};
    int filter = xml_enum(&q, "filter_type", filters, "bilinear");
    int wrap = xml_enum(&q, "wrap_mode", wraps, "repeat");
    int raw = xml_bool(&q, "raw", 0);
    double uvm[16];
    xml_transform(&q, "to_uv", uvm);
    if (xml_has(&q, "format"))
        xml_string(&q, "format", "variant");
    if (q.status == PBDR_OK && !filename)
        xml_query_fail(&q, PBDR_ERROR_PARSE, "the parameter 'filename' is required");
    pbdr_status st = xml_query_end(&q);
    if (st != PBDR_OK)
        return st;
    char *path = xml_resolve_path(b->doc, filename);
    image img;
    st = image_read(b->ctx, path, &img);
    if (st == PBDR_OK && (st = image_check_finite(b->ctx, path, &img)) != PBDR_OK)
        image_free(&img);
    free(path);
    if (st != PBDR_OK) {
        pbdr_error_prefix(b->ctx, "%s:%d: texture 'bitmap'", n->file, n->line);
        return st;
    }
    texture *t;
    if ((st = add_texture(b, &t)) != PBDR_OK) {
        image_free(&img);
        return st;
    }
    t->kind = TEXTURE_BITMAP;
    t->width = img.width;
    t->height = img.height;
    t->filter = filter == 1 ? TEXTURE_NEAREST : TEXTURE_BILINEAR;
    t->wrap = wrap == 1 ? TEXTURE_MIRROR : (wrap == 2 ? TEXTURE_CLAMP : TEXTURE_REPEAT);
    t->uv_transform[0] = (float)uvm[0], t->uv_transform[1] = (float)uvm[1], t->uv_transform[2] = (float)uvm[3];
    t->uv_transform[3] = (float)uvm[4], t->uv_transform[4] = (float)uvm[5], t->uv_transform[5] = (float)uvm[7];
    size_t npix = (size_t)img.width * img.height;
    t->texels = malloc(3 * npix * sizeof(float));
    if (!t->texels) {
        image_free(&img);
        return pbdr_fail(b->ctx, PBDR_ERROR_OUT_OF_MEMORY, "%s:%d: texture: out of memory", n->file, n->line);
    }
    /* Mitsuba converts sRGB-encoded images to linear unless raw is set; a
     * gray image is broadcast, alpha is dropped. */
    int c = img.channels;
    for (size_t i = 0; i < npix; i++)
        for (int k = 0; k < 3; k++) {
            float v = img.data[i * c + (c >= 3 ? k : 0)];
            if (img.srgb_encoded && !raw)
                v = srgb_to_linear(v);
            t->texels[3 * i + k] = v;
        }
    b->sc->memory_bytes += 3 * npix * sizeof(float);
    image_free(&img);
    *out = t;
    return PBDR_OK;
}

static pbdr_status build_texture(builder *b, xml_node *n, const texture **out)
{
    if (n->object) {
        *out = n->object;
        return PBDR_OK;
    }
    pbdr_status st;
    if (n->type && strcmp(n->type, "bitmap") == 0)
        st = build_bitmap(b, n, out);
    else
        return node_fail(b, n, PBDR_ERROR_UNSUPPORTED, "unsupported texture type (supported: bitmap)");
    if (st == PBDR_OK) {
        n->object = (void *)*out;
        n->used = 1;
    }
    return st;
}

/* A colour parameter that may be given as rgb / spectrum / float or as a
 * nested (or referenced) texture with that name. */
/* Values of a colour parameter must lie in [0, hi] (reflectances: 1). */
static pbdr_status color_param(builder *b, xml_query *q, const char *name, vec3 def, float hi, const texture **out)
{
    for (size_t i = 0; i < q->node->child_count; i++) {
        xml_child *c = &q->node->children[i];
        if (c->name && strcmp(c->name, name) == 0) {
            if (strcmp(c->node->tag, "texture") != 0)
                return xml_query_fail(q, PBDR_ERROR_PARSE, "line %d: '%s' must be a texture, not a %s",
                                      c->line, name, c->node->tag);
            int fresh = c->node->object == NULL;
            char saved[512];
            key_push(b, c->node, name, saved);
            pbdr_status st = build_texture(b, c->node, out);
            if (st == PBDR_OK && fresh) {
                texture *t = (texture *)*out;
                int shape[3] = {t->height, t->width, 3};
                st = add_param(b, "data", PARAM_TEXTURE, t->texels, 3 * (size_t)t->width * t->height, shape,
                               &t->version, 0.f, hi, t, &t->grad);
            }
            if (st == PBDR_OK)
                st = key_pop(b, c->node, name, saved);
            if (st != PBDR_OK)
                q->status = st;
            return st;
        }
    }
    double d[3] = {def.x, def.y, def.z}, v[3];
    xml_color(q, name, d, v);
    if (q->status != PBDR_OK)
        return q->status;
    for (int k = 0; k < 3; k++)
        if (v[k] < 0.0 || v[k] > hi)
            return xml_query_fail(q, PBDR_ERROR_PARSE, "'%s' must lie in [0, %g]", name, hi);
    pbdr_status st = constant_texture(b, to_vec3(v), out);
    if (st == PBDR_OK) {
        texture *t = (texture *)*out;
        char suffix[256];
        int shape[3] = {3, 0, 0};
        snprintf(suffix, sizeof suffix, "%s.value", name);
        st = add_param(b, suffix, PARAM_RGB, &t->value.x, 3, shape, &t->version, 0.f, hi, t, &t->grad);
    }
    return q->status = st;
}

/* Children other than named textures must be claimed by the plugin; this
 * reports the first one nobody wanted. */
static pbdr_status check_children(builder *b, xml_node *n, const char *const *allowed_tags)
{
    for (size_t i = 0; i < n->child_count; i++) {
        xml_child *c = &n->children[i];
        int ok = 0;
        for (const char *const *t = allowed_tags; t && *t; t++)
            if (strcmp(c->node->tag, *t) == 0)
                ok = 1;
        if (c->name && strcmp(c->node->tag, "texture") == 0)
            ok = 1;
        if (!ok)
            return pbdr_fail(b->ctx, PBDR_ERROR_UNSUPPORTED, "%s:%d: %s '%s' does not take a nested %s%s%s%s",
                             n->file, c->line, n->tag, n->type ? n->type : "", c->node->tag,
                             c->name ? " named '" : "", c->name ? c->name : "", c->name ? "'" : "");
    }
    return PBDR_OK;
}

/* ------------------------------------------------------------------- BSDFs */

static pbdr_status add_bsdf(builder *b, bsdf **out)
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

static pbdr_status build_bsdf(builder *b, xml_node *n, const char *role, const bsdf **out);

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

static pbdr_status build_bsdf(builder *b, xml_node *n, const char *role, const bsdf **out)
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

/* ---------------------------------------------------------------- emitters */

static pbdr_status add_emitter(builder *b, xml_node *n, emitter **out)
{
    pbdr_scene *sc = b->sc;
    GROW(sc->emitters, sc->emitter_count, b->emitter_cap);
    emitter *e = calloc(1, sizeof *e);
    if (!e)
        return pbdr_fail(b->ctx, PBDR_ERROR_OUT_OF_MEMORY, "out of memory");
    e->id = n->id ? strdup(n->id) : NULL;
    e->to_world = e->to_local = mat4_identity();
    sc->emitters[sc->emitter_count++] = e;
    *out = e;
    return PBDR_OK;
}

static pbdr_status build_envmap(builder *b, xml_query *q, emitter *e)
{
    const char *filename = xml_string(q, "filename", NULL);
    float scale = (float)xml_float(q, "scale", 1.0);
    if (q->status == PBDR_OK && !(scale >= 0.f))
        return xml_query_fail(q, PBDR_ERROR_PARSE, "'scale' must not be negative");
    xml_bool(q, "mis_compensation", 0); /* changes the sampling density only */
    double m[16];
    xml_transform(q, "to_world", m);
    if (q->status == PBDR_OK && !filename)
        return xml_query_fail(q, PBDR_ERROR_PARSE, "the parameter 'filename' is required");
    if (q->status != PBDR_OK)
        return q->status;
    e->to_world = to_mat4(m);
    if (!mat4_inverse(&e->to_world, &e->to_local))
        return xml_query_fail(q, PBDR_ERROR_PARSE, "'to_world' is singular");
    char *path = xml_resolve_path(b->doc, filename);
    image img;
    pbdr_status st = image_read(b->ctx, path, &img);
    if (st == PBDR_OK && (st = image_check_finite(b->ctx, path, &img)) != PBDR_OK)
        image_free(&img);
    free(path);
    if (st != PBDR_OK) {
        pbdr_error_prefix(b->ctx, "%s:%d: emitter 'envmap'", q->node->file, q->node->line);
        return q->status = st;
    }
    if (img.width < 2 || img.height < 3) {
        image_free(&img);
        return xml_query_fail(q, PBDR_ERROR_PARSE, "the environment map must be at least 2x3 pixels");
    }
    size_t npix = (size_t)img.width * img.height;
    e->env_width = img.width;
    e->env_height = img.height;
    e->env_texels = malloc(3 * npix * sizeof(float));
    if (!e->env_texels) {
        image_free(&img);
        return xml_query_fail(q, PBDR_ERROR_OUT_OF_MEMORY, "out of memory");
    }
    int c = img.channels;
    for (size_t i = 0; i < npix; i++)
        for (int k = 0; k < 3; k++) {
            float v = img.data[i * c + (c >= 3 ? k : 0)];
            if (img.srgb_encoded)
                v = srgb_to_linear(v);
            e->env_texels[3 * i + k] = fmaxf(v, 0.f);
        }
    image_free(&img);
    e->env_scale = scale;
    b->sc->memory_bytes += 3 * npix * sizeof(float);
    st = emitter_envmap_prepare(b->ctx, e);
    return q->status = st;
}

static pbdr_status set_environment(builder *b, xml_node *n, emitter *e)
{
    if (b->sc->environment)
        return node_fail(b, n, PBDR_ERROR_UNSUPPORTED, "only one environment emitter (constant or envmap) per scene");
    b->sc->environment = e;
    return PBDR_OK;
}

static pbdr_status build_emitter_plugin(builder *b, xml_node *n, shape *attached);

static pbdr_status build_emitter(builder *b, xml_node *n, shape *attached)
{
    char saved[512];
    key_push(b, n, attached ? "emitter" : NULL, saved);
    pbdr_status st = build_emitter_plugin(b, n, attached);
    if (st != PBDR_OK)
        return st;
    return key_pop(b, n, attached ? "emitter" : NULL, saved);
}

static pbdr_status build_emitter_plugin(builder *b, xml_node *n, shape *attached)
{
    emitter *e = NULL;
    pbdr_status st = add_emitter(b, n, &e);
    if (st != PBDR_OK)
        return st;
    n->object = e;
    n->used = 1;
    xml_query q = xml_query_begin(b->ctx, b->doc, n);
    const char *type = n->type ? n->type : "";
    double m[16], zero[3] = {0, 0, 0}, v[3];
    if (attached && strcmp(type, "area") != 0)
        return node_fail(b, n, PBDR_ERROR_PARSE, "only 'area' emitters can be attached to a shape");
    if (strcmp(type, "area") == 0) {
        if (!attached)
            return node_fail(b, n, PBDR_ERROR_PARSE, "an area emitter must be nested inside a shape");
        e->type = EMITTER_AREA;
        color_param(b, &q, "radiance", v3s(1.f), INFINITY, &e->radiance);
        e->shape = attached;
        attached->emitter = e;
    } else if (strcmp(type, "point") == 0) {
        e->type = EMITTER_POINT;
        double one[3] = {1, 1, 1};
        xml_color(&q, "intensity", one, v);
        e->intensity = to_vec3(v);
        add_param(b, "intensity.value", PARAM_RGB, &e->intensity.x, 3, NULL, &e->version, 0.f, INFINITY, e,
                  &e->grad_value);
        int has_tf = xml_transform(&q, "to_world", m);
        int has_pos = xml_vec3(&q, "position", zero, v);
        if (has_tf && has_pos)
            return xml_query_fail(&q, PBDR_ERROR_PARSE, "give either 'position' or 'to_world', not both");
        mat4 tf = to_mat4(m);
        e->position = has_pos ? to_vec3(v) : mat4_point(&tf, v3s(0.f));
    } else if (strcmp(type, "directional") == 0) {
        e->type = EMITTER_DIRECTIONAL;
        double one[3] = {1, 1, 1}, dz[3] = {0, 0, 1};
        xml_color(&q, "irradiance", one, v);
        e->irradiance = to_vec3(v);
        add_param(b, "irradiance.value", PARAM_RGB, &e->irradiance.x, 3, NULL, &e->version, 0.f, INFINITY, e,
                  &e->grad_value);
        int has_tf = xml_transform(&q, "to_world", m);
        int has_dir = xml_vec3(&q, "direction", dz, v);
        if (has_tf && has_dir)
            return xml_query_fail(&q, PBDR_ERROR_PARSE, "give either 'direction' or 'to_world', not both");
        mat4 tf = to_mat4(m);
        e->direction = vnormalize(has_dir ? to_vec3(v) : mat4_vector(&tf, v3(0, 0, 1)));
        if (q.status == PBDR_OK && !(vlen(e->direction) > 0.f))
            return xml_query_fail(&q, PBDR_ERROR_PARSE, "'direction' must not be zero");
    } else if (strcmp(type, "constant") == 0) {
        e->type = EMITTER_CONSTANT;
        double one[3] = {1, 1, 1};
        xml_color(&q, "radiance", one, v);
        e->constant_radiance = to_vec3(v);
        add_param(b, "radiance.value", PARAM_RGB, &e->constant_radiance.x, 3, NULL, &e->version, 0.f, INFINITY, e,
                  &e->grad_value);
        if (q.status == PBDR_OK)
            set_environment(b, n, e);
    } else if (strcmp(type, "envmap") == 0) {
        e->type = EMITTER_ENVMAP;
        if (build_envmap(b, &q, e) == PBDR_OK) {
            int shape[3] = {e->env_height, e->env_width, 3};
            add_param(b, "data", PARAM_TEXTURE, e->env_texels, 3 * (size_t)e->env_width * e->env_height, shape,
                      &e->version, 0.f, INFINITY, e, &e->grad_env);
            add_param(b, "scale", PARAM_FLOAT, &e->env_scale, 1, NULL, &e->version, 0.f, INFINITY, e, &e->grad_scale);
            set_environment(b, n, e);
        }
    } else {
        return node_fail(b, n, PBDR_ERROR_UNSUPPORTED,
                         "unsupported emitter type (supported: area, point, directional, constant, envmap)");
    }
    if (q.status != PBDR_OK)
        return q.status;
    if ((st = xml_query_end(&q)) != PBDR_OK)
        return st;
    return check_children(b, n, NULL);
}


/* ------------------------------------------------------------------ media */

static pbdr_status add_medium(builder *b, xml_node *n, medium **out)
{
    pbdr_scene *sc = b->sc;
    GROW(sc->media, sc->medium_count, b->medium_cap);
    medium *m = calloc(1, sizeof *m);
    if (!m)
        return pbdr_fail(b->ctx, PBDR_ERROR_OUT_OF_MEMORY, "out of memory");
    m->id = n->id ? strdup(n->id) : NULL;
    sc->media[sc->medium_count++] = m;
    *out = m;
    return PBDR_OK;
}

/* A `gridvolume` from a .vol or .vdb file, placed in the world: .vol grids
 * fill the unit cube of to_world (or the file's bounding box with
 * use_grid_bbox); .vdb grids keep their own index-to-world transform, with
 * to_world applied on top. */
static pbdr_status build_gridvolume(builder *b, xml_node *n, grid **out)
{
    xml_query q = xml_query_begin(b->ctx, b->doc, n);
    const char *filename = xml_string(&q, "filename", NULL);
    static const char *const filters[] = {"trilinear", "nearest", NULL};
    static const char *const wraps[] = {"clamp", "repeat", "mirror", NULL};
    int nearest = xml_enum(&q, "filter_type", filters, "trilinear") == 1;
    int has_wrap = xml_has(&q, "wrap_mode");
    int wrap = xml_enum(&q, "wrap_mode", wraps, "clamp");
    xml_bool(&q, "raw", 0); /* float grids are never colour-converted */
    int use_bbox = xml_bool(&q, "use_grid_bbox", 0);
    int has_name = xml_has(&q, "grid_name");
    const char *grid_name = xml_string(&q, "grid_name", "density");
    double m16[16];
    xml_transform(&q, "to_world", m16);
    if (q.status == PBDR_OK && !filename)
        xml_query_fail(&q, PBDR_ERROR_PARSE, "the parameter 'filename' is required");
    pbdr_status st = xml_query_end(&q);
    if (st != PBDR_OK)
        return st;
    char ext[16];
    path_extension(filename, ext, sizeof ext);
    int is_vdb = strcmp(ext, "vdb") == 0;
    if (is_vdb && (has_wrap || use_bbox))
        return node_fail(b, n, PBDR_ERROR_PARSE, "wrap_mode and use_grid_bbox apply to .vol grids, not .vdb");
    if (!is_vdb && has_name)
        return node_fail(b, n, PBDR_ERROR_PARSE, "grid_name applies to .vdb grids");
    grid *g = calloc(1, sizeof *g);
    if (!g)
        return pbdr_fail(b->ctx, PBDR_ERROR_OUT_OF_MEMORY, "out of memory");
    char *path = xml_resolve_path(b->doc, filename);
    vec3 bmin = v3s(0.f), bmax = v3s(1.f);
    st = is_vdb ? grid_load_vdb(b->ctx, path, grid_name, g) : grid_load_vol(b->ctx, path, g, &bmin, &bmax);
    free(path);
    if (st != PBDR_OK) {
        free(g);
        pbdr_error_prefix(b->ctx, "%s:%d: volume 'gridvolume'", n->file, n->line);
        return st;
    }
    mat4 place = to_mat4(m16);
    if (use_bbox) {
        mat4 box = mat4_identity();
        box.m[0] = bmax.x - bmin.x, box.m[5] = bmax.y - bmin.y, box.m[10] = bmax.z - bmin.z;
        box.m[3] = bmin.x, box.m[7] = bmin.y, box.m[11] = bmin.z;
        place = mat4_mul(&place, &box);
    }
    mat4 itw = mat4_mul(&place, &g->index_to_world);
    g->nearest = nearest;
    if (!is_vdb)
        g->outside = wrap == 1 ? GRID_OUTSIDE_REPEAT : (wrap == 2 ? GRID_OUTSIDE_MIRROR : GRID_OUTSIDE_CLAMP);
    if ((st = grid_set_transform(b->ctx, g, &itw)) != PBDR_OK) {
        grid_free(g);
        free(g);
        return node_fail(b, n, st, "'to_world' makes the grid transform singular");
    }
    b->sc->memory_bytes += grid_memory_bytes(g);
    *out = g;
    return PBDR_OK;
}

/* A medium quantity given as a float / rgb, a constvolume or a gridvolume:
 * constants go to *value, grids to *g. */
static pbdr_status volume_param(builder *b, xml_query *q, const char *name, vec3 def, vec3 *value, grid **g)
{
    *g = NULL;
    for (size_t i = 0; i < q->node->child_count; i++) {
        xml_child *c = &q->node->children[i];
        if (!c->name || strcmp(c->name, name) != 0)
            continue;
        xml_node *v = c->node;
        if (strcmp(v->tag, "volume") != 0)
            return xml_query_fail(q, PBDR_ERROR_PARSE, "line %d: '%s' must be a volume, not a %s", c->line, name,
                                  v->tag);
        if (c->is_ref)
            return xml_query_fail(q, PBDR_ERROR_UNSUPPORTED, "line %d: volumes cannot be shared through <ref>",
                                  c->line);
        v->used = 1;
        if (v->type && strcmp(v->type, "constvolume") == 0) {
            xml_query vq = xml_query_begin(b->ctx, b->doc, v);
            double d[3] = {def.x, def.y, def.z}, out[3];
            xml_color(&vq, "value", d, out);
            *value = to_vec3(out);
            return q->status = xml_query_end(&vq);
        }
        if (v->type && strcmp(v->type, "gridvolume") == 0) {
            pbdr_status st = build_gridvolume(b, v, g);
            float hi = strcmp(name, "albedo") == 0 ? 1.f : INFINITY;
            if (st == PBDR_OK && ((*g)->min_value < 0.f || (*g)->max_value > hi)) {
                const char *file = NULL;
                for (size_t k = 0; k < v->prop_count; k++)
                    if (strcmp(v->props[k].name, "filename") == 0)
                        file = v->props[k].string;
                char *path = file ? xml_resolve_path(b->doc, file) : NULL;
                st = pbdr_fail(b->ctx, PBDR_ERROR_PARSE, "%s:%d: %s: the %s grid has values in [%g, %g]; they must lie in [0, %g]",
                               v->file, v->line, path ? path : "?", name, (*g)->min_value, (*g)->max_value, hi);
                free(path);
            }
            return q->status = st;
        }
        return q->status = node_fail(b, v, PBDR_ERROR_UNSUPPORTED,
                                     "unsupported volume type (supported: gridvolume, constvolume)");
    }
    double d[3] = {def.x, def.y, def.z}, out[3];
    xml_color(q, name, d, out);
    *value = to_vec3(out);
    return q->status;
}

static pbdr_status build_phase(builder *b, xml_node *n, phase_function *ph)
{
    n->used = 1;
    xml_query q = xml_query_begin(b->ctx, b->doc, n);
    if (n->type && strcmp(n->type, "isotropic") == 0) {
        ph->type = PHASE_ISOTROPIC;
    } else if (n->type && strcmp(n->type, "hg") == 0) {
        ph->type = PHASE_HG;
        ph->g = (float)xml_float(&q, "g", 0.8);
        if (q.status == PBDR_OK && !(ph->g > -1.f && ph->g < 1.f))
            xml_query_fail(&q, PBDR_ERROR_PARSE, "'g' must lie in (-1, 1)");
    } else {
        return node_fail(b, n, PBDR_ERROR_UNSUPPORTED, "unsupported phase function (supported: isotropic, hg)");
    }
    return xml_query_end(&q);
}

static pbdr_status check_grid_range(builder *b, const xml_node *n, const grid *g, const char *what, float lo,
                                    float hi)
{
    if (g->min_value < lo || g->max_value > hi) {
        char msg[256];
        snprintf(msg, sizeof msg, "the %s grid has values in [%g, %g]; they must lie in [%g, %g]", what,
                 g->min_value, g->max_value, lo, hi);
        return node_fail(b, n, PBDR_ERROR_PARSE, msg);
    }
    return PBDR_OK;
}

static pbdr_status build_medium_plugin(builder *b, xml_node *n, medium *m)
{
    xml_query q = xml_query_begin(b->ctx, b->doc, n);
    const char *type = n->type ? n->type : "";
    int hetero = strcmp(type, "heterogeneous") == 0;
    if (!hetero && strcmp(type, "homogeneous") != 0)
        return node_fail(b, n, PBDR_ERROR_UNSUPPORTED, "unsupported medium (supported: homogeneous, heterogeneous)");
    m->type = hetero ? MEDIUM_HETEROGENEOUS : MEDIUM_HOMOGENEOUS;
    m->scale = (float)xml_float(&q, "scale", 1.0);
    m->sample_emitters = xml_bool(&q, "sample_emitters", 1);
    m->has_spectral_extinction = xml_bool(&q, "has_spectral_extinction", 1);
    m->majorant_factor = 1.01f;
    m->majorant_cell = 16;
    if (hetero) {
        /* Mitsuba's majorant_resolution_factor f gives a majorant grid of
         * res / f cells; 0 means one global majorant. pbdr's default: cells
         * of res/8 voxels (at least 4, at most 32), the best of bench-volume's
         * measurements at 64^3, 128^3 and 512^3. */
        m->majorant_cell = -1; /* chosen from the grid's resolution once it is loaded */
        if (xml_has(&q, "majorant_resolution_factor")) {
            int64_t f = xml_int(&q, "majorant_resolution_factor", 0);
            if (q.status == PBDR_OK && (f < 0 || f > GRID_MAX_SIDE))
                return xml_query_fail(&q, PBDR_ERROR_PARSE, "majorant_resolution_factor must lie in [0, %d]",
                                      GRID_MAX_SIDE);
            m->majorant_cell = (int)f;
        }
        m->majorant_factor = (float)xml_float(&q, "majorant_factor", 1.01);
        if (q.status == PBDR_OK && !(m->majorant_factor >= 1.f))
            return xml_query_fail(&q, PBDR_ERROR_PARSE, "majorant_factor must be at least 1");
    }
    if (q.status == PBDR_OK && !(m->scale >= 0.f && isfinite(m->scale)))
        return xml_query_fail(&q, PBDR_ERROR_PARSE, "'scale' must be a non-negative number");
    pbdr_status st;
    if ((st = volume_param(b, &q, "sigma_t", v3s(1.f), &m->sigma_t, &m->sigma_t_grid)) != PBDR_OK)
        return st;
    if ((st = volume_param(b, &q, "albedo", v3s(0.75f), &m->albedo, &m->albedo_grid)) != PBDR_OK)
        return st;
    if (!hetero && (m->sigma_t_grid || m->albedo_grid))
        return node_fail(b, n, PBDR_ERROR_PARSE, "a homogeneous medium takes constant sigma_t and albedo");
    if (vmax3(m->albedo) > 1.f || fminf(m->albedo.x, fminf(m->albedo.y, m->albedo.z)) < 0.f)
        return node_fail(b, n, PBDR_ERROR_PARSE, "'albedo' must lie in [0, 1]");
    if (fminf(m->sigma_t.x, fminf(m->sigma_t.y, m->sigma_t.z)) < 0.f)
        return node_fail(b, n, PBDR_ERROR_PARSE, "'sigma_t' must not be negative");
    if (m->sigma_t_grid && (st = check_grid_range(b, n, m->sigma_t_grid, "sigma_t", 0.f, INFINITY)) != PBDR_OK)
        return st;
    if (m->albedo_grid && (st = check_grid_range(b, n, m->albedo_grid, "albedo", 0.f, 1.f)) != PBDR_OK)
        return st;
    if (hetero && !m->sigma_t_grid) {
        /* A constant extinction is a one-voxel grid extended to infinity. */
        grid *g = calloc(1, sizeof *g);
        int res[3] = {1, 1, 1};
        float v[3] = {m->sigma_t.x, m->sigma_t.y, m->sigma_t.z}, bg[3] = {0, 0, 0};
        int same = v[0] == v[1] && v[1] == v[2];
        if (!g)
            return pbdr_fail(b->ctx, PBDR_ERROR_OUT_OF_MEMORY, "out of memory");
        if ((st = grid_create_dense(b->ctx, g, res, same ? 1 : 3, v, bg, GRID_OUTSIDE_CLAMP)) != PBDR_OK) {
            free(g);
            return st;
        }
        m->sigma_t_grid = g;
    }
    if (m->majorant_cell < 0) {
        const grid *g = m->sigma_t_grid;
        int r = g->res[0] > g->res[1] ? g->res[0] : g->res[1];
        r = r > g->res[2] ? r : g->res[2];
        m->majorant_cell = r / 8 < 4 ? 4 : (r / 8 > 32 ? 32 : r / 8);
    }
    m->phase.type = PHASE_ISOTROPIC;
    for (size_t i = 0; i < n->child_count; i++) {
        xml_child *c = &n->children[i];
        if (strcmp(c->node->tag, "phase") == 0) {
            if ((st = build_phase(b, c->node, &m->phase)) != PBDR_OK)
                return st;
        } else if (!(c->name && strcmp(c->node->tag, "volume") == 0)) {
            return pbdr_fail(b->ctx, PBDR_ERROR_UNSUPPORTED, "%s:%d: medium '%s' does not take a nested %s", n->file,
                             c->line, type, c->node->tag);
        }
    }
    if ((st = xml_query_end(&q)) != PBDR_OK)
        return st;
    return medium_prepare(b->ctx, m);
}

/* Registers a medium's parameters under the builder's current key. */
static pbdr_status medium_params(builder *b, medium *m)
{
    pbdr_status st = add_param(b, "scale", PARAM_FLOAT, &m->scale, 1, NULL, &m->version, 0.f, INFINITY, m,
                               &m->grad_scale);
    if (st == PBDR_OK && m->type == MEDIUM_HOMOGENEOUS)
        st = add_param(b, "sigma_t.value", PARAM_RGB, &m->sigma_t.x, 3, NULL, &m->version, 0.f, INFINITY, m,
                       &m->grad_sigma_t);
    if (st == PBDR_OK && m->type == MEDIUM_HETEROGENEOUS) {
        grid *g = m->sigma_t_grid;
        st = add_param(b, "sigma_t.data", PARAM_GRID, g->brick_data, g->brick_count * GRID_BRICK_VOXELS * g->channels,
                       g->res, &g->version, 0.f, INFINITY, g, &g->grad);
    }
    if (st == PBDR_OK && m->albedo_grid) {
        grid *g = m->albedo_grid;
        st = add_param(b, "albedo.data", PARAM_GRID, g->brick_data, g->brick_count * GRID_BRICK_VOXELS * g->channels,
                       g->res, &g->version, 0.f, 1.f, g, &g->grad);
    } else if (st == PBDR_OK) {
        st = add_param(b, "albedo.value", PARAM_RGB, &m->albedo.x, 3, NULL, &m->version, 0.f, 1.f, m,
                       &m->grad_albedo);
    }
    return st;
}

static pbdr_status build_medium(builder *b, xml_node *n, const char *role, const medium **out)
{
    char saved[512];
    key_push(b, n, role, saved);
    if (n->object) {
        *out = n->object;
        return key_pop(b, n, role, saved);
    }
    medium *m = NULL;
    pbdr_status st = add_medium(b, n, &m);
    if (st != PBDR_OK)
        return st;
    n->object = m;
    n->used = 1;
    if ((st = build_medium_plugin(b, n, m)) != PBDR_OK || (st = medium_params(b, m)) != PBDR_OK)
        return st;
    *out = m;
    return key_pop(b, n, role, saved);
}

/* ------------------------------------------------------------------ shapes */

static pbdr_status mesh_from_data(builder *b, shape *s, mesh_data *md)
{
    s->type = SHAPE_MESH;
    s->vertex_count = md->vertex_count;
    s->face_count = md->face_count;
    s->positions = md->positions;
    s->normals = md->normals;
    s->uvs = md->uvs;
    s->indices = md->indices;
    free(md->colors);
    memset(md, 0, sizeof *md);
    return PBDR_OK;
}

static void mesh_canonical_rectangle(mesh_data *md)
{
    static const float p[] = {-1, -1, 0, 1, -1, 0, 1, 1, 0, -1, 1, 0};
    static const float uv[] = {0, 0, 1, 0, 1, 1, 0, 1};
    static const uint32_t idx[] = {0, 1, 2, 2, 3, 0};
    md->vertex_count = 4;
    md->face_count = 2;
    md->positions = malloc(sizeof p);
    md->normals = malloc(sizeof p);
    md->uvs = malloc(sizeof uv);
    md->indices = malloc(sizeof idx);
    if (!md->positions || !md->normals || !md->uvs || !md->indices)
        return;
    memcpy(md->positions, p, sizeof p);
    memcpy(md->uvs, uv, sizeof uv);
    memcpy(md->indices, idx, sizeof idx);
    for (int i = 0; i < 4; i++)
        md->normals[3 * i] = 0, md->normals[3 * i + 1] = 0, md->normals[3 * i + 2] = 1;
}

/* Mitsuba's cube: [-1,1]^3, four vertices per face with the face's outward
 * normal, counter-clockwise seen from outside. */
static void mesh_canonical_cube(mesh_data *md)
{
    md->vertex_count = 24;
    md->face_count = 12;
    md->positions = malloc(72 * sizeof(float));
    md->normals = malloc(72 * sizeof(float));
    md->uvs = malloc(48 * sizeof(float));
    md->indices = malloc(36 * sizeof(uint32_t));
    if (!md->positions || !md->normals || !md->uvs || !md->indices)
        return;
    for (int f = 0; f < 6; f++) {
        int axis = f / 2;
        float sign = (f % 2) ? -1.f : 1.f;
        vec3 n = v3(axis == 0 ? sign : 0.f, axis == 1 ? sign : 0.f, axis == 2 ? sign : 0.f);
        frame fr = frame_from_normal(n);
        static const float corners[4][2] = {{-1, -1}, {1, -1}, {1, 1}, {-1, 1}};
        for (int c = 0; c < 4; c++) {
            vec3 p = vadd(n, vadd(vscale(fr.s, corners[c][0]), vscale(fr.t, corners[c][1])));
            int vi = 4 * f + c;
            md->positions[3 * vi] = roundf(p.x), md->positions[3 * vi + 1] = roundf(p.y),
            md->positions[3 * vi + 2] = roundf(p.z);
            md->normals[3 * vi] = n.x, md->normals[3 * vi + 1] = n.y, md->normals[3 * vi + 2] = n.z;
            md->uvs[2 * vi] = 0.5f * (corners[c][0] + 1.f), md->uvs[2 * vi + 1] = 0.5f * (corners[c][1] + 1.f);
        }
        /* frame_from_normal is right-handed (s x t = n), so 0,1,2 winds counter-clockwise. */
        uint32_t *t = md->indices + 6 * f;
        t[0] = 4 * f, t[1] = 4 * f + 1, t[2] = 4 * f + 2;
        t[3] = 4 * f + 2, t[4] = 4 * f + 3, t[5] = 4 * f;
    }
}

/* Smooth vertex normals for meshes that have none (Mitsuba's
 * recompute_vertex_normals: angle-weighted face normals). */
static pbdr_status mesh_compute_normals(pbdr_context *ctx, shape *s)
{
    float *n = s->normals ? s->normals : malloc(3 * s->vertex_count * sizeof *n);
    if (!n)
        return pbdr_fail(ctx, PBDR_ERROR_OUT_OF_MEMORY, "out of memory");
    memset(n, 0, 3 * s->vertex_count * sizeof *n);
    for (size_t f = 0; f < s->face_count; f++) {
        const uint32_t *t = s->indices + 3 * f;
        vec3 p[3];
        for (int k = 0; k < 3; k++)
            p[k] = v3(s->positions[3 * t[k]], s->positions[3 * t[k] + 1], s->positions[3 * t[k] + 2]);
        vec3 fn = vnormalize(vcross(vsub(p[1], p[0]), vsub(p[2], p[0])));
        if (!visfinite(fn) || vlen(fn) == 0.f)
            continue;
        for (int k = 0; k < 3; k++) {
            vec3 e1 = vnormalize(vsub(p[(k + 1) % 3], p[k])), e2 = vnormalize(vsub(p[(k + 2) % 3], p[k]));
            float angle = acosf(clampf(vdot(e1, e2), -1.f, 1.f));
            float *dst = n + 3 * t[k];
            dst[0] += fn.x * angle, dst[1] += fn.y * angle, dst[2] += fn.z * angle;
        }
    }
    for (size_t i = 0; i < s->vertex_count; i++) {
        vec3 v = vnormalize(v3(n[3 * i], n[3 * i + 1], n[3 * i + 2]));
        if (!(vlen(v) > 0.f))
            v = v3(0, 0, 1);
        n[3 * i] = v.x, n[3 * i + 1] = v.y, n[3 * i + 2] = v.z;
    }
    s->normals = n;
    return PBDR_OK;
}

static pbdr_status mesh_transform(builder *b, shape *s, const mat4 *m)
{
    mat4 inv;
    if (!mat4_inverse(m, &inv))
        return pbdr_fail(b->ctx, PBDR_ERROR_PARSE, "shape '%s': 'to_world' is singular", s->id);
    for (size_t i = 0; i < s->vertex_count; i++) {
        float *p = s->positions + 3 * i;
        vec3 q = mat4_point(m, v3(p[0], p[1], p[2]));
        p[0] = q.x, p[1] = q.y, p[2] = q.z;
        if (s->normals) {
            float *n = s->normals + 3 * i;
            vec3 r = vnormalize(mat4_normal(&inv, v3(n[0], n[1], n[2])));
            n[0] = r.x, n[1] = r.y, n[2] = r.z;
        }
    }
    return PBDR_OK;
}

static pbdr_status mesh_check_finite(builder *b, const xml_node *n, const shape *s)
{
    for (size_t i = 0; i < 3 * s->vertex_count; i++)
        if (!isfinite(s->positions[i]))
            return node_fail(b, n, PBDR_ERROR_NUMERIC, "non-finite vertex position");
    return PBDR_OK;
}

static pbdr_status shape_compute_area(pbdr_context *ctx, shape *s)
{
    if (s->type == SHAPE_SPHERE) {
        s->area = 4.f * PI_F * s->radius * s->radius;
        return PBDR_OK;
    }
    if (s->type == SHAPE_DISK) {
        vec3 ex = mat4_vector(&s->to_world, v3(1, 0, 0)), ey = mat4_vector(&s->to_world, v3(0, 1, 0));
        s->area = PI_F * vlen(vcross(ex, ey));
        return PBDR_OK;
    }
    float *areas = malloc(s->face_count * sizeof *areas);
    if (!areas)
        return pbdr_fail(ctx, PBDR_ERROR_OUT_OF_MEMORY, "out of memory");
    double total = 0;
    for (size_t f = 0; f < s->face_count; f++) {
        const uint32_t *t = s->indices + 3 * f;
        vec3 p[3];
        for (int k = 0; k < 3; k++)
            p[k] = v3(s->positions[3 * t[k]], s->positions[3 * t[k] + 1], s->positions[3 * t[k] + 2]);
        areas[f] = 0.5f * vlen(vcross(vsub(p[1], p[0]), vsub(p[2], p[0])));
        total += areas[f];
    }
    s->area = (float)total;
    pbdr_status st = PBDR_OK;
    if (s->emitter) {
        distrib1d_free(&s->area_distrib);
        st = distrib1d_build(ctx, &s->area_distrib, areas, s->face_count);
    }
    free(areas);
    return st;
}

static pbdr_status build_shape_plugin(builder *b, xml_node *n);

/* The shape's key is its id (or type_index): the prefix of its BSDF's,
 * emitter's and media's parameters when those have no id of their own. */
/* Builds a top-level object under its own key: its id, or "<name>_<index>". */
static pbdr_status build_top_level(builder *b, xml_node *n, const char *name, size_t index,
                                   pbdr_status (*build)(builder *, xml_node *))
{
    char saved[512];
    memcpy(saved, b->key, sizeof saved);
    if (n->id)
        snprintf(b->key, sizeof b->key, "%s", n->id);
    else
        snprintf(b->key, sizeof b->key, "%s_%zu", name, index);
    pbdr_status st = build(b, n);
    memcpy(b->key, saved, sizeof b->key);
    return st;
}

static pbdr_status build_shape(builder *b, xml_node *n)
{
    return build_top_level(b, n, n->type ? n->type : "shape", b->sc->shape_count, build_shape_plugin);
}

static pbdr_status build_shape_plugin(builder *b, xml_node *n)
{
    pbdr_scene *sc = b->sc;
    GROW(sc->shapes, sc->shape_count, b->shape_cap);
    shape *s = &sc->shapes[sc->shape_count++];
    memset(s, 0, sizeof *s);
    n->used = 1;
    char genname[64];
    snprintf(genname, sizeof genname, "%s_%zu", n->type ? n->type : "shape", sc->shape_count - 1);
    s->id = strdup(n->id ? n->id : genname);
    s->to_world = s->to_object = mat4_identity();
    xml_query q = xml_query_begin(b->ctx, b->doc, n);
    const char *type = n->type ? n->type : "";
    double m[16];
    xml_transform(&q, "to_world", m);
    mat4 tf = to_mat4(m);
    s->flip_normals = xml_bool(&q, "flip_normals", 0);
    mesh_data md;
    memset(&md, 0, sizeof md);
    pbdr_status st = PBDR_OK;
    int is_file = strcmp(type, "obj") == 0 || strcmp(type, "ply") == 0;
    if (is_file) {
        const char *filename = xml_string(&q, "filename", NULL);
        int face_normals = xml_bool(&q, "face_normals", 0);
        int flip_tex = strcmp(type, "obj") == 0 ? xml_bool(&q, "flip_tex_coords", 1) : 0;
        if (q.status == PBDR_OK && !filename)
            xml_query_fail(&q, PBDR_ERROR_PARSE, "the parameter 'filename' is required");
        if (q.status != PBDR_OK)
            return q.status;
        char *path = xml_resolve_path(b->doc, filename);
        st = strcmp(type, "obj") == 0 ? mesh_load_obj(b->ctx, path, &md) : mesh_load_ply(b->ctx, path, &md);
        free(path);
        if (st != PBDR_OK) {
            pbdr_error_prefix(b->ctx, "%s:%d: shape '%s'", n->file, n->line, type);
            return st;
        }
        if (md.face_count == 0) {
            mesh_data_free(&md);
            return node_fail(b, n, PBDR_ERROR_PARSE, "the mesh has no faces");
        }
        if (face_normals) {
            free(md.normals);
            md.normals = NULL;
        }
        /* Mitsuba's OBJ loader flips v by default (OBJ's origin is bottom-left). */
        if (flip_tex && md.uvs)
            for (size_t i = 0; i < md.vertex_count; i++)
                md.uvs[2 * i + 1] = 1.f - md.uvs[2 * i + 1];
        mesh_from_data(b, s, &md);
        b->sc->memory_bytes += s->vertex_count * 8 * sizeof(float) + s->face_count * 3 * sizeof(uint32_t);
        if (!s->normals && !face_normals && (st = mesh_compute_normals(b->ctx, s)) != PBDR_OK)
            return st;
        if ((st = mesh_transform(b, s, &tf)) != PBDR_OK || (st = mesh_check_finite(b, n, s)) != PBDR_OK)
            return st;
    } else if (strcmp(type, "rectangle") == 0 || strcmp(type, "cube") == 0) {
        if (type[0] == 'r')
            mesh_canonical_rectangle(&md);
        else
            mesh_canonical_cube(&md);
        if (!md.positions || !md.normals || !md.uvs || !md.indices) {
            mesh_data_free(&md);
            return pbdr_fail(b->ctx, PBDR_ERROR_OUT_OF_MEMORY, "out of memory");
        }
        mesh_from_data(b, s, &md);
        if ((st = mesh_transform(b, s, &tf)) != PBDR_OK)
            return st;
    } else if (strcmp(type, "sphere") == 0) {
        double zero[3] = {0, 0, 0}, c[3];
        xml_vec3(&q, "center", zero, c);
        double radius = xml_float(&q, "radius", 1.0);
        s->type = SHAPE_SPHERE;
        /* Mitsuba: to_world * translate(center) * scale(radius); the sphere's
         * centre and radius are read back from that transform. */
        vec3 center = mat4_point(&tf, to_vec3(c));
        vec3 ex = mat4_vector(&tf, v3((float)radius, 0, 0));
        s->center = center;
        s->radius = vlen(ex);
        if (q.status == PBDR_OK && !(s->radius > 0.f && isfinite(s->radius)))
            xml_query_fail(&q, PBDR_ERROR_PARSE, "the sphere's radius must be positive");
    } else if (strcmp(type, "disk") == 0) {
        s->type = SHAPE_DISK;
        s->to_world = tf;
        if (!mat4_inverse(&tf, &s->to_object))
            return node_fail(b, n, PBDR_ERROR_PARSE, "'to_world' is singular");
        s->disk_normal = vnormalize(mat4_normal(&s->to_object, v3(0, 0, 1)));
    } else {
        return node_fail(b, n, PBDR_ERROR_UNSUPPORTED,
                         "unsupported shape type (supported: obj, ply, rectangle, cube, sphere, disk)");
    }
    if ((st = xml_query_end(&q)) != PBDR_OK)
        return st;

    /* Nested or referenced BSDF and emitter. */
    for (size_t i = 0; i < n->child_count; i++) {
        xml_child *c = &n->children[i];
        const char *tag = c->node->tag;
        if (strcmp(tag, "bsdf") == 0) {
            if (s->bsdf)
                return pbdr_fail(b->ctx, PBDR_ERROR_PARSE, "%s:%d: shape '%s' has more than one BSDF", n->file,
                                 c->line, s->id);
            if ((st = build_bsdf(b, c->node, "bsdf", &s->bsdf)) != PBDR_OK)
                return st;
        } else if (strcmp(tag, "emitter") == 0) {
            if (s->emitter)
                return pbdr_fail(b->ctx, PBDR_ERROR_PARSE, "%s:%d: shape '%s' has more than one emitter",
                                 n->file, c->line, s->id);
            if (c->is_ref)
                return pbdr_fail(b->ctx, PBDR_ERROR_PARSE, "%s:%d: an area emitter must be nested, not referenced",
                                 n->file, c->line);
            if ((st = build_emitter(b, c->node, s)) != PBDR_OK)
                return st;
        } else if (strcmp(tag, "medium") == 0) {
            int interior = c->name && strcmp(c->name, "interior") == 0;
            if (!interior && !(c->name && strcmp(c->name, "exterior") == 0))
                return pbdr_fail(b->ctx, PBDR_ERROR_PARSE, "%s:%d: a shape's medium must be named 'interior' or 'exterior'",
                                 n->file, c->line);
            const medium **slot = interior ? &s->interior : &s->exterior;
            if (*slot)
                return pbdr_fail(b->ctx, PBDR_ERROR_PARSE, "%s:%d: shape '%s' has two %s media", n->file, c->line,
                                 s->id, c->name);
            if ((st = build_medium(b, c->node, interior ? "interior_medium" : "exterior_medium", slot)) != PBDR_OK)
                return st;
            s->is_medium_transition = 1;
        } else {
            return pbdr_fail(b->ctx, PBDR_ERROR_UNSUPPORTED, "%s:%d: shape '%s' does not take a nested %s",
                             n->file, c->line, type, tag);
        }
    }
    if (!s->bsdf) {
        if (!b->default_bsdf) {
            /* Mitsuba gives shapes without a BSDF a diffuse one of reflectance 0.5. */
            if ((st = add_bsdf(b, &b->default_bsdf)) != PBDR_OK)
                return st;
            b->default_bsdf->type = BSDF_DIFFUSE;
            if ((st = constant_texture(b, v3s(0.5f), &b->default_bsdf->reflectance)) != PBDR_OK)
                return st;
        }
        s->bsdf = b->default_bsdf;
    }
    return shape_compute_area(b->ctx, s);
}

/* ------------------------------------------------------------------ sensor */

static pbdr_status build_film(builder *b, xml_node *n, sensor *s)
{
    if (!n->type || strcmp(n->type, "hdrfilm") != 0)
        return node_fail(b, n, PBDR_ERROR_UNSUPPORTED, "unsupported film type (supported: hdrfilm)");
    n->used = 1;
    xml_query q = xml_query_begin(b->ctx, b->doc, n);
    int64_t w = xml_int(&q, "width", 768), h = xml_int(&q, "height", 576);
    if (q.status == PBDR_OK && (w < 1 || h < 1 || w > IMAGE_MAX_SIDE || h > IMAGE_MAX_SIDE ||
                                (size_t)w * (size_t)h > IMAGE_MAX_PIXELS))
        return xml_query_fail(&q, PBDR_ERROR_LIMIT, "film size %lldx%lld is out of range (1 .. %d per side, %zu pixels)",
                              (long long)w, (long long)h, IMAGE_MAX_SIDE, (size_t)IMAGE_MAX_PIXELS);
    s->width = (int)w;
    s->height = (int)h;
    int64_t cx = xml_int(&q, "crop_offset_x", 0), cy = xml_int(&q, "crop_offset_y", 0);
    int64_t cw = xml_int(&q, "crop_width", w), ch = xml_int(&q, "crop_height", h);
    if (q.status == PBDR_OK && (cx < 0 || cy < 0 || cw < 1 || ch < 1 || cx + cw > w || cy + ch > h))
        return xml_query_fail(&q, PBDR_ERROR_PARSE, "the crop window lies outside the film");
    s->crop_x = (int)cx, s->crop_y = (int)cy, s->crop_w = (int)cw, s->crop_h = (int)ch;
    static const char *const formats[] = {"openexr", "exr", NULL};
    static const char *const pixel_formats[] = {"rgb", "rgba", "luminance", "luminance_alpha", NULL};
    static const char *const components[] = {"float16", "float32", "uint32", NULL};
    xml_enum(&q, "file_format", formats, "openexr");
    s->format = (pixel_format)xml_enum(&q, "pixel_format", pixel_formats, "rgb");
    xml_enum(&q, "component_format", components, "float16");
    s->sample_border = xml_bool(&q, "sample_border", 0);
    xml_bool(&q, "compensate", 0);
    xml_bool(&q, "banner", 1);
    if (q.status != PBDR_OK)
        return q.status;
    pbdr_status st = xml_query_end(&q);
    if (st != PBDR_OK)
        return st;
    /* Mitsuba's default reconstruction filter is a Gaussian of stddev 0.5. */
    s->filter = FILTER_GAUSSIAN;
    s->filter_stddev = 0.5f;
    s->filter_radius = 2.f;
    for (size_t i = 0; i < n->child_count; i++) {
        xml_node *f = n->children[i].node;
        if (strcmp(f->tag, "rfilter") != 0)
            return pbdr_fail(b->ctx, PBDR_ERROR_UNSUPPORTED, "%s:%d: film does not take a nested %s", n->file,
                             n->children[i].line, f->tag);
        f->used = 1;
        xml_query fq = xml_query_begin(b->ctx, b->doc, f);
        const char *ft = f->type ? f->type : "";
        if (strcmp(ft, "box") == 0) {
            s->filter = FILTER_BOX;
            s->filter_radius = (float)xml_float(&fq, "radius", 0.5);
        } else if (strcmp(ft, "tent") == 0) {
            s->filter = FILTER_TENT;
            s->filter_radius = (float)xml_float(&fq, "radius", 1.0);
        } else if (strcmp(ft, "gaussian") == 0) {
            s->filter = FILTER_GAUSSIAN;
            s->filter_stddev = (float)xml_float(&fq, "stddev", 0.5);
            s->filter_radius = 4.f * s->filter_stddev;
        } else {
            return node_fail(b, f, PBDR_ERROR_UNSUPPORTED, "unsupported filter (supported: box, tent, gaussian)");
        }
        if (fq.status == PBDR_OK && !(s->filter_radius > 0.f && s->filter_radius <= 6.f))
            xml_query_fail(&fq, PBDR_ERROR_PARSE, "the filter radius must lie in (0, 6] pixels");
        if ((st = xml_query_end(&fq)) != PBDR_OK)
            return st;
    }
    return PBDR_OK;
}

static pbdr_status build_sampler(builder *b, xml_node *n, sensor *s)
{
    if (!n->type || strcmp(n->type, "independent") != 0)
        return node_fail(b, n, PBDR_ERROR_UNSUPPORTED, "unsupported sampler (supported: independent)");
    n->used = 1;
    xml_query q = xml_query_begin(b->ctx, b->doc, n);
    int64_t spp = xml_int(&q, "sample_count", 4);
    int64_t seed = xml_int(&q, "seed", 0);
    if (q.status == PBDR_OK && (spp < 1 || spp > (1 << 24)))
        return xml_query_fail(&q, PBDR_ERROR_PARSE, "sample_count %lld is out of range (1 .. 2^24)", (long long)spp);
    s->spp = (int)spp;
    s->seed = (uint64_t)seed;
    return xml_query_end(&q);
}

static pbdr_status build_sensor_plugin(builder *b, xml_node *n);

static pbdr_status build_sensor(builder *b, xml_node *n)
{
    return build_top_level(b, n, "sensor", b->sc->sensor_count, build_sensor_plugin);
}

static pbdr_status build_sensor_plugin(builder *b, xml_node *n)
{
    pbdr_scene *sc = b->sc;
    GROW(sc->sensors, sc->sensor_count, b->sensor_cap);
    sensor *s = &sc->sensors[sc->sensor_count++];
    memset(s, 0, sizeof *s);
    n->used = 1;
    s->id = n->id ? strdup(n->id) : NULL;
    s->spp = 4;
    s->width = 768, s->height = 576;
    s->crop_w = 768, s->crop_h = 576;
    s->filter = FILTER_GAUSSIAN, s->filter_stddev = 0.5f, s->filter_radius = 2.f;
    if (!n->type || strcmp(n->type, "perspective") != 0)
        return node_fail(b, n, PBDR_ERROR_UNSUPPORTED, "unsupported sensor type (supported: perspective)");
    pbdr_status st;
    for (size_t i = 0; i < n->child_count; i++) {
        xml_node *c = n->children[i].node;
        if (strcmp(c->tag, "film") == 0)
            st = build_film(b, c, s);
        else if (strcmp(c->tag, "sampler") == 0)
            st = build_sampler(b, c, s);
        else if (strcmp(c->tag, "medium") == 0)
            st = s->medium ? pbdr_fail(b->ctx, PBDR_ERROR_PARSE, "%s:%d: a sensor sits in one medium", n->file,
                                       n->children[i].line)
                           : build_medium(b, c, "medium", &s->medium);
        else
            st = pbdr_fail(b->ctx, PBDR_ERROR_UNSUPPORTED, "%s:%d: sensor does not take a nested %s", n->file,
                           n->children[i].line, c->tag);
        if (st != PBDR_OK)
            return st;
    }
    xml_query q = xml_query_begin(b->ctx, b->doc, n);
    double m[16];
    xml_transform(&q, "to_world", m);
    s->to_world = to_mat4(m);
    double fov;
    if (xml_has(&q, "fov") && xml_has(&q, "focal_length"))
        return xml_query_fail(&q, PBDR_ERROR_PARSE, "give either 'fov' or 'focal_length', not both");
    static const char *const axes[] = {"x", "y", "diagonal", "smaller", "larger", NULL};
    int axis;
    if (xml_has(&q, "fov")) {
        fov = xml_float(&q, "fov", 45.0);
        axis = xml_enum(&q, "fov_axis", axes, "x");
    } else {
        /* A focal length on 35 mm film, as Mitsuba: the diagonal field of view. */
        const char *fl = xml_string(&q, "focal_length", "50mm");
        char *end = NULL;
        double f = fl ? strtod(fl, &end) : 50.0;
        if (q.status == PBDR_OK && (!end || end == fl || (strcmp(end, "mm") != 0 && *end) || !(f > 0.0)))
            return xml_query_fail(&q, PBDR_ERROR_PARSE, "'focal_length' must look like \"50mm\"");
        fov = 2.0 * atan(sqrt(36.0 * 36.0 + 24.0 * 24.0) / (2.0 * f)) * 180.0 / M_PI;
        axis = 2;
        if (xml_has(&q, "fov_axis"))
            return xml_query_fail(&q, PBDR_ERROR_PARSE, "'fov_axis' goes with 'fov', not 'focal_length'");
    }
    s->near_clip = (float)xml_float(&q, "near_clip", 0.01);
    s->far_clip = (float)xml_float(&q, "far_clip", 10000.0);
    xml_float(&q, "focus_distance", s->far_clip); /* read by Mitsuba's projective cameras; no effect on a pinhole */
    s->principal_x = (float)xml_float(&q, "principal_point_offset_x", 0.0);
    s->principal_y = (float)xml_float(&q, "principal_point_offset_y", 0.0);
    if (q.status != PBDR_OK)
        return q.status;
    if (!(fov > 0.0 && fov < 180.0))
        return xml_query_fail(&q, PBDR_ERROR_PARSE, "the field of view must lie in (0, 180) degrees");
    if (!(s->near_clip > 0.f && s->far_clip > s->near_clip))
        return xml_query_fail(&q, PBDR_ERROR_PARSE, "clip planes need 0 < near_clip < far_clip");
    /* Convert the field of view along the chosen axis into tan(fov_x / 2). */
    double aspect = (double)s->width / s->height, t = tan(fov * M_PI / 360.0);
    if (axis == 3)
        axis = aspect > 1.0 ? 1 : 0;
    else if (axis == 4)
        axis = aspect > 1.0 ? 0 : 1;
    if (axis == 1)
        t *= aspect;
    else if (axis == 2)
        t /= sqrt(1.0 + 1.0 / (aspect * aspect));
    s->tan_half_x = (float)t;
    mat4 inv;
    if (!mat4_inverse(&s->to_world, &inv))
        return xml_query_fail(&q, PBDR_ERROR_PARSE, "'to_world' is singular");
    s->cam_o = mat4_point(&s->to_world, v3s(0.f));
    s->cam_x = mat4_vector(&s->to_world, v3(1, 0, 0));
    s->cam_y = mat4_vector(&s->to_world, v3(0, 1, 0));
    s->cam_z = mat4_vector(&s->to_world, v3(0, 0, 1));
    return xml_query_end(&q);
}

/* -------------------------------------------------------------- integrator */

static pbdr_status build_integrator(builder *b, xml_node *n)
{
    n->used = 1;
    if (n->type && strcmp(n->type, "volpath") == 0) {
        b->sc->integrator.type = INTEGRATOR_VOLPATH;
        b->sc->integrator.name = "volpath";
    } else if (!n->type || strcmp(n->type, "path") != 0) {
        return node_fail(b, n, PBDR_ERROR_UNSUPPORTED, "unsupported integrator (supported: path, volpath)");
    }
    xml_query q = xml_query_begin(b->ctx, b->doc, n);
    int64_t md = xml_int(&q, "max_depth", -1), rr = xml_int(&q, "rr_depth", 5);
    b->sc->integrator.hide_emitters = xml_bool(&q, "hide_emitters", 0);
    if (q.status == PBDR_OK && (md < -1 || md > 1 << 20))
        return xml_query_fail(&q, PBDR_ERROR_PARSE, "max_depth must be -1 (unbounded) or at least 0");
    if (q.status == PBDR_OK && (rr < 1 || rr > 1 << 20))
        return xml_query_fail(&q, PBDR_ERROR_PARSE, "rr_depth must be positive");
    b->sc->integrator.max_depth = (int)md;
    b->sc->integrator.rr_depth = (int)rr;
    pbdr_status st = xml_query_end(&q);
    return st == PBDR_OK ? check_children(b, n, NULL) : st;
}

/* ------------------------------------------------------------------- scene */

void scene_free(pbdr_scene *sc)
{
    if (!sc)
        return;
    if (sc->rtc)
        rtcReleaseScene(sc->rtc);
    if (sc->device)
        rtcReleaseDevice(sc->device);
    for (size_t i = 0; i < sc->shape_count; i++) {
        shape *s = &sc->shapes[i];
        free(s->id);
        free(s->positions);
        free(s->normals);
        free(s->uvs);
        free(s->indices);
        distrib1d_free(&s->area_distrib);
        mesh_edges_free(s->edges);
    }
    free(sc->shapes);
    for (size_t i = 0; i < sc->bsdf_count; i++)
        free(sc->bsdfs[i]);
    free(sc->bsdfs);
    for (size_t i = 0; i < sc->texture_count; i++) {
        free(sc->textures[i]->texels);
        free(sc->textures[i]);
    }
    free(sc->textures);
    for (size_t i = 0; i < sc->emitter_count; i++)
        emitter_free(sc->emitters[i]);
    free(sc->emitters);
    for (size_t i = 0; i < sc->sensor_count; i++)
        free(sc->sensors[i].id);
    free(sc->sensors);
    for (size_t i = 0; i < sc->medium_count; i++)
        medium_free(sc->media[i]);
    free(sc->media);
    params_free(&sc->params);
    free(sc);
}

/* After a write to a mesh's vertex_positions: Mitsuba's
 * parameters_changed recomputes vertex normals (when the mesh has them),
 * areas and the emitter's sampling table; then the BVH is refitted. */
static pbdr_status shapes_prepare(pbdr_context *ctx, pbdr_scene *sc)
{
    for (size_t i = 0; i < sc->shape_count; i++) {
        shape *s = &sc->shapes[i];
        if (s->type != SHAPE_MESH || s->built_version == s->version)
            continue;
        pbdr_status st;
        if (s->normals && (st = mesh_compute_normals(ctx, s)) != PBDR_OK)
            return st;
        if ((st = shape_compute_area(ctx, s)) != PBDR_OK)
            return st;
    }
    return scene_update_geometry(ctx, sc);
}

/* Every mesh's vertex positions (world space, N x 3) as `<id>.vertex_positions`.
 * Registered once the shape array no longer moves. */
static pbdr_status shapes_add_params(builder *b)
{
    pbdr_scene *sc = b->sc;
    for (size_t i = 0; i < sc->shape_count; i++) {
        shape *s = &sc->shapes[i];
        if (s->type != SHAPE_MESH)
            continue;
        char name[768];
        snprintf(name, sizeof name, "%s.vertex_positions", s->id);
        int shape3[3] = {(int)s->vertex_count, 3, 0};
        pbdr_status st = params_add(b->ctx, &sc->params, name, PARAM_ARRAY, s->positions, 3 * s->vertex_count,
                                    shape3, &s->version, -INFINITY, INFINITY, s, &s->grad_positions, NULL);
        if (st != PBDR_OK)
            return st;
    }
    return PBDR_OK;
}

pbdr_status scene_prepare(pbdr_context *ctx, pbdr_scene *sc)
{
    pbdr_status st0 = shapes_prepare(ctx, sc);
    if (st0 != PBDR_OK)
        return st0;
    for (size_t i = 0; i < sc->medium_count; i++) {
        pbdr_status st = medium_prepare(ctx, sc->media[i]);
        if (st != PBDR_OK)
            return st;
    }
    for (size_t i = 0; i < sc->emitter_count; i++) {
        emitter *e = sc->emitters[i];
        if (e->type == EMITTER_ENVMAP && e->env_distrib_version != e->version) {
            pbdr_status st = emitter_envmap_prepare(ctx, e);
            if (st != PBDR_OK)
                return st;
        }
    }
    return PBDR_OK;
}

pbdr_status scene_build(pbdr_context *ctx, xml_document *doc, pbdr_scene **out)
{
    *out = NULL;
    pbdr_scene *sc = calloc(1, sizeof *sc);
    if (!sc)
        return pbdr_fail(ctx, PBDR_ERROR_OUT_OF_MEMORY, "out of memory");
    sc->ctx = ctx;
    sc->integrator = (integrator_settings){INTEGRATOR_PATH, "path", -1, 5, 0};
    builder b = {.ctx = ctx, .doc = doc, .sc = sc};
    pbdr_status st = PBDR_OK;
    xml_node *root = doc->root;
    int have_integrator = 0;
    for (size_t i = 0; i < root->child_count && st == PBDR_OK; i++) {
        xml_child *c = &root->children[i];
        xml_node *n = c->node;
        const char *tag = n->tag;
        if (c->is_ref)
            st = pbdr_fail(ctx, PBDR_ERROR_PARSE, "%s:%d: a <ref> is not allowed directly in <scene>", n->file, c->line);
        else if (strcmp(tag, "shape") == 0)
            st = build_shape(&b, n);
        else if (strcmp(tag, "sensor") == 0)
            st = build_sensor(&b, n);
        else if (strcmp(tag, "emitter") == 0)
            st = build_emitter(&b, n, NULL);
        else if (strcmp(tag, "bsdf") == 0) {
            const bsdf *unused;
            st = build_bsdf(&b, n, NULL, &unused);
        } else if (strcmp(tag, "texture") == 0) {
            const texture *unused;
            st = build_texture(&b, n, &unused);
        } else if (strcmp(tag, "integrator") == 0) {
            if (have_integrator++)
                st = pbdr_fail(ctx, PBDR_ERROR_PARSE, "%s:%d: more than one integrator", n->file, n->line);
            else
                st = build_integrator(&b, n);
        } else if (strcmp(tag, "medium") == 0) {
            const medium *unused;
            st = build_medium(&b, n, NULL, &unused);
        } else {
            st = pbdr_fail(ctx, PBDR_ERROR_PARSE, "%s:%d: a <%s> cannot stand directly in <scene>", n->file, n->line,
                           tag);
        }
    }
    for (size_t i = 0; i < sc->shape_count && st == PBDR_OK; i++)
        if (sc->shapes[i].bsdf->type == BSDF_NULL)
            sc->has_null_surfaces = 1;
    if (st == PBDR_OK)
        st = shapes_add_params(&b);
    if (st == PBDR_OK)
        st = scene_commit_geometry(ctx, sc);
    if (st != PBDR_OK) {
        scene_free(sc);
        return st;
    }
    *out = sc;
    return PBDR_OK;
}

/* Loading textures and colour parameters (constants or nested textures):
 * Mitsuba 3's bitmap, checkerboard, mesh_attribute and volume plugins, each
 * reading exactly the properties Mitsuba's gives it, and registering its
 * parameters under its traverse() key: a bitmap's `data`, a checkerboard's
 * `color0` / `color1`, a volume's `volume.data` (a gridvolume) or
 * `volume.value.value` (a constvolume); a mesh_attribute's values are the
 * mesh's own parameters (`<shape>.vertex_color`, ...). */
#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "core/image.h"
#include "load.h"
#include "media/grid.h"

/* How a parameter uses a texture: its channels, the range its values take
 * (values given in the scene are checked; parameter writes are held to it)
 * and why its gradient is refused (NULL: differentiable). */
typedef struct texture_use {
    int channels;
    float lo, hi;
    const char *no_grad;
} texture_use;

static pbdr_status texture_use_param(builder *b, xml_query *q, const char *name, texture_use use, vec3 def,
                                     const texture **out);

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

pbdr_status constant_texture(builder *b, int channels, vec3 value, const texture **out)
{
    texture *t = NULL;
    pbdr_status st = add_texture(b, &t);
    if (st != PBDR_OK)
        return st;
    t->kind = TEXTURE_CONSTANT;
    t->channels = channels;
    t->value = channels == 1 ? v3(value.x, 0.f, 0.f) : value;
    *out = t;
    return PBDR_OK;
}

/* Registers a texture's parameter under the builder's key, held to the
 * use's range, its gradient refused when the use says so. */
static pbdr_status add_use_param(builder *b, const char *suffix, pbdr_param_kind kind, float *data, size_t size,
                                 const int shape[3], uint64_t *version, texture_use use, void *owner, float **grad)
{
    pbdr_status st = add_param(b, suffix, kind, data, size, shape, version, use.lo, use.hi, owner, grad);
    if (st == PBDR_OK && use.no_grad)
        refuse_grad_of_last_param(b, use.no_grad);
    return st;
}

/* Mitsuba's `to_uv`: a 3x3 affine map of uv; a 4x4 transform gives its
 * upper-left 2x2 block and its translation column (Transform4f::extract()). */
static void set_uv_transform(texture *t, const double m[16])
{
    t->uv_transform[0] = (float)m[0], t->uv_transform[1] = (float)m[1], t->uv_transform[2] = (float)m[3];
    t->uv_transform[3] = (float)m[4], t->uv_transform[4] = (float)m[5], t->uv_transform[5] = (float)m[7];
}

/* v rounded to the nearest IEEE binary16 value (ties to even), as a float:
 * 11 significant bits, subnormals below 2^-14 in steps of 2^-24, infinite
 * from 65520 on. */
static float round_to_half(float v)
{
    float a = fabsf(v);
    if (a >= 65520.f)
        return copysignf(INFINITY, v);
    float step = 5.9604644775390625e-08f; /* 2^-24 */
    if (a >= 6.103515625e-05f) {         /* 2^-14 */
        int e;
        frexpf(a, &e);
        step = ldexpf(1.f, e - 11);
    }
    return copysignf(nearbyintf(a / step) * step, v);
}

/* Mitsuba's bitmap `format`: the storage precision. */
enum bitmap_format { FORMAT_AUTO, FORMAT_VARIANT, FORMAT_FLOAT16, FORMAT_FP16, FORMAT_UINT8 };

/* Mitsuba's `bitmap`. The image is converted to linear values as Mitsuba's
 * RGB variants store it: sRGB-encoded files (PNG) are decoded unless `raw`,
 * a gray image is broadcast, alpha is dropped; a scalar parameter reads the
 * luminance of an RGB image (Mitsuba's eval_1 of a colour bitmap). `format`
 * rounds the values as Mitsuba's storage would: uint8 quantises the file's
 * values (encoded ones before decoding, as Mitsuba decodes on lookup),
 * float16 rounds the linear values to half precision; auto and variant keep
 * them (auto stores 8-bit files as 8 bits, which the file's values are
 * exactly; a 16-bit PNG it would store in half precision is kept in float
 * here, within 2^-11 relative). pbdr stores floats, so every format stays
 * differentiable (Mitsuba's 8-bit storage is not). `accel` selects CUDA
 * texture units in Mitsuba and has no effect on the CPU, as in Mitsuba's
 * CPU variants. */
static pbdr_status build_bitmap(builder *b, xml_node *n, texture_use use, const texture **out)
{
    xml_query q = xml_query_begin(b->ctx, b->doc, n);
    const char *filename = xml_string(&q, "filename", NULL);
    static const char *const filters[] = {"bilinear", "nearest", NULL};
    static const char *const wraps[] = {"repeat", "mirror", "clamp", NULL};
    static const char *const formats[] = {"auto", "variant", "float16", "fp16", "uint8", NULL};
    int filter = xml_enum(&q, "filter_type", filters, "bilinear");
    int wrap = xml_enum(&q, "wrap_mode", wraps, "repeat");
    int format = xml_enum(&q, "format", formats, "auto");
    int raw = xml_bool(&q, "raw", 0);
    xml_bool(&q, "accel", 1);
    double uvm[16];
    xml_transform(&q, "to_uv", uvm);
    if (q.status == PBDR_OK && !filename)
        xml_query_fail(&q, PBDR_ERROR_PARSE, "the parameter 'filename' is required");
    pbdr_status st = xml_query_end(&q);
    if (st == PBDR_OK)
        st = check_children(b, n, NULL);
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
    texture *t = NULL;
    if ((st = add_texture(b, &t)) != PBDR_OK) {
        image_free(&img);
        return st;
    }
    t->kind = TEXTURE_BITMAP;
    t->channels = use.channels;
    t->width = img.width;
    t->height = img.height;
    t->filter = filter == 1 ? TEXTURE_NEAREST : TEXTURE_BILINEAR;
    t->wrap = wrap == 1 ? TEXTURE_MIRROR : (wrap == 2 ? TEXTURE_CLAMP : TEXTURE_REPEAT);
    set_uv_transform(t, uvm);
    size_t npix = (size_t)img.width * img.height;
    t->texels = malloc((size_t)use.channels * npix * sizeof(float));
    if (!t->texels) {
        image_free(&img);
        return pbdr_fail(b->ctx, PBDR_ERROR_OUT_OF_MEMORY, "%s:%d: texture: out of memory", n->file, n->line);
    }
    int c = img.channels;
    for (size_t i = 0; i < npix; i++) {
        float rgb[3];
        for (int k = 0; k < 3; k++) {
            float v = img.data[i * c + (c >= 3 ? k : 0)];
            if (format == FORMAT_UINT8)
                v = nearbyintf(clampf(v, 0.f, 1.f) * 255.f) / 255.f;
            if (img.srgb_encoded && !raw)
                v = srgb_to_linear(v);
            if (format == FORMAT_FLOAT16 || format == FORMAT_FP16)
                v = round_to_half(v);
            rgb[k] = v;
        }
        if (!(isfinite(rgb[0]) && isfinite(rgb[1]) && isfinite(rgb[2]))) {
            image_free(&img);
            return pbdr_fail(b->ctx, PBDR_ERROR_NUMERIC,
                             "%s:%d: texture 'bitmap': pixel %zu exceeds the range of format 'float16'", n->file,
                             n->line, i);
        }
        if (use.channels == 1)
            t->texels[i] = c >= 3 ? vlum(v3(rgb[0], rgb[1], rgb[2])) : rgb[0];
        else
            memcpy(t->texels + 3 * i, rgb, sizeof rgb);
    }
    b->sc->memory_bytes += (size_t)use.channels * npix * sizeof(float);
    image_free(&img);
    int shape[3] = {t->height, t->width, t->channels};
    *out = t;
    return add_use_param(b, "data", PBDR_PARAM_TEXTURE, t->texels, (size_t)t->channels * npix, shape, &t->version, use,
                         t, &t->grad);
}

/* Mitsuba's `checkerboard`: `color0` (default 0.4) and `color1` (0.2), each
 * a value or a texture of the same use, and `to_uv`. */
static pbdr_status build_checkerboard(builder *b, xml_node *n, texture_use use, const texture **out)
{
    texture *t = NULL;
    pbdr_status st = add_texture(b, &t);
    if (st != PBDR_OK)
        return st;
    t->kind = TEXTURE_CHECKERBOARD;
    t->channels = use.channels;
    xml_query q = xml_query_begin(b->ctx, b->doc, n);
    double uvm[16];
    xml_transform(&q, "to_uv", uvm);
    set_uv_transform(t, uvm);
    texture_use_param(b, &q, "color0", use, v3s(0.4f), &t->color0);
    texture_use_param(b, &q, "color1", use, v3s(0.2f), &t->color1);
    if ((st = xml_query_end(&q)) == PBDR_OK && (st = check_children(b, n, NULL)) == PBDR_OK)
        *out = t;
    return st;
}

/* Mitsuba's `mesh_attribute`: `name` (vertex_... or face_...) and `scale`.
 * Which meshes carry the attribute is known once every shape is built
 * (mesh_attributes_add_params). */
static pbdr_status build_mesh_attribute(builder *b, xml_node *n, texture_use use, const texture **out)
{
    xml_query q = xml_query_begin(b->ctx, b->doc, n);
    const char *name = xml_string(&q, "name", NULL);
    float scale = (float)xml_float(&q, "scale", 1.0);
    if (q.status == PBDR_OK && !name)
        xml_query_fail(&q, PBDR_ERROR_PARSE, "the parameter 'name' is required");
    if (q.status == PBDR_OK && strncmp(name, "vertex_", 7) != 0 && strncmp(name, "face_", 5) != 0)
        xml_query_fail(&q, PBDR_ERROR_PARSE, "the attribute name must start with 'vertex_' or 'face_', not '%.100s'",
                       name);
    pbdr_status st = xml_query_end(&q);
    if (st == PBDR_OK)
        st = check_children(b, n, NULL);
    if (st != PBDR_OK)
        return st;
    texture *t = NULL;
    if ((st = add_texture(b, &t)) != PBDR_OK)
        return st;
    t->kind = TEXTURE_MESH_ATTRIBUTE;
    t->channels = use.channels;
    t->scale = scale;
    if (!(t->attribute = strdup(name)))
        return pbdr_fail(b->ctx, PBDR_ERROR_OUT_OF_MEMORY, "out of memory");
    GROW(b->attribute_textures, b->attribute_texture_count, b->attribute_texture_cap);
    b->attribute_textures[b->attribute_texture_count++] = (struct attribute_texture){t, n};
    *out = t;
    return PBDR_OK;
}

/* The volume of a `volume` texture: a gridvolume (its voxels the parameter
 * `data`) or a constvolume (its `value` a constant, the parameter
 * `value.value`; its to_world only places its bounding box), under the
 * volume's key. */
static pbdr_status build_texture_volume(builder *b, xml_node *v, texture_use use, const texture **out)
{
    pbdr_status st;
    v->used = 1;
    if (v->type && strcmp(v->type, "constvolume") == 0) {
        xml_query q = xml_query_begin(b->ctx, b->doc, v);
        double m16[16];
        xml_transform(&q, "to_world", m16);
        if (texture_use_param(b, &q, "value", use, v3s(1.f), out) == PBDR_OK && (*out)->kind != TEXTURE_CONSTANT)
            xml_query_fail(&q, PBDR_ERROR_UNSUPPORTED,
                           "a constvolume in a volume texture takes a constant 'value', not a texture");
        if ((st = xml_query_end(&q)) != PBDR_OK)
            return st;
        return check_children(b, v, NULL);
    }
    if (!v->type || strcmp(v->type, "gridvolume") != 0)
        return node_fail(b, v, PBDR_ERROR_UNSUPPORTED, "unsupported volume type (supported: gridvolume, constvolume)");
    grid *g = NULL;
    if ((st = build_gridvolume(b, v, 0, &g)) != PBDR_OK)
        return st;
    texture *t = NULL;
    if ((st = check_children(b, v, NULL)) != PBDR_OK || (st = add_texture(b, &t)) != PBDR_OK) {
        grid_free(g);
        free(g);
        return st;
    }
    t->kind = TEXTURE_VOLUME;
    t->channels = use.channels;
    t->volume = g;
    *out = t;
    return add_use_param(b, "data", PBDR_PARAM_GRID, g->brick_data, grid_stored_floats(g),
                         g->res, &g->version, use, g, &g->grad);
}

/* Mitsuba's `volume` texture: the nested `volume` looked up at the hit's
 * world position. */
static pbdr_status build_volume(builder *b, xml_node *n, texture_use use, const texture **out)
{
    xml_query q = xml_query_begin(b->ctx, b->doc, n);
    pbdr_status st = xml_query_end(&q);
    if (st != PBDR_OK)
        return st;
    for (size_t i = 0; i < n->child_count; i++) {
        xml_child *c = &n->children[i];
        if (!c->name || strcmp(c->name, "volume") != 0)
            continue;
        if (strcmp(c->node->tag, "volume") != 0)
            return pbdr_fail(b->ctx, PBDR_ERROR_PARSE, "%s:%d: texture 'volume': 'volume' must be a volume, not a %s",
                             c->file, c->line, c->node->tag);
        if (c->is_ref)
            return pbdr_fail(b->ctx, PBDR_ERROR_UNSUPPORTED,
                             "%s:%d: texture 'volume': volumes cannot be shared through <ref>", c->file, c->line);
        if ((st = claim_child(b, c)) != PBDR_OK)
            return st;
        char saved[512];
        key_push(b, c->node, "volume", saved);
        if ((st = build_texture_volume(b, c->node, use, out)) != PBDR_OK)
            return st;
        if ((st = key_pop(b, c->node, "volume", saved)) != PBDR_OK)
            return st;
        return check_children(b, n, NULL);
    }
    return node_fail(b, n, PBDR_ERROR_PARSE, "needs a nested volume named 'volume'");
}

/* A texture node for a use, built once (references share it) with its
 * parameters under the builder's current key. */
/* Mitsuba's `rawconstant`: a value returned as given in every colour mode
 * (no spectral conversion), a float (broadcast to colours) or a 3-vector
 * (colours only: Mitsuba's eval_1 is not defined for it). */
static pbdr_status build_rawconstant(builder *b, xml_node *n, texture_use use, const texture **out)
{
    xml_query q = xml_query_begin(b->ctx, b->doc, n);
    int vector = 0;
    for (size_t i = 0; i < n->prop_count; i++)
        if (strcmp(n->props[i].name, "value") == 0)
            vector = n->props[i].type == XML_PROP_VECTOR || n->props[i].type == XML_PROP_POINT;
    double v[3] = {0.0, 0.0, 0.0};
    if (!xml_has(&q, "value"))
        xml_query_fail(&q, PBDR_ERROR_PARSE, "the parameter 'value' is required");
    else if (vector)
        xml_vec3(&q, "value", v, v);
    else
        v[0] = v[1] = v[2] = xml_float(&q, "value", 0.0);
    if (q.status == PBDR_OK && vector && use.channels == 1)
        xml_query_fail(&q, PBDR_ERROR_PARSE, "a 3D 'value' cannot feed a scalar parameter (as in Mitsuba)");
    for (int k = 0; k < use.channels && q.status == PBDR_OK; k++)
        if (!(v[k] >= use.lo && v[k] <= use.hi))
            xml_query_fail(&q, PBDR_ERROR_PARSE, "'value' must lie in [%g, %g]", use.lo, use.hi);
    pbdr_status st = xml_query_end(&q);
    if (st == PBDR_OK)
        st = check_children(b, n, NULL);
    if (st == PBDR_OK)
        st = constant_texture(b, use.channels, to_vec3(v), out);
    if (st == PBDR_OK) {
        texture *t = (texture *)*out;
        int shape[3] = {use.channels, 0, 0};
        st = add_use_param(b, "value", use.channels == 3 ? PBDR_PARAM_RGB : PBDR_PARAM_FLOAT, &t->value.x,
                           (size_t)use.channels, shape, &t->version, use, t, &t->grad);
    }
    return st;
}

static pbdr_status build_texture(builder *b, xml_node *n, texture_use use, const texture **out)
{
    if (n->object) {
        *out = n->object;
        if ((*out)->channels != use.channels)
            return node_fail(b, n, PBDR_ERROR_UNSUPPORTED,
                             "the texture is used both as a colour and as a scalar parameter");
        return PBDR_OK;
    }
    static const struct {
        const char *type;
        pbdr_status (*build)(builder *, xml_node *, texture_use, const texture **);
    } plugins[] = {
        {"bitmap", build_bitmap},
        {"checkerboard", build_checkerboard},
        {"mesh_attribute", build_mesh_attribute},
        {"volume", build_volume},
        {"rawconstant", build_rawconstant},
    };
    for (size_t i = 0; i < sizeof plugins / sizeof plugins[0]; i++)
        if (n->type && strcmp(n->type, plugins[i].type) == 0) {
            pbdr_status st = plugins[i].build(b, n, use, out);
            if (st == PBDR_OK) {
                n->object = (void *)*out;
                n->used = 1;
            }
            return st;
        }
    return node_fail(b, n, PBDR_ERROR_UNSUPPORTED,
                     "unsupported texture type (supported: bitmap, checkerboard, mesh_attribute, volume, "
                     "rawconstant)");
}

pbdr_status build_unused_texture(builder *b, xml_node *n)
{
    const texture *t;
    return build_texture(b, n, (texture_use){3, 0.f, INFINITY, NULL}, &t);
}

/* --------------------------------------------------------- mesh attributes */

static int attribute_feeds(const mesh_attribute *a, int channels)
{
    return a->channels == 1 || (a->channels == 3 && channels == 3);
}

/* Whether some mesh (of the world or of a shapegroup) has the attribute;
 * *fed: one with channels the texture's use reads. */
static int scene_has_attribute(const pbdr_scene *sc, const texture *t, int *fed)
{
    int found = 0;
    *fed = 0;
    for (size_t g = 0; g <= sc->group_count; g++) {
        const shape *shapes = g < sc->group_count ? sc->groups[g]->shapes : sc->shapes;
        size_t count = g < sc->group_count ? sc->groups[g]->shape_count : sc->shape_count;
        for (size_t i = 0; i < count; i++) {
            const mesh_attribute *a = shape_find_attribute(&shapes[i], t->attribute);
            if (a) {
                found = 1;
                *fed |= attribute_feeds(a, t->channels);
            }
        }
    }
    return found;
}

pbdr_status mesh_attributes_add_params(builder *b)
{
    pbdr_scene *sc = b->sc;
    for (size_t i = 0; i < sc->shape_count; i++) {
        shape *s = &sc->shapes[i];
        if (s->type != SHAPE_MESH || s->attribute_count == 0)
            continue;
        if (!(s->attribute_grad = calloc(s->attribute_count, sizeof *s->attribute_grad)))
            return pbdr_fail(b->ctx, PBDR_ERROR_OUT_OF_MEMORY, "out of memory");
        for (size_t k = 0; k < s->attribute_count; k++) {
            mesh_attribute *a = &s->attributes[k];
            size_t rows = mesh_attribute_is_face(a) ? s->face_count : s->vertex_count;
            char name[768];
            snprintf(name, sizeof name, "%s.%s", s->id, a->name);
            int shape3[3] = {(int)rows, a->channels, 0};
            pbdr_status st = params_add(b->ctx, &sc->params, name, PBDR_PARAM_ARRAY, a->data,
                                        rows * (size_t)a->channels, shape3, &s->attribute_version, -INFINITY,
                                        INFINITY, s, &s->attribute_grad[k], NULL);
            if (st != PBDR_OK)
                return st;
        }
    }
    for (size_t j = 0; j < b->attribute_texture_count; j++) {
        texture *t = b->attribute_textures[j].tex;
        const xml_node *n = b->attribute_textures[j].node;
        int fed;
        if (!scene_has_attribute(sc, t, &fed))
            return node_fail(b, n, PBDR_ERROR_PARSE, "no mesh of the scene has this attribute (it would read 0)");
        if (!fed)
            return node_fail(b, n, PBDR_ERROR_PARSE,
                             t->channels == 3 ? "a colour reads an attribute of 1 or 3 channels; the meshes' have "
                                                "others (it would read 0)"
                                              : "a scalar reads an attribute of 1 channel; the meshes' have more "
                                                "(it would read 0)");
        size_t count = 0;
        for (size_t i = 0; i < sc->shape_count; i++)
            count += shape_find_attribute(&sc->shapes[i], t->attribute) != NULL;
        if (count && !(t->attribute_grads = malloc(count * sizeof *t->attribute_grads)))
            return pbdr_fail(b->ctx, PBDR_ERROR_OUT_OF_MEMORY, "out of memory");
        for (size_t i = 0; i < sc->shape_count; i++) {
            shape *s = &sc->shapes[i];
            const mesh_attribute *a = shape_find_attribute(s, t->attribute);
            if (a)
                t->attribute_grads[t->attribute_grad_count++] = &s->attribute_grad[a - s->attributes];
        }
    }
    return PBDR_OK;
}

/* ------------------------------------------------------ texture parameters */

int param_given(const xml_query *q, const char *name)
{
    for (size_t i = 0; i < q->node->child_count; i++)
        if (q->node->children[i].name && strcmp(q->node->children[i].name, name) == 0)
            return 1;
    return xml_has(q, name);
}

/* The texture child c of the node q reads, built for `use` under the role
 * `role` (its traverse name). */
static pbdr_status texture_child(builder *b, xml_query *q, xml_child *c, const char *role, texture_use use,
                                 const texture **out)
{
    if (strcmp(c->node->tag, "texture") != 0)
        return xml_query_fail(q, PBDR_ERROR_PARSE, "line %d: '%s' must be a texture, not a %s", c->line, role,
                              c->node->tag);
    char saved[512];
    key_push(b, c->node, role, saved);
    pbdr_status st = claim_child(b, c);
    if (st == PBDR_OK)
        st = build_texture(b, c->node, use, out);
    if (st == PBDR_OK)
        st = key_pop(b, c->node, role, saved);
    if (st != PBDR_OK)
        q->status = st;
    return st;
}

pbdr_status texture_param_node(builder *b, xml_query *q, xml_child *c, const char *role, int channels, float lo,
                               float hi, const char *no_grad, const texture **out)
{
    return texture_child(b, q, c, role, (texture_use){channels, lo, hi, no_grad}, out);
}

static pbdr_status texture_use_param(builder *b, xml_query *q, const char *name, texture_use use, vec3 def,
                                     const texture **out)
{
    for (size_t i = 0; i < q->node->child_count; i++) {
        xml_child *c = &q->node->children[i];
        if (c->name && strcmp(c->name, name) == 0)
            return texture_child(b, q, c, name, use, out);
    }
    double v[3];
    if (use.channels == 3) {
        double d[3] = {def.x, def.y, def.z};
        /* a colour bounded by 1 is a reflectance, whose spectrum Mitsuba clamps to [0, 1] */
        if (use.hi <= 1.f)
            xml_reflectance(q, name, d, v);
        else
            xml_color(q, name, d, v);
    } else {
        v[0] = v[1] = v[2] = xml_float(q, name, def.x);
    }
    if (q->status != PBDR_OK)
        return q->status;
    for (int k = 0; k < use.channels; k++)
        if (!(v[k] >= use.lo && v[k] <= use.hi))
            return xml_query_fail(q, PBDR_ERROR_PARSE, "'%s' must lie in [%g, %g]", name, use.lo, use.hi);
    pbdr_status st = constant_texture(b, use.channels, to_vec3(v), out);
    if (st == PBDR_OK) {
        texture *t = (texture *)*out;
        char suffix[256];
        int shape[3] = {use.channels, 0, 0};
        snprintf(suffix, sizeof suffix, "%s.value", name);
        st = add_use_param(b, suffix, use.channels == 3 ? PBDR_PARAM_RGB : PBDR_PARAM_FLOAT, &t->value.x,
                           (size_t)use.channels, shape, &t->version, use, t, &t->grad);
    }
    return q->status = st;
}

pbdr_status texture_param(builder *b, xml_query *q, const char *name, int channels, vec3 def, float lo, float hi,
                          const char *no_grad, const texture **out)
{
    return texture_use_param(b, q, name, (texture_use){channels, lo, hi, no_grad}, def, out);
}

pbdr_status color_param(builder *b, xml_query *q, const char *name, vec3 def, float hi, const texture **out)
{
    return texture_param(b, q, name, 3, def, 0.f, hi, NULL, out);
}

pbdr_status float_param(builder *b, xml_query *q, const char *name, float def, float lo, float hi,
                        const texture **out)
{
    return texture_param(b, q, name, 1, v3s(def), lo, hi, NULL, out);
}

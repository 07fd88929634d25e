/* Loading textures and colour parameters (constants or nested textures). */
#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "core/image.h"
#include "load.h"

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

static pbdr_status build_bitmap(builder *b, xml_node *n, int channels, const texture **out)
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
    texture *t = NULL;
    if ((st = add_texture(b, &t)) != PBDR_OK) {
        image_free(&img);
        return st;
    }
    t->kind = TEXTURE_BITMAP;
    t->channels = channels;
    t->width = img.width;
    t->height = img.height;
    t->filter = filter == 1 ? TEXTURE_NEAREST : TEXTURE_BILINEAR;
    t->wrap = wrap == 1 ? TEXTURE_MIRROR : (wrap == 2 ? TEXTURE_CLAMP : TEXTURE_REPEAT);
    t->uv_transform[0] = (float)uvm[0], t->uv_transform[1] = (float)uvm[1], t->uv_transform[2] = (float)uvm[3];
    t->uv_transform[3] = (float)uvm[4], t->uv_transform[4] = (float)uvm[5], t->uv_transform[5] = (float)uvm[7];
    size_t npix = (size_t)img.width * img.height;
    t->texels = malloc((size_t)channels * npix * sizeof(float));
    if (!t->texels) {
        image_free(&img);
        return pbdr_fail(b->ctx, PBDR_ERROR_OUT_OF_MEMORY, "%s:%d: texture: out of memory", n->file, n->line);
    }
    /* Mitsuba converts sRGB-encoded images to linear unless raw is set; a
     * gray image is broadcast, alpha is dropped. A scalar parameter reads the
     * luminance of an RGB image (Mitsuba's eval_1 of a colour bitmap). */
    int c = img.channels;
    for (size_t i = 0; i < npix; i++) {
        float rgb[3];
        for (int k = 0; k < 3; k++) {
            float v = img.data[i * c + (c >= 3 ? k : 0)];
            if (img.srgb_encoded && !raw)
                v = srgb_to_linear(v);
            rgb[k] = v;
        }
        if (channels == 1)
            t->texels[i] = c >= 3 ? vlum(v3(rgb[0], rgb[1], rgb[2])) : rgb[0];
        else
            memcpy(t->texels + 3 * i, rgb, sizeof rgb);
    }
    b->sc->memory_bytes += (size_t)channels * npix * sizeof(float);
    image_free(&img);
    *out = t;
    return PBDR_OK;
}

pbdr_status build_texture(builder *b, xml_node *n, int channels, const texture **out)
{
    if (n->object) {
        *out = n->object;
        if ((*out)->channels != channels)
            return node_fail(b, n, PBDR_ERROR_UNSUPPORTED,
                             "the texture is used both as a colour and as a scalar parameter");
        return PBDR_OK;
    }
    pbdr_status st;
    if (n->type && strcmp(n->type, "bitmap") == 0)
        st = build_bitmap(b, n, channels, out);
    else
        return node_fail(b, n, PBDR_ERROR_UNSUPPORTED, "unsupported texture type (supported: bitmap)");
    if (st == PBDR_OK) {
        n->object = (void *)*out;
        n->used = 1;
    }
    return st;
}

/* A texture's texels as the parameter `<key>.data`. */
static pbdr_status add_texture_data_param(builder *b, texture *t, float lo, float hi, const char *no_grad)
{
    int shape[3] = {t->height, t->width, t->channels};
    pbdr_status st = add_param(b, "data", PARAM_TEXTURE, t->texels, (size_t)t->channels * t->width * t->height,
                               shape, &t->version, lo, hi, t, &t->grad);
    if (st == PBDR_OK && no_grad)
        refuse_grad_of_last_param(b, no_grad);
    return st;
}

pbdr_status build_unused_texture(builder *b, xml_node *n)
{
    const texture *t;
    pbdr_status st = build_texture(b, n, 3, &t);
    if (st == PBDR_OK && t->kind == TEXTURE_BITMAP)
        st = add_texture_data_param(b, (texture *)t, 0.f, INFINITY, NULL);
    return st;
}

int param_given(const xml_query *q, const char *name)
{
    for (size_t i = 0; i < q->node->child_count; i++)
        if (q->node->children[i].name && strcmp(q->node->children[i].name, name) == 0)
            return 1;
    return xml_has(q, name);
}

pbdr_status texture_param_node(builder *b, xml_query *q, xml_child *c, const char *role, int channels, float lo,
                               float hi, const char *no_grad, const texture **out)
{
    if (strcmp(c->node->tag, "texture") != 0)
        return xml_query_fail(q, PBDR_ERROR_PARSE, "line %d: '%s' must be a texture, not a %s", c->line, role,
                              c->node->tag);
    int fresh = c->node->object == NULL;
    char saved[512];
    key_push(b, c->node, role, saved);
    pbdr_status st = build_texture(b, c->node, channels, out);
    if (st == PBDR_OK && fresh && (*out)->kind == TEXTURE_BITMAP)
        st = add_texture_data_param(b, (texture *)*out, lo, hi, no_grad);
    if (st == PBDR_OK)
        st = key_pop(b, c->node, role, saved);
    if (st != PBDR_OK)
        q->status = st;
    return st;
}

pbdr_status texture_param(builder *b, xml_query *q, const char *name, int channels, vec3 def, float lo, float hi,
                          const char *no_grad, const texture **out)
{
    for (size_t i = 0; i < q->node->child_count; i++) {
        xml_child *c = &q->node->children[i];
        if (c->name && strcmp(c->name, name) == 0)
            return texture_param_node(b, q, c, name, channels, lo, hi, no_grad, out);
    }
    double v[3];
    if (channels == 3) {
        double d[3] = {def.x, def.y, def.z};
        /* a colour bounded by 1 is a reflectance, whose spectrum Mitsuba clamps to [0, 1] */
        if (hi <= 1.f)
            xml_reflectance(q, name, d, v);
        else
            xml_color(q, name, d, v);
    } else {
        v[0] = v[1] = v[2] = xml_float(q, name, def.x);
    }
    if (q->status != PBDR_OK)
        return q->status;
    for (int k = 0; k < channels; k++)
        if (!(v[k] >= lo && v[k] <= hi))
            return xml_query_fail(q, PBDR_ERROR_PARSE, "'%s' must lie in [%g, %g]", name, lo, hi);
    pbdr_status st = constant_texture(b, channels, to_vec3(v), out);
    if (st == PBDR_OK) {
        texture *t = (texture *)*out;
        char suffix[256];
        int shape[3] = {channels, 0, 0};
        snprintf(suffix, sizeof suffix, "%s.value", name);
        st = add_param(b, suffix, channels == 3 ? PARAM_RGB : PARAM_FLOAT, &t->value.x, (size_t)channels, shape,
                       &t->version, lo, hi, t, &t->grad);
        if (st == PBDR_OK && no_grad)
            refuse_grad_of_last_param(b, no_grad);
    }
    return q->status = st;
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

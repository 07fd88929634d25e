/* Loading emitter plugins. */
#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "core/image.h"
#include "load.h"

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

pbdr_status build_emitter(builder *b, xml_node *n, shape *attached)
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


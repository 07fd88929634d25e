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
    /* Mitsuba's Scene refuses a second one too ("Only one environment
     * emitter can be specified per scene"). */
    if (b->sc->environment)
        return node_fail(b, n, PBDR_ERROR_PARSE,
                         "only one environment emitter (constant or envmap) per scene, as in Mitsuba");
    b->sc->environment = e;
    return PBDR_OK;
}

/* Reads to_world (identity when absent) and its inverse into e. */
static void emitter_frame(xml_query *q, emitter *e)
{
    double m[16];
    xml_transform(q, "to_world", m);
    e->to_world = to_mat4(m);
    if (q->status == PBDR_OK && !mat4_inverse(&e->to_world, &e->to_local))
        xml_query_fail(q, PBDR_ERROR_PARSE, "'to_world' is singular");
    e->position = mat4_point(&e->to_world, v3s(0.f));
}

/* A nested texture under a name that takes a constant only: an error, as
 * Mitsuba's "cannot be spatially varying". */
static pbdr_status refuse_texture(builder *b, xml_query *q, const char *name)
{
    for (size_t i = 0; i < q->node->child_count; i++) {
        xml_child *c = &q->node->children[i];
        if (c->name && strcmp(c->name, name) == 0)
            return xml_query_fail(q, PBDR_ERROR_PARSE, "line %d: '%s' cannot be spatially varying (give a colour)",
                                  c->line, name);
    }
    (void)b;
    return q->status;
}

/* spot.cpp: intensity (constant), an optional texture (spatially varying),
 * cutoff_angle (default 20 degrees) and beam_width (default 3/4 of it). */
static pbdr_status build_spot(builder *b, xml_query *q, emitter *e)
{
    double one[3] = {1, 1, 1}, v[3];
    refuse_texture(b, q, "intensity");
    xml_color(q, "intensity", one, v);
    e->intensity = to_vec3(v);
    double cutoff = xml_float(q, "cutoff_angle", 20.0);
    double beam = xml_float(q, "beam_width", 0.75 * cutoff);
    emitter_frame(q, e);
    int textured = 0;
    for (size_t i = 0; i < q->node->child_count; i++)
        textured |= q->node->children[i].name && strcmp(q->node->children[i].name, "texture") == 0;
    if (q->status == PBDR_OK && xml_has(q, "texture"))
        return xml_query_fail(q, PBDR_ERROR_PARSE, "'texture' must be spatially varying (e.g. a bitmap)");
    if (q->status != PBDR_OK)
        return q->status;
    /* A texture maps the cone onto uv through tan(cutoff_angle), which needs
     * it below 90 degrees. */
    double cutoff_max = textured ? 90.0 : 180.0;
    if (!(cutoff > 0.0 && cutoff < cutoff_max))
        return xml_query_fail(q, PBDR_ERROR_PARSE, "'cutoff_angle' must lie in (0, %g) degrees%s", cutoff_max,
                              textured ? " with a texture" : "");
    if (!(beam > 0.0 && beam <= cutoff))
        return xml_query_fail(q, PBDR_ERROR_PARSE, "'beam_width' must lie in (0, cutoff_angle]");
    e->cutoff_angle = (float)cutoff;
    e->beam_width = (float)beam;
    pbdr_status st = add_param(b, "intensity.value", PBDR_PARAM_RGB, &e->intensity.x, 3, NULL, &e->version, 0.f,
                               INFINITY, e, &e->grad_value);
    if (st != PBDR_OK)
        return q->status = st;
    if (textured) {
        st = color_param(b, q, "texture", v3s(1.f), INFINITY, &e->spot_texture);
        if (st != PBDR_OK)
            return st;
        if (e->spot_texture->kind == TEXTURE_CONSTANT)
            return xml_query_fail(q, PBDR_ERROR_PARSE, "'texture' must be spatially varying (e.g. a bitmap)");
        if (texture_needs_surface(e->spot_texture))
            return xml_query_fail(q, PBDR_ERROR_UNSUPPORTED, "'texture' is looked up by uv alone: a bitmap or a "
                                  "checkerboard, not a mesh attribute or a volume");
    }
    /* The angles' derivatives need the falloff's linear ramp (beam_width <
     * cutoff_angle; equal angles make a hard edge) and no texture, whose
     * lookup would move with the cutoff: pbdr offers them only then. */
    if (!textured && beam < cutoff) {
        st = add_param(b, "cutoff_angle", PBDR_PARAM_FLOAT, &e->cutoff_angle, 1, NULL, &e->version, 1e-3f, 179.999f, e,
                       &e->grad_cutoff);
        if (st == PBDR_OK)
            st = add_param(b, "beam_width", PBDR_PARAM_FLOAT, &e->beam_width, 1, NULL, &e->version, 1e-3f, 179.999f, e,
                           &e->grad_beam);
        if (st != PBDR_OK)
            return q->status = st;
    }
    return q->status;
}

/* projector.cpp: an irradiance texture (its resolution gives the aspect),
 * scale, a field of view as a perspective camera's (parse_fov), to_world. */
static pbdr_status build_projector(builder *b, xml_query *q, emitter *e)
{
    float scale = (float)xml_float(q, "scale", 1.0);
    if (q->status == PBDR_OK && !(scale >= 0.f && isfinite(scale)))
        return xml_query_fail(q, PBDR_ERROR_PARSE, "'scale' must be a non-negative number");
    e->env_scale = scale;
    emitter_frame(q, e);
    pbdr_status st = color_param(b, q, "irradiance", v3s(1.f), INFINITY, &e->projector_image);
    if (st != PBDR_OK)
        return st;
    const texture *t = e->projector_image;
    if (texture_needs_surface(t))
        return xml_query_fail(q, PBDR_ERROR_UNSUPPORTED, "'irradiance' is looked up by uv alone: a value, a bitmap or "
                              "a checkerboard, not a mesh attribute or a volume");
    /* Texture::resolution() is 1 x 1 for everything but bitmaps. */
    double aspect = t->kind == TEXTURE_BITMAP ? (double)t->width / t->height : 1.0, tan_x;
    if (parse_fov(q, aspect, &tan_x) != PBDR_OK)
        return q->status;
    e->projector_tan_half_x = (float)tan_x;
    e->projector_aspect = (float)aspect;
    if ((st = add_param(b, "scale", PBDR_PARAM_FLOAT, &e->env_scale, 1, NULL, &e->version, 0.f, INFINITY, e,
                        &e->grad_scale)) != PBDR_OK)
        return q->status = st;
    return q->status;
}

pbdr_status emitters_finish(builder *b)
{
    pbdr_scene *sc = b->sc;
    /* Next-event estimation's choice of emitter (Mitsuba's emitter
     * distribution over sampling_weight; equal weights need no table). */
    double total = 0;
    int equal = 1;
    for (size_t i = 0; i < sc->emitter_count; i++) {
        total += sc->emitters[i]->sampling_weight;
        equal &= sc->emitters[i]->sampling_weight == sc->emitters[0]->sampling_weight;
    }
    if (sc->emitter_count && !(total > 0.0))
        return pbdr_fail(b->ctx, PBDR_ERROR_PARSE, "%s: the emitters' sampling weights sum to zero", b->doc->file);
    for (size_t i = 0; i < sc->emitter_count; i++)
        sc->emitters[i]->select_pdf = 1.f / (float)sc->emitter_count;
    if (!equal) {
        float *w = malloc(sc->emitter_count * sizeof *w);
        if (!w)
            return pbdr_fail(b->ctx, PBDR_ERROR_OUT_OF_MEMORY, "out of memory");
        for (size_t i = 0; i < sc->emitter_count; i++)
            w[i] = sc->emitters[i]->sampling_weight;
        pbdr_status st = distrib1d_build(b->ctx, &sc->emitter_pick, w, sc->emitter_count);
        free(w);
        if (st != PBDR_OK)
            return st;
        for (size_t i = 0; i < sc->emitter_count; i++) /* the probability the table picks it with */
            sc->emitters[i]->select_pdf = sc->emitter_pick.pmf[i];
    }
    /* The shape array no longer moves: point each area emitter at its shape. */
    for (size_t i = 0; i < sc->shape_count; i++)
        if (sc->shapes[i].emitter)
            sc->shapes[i].emitter->shape = &sc->shapes[i];
    xml_node *root = b->doc->root;
    for (size_t i = 0; i < root->child_count; i++) {
        xml_node *n = root->children[i].node;
        if (!root->children[i].is_ref && strcmp(n->tag, "emitter") == 0 && n->type && strcmp(n->type, "area") == 0 &&
            !n->object)
            return node_fail(b, n, PBDR_ERROR_PARSE,
                             "an area emitter must be attached to a shape: no shape references it (<ref id=.../>)");
    }
    return PBDR_OK;
}

static pbdr_status build_emitter_plugin(builder *b, xml_node *n, shape *attached);

pbdr_status build_emitter(builder *b, xml_node *n, shape *attached)
{
    /* A top-level area emitter with an id is built by the shape that
     * references it (emitters_finish reports it if none does). */
    if (!attached && n->type && strcmp(n->type, "area") == 0 && n->id)
        return PBDR_OK;
    if (attached && n->object)
        return pbdr_fail(b->ctx, PBDR_ERROR_PARSE,
                         "%s:%d: area emitter '%s' is attached to two shapes (Mitsuba allows one)", n->file, n->line,
                         n->id ? n->id : "");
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
    e->sampling_weight = (float)xml_float(&q, "sampling_weight", 1.0);
    if (q.status == PBDR_OK && !(e->sampling_weight >= 0.f && isfinite(e->sampling_weight)))
        return xml_query_fail(&q, PBDR_ERROR_PARSE, "'sampling_weight' must be a non-negative number");
    if (attached && strcmp(type, "area") != 0)
        return node_fail(b, n, PBDR_ERROR_PARSE, "only 'area' emitters can be attached to a shape");
    if (strcmp(type, "area") == 0) {
        if (!attached)
            return node_fail(b, n, PBDR_ERROR_PARSE,
                             "an area emitter must be nested inside a shape, or have an id a shape references");
        e->type = EMITTER_AREA;
        color_param(b, &q, "radiance", v3s(1.f), INFINITY, &e->radiance);
        e->shape = attached;
        attached->emitter = e;
    } else if (strcmp(type, "point") == 0) {
        e->type = EMITTER_POINT;
        double one[3] = {1, 1, 1};
        xml_color(&q, "intensity", one, v);
        e->intensity = to_vec3(v);
        add_param(b, "intensity.value", PBDR_PARAM_RGB, &e->intensity.x, 3, NULL, &e->version, 0.f, INFINITY, e,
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
        add_param(b, "irradiance.value", PBDR_PARAM_RGB, &e->irradiance.x, 3, NULL, &e->version, 0.f, INFINITY, e,
                  &e->grad_value);
        int has_tf = xml_transform(&q, "to_world", m);
        int has_dir = xml_vec3(&q, "direction", dz, v);
        if (has_tf && has_dir)
            return xml_query_fail(&q, PBDR_ERROR_PARSE, "give either 'direction' or 'to_world', not both");
        mat4 tf = to_mat4(m);
        e->direction = vnormalize(has_dir ? to_vec3(v) : mat4_vector(&tf, v3(0, 0, 1)));
        if (q.status == PBDR_OK && !(vlen(e->direction) > 0.f))
            return xml_query_fail(&q, PBDR_ERROR_PARSE, "'direction' must not be zero");
    } else if (strcmp(type, "spot") == 0) {
        e->type = EMITTER_SPOT;
        build_spot(b, &q, e);
    } else if (strcmp(type, "projector") == 0) {
        e->type = EMITTER_PROJECTOR;
        build_projector(b, &q, e);
    } else if (strcmp(type, "constant") == 0) {
        e->type = EMITTER_CONSTANT;
        double one[3] = {1, 1, 1};
        xml_color(&q, "radiance", one, v);
        e->constant_radiance = to_vec3(v);
        add_param(b, "radiance.value", PBDR_PARAM_RGB, &e->constant_radiance.x, 3, NULL, &e->version, 0.f, INFINITY, e,
                  &e->grad_value);
        if (q.status == PBDR_OK && (st = set_environment(b, n, e)) != PBDR_OK)
            return st;
    } else if (strcmp(type, "envmap") == 0) {
        e->type = EMITTER_ENVMAP;
        if (build_envmap(b, &q, e) == PBDR_OK) {
            int shape[3] = {e->env_height, e->env_width, 3};
            add_param(b, "data", PBDR_PARAM_TEXTURE, e->env_texels, 3 * (size_t)e->env_width * e->env_height, shape,
                      &e->version, 0.f, INFINITY, e, &e->grad_env);
            add_param(b, "scale", PBDR_PARAM_FLOAT, &e->env_scale, 1, NULL, &e->version, 0.f, INFINITY, e,
                      &e->grad_scale);
            if ((st = set_environment(b, n, e)) != PBDR_OK)
                return st;
        }
    } else {
        return node_fail(b, n, PBDR_ERROR_UNSUPPORTED,
                         "unsupported emitter type (supported: area, point, spot, projector, directional, constant, "
                         "envmap)");
    }
    if (q.status != PBDR_OK)
        return q.status;
    if ((st = xml_query_end(&q)) != PBDR_OK)
        return st;
    return check_children(b, n, NULL);
}


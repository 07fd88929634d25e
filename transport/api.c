/* The public scene and render entry points of pbdr.h. */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "core/abi.h"
#include "core/xml.h"
#include "render.h"
#include "scene.h"

void pbdr_scene_options_init_size(pbdr_scene_options *options, size_t size)
{
    const pbdr_scene_options defaults = {.size = sizeof defaults, .defines = NULL, .define_count = 0};
    abi_init(options, size, &defaults, sizeof defaults);
}

static pbdr_status scene_load(pbdr_context *ctx, const char *path, const char *xml, const char *base_dir,
                              const pbdr_scene_options *options, pbdr_scene **out)
{
    if (!ctx || !out)
        return PBDR_ERROR_INVALID_ARGUMENT;
    *out = NULL;
    pbdr_scene_options o;
    pbdr_scene_options_init(&o);
    pbdr_status st = options ? abi_read(ctx, "pbdr_scene_options", options, &o, sizeof o) : PBDR_OK;
    if (st != PBDR_OK)
        return st;
    options = &o;
    if (options->define_count && !options->defines)
        return pbdr_fail(ctx, PBDR_ERROR_INVALID_ARGUMENT, "define_count without defines");
    xml_define *defs = calloc(options->define_count + 1, sizeof *defs);
    if (!defs)
        return pbdr_fail(ctx, PBDR_ERROR_OUT_OF_MEMORY, "out of memory");
    for (size_t i = 0; i < options->define_count; i++) {
        defs[i].name = options->defines[i].name;
        defs[i].value = options->defines[i].value;
        if (!defs[i].name || !defs[i].value) {
            free(defs);
            return pbdr_fail(ctx, PBDR_ERROR_INVALID_ARGUMENT, "define %zu has no name or value", i);
        }
    }
    xml_document doc;
    st = path ? xml_parse_file(ctx, path, defs, options->define_count, &doc)
                          : xml_parse_string(ctx, xml, base_dir, defs, options->define_count, &doc);
    free(defs);
    if (st != PBDR_OK)
        return st;
    st = scene_build(ctx, &doc, out);
    xml_document_free(&doc);
    return st;
}

pbdr_status pbdr_scene_load_file(pbdr_context *ctx, const char *path, const pbdr_scene_options *options,
                                 pbdr_scene **out)
{
    if (!path)
        return pbdr_fail(ctx, PBDR_ERROR_INVALID_ARGUMENT, "no scene path");
    return scene_load(ctx, path, NULL, NULL, options, out);
}

pbdr_status pbdr_scene_load_string(pbdr_context *ctx, const char *xml, const char *base_dir,
                                   const pbdr_scene_options *options, pbdr_scene **out)
{
    if (!xml)
        return pbdr_fail(ctx, PBDR_ERROR_INVALID_ARGUMENT, "no scene text");
    return scene_load(ctx, NULL, xml, base_dir, options, out);
}

void pbdr_scene_release(pbdr_scene *scene)
{
    scene_free(scene);
}

static void scene_info(const pbdr_scene *sc, pbdr_scene_info *info)
{
    memset(info, 0, sizeof *info);
    info->size = sizeof *info;
    info->shapes = sc->shape_count;
    for (size_t i = 0; i < sc->shape_count; i++)
        info->triangles += sc->shapes[i].face_count;
    info->emitters = sc->emitter_count;
    info->sensors = sc->sensor_count;
    info->bsdfs = sc->bsdf_count;
    info->memory_bytes = sc->memory_bytes;
    if (sc->sensor_count) {
        info->width = sc->sensors[0].crop_w;
        info->height = sc->sensors[0].crop_h;
        info->spp = sc->sensors[0].spp;
    }
    info->max_depth = sc->integrator.max_depth;
    info->integrator = sc->integrator.name;
}

pbdr_status pbdr_scene_get_info(const pbdr_scene *sc, pbdr_scene_info *info)
{
    if (!sc || !info || abi_check_result(NULL, "pbdr_scene_info", info) != PBDR_OK)
        return PBDR_ERROR_INVALID_ARGUMENT;
    pbdr_scene_info full;
    scene_info(sc, &full);
    abi_write(info, &full, sizeof full);
    return PBDR_OK;
}

size_t pbdr_scene_describe(const pbdr_scene *sc, char *buf, size_t size)
{
    static const char *const shape_names[] = {"mesh",   "sphere",      "disk",        "cylinder",
                                               "sdfgrid", "linearcurve", "bsplinecurve", "instance"};
    static const char *const emitter_names[] = {"area",   "point", "directional", "constant",
                                                "envmap", "spot",  "projector"};
    static const char *const sensor_names[] = {"perspective", "thinlens", "orthographic"};
    char *text = NULL;
    size_t len = 0;
    FILE *f = open_memstream(&text, &len);
    if (!f)
        return 0;
    pbdr_scene_info info;
    scene_info(sc, &info);
    fprintf(f, "integrator: %s (max_depth %d, rr_depth %d%s)\n", sc->integrator.name, sc->integrator.max_depth,
            sc->integrator.rr_depth, sc->integrator.hide_emitters ? ", hide_emitters" : "");
    for (size_t i = 0; i < sc->sensor_count; i++) {
        const sensor *s = &sc->sensors[i];
        static const char *const filters[] = {"box", "tent", "gaussian", "mitchell", "catmullrom", "lanczos"};
        fprintf(f, "sensor %zu%s%s: %s, %dx%d film (crop %dx%d+%d+%d), %s filter radius %.2g, %d spp, seed %llu\n",
                i, s->id ? " " : "", s->id ? s->id : "", sensor_names[s->type], s->width, s->height, s->crop_w, s->crop_h, s->crop_x,
                s->crop_y, filters[s->filter], s->filter_radius, s->spp, (unsigned long long)s->seed);
    }
    for (size_t i = 0; i < sc->shape_count; i++) {
        const shape *s = &sc->shapes[i];
        fprintf(f, "shape %s: %s", s->id, shape_names[s->type]);
        if (s->type == SHAPE_MESH)
            fprintf(f, ", %zu vertices, %zu triangles%s%s", s->vertex_count, s->face_count,
                    s->normals ? ", normals" : "", s->uvs ? ", uvs" : "");
        if (shape_is_curve(s))
            fprintf(f, ", %zu control points, %zu segments", s->curve_point_count, s->curve_segment_count);
        if (s->type == SHAPE_INSTANCE) {
            fprintf(f, " of shapegroup %s (%zu shapes)\n", s->group->id, s->group->shape_count);
            continue;
        }
        const bsdf *b = s->bsdf;
        fprintf(f, ", area %.4g, bsdf %s%s%s", s->area, bsdf_name(b), b->type == BSDF_TWOSIDED ? " " : "",
                b->type == BSDF_TWOSIDED ? bsdf_name(b->twosided.front) : "");
        fprintf(f, "%s\n", s->emitter ? ", area emitter" : "");
    }
    for (size_t i = 0; i < sc->emitter_count; i++)
        fprintf(f, "emitter %zu%s%s: %s\n", i, sc->emitters[i]->id ? " " : "",
                sc->emitters[i]->id ? sc->emitters[i]->id : "", emitter_names[sc->emitters[i]->type]);
    fprintf(f, "totals: %zu shapes, %zu triangles, %zu emitters, %zu sensors, %zu BSDFs, %.1f MiB\n", info.shapes,
            info.triangles, info.emitters, info.sensors, info.bsdfs, (double)info.memory_bytes / (1 << 20));
    fclose(f);
    if (size > 0) {
        size_t n = len < size - 1 ? len : size - 1;
        memcpy(buf, text, n);
        buf[n] = '\0';
    }
    free(text);
    return len;
}

void pbdr_render_options_init_size(pbdr_render_options *options, size_t size)
{
    /* The scene's sensor 0, sample count and seed; all samples. */
    const pbdr_render_options defaults = {.size = sizeof defaults};
    abi_init(options, size, &defaults, sizeof defaults);
}

pbdr_status pbdr_render(pbdr_context *ctx, pbdr_scene *scene, const pbdr_render_options *options,
                        pbdr_image **out, pbdr_render_stats *stats)
{
    if (!ctx || !scene || !out)
        return PBDR_ERROR_INVALID_ARGUMENT;
    *out = NULL;
    pbdr_render_options o;
    pbdr_render_options_init(&o);
    pbdr_status st = options ? abi_read(ctx, "pbdr_render_options", options, &o, sizeof o) : PBDR_OK;
    if (st == PBDR_OK && stats)
        st = abi_check_result(ctx, "pbdr_render_stats", stats);
    if (st != PBDR_OK)
        return st;
    if (scene->sensor_count == 0)
        return pbdr_fail(ctx, PBDR_ERROR_INVALID_ARGUMENT, "the scene has no sensor to render");
    pbdr_status checked = params_check_accepted(ctx, &scene->params);
    if (checked != PBDR_OK)
        return checked;
    pbdr_image *img = NULL;
    if ((st = pbdr_image_create(ctx, 1, 1, 3, &img)) != PBDR_OK)
        return st;
    image rendered;
    pbdr_render_stats s = {.size = sizeof s};
    st = scene_prepare(ctx, scene);
    if (st == PBDR_OK)
        st = render_image(ctx, scene, &o, &rendered, &s);
    if (st != PBDR_OK) {
        pbdr_image_release(img);
        return st;
    }
    if (stats)
        abi_write(stats, &s, sizeof s);
    image_wrap_into(img, &rendered);
    *out = img;
    return PBDR_OK;
}

size_t pbdr_scene_param_count(const pbdr_scene *scene)
{
    return scene ? scene->params.count : 0;
}

pbdr_status pbdr_scene_param_info(const pbdr_scene *scene, size_t index, pbdr_param_info *out)
{
    if (!scene || !out || index >= scene->params.count || abi_check_result(NULL, "pbdr_param_info", out) != PBDR_OK)
        return PBDR_ERROR_INVALID_ARGUMENT;
    const param *p = &scene->params.items[index];
    pbdr_param_info info = {.size = sizeof info, .name = p->name, .kind = p->kind, .value_count = p->size,
                            .alias_count = p->alias_count, .aliases = (const char *const *)p->aliases,
                            .no_derivative = p->no_grad};
    memcpy(info.shape, p->shape, sizeof info.shape);
    abi_write(out, &info, sizeof info);
    return PBDR_OK;
}

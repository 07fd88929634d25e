/* Loading sensors with their film, reconstruction filter and sampler. */
#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "core/image.h"
#include "load.h"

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

pbdr_status build_sensor(builder *b, xml_node *n)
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

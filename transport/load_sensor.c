/* Loading sensors (perspective, thinlens, orthographic) with their film,
 * reconstruction filter and sampler. */
#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "camera.h"
#include "core/image.h"
#include "load.h"

/* ------------------------------------------------------------------ sensor */

/* A spectral response function (a sensor's or film's `srf`) exists for
 * Mitsuba's spectral variants only. */
static pbdr_status refuse_srf(builder *b, xml_node *n)
{
    int has = 0;
    for (size_t i = 0; i < n->prop_count; i++)
        has |= strcmp(n->props[i].name, "srf") == 0;
    for (size_t i = 0; i < n->child_count; i++)
        has |= n->children[i].name && strcmp(n->children[i].name, "srf") == 0;
    return has ? node_fail(b, n, PBDR_ERROR_UNSUPPORTED,
                           "spectral response functions ('srf') are not modelled: pbdr is an RGB renderer")
               : PBDR_OK;
}

static pbdr_status build_film(builder *b, xml_node *n, sensor *s)
{
    if (!n->type || strcmp(n->type, "hdrfilm") != 0)
        return node_fail(b, n, PBDR_ERROR_UNSUPPORTED, "unsupported film type (supported: hdrfilm)");
    pbdr_status st0 = refuse_srf(b, n);
    if (st0 != PBDR_OK)
        return st0;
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
        } else if (strcmp(ft, "mitchell") == 0) {
            s->filter = FILTER_MITCHELL;
            s->filter_radius = 2.f;
            s->filter_b = (float)xml_float(&fq, "B", 1.0 / 3.0);
            s->filter_c = (float)xml_float(&fq, "C", 1.0 / 3.0);
            if (fq.status == PBDR_OK && !(isfinite(s->filter_b) && isfinite(s->filter_c)))
                xml_query_fail(&fq, PBDR_ERROR_PARSE, "'B' and 'C' must be finite");
        } else if (strcmp(ft, "catmullrom") == 0) {
            s->filter = FILTER_CATMULLROM;
            s->filter_radius = 2.f;
            s->filter_b = 0.f;
            s->filter_c = 0.5f;
        } else if (strcmp(ft, "lanczos") == 0) {
            /* Mitsuba reads the number of lobes as an integer: the radius */
            s->filter = FILTER_LANCZOS;
            s->filter_radius = (float)xml_int(&fq, "lobes", 3);
        } else {
            return node_fail(b, f, PBDR_ERROR_UNSUPPORTED,
                             "unsupported filter (supported: box, tent, gaussian, mitchell, catmullrom, lanczos)");
        }
        if (fq.status == PBDR_OK && !(s->filter_radius > 0.f && s->filter_radius <= 6.f))
            xml_query_fail(&fq, PBDR_ERROR_PARSE, "the filter radius must lie in (0, 6] pixels");
        if ((st = xml_query_end(&fq)) != PBDR_OK)
            return st;
    }
    return PBDR_OK;
}

/* Mitsuba's samplers all estimate the same pixel integral; pbdr draws every
 * path from its own per-path generator whichever one the scene names (the
 * expectation is the same, the noise that of the independent sampler), and
 * takes the sample count each of them would take. */
static pbdr_status build_sampler(builder *b, xml_node *n, sensor *s)
{
    static const char *const types[] = {"independent", "stratified", "multijitter", "orthogonal", "ldsampler", NULL};
    int type = -1;
    for (int i = 0; n->type && types[i]; i++)
        if (strcmp(n->type, types[i]) == 0)
            type = i;
    if (type < 0)
        return node_fail(b, n, PBDR_ERROR_UNSUPPORTED,
                         "unsupported sampler (supported: independent, stratified, multijitter, orthogonal, ldsampler)");
    n->used = 1;
    xml_query q = xml_query_begin(b->ctx, b->doc, n);
    int64_t spp = xml_int(&q, "sample_count", 4);
    int64_t seed = xml_int(&q, "seed", 0);
    /* How the other samplers place their points: no effect on the expectation. */
    if (type == SAMPLER_STRATIFIED || type == SAMPLER_MULTIJITTER || type == SAMPLER_ORTHOGONAL)
        xml_bool(&q, "jitter", 1);
    if (type == SAMPLER_ORTHOGONAL) {
        int64_t strength = xml_int(&q, "strength", 2);
        if (q.status == PBDR_OK && strength < 1)
            return xml_query_fail(&q, PBDR_ERROR_PARSE, "'strength' must be positive");
    }
    if (q.status == PBDR_OK && (spp < 1 || spp > (1 << 24)))
        return xml_query_fail(&q, PBDR_ERROR_PARSE, "sample_count %lld is out of range (1 .. 2^24)", (long long)spp);
    if (q.status == PBDR_OK && (seed < 0 || seed > UINT32_MAX))
        return xml_query_fail(&q, PBDR_ERROR_PARSE, "seed %lld is out of range (0 .. 2^32 - 1)", (long long)seed);
    s->sampler = (sampler_type)type;
    s->spp = sensor_sample_count(s, (int)spp);
    s->seed = (uint64_t)seed;
    if (q.status == PBDR_OK && s->spp > (1 << 24))
        return xml_query_fail(&q, PBDR_ERROR_PARSE, "sample_count %lld rounds to %d, beyond 2^24", (long long)spp,
                              s->spp);
    return xml_query_end(&q);
}

pbdr_status build_top_level_sampler(builder *b, xml_node *n)
{
    sensor unused;
    memset(&unused, 0, sizeof unused);
    return build_sampler(b, n, &unused);
}

pbdr_status parse_fov(xml_query *q, double aspect, double *tan_half_x)
{
    double fov;
    if (xml_has(q, "fov") && xml_has(q, "focal_length"))
        return xml_query_fail(q, PBDR_ERROR_PARSE, "give either 'fov' or 'focal_length', not both");
    static const char *const axes[] = {"x", "y", "diagonal", "smaller", "larger", NULL};
    int axis;
    if (xml_has(q, "fov")) {
        fov = xml_float(q, "fov", 45.0);
        axis = xml_enum(q, "fov_axis", axes, "x");
    } else {
        /* A focal length on 35 mm film, as Mitsuba: the diagonal field of view. */
        const char *fl = xml_string(q, "focal_length", "50mm");
        char *end = NULL;
        double f = fl ? strtod(fl, &end) : 50.0;
        if (q->status == PBDR_OK && (!end || end == fl || (strcmp(end, "mm") != 0 && *end) || !(f > 0.0)))
            return xml_query_fail(q, PBDR_ERROR_PARSE, "'focal_length' must look like \"50mm\"");
        fov = 2.0 * atan(sqrt(36.0 * 36.0 + 24.0 * 24.0) / (2.0 * f)) * 180.0 / M_PI;
        axis = 2;
        if (xml_has(q, "fov_axis"))
            return xml_query_fail(q, PBDR_ERROR_PARSE, "'fov_axis' goes with 'fov', not 'focal_length'");
    }
    if (q->status != PBDR_OK)
        return q->status;
    if (!(fov > 0.0 && fov < 180.0))
        return xml_query_fail(q, PBDR_ERROR_PARSE, "the field of view must lie in (0, 180) degrees");
    /* Convert the field of view along the chosen axis into tan(fov_x / 2). */
    double t = tan(fov * M_PI / 360.0);
    if (axis == 3)
        axis = aspect > 1.0 ? 1 : 0;
    else if (axis == 4)
        axis = aspect > 1.0 ? 0 : 1;
    if (axis == 1)
        t *= aspect;
    else if (axis == 2)
        t /= sqrt(1.0 + 1.0 / (aspect * aspect));
    if (!(t > 0.0 && t < 1e7)) /* Mitsuba: the horizontal field of view must lie in (0, 180) */
        return xml_query_fail(q, PBDR_ERROR_PARSE, "the horizontal field of view must lie in (0, 180) degrees");
    *tan_half_x = t;
    return PBDR_OK;
}

/* Mitsuba's Transform4f::has_scale: the linear part's rows are not
 * orthonormal (to within 1e-3). */
static int transform_has_scale(const mat4 *m)
{
    for (int i = 0; i < 3; i++)
        for (int j = i; j < 3; j++) {
            double sum = 0;
            for (int k = 0; k < 3; k++)
                sum += m->m[4 * i + k] * m->m[4 * j + k];
            if (fabs(sum - (i == j ? 1.0 : 0.0)) > 1e-3)
                return 1;
        }
    return 0;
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
    static const char *const types[] = {"perspective", "thinlens", "orthographic", NULL};
    int type = -1;
    for (int i = 0; n->type && types[i]; i++)
        if (strcmp(n->type, types[i]) == 0)
            type = i;
    if (type < 0)
        return node_fail(b, n, PBDR_ERROR_UNSUPPORTED,
                         "unsupported sensor type (supported: perspective, thinlens, orthographic)");
    s->type = (sensor_type)type;
    pbdr_status st = refuse_srf(b, n);
    if (st != PBDR_OK)
        return st;
    int have_sampler = 0, have_film = 0;
    for (size_t i = 0; i < n->child_count; i++) {
        xml_node *c = n->children[i].node;
        const char *dup = NULL;
        if (strcmp(c->tag, "film") == 0)
            st = have_film++ ? (dup = "film", PBDR_OK) : build_film(b, c, s);
        else if (strcmp(c->tag, "sampler") == 0) /* nested, or a top-level one by <ref> */
            st = have_sampler++ ? (dup = "sampler", PBDR_OK) : build_sampler(b, c, s);
        else if (strcmp(c->tag, "medium") == 0)
            st = s->medium ? (dup = "medium", PBDR_OK) : build_medium(b, c, "medium", &s->medium);
        else
            st = pbdr_fail(b->ctx, PBDR_ERROR_UNSUPPORTED, "%s:%d: sensor does not take a nested %s", n->file,
                           n->children[i].line, c->tag);
        if (dup)
            st = pbdr_fail(b->ctx, PBDR_ERROR_PARSE, "%s:%d: a sensor takes one %s", n->file, n->children[i].line,
                           dup);
        if (st != PBDR_OK)
            return st;
    }
    xml_query q = xml_query_begin(b->ctx, b->doc, n);
    double m[16];
    xml_transform(&q, "to_world", m);
    s->to_world = to_mat4(m);
    /* Sensor: the shutter interval only matters for moving objects, which
     * pbdr scenes have none of. */
    double open = xml_float(&q, "shutter_open", 0.0), close = xml_float(&q, "shutter_close", 0.0);
    if (q.status == PBDR_OK && !(close >= open))
        return xml_query_fail(&q, PBDR_ERROR_PARSE, "'shutter_close' must not come before 'shutter_open'");
    s->near_clip = (float)xml_float(&q, "near_clip", 0.01);
    s->far_clip = (float)xml_float(&q, "far_clip", 10000.0);
    if (q.status == PBDR_OK && !(s->near_clip > 0.f && s->far_clip > s->near_clip && isfinite(s->far_clip)))
        return xml_query_fail(&q, PBDR_ERROR_PARSE, "clip planes need 0 < near_clip < far_clip");
    /* Every projective camera reads the focus distance; only a thin lens uses it. */
    s->focus_distance = (float)xml_float(&q, "focus_distance", s->far_clip);
    if (s->type != SENSOR_ORTHOGRAPHIC) {
        double t;
        if (parse_fov(&q, (double)s->width / s->height, &t) != PBDR_OK)
            return q.status;
        s->tan_half_x = (float)t;
        if (transform_has_scale(&s->to_world))
            return xml_query_fail(&q, PBDR_ERROR_PARSE, "'to_world' must not scale (as in Mitsuba)");
    }
    if (s->type == SENSOR_PERSPECTIVE) {
        s->principal_x = (float)xml_float(&q, "principal_point_offset_x", 0.0);
        s->principal_y = (float)xml_float(&q, "principal_point_offset_y", 0.0);
    }
    if (s->type == SENSOR_THINLENS) {
        if (q.status == PBDR_OK && !xml_has(&q, "aperture_radius"))
            return xml_query_fail(&q, PBDR_ERROR_PARSE, "the parameter 'aperture_radius' is required");
        double r = xml_float(&q, "aperture_radius", 0.0);
        if (q.status == PBDR_OK && !(r >= 0.0 && r < 1e30))
            return xml_query_fail(&q, PBDR_ERROR_PARSE, "'aperture_radius' must not be negative");
        /* thinlens.cpp replaces a zero radius by the float epsilon. */
        s->aperture_radius = r > 0.0 ? (float)r : 0x1p-24f;
        if (q.status == PBDR_OK && !(s->focus_distance > 0.f && isfinite(s->focus_distance)))
            return xml_query_fail(&q, PBDR_ERROR_PARSE, "'focus_distance' must be positive");
    }
    if (q.status != PBDR_OK)
        return q.status;
    mat4 inv;
    if (!mat4_inverse(&s->to_world, &inv))
        return xml_query_fail(&q, PBDR_ERROR_PARSE, "'to_world' is singular");
    s->cam_o = mat4_point(&s->to_world, v3s(0.f));
    s->cam_x = mat4_vector(&s->to_world, v3(1, 0, 0));
    s->cam_y = mat4_vector(&s->to_world, v3(0, 1, 0));
    s->cam_z = mat4_vector(&s->to_world, v3(0, 0, 1));
    return xml_query_end(&q);
}

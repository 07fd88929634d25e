/* Loading shapes: meshes from files, the built-in rectangle, cube, sphere and
 * disk, and what is nested in a shape (BSDF, area emitter, media). */
#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "core/mesh_io.h"
#include "edges.h"
#include "load.h"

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

pbdr_status build_shape(builder *b, xml_node *n)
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
            /* Nested, or a top-level area emitter referenced by id. */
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
pbdr_status shapes_prepare(pbdr_context *ctx, pbdr_scene *sc)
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
pbdr_status shapes_add_params(builder *b)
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


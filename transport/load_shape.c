/* Loading shapes: meshes from files (obj, ply, serialized), the built-in
 * rectangle, cube, sphere, disk and cylinder, SDF grids, linear and B-spline
 * curves, shapegroups and their instances, and what is nested in a shape
 * (BSDF, area emitter, media). */
#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "core/curve_io.h"
#include "core/mesh_io.h"
#include "edges.h"
#include "load.h"
#include "media/grid_io.h"
#include "sdfgrid.h"

/* ------------------------------------------------------------------ shapes */

static void mesh_from_data(shape *s, mesh_data *md)
{
    s->type = SHAPE_MESH;
    s->vertex_count = md->vertex_count;
    s->face_count = md->face_count;
    s->positions = md->positions;
    s->normals = md->normals;
    s->uvs = md->uvs;
    s->indices = md->indices;
    /* Colours live on as the vertex_color attribute. */
    s->attributes = md->attributes;
    s->attribute_count = md->attribute_count;
    free(md->colors);
    memset(md, 0, sizeof *md);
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

/* Mitsuba's cube: [-1,1]^3 as 6 faces of 4 vertices, each with the face's
 * outward normal, the uvs (0,1) (1,1) (1,0) (0,0) at its corners and the
 * triangles (0,1,2) (3,0,2), faces and corners in Mitsuba's order (cube.cpp),
 * so that textures land as they do there. Corner c is (+-1, +-1, +-1) with
 * bit k of c the sign of axis k. */
static void mesh_canonical_cube(mesh_data *md)
{
    static const int normals[6][3] = {{0, -1, 0}, {0, 1, 0}, {1, 0, 0}, {0, 0, 1}, {-1, 0, 0}, {0, 0, -1}};
    static const int corners[6][4] = {{1, 5, 4, 0}, {3, 2, 6, 7}, {1, 3, 7, 5},
                                      {5, 7, 6, 4}, {4, 6, 2, 0}, {3, 1, 0, 2}};
    static const float uvs[4][2] = {{0, 1}, {1, 1}, {1, 0}, {0, 0}};
    md->vertex_count = 24;
    md->face_count = 12;
    md->positions = malloc(72 * sizeof(float));
    md->normals = malloc(72 * sizeof(float));
    md->uvs = malloc(48 * sizeof(float));
    md->indices = malloc(36 * sizeof(uint32_t));
    if (!md->positions || !md->normals || !md->uvs || !md->indices)
        return;
    for (int f = 0; f < 6; f++) {
        for (int k = 0; k < 4; k++) {
            int vi = 4 * f + k, c = corners[f][k];
            for (int a = 0; a < 3; a++) {
                md->positions[3 * vi + a] = c >> a & 1 ? 1.f : -1.f;
                md->normals[3 * vi + a] = (float)normals[f][a];
            }
            md->uvs[2 * vi] = uvs[k][0];
            md->uvs[2 * vi + 1] = uvs[k][1];
        }
        uint32_t *t = md->indices + 6 * f, v = 4 * (uint32_t)f;
        t[0] = v, t[1] = v + 1, t[2] = v + 2;
        t[3] = v + 3, t[4] = v, t[5] = v + 2;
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
    if (s->type == SHAPE_CYLINDER) {
        /* Mitsuba's 2 pi r L, with r and L the lengths of to_world's x and z axes */
        s->area = 2.f * PI_F * s->radius * s->length;
        return PBDR_OK;
    }
    if (s->type == SHAPE_SDFGRID || s->type == SHAPE_INSTANCE || shape_is_curve(s)) {
        /* none can emit (Mitsuba: surface_area() = 0 for the SDF grid, not implemented for curves) */
        s->area = 0.f;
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

static double det3(const mat4 *m)
{
    const double *a = m->m;
    return a[0] * (a[5] * a[10] - a[6] * a[9]) - a[1] * (a[4] * a[10] - a[6] * a[8]) +
           a[2] * (a[4] * a[9] - a[5] * a[8]);
}

static double dlen3(double x, double y, double z) { return sqrt(x * x + y * y + z * z); }

/* An affine map by its columns (the images of x, y, z) and translation. */
static mat4 mat4_from_columns(const double cx[3], const double cy[3], const double cz[3], const double t[3])
{
    mat4 m = mat4_identity();
    for (int i = 0; i < 3; i++) {
        m.m[4 * i] = cx[i];
        m.m[4 * i + 1] = cy[i];
        m.m[4 * i + 2] = cz[i];
        m.m[4 * i + 3] = t[i];
    }
    return m;
}

/* Sphere: Mitsuba's to_world * translate(center) * scale(radius), its centre
 * and radius read back from it; a mirroring transform (or a negative radius)
 * turns the normals inwards, as Mitsuba's S[0][0] <= 0 test does. */
static pbdr_status sphere_from_params(xml_query *q, const mat4 *tf, shape *s)
{
    double zero[3] = {0, 0, 0}, c[3];
    xml_vec3(q, "center", zero, c);
    double r = xml_float(q, "radius", 1.0);
    double cx[3] = {r, 0, 0}, cy[3] = {0, r, 0}, cz[3] = {0, 0, r};
    mat4 local = mat4_from_columns(cx, cy, cz, c);
    s->type = SHAPE_SPHERE;
    s->to_world = mat4_mul(tf, &local);
    s->center = mat4_point(&s->to_world, v3s(0.f));
    s->radius = vlen(mat4_vector(&s->to_world, v3(1, 0, 0)));
    if (det3(&s->to_world) < 0.0)
        s->flip_normals = !s->flip_normals;
    int invertible = mat4_inverse(&s->to_world, &s->to_object);
    if (q->status == PBDR_OK && (!(s->radius > 0.f && isfinite(s->radius)) || !invertible))
        return xml_query_fail(q, PBDR_ERROR_PARSE, "the sphere's radius must be nonzero (and to_world invertible)");
    return q->status;
}

/* Cylinder: Mitsuba's to_world * translate(p0) * to_frame(Frame(d / |d|)) *
 * scale(radius, radius, |d|) with d = p1 - p0, the frame's tangents those of
 * frame_from_normal (Mitsuba's coordinate_system), so that uv's phi starts
 * where Mitsuba's does. Radius and length are the lengths of the result's x
 * and z axes; a mirroring transform flips the normals (Mitsuba's S[0][0] <= 0). */
static pbdr_status cylinder_from_params(xml_query *q, const mat4 *tf, shape *s)
{
    double zero[3] = {0, 0, 0}, up[3] = {0, 0, 1}, p0[3], p1[3];
    double r = xml_float(q, "radius", 1.0);
    xml_vec3(q, "p0", zero, p0);
    xml_vec3(q, "p1", up, p1);
    if (q->status != PBDR_OK)
        return q->status;
    double d[3] = {p1[0] - p0[0], p1[1] - p0[1], p1[2] - p0[2]}, len = dlen3(d[0], d[1], d[2]);
    if (!(len > 0.0) || !(r != 0.0))
        return xml_query_fail(q, PBDR_ERROR_PARSE, "the cylinder needs p0 != p1 and a nonzero radius");
    double n[3] = {d[0] / len, d[1] / len, d[2] / len};
    double sign = copysign(1.0, n[2]), a = -1.0 / (sign + n[2]), bb = n[0] * n[1] * a;
    double ts[3] = {1.0 + sign * n[0] * n[0] * a, sign * bb, -sign * n[0]}, tt[3] = {bb, sign + n[1] * n[1] * a, -n[1]};
    double cx[3] = {ts[0] * r, ts[1] * r, ts[2] * r}, cy[3] = {tt[0] * r, tt[1] * r, tt[2] * r},
           cz[3] = {n[0] * len, n[1] * len, n[2] * len};
    mat4 local = mat4_from_columns(cx, cy, cz, p0);
    s->type = SHAPE_CYLINDER;
    s->to_world = mat4_mul(tf, &local);
    s->radius = vlen(mat4_vector(&s->to_world, v3(1, 0, 0)));
    s->length = vlen(mat4_vector(&s->to_world, v3(0, 0, 1)));
    if (det3(&s->to_world) < 0.0)
        s->flip_normals = !s->flip_normals;
    if (!mat4_inverse(&s->to_world, &s->to_object) || !(s->radius > 0.f && s->length > 0.f) ||
        !isfinite(s->radius * s->length))
        return xml_query_fail(q, PBDR_ERROR_PARSE, "the cylinder's to_world is singular");
    return PBDR_OK;
}

/* SDF grid: a one-channel .vol grid over the unit cube of to_world. */
static pbdr_status sdfgrid_from_params(builder *b, xml_query *q, const mat4 *tf, shape *s)
{
    const char *filename = xml_string(q, "filename", NULL);
    static const char *const modes[] = {"analytic", "smooth", NULL};
    int smooth = xml_enum(q, "normals", modes, "smooth") == 1;
    if (q->status == PBDR_OK && !filename)
        xml_query_fail(q, PBDR_ERROR_PARSE, "the parameter 'filename' is required (a .vol grid of SDF values)");
    if (q->status != PBDR_OK)
        return q->status;
    s->type = SHAPE_SDFGRID;
    s->to_world = *tf;
    if (!mat4_inverse(tf, &s->to_object))
        return xml_query_fail(q, PBDR_ERROR_PARSE, "'to_world' is singular");
    char *path = xml_resolve_path(b->doc, filename);
    grid g;
    pbdr_status st = grid_load_vol(b->ctx, path, &g, NULL, NULL);
    int loaded = st == PBDR_OK;
    float *values = NULL;
    if (st == PBDR_OK && g.channels != 1)
        st = pbdr_fail(b->ctx, PBDR_ERROR_PARSE, "%s: %d channels, an SDF grid has 1", path, g.channels);
    if (st == PBDR_OK) {
        size_t count = (size_t)g.res[0] * (size_t)g.res[1] * (size_t)g.res[2];
        if (!(values = malloc(count * sizeof *values)))
            st = pbdr_fail(b->ctx, PBDR_ERROR_OUT_OF_MEMORY, "%s: out of memory", path);
        for (int z = 0; z < g.res[2] && values; z++)
            for (int y = 0; y < g.res[1]; y++)
                for (int x = 0; x < g.res[0]; x++)
                    grid_voxel(&g, g.origin[0] + x, g.origin[1] + y, g.origin[2] + z,
                               values + x + (size_t)g.res[0] * (y + (size_t)g.res[1] * z));
    }
    if (st == PBDR_OK) {
        st = sdf_grid_create(b->ctx, g.res, values, tf, smooth, &s->sdf);
        if (st != PBDR_OK)
            pbdr_error_prefix(b->ctx, "%s", path);
        b->sc->memory_bytes += s->sdf ? s->sdf->voxel_count * 28 + (size_t)g.res[0] * g.res[1] * g.res[2] * 4 : 0;
    }
    if (loaded)
        grid_free(&g);
    free(values);
    free(path);
    if (st != PBDR_OK)
        pbdr_error_prefix(b->ctx, "%s:%d: shape 'sdfgrid'", q->node->file, q->node->line);
    return st;
}

/* linearcurve / bsplinecurve: the curve file's control points, positions
 * through to_world and radii as they are (as Mitsuba: "the control points'
 * radii are invariant to this transformation"), and one segment per 2 or 4
 * consecutive points of each curve. */
static pbdr_status curve_from_file(builder *b, xml_query *q, const char *type, const mat4 *tf, shape *s)
{
    xml_node *n = q->node;
    int linear = type[0] == 'l';
    const char *filename = xml_string(q, "filename", NULL);
    if (q->status == PBDR_OK && !filename)
        xml_query_fail(q, PBDR_ERROR_PARSE, "the parameter 'filename' is required (a text file of control points)");
    if (q->status != PBDR_OK)
        return q->status;
    s->type = linear ? SHAPE_LINEAR_CURVE : SHAPE_BSPLINE_CURVE;
    s->to_world = *tf;
    if (!mat4_inverse(tf, &s->to_object))
        return xml_query_fail(q, PBDR_ERROR_PARSE, "'to_world' is singular");
    char *path = xml_resolve_path(b->doc, filename);
    if (!path)
        return pbdr_fail(b->ctx, PBDR_ERROR_OUT_OF_MEMORY, "out of memory");
    curve_data cd;
    size_t order = linear ? 2 : 4;
    pbdr_status st = curve_load_text(b->ctx, path, order, &cd);
    free(path);
    if (st != PBDR_OK) {
        pbdr_error_prefix(b->ctx, "%s:%d: shape '%s'", n->file, n->line, type);
        return st;
    }
    size_t segments = cd.point_count - cd.curve_count * (order - 1);
    s->curve_segments = malloc(segments * sizeof *s->curve_segments);
    if (!s->curve_segments) {
        curve_data_free(&cd);
        return pbdr_fail(b->ctx, PBDR_ERROR_OUT_OF_MEMORY, "out of memory");
    }
    size_t k = 0;
    for (size_t c = 0; c < cd.curve_count; c++)
        for (size_t i = cd.curve_first[c]; i + order <= cd.curve_first[c + 1]; i++)
            s->curve_segments[k++] = (uint32_t)i;
    s->curve_segment_count = segments;
    s->curve_point_count = cd.point_count;
    s->curve_points = cd.points;
    cd.points = NULL;
    curve_data_free(&cd);
    for (size_t i = 0; i < s->curve_point_count; i++) {
        float *p = s->curve_points + 4 * i;
        vec3 w = mat4_point(tf, v3(p[0], p[1], p[2]));
        if (!visfinite(w))
            return node_fail(b, n, PBDR_ERROR_NUMERIC, "a control point is not finite after to_world");
        p[0] = w.x, p[1] = w.y, p[2] = w.z;
    }
    b->sc->memory_bytes += s->curve_point_count * 8 * sizeof(float) + segments * sizeof(uint32_t);
    return PBDR_OK;
}

/* obj / ply / serialized: the file's mesh with the mesh plugins' options. */
static pbdr_status mesh_from_file(builder *b, xml_query *q, const char *type, const mat4 *tf, shape *s)
{
    xml_node *n = q->node;
    int is_obj = strcmp(type, "obj") == 0, is_ply = strcmp(type, "ply") == 0;
    const char *filename = xml_string(q, "filename", NULL);
    int face_normals = xml_bool(q, "face_normals", 0);
    /* obj flips v by default (OBJ's origin is bottom-left), ply only on request; serialized has no such option */
    int flip_tex = is_obj || is_ply ? xml_bool(q, "flip_tex_coords", is_obj) : 0;
    int64_t shape_index = is_obj || is_ply ? 0 : xml_int(q, "shape_index", 0);
    if (q->status == PBDR_OK && !filename)
        xml_query_fail(q, PBDR_ERROR_PARSE, "the parameter 'filename' is required");
    if (q->status == PBDR_OK && shape_index < 0)
        xml_query_fail(q, PBDR_ERROR_PARSE, "shape_index must be nonnegative");
    if (q->status != PBDR_OK)
        return q->status;
    char *path = xml_resolve_path(b->doc, filename);
    mesh_data md;
    pbdr_status st = is_obj ? mesh_load_obj(b->ctx, path, &md)
                   : is_ply ? mesh_load_ply(b->ctx, path, &md)
                            : mesh_load_serialized(b->ctx, path, shape_index, &md);
    free(path);
    if (st != PBDR_OK) {
        pbdr_error_prefix(b->ctx, "%s:%d: shape '%s'", n->file, n->line, type);
        return st;
    }
    if (md.face_count == 0) {
        mesh_data_free(&md);
        return node_fail(b, n, PBDR_ERROR_PARSE, "the mesh has no faces");
    }
    /* A serialized file's face-normals flag (md.face_normals) is not applied:
     * Mitsuba 3 reads versions 3 and 4 without it (serialized.cpp load_legacy). */
    if (face_normals) {
        free(md.normals);
        md.normals = NULL;
    }
    if (flip_tex && md.uvs)
        for (size_t i = 0; i < md.vertex_count; i++)
            md.uvs[2 * i + 1] = 1.f - md.uvs[2 * i + 1];
    mesh_from_data(s, &md);
    b->sc->memory_bytes += s->vertex_count * 8 * sizeof(float) + s->face_count * 3 * sizeof(uint32_t);
    if (!s->normals && !face_normals && (st = mesh_compute_normals(b->ctx, s)) != PBDR_OK)
        return st;
    if ((st = mesh_transform(b, s, tf)) != PBDR_OK)
        return st;
    return mesh_check_finite(b, n, s);
}

/* rectangle / cube: Mitsuba's canonical meshes. */
static pbdr_status mesh_builtin(builder *b, xml_query *q, const char *type, const mat4 *tf, shape *s)
{
    int face_normals = xml_bool(q, "face_normals", 0);
    if (q->status != PBDR_OK)
        return q->status;
    mesh_data md;
    memset(&md, 0, sizeof md);
    if (type[0] == 'r')
        mesh_canonical_rectangle(&md);
    else
        mesh_canonical_cube(&md);
    if (!md.positions || !md.normals || !md.uvs || !md.indices) {
        mesh_data_free(&md);
        return pbdr_fail(b->ctx, PBDR_ERROR_OUT_OF_MEMORY, "out of memory");
    }
    if (face_normals) {
        free(md.normals);
        md.normals = NULL;
    }
    mesh_from_data(s, &md);
    return mesh_transform(b, s, tf);
}

/* The default BSDF Mitsuba gives a shape without one: diffuse 0.5, or
 * diffuse 0 (black) when the shape is an emitter. */
static pbdr_status default_bsdf(builder *b, int emitting, const bsdf **out)
{
    bsdf **slot = emitting ? &b->default_emitter_bsdf : &b->default_bsdf;
    if (!*slot) {
        pbdr_status st = add_bsdf(b, slot);
        if (st != PBDR_OK)
            return st;
        (*slot)->type = BSDF_DIFFUSE;
        (*slot)->flags = BSDF_FLAG_SMOOTH;
        if ((st = constant_texture(b, 3, v3s(emitting ? 0.f : 0.5f), &(*slot)->diffuse.reflectance)) != PBDR_OK)
            return st;
    }
    *out = *slot;
    return PBDR_OK;
}

/* The nested or referenced BSDF, area emitter and media of a shape. */
static pbdr_status shape_children(builder *b, xml_node *n, shape *s, int in_group)
{
    pbdr_status st;
    const char *type = n->type ? n->type : "";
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
            if (in_group)
                return pbdr_fail(b->ctx, PBDR_ERROR_UNSUPPORTED,
                                 "%s:%d: a shape inside a shapegroup cannot be an emitter (as in Mitsuba, instanced "
                                 "emitters are not supported)",
                                 n->file, c->line);
            if (s->type == SHAPE_SDFGRID || shape_is_curve(s))
                return pbdr_fail(b->ctx, PBDR_ERROR_UNSUPPORTED, "%s:%d: %s cannot be an area emitter (as in Mitsuba)",
                                 n->file, c->line, s->type == SHAPE_SDFGRID ? "an sdfgrid" : "a curve");
            if (s->emitter)
                return pbdr_fail(b->ctx, PBDR_ERROR_PARSE, "%s:%d: shape '%s' has more than one emitter",
                                 n->file, c->line, s->id);
            /* Nested, or a top-level area emitter referenced by id. */
            if ((st = build_emitter(b, c->node, s)) != PBDR_OK)
                return st;
        } else if (strcmp(tag, "medium") == 0) {
            int interior = c->name && strcmp(c->name, "interior") == 0;
            if (!interior && !(c->name && strcmp(c->name, "exterior") == 0))
                return pbdr_fail(b->ctx, PBDR_ERROR_PARSE,
                                 "%s:%d: a shape's medium must be named 'interior' or 'exterior'", n->file, c->line);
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
    return s->bsdf ? PBDR_OK : default_bsdf(b, s->emitter != NULL, &s->bsdf);
}

/* One shape plugin (not a shapegroup or an instance) into *arr: the world's
 * shapes, or a group's (in_group). */
static pbdr_status build_one_shape(builder *b, xml_node *n, shape **arr, size_t *count, size_t *cap, int in_group)
{
    GROW(*arr, *count, *cap);
    shape *s = &(*arr)[(*count)++];
    memset(s, 0, sizeof *s);
    n->used = 1;
    const char *type = n->type ? n->type : "";
    char genname[64];
    snprintf(genname, sizeof genname, "%s_%zu", n->type ? n->type : "shape", *count - 1);
    if (!(s->id = strdup(n->id ? n->id : genname)))
        return pbdr_fail(b->ctx, PBDR_ERROR_OUT_OF_MEMORY, "out of memory");
    s->to_world = s->to_object = mat4_identity();
    xml_query q = xml_query_begin(b->ctx, b->doc, n);
    double m[16];
    xml_transform(&q, "to_world", m);
    mat4 tf = to_mat4(m);
    int is_sdf = strcmp(type, "sdfgrid") == 0;
    int is_curve = strcmp(type, "linearcurve") == 0 || strcmp(type, "bsplinecurve") == 0;
    /* Mitsuba's sdfgrid and curves have no flip_normals */
    s->flip_normals = is_sdf || is_curve ? 0 : xml_bool(&q, "flip_normals", 0);
    pbdr_status st;
    if (strcmp(type, "obj") == 0 || strcmp(type, "ply") == 0 || strcmp(type, "serialized") == 0)
        st = mesh_from_file(b, &q, type, &tf, s);
    else if (strcmp(type, "rectangle") == 0 || strcmp(type, "cube") == 0)
        st = mesh_builtin(b, &q, type, &tf, s);
    else if (strcmp(type, "sphere") == 0)
        st = sphere_from_params(&q, &tf, s);
    else if (strcmp(type, "cylinder") == 0)
        st = cylinder_from_params(&q, &tf, s);
    else if (is_sdf)
        st = sdfgrid_from_params(b, &q, &tf, s);
    else if (is_curve)
        st = curve_from_file(b, &q, type, &tf, s);
    else if (strcmp(type, "disk") == 0) {
        s->type = SHAPE_DISK;
        s->to_world = tf;
        st = mat4_inverse(&tf, &s->to_object) ? PBDR_OK : node_fail(b, n, PBDR_ERROR_PARSE, "'to_world' is singular");
        s->disk_normal = vnormalize(mat4_normal(&s->to_object, v3(0, 0, 1)));
    } else if (strcmp(type, "shapegroup") == 0 || strcmp(type, "instance") == 0) {
        return node_fail(b, n, PBDR_ERROR_UNSUPPORTED,
                         in_group ? "a shapegroup cannot hold a shapegroup or an instance (nested instancing, as in "
                                    "Mitsuba)"
                                  : "a shapegroup or instance cannot stand here");
    } else {
        return node_fail(b, n, PBDR_ERROR_UNSUPPORTED,
                         "unsupported shape type (supported: obj, ply, serialized, rectangle, cube, sphere, disk, "
                         "cylinder, sdfgrid, linearcurve, bsplinecurve, shapegroup, instance)");
    }
    if (st != PBDR_OK)
        return st;
    if ((st = xml_query_end(&q)) != PBDR_OK || (st = shape_children(b, n, s, in_group)) != PBDR_OK)
        return st;
    return shape_compute_area(b->ctx, s);
}

/* A shapegroup (built once; instances and the scene reach it by its node). */
static pbdr_status build_shapegroup(builder *b, xml_node *n, shape_group **out)
{
    if (n->object) {
        *out = n->object;
        return PBDR_OK;
    }
    pbdr_scene *sc = b->sc;
    n->used = 1;
    xml_query q = xml_query_begin(b->ctx, b->doc, n);
    if (xml_has(&q, "to_world"))
        return xml_query_fail(&q, PBDR_ERROR_PARSE, "a shapegroup has no 'to_world' (give it to its instances)");
    pbdr_status st = xml_query_end(&q);
    if (st != PBDR_OK)
        return st;
    GROW(sc->groups, sc->group_count, b->group_cap);
    shape_group *g = calloc(1, sizeof *g);
    if (!g)
        return pbdr_fail(b->ctx, PBDR_ERROR_OUT_OF_MEMORY, "out of memory");
    sc->groups[sc->group_count++] = g;
    char genname[64];
    snprintf(genname, sizeof genname, "shapegroup_%zu", sc->group_count - 1);
    if (!(g->id = strdup(n->id ? n->id : genname)))
        return pbdr_fail(b->ctx, PBDR_ERROR_OUT_OF_MEMORY, "out of memory");
    n->object = g;
    size_t cap = 0;
    for (size_t i = 0; i < n->child_count; i++) {
        xml_child *c = &n->children[i];
        if (strcmp(c->node->tag, "shape") != 0 || c->is_ref)
            return pbdr_fail(b->ctx, PBDR_ERROR_UNSUPPORTED, "%s:%d: a shapegroup holds only nested shapes, not a %s%s",
                             n->file, c->line, c->is_ref ? "reference to a " : "", c->node->tag);
        /* Parameter keys follow Mitsuba's traversal: <group>.<member id>. */
        char saved[512];
        memcpy(saved, b->key, sizeof saved);
        if (c->node->id)
            snprintf(b->key, sizeof b->key, "%s.%s", saved, c->node->id);
        else
            snprintf(b->key, sizeof b->key, "%s.shape_%zu", saved, g->shape_count);
        st = build_one_shape(b, c->node, &g->shapes, &g->shape_count, &cap, 1);
        memcpy(b->key, saved, sizeof b->key);
        if (st != PBDR_OK)
            return st;
    }
    *out = g;
    return PBDR_OK;
}

/* An instance: one shapegroup (referenced or nested) under to_world. */
static pbdr_status build_instance(builder *b, xml_node *n)
{
    pbdr_scene *sc = b->sc;
    const shape_group *g = NULL;
    for (size_t i = 0; i < n->child_count; i++) {
        xml_child *c = &n->children[i];
        if (strcmp(c->node->tag, "shape") != 0 || !c->node->type || strcmp(c->node->type, "shapegroup") != 0)
            return pbdr_fail(b->ctx, PBDR_ERROR_UNSUPPORTED, "%s:%d: an instance takes only a shapegroup, not a %s",
                             n->file, c->line, c->node->tag);
        if (g)
            return pbdr_fail(b->ctx, PBDR_ERROR_PARSE, "%s:%d: an instance takes a single shapegroup", n->file,
                             c->line);
        shape_group *built;
        char saved[512];
        memcpy(saved, b->key, sizeof saved);
        snprintf(b->key, sizeof b->key, "%s", c->node->id ? c->node->id : saved);
        pbdr_status st = build_shapegroup(b, c->node, &built);
        memcpy(b->key, saved, sizeof b->key);
        if (st != PBDR_OK)
            return st;
        g = built;
    }
    if (!g)
        return node_fail(b, n, PBDR_ERROR_PARSE, "an instance needs a shapegroup (<ref id=\"...\"/>)");
    xml_query q = xml_query_begin(b->ctx, b->doc, n);
    double m[16];
    xml_transform(&q, "to_world", m);
    pbdr_status st = xml_query_end(&q);
    if (st != PBDR_OK)
        return st;
    GROW(sc->shapes, sc->shape_count, b->shape_cap);
    shape *s = &sc->shapes[sc->shape_count++];
    memset(s, 0, sizeof *s);
    n->used = 1;
    char genname[64];
    snprintf(genname, sizeof genname, "instance_%zu", sc->shape_count - 1);
    if (!(s->id = strdup(n->id ? n->id : genname)))
        return pbdr_fail(b->ctx, PBDR_ERROR_OUT_OF_MEMORY, "out of memory");
    s->type = SHAPE_INSTANCE;
    s->group = g;
    s->to_world = to_mat4(m);
    /* Embree instances take a 3x4 affine map (as Mitsuba's AffineTransform4f) */
    if (m[12] != 0.0 || m[13] != 0.0 || m[14] != 0.0 || m[15] != 1.0)
        return node_fail(b, n, PBDR_ERROR_PARSE, "an instance's 'to_world' must be affine (last row 0 0 0 1)");
    if (!mat4_inverse(&s->to_world, &s->to_object))
        return node_fail(b, n, PBDR_ERROR_PARSE, "'to_world' is singular");
    return PBDR_OK;
}

static pbdr_status build_shape_plugin(builder *b, xml_node *n)
{
    const char *type = n->type ? n->type : "";
    if (strcmp(type, "shapegroup") == 0) {
        shape_group *g;
        return build_shapegroup(b, n, &g);
    }
    if (strcmp(type, "instance") == 0)
        return build_instance(b, n);
    return build_one_shape(b, n, &b->sc->shapes, &b->sc->shape_count, &b->shape_cap, 0);
}

pbdr_status build_shape(builder *b, xml_node *n)
{
    return build_top_level(b, n, n->type ? n->type : "shape", b->sc->shape_count, build_shape_plugin);
}

pbdr_status shapes_prepare(pbdr_context *ctx, pbdr_scene *sc)
{
    for (size_t i = 0; i < sc->shape_count; i++) {
        shape *s = &sc->shapes[i];
        if (shape_is_curve(s) && s->built_version != s->version) {
            for (size_t k = 0; k < s->curve_point_count; k++)
                if (!(s->curve_points[4 * k + 3] >= 0.f))
                    return pbdr_fail(ctx, PBDR_ERROR_INVALID_ARGUMENT,
                                     "'%s.control_points': control point %zu has the negative radius %g", s->id, k,
                                     (double)s->curve_points[4 * k + 3]);
            continue;
        }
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

/* Once the shape array no longer moves: area emitters point at their
 * shape's final place, null BSDFs (on any shape, instanced or not) are
 * noted for volpath's shadow rays, and every mesh's vertex positions (world
 * space, N x 3) become `<id>.vertex_positions`. Meshes inside shapegroups
 * have no such parameter: an instanced mesh has no single world position
 * to differentiate (pbdr refuses rather than guess; their key does not exist). */
pbdr_status shapes_add_params(builder *b)
{
    pbdr_scene *sc = b->sc;
    for (size_t i = 0; i < sc->shape_count; i++) {
        shape *s = &sc->shapes[i];
        if (s->bsdf && (s->bsdf->flags & BSDF_FLAG_NULL))
            sc->has_null_surfaces = 1;
    }
    for (size_t g = 0; g < sc->group_count; g++)
        for (size_t i = 0; i < sc->groups[g]->shape_count; i++)
            if ((sc->groups[g]->shapes[i].bsdf->flags & BSDF_FLAG_NULL))
                sc->has_null_surfaces = 1;
    for (size_t i = 0; i < sc->shape_count; i++) {
        shape *s = &sc->shapes[i];
        if (shape_is_curve(s)) {
            /* Mitsuba's control_points (x, y, z, radius per point); pbdr has no derivative for them */
            char name[768];
            snprintf(name, sizeof name, "%s.control_points", s->id);
            int shape4[3] = {(int)s->curve_point_count, 4, 0};
            param *p;
            pbdr_status st = params_add(b->ctx, &sc->params, name, PBDR_PARAM_ARRAY, s->curve_points,
                                        4 * s->curve_point_count, shape4, &s->version, -INFINITY, INFINITY, s, NULL,
                                        &p);
            if (st != PBDR_OK)
                return st;
            p->no_grad = "pbdr differentiates neither the surface of a curve nor its silhouettes (a curve's control "
                         "points can be written, not differentiated)";
            continue;
        }
        if (s->type != SHAPE_MESH)
            continue;
        char name[768];
        snprintf(name, sizeof name, "%s.vertex_positions", s->id);
        int shape3[3] = {(int)s->vertex_count, 3, 0};
        pbdr_status st = params_add(b->ctx, &sc->params, name, PBDR_PARAM_ARRAY, s->positions, 3 * s->vertex_count,
                                    shape3, &s->version, -INFINITY, INFINITY, s, &s->grad_positions, NULL);
        if (st != PBDR_OK)
            return st;
    }
    return PBDR_OK;
}

void shape_release(shape *s)
{
    free(s->id);
    free(s->positions);
    free(s->normals);
    free(s->uvs);
    free(s->indices);
    free(s->curve_points);
    free(s->curve_segments);
    for (size_t i = 0; i < s->attribute_count; i++) {
        free(s->attributes[i].name);
        free(s->attributes[i].data);
    }
    free(s->attributes);
    free(s->attribute_grad);
    sdf_grid_free(s->sdf);
    distrib1d_free(&s->area_distrib);
    mesh_edges_free(s->edges);
}

void shape_group_free(shape_group *g)
{
    if (!g)
        return;
    for (size_t i = 0; i < g->shape_count; i++)
        shape_release(&g->shapes[i]);
    free(g->shapes);
    free(g->id);
    if (g->rtc)
        rtcReleaseScene(g->rtc);
    free(g);
}

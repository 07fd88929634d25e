/* Loading participating media, their volumes and phase functions. */
#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "core/fileio.h"
#include "media/grid_io.h"
#include "load.h"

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

/* translate(lo) * scale(size): maps [0, 1]^3 onto the box lo + [0, size]. */
static mat4 box_transform(const double lo[3], const double size[3])
{
    mat4 m = mat4_identity();
    for (int a = 0; a < 3; a++) {
        m.m[5 * a] = size[a];
        m.m[4 * a + 3] = lo[a];
    }
    return m;
}

/* A `gridvolume` from a .vol or .vdb file, placed in the world as Mitsuba's
 * gridvolume places it: its voxels tile the unit cube of `cube` (to_world,
 * times the file's bounding box with use_grid_bbox), voxel centres at
 * (i + 1/2) / res; lookups between the outer voxel centres and the cube's
 * faces follow wrap_mode (Mitsuba's default: clamp).
 *
 * A .vdb carries its own index-to-world transform and OpenVDB semantics
 * (its background outside the active voxels), which pbdr keeps when neither
 * wrap_mode nor use_grid_bbox is given. Given either, a .vdb behaves as the
 * same grid saved as a .vol: its active voxels' box is the grid's cube,
 * placed where its own transform puts it (use_grid_bbox true or absent: the
 * box a .vol stores for it) or in the unit cube of to_world
 * (use_grid_bbox false), and wrap_mode (default clamp) applies in the rim.
 *
 * bounded: the volume is a heterogeneous medium's sigma_t, whose density is
 * 0 outside the world bounding box of the volume's cube (Mitsuba clips the
 * medium's rays to Volume::bbox()); a .vdb with OpenVDB semantics needs no
 * box (its background already holds outside). */
pbdr_status build_gridvolume(builder *b, xml_node *n, int bounded, grid **out)
{
    xml_query q = xml_query_begin(b->ctx, b->doc, n);
    const char *filename = xml_string(&q, "filename", NULL);
    static const char *const filters[] = {"trilinear", "nearest", NULL};
    static const char *const wraps[] = {"clamp", "repeat", "mirror", NULL};
    int nearest = xml_enum(&q, "filter_type", filters, "trilinear") == 1;
    int has_wrap = xml_has(&q, "wrap_mode"), has_bbox = xml_has(&q, "use_grid_bbox");
    int wrap = xml_enum(&q, "wrap_mode", wraps, "clamp");
    xml_bool(&q, "raw", 0);   /* float grids are never colour-converted in RGB mode */
    xml_bool(&q, "accel", 1); /* GPU texture units only */
    int use_bbox = xml_bool(&q, "use_grid_bbox", 0);
    int has_name = xml_has(&q, "grid_name");
    const char *grid_name = xml_string(&q, "grid_name", "density");
    int has_max = xml_has(&q, "max_value");
    double max_value = xml_float(&q, "max_value", 0.0);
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
    if (!is_vdb && has_name)
        return node_fail(b, n, PBDR_ERROR_PARSE, "grid_name applies to .vdb grids");
    int vdb_native = is_vdb && !has_wrap && !has_bbox;
    grid *g = calloc(1, sizeof *g);
    if (!g)
        return pbdr_fail(b->ctx, PBDR_ERROR_OUT_OF_MEMORY, "out of memory");
    char *path = xml_resolve_path(b->doc, filename);
    vec3 bmin = v3s(0.f), bmax = v3s(1.f);
    st = is_vdb ? grid_load_vdb(b->ctx, path, grid_name, g) : grid_load_vol(b->ctx, path, g, &bmin, &bmax);
    /* Every brick stored: the dense layout costs nothing more (less: no
     * padding) and gives API users a plain (z, y, x) array. */
    if (st == PBDR_OK && g->brick_count == (size_t)g->bricks[0] * g->bricks[1] * g->bricks[2])
        st = grid_make_dense(b->ctx, g);
    free(path);
    if (st != PBDR_OK) {
        grid_free(g);
        free(g);
        pbdr_error_prefix(b->ctx, "%s:%d: volume 'gridvolume'", n->file, n->line);
        return st;
    }
    char msg[256];
    if (has_max && !(max_value >= (double)g->max_value)) {
        /* Mitsuba takes max_value as its majorant: below the data it renders
         * a different (biased) image, which pbdr's own majorants would not. */
        snprintf(msg, sizeof msg, "max_value %g lies below the grid's largest value %g", max_value,
                 (double)g->max_value);
        grid_free(g);
        free(g);
        return node_fail(b, n, PBDR_ERROR_PARSE, msg);
    }
    mat4 to_world = to_mat4(m16), itw;
    /* The unit cube of the volume in the world (Mitsuba's Volume::bbox()). */
    mat4 cube = to_world;
    if (vdb_native) {
        itw = mat4_mul(&to_world, &g->index_to_world);
    } else if (is_vdb) {
        /* The active voxels' box [origin - 1/2, origin + res - 1/2) in index space. */
        double lo[3], size[3];
        for (int a = 0; a < 3; a++)
            lo[a] = g->origin[a] - 0.5, size[a] = g->res[a];
        mat4 index_box = box_transform(lo, size), inv_box;
        mat4_inverse(&index_box, &inv_box);
        if (use_bbox || !has_bbox) {
            cube = mat4_mul(&to_world, &g->index_to_world);
            cube = mat4_mul(&cube, &index_box);
        }
        itw = mat4_mul(&cube, &inv_box); /* index -> unit cube -> world */
        g->outside = wrap == 1 ? GRID_OUTSIDE_REPEAT : (wrap == 2 ? GRID_OUTSIDE_MIRROR : GRID_OUTSIDE_CLAMP);
    } else {
        if (use_bbox) {
            double lo[3] = {bmin.x, bmin.y, bmin.z}, size[3] = {bmax.x - bmin.x, bmax.y - bmin.y, bmax.z - bmin.z};
            mat4 box = box_transform(lo, size);
            cube = mat4_mul(&to_world, &box);
        }
        itw = mat4_mul(&cube, &g->index_to_world);
        g->outside = wrap == 1 ? GRID_OUTSIDE_REPEAT : (wrap == 2 ? GRID_OUTSIDE_MIRROR : GRID_OUTSIDE_CLAMP);
    }
    g->nearest = nearest;
    if ((st = grid_set_transform(b->ctx, g, &itw)) != PBDR_OK) {
        grid_free(g);
        free(g);
        return node_fail(b, n, st, "'to_world' makes the grid transform singular");
    }
    if (bounded && !vdb_native) {
        vec3 lo, hi;
        grid_unit_cube_bounds(&cube, &lo, &hi);
        if ((st = grid_set_world_bounds(b->ctx, g, lo, hi)) != PBDR_OK) {
            grid_free(g);
            free(g);
            return node_fail(b, n, st, "the volume's bounding box is not finite");
        }
    }
    b->sc->memory_bytes += grid_memory_bytes(g);
    *out = g;
    return PBDR_OK;
}

/* A medium quantity given as a float / rgb, a constvolume or a gridvolume:
 * constants go to *value (with the unit cube their constvolume's to_world
 * places in *place, identity otherwise), grids to *g. bounded: see
 * build_gridvolume. */
static pbdr_status volume_param(builder *b, xml_query *q, const char *name, vec3 def, int bounded, vec3 *value,
                                mat4 *place, grid **g)
{
    *g = NULL;
    *place = mat4_identity();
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
        if ((q->status = claim_child(b, c)) != PBDR_OK)
            return q->status;
        v->used = 1;
        if (v->type && strcmp(v->type, "constvolume") == 0) {
            xml_query vq = xml_query_begin(b->ctx, b->doc, v);
            double d[3] = {def.x, def.y, def.z}, out[3], m16[16];
            xml_color(&vq, "value", d, out);
            xml_transform(&vq, "to_world", m16);
            *value = to_vec3(out);
            *place = to_mat4(m16);
            mat4 inv;
            if (vq.status == PBDR_OK && !mat4_inverse(place, &inv))
                xml_query_fail(&vq, PBDR_ERROR_PARSE, "'to_world' is singular");
            return q->status = xml_query_end(&vq);
        }
        if (v->type && strcmp(v->type, "gridvolume") == 0) {
            pbdr_status st = build_gridvolume(b, v, bounded, g);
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
    mat4 sigma_place, albedo_place;
    if ((st = volume_param(b, &q, "sigma_t", v3s(1.f), hetero, &m->sigma_t, &sigma_place, &m->sigma_t_grid)) !=
        PBDR_OK)
        return st;
    if ((st = volume_param(b, &q, "albedo", v3s(0.75f), 0, &m->albedo, &albedo_place, &m->albedo_grid)) != PBDR_OK)
        return st;
    /* As Mitsuba's homogeneous medium: its albedo may be a volume, its
     * extinction is constant (free flights are sampled from it). */
    if (!hetero && m->sigma_t_grid)
        return node_fail(b, n, PBDR_ERROR_PARSE, "a homogeneous medium takes a constant sigma_t (a grid needs "
                         "'heterogeneous'); its albedo may be a volume");
    if (vmax3(m->albedo) > 1.f || fminf(m->albedo.x, fminf(m->albedo.y, m->albedo.z)) < 0.f)
        return node_fail(b, n, PBDR_ERROR_PARSE, "'albedo' must lie in [0, 1]");
    if (fminf(m->sigma_t.x, fminf(m->sigma_t.y, m->sigma_t.z)) < 0.f)
        return node_fail(b, n, PBDR_ERROR_PARSE, "'sigma_t' must not be negative");
    if (m->sigma_t_grid && (st = check_grid_range(b, n, m->sigma_t_grid, "sigma_t", 0.f, INFINITY)) != PBDR_OK)
        return st;
    if (m->albedo_grid && (st = check_grid_range(b, n, m->albedo_grid, "albedo", 0.f, 1.f)) != PBDR_OK)
        return st;
    if (hetero && !m->sigma_t_grid) {
        /* A constant extinction (float, rgb or constvolume) is a one-voxel
         * grid in the unit cube of its volume, which Mitsuba's heterogeneous
         * medium sees only inside that cube's bounding box (a constvolume
         * without to_world: [0, 1]^3). */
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
        mat4 centre = mat4_identity();
        centre.m[3] = centre.m[7] = centre.m[11] = 0.5; /* the voxel at the cube's centre */
        mat4 itw = mat4_mul(&sigma_place, &centre);
        vec3 lo, hi;
        grid_unit_cube_bounds(&sigma_place, &lo, &hi);
        if ((st = grid_set_transform(b->ctx, g, &itw)) != PBDR_OK ||
            (st = grid_set_world_bounds(b->ctx, g, lo, hi)) != PBDR_OK)
            return node_fail(b, n, st, "the sigma_t volume's 'to_world' does not place a finite, regular cube");
    }
    if (m->majorant_cell < 0) {
        const grid *g = m->sigma_t_grid;
        int r = g->res[0] > g->res[1] ? g->res[0] : g->res[1];
        r = r > g->res[2] ? r : g->res[2];
        m->majorant_cell = r / 8 < 4 ? 4 : (r / 8 > 32 ? 32 : r / 8);
    }
    m->phase.type = PHASE_ISOTROPIC;
    for (size_t i = 0; i < n->child_count; i++)
        if (strcmp(n->children[i].node->tag, "phase") == 0 &&
            (st = build_phase(b, n->children[i].node, &m->phase)) != PBDR_OK)
            return st;
    static const char *const phase_tag[] = {"phase", NULL};
    if ((st = xml_query_end(&q)) != PBDR_OK || (st = check_children(b, n, phase_tag)) != PBDR_OK)
        return st;
    return medium_prepare(b->ctx, m);
}

/* Registers a medium's parameters under the builder's current key. */
static pbdr_status medium_params(builder *b, medium *m)
{
    pbdr_status st = add_param(b, "scale", PBDR_PARAM_FLOAT, &m->scale, 1, NULL, &m->version, 0.f, INFINITY, m,
                               &m->grad_scale);
    if (st == PBDR_OK && m->type == MEDIUM_HOMOGENEOUS)
        st = add_param(b, "sigma_t.value", PBDR_PARAM_RGB, &m->sigma_t.x, 3, NULL, &m->version, 0.f, INFINITY, m,
                       &m->grad_sigma_t);
    if (st == PBDR_OK && m->type == MEDIUM_HETEROGENEOUS) {
        grid *g = m->sigma_t_grid;
        st = add_param(b, "sigma_t.data", PBDR_PARAM_GRID, g->brick_data,
                       grid_stored_floats(g), g->res, &g->version, 0.f, INFINITY, g,
                       &g->grad);
    }
    if (st == PBDR_OK && m->albedo_grid) {
        grid *g = m->albedo_grid;
        st = add_param(b, "albedo.data", PBDR_PARAM_GRID, g->brick_data,
                       grid_stored_floats(g), g->res, &g->version, 0.f, 1.f, g, &g->grad);
    } else if (st == PBDR_OK) {
        st = add_param(b, "albedo.value", PBDR_PARAM_RGB, &m->albedo.x, 3, NULL, &m->version, 0.f, 1.f, m,
                       &m->grad_albedo);
    }
    return st;
}

pbdr_status build_medium(builder *b, xml_node *n, const char *role, const medium **out)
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

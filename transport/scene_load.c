/* Builds a pbdr_scene from a parsed Mitsuba 3 XML document. Each plugin kind
 * has its loader (load_texture.c, load_bsdf.c, load_emitter.c, load_medium.c,
 * load_shape.c, load_sensor.c), each reading exactly the parameters Mitsuba 3
 * gives that plugin (with its defaults) through an xml_query, so that anything
 * else is reported. This file holds the parameter keys, the integrator and
 * the scene itself. */
#include <ctype.h>
#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "edges.h"
#include "load.h"

/* An object's parameter key: its id, else the parent's key and the object's
 * role in it (Mitsuba's traverse() path, e.g. "floor.bsdf"). */
static void object_key(builder *b, const xml_node *n, const char *role, char *out, size_t size)
{
    if (n->id)
        snprintf(out, size, "%s", n->id);
    else if (role && b->key[0])
        snprintf(out, size, "%s.%s", b->key, role);
    else
        snprintf(out, size, "%s_%zu", n->type ? n->type : n->tag, b->unnamed++);
}

/* Registers a parameter under "<current key>.<suffix>"; an object with its own
 * id reached through a parent also answers to the parent's path
 * (e.g. volume_bounds.interior_medium.sigma_t.data for <medium id="smoke">). */
pbdr_status add_param(builder *b, const char *suffix, pbdr_param_kind kind, float *data, size_t size,
                             const int shape[3], uint64_t *version, float lo, float hi, void *owner,
                             float **grad_slot)
{
    char name[768];
    snprintf(name, sizeof name, "%s.%s", b->key, suffix);
    return params_add(b->ctx, &b->sc->params, name, kind, data, size, shape, version, lo, hi, owner, grad_slot,
                      NULL);
}

void refuse_grad_of_last_param(builder *b, const char *why)
{
    if (b->sc->params.count)
        b->sc->params.items[b->sc->params.count - 1].no_grad = why;
}

static pbdr_status add_path_aliases(builder *b, const char *id, const char *path)
{
    size_t n = strlen(id);
    for (size_t i = 0; i < b->sc->params.count; i++) {
        param *p = &b->sc->params.items[i];
        if (strncmp(p->name, id, n) == 0 && p->name[n] == '.') {
            char alias[1024];
            snprintf(alias, sizeof alias, "%s%s", path, p->name + n);
            if (!params_find(&b->sc->params, alias)) {
                pbdr_status st = param_add_alias(b->ctx, p, alias);
                if (st != PBDR_OK)
                    return st;
            }
        }
    }
    return PBDR_OK;
}

/* Enters an object: sets the builder's key, remembering the parent's. */
void key_push(builder *b, const xml_node *n, const char *role, char *saved)
{
    memcpy(saved, b->key, sizeof b->key);
    char k[512];
    object_key(b, n, role, k, sizeof k);
    memcpy(b->key, k, sizeof b->key);
}

/* Leaves it; an object with an id nested under a parent gets path aliases. */
pbdr_status key_pop(builder *b, const xml_node *n, const char *role, const char *saved)
{
    pbdr_status st = PBDR_OK;
    if (n->id && role && saved[0]) {
        char path[768];
        snprintf(path, sizeof path, "%s.%s", saved, role);
        st = add_path_aliases(b, n->id, path);
    }
    memcpy(b->key, saved, sizeof b->key);
    return st;
}

#define GROW(arr, count, cap)                                                      \
    do {                                                                           \
        if ((count) == (cap)) {                                                    \
            size_t ncap_ = (cap) ? 2 * (cap) : 8;                                  \
            void *p_ = realloc((arr), ncap_ * sizeof *(arr));                      \
            if (!p_)                                                               \
                return pbdr_fail(b->ctx, PBDR_ERROR_OUT_OF_MEMORY, "out of memory"); \
            (arr) = p_;                                                            \
            (cap) = ncap_;                                                         \
        }                                                                          \
    } while (0)
pbdr_status node_fail(builder *b, const xml_node *n, pbdr_status st, const char *what)
{
    return pbdr_fail(b->ctx, st, "%s:%d: %s '%s': %s", n->file, n->line, n->tag, n->type ? n->type : "", what);
}

pbdr_status claim_child(builder *b, const xml_child *c)
{
    GROW(b->claimed, b->claimed_count, b->claimed_cap);
    b->claimed[b->claimed_count++] = c;
    return PBDR_OK;
}

/* Whether child c was claimed; its claim is dropped (a child has one
 * parent, checked once), so the list holds only the claims of objects still
 * being built. */
static int take_claim(builder *b, const xml_child *c)
{
    for (size_t i = b->claimed_count; i-- > 0;)
        if (b->claimed[i] == c) {
            b->claimed[i] = b->claimed[--b->claimed_count];
            return 1;
        }
    return 0;
}

pbdr_status check_children(builder *b, xml_node *n, const char *const *allowed_tags)
{
    for (size_t i = 0; i < n->child_count; i++) {
        xml_child *c = &n->children[i];
        int ok = take_claim(b, c);
        for (const char *const *t = allowed_tags; t && *t; t++)
            if (strcmp(c->node->tag, *t) == 0)
                ok = 1;
        if (!ok)
            return pbdr_fail(b->ctx, PBDR_ERROR_UNSUPPORTED, "%s:%d: %s '%s' does not take a nested %s%s%s%s",
                             c->file, c->line, n->tag, n->type ? n->type : "", c->node->tag,
                             c->name ? " named '" : "", c->name ? c->name : "", c->name ? "'" : "");
    }
    return PBDR_OK;
}
pbdr_status build_top_level(builder *b, xml_node *n, const char *name, size_t index,
                                   pbdr_status (*build)(builder *, xml_node *))
{
    char saved[512];
    memcpy(saved, b->key, sizeof saved);
    if (n->id)
        snprintf(b->key, sizeof b->key, "%s", n->id);
    else
        snprintf(b->key, sizeof b->key, "%s_%zu", name, index);
    pbdr_status st = build(b, n);
    memcpy(b->key, saved, sizeof b->key);
    return st;
}
/* -------------------------------------------------------------- integrator */

/* The parameters every Mitsuba integrator of a kind reads: Integrator
 * (timeout, hide_emitters) and SamplingIntegrator (block_size,
 * samples_per_pass: how the work is cut, no effect on the image). A timeout
 * would leave blocks unrendered; pbdr always renders every sample. */
static int integrator_common(xml_query *q, int sampling)
{
    double timeout = xml_float(q, "timeout", -1.0);
    if (q->status == PBDR_OK && timeout >= 0.0)
        xml_query_fail(q, PBDR_ERROR_UNSUPPORTED, "'timeout' is not supported: pbdr renders every sample");
    if (sampling) {
        xml_int(q, "block_size", 0);
        xml_int(q, "samples_per_pass", -1);
    }
    return xml_bool(q, "hide_emitters", 0);
}

/* MonteCarloIntegrator's max_depth and rr_depth (and AdjointIntegrator's). */
static void integrator_depths(xml_query *q, integrator_settings *in)
{
    int64_t md = xml_int(q, "max_depth", -1), rr = xml_int(q, "rr_depth", 5);
    if (q->status == PBDR_OK && (md < -1 || md > 1 << 20))
        xml_query_fail(q, PBDR_ERROR_PARSE, "max_depth must be -1 (unbounded) or at least 0");
    if (q->status == PBDR_OK && (rr < 1 || rr > 1 << 20))
        xml_query_fail(q, PBDR_ERROR_PARSE, "rr_depth must be positive");
    in->max_depth = (int)md;
    in->rr_depth = (int)rr;
}

/* direct.cpp: shading_samples sets both counts; emitter_samples and
 * bsdf_samples set one each. */
static void integrator_direct(xml_query *q, integrator_settings *in)
{
    if (xml_has(q, "shading_samples") && (xml_has(q, "emitter_samples") || xml_has(q, "bsdf_samples"))) {
        xml_query_fail(q, PBDR_ERROR_PARSE, "give either 'shading_samples' or 'emitter_samples' / 'bsdf_samples'");
        return;
    }
    int64_t shading = xml_int(q, "shading_samples", 1);
    int64_t e = xml_int(q, "emitter_samples", shading), bs = xml_int(q, "bsdf_samples", shading);
    if (q->status == PBDR_OK && (e < 0 || bs < 0 || e > 1 << 20 || bs > 1 << 20))
        xml_query_fail(q, PBDR_ERROR_PARSE, "sample counts must lie in [0, 2^20]");
    if (q->status == PBDR_OK && e + bs == 0)
        xml_query_fail(q, PBDR_ERROR_PARSE, "at least one emitter or BSDF sample is needed");
    in->type = INTEGRATOR_DIRECT;
    in->max_depth = 2; /* the camera vertex and one bounce: direct light only */
    in->rr_depth = 1 << 20;
    in->emitter_samples = (int)e;
    in->bsdf_samples = (int)bs;
}

/* Mitsuba's differentiable integrators (its python/ad/integrators):
 * ADIntegrator's max_depth defaults to 6 (rr_depth to 5). The projective
 * ones (PSIntegrator) also take the sample counts and guiding of Mitsuba's
 * own boundary estimator, and project_seed: they configure how Mitsuba
 * differentiates, which pbdr does its own way (adjoint/boundary.c), so they
 * are read, checked and have no effect on pbdr's image or gradients. */
static void integrator_ad(xml_query *q, integrator_settings *in, int projective)
{
    int64_t md = xml_int(q, "max_depth", 6), rr = xml_int(q, "rr_depth", 5);
    if (q->status == PBDR_OK && (md < -1 || md > 1 << 20))
        xml_query_fail(q, PBDR_ERROR_PARSE, "max_depth must be -1 (unbounded) or at least 0");
    if (q->status == PBDR_OK && (rr < 1 || rr > 1 << 20))
        xml_query_fail(q, PBDR_ERROR_PARSE, "rr_depth must be positive");
    in->max_depth = (int)md;
    in->rr_depth = (int)rr;
    if (!projective)
        return;
    static const char *const guidings[] = {"none", "grid", "octree", NULL};
    static const char *const seeds[] = {"both", "bsdf", "emitter", NULL};
    for (int k = 0; k < 3; k++) {
        static const char *const counts[] = {"sppc", "sppp", "sppi"};
        if (xml_int(q, counts[k], 0) < 0 && q->status == PBDR_OK)
            xml_query_fail(q, PBDR_ERROR_PARSE, "'%s' must not be negative", counts[k]);
    }
    xml_enum(q, "guiding", guidings, "octree");
    xml_bool(q, "guiding_proj", 1);
    if (xml_int(q, "guiding_rounds", 1) < 0 && q->status == PBDR_OK)
        xml_query_fail(q, PBDR_ERROR_PARSE, "'guiding_rounds' must not be negative");
    xml_enum(q, "project_seed", seeds, "both");
}

/* Builds an integrator into *in. `moment` and `aov` only wrap one nested
 * integrator, whose image is theirs: pbdr renders it (their extra channels,
 * the moments and AOVs, are not written, so an `aov` that asks for any is
 * refused). */
static pbdr_status build_integrator_into(builder *b, xml_node *n, integrator_settings *in, int depth)
{
    n->used = 1;
    const char *type = n->type ? n->type : "";
    xml_query q = xml_query_begin(b->ctx, b->doc, n);
    int wrapper = strcmp(type, "moment") == 0 || strcmp(type, "aov") == 0;
    if (wrapper) {
        integrator_common(&q, 1); /* read by the wrapper's base class, unused by it */
        if (strcmp(type, "aov") == 0) {
            if (q.status == PBDR_OK && !xml_has(&q, "aovs"))
                return xml_query_fail(&q, PBDR_ERROR_PARSE, "the parameter 'aovs' is required");
            const char *aovs = xml_string(&q, "aovs", "");
            if (q.status == PBDR_OK && aovs && *aovs)
                return xml_query_fail(&q, PBDR_ERROR_UNSUPPORTED,
                                      "pbdr writes the nested integrator's image only, not the AOV channels '%s'",
                                      aovs);
        }
        xml_node *nested = NULL;
        for (size_t i = 0; i < n->child_count; i++) {
            xml_child *c = &n->children[i];
            if (strcmp(c->node->tag, "integrator") != 0)
                return pbdr_fail(b->ctx, PBDR_ERROR_PARSE, "%s:%d: integrator '%s' takes integrators, not a %s",
                                 n->file, c->line, type, c->node->tag);
            if (nested)
                return pbdr_fail(b->ctx, PBDR_ERROR_UNSUPPORTED,
                                 "%s:%d: integrator '%s': more than one nested integrator (the others would only "
                                 "fill extra channels, which pbdr does not write)",
                                 n->file, c->line, type);
            nested = c->node;
        }
        if (!nested)
            return xml_query_fail(&q, PBDR_ERROR_PARSE, "a nested integrator is required");
        pbdr_status st = xml_query_end(&q);
        if (st != PBDR_OK)
            return st;
        if (depth > 8)
            return node_fail(b, n, PBDR_ERROR_PARSE, "integrators nested too deeply");
        if ((st = build_integrator_into(b, nested, in, depth + 1)) != PBDR_OK)
            return st;
        char name[sizeof in->name_storage];
        snprintf(name, sizeof name, "%s(%s)", type, in->name);
        memcpy(in->name_storage, name, sizeof name);
        in->name = in->name_storage;
        return PBDR_OK;
    }
    if (strcmp(type, "path") == 0 || strcmp(type, "volpath") == 0 || strcmp(type, "volpathmis") == 0) {
        in->type = type[0] == 'v' ? INTEGRATOR_VOLPATH : INTEGRATOR_PATH;
        in->name = type[0] != 'v' ? "path" : (strcmp(type, "volpath") == 0 ? "volpath" : "volpathmis");
        in->hide_emitters = integrator_common(&q, 1);
        integrator_depths(&q, in);
        /* volpathmis: spectral MIS changes how distances are sampled, not
         * what they estimate; it is volpath's expectation. */
        if (strcmp(type, "volpathmis") == 0)
            xml_bool(&q, "use_spectral_mis", 1);
    } else if (strcmp(type, "direct") == 0) {
        in->name = "direct";
        in->hide_emitters = integrator_common(&q, 1);
        integrator_direct(&q, in);
    } else if (strcmp(type, "ptracer") == 0) {
        /* The particle tracer estimates the same image as the path tracer
         * at the same max_depth (its reference images in Mitsuba's test
         * suite are rendered with `path`: various_emitters/
         * test_various_emitters_ptracer.xml); pbdr renders it with `path`. */
        in->type = INTEGRATOR_PATH;
        in->name = "ptracer (as path)";
        in->hide_emitters = integrator_common(&q, 0);
        xml_int(&q, "samples_per_pass", -1);
        integrator_depths(&q, in);
    } else if (strcmp(type, "prb") == 0 || strcmp(type, "prb_basic") == 0 || strcmp(type, "prb_projective") == 0 ||
               strcmp(type, "prbvolpath") == 0) {
        /* Path replay backpropagation is what pbdr does anyway: these render
         * as path (volpath for prbvolpath) at ADIntegrator's defaults. */
        in->type = strcmp(type, "prbvolpath") == 0 ? INTEGRATOR_VOLPATH : INTEGRATOR_PATH;
        in->name = strcmp(type, "prb") == 0 ? "prb (as path)"
                 : strcmp(type, "prb_basic") == 0 ? "prb_basic (as path)"
                 : strcmp(type, "prb_projective") == 0 ? "prb_projective (as path)" : "prbvolpath (as volpath)";
        in->hide_emitters = integrator_common(&q, 1);
        integrator_ad(&q, in, strcmp(type, "prb_projective") == 0);
    } else if (strcmp(type, "direct_projective") == 0) {
        /* Its image is direct illumination by one emitter and one BSDF sample
         * with MIS: Mitsuba's `direct` at its defaults. */
        in->name = "direct_projective (as direct)";
        in->hide_emitters = integrator_common(&q, 1);
        integrator_ad(&q, in, 1);
        in->type = INTEGRATOR_DIRECT;
        in->max_depth = 2;
        in->rr_depth = 1 << 20;
        in->emitter_samples = in->bsdf_samples = 1;
    } else if (strcmp(type, "stokes") == 0) {
        return node_fail(b, n, PBDR_ERROR_UNSUPPORTED,
                         "polarisation is not modelled: pbdr is an RGB renderer (this plugin needs Mitsuba's "
                         "polarized variants)");
    } else {
        return node_fail(b, n, PBDR_ERROR_UNSUPPORTED,
                         "unsupported integrator (supported: path, volpath, volpathmis, direct, ptracer, prb, "
                         "prb_basic, prb_projective, prbvolpath, direct_projective, and moment or aov around one of "
                         "them)");
    }
    if (q.status != PBDR_OK)
        return q.status;
    pbdr_status st = xml_query_end(&q);
    return st == PBDR_OK ? check_children(b, n, NULL) : st;
}

static pbdr_status build_integrator(builder *b, xml_node *n)
{
    return build_integrator_into(b, n, &b->sc->integrator, 0);
}

/* ------------------------------------------------------------------- scene */

void scene_free(pbdr_scene *sc)
{
    if (!sc)
        return;
    if (sc->rtc)
        rtcReleaseScene(sc->rtc);
    if (sc->device)
        rtcReleaseDevice(sc->device);
    for (size_t i = 0; i < sc->shape_count; i++)
        shape_release(&sc->shapes[i]);
    free(sc->shapes);
    for (size_t i = 0; i < sc->group_count; i++)
        shape_group_free(sc->groups[i]);
    free(sc->groups);
    for (size_t i = 0; i < sc->bsdf_count; i++)
        free(sc->bsdfs[i]);
    free(sc->bsdfs);
    for (size_t i = 0; i < sc->texture_count; i++)
        texture_free(sc->textures[i]);
    free(sc->textures);
    for (size_t i = 0; i < sc->emitter_count; i++)
        emitter_free(sc->emitters[i]);
    free(sc->emitters);
    distrib1d_free(&sc->emitter_pick);
    for (size_t i = 0; i < sc->sensor_count; i++)
        free(sc->sensors[i].id);
    free(sc->sensors);
    for (size_t i = 0; i < sc->medium_count; i++)
        medium_free(sc->media[i]);
    free(sc->media);
    params_free(&sc->params);
    free(sc);
}

/* After a write to a mesh's vertex_positions: Mitsuba's
 * parameters_changed recomputes vertex normals (when the mesh has them),
 * areas and the emitter's sampling table; then the BVH is refitted. */
pbdr_status scene_prepare(pbdr_context *ctx, pbdr_scene *sc)
{
    pbdr_status st0 = shapes_prepare(ctx, sc);
    if (st0 != PBDR_OK)
        return st0;
    for (size_t i = 0; i < sc->medium_count; i++) {
        pbdr_status st = medium_prepare(ctx, sc->media[i]);
        if (st != PBDR_OK)
            return st;
    }
    for (size_t i = 0; i < sc->bsdf_count; i++) {
        pbdr_status st = bsdf_prepare(ctx, sc->bsdfs[i]);
        if (st != PBDR_OK)
            return st;
    }
    for (size_t i = 0; i < sc->emitter_count; i++) {
        emitter *e = sc->emitters[i];
        if (e->type == EMITTER_ENVMAP && e->env_distrib_version != e->version) {
            pbdr_status st = emitter_envmap_prepare(ctx, e);
            if (st != PBDR_OK)
                return st;
        }
    }
    return PBDR_OK;
}

/* Plugin names in lower case. Mitsuba 3 loads a plugin from the file
 * plugins/<type>.so (.dylib, .dll) and registers it under the name the
 * scene gave (src/core/plugin.cpp), so on the case-insensitive file systems
 * of macOS and Windows `type="Rectangle"` is the rectangle (as scenes of
 * mitsuba-data written there use it); on Linux the same scene fails to
 * find the plugin. pbdr loads such scenes as Mitsuba does where they were
 * made. */
static void plugin_names_to_lower_case(xml_node *n, int depth)
{
    for (char *c = n->type; c && *c; c++)
        *c = (char)tolower((unsigned char)*c);
    for (size_t i = 0; i < n->child_count && depth < XML_MAX_DEPTH; i++)
        if (!n->children[i].is_ref) /* lowered where it is declared */
            plugin_names_to_lower_case(n->children[i].node, depth + 1);
}

/* Plugins that exist for Mitsuba's polarized or spectral variants only: a
 * scene that uses one cannot render the same in an RGB renderer, so it is
 * refused wherever the plugin stands (before anything else is built). */
static pbdr_status refuse_non_rgb_plugins(pbdr_context *ctx, const xml_node *n, int depth)
{
    static const struct {
        const char *tag, *type, *why;
    } plugins[] = {
        {"integrator", "stokes", "polarisation is not modelled"},
        {"bsdf", "polarizer", "polarisation is not modelled"},
        {"bsdf", "retarder", "polarisation is not modelled"},
        {"bsdf", "circular", "polarisation is not modelled"},
        {"bsdf", "measured_polarized", "polarisation is not modelled"},
        {"film", "specfilm", "spectral films are not modelled"},
    };
    for (size_t i = 0; n->type && i < sizeof plugins / sizeof *plugins; i++)
        if (strcmp(n->tag, plugins[i].tag) == 0 && strcmp(n->type, plugins[i].type) == 0)
            return pbdr_fail(ctx, PBDR_ERROR_UNSUPPORTED,
                             "%s:%d: %s '%s': %s: pbdr is an RGB renderer (this plugin needs Mitsuba's %s variants)",
                             n->file, n->line, n->tag, n->type, plugins[i].why,
                             strcmp(n->tag, "film") == 0 ? "spectral" : "polarized");
    for (size_t i = 0; i < n->child_count && depth < XML_MAX_DEPTH; i++) {
        if (n->children[i].is_ref)
            continue; /* checked where it is declared */
        pbdr_status st = refuse_non_rgb_plugins(ctx, n->children[i].node, depth + 1);
        if (st != PBDR_OK)
            return st;
    }
    return PBDR_OK;
}

pbdr_status scene_build(pbdr_context *ctx, xml_document *doc, pbdr_scene **out)
{
    *out = NULL;
    pbdr_scene *sc = calloc(1, sizeof *sc);
    if (!sc)
        return pbdr_fail(ctx, PBDR_ERROR_OUT_OF_MEMORY, "out of memory");
    sc->ctx = ctx;
    sc->integrator = (integrator_settings){.type = INTEGRATOR_PATH, .name = "path", .max_depth = -1, .rr_depth = 5,
                                           .emitter_samples = 1, .bsdf_samples = 1};
    builder b = {.ctx = ctx, .doc = doc, .sc = sc};
    xml_node *root = doc->root;
    plugin_names_to_lower_case(root, 0);
    pbdr_status st = refuse_non_rgb_plugins(ctx, root, 0);
    int have_integrator = 0;
    for (size_t i = 0; i < root->child_count && st == PBDR_OK; i++) {
        xml_child *c = &root->children[i];
        xml_node *n = c->node;
        const char *tag = n->tag;
        if (c->is_ref)
            st = pbdr_fail(ctx, PBDR_ERROR_PARSE, "%s:%d: a <ref> is not allowed directly in <scene>", c->file,
                           c->line);
        else if (strcmp(tag, "shape") == 0)
            st = build_shape(&b, n);
        else if (strcmp(tag, "sensor") == 0)
            st = build_sensor(&b, n);
        else if (strcmp(tag, "emitter") == 0)
            st = build_emitter(&b, n, NULL);
        else if (strcmp(tag, "bsdf") == 0) {
            const bsdf *unused;
            st = build_bsdf(&b, n, NULL, &unused);
        } else if (strcmp(tag, "texture") == 0) {
            /* Built where it is referenced: its use decides its channels. */
        } else if (strcmp(tag, "integrator") == 0) {
            if (have_integrator++)
                st = pbdr_fail(ctx, PBDR_ERROR_PARSE, "%s:%d: more than one integrator", n->file, n->line);
            else
                st = build_integrator(&b, n);
        } else if (strcmp(tag, "medium") == 0) {
            const medium *unused;
            st = build_medium(&b, n, NULL, &unused);
        } else if (strcmp(tag, "sampler") == 0) {
            st = build_top_level_sampler(&b, n);
        } else {
            st = pbdr_fail(ctx, PBDR_ERROR_PARSE, "%s:%d: a <%s> cannot stand directly in <scene>", n->file, n->line,
                           tag);
        }
    }
    /* Top-level textures nothing referenced are still built (and checked). */
    for (size_t i = 0; i < root->child_count && st == PBDR_OK; i++)
        if (!root->children[i].is_ref && strcmp(root->children[i].node->tag, "texture") == 0 &&
            !root->children[i].node->object)
            st = build_top_level(&b, root->children[i].node, "texture", i, build_unused_texture);
    if (st == PBDR_OK)
        st = emitters_finish(&b);
    if (st == PBDR_OK)
        st = shapes_add_params(&b);
    if (st == PBDR_OK)
        st = mesh_attributes_add_params(&b);
    free(b.claimed);
    free(b.attribute_textures);
    if (st == PBDR_OK)
        st = scene_commit_geometry(ctx, sc);
    if (st != PBDR_OK) {
        scene_free(sc);
        return st;
    }
    *out = sc;
    return PBDR_OK;
}

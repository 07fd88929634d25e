/* Scenes older than version 2.0, upgraded as Mitsuba 3's parser does
 * (src/core/parser.cpp, upgrade_from_v1): the names in the parsed tree,
 * each file upgraded by its own version (includes), the errors an upgrade
 * can meet, and a hand-written version 0.6 scene rendering bitwise as its
 * hand-written version 3 rewrite does. */
#include <stdio.h>
#include <string.h>

#include "core/xml.h"
#include "pbdr.h"
#include "test.h"

static const xml_prop *find_prop(const xml_node *n, const char *name)
{
    for (size_t i = 0; i < n->prop_count; i++)
        if (strcmp(n->props[i].name, name) == 0)
            return &n->props[i];
    return NULL;
}

static const xml_child *find_child(const xml_node *n, const char *name)
{
    for (size_t i = 0; i < n->child_count; i++)
        if (n->children[i].name && strcmp(n->children[i].name, name) == 0)
            return &n->children[i];
    return NULL;
}

TEST(xml_v1_names_are_upgraded)
{
    static const char text[] =
        "<scene version='0.6.0'>\n"
        "<default name='sampleCount' value='7'/>\n"
        "<sampler type='independent' id='smp'><integer name='sampleCount' value='$sampleCount'/></sampler>\n"
        "<bsdf type='diffuse' id='d1'><rgb name='diffuseReflectance' value='0.2'/></bsdf>\n"
        "<bsdf type='diffuse' id='d2'><texture type='bitmap' name='diffuseReflectance'>\n"
        "  <float name='uoffset' value='0.25'/><float name='vscale' value='3'/><integer name='uscale' value='2'/>\n"
        "  <string name='filterType' value='nearest'/></texture></bsdf>\n"
        "<bsdf type='plastic' id='p'><rgb name='diffuseReflectance' value='0.3'/><float name='intIOR' value='1.5'/>"
        "<ref name='UVMap' id='d1'/></bsdf>\n"
        "<shape type='sphere' id='s'><transform name='toWorld'><lookAt origin='0,0,1' target='0,0,0' up='0,1,0'/>"
        "</transform><boolean name='flipNormals' value='true'/><ref name='interiorMedium' id='d1'/></shape>\n"
        "</scene>\n";
    pbdr_context *ctx = test_context(1);
    xml_document doc;
    REQUIRE_OK(ctx, xml_parse_string(ctx, text, NULL, NULL, 0, &doc));
    CHECK(doc.version_major == 0 && doc.version_minor == 6);
    const xml_node *root = doc.root;
    const xml_node *smp = root->children[0].node, *d1 = root->children[1].node, *d2 = root->children[2].node,
                   *pl = root->children[3].node, *sph = root->children[4].node;
    /* camelCase -> underscore_case; a <default>'s name is not a property name */
    const xml_prop *sc = find_prop(smp, "sample_count");
    CHECK(sc && sc->number == 7 && !find_prop(smp, "sampleCount"));
    /* a diffuse BSDF's diffuse_reflectance, as a property and as a texture, is its reflectance */
    CHECK(find_prop(d1, "reflectance") && !find_prop(d1, "diffuse_reflectance"));
    const xml_child *tex = find_child(d2, "reflectance");
    CHECK(tex && !find_child(d2, "diffuse_reflectance"));
    /* ... on a diffuse BSDF only */
    CHECK(find_prop(pl, "diffuse_reflectance") && find_prop(pl, "int_ior") && find_child(pl, "UVMap"));
    if (tex) {
        /* uoffset, voffset, uscale, vscale -> to_uv = scale(2, 3, 1) translate(0.25, 0, 0) */
        const xml_node *t = tex->node;
        const xml_prop *uv = find_prop(t, "to_uv");
        CHECK(uv && uv->type == XML_PROP_TRANSFORM && t->prop_count == 2 && find_prop(t, "filter_type"));
        static const double want[16] = {2, 0, 0, 0.5, 0, 3, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1};
        for (int i = 0; uv && i < 16; i++)
            CHECK_NEAR(uv->matrix[i], want[i], 1e-12);
        CHECK(uv && uv->line == 6);
    }
    /* transforms and <lookAt>, booleans, references' names */
    const xml_prop *tw = find_prop(sph, "to_world");
    CHECK(tw && tw->type == XML_PROP_TRANSFORM && tw->matrix[11] == 1.0);
    CHECK(find_prop(sph, "flip_normals") && find_child(sph, "interior_medium"));
    xml_document_free(&doc);
    pbdr_context_release(ctx);
}

static void expect_error(pbdr_context *ctx, const char *text, const char *message)
{
    xml_document doc;
    pbdr_status st = xml_parse_string(ctx, text, NULL, NULL, 0, &doc);
    CHECK_MSG(st == PBDR_ERROR_PARSE && strstr(pbdr_last_error(ctx), message), "'%s': %s (wanted '%s')", text,
              st == PBDR_OK ? "parsed" : pbdr_last_error(ctx), message);
    if (st == PBDR_OK)
        xml_document_free(&doc);
}

TEST(xml_v1_upgrade_errors)
{
    pbdr_context *ctx = test_context(1);
    /* names that become the same name */
    expect_error(ctx, "<scene version='1.0.0'>\n<integrator type='path'>\n<integer name='maxDepth' value='3'/>\n"
                      "<integer name='max_depth' value='4'/>\n</integrator></scene>",
                 "<string>:4: duplicate parameter 'max_depth' in integrator 'path' (first given at line 3)");
    expect_error(ctx, "<scene version='1.0.0'>\n<bsdf type='diffuse'>\n<rgb name='reflectance' value='0.5'/>\n"
                      "<rgb name='diffuseReflectance' value='0.3'/>\n</bsdf></scene>",
                 "<string>:4: duplicate parameter 'reflectance' in bsdf 'diffuse' (first given at line 3)");
    expect_error(ctx, "<scene version='1.0.0'>\n<texture type='bitmap'>\n<transform name='toUV'/>\n"
                      "<float name='uscale' value='2'/>\n</texture></scene>",
                 "<string>:4: duplicate parameter 'to_uv' in texture 'bitmap' (first given at line 3)");
    expect_error(ctx, "<scene version='1.0.0'>\n<texture type='bitmap'>\n<string name='voffset' value='x'/>\n"
                      "</texture></scene>",
                 "<string>:3: 'voffset' must be a number (a version 1 texture offset or scale)");
    /* version 2.0 and later files are not upgraded: their camelCase names stay (and are then unknown) */
    pbdr_scene *sc = NULL;
    pbdr_status st = pbdr_scene_load_string(ctx, "<scene version='2.0.0'>\n<shape type='sphere'>\n"
                                                 "<boolean name='flipNormals' value='true'/>\n</shape></scene>",
                                            test_tmpdir(), NULL, &sc);
    CHECK_MSG(st != PBDR_OK && strstr(pbdr_last_error(ctx), "<string>:3: shape 'sphere' has no parameter 'flipNormals'"),
              "%s", st == PBDR_OK ? "loaded" : pbdr_last_error(ctx));
    pbdr_context_release(ctx);
}

static void put(const char *name, const char *text)
{
    test_write_bytes(test_path(name), text, strlen(text));
}

/* Each file is upgraded by its own version: a version 3 scene including a
 * version 0.6 file and the other way round. */
TEST(xml_v1_upgrade_follows_each_files_version)
{
    pbdr_context *ctx = test_context(1);
    put("old_part.xml", "<scene version='0.6.0'>\n<shape type='sphere'><boolean name='flipNormals' value='true'/>"
                        "</shape>\n</scene>\n");
    put("new_part.xml", "<scene version='3.0.0'>\n<shape type='sphere'><boolean name='flipNormals' value='true'/>"
                        "</shape>\n</scene>\n");
    put("new_includes_old.xml", "<scene version='3.0.0'>\n<include filename='old_part.xml'/>\n"
                                "<shape type='sphere'><boolean name='flip_normals' value='true'/></shape>\n</scene>\n");
    put("old_includes_new.xml", "<scene version='0.6.0'>\n<shape type='sphere'><boolean name='flipNormals' "
                                "value='true'/></shape>\n<include filename='new_part.xml'/>\n</scene>\n");
    put("old_includes_named.xml", "<scene version='0.6.0'>\n<shape type='sphere'>\n"
                                  "<include filename='old_medium.xml' name='interiorMedium'/>\n</shape>\n</scene>\n");
    put("old_medium.xml", "<medium type='homogeneous' version='0.6.0'><float name='sigmaT' value='2'/></medium>\n");
    pbdr_scene *sc = NULL;
    REQUIRE_OK(ctx, pbdr_scene_load_file(ctx, test_path("new_includes_old.xml"), NULL, &sc));
    pbdr_scene_release(sc);
    sc = NULL;
    pbdr_status st = pbdr_scene_load_file(ctx, test_path("old_includes_new.xml"), NULL, &sc);
    char want[1024];
    snprintf(want, sizeof want, "%s:2: shape 'sphere' has no parameter 'flipNormals'", test_path("new_part.xml"));
    CHECK_MSG(st != PBDR_OK && strstr(pbdr_last_error(ctx), want), "%s (wanted '%s')",
              st == PBDR_OK ? "loaded" : pbdr_last_error(ctx), want);
    if (sc)
        pbdr_scene_release(sc);
    /* an included object named by a version 0.6 include, with version 0.6 names inside */
    xml_document doc;
    REQUIRE_OK(ctx, xml_parse_file(ctx, test_path("old_includes_named.xml"), NULL, 0, &doc));
    const xml_node *shape = doc.root->children[0].node;
    const xml_child *m = find_child(shape, "interior_medium");
    CHECK(m && find_prop(m->node, "sigma_t"));
    xml_document_free(&doc);
    pbdr_context_release(ctx);
}

static pbdr_image *render_file(pbdr_context *ctx, const char *name)
{
    pbdr_scene *sc = NULL;
    REQUIRE_OK(ctx, pbdr_scene_load_file(ctx, test_path(name), NULL, &sc));
    pbdr_render_options ro;
    pbdr_render_options_init(&ro); /* spp 0: the scene's sample_count, so sampleCount must have been read */
    ro.seed = 5;
    ro.seed_set = 1;
    pbdr_image *img = NULL;
    REQUIRE_OK(ctx, pbdr_render(ctx, sc, &ro, &img, NULL));
    pbdr_scene_release(sc);
    return img;
}

/* A version 0.6 scene (camelCase everywhere, <lookAt>, a diffuse BSDF's
 * diffuseReflectance as a bitmap with uoffset / uscale / vscale) renders
 * bitwise as its version 3 rewrite, done by hand. */
TEST(xml_v1_scene_renders_as_its_v3_rewrite)
{
    pbdr_context *ctx = test_context(0);
    pbdr_image *tex = NULL;
    REQUIRE_OK(ctx, pbdr_image_create(ctx, 4, 4, 3, &tex));
    float *t = pbdr_image_data(tex);
    for (int i = 0; i < 48; i++)
        t[i] = (float)((i * 37) % 11) / 10.f;
    REQUIRE_OK(ctx, pbdr_image_write(ctx, tex, test_path("tex.exr")));
    pbdr_image_release(tex);
    static const char *const v1 =
        "<scene version='0.6.0'>\n"
        "<integrator type='path'><integer name='maxDepth' value='3'/><integer name='rrDepth' value='2'/></integrator>\n"
        "<sensor type='perspective'><float name='fov' value='40'/><string name='fovAxis' value='y'/>\n"
        "  <transform name='toWorld'><lookAt origin='0, 0, 4' target='0, 0, 0' up='0, 1, 0'/></transform>\n"
        "  <sampler type='independent'><integer name='sampleCount' value='6'/></sampler>\n"
        "  <film type='hdrfilm'><integer name='width' value='24'/><integer name='height' value='16'/>"
        "<string name='pixelFormat' value='rgb'/></film></sensor>\n"
        "<emitter type='constant'><rgb name='radiance' value='0.8'/></emitter>\n"
        "<shape type='sphere'><float name='radius' value='0.8'/>\n"
        "  <bsdf type='diffuse'><texture type='bitmap' name='diffuseReflectance'>"
        "<string name='filename' value='tex.exr'/><string name='filterType' value='nearest'/>\n"
        "    <float name='uoffset' value='0.3'/><float name='uscale' value='2'/><float name='vscale' value='3'/>"
        "</texture></bsdf></shape>\n"
        "<shape type='rectangle'><transform name='toWorld'><scale value='2'/><translate z='-1'/></transform>\n"
        "  <bsdf type='roughconductor'><float name='alpha' value='0.2'/><rgb name='specularReflectance' "
        "value='0.7'/></bsdf></shape>\n"
        "</scene>\n";
    static const char *const v3 =
        "<scene version='3.0.0'>\n"
        "<integrator type='path'><integer name='max_depth' value='3'/><integer name='rr_depth' value='2'/></integrator>\n"
        "<sensor type='perspective'><float name='fov' value='40'/><string name='fov_axis' value='y'/>\n"
        "  <transform name='to_world'><lookat origin='0, 0, 4' target='0, 0, 0' up='0, 1, 0'/></transform>\n"
        "  <sampler type='independent'><integer name='sample_count' value='6'/></sampler>\n"
        "  <film type='hdrfilm'><integer name='width' value='24'/><integer name='height' value='16'/>"
        "<string name='pixel_format' value='rgb'/></film></sensor>\n"
        "<emitter type='constant'><rgb name='radiance' value='0.8'/></emitter>\n"
        "<shape type='sphere'><float name='radius' value='0.8'/>\n"
        "  <bsdf type='diffuse'><texture type='bitmap' name='reflectance'>"
        "<string name='filename' value='tex.exr'/><string name='filter_type' value='nearest'/>\n"
        "    <transform name='to_uv'><translate x='0.3'/><scale x='2' y='3'/></transform></texture></bsdf></shape>\n"
        "<shape type='rectangle'><transform name='to_world'><scale value='2'/><translate z='-1'/></transform>\n"
        "  <bsdf type='roughconductor'><float name='alpha' value='0.2'/><rgb name='specular_reflectance' "
        "value='0.7'/></bsdf></shape>\n"
        "</scene>\n";
    put("v1.xml", v1);
    put("v3.xml", v3);
    char *no_uv = strdup(v3);
    char *at = strstr(no_uv, "<transform name='to_uv'>"), *end = strstr(at, "</transform>") + strlen("</transform>");
    memmove(at, end, strlen(end) + 1);
    put("v3_no_uv.xml", no_uv);
    free(no_uv);
    pbdr_image *a = render_file(ctx, "v1.xml"), *b = render_file(ctx, "v3.xml"), *c = render_file(ctx, "v3_no_uv.xml");
    size_t n = 24 * 16 * 3;
    CHECK(pbdr_image_width(a) == 24 && pbdr_image_height(b) == 16);
    CHECK_MSG(memcmp(pbdr_image_data(a), pbdr_image_data(b), n * sizeof(float)) == 0,
              "the version 0.6 scene renders differently from its rewrite");
    /* the test can tell: the texture transform changes the picture, and the picture is not black */
    double diff = 0.0, sum = 0.0;
    for (size_t i = 0; i < n; i++) {
        diff += fabs(pbdr_image_data(b)[i] - pbdr_image_data(c)[i]);
        sum += pbdr_image_data(b)[i];
    }
    CHECK_MSG(diff > 0.05 * sum && sum > 0.1 * (double)n, "to_uv does not matter (%.3g of %.3g)", diff, sum);
    pbdr_image_release(a);
    pbdr_image_release(b);
    pbdr_image_release(c);
    pbdr_context_release(ctx);
}

/* Mitsuba XML scene parsing and parameter queries (core/xml.c). */
#include "test.h"

#include <stdint.h>
#include <string.h>

#include "core/context.h"
#include "core/xml.h"

/* The index-th child of node (fails the test when missing). */
static xml_node *child(const xml_node *node, size_t index)
{
    if (index >= node->child_count) {
        test_fail(__FILE__, __LINE__, "<%s> has %zu children, wanted #%zu", node->tag, node->child_count, index);
        exit(1);
    }
    return node->children[index].node;
}

static const xml_prop *prop(const xml_node *node, const char *name)
{
    for (size_t i = 0; i < node->prop_count; i++)
        if (strcmp(node->props[i].name, name) == 0)
            return &node->props[i];
    test_fail(__FILE__, __LINE__, "<%s> has no property '%s'", node->tag, name);
    exit(1);
}

/* p' = M p for a row-major 4x4 and a point (w = 1) or direction (w = 0). */
static void apply(const double m[16], const double p[3], double w, double out[3])
{
    for (int i = 0; i < 3; i++)
        out[i] = m[i * 4] * p[0] + m[i * 4 + 1] * p[1] + m[i * 4 + 2] * p[2] + m[i * 4 + 3] * w;
}

/* Parses a scene made of one object wrapping body and returns its transform 'm'. */
static void parse_transform(const char *ops, double m[16])
{
    char text[2048];
    snprintf(text, sizeof text,
             "<scene version='3.0.0'><shape type='sphere'><transform name='m'>%s</transform></shape></scene>", ops);
    pbdr_context *ctx = test_context(0);
    xml_document doc;
    REQUIRE_OK(ctx, xml_parse_string(ctx, text, NULL, NULL, 0, &doc));
    const xml_prop *t = prop(child(doc.root, 0), "m");
    CHECK(t->type == XML_PROP_TRANSFORM);
    memcpy(m, t->matrix, sizeof t->matrix);
    xml_document_free(&doc);
    pbdr_context_release(ctx);
}

TEST(xml_defaults_substitution_and_defines)
{
    const char *text =
        "<?xml version='1.0'?>\n"
        "<scene version='3.0.0'>\n"
        "  <default name='spp' value='16'/>\n"
        "  <default name='spp_x' value='3'/>\n"
        "  <default name='kind' value='ind'/>\n"
        "  <default name='res' value='$spp'/>\n"
        "  <sampler type='$kind$kind'>\n"
        "    <integer name='sample_count' value='$spp'/>\n"
        "    <integer name='extra' value='$spp_x'/>\n"
        "    <string name='label' value='$spp-$spp_y'/>\n"
        "    <integer name='res' value=' $res '/>\n"
        "  </sampler>\n"
        "</scene>\n";
    pbdr_context *ctx = test_context(0);
    xml_document doc;
    REQUIRE_OK(ctx, xml_parse_string(ctx, text, NULL, NULL, 0, &doc));
    CHECK(doc.version_major == 3 && doc.version_minor == 0 && doc.version_patch == 0);
    CHECK(strcmp(doc.file, "<string>") == 0);
    CHECK(strcmp(doc.base_dir, ".") == 0);
    CHECK(strcmp(doc.root->tag, "scene") == 0 && doc.root->type == NULL);
    CHECK(doc.root->child_count == 1);
    xml_node *s = child(doc.root, 0);
    CHECK(strcmp(s->tag, "sampler") == 0 && strcmp(s->type, "indind") == 0);
    CHECK(s->line == 7 && s->file == doc.file);
    CHECK(prop(s, "sample_count")->number == 16);
    CHECK(prop(s, "sample_count")->line == 8);
    CHECK(prop(s, "extra")->number == 3); /* the longest defined name wins */
    /* "$spp_y": spp_y is not defined, spp is: Mitsuba substitutes the prefix */
    CHECK(strcmp(prop(s, "label")->string, "16-16_y") == 0);
    CHECK(prop(s, "res")->number == 16);
    xml_document_free(&doc);

    /* defines override defaults (Mitsuba's -D) */
    xml_define defs[] = {{"spp", "4"}, {"kind", "x"}};
    REQUIRE_OK(ctx, xml_parse_string(ctx, text, "/data/scenes", defs, 2, &doc));
    s = child(doc.root, 0);
    CHECK(strcmp(s->type, "xx") == 0);
    CHECK(prop(s, "sample_count")->number == 4);
    CHECK(prop(s, "res")->number == 4);
    CHECK(strcmp(doc.base_dir, "/data/scenes") == 0);
    char *path = xml_resolve_path(&doc, "meshes/a.obj");
    CHECK(path && strcmp(path, "/data/scenes/meshes/a.obj") == 0);
    free(path);
    path = xml_resolve_path(&doc, "/abs/b.ply");
    CHECK(path && strcmp(path, "/abs/b.ply") == 0);
    free(path);
    xml_document_free(&doc);
    pbdr_context_release(ctx);
}

TEST(xml_nested_children_refs_and_alias)
{
    const char *text =
        "<scene version='2.1.0'>\n"
        "  <shape type='obj' id='a'>\n"                         /* 2 */
        "    <ref id='later' name='bsdf'/>\n"                   /* 3: refers forwards */
        "    <emitter type='area'><rgb name='radiance' value='1 2 3'/></emitter>\n"
        "    <medium type='homogeneous' name='interior'/>\n"    /* 5 */
        "  </shape>\n"
        "  <bsdf type='diffuse' id='later'/>\n"                 /* 7 */
        "  <alias id='later' as='other'/>\n"
        "  <shape type='sphere'><ref id='other'/><ref id='later'/></shape>\n"
        "</scene>\n";
    pbdr_context *ctx = test_context(0);
    xml_document doc;
    REQUIRE_OK(ctx, xml_parse_string(ctx, text, NULL, NULL, 0, &doc));
    CHECK(doc.root->child_count == 3);
    xml_node *a = child(doc.root, 0), *bsdf = child(doc.root, 1), *sphere = child(doc.root, 2);
    CHECK(strcmp(a->id, "a") == 0 && strcmp(a->type, "obj") == 0 && a->line == 2);
    CHECK(a->child_count == 3);
    CHECK(a->children[0].is_ref && a->children[0].node == bsdf && a->children[0].line == 3);
    CHECK(a->children[0].name && strcmp(a->children[0].name, "bsdf") == 0);
    CHECK(!a->children[1].is_ref && a->children[1].name == NULL);
    CHECK(strcmp(a->children[1].node->tag, "emitter") == 0);
    CHECK(prop(a->children[1].node, "radiance")->vec[2] == 3);
    CHECK(strcmp(a->children[2].name, "interior") == 0 && strcmp(a->children[2].node->name, "interior") == 0);
    CHECK(strcmp(bsdf->tag, "bsdf") == 0 && !doc.root->children[1].is_ref);
    CHECK(sphere->child_count == 2 && sphere->children[0].node == bsdf && sphere->children[1].node == bsdf);
    CHECK(sphere->id == NULL);
    xml_document_free(&doc);
    pbdr_context_release(ctx);
}

TEST(xml_transform_composition)
{
    double m[16], out[3];
    /* translate, then scale: p' = s * (p + t) */
    parse_transform("<translate x='1' y='2' z='3'/><scale value='2'/>", m);
    apply(m, (double[3]){1, 1, 1}, 1, out);
    CHECK_NEAR(out[0], 4, 1e-12);
    CHECK_NEAR(out[1], 6, 1e-12);
    CHECK_NEAR(out[2], 8, 1e-12);
    /* the other order, non-uniform scale and value= translation */
    parse_transform("<scale x='2' z='3'/><translate value='1, 2, 3'/>", m);
    apply(m, (double[3]){1, 1, 1}, 1, out);
    CHECK_NEAR(out[0], 3, 1e-12);
    CHECK_NEAR(out[1], 3, 1e-12); /* y scale defaults to 1 */
    CHECK_NEAR(out[2], 6, 1e-12);
    /* a row-major matrix, 16 and 9 values */
    parse_transform("<matrix value='1 0 0 5  0 1 0 6  0 0 1 7  0 0 0 1'/>", m);
    CHECK(m[3] == 5 && m[7] == 6 && m[11] == 7 && m[15] == 1);
    parse_transform("<matrix value='0 -1 0, 1 0 0, 0 0 1'/>", m);
    CHECK(m[1] == -1 && m[4] == 1 && m[3] == 0 && m[15] == 1);
    /* an empty transform is the identity */
    parse_transform("", m);
    for (int i = 0; i < 16; i++)
        CHECK(m[i] == (i % 5 == 0 ? 1.0 : 0.0));
}

TEST(xml_rotate_z_90_maps_x_to_y)
{
    double m[16], out[3];
    parse_transform("<rotate z='1' angle='90'/>", m);
    apply(m, (double[3]){1, 0, 0}, 0, out);
    CHECK_NEAR(out[0], 0, 1e-12);
    CHECK_NEAR(out[1], 1, 1e-12);
    CHECK_NEAR(out[2], 0, 1e-12);
    /* axis via value=, not normalised: y rotated 90 degrees about x gives z */
    parse_transform("<rotate value='3, 0, 0' angle='90'/>", m);
    apply(m, (double[3]){0, 1, 0}, 0, out);
    CHECK_NEAR(out[0], 0, 1e-12);
    CHECK_NEAR(out[1], 0, 1e-12);
    CHECK_NEAR(out[2], 1, 1e-12);
}

TEST(xml_lookat)
{
    double m[16], out[3];
    parse_transform("<lookat origin='1, 2, 3' target='4, 6, 3' up='0, 0, 1'/>", m);
    apply(m, (double[3]){0, 0, 1}, 0, out);
    CHECK_NEAR(out[0], 0.6, 1e-12);
    CHECK_NEAR(out[1], 0.8, 1e-12);
    CHECK_NEAR(out[2], 0.0, 1e-12);
    apply(m, (double[3]){0, 0, 0}, 1, out);
    CHECK_NEAR(out[0], 1, 1e-12);
    CHECK_NEAR(out[1], 2, 1e-12);
    CHECK_NEAR(out[2], 3, 1e-12);
    /* local +y is the up vector made orthogonal; local +x = up x dir */
    apply(m, (double[3]){0, 1, 0}, 0, out);
    CHECK_NEAR(out[2], 1, 1e-12);
    apply(m, (double[3]){1, 0, 0}, 0, out);
    CHECK_NEAR(out[0], -0.8, 1e-12);
    CHECK_NEAR(out[1], 0.6, 1e-12);

    /* no up, and an up parallel to the view direction: still a rotation */
    const char *cases[] = {"<lookat origin='0 0 0' target='0 0 -2'/>",
                           "<lookat origin='0 0 0' target='0 3 0' up='0 1 0'/>"};
    for (int c = 0; c < 2; c++) {
        parse_transform(cases[c], m);
        for (int i = 0; i < 3; i++)
            for (int j = 0; j < 3; j++) {
                double dot = 0;
                for (int k = 0; k < 3; k++)
                    dot += m[k * 4 + i] * m[k * 4 + j];
                CHECK_NEAR(dot, i == j ? 1.0 : 0.0, 1e-12);
            }
    }
    apply(m, (double[3]){0, 0, 1}, 0, out);
    CHECK_NEAR(out[1], 1, 1e-12);
}

TEST(xml_values)
{
    const char *text =
        "<scene version='3.0.0'>\n"
        "  <bsdf type='x'>\n"
        "    <rgb name='gray' value='0.5'/>\n"
        "    <rgb name='color' value='0.1,0.2 , 0.3'/>\n"
        "    <spectrum name='uniform' value='2.5'/>\n"
        "    <point name='p' x='1' z='3'/>\n"
        "    <vector name='v' value='7'/>\n"
        "    <boolean name='t' value='TRUE'/>\n"
        "    <boolean name='f' value='false'/>\n"
        "    <integer name='i' value='-42'/>\n"
        "    <float name='e' value='1e-3 '/>\n"
        "    <string name='empty' value=''/>\n"
        "    <string name='amp' value='a&amp;b'/>\n"
        "  </bsdf>\n"
        "</scene>\n";
    pbdr_context *ctx = test_context(0);
    xml_document doc;
    REQUIRE_OK(ctx, xml_parse_string(ctx, text, NULL, NULL, 0, &doc));
    xml_node *b = child(doc.root, 0);
    const xml_prop *gray = prop(b, "gray");
    CHECK(gray->type == XML_PROP_RGB && gray->vec[0] == 0.5 && gray->vec[1] == 0.5 && gray->vec[2] == 0.5);
    CHECK(prop(b, "color")->vec[1] == 0.2 && prop(b, "color")->vec[2] == 0.3);
    CHECK(prop(b, "uniform")->type == XML_PROP_SPECTRUM && prop(b, "uniform")->spectrum.kind == SPECTRUM_UNIFORM &&
          prop(b, "uniform")->spectrum.value == 2.5);
    CHECK(prop(b, "p")->vec[0] == 1 && prop(b, "p")->vec[1] == 0 && prop(b, "p")->vec[2] == 3);
    CHECK(prop(b, "v")->type == XML_PROP_VECTOR && prop(b, "v")->vec[1] == 7);
    CHECK(prop(b, "t")->number == 1 && prop(b, "f")->number == 0);
    CHECK(prop(b, "i")->number == -42);
    CHECK(prop(b, "e")->number == 1e-3);
    CHECK(strcmp(prop(b, "empty")->string, "") == 0);
    CHECK(strcmp(prop(b, "amp")->string, "a&b") == 0);

    /* the same values through a query */
    xml_query q = xml_query_begin(ctx, &doc, b);
    double c[3];
    CHECK(xml_color(&q, "gray", NULL, c) == 1 && c[2] == 0.5);
    CHECK(xml_color(&q, "uniform", NULL, c) == 1 && c[0] == 2.5 && c[1] == 2.5 && c[2] == 2.5);
    CHECK(xml_color(&q, "e", NULL, c) == 1 && c[1] == 1e-3); /* a float as a gray value */
    CHECK(xml_color(&q, "missing", (double[3]){1, 2, 3}, c) == 0 && c[2] == 3);
    CHECK(xml_vec3(&q, "p", NULL, c) == 1 && c[2] == 3);
    CHECK(xml_vec3(&q, "v", NULL, c) == 1 && c[0] == 7);
    CHECK(xml_bool(&q, "t", 0) == 1 && xml_bool(&q, "f", 1) == 0);
    CHECK(xml_int(&q, "i", 0) == -42);
    CHECK(xml_float(&q, "i", 0) == -42); /* integers are floats too */
    CHECK(xml_float(&q, "nothing", 1.5) == 1.5);
    CHECK(xml_has(&q, "color") && !xml_has(&q, "nothing"));
    CHECK(xml_color(&q, "color", NULL, c) == 1);
    CHECK(strcmp(xml_string(&q, "amp", "?"), "a&b") == 0);
    static const char *const choices[] = {"", "x", NULL};
    CHECK(xml_enum(&q, "empty", choices, "x") == 0);
    double m[16];
    CHECK(xml_transform(&q, "none", m) == 0 && m[0] == 1 && m[1] == 0);
    CHECK(xml_query_end(&q) == PBDR_OK);
    xml_document_free(&doc);
    pbdr_context_release(ctx);
}

TEST(xml_query_type_mismatch)
{
    const char *text =
        "<scene version='3.0.0'>\n"
        "  <bsdf type='diffuse'>\n"
        "    <string name='reflectance' value='red'/>\n"
        "    <float name='n' value='2.5'/>\n"
        "    <float name='k' value='3'/>\n"
        "  </bsdf>\n"
        "</scene>\n";
    pbdr_context *ctx = test_context(0);
    xml_document doc;
    REQUIRE_OK(ctx, xml_parse_string(ctx, text, NULL, NULL, 0, &doc));
    xml_query q = xml_query_begin(ctx, &doc, child(doc.root, 0));
    CHECK(xml_int(&q, "k", 0) == 3); /* an integral float is an integer */
    CHECK(q.status == PBDR_OK);
    double c[3];
    CHECK(xml_color(&q, "reflectance", (double[3]){0.5, 0.5, 0.5}, c) == 0 && c[0] == 0.5);
    CHECK(q.status == PBDR_ERROR_PARSE);
    const char *msg = pbdr_last_error(ctx);
    CHECK_MSG(strcmp(msg, "<string>:3: bsdf 'diffuse': parameter 'reflectance' must be an rgb, "
                          "spectrum or float, not a string") == 0, "message: %s", msg);
    /* the first error sticks; later reads return their defaults */
    CHECK(xml_float(&q, "n", 7) == 7);
    CHECK(xml_query_end(&q) == PBDR_ERROR_PARSE);
    CHECK(strstr(pbdr_last_error(ctx), ":3:") != NULL);

    q = xml_query_begin(ctx, &doc, child(doc.root, 0));
    CHECK(xml_int(&q, "n", 9) == 9);
    CHECK(q.status == PBDR_ERROR_PARSE);
    CHECK_MSG(strstr(pbdr_last_error(ctx), "<string>:4: bsdf 'diffuse': parameter 'n' must be an integer"),
              "message: %s", pbdr_last_error(ctx));

    q = xml_query_begin(ctx, &doc, child(doc.root, 0));
    static const char *const choices[] = {"green", "blue", NULL};
    CHECK(xml_enum(&q, "reflectance", choices, "blue") == 1);
    CHECK(q.status == PBDR_ERROR_UNSUPPORTED);
    CHECK_MSG(strstr(pbdr_last_error(ctx), "<string>:3: ") && strstr(pbdr_last_error(ctx), "'green', 'blue'"),
              "message: %s", pbdr_last_error(ctx));

    q = xml_query_begin(ctx, &doc, child(doc.root, 0));
    CHECK(xml_query_fail(&q, PBDR_ERROR_UNSUPPORTED, "no %s here", "luck") == PBDR_ERROR_UNSUPPORTED);
    CHECK_MSG(strcmp(pbdr_last_error(ctx), "<string>:2: bsdf 'diffuse': no luck here") == 0, "message: %s",
              pbdr_last_error(ctx));
    xml_document_free(&doc);
    pbdr_context_release(ctx);
}

TEST(xml_query_end_reports_unused_parameter)
{
    const char *text =
        "<scene version='3.0.0'>\n"
        "  <shape type='obj'>\n"
        "    <string name='filename' value='a.obj'/>\n"
        "    <boolean name='foo' value='true'/>\n"
        "  </shape>\n"
        "</scene>\n";
    pbdr_context *ctx = test_context(0);
    xml_document doc;
    REQUIRE_OK(ctx, xml_parse_string(ctx, text, NULL, NULL, 0, &doc));
    xml_query q = xml_query_begin(ctx, &doc, child(doc.root, 0));
    CHECK(strcmp(xml_string(&q, "filename", NULL), "a.obj") == 0);
    CHECK(xml_query_end(&q) == PBDR_ERROR_UNSUPPORTED);
    CHECK_MSG(strcmp(pbdr_last_error(ctx), "<string>:4: shape 'obj' has no parameter 'foo'") == 0, "message: %s",
              pbdr_last_error(ctx));
    xml_document_free(&doc);
    pbdr_context_release(ctx);
}

/* "<string>:LINE: " (any line when line is 0). */
static int has_location(const char *msg, const char *file, int line)
{
    size_t n = strlen(file);
    if (strncmp(msg, file, n) != 0 || msg[n] != ':')
        return 0;
    char *end = NULL;
    long got = strtol(msg + n + 1, &end, 10);
    return end != msg + n + 1 && *end == ':' && got > 0 && (line == 0 || got == line);
}

typedef struct bad_case {
    const char *what;
    const char *text;
    pbdr_status status;
    int line;           /* 0: any */
    const char *expect; /* a substring of the message, or NULL */
} bad_case;

#define HEAD "<scene version='3.0.0'>\n"

static const bad_case bad_cases[] = {
    {"truncated", HEAD "<shape type='obj'>\n<float name='x' value='1'/>\n", PBDR_ERROR_PARSE, 0, NULL},
    {"mismatched end tag", HEAD "<shape type='obj'>\n</bsdf></scene>\n", PBDR_ERROR_PARSE, 3, NULL},
    {"property under scene", HEAD "<float name='x' value='1'/>\n</scene>", PBDR_ERROR_PARSE, 2, "scene"},
    {"unknown tag", HEAD "<shape type='obj'>\n<foo/>\n</shape></scene>", PBDR_ERROR_PARSE, 3, "foo"},
    {"unknown object tag", HEAD "<camera type='x'/>\n</scene>", PBDR_ERROR_PARSE, 2, "camera"},
    {"missing type", HEAD "<bsdf id='a'/>\n</scene>", PBDR_ERROR_PARSE, 2, "type"},
    {"duplicate id", HEAD "<bsdf type='a' id='x'/>\n<bsdf type='b' id='x'/>\n</scene>", PBDR_ERROR_PARSE, 3,
     "line 2"},
    {"undefined ref", HEAD "<shape type='sphere'>\n<ref id='nope'/>\n</shape></scene>", PBDR_ERROR_PARSE, 3, "nope"},
    {"undefined $name", HEAD "<shape type='$shape_kind'/>\n</scene>", PBDR_ERROR_PARSE, 2, "$shape_kind"},
    {"default after its use", HEAD "<shape type='$k'/>\n<default name='k' value='obj'/>\n</scene>",
     PBDR_ERROR_PARSE, 2, "$k"},
    {"NaN literal", HEAD "<shape type='sphere'>\n<float name='radius' value='nan'/>\n</shape></scene>",
     PBDR_ERROR_NUMERIC, 3, "nan"},
    {"Inf in rgb", HEAD "<bsdf type='d'>\n<rgb name='c' value='1, inf, 0'/>\n</bsdf></scene>",
     PBDR_ERROR_NUMERIC, 3, NULL},
    {"overflowing float", HEAD "<bsdf type='d'>\n<float name='c' value='1e999'/>\n</bsdf></scene>",
     PBDR_ERROR_NUMERIC, 3, NULL},
    {"float 1.5x", HEAD "<shape type='sphere'>\n<float name='radius' value='1.5x'/>\n</shape></scene>",
     PBDR_ERROR_PARSE, 3, "1.5x"},
    {"integer 2.5", HEAD "<sampler type='independent'>\n<integer name='sample_count' value='2.5'/>\n</sampler>"
     "</scene>", PBDR_ERROR_PARSE, 3, "2.5"},
    {"bad boolean", HEAD "<shape type='obj'>\n<boolean name='flip' value='yes'/>\n</shape></scene>",
     PBDR_ERROR_PARSE, 3, "yes"},
    {"boolean 1", HEAD "<shape type='obj'>\n<boolean name='flip' value='1'/>\n</shape></scene>",
     PBDR_ERROR_PARSE, 3, NULL},
    {"version 0.5", "<scene version='0.5'>\n</scene>", PBDR_ERROR_PARSE, 1, "0.5"},
    {"version 3.0", "<scene version='3.0'>\n</scene>", PBDR_ERROR_PARSE, 1, "3.0"},
    {"missing version", "<scene>\n<shape type='obj'/>\n</scene>", PBDR_ERROR_PARSE, 1, "version"},
    {"empty document", "", PBDR_ERROR_PARSE, 1, NULL},
    {"blank document", "  \n\n ", PBDR_ERROR_PARSE, 1, NULL},
    {"root not scene", "<shape version='3.0.0' type='obj'/>", PBDR_ERROR_PARSE, 1, "scene"},
    {"nested scene", HEAD "<shape type='obj'>\n<scene version='3.0.0'/>\n</shape></scene>", PBDR_ERROR_PARSE, 3,
     NULL},
    {"duplicate parameter", HEAD "<shape type='obj'>\n<float name='a' value='1'/>\n<integer name='a' value='2'/>\n"
     "</shape></scene>", PBDR_ERROR_PARSE, 4, "line 3"},
    {"duplicate named child", HEAD "<shape type='obj'>\n<rgb name='a' value='1'/>\n<texture type='t' name='a'/>\n"
     "</shape></scene>", PBDR_ERROR_PARSE, 4, "line 3"},
    {"transform op outside transform", HEAD "<shape type='obj'>\n<translate x='1'/>\n</shape></scene>",
     PBDR_ERROR_PARSE, 3, "translate"},
    {"property inside transform", HEAD "<shape type='obj'>\n<transform name='t'>\n<float name='a' value='1'/>\n"
     "</transform></shape></scene>", PBDR_ERROR_PARSE, 4, "float"},
    {"child of a property", HEAD "<shape type='obj'>\n<float name='a' value='1'>\n<bsdf type='x'/>\n"
     "</float></shape></scene>", PBDR_ERROR_PARSE, 4, NULL},
    {"unexpected attribute", HEAD "<shape type='obj' colour='red'/>\n</scene>", PBDR_ERROR_PARSE, 2, "colour"},
    {"text content", HEAD "<shape type='obj'>\nhello\n</shape></scene>", PBDR_ERROR_PARSE, 0, "text"},
    {"missing include", HEAD "<include filename='no-such-file.xml'/>\n</scene>", PBDR_ERROR_IO, 2,
     "<include>: file 'no-such-file.xml' not found (looked in '.')"},
    {"missing path", HEAD "<path value='no-such-folder'/>\n</scene>", PBDR_ERROR_IO, 2,
     "<path>: folder 'no-such-folder' not found (looked in '.')"},
    {"missing spectrum file", HEAD "<emitter type='area'>\n<spectrum name='radiance' filename='no-such.spd'/>\n"
     "</emitter></scene>", PBDR_ERROR_IO, 3, "spectrum file 'no-such.spd' not found"},
    {"rgb with 2 values", HEAD "<bsdf type='d'>\n<rgb name='c' value='1 2'/>\n</bsdf></scene>", PBDR_ERROR_PARSE,
     3, NULL},
    {"matrix with 5 values", HEAD "<shape type='obj'>\n<transform name='t'>\n<matrix value='1 2 3 4 5'/>\n"
     "</transform></shape></scene>", PBDR_ERROR_PARSE, 4, NULL},
    {"rotate without angle", HEAD "<shape type='obj'>\n<transform name='t'>\n<rotate x='1'/>\n"
     "</transform></shape></scene>", PBDR_ERROR_PARSE, 4, "angle"},
    {"lookat origin = target", HEAD "<sensor type='p'>\n<transform name='t'>\n<lookat origin='1 1 1' target='1 1 1'/>"
     "\n</transform></sensor></scene>", PBDR_ERROR_PARSE, 4, NULL},
    {"cyclic refs", HEAD "<bsdf type='a' id='x'>\n<ref id='y'/>\n</bsdf>\n<bsdf type='b' id='y'>\n<ref id='x'/>\n"
     "</bsdf></scene>", PBDR_ERROR_PARSE, 0, "cycle"},
    {"self reference", HEAD "<bsdf type='a' id='x'>\n<ref id='x'/>\n</bsdf></scene>", PBDR_ERROR_PARSE, 3, "cycle"},
    {"alias of a later id", HEAD "<alias id='x' as='y'/>\n<bsdf type='a' id='x'/>\n</scene>", PBDR_ERROR_PARSE, 2,
     "before"},
    {"reserved id", HEAD "<bsdf type='a' id='_x'/>\n</scene>", PBDR_ERROR_PARSE, 2, "_x"},
    {"doctype", "<!DOCTYPE scene [<!ENTITY e 'x'>]>\n<scene version='3.0.0'/>", PBDR_ERROR_UNSUPPORTED, 0,
     "DOCTYPE"},
    {"two roots", HEAD "</scene>\n<scene version='3.0.0'/>", PBDR_ERROR_PARSE, 3, NULL},
};

static void check_bad(const char *what, const char *text, pbdr_status status, int line, const char *expect)
{
    pbdr_context *ctx = test_context(0);
    xml_document doc;
    pbdr_status got = xml_parse_string(ctx, text, NULL, NULL, 0, &doc);
    const char *msg = pbdr_last_error(ctx);
    CHECK_MSG(got == status, "%s: status %s, expected %s (%s)", what, pbdr_status_string(got),
              pbdr_status_string(status), msg);
    CHECK_MSG(has_location(msg, "<string>", line), "%s: message '%s' does not start with <string>:%d:", what, msg,
              line);
    CHECK_MSG(!expect || strstr(msg, expect), "%s: message '%s' does not mention '%s'", what, msg, expect);
    CHECK(doc.root == NULL && doc.priv == NULL && doc.file == NULL);
    xml_document_free(&doc);
    pbdr_context_release(ctx);
}

TEST(xml_malformed_documents)
{
    for (size_t i = 0; i < sizeof bad_cases / sizeof bad_cases[0]; i++) {
        const bad_case *c = &bad_cases[i];
        check_bad(c->what, c->text, c->status, c->line, c->expect);
    }
}

TEST(xml_limits)
{
    /* 100 nested objects */
    size_t cap = 64 * 1024;
    char *text = malloc(cap);
    size_t n = (size_t)snprintf(text, cap, "%s", HEAD);
    for (int i = 0; i < 100; i++)
        n += (size_t)snprintf(text + n, cap - n, "<texture type='t'>\n");
    for (int i = 0; i < 100; i++)
        n += (size_t)snprintf(text + n, cap - n, "</texture>");
    snprintf(text + n, cap - n, "</scene>");
    check_bad("deep nesting", text, PBDR_ERROR_LIMIT, 0, "deeper");

    /* a 1000-byte define used 2000 times: 2 MB > XML_MAX_VALUE_BYTES */
    n = (size_t)snprintf(text, cap, "<scene version='3.0.0'>\n<default name='a' value='");
    for (int i = 0; i < 1000; i++)
        text[n++] = 'x';
    n += (size_t)snprintf(text + n, cap - n, "'/>\n<shape type='obj'>\n<string name='s' value='");
    for (int i = 0; i < 2000; i++)
        n += (size_t)snprintf(text + n, cap - n, "$a");
    snprintf(text + n, cap - n, "'/>\n</shape></scene>");
    check_bad("huge substitution", text, PBDR_ERROR_LIMIT, 4, NULL);
    free(text);

    /* nesting just inside the limit is fine */
    pbdr_context *ctx = test_context(0);
    xml_document doc;
    char small[8192];
    n = (size_t)snprintf(small, sizeof small, "%s", HEAD);
    for (int i = 0; i < XML_MAX_DEPTH; i++)
        n += (size_t)snprintf(small + n, sizeof small - n, "<texture type='t'>");
    for (int i = 0; i < XML_MAX_DEPTH; i++)
        n += (size_t)snprintf(small + n, sizeof small - n, "</texture>");
    snprintf(small + n, sizeof small - n, "</scene>");
    REQUIRE_OK(ctx, xml_parse_string(ctx, small, NULL, NULL, 0, &doc));
    xml_document_free(&doc);
    pbdr_context_release(ctx);
}

static const char *write_text(const char *name, const char *text)
{
    static char path[4096];
    snprintf(path, sizeof path, "%s/%s", test_tmpdir(), name);
    FILE *fp = fopen(path, "wb");
    if (!fp || fputs(text, fp) < 0 || fclose(fp) != 0) {
        test_fail(__FILE__, __LINE__, "cannot write %s", path);
        exit(1);
    }
    return path;
}

TEST(xml_file_errors_name_the_file)
{
    pbdr_context *ctx = test_context(0);
    xml_document doc;
    const char *path = write_text("bad.xml", HEAD "<shape type='obj'>\n<float name='r' value='x'/>\n</shape></scene>");
    CHECK(xml_parse_file(ctx, path, NULL, 0, &doc) == PBDR_ERROR_PARSE);
    CHECK_MSG(has_location(pbdr_last_error(ctx), path, 3), "message: %s", pbdr_last_error(ctx));

    path = write_text("truncated.xml", HEAD "<shape type='obj'>\n");
    CHECK(xml_parse_file(ctx, path, NULL, 0, &doc) == PBDR_ERROR_PARSE);
    CHECK_MSG(has_location(pbdr_last_error(ctx), path, 0), "message: %s", pbdr_last_error(ctx));

    path = write_text("empty.xml", "");
    CHECK(xml_parse_file(ctx, path, NULL, 0, &doc) == PBDR_ERROR_PARSE);
    CHECK_MSG(has_location(pbdr_last_error(ctx), path, 1), "message: %s", pbdr_last_error(ctx));

    char missing[4200];
    snprintf(missing, sizeof missing, "%s/missing.xml", test_tmpdir());
    CHECK(xml_parse_file(ctx, missing, NULL, 0, &doc) == PBDR_ERROR_IO);
    CHECK(strstr(pbdr_last_error(ctx), missing) != NULL);

    path = write_text("good.xml", HEAD "<shape type='obj'>\n<string name='filename' value='m.obj'/>\n</shape></scene>");
    REQUIRE_OK(ctx, xml_parse_file(ctx, path, NULL, 0, &doc));
    CHECK(strcmp(doc.file, path) == 0 && strcmp(doc.base_dir, test_tmpdir()) == 0);
    CHECK(strcmp(child(doc.root, 0)->file, path) == 0);
    char *resolved = xml_resolve_path(&doc, "m.obj");
    char expected[4200];
    snprintf(expected, sizeof expected, "%s/m.obj", test_tmpdir());
    CHECK(resolved && strcmp(resolved, expected) == 0);
    free(resolved);
    xml_document_free(&doc);
    pbdr_context_release(ctx);
}

static void check_cbox(const char *path, const xml_define *defines, size_t count, double spp)
{
    pbdr_context *ctx = test_context(0);
    xml_document doc;
    REQUIRE_OK(ctx, xml_parse_file(ctx, path, defines, count, &doc));
    size_t shapes = 0, bsdfs = 0;
    xml_node *sensor = NULL, *integrator = NULL;
    for (size_t i = 0; i < doc.root->child_count; i++) {
        xml_node *n = doc.root->children[i].node;
        shapes += strcmp(n->tag, "shape") == 0;
        bsdfs += strcmp(n->tag, "bsdf") == 0;
        if (strcmp(n->tag, "sensor") == 0)
            sensor = n;
        if (strcmp(n->tag, "integrator") == 0)
            integrator = n;
    }
    CHECK(shapes == 8 && bsdfs == 6);
    if (!sensor || !integrator) {
        test_fail(__FILE__, __LINE__, "no sensor or integrator");
        exit(1);
    }
    CHECK(strcmp(integrator->type, "path") == 0);
    xml_query q = xml_query_begin(ctx, &doc, integrator);
    CHECK(xml_int(&q, "max_depth", 0) == 6);
    CHECK(xml_query_end(&q) == PBDR_OK);

    q = xml_query_begin(ctx, &doc, sensor);
    CHECK_NEAR(xml_float(&q, "fov", 0), 39.3077, 1e-12);
    double m[16], out[3];
    CHECK(xml_transform(&q, "to_world", m) == 1);
    apply(m, (double[3]){0, 0, 0}, 1, out);
    CHECK_NEAR(out[2], 4, 1e-12);
    apply(m, (double[3]){0, 0, 1}, 0, out);
    CHECK_NEAR(out[2], -1, 1e-12);
    static const char *const axes[] = {"x", "y", "diagonal", "smaller", "larger", NULL};
    CHECK(xml_enum(&q, "fov_axis", axes, "x") == 3);
    xml_float(&q, "near_clip", 0);
    xml_float(&q, "far_clip", 0);
    xml_float(&q, "focus_distance", 0);
    CHECK(xml_query_end(&q) == PBDR_OK);

    xml_node *sampler = NULL, *film = NULL;
    for (size_t i = 0; i < sensor->child_count; i++) {
        if (strcmp(sensor->children[i].node->tag, "sampler") == 0)
            sampler = sensor->children[i].node;
        if (strcmp(sensor->children[i].node->tag, "film") == 0)
            film = sensor->children[i].node;
    }
    if (!sampler || !film) {
        test_fail(__FILE__, __LINE__, "no sampler or film in the sensor");
        exit(1);
    }
    q = xml_query_begin(ctx, &doc, sampler);
    CHECK(xml_int(&q, "sample_count", 0) == (int64_t)spp);
    CHECK(xml_query_end(&q) == PBDR_OK);
    CHECK(prop(film, "width")->number == 256);

    /* every shape's bsdf is a ref to a top-level bsdf */
    xml_node *light = child(doc.root, 8);
    CHECK(strcmp(light->id, "light") == 0);
    CHECK(light->children[0].is_ref && strcmp(light->children[0].node->id, "white") == 0);
    xml_document_free(&doc);
    pbdr_context_release(ctx);
}

TEST(xml_shared_cbox)
{
    const char *dir = test_shared_scenes();
    if (!dir)
        test_skip("no shared scenes");
    char path[4200];
    snprintf(path, sizeof path, "%s/mitsuba-cbox/cbox.xml", dir);
    check_cbox(path, NULL, 0, 128);
    xml_define spp = {"spp", "4"};
    check_cbox(path, &spp, 1, 4);
}

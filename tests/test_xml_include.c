/* <include> and <path> (core/xml.c): Mitsuba 3's search-path rules, document
 * order, defines, ids and refs across files, and every error case with its
 * exact message, through the library and through `pbdr info`. */
#include "test.h"

#include <errno.h>
#include <stdint.h>
#include <string.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>

#include "core/context.h"
#include "core/xml.h"
#include "pbdr.h"

#define HEAD "<scene version='3.0.0'>\n"

/* Writes text to test_tmpdir()/rel, creating the folders on the way. */
static void put(const char *rel, const char *text)
{
    char path[4096];
    snprintf(path, sizeof path, "%s/%s", test_tmpdir(), rel);
    for (char *slash = strchr(path + strlen(test_tmpdir()) + 1, '/'); slash; slash = strchr(slash + 1, '/')) {
        *slash = '\0';
        if (mkdir(path, 0755) != 0 && errno != EEXIST) {
            test_fail(__FILE__, __LINE__, "cannot make %s", path);
            exit(1);
        }
        *slash = '/';
    }
    test_write_bytes(path, text, strlen(text));
}

static xml_node *child(const xml_node *node, size_t index)
{
    if (index >= node->child_count) {
        test_fail(__FILE__, __LINE__, "<%s> has %zu children, wanted #%zu", node->tag, node->child_count, index);
        exit(1);
    }
    return node->children[index].node;
}

static double number(const xml_node *node, const char *name)
{
    for (size_t i = 0; i < node->prop_count; i++)
        if (strcmp(node->props[i].name, name) == 0)
            return node->props[i].number;
    test_fail(__FILE__, __LINE__, "<%s> has no property '%s'", node->tag, name);
    exit(1);
}

static int is(const char *a, const char *b)
{
    return a && b && strcmp(a, b) == 0;
}

/* The library's message for a scene that must fail (in the XML layer, or
 * when the scene is built from the parsed document), and when cli is set the
 * same through `pbdr info`: exit status 1 and exactly "pbdr: error: MESSAGE\n"
 * (a few cases of each kind: every run of the command costs a quarter of a
 * second). */
static void expect_failure_in(const char *rel, pbdr_status status, const char *expected, int cli)
{
    const char *path = test_path(rel);
    pbdr_context *ctx = test_context(1);
    pbdr_scene *sc = NULL;
    pbdr_status got = pbdr_scene_load_file(ctx, path, NULL, &sc);
    CHECK_MSG(got == status, "%s: status %s, expected %s", rel, pbdr_status_string(got), pbdr_status_string(status));
    CHECK_MSG(is(pbdr_last_error(ctx), expected), "%s:\n   got '%s'\nwanted '%s'", rel, pbdr_last_error(ctx), expected);
    pbdr_scene_release(sc);
    /* a document that fails to parse is left empty */
    xml_document doc;
    if (xml_parse_file(ctx, path, NULL, 0, &doc) != PBDR_OK)
        CHECK(doc.root == NULL && doc.priv == NULL && doc.search_path == NULL && doc.file == NULL);
    xml_document_free(&doc);
    pbdr_context_release(ctx);
    if (!cli)
        return;

    char cmd[8192], err_path[4096];
    snprintf(err_path, sizeof err_path, "%s/stderr.txt", test_tmpdir());
    snprintf(cmd, sizeof cmd, "'%s/cli/pbdr' info '%s' > /dev/null 2> '%s'", PBDR_BUILD_DIR, path, err_path);
    int wstatus = system(cmd);
    CHECK_MSG(WIFEXITED(wstatus) && WEXITSTATUS(wstatus) == 1, "%s: pbdr info exit status %d", rel, wstatus);
    char err[4096] = "", want[4200];
    FILE *fp = fopen(err_path, "rb");
    if (fp) {
        err[fread(err, 1, sizeof err - 1, fp)] = '\0';
        fclose(fp);
    }
    snprintf(want, sizeof want, "pbdr: error: %s\n", expected);
    CHECK_MSG(is(err, want), "%s: pbdr info printed '%s'", rel, err);
}

static void expect_failure(const char *rel, pbdr_status status, const char *expected)
{
    expect_failure_in(rel, status, expected, 0);
}

static void expect_cli_failure(const char *rel, pbdr_status status, const char *expected)
{
    expect_failure_in(rel, status, expected, 1);
}

TEST(xml_include_joins_document_order_with_shared_defines_ids_and_refs)
{
    put("main.xml", HEAD
        "<default name='spp' value='8'/>\n"
        "<bsdf type='diffuse' id='first'/>\n"
        "<include filename='parts/middle.xml'/>\n"
        "<shape type='sphere' id='last'><ref id='included_bsdf'/></shape>\n"
        "<sampler type='independent'><integer name='sample_count' value='$res'/></sampler>\n"
        "</scene>\n");
    put("parts/middle.xml", HEAD
        "<default name='res' value='32'/>\n"
        "<default name='spp' value='999'/>\n"
        "<bsdf type='conductor' id='included_bsdf'/>\n"
        "<shape type='cube'><ref id='first'/><integer name='n' value='$spp'/></shape>\n"
        "<include filename='leaf.xml'/>\n"
        "</scene>\n");
    /* parts/leaf.xml is found next to the file that includes it (the folder
     * of main.xml has a leaf.xml too, which must not be taken) */
    put("parts/leaf.xml", "<scene version='2.1.0'>\n<emitter type='constant'/>\n</scene>\n");
    put("leaf.xml", HEAD "<emitter type='point'/>\n</scene>\n");

    for (int with_define = 0; with_define < 2; with_define++) {
        pbdr_context *ctx = test_context(1);
        xml_document doc;
        xml_define spp = {"spp", "4"};
        REQUIRE_OK(ctx, xml_parse_file(ctx, test_path("main.xml"), &spp, (size_t)with_define, &doc));
        const xml_node *r = doc.root;
        CHECK(r->child_count == 6);
        static const char *const tags[] = {"bsdf", "bsdf", "shape", "emitter", "shape", "sampler"};
        static const char *const types[] = {"diffuse", "conductor", "cube", "constant", "sphere", "independent"};
        static const char *const files[] = {"main.xml", "parts/middle.xml", "parts/middle.xml", "parts/leaf.xml",
                                            "main.xml", "main.xml"};
        static const int lines[] = {3, 4, 5, 2, 5, 6};
        for (size_t i = 0; i < 6 && i < r->child_count; i++) {
            const xml_node *n = child(r, i);
            CHECK_MSG(is(n->tag, tags[i]) && is(n->type, types[i]), "child %zu is <%s type='%s'>", i, n->tag, n->type);
            CHECK_MSG(is(n->file, test_path(files[i])) && n->line == lines[i], "child %zu at %s:%d", i, n->file,
                      n->line);
            CHECK(is(r->children[i].file, n->file) && r->children[i].line == lines[i]);
        }
        /* a ref from the included file to an id of the including one, and back */
        const xml_node *cube = child(r, 2), *sphere = child(r, 4);
        CHECK(cube->children[0].is_ref && cube->children[0].node == child(r, 0));
        CHECK(is(cube->children[0].file, test_path("parts/middle.xml")) && cube->children[0].line == 5);
        CHECK(sphere->children[0].is_ref && sphere->children[0].node == child(r, 1));
        /* main's <default> holds in the included file (the later one there does
         * not replace it), -D beats both, and the included file's <default>
         * holds in main after the include */
        CHECK(number(cube, "n") == (with_define ? 4 : 8));
        CHECK(number(child(r, 5), "sample_count") == 32);
        CHECK(doc.version_major == 3 && doc.version_minor == 0);
        xml_document_free(&doc);
        pbdr_context_release(ctx);
    }
}

TEST(xml_include_of_one_object_takes_the_include_name)
{
    put("obj/main.xml", HEAD
        "<shape type='sphere'>\n"
        "  <include filename='mat.xml' name='bsdf'/>\n"
        "  <include filename='scene_part.xml'/>\n"
        "</shape>\n"
        "</scene>\n");
    put("obj/mat.xml",
        "<bsdf version='3.0.0' type='diffuse' id='m'>\n<rgb name='reflectance' value='0.25'/>\n</bsdf>\n");
    put("obj/scene_part.xml", HEAD "<emitter type='area'/>\n</scene>\n");
    pbdr_context *ctx = test_context(1);
    xml_document doc;
    REQUIRE_OK(ctx, xml_parse_file(ctx, test_path("obj/main.xml"), NULL, 0, &doc));
    const xml_node *shape = child(doc.root, 0);
    CHECK(doc.root->child_count == 1 && shape->child_count == 2);
    const xml_node *bsdf = child(shape, 0), *emitter = child(shape, 1);
    CHECK(is(shape->children[0].name, "bsdf") && is(bsdf->name, "bsdf") && is(bsdf->type, "diffuse") &&
          is(bsdf->id, "m"));
    CHECK(is(bsdf->file, test_path("obj/mat.xml")) && bsdf->line == 1 && bsdf->prop_count == 1);
    CHECK(is(emitter->tag, "emitter") && shape->children[1].name == NULL);
    xml_document_free(&doc);
    pbdr_context_release(ctx);
}

TEST(xml_path_folders_come_first_latest_first)
{
    /* scene/main.xml: ../assets is found next to the file; 'sub' is not next
     * to the file, so it is looked up along the search path and found in
     * assets (Mitsuba's FileResolver::resolve) */
    put("scene/main.xml", HEAD "<path value='../assets'/>\n<path value='sub'/>\n</scene>\n");
    put("assets/only_assets.obj", "");
    put("assets/both.obj", "");
    put("scene/both.obj", "");
    put("assets/sub/both_paths.obj", "");
    put("assets/both_paths.obj", "");
    put("scene/only_scene.obj", "");
    pbdr_context *ctx = test_context(1);
    xml_document doc;
    REQUIRE_OK(ctx, xml_parse_file(ctx, test_path("scene/main.xml"), NULL, 0, &doc));
    char sub[4200], assets[4200], scene[4200];
    snprintf(assets, sizeof assets, "%s/scene/../assets", test_tmpdir());
    snprintf(sub, sizeof sub, "%s/scene/../assets/sub", test_tmpdir());
    snprintf(scene, sizeof scene, "%s/scene", test_tmpdir());
    CHECK(doc.search_path_count == 3);
    if (doc.search_path_count == 3) {
        CHECK_MSG(is(doc.search_path[0], sub), "%s", doc.search_path[0]);
        CHECK_MSG(is(doc.search_path[1], assets), "%s", doc.search_path[1]);
        CHECK_MSG(is(doc.search_path[2], scene), "%s", doc.search_path[2]);
    }
    static const struct { const char *name, *folder; } cases[] = {
        {"only_assets.obj", "scene/../assets"}, /* from a <path> */
        {"both.obj", "scene/../assets"},        /* <path> folders before the scene's folder */
        {"both_paths.obj", "scene/../assets/sub"}, /* the later <path> first */
        {"only_scene.obj", "scene"},
        {"missing.obj", "scene"},               /* found nowhere: joined to the scene's folder */
    };
    for (size_t i = 0; i < sizeof cases / sizeof cases[0]; i++) {
        char want[4200];
        snprintf(want, sizeof want, "%s/%s/%s", test_tmpdir(), cases[i].folder, cases[i].name);
        char *got = xml_resolve_path(&doc, cases[i].name);
        CHECK_MSG(is(got, want), "%s -> %s, wanted %s", cases[i].name, got, want);
        free(got);
    }
    char *absolute = xml_resolve_path(&doc, "/no/such/file.obj");
    CHECK(is(absolute, "/no/such/file.obj"));
    free(absolute);
    xml_document_free(&doc);
    pbdr_context_release(ctx);
}

TEST(xml_path_of_an_included_file_counts_while_it_is_read)
{
    /* inc/part.xml puts inc/local on the search path: its own include finds
     * deeper.xml there. After it, the scene's search path is as before: a
     * file name resolves along the scene's folders (as Mitsuba resolves it
     * when it builds the plugins), not next to the file that named it. */
    put("scoped/main.xml", HEAD "<include filename='inc/part.xml'/>\n<shape type='sphere' id='after'/>\n</scene>\n");
    put("scoped/inc/part.xml", HEAD "<path value='local'/>\n<include filename='deeper.xml'/>\n"
        "<shape type='obj'><string name='filename' value='mesh.obj'/></shape>\n</scene>\n");
    put("scoped/inc/local/deeper.xml", HEAD "<emitter type='constant'/>\n</scene>\n");
    put("scoped/inc/local/mesh.obj", "");
    pbdr_context *ctx = test_context(1);
    xml_document doc;
    REQUIRE_OK(ctx, xml_parse_file(ctx, test_path("scoped/main.xml"), NULL, 0, &doc));
    CHECK(doc.root->child_count == 3);
    CHECK(is(child(doc.root, 0)->tag, "emitter") &&
          is(child(doc.root, 0)->file, test_path("scoped/inc/local/deeper.xml")));
    CHECK(doc.search_path_count == 1 && is(doc.search_path[0], test_path("scoped")));
    char *mesh = xml_resolve_path(&doc, "mesh.obj");
    CHECK_MSG(is(mesh, test_path("scoped/mesh.obj")), "%s", mesh);
    free(mesh);
    xml_document_free(&doc);
    pbdr_context_release(ctx);
}

TEST(xml_include_errors_name_file_and_line)
{
    char msg[8192];
    const char *dir = test_tmpdir();

    put("missing.xml", HEAD "<shape type='sphere'/>\n<include filename='nope.xml'/>\n</scene>\n");
    snprintf(msg, sizeof msg, "%s/missing.xml:3: <include>: file 'nope.xml' not found (looked in '%s')", dir, dir);
    expect_cli_failure("missing.xml", PBDR_ERROR_IO, msg);

    /* a cycle through two files names both; a file including itself */
    put("cycle_a.xml", HEAD "<include filename='cycle_b.xml'/>\n</scene>\n");
    put("cycle_b.xml", HEAD "<shape type='sphere'/>\n<include filename='cycle_a.xml'/>\n</scene>\n");
    snprintf(msg, sizeof msg, "%s/cycle_b.xml:3: <include>: include cycle: '%s/cycle_a.xml' -> '%s/cycle_b.xml' -> "
             "'%s/cycle_a.xml'", dir, dir, dir, dir);
    expect_cli_failure("cycle_a.xml", PBDR_ERROR_PARSE, msg);
    put("self.xml", HEAD "<include filename='./self.xml'/>\n</scene>\n");
    snprintf(msg, sizeof msg, "%s/self.xml:2: <include>: include cycle: '%s/self.xml' -> '%s/./self.xml'", dir, dir,
             dir);
    expect_cli_failure("self.xml", PBDR_ERROR_PARSE, msg);

    /* errors inside an included file name that file */
    put("bad_value.xml", HEAD "<include filename='bad_value_part.xml'/>\n</scene>\n");
    put("bad_value_part.xml", HEAD "<shape type='sphere'>\n<float name='radius' value='x'/>\n</shape>\n</scene>\n");
    snprintf(msg, sizeof msg, "%s/bad_value_part.xml:3: <float name='radius'>: cannot parse 'x' as a number", dir);
    expect_cli_failure("bad_value.xml", PBDR_ERROR_PARSE, msg);
    put("unused.xml", HEAD "<include filename='unused_part.xml'/>\n</scene>\n");
    put("unused_part.xml", HEAD "<shape type='sphere'>\n<float name='radius' value='1'/>\n"
        "<float name='radios' value='2'/>\n</shape>\n</scene>\n");
    snprintf(msg, sizeof msg, "%s/unused_part.xml:4: shape 'sphere' has no parameter 'radios'", dir);
    expect_cli_failure("unused.xml", PBDR_ERROR_UNSUPPORTED, msg);
    put("empty_inc.xml", HEAD "<include filename='empty_part.xml'/>\n</scene>\n");
    put("empty_part.xml", "  \n");
    snprintf(msg, sizeof msg, "%s/empty_part.xml:1: empty document (no <scene> element)", dir);
    expect_failure("empty_inc.xml", PBDR_ERROR_PARSE, msg);
    put("prop_root.xml", HEAD "<include filename='prop_part.xml'/>\n</scene>\n");
    put("prop_part.xml", "<float name='x' value='1'/>\n");
    snprintf(msg, sizeof msg, "%s/prop_part.xml:1: the root element of an included file must be <scene> or an object "
             "(<shape>, <bsdf>, ...), not <float>", dir);
    expect_failure("prop_root.xml", PBDR_ERROR_PARSE, msg);
    put("scene_prop.xml", HEAD "<include filename='scene_prop_part.xml'/>\n</scene>\n");
    put("scene_prop_part.xml", HEAD "<float name='x' value='1'/>\n</scene>\n");
    snprintf(msg, sizeof msg, "%s/scene_prop_part.xml:2: <float name='x'> cannot occur directly inside <scene>: "
             "parameters belong to an object", dir);
    expect_failure("scene_prop.xml", PBDR_ERROR_PARSE, msg);
    put("old_part.xml", HEAD "<include filename='old_part_1.xml'/>\n</scene>\n");
    put("old_part_1.xml", "<scene version='0.6.0'>\n<shape type='sphere' version='x'/>\n</scene>\n");
    snprintf(msg, sizeof msg, "%s/old_part_1.xml:2: unexpected attribute 'version' in <shape> (it takes type, id, name)",
             dir);
    expect_failure("old_part.xml", PBDR_ERROR_PARSE, msg);
    put("noversion.xml", HEAD "<include filename='noversion_bsdf.xml'/>\n</scene>\n");
    put("noversion_bsdf.xml", "<bsdf type='diffuse'/>\n");
    snprintf(msg, sizeof msg, "%s/noversion_bsdf.xml:1: <bsdf> has no version attribute", dir);
    expect_failure("noversion.xml", PBDR_ERROR_PARSE, msg);

    /* malformed includes */
    put("named_scene.xml", HEAD "<include filename='leaf.xml' name='x'/>\n</scene>\n");
    put("leaf.xml", HEAD "<emitter type='point'/>\n</scene>\n");
    snprintf(msg, sizeof msg, "%s/named_scene.xml:2: <include name='x'>: the included file is a <scene>, whose "
             "objects keep their own names", dir);
    expect_failure("named_scene.xml", PBDR_ERROR_PARSE, msg);
    put("no_filename.xml", HEAD "<include name='x'/>\n</scene>\n");
    snprintf(msg, sizeof msg, "%s/no_filename.xml:2: <include> has no filename attribute", dir);
    expect_failure("no_filename.xml", PBDR_ERROR_PARSE, msg);
    put("folder_inc.xml", HEAD "<include filename='parts_folder'/>\n</scene>\n");
    put("parts_folder/x.xml", HEAD "</scene>\n");
    snprintf(msg, sizeof msg, "%s/folder_inc.xml:2: <include>: %s/parts_folder: not a regular file", dir, dir);
    expect_failure("folder_inc.xml", PBDR_ERROR_IO, msg);
    put("fifo_inc.xml", HEAD "<include filename='pipe.xml'/>\n</scene>\n");
    CHECK(mkfifo(test_path("pipe.xml"), 0644) == 0);
    snprintf(msg, sizeof msg, "%s/fifo_inc.xml:2: <include>: %s/pipe.xml: not a regular file", dir, dir);
    expect_failure("fifo_inc.xml", PBDR_ERROR_IO, msg);
    put("inc_child.xml", HEAD "<include filename='leaf.xml'>\n<float name='a' value='1'/>\n</include>\n</scene>\n");
    snprintf(msg, sizeof msg, "%s/inc_child.xml:3: <float> cannot occur inside <include>", dir);
    expect_failure("inc_child.xml", PBDR_ERROR_PARSE, msg);

    /* ids are one namespace across files */
    put("dup_id.xml", HEAD "<bsdf type='diffuse' id='x'/>\n<include filename='dup_id_part.xml'/>\n</scene>\n");
    put("dup_id_part.xml", HEAD "<bsdf type='diffuse' id='x'/>\n</scene>\n");
    snprintf(msg, sizeof msg, "%s/dup_id_part.xml:2: duplicate id 'x' (first defined at %s/dup_id.xml:2)", dir, dir);
    expect_cli_failure("dup_id.xml", PBDR_ERROR_PARSE, msg);
    put("scene_ref.xml", HEAD "<bsdf type='diffuse' id='m'/>\n<include filename='scene_ref_part.xml'/>\n</scene>\n");
    put("scene_ref_part.xml", HEAD "<ref id='m'/>\n</scene>\n");
    snprintf(msg, sizeof msg, "%s/scene_ref_part.xml:2: a <ref> is not allowed directly in <scene>", dir);
    expect_failure("scene_ref.xml", PBDR_ERROR_PARSE, msg);
    put("bad_ref.xml", HEAD "<include filename='bad_ref_part.xml'/>\n</scene>\n");
    put("bad_ref_part.xml", HEAD "<shape type='sphere'>\n<ref id='nope'/>\n</shape>\n</scene>\n");
    snprintf(msg, sizeof msg, "%s/bad_ref_part.xml:3: <ref>: no object has the id 'nope'", dir);
    expect_failure("bad_ref.xml", PBDR_ERROR_PARSE, msg);
}

TEST(xml_path_errors_name_file_and_line)
{
    char msg[8192];
    const char *dir = test_tmpdir();
    put("path_missing.xml", HEAD "<path value='nowhere'/>\n</scene>\n");
    snprintf(msg, sizeof msg, "%s/path_missing.xml:2: <path>: folder 'nowhere' not found (looked in '%s')", dir, dir);
    expect_cli_failure("path_missing.xml", PBDR_ERROR_IO, msg);
    put("path_abs.xml", HEAD "<path value='/no/such/folder'/>\n</scene>\n");
    snprintf(msg, sizeof msg, "%s/path_abs.xml:2: <path>: folder '/no/such/folder' not found", dir);
    expect_failure("path_abs.xml", PBDR_ERROR_IO, msg);
    put("path_file.xml", HEAD "<path value='plain.txt'/>\n</scene>\n");
    put("plain.txt", "x");
    snprintf(msg, sizeof msg, "%s/path_file.xml:2: <path>: '%s/plain.txt' is not a folder", dir, dir);
    expect_failure("path_file.xml", PBDR_ERROR_IO, msg);
    put("path_nested.xml", HEAD "<shape type='sphere'>\n<path value='.'/>\n</shape>\n</scene>\n");
    snprintf(msg, sizeof msg, "%s/path_nested.xml:3: <path> can only occur directly inside <scene>", dir);
    expect_failure("path_nested.xml", PBDR_ERROR_PARSE, msg);
    put("path_novalue.xml", HEAD "<path/>\n</scene>\n");
    snprintf(msg, sizeof msg, "%s/path_novalue.xml:2: <path> has no value attribute", dir);
    expect_failure("path_novalue.xml", PBDR_ERROR_PARSE, msg);
    /* an included file's missing <path> is reported in that file, with the
     * folders of the search path it was read with */
    put("sub/path_in_part.xml", HEAD "<path value='gone'/>\n</scene>\n");
    put("path_in_inc.xml", HEAD "<include filename='sub/path_in_part.xml'/>\n</scene>\n");
    snprintf(msg, sizeof msg, "%s/sub/path_in_part.xml:2: <path>: folder 'gone' not found (looked in '%s/sub', '%s')",
             dir, dir, dir);
    expect_cli_failure("path_in_inc.xml", PBDR_ERROR_IO, msg);
}

TEST(xml_include_limits_hold_across_files)
{
    char msg[8192], name[64], text[256];
    const char *dir = test_tmpdir();

    /* a chain of XML_MAX_INCLUDE_DEPTH includes loads; one more is refused */
    for (int i = 0; i <= XML_MAX_INCLUDE_DEPTH + 1; i++) {
        snprintf(name, sizeof name, "chain/f%d.xml", i);
        snprintf(text, sizeof text, HEAD "<include filename='f%d.xml'/>\n</scene>\n", i + 1);
        put(name, i == XML_MAX_INCLUDE_DEPTH + 1 ? HEAD "</scene>\n" : text);
    }
    snprintf(name, sizeof name, "chain/f%d.xml", XML_MAX_INCLUDE_DEPTH);
    put(name, HEAD "<emitter type='constant'/>\n</scene>\n");
    pbdr_context *ctx = test_context(1);
    xml_document doc;
    REQUIRE_OK(ctx, xml_parse_file(ctx, test_path("chain/f0.xml"), NULL, 0, &doc));
    CHECK(doc.root->child_count == 1);
    xml_document_free(&doc);
    pbdr_context_release(ctx);
    snprintf(text, sizeof text, HEAD "<include filename='f%d.xml'/>\n</scene>\n", XML_MAX_INCLUDE_DEPTH + 1);
    put(name, text);
    snprintf(msg, sizeof msg, "%s/chain/f%d.xml:2: <include>: includes nested more than %d files deep", dir,
             XML_MAX_INCLUDE_DEPTH, XML_MAX_INCLUDE_DEPTH);
    expect_cli_failure("chain/f0.xml", PBDR_ERROR_LIMIT, msg);

    /* XML_MAX_INCLUDES includes of one small file load; one more is refused */
    size_t cap = 64 * (XML_MAX_INCLUDES + 8);
    char *many = malloc(cap);
    size_t n = (size_t)snprintf(many, cap, HEAD);
    for (int i = 0; i <= XML_MAX_INCLUDES; i++)
        n += (size_t)snprintf(many + n, cap - n, "<include filename='one.xml'/>\n");
    snprintf(many + n, cap - n, "</scene>\n");
    put("one.xml", HEAD "</scene>\n");
    put("many.xml", many);
    snprintf(msg, sizeof msg, "%s/many.xml:%d: <include>: more than %d includes in one scene", dir,
             XML_MAX_INCLUDES + 2, XML_MAX_INCLUDES);
    expect_failure("many.xml", PBDR_ERROR_LIMIT, msg);
    free(many);

    /* element nesting counts through an include: 60 levels in the scene file,
     * the included file's elements start at the include's level */
    char *deep = malloc(8192);
    n = (size_t)snprintf(deep, 8192, HEAD);
    for (int i = 0; i < 60; i++)
        n += (size_t)snprintf(deep + n, 8192 - n, "<texture type='t'>");
    n += (size_t)snprintf(deep + n, 8192 - n, "<include filename='deep_part.xml'/>");
    for (int i = 0; i < 60; i++)
        n += (size_t)snprintf(deep + n, 8192 - n, "</texture>");
    snprintf(deep + n, 8192 - n, "\n</scene>\n");
    put("deep.xml", deep);
    free(deep);
    put("deep_part.xml", HEAD "<texture type='t'>\n<texture type='t'>\n<texture type='t'>\n<texture type='t'>\n"
        "<texture type='t'>\n</texture></texture></texture></texture></texture>\n</scene>\n");
    snprintf(msg, sizeof msg, "%s/deep_part.xml:6: elements nested deeper than %d levels", dir, XML_MAX_DEPTH);
    expect_failure("deep.xml", PBDR_ERROR_LIMIT, msg);
}

TEST(xml_include_byte_limit_counts_every_file)
{
    char msg[8192];
    const char *dir = test_tmpdir();
    /* an included file larger than the whole budget is refused before it is
     * read (a sparse file: nothing is written) */
    put("huge.xml", "");
    CHECK(truncate(test_path("huge.xml"), (off_t)XML_MAX_FILE_BYTES + 1) == 0);
    put("huge_main.xml", HEAD "<include filename='huge.xml'/>\n</scene>\n");
    snprintf(msg, sizeof msg, "%s/huge_main.xml:2: <include>: with '%s/huge.xml' the scene and the files it reads "
             "are more than %zu bytes", dir, dir, XML_MAX_FILE_BYTES);
    expect_failure("huge_main.xml", PBDR_ERROR_LIMIT, msg);

    /* The scene file, an included file and the spectrum files it reads count
     * together: a 1 MiB spectrum file (two samples and a long comment) read
     * again and again stops at XML_MAX_FILE_BYTES. */
    size_t big_size = (size_t)1 << 20;
    char *big = malloc(big_size + 1);
    size_t n = (size_t)snprintf(big, big_size, "400 1\n700 1\n# ");
    memset(big + n, 'x', big_size - n);
    big[big_size] = '\0';
    put("big.spd", big);
    free(big);
    size_t count = XML_MAX_FILE_BYTES / big_size + 2, cap = 96 * (count + 4);
    char *part = malloc(cap);
    n = (size_t)snprintf(part, cap, HEAD "<bsdf type='diffuse'>\n");
    for (size_t i = 0; i < count; i++)
        n += (size_t)snprintf(part + n, cap - n, "<spectrum name='s%zu' filename='big.spd'/>\n", i);
    snprintf(part + n, cap - n, "</bsdf>\n</scene>\n");
    put("big_part.xml", part);
    const char *main_text = HEAD "<include filename='big_part.xml'/>\n</scene>\n";
    put("big_main.xml", main_text);
    /* the k-th spectrum (line k + 2 of big_part.xml) is the first that does not fit */
    size_t k = (XML_MAX_FILE_BYTES - strlen(main_text) - strlen(part)) / big_size + 1;
    free(part);
    snprintf(msg, sizeof msg, "%s/big_part.xml:%zu: <spectrum name='s%zu'>: with '%s/big.spd' the scene and the files "
             "it reads are more than %zu bytes", dir, k + 2, k - 1, dir, XML_MAX_FILE_BYTES);
    expect_failure("big_main.xml", PBDR_ERROR_LIMIT, msg);
}

/* ---- the Mitsuba data repository's test scenes ------------------------- */

/* Every file name of the tree resolves to an existing file, and every
 * spectrum converts (as light on an emitter, else as a reflectance) to a
 * finite, non-negative colour. Returns the number of file names checked. */
static int check_tree(pbdr_context *ctx, const xml_document *doc, xml_node *n, const char *scene, int depth)
{
    int files = 0;
    xml_query q = xml_query_begin(ctx, doc, n);
    for (size_t i = 0; i < n->prop_count; i++) {
        const xml_prop *pr = &n->props[i];
        if (pr->type == XML_PROP_STRING && is(pr->name, "filename")) {
            char *path = xml_resolve_path(doc, pr->string);
            struct stat st;
            CHECK_MSG(path && stat(path, &st) == 0, "%s: %s:%d: '%s' resolves to '%s', which does not exist", scene,
                      n->file, pr->line, pr->string, path);
            free(path);
            files++;
        }
        if (pr->type == XML_PROP_SPECTRUM) {
            double rgb[3];
            int emitted = is(n->tag, "emitter");
            CHECK(emitted ? xml_color(&q, pr->name, NULL, rgb) : xml_reflectance(&q, pr->name, NULL, rgb));
            CHECK_MSG(q.status == PBDR_OK, "%s: %s", scene, pbdr_last_error(ctx));
            for (int k = 0; k < 3; k++)
                CHECK_MSG(isfinite(rgb[k]) && rgb[k] >= 0, "%s: %s:%d: spectrum '%s' -> %g", scene, n->file,
                          pr->line, pr->name, rgb[k]);
        }
    }
    for (size_t i = 0; i < n->child_count && depth < 32; i++)
        if (!n->children[i].is_ref)
            files += check_tree(ctx, doc, n->children[i].node, scene, depth + 1);
    return files;
}

TEST(xml_shared_mitsuba_test_scenes_pass_the_xml_stage)
{
    /* The 41 render-test scenes of Mitsuba's data repository use <path>,
     * <include> (with defaults and $names in the included files) and
     * spectra. Each must parse, name only files that resolve, and fail to
     * load, if at all, on a plugin pbdr lacks: not on a path, an include or
     * a spectrum. */
    const char *shared = test_shared_scenes();
    if (!shared)
        test_skip("no shared scenes");
    char cmd[4400];
    snprintf(cmd, sizeof cmd, "find '%s/mitsuba-data-tests/tests/scenes' -name '*.xml' -not -path '*/include/*' "
             "-not -path '*/fragments/*' | sort", shared);
    FILE *list = popen(cmd, "r");
    if (!list)
        test_skip("cannot list the scenes");
    char path[4400];
    int scenes = 0, loaded = 0, files = 0, included = 0;
    while (fgets(path, sizeof path, list)) {
        path[strcspn(path, "\n")] = '\0';
        const char *name = strstr(path, "/tests/scenes/") + strlen("/tests/scenes/");
        scenes++;
        pbdr_context *ctx = test_context(1);
        xml_document doc;
        pbdr_status st = xml_parse_file(ctx, path, NULL, 0, &doc);
        CHECK_MSG(st == PBDR_OK, "%s: %s", name, pbdr_last_error(ctx));
        if (st == PBDR_OK) {
            files += check_tree(ctx, &doc, doc.root, name, 0);
            for (size_t i = 0; i < doc.root->child_count; i++)
                included += !is(doc.root->children[i].file, doc.file);
            xml_document_free(&doc);
        }
        pbdr_scene *sc = NULL;
        st = pbdr_scene_load_file(ctx, path, NULL, &sc);
        const char *msg = pbdr_last_error(ctx);
        loaded += st == PBDR_OK;
        static const char *const ours[] = {"<include>", "<path>", "spectrum", "black body", "cannot open file",
                                           "not found"};
        for (size_t i = 0; st != PBDR_OK && i < sizeof ours / sizeof ours[0]; i++)
            CHECK_MSG(!strstr(msg, ours[i]), "%s fails on '%s': %s", name, ours[i], msg);
        pbdr_scene_release(sc);
        pbdr_context_release(ctx);
    }
    pclose(list);
    CHECK_MSG(scenes == 41, "%d scenes", scenes);
    CHECK(files > 41 && included > 100);
    printf("    %d scenes parse, %d file names resolve, %d top-level objects come from included files, "
           "%d scenes load\n", scenes, files, included, loaded);
}

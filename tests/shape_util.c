/* Scenes of a few shapes before a fixed camera (tests/shape_util.h). */
#include "shape_util.h"

#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "test.h"

static const char sensor_xml[] =
    "<sensor type='perspective'><transform name='to_world'><lookat origin='0,0,10' target='0,0,0' up='0,1,0'/>"
    "</transform><film type='hdrfilm'><integer name='width' value='8'/><integer name='height' value='8'/>"
    "</film></sensor>\n";

pbdr_scene *shape_scene_load(pbdr_context *ctx, const char *body)
{
    size_t n = strlen(body) + 4096;
    char *xml = malloc(n);
    if (!xml)
        return NULL;
    snprintf(xml, n, "<scene version='3.0.0'>\n%s%s</scene>\n", sensor_xml, body);
    pbdr_scene *sc = NULL;
    pbdr_status st = pbdr_scene_load_string(ctx, xml, test_tmpdir(), NULL, &sc);
    free(xml);
    return st == PBDR_OK ? sc : NULL;
}

pbdr_scene *shape_scene_load_ok(pbdr_context *ctx, const char *body, const char *file, int line)
{
    pbdr_scene *sc = shape_scene_load(ctx, body);
    if (!sc) {
        test_fail(file, line, "scene did not load: %s", pbdr_last_error(ctx));
        exit(1);
    }
    return sc;
}

void shape_scene_expect_error(pbdr_context *ctx, const char *body, const char *fragment, const char *file, int line)
{
    pbdr_scene *sc = shape_scene_load(ctx, body);
    if (sc) {
        test_fail(file, line, "scene loaded, expected an error with \"%s\"", fragment);
        pbdr_scene_release(sc);
        return;
    }
    const char *msg = pbdr_last_error(ctx);
    if (!strstr(msg, fragment) || strchr(msg, '\n'))
        test_fail(file, line, "message \"%s\" is not one line with \"%s\"", msg, fragment);
}

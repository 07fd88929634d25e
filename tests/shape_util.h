/* Scenes of a few shapes before a fixed camera, for the shape tests
 * (tests/shape_util.c; test_shapes.c, test_curves.c). */
#ifndef PBDR_TESTS_SHAPE_UTIL_H
#define PBDR_TESTS_SHAPE_UTIL_H

#include "pbdr.h"

/* <scene> of body after an 8x8 perspective camera at (0, 0, 10) looking at
 * the origin, files resolved in the test's temporary folder; NULL (the
 * message in ctx) when it does not load. */
pbdr_scene *shape_scene_load(pbdr_context *ctx, const char *body);

/* The same; a scene that does not load fails the test at file:line and ends it. */
pbdr_scene *shape_scene_load_ok(pbdr_context *ctx, const char *body, const char *file, int line);
#define LOAD_OK(ctx, body) shape_scene_load_ok(ctx, body, __FILE__, __LINE__)

/* The scene must fail with a one-line message holding the fragment. */
void shape_scene_expect_error(pbdr_context *ctx, const char *body, const char *fragment, const char *file, int line);
#define EXPECT_ERROR(ctx, body, fragment) shape_scene_expect_error(ctx, body, fragment, __FILE__, __LINE__)

#endif

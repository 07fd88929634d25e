/* Renders a Mitsuba scene with the public API only:
 *   cc render_scene.c $(pkg-config --cflags --libs pbdr) -o render_scene
 *   ./render_scene scene.xml out.exr */
#include <stdio.h>

#include <pbdr.h>

int main(int argc, char **argv)
{
    if (argc != 3) {
        fprintf(stderr, "usage: %s SCENE.xml OUT.exr\n", argv[0]);
        return 2;
    }
    pbdr_context *ctx;
    if (pbdr_context_create(NULL, &ctx) != PBDR_OK)
        return 1;
    pbdr_scene *scene = NULL;
    pbdr_image *image = NULL;
    pbdr_render_stats stats = {.size = sizeof stats};
    pbdr_status st = pbdr_scene_load_file(ctx, argv[1], NULL, &scene);
    if (st == PBDR_OK)
        st = pbdr_render(ctx, scene, NULL, &image, &stats);
    if (st == PBDR_OK)
        st = pbdr_image_write(ctx, image, argv[2]);
    if (st != PBDR_OK)
        fprintf(stderr, "error: %s\n", pbdr_last_error(ctx));
    else
        printf("%s: %dx%d in %.3f s\n", argv[2], pbdr_image_width(image), pbdr_image_height(image), stats.seconds);
    pbdr_image_release(image);
    pbdr_scene_release(scene);
    pbdr_context_release(ctx);
    return st == PBDR_OK ? 0 : 1;
}

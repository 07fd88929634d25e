/* Fits a wall's albedo to a target image with the public API only:
 *   cc fit_albedo.c $(pkg-config --cflags --libs pbdr) -o fit_albedo && ./fit_albedo
 * Prints the loss before and after; exits 0 when it fell at least 10x. */
#include <stdio.h>

#include <pbdr.h>

/* A diffuse wall with id "wall" under a uniform sky; $albedo sets its colour. */
static const char *scene_xml =
    "<scene version='3.0.0'><default name='albedo' value='0.8, 0.8, 0.8'/>"
    "<integrator type='path'><integer name='max_depth' value='3'/></integrator>"
    "<sensor type='perspective'><float name='fov' value='40'/>"
    "<transform name='to_world'><lookat origin='0,0,3' target='0,0,0' up='0,1,0'/></transform>"
    "<film type='hdrfilm'><integer name='width' value='32'/><integer name='height' value='32'/></film></sensor>"
    "<shape type='rectangle'><bsdf type='diffuse' id='wall'><rgb name='reflectance' value='$albedo'/></bsdf></shape>"
    "<emitter type='constant'><rgb name='radiance' value='1'/></emitter></scene>";

static pbdr_image *render(pbdr_context *ctx, pbdr_scene *scene, int spp, uint64_t seed)
{
    pbdr_render_options o;
    pbdr_render_options_init(&o);
    o.spp = spp;
    o.seed = seed;
    o.seed_set = 1;
    pbdr_image *img = NULL;
    return pbdr_render(ctx, scene, &o, &img, NULL) == PBDR_OK ? img : NULL;
}

int main(void)
{
    pbdr_context *ctx;
    pbdr_scene *target_scene, *scene;
    pbdr_define target_albedo = {"albedo", "0.2, 0.5, 0.35"};
    pbdr_scene_options so;
    pbdr_scene_options_init(&so);
    so.defines = &target_albedo;
    so.define_count = 1;
    if (pbdr_context_create(NULL, &ctx) != PBDR_OK || pbdr_scene_load_string(ctx, scene_xml, NULL, &so, &target_scene) ||
        pbdr_scene_load_string(ctx, scene_xml, NULL, NULL, &scene)) {
        fprintf(stderr, "error: %s\n", pbdr_last_error(ctx));
        return 1;
    }
    pbdr_image *target = render(ctx, target_scene, 256, 1);
    pbdr_param *albedo;
    pbdr_optimizer *adam;
    pbdr_optimizer_options oo;
    pbdr_optimizer_options_init(&oo);
    oo.lr = 0.05f;
    if (!target || pbdr_scene_find_param(ctx, scene, "wall.reflectance.value", &albedo) ||
        pbdr_param_enable_grad(ctx, albedo) || pbdr_optimizer_create(ctx, &albedo, 1, &oo, &adam)) {
        fprintf(stderr, "error: %s\n", pbdr_last_error(ctx));
        return 1;
    }
    double first = 0, loss = 0;
    /* The loop: render, loss and its image gradient, adjoint pass, Adam step. */
    for (int it = 0; it < 60; it++) {
        pbdr_image *img = render(ctx, scene, 8, 10 + 2 * it), *dI = NULL;
        pbdr_adjoint_options ao;
        pbdr_adjoint_options_init(&ao);
        ao.spp = 8;
        ao.seed = 11 + 2 * it;
        pbdr_scene_zero_grad(scene);
        if (!img || pbdr_loss(ctx, PBDR_LOSS_L2, img, target, &loss, &dI) ||
            pbdr_adjoint(ctx, scene, &ao, dI, NULL) || pbdr_optimizer_step(ctx, adam)) {
            fprintf(stderr, "error: %s\n", pbdr_last_error(ctx));
            return 1;
        }
        if (it == 0)
            first = loss;
        pbdr_image_release(img);
        pbdr_image_release(dI);
    }
    const float *a = pbdr_param_data(albedo);
    printf("loss %.3g -> %.3g (%.0fx lower); albedo %.3f %.3f %.3f (target 0.2 0.5 0.35)\n", first, loss,
           first / loss, a[0], a[1], a[2]);
    int ok = loss * 10 <= first;
    pbdr_optimizer_release(adam);
    pbdr_image_release(target);
    pbdr_scene_release(scene);
    pbdr_scene_release(target_scene);
    pbdr_context_release(ctx);
    return ok ? 0 : 1;
}

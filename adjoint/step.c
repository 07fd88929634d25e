#include "step.h"

#include <string.h>

#include "fd.h"
#include "transport/camera.h"

int grad_step_reuses(const pbdr_scene *sc, const grad_step_options *opt)
{
    const adjoint_options *a = &opt->adjoint;
    if (opt->independent || a->method != PBDR_GRAD_PRB || a->sensor < 0 || (size_t)a->sensor >= sc->sensor_count)
        return 0;
    const sensor *s = &sc->sensors[a->sensor];
    int spp = sensor_sample_count(s, a->spp > 0 ? a->spp : s->spp);
    int count = a->sample_count > 0 ? a->sample_count : spp;
    return spp >= 2 && sample_store_bytes(s, count) <= GRAD_STEP_REUSE_MAX_BYTES;
}

pbdr_status grad_step_render(pbdr_context *ctx, pbdr_scene *sc, const grad_step_options *opt, int keep, image *I,
                             sample_store *kept, pbdr_render_stats *pstats)
{
    const adjoint_options *a = &opt->adjoint;
    pbdr_render_options ropt;
    pbdr_render_options_init(&ropt);
    ropt.sensor = a->sensor;
    ropt.spp = a->spp;
    ropt.seed = a->seed;
    ropt.seed_set = 1;
    ropt.sample_first = a->sample_first;
    ropt.sample_count = a->sample_count;
    memset(kept, 0, sizeof *kept);
    return render_rgb_keep(ctx, sc, &ropt, I, pstats, keep ? kept : NULL);
}

pbdr_status grad_step_adjoint(pbdr_context *ctx, pbdr_scene *sc, const grad_step_options *opt, const image *I,
                              const sample_store *kept, const image *target, double *loss, adjoint_stats *astats)
{
    image dI = {0};
    pbdr_status st = loss_eval(ctx, opt->loss, I, target, loss, &dI);
    if (st != PBDR_OK)
        return st;
    for (size_t i = 0; i < (size_t)dI.width * dI.height * 3; i++)
        dI.data[i] *= opt->weight;
    adjoint_options ao = opt->adjoint;
    adjoint_reuse ru = {.samples = kept, .image = I, .target = target, .loss = opt->loss, .weight = opt->weight};
    if (kept->L)
        ao.reuse = &ru;
    else
        ao.seed = opt->independent_seed;
    st = adjoint_render(ctx, sc, &ao, &dI, astats);
    image_free(&dI);
    return st;
}

pbdr_status grad_step(pbdr_context *ctx, pbdr_scene *sc, const grad_step_options *opt, const image *target,
                      double *loss, image *image_out, pbdr_render_stats *pstats, adjoint_stats *astats)
{
    const adjoint_options *a = &opt->adjoint;
    /* A part of the samples renders a part of the image, whose loss is not
     * the loss (optimize.c sums the parts before it replays them). */
    int keep = grad_step_reuses(sc, opt) && a->sample_count == 0 && a->sample_first == 0;
    image I = {0};
    sample_store kept;
    double value = 0;
    pbdr_status st = grad_step_render(ctx, sc, opt, keep, &I, &kept, pstats);
    if (st == PBDR_OK)
        st = grad_step_adjoint(ctx, sc, opt, &I, &kept, target, &value, astats);
    if (loss)
        *loss = (double)opt->weight * value;
    sample_store_free(&kept);
    if (image_out && st == PBDR_OK)
        *image_out = I;
    else
        image_free(&I);
    return st;
}

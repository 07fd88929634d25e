/* Finite differences with common random numbers.
 *
 * Rendering I(theta + h) and I(theta - h) from the same seed makes the two
 * estimates share every random number, so their difference holds only the
 * change the parameter causes, not two independent noises: the estimate of
 * dL/dtheta then has a variance that stays bounded as h shrinks (as long as
 * no discrete decision of a path flips). Delta tracking decides real versus
 * null collisions against a majorant; if the majorant moved with the
 * perturbed density the collision points would move too, so the majorants
 * are frozen with room for the perturbation first. */
#include "fd.h"

#include <math.h>
#include <stdlib.h>
#include <string.h>

pbdr_status render_rgb(pbdr_context *ctx, pbdr_scene *sc, const pbdr_render_options *opt, image *out,
                       pbdr_render_stats *stats)
{
    return render_rgb_keep(ctx, sc, opt, out, stats, NULL);
}

pbdr_status render_rgb_keep(pbdr_context *ctx, pbdr_scene *sc, const pbdr_render_options *opt, image *out,
                            pbdr_render_stats *stats, sample_store *keep)
{
    memset(out, 0, sizeof *out);
    pbdr_status st = scene_prepare(ctx, sc);
    if (st != PBDR_OK)
        return st;
    image img;
    st = render_image_keep(ctx, sc, opt, &img, stats, keep);
    if (st != PBDR_OK)
        return st;
    if (img.channels == 3) {
        *out = img;
        return PBDR_OK;
    }
    if (img.channels < 3) {
        image_free(&img);
        if (keep)
            sample_store_free(keep);
        return pbdr_fail(ctx, PBDR_ERROR_UNSUPPORTED,
                         "gradients need an RGB or RGBA film (this sensor's film stores luminance)");
    }
    st = image_alloc(ctx, out, img.width, img.height, 3);
    if (st == PBDR_OK)
        for (size_t i = 0; i < (size_t)img.width * img.height; i++)
            memcpy(out->data + 3 * i, img.data + (size_t)img.channels * i, 3 * sizeof(float));
    image_free(&img);
    if (st != PBDR_OK && keep)
        sample_store_free(keep);
    return st;
}

pbdr_status primal_loss(pbdr_context *ctx, pbdr_scene *sc, const pbdr_render_options *opt, pbdr_loss_type type,
                        const image *target, double *loss, image *dloss, pbdr_render_stats *stats)
{
    image I;
    pbdr_status st = render_rgb(ctx, sc, opt, &I, stats);
    if (st != PBDR_OK)
        return st;
    st = loss_eval(ctx, type, &I, target, loss, dloss);
    image_free(&I);
    return st;
}

float fd_default_step(float theta)
{
    return 1e-2f * fmaxf(fabsf(theta), 1.f);
}

void fd_majorant_margins(const pbdr_scene *sc, const param *p, size_t index, float h, float *relative,
                         float *density)
{
    float theta = fabsf(p->data[index]);
    /* A step larger than the value counts as 100 %: the additive density
     * margin covers what the factor cannot. */
    float rel = h / fmaxf(theta, h);
    for (size_t i = 0; i < sc->medium_count; i++) {
        const medium *m = sc->media[i];
        if (m->type != MEDIUM_HETEROGENEOUS)
            continue;
        if (p->owner == m->sigma_t_grid) {
            *relative = fmaxf(*relative, rel);
            *density = fmaxf(*density, h * m->scale);
        } else if (p->data == &m->scale) {
            *relative = fmaxf(*relative, rel);
        }
    }
}

pbdr_status fd_freeze_majorants(pbdr_context *ctx, pbdr_scene *sc, float relative_step, float density_step,
                                fd_majorant_state *saved)
{
    saved->count = sc->medium_count;
    saved->factor = calloc(sc->medium_count ? sc->medium_count : 1, sizeof *saved->factor);
    if (!saved->factor)
        return pbdr_fail(ctx, PBDR_ERROR_OUT_OF_MEMORY, "out of memory");
    float want = 1.05f * (1.f + fmaxf(relative_step, 0.f));
    for (size_t i = 0; i < sc->medium_count; i++) {
        medium *m = sc->media[i];
        saved->factor[i] = m->majorant_factor;
        if (m->majorant_factor < want)
            m->majorant_factor = want;
        m->majorants_frozen = 0;
        m->version++;
    }
    pbdr_status st = scene_prepare(ctx, sc);
    float margin = 1.05f * fmaxf(density_step, 0.f);
    for (size_t i = 0; i < sc->medium_count; i++) {
        medium *m = sc->media[i];
        if (st == PBDR_OK && m->type == MEDIUM_HETEROGENEOUS && margin > 0.f && m->majorants.max) {
            const majorant_grid *mg = &m->majorants;
            size_t cells = (size_t)mg->res[0] * mg->res[1] * mg->res[2];
            for (size_t c = 0; c < cells; c++)
                m->majorants.max[c] += margin;
            /* An empty outside (0) stays empty: segments outside the cells
             * can be unbounded, and only clamped edge voxels reach there. */
            if (m->majorants.outside > 0.f)
                m->majorants.outside += margin;
        }
        m->majorants_frozen = 1;
    }
    if (st != PBDR_OK)
        fd_unfreeze_majorants(ctx, sc, saved);
    return st;
}

pbdr_status fd_unfreeze_majorants(pbdr_context *ctx, pbdr_scene *sc, fd_majorant_state *saved)
{
    if (!saved->factor)
        return PBDR_OK;
    for (size_t i = 0; i < saved->count && i < sc->medium_count; i++) {
        medium *m = sc->media[i];
        m->majorant_factor = saved->factor[i];
        m->majorants_frozen = 0;
        m->version++;
    }
    free(saved->factor);
    saved->factor = NULL;
    saved->count = 0;
    return scene_prepare(ctx, sc);
}

/* The loss with p[index] set to v (the caller restores it). */
static pbdr_status loss_at(pbdr_context *ctx, pbdr_scene *sc, const pbdr_render_options *opt, pbdr_loss_type type,
                           const image *target, param *p, size_t index, float v, double *loss)
{
    p->data[index] = v;
    pbdr_status st = param_changed(ctx, p);
    if (st == PBDR_OK)
        st = primal_loss(ctx, sc, opt, type, target, loss, NULL, NULL);
    return st;
}

pbdr_status fd_loss_gradient(pbdr_context *ctx, pbdr_scene *sc, const pbdr_render_options *opt, pbdr_loss_type type,
                             const image *target, param *p, size_t index, float h, double *grad, int *one_sided)
{
    if (index >= p->size)
        return pbdr_fail(ctx, PBDR_ERROR_INVALID_ARGUMENT, "'%s' has %zu entries; index %zu is out of range",
                         p->name, p->size, index);
    if (!(h > 0.f) || !isfinite(h))
        return pbdr_fail(ctx, PBDR_ERROR_INVALID_ARGUMENT, "the finite-difference step must be positive, not %g",
                         (double)h);
    const float v0 = p->data[index];
    float up = v0 + h, down = v0 - h;
    int up_ok = up <= p->hi && isfinite(up), down_ok = down >= p->lo && isfinite(down);
    if (!up_ok && !down_ok)
        return pbdr_fail(ctx, PBDR_ERROR_INVALID_ARGUMENT,
                         "'%s'[%zu] = %g: a step of %g leaves [%g, %g] on both sides; choose a smaller --fd-step",
                         p->name, index, (double)v0, (double)h, (double)p->lo, (double)p->hi);
    *one_sided = !(up_ok && down_ok);
    if (!up_ok)
        up = v0;
    if (!down_ok)
        down = v0;
    /* The step the float parameter really took. */
    double step = (double)up - (double)down;
    if (!(step > 0.0))
        return pbdr_fail(ctx, PBDR_ERROR_NUMERIC, "'%s'[%zu] = %g: a step of %g does not change the float value",
                         p->name, index, (double)v0, (double)h);
    double l_up = 0, l_down = 0;
    pbdr_status st = loss_at(ctx, sc, opt, type, target, p, index, up, &l_up);
    if (st == PBDR_OK)
        st = loss_at(ctx, sc, opt, type, target, p, index, down, &l_down);
    p->data[index] = v0;
    pbdr_status restored = param_changed(ctx, p);
    if (st != PBDR_OK)
        return st;
    if (restored != PBDR_OK)
        return restored;
    *grad = (l_up - l_down) / step;
    return PBDR_OK;
}

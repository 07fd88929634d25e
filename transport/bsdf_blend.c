/* Mitsuba's `blendbsdf` (a mixture (1 - w) f_0 + w f_1 of two BSDFs, w a
 * scalar texture clipped to [0, 1]) and `mask` (o f + (1 - o) times a null
 * pass-through, o the opacity clipped to [0, 1]).
 *
 * Sampling picks a component with its share (w, or o for the mask's nested
 * BSDF), samples it, and reports what the whole mixture gives towards the
 * sampled direction, so that weight = value / pdf holds for the mixture
 * (bsdf.h): a sample of a non-Dirac lobe carries the mixture's bsdf_eval and
 * bsdf_pdf (one-sample MIS over the components: Mitsuba's blendbsdf since
 * 2025 does the same), a Dirac sample the summed coefficients and selection
 * probabilities of every component reaching that direction (bsdf_pdf_delta),
 * a null sample the mixture's null transmission. The adjoint differentiates
 * log(value) at the sampled direction (detached sampling), which is only
 * right if the weight is that value over that pdf. */
#include <string.h>

#include "bsdf_impl.h"

/* A scalar share clipped to [0, 1] as Mitsuba does; *inside says whether the
 * clip left it alone (its derivative passes). */
static float clipped_share(const texture *t, const surface_hit *hit, int *inside)
{
    float v = texture_eval1(t, hit);
    if (inside)
        *inside = v >= 0.f && v <= 1.f;
    return clampf(v, 0.f, 1.f);
}

/* The uniform number left after choosing an interval of length p at its
 * start (kept below 1). */
static float rescaled(float u, float start, float p)
{
    return minf((u - start) / p, 0x1.fffffep-1f);
}

/* The Dirac coefficient of one component towards wo, if one of its lobes
 * reaches wo. A component that cannot say where its lobes go (no pdf_delta)
 * is trusted when it is the mixture's only one with Dirac lobes (the loader
 * refuses the other case). */
static vec3 component_delta(const bsdf *c, const surface_hit *hit, vec3 wi, vec3 wo)
{
    if (!(c->flags & BSDF_FLAG_DIRAC))
        return v3s(0.f);
    if (bsdf_has_pdf_delta(c) && !(bsdf_pdf_delta(c, hit, wi, wo, BSDF_SAMPLE_DIRAC) > 0.f))
        return v3s(0.f);
    bsdf_sample s = {.wo = wo, .delta = BSDF_SAMPLE_DIRAC};
    return bsdf_sample_value(c, hit, wi, &s);
}

/* The value of one component of the given kind towards wo. */
static vec3 component_value(const bsdf *c, const surface_hit *hit, vec3 wi, vec3 wo, int delta)
{
    if (delta == BSDF_SAMPLE_DIRAC)
        return component_delta(c, hit, wi, wo);
    bsdf_sample s = {.wo = wo, .delta = delta};
    return bsdf_sample_value(c, hit, wi, &s);
}

/* ------------------------------------------------------------ blendbsdf */

static void blend_shares(const bsdf *b, const surface_hit *hit, float share[2], int *inside)
{
    float w = clipped_share(b->blend.weight, hit, inside);
    share[0] = 1.f - w;
    share[1] = w;
}

static vec3 blend_eval(const bsdf *b, const surface_hit *hit, vec3 wi, vec3 wo)
{
    float share[2];
    blend_shares(b, hit, share, NULL);
    vec3 v = v3s(0.f);
    for (int k = 0; k < 2; k++)
        if (share[k] > 0.f)
            v = vadd(v, vscale(bsdf_eval(b->blend.child[k], hit, wi, wo), share[k]));
    return v;
}

static float blend_pdf(const bsdf *b, const surface_hit *hit, vec3 wi, vec3 wo)
{
    float share[2], p = 0.f;
    blend_shares(b, hit, share, NULL);
    for (int k = 0; k < 2; k++)
        if (share[k] > 0.f)
            p += share[k] * bsdf_pdf(b->blend.child[k], hit, wi, wo);
    return p;
}

static vec3 blend_eval_delta(const bsdf *b, const surface_hit *hit, vec3 wi, vec3 wo)
{
    float share[2];
    blend_shares(b, hit, share, NULL);
    vec3 v = v3s(0.f);
    for (int k = 0; k < 2; k++)
        if (share[k] > 0.f)
            v = vadd(v, vscale(component_delta(b->blend.child[k], hit, wi, wo), share[k]));
    return v;
}

static float blend_pdf_delta(const bsdf *b, const surface_hit *hit, vec3 wi, vec3 wo, int kind)
{
    float share[2], p = 0.f;
    blend_shares(b, hit, share, NULL);
    for (int k = 0; k < 2; k++)
        if (share[k] > 0.f)
            p += share[k] * bsdf_pdf_delta(b->blend.child[k], hit, wi, wo, kind);
    return p;
}

static vec3 blend_null_transmission(const bsdf *b, const surface_hit *hit, vec3 wi)
{
    float share[2];
    vec3 t = v3s(0.f);
    blend_shares(b, hit, share, NULL);
    for (int k = 0; k < 2; k++)
        if (share[k] > 0.f)
            t = vadd(t, vscale(bsdf_null_transmission(b->blend.child[k], hit, wi), share[k]));
    return t;
}

/* Child 1 when u1 < w (Mitsuba: sample1 <= weight), child 0 otherwise. */
static int blend_sample(const bsdf *b, const surface_hit *hit, vec3 wi, float u1, vec2 u2, bsdf_sample *out)
{
    float share[2];
    blend_shares(b, hit, share, NULL);
    int k = u1 < share[1] ? 1 : 0;
    float u = k ? rescaled(u1, 0.f, share[1]) : rescaled(u1, share[1], share[0]);
    bsdf_sample cs;
    if (!bsdf_sample_dir(b->blend.child[k], hit, wi, u, u2, &cs))
        return 0;
    const bsdf *other = b->blend.child[1 - k];
    vec3 value;
    float pdf;
    if (!cs.delta) {
        value = blend_eval(b, hit, wi, cs.wo);
        pdf = blend_pdf(b, hit, wi, cs.wo);
    } else {
        value = cs.delta == BSDF_SAMPLE_NULL ? blend_null_transmission(b, hit, wi)
                                              : blend_eval_delta(b, hit, wi, cs.wo);
        pdf = share[k] * cs.pdf;
        if (share[1 - k] > 0.f)
            pdf += share[1 - k] * bsdf_pdf_delta(other, hit, wi, cs.wo, cs.delta);
    }
    if (!(pdf > 0.f))
        return 0;
    *out = cs;
    out->pdf = pdf;
    out->weight = vscale(value, 1.f / pdf);
    return 1;
}

/* value = (1 - w) v_0 + w v_1: each child gets adj scaled by its share, the
 * weight <adj, v_1 - v_0>. */
static void blend_backward(const bsdf *b, const surface_hit *hit, vec3 wi, vec3 wo, int delta, vec3 adj,
                           uint64_t *nonfinite)
{
    int inside;
    float share[2];
    blend_shares(b, hit, share, &inside);
    for (int k = 0; k < 2; k++) {
        const bsdf *c = b->blend.child[k];
        if (share[k] > 0.f && bsdf_wants_grad(c) &&
            (delta != BSDF_SAMPLE_DIRAC || !visblack(component_delta(c, hit, wi, wo))))
            bsdf_backward(c, hit, wi, wo, delta, vscale(adj, share[k]), nonfinite);
    }
    if (!texture_wants_grad(b->blend.weight) || !inside)
        return;
    vec3 v0 = component_value(b->blend.child[0], hit, wi, wo, delta);
    vec3 v1 = component_value(b->blend.child[1], hit, wi, wo, delta);
    texture_backward(b->blend.weight, hit, v3s(vdot(adj, vsub(v1, v0))), nonfinite);
}

static int blend_wants_grad(const bsdf *b)
{
    return texture_wants_grad(b->blend.weight) || bsdf_wants_grad(b->blend.child[0]) ||
           bsdf_wants_grad(b->blend.child[1]);
}

const bsdf_ops bsdf_blend_ops = {"blendbsdf",      blend_eval,     blend_pdf,        blend_sample,
                                 blend_eval_delta, blend_backward, blend_wants_grad, blend_pdf_delta,
                                 blend_null_transmission, NULL};

/* ----------------------------------------------------------------- mask */

static vec3 mask_eval(const bsdf *b, const surface_hit *hit, vec3 wi, vec3 wo)
{
    float o = clipped_share(b->mask.opacity, hit, NULL);
    return o > 0.f ? vscale(bsdf_eval(b->mask.nested, hit, wi, wo), o) : v3s(0.f);
}

static float mask_pdf(const bsdf *b, const surface_hit *hit, vec3 wi, vec3 wo)
{
    float o = clipped_share(b->mask.opacity, hit, NULL);
    return o > 0.f ? o * bsdf_pdf(b->mask.nested, hit, wi, wo) : 0.f;
}

static vec3 mask_eval_delta(const bsdf *b, const surface_hit *hit, vec3 wi, vec3 wo)
{
    float o = clipped_share(b->mask.opacity, hit, NULL);
    bsdf_sample s = {.wo = wo, .delta = BSDF_SAMPLE_DIRAC};
    return o > 0.f ? vscale(bsdf_sample_value(b->mask.nested, hit, wi, &s), o) : v3s(0.f);
}

/* Mitsuba: 1 - o (1 - t_nested). */
static vec3 mask_null_transmission(const bsdf *b, const surface_hit *hit, vec3 wi)
{
    float o = clipped_share(b->mask.opacity, hit, NULL);
    return vsub(v3s(1.f), vscale(vsub(v3s(1.f), bsdf_null_transmission(b->mask.nested, hit, wi)), o));
}

static float mask_pdf_delta(const bsdf *b, const surface_hit *hit, vec3 wi, vec3 wo, int kind)
{
    float o = clipped_share(b->mask.opacity, hit, NULL);
    float p = o > 0.f ? o * bsdf_pdf_delta(b->mask.nested, hit, wi, wo, kind) : 0.f;
    if (kind == BSDF_SAMPLE_NULL && same_direction(wo, vneg(wi)))
        p += 1.f - o;
    return p;
}

/* The nested BSDF when u1 < o (as Mitsuba), the null pass-through otherwise. */
static int mask_sample(const bsdf *b, const surface_hit *hit, vec3 wi, float u1, vec2 u2, bsdf_sample *out)
{
    float o = clipped_share(b->mask.opacity, hit, NULL);
    bsdf_sample cs;
    if (u1 < o) {
        if (!bsdf_sample_dir(b->mask.nested, hit, wi, rescaled(u1, 0.f, o), u2, &cs))
            return 0;
    } else {
        memset(&cs, 0, sizeof cs);
        cs.wo = vneg(wi);
        cs.eta = 1.f;
        cs.delta = BSDF_SAMPLE_NULL;
    }
    vec3 value;
    float pdf;
    if (!cs.delta) {
        value = mask_eval(b, hit, wi, cs.wo);
        pdf = mask_pdf(b, hit, wi, cs.wo);
    } else if (cs.delta == BSDF_SAMPLE_DIRAC) {
        value = mask_eval_delta(b, hit, wi, cs.wo);
        pdf = o * cs.pdf;
    } else {
        value = mask_null_transmission(b, hit, wi);
        pdf = mask_pdf_delta(b, hit, wi, cs.wo, BSDF_SAMPLE_NULL);
    }
    if (!(pdf > 0.f))
        return 0;
    *out = cs;
    out->pdf = pdf;
    out->weight = vscale(value, 1.f / pdf);
    return 1;
}

/* value = o v (smooth and Dirac lobes) or 1 - o (1 - t) (null): the nested
 * BSDF gets adj o, the opacity <adj, v> or -<adj, 1 - t>. */
static void mask_backward(const bsdf *b, const surface_hit *hit, vec3 wi, vec3 wo, int delta, vec3 adj,
                          uint64_t *nonfinite)
{
    int inside;
    float o = clipped_share(b->mask.opacity, hit, &inside);
    const bsdf *n = b->mask.nested;
    if (o > 0.f && bsdf_wants_grad(n))
        bsdf_backward(n, hit, wi, wo, delta, vscale(adj, o), nonfinite);
    if (!texture_wants_grad(b->mask.opacity) || !inside)
        return;
    float g;
    if (delta == BSDF_SAMPLE_NULL) {
        g = -vdot(adj, vsub(v3s(1.f), bsdf_null_transmission(n, hit, wi)));
    } else {
        bsdf_sample s = {.wo = wo, .delta = delta};
        g = vdot(adj, bsdf_sample_value(n, hit, wi, &s));
    }
    texture_backward(b->mask.opacity, hit, v3s(g), nonfinite);
}

static int mask_wants_grad(const bsdf *b)
{
    return texture_wants_grad(b->mask.opacity) || bsdf_wants_grad(b->mask.nested);
}

const bsdf_ops bsdf_mask_ops = {"mask",          mask_eval,     mask_pdf,        mask_sample,
                                mask_eval_delta, mask_backward, mask_wants_grad, mask_pdf_delta,
                                mask_null_transmission, NULL};

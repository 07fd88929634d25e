/* The BSDF interface: dispatch to each material's entry points
 * (transport/bsdf_<name>.c), the null boundary and the two-sided adapter. */
#include "bsdf.h"

#include <string.h>

#include "bsdf_impl.h"

static const bsdf_ops *const bsdf_ops_table[BSDF_TYPE_COUNT] = {
    [BSDF_DIFFUSE] = &bsdf_diffuse_ops,
    [BSDF_NULL] = &bsdf_null_ops,
    [BSDF_CONDUCTOR] = &bsdf_conductor_ops,
    [BSDF_ROUGHCONDUCTOR] = &bsdf_roughconductor_ops,
    [BSDF_DIELECTRIC] = &bsdf_dielectric_ops,
    [BSDF_TWOSIDED] = &bsdf_twosided_ops,
    [BSDF_BLEND] = &bsdf_blend_ops,
    [BSDF_MASK] = &bsdf_mask_ops,
    [BSDF_BUMPMAP] = &bsdf_bumpmap_ops,
    [BSDF_NORMALMAP] = &bsdf_normalmap_ops,
    [BSDF_PRINCIPLED] = &bsdf_principled_ops,
    [BSDF_PRINCIPLEDTHIN] = &bsdf_principledthin_ops,
    [BSDF_PLASTIC] = &bsdf_plastic_ops,
    [BSDF_ROUGHPLASTIC] = &bsdf_roughplastic_ops,
    [BSDF_PPLASTIC] = &bsdf_pplastic_ops,
    [BSDF_ROUGHDIELECTRIC] = &bsdf_roughdielectric_ops,
    [BSDF_THINDIELECTRIC] = &bsdf_thindielectric_ops,
};

static const bsdf_ops *ops_of(const bsdf *b) { return bsdf_ops_table[b->type]; }

const char *bsdf_name(const bsdf *b) { return ops_of(b)->name; }

vec3 bsdf_eval(const bsdf *b, const surface_hit *hit, vec3 wi, vec3 wo)
{
    return ops_of(b)->eval(b, hit, wi, wo);
}

float bsdf_pdf(const bsdf *b, const surface_hit *hit, vec3 wi, vec3 wo)
{
    return ops_of(b)->pdf(b, hit, wi, wo);
}

int bsdf_sample_dir(const bsdf *b, const surface_hit *hit, vec3 wi, float u1, vec2 u2, bsdf_sample *out)
{
    memset(out, 0, sizeof *out);
    if (ops_of(b)->sample(b, hit, wi, u1, u2, out) && visfinite(out->weight))
        return 1;
    memset(out, 0, sizeof *out);
    return 0;
}

vec3 bsdf_sample_value(const bsdf *b, const surface_hit *hit, vec3 wi, const bsdf_sample *s)
{
    const bsdf_ops *ops = ops_of(b);
    if (!s->delta)
        return ops->eval(b, hit, wi, s->wo);
    if (s->delta == BSDF_SAMPLE_NULL)
        return bsdf_null_transmission(b, hit, wi);
    return ops->eval_delta ? ops->eval_delta(b, hit, wi, s->wo) : v3s(0.f);
}

void bsdf_backward(const bsdf *b, const surface_hit *hit, vec3 wi, vec3 wo, int delta, vec3 adj, uint64_t *nonfinite)
{
    if (!visblack(adj))
        ops_of(b)->backward(b, hit, wi, wo, delta, adj, nonfinite);
}

int bsdf_wants_grad(const bsdf *b)
{
    return ops_of(b)->wants_grad(b);
}

vec3 bsdf_null_transmission(const bsdf *b, const surface_hit *hit, vec3 wi)
{
    const bsdf_ops *ops = ops_of(b);
    return ops->null_transmission ? ops->null_transmission(b, hit, wi) : v3s(0.f);
}

float bsdf_pdf_delta(const bsdf *b, const surface_hit *hit, vec3 wi, vec3 wo, int kind)
{
    const bsdf_ops *ops = ops_of(b);
    return ops->pdf_delta ? ops->pdf_delta(b, hit, wi, wo, kind) : 0.f;
}

int bsdf_has_pdf_delta(const bsdf *b)
{
    switch (b->type) {
    case BSDF_TWOSIDED:
        return bsdf_has_pdf_delta(b->twosided.front) && bsdf_has_pdf_delta(b->twosided.back);
    case BSDF_BLEND:
        return bsdf_has_pdf_delta(b->blend.child[0]) && bsdf_has_pdf_delta(b->blend.child[1]);
    case BSDF_MASK:
        return bsdf_has_pdf_delta(b->mask.nested);
    case BSDF_BUMPMAP:
    case BSDF_NORMALMAP:
        return bsdf_has_pdf_delta(b->perturb.nested);
    default:
        return !(b->flags & BSDF_FLAG_DIRAC) || ops_of(b)->pdf_delta != NULL;
    }
}

pbdr_status bsdf_prepare(pbdr_context *ctx, bsdf *b)
{
    if (b->type == BSDF_PLASTIC || b->type == BSDF_ROUGHPLASTIC || b->type == BSDF_PPLASTIC)
        return bsdf_plastic_prepare(ctx, b);
    return PBDR_OK; /* nothing derived */
}

/* ---------------------------------------------------------------- null */

/* An index-matched boundary: the direction goes on unchanged with weight 1
 * (a sample of kind BSDF_SAMPLE_NULL, Mitsuba's BSDFFlags::Null). */
static vec3 null_eval(const bsdf *b, const surface_hit *hit, vec3 wi, vec3 wo)
{
    (void)b, (void)hit, (void)wi, (void)wo;
    return v3s(0.f);
}

static float null_pdf(const bsdf *b, const surface_hit *hit, vec3 wi, vec3 wo)
{
    (void)b, (void)hit, (void)wi, (void)wo;
    return 0.f;
}

static int null_sample(const bsdf *b, const surface_hit *hit, vec3 wi, float u1, vec2 u2, bsdf_sample *out)
{
    (void)b, (void)hit, (void)u1, (void)u2;
    out->wo = vneg(wi);
    out->weight = v3s(1.f);
    out->pdf = 1.f;
    out->eta = 1.f;
    out->delta = BSDF_SAMPLE_NULL;
    return 1;
}

static float null_pdf_delta(const bsdf *b, const surface_hit *hit, vec3 wi, vec3 wo, int kind)
{
    (void)b, (void)hit;
    return kind == BSDF_SAMPLE_NULL && same_direction(wo, vneg(wi)) ? 1.f : 0.f;
}

static vec3 null_null_transmission(const bsdf *b, const surface_hit *hit, vec3 wi)
{
    (void)b, (void)hit, (void)wi;
    return v3s(1.f);
}

static void null_backward(const bsdf *b, const surface_hit *hit, vec3 wi, vec3 wo, int delta, vec3 adj,
                          uint64_t *nonfinite)
{
    (void)b, (void)hit, (void)wi, (void)wo, (void)delta, (void)adj, (void)nonfinite;
}

static int null_wants_grad(const bsdf *b)
{
    (void)b;
    return 0;
}

const bsdf_ops bsdf_null_ops = {"null", null_eval, null_pdf, null_sample, NULL, null_backward,
                                null_wants_grad, null_pdf_delta, null_null_transmission};

/* ------------------------------------------------------------ twosided */

/* Mitsuba's `twosided` adapter: a query from the back face is mirrored
 * through the surface plane and answered by the back BSDF as a front-face
 * query (the front one unless two were given); samples are mirrored back.
 * The loader refuses transmissive BSDFs inside it, as Mitsuba does. */
static const bsdf *twosided_side(const bsdf *b, vec3 *wi, vec3 *wo)
{
    if (wi->z >= 0.f)
        return b->twosided.front;
    wi->z = -wi->z;
    if (wo)
        wo->z = -wo->z;
    return b->twosided.back;
}

static vec3 twosided_eval(const bsdf *b, const surface_hit *hit, vec3 wi, vec3 wo)
{
    const bsdf *side = twosided_side(b, &wi, &wo);
    return bsdf_eval(side, hit, wi, wo);
}

static float twosided_pdf(const bsdf *b, const surface_hit *hit, vec3 wi, vec3 wo)
{
    const bsdf *side = twosided_side(b, &wi, &wo);
    return bsdf_pdf(side, hit, wi, wo);
}

static int twosided_sample(const bsdf *b, const surface_hit *hit, vec3 wi, float u1, vec2 u2, bsdf_sample *out)
{
    int mirrored = wi.z < 0.f;
    const bsdf *side = twosided_side(b, &wi, NULL);
    if (!bsdf_sample_dir(side, hit, wi, u1, u2, out))
        return 0;
    if (mirrored)
        out->wo.z = -out->wo.z;
    return 1;
}

static vec3 twosided_eval_delta(const bsdf *b, const surface_hit *hit, vec3 wi, vec3 wo)
{
    const bsdf *side = twosided_side(b, &wi, &wo);
    bsdf_sample s = {.wo = wo, .delta = BSDF_SAMPLE_DIRAC};
    return bsdf_sample_value(side, hit, wi, &s);
}

static float twosided_pdf_delta(const bsdf *b, const surface_hit *hit, vec3 wi, vec3 wo, int kind)
{
    const bsdf *side = twosided_side(b, &wi, &wo);
    return bsdf_pdf_delta(side, hit, wi, wo, kind);
}

static void twosided_backward(const bsdf *b, const surface_hit *hit, vec3 wi, vec3 wo, int delta, vec3 adj,
                              uint64_t *nonfinite)
{
    const bsdf *side = twosided_side(b, &wi, &wo);
    bsdf_backward(side, hit, wi, wo, delta, adj, nonfinite);
}

static int twosided_wants_grad(const bsdf *b)
{
    return bsdf_wants_grad(b->twosided.front) || bsdf_wants_grad(b->twosided.back);
}

const bsdf_ops bsdf_twosided_ops = {"twosided", twosided_eval, twosided_pdf, twosided_sample, twosided_eval_delta,
                                    twosided_backward, twosided_wants_grad, twosided_pdf_delta, NULL};

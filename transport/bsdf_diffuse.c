/* Mitsuba's `diffuse`: Lambertian f = R / pi, one-sided (zero unless both
 * directions are above the surface), sampled by the cosine-weighted
 * hemisphere so that a sample's weight is R. */
#include "core/sampling.h"
#include "bsdf_impl.h"

static vec3 diffuse_eval(const bsdf *b, const surface_hit *hit, vec3 wi, vec3 wo)
{
    if (wi.z <= 0.f || wo.z <= 0.f)
        return v3s(0.f);
    return vscale(texture_eval(b->diffuse.reflectance, hit), INV_PI_F * wo.z);
}

static float diffuse_pdf(const bsdf *b, const surface_hit *hit, vec3 wi, vec3 wo)
{
    (void)b, (void)hit;
    return wi.z > 0.f && wo.z > 0.f ? warp_cosine_hemisphere_pdf(wo) : 0.f;
}

static int diffuse_sample(const bsdf *b, const surface_hit *hit, vec3 wi, float u1, vec2 u2, bsdf_sample *out)
{
    (void)u1;
    if (wi.z <= 0.f)
        return 0;
    out->wo = warp_cosine_hemisphere(u2);
    out->pdf = warp_cosine_hemisphere_pdf(out->wo);
    out->weight = texture_eval(b->diffuse.reflectance, hit); /* (R / pi) cos / (cos / pi) */
    out->eta = 1.f;
    return out->pdf > 0.f;
}

/* value = R cos(wo) / pi: d <adj, value> / dR = adj cos(wo) / pi. */
static void diffuse_backward(const bsdf *b, const surface_hit *hit, vec3 wi, vec3 wo, int delta, vec3 adj,
                             uint64_t *nonfinite)
{
    if (delta || wi.z <= 0.f || wo.z <= 0.f)
        return;
    texture_backward(b->diffuse.reflectance, hit, vscale(adj, INV_PI_F * wo.z), nonfinite);
}

static int diffuse_wants_grad(const bsdf *b)
{
    return texture_wants_grad(b->diffuse.reflectance);
}

/* value = R wo.z / pi: wi enters only through the one-sidedness. */
static void diffuse_eval_grad(const bsdf *b, const surface_hit *hit, vec3 wi, vec3 wo, int delta, vec3 adj,
                              unsigned want, bsdf_value_grad *g)
{
    (void)want;
    if (delta || wi.z <= 0.f || wo.z <= 0.f)
        return;
    g->wo = v3(0.f, 0.f, vdot(adj, texture_eval(b->diffuse.reflectance, hit)) * INV_PI_F);
    texture_lookup_backward(b->diffuse.reflectance, hit, vscale(adj, wo.z * INV_PI_F), &g->at);
}

const bsdf_ops bsdf_diffuse_ops = {"diffuse", diffuse_eval, diffuse_pdf, diffuse_sample, NULL, diffuse_backward,
                                   diffuse_wants_grad, NULL, NULL, diffuse_eval_grad};

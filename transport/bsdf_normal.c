/* Mitsuba's `bumpmap` and `normalmap`: a nested BSDF evaluated in a shading
 * frame tilted by a height field (Blinn 1978: the normal of the displaced
 * surface p + h n, from dp/du + dh/du n and dp/dv + dh/dv n) or given by a
 * tangent-space normal map (n = 2 rgb - 1 in the hit's shading frame, whose
 * s axis follows dp/du). As Mitsuba (since 2025), a perturbed normal facing
 * away from wi is mirrored about the unperturbed one (flip_invalid_normals,
 * Schuessler et al. 2017), directions on opposite sides of the two frames
 * get nothing, and the value is multiplied by the shadowing term of Estevez
 * et al. 2019 ("A microfacet-based shadowing function to solve the bump
 * terminator problem", Ray Tracing Gems ch. 12) unless use_shadowing_function
 * is off.
 *
 * The wrappers pass their derivative on: the nested BSDF's parameters get
 * the adjoint through the transformed directions, scaled by the shadowing
 * term. The height and normal texels get theirs through the perturbed frame
 * (map_backward); over a nested BSDF with Dirac or null lobes they have none
 * (the loader refuses it, saying why). */
#include "bsdf_impl.h"

/* Mitsuba's Frame3f::tan_theta_2. */
static float tan2_theta(vec3 v)
{
    float z2 = v.z * v.z;
    return maxf(1.f - z2, 0.f) / z2;
}

/* Estevez et al. 2019: a GGX-like masking term whose roughness grows
 * with the tilt of the perturbed normal n (in the unperturbed frame). */
static float shadow_terminator(vec3 n, vec3 wo)
{
    float alpha2 = minf(0.125f * tan2_theta(n), 1.f);
    return 2.f / (1.f + sqrtf(1.f + alpha2 * tan2_theta(wo)));
}

/* The map's value at a hit, which the frame is built from: the normal map's
 * rgb, or the bump map's scaled height gradient (d h / du, d h / dv, 0). */
static vec3 map_value(const bsdf *b, const surface_hit *hit)
{
    if (b->type == BSDF_NORMALMAP)
        return texture_eval(b->perturb.map, hit);
    vec2 g = texture_eval1_grad(b->perturb.map, hit);
    return v3(b->perturb.scale * g.x, b->perturb.scale * g.y, 0.f);
}

/* The perturbed normal (not normalised) in the coordinates of the hit's
 * shading frame, before the flip. Bump maps: the normal of the displaced
 * surface from dp/du + dh/du n and dp/dv + dh/dv n, on the geometric
 * normal's side (Mitsuba's BumpMap::frame). */
static vec3 map_normal(const bsdf *b, const surface_hit *hit, vec3 mv)
{
    if (b->type == BSDF_NORMALMAP)
        return vsub(vscale(mv, 2.f), v3s(1.f));
    vec3 ns = hit->sh.n;
    vec3 du = vmadd(hit->dp_du, ns, mv.x - vdot(ns, hit->dp_du));
    vec3 dv = vmadd(hit->dp_dv, ns, mv.y - vdot(ns, hit->dp_dv));
    vec3 n = vcross(du, dv);
    float len = vlen(n);
    n = len > 0.f ? vscale(n, 1.f / len) : ns;
    if (vdot(hit->ng, n) < 0.f)
        n = vneg(n);
    return frame_to_local(&hit->sh, n);
}

/* Where the nested BSDF is asked: the frame (relative to hit->sh), the hit
 * it sees (its shading frame the perturbed one, for wrappers nested inside)
 * and wi in that frame. */
typedef struct perturbed {
    frame f;
    surface_hit hit;
    vec3 wi;
    int flipped; /* the perturbed normal faced away from wi and was mirrored */
} perturbed;

/* The perturbed frame of map value mv. A perturbed normal facing away from
 * wi is mirrored about the unperturbed one (flip < 0: decide; else as
 * given). Its s axis is Gram-Schmidt of (1, 0, 0) for normal maps and, as
 * Mitsuba's bumpmap does, of dp/du taken in world coordinates for bump maps
 * (so an anisotropic nested BSDF is oriented as in Mitsuba). */
static void perturb_with(const bsdf *b, const surface_hit *hit, vec3 wi, vec3 mv, int flip, perturbed *p)
{
    vec3 n = map_normal(b, hit, mv);
    if (flip < 0)
        flip = b->perturb.flip_invalid_normals && wi.z * vdot(wi, n) <= 0.f;
    if (flip)
        n = v3(-n.x, -n.y, n.z);
    n = vnormalize(n);
    if (!(vdot(n, n) > 0.f))
        n = v3(0.f, 0.f, 1.f);
    p->flipped = flip;
    p->f = surface_shading_frame(n, b->type == BSDF_BUMPMAP ? hit->dp_du : v3(1.f, 0.f, 0.f));
    p->hit = *hit;
    p->hit.sh.s = frame_to_world(&hit->sh, p->f.s);
    p->hit.sh.t = frame_to_world(&hit->sh, p->f.t);
    p->hit.sh.n = frame_to_world(&hit->sh, p->f.n);
    p->wi = frame_to_local(&p->f, wi);
}

static void perturb(const bsdf *b, const surface_hit *hit, vec3 wi, perturbed *p)
{
    perturb_with(b, hit, wi, map_value(b, hit), -1, p);
}

/* wo in the perturbed frame, or 0 when wo lies on different sides of the two
 * frames (Mitsuba's `active &= cos(wo) cos(perturbed wo) > 0`). */
static int perturbed_dir(const perturbed *p, vec3 wo, vec3 *out)
{
    *out = frame_to_local(&p->f, wo);
    return wo.z * out->z > 0.f;
}

static float shadowing(const bsdf *b, const perturbed *p, vec3 wo)
{
    return b->perturb.shadowing ? shadow_terminator(p->f.n, wo) : 1.f;
}

static vec3 perturb_eval(const bsdf *b, const surface_hit *hit, vec3 wi, vec3 wo)
{
    perturbed p;
    vec3 pwo;
    perturb(b, hit, wi, &p);
    if (!perturbed_dir(&p, wo, &pwo))
        return v3s(0.f);
    return vscale(bsdf_eval(b->perturb.nested, &p.hit, p.wi, pwo), shadowing(b, &p, wo));
}

static float perturb_pdf(const bsdf *b, const surface_hit *hit, vec3 wi, vec3 wo)
{
    perturbed p;
    vec3 pwo;
    perturb(b, hit, wi, &p);
    return perturbed_dir(&p, wo, &pwo) ? bsdf_pdf(b->perturb.nested, &p.hit, p.wi, pwo) : 0.f;
}

/* The nested sample, turned back into the unperturbed frame; its weight
 * takes the shadowing term (not a null pass-through's, which is no
 * reflection: Mitsuba applies it there too, but lets no shadow ray through
 * a perturbed surface either). */
static int perturb_sample(const bsdf *b, const surface_hit *hit, vec3 wi, float u1, vec2 u2, bsdf_sample *out)
{
    perturbed p;
    perturb(b, hit, wi, &p);
    if (!bsdf_sample_dir(b->perturb.nested, &p.hit, p.wi, u1, u2, out))
        return 0;
    vec3 wo = frame_to_world(&p.f, out->wo);
    if (!(wo.z * out->wo.z > 0.f))
        return 0;
    out->wo = wo;
    if (out->delta != BSDF_SAMPLE_NULL)
        out->weight = vscale(out->weight, shadowing(b, &p, wo));
    return 1;
}

static vec3 perturb_eval_delta(const bsdf *b, const surface_hit *hit, vec3 wi, vec3 wo)
{
    perturbed p;
    vec3 pwo;
    perturb(b, hit, wi, &p);
    if (!perturbed_dir(&p, wo, &pwo))
        return v3s(0.f);
    bsdf_sample s = {.wo = pwo, .delta = BSDF_SAMPLE_DIRAC};
    return vscale(bsdf_sample_value(b->perturb.nested, &p.hit, p.wi, &s), shadowing(b, &p, wo));
}

static float perturb_pdf_delta(const bsdf *b, const surface_hit *hit, vec3 wi, vec3 wo, int kind)
{
    perturbed p;
    vec3 pwo;
    perturb(b, hit, wi, &p);
    return perturbed_dir(&p, wo, &pwo) ? bsdf_pdf_delta(b->perturb.nested, &p.hit, p.wi, pwo, kind) : 0.f;
}

/* The nested BSDF's pass-through, seen in the perturbed frame (Mitsuba
 * hands it the perturbed interaction). */
static vec3 perturb_null_transmission(const bsdf *b, const surface_hit *hit, vec3 wi)
{
    perturbed p;
    perturb(b, hit, wi, &p);
    return bsdf_null_transmission(b->perturb.nested, &p.hit, p.wi);
}

/* The value towards wo for map value mv, the flip decision held. */
static vec3 value_with(const bsdf *b, const surface_hit *hit, vec3 wi, vec3 wo, vec3 mv, int flip)
{
    perturbed p;
    perturb_with(b, hit, wi, mv, flip, &p);
    return vscale(bsdf_eval(b->perturb.nested, &p.hit, p.wi, frame_to_local(&p.f, wo)), shadowing(b, &p, wo));
}

/* d <adj, value> / d (map value) for a non-Dirac value: the frame moves
 * with the map, and the nested BSDF sees both directions turn. The nested
 * BSDFs offer no derivative with respect to their directions, so this one
 * is taken by central differences of the value in the map value (3 rgb
 * components, or the 2 components of the height gradient), in the branch of
 * the flip the value is in (its switch is a discontinuity, like the
 * orientation test); the texture's own part (bilinear weights, or the
 * weights of its uv gradient) is exact. Dirac nested lobes would move with
 * the map instead (the loader refuses their map derivative). */
static void map_backward(const bsdf *b, const surface_hit *hit, vec3 wi, vec3 wo, int flip, vec3 adj,
                         uint64_t *nonfinite)
{
    vec3 mv = map_value(b, hit);
    float d[3] = {0.f, 0.f, 0.f};
    int count = b->type == BSDF_NORMALMAP ? 3 : 2;
    for (int k = 0; k < count; k++) {
        float h = 1e-3f * maxf(1.f, fabsf(vcomp(mv, k)));
        vec3 up = mv, down = mv;
        if (k == 0)
            up.x += h, down.x -= h;
        else if (k == 1)
            up.y += h, down.y -= h;
        else
            up.z += h, down.z -= h;
        vec3 dv = vsub(value_with(b, hit, wi, wo, up, flip), value_with(b, hit, wi, wo, down, flip));
        d[k] = vdot(adj, dv) / (2.f * h);
    }
    if (b->type == BSDF_NORMALMAP)
        texture_backward(b->perturb.map, hit, v3(d[0], d[1], d[2]), nonfinite);
    else
        texture_grad_backward(b->perturb.map, hit, (vec2){b->perturb.scale * d[0], b->perturb.scale * d[1]},
                              nonfinite);
}

/* value = nested value (perturbed directions) * shadowing term. */
static void perturb_backward(const bsdf *b, const surface_hit *hit, vec3 wi, vec3 wo, int delta, vec3 adj,
                             uint64_t *nonfinite)
{
    perturbed p;
    vec3 pwo;
    perturb(b, hit, wi, &p);
    if (!perturbed_dir(&p, wo, &pwo))
        return;
    if (!delta && texture_wants_grad(b->perturb.map))
        map_backward(b, hit, wi, wo, p.flipped, adj, nonfinite);
    if (!bsdf_wants_grad(b->perturb.nested))
        return;
    if (delta != BSDF_SAMPLE_NULL)
        adj = vscale(adj, shadowing(b, &p, wo));
    bsdf_backward(b->perturb.nested, &p.hit, p.wi, pwo, delta, adj, nonfinite);
}

static int perturb_wants_grad(const bsdf *b)
{
    return texture_wants_grad(b->perturb.map) || bsdf_wants_grad(b->perturb.nested);
}

const bsdf_ops bsdf_bumpmap_ops = {"bumpmap",          perturb_eval,     perturb_pdf,
                                   perturb_sample,     perturb_eval_delta, perturb_backward,
                                   perturb_wants_grad, perturb_pdf_delta,  perturb_null_transmission, NULL};

const bsdf_ops bsdf_normalmap_ops = {"normalmap",        perturb_eval,     perturb_pdf,
                                     perturb_sample,     perturb_eval_delta, perturb_backward,
                                     perturb_wants_grad, perturb_pdf_delta,  perturb_null_transmission, NULL};

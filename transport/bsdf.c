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
    [BSDF_HAIR] = &bsdf_hair_ops,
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

static int zero_texture(const texture *t)
{
    return !t || (t->kind == TEXTURE_CONSTANT && t->value.x == 0.f && (t->channels == 1 || visblack(t->value)));
}

int bsdf_sees_tangent(const bsdf *b)
{
    switch (b->type) {
    case BSDF_ROUGHCONDUCTOR:
        return b->conductor.rough.alpha_u != b->conductor.rough.alpha_v;
    case BSDF_ROUGHDIELECTRIC:
        return b->rough_dielectric.rough.alpha_u != b->rough_dielectric.rough.alpha_v;
    case BSDF_PPLASTIC:
        return b->plastic.rough.alpha_u != b->plastic.rough.alpha_v;
    case BSDF_PRINCIPLED:
    case BSDF_PRINCIPLEDTHIN:
        return !zero_texture(b->principled.anisotropic);
    case BSDF_BUMPMAP:
    case BSDF_NORMALMAP:
    case BSDF_HAIR: /* the fibre runs along the tangent t */
        return 1;
    case BSDF_TWOSIDED:
        return bsdf_sees_tangent(b->twosided.front) || bsdf_sees_tangent(b->twosided.back);
    case BSDF_BLEND:
        return bsdf_sees_tangent(b->blend.child[0]) || bsdf_sees_tangent(b->blend.child[1]);
    case BSDF_MASK:
        return bsdf_sees_tangent(b->mask.nested);
    default:
        return 0;
    }
}

static int texture_reads_uv(const texture *t)
{
    return t && (t->kind == TEXTURE_BITMAP || t->kind == TEXTURE_CHECKERBOARD);
}

static int microfacet_any(const microfacet_params *m, int (*pred)(const texture *))
{
    return pred(m->alpha_u) || pred(m->alpha_v);
}

/* Whether pred holds for a texture on any parameter of b or its children. */
static int any_texture(const bsdf *b, int (*pred)(const texture *))
{
    if (!b)
        return 0;
    switch (b->type) {
    case BSDF_DIFFUSE:
        return pred(b->diffuse.reflectance);
    case BSDF_CONDUCTOR:
    case BSDF_ROUGHCONDUCTOR:
        return pred(b->conductor.specular_reflectance) || pred(b->conductor.eta) || pred(b->conductor.k) ||
               (b->type == BSDF_ROUGHCONDUCTOR && microfacet_any(&b->conductor.rough, pred));
    case BSDF_DIELECTRIC:
        return pred(b->dielectric.specular_reflectance) || pred(b->dielectric.specular_transmittance);
    case BSDF_ROUGHDIELECTRIC:
    case BSDF_THINDIELECTRIC:
        return pred(b->rough_dielectric.specular_reflectance) || pred(b->rough_dielectric.specular_transmittance) ||
               (b->type == BSDF_ROUGHDIELECTRIC && microfacet_any(&b->rough_dielectric.rough, pred));
    case BSDF_PLASTIC:
    case BSDF_ROUGHPLASTIC:
    case BSDF_PPLASTIC:
        return pred(b->plastic.diffuse_reflectance) || pred(b->plastic.specular_reflectance) ||
               pred(b->plastic.eta_tex) || (b->type != BSDF_PLASTIC && microfacet_any(&b->plastic.rough, pred));
    case BSDF_PRINCIPLED:
    case BSDF_PRINCIPLEDTHIN: {
        const struct principled_params *p = &b->principled;
        const texture *t[] = {p->base_color, p->roughness, p->anisotropic, p->spec_trans, p->sheen, p->sheen_tint,
                              p->flatness, p->spec_tint, p->metallic, p->clearcoat, p->clearcoat_gloss, p->specular,
                              p->eta, p->diff_trans};
        for (size_t i = 0; i < sizeof t / sizeof t[0]; i++)
            if (pred(t[i]))
                return 1;
        return 0;
    }
    case BSDF_TWOSIDED:
        return any_texture(b->twosided.front, pred) || any_texture(b->twosided.back, pred);
    case BSDF_BLEND:
        return pred(b->blend.weight) || any_texture(b->blend.child[0], pred) || any_texture(b->blend.child[1], pred);
    case BSDF_MASK:
        return pred(b->mask.opacity) || any_texture(b->mask.nested, pred);
    case BSDF_BUMPMAP:
    case BSDF_NORMALMAP:
        return pred(b->perturb.map) || any_texture(b->perturb.nested, pred);
    case BSDF_HAIR:
        return pred(b->hair.sigma_a);
    default:
        return 0;
    }
}

int bsdf_reads_uv(const bsdf *b) { return any_texture(b, texture_reads_uv); }

/* Checkerboards and nearest-filtered bitmaps jump inside a face. */
static int texture_jumps(const texture *t)
{
    return t && (t->kind == TEXTURE_CHECKERBOARD || (t->kind == TEXTURE_BITMAP && t->filter == TEXTURE_NEAREST));
}

int bsdf_texture_jumps(const bsdf *b) { return any_texture(b, texture_jumps); }

/* Whether b's value depends on the hit's shading frame and tangents beyond
 * the local directions: a bump map builds its frame from the world normal
 * and dp/du, dp/dv (a normal map's frame is given in the hit's frame, so
 * its value is a function of the local directions and uv alone). */
static int reads_hit_frame(const bsdf *b)
{
    switch (b->type) {
    case BSDF_BUMPMAP:
        return 1;
    case BSDF_NORMALMAP:
        return reads_hit_frame(b->perturb.nested);
    case BSDF_TWOSIDED:
        return reads_hit_frame(b->twosided.front) || reads_hit_frame(b->twosided.back);
    case BSDF_BLEND:
        return reads_hit_frame(b->blend.child[0]) || reads_hit_frame(b->blend.child[1]);
    case BSDF_MASK:
        return reads_hit_frame(b->mask.nested);
    default:
        return 0;
    }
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
    if (b->type == BSDF_HAIR)
        return bsdf_hair_prepare(b);
    return PBDR_OK; /* nothing derived */
}

static vec3 tangent_part(vec3 g, vec3 w) { return vsub(g, vscale(w, vdot(g, w))); }

void bsdf_eval_grad(const bsdf *b, const surface_hit *hit, vec3 wi, vec3 wo, int delta, vec3 adj, unsigned want,
                    bsdf_value_grad *g)
{
    memset(g, 0, sizeof *g);
    if (visblack(adj))
        return;
    const bsdf_ops *ops = ops_of(b);
    if (ops->eval_grad)
        ops->eval_grad(b, hit, wi, wo, delta, adj, want, g);
    else
        bsdf_eval_grad_numeric(b, hit, wi, wo, delta, adj, want, g);
    g->wi = tangent_part(g->wi, wi);
    g->wo = delta ? v3s(0.f) : tangent_part(g->wo, wo);
}

/* ------------------------------------------- central-difference fallback
 *
 * Directions turn by +-h radians about two axes orthogonal to them, uv moves
 * by +-h_uv. The value is a float computation (rounding ~1e-7 of it), so a
 * difference quotient carries ~1e-4 of the value per radian of noise; the
 * truncation error is O((h / w)^2) for a lobe of angular width w, 1e-4 at
 * w = 0.1 (alpha ~ 0.1): both far below the few per cent of Monte Carlo
 * noise of a gradient estimate, and the test (tests/test_bsdf_grad.c) holds
 * this fallback to the analytic derivatives within 1e-3. A step that would
 * cross the horizon, where one-sided materials jump, is replaced by a
 * one-sided difference. Bilinear textures are piecewise bilinear in uv: a
 * step of 1e-4 straddles a texel boundary (a kink) in a fraction
 * 2e-4 * resolution of the lookups, where the quotient averages the two
 * slopes. Barycentrics step by 1e-4 too (mesh attributes are linear in
 * them: exact up to rounding), the position by 1e-4 of its magnitude (volume
 * textures are trilinear: the same kink argument per voxel), the frame by
 * rotations of 1e-3 rad about its axes and the tangents by 1e-3 of their
 * length (a bump map's frame is smooth in them). */
#define GRAD_STEP_DIR 1e-3f
#define GRAD_STEP_UV 1e-4f
#define GRAD_STEP_BARY 1e-4f
#define GRAD_STEP_POSITION 1e-4f
#define GRAD_STEP_FRAME 1e-3f

static double value_dot(const bsdf *b, const surface_hit *hit, vec3 wi, vec3 wo, int delta, vec3 adj)
{
    bsdf_sample s;
    memset(&s, 0, sizeof s);
    s.wo = wo;
    s.delta = delta;
    vec3 v = bsdf_sample_value(b, hit, wi, &s);
    return (double)adj.x * v.x + (double)adj.y * v.y + (double)adj.z * v.z;
}

static int same_dir(vec3 a, vec3 b) { return vdot(a, b) > 1.f - 1e-5f; }

/* The direction the Dirac lobe that sent wi to wo sends wi2 to: a
 * reflection, a pass straight through, or a refraction (whose tangential
 * components scale by -eta_ti). */
static vec3 dirac_follow(vec3 wi, vec3 wo, vec3 wi2)
{
    if (same_dir(wo, reflect_local(wi)))
        return reflect_local(wi2);
    float sxy = sqrtf(wi.x * wi.x + wi.y * wi.y);
    if (same_dir(wo, vneg(wi)) || !(sxy > 1e-4f))
        return vneg(wi2);
    float eta = sqrtf(wo.x * wo.x + wo.y * wo.y) / sxy;
    float z2 = 1.f - eta * eta * (1.f - wi2.z * wi2.z);
    return v3(-eta * wi2.x, -eta * wi2.y, copysignf(safe_sqrtf(z2), wo.z));
}

typedef struct numeric_grad {
    const bsdf *b;
    const surface_hit *hit;
    vec3 wi, wo, adj;
    int delta;
} numeric_grad;

/* <adj, value> with wi (which = 0) or wo (which = 1) replaced by w. */
static double value_at(const numeric_grad *n, int which, vec3 w)
{
    if (which == 1)
        return value_dot(n->b, n->hit, n->wi, w, 0, n->adj);
    vec3 wo = n->delta ? dirac_follow(n->wi, n->wo, w) : n->wo;
    return value_dot(n->b, n->hit, w, wo, n->delta, n->adj);
}

static vec3 sphere_gradient(const numeric_grad *n, int which, vec3 w)
{
    frame f = frame_from_normal(w);
    vec3 axes[2] = {f.s, f.t}, g = v3s(0.f);
    double centre = value_at(n, which, w);
    for (int k = 0; k < 2; k++) {
        vec3 wp = vnormalize(vmadd(w, axes[k], GRAD_STEP_DIR)), wm = vnormalize(vmadd(w, axes[k], -GRAD_STEP_DIR));
        int up = (wp.z > 0.f) == (w.z > 0.f), down = (wm.z > 0.f) == (w.z > 0.f);
        double vp = up ? value_at(n, which, wp) : centre, vm = down ? value_at(n, which, wm) : centre;
        float span = (up ? GRAD_STEP_DIR : 0.f) + (down ? GRAD_STEP_DIR : 0.f);
        if (span > 0.f)
            g = vmadd(g, axes[k], (float)((vp - vm) / span));
    }
    return g;
}

/* Central differences of <adj, value> at fixed directions, the hit h
 * (a copy) changed by `move` at +-1 and restored: d/dt of value(hit(t)). */
typedef void (*hit_move)(surface_hit *h, const surface_hit *base, int axis, float t);

static float hit_difference(const numeric_grad *n, hit_move move, int axis, float step)
{
    surface_hit h;
    move(&h, n->hit, axis, step);
    double up = value_dot(n->b, &h, n->wi, n->wo, n->delta, n->adj);
    move(&h, n->hit, axis, -step);
    double down = value_dot(n->b, &h, n->wi, n->wo, n->delta, n->adj);
    return (float)((up - down) / (2.0 * step));
}

static void move_uv(surface_hit *h, const surface_hit *base, int axis, float t)
{
    *h = *base;
    *(axis ? &h->uv.y : &h->uv.x) += t;
}

static void move_bary(surface_hit *h, const surface_hit *base, int axis, float t)
{
    *h = *base;
    *(axis ? &h->bary.y : &h->bary.x) += t;
}

static void move_position(surface_hit *h, const surface_hit *base, int axis, float t)
{
    *h = *base;
    h->p = vadd(h->p, axis == 0 ? v3(t, 0.f, 0.f) : axis == 1 ? v3(0.f, t, 0.f) : v3(0.f, 0.f, t));
}

/* The shading frame turned by t radians about its own axis s, t or n. */
static void move_frame(surface_hit *h, const surface_hit *base, int axis, float t)
{
    *h = *base;
    const frame *f = &base->sh;
    vec3 a = axis == 0 ? f->s : axis == 1 ? f->t : f->n;
    float c = cosf(t), sn = sinf(t);
    vec3 *axes[3] = {&h->sh.s, &h->sh.t, &h->sh.n};
    const vec3 from[3] = {f->s, f->t, f->n};
    for (int k = 0; k < 3; k++) /* Rodrigues: v c + (a x v) s + a (a . v) (1 - c) */
        *axes[k] = vadd(vadd(vscale(from[k], c), vscale(vcross(a, from[k]), sn)),
                        vscale(a, vdot(a, from[k]) * (1.f - c)));
}

/* axis 0-2: dp_du's components, 3-5: dp_dv's, each scaled to its length. */
static void move_tangent(surface_hit *h, const surface_hit *base, int axis, float t)
{
    *h = *base;
    vec3 *d = axis < 3 ? &h->dp_du : &h->dp_dv;
    float len = maxf(vlen(*d), 1e-6f) * t;
    int j = axis % 3;
    *d = vadd(*d, j == 0 ? v3(len, 0.f, 0.f) : j == 1 ? v3(0.f, len, 0.f) : v3(0.f, 0.f, len));
}

void bsdf_eval_grad_numeric(const bsdf *b, const surface_hit *hit, vec3 wi, vec3 wo, int delta, vec3 adj,
                            unsigned want, bsdf_value_grad *g)
{
    memset(g, 0, sizeof *g);
    numeric_grad n = {b, hit, wi, wo, adj, delta};
    g->wi = sphere_gradient(&n, 0, wi);
    if (!delta)
        g->wo = sphere_gradient(&n, 1, wo);
    if (want & BSDF_GRAD_UV)
        g->at.uv = (vec2){hit_difference(&n, move_uv, 0, GRAD_STEP_UV), hit_difference(&n, move_uv, 1, GRAD_STEP_UV)};
    /* only mesh attributes read barycentrics: a hit without any reads none */
    if ((want & BSDF_GRAD_BARY) && hit->shape && hit->shape->attribute_count)
        g->at.bary = (vec2){hit_difference(&n, move_bary, 0, GRAD_STEP_BARY),
                            hit_difference(&n, move_bary, 1, GRAD_STEP_BARY)};
    if (want & BSDF_GRAD_POSITION) {
        float h = GRAD_STEP_POSITION * (1.f + maxf(fabsf(hit->p.x), maxf(fabsf(hit->p.y), fabsf(hit->p.z))));
        g->at.p = v3(hit_difference(&n, move_position, 0, h), hit_difference(&n, move_position, 1, h),
                     hit_difference(&n, move_position, 2, h));
    }
    if ((want & BSDF_GRAD_FRAME) && reads_hit_frame(b)) {
        /* A rotation w of the frame changes the value by w . tau, tau =
         * sum_k tau_k axis_k; gradients with respect to the axes that pair
         * with every rotation so: s x g_s + t x g_t + n x g_n = tau. */
        const frame *f = &hit->sh;
        float tau[3];
        for (int k = 0; k < 3; k++)
            tau[k] = hit_difference(&n, move_frame, k, GRAD_STEP_FRAME);
        g->sh_s = vadd(vscale(f->n, -tau[1]), vscale(f->t, tau[2]));
        g->sh_t = vscale(f->n, tau[0]);
        g->sh_n = v3s(0.f);
        float d[6];
        for (int k = 0; k < 6; k++)
            d[k] = hit_difference(&n, move_tangent, k, GRAD_STEP_FRAME) / maxf(k < 3 ? vlen(hit->dp_du)
                                                                                   : vlen(hit->dp_dv), 1e-6f);
        g->dp_du = v3(d[0], d[1], d[2]);
        g->dp_dv = v3(d[3], d[4], d[5]);
    }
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

/* The value (a pass-through coefficient of 1) depends on nothing. */
static void null_eval_grad(const bsdf *b, const surface_hit *hit, vec3 wi, vec3 wo, int delta, vec3 adj,
                           unsigned want, bsdf_value_grad *g)
{
    (void)b, (void)hit, (void)wi, (void)wo, (void)delta, (void)adj, (void)want, (void)g;
}

const bsdf_ops bsdf_null_ops = {"null", null_eval, null_pdf, null_sample, NULL, null_backward,
                                null_wants_grad, null_pdf_delta, null_null_transmission, null_eval_grad};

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

/* The side's gradient, mirrored back with its query. */
static void twosided_eval_grad(const bsdf *b, const surface_hit *hit, vec3 wi, vec3 wo, int delta, vec3 adj,
                               unsigned want, bsdf_value_grad *g)
{
    int mirrored = wi.z < 0.f;
    const bsdf *side = twosided_side(b, &wi, &wo);
    bsdf_eval_grad(side, hit, wi, wo, delta, adj, want, g);
    if (mirrored)
        g->wi.z = -g->wi.z, g->wo.z = -g->wo.z;
}

const bsdf_ops bsdf_twosided_ops = {"twosided", twosided_eval, twosided_pdf, twosided_sample, twosided_eval_delta,
                                    twosided_backward, twosided_wants_grad, twosided_pdf_delta, NULL,
                                    twosided_eval_grad};

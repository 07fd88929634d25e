/* Mitsuba's `principled` and `principledthin`: the Disney BSDF (Burley 2012,
 * "Physically-based shading at Disney"; Burley 2015, "Extending the Disney
 * BRDF to a BSDF with integrated subsurface scattering") as Mitsuba 3
 * implements it (src/bsdfs/principled.cpp, principledthin.cpp,
 * principledhelpers.h): its lobes, its Fresnel blends, its lobe sampling
 * probabilities and rates, lobe by lobe.
 *
 * principled: a diffuse lobe with retro-reflection and Hanrahan-Krueger-like
 * flattening, sheen, a GGX specular reflection whose Fresnel term blends the
 * dielectric one with Schlick terms for metallic and tinted specular, a GGX
 * transmission through a dielectric of IOR eta (or `specular`), and a GTR1
 * clearcoat. principledthin: the same on a surface of no thickness, with a
 * roughness scaled by the IOR for transmission (Burley 2015, fig. 15) and a
 * Lambertian transmission lobe (diff_trans).
 *
 * Mitsuba switches lobes off when their parameter is absent; each such lobe
 * is linear in its parameter (or reduces to the full lobe at 0), so here
 * every lobe is always evaluated, which gives the same values and makes the
 * derivative at a parameter of 0 the one-sided one. Where Mitsuba's scalar
 * and vectorised builds differ (sheen when the diffuse lobe has weight 0),
 * this follows the vectorised ones, which are the differentiable ones.
 *
 * One evaluation routine per model computes the value and, on request, its
 * partial derivatives with respect to every parameter (principled_grad), so
 * that eval and backward cannot drift apart. */
#include <math.h>
#include <string.h>

#include "core/sampling.h"
#include "bsdf_impl.h"
#include "fresnel.h"
#include "microfacet.h"

/* The parameters a lookup gives at a hit. */
typedef struct principled_in {
    vec3 c;                         /* base_color */
    float r, a, m, st, stint, sh, sht, cc, ccg, fl;
    float dt;                       /* thin: diff_trans / 2 */
    float eta;
    int has_spec_trans;
} principled_in;

enum {
    P_ROUGHNESS, P_ANISOTROPIC, P_METALLIC, P_SPEC_TRANS, P_SPEC_TINT, P_SHEEN, P_SHEEN_TINT, P_CLEARCOAT,
    P_CLEARCOAT_GLOSS, P_FLATNESS, P_DIFF_TRANS, P_COUNT
};

/* d value / d parameter: d[P] per channel for the scalars (P_DIFF_TRANS with
 * respect to diff_trans itself, not its half), dc[j] = d value / d c_j. */
typedef struct principled_grad {
    vec3 d[P_COUNT];
    vec3 dc[3];
} principled_grad;

static float eval_or(const texture *t, const surface_hit *hit, float def)
{
    return t ? texture_eval1(t, hit) : def;
}

static void principled_inputs(const bsdf *b, const surface_hit *hit, principled_in *in)
{
    const struct principled_params *p = &b->principled;
    int thin = b->type == BSDF_PRINCIPLEDTHIN;
    in->c = texture_eval(p->base_color, hit);
    in->r = texture_eval1(p->roughness, hit);
    in->a = texture_eval1(p->anisotropic, hit);
    in->st = texture_eval1(p->spec_trans, hit);
    in->stint = texture_eval1(p->spec_tint, hit);
    in->sh = texture_eval1(p->sheen, hit);
    in->sht = texture_eval1(p->sheen_tint, hit);
    in->fl = texture_eval1(p->flatness, hit);
    in->m = eval_or(p->metallic, hit, 0.f);
    in->cc = eval_or(p->clearcoat, hit, 0.f);
    in->ccg = eval_or(p->clearcoat_gloss, hit, 0.f);
    in->dt = thin ? 0.5f * texture_eval1(p->diff_trans, hit) : 0.f;
    in->has_spec_trans = p->spec_trans_given || in->st > 0.f;
    if (thin) {
        in->eta = texture_eval1(p->eta, hit);
    } else if (p->specular) {
        /* Mitsuba: eta from `specular` (Burley's F0 = 0.08 specular), which
         * may not be 0 when light is transmitted (eta 1). */
        float s = texture_eval1(p->specular, hit);
        if (p->spec_trans_given && s == 0.f)
            s = 1e-3f;
        in->eta = 2.f / (1.f - sqrtf(0.08f * s)) - 1.f;
    } else {
        in->eta = texture_eval1(p->eta, hit);
        if (p->spec_trans_given && in->eta == 1.f)
            in->eta = 1.001f;
    }
}

/* --------------------------------------------------------------- helpers */

static float schlick_weight(float cos_i)
{
    float m = clampf(1.f - cos_i, 0.f, 1.f);
    return m * m * m * m * m;
}

/* Mitsuba's calc_schlick: R0 + (1 - R0) w, with w = schlick_weight of the
 * cosine on the optically thinner side. It is linear in R0; *w_out is w. */
static float schlick_w(float cos_i, float eta)
{
    int outside = cos_i >= 0.f;
    float eta_it = outside ? eta : 1.f / eta, eta_ti = 1.f / eta_it;
    float cos_t2 = 1.f - (1.f - cos_i * cos_i) * eta_ti * eta_ti;
    return eta_it > 1.f ? schlick_weight(fabsf(cos_i)) : schlick_weight(safe_sqrtf(cos_t2));
}

static float schlick_r0(float eta) { return sqrf((eta - 1.f) / (eta + 1.f)); }

/* Mitsuba's mac_mic_compatibility: wi (and wo) on the outer side of the
 * microfacet m oriented like the macro surface on wi's side (wo on the
 * inner side for transmission). */
static int compatible(vec3 m, vec3 wi, vec3 wo, float cos_i, int reflection)
{
    if (cos_i < 0.f)
        m = vneg(m);
    return vdot(wi, m) > 0.f && (reflection ? vdot(wo, m) > 0.f : vdot(wo, m) < 0.f);
}

/* c / luminance(c) (1 for black), and its Jacobian d tint_i / d c_j. */
static vec3 color_tint(vec3 c, float jac[3][3])
{
    float lum = vlum(c);
    static const float L[3] = {0.212671f, 0.715160f, 0.072169f};
    if (!(lum > 0.f)) {
        if (jac)
            memset(jac, 0, 9 * sizeof(float));
        return v3s(1.f);
    }
    vec3 t = vscale(c, 1.f / lum);
    if (jac)
        for (int i = 0; i < 3; i++)
            for (int j = 0; j < 3; j++)
                jac[i][j] = ((i == j ? 1.f : 0.f) - vcomp(t, i) * L[j]) / lum;
    return t;
}

/* Adds s * jac (the Jacobian of a colour term with respect to c) into g->dc. */
static void add_color_jacobian(principled_grad *g, const float jac[3][3], vec3 s)
{
    for (int j = 0; j < 3; j++)
        g->dc[j] = vadd(g->dc[j], v3(s.x * jac[0][j], s.y * jac[1][j], s.z * jac[2][j]));
}

/* Adds v (per channel) times a diagonal colour factor's derivative dc. */
static void add_color_diag(principled_grad *g, vec3 dvalue_dc)
{
    g->dc[0].x += dvalue_dc.x;
    g->dc[1].y += dvalue_dc.y;
    g->dc[2].z += dvalue_dc.z;
}

/* The GGX roughness of Mitsuba's calc_dist_params: alpha = roughness^2
 * stretched by sqrt(1 - 0.9 anisotropic), at least 0.001; and its
 * derivatives (0 where the floor acts). */
typedef struct principled_alpha {
    microfacet d;
    float dau_dr, dav_dr, dau_da, dav_da;
} principled_alpha;

static principled_alpha principled_dist(float r, float a)
{
    principled_alpha p;
    float r2 = r * r, aspect = sqrtf(1.f - 0.9f * a);
    float au = r2 / aspect, av = r2 * aspect;
    p.d = (microfacet){MICROFACET_GGX, maxf(0.001f, au), maxf(0.001f, av), 1};
    int fu = au > 0.001f, fv = av > 0.001f;
    p.dau_dr = fu ? 2.f * r / aspect : 0.f;
    p.dav_dr = fv ? 2.f * r * aspect : 0.f;
    p.dau_da = fu ? r2 * 0.45f / (aspect * aspect * aspect) : 0.f;
    p.dav_da = fv ? -r2 * 0.45f / aspect : 0.f;
    return p;
}

/* K = D(m) G1(wi) G1(wo) and d K / d (roughness, anisotropic), the
 * roughness given to principled_dist being r_scale * r. */
static float ggx_term(const principled_alpha *p, vec3 wi, vec3 wo, vec3 m, float r_scale, float *dk_dr, float *dk_da)
{
    float D = microfacet_D(&p->d, m);
    float K = D * microfacet_G1(&p->d, wi, m) * microfacet_G1(&p->d, wo, m);
    if (dk_dr) {
        *dk_dr = *dk_da = 0.f;
        if (K > 0.f) {
            float u[3], v[3];
            microfacet_dlogD(&p->d, m, &u[0], &v[0]);
            microfacet_dlogG1(&p->d, wi, m, &u[1], &v[1]);
            microfacet_dlogG1(&p->d, wo, m, &u[2], &v[2]);
            float du = K * (u[0] + u[1] + u[2]), dv = K * (v[0] + v[1] + v[2]);
            *dk_dr = r_scale * (du * p->dau_dr + dv * p->dav_dr);
            *dk_da = du * p->dau_da + dv * p->dav_da;
        }
    }
    return K;
}

/* GTR1 (Burley 2012, appendix B), the clearcoat's distribution:
 * D = (a^2 - 1) / (pi log(a^2) (1 + (a^2 - 1) cos^2)), with *dlog_da its
 * logarithmic derivative. */
static float gtr1_D(float alpha, vec3 m, float *dlog_da)
{
    float A = alpha * alpha, c2 = m.z * m.z;
    float den = 1.f + (A - 1.f) * c2;
    float D = (A - 1.f) / (PI_F * logf(A) * den);
    if (!(D * m.z > 1e-20f)) {
        if (dlog_da)
            *dlog_da = 0.f;
        return 0.f;
    }
    if (dlog_da)
        *dlog_da = 2.f * alpha * (1.f / (A - 1.f) - 1.f / (A * logf(A)) - c2 / den);
    return D;
}

static float gtr1_pdf(float alpha, vec3 m) { return m.z < 0.f ? 0.f : m.z * gtr1_D(alpha, m, NULL); }

static vec3 gtr1_sample(float alpha, vec2 u)
{
    float phi = 2.f * PI_F * u.x, A = alpha * alpha;
    float cos2 = (1.f - powf(A, 1.f - u.y)) / (1.f - A);
    float sin_t = sqrtf(maxf(0.f, 1.f - cos2)), cos_t = sqrtf(maxf(0.f, cos2));
    return v3(cosf(phi) * sin_t, sinf(phi) * sin_t, cos_t);
}

/* Mitsuba's smith_ggx1 for the clearcoat (a fixed roughness of 0.25). */
static float smith_ggx1(vec3 v, vec3 m, float alpha)
{
    if (vdot(v, m) * v.z <= 0.f)
        return 0.f;
    if (v.z == 1.f)
        return 1.f;
    float c2 = v.z * v.z, tan2 = (1.f - c2) / c2;
    return 2.f / (1.f + sqrtf(1.f + alpha * alpha * tan2));
}

static float clearcoat_alpha(float gloss) { return 0.1f + (0.001f - 0.1f) * gloss; }

/* The diffuse lobe's shape: lerp(f_diff + f_retro, f_ss, flatness) with
 * Burley's retro-reflection and fake subsurface, and its derivatives with
 * respect to roughness and flatness. */
static float disney_diffuse(float r, float fl, float cos_i, float cos_o, float cos_d, float *dr, float *dfl)
{
    float Fo = schlick_weight(fabsf(cos_o)), Fi = schlick_weight(fabsf(cos_i));
    float f_diff = (1.f - 0.5f * Fi) * (1.f - 0.5f * Fo);
    float Rr = 2.f * r * cos_d * cos_d;
    float f_retro = Rr * (Fo + Fi + Fo * Fi * (Rr - 1.f));
    float f90 = 0.5f * Rr;
    float li = 1.f + (f90 - 1.f) * Fi, lo = 1.f + (f90 - 1.f) * Fo;
    float k = 1.f / (fabsf(cos_o) + fabsf(cos_i)) - 0.5f;
    float f_ss = 1.25f * (li * lo * k + 0.5f);
    if (dr) {
        float dretro_dRr = Fo + Fi + Fo * Fi * (2.f * Rr - 1.f);
        float dss_dRr = 1.25f * k * 0.5f * (Fi * lo + Fo * li);
        *dr = ((1.f - fl) * dretro_dRr + fl * dss_dRr) * 2.f * cos_d * cos_d;
        *dfl = f_ss - (f_diff + f_retro);
    }
    return (1.f - fl) * (f_diff + f_retro) + fl * f_ss;
}

/* Sheen: sheen Fd lerp(1, tint, sheen_tint) |cos_o| times an outer weight;
 * adds its derivatives for sheen, sheen_tint, base_color (and returns the
 * value so the caller can differentiate the outer weight). */
static vec3 sheen_lobe(const principled_in *in, float weight, float cos_d, float cos_o, principled_grad *g)
{
    float jac[3][3];
    vec3 tint = color_tint(in->c, g ? jac : NULL);
    vec3 c_sheen = vadd(v3s(1.f - in->sht), vscale(tint, in->sht));
    float base = schlick_weight(fabsf(cos_d)) * fabsf(cos_o) * weight;
    if (g) {
        g->d[P_SHEEN] = vadd(g->d[P_SHEEN], vscale(c_sheen, base));
        g->d[P_SHEEN_TINT] = vadd(g->d[P_SHEEN_TINT], vscale(vsub(tint, v3s(1.f)), in->sh * base));
        add_color_jacobian(g, jac, v3s(in->sh * base * in->sht));
    }
    return vscale(c_sheen, in->sh * base);
}

/* ------------------------------------------------------------- principled */

/* f |cos_o| of the principled BSDF (Mitsuba's Principled::eval), with its
 * derivatives when g != NULL. */
static vec3 principled_value(const principled_in *in, vec3 wi, vec3 wo, principled_grad *g)
{
    float ci = wi.z, co = wo.z;
    if (ci == 0.f)
        return v3s(0.f);
    float brdf = (1.f - in->m) * (1.f - in->st), bsdf_w = (1.f - in->m) * in->st;
    int reflect = ci * co > 0.f, refract = ci * co < 0.f, front = ci > 0.f;
    float eta_path = front ? in->eta : 1.f / in->eta;
    principled_alpha pa = principled_dist(in->r, in->a);
    vec3 wh = vnormalize(vadd(wi, vscale(wo, reflect ? 1.f : eta_path)));
    if (wh.z < 0.f)
        wh = vneg(wh);
    float cos_t, eta_it, eta_ti, cos_ih = vdot(wi, wh);
    float Fd = fresnel_dielectric(cos_ih, in->eta, &cos_t, &eta_it, &eta_ti);
    int refl_ok = reflect && compatible(wh, wi, wo, ci, 1), refr_ok = refract && compatible(wh, wi, wo, ci, 0);
    vec3 value = v3s(0.f);
    float dk_dr, dk_da;
    float *pdr = g ? &dk_dr : NULL, *pda = g ? &dk_da : NULL;

    /* Specular reflection: F_principled D G / (4 |cos_i|). */
    if (refl_ok && Fd > 0.f) {
        float K = ggx_term(&pa, wi, wo, wh, 1.f, pdr, pda) / (4.f * fabsf(ci));
        vec3 F;
        if (front) {
            float jac[3][3];
            vec3 tint = color_tint(in->c, g ? jac : NULL);
            float w = schlick_w(cos_ih, in->eta), R0 = schlick_r0(cos_ih >= 0.f ? in->eta : 1.f / in->eta);
            vec3 S_metal = vadd(v3s(w), vscale(in->c, 1.f - w));
            vec3 S_tint = vadd(v3s(w), vscale(tint, R0 * (1.f - w)));
            F = vadd(vadd(v3s((1.f - in->m) * (1.f - in->stint) * Fd), vscale(S_metal, in->m)),
                     vscale(S_tint, (1.f - in->m) * in->stint));
            if (g) {
                vec3 dF_dm = vsub(vsub(S_metal, v3s((1.f - in->stint) * Fd)), vscale(S_tint, in->stint));
                vec3 dF_dstint = vscale(vsub(S_tint, v3s(Fd)), 1.f - in->m);
                g->d[P_METALLIC] = vadd(g->d[P_METALLIC], vscale(dF_dm, K));
                g->d[P_SPEC_TINT] = vadd(g->d[P_SPEC_TINT], vscale(dF_dstint, K));
                add_color_diag(g, v3s(K * in->m * (1.f - w)));
                add_color_jacobian(g, jac, v3s(K * (1.f - in->m) * in->stint * R0 * (1.f - w)));
            }
        } else {
            /* From inside only the dielectric interface reflects. */
            F = v3s(bsdf_w * Fd);
            if (g) {
                g->d[P_METALLIC] = vadd(g->d[P_METALLIC], v3s(-in->st * Fd * K));
                g->d[P_SPEC_TRANS] = vadd(g->d[P_SPEC_TRANS], v3s((1.f - in->m) * Fd * K));
            }
        }
        value = vadd(value, vscale(F, K));
        if (g && K > 0.f) {
            float s = 1.f / (4.f * fabsf(ci));
            g->d[P_ROUGHNESS] = vadd(g->d[P_ROUGHNESS], vscale(F, dk_dr * s));
            g->d[P_ANISOTROPIC] = vadd(g->d[P_ANISOTROPIC], vscale(F, dk_da * s));
        }
    }

    /* Specular transmission (radiance mode: the eta_path^2 factors cancel):
     * sqrt(c) bsdf (1 - F) |D G (wi.h) (wo.h) / (cos_i (wi.h + eta wo.h)^2)|. */
    if (in->has_spec_trans && refr_ok && Fd < 1.f) {
        float cos_oh = vdot(wo, wh);
        float jac = fabsf(cos_ih * cos_oh / (ci * sqrf(cos_ih + eta_path * cos_oh)));
        float K = ggx_term(&pa, wi, wo, wh, 1.f, pdr, pda) * jac;
        vec3 sc = v3(sqrtf(in->c.x), sqrtf(in->c.y), sqrtf(in->c.z));
        float k = (1.f - Fd) * K;
        value = vadd(value, vscale(sc, bsdf_w * k));
        if (g) {
            g->d[P_METALLIC] = vadd(g->d[P_METALLIC], vscale(sc, -in->st * k));
            g->d[P_SPEC_TRANS] = vadd(g->d[P_SPEC_TRANS], vscale(sc, (1.f - in->m) * k));
            float h = 0.5f * bsdf_w * k; /* d sqrt(c) / dc = 1 / (2 sqrt(c)) */
            add_color_diag(g,
                           v3(sc.x > 0.f ? h / sc.x : 0.f, sc.y > 0.f ? h / sc.y : 0.f, sc.z > 0.f ? h / sc.z : 0.f));
            g->d[P_ROUGHNESS] = vadd(g->d[P_ROUGHNESS], vscale(sc, bsdf_w * (1.f - Fd) * dk_dr * jac));
            g->d[P_ANISOTROPIC] = vadd(g->d[P_ANISOTROPIC], vscale(sc, bsdf_w * (1.f - Fd) * dk_da * jac));
        }
    }

    /* Clearcoat: clearcoat / 4 F_schlick(0.04) D_GTR1 G_ggx(0.25) |cos_o|. */
    if (front && refl_ok) {
        float dlog;
        float Dcc = gtr1_D(clearcoat_alpha(in->ccg), wh, g ? &dlog : NULL);
        float w = schlick_w(cos_ih, in->eta);
        float base = 0.25f * (0.04f + 0.96f * w) * Dcc * smith_ggx1(wi, wh, 0.25f) * smith_ggx1(wo, wh, 0.25f) *
                     fabsf(co);
        value = vadd(value, v3s(in->cc * base));
        if (g) {
            g->d[P_CLEARCOAT] = vadd(g->d[P_CLEARCOAT], v3s(base));
            g->d[P_CLEARCOAT_GLOSS] = vadd(g->d[P_CLEARCOAT_GLOSS], v3s(in->cc * base * dlog * (0.001f - 0.1f)));
        }
    }

    /* Diffuse with retro-reflection and flattening, and sheen. */
    if (reflect && front) {
        float cos_d = vdot(wh, wo), dphi_dr, dphi_dfl;
        float phi = disney_diffuse(in->r, in->fl, ci, co, cos_d, g ? &dphi_dr : NULL, g ? &dphi_dfl : NULL);
        float base = fabsf(co) * INV_PI_F * phi;
        vec3 diff = vscale(in->c, brdf * base);
        value = vadd(value, diff);
        if (g) {
            vec3 cb = vscale(in->c, base);
            g->d[P_METALLIC] = vadd(g->d[P_METALLIC], vscale(cb, -(1.f - in->st)));
            g->d[P_SPEC_TRANS] = vadd(g->d[P_SPEC_TRANS], vscale(cb, -(1.f - in->m)));
            add_color_diag(g, v3s(brdf * base));
            g->d[P_ROUGHNESS] = vadd(g->d[P_ROUGHNESS], vscale(in->c, brdf * fabsf(co) * INV_PI_F * dphi_dr));
            g->d[P_FLATNESS] = vadd(g->d[P_FLATNESS], vscale(in->c, brdf * fabsf(co) * INV_PI_F * dphi_dfl));
        }
        vec3 sheen = sheen_lobe(in, 1.f - in->m, cos_d, co, g);
        value = vadd(value, sheen);
        if (g && in->m < 1.f)
            g->d[P_METALLIC] = vsub(g->d[P_METALLIC], vscale(sheen, 1.f / (1.f - in->m)));
    }
    return value;
}

/* Lobe selection probabilities (Mitsuba's, normalised): diffuse, clearcoat,
 * specular transmission, specular reflection; F the dielectric Fresnel at
 * the microfacet normal. */
static void principled_probs(const bsdf *b, const principled_in *in, int front, float F, float p[4])
{
    const struct principled_params *q = &b->principled;
    float bsdf_w = (1.f - in->m) * in->st, brdf = (1.f - in->m) * (1.f - in->st);
    p[3] = front ? q->srate_spec_refl * (1.f - bsdf_w * (1.f - F)) : F;
    p[2] = in->has_spec_trans ? (front ? q->srate_spec_refl * bsdf_w * (1.f - F) : 1.f - F) : 0.f;
    p[1] = front ? 0.25f * in->cc * q->srate_clearcoat : 0.f;
    p[0] = front ? brdf * q->srate_diff_refl : 0.f;
    float total = p[0] + p[1] + p[2] + p[3];
    for (int k = 0; k < 4; k++)
        p[k] = total > 0.f ? p[k] / total : 0.f;
}

static float principled_pdf_in(const bsdf *b, const principled_in *in, vec3 wi, vec3 wo)
{
    float ci = wi.z, co = wo.z;
    if (ci == 0.f)
        return 0.f;
    int front = ci > 0.f, reflect = ci * co > 0.f, refract = ci * co < 0.f;
    float eta_path = front ? in->eta : 1.f / in->eta;
    vec3 wh = vnormalize(vadd(wi, vscale(wo, reflect ? 1.f : eta_path)));
    if (wh.z < 0.f)
        wh = vneg(wh);
    principled_alpha pa = principled_dist(in->r, in->a);
    float cos_t, eta_it, eta_ti;
    float F = fresnel_dielectric(vdot(wi, wh), in->eta, &cos_t, &eta_it, &eta_ti);
    float p[4];
    principled_probs(b, in, front, F, p);
    float cos_ih = vdot(wi, wh), cos_oh = vdot(wo, wh);
    /* d omega_h / d omega_o (Walter et al. 2007, eqs. 14 and 16) */
    float dwh_dwo = reflect || !in->has_spec_trans
                        ? fabsf(1.f / (4.f * cos_oh))
                        : fabsf(eta_path * eta_path * cos_oh / sqrf(cos_ih + eta_path * cos_oh));
    vec3 wi_up = front ? wi : vneg(wi);
    float pdf = 0.f;
    if (reflect && compatible(wh, wi, wo, ci, 1)) {
        pdf += p[3] * microfacet_pdf(&pa.d, wi_up, wh) * dwh_dwo;
        pdf += p[1] * gtr1_pdf(clearcoat_alpha(in->ccg), wh) * dwh_dwo;
    }
    if (reflect)
        pdf += p[0] * wo.z * INV_PI_F;
    if (in->has_spec_trans && refract && compatible(wh, wi, wo, ci, 0))
        pdf += p[2] * microfacet_pdf(&pa.d, wi_up, wh) * dwh_dwo;
    return pdf;
}

static vec3 principled_eval(const bsdf *b, const surface_hit *hit, vec3 wi, vec3 wo)
{
    principled_in in;
    principled_inputs(b, hit, &in);
    return principled_value(&in, wi, wo, NULL);
}

static float principled_pdf(const bsdf *b, const surface_hit *hit, vec3 wi, vec3 wo)
{
    principled_in in;
    principled_inputs(b, hit, &in);
    return principled_pdf_in(b, &in, wi, wo);
}

/* Mitsuba's Principled::sample: a visible GGX normal for the specular
 * lobes, the lobe chosen with principled_probs at that normal, then
 * weight = eval / pdf. */
static int principled_sample(const bsdf *b, const surface_hit *hit, vec3 wi, float u1, vec2 u2, bsdf_sample *out)
{
    float ci = wi.z;
    if (ci == 0.f)
        return 0;
    principled_in in;
    principled_inputs(b, hit, &in);
    int front = ci > 0.f;
    float bsdf_w = (1.f - in.m) * in.st;
    if (!front && !(bsdf_w > 0.f))
        return 0;
    principled_alpha pa = principled_dist(in.r, in.a);
    vec3 m = microfacet_sample(&pa.d, front ? wi : vneg(wi), u2);
    float cos_t, eta_it, eta_ti;
    float F = fresnel_dielectric(vdot(wi, m), in.eta, &cos_t, &eta_it, &eta_ti);
    float p[4];
    principled_probs(b, &in, front, F, p);
    vec3 wo;
    out->eta = 1.f;
    if (u1 < p[0]) {
        wo = warp_cosine_hemisphere(u2);
        if (!(ci * wo.z > 0.f))
            return 0;
    } else if (u1 < p[0] + p[1]) {
        vec3 mc = gtr1_sample(clearcoat_alpha(in.ccg), u2);
        wo = reflect_about(wi, mc);
        if (!(ci * wo.z > 0.f) || !compatible(mc, wi, wo, ci, 1))
            return 0;
    } else if (u1 < p[0] + p[1] + p[2]) {
        wo = refract_about(wi, m, cos_t, eta_ti);
        if (!(ci * wo.z < 0.f) || !compatible(m, wi, wo, ci, 0))
            return 0;
        out->eta = eta_it;
    } else {
        wo = reflect_about(wi, m);
        if (!(ci * wo.z > 0.f) || !compatible(m, wi, wo, ci, 1))
            return 0;
    }
    float pdf = principled_pdf_in(b, &in, wi, wo);
    if (!(pdf > 0.f))
        return 0;
    out->wo = wo;
    out->pdf = pdf;
    out->weight = vscale(principled_value(&in, wi, wo, NULL), 1.f / pdf);
    return 1;
}

/* Scatters <adj, d value / d theta> into every textured parameter. */
static void principled_scatter(const bsdf *b, const surface_hit *hit, const principled_grad *g, vec3 adj,
                               uint64_t *nonfinite)
{
    const struct principled_params *p = &b->principled;
    const texture *tex[P_COUNT] = {p->roughness, p->anisotropic, p->metallic, p->spec_trans, p->spec_tint, p->sheen,
                                   p->sheen_tint, p->clearcoat, p->clearcoat_gloss, p->flatness, p->diff_trans};
    for (int k = 0; k < P_COUNT; k++)
        if (texture_wants_grad(tex[k]))
            texture_backward(tex[k], hit, v3s(vdot(adj, g->d[k])), nonfinite);
    if (texture_wants_grad(p->base_color))
        texture_backward(p->base_color, hit, v3(vdot(adj, g->dc[0]), vdot(adj, g->dc[1]), vdot(adj, g->dc[2])),
                         nonfinite);
}

static void principled_backward(const bsdf *b, const surface_hit *hit, vec3 wi, vec3 wo, int delta, vec3 adj,
                                uint64_t *nonfinite)
{
    if (delta)
        return;
    principled_in in;
    principled_inputs(b, hit, &in);
    principled_grad g;
    memset(&g, 0, sizeof g);
    principled_value(&in, wi, wo, &g);
    principled_scatter(b, hit, &g, adj, nonfinite);
}

static int principled_wants_grad(const bsdf *b)
{
    const struct principled_params *p = &b->principled;
    return texture_wants_grad(p->base_color) || texture_wants_grad(p->roughness) ||
           texture_wants_grad(p->anisotropic) || texture_wants_grad(p->metallic) ||
           texture_wants_grad(p->spec_trans) || texture_wants_grad(p->spec_tint) || texture_wants_grad(p->sheen) ||
           texture_wants_grad(p->sheen_tint) || texture_wants_grad(p->clearcoat) ||
           texture_wants_grad(p->clearcoat_gloss) || texture_wants_grad(p->flatness) ||
           texture_wants_grad(p->diff_trans);
}

const bsdf_ops bsdf_principled_ops = {"principled", principled_eval,     principled_pdf,       principled_sample,
                                      NULL,         principled_backward, principled_wants_grad,
                                      NULL,         NULL, NULL};

/* --------------------------------------------------------- principledthin */

/* f |cos_o| of the thin principled BSDF (Mitsuba's PrincipledThin::eval): it
 * is symmetric, so wi is turned to the front first. */
static vec3 thin_value(const principled_in *in, vec3 wi, vec3 wo, principled_grad *g)
{
    if (wi.z == 0.f)
        return v3s(0.f);
    if (wi.z < 0.f) {
        wi = vneg(wi);
        wo = vneg(wo);
    }
    float ci = wi.z, co = wo.z;
    int reflect = co > 0.f, refract = co < 0.f;
    vec3 wo_r = v3(wo.x, wo.y, fabsf(wo.z));
    vec3 wh = vnormalize(vadd(wi, wo_r));
    vec3 value = v3s(0.f);
    float cos_t, eta_it, eta_ti;
    float Fd = fresnel_dielectric(vdot(wi, wh), in->eta, &cos_t, &eta_it, &eta_ti);
    float dk_dr, dk_da;
    float *pdr = g ? &dk_dr : NULL, *pda = g ? &dk_da : NULL;

    /* Specular reflection: spec_trans F_thin D G / (4 cos_i), F_thin the
     * dielectric Fresnel blended towards a tinted Schlick term. */
    if (reflect && compatible(wh, wi, wo, wi.z, 1)) {
        principled_alpha pa = principled_dist(in->r, in->a);
        float K = ggx_term(&pa, wi, wo, wh, 1.f, pdr, pda) / (4.f * ci);
        float jac[3][3];
        vec3 tint = color_tint(in->c, g ? jac : NULL);
        float w = schlick_w(vdot(wi, wh), in->eta), R0 = schlick_r0(in->eta);
        vec3 S = vadd(v3s(w), vscale(tint, R0 * (1.f - w)));
        vec3 F = vadd(v3s((1.f - in->stint) * Fd), vscale(S, in->stint));
        value = vadd(value, vscale(F, in->st * K));
        if (g) {
            g->d[P_SPEC_TRANS] = vadd(g->d[P_SPEC_TRANS], vscale(F, K));
            g->d[P_SPEC_TINT] = vadd(g->d[P_SPEC_TINT], vscale(vsub(S, v3s(Fd)), in->st * K));
            add_color_jacobian(g, jac, v3s(in->st * K * in->stint * R0 * (1.f - w)));
            float s = in->st / (4.f * ci);
            g->d[P_ROUGHNESS] = vadd(g->d[P_ROUGHNESS], vscale(F, dk_dr * s));
            g->d[P_ANISOTROPIC] = vadd(g->d[P_ANISOTROPIC], vscale(F, dk_da * s));
        }
    }

    /* Specular transmission: spec_trans c (1 - F) D G / (4 cos_i) with the
     * roughness scaled by (0.65 eta - 0.35) (Burley 2015, fig. 15). */
    if (refract && compatible(wh, wi, wo, wi.z, 0)) {
        float scale = 0.65f * in->eta - 0.35f;
        principled_alpha pa = principled_dist(scale * in->r, in->a);
        float K = ggx_term(&pa, wi, wo, wh, scale, pdr, pda) / (4.f * ci);
        float k = (1.f - Fd) * K;
        value = vadd(value, vscale(in->c, in->st * k));
        if (g) {
            g->d[P_SPEC_TRANS] = vadd(g->d[P_SPEC_TRANS], vscale(in->c, k));
            add_color_diag(g, v3s(in->st * k));
            float s = in->st * (1.f - Fd) / (4.f * ci);
            g->d[P_ROUGHNESS] = vadd(g->d[P_ROUGHNESS], vscale(in->c, dk_dr * s));
            g->d[P_ANISOTROPIC] = vadd(g->d[P_ANISOTROPIC], vscale(in->c, dk_da * s));
        }
    }

    /* Diffuse reflection and sheen, weighted (1 - spec_trans) (1 - dt). */
    if (reflect) {
        float cos_d = vdot(wh, wo), dphi_dr, dphi_dfl;
        float phi = disney_diffuse(in->r, in->fl, ci, co, cos_d, g ? &dphi_dr : NULL, g ? &dphi_dfl : NULL);
        float outer = (1.f - in->st) * (1.f - in->dt);
        float base = co * INV_PI_F * phi;
        vec3 sheen = sheen_lobe(in, outer, cos_d, co, g);
        vec3 lobe = vadd(vscale(in->c, outer * base), sheen); /* both carry the outer weight */
        value = vadd(value, lobe);
        if (g) {
            add_color_diag(g, v3s(outer * base));
            g->d[P_ROUGHNESS] = vadd(g->d[P_ROUGHNESS], vscale(in->c, outer * co * INV_PI_F * dphi_dr));
            g->d[P_FLATNESS] = vadd(g->d[P_FLATNESS], vscale(in->c, outer * co * INV_PI_F * dphi_dfl));
            if (in->st < 1.f)
                g->d[P_SPEC_TRANS] = vsub(g->d[P_SPEC_TRANS], vscale(lobe, 1.f / (1.f - in->st)));
            if (in->dt < 1.f) /* d / d diff_trans = d / d dt / 2 */
                g->d[P_DIFF_TRANS] = vsub(g->d[P_DIFF_TRANS], vscale(lobe, 0.5f / (1.f - in->dt)));
        }
    }

    /* Lambertian transmission: (1 - spec_trans) dt c / pi |cos_o|. */
    if (refract) {
        float base = fabsf(co) * INV_PI_F;
        value = vadd(value, vscale(in->c, (1.f - in->st) * in->dt * base));
        if (g) {
            add_color_diag(g, v3s((1.f - in->st) * in->dt * base));
            g->d[P_SPEC_TRANS] = vadd(g->d[P_SPEC_TRANS], vscale(in->c, -in->dt * base));
            g->d[P_DIFF_TRANS] = vadd(g->d[P_DIFF_TRANS], vscale(in->c, 0.5f * (1.f - in->st) * base));
        }
    }
    return value;
}

/* Mitsuba's thin lobe probabilities: specular reflection, specular
 * transmission, diffuse reflection, diffuse transmission. */
static void thin_probs(const bsdf *b, const principled_in *in, float p[4])
{
    const struct principled_params *q = &b->principled;
    p[0] = 0.5f * in->st * q->srate_spec_refl;
    p[1] = 0.5f * in->st * q->srate_spec_trans;
    p[2] = q->srate_diff_refl * (1.f - in->st) * (1.f - in->dt);
    p[3] = q->srate_diff_trans * (1.f - in->st) * in->dt;
    float total = p[0] + p[1] + p[2] + p[3];
    for (int k = 0; k < 4; k++)
        p[k] = total > 0.f ? p[k] / total : 0.f;
}

static float thin_pdf_in(const bsdf *b, const principled_in *in, vec3 wi, vec3 wo)
{
    if (wi.z == 0.f)
        return 0.f;
    if (wi.z < 0.f) {
        wi = vneg(wi);
        wo = vneg(wo);
    }
    float p[4];
    thin_probs(b, in, p);
    int reflect = wo.z > 0.f, refract = wo.z < 0.f;
    vec3 wo_r = v3(wo.x, wo.y, fabsf(wo.z));
    vec3 wh = vnormalize(vadd(wi, wo_r));
    float dwh_dwo = fabsf(1.f / (4.f * vdot(wo_r, wh)));
    float pdf = 0.f;
    if (reflect && compatible(wh, wi, wo, wi.z, 1)) {
        principled_alpha pa = principled_dist(in->r, in->a);
        pdf += p[0] * microfacet_pdf(&pa.d, wi, wh) * dwh_dwo;
    }
    if (refract && compatible(wh, wi, wo, wi.z, 0)) {
        principled_alpha pa = principled_dist((0.65f * in->eta - 0.35f) * in->r, in->a);
        pdf += p[1] * microfacet_pdf(&pa.d, wi, wh) * dwh_dwo;
    }
    if (reflect)
        pdf += p[2] * wo.z * INV_PI_F;
    if (refract)
        pdf += p[3] * -wo.z * INV_PI_F;
    return pdf;
}

static vec3 thin_eval(const bsdf *b, const surface_hit *hit, vec3 wi, vec3 wo)
{
    principled_in in;
    principled_inputs(b, hit, &in);
    return thin_value(&in, wi, wo, NULL);
}

static float thin_pdf(const bsdf *b, const surface_hit *hit, vec3 wi, vec3 wo)
{
    principled_in in;
    principled_inputs(b, hit, &in);
    return thin_pdf_in(b, &in, wi, wo);
}

/* Mitsuba's PrincipledThin::sample, with wi turned to the front and the
 * sampled direction turned back. Transmission reflects about a microfacet
 * normal and flips to the other side: a thin sheet does not bend light. */
static int thin_sample(const bsdf *b, const surface_hit *hit, vec3 wi, float u1, vec2 u2, bsdf_sample *out)
{
    if (wi.z == 0.f)
        return 0;
    principled_in in;
    principled_inputs(b, hit, &in);
    float side = wi.z > 0.f ? 1.f : -1.f;
    vec3 w = vscale(wi, side), wo;
    float p[4];
    thin_probs(b, &in, p);
    if (u1 < p[0]) {
        principled_alpha pa = principled_dist(in.r, in.a);
        vec3 m = microfacet_sample(&pa.d, w, u2);
        wo = reflect_about(w, m);
        if (!(wo.z > 0.f) || !compatible(m, w, wo, w.z, 1))
            return 0;
    } else if (u1 < p[0] + p[1]) {
        principled_alpha pa = principled_dist((0.65f * in.eta - 0.35f) * in.r, in.a);
        vec3 m = microfacet_sample(&pa.d, w, u2);
        wo = reflect_about(w, m);
        wo.z = -wo.z;
        if (!(wo.z < 0.f) || !compatible(m, w, wo, w.z, 0))
            return 0;
    } else if (u1 < p[0] + p[1] + p[2]) {
        wo = warp_cosine_hemisphere(u2);
    } else if (p[3] > 0.f) {
        wo = vneg(warp_cosine_hemisphere(u2));
    } else {
        return 0; /* u1 beyond the rounded sum of the probabilities */
    }
    wo = vscale(wo, side);
    float pdf = thin_pdf_in(b, &in, wi, wo);
    if (!(pdf > 0.f))
        return 0;
    out->wo = wo;
    out->pdf = pdf;
    out->eta = 1.f;
    out->weight = vscale(thin_value(&in, wi, wo, NULL), 1.f / pdf);
    return 1;
}

static void thin_backward(const bsdf *b, const surface_hit *hit, vec3 wi, vec3 wo, int delta, vec3 adj,
                          uint64_t *nonfinite)
{
    if (delta)
        return;
    principled_in in;
    principled_inputs(b, hit, &in);
    principled_grad g;
    memset(&g, 0, sizeof g);
    thin_value(&in, wi, wo, &g);
    principled_scatter(b, hit, &g, adj, nonfinite);
}

const bsdf_ops bsdf_principledthin_ops = {"principledthin", thin_eval,     thin_pdf,
                                          thin_sample,      NULL,          thin_backward,
                                          principled_wants_grad, NULL,          NULL, NULL};

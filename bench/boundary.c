/* bench-boundary: error against time for vertex-position gradients with
 * edge sampling, and what the boundary terms cost next to the interior pass.
 *
 *   bench-boundary [--res N] [--spp N] [--budgets LIST] [--ref-edge-spp N]
 *                  [--light area|point|sun] [--moving box|floor|fog] [--repeat R] [--threads T] [--csv FILE]
 *                  [--mesh-tris N] [--edge-tree auto|on|off|both] [--medium none|camera|box]
 *                  [--write-scene FILE]
 *
 * The scene (built here): a diffuse cube on a floor under a small area light
 * (or a point light, or a sun: --light) and a dim sky, seen from above at an
 * angle: the cube's outline, the creases between its faces lit differently
 * and its soft (or hard) shadow all move with its vertices (--moving box);
 * or the floor's vertices instead (--moving floor): the receiver moves under
 * the fixed cube, its shading points slide along their camera rays and the
 * cube's edges move relative to them. The image gradient is a fixed signed smooth pixel
 * weighting, so every run estimates the same vector g = dG/d(vertex
 * positions) of G = sum_p w_p I_p.
 *
 * Reference: the mean of 4 passes with different seeds at --ref-edge-spp
 * edge samples per pixel (the interior at 4x --spp); the spread between its
 * halves estimates its own noise (reported as ref_noise: curves that reach
 * it have hit the reference's floor).
 * Per budget (edge samples per pixel): R passes with different seeds; the
 * CSV row has the median seconds of the whole pass and of its boundary
 * part, and the relative RMSE |g - g_ref| / |g_ref| over all 3N entries
 * (root mean over the R passes). The `interior_only` row is the same pass
 * without the boundary terms (--no-boundary): its error is what a method
 * without them gets, at any cost.
 *
 * --mesh-tris N replaces the cube by a bumpy sphere of about N triangles
 * (smooth normals, binary PLY written to /tmp), the case the shadow term's
 * edge tree is for (adjoint/edge_tree.h): most of its edges are no
 * silhouette seen from a given shading point. --edge-tree sets
 * PBDR_EDGE_TREE for the passes (auto: the library's choice, by edge
 * count); `both` runs every budget without (`edge_table` rows) and with it
 * (`edge_tree`) against one reference (taken with the tree). The CSV's
 * us_per_edge_sample: the boundary part's seconds per edge sample per pixel
 * (primary, shadow and delta-light samples together), in microseconds.
 *
 * --medium camera|box puts a scattering medium in the scene (volpath; see
 * medium_parts_for): the sensor in a fog, or a box of fog under the cube.
 * Vertex gradients are refused with a scattering medium and a delta light
 * in one scene, so these take --light area. Each budget then runs twice
 * against the one reference: the full boundary term (`edge_sampling`) and
 * the same without its terms at medium collisions (the light shafts, Zhang
 * et al. 2019's in-scattering term) and moving interfaces, PBDR_BOUNDARY_MEDIA=0
 * (`edge_sampling_no_media`): the derivative a boundary term taking only
 * surface vertices misses is that row's error where noise no longer hides
 * it. --moving fog (with --medium box) moves the fog box's vertices
 * instead: where the fog begins and ends along every ray moves (the
 * interface term, adjoint/interface.h), and without the medium terms the
 * derivative is 0. The CSV's last column names the medium case. --write-scene FILE
 * writes the scene's XML to FILE and exits (to render it with `pbdr`). */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#include "adjoint/adjoint.h"
#include "bench_util.h"
#include "core/image.h"
#include "core/params.h"
#include "pbdr.h"
#include "transport/scene.h"

/* The scene, filled in by medium_parts: the integrator, the sensor's
 * medium, any shapes --medium adds, the light, the occluder's opening tag
 * (cube or ball), its transform and its reflectance. */
static const char *scene_xml =
    "<scene version='3.0.0'>"
    "<default name='res' value='128'/>"
    "<integrator type='%s'><integer name='max_depth' value='4'/></integrator>"
    "<sensor type='perspective'><float name='fov' value='35'/>"
    " <transform name='to_world'><lookat origin='0,2.2,-4' target='0,0.3,0' up='0,1,0'/></transform>"
    " <film type='hdrfilm'><integer name='width' value='$res'/><integer name='height' value='$res'/>"
    "  <rfilter type='box'/></film>%s</sensor>"
    "<emitter type='constant'><rgb name='radiance' value='0.15'/></emitter>"
    "<shape type='rectangle' id='floor'>"
    " <transform name='to_world'><scale value='4'/><rotate x='1' angle='-90'/></transform>"
    " <bsdf type='diffuse'><rgb name='reflectance' value='0.6'/></bsdf></shape>"
    "%s%s%s"
    " <transform name='to_world'>%s</transform>"
    " <bsdf type='diffuse'><rgb name='reflectance' value='%s'/></bsdf></shape>"
    "</scene>";

/* --medium: the integrator, the sensor's medium, the added shapes and the
 * occluder's transform.
 *   none:   today's scene (path tracing, no media).
 *   camera: the sensor in an unbounded homogeneous fog (sigma_t 0.25,
 *           albedo 0.8): the cube's outline, its shadow on the floor and
 *           its shaft through the fog all move.
 *   box:    the camera in clear air; a box of fog (null BSDF, sigma_t 1,
 *           albedo 0.9) stands on the floor in front of the camera and the
 *           cube hangs above it, between it and the area light, its top
 *           out of view: the cube's shaft crosses the box.
 * With a medium the cube is black: the interior term refuses a moving
 * surface that paths reach through a medium with weight (adjoint/moving.c:
 * it does not differentiate transmittance yet), and a black cube's paths
 * end there. Its outline, its shadow and its shaft are all boundary terms. */
typedef struct medium_parts {
    const char *integrator, *sensor_medium, *shapes, *occluder_transform, *occluder_reflectance;
} medium_parts;

static int medium_parts_for(const char *kind, medium_parts *out)
{
    static const char *cube_on_floor = "<scale value='0.45'/><rotate y='1' angle='30'/><translate value='0,0.45,0'/>";
    if (strcmp(kind, "none") == 0)
        *out = (medium_parts){"path", "", "", cube_on_floor, "0.8,0.5,0.3"};
    else if (strcmp(kind, "camera") == 0)
        *out = (medium_parts){"volpath",
                              "<medium type='homogeneous'><rgb name='albedo' value='0.8'/>"
                              "<float name='sigma_t' value='0.25'/></medium>",
                              "", cube_on_floor, "0"};
    else if (strcmp(kind, "box") == 0)
        *out = (medium_parts){"volpath", "",
                              "<shape type='cube' id='fog'>"
                              " <transform name='to_world'><scale value='0.55'/><translate value='0.1,0.6,0'/>"
                              " </transform>"
                              " <bsdf type='null'/>"
                              " <medium type='homogeneous' name='interior'><rgb name='albedo' value='0.9'/>"
                              "  <float name='sigma_t' value='1'/></medium></shape>",
                              "<scale value='0.3'/><rotate y='1' angle='30'/><translate value='0.6,1.6,0.3'/>", "0"};
    else
        return 0;
    return 1;
}

/* Writes a bumpy UV sphere of about `tris` triangles (radius 1 +- 0.06) as
 * a binary PLY without normals (the loader computes smooth ones). */
static int write_ball(const char *path, long tris)
{
    int rings = (int)ceil(sqrt((double)tris / 4.0));
    if (rings < 3)
        rings = 3;
    int segs = 2 * rings;
    size_t nv = 2 + (size_t)(rings - 1) * (size_t)segs, nf = 2 * (size_t)segs * (size_t)(rings - 1);
    FILE *f = fopen(path, "wb");
    if (!f)
        return 0;
    fprintf(f, "ply\nformat binary_little_endian 1.0\nelement vertex %zu\nproperty float x\nproperty float y\n"
               "property float z\nelement face %zu\nproperty list uchar int vertex_indices\nend_header\n", nv, nf);
    float pole[6] = {0, 1, 0, 0, -1, 0};
    fwrite(pole, sizeof pole, 1, f);
    for (int i = 1; i < rings; i++)
        for (int j = 0; j < segs; j++) {
            double th = M_PI * i / rings, ph = 2 * M_PI * j / segs, r = 1.0 + 0.06 * sin(7 * th) * cos(5 * ph);
            float p[3] = {(float)(r * sin(th) * cos(ph)), (float)(r * cos(th)), (float)(r * sin(th) * sin(ph))};
            fwrite(p, sizeof p, 1, f);
        }
    /* vertex (ring i, segment j) is 2 + (i - 1) segs + j */
    unsigned char three = 3;
    for (int j = 0; j < segs; j++) {
        int a = 2 + j, b = 2 + (j + 1) % segs, c = 2 + (rings - 2) * segs + j, d = 2 + (rings - 2) * segs + (j + 1) % segs;
        int t0[3] = {0, b, a}, t1[3] = {1, c, d};
        fwrite(&three, 1, 1, f), fwrite(t0, sizeof t0, 1, f);
        fwrite(&three, 1, 1, f), fwrite(t1, sizeof t1, 1, f);
    }
    for (int i = 1; i < rings - 1; i++)
        for (int j = 0; j < segs; j++) {
            int a = 2 + (i - 1) * segs + j, b = 2 + (i - 1) * segs + (j + 1) % segs, c = a + segs, d = b + segs;
            int t0[3] = {a, b, d}, t1[3] = {a, d, c};
            fwrite(&three, 1, 1, f), fwrite(t0, sizeof t0, 1, f);
            fwrite(&three, 1, 1, f), fwrite(t1, sizeof t1, 1, f);
        }
    return fclose(f) == 0;
}

/* The light, by --light: each puts about the same irradiance on the floor. */
static const char *light_xml(const char *kind)
{
    if (strcmp(kind, "area") == 0)
        return "<shape type='rectangle' id='light'>"
               " <transform name='to_world'><scale value='0.5'/><rotate x='1' angle='90'/><translate value='1,3,0.5'/></transform>"
               " <emitter type='area'><rgb name='radiance' value='15'/></emitter></shape>";
    if (strcmp(kind, "point") == 0)
        return "<emitter type='point'><point name='position' value='1,3,0.5'/><rgb name='intensity' value='15'/></emitter>";
    if (strcmp(kind, "sun") == 0)
        return "<emitter type='directional'><vector name='direction' value='-1,-3,-0.5'/>"
               "<rgb name='irradiance' value='1.6'/></emitter>";
    return NULL;
}

static void die(pbdr_context *ctx, const char *what)
{
    fprintf(stderr, "bench-boundary: %s: %s\n", what, ctx ? pbdr_last_error(ctx) : "");
    exit(1);
}

typedef struct pass_result {
    double seconds, boundary_seconds;
} pass_result;

static pass_result gradient_pass(pbdr_context *ctx, pbdr_scene *sc, param *p, const image *w, int spp, int edge_spp,
                                 int no_boundary, uint64_t seed, float *out)
{
    params_zero_grad(&sc->params);
    adjoint_options ao = {.sensor = 0, .spp = spp, .seed = seed, .no_boundary = no_boundary,
                          .boundary_spp = edge_spp};
    adjoint_stats st;
    if (adjoint_render(ctx, sc, &ao, w, &st) != PBDR_OK)
        die(ctx, "adjoint pass");
    memcpy(out, p->grad, p->size * sizeof *out);
    return (pass_result){st.seconds, st.boundary_seconds};
}

static double rel_error(const float *g, const double *ref, size_t n)
{
    double e = 0, r = 0;
    for (size_t i = 0; i < n; i++) {
        e += (g[i] - ref[i]) * (g[i] - ref[i]);
        r += ref[i] * ref[i];
    }
    return sqrt(e / r);
}

/* Directional derivatives of g along smooth motions of the whole mesh
 * (translations along x, y, z, scaling about the centroid, rotation about
 * y through it): on a mesh of 10^5-10^6 vertices each vertex's own entry is
 * noise at any affordable budget, but what an optimiser moving a smooth
 * field sees converges. */
#define MOTIONS 5
static void directional(const float *pos, size_t n, const double *gd, const float *gf, double *out)
{
    double c[3] = {0, 0, 0};
    size_t nv = n / 3;
    for (size_t i = 0; i < n; i++)
        c[i % 3] += pos[i] / (double)nv;
    for (int m = 0; m < MOTIONS; m++)
        out[m] = 0;
    for (size_t v = 0; v < nv; v++) {
        double g[3], r[3];
        for (int k = 0; k < 3; k++)
            g[k] = gd ? gd[3 * v + k] : gf[3 * v + k], r[k] = pos[3 * v + k] - c[k];
        out[0] += g[0], out[1] += g[1], out[2] += g[2];
        out[3] += g[0] * r[0] + g[1] * r[1] + g[2] * r[2];
        out[4] += g[0] * r[2] - g[2] * r[0]; /* (0, 1, 0) x r = (r.z, 0, -r.x) */
    }
}

static double dir_error(const double *d, const double *ref)
{
    double e = 0, r = 0;
    for (int m = 0; m < MOTIONS; m++)
        e += (d[m] - ref[m]) * (d[m] - ref[m]), r += ref[m] * ref[m];
    return sqrt(e / r);
}

static int parse_list(const char *s, int *out, int max)
{
    int n = 0;
    while (*s && n < max) {
        char *end;
        long v = strtol(s, &end, 10);
        if (end == s || v < 1)
            return -1;
        out[n++] = (int)v;
        s = *end == ',' ? end + 1 : end;
    }
    return n;
}

int main(int argc, char **argv)
{
    int res = 128, spp = 16, ref_edge_spp = 256, repeat = 3, threads = 0;
    int budgets[32] = {1, 2, 4, 8, 16, 32, 64};
    int budget_count = 7;
    long mesh_tris = 0;
    const char *csv = NULL, *light = "area", *moving = "box", *edge_tree = "auto";
    const char *medium_kind = "none", *write_scene = NULL;
    for (int i = 1; i < argc; i++) {
        const char *a = argv[i], *v = i + 1 < argc ? argv[i + 1] : NULL;
        if (!v) {
            fprintf(stderr, "bench-boundary: %s needs a value\n", a);
            return 2;
        }
        if (strcmp(a, "--res") == 0)
            res = atoi(v);
        else if (strcmp(a, "--spp") == 0)
            spp = atoi(v);
        else if (strcmp(a, "--ref-edge-spp") == 0)
            ref_edge_spp = atoi(v);
        else if (strcmp(a, "--repeat") == 0)
            repeat = atoi(v);
        else if (strcmp(a, "--threads") == 0)
            threads = atoi(v);
        else if (strcmp(a, "--csv") == 0)
            csv = v;
        else if (strcmp(a, "--light") == 0)
            light = v;
        else if (strcmp(a, "--moving") == 0)
            moving = v;
        else if (strcmp(a, "--mesh-tris") == 0)
            mesh_tris = atol(v);
        else if (strcmp(a, "--edge-tree") == 0)
            edge_tree = v;
        else if (strcmp(a, "--medium") == 0)
            medium_kind = v;
        else if (strcmp(a, "--write-scene") == 0)
            write_scene = v;
        else if (strcmp(a, "--budgets") == 0) {
            if ((budget_count = parse_list(v, budgets, 32)) <= 0) {
                fprintf(stderr, "bench-boundary: --budgets needs positive numbers separated by commas\n");
                return 2;
            }
        } else {
            fprintf(stderr, "bench-boundary: unknown option %s\n", a);
            return 2;
        }
        i++;
    }
    if (!light_xml(light)) {
        fprintf(stderr, "bench-boundary: --light is area, point or sun\n");
        return 2;
    }
    if (strcmp(moving, "box") != 0 && strcmp(moving, "floor") != 0 && strcmp(moving, "fog") != 0) {
        fprintf(stderr, "bench-boundary: --moving is box, floor or fog\n");
        return 2;
    }
    if (strcmp(moving, "fog") == 0 && strcmp(medium_kind, "box") != 0) {
        fprintf(stderr, "bench-boundary: --moving fog needs --medium box\n");
        return 2;
    }
    if (strcmp(edge_tree, "auto") != 0 && strcmp(edge_tree, "on") != 0 && strcmp(edge_tree, "off") != 0 &&
        strcmp(edge_tree, "both") != 0) {
        fprintf(stderr, "bench-boundary: --edge-tree is auto, on, off or both\n");
        return 2;
    }
    medium_parts mp;
    if (!medium_parts_for(medium_kind, &mp)) {
        fprintf(stderr, "bench-boundary: --medium is none, camera or box\n");
        return 2;
    }
    int with_media = strcmp(medium_kind, "none") != 0;
    if (with_media && strcmp(edge_tree, "both") == 0) {
        fprintf(stderr, "bench-boundary: --edge-tree both is for --medium none\n");
        return 2;
    }
    if (res < 8 || spp < 1 || ref_edge_spp < 1 || repeat < 1) {
        fprintf(stderr, "bench-boundary: --res >= 8, --spp, --ref-edge-spp and --repeat >= 1\n");
        return 2;
    }
    pbdr_context_options co;
    pbdr_context_options_init(&co);
    co.threads = threads;
    pbdr_context *ctx;
    if (pbdr_context_create(&co, &ctx) != PBDR_OK)
        die(NULL, "context");
    char res_text[32];
    snprintf(res_text, sizeof res_text, "%d", res);
    pbdr_define def = {"res", res_text};
    pbdr_scene_options so;
    pbdr_scene_options_init(&so);
    so.defines = &def;
    so.define_count = 1;
    pbdr_scene *sc;
    char xml[8192], box[512], ball_path[128] = "";
    snprintf(box, sizeof box, "<shape type='cube' id='box'>");
    if (mesh_tris > 0) {
        snprintf(ball_path, sizeof ball_path, "/tmp/bench-boundary-ball-%ld-%d.ply", mesh_tris, (int)getpid());
        if (!write_ball(ball_path, mesh_tris)) {
            fprintf(stderr, "bench-boundary: cannot write %s\n", ball_path);
            return 1;
        }
        snprintf(box, sizeof box, "<shape type='ply' id='box'><string name='filename' value='%s'/>", ball_path);
    }
    snprintf(xml, sizeof xml, scene_xml, mp.integrator, mp.sensor_medium, mp.shapes, light_xml(light), box,
             mp.occluder_transform, mp.occluder_reflectance);
    if (write_scene) { /* to look at it: pbdr render FILE -D res=N */
        FILE *sf = fopen(write_scene, "w");
        if (!sf || fputs(xml, sf) < 0 || fclose(sf) != 0) {
            fprintf(stderr, "bench-boundary: cannot write %s\n", write_scene);
            return 1;
        }
        return 0;
    }
    if (strcmp(edge_tree, "auto") != 0)
        setenv("PBDR_EDGE_TREE", strcmp(edge_tree, "off") == 0 ? "0" : "1", 1);
    /* The reference is the full estimator, the terms at medium collisions included. */
    unsetenv("PBDR_BOUNDARY_MEDIA");
    double load_t0 = now_seconds();
    if (pbdr_scene_load_string(ctx, xml, NULL, &so, &sc) != PBDR_OK)
        die(ctx, "scene");
    if (ball_path[0])
        remove(ball_path);
    fprintf(stderr, "bench-boundary: scene loaded in %.2f s\n", now_seconds() - load_t0);
    char pname[64];
    snprintf(pname, sizeof pname, "%s.vertex_positions", moving);
    param *p = params_find(&sc->params, pname);
    if (!p || param_enable_grad(ctx, p) != PBDR_OK)
        die(ctx, pname);
    const sensor *s = &sc->sensors[0];
    image w;
    if (image_alloc(ctx, &w, s->crop_w, s->crop_h, 3) != PBDR_OK)
        die(ctx, "image");
    for (int y = 0; y < s->crop_h; y++)
        for (int x = 0; x < s->crop_w; x++) {
            float u = (x + 0.5f) / s->crop_w, v = (y + 0.5f) / s->crop_h;
            float *q = w.data + 3 * ((size_t)y * s->crop_w + x);
            q[0] = 2.f * u - 0.8f, q[1] = 2.f * v - 1.f, q[2] = u - v * v;
        }
    size_t n = p->size;
    double *ref = calloc(n, sizeof *ref), *half = calloc(n, sizeof *half);
    float *g = malloc(n * sizeof *g);
    double t0 = now_seconds();
    for (int k = 0; k < 4; k++) {
        gradient_pass(ctx, sc, p, &w, 4 * spp, ref_edge_spp, 0, 1000 + (uint64_t)k, g);
        for (size_t i = 0; i < n; i++) {
            ref[i] += 0.25 * g[i];
            half[i] += (k < 2 ? 0.5 : -0.5) * g[i];
        }
    }
    /* The halves differ by twice the reference's noise (in RMS). */
    double hn = 0, rn = 0;
    for (size_t i = 0; i < n; i++)
        hn += half[i] * half[i], rn += ref[i] * ref[i];
    double ref_noise = 0.5 * sqrt(hn / rn);
    double ref_dir[MOTIONS], half_dir[MOTIONS];
    directional(p->data, n, ref, NULL, ref_dir);
    directional(p->data, n, half, NULL, half_dir);
    double hd = 0, rd = 0;
    for (int m = 0; m < MOTIONS; m++)
        hd += half_dir[m] * half_dir[m], rd += ref_dir[m] * ref_dir[m];
    double ref_dir_noise = 0.5 * sqrt(hd / rd);
    double ref_seconds = now_seconds() - t0;
    char commit[64], cpu[256];
    git_commit(commit, sizeof commit);
    cpu_model(cpu, sizeof cpu);
    FILE *f = csv ? fopen(csv, "w") : stdout;
    if (!f) {
        fprintf(stderr, "bench-boundary: cannot write %s\n", csv);
        return 1;
    }
    fprintf(f, "method,light,edge_spp,spp,res,seconds,boundary_seconds,boundary_over_interior,rel_rmse,ref_edge_spp,"
               "ref_noise,ref_seconds,repeat,threads,cpu,commit,moving,mesh_tris,us_per_edge_sample,"
               "dir_rel_err,ref_dir_noise,medium\n");
    /* Rows: interior_only, then every budget once per variant: without and
     * with the edge tree (--edge-tree both), or with and without the terms
     * at medium collisions (--medium camera|box: PBDR_BOUNDARY_MEDIA=0 is
     * read as each pass starts), all against the one full reference. With
     * a medium a last row, `no_media_converged`, takes the mean of 4
     * passes without the medium terms at the reference's budget (its own
     * seeds): its error is the part of the derivative they hold (plus
     * about 1.4 ref_noise). */
    int both = strcmp(edge_tree, "both") == 0;
    double *mean = calloc(n, sizeof *mean);
    float *meanf = malloc(n * sizeof *meanf);
    int rows = (both || with_media ? 2 : 1) * budget_count + with_media;
    for (int row = -1; row < rows; row++) {
        int converged = with_media && row == rows - 1;
        int b = row < 0 || converged ? -1 : row % budget_count, second = row >= budget_count;
        int tree_off = both && row >= 0 && !second, no_media = with_media && second;
        if (both)
            setenv("PBDR_EDGE_TREE", tree_off ? "0" : "1", 1);
        if (no_media)
            setenv("PBDR_BOUNDARY_MEDIA", "0", 1);
        else
            unsetenv("PBDR_BOUNDARY_MEDIA");
        const char *method = converged    ? "no_media_converged"
                             : b < 0      ? "interior_only"
                             : both       ? (tree_off ? "edge_table" : "edge_tree")
                             : no_media   ? "edge_sampling_no_media"
                                          : "edge_sampling";
        int no_boundary = b < 0 && !converged, edge_spp = converged ? ref_edge_spp : b < 0 ? 0 : budgets[b];
        int row_spp = converged ? 4 * spp : spp;
        double secs[64], bsecs[64], err2 = 0, derr2 = 0;
        int reps = converged ? 4 : repeat > 64 ? 64 : repeat;
        for (int r = 0; r < reps; r++) {
            uint64_t seed = converged ? 2000 + (uint64_t)r : 1 + (uint64_t)r;
            pass_result pr = gradient_pass(ctx, sc, p, &w, row_spp, edge_spp, no_boundary, seed, g);
            secs[r] = pr.seconds;
            bsecs[r] = pr.boundary_seconds;
            if (converged) {
                for (size_t i = 0; i < n; i++)
                    mean[i] += g[i] / (double)reps;
                continue;
            }
            double e = rel_error(g, ref, n), dg[MOTIONS];
            err2 += e * e;
            directional(p->data, n, NULL, g, dg);
            double de = dir_error(dg, ref_dir);
            derr2 += de * de;
        }
        if (converged) { /* one error: the mean's */
            for (size_t i = 0; i < n; i++)
                meanf[i] = (float)mean[i];
            double e = rel_error(meanf, ref, n), dg[MOTIONS];
            directional(p->data, n, mean, NULL, dg);
            double de = dir_error(dg, ref_dir);
            err2 = e * e * reps, derr2 = de * de * reps;
        }
        double sec = median(secs, reps), bsec = median(bsecs, reps);
        fprintf(f, "%s,%s,%d,%d,%d,%.4f,%.4f,%.3f,%.5f,%d,%.5f,%.2f,%d,%d,",
                method, light, edge_spp, row_spp, res, sec, bsec, sec > bsec ? bsec / (sec - bsec) : 0.0,
                sqrt(err2 / reps), ref_edge_spp,
                ref_noise, ref_seconds, reps, co.threads);
        csv_quoted(f, cpu);
        fprintf(f, ",%s,%s,%ld,%.4f,%.5f,%.5f,%s\n", commit, moving, mesh_tris,
                edge_spp ? 1e6 * bsec / ((double)edge_spp * s->crop_w * s->crop_h) : 0.0, sqrt(derr2 / reps),
                ref_dir_noise, medium_kind);
        fflush(f);
    }
    unsetenv("PBDR_BOUNDARY_MEDIA");
    if (csv)
        fclose(f);
    free(mean);
    free(meanf);
    free(ref);
    free(half);
    free(g);
    image_free(&w);
    pbdr_scene_release(sc);
    pbdr_context_release(ctx);
    return 0;
}

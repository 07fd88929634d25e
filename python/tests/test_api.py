"""The pbdr Python package against the C library: every entry point, its
errors, and the zero-copy views. Run from the build tree:
    PYTHONPATH=build/python python3 python/tests/test_api.py [substring...]
"""

import ctypes
import os
import sys

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from harness import check_close, expect_raises, run  # noqa: E402

import pbdr  # noqa: E402
from pbdr._lib import lib  # noqa: E402

# A diffuse wall (bsdf "wall", mesh "rect") under a uniform sky.
WALL = """<scene version='3.0.0'><default name='albedo' value='0.8, 0.8, 0.8'/><default name='res' value='16'/>
<integrator type='path'><integer name='max_depth' value='$depth'/></integrator>
<sensor type='perspective'><float name='fov' value='40'/>
<transform name='to_world'><lookat origin='0,0,3' target='0,0,0' up='0,1,0'/></transform>
<film type='hdrfilm'><integer name='width' value='$res'/><integer name='height' value='12'/></film></sensor>
<shape type='rectangle' id='rect'><bsdf type='diffuse' id='wall'><rgb name='reflectance' value='$albedo'/></bsdf>
</shape><emitter type='constant'><rgb name='radiance' value='1'/></emitter></scene>"""

ctx = pbdr.Context(threads=2)


def wall(**defines):
    defines.setdefault("depth", 3)
    return ctx.load_scene_string(WALL, **defines)


def test_version_and_library():
    assert pbdr.version() == (0, 2, 0), pbdr.version()
    assert pbdr.version()[0] * 10000 + pbdr.version()[1] * 100 == pbdr._lib.HEADER_VERSION


def test_context_errors():
    e = expect_raises(pbdr.InvalidArgumentError, pbdr.Context, threads=-1)
    assert isinstance(e, ValueError) and isinstance(e, pbdr.Error) and e.status == "invalid_argument"
    assert pbdr.Context(threads=1).last_error == ""


def test_load_file_defines_and_bad_file(tmp):
    path = os.path.join(tmp, "wall.xml")
    with open(path, "w") as f:
        f.write(WALL)
    sc = ctx.load_scene(path, albedo=(0.25, 0.5, 0.75), res=20, depth="2")
    check_close(sc.param("wall.reflectance.value").data, [0.25, 0.5, 0.75], 1e-7, "define of a sequence")
    info = sc.info
    assert (info.width, info.height, info.max_depth, info.integrator) == (20, 12, 2, "path"), info
    assert "rect" in sc.describe() or "mesh" in sc.describe()
    # defines= for names that are not identifiers; a missing file; a malformed one
    sc = ctx.load_scene(path, defines={"albedo": "0.1, 0.2, 0.3", "depth": 1})
    check_close(sc.param("wall.reflectance.value").data, [0.1, 0.2, 0.3], 1e-7, "defines dict")
    missing = os.path.join(tmp, "nope.xml")
    e = expect_raises(pbdr.FileError, ctx.load_scene, missing, contains="nope.xml")
    assert isinstance(e, OSError) and str(e) == ctx.last_error
    bad = os.path.join(tmp, "bad.xml")
    with open(bad, "w") as f:
        f.write("<scene version='3.0.0'>\n<shape type='rectangle'>\n</scene>\n")
    e = expect_raises(pbdr.ParseError, ctx.load_scene, bad, contains="bad.xml:")
    expect_raises(pbdr.Error, ctx.load_scene_string, WALL)  # $depth undefined
    e = expect_raises(pbdr.Error, ctx.load_scene_string, "<scene version='3.0.0'><shape type='teapot'/></scene>")
    assert "teapot" in str(e)


def test_params_kinds_shapes_and_bad_key():
    sc = wall()
    names = sc.param_names()
    assert "wall.reflectance.value" in names and "rect.vertex_positions" in names, names
    p = sc.param("wall.reflectance.value")
    assert (p.kind, p.shape, p.size, p.data.dtype) == ("rgb", (3,), 3, np.float32)
    v = sc.param("rect.vertex_positions")
    assert v.kind == "array" and v.shape == (4, 3) and v.data.shape == (4, 3), v
    check_close(np.abs(v.data).max(), 1.0, 1e-6, "rectangle corners at +-1")
    assert sc["wall.reflectance.value"] is p, "one Param per parameter while it is held"
    e = expect_raises(pbdr.ParamNotFoundError, sc.param, "wall.nothing.value", contains="wall.nothing.value")
    assert isinstance(e, KeyError) and isinstance(e, pbdr.InvalidArgumentError)


def test_texture_param_is_h_w_c(tmp):
    tex = np.random.default_rng(1).uniform(0.1, 0.9, (6, 10, 3)).astype(np.float32)
    path = os.path.join(tmp, "tex.exr")
    ctx.write_image(path, tex)
    back = ctx.read_image(path)
    assert back.shape == (6, 10, 3) and back.dtype == np.float32
    check_close(back, tex, 0, "EXR round trip")
    xml = WALL.replace("<rgb name='reflectance' value='$albedo'/>",
                       "<texture type='bitmap' name='reflectance'><string name='filename' value='tex.exr'/>"
                       "<boolean name='raw' value='true'/><string name='filter_type' value='nearest'/></texture>")
    sc = ctx.load_scene_string(xml, base_dir=tmp, depth=2)
    t = sc.param("wall.reflectance.data")
    assert t.kind == "texture" and t.data.shape == (6, 10, 3), t
    # rows as stored by pbdr: the same texels, possibly flipped vertically
    assert np.allclose(t.data, tex, atol=1e-6) or np.allclose(t.data, tex[::-1], atol=1e-6)
    expect_raises(pbdr.FileError, ctx.read_image, os.path.join(tmp, "missing.exr"), contains="missing.exr")
    junk = os.path.join(tmp, "junk.exr")
    with open(junk, "wb") as f:
        f.write(b"not an exr file at all")
    expect_raises(pbdr.Error, ctx.read_image, junk, contains="junk.exr")
    expect_raises(pbdr.InvalidArgumentError, ctx.write_image, path, np.zeros((4, 4, 7)))


def test_render_is_a_float32_view_of_pbdr_image():
    sc = wall()
    stats = {}
    a = sc.render(spp=4, seed=3, stats=stats)
    assert a.shape == (12, 16, 3) and a.dtype == np.float32 and a.flags.writeable
    assert stats["samples"] == 16 * 12 * 4 and stats["rays"] > 0 and stats["seconds"] >= 0, stats
    b = sc.render(spp=4, seed=3)
    c = sc.render(spp=4, seed=4)
    assert np.array_equal(a, b) and not np.array_equal(a, c), "a pure function of (spp, seed)"
    assert not np.shares_memory(a, b)
    # no copy: the array's memory is the pbdr_image's, kept alive by the array
    assert a.base is not None and a.base._owner.handle
    assert lib.pbdr_image_data(a.base._owner.handle) == a.ctypes.data
    assert ctypes.c_float.from_address(a.ctypes.data).value == a[0, 0, 0]
    half = sc.render(spp=4, seed=3, sample_first=0, sample_count=2) + sc.render(spp=4, seed=3, sample_first=2,
                                                                                 sample_count=2)
    check_close(half, a, 1e-5, "sample ranges add up")
    expect_raises(pbdr.InvalidArgumentError, sc.render, sensor=3, contains="sensor")


def test_zero_copy_write_changes_the_render():
    sc = wall(albedo="0.5, 0.5, 0.5")
    p = sc.param("wall.reflectance.value")
    v = p.data
    assert lib.pbdr_param_data(p.handle) == v.ctypes.data
    before = sc.render(spp=4, seed=1)
    v[:] = [0.1, 0.2, 0.9]   # through the view; nothing else
    p.changed()
    check_close(p.data, [0.1, 0.2, 0.9], 1e-7, "a second view sees the write")
    after = sc.render(spp=4, seed=1)
    ref = wall(albedo="0.1, 0.2, 0.9").render(spp=4, seed=1)
    check_close(after, ref, 1e-6, "render after the write equals a scene loaded with those values")
    assert not np.allclose(before, after)
    # vertex positions too: move the rectangle away and it leaves the image
    pos = sc.param("rect.vertex_positions")
    pos.data[:, 0] += 100.0
    pos.changed()
    sky = sc.render(spp=4, seed=1)
    check_close(sky, np.ones_like(sky), 1e-5, "only the sky once the wall is moved away")


def test_nan_write_raises_and_blocks_rendering():
    sc = wall()
    p = sc.param("wall.reflectance.value")
    p.data[1] = float("nan")
    e = expect_raises(pbdr.NumericError, p.changed, contains="wall.reflectance.value")
    assert isinstance(e, ArithmeticError) and e.status == "numeric"
    expect_raises(pbdr.NumericError, sc.render, spp=1)
    p.data[1] = 0.5
    p.changed()
    assert np.isfinite(sc.render(spp=1)).all()


def test_grad_view_aliases_the_buffer_and_adjoint_fills_it():
    sc = wall()
    p = sc.param("wall.reflectance.value")
    assert p.grad is None
    assert p.enable_grad() is p
    g = p.grad
    assert lib.pbdr_param_grad(p.handle) == g.ctypes.data
    assert np.all(g == 0)
    img = sc.render(spp=4, seed=0)
    stats = sc.adjoint(np.ones_like(img), spp=4, seed=1)
    assert stats["rays"] > 0 and stats["nonfinite"] == 0, stats
    assert np.all(g > 0), "d(sum of the image)/d albedo > 0, seen through the earlier view: %s" % g
    first = g.copy()
    sc.adjoint(np.ones_like(img), spp=4, seed=1)
    check_close(g, 2 * first, 1e-5, "gradients accumulate until zeroed")
    sc.zero_grad()
    assert np.all(g == 0), "zero_grad zeroes the same buffer"
    sc.adjoint(np.ones_like(img), spp=4, seed=1, method="rb")
    assert np.all(g > 0)
    expect_raises(pbdr.InvalidArgumentError, sc.adjoint, np.ones((3, 3, 3)), spp=1)
    expect_raises(pbdr.InvalidArgumentError, sc.adjoint, np.ones_like(img), method="magic")
    expect_raises(pbdr.InvalidArgumentError, sc.adjoint, np.ones((12, 16, 2)))


def test_grad_step_is_the_render_its_loss_and_an_unbiased_gradient():
    target = wall(albedo="0.3, 0.5, 0.4").render(spp=64, seed=3)
    sc = wall()
    p = sc.param("wall.reflectance.value").enable_grad()
    value, img, stats = sc.grad_step(target, spp=4, seed=7, weight=0.5)
    assert np.array_equal(img, sc.render(spp=4, seed=7)), "the step's image is the render of its seed"
    check_close(value, 0.5 * pbdr.loss("l2", img, target)[0], 1e-6, "weight times the loss")
    assert stats["rays"] > 0 and stats["nonfinite"] == 0, stats
    # Against render + loss + adjoint with seeds of its own, over 48 seeds each:
    # both estimate the same gradient, so they agree within their noise.
    step, indep = [], []
    for k in range(48):
        sc.zero_grad()
        sc.grad_step(target, spp=4, seed=100 + k)
        step.append(p.grad.copy())
        sc.zero_grad()
        img = sc.render(spp=4, seed=1000 + k)
        sc.adjoint(pbdr.loss("l2", img, target)[1], spp=4, seed=5000 + k)
        indep.append(p.grad.copy())
    a, b = np.array(step), np.array(indep)
    diff = np.abs(a.mean(0) - b.mean(0))
    noise = np.sqrt(a.var(0, ddof=1) / len(a) + b.var(0, ddof=1) / len(b))
    assert np.all(noise < 0.05 * np.abs(b.mean(0))), (noise, b.mean(0))
    assert np.all(diff <= 4 * noise), (a.mean(0), b.mean(0), noise)
    expect_raises(pbdr.InvalidArgumentError, sc.grad_step, target, loss="l3")
    expect_raises(pbdr.InvalidArgumentError, sc.grad_step, target[:4], contains="target")


def test_loss_matches_numpy():
    rng = np.random.default_rng(0)
    a = rng.uniform(0, 1, (5, 7, 3)).astype(np.float32)
    t = rng.uniform(0, 1, (5, 7, 3)).astype(np.float32)
    value, d = pbdr.loss("l2", a, t)
    check_close(value, np.mean((a.astype(np.float64) - t) ** 2), 1e-6, "l2 value")
    check_close(d, 2 * (a.astype(np.float64) - t) / a.size, 1e-5, "l2 gradient")
    value, d = pbdr.loss("l1", a, t)
    check_close(value, np.mean(np.abs(a.astype(np.float64) - t)), 1e-6, "l1 value")
    value, _ = ctx.loss("rel_l2", a, t)
    check_close(value, np.mean((a.astype(np.float64) - t) ** 2 / (t.astype(np.float64) ** 2 + 0.01)), 1e-5,
                "rel_l2 value")
    expect_raises(pbdr.InvalidArgumentError, pbdr.loss, "l3", a, t)
    expect_raises(pbdr.InvalidArgumentError, pbdr.loss, "l2", a, t[:4], contains="target")


def test_enable_grad_refused_without_derivative(tmp):
    # a bump map over a mirror: pbdr has no derivative of its texels
    ctx.write_image(os.path.join(tmp, "bump.exr"), np.full((4, 4, 3), 0.5, np.float32))
    xml = WALL.replace("<bsdf type='diffuse' id='wall'><rgb name='reflectance' value='$albedo'/></bsdf>",
                       "<bsdf type='bumpmap' id='bump'><texture type='bitmap' name='arbitrary'>"
                       "<string name='filename' value='bump.exr'/><boolean name='raw' value='true'/></texture>"
                       "<bsdf type='conductor'/></bsdf>")
    sc = ctx.load_scene_string(xml, base_dir=tmp, depth=2)
    bump = sc.param("bump.nested_texture.data")
    assert bump.kind == "texture" and "bump" in bump.no_derivative, bump.no_derivative
    e = expect_raises(pbdr.UnsupportedError, bump.enable_grad, contains=bump.name)
    assert isinstance(e, NotImplementedError) and e.status == "unsupported"
    bump.data[...] = 0.25  # still writable, to edit the scene
    bump.changed()


def test_adam_moves_the_albedo_toward_the_target():
    target = wall(albedo="0.2, 0.5, 0.35").render(spp=64, seed=1)
    sc = wall(albedo="0.8, 0.8, 0.8")
    p = sc.param("wall.reflectance.value").enable_grad()
    opt = pbdr.Adam([p], lr=0.05)
    first = None
    for it in range(25):
        img = sc.render(spp=4, seed=10 + 2 * it)
        value, d = pbdr.loss("l2", img, target)
        first = value if first is None else first
        sc.zero_grad()
        sc.adjoint(d, spp=4, seed=11 + 2 * it)
        opt.step()
    assert value * 5 < first, (first, value)
    assert np.all(p.data < 0.7) and np.all(p.data >= 0), p.data
    expect_raises(pbdr.InvalidArgumentError, pbdr.Adam, [])
    # set_lr_scale: two optimisers from the same state and the same gradient,
    # one at half the scale, take steps in the ratio 1 : 2
    steps = []
    for scale in (1.0, 0.5):
        s2 = wall(albedo="0.8, 0.8, 0.8")
        q = s2.param("wall.reflectance.value").enable_grad()
        o2 = pbdr.Adam([q], lr=0.05)
        o2.set_lr_scale(scale)
        s2.adjoint(d, spp=4, seed=99)
        before = q.data.copy()
        o2.step()
        steps.append(q.data - before)
    assert np.all(np.abs(steps[0]) > 0), steps
    check_close(steps[1], 0.5 * steps[0], 1e-5, "half the scale, half the step")
    expect_raises(pbdr.InvalidArgumentError, opt.set_lr_scale, 0.0)
    p.grad[0] = float("inf")
    expect_raises(pbdr.NumericError, opt.step)


def test_distributed_single_process():
    a = np.arange(5, dtype=np.float32)
    ctx.distributed_sum(a)  # one process (MPI not in use): the sum is the array
    assert np.array_equal(a, np.arange(5))
    ctx.distributed_agree(True)
    expect_raises(pbdr.Error, ctx.distributed_agree, False)
    expect_raises(pbdr.InvalidArgumentError, ctx.distributed_sum, np.zeros(3))
    ctx.distributed_finalize()  # nothing to finalise: not an error


def test_distributed_init_and_finalize_in_a_process_of_its_own():
    # MPI is initialised once per process: a child keeps it out of this one
    import subprocess
    code = ("import pbdr, numpy as np\n"
            "c = pbdr.Context(threads=1)\n"
            "rank, size = c.distributed_init()\n"
            "a = np.arange(4, dtype=np.float32); c.distributed_sum(a)\n"
            "c.distributed_agree(True)\n"
            "try:\n    c.distributed_agree(pbdr.NumericError('x'))\nexcept pbdr.NumericError:\n    print('agreed')\n"
            "c.distributed_finalize()\n"
            "print(rank, size, a.tolist())\n")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "agreed" in r.stdout and "0 1 [0.0, 1.0, 2.0, 3.0]" in r.stdout, r.stdout


def _cloud(tmp, density, res=8, albedo=None):
    path = os.path.join(tmp, "grid%d.vol" % res)
    pbdr.write_vol(path, density, bbox=((0, 0, 0), (1, 1, 1)))
    medium_albedo = "<float name='albedo' value='0.8'/>"
    if albedo is not None:
        pbdr.write_vol(os.path.join(tmp, "albedo.vol"), albedo)
        medium_albedo = ("<volume type='gridvolume' name='albedo'><string name='filename' value='albedo.vol'/>"
                         "</volume>")
    xml = f"""<scene version='3.0.0'><integrator type='volpath'><integer name='max_depth' value='4'/></integrator>
<sensor type='perspective'><float name='fov' value='40'/>
<transform name='to_world'><lookat origin='0.5, 0.5, 2.6' target='0.5, 0.5, 0.5' up='0, 1, 0'/></transform>
<film type='hdrfilm'><integer name='width' value='12'/><integer name='height' value='12'/></film></sensor>
<emitter type='constant'><rgb name='radiance' value='1'/></emitter>
<shape type='cube'><transform name='to_world'><scale value='0.5'/><translate x='0.5' y='0.5' z='0.5'/></transform>
<bsdf type='null'/><medium type='heterogeneous' name='interior' id='smoke'>
<volume type='gridvolume' name='sigma_t'><string name='filename' value='{os.path.basename(path)}'/></volume>
{medium_albedo}</medium></shape></scene>"""
    return ctx.load_scene_string(xml, base_dir=tmp)


def test_grid_layout_dense_and_blocks(tmp):
    rng = np.random.default_rng(2)
    res = 12  # not a multiple of the brick size
    dens = rng.uniform(0.5, 3.0, (res, res + 2, res + 4)).astype(np.float32)  # (z, y, x)
    sc = _cloud(tmp, dens, res)
    p = sc.param("smoke.sigma_t.data")
    l = p.layout
    assert p.kind == "grid" and l.channels == 1 and l.res == (res + 4, res + 2, res), l.res
    # every brick holds data: stored densely, data is the (z, y, x) array itself
    assert l.dense and l.shape == dens.shape and p.data.shape == dens.shape and p.blocks() is None
    check_close(p.data, dens, 0, "data is the file's (z, y, x) array")
    check_close(p.dense(), dens, 0, "dense() is the file's (z, y, x) array")
    # voxel centres: (x + 0.5) / res_x of the unit cube (Mitsuba's convention)
    m = l.voxel_to_world()
    z, y, x = 3, 5, 7
    w = m @ np.array([z, y, x, 1.0])
    check_close(w[:3], [(x + 0.5) / (res + 4), (y + 0.5) / (res + 2), (z + 0.5) / res], 1e-6, "voxel_to_world")
    view = p.data
    assert view.ctypes.data == lib.pbdr_param_data(p.handle)
    assert view[z, y, x] == dens[z, y, x]
    view[z, y, x] = 9.0  # through the zero-copy view
    p.changed()
    assert p.dense()[z, y, x] == 9.0 and p.data[z, y, x] == 9.0
    # set_dense writes the stored voxels: the render equals a scene loaded with them
    new = dens * 0.5
    p.set_dense(new)
    ref = _cloud(os.path.join(tmp), new, res).render(spp=4, seed=2)
    check_close(sc.render(spp=4, seed=2), ref, 1e-6, "set_dense then render")
    p.enable_grad()
    img = sc.render(spp=4, seed=3)
    sc.adjoint(np.ones_like(img), spp=4, seed=4)
    gd = p.dense(grad=True)
    assert gd.shape == dens.shape and np.abs(gd).sum() > 0 and np.isfinite(gd).all()
    assert p.grad.shape == dens.shape and p.grad.ctypes.data == lib.pbdr_param_grad(p.handle)
    check_close(gd.sum(), p.grad.sum(), 1e-4, "dense gradient holds every stored voxel's gradient")
    expect_raises(pbdr.InvalidArgumentError, sc.param("smoke.albedo.value").dense)


def test_adam_map_and_regularisers_reach_the_library(tmp):
    dens = np.full((8, 8, 8), 2.0, np.float32)
    dens[:, :, :4] = 0.0  # half the grid empty
    p = _cloud(tmp, dens, 8).param("smoke.sigma_t.data").enable_grad()
    opt = pbdr.Adam([p], lr=0.1, map="log", sparsity=1.0)
    p.grad[...] = 0.0  # no image term: the step is the sparsity prior's alone
    mass = p.data.sum()
    opt.step()
    assert p.data.sum() < mass and p.data.min() > 0, (mass, p.data.sum(), p.data.min())  # log: sigma > 0
    expect_raises(pbdr.InvalidArgumentError, pbdr.Adam, [p], map="cubic", contains="map")


def test_sparse_grid_set_dense_refuses_unstored_bricks(tmp):
    dens = np.zeros((16, 16, 16), np.float32)
    dens[:8, :8, :8] = 2.0  # one stored brick of eight
    sc = _cloud(tmp, dens, 16)
    p = sc.param("smoke.sigma_t.data")
    assert p.layout.brick_count == 1 and p.blocks() is None
    assert (p.layout.brick_index >= 0).sum() == 1
    check_close(p.dense(), dens, 0, "sparse dense()")
    bad = dens.copy()
    bad[12, 12, 12] = 1.0
    expect_raises(pbdr.InvalidArgumentError, p.set_dense, bad, contains="not stored")
    ok = dens * 3
    p.set_dense(ok)
    check_close(p.dense(), ok, 0, "set_dense within the stored brick")
    ref = sc.render(spp=4, seed=5)
    # make_dense: the same voxels as a (z, y, x) view over pbdr's storage, the same image
    p.make_dense()
    assert p.layout.dense and p.data.shape == dens.shape and p.blocks() is None
    check_close(p.data, ok, 0, "make_dense keeps every voxel (the unstored ones read the background)")
    check_close(sc.render(spp=4, seed=5), ref, 0, "make_dense leaves the image as it was")
    p.data[8:, 8:, 8:] = 4.0  # a brick that was not stored
    p.changed()
    assert np.abs(sc.render(spp=4, seed=5) - ref).max() > 0, "a write through the view reaches the render"
    o = p.layout.origin
    assert p.voxel_offset(o[0] + 3, o[1] + 4, o[2] + 5) == (5 * 16 + 4) * 16 + 3
    assert p.voxel_offset(o[0] - 1, o[1], o[2]) == -1
    # coarse to fine through the public API: a dense (z, y, x) grid of the new size, Adam's moments along
    p.enable_grad()
    adam = pbdr.Adam([p], lr=0.01)
    stale = pbdr.Adam([p], lr=0.01)
    p.resample((24, 20, 18), optimizer=adam)
    assert p.layout.dense and p.data.shape == (18, 20, 24) and p.grad.shape == (18, 20, 24)
    p.grad[...] = 0.5
    adam.step()
    expect_raises(pbdr.InvalidArgumentError, stale.step, contains="resampled without this optimiser")
    expect_raises(pbdr.InvalidArgumentError, p.resample, (24, 0, 18))
    q = _cloud(tmp, dens, 16).param("smoke.sigma_t.data")  # sparse again, its gradient enabled
    q.enable_grad()
    expect_raises(pbdr.InvalidArgumentError, q.make_dense, contains="before enabling its gradient")
    assert not q.layout.dense and q.data.shape == (1, 8, 8, 8)
    expect_raises(pbdr.InvalidArgumentError, sc.param("smoke.albedo.value").make_dense)


if __name__ == "__main__":
    run(globals())

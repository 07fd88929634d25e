"""pbdr.torch: the render as a torch.autograd.Function. One process (torch
takes seconds to import). Run from the build tree:
    PYTHONPATH=build/python PBDR_CLI=build/cli/pbdr python3 python/tests/test_torch.py
"""

import json
import os
import subprocess
import sys

import numpy as np

try:
    import torch
except ImportError as e:  # scripts/bootstrap installs python3-torch
    print("skip: %s" % e)
    os._exit(77)

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
sys.path.insert(0, os.path.join(HERE, "..", "..", "examples", "python"))
from harness import check_close, expect_raises, run  # noqa: E402

import pbdr  # noqa: E402
import pbdr.torch  # noqa: E402

torch.set_num_threads(1)

# Two walls sharing one BSDF at a right angle (light bounces between them,
# so the image is not linear in the albedo), under a sky and a sun.
CORNER = """<scene version='3.0.0'><default name='albedo' value='0.6, 0.4, 0.3'/>
<integrator type='path'><integer name='max_depth' value='4'/></integrator>
<sensor type='perspective'><float name='fov' value='50'/>
<transform name='to_world'><lookat origin='1.6, 1.2, 3' target='0, 0, 0' up='0,1,0'/></transform>
<film type='hdrfilm'><integer name='width' value='16'/><integer name='height' value='12'/></film></sensor>
<bsdf type='diffuse' id='wall'><rgb name='reflectance' value='$albedo'/></bsdf>
<shape type='rectangle' id='back'><ref id='wall'/></shape>
<shape type='rectangle' id='floor'><transform name='to_world'><rotate x='1' angle='-90'/>
<translate y='-1' z='1'/></transform><ref id='wall'/></shape>
<emitter type='constant'><rgb name='radiance' value='0.5'/></emitter>
<emitter type='directional'><vector name='direction' value='-0.3, -1, -0.6'/>
<rgb name='irradiance' value='3'/></emitter>
</scene>"""

ctx = pbdr.Context(threads=2)


def corner(**defines):
    return ctx.load_scene_string(CORNER, **defines)


def test_tensor_shares_pbdr_memory():
    sc = corner()
    p = sc.param("wall.reflectance.value")
    t = pbdr.torch.tensor(p)
    assert t.requires_grad and t.is_leaf and t.dtype == torch.float32
    assert t.data_ptr() == p.data.ctypes.data
    assert p.grad is not None, "tensor() enables the gradient"
    with torch.no_grad():
        t[0] = 0.125
    assert p.data[0] == 0.125, "a write through the tensor is a write to the scene"
    g = pbdr.torch.grad_tensor(p)
    assert g.data_ptr() == p.grad.ctypes.data


def test_forward_equals_pbdr_render_for_shared_and_copied_values():
    sc = corner()
    p = sc.param("wall.reflectance.value")
    t = pbdr.torch.tensor(p)
    img = pbdr.torch.render(sc, [p], [t], spp=4, seed=3)
    assert img.shape == (12, 16, 3) and img.requires_grad
    check_close(img.detach().numpy(), sc.render(spp=4, seed=3), 0, "forward = Scene.render")
    # a tensor of its own is copied into the parameter
    other = torch.tensor([0.2, 0.7, 0.1], requires_grad=True)
    img = pbdr.torch.render(sc, [p], [other], spp=4, seed=3)
    check_close(p.data, [0.2, 0.7, 0.1], 1e-7, "the value tensor is written into the scene")
    check_close(img.detach().numpy(), corner(albedo="0.2, 0.7, 0.1").render(spp=4, seed=3), 1e-6,
                "render of copied values")
    img.sum().backward()
    assert other.grad is not None and torch.all(other.grad > 0)


def test_errors_raise_pbdr_exceptions():
    sc = corner()
    p = sc.param("wall.reflectance.value")
    expect_raises(pbdr.InvalidArgumentError, pbdr.torch.render, sc, [p], [torch.zeros(3, dtype=torch.float64)],
                  contains="float32")
    expect_raises(pbdr.InvalidArgumentError, pbdr.torch.render, sc, [p], [torch.zeros(4)], contains="3 values")
    expect_raises(pbdr.InvalidArgumentError, pbdr.torch.render, sc, [p], [], contains="values")
    expect_raises(pbdr.NumericError, pbdr.torch.render, sc, [p], [torch.tensor([0.5, float("nan"), 0.5])])


def _pbdr_grad_cli(tmp, scene_path, target_path, params, spp, seed):
    out = os.path.join(tmp, "grad")
    cmd = [os.environ.get("PBDR_CLI", "pbdr"), "grad", scene_path, "--target", target_path, "--spp", str(spp),
           "--seed", str(seed), "--independent", "--quiet", "-o", out]
    for name in params:
        cmd += ["--param", name]
    r = subprocess.run(cmd, capture_output=True, text=True)
    assert r.returncode == 0, "%s: %s %s" % (" ".join(cmd), r.stdout, r.stderr)
    with open(os.path.join(out, "grad.json")) as f:
        return json.load(f)


def test_gradient_equals_pbdr_grad_cli(tmp):
    if not os.environ.get("PBDR_CLI"):
        raise AssertionError("PBDR_CLI (the path of the pbdr command) is not set")
    scene_path = os.path.join(tmp, "corner.xml")
    with open(scene_path, "w") as f:
        f.write(CORNER)
    target_path = os.path.join(tmp, "target.exr")
    ctx.write_image(target_path, corner(albedo="0.3, 0.5, 0.7").render(spp=32, seed=99))
    target = torch.from_numpy(ctx.read_image(target_path))
    spp, seed = 8, 5
    names = ["wall.reflectance.value", "back.vertex_positions"]
    cli = _pbdr_grad_cli(tmp, scene_path, target_path, names, spp, seed)
    sc = corner()
    params = [sc.param(n) for n in names]
    values = [pbdr.torch.tensor(p) for p in params]
    # pbdr grad --independent: the primal with seed S, the adjoint with S + 1 (the default here;
    # without --independent pbdr grad's adjoint replays the primal's paths instead)
    img = pbdr.torch.render(sc, params, values, spp=spp, seed=seed)
    loss = ((img - target) ** 2).mean()
    loss.backward()
    entries = cli["params"] if "params" in cli else cli
    check_close(loss.item(), cli["loss"], 1e-5, "loss")
    albedo = entries[names[0]]
    check_close(values[0].grad.numpy(), albedo["value"], 1e-4, "albedo gradient vs pbdr grad")
    vsum = values[1].grad.numpy().reshape(-1, 3).sum(axis=0)
    check_close(vsum, entries[names[1]]["sum"], 1e-3, "vertex gradient (sum per axis) vs pbdr grad")
    assert np.abs(values[0].grad.numpy()).min() > 0


def test_finite_differences_agree_within_noise():
    """A gradcheck-style check of J^T w against finite differences of
    <w, E[image]> along a random direction, both sides averaged over seeds
    with their noise bounded (common random numbers for the differences)."""
    sc = corner()
    p = sc.param("wall.reflectance.value")
    t = pbdr.torch.tensor(p)
    base = p.data.copy()
    rng = np.random.default_rng(7)
    w = torch.from_numpy(rng.uniform(0.5, 1.5, (12, 16, 3)).astype(np.float32))
    direction = np.array([0.6, -0.3, 0.75], np.float32)
    k, spp, h = 12, 8, 0.02
    adjoint, fd = [], []
    for s in range(k):
        t.grad = None
        img = pbdr.torch.render(sc, [p], [t], spp=spp, seed=100 + 2 * s)
        (img * w).sum().backward()
        adjoint.append(float(t.grad.numpy() @ direction))
        side = []
        for sign in (1, -1):
            with torch.no_grad():
                t[:] = torch.from_numpy(base + sign * h * direction)
            side.append(float((torch.from_numpy(sc.render(spp=spp, seed=500 + s)) * w).sum()))
            with torch.no_grad():
                t[:] = torch.from_numpy(base)
        fd.append((side[0] - side[1]) / (2 * h))
    p.changed()
    a, f = np.mean(adjoint), np.mean(fd)
    sa, sf = np.std(adjoint, ddof=1) / np.sqrt(k), np.std(fd, ddof=1) / np.sqrt(k)
    print("    adjoint %.5g +- %.2g, finite differences %.5g +- %.2g" % (a, sa, f, sf))
    assert sa < 0.05 * abs(a) and sf < 0.05 * abs(f), "too noisy to tell"
    assert abs(a - f) <= 4 * np.hypot(sa, sf) + 0.01 * abs(f), (a, f)


def test_grid_dense_is_differentiable_and_cloud_fit_converges():
    import fit_cloud
    first, last, first_err, err = fit_cloud.fit(iterations=24, n=8, quiet=True, threads=2)
    print("    image loss %.4g -> %.4g, grid RMSE %.3f -> %.3f" % (first, last, first_err, err))
    assert last < 0.7 * first and err < first_err, (first, last, first_err, err)


def test_grid_dense_gradient_reaches_stored_voxels_only(tmp):
    n = 12  # bricks padded past the extent
    pbdr.write_vol(os.path.join(tmp, "g.vol"), np.full((n, n, n), 1.5, np.float32))
    xml = """<scene version='3.0.0'><shape type='cube'><bsdf type='null'/>
<medium type='heterogeneous' name='interior' id='smoke'><volume type='gridvolume' name='sigma_t'>
<string name='filename' value='g.vol'/></volume></medium></shape></scene>"""
    sc = ctx.load_scene_string(xml, base_dir=tmp)
    p = sc.param("smoke.sigma_t.data")
    t = pbdr.torch.tensor(p)
    dense = pbdr.torch.grid_dense(p, t)
    assert tuple(dense.shape) == (n, n, n)
    check_close(dense.detach().numpy(), p.dense(), 0, "grid_dense = Param.dense")
    dense.sum().backward()
    g = t.grad.numpy()
    assert g.sum() == n ** 3 and set(np.unique(g)) <= {0.0, 1.0}, "ones in the extent, zeros in the padding"


if __name__ == "__main__":
    run(globals())

"""Fits a small cloud's density grid to three views of a target cloud with
PyTorch's Adam, pbdr rendering inside the PyTorch graph
(pbdr.torch.render), plus a total-variation term written in PyTorch.

    PYTHONPATH=build/python python3 examples/python/fit_cloud.py [iterations]

The grid tensor is pbdr's own voxel storage (pbdr.torch.tensor: no copy),
so PyTorch's optimiser updates the scene in place. Prints the image loss
and the grid's error before and after, and the time spent per iteration
outside pbdr's passes; exits 0 when both fell."""

import os
import sys
import tempfile
import time

import numpy as np
import torch

import pbdr
import pbdr.torch

# Three views of a unit-cube medium lit by a sky and a sun.
SCENE = """<scene version='3.0.0'><default name='res' value='24'/>
<integrator type='volpath'><integer name='max_depth' value='6'/></integrator>
{sensors}
<emitter type='constant'><rgb name='radiance' value='0.4, 0.5, 0.7'/></emitter>
<emitter type='directional'><vector name='direction' value='-0.5, -1, -0.3'/>
<rgb name='irradiance' value='4, 3.8, 3.4'/></emitter>
<shape type='cube'><transform name='to_world'><scale value='0.5'/><translate x='0.5' y='0.5' z='0.5'/></transform>
<bsdf type='null'/><medium type='heterogeneous' name='interior' id='smoke'>
<volume type='gridvolume' name='sigma_t'><string name='filename' value='$grid'/></volume>
<float name='albedo' value='0.8'/></medium></shape></scene>"""
SENSOR = """<sensor type='perspective'><float name='fov' value='40'/>
<transform name='to_world'><lookat origin='{o}' target='0.5, 0.5, 0.5' up='{up}'/></transform>
<film type='hdrfilm'><integer name='width' value='$res'/><integer name='height' value='$res'/></film></sensor>"""
VIEWS = [("0.5, 0.5, 2.6", "0, 1, 0"), ("2.6, 0.5, 0.5", "0, 1, 0"), ("0.5, 2.6, 0.5", "0, 0, 1")]


def target_density(n):
    """Two soft blobs in an n^3 grid (z, y, x), densities up to about 12."""
    c = (np.arange(n) + 0.5) / n
    z, y, x = np.meshgrid(c, c, c, indexing="ij")
    a = np.exp(-((x - 0.38) ** 2 + (y - 0.45) ** 2 + (z - 0.5) ** 2) / 0.02)
    b = np.exp(-((x - 0.68) ** 2 + (y - 0.6) ** 2 + (z - 0.45) ** 2) / 0.01)
    return (12 * a + 9 * b).astype(np.float32)


def image_loss(scene, targets, spp=64):
    """The views' mean squared error at a higher sample count than the
    fit's (whose own losses are mostly Monte Carlo noise)."""
    return float(np.mean([np.mean((scene.render(spp=spp, seed=5000 + v, sensor=v) - t.numpy()) ** 2)
                          for v, t in enumerate(targets)]))


def fit(iterations=40, n=8, res=24, spp=8, lr=0.5, init=1.0, tv=1e-4, threads=None, quiet=False):
    ctx = pbdr.Context(threads=threads)
    xml = SCENE.format(sensors="\n".join(SENSOR.format(o=o, up=up) for o, up in VIEWS))
    with tempfile.TemporaryDirectory() as tmp:
        truth = target_density(n)
        pbdr.write_vol(os.path.join(tmp, "target.vol"), truth)
        pbdr.write_vol(os.path.join(tmp, "init.vol"), np.full((n, n, n), init, np.float32))
        reference = ctx.load_scene_string(xml, base_dir=tmp, grid="target.vol", res=res)
        targets = [torch.from_numpy(reference.render(spp=64, seed=1000 + v, sensor=v)) for v in range(len(VIEWS))]
        scene = ctx.load_scene_string(xml, base_dir=tmp, grid="init.vol", res=res)
    p = scene.param("smoke.sigma_t.data")
    sigma = pbdr.torch.tensor(p)  # (z, y, x) over pbdr's storage: a constant grid is stored densely
    opt = torch.optim.Adam([sigma], lr=lr)
    first_err = np.sqrt(np.mean((p.dense() - truth) ** 2))
    first = image_loss(scene, targets)
    wall = native = 0.0
    stats = {}
    for it in range(iterations):
        t0 = time.perf_counter()
        opt.zero_grad()
        loss = 0.0
        for v in range(len(VIEWS)):
            img = pbdr.torch.render(scene, [p], [sigma], spp=spp, seed=10 * it + 2 * v, sensor=v, stats=stats)
            loss = loss + ((img - targets[v]) ** 2).mean()
        dense = pbdr.torch.grid_dense(p, sigma)
        smooth = sum((dense.diff(dim=a) ** 2).sum() for a in range(3))
        (loss + tv * smooth).backward()
        opt.step()
        with torch.no_grad():
            sigma.clamp_(min=0.0)  # densities stay non-negative
        wall += time.perf_counter() - t0
    last = image_loss(scene, targets)
    native = stats.get("render_seconds", 0.0) + stats.get("adjoint_seconds", 0.0)
    err = np.sqrt(np.mean((p.dense() - truth) ** 2))
    if not quiet:
        print("image loss (64 spp) %.4g -> %.4g (%.1fx lower); grid RMSE %.3f -> %.3f" % (first, last, first / last,
                                                                               first_err, err))
        print("per iteration (%d views): %.2f ms, of which %.2f ms outside pbdr's render and adjoint passes"
              % (len(VIEWS), 1e3 * wall / iterations, 1e3 * (wall - native) / iterations))
    return first, last, first_err, err


if __name__ == "__main__":
    torch.set_num_threads(1)  # PyTorch's idle threads would spin against pbdr's
    first, last, first_err, err = fit(int(sys.argv[1]) if len(sys.argv) > 1 else 40)
    sys.exit(0 if last < first and err < first_err else 1)

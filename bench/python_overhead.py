"""The time Python adds to an optimisation step. Every call into libpbdr
is timed (a wrapper around each ctypes function); per iteration the
report gives the step's wall time, the part spent in libpbdr (render,
adjoint, loss, Adam, parameter validation), and the rest: the Python
package's own work (argument handling, the copy of d loss / d image into
a pbdr image, NumPy views) for the NumPy loops; for the PyTorch loops the
binding's share (the pbdr.torch.render call -- its settings, autograd's
apply, the forward pass -- and the backward pass, outside libpbdr) and
PyTorch's (the loss, the rest of autograd, torch's Adam and the clamp)
separately.

    PYTHONPATH=build/python python3 bench/python_overhead.py [iterations]
"""

import os
import sys
import tempfile
import time

import numpy as np

import pbdr

CLOUD = """<scene version='3.0.0'><integrator type='volpath'><integer name='max_depth' value='8'/></integrator>
<sensor type='perspective'><float name='fov' value='40'/>
<transform name='to_world'><lookat origin='0.5, 0.6, 2.2' target='0.5, 0.5, 0.5' up='0, 1, 0'/></transform>
<film type='hdrfilm'><integer name='width' value='$res'/><integer name='height' value='$res'/></film></sensor>
<emitter type='constant'><rgb name='radiance' value='0.4, 0.5, 0.7'/></emitter>
<emitter type='directional'><vector name='direction' value='-0.5, -1, -0.3'/>
<rgb name='irradiance' value='4'/></emitter>
<shape type='cube'><transform name='to_world'><scale value='0.5'/><translate x='0.5' y='0.5' z='0.5'/></transform>
<bsdf type='null'/><medium type='heterogeneous' name='interior' id='smoke'>
<volume type='gridvolume' name='sigma_t'><string name='filename' value='$grid'/></volume>
<float name='albedo' value='0.8'/></medium></shape></scene>"""

TEXTURE = """<scene version='3.0.0'><integrator type='path'><integer name='max_depth' value='2'/></integrator>
<sensor type='perspective'><float name='fov' value='40'/>
<transform name='to_world'><lookat origin='0,0,2.8' target='0,0,0' up='0,1,0'/></transform>
<film type='hdrfilm'><integer name='width' value='$res'/><integer name='height' value='$res'/></film></sensor>
<shape type='rectangle'><bsdf type='diffuse' id='wall'><texture type='bitmap' name='reflectance'>
<string name='filename' value='$tex'/><boolean name='raw' value='true'/></texture></bsdf></shape>
<emitter type='constant'><rgb name='radiance' value='1'/></emitter></scene>"""


class Clock:
    """Seconds spent inside libpbdr's functions, summed."""
    native = 0.0


def _timed(f):
    def call(*args):
        t0 = time.perf_counter()
        try:
            return f(*args)
        finally:
            Clock.native += time.perf_counter() - t0
    return call


for _name, _, _ in pbdr._lib._SIGNATURES:
    setattr(pbdr.lib, _name, _timed(getattr(pbdr.lib, _name)))


def numpy_loop(scene, param, target, iterations, spp):
    adam = pbdr.Adam([param.enable_grad()], lr=0.02)
    Clock.native = 0.0
    t0 = time.perf_counter()
    for it in range(iterations):
        img = scene.render(spp=spp, seed=2 * it)
        _, dimg = pbdr.loss("l2", img, target)
        scene.zero_grad()
        scene.adjoint(dimg, spp=spp, seed=2 * it + 1)
        adam.step()
    wall = time.perf_counter() - t0
    return wall / iterations, Clock.native / iterations, None


def torch_loop(scene, param, target, iterations, spp, hi=None):
    import torch
    import pbdr.torch
    t = pbdr.torch.tensor(param)
    opt = torch.optim.Adam([t], lr=0.02)
    target = torch.from_numpy(target)
    binding = [0.0]
    render, backward = pbdr.torch.render, pbdr.torch.Render.backward

    def timed(f):
        def call(*args, **kwargs):
            t0 = time.perf_counter()
            try:
                return f(*args, **kwargs)
            finally:
                binding[0] += time.perf_counter() - t0
        return call
    # the whole pbdr.torch.render call (its settings, autograd's apply, the
    # forward pass) and the backward pass
    pbdr.torch.render, pbdr.torch.Render.backward = timed(render), staticmethod(timed(backward))
    Clock.native = 0.0
    t0 = time.perf_counter()
    for it in range(iterations):
        opt.zero_grad()
        img = pbdr.torch.render(scene, [param], [t], spp=spp, seed=2 * it)
        ((img - target) ** 2).mean().backward()
        opt.step()
        with torch.no_grad():
            t.clamp_(min=0.0, max=hi)  # within the parameter's range (an albedo's is [0, 1])
    wall = time.perf_counter() - t0
    pbdr.torch.render, pbdr.torch.Render.backward = render, staticmethod(backward)
    return wall / iterations, Clock.native / iterations, (binding[0] - Clock.native) / iterations


def report(name, step, native, binding):
    if binding is None:
        print("%-46s step %8.2f ms  libpbdr %8.2f ms  Python %6.3f ms (%.2f %%)"
              % (name, 1e3 * step, 1e3 * native, 1e3 * (step - native), 100 * (step - native) / step), flush=True)
    else:
        rest = step - native - binding
        print("%-46s step %8.2f ms  libpbdr %8.2f ms  pbdr.torch %6.3f ms (%.2f %%)  PyTorch %6.2f ms (%.1f %%)"
              % (name, 1e3 * step, 1e3 * native, 1e3 * binding, 100 * binding / step, 1e3 * rest,
                 100 * rest / step), flush=True)


def main():
    iterations = int(sys.argv[1]) if len(sys.argv) > 1 else 10
    ctx = pbdr.Context()
    with tempfile.TemporaryDirectory() as tmp:
        # a tiny scene: the fixed cost of the Python calls themselves
        tiny = TEXTURE.replace("<texture type='bitmap' name='reflectance'>\n<string name='filename' value='$tex'/>"
                               "<boolean name='raw' value='true'/></texture>", "<rgb name='reflectance' value='0.5'/>")
        sc = ctx.load_scene_string(tiny, res=2)
        target = np.zeros((2, 2, 3), np.float32)
        report("2x2 image, 1 spp (fixed cost)", *numpy_loop(sc, sc.param("wall.reflectance.value"), target,
                                                            200, 1))
        # a 512^2 texture (786k values) seen at 128^2
        tex = np.random.default_rng(0).uniform(0.2, 0.8, (512, 512, 3)).astype(np.float32)
        ctx.write_image(os.path.join(tmp, "tex.exr"), tex)
        sc = ctx.load_scene_string(TEXTURE, base_dir=tmp, tex="tex.exr", res=128)
        target = sc.render(spp=16, seed=99) * 0.8
        p = sc.param("wall.reflectance.data")
        report("texture 512^2 x3, 128^2 image, 4 spp", *numpy_loop(sc, p, target, iterations, 4))
        # a 128^3 grid (2.1M voxels) seen at 64^2
        c = (np.arange(128) + 0.5) / 128
        z, y, x = np.meshgrid(c, c, c, indexing="ij")
        dens = (8 * np.exp(-((x - 0.5) ** 2 + (y - 0.5) ** 2 + (z - 0.5) ** 2) / 0.05) + 0.5).astype(np.float32)
        pbdr.write_vol(os.path.join(tmp, "cloud.vol"), dens)
        sc = ctx.load_scene_string(CLOUD, base_dir=tmp, grid="cloud.vol", res=64)
        target = sc.render(spp=16, seed=99) * 0.9
        p = sc.param("smoke.sigma_t.data")
        report("grid 128^3, 64^2 image, 4 spp (NumPy)", *numpy_loop(sc, p, target, iterations, 4))
        try:
            import torch  # noqa: F401
        except ImportError:
            print("(no torch: PyTorch loops skipped)")
            return
        torch.set_num_threads(2)
        report("grid 128^3, 64^2 image, 4 spp (PyTorch)", *torch_loop(sc, p, target, iterations, 4))
        sc = ctx.load_scene_string(TEXTURE, base_dir=tmp, tex="tex.exr", res=128)
        report("texture 512^2 x3, 128^2 image, 4 spp (PyTorch)",
               *torch_loop(sc, sc.param("wall.reflectance.data"), np.full((128, 128, 3), 0.4, np.float32),
                           iterations, 4, hi=1.0))


if __name__ == "__main__":
    main()

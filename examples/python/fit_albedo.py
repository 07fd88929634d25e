"""Fits a wall's albedo to a target image with NumPy and pbdr's Adam: the
Python twin of examples/fit_albedo.c.

    PYTHONPATH=build/python python3 examples/python/fit_albedo.py

Prints the loss before and after and the time Python spends per iteration
outside pbdr's render and adjoint passes; exits 0 when the loss fell at
least 10x."""

import sys
import time

import pbdr

# A diffuse wall with id "wall" under a uniform sky; $albedo sets its colour.
SCENE = """<scene version='3.0.0'><default name='albedo' value='0.8, 0.8, 0.8'/><default name='res' value='32'/>
<integrator type='path'><integer name='max_depth' value='3'/></integrator>
<sensor type='perspective'><float name='fov' value='40'/>
<transform name='to_world'><lookat origin='0,0,3' target='0,0,0' up='0,1,0'/></transform>
<film type='hdrfilm'><integer name='width' value='$res'/><integer name='height' value='$res'/></film></sensor>
<shape type='rectangle'><bsdf type='diffuse' id='wall'><rgb name='reflectance' value='$albedo'/></bsdf></shape>
<emitter type='constant'><rgb name='radiance' value='1'/></emitter></scene>"""


def fit(iterations=60, spp=8, res=32, threads=None, quiet=False):
    ctx = pbdr.Context(threads=threads)
    target = ctx.load_scene_string(SCENE, albedo="0.2, 0.5, 0.35", res=res).render(spp=256, seed=1)
    scene = ctx.load_scene_string(SCENE, res=res)
    albedo = scene.param("wall.reflectance.value").enable_grad()
    adam = pbdr.Adam([albedo], lr=0.05)
    first = None
    wall = native = 0.0
    for it in range(iterations):
        t0 = time.perf_counter()
        # The loop: render, loss and its image gradient, adjoint pass, Adam step.
        stats = {}
        img = scene.render(spp=spp, seed=10 + 2 * it, stats=stats)
        loss, dimg = pbdr.loss("l2", img, target)
        scene.zero_grad()
        astats = scene.adjoint(dimg, spp=spp, seed=11 + 2 * it)
        adam.step()
        wall += time.perf_counter() - t0
        native += stats["seconds"] + astats["seconds"]
        first = loss if first is None else first
    a = albedo.data
    if not quiet:
        print("loss %.3g -> %.3g (%.0fx lower); albedo %.3f %.3f %.3f (target 0.2 0.5 0.35)"
              % (first, loss, first / loss, a[0], a[1], a[2]))
        print("per iteration: %.3f ms, of which %.3f ms outside pbdr's render and adjoint passes "
              "(Python, the loss and Adam)" % (1e3 * wall / iterations, 1e3 * (wall - native) / iterations))
    return first, loss, a.copy()


if __name__ == "__main__":
    first, last, _ = fit()
    sys.exit(0 if last * 10 <= first else 1)

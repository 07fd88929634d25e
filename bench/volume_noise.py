"""Render noise per unit time in media: the pixel variance of 8-spp images
of the cloud demo's held-out view (demos/cloud/test.xml) over independent
seeds, on its starting grid and on its truth, with the CPU time of the
renders (all threads). Variance x time is the figure of merit (lower is
better); compare builds by running each in turn (interleave the runs on a
loaded machine).

    PYTHONPATH=build/python python3 bench/volume_noise.py [seeds] [res]
"""

import os
import subprocess
import sys
import tempfile
import time

import numpy as np

import pbdr

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def main():
    seeds = int(sys.argv[1]) if len(sys.argv) > 1 else 12
    res = sys.argv[2] if len(sys.argv) > 2 else "48"
    build = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(pbdr.__file__))))
    ctx = pbdr.Context()
    with tempfile.TemporaryDirectory() as data:
        subprocess.run([os.path.join(build, "demos", "demo-cloud-gen"), data], check=True, capture_output=True)
        for name in ("init.vol", "truth.vdb"):
            scene = ctx.load_scene(os.path.join(ROOT, "demos", "cloud", "test.xml"), data=data,
                                   grid=os.path.join(data, name), res=res)
            scene.render(spp=1, seed=1)  # majorants built outside the timing
            t0 = time.process_time()
            images = np.stack([scene.render(spp=8, seed=1000 + s).copy() for s in range(seeds)])
            cpu = (time.process_time() - t0) / seeds
            var = images.var(axis=0, ddof=1).mean()
            print("%-10s pixel variance %.4g, CPU %.1f ms per 8-spp image, variance x time %.3g, mean %.5f"
                  % (name, var, 1e3 * cpu, var * cpu, images.mean()))


if __name__ == "__main__":
    main()

"""A pbdr render inside a PyTorch graph.

    import pbdr, pbdr.torch
    p = scene.param("smoke.sigma_t.data").enable_grad()
    sigma = pbdr.torch.tensor(p)                  # a leaf tensor over pbdr's own buffer
    opt = torch.optim.Adam([sigma], lr=0.05)
    for it in range(100):
        img = pbdr.torch.render(scene, [p], [sigma], spp=8, seed=2 * it)
        loss = ((img - target) ** 2).mean() + other_terms
        opt.zero_grad(); loss.backward(); opt.step()

The forward pass writes each value tensor into its parameter (nothing to
copy when the tensor is pbdr.torch.tensor(p), which shares the memory),
calls Param.changed() and renders; the image tensor shares pbdr's image
buffer. The backward pass runs pbdr_adjoint with the incoming image
gradient (seed adjoint_seed, by default seed + 1, so that the two passes'
noise is independent) and returns each parameter's gradient. Tensors must
be CPU float32.
"""

import numpy as np
import torch

from . import InvalidArgumentError
from ._lib import lib


def tensor(param, requires_grad=True):
    """A CPU float32 tensor sharing `param`'s data (no copy), with the
    shape of param.data; enables the parameter's gradient when it requires
    one. Optimisers updating it in place update the scene."""
    if requires_grad:
        param.enable_grad()
    t = torch.from_numpy(param.data)
    return t.requires_grad_(requires_grad)


def grad_tensor(param):
    """The parameter's gradient buffer as a tensor (shared, no copy)."""
    g = param.grad
    return None if g is None else torch.from_numpy(g)


def _shares(t, p):
    """Whether tensor t is the parameter's own buffer (as pbdr.torch.tensor
    makes it). Only addresses and sizes are compared: this runs twice per
    step right after a render has flushed the caches, so it touches little."""
    return (t.data_ptr() == lib.pbdr_param_data(p.handle) and t.dtype == torch.float32 and t.numel() == p.size
            and t.is_contiguous())


def _write(params, values, only_if_different=False):
    for p, v in zip(params, values):
        if _shares(v, p):
            if not only_if_different:
                p.changed()
            continue
        dst = p.data
        if only_if_different and np.array_equal(v.detach().reshape(dst.shape).numpy(), dst):
            continue
        src = v.detach()
        if src.dtype != torch.float32 or src.device.type != "cpu":
            raise InvalidArgumentError("pbdr.torch: the value of %r must be a CPU float32 tensor, not %s on %s"
                                       % (p.name, src.dtype, src.device))
        if src.numel() != dst.size:
            raise InvalidArgumentError("pbdr.torch: %r holds %d values, the tensor %d"
                                       % (p.name, dst.size, src.numel()))
        dst[...] = src.reshape(dst.shape).numpy()
        p.changed()


class Render(torch.autograd.Function):
    """render(scene, params, values, ...) as an autograd function: the
    first argument bundles the non-tensor settings."""

    @staticmethod
    def forward(ctx, settings, *values):
        scene, params = settings["scene"], settings["params"]
        for p, v in zip(params, values):
            if v.requires_grad and lib.pbdr_param_grad(p.handle) is None:
                p.enable_grad()
        _write(params, values)
        total = settings["stats"]
        stats = {} if total is not None else None
        img = scene.render(spp=settings["spp"], seed=settings["seed"], sensor=settings["sensor"], stats=stats)
        if total is not None:
            total["render_seconds"] = total.get("render_seconds", 0.0) + stats["seconds"]
        ctx.settings = settings
        ctx.save_for_backward(*values)
        return torch.from_numpy(img)

    @staticmethod
    def backward(ctx, grad_image):
        s = ctx.settings
        scene, params = s["scene"], s["params"]
        values = ctx.saved_tensors
        # Another forward pass may have written other values since (a
        # tensor sharing the parameter's memory cannot differ: autograd's
        # version check refuses in-place changes to saved tensors).
        _write(params, values, only_if_different=True)
        # Each needed gradient is written by pbdr straight into a fresh
        # tensor lent as the parameter's gradient buffer (no copy): autograd
        # may keep it as .grad or sum it with other nodes' while pbdr's own
        # buffer is zeroed and refilled by the next backward pass.
        c = scene.context
        fresh = {}
        for i, (p, v) in enumerate(zip(params, values)):
            if ctx.needs_input_grad[i + 1] and p.handle not in fresh:
                # In the value's own shape: a view (a reshape) would make
                # autograd copy it into .grad instead of taking it.
                t = torch.from_numpy(np.empty(tuple(v.shape), np.float32))  # (cheaper than torch.empty here)
                c._check(lib.pbdr_param_set_grad_buffer(c.handle, p.handle, t.data_ptr()), "pbdr.torch backward")
                fresh[p.handle] = (p, t)
        try:
            scene.zero_grad()
            stats = scene._adjoint(grad_image.detach().to(torch.float32).contiguous().numpy(), spp=s["adjoint_spp"],
                                   seed=s["adjoint_seed"], sensor=s["sensor"], **s["adjoint_options"])
        finally:
            for p, _ in fresh.values():
                lib.pbdr_param_set_grad_buffer(c.handle, p.handle, None)
        if s["stats"] is not None:
            s["stats"]["adjoint_seconds"] = s["stats"].get("adjoint_seconds", 0.0) + stats.seconds
        grads = tuple(fresh[p.handle][1] if ctx.needs_input_grad[i + 1] else None
                      for i, (p, v) in enumerate(zip(params, values)))
        fresh.clear()
        return (None,) + grads


def render(scene, params, values, spp=None, seed=None, sensor=0, adjoint_spp=None, adjoint_seed=None, stats=None,
           **adjoint_options):
    """Renders `scene` with params[i] set to values[i] (tensors): a float32
    (h, w, 3) tensor that back-propagates into the values. adjoint_spp:
    samples of the backward pass (None: spp); adjoint_seed None: seed + 1
    (seed None: the scene's seed and pbdr's adjoint default). Further
    keywords (method, density, boundary, edge_spp) go to Scene.adjoint. A
    dict passed as `stats` accumulates render_seconds and adjoint_seconds
    (the time spent in pbdr's passes)."""
    params, values = list(params), list(values)
    if len(params) != len(values):
        raise InvalidArgumentError("pbdr.torch.render: %d parameters but %d values" % (len(params), len(values)))
    if adjoint_seed is None:
        adjoint_seed = seed + 1 if seed is not None else 1
    settings = {"scene": scene, "params": params, "spp": spp, "seed": seed, "sensor": sensor,
                "adjoint_spp": adjoint_spp if adjoint_spp is not None else spp, "adjoint_seed": adjoint_seed,
                "adjoint_options": adjoint_options, "stats": stats}
    return Render.apply(settings, *values)


def grid_dense(param, values):
    """A differentiable dense (z, y, x[, c]) view of a grid parameter's
    tensor (e.g. for a smoothness term): the tensor itself for a densely
    stored grid, else a gather through the layout's brick index (voxels not
    stored read the background)."""
    l = param.layout
    if l is None:
        raise InvalidArgumentError("%r is not a grid" % param.name)
    if l.dense:
        return values.reshape(l.shape)  # the storage already is the (z, y, x[, c]) array
    idx = torch.from_numpy(param._dense_index())
    flat = values.reshape(-1, l.channels)
    bg = torch.from_numpy(np.asarray(l.background, np.float32))
    out = torch.where((idx >= 0)[..., None], flat[idx.clamp(min=0)], bg)
    return out.reshape(l.shape)

"""pbdr from Python: the C API of libpbdr through ctypes, with NumPy views.

    import pbdr
    ctx = pbdr.Context()
    scene = ctx.load_scene("scene.xml", spp="16", res="64")   # keywords are -D defines
    p = scene.param("red.reflectance.value")                  # Mitsuba traverse() key
    p.data[...] = 0.5; p.changed()                            # a writable view of pbdr's values
    p.enable_grad()
    img = scene.render(spp=16, seed=0)                        # float32 (h, w, 3), pbdr's own buffer
    loss, dimg = pbdr.loss("l2", img, target)
    scene.zero_grad(); scene.adjoint(dimg, spp=16, seed=1)
    p.grad                                                    # a view of pbdr's gradient buffer

Parameter values and gradients are never copied: ``Param.data`` and
``Param.grad`` are NumPy arrays over the scene's own memory (textures
``(h, w, c)``, vertex positions ``(n, 3)``, colours ``(3,)``; grids are
stored sparsely in bricks, see ``Param.data`` and ``Param.dense``). Write
through them, then call ``Param.changed()``. They stay valid as long as any
of them (or the scene) is referenced. Every failing call raises an
``pbdr.Error`` subclass carrying ``pbdr_last_error``'s message.

``pbdr.torch`` (imported separately) puts a render inside a PyTorch graph.
"""

import ctypes
import os
import weakref

import numpy as np

from . import _lib
from ._lib import lib

__all__ = ["Context", "Scene", "Param", "GridLayout", "Adam", "loss", "version", "write_vol", "Error",
           "InvalidArgumentError", "ParamNotFoundError", "FileError", "ParseError", "UnsupportedError", "LimitError",
           "OutOfMemoryError", "NumericError", "InternalError"]


def version():
    """The loaded library's version as (major, minor, patch)."""
    v = lib.pbdr_version()
    return (v // 10000, v // 100 % 100, v % 100)


# ------------------------------------------------------------------ errors

class Error(Exception):
    """A pbdr call failed; str() is pbdr_last_error's message, .status the
    pbdr_status name ("parse", "numeric", ...)."""

    status = "error"

    def __init__(self, message):
        super().__init__(message)
        self.message = message

    def __str__(self):
        return self.message


class InvalidArgumentError(Error, ValueError):
    status = "invalid_argument"


class ParamNotFoundError(InvalidArgumentError, KeyError):
    """No parameter has the key (a KeyError too)."""


class FileError(Error, OSError):
    status = "io"

    def __init__(self, message):
        Error.__init__(self, message)


class ParseError(Error, ValueError):
    status = "parse"


class UnsupportedError(Error, NotImplementedError):
    status = "unsupported"


class LimitError(Error):
    status = "limit"


class OutOfMemoryError(Error, MemoryError):
    status = "out_of_memory"


class NumericError(Error, ArithmeticError):
    status = "numeric"


class InternalError(Error, RuntimeError):
    status = "internal"


_ERRORS = {1: InvalidArgumentError, 2: FileError, 3: ParseError, 4: UnsupportedError, 5: LimitError,
           6: OutOfMemoryError, 7: NumericError, 8: InternalError}


def _raise(ctx_handle, status, what, cls=None):
    message = lib.pbdr_last_error(ctx_handle).decode("utf-8", "replace") if ctx_handle else ""
    if not message:
        message = "%s: %s" % (what, lib.pbdr_status_string(status).decode())
    raise (cls or _ERRORS.get(status, Error))(message)


def _check(ctx_handle, status, what, cls=None):
    if status != _lib.OK:
        _raise(ctx_handle, status, what, cls)


# ------------------------------------------------------------ NumPy views

class _Buffer:
    """pbdr-owned floats as seen by NumPy (the array interface), keeping
    their owner alive as long as any array over them lives."""

    def __init__(self, address, shape, owner, strides=None):
        self.__array_interface__ = {"data": (address, False), "shape": tuple(int(n) for n in shape),
                                    "typestr": "<f4", "version": 3, "strides": strides}
        self._owner = owner


def _view(address, shape, owner, strides=None):
    # (0 in shape, not np.prod: NumPy's reductions cost ~75 us with caches
    # cold after a render, a tenth of pbdr.torch's whole step overhead)
    if 0 in shape or not address:
        return np.zeros(shape, np.float32)
    return np.asarray(_Buffer(address, shape, owner, strides))


class _Image:
    """A pbdr_image owned by Python: released when its last view is gone."""

    def __init__(self, ctx, handle):
        self._ctx = ctx      # the context outlives its images
        self.handle = handle

    def array(self):
        h = lib.pbdr_image_height(self.handle)
        w = lib.pbdr_image_width(self.handle)
        c = lib.pbdr_image_channels(self.handle)
        return _view(lib.pbdr_image_data(self.handle), (h, w, c), self)

    def __del__(self):
        if self.handle and lib is not None:
            lib.pbdr_image_release(self.handle)
            self.handle = None


def _as_image_array(a, what, channels=(1, 2, 3, 4)):
    a = np.asarray(a)
    if a.ndim == 2:
        a = a[:, :, None]
    if a.ndim != 3 or a.shape[2] not in channels or a.shape[0] < 1 or a.shape[1] < 1:
        raise InvalidArgumentError("%s: expected an image of shape (height, width, %s), got %s"
                                   % (what, "|".join(str(c) for c in channels), a.shape))
    return np.ascontiguousarray(a, dtype=np.float32)


# ----------------------------------------------------------------- context

class Context:
    """A pbdr context: the thread pool and error channel every call uses.

    threads: rendering threads (None or 0: all cores). max_grid_bytes: the
    most memory one grid read from a file may take (None: half the memory).
    """

    def __init__(self, threads=None, max_grid_bytes=None):
        o = _lib.ContextOptions.new()
        lib.pbdr_context_options_init_size(ctypes.byref(o), ctypes.sizeof(o))
        o.threads = int(threads or 0)
        o.max_grid_bytes = int(max_grid_bytes or 0)
        handle = ctypes.c_void_p()
        st = lib.pbdr_context_create(ctypes.byref(o), ctypes.byref(handle))
        if st != _lib.OK:
            _raise(None, st, "pbdr.Context(threads=%r, max_grid_bytes=%r)" % (threads, max_grid_bytes))
        self.handle = handle.value

    def __del__(self):
        if getattr(self, "handle", None) and lib is not None:
            lib.pbdr_context_release(self.handle)
            self.handle = None

    @property
    def last_error(self):
        """pbdr_last_error: the message of the last failed call ("" if none)."""
        return lib.pbdr_last_error(self.handle).decode("utf-8", "replace")

    def _check(self, status, what, cls=None):
        _check(self.handle, status, what, cls)

    # -- scenes

    def load_scene(self, path, defines=None, **kwargs):
        """Loads a Mitsuba 3 XML scene file. Keyword arguments (and the dict
        `defines`, for names that are not Python identifiers) are -D
        defines overriding the scene's <default>s: strings as given,
        numbers as written, sequences joined with ", "."""
        opts, keep = _scene_options(defines, kwargs)
        handle = ctypes.c_void_p()
        self._check(lib.pbdr_scene_load_file(self.handle, os.fsencode(path), ctypes.byref(opts),
                                             ctypes.byref(handle)), "load_scene(%r)" % (path,))
        del keep
        return Scene(self, handle.value)

    def load_scene_string(self, xml, base_dir=None, defines=None, **kwargs):
        """Loads a scene from an XML string; relative file names are
        resolved against base_dir (None: the current directory)."""
        opts, keep = _scene_options(defines, kwargs)
        handle = ctypes.c_void_p()
        self._check(lib.pbdr_scene_load_string(self.handle, xml.encode(),
                                               os.fsencode(base_dir) if base_dir is not None else None,
                                               ctypes.byref(opts), ctypes.byref(handle)), "load_scene_string")
        del keep
        return Scene(self, handle.value)

    # -- images

    def _new_image(self, a):
        """A new pbdr_image holding a copy of the (h, w, c) float32 array."""
        h, w, c = a.shape
        handle = ctypes.c_void_p()
        self._check(lib.pbdr_image_create(self.handle, w, h, c, ctypes.byref(handle)), "pbdr_image_create")
        img = _Image(self, handle.value)
        ctypes.memmove(lib.pbdr_image_data(img.handle), a.ctypes.data, a.nbytes)
        return img

    def read_image(self, path):
        """Reads an EXR (linear) or PNG (sRGB, linearised) file: float32 (h, w, c)."""
        handle = ctypes.c_void_p()
        self._check(lib.pbdr_image_read(self.handle, os.fsencode(path), ctypes.byref(handle)),
                    "read_image(%r)" % (path,))
        return _Image(self, handle.value).array()

    def write_image(self, path, image):
        """Writes (h, w, c) values: .exr as float32, .png as an 8-bit sRGB preview."""
        img = self._new_image(_as_image_array(image, "write_image"))
        self._check(lib.pbdr_image_write(self.handle, img.handle, os.fsencode(path)), "write_image(%r)" % (path,))

    def loss(self, kind, image, target):
        """(loss, d loss / d image) of an RGB image against a target of the
        same size; kind: "l2" (mean squared error), "l1" or "rel_l2"."""
        if kind not in _lib.LOSSES:
            raise InvalidArgumentError("loss %r: expected one of %s" % (kind, ", ".join(sorted(_lib.LOSSES))))
        a = self._new_image(_as_image_array(image, "loss: image", (3,)))
        b = self._new_image(_as_image_array(target, "loss: target", (3, 4)))
        value = ctypes.c_double()
        grad = ctypes.c_void_p()
        self._check(lib.pbdr_loss(self.handle, _lib.LOSSES[kind], a.handle, b.handle, ctypes.byref(value),
                                  ctypes.byref(grad)), "loss")
        return value.value, _Image(self, grad.value).array()

    # -- distributed (MPI)

    def distributed_init(self):
        """Initialises MPI if needed; returns (rank, size)."""
        rank, size = ctypes.c_int(), ctypes.c_int()
        self._check(lib.pbdr_distributed_init(self.handle, None, None, ctypes.byref(rank), ctypes.byref(size)),
                    "distributed_init")
        return rank.value, size.value

    def distributed_finalize(self):
        self._check(lib.pbdr_distributed_finalize(self.handle), "distributed_finalize")

    def distributed_sum(self, array):
        """Collective: replaces a C-contiguous float32 array, in place, by
        its sum over the processes."""
        if not isinstance(array, np.ndarray) or array.dtype != np.float32 or not array.flags.c_contiguous \
                or not array.flags.writeable:
            raise InvalidArgumentError("distributed_sum: expected a writable C-contiguous float32 array")
        self._check(lib.pbdr_distributed_sum(self.handle, array.ctypes.data_as(_lib.c_float_p), array.size),
                    "distributed_sum")

    def distributed_agree(self, ok=True):
        """Collective: raises on every process if `ok` is false on any (the
        lowest failing rank's message), else returns None. `ok` may also be
        an exception: its status is passed on."""
        status = _lib.OK
        if isinstance(ok, Error):
            status = next((k for k, v in _ERRORS.items() if v.status == ok.status), 8)
        elif not ok:
            status = 8
        self._check(lib.pbdr_distributed_agree(self.handle, status), "distributed_agree")


def _define_value(v):
    if isinstance(v, str):
        return v
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (list, tuple, np.ndarray)):
        return ", ".join(_define_value(x) for x in np.asarray(v).ravel().tolist())
    return repr(v) if isinstance(v, float) else str(v)


def _scene_options(defines, kwargs):
    items = list((defines or {}).items()) + list(kwargs.items())
    opts = _lib.SceneOptions.new()
    lib.pbdr_scene_options_init_size(ctypes.byref(opts), ctypes.sizeof(opts))
    strings = [(str(k).encode(), _define_value(v).encode()) for k, v in items]
    arr = (_lib.Define * max(len(strings), 1))()
    for i, (k, v) in enumerate(strings):
        arr[i].name, arr[i].value = k, v
    opts.defines = arr if strings else None
    opts.define_count = len(strings)
    return opts, (arr, strings)


# ------------------------------------------------------------------- scene

class SceneInfo:
    """What a scene holds (pbdr_scene_info)."""

    def __init__(self, i):
        for name, _ in _lib.SceneInfo._fields_[1:]:
            v = getattr(i, name)
            setattr(self, name, v.decode() if isinstance(v, bytes) else v)

    def __repr__(self):
        return "SceneInfo(%s)" % ", ".join("%s=%r" % (k, v) for k, v in self.__dict__.items())


class Scene:
    """A loaded scene (from Context.load_scene)."""

    def __init__(self, ctx, handle):
        self.context = ctx
        self.handle = handle
        # Params met so far, while the caller holds them (each holds the scene).
        self._params = weakref.WeakValueDictionary()
        self._dimg = None

    def __del__(self):
        if getattr(self, "handle", None) and lib is not None:
            lib.pbdr_scene_release(self.handle)
            self.handle = None

    @property
    def info(self):
        i = _lib.SceneInfo.new()
        self.context._check(lib.pbdr_scene_get_info(self.handle, ctypes.byref(i)), "scene info")
        return SceneInfo(i)

    def describe(self):
        """A multi-line description of the scene (shapes, emitters, sensors, memory)."""
        n = lib.pbdr_scene_describe(self.handle, None, 0)
        buf = ctypes.create_string_buffer(n + 1)
        lib.pbdr_scene_describe(self.handle, buf, n + 1)
        return buf.value.decode("utf-8", "replace")

    # -- parameters

    def _param_at(self, index):
        handle = lib.pbdr_scene_param(self.handle, index)
        p = self._params.get(handle)
        if p is None:
            info = _lib.ParamInfo.new()
            self.context._check(lib.pbdr_scene_param_info(self.handle, index, ctypes.byref(info)), "param info")
            p = self._params[handle] = Param(self, handle, info)
        return p

    def params(self):
        """Every parameter of the scene, in the registry's order."""
        return [self._param_at(i) for i in range(lib.pbdr_scene_param_count(self.handle))]

    def param_names(self):
        return [p.name for p in self.params()]

    def param(self, key):
        """The parameter with this Mitsuba key (or alias); ParamNotFoundError if none."""
        handle = ctypes.c_void_p()
        self.context._check(lib.pbdr_scene_find_param(self.context.handle, self.handle, key.encode(),
                                                      ctypes.byref(handle)), "param(%r)" % (key,), ParamNotFoundError)
        p = self._params.get(handle.value)
        if p is not None:
            return p
        for i in range(lib.pbdr_scene_param_count(self.handle)):
            if lib.pbdr_scene_param(self.handle, i) == handle.value:
                return self._param_at(i)
        raise InternalError("param(%r): the handle is not among the scene's parameters" % (key,))

    def __getitem__(self, key):
        return self.param(key)

    def zero_grad(self):
        """Zeroes every enabled gradient."""
        lib.pbdr_scene_zero_grad(self.handle)

    # -- render and adjoint

    def render(self, spp=None, seed=None, sensor=0, sample_first=0, sample_count=0, stats=None):
        """Renders a sensor: a float32 (h, w, 3) array over pbdr's image
        buffer. spp None: the scene's; seed None: the scene sampler's. A dict
        passed as `stats` receives seconds, samples and rays."""
        o = _lib.RenderOptions.new()
        lib.pbdr_render_options_init_size(ctypes.byref(o), ctypes.sizeof(o))
        o.sensor = int(sensor)
        o.spp = int(spp or 0)
        if seed is not None:
            o.seed, o.seed_set = int(seed), 1
        o.sample_first, o.sample_count = int(sample_first), int(sample_count)
        handle = ctypes.c_void_p()
        if stats is None:
            self.context._check(lib.pbdr_render(self.context.handle, self.handle, ctypes.byref(o),
                                                ctypes.byref(handle), None), "render")
        else:
            s = _lib.RenderStats.new()
            self.context._check(lib.pbdr_render(self.context.handle, self.handle, ctypes.byref(o),
                                                ctypes.byref(handle), ctypes.byref(s)), "render")
            stats.update(seconds=s.seconds, samples=s.samples, rays=s.rays)
        return _Image(self.context, handle.value).array()

    def adjoint(self, dimg, spp=None, seed=1, sensor=0, method="prb", density=None, boundary=True,
                edge_spp=0, sample_first=0, sample_count=0):
        """Back-propagates d loss / d image (the sensor's (h, w, 3)) through
        the renderer, adding d loss / d theta into every enabled gradient.
        Use a seed other than the render's. Returns the pass's statistics
        (seconds, rays, nonfinite, boundary_seconds, moving_dropped)."""
        s = self._adjoint(dimg, spp, seed, sensor, method, density, boundary, edge_spp, sample_first, sample_count)
        return {name: getattr(s, name) for name, _ in _lib.AdjointStats._fields_[1:]}

    def grad_step(self, target, loss="l2", weight=1.0, spp=None, seed=1, sensor=0, method="prb", density=None,
                  boundary=True, edge_spp=0, sample_first=0, sample_count=0):
        """One gradient step in fewer walks than render + loss + adjoint
        (pbdr_grad_step): renders the sensor with `seed`, takes the loss
        against `target` and adds weight * d loss / d theta into every
        enabled gradient; PRB replays the render's own paths, each sample
        carrying the loss's gradient at the image without it (unbiased).
        Returns (weight * loss, image, statistics)."""
        if loss not in _lib.LOSSES:
            raise InvalidArgumentError("grad_step: loss %r: expected one of %s" % (loss, ", ".join(sorted(_lib.LOSSES))))
        t = self.context._new_image(_as_image_array(target, "grad_step: target", (3, 4)))
        o = self._adjoint_options("grad_step", spp, seed, sensor, method, density, boundary, edge_spp,
                                  sample_first, sample_count)
        value = ctypes.c_double()
        handle = ctypes.c_void_p()
        s = _lib.AdjointStats.new()
        self.context._check(lib.pbdr_grad_step(self.context.handle, self.handle, ctypes.byref(o), _lib.LOSSES[loss],
                                               t.handle, float(weight), ctypes.byref(value), ctypes.byref(handle),
                                               ctypes.byref(s)), "grad_step")
        image = _Image(self.context, handle.value).array()
        return value.value, image, {name: getattr(s, name) for name, _ in _lib.AdjointStats._fields_[1:]}

    def _adjoint_options(self, what, spp, seed, sensor, method, density, boundary, edge_spp, sample_first,
                         sample_count):
        if method not in _lib.METHODS:
            raise InvalidArgumentError("%s: method %r is not one of %s" % (what, method, ", ".join(_lib.METHODS)))
        if density is not None and density not in _lib.DENSITY_ESTIMATORS:
            raise InvalidArgumentError("%s: density %r is not one of %s"
                                       % (what, density, ", ".join(_lib.DENSITY_ESTIMATORS)))
        o = _lib.AdjointOptions.new()
        lib.pbdr_adjoint_options_init_size(ctypes.byref(o), ctypes.sizeof(o))
        o.sensor, o.spp, o.seed = int(sensor), int(spp or 0), int(seed)
        o.method = _lib.METHODS[method]
        if density is not None:  # else the library's default (differential ratio tracking)
            o.density = _lib.DENSITY_ESTIMATORS[density]
        o.boundary, o.edge_spp = int(bool(boundary)), int(edge_spp)
        o.sample_first, o.sample_count = int(sample_first), int(sample_count)
        return o

    def _adjoint(self, dimg, spp=None, seed=1, sensor=0, method="prb", density=None, boundary=True,
                 edge_spp=0, sample_first=0, sample_count=0):
        """adjoint() returning the pbdr_adjoint_stats struct itself."""
        o = self._adjoint_options("adjoint", spp, seed, sensor, method, density, boundary, edge_spp,
                                  sample_first, sample_count)
        a = _as_image_array(dimg, "adjoint: dimg", (3,))
        if self._dimg is None or self._dimg[0] != a.shape:
            self._dimg = (a.shape, self.context._new_image(a))
        else:
            ctypes.memmove(lib.pbdr_image_data(self._dimg[1].handle), a.ctypes.data, a.nbytes)
        s = _lib.AdjointStats.new()
        self.context._check(lib.pbdr_adjoint(self.context.handle, self.handle, ctypes.byref(o), self._dimg[1].handle,
                                             ctypes.byref(s)), "adjoint")
        return s


# --------------------------------------------------------------- parameters

class GridLayout:
    """Where a grid parameter's voxels are stored (pbdr_grid_layout). A
    dense grid (every brick holding data, or after Param.make_dense())
    stores its extent as one C-order (z, y, x[, c]) array. Otherwise the
    extent is cut into bricks of brick_size^3 voxels and only the bricks
    holding a voxel other than the background are stored, one after the
    other. brick_index[bz, by, bx] is the stored brick's number or -1."""

    def __init__(self, l, owner):
        self.channels = l.channels
        self.brick_size = l.brick_size
        self.origin = tuple(l.origin)           # x, y, z
        self.res = tuple(l.res)                 # x, y, z
        self.bricks = tuple(l.bricks)           # x, y, z
        self.brick_count = l.brick_count
        self.dense = bool(l.dense)
        n = self.bricks[0] * self.bricks[1] * self.bricks[2]
        index = np.ctypeslib.as_array(l.brick_index, (n,)) if n and l.brick_index else np.zeros(0, np.int32)
        self.brick_index = index.reshape(self.bricks[2], self.bricks[1], self.bricks[0]).copy()
        self.background = np.array(l.background[:self.channels], np.float32)
        # voxel (i, j, k)'s centre in world space: index_to_world @ (i, j, k, 1)
        self.index_to_world = np.array(l.index_to_world[:], np.float64).reshape(4, 4)

    @property
    def shape(self):
        """The dense (z, y, x[, c]) shape of the extent."""
        s = (self.res[2], self.res[1], self.res[0])
        return s + ((self.channels,) if self.channels > 1 else ())

    def voxel_to_world(self):
        """The 4x4 map from array indices (z, y, x) of Param.dense() (in
        that order, homogeneous) to world space: world = M @ (z, y, x, 1)."""
        swap = np.zeros((4, 4))
        # index coordinates (i, j, k) = origin + (x, y, z)
        swap[0, 2] = swap[1, 1] = swap[2, 0] = swap[3, 3] = 1.0
        swap[:3, 3] = self.origin
        return self.index_to_world @ swap


class Param:
    """One differentiable parameter of a scene (a Mitsuba traverse() key).

    data / grad: NumPy arrays over pbdr's own buffers (no copy). Shapes:
    float (1,), rgb (3,), texture (h, w, c), array (rows, columns), e.g.
    vertex positions (n, 3); grid: (z, y, x[, c]) when it is stored densely
    (layout.dense: every brick holds data, or after make_dense()), else the
    stored bricks, (bricks, B, B, B[, c]) with voxels (z, y, x) inside each
    brick (see layout, dense(), set_dense(), blocks() and make_dense())."""

    def __init__(self, scene, handle, info):
        self.scene = scene
        self.handle = handle
        self.name = info.name.decode()
        self.kind = _lib.KIND_NAMES[info.kind] if 0 <= info.kind < len(_lib.KIND_NAMES) else "array"
        self.size = info.value_count
        self.aliases = [info.aliases[i].decode() for i in range(info.alias_count)]
        self.no_derivative = info.no_derivative.decode() if info.no_derivative else None
        self.layout = None
        if self.kind == "grid":
            self._read_layout()
        elif self.kind == "float":
            self.shape = (1,)
        elif self.kind == "rgb":
            self.shape = (3,)
        else:
            dims = tuple(d for d in info.shape if d > 0)
            self.shape = dims if dims and int(np.prod(dims)) == self.size else (self.size,)

    def __repr__(self):
        return "<pbdr.Param %r %s %s>" % (self.name, self.kind, self.shape)

    def _read_layout(self):
        l = _lib.GridLayout.new()
        self.scene.context._check(lib.pbdr_param_grid_layout(self.scene.context.handle, self.handle,
                                                             ctypes.byref(l)), "grid layout of %r" % self.name)
        self.layout = GridLayout(l, self.scene)
        self.size = lib.pbdr_param_size(self.handle)
        self._dense_cache = None
        if self.layout.dense:
            self.shape = self.layout.shape
        else:
            b = self.layout.brick_size
            self.shape = (self.layout.brick_count, b, b, b) + \
                ((self.layout.channels,) if self.layout.channels > 1 else ())

    @property
    def data(self):
        """The parameter's values, writable in place (then call changed())."""
        return _view(lib.pbdr_param_data(self.handle), self.shape, self.scene)

    @property
    def grad(self):
        """The gradient buffer (same shape as data), or None until enable_grad()."""
        ptr = lib.pbdr_param_grad(self.handle)
        return _view(ptr, self.shape, self.scene) if ptr else None

    def changed(self):
        """Validates written values and marks derived data for rebuilding;
        NumericError for NaN or Inf (renders then fail until fixed)."""
        c = self.scene.context
        status = lib.pbdr_param_changed(c.handle, self.handle)
        if status != _lib.OK:
            _raise(c.handle, status, "changed(%r)" % self.name)

    def enable_grad(self):
        """Allocates the (zeroed) gradient; UnsupportedError for a
        parameter without a derivative (no_derivative says why)."""
        self.scene.context._check(lib.pbdr_param_enable_grad(self.scene.context.handle, self.handle),
                                  "enable_grad(%r)" % self.name)
        return self

    # -- grids

    def _grid(self):
        if self.layout is None:
            raise InvalidArgumentError("%r is a %s parameter, not a grid" % (self.name, self.kind))
        return self.layout

    def _dense_index(self):
        """For every voxel of the dense (z, y, x) extent, its float offset
        in the brick storage divided by channels (-1: not stored)."""
        l = self._grid()
        if getattr(self, "_dense_cache", None) is None and l.dense:
            self._dense_cache = np.arange(l.res[0] * l.res[1] * l.res[2], dtype=np.int64).reshape(l.shape[:3])
        elif getattr(self, "_dense_cache", None) is None:
            b = l.brick_size
            z, y, x = np.meshgrid(np.arange(l.res[2]), np.arange(l.res[1]), np.arange(l.res[0]), indexing="ij")
            brick = l.brick_index[z // b, y // b, x // b].astype(np.int64)
            local = (x % b) + b * ((y % b) + b * (z % b))
            self._dense_cache = np.where(brick >= 0, brick * b ** 3 + local, -1)
        return self._dense_cache

    def dense(self, grad=False):
        """A copy of the grid's values (or gradient) as a dense (z, y, x[, c])
        array over its extent; voxels not stored read the background (0 for
        the gradient). World positions: layout.voxel_to_world()."""
        l = self._grid()
        src = self.grad if grad else self.data
        if src is None:
            raise InvalidArgumentError("%r: the gradient is not enabled" % self.name)
        flat = src.reshape(-1, l.channels)
        idx = self._dense_index()
        fill = np.zeros(l.channels, np.float32) if grad else l.background
        out = np.where((idx >= 0)[..., None], flat[np.maximum(idx, 0)], fill)
        return out.reshape(l.shape).astype(np.float32)

    def set_dense(self, values):
        """Writes a dense (z, y, x[, c]) array into the stored voxels and
        calls changed(). The set of stored bricks is fixed at load: a voxel
        outside them must equal the background (InvalidArgumentError)."""
        l = self._grid()
        v = np.asarray(values, np.float32).reshape(l.shape).reshape(-1, l.channels)
        idx = self._dense_index().ravel()
        missing = idx < 0
        if missing.any() and not np.array_equal(v[missing], np.broadcast_to(l.background, v[missing].shape)):
            raise InvalidArgumentError("%r: values differ from the background %s in bricks that are not stored"
                                       % (self.name, l.background.tolist()))
        self.data.reshape(-1, l.channels)[idx[~missing]] = v[~missing]
        self.changed()

    def make_dense(self):
        """Stores the grid densely (pbdr_param_grid_make_dense), so that
        data and grad are (z, y, x[, c]) views; voxels of bricks that were
        not stored hold the background. Before enable_grad() (and before an
        optimiser over it): InvalidArgumentError after. Views taken before
        are stale. Returns self."""
        self._grid()
        self.scene.context._check(lib.pbdr_param_grid_make_dense(self.scene.context.handle, self.handle),
                                  "make_dense(%r)" % self.name)
        self._read_layout()
        return self

    def resample(self, res, optimizer=None, refine=0.0):
        """Resamples the grid to res = (x, y, z) voxels over the same box
        (trilinear samples; a coarse-to-fine step). The grid becomes dense,
        an enabled gradient is reallocated (zeroed), and the Adam moments of
        `optimizer` (a pbdr.Adam over this parameter) follow; another Adam
        over it refuses its next step. Views taken before are stale. With
        refine > 0 only the bricks the scene needs are stored (where the
        density exceeds refine times its largest, or the optimizer's mean
        gradient asks for density, and around them); the rest reads 0."""
        self._grid()
        r = (ctypes.c_int * 3)(*[int(v) for v in res])
        opt = optimizer.handle if optimizer is not None else None
        ctx = self.scene.context
        if refine:
            kept = ctypes.c_size_t(0)
            ctx._check(lib.pbdr_param_grid_resample_refined(ctx.handle, self.scene.handle, self.handle,
                                                            ctypes.byref(r), float(refine), opt, ctypes.byref(kept)),
                       "resample(%r, refine=%g)" % (self.name, refine))
        else:
            ctx._check(lib.pbdr_param_grid_resample(ctx.handle, self.scene.handle, self.handle, ctypes.byref(r), opt),
                       "resample(%r)" % self.name)
        self._read_layout()
        return self

    def voxel_offset(self, i, j, k):
        """The float offset into data (flattened) of voxel (i, j, k) in
        index coordinates (origin + (x, y, z)), or -1 when it is not stored."""
        self._grid()
        return int(lib.pbdr_param_grid_voxel_offset(self.handle, int(i), int(j), int(k)))

    def blocks(self, grad=False):
        """A zero-copy 6-D view (Bz, B, By, B, Bx, B[, c]) of a brick-stored
        grid whose bricks are all stored in index order: voxel (z, y, x) is
        v[z // B, z % B, y // B, y % B, x // B, x % B]. None otherwise (a
        dense grid's data already is the (z, y, x) array)."""
        l = self._grid()
        n = l.bricks[0] * l.bricks[1] * l.bricks[2]
        if l.dense or l.brick_count != n or not np.array_equal(l.brick_index.ravel(), np.arange(n)):
            return None
        src = self.grad if grad else self.data
        if src is None:
            return None
        b, c = l.brick_size, l.channels
        e = 4 * c  # bytes per voxel
        shape = (l.bricks[2], b, l.bricks[1], b, l.bricks[0], b) + ((c,) if c > 1 else ())
        strides = (l.bricks[1] * l.bricks[0] * b ** 3 * e, b * b * e, l.bricks[0] * b ** 3 * e, b * e,
                   b ** 3 * e, e) + ((4,) if c > 1 else ())
        return _view(src.ctypes.data, shape, src, strides)


# --------------------------------------------------------------- optimiser

class Adam:
    """pbdr's Adam over parameters with enabled gradients. lr: the step
    relative to each parameter's range (0: pbdr's default 0.02). map: how
    density grids are stepped ("linear", "log": sigma = exp(theta),
    "softplus"); tv, laplacian, sparsity: weights of regularisers on grid
    parameters (total variation, smoothness energy, L1 mass), applied by
    step() (pbdr_optimizer_options)."""

    def __init__(self, params, lr=0.0, distributed=False, map="linear", tv=0.0, laplacian=0.0, sparsity=0.0):
        params = list(params)
        if not params:
            raise InvalidArgumentError("Adam: no parameters")
        self._params = params
        self._ctx = params[0].scene.context
        o = _lib.OptimizerOptions.new()
        lib.pbdr_optimizer_options_init_size(ctypes.byref(o), ctypes.sizeof(o))
        if map not in _lib.PARAM_MAPS:
            raise InvalidArgumentError("Adam: map %r is not one of %s" % (map, ", ".join(_lib.PARAM_MAPS)))
        o.lr, o.distributed = float(lr), int(bool(distributed))
        o.map, o.tv, o.laplacian, o.sparsity = _lib.PARAM_MAPS[map], float(tv), float(laplacian), float(sparsity)
        handles = (ctypes.c_void_p * len(params))(*[p.handle for p in params])
        handle = ctypes.c_void_p()
        self._ctx._check(lib.pbdr_optimizer_create(self._ctx.handle, handles, len(params), ctypes.byref(o),
                                                   ctypes.byref(handle)), "Adam")
        self.handle = handle.value

    def step(self):
        """One step from the current gradients, in place, within bounds."""
        self._ctx._check(lib.pbdr_optimizer_step(self._ctx.handle, self.handle), "Adam.step")

    def set_lr_scale(self, scale):
        """Multiplies every learning rate in the following steps by scale
        (> 0; 1 at creation), e.g. a decay over the last iterations."""
        self._ctx._check(lib.pbdr_optimizer_set_lr_scale(self._ctx.handle, self.handle, float(scale)),
                         "Adam.set_lr_scale")

    def __del__(self):
        if getattr(self, "handle", None) and lib is not None:
            lib.pbdr_optimizer_release(self.handle)
            self.handle = None


# ------------------------------------------------------------------ losses

_loss_context = None


def loss(kind, image, target):
    """(loss, d loss / d image) of an RGB (h, w, 3) image against a target
    of the same size: "l2" (mean squared error over pixels and channels),
    "l1" or "rel_l2" (pbdr_loss)."""
    global _loss_context
    if _loss_context is None:
        _loss_context = Context(threads=1)
    return _loss_context.loss(kind, image, target)


# ----------------------------------------------------------------- files

def write_vol(path, values, bbox=((0.0, 0.0, 0.0), (1.0, 1.0, 1.0))):
    """Writes a dense (z, y, x[, c]) array as a Mitsuba .vol grid (float32,
    x fastest) whose voxels fill the box bbox = (min, max); e.g. an
    initial or target grid for a gridvolume."""
    v = np.asarray(values, np.float32)
    if v.ndim == 3:
        v = v[..., None]
    if v.ndim != 4 or v.shape[3] not in (1, 3):
        raise InvalidArgumentError("write_vol: expected (z, y, x) or (z, y, x, 1|3), got %s" % (v.shape,))
    header = b"VOL" + bytes([3]) + np.array([1, v.shape[2], v.shape[1], v.shape[0], v.shape[3]], "<i4").tobytes()
    header += np.array(list(bbox[0]) + list(bbox[1]), "<f4").tobytes()
    tmp = "%s.tmp.%d" % (path, os.getpid())
    with open(tmp, "wb") as f:
        f.write(header)
        f.write(np.ascontiguousarray(v, "<f4").tobytes())
    os.replace(tmp, path)

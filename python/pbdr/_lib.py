"""The C API of libpbdr (include/pbdr.h) declared for ctypes.

Only this module knows the layout of pbdr.h's structs; every struct that
crosses the API starts with ``size_t size`` (pbdr.h, "ABI"), so the library
reads and writes only the fields declared here even when it is newer. The
library is found, in order, at $PBDR_LIBRARY, at the path recorded when
this package was configured (_config.py: the build tree's library, or
the installed one), or by the system's search (ctypes.util.find_library).
"""

import ctypes
import ctypes.util
import os

try:
    from ._config import LIBRARY as _CONFIGURED
except ImportError:  # the source tree's copy: not configured
    _CONFIGURED = None

c_float_p = ctypes.POINTER(ctypes.c_float)


class Struct(ctypes.Structure):
    """A pbdr.h struct led by ``size_t size``."""

    @classmethod
    def new(cls):
        s = cls()
        s.size = ctypes.sizeof(cls)
        return s


class ContextOptions(Struct):
    _fields_ = [("size", ctypes.c_size_t), ("threads", ctypes.c_int), ("max_grid_bytes", ctypes.c_size_t)]


class Define(ctypes.Structure):
    _fields_ = [("name", ctypes.c_char_p), ("value", ctypes.c_char_p)]


class SceneOptions(Struct):
    _fields_ = [("size", ctypes.c_size_t), ("defines", ctypes.POINTER(Define)), ("define_count", ctypes.c_size_t)]


class SceneInfo(Struct):
    _fields_ = [("size", ctypes.c_size_t), ("shapes", ctypes.c_size_t), ("triangles", ctypes.c_size_t),
                ("emitters", ctypes.c_size_t), ("sensors", ctypes.c_size_t), ("bsdfs", ctypes.c_size_t),
                ("memory_bytes", ctypes.c_size_t), ("width", ctypes.c_int), ("height", ctypes.c_int),
                ("spp", ctypes.c_int), ("max_depth", ctypes.c_int), ("integrator", ctypes.c_char_p)]


class ParamInfo(Struct):
    _fields_ = [("size", ctypes.c_size_t), ("name", ctypes.c_char_p), ("kind", ctypes.c_int),
                ("value_count", ctypes.c_size_t), ("shape", ctypes.c_int * 3), ("alias_count", ctypes.c_size_t),
                ("aliases", ctypes.POINTER(ctypes.c_char_p)), ("no_derivative", ctypes.c_char_p)]


class GridLayout(Struct):
    _fields_ = [("size", ctypes.c_size_t), ("channels", ctypes.c_int), ("brick_size", ctypes.c_int),
                ("origin", ctypes.c_int * 3), ("res", ctypes.c_int * 3), ("bricks", ctypes.c_int * 3),
                ("brick_count", ctypes.c_size_t), ("brick_index", ctypes.POINTER(ctypes.c_int32)),
                ("background", ctypes.c_float * 3), ("index_to_world", ctypes.c_double * 16), ("dense", ctypes.c_int)]


PROGRESS_FN = ctypes.CFUNCTYPE(None, ctypes.c_void_p, ctypes.c_size_t, ctypes.c_size_t)


class RenderOptions(Struct):
    _fields_ = [("size", ctypes.c_size_t), ("sensor", ctypes.c_int), ("spp", ctypes.c_int),
                ("seed", ctypes.c_uint64), ("seed_set", ctypes.c_int), ("progress", PROGRESS_FN),
                ("progress_user", ctypes.c_void_p), ("sample_first", ctypes.c_int), ("sample_count", ctypes.c_int)]


class RenderStats(Struct):
    _fields_ = [("size", ctypes.c_size_t), ("seconds", ctypes.c_double), ("samples", ctypes.c_uint64),
                ("rays", ctypes.c_uint64)]


class AdjointOptions(Struct):
    _fields_ = [("size", ctypes.c_size_t), ("sensor", ctypes.c_int), ("spp", ctypes.c_int),
                ("seed", ctypes.c_uint64), ("method", ctypes.c_int), ("density", ctypes.c_int),
                ("boundary", ctypes.c_int), ("edge_spp", ctypes.c_int), ("sample_first", ctypes.c_int),
                ("sample_count", ctypes.c_int)]


class AdjointStats(Struct):
    _fields_ = [("size", ctypes.c_size_t), ("seconds", ctypes.c_double), ("rays", ctypes.c_uint64),
                ("nonfinite", ctypes.c_uint64), ("boundary_seconds", ctypes.c_double),
                ("moving_dropped", ctypes.c_uint64)]


class OptimizerOptions(Struct):
    _fields_ = [("size", ctypes.c_size_t), ("lr", ctypes.c_float), ("distributed", ctypes.c_int),
                ("map", ctypes.c_int), ("tv", ctypes.c_float), ("laplacian", ctypes.c_float),
                ("sparsity", ctypes.c_float)]


# pbdr_status, pbdr_param_kind, pbdr_loss_type, pbdr_grad_method, pbdr_density_estimator
OK = 0
STATUS_NAMES = ("ok", "invalid_argument", "io", "parse", "unsupported", "limit", "out_of_memory", "numeric",
                "internal")
PARAM_FLOAT, PARAM_RGB, PARAM_TEXTURE, PARAM_GRID, PARAM_ARRAY = range(5)
KIND_NAMES = ("float", "rgb", "texture", "grid", "array")
LOSSES = {"l2": 0, "l1": 1, "rel_l2": 2}
METHODS = {"prb": 0, "rb": 1}
PARAM_MAPS = {"linear": 0, "log": 1, "softplus": 2}
DENSITY_ESTIMATORS = {"poisson": 0, "null_collision": 1, "null": 1, "diff_ratio": 2, "drt": 2}

# What pbdr.h declares: name, result type, argument types.
P = ctypes.c_void_p
_SIGNATURES = [
    ("pbdr_status_string", ctypes.c_char_p, [ctypes.c_int]),
    ("pbdr_version", ctypes.c_int, []),
    ("pbdr_context_options_init_size", None, [ctypes.POINTER(ContextOptions), ctypes.c_size_t]),
    ("pbdr_context_create", ctypes.c_int, [ctypes.POINTER(ContextOptions), ctypes.POINTER(P)]),
    ("pbdr_context_release", None, [P]),
    ("pbdr_last_error", ctypes.c_char_p, [P]),
    ("pbdr_scene_options_init_size", None, [ctypes.POINTER(SceneOptions), ctypes.c_size_t]),
    ("pbdr_scene_load_file", ctypes.c_int, [P, ctypes.c_char_p, ctypes.POINTER(SceneOptions), ctypes.POINTER(P)]),
    ("pbdr_scene_load_string", ctypes.c_int,
     [P, ctypes.c_char_p, ctypes.c_char_p, ctypes.POINTER(SceneOptions), ctypes.POINTER(P)]),
    ("pbdr_scene_release", None, [P]),
    ("pbdr_scene_get_info", ctypes.c_int, [P, ctypes.POINTER(SceneInfo)]),
    ("pbdr_scene_describe", ctypes.c_size_t, [P, ctypes.c_char_p, ctypes.c_size_t]),
    ("pbdr_scene_param_count", ctypes.c_size_t, [P]),
    ("pbdr_scene_param_info", ctypes.c_int, [P, ctypes.c_size_t, ctypes.POINTER(ParamInfo)]),
    ("pbdr_scene_find_param", ctypes.c_int, [P, P, ctypes.c_char_p, ctypes.POINTER(P)]),
    ("pbdr_scene_param", P, [P, ctypes.c_size_t]),
    ("pbdr_param_data", ctypes.c_void_p, [P]),  # the address as an int (None for NULL)
    ("pbdr_param_size", ctypes.c_size_t, [P]),
    ("pbdr_param_name", ctypes.c_char_p, [P]),
    ("pbdr_param_grid_layout", ctypes.c_int, [P, P, ctypes.POINTER(GridLayout)]),
    ("pbdr_param_grid_make_dense", ctypes.c_int, [P, P]),
    ("pbdr_param_grid_resample", ctypes.c_int, [P, P, P, ctypes.POINTER(ctypes.c_int * 3), P]),
    ("pbdr_param_grid_resample_refined", ctypes.c_int,
     [P, P, P, ctypes.POINTER(ctypes.c_int * 3), ctypes.c_float, P, ctypes.POINTER(ctypes.c_size_t)]),
    ("pbdr_param_grid_voxel_offset", ctypes.c_int64, [P, ctypes.c_int, ctypes.c_int, ctypes.c_int]),
    ("pbdr_param_changed", ctypes.c_int, [P, P]),
    ("pbdr_param_enable_grad", ctypes.c_int, [P, P]),
    ("pbdr_param_grad", ctypes.c_void_p, [P]),  # the address as an int (None for NULL)
    ("pbdr_param_set_grad_buffer", ctypes.c_int, [P, P, ctypes.c_void_p]),
    ("pbdr_scene_zero_grad", None, [P]),
    ("pbdr_render_options_init_size", None, [ctypes.POINTER(RenderOptions), ctypes.c_size_t]),
    ("pbdr_render", ctypes.c_int, [P, P, ctypes.POINTER(RenderOptions), ctypes.POINTER(P),
                                   ctypes.POINTER(RenderStats)]),
    ("pbdr_loss", ctypes.c_int, [P, ctypes.c_int, P, P, ctypes.POINTER(ctypes.c_double), ctypes.POINTER(P)]),
    ("pbdr_adjoint_options_init_size", None, [ctypes.POINTER(AdjointOptions), ctypes.c_size_t]),
    ("pbdr_adjoint", ctypes.c_int, [P, P, ctypes.POINTER(AdjointOptions), P, ctypes.POINTER(AdjointStats)]),
    ("pbdr_grad_step", ctypes.c_int, [P, P, ctypes.POINTER(AdjointOptions), ctypes.c_int, P, ctypes.c_float,
                                      ctypes.POINTER(ctypes.c_double), ctypes.POINTER(P),
                                      ctypes.POINTER(AdjointStats)]),
    ("pbdr_optimizer_options_init_size", None, [ctypes.POINTER(OptimizerOptions), ctypes.c_size_t]),
    ("pbdr_optimizer_create", ctypes.c_int, [P, ctypes.POINTER(P), ctypes.c_size_t,
                                             ctypes.POINTER(OptimizerOptions), ctypes.POINTER(P)]),
    ("pbdr_optimizer_step", ctypes.c_int, [P, P]),
    ("pbdr_optimizer_set_lr_scale", ctypes.c_int, [P, P, ctypes.c_float]),
    ("pbdr_optimizer_release", None, [P]),
    ("pbdr_distributed_init", ctypes.c_int, [P, P, P, ctypes.POINTER(ctypes.c_int), ctypes.POINTER(ctypes.c_int)]),
    ("pbdr_distributed_finalize", ctypes.c_int, [P]),
    ("pbdr_distributed_sum", ctypes.c_int, [P, c_float_p, ctypes.c_size_t]),
    ("pbdr_distributed_agree", ctypes.c_int, [P, ctypes.c_int]),
    ("pbdr_image_create", ctypes.c_int, [P, ctypes.c_int, ctypes.c_int, ctypes.c_int, ctypes.POINTER(P)]),
    ("pbdr_image_read", ctypes.c_int, [P, ctypes.c_char_p, ctypes.POINTER(P)]),
    ("pbdr_image_write", ctypes.c_int, [P, P, ctypes.c_char_p]),
    ("pbdr_image_width", ctypes.c_int, [P]),
    ("pbdr_image_height", ctypes.c_int, [P]),
    ("pbdr_image_channels", ctypes.c_int, [P]),
    ("pbdr_image_data", ctypes.c_void_p, [P]),  # the address as an int (None for NULL)
    ("pbdr_image_release", None, [P]),
]

# The version of pbdr.h these declarations follow (PBDR_VERSION).
HEADER_VERSION = 200


def _library_path():
    for path in (os.environ.get("PBDR_LIBRARY"), _CONFIGURED):
        if path and os.path.exists(path):
            return path
    found = ctypes.util.find_library("pbdr")
    if found:
        return found
    raise OSError("libpbdr not found: set PBDR_LIBRARY to the path of libpbdr.so (looked at %r)"
                  % (_CONFIGURED,))


def _load():
    lib = ctypes.CDLL(_library_path())
    for name, restype, argtypes in _SIGNATURES:
        f = getattr(lib, name)
        f.restype = restype
        f.argtypes = argtypes
    # Within 0.x a different minor version is a different ABI (pbdr.h).
    version = lib.pbdr_version()
    if version // 100 != HEADER_VERSION // 100:
        raise ImportError("libpbdr %d.%d.%d does not match this package (pbdr.h %d.%d.%d)"
                          % (version // 10000, version // 100 % 100, version % 100, HEADER_VERSION // 10000,
                             HEADER_VERSION // 100 % 100, HEADER_VERSION % 100))
    return lib


lib = _load()

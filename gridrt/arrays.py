"""Arrays in and out of the public queries: numpy, Dr.Jit, and any array with ``__dlpack__`` or
``__cuda_array_interface__`` (torch, CuPy, JAX, Numba ...), kept on their device.

``incoming`` turns one argument into a Dr.Jit tensor of the query's backend without a host copy
(numpy and other CPU arrays are mapped on LLVM, device arrays on CUDA) and says where it came
from (a ``Source``); ``outgoing`` gives a Dr.Jit result back as that framework's array on the same
device. numpy in is numpy out; Python lists count as numpy.
"""
from __future__ import annotations

import ctypes
import sys
from dataclasses import dataclass

import drjit as dr
import numpy as np

_DLPACK_CPU = {1, 3}      # kDLCPU, kDLCUDAHost
_DLPACK_CUDA = {2, 13}    # kDLCUDA, kDLCUDAManaged
_DEVICE_NAME = {1: "cpu", 2: "cuda", 3: "cuda host", 13: "cuda managed"}


@dataclass(frozen=True)
class Source:
    """Where an argument came from: framework ('numpy', 'drjit', or the array type's top-level
    module: 'torch', 'cupy', 'jax' ...) and device ('cpu' | 'cuda')."""
    framework: str
    device: str


NUMPY = Source("numpy", "cpu")


def _framework(x) -> str:
    top = type(x).__module__.split(".")[0]
    return {"jaxlib": "jax"}.get(top, top)


def _dtype_name(x) -> str:
    """'float32', 'int64', 'bool' ... of a foreign array, from its dtype's name."""
    if hasattr(x, "__cuda_array_interface__") and not hasattr(x, "__dlpack__"):
        return np.dtype(x.__cuda_array_interface__["typestr"]).name
    return str(getattr(x, "dtype", "?")).split(".")[-1]


def _tensor_type(m, dtype_name: str, name: str):
    types = {"float16": m.TensorXf16, "float32": m.TensorXf, "float64": m.TensorXf64,
             "int32": m.TensorXi, "int64": m.TensorXi64, "uint32": m.TensorXu, "bool": m.TensorXb}
    if dtype_name not in types:
        raise ValueError(f"{name} must hold numbers (float16/32/64, int32/64, uint32), got dtype {dtype_name}")
    return types[dtype_name]


def source_of(x) -> Source:
    """The Source of an argument (numpy for anything that is not a Dr.Jit or foreign array)."""
    if dr.is_array_v(x):
        return Source("drjit", dr.backend_v(x).name.lower().replace("llvm", "cpu"))
    if isinstance(x, np.ndarray) or not (hasattr(x, "__dlpack__") or hasattr(x, "__cuda_array_interface__")):
        return NUMPY
    if hasattr(x, "__dlpack_device__"):
        kind = int(x.__dlpack_device__()[0])
        device = "cpu" if kind in _DLPACK_CPU else "cuda" if kind in _DLPACK_CUDA else _DEVICE_NAME.get(kind, f"device type {kind}")
    else:
        device = "cuda"     # __cuda_array_interface__ only
    return Source(_framework(x), device)


def incoming(x, name: str, m, shape: tuple):
    """(array, Source): argument ``x`` as a Dr.Jit tensor of module ``m`` (drjit.llvm or
    drjit.cuda), its own dtype kept, with the given shape (None: any length on that axis). A Dr.Jit
    3-vector (for shape (R, 3)) or flat array (for (R,)) is passed through as it is, and numpy
    (or a list) comes back as a float numpy array, for the caller to upload as it needs.

    Raises ValueError naming ``name`` for a wrong shape, dtype or device.
    """
    src = source_of(x)
    backend = "cpu" if m is dr.llvm else "cuda"
    if src.framework == "drjit":
        if src.device != backend:
            raise ValueError(f"{name} is a Dr.Jit {src.device} array, but this query runs on "
                             f"{'llvm' if backend == 'cpu' else 'cuda'}")
        if not dr.is_tensor_v(x):
            # a Dr.Jit 3-vector (structure of arrays) stands for an (R, 3) array, a flat array for (R,)
            vector = len(shape) == 2 and shape[1] == 3 and dr.depth_v(x) == 2 and dr.size_v(x) == 3
            if not (vector or (len(shape) == 1 and dr.depth_v(x) == 1)):
                raise ValueError(f"{name} must have shape {_shape_text(shape)}: a tensor or a "
                                 f"{'3-vector' if len(shape) == 2 else 'flat'} Dr.Jit array, got {type(x).__name__}")
            return x, src
        t = x
    elif src is NUMPY:
        try:
            a = np.asarray(x)
        except (TypeError, ValueError) as e:   # ragged nested lists, say
            raise ValueError(f"{name} must be an array of numbers of shape {_shape_text(shape)}: {e}") from None
        if a.dtype == bool or not (np.issubdtype(a.dtype, np.floating) or np.issubdtype(a.dtype, np.integer)):
            raise ValueError(f"{name} must be numbers, got dtype {a.dtype}")
        if a.dtype not in (np.float16, np.float32, np.float64):
            a = a.astype(np.float64)
        _check_shape(a.shape, shape, name)
        return a, src
    else:
        if backend == "cpu" and src.device not in ("cpu", "cuda host"):
            raise ValueError(f"{name} is a {src.framework} array on {src.device}, but this query runs on the CPU "
                             "(llvm); build the query with backend='cuda' or move the array to the CPU")
        if backend == "cuda" and src.device not in ("cuda", "cuda managed"):
            raise ValueError(f"{name} is a {src.framework} array on {src.device}, but this query runs on cuda; "
                             "build the query with backend='llvm' or move the array to the GPU")
        T = _tensor_type(m, _dtype_name(x), name)
        t = T(x if hasattr(x, "__dlpack__") else InterfaceView(x, "__cuda_array_interface__"))
    if dr.type_v(t) not in (dr.VarType.Float16, dr.VarType.Float32, dr.VarType.Float64, dr.VarType.Int32,
                            dr.VarType.Int64, dr.VarType.UInt32):
        raise ValueError(f"{name} must be numbers, got {dr.type_v(t).name}")
    _check_shape(tuple(t.shape), shape, name)
    return t, src


def _check_shape(got, shape, name):
    if len(got) != len(shape) or any(s is not None and g != s for g, s in zip(got, shape)):
        raise ValueError(f"{name} must have shape {_shape_text(shape)}, got {tuple(got)}")


def _shape_text(shape) -> str:
    return "(" + ", ".join("R" if s is None else str(s) for s in shape) + ("," if len(shape) == 1 else "") + ")"


def outgoing(value, src: Source):
    """A Dr.Jit result (array or tensor) as the framework of ``src``, on its device."""
    if src.framework == "drjit":
        return value
    if src is NUMPY or src.framework == "numpy":
        return value.numpy()
    if src.framework == "jax":
        import jax.dlpack
        return jax.dlpack.from_dlpack(value)
    module = sys.modules.get(src.framework)
    if module is not None and hasattr(module, "from_dlpack"):
        return module.from_dlpack(value)
    return value  # a framework that cannot take DLPack (Numba, say): the Dr.Jit array itself


class _DLTensor(ctypes.Structure):
    _fields_ = [("data", ctypes.c_void_p), ("device_type", ctypes.c_int32), ("device_id", ctypes.c_int32),
                ("ndim", ctypes.c_int32), ("dtype_code", ctypes.c_uint8), ("dtype_bits", ctypes.c_uint8),
                ("dtype_lanes", ctypes.c_uint16), ("shape", ctypes.POINTER(ctypes.c_int64)),
                ("strides", ctypes.POINTER(ctypes.c_int64)), ("byte_offset", ctypes.c_uint64)]


class _DLManagedTensor(ctypes.Structure):
    _fields_ = [("dl_tensor", _DLTensor), ("manager_ctx", ctypes.c_void_p), ("deleter", ctypes.c_void_p)]


_KEEP: dict[int, tuple] = {}
_DELETER = ctypes.CFUNCTYPE(None, ctypes.c_void_p)(lambda ptr: _KEEP.pop(ptr, None) and None)
_PyCapsule_New = ctypes.pythonapi.PyCapsule_New
_PyCapsule_New.restype = ctypes.py_object
_PyCapsule_New.argtypes = (ctypes.c_void_p, ctypes.c_char_p, ctypes.c_void_p)


class InterfaceView:
    """A DLPack view of an object that offers only an array interface: ``__cuda_array_interface__``
    (Numba's device arrays, say; CUDA device 0 of the current context) or ``__array_interface__``
    (the CPU). The object is kept alive until the consumer releases the view."""

    def __init__(self, x, interface: str):
        info = getattr(x, interface)
        dt = np.dtype(info["typestr"])
        shape = tuple(int(s) for s in info["shape"])
        if info.get("strides") is not None and tuple(info["strides"]) != _c_strides(shape, dt.itemsize):
            raise ValueError(f"an array offering {interface} must be C-contiguous")
        self._x, self._ptr, self._dt, self._shape = x, int(info["data"][0]), dt, shape
        self._device = 2 if interface == "__cuda_array_interface__" else 1

    def __dlpack_device__(self):
        return (self._device, 0)

    def __dlpack__(self, stream=None, **kwargs):
        shape = (ctypes.c_int64 * len(self._shape))(*self._shape)
        m = _DLManagedTensor()
        code = {"f": 2, "i": 0, "u": 1, "b": 6}[self._dt.kind]
        m.dl_tensor = _DLTensor(self._ptr, self._device, 0, len(self._shape), code, 8 * self._dt.itemsize, 1,
                                shape, None, 0)
        m.deleter = ctypes.cast(_DELETER, ctypes.c_void_p)
        addr = ctypes.addressof(m)
        _KEEP[addr] = (m, shape, self._x)
        return _PyCapsule_New(addr, b"dltensor", None)


def _c_strides(shape, itemsize):
    out, step = [], itemsize
    for s in reversed(shape):
        out.append(step)
        step *= s
    return tuple(reversed(out))

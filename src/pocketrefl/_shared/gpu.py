"""The optional GPU target: numba's CUDA twins of the CPU kernels (one source, two targets).

The CPU kernels are written in the house style (scalars and caller-provided arrays, no
allocation, no Python objects), so the *same Python function* compiles for both targets:
:func:`cuda_twins` takes the ``py_func`` of ``@njit`` kernels of a module and compiles them as
CUDA device functions, with the module's other kernels they call resolved to their twins too.
A GPU kernel is then a thin loop body over one pixel per thread that calls the twins on that
thread's slices of the inputs and of a per-thread scratch. The logic is the CPU's line for
line; only the arithmetic's rounding may differ: NVVM contracts ``a * b + c`` into fused
multiply-adds (its default, which numba-cuda offers no switch for), the CPU path never does
(``fastmath=False``, :mod:`pocketrefl._shared.numba`). The alignment's and the NNLS's results
are then equal up to that rounding: the same paths except where two paths' costs tie to a few
ulps, the same fit to ~1e-12 (where two candidate neighbourhoods tie, the winner's index may
differ, not what it renders); benchmarks/gpu.py measures both against the CPU, with the
contraction emulated on the CPU, and against a GPU where there is one.

The twins need numba-cuda (``pip install "pocketrefl[gpu]"``: ``numba-cuda[cu12]``) and an
NVIDIA GPU with a CUDA 12 driver at run time. Without them everything runs on the CPU; the
``device`` options of the public functions take :data:`DEVICES`:

* ``"cpu"`` (the default): never touch CUDA;
* ``"gpu"``: the GPU, or an :class:`~pocketrefl._shared.errors.InputError` saying how to get
  one;
* ``"auto"``: the GPU when one is usable, else the CPU.

CUDA's simulator (``NUMBA_ENABLE_CUDASIM=1``, part of numba itself) runs the same kernels as
Python threads on the CPU: the tests check the GPU path with it, bit for bit against the CPU
path (Python's float arithmetic does not contract).
"""

from __future__ import annotations

import functools
import math
import types
from typing import Any

import numpy as np

from .errors import InputError

__all__ = [
    "DEVICES",
    "THREADS",
    "cuda_module",
    "gpu_available",
    "gpu_status",
    "resolve_device",
    "cuda_twins",
    "simulated",
]

#: The values of every ``device`` option.
DEVICES = ("cpu", "gpu", "auto")

#: Threads per block of the one-pixel-per-thread kernels (register-heavy: small blocks).
THREADS = 64

_HINT = (
    'Install the GPU extra (pip install "pocketrefl[gpu]": numba-cuda with CUDA 12) on a '
    "machine with an NVIDIA GPU and its driver, or pass device='cpu' (--device cpu)"
)


def cuda_module() -> Any:
    """``numba.cuda``, imported on first use (the CPU path never imports it)."""
    from numba import cuda

    return cuda


@functools.cache
def gpu_status() -> tuple[bool, str]:
    """(usable, why): whether a CUDA GPU can run the kernels, and what was found."""
    try:
        cuda = cuda_module()
    except Exception as exc:  # numba without a CUDA target: say so, never crash
        return False, f"numba.cuda cannot be imported ({exc})"
    if simulated():
        return True, "CUDA simulator (NUMBA_ENABLE_CUDASIM=1)"
    if getattr(cuda, "implementation", None) != "NVIDIA":
        # numba's deprecated built-in target: its typing of max(a, b) in device code fails on
        # these kernels (checked with numba 0.68.1); numba-cuda compiles them
        return False, "numba-cuda is not installed (numba's built-in CUDA target is used)"
    try:
        if not cuda.is_available():
            return False, "no CUDA driver or GPU found"
        dev = cuda.get_current_device()
        name = dev.name.decode() if isinstance(dev.name, bytes) else str(dev.name)
        return True, f"{name} (compute capability {dev.compute_capability})"
    except Exception as exc:
        return False, f"CUDA is not usable ({exc})"


def gpu_available() -> bool:
    """True when a CUDA GPU (or the simulator) can run the GPU kernels."""
    return gpu_status()[0]


def simulated() -> bool:
    """True when numba's CUDA simulator stands in for the GPU."""
    from numba.core import config

    return bool(config.ENABLE_CUDASIM)


def resolve_device(device: object) -> str:
    """``"cpu"`` or ``"gpu"`` for a ``device`` option (one of :data:`DEVICES`).

    Raises
    ------
    InputError
        For an unknown name, or ``"gpu"`` where no GPU is usable (with why and how to fix it).
    """
    if device not in DEVICES:
        raise InputError(
            "unknown device", field="device", value=device, hint=f"Use one of {list(DEVICES)}"
        )
    if device == "cpu":
        return "cpu"
    ok, why = gpu_status()
    if ok:
        return "gpu"
    if device == "auto":
        return "cpu"
    raise InputError(f"no usable GPU: {why}", field="device", value=device, hint=_HINT)


def _numpy_for_cuda() -> types.ModuleType:
    """The few ``np.`` names the kernels use on scalars, as CUDA device code can call them."""
    ns = types.ModuleType("pocketrefl_cuda_numpy")
    ns.sqrt = math.sqrt
    ns.isfinite = math.isfinite
    ns.inf = math.inf
    for name in ("float64", "float32", "int64", "uint8", "bool_"):
        setattr(ns, name, getattr(np, name))
    return ns


@functools.cache
def _twins(module: types.ModuleType, names: tuple[str, ...]) -> dict[str, Any]:
    cuda = cuda_module()
    glob = dict(vars(module))
    glob["np"] = _numpy_for_cuda()
    out = {}
    for name in names:
        f = getattr(module, name).py_func
        fn = types.FunctionType(f.__code__, glob, f.__name__, f.__defaults__, f.__closure__)
        out[name] = cuda.jit(device=True)(fn)
    # the twins call each other through the shared globals (compilation is lazy)
    glob.update(out)
    return out


def cuda_twins(module: types.ModuleType, *names: str) -> tuple[Any, ...]:
    """CUDA device functions compiled from the ``@njit`` kernels ``names`` of ``module``.

    Every kernel of ``module`` that one of them calls must be among ``names`` (it is called
    through the same globals); the kernels must not allocate (CUDA device code cannot).
    """
    tw = _twins(module, tuple(sorted(names)))
    return tuple(tw[n] for n in names)

"""What a computation's bits depend on besides its inputs and seeds: the CPU, the SIMD code numpy
dispatches to on it, the BLAS kernel, the library versions.

The same seed collects the same demos, and the same run trains the same weights, bit for bit only
where these agree: the scripted expert, the gaze oracle and robosuite's controllers compute with
numpy, whose AVX2 and AVX-512 paths round differently, and with BLAS, whose kernels do too; contact
then turns a last-bit difference into another trajectory. A dataset records the
:func:`numerics` of the machine that collected each demo (``data/demo_N`` attribute ``machine``),
a run the same plus torch's kernels (``machine.json``).

>>> sorted(numerics())
['blas', 'cpu', 'mujoco', 'numpy', 'numpy_simd', 'python', 'robosuite']
"""

from __future__ import annotations

import platform
from importlib.metadata import version
from pathlib import Path


def cpu_model() -> str:
    """The CPU's model name (Linux), else what the platform says."""
    cpu = Path("/proc/cpuinfo")
    models = [line.split(":", 1)[1].strip() for line in cpu.read_text().splitlines()
              if line.startswith("model name")] if cpu.exists() else []
    return models[0] if models else platform.processor()


def numpy_simd() -> str:
    """The widest SIMD target numpy dispatches to here (``AVX2``, ``AVX512_SKX``, ...): the one
    ``NPY_DISABLE_CPU_FEATURES`` lowers."""
    try:
        from numpy._core import _multiarray_umath as umath
    except ImportError:  # numpy < 2
        from numpy.core import _multiarray_umath as umath
    enabled = [target for target in umath.__cpu_dispatch__ if umath.__cpu_features__.get(target)]
    return enabled[-1] if enabled else "baseline"


def blas_kernel() -> str:
    """The BLAS numpy calls and the kernel it chose for this CPU (``openblas Haswell``; OpenBLAS
    takes ``OPENBLAS_CORETYPE`` over its own detection). Numpy's wheel bundles its own, told apart
    by its path from those torch or scipy may have loaded."""
    import numpy  # noqa: F401  (loads its BLAS)
    from threadpoolctl import threadpool_info

    blas = [info for info in threadpool_info() if info["user_api"] == "blas"]
    blas = [info for info in blas if "numpy" in info["filepath"]] or blas
    return ", ".join(dict.fromkeys(f"{info['internal_api']} {info.get('architecture') or ''}".strip()
                                   for info in blas)) or "none found"


def numerics() -> dict:
    """What decides a collection's bits: no torch (collection never imports it)."""
    return {"cpu": cpu_model(), "numpy_simd": numpy_simd(), "blas": blas_kernel(), "python": platform.python_version(),
            **{name: version(name) for name in ("numpy", "mujoco", "robosuite")}}

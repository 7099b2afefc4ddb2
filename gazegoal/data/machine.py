"""What a computation's bits depend on besides its inputs and seeds: the CPU, the SIMD code numpy
dispatches to on it, the BLAS kernel, the library versions; and the numerics every simulating
process is pinned to, so that a seed gives the same demos on every x86-64 machine with AVX2.

The scripted expert, the gaze oracle and robosuite's controllers compute with numpy, whose AVX2 and
AVX-512 paths round differently, and with BLAS, whose kernels do too (OpenBLAS's Sandybridge kernel
moves WrapCandy's actions from the first step on); contact then turns a last-bit difference into
another trajectory. So the processes that simulate start under :data:`PINNED` (OpenBLAS's Haswell
kernel, numpy's AVX-512 paths off: what every AVX2 machine runs), whatever the environment of
the process that starts them (:func:`pin`), and so does training (torch's ATen kernels and MKL at
their AVX2 paths: on an AVX2 machine their other paths give other weights from the same seed,
measured 2026-12-22). A dataset records the :func:`numerics` of the
machine that collected each demo (``data/demo_N`` attribute ``machine``) and the path it was
collected under (:func:`numerics_path`, attribute ``numerics``); a run records the same plus
torch's kernels (``machine.json``).

>>> sorted(numerics())
['blas', 'cpu', 'mujoco', 'numpy', 'numpy_simd', 'python', 'robosuite']
>>> sorted(numerics_path(numerics()))
['blas', 'mujoco', 'numpy', 'numpy_simd', 'robosuite']
"""

from __future__ import annotations

import os
import platform
from importlib.metadata import version
from pathlib import Path

# numpy 1.26's AVX-512 dispatch targets: turned off, it takes its AVX2 paths, as on an AVX2 machine
AVX512 = ("AVX512F", "AVX512CD", "AVX512_KNL", "AVX512_KNM", "AVX512_SKX", "AVX512_CLX", "AVX512_CNL", "AVX512_ICL",
          "AVX512_SPR")
# the environment a simulating or training process starts with, read by OpenBLAS, numpy and torch
# (its ATen kernels and MKL's code path) as they load
PINNED = {"OPENBLAS_CORETYPE": "Haswell", "NPY_DISABLE_CPU_FEATURES": " ".join(AVX512),
          "ATEN_CPU_CAPABILITY": "avx2", "MKL_CBWR": "AVX2"}
NEEDS = ("avx2", "fma")  # the CPU flags of OpenBLAS's Haswell kernel
OPT_OUT = "GAZEGOAL_NUMERICS"  # set to "native": this machine's own paths, as before the pin


def cpu_model() -> str:
    """The CPU's model name (Linux), else what the platform says."""
    cpu = Path("/proc/cpuinfo")
    models = [line.split(":", 1)[1].strip() for line in cpu.read_text().splitlines()
              if line.startswith("model name")] if cpu.exists() else []
    return models[0] if models else platform.processor()


def _umath():
    """numpy's compiled core, which knows the SIMD targets it dispatches to."""
    try:
        from numpy._core import _multiarray_umath as umath
    except ImportError:  # numpy < 2
        from numpy.core import _multiarray_umath as umath
    return umath


def numpy_simd() -> str:
    """The widest SIMD target numpy dispatches to here (``AVX2``, ``AVX512_SKX``, ...): the one
    ``NPY_DISABLE_CPU_FEATURES`` lowers."""
    umath = _umath()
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


def numerics_path(found: dict) -> dict:
    """The part of :func:`numerics` a collection's bits follow once pinned: the code paths and the
    libraries, not the CPU model (two CPUs on one path give one dataset)."""
    return {key: found[key] for key in ("numpy_simd", "blas", "numpy", "mujoco", "robosuite")}


def pinnable() -> bool:
    """Whether this CPU runs the pinned path: x86-64 with AVX2 and FMA (elsewhere nothing is pinned,
    and a dataset's ``numerics`` says which path it took)."""
    cpu = Path("/proc/cpuinfo")
    if platform.machine() not in ("x86_64", "AMD64") or not cpu.exists():
        return False
    flags = next((line.split(":", 1)[1].split() for line in cpu.read_text().splitlines()
                  if line.startswith("flags")), [])
    return all(flag in flags for flag in NEEDS) and os.environ.get(OPT_OUT) != "native"


def pin() -> None:
    """Put :data:`PINNED` into this process's environment (``import gazegoal`` does, first thing):
    numpy, OpenBLAS and torch read it as they load, so a process whose first import is gazegoal, and
    every process it starts, runs the pinned path; one that loaded them before still starts its
    workers on it (:func:`on_pinned_path` tells which). Nothing is set where the CPU cannot run it,
    or where ``GAZEGOAL_NUMERICS=native`` asks for the machine's own paths."""
    if pinnable():
        os.environ.update(PINNED)


def on_pinned_path() -> bool:
    """Whether this process's numpy runs the pinned path (always, where nothing can be pinned)."""
    if not pinnable():
        return True
    return blas_kernel() == "openblas " + PINNED["OPENBLAS_CORETYPE"] and not any(
        _umath().__cpu_features__.get(feature) for feature in AVX512)

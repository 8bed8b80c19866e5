"""One BLAS kernel on every x86-64 machine, so a row made here is the row made elsewhere.

NumPy and SciPy ship OpenBLAS built for many CPUs and pick the kernel of the CPU they load on:
on a machine with AVX-512 it is ``SkylakeX``, on one with AVX2 only ``Haswell``. The two sum in
different orders, so a float32 forward pass differs in the last bits — harmless for an argmax,
but a continuous expert's actions feed a chaotic simulator for 1,000 steps, and a MuJoCo
demonstration, evaluation return and every row built on them then differ between the two machines
(measured: the shipped Walker2d expert's first evaluation episode 4,411.547 with the AVX2 kernel,
4,414.583 with the AVX-512 one; classic control and the torch side were identical). OpenBLAS reads
``OPENBLAS_CORETYPE`` once, when it is loaded, so ``pin_blas_kernel`` (called by ``import
alice_il``) sets it to ``Haswell`` — the AVX2 kernel, which every AVX-512 CPU also runs — before
NumPy is imported, on Linux x86-64 CPUs that have AVX2 and FMA, unless it is already set (yours
wins). If NumPy was imported before alice_il the pin cannot act; ``blas_core`` reports the kernel
actually in use and every row records it (``platform.blas_core``), and a warning says so.
"""

from __future__ import annotations

import os
import platform
import sys
import warnings
from pathlib import Path

PINNED = "Haswell"
ENV = "OPENBLAS_CORETYPE"
_due = False  # the pin applied to this machine (set by pin_blas_kernel)


def _cpu_flags() -> set[str]:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("flags"):
                return set(line.split(":", 1)[1].split())
    except OSError:
        pass
    return set()


def applies() -> bool:
    """Whether the pin is meant for this machine: Linux x86-64 with AVX2 and FMA."""
    return (platform.system() == "Linux" and platform.machine() in ("x86_64", "AMD64")
            and {"avx2", "fma"} <= _cpu_flags())


def pin_blas_kernel() -> None:
    """Set ``OPENBLAS_CORETYPE=Haswell`` where it applies (module docstring); no-op elsewhere."""
    global _due
    if ENV in os.environ or not applies():
        return
    _due = True
    if "numpy" not in sys.modules:  # else too late: OpenBLAS has chosen (check_blas_core warns)
        os.environ[ENV] = PINNED


def blas_core() -> str | None:
    """The OpenBLAS kernel NumPy uses (e.g. ``Haswell``, ``SkylakeX``), or None if unknown."""
    import ctypes

    import numpy as np

    libs = Path(np.__file__).parent.parent / "numpy.libs"
    for path in sorted(libs.glob("libscipy_openblas*.so*")) if libs.is_dir() else []:
        try:
            lib = ctypes.CDLL(str(path))
        except OSError:
            continue
        for name in ("scipy_openblas_get_corename64_", "scipy_openblas_get_corename"):
            fn = getattr(lib, name, None)
            if fn is None:
                continue
            fn.restype = ctypes.c_char_p
            core = fn()
            return core.decode() if core else None
    return None


def check_blas_core() -> str | None:
    """``blas_core()``, warning if the pin was due here but another kernel is loaded."""
    core = blas_core()
    if _due and core is not None and core.lower() != PINNED.lower():
        warnings.warn(f"NumPy's OpenBLAS uses the {core} kernel, not {PINNED}: MuJoCo rows made in this process "
                      f"may differ from rows made elsewhere; import alice_il before numpy, or run with {ENV}={PINNED}",
                      RuntimeWarning, stacklevel=2)
    return core

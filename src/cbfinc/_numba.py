"""Whether cbfinc's geometry kernels are compiled with numba.

numba is a dependency, and its kernels are the fast path of every long run. But a process
pays about 0.9 s to import numba and load the cached kernels (numba's own start-up, BLAS check
included), more than a short query spends in them: the NumPy versions compute the same
numbers bit for bit (tests/test_geometry_kernels.py), ~20 µs slower per query. The environment
variable ``CBFINC_KERNELS=numpy`` selects them for a process; it must be set before
:mod:`cbfinc.geometry` is imported (``cbfinc plan`` sets it for its straight-line planner,
``rrt-line``, unless it is set already).
"""

from __future__ import annotations

import importlib.util
import os

#: Name of the environment variable: ``numba`` (default) or ``numpy``.
ENV = "CBFINC_KERNELS"


def numba_enabled() -> bool:
    """True when numba is installed and ``CBFINC_KERNELS`` is not ``numpy``."""
    if os.environ.get(ENV, "numba").strip().lower() == "numpy":
        return False
    return importlib.util.find_spec("numba") is not None


#: Every dispatcher :func:`cached_njit` made in this process (the warm-up's stamp,
#: :mod:`cbfinc.warm_stamp`, finds numba's cache folders through them).
KERNELS: list = []


def cached_njit(f):
    """``numba.njit(f)``, cached on disk (compiling all kernels takes seconds, loading them a
    fraction of one); compiled per process where no cache location is writable. Call only when
    :func:`numba_enabled`."""
    from numba import njit

    try:
        kernel = njit(cache=True, nogil=True)(f)
    except RuntimeError:  # pragma: no cover - no writable cache location
        kernel = njit(nogil=True)(f)
    KERNELS.append(kernel)
    return kernel


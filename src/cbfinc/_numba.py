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
from pathlib import Path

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


#: Name of the file, in each numba cache folder of the kernels, that records which kernel
#: sources the folder's cached machine code was compiled from.
CACHE_STAMP = "cbfinc-kernels.stamp"

_CHECKED_FOLDERS: set[str] = set()  # cache folders checked in this process
_DIGEST: list[str] = []  # the kernel sources' digest, computed once per process


def kernel_sources_digest() -> str:
    """SHA-256 over the compiled package's sources (every ``.py`` file of
    :mod:`cbfinc.compiled`, by name and content) and numba's version."""
    import hashlib

    import numba

    if not _DIGEST:
        h = hashlib.sha256(f"numba {numba.__version__}\n".encode())
        folder = Path(__file__).resolve().parent / "compiled"
        for path in sorted(folder.glob("*.py")):
            h.update(path.name.encode() + b"\0" + path.read_bytes() + b"\0")
        _DIGEST.append(h.hexdigest())
    return _DIGEST[0]


def refresh_cache_folder(folder: str | os.PathLike, digest: str) -> bool:
    """Delete numba's cached kernels in ``folder`` unless its stamp says they were compiled
    from the sources of ``digest``; then stamp it. Returns whether files were deleted.

    Why: numba keys a cached kernel on its own source file's timestamp only, while the
    kernels call (and inline) kernels of other modules; after an edit of a callee (an upgrade,
    a checkout) a caller's stale machine code would still be loaded and silently compute with
    the old callee (seen: obstacles measured as their bounding boxes after the GJK's support
    function changed). One stamp per folder over all kernel sources makes any change to any
    kernel recompile them all, once. A folder that cannot be written is left as it is.
    """
    folder = Path(folder)
    stamp = folder / CACHE_STAMP
    try:
        if stamp.read_text() == digest:
            return False
    except OSError:
        pass  # no stamp (a fresh folder, or one cached before stamps): treated as stale
    deleted = False
    try:
        for entry in os.scandir(folder):
            if entry.name.endswith((".nbi", ".nbc")):
                os.remove(entry.path)
                deleted = True
        tmp = folder / f".{CACHE_STAMP}.{os.getpid()}.tmp"
        tmp.write_text(digest)
        os.replace(tmp, stamp)
    except OSError:
        pass  # missing or read-only: numba then compiles into memory or its user cache
    return deleted


def _check_cache(kernel) -> None:
    """:func:`refresh_cache_folder` on ``kernel``'s cache folder, once per folder per process
    (before any kernel of it is loaded: kernels are loaded at their first call, and this runs
    when they are defined)."""
    try:
        folder = kernel._cache._cache_path  # numba's FunctionCache: where it reads and writes
    except AttributeError:  # pragma: no cover - another numba layout: nothing to check
        return
    if folder not in _CHECKED_FOLDERS:
        _CHECKED_FOLDERS.add(folder)
        refresh_cache_folder(folder, kernel_sources_digest())


def cached_njit(f=None, **options):
    """``numba.njit(f, cache=True, nogil=True, **options)``, cached on disk (compiling all
    kernels takes seconds, loading them a fraction of one); compiled per process where no
    cache location is writable. A cache compiled from other kernel sources is discarded first
    (:func:`refresh_cache_folder`). Used bare (``@cached_njit``) or with numba options
    (``@cached_njit(inline="always")``). Call only when :func:`numba_enabled`."""
    if f is None:
        return lambda g: cached_njit(g, **options)
    from numba import njit

    flags = {"nogil": True, **options}
    try:
        kernel = njit(cache=True, **flags)(f)
    except RuntimeError:  # pragma: no cover - no writable cache location
        kernel = njit(**flags)(f)
    else:
        _check_cache(kernel)
    KERNELS.append(kernel)
    return kernel


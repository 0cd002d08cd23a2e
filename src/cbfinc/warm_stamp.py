"""Whether numba's disk cache already holds what a warm-up would compile: one stamp per case.

:func:`cbfinc.warmup.warm_up` plans the problem briefly before ``cbfinc plan`` starts its
clock, so that no compilation lands in the planning time. Once numba's cache is warm that
costs ~0.3-1 s for nothing but loading (what the real plan loads anyway) and a plan thrown
away. A stamp records, for one warm-up case (:func:`case_key`: the methods, the robot, the
scene's kind and box count and the options the warm-up ran with), what held right after a
complete warm-up:

* numba's and Python's versions;
* a hash of cbfinc's own sources (every ``.py`` file of the package: an edited kernel, or an
  edited caller that passes other argument types, gives another hash);
* the size and modification time [ns] of every file of numba's cache (``.nbi`` index,
  ``.nbc`` data) in the cache folders of the kernels used (numba rewrites an index when it
  saves a new compilation; a cleared cache loses its files).

The case is *fresh* (:func:`is_fresh`) when all of these are unchanged: the warm-up is then
skipped, and the kernels load on their first call inside the timed plan (loading, not
compiling; a compilation there is still measured apart, ``compile_time_s``). Anything else (a
first run, an upgrade, an edited source, a cleared or rewritten cache, another case) warms up
again, with the progress line when something compiles. A stamp that cannot be read is stale;
one that cannot be written is not written (the next run warms up again).

Stamps live in ``numba-warm-up.json`` of :func:`cbfinc.files.cache_dir`.
"""

from __future__ import annotations

import hashlib
import json
import os
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

#: Bumped when the stamp's layout changes (older stamps are then stale).
VERSION = 1
FILE_NAME = "numba-warm-up.json"
_PACKAGE = Path(__file__).resolve().parent
_SOURCES: dict[str, str] = {}  # the package's source hash, computed once per process


def stamp_path() -> Path:
    """The file of the stamps."""
    from cbfinc.files import cache_dir

    return cache_dir() / FILE_NAME


def sources_hash(package: Path = _PACKAGE) -> str:
    """SHA-256 over the relative path and the bytes of every ``.py`` file under ``package``
    (~2 MB, a few ms; computed once per process for the installed package)."""
    key = str(package)
    if key not in _SOURCES:
        h = hashlib.sha256()
        for path in sorted(package.rglob("*.py")):
            h.update(path.relative_to(package).as_posix().encode() + b"\0")
            h.update(path.read_bytes() + b"\0")
        _SOURCES[key] = h.hexdigest()
    return _SOURCES[key]


def case_key(robot: Any, scene: Any, methods: Sequence[str], options: dict[str, Any],
             readouts: bool) -> str:
    """The warm-up case as a string: what decides which kernels and argument types a warm-up
    reaches. ``options`` are :func:`cbfinc.plan`'s keywords (a model file is identified by its
    path, size and modification time); ``readouts``: the post-processed read-outs ran too."""
    model = options.get("model_path")
    if model is not None:
        try:
            st = os.stat(model)
            model = [os.path.abspath(model), st.st_size, st.st_mtime_ns]
        except OSError:
            model = [str(model)]
    boxes = getattr(scene, "boxes", None)
    return json.dumps({
        "robot": getattr(robot, "name", repr(robot)),
        "static": getattr(scene, "is_static", None),
        "boxes": None if boxes is None else len(boxes),
        "methods": list(methods),
        "validator": options.get("validator", "certified"),
        "settings": repr(options.get("settings")),
        "artefacts": sorted(options.get("artefacts") or ()),
        "model": model,
        "readouts": bool(readouts),
    }, sort_keys=True)


def _cache_files(folders: Sequence[str]) -> dict[str, list[int]]:
    """``{path: [size, mtime_ns]}`` of numba's cache files in ``folders``."""
    out: dict[str, list[int]] = {}
    for folder in folders:
        try:
            entries = list(os.scandir(folder))
        except OSError:
            continue  # a folder that is gone holds nothing (and the stamp is then stale)
        for e in entries:
            if e.name.endswith((".nbi", ".nbc")):
                try:
                    st = e.stat()
                except OSError:
                    continue
                out[e.path] = [st.st_size, st.st_mtime_ns]
    return out


def _environment() -> dict[str, Any]:
    import numba

    return {"version": VERSION, "numba": numba.__version__,
            "python": sys.version, "sources": sources_hash()}


def _read_all(path: Path) -> dict[str, Any]:
    """The stamps by case key ({} when missing or unreadable)."""
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return {}
    return data if isinstance(data, dict) else {}


def is_fresh(key: str) -> bool:
    """True when the stamp of case ``key`` matches the sources, numba and its cache now."""
    stamp = _read_all(stamp_path()).get(key)
    if not isinstance(stamp, dict) or stamp.get("environment") != _environment():
        return False
    folders = stamp.get("folders")
    if not isinstance(folders, list) or not all(isinstance(f, str) for f in folders):
        return False
    files = stamp.get("files")
    return bool(files) and _cache_files(folders) == files


def record(key: str, kernels: Sequence[Any]) -> bool:
    """Write the stamp of case ``key`` after a complete warm-up; ``kernels`` are the numba
    dispatchers of the process (:data:`cbfinc._numba.KERNELS`), of which those with a
    compiled or loaded specialisation give the cache folders. Returns whether it was written
    (not when no kernel is cached, or the cache folder is not writable)."""
    from cbfinc import files
    from cbfinc.errors import CbfincError

    folders = sorted({d.stats.cache_path for d in kernels
                      if d.overloads and d.stats.cache_path})
    found = _cache_files(folders)
    if not found:
        return False
    path = stamp_path()
    stamps = _read_all(path)
    stamps[key] = {"environment": _environment(), "folders": folders, "files": found}
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        files.write_json(path, stamps, name="warm-up stamp")
    except (OSError, CbfincError):
        return False  # e.g. a read-only home or a special file: the next run warms up again
    return True

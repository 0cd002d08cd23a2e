"""Where a benchmark row came from: the source revision and the trained files it used.

Every row of a benchmark (Table I, the controller-only run) records the source tree's commit
(``git_rev``) and a short hash of the trained files its method loaded (``model_hash``), so that
a resumed run refuses to mix rows of another model into one file and a table can be traced back
to the code and the models that made it.
"""

from __future__ import annotations

import hashlib
import os
import subprocess
from collections.abc import Iterable
from pathlib import Path


def file_hash(path: str | os.PathLike) -> str:
    """First 16 hex digits of a file's SHA-256."""
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()[:16]


def git_revision() -> str | None:
    """The source tree's commit (12 digits, ``+dirty`` if tracked files differ), or None."""
    here = Path(__file__).resolve().parent
    try:
        rev = subprocess.run(["git", "rev-parse", "--short=12", "HEAD"], cwd=here,
                             capture_output=True, text=True, timeout=10, check=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"],
                               cwd=here, capture_output=True, text=True, timeout=10,
                               check=True).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return None
    return rev + ("+dirty" if dirty else "") if rev else None


def files_hash(paths: Iterable[str | os.PathLike]) -> str:
    """The model hash of a method's trained files (its shipped artefacts on one robot, in the
    method's order): the :func:`file_hash` of each, joined by ``+``."""
    return "+".join(file_hash(p) for p in paths)

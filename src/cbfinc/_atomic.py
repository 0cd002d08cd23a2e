"""Atomic file output: a file is replaced only once its new content is complete."""

from __future__ import annotations

import os
import secrets
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import IO, Any


@contextmanager
def atomic_output(path: Path, *, text: bool = False) -> Iterator[IO[Any]]:
    """Yield a file handle whose content replaces ``path`` only if the block succeeds.

    The data goes to a hidden temporary file next to ``path`` (same file system, so
    :func:`os.replace` is atomic); on any exception it is removed and ``path`` is left as it
    was. Parent folders are created. The temporary file is opened normally rather than with
    :func:`tempfile.mkstemp`, so the result gets the usual umask permissions, not 0600.
    """
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.{secrets.token_hex(4)}.tmp")
    try:
        with open(tmp, "x", newline="") if text else open(tmp, "xb") as fh:
            yield fh
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise

"""Reading a benchmark's rows file, the low-level part: bytes, gzip, lines, strict JSON.

Every row format's reader (:class:`cbfinc.infra.row_schema.RowSchema`) reads its file through
these, so that every format refuses the same bad files the same way: a file that is not a
regular file (a FIFO, ``/dev/zero``, a folder), a file or a decompressed ``.gz`` larger than
:data:`cbfinc.files.MAX_JSONL_BYTES` (a small gzip bomb would otherwise fill the memory), a
line that is not UTF-8 or not strict JSON (NaN, Infinity, duplicate keys, deep nesting). The
piece after the last newline is a write cut short (or nothing) and is never a line.
"""

from __future__ import annotations

import gzip
import io
import os
import zlib
from pathlib import Path
from typing import Any

from cbfinc import files
from cbfinc.errors import FileFormatError

WHAT = "rows file"


def raw_lines(p: Path) -> list[bytes]:
    """The complete lines of the rows file ``p`` (``.gz``: decompressed), undecoded; a missing
    ``.jsonl`` has none (a missing ``.gz`` is an error: it is never a run's live file).

    Raises:
        FileFormatError: not a regular file, too large (on disk or decompressed), or not a
            readable gzip file.
    """
    if p.suffix != ".gz" and not os.path.lexists(p):  # a run that has not written a row yet
        return []
    data = files.read_bytes(p, WHAT, max_bytes=files.MAX_JSONL_BYTES)
    if p.suffix == ".gz":
        try:
            with gzip.GzipFile(fileobj=io.BytesIO(data)) as gz:
                data = gz.read(files.MAX_JSONL_BYTES + 1)
        except (OSError, EOFError, zlib.error) as exc:
            raise FileFormatError(f"{WHAT} {p}: not a readable gzip file ({exc})") from None
        if len(data) > files.MAX_JSONL_BYTES:
            raise FileFormatError(f"{WHAT} {p}: decompresses to over "
                                  f"{files.MAX_JSONL_BYTES} bytes")
    return data.split(b"\n")[:-1]


def decoded_lines(p: Path) -> list[tuple[int, Any]]:
    """``(line number, decoded JSON value)`` of every complete, non-blank line of ``p``.

    Raises:
        FileFormatError: as :func:`raw_lines`, or a line that is not valid strict JSON
            (``rows file <p>: line <n>: …``).
    """
    return [(n, files.loads_json(x, f"{WHAT} {p}: line {n}"))
            for n, x in enumerate(raw_lines(p), start=1) if x.strip()]


def decoded_line(p: Path, line: int) -> Any:
    """Line ``line`` (1-based) of ``p``, decoded (the other lines are not decoded).

    Raises:
        FileFormatError: as :func:`raw_lines`; the file is missing or has fewer complete lines;
            the line is not valid strict JSON.
    """
    if not os.path.lexists(p):
        raise FileFormatError(f"{WHAT} {p}: no such file")
    lines = raw_lines(p)
    if not 1 <= line <= len(lines):
        raise FileFormatError(f"{WHAT} {p}: has {len(lines)} complete lines, no line {line}")
    return files.loads_json(lines[line - 1], f"{WHAT} {p}: line {line}")

"""Every file cbfinc reads or writes goes through here: one set of rules for all formats.

Writes are atomic: the content goes to a hidden temporary file in the target's folder (same file
system), is flushed and fsynced, and then replaces the target with :func:`os.replace`. A reader
sees either the old file or the complete new one, never a half-written file; a failed write
leaves the target as it was. The new file gets the mode of a normal file (0666 less the umask;
:func:`tempfile.mkstemp` would give 0600). A target that exists and is not a regular file (a
device such as ``/dev/null``, a FIFO, a folder) is refused: replacing it would destroy it.

Reads check the file kind before opening (a FIFO would block, ``/dev/zero`` would never end)
and cap the bytes read. JSON is decoded with one decoder (:mod:`cbfinc.strict_json`) that turns
every way a text can fail (bad syntax, nesting too deep, integers beyond Python's digit limit,
NaN where the format forbids it, duplicate keys) into a one-line
:class:`~cbfinc.errors.FileFormatError` naming the file. ``.npz`` archives are read member by
member after checking each array header, so a corrupt stream or a huge declared shape is
refused before any allocation.

Append-only JSONL logs (Table I rows, problem-set checkpoints) are written one fsynced line at
a time; a run killed mid-line leaves a torn last line, which readers ignore and appenders cut
before writing, so a resumed run neither loses nor duplicates a record.
"""

from __future__ import annotations

import csv
import dataclasses
import io
import json
import math
import os
import secrets
import shutil
import stat
import zipfile
import zlib
from collections.abc import Iterable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import IO, Any

import numpy as np

from cbfinc.errors import FileFormatError, InvalidInputError

# the strict JSON decoder and format checks, importable from here as they always were
from cbfinc.strict_json import MAX_JSON_DEPTH as MAX_JSON_DEPTH
from cbfinc.strict_json import check_format as check_format
from cbfinc.strict_json import checkpoint_meta as checkpoint_meta
from cbfinc.strict_json import decode_text
from cbfinc.strict_json import finite_number as finite_number
from cbfinc.strict_json import loads_json as loads_json
from cbfinc.strict_json import parse_json_meta as parse_json_meta

#: Largest JSON file read [bytes]. Scenes, checkpoint metadata and manifests are far smaller.
MAX_JSON_BYTES = 64 * 2**20
#: Largest JSONL log read [bytes] (a full Table I run is ~20 MB).
MAX_JSONL_BYTES = 1024 * 2**20
#: Largest ``.npz`` archive, and the largest total of its uncompressed arrays [bytes].
MAX_NPZ_BYTES = 4 * 2**30

PathLike = str | os.PathLike[str]


# ------------------------------------------------------------------------------ paths
def as_path(value: Any, name: str) -> Path:
    """``value`` as a :class:`Path`, refusing an empty or non-path value.

    An empty string is not "the current folder": ``--out ''`` must never fall back to a default
    (it once overwrote a shipped model).
    """
    if isinstance(value, Path):
        text = str(value)
    elif isinstance(value, str | os.PathLike):
        text = os.fspath(value)
        if not isinstance(text, str):
            raise InvalidInputError(f"{name}: must be a text path, got {value!r}")
    else:
        raise InvalidInputError(f"{name}: must be a path, got {type(value).__name__}")
    if not text.strip():
        raise InvalidInputError(f"{name}: must be a non-empty path, got {text!r}")
    if "\x00" in text:
        raise InvalidInputError(f"{name}: must not contain a NUL character, got {text!r}")
    return Path(text)


def _kind(mode: int) -> str:
    if stat.S_ISDIR(mode):
        return "a folder"
    if stat.S_ISFIFO(mode):
        return "a FIFO"
    if stat.S_ISCHR(mode) or stat.S_ISBLK(mode):
        return "a device"
    if stat.S_ISSOCK(mode):
        return "a socket"
    return "not a regular file"


def check_writable_target(path: PathLike, name: str = "output") -> Path:
    """Return ``path`` if it is absent or a regular file, else raise (never replace a device)."""
    p = as_path(path, name)
    try:
        mode = os.stat(p).st_mode
    except FileNotFoundError:
        return p
    except OSError as exc:
        raise InvalidInputError(f"{name}: cannot inspect {p} ({exc.strerror})") from None
    if not stat.S_ISREG(mode):
        raise InvalidInputError(
            f"{name}: must be a regular file or a new path, got {p}, which is {_kind(mode)}"
        )
    return p


def check_output_folder(path: PathLike, name: str = "output folder") -> Path:
    """Return ``path`` if it is a writable folder or could be made one; create nothing.

    For a command to call before any work, so that a long run does not end on an output it
    cannot write (a symlink to ``/dev/null``, a file, a folder under a file, a read-only place).

    Raises:
        InvalidInputError: ``<name>: must be a folder ...`` on one line.
    """
    p = as_path(path, name)
    probe = p
    while True:
        try:
            mode = os.stat(probe).st_mode
            break
        except FileNotFoundError:
            if probe.parent == probe:
                raise InvalidInputError(f"{name}: no existing folder above {p}") from None
            probe = probe.parent
        except OSError as exc:
            raise InvalidInputError(f"{name}: cannot inspect {probe} ({exc.strerror})") from None
    if not stat.S_ISDIR(mode):
        where = "" if probe == p else f" (it would be made under {probe})"
        raise InvalidInputError(f"{name}: must be a folder, got {p}{where}, and {probe} is "
                                f"{_kind(mode) if not stat.S_ISREG(mode) else 'a file'}")
    if not os.access(probe, os.W_OK | os.X_OK):
        raise InvalidInputError(f"{name}: must be writable, got {p} ({probe} is not)")
    return p


def ensure_folder(path: PathLike, name: str = "output folder") -> Path:
    """Create the folder ``path`` (and its parents) if needed; one-line error if impossible."""
    p = as_path(path, name)
    try:
        p.mkdir(parents=True, exist_ok=True)
    except FileExistsError:
        raise InvalidInputError(f"{name}: must be a folder, got {p}, which is a file") from None
    except OSError as exc:
        raise InvalidInputError(f"{name}: cannot create {p} ({exc.strerror})") from None
    if not os.access(p, os.W_OK):
        raise InvalidInputError(f"{name}: must be writable, got {p}")
    return p


# ------------------------------------------------------------------------------ writing
@contextmanager
def atomic_output(path: PathLike, *, text: bool = False, name: str = "output"
                  ) -> Iterator[IO[Any]]:
    """Yield a file handle whose content replaces ``path`` only if the block succeeds.

    Args:
        path: the target file; its parent folders are created.
        text: open in text mode (UTF-8, no newline translation) instead of binary.
        name: how the target is named in error messages.

    Raises:
        InvalidInputError: ``path`` exists and is not a regular file, is empty, or its folder
            cannot hold a new file.
    """
    target = check_writable_target(path, name)
    tmp = target.with_name(f".{target.name}.{os.getpid()}.{secrets.token_hex(4)}.tmp")
    try:
        target.parent.mkdir(parents=True, exist_ok=True)
        # O_EXCL on a fresh random name: never follows or clobbers anything already there
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)
    except OSError as exc:  # a read-only place, a folder under a file, /proc...
        raise InvalidInputError(f"{name}: cannot write {target} ({exc.strerror or exc})"
                                ) from None
    try:
        with (os.fdopen(fd, "w", encoding="utf-8", newline="") if text
              else os.fdopen(fd, "wb")) as fh:
            yield fh
            fh.flush()
            os.fsync(fh.fileno())
        # checked again: the target may have become something else while we wrote
        check_writable_target(target, name)
        os.replace(tmp, target)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def write_text(path: PathLike, text: str, *, name: str = "output") -> Path:
    """Write ``text`` (UTF-8) to ``path`` atomically; return the path."""
    with atomic_output(path, text=True, name=name) as fh:
        fh.write(text)
    return Path(path)


def write_bytes(path: PathLike, data: bytes, *, name: str = "output") -> Path:
    """Write ``data`` to ``path`` atomically; return the path."""
    with atomic_output(path, name=name) as fh:
        fh.write(data)
    return Path(path)


def write_json(path: PathLike, obj: Any, *, name: str = "output", indent: int | None = 1
               ) -> Path:
    """Write ``obj`` as strict JSON (no NaN or Infinity) plus a newline, atomically."""
    return write_text(path, json.dumps(obj, indent=indent, allow_nan=False) + "\n", name=name)


def cache_dir() -> Path:
    """Where cbfinc caches what it can rebuild (decimated meshes, the warm-up's stamps):
    ``$CBFINC_CACHE_DIR``, else ``$XDG_CACHE_HOME/cbfinc``, else ``~/.cache/cbfinc``."""
    env = os.environ.get("CBFINC_CACHE_DIR")
    if env:
        return Path(env)
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "cbfinc"


def save_figure(fig: Any, path: PathLike, *, dpi: int = 120) -> Path:
    """Write a matplotlib figure to ``path`` (PNG) atomically and close it."""
    import matplotlib.pyplot as plt  # plotting stays out of the import of this module

    try:
        with atomic_output(path, name="figure") as fh:
            fig.savefig(fh, format="png", dpi=dpi, bbox_inches="tight")
    finally:
        plt.close(fig)
    return Path(path)


@contextmanager
def replaced_folder(out_dir: Path) -> Iterator[Path]:
    """Yield an empty temporary sibling of ``out_dir``; when the block succeeds it becomes
    ``out_dir``.

    The swap is two renames on one file system: the old folder aside (to a hidden sibling),
    the new one in, then the old one deleted. A kill before the first rename leaves the old
    folder as it was; between the two (a moment) the complete old folder is in the hidden
    sibling ``.<name>.old-*``; after the second, the new folder is in place. On an exception
    in the block the temporary folder is deleted and ``out_dir`` is untouched.
    """
    tag = f"{os.getpid()}-{secrets.token_hex(4)}"
    tmp = out_dir.with_name(f".{out_dir.name}.new-{tag}")
    tmp.mkdir()
    try:
        yield tmp
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    old = out_dir.with_name(f".{out_dir.name}.old-{tag}")
    had_old = out_dir.exists() or out_dir.is_symlink()
    if had_old:
        os.rename(out_dir, old)
    try:
        os.rename(tmp, out_dir)
    except BaseException:
        if had_old:
            os.rename(old, out_dir)  # put the old folder back before reporting the error
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    if had_old:
        if old.is_dir() and not old.is_symlink():
            shutil.rmtree(old)
        else:
            old.unlink()


# ------------------------------------------------------------------------------ reading
def _open_regular(path: PathLike, what: str) -> tuple[Path, int]:
    """Check that ``path`` names a regular file; return it and its size [bytes]."""
    p = Path(path)
    if "\x00" in str(p):
        raise FileFormatError(f"{what} {str(p)!r}: a path must not contain a NUL character")
    try:
        st = os.stat(p)
    except FileNotFoundError:
        raise FileFormatError(f"{what} {p}: no such file") from None
    except OSError as exc:
        raise FileFormatError(f"{what} {p}: cannot be read ({exc.strerror})") from None
    if not stat.S_ISREG(st.st_mode):
        raise FileFormatError(f"{what} {p}: must be a regular file, it is {_kind(st.st_mode)}")
    return p, st.st_size


def read_bytes(path: PathLike, what: str, *, max_bytes: int = MAX_JSON_BYTES) -> bytes:
    """The content of the regular file ``path``, at most ``max_bytes`` long.

    Args:
        what: how the file is named in messages (``"scene"``, ``"checkpoint"``...).

    Raises:
        FileFormatError: missing, not a regular file, unreadable or larger than the cap.
    """
    p, size = _open_regular(path, what)
    if size > max_bytes:
        raise FileFormatError(f"{what} {p}: {size} bytes is over the limit of {max_bytes}")
    try:
        with open(p, "rb") as fh:
            data = fh.read(max_bytes + 1)
    except OSError as exc:
        raise FileFormatError(f"{what} {p}: cannot be read ({exc.strerror})") from None
    if len(data) > max_bytes:  # grew while we read it
        raise FileFormatError(f"{what} {p}: over the limit of {max_bytes} bytes")
    return data


def read_text(path: PathLike, what: str, *, max_bytes: int = MAX_JSON_BYTES) -> str:
    """The content of the regular file ``path`` as UTF-8 text (see :func:`read_bytes`)."""
    return decode_text(read_bytes(path, what, max_bytes=max_bytes), f"{what} {path}")


# ------------------------------------------------------------------------------ JSON and CSV files
def read_json(path: PathLike, what: str, *, max_bytes: int = MAX_JSON_BYTES) -> Any:
    """Read and strictly decode the JSON file ``path`` (see :func:`loads_json`)."""
    return loads_json(read_bytes(path, what, max_bytes=max_bytes), f"{what} {path}")


def write_csv_rows(path: PathLike, rows: Iterable[dict[str, Any]],
                   fieldnames: Iterable[str] | None = None, *, name: str = "output") -> Path:
    """Write the dicts ``rows`` as a CSV file, atomically: a header of ``fieldnames`` (None:
    the first row's keys), one line per row, with the csv module's ``\\r\\n`` line ends (the
    training histories and curves)."""
    rows = list(rows)
    with atomic_output(path, text=True, name=name) as fh:
        writer = csv.DictWriter(fh, fieldnames=list(rows[0] if fieldnames is None else fieldnames))
        writer.writeheader()
        writer.writerows(rows)
    return Path(path)


def dataclass_csv(items: Iterable[Any], cls: type[Any]) -> str:
    """CSV text of dataclass instances of type ``cls``: a header of its fields, one line per
    item (None as an empty cell)."""
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=list(cls.__dataclass_fields__), lineterminator="\n")
    w.writeheader()
    for item in items:
        w.writerow(dataclasses.asdict(item))
    return buf.getvalue()


# ------------------------------------------------------------------------------ JSONL logs
def read_jsonl(path: PathLike, what: str, *, max_bytes: int = MAX_JSONL_BYTES
               ) -> list[tuple[int, Any]]:
    """The complete lines of a JSONL log as ``(line number, decoded value)``.

    A missing file is an empty log. The piece after the last newline is a write cut short
    (or nothing) and is ignored; blank lines are skipped. A complete line that is not valid
    JSON is an error: it is damage, not an interrupted write.
    """
    p = Path(path)
    if "\x00" in str(p):
        raise FileFormatError(f"{what} {str(p)!r}: a path must not contain a NUL character")
    if not os.path.lexists(p):
        return []
    data = read_bytes(p, what, max_bytes=max_bytes)
    lines = data.split(b"\n")[:-1]
    out = []
    for lineno, raw in enumerate(lines, start=1):
        if raw.strip():
            out.append((lineno, loads_json(raw, f"{what} {p}: line {lineno}")))
    return out


class JsonlAppender:
    """Append JSON records to a log, one fsynced line each; cut a torn last line first.

    Use as a context manager: ``with JsonlAppender(path) as log: log.append(row)``.
    """

    def __init__(self, path: PathLike, *, name: str = "log") -> None:
        self.path = check_writable_target(path, name)
        self._fh: IO[str] | None = None

    def __enter__(self) -> JsonlAppender:
        self.path.parent.mkdir(parents=True, exist_ok=True)
        if self.path.exists():
            with open(self.path, "rb+") as fh:
                data = fh.read()
                if data and not data.endswith(b"\n"):
                    fh.truncate(data.rfind(b"\n") + 1)
                    fh.flush()
                    os.fsync(fh.fileno())
        self._fh = open(self.path, "a", encoding="utf-8", newline="")  # noqa: SIM115
        return self

    @property
    def empty(self) -> bool:
        """Whether the log holds no complete line yet."""
        return self.path.stat().st_size == 0

    def append(self, record: Any) -> None:
        """Write ``record`` as one strict-JSON line, then flush and fsync it."""
        if self._fh is None:
            raise RuntimeError("JsonlAppender.append outside its 'with' block")
        self._fh.write(json.dumps(record, allow_nan=False, separators=(",", ":")) + "\n")
        self._fh.flush()
        os.fsync(self._fh.fileno())

    def __exit__(self, *exc: object) -> None:
        if self._fh is not None:
            self._fh.close()
            self._fh = None


# ------------------------------------------------------------------------------ .npz archives
def read_npz(path: PathLike, what: str, *, max_bytes: int = MAX_NPZ_BYTES
             ) -> dict[str, np.ndarray]:
    """All arrays of a ``.npz`` archive, read without pickle and checked before allocation.

    Each member's ``.npy`` header is read first: an object dtype, or a declared shape whose data
    would not fit in the member's stored size, is refused before the array is allocated; so is an
    archive whose arrays would total more than ``max_bytes``.

    Raises:
        FileFormatError: missing, not a regular file, not a zip archive, a corrupt member, a
            member that is not an ``.npy`` array, or over the limits. The message names the file.
    """
    p, size = _open_regular(path, what)
    where = f"{what} {p}"
    if size > max_bytes:
        raise FileFormatError(f"{where}: {size} bytes is over the limit of {max_bytes}")
    arrays: dict[str, np.ndarray] = {}
    try:
        with zipfile.ZipFile(p) as zf:
            infos = zf.infolist()
            if sum(i.file_size for i in infos) > max_bytes:
                raise FileFormatError(f"{where}: its arrays total over {max_bytes} bytes")
            for info in infos:
                name = info.filename[:-4] if info.filename.endswith(".npy") else info.filename
                if name in arrays:
                    raise FileFormatError(f"{where}: array '{name}' is stored twice")
                with zf.open(info) as fh:
                    arrays[name] = _read_npy_member(fh, info.file_size, f"{where}: array '{name}'")
    except FileFormatError:
        raise
    except zipfile.BadZipFile as exc:
        raise FileFormatError(f"{where}: not a readable .npz archive ({exc})") from None
    except (OSError, EOFError, zlib.error, ValueError, NotImplementedError) as exc:
        raise FileFormatError(f"{where}: corrupt archive ({exc})") from None
    return arrays


def _read_npy_member(fh: IO[bytes], stored: int, where: str) -> np.ndarray:
    fmt = np.lib.format
    try:
        major, _minor = fmt.read_magic(fh)
        if major == 1:
            shape, fortran, dtype = fmt.read_array_header_1_0(fh)
        elif major in (2, 3):
            shape, fortran, dtype = fmt.read_array_header_2_0(fh)
        else:
            raise ValueError(f"unsupported .npy version {major}")
    except Exception as exc:  # numpy parses the header with ast/tokenize: many error types
        first = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise FileFormatError(f"{where}: not an .npy array ({first})") from None
    if dtype.hasobject:
        raise FileFormatError(f"{where}: holds Python objects, which cbfinc never reads")
    n_items = math.prod(shape)
    if n_items * dtype.itemsize > stored:
        raise FileFormatError(
            f"{where}: declared shape {shape} needs {n_items * dtype.itemsize} bytes, "
            f"the archive stores {stored}"
        )
    data = fh.read(n_items * dtype.itemsize)
    if len(data) != n_items * dtype.itemsize:
        raise FileFormatError(f"{where}: truncated data")
    arr = np.frombuffer(data, dtype=dtype)
    if fortran:
        return arr.reshape(shape[::-1]).transpose().copy()
    return arr.reshape(shape).copy()

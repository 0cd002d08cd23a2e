"""An owner file that keeps two runs from writing the same output at once.

A long run (``cbfinc bench table1``, ``collect``, ``problems generate``) holds ``cbfinc.lock``
in its output folder (for problem generation: ``<checkpoint>.lock`` beside the checkpoint) for
as long as it writes there. The file is JSON (``format`` = ``"cbfinc.lock"``, ``version`` 1,
``pid``, ``host``, ``started_utc``, ``command``); it is created complete or not at all (written
to a temporary file, then hard-linked to its name, which fails if the name exists).

A second run finds the file and stops with :class:`OutputLockedError` (one line naming the
owner's pid and host and how to clear a stale lock; the command line exits with status 2). A lock
whose owner is a dead process on this host is stale: it is taken over without asking. A lock
from another host cannot be checked from here and is never taken over.
"""

from __future__ import annotations

import os
import secrets
import sys
from datetime import UTC, datetime
from pathlib import Path
from types import TracebackType

from cbfinc import files
from cbfinc.errors import CbfincError

LOCK_FORMAT = "cbfinc.lock"
LOCK_NAME = "cbfinc.lock"


class OutputLockedError(CbfincError):
    """Another live run holds the output's lock file."""


def _host() -> str:
    """This machine's host name: ``socket.gethostname()``, which on POSIX is the kernel's node
    name; read from ``os.uname()`` there, since importing :mod:`socket` (its enums) costs
    ~5-15 ms of every command's start-up."""
    uname = getattr(os, "uname", None)
    if uname is not None:
        return uname().nodename
    import socket  # Windows: no uname

    return socket.gethostname()


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # exists, owned by another user
        return True
    return True


def _owner(path: Path) -> dict | None:
    """The lock's content, or None if it is gone or unreadable."""
    try:
        data = files.read_json(path, "lock file")
    except CbfincError:
        return None
    return data if isinstance(data, dict) else None


class OutputLock:
    """Hold ``path`` as this process's lock file; use as a context manager.

    Args:
        path: the lock file (see :func:`folder_lock`).

    Raises:
        OutputLockedError: on entry, if a live run (or a run on another host) holds it.
    """

    def __init__(self, path: str | os.PathLike[str]) -> None:
        self.path = Path(path)
        self.held = False

    def _content(self) -> dict:
        return {"format": LOCK_FORMAT, "version": 1, "pid": os.getpid(),
                "host": _host(),
                "started_utc": datetime.now(UTC).isoformat(timespec="seconds"),
                "command": " ".join([Path(sys.argv[0]).name, *sys.argv[1:]])}

    def acquire(self) -> None:
        """Create the lock file, taking over a stale one (see the module docstring)."""
        self.path.parent.mkdir(parents=True, exist_ok=True)
        tmp = self.path.with_name(f".{self.path.name}.{os.getpid()}.{secrets.token_hex(4)}")
        files.write_json(tmp, self._content(), name="lock file")
        try:
            for _attempt in range(3):
                try:
                    os.link(tmp, self.path)  # atomic, and fails if the name exists
                    self.held = True
                    return
                except FileExistsError:
                    pass
                owner = _owner(self.path)
                host = _host()
                if owner is None:
                    if not self.path.exists():
                        continue  # released meanwhile: try again
                    raise OutputLockedError(
                        f"{self.path}: an unreadable lock file is in the way; if no run is "
                        f"writing there, delete it"
                    )
                pid, where = owner.get("pid"), owner.get("host")
                stale = (where == host and isinstance(pid, int) and not isinstance(pid, bool)
                         and pid > 0 and not _pid_alive(pid))
                if not stale:
                    raise OutputLockedError(
                        f"{self.path.parent} is in use by another run (pid {pid} on host "
                        f"{where}, since {owner.get('started_utc')}); wait for it, or if that "
                        f"process is gone delete {self.path}"
                    )
                # the owner is dead: remove its lock only if it is still the same file
                if _owner(self.path) == owner:
                    self.path.unlink(missing_ok=True)
            raise OutputLockedError(f"{self.path}: could not take the lock; try again")
        finally:
            tmp.unlink(missing_ok=True)

    def release(self) -> None:
        """Remove the lock file if this process still owns it."""
        if self.held:
            owner = _owner(self.path)
            if owner is not None and owner.get("pid") == os.getpid() \
                    and owner.get("host") == _host():
                self.path.unlink(missing_ok=True)
            self.held = False

    def __enter__(self) -> OutputLock:
        self.acquire()
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.release()


def folder_lock(folder: str | os.PathLike[str]) -> OutputLock:
    """The lock of an output folder: ``<folder>/cbfinc.lock``."""
    return OutputLock(Path(folder) / LOCK_NAME)

"""numba's on-disk kernel cache is discarded when any kernel source changes (cbfinc._numba).

numba keys a cached kernel on its own file's timestamp only; kernels inline kernels of other
modules, so a stale caller would silently keep an edited callee's old code. Each cache folder
carries a stamp of all kernel sources, and a folder whose stamp differs is emptied first.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from cbfinc import _numba


def _fake_cache(folder: Path) -> list[Path]:
    files = [folder / "gjk.f-10.py311.nbi", folder / "gjk.f-10.py311.1.nbc"]
    for f in files:
        f.write_bytes(b"old machine code")
    (folder / "other.txt").write_text("not numba's")
    return files


def test_a_folder_without_a_stamp_is_emptied_and_stamped(tmp_path: Path) -> None:
    files = _fake_cache(tmp_path)
    assert _numba.refresh_cache_folder(tmp_path, "digest-a") is True
    assert not any(f.exists() for f in files)
    assert (tmp_path / "other.txt").exists()  # only numba's cache files go
    assert (tmp_path / _numba.CACHE_STAMP).read_text() == "digest-a"


def test_a_fresh_stamp_keeps_the_cache(tmp_path: Path) -> None:
    (tmp_path / _numba.CACHE_STAMP).write_text("digest-a")
    files = _fake_cache(tmp_path)
    assert _numba.refresh_cache_folder(tmp_path, "digest-a") is False
    assert all(f.exists() for f in files)


def test_another_digest_empties_the_cache(tmp_path: Path) -> None:
    (tmp_path / _numba.CACHE_STAMP).write_text("digest-a")
    files = _fake_cache(tmp_path)
    assert _numba.refresh_cache_folder(tmp_path, "digest-b") is True
    assert not any(f.exists() for f in files)
    assert (tmp_path / _numba.CACHE_STAMP).read_text() == "digest-b"


def test_a_missing_folder_is_left_alone(tmp_path: Path) -> None:
    assert _numba.refresh_cache_folder(tmp_path / "gone", "d") is False


def test_the_digest_covers_every_kernel_source() -> None:
    pytest.importorskip("numba")
    digest = _numba.kernel_sources_digest()
    assert len(digest) == 64
    # the same process gives the same digest; a child process computes it anew, equal
    child = subprocess.run(
        [sys.executable, "-c", "from cbfinc import _numba; print(_numba.kernel_sources_digest())"],
        capture_output=True, text=True, check=True, env={**os.environ})
    assert child.stdout.strip() == digest


def test_defining_a_kernel_stamps_its_cache_folder() -> None:
    if not _numba.numba_enabled():
        pytest.skip("numba is off (CBFINC_KERNELS=numpy) or not installed")
    from cbfinc.compiled import gjk  # noqa: F401  (defines kernels: their folder is checked)

    folders = {k._cache._cache_path for k in _numba.KERNELS}
    assert folders, "no cached kernel was defined"
    for folder in folders:
        stamp = Path(folder) / _numba.CACHE_STAMP
        if os.access(folder, os.W_OK):
            assert stamp.read_text() == _numba.kernel_sources_digest()

"""cbfinc.files: atomic writes, guarded reads, strict JSON, JSONL logs and .npz archives."""

from __future__ import annotations

import io
import os
import stat
import zipfile

import numpy as np
import pytest

from cbfinc import files
from cbfinc.errors import FileFormatError, InvalidInputError


# ------------------------------------------------------------------------------ writing
def test_atomic_write_replaces_and_gets_normal_mode(tmp_path):
    p = tmp_path / "sub" / "a.txt"
    files.write_text(p, "one")
    files.write_text(p, "two")
    assert p.read_text() == "two"
    umask = os.umask(0)
    os.umask(umask)
    assert stat.S_IMODE(p.stat().st_mode) == 0o666 & ~umask
    assert [x.name for x in p.parent.iterdir()] == ["a.txt"]  # no temporary left


def test_failed_write_keeps_old_content_and_no_temp(tmp_path):
    p = tmp_path / "a.bin"
    files.write_bytes(p, b"old")
    with pytest.raises(RuntimeError), files.atomic_output(p) as fh:
        fh.write(b"new, half")
        raise RuntimeError("killed")
    assert p.read_bytes() == b"old"
    assert [x.name for x in tmp_path.iterdir()] == ["a.bin"]


def test_writer_refuses_special_files(tmp_path):
    fifo = tmp_path / "fifo"
    os.mkfifo(fifo)
    with pytest.raises(InvalidInputError, match="a FIFO"):
        files.write_text(fifo, "x")
    assert stat.S_ISFIFO(fifo.stat().st_mode)
    with pytest.raises(InvalidInputError, match="a folder"):
        files.write_text(tmp_path, "x")
    with pytest.raises(InvalidInputError, match="a device"):
        files.check_writable_target("/dev/null")


@pytest.mark.parametrize("bad", ["", "  ", "a\x00b", 3, None])
def test_empty_or_non_path_is_refused(bad):
    with pytest.raises(InvalidInputError, match="out:"):
        files.as_path(bad, "out")


# ------------------------------------------------------------------------------ reading
def test_reader_refuses_fifo_without_blocking_and_caps_size(tmp_path):
    fifo = tmp_path / "fifo"
    os.mkfifo(fifo)
    with pytest.raises(FileFormatError, match="regular file"):
        files.read_bytes(fifo, "scene")
    with pytest.raises(FileFormatError, match="regular file"):
        files.read_bytes("/dev/zero", "scene")
    big = tmp_path / "big"
    big.write_bytes(b"x" * 101)
    with pytest.raises(FileFormatError, match="over the limit"):
        files.read_bytes(big, "scene", max_bytes=100)
    with pytest.raises(FileFormatError, match="no such file"):
        files.read_bytes(tmp_path / "missing", "scene")


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("[" * 100_000 + "]" * 100_000, "nested"),
        ("[" * 40 + "]" * 40, "nested deeper"),
        ("1" * 5000, "digit"),
        ('{"a": NaN}', "NaN"),
        ('{"a": Infinity}', "Infinity"),
        ('{"a": 1, "a": 2}', "duplicate"),
        ("{", "not valid JSON"),
        (b"\xff\xfe", "UTF-8"),
    ],
)
def test_strict_json_errors_are_one_line(text, match):
    with pytest.raises(FileFormatError, match=match) as err:
        files.loads_json(text, "f.json")
    assert "\n" not in str(err.value)
    assert str(err.value).startswith("f.json")


@pytest.mark.parametrize("version", [True, 1.0, "1", None, 2])
def test_version_must_be_the_exact_integer(version):
    with pytest.raises(FileFormatError, match="version"):
        files.check_format({"format": "x", "version": version}, where="w", fmt="x", version=1)
    files.check_format({"format": "x", "version": 1}, where="w", fmt="x", version=1)


# ------------------------------------------------------------------------------ JSONL
def test_jsonl_torn_last_line_is_ignored_then_cut(tmp_path):
    p = tmp_path / "rows.jsonl"
    with files.JsonlAppender(p) as log:
        assert log.empty
        log.append({"i": 0})
        log.append({"i": 1})
    with open(p, "a") as fh:
        fh.write('{"i": 2, "tor')  # a kill mid-line
    assert [v for _, v in files.read_jsonl(p, "rows")] == [{"i": 0}, {"i": 1}]
    with files.JsonlAppender(p) as log:
        log.append({"i": 2})
    assert [v["i"] for _, v in files.read_jsonl(p, "rows")] == [0, 1, 2]
    p.write_text('{"i": 0}\nbroken\n{"i": 1}\n')
    with pytest.raises(FileFormatError, match="line 2"):
        files.read_jsonl(p, "rows")


def test_jsonl_refuses_nan(tmp_path):
    with files.JsonlAppender(tmp_path / "r.jsonl") as log, pytest.raises(ValueError):
        log.append({"t": float("nan")})


# ------------------------------------------------------------------------------ .npz
def test_npz_roundtrip_including_fortran_order(tmp_path):
    p = tmp_path / "a.npz"
    a = np.arange(12.0).reshape(3, 4)
    np.savez(p, a=a, f=np.asfortranarray(a), s=np.array("meta"))
    out = files.read_npz(p, "dataset")
    assert set(out) == {"a", "f", "s"}
    np.testing.assert_array_equal(out["a"], a)
    np.testing.assert_array_equal(out["f"], a)
    assert str(out["s"][()]) == "meta"


def _npz_with_member(tmp_path, name: str, payload: bytes):
    p = tmp_path / "bad.npz"
    with zipfile.ZipFile(p, "w") as zf:
        zf.writestr(name, payload)
    return p


def test_npz_refuses_huge_declared_shape_before_allocating(tmp_path):
    buf = io.BytesIO()
    np.lib.format.write_array_header_1_0(
        buf, {"descr": "<f8", "fortran_order": False, "shape": (10**12, 10**6)})
    p = _npz_with_member(tmp_path, "q.npy", buf.getvalue() + b"\0" * 64)
    with pytest.raises(FileFormatError, match="declared shape"):
        files.read_npz(p, "dataset")


def test_npz_refuses_objects_npy_and_corrupt_streams(tmp_path):
    buf = io.BytesIO()
    np.save(buf, np.array([{"a": 1}], dtype=object), allow_pickle=True)
    with pytest.raises(FileFormatError, match="objects"):
        files.read_npz(_npz_with_member(tmp_path, "o.npy", buf.getvalue()), "dataset")
    npy = tmp_path / "plain.npy"
    np.save(npy, np.zeros(3))
    with pytest.raises(FileFormatError, match="not a readable .npz"):
        files.read_npz(npy, "dataset")
    good = tmp_path / "good.npz"
    np.savez_compressed(good, a=np.random.default_rng(0).random(5000))
    raw = bytearray(good.read_bytes())
    raw[200:260] = b"\x00" * 60  # damage the deflate stream
    good.write_bytes(bytes(raw))
    with pytest.raises(FileFormatError):
        files.read_npz(good, "dataset")

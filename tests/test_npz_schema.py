"""The .npz array tables (cbfinc.npz_schema): one check for every format that has one."""

from __future__ import annotations

import numpy as np
import pytest

from cbfinc.errors import FileFormatError
from cbfinc.npz_schema import check_arrays

TABLE = {
    "start": ("f", ("P", "n")),
    "count": ("i", ("P",)),
    "box": ("f", ("P", "K", 3)),
    "meta": ("U", ()),
}


def _good() -> dict[str, np.ndarray]:
    return {"start": np.zeros((4, 2)), "count": np.arange(4), "box": np.ones((4, 5, 3)),
            "meta": np.array("{}")}


def test_a_good_file_gives_the_size_of_every_symbol() -> None:
    assert check_arrays("f.npz", _good(), TABLE) == {"P": 4, "n": 2, "K": 5}


@pytest.mark.parametrize("mutate, message", [
    (lambda a: a.pop("count"), "array 'count': is missing"),
    (lambda a: a.update(extra=np.zeros(1)), "array 'extra': is not part of the format"),
    (lambda a: a.update(count=np.zeros(4)),
     "array 'count': wrong dtype float64 (expected kind 'i')"),
    (lambda a: a.update(meta=np.array(1.0)),
     "array 'meta': wrong dtype float64 (expected kind 'U')"),
    (lambda a: a.update(count=np.array([2**64 - 1] * 4, dtype=np.uint64)),
     "array 'count': holds 18446744073709551615, above 2**63 - 1"),
    (lambda a: a.update(start=np.zeros(4)),
     "array 'start': shape (4,) has 1 dimensions, expected 2 (P, n)"),
    (lambda a: a.update(count=np.arange(3)),
     "array 'count': shape (3,): axis 0 (P) is 3, expected 4 (as in array 'start')"),
    (lambda a: a.update(box=np.ones((4, 5, 2))),
     "array 'box': shape (4, 5, 2): axis 2 (3) is 2, expected 3"),
    (lambda a: a["box"].__setitem__((1, 2, 0), np.inf),
     "array 'box': holds a non-finite value at index [1, 2, 0]"),
])
def test_each_rule_is_one_line_naming_the_array(mutate, message) -> None:
    arrays = _good()
    mutate(arrays)
    with pytest.raises(FileFormatError) as exc:
        check_arrays("f.npz", arrays, TABLE)
    assert str(exc.value) == f"f.npz: {message}"


def test_the_controller_problem_sets_use_the_same_check(tmp_path) -> None:
    from cbfinc.experiments.controller_problems import ARRAYS, load_controller_problems

    arrays = {name: np.zeros((2,) * len(shape), dtype={"f": float, "i": np.int64, "U": str}[kind])
              for name, (kind, shape) in ARRAYS.items()}
    arrays["start"] = np.zeros((2, 4))
    arrays["goal"] = np.zeros((3, 4))
    np.savez(tmp_path / "bad.npz", **arrays)
    with pytest.raises(FileFormatError) as exc:
        load_controller_problems(tmp_path / "bad.npz")
    assert str(exc.value).endswith(
        "array 'goal': shape (3, 4): axis 0 (P) is 3, expected 2 (as in array 'start')")

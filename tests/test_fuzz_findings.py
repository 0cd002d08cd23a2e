"""Bad inputs found by the long fuzz run (tests/test_fuzz.py, ``-m slow``), each reproduced here
in the default test run: every one was accepted silently, or refused with a stray warning or
after files had been made.
"""

from __future__ import annotations

import json
import os
import warnings
from dataclasses import asdict

import numpy as np
import pytest

from cbfinc import files
from cbfinc.cbf.collect import MANIFEST, CollectSettings, _check_manifest, collect_dataset
from cbfinc.errors import FileFormatError, InvalidInputError
from cbfinc.methods import get_profile
from cbfinc.planning.problem import load_problem_set, save_problem_set
from cbfinc.robots import load_robot
from cbfinc.scene.io import scene_from_dict


def test_a_number_that_overflows_a_float_is_refused() -> None:
    with pytest.raises(FileFormatError, match="out of a float's range"):
        files.loads_json('{"time_limit": 1e400}', "checkpoint")
    assert files.loads_json('{"time_limit": 1e308}', "checkpoint") == {"time_limit": 1e308}


def test_collect_manifest_with_true_for_an_integer_is_another_collection(tmp_path) -> None:
    settings = CollectSettings(n_scenes=2, samples_per_scene=6, rollouts_per_scene=1)
    manifest = {"robot": "magician", "settings": asdict(settings)}
    _check_manifest(tmp_path, "magician", settings)  # writes the manifest: accepted
    manifest["settings"]["rollouts_per_scene"] = True  # == 1 in Python, not in the file
    (tmp_path / MANIFEST).write_text(json.dumps(manifest))
    with pytest.raises(InvalidInputError, match="another collection"):
        _check_manifest(tmp_path, "magician", settings)


def test_collect_into_a_fifo_is_refused_before_any_file_is_made(tmp_path) -> None:
    fifo = tmp_path / "fifo"
    os.mkfifo(fifo)
    with pytest.raises(InvalidInputError, match="regular file"):
        collect_dataset("magician", CollectSettings(n_scenes=1, samples_per_scene=2), fifo,
                        progress=False)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["fifo"]


def test_problem_set_with_uint64_beyond_int64_is_refused(tmp_path) -> None:
    path = save_problem_set(get_profile(load_robot("magician")).problem_set("easy"),
                            tmp_path / "ok.npz")
    with np.load(path, allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files}
    arrays["effort"] = np.full(arrays["effort"].shape, 2**64 - 1, dtype=np.uint64)
    bad = tmp_path / "bad.npz"
    np.savez(bad, **arrays)
    with pytest.raises(FileFormatError, match="above 2\\*\\*63 - 1"):
        load_problem_set(bad)


def test_a_huge_quaternion_is_refused_without_a_numpy_warning() -> None:
    box = {"center": [0.3, 0.0, 0.2], "half_extents": [0.05, 0.05, 0.05],
           "quat_wxyz": [1.0, 0.0, 0.0, 1e308]}
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a RuntimeWarning would fail the test
        with pytest.raises((InvalidInputError, FileFormatError), match="unit quaternion"):
            scene_from_dict({"format": "cbfinc.scene", "version": 1, "boxes": [box],
                             "floor": True})

"""The motion check's field is ``MotionCheckSettings.check`` (it was ``method``, a third meaning
of the word next to the CLI's planner and ``Method.planner``). Nothing written to a file ever
carried the old name: rows, the CLI and ``cbfinc.plan`` call the check ``validator``, so every
shipped row reads and re-runs as before."""

from __future__ import annotations

import pytest

from cbfinc.errors import InvalidInputError
from cbfinc.experiments import row_regression as rr
from cbfinc.geometry import CollisionWorld, MotionCheckSettings, MotionValidator
from cbfinc.geometry.motion import CHECKS
from cbfinc.methods.planner import make_validator
from cbfinc.planning.problem import shipped_problem_set
from cbfinc.robots import load_robot

ROWS = rr.REPO_ROOT / "data"


@pytest.fixture(scope="module")
def world():
    robot = load_robot("magician")
    return CollisionWorld(robot, shipped_problem_set("magician", "easy")[0].scene)


def test_the_check_is_chosen_by_its_field(world):
    assert MotionCheckSettings().check == "certified"
    for check in CHECKS:
        assert MotionValidator(world, MotionCheckSettings(check=check)).settings.check == check
        assert make_validator(world, check).settings.check == check
        assert make_validator(world, check=check).settings.check == check


def test_an_unknown_check_is_refused_by_its_field_name():
    with pytest.raises(InvalidInputError,
                       match=r"^check: must be one of certified, discrete, got 'rrt'$"):
        MotionCheckSettings(check="rrt")


def test_the_checks_differ_as_documented(world):
    """discrete: a state every ``resolution`` rad, end state included; certified: one query
    where the clearance covers the whole sweep. A long move through free space: the discrete
    check examines many states, the certified one few."""
    q0 = world.robot.lower * 0.0  # free in this scene (the counts below need it)
    q1 = q0.copy()
    q1[0] += 0.6
    discrete = make_validator(world, "discrete", 0.03)
    certified = make_validator(world, "certified")
    assert discrete.segment_valid(q0, q1) == certified.segment_valid(q0, q1)
    assert discrete.checks == 20  # 0.6 rad / 0.03 rad
    assert certified.checks < discrete.checks


@pytest.mark.parametrize("name", ["table1_retimed_rows.jsonl.gz",
                                  "arena/arena_small_rows.jsonl.gz"])
def test_shipped_rows_name_the_check_validator_and_read_as_before(world, name):
    kind, rows = rr.read_shipped(ROWS / name)
    assert kind in ("table1", "arena") and rows
    checks = {item.row["validator"] for item in rows}
    assert checks <= set(CHECKS)
    assert not any("check" in item.row for item in rows)  # the new name is in no row
    for check in checks:  # what a re-run builds from the row's field
        assert make_validator(world, check).settings.check == check

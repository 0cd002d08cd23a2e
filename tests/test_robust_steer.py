"""The robustness mechanism of the learned steer: the stall test, the extension statistics,
the vanilla fallback and its settings (issue 9).

The controllers here are hand-made so that the expected end of each roll-out is known:
one drives straight at the target (never stalls), one circles around it (always stalls), one
commands nothing (stuck).
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from cbfinc.control import ControlStep
from cbfinc.errors import FileFormatError, InvalidInputError
from cbfinc.geometry import CollisionWorld, MotionValidator
from cbfinc.planning import ControllerSteer, RrtSettings, StraightLineSteer, plan_rrt
from cbfinc.planning.extensions import END_CAUSES, ExtensionStats, end_cause
from cbfinc.planning.fallback import FallbackSteer
from cbfinc.scene import Box, Scene


def _cs(u):
    return ControlStep(u=u, u_nominal=u, h=float("nan"), slack=0.0, active=False)


A = np.array([-1.0, -0.3, 0.0, -2.0, 0.0, 1.8, 0.8])
B = np.array([1.0, -0.3, 0.0, -2.0, 0.0, 1.8, 0.8])


class _Straight:
    """u = 0.5 rad/s straight toward the goal."""

    def step(self, q, obs, q_goal, t):
        d = q_goal - q
        u = 0.5 * d / max(float(np.linalg.norm(d)), 1e-9)
        return _cs(u)


class _Circle:
    """u perpendicular to the goal direction (in the plane of joints 0 and 1): moves, never
    gets closer."""

    def step(self, q, obs, q_goal, t):
        d = q_goal - q
        u = np.zeros_like(q)
        u[0], u[1] = -d[1], d[0]
        n = float(np.linalg.norm(u))
        u = 0.5 * u / n if n > 0 else np.array([0.0, 0.5] + [0.0] * (len(q) - 2))
        return _cs(u)


class _Still:
    def step(self, q, obs, q_goal, t):
        return _cs(np.zeros_like(q))


@pytest.fixture(scope="module")
def free(panda_robot):
    return MotionValidator(CollisionWorld(panda_robot, Scene(())))


def test_stall_test_stops_a_circling_rollout_early(free):
    rng = np.random.default_rng(0)
    off = ControllerSteer(_Circle()).extend(A, 0.0, B, free, rng)
    on = ControllerSteer(_Circle(), stall_window=12).extend(A, 0.0, B, free, rng)
    assert not off.stalled and end_cause(off) == "horizon" and off.steps == 120
    assert on.stalled and end_cause(on) == "stalled"
    # the first window over which progress can be measured ends the roll-out
    assert on.steps == 12
    np.testing.assert_array_equal(on.states, off.states[: on.steps + 1])


def test_stall_test_leaves_progressing_and_stuck_rollouts_alone(free):
    rng = np.random.default_rng(0)
    plain = ControllerSteer(_Straight()).extend(A, 0.0, B, free, rng)
    tested = ControllerSteer(_Straight(), stall_window=12).extend(A, 0.0, B, free, rng)
    assert not tested.stalled and tested.steps == plain.steps
    still = ControllerSteer(_Still(), stall_window=12).extend(A, 0.0, B, free, rng)
    assert not still.moved and end_cause(still) == "stuck"


@pytest.mark.parametrize("bad", [{"stall_window": 0}, {"stall_ratio": 1.5},
                                 {"stall_ratio": -0.1}, {"stall_window": 2.5}])
def test_stall_settings_refused(bad):
    with pytest.raises(InvalidInputError):
        ControllerSteer(_Straight(), **bad)


def test_plan_records_every_extension(panda_robot):
    world = CollisionWorld(panda_robot, Scene((Box([0.55, 0.0, 0.5], [0.06, 0.06, 0.3]),)))
    res = plan_rrt(panda_robot, MotionValidator(world), A, B, ControllerSteer(),
                   RrtSettings(max_explored=60), np.random.default_rng(1))
    ext = res.extensions
    assert ext is not None and ext.attempts == res.explored_nodes
    assert set(ext.counts) == set(END_CAUSES) and 0 < ext.from_root <= ext.attempts
    assert sum(ext.steps.values()) > 0
    d = json.loads(json.dumps(res.summary()))["extensions"]
    assert d["counts"] == ext.counts and d["from_root"] == ext.from_root


def test_straight_line_edges_are_classified(panda_robot):
    world = CollisionWorld(panda_robot, Scene((Box([0.55, 0.0, 0.5], [0.06, 0.06, 0.3]),)))
    v, rng = MotionValidator(world), np.random.default_rng(0)
    assert end_cause(StraightLineSteer(range=10.0).extend(A, 0.0, B, v, rng)) == "blocked"
    assert end_cause(StraightLineSteer(range=0.1).extend(A, 0.0, A + 0.5, v, rng)) == "horizon"
    assert end_cause(StraightLineSteer(range=10.0).extend(A, 0.0, A + 0.05, v, rng)) == "reached"
    stats = ExtensionStats()
    stats.record(StraightLineSteer(range=10.0).extend(A, 0.0, B, v, rng), from_root=True)
    assert stats.failed == 1 and stats.failed_steps == 0 and stats.from_root == 1


class _Counting:
    """Wraps a steer and counts its calls."""

    def __init__(self, steer):
        self.steer, self.n = steer, 0

    def extend(self, *args, **kw):
        self.n += 1
        return self.steer.extend(*args, **kw)


def test_fallback_takes_over_a_node_after_its_failures(free):
    primary = _Counting(ControllerSteer(_Circle(), stall_window=12))
    vanilla = _Counting(ControllerSteer(_Straight()))
    fb = FallbackSteer(primary, vanilla, after_failures=2)
    rng = np.random.default_rng(0)
    ends = [fb.extend(A, 0.0, B, free, rng) for _ in range(4)]
    assert [e.stalled for e in ends] == [True, True, False, False]
    assert primary.n == 2 and vanilla.n == 2 and fb.calls == {"primary": 2, "vanilla": 2}
    # another node has its own count
    fb.extend(A + 0.01, 0.0, B, free, rng)
    assert primary.n == 3
    fb.reset()
    fb.extend(A, 0.0, B, free, rng)
    assert primary.n == 4


def test_fallback_without_probability_keeps_the_random_stream(panda_robot):
    """p = 0 draws nothing: the plan is exactly that of the primary steer whenever the count
    never triggers."""
    world = CollisionWorld(panda_robot, Scene((Box([0.55, 0.0, 0.5], [0.06, 0.06, 0.3]),)))
    v = MotionValidator(world)
    s = RrtSettings(max_explored=40)
    alone = plan_rrt(panda_robot, v, A, B, ControllerSteer(), s, np.random.default_rng(3))
    wrapped = plan_rrt(panda_robot, v, A, B,
                       FallbackSteer(ControllerSteer(), StraightLineSteer(),
                                     after_failures=None),
                       s, np.random.default_rng(3))
    assert alone.success == wrapped.success and alone.tree_size == wrapped.tree_size
    np.testing.assert_array_equal(alone.tree.states, wrapped.tree.states)


def test_fallback_probability_one_is_vanilla(free):
    primary = _Counting(ControllerSteer(_Circle()))
    fb = FallbackSteer(primary, StraightLineSteer(), vanilla_probability=1.0)
    for _ in range(5):
        fb.extend(A, 0.0, B, free, np.random.default_rng(0))
    assert primary.n == 0 and fb.calls["vanilla"] == 5


@pytest.mark.parametrize("kw", [{"after_failures": 0}, {"vanilla_probability": 2.0},
                                {"vanilla_probability": "x"}])
def test_fallback_bad_arguments(kw):
    with pytest.raises(InvalidInputError):
        FallbackSteer(StraightLineSteer(), StraightLineSteer(), **kw)
    with pytest.raises(InvalidInputError):
        FallbackSteer(object(), StraightLineSteer())


def test_cbf_steer_settings_build_the_fallback(panda_robot):
    from cbfinc.methods import make_steer
    from cbfinc.methods.scbf import CbfSteerSettings

    world = CollisionWorld(panda_robot, Scene(()))
    s = make_steer("scbf-rrt", panda_robot, world,
                   settings=CbfSteerSettings(stall_window=12, fallback="line", fallback_after=3))
    assert isinstance(s, FallbackSteer) and isinstance(s.vanilla, StraightLineSteer)
    assert s.primary.stall_window == 12 and s.after_failures == 3
    assert isinstance(make_steer("scbf-rrt", panda_robot, world), ControllerSteer)
    with pytest.raises(InvalidInputError, match="fallback"):
        CbfSteerSettings(fallback="bitstar")
    with pytest.raises(InvalidInputError, match="not both"):
        CbfSteerSettings(fallback="lqr", complete_after=10)


def test_table1_row_extensions_are_validated():
    from cbfinc.experiments.table1_rows import ROW_SCHEMA
    from cbfinc.infra.row_schema import check_fields

    field = [f for f in ROW_SCHEMA.fields if f.name == "extensions"]
    good = {"counts": dict.fromkeys(END_CAUSES, 1), "steps": dict.fromkeys(END_CAUSES, 0),
            "from_root": 2}
    check_fields(field, (), {"extensions": good}, "row")
    check_fields(field, (), {}, "row")  # rows written before the field existed
    for bad in ({**good, "from_root": -1}, {**good, "counts": {"reached": 1}}, "x"):
        with pytest.raises(FileFormatError, match="extensions"):
            check_fields(field, (), {"extensions": bad}, "row")


def test_line_first_keeps_a_free_line_and_rescues_a_blocked_one(panda_robot):
    from cbfinc.planning.fallback import LineFirstSteer

    world = CollisionWorld(panda_robot, Scene((Box([0.55, 0.0, 0.5], [0.06, 0.06, 0.3]),)))
    v, rng = MotionValidator(world), np.random.default_rng(0)
    rescue = _Counting(ControllerSteer(_Straight()))
    s = LineFirstSteer(StraightLineSteer(range=10.0), rescue)
    free_edge = s.extend(A, 0.0, A + 0.3, v, rng)
    assert free_edge.reached and rescue.n == 0 and len(free_edge.states) == 2
    blocked = s.extend(A, 0.0, B, v, rng)  # the box is on the straight line
    assert rescue.n == 1 and s.calls == {"line": 2, "rescue": 1}
    assert blocked.steps > 0  # the roll-out's motion, not the line's empty edge
    s.reset()
    assert s.calls == {"line": 0, "rescue": 0}
    with pytest.raises(InvalidInputError):
        LineFirstSteer(object(), rescue)


def test_cbf_steer_settings_line_first(panda_robot):
    from cbfinc.methods import make_steer
    from cbfinc.methods.scbf import CbfSteerSettings
    from cbfinc.planning.fallback import LineFirstSteer

    world = CollisionWorld(panda_robot, Scene(()))
    s = make_steer("scbf-rrt", panda_robot, world, settings=CbfSteerSettings(line_first=True))
    assert isinstance(s, LineFirstSteer) and isinstance(s.rescue, ControllerSteer)


def test_robust_defaults_are_per_robot(panda_robot, magician_robot):
    """scbf-rrt-robust: the Panda's near-goal LQR fallback, the Magician's straight line first
    (each chosen on that robot's tuning sets); both retire failing goal nodes after 2."""
    from cbfinc.methods import get_method, make_steer
    from cbfinc.planning.fallback import LineFirstSteer

    m = get_method("scbf-rrt-robust")
    panda = make_steer("scbf-rrt-robust", panda_robot, CollisionWorld(panda_robot, Scene(())))
    magician = make_steer("scbf-rrt-robust", magician_robot,
                          CollisionWorld(magician_robot, Scene(())))
    assert isinstance(panda, FallbackSteer) and panda.goal_radius == 1.0
    assert isinstance(magician, LineFirstSteer)
    assert m.rrt_overrides("panda", None) == m.rrt_overrides("magician", None) == {
        "goal_retire_after": 2}
    assert get_method("scbf-rrt").rrt_overrides("magician", None) == {}


class _GoalBlocked:
    """Extends toward random samples by a short straight step; every goal extension is
    blocked. Records the start node of each goal extension."""

    def __init__(self):
        self.goal_from: list[bytes] = []

    def extend(self, q_from, t_from, target, validator, rng, is_goal=False):
        from cbfinc.planning import Edge

        if is_goal:
            self.goal_from.append(np.asarray(q_from).tobytes())
            return Edge.stay(q_from, t_from, collided=True)
        return StraightLineSteer(range=0.3).extend(q_from, t_from, target, validator, rng)


@pytest.mark.parametrize("retire", [None, 1, 3])
def test_goal_retirement_spreads_goal_extensions_over_nodes(free, panda_robot, retire):
    steer = _GoalBlocked()
    res = plan_rrt(panda_robot, free, A, B, steer,
                   RrtSettings(max_explored=150, goal_retire_after=retire),
                   np.random.default_rng(4))
    assert not res.success
    uses = {k: steer.goal_from.count(k) for k in set(steer.goal_from)}
    if retire is None:
        assert max(uses.values()) > 3  # the nearest node keeps taking the goal samples
    else:
        assert max(uses.values()) <= retire
    # a retired node stays in the tree: random samples still grow from it
    assert res.tree_size > 1


def test_goal_retirement_setting_refused():
    with pytest.raises(InvalidInputError, match="goal_retire_after"):
        RrtSettings(goal_retire_after=0)


def test_fallback_goal_radius(free):
    primary = _Counting(ControllerSteer(_Circle()))
    vanilla = _Counting(ControllerSteer(_Straight()))
    fb = FallbackSteer(primary, vanilla, after_failures=None, goal_radius=1.0)
    rng = np.random.default_rng(0)
    fb.extend(A, 0.0, A + 0.3, free, rng, is_goal=True)   # 0.79 rad from the goal: vanilla
    fb.extend(A, 0.0, A + 0.5, free, rng, is_goal=False)  # a random sample: learned
    fb.extend(A, 0.0, B, free, rng, is_goal=True)         # far from the goal: learned
    assert vanilla.n == 1 and primary.n == 2
    with pytest.raises(InvalidInputError, match="goal_radius"):
        FallbackSteer(primary, vanilla, goal_radius=-1.0)


def test_scale_saturated_filter_takes_the_numpy_path(panda_robot):
    """The fused kernel clips per joint: a filter over a direction-keeping LQR must not use it."""
    from cbfinc.control import CbfQpFilter, LqrController
    from cbfinc.methods import get_method, load_artefacts
    from cbfinc.methods.scbf import CbfSteerSettings, _filter

    art = load_artefacts(get_method("scbf-rrt"), panda_robot)
    clip = _filter(panda_robot, art, CbfSteerSettings())
    scale = _filter(panda_robot, art, CbfSteerSettings(saturation="scale"))
    assert isinstance(scale, CbfQpFilter) and scale._fused is None
    assert isinstance(scale.nominal, LqrController) and scale.nominal.saturation == "scale"
    q = np.array([0.0, -0.5, 0.0, -2.0, 0.0, 1.5, 0.5])
    goal = q + np.array([3.0, 0.2, 0.0, 0.0, 0.0, 0.0, 0.0])  # far: the LQR saturates
    obs = CollisionWorld(panda_robot, Scene(())).clearance(q)
    u_clip = clip.step(q, obs, goal).u_nominal
    u_scale = scale.step(q, obs, goal).u_nominal
    d = goal - q
    assert not np.allclose(u_clip / np.linalg.norm(u_clip), d / np.linalg.norm(d))
    np.testing.assert_allclose(u_scale / np.linalg.norm(u_scale), d / np.linalg.norm(d))

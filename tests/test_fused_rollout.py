"""The compiled roll-out loop (compiled/fused_rollout.py) gives the step-by-step roll-out's
edges and counts, and is used exactly where it applies."""

from __future__ import annotations

import copy

import numpy as np
import pytest

from cbfinc.compiled import fused_rollout as _fused_rollout
from cbfinc.control import LqrController
from cbfinc.geometry import CollisionWorld, MotionCheckSettings, MotionValidator
from cbfinc.geometry.observation import SignedDistanceObservation
from cbfinc.methods import get_method, get_profile, load_artefacts, make_steer
from cbfinc.planning import ControllerSteer
from cbfinc.robots import load_robot
from cbfinc.scene import Box, Scene

needs_numba = pytest.mark.skipif(not _fused_rollout.USE_NUMBA, reason="numba kernels disabled")


def _steer(kind: str, robot, world, stall: int | None) -> ControllerSteer:
    if kind == "lqr":
        return ControllerSteer(LqrController(robot.u_max), stall_window=stall)
    learned = make_steer("scbf-rrt", robot, world,
                         artefacts=load_artefacts(get_method("scbf-rrt"), robot, {}))
    return ControllerSteer(learned.controller, observe=learned.observe, stall_window=stall)


def _step_by_step(steer: ControllerSteer) -> ControllerSteer:
    """The same steer with the compiled loop switched off."""
    steer._fused_loop = lambda robot, validator: None
    return steer


def _same_edges(a, b) -> None:
    assert np.array_equal(a.states, b.states)
    assert np.array_equal(a.controls, b.controls) and np.array_equal(a.times, b.times)
    for name in ("reached", "collided", "stuck", "stalled", "steps", "breaks"):
        assert getattr(a, name) == getattr(b, name), name
    if a.h is None:
        assert b.h is None
    else:
        np.testing.assert_array_equal(a.h, b.h)
        # |u − u_nom| is summed in another order than NumPy's dot (a read-out, no decision)
        np.testing.assert_allclose(a.correction, b.correction, rtol=1e-12, atol=1e-15)


@needs_numba
@pytest.mark.parametrize("name", ["panda", "magician"])
@pytest.mark.parametrize("kind", ["lqr", "learned"])
@pytest.mark.parametrize(("method", "coarse"), [("discrete", True), ("certified", True),
                                                ("certified", False)])
def test_loop_gives_the_step_by_step_edges_and_counts(name: str, kind: str, method: str,
                                                      coarse: bool) -> None:
    """Shipped hard scenes (and one with moving boxes), random and goal extensions, with and
    without the stall test, both validators (certified: with and without the whole-piece
    first try): bit-identical edges, the same checks, certificates and control steps;
    collisions happen, and the loop decides them itself."""
    robot = load_robot(name)
    problems = list(get_profile(robot).problem_set("hard").problems[:3])
    moving = Scene((Box((0.45, 0.1, 0.35), (0.08, 0.08, 0.08), velocity=(-0.3, 0.0, 0.0)),
                    Box((0.1, 0.45, 0.3), (0.06, 0.1, 0.06), velocity=(0.0, -0.2, 0.1))))
    scenes = [p.scene for p in problems] + [moving]
    collided = decided = handed = 0
    for index, scene in enumerate(scenes):
        world = CollisionWorld(robot, scene)
        world_ref = copy.deepcopy(world)
        validator = MotionValidator(world, MotionCheckSettings(check=method))
        reference = MotionValidator(world_ref, validator.settings)
        stall = 12 if index == 1 else None
        fast = _steer(kind, robot, world, stall)
        slow = _step_by_step(_steer(kind, robot, world_ref, stall))
        fast.coarse_check = slow.coarse_check = coarse
        assert fast._fused_loop(robot, validator) is not None
        rng = np.random.default_rng([index, 3])
        starts = [q for q in robot.sample_uniform(rng, 120) if not world.in_collision(q)][:12]
        for i, q0 in enumerate(starts):
            target = robot.sample_uniform(rng)
            t0 = 0.5 * i if scene is moving else 0.0
            a = fast.extend(q0, t0, target, validator, rng, is_goal=i % 3 == 0)
            b = slow.extend(q0, t0, target, reference, rng, is_goal=i % 3 == 0)
            _same_edges(a, b)
            collided += a.collided
            if kind == "learned" and a.moved:
                assert a.online_time > 0.0
        assert (validator.checks, validator.certified) == (reference.checks,
                                                           reference.certified)
        assert fast.control_steps == slow.control_steps > 0
        loop = fast._fused_loop(robot, validator)
        decided += loop.collisions
        handed += loop.handed_back
    assert collided > 5
    # most collisions were decided in the loop (GJK's certified depth); the learned roll-outs,
    # which graze obstacles, also hand steps back to coal (both paths gave the same edges)
    assert decided > 0
    if kind == "learned" and method == "discrete":
        assert handed > 0


@needs_numba
def test_loop_applies_only_where_documented() -> None:
    """A certified validator whose contact tolerance is not above GJK's contact distance, a
    wrapped controller, an observation of another world, or the scaled LQR keep the
    step-by-step roll-out."""
    robot = load_robot("panda")
    scene = get_profile(robot).problem_set("hard").problems[0].scene
    world = CollisionWorld(robot, scene)
    discrete = MotionValidator(world, MotionCheckSettings(check="discrete"))
    certified = MotionValidator(world, MotionCheckSettings(check="certified"))
    too_fine = MotionValidator(world, MotionCheckSettings(check="certified",
                                                          contact_tolerance=1e-8))
    lqr = ControllerSteer()
    assert lqr._fused_loop(robot, discrete) is not None and lqr.fallback_reason is None
    assert lqr._fused_loop(robot, certified) is not None
    assert lqr._fused_loop(robot, too_fine) is None
    assert lqr.fallback_reason.startswith("validator: ")
    assert "contact tolerance" in lqr.fallback_reason
    scaled = ControllerSteer(LqrController(robot.u_max, saturation="scale"))
    assert scaled._fused_loop(robot, discrete) is None
    assert scaled.fallback_reason.startswith("nominal: ") and "scale" in scaled.fallback_reason
    learned = _steer("learned", robot, world, None)
    assert learned._fused_loop(robot, discrete) is not None

    class Wrapped:
        def __init__(self, inner) -> None:
            self.inner = inner

        def step(self, q, obs, q_goal, t=0.0):
            return self.inner.step(q, obs, q_goal, t)

    wrapped = ControllerSteer(Wrapped(learned.controller), observe=learned.observe)
    assert wrapped._fused_loop(robot, discrete) is None
    assert wrapped.fallback_reason.startswith("controller: Wrapped has no compiled form")
    other = ControllerSteer(learned.controller,
                            observe=SignedDistanceObservation(CollisionWorld(robot, scene)).observe)
    assert other._fused_loop(robot, discrete) is None
    assert other.fallback_reason.startswith("observation: ") and "another world" in \
        other.fallback_reason
    # and the loop is rebuilt when the validator changes
    assert learned._fused_loop(robot, MotionValidator(world, discrete.settings)) is not None


@needs_numba
def test_a_steer_whose_observation_has_no_compiled_form_falls_back_and_says_why() -> None:
    """The learned filter with an observe hook that is not an observation model's ``observe``
    (the same clearance, through a lambda), a subclass that redefines ``observe``, or an
    observation without ``compiled_spec``: the step-by-step roll-out (the same edges), and
    ``fallback_reason`` names the observation."""
    robot = load_robot("panda")
    scene = get_profile(robot).problem_set("hard").problems[0].scene
    world = CollisionWorld(robot, scene)
    validator = MotionValidator(world, MotionCheckSettings(check="discrete"))
    learned = _steer("learned", robot, world, None)

    class Shifted(SignedDistanceObservation):
        def observe(self, q, t=0.0):
            return self.world.clearance(q, t)

    class Plain:  # an observation model of its own, without a compiled form
        def __init__(self, world) -> None:
            self.world = world

        def observe(self, q, t=0.0):
            return self.world.clearance(q, t)

    hooks = {"lambda": lambda q, t: world.clearance(q, t),
             "Shifted redefines observe": Shifted(world).observe,
             "Plain has no compiled form": Plain(world).observe}
    rng = np.random.default_rng(5)
    starts = [q for q in robot.sample_uniform(rng, 40) if not world.in_collision(q)][:4]
    targets = robot.sample_uniform(rng, len(starts))
    for words, hook in hooks.items():
        steer = ControllerSteer(learned.controller, observe=hook)
        assert steer.compiled_loop(validator).part == "observation"
        assert steer.fallback_reason.startswith("observation: ")
        assert words in steer.fallback_reason, steer.fallback_reason
        fast = ControllerSteer(learned.controller, observe=learned.observe)
        for q0, target in zip(starts, targets, strict=True):
            a = steer.extend(q0, 0.0, target, validator, rng)
            b = fast.extend(q0, 0.0, target, copy.copy(validator), rng)
            np.testing.assert_allclose(a.states, b.states, rtol=0, atol=1e-9)
            assert (a.collided, a.reached, a.steps) == (b.collided, b.reached, b.steps)
        assert fast.fallback_reason is None


@needs_numba
def test_a_new_controller_with_a_compiled_spec_joins_the_loop() -> None:
    """The loop is picked by the parts' specs, not by their types: a controller class of its
    own that declares the LQR's spec runs compiled, with the step-by-step edges."""
    robot = load_robot("magician")
    world = CollisionWorld(robot, get_profile(robot).problem_set("hard").problems[1].scene)
    validator = MotionValidator(world, MotionCheckSettings(check="discrete"))
    reference = MotionValidator(copy.deepcopy(world), validator.settings)

    class MyLqr:
        def __init__(self) -> None:
            self.inner = LqrController(robot.u_max)

        def step(self, q, obs, q_goal, t=0.0):
            return self.inner.step(q, obs, q_goal, t)

        def compiled_spec(self):
            return self.inner.compiled_spec()

    fast = ControllerSteer(MyLqr())
    slow = _step_by_step(ControllerSteer(MyLqr()))
    assert fast.compiled_loop(validator) is not None and fast.fallback_reason is None
    rng = np.random.default_rng(8)
    starts = [q for q in robot.sample_uniform(rng, 60) if not world.in_collision(q)][:8]
    for q0 in starts:
        target = robot.sample_uniform(rng)
        _same_edges(fast.extend(q0, 0.0, target, validator, rng),
                    slow.extend(q0, 0.0, target, reference, rng))
    assert validator.checks == reference.checks > 0
    assert fast.control_steps == slow.control_steps > 0


@needs_numba
def test_each_part_declares_its_compiled_form() -> None:
    """The public specs: the world's constants and pair flags, the validator's settings over
    them, the observation of that world, the filter over the barrier's network and the LQR;
    a subclass that redefines a check, or settings the kernels do not model, get a
    NotCompiled naming the part."""
    from cbfinc.compiled import CbfQpSpec, NotCompiled, SceneClearanceSpec, overridden

    robot = load_robot("panda")
    scene = get_profile(robot).problem_set("hard").problems[0].scene
    world = CollisionWorld(robot, scene)
    spec = world.compiled_spec()
    assert spec.scene and spec.self_pairs and len(spec.constants) == 12
    assert world.compiled_spec() is spec  # made once
    settings = MotionCheckSettings(check="discrete", resolution=0.02, margin=0.01)
    checks = MotionValidator(world, settings).compiled_spec()
    assert (checks.certified, checks.resolution, checks.margin) == (False, 0.02, 0.01)
    assert checks.world is spec and np.array_equal(checks.reach, robot.reach)
    assert MotionValidator(world).compiled_spec().certified
    observed = SignedDistanceObservation(world).compiled_spec()
    assert isinstance(observed, SceneClearanceSpec) and observed.world is world
    learned = _steer("learned", robot, world, None)
    filt = learned.controller.compiled_spec()
    assert isinstance(filt, CbfQpSpec) and filt.barrier.n_dof == robot.n_dof
    assert np.array_equal(filt.nominal.u_max, robot.u_max)

    class Blocking(MotionValidator):
        def segment_valid(self, q0, q1, t0=0.0, t1=None):
            return False

    assert overridden(Blocking(world), MotionValidator) == ["segment_valid"]
    refused = Blocking(world).compiled_spec()
    assert isinstance(refused, NotCompiled) and refused.part == "validator"
    assert "segment_valid" in refused.reason
    steer = ControllerSteer()
    assert steer.compiled_loop(Blocking(world)).part == "validator"
    assert "Blocking redefines segment_valid" in steer.fallback_reason
    # the world's compiled searches switched off (as tests/test_scene_search.py does)
    off = CollisionWorld(robot, scene)
    off._search_constants = off._world_constants = None
    assert off.compiled_spec().part == "world"
    assert steer.compiled_loop(MotionValidator(off)).part == "world"


def test_control_does_not_import_cbf() -> None:
    """The CBF-QP kernel takes the barrier's packed network from the barrier's own
    ``compiled_spec()``: no module of cbfinc.control imports cbfinc.cbf (a layer above)."""
    import ast
    from pathlib import Path

    import cbfinc.control

    for path in Path(cbfinc.control.__file__).parent.glob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            names = ([a.name for a in node.names] if isinstance(node, ast.Import) else
                     [node.module or ""] if isinstance(node, ast.ImportFrom) else [])
            assert not any(n == "cbfinc.cbf" or n.startswith("cbfinc.cbf.") for n in names), \
                (path.name, names)


def test_edge_from_rollout_equals_the_checked_constructor() -> None:
    """The unchecked edge a roll-out builds has the fields the checked constructor gives."""
    from cbfinc.planning.steer import Edge

    rng = np.random.default_rng(4)
    T, n = 31, 7
    args = (rng.normal(size=(T, n)), rng.normal(size=(T - 1, n)), np.arange(T) / 120.0, True,
            False, 0.25, T - 1, False, True, (10, 20, T - 1), rng.normal(size=T - 1),
            rng.normal(size=T - 1))
    fast = Edge._from_rollout(*args)
    checked = Edge(*args)
    inputs = {"states": args[0], "controls": args[1], "times": args[2], "h": args[10],
              "correction": args[11]}
    for name, given in inputs.items():
        a, b = getattr(fast, name), getattr(checked, name)
        assert np.array_equal(a, b) and a.dtype == np.float64 and not a.flags.writeable
        assert not np.shares_memory(a, given)  # a copy: the roll-out reuses no buffer, but
        # the edge must not change if one did
    for name in ("reached", "collided", "online_time", "steps", "stuck", "stalled", "breaks"):
        assert getattr(fast, name) == getattr(checked, name)
        assert type(getattr(fast, name)) is type(getattr(checked, name))

"""The one q̇ = u roll-out (cbfinc.control.rollout): exact zero-order-hold pieces and limits."""

from __future__ import annotations

import numpy as np
import pytest

from cbfinc.control import SimulationSettings, ZohRollout
from cbfinc.errors import InvalidInputError


def test_pieces_are_exact_and_hold_the_command() -> None:
    sim = SimulationSettings()
    q0 = np.array([0.1, -0.2, 0.3])
    rollout = ZohRollout(q0, sim, 10, t0=2.0)
    u1, u2, u3 = np.array([1.0, -0.5, 0.0]), np.array([0.0, 2.0, -1.0]), np.array([3.0, 3.0, 3.0])
    assert rollout.hold(u1) == (0, 4, 4)
    assert rollout.hold(u2) == (4, 4, 4)
    assert rollout.hold(u3) == (8, 2, 2)  # the horizon ends mid control step
    assert rollout.done and rollout.steps == 10
    dt = sim.sim_dt
    q4 = q0 + 4 * dt * u1
    # each piece from its own start, i·dt·u with no accumulated round-off
    expected = np.concatenate([
        q0[None], q0 + (dt * np.arange(1, 5))[:, None] * u1,
        q4 + (dt * np.arange(1, 5))[:, None] * u2,
        (q4 + 4 * dt * u2) + (dt * np.arange(1, 3))[:, None] * u3,
    ])
    np.testing.assert_array_equal(rollout.states, expected)
    np.testing.assert_array_equal(rollout.controls, np.repeat([u1, u2, u3], [4, 4, 2], axis=0))
    np.testing.assert_array_equal(rollout.times, 2.0 + dt * np.arange(11))
    # one control step of q̇ = u lands on q + control_dt·u exactly (4·(1/120) == 1/30 in binary)
    assert np.array_equal(rollout.states[4], q0 + u1 * sim.control_dt)
    np.testing.assert_array_equal(rollout.state, rollout.states[10])
    with pytest.raises(InvalidInputError, match="hold: must not be called past the horizon"):
        rollout.hold(u1)


def test_limits_clip_or_stop() -> None:
    sim = SimulationSettings()
    lower, upper = np.array([-1.0, -1.0]), np.array([1.0, 1.0])
    q0 = np.array([0.98, 0.0])
    u = np.array([1.8, 0.6])  # joint 0 passes its upper limit in the 2nd of 4 sim steps
    clip = ZohRollout(q0, sim, 8, limits=(lower, upper), at_limit="clip")
    assert clip.hold(u) == (0, 4, 4)
    np.testing.assert_array_equal(clip.states[1:5, 0], [0.98 + 1.8 / 120, 1.0, 1.0, 1.0])
    # a saturated joint stays at its stop, the others move on; the same as clipping once per
    # control step (what data collection did before it had sub-steps)
    np.testing.assert_array_equal(clip.state, np.clip(q0 + u * sim.control_dt, lower, upper))
    stop = ZohRollout(q0, sim, 8, limits=(lower, upper), at_limit="stop")
    assert stop.hold(u) == (0, 4, 1)
    assert stop.steps == 1  # the piece keeps only its steps inside the limits
    np.testing.assert_array_equal(stop.state, q0 + sim.sim_dt * u)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"q0": [np.nan, 0.0]}, "q0: must be finite"),
        ({"q0": []}, "q0: must not be empty"),
        ({"max_steps": 0}, "max_steps: must be >= 1"),
        ({"sim": 0.01}, "sim: must be a SimulationSettings"),
        ({"t0": float("inf")}, "t0: must be finite"),
        ({"at_limit": "bounce"}, "at_limit: must be 'clip' or 'stop'"),
        ({"limits": np.ones(2)}, r"limits: must be a \(lower, upper\) pair"),
        ({"limits": (np.ones(2), np.zeros(2))}, "limits: must have lower <= upper"),
        ({"limits": (np.zeros(3), np.ones(3))}, r"limits\[0\]: must have shape \(2,\)"),
    ],
)
def test_rollout_rejects_bad_input(kwargs: dict, match: str) -> None:
    args = {"q0": [0.0, 0.0], "sim": SimulationSettings(), "max_steps": 4}
    args.update(kwargs)
    with pytest.raises(InvalidInputError, match=match):
        ZohRollout(**args)


def test_hold_rejects_bad_commands() -> None:
    rollout = ZohRollout([0.0, 0.0], SimulationSettings(), 8)
    with pytest.raises(InvalidInputError, match=r"u: must have shape \(2,\)"):
        rollout.hold([1.0])
    with pytest.raises(InvalidInputError, match="u: must be finite"):
        rollout.hold([np.inf, 0.0])
    assert rollout.steps == 0


def test_checked_inputs_roll_out_as_the_checked_constructor() -> None:
    """The steer's unchecked constructor builds the same roll-out as ``__init__`` with
    ``at_limit="stop"``: same buffers after the same pieces, the limit stop included."""
    sim = SimulationSettings()
    q0 = np.array([0.1, -0.2, 0.3])
    lower, upper = np.full(3, -0.5), np.full(3, 0.5)
    a = ZohRollout(q0, sim, 12, t0=0.25, limits=(lower, upper), at_limit="stop")
    b = ZohRollout._checked_inputs(q0, sim, 12, 0.25, lower, upper)
    for u in ([1.0, 0.5, -0.5], [12.0, 0.0, 0.0]):
        assert a.hold(np.array(u)) == b.hold(np.array(u))
    assert a.steps == b.steps < 8  # the limit stopped both
    k = a.steps
    np.testing.assert_array_equal(a.states[: k + 1], b.states[: k + 1])
    np.testing.assert_array_equal(a.controls[:k], b.controls[:k])
    np.testing.assert_array_equal(a.times, b.times)

"""What every controller returns, the interface a planner rolls out, and the nominal interface.

A planner's steer function only needs ``step(q, obs, q_goal, t)``; the nominal LQR and the
CBF-QP filter both implement it, so the same rollout code can run either (the paper's RRT
baseline steers with LQR, CBF-INC-RRT with the CBF-QP controller). The CBF controllers correct
or veto the command of any :class:`Nominal`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Protocol, runtime_checkable

import numpy as np


@dataclass(frozen=True)
class ControlStep:
    """One control decision.

    Attributes:
        u: (n,) command applied [rad/s], inside the box |u_i| <= u_max_i.
        u_nominal: (n,) nominal (reference) command before filtering [rad/s].
        h: barrier value at the state (h < 0 safe; nan when no barrier was evaluated).
        slack: relaxation r >= 0 of the CBF constraint (0 when it could be met exactly).
        active: True when the safety filter changed the command (u != u_nominal).
        timings: wall-clock time spent per stage [s]; keys 'barrier', 'nominal', 'qp'.
    """

    u: np.ndarray
    u_nominal: np.ndarray
    h: float
    slack: float
    active: bool
    timings: dict[str, float] = field(default_factory=dict)


_new_object = object.__new__
_set_attribute = object.__setattr__


def control_step(u: np.ndarray, u_nominal: np.ndarray, h: float, slack: float, active: bool,
                 timings: dict[str, float]) -> ControlStep:
    """``ControlStep(...)`` for the roll-out's inner loop, in ~0.5 µs instead of ~2 µs: the
    frozen dataclass's ``__init__`` sets its fields one ``object.__setattr__`` at a time; this
    sets the instance dictionary at once (as ``geometry.clearance._clearance``)."""
    c = _new_object(ControlStep)
    _set_attribute(c, "__dict__", {"u": u, "u_nominal": u_nominal, "h": h, "slack": slack,
                                   "active": active, "timings": timings})
    return c


@runtime_checkable
class Controller(Protocol):
    """Anything that maps (state, observation, goal, time) to a :class:`ControlStep`."""

    def step(self, q: np.ndarray, obs: Any, q_goal: np.ndarray, t: float = 0.0) -> ControlStep:
        """Compute the command.

        Args:
            q: (n,) joint angles [rad].
            obs: observation of the environment (format set by the barrier; may be None).
            q_goal: (n,) goal joint angles [rad].
            t: time [s], used only by time-varying barriers.
        """
        ...


@runtime_checkable
class Nominal(Protocol):
    """A reference controller toward a goal, as the CBF controllers consume it.

    Attributes:
        u_max: (n,) joint velocity bounds [rad/s], entries > 0: the box of the CBF-QP, and n.
    """

    @property
    def u_max(self) -> np.ndarray: ...

    def command(self, q: np.ndarray, q_goal: np.ndarray) -> np.ndarray:
        """The (n,) command [rad/s] at (n,) joint angles ``q`` toward (n,) ``q_goal`` [rad]."""
        ...

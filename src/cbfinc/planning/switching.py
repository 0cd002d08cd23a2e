"""A steer that changes strategy after a number of extensions (the "completeness" variant)."""

from __future__ import annotations

import numpy as np

from cbfinc._checks import count as _count
from cbfinc.geometry.motion import MotionValidator
from cbfinc.planning.steer import Edge, Steer


class SwitchingSteer:
    """Use ``first`` for the first ``switch_after`` extensions, then ``then``.

    CBF-INC-RRT's completeness variant (paper Sec. IV-C) starts with the CBF-QP roll-out and,
    after a set number of explorations, only lets the CBF reject unsafe LQR actions.
    The count is per planning call: make a new steer (or call :meth:`reset`) per problem.
    """

    def __init__(self, first: Steer, then: Steer, switch_after: int) -> None:
        self.first, self.then = first, then
        self.switch_after = _count(switch_after, "switch_after", minimum=0)
        self.calls = 0

    def reset(self) -> None:
        """Start counting extensions from zero again."""
        self.calls = 0

    def extend(self, q_from: np.ndarray, t_from: float, target: np.ndarray,
               validator: MotionValidator, rng: np.random.Generator, is_goal: bool = False
               ) -> Edge:
        steer = self.first if self.calls < self.switch_after else self.then
        self.calls += 1
        return steer.extend(q_from, t_from, target, validator, rng, is_goal)

"""A learned steer with a vanilla fallback: the robustness mechanism of CBF-INC-RRT.

Where the learned roll-out is weak (a goal slot the filter will not enter, a concave pocket it
slides along), every extension from the same tree nodes fails the same way: the filter is
deterministic, so a node whose roll-outs stalled will stall again toward nearby samples.
:class:`FallbackSteer` counts, per tree node, the failed extensions of its primary (learned)
steer; from ``after_failures`` failures on, extensions from that node use the vanilla steer
instead. Independently, each extension uses the vanilla steer with probability
``vanilla_probability``.

Completeness. With ``vanilla_probability = p > 0`` every extension, whatever happened before, is
a vanilla extension with probability ≥ p, drawn from the planner's own random stream. Vanilla
RRT's probabilistic-completeness argument only needs that each extension toward a sample near a
solution path is a vanilla one with a probability bounded away from zero, so it carries over
with its rate scaled by p: the planner is probabilistically complete whenever vanilla RRT is.
Every edge, learned or vanilla, is checked by the same motion validator, so safety does not
depend on which steer grew it. (The paper's own completeness variant, a switch to "reject only"
after a fixed number of extensions, is :class:`cbfinc.planning.switching.SwitchingSteer`.)
"""

from __future__ import annotations

import numpy as np

from cbfinc._checks import count as _count
from cbfinc._checks import real as _real
from cbfinc.errors import InvalidInputError
from cbfinc.geometry.motion import MotionValidator
from cbfinc.planning.extensions import FAILED_CAUSES, end_cause
from cbfinc.planning.steer import Edge, Steer


class FallbackSteer:
    """``primary`` (the learned roll-out) with ``vanilla`` where it fails.

    Args:
        primary: the learned steer.
        vanilla: the fallback steer (the LQR roll-out or the straight line).
        after_failures: failed primary extensions from one tree node (ended stalled, stuck,
            collided or blocked: :data:`~cbfinc.planning.extensions.FAILED_CAUSES`) after which
            that node extends with ``vanilla``; None: never by count.
        vanilla_probability: probability of a vanilla extension regardless of the counts
            (drawn from the planner's ``rng`` only when > 0, so 0 leaves the random stream, and
            the result, exactly that of ``primary`` alone).
        goal_radius: goal extensions from nodes within this joint-space distance of the goal
            [rad] use ``vanilla`` (None: never); with ``goal_after_failures`` only once that
            many learned goal extensions near the goal have failed. The learned barrier's safe
            set is smaller than the free space (it keeps a margin band), so a goal in a slot or
            a pocket can lie where the filter will not go, while the validated vanilla motion
            can.
        goal_probability: with ``goal_radius``: the probability that a goal extension there
            uses ``vanilla`` (drawn from the planner's ``rng``; 1: always).
        goal_after_failures: failed primary goal extensions within ``goal_radius`` (over the
            whole planning call, from any node) after which goal extensions there use
            ``vanilla``; None: at once. Counted over the call rather than per node because a
            failed roll-out usually keeps some motion, so the next goal extension starts from
            a new node.

    The counts are per planning call: make a new steer (or call :meth:`reset`) per problem.
    Nodes are identified by their exact joint angles (a tree node's state is copied, never
    recomputed, so equal bytes mean the same node).
    """

    def __init__(self, primary: Steer, vanilla: Steer, *, after_failures: int | None = 2,
                 vanilla_probability: float = 0.0, goal_radius: float | None = None,
                 goal_probability: float = 1.0, goal_after_failures: int | None = None) -> None:
        for name, s in (("primary", primary), ("vanilla", vanilla)):
            if not callable(getattr(s, "extend", None)):
                raise InvalidInputError(f"{name}: must have an extend() method, got "
                                        f"{type(s).__name__}")
        self.primary, self.vanilla = primary, vanilla
        self.after_failures = (None if after_failures is None
                               else _count(after_failures, "after_failures"))
        p = _real(vanilla_probability, "vanilla_probability")
        if not 0.0 <= p <= 1.0:
            raise InvalidInputError(f"vanilla_probability: must be in [0, 1], got {p}")
        self.vanilla_probability = p
        if goal_radius is not None and _real(goal_radius, "goal_radius") < 0:
            raise InvalidInputError(f"goal_radius: must be None or >= 0 rad, got {goal_radius}")
        self.goal_radius = None if goal_radius is None else float(goal_radius)
        gp = _real(goal_probability, "goal_probability")
        if not 0.0 <= gp <= 1.0:
            raise InvalidInputError(f"goal_probability: must be in [0, 1], got {gp}")
        self.goal_probability = gp
        self.goal_after_failures = (None if goal_after_failures is None
                                    else _count(goal_after_failures, "goal_after_failures"))
        self._goal_failures = 0
        self._failures: dict[bytes, int] = {}
        #: extensions made by each steer in this planning call (for reports)
        self.calls = {"primary": 0, "vanilla": 0}

    def __repr__(self) -> str:
        return (f"FallbackSteer({self.primary!r}, {self.vanilla!r}, after_failures="
                f"{self.after_failures}, vanilla_probability={self.vanilla_probability}, "
                f"goal_radius={self.goal_radius})")

    def reset(self) -> None:
        """Forget the failure counts (a new planning problem)."""
        self._failures.clear()
        self._goal_failures = 0
        self.calls = {"primary": 0, "vanilla": 0}

    def extend(self, q_from: np.ndarray, t_from: float, target: np.ndarray,
               validator: MotionValidator, rng: np.random.Generator, is_goal: bool = False
               ) -> Edge:
        """One extension with the primary steer, or the vanilla one (see the class)."""
        key = np.asarray(q_from, dtype=np.float64).tobytes()
        fails = self._failures.get(key, 0)
        use_vanilla = self.after_failures is not None and fails >= self.after_failures
        near_goal = (is_goal and self.goal_radius is not None
                     and float(np.linalg.norm(np.asarray(target) - q_from)) <= self.goal_radius)
        if (near_goal and self._goal_failures >= (self.goal_after_failures or 0)
                and (self.goal_probability >= 1.0 or rng.random() < self.goal_probability)):
            use_vanilla = True
        if self.vanilla_probability > 0.0 and rng.random() < self.vanilla_probability:
            use_vanilla = True
        if use_vanilla:
            self.calls["vanilla"] += 1
            return self.vanilla.extend(q_from, t_from, target, validator, rng, is_goal)
        self.calls["primary"] += 1
        edge = self.primary.extend(q_from, t_from, target, validator, rng, is_goal)
        if end_cause(edge) in FAILED_CAUSES:
            self._failures[key] = fails + 1
            if near_goal:
                self._goal_failures += 1
        return edge


class LineFirstSteer:
    """Try the straight line first; roll the learned controller out only where it is blocked.

    The paper's motivation for a learned steer is that vanilla RRT discards a whole edge when
    any part of it collides, "even though a slight detour may save the edge". This steer takes
    that literally: each extension is first the vanilla straight-line extension
    (:class:`~cbfinc.planning.StraightLineSteer`, kept whole or not at all, one motion check);
    only when that segment is blocked does the ``rescue`` steer (the CBF-INC roll-out) try to
    detour toward the same target. In open space and through slots the straight line reaches
    farther for less; near obstacles the filter saves extensions the line would lose.

    Completeness: every extension whose straight segment is valid is exactly vanilla RRT's, so
    the tree never loses an extension the straight-line RRT would have made from the same node
    toward the same sample; the rescue only adds edges. Every edge, line or roll-out, is checked
    by the same motion validator.

    Args:
        line: the straight-line steer (its range is vanilla RRT's).
        rescue: the steer used where the line is blocked.
    """

    def __init__(self, line: Steer, rescue: Steer) -> None:
        for name, s in (("line", line), ("rescue", rescue)):
            if not callable(getattr(s, "extend", None)):
                raise InvalidInputError(f"{name}: must have an extend() method, got "
                                        f"{type(s).__name__}")
        self.line, self.rescue = line, rescue
        #: extensions made by each steer in this planning call (for reports)
        self.calls = {"line": 0, "rescue": 0}

    def __repr__(self) -> str:
        return f"LineFirstSteer({self.line!r}, {self.rescue!r})"

    def reset(self) -> None:
        """Zero the call counts (a new planning problem)."""
        self.calls = {"line": 0, "rescue": 0}

    def extend(self, q_from: np.ndarray, t_from: float, target: np.ndarray,
               validator: MotionValidator, rng: np.random.Generator, is_goal: bool = False
               ) -> Edge:
        """The straight-line edge, or where it is blocked the rescue's (see the class)."""
        self.calls["line"] += 1
        edge = self.line.extend(q_from, t_from, target, validator, rng, is_goal)
        if edge.moved or not edge.collided:
            return edge
        self.calls["rescue"] += 1
        return self.rescue.extend(q_from, t_from, target, validator, rng, is_goal)

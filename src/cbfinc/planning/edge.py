"""The edge: the motion a steer grows from a tree node (states, controls, times, why it ended).

Every steer returns an :class:`Edge`; the tree planners insert its states as nodes (at its
``breaks``), the post-processing and the viewer read its controls, times and the controller's
barrier read-out. Times are absolute scene times [s].
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cbfinc.errors import InvalidInputError


@dataclass(frozen=True, eq=False)
class Edge:
    """The motion a steer produced from a tree node.

    Attributes:
        states: (T, n) joint angles [rad]; ``states[0]`` is the start node. T == 1 means no
            motion was kept (the first step already failed, or the target was the start).
        controls: (T − 1, n) joint velocities [rad/s], one per *simulation step*: ``controls[k]``
            is the command held from ``states[k]`` to ``states[k + 1]`` (with the zero-order
            hold it repeats for the ``substeps`` sim steps of one control step). For a
            straight-line edge, the constant velocity of the segment.
        times: (T,) absolute scene times of the states [s], non-decreasing.
        reached: the last state is within the steer's tolerance of the target.
        collided: the motion was cut by a collision (or a joint limit): the last state is the
            last safe one (for a straight-line edge: the start, as OMPL keeps no partial edge).
        online_time: seconds spent in observation and controller calls [s] (the paper's
            "online time"; 0 for a straight line).
        steps: simulation steps integrated and kept (T − 1 for a roll-out; 0 for a straight
            line, which is not simulated).
        stuck: the roll-out ended because it stopped moving (see :class:`ControllerSteer`).
        stalled: the roll-out ended because it kept moving without getting closer to the
            target (the stall test of :class:`ControllerSteer`, off by default).
        breaks: indices into ``states`` where segments end, increasing, the last one T − 1
            (empty when T == 1). A planner may put a tree node at each of them.
        h: (T − 1,) the controller's barrier value of the control step that chose
            ``controls[k]`` (nan where none was evaluated), or None (a steer without a
            controller). For the viewer's read-out; no planning decision uses it.
        correction: (T − 1,) |u − u_nom| [rad/s] of that control step (the safety filter's
            change of the nominal command; nan where h is nan: no filter), or None.
    """

    states: np.ndarray
    controls: np.ndarray
    times: np.ndarray
    reached: bool
    collided: bool
    online_time: float = 0.0
    steps: int = 0
    stuck: bool = False
    stalled: bool = False
    breaks: tuple[int, ...] | None = None
    h: np.ndarray | None = None
    correction: np.ndarray | None = None

    def __post_init__(self) -> None:
        states = np.asarray(self.states, dtype=np.float64)
        times = np.asarray(self.times, dtype=np.float64)
        if states.ndim != 2 or len(states) < 1:
            raise InvalidInputError(f"Edge.states: must be (T, n) with T >= 1, got {states.shape}")
        T, n = states.shape
        controls = np.asarray(self.controls, dtype=np.float64)
        if times.shape != (T,):
            raise InvalidInputError(f"Edge.times: must have shape ({T},), got {times.shape}")
        if controls.shape != (T - 1, n):
            raise InvalidInputError(
                f"Edge.controls: must have shape ({T - 1}, {n}), got {controls.shape}"
            )
        breaks = self.breaks
        if breaks is None:
            breaks = (T - 1,) if T > 1 else ()
        breaks = tuple(int(b) for b in breaks)
        if T > 1 and (
            not breaks or breaks[-1] != T - 1 or breaks[0] < 1
            or any(b >= c for b, c in zip(breaks, breaks[1:], strict=False))
        ):
            raise InvalidInputError(
                f"Edge.breaks: must increase from >= 1 to T − 1 = {T - 1}, got {breaks}"
            )
        if T == 1 and breaks:
            raise InvalidInputError(f"Edge.breaks: must be empty when T == 1, got {breaks}")
        for name in ("h", "correction"):
            value = getattr(self, name)
            if value is not None:
                value = np.asarray(value, dtype=np.float64)
                if value.shape != (T - 1,):
                    raise InvalidInputError(
                        f"Edge.{name}: must have shape ({T - 1},), got {value.shape}")
                value.flags.writeable = False
                object.__setattr__(self, name, value)
        for name, arr in (("states", states), ("controls", controls), ("times", times)):
            arr = arr.copy() if arr.flags.writeable else arr
            arr.flags.writeable = False
            object.__setattr__(self, name, arr)
        object.__setattr__(self, "breaks", breaks)
        object.__setattr__(self, "reached", bool(self.reached))
        object.__setattr__(self, "collided", bool(self.collided))
        object.__setattr__(self, "stuck", bool(self.stuck))
        object.__setattr__(self, "stalled", bool(self.stalled))
        object.__setattr__(self, "online_time", float(self.online_time))
        object.__setattr__(self, "steps", int(self.steps))

    @classmethod
    def _from_rollout(cls, states: np.ndarray, controls: np.ndarray, times: np.ndarray,
                      reached: bool, collided: bool, online_time: float, steps: int,
                      stuck: bool, stalled: bool, breaks: tuple[int, ...], h: np.ndarray,
                      correction: np.ndarray) -> Edge:
        """The edge of a roll-out, built by :class:`ControllerSteer` from its own buffers,
        whose shapes and breaks are right by construction: the fields are set as
        ``__post_init__`` would set them (read-only float64 copies, plain types) without its
        checks, which cost more than the rest of a short extension's bookkeeping."""
        edge = object.__new__(cls)
        for name, value in (("states", states), ("controls", controls), ("times", times),
                            ("h", h), ("correction", correction)):
            arr = np.array(value, dtype=np.float64)  # a copy
            arr.flags.writeable = False
            object.__setattr__(edge, name, arr)
        for name, plain in (("reached", bool(reached)), ("collided", bool(collided)),
                            ("online_time", float(online_time)), ("steps", int(steps)),
                            ("stuck", bool(stuck)), ("stalled", bool(stalled)),
                            ("breaks", breaks)):
            object.__setattr__(edge, name, plain)
        return edge

    @property
    def moved(self) -> bool:
        """Whether the edge kept any motion (T > 1)."""
        return len(self.states) > 1

    @property
    def end(self) -> np.ndarray:
        """(n,) last state [rad]."""
        return self.states[-1]

    @property
    def end_time(self) -> float:
        """Time of the last state [s]."""
        return float(self.times[-1])

    @classmethod
    def stay(cls, q: np.ndarray, t: float, *, collided: bool, reached: bool = False,
             online_time: float = 0.0) -> Edge:
        """An edge that kept no motion: only the start state ``q`` (n,) at time ``t`` [s]."""
        q = np.asarray(q, dtype=np.float64)
        return cls(q[None, :], np.zeros((0, len(q))), np.array([t]), reached, collided,
                   online_time)

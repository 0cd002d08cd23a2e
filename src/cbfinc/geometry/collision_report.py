"""Reports about a configuration or a path: why a state collides, and a path's clearance.

* :func:`describe_collision` - one phrase naming the link and the obstacle (or the two links)
  that make a configuration unsafe, for error messages.
* :func:`path_clearance` - the scene clearance of a time-stamped polyline: its minimum over the
  given states, and a certified lower bound on its minimum over the whole continuous path.

The lower bound uses the certified motion check's sweep bound (see
:mod:`cbfinc.geometry.motion`): along a straight joint-space segment from q0 to q1 (times t0 to
t1) no point of the arm moves more than L = Σ_i reach_i·|Δq_i| and no box more than
v_max·|t1 − t0|, so the clearance at fraction s is at least max(d0 − s·L, d1 − (1 − s)·L),
whose minimum over s ∈ [0, 1] is (d0 + d1 − L) / 2. Segments whose bound is more than ``tol``
below the smallest clearance seen so far are split in half and bounded again, so the returned
bound is within ``tol`` of the true minimum (up to the distance query's own 1e-6 m precision).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cbfinc._checks import positive as _positive
from cbfinc.errors import InvalidInputError
from cbfinc.geometry.world import FLOOR, CollisionWorld


def describe_collision(world: CollisionWorld, q: np.ndarray, t: float = 0.0,
                       margin: float = 0.0) -> str | None:
    """Why (n,) ``q`` is not safe at ``margin`` [m] at time ``t`` [s], or None when it is.

    Returns a phrase such as ``"distance -0.030 m between link panda_link5 and box 2"`` or
    ``"self-collision between links panda_link2 and panda_link6, distance -0.004 m"``.
    """
    scene = world.scene
    if len(scene) or scene.floor:
        c = world.clearance(q, t, gradient=False)
        if c.distance < margin:
            what = ("the floor" if c.obstacle == FLOOR
                    else f"{scene.obstacles[c.obstacle].kind} {c.obstacle}")
            extra = f", below the margin {margin:g} m" if margin > 0 else ""
            return f"distance {c.distance:.3f} m between link {c.link} and {what}{extra}"
    s = world.self_clearance(q, gradient=False)
    if s is not None and world.in_self_collision(q):
        other = world.robot.bodies[s.obstacle].link
        return f"self-collision between links {s.link} and {other}, distance {s.distance:.3f} m"
    return None


@dataclass(frozen=True)
class PathClearance:
    """Scene clearance of a path (boxes and floor; self-distance is not included).

    Attributes:
        at_states: minimum of the scene distance over the given states [m].
        lower_bound: certified lower bound on the minimum over the continuous path (linear
            interpolation between the states, in q and t) [m]; the true minimum lies in
            [lower_bound, lower_bound + tol].
        evaluations: distance queries made (states plus the split points).
        state_distances: (T,) the scene distance at each given state [m] (at_states is their
            minimum; kept so that a caller needs no second query per state).
    """

    at_states: float
    lower_bound: float
    evaluations: int
    state_distances: np.ndarray | None = None


def path_clearance(world: CollisionWorld, states: np.ndarray, times: np.ndarray | None = None,
                   tol: float = 1e-4) -> PathClearance:
    """The clearance of the polyline (T, n) ``states`` at (T,) ``times`` [s] (None: all 0).

    Args:
        world: the robot and its scene.
        states: (T, n) joint angles [rad], T >= 1.
        times: (T,) scene times [s] of the states; None for a static check at t = 0.
        tol: how far below the true minimum the bound may lie [m], > 0.

    Returns:
        The :class:`PathClearance`.
    """
    tol = _positive(tol, "tol")
    states = np.asarray(states, dtype=float)
    if states.ndim != 2 or len(states) < 1 or states.shape[1] != world.robot.n_dof:
        raise InvalidInputError(
            f"states: must have shape (T, {world.robot.n_dof}) with T >= 1, got {states.shape}"
        )
    times = np.zeros(len(states)) if times is None else np.asarray(times, dtype=float)
    if times.shape != (len(states),):
        raise InvalidInputError(f"times: must have shape ({len(states)},), got {times.shape}")
    reach = world.robot.reach
    v_max = float(world.scene.max_speed) if len(world.scene) else 0.0
    d = [world.distance(q, float(t)) for q, t in zip(states, times, strict=True)]
    at_states = float(min(d))
    best = at_states  # the smallest clearance found so far: an upper bound on the minimum
    bound = at_states
    evaluations = len(d)
    # depth-first over segments; each entry: (q0, t0, d0, q1, t1, d1)
    stack = [(states[k], times[k], d[k], states[k + 1], times[k + 1], d[k + 1])
             for k in range(len(states) - 1)]
    stack.reverse()  # process the path in order (only the evaluation count depends on it)
    while stack:
        q0, t0, d0, q1, t1, d1 = stack.pop()
        sweep = float(reach @ np.abs(q1 - q0)) + v_max * abs(t1 - t0)
        lb = min(d0, d1, 0.5 * (d0 + d1 - sweep))
        # accepted bounds stay within tol of the final best, since best only decreases
        if lb >= best - tol:
            bound = min(bound, lb)
            continue
        qm, tm = 0.5 * (q0 + q1), 0.5 * (t0 + t1)
        dm = world.distance(qm, float(tm))
        evaluations += 1
        best = min(best, dm)
        stack.append((qm, tm, dm, q1, t1, d1))
        stack.append((q0, t0, d0, qm, tm, dm))
    return PathClearance(at_states=at_states, lower_bound=float(min(bound, best)),
                         evaluations=evaluations, state_distances=np.array(d, dtype=float))

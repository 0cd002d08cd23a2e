"""Typed results of distance queries: the closest pair of one configuration, or of a batch."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cbfinc.compiled.specs import FLOOR as FLOOR  # Clearance.obstacle of the floor (re-exported)


@dataclass(frozen=True)
class Clearance:
    """The closest pair between the robot and the scene (or between two robot bodies).

    Attributes:
        distance: signed distance [m]; negative when penetrating.
        body: index of the robot body (into ``robot.bodies``) holding the witness ``p_robot``.
        link: that body's link name.
        obstacle: box index in the scene, :data:`FLOOR` for the floor; for a self pair, the
            index of the other robot body.
        is_self: True for a robot-robot pair.
        p_robot: (3,) witness point on the robot body, world frame [m].
        p_other: (3,) witness point on the obstacle (or the other body), world frame [m].
        normal: (3,) unit vector along which moving the robot point increases the distance;
            ``p_robot − p_other = distance · normal`` (so it points from ``p_other`` to
            ``p_robot`` when separated, and the other way when penetrating).
        grad_q: (n,) gradient of ``distance`` with respect to q [m/rad]: nᵀ J(p_robot), minus
            nᵀ J(p_other) for a self pair; None when not requested.
    """

    distance: float
    body: int
    link: str
    obstacle: int
    is_self: bool
    p_robot: np.ndarray
    p_other: np.ndarray
    normal: np.ndarray
    grad_q: np.ndarray | None


_new_object = object.__new__
_set_attribute = object.__setattr__


def _clearance(distance: float, body: int, link: str, obstacle: int, is_self: bool,
               p_robot: np.ndarray, p_other: np.ndarray, normal: np.ndarray,
               grad_q: np.ndarray | None) -> Clearance:
    """``Clearance(...)`` for the hot paths, in ~0.6 µs instead of ~2 µs: a frozen dataclass's
    generated ``__init__`` sets its nine fields one ``object.__setattr__`` at a time; this sets
    the instance dictionary at once. The result is an ordinary (still frozen) instance."""
    c = _new_object(Clearance)
    _set_attribute(c, "__dict__", {
        "distance": distance, "body": body, "link": link, "obstacle": obstacle,
        "is_self": is_self, "p_robot": p_robot, "p_other": p_other, "normal": normal,
        "grad_q": grad_q})
    return c


@dataclass(frozen=True)
class ClearanceBatch:
    """Scene clearances of N configurations (see :meth:`CollisionWorld.clearance_batch`).

    Attributes:
        distance: (N,) signed distances [m].
        grad_q: (N, n) gradients [m/rad].
        body: (N,) robot body index of each witness.
        obstacle: (N,) obstacle index (:data:`FLOOR` for the floor).
    """

    distance: np.ndarray
    grad_q: np.ndarray
    body: np.ndarray
    obstacle: np.ndarray

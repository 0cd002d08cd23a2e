"""Shortcutting of a valid polyline by validated straight segments (step 1 of post-processing).

A shortcut is accepted only by the *same* :class:`~cbfinc.geometry.motion.MotionValidator` that
checked the planner's edges; a discrete validator is backed by the dense re-check (it could miss
a thin obstacle between its checked states). See :mod:`cbfinc.planning.postprocess`.
"""

from __future__ import annotations

import math

import numpy as np

from cbfinc._checks import rng as check_rng
from cbfinc.geometry.motion import MotionValidator, dense_recheck

#: Step of the dense re-check that backs a discrete validator [rad] (that of
#: :func:`~cbfinc.geometry.motion.dense_recheck`).
DENSE_STEP = 0.005

#: Spacing of the collision probes that reject a blocked shortcut before the validator [rad].
PROBE_STEP = 0.1


def _probe_blocked(validator: MotionValidator, a: np.ndarray, b: np.ndarray) -> bool:
    """Whether a state every ``PROBE_STEP`` rad along a → b (bisection order) is in collision.

    Sound for both validators (a state in collision fails the certified walk and the discrete
    check alike), so the verdicts are the same with or without it; but a shortcut through an
    obstacle is refused after a few cheap collision tests, where the certified walk would
    approach the obstacle in ever shorter steps (most random shortcuts are blocked).
    """
    from cbfinc.compiled.piece_kernels import bisection_order

    n = math.ceil(float(np.linalg.norm(b - a)) / PROBE_STEP)
    if n < 2:
        return False
    world, margin = validator.world, validator.settings.margin
    for s in bisection_order(n):
        validator.checks += 1
        if world.in_collision(a + s * (b - a), margin=margin):
            return True
    return False


def _segment_ok(validator: MotionValidator, a: np.ndarray, b: np.ndarray) -> bool:
    """Whether the straight segment a → b (n,) is free under ``validator``.

    The certified check cannot miss a collision; the discrete one checks states only every
    ``resolution`` rad, so a shortcut, which a planner never tried, could cut through a thin
    obstacle between them: there the dense re-check must agree too, so that the written
    trajectory always passes it.
    """
    if _probe_blocked(validator, a, b) or not validator.segment_valid(a, b):
        return False
    return (validator.settings.check == "certified"
            or dense_recheck(validator.world, np.stack([a, b]), step=DENSE_STEP))


def _dedupe(states: np.ndarray) -> np.ndarray:
    """Drop consecutive repeated states (zero-length segments have no direction)."""
    keep = np.ones(len(states), dtype=bool)
    keep[1:] = np.any(np.diff(states, axis=0) != 0.0, axis=1)
    return states[keep]


def shortcut(validator: MotionValidator, states: np.ndarray, rng: np.random.Generator,
             attempts: int = 200, greedy: bool = True) -> tuple[np.ndarray, int]:
    """Shorten the valid polyline ``states`` (K, n) [rad] by validated straight shortcuts.

    When the straight segment from the first state to the last is free, that segment is the
    result (one accepted shortcut, ``rng`` untouched). Otherwise the polyline must be valid
    under ``validator`` (it is what a planner returns); the result then is too: every new
    segment was accepted by ``validator.segment_valid`` and joins two points of validated
    segments (with a discrete validator, a new segment must also pass the dense re-check, which
    the discrete check alone could miss). The first and last states are kept exactly.

    Args:
        validator: the motion validator (the one that checked the planner's edges).
        states: (K, n) waypoints [rad], K >= 1.
        rng: the only source of randomness.
        attempts: random shortcut tries.
        greedy: finish with a pass that drops every waypoint whose neighbours see each other.

    Returns:
        ((K', n) waypoints with K' <= K after removing repeats, accepted shortcuts).
    """
    check_rng(rng)
    w = _dedupe(np.asarray(states, dtype=float))
    # the straight line first: where it is free it is the shortest path there is, and one
    # check replaces the random tries (an easy problem's path is often one detour)
    if len(w) >= 3 and _segment_ok(validator, w[0], w[-1]):
        return w[[0, -1]], 1
    accepted = 0
    for _ in range(attempts):
        if len(w) < 3:
            break
        seg = np.linalg.norm(np.diff(w, axis=0), axis=1)
        cum = np.concatenate([[0.0], np.cumsum(seg)])
        a, b = np.sort(rng.uniform(0.0, cum[-1], 2))
        i = min(int(np.searchsorted(cum, a, side="right")) - 1, len(seg) - 1)
        j = min(int(np.searchsorted(cum, b, side="right")) - 1, len(seg) - 1)
        if i == j:
            continue  # both points on one straight segment: nothing to gain
        pa = w[i] + (a - cum[i]) / seg[i] * (w[i + 1] - w[i])
        pb = w[j] + (b - cum[j]) / seg[j] * (w[j + 1] - w[j])
        if not _segment_ok(validator, pa, pb):
            continue
        # keep pa / pb only where they are not (numerically) the segment's own end points
        head = [w[: i + 1]] + ([pa[None, :]] if not np.allclose(pa, w[i], atol=1e-12) else [])
        tail = ([pb[None, :]] if not np.allclose(pb, w[j + 1], atol=1e-12) else []) + [w[j + 1:]]
        w = _dedupe(np.concatenate(head + tail))
        accepted += 1
    if greedy:
        k = 1
        while k < len(w) - 1:
            if _segment_ok(validator, w[k - 1], w[k + 1]):
                w = np.delete(w, k, axis=0)
                accepted += 1
            else:
                k += 1
    return w, accepted

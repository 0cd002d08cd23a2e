"""Time parameterisation of a polyline under joint velocity and acceleration bounds.

Two timings of (K, n) waypoints, both sampled every control step ``dt`` [s] from rest to rest:
toppra (TOPP-RA) on a cubic spline through them (:func:`spline_samples`; toppra is imported
here only, on first use), and each straight segment timed by its time-optimal trapezoid
(:func:`rest_to_rest_samples`, exact along the polyline). :func:`limit_ratio` is the uniform
time stretch the samples need to meet the bounds in finite differences. Used by
:func:`cbfinc.planning.postprocess.postprocess`.
"""

from __future__ import annotations

import math

import numpy as np


def spline_samples(w: np.ndarray, v_max: np.ndarray, a_max: np.ndarray, dt: float,
                    gridpoints_per_waypoint: int) -> np.ndarray | None:
    """toppra on a cubic spline through (K, n) ``w``, sampled every ``dt`` s after stretching
    the duration to whole control steps: the (M, n) samples, or None if toppra fails."""
    import logging  # with toppra (which imports it anyway): not at every plan's start-up

    import toppra
    import toppra.algorithm
    import toppra.constraint

    logging.getLogger("toppra").setLevel(logging.ERROR)  # it logs every solve at INFO
    ss = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(w, axis=0), axis=1))])
    path = toppra.SplineInterpolator(ss, w)
    constraints = [
        toppra.constraint.JointVelocityConstraint(np.column_stack([-v_max, v_max])),
        toppra.constraint.JointAccelerationConstraint(
            np.column_stack([-a_max, a_max]),
            discretization_scheme=toppra.constraint.DiscretizationType.Interpolation),
    ]
    n_grid = max(100, gridpoints_per_waypoint * len(w))
    grid = np.linspace(0.0, ss[-1], n_grid)
    algo = toppra.algorithm.TOPPRA(constraints, path, gridpoints=grid,
                                   parametrizer="ParametrizeConstAccel")
    traj = algo.compute_trajectory(0.0, 0.0)
    if traj is None or not math.isfinite(float(traj.duration)) or traj.duration <= 0:
        return None
    T = float(traj.duration)
    stretch = 1.0
    for _ in range(4):
        steps = max(1, math.ceil(T * stretch / dt - 1e-9))
        # sampling T at steps·dt slows the motion uniformly (by steps·dt / T >= 1): velocities
        # and accelerations only shrink, so the bounds toppra met still hold
        q = np.asarray(traj(np.arange(steps + 1) * (T / steps)), dtype=float)
        q[0], q[-1] = w[0], w[-1]
        # toppra meets the bounds at its grid points; between them (and in finite differences
        # of the samples) a little more can slip through: slow down uniformly until it fits
        ratio = limit_ratio(q, dt, v_max, a_max)
        if ratio <= 1.0:
            return q
        stretch = steps * dt / T * ratio * (1.0 + 1e-6)
    return None


def rest_to_rest_samples(w: np.ndarray, v_max: np.ndarray, a_max: np.ndarray, dt: float,
                          stretch: float = 1.0) -> np.ndarray:
    """Each straight segment of (K, n) ``w`` timed rest to rest (the time-optimal trapezoid of
    the joint that binds), its duration rounded up to whole control steps, sampled every dt.

    For a segment Δq, the path parameter s ∈ [0, 1] has the bounds v_s = min_i v_i/|Δq_i| and
    a_s = min_i a_i/|Δq_i|; the trapezoid (a triangle when v_s is not reached) is the fastest
    rest-to-rest motion along it. Stretching (to whole steps, and by ``stretch`` >= 1) only
    lowers speed and acceleration.
    """
    out = [w[:1]]
    for q0, q1 in zip(w[:-1], w[1:], strict=True):
        d = np.abs(q1 - q0)
        moving = d > 0
        vs = float(np.min(v_max[moving] / d[moving]))
        as_ = float(np.min(a_max[moving] / d[moving]))
        # a triangle when v_s is never reached (v_s² / a_s >= the whole s range), else a trapezoid
        T = 2.0 * math.sqrt(1.0 / as_) if vs * vs / as_ >= 1.0 else 1.0 / vs + vs / as_
        steps = max(1, math.ceil(T * stretch / dt - 1e-9))
        k = T / (steps * dt)  # profile time per real time, <= 1
        t = np.arange(1, steps + 1) * dt * k  # profile times of the samples
        s = _trapezoid(t, vs, as_, T)
        s[-1] = 1.0
        out.append(q0 + s[:, None] * (q1 - q0))
    return np.concatenate(out)


def _trapezoid(t: np.ndarray, vs: float, as_: float, T: float) -> np.ndarray:
    """s(t) ∈ [0, 1] of the rest-to-rest trapezoid of duration T (peak speed min(vs, ...))."""
    v = min(vs, math.sqrt(as_))  # the triangle's peak speed for s = 1 is sqrt(a_s)
    ta = v / as_
    s = np.empty_like(t)
    acc = t <= ta
    dec = t >= T - ta
    cruise = ~acc & ~dec
    s[acc] = 0.5 * as_ * t[acc] ** 2
    s[cruise] = 0.5 * as_ * ta**2 + v * (t[cruise] - ta)
    s[dec] = 1.0 - 0.5 * as_ * (T - t[dec]) ** 2
    return np.clip(s, 0.0, 1.0)


def limit_ratio(q: np.ndarray, dt: float, v_max: np.ndarray, a_max: np.ndarray) -> float:
    """The time stretch the samples (M, n) every dt need to meet the bounds in finite
    differences: max over steps of |Δq|/(dt v), sqrt(|Δv|/(dt a)) (from and to rest)."""
    if len(q) < 2:
        return 0.0
    v = np.diff(q, axis=0) / dt
    vr = float(np.max(np.abs(v) / v_max))
    vel = np.concatenate([np.zeros((1, q.shape[1])), v, np.zeros((1, q.shape[1]))])
    ar = float(np.max(np.abs(np.diff(vel, axis=0)) / dt / a_max))
    return max(vr, math.sqrt(ar))


def refine(w: np.ndarray) -> np.ndarray:
    """(K, n) waypoints with every segment's midpoint inserted: (2K − 1, n)."""
    mid = 0.5 * (w[:-1] + w[1:])
    out = np.empty((2 * len(w) - 1, w.shape[1]))
    out[0::2], out[1::2] = w, mid
    return out

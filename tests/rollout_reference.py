"""The roll-out of ``ControllerSteer.extend`` before it was compiled: the reference of
tests/test_fast_rollout.py (same observation, controller, ZohRollout.hold, path_valid calls and
NumPy event tests as the code of git revision ``robust``)."""

from __future__ import annotations

import math
import time

import numpy as np

from cbfinc.control.rollout import ZohRollout
from cbfinc.planning.steer import Edge, _extension_inputs


def reference_extend(self, q_from, t_from, target, validator, rng=None, is_goal=False):
    """``ControllerSteer.extend`` as it was before the compiled roll-out (git: robust)."""
    robot, q0, goal, t0 = _extension_inputs(validator, q_from, t_from, target)
    controller = self._controller_for(robot)
    observe = self.observe
    n_seg = self.segments_goal if is_goal else self.segments_random
    total = n_seg * self.segment_steps
    window, stuck_tol, tol = self.stuck_window, self.stuck_tol, self.goal_tolerance
    stall_w, stall_ratio = self.stall_window, self.stall_ratio
    coarse = self.coarse_check and validator.settings.check == "certified"

    if float(np.linalg.norm(q0 - goal)) <= tol:
        return Edge.stay(q0, t0, collided=False, reached=True)
    # q̇ = u under zero-order hold; a piece keeps only its steps inside the joint limits
    rollout = ZohRollout(q0, self.sim, total, t0=t0, limits=(robot.lower, robot.upper),
                         at_limit="stop")
    states, controls, times = rollout.states, rollout.controls, rollout.times
    h_steps, corr_steps = np.full(total, np.nan), np.full(total, np.nan)
    if stall_w is not None:
        # distance to the target and path length travelled, per kept state
        dist = np.empty(total + 1)
        arc = np.empty(total + 1)
        dist[0], arc[0] = float(np.linalg.norm(q0 - goal)), 0.0
    online = 0.0
    k = 0
    collided = stuck = stalled = False
    while not rollout.done:
        q, t = states[k], float(times[k])
        c0 = time.perf_counter()
        obs = observe(q, t) if observe is not None else None
        cs = controller.step(q, obs, goal, t)
        c2 = time.perf_counter()
        # online time = the whole observation and controller calls (network, Lie
        # derivative, nominal, QP and their bookkeeping), as the paper defines it
        online += c2 - c0
        _, m, last = rollout.hold(cs.u)
        h_steps[k : k + m] = cs.h
        # a correction only where a safety filter looked at a barrier: a controller without
        # one (LQR, a cloned policy, the bare actor) reports u_nominal = u, not a correction
        corr_steps[k : k + m] = (float(np.linalg.norm(np.asarray(cs.u) - cs.u_nominal))
                                 if math.isfinite(cs.h) else math.nan)
        piece, ptimes = states[k : k + m + 1], times[k : k + m + 1]

        # last safe index in the piece: joint limits first (``last``), then the validator
        if last > 0:
            if coarse and validator.segment_valid(piece[0], piece[last], float(ptimes[0]),
                                                  float(ptimes[last])):
                safe = last
            else:
                safe = validator.path_valid(piece[: last + 1], ptimes[: last + 1])
        else:
            safe = 0
        hit = safe < m

        # the first reached / stuck step among the safe ones ends the roll-out there
        end = safe
        idx = np.arange(k + 1, k + safe + 1)
        if len(idx):
            near = np.linalg.norm(states[idx] - goal, axis=1) <= tol
            old = idx[idx >= window]
            if len(old):
                disp = np.linalg.norm(states[old] - states[old - window], axis=1)
                slow = np.zeros(len(idx), dtype=bool)
                slow[len(idx) - len(old):] = disp < stuck_tol
            else:
                slow = np.zeros(len(idx), dtype=bool)
            stall = np.zeros(len(idx), dtype=bool)
            if stall_w is not None:
                dist[idx] = np.linalg.norm(states[idx] - goal, axis=1)
                arc[idx] = arc[k] + np.cumsum(
                    np.linalg.norm(states[idx] - states[idx - 1], axis=1))
                old = idx[idx >= stall_w]
                if len(old):
                    gain = dist[old - stall_w] - dist[old]
                    moved = arc[old] - arc[old - stall_w]
                    stall[len(idx) - len(old):] = gain < stall_ratio * moved
            event = np.flatnonzero(near | slow | stall)
            if len(event):
                e = int(event[0])
                end = e + 1
                stuck = bool(slow[e] and not near[e])
                stalled = bool(stall[e] and not near[e] and not stuck)
                hit = False
                k += end
                break
        k += end
        if hit:
            collided = True
            break

    T = k + 1
    final = states[k]
    # an edge that never left its start (a vetoed or fully blocked command) adds no node:
    # its states would only fill the tree with copies of q_from
    if T == 1 or float(np.max(np.abs(states[1:T] - q0))) <= stuck_tol:
        return Edge.stay(q0, t0, collided=collided, online_time=online)
    breaks = [s * self.segment_steps for s in range(1, n_seg + 1) if s * self.segment_steps < k]
    breaks.append(k)
    return Edge(
        states=states[:T],
        controls=controls[: T - 1],
        times=times[:T],
        reached=float(np.linalg.norm(final - goal)) <= tol,
        collided=collided,
        online_time=online,
        steps=k,
        stuck=stuck,
        stalled=stalled,
        breaks=tuple(breaks),
        h=h_steps[: T - 1],
        correction=corr_steps[: T - 1],
    )

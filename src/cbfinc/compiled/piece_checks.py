"""The parts of a compiled roll-out's control step that both roll-out loops share.

:func:`~cbfinc.compiled.fused_rollout.rollout_numba` (the state CBF and the LQR) and
:func:`~cbfinc.compiled.cloud_rollout.cloud_rollout_numba` (the point-cloud CBF) differ only in
how they choose the held command; after it, each step checks the held piece with the
validator (:func:`certified_piece` or :func:`discrete_piece`, as
:meth:`MotionValidator.piece_valid <cbfinc.geometry.motion.MotionValidator.piece_valid>`) and
ends with the goal / stuck / stall tests and the run's counters: :func:`held_step`. Written
once here, called by both loops (the operations and their order of the loops' former inline
code: bit-identical results, tests/test_kernel_snapshot.py).
"""

from __future__ import annotations

import math

from cbfinc._numba import numba_enabled

#: :func:`held_step`'s code for "the roll-out goes on" (the loops' own codes are >= 0).
GO_ON = -1

#: Entries of the loops' float results array: online time [s], examined states, states whose
#: scene part the observation proved, control steps decided, the last observed scene distance
#: [m] and the sim step of that observation (-1: none).
ONLINE, CHECKS, CERTIFIED, STEPS, LAST_DISTANCE, LAST_OBSERVED = 0, 1, 2, 3, 4, 5

#: Outcomes of the roll-out loops: the horizon is used up; an event (reached, stuck, stalled:
#: the codes of compiled/rollout_kernels.py, 1-3); a collision (or joint limit) cut the last
#: piece; the control step at k must be run by Python.
DONE, COLLIDED, ASK_PYTHON = 0, 4, 5

if numba_enabled():
    from cbfinc._numba import cached_njit as _jit
    from cbfinc.compiled.certified_kernels import FREE, certified_segment_numba
    from cbfinc.compiled.piece_kernels import examined_states_numba
    from cbfinc.compiled.rollout_kernels import NO_EVENT, first_event_numba, hold_piece_numba
    from cbfinc.compiled.state_kernels import _state_pairs, pair_workspace

    @_jit
    def world_workspace(world):
        """:func:`.state_kernels.pair_workspace` for the loops' ``world`` tuple (the world's
        constants, then ``do_scene``, ``do_self``): room for one state's pair ids."""
        return pair_workspace(world[0], world[2], world[5].shape[0] + world[6].shape[0])

    @_jit
    def certified_piece(states, times, k, last, coarse, known, d0, reach, v_max, contact_tol,
                        margin, chain_i, chain_f, body_joint, body_f, box_f, scene_pid, self_i,
                        self_rsum, geo_i, geo_f, verts, adj):
        """The certified check of the piece ``states[k : k + last + 1]`` (last > 0), as
        ``piece_valid``: the whole piece as one segment (``coarse``), then, where that fails,
        sim step by sim step; ``known``: ``d0`` [m] is the scene distance at ``states[k]``
        (serves the segments that start there). Returns (safe, examined): the last safe sim
        step of the piece and the clearance queries made."""
        examined = 0
        safe = -1
        if coarse:
            verdict, queries = certified_segment_numba(
                states[k], states[k + last], times[k], times[k + last], reach, v_max,
                contact_tol, margin, known, d0, chain_i, chain_f, body_joint, body_f,
                box_f, scene_pid, self_i, self_rsum, geo_i, geo_f, verts, adj)
            examined += queries
            if verdict == FREE:
                safe = last
        if safe < 0:
            safe = last
            for i in range(1, last + 1):
                verdict, queries = certified_segment_numba(
                    states[k + i - 1], states[k + i], times[k + i - 1], times[k + i],
                    reach, v_max, contact_tol, margin, known and i == 1, d0, chain_i,
                    chain_f, body_joint, body_f, box_f, scene_pid, self_i, self_rsum,
                    geo_i, geo_f, verts, adj)
                examined += queries
                if verdict != FREE:
                    safe = i - 1
                    break
        return safe, examined

    @_jit
    def discrete_piece(states, times, k, last, resolution, reach, v_max, scene_free, do_scene,
                       do_self, margin, chain_i, chain_f, body_joint, body_f, box_f, scene_pid,
                       self_i, self_rsum, geo_i, geo_f, verts, adj, work):
        """The discrete check of the piece ``states[k : k + last + 1]`` (last > 0): its
        examined states, each decided by the bounds and GJK (:func:`._state_pairs`), the scene
        part left out where the sweep is <= ``scene_free`` [m] (the observation's certificate;
        -inf: none). ``work``: :func:`.state_kernels.pair_workspace`. Returns (decided, safe,
        examined, proved): decided is False where Python must check the piece (a near tie in
        the examined states, or pairs only coal can decide); proved: the states whose scene
        part the certificate proved."""
        P, C, W, have, pids, R3, A3, v3, bc, grown, F, I = work
        ok, X, tx, step_of, sweep = examined_states_numba(
            states[k:k + last + 1], times[k:k + last + 1], resolution, reach, v_max)
        if not ok:
            return False, 0, 0, 0  # a near tie: the NumPy version decides the states
        M = X.shape[0]
        examined = M
        safe = last
        proved = 0
        for i in range(M):
            skip = sweep[i] <= scene_free
            scene_i = do_scene and not skip
            n_pairs, _, hit = _state_pairs(
                X[i], tx[i], scene_i, do_self, margin, chain_i, chain_f, body_joint,
                body_f, box_f, scene_pid, self_i, self_rsum, geo_i, geo_f, verts, adj,
                P, C, W, have, pids, 0, R3, A3, v3, bc, grown, F, I)
            if skip:
                proved += 1
            if hit:  # a certain collision: the first colliding state
                examined = i + 1
                safe = step_of[i] - 1
                break
            if n_pairs > 0:
                return False, 0, 0, 0  # pairs only coal can decide
        return True, safe, examined, proved

    @_jit
    def held_step(k, u, h, corr_k, filtered, online, known, d0, scene_free, loop, world, work,
                  out):
        """The rest of the control step at sim step ``k`` once its command (n,) ``u`` is
        chosen: the command held (the piece up to the joint limits), the piece checked by the
        validator, then committed (h, and where a filter chose ``u`` (``filtered``) its
        |u − u_nom| ``corr_k``, into the per-step buffers; the counters and ``online`` [s]
        into ``out``) and the goal / stuck / stall tests run. ``known``, ``d0``: the observed
        scene distance at ``states[k]`` (certified check), ``scene_free`` [m]: the sweep up
        to which the observation proves the scene part (discrete check; -inf: none).

        ``loop`` = (states, controls, times, h_steps, corr, dist, arc, total, sub, offsets,
        lower, upper, goal, ev_f, ev_i, certified, coarse, val_f, reach): the roll-out's
        buffers and settings (see :func:`~cbfinc.compiled.fused_rollout.rollout_numba`);
        ``world``: the world's constants and ``do_scene``, ``do_self``; ``work``:
        :func:`.state_kernels.pair_workspace`.

        Returns (k, code): the next sim step and :data:`GO_ON`, an event code or
        :data:`COLLIDED`; or (k, :data:`ASK_PYTHON`), nothing committed: Python runs the step.
        """
        (states, controls, times, h_steps, corr, dist, arc, total, sub, offsets, lower, upper,
         goal, ev_f, ev_i, certified, coarse, val_f, reach) = loop
        (chain_i, chain_f, body_joint, body_f, box_f, scene_pid, self_i, self_rsum, geo_i,
         geo_f, verts, adj, do_scene, do_self) = world
        resolution, v_max, margin, contact_tol = val_f[0], val_f[1], val_f[2], val_f[3]
        m = min(sub, total - k)
        last = hold_piece_numba(states, controls, k, m, u, offsets, lower, upper, 2)
        if last < 0:
            return k, ASK_PYTHON  # a non-finite command: Python raises
        safe = examined = proved = 0
        if last > 0 and certified:
            safe, examined = certified_piece(
                states, times, k, last, coarse, known, d0, reach, v_max, contact_tol, margin,
                chain_i, chain_f, body_joint, body_f, box_f, scene_pid, self_i, self_rsum,
                geo_i, geo_f, verts, adj)
        elif last > 0:
            decided, safe, examined, proved = discrete_piece(
                states, times, k, last, resolution, reach, v_max, scene_free, do_scene,
                do_self, margin, chain_i, chain_f, body_joint, body_f, box_f, scene_pid,
                self_i, self_rsum, geo_i, geo_f, verts, adj, work)
            if not decided:
                return k, ASK_PYTHON  # a near tie, or pairs only coal can decide
        # the step is decided: commit it
        for i in range(m):
            h_steps[k + i] = h
        if filtered:
            for i in range(m):
                corr[k + i] = corr_k
        out[ONLINE] += online
        out[CHECKS] += examined
        out[CERTIFIED] += proved
        out[STEPS] += 1
        end, event = first_event_numba(states, k, safe, goal, ev_f[0], ev_i[0], ev_f[1],
                                       ev_i[1], ev_f[2], dist, arc)
        k += end
        if event != NO_EVENT:
            return k, event
        if safe < m:
            return k, COLLIDED
        return k, GO_ON

    @_jit
    def correction(u, u_nom):
        """|u − u_nom| [rad/s] of two (n,) commands (summed in index order)."""
        s = 0.0
        for i in range(u.shape[0]):
            s += (u[i] - u_nom[i]) * (u[i] - u_nom[i])
        return math.sqrt(s)
else:  # pragma: no cover - exercised with CBFINC_KERNELS=numpy
    certified_piece = discrete_piece = held_step = correction = world_workspace = None

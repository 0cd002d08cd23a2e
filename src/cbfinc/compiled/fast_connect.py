"""RRT-Connect with straight-line extensions, compiled: the whole search loop in one kernel.

The Python search (:mod:`cbfinc.planning.connect` with
:class:`~cbfinc.planning.steer.StraightLineSteer`) spends ~10-50 µs of Python per extension
around a few µs of geometry. Here the trees are arrays (``X`` (2, capacity, n) states,
``parent`` (2, capacity), ``size`` (2,)), the nearest neighbour a linear scan, and every state a
motion examines is decided by :func:`.sphere_check.state_verdict` (the sphere cover, then the
exact GJK). The algorithm is :mod:`cbfinc.planning.connect`'s, step for step:

* the start-goal segment first, when within ``tol`` rad;
* per iteration: a uniform sample in the joint box, the active tree's nearest node, a step of at
  most ``step`` rad toward the sample (kept whole or not at all); then the connect step: from
  the other tree's nearest node toward the new node, up to ``connect_steps`` extensions, and a
  straight join once within ``tol``; then the trees swap roles.

A connection is accepted only after the dense re-check of its path (every edge at the states
of :func:`cbfinc.geometry.motion.dense_recheck`, ``dense_step`` rad apart, in bisection order):
an edge that fails it is removed with its subtree (its nodes marked :data:`DEAD`, skipped by
the nearest-neighbour scan), and the search goes on. So every path returned passes the dense
re-check (when ``dense_step`` is that of the re-check).

A motion from q0 to q1 is checked as :class:`~cbfinc.geometry.motion.MotionValidator`'s discrete
check: the end state first, then the n - 1 inner states q0 + (k/n)(q1 - q0), n =
ceil(|q1 - q0| / resolution), in OMPL's bisection order. A state the compiled check leaves
undecided (within 1 µm of contact) counts as a collision: every kept motion is one the exact
check passes at these states.

Randomness: a SplitMix64 stream (:func:`next_uniform`) seeded by the caller, its state in a
(1,) uint64 array, so a search split into several calls (the caller checks the wall clock
between them) draws the same numbers as one call.

The kernel returns after ``max_iters`` iterations (:data:`RUNNING`), on a connection
(:data:`SOLVED`) or when the exploration budget is spent (:data:`EXHAUSTED`); the caller keeps
enough capacity for ``max_iters`` iterations (:func:`nodes_per_iteration`).
"""

from __future__ import annotations

import numpy as np

from cbfinc._numba import numba_enabled

#: True when the kernels are compiled.
USE_NUMBA = numba_enabled()

#: Status of :func:`rrtc_iterate`.
RUNNING, SOLVED, EXHAUSTED = 0, 1, 2

#: Slots of the int64 ``counters`` array: extensions (steer calls), states checked, states
#: left undecided by the compiled check, the active tree, join attempts, the connection's node
#: in tree A and in tree B, connections whose dense re-check failed.
EXPLORED, CHECKS, UNDECIDED_STATES, ACTIVE, JOINS, NODE_A, NODE_B, DENSE_FAILS = range(8)
N_COUNTERS = 8

#: ``parent`` of a node removed from its tree (its edge failed the dense re-check); -1: a root.
DEAD = -2


def nodes_per_iteration(connect_steps: int) -> int:
    """The most nodes one iteration adds (its extension and its connect step's)."""
    return 1 + int(connect_steps)


def splitmix_uniform_py(state: list[int]) -> float:
    """Pure-Python :func:`next_uniform` (state: a one-element list of an unsigned 64-bit int)."""
    mask = (1 << 64) - 1
    state[0] = (state[0] + 0x9E3779B97F4A7C15) & mask
    z = state[0]
    z = ((z ^ (z >> 30)) * 0xBF58476D1CE4E5B9) & mask
    z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) & mask
    z ^= z >> 31
    return (z >> 11) * (1.0 / 9007199254740992.0)


if USE_NUMBA:

    import math

    from cbfinc._numba import cached_njit as _jit
    from cbfinc.compiled.sphere_check import (
        FREE,
        UNDECIDED,
        bisection_fill,
        scratch_for,
        state_verdict,
    )

    @_jit
    def next_uniform(state):
        """The next number of the SplitMix64 stream in [0, 1) (53 bits); advances ``state``."""
        state[0] += np.uint64(0x9E3779B97F4A7C15)
        z = state[0]
        z = (z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
        z = (z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
        z = z ^ (z >> np.uint64(31))
        return float(z >> np.uint64(11)) * (1.0 / 9007199254740992.0)

    @_jit
    def _line_free(q0, q1, n, end_first, margin, consts, cover_f, cover_start, work, F, I,
                   have, qbuf, order, counters):
        """Whether the states q0 + (k/n)(q1 - q0), k = 1..n, are free (undecided ones count as
        collisions): k = n first (as q1 itself) when ``end_first`` (the discrete validator's
        order), else last (as the dense re-check computes it); the inner ones in bisection
        order. ``order``: 3 n int64 entries at least (else one is allocated). Adds to
        ``counters[CHECKS]`` and ``counters[UNDECIDED_STATES]``."""
        (chain_i, chain_f, body_joint, body_f, box_f, scene_pid, self_i, self_rsum, geo_i,
         geo_f, verts, adj) = consts
        if order.shape[0] < 3 * n:
            order = np.empty(3 * n, dtype=np.int64)
        bisection_fill(n, order)
        for w in range(n):
            j = w - 1 if end_first else w  # the inner states' place in the order
            k = order[j] if 0 <= j < n - 1 else n
            if end_first and k == n:
                for a in range(q0.shape[0]):
                    qbuf[a] = q1[a]
            else:
                s = k / n
                for a in range(q0.shape[0]):
                    qbuf[a] = q0[a] + s * (q1[a] - q0[a])
            counters[CHECKS] += 1
            v = state_verdict(qbuf, 0.0, margin, chain_i, chain_f, body_joint, body_f, box_f,
                              scene_pid, self_i, self_rsum, geo_i, geo_f, verts, adj, cover_f,
                              cover_start, work, F, I, have)
            if v != FREE:
                if v == UNDECIDED:
                    counters[UNDECIDED_STATES] += 1
                return False
        return True

    @_jit
    def _steps(q0, q1, step):
        """n = max(1, ceil(|q1 - q0| / step)): the states a check at ``step`` [rad] examines."""
        d2 = 0.0
        for a in range(q0.shape[0]):
            d2 += (q1[a] - q0[a]) * (q1[a] - q0[a])
        return max(1, int(math.ceil(math.sqrt(d2) / step)))

    @_jit
    def segment_free(q0, q1, resolution, margin, consts, cover_f, cover_start, work, F, I,
                     have, qbuf, order, counters):
        """Whether the straight motion q0 -> q1 passes the discrete check at ``resolution``
        [rad] (:func:`_line_free`, the end state first)."""
        return _line_free(q0, q1, _steps(q0, q1, resolution), True, margin, consts, cover_f,
                          cover_start, work, F, I, have, qbuf, order, counters)

    @_jit
    def _dense_free(q0, q1, dense_step, margin, consts, cover_f, cover_start, work, F, I, have,
                    qbuf, order, counters):
        """Whether the states of the dense re-check of q0 -> q1 (``dense_step`` [rad] apart)
        are free (:func:`_line_free`, the end state last: the search checked it)."""
        return _line_free(q0, q1, _steps(q0, q1, dense_step), False, margin, consts, cover_f,
                          cover_start, work, F, I, have, qbuf, order, counters)

    @_jit
    def _kill(parent, size, t, c):
        """Remove node ``c`` of tree ``t`` and its subtree (children come after parents)."""
        parent[t, c] = DEAD
        for i in range(c + 1, size[t]):
            p = parent[t, i]
            if p >= 0 and parent[t, p] == DEAD:
                parent[t, i] = DEAD

    @_jit
    def _dense_path_ok(X, parent, size, ta, i, tb, j, dense_step, margin, consts, cover_f,
                       cover_start, work, F, I, have, qbuf, order, counters):
        """The dense re-check of the path root(ta) .. i -- j .. root(tb): True if it passes;
        else the first failing tree edge is removed (:func:`_kill`) and False returned."""
        for t, node in ((ta, i), (tb, j)):
            while parent[t, node] >= 0:
                p = parent[t, node]
                if not _dense_free(X[t, p], X[t, node], dense_step, margin, consts, cover_f,
                                   cover_start, work, F, I, have, qbuf, order, counters):
                    _kill(parent, size, t, node)
                    return False
                node = p
        return _dense_free(X[ta, i], X[tb, j], dense_step, margin, consts, cover_f,
                           cover_start, work, F, I, have, qbuf, order, counters)

    @_jit
    def _nearest(X, parent, t, size, q):
        """The live node of tree ``t`` nearest ``q`` (squared Euclidean; the first of ties)."""
        best, at = np.inf, 0
        for i in range(size):
            if parent[t, i] == DEAD:
                continue
            d2 = 0.0
            for a in range(q.shape[0]):
                e = X[t, i, a] - q[a]
                d2 += e * e
            if d2 < best:
                best, at = d2, i
        return at

    @_jit
    def _distance(X, t, i, q):
        d2 = 0.0
        for a in range(q.shape[0]):
            e = X[t, i, a] - q[a]
            d2 += e * e
        return math.sqrt(d2)

    @_jit
    def _extend(X, parent, size, t, near, target, lower, upper, step, resolution, margin,
                consts, cover_f, cover_start, work, F, I, have, qbuf, q1, order, counters):
        """One straight-line extension of tree ``t`` from node ``near`` toward ``target``
        (one exploration): the new node, or -1 (no motion, or blocked)."""
        counters[EXPLORED] += 1
        n = target.shape[0]
        dist = _distance(X, t, near, target)
        if dist == 0.0:
            return -1
        if dist <= step:
            for a in range(n):
                q1[a] = target[a]
        else:
            f = step / dist
            for a in range(n):
                q1[a] = X[t, near, a] + (target[a] - X[t, near, a]) * f
        for a in range(n):
            if q1[a] < lower[a] or q1[a] > upper[a]:
                return -1
        if not segment_free(X[t, near], q1, resolution, margin, consts, cover_f, cover_start,
                            work, F, I, have, qbuf, order, counters):
            return -1
        i = size[t]
        for a in range(n):
            X[t, i, a] = q1[a]
        parent[t, i] = near
        size[t] = i + 1
        return i

    @_jit
    def _join(X, ta, i, tb, j, resolution, margin, consts, cover_f, cover_start, work, F, I,
              have, qbuf, order, counters):
        """Whether the straight segment from node i of ``ta`` to node j of ``tb`` is free."""
        counters[JOINS] += 1
        same = True
        for a in range(X.shape[2]):
            if X[ta, i, a] != X[tb, j, a]:
                same = False
        if same:
            return True
        return segment_free(X[ta, i], X[tb, j], resolution, margin, consts, cover_f,
                            cover_start, work, F, I, have, qbuf, order, counters)

    @_jit
    def rrtc_iterate(X, parent, size, rng, lower, upper, step, tol, connect_steps,
                     max_explored, max_iters, resolution, dense_step, margin, consts, cover_f,
                     cover_start, counters):
        """Up to ``max_iters`` RRT-Connect iterations (see the module docstring) on the trees
        ``X``, ``parent``, ``size`` (tree 0 from the start, tree 1 from the goal; each holds
        its root); the status (:data:`RUNNING`, :data:`SOLVED`, :data:`EXHAUSTED`). On
        :data:`SOLVED`, ``counters[NODE_A]`` and ``counters[NODE_B]`` are the joined nodes;
        ``dense_step`` [rad] > 0: the connection's dense re-check (0: none).
        Call with ``counters[EXPLORED] == 0`` first: the start-goal segment is tried then."""
        n = X.shape[2]
        work, F, I, have = scratch_for(consts[0], consts[2], cover_f)
        qbuf, q1, target, q_new = np.empty(n), np.empty(n), np.empty(n), np.empty(n)
        longest = max(step, tol) * 1.000001
        order = np.empty(3 * (int(math.ceil(longest / resolution)) + 2), dtype=np.int64)
        fine = np.empty(3 * (int(math.ceil(longest / max(dense_step, resolution * 1e-3))) + 2),
                        dtype=np.int64)
        # the start-goal segment, on the first call only
        if (counters[EXPLORED] == 0 and counters[JOINS] == 0
                and _distance(X, 0, 0, X[1, 0]) <= tol
                and _join(X, 0, 0, 1, 0, resolution, margin, consts, cover_f, cover_start,
                          work, F, I, have, qbuf, order, counters)
                and (dense_step <= 0.0
                     or _dense_path_ok(X, parent, size, 0, 0, 1, 0, dense_step, margin, consts,
                                       cover_f, cover_start, work, F, I, have, qbuf, fine,
                                       counters))):
            counters[NODE_A], counters[NODE_B] = 0, 0
            return SOLVED
        for _ in range(max_iters):
            if counters[EXPLORED] >= max_explored:
                return EXHAUSTED
            ta = counters[ACTIVE]
            tb = 1 - ta
            for a in range(n):
                target[a] = lower[a] + (upper[a] - lower[a]) * next_uniform(rng)
            near = _nearest(X, parent, ta, size[ta], target)
            new = _extend(X, parent, size, ta, near, target, lower, upper, step, resolution,
                          margin, consts, cover_f, cover_start, work, F, I, have, qbuf, q1,
                          order, counters)
            if new >= 0:
                for a in range(n):
                    q_new[a] = X[ta, new, a]
                node = _nearest(X, parent, tb, size[tb], q_new)
                steps = 0
                while True:
                    if _distance(X, tb, node, q_new) <= tol:
                        if not _join(X, ta, new, tb, node, resolution, margin, consts,
                                     cover_f, cover_start, work, F, I, have, qbuf, order,
                                     counters):
                            break
                        if dense_step > 0.0 and not _dense_path_ok(
                                X, parent, size, ta, new, tb, node, dense_step, margin, consts,
                                cover_f, cover_start, work, F, I, have, qbuf, fine, counters):
                            counters[DENSE_FAILS] += 1
                            break
                        if ta == 0:
                            counters[NODE_A], counters[NODE_B] = new, node
                        else:
                            counters[NODE_A], counters[NODE_B] = node, new
                        return SOLVED
                    if steps >= connect_steps or counters[EXPLORED] >= max_explored:
                        break
                    last = _extend(X, parent, size, tb, node, q_new, lower, upper, step,
                                   resolution, margin, consts, cover_f, cover_start, work, F,
                                   I, have, qbuf, q1, order, counters)
                    steps += 1
                    if last < 0:
                        break  # trapped: blocked, no motion kept
                    node = last
            counters[ACTIVE] = tb
        return RUNNING

"""The point-cloud steer (oCBF-INC) in one compiled roll-out loop, as the state steer's.

:mod:`cbfinc.compiled.fused_rollout` runs the state CBF's control steps in one numba loop;
this module is the same loop for the learned point-cloud CBF on the full observation of a
static scene. One control step, as the step-by-step path computes it
(:meth:`FullCloudObservation.observe <cbfinc.geometry.point_cloud.FullCloudObservation.observe>`,
:meth:`PointCloudCbfBarrier.value_and_grad
<cbfinc.cbf.pointcloud_barrier.PointCloudCbfBarrier.value_and_grad>`,
:meth:`CbfQpFilter.step <cbfinc.control.cbf_filter.CbfQpFilter.step>`):

1. the link frames and their LOCAL Jacobians from the compiled forward kinematics
   (:func:`cbfinc.geometry._state_kernels.joint_poses_numba`; per ancestor joint i of link
   frame j: v = R_jᵀ (a_i × (o_j − o_i)), ω = R_jᵀ a_i for a revolute joint, v = R_jᵀ a_i for a
   prismatic one);
2. each link's K nearest cloud points on the grid index built once per scene
   (:mod:`cbfinc.compiled.cloud_index`: the brute-force set), in the link frame, plus the
   floor point (the operations of :func:`cbfinc.compiled.obs_kernels.transform_numba`);
3. the PointNet forward and backward pass (:mod:`cbfinc.compiled.pointnet_kernel`), then
   dh/dq = ∂h/∂q + the pull-back through the link frames
   (:func:`cbfinc.compiled.obs_kernels.pullback_numba` itself);
4. the clipped LQR and the exact CBF-QP (the operations of
   :func:`cbfinc.compiled.cbf_qp_kernel.cbf_qp_step`, on a = dh/dq, b = α h);

then the integration, the motion check (either validator) and the goal / stuck / stall tests
exactly as the state loop runs them, except that no scene distance is observed: the discrete
check has no observation certificate and the certified one none at the piece's start, as on the
step-by-step path. Where the world remembers a scene distance at the step's state (a query
outside the roll-out), where coal must decide a pair, or where a value is not finite, the step
is handed back to Python (:data:`~cbfinc.compiled.fused_rollout.ASK_PYTHON`).

Equality: the kinematics (1e-12 of pinocchio's) and the float32 network's sums (index order
against BLAS's) make h, dh/dq and u equal to the step-by-step ones to round-off, not bit for
bit (tests/test_compiled_cloud.py states the tolerances), and the selected point sets equal
(ties apart). Covered: the full observation (``FullCloudObservation``) of a static scene with
the ``"nearest"`` selection, exact Lie derivative, no velocity term, the float32 model; the
LiDAR (its hits move with the sensors: no static index), moving boxes and the other settings
keep the step-by-step path, and ``ControllerSteer.fallback_reason`` names the part.
"""

from __future__ import annotations

import math

import numpy as np

from cbfinc.compiled import (
    CloudCbfQpSpec,
    LinkCloudSpec,
    NotCompiled,
    ValidatorSpec,
    spec_of,
)
from cbfinc.compiled import fused_rollout as _fused_rollout
from cbfinc.compiled import pointnet_kernel as _pointnet_kernel
from cbfinc.compiled.piece_checks import (
    ASK_PYTHON,
    DONE,
    GO_ON,
)

USE_NUMBA = _fused_rollout.USE_NUMBA

#: Status codes of :func:`cloud_cbf_step`.
OK, NOT_FINITE = 0, 1

#: The neighbour lists' skin [m] and most slots per link
#: (:func:`cbfinc.compiled.cloud_index.nearest_tracked`): a list serves while no sphere of
#: its link has moved this far since it was built. 2 cm: the least selection time along the
#: Panda's roll-outs of hard problem 0 among 0 (no lists), 2, 4, 8 and 15 cm (259, 38, 52, 50
#: and 89 µs per control step for the 7 links, CPU, a loaded 2-core machine; the brute force
#: 233 µs).
SKIN = 0.02
NEAR_CAPACITY = 512


if USE_NUMBA:
    from cbfinc._numba import cached_njit as _jit
    from cbfinc.compiled.cbf_qp_kernel import _relaxed_qp, clipped_lqr
    from cbfinc.compiled.chain_kinematics import _joint_poses, world_axis
    from cbfinc.compiled.cloud_index import nearest_tracked
    from cbfinc.compiled.fused_rollout import _now
    from cbfinc.compiled.obs_kernels import pullback_numba
    from cbfinc.compiled.piece_checks import correction, held_step, world_workspace
    from cbfinc.compiled.pointnet_kernel import pointnet_value_grad

    @_jit
    def link_clouds_numba(q, obs, h_cell, K, floor, scratch):
        """The observation at (n,) q: fills scratch's link rotations R (L, 3, 3), origins o
        (L, 3), LOCAL Jacobians J (L, 6, n), selected slots (L, K) and features (L, M, 6)
        (see the module docstring, steps 1-2)."""
        points, normals, lower, dims, start, order, sphere_c, sphere_r, sphere_start, \
            chain_i, chain_f = obs
        P, R3, t3, A3, R, o, J, centres, best_d, sel, feats = scratch[:11]
        stamp, near, built = scratch[20], scratch[21], scratch[22]
        _joint_poses(q, chain_i[0], chain_i[1], chain_i[2], chain_f[:, :3], chain_f[:, 3:], P,
                     R3, t3, A3)
        L = R.shape[0]
        n = q.shape[0]
        for li in range(L):
            j = li + 1
            for r in range(3):
                for c in range(3):
                    R[li, r, c] = P[j, 3 * c + r]
                o[li, r] = P[j, 9 + r]
            for r in range(6):
                for c in range(n):
                    J[li, r, c] = 0.0
            i = j
            while i > 0:
                ax, ay, az = world_axis(P, chain_f, i)
                col = chain_i[1, i]
                if chain_i[2, i] == 0:  # revolute: v = a × (o_j − o_i), ω = a
                    rx, ry, rz = o[li, 0] - P[i, 9], o[li, 1] - P[i, 10], o[li, 2] - P[i, 11]
                    vx, vy, vz = ay * rz - az * ry, az * rx - ax * rz, ax * ry - ay * rx
                    for r in range(3):
                        J[li, 3 + r, col] = R[li, 0, r] * ax + R[li, 1, r] * ay + R[li, 2, r] * az
                else:  # prismatic: v = a
                    vx, vy, vz = ax, ay, az
                for r in range(3):
                    J[li, r, col] = R[li, 0, r] * vx + R[li, 1, r] * vy + R[li, 2, r] * vz
                i = chain_i[0, i]
            # the link's spheres in the world, as link_distance_numba places them
            for s in range(sphere_start[li], sphere_start[li + 1]):
                for a in range(3):
                    centres[s, a] = (R[li, a, 0] * sphere_c[s, 0] + R[li, a, 1] * sphere_c[s, 1]
                                     + R[li, a, 2] * sphere_c[s, 2] + o[li, a])
            s0, s1 = sphere_start[li], sphere_start[li + 1]
            nearest_tracked(points, lower, h_cell, dims, start, order, centres, sphere_r, s0, s1,
                            K, sel[li], best_d, stamp, near[li], built[s0:s1], SKIN)
            ox, oy, oz = o[li, 0], o[li, 1], o[li, 2]
            for m in range(K):
                p = sel[li, m]
                px, py, pz = points[p, 0] - ox, points[p, 1] - oy, points[p, 2] - oz
                nx, ny, nz = normals[p, 0], normals[p, 1], normals[p, 2]
                for a in range(3):
                    feats[li, m, a] = px * R[li, 0, a] + py * R[li, 1, a] + pz * R[li, 2, a]
                    feats[li, m, 3 + a] = (nx * R[li, 0, a] + ny * R[li, 1, a]
                                           + nz * R[li, 2, a])
            if floor:
                for a in range(3):
                    feats[li, K, a] = -oz * R[li, 2, a]
                    feats[li, K, 3 + a] = R[li, 2, a]

    @_jit
    def cloud_cbf_step(q, goal, obs, h_cell, K, floor, net, gain, u_max, alpha, penalty,
                       scratch, grad, u, u_nom):
        """One learned control step at (n,) q toward (n,) goal: fills ``grad`` (n,) dh/dq,
        ``u`` and ``u_nom`` (n,); returns (status, h): :data:`OK`, or :data:`NOT_FINITE` (h,
        its gradient or the nominal command is not finite: Python raises its error)."""
        n = q.shape[0]
        link_clouds_numba(q, obs, h_cell, K, floor, scratch)
        J, feats = scratch[6], scratch[10]
        dq, dfeat, acts, idx, pre, keep, vec, chosen, lk = scratch[11:20]
        h = pointnet_value_grad(q, feats, net, acts, idx, pre, keep, vec, chosen, lk, dq, dfeat)
        back = pullback_numba(feats, dfeat, J, floor)
        check = h + 0.0
        for i in range(n):
            grad[i] = dq[i] + back[i]
            check += grad[i]
        if not math.isfinite(check):
            return NOT_FINITE, h
        if not math.isfinite(clipped_lqr(q, goal, gain, u_max, u_nom)):
            return NOT_FINITE, h
        # the exact QP, as cbf_qp_step solves it; b = L_f h + α h with L_f h = 0 (static)
        _relaxed_qp(u_nom, grad, 0.0 + alpha * h, u_max, penalty, u)
        return OK, h

    @_jit
    def cloud_rollout_numba(k, total, sub, states, controls, times, h_steps, corr, dist, arc,
                            offsets, lower, upper, goal, ev_f, ev_i, certified, coarse, val_f,
                            reach, world, obs, h_cell, K, floor, net, gain, u_max, alpha,
                            penalty, scratch, out):
        """Control steps from sim step ``k`` until the roll-out ends or Python must step: the
        arguments of :func:`~cbfinc.compiled.fused_rollout.rollout_numba` with the cloud
        observation (``obs``, ``h_cell``, ``K``, ``floor``) and network (``net``) in place of
        the state MLP, and the :class:`CloudRollout` scratch arrays. Returns (k, code)."""
        n = states.shape[1]
        u, u_nom, grad = np.empty(n), np.empty(n), np.empty(n)
        loop = (states, controls, times, h_steps, corr, dist, arc, total, sub, offsets, lower,
                upper, goal, ev_f, ev_i, certified, coarse, val_f, reach)
        work = world_workspace(world)
        while k < total:
            c0 = _now()
            status, h = cloud_cbf_step(states[k], goal, obs, h_cell, K, floor, net, gain,
                                       u_max, alpha, penalty, scratch, grad, u, u_nom)
            if status != OK:
                return k, ASK_PYTHON  # the NumPy path raises its error
            online = _now() - c0
            # no observed scene distance: neither check has a certificate
            k, code = held_step(k, u, h, correction(u, u_nom), True, online, False, 0.0,
                                -math.inf, loop, world, work, out)
            if code != GO_ON:
                return k, code
        return k, DONE
else:  # pragma: no cover - exercised with CBFINC_KERNELS=numpy
    link_clouds_numba = cloud_cbf_step = cloud_rollout_numba = None


def cloud_scratch(obs: LinkCloudSpec, net, n: int) -> tuple:
    """The scratch arrays of :func:`cloud_cbf_step` for observation ``obs`` and network ``net``
    (a :class:`~cbfinc.compiled.PointNetSpec`) of a robot with n joints."""
    L, K = net.n_links, obs.k
    M = K + int(obs.floor)
    J = obs.chain_i.shape[1]
    return (np.empty((J, 12)), np.empty((3, 3)), np.empty(3), np.empty((3, 3)),
            np.empty((L, 3, 3)), np.empty((L, 3)), np.empty((L, 6, n)),
            np.empty((len(obs.sphere_r), 3)), np.empty(K), initial_slots(obs, L),
            np.empty((L, M, 6)), np.empty(n), np.empty((L, M, 6)),
            *_pointnet_kernel.workspace(L * M, L, net.width, len(net.point[3]), net.depth,
                                        len(net.link[3]), net.max_width),
            np.zeros(len(obs.points) + 1, dtype=np.int64),
            np.full((L, NEAR_CAPACITY + 1), -1, dtype=np.int64), np.zeros((len(obs.sphere_r), 3)))


def initial_slots(obs: LinkCloudSpec, n_links: int) -> np.ndarray:
    """(L, K) int64 the selection buffer, every link holding K distinct candidate slots (the
    first query's warm start, :func:`~cbfinc.compiled.cloud_index.nearest_on_grid`)."""
    order = obs.grid.order
    first = np.resize(np.sort(order[:obs.k]), obs.k)  # distinct where C > K (else unused)
    return np.ascontiguousarray(np.tile(first, (n_links, 1)), dtype=np.int64)


def obs_arrays(obs: LinkCloudSpec) -> tuple:
    """The observation's arrays as :func:`link_clouds_numba` takes them."""
    g = obs.grid
    return (obs.points, obs.normals, g.lower, g.dims, g.start, g.order, obs.sphere_c,
            obs.sphere_r, obs.sphere_start, obs.chain_i, obs.chain_f)


class CloudRollout(_fused_rollout.CompiledLoop):
    """The packed constants of :func:`cloud_rollout_numba` for one steer, world and validator;
    built by :meth:`FusedRollout.for_steer
    <cbfinc.compiled.fused_rollout.FusedRollout.for_steer>` for a CBF-QP filter of the
    point-cloud CBF (:class:`~cbfinc.compiled.CloudCbfQpSpec`), with the same :meth:`run`.

    Args:
        validator: the validator (its ``checks`` are added to after a run).
        spec: its :class:`~cbfinc.compiled.ValidatorSpec`.
        control: the filter's spec.
        seen: the observation's :class:`~cbfinc.compiled.LinkCloudSpec`.
    """

    def __init__(self, validator, spec: ValidatorSpec, control: CloudCbfQpSpec,
                 seen: LinkCloudSpec) -> None:
        super().__init__(validator, spec)
        net = control.barrier
        n = net.n_dof
        self._obs_args = (obs_arrays(seen), float(seen.grid.cell), int(seen.k),
                          bool(seen.floor))
        self._net_args = (net.arrays, control.nominal.gain, control.nominal.u_max,
                          float(control.alpha), float(control.penalty),
                          cloud_scratch(seen, net, n))

    @classmethod
    def for_parts(cls, validator, checks: ValidatorSpec, control: CloudCbfQpSpec, observe
                  ) -> CloudRollout | NotCompiled:
        """The loop for the filter ``control`` with the ``observe`` hook, or why there is none:
        the hook must be the observe method of an observation whose compiled form is a
        :class:`~cbfinc.compiled.LinkCloudSpec` with the network's links."""
        source = getattr(observe, "__self__", None)
        if source is None or getattr(source, "observe", None) != observe:
            return NotCompiled("observation", "the point-cloud CBF's compiled roll-out needs "
                                              "the observe method of an observation model")
        seen = spec_of(source, "observation")
        if isinstance(seen, NotCompiled):
            return seen
        if not isinstance(seen, LinkCloudSpec):
            return NotCompiled("observation", f"its compiled form ({type(seen).__name__}) is "
                                              "not the link clouds the point-cloud CBF takes")
        if seen.sphere_start.shape[0] - 1 != control.barrier.n_links:
            return NotCompiled("observation", "it has another number of links than the "
                                              "network")
        if source.robot is not validator.world.robot:
            return NotCompiled("observation", "it observes another robot than the "
                                              "validator's")
        if source.scene is not validator.world.scene:
            return NotCompiled("observation", "it observes another scene than the "
                                              "validator's")
        return cls(validator, checks, control, seen)

    def run(self, k: int, total: int, sub: int, rollout, h_steps: np.ndarray,
            corr: np.ndarray, dist: np.ndarray, arc: np.ndarray, goal: np.ndarray,
            ev_f: np.ndarray, ev_i: np.ndarray, coarse: bool = True
            ) -> tuple[int, int, float, int]:
        """As :meth:`FusedRollout.run <cbfinc.compiled.fused_rollout.FusedRollout.run>`."""
        held = self._start(rollout)
        if self.world.recalled_scene_distance(rollout.states[k], float(rollout.times[k])) \
                is not None:
            # the step-by-step check would use that distance as a certificate: let it
            self.handed_back += 1
            return k, ASK_PYTHON, 0.0, 0
        k_end, code = cloud_rollout_numba(
            k, total, sub, rollout.states, rollout.controls, rollout.times, h_steps, corr,
            dist, arc, held.offsets, held.lower, held.upper, goal, ev_f, ev_i,
            self._certified, bool(coarse), self._val_f, self._reach, self._world_args,
            *self._obs_args, *self._net_args, self._out)
        return self._finish(rollout, k_end, code)


def compiled_rollout(controller, observe, validator):
    """The compiled roll-out loop of a steer's ``controller``, ``observe`` hook and
    ``validator``: a :class:`CloudRollout` for a CBF-QP filter of the point-cloud CBF, else
    :meth:`FusedRollout.for_steer <cbfinc.compiled.fused_rollout.FusedRollout.for_steer>`
    (either may be a :class:`~cbfinc.compiled.NotCompiled` saying why there is none)."""
    if USE_NUMBA:
        control = spec_of(controller, "controller")
        if isinstance(control, CloudCbfQpSpec):
            checks = spec_of(validator, "validator")
            if isinstance(checks, NotCompiled):
                return checks
            return CloudRollout.for_parts(validator, checks, control, observe)
    return _fused_rollout.FusedRollout.for_steer(controller, observe, validator)

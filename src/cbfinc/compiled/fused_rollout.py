"""A roll-out's control steps in one compiled loop: the planner's inner loop without Python.

:meth:`ControllerSteer.extend <cbfinc.planning.steer.ControllerSteer.extend>` runs, per control
step, an observation, a controller, the integration of the held command, the motion check of
its sim steps and the goal / stuck / stall tests. Each is a compiled kernel already, but
between them sit ~15 Python calls (arguments, result objects, returned arrays), which cost
more than the kernels. Here the same kernels run in one ``numba`` loop over the control steps,
for the two steers Table I times:

* the learned steer (sCBF-INC): the scene clearance of :mod:`cbfinc.compiled.scene_search`,
  the fused CBF-QP filter of :mod:`cbfinc.compiled.cbf_qp_kernel`;
* the nominal LQR (vanilla RRT's roll-out): the saturated LQR command, the same operations.

Both with either validator:

* discrete (Table I's): the examined states of :mod:`cbfinc.compiled.piece_kernels`, their
  pairs decided by the bounds and GJK certificates of :mod:`cbfinc.compiled.state_kernels`,
  the observed clearance as the certificate of the scene part
  (:meth:`MotionValidator._piece_discrete
  <cbfinc.geometry.motion.MotionValidator._piece_discrete>`);
* certified (``cbfinc plan``'s default): the piece as one segment, then sim step by sim step,
  each by the compiled conservative advancement of :mod:`cbfinc.compiled.certified_kernels`
  (the observed scene distance serving the segments that start at the observed state);

and the roll-out kernels of :mod:`cbfinc.compiled.rollout_kernels`.

The loop is composed from the parts' public ``compiled_spec()`` (:mod:`cbfinc.compiled`): the
validator's (with the world's constants), the controller's (the LQR's, or the CBF-QP filter's
over the barrier's packed network) and the observation's; no private attribute of a part is
read and no exact type test picks the path. Where a part has no compiled form,
:meth:`FusedRollout.for_steer` returns its :class:`~cbfinc.compiled.NotCompiled` and the steer
reports it (``ControllerSteer.fallback_reason``).

The loop hands a control step back to Python (:data:`ASK_PYTHON`) wherever coal must answer
(a visited pair in contact during the observation; in the discrete check a pair that neither a
bound nor GJK proves free, nor GJK proves colliding by >= 1 µm of certified depth; the
certified check never needs coal, see its module) or an error
must be raised (a non-finite barrier): the caller then runs that step exactly as before and
calls the loop again for the next one. So every edge, state count and ``checks`` count is the
one the step-by-step path gives (tests/test_fused_rollout.py compares them): where the loop
calls a collision itself, GJK has proven a penetration coal's exact test could only confirm.

Online time (the paper's, observation + controller) is read from the monotonic clock around
those two parts of each step: ``clock_gettime(CLOCK_MONOTONIC)`` called from the compiled code
(the clock of ``time.perf_counter`` on Linux; ~40 ns per read), or, where the platform has no
such clock, ``time.perf_counter`` itself in object mode (~0.7 µs per read).
"""

from __future__ import annotations

import math
import time

import numpy as np

from cbfinc._numba import numba_enabled
from cbfinc.compiled.piece_checks import (  # outcome codes, results entries (both loops')
    ASK_PYTHON,
    CERTIFIED,
    CHECKS,
    COLLIDED,
    DONE,
    GO_ON,
    LAST_DISTANCE,
    LAST_OBSERVED,
    ONLINE,
    STEPS,
)
from cbfinc.compiled.rollout_kernels import LIMITS_STOP
from cbfinc.compiled.specs import (
    CbfQpSpec,
    LqrSpec,
    NotCompiled,
    RolloutSpec,
    SceneClearanceSpec,
    ValidatorSpec,
    spec_of,
)
from cbfinc.errors import InvalidInputError

#: True when the loop is compiled.
USE_NUMBA = numba_enabled()



def clock() -> float:
    """``time.perf_counter()`` (called from the compiled loop in object mode)."""
    return time.perf_counter()


#: The clock id of ``clock_gettime`` read from compiled code, or None (no such clock here).
MONOTONIC = getattr(time, "CLOCK_MONOTONIC", None)


if USE_NUMBA:

    from llvmlite import ir
    from numba import njit, objmode, types
    from numba.core import cgutils
    from numba.extending import intrinsic

    from cbfinc._numba import cached_njit as _jit
    from cbfinc.compiled.cbf_qp_kernel import OK as _FILTER_OK
    from cbfinc.compiled.cbf_qp_kernel import cbf_qp_step, clipped_lqr
    from cbfinc.compiled.piece_checks import correction, held_step, world_workspace
    from cbfinc.compiled.scene_search import FOUND, scene_clearance_numba

    if MONOTONIC is not None:

        @intrinsic
        def _monotonic_ns(typingctx):
            """``clock_gettime(CLOCK_MONOTONIC)`` in ns, a call into the C library by name (so
            that the kernel stays cacheable, which a ctypes pointer would not)."""
            def codegen(context, builder, signature, args):
                i64 = ir.IntType(64)
                timespec = ir.LiteralStructType([i64, i64])  # tv_sec, tv_nsec (LP64)
                fnty = ir.FunctionType(ir.IntType(32), [ir.IntType(32), timespec.as_pointer()])
                fn = cgutils.get_or_insert_function(builder.module, fnty, "clock_gettime")
                ts = cgutils.alloca_once(builder, timespec)
                builder.call(fn, [ir.Constant(ir.IntType(32), MONOTONIC), ts])
                sec = builder.load(cgutils.gep_inbounds(builder, ts, 0, 0))
                nsec = builder.load(cgutils.gep_inbounds(builder, ts, 0, 1))
                return builder.add(builder.mul(sec, ir.Constant(i64, 1_000_000_000)), nsec)
            return types.int64(), codegen

        @_jit
        def _now():
            """The monotonic clock from compiled code [s]."""
            return _monotonic_ns() * 1e-9  # type: ignore[call-arg]  # numba passes typingctx
    else:  # pragma: no cover - a platform without clock_gettime (Windows)

        @njit(cache=True)  # not nogil: object mode holds the GIL (numba warns otherwise)
        def _now():
            """``time.perf_counter()`` from compiled code [s]."""
            with objmode(t="float64"):
                t = clock()
            return t

    @_jit
    def rollout_numba(k, total, sub, learned, states, controls, times, h_steps, corr, dist,
                      arc, offsets, lower, upper, goal, ev_f, ev_i, certified, coarse, val_f,
                      reach, world, weights, weights_t, biases, dims, w_out, b_out, gain,
                      u_max, alpha, penalty, out):
        """Control steps from sim step ``k`` until the roll-out ends or Python must step.

        ``states`` / ``controls`` / ``times`` (the :class:`~cbfinc.control.rollout.ZohRollout`
        arrays), ``h_steps``, ``corr``, ``dist``, ``arc``: the steer's per-step buffers, filled
        as :meth:`ControllerSteer.extend` fills them; ``total`` sim steps, ``sub`` per control
        step, ``offsets`` (sub, 1) their i·dt, joint limits ``lower``/``upper`` (stop mode);
        ``learned``: the CBF-QP filter (else the plain LQR); ``ev_f`` = (goal tolerance, stuck
        tolerance, stall ratio), ``ev_i`` = (stuck window, stall window); ``certified``: the
        validator's method (else discrete), ``coarse``: the certified piece check tries the
        whole piece first (:meth:`MotionValidator.piece_valid
        <cbfinc.geometry.motion.MotionValidator.piece_valid>`); ``val_f`` = (resolution [rad],
        v_max [m/s], margin [m], contact tolerance [m]), ``reach`` (n,): the validator's;
        ``world``: the tuple of the world's constants (:mod:`.state_kernels`,
        :mod:`.scene_search`) and whether scene / self pairs are checked; then the
        filter's (:class:`FusedStateCbfStep
        <cbfinc.compiled.cbf_qp_kernel.FusedStateCbfStep>`; the LQR gain and ``u_max`` serve
        both steers). ``out`` (6,): see :data:`ONLINE` ... (added to; the last observation set).

        Returns (k, code): the sim steps kept, and :data:`DONE`, an event code, :data:`COLLIDED`
        or :data:`ASK_PYTHON` (k: the control step to run in Python).
        """
        n = states.shape[1]
        margin, contact_tol = val_f[2], val_f[3]
        u = np.empty(n)
        u_nom = np.empty(n)
        clear = np.empty(10 + n)
        loop = (states, controls, times, h_steps, corr, dist, arc, total, sub, offsets, lower,
                upper, goal, ev_f, ev_i, certified, coarse, val_f, reach)
        (chain_i, chain_f, body_joint, body_f, box_f, scene_pid, _self_i, _self_rsum, geo_i,
         geo_f, verts, adj, _do_scene, _do_self) = world
        work = world_workspace(world)
        while k < total:
            t = times[k]
            c0 = _now()
            h = math.nan
            scene_free = -math.inf
            if learned:
                status, _, _, _ = scene_clearance_numba(
                    states[k], t, chain_i, chain_f, body_joint, body_f, box_f, scene_pid,
                    geo_i, geo_f, verts, adj, clear)
                if status != FOUND:
                    return k, ASK_PYTHON  # coal answers (contact), or raises (no pair)
                d = clear[0]
                fstatus, h, _, _, _ = cbf_qp_step(
                    states[k], d, clear[10:], goal, weights, weights_t, biases, dims, w_out,
                    b_out, gain, u_max, alpha, penalty, u, u_nom)
                if fstatus != _FILTER_OK:
                    return k, ASK_PYTHON  # the NumPy path raises its error
                scene_free = d - margin - contact_tol
            else:
                clipped_lqr(states[k], goal, gain, u_max, u)
            online = _now() - c0
            # the observed scene distance serves the certified segments that start at
            # states[k], and proves the scene part of the discrete check's states up to a sweep
            k_step = k
            k, code = held_step(k, u, h, correction(u, u_nom) if learned else 0.0, learned,
                                online, learned and margin == 0.0,
                                clear[0] if learned else 0.0, scene_free, loop, world, work, out)
            if code == ASK_PYTHON:
                return k, code
            if learned:
                out[LAST_DISTANCE] = clear[0]
                out[LAST_OBSERVED] = k_step
            if code != GO_ON:
                return k, code
        return k, DONE
else:  # pragma: no cover - exercised with CBFINC_KERNELS=numpy
    rollout_numba = None


#: An unused MLP of the packed types (:class:`~cbfinc.compiled.StateMlpSpec`) for the LQR
#: roll-out, so that both steers share one compiled specialisation of the loop.
_NO_MLP = (np.zeros((1, 1, 1)), np.zeros((1, 1, 1)), np.zeros((1, 1)),
           np.zeros((1, 2), dtype=np.int64), np.zeros(1), 0.0)


def _observation_spec(observe) -> SceneClearanceSpec | NotCompiled:
    """The compiled spec of an ``observe(q, t)`` hook: that of the observation model whose
    ``observe`` method the hook is (its :meth:`compiled_spec`), or why there is none."""
    if observe is None:
        return NotCompiled("observation", "the learned filter needs an observe hook, the "
                                          "steer has none")
    source = getattr(observe, "__self__", None)
    if source is None or getattr(source, "observe", None) != observe:
        name = getattr(observe, "__qualname__", type(observe).__name__)
        return NotCompiled("observation", f"the observe hook {name} is not the observe "
                                          "method of an observation model")
    return spec_of(source, "observation")


class CompiledLoop:
    """The Python side both compiled roll-out loops share (:class:`FusedRollout` and
    :class:`~cbfinc.compiled.cloud_rollout.CloudRollout`): the validator's packed constants
    (with the world's), the loop's results array, the read-outs, and the bookkeeping around a
    run (:meth:`_start`, :meth:`_finish`).

    Args:
        validator: the validator (its ``checks`` / ``certified`` are added to after a run).
        spec: its :class:`~cbfinc.compiled.ValidatorSpec` (the world's constants included).
    """

    def __init__(self, validator, spec: ValidatorSpec) -> None:
        world = spec.world
        self.validator = validator
        self.world = validator.world
        #: the loops' ``world`` argument: the world's constants, and whether scene / self pairs
        #: are checked (:func:`.piece_checks.held_step`)
        self._world_args = (*world.constants, world.scene, world.self_pairs)
        self._certified = spec.certified
        self._val_f = np.array([spec.resolution, spec.v_max, spec.margin,
                                spec.contact_tolerance])
        self._reach = spec.reach
        self._out = np.zeros(6)
        #: control steps handed back to the step-by-step code, and collisions the loop
        #: decided itself (read-outs for tests and benchmarks)
        self.handed_back = 0
        self.collisions = 0

    def _start(self, rollout) -> RolloutSpec:
        """The held roll-out's compiled spec (it must stop at the joint limits), with the
        results array cleared for a run."""
        held = rollout.compiled_spec()
        if held.limit_mode != LIMITS_STOP:
            raise InvalidInputError("rollout: the compiled loop needs a roll-out that stops "
                                    "at the joint limits")
        self._out[:] = 0.0
        self._out[LAST_OBSERVED] = -1.0
        return held

    def _finish(self, rollout, k_end: int, code: int) -> tuple[int, int, float, int]:
        """After a run that kept ``k_end`` sim steps with outcome ``code``: the read-outs,
        the validator's ``checks`` / ``certified`` and the roll-out's ``steps`` updated.
        Returns (k, code, online time [s], control steps decided)."""
        out = self._out
        if code == ASK_PYTHON:
            self.handed_back += 1
        elif code == COLLIDED:
            self.collisions += 1
        self.validator.checks += int(out[CHECKS])
        self.validator.certified += int(out[CERTIFIED])
        rollout.steps = k_end
        return k_end, code, float(out[ONLINE]), int(out[STEPS])


class FusedRollout(CompiledLoop):
    """The packed constants of :func:`rollout_numba` for one steer, world and validator,
    composed from the parts' compiled specs (:mod:`cbfinc.compiled`).

    Build it with :meth:`for_steer`, which says why the loop does not apply where it does not
    (then every control step runs in Python, as before).

    Args:
        validator, spec: see :class:`CompiledLoop`.
        nominal: the LQR (the roll-out's controller, or the filter's nominal and box).
        filter_spec: the learned CBF-QP filter over it, or None (the plain LQR roll-out).
    """

    def __init__(self, validator, spec: ValidatorSpec, nominal: LqrSpec,
                 filter_spec: CbfQpSpec | None = None) -> None:
        super().__init__(validator, spec)
        self.learned = filter_spec is not None
        if filter_spec is None:
            mlp, alpha, penalty = _NO_MLP, 0.0, 0.0
        else:
            mlp, alpha, penalty = filter_spec.barrier, filter_spec.alpha, filter_spec.penalty
        self._filter_args = (*mlp, nominal.gain, nominal.u_max, float(alpha), float(penalty))
        self._warm_up()

    def _warm_up(self) -> None:
        """Compile (or load from numba's disk cache) the loop now, not in a timed roll-out: a
        run over an empty horizon (k == total), which returns at once. Its arrays have the
        types of a one-step :class:`~cbfinc.control.rollout.ZohRollout`'s (writable float64
        buffers and limits, read-only (substeps, 1) offsets), so a roll-out reuses this
        specialisation."""
        n = len(self._reach)
        offsets = np.zeros((1, 1))
        offsets.flags.writeable = False  # as ZohRollout's cached offsets
        buffers = np.zeros(2)
        out = self._out
        out[:] = 0.0
        out[LAST_OBSERVED] = -1.0
        rollout_numba(1, 1, 1, self.learned, np.zeros((2, n)), np.zeros((1, n)), np.zeros(2),
                      buffers, buffers, buffers, buffers, offsets, np.full(n, -1.0),
                      np.ones(n), np.zeros(n), np.zeros(3), np.zeros(2, dtype=np.int64),
                      self._certified, True, self._val_f, self._reach, self._world_args,
                      *self._filter_args, out)

    @classmethod
    def for_steer(cls, controller, observe, validator) -> FusedRollout | NotCompiled:
        """The loop for a :class:`~cbfinc.planning.steer.ControllerSteer`'s ``controller``
        (its nominal LQR where it has none) and ``observe`` hook with ``validator``, or a
        :class:`~cbfinc.compiled.NotCompiled` that names the part without a compiled form:

        * numba off;
        * the validator (:meth:`MotionValidator.compiled_spec
          <cbfinc.geometry.motion.MotionValidator.compiled_spec>`: a world without compiled
          constants, a certified contact tolerance not above GJK's contact distance, ...);
        * the controller: it must be the clipped LQR without an observation
          (:class:`~cbfinc.compiled.LqrSpec`) or a CBF-QP filter of a state CBF over it
          (:class:`~cbfinc.compiled.CbfQpSpec`), whose hook is the observation of the scene
          clearance (:class:`~cbfinc.compiled.SceneClearanceSpec`) of the validator's world.
        """
        if not USE_NUMBA:
            return NotCompiled("kernels", "numba is off (CBFINC_KERNELS=numpy)")
        checks = spec_of(validator, "validator")
        if isinstance(checks, NotCompiled):
            return checks
        control = spec_of(controller, "controller")
        if isinstance(control, NotCompiled):
            return control
        if isinstance(control, LqrSpec):
            if observe is not None:
                return NotCompiled("observation", "the compiled LQR roll-out observes "
                                                  "nothing, but the steer has an observe hook")
            return cls(validator, checks, control)
        if not isinstance(control, CbfQpSpec):
            return NotCompiled("controller", f"{type(controller).__name__}'s compiled form "
                                             f"({type(control).__name__}) is not one the "
                                             "roll-out loop runs")
        seen = _observation_spec(observe)
        if isinstance(seen, NotCompiled):
            return seen
        if not isinstance(seen, SceneClearanceSpec):
            return NotCompiled("observation", f"its compiled form ({type(seen).__name__}) is "
                                              "not the scene clearance the state CBF takes")
        if seen.world is not validator.world:
            return NotCompiled("observation", "it observes another world than the "
                                              "validator's")
        return cls(validator, checks, control.nominal, control)

    def run(self, k: int, total: int, sub: int, rollout, h_steps: np.ndarray,
            corr: np.ndarray, dist: np.ndarray, arc: np.ndarray, goal: np.ndarray,
            ev_f: np.ndarray, ev_i: np.ndarray, coarse: bool = True
            ) -> tuple[int, int, float, int]:
        """:func:`rollout_numba` from sim step ``k`` on ``rollout``'s arrays (a
        :class:`~cbfinc.control.rollout.ZohRollout` that stops at the joint limits;
        ``coarse``: the steer's ``coarse_check``, used by a certified validator); adds to the
        validator's ``checks`` and ``certified``, and leaves the world as the last observation
        would have (its time, its remembered distance). Returns (k, code, online time [s],
        control steps decided)."""
        held = self._start(rollout)
        out = self._out
        k_end, code = rollout_numba(
            k, total, sub, self.learned, rollout.states, rollout.controls, rollout.times,
            h_steps, corr, dist, arc, held.offsets, held.lower, held.upper, goal,
            ev_f, ev_i, self._certified, bool(coarse), self._val_f, self._reach,
            self._world_args, *self._filter_args, out)
        done = self._finish(rollout, k_end, code)
        observed = int(out[LAST_OBSERVED])
        if observed >= 0:
            self.world.note_scene_distance(rollout.states[observed],
                                           float(rollout.times[observed]),
                                           float(out[LAST_DISTANCE]))
        return done

"""Motion validation: is a joint-space segment, or a simulated roll-out, collision-free?

Two checks, chosen with :attr:`MotionCheckSettings.check` (the CLI's ``--validator`` and the
rows' ``validator`` field; named ``check``, not ``method``, which is the planner everywhere else):

``"certified"`` (default) — conservative advancement. At a state with clearance c (the smaller of
the scene and self signed distances) no point of the arm can have moved more than
Σ_i reach_i·|Δq_i| after a joint move Δq (``Robot.reach`` bounds the distance of every body point
from each joint's origin), and no box more than v_max·Δt. So the next checked state may be as far
as the clearance allows; the check cannot miss a collision between two checked states. A state
whose clearance is below ``contact_tolerance`` counts as a collision (otherwise the steps would
shrink without end near contact). When the clearance at a checked state exceeds the sweep of the
rest of the segment by at least ``contact_tolerance``, the rest, end state included, is certified
at once: far from obstacles a whole segment costs one query.

``"discrete"`` — the classical resolution check (what the paper and OMPL's
``DiscreteMotionValidator`` do): states every ``resolution`` radians (Euclidean in joint space)
are checked, the end state included. It can miss thin obstacles between two checked states.

A roll-out's pieces go through :meth:`MotionValidator.piece_valid`: the same verdicts (and
``checks`` count) as :meth:`MotionValidator.path_valid`, but a discrete check does not repeat
what the scene clearance observed at the piece's start already proves (a certificate, with the
reach bound above). Every discrete check of several states (a piece, a segment's inner states,
a roll-out's sim steps) asks :meth:`CollisionWorld.first_collision` about all of them at once:
one compiled call decides the pairs that bounds separate, coal the rest.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from cbfinc._checks import positive, real
from cbfinc.compiled import NotCompiled, ValidatorSpec, not_overridden
from cbfinc.compiled import certified_kernels as _certified_kernels
from cbfinc.compiled.piece_kernels import bisection_order, one_state_per_step
from cbfinc.errors import InvalidInputError
from cbfinc.geometry.world import CollisionWorld

CHECKS = ("certified", "discrete")


@dataclass(frozen=True)
class MotionCheckSettings:
    """How motions are validated.

    Attributes:
        check: ``"certified"`` or ``"discrete"`` (see the module docstring).
        resolution: joint-space step of the discrete check [rad].
        contact_tolerance: clearance below which the certified check reports a collision [m].
        margin: extra clearance required from scene obstacles [m] (0: contact is a collision).
    """

    check: str = "certified"
    resolution: float = 0.03
    contact_tolerance: float = 1e-3
    margin: float = 0.0

    def __post_init__(self) -> None:
        if self.check not in CHECKS:
            raise InvalidInputError(
                f"check: must be one of {', '.join(CHECKS)}, got {self.check!r}"
            )
        positive(self.resolution, "resolution")
        positive(self.contact_tolerance, "contact_tolerance")
        if real(self.margin, "margin") < 0:
            raise InvalidInputError(f"margin: must be >= 0 [m], got {self.margin!r}")


class MotionValidator:
    """Checks states, segments and roll-outs of one robot in one scene.

    Args:
        world: the robot and scene.
        settings: the check and its tolerances.

    Attributes:
        checks: number of state checks performed so far (a machine-independent effort count):
            every state the check examines, whether queried or proved free by a certificate
            (:meth:`piece_valid`), so it does not depend on how the verdict was obtained.
        certified: of those, the states whose scene part the observed clearance proved free
            (:meth:`piece_valid`, discrete).
    """

    def __init__(self, world: CollisionWorld, settings: MotionCheckSettings | None = None):
        self.world = world
        self.settings = settings or MotionCheckSettings()
        self._reach = world.robot.reach
        self._v_max = float(world.scene.max_speed) if len(world.scene) else 0.0
        self.checks = 0
        self.certified = 0

    def compiled_spec(self) -> ValidatorSpec | NotCompiled:
        """The check, tolerances and reach bound with the world's
        :meth:`~cbfinc.geometry.world.CollisionWorld.compiled_spec`, for a compiled loop that
        checks roll-out pieces itself as :meth:`piece_valid` does (adding to :attr:`checks`
        and :attr:`certified`); a :class:`NotCompiled` where it has none: the world has none,
        a certified check whose contact tolerance is not above GJK's contact distance
        (:func:`~cbfinc.compiled.certified_kernels.applies`), or a subclass redefining a check."""
        refused = not_overridden(self, MotionValidator, "validator")
        if refused is not None:
            return refused
        world = self.world.compiled_spec()
        if isinstance(world, NotCompiled):
            return world
        settings = self.settings
        certified = settings.check == "certified"
        if certified and not _certified_kernels.applies(settings.contact_tolerance):
            return NotCompiled("validator", f"the certified check's contact tolerance "
                                            f"{settings.contact_tolerance!r} m is not above "
                                            "GJK's contact distance")
        return ValidatorSpec(certified, settings.resolution, self._v_max, settings.margin,
                             settings.contact_tolerance,
                             np.ascontiguousarray(self._reach, dtype=np.float64), world)

    def state_valid(self, q: np.ndarray, t: float | None = None) -> bool:
        """Whether (n,) q is collision-free (scene margin included) and self-collision-free."""
        self.checks += 1
        return not self.world.in_collision(q, t, margin=self.settings.margin)

    def segment_valid(self, q0: np.ndarray, q1: np.ndarray, t0: float = 0.0,
                      t1: float | None = None) -> bool:
        """Whether the straight joint-space motion q0 → q1 (times t0 → t1 [s]) is free.

        q0 is assumed already valid (it is the tree node or the previous roll-out state); q1 is
        checked. ``t1`` defaults to ``t0`` (static motion, e.g. a planner's straight-line edge).
        """
        t1 = t0 if t1 is None else t1
        if self.settings.check == "discrete":
            return self._segment_discrete(q0, q1, t0, t1)
        return self._segment_certified(q0, q1, t0, t1)

    def _segment_discrete(self, q0, q1, t0, t1) -> bool:
        dq = q1 - q0
        n = max(1, math.ceil(float(np.linalg.norm(dq)) / self.settings.resolution))
        # the end state first: most failures are found there (as OMPL does)
        if not self.state_valid(q1, t1):
            return False
        if n == 1:
            return True
        # then the inner states in OMPL's bisection order (midpoint of the largest unchecked
        # interval first): the same states and verdict as in order, found with fewer checks
        s = bisection_order(n)
        states = q0 + s[:, None] * dq
        i = self.world.first_collision(states, t0 + s * (t1 - t0), margin=self.settings.margin)
        self.checks += i + 1 if i < len(s) else i
        return i == len(s)

    def _segment_certified(self, q0, q1, t0, t1) -> bool:
        world, settings = self.world, self.settings
        spec = world.compiled_spec()
        if (not isinstance(spec, NotCompiled)
                and _certified_kernels.applies(settings.contact_tolerance)):
            # the loop below in one compiled call (same operations, same clearances)
            margin = settings.margin
            recalled = world.recalled_scene_distance(q0, t0) if margin == 0.0 else None
            verdict, checks = _certified_kernels.certified_segment_numba(
                np.asarray(q0, dtype=np.float64), np.asarray(q1, dtype=np.float64),
                float(t0), float(t1), self._reach, self._v_max,
                settings.contact_tolerance, margin, recalled is not None,
                0.0 if recalled is None else recalled, *spec.constants)
            self.checks += checks
            return verdict == _certified_kernels.FREE
        return self._segment_certified_python(q0, q1, t0, t1)

    def _segment_certified_python(self, q0, q1, t0, t1) -> bool:
        """The certified segment check step by step, each clearance a query of the world
        (:mod:`cbfinc.compiled.certified_kernels` is the same loop compiled)."""
        dq = q1 - q0
        # bound on how far any robot point moves, plus how far any box moves, per unit s ∈ [0,1]
        # (summed joint by joint, the compiled loop's order)
        sweep = 0.0
        for r, a in zip(self._reach.tolist(), np.abs(dq).tolist(), strict=True):
            sweep += r * a
        sweep += self._v_max * abs(t1 - t0)
        tol = self.settings.contact_tolerance
        margin = self.settings.margin
        s = 0.0
        while True:
            q = q0 + s * dq
            t = t0 + s * (t1 - t0)
            self.checks += 1
            c = self._clearance(q, t, margin)
            if c < tol:
                return False
            # every remaining state keeps a clearance >= c - (1 - s)·sweep: when that is still
            # >= tol the rest of the segment, end state included, is certified without a check
            if s >= 1.0 or c - (1.0 - s) * sweep >= tol:
                return True
            s = min(1.0, s + c / sweep)

    def _clearance(self, q: np.ndarray, t: float, margin: float) -> float:
        """min(scene distance − margin, self distance): the certified free radius [m]."""
        w = self.world
        if margin == 0.0:
            return w.min_distance(q, t)
        return min(w.distance(q, t) - margin, w.self_distance(q))

    def path_valid(self, states: np.ndarray, times: np.ndarray | None = None) -> int:
        """Check a polyline of (T, n) states (times (T,) [s]); return the index of the last
        state reached safely (T − 1 when the whole path is free, 0 if the first move fails).

        ``states[0]`` is assumed valid. Used for roll-outs: between two simulation steps the
        joint motion is exactly linear (the control is held constant), so each step is a
        segment.
        """
        states = np.asarray(states, dtype=float)
        if times is None:
            times = np.zeros(len(states))
        if (self.settings.check == "discrete" and len(states) > 1
                and one_state_per_step(states, self.settings.resolution)):
            # simulation steps are shorter than the resolution: each is one state check, and
            # doing them directly saves the per-segment bookkeeping (the planner's inner loop)
            i = self.world.first_collision(states[1:], np.asarray(times[1:], dtype=float),
                                           margin=self.settings.margin)
            self.checks += i + 1 if i < len(states) - 1 else i
            return i
        for k in range(1, len(states)):
            if not self.segment_valid(states[k - 1], states[k], float(times[k - 1]),
                                      float(times[k])):
                return k - 1
        return len(states) - 1

    def piece_valid(self, states: np.ndarray, times: np.ndarray, *, coarse: bool = True) -> int:
        """:meth:`path_valid` of one zero-order-hold piece of a roll-out: (T, n) states on one
        straight joint-space line (the command held), times (T,) [s]; ``states[0]`` valid.

        Returns the same index as :meth:`path_valid`, with less work:

        * certified, ``coarse``: the whole piece is first checked as one segment (exact, and
          usually one query far from obstacles), step by step only when that fails;
        * discrete: the same states as :meth:`path_valid`, in the same order, each counted in
          :attr:`checks`; but where the scene clearance already known at ``states[0]`` (the
          observation of a learned controller: :meth:`CollisionWorld.recalled_scene_distance`)
          minus the reach bound of the motion proves a state free of the scene, that part of
          its query is not made, nor the self-contact part where the self distance at
          ``states[0]`` proves it (see :meth:`_piece_discrete`). Every verdict is the full
          query's.
        """
        last = len(states) - 1
        if last < 1:
            return 0
        if self.settings.check == "certified":
            if coarse and self.segment_valid(states[0], states[last], float(times[0]),
                                             float(times[last])):
                return last
            return self.path_valid(states, times)
        return self._piece_discrete(states, times)

    def _piece_discrete(self, states: np.ndarray, times: np.ndarray) -> int:
        """The discrete :meth:`piece_valid`, with the certificate of the piece's first state.

        Between q0 = ``states[0]`` and any state q of the piece's line no robot point moves
        more than reach·|q − q0| (``Robot.reach``) and no box more than v_max·(t − t0), so the
        scene distance at q is at least d0 − sweep. A state is free of the scene (with the
        margin) when d0 − sweep >= margin + tolerance; the tolerance (``contact_tolerance``,
        1 mm) keeps the proof far from where coal's distance and collision tests could
        disagree. d0 is the observation's (no certificate without one). The states are then
        checked in order by :meth:`CollisionWorld.first_collision` (one compiled call for all
        of them), the scene part of the proved ones left out; every verdict is the full
        query's.
        """
        world, settings = self.world, self.settings
        margin, tol = settings.margin, settings.contact_tolerance
        scene_d = world.recalled_scene_distance(states[0], float(times[0]))
        scene_free = -math.inf if scene_d is None else scene_d - margin - tol
        _, step_of, sweep, i = world.piece_first_collision(
            states, times, settings.resolution, self._reach, self._v_max, margin=margin,
            scene_free=scene_free)
        M = len(sweep)
        examined = M if i == M else i + 1
        self.checks += examined
        if scene_d is not None:
            self.certified += int(np.count_nonzero(sweep[:examined] <= scene_free))
        return len(states) - 1 if i == M else int(step_of[i]) - 1


#: States per pass of :func:`dense_recheck`'s bounds (a few MB of temporaries at most).
_DENSE_CHUNK = 1024


def dense_recheck(world: CollisionWorld, states: np.ndarray, times: np.ndarray | None = None,
                  step: float = 0.005) -> bool:
    """Independent re-check of a path: every state and interpolated states ≤ ``step`` rad apart
    must be free (exact coal collision test, scene and self). Used to audit planner output:
    deliberately state by state through :meth:`CollisionWorld.in_collision`, so that the audit
    does not share the many-state kernel of the validators it audits.

    In a static scene the sphere bounds of all the interpolated states are evaluated first in
    one NumPy pass (:meth:`CollisionWorld.bounds_undecided`, bit-identical to those of
    :meth:`~CollisionWorld.in_collision`), and only the states they leave undecided are
    tested, one by one: the same verdict, without the per-state NumPy calls that are most of
    a state's test where no pair is near (~0.03 s before ``cbfinc plan``'s answer).
    """
    states = np.asarray(states, dtype=float)
    times = np.zeros(len(states)) if times is None else np.asarray(times, dtype=float)
    if world.in_collision(states[0], float(times[0])):
        return False
    if not world.scene.is_static:  # the boxes move: each state at its own time
        for k in range(1, len(states)):
            dq = states[k] - states[k - 1]
            n = max(1, math.ceil(float(np.linalg.norm(dq)) / step))
            for j in range(1, n + 1):
                s = j / n
                t = float(times[k - 1] + s * (times[k] - times[k - 1]))
                if world.in_collision(states[k - 1] + s * dq, t):
                    return False
        return True
    Q, T = _dense_states(states, times, step)
    for a in range(0, len(Q), _DENSE_CHUNK):
        part = Q[a:a + _DENSE_CHUNK]
        for i in np.flatnonzero(world.bounds_undecided(part)).tolist():
            if world.in_collision(part[i], float(T[a + i])):
                return False
    return True


def _dense_states(states: np.ndarray, times: np.ndarray, step: float
                  ) -> tuple[np.ndarray, np.ndarray]:
    """The (M, n) interpolated states of :func:`dense_recheck` after ``states[0]``, in order,
    and their (M,) times: per segment k, ``states[k-1] + (j/n)·dq`` for j = 1..n, the same
    floating-point operations as the state-by-state loop."""
    qs, ts = [states[:0]], [times[:0]]
    for k in range(1, len(states)):
        dq = states[k] - states[k - 1]
        n = max(1, math.ceil(float(np.linalg.norm(dq)) / step))
        s = np.arange(1, n + 1) / n
        qs.append(states[k - 1] + s[:, None] * dq)
        ts.append(times[k - 1] + s * (times[k] - times[k - 1]))
    return np.concatenate(qs), np.concatenate(ts)


def validator_for(robot, world_or_validator: CollisionWorld | MotionValidator) -> MotionValidator:
    """The planners' validator: ``world_or_validator`` itself, or a default (certified)
    :class:`MotionValidator` of a :class:`CollisionWorld`; its world's robot must be ``robot``.

    Raises:
        InvalidInputError: another type, or a world of another robot.
    """
    if isinstance(world_or_validator, MotionValidator):
        validator = world_or_validator
    elif isinstance(world_or_validator, CollisionWorld):
        validator = MotionValidator(world_or_validator)
    else:
        raise InvalidInputError(
            "world_or_validator: must be a CollisionWorld or a MotionValidator, got "
            f"{type(world_or_validator).__name__}"
        )
    wr = validator.world.robot
    if wr is not robot and (wr.name != robot.name or wr.n_dof != robot.n_dof):
        raise InvalidInputError(
            f"robot: '{robot.name}' ({robot.n_dof} joints) is not the world's robot "
            f"'{wr.name}' ({wr.n_dof} joints)"
        )
    return validator

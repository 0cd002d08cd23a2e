"""The compiled state check with the sphere-cover broad phase, for a :class:`CollisionWorld`.

:class:`FastStateCheck` packs a world's compiled constants
(:meth:`~cbfinc.geometry.world.CollisionWorld.compiled_spec`) and its robot's sphere cover
(:func:`~cbfinc.geometry.sphere_cover.robot_sphere_cover`) for
:func:`cbfinc.compiled.sphere_check.state_verdict`, and answers many configurations in one
compiled call. A configuration the kernel leaves undecided (a pair within 1 µm of contact) is
asked of coal through ``world.in_collision``, so :meth:`FastStateCheck.in_collision_batch` is
``in_collision``'s verdict for every configuration (tests/test_fast_check.py).
"""

from __future__ import annotations

import numpy as np

from cbfinc.compiled import NotCompiled
from cbfinc.compiled import sphere_check as _sphere_check
from cbfinc.errors import InvalidInputError
from cbfinc.geometry.sphere_cover import robot_sphere_cover
from cbfinc.geometry.world import CollisionWorld


class FastStateCheck:
    """The sphere-cover-first compiled check of one world (static scenes: time 0 unless given).

    Args:
        world: the robot and scene.

    Raises:
        InvalidInputError: the world has no compiled form (numba off, or a joint or shape the
            compiled kinematics and GJK do not model); the message says why.

    Attributes:
        world: the world.
        constants: the world's :class:`~cbfinc.compiled.state_kernels.WorldConstants`.
        cover_f, cover_start: the cover (:func:`cbfinc.compiled.sphere_check.pack_cover`).
    """

    def __init__(self, world: CollisionWorld) -> None:
        spec = world.compiled_spec()
        if isinstance(spec, NotCompiled):
            raise InvalidInputError(f"the compiled state check needs the compiled kernels: "
                                    f"{spec}")
        self.world = world
        self.constants = tuple(spec.constants)
        cover = robot_sphere_cover(world.robot)
        self.cover_f, self.cover_start = _sphere_check.pack_cover(
            cover.centers, cover.radii, cover.body_start)

    def verdicts(self, Q: np.ndarray, t: float = 0.0, *, margin: float = 0.0) -> np.ndarray:
        """(M,) int8 verdicts of the (M, n) configurations ``Q`` [rad] at time ``t`` [s]:
        :data:`~cbfinc.compiled.sphere_check.FREE`, ``HIT`` or ``UNDECIDED`` (scene closer
        than ``margin`` [m], or self contact)."""
        Q = np.ascontiguousarray(np.asarray(Q, dtype=np.float64).reshape(
            -1, self.world.robot.n_dof))
        return _sphere_check.check_states_numba(Q, float(t), float(margin), *self.constants,
                                                self.cover_f, self.cover_start)

    def in_collision_batch(self, Q: np.ndarray, t: float = 0.0, *, margin: float = 0.0
                           ) -> np.ndarray:
        """(M,) bool: ``world.in_collision(q, t, margin=margin)`` of every row of ``Q``, the
        compiled verdicts with coal deciding the undecided ones."""
        Q = np.asarray(Q, dtype=np.float64).reshape(-1, self.world.robot.n_dof)
        v = self.verdicts(Q, t, margin=margin)
        out = v == _sphere_check.HIT
        for i in np.flatnonzero(v == _sphere_check.UNDECIDED):
            out[i] = self.world.in_collision(Q[i], t, margin=margin)
        return out

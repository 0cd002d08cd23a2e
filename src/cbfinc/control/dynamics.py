"""Single-integrator joint dynamics q̇ = u with a zero-order-hold controller: the time steps.

The paper controls joint velocities directly (q̇ = u, |u_i| <= u_max_i). The simulator advances in
``sim_dt`` steps while the controller recomputes its command every ``control_dt``; in between the
command is held constant (zero-order hold), so one control step spans ``substeps`` sim steps.
The roll-out itself is :class:`cbfinc.control.rollout.ZohRollout`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from cbfinc._checks import array, bounds, positive
from cbfinc.errors import InvalidInputError

# Tolerance [s] on control_dt being an integer multiple of sim_dt: 1/30 is not exactly 4 * 1/120
# in binary floating point, so an exact test would reject the defaults.
_MULTIPLE_TOL = 1e-9


@dataclass(frozen=True)
class SimulationSettings:
    """Time steps of the rollout.

    Attributes:
        sim_dt: simulation (integration) step [s], > 0.
        control_dt: control step [s]; an integer multiple (>= 1) of ``sim_dt`` within 1e-9 s.
    """

    sim_dt: float = 1.0 / 120.0
    control_dt: float = 1.0 / 30.0

    def __post_init__(self) -> None:
        sim_dt = positive(self.sim_dt, "sim_dt")
        control_dt = positive(self.control_dt, "control_dt")
        k = round(control_dt / sim_dt)
        if k < 1 or abs(control_dt - k * sim_dt) > _MULTIPLE_TOL:
            raise InvalidInputError(
                f"control_dt: must be an integer multiple of sim_dt ({sim_dt!r} s) within "
                f"{_MULTIPLE_TOL:g} s, got {control_dt!r} s"
            )
        # Store the coerced floats so e.g. numpy scalars do not leak into the settings.
        object.__setattr__(self, "sim_dt", sim_dt)
        object.__setattr__(self, "control_dt", control_dt)

    @property
    def substeps(self) -> int:
        """Number of simulation steps per control step (>= 1)."""
        return round(self.control_dt / self.sim_dt)


def clip_control(u: Any, u_max: Any) -> np.ndarray:
    """Saturate a command to the box |u_i| <= u_max_i.

    Args:
        u: (n,) or (N, n) joint velocities [rad/s].
        u_max: (n,) per-joint bound [rad/s], entries > 0 (a scalar is broadcast).

    Returns:
        Array of the shape of ``u`` [rad/s].
    """
    u_arr = np.asarray(u, dtype=np.float64)
    if u_arr.ndim not in (1, 2):
        raise InvalidInputError(f"u: must have shape (n,) or (N, n), got shape {u_arr.shape}")
    u_arr = array(u_arr, "u", u_arr.ndim)
    bound = bounds(u_max, "u_max", u_arr.shape[-1])
    return np.minimum(np.maximum(u_arr, -bound), bound)


"""The paper's "completeness" controller: the CBF only vetoes unsafe nominal actions.

After some number of explorations, CBF-INC-RRT stops *modifying* the nominal command and only
*rejects* it when it violates the CBF condition L_f h + L_g h·u + α h <= 0 (Sec. IV-C, after
Yang et al. 2023; the same :class:`~cbfinc.control.cbf_constraint.CbfConstraint` the CBF-QP
enforces). A rejected step commands u = 0, so the roll-out stops (the steer's stuck test ends
it) and the planner falls back to sampling, which keeps RRT's probabilistic completeness.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from cbfinc._checks import array
from cbfinc.control.barrier import Barrier
from cbfinc.control.cbf_constraint import CbfConstraint
from cbfinc.control.cbf_filter import CbfQpSettings, check_cbf_parts
from cbfinc.control.controller import ControlStep, Nominal


class CbfRejectController:
    """A nominal controller, vetoed (u = 0) when its command violates the CBF condition.

    Args:
        barrier: any :class:`~cbfinc.control.barrier.Barrier`.
        nominal: any :class:`~cbfinc.control.controller.Nominal` (the LQR in the planner).
        settings: α (the penalty is unused: a veto has no slack); None for the defaults.
    """

    def __init__(self, barrier: Barrier, nominal: Nominal,
                 settings: CbfQpSettings | None = None) -> None:
        self.settings, u_max = check_cbf_parts(barrier, nominal, settings)
        self.barrier = barrier
        self.nominal = nominal
        self._n = u_max.shape[0]
        self._lie_f = getattr(barrier, "lie_f", None)
        self._zero = np.zeros(self._n)

    def step(self, q: np.ndarray, obs: Any, q_goal: np.ndarray, t: float = 0.0) -> ControlStep:
        """The nominal command at q, or u = 0 where it violates the CBF condition.

        Args:
            q: (n,) joint angles [rad].
            obs: observation passed to the barrier.
            q_goal: (n,) goal joint angles [rad] for the nominal.
            t: time [s], passed to ``barrier.lie_f``.
        """
        t0 = time.perf_counter()
        h, grad = self.barrier.value_and_grad(q, obs)
        lie_f = 0.0 if self._lie_f is None else float(self._lie_f(q, obs, t))
        t1 = time.perf_counter()
        u_nom = array(self.nominal.command(q, q_goal), "nominal command", 1, self._n)
        t2 = time.perf_counter()
        con = CbfConstraint.of(h, grad, lie_f, self.settings.alpha, self._n)
        violates = con.residual(u_nom) > 0.0
        u = self._zero.copy() if violates else u_nom
        return ControlStep(u=u, u_nominal=u_nom, h=con.h, slack=0.0, active=violates,
                           timings={"barrier": t1 - t0, "nominal": t2 - t1,
                                    "qp": time.perf_counter() - t2})

"""The paper's "completeness" controller: the CBF only vetoes unsafe nominal actions.

After some number of explorations, CBF-INC-RRT stops *modifying* the LQR command and only
*rejects* it when it violates the CBF condition L_g h·u + α h ≤ 0 (Sec. IV-C, after Yang et al.
2023). A rejected step commands u = 0, so the roll-out stops (the steer's stuck test ends it) and
the planner falls back to sampling, which keeps RRT's probabilistic completeness.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from cbfinc.control.barrier import Barrier
from cbfinc.control.controller import ControlStep
from cbfinc.control.lqr import LqrController


class CbfRejectController:
    """LQR nominal, vetoed (u = 0) when it violates L_g h·u + α h ≤ 0.

    Args:
        barrier: any :class:`~cbfinc.control.barrier.Barrier`.
        nominal: the LQR controller.
        alpha: class-K gain α.
    """

    def __init__(self, barrier: Barrier, nominal: LqrController, alpha: float = 0.1) -> None:
        self.barrier = barrier
        self.nominal = nominal
        self.alpha = float(alpha)
        self._zero = np.zeros(nominal.n)

    def step(self, q: np.ndarray, obs: Any, q_goal: np.ndarray, t: float = 0.0) -> ControlStep:
        t0 = time.perf_counter()
        h, grad = self.barrier.value_and_grad(q, obs)
        t1 = time.perf_counter()
        u_nom = self.nominal.command(q, q_goal)
        t2 = time.perf_counter()
        violates = float(grad @ u_nom) + self.alpha * float(h) > 0.0
        u = self._zero.copy() if violates else u_nom
        return ControlStep(u=u, u_nominal=u_nom, h=float(h), slack=0.0, active=violates,
                           timings={"barrier": t1 - t0, "nominal": t2 - t1,
                                    "qp": time.perf_counter() - t2})

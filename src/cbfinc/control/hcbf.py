"""The hand-crafted CBF (hCBF) baseline, after Dai et al. 2023: one constraint per link-box pair.

Each link ellipsoid e and obstacle k (boxes and the floor) has the minimum uniform scaling
factor α_ek(q) (:mod:`cbfinc.compiled.ellipsoid_scaling`; α > 1 separated) with its exact ∂α/∂q. The
controller solves

    min_{u, r}  ‖u − u_nom‖² + p Σ r_i
    s.t.        ∂α_i/∂q · u + ∂α_i/∂t >= −γ (α_i − m) − r_i,   r_i >= 0,   |u| <= u_max

with γ = 5 /s, margin m = 1.03 and slack price p = 5000 (the authors' values, FACTS.md).

Pair selection. Only pairs with α_i < ``alpha_enter`` (3 by default) enter the QP. The
omitted constraints are then checked at the solution; any that fails is added and the QP solved
again. A solution of the reduced QP that meets every omitted constraint with r = 0 is optimal for
the full QP (the full optimum is at least the reduced one, and this point is feasible for the full
QP at the same cost), so the selection only saves time; it never changes the command.

QP solver: DAQP (a dual active-set method, exact finite termination on strictly convex QPs).
The slacks carry no quadratic cost, so a tiny ``slack_reg`` · r² (1e-6) makes the Hessian
positive definite; at r = O(1) it moves the slack's marginal price from p = 5000 by ~1e-6.

:class:`HandCraftedCbf` also exposes the pairs as a single :class:`~cbfinc.control.barrier.
Barrier` (h = 1 − min α, h < 0 ⇔ every ellipsoid clear of every obstacle), so the one-constraint
CBF-QP filter can consume it too; the multi-constraint controller is the baseline proper.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Any

import daqp
import numpy as np

from cbfinc._checks import array, instance, positive, real
from cbfinc.control.controller import ControlStep, Nominal
from cbfinc.errors import InvalidInputError
from cbfinc.geometry.link_ellipsoids import EllipsoidScalings, LinkEllipsoid, ScalingEvaluation
from cbfinc.robots.robot import Robot
from cbfinc.scene.scene import Scene

_BIG = 1e30  # DAQP's "no bound"


@dataclass(frozen=True)
class HcbfSettings:
    """Parameters of the hCBF controller.

    Attributes:
        gamma: class-K gain γ > 0 [1/s].
        margin: α level the constraint keeps the state above (m >= 1: ellipsoids disjoint).
        penalty: slack price p > 0.
        alpha_enter: pairs with α < alpha_enter enter the QP first (> margin).
        slack_reg: quadratic cost on each slack (> 0) that makes the QP strictly convex.
    """

    gamma: float = 5.0
    margin: float = 1.03
    penalty: float = 5000.0
    alpha_enter: float = 3.0
    slack_reg: float = 1e-6

    def __post_init__(self) -> None:
        for name in ("gamma", "margin", "penalty", "alpha_enter", "slack_reg"):
            object.__setattr__(self, name, positive(getattr(self, name), name))
        if self.alpha_enter <= self.margin:
            raise InvalidInputError(
                f"alpha_enter: must be > margin = {self.margin}, got {self.alpha_enter}"
            )


class HandCraftedCbf:
    """α and ∂α/∂q of every link-ellipsoid/obstacle pair; also a single-valued Barrier.

    Args:
        robot: the robot.
        scene: the obstacles used when ``obs`` is None.
        ellipsoids: link shapes; default: fitted to the Panda's links 3-7 and hand.
    """

    def __init__(self, robot: Robot, scene: Scene,
                 ellipsoids: tuple[LinkEllipsoid, ...] | None = None) -> None:
        if not isinstance(scene, Scene):
            raise InvalidInputError(f"scene: must be a Scene, got {type(scene).__name__}")
        self.robot = robot
        self.scene = scene
        self.scalings = EllipsoidScalings(robot, ellipsoids)

    @property
    def ellipsoids(self) -> tuple[LinkEllipsoid, ...]:
        """The link shapes."""
        return self.scalings.ellipsoids

    def scene_for(self, obs: Any, t: float = 0.0) -> Scene:
        """The obstacles at time t [s]: ``obs`` when it is a Scene, else the scene at t."""
        if obs is None:
            return self.scene if self.scene.is_static else self.scene.at(t)
        if not isinstance(obs, Scene):
            raise InvalidInputError(f"obs: must be None or a Scene, got {type(obs).__name__}")
        return obs

    def pairs(self, q: np.ndarray, obs: Any = None, t: float = 0.0) -> ScalingEvaluation:
        """Every pair's α (E, K + 1), ∂α/∂q (E, K + 1, n) and ∂α/∂t at (n,) q [rad]."""
        return self.scalings.evaluate(q, self.scene_for(obs, t))

    def value_and_grad(self, q: np.ndarray, obs: Any) -> tuple[float, np.ndarray]:
        """Barrier protocol: h = 1 − min α (h < 0 safe) and dh/dq = −∂α/∂q of that pair (n,)."""
        ev = self.pairs(q, obs)
        i = int(np.argmin(ev.alpha))
        e, k = divmod(i, ev.alpha.shape[1])
        return 1.0 - float(ev.alpha[e, k]), -ev.grad[e, k]


def solve_multi_cbf_qp(u_nom: np.ndarray, G: np.ndarray, b: np.ndarray, u_max: np.ndarray,
                       penalty: float, slack_reg: float = 1e-6) -> tuple[np.ndarray, np.ndarray]:
    """min ‖u − u_nom‖² + p Σ r_i + ε Σ r_i²  s.t.  G u + r >= b, r >= 0, |u| <= u_max.

    Args:
        u_nom: (n,) nominal command [rad/s].
        G: (m, n) constraint rows (∂α_i/∂q) [1/rad].
        b: (m,) right-hand sides [1/s].
        u_max: (n,) velocity bounds [rad/s], > 0.
        penalty: slack price p > 0.
        slack_reg: ε > 0, the slacks' quadratic cost (strict convexity).

    Returns:
        (u (n,), r (m,)): the command and the slacks, r_i = max(0, b_i − G_i u) up to rounding.

    Raises:
        InvalidInputError: DAQP did not report an optimum (never seen: the QP is always
            feasible and strictly convex).
    """
    n, m = len(u_nom), len(b)
    if m == 0:
        return np.minimum(np.maximum(u_nom, -u_max), u_max), np.zeros(0)
    H = np.zeros((n + m, n + m))
    H[:n, :n] = 2.0 * np.eye(n)
    H[n:, n:] = 2.0 * slack_reg * np.eye(m)
    f = np.concatenate([-2.0 * u_nom, np.full(m, penalty)])
    A = np.hstack([G, np.eye(m)])
    upper = np.concatenate([u_max, np.full(2 * m, _BIG)])
    lower = np.concatenate([-u_max, np.zeros(m), b])
    sense = np.zeros(n + 2 * m, dtype=np.int32)
    x, _, flag, _ = daqp.solve(H, f, A, upper, lower, sense, eps_prox=0.0)
    if flag != 1:
        raise InvalidInputError(f"hCBF QP: DAQP must report an optimum (1), got exit flag {flag}")
    u = np.minimum(np.maximum(x[:n], -u_max), u_max)
    return u, np.maximum(b - G @ u, 0.0)


@dataclass(frozen=True)
class HcbfStepInfo:
    """What the last hCBF step did, beyond :class:`ControlStep`.

    Attributes:
        alpha_min: smallest α over all pairs [-].
        n_pairs: constraints in the final QP.
        n_resolves: QPs solved again because an omitted pair failed its constraint.
        slacks: (n_pairs,) the slacks r_i of the final QP [1/s].
    """

    alpha_min: float
    n_pairs: int
    n_resolves: int
    slacks: np.ndarray


class HandCraftedCbfController:
    """The hCBF baseline controller; satisfies :class:`~cbfinc.control.controller.Controller`.

    Args:
        barrier: the pairs (:class:`HandCraftedCbf`).
        nominal: reference controller (the LQR); its ``u_max`` is the command box.
        settings: γ, margin, slack price, pair-entry threshold.

    The :class:`ControlStep` carries h = 1 − min α and slack = the largest r_i (0 when every
    constraint holds exactly: the QP was feasible without relaxation); :attr:`last` holds the
    per-step details.
    """

    def __init__(self, barrier: HandCraftedCbf, nominal: Nominal,
                 settings: HcbfSettings | None = None) -> None:
        if not isinstance(barrier, HandCraftedCbf):
            raise InvalidInputError(
                f"barrier: must be a HandCraftedCbf, got {type(barrier).__name__}"
            )
        if not isinstance(nominal, Nominal):
            raise InvalidInputError(
                f"nominal: must provide u_max and command(q, q_goal), got "
                f"{type(nominal).__name__}"
            )
        settings = instance(settings, HcbfSettings, "settings", default=HcbfSettings)
        self.barrier = barrier
        self.nominal = nominal
        self.settings = settings
        self._u_max = np.asarray(nominal.u_max, dtype=np.float64)
        n = barrier.robot.n_dof
        if self._u_max.shape != (n,):
            raise InvalidInputError(
                f"nominal.u_max: must have {n} entries, got shape {self._u_max.shape}"
            )
        self.last: HcbfStepInfo | None = None

    def step(self, q: Any, obs: Any, q_goal: Any, t: float = 0.0) -> ControlStep:
        """The hCBF command at (n,) q [rad] toward (n,) q_goal; obs: None or the Scene."""
        n = self._u_max.shape[0]
        q_arr = array(q, "q", 1, n)
        goal = array(q_goal, "q_goal", 1, n)
        time_s = real(t, "t")
        s = self.settings
        t0 = time.perf_counter()
        ev = self.barrier.pairs(q_arr, obs, time_s)
        t1 = time.perf_counter()
        u_nom = np.asarray(self.nominal.command(q_arr, goal), dtype=np.float64)
        t2 = time.perf_counter()
        alpha = ev.alpha.ravel()
        G_all = ev.grad.reshape(len(alpha), n)
        finite = np.isfinite(alpha)
        b_all = np.where(finite, -s.gamma * (alpha - s.margin), -_BIG) - ev.dalpha_dt.ravel()
        chosen = finite & (alpha < s.alpha_enter)
        resolves = -1
        while True:
            resolves += 1
            idx = np.flatnonzero(chosen)
            u, r = solve_multi_cbf_qp(u_nom, G_all[idx], b_all[idx], self._u_max, s.penalty,
                                      s.slack_reg)
            # omitted pairs must hold exactly at u; else they join and the QP is solved again
            fail = finite & ~chosen & (G_all @ u < b_all)
            if not fail.any():
                break
            chosen |= fail
        t3 = time.perf_counter()
        slack = float(r.max()) if len(r) else 0.0
        alpha_min = float(alpha.min())
        self.last = HcbfStepInfo(alpha_min, len(idx), resolves, r)
        return ControlStep(
            u=u,
            u_nominal=u_nom,
            h=1.0 - alpha_min if math.isfinite(alpha_min) else math.nan,
            slack=slack,
            active=bool(np.any(u != u_nom)),
            timings={"barrier": t1 - t0, "nominal": t2 - t1, "qp": t3 - t2},
        )


def hcbf_controller(robot: Robot, scene: Scene, nominal: Nominal,
                    settings: HcbfSettings | None = None) -> HandCraftedCbfController:
    """The hCBF controller for ``robot`` in ``scene`` with the default (Panda) link shapes."""
    return HandCraftedCbfController(HandCraftedCbf(robot, scene), nominal, settings)


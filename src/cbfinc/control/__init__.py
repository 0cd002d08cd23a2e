"""Control layer: q̇ = u dynamics, nominal LQR, barrier interface and the exact CBF-QP filter."""

from cbfinc.control.barrier import Barrier, SphereBarrier, barrier_lie_f
from cbfinc.control.cbf_qp import (
    CbfQpFilter,
    CbfQpSettings,
    QpBatchSolution,
    QpSolution,
    solve_cbf_qp,
    solve_cbf_qp_batch,
)
from cbfinc.control.controller import Controller, ControlStep
from cbfinc.control.dynamics import SimulationSettings, clip_control, integrate
from cbfinc.control.lqr import LqrController, lqr_gain

__all__ = [
    "Barrier",
    "CbfQpFilter",
    "CbfQpSettings",
    "ControlStep",
    "Controller",
    "LqrController",
    "QpBatchSolution",
    "QpSolution",
    "SimulationSettings",
    "SphereBarrier",
    "barrier_lie_f",
    "clip_control",
    "integrate",
    "lqr_gain",
    "solve_cbf_qp",
    "solve_cbf_qp_batch",
]

"""Control layer: q̇ = u roll-out, nominal LQR, barrier interface, CBF condition and CBF-QP filter.

Modules: ``dynamics`` (time steps, command box), ``rollout`` (the one zero-order-hold roll-out),
``lqr`` (nominal), ``barrier`` (the barrier protocol), ``cbf_constraint`` (the CBF condition),
``qp_solver`` (exact CBF-QP solvers), ``cbf_filter`` (the CBF-QP controller and α's settings),
``cbf_reject`` (the completeness variant's veto controller), ``hcbf`` (the hand-crafted CBF
baseline: one constraint per link-box pair), ``controller`` (the protocols).

The names below are imported on first access (PEP 562), so that importing one module of the
layer (``cbfinc.control.controller``: a planner's steer) does not import them all (the hCBF
baseline's QP solver, the CBF-QP filters).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from cbfinc._lazy import lazy_attributes

#: Each public name and the module of this package that defines it.
_LAZY = {
    "Barrier": "barrier",
    "SphereBarrier": "barrier",
    "barrier_lie_f": "barrier",
    "CbfConstraint": "cbf_constraint",
    "CbfQpFilter": "cbf_filter",
    "CbfQpSettings": "cbf_filter",
    "CbfRejectController": "cbf_reject",
    "ControlStep": "controller",
    "Controller": "controller",
    "Nominal": "controller",
    "SimulationSettings": "dynamics",
    "clip_control": "dynamics",
    "HandCraftedCbf": "hcbf",
    "HandCraftedCbfController": "hcbf",
    "HcbfSettings": "hcbf",
    "HcbfStepInfo": "hcbf",
    "hcbf_controller": "hcbf",
    "solve_multi_cbf_qp": "hcbf",
    "LqrController": "lqr",
    "lqr_gain": "lqr",
    "QpBatchSolution": "qp_solver",
    "QpSolution": "qp_solver",
    "solve_cbf_qp": "qp_solver",
    "solve_cbf_qp_batch": "qp_solver",
    "ZohPiece": "rollout",
    "ZohRollout": "rollout",
}

if TYPE_CHECKING:
    from cbfinc.control.barrier import Barrier, SphereBarrier, barrier_lie_f
    from cbfinc.control.cbf_constraint import CbfConstraint
    from cbfinc.control.cbf_filter import CbfQpFilter, CbfQpSettings
    from cbfinc.control.cbf_reject import CbfRejectController
    from cbfinc.control.controller import Controller, ControlStep, Nominal
    from cbfinc.control.dynamics import SimulationSettings, clip_control
    from cbfinc.control.hcbf import (
        HandCraftedCbf,
        HandCraftedCbfController,
        HcbfSettings,
        HcbfStepInfo,
        hcbf_controller,
        solve_multi_cbf_qp,
    )
    from cbfinc.control.lqr import LqrController, lqr_gain
    from cbfinc.control.qp_solver import (
        QpBatchSolution,
        QpSolution,
        solve_cbf_qp,
        solve_cbf_qp_batch,
    )
    from cbfinc.control.rollout import ZohPiece, ZohRollout


__getattr__ = lazy_attributes(__name__, _LAZY, globals())


__all__ = [
    "Barrier",
    "CbfConstraint",
    "CbfQpFilter",
    "CbfQpSettings",
    "CbfRejectController",
    "ControlStep",
    "Controller",
    "HandCraftedCbf",
    "HandCraftedCbfController",
    "HcbfSettings",
    "HcbfStepInfo",
    "LqrController",
    "Nominal",
    "QpBatchSolution",
    "QpSolution",
    "SimulationSettings",
    "SphereBarrier",
    "ZohPiece",
    "ZohRollout",
    "barrier_lie_f",
    "clip_control",
    "hcbf_controller",
    "lqr_gain",
    "solve_cbf_qp",
    "solve_cbf_qp_batch",
    "solve_multi_cbf_qp",
]

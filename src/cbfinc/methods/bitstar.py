"""The OMPL experts, for reference: ``bitstar`` (BIT*) and ``ompl-rrtc`` (OMPL's RRTConnect),
both with our validity checker; they plan in static scenes only and have no exploration count
(a Table I row needs one). Their planners are :data:`cbfinc.methods.planners.PLANNERS`'
``"bitstar"`` and ``"ompl-rrtc"``; settings: :class:`~cbfinc.methods.planners.ExpertSettings`.
"""

from __future__ import annotations

from cbfinc.methods.method import Method
from cbfinc.methods.planners import OMPL_RRTC_MAX_CHECKS

__all__ = ["BITSTAR", "OMPL_RRTC", "OMPL_RRTC_MAX_CHECKS"]

BITSTAR = Method(name="bitstar", label="BIT*", planner="bitstar",
                 summary="the BIT* expert (OMPL), static scenes", in_arena=True)
OMPL_RRTC = Method(name="ompl-rrtc", label="OMPL RRTConnect", planner="ompl-rrtc",
                   summary="OMPL's RRTConnect with our validity checker, static scenes",
                   in_arena=True)

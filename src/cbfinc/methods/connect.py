"""RRT-Connect methods (beyond the paper): the steers of ``rrt``, ``rrt-line`` and ``scbf-rrt``
in the bidirectional planner :func:`cbfinc.planning.plan_rrt_connect` (static scenes only).

* ``rrtc`` - the nominal LQR rolled out toward the sample and, in the connect step, toward the
  other tree's newest node;
* ``rrtc-line`` - OMPL's RRTConnect: straight-line extension of at most ``range`` rad;
* ``scbf-rrtc`` - CBF-INC-RRT-Connect: the LQR filtered by the learned sCBF-INF CBF-QP;
* ``rrtc-fast`` - ``rrtc-line``'s algorithm in one compiled loop (:mod:`cbfinc.planning.
  fast_connect`);
* ``ocbf-rrtc`` - oCBF-INC-RRT-Connect: the LQR filtered by the learned point-cloud oCBF-INF
  CBF-QP on the full observation, its control steps in the compiled roll-out loop
  (``OcbfSteerSettings.compiled_rollout``).

Each is the RRT method with another name and ``planner="rrt-connect"``: the steer recipe,
its artefacts and settings defaults are shared, so a change to a steer reaches both planners.
"""

from __future__ import annotations

import dataclasses

from cbfinc.methods.method import Method
from cbfinc.methods.ocbf import OCBF_RRT
from cbfinc.methods.rrt import RRT, RRT_LINE
from cbfinc.methods.scbf import SCBF_RRT


def _connect(method: Method, name: str, label: str, summary: str) -> Method:
    return dataclasses.replace(method, name=name, label=label, summary=summary,
                               in_table1=False, in_arena=True, planner="rrt-connect")


RRTC = _connect(RRT, "rrtc", "RRT-Connect",
                "RRT-Connect: the nominal LQR rolled out toward the sample and the other tree "
                "(static scenes)")
RRTC_LINE = _connect(RRT_LINE, "rrtc-line", "RRT-Connect (line)",
                     "OMPL-style RRT-Connect: straight-line extension (static scenes)")
SCBF_RRTC = _connect(SCBF_RRT, "scbf-rrtc", "sCBF-INC-RRT-Connect",
                     "sCBF-INC-RRT-Connect: RRT-Connect with the learned sCBF-INF CBF-QP steer "
                     "(static scenes)")
#: the straight-line RRT-Connect with its search loop compiled (a new method: no shipped rows)
RRTC_FAST = dataclasses.replace(
    RRTC_LINE, name="rrtc-fast", label="RRT-Connect (line, compiled)",
    summary="straight-line RRT-Connect, compiled: trees, nearest neighbours and the sphere-cover "
            "motion checks in one numba loop (static scenes)",
    in_arena=False, planner="rrtc-fast")


def _compiled_cloud_steer(robot_name: str):
    from cbfinc.methods.ocbf import OcbfSteerSettings

    return OcbfSteerSettings(observation="full", compiled_rollout=True)


#: the compiled roll-out loop on (it has no shipped rows made step by step to keep)
OCBF_RRTC = dataclasses.replace(
    _connect(OCBF_RRT, "ocbf-rrtc", "oCBF-INC-RRT-Connect",
             "oCBF-INC-RRT-Connect: RRT-Connect with the learned point-cloud oCBF-INF CBF-QP "
             "steer, compiled roll-out loop (static scenes)"),
    defaults=_compiled_cloud_steer)

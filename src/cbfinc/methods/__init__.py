"""Planning methods: the registry, the robot profiles and :func:`plan`, the one planning call.

==================  ======================================================================
name                what it is
==================  ======================================================================
``rrt``             vanilla RRT as the authors ran it: the nominal LQR rolled out toward the sample
``rrt-line``        OMPL-style RRT: straight-line extension of at most ``range`` rad
``scbf-rrt``        sCBF-INC-RRT: the LQR filtered by the learned sCBF-INF CBF-QP, rolled out
``ocbf-rrt``        oCBF-INC-RRT: the same with the point-cloud oCBF-INF (full observation)
``ocbf-rrt-lidar``  oCBF-INC-RRT seeing the scene through two arm LiDARs
``hcbf-rrt``        RRT steered by the hand-crafted CBF of the baselines (Panda)
``sil-rrt``         sIL-steer: RRT steered by a policy cloned from BIT* paths
``srl-rrt``         RRT steered by the DDPG actor (sRL)
``sopt-rrt``        RRT steered by the actor projected onto h = -d (sOpt, OptLayer)
``oil-rrt``         oIL-steer: the cloned policy on the oCBF's point clouds (full observation)
``oil-rrt-lidar``   oIL-steer seeing the scene through two arm LiDARs
``bitstar``         the BIT* expert (OMPL), for reference
``ompl-rrtc``       OMPL's RRTConnect with our validity checker, for reference
==================  ======================================================================

* :data:`METHODS`, :func:`get_method`, :data:`TABLE1_METHODS`, :data:`ARENA_METHODS`,
  :data:`STEERS`, :func:`load_artefacts`, :func:`shipped_artefact`,
  :func:`shipped_model_hash`, :func:`make_steer`,
  :func:`make_controller`, :func:`make_observation`; :class:`Method`, :class:`SteerRecipe`,
  :class:`Artefact` (:mod:`.method`);
* :data:`PLANNERS`, :func:`get_planner`, :class:`ExpertSettings` (:mod:`.planners`): the tree
  planners and experts behind one ``solve(PlanQuery)``;
* :data:`PROFILES`, :func:`get_profile`, :class:`RobotProfile` (:mod:`.profiles`);
* ``cbfinc.plan`` and :func:`~.planner.make_validator` in :mod:`.planner` (not imported here:
  the registry alone is cheap to import, for the CLI's ``--help``);
* :class:`CbfSteerSettings`, :func:`load_cbf_model` (:mod:`.scbf`).
"""

from cbfinc.methods.method import Artefact, Method, SteerRecipe
from cbfinc.methods.ocbf import OcbfSteerSettings, load_ocbf_model
from cbfinc.methods.planners import PLANNERS, ExpertSettings, get_planner
from cbfinc.methods.profiles import PROFILES, RobotProfile, get_profile
from cbfinc.methods.registry import (
    ARENA_METHODS,
    METHODS,
    STEERS,
    TABLE1_METHODS,
    get_method,
    load_artefacts,
    make_controller,
    make_observation,
    make_steer,
    shipped_artefact,
    shipped_model_hash,
)
from cbfinc.methods.scbf import CbfSteerSettings, load_cbf_model

__all__ = [
    "ARENA_METHODS", "METHODS", "PLANNERS", "PROFILES", "STEERS", "TABLE1_METHODS", "Artefact",
    "CbfSteerSettings", "ExpertSettings", "Method", "OcbfSteerSettings", "RobotProfile",
    "SteerRecipe", "get_method", "get_planner", "get_profile", "load_artefacts",
    "load_cbf_model", "load_ocbf_model", "make_controller", "make_observation", "make_steer",
    "shipped_artefact",
    "shipped_model_hash",
]

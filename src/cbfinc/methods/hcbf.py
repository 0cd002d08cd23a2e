"""``hcbf-rrt``: RRT with the hand-crafted CBF of the paper's baselines as the steer (Panda only).

The barrier is the minimum uniform scaling factor between ellipsoids bounding the Panda's links
and every box and the floor (:mod:`cbfinc.control.hcbf`, after Dai et al. 2023, as the paper's
hCBF row); the steer rolls out the multi-constraint CBF-QP over the LQR command. It needs no
trained file. Every edge is still checked by the planner's motion validator.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from cbfinc.methods.method import Method, SteerRecipe
from cbfinc.robots.robot_profile import SHIPPED_ROBOTS, shipped_profile

#: The shipped robots whose profile defines the link ellipsoids (``hcbf_links``; the paper has
#: hCBF for the Panda only; the default link groups of
#: :func:`~cbfinc.geometry.link_ellipsoids.fit_link_ellipsoids`).
HCBF_ROBOTS = tuple(n for n in SHIPPED_ROBOTS if shipped_profile(n).hcbf_links is not None)


@dataclass(frozen=True)
class HcbfSteerSettings:
    """Settings of ``hcbf-rrt``.

    Attributes:
        qp: the controller's :class:`~cbfinc.control.hcbf.HcbfSettings` (γ = 5, margin 1.03,
            slack price 5000: the authors'); None for those defaults. Kept as a reference so
            that listing methods does not import the controller (and its QP solver).
    """

    qp: Any = None


def _controller(robot, artefacts, settings, scene=None):
    from cbfinc.control import HandCraftedCbf, HandCraftedCbfController, LqrController
    from cbfinc.scene import Scene

    HCBF_RRT.check_robot(robot.name)
    # stand-alone, the controller is given the scene as its observation at every step
    barrier = HandCraftedCbf(robot, scene if scene is not None else Scene(()))
    qp = None if settings is None else settings.qp
    return HandCraftedCbfController(barrier, LqrController(robot.u_max), qp)


def _observation(world, settings=None):
    from cbfinc.geometry.observation import SceneObservation

    return SceneObservation(world)


def _steer(robot, world, artefacts, settings, observation):
    from cbfinc.planning import ControllerSteer

    obs = observation if observation is not None else _observation(world, settings)
    return ControllerSteer(_controller(robot, artefacts, settings, world.scene),
                           observe=obs.observe)


HCBF_STEER = SteerRecipe(name="hcbf", build_steer=_steer, build_controller=_controller,
                         observation=_observation, settings_type=HcbfSteerSettings,
                         robots=HCBF_ROBOTS)
HCBF_RRT = Method(
    name="hcbf-rrt", label="hCBF-steer",
    summary="RRT with the hand-crafted CBF (link ellipsoids, min. scaling; Panda only)",
    steer=HCBF_STEER, in_table1=True,
)

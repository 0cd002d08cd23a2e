"""Vanilla RRT, two ways: ``rrt`` (the nominal LQR rolled out toward the sample, as the authors
ran it) and ``rrt-line`` (OMPL-style straight-line extension of at most ``range`` rad)."""

from __future__ import annotations

from cbfinc.methods.method import Method, SteerRecipe


def _lqr_steer(robot, world, artefacts, settings, observation):
    from cbfinc.planning import ControllerSteer

    return ControllerSteer()  # the LQR is built on first use, at the roll-out's control step


def _lqr(robot, artefacts, settings):
    from cbfinc.control import LqrController

    return LqrController(robot.u_max)


def _line_steer(robot, world, artefacts, settings, observation):
    from cbfinc.planning import StraightLineSteer

    return StraightLineSteer()


#: The nominal LQR rolled out toward the target (the authors' vanilla steer).
LQR_STEER = SteerRecipe(name="lqr", build_steer=_lqr_steer, build_controller=_lqr)
#: OMPL's straight-line extension of at most ``range`` rad.
LINE_STEER = SteerRecipe(name="line", build_steer=_line_steer)

RRT = Method(
    name="rrt", label="RRT",
    summary="vanilla RRT: the nominal LQR rolled out toward the sample",
    steer=LQR_STEER, in_table1=True, in_arena=True,
)
RRT_LINE = Method(
    name="rrt-line", label="RRT (line)",
    summary="OMPL-style RRT: straight-line extension",
    steer=LINE_STEER, in_table1=True, in_arena=True,
)

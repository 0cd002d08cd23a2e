"""Vanilla RRT, two ways: ``rrt`` (the nominal LQR rolled out toward the sample, as the authors
ran it) and ``rrt-line`` (OMPL-style straight-line extension of at most ``range`` rad)."""

from __future__ import annotations

from cbfinc.methods.method import Method


def _lqr_steer(robot, world, artefacts, settings, observation):
    from cbfinc.planning import ControllerSteer

    return ControllerSteer()  # the LQR is built on first use, at the roll-out's control step


def _lqr(robot, artefacts, settings):
    from cbfinc.control import LqrController

    return LqrController(robot.u_max)


def _line_steer(robot, world, artefacts, settings, observation):
    from cbfinc.planning import StraightLineSteer

    return StraightLineSteer()


RRT = Method(
    name="rrt", label="RRT", kind="rrt-steer",
    summary="vanilla RRT: the nominal LQR rolled out toward the sample",
    build_steer=_lqr_steer, build_controller=_lqr, in_table1=True,
)
RRT_LINE = Method(
    name="rrt-line", label="RRT (line)", kind="rrt-steer",
    summary="OMPL-style RRT: straight-line extension",
    build_steer=_line_steer, in_table1=True,
)

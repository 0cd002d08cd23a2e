"""The record of a planning method (:class:`Method`) and of a trained file it needs
(:class:`Artefact`).

A method is data: its name, its label in tables, and the functions that build its steer (RRT
methods) or solve a problem outright (experts). :mod:`cbfinc.methods.registry` lists them.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal

from cbfinc.errors import InvalidInputError

if TYPE_CHECKING:
    import numpy as np

    from cbfinc.control.controller import Controller
    from cbfinc.geometry.observation import Observation
    from cbfinc.geometry.world import CollisionWorld
    from cbfinc.planning.result import PlanResult
    from cbfinc.planning.steer import Steer
    from cbfinc.robots.robot import Robot

#: ``"rrt-steer"``: plans with :func:`cbfinc.planning.plan_rrt` and the method's steer;
#: ``"expert"``: solves a problem by itself (BIT*), with no exploration count.
MethodKind = Literal["rrt-steer", "expert"]
METHOD_KINDS: tuple[str, ...] = ("rrt-steer", "expert")

#: The tree planner of an ``"rrt-steer"`` method: ``"rrt"`` (:func:`cbfinc.planning.plan_rrt`,
#: the paper's) or ``"rrt-connect"`` (:func:`cbfinc.planning.plan_rrt_connect`, bidirectional,
#: static scenes only). The steer is the same either way.
TREE_PLANNERS: tuple[str, ...] = ("rrt", "rrt-connect")

#: ``build_steer(robot, world, artefacts, settings, observation) -> Steer``: artefacts are the
#: loaded artefacts by name, settings the method's settings object (None: its defaults),
#: observation the observation model (None: the method's own, :attr:`Method.observation`).
SteerBuilder = Callable[["Robot", "CollisionWorld", Mapping[str, Any], Any,
                         "Observation | None"], "Steer"]
#: ``build_controller(robot, artefacts, settings) -> Controller``: the stand-alone controller
#: the steer rolls out (it takes the observation at every step, so it needs no world).
ControllerBuilder = Callable[["Robot", Mapping[str, Any], Any], "Controller"]
#: ``solve(robot, world, start, goal, seed, time_limit) -> PlanResult`` of an expert.
ExpertSolver = Callable[["Robot", "CollisionWorld", "np.ndarray", "np.ndarray", int,
                         "float | None"], "PlanResult"]


@dataclass(frozen=True)
class Artefact:
    """A trained file a method needs, shipped per robot (see :class:`RobotProfile.models`).

    Attributes:
        name: its key in :attr:`RobotProfile.models` and in the ``artefacts`` mappings.
        what: what it is, for messages ("sCBF-INF checkpoint").
        load: ``load(robot, path) -> object`` (e.g. the NumPy network); checks the file is the
            robot's.
        hint: how to make a missing one; ``{robot}`` is replaced by the robot name.
    """

    name: str
    what: str
    load: Callable[[Robot, Path], Any]
    hint: str


@dataclass(frozen=True)
class Method:
    """One planning method.

    Attributes:
        name: its name on the command line and in result rows (``"scbf-rrt"``).
        label: its name in tables and plots (``"sCBF-INC-RRT"``).
        kind: see :data:`MethodKind`.
        summary: one line for ``--help``.
        build_steer: the steer of an ``"rrt-steer"`` method (see :data:`SteerBuilder`).
        build_controller: its stand-alone controller (see :data:`ControllerBuilder`), or None
            (a straight-line steer, an expert).
        observation: ``observation(world, settings) -> Observation``, the observation model
            the controller expects (settings: the method's settings object or None), or None
            (it observes nothing).
        solve: the solver of an ``"expert"`` (see :data:`ExpertSolver`).
        artefacts: trained files it needs, loaded for it by
            :func:`cbfinc.methods.load_artefacts`.
        settings_type: the type of its settings object, or None (it takes none).
        in_table1: whether ``cbfinc bench table1`` runs it (``"rrt-steer"`` methods only).
        robots: the robots it is defined for (None: any robot).
        planner_overrides: ``planner_overrides(robot_name, settings) -> {field: value}``, the
            :class:`~cbfinc.planning.RrtSettings` fields the method sets for its planner on
            that robot (settings: its settings object or None), or None (RRT's defaults).
        planner: the tree planner of an ``"rrt-steer"`` method (see :data:`TREE_PLANNERS`).
    """

    name: str
    label: str
    kind: MethodKind
    summary: str
    build_steer: SteerBuilder | None = None
    build_controller: ControllerBuilder | None = None
    observation: Callable[[CollisionWorld, Any], Observation] | None = None
    solve: ExpertSolver | None = None
    artefacts: tuple[Artefact, ...] = ()
    settings_type: type | None = None
    in_table1: bool = False
    robots: tuple[str, ...] | None = None
    planner_overrides: Callable[[str, Any], Mapping[str, Any]] | None = None
    planner: str = "rrt"

    def __post_init__(self) -> None:
        if self.kind not in METHOD_KINDS:
            raise InvalidInputError(
                f"kind: must be one of {', '.join(METHOD_KINDS)}, got {self.kind!r}")
        rrt = self.kind == "rrt-steer"
        if (self.build_steer is None) == rrt or (self.solve is None) != rrt:
            raise InvalidInputError(f"method {self.name}: an rrt-steer method needs build_steer "
                                    "and no solve, an expert solve and no build_steer")
        if self.planner not in TREE_PLANNERS:
            raise InvalidInputError(f"planner: must be one of {', '.join(TREE_PLANNERS)}, got "
                                    f"{self.planner!r}")
        if self.in_table1 and not rrt:
            raise InvalidInputError(f"in_table1: must be False for expert {self.name}, got True")

    def rrt_overrides(self, robot_name: str, settings: Any) -> dict[str, Any]:
        """The RrtSettings fields this method sets on the robot called ``robot_name`` for
        ``settings`` (None: its defaults)."""
        return ({} if self.planner_overrides is None
                else dict(self.planner_overrides(robot_name, settings)))

    @property
    def artefact_names(self) -> tuple[str, ...]:
        """The names of :attr:`artefacts`."""
        return tuple(a.name for a in self.artefacts)

    def supports(self, robot_name: str) -> bool:
        """Whether the method is defined for the robot called ``robot_name``."""
        return self.robots is None or robot_name in self.robots

    def check_robot(self, robot_name: str) -> None:
        """Refuse a robot the method is not defined for."""
        if not self.supports(robot_name):
            raise InvalidInputError(
                f"robot: method {self.name} must be used with {', '.join(self.robots or ())}, "
                f"got '{robot_name}'"
            )

    def check_settings(self, settings: Any) -> None:
        """Refuse a settings object that is not None or a :attr:`settings_type`."""
        if settings is None:
            return
        if self.settings_type is None or not isinstance(settings, self.settings_type):
            must = ("None" if self.settings_type is None
                    else f"None or a {self.settings_type.__name__}")
            raise InvalidInputError(f"settings: must be {must} for method {self.name}, got "
                                    f"{type(settings).__name__}")


def with_default_observation(settings_type: type, kind: str, build_steer: Callable[..., Any],
                             build_controller: Callable[..., Any],
                             observation: Callable[..., Any]) -> dict[str, Callable[..., Any]]:
    """A point-cloud method's ``build_steer`` / ``build_controller`` / ``observation`` with
    ``settings_type(observation=kind)`` as the settings when none are given (how one method
    module registers a full-cloud and a LiDAR entry).

    Args:
        settings_type: the method's settings dataclass (it has an ``observation`` field).
        kind: the default observation (``"full"`` or ``"lidar"``).
        build_steer, build_controller, observation: the method's functions, as
            :class:`Method` takes them.

    Returns:
        The three functions by :class:`Method` field name, for ``Method(..., **returned)``.
    """

    def settings_or_default(settings: Any) -> Any:
        return settings if settings is not None else settings_type(observation=kind)

    return {
        "build_steer": lambda r, w, a, s, o: build_steer(r, w, a, settings_or_default(s), o),
        "build_controller": lambda r, a, s: build_controller(r, a, settings_or_default(s)),
        "observation": lambda w, s=None: observation(w, settings_or_default(s)),
    }

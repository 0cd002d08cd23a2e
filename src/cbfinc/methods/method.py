"""The records of a planning method: :class:`Method` = (planner, steer, settings defaults), the
:class:`SteerRecipe` of its steer, and the :class:`Artefact` (a trained file) a steer needs.

A method is a preset of parts: the planner of :data:`cbfinc.methods.planners.PLANNERS` that
searches (``"rrt"``, ``"rrt-connect"``, an expert), the steer recipe that builds its steer, its
controller and its observation model (None for an expert), and the settings the steer gets
when a call gives none (e.g. ``scbf-rrt-robust`` is the ``scbf`` steer with per-robot robust
settings, ``ocbf-rrt-lidar`` the ``ocbf`` steer seeing through the arm's LiDARs).
:mod:`cbfinc.methods.registry` lists the methods (and so the steers).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal

from cbfinc.errors import InvalidInputError
from cbfinc.methods.planners import get_planner

if TYPE_CHECKING:
    from cbfinc.control.controller import Controller
    from cbfinc.geometry.observation import Observation
    from cbfinc.geometry.world import CollisionWorld
    from cbfinc.planning.steer import Steer
    from cbfinc.robots.robot import Robot

#: :attr:`Method.kind`: ``"rrt-steer"``, a steered tree planner; ``"expert"``, a planner that
#: solves a problem by itself (BIT*), with no exploration count.
MethodKind = Literal["rrt-steer", "expert"]

#: ``build_steer(robot, world, artefacts, settings, observation) -> Steer``: artefacts are the
#: loaded artefacts by name, settings the settings object (the method's defaults already
#: applied; None only for a steer that takes none or keeps its own defaults), observation the
#: observation model (None: the recipe's own, :attr:`SteerRecipe.observation`).
SteerBuilder = Callable[["Robot", "CollisionWorld", Mapping[str, Any], Any,
                         "Observation | None"], "Steer"]
#: ``build_controller(robot, artefacts, settings) -> Controller``: the stand-alone controller
#: the steer rolls out (it takes the observation at every step, so it needs no world).
ControllerBuilder = Callable[["Robot", Mapping[str, Any], Any], "Controller"]
#: ``observation(world, settings) -> Observation``: the observation model the controller
#: expects.
ObservationBuilder = Callable[["CollisionWorld", Any], "Observation"]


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
class SteerRecipe:
    """How to build one steer, its stand-alone controller and its observation model.

    Attributes:
        name: its name (``"scbf"``; :data:`cbfinc.methods.STEERS`).
        build_steer: see :data:`SteerBuilder`.
        build_controller: its stand-alone controller (see :data:`ControllerBuilder`), or None
            (a straight-line steer).
        observation: the observation model the controller expects (see
            :data:`ObservationBuilder`), or None (it observes nothing).
        artefacts: trained files it needs, loaded for it by
            :func:`cbfinc.methods.load_artefacts`.
        settings_type: the type of its settings object, or None (it takes none).
        robots: the robots it is defined for (None: any robot).
        planner_overrides: ``planner_overrides(settings) -> {field: value}``, the tree
            planner's settings fields the steer sets (settings: the settings object, the
            method's defaults applied), or None (the planner's defaults).
    """

    name: str
    build_steer: SteerBuilder
    build_controller: ControllerBuilder | None = None
    observation: ObservationBuilder | None = None
    artefacts: tuple[Artefact, ...] = ()
    settings_type: type | None = None
    robots: tuple[str, ...] | None = None
    planner_overrides: Callable[[Any], Mapping[str, Any]] | None = None


@dataclass(frozen=True)
class Method:
    """One planning method: a planner, a steer (None for an expert) and settings defaults.

    Attributes:
        name: its name on the command line and in result rows (``"scbf-rrt"``).
        label: its name in tables and plots (``"sCBF-INC-RRT"``).
        summary: one line for ``--help``.
        planner: the planner that searches, a name of :data:`cbfinc.methods.planners.PLANNERS`
            (``"rrt"``, ``"rrt-connect"``, ``"bitstar"``, ``"ompl-rrtc"``).
        steer: the steer of a steered planner (None for an expert).
        defaults: ``defaults(robot_name) -> settings``: the settings object the steer gets when
            a call gives none, or None (the steer's own defaults).
        in_table1: whether ``cbfinc bench table1`` runs it (steered methods only).
        in_arena: whether ``cbfinc bench arena`` runs it by default.
    """

    name: str
    label: str
    summary: str
    planner: str = "rrt"
    steer: SteerRecipe | None = None
    defaults: Callable[[str], Any] | None = None
    in_table1: bool = False
    in_arena: bool = False

    def __post_init__(self) -> None:
        steered = get_planner(self.planner).steered
        if (self.steer is not None) != steered:
            raise InvalidInputError(f"method {self.name}: planner {self.planner!r} "
                                    f"{'needs' if steered else 'takes no'} steer")
        if self.in_table1 and not steered:
            raise InvalidInputError(f"in_table1: must be False for expert {self.name}, got True")

    @property
    def kind(self) -> MethodKind:
        """``"rrt-steer"`` (a steered tree planner) or ``"expert"``."""
        return "rrt-steer" if self.steer is not None else "expert"

    @property
    def artefacts(self) -> tuple[Artefact, ...]:
        """The trained files its steer needs."""
        return () if self.steer is None else self.steer.artefacts

    @property
    def artefact_names(self) -> tuple[str, ...]:
        """The names of :attr:`artefacts`."""
        return tuple(a.name for a in self.artefacts)

    @property
    def settings_type(self) -> type | None:
        """The type of its settings object (its steer's, or an expert's), or None."""
        return (get_planner(self.planner).settings_type if self.steer is None
                else self.steer.settings_type)

    @property
    def robots(self) -> tuple[str, ...] | None:
        """The robots it is defined for (None: any robot)."""
        return None if self.steer is None else self.steer.robots

    @property
    def build_steer(self) -> SteerBuilder | None:
        """Its steer's builder (None for an expert); see :func:`cbfinc.methods.make_steer`,
        which applies the method's defaults."""
        return None if self.steer is None else self.steer.build_steer

    @property
    def build_controller(self) -> ControllerBuilder | None:
        """Its steer's controller builder, or None."""
        return None if self.steer is None else self.steer.build_controller

    @property
    def observation(self) -> ObservationBuilder | None:
        """``observation(world, settings=None) -> Observation`` with the method's defaults
        applied, or None (it observes nothing)."""
        if self.steer is None or self.steer.observation is None:
            return None
        build = self.steer.observation

        def observation(world: CollisionWorld, settings: Any = None) -> Observation:
            return build(world, self.settings_for(world.robot.name, settings))

        return observation

    def settings_for(self, robot_name: str, settings: Any) -> Any:
        """``settings``, or the method's defaults on the robot called ``robot_name`` for None."""
        if settings is not None or self.defaults is None:
            return settings
        return self.defaults(robot_name)

    def rrt_overrides(self, robot_name: str, settings: Any) -> dict[str, Any]:
        """The tree planner's settings fields this method sets on the robot called
        ``robot_name`` for ``settings`` (None: its defaults)."""
        if self.steer is None or self.steer.planner_overrides is None:
            return {}
        return dict(self.steer.planner_overrides(self.settings_for(robot_name, settings)))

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


def full_and_lidar(name: str, label: str, summary: str, steer: SteerRecipe,
                   **full: Any) -> tuple[Method, Method]:
    """A point-cloud steer's two Table I methods: ``name`` with the full observation (its
    settings default to ``observation="full"``; ``full``: more :class:`Method` fields) and
    ``name-lidar``, seeing the scene through the two arm LiDARs, for result rows of its own
    (its steer's settings type has an ``observation`` field)."""

    settings_type = steer.settings_type
    if settings_type is None:
        raise InvalidInputError(f"steer {steer.name}: must have a settings type with an "
                                "observation field for a full and a LiDAR method")

    def observing(kind: str) -> Callable[[str], Any]:
        return lambda robot_name: settings_type(observation=kind)

    return (Method(name=name, label=label, summary=summary, steer=steer,
                   defaults=observing("full"), in_table1=True, **full),
            Method(name=f"{name}-lidar", label=f"{label} (LiDAR)",
                   summary=f"{label} with the partial observation of two arm LiDARs",
                   steer=steer, defaults=observing("lidar"), in_table1=True))

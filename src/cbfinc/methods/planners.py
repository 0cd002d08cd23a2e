"""The registry of planners: tree planners (steered) and experts, all behind one ``solve``.

Every planner takes a :class:`PlanQuery` (what :func:`cbfinc.plan` checked) and returns a
:class:`~cbfinc.planning.result.PlanResult`; :func:`cbfinc.plan` calls
``PLANNERS[method.planner].solve(query)`` and knows no planner by name.

* :class:`TreePlanner` - a steered tree planner of :mod:`cbfinc.planning`: its module exports
  ``PLANNER``, a :class:`~cbfinc.planning.tree.TreePlannerSpec` (the planning function, its
  :class:`~cbfinc.planning.tree.TreeSettings` subclass, the scenes it refuses). ``solve``
  builds the settings (the robot's exploration limit, the query's limits and goal criterion,
  the method's own fields), the method's steer and the validator, then plans.
* :class:`ExpertPlanner` - an OMPL expert of :mod:`cbfinc.planning.bitstar` (static scenes, no
  exploration count, no steer), with typed :class:`ExpertSettings`.

A new tree planner is one module of :mod:`cbfinc.planning` (its ``PLANNER``) plus one entry of
:data:`PLANNERS`; methods then name it (``Method(planner=...)``). Nothing here imports the
planners at start-up (the CLI's ``--help`` imports the registry).
"""

from __future__ import annotations

import dataclasses
import importlib
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from types import MappingProxyType
from typing import TYPE_CHECKING, Any, ClassVar, Protocol, cast

from cbfinc import _checks
from cbfinc.errors import InvalidInputError

if TYPE_CHECKING:
    import numpy as np

    from cbfinc.geometry.motion import MotionValidator
    from cbfinc.geometry.world import CollisionWorld
    from cbfinc.planning.result import PlanResult
    from cbfinc.planning.steer import Steer
    from cbfinc.planning.tree import TreePlannerSpec
    from cbfinc.robots.robot import Robot


def make_validator(world: CollisionWorld, check: str = "certified",
                   resolution: float = 0.03) -> MotionValidator:
    """The motion validator every method of a comparison shares (``check``: ``"certified"``
    or ``"discrete"``; ``resolution`` [rad] of the discrete checks)."""
    from cbfinc.geometry.motion import MotionCheckSettings, MotionValidator

    return MotionValidator(world, MotionCheckSettings(check=check, resolution=resolution))


class MethodPreset(Protocol):
    """What a planner reads of a method (:class:`cbfinc.methods.method.Method` is one; typed
    by this protocol so that the planner registry needs nothing above it)."""

    @property
    def name(self) -> str:  # read-only: a Method is a frozen dataclass
        """The method's name."""
        ...

    def rrt_overrides(self, robot: str, settings: Any) -> dict[str, Any]:
        """The tree settings' fields the method fixes for the robot called ``robot``."""
        ...


@dataclass(frozen=True)
class PlanQuery:
    """One planning call as :func:`cbfinc.plan` checked it (see its arguments).

    Attributes:
        method: the method (its steer and settings defaults).
        robot, world: the robot and its :class:`CollisionWorld`.
        start, goal: (n,) joint angles [rad] (checked by the planner).
        seed: an integer, or a list of them for a tree planner's random stream.
        max_explored: the exploration limit, or None (the robot's; an expert takes none).
        time_limit: wall-clock limit [s], or None.
        validator: ``"certified"`` or ``"discrete"`` motion checks (tree planners).
        goal_criterion: ``"exact"`` or ``"region"``.
        build_steer: ``build_steer() -> Steer``: loads the method's artefacts (unless given)
            and builds its steer; a tree planner calls it after its scene check, so that no
            model is loaded for a scene the planner refuses (an expert never calls it).
        settings: the method's settings object, or None (its defaults).
    """

    method: MethodPreset
    robot: Robot
    world: CollisionWorld
    start: np.ndarray
    goal: np.ndarray
    seed: int | Sequence[int]
    max_explored: int | None
    time_limit: float | None
    validator: str
    goal_criterion: str
    build_steer: Callable[[], Steer]
    settings: Any


class Planner(Protocol):
    """What :data:`PLANNERS` holds (read-only properties: the planners are frozen
    dataclasses)."""

    @property
    def name(self) -> str:
        """Its key in :data:`PLANNERS`."""
        ...

    @property
    def steered(self) -> bool:
        """Whether the planner grows a tree with a steer (and counts explorations); False for
        an expert, which solves by itself."""
        ...

    @property
    def settings_type(self) -> type | None:
        """The type of an expert's settings (a method with a steer has its steer's), or
        None."""
        ...

    def solve(self, query: PlanQuery) -> PlanResult:
        """Plan ``query``."""
        ...


@dataclass(frozen=True)
class TreePlanner:
    """A steered tree planner: the ``PLANNER`` of module :attr:`module`.

    Attributes:
        name: its key in :data:`PLANNERS` (``Method.planner``).
        module: the :mod:`cbfinc.planning` module that exports ``PLANNER``.
    """

    name: str
    module: str
    steered: ClassVar[bool] = True
    settings_type: ClassVar[type | None] = None  # a steered method has its steer's

    def spec(self) -> TreePlannerSpec:
        """The planner's :class:`~cbfinc.planning.tree.TreePlannerSpec` (imports it)."""
        return importlib.import_module(self.module).PLANNER

    def solve(self, query: PlanQuery) -> PlanResult:
        """Plan ``query`` with the method's steer (settings, scene check, steer, validator,
        then the planner; the scene is checked before a model is loaded for nothing)."""
        import numpy as np

        spec, robot = self.spec(), query.robot
        settings = spec.settings_type.for_robot(robot, **self.overrides(spec, query))
        if spec.check_world is not None:
            spec.check_world(query.world)
        steer = query.build_steer()
        return spec.plan(robot, make_validator(query.world, query.validator), query.start,
                         query.goal, steer, settings, np.random.default_rng(query.seed))

    @staticmethod
    def overrides(spec: TreePlannerSpec, query: PlanQuery) -> dict[str, Any]:
        """The settings fields of ``query``: the method's own (those the planner's settings
        have: RRT-Connect has no goal retirement), then the time limit, the goal criterion
        and the exploration limit (unless None: the robot's)."""
        fields = {f.name for f in dataclasses.fields(spec.settings_type)}
        own = query.method.rrt_overrides(query.robot.name, query.settings)
        out: dict[str, Any] = {k: v for k, v in own.items() if k in fields}
        out.update(time_limit=query.time_limit, goal_criterion=query.goal_criterion)
        if query.max_explored is not None:
            out["max_explored"] = query.max_explored
        return out


@dataclass(frozen=True)
class ExpertSettings:
    """Settings of an OMPL expert method (``bitstar``, ``ompl-rrtc``).

    Attributes:
        max_checks: validity-check budget (None: the planner's own, :attr:`ExpertPlanner.
            max_checks`); the time limit is :func:`cbfinc.plan`'s ``time_limit``.
    """

    max_checks: int | None = None

    def __post_init__(self) -> None:
        if self.max_checks is not None:
            _checks.count(self.max_checks, "max_checks")


#: ``ompl-rrtc``'s validity-check budget: none in practice; its time limit ends a solve.
OMPL_RRTC_MAX_CHECKS = 10**12


@dataclass(frozen=True)
class ExpertPlanner:
    """An OMPL expert: ``solver`` of :mod:`cbfinc.planning.bitstar`, static scenes only.

    Attributes:
        name: its key in :data:`PLANNERS`.
        solver: the function's name (``"solve_bitstar"``, ``"solve_rrtconnect"``).
        max_checks: its default validity-check budget (None: BIT*'s grading budget, 20 000).
    """

    name: str
    solver: str
    max_checks: int | None = None
    steered: ClassVar[bool] = False
    settings_type: ClassVar[type | None] = ExpertSettings

    def solve(self, query: PlanQuery) -> PlanResult:
        """Solve ``query`` (its seed one integer; a time limit of None: a 10 s safety limit)."""
        from cbfinc.planning import bitstar

        if query.max_explored is not None:
            raise InvalidInputError(f"max_explored: must be None for {query.method.name}, got "
                                    f"{query.max_explored}")
        if not query.world.scene.is_static:
            raise InvalidInputError(
                f"method: {query.method.name!r} plans in a static scene only, got a scene with "
                "moving boxes (use rrt, rrt-line or scbf-rrt)")
        cfg = query.settings if query.settings is not None else ExpertSettings()
        extra: dict[str, Any] = {} if query.time_limit is None else {
            "time_limit": query.time_limit}
        max_checks = cfg.max_checks if cfg.max_checks is not None else self.max_checks
        if max_checks is not None:
            extra["max_checks"] = max_checks
        # one integer: BitStarSettings refuses anything else with a clear line
        settings = bitstar.BitStarSettings(seed=cast(int, query.seed), **extra)
        return getattr(bitstar, self.solver)(query.robot, query.world, query.start, query.goal,
                                             settings)


#: Every planner by name: the values of ``Method.planner``.
PLANNERS: Mapping[str, Planner] = MappingProxyType({p.name: p for p in (
    TreePlanner("rrt", "cbfinc.planning.rrt"),
    TreePlanner("rrt-connect", "cbfinc.planning.connect"),
    TreePlanner("rrtc-fast", "cbfinc.planning.fast_connect"),
    ExpertPlanner("bitstar", "solve_bitstar"),
    ExpertPlanner("ompl-rrtc", "solve_rrtconnect", max_checks=OMPL_RRTC_MAX_CHECKS),
)})


def get_planner(name: str) -> Planner:
    """The planner called ``name``.

    Raises:
        InvalidInputError: ``planner: must be one of rrt, …, got '…'``.
    """
    return PLANNERS[_checks.choice(name, "planner", tuple(PLANNERS))]

"""``cbfinc.plan``: the one way to plan a problem with a method of the registry.

:func:`plan` checks what every method shares (robot, world, settings type, model path) and
hands a :class:`~cbfinc.methods.planners.PlanQuery` to the method's planner of
:data:`~cbfinc.methods.planners.PLANNERS`: it knows no planner by name.
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from cbfinc._checks import is_integer, shown
from cbfinc._checks import seed as _checked_seed
from cbfinc.errors import InvalidInputError
from cbfinc.geometry.world import CollisionWorld
from cbfinc.methods.planners import PlanQuery, get_planner, make_validator
from cbfinc.methods.registry import get_method, load_artefacts, make_steer
from cbfinc.planning.result import PlanResult
from cbfinc.robots import load_robot
from cbfinc.robots.robot import Robot
from cbfinc.scene import Scene

__all__ = ["make_validator", "plan"]


def plan(robot: Robot | str, scene_or_world: Scene | CollisionWorld, start: np.ndarray,
         goal: np.ndarray, *, method: str = "rrt", seed: int | Sequence[int] = 0,
         max_explored: int | None = None, time_limit: float | None = None,
         validator: str = "certified", model_path: str | os.PathLike | None = None,
         goal_criterion: str = "exact", artefacts: Mapping[str, Any] | None = None,
         settings: Any = None) -> PlanResult:
    """Plan from (n,) ``start`` to (n,) ``goal`` [rad] with the registry's method ``method``.

    Every RRT method validates every edge with the same :class:`MotionValidator`: a learned
    CBF is not trusted as a proof of safety.

    Args:
        robot: a :class:`~cbfinc.robots.Robot` or a robot name.
        scene_or_world: the scene, or the robot's :class:`CollisionWorld` in it.
        method: a name of :data:`cbfinc.methods.METHODS` (``rrt``, ``rrt-line``,
            ``scbf-rrt``, the RRT-Connect ``rrtc``, ``rrtc-line``, ``scbf-rrtc`` (static
            scenes only), ``bitstar``...).
        seed: RRT's random stream (``numpy.random.default_rng(seed)``: an integer or a list of
            them) or BIT*'s seed (an integer).
        max_explored: RRT's exploration limit (None: the robot profile's); None for experts.
        time_limit: wall-clock limit [s] (None: RRT has none, BIT* its 10 s safety limit).
        validator: ``"certified"`` or ``"discrete"`` motion checks (RRT methods).
        model_path: the file of the method's one artefact instead of the shipped one.
        goal_criterion: ``"exact"`` or ``"region"`` (RRT; an expert and RRT-Connect always end
            at the goal, and RRT-Connect refuses ``"region"``).
        artefacts: the method's artefacts, already loaded, by name (to load them once for many
            plans); None: load them (see :func:`cbfinc.methods.load_artefacts`).
        settings: the method's settings object (e.g. a ``CbfSteerSettings``, an expert's
            :class:`~cbfinc.methods.planners.ExpertSettings`); None: the method's defaults.

    Raises:
        InvalidInputError: an unknown method, arguments the method does not take, an expert or
            an RRT-Connect method in a moving scene.
        PlanningError: start or goal outside the limits or in collision.
    """
    _check_plan_args(robot, scene_or_world, method, seed, artefacts)
    m = get_method(method)
    robot = load_robot(robot) if isinstance(robot, str) else robot
    m.check_robot(robot.name)
    world = (scene_or_world if isinstance(scene_or_world, CollisionWorld)
             else CollisionWorld(robot, scene_or_world))
    m.check_settings(settings)  # of the method's type: refused rather than ignored
    if model_path is not None and len(m.artefacts) != 1:
        raise InvalidInputError(f"model_path: must be None for method {m.name} (it uses "
                                f"{len(m.artefacts)} model files), got {str(model_path)!r}")
    paths = {} if model_path is None else {m.artefact_names[0]: model_path}

    def build_steer():
        loaded = artefacts if artefacts is not None else load_artefacts(m, robot, paths)
        return make_steer(m.name, robot, world, artefacts=loaded, settings=settings)

    query = PlanQuery(method=m, robot=robot, world=world, start=start, goal=goal, seed=seed,
                      max_explored=max_explored, time_limit=time_limit, validator=validator,
                      goal_criterion=goal_criterion, build_steer=build_steer,
                      settings=settings)
    return get_planner(m.planner).solve(query)


def _check_plan_args(robot: Any, scene_or_world: Any, method: Any, seed_value: Any,
              artefacts: Any) -> None:
    """The argument types of :func:`cbfinc.plan` that it would otherwise trip over late
    (numpy's error for a negative seed, an AttributeError for a missing scene, a KeyError for
    artefacts of another method). Ranges and shapes are checked where they are used.

    Raises:
        InvalidInputError: the first bad argument, on one line.
    """
    if not isinstance(robot, Robot | str):
        raise InvalidInputError(f"robot: must be a Robot or a robot name, got {shown(robot)}")
    if not isinstance(scene_or_world, Scene | CollisionWorld):
        raise InvalidInputError(f"scene_or_world: must be a Scene or a CollisionWorld, got "
                                f"{type(scene_or_world).__name__}")
    name = robot if isinstance(robot, str) else robot.name
    if isinstance(scene_or_world, CollisionWorld) and scene_or_world.robot.name != name:
        raise InvalidInputError(f"scene_or_world: must be a world of robot {name!r}, got one "
                                f"of {scene_or_world.robot.name!r}")
    if is_integer(seed_value):
        _checked_seed(seed_value, "seed")
    elif isinstance(seed_value, list | tuple):
        if not seed_value:
            raise InvalidInputError("seed: must be an integer >= 0 or a non-empty list of them")
        for s in seed_value:
            _checked_seed(s, "seed")
    else:
        raise InvalidInputError(f"seed: must be an integer >= 0 or a list of them, got "
                                f"{shown(seed_value)}")
    if artefacts is not None:
        names = getattr(get_method(method), "artefact_names", None)
        if not isinstance(artefacts, Mapping) or (
                names is not None and set(artefacts) != set(names)):
            want = ", ".join(names) if names else "none"
            got = (", ".join(map(str, artefacts)) if isinstance(artefacts, Mapping)
                   else type(artefacts).__name__)
            raise InvalidInputError(f"artefacts: must map the names of method {method!r}'s "
                                    f"artefacts ({want}) to them, got {shown(got)}")

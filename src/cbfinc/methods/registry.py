"""The registry of planning methods: every command lists and builds methods only through it.

A new method is one module (its :class:`~cbfinc.methods.method.Method`) plus one entry in
:data:`METHODS`; ``in_table1=True`` puts it in ``cbfinc bench table1``, ``in_arena=True`` in
``cbfinc bench arena``'s defaults. The steers (:data:`STEERS`) are those of the methods; the
planners are :data:`cbfinc.methods.planners.PLANNERS`.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path
from types import MappingProxyType
from typing import TYPE_CHECKING, Any

from cbfinc._checks import choice as _choice
from cbfinc.errors import InvalidInputError
from cbfinc.methods.bitstar import BITSTAR, OMPL_RRTC
from cbfinc.methods.connect import OCBF_RRTC, RRTC, RRTC_FAST, RRTC_LINE, SCBF_RRTC
from cbfinc.methods.hcbf import HCBF_RRT
from cbfinc.methods.method import Artefact, Method, SteerRecipe
from cbfinc.methods.ocbf import OCBF_RRT, OCBF_RRT_LIDAR
from cbfinc.methods.oil import OIL_RRT, OIL_RRT_LIDAR
from cbfinc.methods.orl import ORL_RRT, ORL_RRT_LIDAR
from cbfinc.methods.profiles import get_profile
from cbfinc.methods.rrt import RRT, RRT_LINE
from cbfinc.methods.scbf import SCBF_RRT, SCBF_RRT_ROBUST
from cbfinc.methods.sil import SIL_RRT
from cbfinc.methods.srl import SOPT_RRT, SRL_RRT

if TYPE_CHECKING:
    from cbfinc.control.controller import Controller
    from cbfinc.geometry.observation import Observation
    from cbfinc.geometry.world import CollisionWorld
    from cbfinc.planning.steer import Steer
    from cbfinc.robots.robot import Robot

#: Every method by name, in the order commands list them.
METHODS: Mapping[str, Method] = MappingProxyType(
    {m.name: m for m in (RRT, RRT_LINE, SCBF_RRT, SCBF_RRT_ROBUST, OCBF_RRT, OCBF_RRT_LIDAR,
                             HCBF_RRT, SIL_RRT, SRL_RRT, SOPT_RRT, OIL_RRT, OIL_RRT_LIDAR,
                             ORL_RRT, ORL_RRT_LIDAR, RRTC, RRTC_LINE, SCBF_RRTC, OCBF_RRTC,
                             BITSTAR, OMPL_RRTC, RRTC_FAST)})
#: The methods of ``cbfinc bench table1`` (also the ``method`` values a Table I row may hold).
TABLE1_METHODS: tuple[str, ...] = tuple(n for n, m in METHODS.items() if m.in_table1)
#: The default methods of ``cbfinc bench arena``.
ARENA_METHODS: tuple[str, ...] = tuple(n for n, m in METHODS.items() if m.in_arena)
#: Every steer recipe of the methods, by name (methods share one: ``scbf-rrt``, its robust
#: preset and ``scbf-rrtc`` all use ``scbf``).
STEERS: Mapping[str, SteerRecipe] = MappingProxyType(
    {m.steer.name: m.steer for m in METHODS.values() if m.steer is not None})


def get_method(name: str) -> Method:
    """The method called ``name``.

    Raises:
        InvalidInputError: ``method: must be one of rrt, …, got '…'``.
    """
    return METHODS[_choice(name, "method", tuple(METHODS))]


def shipped_artefact(method: Method, artefact: Artefact, robot: str) -> Path:
    """The shipped file of ``method``'s ``artefact`` for the robot called ``robot``.

    Raises:
        InvalidInputError: the robot has no profile, or the file does not exist.
    """
    path = get_profile(robot).model_path(artefact.name)
    if not path.is_file():
        raise InvalidInputError(
            f"method {method.name} needs the {artefact.what} of robot '{robot}', but {path} "
            f"does not exist ({artefact.hint.format(robot=robot)})"
        )
    return path


def shipped_model_hash(method: Method, robot: str) -> str:
    """The model hash a row records for ``method``'s shipped files on the robot called
    ``robot``: :func:`cbfinc.infra.provenance.files_hash` of its artefacts, in order.

    Raises:
        InvalidInputError: the robot has no profile, or a shipped file does not exist.
    """
    from cbfinc.infra.provenance import files_hash

    return files_hash(shipped_artefact(method, a, robot) for a in method.artefacts)


def load_artefacts(method: Method, robot: Robot,
                   paths: Mapping[str, str | os.PathLike] | None = None) -> dict[str, Any]:
    """Load the artefacts ``method`` needs for ``robot``, by artefact name.

    Args:
        paths: files to use instead of the robot's shipped ones, by artefact name.

    Raises:
        InvalidInputError: a path for an artefact the method does not use, or a shipped file
            that does not exist.
    """
    paths = dict(paths or {})
    unused = sorted(set(paths) - set(method.artefact_names))
    if unused:
        raise InvalidInputError(f"artefacts: method {method.name} uses "
                                f"{', '.join(method.artefact_names) or 'none'}, got {unused}")
    return {a.name: a.load(robot, Path(paths[a.name]) if a.name in paths
                           else shipped_artefact(method, a, robot.name))
            for a in method.artefacts}


def make_steer(name: str, robot: Robot, world: CollisionWorld, *,
               artefacts: Mapping[str, Any] | None = None, settings: Any = None,
               observation: Observation | None = None) -> Steer:
    """The steer of RRT method ``name`` for ``robot`` in ``world``.

    Args:
        artefacts: the method's loaded artefacts by name (None: load the shipped ones).
        settings: the method's settings object (None: its defaults).
        observation: the observation model (None: the method's own).

    Raises:
        InvalidInputError: an unknown method, an expert, or settings of another type.
    """
    method = _rrt_method(name)
    method.check_settings(settings)
    if artefacts is None:
        artefacts = load_artefacts(method, robot)
    return _recipe(method).build_steer(robot, world, artefacts,
                                       method.settings_for(robot.name, settings), observation)


def make_controller(name: str, robot: Robot, *, artefacts: Mapping[str, Any] | None = None,
                    settings: Any = None) -> Controller:
    """The stand-alone controller of RRT method ``name`` (what its steer rolls out).

    Raises:
        InvalidInputError: an unknown method, one without a controller, or bad settings.
    """
    method = _rrt_method_with(name, "build_controller", "one with a controller", settings)
    build = _recipe(method).build_controller
    assert build is not None  # _rrt_method_with refused a method without one
    if artefacts is None:
        artefacts = load_artefacts(method, robot)
    return build(robot, artefacts, method.settings_for(robot.name, settings))


def make_observation(name: str, world: CollisionWorld, *, settings: Any = None) -> Observation:
    """The observation model the controller of RRT method ``name`` consumes, in ``world``.

    Raises:
        InvalidInputError: an unknown method, one that observes nothing, or bad settings.
    """
    method = _rrt_method_with(name, "observation", "one that observes the scene", settings)
    observe = method.observation
    assert observe is not None  # _rrt_method_with refused a method without one
    return observe(world, settings)


def _rrt_method_with(name: str, field: str, what: str, settings: Any) -> Method:
    """RRT method ``name``, refused unless it has ``field`` and ``settings`` fit it."""
    method = _rrt_method(name)
    if getattr(method, field) is None:
        with_one = ", ".join(n for n, m in METHODS.items() if getattr(m, field) is not None)
        raise InvalidInputError(f"method: must be {what} ({with_one}), got {name!r}")
    method.check_settings(settings)
    return method


def _recipe(method: Method) -> SteerRecipe:
    """The steer recipe of a method :func:`_rrt_method` returned (an RRT method has one)."""
    assert method.steer is not None
    return method.steer


def _rrt_method(name: str) -> Method:
    method = get_method(name)
    if method.kind != "rrt-steer":
        rrt = ", ".join(n for n, m in METHODS.items() if m.kind == "rrt-steer")
        raise InvalidInputError(f"method: must be an RRT method ({rrt}), got {name!r}")
    return method

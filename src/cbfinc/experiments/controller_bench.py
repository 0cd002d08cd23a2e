"""Controller-only evaluation (paper Fig. 6): roll a controller out alone, no planner.

A *trial* is one (robot, setting, problem index, variant, seed): the variant's controller
(:mod:`.controller_variants`) is rolled out from the problem's start toward its goal
(:mod:`.controller_problems`) in the ``"static"`` or the ``"moving"`` scene (boxes at 0.03 m/s).

The episode, its protocol and the controller a variant rolls out are in
:mod:`.controller_episode` (re-exported here).

Runs are resumable and parallel like Table I: each finished trial is one fsynced line of
``<out>/rows.jsonl``; a rerun skips the trials the file holds, refuses rows of another
protocol, problem or model, and the file is rewritten sorted at the end.
"""

from __future__ import annotations

import json
import math
import os
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from cbfinc import files
from cbfinc._checks import optional_count, seed_list
from cbfinc.errors import FileFormatError, InvalidInputError
from cbfinc.experiments.controller_episode import (
    EpisodeProtocol,
    perturbed_start,
    run_episode,
    trial_controller,
)
from cbfinc.experiments.controller_problems import (
    SCENE_SETTINGS,
    ControllerProblem,
    ControllerProblemSet,
    load_shipped_controller_problems,
)
from cbfinc.experiments.controller_variants import (
    VARIANT_NAMES,
    check_variants,
    default_variants,
    get_variant,
)
from cbfinc.infra.executor import ExecutorSettings, Job
from cbfinc.infra.provenance import git_revision
from cbfinc.infra.resumable import (
    ResumableRun,
    RowsFile,
    WorkerCache,
    absolute_folder,
    check_model_hash,
    limited_sizes,
    run_resumable,
    trial_errors,
)
from cbfinc.infra.row_keys import row_key
from cbfinc.infra.row_schema import PROVENANCE_FIELDS, Field, RowSchema, Rule, exactly_when
from cbfinc.robots import robot_names

ROWS_FILE = "rows.jsonl"
ROW_FORMAT = "cbfinc.controller_row"
ROW_VERSION = 1
#: Row fields measured on the clock (differ between two runs of the same trial).
TIMING_FIELDS = ("online_time", "online_time_per_step", "wall_time", "finished_utc")


# ---------------------------------------------------------------------------------- settings
class ControllerTrial(NamedTuple):
    """One roll-out of the benchmark; also the key of its row."""

    robot: str
    setting: str
    index: int  # type: ignore[assignment]  # shadows tuple.index: the rows' own name
    variant: str
    seed: int


#: The trial a (validated) row belongs to.
trial_key = row_key(ControllerTrial)


def row_order(trial: ControllerTrial) -> tuple:
    """Sort key: problem index, seed, robot, setting, variant (the order trials run in)."""
    return (trial.index, trial.seed, trial.robot, SCENE_SETTINGS.index(trial.setting)
            if trial.setting in SCENE_SETTINGS else 99, trial.setting,
            VARIANT_NAMES.index(trial.variant) if trial.variant in VARIANT_NAMES else 99,
            trial.variant)


def _names(value: Any, field_name: str, choices: Sequence[str]) -> tuple[str, ...]:
    items = (value,) if isinstance(value, str) else tuple(value)
    if not items:
        raise InvalidInputError(f"{field_name}: must name at least one, got none")
    for item in items:
        if item not in choices:
            raise InvalidInputError(f"{field_name}: must be one of {', '.join(choices)}, got "
                                    f"{item!r}")
    if len(set(items)) != len(items):
        raise InvalidInputError(f"{field_name}: must not repeat a value, got {list(items)}")
    return items


@dataclass(frozen=True)
class ControllerBenchSettings:
    """What a controller-only run covers.

    Attributes:
        robots: robot names.
        scenes: Fig. 6 settings, ``"static"`` and/or ``"moving"``.
        variants: variant names (None: every variant this build can run, see
            :func:`~.controller_variants.default_variants`); a variant is run only for the
            robots its method supports and in its own ``scene_settings``.
        seeds: trial seeds (integers >= 0); the paper averages over 3.
        limit: only the first ``limit`` problems of each set (None: all).
        protocol: the episode's numbers.
        problem_dir: folder of ``{robot}.npz`` controller sets (None: the shipped ones).
    """

    robots: tuple[str, ...] = ("magician", "panda")
    scenes: tuple[str, ...] = SCENE_SETTINGS
    variants: tuple[str, ...] | None = None
    seeds: tuple[int, ...] = (0, 1, 2)
    limit: int | None = None
    protocol: EpisodeProtocol = field(default_factory=EpisodeProtocol)
    problem_dir: str | None = None

    def __post_init__(self) -> None:
        from cbfinc.robots import robot_names

        robots = _names(self.robots, "robots", robot_names())
        object.__setattr__(self, "robots", robots)
        object.__setattr__(self, "scenes", _names(self.scenes, "settings", SCENE_SETTINGS))
        if self.variants is None:
            variants = default_variants(robots)
        else:
            variants = check_variants(_names(self.variants, "methods", VARIANT_NAMES), robots)
        object.__setattr__(self, "variants", variants)
        object.__setattr__(self, "seeds", seed_list(self.seeds))
        object.__setattr__(self, "limit", optional_count(self.limit, "limit"))
        if not isinstance(self.protocol, EpisodeProtocol):
            raise InvalidInputError(f"protocol: must be an EpisodeProtocol, got "
                                    f"{type(self.protocol).__name__}")
        if self.problem_dir is not None and not Path(self.problem_dir).is_dir():
            raise InvalidInputError(f"problem_dir: must be a folder, got {self.problem_dir!r}")


def order_trials(settings: ControllerBenchSettings, set_sizes: Mapping[str, int]
                 ) -> list[ControllerTrial]:
    """All trials, problem index outermost (then seed, robot, setting, variant): a run
    stopped early holds the same first problems for every variant and seed."""
    trials = []
    for index in range(max(set_sizes.values(), default=0)):
        for seed in settings.seeds:
            for robot in settings.robots:
                if index >= set_sizes.get(robot, 0):
                    continue
                for setting in settings.scenes:
                    for name in settings.variants or ():  # () never: __post_init__ fills it
                        v = get_variant(name)
                        if v.supports(robot) and setting in v.scene_settings:
                            trials.append(ControllerTrial(robot, setting, index, name, seed))
    return trials


def problem_hash(problem: ControllerProblem) -> str:
    """A short fingerprint of a problem's start, goal and boxes (to catch a changed set)."""
    import hashlib

    h = hashlib.sha1()
    for a in (problem.start, problem.goal, problem.scene.centers, problem.scene.half_extents):
        h.update(np.ascontiguousarray(a, dtype=float).tobytes())
    for b in problem.scene.boxes:
        h.update(np.asarray(b.quat_wxyz, dtype=float).tobytes())
    h.update(f"{problem.speed!r}{problem.scene.floor}".encode())
    return h.hexdigest()[:16]


def model_hashes(settings: ControllerBenchSettings) -> dict[tuple[str, str], str]:
    """The hashes of the trained files each (robot, variant) uses (``+``-joined).

    Raises:
        InvalidInputError: a shipped file is missing.
    """
    from cbfinc.methods import get_method
    from cbfinc.methods.registry import shipped_model_hash

    out = {}
    for name in settings.variants or ():  # () never: __post_init__ fills it
        v = get_variant(name)
        method = get_method(v.method)
        for robot in settings.robots:
            if method.artefacts and v.supports(robot):
                out[(robot, name)] = shipped_model_hash(method, robot)
    return out


# ---------------------------------------------------------------------------------- one trial
def run_trial(trial: ControllerTrial, problem: ControllerProblem, robot, protocol:
              EpisodeProtocol, *, artefacts: Mapping[str, Any] | None = None,
              model_hash: str | None = None, git_rev: str | None = None,
              problem_digest: str | None = None) -> dict[str, Any]:
    """Roll out ``trial`` on ``problem`` and return its JSON-compatible row (docs/formats.md,
    "Controller-only rows")."""
    from cbfinc.geometry.world import CollisionWorld

    t0 = time.perf_counter()
    variant = get_variant(trial.variant)
    world = CollisionWorld(robot, problem.scene_at(trial.setting))
    controller, observation = trial_controller(variant.method, robot, world,
                                               artefacts=artefacts, settings=variant.settings(),
                                               filter_tweak=variant.filter_tweak,
                                               sensor=variant.sensor)
    rng_seed = [int(trial.seed), int(trial.index)]
    rng = np.random.default_rng(rng_seed)
    start = perturbed_start(world, problem.start, protocol, rng)
    ep = run_episode(world, controller, observation, start, problem.goal, protocol, rng)
    wall = time.perf_counter() - t0
    makespan_steps = ep.steps if ep.success else None
    return {
        "format": ROW_FORMAT, "version": ROW_VERSION,
        "robot": trial.robot, "setting": trial.setting, "index": int(trial.index),
        "problem_id": problem.problem_id, "variant": trial.variant, "method": variant.method,
        "seed": int(trial.seed), "rng_seed": rng_seed,
        "success": ep.success, "reached": ep.reached, "collided": ep.collided,
        "first_collision_step": ep.first_collision_step, "steps": ep.steps,
        "sim_steps": ep.sim_steps, "n_states": ep.n_states, "n_unsafe": ep.n_unsafe,
        "safe_fraction": ep.safe_fraction,
        "makespan_steps": makespan_steps,
        "makespan": makespan_steps * protocol.control_dt if makespan_steps is not None else None,
        # null without obstacles (inf is no JSON number)
        "min_clearance": ep.min_clearance if math.isfinite(ep.min_clearance) else None,
        "final_goal_distance": ep.final_goal_distance,
        "start_offset": float(np.max(np.abs(start - problem.start))),
        "active_fraction": ep.active_fraction,
        "online_time": ep.online_time,
        "online_time_per_step": ep.online_time / ep.steps if ep.steps else 0.0,
        "wall_time": wall,
        "protocol": protocol.to_dict(),
        "problem_hash": problem_digest or problem_hash(problem),
        "model_hash": model_hash, "git_rev": git_rev,
        "finished_utc": datetime.now(UTC).isoformat(timespec="seconds"),
    }


# Per-process cache of robots, problem sets and artefacts (filled lazily by _run_cached).
_CACHE = WorkerCache()


def _init_worker(problem_dir: str | None, protocol: EpisodeProtocol, git_rev: str | None,
                 hashes: dict[tuple[str, str], str]) -> None:
    _CACHE.reset(problem_dir=problem_dir, protocol=protocol, git_rev=git_rev, hashes=hashes)


def _run_cached(trial: ControllerTrial) -> dict[str, Any]:
    from cbfinc.methods import get_method, load_artefacts
    from cbfinc.robots import load_robot

    c, v = _CACHE, _CACHE.values
    with trial_errors(f"{trial.robot}/{trial.setting}#{trial.index} {trial.variant} "
                      f"seed {trial.seed}"):
        robot = c.get("robots", trial.robot, lambda: load_robot(trial.robot))
        problems = c.get("sets", trial.robot, lambda: load_shipped_controller_problems(
            trial.robot, v["problem_dir"]))
        variant = get_variant(trial.variant)
        artefacts = c.get("artefacts", (trial.robot, variant.method),
                          lambda: load_artefacts(get_method(variant.method), robot))
        problem = problems[trial.index]
        digest = c.get("digests", (trial.robot, trial.index), lambda: problem_hash(problem))
        return run_trial(trial, problem, robot, v["protocol"], artefacts=artefacts,
                         model_hash=v["hashes"].get((trial.robot, trial.variant)),
                         git_rev=v["git_rev"], problem_digest=digest)


# ---------------------------------------------------------------------------------- rows
def _fields() -> tuple[Field, ...]:
    """The fields of a controller row, in the order they are checked and documented."""

    def count(name: str, doc: str, low: int = 0, nullable: bool = False) -> Field:
        return Field(name, "int", doc, low=low, nullable=nullable)

    def number(name: str, doc: str, low: float | None = 0.0, nullable: bool = False) -> Field:
        return Field(name, "float", doc, low=low, nullable=nullable)

    return (
        Field("robot", "choice", "the robot", choices=robot_names),
        Field("setting", "choice", "the scene", choices=SCENE_SETTINGS),
        count("index", "problem index in the set"),
        Field("problem_id", "str", "the problem's id (`c000123`)"),
        Field("variant", "choice", "the controller variant", choices=VARIANT_NAMES),
        Field("method", "str", "the registered method of the variant"),
        count("seed", "trial seed"),
        Field("rng_seed", "int_list", "`[seed, index]`", low=0),
        Field("success", "bool", "goal reached with no unsafe state before"),
        Field("reached", "bool", "goal reached at all"),
        Field("collided", "bool", "some visited state unsafe"),
        count("first_collision_step", "sim step (1/120 s) of the first unsafe state",
              nullable=True),
        count("steps", "control steps run"),
        count("sim_steps", "sim steps run"),
        count("n_states", "sim states visited (start included, `sim_steps + 1`)", low=1),
        count("n_unsafe", "unsafe states visited"),
        number("safe_fraction", "`1 - n_unsafe / n_states` (per-state safety)"),
        count("makespan_steps", "control steps to the goal", nullable=True),
        number("makespan", "time to the goal [s]", nullable=True),
        number("min_clearance", "smallest scene signed distance over the visited states [m] "
               "(negative: penetration; null: no obstacle or floor)", low=None, nullable=True),
        number("final_goal_distance", "‖q − goal‖₂ at the end [rad]"),
        number("start_offset", "max-norm of the seed's start perturbation [rad]"),
        number("active_fraction", "share of control steps where the filter changed the "
               "command"),
        number("online_time", "observation + controller time [s]"),
        number("online_time_per_step", "the same per control step [s]"),
        number("wall_time", "the whole trial [s]"),
        Field("protocol", "object", "the episode's numbers: horizon, goal_tolerance, "
              "collision_margin, start_noise, action_noise, stop_at_collision, sim_dt, "
              "control_dt"),
        *PROVENANCE_FIELDS,
    )


#: The ``cbfinc.controller_row`` v1 schema (docs/formats.md, "Controller-only rows").
ROW_SCHEMA: RowSchema[ControllerTrial] = RowSchema(
    ROW_FORMAT, ROW_VERSION, _fields(), trial_key, row_order, rules=(
        Rule("n_unsafe", "<= n_states", lambda r: r["n_unsafe"] <= r["n_states"]),
        Rule("success", "reached and not collided",
             lambda r: r["success"] == (r["reached"] and not r["collided"])),
        Rule("first_collision_step", "set exactly when collided",
             lambda r: r["collided"] == (r["first_collision_step"] is not None)),
        exactly_when("makespan"), exactly_when("makespan_steps"),
    ))

#: The validated rows of a ``rows.jsonl`` (or ``.jsonl.gz``), sorted by trial.
read_rows = ROW_SCHEMA.read


def _check_resume(path: Path, rows: Sequence[Mapping[str, Any]],
                  settings: ControllerBenchSettings, sets: Mapping[str, ControllerProblemSet],
                  hashes: Mapping[tuple[str, str], str]) -> None:
    """Refuse to mix rows of another protocol, problem or model into one file."""
    protocol = settings.protocol.to_dict()
    digests: dict[tuple[str, int], str] = {}
    hint = "; use another --out folder"
    for row in rows:
        what = (f"{path}: the row of {row['robot']}/{row['setting']}#{row['index']} "
                f"{row['variant']} seed {row['seed']}")
        if row["protocol"] != protocol:
            raise FileFormatError(f"{what} used protocol {json.dumps(row['protocol'])}, this "
                                  f"run uses {json.dumps(protocol)}{hint}")
        ps = sets.get(row["robot"])
        if ps is not None and row["index"] < len(ps):
            key = (row["robot"], int(row["index"]))
            if key not in digests:
                digests[key] = problem_hash(ps[row["index"]])
            if row["problem_hash"] != digests[key]:
                raise FileFormatError(f"{what} is of another problem set{hint}")
        check_model_hash(row, hashes.get((row["robot"], row["variant"])), what, hint)


# ---------------------------------------------------------------------------------- the run
@dataclass(frozen=True)
class ControllerBenchRun(ResumableRun):
    """What :func:`run_controller_bench` did (:class:`~.resumable.ResumableRun`); ``set_sizes``
    are the problems used per robot."""


#: The controller-only rows file: ``<out>/rows.jsonl``, one row per trial.
CONTROLLER_ROWS = RowsFile(ROWS_FILE, read_rows, trial_key, row_order)


def run_controller_bench(settings: ControllerBenchSettings, out_dir: str | os.PathLike,
                         progress: bool = True, executor: ExecutorSettings | None = None
                         ) -> ControllerBenchRun:
    """Run every trial of ``settings`` not yet in ``out_dir/rows.jsonl``, appending its row.

    Raises:
        OutputLockedError: another live run writes into ``out_dir``.
        InvalidInputError: no trial to run, or a needed model is missing.
        FileFormatError: a problem set is missing or malformed, or the rows file holds a bad
            row or rows of another protocol, problem or model.
    """
    t0 = time.perf_counter()
    out = files.as_path(out_dir, "out")
    hashes = model_hashes(settings)
    sets = {r: load_shipped_controller_problems(r, settings.problem_dir)
            for r in settings.robots}
    sizes = limited_sizes(sets, settings.limit)
    trials = order_trials(settings, sizes)
    if not trials:
        raise InvalidInputError(
            f"methods: none of {', '.join(settings.variants or ()) or 'the variants'} runs in "
            f"setting {', '.join(settings.scenes)} for robot {', '.join(settings.robots)}")
    job = Job(_run_cached, _init_worker,
              (absolute_folder(settings.problem_dir), settings.protocol, git_revision(),
               dict(hashes)),
              desc="controller trials")
    return run_resumable(
        job, trials, out, CONTROLLER_ROWS,
        check_resume=lambda path, rows: _check_resume(path, rows, settings, sets, hashes),
        executor=executor, progress=progress, started=t0, run_type=ControllerBenchRun,
        set_sizes=sizes)

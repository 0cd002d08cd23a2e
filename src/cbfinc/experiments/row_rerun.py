"""Re-running one shipped row through the code path that wrote it (for
:mod:`cbfinc.experiments.row_regression`).

* a Table I row (the families' included): :func:`cbfinc.experiments.table1_trials.run_trial`;
* an arena row: :func:`cbfinc.experiments.arena.run_trial`, after one untimed warm-up plan per
  (robot, method) in the process, as the arena's workers do;
* a controller-only row: :func:`cbfinc.experiments.controller_bench.run_trial`.

Before a row is re-run, its problem (``problem_id``, ``problem_hash``) and its model
(``model_hash``) are compared with today's shipped ones, by the hash functions the benchmarks
themselves use; a row whose inputs changed is not re-run (its reasons are returned).
Robots, problem sets, trained artefacts and hashes are cached per process.
"""

from __future__ import annotations

from collections.abc import Mapping
from functools import cache
from typing import Any


# Per-process caches (one worker re-runs many rows of the same robots, sets and models).
@cache
def _robot(name: str):
    from cbfinc.robots import load_robot

    return load_robot(name)


@cache
def _table1_set(robot: str, difficulty: str):
    from cbfinc.experiments.table1_trials import load_table1_problem_set

    return load_table1_problem_set(robot, difficulty)


@cache
def _controller_set(robot: str):
    from cbfinc.experiments.controller_problems import load_shipped_controller_problems

    return load_shipped_controller_problems(robot)


@cache
def _artefacts(method: str, robot: str) -> dict[str, Any] | None:
    from cbfinc.methods import get_method, load_artefacts

    m = get_method(method)
    return load_artefacts(m, _robot(robot)) if m.artefacts else None


@cache
def _planner_model_hash(method: str, robot: str) -> str | None:
    """Today's model hash of a Table I / arena method (the benchmarks' own function)."""
    from types import SimpleNamespace

    from cbfinc.experiments.table1_trials import check_models

    return check_models(SimpleNamespace(methods=(method,), robots=(robot,))).get((robot, method))


@cache
def _controller_model_hash(variant: str, robot: str) -> str | None:
    from cbfinc.experiments.controller_bench import ControllerBenchSettings, model_hashes

    settings = ControllerBenchSettings(robots=(robot,), variants=(variant,), seeds=(0,))
    return model_hashes(settings).get((robot, variant))


@cache
def _arena_warm(robot: str, method: str, difficulty: str, validator: str) -> bool:
    """One untimed plan per (robot, method) before the first timed one (as the arena's
    workers do): compilation and model loading are not charged to a re-run's clock."""
    from cbfinc.experiments.arena import ArenaTrial, run_trial

    run_trial(ArenaTrial(robot, 0, method, 0), _table1_set(robot, difficulty)[0], _robot(robot),
              difficulty=difficulty, budgets=(0.2,), validator=validator,
              artefacts=_artefacts(method, robot))
    return True


def _inputs(row: Mapping[str, Any], problem, digest: str, model_now: str | None) -> list[str]:
    """Why a row's problem (id, ``digest``: today's problem hash) or model (``model_now``:
    today's model hash) is not today's; empty if both are."""
    out = []
    if problem.problem_id != row["problem_id"] or digest != row["problem_hash"]:
        out.append(f"problem: the row's {row['problem_id']} ({row['problem_hash']}) is not "
                   f"today's {problem.problem_id} ({digest})")
    if model_now != row.get("model_hash"):
        out.append(f"model_hash: the row's {row.get('model_hash')} is not today's {model_now}")
    return out


def _planner_problem(row: Mapping[str, Any]) -> tuple[list[str], Any]:
    """``(why not, problem)`` of a Table I or arena row: its problem of today's shipped set, or
    why its inputs are not today's (then no problem)."""
    ps = _table1_set(row["robot"], row["difficulty"])
    if row["index"] >= len(ps):
        return [f"problem: index {row['index']} beyond today's set of {len(ps)}"], None
    problem = ps[row["index"]]
    from cbfinc.experiments.table1_trials import problem_hash

    bad = _inputs(row, problem, problem_hash(problem),
                  _planner_model_hash(row["method"], row["robot"]))
    return bad, None if bad else problem


def _rerun_table1(row: Mapping[str, Any]) -> tuple[list[str], dict[str, Any] | None]:
    from cbfinc.experiments.table1_rows import Trial
    from cbfinc.experiments.table1_trials import run_trial

    bad, problem = _planner_problem(row)
    if bad:
        return bad, None
    trial = Trial(row["robot"], row["difficulty"], row["index"], row["method"], row["seed"])
    return [], run_trial(trial, problem, _robot(row["robot"]), validator=row["validator"],
                         artefacts=_artefacts(row["method"], row["robot"]),
                         model_hash=row.get("model_hash"))


def _rerun_arena(row: Mapping[str, Any]) -> tuple[list[str], dict[str, Any] | None]:
    from cbfinc.experiments.arena import ArenaTrial, run_trial

    bad, problem = _planner_problem(row)
    if bad:
        return bad, None
    _arena_warm(row["robot"], row["method"], row["difficulty"], row["validator"])
    trial = ArenaTrial(row["robot"], row["index"], row["method"], row["seed"])
    return [], run_trial(trial, problem, _robot(row["robot"]), difficulty=row["difficulty"],
                         budgets=row["budgets"], validator=row["validator"],
                         artefacts=_artefacts(row["method"], row["robot"]))


def _rerun_controller(row: Mapping[str, Any]) -> tuple[list[str], dict[str, Any] | None]:
    from cbfinc.experiments.controller_bench import (
        ControllerTrial,
        EpisodeProtocol,
        problem_hash,
        run_trial,
    )

    ps = _controller_set(row["robot"])
    if row["index"] >= len(ps):
        return [f"problem: index {row['index']} beyond today's set of {len(ps)}"], None
    problem = ps[row["index"]]
    bad = _inputs(row, problem, problem_hash(problem),
                  _controller_model_hash(row["variant"], row["robot"]))
    if bad:
        return bad, None
    trial = ControllerTrial(row["robot"], row["setting"], row["index"], row["variant"],
                            row["seed"])
    return [], run_trial(trial, problem, _robot(row["robot"]), EpisodeProtocol(**row["protocol"]),
                         artefacts=_artefacts(row["method"], row["robot"]))


_RERUN = {"table1": _rerun_table1, "arena": _rerun_arena, "controller": _rerun_controller}


def rerun(kind: str, row: Mapping[str, Any]) -> tuple[list[str], dict[str, Any] | None]:
    """Re-run one validated shipped row of ``kind`` (``"table1"``, ``"arena"``,
    ``"controller"``) through the function that wrote it.

    Returns:
        ``(inputs, new_row)``: why the row's inputs (problem, model) are not today's, with
        ``new_row`` None; or ``([], the row today's code writes)``.
    """
    return _RERUN[kind](row)

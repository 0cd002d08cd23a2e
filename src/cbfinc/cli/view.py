"""``cbfinc view``: the interactive 3-D viewer of a run folder, a problem, or a Table I row.

Three sources (exactly one):

* ``RUN_DIR`` - a folder ``cbfinc plan`` wrote (its view.npz, scene.json and summary.json);
* ``--robot R --problem easy:N|hard:N`` - a shipped problem: its start and goal, or with
  ``--planner M [--seed S]`` a plan of it (made now, deterministic per seed);
* ``--row FILE:LINE`` - line LINE (1-based) of a Table I row file (``.jsonl`` or
  ``.jsonl.gz``): its (robot, difficulty, index, method, seed) planned again the way Table I
  plans it (``rng_seed``, the row's validator, the paper's goal-region criterion).

The viewer runs until Ctrl-C (or ``--duration`` seconds) and opens the system browser unless
``--no-browser``.
"""

from __future__ import annotations

import argparse
import dataclasses
import re
import time
from pathlib import Path

from cbfinc.cli._args import _check_seed, _parse_problem, _shown
from cbfinc.errors import FileFormatError, InvalidInputError


def _shipped(robot_name: str, spec: str):
    from cbfinc.planning.problem import shipped_problem

    return shipped_problem(robot_name, *_parse_problem(spec))


def _planned(robot, problem, method: str, *, title: str, seed, validator: str = "certified",
             goal_criterion: str = "exact"):
    """(scene, Recording, PlanResult) of a plan of ``problem`` made now."""
    from cbfinc.geometry import CollisionWorld
    from cbfinc.methods.planner import plan
    from cbfinc.view.plan_report import finish_plan
    from cbfinc.view.recording import record_plan, record_still

    world = CollisionWorld(robot, problem.scene)
    res = plan(robot, world, problem.start, problem.goal, method=method, seed=seed,
               validator=validator, goal_criterion=goal_criterion)
    if res.path is None:  # start and goal, with the tree the search grew
        rec = record_still(robot, world, [problem.start, problem.goal],
                           title=f"{title}: not solved (start, then goal)")
        if res.tree is not None:
            rec = dataclasses.replace(rec, tree_states=res.tree.states,
                                      tree_parent=res.tree.parent)
        return problem.scene, rec, res
    out = finish_plan(world, res.path, res.summary(), res)
    rec = record_plan(robot, world, out.traj30, title=title, clearance=out.clearance,
                      path=res.path, path_h=res.path_h, path_correction=res.path_correction,
                      tree=res.tree, goal=problem.goal)
    return problem.scene, rec, res


def _from_run_dir(folder: Path):
    from cbfinc import files
    from cbfinc.robots import load_robot, robot_names
    from cbfinc.robots.robot_profile import load_profile, register_profile
    from cbfinc.scene import load_scene
    from cbfinc.view.recording import load_recording

    if not folder.is_dir():
        raise InvalidInputError(f"RUN_DIR: {folder} is not a folder")
    summary = files.read_json(folder / "summary.json", "summary")
    if not isinstance(summary, dict):
        raise FileFormatError(f"summary {folder / 'summary.json'}: must be a JSON object, got "
                              f"{type(summary).__name__}")
    if not (folder / "view.npz").is_file():
        raise InvalidInputError(
            f"RUN_DIR: {folder} holds no view.npz (no path was found, or it was written by an "
            "older cbfinc: plan again)")
    rec = load_recording(folder / "view.npz")
    name = summary.get("robot", rec.robot)
    if isinstance(summary.get("robot_folder"), str):  # planned with --robot FOLDER
        register_profile(load_profile(summary["robot_folder"]))
    if name not in robot_names() or name != rec.robot:
        raise FileFormatError(f"summary {folder / 'summary.json'}: robot: must be the "
                              f"recording's {rec.robot!r}, got {_shown(str(name))}")
    robot = load_robot(name)
    if rec.states.shape[1] != robot.n_dof or rec.tree_states.shape[1] != robot.n_dof:
        raise FileFormatError(f"recording {folder / 'view.npz'}: states must have "
                              f"{robot.n_dof} joints for {name}, got {rec.states.shape[1]}")
    return robot, load_scene(folder / "scene.json"), rec


#: ``--row``'s ``FILE:LINE``: LINE of at most 9 ASCII digits ("²".isdigit() is true too).
_ROW_RE = re.compile(r"(.+):([0-9]{1,9})", re.DOTALL)


def _read_row(spec: str) -> dict:
    """Line LINE of ``--row FILE:LINE``, read and validated by the reader of ``bench table1``
    (the Table I schema's :meth:`~cbfinc.infra.row_schema.RowSchema.read_line`)."""
    from cbfinc.experiments.table1_rows import ROW_SCHEMA

    m = _ROW_RE.fullmatch(spec)
    if m is None or int(m.group(2)) < 1:
        raise InvalidInputError(f"--row: must be FILE:LINE (LINE from 1, at most 9 ASCII "
                                f"digits), got {_shown(spec)}")
    return ROW_SCHEMA.read_line(m.group(1), int(m.group(2)))


def _from_row(spec: str | dict):
    from cbfinc.robots import load_robot

    row = _read_row(spec) if isinstance(spec, str) else spec
    robot = load_robot(row["robot"])
    problem = _shipped(robot.name, f"{row['difficulty']}:{row['index']}")
    if problem.problem_id != row["problem_id"]:
        raise InvalidInputError(f"--row: the row's problem {row['problem_id']} is not the "
                                f"shipped {row['difficulty']}:{row['index']} "
                                f"({problem.problem_id})")
    title = (f"{row['problem_id']}: {row['method']}, seed {row['seed']} (Table I row: "
             f"{'solved' if row['success'] else 'failed'}, {row['explored_nodes']} explored)")
    scene, rec, res = _planned(robot, problem, row["method"], title=title,
                               seed=row["rng_seed"], validator=row.get("validator", "discrete"),
                               goal_criterion="region")
    print(f"re-planned: {'solved' if res.success else 'failed'}, {res.explored_nodes} explored "
          f"(the row: {'solved' if row['success'] else 'failed'}, {row['explored_nodes']})")
    return robot, scene, rec


def check_sources(args: argparse.Namespace) -> None:
    """Refuse a command line without exactly one source (before anything is started)."""
    given = [args.run_dir is not None, args.problem is not None, args.row is not None]
    if sum(given) != 1:
        raise InvalidInputError("give one of RUN_DIR, --problem (with --robot) or --row")
    if args.planner is not None and args.problem is None:
        raise InvalidInputError("--planner goes with --problem")


def resolve_view(args: argparse.Namespace, row: dict | None = None):
    """(robot, scene, Recording) of the command's one source (``row``: the ``--row`` line,
    if already read)."""
    from cbfinc.geometry import CollisionWorld
    from cbfinc.robots import load_robot
    from cbfinc.view.recording import record_still

    check_sources(args)
    if args.run_dir is not None:
        return _from_run_dir(Path(args.run_dir))
    if args.row is not None:
        return _from_row(args.row if row is None else row)
    robot = load_robot(args.robot)  # a name or a robot folder
    problem = _shipped(robot.name, args.problem)
    if args.planner is None:
        world = CollisionWorld(robot, problem.scene)
        rec = record_still(robot, world, [problem.start, problem.goal],
                           title=f"{problem.problem_id}: start, then goal")
        return robot, problem.scene, rec
    from cbfinc.methods import METHODS

    if args.planner not in METHODS:
        raise InvalidInputError(f"--planner: must be one of {', '.join(METHODS)}, got "
                                f"{_shown(args.planner)}")
    _check_seed(args.seed)
    scene, rec, _ = _planned(robot, problem, args.planner, seed=args.seed,
                             title=f"{problem.problem_id}: {args.planner}, seed {args.seed}")
    return robot, scene, rec


def _cmd_view(args: argparse.Namespace) -> int:
    from cbfinc.view.viewer import PlanViewer, server_url, start_server

    check_sources(args)
    # a bad row is refused before any thread starts (it is one line of a file: quick to read)
    row = _read_row(args.row) if args.row is not None else None
    # then the server: the browser loads viser's client while the recording is read (or
    # planned) and the scene is built; the scene appears when it is ready
    server = start_server(args.host, args.port)
    try:
        url = server_url(server)
        print(f"viewer at {url} (Ctrl-C to stop)", flush=True)
        if not args.no_browser:
            import webbrowser

            webbrowser.open(url)
        robot, scene, rec = resolve_view(args, row)
        viewer = PlanViewer(robot, scene, rec, server=server)
    except BaseException:
        server.stop()
        raise
    try:
        if args.duration is not None:
            time.sleep(args.duration)
        else:
            while True:
                time.sleep(3600)
    except KeyboardInterrupt:
        print("viewer stopped")
    finally:
        viewer.close()
    return 0


#: Longest ``--duration`` [s] (a year): time.sleep overflows far beyond it.
_MAX_DURATION = 365 * 86400.0


def _duration_arg(text: str) -> float:
    """An argparse ``type=``: seconds in [0, :data:`_MAX_DURATION`]."""
    from cbfinc.cli._args import _float_arg

    value = _float_arg(text)
    if not 0.0 <= value <= _MAX_DURATION:
        raise argparse.ArgumentTypeError(f"must be seconds in [0, {_MAX_DURATION:g}], got "
                                         f"{_shown(text)}")
    return value


def register(sub) -> None:
    """The ``view`` subcommand."""
    from cbfinc.cli._args import _nonempty_arg, _port_arg, _seed_arg

    v = sub.add_parser("view", help="interactive 3-D viewer (browser) of a run folder, a "
                       "problem or a Table I row")
    v.add_argument("run_dir", nargs="?", default=None, metavar="RUN_DIR",
                   help="a folder written by cbfinc plan")
    v.add_argument("--robot", default="panda",
                   help="panda (default), magician or a robot folder")
    v.add_argument("--problem", default=None,
                   help="a shipped problem: easy:N, hard:N or FAMILY:N (e.g. shelf:0)")
    v.add_argument("--planner", default=None, help="plan --problem with this method first")
    v.add_argument("--seed", type=_seed_arg, default=0, help="the planner's seed (default 0)")
    v.add_argument("--row", default=None, metavar="FILE:LINE",
                   help="re-plan and show a Table I row, e.g. data/table1_rows.jsonl.gz:12")
    v.add_argument("--host", type=_nonempty_arg, default="127.0.0.1",
                   help="address to listen on (default local; 0.0.0.0: every interface)")
    v.add_argument("--port", type=_port_arg, default=8080,
                   help="port (default 8080; 0: any free)")
    v.add_argument("--no-browser", action="store_true", help="do not open a browser")
    v.add_argument("--duration", type=_duration_arg, default=None, metavar="SECONDS",
                   help="stop after this many seconds (default: run until Ctrl-C)")
    v.set_defaults(func=_cmd_view)

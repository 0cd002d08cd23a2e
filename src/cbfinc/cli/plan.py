"""``cbfinc plan`` and ``cbfinc demo``: one planning problem, its files and its summary line."""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import math
import os
import sys
from collections.abc import Iterator
from pathlib import Path

from cbfinc.cli._args import _check_seed, _parse_problem, _parse_q, _shown
from cbfinc.errors import InvalidInputError


def _resolve_problem(args: argparse.Namespace):
    """(robot, scene, start, goal, label) from --problem or --scene/--start/--goal."""
    from cbfinc.cli._robot_arg import load_cli_robot
    from cbfinc.planning.problem import shipped_problem, shipped_problem_set_path
    from cbfinc.scene import load_scene

    robot = load_cli_robot(args)
    given = [x is not None for x in (args.scene, args.start, args.goal)]
    if args.problem is not None:  # '' is a bad id, not "no problem given"
        if any(given):
            raise InvalidInputError("give either --problem or --scene/--start/--goal, not both")
        # ASCII digits only: str.isdigit() accepts '²', which int() refuses
        diff, i = _parse_problem(args.problem)
        try:
            pr = shipped_problem(robot.name, diff, i)
        except InvalidInputError:
            n = _shipped_count(shipped_problem_set_path(robot.name, diff))
            raise InvalidInputError(
                f"--problem: index {i} out of range: the {robot.name} {diff} set has "
                f"{n} problems (0..{n - 1})"
            ) from None
        return robot, pr.scene, pr.start, pr.goal, pr.problem_id
    if not all(given):
        raise InvalidInputError("give --problem SET:N (easy, hard or a family such as shelf), "
                                "or all of --scene, --start, --goal")
    scene = load_scene(args.scene)
    start = robot.check_configuration(_parse_q(args.start, "--start"), "--start")
    goal = robot.check_configuration(_parse_q(args.goal, "--goal"), "--goal")
    return robot, scene, start, goal, Path(args.scene).stem


def _shipped_count(ref) -> int:
    """Number of problems in a shipped set (for the message of an index out of range)."""
    from importlib import resources

    from cbfinc import files

    with resources.as_file(ref) as p:
        return len(files.read_npz(p, "problem set")["problem_id"])


@contextlib.contextmanager
def locked_outputs(*folders: Path) -> Iterator[None]:
    """Hold the output lock (:func:`cbfinc.infra.output_lock.folder_lock`,
    ``<folder>/cbfinc.lock``, the lock of every run that writes a folder) of each of
    ``folders`` while the block runs, so that a second run into the same folder (a second
    ``plan``, a ``train`` whose model or logs go there, a ``bench``) stops at once with
    :class:`~cbfinc.infra.output_lock.OutputLockedError` (exit status 2, one line).

    A folder that :func:`cbfinc.files.replaced_folder` swaps keeps its lock in the old folder
    until the swap, when the run's writing is done. A folder that the lock had to create and
    that is still empty afterwards (the run failed before writing) is removed again.
    """
    from cbfinc.infra.output_lock import folder_lock

    unique = list(dict.fromkeys(Path(os.path.abspath(f)) for f in folders))
    created = [f for f in unique if not f.exists()]
    try:
        with contextlib.ExitStack() as stack:
            for folder in unique:
                stack.enter_context(folder_lock(folder))
            yield
    finally:
        for folder in created:
            with contextlib.suppress(OSError):
                folder.rmdir()  # only if empty


#: Upper bound of --max-nodes. A roll-out exploration keeps up to 180 simulated states in the
#: tree (about 10 kB for the Panda), so 10^5 explorations stay near 1 GB; the Python API
#: (``RrtSettings.max_explored``) has no such bound.
MAX_NODES = 100_000


def _plan(method: str, robot, world, start, goal, *, postprocess: bool = True,
          post_seed: int = 0, **options):
    """Plan with :func:`cbfinc.plan` to the exact goal in ``world`` (the command's one
    :class:`~cbfinc.geometry.CollisionWorld`: the endpoint checks, the planner, its dense
    re-check, post-processing and the clearance of the written trajectory all use it);
    ``options`` are :func:`cbfinc.plan`'s keywords.

    With ``postprocess`` (the default) a solved path is made executable by
    :func:`cbfinc.planning.postprocess.postprocess` (shortcuts validated by the same motion
    validator, toppra under the velocity and acceleration bounds, the control rate), seeded
    with ``post_seed``; the summary gets a ``postprocess`` entry with the length and duration
    before and after (or why it was skipped: a moving scene, a path that the validator
    rejects once post-processed). The planner's per-state read-outs (h, correction) belong to
    the raw path: for the post-processed one they are evaluated again with the same controller
    and observation (:func:`cbfinc.planning.postprocess.barrier_readouts`).

    Compilation of numba kernels during the timed plan (one that :func:`cbfinc.warmup.warm_up`
    did not reach) is measured and reported apart as ``compile_time_s``, and so is the loading
    of cached kernels (``kernel_load_time_s``: when the warm-up was skipped because numba's
    cache was warm); both stay inside ``planning_time``, which is what the clock saw.

    Returns (summary dict, Trajectory | None, PlanResult); the summary is
    :meth:`PlanResult.summary` with ``success`` false for an expert's path that fails its
    dense re-check (such a path is not a solution, and no trajectory is returned for it).
    """
    import dataclasses

    from cbfinc.methods.planner import make_validator, plan
    from cbfinc.warmup import CompileWatch

    scene = world.scene
    with CompileWatch(sys.stderr) as watch:
        res = plan(robot, world, start, goal, method=method, **options)
    summary = res.summary()
    if watch.compiled:
        summary["compile_time_s"] = watch.seconds
    if watch.load_seconds >= 0.001:  # a warm cache with the warm-up skipped: loaded in the plan
        summary["kernel_load_time_s"] = watch.load_seconds
    traj = res.path if res.success else None  # success: a valid path, for every planner
    if traj is not None and postprocess:
        if not scene.is_static:
            summary["postprocess"] = {"skipped": "moving scene (the raw path is written)"}
        elif robot.a_max is None:  # a URDF has no field for them: time the raw path only
            summary["postprocess"] = {"skipped": f"robot '{robot.name}' has no acceleration "
                                                 "bounds (the raw path is written)"}
        else:
            import numpy as np

            from cbfinc.errors import PlanningError
            from cbfinc.planning.postprocess import postprocess as run_postprocess

            validator = make_validator(world, options.get("validator", "certified"))
            try:
                post = run_postprocess(robot, validator, traj,
                                       rng=np.random.default_rng(post_seed))
            except PlanningError as exc:
                # a path the validator never checked (BIT*'s resolution-checked edges) can
                # fail the written-trajectory check: keep the planner's path, say why
                summary["postprocess"] = {"skipped": f"{exc} (the raw path is written)"}
            else:
                summary["postprocess"] = post.summary()
                traj = post.trajectory
                h = corr = None
                if res.path_h is not None:  # the steer has a barrier: evaluate it again
                    h, corr = _readouts(method, robot, world, traj, goal, options)
                res = dataclasses.replace(res, path=traj, path_h=h, path_correction=corr)
    return summary, traj, res


def _readouts(method: str, robot, world, traj, goal, options):
    """(T,) h and |u − u_nom| along the post-processed ``traj`` with the controller and
    observation of ``method``'s steer, built from the same model file and settings as the plan
    (:func:`cbfinc.planning.postprocess.barrier_readouts`); (None, None) for a method without
    a controller."""
    from cbfinc.methods.registry import (
        get_method,
        load_artefacts,
        make_controller,
        make_observation,
    )
    from cbfinc.planning.postprocess import barrier_readouts

    m = get_method(method)
    if m.build_controller is None:  # a steer without a controller records no read-outs
        return None, None
    model_path, settings = options.get("model_path"), options.get("settings")
    artefacts = options.get("artefacts") or load_artefacts(
        m, robot, {} if model_path is None else {m.artefact_names[0]: model_path})
    controller = make_controller(method, robot, artefacts=artefacts, settings=settings)
    observation = (None if m.observation is None
                   else make_observation(method, world, settings=settings))
    return barrier_readouts(controller, observation, traj, goal)


def _warm_readouts(methods, robot, start, goal, options):
    """``extra`` of :func:`cbfinc.warmup.warm_up`: the read-outs of a post-processed path
    (:func:`_readouts`) for each of ``methods``, on the segment start → goal (their
    observation and filter run outside the compiled roll-out: kernels of their own)."""
    from cbfinc.planning import Trajectory

    def run(world) -> None:
        import numpy as np

        traj = Trajectory(np.array([0.0, 1.0 / 30.0]), np.stack([start, goal]))
        for name in methods:
            _readouts(name, robot, world, traj, goal, options)

    return run


def _check_limits(args: argparse.Namespace) -> None:
    n = args.max_nodes
    if n is not None and not 1 <= n <= MAX_NODES:
        raise InvalidInputError(f"--max-nodes: must be an integer in 1..{MAX_NODES}, got {n}")
    tl = args.time_limit
    if tl is not None and not (math.isfinite(tl) and tl > 0):
        raise InvalidInputError(f"--time-limit: must be a number of seconds > 0, got {tl}")


#: Planners whose one query makes so few collision checks that numba's start-up (~0.9 s)
#: costs more than it saves: their process uses the bit-identical NumPy kernels.
_NUMPY_KERNEL_PLANNERS = frozenset({"rrt-line"})


def _choose_kernels(planner: str) -> None:
    """Select the NumPy geometry kernels for a short planner (see :mod:`cbfinc._numba`),
    unless ``CBFINC_KERNELS`` is set or the geometry is already imported. The variable is set
    only while :mod:`cbfinc.geometry` is imported (the kernels are chosen then), so that it
    leaks neither to child processes nor to later imports."""
    import os
    import sys

    from cbfinc._numba import ENV

    if (planner in _NUMPY_KERNEL_PLANNERS and ENV not in os.environ
            and "cbfinc.compiled.bound_kernels" not in sys.modules):
        os.environ[ENV] = "numpy"
        try:
            import cbfinc.methods.planner  # noqa: F401  (geometry, planning, control)
        finally:
            del os.environ[ENV]


def _cmd_plan(args: argparse.Namespace) -> int:
    from cbfinc.methods import METHODS
    from cbfinc.view.plan_report import prepare_out_dir

    _check_seed(args.seed)
    _check_limits(args)
    method = METHODS.get(args.planner)
    if method is None:
        raise InvalidInputError(f"--planner: must be one of {', '.join(METHODS)}, got "
                                f"{_shown(args.planner)}")
    # refuse what the method would silently ignore: an option given is an option meant
    rrt = method.kind == "rrt-steer"
    ignored = [flag for flag, given, used in (
        ("--max-nodes", args.max_nodes is not None, rrt),
        ("--model", args.model is not None, len(method.artefacts) == 1),
        ("--validator", args.validator != "certified", rrt),
        ("--observation", args.observation is not None, method.settings_type is not None
         and hasattr(method.settings_type, "observation"))) if given and not used]
    if ignored:
        raise InvalidInputError(
            f"{', '.join(ignored)} has no effect with --planner {args.planner}; leave it out"
        )
    out = Path(args.out_dir)
    prepare_out_dir(out)
    with locked_outputs(out):
        return _plan_into(args, method, out)


def _world_checked(robot, scene, start, goal):
    """The command's one :class:`~cbfinc.geometry.CollisionWorld`, after the planners' own
    start and goal checks in it (joint count, limits, collision at t = 0; the goal's
    collision only in a static scene, where it cannot clear later). Run before the warm-up so
    that a bad start or goal is one line, not a compilation first. Building the world and
    these checks are the first use of the geometry kernels: run it inside the warm-up's
    :class:`~cbfinc.warmup.CompileWatch`, so that a fresh install's compilation, which starts
    here, is announced by the warm-up's progress line.

    Raises:
        PlanningError, InvalidInputError: as the planner would.
    """
    from cbfinc.geometry import CollisionWorld
    from cbfinc.planning import check_endpoint

    world = CollisionWorld(robot, scene)
    check_endpoint(robot, world, start, "start")
    check_endpoint(robot, world, goal, "goal", check_collision=scene.is_static)
    return world


def _plan_into(args: argparse.Namespace, method, out: Path) -> int:
    """The body of ``cbfinc plan`` once its arguments are checked and ``out`` is locked."""
    from cbfinc.files import replaced_folder
    from cbfinc.view.plan_report import finish_plan, summary_line, write_plan_files
    from cbfinc.warmup import CompileWatch, warm_up

    _choose_kernels(args.planner)
    robot, scene, start, goal, label = _resolve_problem(args)
    # --observation replaces the method's own default (ocbf-rrtc keeps its compiled loop)
    settings = (None if args.observation is None else dataclasses.replace(
        method.settings_for(robot.name, None) or method.settings_type(),
        observation=args.observation))
    options = {"seed": args.seed, "validator": args.validator, "model_path": args.model,
               "settings": settings}
    import cbfinc.methods.planner  # noqa: F401  (numba, if used, imported before the watch)

    with CompileWatch(sys.stderr) as watch:
        world = _world_checked(robot, scene, start, goal)  # bad input: refused before warm-up
        # skipped on a warm numba cache: the loading in the plan is then reported apart
        warm_up(robot, scene, start, goal, [args.planner], watch=watch, skip_when_cached=True,
                extra=None if args.no_postprocess else _warm_readouts([args.planner], robot,
                                                                      start, goal, options),
                **options)
    summary, traj, res = _plan(args.planner, robot, world, start, goal,
                                      max_explored=args.max_nodes, time_limit=args.time_limit,
                                      postprocess=not args.no_postprocess,
                                      post_seed=args.seed, **options)
    from cbfinc.robots.robot_profile import SHIPPED_ROBOTS, profile_of

    # a robot folder's robot is known by name only where its folder is loaded: `cbfinc view
    # RUN_DIR` reads the folder from here
    profile = None if robot.name in SHIPPED_ROBOTS else profile_of(robot)
    summary = {"method": args.planner, "problem": label, "robot": robot.name,
               **({} if profile is None else {"robot_folder": str(profile.folder)}),
               "seed": args.seed,
               **({} if args.observation is None else {"observation": args.observation}),
               **summary}
    outcome = finish_plan(world, traj, summary, res)
    # the answer first; the files (replay and pictures: most of the time left) after it
    print(summary_line(args.planner, outcome.summary), flush=True)
    with replaced_folder(out) as tmp:
        write_plan_files(tmp, robot, scene, world, outcome,
                         f"{robot.name} {label}: {args.planner}",
                         figures=not args.no_figures, replay=not args.no_replay)
    print(f"outputs in {out}/" + (" (no path: summary.json and scene.json only)"
                                  if traj is None else ""))
    return 0 if outcome.summary["success"] else 1


def _cmd_demo(args: argparse.Namespace) -> int:
    from cbfinc.view.plan_report import prepare_out_dir

    _check_seed(args.seed)
    if args.controller:  # it shows its own problem with the shipped barrier: nothing to ignore
        for given, option in ((args.problem is not None, "--problem"),
                              (args.srdf is not None, "--srdf")):
            if given:
                raise InvalidInputError(f"{option}: demo --controller shows its own problem "
                                        "of a built-in robot; leave it out")
    if args.problem is None:
        args.problem = "hard:0"
    args.scene = args.start = args.goal = None
    out = Path(args.out_dir or ("out/demo-controller" if args.controller else "out/demo"))
    prepare_out_dir(out)
    with locked_outputs(out):
        if args.controller:
            from cbfinc.cli.demo_controller import run_demo_controller

            return run_demo_controller(args, out)
        return _demo_into(args, out)


def _demo_into(args: argparse.Namespace, out: Path) -> int:
    """The body of ``cbfinc demo`` once ``out`` is locked."""
    import numpy as np

    from cbfinc import files
    from cbfinc.files import replaced_folder
    from cbfinc.view.plan_report import summary_line, write_plan_outputs
    from cbfinc.view.svg_figures import clearance_svg, panels_svg
    from cbfinc.warmup import CompileWatch, warm_up

    robot, scene, start, goal, label = _resolve_problem(args)
    methods = ["rrt", "scbf-rrt"]
    import cbfinc.methods.planner  # noqa: F401  (numba, if used, imported before the watch)

    with CompileWatch(sys.stderr) as watch:
        world = _world_checked(robot, scene, start, goal)
        # compiled (or loaded) before either clock starts, even when numba's cache is warm:
        # the first planner's time would hold the process's one-time costs otherwise
        warm_up(robot, scene, start, goal, methods, seed=args.seed, watch=watch,
                extra=_warm_readouts(methods, robot, start, goal, {}))
    trajs, clear, panels = {}, {}, []
    with replaced_folder(out) as tmp:
        for method in methods:
            summary, traj, res = _plan(method, robot, world, start, goal, seed=args.seed)
            summary = write_plan_outputs(tmp / method, robot, scene, world, traj,
                                         {"method": method, "problem": label,
                                          "robot": robot.name, "seed": args.seed, **summary},
                                         f"{robot.name} {label}: {method}", result=res)
            print(summary_line(method, summary))
            if traj is not None:
                t30 = traj.resample(1 / 30, keep_corners=True)
                trajs[method] = t30
                clear[method] = [world.distance(q, t) for q, t in zip(t30.states, t30.times,
                                                                      strict=True)]
                panels.append({"states": t30.states, "title": f"{method}: solved, "
                               f"{summary['explored_nodes']} explored"})
            else:
                panels.append({"states": np.array([start, goal]), "n_ghosts": 2,
                               "title": f"{method}: not solved in "
                               f"{summary['explored_nodes']} explorations (start green, "
                               "goal red)"})
        files.write_text(tmp / "comparison.svg",
                         panels_svg([{"robot": robot, "scene": scene, **p} for p in panels],
                                    title=f"{robot.name} {label}"), name="figure")
        if clear:
            files.write_text(tmp / "clearance.svg",
                             clearance_svg({m: t.times for m, t in trajs.items()},
                                           {m: np.array(c) for m, c in clear.items()},
                                           title=f"{robot.name} {label}"), name="figure")
    print(f"outputs in {out}/ (comparison.svg, clearance.svg, one folder per method)")
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    """Register ``plan`` and ``demo`` (which share the problem options) on the command
    subparsers ``sub``."""
    from cbfinc.cli._args import _float_arg, _int_arg, _path_arg
    from cbfinc.cli._robot_arg import add_srdf_arg
    from cbfinc.methods import METHODS, PROFILES

    integer = _int_arg()  # ranges are checked by the settings each value goes to
    def add_problem_args(sp):
        sp.add_argument("--robot", default="panda",
                        help="panda (default), magician, a robot folder (cbfinc robot setup), "
                             "or ARM.urdf (see --srdf)")
        add_srdf_arg(sp)
        sp.add_argument("--problem", default=None,
                        help="a shipped problem: easy:N, hard:N, FAMILY:N or FAMILY-tune:N "
                             "(e.g. shelf:0; `cbfinc problems families` lists the families)")
        sp.add_argument("--seed", type=integer, default=0)
        sp.add_argument("--out-dir", default="out/plan", type=_path_arg)

    pl = sub.add_parser("plan", help="plan one problem to its exact goal; write trajectory, "
                        "picture, clearance")
    add_problem_args(pl)
    pl.add_argument("--scene", default=None, type=_path_arg,
                    help="scene JSON file (cbfinc.scene v1, or v2 with primitives)")
    pl.add_argument("--start", default=None, help="start joint values, comma-separated [rad]")
    pl.add_argument("--goal", default=None, help="goal joint values, comma-separated [rad]")
    pl.add_argument("--planner", default="rrt",
                    help="; ".join(f"{m.name}: {m.summary}" for m in METHODS.values())
                    + " (default rrt)")
    limits = ", ".join(f"{p.max_explored} {p.robot}" for p in PROFILES.values())
    pl.add_argument("--max-nodes", type=integer, default=None,
                    help=f"exploration limit, at most {MAX_NODES} (default: {limits})")
    pl.add_argument("--time-limit", type=_float_arg, default=None, metavar="SECONDS",
                    help="wall-clock limit of the search (default: none; BIT* 10 s); a limit "
                         "makes the result depend on the machine")
    pl.add_argument("--validator", default="certified", help="certified (default) or discrete")
    pl.add_argument("--observation", default=None, choices=("full", "lidar"),
                    help="ocbf-rrt, oil-rrt: what the controller sees, the full point cloud "
                         "(default) or the two arm LiDARs")
    with_model = ", ".join(m.name for m in METHODS.values() if len(m.artefacts) == 1)
    pl.add_argument("--model", default=None, type=_path_arg,
                    help=f"the model file of {with_model} (default: the shipped one)")
    pl.add_argument("--no-figures", action="store_true",
                    help="do not draw path.svg and clearance.svg (they are drawn after the "
                         "answer is printed)")
    pl.add_argument("--no-replay", action="store_true",
                    help="do not write replay.html (the self-contained 3-D replay)")
    pl.add_argument("--no-postprocess", action="store_true",
                    help="write the planner's raw path instead of the executable trajectory "
                         "(default: shortcut with the same motion validator, then time-optimal "
                         "under the joint velocity and acceleration bounds with toppra, at "
                         "30 Hz; static scenes)")
    pl.set_defaults(func=_cmd_plan)

    de = sub.add_parser("demo", help="plan a shipped problem with RRT and sCBF-INC-RRT")
    add_problem_args(de)
    de.add_argument("--controller", action="store_true",
                    help="instead: the safety filter alone (no planner) keeping the LQR off "
                         "moving boxes, with replay.html (default out: out/demo-controller)")
    # problem None: hard:0, or (--controller) the demo's own; _cmd_demo tells given from default
    de.set_defaults(func=_cmd_demo, problem=None, out_dir=None)

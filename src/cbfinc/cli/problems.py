"""``cbfinc problems generate|show|families|grade``: the shipped problem sets and the user's own;
``controller`` and ``report`` in their own modules."""

from __future__ import annotations

import argparse

from cbfinc.cli import problems_controller, problems_import, problems_report, runs
from cbfinc.cli._args import _check_seed, _int_arg, _parse_q, _path_arg
from cbfinc.cli._robot_arg import add_srdf_arg
from cbfinc.errors import InvalidInputError


def _cmd_problems_generate(args: argparse.Namespace) -> int:
    import json
    import shlex
    import sys

    from cbfinc.cli.runs import _executor_settings
    from cbfinc.files import check_output_folder

    check_output_folder(args.out, "--out")  # before any grading, so nothing is left behind

    command = shlex.join(["cbfinc", *sys.argv[1:]])  # recorded in the sets' metadata
    if args.family is not None:
        from cbfinc.experiments.family_sets import generate_family_set, set_summary
        from cbfinc.scene.families import check_family

        check_family(args.family, "--family")
        robot = _check_profiled_robot(args)
        ps = generate_family_set(robot, args.family, args.n, tune=args.tune,
                                 out_dir=args.out, executor=_executor_settings(args),
                                 command=command)
        print(json.dumps(set_summary(ps)))
        return 0
    if args.tune or args.n is not None:
        raise InvalidInputError("--tune and --n go with --family")
    from cbfinc.experiments.problem_sets import generate_problem_sets, sets_summary

    robot = _check_profiled_robot(args)
    sets = generate_problem_sets(robot, args.n_easy, args.n_hard, out_dir=args.out,
                                 seed=args.seed, executor=_executor_settings(args),
                                 command=command)
    print(json.dumps(sets_summary(robot, sets)))
    return 0


def _check_profiled_robot(args: argparse.Namespace) -> str:
    """The name of ``args.robot`` (a robot folder's registered), refused without a profile
    with effort thresholds: they and the BIT* budget grade the sets (the library takes them as
    arguments; the command has no flags for them)."""
    from cbfinc.cli._robot_arg import robot_name
    from cbfinc.methods.profiles import PROFILES, benchmark_profile

    robot = robot_name(args)
    if benchmark_profile(robot) is None:
        raise InvalidInputError(f"--robot: no effort thresholds for {robot!r}; choose from "
                                f"{', '.join(sorted(PROFILES))} or a robot folder whose "
                                "profile.json has problem_sets.effort_thresholds")
    return robot


def _cmd_problems_show(args: argparse.Namespace) -> int:
    import numpy as np

    from cbfinc.planning.problem import check_set_name, load_problem_set, shipped_problem_set

    name = _set_from_args(args)
    if args.file and (args.family is not None or args.difficulty != "hard"):
        raise InvalidInputError("--file: give either a file or --difficulty/--family, not both")
    if args.file:
        ps = load_problem_set(args.file)
    else:
        from cbfinc.cli._robot_arg import robot_name

        ps = shipped_problem_set(robot_name(args), check_set_name(name, "--difficulty"))
    if args.index is None:
        eff = np.array([p.effort for p in ps])
        meta = ps.meta
        print(f"{len(ps)} {ps.robot} {ps.difficulty} problems; BIT* effort (validity checks to "
              f"first solution): median {np.median(eff):.0f}, range {eff.min()}..{eff.max()}; "
              f"thresholds {meta.get('effort_thresholds')}; made by: {meta.get('command')}")
        if meta.get("family"):
            seeds = np.array([p.seed for p in ps])
            print(f"family {meta['family']} ({'tuning' if meta.get('tuning') else 'test'} set): "
                  f"base seed {meta.get('base_seed')}, problem seeds {seeds.min()}..{seeds.max()}"
                  f"; candidates {meta.get('candidates')}")
        return 0
    if not 0 <= args.index < len(ps):
        raise InvalidInputError(f"--index: must be in 0..{len(ps) - 1}, got {args.index}")
    p = ps[args.index]
    print(f"{p.problem_id}: effort {p.effort} ({p.difficulty}), seed {p.seed}, "
          f"{len(p.scene.boxes)} boxes")
    print("start " + ",".join(repr(float(x)) for x in p.start))
    print("goal  " + ",".join(repr(float(x)) for x in p.goal))
    if args.scene_out:
        from cbfinc.scene import save_scene

        save_scene(p.scene, args.scene_out)
        print(f"scene written to {args.scene_out}")
    return 0


def _cmd_problems_grade(args: argparse.Namespace) -> int:
    import numpy as np

    from cbfinc.cli._robot_arg import load_cli_robot
    from cbfinc.geometry import CollisionWorld
    from cbfinc.methods.profiles import benchmark_profile
    from cbfinc.planning.bitstar import BitStarSettings, solve_bitstar
    from cbfinc.scene import load_scene

    _check_seed(args.seed)
    robot = load_cli_robot(args)
    scene = load_scene(args.scene)
    start = robot.check_configuration(_parse_q(args.start, "--start"), "--start")
    goal = robot.check_configuration(_parse_q(args.goal, "--goal"), "--goal")
    world = CollisionWorld(robot, scene)
    profile = benchmark_profile(robot)  # a bare URDF robot has none: BIT*'s default budget
    budget = ({} if profile is None or profile.bitstar_max_checks is None
              else {"max_checks": profile.bitstar_max_checks})
    res = solve_bitstar(robot, world, np.asarray(start), np.asarray(goal),
                        BitStarSettings(seed=args.seed, **budget))
    e1, e2 = ((None, None) if profile is None or profile.effort_thresholds is None
              else profile.effort_thresholds)
    if res.path is None:
        print(f"BIT* found no solution within {res.collision_checks} checks: not a valid problem")
        return 1
    if not res.dense_valid:
        print("BIT*'s path fails the 0.005 rad dense re-check: not a valid problem "
              "(the shipped sets drop such candidates)")
        return 1
    kind = "easy" if e1 is not None and res.collision_checks < e1 else (
        "hard" if e2 is not None and res.collision_checks <= e2 else "beyond the hard band")
    print(f"effort {res.collision_checks} BIT* checks -> {kind} (easy < {e1} <= hard <= {e2})")
    return 0


def _set_from_args(args: argparse.Namespace) -> str:
    """The set named by ``--family [--tune]`` or else ``--difficulty``."""
    if args.family is None:
        if args.tune:
            raise InvalidInputError("--tune goes with --family")
        return args.difficulty
    from cbfinc.scene.families import check_family

    if args.difficulty != "hard":
        raise InvalidInputError("give either --family or --difficulty, not both")
    return check_family(args.family, "--family").name + ("-tune" if args.tune else "")


def _cmd_problems_families(args: argparse.Namespace) -> int:
    """One line per structured family: what it is, and its shipped sets per robot."""
    from importlib import resources

    from cbfinc import files
    from cbfinc.experiments.family_sets import family_seed
    from cbfinc.scene.families import FAMILIES, FAMILY_PARAMS, NOT_FITTING

    for fam in FAMILIES.values():
        print(f"{fam.name}: {fam.summary}")
        for robot in ("panda", "magician"):
            if robot not in FAMILY_PARAMS[fam.name]:
                why = NOT_FITTING.get((fam.name, robot), "no parameters")
                print(f"  {robot}: not made ({why})")
                continue
            counts = []
            for tune in (False, True):
                name = fam.name + ("-tune" if tune else "")
                ref = resources.files("cbfinc") / "data" / "problems" / f"{robot}_{name}.npz"
                n = "not generated"
                if ref.is_file():
                    with resources.as_file(ref) as p:
                        n = f"{len(files.read_npz(p, 'problem set')['problem_id'])} problems"
                counts.append(f"{name} {n} (seeds {family_seed(fam.name, tune)}+)")
            print(f"  {robot}: " + ", ".join(counts))
    print("plan one with: cbfinc plan --robot panda --problem shelf:0; summarise a set with: "
          "cbfinc problems show --family shelf [--tune]")
    return 0


def _add_family_args(sp: argparse.ArgumentParser, family_help: str) -> None:
    """``--family`` (help ``family_help``) and ``--tune`` of ``problems generate`` and ``show``."""
    sp.add_argument("--family", default=None, help=family_help)
    sp.add_argument("--tune", action="store_true", help="with --family: the tuning set")


def register(sub: argparse._SubParsersAction) -> None:
    """Register ``problems`` and its actions (generate, show, families, grade) on the command
    subparsers ``sub``."""
    integer = _int_arg()  # ranges are checked by the settings each value goes to
    pr = sub.add_parser("problems", help="generate, grade or show problem sets")
    psub = pr.add_subparsers(dest="problems_command", metavar="ACTION")
    psub.required = True
    g = psub.add_parser("generate", help="generate and grade the easy/hard sets of a robot, "
                        "or with --family a structured family's set")
    g.add_argument("--robot", required=True)
    g.add_argument("--n-easy", type=integer, default=1000)
    g.add_argument("--n-hard", type=integer, default=1000)
    _add_family_args(g, "a structured scene family (see `cbfinc problems families`): "
                        "generate its test set (or with --tune its tuning set) instead of "
                        "easy/hard")
    g.add_argument("--n", type=integer, default=None,
                   help="with --family: problems in the set (default 200, tuning 100)")
    runs._add_executor_args(g)
    g.add_argument("--out", default="runs/problems", type=_path_arg,
                   help="output folder (default runs/problems; the shipped sets are "
                        "replaced only when named here: src/cbfinc/data/problems)")
    g.add_argument("--seed", type=integer, default=0)
    g.set_defaults(func=_cmd_problems_generate)
    sh = psub.add_parser("show", help="summarise a problem set, or print one problem")
    sh.add_argument("--robot", default="panda", help="panda (default), magician or a robot "
                                                      "folder")
    sh.add_argument("--difficulty", default="hard",
                    help="the set: easy, hard (default), a family or FAMILY-tune")
    _add_family_args(sh, "a structured family's test set (shelf, cage, table, wall, pile); "
                         "with --tune its tuning set; `problems families` lists them")
    sh.add_argument("--file", default=None, type=_path_arg,
                    help="a problem-set .npz instead of a shipped one")
    sh.add_argument("--index", type=integer, default=None)
    sh.add_argument("--scene-out", default=None, type=_path_arg,
                    help="write the problem's scene JSON here")
    sh.set_defaults(func=_cmd_problems_show)
    fa = psub.add_parser("families", help="list the structured scene families and their "
                         "shipped sets")
    fa.set_defaults(func=_cmd_problems_families)
    gr = psub.add_parser("grade", help="grade a problem by BIT* effort")
    gr.add_argument("--robot", required=True,
                    help="panda, magician, a robot folder, or ARM.urdf")
    add_srdf_arg(gr)
    gr.add_argument("--scene", required=True, type=_path_arg)
    gr.add_argument("--start", required=True)
    gr.add_argument("--goal", required=True)
    gr.add_argument("--seed", type=integer, default=0,
                    help="BIT*'s seed; a shipped problem's effort is reproduced with the seed "
                         "`problems show --index N` prints")
    gr.set_defaults(func=_cmd_problems_grade)
    problems_controller.register(psub)
    problems_report.register(psub)
    problems_import.register(psub)

"""``cbfinc problems import mbm FILE --out DIR``: a MotionBenchMaker JSON file as a
``cbfinc.scene_problems`` folder (one scene file per problem)."""

from __future__ import annotations

import argparse

from cbfinc.cli._args import _path_arg

#: The formats ``problems import`` reads.
SOURCES = ("mbm",)


def _cmd_problems_import(args: argparse.Namespace) -> int:
    from collections import Counter

    from cbfinc.experiments.mbm import check_joints, posable, read_mbm
    from cbfinc.experiments.scene_problems import SceneProblemSet, save_scene_problems
    from cbfinc.files import check_output_folder
    from cbfinc.robots import load_robot

    check_output_folder(args.out, "--out")  # before reading, so a bad --out costs nothing
    robot = load_robot(args.robot)
    ps = read_mbm(args.file)
    check_joints(ps, robot)
    ps = SceneProblemSet(robot.name, ps.joints, ps.problems, ps.source)
    index = save_scene_problems(ps, args.out)
    fams = Counter(p.family for p in ps)
    print(f"{len(ps)} problems ({sum(p.valid for p in ps)} valid) in {len(fams)} families "
          f"({', '.join(f'{f} {n}' for f, n in fams.items())}) written to {index}")
    if args.check:
        ok = posable(ps, robot)
        both = [s and g for s, g in ok]
        print(f"start and goal collision-free and within the limits of {robot.name}: "
              f"{sum(both)}/{len(ps)} (starts {sum(s for s, _ in ok)}, goals "
              f"{sum(g for _, g in ok)})")
        bad = [p.problem_id for p, b in zip(ps, both, strict=True) if not b]
        if bad:
            print("not posable: " + ", ".join(bad))
    return 0


def register(psub: argparse._SubParsersAction) -> None:
    """Register ``problems import`` on the ``problems`` action subparsers ``psub``."""
    im = psub.add_parser("import", help="import a benchmark's problems (MotionBenchMaker "
                         "JSON) as a folder of scene files, starts and goals")
    im.add_argument("source", choices=SOURCES, help="the file's format: mbm (MotionBenchMaker "
                    "JSON as in KavrakiLab/vamp's resources)")
    im.add_argument("file", type=_path_arg, help="the file to import")
    im.add_argument("--out", required=True, type=_path_arg,
                    help="a new or empty folder: problems.json and scenes/<id>.json")
    im.add_argument("--robot", default="mbm-panda",
                    help="the robot the problems are posed for (default mbm-panda); its "
                         "joint names must be the file's")
    im.add_argument("--check", action="store_true",
                    help="also count the problems whose start and goal are collision-free "
                         "and within the robot's limits")
    im.set_defaults(func=_cmd_problems_import)

"""``cbfinc problems generate|show|grade``: the shipped problem sets and the user's own."""

from __future__ import annotations

import argparse

from cbfinc.cli._args import _check_seed, _parse_q
from cbfinc.errors import InvalidInputError


def _cmd_problems_generate(args: argparse.Namespace) -> int:
    from cbfinc.experiments import problem_sets
    from cbfinc.files import check_output_folder

    check_output_folder(args.out, "--out")  # before any grading, so nothing is left behind

    if args.family is not None:
        from cbfinc.experiments import family_sets
        from cbfinc.scene.families import check_family

        check_family(args.family, "--family")
        argv = ["--robot", args.robot, "--family", args.family, "--workers", str(args.workers),
                "--executor", args.executor, "--out", args.out]
        argv += (["--tune"] if args.tune else []) + ([] if args.n is None else
                                                     ["--n", str(args.n)])
        if args.address is not None:
            argv += ["--address", args.address]
        return int(family_sets.main(argv) or 0)
    if args.tune or args.n is not None:
        raise InvalidInputError("--tune and --n go with --family")
    argv = ["--robot", args.robot, "--n-easy", str(args.n_easy), "--n-hard", str(args.n_hard),
            "--workers", str(args.workers), "--executor", args.executor, "--out", args.out,
            "--seed", str(args.seed)]
    if args.address is not None:
        argv += ["--address", args.address]
    return int(problem_sets.main(argv) or 0)


def _cmd_problems_show(args: argparse.Namespace) -> int:
    import numpy as np

    from cbfinc.planning.problem import check_set_name, load_problem_set, shipped_problem_set

    name = _set_from_args(args)
    if args.file and (args.family is not None or args.difficulty != "hard"):
        raise InvalidInputError("--file: give either a file or --difficulty/--family, not both")
    ps = load_problem_set(args.file) if args.file else shipped_problem_set(
        args.robot, check_set_name(name, "--difficulty"))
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

    from cbfinc.geometry import CollisionWorld
    from cbfinc.methods.profiles import PROFILES
    from cbfinc.planning.bitstar import BitStarSettings, solve_bitstar
    from cbfinc.robots import load_robot
    from cbfinc.scene import load_scene

    _check_seed(args.seed)
    robot = load_robot(args.robot)
    scene = load_scene(args.scene)
    start = robot.check_configuration(_parse_q(args.start, "--start"), "--start")
    goal = robot.check_configuration(_parse_q(args.goal, "--goal"), "--goal")
    world = CollisionWorld(robot, scene)
    profile = PROFILES.get(robot.name)  # a URDF robot has none: BIT*'s default budget
    budget = {} if profile is None else {"max_checks": profile.bitstar_max_checks}
    res = solve_bitstar(robot, world, np.asarray(start), np.asarray(goal),
                        BitStarSettings(seed=args.seed, **budget))
    e1, e2 = (None, None) if profile is None else profile.effort_thresholds
    if not res.success:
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

"""``cbfinc robot train``: a set-up robot folder -> problem sets, data, a trained learned
steer registered in the folder (:mod:`cbfinc.experiments.robot_training`)."""

from __future__ import annotations

import argparse

from cbfinc.cli._args import _MAX_WORKERS, _int_arg, _path_arg, _seed_arg


def register(rsub: argparse._SubParsersAction) -> None:
    """Register ``train`` on the ``cbfinc robot`` subcommand parsers ``rsub``."""
    t = rsub.add_parser(
        "train", help="make a robot folder's problem sets and train its learned steer",
        description="From a folder of `cbfinc robot setup`: the easy/hard problem sets, the "
                    "sCBF-INF training data (uniform samples + noisy LQR roll-outs) and held-"
                    "out data, the network trained with the paper's loss, its CBF-condition "
                    "satisfaction on the held-out scenes, and the model registered in "
                    "profile.json so that `cbfinc plan --robot FOLDER --planner scbf-rrt` uses "
                    "it. Each stage is skipped when its product is complete (resumable).")
    t.add_argument("folder", type=_path_arg, metavar="ROBOT_FOLDER",
                   help="a folder written by `cbfinc robot setup`")
    t.add_argument("--pointcloud", action="store_true",
                   help="train oCBF-INF (the point-cloud barrier, ocbf-rrt) instead of sCBF-INF")
    t.add_argument("--seed", type=_seed_arg, default=0,
                   help="seed of the problem sets, the data and the training (default 0)")
    t.add_argument("--quick", action="store_true",
                   help="small sizes for a smoke run (20+20 problems, 12 scenes, 20 epochs)")
    t.add_argument("--workers", type=_int_arg(1, _MAX_WORKERS), default=2,
                   help="processes grading the problems and collecting the data (default 2)")
    t.add_argument("--quiet", action="store_true", help="no progress bars")
    t.set_defaults(func=_cmd_train)


def _cmd_train(args: argparse.Namespace) -> int:
    from cbfinc.experiments.robot_training import QUICK_SIZES, train_robot

    res = train_robot(args.folder, sizes=QUICK_SIZES if args.quick else None, seed=args.seed,
                      pointcloud=args.pointcloud, workers=args.workers,
                      progress=not args.quiet)
    wall = sum(s.wall_s for s in res.stages)
    cpu = sum(s.cpu_s for s in res.stages)
    planner = "ocbf-rrt" if args.pointcloud else "scbf-rrt"
    print(f"robot {res.robot}: {res.model} ready ({wall:.0f} s wall, {cpu:.0f} s CPU this run); "
          f"plan with: cbfinc plan --robot {args.folder} --planner {planner} --problem hard:0")
    return 0

"""``cbfinc il demos`` and ``cbfinc il train``: the sIL and oIL baselines' demonstration set and
policies (one demonstration set serves both: oIL rebuilds the point clouds from its scenes)."""

from __future__ import annotations

import argparse
import shlex
import sys
from pathlib import Path

from cbfinc.cli._args import _float_arg, _int_arg, _path_arg
from cbfinc.cli._robot_arg import add_srdf_arg
from cbfinc.cli.runs import _add_executor_args, _executor_settings
from cbfinc.errors import InvalidInputError
from cbfinc.files import check_writable_target, ensure_folder


def register(sub: argparse._SubParsersAction) -> None:
    """Register ``il demos`` and ``il train`` under the top-level subparsers ``sub``."""
    integer = _int_arg()
    il = sub.add_parser("il", help="sIL/oIL baselines: BIT* demonstrations and behaviour "
                        "cloning")
    isub = il.add_subparsers(dest="il_command", metavar="ACTION")
    isub.required = True

    d = isub.add_parser("demos", help="solve random training-scene problems with BIT* and "
                        "write (observation, action) pairs (.npz, cbfinc.ildata v1)")
    d.add_argument("--robot", required=True, help="panda, magician or a robot folder")
    d.add_argument("--problems", type=integer, default=2000,
                   help="problems drawn, one training scene each (default 2000)")
    d.add_argument("--max-checks", type=integer, default=None,
                   help="BIT*'s check budget per problem (default: the robot profile's)")
    d.add_argument("--perturbations", type=integer, default=1,
                   help="perturbed copies per path state, labelled back to the path "
                        "(default 1)")
    d.add_argument("--perturbation-std", type=_float_arg, default=0.03,
                   help="their per-joint standard deviation [rad] (default 0.03)")
    d.add_argument("--seed", type=integer, default=0)
    d.add_argument("--out", required=True, type=_path_arg, help="output dataset (.npz)")
    _add_executor_args(d)
    d.add_argument("--quiet", action="store_true", help="no progress bar")
    d.set_defaults(func=_cmd_demos)

    t = isub.add_parser("train", help="behaviour-clone a policy on a demonstration set")
    t.add_argument("--robot", required=True, help="panda, magician, a robot folder, or ARM.urdf")
    add_srdf_arg(t)
    t.add_argument("--data", required=True, type=_path_arg, help="dataset from `il demos`")
    t.add_argument("--observation", choices=("state", "pointcloud"), default="state",
                   help="state: sIL on [q, q_goal, d, dd/dq]; pointcloud: oIL on [q, q_goal, "
                        "link point clouds] with the oCBF's PointNet (default state)")
    t.add_argument("--out", default=None, type=_path_arg,
                   help="checkpoint (default runs/train_il/ROBOT/ROBOT_sil.pt, or ROBOT_oil.pt "
                        "for the point cloud; the shipped model is replaced only when named "
                        "here)")
    t.add_argument("--log-dir", default=None, type=_path_arg,
                   help="where history.csv + learning_curves.png go (default: the --out "
                        "folder)")
    t.add_argument("--max-epochs", type=integer, default=200)
    t.add_argument("--patience", type=integer, default=15,
                   help="stop after this many epochs without a validation improvement")
    t.add_argument("--batch-size", type=integer, default=2048)
    t.add_argument("--lr", type=_float_arg, default=3e-3)
    t.add_argument("--seed", type=integer, default=0)
    t.add_argument("--threads", type=_int_arg(1, 256), default=1)
    t.add_argument("--quiet", action="store_true", help="no progress bar")
    t.set_defaults(func=_cmd_train_il)


def _cmd_demos(args: argparse.Namespace) -> int:
    from cbfinc.cli._robot_arg import robot_name
    from cbfinc.imitation.demos import DemoSettings, make_demos
    from cbfinc.methods import get_profile

    profile = get_profile(robot_name(args))
    settings = DemoSettings(
        n_problems=args.problems, seed=args.seed, perturbations=args.perturbations,
        perturbation_std=args.perturbation_std,
        max_checks=next(m for m in (args.max_checks, profile.bitstar_max_checks,
                                    DemoSettings.max_checks) if m is not None))
    command = shlex.join(["cbfinc", *sys.argv[1:]])
    ds = make_demos(args.robot, settings, args.out, executor=_executor_settings(args),
                    progress=not args.quiet, command=command)
    m = ds.meta
    print(f"wrote {args.out}: {m['n_samples']} samples from {m['n_solved']} of "
          f"{m['n_problems']} problems solved by BIT* ({m['n_skipped']} without a free start "
          f"or goal; {m['wall_time']:.0f} s)")
    return 0


def _cmd_train_il(args: argparse.Namespace) -> int:
    from cbfinc.cli._robot_arg import load_cli_robot
    from cbfinc.imitation.checkpoint import save_policy
    from cbfinc.imitation.demos import DemoDataset
    from cbfinc.imitation.train import IlTrainSettings, settings_dict, train_policy

    robot = load_cli_robot(args)
    settings = IlTrainSettings(max_epochs=args.max_epochs, patience=args.patience,
                               batch_size=args.batch_size, lr=args.lr, seed=args.seed,
                               num_threads=args.threads, observation=args.observation)
    tag = "oil" if args.observation == "pointcloud" else "sil"
    out = (Path(args.out) if args.out is not None
           else Path("runs") / "train_il" / robot.name / f"{robot.name}_{tag}.pt")
    log_dir = Path(args.log_dir) if args.log_dir is not None else out.parent
    check_writable_target(out, "--out")  # refused before the training, not after it
    ds = DemoDataset.load(args.data)
    if ds.meta["robot"] != robot.name:
        raise InvalidInputError(f"--data: {args.data} was made for robot '{ds.meta['robot']}', "
                                f"not '{robot.name}'")
    ensure_folder(log_dir, "--log-dir")
    result = train_policy(ds, robot, settings, log_dir=log_dir, progress=not args.quiet)
    info = {**result.summary(), "data": {k: ds.meta.get(k) for k in  # the loader needs none
                                         ("command", "n_problems", "n_solved", "n_samples",
                                          "wall_time")}}
    save_policy(out, result.model, robot_name=robot.name, settings_dict=settings_dict(settings),
                train_info=info, inputs=result.inputs)
    s = result.summary()
    print(f"wrote {out} (best epoch {s['best_epoch']} of {s['epochs']}, stopped by "
          f"{s['stop_reason']}, {s['wall_time']:.0f} s); validation MSE of u/u_max "
          f"{s['val_loss']:.4f} (train {s['train_loss']:.4f}); logs in {log_dir}")
    return 0

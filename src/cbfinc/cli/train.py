"""``cbfinc train``: train sCBF-INF (state) or oCBF-INF (point cloud) on a collected
dataset."""

from __future__ import annotations

import argparse
from pathlib import Path

from cbfinc.cli._args import _MAX_WORKERS, _float_arg, _int_arg, _path_arg
from cbfinc.cli._robot_arg import add_srdf_arg
from cbfinc.errors import InvalidInputError
from cbfinc.files import check_writable_target, ensure_folder


def register(sub: argparse._SubParsersAction) -> None:
    """Register ``train`` on the command subparsers ``sub``."""
    integer = _int_arg()  # ranges are checked by the settings each value goes to
    n_workers = _int_arg(1, _MAX_WORKERS)  # used before any settings class sees it
    t = sub.add_parser("train", help="train sCBF-INF (state) or oCBF-INF (point cloud) on a "
                                     "collected dataset")
    t.add_argument("--robot", required=True, help="panda, magician, a robot folder, or ARM.urdf")
    add_srdf_arg(t)
    t.add_argument("--data", required=True, type=_path_arg,
                   help="dataset .npz from `cbfinc collect`")
    t.add_argument("--out", default=None, type=_path_arg,
                   help="checkpoint path (default: runs/train/ROBOT/ROBOT_scbf.pt, or "
                        "_ocbf.pt for point clouds; the shipped model is replaced only when "
                        "named here)")
    t.add_argument("--observation", choices=("state", "pointcloud"), default="state",
                   help="state: sCBF-INF on d(q) (default); pointcloud: oCBF-INF on every "
                        "link's point cloud, rebuilt from the dataset's scenes")
    t.add_argument("--points-per-link", type=integer, default=None,
                   help="pointcloud: K points per link (default 16)")
    t.add_argument("--selection", choices=("nearest", "uniform"), default=None,
                   help="pointcloud: the K points nearest each link (default) or uniform draws")
    t.add_argument("--cloud-points", type=integer, default=None,
                   help="pointcloud: N surface points of the full observation (default 1024)")
    t.add_argument("--teacher", default=None, type=_path_arg,
                   help="pointcloud: a state (sCBF-INF) checkpoint to distil from: its h and "
                        "dh/dq at each sample, from the exact distance, are extra targets "
                        "(training only; see docs/models.md, oCBF2)")
    t.add_argument("--teacher-weights", default="10,1",
                   help="with --teacher: weights of the value and gradient terms (default 10,1)")
    t.add_argument("--log-dir", default=None, type=_path_arg,
                   help="where history.csv + learning_curves.png go (default runs/train/ROBOT)")
    t.add_argument("--epochs", type=integer, default=100)
    t.add_argument("--batch-size", type=integer, default=256)
    t.add_argument("--lr", type=_float_arg, default=5e-4)
    t.add_argument("--lr-schedule", choices=("constant", "cosine"), default="constant",
                   help="constant (default) or cosine decay to lr/50 over the epochs")
    t.add_argument("--unsafe-clearance", type=_float_arg, default=0.0,
                   help="label samples closer than this to the scene [m] unsafe (default 0: "
                        "the paper's labels, penetration only)")
    t.add_argument("--seed", type=integer, default=0)
    t.add_argument("--threads", type=n_workers, default=2)
    t.add_argument("--quiet", action="store_true")
    t.set_defaults(func=_cmd_train)


def _cmd_train(args: argparse.Namespace) -> int:
    from cbfinc.cbf.checkpoint import save_checkpoint
    from cbfinc.cbf.dataset import CbfDataset
    from cbfinc.cbf.inputs import CloudInputs, StateInputs
    from cbfinc.cbf.loss import CbfLossSettings
    from cbfinc.cbf.train import TrainSettings, train_cbf
    from cbfinc.cli._robot_arg import load_cli_robot
    from cbfinc.cli.plan import locked_outputs

    robot = load_cli_robot(args)
    teacher = None
    loss = CbfLossSettings()
    if args.teacher is not None:
        from cbfinc.cbf.checkpoint import load_checkpoint

        weights = _teacher_weights(args.teacher_weights)
        loss = CbfLossSettings(teacher_weights=weights)
        loaded = load_checkpoint(args.teacher, expected_robot=robot.name, robot=robot)
        if loaded.inputs.kind != StateInputs.kind:
            raise InvalidInputError(f"--teacher {args.teacher}: must be a state (sCBF-INF) "
                                    f"checkpoint, got kind {loaded.inputs.kind!r}")
        teacher = loaded.torch_model
    settings = TrainSettings(epochs=args.epochs, batch_size=args.batch_size, lr=args.lr,
                             seed=args.seed, num_threads=args.threads,
                             lr_schedule=args.lr_schedule,
                             unsafe_clearance=args.unsafe_clearance, loss=loss)
    cloud = args.observation == "pointcloud"
    if not cloud and (args.points_per_link is not None or args.selection is not None
                      or args.cloud_points is not None or args.teacher is not None):
        raise InvalidInputError("--points-per-link/--selection/--cloud-points/--teacher: must "
                                "be used with --observation pointcloud, got --observation state")
    chosen = {k: v for k, v in (("points_per_link", args.points_per_link),
                                 ("selection", args.selection),
                                 ("n_points", args.cloud_points)) if v is not None}
    inputs = CloudInputs(**chosen) if cloud else StateInputs(settings.hidden)
    # Defaults stay under runs/: the shipped model is replaced only by naming it in --out.
    default_dir = Path("runs") / "train" / robot.name
    name = f"{robot.name}_{'ocbf' if cloud else 'scbf'}.pt"
    out = Path(args.out) if args.out is not None else default_dir / name
    log_dir = Path(args.log_dir) if args.log_dir is not None else default_dir
    check_writable_target(out, "--out")  # refused before the training, not after it
    ds = CbfDataset.load(args.data)
    if ds.meta.get("robot") != robot.name:
        raise InvalidInputError(
            f"dataset {args.data} was collected for robot '{ds.meta.get('robot')}', "
            f"not '{robot.name}'"
        )
    ensure_folder(log_dir, "--log-dir")  # created only once the input is known to be good
    with locked_outputs(log_dir, out.parent):  # a second run into either stops at once
        result = train_cbf(ds, robot, inputs, settings, log_dir=log_dir,
                           progress=not args.quiet, teacher=teacher)
        info = result.summary()
        if teacher is not None:
            info["teacher"] = Path(args.teacher).name  # training only: not needed to run it
        save_checkpoint(out, result.model, robot_name=robot.name, n_dof=robot.n_dof,
                        settings_dict=settings.to_dict(), train_info=info,
                        inputs=result.inputs)
    best = result.history[result.best_epoch - 1] if result.history else {}
    rates = ", ".join(f"{k} {100 * v:.2f} %" for k, v in best.items() if k.startswith("val_sat_")
                      and not k.endswith("_margin"))
    print(f"wrote {out} (best epoch {result.best_epoch}, {result.wall_time:.0f} s); "
          f"validation satisfaction: {rates}; logs in {log_dir}")
    return 0


def _teacher_weights(text: str) -> tuple[float, float]:
    """``--teacher-weights V,G`` as two numbers (their range is checked by the loss settings)."""
    parts = text.split(",")
    try:
        values = tuple(float(p) for p in parts)
    except ValueError:
        values = ()
    if len(values) != 2:
        raise InvalidInputError(f"--teacher-weights: must be two numbers V,G, got {text!r}")
    return values[0], values[1]

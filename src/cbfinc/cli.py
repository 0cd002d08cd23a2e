"""The ``cbfinc`` command line: parse, call the library, print.

Every error a user can cause ends in one line on stderr and exit status 2; nothing here prints a
traceback for bad input. Heavy imports (torch, OMPL, matplotlib) happen inside the subcommands
that need them, so ``cbfinc --help`` is instant.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

from cbfinc.errors import CbfincError, InvalidInputError

MODELS_DIR = Path(__file__).parent / "models"


def _default_model_path(robot: str) -> Path:
    return MODELS_DIR / f"{robot}_scbf.pt"


# ---------------------------------------------------------------------------- collect / train
def _cmd_collect(args: argparse.Namespace) -> int:
    from cbfinc.cbf.collect import CollectSettings, collect_dataset

    settings = CollectSettings(
        n_scenes=args.scenes,
        samples_per_scene=args.samples_per_scene,
        rollouts_per_scene=args.rollouts_per_scene,
        rollout_steps=args.rollout_steps,
        action_noise=args.action_noise,
        fd_step=args.fd_step,
        seed=args.seed,
    )
    ds = collect_dataset(args.robot, settings, args.out, workers=args.workers,
                         progress=not args.quiet)
    counts = ds.class_counts()
    total = sum(counts.values())
    share = ", ".join(f"{k} {v} ({100 * v / total:.1f} %)" for k, v in counts.items())
    print(f"wrote {args.out}: {total} samples from {args.scenes} scenes: {share}")
    return 0


def _cmd_train(args: argparse.Namespace) -> int:
    from cbfinc.cbf.checkpoint import save_checkpoint
    from cbfinc.cbf.dataset import CbfDataset
    from cbfinc.cbf.train import TrainSettings, train_state_cbf
    from cbfinc.robots import load_robot

    robot = load_robot(args.robot)
    ds = CbfDataset.load(args.data)
    if ds.meta.get("robot") != robot.name:
        raise InvalidInputError(
            f"dataset {args.data} was collected for robot '{ds.meta.get('robot')}', "
            f"not '{robot.name}'"
        )
    settings = TrainSettings(epochs=args.epochs, batch_size=args.batch_size, lr=args.lr,
                             seed=args.seed, num_threads=args.threads)
    out = Path(args.out) if args.out else _default_model_path(robot.name)
    log_dir = Path(args.log_dir) if args.log_dir else out.with_suffix("")
    result = train_state_cbf(ds, robot.name, robot.lower, robot.upper, robot.u_max, settings,
                             log_dir=log_dir, progress=not args.quiet)
    save_checkpoint(out, result.model, robot_name=robot.name, n_dof=robot.n_dof,
                    settings_dict=settings.to_dict(), train_info=result.summary())
    best = result.history[result.best_epoch - 1] if result.history else {}
    rates = ", ".join(f"{k} {100 * v:.2f} %" for k, v in best.items() if k.startswith("val_sat_")
                      and not k.endswith("_margin"))
    print(f"wrote {out} (best epoch {result.best_epoch}, {result.wall_time:.0f} s); "
          f"validation satisfaction: {rates}; logs in {log_dir}")
    return 0


# ---------------------------------------------------------------------------- parser
def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="cbfinc",
        description="CBF-INC-RRT: motion planning for robot arms with a learned CBF steer.",
    )
    sub = p.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True

    c = sub.add_parser("collect", help="collect sCBF-INF training data (uniform + LQR roll-outs)")
    c.add_argument("--robot", required=True, help="panda or magician")
    c.add_argument("--out", required=True, help="output dataset (.npz, cbfinc.cbfdata v1)")
    c.add_argument("--scenes", type=int, default=100)
    c.add_argument("--samples-per-scene", type=int, default=750)
    c.add_argument("--rollouts-per-scene", type=int, default=8)
    c.add_argument("--rollout-steps", type=int, default=60)
    c.add_argument("--action-noise", type=float, default=0.3, help="fraction of u_max")
    c.add_argument("--fd-step", type=float, default=None,
                   help="also store d(q + δe_i) for the numeric Lie derivative [rad]")
    c.add_argument("--seed", type=int, default=0)
    c.add_argument("--workers", type=int, default=2)
    c.add_argument("--quiet", action="store_true")
    c.set_defaults(func=_cmd_collect)

    t = sub.add_parser("train", help="train sCBF-INF on a collected dataset")
    t.add_argument("--robot", required=True)
    t.add_argument("--data", required=True, help="dataset .npz from `cbfinc collect`")
    t.add_argument("--out", default=None,
                   help="checkpoint path (default: the shipped model path of the robot)")
    t.add_argument("--log-dir", default=None, help="history.csv + learning_curves.png")
    t.add_argument("--epochs", type=int, default=100)
    t.add_argument("--batch-size", type=int, default=256)
    t.add_argument("--lr", type=float, default=5e-4)
    t.add_argument("--seed", type=int, default=0)
    t.add_argument("--threads", type=int, default=2)
    t.add_argument("--quiet", action="store_true")
    t.set_defaults(func=_cmd_train)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except CbfincError as exc:
        print(f"cbfinc: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("cbfinc: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())

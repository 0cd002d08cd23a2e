"""``cbfinc collect``: the sCBF-INF training data (uniform samples + LQR roll-outs)."""

from __future__ import annotations

import argparse

from cbfinc.cli import runs
from cbfinc.cli._args import _float_arg, _int_arg, _path_arg
from cbfinc.cli._robot_arg import add_srdf_arg, robot_options
from cbfinc.cli.runs import _executor_settings


def register(sub: argparse._SubParsersAction) -> None:
    """Register ``collect`` on the command subparsers ``sub``."""
    integer = _int_arg()  # ranges are checked by the settings each value goes to
    c = sub.add_parser("collect", help="collect sCBF-INF training data (uniform + LQR roll-outs)")
    c.add_argument("--robot", required=True, help="panda, magician, a robot folder, or ARM.urdf")
    add_srdf_arg(c)
    c.add_argument("--out", required=True, type=_path_arg,
                   help="output dataset (.npz, cbfinc.cbfdata v1)")
    c.add_argument("--scenes", type=integer, default=100)
    c.add_argument("--samples-per-scene", type=integer, default=750)
    c.add_argument("--rollouts-per-scene", type=integer, default=8)
    c.add_argument("--rollout-steps", type=integer, default=60)
    c.add_argument("--action-noise", type=_float_arg, default=0.3, help="fraction of u_max")
    c.add_argument("--fd-step", type=_float_arg, default=None,
                   help="also store d(q + δe_i) for the numeric Lie derivative [rad]")
    c.add_argument("--seed", type=integer, default=0)
    c.add_argument("--scene-family", choices=("training", "mixed"), default="training",
                   help="training: the paper's 4 fixed-size boxes (default); mixed: every other "
                        "scene drawn like the test scenes (6 boxes of random sizes)")
    runs._add_executor_args(c)
    c.add_argument("--quiet", action="store_true")
    c.set_defaults(func=_cmd_collect)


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
        scene_family=args.scene_family,
    )
    ds = collect_dataset(args.robot, settings, args.out, executor=_executor_settings(args),
                         progress=not args.quiet, robot_options=robot_options(args))
    counts = ds.class_counts()
    total = sum(counts.values())
    share = ", ".join(f"{k} {v} ({100 * v / total:.1f} %)" for k, v in counts.items())
    print(f"wrote {args.out}: {total} samples from {args.scenes} scenes: {share}")
    return 0

"""``cbfinc train-rl``: train the sRL actor (DDPG on the reaching environment, state
observation) or, with ``--observation pointcloud``, the oRL actor (the same DDPG on the link
point clouds, a PointNet features extractor) for a robot.

Needs the ``rl`` extra (stable-baselines3, gymnasium); the rest of the CLI does not.
"""

from __future__ import annotations

import argparse
import json

from cbfinc.cli._args import _float_arg, _int_arg, _path_arg
from cbfinc.cli._robot_arg import add_srdf_arg
from cbfinc.errors import InvalidInputError

#: Default minibatch of the oRL DDPG.
POINTCLOUD_BATCH = 64


def register(sub: argparse._SubParsersAction) -> None:
    """Register ``train-rl`` on the command subparsers."""
    integer = _int_arg()
    t = sub.add_parser("train-rl", help="train the sRL actor (DDPG, state observation) used by "
                                        "srl-rrt and sopt-rrt, or the oRL actor "
                                        "(--observation pointcloud) used by orl-rrt")
    t.add_argument("--robot", required=True, help="panda, magician, a robot folder, or ARM.urdf")
    add_srdf_arg(t)
    t.add_argument("--observation", choices=("state", "pointcloud"), default="state",
                   help="state: [q, q_goal, d, dd/dq] (sRL, default); pointcloud: [q, q_goal] + "
                        "every link's cloud of the full observation (oRL)")
    t.add_argument("--out", required=True, type=_path_arg,
                   help="actor checkpoint (.pt: cbfinc.rlactor, or cbfinc.orlactor for "
                        "pointcloud); the best evaluation is kept")
    t.add_argument("--log-dir", required=True, type=_path_arg,
                   help="where curve.csv + curve.png go")
    t.add_argument("--timesteps", type=integer, default=300_000,
                   help="most environment (control) steps (default 300000)")
    t.add_argument("--max-minutes", type=_float_arg, default=25.0,
                   help="wall-time budget [min] (default 25)")
    t.add_argument("--eval-every", type=integer, default=5000,
                   help="environment steps between evaluations (default 5000)")
    t.add_argument("--eval-episodes", type=integer, default=100)
    t.add_argument("--patience", type=integer, default=5,
                   help="evaluations without a 2-point success gain before stopping (default 5)")
    t.add_argument("--lr", type=_float_arg, default=None,
                   help="Adam step of actor and critic (default 1e-4)")
    t.add_argument("--noise-sigma", type=_float_arg, default=None,
                   help="std of the Gaussian exploration noise on a in [-1, 1] (default 0.2)")
    t.add_argument("--batch-size", type=integer, default=None,
                   help="minibatch size (default 256 for state, 64 for pointcloud: the "
                        "PointNet gradient step grows with it)")
    t.add_argument("--seed", type=integer, default=0)
    t.add_argument("--quiet", action="store_true")
    t.set_defaults(func=_cmd_train_rl)


def _cmd_train_rl(args: argparse.Namespace) -> int:
    try:
        from cbfinc.rl.train import RlTrainSettings, train_ddpg
    except ImportError as exc:
        raise InvalidInputError(f"train-rl needs the rl extra (pip install 'cbfinc[rl]'): "
                                f"{exc}") from None
    from cbfinc.cli._robot_arg import load_cli_robot

    robot = load_cli_robot(args)
    optional = {k: v for k, v in (("learning_rate", args.lr),
                                  ("noise_sigma", args.noise_sigma),
                                  ("batch_size", args.batch_size)) if v is not None}
    if args.observation == "pointcloud":
        from cbfinc.cbf.pointnet_sizes import DEFAULT_CLOUD_SIZES

        # the oIL / oCBF head widths on the PointNet feature; the smaller minibatch keeps a
        # gradient step affordable on 2 cores (docs/models.md, "oRL actor")
        optional = {"actor_hidden": DEFAULT_CLOUD_SIZES["head_hidden"],
                    "batch_size": POINTCLOUD_BATCH, **optional}
    settings = RlTrainSettings(timesteps=args.timesteps, seed=args.seed,
                               observation=args.observation,
                               max_minutes=args.max_minutes, eval_every=args.eval_every,
                               eval_episodes=args.eval_episodes, patience=args.patience,
                               **optional)
    result = train_ddpg(robot, settings, args.out, args.log_dir)
    if not args.quiet:
        print(json.dumps({"checkpoint": str(result.checkpoint), "timesteps": result.timesteps,
                          "wall_s": round(result.wall_s, 1), "stopped_by": result.stopped_by,
                          "best": result.best}))
    return 0

"""``cbfinc bench slices``: barrier slices (the paper's Fig. 5 left) around one configuration."""

from __future__ import annotations

import argparse
import re
import sys
from pathlib import Path

from cbfinc.cli._args import (
    _INT_RE,
    _float_arg,
    _int_arg,
    _parse_problem,
    _parse_q,
    _path_arg,
    _shown,
)
from cbfinc.errors import InvalidInputError


def _joints(text: str | None, robot) -> tuple[int, int]:
    """--joints 'I,J' (0-based indices or joint names) as checked (i, j); None: the default."""
    from cbfinc.experiments.barrier_slices import check_joints

    if text is None:
        # the profile's slice_joints: for the Panda and the Magician the shoulder and elbow
        # pitch, which move the arm toward and away from the boxes and the floor
        from cbfinc.robots.robot_profile import DEFAULTS, profile_of

        profile = profile_of(robot)
        return DEFAULTS["slice_joints"] if profile is None else profile.slice_joints
    tokens = [t for t in re.split(r"\s*,\s*", text.strip())]
    if len(tokens) != 2 or not all(tokens):
        raise InvalidInputError(f"--joints: must be two joints I,J (0-based indices or joint "
                                f"names), got {_shown(text)}")
    values = [int(t) if _INT_RE.fullmatch(t) else t for t in tokens]
    try:
        return check_joints(values, robot)
    except InvalidInputError as exc:
        raise InvalidInputError(f"--{exc}") from None


def _base(args: argparse.Namespace, robot):
    """(scene, q0, label) from --problem [--q] or --scene --q."""
    from cbfinc.planning.problem import shipped_problem_set
    from cbfinc.scene import load_scene

    q = None if args.q is None else robot.check_configuration(_parse_q(args.q, "--q"), "--q")
    if args.scene is not None:
        if args.problem is not None:
            raise InvalidInputError("give either --problem or --scene, not both")
        if q is None:
            raise InvalidInputError("--q: must be given with --scene (the base configuration)")
        return load_scene(args.scene), q, Path(args.scene).stem
    problem = args.problem if args.problem is not None else "hard:0"
    name, i = _parse_problem(problem)
    ps = shipped_problem_set(robot.name, name)
    if i >= len(ps):
        raise InvalidInputError(f"--problem: index {i} out of range: the {robot.name} "
                                f"{name} set has {len(ps)} problems (0..{len(ps) - 1})")
    pr = ps[i]
    label = f"{problem} ({pr.problem_id}) " + ("start" if q is None else "--q")
    return pr.scene, (pr.start if q is None else q), label


def _cmd_bench_slices(args: argparse.Namespace) -> int:
    from cbfinc.experiments.barrier_slices import MAX_RESOLUTION, compute_slice, write_slice
    from cbfinc.files import as_path, check_writable_target
    from cbfinc.methods import get_method
    from cbfinc.robots import load_robot

    if not 2 <= args.resolution <= MAX_RESOLUTION:
        raise InvalidInputError(f"--resolution: must be an integer in 2..{MAX_RESOLUTION}, got "
                                f"{args.resolution}")
    if not args.r_thres > 0:
        raise InvalidInputError(f"--r-thres: must be > 0 [m], got {args.r_thres}")
    methods = tuple(x.strip() for x in args.methods.split(","))
    if not all(methods):
        raise InvalidInputError(f"--methods: must be method names separated by commas, got "
                                f"{_shown(args.methods)}")
    for name in methods:
        try:
            get_method(name)
        except InvalidInputError as exc:
            raise InvalidInputError(f"--methods: {str(exc).partition(': ')[2]}") from None
    robot = load_robot(args.robot)
    joints = _joints(args.joints, robot)
    scene, q0, label = _base(args, robot)
    if not robot.within_limits(q0):
        raise InvalidInputError(f"--q: must lie within the joint limits of robot "
                                f"'{robot.name}', got {q0.tolist()}")
    stem = args.name if args.name is not None else f"slices_{robot.name}"
    if not re.fullmatch(r"[A-Za-z0-9_.-]{1,100}", stem) or stem.startswith("."):
        raise InvalidInputError(f"--name: must be a file stem of letters, digits, '_', '-', "
                                f"'.', got {_shown(stem)}")
    out = as_path(args.out, "--out")
    if out.exists() and not out.is_dir():
        raise InvalidInputError(f"--out: must be a folder, got {out}, which is a file")
    for ext in ("png", "npz", "json"):  # refused before the work, not after it
        check_writable_target(out / f"{stem}.{ext}", "--out")

    sl = compute_slice(robot, scene, q0, joints, resolution=args.resolution, methods=methods,
                       r_thres=args.r_thres, scene_name=label, progress=not args.quiet)
    for name, why in sl.skipped.items():
        print(f"cbfinc: note: skipped {name}: {why}", file=sys.stderr)
    paths = write_slice(sl, out, stem, title=f"{robot.name} {label}\nslice over "
                        f"{sl.joint_names[0]} × {sl.joint_names[1]}, {args.resolution}² cells")
    for key in sl.h:
        ag = sl.agreement(key)
        pct = {k: "n/a" if ag[k] is None else f"{100 * ag[k]:.2f} %"
               for k in ("unsafe_recall", "safe_recall", "accuracy")}
        print(f"{key}: unsafe cells with h >= 0 {pct['unsafe_recall']}, safe cells with h < 0 "
              f"{pct['safe_recall']}, accuracy {pct['accuracy']}, unsafe predicted safe "
              f"{100 * ag['false_safe']:.2f} % of cells ({sl.seconds[key]:.1f} s)")
    print(f"wrote {paths['png']}, {paths['npz']}, {paths['json']}")
    return 0


def register(bsub: argparse._SubParsersAction) -> None:
    """Register ``bench slices`` on the bench subparsers ``bsub``."""
    integer = _int_arg()  # ranges are checked by the settings each value goes to
    sl = bsub.add_parser("slices", help="barrier slices (Fig. 5 left): h over two joints "
                         "beside the true zero set of d (PNG + .npz + .json)")
    sl.add_argument("--robot", default="panda",
                    help="panda (default), magician or a robot folder")
    sl.add_argument("--problem", default=None,
                    help="a shipped problem easy:N or hard:N whose scene and start are used "
                         "(default hard:0)")
    sl.add_argument("--scene", default=None, type=_path_arg,
                    help="scene JSON file (cbfinc.scene v1) instead of --problem; needs --q")
    sl.add_argument("--q", default=None,
                    help="base configuration, comma-separated [rad] (default: the problem's "
                         "start)")
    sl.add_argument("--joints", default=None,
                    help="the two swept joints I,J: 0-based indices into q or joint names "
                         "(default: the robot profile's slice_joints, e.g. panda 1,3; "
                         "magician 1,2)")
    sl.add_argument("--methods", default="scbf-rrt",
                    help="comma-separated methods whose barrier h to slice, e.g. "
                         "scbf-rrt,hcbf-rrt (default scbf-rrt)")
    sl.add_argument("--resolution", type=integer, default=101,
                    help="grid points per joint over its limits (default 101)")
    sl.add_argument("--r-thres", type=_float_arg, default=0.05,
                    help="distance [m] from which a cell counts as safe (default 0.05)")
    sl.add_argument("--out", default="runs/slices", type=_path_arg,
                    help="folder of NAME.png, NAME.npz and NAME.json (default runs/slices)")
    sl.add_argument("--name", default=None, help="file stem (default slices_ROBOT)")
    sl.add_argument("--quiet", action="store_true", help="no progress bar")
    sl.set_defaults(func=_cmd_bench_slices)

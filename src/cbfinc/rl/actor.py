"""The trained DDPG actor: its checkpoint (``cbfinc.rlactor`` version 1), its NumPy forward
pass and the two controllers built on it (sRL: the actor alone; sOpt: the actor projected by
the CBF-QP on the exact clearance).

A checkpoint is a torch file of tensors and plain types only (``torch.load(weights_only=True)``;
a stable-baselines3 ``.zip`` is pickled and never shipped)::

    {"state_dict": {"linears.{i}.weight": (out, in), "linears.{i}.bias": (out,), ...},
     "meta": "<JSON>"}

``meta`` = ``{"format": "cbfinc.rlactor", "version": 1, "robot": str, "n_dof": int,
"hidden": [int, ...], "q_lower": [rad], "q_upper": [rad], "reach": [m/rad],
"distance_scale": m, "delta_scale": rad, "tensors_sha256": str, "settings": {...}, "train": {...},
"meta_sha256": str}``. The network maps the (4n + 1,) input of
:class:`~cbfinc.rl.observation.StateEncoding` (rebuilt from ``q_lower``, ``q_upper``,
``reach``) through ReLU layers to tanh outputs a ∈ [-1, 1]ⁿ; the command is u = a·u_max with
no joint driven past its goal within a control step (:mod:`cbfinc.rl.action`). Version 1 files
(goal offset scaled by the joint range, no goal limit) are refused: retrain them.
Checksums as in :mod:`cbfinc.cbf.checkpoint`.
"""

from __future__ import annotations

import math
import os
import re
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from cbfinc import files
from cbfinc._checks import array, bounds, positive
from cbfinc.control.cbf_constraint import CbfConstraint
from cbfinc.control.controller import ControlStep
from cbfinc.control.dynamics import SimulationSettings
from cbfinc.control.qp_solver import solve_cbf_qp_unchecked
from cbfinc.errors import FileFormatError, InvalidInputError
from cbfinc.rl.action import goal_limited_command
from cbfinc.rl.observation import DELTA_SCALE, DISTANCE_SCALE, StateEncoding
from cbfinc.rl.settings import SoptSettings

FORMAT = "cbfinc.rlactor"
VERSION = 2
#: Largest actor checkpoint read [bytes].
MAX_ACTOR_BYTES = 16 * 2**20
#: Largest difference [rad, m/rad] between a checkpoint's float32-rounded limits and the robot's.
TOLERANCE = 1e-6
_KEY = re.compile(r"^linears\.(\d+)\.(weight|bias)$")


class NumpyActor:
    """a = tanh(W_L relu(… relu(W_0 x + b_0) …) + b_L), in float64, for one input x.

    Args:
        state_dict: ``linears.{i}.weight`` (out, in) and ``linears.{i}.bias`` (out,) arrays
            (torch CPU tensors convert), at least one hidden layer.
        encoding: the input encoding (its ``size`` must be the first layer's input width).
    """

    def __init__(self, state_dict: Mapping[str, Any], encoding: StateEncoding) -> None:
        layers: dict[int, dict[str, np.ndarray]] = {}
        for key, value in state_dict.items():
            match = _KEY.match(key)
            if match is None:
                raise InvalidInputError(f"state_dict: unexpected key {key!r} (must be "
                                        "linears.N.weight/bias)")
            arr = np.asarray(value, dtype=np.float64)
            if not np.all(np.isfinite(arr)):
                raise InvalidInputError(f"state_dict['{key}']: must be finite")
            layers.setdefault(int(match.group(1)), {})[match.group(2)] = arr
        if sorted(layers) != list(range(len(layers))) or len(layers) < 2 or any(
                set(v) != {"weight", "bias"} for v in layers.values()):
            raise InvalidInputError("state_dict: must hold linears.0 … linears.L weight and bias, "
                                    f"L >= 1, got {sorted(state_dict)}")
        width = encoding.size
        self._layers = []
        for i in range(len(layers)):
            w, b = layers[i]["weight"], layers[i]["bias"]
            if w.ndim != 2 or w.shape[1] != width or b.shape != (w.shape[0],):
                raise InvalidInputError(f"state_dict['linears.{i}.weight']: must take {width} "
                                        f"inputs, got shape {w.shape} (bias {b.shape})")
            self._layers.append((np.ascontiguousarray(w), b.copy()))
            width = w.shape[0]
        if width != encoding.n:
            raise InvalidInputError(f"state_dict: the last layer must have {encoding.n} outputs "
                                    f"(one a joint), got {width}")
        self.encoding = encoding
        self.hidden = tuple(w.shape[0] for w, _ in self._layers[:-1])

    @property
    def n_dof(self) -> int:
        """Number of joints n."""
        return self.encoding.n

    def forward(self, x: np.ndarray) -> np.ndarray:
        """(n,) action in [-1, 1] for the (4n + 1,) encoded input ``x``; (N, n) for (N, 4n + 1)."""
        a = x
        for w, b in self._layers[:-1]:
            a = a @ w.T + b
            np.maximum(a, 0.0, out=a)
        w, b = self._layers[-1]
        return np.tanh(a @ w.T + b)

    def action(self, q: np.ndarray, q_goal: np.ndarray, d: float, d_grad: np.ndarray
               ) -> np.ndarray:
        """(n,) action in [-1, 1] at (n,) q toward (n,) q_goal, with clearance d [m] and (n,)
        ∂d/∂q [m/rad]."""
        return self.forward(self.encoding.encode(q, q_goal, d, d_grad))


# ---------------------------------------------------------------------------- checkpoint
def save_actor(path: str | os.PathLike[str], state_dict: Mapping[str, Any], *, robot,
               settings_dict: Mapping[str, Any], train_info: Mapping[str, Any]) -> Path:
    """Write an actor checkpoint atomically; return the path.

    Args:
        path: the output file (``*.pt``).
        state_dict: the actor's ``linears.{i}.weight/bias`` tensors (checked by building the
            NumPy actor first).
        robot: the :class:`~cbfinc.robots.robot.Robot` it was trained for.
        settings_dict, train_info: JSON-serialisable training settings and facts.
    """
    return write_actor_file(
        path, state_dict, robot, lambda state: NumpyActor(state, StateEncoding.of_robot(robot)),
        lambda actor: {"hidden": list(actor.hidden), "q_lower": robot.lower.tolist(),
                       "q_upper": robot.upper.tolist(), "reach": robot.reach.tolist(),
                       "distance_scale": DISTANCE_SCALE, "delta_scale": DELTA_SCALE},
        fmt=FORMAT, version=VERSION, what="actor checkpoint", settings_dict=settings_dict,
        train_info=train_info)


def write_actor_file(path: str | os.PathLike[str], state_dict: Mapping[str, Any], robot,
                     build: Callable[[dict[str, Any]], Any],
                     describe: Callable[[Any], dict[str, Any]], *, fmt: str, version: int,
                     what: str, settings_dict: Mapping[str, Any],
                     train_info: Mapping[str, Any]) -> Path:
    """Write an actor checkpoint ``fmt`` / ``version`` for ``robot`` atomically; return the path
    (the writer of ``cbfinc.rlactor`` and ``cbfinc.orlactor``, beside :func:`read_actor_file`).

    The tensors are stored as float32, checked first by ``build(state)`` (the NumPy actor,
    which refuses a malformed state dict); the metadata holds the format, robot and joint
    count, then ``describe(actor)`` (the kind's own keys), the tensors' checksum, the training
    settings and facts.
    """
    import torch

    from cbfinc.cbf.checkpoint import tensors_sha256, write_checkpoint_file

    state = {k: torch.as_tensor(np.asarray(v, dtype=np.float32)) for k, v in state_dict.items()}
    actor = build(state)
    meta = {
        "format": fmt, "version": version, "robot": robot.name, "n_dof": robot.n_dof,
        **describe(actor), "tensors_sha256": tensors_sha256(state),
        "settings": dict(settings_dict), "train": dict(train_info),
    }
    return write_checkpoint_file(path, state, meta, what)


@dataclass(frozen=True)
class LoadedActor:
    """An actor checkpoint ready for use.

    Attributes:
        meta: its metadata (module docstring).
        actor: the NumPy actor.
    """

    meta: dict[str, Any]
    actor: NumpyActor


def read_actor_file(path: str | os.PathLike[str], robot, *, fmt: str, version: int,
                    what: str, limits: tuple[str, ...]) -> tuple[dict[str, Any], dict[str, Any]]:
    """The checked (meta, state_dict of tensors) of an actor checkpoint ``fmt`` / ``version``
    for ``robot`` (the reader of ``cbfinc.rlactor`` and ``cbfinc.orlactor``).

    Args:
        what: the file's name in messages (``"actor checkpoint"``).
        limits: the metadata's robot arrays that must equal ``robot``'s (``"q_lower"``,
            ``"q_upper"``, ``"reach"``).
    Raises:
        FileFormatError: not a readable ``fmt`` / ``version`` file, damaged, or pickling
            anything but tensors and plain types.
        InvalidInputError: trained for another robot, joint count or ``limits``.
    """
    from cbfinc.cbf.checkpoint import meta_sha256, read_checkpoint_file

    def parse_meta(raw: object, path: Path) -> dict[str, Any]:
        if not isinstance(raw, str):
            raise FileFormatError(f"{what} {path}: must hold 'state_dict' and a JSON 'meta'")
        where = f"{what} {path}: 'meta'"
        meta = files.loads_json(raw, where, allow_nan=True)
        if not isinstance(meta, dict):
            raise FileFormatError(f"{where}: must be a JSON object")
        files.check_format(meta, where=where, fmt=fmt, version=version)
        if meta.get("meta_sha256") != meta_sha256(meta):
            raise FileFormatError(f"{what} {path}: the metadata does not match its "
                                  "checksum (a damaged or edited file)")
        return meta

    path = Path(path)
    meta, state = read_checkpoint_file(path, parse_meta=parse_meta, what=what,
                                       max_bytes=MAX_ACTOR_BYTES)
    if meta.get("robot") != robot.name or meta.get("n_dof") != robot.n_dof:
        raise InvalidInputError(f"{what} {path} was trained for robot "
                                f"'{meta.get('robot')}' ({meta.get('n_dof')} joints), not "
                                f"'{robot.name}' ({robot.n_dof})")
    for key in limits:
        value = getattr(robot, {"q_lower": "lower", "q_upper": "upper"}.get(key, key))
        try:
            stored = np.asarray(meta.get(key, []), dtype=np.float64)
        except (TypeError, ValueError):  # a text or an object where numbers belong
            stored = np.zeros(0)
        # "not <=": a nan entry (whose difference compares false) is refused too
        if stored.shape != value.shape or not np.all(np.abs(stored - value) <= TOLERANCE):
            raise InvalidInputError(f"{what} {path}: {key}: must be robot "
                                    f"'{robot.name}''s, got {stored.tolist()}")
    return meta, state


def load_actor(path: str | os.PathLike[str], robot) -> LoadedActor:
    """Read an actor checkpoint for ``robot`` and verify its checksums.

    Raises:
        FileFormatError: not a readable ``cbfinc.rlactor`` version 2 file, damaged, or
            pickling anything but tensors and plain types.
        InvalidInputError: trained for another robot, joint count, joint limits or reach.
    """
    path = Path(path)
    meta, state = read_actor_file(path, robot, fmt=FORMAT, version=VERSION,
                                  what="actor checkpoint",
                                  limits=("q_lower", "q_upper", "reach"))
    for key, expected in (("distance_scale", DISTANCE_SCALE), ("delta_scale", DELTA_SCALE)):
        if meta.get(key) != expected:
            raise FileFormatError(f"actor checkpoint {path}: {key}: must be {expected}, got "
                                  f"{meta.get(key)!r}")
    try:
        actor = NumpyActor({k: v.numpy() for k, v in state.items()},
                           StateEncoding.of_robot(robot))
    except InvalidInputError as exc:
        raise FileFormatError(f"actor checkpoint {path}: {exc}") from None
    return LoadedActor(meta=meta, actor=actor)


# ---------------------------------------------------------------------------- controllers
def _clearance(obs: Any) -> tuple[float, np.ndarray]:
    d = getattr(obs, "distance", None)
    g = getattr(obs, "grad_q", None)
    if d is None or g is None:
        raise InvalidInputError("obs: must be a Clearance with its gradient (the "
                                f"SignedDistanceObservation), got {type(obs).__name__}")
    return float(d), g


class _ActorBase:
    #: The actor class the controller runs.
    actor_type: type[Any] = NumpyActor  # Any: a bare ``type`` narrows the actor to object

    def __init__(self, actor: Any, u_max: Any, control_dt: float | None = None) -> None:
        if not isinstance(actor, self.actor_type):
            raise InvalidInputError(f"actor: must be a {self.actor_type.__name__}, got "
                                    f"{type(actor).__name__}")
        self.actor = actor
        self.u_max = bounds(u_max, "u_max", actor.n_dof).copy()
        self._neg_u_max = -self.u_max
        self.control_dt = (SimulationSettings().control_dt if control_dt is None
                           else positive(control_dt, "control_dt"))

    def _inputs(self, q: Any, q_goal: Any) -> tuple[np.ndarray, np.ndarray]:
        n = self.actor.n_dof
        return array(q, "q", 1, n), array(q_goal, "q_goal", 1, n)

    def _command(self, q: np.ndarray, obs: Any, q_goal: np.ndarray
                 ) -> tuple[float, np.ndarray | None, np.ndarray]:
        """(d, ∂d/∂q, u_RL) at q: the actor's action as a goal-limited command [rad/s]
        (∂d/∂q None where the observation has none: a cloud actor)."""
        d, g = _clearance(obs)
        a = self.actor.action(q, q_goal, d, g)
        return d, g, goal_limited_command(a, q, q_goal, self.u_max, self.control_dt)


class ActorController(_ActorBase):
    """sRL: the actor's command u = a·u_max, no joint past its goal within a control step
    (:func:`~cbfinc.rl.action.goal_limited_command`), |u_i| <= u_max_i; a
    :class:`~cbfinc.control.controller.Controller` whose ``obs`` is a
    :class:`~cbfinc.geometry.world.Clearance`.

    Args:
        actor: the NumPy actor.
        u_max: (n,) joint velocity bounds [rad/s].
        control_dt: the control period the command is held for [s] (None: 1/30 s).
    """

    def step(self, q: Any, obs: Any, q_goal: Any, t: float = 0.0) -> ControlStep:
        """The actor's command at (n,) q toward (n,) q_goal (``t`` is unused)."""
        q_arr, goal = self._inputs(q, q_goal)
        t0 = time.perf_counter()
        _, _, u = self._command(q_arr, obs, goal)
        return ControlStep(u=u, u_nominal=u, h=math.nan, slack=0.0, active=False,
                           timings={"nominal": time.perf_counter() - t0})


class SoptController(_ActorBase):
    """sOpt (OptLayer): min ‖u − u_RL‖² + p·r s.t. ∂h/∂q·u + α h <= r, r >= 0, |u_i| <= u_max_i,
    with h = margin − d and ∂h/∂q = −∂d/∂q from the exact clearance (h < 0 safe): the same
    exact QP as :class:`~cbfinc.control.cbf_filter.CbfQpFilter`, with the actor as nominal.

    Args:
        actor: the NumPy actor.
        u_max: (n,) joint velocity bounds [rad/s].
        settings: α, p and the margin (None: the defaults).
        control_dt: the control period the command is held for [s] (None: 1/30 s).
    """

    def __init__(self, actor: NumpyActor, u_max: Any, settings: SoptSettings | None = None,
                 control_dt: float | None = None) -> None:
        super().__init__(actor, u_max, control_dt)
        if settings is not None and not isinstance(settings, SoptSettings):
            raise InvalidInputError(
                f"settings: must be a SoptSettings, got {type(settings).__name__}")
        self.settings = settings or SoptSettings()

    def step(self, q: Any, obs: Any, q_goal: Any, t: float = 0.0) -> ControlStep:
        """The projected command at (n,) q toward (n,) q_goal (``t`` is unused: static h)."""
        q_arr, goal = self._inputs(q, q_goal)
        cfg = self.settings
        t0 = time.perf_counter()
        d, g, u_rl = self._command(q_arr, obs, goal)
        t1 = time.perf_counter()
        con = CbfConstraint.of(cfg.margin - d, -np.asarray(g, dtype=np.float64), 0.0, cfg.alpha,
                               self.actor.n_dof)
        sol = solve_cbf_qp_unchecked(u_rl, con.a, con.b, self.u_max, self._neg_u_max,
                                     cfg.penalty)
        t2 = time.perf_counter()
        return ControlStep(u=sol.u, u_nominal=u_rl, h=con.h, slack=sol.slack,
                           active=sol.active and bool(np.any(sol.u != u_rl)),
                           timings={"nominal": t1 - t0, "qp": t2 - t1})

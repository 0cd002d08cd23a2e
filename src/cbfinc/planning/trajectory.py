"""Time-stamped joint-space trajectories: the output of every planner, and their file formats.

A :class:`Trajectory` is a polyline in joint space with a time stamp per state. Between two
states the motion is linear in time (exact for the single integrator q̇ = u under a zero-order
hold, and for a planner's straight-line edges).

Files (written and read through :mod:`cbfinc.files`: atomic writes that refuse special
targets, reads of regular files of at most :data:`cbfinc.files.MAX_JSON_BYTES`):

* CSV: a header ``t,q1,...,qn`` then one row per state of plain comma-separated numbers (no
  quoting); floats written with ``repr`` precision, so a round trip is exact.
* JSON: ``{"format": "cbfinc.trajectory", "version": 1, "times": [...], "states": [[...], ...]}``,
  decoded strictly (:func:`cbfinc.files.loads_json`).
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from cbfinc import files
from cbfinc._checks import as_real_array
from cbfinc.errors import FileFormatError, InvalidInputError

FORMAT_NAME = "cbfinc.trajectory"
FORMAT_VERSION = 1


#: Longest number accepted in a CSV field [characters]; ``repr`` of a double is at most 24.
MAX_NUMBER_CHARS = 64


#: Most samples :meth:`Trajectory.resample` makes (over 90 hours at 30 Hz): a tiny ``dt``
#: would otherwise exhaust the memory.
MAX_SAMPLES = 10_000_000


def _sorted_union(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The sorted distinct values of the 1-D float arrays ``a`` and ``b`` (no NaN): what
    ``np.union1d`` returns, without its import of ``numpy.ma`` (``np.unique`` asks whether
    the array is masked), ~20 ms of ``cbfinc plan``'s time to its answer."""
    u = np.concatenate((a, b))
    u.sort()
    keep = np.empty(len(u), dtype=bool)
    keep[:1] = True
    keep[1:] = u[1:] != u[:-1]
    return u[keep]


@dataclass(frozen=True, eq=False)
class Trajectory:
    """A time-stamped joint-space path.

    Attributes:
        times: (T,) time stamps [s], non-decreasing (absolute scene times for a planner path).
        states: (T, n) joint angles [rad], one row per time stamp.

    Both arrays are read-only float64 copies. Use :meth:`equals` to compare two trajectories
    (``==`` is identity, since element-wise array equality has no single truth value).
    """

    times: np.ndarray
    states: np.ndarray

    def __post_init__(self) -> None:
        # copies: the caller's arrays may change later; complex and text refused on one line
        times = np.array(as_real_array(self.times, "times"), copy=True)
        states = np.array(as_real_array(self.states, "states"), copy=True)
        if times.ndim != 1 or len(times) < 1:
            raise InvalidInputError(
                f"times: must have shape (T,) with T >= 1, got shape {times.shape}"
            )
        if states.ndim != 2 or states.shape[0] != len(times) or states.shape[1] < 1:
            raise InvalidInputError(
                f"states: must have shape ({len(times)}, n) to match times, got shape "
                f"{states.shape}"
            )
        if not np.all(np.isfinite(times)):
            raise InvalidInputError("times: must be finite")
        if not np.all(np.isfinite(states)):
            raise InvalidInputError("states: must be finite")
        if np.any(np.diff(times) < 0.0):
            k = int(np.flatnonzero(np.diff(times) < 0.0)[0])
            raise InvalidInputError(
                f"times: must be non-decreasing, got times[{k}] = {times[k]!r} > "
                f"times[{k + 1}] = {times[k + 1]!r}"
            )
        times.flags.writeable = False
        states.flags.writeable = False
        object.__setattr__(self, "times", times)
        object.__setattr__(self, "states", states)

    # ------------------------------------------------------------------ queries
    def __len__(self) -> int:
        """Number of states T."""
        return len(self.times)

    @property
    def n_dof(self) -> int:
        """Number of joints n."""
        return self.states.shape[1]

    @property
    def duration(self) -> float:
        """times[-1] − times[0] [s]."""
        return float(self.times[-1] - self.times[0])

    @property
    def length(self) -> float:
        """Euclidean joint-space length of the polyline [rad]."""
        if len(self) < 2:
            return 0.0
        return float(np.sum(np.linalg.norm(np.diff(self.states, axis=0), axis=1)))

    def equals(self, other: object) -> bool:
        """Whether ``other`` is a Trajectory with exactly the same times and states."""
        return (
            isinstance(other, Trajectory)
            and np.array_equal(self.times, other.times)
            and np.array_equal(self.states, other.states)
        )

    def at(self, t: float | np.ndarray) -> np.ndarray:
        """States at time(s) ``t`` [s] by linear interpolation, clamped to the end states.

        Args:
            t: a time or an (M,) array of times [s].

        Returns:
            (n,) or (M, n) joint angles [rad].
        """
        tq = np.asarray(t, dtype=np.float64)
        if not np.all(np.isfinite(tq)):
            raise InvalidInputError("t: must be finite")
        flat = np.atleast_1d(tq)
        if len(self) == 1:
            out = np.repeat(self.states, len(flat), axis=0)
        else:
            # np.interp needs increasing x; repeated time stamps (zero-duration steps) are
            # allowed in a trajectory, and interp then takes the later state, which is fine.
            out = np.column_stack(
                [np.interp(flat, self.times, self.states[:, j]) for j in range(self.n_dof)]
            )
        return out[0] if tq.ndim == 0 else out

    def resample(self, dt: float = 1.0 / 30.0, *, keep_corners: bool = False) -> Trajectory:
        """The trajectory at a fixed rate: times t0, t0 + dt, ... and the final time.

        Linear interpolation between stored states. The final state is always kept (its time
        is appended when it does not fall on the grid), so the resampled path ends where this
        one does. Without ``keep_corners``, a coarse ``dt`` can cut corners that the original
        path went around; with it, the stored states where the velocity changes are kept too,
        so the result is the same piecewise-linear path (the one the planner validated).

        Args:
            dt: sampling period [s], > 0 (default: the 30 Hz control rate).
            keep_corners: also keep every stored state where the velocity changes.
        """
        if isinstance(dt, bool) or not isinstance(dt, int | float | np.integer | np.floating):
            raise InvalidInputError(f"dt: must be a real number, got {type(dt).__name__}")
        if not (math.isfinite(dt) and dt > 0):
            raise InvalidInputError(f"dt: must be finite and > 0 s, got {dt!r}")
        dt = float(dt)  # an int beyond int64 (2**64) would overflow the grid's arithmetic
        t0, t1 = float(self.times[0]), float(self.times[-1])
        count = int(math.floor((t1 - t0) / dt + 1e-9)) + 1
        if count > MAX_SAMPLES:  # refused before the grid is allocated
            raise InvalidInputError(f"dt: {dt!r} s gives {count} samples over {t1 - t0:g} s, "
                                    f"more than {MAX_SAMPLES}")
        grid = t0 + dt * np.arange(count)
        grid = grid[grid <= t1]
        if t1 - grid[-1] > 1e-9 * max(1.0, abs(t1)):
            grid = np.append(grid, t1)
        else:
            grid[-1] = t1
        if keep_corners and len(self.times) > 2:
            # the stored states where the velocity changes: with them the resampled path is the
            # stored piecewise-linear path exactly (no corner is cut between grid points)
            dtimes = np.diff(self.times)
            moving = dtimes > 0
            vel = np.zeros_like(self.states[1:])
            vel[moving] = np.diff(self.states, axis=0)[moving] / dtimes[moving, None]
            turn = np.flatnonzero(np.any(np.abs(np.diff(vel, axis=0)) > 1e-9, axis=1)) + 1
            grid = _sorted_union(grid, self.times[turn])
        states = self.at(grid)
        states[-1] = self.states[-1]
        return Trajectory(grid, states)

    # ------------------------------------------------------------------ CSV
    def to_csv(self, path: str | os.PathLike) -> None:
        """Write the trajectory as CSV (header ``t,q1,...,qn``), atomically, exact floats."""
        lines = [",".join(["t", *(f"q{j + 1}" for j in range(self.n_dof))])]
        for t, q in zip(self.times.tolist(), self.states.tolist(), strict=True):
            lines.append(",".join([repr(t), *(repr(v) for v in q)]))
        files.write_text(path, "\n".join(lines) + "\n", name="trajectory")

    @classmethod
    def from_csv(cls, path: str | os.PathLike) -> Trajectory:
        """Read a CSV written by :meth:`to_csv`; raise FileFormatError naming the problem.

        Each data line holds n + 1 plain numbers of at most :data:`MAX_NUMBER_CHARS`
        characters; blank lines are skipped and a trailing carriage return is ignored.
        """
        p = Path(path)
        text = files.read_text(p, "trajectory")
        rows = [(i, line.rstrip("\r")) for i, line in enumerate(text.split("\n"), start=1)
                if line.strip()]
        if not rows:
            raise FileFormatError(f"{p}: empty file; expected a header 't,q1,...,qn'")
        header = [h.strip() for h in rows[0][1].split(",")]
        n = len(header) - 1
        expected = ["t", *(f"q{j + 1}" for j in range(n))]
        if n < 1 or header != expected:
            shown = ",".join(header)
            shown = shown if len(shown) <= 80 else shown[:80] + "..."
            raise FileFormatError(f"{p}: header must be 't,q1,...,qn', got {shown!r}")
        if len(rows) < 2:
            raise FileFormatError(f"{p}: no data rows after the header")
        data = np.empty((len(rows) - 1, n + 1))
        for k, (i, line) in enumerate(rows[1:]):
            fields = line.split(",")
            if len(fields) != n + 1:
                raise FileFormatError(f"{p}: line {i}: expected {n + 1} values, got {len(fields)}")
            for j, v in enumerate(fields):
                if len(v) > MAX_NUMBER_CHARS:
                    raise FileFormatError(
                        f"{p}: line {i}: value {j + 1} has {len(v)} characters, a number has "
                        f"at most {MAX_NUMBER_CHARS}"
                    )
                try:
                    data[k, j] = float(v)
                except ValueError:
                    raise FileFormatError(
                        f"{p}: line {i}: values must be numbers, got {v!r}"
                    ) from None
        try:
            return cls(data[:, 0], data[:, 1:])
        except InvalidInputError as exc:
            raise FileFormatError(f"{p}: {exc}") from None

    # ------------------------------------------------------------------ JSON
    def to_dict(self) -> dict[str, Any]:
        """The JSON-ready ``cbfinc.trajectory`` v1 dictionary."""
        return {
            "format": FORMAT_NAME,
            "version": FORMAT_VERSION,
            "times": self.times.tolist(),
            "states": self.states.tolist(),
        }

    @classmethod
    def from_dict(cls, data: Any, source: str = "trajectory") -> Trajectory:
        """Build from a ``cbfinc.trajectory`` v1 dictionary; FileFormatError names ``source``."""
        if not isinstance(data, dict):
            raise FileFormatError(f"{source}: top level must be a JSON object")
        files.check_format(data, where=source, fmt=FORMAT_NAME, version=FORMAT_VERSION)
        unknown = set(data) - {"format", "version", "times", "states"}
        if unknown:
            raise FileFormatError(f"{source}: unknown keys {sorted(unknown)}")
        for key in ("times", "states"):
            if key not in data:
                raise FileFormatError(f"{source}: missing key {key!r}")
        _json_numbers(data["times"], f"{source}: times", depth=1)
        _json_numbers(data["states"], f"{source}: states", depth=2)
        try:
            return cls(data["times"], data["states"])
        except InvalidInputError as exc:
            raise FileFormatError(f"{source}: {exc}") from None

    def to_json(self, path: str | os.PathLike) -> None:
        """Write the trajectory as ``cbfinc.trajectory`` v1 JSON, atomically, exact floats."""
        files.write_text(path, json.dumps(self.to_dict(), allow_nan=False) + "\n",
                         name="trajectory")

    @classmethod
    def from_json(cls, path: str | os.PathLike) -> Trajectory:
        """Read a file written by :meth:`to_json`; raise FileFormatError naming the problem."""
        p = Path(path)
        return cls.from_dict(files.loads_json(files.read_bytes(p, "trajectory"), str(p)), str(p))


def _json_numbers(value: Any, where: str, depth: int) -> None:
    """Check that decoded JSON ``value`` is a list (of lists, ``depth`` deep) of numbers.

    NumPy would turn ``"1"`` and ``true`` into 1.0: a file holding them is malformed, not a
    trajectory.
    """
    rows = [value]
    for level in range(depth):
        if not all(isinstance(r, list) for r in rows):
            raise FileFormatError(f"{where}: must be {'lists of ' * (depth - level)}numbers")
        rows = [x for r in rows for x in r]
    bad = next((x for x in rows if isinstance(x, bool) or not isinstance(x, int | float)), None)
    if bad is not None:
        raise FileFormatError(f"{where}: must hold only numbers, got {bad!r}")


# ---------------------------------------------------------------------------- timing
def segment_duration(q0: np.ndarray, q1: np.ndarray, u_max: np.ndarray) -> float:
    """Shortest duration [s] of the straight motion (n,) q0 → q1 [rad] under |q̇_i| ≤ u_max_i.

    The slowest joint sets it: max_i |Δq_i| / u_max_i, with (n,) ``u_max`` [rad/s] > 0. Every
    straight joint-space motion cbfinc plans (a straight-line edge, a goal join, BIT*'s
    waypoints) is timed this way, so its velocity stays within the bounds.
    """
    return float(np.max(np.abs(np.asarray(q1, dtype=float) - np.asarray(q0, dtype=float))
                        / u_max))


def timed_polyline(states: np.ndarray, u_max: np.ndarray, t0: float = 0.0) -> Trajectory:
    """(K, n) waypoints [rad] as a :class:`Trajectory` from time ``t0`` [s], each segment
    timed with :func:`segment_duration` under the (n,) velocity bounds ``u_max`` [rad/s]."""
    states = np.asarray(states, dtype=float)
    dt = [segment_duration(a, b, u_max) for a, b in zip(states[:-1], states[1:], strict=True)]
    return Trajectory(t0 + np.concatenate([[0.0], np.cumsum(dt)]), states)

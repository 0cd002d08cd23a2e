"""The state observation of the RL baselines, as the actor's input vector.

The policy sees [q, q_goal, d, ∂d/∂q] (the issue's state observation; the same exact clearance
the sCBF consumes) and, as a redundant feature, q_goal − q, each entry scaled into [-1, 1]:

* q and q_goal: ``(q − centre) / half_range`` of the joint limits (as the CBF MLP normalises q);
* q_goal − q: ``tanh((q_goal − q) / DELTA_SCALE)``, steep within a few tenths of a radian of
  the goal, where the actor needs resolution (range-scaled, as in ``cbfinc.rlactor`` v1, a
  0.07 rad step was a change of 0.01 in the input);
* d: ``tanh(d / DISTANCE_SCALE)``, steep near the obstacles and bounded far from them;
* ∂d/∂q: divided joint by joint by ``robot.reach`` (a bound on |∂d/∂q_i| [m/rad]).

q_goal − q is a function of the other inputs; given explicitly, the direction to the goal is
almost linear in the input (added after DDPG runs on q and q_goal alone learned no reaching:
docs/models.md). The vector has 4n + 1
entries in the order q (n), q_goal (n), q_goal − q (n), d (1), ∂d/∂q (n). No torch or gymnasium
here: the planner's controllers use it in the inner loop.
"""

from __future__ import annotations

import math

import numpy as np

from cbfinc.errors import InvalidInputError

#: d [m] at which tanh(d / DISTANCE_SCALE) reaches tanh(1) ≈ 0.76.
DISTANCE_SCALE = 0.2
#: Goal offset [rad] at which tanh(Δq / DELTA_SCALE) reaches tanh(1) ≈ 0.76.
DELTA_SCALE = 0.5


class StateEncoding:
    """Maps (q, q_goal, d, ∂d/∂q) to the actor's (4n + 1,) input.

    Args:
        lower, upper: (n,) joint limits [rad], upper > lower.
        reach: (n,) per-joint bound on |∂d/∂q_i| [m/rad], > 0 (``Robot.reach``).
    """

    def __init__(self, lower: np.ndarray, upper: np.ndarray, reach: np.ndarray) -> None:
        lower = np.asarray(lower, dtype=np.float64)
        upper = np.asarray(upper, dtype=np.float64)
        reach = np.asarray(reach, dtype=np.float64)
        n = lower.shape[0]
        if lower.ndim != 1 or upper.shape != (n,) or reach.shape != (n,) or n == 0:
            raise InvalidInputError(f"lower, upper, reach: must be (n,) arrays, got shapes "
                                    f"{lower.shape}, {upper.shape}, {reach.shape}")
        if not (np.all(upper > lower) and np.all(reach > 0) and np.all(np.isfinite(reach))):
            raise InvalidInputError("lower, upper, reach: must have upper > lower and reach > 0")
        self.n = n
        self._centre = 0.5 * (upper + lower)
        self._inv_half = 2.0 / (upper - lower)
        self._inv_reach = 1.0 / reach
        self._x = np.empty(4 * n + 1)

    @classmethod
    def of_robot(cls, robot) -> StateEncoding:
        """The encoding of a :class:`~cbfinc.robots.robot.Robot`."""
        return cls(robot.lower, robot.upper, robot.reach)

    @property
    def size(self) -> int:
        """Length of the encoded vector, 4n + 1."""
        return 4 * self.n + 1

    def encode_goal(self, q: np.ndarray, q_goal: np.ndarray, out: np.ndarray | None = None
                    ) -> np.ndarray:
        """The (3n,) part [q, q_goal, tanh((q_goal − q) / DELTA_SCALE)], scaled as in
        :meth:`encode` (the oRL actor's state input, without the clearance), into ``out``.

        Args:
            q, q_goal: (n,) joint angles [rad].
            out: (3n,) float64 buffer to write (None: a new array).
        """
        n = self.n
        if np.shape(q) != (n,) or np.shape(q_goal) != (n,):
            raise InvalidInputError(f"q, q_goal: must have shape ({n},), got "
                                    f"{np.shape(q)}, {np.shape(q_goal)}")
        x = np.empty(3 * n) if out is None else out
        np.multiply(q - self._centre, self._inv_half, out=x[:n])
        np.multiply(q_goal - self._centre, self._inv_half, out=x[n:2 * n])
        np.tanh((q_goal - q) * (1.0 / DELTA_SCALE), out=x[2 * n:3 * n])
        np.clip(x, -1.0, 1.0, out=x)
        if not np.all(np.isfinite(x)):
            raise InvalidInputError("observation: q and q_goal must be finite")
        return x

    def encode(self, q: np.ndarray, q_goal: np.ndarray, d: float, d_grad: np.ndarray
               ) -> np.ndarray:
        """The (4n + 1,) float64 input, clipped to [-1, 1] (a view of a reused buffer: copy it
        to keep it).

        Args:
            q, q_goal: (n,) joint angles [rad].
            d: signed distance to the scene [m].
            d_grad: (n,) ∂d/∂q [m/rad].
        """
        n, x = self.n, self._x
        if np.shape(d_grad) != (n,):
            raise InvalidInputError(f"d_grad: must have shape ({n},), got {np.shape(d_grad)}")
        self.encode_goal(q, q_goal, out=x[:3 * n])
        x[3 * n] = math.tanh(float(d) / DISTANCE_SCALE)
        np.multiply(d_grad, self._inv_reach, out=x[3 * n + 1:])
        np.clip(x, -1.0, 1.0, out=x)
        if not np.all(np.isfinite(x)):
            raise InvalidInputError("observation: q, q_goal, d and ∂d/∂q must be finite")
        return x

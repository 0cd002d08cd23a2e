"""The action space of the RL baselines: an action a ∈ [-1, 1]ⁿ is the velocity command
u = a ⊙ u_max, except that no joint is driven past its goal within one control step.

Why the goal limit: a deterministic tanh actor trained with DDPG learns the direction to the
goal within a few thousand steps but not the last-mile precision, so it circles a 0.2 rad goal
ball without entering it (0 of 50 evaluation episodes reached the goal in an empty scene, with
the goal direction learned: docs/models.md). Limiting |u_i| to |q_goal,i − q_i| / Δt makes
"full speed toward the goal" land on the goal, the way a proportional or LQR controller
slows down by construction. It is the same map in the training environment and in the
planner's controllers, so the actor is trained on the actions it takes. No torch here.
"""

from __future__ import annotations

import numpy as np


def goal_limited_command(a: np.ndarray, q: np.ndarray, q_goal: np.ndarray, u_max: np.ndarray,
                         control_dt: float) -> np.ndarray:
    """The command u [rad/s] of action ``a``: clip(a, −1, 1) ⊙ u_max, each joint limited to
    |q_goal,i − q_i| / ``control_dt`` in magnitude.

    Args:
        a: (n,) action (values outside [-1, 1] are clipped).
        q, q_goal: (n,) configuration and goal [rad].
        u_max: (n,) velocity bounds [rad/s], > 0.
        control_dt: the control period [s] over which u is held, > 0.

    Returns:
        (n,) float64 command with |u_i| <= min(u_max,i, |q_goal,i − q_i| / control_dt).
    """
    u = np.clip(np.asarray(a, dtype=np.float64), -1.0, 1.0) * u_max
    limit = np.minimum(u_max, np.abs(q_goal - q) / control_dt)
    return np.clip(u, -limit, limit)

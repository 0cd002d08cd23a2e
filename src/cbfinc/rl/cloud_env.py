"""The point-cloud observation of the oRL baseline: :class:`ReachEnv` seeing the scene as the
oCBF and oIL do.

Everything but the observation is :class:`~cbfinc.rl.env.ReachEnv`'s (scenes, start/goal
sampling, dynamics, reward, horizon). At each episode the scene's *full* observation is built
with the :class:`~cbfinc.cbf.inputs.CloudInputs` defaults (N = 1024 area-weighted box-surface
points with normals from a seed drawn from the environment's ``np_random``, each link's
K = 16 nearest points plus its floor point, in the link's frame), exactly as oIL and the
oCBF build it. The observation is one float32 vector::

    [ (q − c)/r (n), (q_goal − c)/r (n), tanh((q_goal − q)/0.5) (n),   # StateEncoding's
      link-frame points (L · M · 6), link-major: link ℓ, point m, (p' [m], n') ]

with M = K + 1 (:func:`split_observation` undoes it). The clearance d, ∂d/∂q is *not* observed:
the scene is seen only through the clouds. Cost per step: the collision checks of the sim
steps and one cloud rebuild (docs/models.md, "oRL actor").
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from cbfinc.cbf.inputs import CloudInputs
from cbfinc.control.dynamics import SimulationSettings
from cbfinc.errors import InvalidInputError
from cbfinc.geometry.link_frames import POINT_FEATURES
from cbfinc.rl.env import ReachEnv, ReachEnvSettings
from cbfinc.robots.robot import Robot

if TYPE_CHECKING:
    from cbfinc.geometry.point_cloud import FullCloudObservation

#: Bound of the cloud entries in the observation space [m] (link-frame points of the
#: training scenes lie within ~2 m; normals are unit).
CLOUD_BOUND = 10.0


def cloud_shape(robot: Robot, inputs: CloudInputs) -> tuple[int, int, int]:
    """(L, M, 6): the link frames, points per link (K + the floor point) and point features of
    ``robot``'s full observation under ``inputs``."""
    return robot.model.njoints - 1, inputs.points_per_link + 1, POINT_FEATURES


def split_observation(obs: np.ndarray, n_dof: int, shape: tuple[int, int, int]
                      ) -> tuple[np.ndarray, np.ndarray]:
    """(state (B, 3n), clouds (B, L, M, 6)) views of (B, 3n + L·M·6) observations."""
    obs = np.asarray(obs)
    if obs.ndim != 2 or obs.shape[1] != 3 * n_dof + int(np.prod(shape)):
        raise InvalidInputError(f"obs: must have shape (B, {3 * n_dof + int(np.prod(shape))}), "
                                f"got {obs.shape}")
    return obs[:, :3 * n_dof], obs[:, 3 * n_dof:].reshape(obs.shape[0], *shape)


class CloudReachEnv(ReachEnv):
    """:class:`ReachEnv` with the point-cloud observation (module docstring).

    Args:
        robot, settings, sim: as :class:`ReachEnv`.
        inputs: the cloud construction (None: the :class:`CloudInputs` defaults, oIL's and the
            oCBF's).
    """

    def __init__(self, robot: Robot, settings: ReachEnvSettings | None = None,
                 sim: SimulationSettings | None = None, inputs: CloudInputs | None = None
                 ) -> None:
        super().__init__(robot, settings, sim)
        if inputs is not None and not isinstance(inputs, CloudInputs):
            raise InvalidInputError(
                f"inputs: must be a CloudInputs, got {type(inputs).__name__}")
        import gymnasium as gym

        self.inputs = inputs or CloudInputs()
        self.cloud_shape = cloud_shape(robot, self.inputs)
        n, size = robot.n_dof, int(np.prod(self.cloud_shape))
        low = np.concatenate([-np.ones(3 * n), np.full(size, -CLOUD_BOUND)]).astype(np.float32)
        self.observation_space = gym.spaces.Box(low, -low, dtype=np.float32)
        self._size = len(low)
        self._cloud: FullCloudObservation | None = None

    def _draw_episode(self) -> None:
        super()._draw_episode()
        seed = int(self.np_random.integers(2**31))
        cloud = self.inputs.observation(self.robot, self.world, kind="full", seed=seed)
        self._cloud = cloud
        if cloud.spec.shape[1] != self.cloud_shape[1]:
            raise InvalidInputError("scene: must have a floor (the training scenes do)")

    def _observe(self) -> np.ndarray:
        n = self.robot.n_dof
        cloud = self._cloud
        assert cloud is not None  # drawn with the episode, before any observation
        out = np.empty(self._size, dtype=np.float32)
        out[:3 * n] = self.encoding.encode_goal(self.q, self.q_goal)
        out[3 * n:] = cloud.observe(self.q).features.reshape(-1)
        return out

"""``ocbf-rrt``: oCBF-INC-RRT, the nominal LQR filtered by the learned point-cloud CBF (oCBF-INF)
and rolled out toward the sample; every edge is still validated by the motion validator.

The controller sees the scene as a point cloud: the full observation (N box-surface points,
default) or the two arm LiDARs (``observation="lidar"``), each link's cloud in that link's frame
(:class:`~cbfinc.cbf.inputs.CloudInputs`: the K points nearest each link and the floor point,
as the model was trained).
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Literal

from cbfinc import _checks
from cbfinc.errors import InvalidInputError
from cbfinc.methods.method import Artefact, SteerRecipe, full_and_lidar
from cbfinc.methods.scbf import tuned_cbf

if TYPE_CHECKING:  # the registry is imported by the CLI's --help: no control code at import
    from cbfinc.cbf.checkpoint import LoadedCbf
    from cbfinc.control.cbf_filter import CbfQpSettings
    from cbfinc.robots.robot import Robot

OBSERVATIONS = ("full", "lidar")


@dataclass(frozen=True)
class OcbfSteerSettings:
    """The CBF controller of oCBF-INC-RRT.

    Attributes:
        cbf: α and the slack price p of the CBF-QP (sCBF-INC-RRT's tuned α = 1.0, p = 5000:
            :func:`~cbfinc.methods.scbf.tuned_cbf`).
        observation: ``"full"`` (N area-weighted box-surface points, default) or ``"lidar"``
            (two simulated LiDARs on the arm: a partial observation).
        velocity_term: add the drift ∂h/∂o·ȯ of moving boxes to the CBF condition: exact from
            the points' velocities with the full observation, estimated from consecutive
            observations with the LiDARs (:mod:`cbfinc.cbf.pointcloud_barrier`). Off by default:
            the planner's scenes are static (exact term 0, estimate only noise).
        lie_mode: ``"exact"`` (default) or the paper's one-sided difference ``"numeric"``.
        compiled_rollout: run the control steps in the compiled roll-out loop
            (:mod:`cbfinc.compiled.cloud_rollout`; the full observation of a static scene
            with the exact Lie derivative and no velocity term, else the step-by-step path).
            It agrees with the step-by-step path to float32 round-off, not bit for bit, and a
            tree can then take another branch; so ``ocbf-rrt`` (whose shipped rows were made
            step by step) keeps it off, ``ocbf-rrtc`` turns it on.
    """

    cbf: CbfQpSettings = field(default_factory=tuned_cbf)
    observation: Literal["full", "lidar"] = "full"
    velocity_term: bool = False
    lie_mode: Literal["exact", "numeric"] = "exact"
    compiled_rollout: bool = False

    def __post_init__(self) -> None:
        from cbfinc.control.cbf_filter import CbfQpSettings

        if not isinstance(self.cbf, CbfQpSettings):
            raise InvalidInputError(f"cbf: must be a CbfQpSettings, got {type(self.cbf).__name__}")
        _checks.choice(self.observation, "observation", OBSERVATIONS)
        _checks.choice(self.lie_mode, "lie_mode", ("exact", "numeric"))
        if not isinstance(self.velocity_term, bool):
            raise InvalidInputError(f"velocity_term: must be a bool, got {self.velocity_term!r}")
        if not isinstance(self.compiled_rollout, bool):
            raise InvalidInputError("compiled_rollout: must be a bool, got "
                                    f"{self.compiled_rollout!r}")


def load_ocbf_model(robot: Robot, model_path: str | os.PathLike | None = None) -> LoadedCbf:
    """A trained oCBF-INF checkpoint for ``robot`` (torch is needed to read it).

    Args:
        robot: the checkpoint's robot name, joint count and limits must be this robot's.
        model_path: the checkpoint (None: the robot's shipped one).
    Raises:
        InvalidInputError: a checkpoint of another kind (a state model) or another robot.
    """
    from cbfinc.cbf.checkpoint import load_checkpoint
    from cbfinc.cbf.inputs import CloudInputs
    from cbfinc.methods.profiles import get_profile

    path = (Path(model_path) if model_path is not None
            else get_profile(robot).model_path(OCBF_MODEL.name))
    loaded = load_checkpoint(path, expected_robot=robot.name, robot=robot)
    if loaded.inputs.kind != CloudInputs.kind:
        raise InvalidInputError(f"checkpoint {path}: must be a point-cloud (oCBF-INF) model, "
                                f"got kind {loaded.inputs.kind!r}")
    return loaded


OCBF_MODEL = Artefact(
    name="ocbf_model", what="oCBF model", load=load_ocbf_model,
    hint="train it with `cbfinc train --robot {robot} --observation pointcloud ...`",
)


def _inputs(artefacts=None):
    from cbfinc.cbf.inputs import CloudInputs

    return CloudInputs() if artefacts is None else artefacts[OCBF_MODEL.name].inputs


def _observation(world, settings=None, artefacts=None):
    cfg = settings or OcbfSteerSettings()
    return _inputs(artefacts).observation(world.robot, world, kind=cfg.observation)


def _filter(robot, artefacts, settings, observation=None):
    from cbfinc.control import CbfQpFilter, LqrController

    cfg = settings or OcbfSteerSettings()
    loaded = artefacts[OCBF_MODEL.name]
    if loaded.numpy_model.n_dof != robot.n_dof:
        raise InvalidInputError(f"the oCBF model has {loaded.numpy_model.n_dof} joints but "
                                f"robot '{robot.name}' has {robot.n_dof}")
    if cfg.lie_mode == "numeric" and observation is None:
        raise InvalidInputError("lie_mode: 'numeric' needs the observation (plan with the "
                                "method's steer), got a stand-alone controller")
    barrier = loaded.inputs.barrier(loaded.numpy_model, observation, lie_mode=cfg.lie_mode,
                                    velocity_term=cfg.velocity_term,
                                    compiled=cfg.compiled_rollout)
    return CbfQpFilter(barrier, LqrController(robot.u_max), cfg.cbf)


def _steer(robot, world, artefacts, settings, observation):
    from cbfinc.planning import ControllerSteer

    obs = observation if observation is not None else _observation(world, settings, artefacts)
    return ControllerSteer(_filter(robot, artefacts, settings, obs), observe=obs.observe)


OCBF_STEER = SteerRecipe(name="ocbf", build_steer=_steer, build_controller=_filter,
                         observation=_observation, artefacts=(OCBF_MODEL,),
                         settings_type=OcbfSteerSettings)
#: ``ocbf-rrt`` and the same seeing the scene through the two arm LiDARs, ``ocbf-rrt-lidar``.
OCBF_RRT, OCBF_RRT_LIDAR = full_and_lidar(
    "ocbf-rrt", "oCBF-INC-RRT",
    "oCBF-INC-RRT: the LQR filtered by the learned point-cloud oCBF-INF CBF-QP (full "
    "observation; `--observation lidar` for the arm's LiDARs)", OCBF_STEER, in_arena=True)

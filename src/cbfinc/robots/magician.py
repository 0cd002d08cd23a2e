"""The Dobot Magician, built from the generated serial model (:mod:`.magician_description`);
its velocity and acceleration bounds and floor exemptions are in its robot folder,
``cbfinc/robots/folders/magician/``."""

from __future__ import annotations

from cbfinc.robots.magician_description import DEFAULT_SCALE, magician_srdf, magician_urdf
from cbfinc.robots.robot import Robot

__all__ = ["magician"]


def magician(scale: float = DEFAULT_SCALE) -> Robot:
    """The 4-DoF serial Magician model, every length multiplied by ``scale``.

    The floor is not checked against the base (``magician_base``) and the yaw body
    (``magician_link1``), which sit on it. Every joint's velocity bound is 3.15 rad/s, its
    acceleration bound 10 rad/s² (our choice, see
    :data:`~cbfinc.robots.magician_description.ACCELERATION_LIMIT`).

    Args:
        scale: uniform scale factor (finite, > 0); 2.0, the default, matches the CBF-INC-RRT
            benchmark workspace, 1.0 is the real robot.

    Raises:
        InvalidInputError: ``scale`` is not a finite real number > 0.
    """
    from cbfinc.robots.robot_profile import robot_keywords, shipped_profile

    return Robot.from_urdf_string(magician_urdf(scale), magician_srdf(),
                                  **robot_keywords(shipped_profile("magician")))

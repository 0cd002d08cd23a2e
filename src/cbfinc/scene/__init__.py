"""Scenes: oriented cuboid obstacles, random scene generators and the JSON scene file format.

Public API:

* :class:`Box`, :class:`Cylinder`, :class:`Sphere`, :class:`Capsule`, :class:`Scene` - immutable
  obstacle and scene types (metres, seconds).
* :func:`training_scene`, :func:`test_scene`, :func:`controller_scene` - the paper's scene
  distributions, deterministic given a :class:`numpy.random.Generator`.
* :func:`crowds_base`, :func:`footprint_distance_to_z_axis` - the test scenes' base-clearance rule.
* :func:`save_scene`, :func:`load_scene`, :func:`scene_to_dict`, :func:`scene_from_dict` - the
  ``cbfinc.scene`` JSON format (v1: boxes; v2: with primitives) (see docs/formats.md).
"""

from cbfinc.scene.box import Box
from cbfinc.scene.generate import (
    controller_scene,
    crowds_base,
    footprint_distance_to_z_axis,
    test_scene,
    training_scene,
)
from cbfinc.scene.io import load_scene, save_scene, scene_from_dict, scene_to_dict
from cbfinc.scene.primitives import Capsule, Cylinder, Primitive, Sphere
from cbfinc.scene.scene import Scene

__all__ = [
    "Box",
    "Capsule",
    "Cylinder",
    "Primitive",
    "Scene",
    "Sphere",
    "controller_scene",
    "crowds_base",
    "footprint_distance_to_z_axis",
    "load_scene",
    "save_scene",
    "scene_from_dict",
    "scene_to_dict",
    "test_scene",
    "training_scene",
]

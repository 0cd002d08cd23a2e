"""Scenes: oriented cuboid obstacles, random scene generators and the JSON scene file format.

Public API:

* :class:`Box`, :class:`Scene` - immutable obstacle and scene types (metres, seconds).
* :func:`training_scene`, :func:`test_scene`, :func:`controller_scene` - the paper's scene
  distributions, deterministic given a :class:`numpy.random.Generator`.
* :func:`crowds_base`, :func:`footprint_distance_to_z_axis` - the test scenes' base-clearance rule.
* :func:`save_scene`, :func:`load_scene`, :func:`scene_to_dict`, :func:`scene_from_dict` - the
  ``cbfinc.scene`` v1 JSON format (see docs/formats.md).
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
from cbfinc.scene.scene import Scene

__all__ = [
    "Box",
    "Scene",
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

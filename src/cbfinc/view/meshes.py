"""The robots' visual meshes for drawing: one triangle mesh per URDF ``<visual>``, decimated.

The Panda's visual meshes are the COLLADA files of ``example-robot-data`` (135 k triangles,
10 MB; loading them with pinocchio/assimp takes ~0.6 s and reading their triangles ~0.4 s);
the Magician's are its own URDF primitives (boxes and a cylinder), tessellated here. Meshes are
decimated by vertex clustering (vertices merged on a grid of ``cell`` metres) and cached on
disk (:func:`cache_dir`), keyed by the URDF text, the mesh files' sizes and times and the
decimation cell, so that a plan's replay and the viewer load them in milliseconds.
"""

from __future__ import annotations

import hashlib
import io
import json
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from cbfinc.files import cache_dir
from cbfinc.robots.robot import Robot

#: Bumped when the cached mesh layout changes.
CACHE_VERSION = 1

#: Default decimation cell [m]: about 30 k triangles for the whole Panda.
DEFAULT_CELL = 0.004


@dataclass(frozen=True)
class LinkMesh:
    """One visual mesh, rigidly attached to a frame of the robot model.

    Attributes:
        frame: name of the (reduced) robot model's frame the mesh moves with (the URDF link).
        placement: (4, 4) pose of the mesh in that frame.
        vertices: (V, 3) float32 vertex positions in the mesh frame [m] (scale applied).
        faces: (F, 3) int32 vertex indices, counter-clockwise seen from outside.
        color: (3,) RGB in [0, 1].
    """

    frame: str
    placement: np.ndarray
    vertices: np.ndarray
    faces: np.ndarray
    color: np.ndarray


def decimate(vertices: np.ndarray, faces: np.ndarray, cell: float
             ) -> tuple[np.ndarray, np.ndarray]:
    """Vertex-clustering decimation: merge (V, 3) ``vertices`` on a grid of ``cell`` [m] (each
    cluster at its vertices' mean), drop the (F, 3) ``faces`` that collapse, and the
    duplicates. Returns (vertices float32, faces int32)."""
    if cell <= 0 or len(faces) == 0:
        return vertices.astype(np.float32), faces.astype(np.int32)
    keys = np.floor(vertices / cell).astype(np.int64)
    _, cluster, counts = np.unique(keys, axis=0, return_inverse=True, return_counts=True)
    cluster = cluster.reshape(-1)
    merged = np.zeros((len(counts), 3))
    np.add.at(merged, cluster, vertices)
    merged /= counts[:, None]
    f = cluster[faces]
    ok = (f[:, 0] != f[:, 1]) & (f[:, 1] != f[:, 2]) & (f[:, 0] != f[:, 2])
    f = f[ok]
    # the same triangle twice (collapsed neighbours): keep the first
    _, first = np.unique(np.sort(f, axis=1), axis=0, return_index=True)
    f = f[np.sort(first)]
    used = np.unique(f)
    remap = np.full(len(merged), -1, dtype=np.int64)
    remap[used] = np.arange(len(used))
    return merged[used].astype(np.float32), remap[f].astype(np.int32)


def _box_mesh(half: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(8, 3) corners and (12, 3) outward triangles of a box of half-extents (3,) ``half``."""
    s = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], dtype=float)
    quads = [(0, 1, 3, 2), (4, 6, 7, 5), (0, 4, 5, 1), (2, 3, 7, 6), (0, 2, 6, 4), (1, 5, 7, 3)]
    faces = []
    for a, b, c, d in quads:
        faces += [(a, b, c), (a, c, d)]
    return s * half, np.array(faces)


def _cylinder_mesh(radius: float, half_length: float, segments: int = 24
                   ) -> tuple[np.ndarray, np.ndarray]:
    """A closed cylinder along z: (2S + 2, 3) vertices, (4S, 3) outward triangles."""
    a = np.linspace(0, 2 * np.pi, segments, endpoint=False)
    ring = np.stack([radius * np.cos(a), radius * np.sin(a)], axis=1)
    v = np.concatenate([np.c_[ring, np.full(segments, -half_length)],
                        np.c_[ring, np.full(segments, half_length)],
                        [[0, 0, -half_length], [0, 0, half_length]]])
    bottom, top = 2 * segments, 2 * segments + 1
    faces = []
    for i in range(segments):
        j = (i + 1) % segments
        faces += [(i, j, segments + j), (i, segments + j, segments + i),
                  (bottom, j, i), (top, segments + i, segments + j)]
    return v, np.array(faces)


def _geometry_mesh(geometry) -> tuple[np.ndarray, np.ndarray]:
    """(V, 3) vertices and (F, 3) faces of a coal geometry (mesh or primitive)."""
    import coal

    if isinstance(geometry, coal.BVHModelBase):
        v = np.asarray(geometry.vertices(), dtype=float).reshape(-1, 3)
        f = np.array([[geometry.tri_indices(i)[k] for k in range(3)]
                      for i in range(geometry.num_tris)], dtype=np.int64).reshape(-1, 3)
        return v, f
    if isinstance(geometry, coal.Box):
        return _box_mesh(np.asarray(geometry.halfSide, dtype=float))
    if isinstance(geometry, coal.Cylinder):
        return _cylinder_mesh(float(geometry.radius), float(geometry.halfLength))
    if isinstance(geometry, coal.Sphere):
        v, f = _box_mesh(np.full(3, float(geometry.radius)))
        return v, f
    raise ValueError(f"no mesh for visual geometry {type(geometry).__name__}")


def _visual_mesh_files(robot: Robot) -> list[str]:
    """Paths of the mesh files the URDF's ``<visual>`` elements name (resolved like
    pinocchio does: ``package://`` in the robot's package folders, else relative to the URDF)."""
    import xml.etree.ElementTree as ET

    if robot.urdf_xml is None:
        return []
    out = []
    for el in ET.fromstring(robot.urdf_xml).iter("visual"):
        for mesh in el.iter("mesh"):
            name = mesh.get("filename") or ""
            if name.startswith("package://"):
                rel = name[len("package://"):]
                found = [os.path.join(d, rel) for d in robot.package_dirs
                         if os.path.isfile(os.path.join(d, rel))]
                out.append(found[0] if found else name)
            else:
                out.append(name)
    return out


def _cache_key(robot: Robot, cell: float) -> str:
    """Hash of what the meshes depend on: the URDF, the mesh files' sizes and times, the cell."""
    h = hashlib.sha256()
    h.update(json.dumps([CACHE_VERSION, robot.name, float(cell)]).encode())
    h.update((robot.urdf_xml or "").encode())
    for path in sorted(_visual_mesh_files(robot)):
        try:
            st = os.stat(path)
            h.update(f"{path}:{st.st_size}:{st.st_mtime_ns}".encode())
        except OSError:
            h.update(path.encode())
    return h.hexdigest()[:24]


def _build(robot: Robot, cell: float) -> list[LinkMesh]:
    """Load the URDF's visual geometry (its collision geometry where it has no visual one)
    with pinocchio and decimate it (no cache)."""
    import pinocchio as pin

    if robot.urdf_xml is None:
        raise ValueError(f"robot {robot.name!r} keeps no URDF text: its visual meshes are unknown")
    full = pin.buildModelFromXML(robot.urdf_xml)
    vmodel = pin.buildGeomFromUrdfString(full, robot.urdf_xml, pin.VISUAL,
                                         package_dirs=list(robot.package_dirs))
    if not len(vmodel.geometryObjects):  # a URDF with collision geometry only: draw that
        vmodel = pin.buildGeomFromUrdfString(full, robot.urdf_xml, pin.COLLISION,
                                             package_dirs=list(robot.package_dirs))
    out = []
    for go in vmodel.geometryObjects:
        frame = full.frames[go.parentFrame]
        # the geometry's pose in its link frame (both placements are in the parent joint frame)
        rel = (frame.placement.inverse() * go.placement).homogeneous
        v, f = _geometry_mesh(go.geometry)
        v, f = decimate(v, f, cell)
        color = np.asarray(go.meshColor, dtype=float)[:3]
        out.append(LinkMesh(frame.name, rel, v, f, color))
    return out


def _save(path: Path, meshes: list[LinkMesh]) -> None:
    from cbfinc import files

    arrays: dict[str, Any] = {"frames": np.array([m.frame for m in meshes])}  # Any: savez's stubs
    for i, m in enumerate(meshes):
        arrays[f"p{i}"], arrays[f"v{i}"] = m.placement, m.vertices
        arrays[f"f{i}"], arrays[f"c{i}"] = m.faces, m.color
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    files.write_bytes(path, buf.getvalue(), name="mesh cache")


def _load(path: Path) -> list[LinkMesh]:
    with np.load(path, allow_pickle=False) as z:
        frames = z["frames"].tolist()
        return [LinkMesh(fr, z[f"p{i}"], z[f"v{i}"], z[f"f{i}"], z[f"c{i}"])
                for i, fr in enumerate(frames)]


def visual_meshes(robot: Robot, cell: float = DEFAULT_CELL, *, use_cache: bool = True
                  ) -> list[LinkMesh]:
    """The robot's visual meshes, decimated on a ``cell`` [m] grid (0: as they are).

    Read from the disk cache when present (written when the cache folder is writable; a
    cache that cannot be read or written is rebuilt or skipped silently).

    Raises:
        ValueError: the robot was not built from URDF text (so its visuals are unknown).
    """
    path = cache_dir() / f"meshes-{robot.name}-{_cache_key(robot, cell)}.npz"
    if use_cache and path.is_file():
        try:
            cached = _load(path)
            if cached:  # an empty list: cached before collision geometry was drawn
                return cached
        except (OSError, ValueError, KeyError):
            pass
    meshes = _build(robot, cell)
    if use_cache:
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            _save(path, meshes)
        except OSError:
            pass
    return meshes


def frame_poses(robot: Robot, states: np.ndarray, frames: list[str]) -> np.ndarray:
    """(T, F, 4, 4) world poses of the named frames of ``robot`` along (T, n) ``states``."""
    import pinocchio as pin

    model, data = robot.model, robot.model.createData()
    ids = [model.getFrameId(name) for name in frames]
    out = np.empty((len(states), len(ids), 4, 4))
    for t, q in enumerate(states):
        pin.forwardKinematics(model, data, q)
        for j, fid in enumerate(ids):
            out[t, j] = pin.updateFramePlacement(model, data, fid).homogeneous
    return out

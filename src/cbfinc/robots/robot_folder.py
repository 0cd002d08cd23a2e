"""The files of a robot folder: its names, the mesh copies, the checked atomic write.

The folder holds ``robot.urdf`` (mesh references rewritten to the copies in ``meshes/``),
``robot.srdf`` and ``profile.json``. It is built in a hidden sibling folder and renamed into
place, so an error leaves nothing half-written.
"""

from __future__ import annotations

import os
import shutil
import xml.etree.ElementTree as ET
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from cbfinc.errors import InvalidInputError
from cbfinc.files import check_output_folder, replaced_folder, write_json, write_text
from cbfinc.robots.robot import Robot, _package_share_dirs

#: File names inside a robot folder.
URDF_NAME, SRDF_NAME, PROFILE_NAME, MESH_DIR = "robot.urdf", "robot.srdf", "profile.json", "meshes"


def _inside(path: Path, folder: Path) -> bool:
    """Whether ``path`` is ``folder`` or lies below it (both resolved)."""
    return path.resolve().is_relative_to(folder.resolve())


def check_out_dir(out_dir: Path, force: bool, inputs: Sequence[Path]) -> None:
    """Refuse an output folder that exists (without ``force``), is not a folder, holds one of
    the ``inputs`` or the current folder (``--force`` would delete them)."""
    if out_dir.exists() or out_dir.is_symlink():
        if not force:
            raise InvalidInputError(f"out: {out_dir} exists; pass --force to replace it")
        if not out_dir.is_dir() or out_dir.is_symlink():
            raise InvalidInputError(f"out: {out_dir} exists and is not a folder; not replaced")
        for p in [*inputs, Path.cwd()]:
            if _inside(p, out_dir):
                raise InvalidInputError(f"out: {out_dir} holds {p}, which replacing it would "
                                        "delete; write the robot folder elsewhere")
    check_output_folder(out_dir.parent if str(out_dir.parent) else Path("."), "out")


def _resolve_mesh(uri: str, urdf_dir: Path, dirs: Sequence[str]) -> tuple[Path, str] | None:
    """A mesh URI -> (its file, its path under ``meshes/``), found as pinocchio finds it
    (``package://`` in the package folders), or None where it is not found."""
    if uri.startswith("package://"):
        rest = uri[len("package://"):]
        for d in dirs:
            if (Path(d) / rest).is_file():
                return Path(d) / rest, rest
        return None
    p = Path(uri[len("file://"):] if uri.startswith("file://") else uri)
    p = p if p.is_absolute() else urdf_dir / p
    return (p, p.name) if p.is_file() else None


def _copy_meshes(urdf_text: str, urdf_dir: Path, dirs: Sequence[str], out: Path,
                 replacing: Path) -> tuple[str, int, list[str]]:
    """Copy the meshes ``urdf_text`` references into ``out/meshes``; return the URDF text with
    the references rewritten, the number copied and the URIs not found (kept as they were).
    A mesh inside ``replacing`` (the folder ``out`` will replace) is refused."""
    root = ET.fromstring(urdf_text)
    uris = list(dict.fromkeys(el.get("filename", "") for el in root.iter("mesh")))
    missing: list[str] = []
    used: dict[str, Path] = {}
    text = urdf_text
    for uri in uris:
        found = _resolve_mesh(uri, urdf_dir, dirs) if uri else None
        if found is None:
            missing.append(uri)
            continue
        src, rel = found
        if _inside(src, replacing):
            raise InvalidInputError(f"out: mesh {src} lies in the folder being replaced; write "
                                    "the robot folder elsewhere")
        rel = rel.replace("\\", "/").lstrip("/")
        parts = [p for p in rel.split("/") if p not in ("", ".", "..")]
        rel = "/".join(parts)
        base, n = rel, 1
        while rel in used and used[rel] != src:
            n += 1
            rel = f"{Path(base).with_suffix('')}_{n}{Path(base).suffix}"
        used[rel] = src
        dst = out / MESH_DIR / rel
        dst.parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(src, dst)
        new = f"{MESH_DIR}/{rel}"
        for q in ('"', "'"):
            text = text.replace(f"filename={q}{uri}{q}", f"filename={q}{new}{q}")
    return text, len(used), missing


def write_robot_folder(out_dir: Path, urdf_path: Path, urdf_text: str, srdf: str,
                       profile: dict[str, Any], *, floor_exempt: Sequence[str],
                       package_dirs: Sequence[str | os.PathLike] = ()) -> tuple[int, list[str]]:
    """Write the robot folder ``out_dir`` (absolute; replaced as a whole, see
    :func:`~cbfinc.files.replaced_folder`): the URDF ``urdf_text`` (read from ``urdf_path``)
    with its meshes copied into ``meshes/``, the SRDF text ``srdf``, the ``profile`` object.

    The meshes are looked up in ``package_dirs``, the installed packages' share folders, then
    the URDF's folder. Returns the number of meshes copied and the URIs not found (their
    references kept as they were).

    Raises:
        InvalidInputError: a mesh lies inside ``out_dir``.
        RobotModelError: the folder does not load back as written.
    """
    dirs = [str(p) for p in package_dirs] + _package_share_dirs() + [str(urdf_path.parent)]
    with replaced_folder(out_dir) as tmp:
        text, copied, missing = _copy_meshes(urdf_text, urdf_path.parent.absolute(), dirs, tmp,
                                             out_dir)
        write_text(tmp / URDF_NAME, text, name="URDF")
        write_text(tmp / SRDF_NAME, srdf, name="SRDF")
        write_json(tmp / PROFILE_NAME, profile, name="profile")
        # the folder must load back as written (a mesh reference broken by the rewrite, an
        # SRDF the loader refuses) before it replaces anything
        Robot.from_urdf(tmp / URDF_NAME, tmp / SRDF_NAME, floor_exempt_links=floor_exempt)
    return copied, missing

"""The child process of tests/test_fuzz.py: runs one fuzz case per JSON line it reads.

A case runs here, not in pytest's process, so that a hang can be ended by killing this process
(a FIFO opened for reading blocks in the kernel, where no Python timeout reaches) and an
allocation gone wild hits this process's memory limit instead of the machine's. Cases run
in-process here (no interpreter start per case), with file descriptors 1 and 2 captured, so
output written by C code is seen too. Protocol: after the imports the worker prints
``{"ready": true}``; then for each case line ``{"id", "kind", ...}`` it answers one line
``{"id", "status", ...}`` on the descriptor that was stdout when it started.
"""

from __future__ import annotations

import json
import os
import resource
import sys
import tempfile
import time
import traceback
from pathlib import Path
from typing import Any

#: Address-space limit of the worker [bytes]: ~1 GiB is used after the imports; a reader that
#: reads /dev/zero to its end or believes a huge declared length fails here with MemoryError.
MEMORY_LIMIT = 4 * 2**30


def _readers() -> dict[str, Any]:
    """The library readers under test, by the name the cases use."""
    from cbfinc.cbf.checkpoint import load_checkpoint
    from cbfinc.cbf.collect import CollectSettings, collect_dataset
    from cbfinc.cbf.dataset import CbfDataset
    from cbfinc.experiments.problem_candidates import read_checkpoint
    from cbfinc.experiments.table1 import read_rows
    from cbfinc.infra.executor import ExecutorSettings
    from cbfinc.planning.problem import load_problem_set
    from cbfinc.planning.trajectory import Trajectory
    from cbfinc.scene import load_scene

    def collect_with_manifest(out: str, settings: dict[str, Any]) -> None:
        # the manifest under test sits in <out>.shards/; collect reads it before any work
        collect_dataset("magician", CollectSettings(**settings), out,
                        executor=ExecutorSettings(workers=1), progress=False)

    from cbfinc.imitation.checkpoint import load_policy
    from cbfinc.imitation.demos import DemoDataset
    from cbfinc.rl.actor import load_actor
    from cbfinc.rl.cloud_actor import load_cloud_actor
    from cbfinc.robots import load_robot
    from cbfinc.view.recording import load_recording

    magician = load_robot("magician")
    return {
        "DemoDataset.load": DemoDataset.load,
        "load_recording": load_recording,
        "load_checkpoint (resealed)": lambda p: load_checkpoint(p, robot=magician),
        "load_checkpoint (point cloud, resealed)": lambda p: load_checkpoint(p, robot=magician),
        "load_policy (resealed)": lambda p: load_policy(p, robot=magician),
        "load_policy (point cloud, resealed)": lambda p: load_policy(p, robot=magician),
        "load_actor (resealed)": lambda p: load_actor(p, magician),
        "load_cloud_actor (resealed)": lambda p: load_cloud_actor(p, magician),
        "load_scene": load_scene,
        "load_problem_set": load_problem_set,
        "CbfDataset.load": CbfDataset.load,
        "load_checkpoint": load_checkpoint,
        "load_checkpoint (point cloud)": load_checkpoint,
        "Trajectory.from_csv": Trajectory.from_csv,
        "Trajectory.from_json": Trajectory.from_json,
        "read_rows": read_rows,
        "read_checkpoint": lambda path: read_checkpoint(Path(path)),
        "collect_manifest": collect_with_manifest,
        **_entry_readers(magician),
        # for the harness's own test: a case that hangs, and one that kills the worker
        "_sleep": time.sleep,
        "_exit": os._exit,
    }


def _decode(value: Any) -> Any:
    """A library argument from its JSON form: ``{"$complex": [re, im]}``, ``{"$object": [...]}``
    and ``{"$array": [...], "dtype": d}`` become NumPy arrays; the rest is as decoded."""
    import numpy as np

    if isinstance(value, dict) and "$complex" in value:
        re_, im = value["$complex"]
        return np.asarray(re_, dtype=float) + 1j * np.asarray(im, dtype=float)
    if isinstance(value, dict) and "$object" in value:
        out = np.empty(len(value["$object"]), dtype=object)
        out[:] = value["$object"]
        return out
    if isinstance(value, dict) and "$array" in value:
        return np.asarray(value["$array"], dtype=value["dtype"])
    return value


def _entry_readers(magician: Any) -> dict[str, Any]:
    """The readers of the entry points added after the first campaigns (robot setup's SRDF and
    URDF, the MBM importer's file and folder, bench mbm's rows, SafetyFilter's checkpoint)."""
    from cbfinc.experiments.mbm import read_mbm
    from cbfinc.experiments.mbm_bench import MBM_ROWS
    from cbfinc.experiments.scene_problems import load_scene_problems
    from cbfinc.methods.safety_filter import SafetyFilter
    from cbfinc.robots import Robot
    from cbfinc.robots.collision_matrix import read_srdf
    from cbfinc.scene import load_scene

    return {
        "load_scene (v2)": load_scene,
        "read_srdf": lambda p: read_srdf(Path(p)),
        # the planners' reader of --srdf: the URDF (first argument) with the SRDF
        "Robot.from_urdf (srdf)": lambda urdf, srdf: Robot.from_urdf(urdf, srdf),
        "Robot.from_urdf": lambda p: Robot.from_urdf(p),
        "read_mbm": read_mbm,
        "load_scene_problems": load_scene_problems,
        "MBM_ROWS.read": lambda p: MBM_ROWS.read(Path(p)),
        "SafetyFilter (resealed)": lambda p: SafetyFilter(magician, p),
    }


_LIBRARY: dict[str, Any] = {}


def _entry_library(name: str, a: dict[str, Any]) -> Any:
    """The library calls of the entry points added after the first campaigns: the safety
    filter, the batch checks, the round primitives and the mbm-panda robot. A string value
    ``"$NAME"`` stands for an object built here (another robot's world, a cloud in a sensor
    frame...)."""
    import numpy as np

    import cbfinc
    from cbfinc.geometry import CollisionWorld
    from cbfinc.methods.filter_types import CloudObservation
    from cbfinc.robots import load_robot
    from cbfinc.scene import Box, Capsule, Cylinder, Scene, Sphere

    lib = _LIBRARY
    if "sf" not in lib:
        robot, p = lib["robot"], lib["problem"]
        lib["sf"] = cbfinc.SafetyFilter(robot, "state")
        lib["sf_cloud"] = cbfinc.SafetyFilter(robot, "pointcloud")
        lib["cloud"] = lib["sf_cloud"].sensor(p.scene).observe(p.start)
        mbm = load_robot("mbm-panda")
        lib["mbm_world"] = CollisionWorld(mbm, Scene(
            (Box([0.6, 0.0, 0.3], [0.05, 0.05, 0.05]),),
            shapes=(Cylinder([0.0, 0.6, 0.3], radius=0.05, length=0.3),), floor=False))
        panda = load_robot("panda")
        lib["panda_world"] = CollisionWorld(panda, p.scene)
    cloud = lib["cloud"]
    tokens = {
        "$panda_world": lib["panda_world"], "$world": lib["world"], "$scene": lib["problem"].scene,
        "$cloud": cloud, "$mbm_world": lib["mbm_world"],
        "$cloud_in_lidar_frame": CloudObservation(cloud.points, cloud.normals, cloud.valid,
                                                  cloud.velocities, "lidar", cloud.floor),
        "$box_list": [Box([0.3, 0.0, 0.2], [0.05, 0.05, 0.05])],
    }
    a = {k: tokens.get(v, v) if isinstance(v, str) else v for k, v in a.items()}
    robot, p, world = lib["robot"], lib["problem"], lib["world"]
    if name in ("SafetyFilter.filter", "SafetyFilter.filter (pointcloud)"):
        sf = lib["sf"] if name == "SafetyFilter.filter" else lib["sf_cloud"]
        default_obs = p.scene if name == "SafetyFilter.filter" else cloud
        return sf.filter(a.get("q", p.start), a.get("u_nominal", np.zeros(4)),
                         a.get("observation", default_obs), a.get("t", 0.0))
    if name == "SafetyFilter":
        return cbfinc.SafetyFilter(a.get("robot", robot), a.get("barrier", "state"),
                                   a.get("settings"))
    if name == "SafetyFilterSettings":
        return cbfinc.SafetyFilterSettings(**a)
    if name == "SafetyFilter.sensor":
        return lib["sf_cloud"].sensor(a.get("scene_or_world", p.scene),
                                      a.get("observation", "full"))
    if name == "CloudObservation":
        return CloudObservation(a.get("points", cloud.points), a.get("normals", cloud.normals),
                                a.get("valid"), a.get("velocities"), a.get("frame", "world"),
                                a.get("floor", True))
    if name == "world.check_states":
        return world.check_states(a.get("Q", np.zeros((2, 4)) + p.start), a.get("t"),
                                  **{k: a[k] for k in ("margin", "self_collision", "scene")
                                     if k in a})
    if name == "world.min_distance_batch":
        return world.min_distance_batch(a.get("Q", np.zeros((2, 4)) + p.start), a.get("t"))
    if name in ("world.distance (t)", "world.clearance (t)"):
        return getattr(world, name.split(".")[1].split()[0])(p.start, a["t"])
    if name in ("mbm world.distance", "mbm world.in_collision", "mbm world.check_states"):
        return getattr(lib["mbm_world"], name.split(".")[1])(a["q"])
    kinds = {"Cylinder": Cylinder, "Sphere": Sphere, "Capsule": Capsule}
    if name in kinds:
        dims = {"radius": 0.05, **({"length": 0.2} if name != "Sphere" else {})}
        kw = {"center": [0.3, 0.0, 0.2], **dims, **a}
        return kinds[name](**kw)
    if name == "Scene (shapes)":
        return Scene((), shapes=a["shapes"])
    raise KeyError(name)


_ENTRY_CALLS = ("SafetyFilter", "CloudObservation", "world.check_states",
                "world.min_distance_batch", "world.distance (t)", "world.clearance (t)",
                "mbm world.", "Cylinder", "Sphere", "Capsule", "Scene (shapes)")


def _library(name: str, args: dict[str, Any]) -> Any:
    """Run library call ``name`` of the magician's easy:0 problem with hostile ``args``."""
    import numpy as np

    from cbfinc import plan
    from cbfinc.geometry import CollisionWorld
    from cbfinc.planning.problem import shipped_problem
    from cbfinc.planning.trajectory import Trajectory
    from cbfinc.robots import load_robot

    if not _LIBRARY:
        robot = load_robot("magician")
        p = shipped_problem("magician", "easy", 0)
        _LIBRARY.update(robot=robot, problem=p, world=CollisionWorld(robot, p.scene),
                        traj=Trajectory(np.array([0.0, 1.0]), np.stack([p.start, p.goal])))
    robot, p, world, traj = (_LIBRARY[k] for k in ("robot", "problem", "world", "traj"))
    a = {k: _decode(v) for k, v in args.items()}
    if name.startswith(_ENTRY_CALLS):
        return _entry_library(name, a)
    if name in ("world.clearance", "world.distance", "world.in_collision"):
        return getattr(world, name.split(".")[1])(a["q"])
    if name == "CollisionWorld":
        return CollisionWorld(a.get("robot", robot), a.get("scene", p.scene))
    if name == "plan":
        kw = {"method": "rrt-line", "max_explored": 20, "seed": 0, **a}
        return plan(kw.pop("robot", robot), kw.pop("scene", p.scene), kw.pop("start", p.start),
                    kw.pop("goal", p.goal), **kw)
    if name == "Trajectory.resample":
        return traj.resample(a["dt"])
    if name == "Trajectory":
        return Trajectory(a.get("times", [0.0, 1.0]), a.get("states", np.zeros((2, 4))))
    if name == "Trajectory.to_csv":
        return traj.to_csv(a["path"])
    raise KeyError(name)


def _first_line(exc: BaseException) -> str:
    text = str(exc)
    return (text.splitlines()[0] if text.strip() else "")[:300]


def _where(exc: BaseException) -> str:
    """``file:line in function`` of the innermost frame inside cbfinc (else the innermost)."""
    frames = traceback.extract_tb(exc.__traceback__)
    ours = [f for f in frames if "/cbfinc/" in f.filename] or frames
    if not ours:
        return ""
    f = ours[-1]
    return f"{f.filename.rsplit('/src/', 1)[-1]}:{f.lineno} in {f.name}"


def run_case(case: dict[str, Any], readers: dict[str, Any]) -> dict[str, Any]:
    """Run one case with fds 1 and 2 captured; report how it ended."""
    from cbfinc.cli import main
    from cbfinc.errors import CbfincError

    out: dict[str, Any] = {"id": case["id"]}
    home = os.getcwd()
    with tempfile.TemporaryFile() as cap_out, tempfile.TemporaryFile() as cap_err:
        sys.stdout.flush()
        sys.stderr.flush()
        saved = os.dup(1), os.dup(2)
        os.dup2(cap_out.fileno(), 1)
        os.dup2(cap_err.fileno(), 2)
        try:
            if case["kind"] == "cli":
                os.chdir(case["cwd"])
                out.update(status="exit", code=main(case["argv"]))
            elif case["kind"] == "library":
                import warnings

                with warnings.catch_warnings():
                    warnings.simplefilter("error")  # a warning in place of an error counts
                    _library(case["call"], case["args"])
                out["status"] = "ok"
            else:
                readers[case["reader"]](*case["args"])
                out["status"] = "ok"
        except CbfincError as exc:
            out.update(status="cbfinc_error", type=type(exc).__name__, message=str(exc)[:2000])
        except BaseException as exc:  # noqa: BLE001 - everything else is what we look for
            out.update(status="exception", type=type(exc).__name__, message=_first_line(exc),
                       where=_where(exc))
        finally:
            # back to the worker's own folder: the case folder (a command's cwd) is deleted
            # after the case, and code that asks os.getcwd() later (numba's cache) would fail
            os.chdir(home)
            sys.stdout.flush()
            sys.stderr.flush()
            os.dup2(saved[0], 1)
            os.dup2(saved[1], 2)
            os.close(saved[0])
            os.close(saved[1])
        for name, fh in (("stdout", cap_out), ("stderr", cap_err)):
            fh.seek(0)
            out[name] = fh.read(20000).decode("utf-8", "replace")
    return out


def serve() -> None:
    """Answer case lines from stdin until it closes."""
    resource.setrlimit(resource.RLIMIT_AS, (MEMORY_LIMIT, MEMORY_LIMIT))
    os.environ.setdefault("MPLBACKEND", "Agg")
    proto = os.fdopen(os.dup(1), "w", buffering=1)
    readers = _readers()
    from cbfinc.cli import build_parser

    build_parser()  # every command module imported before "ready", not during the first case

    proto.write(json.dumps({"ready": True}) + "\n")
    for line in sys.stdin:
        result = run_case(json.loads(line), readers)
        proto.write(json.dumps(result) + "\n")
    proto.close()


if __name__ == "__main__":
    serve()
    sys.stdout.flush()
    os._exit(0)  # skip OMPL's leak report at interpreter exit

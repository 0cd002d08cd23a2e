"""Sphere covers (cbfinc.geometry.sphere_cover): build time, sphere counts, slack per link, and a
sphere-vs-box check per configuration against the exact hull check, in the same run.

Per robot (the Panda, the Magician, and the MBM Panda where its URDF is at
``../shared/benchmarks/mbm_panda/robot/panda.urdf`` or the path in ``$CBFINC_MBM_URDF``):

* the cover's build time (``build_robot_sphere_cover``, one cold build, ``time.perf_counter``);
* per link: spheres, the bodies' exact volume, the slack (the union's volume outside the body,
  seeded Monte Carlo, 200,000 points per body, summed over the link's bodies) and its % of the
  bodies' volume;
* on the first 5 shipped hard scenes (Panda and Magician; boxes + floor), 2,000 uniform
  configurations per scene: the time per configuration of (a) a NumPy sphere-vs-box check
  (pinocchio forward kinematics, every sphere against every box and the floor) and (b) the exact
  check ``CollisionWorld.in_collision(q, self_collision=False)`` (coal hulls, the same pairs), and
  (c) the NumPy sphere-box test alone over all configurations at once (kinematics done
  beforehand), (d) a numba loop (the package's compiled kinematics; per body its cover's bound
  first, its spheres only against the boxes the bound meets; stopping at the first hit) called
  once per configuration from Python and (e) once for all.
  Every configuration the spheres call free must be free for the hulls (counted: must be 0); the
  configurations the spheres call in collision that the hulls call free are the cover's false
  alarms (its slack, seen by the checks).

Run: ``nice -n 10 .venv/bin/python benchmarks/bench_sphere_cover.py`` (a few minutes on 2 cores).
Writes ``benchmarks/results/sphere_cover.csv`` (per link) and ``sphere_cover_checks.csv`` and
prints Markdown tables.
"""

from __future__ import annotations

import csv
import os
import time
from pathlib import Path

import numpy as np
from numba import njit

from cbfinc.compiled.chain_kinematics import joint_poses_numba
from cbfinc.compiled.state_kernels import chain_constants
from cbfinc.geometry import CollisionWorld
from cbfinc.geometry.sphere_cover import RobotSphereCover, build_robot_sphere_cover, estimate_slack
from cbfinc.methods import get_profile
from cbfinc.robots import Robot, load_robot

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "benchmarks" / "results"
_MBM = Path("shared") / "benchmarks" / "mbm_panda" / "robot" / "panda.urdf"
MBM_URDF = Path(os.environ.get("CBFINC_MBM_URDF", next(
    (p / _MBM for p in (ROOT.parent, ROOT.parents[1]) if (p / _MBM).is_file()), _MBM)))
N_SCENES = 5
N_CONFIGS = 2_000
SEED = 20261225


def _robots() -> list[Robot]:
    robots = [load_robot("panda"), load_robot("magician")]
    if MBM_URDF.is_file():
        srdf = MBM_URDF.with_suffix(".srdf")
        robots.append(Robot.from_urdf(MBM_URDF, srdf if srdf.is_file() else None,
                                      name="mbm_panda"))
    return robots


def _link_rows(robot: Robot, cover: RobotSphereCover, build_s: float) -> list[dict]:
    per_link: dict[str, list[float]] = {}
    for body, bc in zip(robot.bodies, cover.bodies, strict=True):
        slack, err = estimate_slack(body, bc.centers, bc.radii, seed=SEED)
        acc = per_link.setdefault(body.link, [0, 0.0, 0.0, 0.0])
        acc[0] += len(bc.radii)
        acc[1] += bc.body_volume
        acc[2] += slack
        acc[3] = float(np.hypot(acc[3], err))
    rows = [{"robot": robot.name, "link": link, "spheres": s, "volume_cm3": round(v * 1e6, 1),
             "slack_cm3": round(sl * 1e6, 1), "slack_err_cm3": round(e * 1e6, 1),
             "slack_pct": round(100 * sl / v, 1), "build_s": round(build_s, 3)}
            for link, (s, v, sl, e) in per_link.items()]
    tot = [sum(r[k] for r in rows) for k in ("spheres", "volume_cm3", "slack_cm3")]
    rows.append({"robot": robot.name, "link": "(all)", "spheres": tot[0],
                 "volume_cm3": round(tot[1], 1), "slack_cm3": round(tot[2], 1),
                 "slack_err_cm3": round(float(np.sqrt(sum(r["slack_err_cm3"] ** 2
                                                          for r in rows))), 1),
                 "slack_pct": round(100 * tot[2] / tot[1], 1), "build_s": round(build_s, 3)})
    return rows


class SphereChecker:
    """Spheres of a cover against a scene's boxes and floor (NumPy)."""

    def __init__(self, robot: Robot, cover: RobotSphereCover, scene) -> None:
        self.robot = robot
        self.c, self.r, self.j = cover.centers, cover.radii, cover.joint
        exempt = np.isin(cover.body_index, robot.floor_exempt)
        self.floor = ~exempt if scene.floor else np.zeros(len(self.r), dtype=bool)
        self.R = scene.rotations.reshape(-1, 3, 3)
        self.b = scene.centers.reshape(-1, 3)
        self.h = scene.half_extents.reshape(-1, 3)

    def world_centers(self, H: np.ndarray) -> np.ndarray:
        """(..., N, 3) sphere centres for (..., njoints, 4, 4) joint poses."""
        Hj = H[..., self.j, :, :]
        return np.einsum("...nij,nj->...ni", Hj[..., :3, :3], self.c) + Hj[..., :3, 3]

    def hits(self, C: np.ndarray) -> np.ndarray:
        """(...,) whether any sphere at (..., N, 3) centres meets a box or the floor."""
        L = np.einsum("...nkd,kde->...nke", C[..., None, :] - self.b, self.R)  # box frames
        d = np.maximum(np.abs(L) - self.h, 0.0)
        box = np.einsum("...nke,...nke->...nk", d, d) < (self.r ** 2)[:, None]
        floor = (C[..., 2] < self.r) & self.floor
        return box.any(axis=(-1, -2)) | floor.any(axis=-1)

    def in_collision(self, q: np.ndarray) -> bool:
        return bool(self.hits(self.world_centers(self.robot.joint_poses(q))))


@njit(cache=False, nogil=True)
def _sphere_box_d2(x, y, z, R, b, h, k):
    """Squared distance from point (x, y, z) to box k [m²]."""
    dx, dy, dz = x - b[k, 0], y - b[k, 1], z - b[k, 2]
    d2 = 0.0
    for e in range(3):
        le = abs(dx * R[k, 0, e] + dy * R[k, 1, e] + dz * R[k, 2, e]) - h[k, e]
        if le > 0.0:
            d2 += le * le
    return d2


@njit(cache=False, nogil=True)
def _sphere_hits_numba(Q, parent, idx_q, kind, axis, placement, body_joint, start, bc, br,
                       c, r, floor, R, b, h, out):
    """out[m] = whether any sphere at configuration Q[m] meets a box or the floor: the
    compiled kinematics; per body its bound first, against each box and the floor, and its
    spheres only against what the bound meets; stops at the first hit."""
    P = np.empty((parent.shape[0], 12))
    for m in range(Q.shape[0]):
        joint_poses_numba(Q[m], parent, idx_q, kind, axis, placement, P)
        hit = False
        for body in range(br.shape[0]):
            j = body_joint[body]
            x = P[j, 0] * bc[body, 0] + P[j, 3] * bc[body, 1] + P[j, 6] * bc[body, 2] + P[j, 9]
            y = P[j, 1] * bc[body, 0] + P[j, 4] * bc[body, 1] + P[j, 7] * bc[body, 2] + P[j, 10]
            z = P[j, 2] * bc[body, 0] + P[j, 5] * bc[body, 1] + P[j, 8] * bc[body, 2] + P[j, 11]
            for k in range(b.shape[0] + 1):
                if k == b.shape[0]:
                    if not floor[body] or z >= br[body]:
                        continue
                elif _sphere_box_d2(x, y, z, R, b, h, k) >= br[body] * br[body]:
                    continue
                for i in range(start[body], start[body + 1]):
                    sx = P[j, 0] * c[i, 0] + P[j, 3] * c[i, 1] + P[j, 6] * c[i, 2] + P[j, 9]
                    sy = P[j, 1] * c[i, 0] + P[j, 4] * c[i, 1] + P[j, 7] * c[i, 2] + P[j, 10]
                    sz = P[j, 2] * c[i, 0] + P[j, 5] * c[i, 1] + P[j, 8] * c[i, 2] + P[j, 11]
                    if k == b.shape[0]:
                        if sz < r[i]:
                            hit = True
                            break
                    elif _sphere_box_d2(sx, sy, sz, R, b, h, k) < r[i] * r[i]:
                        hit = True
                        break
                if hit:
                    break
            if hit:
                break
        out[m] = hit


def _check_rows(robot: Robot, cover: RobotSphereCover, rng: np.random.Generator) -> dict:
    t_sphere, t_exact, t_batch, t_numba, t_call = [], [], [], [], []
    missed = alarms = collide = total = 0
    for problem in get_profile(robot).problem_set("hard").problems[:N_SCENES]:
        world = CollisionWorld(robot, problem.scene)
        checker = SphereChecker(robot, cover, problem.scene)
        Q = robot.sample_uniform(rng, N_CONFIGS)
        world.in_collision(Q[0], self_collision=False)  # warm-up
        t0 = time.perf_counter()
        sph = [checker.in_collision(q) for q in Q]
        t_sphere.append((time.perf_counter() - t0) / len(Q))
        t0 = time.perf_counter()
        exact = [world.in_collision(q, self_collision=False) for q in Q]
        t_exact.append((time.perf_counter() - t0) / len(Q))
        H = np.array([robot.joint_poses(q) for q in Q])
        t0 = time.perf_counter()
        batch = checker.hits(checker.world_centers(H))
        t_batch.append((time.perf_counter() - t0) / len(Q))
        chain = chain_constants(robot.model)
        body_joint = np.array([bd.joint for bd in robot.bodies], dtype=np.int64)
        body_floor = np.array([checker.floor[s] for s in cover.body_start[:-1]])
        args = (*chain, body_joint, cover.body_start, cover.bound_centers, cover.bound_radii,
                cover.centers, cover.radii, body_floor,
                np.ascontiguousarray(checker.R), np.ascontiguousarray(checker.b),
                np.ascontiguousarray(checker.h))
        compiled = np.empty(len(Q), dtype=np.bool_)
        _sphere_hits_numba(Q[:2], *args, compiled[:2])  # compile
        one = np.empty(1, dtype=np.bool_)
        t0 = time.perf_counter()
        for m in range(len(Q)):  # one configuration per call, from Python
            _sphere_hits_numba(Q[m:m + 1], *args, one)
        t_call.append((time.perf_counter() - t0) / len(Q))
        t0 = time.perf_counter()
        _sphere_hits_numba(Q, *args, compiled)
        t_numba.append((time.perf_counter() - t0) / len(Q))
        sph, exact = np.array(sph), np.array(exact)
        assert np.array_equal(batch, sph) and np.array_equal(compiled, sph)
        missed += int(np.count_nonzero(~sph & exact))
        alarms += int(np.count_nonzero(sph & ~exact))
        collide += int(np.count_nonzero(exact))
        total += len(Q)
    return {"robot": robot.name, "spheres": len(cover.radii), "configs": total,
            "sphere_us": round(1e6 * float(np.median(t_sphere)), 1),
            "exact_us": round(1e6 * float(np.median(t_exact)), 1),
            "sphere_batch_us": round(1e6 * float(np.median(t_batch)), 2),
            "numba_call_us": round(1e6 * float(np.median(t_call)), 2),
            "numba_batch_us": round(1e6 * float(np.median(t_numba)), 3),
            "exact_collisions": collide, "sphere_free_but_hull_hit": missed,
            "false_alarms": alarms,
            "load": "/".join(f"{x:.2f}" for x in os.getloadavg())}


def _write(path: Path, rows: list[dict]) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)


def main() -> None:
    rng = np.random.default_rng(SEED)
    link_rows, check_rows = [], []
    for robot in _robots():
        t0 = time.perf_counter()
        cover = build_robot_sphere_cover(robot)
        build_s = time.perf_counter() - t0
        link_rows += _link_rows(robot, cover, build_s)
        if robot.name in ("panda", "magician"):  # the shipped hard scenes are theirs
            check_rows.append(_check_rows(robot, cover, rng))
    _write(RESULTS / "sphere_cover.csv", link_rows)
    _write(RESULTS / "sphere_cover_checks.csv", check_rows)
    print("| robot | link | spheres | volume [cm³] | slack [cm³] | slack [% of volume] |")
    print("|---|---|---:|---:|---:|---:|")
    for r in link_rows:
        print(f"| {r['robot']} | {r['link']} | {r['spheres']} | {r['volume_cm3']} | "
              f"{r['slack_cm3']} ± {r['slack_err_cm3']} | {r['slack_pct']} |")
    print()
    print("| robot | build [s] |")
    print("|---|---:|")
    for r in link_rows:
        if r["link"] == "(all)":
            print(f"| {r['robot']} | {r['build_s']} |")
    print()
    keys = list(check_rows[0])
    print("| " + " | ".join(keys) + " |")
    print("|" + "---|" * len(keys))
    for r in check_rows:
        print("| " + " | ".join(str(r[k]) for k in keys) + " |")


if __name__ == "__main__":
    main()

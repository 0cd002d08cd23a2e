"""Outputs of the compiled kernels on fixed inputs: the reference of tests/test_kernel_snapshot.py.

:func:`snapshot` runs the compiled paths whose code the de-duplication of the kernels touched
(the fused state roll-out, the point-cloud roll-out and its neighbour index, the batch state
checks, the QP root walk in Python and in numba) on fixed seeds and returns every output array
by name. ``python tests/kernel_snapshot.py`` writes their digests (:func:`digest`: dtype, shape
and bytes) to :data:`REFERENCE`, and with ``--npz PATH`` the arrays themselves (1.4 MB, not
shipped). Run it only on code whose outputs are the reference: it was run on commit 2a7933f,
before the kernels' shared helpers. The test compares a fresh snapshot's digests with that file:
equal digests are equal bits (stricter than ``np.array_equal``: -0.0 and NaN payloads count).
"""

from __future__ import annotations

import hashlib
import json
import sys
from pathlib import Path

import numpy as np

REFERENCE = Path(__file__).resolve().parent / "data" / "kernel_snapshot.json"


def versions() -> dict[str, str]:
    """The library versions the floats depend on (the test skips where they differ)."""
    import numba

    return {"numpy": np.__version__, "numba": numba.__version__}


def digest(a: np.ndarray) -> str:
    """SHA-256 (its first 32 hex digits) of an array's dtype, shape and bytes (C order)."""
    a = np.ascontiguousarray(a)
    h = hashlib.sha256(f"{a.dtype.str} {a.shape}".encode())
    h.update(a.tobytes())
    return h.hexdigest()[:32]  # 128 bits: ample to tell arrays apart


def _edges(out: dict, tag: str, steer, validator, starts, targets, t0s, rng, goal_every=3):
    for i, (q0, target, t0) in enumerate(zip(starts, targets, t0s, strict=True)):
        e = steer.extend(q0, t0, target, validator, rng, is_goal=i % goal_every == 0)
        key = f"{tag}/{i}"
        out[key + "/states"] = np.asarray(e.states)
        out[key + "/controls"] = np.asarray(e.controls)
        out[key + "/times"] = np.asarray(e.times)
        out[key + "/h"] = np.asarray([] if e.h is None else e.h, dtype=float)
        out[key + "/corr"] = np.asarray([] if e.correction is None else e.correction,
                                        dtype=float)
        out[key + "/flags"] = np.array([e.reached, e.collided, e.stuck, e.stalled, e.steps],
                                       dtype=np.int64)
        out[key + "/breaks"] = np.asarray(e.breaks, dtype=np.int64)
    out[tag + "/checks"] = np.array([validator.checks, validator.certified,
                                     steer.control_steps], dtype=np.int64)


def _fused(out: dict) -> None:
    """The state steer's loop (both steers, both validators, both robots, a moving scene)."""
    from cbfinc.control import LqrController
    from cbfinc.geometry import CollisionWorld, MotionCheckSettings, MotionValidator
    from cbfinc.methods import get_method, get_profile, load_artefacts, make_steer
    from cbfinc.planning import ControllerSteer
    from cbfinc.robots import load_robot
    from cbfinc.scene import Box, Scene

    moving = Scene((Box((0.45, 0.1, 0.35), (0.08, 0.08, 0.08), velocity=(-0.3, 0.0, 0.0)),
                    Box((0.1, 0.45, 0.3), (0.06, 0.1, 0.06), velocity=(0.0, -0.2, 0.1))))
    for name in ("panda", "magician"):
        robot = load_robot(name)
        art = load_artefacts(get_method("scbf-rrt"), robot, {})
        scenes = [get_profile(robot).problem_set("hard").problems[1].scene, moving]
        for kind in ("lqr", "learned"):
            for method, coarse in (("discrete", True), ("certified", True),
                                   ("certified", False)):
                for si, scene in enumerate(scenes):
                    world = CollisionWorld(robot, scene)
                    validator = MotionValidator(world, MotionCheckSettings(check=method))
                    if kind == "lqr":
                        steer = ControllerSteer(LqrController(robot.u_max),
                                                stall_window=12 if si else None)
                    else:
                        learned = make_steer("scbf-rrt", robot, world, artefacts=art)
                        steer = ControllerSteer(learned.controller, observe=learned.observe,
                                                stall_window=12 if si else None)
                    steer.coarse_check = coarse
                    assert steer._fused_loop(robot, validator) is not None
                    rng = np.random.default_rng([si, 7])
                    starts = [q for q in robot.sample_uniform(rng, 80)
                              if not world.in_collision(q)][:8]
                    targets = robot.sample_uniform(rng, len(starts))
                    t0s = [0.5 * i if si else 0.0 for i in range(len(starts))]
                    tag = f"fused/{name}/{kind}/{method}{int(coarse)}/{si}"
                    _edges(out, tag, steer, validator, starts, targets, t0s, rng)
                    loop = steer._fused_loop(robot, validator)
                    out[tag + "/loop"] = np.array([loop.collisions, loop.handed_back])


def _cloud(out: dict) -> None:
    """The point-cloud steer's loop, one compiled step and the neighbour index."""
    from cbfinc.compiled.cloud_index import nearest_slots, nearest_tracked
    from cbfinc.compiled.cloud_rollout import SKIN, cloud_cbf_step, cloud_scratch, obs_arrays
    from cbfinc.geometry import CollisionWorld, MotionCheckSettings, MotionValidator
    from cbfinc.methods import get_method, get_profile, load_artefacts, make_steer
    from cbfinc.methods.ocbf import OcbfSteerSettings
    from cbfinc.robots import load_robot

    settings = OcbfSteerSettings(compiled_rollout=True)
    for name, method in (("panda", "discrete"), ("magician", "certified"),
                         ("magician", "discrete")):
        robot = load_robot(name)
        art = load_artefacts(get_method("ocbf-rrt"), robot)
        p = get_profile(name).problem_set("hard")[0]
        world = CollisionWorld(robot, p.scene)
        validator = MotionValidator(world, MotionCheckSettings(check=method))
        steer = make_steer("ocbf-rrt", robot, world, artefacts=art, settings=settings)
        rng = np.random.default_rng(11)
        starts = [q for q in robot.sample_uniform(rng, 40) if not world.in_collision(q)][:8]
        targets = robot.sample_uniform(rng, len(starts))
        tag = f"cloud/{name}/{method}"
        _edges(out, tag, steer, validator, starts, targets, [0.0] * len(starts), rng)
        assert steer.fallback_reason is None
        # one compiled step on random states
        controller, observation = steer.controller, steer.observe.__self__
        spec, seen = controller.compiled_spec(), observation.compiled_spec()
        n = robot.n_dof
        scratch = cloud_scratch(seen, spec.barrier, n)
        grad, u, u_nom = np.empty(n), np.empty(n), np.empty(n)
        goal = robot.sample_uniform(rng, 1)[0]
        rows = []
        for q in robot.sample_uniform(rng, 20):
            status, h = cloud_cbf_step(q, goal, obs_arrays(seen), seen.grid.cell, seen.k,
                                       seen.floor, spec.barrier.arrays, spec.nominal.gain,
                                       spec.nominal.u_max, spec.alpha, spec.penalty, scratch,
                                       grad, u, u_nom)
            rows.append(np.concatenate([[status, h], grad, u, u_nom,
                                        scratch[9].ravel().astype(float)]))
        out[tag + "/step"] = np.array(rows)
        # the index: cold and warm grid queries, and neighbour lists along a line
        b, cloud, K, g = observation.links, observation.cloud(), seen.k, seen.grid
        L = len(b.joints)
        link = np.repeat(np.arange(L), np.diff(seen.sphere_start))
        cand = np.flatnonzero(cloud.valid)
        slots, tracked = [], []
        sel = np.tile(g.order[:K], (L, 1))
        best, stamp = np.empty(K), np.zeros(len(cloud) + 1, dtype=np.int64)
        stamp2 = stamp.copy()
        near = np.full((L, 513), -1, dtype=np.int64)
        built = np.zeros((len(seen.sphere_r), 3))
        q0, q1 = robot.sample_uniform(rng, 2)
        for s in np.linspace(0.0, 1.0, 30):
            R, o, _ = b.frames(q0 + s * (q1 - q0))
            centres = np.einsum("sij,sj->si", R[link], seen.sphere_c) + o[link]
            for li in range(L):
                s0, s1 = seen.sphere_start[li], seen.sphere_start[li + 1]
                warm = rng.choice(cand, K, replace=False)
                best2 = np.empty(K)
                nearest_slots(cloud.points, g.lower, g.cell, g.dims, g.start, g.order,
                              centres, seen.sphere_r, s0, s1, K, warm, best2, stamp2)
                slots.append(np.concatenate([warm.astype(float), best2]))
                nearest_tracked(cloud.points, g.lower, g.cell, g.dims, g.start, g.order,
                                centres, seen.sphere_r, s0, s1, K, sel[li], best, stamp,
                                near[li], built[s0:s1], SKIN)
                tracked.append(np.concatenate([sel[li].astype(float), best,
                                               near[li, :1].astype(float)]))
        out[tag + "/slots"] = np.array(slots)
        out[tag + "/tracked"] = np.array(tracked)


def _batch(out: dict) -> None:
    """The batch state checks and the piece pairs (both robots, with and without a margin)."""
    from cbfinc.geometry import CollisionWorld
    from cbfinc.methods import get_profile
    from cbfinc.robots import load_robot

    for name in ("panda", "magician"):
        robot = load_robot(name)
        world = CollisionWorld(robot, get_profile(robot).problem_set("hard").problems[0].scene)
        rng = np.random.default_rng(5)
        Q = np.concatenate([q0 + np.linspace(0.0, 1.0, 30)[:, None] * (q1 - q0)
                            for q0, q1 in zip(robot.sample_uniform(rng, 20),
                                              robot.sample_uniform(rng, 20), strict=True)])
        for margin in (0.0, 0.02):
            out[f"batch/{name}/{margin}/check"] = world.check_states(Q, margin=margin)
        out[f"batch/{name}/distance"] = world.min_distance_batch(Q[:200])


def _qp(out: dict) -> None:
    """The one-constraint QP in Python and in numba on random (some saturated) inputs."""
    from cbfinc.compiled.cbf_qp_kernel import _relaxed_qp
    from cbfinc.control.qp_solver import solve_cbf_qp

    rng = np.random.default_rng(3)
    py, nb = [], []
    for i in range(400):
        n = 7 if i % 2 else 4
        u_max = rng.uniform(0.2, 2.0, n)
        u_nom = rng.uniform(-3.0, 3.0, n)
        a = rng.normal(size=n) * (rng.uniform(size=n) > 0.2)
        b = float(rng.normal() * 3.0)
        penalty = float(rng.choice([0.5, 10.0, 1e3]))
        sol = solve_cbf_qp(u_nom, a, b, u_max, penalty)
        py.append(np.concatenate([sol.u, [sol.slack, sol.multiplier, sol.active]]))
        u = np.empty(n)
        slack, lam, changed = _relaxed_qp(np.clip(u_nom, -u_max, u_max) if i % 3 else u_nom,
                                          a, b, u_max, penalty, u)
        nb.append(np.concatenate([u, [slack, lam, changed]]))
    out["qp/python"] = np.concatenate(py)  # rows of n + 3 (n differs)
    out["qp/numba"] = np.concatenate(nb)


def snapshot() -> dict[str, np.ndarray]:
    """Every output array by name (see the module docstring)."""
    out: dict[str, np.ndarray] = {}
    _qp(out)
    _batch(out)
    _fused(out)
    _cloud(out)
    return out


if __name__ == "__main__":
    data = snapshot()
    REFERENCE.parent.mkdir(exist_ok=True)
    doc = {"versions": versions(), "arrays": {k: digest(v) for k, v in sorted(data.items())}}
    REFERENCE.write_text(json.dumps(doc, indent=0) + "\n")
    if "--npz" in sys.argv:
        np.savez_compressed(sys.argv[sys.argv.index("--npz") + 1], **data)
    print(f"{len(data)} arrays -> {REFERENCE}", file=sys.stderr)

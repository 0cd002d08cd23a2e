"""Timing of the exact CBF-QP at n = 7 (a script, not a test).

Run: ``.venv/bin/python benchmarks/bench_qp.py [--instances 10000] [--slsqp 300]``

Prints per-call medians of :func:`cbfinc.control.solve_cbf_qp` over random instances, split by
regime (constraint inactive / active with an exact root / infeasible so the slack is paid), the
per-instance cost of :func:`cbfinc.control.solve_cbf_qp_batch`, a full
:meth:`CbfQpFilter.step` with an analytic barrier, and SciPy's SLSQP on the same (u, r)
problem as a generic-solver reference (the only QP solver in the environment).
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import scipy.optimize

from cbfinc.control import (
    CbfQpFilter,
    LqrController,
    SphereBarrier,
    solve_cbf_qp,
    solve_cbf_qp_batch,
)

N_JOINTS = 7
PENALTY = 5000.0
REGIMES = ("inactive", "active", "slack")


def make_instances(
    rng: np.random.Generator, count: int, n: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, list[str]]:
    """Random QPs: (U_nom (N, n) [rad/s], A (N, n), b (N,), u_max (n,) [rad/s], regime labels)."""
    u_max = np.full(n, 2.0)  # Franka-like joint speed bound [rad/s]
    U = rng.uniform(-1.0, 1.0, (count, n)) * u_max  # LQR output is already clipped
    A = rng.normal(size=(count, n))
    reach = np.abs(A) @ u_max  # |a·u| <= reach over the box
    g_nom = np.einsum("ij,ij->i", A, U)
    labels = [REGIMES[i % 3] for i in range(count)]
    b = np.empty(count)
    for k, kind in enumerate(labels):
        if kind == "inactive":
            b[k] = -g_nom[k] - rng.uniform(0.01, 1.0)
        elif kind == "active":  # g(0) > 0 but attainable: interior root
            b[k] = -g_nom[k] + rng.uniform(0.0, 1.0) * (reach[k] + g_nom[k])
        else:
            b[k] = reach[k] + rng.uniform(0.1, 2.0)
    return U, A, b, u_max, labels


def time_single(U: np.ndarray, A: np.ndarray, b: np.ndarray, u_max: np.ndarray) -> np.ndarray:
    """Per-call wall time [s] of solve_cbf_qp, one sample per instance."""
    bs = b.tolist()
    out = np.empty(U.shape[0])
    clock = time.perf_counter
    for k in range(U.shape[0]):
        u_nom, a, bk = U[k], A[k], bs[k]
        t0 = clock()
        solve_cbf_qp(u_nom, a, bk, u_max, PENALTY)
        out[k] = clock() - t0
    return out


def time_slsqp(U: np.ndarray, A: np.ndarray, b: np.ndarray, u_max: np.ndarray) -> np.ndarray:
    """Per-call wall time [s] of SLSQP on the same problem (slack scaled as s = p r)."""
    n = U.shape[1]
    bounds = [(-m, m) for m in u_max] + [(0.0, None)]
    out = np.empty(U.shape[0])
    for k in range(U.shape[0]):
        u_nom, a, bk = U[k], A[k], float(b[k])

        def fun(x: np.ndarray, u_nom: np.ndarray = u_nom) -> float:
            return float(np.sum((x[:n] - u_nom) ** 2) + x[n])

        def jac(x: np.ndarray, u_nom: np.ndarray = u_nom) -> np.ndarray:
            return np.append(2.0 * (x[:n] - u_nom), 1.0)

        def con(x: np.ndarray, a: np.ndarray = a, bk: float = bk) -> float:
            return float(x[n] / PENALTY - a @ x[:n] - bk)

        x0 = np.append(u_nom, 0.0)
        t0 = time.perf_counter()
        scipy.optimize.minimize(
            fun,
            x0,
            jac=jac,
            method="SLSQP",
            bounds=bounds,
            constraints=[{"type": "ineq", "fun": con}],
            options={"ftol": 1e-10},
        )
        out[k] = time.perf_counter() - t0
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--instances", type=int, default=10_000)
    parser.add_argument("--slsqp", type=int, default=300, help="instances timed with SLSQP")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()

    rng = np.random.default_rng(args.seed)
    U, A, b, u_max, labels = make_instances(rng, args.instances, N_JOINTS)
    lab = np.array(labels)

    time_single(U[:500], A[:500], b[:500], u_max)  # warm-up
    single = time_single(U, A, b, u_max)

    batch_runs = []
    for _ in range(5):
        t0 = time.perf_counter()
        solve_cbf_qp_batch(U, A, b, u_max, PENALTY)
        batch_runs.append((time.perf_counter() - t0) / args.instances)
    batch = float(np.median(batch_runs))

    filt = CbfQpFilter(SphereBarrier(np.zeros(N_JOINTS), 0.5, 0.1), LqrController(u_max))
    Q = rng.uniform(-1.5, 1.5, (2000, N_JOINTS))
    goal = np.full(N_JOINTS, 1.0)
    steps = np.empty(Q.shape[0])
    for k in range(Q.shape[0]):
        t0 = time.perf_counter()
        filt.step(Q[k], None, goal)
        steps[k] = time.perf_counter() - t0

    m = min(args.slsqp, args.instances)
    slsqp = time_slsqp(U[:m], A[:m], b[:m], u_max) if m > 0 else np.array([np.nan])

    us = 1e6
    print(f"CBF-QP timing, n = {N_JOINTS}, p = {PENALTY:g}, {args.instances} random instances")
    print(f"{'method':44s} {'median [us]':>12s} {'p90 [us]':>10s}")
    rows = [("solve_cbf_qp, all instances", single)]
    rows += [(f"solve_cbf_qp, {r}", single[lab == r]) for r in REGIMES]
    rows += [("CbfQpFilter.step (SphereBarrier + LQR + QP)", steps)]
    for name, t in rows:
        print(f"{name:44s} {np.median(t) * us:12.2f} {np.percentile(t, 90) * us:10.2f}")
    print(f"{'solve_cbf_qp_batch, per instance':44s} {batch * us:12.3f} {'':>10s}")
    print(
        f"{f'SLSQP (scipy), {m} instances':44s} {np.median(slsqp) * us:12.1f} "
        f"{np.percentile(slsqp, 90) * us:10.1f}"
    )
    print(f"ratio SLSQP / solve_cbf_qp (medians): {np.median(slsqp) / np.median(single):.0f}x")


if __name__ == "__main__":
    main()

"""Problems per second of the exact batched CBF-QP against library solvers, in the same run, one core.

Problems are real DP-CBF rows: a robot with N = 32 disc obstacles around it (30 % moving), u_nom drawn
beyond the action box. ``solve_cbf_qp`` (numba, single-threaded) solves the whole batch; the baselines
solve a subset one problem per call: OSQP (eps_abs = eps_rel = 1e-8, set up once and updated per
problem, its fastest use) and Clarabel (tolerances 1e-12, set up per problem), whose answers also give
the deviation. Prints JSON, then a one-line summary.

    python benchmarks/teacher_qp.py            # 1e6 problems, 300 per baseline
    python benchmarks/teacher_qp.py --quick    # 1e5 problems, 50 per baseline
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

import numpy as np


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--quick", action="store_true", help="short run")
    parser.add_argument("--rows", type=int, default=32, help="N, rows per problem")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)

    import osqp
    from scipy import sparse

    from teacher_drake.limits import RobotLimits
    from teacher_drake.cbf.qp import solve_cbf_qp, solve_cbf_qp_reference
    from teacher_drake.cbf.verification import random_qp_rows

    n_batch, n_base = (100_000, 50) if args.quick else (1_000_000, 300)
    rng = np.random.default_rng(args.seed)
    u_nom, G, b = random_qp_rows(rng, n_batch, args.rows, padded=False)
    limits = RobotLimits()
    lo, hi = np.array([limits.a_min, -limits.omega_max]), np.array([limits.a_max, limits.omega_max])

    solve_cbf_qp(u_nom[:10], G[:10], b[:10], lo, hi)  # compile (or load numba's cache) outside the timing
    times = []
    for _ in range(3):
        start = time.perf_counter()
        ours = solve_cbf_qp(u_nom, G, b, lo, hi)
        times.append(time.perf_counter() - start)
    ours_rate = n_batch / min(times)

    sub = slice(0, n_base)
    start = time.perf_counter()
    clar = solve_cbf_qp_reference(u_nom[sub], G[sub], b[sub], lo, hi, "clarabel")
    clarabel_rate = n_base / (time.perf_counter() - start)

    P = sparse.csc_matrix(2.0 * np.eye(2))
    A0 = sparse.csc_matrix(np.ones((args.rows + 2, 2)))  # dense pattern, so every update has the same nonzeros
    A0.data[:] = np.vstack([G[0], np.eye(2)]).T.ravel()
    prob = osqp.OSQP()
    prob.setup(P, -2.0 * u_nom[0], A0, np.concatenate([b[0], lo]), np.concatenate([np.full(args.rows, np.inf), hi]),
               eps_abs=1e-8, eps_rel=1e-8, polishing=False, verbose=False, max_iter=100_000)
    osqp_u = np.full((n_base, 2), np.nan)
    start = time.perf_counter()
    for k in range(n_base):
        A = np.vstack([G[k], np.eye(2)])
        prob.update(q=-2.0 * u_nom[k], Ax=A.T.ravel(), l=np.concatenate([b[k], lo]))
        res = prob.solve(raise_error=False)
        if res.info.status_val == osqp.SolverStatus.OSQP_SOLVED:
            osqp_u[k] = res.x
    osqp_rate = n_base / (time.perf_counter() - start)

    ok = ours.ok[sub]
    both = ok & clar.ok
    both_osqp = ok & np.isfinite(osqp_u[:, 0])
    result = {
        "rows": args.rows,
        "problems": n_batch,
        "baseline_problems": n_base,
        "cpu_threads_ours": 1,
        "cpus_available": len(os.sched_getaffinity(0)),
        "feasible_fraction": float(ours.ok.mean()),
        "solve_cbf_qp_problems_per_s": ours_rate,
        "osqp_eps1e-8_problems_per_s": osqp_rate,
        "clarabel_problems_per_s": clarabel_rate,
        "speedup_vs_osqp": ours_rate / osqp_rate,
        "speedup_vs_clarabel": ours_rate / clarabel_rate,
        "feasibility_flags_agree_clarabel": bool(np.array_equal(ok, clar.ok)),
        "max_dev_vs_clarabel": float(np.max(np.abs(ours.u[sub][both] - clar.u[both]))) if both.any() else None,
        "max_dev_vs_osqp": float(np.max(np.abs(ours.u[sub][both_osqp] - osqp_u[both_osqp]))) if both_osqp.any() else None,
    }
    print(json.dumps(result, indent=2))
    print(
        f"solve_cbf_qp N={args.rows}: {ours_rate:.3g} problems/s on one core, {result['speedup_vs_osqp']:.0f}x OSQP "
        f"({osqp_rate:.3g}/s), {result['speedup_vs_clarabel']:.0f}x Clarabel ({clarabel_rate:.3g}/s), "
        f"max deviation from Clarabel {result['max_dev_vs_clarabel']:.2e}"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())

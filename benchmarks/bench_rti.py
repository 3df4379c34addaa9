"""Benchmark: the real-time NMPC schemes (:mod:`gcs_planner.nmpc.rti`) against the converged IPOPT NMPC, in one run.

    .venv/bin/python benchmarks/bench_rti.py [--windows 0:3,14:1] [--schemes hpipm-rti-1,ipopt-rti-3@inf,sqp-osqp-1]
        [--viol-tol 0.5] [--season winter] [--json FILE]

Each window (``START:HOURS``, hours after the season's dawn) is flown by
:func:`gcs_planner.runs.standalone.run_day` (the planner loop on the 1 s RK4 truth, in memory)
first with :class:`~gcs_planner.nmpc.solver.NmpcSolver` (IPOPT to convergence, the reference),
then with each scheme, one after the other in this process, so that they share the machine's
load.  Per window and scheme: the warm solves' wall time p50 / p95 / max (ms; the first, cold
IPOPT solve of each run left out), iterations, the loop's wall time, the battery at the end
E_end (MJ) and its difference from the reference (% and MJ; dTE: the total energy's, the altitude
counted), the failure policy's failures,
the fast scheme's fallbacks to IPOPT, and the largest distance from the station centre.  The
schemes are ``hpipm-rti-K`` (K real-time SQP steps on HPIPM's stage-wise QP, the default of
:class:`RtiSolver`), ``ipopt-rti-K`` (IPOPT with at most K iterations a warm solve) and
``sqp-QP-K`` (CasADi's sqpmethod, K SQP steps, QP solver QP: osqp or qrqp); ``@TOL`` sets a
scheme's acceptance tolerance (``@inf``: every fast plan is flown).  Exit status 0 when some
scheme meets the issue's targets in every window.  It also prints whether fatrop
and hpipm take the NLP as it is.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from typing import Any

import numpy as np

from gcs_planner.nmpc.rti import RtiSolver, structured_solvers
from gcs_planner.nmpc.solver import NmpcSolver
from gcs_planner.runs.standalone import run_day
from sitl_aircraft.params import load_params

#: The issue's targets: warm solve p50 / p95 (s), energy at the end within this share of IPOPT's.
TARGETS = {"p50_s": 0.020, "p95_s": 0.060, "energy_loss": 0.001}


def make_solver(name: str, params: Any, viol_tol: float) -> NmpcSolver:
    """``ipopt`` (the reference), ``hpipm-rti-K[-reflect][~REG]``, ``ipopt-rti-K`` or ``sqp-QP-K``, each
    optionally ``@TOL`` (its own ``viol_tol``: ``ipopt-rti-3@inf`` flies every fast plan); ``~REG``
    the smallest eigenvalue of hpipm's stage Hessians (``hessian_reg``, 1e-8)."""
    if "@" in name:
        name, tol = name.split("@")
        viol_tol = float(tol)
    reg = RtiSolver.__init__.__kwdefaults__["hessian_reg"]
    if "~" in name:  # hpipm-rti-1~1e-8: the stage Hessians' smallest eigenvalue
        name, r = name.split("~")
        reg = float(r)
    if name == "ipopt":
        return NmpcSolver(params)
    parts = name.split("-")
    if parts[0] in ("ipopt", "hpipm") and len(parts) in (3, 4) and parts[1] == "rti":
        cvx = parts[3] if len(parts) == 4 else "clip"  # hpipm-rti-1-reflect: the stage Hessians' eigenvalues reflected
        return RtiSolver(
            params, scheme=parts[0], max_iter=int(parts[2]), viol_tol=viol_tol, convexify=cvx, hessian_reg=reg
        )
    if parts[0] == "sqp" and len(parts) == 3:
        return RtiSolver(params, scheme="sqp", qpsol=parts[1], max_iter=int(parts[2]), viol_tol=viol_tol)
    raise SystemExit(f"bench_rti: unknown scheme {name!r} (ipopt, hpipm-rti-K, ipopt-rti-K, sqp-QP-K)")


def fly(name: str, params: Any, season: str, start_h: float, hours: float, viol_tol: float) -> dict[str, Any]:
    solver = make_solver(name, params, viol_tol)
    tic = time.perf_counter()
    r = run_day(season, hours, solver=solver, start_offset_s=start_h * 3600.0)
    wall = time.perf_counter() - tic
    s = r.summary()
    warm = [rec for rec in r.solves[1:] if rec.policy == "warm"]
    ms = np.array([rec.solve_s for rec in warm]) * 1e3 if warm else np.zeros(1)
    it = np.array([rec.iterations for rec in warm]) if warm else np.zeros(1)
    records = getattr(solver, "records", [])
    return {
        "scheme": name,
        "window": f"{start_h:g}:{hours:g}",
        "n_warm": len(warm),
        "p50_ms": float(np.percentile(ms, 50)),
        "p95_ms": float(np.percentile(ms, 95)),
        "max_ms": float(ms.max()),
        "iter_mean": float(it.mean()),
        "iter_p95": float(np.percentile(it, 95)),
        "wall_s": wall,
        "E_end_MJ": s["E_end_MJ"],
        "TE_end_MJ": s["TE_end_MJ"],
        "failures": s["n_failed"],
        "unrecovered": s["n_unrecovered"],
        "fallbacks": sum(not x.accepted for x in records),
        "fast_solves": len(records),
        "fast_p50_ms": float(np.percentile([x.fast_s * 1e3 for x in records], 50)) if records else float("nan"),
        "max_radius_m": s["max_radius_m"],
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--season", default="winter")
    ap.add_argument("--windows", default="0:3,14:1", help="START:HOURS after dawn, comma-separated")
    ap.add_argument("--schemes", default="hpipm-rti-1,hpipm-rti-1@inf,hpipm-rti-3@inf,ipopt-rti-3@inf,sqp-osqp-1@inf")
    ap.add_argument("--viol-tol", type=float, default=RtiSolver.__init__.__kwdefaults__["viol_tol"])
    ap.add_argument("--json", default=None, metavar="FILE", help="also write the rows as JSON")
    a = ap.parse_args(argv)
    params = load_params()
    names = ["ipopt", *[x for x in a.schemes.split(",") if x]]
    print("structured solvers on this NLP:", file=sys.stderr)
    for k, v in structured_solvers(NmpcSolver(params)).items():
        print(f"  {k}: {v}", file=sys.stderr)
    rows: list[dict[str, Any]] = []
    for win in a.windows.split(","):
        start_h, hours = (float(x) for x in win.split(":"))
        for name in names:
            row = fly(name, params, a.season, start_h, hours, a.viol_tol)
            rows.append(row)
            print(f"  {row['window']:>6s} {name:14s} done in {row['wall_s']:.0f} s", file=sys.stderr, flush=True)
    met: dict[str, bool] = {}
    print(f"{a.season}, windows (start h after dawn : hours) {a.windows}; viol_tol {a.viol_tol}")
    hdr = (
        f"{'window':>7s} {'scheme':14s} {'n':>4s} {'p50':>7s} {'p95':>7s} {'max':>7s} {'it':>5s} {'wall':>6s} "
        f"{'E_end':>8s} {'dE %':>8s} {'dE MJ':>8s} {'dTE MJ':>7s} {'fail':>4s} {'fallb':>7s} {'r_max':>6s}"
    )
    print(hdr + "\n" + f"{'':7s} {'':14s} {'':4s} {'ms':>7s} {'ms':>7s} {'ms':>7s} {'':5s} {'s':>6s} {'MJ':>8s}")
    for row in rows:
        ref = next(r for r in rows if r["window"] == row["window"] and r["scheme"] == "ipopt")
        d = row["E_end_MJ"] - ref["E_end_MJ"]
        row["dE_MJ"], row["dE_pct"] = d, 100.0 * d / ref["E_end_MJ"]
        row["dTE_MJ"] = row["TE_end_MJ"] - ref["TE_end_MJ"]  # battery and m g (h - h_min): the altitude counted
        print(
            f"{row['window']:>7s} {row['scheme']:14s} {row['n_warm']:4d} {row['p50_ms']:7.1f} {row['p95_ms']:7.1f} "
            f"{row['max_ms']:7.1f} {row['iter_mean']:5.1f} {row['wall_s']:6.1f} {row['E_end_MJ']:8.3f} "
            f"{row['dE_pct']:+8.3f} {row['dE_MJ']:+8.3f} {row['dTE_MJ']:+7.3f} {row['failures']:4d} "
            f"{row['fallbacks']:3d}/{row['fast_solves']:<3d} {row['max_radius_m']:6.0f}"
        )
        if row["scheme"] != "ipopt":
            met[row["scheme"]] = met.get(row["scheme"], True) and (
                row["p50_ms"] <= 1e3 * TARGETS["p50_s"]
                and row["p95_ms"] <= 1e3 * TARGETS["p95_s"]
                and -row["dE_pct"] <= 100.0 * TARGETS["energy_loss"]
            )
    meeting = ", ".join(k for k, v in met.items() if v) or "no scheme meets all"
    print(
        f"targets: warm solve p50 <= {1e3 * TARGETS['p50_s']:.0f} ms, p95 <= {1e3 * TARGETS['p95_s']:.0f} ms, "
        f"E_end loss <= {100 * TARGETS['energy_loss']:.1f} %: {meeting}"
    )
    if a.json:
        with open(a.json, "w") as fh:
            json.dump(rows, fh, indent=1)
    return 0 if any(met.values()) else 1


if __name__ == "__main__":
    sys.exit(main())

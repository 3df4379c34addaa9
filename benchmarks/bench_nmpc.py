"""Benchmark: the NMPC in the planner loop over the in-memory link (no MAVLink) for the 24 h winter day.

    .venv/bin/python benchmarks/bench_nmpc.py [--transcription trapezoidal|implicit-euler|rk4|radau]
        [--radau-degree 2] [--prox-weight W] [--hours 24] [--season winter] [--json]

Prints the end-of-day battery and total energy, the maximum distance from the station, the
per-solve wall time p50/p95/max, IPOPT iterations, failures and how far the plans' promised
energy is from what the truth model delivered.  The loop is :class:`gcs_planner.loop.PlannerLoop`
(the one that flies: state prediction, failure policy, plan acceptance by the vehicle's
autopilot), see :mod:`gcs_planner.runs.standalone`.
"""

from __future__ import annotations

import argparse
import json
import sys

from gcs_planner.nmpc import TRANSCRIPTIONS, NmpcConfig
from gcs_planner.runs.standalone import run_day

TARGETS = {"E_end_MJ": 33.0, "max_radius_m": 3300.0, "solve_s_p95": 0.25}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--season", default="winter")
    ap.add_argument("--hours", type=float, default=24.0)
    ap.add_argument("--transcription", default=NmpcConfig().transcription, choices=TRANSCRIPTIONS)
    ap.add_argument("--rk4-substeps", type=int, default=4)
    ap.add_argument("--radau-degree", type=int, default=2)
    ap.add_argument(
        "--prox-weight", type=float, default=NmpcConfig().prox_weight, help="NmpcConfig.prox_weight (0: none)"
    )
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args(argv)
    cfg = NmpcConfig(
        transcription=a.transcription,
        rk4_substeps=a.rk4_substeps,
        radau_degree=a.radau_degree,
        prox_weight=a.prox_weight,
    )
    r = run_day(a.season, a.hours, config=cfg, progress=not a.json)
    s = r.summary()
    if a.json:
        print(json.dumps(s))
        return 0
    print(
        f"NMPC in the planner loop (in-memory link), {a.season}, {s['hours']:.1f} h, transcription {s['transcription']}"
    )
    print(f"  E_end        {s['E_end_MJ']:8.2f} MJ   (paper 33.98 MJ; target >= {TARGETS['E_end_MJ']})")
    print(f"  TE_end       {s['TE_end_MJ']:8.2f} MJ")
    print(f"  max radius   {s['max_radius_m']:8.1f} m    (hard limit {TARGETS['max_radius_m']:.0f} m)")
    print(
        f"  solve time   p50 {s['solve_s_p50']:.3f} s  p95 {s['solve_s_p95']:.3f} s  max {s['solve_s_max']:.3f} s"
        f"  total {s['solve_s_total']:.1f} s   (target p95 <= {TARGETS['solve_s_p95']} s)"
    )
    print(
        f"  iterations   p50 {s['iter_p50']:.0f}  p95 {s['iter_p95']:.0f}  max {s['iter_max']}  mean "
        f"{s['iter_mean']:.1f}"
    )
    print(
        f"  solves       {s['n_solves']}  failed first try {s['n_failed']}"
        f" (recovered: cold retry {s['n_cold_retry']}, previous tail {s['n_tail']}, orbit {s['n_orbit']});"
        f" plans accepted {s['n_plans']}, refused {s['n_rejected']}"
    )
    print(
        f"  plan - truth total energy: {s['plan_minus_truth_TE_per_period_kJ']:.2f} kJ per 80 s period,"
        f" {s['plan_minus_truth_TE_sum_MJ']:.2f} MJ summed; tracking error p50 {s['track_err_m_p50']:.1f} m,"
        f" max {s['track_err_m_max']:.1f} m"
    )
    print(f"  wall         {s['wall_s']:.1f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())

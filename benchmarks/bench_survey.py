"""The surveillance mission (``gcs-planner survey``) on the fine grid, both objectives: the
numbers of docs/survey.md's table ("Beside the seed", the dt = 300 s rows) and what the tests
held on that grid.

    .venv/bin/python benchmarks/bench_survey.py [--dt 300] [--json]

Solves hosseini2013's day (01:00-24:00 local, 2012-04-01) with coverage alone and with
coverage + energy on nodes ``--dt`` s apart (default 300: 277 nodes), flies each plan again at
1 s (the audit) and prints, per objective, the plan's coverage and final SOC, the 1 s flight's
SOC, coverage and closure, the solve's wall time and iterations, beside the table's values.
Exit status 1 when a solve fails or takes 5 min or more, or the checks of the fine grid miss:
the 1 s flight of coverage + energy ends within 0.02 SOC of its plan, within 500 m of the
origin, with a coverage within 3 % of the plan's; coverage alone's flight ends no lower than
0.02 SOC below its plan (its final SOC is open); coverage + energy ends at least 0.1 SOC above
coverage alone with a coverage within 2 % of it; the flights' airspeed stays above 9 m/s.
The test suite (tests/test_survey.py) holds the same checks on the seed's 24 hourly nodes; the
fine grid is solved here only (two solves of about a minute each: the suite's budget is 5 min).

Measured 2026-12-24 19:46-19:49 beside other jobs (load 5-6 on the 2 cores): both rows of the
table to the printed digits (coverage 17541 km*s, SOC 0.253, flown 0.417 / 17692 / 185 m;
coverage + energy 17540, 0.439, flown 0.438 / 17694 / 37 m), solves 64.0 s (1317 iterations)
and 76.1 s (1375), every check met, exit status 0.
"""

from __future__ import annotations

import argparse
import json
import sys
import time

#: docs/survey.md, "Beside the seed", the dt = 300 s rows: C (km*s), SOC(t_f), flown at 1 s: SOC, C, closure (m).
TABLE = {
    "coverage": {
        "C_kms": 17541.0,
        "SOC_end": 0.253,
        "audit_SOC_end": 0.417,
        "audit_C_kms": 17692.0,
        "closure_m": 185.0,
    },
    "coverage+energy": {
        "C_kms": 17540.0,
        "SOC_end": 0.439,
        "audit_SOC_end": 0.438,
        "audit_C_kms": 17694.0,
        "closure_m": 37.0,
    },
}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--dt", type=float, default=300.0, help="node spacing, s (default 300)")
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    args = ap.parse_args(argv)

    from gcs_planner.survey import nlp
    from gcs_planner.survey.cli import node_times, run_survey
    from gcs_planner.survey.mission import Mission, mission_times
    from sitl_aircraft.params import load_params

    p = load_params("hosseini2013")
    m = Mission()
    t0, t1 = mission_times(p, m)
    t = node_times(t0, t1, None, args.dt)
    rows: dict[str, dict] = {}
    for obj in nlp.OBJECTIVES:
        tic = time.perf_counter()
        _, aud, _, s = run_survey(p, m, obj, t)
        s = dict(s, audit_V_min_mps=float(aud.states[:, 3].min()), wall_s=time.perf_counter() - tic)
        rows[obj] = s
    cov, both = rows["coverage"], rows["coverage+energy"]
    checks = {
        "both solved": cov["success"] and both["success"],
        "solves under 5 min": cov["solve_s"] < 300.0 and both["solve_s"] < 300.0,
        "coverage+energy flown: SOC within 0.02": abs(both["audit_SOC_end"] - both["SOC_end"]) <= 0.02,
        "coverage flown: SOC not 0.02 below": cov["audit_SOC_end"] >= cov["SOC_end"] - 0.02,
        "coverage+energy: SOC 0.1 above coverage": both["SOC_end"] > cov["SOC_end"] + 0.1,
        "coverage+energy: coverage within 2 %": abs(both["C_kms"] - cov["C_kms"]) < 0.02 * cov["C_kms"],
        "coverage+energy flown: closure under 500 m": both["closure_m"] < 500.0,
        "coverage+energy flown: coverage within 3 %": abs(both["audit_C_kms"] / both["C_kms"] - 1.0) < 0.03,
        "flown above 9 m/s": both["audit_V_min_mps"] > 9.0 and cov["audit_V_min_mps"] > 9.0,
    }
    ok = all(checks.values())
    if args.json:
        print(json.dumps({"dt_s": args.dt, "nodes": len(t), "results": rows, "checks": checks, "ok": ok}))
    else:
        print(f"survey, hosseini2013, {len(t)} nodes (dt = {args.dt:g} s); docs/survey.md's table in brackets")
        for obj, s in rows.items():
            ref = TABLE.get(obj, {}) if args.dt == 300.0 else {}

            def val(key: str, fmt: str, s: dict = s, ref: dict = ref) -> str:
                return f"{s[key]:{fmt}}" + (f" ({ref[key]:{fmt}})" if key in ref else "")

            print(
                f"  {obj:16s} C {val('C_kms', '.0f')} km*s, SOC {val('SOC_end', '.3f')}; flown at 1 s: "
                f"SOC {val('audit_SOC_end', '.3f')}, C {val('audit_C_kms', '.0f')}, "
                f"closure {val('closure_m', '.0f')} m, "
                f"V >= {s['audit_V_min_mps']:.2f} m/s; solve {s['solve_s']:.1f} s, {s['iterations']} iterations, "
                f"{s['status']}"
            )
        for name, good in checks.items():
            print(f"  {'ok  ' if good else 'MISS'} {name}")
        print("all checks met" if ok else "CHECKS MISSED")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())

"""The winter day optimum against the paper and against the truth: implicit Euler on the 8 s grid, seeded.

    .venv/bin/python benchmarks/bench_dayopt.py [--season winter] [--seed nmpc|baseline|LOG.mcap]
        [--hours 24] [--transcription implicit-euler] [--grids S,S,...] [--json]

Runs ``gcs-planner optimize-day --season S --seed SEED --json`` in-process (24 h from the
season's dawn unless ``--hours``, the default grids unless ``--grids``, and the move-weight
homotopy) and prints the end-of-day battery, the paper's value (Table 12, the NMPC's E_end;
a whole day only), their difference, the re-simulation's battery and its difference from the
optimum, the optimum's truth defects (each grid step flown on the 1 s truth from its node:
:mod:`gcs_planner.dayopt.defects`), the seed's and the solves' wall time and the iterations per
grid.  Exit status 1 when IPOPT did not succeed, a whole day's optimum misses the paper by more
than 0.5 %, or the re-simulation ends more than 0.1 % below the optimum (a bound the truth
flies; not met yet by any transcription).
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import sys

from gcs_planner.cli import main as gcs_main

#: Table 12 (Martin et al.), the NMPC's end-of-day battery energy, MJ.
PAPER_E_END_MJ = {"winter": 33.98, "spring": 59.31, "summer": 82.95, "fall": 59.25}
#: The day optimum within this fraction of the paper.
REL_TOL = 0.005
#: The re-simulation's battery within this fraction of the optimum's.
RESIM_TOL = 0.001


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--season", choices=list(PAPER_E_END_MJ), default="winter")
    ap.add_argument("--seed", default="nmpc", help="optimize-day --seed (default nmpc)")
    ap.add_argument("--hours", type=float, default=24.0, help="span from dawn, h (default 24: the paper's day)")
    ap.add_argument("--transcription", default="implicit-euler", help="optimize-day --transcription")
    ap.add_argument("--grids", default=None, help="optimize-day --grids (default its own)")
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    args = ap.parse_args(argv)
    cmd = ["optimize-day", "--season", args.season, "--seed", args.seed, "--hours", f"{args.hours:g}"]
    cmd += ["--transcription", args.transcription, *(["--grids", args.grids] if args.grids else []), "--json"]
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        code = gcs_main(cmd)
    if code not in (0, 1):
        print(f"bench_dayopt: optimize-day exited {code}", file=sys.stderr)
        return 1
    s = json.loads(buf.getvalue())
    whole_day = args.hours == 24.0
    paper = PAPER_E_END_MJ[args.season] if whole_day else None
    rel = s["E_end_MJ"] / paper - 1.0 if paper is not None else None
    resim_rel = s["resim_E_end_MJ"] / s["E_end_MJ"] - 1.0
    checks = {
        "success": bool(s["success"]),
        "paper": rel is None or abs(rel) <= REL_TOL,
        "resim": resim_rel >= -RESIM_TOL,
    }
    ok = all(checks.values())
    out = {
        "season": args.season,
        "hours": args.hours,
        "transcription": s["transcription"],
        "seed": s["seed"],
        "E_end_MJ": s["E_end_MJ"],
        "paper_MJ": paper,
        "rel": rel,
        "resim_rel": resim_rel,
        "truth_defect": s["truth_defect"],
        "status": s["status"],
        "seed_s": s["seed_s"],
        "solve_s": s["solve_s"],
        "build_s": s["build_s"],
        "wall_s": s["wall_s"],
        "resim_E_end_MJ": s["resim_E_end_MJ"],
        "resim_track_err_m_max": s["resim"]["track_err_m_max"],
        "n_var": s["n_var"],
        "grids": [
            {k: g[k] for k in ("node_s", "move_weight", "iterations", "solve_s", "status", "E_end_MJ")}
            for g in s["grids"]
        ],
        "checks": checks,
        "ok": ok,
    }
    if args.json:
        print(json.dumps(out))
    else:
        vs = f"paper {paper:.2f} MJ, {100 * rel:+.2f} % (limit {100 * REL_TOL:.1f} %)" if paper else "no paper value"
        print(
            f"{args.season}, {args.hours:g} h, {s['transcription']}: day optimum {s['E_end_MJ']:.3f} MJ "
            f"({s['status']}), {vs}; re-simulated {s['resim_E_end_MJ']:.3f} MJ, {100 * resim_rel:+.2f} % "
            f"(limit {-100 * RESIM_TOL:.1f} %; off the plan by up to {s['resim']['track_err_m_max']:.0f} m)"
        )
        d = s["truth_defect"]
        print(
            f"  truth defect a step: position {d['position_m_p50']:.2f} m median, {d['position_m_max']:.2f} m max; "
            f"altitude {d['altitude_m_max']:.2f} m, airspeed {d['airspeed_mps_max']:.3f} m/s, battery "
            f"{d['energy_kJ_max']:.2f} kJ max, {d['energy_MJ_sum']:+.3f} MJ summed; open loop "
            f"{d['open_loop_E_end_MJ']:.3f} MJ, {d['open_loop_position_m_max']:.2f} m off at most"
        )
        print(
            f"  seed ({s['seed']}) {s['seed_s']:.1f} s, solves {s['solve_s']:.1f} s, builds {s['build_s']:.1f} s, "
            f"wall {s['wall_s']:.1f} s"
        )
        for g in s["grids"]:
            print(
                f"  {g['node_s']:4.0f} s, move weight {g['move_weight']:g}: {g['iterations']} iterations, "
                f"{g['solve_s']:.1f} s, {g['status']}, E_end {g['E_end_MJ']:.3f} MJ"
            )
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())

"""The winter day optimum against the paper: implicit Euler on the 8 s grid, seeded.

    .venv/bin/python benchmarks/bench_dayopt.py [--season winter] [--seed nmpc|baseline|LOG.mcap] [--json]

Runs ``gcs-planner optimize-day --season S --seed SEED --json`` in-process (24 h from the
season's dawn, the default grids and the move-weight homotopy) and prints the end-of-day battery, the paper's value
(Table 12, the NMPC's E_end), their difference, the seed's and the solves' wall time and the
iterations per grid.  Exit status 1 when the optimum misses the paper by more than 0.5 %
or IPOPT did not succeed.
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


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--season", choices=list(PAPER_E_END_MJ), default="winter")
    ap.add_argument("--seed", default="nmpc", help="optimize-day --seed (default nmpc)")
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    args = ap.parse_args(argv)
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        code = gcs_main(["optimize-day", "--season", args.season, "--seed", args.seed, "--json"])
    if code not in (0, 1):
        print(f"bench_dayopt: optimize-day exited {code}", file=sys.stderr)
        return 1
    s = json.loads(buf.getvalue())
    paper = PAPER_E_END_MJ[args.season]
    rel = s["E_end_MJ"] / paper - 1.0
    ok = abs(rel) <= REL_TOL and s["success"]
    out = {
        "season": args.season,
        "seed": s["seed"],
        "E_end_MJ": s["E_end_MJ"],
        "paper_MJ": paper,
        "rel": rel,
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
        "ok": ok,
    }
    if args.json:
        print(json.dumps(out))
    else:
        print(
            f"{args.season}: day optimum {s['E_end_MJ']:.3f} MJ ({s['status']}), paper {paper:.2f} MJ, "
            f"{100 * rel:+.2f} % (limit {100 * REL_TOL:.1f} %); re-simulated {s['resim_E_end_MJ']:.3f} MJ "
            f"(off the plan by up to {s['resim']['track_err_m_max']:.0f} m)"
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

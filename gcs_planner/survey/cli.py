"""``gcs-planner survey``: the surveillance mission of Hosseini & Mesbahi 2013 as one NLP.

    gcs-planner survey [--aircraft A] [--objective coverage|coverage+energy] [--nodes N | --dt S]
                       [--soc-weight W] [--date D --site LAT,LON] [--return-to-origin | --no-return]
                       [--out DIR] [--json]

Checks the aircraft's lift, power and energy balances first (an aircraft that cannot fly is
refused in one line naming the balance), solves eqs. (13)-(17) (:mod:`gcs_planner.survey.nlp`),
re-flies the plan at 1 s (:mod:`gcs_planner.survey.audit`) and reports both.  Exit status: 0
solved, 1 IPOPT did not converge (its last iterate is still reported), 2 bad input or an
aircraft that cannot fly.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

from gcs_planner.cli_args import bounded
from sitl_aircraft.mission import parse_site
from sitl_aircraft.params import apply_overrides, load_params

from .mission import DEFAULT_DATE, Mission, SurveyError
from .nlp import DEFAULT_SOC_WEIGHT

__all__ = ["SEED_RESULTS", "add_cli", "run_survey"]

#: The seed's results (Hosseini & Mesbahi 2013, eqs. 18-19): C in its "km" (km*s) and SOC(t_f).
SEED_RESULTS = {"coverage": (16226.0, 0.383), "coverage+energy": (16372.0, 0.706)}
#: The seed's node count.
SEED_NODES = 24


def add_cli(add: Callable[..., argparse.ArgumentParser]) -> None:
    """Register ``survey`` with the ``gcs-planner`` parser's ``add`` helper."""
    sp = add(
        "survey",
        _cmd,
        "The surveillance mission of Hosseini & Mesbahi 2013: coverage (and battery) over a day, one NLP",
    )
    sp.add_argument(
        "--aircraft",
        default="hosseini2013",
        metavar="NAME|FILE",
        help="preset (hosseini2013, hosseini2013-printed) or TOML file with a [sensor]",
    )
    sp.add_argument(
        "--objective",
        choices=["coverage", "coverage+energy"],
        default="coverage+energy",
        help="maximise C(t_f) (eq. 13) or C(t_f) / C_ref + W SOC(t_f) (eq. 14, scaled; see --soc-weight)",
    )
    grid = sp.add_mutually_exclusive_group()
    grid.add_argument(
        "--nodes",
        type=int,
        default=None,
        metavar="N",
        help=f"nodes from start to end, equally spaced (default {SEED_NODES}: the seed's hourly nodes)",
    )
    grid.add_argument(
        "--dt",
        type=bounded(10.0, 3600.0, "--dt"),
        default=None,
        metavar="S",
        help="node spacing, s, 10..3600 (rounded so that the intervals fill the mission)",
    )
    sp.add_argument(
        "--soc-weight",
        type=bounded(0.0, 100.0, "--soc-weight"),
        default=DEFAULT_SOC_WEIGHT,
        metavar="W",
        help="weight W of SOC(t_f) next to C(t_f) / C_ref, C_ref = c_max x mission length (coverage+energy)",
    )
    sp.add_argument("--date", default=DEFAULT_DATE, metavar="YYYY-MM-DD", help="the day, 01:00 to 24:00 local time")
    sp.add_argument(
        "--site",
        default=None,
        metavar="LAT,LON[,UTC_OFFSET_H]",
        help="where (default: the aircraft's [site], San Diego at UTC-7 for hosseini2013)",
    )
    ret = sp.add_mutually_exclusive_group()
    ret.add_argument(
        "--return-to-origin",
        dest="return_to_origin",
        action="store_true",
        default=True,
        help="end at the origin at the start altitude (Table 1; default)",
    )
    ret.add_argument("--no-return", dest="return_to_origin", action="store_false", help="end anywhere")
    sp.add_argument(
        "--max-wall",
        type=bounded(1.0, 86400.0, "--max-wall"),
        default=290.0,
        metavar="S",
        help="IPOPT's wall-time limit, s",
    )
    sp.add_argument("--out", default=None, metavar="DIR", help="write the figures (PNG) and the plan (.npz) there")
    sp.add_argument("--json", action="store_true", help="print one JSON object")


def _cmd(args: argparse.Namespace) -> int:
    try:
        return _run(args)
    except SurveyError as exc:
        print(f"gcs-planner survey: {exc}", file=sys.stderr)
        return 2


def node_times(t0: float, t1: float, nodes: int | None, dt: float | None) -> Any:
    """Equally spaced node times (UNIX s) from ``nodes`` or a spacing ``dt``."""
    import numpy as np

    if nodes is not None:
        if not (2 <= nodes <= 20000):
            raise SurveyError(f"--nodes {nodes} is out of range [2, 20000]")
        n = nodes - 1
    elif dt is not None:
        n = max(1, math.ceil((t1 - t0) / dt - 1e-9))
    else:
        n = SEED_NODES - 1
    return np.linspace(t0, t1, n + 1)


def run_survey(
    params: Any,
    mission: Mission,
    objective: str,
    t: Any,
    soc_weight: float = DEFAULT_SOC_WEIGHT,
    max_wall_s: float = 290.0,
) -> tuple[Any, Any, Any, dict[str, Any]]:
    """Check, solve, audit: (plan, audit, sun table, summary)."""
    import numpy as np

    from sitl_aircraft.layout import STATE
    from sitl_aircraft.sun import SunTable

    from .audit import audit_plan
    from .mission import check_balances
    from .nlp import solve_survey

    if params.sensor.model == "none":
        raise SurveyError(f'aircraft {params.name} has no sensor (give it a [sensor] table with model = "linear")')
    sun = SunTable.compute(params.site, params.solar, t[0] - 120.0, t[-1] + 120.0)
    check_balances(params, mission, sun, float(t[0]), float(t[-1]))
    plan = solve_survey(params, mission, objective, t, sun, soc_weight=soc_weight, max_wall_s=max_wall_s)
    aud = audit_plan(plan, sun)
    c_kms = float(plan.col("C")[-1] / 1e3)
    seed_c, seed_soc = SEED_RESULTS[objective]
    s = {
        "aircraft": params.name,
        "objective": objective,
        "soc_weight": soc_weight if objective == "coverage+energy" else 0.0,
        "nodes": len(t),
        "dt_s": float(np.diff(t).max()),
        "C_kms": c_kms,
        "C_ms": float(plan.col("C")[-1]),
        "SOC_end": float(plan.soc[-1]),
        "SOC_end_determined": objective != "coverage",
        "z_max_m": float(plan.col("h").max()),
        "V_min_mps": float(plan.col("V").min()),
        "V_max_mps": float(plan.col("V").max()),
        "closure_m": aud.closure(),
        "audit_SOC_end": float(aud.soc[-1]),
        "audit_C_kms": aud.C / 1e3,
        "audit_z_max_m": float(aud.states[:, STATE.h].max()),
        "audit_V_min_mps": float(aud.states[:, STATE.V].min()),
        "audit_V_max_mps": float(aud.states[:, STATE.V].max()),
        "seed_C_kms": seed_c,
        "seed_SOC_end": seed_soc,
        "status": plan.status,
        "success": plan.success,
        "iterations": plan.iterations,
        "solve_s": plan.solve_s,
        "attempts": plan.extras["attempts"],
        "audit_s": aud.wall_s,
        "date": mission.date,
        "latitude_deg": params.site.latitude_deg,
        "longitude_deg": params.site.longitude_deg,
        "utc_offset_h": params.site.utc_offset_h,
    }
    return plan, aud, sun, s


def _run(args: argparse.Namespace) -> int:
    from .mission import mission_times

    params = load_params(args.aircraft)
    if args.site is not None:
        params = apply_overrides(params, parse_site(args.site))
    mission = Mission(date=args.date, return_to_origin=args.return_to_origin)
    t0, t1 = mission_times(params, mission)
    t = node_times(t0, t1, args.nodes, args.dt)
    if not args.json:
        print(
            f"Survey of {params.name}, {args.objective}, {len(t)} nodes ({(t[1] - t[0]):g} s), {mission.date} "
            f"{mission.start_local_h:02.0f}:00 to {mission.end_local_h:02.0f}:00 at UTC{params.site.utc_offset_h:+g} h",
            flush=True,
        )
    plan, aud, sun, s = run_survey(params, mission, args.objective, t, args.soc_weight, args.max_wall)
    if args.out is not None:
        from .figures import save_npz, survey_figures

        out = Path(args.out)
        stem = f"survey-{params.name}-{args.objective.replace('+', '-')}-{len(t)}n"
        try:
            s["figures"] = [str(f) for f in survey_figures(plan, aud, sun, out, stem)]
            s["npz"] = str(save_npz(plan, aud, out / f"{stem}.npz"))
        except OSError as exc:
            raise SurveyError(f"--out {args.out}: cannot write: {exc}") from None
    code = 0 if plan.success else 1
    if args.json:
        print(json.dumps(s, allow_nan=False, default=float))
        return code
    print(f"  status {s['status']} after {s['iterations']} iterations, {s['solve_s']:.1f} s")
    note = "" if s["SOC_end_determined"] else " (not determined by this objective: surplus may be burnt)"
    print(f"  coverage C = {s['C_kms']:.0f} km*s ({s['C_ms']:.4g} m*s); SOC at the end {s['SOC_end']:.3f}{note}")
    print(f"  the seed: C = {s['seed_C_kms']:.0f} km*s, SOC {s['seed_SOC_end']:.3f}")
    print(f"  altitude up to {s['z_max_m']:.0f} m, speed {s['V_min_mps']:.1f} to {s['V_max_mps']:.1f} m/s")
    print(
        f"  flown at 1 s: SOC at the end {s['audit_SOC_end']:.3f}, coverage {s['audit_C_kms']:.0f} km*s, "
        f"{s['closure_m']:.0f} m from the origin at the end"
    )
    for f in s.get("figures", []):
        print(f"  figure {f}")
    return code

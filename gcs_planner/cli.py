"""``gcs-planner``: the ground-station planner's command line.

Subcommands: ``trim`` (eq. 28), ``baseline`` (Sec. II.C/II.D).  Every subcommand prints a
human summary, or one JSON object with ``--json``; errors exit with status 2 and a message.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from typing import Any, Callable, Sequence

from sitl_aircraft.mission import SEASONS, season
from sitl_aircraft.params import ConfigError, load_params

__all__ = ["main"]


def _print_json(obj: Any) -> None:
    print(json.dumps(obj, allow_nan=False, default=float))


def _cmd_trim(args: argparse.Namespace) -> int:
    from sitl_aircraft.trim import TrimSolver

    p = load_params(args.aircraft)
    tr = TrimSolver(p).min_power_orbit(radius=args.radius)
    d = tr.as_dict()
    if args.json:
        _print_json({"aircraft": p.name, **d})
    else:
        print(f"Minimum-power orbit (eq. 28), aircraft {p.name}, R = {tr.radius:.0f} m, h = {tr.h:.0f} m")
        print(f"  V      {tr.V:10.4f} m/s")
        print(f"  thrust {tr.thrust:10.3f} N")
        print(f"  alpha  {tr.alpha:10.5f} rad ({math.degrees(tr.alpha):.3f} deg)")
        print(f"  bank   {tr.bank:10.5f} rad ({math.degrees(tr.bank):.3f} deg)")
        print(f"  power  {tr.power:10.1f} W")
        print(f"  Re {tr.reynolds:.4e}, rho {tr.rho:.5f} kg/m^3, CL {tr.CL:.4f}, CD {tr.CD:.5f}")
    return 0


def _cmd_baseline(args: argparse.Namespace) -> int:
    from .baselines import fly_baseline

    p = load_params(args.aircraft)
    res = fly_baseline(p, season(args.season), args.kind, hours=args.hours, climb_gamma=math.radians(args.climb_deg))
    s = res.summary()
    if args.json:
        _print_json({"aircraft": p.name, **s})
    else:
        print(f"Baseline {args.kind}, {args.season}, aircraft {p.name}, {args.hours:g} h from dawn")
        print(f"  battery at end  {s['E_end_MJ']:8.2f} MJ ({s['E_end_kWh']:.2f} kWh)")
        print(f"  battery max     {s['E_max_MJ']:8.2f} MJ")
        print(f"  total at end    {s['TE_end_MJ']:8.2f} MJ (battery + m g (h - h0))")
        print(f"  total max       {s['TE_max_MJ']:8.2f} MJ")
        print(f"  highest         {s['h_max_m']:8.0f} m")
        print(f"  solar in        {s['solar_in_MJ']:8.1f} MJ, curtailed {s['curtailed_MJ']:.1f} MJ")
        for k, v in s.items():
            if k.startswith("t_stage"):
                print(f"  {k[2:-2]} from   {v:8.2f} h after dawn")
        print(f"  computed in {s['wall_s']:.2f} s")
    return 0


def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="gcs-planner", description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="command", required=True)

    def add(name: str, fn: Callable[[argparse.Namespace], int], help_: str) -> argparse.ArgumentParser:
        sp = sub.add_parser(name, help=help_, description=help_)
        sp.set_defaults(func=fn)
        return sp

    sp = add("trim", _cmd_trim, "Minimum-power circular orbit at h_min (paper eq. 28)")
    sp.add_argument("--aircraft", default="martin2018", help="preset (martin2018, table1) or TOML file")
    sp.add_argument("--radius", type=float, default=None, help="orbit radius, m (default: station radius)")
    sp.add_argument("--json", action="store_true", help="print one JSON object")

    from .baselines import DEFAULT_CLIMB_DEG, KINDS

    sp = add("baseline", _cmd_baseline, "Fly a reference trajectory of the paper with the model alone")
    sp.add_argument("--season", choices=list(SEASONS), default="winter")
    sp.add_argument("--kind", choices=list(KINDS), default="orbit")
    sp.add_argument("--aircraft", default="martin2018", help="preset (martin2018, table1) or TOML file")
    sp.add_argument("--hours", type=float, default=24.0, help="duration from dawn, h")
    sp.add_argument("--climb-deg", type=float, default=DEFAULT_CLIMB_DEG, help="state machine climb angle, deg")
    sp.add_argument("--json", action="store_true", help="print one JSON object")
    return ap


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``gcs-planner``."""
    args = _parser().parse_args(argv)
    try:
        return int(args.func(args))
    except ConfigError as exc:
        print(f"gcs-planner: configuration error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("gcs-planner: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())

"""``gcs-planner wind``: the wind profile a run at a site and date would fly.

    gcs-planner wind --site LAT,LON --date YYYY-MM-DD [--percentile P] [--wind FIELD] [--json]

The built-in radiosonde climatology (``climatology[:P]``, :func:`sitl_aircraft.wind.climatology_profile`)
at the site's latitude and the date, or any other wind field (``--wind``), at the six
altitudes of the climatology and at local noon of that date: speed (m/s) and the direction
the wind blows from (deg, clockwise from north), as MAVLink ``WIND`` reports them.
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
from typing import Callable

import numpy as np

from gcs_planner.cli_args import bounded
from sitl_aircraft.mission import parse_date, parse_site
from sitl_aircraft.params import apply_overrides, load_params
from sitl_aircraft.wind import climatology_profile, parse_wind, speed_from

__all__ = ["add_cli"]


def _cmd_wind(args: argparse.Namespace) -> int:
    params = load_params(args.aircraft)
    if args.site is not None:
        params = apply_overrides(params, parse_site(args.site))
    site = params.site
    day = parse_date(args.date) if args.date else dt.date(2026, 1, 1)
    noon = (
        dt.datetime(day.year, day.month, day.day, 12, tzinfo=dt.timezone.utc).timestamp() - site.utc_offset_h * 3600.0
    )
    alts, _, _, note = climatology_profile(site.latitude_deg, day.timetuple().tm_yday, args.percentile)
    field = args.wind or f"climatology:{args.percentile:g}"
    if args.wind is not None and not args.wind.strip().lower().startswith("climatology"):
        note = ""  # only the climatology has stations
    wind = parse_wind(field, site=site, t_start=noon, t_end=noon)
    north, east = wind.at(alts, np.full(alts.shape, noon))
    speed, from_deg = speed_from(north, east)
    out = {
        "site": [site.latitude_deg, site.longitude_deg],
        "date": day.isoformat(),
        "wind": wind.describe(),
        "altitude_m": [float(a) for a in alts],
        "speed_mps": [round(float(s), 2) for s in speed],
        "from_deg": [round(float(f), 1) for f in from_deg],
        "note": note or None,
    }
    if args.json:
        print(json.dumps(out))
        return 0
    print(
        f"Wind {out['wind']} at {site.latitude_deg:g}, {site.longitude_deg:g} on {day.isoformat()} (local noon)"
        + (f"; {note}" if note else "")
    )
    for a, s, f in zip(out["altitude_m"], out["speed_mps"], out["from_deg"]):
        print(f"  {a:8.0f} m  {s:6.2f} m/s  from {f:5.1f} deg")
    return 0


def add_cli(add: Callable[[str, Callable[[argparse.Namespace], int], str], argparse.ArgumentParser]) -> None:
    """Register ``wind``; it raises ConfigError on bad input."""
    sp = add("wind", _cmd_wind, "The wind profile a run would fly at a site and date (the built-in climatology)")
    sp.add_argument(
        "--site", default=None, metavar="LAT,LON[,UTC_OFFSET_H]", help="station site (default: the aircraft's)"
    )
    sp.add_argument("--date", default=None, metavar="YYYY-MM-DD", help="the date (default 2026-01-01)")
    sp.add_argument(
        "--percentile",
        type=bounded(25.0, 99.0, "--percentile"),
        default=50.0,
        metavar="P",
        help="speed percentile of the climatology, 25-99 (default 50)",
    )
    sp.add_argument("--wind", default=None, metavar="FIELD", help="another wind field: SPEED@FROM_DEG or FILE.csv")
    sp.add_argument("--aircraft", default="martin2018", help="aircraft preset or TOML (its site by default)")
    sp.add_argument("--json", action="store_true", help="print one JSON object")

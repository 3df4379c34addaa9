"""``gcs-planner forecast``: will the aircraft make it through the night, with what margin?

    gcs-planner forecast (--from LOG.mcap [--at HOURS] | --connect URL | --state FILE.json
                          | [--season S | --date D | --start ISO] [--site LAT,LON])
                         [--planner state-machine|orbit|nmpc] [--hours H] [--set KEY=VALUE[,KEY=VALUE] ...]
                         [--reserve-soc F] [--aircraft A] [--radius M] [--out DIR] [--json]

The start state comes from a recording (its state ``--at`` hours after its first, with the
recorded aircraft and station), a live vehicle (its latest HALE_STATE), a JSON state file,
or, with none of these, the aircraft's dawn state (Table 10) at a season, date or start.
Each ``--set`` is one what-if variant (several values of one variant joined by commas); the
answer of the first variant is the top level of ``--json``, every variant is in ``variants``.
"""

from __future__ import annotations

import argparse
import json
import math
import re
from pathlib import Path
from typing import Any, Callable

import numpy as np

from gcs_planner.cli_args import bounded
from sitl_aircraft.layout import STATE
from sitl_aircraft.mission import SEASONS, Station, parse_site, start_utc
from sitl_aircraft.params import AircraftParams, ConfigError, apply_overrides, load_params, parse_override

from .model import MAX_FORECAST_H, PLANNERS, ForecastError, forecast

__all__ = ["add_cli", "ForecastStart", "start_from_recording", "start_from_file", "parse_variant"]

#: ``,`` that starts the next ``KEY=`` of a variant (a list value keeps its commas).
_NEXT_KEY = re.compile(r",\s*(?=[A-Za-z_][\w.]*\s*=)")


class ForecastStart:
    """Where a forecast starts: UNIX ``t``, the state (7,), the aircraft and the station."""

    def __init__(self, t: float, state: np.ndarray | None, params: AircraftParams, station: Station, source: str) -> None:
        """``state`` None: the dawn state (Table 10) of whichever aircraft variant is flown."""
        self.t, self.params, self.station, self.source = float(t), params, station, source
        self.state = None if state is None else np.asarray(state, dtype=float)

    def state_for(self, params: AircraftParams) -> np.ndarray:
        """The start state flown with the aircraft variant ``params``: the dawn state of that
        aircraft, or the given state with its battery clipped to that battery's capacity."""
        from sitl_aircraft.trim import initial_state

        if self.state is None:
            return initial_state(params)
        x = self.state.copy()
        x[STATE.E] = min(x[STATE.E], params.battery.capacity)
        return x


def parse_variant(text: str) -> dict[str, Any]:
    """One ``--set`` argument (``KEY=VALUE[,KEY=VALUE...]``) as its overrides."""
    out: dict[str, Any] = {}
    for part in _NEXT_KEY.split(text):
        key, value = parse_override(part)
        out[key] = value
    return out


def start_from_recording(path: Path, at_h: float | None) -> ForecastStart:
    """The recorded state ``at_h`` hours after the recording's first state (the last one if
    None), with the recording's vehicle aircraft and station."""
    from gcs_planner.log.flight import load_flight

    fl = load_flight(path)
    if fl.recorded is None:
        raise ForecastError(f"{path}: no /config record (an older recording): its aircraft is unknown")
    t = fl.t
    if t.size == 0:
        raise ForecastError(f"{path}: no vehicle states recorded")
    if at_h is None:
        k = t.size - 1
    else:
        if not (math.isfinite(at_h) and 0.0 <= at_h <= (t[-1] - t[0]) / 3600.0 + 1e-9):
            raise ForecastError(f"--at {at_h!r} h is outside the recording (0 to {(t[-1] - t[0]) / 3600.0:.3f} h)")
        k = min(int(np.searchsorted(t, t[0] + at_h * 3600.0 - 1e-6)), t.size - 1)
    x = np.array([fl.states[name][k] for name in STATE], dtype=float)
    v = fl.vehicle
    station = Station(v.station_radius, v.station_radius_hard)
    return ForecastStart(float(t[k]), x, fl.recorded.vehicle_params, station, f"{path} at {(t[k] - t[0]) / 3600.0:.3f} h")


def start_from_file(path: Path, params: AircraftParams, station: Station) -> ForecastStart:
    """A JSON state file: ``{"t_utc": ISO 8601 | "t": UNIX s, "x": .., "y": .., "h": .., "V": ..,
    "gamma": .., "psi": .., "E": ..}`` (SI; x, y and psi may be left out: 0)."""
    try:
        data = json.loads(Path(path).read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ForecastError(f"{path}: cannot read the state file: {exc}") from None
    if not isinstance(data, dict):
        raise ForecastError(f"{path}: the state file must hold one JSON object")
    unknown = sorted(set(data) - set(STATE) - {"t", "t_utc"})
    if unknown:
        raise ForecastError(f"{path}: unknown key {unknown[0]!r}; keys: t_utc or t, {', '.join(STATE)}")
    if ("t" in data) == ("t_utc" in data):
        raise ForecastError(f"{path}: give the time as t_utc (ISO 8601) or t (UNIX s), once")
    t = start_utc(params, start=data["t"] if "t" in data else str(data["t_utc"]))
    x = []
    for name in STATE:
        v = data.get(name, 0.0 if name in ("x", "y", "psi") else None)
        if v is None:
            raise ForecastError(f"{path}: missing {name!r} (SI units)")
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise ForecastError(f"{path}: {name} must be a finite number, got {v!r}")
        x.append(float(v))
    cap = params.battery.capacity
    if not (0.0 <= x[STATE.E] <= cap * 1.0001):
        raise ForecastError(f"{path}: battery energy E = {x[STATE.E]:g} J is outside [0, {cap:.6g}] J of aircraft {params.name}")
    return ForecastStart(t, np.array(x), params, station, str(path))


def _start_from_link(url: str, params: AircraftParams, station: Station, timeout_s: float) -> ForecastStart:
    from gcs_planner.link import LinkTimeout, VehicleLink

    link = VehicleLink(url)
    try:
        st = link.wait_state(timeout_s=timeout_s)
    except LinkTimeout as exc:
        raise ForecastError(f"no vehicle state at {url}: {exc}") from None
    finally:
        link.close()
    return ForecastStart(st.t, np.array(st.model_state, dtype=float), params, station, url)


def _resolve_start(args: argparse.Namespace) -> ForecastStart:
    from gcs_planner.planning_config import StationOverride

    if args.log is not None:
        if args.aircraft is not None or args.site is not None or args.radius is not None:
            raise ConfigError("--from uses the recording's aircraft, site and station; change them with --set")
        return start_from_recording(args.log, args.at)
    if args.at is not None:
        raise ConfigError("--at needs --from LOG.mcap")
    params = load_params(args.aircraft or "martin2018")
    if args.site is not None:
        params = apply_overrides(params, parse_site(args.site))
    station = StationOverride(radius=args.radius or 0.0).resolve(params)
    if args.connect is not None:
        return _start_from_link(args.connect, params, station, args.timeout)
    if args.state is not None:
        return start_from_file(args.state, params, station)
    t = start_utc(params, season=args.season, date=args.date, start=args.start)
    return ForecastStart(t, None, params, station, "the dawn state")


def _cmd_forecast(args: argparse.Namespace) -> int:
    from .figure import forecast_figure

    start = _resolve_start(args)
    variants = [{}] + [parse_variant(v) for v in args.set]  # the nominal case first, always
    results = []
    for over in variants:
        station_over = {k: over[k] for k in over if k.startswith("station.")}
        aircraft_over = {k: v for k, v in over.items() if k not in station_over}
        p = apply_overrides(start.params, aircraft_over)
        station = start.station
        if station_over:
            bad = set(station_over) - {"station.radius", "station.radius_hard"}
            if bad:
                raise ConfigError(f"unknown mission value {sorted(bad)[0]!r}; mission values: station.radius, station.radius_hard")
            station = Station(float(station_over.get("station.radius", station.radius)),
                              float(station_over.get("station.radius_hard", max(station.radius_hard, station_over.get("station.radius", 0.0)))))
        f = forecast(p, station, start.t, start.state_for(p), planner=args.planner, hours=args.hours, reserve_soc=args.reserve_soc)
        f.overrides = over
        f.label = ", ".join(f"{k}={v}" for k, v in over.items()) or "as configured"
        results.append(f)
    summaries = [f.summary() for f in results]
    figure = None
    if args.out is not None:
        name = f"forecast-{summaries[0]['t_start_utc'].replace(':', '')}-{args.planner}.png"
        figure = forecast_figure(results, Path(args.out) / name, f"Forecast, {args.planner}, from {start.source}")
    if args.json:
        out = {**summaries[0], "source": start.source, "figure": str(figure) if figure else None, "variants": summaries}
        print(json.dumps(out, allow_nan=False))
        return 0
    print(f"Forecast from {start.source} ({summaries[0]['t_start_utc']}), {args.planner}, {args.hours:g} h, "
          f"reserve {100 * args.reserve_soc:g} % of capacity")
    for s in summaries:
        print(f"  {s['label']}:")
        verdict = "survives" if s["survives"] else "DOES NOT SURVIVE"
        print(f"    {verdict}: lowest battery {s['E_min_MJ']:.2f} MJ at {s['t_min_utc']}, margin {s['margin_MJ']:+.2f} MJ")
        print(f"    battery at the end {s['E_end_MJ']:.2f} MJ ({s['t_end_utc']}), at sunset "
              + (f"{s['E_sunset_MJ']:.2f} MJ ({s['t_sunset_utc']})" if s["E_sunset_MJ"] is not None else "-")
              + f", full {s['t_full_utc'] or 'never'}")
        print(f"    computed in {s['wall_s']:.2f} s")
    if figure is not None:
        print(f"  figure {figure}")
    return 0


def add_cli(add: Callable[[str, Callable[[argparse.Namespace], int], str], argparse.ArgumentParser]) -> None:
    """Register ``forecast``; it raises ConfigError / ForecastError on bad input."""
    sp = add("forecast", _cmd_forecast, "Forecast the battery through the coming night from a state, with what-ifs")
    src = sp.add_mutually_exclusive_group()
    src.add_argument("--from", dest="log", type=Path, default=None, metavar="LOG.mcap", help="start from a recorded state")
    src.add_argument("--connect", default=None, metavar="URL", help="start from a live vehicle's latest state (pymavlink URL, e.g. udpin:127.0.0.1:14550)")
    src.add_argument("--state", type=Path, default=None, metavar="FILE.json", help="start from a state file (t_utc, x, y, h, V, gamma, psi, E in SI)")
    src.add_argument("--season", choices=list(SEASONS), default=None, help="start at this season's published dawn in the dawn state (the default: winter)")
    src.add_argument("--date", default=None, metavar="YYYY-MM-DD", help="start at this date's dawn (geometric sunrise at the site) in the dawn state")
    src.add_argument("--start", default=None, metavar="ISO8601", help="start at this exact time in the dawn state")
    sp.add_argument("--at", type=bounded(0.0, 1e4, "--at"), default=None, metavar="HOURS", help="with --from: the state this long after the recording's first (default: its last)")
    sp.add_argument("--planner", choices=list(PLANNERS), default="state-machine", help="strategy flown (default state-machine; nmpc takes minutes)")
    sp.add_argument("--hours", type=bounded(1e-3, MAX_FORECAST_H, "--hours"), default=24.0, help="forecast length, h (default 24)")
    sp.add_argument("--set", action="append", default=[], metavar="KEY=VALUE[,KEY=VALUE]",
                    help="a what-if variant: aircraft values by dotted name (battery.specific_energy_Wh_per_kg=250, "
                         "propulsion.payload_power=400, panel.efficiency_scale=0.9, solar.irradiance_scale=0.8) or "
                         "station.radius; repeat for several variants on one figure")
    sp.add_argument("--reserve-soc", type=bounded(0.0, 0.99, "--reserve-soc"), default=0.0, metavar="F",
                    help="reserve as a fraction of capacity; survives = never below it (default 0)")
    sp.add_argument("--aircraft", default=None, help="aircraft preset or TOML file (default martin2018; --from uses the recording's)")
    sp.add_argument("--site", default=None, metavar="LAT,LON[,UTC_OFFSET_H]", help="station site (default: the aircraft's)")
    sp.add_argument("--radius", type=bounded(10.0, 1e6, "--radius"), default=None, metavar="M", help="station radius, m (default: the aircraft's)")
    sp.add_argument("--timeout", type=bounded(0.1, 600.0, "--timeout"), default=10.0, help="with --connect: seconds to wait for a state (default 10)")
    sp.add_argument("--out", type=Path, default=None, metavar="DIR", help="write the figure (PNG) here")
    sp.add_argument("--json", action="store_true", help="print one JSON object")

"""``gcs-planner forecast``: will the aircraft make it through the night, with what margin?

    gcs-planner forecast (--from LOG.mcap [--at HOURS] | --connect URL | --state FILE.json
                          | [--season S | --date D | --start ISO] [--site LAT,LON])
                         [--planner nmpc|state-machine|orbit|nmpc-loop] [--hours H] [--set KEY=VALUE[,KEY=VALUE] ...]
                         [--reserve-soc F] [--aircraft A] [--radius M] [--wind FIELD] [--out DIR] [--json]

The start state comes from a recording (its state ``--at`` hours after its first, with the
recorded aircraft and station), a live vehicle (its latest HALE_STATE), a JSON state file,
or, with none of these, the aircraft's dawn state (Table 10) at a season, date or start.
The planner flown is the one that flies the aircraft (the recording's, else the NMPC, as its
day model: :mod:`gcs_planner.forecast.nmpc_day`); the forecast runs through the coming night
to the morning's lowest battery (:func:`gcs_planner.forecast.model.night_window`).
The wind flown (``--wind``: calm, ``SPEED@FROM_DEG``, ``climatology[:P]`` or a ``FILE.csv``, as
``rehearse --wind``) is a recording's own by default (its vehicle's ``[disturbances] wind`` in
``/config``), else calm; the answer says whether the station can be held in it and from when
it cannot (:mod:`sitl_aircraft.station_hold`), apart from whether the battery lasts.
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
from sitl_aircraft.trim import TrimSolver

from .model import MAX_FORECAST_H, PLANNERS, ForecastError, LoopFlyer, forecast, planner_of_run

__all__ = ["add_cli", "ForecastStart", "start_from_recording", "start_from_file", "parse_variant"]

#: ``,`` that starts the next ``KEY=`` of a variant (a list value keeps its commas).
_NEXT_KEY = re.compile(r",\s*(?=[A-Za-z_][\w.]*\s*=)")


class ForecastStart:
    """Where a forecast starts: UNIX ``t``, the state (7,), the aircraft and the station."""

    def __init__(
        self,
        t: float,
        state: np.ndarray | None,
        params: AircraftParams,
        station: Station,
        source: str,
        planner: str | None = None,
        wind: str | None = None,
    ) -> None:
        """``state`` None: the dawn state (Table 10) of whichever aircraft variant is flown;
        ``planner`` the planner that flies the aircraft (a recording's), None: the NMPC;
        ``wind`` the wind the aircraft flies in (a recording's, :func:`sitl_aircraft.wind.parse_wind`'s text), None:
        calm."""
        self.t, self.params, self.station, self.source = float(t), params, station, source
        self.planner = planner
        self.wind = wind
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


def start_from_recording(
    path: Path, at_h: float | None, aircraft: str | None = None, radius: float | None = None
) -> ForecastStart:
    """The recorded state ``at_h`` hours after the recording's first state (the last one if
    None), with the recording's vehicle aircraft and station.

    An autopilot's log (tlog, DataFlash, ULog) is imported first
    (:func:`gcs_planner.log.importer.as_recording`); it has no aircraft, so ``aircraft`` (a
    preset or TOML file) is its model, with the site at the log's home and the station radius
    ``radius`` [m] or the aircraft's (:func:`~gcs_planner.log.importer.aircraft_for_import`).
    ``aircraft`` and ``radius`` are refused for a recording of this project (it has its own).

    The same state as :func:`gcs_planner.log.flight.load_flight` gives (the states sorted by
    vehicle time, the first at or after first + ``at_h`` h less 1 us), read through the MCAP
    index: the ``/config`` chunk, the state topic's log times from the message indexes, and
    only the chunks around the first, the last and the asked state.  A file without an index
    (truncated, or still being written) is read whole, with a line on stderr when it is large.
    """
    import bisect
    import sys
    import warnings

    from gcs_planner.log import topics as tp
    from gcs_planner.log.reader import MCAP_MAGIC, RecordingError, open_recording
    from gcs_planner.log.run_config import AssumedConfigWarning, RunConfigError, vehicle_params_of

    tol_s = 1e-5  # payload t vs log time [s]: the recorder writes round(t * 1e9) ns
    win_ns = 1_000_000  # half-width of the span of log time read about a state [ns]

    class Unindexed(Exception):
        """The index cannot place the states: read all of them."""

    def decoded(msgs: Any, strict: bool) -> list[tuple[float, np.ndarray]]:
        """(t [s], x (7,) SI) of the states among ``msgs`` that load_flight decodes, file order;
        ``strict``: raise Unindexed on a state the index cannot place."""
        out = []
        for msg in msgs:
            try:
                data = json.loads(msg.data)
            except ValueError:
                continue
            if not isinstance(data, dict):
                continue
            data.setdefault("t", msg.log_time_ns * 1e-9)
            try:
                st = tp.from_dict(tp.VehicleState, data)
                t_s = float(st.t)
                x = np.array([np.nan if getattr(st, n) is None else getattr(st, n) for n in STATE], dtype=float)
            except (TypeError, ValueError):  # a field missing, or not a number
                continue
            if not math.isfinite(t_s):
                continue
            if strict and abs(t_s - msg.log_time_ns * 1e-9) > tol_s:
                raise Unindexed
            out.append((t_s, x))
        return out

    if not Path(path).is_file():
        raise ForecastError(f"recording {path} {'is not a file' if Path(path).exists() else 'does not exist'}")
    from gcs_planner.log.importer import aircraft_for_import, as_recording, is_import

    given, path = Path(path), as_recording(path, ForecastError)  # an autopilot log: its MCAP
    noted = []

    def note_slow(size: int) -> None:
        """One line on stderr before a large file is read whole."""
        if size > 16 * 2**20 and not noted:
            noted.append(True)
            print(
                f"forecast: {path} has no index (truncated, or still being written): reading all "
                f"{size / 2**20:.0f} MB of it",
                file=sys.stderr,
                flush=True,
            )

    try:
        with open(path, "rb") as f:  # no MCAP magic at the end: no summary, opening it reads it whole
            size = f.seek(0, 2)
            f.seek(max(0, size - len(MCAP_MAGIC)))
            if f.read() != MCAP_MAGIC:
                note_slow(size)
    except OSError:
        pass  # open_recording says what is wrong with it
    try:
        reader = open_recording(path)
        config = None
        for msg in reader.iter_messages([tp.CONFIG_TOPIC]):
            try:
                data = json.loads(msg.data)
            except ValueError:
                continue
            if isinstance(data, dict):
                config = data  # the run's configuration: the first one
                break
        times = reader.message_times(tp.STATE_TOPIC)  # sorted log times [ns], None: no index

        def window(lo_ns: int, hi_ns: int) -> list[tuple[float, np.ndarray]]:
            return decoded(reader.iter_messages([tp.STATE_TOPIC], start_ns=lo_ns, end_ns=hi_ns), True)

        def first_from(t_s: float | None) -> tuple[float, np.ndarray] | None:
            """The first state (by t, then file order) with t >= t_s (any if None)."""
            assert times
            j = 0 if t_s is None else bisect.bisect_left(times, int((t_s - tol_s) * 1e9) - win_ns)
            if j == len(times):
                return None
            lo = times[j]  # every state logged before lo has t < t_s
            hi = lo + 2 * win_ns
            while True:
                got = [s for s in window(lo, hi) if t_s is None or s[0] >= t_s]
                best = min(got, key=lambda s: s[0]) if got else None  # min keeps the first of equals
                if best is not None and best[0] <= hi * 1e-9 - tol_s or hi >= times[-1]:
                    return best  # no state logged after hi comes before it
                k = bisect.bisect_right(times, hi)
                hi = times[min(k + 8, len(times) - 1)] + win_ns

        def last() -> tuple[float, np.ndarray] | None:
            """The last state (by t, then file order)."""
            assert times
            hi = times[-1]
            lo = hi - 2 * win_ns
            while True:
                best = None
                for s in window(lo, hi):
                    if best is None or s[0] >= best[0]:  # the last of equals, as a stable sort has it
                        best = s
                if best is not None and best[0] >= lo * 1e-9 + tol_s or lo <= times[0]:
                    return best  # no state logged before lo comes after it
                k = bisect.bisect_left(times, lo)
                lo = times[max(k - 9, 0)] - win_ns

        try:
            if not times:
                raise Unindexed  # no index (None), or no states in it: the scan says which
            first, final = first_from(None), last()
            if first is None or final is None:
                raise Unindexed
            t0, t_last = first[0], final[0]
            if at_h is not None and not (math.isfinite(at_h) and 0.0 <= at_h <= (t_last - t0) / 3600.0 + 1e-9):
                raise ForecastError(f"--at {at_h!r} h is outside the recording (0 to {(t_last - t0) / 3600.0:.3f} h)")
            pick = final if at_h is None else first_from(t0 + at_h * 3600.0 - 1e-6) or final
        except Unindexed:
            if times is None:
                note_slow(reader.size_bytes)
            states = decoded(reader.iter_messages([tp.STATE_TOPIC]), False)
            if not states:
                raise ForecastError(f"{path}: no vehicle states recorded") from None
            t = np.array([s[0] for s in states])
            order = np.argsort(t, kind="stable")
            t = t[order]
            t0 = float(t[0])
            if at_h is None:
                k = t.size - 1
            else:
                if not (math.isfinite(at_h) and 0.0 <= at_h <= (t[-1] - t[0]) / 3600.0 + 1e-9):
                    raise ForecastError(
                        f"--at {at_h!r} h is outside the recording (0 to {(t[-1] - t[0]) / 3600.0:.3f} h)"
                    ) from None
                k = min(int(np.searchsorted(t, t[0] + at_h * 3600.0 - 1e-6)), t.size - 1)
            pick = states[int(order[k])]
    except RecordingError as exc:
        raise ForecastError(f"cannot read {path}: {exc}") from None
    if is_import(config):
        assert config is not None
        if aircraft is None:
            raise ForecastError(
                f"{given}: an autopilot's log names no aircraft for the forecast's model: give "
                "--aircraft NAME|FILE (its site is moved to the log's home)"
            )
        params, station = aircraft_for_import(config, aircraft, radius, str(given))
        t_k, x = pick
        note = ""
        if not math.isfinite(x[STATE.E]):  # no capacity parameter in the log: the aircraft's pack
            from gcs_planner.log.importer import energy_from_battery

            got = energy_from_battery(open_recording(path), t_k, params.battery.capacity)
            if got is not None:
                x[STATE.E], note = got[0], f"; {got[1]}"
        missing = [n for n, v in zip(STATE, x) if not math.isfinite(v)]
        if missing:
            why = {
                "E": "the log has no battery energy (no pack capacity parameter, no voltage and consumed charge)",
                "gamma": "the flight-path angle is undefined at rest",
                "V": "no airspeed in the log",
            }
            raise ForecastError(
                f"{given} at {(t_k - t0) / 3600.0:.3f} h: no {', '.join(missing)} in the state: "
                + "; ".join(why.get(n, "absent in the log") for n in missing)
            )
        return ForecastStart(
            t_k, x, params, station, f"{given} at {(t_k - t0) / 3600.0:.3f} h (aircraft {params.name}{note})"
        )
    if aircraft is not None or radius is not None:
        raise ConfigError(
            "--from uses the recording's aircraft, site and station; change them with --set "
            "(--aircraft and --radius are for an autopilot's log)"
        )
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", AssumedConfigWarning)  # no full /config: refused below
        try:
            _, _, rc = vehicle_params_of(config, str(path))
        except RunConfigError as exc:
            raise ForecastError(str(exc)) from None
    if rc is None:
        raise ForecastError(f"{path}: no /config record (an older recording): its aircraft is unknown")
    t_k, x = pick
    vc = rc.vehicle_config
    # the truth's wind field as recorded (a rehearsal's vehicle), else the one the ground station knew (fly --wind)
    wind = str(vc.disturbances.wind) if vc is not None else (rc.rehearsal or {}).get("wind")
    return ForecastStart(
        t_k,
        x,
        rc.vehicle_params,
        Station(*rc.station_radii()),
        f"{path} at {(t_k - t0) / 3600.0:.3f} h",
        planner=str(config.get("planner") or "") or None,
        wind=wind,
    )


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
    for name, v, lo, hi, unit in state_ranges(params, station, x):
        if not (lo <= v <= hi):
            raise ForecastError(
                f"{path}: {name} = {v:g} {unit} is outside [{lo:.6g}, {hi:.6g}] {unit} of aircraft {params.name}"
            )
    return ForecastStart(t, np.array(x), params, station, str(path))


def state_ranges(
    params: AircraftParams, station: Station, x: list[float]
) -> list[tuple[str, float, float, float, str]]:
    """(field, value, lo, hi, unit) of the state ``x`` a forecast starts from: the envelope the
    ground station accepts telemetry in (docs/design.md, "Errors": altitude 0 .. h_max + 2 km
    (below h_min: an empty battery glides), airspeed 1-150 m/s, |gamma| <= gamma_max + 30 deg,
    |x|, |y| <= 10 hard station radii, |psi| <= 4 pi), the battery in [0, capacity]."""
    from gcs_planner.link import StateEnvelope

    env = StateEnvelope.of(params, station.radius_hard)
    return [
        ("h", x[STATE.h], 0.0, env.h_hi, "m"),
        ("V", x[STATE.V], env.v_min, env.v_max, "m/s"),
        ("gamma", x[STATE.gamma], -env.gamma_max, env.gamma_max, "rad"),
        ("x", x[STATE.x], -env.r_max, env.r_max, "m"),
        ("y", x[STATE.y], -env.r_max, env.r_max, "m"),
        ("psi", x[STATE.psi], -4 * math.pi, 4 * math.pi, "rad"),
        ("E", x[STATE.E], 0.0, params.battery.capacity * 1.0001, "J"),
    ]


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
        if args.site is not None:
            raise ConfigError(
                "--from uses the recording's site (an autopilot's log: its home); change the rest with --set"
            )
        return start_from_recording(args.log, args.at, args.aircraft, args.radius)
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
    if args.planner is None:
        args.planner = planner_of_run(start.planner)
    variants = [{}] + [parse_variant(v) for v in args.set]  # the nominal case first, always
    wind_text = args.wind if args.wind is not None else start.wind
    cases = []
    for over in variants:
        station_over = {k: over[k] for k in over if k.startswith("station.")}
        aircraft_over = {k: v for k, v in over.items() if k not in station_over}
        p = apply_overrides(start.params, aircraft_over)
        station = start.station
        if station_over:
            bad = set(station_over) - {"station.radius", "station.radius_hard"}
            if bad:
                raise ConfigError(
                    f"unknown mission value {sorted(bad)[0]!r}; mission values: station.radius, station.radius_hard"
                )
            station = Station(
                float(station_over.get("station.radius", station.radius)),
                float(
                    station_over.get(
                        "station.radius_hard", max(station.radius_hard, station_over.get("station.radius", 0.0))
                    )
                ),
            )
        # too tight a circle is one line naming the smallest radius now, before any variant is flown
        TrimSolver(p).station_orbit(station.radius)
        cases.append((over, p, station))
    results = []
    for over, p, station in cases:
        wind = _wind_field(wind_text, p, start.t, args.hours)
        f = forecast(
            p,
            station,
            start.t,
            start.state_for(p),
            planner=args.planner,
            hours=args.hours,
            reserve_soc=args.reserve_soc,
            fly_loop=args.fly_loop,
            wind=wind,
        )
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
    span = f"through the night to {summaries[0]['t_night_end_utc'] or summaries[0]['t_end_utc']}" + (
        f", at least {args.hours:g} h" if args.hours else ""
    )
    print(
        f"Forecast from {start.source} ({summaries[0]['t_start_utc']}), {args.planner}, {span}, "
        f"reserve {100 * args.reserve_soc:g} % of capacity"
    )
    for s in summaries:
        print(f"  {s['label']}:")
        verdict = "survives" if s["survives"] else "DOES NOT SURVIVE"
        if s["t_empty_utc"] is not None:
            low = (
                f"the battery runs empty at {s['t_empty_utc']}, {s['reserve_MJ'] - s['margin_MJ']:.2f} MJ "
                f"missing at {s['t_min_utc']}"
            )
        else:
            low = f"lowest battery {s['E_min_MJ']:.2f} MJ at {s['t_min_utc']}"
        print(f"    {verdict}: {low}, margin {s['margin_MJ']:+.2f} MJ")
        print(
            f"    battery at the end {s['E_end_MJ']:.2f} MJ ({s['t_end_utc']}), at sunset "
            + (f"{s['E_sunset_MJ']:.2f} MJ ({s['t_sunset_utc']})" if s["E_sunset_MJ"] is not None else "-")
            + f", full {s['t_full_utc'] or 'never'}"
        )
        if not s["station_held"]:
            print(
                f"    STATION LOST to the wind ({s['wind']}) from {s['t_station_lost_utc']}: {s['station_lost_reason']}"
            )
        elif s["wind"] != "calm":
            print(
                f"    station held in the wind ({s['wind']})"
                + (
                    f" at some allowed altitude, not at all the altitudes "
                    f"flown here: they drift up to {s['drift_max_m'] / 1e3:.1f} km"
                    if s["drift_max_m"] > 0.0
                    else ""
                )
            )
        print(f"    computed in {s['wall_s']:.2f} s")
    if figure is not None:
        print(f"  figure {figure}")
    return 0


def _wind_field(text: str | None, params: AircraftParams, t0: float, hours: float) -> Any:
    """The wind field ``text`` gives at the aircraft's site over the forecast's span (None: calm)."""
    from sitl_aircraft.wind import parse_wind

    if text is None:
        return None
    # the forecast flies ``hours`` or through the coming night, whichever is longer: at most about 42 h
    return parse_wind(text, site=params.site, t_start=t0, t_end=t0 + (max(hours, 0.0) + 48.0) * 3600.0)


def add_cli(
    add: Callable[[str, Callable[[argparse.Namespace], int], str], argparse.ArgumentParser], *, fly_loop: LoopFlyer
) -> None:
    """Register ``forecast``; it raises ConfigError / ForecastError on bad input.  ``fly_loop``
    flies ``--planner nmpc-loop`` (the NMPC in its loop)."""
    sp = add("forecast", _cmd_forecast, "Forecast the battery through the coming night from a state, with what-ifs")
    sp.set_defaults(fly_loop=fly_loop)
    src = sp.add_mutually_exclusive_group()
    src.add_argument(
        "--from",
        dest="log",
        type=Path,
        default=None,
        metavar="LOG.mcap",
        help="start from a recorded state (also an autopilot's tlog, DataFlash .BIN/.log or PX4 .ulg, with --aircraft)",
    )
    src.add_argument(
        "--connect",
        default=None,
        metavar="URL",
        help="start from a live vehicle's latest state (pymavlink URL, e.g. udpin:127.0.0.1:14550)",
    )
    src.add_argument(
        "--state",
        type=Path,
        default=None,
        metavar="FILE.json",
        help="start from a state file (t_utc, x, y, h, V, gamma, psi, E in SI)",
    )
    src.add_argument(
        "--season",
        choices=list(SEASONS),
        default=None,
        help="start at this season's published dawn in the dawn state (the default: winter)",
    )
    src.add_argument(
        "--date",
        default=None,
        metavar="YYYY-MM-DD",
        help="start at this date's dawn (geometric sunrise at the site) in the dawn state",
    )
    src.add_argument("--start", default=None, metavar="ISO8601", help="start at this exact time in the dawn state")
    sp.add_argument(
        "--at",
        type=bounded(0.0, 1e4, "--at"),
        default=None,
        metavar="HOURS",
        help="with --from: the state this long after the recording's first (default: its last)",
    )
    sp.add_argument(
        "--planner",
        choices=list(PLANNERS),
        default=None,
        help="strategy flown (default: the planner that flies it: a recording's, else the NMPC, as its day model "
        "in under a second; nmpc-loop flies the NMPC itself, minutes)",
    )
    sp.add_argument(
        "--hours",
        type=bounded(0.0, MAX_FORECAST_H, "--hours"),
        default=0.0,
        help="fly at least this long, h (default 0: through the coming night to the morning's lowest battery, "
        "which every forecast covers)",
    )
    sp.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE[,KEY=VALUE]",
        help="a what-if variant: aircraft values by dotted name (battery.specific_energy_Wh_per_kg=250, "
        "propulsion.payload_power=400, panel.efficiency_scale=0.9, solar.irradiance_scale=0.8) or "
        "station.radius; repeat for several variants on one figure",
    )
    sp.add_argument(
        "--reserve-soc",
        type=bounded(0.0, 0.99, "--reserve-soc"),
        default=0.0,
        metavar="F",
        help="reserve as a fraction of capacity; survives = never below it (default 0)",
    )
    sp.add_argument(
        "--aircraft",
        default=None,
        help="aircraft preset or TOML file (default martin2018; --from uses the recording's, "
        "and needs it for an autopilot's log: tlog, DataFlash .BIN/.log, PX4 .ulg)",
    )
    sp.add_argument(
        "--site", default=None, metavar="LAT,LON[,UTC_OFFSET_H]", help="station site (default: the aircraft's)"
    )
    sp.add_argument(
        "--radius",
        type=bounded(10.0, 1e6, "--radius"),
        default=None,
        metavar="M",
        help="station radius, m (default: the aircraft's)",
    )
    sp.add_argument(
        "--timeout",
        type=bounded(0.1, 600.0, "--timeout"),
        default=10.0,
        help="with --connect: seconds to wait for a state (default 10)",
    )
    sp.add_argument(
        "--wind",
        default=None,
        metavar="FIELD",
        help="the wind flown: calm, SPEED@FROM_DEG (15@270: 15 m/s from the west), climatology[:P] (the built-in "
        "climatology at the site and dates, speed percentile P, default 50) or FILE.csv "
        "(altitude_m,speed_mps,from_deg[,time_utc]); default: a recording's own wind, else calm",
    )
    sp.add_argument("--out", type=Path, default=None, metavar="DIR", help="write the figure (PNG) here")
    sp.add_argument("--json", action="store_true", help="print one JSON object")

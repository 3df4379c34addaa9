"""``gcs-planner``: the ground-station planner's command line.

Subcommands (``gcs-planner --help`` lists them all): ``trim`` (eq. 28), ``baseline`` (Sec.
II.C/II.D), ``rehearse``, ``fly`` and the tools registered by their modules.  Every subcommand
prints a human summary, or one JSON object with ``--json``; its ``--help`` shows every option's
default; ``--version`` prints the installed version; errors exit with status 2 and a message.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
import warnings
from typing import Any, Callable, Sequence

from gcs_planner import __version__
from gcs_planner.cli_args import bounded
from gcs_planner.nmpc.config import SCHEMES as NMPC_SCHEMES
from gcs_planner.nmpc.config import TRANSCRIPTIONS
from sitl_aircraft.cli import DefaultsHelpFormatter, Parser
from sitl_aircraft.mission import SEASONS, season, utc_iso
from sitl_aircraft.params import ConfigError, load_params

__all__ = ["main"]


def _print_json(obj: Any) -> None:
    print(json.dumps(obj, allow_nan=False, default=float))


def _cmd_trim(args: argparse.Namespace) -> int:
    from sitl_aircraft.trim import TrimSolver

    p = load_params(args.aircraft)
    tr = TrimSolver(p).station_orbit(args.radius)  # too tight a circle: one line naming the smallest radius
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


def _site_overrides(args: argparse.Namespace) -> dict[str, float]:
    """The aircraft overrides of ``--site`` (none without it)."""
    from sitl_aircraft.mission import parse_site

    return parse_site(args.site) if getattr(args, "site", None) is not None else {}


def _cmd_baseline(args: argparse.Namespace) -> int:

    from gcs_planner.planners.baselines import fly_baseline
    from sitl_aircraft.mission import Station, start_utc
    from sitl_aircraft.params import apply_overrides

    p = apply_overrides(load_params(args.aircraft), _site_overrides(args))
    t0 = start_utc(p, season=args.season, date=args.date, start=args.start)
    station = Station.of(p, args.radius or 0.0)
    case = args.date or (f"from {args.start}" if args.start else (args.season or "winter"))
    res = fly_baseline(
        p,
        season(args.season or "winter") if args.date is None and args.start is None else None,
        args.kind,
        hours=args.hours,
        climb_gamma=math.radians(args.climb_deg),
        t_start=t0,
        station=station,
    )
    t_iso = utc_iso(t0)
    s = {
        **res.summary(),
        "date": args.date,
        "t_start_utc": t_iso,
        "latitude_deg": p.site.latitude_deg,
        "longitude_deg": p.site.longitude_deg,
        "utc_offset_h": p.site.utc_offset_h,
        "station_radius_m": station.radius,
    }
    if args.json:
        _print_json({"aircraft": p.name, **s})
    else:
        print(
            f"Baseline {args.kind}, {case}, aircraft {p.name}, {args.hours:g} h from {t_iso} at "
            f"{p.site.latitude_deg:g}, {p.site.longitude_deg:g} (UTC{p.site.utc_offset_h:+g} h), station radius "
            f"{station.radius:g} m"
        )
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


def _opt(args: argparse.Namespace, name: str) -> Any:
    """A run option as given, else its default (run options default to None so that
    ``--like`` can tell the ones given from the ones not)."""
    v = getattr(args, name)
    return args.run_defaults.get(name) if v is None else v


def _rehearsal_config(args: argparse.Namespace, workdir: Any = None) -> Any:
    """The rehearsal configuration of the command line; with ``--like LOG.mcap`` the one of
    the recording's ``/config`` (its aircraft values written as TOML into ``workdir``) with the
    options given on the command line on top."""
    from pathlib import Path

    from gcs_planner.planning_config import PlanningConfig, load_planning_config
    from gcs_planner.run_settings import RehearsalConfig

    progress = not args.json and not args.quiet
    like = getattr(args, "like", None)
    if like is None:
        planning = load_planning_config(args.nmpc_config) if args.nmpc_config else PlanningConfig()
        nmpc = planning.nmpc
        if args.transcription:
            nmpc = nmpc.replace(transcription=args.transcription)
        if getattr(args, "scheme", None):
            nmpc = nmpc.replace(scheme=args.scheme)
        lockstep = bool(args.lockstep) or args.speedup is None  # --speedup 0 is refused (RehearsalConfig), not lockstep
        station = planning.station
        if args.radius is not None:
            station = dataclasses.replace(station, radius=args.radius)
        when = {"date": args.date, "start": args.start}
        start_at = getattr(args, "start_at", None)
        objective = getattr(args, "objective", None)
        if objective is not None and objective != "energy":  # a surveillance rehearsal (docs/survey.md, "In the loop")
            from gcs_planner.runs.rehearse import surveillance_nmpc, survey_start
            from sitl_aircraft.params import load_params

            params = load_params(_opt(args, "aircraft"))
            if _site_overrides(args):
                from sitl_aircraft.params import apply_overrides

                params = apply_overrides(params, _site_overrides(args))
            nmpc = surveillance_nmpc(nmpc, objective, params, bool(args.nmpc_config))
            if args.date is None and args.start is None and args.season is None:
                when["start"] = survey_start(params)  # the seed's 01:00 local time on 2012-04-01
            start_at = start_at or "origin"
        elif objective is not None:
            nmpc = nmpc.replace(objective=objective)
        return RehearsalConfig(
            nmpc_config=nmpc,
            grid=planning.grid,
            station=station,
            start_position=start_at or "orbit",
            start_altitude=getattr(args, "start_altitude", None) or 0.0,
            season=_opt(args, "season"),
            planner=_opt(args, "planner"),
            hours=_opt(args, "hours"),
            start_offset_h=_opt(args, "start_hours"),
            out_dir=Path(_opt(args, "out")),
            aircraft=_opt(args, "aircraft"),
            planner_aircraft=args.planner_aircraft,
            lockstep=lockstep,
            speedup=args.speedup if args.speedup is not None else 1.0,
            progress=progress,
            vehicle_config=getattr(args, "vehicle_config", None),
            wind=getattr(args, "wind", None),
            hide_wind=bool(getattr(args, "hide_wind", False)),
            date=when["date"],
            start=when["start"],
            aircraft_overrides=tuple(_site_overrides(args).items()),
            signing=not args.no_signing,
            compile_nmpc=args.compile,
        )
    from gcs_planner.log.run_config import RecordedConfig

    rc = RecordedConfig.from_recording(like)
    over: dict[str, Any] = {"out_dir": Path(_opt(args, "out")), "progress": progress, "compile_nmpc": args.compile}
    if args.no_signing:
        over["signing"] = False
    for opt, name in (
        ("season", "season"),
        ("planner", "planner"),
        ("hours", "hours"),
        ("start_hours", "start_offset_h"),
        ("aircraft", "aircraft"),
        ("planner_aircraft", "planner_aircraft"),
    ):
        if getattr(args, opt) is not None:
            over[name] = getattr(args, opt)
    if args.speedup is not None:
        over.update(lockstep=False, speedup=args.speedup)
    elif args.lockstep:
        over["lockstep"] = True
    if getattr(args, "vehicle_config", None):
        over["vehicle_config"] = args.vehicle_config
    if getattr(args, "wind", None) is not None:
        over["wind"] = args.wind
    if getattr(args, "hide_wind", False):
        over["hide_wind"] = True
    if args.nmpc_config:
        planning = load_planning_config(args.nmpc_config)
        over.update(nmpc_config=planning.nmpc, grid=planning.grid, station=planning.station)
    # when: the option given replaces the recorded season, date or exact start
    if args.season is not None:
        over.update(date=None, start=None)
    if args.date is not None:
        over.update(date=args.date, start=None)
    if args.start is not None:
        over.update(start=args.start, date=None)
    if args.site is not None:  # on top of the recorded overrides
        recorded = {str(k): v for k, v in (rc.rehearsal.get("aircraft_overrides") or ())}
        over["aircraft_overrides"] = tuple({**recorded, **_site_overrides(args)}.items())
    if args.radius is not None:
        from gcs_planner.planning_config import StationOverride
        from sitl_aircraft.params import build_config

        base = over.get("station") or build_config(
            StationOverride, rc.rehearsal.get("station") or {}, "rehearsal.station"
        )
        # a hard radius only from a planning file given with it, else the aircraft's margin
        over["station"] = StationOverride(radius=args.radius, radius_hard=base.radius_hard if args.nmpc_config else 0.0)
    if args.transcription:
        over["nmpc_config"] = over.get("nmpc_config", rc.nmpc).replace(transcription=args.transcription)
    if getattr(args, "scheme", None):
        over["nmpc_config"] = over.get("nmpc_config", rc.nmpc).replace(scheme=args.scheme)
    if getattr(args, "objective", None) is not None:  # the recorded NMPC (speeds too) with this objective
        over["nmpc_config"] = over.get("nmpc_config", rc.nmpc).replace(objective=args.objective)
    if getattr(args, "start_at", None) is not None:
        over["start_position"] = args.start_at
    if getattr(args, "start_altitude", None) is not None:
        over["start_altitude"] = args.start_altitude
    return rc.rehearsal_config(Path(workdir), **over)


def _cmd_rehearse(args: argparse.Namespace) -> int:
    import shutil
    import tempfile

    from gcs_planner.live import open_live
    from gcs_planner.runs.rehearse import print_summary, rehearse

    workdir = tempfile.mkdtemp(prefix="gcs-like-") if args.like is not None else None
    try:
        cfg = _rehearsal_config(args, workdir)
        with open_live(args.live, announce=_live_line, mirrors=args.mirror, mirror_control=args.mirror_control) as live:
            s = rehearse(cfg, live=live)
    finally:
        if workdir is not None:
            shutil.rmtree(workdir, ignore_errors=True)
    if args.json:
        _print_json(s)
    else:
        like = f" like {args.like}" if args.like is not None else ""
        print(f"Rehearsal {s['season']} / {s['planner']}{like}{' (interrupted)' if s['interrupted'] else ''}:")
        print_summary(s)
    return _status(s)


def _live_line(line: str) -> None:
    print(line, file=sys.stderr, flush=True)


def _status(s: dict[str, Any]) -> int:
    """Exit status of a run: 0 ok, 130 interrupted (Ctrl-C), 1 failed."""
    if s["interrupted"]:
        return 130
    return 0 if _run_ok(s) else 1


#: Largest share of the run's vehicle time flown in LOITER (failsafe) for a run that succeeded.
FAILSAFE_SHARE_MAX = 0.10


def _run_ok(s: dict[str, Any]) -> bool:
    """A run succeeded: not interrupted, every NMPC solve recovered, vehicle time flown, the
    vehicle flew at least one plan, at most FAILSAFE_SHARE_MAX of it in LOITER, no early end, no
    station-keeping breach, the battery never empty, the station held (not lost to the wind)."""
    return (
        not s["interrupted"]
        and s["n_unrecovered"] == 0
        and s["hours"] > 0
        and s.get("plans_flown", 1) > 0
        and s.get("failsafe_share", 0.0) <= FAILSAFE_SHARE_MAX
        and not s.get("aborted")
        and s.get("breaches", 0) == 0
        and s.get("battery_empty") is None
        and s.get("station_held", True)
    )


def _cmd_fly(args: argparse.Namespace) -> int:
    from gcs_planner.runs.rehearse import fly, print_summary
    from sitl_aircraft.cli import read_signing_key

    if args.signing_key and args.no_signing:
        raise ConfigError("give --signing-key FILE or --no-signing, not both")
    if (
        getattr(args, "wind", None) is not None
    ):  # one line before waiting for a vehicle (the site's climatology: when flown)
        from sitl_aircraft.params import load_params
        from sitl_aircraft.wind import parse_wind

        parse_wind(args.wind, site=load_params(args.aircraft or "martin2018").site)
    key = read_signing_key(args.signing_key) if args.signing_key else None
    from gcs_planner.runs.standard_fly import fly_standard, resolve_autopilot

    autopilot = args.autopilot
    # tcp: serves the standard protocols only (ArduPilot SITL, our --protocol ardupilot / px4):
    # the HEARTBEAT's autopilot tells them apart; with a signing key, the hale link is asked for
    standard = autopilot == "auto" and args.connect.startswith("tcp:") and key is None
    autopilot = resolve_autopilot(args.connect, autopilot, args.wait, standard_only=standard)
    if autopilot != "hale":  # a standard autopilot: docs/gcs_compat.md, "The standard protocol"
        if key is not None:
            raise ConfigError("--signing-key: the standard-MAVLink link is not signed (give --no-signing or none)")
        if args.live or args.mirror:
            raise ConfigError("--live, --mirror: not yet with a standard-MAVLink autopilot (the hale link only)")
        s = fly_standard(
            args.connect, _rehearsal_config(args), autopilot=autopilot, take_control=args.take_control, wait_s=args.wait
        )
        if args.json:
            _print_json(s)
        else:
            print_summary(s)
        return _status(s)
    if key is None and not args.no_signing:
        import logging

        logging.getLogger(__name__).warning(
            "fly without --signing-key: the link is not signed (anyone on the network can send as the vehicle)"
        )
    from gcs_planner.live import open_live

    cfg = _rehearsal_config(args)
    with open_live(args.live, announce=_live_line, mirrors=args.mirror, mirror_control=args.mirror_control) as live:
        s = fly(args.connect, cfg, signing_key=key, live=live)
    if args.json:
        _print_json(s)
    else:
        print_summary(s)
    return _status(s)


def _cmd_recover(args: argparse.Namespace) -> int:
    from pathlib import Path

    from gcs_planner.log.reader import RecordingError
    from gcs_planner.tools.recover import recover

    src = Path(args.log)
    dst = Path(args.output) if args.output else src.with_name(src.stem + ".recovered.mcap")
    if dst.exists() and not args.force:
        print(f"gcs-planner: {dst} exists; give --force to overwrite it, or -o OTHER.mcap", file=sys.stderr)
        return 2
    try:
        rep = recover(src, dst, overwrite=args.force)
    except RecordingError as exc:
        print(f"gcs-planner: {exc}", file=sys.stderr)
        return 2
    info = {
        "src": str(rep.src),
        "dst": str(rep.dst),
        "truncated": rep.source_truncated,
        "messages": rep.messages_recovered,
        "bytes_lost": rep.bytes_lost,
        "messages_lost": rep.messages_lost,
        "damaged": list(rep.damaged),
        "bytes_damaged": rep.bytes_damaged,
        "stop_reason": rep.stop_reason,
        "skipped_records": rep.skipped_records,
        "onboard": str(rep.onboard) if rep.onboard else None,
        "onboard_states": rep.onboard_states,
    }
    if args.json:
        _print_json(info)
    else:
        state = "truncated" if rep.source_truncated else "damaged" if rep.damaged else "complete"
        lost = f" ({rep.messages_lost} messages lost)" if rep.messages_lost else ""
        print(
            f"{src} ({state}): {rep.messages_recovered} messages recovered to {dst}{lost}, "
            f"{rep.bytes_lost} bytes unreadable"
        )
        for span in rep.damaged:
            print(f"  skipped {span}")
        if rep.stop_reason:
            print(f"  stopped at {rep.stop_reason}")
        if rep.onboard_states:
            print(
                f"  {rep.onboard_states} states the recording lacked taken from the vehicle's onboard log {rep.onboard}"
            )
    return 0


TABLE12_MJ = {  # paper Table 12, end-of-day battery energy (docs/reference.md, "Published results"), MJ
    "winter": {"orbit": 19.84, "state-machine": 19.91, "nmpc": 33.98},
    "spring": {"orbit": 45.18, "state-machine": 56.56, "nmpc": 59.31},
    "summer": {"orbit": 69.03, "state-machine": 79.38, "nmpc": 82.95},
    "fall": {"orbit": 45.19, "state-machine": 56.20, "nmpc": 59.25},
}


def _cmd_table12(args: argparse.Namespace) -> int:
    """Table 12 as the ``table12`` preset of ``sweep`` (rehearsals, 4 seasons x 3 planners)."""
    import dataclasses as dc
    from pathlib import Path

    from gcs_planner.sweep.runner import run_sweep
    from gcs_planner.sweep.spec import describe_row, load_spec

    spec = load_spec("table12")
    dims = dict(spec.dims)
    seasons = args.seasons or dims["season"]
    planners = args.planners or dims["planner"]
    dims.update(season=seasons, planner=planners, hours=[args.hours])
    spec = dc.replace(spec, dims=dims)
    s = run_sweep(
        spec, Path(args.out), workers=args.workers, scheduler=args.scheduler, progress=not args.json, figures=False
    )
    ok = s["n_failed"] == 0
    if args.json:
        _print_json({k: s[k] for k in ("n_cases", "n_failed", "n_skipped", "wall_s", "out", "results")})
        return 0 if ok else 1
    capacity_MJ = load_params().battery.capacity / 1e6
    print(
        f"Table 12 in the loop ({args.hours:g} h from dawn): end-of-day battery, MJ (paper in brackets); "
        f"{s['n_cases']} rehearsals ({s['n_skipped']} already in {args.out}), {s['wall_s']:.0f} s"
    )
    print(f"  {'season':<8}" + "".join(f"{p:>24}" for p in planners) + f"{'NMPC gain':>12}")
    for season_name in seasons:
        line = f"  {season_name:<8}"
        by = {r["planner"]: r for r in s["results"] if r.get("season") == season_name}
        for p in planners:
            r = by.get(p, {})
            e = r.get("E_end_MJ") if r.get("status") == "ok" else None
            line += (f"{e:>14.2f}" if e is not None else f"{'failed':>14}") + f" ({TABLE12_MJ[season_name][p]:6.2f})"
        if all(by.get(p, {}).get("status") == "ok" for p in ("nmpc", "orbit")):
            line += f"{100 * (by['nmpc']['E_end_MJ'] - by['orbit']['E_end_MJ']) / capacity_MJ:>10.1f} %"
        print(line)
    print("  (NMPC gain: over the orbit, in % of battery capacity; the paper's winter gain is 8.2 %)")
    for r in s["results"]:
        if r.get("status") != "ok":
            print(f"  failed: {describe_row(r, spec.set_keys)}: {r.get('error')}", file=sys.stderr)
    return 0 if ok else 1


def _cmd_benchmark(args: argparse.Namespace) -> int:
    from pathlib import Path

    from gcs_planner.benchmark import print_benchmark, run_benchmark

    r = run_benchmark(args.season, args.hours, Path(args.out), plain=not args.no_plain, scheme=args.scheme)
    ok = r["ok"] and _run_ok(r["rehearsal"])
    if args.json:
        _print_json(r)
    else:
        print_benchmark(r)
    return 0 if ok else 1


def _add_run_options(sp: argparse.ArgumentParser, planner_default: str = "nmpc", like: bool = False) -> None:
    """The options of a run: the planner's (rehearse and fly) and, for ``rehearse`` (``like``),
    the options of the vehicle it starts (when, pace, the vehicle's TOML, ``--like``).  ``fly``
    plans for a vehicle that runs on its own clock and pace: it has none of those."""
    from gcs_planner.planners import PLANNERS
    from sitl_aircraft.mission import TimingGrid

    grid = TimingGrid()
    defaults = {
        "season": "winter",
        "planner": planner_default,
        "hours": 24.0,
        "start_hours": 0.0,
        "out": "logs",
        "aircraft": "martin2018",
    }
    sp.set_defaults(run_defaults=defaults, like=None)
    if like:  # rehearse: this ground station starts the vehicle
        sp.add_argument(
            "--vehicle-config",
            default=None,
            metavar="FILE",
            help="the vehicle's TOML: [failsafe], [telemetry], [autopilot], [disturbances] (wind, gusts, "
            "sensor noise); its aircraft and station fence are the rehearsal's (default: the built-in vehicle "
            "configuration)",
        )
        sp.add_argument(
            "--wind",
            default=None,
            metavar="FIELD",
            help="the truth's wind: calm, SPEED@FROM_DEG (15@270: 15 m/s from the west), climatology[:P] (the "
            "built-in radiosonde climatology at the site and date, speed percentile P, default 50) or "
            "FILE.csv (altitude_m,speed_mps,from_deg[,time_utc]); over the vehicle TOML's [disturbances] wind; "
            "the NMPC knows it (the field at the aircraft's altitude over each horizon)",
        )
        sp.add_argument(
            "--hide-wind",
            action="store_true",
            help="the planner flies as if calm whatever --wind gives the truth (what knowing the wind is worth)",
        )
        sp.add_argument(
            "--like",
            default=None,
            metavar="LOG.mcap",
            help="fly the run recorded in LOG.mcap again (its /config: aircraft values and site, season, date or exact "
            "start, start offset, hours, planner, NMPC and grid, pace); the options given here override "
            "(default: a new run)",
        )
        _add_where_when(sp, run=True)
        sp.add_argument(
            "--start-hours",
            type=float,
            default=None,
            metavar="H",
            help="start this many hours after the dawn (of the season or the date) or the exact --start, h (default 0)",
        )
        sp.add_argument(
            "--objective",
            choices=["energy", "coverage", "coverage+energy"],
            default=None,
            help="the NMPC's objective: energy (the paper's, default), coverage or coverage+energy (an aircraft with a "
            "[sensor]: a surveillance rehearsal, by default from the origin at 01:00 local time on 2012-04-01, "
            "docs/survey.md)",
        )
        sp.add_argument(
            "--start-at",
            choices=["orbit", "origin"],
            default=None,
            help="the vehicle's start: orbit (the dawn orbit at h_min, default) or origin (over the centre; default "
            "with a coverage objective)",
        )
        sp.add_argument(
            "--start-altitude",
            type=float,
            default=None,
            metavar="M",
            help="start this high above h_min with --start-at origin, m (default 0)",
        )
        pace = sp.add_mutually_exclusive_group()
        pace.add_argument(
            "--speedup",
            type=float,
            default=None,
            metavar="X",
            help="pace the vehicle at X times wall time instead of lockstep, 0.001-100000 (default: "
            "lockstep; 0 is refused: lockstep is --lockstep)",
        )
        pace.add_argument(
            "--lockstep",
            action="store_true",
            default=None,
            help="lockstep pacing (the default; overrides a --like recording's pace)",
        )
    else:  # fly: the running vehicle's clock is the start, its pace is detected
        sp.set_defaults(season=None, date=None, start=None, start_hours=None, speedup=None, lockstep=None)
        _add_site_radius(sp, run=True, planner_only=True)
        sp.add_argument(
            "--wind",
            default=None,
            metavar="FIELD",
            help="the wind the ground station knows: calm (default), SPEED@FROM_DEG (15@270: 15 m/s from the west), "
            "climatology[:P] (the built-in climatology at the site and date, speed percentile P) or FILE.csv "
            "(altitude_m,speed_mps,from_deg[,time_utc]); the planners and forecasts fly it, and a wind no "
            "altitude holds the station in ends the run (recorded in /config)",
        )
    sp.add_argument("--planner", choices=list(PLANNERS), default=None, help=f"planner (default {planner_default})")
    sp.add_argument("--hours", type=float, default=None, metavar="H", help="vehicle time to fly, h (default 24)")
    sp.add_argument("--out", default=None, metavar="DIR", help="directory of the recording (default: logs)")
    sp.add_argument(
        "--aircraft",
        default=None,
        metavar="NAME|FILE",
        help=(
            "the vehicle's aircraft preset or TOML file (default martin2018)"
            if like
            else "the running vehicle's aircraft preset or TOML file: the telemetry envelope, the station and the "
            "planner's model (default martin2018)"
        ),
    )
    sp.add_argument(
        "--planner-aircraft",
        default=None,
        metavar="NAME|FILE",
        help="the planner's model, if different: model mismatch (default: the vehicle's aircraft)",
    )
    sp.add_argument(
        "--transcription",
        choices=list(TRANSCRIPTIONS),
        default=None,
        help="NMPC transcription (default trapezoidal; implicit-euler as the published runs)",
    )
    sp.add_argument(
        "--scheme",
        choices=list(NMPC_SCHEMES),
        default=None,
        help="how the NMPC's warm re-plans are solved: ipopt (to convergence, the default) or rti (the "
        "real-time iteration: one SQP step on HPIPM's stage-wise QP, IPOPT where a step fails its check)",
    )
    sp.add_argument(
        "--planning-config",
        "--nmpc-config",
        dest="nmpc_config",
        metavar="FILE",
        default=None,
        help="planning TOML: [grid] (node_s, shift_s, horizon_s), [station] (radius, radius_hard), [nmpc] "
        f"(transcription, weights, [nmpc.ipopt]) (default: the published runs' {grid.node_s:g} s nodes, "
        f"{grid.shift_s:g} s re-plans, {grid.horizon_s:g} s horizon and NMPC settings)",
    )
    sp.add_argument(
        "--no-signing",
        action="store_true",
        help="no MAVLink 2 signing (default: "
        + ("a fresh key per run for both directions)" if like else "sign with --signing-key FILE)"),
    )
    sp.add_argument(
        "--compile",
        action="store_true",
        help="compile the NMPC's functions for this machine first if they are not yet (once per NMPC and machine, "
        "about 1-2 min with gcc; kept in ~/.cache/gcs-planner or $GCS_PLANNER_CACHE; the same results, about 15 %% "
        "less solve time; default: use them if compiled before)",
    )
    sp.add_argument(
        "--live",
        action="append",
        default=None,
        metavar="OUTPUT",
        help="watch the run live, repeatable: foxglove[:[HOST:]PORT] (a Foxglove WebSocket server publishing every "
        "channel recorded, on 127.0.0.1:8765 by default; another HOST is warned about), rerun[:URL|:FILE.rrd] (the "
        "replay's Rerun views: a spawned viewer, a running one at URL, or a file) (default: none)",
    )
    sp.add_argument(
        "--mirror",
        action="append",
        default=None,
        metavar="URL",
        help="forward the vehicle's MAVLink stream to a second ground station, repeatable: udpout:HOST:PORT "
        "(QGroundControl, MAVProxy listening there); read-only unless --mirror-control (default: none)",
    )
    sp.add_argument(
        "--mirror-control",
        action="store_true",
        help="forward the mirrors' commands to the vehicle (on a signed link only those signed with its key)",
    )
    sp.add_argument("--quiet", action="store_true", help="no progress bar")
    sp.add_argument("--json", action="store_true", help="print one JSON object")


def _add_where_when(sp: argparse.ArgumentParser, run: bool = False) -> None:
    """``--season`` | ``--date`` | ``--start``, ``--site``, ``--radius`` (rehearse, baseline)."""
    when = sp.add_mutually_exclusive_group()
    when.add_argument(
        "--season",
        choices=list(SEASONS),
        default=None,
        help="start at this season's published dawn at the site (default winter)",
    )
    when.add_argument(
        "--date",
        default=None,
        metavar="YYYY-MM-DD",
        help="start at this local date's dawn at the site: the geometric sunrise (default: the season's)",
    )
    when.add_argument(
        "--start",
        default=None,
        metavar="ISO8601",
        help="start at this instant, ISO 8601, naive = UTC (default: the season's dawn)",
    )
    _add_site_radius(sp, run=run)


def _add_site_radius(sp: argparse.ArgumentParser, run: bool = False, planner_only: bool = False) -> None:
    """``--site`` and ``--radius``; ``planner_only`` (fly): they are the planner's, the running
    vehicle keeps its own site, LOITER circle and fence."""
    whose = "the planner's " if planner_only else ""
    sp.add_argument(
        "--site",
        default=None,
        metavar="LAT,LON[,UTC_OFFSET_H]",
        help=f"{whose}station centre, deg north and east (default: the aircraft's [site], Albuquerque "
        "35.0853,-106.6056 for martin2018); UTC offset, h, default round(LON / 15)",
    )
    what = (
        "the NMPC's penalty and the orbit; the running vehicle keeps its own LOITER circle and fence"
        if planner_only
        else "the NMPC's penalty, the orbit, the vehicle's LOITER circle; the hard radius (constraint, fence) keeps "
        "the aircraft's margin above it"
    )
    sp.add_argument(
        "--radius",
        type=float,
        default=None,
        metavar="M",
        help=f"{whose}soft station radius, m: {what} (default: the aircraft's limits.station_radius, "
        "3000 m for martin2018" + (", or the planning file's [station])" if run else ")"),
    )


def _parser() -> argparse.ArgumentParser:
    ap = Parser(prog="gcs-planner", description=__doc__.splitlines()[0], formatter_class=DefaultsHelpFormatter)
    ap.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    sub = ap.add_subparsers(dest="command", required=True)

    def add(name: str, fn: Callable[[argparse.Namespace], int], help_: str) -> argparse.ArgumentParser:
        sp = sub.add_parser(name, help=help_, description=help_, formatter_class=DefaultsHelpFormatter)
        sp.set_defaults(func=fn)
        return sp

    sp = add("trim", _cmd_trim, "Minimum-power circular orbit at h_min (paper eq. 28)")
    sp.add_argument(
        "--aircraft", default="martin2018", metavar="NAME|FILE", help="preset (martin2018, table1) or TOML file"
    )
    sp.add_argument(
        "--radius",
        type=float,
        default=None,
        metavar="M",
        help="orbit radius, m (default: the aircraft's limits.station_radius, 3000 m for martin2018)",
    )
    sp.add_argument("--json", action="store_true", help="print one JSON object")

    from gcs_planner.planners.baselines import DEFAULT_CLIMB_DEG, KINDS

    sp = add("baseline", _cmd_baseline, "Fly a reference trajectory of the paper with the model alone")
    _add_where_when(sp)
    sp.add_argument(
        "--kind",
        choices=list(KINDS),
        default="orbit",
        help="the reference trajectory (Sec. II.C orbit, II.D state machine)",
    )
    sp.add_argument(
        "--aircraft", default="martin2018", metavar="NAME|FILE", help="preset (martin2018, table1) or TOML file"
    )
    sp.add_argument("--hours", type=float, default=24.0, metavar="H", help="duration from the start, h (default 24)")
    sp.add_argument(
        "--climb-deg", type=float, default=DEFAULT_CLIMB_DEG, metavar="DEG", help="state machine climb angle, deg"
    )
    sp.add_argument("--json", action="store_true", help="print one JSON object")

    sp = add("rehearse", _cmd_rehearse, "Fly a day in the loop: SITL vehicle on loopback, planner, MCAP recording")
    _add_run_options(sp, like=True)

    sp = add(
        "fly",
        _cmd_fly,
        "Plan for a vehicle that is already running: its clock is the start and its pace is "
        "detected (lockstep when it holds for the first plan)",
    )
    sp.add_argument(
        "--connect",
        default="udpin:127.0.0.1:14550",
        metavar="URL",
        help="pymavlink URL to listen on, or tcp:HOST:PORT to connect to (ArduPilot SITL: tcp:127.0.0.1:5760) "
        "(default udpin:127.0.0.1:14550)",
    )
    sp.add_argument(
        "--autopilot",
        choices=["auto", "hale", "ardupilot", "px4"],
        default="auto",
        help="the vehicle's protocol: hale (our SITL's plans), ardupilot (standard MAVLink, ArduPlane's GUIDED), "
        "px4 (standard MAVLink, PX4's Hold), auto: from the vehicle (hale if it sends HALE_STATE, else its "
        "HEARTBEAT's autopilot; tcp: the HEARTBEAT's autopilot, ardupilot or px4)",
    )
    sp.add_argument(
        "--take-control",
        action="store_true",
        help="standard link: the planner may change the vehicle's mode (GUIDED at the start); without it it never "
        "arms, takes off or changes the mode, and commands only while the operator has the vehicle in GUIDED",
    )
    sp.add_argument(
        "--wait",
        type=bounded(1.0, 3600.0, "--wait"),
        default=30.0,
        metavar="S",
        help="wall seconds to wait for the vehicle's heartbeat and first usable state (default 30)",
    )
    sp.add_argument(
        "--signing-key",
        default=None,
        metavar="FILE",
        help="the vehicle's MAVLink 2 signing key (32 raw bytes or 64 hex digits, as sitl-aircraft --signing-key; "
        "default: unsigned, with a warning)",
    )
    _add_run_options(sp)

    sp = add(
        "table12",
        _cmd_table12,
        "Rehearse 4 seasons x 3 planners (the sweep preset table12) and print Table 12 beside the paper's",
    )
    sp.add_argument(
        "--seasons",
        nargs="*",
        choices=list(SEASONS),
        default=None,
        metavar="SEASON",
        help=f"seasons to fly, of {', '.join(SEASONS)} (default: all four)",
    )
    sp.add_argument(
        "--planners",
        nargs="*",
        choices=["orbit", "state-machine", "nmpc"],
        default=None,
        metavar="PLANNER",
        help="planners to fly, of orbit, state-machine, nmpc (default: all three)",
    )
    sp.add_argument(
        "--hours",
        type=float,
        default=24.0,
        metavar="H",
        help="vehicle time of each rehearsal from dawn, h (default 24)",
    )
    sp.add_argument(
        "--out",
        default="logs/table12",
        help="the sweep's directory (results.csv, recordings in logs/); "
        "finished cases there are not flown again (default logs/table12)",
    )
    where = sp.add_mutually_exclusive_group()
    where.add_argument(
        "--workers", type=int, default=None, metavar="N", help="rehearsals at once (default: half the cores)"
    )
    where.add_argument(
        "--scheduler",
        default=None,
        metavar="ADDRESS",
        help="run them on this Dask scheduler, tcp://HOST:PORT (default: a local process pool)",
    )
    sp.add_argument("--json", action="store_true", help="print one JSON object (the sweep's summary and rows)")

    sp = add(
        "benchmark",
        _cmd_benchmark,
        "Time a full-day NMPC rehearsal against the plain loop of the same NMPC, in one run",
    )
    sp.add_argument("--season", choices=list(SEASONS), default="winter", help="season of the day (default: winter)")
    sp.add_argument(
        "--hours",
        type=bounded(0.1, 240.0, "--hours"),
        default=24.0,
        metavar="H",
        help="hours flown, each loop (default: 24)",
    )
    sp.add_argument("--out", default="logs", metavar="DIR", help="where the rehearsal's recording goes (default: logs)")
    sp.add_argument("--no-plain", action="store_true", help="skip the plain loop (no ratio)")
    sp.add_argument(
        "--scheme", choices=list(NMPC_SCHEMES), default="ipopt", help="the rehearsal's NMPC scheme (default: ipopt)"
    )
    sp.add_argument("--json", action="store_true", help="print one JSON object")

    from gcs_planner.dayopt import cli as dayopt_cli
    from gcs_planner.forecast import cli as forecast_cli
    from gcs_planner.live import layout as live_layout
    from gcs_planner.log import importer
    from gcs_planner.survey import cli as survey_cli
    from gcs_planner.sweep import cli as sweep_cli
    from gcs_planner.tools import dialect, export, replay, report, wind

    for mod in (replay, export, report, sweep_cli, dialect, survey_cli, importer, wind, live_layout):
        mod.add_cli(add)
    forecast_cli.add_cli(add, fly_loop=_fly_nmpc_loop)
    dayopt_cli.add_cli(add, fly_seed=_nmpc_seed)

    sp = add("recover", _cmd_recover, "Rebuild a valid MCAP file from a truncated recording")
    sp.add_argument("log", help="the (possibly truncated) .mcap file")
    sp.add_argument("-o", "--output", default=None, help="output file (default: LOG.recovered.mcap)")
    sp.add_argument("--force", action="store_true", help="overwrite the output file")
    sp.add_argument("--json", action="store_true", help="print one JSON object")
    return ap


def _fly_nmpc_loop(*args: Any, **kwargs: Any) -> Any:
    """:func:`gcs_planner.runs.standalone.fly_nmpc_loop`, imported when a forecast flies it."""
    from gcs_planner.runs.standalone import fly_nmpc_loop

    return fly_nmpc_loop(*args, **kwargs)


def _nmpc_seed(*args: Any, **kwargs: Any) -> Any:
    """:func:`gcs_planner.runs.standalone.nmpc_seed`, imported when the day optimizer flies it."""
    from gcs_planner.runs.standalone import nmpc_seed

    return nmpc_seed(*args, **kwargs)


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``gcs-planner``: every error a user can meet is one line on stderr and an
    exit status (:mod:`gcs_planner.errors`: 2 for input a command cannot use, 1 for a run that
    could not go on; 130 on Ctrl-C)."""
    from gcs_planner.errors import BAD_INPUT, RUN_FAILED, GcsError
    from gcs_planner.log.run_config import AssumedConfigWarning

    args = _parser().parse_args(argv)
    show = warnings.showwarning

    def one_line(message: Any, category: type[Warning], *rest: Any, **kw: Any) -> None:
        if issubclass(category, AssumedConfigWarning):
            print(f"gcs-planner: warning: {message}", file=sys.stderr)
        else:
            show(message, category, *rest, **kw)

    warnings.showwarning = one_line
    try:
        return int(args.func(args))
    except GcsError as exc:
        print(f"gcs-planner: {exc}", file=sys.stderr)
        return exc.exit_status
    except ConfigError as exc:
        print(f"gcs-planner: configuration error: {exc}", file=sys.stderr)
        return BAD_INPUT
    except OSError as exc:  # a socket or a file the system refused
        print(f"gcs-planner: {exc}", file=sys.stderr)
        return RUN_FAILED
    except KeyboardInterrupt:
        print("gcs-planner: interrupted", file=sys.stderr)
        return 130
    finally:
        warnings.showwarning = show


if __name__ == "__main__":
    sys.exit(main())

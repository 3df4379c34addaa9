"""``sitl-aircraft``: the simulated HALE aircraft on MAVLink 2 / UDP.

    sitl-aircraft --gcs URL [--season S | --date YYYY-MM-DD | --start ISO8601] [--site LAT,LON[,UTC_OFFSET_H]]
                  [--radius M] [--speedup X | --lockstep | --free-run] [--sysid N] [--config FILE]
                  [--signing-key FILE] [--hours H] [--log-level L] [--version]

The vehicle sends first (``udpout:127.0.0.1:14550`` by default, where a ground station
listens, as ArduPilot and PX4 do).  It starts on the station at the minimum-power trim of
Table 10 at the season's published dawn, the dawn of ``--date`` at its site (the geometric
sunrise, :func:`sitl_aircraft.mission.sunrise_utc`), or ``--start``.  ``--site`` moves the
station (the aircraft's ``[site]``; the UTC offset, if not given, is round(longitude / 15)),
``--radius`` its soft radius (the LOITER circle; the breach fence keeps the aircraft's margin
above it).  SIGINT/SIGTERM stop it cleanly (exit 0);
configuration errors exit 2.  Logging goes to stderr.  ``--help`` shows every option's default,
``--version`` the installed version.
"""

from __future__ import annotations

import argparse
import dataclasses
import datetime as _dt
import logging
import signal
import sys
import typing
from collections.abc import Sequence
from pathlib import Path

from . import __version__
from .mission import SEASONS
from .params import ConfigError
from .signals import StopFlag

__all__ = ["DefaultsHelpFormatter", "main", "read_signing_key"]

log = logging.getLogger("sitl_aircraft")


def read_signing_key(path: str | Path) -> bytes:
    """A 32-byte signing key from a file: 32 raw bytes, or 64 hex digits (whitespace ignored)."""
    p = Path(path)
    try:
        data = p.read_bytes()
    except OSError as exc:
        raise ConfigError(f"cannot read signing key {str(p)!r}: {exc.strerror}") from None
    if len(data) == 32:
        return data
    text = data.decode("ascii", "replace").strip()
    if len(text) == 64:
        try:
            return bytes.fromhex(text)
        except ValueError:
            pass
    raise ConfigError(f"signing key {str(p)!r} must hold 32 raw bytes or 64 hex digits (got {len(data)} bytes)")


class Parser(argparse.ArgumentParser):
    """Command-line errors in one line (``PROG: error: ...; see --help``), exit status 2
    (``sitl-aircraft`` and ``gcs-planner``)."""

    def error(self, message: str) -> typing.NoReturn:
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


class DefaultsHelpFormatter(argparse.HelpFormatter):
    """``--help`` that shows every option's default (``sitl-aircraft`` and ``gcs-planner``):
    an option whose help does not say its default gets ``(default: VALUE)``, ``(default: none)``
    when it is off unless given, or ``(required)``; flags and positional arguments are left as
    they are."""

    def _get_help_string(self, action: argparse.Action) -> str | None:
        text = action.help or ""
        if (
            not action.option_strings
            or action.nargs == 0
            or action.default is argparse.SUPPRESS
            or "default" in text.lower()
        ):
            return text
        if action.required:
            return f"{text} (required)".lstrip()
        shown = "none" if action.default in (None, [], ()) else "%(default)s"
        return f"{text} (default: {shown})".lstrip()


def _parser() -> argparse.ArgumentParser:
    ap = Parser(prog="sitl-aircraft", description=__doc__.splitlines()[0], formatter_class=DefaultsHelpFormatter)
    ap.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    ap.add_argument(
        "--gcs",
        default="udpout:127.0.0.1:14550",
        metavar="URL",
        help="link URL (udpout:H:P, udpin:H:P, udp:H:P; tcpin:H:P serves TCP clients as ArduPilot SITL does)",
    )
    ap.add_argument(
        "--protocol",
        choices=["hale", "ardupilot", "px4"],
        default="hale",
        help="hale: the project's plans and HALE_STATE; ardupilot: only the standard subset ArduPlane answers "
        "(GUIDED loiter point, speed and altitude commands); px4: the subset a PX4 fixed wing answers (Hold, "
        "DO_REPOSITION, DO_CHANGE_SPEED, WIND_COV; docs/gcs_compat.md)",
    )
    when = ap.add_mutually_exclusive_group()
    when.add_argument(
        "--season", choices=list(SEASONS), default=None, help="start at this season's published dawn (default winter)"
    )
    when.add_argument(
        "--date",
        default=None,
        metavar="YYYY-MM-DD",
        help="start at this local date's dawn (geometric sunrise) at the site (default: the season's)",
    )
    when.add_argument(
        "--start",
        default=None,
        metavar="ISO8601",
        help="start time, ISO 8601, naive = UTC (default: the season's dawn)",
    )
    ap.add_argument(
        "--site",
        default=None,
        metavar="LAT,LON[,UTC_OFFSET_H]",
        help="station centre, deg north and east (default: the aircraft's [site]); UTC offset, h, "
        "default round(LON / 15)",
    )
    ap.add_argument(
        "--radius",
        type=float,
        default=None,
        metavar="M",
        help="soft station radius, m: LOITER circle; the breach fence keeps the aircraft's margin above it "
        "(default: the aircraft's limits.station_radius)",
    )
    pace = ap.add_mutually_exclusive_group()
    pace.add_argument(
        "--speedup", type=float, default=None, metavar="X", help="vehicle time runs X times wall time (default 1)"
    )
    pace.add_argument("--lockstep", action="store_true", help="run as fast as the plans allow, hold for the next plan")
    pace.add_argument("--free-run", action="store_true", help="run as fast as possible, never wait (benchmarks)")
    ap.add_argument(
        "--wind",
        default=None,
        metavar="FIELD",
        help="wind by altitude and time: calm, SPEED@FROM_DEG, climatology[:P] (the built-in radiosonde "
        "climatology at the site and date, speed percentile P) or FILE.csv (altitude_m,speed_mps,from_deg[,time_utc])",
    )
    ap.add_argument("--sysid", type=int, default=1, metavar="N", help="MAVLink system id, 1-255")
    ap.add_argument(
        "--config",
        default=None,
        metavar="FILE",
        help="vehicle TOML (aircraft, dt, station, failsafe, lockstep, telemetry, autopilot, disturbances: wind, "
        "gusts, sensor noise; default: the built-in defaults, aircraft martin2018)",
    )
    ap.add_argument(
        "--signing-key",
        default=None,
        metavar="FILE",
        help="file with the 32-byte MAVLink 2 signing key (32 raw bytes or 64 hex digits; default: unsigned)",
    )
    ap.add_argument("--hours", type=float, default=24.0, metavar="H", help="vehicle time to fly, then exit, h")
    ap.add_argument(
        "--onboard-log",
        default=None,
        metavar="FILE",
        help="keep an onboard log: every HALE_STATE sent, as sent, in FILE (gcs-planner recover merges it)",
    )
    ap.add_argument(
        "--log-level", default="INFO", choices=["DEBUG", "INFO", "WARNING", "ERROR"], help="stderr logging level"
    )
    return ap


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``sitl-aircraft``."""
    args = _parser().parse_args(argv)
    from .link import LinkError
    from .mission import Station, parse_site
    from .params import apply_overrides, load_params
    from .vehicle import (
        COMPONENT_ID,
        Clock,
        Vehicle,
        VehicleConfig,
        VehicleModel,
        load_vehicle_config,
        start_time,
        with_station,
    )

    logging.basicConfig(
        level=args.log_level, format="%(asctime)s sitl-aircraft %(levelname)s %(message)s", stream=sys.stderr
    )
    stop = StopFlag()  # its handler only sets a bool: safe however many signals come at once
    stop.install(signal.SIGINT, signal.SIGTERM)
    try:
        cfg = load_vehicle_config(args.config) if args.config else VehicleConfig()
        if args.lockstep:
            clock = Clock.lockstep()
        elif args.free_run:
            clock = Clock.free_run()
        else:
            clock = Clock.paced(1.0 if args.speedup is None else args.speedup)
        key = read_signing_key(args.signing_key) if args.signing_key else None
        params = load_params(cfg.aircraft)
        if args.site is not None:
            params = apply_overrides(params, parse_site(args.site))
        if args.radius is not None:
            cfg = with_station(cfg, Station.of(params, args.radius))
        if args.wind is not None:  # the truth's wind field over the TOML's [disturbances] wind
            cfg = dataclasses.replace(cfg, disturbances=dataclasses.replace(cfg.disturbances, wind=args.wind))
        t0 = start_time(args.season, args.start, params, date=args.date)
        model = VehicleModel(cfg, params)
        from .tcp_link import open_link

        link = open_link(args.gcs, source_system=args.sysid, source_component=COMPONENT_ID, signing_key=key)
        onboard = None
        if args.onboard_log:
            from .onboard_log import OnboardLog

            try:
                onboard = OnboardLog(args.onboard_log)
            except OSError as exc:
                raise ConfigError(f"--onboard-log {args.onboard_log}: {exc}") from None
            link.on_packed = onboard.frame
    except (ConfigError, LinkError) as exc:
        log.error("%s", exc)
        return 2
    try:
        if args.protocol == "ardupilot":
            from .vehicle.ardupilot_protocol import ArduPlaneVehicle as Vehicle  # noqa: N814
        elif args.protocol == "px4":
            from .vehicle.px4_protocol import PX4Vehicle as Vehicle  # noqa: N814
        vehicle = Vehicle(cfg, link, start=t0, clock=clock, hours=args.hours, sysid=args.sysid, model=model)
        site = model.params.site
        log.info(
            "flying from %s (%s) at %.4f, %.4f (UTC%+g h), LOITER radius %.0f m, fence %.0f m, for %.2f "
            "h, clock %s, link %s",
            t0,
            _dt.datetime.fromtimestamp(t0, _dt.UTC).isoformat().replace("+00:00", "Z"),
            site.latitude_deg,
            site.longitude_deg,
            site.utc_offset_h,
            cfg.autopilot.orbit_radius or model.params.limits.station_radius,
            cfg.station.radius or model.params.limits.station_radius_hard,
            args.hours,
            clock.kind,
            args.gcs,
        )
        summary = vehicle.run(stop)
    except ConfigError as exc:
        log.error("%s", exc)
        return 2
    finally:
        link.close()
    log.info(
        "stopped after %.0f s of vehicle time in %.1f s wall (%.0fx), %d frames sent, mode %s",
        summary.sim_seconds,
        summary.wall_seconds,
        summary.real_time_factor,
        summary.frames_sent,
        summary.mode,
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())

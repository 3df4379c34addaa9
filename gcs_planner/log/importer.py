"""``gcs-planner import LOG -o OUT.mcap``: an autopilot's log as this project's recording.

An ArduPilot tlog, a DataFlash log (``.BIN``, or ``.log`` text) or a PX4 ULog (``.ulg``),
read by :mod:`gcs_planner.log.autopilot_logs`, is written once as an MCAP recording with the
standard channels the tools read (docs/recording.md, "Importing autopilot logs"):

``/telemetry/state``     hale.VehicleState, SI, one per fixed position; fields the log lacks null
``/telemetry/location``  foxglove.LocationFix of each state (deg, m MSL)
``/telemetry/battery``   hale.Battery: voltage, current, consumed charge, the autopilot's
                         remaining fraction, the energy left (:data:`BATTERY_DOCS`)
``/events``, ``/log``    the log's text messages, mode changes, command acks, events
``/params``              hale.ImportedParams: every parameter of the log (its last value)
``/config``              hale.ImportConfig (:data:`IMPORT_CONFIG_DOCS`): kind ``import``, the source,
                         the home as the station centre, the clock, the battery capacity and
                         what is absent; ``aircraft`` null: the aircraft is unknown
``/mavlink/downlink``, ``/mavlink/uplink``  a tlog's raw frames (dialect ``ardupilotmega``)

The tools (``report``, ``replay``, ``export``, ``forecast --from``) take these logs directly too:
:func:`as_recording` converts one to an MCAP once and keeps it for the next command (in the
ground station's cache, :mod:`gcs_planner.cache`, named by the log's bytes).  With no aircraft, the
tools use what the log gives and show the rest as absent: no station radius, altitude band or
mass (the station circles, total energy and Table-12 figures that need them are empty), the
battery capacity from the capacity parameter; ``forecast --from`` needs ``--aircraft FILE``.
"""

from __future__ import annotations

import argparse
import atexit
import contextlib
import dataclasses
import hashlib
import io
import json
import math
import os
import pathlib
import shutil
import sys
import tempfile
import time
from collections.abc import Callable, Mapping
from types import MappingProxyType
from typing import Any, Final

from gcs_planner.errors import InputError
from gcs_planner.log import topics as tp
from gcs_planner.log.autopilot_logs import ABSENT_ALWAYS, LOG_KINDS, LogReadError, SourceLog, log_kind, read_log
from gcs_planner.log.encoding import version_metadata
from gcs_planner.log.schemas import TopicSchema
from sitl_aircraft.mission import utc_iso

__all__ = [
    "BATTERY_TOPIC",
    "IMPORT_FORMAT",
    "ImportError_",
    "ImportResult",
    "aircraft_for_import",
    "add_cli",
    "energy_from_battery",
    "as_recording",
    "import_log",
    "is_import",
]

#: Layout of an import's ``/config`` (``format`` key).
IMPORT_FORMAT: Final = "hale.import/1"
#: The battery channel of an import.
BATTERY_TOPIC: Final = "/telemetry/battery"
#: Keys of an import's ``/config`` -> (unit, description).
IMPORT_CONFIG_DOCS: Final[Mapping[str, tuple[str, str]]] = {
    "format": ("", f"layout of this record ({IMPORT_FORMAT})"),
    "kind": ("", "import: converted from an autopilot's log, not flown by this ground station"),
    "source": (
        "",
        "the log: file name, kind (ardupilot-tlog, ardupilot-dataflash, px4-ulog), size, autopilot, vehicle",
    ),
    "aircraft": ("", "null: the aircraft is unknown (give forecast --aircraft FILE)"),
    "site": (
        "",
        "station centre = the vehicle's home: latitude_deg, longitude_deg, altitude_m (MSL), utc_offset_h "
        "(round(lon / 15)), from (the message that gave it)",
    ),
    "time_base": ("", "where vehicle time comes from: gps, ground-station (a tlog's receive clock) or boot (no UTC)"),
    "utc_at_boot": ("s", "UNIX time of the autopilot's boot, or null"),
    "t_start": ("s", "vehicle time of the first state, UNIX seconds"),
    "t_end": ("s", "vehicle time of the last state, UNIX seconds"),
    "t_start_utc": ("", "the first state, ISO 8601 UTC"),
    "battery": (
        "",
        "capacity_param (its name), capacity_mAh, capacity_J (capacity_mAh * 3.6 C/mAh * the highest "
        "voltage), the energy rule; nulls where the log has no capacity parameter",
    ),
    "absent": ("", "state fields the log does not give (null on /telemetry/state)"),
    "notes": ("", "what the reader noticed (no capacity parameter, truncated, clock source)"),
    "truncated": ("", "the log ends inside a record"),
    "versions": ("", "software versions of the import"),
}
#: Fields of ``/telemetry/battery`` -> (unit, description).
BATTERY_DOCS: Final[Mapping[str, tuple[str, str]]] = {
    "t": ("s", "vehicle time, UNIX seconds"),
    "voltage": ("V", "pack voltage"),
    "current": ("A", "current out of the pack (positive discharging)"),
    "consumed": ("C", "charge consumed since boot, as the battery monitor counts it (1 mAh = 3.6 C)"),
    "remaining": ("-", "the autopilot's own remaining fraction (0-1)"),
    "capacity": ("C", "pack capacity from the capacity parameter (BATT_CAPACITY, BAT1_CAPACITY), or null"),
    "E": ("J", "energy left: voltage * (capacity - consumed), or null without a capacity"),
    "power": ("W", "battery power -voltage * current (positive charging)"),
}
_ENERGY_RULE: Final = "E = U (C - Q): measured voltage U times the capacity parameter C less the consumed charge Q"


class ImportError_(InputError):
    """An import could not be made (the log is unreadable, the output exists): one line."""


@dataclasses.dataclass(frozen=True)
class ImportResult:
    """What :func:`import_log` wrote.

    Attributes:
        source, out: the log and the MCAP written.  kind: the log's kind.
        states, frames, events, params: messages written of each.
        source_bytes, out_bytes: file sizes [bytes].  wall_s: wall time of the conversion [s].
        absent: state fields absent.  notes: the reader's notes.  truncated: the log ends
        inside a record.
    """

    source: pathlib.Path
    out: pathlib.Path
    kind: str
    states: int
    frames: int
    events: int
    params: int
    source_bytes: int
    out_bytes: int
    wall_s: float
    absent: tuple[str, ...]
    notes: tuple[str, ...]
    truncated: bool

    def as_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        d.update(source=str(self.source), out=str(self.out), absent=list(self.absent), notes=list(self.notes))
        return d


# ---------------------------------------------------------------------------------------- schemas
def _config_schema() -> Any:
    types_: dict[str, Mapping[str, Any]] = {
        "format": {"type": "string"},
        "kind": {"type": "string"},
        "time_base": {"type": "string"},
        "utc_at_boot": {"type": "number"},
        "t_start": {"type": "number"},
        "t_end": {"type": "number"},
        "t_start_utc": {"type": "string"},
        "truncated": {"type": "boolean"},
        "absent": {"type": "array", "items": {"type": "string"}},
        "notes": {"type": "array", "items": {"type": "string"}},
        "source": {
            "type": "object",
            "properties": {k: {"type": "string"} for k in ("name", "kind", "autopilot", "vehicle")}
            | {"size_bytes": {"type": "integer"}},
        },
        "aircraft": {"type": "string"},
        "site": {
            "type": "object",
            "properties": {
                k: {"type": "number"} for k in ("latitude_deg", "longitude_deg", "altitude_m", "utc_offset_h")
            }
            | {"from": {"type": "string"}},
        },
        "battery": {
            "type": "object",
            "properties": {
                "capacity_param": {"type": "string"},
                "capacity_mAh": {"type": "number"},
                "capacity_J": {"type": "number"},
                "rule": {"type": "string"},
            },
        },
        "versions": {"type": "object", "properties": {}, "additionalProperties": {"type": "string"}},
    }
    schema = tp.table_schema(
        "hale.ImportConfig",
        "What an imported autopilot log is: its source, station centre, "
        "clock, battery capacity and what it lacks (docs/recording.md, 'Importing autopilot logs').",
        IMPORT_CONFIG_DOCS,
        types_,
    )
    return TopicSchema(name="hale.ImportConfig", schema=MappingProxyType(schema))


def _params_schema(names: Any = ()) -> Any:
    """The parameters' schema: one number property per parameter name of the log."""
    schema = {
        "title": "hale.ImportedParams",
        "type": "object",
        "properties": {n: {"type": "number"} for n in sorted(names)},
        "description": "The autopilot's parameters as its log holds them (name -> the last value; units as the "
        "autopilot defines them).",
        "additionalProperties": {"type": "number"},
    }
    return TopicSchema(name="hale.ImportedParams", schema=MappingProxyType(schema))


def _battery_schema() -> Any:
    schema = tp.table_schema(
        "hale.Battery",
        "The battery as the autopilot's monitor reports it (SI).",
        BATTERY_DOCS,
        {k: {"type": "number"} for k in BATTERY_DOCS},
    )
    return TopicSchema(name="hale.Battery", schema=MappingProxyType(schema))


# ---------------------------------------------------------------------------------------- writing
def import_record(log: SourceLog) -> dict[str, Any]:
    """The ``/config`` of an import (:data:`IMPORT_CONFIG_DOCS`)."""
    assert log.home is not None
    lat, lon, alt = log.home
    cap_j = log.capacity_J
    return {
        "format": IMPORT_FORMAT,
        "kind": "import",
        "source": {
            "name": log.path.name,
            "kind": log.kind,
            "size_bytes": log.path.stat().st_size,
            "autopilot": log.autopilot,
            "vehicle": log.vehicle,
        },
        "aircraft": None,
        "site": {
            "latitude_deg": lat,
            "longitude_deg": lon,
            "altitude_m": alt,
            "utc_offset_h": float(round(lon / 15.0)),
            "from": log.home_from,
        },
        "time_base": log.time_base,
        "utc_at_boot": log.utc_at_boot,
        "t_start": log.states[0]["t"],
        "t_end": log.states[-1]["t"],
        "t_start_utc": utc_iso(log.states[0]["t"]),
        "battery": {
            "capacity_param": log.capacity_param or None,
            "capacity_mAh": log.capacity_mAh,
            "capacity_J": cap_j,
            "rule": _ENERGY_RULE,
        },
        "absent": sorted(set(log.absent) | set(ABSENT_ALWAYS)),
        "notes": list(log.notes),
        "truncated": log.truncated,
        "versions": version_metadata(),
    }


def import_log(src: pathlib.Path | str, out: pathlib.Path | str, *, overwrite: bool = False) -> ImportResult:
    """Convert an autopilot log into an MCAP recording (module docstring).

    Raises:
        ImportError_: the log cannot be read, or ``out`` exists (without ``overwrite``) or
            cannot be written.
    """
    from gcs_planner.log.writer import Recorder, RecorderError

    t0 = time.monotonic()
    src, out = pathlib.Path(src), pathlib.Path(out)
    try:
        with contextlib.redirect_stderr(io.StringIO()) as noise:  # pymavlink prints skipped bytes
            log = read_log(src)
    except LogReadError as exc:
        raise ImportError_(str(exc)) from None
    skipped = [ln for ln in noise.getvalue().splitlines() if ln.strip()]
    if skipped:
        log.notes.append(f"the reader skipped unreadable data {len(skipped)} times ({skipped[0][:80]})")
    if out.exists() and not overwrite:
        raise ImportError_(f"{out} already exists; give --force to replace it")
    tmp = out.with_name(out.name + ".partial")
    config = import_record(log)
    t_first = log.states[0]["t"]
    try:
        with Recorder(tmp, dialect="ardupilotmega", overwrite=True, flush_period_s=3600.0) as rec:
            rec._write_json(tp.CONFIG_TOPIC, _config_schema(), _json(config), t_first, None)  # its own schema
            rec._write_json(tp.PARAMS_TOPIC, _params_schema(log.params), _json(log.params), t_first, None)
            battery_schema = _battery_schema()
            for b in log.battery:
                rec._write_json(BATTERY_TOPIC, battery_schema, _json(b), b["t"], None)
            for st, (t, lat, lon, alt) in zip(log.states, log.locations):
                rec.write(tp.STATE_TOPIC, st, t)
                rec.write_location(lat, lon, alt, t, frame_id="wgs84")
            for t, kind, text, severity, data in log.events:
                rec.write(tp.EVENT_TOPIC, {"kind": kind, "text": text, "severity": severity, "data": data}, t)
            for t, wall_ns, frame, direction in log.frames:
                rec.write_frame(direction, frame, t, wall_ns)  # type: ignore[arg-type]
        tmp.replace(out)
    except (RecorderError, OSError) as exc:
        tmp.unlink(missing_ok=True)
        raise ImportError_(f"cannot write {out}: {exc}") from None
    return ImportResult(
        source=src,
        out=out,
        kind=log.kind,
        states=len(log.states),
        frames=len(log.frames),
        events=len(log.events),
        params=len(log.params),
        source_bytes=src.stat().st_size,
        out_bytes=out.stat().st_size,
        wall_s=time.monotonic() - t0,
        absent=tuple(config["absent"]),
        notes=tuple(log.notes),
        truncated=log.truncated,
    )


def _json(payload: Any) -> bytes:
    """Compact JSON; a float that is not finite as null (the recording's rule)."""
    return json.dumps(_nulls(payload), allow_nan=False, separators=(",", ":")).encode()


def _nulls(obj: Any) -> Any:
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, Mapping):
        return {k: _nulls(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_nulls(v) for v in obj]
    return obj


# ---------------------------------------------------------------------------------------- reading back
def is_import(config: Any) -> bool:
    """The ``/config`` payload is an import's (:data:`IMPORT_FORMAT`)."""
    return isinstance(config, Mapping) and config.get("kind") == "import" and config.get("format") == IMPORT_FORMAT


def aircraft_for_import(config: Mapping[str, Any], aircraft: str, radius: float | None, where: str) -> tuple[Any, Any]:
    """The aircraft and station a forecast from an import flies: the aircraft preset or TOML
    file ``aircraft`` with its site moved to the import's home (the states' x, y are about it),
    the station radius ``radius`` [m] or the aircraft's.

    Raises:
        ConfigError: the aircraft or the radius is refused.
    """
    from gcs_planner.planning_config import StationOverride
    from sitl_aircraft.params import apply_overrides, load_params

    site = config["site"]
    params = load_params(aircraft)
    params = apply_overrides(
        params,
        {
            "site.latitude_deg": float(site["latitude_deg"]),
            "site.longitude_deg": float(site["longitude_deg"]),
            "site.utc_offset_h": float(site.get("utc_offset_h") or 0.0),
        },
    )
    return params, StationOverride(radius=radius or 0.0).resolve(params)


def energy_from_battery(reader: Any, t: float, capacity_J: float) -> tuple[float, str] | None:
    """The battery energy [J] at vehicle time ``t`` [s] of an import whose log has no pack
    capacity parameter, with ``capacity_J`` [J] (an aircraft's battery) as the capacity: the
    same rule E = U (C - Q), the charge C = capacity_J / the highest voltage of the log [C], U and
    Q the newest ``/telemetry/battery`` sample at or before ``t``; None without such a sample."""
    rows = []
    for msg in reader.iter_messages([BATTERY_TOPIC]):
        try:
            b = json.loads(msg.data)
        except ValueError:
            continue
        if isinstance(b, dict) and all(isinstance(b.get(k), (int, float)) for k in ("t", "voltage", "consumed")):
            rows.append(b)
    if not rows:
        return None
    u_max = max(float(b["voltage"]) for b in rows)
    before = [b for b in rows if b["t"] <= t + 1e-6]
    if not before or u_max <= 0.0:
        return None
    b = max(before, key=lambda r: r["t"])
    charge = capacity_J / u_max
    e = max(0.0, float(b["voltage"]) * (charge - float(b["consumed"])))
    return e, (
        f"battery {e / 1e3:.1f} kJ = {b['voltage']:.2f} V x ({charge / _MAH_C:.0f} - {b['consumed'] / _MAH_C:.0f} "
        "mAh), the capacity the aircraft's (the log has no capacity parameter)"
    )


_MAH_C: Final = 3.6  # C per mAh


# ---------------------------------------------------------------------------------------- the tools' input
_CACHE: dict[tuple[str, int, int], pathlib.Path] = {}
_TMP: list[pathlib.Path] = []


def _tmpdir() -> pathlib.Path:
    if not _TMP:
        d = pathlib.Path(tempfile.mkdtemp(prefix="gcs-planner-import-"))
        _TMP.append(d)
        atexit.register(shutil.rmtree, d, True)
    return _TMP[0]


#: Imports kept in the cache at most (the ones used least recently go first).
KEPT_IMPORTS: Final = 16
_MCAP_END: Final = b"\x89MCAP0\r\n"


def _kept_import(p: pathlib.Path) -> pathlib.Path | None:
    """Where the import of the log ``p`` is kept (:func:`gcs_planner.cache.cache_dir`,
    ``imports/``), named by a hash of everything it is made of: the log's bytes, the source of
    the recording package that reads and writes it, and the versions of the log readers; None
    when the log cannot be read."""
    from importlib import metadata

    from gcs_planner.cache import cache_dir
    from sitl_aircraft.disk_cache import source_digest

    h = hashlib.sha256()
    try:
        with open(p, "rb") as f:
            h.update(hashlib.file_digest(f, "sha256").digest())
    except OSError:
        return None
    h.update(source_digest(pathlib.Path(__file__).parent.glob("*.py")).encode())
    for dist in ("pymavlink", "pyulog", "mcap"):
        with contextlib.suppress(metadata.PackageNotFoundError):
            h.update(f"{dist}={metadata.version(dist)}".encode())
    return cache_dir() / "imports" / f"{h.hexdigest()[:32]}" / f"{p.name}.mcap"


def _whole(mcap: pathlib.Path) -> bool:
    """``mcap`` is there and ends as a whole MCAP file does."""
    try:
        with open(mcap, "rb") as f:
            f.seek(-len(_MCAP_END), 2)
            return f.read() == _MCAP_END
    except OSError:
        return False


def _prune(imports: pathlib.Path, keep: pathlib.Path) -> None:
    """Keep the :data:`KEPT_IMPORTS` imports used most recently (``keep`` among them)."""
    dirs = [d for d in imports.iterdir() if d.is_dir() and d != keep]
    with contextlib.suppress(OSError):
        dirs.sort(key=lambda d: d.stat().st_mtime, reverse=True)
    for d in dirs[KEPT_IMPORTS - 1 :]:
        shutil.rmtree(d, ignore_errors=True)


def _keep(mcap: pathlib.Path, kept: pathlib.Path) -> bool:
    """Copy the import ``mcap`` to ``kept`` (written aside and renamed: two commands at once
    write two files, a reader never sees half of one); False when the cache cannot be written."""
    part = None
    try:
        kept.parent.mkdir(parents=True, exist_ok=True)
        fd, part = tempfile.mkstemp(dir=kept.parent, suffix=".partial")
        os.close(fd)
        shutil.copyfile(mcap, part)
        os.replace(part, kept)
        _prune(kept.parent.parent, kept.parent)
        return True
    except OSError:
        if part is not None:
            pathlib.Path(part).unlink(missing_ok=True)
        return False


def as_recording(path: pathlib.Path | str, error: type[Exception] = ImportError_) -> pathlib.Path:
    """``path`` itself for an MCAP (or anything that is not an autopilot log: the recording
    reader says what is wrong with it); an autopilot log as an MCAP named ``<log name>.mcap``,
    imported once and kept for the next command (:func:`_kept_import`, at most
    :data:`KEPT_IMPORTS`; where the cache cannot be written, a temporary file removed at exit),
    with a line on stderr saying which.

    Raises:
        error: the log cannot be converted (one line).
    """
    p = pathlib.Path(path)
    if not p.is_file() or log_kind(p) is None:
        return p
    st = p.stat()
    key = (str(p.resolve()), st.st_size, st.st_mtime_ns)
    got = _CACHE.get(key)
    if got is not None and got.is_file():
        return got
    what = f"{p} ({LOG_KINDS[log_kind(p) or '']})"
    kept = _kept_import(p)
    if kept is not None and _whole(kept):
        with contextlib.suppress(OSError):
            os.utime(kept.parent)
        print(f"gcs-planner: {what} as imported before ({kept.parent})", file=sys.stderr, flush=True)
        _CACHE[key] = kept
        return kept
    out = _tmpdir() / f"{len(_CACHE):02d}" / f"{p.name}.mcap"
    out.parent.mkdir(parents=True, exist_ok=True)
    try:
        import_log(p, out, overwrite=True)
    except ImportError_ as exc:
        raise error(str(exc)) from None
    where = "once for this command"
    if kept is not None and _keep(out, kept):
        out, where = kept, f"and kept for the next command ({kept.parent})"
    print(
        f"gcs-planner: imported {what} {where}; gcs-planner import {p.name} -o OUT.mcap writes it where you want",
        file=sys.stderr,
        flush=True,
    )
    _CACHE[key] = out
    return out


# ---------------------------------------------------------------------------------------- cli
def _cmd_import(args: argparse.Namespace) -> int:
    out = args.output if args.output is not None else args.log.with_name(args.log.name + ".mcap")
    res = import_log(args.log, out, overwrite=args.force)
    if args.json:
        print(json.dumps(res.as_dict()))
        return 0
    print(
        f"imported {res.source} ({LOG_KINDS[res.kind]}) to {res.out}: {res.states} states, {res.events} events, "
        f"{res.params} parameters, {res.frames} MAVLink frames; {res.source_bytes / 1e6:.1f} MB -> "
        f"{res.out_bytes / 1e6:.1f} MB in {res.wall_s:.1f} s"
    )
    print(f"  absent (null on /telemetry/state): {', '.join(res.absent)}")
    for note in res.notes:
        print(f"  note: {note}")
    return 0


def add_cli(add: Callable[[str, Callable[[argparse.Namespace], int], str], argparse.ArgumentParser]) -> None:
    """Register ``import LOG -o OUT.mcap``; the handler raises :class:`ImportError_` on bad input."""
    sp = add(
        "import",
        _cmd_import,
        "Convert an ArduPilot tlog / DataFlash log (.BIN, .log) or a PX4 ULog (.ulg) "
        "into an MCAP recording with the standard channels",
    )
    sp.add_argument("log", type=pathlib.Path, metavar="LOG", help="the autopilot's log (.tlog, .BIN, .log, .ulg)")
    sp.add_argument(
        "-o",
        "--output",
        type=pathlib.Path,
        default=None,
        metavar="OUT.mcap",
        help="the recording to write (default: LOG.mcap beside the log)",
    )
    sp.add_argument("--force", action="store_true", help="replace OUT.mcap if it exists")
    sp.add_argument("--json", action="store_true", help="print one JSON object")

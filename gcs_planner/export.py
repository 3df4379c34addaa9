"""Recordings as tables and telemetry logs: the flight loader, tlog and CSV export.

This module holds the one reader every downstream tool (``replay``, ``report``, ``export``) uses:
:func:`load_flight` decodes a recording (complete or truncated, see
:mod:`gcs_planner.recording`) into a :class:`Flight` of numpy arrays in SI units, sorted by
vehicle time, with the vehicle's values (battery capacity, mass, altitude band, station, site,
solar input) taken from the recorded ``/config`` (:mod:`gcs_planner.run_config`): no preset or
aircraft file is read.  Only an older recording without a full ``/config`` falls back to the
preset its ``/config`` names (else ``martin2018``), with a warning saying what is assumed.

Exports:

* :func:`export_tlog`: the raw MAVLink frames as a standard telemetry log (``.tlog``): each record
  is an 8-byte big-endian timestamp in microseconds since the UNIX epoch (the recorded vehicle
  time) followed by the frame bytes, as MAVProxy writes them. ``pymavlink.mavutil`` and
  MAVExplorer read it.
* :func:`export_csv`: one CSV per JSON topic (``states.csv``, ``plans.csv`` with one row per plan,
  ``solves.csv``, ``events.csv``, ``location.csv``, and flattened other topics such as
  ``config.csv``); the header line names every column with its unit, e.g. ``h [m]``.

Times are vehicle time (UNIX seconds of the simulated UTC clock) unless a column says ``wall``.
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import json
import math
import operator
import pathlib
import struct
import sys
import time
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from typing import IO, Any, Final

import numpy as np

from . import topics as tp
from .recorder import DOWNLINK_TOPIC, LOCATION_TOPIC, UPLINK_TOPIC
from .recording import RecordedMessage, RecordingError, RecordingReader, open_recording

__all__ = [
    "ExportError",
    "Flight",
    "Progress",
    "STATE_UNITS",
    "VehicleInfo",
    "add_cli",
    "export_csv",
    "export_tlog",
    "iter_frames",
    "load_flight",
    "open_checked",
    "sun_vectors",
    "sunsets",
]

#: Unit of every :class:`~gcs_planner.topics.VehicleState` field (CSV headers, plots), from
#: the field documentation in :mod:`gcs_planner.topics` (flags and text have none).
STATE_UNITS: Final[Mapping[str, str]] = {
    f.name: tp.field_unit(tp.VehicleState, f.name) for f in dataclasses.fields(tp.VehicleState)
}
_SOLVE_UNITS: Final[Mapping[str, str]] = {
    f.name: ("s wall" if f.name in ("solve_s", "total_s") else tp.field_unit(tp.SolveRecord, f.name))
    for f in dataclasses.fields(tp.SolveRecord)
}
#: Earth radius used for the local tangent-plane conversion north/east <-> lat/lon [m].
EARTH_RADIUS_M: Final = 6_371_008.8
_TLOG_STAMP: Final = struct.Struct(">Q")
_FRAME_DIRECTIONS: Final[Mapping[str, str]] = {"downlink": DOWNLINK_TOPIC, "uplink": UPLINK_TOPIC}


class ExportError(Exception):
    """An export could not be made: the message names the file and the reason."""


# ---------------------------------------------------------------------------------------- progress
class Progress:
    """A one-line progress indicator on a text stream (stderr by default), rate-limited.

    Args:
        what: what is being done, e.g. ``"reading run.mcap"``.
        total: the amount of work (any unit, e.g. messages); 0 if unknown.
        enabled: write nothing when False.
        stream: where to write; ``sys.stderr`` if None.
        min_interval_s: least wall time between two updates [s].
    """

    def __init__(
        self,
        what: str,
        total: int = 0,
        *,
        enabled: bool = True,
        stream: IO[str] | None = None,
        min_interval_s: float = 0.5,
    ) -> None:
        self.what = what
        self.total = int(total)
        self.enabled = bool(enabled)
        self._stream = stream
        self._min_interval_s = float(min_interval_s)
        self._last = -math.inf
        self._last_plain = -math.inf
        self._shown = False
        self._start = time.monotonic()

    def update(self, done: int, extra: str = "", *, force: bool = False) -> None:
        """Show ``done`` out of ``total`` (and ``extra``) unless the last update was too recent."""
        if not self.enabled:
            return
        now = time.monotonic()
        if not force and now - self._last < self._min_interval_s:
            return
        self._last = now
        stream = self._stream if self._stream is not None else sys.stderr
        if self.total > 0:
            pct = min(100.0, 100.0 * done / self.total)
            text = f"{self.what}: {done}/{self.total} ({pct:5.1f} %)"
        else:
            text = f"{self.what}: {done}"
        if extra:
            text += f"  {extra}"
        if _isatty(stream):
            stream.write(f"\r{text}\x1b[K")
        elif now - self._last_plain >= 5.0:  # a log file: a plain line every 5 s at most
            stream.write(text + "\n")
            self._last_plain = now
        stream.flush()
        self._shown = True

    def done(self, extra: str = "") -> None:
        """Finish the line (only if something was shown), with the elapsed wall time."""
        if not self.enabled or not self._shown:
            return
        stream = self._stream if self._stream is not None else sys.stderr
        elapsed = time.monotonic() - self._start
        text = f"{self.what}: done in {elapsed:.1f} s{'  ' + extra if extra else ''}"
        stream.write(f"\r{text}\x1b[K\n" if _isatty(stream) else text + "\n")
        stream.flush()


def _isatty(stream: IO[str]) -> bool:
    try:
        return bool(stream.isatty())
    except (AttributeError, ValueError):  # no isatty, or a closed stream
        return False


# ---------------------------------------------------------------------------------------- the flight
@dataclasses.dataclass(frozen=True)
class VehicleInfo:
    """What the plots need to know about the vehicle and the station (SI units).

    Attributes:
        latitude_deg, longitude_deg: station centre (origin of the north-east-up frame) [deg].
        station_radius: soft station-keeping radius [m]; station_radius_hard: hard radius [m].
        h_min, h_max: altitude band [m]; h_min is also the reference of the potential energy.
        mass: total mass [kg]; g: gravitational acceleration [m/s^2].
        capacity: battery capacity [J]; payload_power: payload power [W] (0 if unknown).
        source: where the values came from (``"/config vehicle_params (name)"``; for an older
            recording ``"assumed preset martin2018"``, with ``/config`` or ``/params`` where
            they gave explicit values).
        solar: the vehicle's solar input (:class:`~sitl_aircraft.params.SolarInput`).
    """

    latitude_deg: float
    longitude_deg: float
    station_radius: float
    station_radius_hard: float
    h_min: float
    h_max: float
    mass: float
    g: float
    capacity: float
    payload_power: float
    source: str
    utc_offset_h: float = 0.0
    solar: Any = None  # sitl_aircraft.params.SolarInput of the vehicle

    def latlon(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """North ``x`` and east ``y`` [m] of the station to latitude and longitude [deg]
        (local tangent plane; error well below a metre within tens of km)."""
        lat0 = math.radians(self.latitude_deg)
        lat = self.latitude_deg + np.degrees(np.asarray(x, dtype=float) / EARTH_RADIUS_M)
        lon = self.longitude_deg + np.degrees(
            np.asarray(y, dtype=float) / (EARTH_RADIUS_M * math.cos(lat0))
        )
        return lat, lon


@dataclasses.dataclass(frozen=True)
class Flight:
    """A decoded recording. Arrays are sorted by vehicle time.

    Attributes:
        path: the recording.
        planner, season: from ``/config`` (keys ``planner`` and ``season``), else guessed from the
            file name, else ``""``.
        config, params: the last ``/config`` and ``/params`` payloads (``{}`` if absent).
        summary: the last ``/summary`` payload, or None.
        vehicle: station and vehicle data (see :class:`VehicleInfo`).
        states: VehicleState field -> array over the states (float, int or bool; ``mode`` is a
            string array); ``states["t"]`` is the vehicle time [s since the UNIX epoch].
        plans: (log time [s], PlanRecord) in vehicle-time order.
        solves: (log time [s], SolveRecord) in vehicle-time order.
        events: (log time [s], EventRecord) in vehicle-time order.
        truncated: the file had no intact footer (only its readable part was decoded).
        stop_reason: why reading a truncated file stopped, or None.
        skipped: payloads that could not be decoded (malformed JSON or missing fields).
        topics: topic -> number of readable messages.
        recorded: the validated ``/config``
            (:class:`~gcs_planner.run_config.RecordedConfig`), None for an older recording.
    """

    path: pathlib.Path
    planner: str
    season: str
    config: Mapping[str, Any]
    params: Mapping[str, Any]
    summary: Mapping[str, Any] | None
    vehicle: VehicleInfo
    states: Mapping[str, np.ndarray]
    plans: Sequence[tuple[float, tp.PlanRecord]]
    solves: Sequence[tuple[float, tp.SolveRecord]]
    events: Sequence[tuple[float, tp.EventRecord]]
    truncated: bool
    stop_reason: str | None
    skipped: int
    topics: Mapping[str, int]
    recorded: Any = None

    @property
    def label(self) -> str:
        """``"<planner> <season>"`` (what legends show), or the file name."""
        text = " ".join(s for s in (self.planner, self.season) if s)
        return text or self.path.stem

    @property
    def n_states(self) -> int:
        """Number of decoded states."""
        return int(self.states["t"].size)

    @property
    def t(self) -> np.ndarray:
        """Vehicle time of the states [s since the UNIX epoch]."""
        return self.states["t"]

    @property
    def hours(self) -> np.ndarray:
        """Vehicle time of the states since the first state [h]."""
        t = self.states["t"]
        return (t - t[0]) / 3600.0 if t.size else t

    @property
    def total_energy(self) -> np.ndarray:
        """Battery plus potential energy above h_min, E + m g (h - h_min) [J] (eqs. 25-26)."""
        v = self.vehicle
        return self.states["E"] + v.mass * v.g * (self.states["h"] - v.h_min)

    @property
    def soc(self) -> np.ndarray:
        """Battery state of charge E / capacity [-] (capacity from the recorded aircraft)."""
        return self.states["E"] / self.vehicle.capacity

    @property
    def radius(self) -> np.ndarray:
        """Horizontal distance from the station centre [m]."""
        return np.hypot(self.states["x"], self.states["y"])


def open_checked(
    path: pathlib.Path | str, error: type[Exception] = ExportError
) -> RecordingReader:
    """Open a recording, turning every problem into ``error`` with an actionable message.

    Raises:
        error: the file is missing, not a file, empty or not MCAP, or unreadable.
    """
    p = pathlib.Path(path)
    if not p.exists():
        raise error(f"recording {p} does not exist")
    if not p.is_file():
        raise error(f"recording {p} is not a file")
    try:
        return open_recording(p)
    except RecordingError as exc:
        raise error(f"cannot read {p}: {exc}") from exc


def iter_frames(
    reader: RecordingReader,
    directions: Iterable[str] = ("downlink",),
    error: type[Exception] = ExportError,
) -> Iterator[RecordedMessage]:
    """The raw MAVLink frames of the given directions (``"downlink"``, ``"uplink"``), file order.

    Raises:
        error: an unknown direction, or a corrupt chunk in a complete file.
    """
    wanted = []
    for d in directions:
        if d not in _FRAME_DIRECTIONS:
            raise error(f"unknown frame direction {d!r}; use 'downlink' or 'uplink'")
        wanted.append(_FRAME_DIRECTIONS[d])
    try:
        yield from reader.iter_messages(wanted)
    except RecordingError as exc:
        raise error(str(exc)) from exc


_STATE_FIELDS: Final = tuple(f.name for f in dataclasses.fields(tp.VehicleState))
_STATE_TYPES: Final = {f.name: f.type for f in dataclasses.fields(tp.VehicleState)}
_SEASONS: Final = ("winter", "spring", "summer", "fall")
_PLANNERS: Final = ("state-machine", "nmpc", "orbit")


def _guess_from_name(stem: str, choices: Sequence[str]) -> str:
    low = stem.lower().replace("_", "-")
    for c in choices:
        if c in low:
            return c
    return ""


def _leaves(obj: Any, out: dict[str, Any] | None = None) -> dict[str, Any]:
    """Leaf key -> value of nested mappings, breadth-first (a shallower key wins)."""
    out = {} if out is None else out
    queue: list[Any] = [obj]
    while queue:
        cur = queue.pop(0)
        if not isinstance(cur, Mapping):
            continue
        for k, v in cur.items():
            if isinstance(v, Mapping):
                queue.append(v)
            elif isinstance(k, str) and k not in out:
                out[k] = v
    return out


def _vehicle_info(
    config: Mapping[str, Any] | None, params: Mapping[str, Any], where: str,
    error: type[Exception] = ExportError,
) -> tuple[VehicleInfo, Any]:
    """The station and vehicle data of a recording, and its validated ``/config``
    (:class:`~gcs_planner.run_config.RecordedConfig`, None for an older recording).

    From the recorded ``/config`` (``vehicle_params``, the station flown): no preset or
    aircraft file is read.  Only an older recording without a full ``/config`` falls back, with
    a warning naming what it assumes, to the aircraft its ``/config`` names (else
    ``martin2018``), overridden by explicit keys found at any depth of ``/config`` and
    ``/params`` (``latitude_deg``, ``h_min``, ``capacity``, ...) as before.

    Raises:
        error: the ``/config`` is a full record but invalid (one line naming the key).
    """
    from .run_config import RunConfigError, vehicle_params_of

    try:
        base, source, rc = vehicle_params_of(config or None, where)
    except RunConfigError as exc:
        raise error(str(exc)) from None
    radius, radius_hard = (rc.station_radii() if rc is not None else
                           (base.limits.station_radius, base.limits.station_radius_hard))
    values: dict[str, float] = {
        "latitude_deg": base.site.latitude_deg,
        "longitude_deg": base.site.longitude_deg,
        "utc_offset_h": base.site.utc_offset_h,
        "station_radius": radius,
        "station_radius_hard": radius_hard,
        "h_min": base.limits.h_min,
        "h_max": base.limits.h_max,
        "mass": base.mass,
        "g": base.atmosphere.g,
        "capacity": base.battery.capacity,
        "payload_power": base.propulsion.payload_power,
    }
    if rc is not None:
        return VehicleInfo(source=source, solar=base.solar, **values), rc
    config = config or {}
    aircraft = config.get("aircraft")
    found_in: list[str] = []
    sources: list[tuple[str, Mapping[str, Any]]] = [("/config", config)]
    if isinstance(aircraft, Mapping):
        sources.append(("/config aircraft", aircraft))
    sources.append(("/params", params))
    for name, payload in sources:
        leaves = _leaves(payload)
        # battery mass and the aircraft's mass share the key "mass": take the top-level one
        top_mass = payload.get("mass") if isinstance(payload, Mapping) else None
        battery = payload.get("battery") if isinstance(payload, Mapping) else None
        hit = False
        for key in values:
            v = top_mass if key == "mass" else leaves.get(key)
            if isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v):
                values[key] = float(v)
                hit = True
        if isinstance(battery, Mapping):
            bm, se = battery.get("mass"), battery.get("specific_energy_Wh_per_kg")
            if isinstance(bm, (int, float)) and isinstance(se, (int, float)):
                values["capacity"] = float(bm) * float(se) * 3600.0
                hit = True
        if hit:
            found_in.append(name)
    if found_in:
        source = " + ".join([*found_in, source])
    return VehicleInfo(source=source, solar=base.solar, **values), None


def _sorted_pairs(items: list[tuple[float, Any]]) -> list[tuple[float, Any]]:
    return sorted(items, key=operator.itemgetter(0))


def load_flight(
    path: pathlib.Path | str,
    *,
    error: type[Exception] = ExportError,
    progress: bool = False,
) -> Flight:
    """Decode a recording into a :class:`Flight` (one pass over the JSON topics).

    A truncated file is decoded up to where it ends (``Flight.truncated`` is set). Payloads
    that cannot be decoded are skipped and counted in ``Flight.skipped``.

    Args:
        path: the ``.mcap`` file.
        error: exception type raised on bad input (the caller's typed error).
        progress: show a progress line on stderr.

    Raises:
        error: the file is missing or not MCAP, or has no ``/telemetry/state`` message.
    """
    reader = open_checked(path, error)
    p = pathlib.Path(path)
    counts = reader.topics()
    wanted = (
        tp.STATE_TOPIC,
        tp.PLAN_TOPIC,
        tp.SOLVE_TOPIC,
        tp.EVENT_TOPIC,
        tp.CONFIG_TOPIC,
        tp.PARAMS_TOPIC,
        tp.SUMMARY_TOPIC,
    )
    total = sum(counts.get(t, 0) for t in wanted)
    bar = Progress(f"reading {p.name}", total, enabled=progress)
    columns: dict[str, list[Any]] = {name: [] for name in _STATE_FIELDS}
    plans: list[tuple[float, tp.PlanRecord]] = []
    solves: list[tuple[float, tp.SolveRecord]] = []
    events: list[tuple[float, tp.EventRecord]] = []
    config: Mapping[str, Any] | None = None
    params: Mapping[str, Any] = {}
    summary: Mapping[str, Any] | None = None
    skipped = 0
    getters = operator.attrgetter(*_STATE_FIELDS)
    appenders = [columns[name].append for name in _STATE_FIELDS]
    n = 0
    try:
        for msg in reader.iter_messages(wanted):
            n += 1
            if n % 4096 == 0:
                bar.update(n)
            try:
                data = json.loads(msg.data)
            except ValueError:
                skipped += 1
                continue
            if not isinstance(data, dict):
                skipped += 1
                continue
            t_log = msg.log_time_ns * 1e-9
            try:
                if msg.topic == tp.STATE_TOPIC:
                    data.setdefault("t", t_log)
                    state = tp.from_dict(tp.VehicleState, data)
                    for append, value in zip(appenders, getters(state)):
                        append(value)
                elif msg.topic == tp.PLAN_TOPIC:
                    plans.append((t_log, tp.from_dict(tp.PlanRecord, data)))
                elif msg.topic == tp.SOLVE_TOPIC:
                    solves.append((t_log, tp.from_dict(tp.SolveRecord, data)))
                elif msg.topic == tp.EVENT_TOPIC:
                    events.append((t_log, tp.from_dict(tp.EventRecord, data)))
                elif msg.topic == tp.CONFIG_TOPIC:
                    if config is None:  # the run's configuration: the first one
                        config = data
                elif msg.topic == tp.PARAMS_TOPIC:
                    params = data
                elif msg.topic == tp.SUMMARY_TOPIC:
                    summary = data
            except TypeError:  # a required field is missing or an unknown type
                skipped += 1
    except RecordingError as exc:
        raise error(f"cannot read {p}: {exc}") from exc
    bar.done()
    if not columns["t"]:
        raise error(
            f"recording {p} has no readable {tp.STATE_TOPIC} messages; nothing to show "
            f"(topics: {', '.join(sorted(counts)) or 'none'})"
        )
    states = _state_arrays(columns)
    vehicle, recorded = _vehicle_info(config, params, str(p), error)
    config = config or {}
    planner = str(config.get("planner") or "") or _guess_from_name(p.stem, _PLANNERS)
    season = str(config.get("season") or "") or _guess_from_name(p.stem, _SEASONS)
    return Flight(
        path=p,
        planner=planner,
        season=season,
        config=config,
        params=params,
        summary=summary,
        vehicle=vehicle,
        recorded=recorded,
        states=states,
        plans=_sorted_pairs(plans),
        solves=_sorted_pairs(solves),
        events=_sorted_pairs(events),
        truncated=reader.truncated,
        stop_reason=reader.stop_reason,
        skipped=skipped,
        topics=counts,
    )


def sun_vectors(flight: Flight, t: np.ndarray) -> np.ndarray | None:
    """Unit vectors toward the sun (east, north, up) at vehicle times ``t`` [s since the epoch]
    for the flight's station (pvlib SPA through :class:`sitl_aircraft.sun.SunTable`), shape
    (N, 3); None if pvlib is not installed or ``t`` is empty."""
    from sitl_aircraft.params import Site

    t = np.atleast_1d(np.asarray(t, dtype=float))
    if t.size == 0:
        return None
    try:
        from sitl_aircraft.sun import SunTable

        v = flight.vehicle
        site = Site(latitude_deg=v.latitude_deg, longitude_deg=v.longitude_deg,
                    utc_offset_h=v.utc_offset_h)
        table = SunTable.compute(site, _solar(flight), float(t.min()) - 120.0, float(t.max()) + 120.0)
    except ImportError:  # pvlib/pandas missing: no sun direction
        return None
    s = table.sample(t)
    return np.column_stack([np.asarray(s[1]), np.asarray(s[0]), np.asarray(s[2])])


def sunsets(flight: Flight) -> list[float]:
    """Sunset times [s since the epoch] within the flight (geometric zenith crossing 90 deg)."""
    try:
        from sitl_aircraft.params import Site
        from sitl_aircraft.sun import SunTable
    except ImportError:
        return []
    v = flight.vehicle
    site = Site(latitude_deg=v.latitude_deg, longitude_deg=v.longitude_deg,
                utc_offset_h=v.utc_offset_h)
    try:
        table = SunTable.compute(site, _solar(flight), float(flight.t[0]), float(flight.t[-1]))
    except ImportError:
        return []
    return table.crossings()[1]


def _solar(flight: Flight) -> Any:
    """The recorded solar input (the sun's direction does not depend on it; the table needs
    one).  A VehicleInfo made without one (by other code) gets the default preset's."""
    if flight.vehicle.solar is not None:
        return flight.vehicle.solar
    from sitl_aircraft.params import load_params

    return load_params("martin2018").solar


def _state_arrays(columns: Mapping[str, list[Any]]) -> dict[str, np.ndarray]:
    """Lists of state fields to arrays sorted by vehicle time (stable). None becomes NaN."""
    t = np.asarray(columns["t"], dtype=float)
    order = np.argsort(t, kind="stable")
    out: dict[str, np.ndarray] = {}
    for name, values in columns.items():
        kind = _STATE_TYPES[name]
        if kind in ("str", str):
            arr = np.asarray([str(v) for v in values], dtype=object)
        elif kind in ("bool", bool):
            arr = np.asarray([bool(v) for v in values], dtype=bool)
        elif kind in ("int", int):
            arr = np.asarray([int(v) if v is not None else -1 for v in values], dtype=np.int64)
        else:
            arr = np.asarray([np.nan if v is None else v for v in values], dtype=float)
        out[name] = arr[order]
    return out


# ---------------------------------------------------------------------------------------- tlog
def export_tlog(
    path: pathlib.Path | str,
    out: pathlib.Path | str,
    *,
    directions: Iterable[str] = ("downlink", "uplink"),
    progress: bool = False,
) -> int:
    """Write the recorded raw MAVLink frames as a ``.tlog`` (MAVProxy's telemetry log format).

    Each record is the frame's vehicle time as an unsigned 64-bit big-endian integer of
    microseconds since the UNIX epoch, followed by the frame bytes. Frames are written in
    recording (arrival) order, both directions by default, as MAVProxy logs them.

    Args:
        path: the ``.mcap`` recording (a truncated one is exported up to where it ends).
        out: the ``.tlog`` to write (replaced if it exists; written to ``out.partial`` first).
        directions: which frame channels to include.
        progress: show a progress line on stderr.

    Returns:
        The number of frames written.

    Raises:
        ExportError: bad input, no frames in the recording, or the output cannot be written.
    """
    reader = open_checked(path, ExportError)
    directions = tuple(directions)
    total = sum(reader.topics().get(_FRAME_DIRECTIONS.get(d, ""), 0) for d in directions)
    out_path = pathlib.Path(out)
    tmp = out_path.with_name(out_path.name + ".partial")
    bar = Progress(f"tlog {out_path.name}", total, enabled=progress)
    n = 0
    try:
        out_path.parent.mkdir(parents=True, exist_ok=True)
        with open(tmp, "wb") as f:
            for msg in iter_frames(reader, directions, ExportError):
                f.write(_TLOG_STAMP.pack(msg.log_time_ns // 1000))
                f.write(msg.data)
                n += 1
                if n % 8192 == 0:
                    bar.update(n)
        if n == 0:
            tmp.unlink(missing_ok=True)
            raise ExportError(
                f"recording {reader.path} has no MAVLink frames on "
                f"{', '.join(_FRAME_DIRECTIONS[d] for d in directions)}; no tlog written"
            )
        tmp.replace(out_path)
    except OSError as exc:
        tmp.unlink(missing_ok=True)
        raise ExportError(f"cannot write {out_path}: {exc}") from exc
    bar.done(f"{n} frames")
    return n


# ---------------------------------------------------------------------------------------- csv
def _fmt(v: Any) -> Any:
    """A CSV cell: floats with full precision (NaN as empty), dicts/lists as JSON."""
    if v is None:
        return ""
    if isinstance(v, (float, np.floating)):
        return "" if not math.isfinite(float(v)) else repr(float(v))
    if isinstance(v, (dict, list)):
        return json.dumps(v, separators=(",", ":"))
    if isinstance(v, np.generic):
        return v.item()
    return v


def _header(name: str, unit: str) -> str:
    return f"{name} [{unit}]" if unit else name


def _write_csv(path: pathlib.Path, header: Sequence[str], rows: Iterable[Sequence[Any]]) -> None:
    with open(path, "w", newline="", encoding="utf-8") as f:
        w = csv.writer(f)
        w.writerow(header)
        for row in rows:
            w.writerow([_fmt(v) for v in row])


def _flatten(obj: Any, prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    if isinstance(obj, Mapping):
        for k, v in obj.items():
            key = f"{prefix}.{k}" if prefix else str(k)
            if isinstance(v, Mapping):
                out.update(_flatten(v, key))
            else:
                out[key] = v
    return out


def _plan_row(t_log: float, plan: tp.PlanRecord) -> list[Any]:
    st = np.asarray(plan.states, dtype=float) if plan.states else np.zeros((0, 7))
    ct = np.asarray(plan.controls, dtype=float) if plan.controls else np.zeros((0, 4))
    if st.ndim != 2 or st.shape[1] < 7:
        st = np.full((0, 7), np.nan)
    if ct.ndim != 2 or ct.shape[1] < 4:
        ct = np.full((0, 4), np.nan)
    first = st[0] if len(st) else np.full(7, np.nan)
    last = st[-1] if len(st) else np.full(7, np.nan)
    r = np.hypot(st[:, 0], st[:, 1]) if len(st) else np.array([np.nan])

    def stat(a: np.ndarray, fn: Callable[[np.ndarray], Any]) -> float:
        return float(fn(a)) if a.size else math.nan

    return [
        t_log,
        plan.plan_id,
        plan.planner,
        plan.t0,
        plan.dt,
        plan.next_due,
        len(st),
        len(ct),
        (len(ct) * plan.dt) if len(ct) else math.nan,
        plan.predicted_E_end,
        plan.wall_solve_s,
        *first[:3],
        first[6],
        *last[:3],
        last[6],
        stat(r, np.max),
        stat(st[:, 2], np.min),
        stat(st[:, 2], np.max),
        stat(ct[:, 0], np.mean),
        stat(np.degrees(ct[:, 1]), np.mean),
        stat(np.degrees(np.abs(ct[:, 2])), np.max),
    ]


_PLAN_HEADER: Final = [
    ("log_time", "s"),
    ("plan_id", "-"),
    ("planner", ""),
    ("t0", "s"),
    ("dt", "s"),
    ("next_due", "s"),
    ("n_states", "-"),
    ("n_controls", "-"),
    ("horizon", "s"),
    ("predicted_E_end", "J"),
    ("wall_solve", "s wall"),
    ("x_start", "m"),
    ("y_start", "m"),
    ("h_start", "m"),
    ("E_start", "J"),
    ("x_end", "m"),
    ("y_end", "m"),
    ("h_end", "m"),
    ("E_end", "J"),
    ("radius_max", "m"),
    ("h_min", "m"),
    ("h_max", "m"),
    ("thrust_mean", "N"),
    ("alpha_mean", "deg"),
    ("bank_abs_max", "deg"),
]


def export_csv(
    path: pathlib.Path | str, out_dir: pathlib.Path | str, *, progress: bool = False
) -> list[pathlib.Path]:
    """Write one CSV per JSON topic of a recording into ``out_dir``.

    Files: ``states.csv`` (every VehicleState field plus ``total_energy [J]`` and the state of
    charge ``soc [-]`` against the recorded battery capacity), ``plans.csv`` (one
    row per plan: times, horizon length, first/last predicted state, extremes and mean controls),
    ``solves.csv``, ``events.csv`` (``data`` as JSON), ``location.csv`` (if recorded), and for any
    other JSON topic (``/config``, ``/params``, ``/summary``, ...) a CSV of its flattened keys
    (``battery.mass``), one row per message. The header names each column with its unit in
    brackets; times are vehicle time [s since the UNIX epoch].

    Returns:
        The files written.

    Raises:
        ExportError: bad input, no states in the recording, or ``out_dir`` cannot be written.
    """
    flight = load_flight(path, error=ExportError, progress=progress)
    out = pathlib.Path(out_dir)
    written: list[pathlib.Path] = []
    try:
        out.mkdir(parents=True, exist_ok=True)
        s = flight.states
        names = list(_STATE_FIELDS)
        header = [_header(n, STATE_UNITS.get(n, "")) for n in names] + ["total_energy [J]",
                                                                         "soc [-]"]
        te = flight.total_energy
        soc = flight.soc
        cols = [s[n] for n in names]
        rows = (
            [c[i] for c in cols] + [te[i], soc[i]]
            for i in range(flight.n_states)
        )
        _write_csv(out / "states.csv", header, rows)
        written.append(out / "states.csv")

        _write_csv(
            out / "plans.csv",
            [_header(n, u) for n, u in _PLAN_HEADER],
            (_plan_row(t, p) for t, p in flight.plans),
        )
        written.append(out / "plans.csv")

        solve_fields = [f.name for f in dataclasses.fields(tp.SolveRecord)]
        _write_csv(
            out / "solves.csv",
            ["log_time [s]"] + [_header(n, _SOLVE_UNITS.get(n, "")) for n in solve_fields],
            ([t] + [getattr(r, n) for n in solve_fields] for t, r in flight.solves),
        )
        written.append(out / "solves.csv")

        _write_csv(
            out / "events.csv",
            ["log_time [s]", "kind", "severity", "text", "data [json]"],
            ([t, e.kind, e.severity, e.text, e.data] for t, e in flight.events),
        )
        written.append(out / "events.csv")

        written.extend(_export_other_topics(flight, out))
    except OSError as exc:
        raise ExportError(f"cannot write CSV files to {out}: {exc}") from exc
    return written


def _export_other_topics(flight: Flight, out: pathlib.Path) -> list[pathlib.Path]:
    """location.csv and flattened CSVs of the JSON topics that have no table of their own."""
    done = {tp.STATE_TOPIC, tp.PLAN_TOPIC, tp.SOLVE_TOPIC, tp.EVENT_TOPIC, DOWNLINK_TOPIC,
            UPLINK_TOPIC}
    others = [t for t in flight.topics if t not in done]
    if not others:
        return []
    reader = open_checked(flight.path, ExportError)
    rows: dict[str, list[tuple[float, dict[str, Any]]]] = {t: [] for t in others}
    channels = reader.channels()
    json_topics = [t for t in others if channels.get(t) and channels[t].message_encoding == "json"]
    try:
        for msg in reader.iter_messages(json_topics):
            try:
                data = json.loads(msg.data)
            except ValueError:
                continue
            rows[msg.topic].append((msg.log_time_ns * 1e-9, _flatten(data)))
    except RecordingError as exc:
        raise ExportError(f"cannot read {flight.path}: {exc}") from exc
    written = []
    for topic in json_topics:
        if not rows[topic]:
            continue
        if topic == LOCATION_TOPIC:
            name = "location.csv"
            header = ["log_time [s]", "latitude [deg]", "longitude [deg]", "altitude [m]"]
            body = (
                [t, d.get("latitude"), d.get("longitude"), d.get("altitude")]
                for t, d in rows[topic]
            )
        else:
            name = topic.strip("/").replace("/", "_") + ".csv"
            keys: list[str] = []
            for _, d in rows[topic]:
                keys.extend(k for k in d if k not in keys)
            header = ["log_time [s]"] + keys
            body = ([t] + [d.get(k) for k in keys] for t, d in rows[topic])
        _write_csv(out / name, header, body)
        written.append(out / name)
    return written


# ---------------------------------------------------------------------------------------- cli
def _cmd_export(args: argparse.Namespace) -> int:
    if args.tlog is not None:
        n = export_tlog(args.log, args.tlog, progress=True)
        print(f"wrote {n} frames to {args.tlog}")
    else:
        files = export_csv(args.log, args.csv, progress=True)
        print(f"wrote {len(files)} CSV files to {args.csv}: {', '.join(f.name for f in files)}")
    return 0


def add_cli(
    add: Callable[[str, Callable[[argparse.Namespace], int], str], argparse.ArgumentParser],
) -> None:
    """Register ``export LOG.mcap (--tlog OUT.tlog | --csv DIR)``; the handler raises
    :class:`ExportError` on bad input."""
    sp = add("export", _cmd_export, "Export a recording as a MAVLink tlog or as CSV tables")
    sp.add_argument("log", type=pathlib.Path, metavar="LOG.mcap", help="the recording")
    group = sp.add_mutually_exclusive_group(required=True)
    group.add_argument("--tlog", type=pathlib.Path, metavar="OUT.tlog",
                       help="write the raw frames (both directions) as a telemetry log")
    group.add_argument("--csv", type=pathlib.Path, metavar="DIR",
                       help="write one CSV per JSON topic into DIR")

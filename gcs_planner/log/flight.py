"""The flight loader: a recording decoded into numpy arrays in SI units.

:func:`load_flight` decodes a recording (complete or truncated, see
:mod:`gcs_planner.log.reader`) into a :class:`Flight` of numpy arrays in SI units, sorted by
vehicle time, with the vehicle's values (battery capacity, mass, altitude band, station, site,
solar input) taken from the recorded ``/config`` (:mod:`gcs_planner.log.run_config`): no preset or
aircraft file is read.  Only an older recording without a full ``/config`` falls back to the
preset its ``/config`` names (else ``martin2018``), with a warning saying what is assumed.
Every downstream tool (:mod:`gcs_planner.tools`: replay, report, export) reads through it.

Times are vehicle time (UNIX seconds of the simulated UTC clock) unless a field says ``wall``.
"""

from __future__ import annotations

import dataclasses
import json
import math
import operator
import pathlib
import sys
import time
from collections.abc import Iterable, Iterator, Mapping, Sequence
from typing import IO, Any, Final

import numpy as np

from gcs_planner.errors import InputError
from gcs_planner.log import topics as tp
from gcs_planner.log.importer import as_recording, is_import
from gcs_planner.log.reader import RecordedMessage, RecordingError, RecordingReader, open_recording
from gcs_planner.log.run_config import RunConfigError, vehicle_params_of
from gcs_planner.log.topics import DOWNLINK_TOPIC, UPLINK_TOPIC
from sitl_aircraft.geodesy import ne_to_latlon

__all__ = [
    "FlightError",
    "FRAME_TOPICS",
    "STATE_FIELDS",
    "Flight",
    "Progress",
    "STATE_UNITS",
    "VehicleInfo",
    "iter_frames",
    "load_flight",
    "open_checked",
    "sun_vectors",
]

#: Unit of every :class:`~gcs_planner.log.topics.VehicleState` field (CSV headers, plots), from
#: the field documentation in :mod:`gcs_planner.log.topics` (flags and text have none).
STATE_UNITS: Final[Mapping[str, str]] = {
    f.name: tp.field_unit(tp.VehicleState, f.name) for f in dataclasses.fields(tp.VehicleState)
}
#: Raw-frame channel of each direction.
FRAME_TOPICS: Final[Mapping[str, str]] = {"downlink": DOWNLINK_TOPIC, "uplink": UPLINK_TOPIC}


class FlightError(InputError):
    """A recording could not be loaded: the message names the file and the reason."""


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
        """North ``x`` and east ``y`` [m] of the station to latitude and longitude [deg], with
        the vehicle's own geodesy (:mod:`sitl_aircraft.geodesy`)."""
        return ne_to_latlon(
            self.latitude_deg, self.longitude_deg, np.asarray(x, dtype=float), np.asarray(y, dtype=float)
        )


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
            (:class:`~gcs_planner.log.run_config.RecordedConfig`), None for an older recording.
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


def open_checked(path: pathlib.Path | str, error: type[Exception] = FlightError) -> RecordingReader:
    """Open a recording, turning every problem into ``error`` with an actionable message.

    Raises:
        error: the file is missing, not a file, empty or not MCAP, or unreadable.
    """
    p = pathlib.Path(path)
    if not p.exists():
        raise error(f"recording {p} does not exist")
    if not p.is_file():
        raise error(f"recording {p} is not a file")
    p = as_recording(p, error)  # an autopilot log: its MCAP, converted once
    try:
        return open_recording(p)
    except RecordingError as exc:
        raise error(f"cannot read {p}: {exc}") from exc


def iter_frames(
    reader: RecordingReader,
    directions: Iterable[str] = ("downlink",),
    error: type[Exception] = FlightError,
) -> Iterator[tuple[RecordedMessage, bytes]]:
    """The raw MAVLink frames of the given directions (``"downlink"``, ``"uplink"``), file order:
    (message, the frame's bytes), of this recorder's JSON frame channels or an older
    recording's ``mavlink2`` ones (:attr:`~gcs_planner.log.reader.RecordedMessage.frame`).

    Raises:
        error: an unknown direction, a message that holds no frame, or a corrupt chunk in a
            complete file.
    """
    wanted = []
    for d in directions:
        if d not in FRAME_TOPICS:
            raise error(f"unknown frame direction {d!r}; use 'downlink' or 'uplink'")
        wanted.append(FRAME_TOPICS[d])
    try:
        for msg in reader.iter_messages(wanted):
            yield msg, msg.frame
    except RecordingError as exc:
        raise error(str(exc)) from exc


STATE_FIELDS: Final = tuple(f.name for f in dataclasses.fields(tp.VehicleState))
_STATE_TYPES: Final = {f.name: f.type for f in dataclasses.fields(tp.VehicleState)}
_SEASONS: Final = ("winter", "spring", "summer", "fall")
_PLANNERS: Final = ("state-machine", "day-optimal", "nmpc", "orbit")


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


def imported_vehicle_info(config: Mapping[str, Any], where: str, error: type[Exception]) -> Any:
    """The :class:`~gcs_planner.log.flight.VehicleInfo` of an import: the home as the station
    centre and the battery capacity from the log's parameter (J, NaN without one); what the log
    cannot give (station radii, altitude band, mass, payload power) is NaN, so the plots and
    tables that need it stay empty instead of showing another aircraft's values.

    Raises:
        error: the record has no usable site.
    """
    site = config.get("site")
    try:
        lat, lon = float(site["latitude_deg"]), float(site["longitude_deg"])  # type: ignore[index]
        offset = float(site.get("utc_offset_h") or 0.0)  # type: ignore[union-attr]
    except (KeyError, TypeError, ValueError):
        raise error(f"{where}: the import's /config has no site (latitude_deg, longitude_deg)") from None
    bat = config.get("battery") or {}
    cap = bat.get("capacity_J") if isinstance(bat, Mapping) else None
    nan = math.nan
    src = config.get("source") or {}
    return VehicleInfo(
        latitude_deg=lat,
        longitude_deg=lon,
        station_radius=nan,
        station_radius_hard=nan,
        h_min=nan,
        h_max=nan,
        mass=nan,
        g=9.80665,
        capacity=float(cap) if isinstance(cap, (int, float)) else nan,
        payload_power=nan,
        utc_offset_h=offset,
        solar=None,
        source=(
            f"import of {src.get('name', '?')} ({src.get('kind', '?')}): aircraft unknown; battery "
            + (f"capacity from {bat.get('capacity_param')}" if cap else "capacity absent")
        ),
    )


def _vehicle_info(
    config: Mapping[str, Any] | None,
    params: Mapping[str, Any],
    where: str,
    error: type[Exception] = FlightError,
) -> tuple[VehicleInfo, Any]:
    """The station and vehicle data of a recording, and its validated ``/config``
    (:class:`~gcs_planner.log.run_config.RecordedConfig`, None for an older recording).

    From the recorded ``/config`` (``vehicle_params``, the station flown): no preset or
    aircraft file is read.  Only an older recording without a full ``/config`` falls back, with
    a warning naming what it assumes, to the aircraft its ``/config`` names (else
    ``martin2018``), overridden by explicit keys found at any depth of ``/config`` and
    ``/params`` (``latitude_deg``, ``h_min``, ``capacity``, ...) as before.

    Raises:
        error: the ``/config`` is a full record but invalid (one line naming the key).
    """
    if is_import(config):  # an imported autopilot log: no aircraft, its own values only
        return imported_vehicle_info(config, where, error), None
    try:
        base, source, rc = vehicle_params_of(config or None, where)
    except RunConfigError as exc:
        raise error(str(exc)) from None
    radius, radius_hard = (
        rc.station_radii() if rc is not None else (base.limits.station_radius, base.limits.station_radius_hard)
    )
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
    error: type[Exception] = FlightError,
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
    p = reader.path  # an autopilot log's: its converted MCAP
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
    columns: dict[str, list[Any]] = {name: [] for name in STATE_FIELDS}
    plans: list[tuple[float, tp.PlanRecord]] = []
    solves: list[tuple[float, tp.SolveRecord]] = []
    events: list[tuple[float, tp.EventRecord]] = []
    config: Mapping[str, Any] | None = None
    params: Mapping[str, Any] = {}
    summary: Mapping[str, Any] | None = None
    skipped = 0
    getters = operator.attrgetter(*STATE_FIELDS)
    appenders = [columns[name].append for name in STATE_FIELDS]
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
        site = Site(latitude_deg=v.latitude_deg, longitude_deg=v.longitude_deg, utc_offset_h=v.utc_offset_h)
        table = SunTable.compute(site, _solar(flight), float(t.min()) - 120.0, float(t.max()) + 120.0)
    except ImportError:  # pvlib/pandas missing: no sun direction
        return None
    s = table.sample(t)
    return np.column_stack([np.asarray(s[1]), np.asarray(s[0]), np.asarray(s[2])])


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

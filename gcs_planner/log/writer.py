"""MCAP recorder: every MAVLink frame, plan, solver statistic and event of a run in one file.

Conventions (docs/design.md, "MCAP recording"):

* **log_time** of every message is the *vehicle* time in integer nanoseconds since the UNIX epoch
  (simulated UTC). Vehicle time may go backwards (vehicle restart); it is written as given, MCAP
  allows unordered log times.
* **publish_time** is the *wall* time of the ground station in integer nanoseconds since the UNIX
  epoch (``time.time_ns()`` unless the caller passes one, e.g. the receive time of a frame).
* Raw MAVLink frames go to one channel per direction, ``/mavlink/downlink`` and
  ``/mavlink/uplink``: JSON messages ``hale.MavlinkFrame`` holding the frame exactly as on the
  wire (base64) with its header's ids, the dialect in the channel metadata.  (Older recordings
  have schema-less ``mavlink2`` channels of the bare frames; Foxglove reports a channel of a
  message encoding it does not know as an error, a JSON one it reads.)
* Decoded data (telemetry, plans, solver statistics, events, configuration, ...) are JSON messages
  on JSON-schema channels; see :data:`KNOWN_TOPICS`. Unknown topics get a permissive schema.
* Positions are also written as ``foxglove.LocationFix`` on ``/telemetry/location`` so standard
  viewers (Foxglove, Lichtblick) show them on a map; the recorder derives more Foxglove views from
  what it records (:class:`gcs_planner.log.foxglove.FoxgloveViews`): events as ``foxglove.Log`` on
  ``/log``, the station, the flown path and the planned horizon as ``foxglove.SceneUpdate`` on
  ``/scene`` and ``foxglove.GeoJSON`` on ``/map/station`` and ``/map/horizon``.  Every channel
  is described in ``docs/recording.md``.
* The file is flushed on a cadence in vehicle time (with a wall-clock backstop) so a killed process
  loses at most ``flush_period_s`` of data; :func:`gcs_planner.tools.recover.recover` rebuilds a valid
  indexed file from what reached the disk.

Usage::

    with Recorder(Path("logs/run.mcap")) as rec:
        rec.write_frame("downlink", raw_bytes, t_vehicle_s=1.7e9)
        rec.write("/telemetry/state", {"V": 25.0, "h": 18e3}, t_vehicle_s=1.7e9)
"""

from __future__ import annotations

import dataclasses
import datetime as _dt
import importlib.metadata
import math
import os
import pathlib
import threading
import time
from collections.abc import Mapping
from types import MappingProxyType
from typing import IO, Any, Final, Literal

import numpy as np
from mcap.exceptions import McapError
from mcap.writer import CompressionType, IndexType, Writer

from gcs_planner.log import foxglove as fx
from gcs_planner.log import topics
from gcs_planner.log.encoding import (
    PROJECT_DISTRIBUTION,
    RecorderError,
    project_version,
    to_jsonable,
    version_metadata,
)
from gcs_planner.log.encoding import dumps as _dumps
from gcs_planner.log.encoding import fast_dumps as _fast_dumps
from gcs_planner.log.encoding import frame_payload as _frame_payload
from gcs_planner.log.schemas import FRAME_SCHEMA, KNOWN_TOPICS, UNTYPED_SCHEMA, TopicSchema
from gcs_planner.log.topics import DOWNLINK_TOPIC, LOCATION_TOPIC, UPLINK_TOPIC

__all__ = [
    "DOWNLINK_TOPIC",
    "KNOWN_TOPICS",
    "LOCATION_TOPIC",
    "UNTYPED_SCHEMA",
    "UPLINK_TOPIC",
    "Compression",
    "Direction",
    "Recorder",
    "RecorderClosedError",
    "RecorderError",
    "RecorderIOError",
    "RecorderStoppedError",
    "RecorderStats",
    "TopicSchema",
    "project_version",
    "to_jsonable",
    "version_metadata",
]

Direction = Literal["downlink", "uplink"]
Compression = Literal["zstd", "lz4", "none"]

#: Name of the metadata record with the software versions, written when the recorder opens.
VERSIONS_METADATA: Final = "versions"
#: Name of the metadata record describing the recorder settings.
RECORDER_METADATA: Final = "recorder"
_FRAME_TOPICS: Final = MappingProxyType({"downlink": DOWNLINK_TOPIC, "uplink": UPLINK_TOPIC})
_COMPRESSIONS: Final = MappingProxyType(
    {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4, "none": CompressionType.NONE}
)
#: Largest log/publish time MCAP can store (uint64 nanoseconds).
_MAX_TIME_NS: Final = 2**64 - 1
_MAX_SEQUENCE: Final = 2**32


class RecorderClosedError(RecorderError):
    """A write was attempted on a recorder that is already closed."""


class RecorderIOError(RecorderError):
    """The file could not be written (disk full, file too large, an I/O error).  The recorder
    writes nothing more after the first one (:attr:`Recorder.failure`): what it flushed before
    stays readable (``gcs-planner recover FILE``)."""


class RecorderStoppedError(RecorderIOError):
    """A write after the recorder's first I/O failure: nothing was written (:attr:`Recorder.failure`)."""


@dataclasses.dataclass(frozen=True)
class RecorderStats:
    """Counters of a :class:`Recorder`.

    Attributes:
        messages_by_topic: messages written per topic.
        bytes_by_topic: payload bytes (before compression) written per topic.
        messages_total: all messages written.
        payload_bytes_total: all payload bytes written (before compression).
        file_bytes: bytes handed to the file so far (after compression; includes buffered data).
        flushes: number of cadence or explicit flushes so far.
        last_flush_vehicle_s: vehicle time of the last cadence flush [s since epoch], or None.
        closed: whether the file is finished.
    """

    messages_by_topic: Mapping[str, int]
    bytes_by_topic: Mapping[str, int]
    messages_total: int
    payload_bytes_total: int
    file_bytes: int
    flushes: int
    last_flush_vehicle_s: float | None
    closed: bool


def _time_ns(t_s: float, what: str) -> int:
    """Seconds since the UNIX epoch (float) to integer nanoseconds, validated for MCAP (uint64)."""
    try:
        t = float(t_s)
    except (TypeError, ValueError) as exc:
        raise RecorderError(f"{what} must be a number of seconds, got {t_s!r}") from exc
    if not math.isfinite(t) or t < 0.0:
        raise RecorderError(f"{what} must be finite and >= 0 s, got {t_s!r}")
    ns = round(t * 1e9)
    if ns > _MAX_TIME_NS:
        raise RecorderError(f"{what} = {t_s!r} s is beyond the range of MCAP timestamps")
    return ns


def _wall_ns(t_wall_ns: int | None) -> int:
    """Wall time in integer ns since the epoch: the given one (validated) or ``time.time_ns()``."""
    if t_wall_ns is None:
        return time.time_ns()
    if isinstance(t_wall_ns, bool) or not isinstance(t_wall_ns, (int, np.integer)):
        raise RecorderError(f"t_wall_ns must be an int of nanoseconds, got {t_wall_ns!r}")
    value = int(t_wall_ns)
    if not 0 <= value <= _MAX_TIME_NS:
        raise RecorderError(f"t_wall_ns must be in [0, 2**64) ns, got {t_wall_ns!r}")
    return value


class Recorder:
    """Writes one MCAP file; a context manager. Thread-safe (one lock around every write).

    Args:
        path: the file to create; parent directories are created.
        dialect: MAVLink dialect name, stored in the metadata of the frame channels.
        flush_period_s: flush cadence [s]: when the vehicle time advanced by at least this much
            since the last flush (or the monotonic wall clock did, as a backstop), the current
            chunk is finished and everything is handed to the OS. A killed process loses at most
            about this much data.
        compression: chunk compression, ``"zstd"``, ``"lz4"`` or ``"none"``.
        profile: MCAP profile string of the Header record.
        chunk_size_bytes: uncompressed chunk size [bytes] after which a chunk is cut even between
            flushes.
        fsync: also ``os.fsync`` at each cadence flush (survives a machine crash, not just a killed
            process; costs latency). The file is always fsynced on close.
        overwrite: replace an existing file; by default an existing file is an error.
        foxglove: also write the Foxglove views derived from the recorded payloads (``/log``,
            ``/scene``, ``/map/station``, ``/map/horizon``; see :class:`~gcs_planner.log.foxglove.FoxgloveViews`).

    After the first failed write to the file (:class:`RecorderIOError`: disk full, file too
    large, I/O error) the recorder writes nothing more: every later write raises
    :class:`RecorderIOError` at once, :attr:`failure` says what failed (the file's name and the
    error), and :meth:`close` closes the file without finishing it and without raising, so
    the chunks flushed before stay as they are (``gcs-planner recover FILE`` reads them).

    Raises:
        RecorderError: the file cannot be created, or a setting is out of range.
    """

    def __init__(
        self,
        path: pathlib.Path,
        *,
        dialect: str = "hale",
        flush_period_s: float = 5.0,
        compression: Compression = "zstd",
        profile: str = "",
        chunk_size_bytes: int = 512 * 1024,
        fsync: bool = False,
        overwrite: bool = False,
        foxglove: bool = True,
    ) -> None:
        self._path = pathlib.Path(path)
        if not (isinstance(flush_period_s, (int, float)) and 0.0 < flush_period_s < math.inf):
            raise RecorderError(f"flush_period_s must be a finite number > 0 s, got {flush_period_s!r}")
        if compression not in _COMPRESSIONS:
            raise RecorderError(f"compression must be one of {sorted(_COMPRESSIONS)}, got {compression!r}")
        if not isinstance(chunk_size_bytes, int) or chunk_size_bytes < 1:
            raise RecorderError(f"chunk_size_bytes must be an int >= 1, got {chunk_size_bytes!r}")
        if not isinstance(dialect, str) or not dialect:
            raise RecorderError(f"dialect must be a non-empty string, got {dialect!r}")
        self._dialect = dialect
        self._flush_period_s = float(flush_period_s)
        self._fsync = bool(fsync)
        self._lock = threading.Lock()
        self._closed = False
        self._failure: str | None = None  # the first failed write to the file; nothing is written after it
        self._views = fx.FoxgloveViews() if foxglove else None
        self._views_lock = threading.Lock()
        self._coverage: topics.CoverageMeter | None = None
        self._tees: tuple[Any, ...] = ()  # live outputs fed every message written (add_tee)

        self._schema_ids: dict[str, int] = {}  # schema name -> id
        self._channel_ids: dict[str, int] = {}  # topic -> id
        self._sequences: dict[int, int] = {}  # channel id -> next sequence
        self._messages_by_topic: dict[str, int] = {}
        self._bytes_by_topic: dict[str, int] = {}
        self._flushes = 0
        self._flush_ref_vehicle_s: float | None = None
        self._last_flush_vehicle_s: float | None = None
        self._last_flush_wall_s = time.monotonic()

        try:
            self._path.parent.mkdir(parents=True, exist_ok=True)
            self._file: IO[bytes] = open(self._path, "wb" if overwrite else "xb")
        except FileExistsError as exc:
            raise RecorderError(
                f"recording {self._path} already exists; choose another path or pass overwrite=True"
            ) from exc
        except OSError as exc:
            raise RecorderError(f"cannot create recording {self._path}: {exc}") from exc
        try:
            self._writer = Writer(
                self._file,
                chunk_size=chunk_size_bytes,
                compression=_COMPRESSIONS[compression],
                index_types=IndexType.ALL,
                repeat_channels=True,
                repeat_schemas=True,
                use_chunking=True,
                use_statistics=True,
                use_summary_offsets=True,
                enable_crcs=True,
                enable_data_crcs=True,
            )
            self._writer.start(profile=profile, library=self.library_string())
            self._writer.add_metadata(VERSIONS_METADATA, version_metadata())
            self._writer.add_metadata(
                RECORDER_METADATA,
                {
                    "dialect": dialect,
                    "flush_period_s": repr(self._flush_period_s),
                    "compression": compression,
                    "chunk_size_bytes": str(chunk_size_bytes),
                    "log_time": "vehicle time, ns since the UNIX epoch (simulated UTC)",
                    "publish_time": "wall time, ns since the UNIX epoch",
                    "created_utc": _dt.datetime.now(_dt.timezone.utc).isoformat(),
                },
            )
            self._writer.flush()
        except (McapError, OSError) as exc:
            self._file.close()
            raise RecorderError(f"cannot start recording {self._path}: {exc}") from exc

    # ------------------------------------------------------------------ properties
    @staticmethod
    def library_string() -> str:
        """The Header library string: this project, its version and the mcap library version."""
        try:
            mcap_version = importlib.metadata.version("mcap")
        except importlib.metadata.PackageNotFoundError:
            mcap_version = "unknown"
        return f"{PROJECT_DISTRIBUTION}/{project_version()} gcs_planner.log.writer (mcap-python/{mcap_version})"

    @property
    def path(self) -> pathlib.Path:
        """The file being written."""
        return self._path

    @property
    def closed(self) -> bool:
        """Whether :meth:`close` has run."""
        return self._closed

    @property
    def failure(self) -> str | None:
        """The first failed write to the file (its name and the error), or None: after one the
        recorder writes nothing more (class docstring)."""
        return self._failure

    def _fail(self, what: str, exc: BaseException) -> RecorderIOError:
        """Remember the first I/O failure (call with the lock held); the error to raise."""
        if self._failure is None:
            self._failure = f"{what} {self._path} failed: {exc}"
        return RecorderIOError(self._failure)

    @property
    def stats(self) -> RecorderStats:
        """A snapshot of the counters (see :class:`RecorderStats`)."""
        with self._lock:
            try:
                if self._file.closed:
                    file_bytes = self._path.stat().st_size
                else:
                    file_bytes = self._file.tell()
            except OSError:
                file_bytes = -1
            return RecorderStats(
                messages_by_topic=dict(self._messages_by_topic),
                bytes_by_topic=dict(self._bytes_by_topic),
                messages_total=sum(self._messages_by_topic.values()),
                payload_bytes_total=sum(self._bytes_by_topic.values()),
                file_bytes=file_bytes,
                flushes=self._flushes,
                last_flush_vehicle_s=self._last_flush_vehicle_s,
                closed=self._closed,
            )

    def add_tee(self, tee: Any) -> None:
        """From now on, hand every message written to the file also to ``tee`` (a live output,
        :mod:`gcs_planner.live`): ``tee(topic, schema, metadata, data, log_ns, pub_ns)`` with the
        :class:`TopicSchema`, the channel metadata (or None), the JSON bytes as written, the log
        and publish times [ns since the UNIX epoch].  Called under the recorder's lock in the
        order written, right after the message reached the writer; it must not block (queue and
        return).  An exception it raises is swallowed: a live output never stops the recording."""
        with self._lock:
            self._tees = (*self._tees, tee)

    # ------------------------------------------------------------------ writing
    def write_frame(
        self,
        direction: Direction,
        raw: bytes,
        t_vehicle_s: float,
        t_wall_ns: int | None = None,
    ) -> None:
        """Record one raw MAVLink frame as sent/received on the wire (a ``hale.MavlinkFrame``
        JSON message: the bytes base64, the header's ids).

        Args:
            direction: ``"downlink"`` (vehicle -> GCS) or ``"uplink"`` (GCS -> vehicle).
            raw: the complete frame bytes (magic byte to signature).
            t_vehicle_s: vehicle time [s since the UNIX epoch] (the log time).
            t_wall_ns: wall time [ns since the UNIX epoch] (the publish time); now if None.

        Raises:
            RecorderError: bad arguments; RecorderClosedError after close.
        """
        topic = _FRAME_TOPICS.get(direction)  # type: ignore[call-overload]
        if topic is None:
            raise RecorderError(f"write_frame: direction must be 'downlink' or 'uplink', got {direction!r}")
        if not isinstance(raw, (bytes, bytearray, memoryview)) or len(raw) == 0:
            raise RecorderError(f"write_frame: raw must be non-empty bytes, got {type(raw).__name__}")
        metadata = {"dialect": self._dialect, "direction": direction, "mavlink_version": "2"}
        self._write_json(topic, FRAME_SCHEMA, _frame_payload(bytes(raw)), t_vehicle_s, t_wall_ns, metadata)

    def write(
        self,
        topic: str,
        payload: Mapping[str, Any],
        t_vehicle_s: float,
        t_wall_ns: int | None = None,
    ) -> None:
        """Record a JSON message on ``topic`` (registered on first use, schema from
        :data:`KNOWN_TOPICS` or :data:`UNTYPED_SCHEMA`).

        Args:
            topic: e.g. ``"/telemetry/state"``; must start with ``/``, and not be a frame topic.
            payload: a mapping (or dataclass) of JSON-able values, see :func:`to_jsonable`;
                NaN/inf are written as null.
            t_vehicle_s: vehicle time [s since the UNIX epoch] (the log time).
            t_wall_ns: wall time [ns since the UNIX epoch] (the publish time); now if None.

        Raises:
            RecorderError: bad topic or payload; RecorderClosedError after close.
        """
        if not isinstance(topic, str) or not topic.startswith("/") or len(topic) < 2:
            raise RecorderError(f"write: topic must be a string like '/events', got {topic!r}")
        if topic in _FRAME_TOPICS.values():
            raise RecorderError(f"write: {topic} is reserved for raw frames; use write_frame()")
        if not isinstance(payload, Mapping) and not (
            dataclasses.is_dataclass(payload) and not isinstance(payload, type)
        ):
            raise RecorderError(f"write({topic}): payload must be a mapping or dataclass, got {type(payload).__name__}")
        data = _fast_dumps(payload) if isinstance(payload, dict) else None
        if data is None:
            data = _dumps(to_jsonable(payload))
        schema = KNOWN_TOPICS.get(topic, UNTYPED_SCHEMA)
        self._write_json(topic, schema, data, t_vehicle_s, t_wall_ns)
        if self._views is not None and topic in fx.FoxgloveViews.SOURCES:
            source = payload if isinstance(payload, Mapping) else to_jsonable(payload)
            with self._views_lock:
                derived = self._views.feed(topic, source, float(t_vehicle_s))
            self._write_derived(derived, t_vehicle_s, t_wall_ns)
        if self._coverage is not None and topic == topics.STATE_TOPIC:
            source = payload if isinstance(payload, Mapping) else to_jsonable(payload)
            h = source.get("h")
            if isinstance(h, (int, float)) and math.isfinite(h):
                with self._views_lock:
                    cov = self._coverage.feed(float(source.get("t", t_vehicle_s)), float(h))
                self._write_json(
                    topics.COVERAGE_TOPIC,
                    KNOWN_TOPICS[topics.COVERAGE_TOPIC],
                    _fast_dumps(cov.as_dict()) or _dumps(cov.as_dict()),
                    t_vehicle_s,
                    t_wall_ns,
                )

    @property
    def coverage_kms(self) -> float | None:
        """The coverage integral recorded so far, km*s (None: not metered)."""
        return self._coverage.C_ms / 1e3 if self._coverage is not None else None

    def meter_coverage(self, sensor: Any) -> None:
        """From now on, record the coverage of ``sensor`` (:class:`sitl_aircraft.params.Sensor`)
        on ``/mission/coverage`` with every ``/telemetry/state`` written
        (:class:`~gcs_planner.log.topics.CoverageMeter`)."""
        if getattr(sensor, "model", "none") == "none":
            raise RecorderError("meter_coverage: the aircraft has no sensor")
        self._coverage = topics.CoverageMeter(sensor)

    def write_location(
        self,
        lat_deg: float,
        lon_deg: float,
        alt_m: float,
        t_vehicle_s: float,
        t_wall_ns: int | None = None,
        *,
        frame_id: str = "",
        position_covariance_m2: tuple[float, ...] | None = None,
        position_covariance_type: int = 0,
    ) -> None:
        """Record a position as ``foxglove.LocationFix`` on ``/telemetry/location``.

        Args:
            lat_deg: geodetic latitude [deg], in [-90, 90].
            lon_deg: longitude [deg], in [-180, 360].
            alt_m: altitude [m] (as the producer defines it, e.g. above mean sea level).
            t_vehicle_s: vehicle time [s since the UNIX epoch]; also the message ``timestamp``.
            t_wall_ns: wall time [ns since the UNIX epoch] (the publish time); now if None.
            frame_id: the LocationFix frame id.
            position_covariance_m2: 9 floats, ENU row-major [m^2]; zeros if None.
            position_covariance_type: 0 UNKNOWN, 1 APPROXIMATED, 2 DIAGONAL_KNOWN, 3 KNOWN.

        Raises:
            RecorderError: non-finite or out-of-range coordinates, bad covariance.
        """
        coords = {"lat_deg": lat_deg, "lon_deg": lon_deg, "alt_m": alt_m}
        for name, value in coords.items():
            try:
                ok = math.isfinite(float(value))
            except (TypeError, ValueError):
                ok = False
            if not ok:
                raise RecorderError(f"write_location: {name} must be a finite number, got {value!r}")
        if not -90.0 <= float(lat_deg) <= 90.0 or not -180.0 <= float(lon_deg) <= 360.0:
            raise RecorderError(
                f"write_location: lat_deg {lat_deg!r} must be in [-90, 90] and lon_deg {lon_deg!r} in [-180, 360]"
            )
        cov = [0.0] * 9
        if position_covariance_m2 is not None:
            cov = [float(c) for c in position_covariance_m2]
        if len(cov) != 9 or not all(math.isfinite(c) for c in cov):
            raise RecorderError("write_location: position_covariance_m2 must be 9 finite floats")
        if position_covariance_type not in (0, 1, 2, 3):
            raise RecorderError(
                f"write_location: position_covariance_type must be 0..3, got {position_covariance_type!r}"
            )
        log_ns = _time_ns(t_vehicle_s, "t_vehicle_s")
        fix = fx.message(
            "LocationFix",
            frame_id=frame_id,
            latitude=float(lat_deg),
            longitude=float(lon_deg),
            altitude=float(alt_m),
            position_covariance=cov,
            position_covariance_type=int(position_covariance_type),
        )
        fix.timestamp.seconds, fix.timestamp.nanos = divmod(log_ns, 1_000_000_000)
        data = _dumps(fx.to_json(fix))
        self._write_json(LOCATION_TOPIC, KNOWN_TOPICS[LOCATION_TOPIC], data, t_vehicle_s, t_wall_ns)

    def add_metadata(self, name: str, data: Mapping[str, str]) -> None:
        """Write an MCAP Metadata record (``name`` -> string key/values), e.g. run configuration.

        Raises:
            RecorderError: a key or value is not a string; RecorderClosedError after close.
        """
        if not isinstance(name, str) or not name:
            raise RecorderError(f"add_metadata: name must be a non-empty string, got {name!r}")
        bad = [k for k, v in data.items() if not isinstance(k, str) or not isinstance(v, str)]
        if bad:
            raise RecorderError(f"add_metadata({name}): keys and values must be strings; offending keys: {bad!r}")
        with self._lock:
            self._check_open("add_metadata")
            self._check_failed(f"add_metadata({name})")
            try:
                self._writer.add_metadata(name, dict(data))
            except OSError as exc:
                raise self._fail(f"add_metadata({name}) on", exc) from exc

    def flush(self, *, fsync: bool = False) -> None:
        """Finish the current chunk and hand everything to the OS now (``os.fsync`` if asked).

        Raises:
            RecorderError: I/O failure; RecorderClosedError after close.
        """
        with self._lock:
            self._check_open("flush")
            self._check_failed("flush")
            self._flush_locked(fsync=fsync)

    def close(self) -> None:
        """Finish the file (summary with statistics, indexes, footer), fsync and close it.

        Idempotent: a second call does nothing.

        After a failed write (:attr:`failure`) the file is only closed: not finished, no error.

        Raises:
            RecorderIOError: the summary could not be written (the file is closed regardless;
                ``gcs-planner recover FILE`` reads it).
        """
        error: BaseException | None = None
        if self._views is not None and not self._closed and self._failure is None:
            with self._views_lock:
                t_last, derived = self._views.finish()
            try:
                self._write_derived(derived, t_last, None)
            except RecorderError as exc:  # the file is still finished below, then this is raised
                error = exc
        with self._lock:
            if self._closed:
                return
            self._closed = True
            failed = self._failure is not None
            try:
                if not failed:
                    self._writer.finish()
                    self._file.flush()
                    os.fsync(self._file.fileno())
            except (McapError, OSError) as exc:
                error = exc
            finally:
                try:
                    self._file.close()
                except OSError as exc:  # the buffered tail could not be written either
                    error = error or exc
            if error is not None and not failed:
                raise self._fail("closing recording", error) from error

    def __enter__(self) -> Recorder:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()

    def __repr__(self) -> str:
        state = "closed" if self._closed else "open"
        return f"Recorder({str(self._path)!r}, {state})"

    # ------------------------------------------------------------------ internals
    def _check_open(self, call: str) -> None:
        if self._closed:
            raise RecorderClosedError(f"{call}: recording {self._path} is already closed")

    def _check_failed(self, call: str) -> None:
        if self._failure is not None:
            raise RecorderStoppedError(f"{call}: nothing more is written after {self._failure}")

    def _write_derived(
        self, derived: list[tuple[str, str, dict[str, Any]]], t_vehicle_s: float, t_wall_ns: int | None
    ) -> None:
        for topic, _name, message in derived:
            self._write_json(topic, KNOWN_TOPICS[topic], _dumps(message), t_vehicle_s, t_wall_ns)

    def _write_json(
        self,
        topic: str,
        schema: TopicSchema,
        data: bytes,
        t_vehicle_s: float,
        t_wall_ns: int | None,
        metadata: Mapping[str, str] | None = None,
    ) -> None:
        log_ns = _time_ns(t_vehicle_s, "t_vehicle_s")
        pub_ns = _wall_ns(t_wall_ns)
        with self._lock:
            self._check_open(f"write({topic})")
            self._check_failed(f"write({topic})")
            channel_id = self._channel_ids.get(topic)
            if channel_id is None:
                schema_id = self._schema_ids.get(schema.name)
                if schema_id is None:
                    schema_id = self._writer.register_schema(
                        name=schema.name, encoding="jsonschema", data=schema.encoded()
                    )
                    self._schema_ids[schema.name] = schema_id
                channel_id = self._register_channel_locked(topic, "json", schema_id, dict(metadata or {}))
            self._add_message_locked(topic, channel_id, log_ns, pub_ns, data, float(t_vehicle_s))
            for tee in self._tees:  # the live outputs: the same message, from the same call
                try:
                    tee(topic, schema, metadata, data, log_ns, pub_ns)
                except Exception:  # noqa: BLE001 - a live output never stops the recording
                    pass

    def _register_channel_locked(self, topic: str, encoding: str, schema_id: int, metadata: dict[str, str]) -> int:
        channel_id = self._writer.register_channel(
            topic=topic, message_encoding=encoding, schema_id=schema_id, metadata=metadata
        )
        self._channel_ids[topic] = channel_id
        self._sequences[channel_id] = 0
        return channel_id

    def _add_message_locked(
        self,
        topic: str,
        channel_id: int,
        log_ns: int,
        pub_ns: int,
        data: bytes,
        t_vehicle_s: float,
    ) -> None:
        sequence = self._sequences[channel_id]
        self._sequences[channel_id] = (sequence + 1) % _MAX_SEQUENCE
        try:
            self._writer.add_message(
                channel_id=channel_id,
                log_time=log_ns,
                data=data,
                publish_time=pub_ns,
                sequence=sequence,
            )
        except OSError as exc:
            raise self._fail(f"writing {topic} to", exc) from exc
        self._messages_by_topic[topic] = self._messages_by_topic.get(topic, 0) + 1
        self._bytes_by_topic[topic] = self._bytes_by_topic.get(topic, 0) + len(data)
        self._maybe_flush_locked(t_vehicle_s)

    def _maybe_flush_locked(self, t_vehicle_s: float) -> None:
        """Flush when vehicle time advanced >= flush_period_s since the last flush, or the
        monotonic wall clock did (backstop while vehicle time stands still), or vehicle time went
        backwards (restart: secure what was recorded before it)."""
        ref = self._flush_ref_vehicle_s
        if ref is None:
            self._flush_ref_vehicle_s = t_vehicle_s
            return
        went_back = t_vehicle_s < ref
        due_vehicle = t_vehicle_s - ref >= self._flush_period_s
        due_wall = time.monotonic() - self._last_flush_wall_s >= self._flush_period_s
        if went_back or due_vehicle or due_wall:
            self._flush_locked(fsync=self._fsync)
            self._flush_ref_vehicle_s = t_vehicle_s
            self._last_flush_vehicle_s = t_vehicle_s

    def _flush_locked(self, *, fsync: bool) -> None:
        try:
            self._writer.flush()  # finishes the chunk in progress and flushes the stream (no fsync)
            if fsync:
                os.fsync(self._file.fileno())
        except (McapError, OSError) as exc:
            raise self._fail("flushing recording", exc) from exc
        self._flushes += 1
        self._last_flush_wall_s = time.monotonic()

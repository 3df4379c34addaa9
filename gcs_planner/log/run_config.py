"""The run configuration a recording carries on ``/config``: built here, read back here.

A recording explains itself: its one ``/config`` message holds every validated configuration
the run used, in full, so that replay, export and report never reload a preset or an aircraft
file (which may have changed or be gone), and ``gcs-planner rehearse --like LOG.mcap`` can fly
the same run again.

Top-level keys of the record (:data:`CONFIG_KEYS`; the JSON Schema of the channel is
:func:`config_schema`):

``format``          ``"hale.config/2"``: the layout of this record
``kind``            ``"rehearse"`` (this process started the vehicle) or ``"fly"``
``season``, ``planner``, ``hours``  what was flown (also in ``rehearsal``; ``season`` is
                    empty when a date or an exact start was flown)
``date``            the local date whose dawn the run starts from (``--date``), or null
``t_start``         vehicle time of the start, UNIX s; ``t_start_utc``, ``date_utc``,
                    ``dawn_utc`` (the dawn at the site the start counts from: the season's
                    published one or the date's; null for an exact start) as ISO 8601 UTC
``start_offset_h``  start after that dawn (or the exact start), h
``site``            the station's site (``vehicle_params.site``)
``vehicle_params``  the vehicle's (truth) :class:`~sitl_aircraft.params.AircraftParams`, in full
``planner_params``  the planner's model parameters, in full (differ under model mismatch)
``nmpc``            the :class:`~gcs_planner.nmpc.NmpcConfig`, in full
``loop``            the :class:`~gcs_planner.run_settings.LoopConfig`
``rehearsal``       the :class:`~gcs_planner.run_settings.RehearsalConfig` fields (season,
                    planner, hours, date, exact start, start offset, aircraft overrides,
                    lockstep/speedup, preset or file names, grid, station, vehicle
                    arguments...), all but ``nmpc_config`` (in ``nmpc``)
``vehicle_command`` the vehicle's command line (``rehearse``; empty for ``fly``)
``connect``         the link URL of ``fly`` (null for ``rehearse``)
``versions``        software versions

Reading (:meth:`RecordedConfig.from_recording`, :meth:`RecordedConfig.from_dict`) validates
everything again (the aircraft with :func:`~sitl_aircraft.params.params_from_dict`, the NMPC
with :func:`~gcs_planner.nmpc.config.nmpc_config_from_dict`, the other dataclasses field by
field) and raises :class:`RunConfigError` with one line naming the key.  A recording without
such a record (none at all, or one written before this layout, which named presets only)
raises :class:`NoRecordedConfig`; :func:`vehicle_params_of` then falls back to the aircraft the
old record names, with a :class:`AssumedConfigWarning` naming what it assumes.
"""

from __future__ import annotations

import dataclasses
import json
import math
import pathlib
import types
import typing
import warnings
from collections.abc import Mapping
from typing import Any, Final

from gcs_planner.errors import InputError
from gcs_planner.log.encoding import PROJECT_DISTRIBUTION, to_jsonable, version_metadata
from gcs_planner.run_settings import LoopConfig, RehearsalConfig
from sitl_aircraft.mission import utc_iso
from sitl_aircraft.params import (
    PRESETS,
    AircraftParams,
    ConfigError,
    build_config,
    load_params,
    params_from_dict,
    params_to_dict,
)

__all__ = [
    "CONFIG_FORMAT",
    "CONFIG_KEYS",
    "AssumedConfigWarning",
    "NoRecordedConfig",
    "RecordedConfig",
    "RunConfigError",
    "config_record",
    "config_schema",
    "read_config_payload",
    "vehicle_params_of",
    "write_aircraft_toml",
]

#: Layout of the record (``format`` key).  Records without it are the older name-only ones.
CONFIG_FORMAT: Final = "hale.config/2"

#: Top-level key of the record -> description (the ``/config`` schema lists them).
CONFIG_KEYS: Final[Mapping[str, str]] = {
    "format": f"layout of this record ({CONFIG_FORMAT})",
    "kind": "rehearse (this ground station started the vehicle) or fly (vehicle already running)",
    "season": "season flown (empty when a date or an exact start was flown)",
    "date": "the local date whose dawn the run starts from (--date), or null",
    "planner": "planner (nmpc, orbit, state-machine)",
    "hours": "vehicle hours requested [h]",
    "t_start": "vehicle time of the start, UNIX seconds [s]",
    "t_start_utc": "start, ISO 8601 UTC",
    "date_utc": "date of the start, UTC",
    "dawn_utc": "the dawn at the site the start counts from (the season's published one or the date's), ISO 8601 UTC; "
    "null for an exact start",
    "start_offset_h": "start after that dawn, or after the exact start [h]",
    "site": "the station's site (latitude, longitude, UTC offset)",
    "vehicle_params": "the vehicle's (truth) aircraft parameters, in full (SI)",
    "planner_params": "the planner's aircraft parameters, in full (SI)",
    "nmpc": "the NMPC configuration, in full",
    "loop": "the planner loop's configuration",
    "rehearsal": "the rehearsal's configuration (names of presets and files, pace, grid, station)",
    "vehicle_config": "the vehicle's configuration (failsafe, lockstep, telemetry, autopilot, station fence, "
    "disturbances), in full (rehearse)",
    "vehicle_command": "the vehicle's command line (rehearse)",
    "connect": "the link URL (fly)",
    "versions": "software versions",
}

#: Fields of the rehearsal configuration that are not recorded under ``rehearsal``.
_REHEARSAL_SEPARATE: Final = ("nmpc_config",)
#: Fields of the rehearsal configuration ``--like`` does not take from the recording.
_NOT_REPEATED: Final = ("out_dir", "progress", "mcap_name")

#: Descriptions of the loop configuration's fields (the dataclass has comments only).
_LOOP_DOCS: Final[Mapping[str, tuple[str, str]]] = {
    "grid": ("", "the timing grid: node_s, shift_s, horizon_s (s)"),
    "lockstep": ("", "the vehicle holds its clock for the next plan"),
    "lead_s": ("s", "--speedup: start planning this long before the next plan is due"),
    "min_lead_s": ("s", "--speedup: a plan must reach the vehicle this long before its start"),
    "state_timeout_wall": ("s", "wall time without a state before the link counts as lost"),
}
_REHEARSAL_DOCS: Final[Mapping[str, tuple[str, str]]] = {
    "season": ("", "season (its published dawn is the start unless date or start is given)"),
    "planner": ("", "planner"),
    "hours": ("h", "vehicle hours to fly"),
    "start_offset_h": ("h", "start this long after the dawn (of the season or the date) or the exact start"),
    "date": ("", "YYYY-MM-DD: start at this local date's dawn (geometric sunrise) at the site"),
    "start": ("", "exact start, ISO 8601 (naive = UTC)"),
    "aircraft_overrides": (
        "",
        "aircraft values by dotted name (the site of --site), applied to the vehicle's and the planner's aircraft",
    ),
    "out_dir": ("", "directory of the recording"),
    "aircraft": ("", "the vehicle's aircraft preset or TOML file, as given (values in vehicle_params)"),
    "planner_aircraft": ("", "the planner's aircraft preset or TOML file, as given (values in planner_params)"),
    "lockstep": ("", "lockstep pacing (else speedup)"),
    "speedup": ("-", "vehicle time per wall time when not in lockstep"),
    "vehicle_args": ("", "extra arguments of the vehicle's command line"),
    "progress": ("", "progress line shown"),
    "mcap_name": ("", "name of the recording, if given"),
    "vehicle_config": ("", "the vehicle TOML given, as named (values in vehicle_config)"),
}


class RunConfigError(InputError, ValueError):
    """A recording's ``/config`` is unusable (a wrong key, a value out of range, not a table);
    the message is one line naming the recording and the key."""


class NoRecordedConfig(RunConfigError):
    """The recording has no full ``/config`` (none at all, or an older name-only one)."""


class AssumedConfigWarning(UserWarning):
    """An older recording: its vehicle values are assumed (the message names what)."""


# ---------------------------------------------------------------------------------------- building
def _jsonable(obj: Any) -> Any:
    return to_jsonable(obj)


def _default_nmpc() -> Any:
    from gcs_planner.nmpc.config import NmpcConfig

    return NmpcConfig()


def _nmpc_of(cfg: Any) -> Any:
    """The NMPC configuration a rehearsal configuration carries: its ``nmpc_config``, else the
    ``nmpc`` of a configuration field that has one (a planning configuration), else the
    defaults."""
    got = getattr(cfg, "nmpc_config", None)
    if got is not None:
        return got
    for f in dataclasses.fields(cfg):
        inner = getattr(getattr(cfg, f.name), "nmpc", None)
        if dataclasses.is_dataclass(inner):
            return inner
    return _default_nmpc()


def config_record(
    cfg: Any,
    *,
    vehicle_params: AircraftParams,
    t_start: float,
    planner_params: AircraftParams | None = None,
    nmpc: Any = None,
    loop: Any = None,
    vehicle_command: list[str] | tuple[str, ...] | None = None,
    vehicle_config: Any = None,
    connect: str | None = None,
    versions: Mapping[str, str] | None = None,
) -> dict[str, Any]:
    """The ``/config`` record of a run (see the module docstring for its keys).

    Args:
        cfg: the :class:`~gcs_planner.run_settings.RehearsalConfig` (any dataclass with ``season``,
            ``planner``, ``hours``; every field is recorded under ``rehearsal``).
        vehicle_params: the vehicle's (truth) parameters, validated.
        t_start: vehicle time of the start [UNIX s].
        planner_params: the planner's parameters (default: the vehicle's).
        nmpc: the NMPC configuration (default: ``cfg.nmpc_config``, else the defaults).
        loop: the loop configuration (a dataclass), or None.
        vehicle_command: the vehicle's command line (``rehearse``).
        vehicle_config: the vehicle's :class:`~sitl_aircraft.vehicle.VehicleConfig` (``rehearse``).
        connect: the link URL (``fly``).
        versions: software versions (default: :func:`~gcs_planner.log.writer.version_metadata`).
    """
    from sitl_aircraft.mission import SEASONS, start_utc

    if nmpc is None:
        nmpc = _nmpc_of(cfg)
    rehearsal = {
        f.name: _jsonable(getattr(cfg, f.name)) for f in dataclasses.fields(cfg) if f.name not in _REHEARSAL_SEPARATE
    }
    if "aircraft_overrides" in rehearsal:  # pairs: recorded as objects (viewers type no list of pairs)
        rehearsal["aircraft_overrides"] = [{"key": k, "value": v} for k, v in rehearsal["aircraft_overrides"]]
    season = str(getattr(cfg, "season", ""))
    date, start = getattr(cfg, "date", None), getattr(cfg, "start", None)
    if date is not None or start is not None:
        season = ""
    try:  # the instant the start offset counts from: the exact start, the date's dawn, the season's
        ref = (
            start_utc(vehicle_params, season=season, date=date, start=start)
            if (season in SEASONS or date or start)
            else None
        )
    except ConfigError:  # a fly record of a vehicle at a site without this date's dawn
        ref = None
    dawn = ref if start is None else None
    offset = getattr(cfg, "start_offset_h", None)
    if connect is not None and ref is not None:  # fly: the start is the vehicle's clock
        offset = (t_start - ref) / 3600.0
    return {
        "format": CONFIG_FORMAT,
        "kind": "fly" if connect is not None else "rehearse",
        "season": season,
        "date": str(date) if date is not None else None,
        "planner": str(getattr(cfg, "planner", "")),
        "hours": float(getattr(cfg, "hours", math.nan)),
        "t_start": float(t_start),
        "t_start_utc": utc_iso(t_start),
        "date_utc": utc_iso(t_start)[:10],
        "dawn_utc": utc_iso(dawn) if dawn is not None else None,
        "start_offset_h": float(offset) if offset is not None else None,
        "site": params_to_dict(vehicle_params.site),
        "vehicle_params": _jsonable(params_to_dict(vehicle_params)),
        "planner_params": _jsonable(params_to_dict(planner_params or vehicle_params)),
        "nmpc": _jsonable(dataclasses.asdict(nmpc)),
        "loop": _jsonable(dataclasses.asdict(loop)) if loop is not None else None,
        "rehearsal": rehearsal,
        "vehicle_config": _jsonable(dataclasses.asdict(vehicle_config)) if vehicle_config is not None else None,
        "vehicle_command": [str(a) for a in (vehicle_command or ())],
        "connect": connect,
        "versions": dict(versions if versions is not None else version_metadata()),
    }


def config_schema() -> dict[str, Any]:
    """JSON Schema of the ``/config`` record: its top-level keys with descriptions, and the
    configuration dataclasses' fields with their units (generated from the dataclasses)."""
    from gcs_planner.log import topics
    from sitl_aircraft.params import Site

    def section(cls: Any, docs: Mapping[str, tuple[str, str]] | None = None) -> dict[str, Any]:
        if docs:
            missing = {k: v for k, v in docs.items() if k not in topics.FIELD_DOCS.get(cls, {})}
            topics.document(cls, missing)
        return topics.json_schema(cls)

    props: dict[str, Any] = {k: {"description": d} for k, d in CONFIG_KEYS.items()}
    for key in ("format", "kind", "season", "planner", "t_start_utc", "date_utc", "dawn_utc", "connect"):
        props[key]["type"] = "string"
    props["date"]["type"] = "string"
    for key in ("hours", "t_start", "start_offset_h"):
        props[key]["type"] = "number"
    props["hours"]["unit"] = props["start_offset_h"]["unit"] = "h"
    props["t_start"]["unit"] = "s"
    props["vehicle_command"].update({"type": "array", "items": {"type": "string"}})
    props["versions"].update(
        {
            "type": "object",
            "additionalProperties": {"type": "string"},
            "properties": {
                k: {"type": "string", "description": f"version of {k}"}
                for k in ("python", "numpy", PROJECT_DISTRIBUTION, "casadi", "pymavlink", "mcap")
            },
        }
    )
    props["site"].update(section(Site))
    props["vehicle_params"].update(section(AircraftParams))
    props["planner_params"].update(section(AircraftParams))
    try:
        from gcs_planner.nmpc.config import NmpcConfig

        props["nmpc"].update(section(NmpcConfig))
    except ImportError:  # pragma: no cover - casadi missing: the key is still described
        props["nmpc"]["type"] = "object"
    props["loop"].update(section(LoopConfig, _LOOP_DOCS))
    reh = section(RehearsalConfig, _REHEARSAL_DOCS)
    for name in _REHEARSAL_SEPARATE:
        reh["properties"].pop(name, None)
    reh["properties"]["aircraft_overrides"].update(
        {
            "type": "array",
            "items": {
                "type": "object",
                "title": "aircraft override",
                "required": ["key", "value"],
                "properties": {
                    "key": {
                        "type": "string",
                        "description": "dotted name of the aircraft value (site.latitude_deg, ...)",
                    },
                    "value": {"type": "number", "description": "the value, in the unit of that aircraft value"},
                },
            },
        }
    )
    reh["properties"]["aircraft_overrides"]["description"] = (
        "aircraft values by dotted name (the site of --site), applied to the vehicle's and the planner's aircraft"
    )
    props["rehearsal"].update(reh)
    from sitl_aircraft.vehicle import VehicleConfig

    props["vehicle_config"].update(section(VehicleConfig))
    for key in ("site", "vehicle_params", "planner_params", "nmpc", "loop", "rehearsal", "vehicle_config"):
        props[key]["description"] = CONFIG_KEYS[key]  # the section's own, not the class doc
        props[key].pop("title", None)
    return {
        "title": "hale.Config",
        "description": "The run's configuration in full, as validated (one message at the start; "
        "see gcs_planner.log.run_config). SI units unless a key says otherwise.",
        "type": "object",
        "properties": props,
        "required": ["format", "vehicle_params", "planner_params", "nmpc"],
    }


# ---------------------------------------------------------------------------------------- reading
def _fail(where: str, text: str, cls: type[RunConfigError] = RunConfigError) -> RunConfigError:
    return cls(f"{where}: {text}" if where else text)


def _coerce(hint: Any, value: Any, key: str, meta: Mapping[str, Any]) -> Any:
    """``value`` (from JSON) checked against the annotation ``hint`` and made that type."""
    origin, args = typing.get_origin(hint), typing.get_args(hint)
    if hint is Any:
        return value
    if origin in (typing.Union, types.UnionType):
        if value is None and type(None) in args:
            return None
        inner = [a for a in args if a is not type(None)]
        if len(inner) == 1:
            return _coerce(inner[0], value, key, meta)
        return value
    if dataclasses.is_dataclass(hint) and isinstance(hint, type):
        return _build(hint, value, key)
    if hint is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{key}: expected true or false, got {value!r}")
        return value
    if hint in (int, float):
        ok = isinstance(value, (int, float)) and not isinstance(value, bool)
        if hint is int and ok and not float(value).is_integer():
            ok = False
        if not ok:
            raise ConfigError(f"{key}: expected {'an integer' if hint is int else 'a number'}, got {value!r}")
        value = hint(value)
        rng = meta.get("range")
        if rng is not None and not (rng[0] <= value <= rng[1]):
            raise ConfigError(f"{key} = {value} is out of range [{rng[0]}, {rng[1]}]")
        return value
    if hint is str:
        if not isinstance(value, str):
            raise ConfigError(f"{key}: expected a string, got {value!r}")
        choices = meta.get("choices")
        if choices is not None and value not in choices:
            raise ConfigError(f"{key} = {value!r} is not one of {', '.join(choices)}")
        return value
    if isinstance(hint, type) and issubclass(hint, pathlib.PurePath):
        if not isinstance(value, str):
            raise ConfigError(f"{key}: expected a path, got {value!r}")
        return hint(value)
    if origin in (tuple, list) or hint in (tuple, list):
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"{key}: expected a list, got {value!r}")
        items = [a for a in args if a is not Ellipsis]
        if origin is tuple and items and Ellipsis not in args:
            if len(items) != len(value):
                raise ConfigError(f"{key}: expected a list of {len(items)}, got {value!r}")
            out = [_coerce(h, v, f"{key}[{i}]", {}) for i, (h, v) in enumerate(zip(items, value))]
        else:
            inner = items[0] if items else Any
            out = [_coerce(inner, v, f"{key}[{i}]", {}) for i, v in enumerate(value)]
        return tuple(out) if (origin is tuple or hint is tuple) else out
    if origin in (dict, Mapping) or hint in (dict, Mapping):
        if not isinstance(value, Mapping):
            raise ConfigError(f"{key}: expected a table, got {value!r}")
        return dict(value)
    return value


def _build(cls: Any, data: Any, path: str, skip: tuple[str, ...] = ()) -> Any:
    """A dataclass from its recorded mapping, every field checked against its annotation
    (unknown keys are an error, missing ones take the field's default)."""
    if not isinstance(data, Mapping):
        raise ConfigError(f"{path}: expected a table, got {type(data).__name__}")
    fields = {f.name: f for f in dataclasses.fields(cls) if f.name not in skip}
    unknown = sorted(set(data) - set(fields))
    if unknown:
        raise ConfigError(f"unknown key {path}.{unknown[0]}; allowed keys: {', '.join(sorted(fields))}")
    hints = typing.get_type_hints(cls)
    kwargs = {}
    for name, f in fields.items():
        if name not in data:
            if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:  # type: ignore[misc]
                raise ConfigError(f"missing key {path}.{name}")
            continue
        kwargs[name] = _coerce(hints.get(name, Any), data[name], f"{path}.{name}", f.metadata)
    try:
        return cls(**kwargs)
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"{path}: {exc}") from None


@dataclasses.dataclass(frozen=True)
class RecordedConfig:
    """A recording's ``/config``, validated again into the frozen dataclasses.

    Attributes:
        source: the recording (or ``""``).
        kind: ``"rehearse"`` or ``"fly"``.
        season, planner, hours, t_start, start_offset_h: what was flown.
        vehicle_params: the vehicle's (truth) parameters.
        planner_params: the planner's parameters.
        nmpc: the NMPC configuration (:class:`~gcs_planner.nmpc.NmpcConfig`).
        loop: the loop configuration (:class:`~gcs_planner.run_settings.LoopConfig`), or None.
        rehearsal: the recorded rehearsal fields (validated against ``RehearsalConfig``).
        vehicle_config: the vehicle's configuration (:class:`~sitl_aircraft.vehicle.VehicleConfig`), or None.
        vehicle_command: the vehicle's command line; connect: the ``fly`` URL.
        versions: software versions of the run.
        raw: the record as read.
    """

    source: str
    kind: str
    season: str
    planner: str
    hours: float
    t_start: float
    start_offset_h: float | None
    vehicle_params: AircraftParams
    planner_params: AircraftParams
    nmpc: Any
    loop: Any
    rehearsal: Mapping[str, Any]
    vehicle_config: Any
    vehicle_command: tuple[str, ...]
    connect: str | None
    versions: Mapping[str, str]
    raw: Mapping[str, Any]

    @classmethod
    def from_recording(cls, path: pathlib.Path | str) -> "RecordedConfig":
        """Read and validate the first ``/config`` of a recording.

        Raises:
            NoRecordedConfig: no ``/config``, or an older name-only one (message says which).
            RunConfigError: the recording cannot be read, or its ``/config`` is invalid.
        """
        payload = read_config_payload(path)
        return cls.from_dict(payload, str(path))

    @classmethod
    def from_dict(cls, data: Mapping[str, Any] | None, where: str = "") -> "RecordedConfig":
        """Validate a ``/config`` payload (see :meth:`from_recording`)."""
        if data is None:
            raise _fail(where, "the recording has no /config message", NoRecordedConfig)
        if not isinstance(data, Mapping):
            raise _fail(where, f"/config is not a JSON object ({type(data).__name__})")
        fmt = data.get("format")
        if fmt is None:
            raise _fail(
                where,
                f"/config names its configuration only (a recording older than the {CONFIG_FORMAT} layout)",
                NoRecordedConfig,
            )
        if fmt != CONFIG_FORMAT:
            raise _fail(
                where, f"/config format {fmt!r} is not {CONFIG_FORMAT!r} (written by another version of gcs-planner)"
            )
        unknown = sorted(set(data) - set(CONFIG_KEYS))
        if unknown:
            raise _fail(where, f"unknown /config key {unknown[0]!r}; allowed keys: {', '.join(CONFIG_KEYS)}")
        try:
            return cls._validated(data, where)
        except ConfigError as exc:
            raise _fail(where, f"invalid /config: {exc}") from None

    @classmethod
    def _validated(cls, data: Mapping[str, Any], where: str) -> "RecordedConfig":
        from gcs_planner.nmpc.config import nmpc_config_from_dict

        for key in ("vehicle_params", "planner_params", "nmpc"):
            if key not in data:
                raise ConfigError(f"missing key {key}")
        truth = _params(data["vehicle_params"], "vehicle_params")
        model = _params(data["planner_params"], "planner_params")
        nmpc = nmpc_config_from_dict(data["nmpc"], "nmpc")
        site = data.get("site")
        if site is not None and site != params_to_dict(truth.site):
            raise ConfigError("site does not match vehicle_params.site")
        loop = None
        if data.get("loop") is not None:
            loop = _build(LoopConfig, data["loop"], "loop")
        rehearsal = _pairs_of_overrides(data.get("rehearsal") or {})
        if rehearsal:
            _build(RehearsalConfig, rehearsal, "rehearsal", skip=_REHEARSAL_SEPARATE)
        kind = data.get("kind", "rehearse")
        if kind not in ("rehearse", "fly"):
            raise ConfigError(f"kind = {kind!r} is not rehearse or fly")
        season = data.get("season", rehearsal.get("season", ""))
        planner = data.get("planner", rehearsal.get("planner", ""))
        hours, t_start, offset = data.get("hours"), data.get("t_start"), data.get("start_offset_h")
        for key, v in (("season", season), ("planner", planner)):
            if not isinstance(v, str):
                raise ConfigError(f"{key}: expected a string, got {v!r}")
        for key, v in (("hours", hours), ("t_start", t_start), ("start_offset_h", offset)):
            if v is not None and (isinstance(v, bool) or not isinstance(v, (int, float))):
                raise ConfigError(f"{key}: expected a number, got {v!r}")
        if t_start is None:
            raise ConfigError("missing key t_start")
        vehicle_config = None
        if data.get("vehicle_config") is not None:
            from sitl_aircraft.vehicle import vehicle_config_from_dict

            vehicle_config = vehicle_config_from_dict(dict(data["vehicle_config"]))  # validated, naming the key
        cmd = data.get("vehicle_command") or []
        if not isinstance(cmd, list) or not all(isinstance(a, str) for a in cmd):
            raise ConfigError("vehicle_command: expected a list of strings")
        versions = data.get("versions") or {}
        if not isinstance(versions, Mapping):
            raise ConfigError("versions: expected a table")
        return cls(
            source=where,
            kind=kind,
            season=season,
            planner=planner,
            hours=float(hours) if hours is not None else math.nan,
            t_start=float(t_start),
            start_offset_h=float(offset) if offset is not None else None,
            vehicle_params=truth,
            planner_params=model,
            nmpc=nmpc,
            loop=loop,
            rehearsal=dict(rehearsal),
            vehicle_config=vehicle_config,
            vehicle_command=tuple(cmd),
            connect=data.get("connect"),
            versions=dict(versions),
            raw=dict(data),
        )

    def station_radii(self) -> tuple[float, float]:
        """(soft, hard) station radius flown [m]: the vehicle's ``limits.station_radius*`` with
        the recorded rehearsal's ``station`` override on top (validated when the record was read)."""
        from gcs_planner.planning_config import StationOverride

        st = build_config(StationOverride, self.rehearsal.get("station") or {}, "rehearsal.station").resolve(
            self.vehicle_params
        )
        return st.radius, st.radius_hard

    # ------------------------------------------------------------------------------ --like
    def rehearsal_config(self, workdir: pathlib.Path, **overrides: Any) -> Any:
        """The :class:`~gcs_planner.run_settings.RehearsalConfig` that flies this run again: the
        recorded fields, the recorded aircraft values written as TOML files into ``workdir``
        (they must exist while the rehearsal starts), the recorded NMPC configuration; then
        ``overrides`` (fields of ``RehearsalConfig``) on top.

        Raises:
            RunConfigError: an override names no field, or the recording is not rehearsable.
        """
        from sitl_aircraft.mission import SEASONS, dawn_utc

        names = {f.name for f in dataclasses.fields(RehearsalConfig)}
        bad = sorted(set(overrides) - names)
        if bad:
            raise _fail(self.source, f"--like: {bad[0]!r} is not a rehearsal option")
        rec = _build(RehearsalConfig, self.rehearsal, "rehearsal", skip=_REHEARSAL_SEPARATE) if self.rehearsal else None
        kwargs: dict[str, Any] = {}
        if rec is not None:
            kwargs = {
                f.name: getattr(rec, f.name)
                for f in dataclasses.fields(rec)
                if f.name not in _NOT_REPEATED and f.name not in _REHEARSAL_SEPARATE and f.name in self.rehearsal
            }
        kwargs.update(season=self.season, planner=self.planner, hours=self.hours)
        if self.kind == "fly" or "start_offset_h" not in kwargs:
            offset = self.start_offset_h
            if offset is None and self.season in SEASONS:
                offset = (self.t_start - dawn_utc(SEASONS[self.season], self.vehicle_params.site)) / 3600.0
            kwargs["start_offset_h"] = offset or 0.0
        if self.kind == "fly":
            kwargs.pop("vehicle_args", None)
        if not math.isfinite(kwargs["hours"]):
            raise _fail(self.source, "--like: the recording does not say how many hours were flown")
        workdir = pathlib.Path(workdir)
        workdir.mkdir(parents=True, exist_ok=True)
        truth = write_aircraft_toml(self.vehicle_params, workdir / "vehicle_aircraft.toml")
        kwargs["aircraft"] = str(truth)
        kwargs["planner_aircraft"] = None
        if self.planner_params != self.vehicle_params:
            kwargs["planner_aircraft"] = str(
                write_aircraft_toml(self.planner_params, workdir / "planner_aircraft.toml")
            )
        if "nmpc_config" in names:
            kwargs["nmpc_config"] = self.nmpc
        if self.vehicle_config is not None and self.kind == "rehearse":
            # the fence and the LOITER circle the rehearsal set from its station follow the
            # station again (another --radius or planning file), the ones the file set stay
            vc, (soft, hard) = self.vehicle_config, self.station_radii()
            if vc.station.radius == hard:
                vc = dataclasses.replace(vc, station=dataclasses.replace(vc.station, radius=0.0))
            if vc.autopilot.orbit_radius == soft:
                vc = dataclasses.replace(vc, autopilot=dataclasses.replace(vc.autopilot, orbit_radius=0.0))
            kwargs["vehicle_config"] = str(write_vehicle_toml(vc, workdir / "vehicle.toml"))
        kwargs.update(overrides)
        return RehearsalConfig(**kwargs)


def _pairs_of_overrides(rehearsal: Any) -> Any:
    """The recorded rehearsal with its ``aircraft_overrides`` as [key, value] pairs, the form
    :class:`~gcs_planner.run_settings.RehearsalConfig` takes: recorded as ``{"key", "value"}``
    objects, as pairs by recordings before those (both read)."""
    over = rehearsal.get("aircraft_overrides") if isinstance(rehearsal, Mapping) else None
    if not isinstance(over, list) or not any(isinstance(o, Mapping) for o in over):
        return rehearsal
    pairs = []
    for i, o in enumerate(over):
        if not isinstance(o, Mapping) or set(o) != {"key", "value"}:
            raise ConfigError(f"rehearsal.aircraft_overrides[{i}]: expected an object of key and value, got {o!r}")
        pairs.append([o["key"], o["value"]])
    return {**rehearsal, "aircraft_overrides": pairs}


def _params(data: Any, key: str) -> AircraftParams:
    if not isinstance(data, Mapping):
        raise ConfigError(f"{key}: expected a table, got {type(data).__name__}")
    try:
        return params_from_dict(data)
    except ConfigError as exc:
        text = str(exc)
        # build_config names keys from the top of the table: say which table
        raise ConfigError(f"{key}: {text}") from None


def read_config_payload(path: pathlib.Path | str) -> Mapping[str, Any] | None:
    """The first ``/config`` payload of a recording (None if it has none).

    Raises:
        RunConfigError: the recording cannot be read or its ``/config`` is not JSON.
    """
    from gcs_planner.log.reader import RecordingError, open_recording
    from gcs_planner.log.topics import CONFIG_TOPIC

    try:
        reader = open_recording(path)
        for msg in reader.iter_messages([CONFIG_TOPIC]):
            return msg.json()
    except RecordingError as exc:
        raise RunConfigError(str(exc)) from None
    return None


# ---------------------------------------------------------------------------------------- fallback
def vehicle_params_of(
    payload: Mapping[str, Any] | None, where: str = ""
) -> tuple[AircraftParams, str, RecordedConfig | None]:
    """The vehicle's (truth) parameters of a recording from its ``/config`` payload, where they
    came from, and the validated record.

    A full record gives its ``vehicle_params``.  Only when the recording has none (no
    ``/config``, or an older name-only one) does this fall back: to the preset or file the old
    record names, else ``martin2018``, with an :class:`AssumedConfigWarning` naming what is
    assumed.

    Raises:
        RunConfigError: the ``/config`` is a full record but invalid.
    """
    try:
        rc = RecordedConfig.from_dict(payload, where)
    except NoRecordedConfig as exc:
        params, note = _assumed_params(payload)
        warnings.warn(
            AssumedConfigWarning(
                f"{exc}; assuming {note} for the vehicle's values (battery capacity, mass, altitude "
                "band, station, site, solar input)"
            ),
            stacklevel=2,
        )
        return params, f"assumed {note}", None
    return rc.vehicle_params, f"/config vehicle_params ({rc.vehicle_params.name})", rc


def _assumed_params(payload: Mapping[str, Any] | None) -> tuple[AircraftParams, str]:
    name = payload.get("aircraft") if isinstance(payload, Mapping) else None
    if isinstance(name, str) and name:
        if name in PRESETS:
            return load_params(name), f"preset {name} (named by /config)"
        if pathlib.Path(name).is_file():
            try:
                return load_params(name), f"aircraft file {name} as it is now (named by /config)"
            except ConfigError:
                return load_params(
                    "martin2018"
                ), f"preset martin2018 (aircraft file {name} named by /config is invalid now)"
        return load_params("martin2018"), f"preset martin2018 (aircraft file {name} named by /config is gone)"
    return load_params("martin2018"), "preset martin2018"


# ---------------------------------------------------------------------------------------- TOML
def _toml_value(v: Any, key: str) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if not math.isfinite(v):
            raise RunConfigError(f"{key} = {v} cannot be written to TOML")
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x, f"{key}[]") for x in v) + "]"
    raise RunConfigError(f"{key}: cannot write a {type(v).__name__} to TOML")


def _toml_lines(table: Mapping[str, Any], prefix: str = "") -> list[str]:
    lines = [f"{k} = {_toml_value(v, prefix + k)}" for k, v in table.items() if not isinstance(v, Mapping)]
    for k, v in table.items():
        if isinstance(v, Mapping):
            lines += ["", f"[{prefix}{k}]", *_toml_lines(v, f"{prefix}{k}.")]
    return lines


def write_vehicle_toml(config: Any, path: pathlib.Path) -> pathlib.Path:
    """Write a :class:`~sitl_aircraft.vehicle.VehicleConfig` in full as the vehicle's TOML
    (``load_vehicle_config(path) == config``)."""
    from sitl_aircraft.vehicle import load_vehicle_config

    path = pathlib.Path(path)
    path.write_text(
        "# the vehicle's configuration (gcs_planner)\n" + "\n".join(_toml_lines(dataclasses.asdict(config))) + "\n",
        encoding="utf-8",
    )
    if load_vehicle_config(path) != config:  # pragma: no cover - the writer is exact for these types
        raise RunConfigError(f"{path}: the vehicle configuration does not survive TOML")
    return path


def write_aircraft_toml(params: AircraftParams, path: pathlib.Path) -> pathlib.Path:
    """Write ``params`` in full as an aircraft TOML file (``load_params(path) == params``)."""
    text = "# aircraft parameters taken from a recording's /config (gcs_planner.log.run_config)\n"
    text += "\n".join(_toml_lines(params_to_dict(params))) + "\n"
    path = pathlib.Path(path)
    path.write_text(text, encoding="utf-8")
    back = load_params(path)
    if back != params:  # pragma: no cover - the writer is exact for these types
        raise RunConfigError(f"{path}: the aircraft parameters do not survive TOML")
    return path

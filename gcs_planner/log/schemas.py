"""The JSON schemas of a recording's channels, topic by topic (:data:`KNOWN_TOPICS`).

Generated from the payload dataclasses of :mod:`gcs_planner.log.topics`, Foxglove's
published definitions (:mod:`gcs_planner.log.foxglove`), the vehicle's parameter table and
the run configuration (:func:`gcs_planner.log.run_config.config_schema`); each built on first
use.  The recorder (:mod:`gcs_planner.log.writer`) registers them; readers check against them.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import threading
from collections.abc import Mapping
from types import MappingProxyType
from typing import Any, Final

from gcs_planner.log import foxglove as fx
from gcs_planner.log import topics
from gcs_planner.log.encoding import PROJECT_DISTRIBUTION
from gcs_planner.log.topics import FRAME_SCHEMA_NAME, LOCATION_TOPIC

__all__ = ["FRAME_SCHEMA", "KNOWN_TOPICS", "UNTYPED_SCHEMA", "TopicSchema"]


@dataclasses.dataclass(frozen=True)
class TopicSchema:
    """JSON schema of a topic: ``name`` is the MCAP schema name, ``schema`` the JSON Schema."""

    name: str
    schema: Mapping[str, Any]

    def encoded(self) -> bytes:
        """The schema as compact UTF-8 JSON bytes, as stored in the MCAP Schema record."""
        return json.dumps(dict(self.schema), separators=(",", ":")).encode()


def _foxglove_schema(name: str) -> TopicSchema:
    """``foxglove.<name>``, generated from Foxglove's published definition
    (:func:`gcs_planner.log.foxglove.foxglove_schema`)."""
    return TopicSchema(name=f"foxglove.{name}", schema=MappingProxyType(fx.foxglove_schema(name)))


#: Schema of the raw-frame channels (one MAVLink frame a message, ids from its header).
FRAME_SCHEMA: Final = TopicSchema(
    name=FRAME_SCHEMA_NAME,
    schema=MappingProxyType(
        {
            "title": FRAME_SCHEMA_NAME,
            "description": "One MAVLink frame exactly as on the wire (magic byte through CRC and signature), "
            "base64, with the ids of its header; the dialect is in the channel metadata.",
            "type": "object",
            "properties": {
                "frame": {
                    "type": "string",
                    "contentEncoding": "base64",
                    "description": "the complete frame, base64 (MAVLink 2, or 1 if the peer sent one)",
                },
                "msgid": {"type": "integer", "description": "message id of the frame's header", "unit": "-"},
                "sysid": {"type": "integer", "description": "system id of the sender", "unit": "-"},
                "compid": {"type": "integer", "description": "component id of the sender", "unit": "-"},
            },
            "required": ["frame"],
        }
    ),
)


#: Permissive schema for topics that are not in :data:`KNOWN_TOPICS` (its empty ``properties``
#: let Foxglove's reader accept the channel and show the messages as they are).
UNTYPED_SCHEMA: Final = TopicSchema(
    name="hale.Untyped",
    schema=MappingProxyType(
        {
            "title": "hale.Untyped",
            "description": "Any JSON object.",
            "type": "object",
            "properties": {},
            "additionalProperties": True,
        }
    ),
)


_NULL_NOTE: Final = " Floats that are not finite are written as null."


def _dataclass_schema(name: str, cls: type, description: str) -> TopicSchema:
    """The schema of a payload dataclass of :mod:`gcs_planner.log.topics`, generated from its fields
    (type, unit, description); more keys are allowed (readers ignore them)."""
    schema = topics.json_schema(cls, title=name, description=description + _NULL_NOTE)
    schema["additionalProperties"] = True
    return TopicSchema(name=name, schema=MappingProxyType(schema))


#: The channels whose payload is a dataclass: topic -> (schema name, dataclass, description).
_DATACLASS_TOPICS: Final = {
    topics.STATE_TOPIC: (
        "hale.VehicleState",
        topics.VehicleState,
        "Vehicle state decoded from telemetry (HALE_STATE), north-east-up frame about the "
        "station centre. SI units and radians; each field gives its unit.",
    ),
    topics.PLAN_TOPIC: (
        "hale.Plan",
        topics.PlanRecord,
        "A time-tagged plan as uplinked to the vehicle, with its whole predicted horizon (times "
        "in vehicle seconds since the UNIX epoch, SI units).",
    ),
    topics.SOLVE_TOPIC: (
        "hale.SolveStats",
        topics.SolveRecord,
        "Statistics of one planner call (status, iterations, wall times, objective, policy taken on failure).",
    ),
    topics.EVENT_TOPIC: (
        "hale.Event",
        topics.EventRecord,
        "A discrete event of the run (mode change, failsafe, plan acked/rejected, error).",
    ),
    topics.COVERAGE_TOPIC: (
        "hale.Coverage",
        topics.CoverageRecord,
        "The surveillance sensor's coverage at each vehicle state: coverage range c(h) of "
        "Hosseini & Mesbahi eq. (1) and the coverage integral of eq. (13) since the first state.",
    ),
    topics.FORECAST_TOPIC: (
        "hale.Forecast",
        topics.ForecastRecord,
        "An energy forecast through the coming night from a measured state (battery margin, "
        "survival, full and sunset times).",
    ),
}


def _config_schema() -> TopicSchema:
    from gcs_planner.log.run_config import config_schema

    return TopicSchema(name="hale.Config", schema=MappingProxyType(config_schema()))


def _params_schema() -> TopicSchema:
    """The vehicle's MAVLink parameters (``PARAM_VALUE``, REAL32), listed from the vehicle's
    parameter table with their units."""
    from sitl_aircraft.vehicle import PARAM_SPECS

    table = {spec.name: (spec.unit, f"{spec.doc} (range {spec.lo:g} to {spec.hi:g})") for spec in PARAM_SPECS}
    number = {k: {"type": "number"} for k in table}
    schema = topics.table_schema(
        "hale.Params",
        "The vehicle's parameter set as read over MAVLink (PARAM_VALUE, REAL32).",
        table,
        number,
    )
    schema["additionalProperties"] = {"type": "number"}
    return TopicSchema(name="hale.Params", schema=MappingProxyType(schema))


def _summary_schema() -> TopicSchema:
    kinds = {k: {"type": "number"} for k in topics.SUMMARY_FIELDS}
    for k in (
        "season",
        "planner",
        "mcap",
        "date",
        "t_start_utc",
        "aborted",
        "battery_empty",
        "t_station_lost_utc",
        "station_lost_reason",
    ):
        kinds[k] = {"type": "string"}
    for k in (
        "n_solves",
        "n_failed",
        "n_unrecovered",
        "n_rejected",
        "n_plans",
        "iterations_max",
        "frames_rx",
        "frames_tx",
        "vehicle_breaches",
        "mcap_bytes",
        "rx_dropped_foreign",
        "rx_bad_signature",
        "states_rejected",
        "state_jumps",
        "rebinds",
        "plans_flown",
        "stalls",
        "breaches",
    ):
        kinds[k] = {"type": "integer"}
    kinds["interrupted"] = {"type": "boolean"}
    kinds["signing"] = {"type": "boolean"}
    kinds["nmpc_compiled"] = {"type": "boolean"}
    kinds["station_held"] = {"type": "boolean"}
    schema = topics.table_schema(
        "hale.Summary",
        "Summary of the run, written once at its end." + _NULL_NOTE,
        topics.SUMMARY_FIELDS,
        kinds,
    )
    return TopicSchema(name="hale.Summary", schema=MappingProxyType(schema))


def _versions_schema() -> TopicSchema:
    schema = {
        "title": "hale.Versions",
        "description": "Software versions of the run (distribution name -> version).",
        "type": "object",
        "properties": {
            k: {"type": "string", "description": f"version of {k}"}
            for k in ("python", "numpy", PROJECT_DISTRIBUTION, "casadi", "pymavlink", "mcap")
        },
        "additionalProperties": {"type": "string"},
    }
    return TopicSchema(name="hale.Versions", schema=MappingProxyType(schema))


class _SchemaRegistry(Mapping[str, TopicSchema]):
    """Topic -> schema, each built on first use (the schemas are generated from dataclasses,
    some of them in modules the recorder must not import when it is itself imported)."""

    def __init__(self, builders: Mapping[str, Any]) -> None:
        self._builders = dict(builders)
        self._built: dict[str, TopicSchema] = {}
        self._lock = threading.Lock()

    def __getitem__(self, topic: str) -> TopicSchema:
        with self._lock:
            got = self._built.get(topic)
            if got is None:
                builder = self._builders[topic]
                got = builder if isinstance(builder, TopicSchema) else builder()
                self._built[topic] = got
            return got

    def __iter__(self):  # type: ignore[no-untyped-def]
        return iter(self._builders)

    def __len__(self) -> int:
        return len(self._builders)

    def __repr__(self) -> str:
        return f"KNOWN_TOPICS({', '.join(self._builders)})"


#: Registry of the JSON topics this project writes, topic -> schema (generated from the
#: payload dataclasses of :mod:`gcs_planner.log.topics` and the run configuration). Read-only.
KNOWN_TOPICS: Final[Mapping[str, TopicSchema]] = _SchemaRegistry(
    {
        **{topic: functools.partial(_dataclass_schema, *spec) for topic, spec in _DATACLASS_TOPICS.items()},
        LOCATION_TOPIC: functools.partial(_foxglove_schema, "LocationFix"),
        fx.LOG_TOPIC: functools.partial(_foxglove_schema, "Log"),
        fx.SCENE_TOPIC: functools.partial(_foxglove_schema, "SceneUpdate"),
        fx.MAP_STATION_TOPIC: functools.partial(_foxglove_schema, "GeoJSON"),
        fx.MAP_HORIZON_TOPIC: functools.partial(_foxglove_schema, "GeoJSON"),
        "/config": _config_schema,
        "/params": _params_schema,
        "/summary": _summary_schema,
        "/versions": _versions_schema,
    }
)

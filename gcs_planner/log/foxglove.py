"""Foxglove's well-known messages in a recording: their JSON Schemas, and the views the recorder
derives from what it records (events as ``foxglove.Log``, the station, the flown path and the
planned horizon as ``foxglove.SceneUpdate`` and ``foxglove.GeoJSON``).

The schemas are not copied by hand: each one is generated from Foxglove's published message
definitions as the pinned ``foxglove-schemas-protobuf`` package ships them (the protobuf
descriptor gives the fields and their types, the package's type stubs their descriptions), in
Foxglove's JSON conventions: a time is ``{"sec", "nsec"}``, an enum an integer (``oneOf`` of
``const`` values with their names), a repeated field an array, ``bytes`` a base64 string.  Every
message is built with the package's protobuf class (a field of the wrong name or type raises)
and then written as that JSON, so it fits the definition it names.

Frames: the 3D entities are in frame ``station``: east-north-up about the station centre
(x east, y north, z altitude above mean sea level, m).  The project's own north-east frame
(``VehicleState.x`` north, ``.y`` east) is turned into it here, at this one edge.  GeoJSON
coordinates are [longitude, latitude] in degrees (WGS-84 tangent plane about the centre,
:mod:`sitl_aircraft.geodesy`).
"""

from __future__ import annotations

import ast
import base64
import dataclasses
import functools
import importlib
import importlib.metadata
import importlib.resources
import json
import math
from collections.abc import Mapping, Sequence
from types import SimpleNamespace
from typing import Any, Final

from google.protobuf.descriptor import Descriptor, EnumDescriptor, FieldDescriptor

from gcs_planner.log import topics as tp

__all__ = [
    "FOXGLOVE_SCHEMAS_DISTRIBUTION",
    "LOG_LEVELS",
    "LOG_TOPIC",
    "MAP_HORIZON_TOPIC",
    "MAP_STATION_TOPIC",
    "MAV_SEVERITY_LEVELS",
    "SCENE_FRAME",
    "SCENE_TOPIC",
    "FoxgloveViews",
    "Station",
    "foxglove_schema",
    "message",
    "to_json",
]

#: The package whose message definitions the schemas are generated from.
FOXGLOVE_SCHEMAS_DISTRIBUTION: Final = "foxglove-schemas-protobuf"
#: Events and status text as ``foxglove.Log`` (Log panel).
LOG_TOPIC: Final = "/log"
#: Station circles, flown path and planned horizon as ``foxglove.SceneUpdate`` (3D panel).
SCENE_TOPIC: Final = "/scene"
#: The station's circles as ``foxglove.GeoJSON`` (Map panel), once.
MAP_STATION_TOPIC: Final = "/map/station"
#: The planned horizon as ``foxglove.GeoJSON`` (Map panel), with each plan.
MAP_HORIZON_TOPIC: Final = "/map/horizon"
#: Frame of the 3D entities: east-north-up about the station centre, m.
SCENE_FRAME: Final = "station"
#: Event severity -> ``foxglove.Log.Level`` (UNKNOWN 0, DEBUG 1, INFO 2, WARNING 3, ERROR 4, FATAL 5).
LOG_LEVELS: Final[Mapping[str, int]] = {"debug": 1, "info": 2, "warning": 3, "error": 4, "fatal": 5}
#: MAVLink ``MAV_SEVERITY`` (STATUSTEXT.severity) -> ``foxglove.Log.Level``: EMERGENCY, ALERT,
#: CRITICAL -> FATAL; ERROR -> ERROR; WARNING -> WARNING; NOTICE, INFO -> INFO; DEBUG -> DEBUG.
MAV_SEVERITY_LEVELS: Final[Mapping[int, int]] = {0: 5, 1: 5, 2: 5, 3: 4, 4: 3, 5: 2, 6: 2, 7: 1}
#: Flown-path points per 3D segment (one entity each, kept for the whole recording).
PATH_SEGMENT_POINTS: Final = 60
#: Points of a drawn station circle.
CIRCLE_POINTS: Final = 72

_TIME_KINDS: Final = {"google.protobuf.Timestamp": "time", "google.protobuf.Duration": "duration"}
_INTEGER_TYPES: Final = {
    FieldDescriptor.TYPE_INT32,
    FieldDescriptor.TYPE_INT64,
    FieldDescriptor.TYPE_SINT32,
    FieldDescriptor.TYPE_SINT64,
    FieldDescriptor.TYPE_SFIXED32,
    FieldDescriptor.TYPE_SFIXED64,
}
_UNSIGNED_TYPES: Final = {
    FieldDescriptor.TYPE_UINT32,
    FieldDescriptor.TYPE_UINT64,
    FieldDescriptor.TYPE_FIXED32,
    FieldDescriptor.TYPE_FIXED64,
}


# ------------------------------------------------------------------------------ schemas
def _module(proto_file: str) -> Any:
    """The ``foxglove_schemas_protobuf`` module of a proto file (``foxglove/Log.proto``)."""
    stem = proto_file.rsplit("/", 1)[-1].removesuffix(".proto")
    return importlib.import_module(f"foxglove_schemas_protobuf.{stem}_pb2")


@functools.cache
def _stub_docs(proto_file: str) -> dict[str, Any]:
    """Descriptions from the package's type stub of one proto file: ``{message: (doc,
    {field: doc}, {enum: (doc, {value: doc})})}`` for its top-level messages."""
    stem = proto_file.rsplit("/", 1)[-1].removesuffix(".proto")
    text = (importlib.resources.files("foxglove_schemas_protobuf") / f"{stem}_pb2.pyi").read_text()
    out: dict[str, Any] = {}

    def member_docs(body: list[ast.stmt]) -> dict[str, str]:
        docs: dict[str, str] = {}
        for i, node in enumerate(body):  # a field's docstring follows its annotation (or property)
            if isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name):
                nxt = body[i + 1] if i + 1 < len(body) else None
                if (
                    isinstance(nxt, ast.Expr)
                    and isinstance(nxt.value, ast.Constant)
                    and isinstance(nxt.value.value, str)
                ):
                    docs[node.target.id] = nxt.value.value.strip()
            elif isinstance(node, ast.FunctionDef) and ast.get_docstring(node):
                docs[node.name] = (ast.get_docstring(node) or "").strip()
        return docs

    for node in ast.parse(text).body:
        if not isinstance(node, ast.ClassDef):
            continue
        enums: dict[str, tuple[str, dict[str, str]]] = {}
        for inner in node.body:
            if (
                isinstance(inner, ast.ClassDef)
                and inner.name.startswith("_")
                and inner.name.endswith("EnumTypeWrapper")
            ):
                enum = inner.name[1:].removesuffix("EnumTypeWrapper")
                doc = next(
                    (ast.get_docstring(c) or "" for c in node.body if isinstance(c, ast.ClassDef) and c.name == enum),
                    "",
                )
                enums[enum] = (doc.strip(), member_docs(inner.body))
        out[node.name] = ((ast.get_docstring(node) or "").strip(), member_docs(node.body), enums)
    return out


def _docs_of(desc: Descriptor) -> tuple[str, dict[str, str], dict[str, Any]]:
    return _stub_docs(desc.file.name).get(desc.name, ("", {}, {}))


def _enum_schema(enum: EnumDescriptor, owner: Descriptor) -> dict[str, Any]:
    _, values = _docs_of(owner)[2].get(enum.name, ("", {}))
    one_of = []
    for v in enum.values:
        item: dict[str, Any] = {"title": v.name, "const": v.number}
        if values.get(v.name):
            item["description"] = values[v.name]
        one_of.append(item)
    return {"title": enum.full_name, "oneOf": one_of}


def _field_schema(f: FieldDescriptor, owner: Descriptor, depth: int) -> dict[str, Any]:
    if f.type == FieldDescriptor.TYPE_MESSAGE:
        kind = _TIME_KINDS.get(f.message_type.full_name)
        if kind is not None:
            sec: dict[str, Any] = {"type": "integer"}
            if kind == "time":
                sec["minimum"] = 0
            s: dict[str, Any] = {
                "type": "object",
                "title": kind,
                "properties": {"sec": sec, "nsec": {"type": "integer", "minimum": 0, "maximum": 999_999_999}},
            }
        else:
            s = _message_schema(f.message_type, depth + 1)
    elif f.type == FieldDescriptor.TYPE_ENUM:
        s = _enum_schema(f.enum_type, owner)
    elif f.type in (FieldDescriptor.TYPE_DOUBLE, FieldDescriptor.TYPE_FLOAT):
        s = {"type": "number"}
    elif f.type in _INTEGER_TYPES:
        s = {"type": "integer"}
    elif f.type in _UNSIGNED_TYPES:
        s = {"type": "integer", "minimum": 0}
    elif f.type == FieldDescriptor.TYPE_BOOL:
        s = {"type": "boolean"}
    elif f.type == FieldDescriptor.TYPE_BYTES:
        s = {"type": "string", "contentEncoding": "base64"}
    else:
        s = {"type": "string"}
    doc = _docs_of(owner)[1].get(f.name, "")
    if f.is_repeated:
        s = {"type": "array", "items": s}
        head, _, last = doc.rpartition("\n")
        if last.startswith("length ") and last[7:].isdigit():  # the definition's fixed length
            s["minItems"] = s["maxItems"] = int(last[7:])
            doc = head
    if doc:
        s["description"] = doc
    return s


def _message_schema(desc: Descriptor, depth: int = 0) -> dict[str, Any]:
    if depth > 12:  # Foxglove's messages nest a few levels; a cycle would be a package defect
        raise RecursionError(f"{desc.full_name} nests deeper than 12 levels")
    doc = _docs_of(desc)[0]
    schema: dict[str, Any] = {"title": desc.full_name}
    if doc:
        schema["description"] = doc
    schema["type"] = "object"
    schema["properties"] = {f.name: _field_schema(f, desc, depth) for f in desc.fields}
    return schema


@functools.cache
def _class(name: str) -> Any:
    return getattr(_module(f"foxglove/{name}.proto"), name)


@functools.cache
def _schema_json(name: str) -> str:
    schema = _message_schema(_class(name).DESCRIPTOR)
    version = importlib.metadata.version(FOXGLOVE_SCHEMAS_DISTRIBUTION)
    schema["$comment"] = (
        f"Generated from Foxglove's published definition of foxglove.{name} ({FOXGLOVE_SCHEMAS_DISTRIBUTION} {version})"
    )
    return json.dumps(schema)


def foxglove_schema(name: str) -> dict[str, Any]:
    """The JSON Schema of ``foxglove.<name>`` (``"LocationFix"``, ``"Log"``, ``"SceneUpdate"``,
    ``"GeoJSON"``, ...), generated from its published definition (a fresh copy each call)."""
    return json.loads(_schema_json(name))


# ------------------------------------------------------------------------------ messages
def message(type_name: str, /, **fields: Any) -> Any:
    """A ``foxglove.<type_name>`` protobuf message of the published class, from keyword fields
    (nested messages as dicts; a time as ``{"sec", "nsec"}`` via :func:`stamp`).

    Raises:
        ValueError, TypeError: a field the definition does not have, or of the wrong type.
    """
    return _class(type_name)(**fields)


def stamp(msg: Any, t_s: float) -> None:
    """Set a ``google.protobuf.Timestamp``/``Duration`` field message to ``t_s`` seconds."""
    sec = math.floor(t_s)
    nsec = min(round((t_s - sec) * 1e9), 999_999_999)
    msg.seconds, msg.nanos = int(sec), int(nsec)


def to_json(msg: Any) -> dict[str, Any]:
    """A protobuf message of the package as Foxglove's JSON: every field without presence with
    its value (defaults included), optional fields only when set, times as ``{"sec", "nsec"}``,
    enums as integers, bytes as base64."""
    out: dict[str, Any] = {}
    for f in msg.DESCRIPTOR.fields:
        if f.has_presence and not f.is_repeated and not msg.HasField(f.name):
            continue
        value = getattr(msg, f.name)
        out[f.name] = [_value(f, v) for v in value] if f.is_repeated else _value(f, value)
    return out


def _value(f: FieldDescriptor, v: Any) -> Any:
    if f.type == FieldDescriptor.TYPE_MESSAGE:
        if f.message_type.full_name in _TIME_KINDS:
            return {"sec": int(v.seconds), "nsec": int(v.nanos)}
        return to_json(v)
    if f.type == FieldDescriptor.TYPE_BYTES:
        return base64.b64encode(v).decode("ascii")
    return v


# ------------------------------------------------------------------------------ views
@dataclasses.dataclass(frozen=True)
class Station:
    """The station as the recording's ``/config`` gives it: centre (deg), soft and hard radius
    (m), the lowest allowed altitude (m MSL, where the circles are drawn)."""

    latitude_deg: float
    longitude_deg: float
    radius: float
    radius_hard: float
    h_min: float

    @classmethod
    def of_config(cls, config: Mapping[str, Any]) -> Station | None:
        """The station of a ``/config`` payload: the site, the vehicle's limits and the run's
        station override (``rehearsal.station``, resolved as
        :meth:`sitl_aircraft.mission.Station.of` does), or None when the payload holds none (an
        older or partial record)."""
        from sitl_aircraft.mission import Station as Radii
        from sitl_aircraft.params import ConfigError

        try:
            site, lim = config["site"], config["vehicle_params"]["limits"]
            override = (config.get("rehearsal") or {}).get("station") or {}
            numbers = [
                float(v)
                for v in (
                    site["latitude_deg"],
                    site["longitude_deg"],
                    lim["station_radius"],
                    lim["station_radius_hard"],
                    lim["h_min"],
                    override.get("radius") or 0.0,
                    override.get("radius_hard") or 0.0,
                )
            ]
        except (AttributeError, KeyError, TypeError, ValueError):
            return None
        if not all(math.isfinite(v) for v in numbers):
            return None
        lat, lon, r, rh, h_min, r_set, rh_set = numbers
        limits = SimpleNamespace(limits=SimpleNamespace(station_radius=r, station_radius_hard=rh))
        try:
            radii = Radii.of(limits, r_set, rh_set)  # type: ignore[arg-type]  # only the limits are read
        except ConfigError:  # radii out of range: no station to draw
            return None
        return cls(lat, lon, radii.radius, radii.radius_hard, h_min)


def _finite(payload: Mapping[str, Any], *keys: str) -> tuple[float, ...] | None:
    try:
        values = tuple(float(payload[k]) for k in keys)
    except (KeyError, TypeError, ValueError):
        return None
    return values if all(math.isfinite(v) for v in values) else None


_GREEN: Final = {"r": 0.1, "g": 0.7, "b": 0.2, "a": 1.0}
_RED: Final = {"r": 0.85, "g": 0.15, "b": 0.1, "a": 1.0}
_ORANGE: Final = {"r": 1.0, "g": 0.55, "b": 0.0, "a": 1.0}
_BLUE: Final = {"r": 0.15, "g": 0.4, "b": 1.0, "a": 1.0}
_LINE_STRIP: Final = 0
_LINE_LOOP: Final = 1


class FoxgloveViews:
    """Turns recorded payloads into Foxglove messages; :meth:`feed` is handed each JSON payload
    the recorder writes and returns the (topic, schema name, JSON message) to write with it at
    the same log time.  Not thread-safe (the recorder calls it under its lock).

    * ``/events`` (an object with a string ``text``) -> ``/log``: level from ``severity``
      (:data:`LOG_LEVELS`; a status text whose ``data`` carries its ``mav_severity``: from that,
      :data:`MAV_SEVERITY_LEVELS`), ``name`` the event's ``kind``, ``message`` its text.
    * ``/config`` -> the station (:class:`Station`): ``/scene`` entity ``station`` (soft and
      hard circle at h_min) and ``/map/station`` (the circles as polygons).
    * ``/telemetry/state`` -> the flown path, ``/scene`` entities ``path/NNNNN`` of
      :data:`PATH_SEGMENT_POINTS` points each (each joined to the one before).
    * ``/planner/plan`` -> ``/scene`` entity ``horizon`` (replaced by each plan) and, once the
      station is known, ``/map/horizon`` (the horizon as a line).
    """

    #: The topics whose payloads :meth:`feed` reads.
    SOURCES: Final = frozenset({tp.EVENT_TOPIC, tp.STATE_TOPIC, tp.PLAN_TOPIC, tp.CONFIG_TOPIC})

    def __init__(self) -> None:
        self.station: Station | None = None
        self._path: list[tuple[float, float, float]] = []
        self._path_t = 0.0
        self._segments = 0

    def feed(self, topic: str, payload: Any, t_s: float) -> list[tuple[str, str, dict[str, Any]]]:
        if not isinstance(payload, Mapping):
            return []
        if topic == tp.EVENT_TOPIC:
            return self._log(payload, t_s)
        if topic == tp.STATE_TOPIC:
            return self._state(payload, t_s)
        if topic == tp.PLAN_TOPIC:
            return self._plan(payload, t_s)
        if topic == tp.CONFIG_TOPIC:
            self.station = Station.of_config(payload) or self.station
            if self.station is None:
                return []
            return [self._scene(t_s, [_station_entity(self.station, t_s)]), _map_station(self.station)]
        return []

    def finish(self) -> tuple[float, list[tuple[str, str, dict[str, Any]]]]:
        """What is still buffered (the last flown-path segment) and the vehicle time to write it
        at (its newest point's) [UNIX s]."""
        return self._path_t, ([self._path_segment()] if len(self._path) >= 2 else [])

    # -- one view each
    def _log(self, ev: Mapping[str, Any], t_s: float) -> list[tuple[str, str, dict[str, Any]]]:
        text = ev.get("text")
        if not isinstance(text, str):
            return []
        data = ev.get("data")
        mav = data.get("mav_severity") if isinstance(data, Mapping) else None
        if isinstance(mav, int) and mav in MAV_SEVERITY_LEVELS:  # a STATUSTEXT with its own severity
            level = MAV_SEVERITY_LEVELS[mav]
        else:
            level = LOG_LEVELS.get(str(ev.get("severity", "info")).lower(), 0)
        msg = message("Log", level=level, message=text, name=str(ev.get("kind", "")), file="", line=0)
        stamp(msg.timestamp, t_s)
        return [(LOG_TOPIC, "foxglove.Log", to_json(msg))]

    def _state(self, st: Mapping[str, Any], t_s: float) -> list[tuple[str, str, dict[str, Any]]]:
        xyh = _finite(st, "x", "y", "h")
        if xyh is None:
            return []
        self._path.append(xyh)
        self._path_t = t_s
        if len(self._path) > PATH_SEGMENT_POINTS:
            return [self._path_segment()]
        return []

    def _plan(self, plan: Mapping[str, Any], t_s: float) -> list[tuple[str, str, dict[str, Any]]]:
        points = _plan_points(plan.get("states"))
        if not points:
            return []
        out = [
            self._scene(
                t_s, [_line("horizon", t_s, _LINE_STRIP, points, _BLUE, 20.0, plan_id=str(plan.get("plan_id", "")))]
            )
        ]
        if self.station is not None:
            out.append(_map_horizon(self.station, points, plan.get("plan_id")))
        return out

    def _path_segment(self) -> tuple[str, str, dict[str, Any]]:
        points, self._path = self._path, self._path[-1:]
        self._segments += 1
        ent = _line(f"path/{self._segments:05d}", self._path_t, _LINE_STRIP, points, _ORANGE, 15.0)
        return self._scene(self._path_t, [ent])

    def _scene(self, t_s: float, entities: list[dict[str, Any]]) -> tuple[str, str, dict[str, Any]]:
        msg = message("SceneUpdate")
        for e in entities:
            ent = msg.entities.add(
                frame_id=SCENE_FRAME,
                id=e["id"],
                frame_locked=True,
                metadata=[{"key": k, "value": v} for k, v in e["metadata"].items()],
            )
            stamp(ent.timestamp, e["t"])
            for line in e["lines"]:
                prim = ent.lines.add(
                    type=line["type"], thickness=line["thickness"], scale_invariant=False, color=line["color"]
                )
                prim.pose.orientation.w = 1.0
                for x, y, h in line["points"]:  # north-east-up -> east-north-up
                    prim.points.add(x=y, y=x, z=h)
        return (SCENE_TOPIC, "foxglove.SceneUpdate", to_json(msg))


def _line(
    entity_id: str,
    t_s: float,
    kind: int,
    points: Sequence[tuple[float, float, float]],
    color: Mapping[str, float],
    thickness_m: float,
    **metadata: str,
) -> dict[str, Any]:
    """One entity of one line (north-east-up points, m) for :meth:`FoxgloveViews._scene`."""
    return {
        "id": entity_id,
        "t": t_s,
        "lines": [{"type": kind, "points": points, "color": color, "thickness": thickness_m}],
        "metadata": metadata,
    }


def _station_entity(s: Station, t_s: float) -> dict[str, Any]:
    """The ``station`` entity: the soft (green) and hard (red) circle at h_min."""
    ent = _line(
        "station",
        t_s,
        _LINE_LOOP,
        _circle_ne(s.radius, s.h_min),
        _GREEN,
        20.0,
        radius_m=f"{s.radius:g}",
        radius_hard_m=f"{s.radius_hard:g}",
    )
    ent["lines"].append(
        {"type": _LINE_LOOP, "points": _circle_ne(s.radius_hard, s.h_min), "color": _RED, "thickness": 20.0}
    )
    return ent


def _geojson(topic: str, features: list[dict[str, Any]]) -> tuple[str, str, dict[str, Any]]:
    text = json.dumps({"type": "FeatureCollection", "features": features}, separators=(",", ":"))
    return (topic, "foxglove.GeoJSON", to_json(message("GeoJSON", geojson=text)))


def _map_station(s: Station) -> tuple[str, str, dict[str, Any]]:
    """A ``/map/station`` message: the soft and the hard circle as polygons."""
    features = []
    for name, radius in (("station (soft radius)", s.radius), ("station (hard radius)", s.radius_hard)):
        ring = _lonlat(s, _circle_ne(radius, s.h_min))
        ring.append(ring[0])
        features.append(
            {
                "type": "Feature",
                "properties": {"name": name, "radius_m": radius},
                "geometry": {"type": "Polygon", "coordinates": [ring]},
            }
        )
    return _geojson(MAP_STATION_TOPIC, features)


def _map_horizon(
    s: Station, horizon: Sequence[tuple[float, float, float]], plan_id: Any
) -> tuple[str, str, dict[str, Any]]:
    """A ``/map/horizon`` message: the planned positions as a line."""
    return _geojson(
        MAP_HORIZON_TOPIC,
        [
            {
                "type": "Feature",
                "properties": {"name": "planned horizon", "plan_id": plan_id},
                "geometry": {"type": "LineString", "coordinates": _lonlat(s, horizon)},
            }
        ],
    )


def _lonlat(s: Station, points: Sequence[tuple[float, float, float]]) -> list[list[float]]:
    """[longitude, latitude] (deg, GeoJSON order) of north-east points about the centre."""
    from sitl_aircraft.geodesy import ne_to_latlon

    out = []
    for x, y, _ in points:
        lat, lon = ne_to_latlon(s.latitude_deg, s.longitude_deg, x, y)
        out.append([round(float(lon), 7), round(float(lat), 7)])
    return out


def _circle_ne(radius: float, h: float) -> list[tuple[float, float, float]]:
    """``CIRCLE_POINTS`` points (north m, east m, altitude m) of a circle about the centre."""
    return [
        (radius * math.cos(a), radius * math.sin(a), h)
        for a in (2.0 * math.pi * k / CIRCLE_POINTS for k in range(CIRCLE_POINTS))
    ]


def _plan_points(states: Any) -> list[tuple[float, float, float]]:
    """(x north, y east, h) of a recorded plan's states (objects named by the state layout, or
    an older recording's lists in its order), the finite ones."""
    from sitl_aircraft.layout import STATE

    if not isinstance(states, list):
        return []
    out = []
    for row in states:
        keys = ("x", "y", "h") if isinstance(row, Mapping) else (STATE.x, STATE.y, STATE.h)
        try:
            p = (float(row[keys[0]]), float(row[keys[1]]), float(row[keys[2]]))
        except (IndexError, KeyError, TypeError, ValueError):
            continue
        if all(math.isfinite(v) for v in p):
            out.append(p)
    return out

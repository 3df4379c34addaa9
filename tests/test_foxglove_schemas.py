"""A recording in Foxglove's terms (gcs_planner/log/foxglove.py, the recorder's schemas):

* every JSON channel's schema lists its fields, and every recorded message validates against the
  schema of its channel (jsonschema; a null stands for a value that is absent or not finite,
  docs/recording.md);
* the ``foxglove.*`` schemas are generated from Foxglove's published definitions (the pinned
  foxglove-schemas-protobuf package) and every Foxglove message validates strictly;
* events and status text are on a ``foxglove.Log`` channel, the station, the flown path and the
  planned horizon on ``foxglove.SceneUpdate`` and ``foxglove.GeoJSON`` channels;
* every channel of a recording is accepted by the channel reader of Foxglove and Lichtblick
  (``parseChannel`` and ``parseJsonSchema`` of their mcap-support package): no channel is listed
  as a problem when the file opens (the raw frames too, and an older recording's are not).
"""

from __future__ import annotations

import importlib
import json
import math
import pathlib
from typing import Any

import jsonschema
import numpy as np
import pytest
from test_export import write_synthetic_recording

from gcs_planner.log import foxglove as fx
from gcs_planner.log import topics as tp
from gcs_planner.log.reader import open_recording
from gcs_planner.log.writer import (
    DOWNLINK_TOPIC,
    LOCATION_TOPIC,
    UPLINK_TOPIC,
    Recorder,
)
from sitl_aircraft.geodesy import latlon_to_ne
from sitl_aircraft.layout import CONTROL, STATE


@pytest.fixture(scope="module")
def synthetic(tmp_path_factory: pytest.TempPathFactory) -> pathlib.Path:
    path = tmp_path_factory.mktemp("fx") / "synthetic.mcap"
    write_synthetic_recording(path, hours=0.1)
    return path


@pytest.fixture(scope="module")
def rehearsal(tmp_path_factory: pytest.TempPathFactory) -> pathlib.Path:
    from gcs_planner.run_settings import RehearsalConfig
    from gcs_planner.runs.rehearse import rehearse

    out = tmp_path_factory.mktemp("fxr")
    summary = rehearse(RehearsalConfig(planner="orbit", season="winter", hours=0.05, out_dir=out, progress=False))
    return pathlib.Path(summary["mcap"])


def _nullable(schema: Any) -> Any:
    """The schema as the hale.* channels are meant: a null stands for an absent or non-finite
    value of any type (JSON has no NaN; Foxglove's reader accepts no type unions, so the
    recorded schemas name the type of the value alone)."""
    if isinstance(schema, list):
        return [_nullable(s) for s in schema]
    if not isinstance(schema, dict):
        return schema
    out = {k: _nullable(v) for k, v in schema.items()}
    if isinstance(out.get("type"), str):
        out["type"] = [out["type"], "null"]
    if "enum" in out:
        out["enum"] = [*out["enum"], None]
    return out


def _nullable_validator(schema: dict[str, Any]) -> jsonschema.protocols.Validator:
    return jsonschema.Draft202012Validator(_nullable(schema))


def _check_recording(path: pathlib.Path) -> dict[str, int]:
    reader = open_recording(path)
    counts = {}
    for topic, ch in reader.channels().items():
        assert ch.message_encoding == "json" and ch.schema_encoding == "jsonschema", topic
        if topic in (DOWNLINK_TOPIC, UPLINK_TOPIC):
            assert ch.schema_name == "hale.MavlinkFrame" and ch.metadata["dialect"] == "hale", topic
        schema = json.loads(ch.schema_data)
        jsonschema.Draft202012Validator.check_schema(schema)
        assert schema.get("type") == "object" and schema.get("properties"), f"{topic}: {ch.schema_name} lists no fields"
        strict = ch.schema_name.startswith("foxglove.")
        validator = jsonschema.Draft202012Validator(schema) if strict else _nullable_validator(schema)
        n = 0
        for msg in reader.iter_messages([topic]):
            errors = sorted(validator.iter_errors(msg.json()), key=lambda e: e.path)
            assert not errors, f"{topic} at {msg.log_time_ns}: {errors[0].message} at {list(errors[0].path)}"
            n += 1
        counts[topic] = n
    return counts


def test_every_message_validates_against_its_schema(synthetic: pathlib.Path) -> None:
    counts = _check_recording(synthetic)
    for topic in (
        DOWNLINK_TOPIC,
        UPLINK_TOPIC,
        tp.STATE_TOPIC,
        tp.PLAN_TOPIC,
        tp.SOLVE_TOPIC,
        tp.EVENT_TOPIC,
        tp.CONFIG_TOPIC,
        tp.SUMMARY_TOPIC,
        LOCATION_TOPIC,
        fx.LOG_TOPIC,
        fx.SCENE_TOPIC,
        fx.MAP_STATION_TOPIC,
        fx.MAP_HORIZON_TOPIC,
    ):
        assert counts.get(topic, 0) > 0, topic


@pytest.mark.slow
def test_a_rehearsal_validates_against_its_schemas(rehearsal: pathlib.Path) -> None:
    counts = _check_recording(rehearsal)
    for topic in (
        DOWNLINK_TOPIC,
        UPLINK_TOPIC,
        tp.STATE_TOPIC,
        tp.PLAN_TOPIC,
        tp.SOLVE_TOPIC,
        tp.EVENT_TOPIC,
        tp.CONFIG_TOPIC,
        tp.PARAMS_TOPIC,
        tp.SUMMARY_TOPIC,
        tp.FORECAST_TOPIC,
        LOCATION_TOPIC,
        fx.LOG_TOPIC,
        fx.SCENE_TOPIC,
        fx.MAP_STATION_TOPIC,
        fx.MAP_HORIZON_TOPIC,
    ):
        assert counts.get(topic, 0) > 0, topic
    assert _foxglove_reader_problems(rehearsal) == {}


def test_a_wrong_message_does_not_validate() -> None:
    """The validation above can fail: a wrong type or an unknown enum value is caught."""
    state = _nullable_validator(tp.json_schema(tp.VehicleState))
    assert not list(state.iter_errors({**_state_payload(), "V": None}))  # null: not finite
    assert list(state.iter_errors({**_state_payload(), "h": "high"}))
    assert list(state.iter_errors({k: v for k, v in _state_payload().items() if k != "x"}))  # required
    log = jsonschema.Draft202012Validator(fx.foxglove_schema("Log"))
    good = fx.to_json(fx.message("Log", level=2, message="m", name="n"))
    assert not list(log.iter_errors(good))
    assert list(log.iter_errors({**good, "level": 9}))
    fix = jsonschema.Draft202012Validator(fx.foxglove_schema("LocationFix"))
    assert list(fix.iter_errors({"position_covariance": [0.0] * 8}))  # the definition's length 9


def _state_payload() -> dict[str, Any]:
    return tp.VehicleState(t=1.7e9, x=0.0, y=0.0, h=18e3, V=30.0, gamma=0.0, psi=0.0, E=3e7).as_dict()


# ------------------------------------------------------------------------------ published definitions
def test_foxglove_schemas_come_from_the_published_definitions(synthetic: pathlib.Path) -> None:
    channels = open_recording(synthetic).channels()
    for topic, name in (
        (LOCATION_TOPIC, "LocationFix"),
        (fx.LOG_TOPIC, "Log"),
        (fx.SCENE_TOPIC, "SceneUpdate"),
        (fx.MAP_STATION_TOPIC, "GeoJSON"),
        (fx.MAP_HORIZON_TOPIC, "GeoJSON"),
    ):
        ch = channels[topic]
        assert ch.schema_name == f"foxglove.{name}"
        recorded = json.loads(ch.schema_data)
        assert recorded == fx.foxglove_schema(name)
        cls = getattr(importlib.import_module(f"foxglove_schemas_protobuf.{name}_pb2"), name)
        assert list(recorded["properties"]) == [f.name for f in cls.DESCRIPTOR.fields]  # every field, in order
        assert fx.FOXGLOVE_SCHEMAS_DISTRIBUTION in recorded["$comment"]
    fix = fx.foxglove_schema("LocationFix")["properties"]
    assert fix["timestamp"]["properties"]["nsec"] == {"type": "integer", "minimum": 0, "maximum": 999_999_999}
    assert fix["position_covariance"]["minItems"] == fix["position_covariance"]["maxItems"] == 9
    assert [c["title"] for c in fix["position_covariance_type"]["oneOf"]] == [
        "UNKNOWN",
        "APPROXIMATED",
        "DIAGONAL_KNOWN",
        "KNOWN",
    ]
    assert fix["latitude"] == {"type": "number", "description": "Latitude in degrees"}
    level = fx.foxglove_schema("Log")["properties"]["level"]["oneOf"]
    assert {c["title"]: c["const"] for c in level} == {
        "UNKNOWN": 0,
        "DEBUG": 1,
        "INFO": 2,
        "WARNING": 3,
        "ERROR": 4,
        "FATAL": 5,
    }
    lines = fx.foxglove_schema("SceneUpdate")["properties"]["entities"]["items"]["properties"]["lines"]
    assert lines["items"]["properties"]["points"]["items"]["title"] == "foxglove.Point3"
    lifetime = fx.foxglove_schema("SceneUpdate")["properties"]["entities"]["items"]["properties"]["lifetime"]
    assert lifetime["title"] == "duration" and "minimum" not in lifetime["properties"]["sec"]


def test_location_fix_matches_the_recorded_position(synthetic: pathlib.Path) -> None:
    fixes = list(open_recording(synthetic).iter_messages([LOCATION_TOPIC]))
    assert fixes
    for m in fixes:
        fix = m.json()
        assert fix["timestamp"]["sec"] * 1_000_000_000 + fix["timestamp"]["nsec"] == m.log_time_ns
        assert fix["position_covariance"] == [0.0] * 9 and fix["position_covariance_type"] == 0
        assert abs(fix["latitude"] - 35.0853) < 0.1 and abs(fix["longitude"] + 106.6056) < 0.1


# ------------------------------------------------------------------------------ views
def test_events_are_on_the_log_channel(synthetic: pathlib.Path) -> None:
    reader = open_recording(synthetic)
    events = [(m.log_time_ns, m.json()) for m in reader.iter_messages([tp.EVENT_TOPIC])]
    logs = [(m.log_time_ns, m.json()) for m in reader.iter_messages([fx.LOG_TOPIC])]
    assert len(logs) == len(events) >= 3
    levels = set()
    for (t_ev, ev), (t_log, log) in zip(events, logs, strict=True):
        assert t_log == t_ev
        assert log["message"] == ev["text"] and log["name"] == ev["kind"]
        assert log["level"] == fx.LOG_LEVELS[ev["severity"]]
        assert log["timestamp"]["sec"] * 1_000_000_000 + log["timestamp"]["nsec"] == t_ev
        levels.add(log["level"])
    assert levels == {2, 3, 4}  # info, warning, error in the synthetic run


def test_status_text_keeps_its_mavlink_severity(tmp_path: pathlib.Path) -> None:
    with Recorder(tmp_path / "st.mcap") as rec:
        for sev in range(8):
            ev = tp.EventRecord("statustext", f"severity {sev}", "error" if sev <= 3 else "info", {"mav_severity": sev})
            rec.write(tp.EVENT_TOPIC, ev.as_dict(), 1.7e9 + sev)
    levels = [m.json()["level"] for m in open_recording(tmp_path / "st.mcap").iter_messages([fx.LOG_TOPIC])]
    assert levels == [5, 5, 5, 4, 3, 2, 2, 1]  # FATAL x3, ERROR, WARNING, INFO x2, DEBUG


def _entities(path: pathlib.Path) -> dict[str, list[dict[str, Any]]]:
    out: dict[str, list[dict[str, Any]]] = {}
    for m in open_recording(path).iter_messages([fx.SCENE_TOPIC]):
        for ent in m.json()["entities"]:
            assert ent["frame_id"] == fx.SCENE_FRAME
            out.setdefault(ent["id"], []).append(ent)
    return out


def test_scene_shows_station_path_and_horizon(synthetic: pathlib.Path) -> None:
    reader = open_recording(synthetic)
    config = next(reader.iter_messages([tp.CONFIG_TOPIC])).json()
    lim = config["vehicle_params"]["limits"]
    ents = _entities(synthetic)
    (station,) = ents["station"]
    radii = [np.hypot([p["x"] for p in ln["points"]], [p["y"] for p in ln["points"]]) for ln in station["lines"]]
    assert np.allclose(radii[0], lim["station_radius"]) and np.allclose(radii[1], lim["station_radius_hard"])
    assert all(p["z"] == lim["h_min"] for ln in station["lines"] for p in ln["points"])
    assert station["lines"][0]["type"] == 1  # LINE_LOOP

    plans = [m.json() for m in reader.iter_messages([tp.PLAN_TOPIC])]
    horizons = ents["horizon"]
    assert len(horizons) == len(plans)
    for plan, ent in zip(plans, horizons, strict=True):  # east-north-up: x east, y north
        st = np.asarray(tp.from_dict(tp.PlanRecord, plan).states)
        pts = ent["lines"][0]["points"]
        assert [p["x"] for p in pts] == list(st[:, STATE.y]) and [p["y"] for p in pts] == list(st[:, STATE.x])
        assert [p["z"] for p in pts] == list(st[:, STATE.h])

    states = [m.json() for m in reader.iter_messages([tp.STATE_TOPIC])]
    segments = [ents[k][0] for k in sorted(k for k in ents if k.startswith("path/"))]
    flown = [p for i, seg in enumerate(segments) for p in seg["lines"][0]["points"][(1 if i else 0) :]]
    assert len(segments) == math.ceil((len(states) - 1) / fx.PATH_SEGMENT_POINTS)
    assert [(p["y"], p["x"], p["z"]) for p in flown] == [(s["x"], s["y"], s["h"]) for s in states]


def test_map_shows_station_and_horizon(synthetic: pathlib.Path) -> None:
    reader = open_recording(synthetic)
    config = next(reader.iter_messages([tp.CONFIG_TOPIC])).json()
    site, lim = config["site"], config["vehicle_params"]["limits"]

    def features(topic: str) -> list[list[dict[str, Any]]]:
        return [json.loads(m.json()["geojson"])["features"] for m in reader.iter_messages([topic])]

    def ne(coords: Any) -> tuple[np.ndarray, np.ndarray]:
        c = np.asarray(coords)  # GeoJSON: [longitude, latitude]
        return latlon_to_ne(site["latitude_deg"], site["longitude_deg"], c[:, 1], c[:, 0])

    ((soft, hard),) = features(fx.MAP_STATION_TOPIC)  # once
    for feature, radius in ((soft, lim["station_radius"]), (hard, lim["station_radius_hard"])):
        ring = feature["geometry"]["coordinates"][0]
        assert feature["geometry"]["type"] == "Polygon" and ring[0] == ring[-1]
        assert np.allclose(np.hypot(*ne(ring)), radius, atol=0.05)
    plans = [m.json() for m in reader.iter_messages([tp.PLAN_TOPIC])]
    horizons = features(fx.MAP_HORIZON_TOPIC)
    assert len(horizons) == len(plans)
    for plan, (line,) in zip(plans, horizons, strict=True):
        assert line["geometry"]["type"] == "LineString" and line["properties"]["plan_id"] == plan["plan_id"]
        x, y = ne(line["geometry"]["coordinates"])
        st = np.asarray(tp.from_dict(tp.PlanRecord, plan).states)
        assert np.allclose(x, st[:, STATE.x], atol=0.05) and np.allclose(y, st[:, STATE.y], atol=0.05)


def test_views_can_be_turned_off_and_ignore_foreign_payloads(tmp_path: pathlib.Path) -> None:
    with Recorder(tmp_path / "off.mcap", foxglove=False) as rec:
        rec.write(tp.EVENT_TOPIC, tp.EventRecord("mode", "mode GUIDED").as_dict(), 1.7e9)
    assert set(open_recording(tmp_path / "off.mcap").topics()) == {tp.EVENT_TOPIC}
    with Recorder(tmp_path / "on.mcap") as rec:
        rec.write(tp.EVENT_TOPIC, {"a": 1}, 1.7e9)  # no text: no log line
        rec.write(tp.STATE_TOPIC, {"V": 25.0}, 1.7e9)  # no position: no path
        rec.write(tp.PLAN_TOPIC, {"states": [["x"]]}, 1.7e9)  # no finite point: no horizon
        rec.write(tp.CONFIG_TOPIC, {"site": None}, 1.7e9)  # no station
        rec.write(tp.EVENT_TOPIC, tp.EventRecord("link", "x", "warning").as_dict(), 1.7e9 + 1)
    assert open_recording(tmp_path / "on.mcap").topics() == {
        tp.EVENT_TOPIC: 2,
        tp.STATE_TOPIC: 1,
        tp.PLAN_TOPIC: 1,
        tp.CONFIG_TOPIC: 1,
        fx.LOG_TOPIC: 1,
    }


# ------------------------------------------------------------------------------ Foxglove's reader
def _reader_problems(schema: dict[str, Any], path: str = "$") -> list[str]:
    """What the JSON-schema reader of Foxglove and Lichtblick (``parseJsonSchema`` of their
    mcap-support package) throws on: an object without ``properties``; a field without one of
    the types boolean, string, number, integer, object, array (or a ``oneOf`` of numeric
    ``const`` values); an array whose items are not of one of the scalar types or objects."""
    if schema.get("type") != "object":
        return [f"{path}: type {schema.get('type')!r}, not 'object'"]
    if not isinstance(schema.get("properties"), dict):
        return [f"{path}: an object without properties"]
    out = []
    for name, field in schema["properties"].items():
        where = f"{path}.{name}"
        if isinstance(field.get("oneOf"), list):
            if not all(type(alt.get("const")) in (int, float) for alt in field["oneOf"]):
                out.append(f"{where}: oneOf of other than numbers")
            continue
        kind = field.get("type")
        if kind == "object":
            out += _reader_problems(field, where)
        elif kind == "array":
            items = field.get("items")
            item = items.get("type") if isinstance(items, dict) else None
            if item == "object":
                out += _reader_problems(items, where + "[]")
            elif item not in ("boolean", "string", "number", "integer"):
                out.append(f"{where}[]: items of type {item!r}")
        elif kind == "string":
            if field.get("contentEncoding") not in (None, "base64"):
                out.append(f"{where}: contentEncoding {field['contentEncoding']!r}")
        elif kind not in ("boolean", "number", "integer"):
            out.append(f"{where}: type {kind!r}")
    return out


def _foxglove_reader_problems(path: pathlib.Path) -> dict[str, list[str]]:
    """The channels that reader lists as problems when the file opens, with why: its
    ``parseChannel`` knows the message encodings json (with a jsonschema schema), protobuf,
    flatbuffer, ros1 and cdr, and throws on any other; a JSON schema must pass
    :func:`_reader_problems`.  (This project writes json channels only.)"""
    out = {}
    for topic, ch in open_recording(path).channels().items():
        if ch.message_encoding != "json":
            out[topic] = [f"Unsupported encoding {ch.message_encoding}"]
        elif ch.schema_encoding != "jsonschema":
            out[topic] = [f"Message encoding json with schema encoding {ch.schema_encoding!r} is not supported"]
        elif ch.schema_data:
            problems = _reader_problems(json.loads(ch.schema_data))
            if problems:
                out[topic] = problems
    return out


def test_foxglove_reader_accepts_every_channel(synthetic: pathlib.Path, tmp_path: pathlib.Path) -> None:
    assert _foxglove_reader_problems(synthetic) == {}
    assert _reader_problems({"type": "object", "properties": {"m": {"type": "array", "items": {"type": "array"}}}})
    assert _reader_problems({"type": "object", "properties": {"d": {"type": "object"}}})
    assert not _reader_problems(
        {"type": "object", "properties": {"b": {"type": "string", "contentEncoding": "base64"}}}
    )
    # the rules tell: an older recording (bare mavlink2 frames, plan rows as lists) has problems
    from test_export import old_form_copy

    old = _foxglove_reader_problems(old_form_copy(synthetic, tmp_path / "old.mcap"))
    assert old == {DOWNLINK_TOPIC: ["Unsupported encoding mavlink2"], UPLINK_TOPIC: ["Unsupported encoding mavlink2"]}
    rows = tp.json_schema(tp.PlanRecord)["properties"]
    for name, layout in (("states", STATE), ("controls", CONTROL)):  # every component with its unit
        props = rows[name]["items"]["properties"]
        assert list(props) == list(layout.names)
        assert [p["unit"] for p in props.values()] == [f.unit for f in layout.fields]


# ------------------------------------------------------------------------------ the docs
DOC = pathlib.Path(__file__).parents[1] / "docs" / "recording.md"


def _doc_tables() -> tuple[dict[str, list[str]], dict[str, dict[str, list[str]]], dict[str, list[str]]]:
    """(channel table: topic -> cells, field tables: topic -> field -> cells, event data keys;
    the tables of a plan's rows are in the field tables as ``states[]`` and ``controls[]``)."""
    channels: dict[str, list[str]] = {}
    fields: dict[str, dict[str, list[str]]] = {}
    data: dict[str, list[str]] = {}
    section, table = "", None
    for line in DOC.read_text(encoding="utf-8").splitlines():
        if line.startswith("#"):
            section, table = line, None
            continue
        if line.startswith("An event's `data`"):
            table = data
        if line.startswith("Each object of `"):
            table = fields.setdefault(line.split("`")[1] + "[]", {})
        if not line.startswith("| `"):
            continue
        cells = [c.strip() for c in line.strip("|").split("|")]
        key = cells[0].strip("`")
        if section == "## Channels":
            channels[key] = cells
        elif table is not None:
            table[key] = cells
        elif section.startswith("### `"):
            fields.setdefault(section.split("`")[1], {})[key] = cells
    return channels, fields, data


def test_docs_describe_every_channel_and_field(synthetic: pathlib.Path) -> None:
    from gcs_planner.log.writer import KNOWN_TOPICS

    channels, fields, data = _doc_tables()
    recorded = open_recording(synthetic).channels()
    for topic in {*recorded, tp.PARAMS_TOPIC, tp.FORECAST_TOPIC}:
        assert topic in channels, f"docs/recording.md does not list {topic}"
        ch = recorded.get(topic)
        if ch is not None:
            schema = f"`{ch.schema_name}`" if ch.schema_name else "(none)"
            assert channels[topic][1:3] == [schema, f"`{ch.message_encoding}`"], topic
    for topic in (tp.STATE_TOPIC, tp.PLAN_TOPIC, tp.SOLVE_TOPIC, tp.EVENT_TOPIC, tp.FORECAST_TOPIC):
        props = KNOWN_TOPICS[topic].schema["properties"]
        assert list(fields[topic]) == list(props), topic
        for name, prop in props.items():
            assert fields[topic][name][2] == prop.get("unit", ""), f"{topic}.{name}"
    assert {k: v[2] for k, v in data.items()} == {k: u for k, (u, _, _) in tp.EVENT_DATA_FIELDS.items()}
    for name, layout in (("states", STATE), ("controls", CONTROL)):  # a plan's rows: the layouts, with units
        assert {k: v[2] for k, v in fields[f"{name}[]"].items()} == {f.name: f.unit for f in layout.fields}

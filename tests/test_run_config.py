"""Tests of gcs_planner.log.run_config: the /config a recording carries, read back without any
preset or aircraft file, the JSON schemas of every channel, and ``rehearse --like``."""

from __future__ import annotations

import csv
import json
import pathlib
import subprocess
import sys
from typing import Any

import numpy as np
import pytest
from helpers import flight_content
from test_export import write_synthetic_recording

from gcs_planner.log import topics as tp
from gcs_planner.log.flight import load_flight
from gcs_planner.log.reader import open_recording
from gcs_planner.log.run_config import (
    CONFIG_FORMAT,
    CONFIG_KEYS,
    NoRecordedConfig,
    RecordedConfig,
    RunConfigError,
    config_record,
    write_aircraft_toml,
)
from gcs_planner.log.writer import Recorder
from gcs_planner.run_settings import LoopConfig, RehearsalConfig
from gcs_planner.tools.export import export_csv, export_tlog
from sitl_aircraft.params import load_params

BIG_BATTERY_KG = 160.0  # martin2018 has 136.7 kg


def _cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "gcs_planner.cli", *args], capture_output=True, text=True, timeout=300)


def _rehearsal(*args: str) -> pathlib.Path:
    """Run ``gcs-planner rehearse ARGS --quiet --json`` (ARGS with ``--out DIR``); it must
    succeed; its recording.  The command line's own code in this process: what is tested is
    what --like reads from the recording, not the interpreter's start (tests/test_site_date.py
    runs ``rehearse`` and its ``--like`` as processes)."""
    from gcs_planner.cli import main

    out = pathlib.Path(args[args.index("--out") + 1])
    assert main(["rehearse", *args, "--quiet", "--json"]) == 0
    (mcap,) = out.glob("*.mcap")
    return mcap


def _json_round_trip(d: dict[str, Any]) -> dict[str, Any]:
    return json.loads(json.dumps(d, allow_nan=False))


@pytest.fixture()
def big_battery(tmp_path: pathlib.Path) -> pathlib.Path:
    """An aircraft TOML in a temp dir: martin2018 with a bigger battery."""
    path = tmp_path / "aircraft" / "bigbatt.toml"
    path.parent.mkdir()
    path.write_text(f'base = "martin2018"\n[battery]\nmass = {BIG_BATTERY_KG}\n')
    return path


def _record(params: Any = None, **cfg: Any) -> dict[str, Any]:
    params = params or load_params("martin2018")
    rc = RehearsalConfig(**{"planner": "orbit", "hours": 0.1, **cfg})
    return config_record(
        rc,
        vehicle_params=params,
        t_start=1.7e9,
        loop=LoopConfig(lockstep=rc.lockstep),
        vehicle_command=["sitl-aircraft"],
    )


# ------------------------------------------------------------------------------ the record
def test_record_holds_everything_and_reads_back(big_battery: pathlib.Path) -> None:
    truth = load_params(big_battery)
    model = load_params("martin2018")
    rc0 = RehearsalConfig(
        season="summer",
        planner="nmpc",
        hours=0.5,
        start_offset_h=2.0,
        aircraft=str(big_battery),
        planner_aircraft="martin2018",
    )
    data = config_record(
        rc0, vehicle_params=truth, planner_params=model, t_start=1.7e9, loop=LoopConfig(), vehicle_command=["a", "b"]
    )
    assert data["format"] == CONFIG_FORMAT and set(data) == set(CONFIG_KEYS)
    assert data["vehicle_params"]["battery"]["mass"] == BIG_BATTERY_KG
    assert data["planner_params"]["battery"]["mass"] == model.battery.mass
    assert data["site"] == data["vehicle_params"]["site"]
    assert (
        data["rehearsal"]["start_offset_h"] == 2.0 and "fail_solves" not in data["rehearsal"]
    )  # test hooks are not recorded
    assert data["t_start_utc"].startswith(data["date_utc"]) and data["dawn_utc"]
    assert "transcription" in data["nmpc"] and "ipopt" in data["nmpc"]
    rc = RecordedConfig.from_dict(_json_round_trip(data), "x.mcap")
    assert rc.vehicle_params == truth and rc.planner_params == model
    assert rc.nmpc == rc0.nmpc_config or rc.nmpc == type(rc.nmpc)()
    assert rc.loop == LoopConfig()
    assert rc.season == "summer" and rc.planner == "nmpc" and rc.hours == 0.5
    assert rc.vehicle_command == ("a", "b")


def test_aircraft_toml_round_trip(big_battery: pathlib.Path, tmp_path: pathlib.Path) -> None:
    p = load_params(big_battery)
    out = write_aircraft_toml(p, tmp_path / "again.toml")
    assert load_params(out) == p


def test_rehearsal_config_from_the_record(big_battery: pathlib.Path, tmp_path: pathlib.Path) -> None:
    truth = load_params(big_battery)
    data = _record(truth, season="fall", start_offset_h=1.5, aircraft=str(big_battery))
    big_battery.unlink()  # the file is gone: the record has the values
    rc = RecordedConfig.from_dict(_json_round_trip(data), "x.mcap")
    cfg = rc.rehearsal_config(tmp_path / "work", hours=0.2)
    assert cfg.season == "fall" and cfg.start_offset_h == 1.5 and cfg.planner == "orbit"
    assert cfg.hours == 0.2 and cfg.planner_aircraft is None
    assert load_params(cfg.aircraft) == truth
    with pytest.raises(RunConfigError, match="not a rehearsal option"):
        rc.rehearsal_config(tmp_path / "work", colour="red")


@pytest.mark.parametrize(
    "mutate, match",
    [
        (lambda d: d.__setitem__("colour", 1), "unknown /config key 'colour'"),
        (lambda d: d["nmpc"].__setitem__("horizon", 3), "unknown key nmpc.horizon"),
        (lambda d: d["vehicle_params"]["battery"].__setitem__("mass", -1.0), "vehicle_params: battery.mass"),
        (lambda d: d["rehearsal"].__setitem__("lockstep", "yes"), "rehearsal.lockstep"),
        (lambda d: d["loop"].__setitem__("shift", 1.0), "unknown key loop.shift"),
        (lambda d: d.__setitem__("format", "hale.config/99"), "format"),
        (lambda d: d.pop("vehicle_params"), "missing key vehicle_params"),
    ],
)
def test_bad_record_is_one_line(mutate: Any, match: str) -> None:
    data = _json_round_trip(_record())
    mutate(data)
    with pytest.raises(RunConfigError, match=match) as exc:
        RecordedConfig.from_dict(data, "x.mcap")
    assert not isinstance(exc.value, NoRecordedConfig)
    assert "\n" not in str(exc.value) and str(exc.value).startswith("x.mcap: ")


def test_no_or_older_config(tmp_path: pathlib.Path) -> None:
    none = tmp_path / "none.mcap"
    old = tmp_path / "old.mcap"
    write_synthetic_recording(none, hours=0.02, frames=False, config=False)
    write_synthetic_recording(old, hours=0.02, frames=False, config="names")
    with pytest.raises(NoRecordedConfig, match="has no /config"):
        RecordedConfig.from_recording(none)
    with pytest.raises(NoRecordedConfig, match="older than the hale.config/2 layout"):
        RecordedConfig.from_recording(old)


# ------------------------------------------------------------------------------ downstream tools
@pytest.mark.slow
def test_tools_use_the_recorded_aircraft(big_battery: pathlib.Path, tmp_path: pathlib.Path) -> None:
    """Recorded with an aircraft TOML that is then deleted: report, export (tlog, CSV) and
    replay --rrd still work and use the recorded battery (SOC, summary), not martin2018."""
    truth = load_params(big_battery)
    rec = tmp_path / "nmpc_winter.mcap"
    write_synthetic_recording(rec, hours=0.2, params=truth, aircraft=str(big_battery))
    big_battery.unlink()
    cap = truth.battery.capacity
    assert cap != load_params("martin2018").battery.capacity

    f = load_flight(rec)
    assert f.vehicle.capacity == pytest.approx(cap) and "bigbatt" in f.vehicle.source

    files = export_csv(rec, tmp_path / "csv")
    assert tmp_path / "csv" / "config.csv" in files
    with open(tmp_path / "csv" / "states.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    soc = np.array([float(r["soc [-]"]) for r in rows])
    E = np.array([float(r["E [J]"]) for r in rows])
    np.testing.assert_allclose(soc, E / cap)
    assert soc[0] == pytest.approx(truth.battery.initial_soc, abs=1e-3)
    assert export_tlog(rec, tmp_path / "run.tlog") > 0

    res = _cli("report", str(rec), "--out", str(tmp_path / "rep"))
    assert res.returncode == 0, res.stderr
    assert "warning" not in res.stderr
    text = (tmp_path / "rep" / "summary.md").read_text()
    assert f"{cap / 1e6:.2f}" in text and "vehicle_params (bigbatt)" in text

    res = _cli("replay", str(rec), "--rrd", str(tmp_path / "run.rrd"))
    assert res.returncode == 0, res.stderr
    assert (tmp_path / "run.rrd").stat().st_size > 10_000
    from gcs_planner.tools.replay import _describe

    assert f"battery capacity {cap / 1e6:.2f} MJ" in _describe(f)


@pytest.mark.slow
def test_cli_bad_config_is_one_line(tmp_path: pathlib.Path) -> None:
    """A /config with a wrong key: report, export and rehearse --like say so in one line."""
    bad = tmp_path / "bad.mcap"
    data = _record()
    data["nmpc"]["horizon"] = 900.0
    with Recorder(bad) as rec:
        rec.write(tp.CONFIG_TOPIC, data, 1.7e9)
        rec.write(tp.STATE_TOPIC, tp.VehicleState(1.7e9, 0, 0, 18288.0, 30.0, 0, 0, 1e7).as_dict(), 1.7e9)
    none = tmp_path / "none.mcap"
    write_synthetic_recording(none, hours=0.02, frames=False, config=False)
    for args, what in (
        (("report", str(bad), "--out", str(tmp_path / "r")), "unknown key nmpc.horizon"),
        (("export", str(bad), "--csv", str(tmp_path / "c")), "unknown key nmpc.horizon"),
        (("rehearse", "--like", str(bad), "--out", str(tmp_path / "l")), "unknown key nmpc.horizon"),
        (("rehearse", "--like", str(none), "--out", str(tmp_path / "l")), "has no /config"),
    ):
        res = _cli(*args)
        assert res.returncode == 2, (args, res.stdout, res.stderr)
        err = res.stderr.strip()
        assert "Traceback" not in err and len(err.splitlines()) == 1 and what in err, (args, err)
    res = _cli("export", str(none), "--csv", str(tmp_path / "c2"))
    assert res.returncode == 0
    assert "gcs-planner: warning:" in res.stderr and "assuming preset martin2018" in res.stderr


# ------------------------------------------------------------------------------ schemas
def _missing_keys(schema: Any, payload: Any, path: str = "") -> list[str]:
    """Keys of ``payload`` the schema does not list (every top-level key; nested objects
    where their schema lists properties: free-form ones such as an event's ``data`` are
    described as such)."""
    if not isinstance(payload, dict) or not isinstance(schema, dict):
        return []
    props = schema.get("properties")
    if props is None:
        return [f"{path}.*"] if not path else []
    out = []
    for k, v in payload.items():
        if k not in props:
            out.append(f"{path}.{k}")
        else:
            out += _missing_keys(props[k], v, f"{path}.{k}")
    return out


def check_schemas(path: pathlib.Path) -> set[str]:
    """Every JSON channel's schema is non-empty and lists every key of every message, with a
    description (and a unit where the field has one); returns the topics checked."""
    reader = open_recording(path)
    checked = set()
    for topic, ch in reader.channels().items():
        if ch.message_encoding != "json":
            continue
        assert ch.schema_encoding == "jsonschema", topic
        schema = json.loads(ch.schema_data)
        assert schema.get("properties"), f"{topic}: schema {ch.schema_name} lists no fields"
        for key, prop in schema["properties"].items():
            assert prop.get("description"), f"{topic}.{key} has no description"
        for msg in reader.iter_messages([topic]):
            missing = _missing_keys(schema, msg.json())
            assert not missing, f"{topic}: schema {ch.schema_name} does not list {missing}"
        checked.add(topic)
    return checked


def test_every_channel_schema_lists_its_fields(tmp_path: pathlib.Path) -> None:
    rec = tmp_path / "run.mcap"
    write_synthetic_recording(rec, hours=0.05)
    with Recorder(tmp_path / "params.mcap") as r:  # the vehicle's parameters as the link records them
        r.write(tp.PARAMS_TOPIC, {"STN_RADIUS": 3300.0, "FS_GCS_TMO": 10.0, "SR_HALE_STATE": 1.0}, 1.7e9)
    checked = check_schemas(rec) | check_schemas(tmp_path / "params.mcap")
    assert {
        tp.STATE_TOPIC,
        tp.PLAN_TOPIC,
        tp.SOLVE_TOPIC,
        tp.EVENT_TOPIC,
        tp.CONFIG_TOPIC,
        tp.SUMMARY_TOPIC,
        tp.PARAMS_TOPIC,
        "/telemetry/location",
    } <= checked
    state = json.loads(open_recording(rec).channels()[tp.STATE_TOPIC].schema_data)
    assert state["properties"]["h"]["unit"] == "m" and state["properties"]["h"]["type"] == "number"
    assert state["properties"]["mode"]["type"] == "string"
    config = json.loads(open_recording(rec).channels()[tp.CONFIG_TOPIC].schema_data)
    battery = config["properties"]["vehicle_params"]["properties"]["battery"]["properties"]
    assert battery["mass"]["unit"] == "kg"


def test_payload_dataclasses_document_every_field() -> None:
    """Every field of every payload dataclass has a unit entry and a description."""
    import dataclasses

    for cls in (tp.VehicleState, tp.PlanRecord, tp.SolveRecord, tp.EventRecord):
        for f in dataclasses.fields(cls):
            unit, doc = tp.field_doc(cls, f.name)
            assert doc, f"{cls.__name__}.{f.name} has no description"
        stale = set(tp.FIELD_DOCS.get(cls, {})) - {f.name for f in dataclasses.fields(cls)}
        assert not stale, f"{cls.__name__}: documented fields that do not exist: {stale}"


# ------------------------------------------------------------------------------ --like
@pytest.mark.slow
def test_rehearse_like_repeats_the_run(big_battery: pathlib.Path, tmp_path: pathlib.Path) -> None:
    """A short lockstep rehearsal with an aircraft TOML, the TOML deleted, and its --like
    re-run: the same /telemetry/state messages, the same configuration."""
    first = _rehearsal(
        "--planner",
        "orbit",
        "--hours",
        "0.05",
        "--season",
        "spring",
        "--start-hours",
        "1",
        "--aircraft",
        str(big_battery),
        "--out",
        str(tmp_path / "a"),
    )
    big_battery.unlink()
    second = _rehearsal("--like", str(first), "--out", str(tmp_path / "b"))

    def states(p: pathlib.Path) -> list:
        return flight_content(p, (tp.STATE_TOPIC,))[tp.STATE_TOPIC]

    a, b = states(first), states(second)
    assert len(a) > 150 and a == b
    ca, cb = RecordedConfig.from_recording(first), RecordedConfig.from_recording(second)
    assert cb.vehicle_params == ca.vehicle_params and cb.vehicle_params.battery.mass == BIG_BATTERY_KG
    assert (cb.season, cb.planner, cb.hours, cb.t_start, cb.nmpc, cb.loop) == (
        ca.season,
        ca.planner,
        ca.hours,
        ca.t_start,
        ca.nmpc,
        ca.loop,
    )
    # an option given on the command line overrides the recording
    third = _rehearsal("--like", str(first), "--hours", "0.02", "--out", str(tmp_path / "c"))
    c = states(third)
    assert 0 < len(c) < len(a) and c[:-1] == a[: len(c) - 1]  # it ends holding at its end
    for p in (first, second):
        assert {
            tp.STATE_TOPIC,
            tp.CONFIG_TOPIC,
            tp.PARAMS_TOPIC,
            tp.SUMMARY_TOPIC,
            tp.PLAN_TOPIC,
            tp.SOLVE_TOPIC,
        } <= check_schemas(p)


@pytest.mark.slow
def test_rehearse_like_repeats_an_nmpc_run(tmp_path: pathlib.Path) -> None:
    """The NMPC configuration (a planning file, then gone) comes from the recording; no CPU
    time limit, so that a loaded machine cannot make the two runs differ."""
    planning = tmp_path / "planning.toml"
    planning.write_text("[nmpc]\nmove_cost_bank = 2.5\n[nmpc.ipopt]\nmax_cpu_time = 600.0\n")
    first = _rehearsal(
        "--planner", "nmpc", "--hours", "0.05", "--out", str(tmp_path / "a"), "--nmpc-config", str(planning)
    )
    planning.unlink()
    second = _rehearsal("--like", str(first), "--out", str(tmp_path / "b"))
    nmpc = RecordedConfig.from_recording(second).nmpc
    assert nmpc.move_cost_bank == 2.5 and nmpc.ipopt.max_cpu_time == 600.0
    a, b = (flight_content(p) for p in (first, second))
    assert a == b


def test_aircraft_overrides_are_recorded_as_objects_and_read_in_both_forms(tmp_path: pathlib.Path) -> None:
    """Foxglove types no list of pairs: the overrides are recorded as {key, value} objects;
    --like reads them, and the [key, value] pairs of older recordings, into the same rehearsal."""
    over = (("site.latitude_deg", 47.6), ("site.longitude_deg", -122.3))
    data = _json_round_trip(_record(aircraft_overrides=over))
    assert data["rehearsal"]["aircraft_overrides"] == [
        {"key": "site.latitude_deg", "value": 47.6},
        {"key": "site.longitude_deg", "value": -122.3},
    ]
    old = json.loads(json.dumps(data))
    old["rehearsal"]["aircraft_overrides"] = [list(p) for p in over]
    for record in (data, old):
        rc = RecordedConfig.from_dict(record)
        assert rc.rehearsal["aircraft_overrides"] == [list(p) for p in over]  # the pairs cli --like merges
        assert rc.rehearsal_config(tmp_path / "like").aircraft_overrides == over
    bad = json.loads(json.dumps(data))
    bad["rehearsal"]["aircraft_overrides"][1] = {"key": "site.latitude_deg"}
    with pytest.raises(RunConfigError, match=r"rehearsal.aircraft_overrides\[1\]"):
        RecordedConfig.from_dict(bad, "x.mcap")

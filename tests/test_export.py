"""Tests of gcs_planner.tools.export: the flight loader, tlog and CSV export.

``write_synthetic_recording`` (also used by test_replay.py and test_report.py) writes a plausible
recording with the Recorder: 1 Hz VehicleStates of an 8-minute fabiform-ish orbit, a plan with
its whole horizon every 80 s, solver statistics, events, /config, and raw common-dialect MAVLink 2
frames (HEARTBEAT, GLOBAL_POSITION_INT, ATTITUDE down, COMMAND_LONG up).
"""

from __future__ import annotations

import csv
import math
import pathlib
import shutil
from typing import Any

import numpy as np
import pytest

from gcs_planner.log import topics as tp
from gcs_planner.log.flight import load_flight
from gcs_planner.log.writer import Recorder
from gcs_planner.tools.export import ExportError, export_csv, export_tlog
from sitl_aircraft.mission import SEASONS, dawn_utc
from sitl_aircraft.params import load_params

G = 9.80665
MASS = 349.7
H_MIN = 18288.0


def _mav() -> Any:
    from pymavlink.dialects.v20 import common

    return common.MAVLink(None, srcSystem=1, srcComponent=1)


def write_synthetic_recording(
    path: pathlib.Path,
    *,
    hours: float = 1.0,
    planner: str = "nmpc",
    season: str = "winter",
    rate_hz: float = 1.0,
    gain: float = 1.0,
    frames: bool = True,
    close: bool = True,
    config: bool | str = True,
    params: Any = None,
    aircraft: str = "martin2018",
) -> dict[str, Any]:
    """Write a synthetic recording starting at the season's dawn; return what was written:
    ``downlink``/``uplink`` lists of (vehicle time [s], frame bytes), ``t0``, ``n_states``.

    ``config``: True writes the full ``/config`` of :func:`gcs_planner.log.run_config.config_record`
    (vehicle ``params``, default martin2018, named ``aircraft``); ``"names"`` the older
    name-only record; False none."""
    params = params if params is not None else load_params("martin2018")
    t0 = dawn_utc(SEASONS[season], params.site)
    mav = _mav()
    up = _mav()
    written: dict[str, Any] = {"downlink": [], "uplink": [], "t0": t0}
    R, V = 2500.0, 33.0
    omega = V / R
    E = params.battery.initial_energy
    n = int(hours * 3600 * rate_hz) + 1
    rec = Recorder(path, flush_period_s=5.0)
    if config == "names":
        rec.write(tp.CONFIG_TOPIC, {"planner": planner, "season": season, "aircraft": aircraft, "hours": hours}, t0)
    elif config:
        from gcs_planner.log.run_config import config_record
        from gcs_planner.run_settings import RehearsalConfig

        cfg = RehearsalConfig(season=season, planner=planner, hours=hours, aircraft=aircraft)
        rec.write(
            tp.CONFIG_TOPIC,
            config_record(cfg, vehicle_params=params, t_start=t0, vehicle_command=["sitl-aircraft"]),
            t0,
        )
    rec.write(tp.EVENT_TOPIC, tp.EventRecord("mode", "mode GUIDED").as_dict(), t0)
    plan_id = 0
    for i in range(n):
        ts = i / rate_hz
        t = t0 + ts
        th = omega * ts
        x, y = R * math.cos(th), R * math.sin(th)
        psi = (th + math.pi / 2) % (2 * math.pi)
        h = H_MIN + 150.0 * (1 - math.cos(2 * math.pi * ts / 480.0)) + 0.05 * ts * gain
        dh = 150.0 * 2 * math.pi / 480.0 * math.sin(2 * math.pi * ts / 480.0) + 0.05 * gain
        gamma = math.asin(max(-1.0, min(1.0, dh / V)))
        bank = math.atan(V * V / (G * R)) * (1 + 0.3 * math.sin(th))
        alpha = 0.068 + 0.01 * math.sin(2 * math.pi * ts / 480.0)
        p_solar = gain * 14000.0 * min(1.0, ts / 5400.0) * (0.85 + 0.15 * math.sin(th))
        p_req = 2870.0 + 400.0 * math.sin(2 * math.pi * ts / 480.0)
        p_batt = p_solar - p_req
        E += p_batt / rate_hz
        thrust = 74.4 + 12.0 * math.sin(2 * math.pi * ts / 480.0)
        state = tp.VehicleState(
            t=t,
            x=x,
            y=y,
            h=h,
            V=V,
            gamma=gamma,
            psi=psi,
            E=E,
            p_solar=p_solar,
            p_required=p_req,
            p_battery=p_batt,
            thrust=thrust,
            alpha=alpha,
            bank=bank,
            mode="GUIDED",
            plan_id=plan_id,
            time_boot=ts,
        )
        rec.write(tp.STATE_TOPIC, state.as_dict(), t)
        if i % int(10 * rate_hz) == 0:
            rec.write_location(35.0853 + x / 111_195.0, -106.6056 + y / 91_000.0, h, t)
        if frames:
            tb = int(ts * 1000)
            msgs = [
                mav.heartbeat_encode(1, 0, 0x81, 0, 4),
                mav.global_position_int_encode(
                    tb,
                    int((35.0853 + x / 111_195.0) * 1e7),
                    int((-106.6056 + y / 91_000.0) * 1e7),
                    int(h * 1000),
                    int((h - 1600) * 1000),
                    int(V * math.cos(psi) * 100),
                    int(V * math.sin(psi) * 100),
                    0,
                    int(math.degrees(psi) * 100) % 36000,
                ),
                mav.attitude_encode(tb, bank, alpha + gamma, psi - 2 * math.pi * (psi > math.pi), 0.0, 0.0, omega),
            ]
            for m in msgs:
                raw = bytes(m.pack(mav))
                rec.write_frame("downlink", raw, t)
                written["downlink"].append((t, raw))
        if i % int(80 * rate_hz) == 0:
            plan_id += 1
            k = np.arange(113)
            thk = th + omega * 8.0 * k
            states = np.column_stack(
                [
                    R * np.cos(thk),
                    R * np.sin(thk),
                    np.full(113, h),
                    np.full(113, V),
                    np.zeros(113),
                    (thk + math.pi / 2) % (2 * math.pi),
                    E + 2000.0 * 8.0 * k,
                ]
            )
            controls = np.column_stack(
                [np.full(112, 74.4), np.full(112, alpha), np.full(112, bank), np.full(112, p_batt)]
            )
            plan = tp.PlanRecord(
                plan_id,
                planner,
                t,
                8.0,
                t + 80.0,
                states.tolist(),
                controls.tolist(),
                predicted_E_end=float(states[-1, 6]),
                wall_solve_s=0.08,
            )
            rec.write(tp.PLAN_TOPIC, plan.as_dict(), t)
            ok = plan_id % 7 != 3
            rec.write(
                tp.SOLVE_TOPIC,
                tp.SolveRecord(
                    plan_id,
                    planner,
                    t,
                    ok,
                    "Solve_Succeeded" if ok else "Maximum_Iterations_Exceeded",
                    12 + plan_id % 5,
                    0.05 + 0.01 * (plan_id % 4),
                    0.06,
                    1 if ok else 2,
                    "warm" if ok else "cold-retry",
                    objective=-1.0,
                ).as_dict(),
                t,
            )
            if not ok:
                rec.write(
                    tp.EVENT_TOPIC,
                    tp.EventRecord(
                        "solver-failure", f"plan {plan_id}: retried cold", "warning", {"plan_id": plan_id}
                    ).as_dict(),
                    t,
                )
            if frames:
                raw = bytes(up.command_long_encode(1, 1, 31000, 0, plan_id, 0, 0, 0, 0, 0, 0).pack(up))
                rec.write_frame("uplink", raw, t)
                written["uplink"].append((t, raw))
    rec.write(tp.EVENT_TOPIC, tp.EventRecord("breach", "outside 3000 m", "error").as_dict(), t)
    rec.write(tp.SUMMARY_TOPIC, {"E_end_MJ": E / 1e6, "n_solves": plan_id}, t)
    if close:
        rec.close()
    else:
        rec.flush()
    written["n_states"] = n
    written["t_end"] = t
    return written


def truncate_copy(src: pathlib.Path, dst: pathlib.Path, fraction: float = 0.5) -> pathlib.Path:
    """Copy ``src`` to ``dst`` keeping only the first ``fraction`` of its bytes (no footer)."""
    data = src.read_bytes()
    dst.write_bytes(data[: int(len(data) * fraction)])
    return dst


@pytest.fixture(scope="module")
def recording(tmp_path_factory: pytest.TempPathFactory) -> tuple[pathlib.Path, dict[str, Any]]:
    path = tmp_path_factory.mktemp("rec") / "nmpc_winter.mcap"
    return path, write_synthetic_recording(path, hours=0.5)


def test_load_flight(recording: tuple[pathlib.Path, dict[str, Any]]) -> None:
    path, written = recording
    f = load_flight(path)
    assert f.n_states == written["n_states"]
    assert f.planner == "nmpc" and f.season == "winter" and f.label == "nmpc winter"
    assert not f.truncated and f.skipped == 0
    assert np.all(np.diff(f.t) > 0)
    assert len(f.plans) == len(f.solves) >= 20
    assert f.vehicle.h_min == H_MIN and f.vehicle.station_radius == 3000.0
    te = f.total_energy
    np.testing.assert_allclose(te - f.states["E"], MASS * G * (f.states["h"] - H_MIN))
    assert f.summary is not None and "E_end_MJ" in f.summary
    assert f.recorded is not None and f.recorded.vehicle_params == load_params("martin2018")
    assert f.vehicle.source.startswith("/config vehicle_params")


def test_older_recording_falls_back_with_a_warning(tmp_path: pathlib.Path) -> None:
    """A name-only /config (older recordings) is said to be one, and only then the aircraft it
    names is assumed; a gone aircraft file falls back to martin2018, named in the warning."""
    from gcs_planner.log.run_config import AssumedConfigWarning

    old = tmp_path / "old.mcap"
    write_synthetic_recording(old, hours=0.05, frames=False, config="names", aircraft=str(tmp_path / "gone.toml"))
    with pytest.warns(
        AssumedConfigWarning,
        match=r"older than .*assuming preset martin2018 "
        r"\(aircraft file .*gone.toml.* is gone\)",
    ):
        f = load_flight(old)
    assert f.recorded is None and f.vehicle.source.startswith("assumed preset martin2018")
    assert f.vehicle.h_min == H_MIN


def test_tlog_round_trip(recording: tuple[pathlib.Path, dict[str, Any]], tmp_path: pathlib.Path) -> None:
    from pymavlink import mavutil

    path, written = recording
    out = tmp_path / "flight.tlog"
    n = export_tlog(path, out)
    expected = sorted(written["downlink"] + written["uplink"], key=lambda r: r[0])
    assert n == len(expected)
    # parse the raw frames of the expected messages with the same dialect
    from pymavlink.dialects.v20 import common

    parser = common.MAVLink(None)
    parser.robust_parsing = True
    want = []
    for t, raw in written["downlink"] + written["uplink"]:
        want.append((t, parser.parse_char(raw)))
    conn = mavutil.mavlink_connection(str(out), dialect="common")
    got = []
    while True:
        m = conn.recv_match(blocking=False)
        if m is None:
            break
        if m.get_type() == "BAD_DATA":
            continue
        got.append(m)
    conn.close()
    assert len(got) == n
    # the file is in recording order: downlink and uplink interleaved as written
    by_type: dict[str, list[Any]] = {}
    for m in got:
        by_type.setdefault(m.get_type(), []).append(m)
    want_by_type: dict[str, list[tuple[float, Any]]] = {}
    for t, m in want:
        want_by_type.setdefault(m.get_type(), []).append((t, m))
    assert set(by_type) == {"HEARTBEAT", "GLOBAL_POSITION_INT", "ATTITUDE", "COMMAND_LONG"}
    for name, msgs in by_type.items():
        assert len(msgs) == len(want_by_type[name])
        for m, (t, w) in zip(msgs, want_by_type[name]):
            assert m.to_dict() == w.to_dict()
            assert m._timestamp == pytest.approx(t, abs=1e-5)


def test_csv(recording: tuple[pathlib.Path, dict[str, Any]], tmp_path: pathlib.Path) -> None:
    path, written = recording
    files = export_csv(path, tmp_path / "csv")
    names = {f.name for f in files}
    assert {"states.csv", "plans.csv", "solves.csv", "events.csv", "config.csv", "location.csv", "summary.csv"} <= names
    assert not names & {
        "log.csv",
        "scene.csv",
        "map_station.csv",
        "map_horizon.csv",
    }  # the Foxglove views: derived, no tables
    with open(tmp_path / "csv" / "states.csv", newline="") as fh:
        rows = list(csv.reader(fh))
    assert rows[0][:4] == ["t [s]", "x [m]", "y [m]", "h [m]"]
    assert "total_energy [J]" in rows[0]
    assert len(rows) == written["n_states"] + 1
    assert float(rows[1][0]) == pytest.approx(written["t0"])
    with open(tmp_path / "csv" / "plans.csv", newline="") as fh:
        plans = list(csv.DictReader(fh))
    assert len(plans) >= 20 and plans[0]["n_states [-]"] == "113"
    assert float(plans[0]["horizon [s]"]) == pytest.approx(896.0)
    with open(tmp_path / "csv" / "events.csv", newline="") as fh:
        events = list(csv.DictReader(fh))
    assert {e["kind"] for e in events} >= {"mode", "solver-failure", "breach"}


def test_truncated_exports(recording: tuple[pathlib.Path, dict[str, Any]], tmp_path: pathlib.Path) -> None:
    path, written = recording
    cut = truncate_copy(path, tmp_path / "cut.mcap", 0.5)
    f = load_flight(cut)
    assert f.truncated and 0 < f.n_states < written["n_states"]
    n = export_tlog(cut, tmp_path / "cut.tlog")
    assert 0 < n < len(written["downlink"]) + len(written["uplink"])
    assert (tmp_path / "cut.tlog").stat().st_size > 0
    export_csv(cut, tmp_path / "cutcsv")


def test_bad_input(tmp_path: pathlib.Path) -> None:
    with pytest.raises(ExportError, match="does not exist"):
        export_tlog(tmp_path / "missing.mcap", tmp_path / "x.tlog")
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"this is not an mcap file at all")
    with pytest.raises(ExportError, match="junk.mcap"):
        export_csv(junk, tmp_path / "out")
    empty = tmp_path / "noframes.mcap"
    write_synthetic_recording(empty, hours=0.01, frames=False)
    with pytest.raises(ExportError, match="no MAVLink frames"):
        export_tlog(empty, tmp_path / "x.tlog")
    assert not (tmp_path / "x.tlog").exists()


def test_cli_hook(recording: tuple[pathlib.Path, dict[str, Any]], tmp_path: pathlib.Path) -> None:
    from gcs_planner.cli import main  # the real command line, with the module's add_cli hook

    path, _ = recording
    assert main(["export", str(path), "--tlog", str(tmp_path / "a.tlog")]) == 0 and (tmp_path / "a.tlog").exists()
    assert main(["export", str(path), "--csv", str(tmp_path / "c")]) == 0 and (tmp_path / "c" / "states.csv").exists()
    with pytest.raises(SystemExit):
        main(["export", str(path)])
    shutil.rmtree(tmp_path / "c")


def old_form_copy(src: pathlib.Path, dst: pathlib.Path) -> pathlib.Path:
    """``src`` rewritten as recordings before the Foxglove-readable forms were: the frames bare
    on schema-less ``mavlink2`` channels, a plan's states and controls as lists in the layouts'
    order, the rehearsal's aircraft overrides as [key, value] pairs."""
    import json

    from mcap.writer import Writer

    from gcs_planner.log.reader import open_recording
    from sitl_aircraft.layout import CONTROL, STATE

    reader = open_recording(src)
    channels = reader.channels()
    with open(dst, "wb") as fh:
        w = Writer(fh)
        w.start()
        ids: dict[str, int] = {}
        for msg in reader.iter_messages():
            ch = channels[msg.topic]
            frames = ch.schema_name == "hale.MavlinkFrame"
            if msg.topic not in ids:
                schema = 0 if frames else w.register_schema(ch.schema_name, ch.schema_encoding, ch.schema_data)
                ids[msg.topic] = w.register_channel(
                    msg.topic, "mavlink2" if frames else "json", schema, dict(ch.metadata)
                )
            data = msg.data
            if frames:
                data = msg.frame
            elif msg.topic == tp.PLAN_TOPIC:
                plan = msg.json()
                plan["states"] = [[row[n] for n in STATE.names] for row in plan["states"]]
                plan["controls"] = [[row[n] for n in CONTROL.names] for row in plan["controls"]]
                data = json.dumps(plan).encode()
            elif msg.topic == tp.CONFIG_TOPIC:
                config = msg.json()
                reh = config.get("rehearsal") or {}
                if "aircraft_overrides" in reh:
                    reh["aircraft_overrides"] = [[o["key"], o["value"]] for o in reh["aircraft_overrides"]]
                data = json.dumps(config).encode()
            w.add_message(ids[msg.topic], msg.log_time_ns, data, msg.publish_time_ns)
        w.finish()
    return dst


def test_older_forms_read_the_same(recording: tuple[pathlib.Path, dict[str, Any]], tmp_path: pathlib.Path) -> None:
    """A recording of the older forms (bare mavlink2 frames, plan rows as lists) loads and
    exports (tlog: the frames replay sends too; CSV) the same as one of the current forms."""
    path, _ = recording
    old = old_form_copy(path, tmp_path / "old.mcap")
    from gcs_planner.log.reader import open_recording

    assert open_recording(old).channels()["/mavlink/downlink"].message_encoding == "mavlink2"
    first = next(open_recording(old).iter_messages([tp.PLAN_TOPIC])).json()
    assert isinstance(first["states"][0], list)
    new_f, old_f = load_flight(path), load_flight(old)
    assert old_f.plans == new_f.plans and len(new_f.plans) >= 20 and old_f.skipped == 0
    assert isinstance(new_f.plans[0][1].states[0], list) and len(new_f.plans[0][1].states[0]) == 7
    np.testing.assert_array_equal(new_f.plans[3][1].trajectory().states, old_f.plans[3][1].trajectory().states)
    assert export_tlog(old, tmp_path / "old.tlog") == export_tlog(path, tmp_path / "new.tlog")
    assert (tmp_path / "old.tlog").read_bytes() == (tmp_path / "new.tlog").read_bytes()
    export_csv(old, tmp_path / "old_csv")
    export_csv(path, tmp_path / "new_csv")
    for name in ("plans.csv", "states.csv"):
        assert (tmp_path / "old_csv" / name).read_text() == (tmp_path / "new_csv" / name).read_text()

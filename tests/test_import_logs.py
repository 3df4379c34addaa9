"""Real autopilot logs in: ``gcs-planner import`` and the tools on an ArduPilot tlog, a DataFlash
``.BIN`` (../shared/logs/arduplane, a real ArduPlane flight) and a PX4 ULog written here.

What is checked against pymavlink reading the same files directly: altitude, airspeed, battery
(voltage, consumed charge, the energy rule with BATT_CAPACITY) and the track (latitude,
longitude) at the same timestamps; what the log lacks is null/NaN, never another aircraft's value.
"""

from __future__ import annotations

import json
import math
import pathlib
import shutil
import statistics
import struct
import subprocess
import sys

import numpy as np
import pytest
from helpers import run_once

from gcs_planner.log.autopilot_logs import LogReadError, read_log
from gcs_planner.log.flight import load_flight
from gcs_planner.log.importer import BATTERY_TOPIC, as_recording, import_log
from gcs_planner.log.reader import open_recording
from sitl_aircraft.geodesy import ne_to_latlon

LOGS = pathlib.Path(__file__).resolve().parents[1].parent / "shared" / "logs" / "arduplane"
TLOG = LOGS / "guided-station.tlog"
BIN = LOGS / "guided-station.BIN"
ROOT = pathlib.Path(__file__).resolve().parents[1]

needs_logs = pytest.mark.skipif(
    not (TLOG.is_file() and BIN.is_file()), reason=f"the real ArduPlane logs are not there ({LOGS})"
)

#: An RC plane for the forecast's model: no solar array (panel efficiency 0), its altitude band.
RC_PLANE = """\
base = "hosseini2013"
[panel]
efficiency = 0.0
[limits]
h_min = 1600.0
h_max = 2000.0
station_radius = 1000.0
station_radius_hard = 1200.0
"""


@pytest.fixture(scope="module")
def imported(tmp_path_factory: pytest.TempPathFactory) -> dict[str, pathlib.Path]:
    if not (TLOG.is_file() and BIN.is_file()):
        pytest.skip(f"the real ArduPlane logs are not there ({LOGS})")

    def import_both(d: pathlib.Path) -> dict[str, str]:
        """The tools' own import of each log (``as_recording``: kept in the session's cache, where
        test_tools_take_the_logs finds it), copied here: ``import_log``'s records whatever the
        output's path (only the wall time of the import differs: publish_time, created_utc)."""
        out = {}
        for name, src in (("tlog", TLOG), ("bin", BIN)):
            dst = d / f"{name}.mcap"
            shutil.copyfile(as_recording(src), dst)
            assert sum(1 for _ in open_recording(dst).iter_messages(["/telemetry/state"])) > 1000
            out[name] = str(dst)
        return out

    return {
        k: pathlib.Path(v) for k, v in run_once(tmp_path_factory, "imported-logs", import_both).items()
    }  # read only


def _battery(path: pathlib.Path) -> list[dict]:
    return [json.loads(m.data) for m in open_recording(path).iter_messages([BATTERY_TOPIC])]


def _locations(path: pathlib.Path) -> np.ndarray:
    rows = [json.loads(m.data) for m in open_recording(path).iter_messages(["/telemetry/location"])]
    return np.array([[r["latitude"], r["longitude"], r["altitude"]] for r in rows])


# ---------------------------------------------------------------------------------------- tlog
@pytest.mark.slow
@needs_logs
def test_tlog_matches_pymavlink(imported: dict[str, pathlib.Path]) -> None:
    from pymavlink import mavutil

    conn = mavutil.mavlink_connection(str(TLOG), dialect="ardupilotmega")
    fix = home = False
    airspeed = None
    expect = {}  # time_boot_ms -> (lat, lon, alt, airspeed)
    bases, battery = [], []
    while (m := conn.recv_msg()) is not None:
        typ = m.get_type()
        if typ == "GPS_RAW_INT":
            fix = m.fix_type >= 3 and home
        elif typ == "HOME_POSITION":
            home = True
        elif typ == "VFR_HUD":
            airspeed = m.airspeed
        elif typ == "SYSTEM_TIME" and m.time_unix_usec:
            bases.append(m.time_unix_usec * 1e-6 - m.time_boot_ms * 1e-3)
        elif typ == "BATTERY_STATUS":
            battery.append((sum(v for v in m.voltages if v != 65535) / 1000.0, m.current_consumed * 3.6))
        elif typ == "GLOBAL_POSITION_INT" and fix:
            expect[m.time_boot_ms] = (m.lat * 1e-7, m.lon * 1e-7, m.alt * 1e-3, airspeed)
    f = load_flight(imported["tlog"])
    assert f.n_states == len(expect)
    s = f.states
    boot_ms = np.round(s["time_boot"] * 1e3).astype(int)
    want = np.array([expect[int(b)] for b in boot_ms])
    np.testing.assert_allclose(s["h"], want[:, 2], atol=1e-6)
    np.testing.assert_allclose(s["V"], want[:, 3].astype(float), rtol=1e-6)
    lat, lon = f.vehicle.latlon(s["x"], s["y"])
    np.testing.assert_allclose(lat, want[:, 0], atol=1e-9)
    np.testing.assert_allclose(lon, want[:, 1], atol=1e-9)
    loc = _locations(imported["tlog"])
    np.testing.assert_allclose(loc, want[:, :3], atol=1e-9)
    # vehicle time: the autopilot's GPS clock (SYSTEM_TIME) on its boot clock
    np.testing.assert_allclose(s["t"] - s["time_boot"], statistics.median(bases), atol=1e-3)
    got = [(b["voltage"], b["consumed"]) for b in _battery(imported["tlog"])]
    np.testing.assert_allclose(got, battery, rtol=1e-9)
    # the tlog has no BATT_CAPACITY: the battery energy is absent, and so is solar power
    assert np.isnan(s["E"]).all() and np.isnan(s["p_solar"]).all() and np.isnan(f.vehicle.capacity)
    assert math.isnan(f.vehicle.station_radius) and math.isnan(f.vehicle.mass)
    assert {"GUIDED", "RTL"} <= set(s["mode"])
    kinds = {e.kind for _, e in f.events}
    assert {"statustext", "mode", "command-ack"} <= kinds
    assert f.config["kind"] == "import" and f.config["aircraft"] is None
    # the raw frames are kept, byte for byte
    n = sum(1 for _ in open_recording(imported["tlog"]).iter_messages(["/mavlink/downlink", "/mavlink/uplink"]))
    assert n == 66740


# ---------------------------------------------------------------------------------------- DataFlash
@pytest.mark.slow  # the converted DataFlash log: about 7 s
@needs_logs
def test_dataflash_matches_pymavlink(imported: dict[str, pathlib.Path]) -> None:
    from pymavlink import mavutil

    conn = mavutil.mavlink_connection(str(BIN))
    fix, cap, airspeed, bat = False, None, None, None
    expect = []  # (t, lat, lon, alt, airspeed, E)
    bats = []
    while (m := conn.recv_match(type=["GPS", "POS", "CTUN", "BAT", "PARM"])) is not None:
        typ = m.get_type()
        if typ == "PARM" and m.Name == "BATT_CAPACITY":
            cap = m.Value
        elif typ == "GPS" and m.I == 0:
            fix = m.Status >= 3
        elif typ == "CTUN":
            airspeed = m.As
        elif typ == "BAT" and m.Inst == 0:
            bat = m.Volt * (cap - m.CurrTot) * 3.6
            bats.append((m._timestamp, m.Volt, m.CurrTot * 3.6, bat))
        elif typ == "POS" and fix:
            expect.append((m._timestamp, m.Lat, m.Lng, m.Alt, airspeed, bat))
    assert cap == 3300
    want = np.array(expect, dtype=float)
    f = load_flight(imported["bin"])
    s = f.states
    assert f.n_states == len(want)
    np.testing.assert_allclose(s["t"], want[:, 0], atol=1e-6)
    np.testing.assert_allclose(s["h"], want[:, 3], atol=1e-4)
    np.testing.assert_allclose(s["V"], want[:, 4], rtol=1e-6)
    np.testing.assert_allclose(s["E"], want[:, 5], rtol=1e-6)
    lat, lon = f.vehicle.latlon(s["x"], s["y"])
    np.testing.assert_allclose(lat, want[:, 1], atol=1e-9)
    np.testing.assert_allclose(lon, want[:, 2], atol=1e-9)
    got = np.array([(b["t"], b["voltage"], b["consumed"], b["E"]) for b in _battery(imported["bin"])])
    np.testing.assert_allclose(got, np.array(bats), rtol=1e-6)
    # the capacity: BATT_CAPACITY at the highest voltage; the state of charge starts full
    assert f.vehicle.capacity == pytest.approx(3300 * 3.6 * max(b[1] for b in bats), rel=1e-6)
    assert f.soc[0] == pytest.approx(1.0, abs=0.01) and 0.5 < f.soc[-1] < 0.8
    assert np.isnan(s["p_solar"]).all() and np.isnan(s["thrust"]).all()
    assert f.params["BATT_CAPACITY"] == 3300 and len(f.params) > 1000
    assert {"TAKEOFF", "GUIDED", "RTL"} <= set(s["mode"])


# ---------------------------------------------------------------------------------------- the tools
def _cli(*argv: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "gcs_planner.cli", *argv], cwd=ROOT, capture_output=True, text=True, timeout=300
    )


def _cli_here(capsys: pytest.CaptureFixture[str], *argv: str) -> subprocess.CompletedProcess[str]:
    """``gcs-planner ARGV`` in this process (an error path: no process of its own to start and
    no log to read again from its start-up); what its process would print on stderr: what
    ``main`` printed, every warning shown and every log record of WARNING or above (a process
    prints those through Python's last-resort handler; not the warnings its default filters
    ignore), one a line.  An exception ``main`` did
    not turn into its one line propagates: a traceback in the process."""
    import logging
    import warnings

    from gcs_planner.cli import main

    records: list[logging.LogRecord] = []
    handler = logging.Handler(logging.WARNING)
    handler.emit = records.append  # type: ignore[method-assign]
    root = logging.getLogger()
    capsys.readouterr()
    root.addHandler(handler)
    try:
        with warnings.catch_warnings(record=True) as shown:
            warnings.simplefilter("always")
            status = main(list(argv))
    finally:
        root.removeHandler(handler)
    out, err = capsys.readouterr()
    quiet = (ResourceWarning, DeprecationWarning, PendingDeprecationWarning, ImportWarning)  # a process ignores these
    err += "".join(f"{r.getMessage()}\n" for r in records)
    err += "".join(f"{w.message}\n" for w in shown if not issubclass(w.category, quiet))
    return subprocess.CompletedProcess(["gcs-planner", *argv], status, out, err)


@pytest.mark.slow
@needs_logs
@pytest.mark.parametrize("log", [TLOG, BIN], ids=["tlog", "bin"])
def test_tools_take_the_logs(log: pathlib.Path, tmp_path: pathlib.Path, capsys: pytest.CaptureFixture[str]) -> None:
    """report, replay --rrd, export --csv and forecast --from --at --aircraft on the raw log."""
    from gcs_planner.cli import main

    aircraft = tmp_path / "rc.toml"
    aircraft.write_text(RC_PLANE)
    assert main(["report", str(log), "--out", str(tmp_path / "report")]) == 0
    summary = (tmp_path / "report" / "summary.md").read_text()
    assert log.name in summary
    assert main(["replay", str(log), "--rrd", str(tmp_path / "r.rrd")]) == 0
    assert (tmp_path / "r.rrd").stat().st_size > 10_000
    assert main(["export", str(log), "--csv", str(tmp_path / "csv")]) == 0
    rows = (tmp_path / "csv" / "states.csv").read_text().splitlines()
    assert len(rows) > 1000 and "p_solar [W]" in rows[0]
    assert (tmp_path / "csv" / "telemetry_battery.csv").is_file()
    res = _cli("forecast", "--from", str(log), "--at", "0.05", "--aircraft", str(aircraft), "--json")
    assert res.returncode == 0, res.stderr
    assert "Traceback" not in res.stderr
    out = json.loads(res.stdout)
    assert out["E_start_MJ"] > 0 and out["E_end_MJ"] < out["E_start_MJ"]  # no solar array: it drains
    assert out["t_full_utc"] is None
    # without an aircraft: one line saying what is missing
    res = _cli_here(capsys, "forecast", "--from", str(log), "--at", "0.05")
    assert res.returncode == 2 and "Traceback" not in res.stderr
    assert (
        res.stderr.strip().splitlines()[-1].endswith("give --aircraft NAME|FILE (its site is moved to the log's home)")
    )


@pytest.mark.slow
@needs_logs
def test_import_command_and_truncated_logs(tmp_path: pathlib.Path, capsys: pytest.CaptureFixture[str]) -> None:
    res = _cli("import", str(TLOG), "-o", str(tmp_path / "t.mcap"), "--json")  # the command's own process
    assert res.returncode == 0, res.stderr
    info = json.loads(res.stdout)
    assert info["frames"] == 66740 and "p_solar" in info["absent"] and "E" in info["absent"]
    # the output exists: one line (this and the errors below in this process: _cli_here)
    res = _cli_here(capsys, "import", str(TLOG), "-o", str(tmp_path / "t.mcap"))
    assert res.returncode == 2 and len(res.stderr.strip().splitlines()) == 1 and "--force" in res.stderr
    # a DataFlash log cut before its first fixed position: one line, no traceback
    cut = tmp_path / "cut.BIN"
    cut.write_bytes(BIN.read_bytes()[:3000])
    res = _cli_here(capsys, "import", str(cut), "-o", str(tmp_path / "c.mcap"))
    assert res.returncode == 2 and "Traceback" not in res.stderr
    assert res.stderr.strip().splitlines() == [res.stderr.strip()]
    assert "no position with a 3D GPS fix" in res.stderr
    res = _cli_here(capsys, "report", str(cut), "--out", str(tmp_path / "rep"))
    assert res.returncode == 2 and "Traceback" not in res.stderr and "no position with a 3D GPS fix" in res.stderr
    # a tlog cut inside a frame: imported up to there, and it says so
    cut = tmp_path / "cut.tlog"
    cut.write_bytes(TLOG.read_bytes()[:1_000_003])
    log = read_log(cut)
    assert log.truncated and 500 < len(log.states) < 1000
    # not a log at all
    junk = tmp_path / "junk.tlog"
    junk.write_bytes(b"\x00" * 4096)
    res = _cli_here(capsys, "report", str(junk), "--out", str(tmp_path / "rep"))
    assert res.returncode == 2 and "Traceback" not in res.stderr and len(res.stderr.strip().splitlines()) == 1
    with pytest.raises(LogReadError):
        read_log(junk)


# ---------------------------------------------------------------------------------------- PX4 ULog
class _ULogWriter:
    """A minimal ULog (file format version 1) writer: formats, info, parameters, subscriptions,
    data and logged strings, as PX4 writes them (docs.px4.io, "ULog File Format")."""

    def __init__(self) -> None:
        self.buf = bytearray(b"ULog\x01\x12\x35\x01" + struct.pack("<Q", 0))
        self._msg(b"B", bytes(16) + struct.pack("<3Q", 0, 0, 0))
        self.formats: dict[str, list[tuple[str, str]]] = {}
        self.ids: dict[str, int] = {}

    def _msg(self, kind: bytes, payload: bytes) -> None:
        self.buf += struct.pack("<HB", len(payload), ord(kind)) + payload

    def fmt(self, name: str, fields: list[tuple[str, str]]) -> None:
        self.formats[name] = [("uint64_t", "timestamp"), *fields]
        self._msg(b"F", f"{name}:{''.join(f'{t} {n};' for t, n in self.formats[name])}".encode())

    def info(self, key: str, value: str) -> None:
        k = f"char[{len(value)}] {key}".encode()
        self._msg(b"I", bytes([len(k)]) + k + value.encode())

    def param(self, name: str, value: float) -> None:
        k = f"float {name}".encode()
        self._msg(b"P", bytes([len(k)]) + k + struct.pack("<f", value))

    def subscribe(self, name: str) -> None:
        self.ids[name] = len(self.ids)
        self._msg(b"A", struct.pack("<BH", 0, self.ids[name]) + name.encode())

    def data(self, name: str, **values: float) -> None:
        codes = {"uint64_t": "Q", "float": "f", "double": "d", "uint8_t": "B", "int32_t": "i"}
        payload = b""
        for typ, field in self.formats[name]:
            if typ.endswith("]"):
                base, n = typ[:-1].split("[")
                payload += struct.pack(f"<{n}{codes[base]}", *values[field])
            else:
                payload += struct.pack("<" + codes[typ], values[field])
        self._msg(b"D", struct.pack("<H", self.ids[name]) + payload)

    def log(self, level: int, t_us: int, text: str) -> None:
        self._msg(b"L", struct.pack("<BQ", ord("0") + level, t_us) + text.encode())


def _write_ulog(path: pathlib.Path, n: int = 60) -> dict[str, float]:
    """A 60 s PX4 flight: 1 Hz states circling 200 m about a home at 47.4 N, 8.5 E, 500 m MSL."""
    w = _ULogWriter()
    w.fmt("vehicle_gps_position", [("uint64_t", "time_utc_usec"), ("uint8_t", "fix_type")])
    w.fmt("vehicle_global_position", [("double", "lat"), ("double", "lon"), ("float", "alt")])
    w.fmt("vehicle_local_position", [("float", "vx"), ("float", "vy"), ("float", "vz")])
    w.fmt("vehicle_attitude", [("float[4]", "q")])
    w.fmt("airspeed_validated", [("float", "true_airspeed_m_s")])
    w.fmt(
        "battery_status",
        [("float", "voltage_v"), ("float", "current_a"), ("float", "discharged_mah"), ("float", "remaining")],
    )
    w.fmt("vehicle_status", [("uint8_t", "nav_state")])
    w.fmt("home_position", [("double", "lat"), ("double", "lon"), ("float", "alt")])
    w.info("sys_name", "PX4")
    w.info("ver_hw", "PX4_SITL")
    w.param("BAT1_CAPACITY", 5000.0)
    for name in w.formats:
        w.subscribe(name)
    utc0 = 1_798_000_000_000_000  # us
    w.data("home_position", timestamp=1_000_000, lat=47.4, lon=8.5, alt=500.0)
    w.log(6, 1_500_000, "Takeoff detected")
    for k in range(n):
        ts = 2_000_000 + k * 1_000_000
        ang = k * 0.1
        w.data("vehicle_gps_position", timestamp=ts, time_utc_usec=utc0 + ts, fix_type=3)
        w.data("vehicle_status", timestamp=ts, nav_state=21 if k >= 10 else 4)
        w.data(
            "battery_status",
            timestamp=ts,
            voltage_v=16.0 - 0.01 * k,
            current_a=10.0,
            discharged_mah=100.0 + k,
            remaining=0.9,
        )
        w.data("airspeed_validated", timestamp=ts, true_airspeed_m_s=15.0 + 0.1 * k)
        yaw = ang + math.pi / 2
        w.data("vehicle_attitude", timestamp=ts, q=[math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)])
        w.data("vehicle_local_position", timestamp=ts, vx=-20.0 * math.sin(ang), vy=20.0 * math.cos(ang), vz=-1.0)
        north, east = 200.0 * math.cos(ang), 200.0 * math.sin(ang)
        lat, lon = ne_to_latlon(47.4, 8.5, north, east)
        w.data("vehicle_global_position", timestamp=ts, lat=float(lat), lon=float(lon), alt=600.0 + k)
    w.log(4, 70_000_000, "Low battery")
    path.write_bytes(bytes(w.buf))
    return {"utc0": utc0 * 1e-6}


def test_px4_ulog_imports(tmp_path: pathlib.Path) -> None:
    ulg = tmp_path / "flight.ulg"
    meta = _write_ulog(ulg)
    res = import_log(ulg, tmp_path / "flight.mcap")
    assert res.kind == "px4-ulog" and res.states == 60
    f = load_flight(res.out)
    s = f.states
    k = np.arange(60)
    np.testing.assert_allclose(s["t"], meta["utc0"] + 2.0 + k, atol=1e-6)  # GPS UTC
    np.testing.assert_allclose(s["h"], 600.0 + k, atol=1e-4)
    np.testing.assert_allclose(s["V"], 15.0 + 0.1 * k, rtol=1e-6)
    np.testing.assert_allclose(np.hypot(s["x"], s["y"]), 200.0, rtol=1e-6)  # about the home
    np.testing.assert_allclose(s["psi"], (k * 0.1 + math.pi / 2) % (2 * math.pi), atol=1e-5)
    np.testing.assert_allclose(s["gamma"], math.atan2(1.0, 20.0), rtol=1e-5)
    volt = 16.0 - 0.01 * k
    np.testing.assert_allclose(s["E"], volt.astype(np.float32) * (5000.0 - (100.0 + k)) * 3.6, rtol=1e-6)
    assert f.vehicle.capacity == pytest.approx(5000 * 3.6 * 16.0)
    assert s["mode"][0] == "AUTO_LOITER" and s["mode"][-1] == "ORBIT"
    assert np.isnan(s["p_solar"]).all() and np.isnan(s["thrust"]).all()
    texts = {(e.kind, e.text, e.severity) for _, e in f.events}
    assert ("statustext", "Takeoff detected", "info") in texts and ("statustext", "Low battery", "warning") in texts
    assert f.params["BAT1_CAPACITY"] == 5000.0
    assert f.config["source"]["kind"] == "px4-ulog" and f.config["site"]["latitude_deg"] == 47.4
    # a ULog cut inside its definitions: one line
    cut = tmp_path / "cut.ulg"
    cut.write_bytes(ulg.read_bytes()[:200])
    with pytest.raises(LogReadError, match="cut.ulg"):
        read_log(cut)


@pytest.mark.slow  # the converted DataFlash log: about 7 s
@needs_logs
def test_dataflash_text_log_reads_as_the_binary(imported: dict[str, pathlib.Path], tmp_path: pathlib.Path) -> None:
    """A DataFlash text log (.log: FMT lines, then one message a line) of the BIN's first 120 s
    imports to the same states as the BIN."""
    from pymavlink import mavutil

    conn = mavutil.mavlink_connection(str(BIN))
    lines, seen, t0 = [], set(), None
    while (
        m := conn.recv_match(type=["GPS", "POS", "CTUN", "ATT", "XKF1", "BAT", "MODE", "MSG", "PARM", "ORGN"])
    ) is not None:
        typ = m.get_type()
        t0 = m._timestamp if t0 is None else t0
        if m._timestamp - t0 > 120.0:
            break
        if typ not in seen:
            fmt = conn.formats[conn.name_to_id[typ]]
            lines.append(f"FMT, {fmt.type}, {fmt.len}, {fmt.name}, {fmt.format}, {','.join(fmt.columns)}")
            seen.add(typ)
        lines.append(", ".join([typ, *(str(getattr(m, c)) for c in m._fieldnames)]))
    text = tmp_path / "flight.log"
    text.write_text("\n".join(lines) + "\n")
    res = import_log(text, tmp_path / "text.mcap")
    assert res.kind == "ardupilot-dataflash" and res.states > 1000
    a, b = load_flight(res.out).states, load_flight(imported["bin"]).states
    n = a["t"].size
    np.testing.assert_allclose(a["t"], b["t"][:n], atol=1e-5)
    for key in ("x", "y", "h", "V", "E", "psi", "bank"):
        np.testing.assert_allclose(a[key], b[key][:n], rtol=1e-5, atol=1e-4, err_msg=key)


@pytest.mark.slow
@needs_logs
def test_imports_open_in_foxglove(imported: dict[str, pathlib.Path]) -> None:
    """Every channel of an import passes Foxglove's JSON-schema reader and every message its
    schema (a null where a value is absent)."""
    import jsonschema
    from test_foxglove_schemas import _foxglove_reader_problems, _nullable_validator

    for path in imported.values():
        assert _foxglove_reader_problems(path) == {}
        reader = open_recording(path)
        for topic, ch in reader.channels().items():
            schema = json.loads(ch.schema_data)
            strict = ch.schema_name.startswith("foxglove.")
            validator = jsonschema.Draft202012Validator(schema) if strict else _nullable_validator(schema)
            for k, msg in enumerate(reader.iter_messages([topic])):
                if k > 200:
                    break
                errors = list(validator.iter_errors(msg.json()))
                assert not errors, f"{path.name} {topic}: {errors[0].message}"
        assert {
            "/telemetry/state",
            "/telemetry/location",
            BATTERY_TOPIC,
            "/events",
            "/log",
            "/params",
            "/config",
            "/scene",
        } <= set(reader.channels())


@pytest.mark.slow
def test_tools_take_a_px4_ulog(tmp_path: pathlib.Path) -> None:
    from gcs_planner.cli import main

    ulg = tmp_path / "flight.ulg"
    _write_ulog(ulg)
    assert main(["report", str(ulg), "--out", str(tmp_path / "report")]) == 0
    assert main(["replay", str(ulg), "--rrd", str(tmp_path / "r.rrd")]) == 0
    assert main(["export", str(ulg), "--csv", str(tmp_path / "csv")]) == 0
    aircraft = tmp_path / "px4.toml"
    aircraft.write_text(RC_PLANE.replace("1600.0", "500.0").replace("2000.0", "1000.0"))
    res = _cli("forecast", "--from", str(ulg), "--at", "0.01", "--aircraft", str(aircraft), "--json")
    assert res.returncode == 0, res.stderr
    out = json.loads(res.stdout)
    assert out["E_end_MJ"] < out["E_start_MJ"] and out["t_full_utc"] is None


@pytest.mark.slow
@needs_logs
def test_reading_a_log_leaves_no_file_open(tmp_path: pathlib.Path) -> None:
    """pymavlink's readers are closed after a read (the DataFlash one holds a memory map too):
    the first 300 kB of the tlog (it ends inside a frame) and 4 MB of the BIN (1430 positions;
    the whole logs take 3.5 s to read, and the file handling is the same)."""
    import gc
    import os
    import warnings

    from gcs_planner.log.autopilot_logs import read_log

    def open_files() -> set[str]:
        fds = "/proc/self/fd"
        return {os.readlink(f"{fds}/{n}") for n in os.listdir(fds) if os.path.exists(f"{fds}/{n}")}

    logs = []
    for src, size in ((TLOG, 300_000), (BIN, 4_000_000)):
        logs.append(tmp_path / src.name)
        with open(src, "rb") as f:
            logs[-1].write_bytes(f.read(size))
    gc.collect()
    before = open_files()
    for log in logs:
        read_log(log)
        # before any collection: a reader left open in a reference cycle holds its file until then
        assert not {f for f in open_files() - before if f.endswith((".tlog", ".BIN"))}, log
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", ResourceWarning)
        gc.collect()
    assert not [w for w in caught if issubclass(w.category, ResourceWarning)]


def test_a_log_is_imported_once_and_kept_for_the_next_command(
    tmp_path: pathlib.Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    """The tools' import of a raw log is kept in the ground station's cache (named by the log's
    bytes): the next command reads it back without reading the log, the same bytes; another log
    (one byte changed) is another import; a cache that cannot be written still gives this
    command its import; at most KEPT_IMPORTS are kept."""
    from gcs_planner.log import importer

    monkeypatch.setenv("GCS_PLANNER_CACHE", str(tmp_path / "cache"))
    ulg = tmp_path / "flight.ulg"
    _write_ulog(ulg)
    first = importer.as_recording(ulg)
    assert (
        first.parent.parent == tmp_path / "cache" / "imports" and "kept for the next command" in capsys.readouterr().err
    )

    def no_read(path: object) -> None:
        raise AssertionError("the log was read again")

    monkeypatch.setattr(importer, "_CACHE", {})  # the next command: a new process
    monkeypatch.setattr(importer, "read_log", no_read)
    again = importer.as_recording(ulg)
    assert again == first and "as imported before" in capsys.readouterr().err
    monkeypatch.undo()

    monkeypatch.setenv("GCS_PLANNER_CACHE", str(tmp_path / "cache"))
    other = tmp_path / "other.ulg"
    data = bytearray(ulg.read_bytes())
    data[-1] ^= 0x01
    other.write_bytes(bytes(data))
    assert importer.as_recording(other).parent != first.parent
    # a kept file cut short is imported again
    monkeypatch.setattr(importer, "_CACHE", {})
    first.write_bytes(first.read_bytes()[:-3])
    assert importer.as_recording(ulg) == first and load_flight(first).states["t"].size == 60

    # no cache to write: the import of this command, in a temporary directory
    monkeypatch.setattr(importer, "_CACHE", {})
    (tmp_path / "file").write_text("")
    monkeypatch.setenv("GCS_PLANNER_CACHE", str(tmp_path / "file"))
    tmp = importer.as_recording(ulg)
    assert tmp.is_file() and not tmp.is_relative_to(tmp_path) and "once for this command" in capsys.readouterr().err

    # the ones used least recently go
    monkeypatch.setenv("GCS_PLANNER_CACHE", str(tmp_path / "cache"))
    monkeypatch.setattr(importer, "KEPT_IMPORTS", 1)
    importer._prune(first.parent.parent, first.parent)
    assert [d for d in (tmp_path / "cache" / "imports").iterdir()] == [first.parent]

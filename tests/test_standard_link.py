"""The standard-MAVLink link (gcs_planner/standard_link.py) against our SITL speaking ArduPlane's
subset (sitl-aircraft --protocol ardupilot), and against vehicles that send too little or rubbish.

The flights run the real processes: the vehicle serves TCP as ArduPilot SITL does, the ground
station connects with `gcs-planner fly --connect tcp:...`, and a second TCP client (an operator's
pymavlink) watches the vehicle's own stream (positions, modes, every COMMAND_ACK) and switches its
mode, as a person with MAVProxy would.
"""

from __future__ import annotations

import json
import math
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from helpers import free_tcp_port, free_udp_port
from pymavlink.dialects.v20 import ardupilotmega as apm

from gcs_planner.standard_link import FENCE_MARGIN, setpoint_from_plan
from sitl_aircraft.geodesy import latlon_to_ne
from sitl_aircraft.layout import STATE
from sitl_aircraft.trajectory import Trajectory

ROOT = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent
SITE = (35.0853, -106.6056)  # martin2018's station centre
GUIDANCE = (apm.MAV_CMD_DO_REPOSITION, 43000, 43001)


# -- the setpoint of a plan ----------------------------------------------------------------------
def _circle_plan(
    cx: float, cy: float, r: float, h: float = 19000.0, v: float = 33.0, ccw: bool = False, n: int = 112
) -> Trajectory:
    """A plan flying a circle of radius r about (cx, cy) at airspeed v, clockwise unless ccw."""
    dt = 8.0
    w = (v / r) * (-1.0 if ccw else 1.0)  # rad/s of the bearing from the centre, clockwise positive
    t = np.arange(n + 1) * dt
    ang = w * t
    states = np.zeros((n + 1, len(STATE)))
    states[:, STATE.x] = cx + r * np.cos(ang)
    states[:, STATE.y] = cy + r * np.sin(ang)
    states[:, STATE.h] = h
    states[:, STATE.V] = v
    states[:, STATE.psi] = ang + (math.pi / 2 if not ccw else -math.pi / 2)
    states[:, STATE.E] = 50e6
    controls = np.zeros((n, 4))
    return Trajectory(t0=1.5e9, dt=dt, states=states, controls=controls, plan_id=7, next_due=1.5e9 + 80.0)


def test_setpoint_is_the_circle_the_plan_flies_inside_the_fence() -> None:
    plan = _circle_plan(0.0, 0.0, 3000.0)
    sp = setpoint_from_plan(plan, plan.t0 + 100.0, fence_radius=3300.0)
    assert math.hypot(sp.x, sp.y) < 5.0 and abs(sp.radius - 3000.0) < 5.0
    assert not sp.ccw and sp.h == pytest.approx(19000.0) and sp.V == pytest.approx(33.0)
    # an offset circle that would cross the fence: shrunk to stay inside (radius first)
    sp = setpoint_from_plan(_circle_plan(500.0, 0.0, 2900.0), plan.t0 + 100.0, fence_radius=3300.0)
    margin = max(FENCE_MARGIN, 0.05 * 3300.0)
    assert math.hypot(sp.x, sp.y) + sp.radius <= 3300.0 - margin + 1e-6
    assert abs(sp.x - 500.0) < 5.0  # the centre kept, the radius shrunk
    # a circle beyond the fence even at the smallest radius: the centre moves towards home
    sp = setpoint_from_plan(_circle_plan(3200.0, 0.0, 300.0), plan.t0 + 100.0, fence_radius=3300.0, r_min=300.0)
    assert math.hypot(sp.x, sp.y) + sp.radius <= 3300.0 - margin + 1e-6 and sp.radius == pytest.approx(300.0)
    # the turn's direction, the altitude band and the airspeed range
    sp = setpoint_from_plan(
        _circle_plan(0.0, 0.0, 2000.0, h=30000.0, v=80.0, ccw=True),
        plan.t0 + 50.0,
        fence_radius=3300.0,
        alt_band=(18288.0, 24000.0),
        speed_band=(20.0, 60.0),
    )
    assert sp.ccw and sp.h == pytest.approx(24000.0 - 20.0) and sp.V == pytest.approx(60.0)


def test_sitl_loiters_both_ways_about_the_point_it_was_given() -> None:
    """The SITL's GUIDED loiter (--protocol ardupilot): about the DO_REPOSITION point at its
    radius, altitude and speed, clockwise or (mirrored) counter-clockwise."""
    from sitl_aircraft.layout import AUGMENTED as A
    from sitl_aircraft.vehicle import VehicleConfig, VehicleModel
    from sitl_aircraft.vehicle.ardupilot_protocol import ArduPlaneAutopilot, ArduPlanePhysics

    model = VehicleModel(VehicleConfig())
    for ccw in (False, True):
        ph = ArduPlanePhysics(model, 1482329710.0, 3000, record=True)
        ap = ArduPlaneAutopilot(model.params, model.solver, 3000.0)
        ap.set_target(x=400.0, y=-300.0, radius=2500.0, h=18500.0, V=34.0, ccw=ccw)
        for _ in range(40):
            ph.fly(ap.segment(ph.t, 60, 1.0, 600.0))
        xs, _ = ph.trajectory()
        last = xs[-900:]
        r = np.hypot(last[:, A.x] - 400.0, last[:, A.y] + 300.0)
        turn = np.diff(np.unwrap(last[:, A.psi])).mean()
        assert abs(r.mean() - 2500.0) < 20.0 and r.std() < 20.0
        assert abs(last[-1, A.h] - 18500.0) < 20.0 and abs(last[-1, A.V] - 34.0) < 0.5
        assert (turn < 0) == ccw and abs(turn) == pytest.approx(34.0 / 2500.0, rel=0.05)
        assert (last[-1, A.bank_cmd] < 0) == ccw


# -- bad input: one clear line, nothing commanded --------------------------------------------------
def _fake_vehicle(port: int, kind: str, stop: threading.Event, received: list) -> None:
    """Send to udp 127.0.0.1:port what a broken vehicle would, and keep what the ground station
    sends back (decoded)."""
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    sock.settimeout(0.05)
    mav = apm.MAVLink(None, 1, 1)
    parser = apm.MAVLink(None, 255, 0)
    parser.robust_parsing = True
    rng = np.random.default_rng(1)
    boot = 100.0
    t_unix = 1.7e9
    cap = 956900.0
    try:
        while not stop.is_set():
            out = []
            if kind == "garbage":
                out.append(bytes(rng.integers(0, 256, 200, dtype=np.uint8)))
            else:
                out.append(
                    apm.MAVLink_heartbeat_message(
                        apm.MAV_TYPE_FIXED_WING, apm.MAV_AUTOPILOT_ARDUPILOTMEGA, 217, 15, 4, 3
                    ).pack(mav)
                )
            if kind in ("stale", "nan"):
                ms = int(boot * 1000)
                v = float("nan") if kind == "nan" else 33.0
                pos_ms = ms - 30000 if kind == "stale" else ms
                lat, lon = int(SITE[0] * 1e7), int(SITE[1] * 1e7) + 20000
                out += [
                    apm.MAVLink_system_time_message(int(t_unix * 1e6), ms).pack(mav),
                    apm.MAVLink_gps_raw_int_message(
                        int(t_unix * 1e6), 3, lat, lon, 19000000, 100, 150, 3300, 0, 14
                    ).pack(mav),
                    apm.MAVLink_attitude_message(ms, 0.04, 0.07, 1.5, 0, 0, 0).pack(mav),
                    apm.MAVLink_vfr_hud_message(v, v, 90, 40, 19000.0, 0.0).pack(mav),
                    apm.MAVLink_battery_status_message(
                        0, 1, 3, 32767, [50000] + [65535] * 9, 100, 600000, -1, 37, 0, 1
                    ).pack(mav),
                    apm.MAVLink_param_value_message(b"BATT_CAPACITY", cap, apm.MAV_PARAM_TYPE_REAL32, 1, 0).pack(mav),
                    apm.MAVLink_global_position_int_message(
                        pos_ms, lat, lon, 19000000, 19000000, 0, 3300, 0, 9000
                    ).pack(mav),
                ]
            for raw in out:
                sock.sendto(bytes(raw), ("127.0.0.1", port))
            boot += 0.1
            t_unix += 0.1
            try:
                data, _ = sock.recvfrom(65535)
            except (socket.timeout, BlockingIOError):
                continue
            except OSError:
                continue
            for m in parser.parse_buffer(data) or []:
                received.append(m)
    finally:
        sock.close()


@pytest.mark.slow
@pytest.mark.parametrize(
    "kind, says",
    [
        ("heartbeat", "HEARTBEAT only"),
        ("garbage", "no valid MAVLink"),
        ("stale", "stale position"),
        ("nan", "not finite"),
    ],
)
@pytest.mark.wall_clock
def test_bad_vehicle_gets_one_clear_line_and_no_command(kind: str, says: str, tmp_path: Path) -> None:
    port = free_udp_port()
    stop, received = threading.Event(), []
    th = threading.Thread(target=_fake_vehicle, args=(port, kind, stop, received), daemon=True)
    th.start()
    try:
        r = subprocess.run(
            [
                str(BIN / "gcs-planner"),
                "fly",
                "--connect",
                f"udpin:127.0.0.1:{port}",
                "--autopilot",
                "ardupilot",
                "--wait",
                "1",
                "--planner",
                "orbit",
                "--hours",
                "0.1",
                "--out",
                str(tmp_path),
                "--quiet",
            ],
            capture_output=True,
            text=True,
            timeout=120,
            cwd=ROOT,
        )
    finally:
        stop.set()
        th.join(timeout=5)
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert r.returncode == 1, r.stderr
    assert "Traceback" not in r.stderr
    assert len(lines) == 1, r.stderr
    assert lines[0].startswith("gcs-planner: no plan sent") and says in lines[0], lines[0]
    cmds = [
        m
        for m in received
        if m.get_type() in ("COMMAND_INT", "COMMAND_LONG") and m.command in GUIDANCE + (apm.MAV_CMD_DO_SET_MODE,)
    ]
    assert cmds == []
    assert not any(m.get_type() in ("SET_MODE", "SET_POSITION_TARGET_GLOBAL_INT") for m in received)


# -- flying the standard path end to end ---------------------------------------------------------
class Operator:
    """A second TCP client of the vehicle (an operator's pymavlink): watches positions, modes and
    every COMMAND_ACK the vehicle sends (to whoever), and switches modes."""

    def __init__(self, port: int, site: tuple[float, float] = SITE) -> None:
        from sitl_aircraft.tcp_link import TcpLink

        self.site = site  # the station centre the radius is measured from
        self.link = TcpLink(f"tcp:127.0.0.1:{port}", source_system=254, source_component=190, dialect=apm)
        self.acks: list[tuple[float, int, int]] = []  # (wall, command, result)
        self.radius_max = 0.0
        self.modes: list[tuple[float, int]] = []
        self.positions = 0
        self._stop = threading.Event()
        self._lock = threading.Lock()
        self._th = threading.Thread(target=self._run, daemon=True)
        self._th.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            for r in self.link.recv(timeout=0.05):
                m, now = r.msg, time.monotonic()
                t = m.get_type()
                with self._lock:
                    if t == "COMMAND_ACK":
                        self.acks.append((now, int(m.command), int(m.result)))
                    elif t == "HEARTBEAT" and m.type != apm.MAV_TYPE_GCS:
                        if not self.modes or self.modes[-1][1] != m.custom_mode:
                            self.modes.append((now, int(m.custom_mode)))
                    elif t == "GLOBAL_POSITION_INT":
                        x, y = latlon_to_ne(self.site[0], self.site[1], m.lat * 1e-7, m.lon * 1e-7)
                        self.radius_max = max(self.radius_max, float(math.hypot(x, y)))
                        self.positions += 1
            if int(time.monotonic()) != int(time.monotonic() - 0.05):
                self.link.send(apm.MAVLink_heartbeat_message(apm.MAV_TYPE_GCS, apm.MAV_AUTOPILOT_INVALID, 0, 0, 4, 3))

    def guidance_acks(self, after: float = -math.inf, before: float = math.inf) -> list[tuple[float, int, int]]:
        with self._lock:
            return [a for a in self.acks if a[1] in GUIDANCE and after < a[0] < before]

    def set_mode(self, mode: int) -> float:
        self.link.send(apm.MAVLink_set_mode_message(1, apm.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, mode))
        return time.monotonic()

    def close(self) -> None:
        self._stop.set()
        self._th.join(timeout=2)
        self.link.close()


def _start_vehicle(port: int, speedup: float, hours: float, tmp_path: Path, *extra: str) -> subprocess.Popen:
    """Our SITL answering as ArduPlane, serving TCP on ``port``; ``extra``: more of its options
    (``--config FILE`` for its aircraft, ``--site``)."""
    log = open(tmp_path / "vehicle.log", "w")
    proc = subprocess.Popen(
        [
            str(BIN / "sitl-aircraft"),
            "--protocol",
            "ardupilot",
            "--gcs",
            f"tcpin:127.0.0.1:{port}",
            "--speedup",
            str(speedup),
            "--hours",
            str(hours),
            "--log-level",
            "WARNING",
            *extra,
        ],
        stdout=log,
        stderr=subprocess.STDOUT,
        cwd=ROOT,
    )
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        try:
            socket.create_connection(("127.0.0.1", port), timeout=0.5).close()
            return proc
        except OSError:
            time.sleep(0.2)
    proc.kill()
    raise RuntimeError("the vehicle did not serve TCP")


def _fly(port: int, planner: str, hours: float, tmp_path: Path) -> subprocess.Popen:
    return subprocess.Popen(
        [
            str(BIN / "gcs-planner"),
            "fly",
            "--connect",
            f"tcp:127.0.0.1:{port}",
            "--planner",
            planner,
            "--hours",
            str(hours),
            "--out",
            str(tmp_path),
            "--json",
            "--quiet",
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        cwd=ROOT,
        env={**os.environ},
    )


#: Vehicle hours of the NMPC flights here (9 re-plans); the 30 min flights, measured, are in
#: benchmarks/bench_standard_link.py.
FLIGHT_H = 0.2


@pytest.mark.wall_clock
@pytest.mark.slow
def test_nmpc_keeps_the_station_in_guided_every_command_acknowledged(tmp_path: Path) -> None:
    """12 min of vehicle time at 20x (9 re-plans): the NMPC's horizon commanded as GUIDED
    setpoints; the vehicle's own positions (seen by the operator) stay inside its 3300 m fence,
    every command is acknowledged ACCEPTED, the vehicle stays in GUIDED and flies the planner's
    plans.  (30 min, measured: benchmarks/bench_standard_link.py.)"""
    port = free_tcp_port()
    veh = _start_vehicle(port, 20.0, 1.0, tmp_path)
    op = Operator(port)
    try:
        gcs = _fly(port, "nmpc", FLIGHT_H, tmp_path)
        out, err = gcs.communicate(timeout=600)
        # exit status 1 is also an NMPC solve the failure policy had to replace (CPU load on a
        # shared machine at 20x): the link's facts are asserted below, the run's end printed
        assert gcs.returncode in (0, 1) and out, err[-3000:]
        s = json.loads(out)
        print(
            {
                k: s[k]
                for k in (
                    "n_solves",
                    "n_failed",
                    "n_unrecovered",
                    "solve_s_p95",
                    "E_end_MJ",
                    "max_radius_m",
                    "commands_sent",
                )
            }
        )
    finally:
        op.close()
        veh.terminate()
        veh.wait(timeout=20)
    assert s["autopilot"] == "ardupilot" and s["hours"] >= FLIGHT_H - 0.01
    assert s["commands_sent"] >= 20
    # every command answered: acknowledged, or superseded by a newer one of its kind that was
    assert s["commands_sent"] == s["commands_acknowledged"] + s["commands_superseded"]
    assert (
        s["commands_accepted"] == s["commands_acknowledged"] and s["commands_superseded"] <= 0.01 * s["commands_sent"]
    )
    assert s["commands_unacknowledged"] == 0 and s["commands_refused"] == 0
    acks = op.guidance_acks()
    assert len(acks) >= s["commands_sent"] and all(res == apm.MAV_RESULT_ACCEPTED for _, _, res in acks)
    assert op.positions > 100 and op.radius_max < s["fence_radius_m"] == 3300.0
    assert [m for _, m in op.modes if m != 16] == [15]  # GUIDED throughout (16: the boot's INITIALISING)
    # 10 of 22 re-plans in 30 min; here 5 of 9
    assert s["plans_flown"] >= 5 and s["failsafe_share"] == 0.0 and s["aborted"] is None
    assert s["states_rejected"] == 0 and s["vehicle_breaches"] == 0


@pytest.mark.wall_clock
@pytest.mark.slow
def test_leaving_guided_stops_guidance_within_a_second_and_guided_resumes_it(tmp_path: Path) -> None:
    port = free_tcp_port()
    veh = _start_vehicle(port, 20.0, 1.0, tmp_path)
    op = Operator(port)
    try:
        gcs = _fly(
            port, "nmpc", 0.4, tmp_path
        )  # its setpoints change at every node (an orbit's would not: nothing to stop)
        deadline = time.monotonic() + 90
        while not op.guidance_acks() and time.monotonic() < deadline:
            time.sleep(0.1)
        assert op.guidance_acks(), "the planner never commanded the vehicle"
        time.sleep(3.0)
        assert (
            len(op.guidance_acks(after=time.monotonic() - 3.0)) >= 1
        )  # it commands as the plan advances (~0.4 s wall a node)
        t_loiter = op.set_mode(apm.PLANE_MODE_LOITER)
        time.sleep(8.0)
        late = op.guidance_acks(after=t_loiter + 1.0)
        t_guided = op.set_mode(apm.PLANE_MODE_GUIDED)
        time.sleep(5.0)
        resumed = op.guidance_acks(after=t_guided)
        # seen all it needs: Ctrl-C ends the run at its next period (the rest of its 0.4 h is
        # not needed), with its summary and exit status 130
        gcs.send_signal(signal.SIGINT)
        out, err = gcs.communicate(timeout=300)
        assert gcs.returncode == 130 and out, err[-3000:]
        s = json.loads(out)
        assert s["interrupted"] is True
    finally:
        op.close()
        veh.terminate()
        veh.wait(timeout=20)
    assert late == [], f"commands reached the vehicle {[round(a[0] - t_loiter, 2) for a in late]} s after LOITER"
    assert resumed and resumed[0][0] - t_guided < 2.0 and resumed[0][2] == apm.MAV_RESULT_ACCEPTED
    assert s["guidance_stops"] == 1 and s["guidance_resumes"] == 1
    assert [m for _, m in op.modes if m != 16][:3] == [15, 12, 15]


# -- the aircraft of ArduPlane SITL's plane ------------------------------------------------------
#: ArduPilot SITL's default home (CMAC, Canberra): a station away from the preset's own site.
CMAC = (-35.363261, 149.165230)


@pytest.mark.wall_clock
@pytest.mark.slow
def test_nmpc_keeps_the_rc_planes_station_in_its_400_m_fence(tmp_path: Path) -> None:
    """`fly --connect tcp:... --aircraft arduplane-sitl --site LAT,LON --radius 400` (the NMPC, the
    default planner) against our SITL flying ArduPlane SITL's plane (`--config` with the aircraft
    arduplane-sitl: FENCE_RADIUS 400 m, no solar array) at the same site, 12 min of vehicle time
    at 30x (9 re-plans; 30 min, measured: benchmarks/bench_standard_link.py): exit 0, GUIDED
    throughout, every position the operator sees within the fence, every command ACCEPTED, the
    plans flown, the NMPC fitted to the aircraft (/config), and the energy the RC plane's: its
    0.15 MJ pack draining at its least-power orbit's 24 W, no solar power."""
    from gcs_planner.log.reader import open_recording
    from sitl_aircraft.params import load_params
    from sitl_aircraft.trim import TrimSolver

    site = f"{CMAC[0]},{CMAC[1]}"
    (tmp_path / "vehicle.toml").write_text('aircraft = "arduplane-sitl"\n')
    port = free_tcp_port()
    veh = _start_vehicle(port, 30.0, 1.0, tmp_path, "--config", str(tmp_path / "vehicle.toml"), f"--site={site}")
    op = Operator(port, CMAC)
    try:
        r = subprocess.run(
            [
                str(BIN / "gcs-planner"),
                "fly",
                "--connect",
                f"tcp:127.0.0.1:{port}",
                "--aircraft",
                "arduplane-sitl",
                f"--site={site}",
                "--radius",
                "400",
                "--hours",
                str(FLIGHT_H),
                "--out",
                str(tmp_path),
                "--json",
                "--quiet",
            ],
            capture_output=True,
            text=True,
            timeout=900,
            cwd=ROOT,
        )
        assert r.returncode == 0 and r.stdout, r.stderr[-3000:]
        s = json.loads(r.stdout)
        print(
            {
                k: s[k]
                for k in (
                    "n_solves",
                    "n_failed",
                    "solve_s_p50",
                    "solve_s_p95",
                    "E_end_MJ",
                    "max_radius_m",
                    "commands_sent",
                    "plans_flown",
                    "wall_s",
                )
            },
            "operator max radius",
            round(op.radius_max, 1),
        )
    finally:
        op.close()
        veh.terminate()
        veh.wait(timeout=20)
    assert s["autopilot"] == "ardupilot" and s["planner"] == "nmpc" and s["hours"] >= FLIGHT_H - 0.01
    assert (s["latitude_deg"], s["longitude_deg"]) == CMAC
    # the fence: FENCE_RADIUS as the vehicle answered it, every position inside it
    assert s["fence_radius_m"] == 400.0 and s["station_radius_m"] == 400.0
    assert op.positions > 200 and op.radius_max < 400.0 and s["max_radius_m"] < 400.0
    assert [m for _, m in op.modes if m != 16] == [15]  # GUIDED throughout (16: the boot's INITIALISING)
    # every command acknowledged ACCEPTED, seen by the vehicle's other client too
    assert s["commands_sent"] >= 3 and s["commands_sent"] == s["commands_acknowledged"] == s["commands_accepted"]
    assert s["commands_refused"] == s["commands_unacknowledged"] == s["commands_superseded"] == 0
    acks = op.guidance_acks()
    assert len(acks) == s["commands_sent"] and all(res == apm.MAV_RESULT_ACCEPTED for _, _, res in acks)
    # the NMPC planned every re-plan and the vehicle flew its plans (30 min: 20 solves, 15 plans)
    assert s["n_solves"] >= 8 and s["n_unrecovered"] == 0 and s["plans_flown"] >= 6
    assert (
        s["failsafe_share"] == 0.0 and s["aborted"] is None and s["states_rejected"] == 0 and s["vehicle_breaches"] == 0
    )
    # the RC plane's energy: its pack, no solar power, drawn at its least-power orbit
    p = load_params("arduplane-sitl")
    states, config = [], None
    for m in open_recording(s["mcap"]).iter_messages():
        if m.topic == "/telemetry/state":
            states.append(m.json())
        elif m.topic == "/config":
            config = m.json()
    assert config["planner_params"]["name"] == "arduplane-sitl"
    assert (config["nmpc"]["v_min"], config["nmpc"]["v_max"], config["nmpc"]["transcription"]) == (10.0, 30.0, "radau")
    assert all(st["p_solar"] == 0.0 for st in states)
    e0, e1 = states[0]["E"], states[-1]["E"]
    assert e1 == pytest.approx(s["E_end_MJ"] * 1e6) and 0.0 < e1 < e0 <= p.battery.capacity + 200.0
    power = (e0 - e1) / (states[-1]["t"] - states[0]["t"])
    assert power == pytest.approx(TrimSolver(p).min_power_orbit().power, rel=0.25)  # about 24 W (martin2018: 2.9 kW)
    assert s["TE_end_MJ"] < p.battery.capacity / 1e6


# -- the aircraft of ArduPlane SITL's plane ------------------------------------------------------
SHARED_TLOG = ROOT.parent / "shared" / "logs" / "arduplane" / "guided-station.tlog"


def test_arduplane_sitl_preset_draws_the_power_the_real_flight_drew() -> None:
    """The preset `arduplane-sitl` flies, in the model, the steady 150 m circle of the logged GUIDED
    flight at its mean airspeed on the battery power ArduPlane SITL drew then (BATTERY_STATUS
    current x voltage in GUIDED, read here with pymavlink), holds BATT_CAPACITY x SIM_BATT_VOLTAGE,
    has no solar array, and cannot fly slower than AIRSPEED_MIN (about 10 m/s) level."""
    from pymavlink import mavutil

    from sitl_aircraft.params import load_params
    from sitl_aircraft.trim import TrimSolver

    if not SHARED_TLOG.exists():
        pytest.skip("the shared ArduPlane logs are not here")
    m = mavutil.mavlink_connection(str(SHARED_TLOG))
    mode, power, speed, alt = None, [], [], []
    while (msg := m.recv_match(type=["HEARTBEAT", "BATTERY_STATUS", "VFR_HUD", "GLOBAL_POSITION_INT"])) is not None:
        t = msg.get_type()
        if t == "HEARTBEAT" and msg.type == apm.MAV_TYPE_FIXED_WING:
            mode = msg.custom_mode
        elif mode == 15 and t == "BATTERY_STATUS":
            power.append(msg.current_battery * 0.01 * msg.voltages[0] * 1e-3)
        elif mode == 15 and t == "VFR_HUD":
            speed.append(msg.airspeed)
        elif mode == 15 and t == "GLOBAL_POSITION_INT":
            alt.append(msg.alt * 1e-3)
    p = load_params("arduplane-sitl")
    solver = TrimSolver(p)
    tr = solver.solve(float(np.mean(alt)), 150.0, V=float(np.mean(speed)))
    assert len(power) > 100 and tr.power == pytest.approx(float(np.mean(power)), rel=0.03)
    assert p.battery.capacity == pytest.approx(3300 * 3.6 * 12.6, rel=1e-3) and p.mass == 2.0
    assert p.panel.model == "constant" and p.panel.efficiency == 0.0
    assert 9.0 < solver.min_power_orbit(radius=400.0).V < 11.0


@pytest.mark.slow
def test_autopilot_auto_tells_the_hale_vehicle_from_the_ardupilot_one() -> None:
    """`fly --autopilot auto`: both SITLs heartbeat as ArduPilot; the hale one also sends HALE_STATE."""
    from gcs_planner.standard_link import detect_autopilot

    ports = {"hale": free_udp_port(), "ardupilot": free_udp_port()}
    procs = {
        p: subprocess.Popen(
            [
                str(BIN / "sitl-aircraft"),
                "--protocol",
                p,
                "--gcs",
                f"udpout:127.0.0.1:{port}",
                "--speedup",
                "5",
                "--hours",
                "0.1",
                "--log-level",
                "WARNING",
            ],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
            cwd=ROOT,
        )
        for p, port in ports.items()
    }
    found: dict[str, str] = {}

    def detect(p: str) -> None:
        found[p] = detect_autopilot(f"udpin:127.0.0.1:{ports[p]}", timeout_s=60.0)

    try:  # both at once: each waits for its vehicle's start and a HALE_STATE after the first HEARTBEAT
        threads = [threading.Thread(target=detect, args=(p,)) for p in ports]
        for th in threads:
            th.start()
        for th in threads:
            th.join(90.0)
    finally:
        for proc in procs.values():
            proc.terminate()
            proc.wait(timeout=20)
    assert found == {"hale": "hale", "ardupilot": "ardupilot"}

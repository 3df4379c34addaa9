"""The standard-MAVLink link speaking PX4 (gcs_planner/standard_link.py, ``--autopilot px4``)
against our SITL answering as PX4 (sitl-aircraft --protocol px4): PX4's mode encoding, the
commands a plan becomes, the answers PX4's commander and navigator give, and one flight of the
whole path (the operator's pymavlink watching and switching modes, as in
tests/test_standard_link.py, whose helpers it reuses).
"""

from __future__ import annotations

import json
import math
import subprocess
import time
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import pytest
from helpers import free_tcp_port, free_udp_port
from pymavlink.dialects.v20 import ardupilotmega as apm
from test_standard_link import BIN, ROOT, Operator, _circle_plan

from gcs_planner.standard_link import (
    FENCE_MARGIN,
    PX4_MAIN_MODES,
    Setpoint,
    StandardLink,
    px4_custom_mode,
    px4_mode_name,
    setpoint_from_plan,
)
from sitl_aircraft.params import load_params
from sitl_aircraft.vehicle import px4_protocol

HOLD = px4_custom_mode(4, 3)
RTL = px4_custom_mode(4, 5)
MISSION = px4_custom_mode(4, 4)
SITE_LL = (35.0853, -106.6056)  # martin2018's station centre
PX4_GUIDANCE = (apm.MAV_CMD_DO_REPOSITION, apm.MAV_CMD_DO_CHANGE_SPEED)


# -- the mode encoding ---------------------------------------------------------------------------
def test_px4_custom_modes_are_decoded_to_names() -> None:
    assert HOLD == 0x03040000 and px4_mode_name(HOLD) == "HOLD"
    assert px4_mode_name(RTL) == "AUTO.RTL" and px4_mode_name(MISSION) == "AUTO.MISSION"
    assert px4_mode_name(px4_custom_mode(4, 2)) == "AUTO.TAKEOFF"
    assert px4_mode_name(px4_custom_mode(4, 6)) == "AUTO.LAND"
    for main, name in PX4_MAIN_MODES.items():
        if main != 4:
            assert px4_mode_name(px4_custom_mode(main)) == name
    assert px4_mode_name(px4_custom_mode(6)) == "OFFBOARD" and px4_mode_name(1 << 16) == "MANUAL"
    # garbage: a name, never an exception
    assert px4_mode_name(0) == "PX4(0,0)" and px4_mode_name(px4_custom_mode(4, 99)) == "PX4(4,99)"
    assert px4_mode_name(0xFFFFFFFF) == "PX4(255,255)" and px4_mode_name(-1) == "PX4(255,255)"
    # the SITL encodes as the link decodes
    assert px4_protocol.px4_custom_mode(4, 3) == HOLD
    names = {px4_mode_name(px4_custom_mode(m, s)) for m, s, _ in px4_protocol.PX4_MODES.values()}
    assert names == {"HOLD", "AUTO.RTL", "AUTO.MISSION", "AUTO.READY"}


def test_sitl_heartbeat_is_px4s_and_a_failsafe_reports_rtl() -> None:
    sent: list[Any] = []
    tm = object.__new__(px4_protocol.PX4Telemetry)
    tm.send = sent.append  # type: ignore[method-assign]
    tm._system_status = lambda: apm.MAV_STATE_ACTIVE  # type: ignore[method-assign]
    for mode, failsafe, want in ((15, None, HOLD), (11, None, RTL), (12, None, MISSION), (12, "GCS lost", RTL)):
        tm.ap = SimpleNamespace(mode=mode, failsafe=failsafe)
        tm.heartbeat()
        assert sent[-1].autopilot == apm.MAV_AUTOPILOT_PX4 and sent[-1].custom_mode == want
        assert sent[-1].base_mode & apm.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED


# -- the commands of a plan ----------------------------------------------------------------------
class _Sent:
    """The link's outgoing messages, kept instead of sent."""

    def __init__(self, link: StandardLink) -> None:
        self.msgs: list[Any] = []
        link.send = self._send  # type: ignore[method-assign]

    def _send(self, msg: Any) -> bytes:
        self.msgs.append(msg)
        return b""

    def commands(self) -> list[Any]:
        return [m for m in self.msgs if m.get_type() in ("COMMAND_INT", "COMMAND_LONG")]


@pytest.fixture
def px4_link() -> Any:
    """A PX4 link to nowhere (nothing answers): its commands are looked at, not sent."""
    lk = StandardLink(
        f"udpout:127.0.0.1:{free_udp_port()}", params=load_params("martin2018"), autopilot="px4", heartbeat_period_s=60
    )
    sent = _Sent(lk)
    yield lk, sent
    lk._pending.clear()
    lk.close()


def _ack(cmd: int, result: int) -> Any:
    return apm.MAVLink_command_ack_message(cmd, result)


def test_a_setpoint_becomes_px4s_reposition_and_change_speed(px4_link: Any) -> None:
    lk, sent = px4_link
    sp = Setpoint(x=120.0, y=-80.0, radius=3000.0, ccw=False, h=19500.0, V=31.5, plan_id=4, t=1.5e9)
    lk._command_setpoint(sp)
    cmds = sent.commands()
    assert [c.command for c in cmds] == [apm.MAV_CMD_DO_REPOSITION, apm.MAV_CMD_DO_CHANGE_SPEED]
    rep, spd = cmds
    assert rep.get_type() == "COMMAND_INT" and rep.frame == apm.MAV_FRAME_GLOBAL
    assert rep.param1 == -1.0 and rep.param2 == 0.0  # ground speed unchanged; no mode change, ever
    assert rep.param3 == pytest.approx(3000.0) and math.isnan(rep.param4)
    site = lk.p.site
    assert rep.x == pytest.approx(site.latitude_deg * 1e7 + 120.0 / 111_000 * 1e7, abs=2000)
    assert rep.y != round(site.longitude_deg * 1e7) and rep.z == pytest.approx(19500.0)
    assert spd.param1 == apm.SPEED_TYPE_AIRSPEED and spd.param2 == pytest.approx(31.5) and spd.param3 == -1.0
    # no ArduPilot-only commands
    assert not any(c.command in (43000, 43001) for c in cmds)
    # within the dead bands nothing again; a new altitude is a new reposition only
    lk._command_setpoint(sp)
    assert len(sent.commands()) == 2
    lk._command_setpoint(Setpoint(120.0, -80.0, 3000.0, False, 19600.0, 31.5, 4, 1.5e9 + 8))
    assert [c.command for c in sent.commands()[2:]] == [apm.MAV_CMD_DO_REPOSITION]


def test_px4s_answers_are_taken_as_px4_means_them(px4_link: Any) -> None:
    lk, sent = px4_link
    lk._command_setpoint(Setpoint(0.0, 0.0, 3000.0, False, 19500.0, 31.5, 4, 1.5e9))
    # PX4's commander answers a reposition without the mode-change flag UNSUPPORTED (its navigator flies it in Hold)
    lk._on_ack(_ack(apm.MAV_CMD_DO_REPOSITION, apm.MAV_RESULT_UNSUPPORTED))
    lk._on_ack(_ack(apm.MAV_CMD_DO_CHANGE_SPEED, apm.MAV_RESULT_ACCEPTED))
    cs = lk.command_stats
    assert cs["accepted"] == 2 and cs["accepted_unsupported"] == 1 and cs["refused"] == 0
    assert lk._plan_results[4] == [(apm.MAV_CMD_DO_REPOSITION, 0), (apm.MAV_CMD_DO_CHANGE_SPEED, 0)]
    texts = [e.text for e in lk.events() if e.kind == "command-ack"]
    assert "DO_REPOSITION for plan 4: UNSUPPORTED (PX4's commander" in texts[0] and texts[1].endswith("ACCEPTED")
    # a refusal is one, its reason shown; a garbage result is a number, not a traceback
    lk._command_setpoint(Setpoint(0.0, 0.0, 3000.0, False, 19500.0, 40.0, 5, 1.5e9))
    lk._on_ack(_ack(apm.MAV_CMD_DO_CHANGE_SPEED, 200))
    assert cs["refused"] == 1 and "DO_CHANGE_SPEED for plan 5: 200" in lk.events()[-1].text
    # the navigator's geofence drop comes as a STATUSTEXT only: counted refused, said
    lk._handle(apm.MAVLink_statustext_message(2, b"Reposition is outside geofence"))
    assert cs["refused"] == 2 and any("dropped by the vehicle (Reposition" in e.text for e in lk.events())
    # long after the link's last reposition the text is someone else's: not counted
    lk._reposition_wall -= 60.0
    lk._handle(apm.MAVLink_statustext_message(2, b"Reposition is outside geofence"))
    assert cs["refused"] == 2
    # an ack for nothing sent is counted, not taken
    lk._on_ack(_ack(apm.MAV_CMD_DO_CHANGE_SPEED, apm.MAV_RESULT_ACCEPTED))
    assert cs["acks_unexpected"] == 1


def test_px4_parameters_are_read_by_their_names(px4_link: Any) -> None:
    lk, _ = px4_link
    for name, v in (("BAT1_CAPACITY", 5000.0), ("GF_MAX_HOR_DIST", 3300.0), ("NAV_LOITER_RAD", -2500.0)):
        lk._handle(apm.MAVLink_param_value_message(name.encode(), v, apm.MAV_PARAM_TYPE_REAL32, 6, 0))
    pv = lk.params
    assert pv["BATT_CAPACITY"] == 5000.0 and pv["FENCE_RADIUS"] == 3300.0 and pv["FENCE_TYPE"] == 2.0
    assert lk._fence()[0] == 3300.0
    assert lk._fixed_loiter() == (2500.0, True)  # NAV_LOITER_RAD < 0: counter-clockwise
    lk._handle(apm.MAVLink_param_value_message(b"GF_MAX_VER_DIST", 24000.0, apm.MAV_PARAM_TYPE_REAL32, 6, 0))
    assert pv["FENCE_TYPE"] == 3.0 and pv["FENCE_ALT_MAX"] == 24000.0
    lk._handle(apm.MAVLink_param_value_message(b"NAV_LOITER_RAD", float("nan"), apm.MAV_PARAM_TYPE_REAL32, 6, 0))
    assert lk._fixed_loiter() == (None, None) and "NAV_LOITER_RAD not read" in lk.events()[-1].text


def test_px4s_circle_is_its_loiter_radius_moved_inside_the_fence() -> None:
    plan = _circle_plan(800.0, 0.0, 1500.0)  # a plan turning clockwise about a point off the centre
    sp = setpoint_from_plan(plan, plan.t0 + 100.0, fence_radius=3300.0, radius=3000.0, ccw=True)
    margin = max(FENCE_MARGIN, 0.05 * 3300.0)
    assert sp.radius == 3000.0 and sp.ccw  # PX4's circle, not the plan's
    assert math.hypot(sp.x, sp.y) + sp.radius <= 3300.0 - margin + 1e-6 and sp.x > 0.0  # towards the plan's centre


def test_modes_only_with_take_control_as_px4s_do_set_mode(px4_link: Any) -> None:
    lk, sent = px4_link
    assert lk.guided_mode == "HOLD" and lk.set_mode("GUIDED") is False and sent.commands() == []
    assert "not commanding mode HOLD" in lk.events()[-1].text
    lk.take_control = True
    assert lk.set_mode("GUIDED") and lk.set_mode("LOITER") and lk.set_mode("AUTO.MISSION")
    got = [(c.command, c.param1, c.param2, c.param3) for c in sent.commands()]
    flag = float(apm.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED)
    assert got == [(apm.MAV_CMD_DO_SET_MODE, flag, 4.0, s) for s in (3.0, 5.0, 4.0)]
    with pytest.raises(ValueError):
        lk.set_mode("FBWA")


def test_leaving_hold_stops_guidance_at_once(px4_link: Any) -> None:
    lk, sent = px4_link
    hb = SimpleNamespace(custom_mode=HOLD)
    lk.heartbeat = hb
    lk._command_setpoint(Setpoint(0.0, 0.0, 3000.0, False, 19500.0, 31.5, 4, 1.5e9))
    assert len(lk._pending) == 2
    lk._mode_changed(HOLD, RTL)
    assert lk._pending == {} and lk.command_stats["dropped"] == 2
    assert "operator switched to AUTO.RTL: guidance stopped (no setpoints until HOLD" in lk.events()[-1].text
    lk._mode_changed(RTL, HOLD)
    assert lk.events()[-1].text == "vehicle back in HOLD: guidance resumes"


# -- the whole path ------------------------------------------------------------------------------
def _start_px4(port: int, speedup: float, hours: float, tmp_path: Path) -> subprocess.Popen:
    """Our SITL answering as PX4, serving TCP on ``port``."""
    import socket

    log = open(tmp_path / "vehicle.log", "w")
    proc = subprocess.Popen(
        [str(BIN / "sitl-aircraft"), "--protocol", "px4", "--gcs", f"tcpin:127.0.0.1:{port}"]
        + ["--speedup", str(speedup), "--hours", str(hours), "--log-level", "WARNING"],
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


class Px4Operator(Operator):
    """The operator's pymavlink, switching PX4 modes (SET_MODE with PX4's custom_mode)."""

    def px4_guidance_acks(self, after: float = -math.inf, before: float = math.inf) -> list[tuple[float, int, int]]:
        with self._lock:
            return [a for a in self.acks if a[1] in PX4_GUIDANCE and after < a[0] < before]


def _fly(port: int, hours: float, tmp_path: Path, autopilot: str = "px4") -> subprocess.Popen:
    return subprocess.Popen(
        [str(BIN / "gcs-planner"), "fly", "--connect", f"tcp:127.0.0.1:{port}", "--autopilot", autopilot]
        + ["--planner", "nmpc", "--hours", str(hours), "--out", str(tmp_path), "--json", "--quiet"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        cwd=ROOT,
    )


class _Client:
    """A pymavlink-like client of the PX4 SITL: commands sent, their acks and texts read back."""

    def __init__(self, port: int) -> None:
        from sitl_aircraft.tcp_link import TcpLink

        self.link = TcpLink(f"tcp:127.0.0.1:{port}", source_system=255, source_component=190, dialect=apm)
        self.msgs: list[Any] = []

    def until(self, pred: Any, timeout: float = 10.0) -> Any:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            for r in self.link.recv(timeout=0.05):
                self.msgs.append(r.msg)
                if pred(r.msg):
                    return r.msg
        raise AssertionError("no such message from the vehicle")

    def command_int(self, cmd: int, *p: float, x: int = 0, y: int = 0, z: float = 0.0) -> int:
        p4 = list(p) + [0.0] * (4 - len(p))
        self.link.send(apm.MAVLink_command_int_message(1, 1, apm.MAV_FRAME_GLOBAL, cmd, 0, 0, *p4, x, y, z))
        return self.until(lambda m: m.get_type() == "COMMAND_ACK" and m.command == cmd).result

    def mode(self) -> int:
        return self.until(lambda m: m.get_type() == "HEARTBEAT" and m.type != apm.MAV_TYPE_GCS).custom_mode

    def target(self) -> Any:
        return self.until(lambda m: m.get_type() == "POSITION_TARGET_GLOBAL_INT")


@pytest.mark.slow
def test_sitl_answers_as_px4s_commander_and_navigator(tmp_path: Path) -> None:
    """`sitl-aircraft --protocol px4` (the table in docs/gcs_compat.md, "PX4"): HEARTBEAT PX4
    with Hold; PX4 parameter names; DO_REPOSITION UNSUPPORTED without the flag (flown in Hold on
    NAV_LOITER_RAD's circle), ACCEPTED with it (entering Hold), not flown outside Hold, dropped
    with PX4's text outside the geofence; DO_CHANGE_SPEED always ACCEPTED; modes it does not
    fly TEMPORARILY_REJECTED; WIND_COV, not WIND."""
    from sitl_aircraft.geodesy import ne_to_latlon

    port = free_tcp_port()
    veh = _start_px4(port, 5.0, 1.0, tmp_path)
    c = _Client(port)
    try:
        hb = c.until(lambda m: m.get_type() == "HEARTBEAT" and m.type != apm.MAV_TYPE_GCS and m.custom_mode == HOLD)
        assert hb.autopilot == apm.MAV_AUTOPILOT_PX4 and hb.type == apm.MAV_TYPE_FIXED_WING
        values = {}
        for name in ("BAT1_CAPACITY", "GF_MAX_HOR_DIST", "GF_MAX_VER_DIST", "FW_AIRSPD_MIN", "NAV_LOITER_RAD"):
            c.link.send(apm.MAVLink_param_request_read_message(1, 1, name.encode(), -1))
            m = c.until(lambda m, n=name: m.get_type() == "PARAM_VALUE" and m.param_id == n)
            values[name] = m.param_value
        assert values["GF_MAX_HOR_DIST"] == 3300.0 and values["NAV_LOITER_RAD"] == 3000.0
        assert values["BAT1_CAPACITY"] > 0 and values["FW_AIRSPD_MIN"] > 0
        lat, lon = (int(round(float(v) * 1e7)) for v in ne_to_latlon(*SITE_LL, 150.0, 0.0))
        # in Hold, param2 0: UNSUPPORTED (PX4's commander), yet flown, on NAV_LOITER_RAD's circle (param3 ignored)
        nan = float("nan")
        res = c.command_int(apm.MAV_CMD_DO_REPOSITION, -1.0, 0.0, 500.0, nan, x=lat, y=lon, z=19200.0)
        assert res == apm.MAV_RESULT_UNSUPPORTED
        tg = c.target()
        assert tg.lat_int == lat and tg.alt == pytest.approx(19200.0)
        assert c.command_int(apm.MAV_CMD_DO_CHANGE_SPEED, 0.0, 32.0, -1.0) == apm.MAV_RESULT_ACCEPTED
        # outside the geofence: the ack as before, not flown, PX4's text
        far_lat, far_lon = (int(round(float(v) * 1e7)) for v in ne_to_latlon(*SITE_LL, 5000.0, 0.0))
        assert c.command_int(apm.MAV_CMD_DO_REPOSITION, -1.0, 0.0, 0.0, nan, x=far_lat, y=far_lon, z=19200.0) == 3
        fence_text = lambda m: m.get_type() == "STATUSTEXT" and "Reposition is outside geofence" in m.text  # noqa: E731
        assert any(fence_text(m) for m in c.msgs) or c.until(fence_text)  # the text goes out before the ack
        # modes: one it does not fly is TEMPORARILY_REJECTED; AUTO.RTL accepted
        flag = float(apm.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED)
        c.link.send(apm.MAVLink_command_long_message(1, 1, apm.MAV_CMD_DO_SET_MODE, 0, flag, 6.0, 0.0, 0, 0, 0, 0))
        assert c.until(lambda m: m.get_type() == "COMMAND_ACK").result == apm.MAV_RESULT_TEMPORARILY_REJECTED
        c.link.send(apm.MAVLink_command_long_message(1, 1, apm.MAV_CMD_DO_SET_MODE, 0, flag, 4.0, 5.0, 0, 0, 0, 0))
        assert c.until(lambda m: m.get_type() == "COMMAND_ACK").result == apm.MAV_RESULT_ACCEPTED
        assert c.until(lambda m: m.get_type() == "HEARTBEAT" and m.custom_mode == RTL)
        # outside Hold a reposition is not flown (back in Hold the old target is); DO_CHANGE_SPEED ACCEPTED
        assert c.command_int(apm.MAV_CMD_DO_CHANGE_SPEED, 0.0, 33.0, -1.0) == apm.MAV_RESULT_ACCEPTED
        assert c.command_int(apm.MAV_CMD_DO_REPOSITION, -1.0, 0.0, 0.0, nan, x=lat, y=lon, z=19300.0) == 3
        c.link.send(apm.MAVLink_set_mode_message(1, apm.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, HOLD))
        assert c.until(lambda m: m.get_type() == "COMMAND_ACK").result == apm.MAV_RESULT_ACCEPTED
        assert c.until(lambda m: m.get_type() == "HEARTBEAT" and m.custom_mode == HOLD)
        assert c.until(lambda m: m.get_type() == "POSITION_TARGET_GLOBAL_INT").alt == pytest.approx(19200.0)
        c.link.send(apm.MAVLink_set_mode_message(1, apm.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, RTL))
        assert c.until(lambda m: m.get_type() == "HEARTBEAT" and m.custom_mode == RTL)
        # with the CHANGE_MODE flag: Hold entered, ACCEPTED, flown
        res = c.command_int(apm.MAV_CMD_DO_REPOSITION, -1.0, 1.0, 0.0, nan, x=lat, y=lon, z=19400.0)
        assert res == apm.MAV_RESULT_ACCEPTED
        assert c.until(lambda m: m.get_type() == "HEARTBEAT" and m.custom_mode == HOLD)
        assert c.until(lambda m: m.get_type() == "POSITION_TARGET_GLOBAL_INT" and abs(m.alt - 19400.0) < 1)
        # ArduPilot's GUIDED commands are not PX4's
        assert c.command_int(43001, z=19000.0) == apm.MAV_RESULT_UNSUPPORTED
        c.until(lambda m: m.get_type() == "WIND_COV")
        assert not any(m.get_type() in ("WIND", "HALE_STATE") for m in c.msgs)
    finally:
        c.link.close()
        veh.terminate()
        veh.wait(timeout=20)


@pytest.mark.wall_clock
@pytest.mark.slow
def test_px4_flight_holds_the_station_and_stops_when_the_operator_leaves_hold(tmp_path: Path) -> None:
    """`fly --connect tcp:... --autopilot auto` (told PX4 by its HEARTBEAT) against `sitl-aircraft
    --protocol px4` at 20x for 0.2 h of vehicle time: the NMPC's horizon as repositions and speed
    changes, every one answered as PX4 answers it (DO_CHANGE_SPEED ACCEPTED; DO_REPOSITION
    UNSUPPORTED, PX4's commander's answer without the mode-change flag, flown in Hold), Hold
    until the operator switches, inside the fence.  The operator then switches to AUTO.RTL: no
    command reaches the vehicle a second later; back to Hold: guidance resumes; AUTO.MISSION:
    stopped again to the end of the run, which ends by itself (exit 0)."""
    port = free_tcp_port()
    veh = _start_px4(port, 20.0, 1.0, tmp_path)
    op = Px4Operator(port)
    try:
        gcs = _fly(port, FLIGHT_H, tmp_path, autopilot="auto")
        deadline = time.monotonic() + 90
        while not op.px4_guidance_acks() and time.monotonic() < deadline:
            time.sleep(0.1)
        assert op.px4_guidance_acks(), "the planner never commanded the vehicle"
        time.sleep(10.0)  # about 200 s of vehicle time in Hold
        modes_in_hold = [m for _, m in op.modes]
        radius_in_hold = op.radius_max
        t_rtl = op.set_mode(RTL)
        time.sleep(5.0)
        late = op.px4_guidance_acks(after=t_rtl + 1.0)
        t_hold = op.set_mode(HOLD)
        time.sleep(4.0)
        resumed = op.px4_guidance_acks(after=t_hold)
        t_mission = op.set_mode(MISSION)
        out, err = gcs.communicate(timeout=120)
        late_mission = op.px4_guidance_acks(after=t_mission + 1.0)
        assert gcs.returncode == 0 and out, err[-3000:]
        s = json.loads(out)
    finally:
        op.close()
        veh.terminate()
        veh.wait(timeout=20)
    print({k: s[k] for k in ("n_solves", "commands_sent", "commands_accepted", "max_radius_m", "wall_s", "hours")})
    assert s["autopilot"] == "px4" and s["hours"] >= FLIGHT_H - 0.01 and s["aborted"] is None
    assert [m for m in modes_in_hold if m != px4_custom_mode(4, 1)] == [HOLD]  # Hold (READY: the boot)
    assert radius_in_hold < s["fence_radius_m"] == 3300.0 and op.radius_max < 3300.0 and op.positions > 50
    acks = op.px4_guidance_acks(before=t_rtl)
    assert len(acks) >= 10
    assert all(
        res == (apm.MAV_RESULT_UNSUPPORTED if cmd == apm.MAV_CMD_DO_REPOSITION else apm.MAV_RESULT_ACCEPTED)
        for _, cmd, res in op.px4_guidance_acks()
    )
    assert s["commands_refused"] == 0 and s["commands_unacknowledged"] == 0
    assert s["commands_sent"] == s["commands_acknowledged"] + s["commands_superseded"] + s["commands_dropped"]
    assert s["commands_accepted"] == s["commands_acknowledged"]
    # every reposition the vehicle answered, as the operator saw them: the ground station's count,
    # and the late answers to the ones it had dropped (left waiting when guidance stopped)
    seen = sum(1 for a in op.px4_guidance_acks() if a[1] == 192)
    assert s["commands_accepted_unsupported"] <= seen <= s["commands_accepted_unsupported"] + s["commands_dropped"]
    assert late == [] and late_mission == [], "commands reached the vehicle after the operator left Hold"
    assert resumed and resumed[0][0] - t_hold < 2.0
    assert s["guidance_stops"] == 2 and s["guidance_resumes"] == 1
    assert [m for _, m in op.modes if m != px4_custom_mode(4, 1)] == [HOLD, RTL, HOLD, MISSION]
    assert s["states_rejected"] == 0 and s["vehicle_breaches"] == 0


#: Vehicle hours of the PX4 flight (36 s at 20x).
FLIGHT_H = 0.2

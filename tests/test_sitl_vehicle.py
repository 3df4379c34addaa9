"""The vehicle over real UDP sockets on localhost: params, commands, plans, failsafes, signing,
lockstep repeatability and a seeded fuzz flood.  The vehicle runs in a thread of the test.

Tests about wall-time behaviour (GCS heartbeat timeout, lockstep grace and hold cadence, the
STATUSTEXT rate limit) drive the vehicle's wall clock by hand (:class:`ManualClock`); no test
asserts on what arrives within a wall-time window."""

from __future__ import annotations

import collections
import math
import threading
import time
from typing import Any, Callable

import numpy as np
import pytest
from pymavlink.generator.mavcrc import x25crc

from sitl_aircraft.autopilot import MODE_GUIDED, MODE_LOITER
from sitl_aircraft.dialect import hale
from sitl_aircraft.link import Link
from sitl_aircraft.mission import dawn_utc, season
from sitl_aircraft.params import ConfigError
from sitl_aircraft.plan import PlanResult, encode_plan
from sitl_aircraft.trajectory import Trajectory
from sitl_aircraft.vehicle import (
    PARAM_SPECS,
    Clock,
    Disturbances,
    ManualClock,
    Vehicle,
    VehicleConfig,
    VehicleModel,
    vehicle_config_from_dict,
)

KEY = bytes(range(32))


@pytest.fixture(scope="module")
def model() -> VehicleModel:
    return VehicleModel(VehicleConfig())


class Harness:
    """A vehicle thread plus a ground-station link listening on a free port."""

    def __init__(
        self,
        model: VehicleModel,
        clock: Clock,
        *,
        cfg: VehicleConfig | None = None,
        vkey: bytes | None = None,
        gkey: bytes | None = None,
        hours: float = 1.0,
        wall: ManualClock | None = None,
    ) -> None:
        self.gcs = Link("udpin:127.0.0.1:0", source_system=255, source_component=190, signing_key=gkey)
        port = self.gcs.local_address[1]
        self.vlink = Link(f"udpout:127.0.0.1:{port}", source_system=1, source_component=1, signing_key=vkey)
        self.t_start = dawn_utc(season("winter"), model.params.site)
        self.clock = clock
        self.wall = wall
        self.vt = self.t_start  # vehicle time the manual wall clock has been advanced to
        self.v = Vehicle(
            cfg or model.cfg,
            self.vlink,
            start=self.t_start,
            clock=clock,
            hours=hours,
            model=model,
            record=True,
            wall_clock=wall,
        )
        self.stop = threading.Event()
        self.error: BaseException | None = None
        self.summary = None
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()
        self._queue: collections.deque = collections.deque()
        self.wait(lambda m: m.get_type() == "HEARTBEAT", 10.0)

    def _run(self) -> None:
        try:
            self.summary = self.v.run(self.stop)
        except BaseException as exc:  # noqa: BLE001 - reported by the test
            self.error = exc

    def send(self, msg: Any) -> None:
        self.gcs.send(msg)

    @property
    def mav(self) -> Any:
        return self.gcs.mav

    def wait(self, pred: Callable[[Any], bool], timeout: float = 5.0) -> Any:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if not self._queue:
                self._queue.extend(r.msg for r in self.gcs.recv(timeout=0.01, max_datagrams=5000))
            while self._queue:
                m = self._queue.popleft()
                if pred(m):
                    return m
            assert self.error is None, self.error
        raise AssertionError("timed out waiting for a message")

    def gather(self, done: Callable[[list[Any]], bool], timeout: float = 5.0) -> list[Any]:
        """Every message from now until ``done(messages so far)`` holds (``timeout``: a safety net)."""
        out: list[Any] = []
        end = time.monotonic() + timeout
        while not done(out):
            if time.monotonic() > end:
                raise AssertionError(f"timed out gathering messages: {collections.Counter(m.get_type() for m in out)}")
            if not self._queue:
                self._queue.extend(r.msg for r in self.gcs.recv(timeout=0.01, max_datagrams=5000))
            while self._queue and not done(out):
                out.append(self._queue.popleft())
            assert self.error is None, self.error
        return out

    def drain(self) -> None:
        """Read what the vehicle sent so far (keeps the socket buffers from filling)."""
        self._queue.extend(r.msg for r in self.gcs.recv(timeout=0.0, max_datagrams=5000))

    def beat(self) -> None:
        """One ground-station HEARTBEAT, handled by the vehicle when this returns (a command sent
        after it is acknowledged: frames are handled in order)."""
        self.send(self.mav.heartbeat_encode(hale.MAV_TYPE_GCS, hale.MAV_AUTOPILOT_INVALID, 0, 0, hale.MAV_STATE_ACTIVE))
        assert self.command(31000).result == hale.MAV_RESULT_UNSUPPORTED

    def fly(self, seconds: float) -> Any:
        """Paced clock on a manual wall clock: advance wall time by ``seconds`` of vehicle time and
        return the HALE_STATE of the instant reached."""
        assert self.wall is not None and self.clock.kind == "speedup"
        self.vt += seconds
        self.wall.advance(seconds / self.clock.speedup + 1e-7)
        return self.wait(lambda m: m.get_type() == "HALE_STATE" and vtime(m) >= self.vt - 1e-6)

    def sync(self) -> list[Any]:
        """Three command round trips: the vehicle has been through its idle logic at least once
        since the call (it looks at its clock between two of them); returns what came meanwhile."""
        out: list[Any] = []
        for _ in range(3):
            self.send(self.mav.command_long_encode(1, 1, 31000, 0, 0, 0, 0, 0, 0, 0, 0))
            out += self.gather(lambda ms: bool(ms) and ms[-1].get_type() == "COMMAND_ACK" and ms[-1].command == 31000)
        return out

    def command(self, cmd: int, *p: float) -> Any:
        p = tuple(p) + (0.0,) * (7 - len(p))
        self.send(self.mav.command_long_encode(1, 1, cmd, 0, *p))
        return self.wait(lambda m: m.get_type() == "COMMAND_ACK" and m.command == cmd)

    def state(self, timeout: float = 5.0) -> Any:
        return self.wait(lambda m: m.get_type() == "HALE_STATE", timeout)

    def upload(self, plan: Trajectory, drop: tuple[int, ...] = ()) -> Any:
        for i, c in enumerate(encode_plan(plan, self.mav)):
            if i not in drop:
                self.send(c)
        return self.wait(lambda m: m.get_type() == "HALE_PLAN_ACK" and m.plan_id == plan.plan_id)

    def close(self) -> None:
        self.stop.set()
        self.thread.join(10.0)
        self.gcs.close()
        self.vlink.close()
        assert not self.thread.is_alive()
        assert self.error is None, self.error


@pytest.fixture
def harness(model):
    made: list[Harness] = []

    def make(clock: Clock, **kw) -> Harness:
        h = Harness(model, clock, **kw)
        made.append(h)
        return h

    yield make
    for h in made:
        h.close()


def plan_from(model: VehicleModel, pid: int, t0: float, t_start: float, *, n: int = 112, dt: float = 8.0) -> Trajectory:
    """A plan along the LOITER circle from where the vehicle is at t0 (it starts on it)."""
    tr = model.trim0
    w = tr.V / tr.radius
    th = w * (t0 - t_start + dt * np.arange(n + 1))
    states = np.column_stack(
        [
            tr.radius * np.sin(th),
            -tr.radius * np.cos(th),
            np.full(n + 1, tr.h),
            np.full(n + 1, tr.V),
            np.zeros(n + 1),
            th,
        ]
    )
    return Trajectory(
        plan_id=pid,
        t0=t0,
        dt=dt,
        next_due=t0 + 80.0,
        states=states,
        controls=np.tile([tr.thrust, tr.alpha, tr.bank], (n, 1)),
    )


def vtime(m: Any) -> float:
    return m.time_unix_us / 1e6


# ---------------------------------------------------------------------------------------------
def test_config_rejects_unknown_keys_naming_them():
    with pytest.raises(ConfigError, match="station.radius_m"):
        vehicle_config_from_dict({"station": {"radius_m": 3}})
    with pytest.raises(ConfigError, match="unknown key extras"):  # the table is called [disturbances]
        vehicle_config_from_dict({"extras": {"gust_std": 1.0}})
    cfg = vehicle_config_from_dict({"telemetry": {"attitude": 0.5}})
    assert cfg.telemetry.attitude == 0.5


def test_disturbances_are_validated_naming_the_key():
    with pytest.raises(ConfigError, match="disturbances.gust_std"):
        Disturbances(gust_std=-1.0)
    with pytest.raises(ConfigError, match="disturbances.seed"):
        Disturbances(seed=1.5)  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match="disturbances.gusts"):
        Disturbances.from_dict({"gusts": 1.0})
    with pytest.raises(ConfigError, match="disturbances.gust_std = -1.0 is out of range"):
        vehicle_config_from_dict({"disturbances": {"gust_std": -1.0}})
    fi = Disturbances.from_dict({"wind_north": 3, "sensor_noise": True})
    assert (
        fi.wind_north == 3.0
        and isinstance(fi.wind_north, float)
        and fi.sensor_noise
        and fi == Disturbances(wind_north=3.0, sensor_noise=True)
    )


def test_heartbeat_telemetry_and_home(harness, model):
    h = harness(Clock.paced(200.0))
    hb = h.wait(lambda m: m.get_type() == "HEARTBEAT" and m.custom_mode == MODE_GUIDED)
    assert hb.type == hale.MAV_TYPE_FIXED_WING and hb.autopilot == hale.MAV_AUTOPILOT_ARDUPILOTMEGA
    assert hb.base_mode & hale.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED and hb.system_status == hale.MAV_STATE_ACTIVE
    want = {
        "HEARTBEAT",
        "SYS_STATUS",
        "BATTERY_STATUS",
        "ATTITUDE",
        "GLOBAL_POSITION_INT",
        "GPS_RAW_INT",
        "VFR_HUD",
        "SYSTEM_TIME",
        "HALE_STATE",
    }
    msgs = h.gather(lambda ms: want <= {m.get_type() for m in ms} and ms[-1].get_type() == "HALE_STATE")
    st = [m for m in msgs if m.get_type() == "HALE_STATE"][-1]
    assert st.h == pytest.approx(18288.0, abs=1.0) and math.hypot(st.x, st.y) == pytest.approx(3000.0, abs=5.0)
    assert st.E_batt > 3e7 and st.custom_mode == MODE_GUIDED
    gp = [m for m in msgs if m.get_type() == "GLOBAL_POSITION_INT"][-1]
    assert abs(gp.lat / 1e7 - model.params.site.latitude_deg) < 0.05 and gp.alt == pytest.approx(18288000, abs=2000)
    ack = h.command(hale.MAV_CMD_REQUEST_MESSAGE, hale.MAVLINK_MSG_ID_HOME_POSITION)
    assert ack.result == hale.MAV_RESULT_ACCEPTED
    home = h.wait(lambda m: m.get_type() == "HOME_POSITION")
    assert home.latitude == round(model.params.site.latitude_deg * 1e7)


def test_commands_ack_unsupported_request_message_and_interval(harness):
    h = harness(Clock.paced(100.0))
    assert h.command(31000).result == hale.MAV_RESULT_UNSUPPORTED  # MAV_CMD_USER_1
    assert (
        h.command(hale.MAV_CMD_REQUEST_MESSAGE, hale.MAVLINK_MSG_ID_AUTOPILOT_VERSION).result
        == hale.MAV_RESULT_ACCEPTED
    )
    av = h.wait(lambda m: m.get_type() == "AUTOPILOT_VERSION")
    assert av.capabilities & hale.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    assert h.command(hale.MAV_CMD_REQUEST_MESSAGE, 99999).result == hale.MAV_RESULT_DENIED
    assert h.command(hale.MAV_CMD_REQUEST_MESSAGE, float("nan")).result == hale.MAV_RESULT_DENIED
    # ATTITUDE every 5 s of vehicle time
    ack = h.command(hale.MAV_CMD_SET_MESSAGE_INTERVAL, hale.MAVLINK_MSG_ID_ATTITUDE, 5e6)
    assert ack.result == hale.MAV_RESULT_ACCEPTED  # frames after the ack are of the new schedule
    att = [
        m for m in h.gather(lambda ms: sum(m.get_type() == "ATTITUDE" for m in ms) == 4) if m.get_type() == "ATTITUDE"
    ]
    gaps = np.diff([m.time_boot_ms for m in att])
    assert set(gaps.tolist()) == {5000}
    assert h.command(hale.MAV_CMD_GET_MESSAGE_INTERVAL, hale.MAVLINK_MSG_ID_ATTITUDE).result == hale.MAV_RESULT_ACCEPTED
    assert h.wait(lambda m: m.get_type() == "MESSAGE_INTERVAL").interval_us == 5_000_000
    # off
    assert (
        h.command(hale.MAV_CMD_SET_MESSAGE_INTERVAL, hale.MAVLINK_MSG_ID_ATTITUDE, -1).result
        == hale.MAV_RESULT_ACCEPTED
    )
    t_off = vtime(h.state())
    later = h.gather(lambda ms: bool(ms) and ms[-1].get_type() == "HALE_STATE" and vtime(ms[-1]) >= t_off + 30.0)
    assert not [m for m in later if m.get_type() == "ATTITUDE"]  # 30 s of vehicle time without
    assert h.command(hale.MAV_CMD_SET_MESSAGE_INTERVAL, 424242, 1e6).result == hale.MAV_RESULT_DENIED
    # modes: DO_SET_MODE and SET_MODE
    assert (
        h.command(hale.MAV_CMD_DO_SET_MODE, hale.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, MODE_LOITER).result
        == hale.MAV_RESULT_ACCEPTED
    )
    h.wait(lambda m: m.get_type() == "HEARTBEAT" and m.custom_mode == MODE_LOITER)
    assert (
        h.command(hale.MAV_CMD_DO_SET_MODE, hale.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 3).result == hale.MAV_RESULT_DENIED
    )
    h.send(h.mav.set_mode_encode(1, hale.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, MODE_GUIDED))
    h.wait(lambda m: m.get_type() == "HEARTBEAT" and m.custom_mode == MODE_GUIDED)


def test_parameter_protocol_with_refusal(harness):
    h = harness(Clock.paced(50.0))
    h.send(h.mav.param_request_list_encode(1, 1))
    got: dict[str, Any] = {}
    while len(got) < len(PARAM_SPECS):
        m = h.wait(lambda m: m.get_type() == "PARAM_VALUE")
        got[m.param_id] = m
    assert {m.param_count for m in got.values()} == {len(PARAM_SPECS)}
    assert sorted(m.param_index for m in got.values()) == list(range(len(PARAM_SPECS)))
    assert got["STN_RADIUS"].param_value == pytest.approx(3300.0)
    h.send(h.mav.param_set_encode(1, 1, b"STN_RADIUS", 5000.0, hale.MAV_PARAM_TYPE_REAL32))
    assert h.wait(lambda m: m.get_type() == "PARAM_VALUE" and m.param_id == "STN_RADIUS").param_value == 5000.0
    for bad in (-5.0, float("nan"), float("inf"), 1e30):
        h.send(h.mav.param_set_encode(1, 1, b"STN_RADIUS", bad, hale.MAV_PARAM_TYPE_REAL32))
        assert "refused" in h.wait(lambda m: m.get_type() == "STATUSTEXT").text  # sent before the echo
        assert h.wait(lambda m: m.get_type() == "PARAM_VALUE" and m.param_id == "STN_RADIUS").param_value == 5000.0
    h.send(h.mav.param_set_encode(1, 1, b"STN_ALT_MIN", 30000.0, hale.MAV_PARAM_TYPE_REAL32))  # above STN_ALT_MAX
    assert h.wait(lambda m: m.get_type() == "PARAM_VALUE" and m.param_id == "STN_ALT_MIN").param_value == pytest.approx(
        18188.0
    )
    h.send(h.mav.param_request_read_encode(1, 1, b"FS_GCS_TMO", -1))
    assert h.wait(lambda m: m.get_type() == "PARAM_VALUE" and m.param_id == "FS_GCS_TMO").param_value == 10.0
    h.send(h.mav.param_request_read_encode(1, 1, b"", 0))
    assert h.wait(lambda m: m.get_type() == "PARAM_VALUE").param_index == 0
    assert h.v.stats.params_refused >= 5


def test_plan_ack_missing_chunks_and_rejection_on_the_wire(harness, model):
    h = harness(Clock.paced(20.0))
    now = vtime(h.state())
    p = plan_from(model, 1, now, h.t_start)
    ack = h.upload(p, drop=(4, 7))
    assert ack.result == PlanResult.MISSING_CHUNKS and ack.missing_mask == (1 << 4) | (1 << 7) and ack.chunk_count == 19
    chunks = encode_plan(p, h.mav)
    h.send(chunks[4])
    h.send(chunks[7])
    ack = h.wait(lambda m: m.get_type() == "HALE_PLAN_ACK" and m.plan_id == 1 and m.result == PlanResult.ACCEPTED)
    st = h.wait(lambda m: m.get_type() == "HALE_STATE" and m.active_plan_id == 1)
    assert st.flags & hale.HALE_STATE_FLAG_PLAN_ACTIVE
    # a bad plan: rejected with a reason and a STATUSTEXT, the vehicle keeps flying plan 1
    co = p.controls.copy()
    co[10, 2] = 1.0
    bad = Trajectory(
        plan_id=2, t0=vtime(h.state()), dt=8.0, next_due=vtime(h.state()) + 80.0, states=p.states, controls=co
    )
    assert h.upload(bad).result == PlanResult.OUT_OF_LIMITS
    h.wait(lambda m: m.get_type() == "STATUSTEXT" and "OUT_OF_LIMITS" in m.text)
    assert h.wait(lambda m: m.get_type() == "HALE_STATE").active_plan_id == 1
    old = Trajectory(plan_id=3, t0=now - 300.0, dt=8.0, next_due=now - 220.0, states=p.states, controls=p.controls)
    assert h.upload(old).result == PlanResult.START_IN_PAST


def test_failsafe_on_plan_run_out_and_back_to_guided(harness, model):
    h = harness(Clock.paced(100.0))
    now = vtime(h.state())
    assert h.upload(plan_from(model, 1, now, h.t_start, n=10)).result == PlanResult.ACCEPTED  # 80 s
    h.wait(lambda m: m.get_type() == "HALE_STATE" and m.active_plan_id == 1)
    h.wait(lambda m: m.get_type() == "STATUSTEXT" and "plan ran out" in m.text, 5.0)
    hb = h.wait(lambda m: m.get_type() == "HEARTBEAT")
    assert hb.custom_mode == MODE_LOITER and hb.system_status == hale.MAV_STATE_CRITICAL
    st = h.state()
    assert st.flags & hale.HALE_STATE_FLAG_FAILSAFE and st.custom_mode == MODE_LOITER
    now = vtime(st)
    assert h.upload(plan_from(model, 2, now, h.t_start)).result == PlanResult.ACCEPTED
    hb = h.wait(lambda m: m.get_type() == "HEARTBEAT" and m.custom_mode == MODE_GUIDED)
    assert hb.system_status == hale.MAV_STATE_ACTIVE


def test_failsafe_on_gcs_heartbeat_loss(harness, model):
    cfg = vehicle_config_from_dict({"failsafe": {"gcs_timeout": 5.0}})
    # real time: FS_GCS_TMO of vehicle time and of wall time pass together (fast pacing:
    # tests/test_qgc_connect.py)
    h = harness(Clock.paced(1.0), cfg=cfg, wall=ManualClock())
    h.beat()  # arms the failsafe
    now = vtime(h.fly(1.0))
    assert h.upload(plan_from(model, 1, now, h.t_start)).result == PlanResult.ACCEPTED
    for _ in range(20):  # 20 s of vehicle time with a heartbeat every vehicle second: still GUIDED
        h.beat()
        st = h.fly(1.0)
    assert st.custom_mode == MODE_GUIDED and st.active_plan_id == 1 and not st.flags & hale.HALE_STATE_FLAG_FAILSAFE
    assert vtime(st) == h.t_start + 21.0  # the last heartbeat came at t_start + 20
    st = h.fly(4.0)  # FS_GCS_TMO after it: not lost yet
    assert st.custom_mode == MODE_GUIDED and not st.flags & hale.HALE_STATE_FLAG_FAILSAFE
    assert not [m for m in h.sync() if m.get_type() == "STATUSTEXT"]
    st = h.fly(1.0)  # one more second: lost
    h.wait(lambda m: m.get_type() == "STATUSTEXT" and "heartbeat lost" in m.text)
    assert h.wait(lambda m: m.get_type() == "HEARTBEAT").custom_mode == MODE_LOITER
    st = h.fly(1.0)
    assert st.flags & hale.HALE_STATE_FLAG_FAILSAFE and st.custom_mode == MODE_LOITER
    h.beat()
    assert h.upload(plan_from(model, 2, vtime(st), h.t_start)).result == PlanResult.ACCEPTED
    h.wait(lambda m: m.get_type() == "HEARTBEAT" and m.custom_mode == MODE_GUIDED)  # without any wall time passing


def test_gcs_heartbeat_loss_in_lockstep_needs_the_wall_grace_too(harness, model):
    """In lockstep vehicle time races ahead of wall time: 80 s of it without a heartbeat do not
    lose the ground station; LS_GRACE wall seconds without one do."""
    cfg = vehicle_config_from_dict({"failsafe": {"gcs_timeout": 5.0}, "lockstep": {"grace": 2.0}})
    wall = ManualClock()
    h = harness(Clock.lockstep(), cfg=cfg, wall=wall)
    h.wait(lambda m: m.get_type() == "HALE_STATE" and m.flags & hale.HALE_STATE_FLAG_LOCKSTEP_HOLD)
    h.beat()
    assert h.upload(plan_from(model, 1, h.t_start, h.t_start)).result == PlanResult.ACCEPTED
    hold = h.wait(lambda m: m.get_type() == "HALE_STATE" and m.flags & hale.HALE_STATE_FLAG_LOCKSTEP_HOLD)
    assert (
        vtime(hold) == h.t_start + 80.0
        and hold.custom_mode == MODE_GUIDED
        and not hold.flags & hale.HALE_STATE_FLAG_FAILSAFE
    )
    assert not [m for m in h.sync() if m.get_type() == "STATUSTEXT"]
    wall.advance(2.01)
    h.wait(lambda m: m.get_type() == "STATUSTEXT" and "heartbeat lost" in m.text)
    assert h.wait(lambda m: m.get_type() == "HEARTBEAT").custom_mode == MODE_LOITER


def test_signing_refuses_unsigned_commands_telemetry_continues(harness):
    h = harness(Clock.paced(50.0), vkey=KEY, gkey=KEY)
    assert (
        h.command(hale.MAV_CMD_REQUEST_MESSAGE, hale.MAVLINK_MSG_ID_AUTOPILOT_VERSION).result
        == hale.MAV_RESULT_ACCEPTED
    )
    hb = h.wait(lambda m: m.get_type() == "HEARTBEAT")
    assert getattr(hb, "_signed", False)
    # an intruder without the key, and one with a wrong key, on the same port
    for key in (None, bytes(32)):
        with Link(
            f"udpout:127.0.0.1:{h.vlink.local_address[1]}", source_system=200, source_component=1, signing_key=key
        ) as bad:
            for _ in range(5):
                bad.send(bad.mav.command_long_encode(1, 1, hale.MAV_CMD_DO_SET_MODE, 0, 1, MODE_LOITER, 0, 0, 0, 0, 0))
    ls = h.vlink.stats
    end = time.monotonic() + 5.0
    while ls.rx_unsigned + ls.rx_bad_signature < 10 and time.monotonic() < end:
        h.drain()
        time.sleep(0.01)
    assert ls.rx_unsigned == 5 and ls.rx_bad_signature == 5
    # all refused; an answer would have been sent at once: gather up to two heartbeats later
    msgs = h.gather(lambda ms: sum(m.get_type() == "HEARTBEAT" for m in ms) == 2)
    assert not [m for m in msgs if m.get_type() == "COMMAND_ACK"]
    assert all(m.custom_mode == MODE_GUIDED for m in msgs if m.get_type() == "HEARTBEAT")
    sys_status = h.wait(lambda m: m.get_type() == "SYS_STATUS")
    assert sys_status.errors_count1 == 10


def test_a_bug_in_a_handler_is_logged_with_traceback_counted_and_flown_through(harness, caplog):
    h = harness(Clock.lockstep(), wall=ManualClock())
    h.wait(lambda m: m.get_type() == "HALE_STATE" and m.flags & hale.HALE_STATE_FLAG_LOCKSTEP_HOLD)

    def broken(service: Any, m: Any, src: tuple[int, int]) -> None:
        raise RuntimeError("deliberate bug")

    svc = h.v.service
    svc._handlers = {**svc._handlers, hale.MAVLINK_MSG_ID_PARAM_REQUEST_LIST: broken}
    with caplog.at_level("ERROR", logger="sitl_aircraft"):
        h.send(h.mav.param_request_list_encode(1, 1))
        assert h.command(31000).result == hale.MAV_RESULT_UNSUPPORTED  # still answering
    assert h.v.stats.handler_errors == 1
    rec = [r for r in caplog.records if "PARAM_REQUEST_LIST" in r.getMessage()]
    assert rec and rec[0].exc_info is not None and "deliberate bug" in caplog.text
    h.send(
        h.mav.command_long_encode(
            1, 1, hale.MAV_CMD_REQUEST_MESSAGE, 0, hale.MAVLINK_MSG_ID_HALE_STATE, 0, 0, 0, 0, 0, 0
        )
    )
    assert h.wait(lambda m: m.get_type() == "HALE_STATE").flags & hale.HALE_STATE_FLAG_LOCKSTEP_HOLD


def _lockstep_run(model: VehicleModel, n_plans: int) -> tuple[np.ndarray, list[bytes]]:
    h = Harness(model, Clock.lockstep(), hours=1.0)
    try:
        states = []
        t = h.t_start
        for pid in range(1, n_plans + 1):
            st = h.wait(
                lambda m: (
                    m.get_type() == "HALE_STATE" and m.flags & hale.HALE_STATE_FLAG_LOCKSTEP_HOLD and vtime(m) == t
                )
            )
            states.append(st.get_payload())
            assert h.upload(plan_from(model, pid, t, h.t_start)).result == PlanResult.ACCEPTED
            t += 80.0
        h.wait(
            lambda m: m.get_type() == "HALE_STATE" and m.flags & hale.HALE_STATE_FLAG_LOCKSTEP_HOLD and vtime(m) == t
        )
    finally:
        h.close()
    x, _ = h.v.trajectory()
    return x, states


@pytest.mark.slow  # 2 x 320 s of vehicle time
def test_lockstep_is_bit_for_bit_repeatable(model):
    x1, s1 = _lockstep_run(model, 4)
    x2, s2 = _lockstep_run(model, 4)
    assert x1.shape == (320, 10)
    assert x1.tobytes() == x2.tobytes()
    assert s1 == s2


def _fuzz_datagrams(seed: int, n: int, mav: Any) -> list[bytes]:
    rng = np.random.default_rng(seed)
    good = [
        mav.heartbeat_encode(hale.MAV_TYPE_GCS, 0, 0, 0, 0).pack(mav),
        mav.command_long_encode(1, 1, hale.MAV_CMD_REQUEST_MESSAGE, 0, 148, 0, 0, 0, 0, 0, 0).pack(mav),
    ] + [
        c.pack(mav)
        for c in encode_plan(
            Trajectory(
                plan_id=7, t0=1e9, dt=8.0, next_due=1e9 + 80, states=np.ones((13, 6)), controls=np.ones((12, 3))
            ),
            mav,
        )
    ]
    absurd = [float("nan"), float("inf"), -float("inf"), 1e38, -1e38, 0.0, -1.0, 3.0e9]
    names = [s.name.encode() for s in PARAM_SPECS] + [b"X" * 16, b"\xff\xfe"]
    classes = list(hale.mavlink_map.values())
    out: list[bytes] = []
    while len(out) < n:
        kind = rng.integers(0, 7)
        if kind == 0:  # random bytes
            out.append(rng.bytes(int(rng.integers(0, 300))))
        elif kind == 1:  # random bytes after a v2 marker
            out.append(b"\xfd" + rng.bytes(int(rng.integers(0, 280))))
        elif kind == 2:  # truncated valid frame
            g = good[int(rng.integers(len(good)))]
            out.append(g[: int(rng.integers(1, len(g)))])
        elif kind == 3:  # bit flips (bad CRC)
            g = bytearray(good[int(rng.integers(len(good)))])
            g[int(rng.integers(len(g)))] ^= 1 << int(rng.integers(8))
            out.append(bytes(g))
        elif kind == 4:  # unknown message id with a valid frame layout
            f = bytearray(good[0])
            f[7:10] = int(rng.integers(20000, 2**24)).to_bytes(3, "little")
            out.append(bytes(f))
        elif kind == 5:  # valid frames with absurd values
            pick = rng.integers(0, 4)
            if pick == 0:
                m = mav.command_long_encode(
                    int(rng.integers(0, 3)),
                    int(rng.integers(0, 3)),
                    int(rng.integers(0, 65536)),
                    0,
                    *[absurd[int(i)] for i in rng.integers(0, len(absurd), 7)],
                )
            elif pick == 1:
                m = mav.param_set_encode(
                    1,
                    1,
                    names[int(rng.integers(len(names)))],
                    absurd[int(rng.integers(len(absurd)))],
                    int(rng.integers(0, 256)),
                )
            elif pick == 2:
                m = mav.set_mode_encode(1, int(rng.integers(0, 256)), int(rng.integers(0, 2**32)))
            else:
                vals = [absurd[int(i)] for i in rng.integers(0, len(absurd), 6)]
                m = mav.hale_plan_chunk_encode(
                    1,
                    1,
                    int(rng.integers(0, 2**32)),
                    int(rng.integers(0, 70)),
                    int(rng.integers(0, 70)),
                    int(rng.integers(0, 2**63)),
                    int(rng.integers(0, 2**32)),
                    int(rng.integers(0, 2**63)),
                    int(rng.integers(0, 65536)),
                    int(rng.integers(0, 65536)),
                    int(rng.integers(0, 256)),
                    *[vals] * 9,
                )
            out.append(m.pack(mav))
        else:  # a random message type with random payload bytes and a valid CRC
            cls = classes[int(rng.integers(len(classes)))]
            payload = rng.bytes(int(rng.integers(1, 256)))
            hdr = bytes([0xFD, len(payload), 0, 0, int(rng.integers(256)), 255, 190]) + cls.id.to_bytes(3, "little")
            crc = x25crc(hdr[1:] + payload + bytes([cls.crc_extra]))
            out.append(hdr + payload + crc.crc.to_bytes(2, "little"))
    return out


@pytest.mark.slow  # ~3 s: 30000 datagrams
def test_seeded_fuzz_flood_then_heartbeat_and_valid_plan(harness, model):
    h = harness(Clock.paced(20.0))
    data = _fuzz_datagrams(20240613, 30000, h.mav)
    target = h.vlink.local_address
    tic = time.monotonic()
    for i, d in enumerate(data):
        h.gcs.send_raw(d, ("127.0.0.1", target[1]))
        if i % 500 == 499:  # flood, but not faster than the kernel buffer holds: most must reach the parser
            end = time.monotonic() + 2.0
            while h.vlink.stats.rx_datagrams < i - 1500 and time.monotonic() < end:
                h.drain()
                time.sleep(0.001)
    rate = len(data) / (time.monotonic() - tic)
    assert h.thread.is_alive() and h.error is None
    ls = h.vlink.stats
    end, seen, still = time.monotonic() + 10.0, -1, time.monotonic()
    while time.monotonic() < end and (ls.rx_datagrams != seen or time.monotonic() - still < 0.5):
        if ls.rx_datagrams != seen:  # the vehicle reads the rest of its socket buffer
            seen, still = ls.rx_datagrams, time.monotonic()
        h.drain()
        time.sleep(0.01)
    assert rate > 2000.0  # datagrams per second
    assert ls.rx_datagrams > 25000 and ls.rx_bad > 10000 and ls.rx_unknown > 2000 and ls.rx_frames > 5000
    assert h.v.stats.handler_errors == 0  # absurd values are refused by the handlers, never a bug
    # still heartbeating, still answering, still accepting a valid plan (the answers may queue
    # behind the replies to the flood's own valid requests: generous safety timeouts)
    h.wait(lambda m: m.get_type() == "HEARTBEAT", 30.0)
    for name, value in (("FS_PLAN_AGE", 30.0), ("FS_GCS_TMO", 3600.0), ("SR_HALE_STATE", 1.0)):
        h.send(h.mav.param_set_encode(1, 1, name.encode(), value, hale.MAV_PARAM_TYPE_REAL32))
        h.wait(lambda m: m.get_type() == "PARAM_VALUE" and m.param_id == name and m.param_value == value, 30.0)
    assert h.command(31000).result == hale.MAV_RESULT_UNSUPPORTED
    now = vtime(h.state())
    assert h.upload(plan_from(model, 1, now, h.t_start)).result == PlanResult.ACCEPTED


def test_lockstep_grace_runs_out_into_failsafe_then_plan_resumes(harness, model):
    cfg = vehicle_config_from_dict({"lockstep": {"grace": 0.3, "failsafe_speedup": 200.0}})
    wall = ManualClock()
    h = harness(Clock.lockstep(), cfg=cfg, wall=wall)
    st = h.wait(lambda m: m.get_type() == "HALE_STATE" and m.flags & hale.HALE_STATE_FLAG_LOCKSTEP_HOLD)
    assert vtime(st) == h.t_start
    wall.advance(0.3)
    assert not [m for m in h.sync() if m.get_type() == "STATUSTEXT"]  # the grace is not over yet
    wall.advance(0.01)
    h.wait(lambda m: m.get_type() == "STATUSTEXT" and "grace" in m.text)
    hb = h.wait(lambda m: m.get_type() == "HEARTBEAT" and m.custom_mode == MODE_LOITER)
    assert hb.system_status == hale.MAV_STATE_CRITICAL
    wall.advance(0.1 + 1e-7)  # the clock runs again, paced at 200x: 20 s of vehicle time
    st = h.wait(lambda m: m.get_type() == "HALE_STATE" and vtime(m) == h.t_start + 20.0)
    assert st.flags & hale.HALE_STATE_FLAG_FAILSAFE and not st.flags & hale.HALE_STATE_FLAG_LOCKSTEP_HOLD
    t = vtime(st)
    assert h.upload(plan_from(model, 1, t, h.t_start)).result == PlanResult.ACCEPTED
    h.wait(lambda m: m.get_type() == "HEARTBEAT" and m.custom_mode == MODE_GUIDED)
    # lockstep again (no wall time passes): holds at the plan's next_due
    hold = h.wait(lambda m: m.get_type() == "HALE_STATE" and m.flags & hale.HALE_STATE_FLAG_LOCKSTEP_HOLD)
    assert vtime(hold) == t + 80.0


def test_lockstep_hold_reports_once_per_wall_second(harness):
    wall = ManualClock()
    h = harness(Clock.lockstep(), wall=wall)

    def holds(msgs: list[Any]) -> list[Any]:
        return [m for m in msgs if m.get_type() == "HALE_STATE" and m.flags & hale.HALE_STATE_FLAG_LOCKSTEP_HOLD]

    h.wait(lambda m: m.get_type() == "HALE_STATE" and m.flags & hale.HALE_STATE_FLAG_LOCKSTEP_HOLD)  # at once
    wall.advance(0.5)
    assert not holds(h.sync())
    wall.advance(0.5)
    got = h.gather(lambda ms: bool(holds(ms)))
    assert {"HEARTBEAT", "SYSTEM_TIME"} <= {m.get_type() for m in got}
    assert vtime(holds(got)[0]) == h.t_start  # the clock holds
    wall.advance(3.0)  # a late look sends once, not three times
    assert len(holds(h.sync())) == 1


def test_statustext_rate_limit_in_wall_time(harness):
    wall = ManualClock()
    h = harness(Clock.lockstep(), wall=wall)  # holds: nothing else says anything
    h.wait(lambda m: m.get_type() == "HALE_STATE" and m.flags & hale.HALE_STATE_FLAG_LOCKSTEP_HOLD)

    def refuse(n: int) -> list[Any]:
        for _ in range(n):
            h.send(h.mav.param_set_encode(1, 1, b"STN_RADIUS", -1.0, hale.MAV_PARAM_TYPE_REAL32))
        return h.gather(lambda ms: sum(m.get_type() == "PARAM_VALUE" for m in ms) == n)  # each echoed after its text

    texts = [m for m in refuse(30) if m.get_type() == "STATUSTEXT"]
    assert len(texts) == 19 and h.v.stats.statustext_dropped == 11  # a burst of 20, one was the start-up banner
    wall.advance(1.0)  # 10 more per wall second
    assert len([m for m in refuse(15) if m.get_type() == "STATUSTEXT"]) == 10


@pytest.mark.slow  # 2 x 3 min of vehicle time
def test_disturbances_wind_gusts_and_noise_are_seeded(model):
    cfg = vehicle_config_from_dict(
        {"disturbances": {"wind_north": 3.0, "gust_std": 1.0, "sensor_noise": True, "seed": 7}}
    )
    runs = []
    for _ in range(2):
        with Link("udpin:127.0.0.1:0", source_system=255, source_component=190) as sink:
            with Link(f"udpout:127.0.0.1:{sink.local_address[1]}", source_system=1, source_component=1) as link:
                v = Vehicle(cfg, link, start=1482330000.0, clock=Clock.free_run(), hours=0.05, model=model, record=True)
                v.run()
                msgs = [r.msg for r in sink.recv(0.2, max_datagrams=10000) if r.msg.get_type() == "HALE_STATE"]
        runs.append((v.trajectory()[0], [m.get_payload() for m in msgs]))
    assert runs[0][0].tobytes() == runs[1][0].tobytes() and runs[0][1] == runs[1][1]
    x = runs[0][0]
    drift = x[-1, 0] - x[0, 0]  # 3 m/s northward wind shifts the circle
    assert abs(drift) > 50.0


def test_empty_battery_no_thrust_reported_keeps_gliding():
    import dataclasses

    from sitl_aircraft.params import load_params

    p = load_params("martin2018")
    p = p.replace(battery=dataclasses.replace(p.battery, initial_soc=0.0))
    m = VehicleModel(VehicleConfig(), params=p)
    night = dawn_utc(season("winter"), p.site) - 3 * 3600.0
    with Link("udpin:127.0.0.1:0", source_system=255, source_component=190) as sink:
        with Link(f"udpout:127.0.0.1:{sink.local_address[1]}", source_system=1, source_component=1) as link:
            v = Vehicle(m.cfg, link, start=night, clock=Clock.free_run(), hours=0.05, model=m, record=True)
            s = v.run()
            msgs = [r.msg for r in sink.recv(0.2, max_datagrams=10000)]
    x, aux = v.trajectory()
    assert np.all(aux[5:, 8] == 0.0) and np.all(aux[:, 5] > 0.0)  # commanded, but none produced
    assert x[-1, 2] < x[0, 2] - 50.0 and s.steps == 180  # gliding down, the simulation went on
    assert any(m.get_type() == "STATUSTEXT" and "Battery empty" in m.text for m in msgs)
    st = [m for m in msgs if m.get_type() == "HALE_STATE"][-1]
    assert st.flags & hale.HALE_STATE_FLAG_BATTERY_EMPTY and st.thrust == 0.0
    assert [m for m in msgs if m.get_type() == "HEARTBEAT"][-1].system_status == hale.MAV_STATE_EMERGENCY


def test_a_hold_reports_the_measurement_not_the_truth(harness, model):
    """With sensor noise, the held instant's HALE_STATE repeats the noisy measurement sent when
    the vehicle got there: the truth never reaches the ground station."""
    cfg = vehicle_config_from_dict({"disturbances": {"sensor_noise": True, "noise_position": 50.0, "seed": 3}})
    h = harness(Clock.lockstep(), cfg=cfg, wall=ManualClock())
    now = vtime(h.wait(lambda m: m.get_type() == "HALE_STATE" and m.flags & hale.HALE_STATE_FLAG_LOCKSTEP_HOLD))
    assert h.upload(plan_from(model, 1, now, h.t_start, n=112)).result == PlanResult.ACCEPTED  # due 80 s later
    flown = h.gather(
        lambda ms: any(
            m.get_type() == "HALE_STATE" and m.flags & hale.HALE_STATE_FLAG_LOCKSTEP_HOLD and vtime(m) == now + 80.0
            for m in ms
        )
    )
    at_hold = [m for m in flown if m.get_type() == "HALE_STATE" and vtime(m) == now + 80.0]
    assert len(at_hold) == 2  # the last flown step, then the hold's report of the same instant
    assert (at_hold[0].x, at_hold[0].y) == (at_hold[1].x, at_hold[1].y)
    truth = h.v.trajectory()[0][-1]  # the augmented state at the hold
    assert abs(at_hold[1].x - truth[0]) + abs(at_hold[1].y - truth[1]) > 1.0  # noise of 50 m (1 sigma)

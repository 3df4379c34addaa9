"""Acknowledgements are advisory.  A lost or forged HALE_PLAN_ACK never ends a run:
the ground station believes the vehicle's telemetry (HALE_STATE active_plan_id) over a missing
or contradicting ack, ignores and counts acks for plans not in flight, and re-plans with a start
still ahead of the vehicle when a plan is not known to fly (no socket vehicle beyond a fake)."""

from __future__ import annotations

import numpy as np
import pytest

from gcs_planner.link import LinkTimeout, PlanUplinkError, VehicleLink
from sitl_aircraft.dialect import hale
from sitl_aircraft.link import Link
from sitl_aircraft.plan import PlanResult
from sitl_aircraft.trajectory import Trajectory

T_US = 1482329712_000000


def _state(mav, k: int, active: int = 0):
    """The k-th state of a steady vehicle 1 s apart (boot time keeps pace), flying ``active``."""
    return mav.hale_state_encode(
        T_US + k * 1_000_000,
        1000 + 1000 * k,
        0.0,
        -3000.0,
        18288.0,
        32.6,
        0.0,
        0.0,
        3e7,
        0,
        2863,
        -2863,
        0,
        0.5,
        74,
        0.068,
        0.036,
        74,
        0.068,
        0.036,
        15,
        active,
        0,
        0,
        0,
    )


def _plan(pid: int, t0: float) -> Trajectory:
    states = np.tile([0.0, -3000.0, 18288.0, 32.6, 0.0, 0.0], (113, 1))
    return Trajectory(
        plan_id=pid, t0=t0, dt=8.0, next_due=t0 + 80.0, states=states, controls=np.tile([74.4, 0.068, 0.036], (112, 1))
    )


@pytest.fixture
def pair():
    port = free_udp_port()
    link = VehicleLink(f"udpin:127.0.0.1:{port}")
    veh = Link(f"udpout:127.0.0.1:{port}", source_system=1, source_component=1)
    veh.send(veh.mav.heartbeat_encode(1, 3, 0, 15, 4))
    veh.send(_state(veh.mav, 0))
    link.wait_state(timeout_s=5)
    yield link, veh
    veh.close()
    link.close()


def _chunks(veh: Link, n: int = 19) -> list:
    got: list = []
    for _ in range(50):
        got += [r.msg for r in veh.recv(0.1) if r.msg.get_type() == "HALE_PLAN_CHUNK"]
        if len(got) >= n:
            break
    return got


def _ack(veh: Link, pid: int, result: int):
    veh.send(veh.mav.hale_plan_ack_encode(255, 190, pid, result, 19, 0, 0))


def test_a_lost_ack_is_overruled_by_the_vehicles_telemetry(pair):
    link, veh = pair
    up = link.start_plan(_plan(77, T_US * 1e-6 + 1.0))
    assert len(_chunks(veh)) == 19
    veh.send(_state(veh.mav, 1, active=77))  # no ack ever: the vehicle reports flying plan 77
    rep = link.finish_plan(up, ack_timeout_s=0.3, max_rounds=3)
    assert rep.plan_id == 77 and link.acks_overruled == 1
    assert any(e.kind == "ack-overruled" for e in link.events())


def test_a_forged_refusal_is_overruled_when_the_vehicle_flies_the_plan(pair):
    link, veh = pair
    up = link.start_plan(_plan(78, T_US * 1e-6 + 1.0))
    _chunks(veh)
    _ack(veh, 78, PlanResult.OUT_OF_LIMITS)
    veh.send(_state(veh.mav, 1, active=78))
    for _ in range(50):  # both arrive before finish_plan looks
        link.pump(0.02)
        if link.state is not None and link.state.plan_id == 78:
            break
    assert link.finish_plan(up, ack_timeout_s=0.3, max_rounds=2).plan_id == 78 and link.acks_overruled == 1


def test_acks_for_plans_not_in_flight_are_ignored_and_counted(pair):
    link, veh = pair
    rng = np.random.default_rng(11)
    up = link.start_plan(_plan(79, T_US * 1e-6 + 1.0))
    _chunks(veh)
    stray = [int(x) for x in rng.integers(1, 2**32, 40) if int(x) != 79]
    for pid in stray:  # forged or stale acks, refusals and acceptances
        _ack(veh, pid, int(rng.choice([PlanResult.ACCEPTED, PlanResult.START_IN_PAST, PlanResult.OUT_OF_LIMITS])))
    _ack(veh, 79, PlanResult.ACCEPTED)
    assert link.finish_plan(up, ack_timeout_s=1.0, max_rounds=3).plan_id == 79
    link.pump(0.2)
    with link._cv:
        link._drop_stray_acks()
    assert link.acks_ignored == len(stray) and not link._acks and link.acks_overruled == 0


def test_a_real_refusal_and_silence_are_errors_for_the_loop_to_replan(pair):
    link, veh = pair
    up = link.start_plan(_plan(80, T_US * 1e-6 + 1.0))
    _chunks(veh)
    _ack(veh, 80, PlanResult.START_IN_PAST)
    with pytest.raises(PlanUplinkError) as ei:
        link.finish_plan(up, ack_timeout_s=1.0, max_rounds=2)
    assert ei.value.reason == PlanResult.START_IN_PAST
    up = link.start_plan(_plan(81, T_US * 1e-6 + 1.0))
    with pytest.raises(LinkTimeout):
        link.finish_plan(up, ack_timeout_s=0.2, max_rounds=2)
    assert not link._in_flight


# -- the loop: re-plans start ahead of the vehicle, lost and forged acks never end a run ---------

import threading  # noqa: E402
from types import SimpleNamespace  # noqa: E402

from helpers import free_udp_port  # noqa: E402

from gcs_planner.loop import PlannerLoop  # noqa: E402
from gcs_planner.planners import BaselinePlanner  # noqa: E402
from gcs_planner.run_settings import LoopConfig  # noqa: E402


class _SendLink:
    """A link that takes every plan and says where the vehicle is."""

    def __init__(self, t: float) -> None:
        self.state = SimpleNamespace(t=t, model_state=[0.0, -3000.0, 18288.0, 32.6, 0.0, 0.0, 3e7])
        self.sent: list[Trajectory] = []
        self.modes: list[str] = []

    def event(self, *a, **k):
        pass

    def send_plan(self, plan):
        self.sent.append(plan)

    def set_mode(self, mode):
        self.modes.append(mode)


@pytest.mark.parametrize("lockstep", [True, False])
def test_a_replacement_plan_starts_ahead_of_the_vehicle_on_the_schedule(params, sun_tables, lockstep):
    sun = sun_tables["winter"]
    t0 = float(sun.t[100]) // 8 * 8
    link = _SendLink(t0 + 85.0)  # the vehicle flew on past the lost plan's start (and past next_due)
    loop = PlannerLoop(link, BaselinePlanner(params, "orbit", sun), params, sun, config=LoopConfig(lockstep=lockstep))
    loop._t_end = t0 + 3600.0
    fb = loop._fallback_uplink(t0, np.array(link.state.model_state), np.array([74.4, 0.068, 0.036]), "lost")
    assert fb is link.sent[-1] and fb.t0 >= link.state.t  # never a start the vehicle refuses as START_IN_PAST
    assert fb.next_due == t0 + 160.0 and loop._fallback_due == fb.next_due  # the next slot of the schedule
    link.state.t = t0 - 50.0  # the vehicle had not got there: the planned start stands
    fb = loop._fallback_uplink(t0, np.array(link.state.model_state), np.array([74.4, 0.068, 0.036]), "lost")
    assert fb.t0 == t0 and fb.next_due == t0 + 80.0


class _LossyLink(VehicleLink):
    """Loses the acks of the 2nd and 3rd plans and turns the 5th plan's ACCEPTED into a refusal,
    whose states (the ones that say the vehicle flies the plan) come a receive later than it."""

    def __init__(self, *a, **k) -> None:
        super().__init__(*a, **k)
        self.seen: list[int] = []
        self.held: list | None = None  # states held back after the forged refusal

    def pump(self, timeout: float = 0.0, max_frames: int = 5000) -> int:
        held, self.held = self.held, None
        for m in held or ():
            super()._handle(m)
        return super().pump(timeout, max_frames)

    def _handle(self, m):
        if m.get_msgId() == hale.MAVLINK_MSG_ID_HALE_STATE and self.held is not None:
            self.held.append(m)
            return
        if m.get_msgId() == hale.MAVLINK_MSG_ID_HALE_PLAN_ACK:
            if m.plan_id not in self.seen:
                self.seen.append(m.plan_id)
            i = self.seen.index(m.plan_id)
            if i in (1, 2):
                return
            if i == 4 and m.result == PlanResult.ACCEPTED:
                m.result = PlanResult.OUT_OF_LIMITS
                self.held = []
        super()._handle(m)


@pytest.mark.slow
def test_lost_and_forged_acks_never_end_a_lockstep_run(params, sun_tables):
    from sitl_aircraft.mission import dawn_utc, season
    from sitl_aircraft.vehicle import Clock, Vehicle, VehicleConfig, VehicleModel

    model = VehicleModel(VehicleConfig())
    port = free_udp_port()
    link = _LossyLink(f"udpin:127.0.0.1:{port}")
    vlink = Link(f"udpout:127.0.0.1:{port}", source_system=1, source_component=1)
    t_start = dawn_utc(season("winter"), model.params.site)
    veh = Vehicle(model.cfg, vlink, start=t_start, clock=Clock.lockstep(), hours=1.0, model=model)
    stop = threading.Event()
    th = threading.Thread(target=veh.run, args=(stop,), daemon=True)
    th.start()
    try:
        link.wait_heartbeat(10.0)
        link.fetch_params()
        sun = sun_tables["winter"]
        # no energy forecasts (a worker process's night forecast every 600 s, which the run's
        # end waits for): nothing here is about them
        loop = PlannerLoop(
            link, BaselinePlanner(params, "orbit", sun), params, sun, config=LoopConfig(forecast_period_s=0.0)
        )
        res = loop.run(t_start + 10 * 80.0)
    finally:
        stop.set()
        th.join(10.0)
        link.close()
        vlink.close()
    assert res.final_state is not None and res.final_state.t >= t_start + 10 * 80.0 - 1e-6
    assert link.acks_overruled == 3 and res.rejected == 0 and res.aborted is None
    assert "START_IN_PAST" not in veh.service.stats.plans_rejected
    assert loop._wait_s == pytest.approx(0.5 * link.params["LS_GRACE"])


# -- exit codes that tell the truth -------------------------------------------------------------


def test_state_history_counts_plans_flown_and_the_failsafe_share():
    from gcs_planner.link import StateHistory
    from gcs_planner.log.topics import VehicleState

    def st(t: float, mode: str, pid: int) -> VehicleState:
        return VehicleState(
            t=t,
            x=0.0,
            y=-3000.0,
            h=18288.0,
            V=32.6,
            gamma=0.0,
            psi=0.0,
            E=3e7,
            p_solar=0.0,
            p_required=2863.0,
            p_battery=-2863.0,
            p_curtailed=0.0,
            mu=0.5,
            thrust=74.0,
            alpha=0.068,
            bank=0.036,
            mode=mode,
            plan_id=pid,
            battery_empty=False,
            holding=False,
            breaches=0,
            time_boot=t,
        )

    h = StateHistory()
    for k in range(100):
        h.add(k * 1_000_000, st(float(k), "LOITER" if 50 <= k < 70 else "GUIDED", 0 if k < 10 else 1 + k // 40))
    h.add(99 * 1_000_000, st(99.0, "GUIDED", 3))  # a repeated hold state adds no time
    assert h.span_s == 99.0 and h.failsafe_s == 20.0 and h.plans_flown == 3
    assert h.failsafe_share == pytest.approx(20.0 / 99.0)


def test_exit_status_fails_runs_that_flew_no_plan_or_loitered_too_long():
    from gcs_planner.cli import FAILSAFE_SHARE_MAX, _status

    ok = {
        "interrupted": False,
        "n_unrecovered": 0,
        "hours": 1.0,
        "plans_flown": 40,
        "failsafe_share": 0.0,
        "aborted": None,
    }
    assert _status(ok) == 0
    assert _status({**ok, "plans_flown": 0}) == 1
    assert _status({**ok, "failsafe_share": FAILSAFE_SHARE_MAX}) == 0
    assert _status({**ok, "failsafe_share": FAILSAFE_SHARE_MAX + 0.01}) == 1
    assert _status({**ok, "aborted": "the vehicle took no plan"}) == 1
    assert _status({**ok, "interrupted": True}) == 130


class _LyingLink(VehicleLink):
    """Plans 3 to 12 never reach the vehicle (every chunk lost) but are 'acknowledged' (a forged
    ACCEPTED): the vehicle runs out of plans and holds while the loop waits for it."""

    def __init__(self, *a, **k) -> None:
        self.order: list[int] = []
        super().__init__(*a, chunk_filter=self._lose, **k)

    def _index(self, pid: int) -> int:
        if pid not in self.order:
            self.order.append(pid)
        return self.order.index(pid)

    def _lose(self, pid: int, k: int, rnd: int) -> bool:
        return not (2 <= self._index(pid) <= 11)

    def finish_plan(self, up, **kw):
        if 2 <= self._index(up.plan.plan_id) <= 11:
            with self._cv:
                self._in_flight.discard(up.plan.plan_id)
            from gcs_planner.link import UplinkReport

            return UplinkReport(up.plan.plan_id, len(up.chunks), 0, 1, 0.0)
        return super().finish_plan(up, **kw)


@pytest.mark.wall_clock
@pytest.mark.slow  # about 15 s: the vehicle holds for its grace
def test_a_stalled_lockstep_vehicle_is_replanned_from_its_time(params, sun_tables):
    from sitl_aircraft.mission import dawn_utc, season
    from sitl_aircraft.vehicle import Clock, Vehicle, VehicleModel, vehicle_config_from_dict

    cfg = vehicle_config_from_dict({"lockstep": {"grace": 3.0, "failsafe_speedup": 200.0}})
    model = VehicleModel(cfg)
    port = free_udp_port()
    link = _LyingLink(f"udpin:127.0.0.1:{port}")
    vlink = Link(f"udpout:127.0.0.1:{port}", source_system=1, source_component=1)
    t_start = dawn_utc(season("winter"), model.params.site)
    veh = Vehicle(cfg, vlink, start=t_start, clock=Clock.lockstep(), hours=2.0, model=model)
    stop = threading.Event()
    th = threading.Thread(target=veh.run, args=(stop,), daemon=True)
    th.start()
    t_end = t_start + 25 * 80.0
    try:
        link.wait_heartbeat(10.0)
        link.fetch_params()
        sun = sun_tables["winter"]
        loop = PlannerLoop(  # no energy forecasts: nothing here is about them
            link, BaselinePlanner(params, "orbit", sun), params, sun, config=LoopConfig(forecast_period_s=0.0)
        )
        res = loop.run(t_end)
    finally:
        stop.set()
        th.join(10.0)
        link.close()
        vlink.close()
    assert loop._wait_s == pytest.approx(1.5)  # half the vehicle's LS_GRACE
    assert res.stalls >= 1 and res.aborted is None
    assert any(e.kind == "resync" and "short of" in e.text for e in link.events())
    assert res.final_state is not None and res.final_state.t >= t_end - 1e-6
    assert res.final_state.plan_id == link.order[-1]  # flying the loop's plans again

"""Issue 11: acknowledgements are advisory.  A lost or forged HALE_PLAN_ACK never ends a run:
the ground station believes the vehicle's telemetry (HALE_STATE active_plan_id) over a missing
or contradicting ack, ignores and counts acks for plans not in flight, and re-plans with a start
still ahead of the vehicle when a plan is not known to fly (no socket vehicle beyond a fake)."""

from __future__ import annotations

import numpy as np
import pytest

from gcs_planner.link import LinkTimeout, PlanUplinkError, VehicleLink
from gcs_planner.rehearse import free_udp_port
from sitl_aircraft.dialect import hale
from sitl_aircraft.link import Link
from sitl_aircraft.plan import PlanResult
from sitl_aircraft.trajectory import Trajectory

T_US = 1482329712_000000


def _state(mav, k: int, active: int = 0):
    """The k-th state of a steady vehicle 1 s apart (boot time keeps pace), flying ``active``."""
    return mav.hale_state_encode(T_US + k * 1_000_000, 1000 + 1000 * k, 0.0, -3000.0, 18288.0, 32.6, 0.0, 0.0, 3e7, 0, 2863, -2863, 0,
                                 0.5, 74, 0.068, 0.036, 74, 0.068, 0.036, 15, active, 0, 0, 0)


def _plan(pid: int, t0: float) -> Trajectory:
    states = np.tile([0.0, -3000.0, 18288.0, 32.6, 0.0, 0.0], (113, 1))
    return Trajectory(plan_id=pid, t0=t0, dt=8.0, next_due=t0 + 80.0, states=states, controls=np.tile([74.4, 0.068, 0.036], (112, 1)))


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

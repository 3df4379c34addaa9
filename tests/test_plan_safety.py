"""Tight plan validation on the vehicle (envelope plus margins, t0 no further ahead
than one horizon, bounded heading, plan ids modulo 2^32), seeded random bad plans, and on the
wire: the vehicle's refusal with its reason code and STATUSTEXT, the id wrap-around."""

from __future__ import annotations

import numpy as np
import pytest
from test_sitl_plan import MAV, T0, P, orbit_plan
from test_sitl_vehicle import harness, model, plan_from, vtime  # noqa: F401  (fixtures)

from sitl_aircraft.plan import (
    PLAN_MARGINS,
    PLAN_PSI_MAX,
    PLAN_V_RANGE,
    PlanAssembler,
    PlanRejected,
    PlanResult,
    encode_plan,
    next_plan_id,
    plan_id_newer,
    validate_plan,
)
from sitl_aircraft.vehicle import Clock

LIM = P.limits


def _reason(plan, now=T0, **kw) -> int | None:
    try:
        validate_plan(plan, P, now, max_age_s=30.0, **kw)
    except PlanRejected as rej:
        return rej.reason
    return None


def _with_state(plan, col: int, value: float, node: int = 7):
    st = plan.states.copy()
    st[node, col] = value
    return plan.replace(states=st)


@pytest.mark.parametrize(
    "col,value",
    [
        (2, 39000.0),  # h 39 km
        (2, LIM.h_max + PLAN_MARGINS["h"] + 10.0),
        (2, LIM.h_min - PLAN_MARGINS["h"] - 10.0),
        (3, PLAN_V_RANGE[1] + 1.0),
        (3, PLAN_V_RANGE[0] - 1.0),
        (4, 1.5),  # gamma 1.5 rad
        (4, -(LIM.gamma_max + PLAN_MARGINS["gamma"] + 1e-3)),
        (0, 900e3),  # x 900 km
        (1, -(LIM.station_radius_hard + PLAN_MARGINS["radius"] + 10.0)),
        (5, 1e30),  # psi 1e30
        (5, -PLAN_PSI_MAX - 1.0),
    ],
)
def test_states_outside_the_envelope_plus_margin_are_refused(col, value):
    assert _reason(_with_state(orbit_plan(), col, value)) == PlanResult.OUT_OF_LIMITS


def test_states_inside_the_margins_are_accepted():
    good = orbit_plan()
    assert _reason(_with_state(good, 2, LIM.h_max + PLAN_MARGINS["h"] - 10.0)) is None
    assert _reason(_with_state(good, 2, LIM.h_min - PLAN_MARGINS["h"] + 10.0)) is None
    assert _reason(_with_state(good, 4, LIM.gamma_max + PLAN_MARGINS["gamma"] - 1e-3)) is None
    assert _reason(_with_state(good, 1, -(LIM.station_radius_hard + PLAN_MARGINS["radius"] - 10.0), node=0)) is None
    # the radius is the vehicle's STN_RADIUS when given (a rehearsal's --radius 5000 fences at 5300 m)
    far = _with_state(good, 1, -6000.0, node=0)
    assert _reason(far) == PlanResult.OUT_OF_LIMITS
    assert _reason(far, station_radius=5300.0) is None
    assert _reason(_with_state(good, 1, -7000.0, node=0), station_radius=5300.0) == PlanResult.OUT_OF_LIMITS


def test_t0_no_further_ahead_than_one_horizon():
    good = orbit_plan()  # 896 s horizon
    assert _reason(good, now=T0 - 800.0) is None
    assert _reason(good, now=T0 - 900.0) == PlanResult.BAD_TIMING
    assert _reason(good, now=T0 - 365 * 86400.0) == PlanResult.BAD_TIMING  # a year ahead


def test_seeded_random_bad_plans_are_all_refused_with_a_reason():
    rng = np.random.default_rng(11)
    good = orbit_plan()
    bounds = {  # column: (lowest, highest) value that is still accepted
        0: (-(LIM.station_radius_hard + PLAN_MARGINS["radius"]), LIM.station_radius_hard + PLAN_MARGINS["radius"]),
        2: (LIM.h_min - PLAN_MARGINS["h"], LIM.h_max + PLAN_MARGINS["h"]),
        3: PLAN_V_RANGE,
        4: (-(LIM.gamma_max + PLAN_MARGINS["gamma"]), LIM.gamma_max + PLAN_MARGINS["gamma"]),
        5: (-PLAN_PSI_MAX, PLAN_PSI_MAX),
    }
    cbounds = {0: (LIM.thrust_min, LIM.thrust_max), 1: (LIM.alpha_min, LIM.alpha_max), 2: (-LIM.bank_max, LIM.bank_max)}
    for _ in range(300):
        kind = rng.integers(4)
        if kind == 0:  # a state outside its range
            col = int(rng.choice(list(bounds)))
            lo, hi = bounds[col]
            span = hi - lo
            v = (
                hi + span * 10.0 ** rng.uniform(-3, 30)
                if rng.random() < 0.5
                else lo - span * 10.0 ** rng.uniform(-3, 30)
            )
            plan, want = _with_state(good, col, v, int(rng.integers(good.states.shape[0]))), PlanResult.OUT_OF_LIMITS
        elif kind == 1:  # a control outside the envelope
            col = int(rng.integers(3))
            lo, hi = cbounds[col]
            v = hi + 10.0 ** rng.uniform(-2, 30) if rng.random() < 0.5 else lo - 10.0 ** rng.uniform(-2, 30)
            co = good.controls.copy()
            co[int(rng.integers(co.shape[0])), col] = v
            plan, want = good.replace(controls=co), PlanResult.OUT_OF_LIMITS
        elif kind == 2:  # a non-finite value
            st = good.states.copy()
            st[int(rng.integers(st.shape[0])), int(rng.integers(6))] = rng.choice([np.nan, np.inf, -np.inf])
            plan, want = good.replace(states=st), PlanResult.NAN_OR_INF
        else:  # a start far ahead
            t0 = T0 + 1e3 * 10.0 ** rng.uniform(0, 6)
            plan, want = good.replace(t0=t0, next_due=t0 + 80.0), PlanResult.BAD_TIMING
        assert _reason(plan) == want, (kind, plan.t0)


def test_plan_ids_compare_modulo_2_32():
    assert plan_id_newer(1, 4294967295) and plan_id_newer(5, 4294967290)
    assert not plan_id_newer(4294967295, 1) and not plan_id_newer(7, 7)
    assert plan_id_newer(2**31 - 1 + 10, 10) and not plan_id_newer(2**31 + 10, 10)
    assert next_plan_id(4294967295) == 1 and next_plan_id(7) == 8  # 0 stays reserved


def test_assembler_accepts_ids_across_the_wrap():
    asm = PlanAssembler()
    for pid in (4294967294, 4294967295, 1, 2, 3):
        p = orbit_plan(pid)
        out = None
        for c in encode_plan(p, MAV):
            out = asm.add(c, T0)
        assert out is not None and out.plan_id == pid
        asm.accepted(pid)
    assert asm.newest_id == 3
    with pytest.raises(PlanRejected) as ei:  # an id just before the wrap is old now
        asm.add(encode_plan(orbit_plan(4294967290), MAV)[0], T0)
    assert ei.value.reason == PlanResult.UNKNOWN_PLAN


def test_vehicle_refuses_with_reason_and_statustext_and_wraps_ids(harness, model):
    h = harness(Clock.paced(20.0))
    now = vtime(h.state())
    p = plan_from(model, 4294967295, now, h.t_start)
    assert h.upload(p).result == PlanResult.ACCEPTED
    st = p.states.copy()
    st[3, 2] = 39000.0
    bad = p.replace(plan_id=1, states=st)
    assert h.upload(bad).result == PlanResult.OUT_OF_LIMITS
    h.wait(lambda m: m.get_type() == "STATUSTEXT" and "OUT_OF_LIMITS" in m.text and "h[3]" in m.text)
    ahead = plan_from(model, 2, now + 365 * 86400.0, h.t_start)
    assert h.upload(ahead).result == PlanResult.BAD_TIMING
    h.wait(lambda m: m.get_type() == "STATUSTEXT" and "BAD_TIMING" in m.text)
    now = vtime(h.state())
    assert h.upload(plan_from(model, 3, now, h.t_start)).result == PlanResult.ACCEPTED  # after 4294967295
    h.wait(lambda m: m.get_type() == "HALE_STATE" and m.active_plan_id == 3)

"""Plans (trajectories): the object, wire encoding, reassembly and every rejection reason (no sockets, fast)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sitl_aircraft.autopilot import MODE_GUIDED, Autopilot
from sitl_aircraft.dialect import hale
from sitl_aircraft.params import load_params
from sitl_aircraft.plan import (
    PlanAssembler,
    PlanRejected,
    PlanResult,
    encode_plan,
    validate_plan,
)
from sitl_aircraft.trajectory import Trajectory

P = load_params("martin2018")
T0 = 1482330000.0
MAV = hale.MAVLink(None, 255, 190)


def orbit_plan(
    pid: int = 1, t0: float = T0, n: int = 112, dt: float = 8.0, *, phase: float = 0.0, R: float = 3000.0
) -> Trajectory:
    """A plan along the clockwise station circle (west point heading north at phase 0)."""
    V, h = 32.59, 18288.0
    w = V / R
    tau = dt * np.arange(n + 1) + phase
    th = w * tau
    states = np.column_stack(
        [R * np.sin(th), -R * np.cos(th), np.full(n + 1, h), np.full(n + 1, V), np.zeros(n + 1), th]
    )
    controls = np.tile([75.0, 0.07, 0.03], (n, 1))
    return Trajectory(plan_id=pid, t0=t0, dt=dt, next_due=t0 + 80.0, states=states, controls=controls)


def roundtrip(plan: Trajectory, order=None) -> Trajectory:
    chunks = encode_plan(plan, MAV)
    # through real frames: pack and parse
    rx = hale.MAVLink(None, 1, 1)
    msgs = [rx.parse_buffer(c.pack(MAV))[0] for c in chunks]
    asm = PlanAssembler()
    out = None
    for i in order if order is not None else range(len(msgs)):
        try:
            out = asm.add(msgs[i], plan.t0)
        except PlanRejected as rej:  # out of order: the last chunk came early
            assert rej.reason == PlanResult.MISSING_CHUNKS
    assert out is not None
    return out


def test_plan_api_reference_and_tail():
    p = orbit_plan()
    assert p.t_end == T0 + 112 * 8.0
    assert p.covers(T0) and not p.covers(p.t_end)
    r = p.reference(T0 + 4.0)  # halfway between nodes 0 and 1: states interpolated, controls held
    assert r.x == pytest.approx(0.5 * (p.states[0, 0] + p.states[1, 0]))
    assert r.thrust == 75.0 and r.alpha == 0.07
    # heading interpolates along the short arc across the wrap
    q = Trajectory(
        plan_id=2,
        t0=T0,
        dt=8.0,
        next_due=T0 + 8.0,
        states=np.array([[0, 0, 18288, 30, 0, 2 * math.pi - 0.1], [0, 0, 18288, 30, 0, 0.1]]),
        controls=[[75, 0.07, 0]],
    )
    assert math.cos(q.reference(T0 + 4.0).psi) == pytest.approx(1.0)
    tl = p.tail(T0 + 83.0)
    assert tl.t0 == T0 + 80.0 and tl.n_intervals == 102 and tl.t_end == p.t_end
    assert np.array_equal(tl.states[0], p.states[10], equal_nan=True)
    with pytest.raises(ValueError):
        p.tail(p.t_end)
    with pytest.raises(ValueError):
        Trajectory(plan_id=1, t0=T0, dt=8.0, next_due=T0 + 8, states=np.zeros((3, 6)), controls=np.zeros((3, 3)))


def test_encode_assemble_roundtrip_any_order():
    p = orbit_plan()
    chunks = encode_plan(p, MAV)
    assert len(chunks) == 19  # 113 nodes in chunks of 6
    assert all(len(c.pack(MAV)) <= 255 + 12 for c in chunks)
    rng = np.random.default_rng(3)
    q = roundtrip(p, order=rng.permutation(len(chunks)))
    assert q.plan_id == p.plan_id and q.t0 == p.t0 and q.dt == p.dt and q.next_due == p.next_due
    assert q.states.shape == p.states.shape and q.controls.shape == p.controls.shape
    np.testing.assert_allclose(q.states, p.states.astype(np.float32), rtol=0, atol=0)
    np.testing.assert_allclose(q.controls, p.controls.astype(np.float32), rtol=0, atol=0)
    # what the ground station records as uplinked is exactly what the vehicle decodes
    w = p.replace(states=np.hstack([p.states[:, :6], np.full((p.n_intervals + 1, 1), 30e6)])).on_wire()
    np.testing.assert_array_equal(q.states[:, :6], w.states[:, :6])
    np.testing.assert_array_equal(q.controls[:, :3], w.controls[:, :3])
    assert (q.t0, q.dt, q.next_due) == (w.t0, w.dt, w.next_due) and np.all(w.states[:, 6] == 30e6)


def test_lost_chunk_reports_missing_and_resend_completes():
    p = orbit_plan(7)
    chunks = encode_plan(p, MAV)
    asm = PlanAssembler()
    for i, c in enumerate(chunks):
        if i in (3, 11):
            continue
        if i == len(chunks) - 1:
            with pytest.raises(PlanRejected) as ei:
                asm.add(c, T0)
            rej = ei.value
            assert rej.reason == PlanResult.MISSING_CHUNKS and rej.missing == (3, 11)
            assert rej.missing_mask == (1 << 3) | (1 << 11) and rej.chunk_count == 19
        else:
            assert asm.add(c, T0) is None
    assert asm.missing(7) == [3, 11]
    assert asm.add(chunks[3], T0) is None
    done = asm.add(chunks[11], T0)
    assert done is not None and np.allclose(done.states, p.states, atol=1e-3, equal_nan=True)
    # an identical resend of an accepted plan answers with the plan again (re-ack)
    assert asm.add(chunks[5], T0) is done


def test_lost_resend_is_reported_again_at_the_highest_missing():
    chunks = encode_plan(orbit_plan(8), MAV)
    asm = PlanAssembler()
    for i, c in enumerate(chunks[:-1]):
        if i not in (2, 5, 9):
            asm.add(c, T0)
    with pytest.raises(PlanRejected):
        asm.add(chunks[-1], T0)
    asm.add(chunks[2], T0)  # 5 lost again
    with pytest.raises(PlanRejected) as ei:
        asm.add(chunks[9], T0)
    assert ei.value.missing == (5,)


def _bad(plan: Trajectory, now: float = T0, **kw) -> int:
    with pytest.raises(PlanRejected) as ei:
        validate_plan(plan, P, now, max_age_s=30.0, **kw)
    return ei.value.reason


def test_every_validation_reason():
    good = orbit_plan()
    validate_plan(good, P, T0 + 10.0, max_age_s=30.0)
    st = good.states.copy()
    st[5, 2] = np.nan
    assert _bad(good.replace(states=st)) == PlanResult.NAN_OR_INF
    co = good.controls.copy()
    co[3, 0] = np.inf
    assert _bad(good.replace(controls=co)) == PlanResult.NAN_OR_INF
    co = good.controls.copy()
    co[4, 2] = math.radians(20.0)  # bank limit 5 deg
    assert _bad(good.replace(controls=co)) == PlanResult.OUT_OF_LIMITS
    co = good.controls.copy()
    co[0, 0] = 1e4
    assert _bad(good.replace(controls=co)) == PlanResult.OUT_OF_LIMITS
    st = good.states.copy()
    st[2, 3] = -3.0
    assert _bad(good.replace(states=st)) == PlanResult.OUT_OF_LIMITS
    assert _bad(good, now=T0 + 31.0) == PlanResult.START_IN_PAST
    assert _bad(good, now=good.t_end + 1.0) == PlanResult.START_IN_PAST
    assert _bad(good.replace(plan_id=0)) == PlanResult.UNKNOWN_PLAN
    assert _bad(good.replace(next_due=good.t0)) == PlanResult.BAD_TIMING
    assert _bad(good.replace(next_due=good.t_end + 10)) == PlanResult.BAD_TIMING
    assert _bad(orbit_plan(n=500)) == PlanResult.TOO_LONG
    assert _bad(good, max_duration_s=600.0) == PlanResult.TOO_LONG


def test_float32_rounding_at_the_limits_is_accepted():
    lim = P.limits
    co = np.tile([lim.thrust_min, lim.alpha_max, -lim.bank_max], (112, 1))
    p = orbit_plan().replace(controls=co)
    validate_plan(roundtrip(p), P, T0, max_age_s=30.0)


def test_assembler_rejections():
    p = orbit_plan(5)
    chunks = encode_plan(p, MAV)
    asm = PlanAssembler()
    asm.add(chunks[0], T0)
    # same index, different content
    other = encode_plan(orbit_plan(5, phase=10.0), MAV)
    with pytest.raises(PlanRejected) as ei:
        asm.add(other[0], T0)
    assert ei.value.reason == PlanResult.DUPLICATE_OR_INCONSISTENT
    # header disagreeing with the first chunk
    asm.add(chunks[0], T0)
    shifted = encode_plan(p.replace(t0=T0 + 1.0, next_due=T0 + 81.0), MAV)
    with pytest.raises(PlanRejected) as ei:
        asm.add(shifted[1], T0)
    assert ei.value.reason == PlanResult.DUPLICATE_OR_INCONSISTENT
    # chunk not tiling the plan
    bad = encode_plan(p, MAV)[2]
    bad.first_node = 5
    with pytest.raises(PlanRejected) as ei:
        asm.add(bad, T0)
    assert ei.value.reason == PlanResult.DUPLICATE_OR_INCONSISTENT
    # too many chunks
    big = encode_plan(p, MAV)[0]
    big.chunk_count, big.node_total = 100, 600
    with pytest.raises(PlanRejected) as ei:
        asm.add(big, T0)
    assert ei.value.reason == PlanResult.TOO_LONG
    # id 0 and ids older than the last accepted plan
    zero = encode_plan(p, MAV)[0]
    zero.plan_id = 0
    with pytest.raises(PlanRejected) as ei:
        asm.add(zero, T0)
    assert ei.value.reason == PlanResult.UNKNOWN_PLAN
    asm.accepted(9)
    with pytest.raises(PlanRejected) as ei:
        asm.add(chunks[1], T0)
    assert ei.value.reason == PlanResult.UNKNOWN_PLAN
    # a changed chunk of a plan already completed
    asm2 = PlanAssembler()
    for c in chunks:
        asm2.add(c, T0)
    with pytest.raises(PlanRejected) as ei:
        asm2.add(other[3], T0)
    assert ei.value.reason == PlanResult.DUPLICATE_OR_INCONSISTENT
    assert PlanResult.name(PlanResult.MISSING_CHUNKS) == "MISSING_CHUNKS"


def test_atomic_replacement_at_t0():
    from sitl_aircraft.trim import TrimSolver

    ap = Autopilot(P, TrimSolver(P), 3000.0)
    a = orbit_plan(1)
    b = orbit_plan(2, t0=T0 + 40.0, phase=100.0)
    ap.accept(a, T0)
    ap.accept(b, T0 + 5.0)
    assert ap.mode == MODE_GUIDED
    seg = ap.segment(T0 + 30.0, 20, 1.0, 600.0)
    assert seg.kind == "track" and seg.n == 20
    ts = T0 + 30.0 + np.arange(20)
    np.testing.assert_array_equal(seg.refs[:, :10], a.references(ts[:10]))
    np.testing.assert_array_equal(seg.refs[:, 10:], b.references(ts[10:]))
    # a later plan starting earlier supersedes the one starting after it
    c = orbit_plan(3, t0=T0 + 20.0, phase=50.0)
    ap.accept(c, T0 + 10.0)
    assert ap.plan_at(T0 + 60.0).plan_id == 3
    assert ap.plan_at(T0 + 10.0).plan_id == 1

"""The real-time NMPC (gcs_planner.nmpc.rti): one real-time iteration on HPIPM's stage-wise QP from
a warm start plans the first period as IPOPT's converged solve does, and a fast plan that fails
its check (or a fast solver that raises) falls back to IPOPT's converged solve."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from gcs_planner.nmpc.rti import RtiSolver
from gcs_planner.planners.baselines import initial_state
from sitl_aircraft.layout import STATE
from sitl_aircraft.mission import dawn_utc, season
from sitl_aircraft.trim import TrimSolver

PERIOD = 10  # nodes of the first 80 s period
pytestmark = pytest.mark.slow  # the solver built and a cold solve: about 5 s


@pytest.fixture(scope="module")
def rti(params):
    return RtiSolver(params)


@pytest.fixture(scope="module")
def warm_case(rti, params, sun_tables):
    """A converged (cold) solve 2 h after the winter dawn, and the next period's inputs."""
    sun = sun_tables["winter"]
    t0 = dawn_utc(season("winter"), params.site) + 2 * 3600.0
    tr = TrimSolver(params).min_power_orbit()
    first = rti.solve(initial_state(params), np.array([tr.thrust, tr.alpha, tr.bank]), t0, sun)
    assert first.success and not first.warm_started, first.return_status
    tj = first.trajectory
    x1 = tj.states[PERIOD].copy()
    x1[STATE.V] += 0.3  # the truth a little off the plan, as in the loop
    x1[STATE.x] += 20.0
    return first, (x1, tj.controls[PERIOD - 1, :3], tj.times[PERIOD], sun)


def _reference(rti, first, args):
    rti.fast = False
    try:
        ref = rti.solve(*args, warm=first)
    finally:
        rti.fast = True
    assert ref.success and ref.warm_started
    return ref


def test_one_real_time_iteration_plans_the_first_period_as_ipopt(rti, warm_case):
    first, args = warm_case
    ref = _reference(rti, first, args)
    n = len(rti.records)
    sol = rti.solve(*args, warm=first)
    assert sol.success and sol.warm_started, sol.return_status
    assert len(rti.records) == n + 1 and rti.records[-1].accepted
    assert sol.return_status == "RTI_Step" and sol.iterations == 1
    a, b = sol.trajectory.states[: PERIOD + 1], ref.trajectory.states[: PERIOD + 1]
    assert np.max(np.hypot(a[:, STATE.x] - b[:, STATE.x], a[:, STATE.y] - b[:, STATE.y])) < 30.0  # m
    assert np.max(np.abs(a[:, STATE.h] - b[:, STATE.h])) < 10.0  # m
    assert np.max(np.abs(a[:, STATE.V] - b[:, STATE.V])) < 0.3  # m/s
    assert np.max(np.abs(a[:, STATE.E] - b[:, STATE.E])) < 20e3  # J
    # its multipliers warm-start the next re-plan
    assert sol.warm is not None and sol.warm.has_duals


def test_a_rejected_or_failed_fast_solve_falls_back_to_ipopt(rti, warm_case):
    first, args = warm_case
    ref = _reference(rti, first, args)
    tol = rti.viol_tol
    rti.viol_tol = -1.0  # no fast plan passes the check
    try:
        sol = rti.solve(*args, warm=first)
    finally:
        rti.viol_tol = tol
    assert sol.success and rti.records[-1].accepted is False
    np.testing.assert_allclose(sol.trajectory.states, ref.trajectory.states, rtol=0, atol=1e-6)

    def broken(**_):
        raise RuntimeError("the QP solver gave up")

    fast, rti._fast = rti._fast, broken
    try:
        sol = rti.solve(*args, warm=first)
    finally:
        rti._fast = fast
    assert sol.success and not rti.records[-1].accepted
    assert rti.records[-1].status.startswith("error: the QP solver gave up")
    np.testing.assert_allclose(sol.trajectory.states, ref.trajectory.states, rtol=0, atol=1e-6)


@pytest.mark.slow
def test_rehearse_flies_the_real_time_scheme_when_asked_and_repeats_it(tmp_path, capsys):
    """``rehearse --scheme rti``: the solver process builds the real-time NMPC, the run flies its
    plans (no failure, on station) and /config records the scheme, so ``--like`` repeats it; the
    same lockstep run flown again records the same states, plans and solves, bit for bit."""
    import json

    from helpers import flight_content

    from gcs_planner.cli import main
    from gcs_planner.log.reader import open_recording
    from gcs_planner.log.topics import PLAN_TOPIC, SOLVE_TOPIC, STATE_TOPIC

    runs = []
    for name in ("first", "again"):
        capsys.readouterr()
        argv = ["rehearse", "--hours", "0.2", "--scheme", "rti", "--out", str(tmp_path / name), "--quiet", "--json"]
        code = main(argv)
        runs.append((code, json.loads(capsys.readouterr().out)))
    (code, s), (code2, s2) = runs
    assert code == 0 and s["n_failed"] == 0 and s["n_unrecovered"] == 0 and s["max_radius_m"] < 3300.0
    its = [m.json()["iterations"] for m in open_recording(s["mcap"]).iter_messages(["/planner/solve"])]
    assert sorted(its)[len(its) // 2] <= 2, its  # one SQP step a warm re-plan (cold first solve, fallbacks apart)
    config = next(m.json() for m in open_recording(s["mcap"]).iter_messages(["/config"]))
    assert config["nmpc"]["scheme"] == "rti"
    a, b = flight_content(Path(s["mcap"])), flight_content(Path(s2["mcap"]))
    assert code2 == 0 and len(a[PLAN_TOPIC]) >= 9
    for topic in (STATE_TOPIC, PLAN_TOPIC, SOLVE_TOPIC):
        assert len(a[topic]) == len(b[topic]), topic
        for (ta, pa), (tb, pb) in zip(a[topic], b[topic]):
            assert ta == tb and pa == pb, (topic, ta, tb)
    assert s["E_end_MJ"] == s2["E_end_MJ"]


def test_the_real_time_scheme_with_collocation_states_is_one_line_at_load():
    from gcs_planner.nmpc.config import NmpcConfig
    from sitl_aircraft.params import ConfigError

    with pytest.raises(ConfigError, match="nmpc.scheme = rti needs a transcription without collocation"):
        NmpcConfig(scheme="rti", transcription="radau")


def test_the_steps_on_buffers_are_the_plain_calls_to_the_last_bit(rti, warm_case):
    """Two real-time steps one after the other (from the warm case and from the first's result),
    the QP and the NLP's functions called on numpy buffers (gcs_planner.nmpc.buffered), give the
    plain CasADi calls' numbers bit for bit (one buffer evaluated again on arrays set once gave
    HPIPM's second QP other iterates)."""
    from gcs_planner.nmpc.buffered import BufferedFunction

    first, args = warm_case
    qp = rti._fast
    seen: list[dict] = []
    kept = qp._qp

    class Spy:
        def __call__(self, **kw):
            seen.append({k: np.array(v, float) for k, v in kw.items()})
            return kept(**kw)

        def stats(self):
            return kept.stats()

    qp._qp = Spy()
    try:
        sol = rti.solve(*args, warm=first)
        x2 = sol.trajectory.states[PERIOD].copy()
        rti.solve(x2, sol.trajectory.controls[PERIOD - 1, :3], sol.trajectory.times[PERIOD], args[3], warm=sol)
    finally:
        qp._qp = kept
    assert len(seen) >= 2
    import casadi as ca

    buffered = BufferedFunction(qp.qp)
    for kw in seen[:2]:
        plain = qp.qp(
            **{
                k: ca.DM(qp.h_sp, v) if k == "h" else ca.DM(qp.a_sp, v) if k == "a" else v.ravel()
                for k, v in kw.items()
            }
        )
        mine = buffered(**kw)
        for name in ("x", "lam_a", "lam_x"):
            assert np.array_equal(np.asarray(plain[name]).ravel(), mine[name]), name
    with pytest.raises(ValueError, match="has 3 values"):
        buffered(g=np.zeros(3))
    with pytest.raises(KeyError):
        buffered(nonsense=np.zeros(3))

"""The planner loop over the in-memory link (gcs_planner.memory_link, gcs_planner.runs.standalone):
the same result as a MAVLink rehearsal, the loop's failure policy, repeatable runs, and the
link's lockstep semantics (hold, acceptance, refusal)."""

from __future__ import annotations

import numpy as np
import pytest

from gcs_planner.link import LinkTimeout, PlanUplinkError
from gcs_planner.log.topics import EVENT_TOPIC, STATE_TOPIC
from gcs_planner.memory_link import MemoryLink, MemoryRecorder, MemoryVehicle
from gcs_planner.runs.standalone import main, run_day
from sitl_aircraft.mission import dawn_utc, season
from sitl_aircraft.plan import PlanResult
from sitl_aircraft.trajectory import Trajectory
from sitl_aircraft.trim import TrimSolver


@pytest.fixture(scope="module")
def solver(published_nmpc):
    return published_nmpc


@pytest.mark.slow
def test_memory_run_equals_a_rehearsal(params, solver, dawn_nmpc_run):
    """The same loop and the same autopilot as a rehearsal over MAVLink: with the wire's float32
    rounding reproduced, the 0.2 h dawn run ends on the same battery energy.  Measured: equal
    to the last bit (0 J apart; without the rounding the runs end 0.12 MJ apart), asserted to
    1 kJ.  The rehearsal is conftest.py's (``rehearse``, the NMPC, 12 min from the winter dawn)."""
    reh = dawn_nmpc_run
    assert (reh["season"], reh["planner"], reh["hours"]) == ("winter", "nmpc", pytest.approx(0.2, abs=1.0 / 3600.0))
    mem = run_day("winter", 0.2, params=params, solver=solver).summary()
    assert abs(mem["E_end_MJ"] - reh["E_end_MJ"]) <= 1e-3
    assert abs(mem["TE_end_MJ"] - reh["TE_end_MJ"]) <= 1e-3
    assert abs(mem["h_end_m"] - reh["h_end_m"]) <= 0.1
    assert (mem["n_solves"], mem["n_failed"], mem["n_plans"]) == (reh["n_solves"], reh["n_failed"], reh["n_plans"])


@pytest.mark.slow
def test_failure_policy_is_the_loops(params, solver):
    """Injected failures go through PlannerLoop's policy: no plan yet -> the orbit; later ->
    the previous plan's tail; each recorded as a solver-failure event with its policy."""
    r = run_day("winter", 0.1, params=params, solver=solver, fail_solves=(0, 2))
    assert r.outcomes == ["orbit", "warm", "previous-tail", "warm", "warm"]
    s = r.summary()
    assert s["policies"] == {"warm": 3, "cold-retry": 0, "previous-tail": 1, "orbit": 1}
    assert (s["n_failed"], s["n_orbit"], s["n_tail"], s["n_rejected"], s["n_plans"]) == (2, 1, 1, 0, 5)
    fails = [e for e in r.events if e.kind == "solver-failure"]
    assert [e.data["policy"] for e in fails] == ["orbit", "previous-tail"]
    assert [rec.planner for rec in r.solves] == ["orbit", "nmpc", "previous-tail", "nmpc", "nmpc"]
    # the vehicle flew every period up to the end of the run, and the loop ended there
    assert r.final_state is not None and r.final_state.t == pytest.approx(r.t[0] + 360.0)
    assert r.t[-1] == pytest.approx(r.t[0] + 360.0)


@pytest.mark.slow
def test_memory_runs_repeat_exactly(params, solver):
    a = run_day("winter", 0.1, params=params, solver=solver, start_offset_s=3 * 3600.0)
    b = run_day("winter", 0.1, params=params, solver=solver, start_offset_s=3 * 3600.0)
    np.testing.assert_array_equal(a.states, b.states)
    np.testing.assert_array_equal(a.aux, b.aux)
    assert a.final_state == b.final_state
    assert [p["states"] for p in a.plans] == [p["states"] for p in b.plans]
    sa, sb = a.summary(), b.summary()
    timing = {k for k in sa if k.startswith("solve_s") or k == "wall_s"}
    assert {k: v for k, v in sa.items() if k not in timing} == {k: v for k, v in sb.items() if k not in timing}


def _plan(trim, t0: float, plan_id: int, *, thrust: float | None = None, n: int = 20) -> Trajectory:
    """A level circle-ish plan at the trim (constant states: enough for the link's semantics)."""
    states = np.tile([0.0, -trim.radius, trim.h, trim.V, 0.0, 0.0], (n + 1, 1))
    controls = np.tile([trim.thrust if thrust is None else thrust, trim.alpha, trim.bank], (n, 1))
    return Trajectory(plan_id=plan_id, t0=t0, dt=8.0, next_due=t0 + 80.0, states=states, controls=controls)


def test_link_holds_flies_to_next_due_and_refuses_like_the_vehicle(params):
    t0 = dawn_utc(season("winter"), params.site)
    trim = TrimSolver(params).min_power_orbit()
    rec = MemoryRecorder()
    link = MemoryLink(MemoryVehicle(params, t0, 0.5), recorder=rec)
    st = link.wait_state()
    assert st.t == t0 and st.holding and st.mode == "GUIDED"  # holds for the first plan
    with pytest.raises(LinkTimeout):
        link.wait_state(after=t0 + 1.0)  # nothing to fly: lockstep holds
    link.finish_plan(link.start_plan(_plan(trim, t0, 10)))
    st = link.wait_state(after=t0 + 80.0)
    assert st.t == t0 + 80.0 and st.holding and st.plan_id == 10  # flew to next_due, holds there
    states = [p for _, p in rec.messages[STATE_TOPIC]]
    assert [s["t"] - t0 for s in states] == [0.0] + [float(k) for k in range(1, 81)] + [80.0]  # 1 Hz, then the hold
    assert link.state_at(t0 + 40.0).t == t0 + 40.0 and link.state_at(t0 + 40.5) is None
    # V, powers and the flown controls come in float32, as HALE_STATE carries them
    mid = link.state_at(t0 + 40.0)
    assert mid.V == float(np.float32(mid.V)) and mid.p_solar == float(np.float32(mid.p_solar)) and mid.p_required > 0.0
    # a plan outside the envelope is refused with the vehicle's reason; the clock stays held
    with pytest.raises(PlanUplinkError) as exc:
        link.send_plan(_plan(trim, t0 + 80.0, 11, thrust=params.limits.thrust_max + 50.0))
    assert exc.value.reason == PlanResult.OUT_OF_LIMITS
    assert any(
        e.kind == "statustext" and "OUT_OF_LIMITS" in e.text and isinstance(e.data.get("mav_severity"), int)
        for e in link.events()
    )  # the vehicle's MAV_SEVERITY kept for /log
    assert any(p["kind"] == "statustext" for _, p in rec.messages[EVENT_TOPIC])
    with pytest.raises(LinkTimeout):
        link.wait_state(after=t0 + 81.0)
    link.send_plan(_plan(trim, t0 + 80.0, 12))
    assert link.wait_state(after=t0 + 160.0).t == t0 + 160.0
    assert link.discontinuities == 0 and link.max_radius > 0.0


@pytest.mark.slow
def test_cli_prints_the_summary(capsys):
    assert main(["--season", "winter", "--hours", "0.05", "--json"]) == 0
    out = capsys.readouterr().out
    import json

    s = json.loads(out)
    assert s["n_solves"] == 3 and s["n_orbit"] == 0 and s["E_end_MJ"] > 0.0


@pytest.mark.slow
def test_cli_takes_the_planning_file_a_rehearsal_takes(capsys, tmp_path):
    planning = tmp_path / "p.toml"
    planning.write_text("[grid]\nshift_s = 40.0\n[nmpc]\nmove_cost_bank = 2.5\n")
    assert main(["--hours", "0.05", "--planning-config", str(planning), "--json"]) == 0
    import json

    assert json.loads(capsys.readouterr().out)["n_solves"] == 5  # 180 s at 40 s
    assert main(["--planning-config", str(tmp_path / "missing.toml")]) == 2
    assert "cannot read the planning configuration" in capsys.readouterr().err

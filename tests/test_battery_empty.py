"""An emptied battery is an outcome to fly and report: the run ends at its normal time with a
best-effort glide (the vehicle's altitude band relaxed to the ground), exit status 1,
``battery_empty`` in the summary and a ``battery-empty`` event on /events; breaches make the exit
status nonzero and appear in the summary and on /events (docs/design.md, "Failsafes")."""

from __future__ import annotations

import json
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from gcs_planner.cli import _status
from gcs_planner.log.reader import open_recording
from gcs_planner.log.topics import EVENT_TOPIC
from sitl_aircraft.params import load_params
from sitl_aircraft.plan import PlanRejected, validate_plan

#: 23:00 local at Albuquerque: night from the start.  1 h: the weak battery is empty some 8 min
#: in and glides on below the band for the rest (as in the in-memory loop's test below).
START, HOURS = "2016-12-21T06:00:00", 1.0


def _run(out: Path, aircraft: str, hours: float = HOURS) -> tuple[int, dict, float]:
    out.mkdir(parents=True, exist_ok=True)
    tic = time.monotonic()
    p = subprocess.run(
        [
            sys.executable,
            "-m",
            "gcs_planner.cli",
            "rehearse",
            "--aircraft",
            aircraft,
            "--start",
            START,
            "--hours",
            f"{hours:g}",
            "--out",
            str(out),
            "--json",
            "--quiet",
        ],
        capture_output=True,
        text=True,
        timeout=900,
    )
    return p.returncode, json.loads(p.stdout), time.monotonic() - tic


#: The weak battery: empty some 8 min into the night.
WEAK_TOML = 'base = "martin2018"\n[battery]\nspecific_energy_Wh_per_kg = 12.0\n'


@pytest.mark.slow  # about 8 s: a weak-battery 1 h lockstep NMPC rehearsal at night
def test_an_emptied_battery_is_flown_to_the_end_and_reported(tmp_path):
    """The wall time against a nominal run of the same night (within 2x: the battery screen,
    NmpcPlanner.battery_short, spares IPOPT the infeasible horizons) is measured by
    benchmarks/bench_soak.py (``battery``), which flies the nominal run too."""
    weak = tmp_path / "weak.toml"
    weak.write_text(WEAK_TOML)
    rc, s, wall = _run(tmp_path / "weak", str(weak))
    print(f"weak battery {wall:.1f} s wall")
    assert rc == 1
    assert s["hours"] == pytest.approx(HOURS, abs=1e-6) and s["aborted"] is None  # flown to its normal end
    assert s["battery_empty"] is not None and START <= s["battery_empty"].rstrip("Z")
    assert s["E_end_MJ"] == pytest.approx(0.0, abs=0.01)
    h_min = load_params("martin2018").limits.h_min
    assert s["h_end_m"] < h_min - 1000.0  # glided on below the band (plans there were accepted)
    assert s["breaches"] >= 1
    events = [json.loads(m.data) for m in open_recording(s["mcap"]).iter_messages([EVENT_TOPIC])]
    kinds = {e["kind"] for e in events}
    assert {"battery-empty", "breach"} <= kinds
    assert not any(e["kind"] == "plan-rejected" and "OUT_OF_LIMITS" in e["text"] for e in events)


def test_breaches_and_an_empty_battery_make_the_exit_status_nonzero():
    ok = {
        "interrupted": False,
        "n_unrecovered": 0,
        "hours": 1.0,
        "plans_flown": 40,
        "failsafe_share": 0.0,
        "aborted": None,
        "breaches": 0,
        "battery_empty": None,
    }
    assert _status(ok) == 0
    assert _status({**ok, "breaches": 2}) == 1
    assert _status({**ok, "battery_empty": "2016-12-21T06:08:00Z"}) == 1


def test_an_empty_battery_relaxes_the_plans_altitude_band_to_the_ground():
    from sitl_aircraft.layout import CONTROL, STATE
    from sitl_aircraft.trajectory import Trajectory

    params = load_params("martin2018")
    lim = params.limits
    n = 10
    states = np.zeros((n + 1, len(STATE)))
    states[:, STATE.h] = lim.h_min - 3000.0  # below the band and its 1 km margin
    states[:, STATE.V] = 30.0
    controls = np.zeros((n, len(CONTROL)))
    controls[:, CONTROL.T] = lim.thrust_min
    controls[:, CONTROL.alpha] = 0.5 * (lim.alpha_min + lim.alpha_max)
    plan = Trajectory(t0=1000.0, dt=8.0, states=states, controls=controls, plan_id=5, next_due=1080.0)
    with pytest.raises(PlanRejected, match="h\\["):
        validate_plan(plan, params, 1000.0, max_age_s=60.0)
    validate_plan(plan, params, 1000.0, max_age_s=60.0, glide=True)


def _night_t0() -> float:
    from datetime import datetime, timezone

    return datetime.fromisoformat(START).replace(tzinfo=timezone.utc).timestamp()


@pytest.mark.slow
def test_the_in_memory_loop_flies_an_emptied_battery_to_its_normal_end():
    """run_day (gcs_planner.runs.standalone) with a battery that empties in the first minutes:
    the in-memory vehicle accepts the glide below the band as the SITL does, so the run ends at
    its normal time with battery_empty, the truth recorded to the end (it raised LinkTimeout)."""
    from gcs_planner.runs.standalone import run_day
    from sitl_aircraft.layout import STATE
    from sitl_aircraft.params import apply_overrides

    weak = apply_overrides(load_params("martin2018"), {"battery.specific_energy_Wh_per_kg": 12.0})
    t0, hours = _night_t0(), 1.0
    r = run_day("winter", hours, params=weak, start_utc=t0)
    assert r.loop.aborted is None and r.loop.rejected == 0
    assert r.loop.battery_empty is not None and t0 < r.loop.battery_empty < t0 + 1200.0  # about 8 min in
    s = r.summary()
    assert s["battery_empty"] is not None and s["battery_empty"].rstrip("Z") >= START
    assert r.t[-1] >= t0 + hours * 3600.0 and s["hours"] >= hours  # the truth flown to the run's end
    assert s["E_end_MJ"] == pytest.approx(0.0, abs=0.01)
    assert r.states[-1, STATE.h] < weak.limits.h_min - 1000.0  # plans below the band were accepted
    assert not any(e.kind == "plan-rejected" for e in r.events)
    after = [sr for sr in r.solves if sr.t_start >= r.loop.battery_empty]
    assert after and all(sr.policy == "glide" for sr in after)
    before = [sr for sr in r.solves if sr.t_start < r.loop.battery_empty]
    assert before and all(sr.status.startswith("Battery_Short") for sr in before)  # no IPOPT on what cannot be solved


#: The noon of the night's day (11:00 local): the sun may pay for a horizon there.
NOON_S = 12 * 3600.0


@pytest.fixture(scope="module")
def screen_planner(published_nmpc):
    """One NMPC planner for every screen case, its sun table from an hour before the night's
    start to two hours after the next noon (the same 1-minute grid as a table of either); its
    solver conftest.py's (the one ``NmpcPlanner(p, sun)`` builds: ``NmpcSolver(p, NmpcConfig())``,
    no state kept between solves; these tests set no iteration hook)."""
    from gcs_planner.planners import NmpcPlanner
    from sitl_aircraft.sun import SunTable

    p = load_params("martin2018")
    t0 = _night_t0()
    return NmpcPlanner(p, SunTable.compute(p.site, p.solar, t0 - 3600.0, t0 + NOON_S + 7200.0), solver=published_nmpc)


def _screen_state(planner, e_share: float):
    """The trim state at h_min with the battery at ``e_share`` of the horizon's need on the cheapest orbit."""
    from sitl_aircraft.layout import STATE
    from sitl_aircraft.trim import initial_state

    p_min, _, _ = planner._cheapest_orbit()
    x0 = initial_state(planner.params).copy()
    x0[STATE.E] = e_share * p_min * planner.grid.n_steps * planner.grid.node_s
    return x0


def _trim_controls() -> np.ndarray:
    """The guidance controls (T, alpha, bank) of the trim orbit the state flies (the move limits start there)."""
    from sitl_aircraft.trim import TrimSolver

    tr = TrimSolver(load_params("martin2018")).min_power_orbit()
    return np.array([tr.thrust, tr.alpha, tr.bank])


@pytest.mark.slow
def test_the_battery_screen_refuses_only_a_night_horizon_the_battery_cannot_pay_for(screen_planner):
    from gcs_planner.planners import BATTERY_SCREEN_MARGIN
    from sitl_aircraft.layout import STATE

    t0 = _night_t0()
    planner = screen_planner
    x0 = _screen_state(planner, BATTERY_SCREEN_MARGIN - 0.01)
    assert planner.battery_short(x0, t0).startswith("Battery_Short")
    screened = planner.screened
    out = planner.plan(x0, np.zeros(3), t0)
    assert not out.success and out.status.startswith("Battery_Short") and planner.screened == screened + 1
    assert planner.battery_short(_screen_state(planner, 1.0), t0) is None
    high = x0.copy()
    high[STATE.h] += 1500.0  # the height above h_min pays for the rest
    assert planner.battery_short(high, t0) is None
    noon = t0 + NOON_S  # 11:00 local: the sun may pay for it, so the NMPC is asked
    assert planner.battery_short(_screen_state(planner, 0.1), noon) is None


@pytest.mark.slow
def test_what_the_battery_screen_refuses_ipopt_cannot_solve(screen_planner):
    """At the screen's edge (just below its margin) the NLP has no solution: the screen spares
    IPOPT only failures (its cold solve there ends infeasible or at its limits)."""
    from gcs_planner.planners import BATTERY_SCREEN_MARGIN

    t0 = _night_t0()
    planner = screen_planner
    x0 = _screen_state(planner, BATTERY_SCREEN_MARGIN - 0.005)
    assert planner.battery_short(x0, t0) is not None
    sol = planner.solver.solve_cold(x0, _trim_controls(), t0, planner.sun, planner.h0)
    assert not sol.success, sol.return_status
    x0 = _screen_state(planner, 1.02)  # and a little more battery than the need is solved
    assert planner.battery_short(x0, t0) is None
    sol = planner.solver.solve_cold(x0, _trim_controls(), t0, planner.sun, planner.h0)
    assert sol.success, sol.return_status

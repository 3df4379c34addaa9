"""The whole-day optimum (gcs_planner/dayopt, ``gcs-planner optimize-day``): a short span
solves on the NMPC's model, beats the state machine, keeps the bounds and the station; its
re-simulation on the truth is reported; bad input is one line; a flown day (a solution, a
recording) seeds it; the summer day at 8 s (winter: benchmarks/bench_dayopt.py)."""

from __future__ import annotations

import json
import math
import pathlib

import numpy as np
import pytest

from gcs_planner.cli import main
from gcs_planner.dayopt.guess import DaySeed, SeedError
from gcs_planner.dayopt.optimize import DayOptError, optimize_day
from gcs_planner.dayopt.resim import resimulate
from gcs_planner.planners.baselines import fly_baseline
from sitl_aircraft.layout import STATE
from sitl_aircraft.mission import SEASONS, Station, dawn_utc
from sitl_aircraft.params import load_params
from sitl_aircraft.sun import SunTable
from sitl_aircraft.trajectory import Trajectory
from sitl_aircraft.trim import TrimSolver, initial_state

P = load_params()
STATION = Station.of(P)
KEYS = (
    "E_end_MJ",
    "TE_end_MJ",
    "t_full_from_h",
    "t_full_to_h",
    "h_peak_m",
    "t_peak_h",
    "V_min_mps",
    "V_max_mps",
    "n_var",
    "solve_s",
    "seed",
    "seed_s",
    "status",
    "resim_E_end_MJ",
    "truth_defect",
)


def _run(capsys: pytest.CaptureFixture[str], *args: str) -> tuple[int, dict | None, str]:
    code = main(list(args))
    out, err = capsys.readouterr()
    return code, (json.loads(out) if code in (0, 1) and "--json" in args else None), err


@pytest.fixture(scope="module")
def short_opt():
    t0 = dawn_utc(SEASONS["winter"], P.site)
    return optimize_day(P, STATION, t0, initial_state(P), hours=2.0, grids=(60.0,))


def test_a_short_span_solves_and_beats_the_state_machine(short_opt) -> None:
    opt = short_opt
    assert opt.final.success, opt.final.status
    assert opt.t[-1] - opt.t[0] == pytest.approx(2 * 3600.0)
    sm = fly_baseline(P, SEASONS["winter"], "state-machine", hours=2.0)
    e_sm = float(np.interp(opt.t[-1], sm.t, sm.states[:, STATE.E]))
    assert opt.states[-1, STATE.E] >= e_sm - 1e3, (opt.states[-1, STATE.E], e_sm)


def test_the_optimum_keeps_the_bounds_and_the_station(short_opt) -> None:
    st, u = short_opt.states, short_opt.controls
    lim, tol = P.limits, 1e-6
    assert np.all(st[:, STATE.h] >= lim.h_min - 1e-3) and np.all(st[:, STATE.h] <= lim.h_max + 1e-3)
    assert np.all(st[:, STATE.V] >= 15.0 - tol) and np.all(st[:, STATE.V] <= 60.0 + tol)
    assert np.all(np.abs(st[:, STATE.gamma]) <= lim.gamma_max + tol)
    assert np.all(st[:, STATE.E] >= -1.0) and np.all(st[:, STATE.E] <= P.battery.capacity + 1.0)
    assert np.hypot(st[:, STATE.x], st[:, STATE.y]).max() <= STATION.radius + 1.0
    assert np.all(u[:, 1] >= lim.alpha_min - tol) and np.all(u[:, 1] <= lim.alpha_max + tol)
    assert np.all(np.abs(u[:, 2]) <= lim.bank_max + tol)
    assert np.all(np.abs(u[:, 3]) <= 11e3 + 1.0)
    # move limits: the NMPC's per 8 s, scaled to the step
    du = np.abs(np.diff(u[:, :3], axis=0))
    assert np.all(du <= np.array([50.0, 0.03, 0.0213]) * 60.0 / 8.0 + 1e-6)


def test_the_resimulation_flies_the_optimum_on_the_truth(short_opt) -> None:
    rs = resimulate(P, short_opt.trajectory(), short_opt.sun)
    s = rs.summary(short_opt.trajectory())
    assert rs.t.size == 2 * 3600 + 1 and math.isfinite(s["E_end_MJ"])
    # flown, a 60 s optimum is worth far less than it promises (its sun and its turns are
    # sampled at 60 s, and the autopilot cuts its chords: it leaves the station); 8 s below
    assert 0.0 < s["E_end_MJ"] < short_opt.states[-1, STATE.E] / 1e6
    assert math.isfinite(s["r_max_m"]) and math.isfinite(s["track_err_m_max"])


@pytest.mark.slow
def test_an_8_s_optimum_is_flown_as_planned() -> None:
    """Two hours from the winter dawn at 16 then 8 s: the autopilot on the truth keeps the
    station and ends within 2 % of the optimum's battery."""
    t0 = dawn_utc(SEASONS["winter"], P.site)
    opt = optimize_day(P, STATION, t0, initial_state(P), hours=2.0, grids=(16.0, 8.0))
    assert opt.final.success, opt.final.status
    s = resimulate(P, opt.trajectory(), opt.sun).summary(opt.trajectory())
    assert s["E_end_MJ"] == pytest.approx(opt.states[-1, STATE.E] / 1e6, rel=0.02)
    assert s["r_max_m"] <= STATION.radius_hard


def test_a_solution_seeds_its_own_grid_at_its_optimum(short_opt) -> None:
    """The optimum as a flown day (states at its nodes, controls held): re-solved from it, the
    same grid is back at the same end energy in a few iterations."""
    o = short_opt
    seed = DaySeed(t=o.t, states=o.states, controls=o.controls[:, :3], source="the optimum")
    again = optimize_day(P, STATION, float(o.t[0]), o.states[0], hours=2.0, grids=(60.0,), seed=seed)
    assert again.final.success, again.final.status
    assert again.states[-1, STATE.E] == pytest.approx(o.states[-1, STATE.E], rel=1e-4)
    assert again.grids[0].iterations < o.grids[0].iterations


def test_the_regulariser_homotopy_ends_the_solves(short_opt) -> None:
    """The finest grid is solved again with the move weight 1e-3, from the 0.01 solution and its
    multipliers: a few iterations, no less battery at the end."""
    first, last = short_opt.grids
    assert (first.move_weight, last.move_weight) == (0.01, 0.001) and last.dt == first.dt
    assert last.success and last.iterations <= first.iterations
    assert last.states[-1, STATE.E] >= first.states[-1, STATE.E] - 1e3


def test_a_homotopy_solve_that_fails_leaves_the_solution_it_started_from(short_opt) -> None:
    import dataclasses

    first, last = short_opt.grids
    failed = dataclasses.replace(last, success=False, status="Maximum_Iterations_Exceeded", w=last.w * 0.0)
    opt = dataclasses.replace(short_opt, grids=[first, failed])
    assert opt.final is first and opt.summary()["E_end_MJ"] == pytest.approx(first.states[-1, STATE.E] / 1e6)
    assert (
        opt.summary()["success"] and [g["status"] for g in opt.summary()["grids"]][-1] == "Maximum_Iterations_Exceeded"
    )


def test_a_seed_shorter_than_the_span_is_refused(short_opt) -> None:
    o = short_opt
    seed = DaySeed(t=o.t[:60], states=o.states[:60], controls=o.controls[:59, :3], source="an hour")
    with pytest.raises(SeedError, match="not the whole 0 to 2.000 h"):
        optimize_day(P, STATION, float(o.t[0]), o.states[0], hours=2.0, grids=(60.0,), seed=seed)


@pytest.mark.slow  # about 2-3 s: a day optimisation through the command line
def test_a_recording_seeds_the_command_line(capsys: pytest.CaptureFixture[str], tmp_path: pathlib.Path) -> None:
    from test_export import write_synthetic_recording

    log = tmp_path / "orbit.mcap"
    write_synthetic_recording(log, hours=1.0)
    code, s, err = _run(capsys, "optimize-day", "--hours", "1", "--grids", "60", "--seed", str(log), "--json")
    assert code == 0, err
    assert s is not None and s["seed"] == f"recording {log}" and s["seed_s"] > 0.0 and s["status"] == "Solve_Succeeded"


@pytest.mark.slow
def test_the_command_line_reports_every_key_and_writes_figure_and_solution(
    capsys: pytest.CaptureFixture[str], tmp_path: pathlib.Path
) -> None:
    code, s, err = _run(
        capsys,
        "optimize-day",
        "--hours",
        "1",
        "--grids",
        "60,30",
        "--seed",
        "baseline",
        "--out",
        str(tmp_path),
        "--json",
    )
    assert code == 0, err
    assert s is not None and all(k in s for k in KEYS), s
    assert s["seed"] == "baseline" and s["seed_s"] == 0.0
    assert s["status"] == "Solve_Succeeded" and s["node_s"] == 30.0
    # 60 s, 30 s, then 30 s again with the final move weight, warm-started
    assert [(g["node_s"], g["move_weight"]) for g in s["grids"]] == [(60.0, 0.01), (30.0, 0.01), (30.0, 0.001)]
    assert s["n_var"] == 15 * 120 and math.isfinite(s["resim_E_end_MJ"])
    d = s["truth_defect"]  # implicit Euler at 30 s misses the truth by metres a step, not kilometres
    assert 0.1 < d["position_m_p50"] <= d["position_m_max"] < 1000.0 and 0.0 <= d["worst_step_h"] < 1.0
    assert 0.0 < d["open_loop_E_end_MJ"] and d["open_loop_position_m_max"] >= d["position_m_max"]
    assert s["resim_gap"]["reason"] == "transcription" and s["resim_gap"]["pct"] < -0.1  # 2 km off open loop
    assert pathlib.Path(s["figure"]).stat().st_size > 10_000
    with np.load(s["npz"]) as z:
        assert z["states"].shape == (121, 7) and z["controls"].shape == (120, 4) and "resim_states" in z


@pytest.mark.parametrize(
    "e_resim, open_loop, off_m, reason",
    [(33.19, 33.20, 0.02, None), (30.57, 33.20, 0.02, "tracking"), (30.57, 32.29, 0.02, "transcription")]
    + [(30.57, 33.20, 2324.0, "transcription")],
)
def test_the_gap_to_the_resimulation_is_named(
    e_resim: float, open_loop: float, off_m: float, reason: str | None
) -> None:
    """Within 0.1 %: no reason; beyond it, the tracking when the optimum's controls flown open
    loop give its battery (within 0.1 %) and its path (within 10 m), else the transcription."""
    from gcs_planner.dayopt.defects import resim_gap

    d = {"open_loop_E_end_MJ": open_loop, "open_loop_position_m_max": off_m, "position_m_max": 5.0}
    g = resim_gap(33.19, e_resim, d)
    assert g["reason"] == reason and g["pct"] == pytest.approx(100.0 * (e_resim / 33.19 - 1.0)) and g["text"]


@pytest.mark.parametrize(
    "args, words",
    [
        (["--hours", "0"], "out of range"),
        (["--hours", "x"], "must be a number"),
        (["--grids", "32,20", "--hours", "1"], "does not divide"),
        (["--grids", "32,a"], "comma-separated"),
        (["--at", "1"], "--at needs --from"),
        (["--from", "/nonexistent.mcap", "--at", "1"], "nonexistent"),
        (["--from", "/nonexistent.mcap"], "--from needs --at"),
        (["--transcription", "euler"], "invalid choice"),
        (["--seed", "/nonexistent.mcap", "--hours", "1"], "nonexistent"),
        (["--date", "2026-02-30"], "not YYYY-MM-DD"),
        (["--site", "78,15", "--date", "2026-12-21"], "does not rise"),
    ],
)
def test_bad_input_is_one_line(capsys: pytest.CaptureFixture[str], args: list[str], words: str) -> None:
    try:
        code = main(["optimize-day", *args])
    except SystemExit as exc:  # argparse's one-line usage error
        code = exc.code
    err = capsys.readouterr().err
    lines = [ln for ln in err.splitlines() if ln.strip() and not ln.startswith("Day optimum")]
    assert code == 2 and len(lines) == 1 and words in lines[0] and "Traceback" not in err, err


def test_a_bad_span_is_refused() -> None:
    with pytest.raises(DayOptError, match="shorter than two steps"):
        optimize_day(P, STATION, dawn_utc(SEASONS["winter"], P.site), initial_state(P), hours=0.01, grids=(60.0,))


def _trim_circle_plan(t0: float, seconds: float, dt: float = 8.0) -> tuple[Trajectory, float, float]:
    """The minimum-power trim orbit at h_min on the station circle as a plan at ``dt`` nodes
    (counter-clockwise from the south point), its turn rate and radius."""
    tr = TrimSolver(P).min_power_orbit(radius=STATION.radius)
    w = tr.V * math.cos(tr.gamma) / tr.radius
    t = np.arange(0.0, seconds + dt / 2, dt)
    psi = w * t
    st = np.column_stack(
        [
            tr.radius * np.sin(psi),
            -tr.radius * np.cos(psi),
            np.full_like(t, tr.h),
            np.full_like(t, tr.V),
            np.full_like(t, tr.gamma),
            psi,
            np.full_like(t, 100e6),
        ]
    )
    u = np.tile([tr.thrust, tr.alpha, tr.bank, 0.0], (t.size - 1, 1))
    return Trajectory(t0=t0, dt=dt, states=st, controls=u), w, tr.radius


def _truth_flown_plan(t0: float, sun: SunTable, dt: float = 8.0, n: int = 20) -> Trajectory:
    """A plan the truth flew: from the trim orbit's state, each ``dt`` step of 1 s truth steps
    with its own controls (the trim's, the bank stepped up and down), states at the nodes."""
    from sitl_aircraft.integrator import TruthStep

    tr = TrimSolver(P).station_orbit()
    step = TruthStep(P, 1.0)
    x = initial_state(P)
    states, controls = [x], []
    for k in range(n):
        u = np.array([tr.thrust, tr.alpha, tr.bank + 0.02 * (-1) ** k, 0.0])
        for j in range(int(dt)):
            x, _ = step(x, u[:3], sun.sample(t0 + k * dt + j))
        states.append(x)
        controls.append(u)
    return Trajectory(t0=t0, dt=dt, states=np.array(states), controls=np.array(controls))


def test_a_plan_the_truth_flew_misses_nothing_and_a_moved_node_its_distance() -> None:
    """The truth defects of a plan the truth flew are zero (to a millimetre); a node moved 50 m
    north is missed by 50 m by the step that ends there, and the step starting from it follows it
    (the miss of the next node is about 50 m too)."""
    from gcs_planner.dayopt.defects import truth_defects

    t0 = dawn_utc(SEASONS["winter"], P.site) + 3 * 3600.0
    sun = SunTable.compute(P.site, P.solar, t0 - 600.0, t0 + 3600.0)
    plan = _truth_flown_plan(t0, sun)
    d = truth_defects(P, plan, sun)
    assert d.defects.shape == (20, 7) and np.abs(d.defects).max() < 1e-3
    s = d.summary()
    assert s["position_m_max"] < 1e-3 and abs(s["energy_MJ_sum"]) < 1e-9
    # flown open loop from the first state, its controls give its nodes back
    assert s["open_loop_E_end_MJ"] == pytest.approx(plan.states[-1, STATE.E] / 1e6, abs=1e-6)
    assert s["open_loop_position_m_max"] < 1e-3
    moved = plan.states.copy()
    moved[5, STATE.x] += 50.0
    d = truth_defects(P, Trajectory(t0=t0, dt=8.0, states=moved, controls=plan.controls), sun)
    miss = np.hypot(d.defects[:, STATE.x], d.defects[:, STATE.y])
    assert miss[4] == pytest.approx(50.0, abs=1e-3) and miss[5] == pytest.approx(50.0, abs=1.0)
    assert d.summary()["open_loop_position_m_max"] == pytest.approx(50.0, abs=1e-3)  # the moved node, not flown
    assert np.delete(miss, [4, 5]).max() < 1e-3 and d.summary()["worst_step_h"] * 3600.0 / 8.0 in (
        pytest.approx(4.0),
        pytest.approx(5.0),
    )


def test_a_plan_the_truth_flew_is_re_simulated_on_its_own_path() -> None:
    """A plan the truth flew, its thrust and angle of attack stepped up and down every two
    steps (31-34 m/s), within the autopilot's command rates: the re-simulation tracks the
    plan's path between its nodes (the truth's, not the nodes' chords: those are 6 m off it)
    and ends with the plan's battery to the joule."""
    t0 = dawn_utc(SEASONS["winter"], P.site) + 3 * 3600.0
    sun = SunTable.compute(P.site, P.solar, t0 - 600.0, t0 + 3600.0)
    tr = TrimSolver(P).station_orbit()
    from sitl_aircraft.integrator import TruthStep

    step, x = TruthStep(P, 1.0), initial_state(P)
    states, controls = [x], []
    for k in range(60):
        up = k % 4 < 2
        u = np.array([tr.thrust + (20.0 if up else -20.0), tr.alpha + (0.01 if up else -0.01), tr.bank, 0.0])
        for j in range(8):
            x, _ = step(x, u[:3], sun.sample(t0 + k * 8.0 + j))
        states.append(x)
        controls.append(u)
    plan = Trajectory(t0=t0, dt=8.0, states=np.array(states), controls=np.array(controls))
    s = resimulate(P, plan, sun).summary(plan)
    assert s["track_err_m_max"] < 0.01 and s["phase_s_max"] == 0.0
    assert s["E_end_MJ"] * 1e6 == pytest.approx(plan.states[-1, STATE.E], abs=1.0)


def test_the_resimulation_follows_the_path_from_behind_the_plan() -> None:
    """A plan of the steady trim orbit, the aircraft started 40 s behind its first point on the
    circle: the re-simulation takes up the plan 40 s of plan time late (the along-track phase)
    instead of chasing its point, ends on the plan's path, and its battery is the one of the
    same plan flown from its own start (the phase costs no energy on a circle)."""
    t0 = dawn_utc(SEASONS["winter"], P.site) - 2 * 3600.0  # night: the battery sees no sun
    plan, w, r = _trim_circle_plan(t0, 1800.0)
    sun = SunTable.compute(P.site, P.solar, t0 - 600.0, t0 + 3600.0)
    x0 = plan.states[0].copy()
    x0[STATE.psi] = -40.0 * w
    x0[STATE.x], x0[STATE.y] = r * math.sin(x0[STATE.psi]), -r * math.cos(x0[STATE.psi])
    late = resimulate(P, plan, sun, x0=x0)
    own = resimulate(P, plan, sun)
    s_late, s_own = late.summary(plan), own.summary(plan)
    assert s_own["phase_s_max"] <= 1.0
    assert late.phase_s[-1] == pytest.approx(-40.0, abs=3.0) and s_late["phase_s_max"] == pytest.approx(40.0, abs=3.0)
    end = plan.states_at(np.array([late.t[-2] + late.phase_s[-1]]))[0]
    assert math.hypot(late.states[-2, STATE.x] - end[STATE.x], late.states[-2, STATE.y] - end[STATE.y]) < 30.0
    assert s_late["E_end_MJ"] == pytest.approx(s_own["E_end_MJ"], abs=0.02)  # 20 kJ of the night's ~6 MJ

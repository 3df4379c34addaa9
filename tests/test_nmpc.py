"""The NMPC (gcs_planner.nmpc): built once, warm-started, failure reported, a short closed loop
with the truth model against the orbit, the transcription on the trim orbit, config errors."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from gcs_planner.nmpc import IpoptOptions, NmpcConfig, NmpcSolver, nmpc_config_from_dict
from gcs_planner.nmpc.problem import POWER_SCALE, STATE_SCALE, NmpcProblem
from gcs_planner.nmpc.transcription import ImplicitEuler, Radau, Trapezoidal, Truth
from gcs_planner.planners.baselines import initial_state
from gcs_planner.planning_config import planning_config_from_dict
from gcs_planner.runs.standalone import run_day
from sitl_aircraft.guidance import OrbitRef
from sitl_aircraft.integrator import DEFAULT_RATES, ClosedLoop
from sitl_aircraft.mission import dawn_utc, season
from sitl_aircraft.params import ConfigError
from sitl_aircraft.trim import TrimSolver

NOON_OFFSET_S = 5 * 3600.0  # winter dawn 07:15 local + 5 h = solar noon, about


@pytest.fixture(scope="module")
def trim(params):
    return TrimSolver(params).min_power_orbit()


@pytest.fixture(scope="module")
def solver(published_nmpc):
    return published_nmpc


@pytest.fixture(scope="module")
def winter(params, sun_tables):
    return dawn_utc(season("winter"), params.site), sun_tables["winter"]


def _u(trim):
    return np.array([trim.thrust, trim.alpha, trim.bank])


def test_builds_once_and_resolves_with_new_parameters(solver, params, trim, winter):
    t0, sun = winter
    x0 = initial_state(params)
    a = solver.solve(x0, _u(trim), t0 + 3 * 3600.0, sun)
    assert a.success, a.return_status
    ta = a.trajectory
    x1 = ta.states[10].copy()
    x1[6] += 5e6  # a different battery, later in the day, another heading revolution
    x1[5] += 4 * math.pi
    b = solver.solve(x1, ta.controls[9, :3], ta.times[10], sun, warm=a)
    assert b.success, b.return_status
    assert solver.n_builds == 1
    tb = b.trajectory
    assert tb.states.shape == (solver.problem.n + 1, 7) and tb.controls.shape == (solver.problem.n, 4)
    assert tb.t0 == ta.times[10] and tb.dt == solver.grid.node_s
    np.testing.assert_allclose(tb.states[0], x1)
    assert abs(tb.states[1, 5] - x1[5]) < 0.3  # heading continuous with the given state (<= 0.23 rad per step)
    lim = params.limits
    assert np.all(tb.controls[:, 1] >= lim.alpha_min - 1e-6) and np.all(
        np.abs(tb.controls[:, 2]) <= lim.bank_max + 1e-6
    )
    assert np.all(np.hypot(tb.states[:, 0], tb.states[:, 1]) <= solver.station.radius_hard + 1.0)
    assert np.all(tb.states[:, 6] <= params.battery.capacity + 1.0)
    # the track reference holds the controls on [t_k, t_k+1) and interpolates the states
    refs = tb.references(tb.times[3] + np.array([0.0, 4.0, 7.999]))
    np.testing.assert_allclose(refs[6:9], np.repeat(tb.controls[3:4, :3].T, 3, axis=1))
    np.testing.assert_allclose(refs[0, 1], 0.5 * (tb.states[3, 0] + tb.states[4, 0]))


def test_warm_start_reduces_iterations(solver, params, trim, winter):
    t0, sun = winter
    a = solver.solve(initial_state(params), _u(trim), t0 + 2 * 3600.0, sun)
    assert a.success
    ta = a.trajectory
    args = (ta.states[10], ta.controls[9, :3], ta.times[10], sun)
    warm = solver.solve(*args, warm=a)
    cold = solver.solve_cold(*args)
    assert warm.success and cold.success
    assert warm.warm_started and not cold.warm_started
    assert warm.iterations < cold.iterations


@pytest.mark.slow  # about 3 s
def test_injected_failure_is_reported_not_raised(params, trim, winter):
    t0, sun = winter
    s = NmpcSolver(params, NmpcConfig().replace(ipopt={"max_iter": 1}))
    sol = s.solve(initial_state(params), _u(trim), t0 + 3600.0, sun)
    assert not sol.success
    assert sol.return_status == "Maximum_Iterations_Exceeded"
    assert sol.warm is None  # nothing to warm-start from


def _discrete_trim_orbit(problem, trans, trim, sun_row, n=12):
    """The trim orbit as the implicit-Euler grid flies it: constant V, gamma = 0, turn rate
    psi_dot; positions stepped with the end heading (backward Euler); battery with the node
    power balance."""
    dt = problem.dt
    x = np.array([0.0, -trim.radius, trim.h, trim.V, 0.0, 0.0, 50e6])
    rates = np.array(problem.rates(x, [trim.thrust, trim.alpha, trim.bank, 0.0], sun_row), dtype=float)
    psi_dot = rates[5]
    xs, us = [x], []
    for _ in range(n):
        xn = xs[-1].copy()
        xn[5] += dt * psi_dot
        xn[0] += dt * trim.V * math.cos(xn[5])
        xn[1] += dt * trim.V * math.sin(xn[5])
        u = np.array([trim.thrust, trim.alpha, trim.bank, 0.0])
        u[3] = float(problem.net_power(xn, u, sun_row))
        xn[6] += dt * u[3]
        xs.append(xn)
        us.append(u)
    return xs, us


def test_implicit_euler_residual_on_trim_orbit_is_zero(params, trim, winter):
    t0, sun = winter
    problem = NmpcProblem(params, NmpcConfig())
    trans = ImplicitEuler(problem)
    fn = trans.defect_function()
    s = np.array(list(sun.sample(t0 + 4 * 3600.0)))
    xs, us = _discrete_trim_orbit(problem, trans, trim, s)
    for k in range(len(us)):
        gd, gp = fn(xs[k], xs[k + 1], us[k], s, s, np.zeros(0))
        assert np.max(np.abs(np.asarray(gd))) < 1e-6
        assert abs(float(gp)) < 1e-6
    # and a non-trim control gives a clear residual
    bad = us[0].copy()
    bad[0] += 20.0
    gd, _ = fn(xs[0], xs[1], bad, s, s, np.zeros(0))
    assert np.max(np.abs(np.asarray(gd))) > 1e-3


def test_radau_degree_one_is_implicit_euler(params, trim, winter):
    t0, sun = winter
    p1 = NmpcProblem(params, NmpcConfig(transcription="radau", radau_degree=1))
    ie = ImplicitEuler(p1).defect_function()
    ra = Radau(p1).defect_function()
    s = np.array(list(sun.sample(t0 + 4 * 3600.0)))
    x0 = np.array([10.0, -2990.0, 18300.0, 33.0, 0.01, 0.2, 40e6])
    x1 = x0 + np.array([80.0, 200.0, 2.0, 0.3, -0.002, 0.09, 2e4])
    u = np.array([80.0, 0.07, 0.03, 1000.0])
    for a, b in zip(ie(x0, x1, u, s, s, np.zeros(0)), ra(x0, x1, u, s, s, np.zeros(0))):
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), atol=1e-12)


def test_trapezoidal_step_is_what_the_truth_flies(params, trim, winter):
    """One 8 s step of the trim orbit in the morning sun, the exact circle and the battery
    charged by the fine quadrature of the net power (0.05 s steps, the sun linear in time as
    the transcriptions take it): the trapezoidal defects are second-order errors, a small
    fraction of implicit Euler's, in physical units (m of position, W of battery power)."""
    t0, sun = winter
    pb = NmpcProblem(params, NmpcConfig(transcription="trapezoidal"))
    tk = t0 + 2.0 * 3600.0
    sk, sk1 = (np.array(list(sun.sample(t))) for t in (tk, tk + pb.dt))
    u = np.array([trim.thrust, trim.alpha, trim.bank, 0.0])

    def state(t, psi0=0.3, e0=40e6):
        x = np.array([0.0, 0.0, trim.h, trim.V, 0.0, psi0, e0])
        w = float(pb.rates(x, u, sk)[5])  # the turn rate of the trim
        x[5] = psi0 + w * t
        x[0], x[1] = trim.V / w * math.sin(x[5]), -trim.V / w * math.cos(x[5])
        return x

    h = 0.05
    ts = np.arange(0.0, pb.dt + h / 2, h)
    net = np.array([float(pb.net_power(state(t), u, sk + (t / pb.dt) * (sk1 - sk))) for t in ts])
    p_true = float(np.sum(0.5 * h * (net[1:] + net[:-1]))) / pb.dt
    x0, x1 = state(0.0), state(pb.dt)
    x1[6] = x0[6] + pb.dt * p_true
    u[3] = p_true
    res = {}
    for cls in (Trapezoidal, ImplicitEuler):
        gd, gp = cls(pb).defect_function()(x0, x1, u, sk, sk1, np.zeros(0))
        res[cls.name] = (np.asarray(gd).ravel() * STATE_SCALE, float(gp) * POWER_SCALE)
    (gt, pt), (ge, pe) = res["trapezoidal"], res["implicit-euler"]
    pos_t, pos_e = math.hypot(gt[0], gt[1]), math.hypot(ge[0], ge[1])
    assert pos_e > 1.0  # implicit Euler's chord error on the circle, m
    assert pos_t < 0.05 * pos_e and pos_t < 0.3  # measured 0.16 m against 11.3 m
    assert abs(pt) < 2.0 and abs(pt) < 0.1 * abs(pe)  # W; measured 0.85 W against 35 W


def test_the_truth_transcription_is_the_truth_step_battery_and_all(params, trim, winter):
    """The ``truth`` transcription of one 8 s step flown by the truth (8 steps of
    :class:`TruthStep`, the sun of each second's start held over it, as the transcription
    holds its linear interpolation of the nodes' suns), each stage's battery power at the
    stage's net power: no defect at all (to a micrometre and a joule), P_battery the stages'
    mean, and every power row met; a stage's battery a watt above its net power is refused."""
    from sitl_aircraft.integrator import TruthStep

    t0, sun = winter
    pb = NmpcProblem(params, NmpcConfig(transcription="truth"))
    tr = Truth(pb)
    assert (tr.n_dyn, tr.n_pow, tr.n_extra) == (8, 32, 32)
    tk = t0 + 2.0 * 3600.0
    sk, sk1 = (np.array(list(sun.sample(t))) for t in (tk, tk + pb.dt))
    u = np.array([trim.thrust, trim.alpha, trim.bank + 0.05, 0.0])  # turning tighter: the sun sweeps the wing
    x0 = np.array([0.0, 0.0, trim.h, trim.V, 0.0, 0.3, 40e6])
    fn = tr.defect_function()
    _, gp = fn(x0, x0, u, sk, sk1, np.zeros(32))
    net = np.asarray(gp).ravel() * POWER_SCALE  # the stages' net power (stage powers 0)
    assert net.max() - net.min() > 1.0 and net.max() < params.battery.charge_limit  # W: the stages differ
    step, x = TruthStep(params, 1.0), x0.copy()
    for j in range(8):
        x, _ = step(x, u[:3], sk + (j / 8.0) * (sk1 - sk))
    w = np.tile([1.0, 2.0, 2.0, 1.0], 8) / 6.0
    u[3] = float(w @ net) / 8.0
    gd, gp = fn(x0, x, u, sk, sk1, net)
    gd = np.asarray(gd).ravel()
    assert np.abs(gd[:7] * STATE_SCALE).max() < 1e-6 and abs(gd[7]) < 1e-12  # m, m/s, rad, J; the mean
    assert np.abs(np.asarray(gp)).max() < 1e-12
    over = net.copy()
    over[5] += 1.0
    assert np.asarray(fn(x0, x, u, sk, sk1, over)[1]).min() < 0.0


@pytest.mark.slow
def test_short_closed_loop_at_noon_beats_the_orbit(params, trim, sun_tables, solver):
    hours = 10.0 / 60.0
    r = run_day("winter", hours, params=params, start_offset_s=NOON_OFFSET_S, solver=solver)
    s = r.summary()
    assert s["n_orbit"] == 0 and s["n_failed"] == 0
    assert s["max_radius_m"] <= 3300.0
    # the orbit over the same stretch, from the same state
    t0 = dawn_utc(season("winter"), params.site) + NOON_OFFSET_S
    sun = sun_tables["winter"]
    loop = ClosedLoop(params, 1.0, DEFAULT_RATES)
    ref = OrbitRef(trim.V, 0.0, trim.h, 1.0, params.limits.station_radius, trim.thrust, trim.alpha, trim.bank)
    n = int(round(hours * 3600))
    xa = np.concatenate([initial_state(params), [trim.thrust, trim.alpha, trim.bank]])
    xs, _ = loop.orbit(xa, ref, np.vstack(list(sun.sample(t0 + np.arange(float(n))))), np.zeros((2, n)))
    x = xs[:7, -1]
    te_orbit = x[6] + params.mass * params.atmosphere.g * (x[2] - params.limits.h_min)
    assert r.total_energy[-1] >= te_orbit


def test_config_errors_name_the_key():
    with pytest.raises(ConfigError, match=r"nmpc\.horizon"):
        nmpc_config_from_dict({"horizon": 900})
    with pytest.raises(ConfigError, match=r"nmpc\.ipopt\.max_itr"):
        nmpc_config_from_dict({"ipopt": {"max_itr": 3}})
    with pytest.raises(ConfigError, match=r"nmpc\.dt is no longer an NMPC setting: set grid\.node_s"):
        nmpc_config_from_dict({"dt": 0.1})
    with pytest.raises(ConfigError, match=r"grid\.node_s = 0\.1 is out of range"):
        planning_config_from_dict({"grid": {"node_s": 0.1}})
    with pytest.raises(ConfigError, match=r"grid\.shift_s \(84\.0\) must be a multiple of grid\.node_s"):
        planning_config_from_dict({"grid": {"shift_s": 84.0}})
    with pytest.raises(ConfigError, match=r"unknown table \[nmcp\]"):
        planning_config_from_dict({"nmcp": {}})
    with pytest.raises(ConfigError, match=r"unknown key seed; allowed"):
        planning_config_from_dict({"grid": {}, "seed": 3})
    # a file of NMPC keys without a table (the old --nmpc-config form) is the [nmpc] table
    assert planning_config_from_dict({"transcription": "radau"}).nmpc.transcription == "radau"
    with pytest.raises(ConfigError, match=r"nmpc\.transcription"):
        nmpc_config_from_dict({"transcription": "euler"})
    with pytest.raises(ConfigError, match=r"nmpc\.ipopt\.max_iter: expected an integer"):
        nmpc_config_from_dict({"ipopt": {"max_iter": 2.5}})
    cfg = nmpc_config_from_dict({"transcription": "rk4", "rk4_substeps": 8, "ipopt": {"tol": 1e-5}})
    assert cfg.transcription == "rk4" and cfg.rk4_substeps == 8 and cfg.ipopt.tol == 1e-5
    grid = planning_config_from_dict({"nmpc": {"transcription": "rk4"}}).grid
    assert grid.n_steps == 112 and grid.shift_steps == 10
    # an [nmpc] table without [nmpc.ipopt] takes the IPOPT defaults
    assert nmpc_config_from_dict({"move_cost_bank": 1.0}).ipopt == IpoptOptions()


@pytest.mark.slow  # about 3 s: two NMPCs built
def test_station_comes_from_the_aircraft_unless_the_mission_overrides_it(params):
    big = params.replace(limits=dataclasses.replace(params.limits, station_radius=5000.0, station_radius_hard=5500.0))
    solver = NmpcSolver(big, NmpcConfig())
    assert (solver.station.radius, solver.station.radius_hard) == (5000.0, 5500.0)
    lb, ub = solver.problem.state_bounds()
    assert lb[0] == -5500.0 and ub[1] == 5500.0
    st = planning_config_from_dict({"station": {"radius": 4000.0}}).station.resolve(params)
    assert (st.radius, st.radius_hard) == (4000.0, 4300.0)


@pytest.mark.slow
def test_the_proximal_term_acts_on_warm_solves_only(params, trim, winter, solver):
    """``prox_weight`` leaves cold solves as they were (weight 0 there) and moves a warm solve's
    published objective (eq. 27, reported without the term) by less than 0.01 % here; the move
    slacks, which have no lower bound of their own, still come out at |u_k - u_k-1| >= 0.  The
    published configuration's solver is the module's (a solve keeps no state between calls)."""
    t0, sun = winter
    plain = NmpcSolver(params, NmpcConfig().replace(prox_weight=0.0))
    prox = solver
    assert prox.config == NmpcConfig()
    assert prox.config.prox_weight > 0.0 and prox.nlp.prox and not plain.nlp.prox
    args = (initial_state(params), _u(trim), t0 + 2 * 3600.0, sun)
    c0, c1 = plain.solve(*args), prox.solve(*args)
    assert c0.success and c1.success
    assert c1.iterations == c0.iterations and c1.objective == pytest.approx(c0.objective, rel=1e-9)
    tr = c0.trajectory
    nxt = (tr.states[10], tr.controls[9, :3], tr.times[10], sun)
    w0, w1 = plain.solve(*nxt, warm=c0), prox.solve(*nxt, warm=c0)
    assert w0.success and w1.success and w1.warm_started
    assert w1.objective == pytest.approx(w0.objective, rel=1e-4)
    du = np.abs(np.diff(np.vstack([tr.controls[9:10, :3], w1.trajectory.controls[:, :3]]), axis=0))
    assert np.all(w1.slacks[:, :3] >= du - 1e-6 * np.array([100.0, 0.05, 0.05]))
    assert np.all(w1.slacks[:, :3] >= -1e-9)


# -- the published settings on an aircraft they were not chosen for ---------------------------------
def test_published_settings_are_kept_for_the_published_aircraft_and_fitted_to_the_rc_plane():
    """gcs_planner.nmpc.fit: martin2018 (and the other high-altitude presets) get the published
    configuration itself; ArduPlane SITL's plane gets its airspeed range, energy weights scaled
    with its 0.15 MJ battery and Radau (its phugoid, 4.5 s at 10 m/s, is shorter than the 8 s
    node); a planning file's own values are kept; the surveillance objectives are left alone."""
    from gcs_planner.nmpc.fit import ENERGY_WEIGHTS, fit_to_aircraft, phugoid_period
    from sitl_aircraft.params import load_params

    pub = NmpcConfig()
    for name in ("martin2018", "table1", "martin2018-surveillance"):
        assert fit_to_aircraft(pub, load_params(name)) is pub
    rc = load_params("arduplane-sitl")
    f = fit_to_aircraft(pub, rc)
    ratio = rc.battery.capacity / load_params("martin2018").battery.capacity
    assert (f.v_min, f.v_max, f.transcription) == (10.0, 30.0, "radau")
    for name in ENERGY_WEIGHTS:
        assert getattr(f, name) == pytest.approx(getattr(pub, name) * ratio)
    assert f.objective_scale == pytest.approx(pub.objective_scale / ratio)
    assert fit_to_aircraft(f, rc) is f  # fitting twice changes nothing (a recorded configuration flown again)
    assert phugoid_period(10.0, 9.80665) == pytest.approx(4.53, abs=0.01)
    assert phugoid_period(10.0, 9.80665) < 8.0 < phugoid_period(32.6, 9.80665)
    own = pub.replace(v_min=12.0, transcription="implicit-euler", radius_weight=0.5)
    g = fit_to_aircraft(own, rc)
    assert (g.v_min, g.transcription, g.radius_weight, g.v_max) == (12.0, "implicit-euler", 0.5, 30.0)
    cov = pub.replace(objective="coverage")
    assert fit_to_aircraft(cov, rc) is cov


@pytest.mark.slow  # about 6 s: a cold NMPC for the RC plane
def test_nmpc_plans_the_rc_planes_least_power_orbit():
    """With the fitted settings the NMPC solves for ArduPlane SITL's plane from its LOITER orbit,
    cold and warm, and plans what the aircraft can fly: the least-power orbit at AIRSPEED_MIN on
    the station at h_min, the battery draining at the trim's power (the published settings:
    infeasible from that state; the trapezoid on the 8 s grid: level flight at zero thrust)."""
    from sitl_aircraft.layout import STATE
    from sitl_aircraft.mission import Station, start_utc
    from sitl_aircraft.params import load_params
    from sitl_aircraft.sun import SunTable
    from sitl_aircraft.trim import initial_state

    p = load_params("arduplane-sitl")
    ts = TrimSolver(p)
    tr = ts.min_power_orbit()
    x0 = initial_state(p, ts)
    t0 = start_utc(p, season="winter")
    sun = SunTable.compute(p.site, p.solar, t0 - 3600.0, t0 + 3 * 3600.0)
    solver = NmpcSolver(p, NmpcConfig(), ts, station=Station.of(p, 400.0))
    assert solver.config.transcription == "radau" and solver.config.v_min == 10.0
    sol = solver.solve(x0, np.array([tr.thrust, tr.alpha, tr.bank]), t0, sun)
    assert sol.success, sol.return_status
    for _ in range(2):
        t0 += 80.0
        sol = solver.solve(sol.trajectory.states[10], sol.trajectory.controls[9, :3], t0, sun, warm=sol)
        assert sol.success and sol.warm_started, sol.return_status
    x, u = sol.trajectory.states, sol.trajectory.controls
    assert np.all(x[:, STATE.V] > 10.0 - 1e-3) and np.all(x[:, STATE.V] < 10.5)
    assert np.all(np.abs(x[:, STATE.gamma]) < 0.01) and np.all(np.abs(x[:, STATE.h] - p.limits.h_min) < 5.0)
    assert np.hypot(x[:, STATE.x], x[:, STATE.y]).max() < 405.0
    assert -u[:, 3].mean() == pytest.approx(tr.power, rel=0.05)  # the battery pays the orbit, nothing charges it

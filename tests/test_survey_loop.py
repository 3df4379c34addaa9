"""The surveillance mission in the loop (docs/survey.md "In the loop"): the NMPC's
coverage objective, the autopilot gains per aircraft, the vehicle's origin start, the
``/mission/coverage`` channel, its replay and report; slow: rehearsals of hosseini2013 and of
martin2018-surveillance."""

from __future__ import annotations

import json
import math
import subprocess
import sys

import numpy as np
import pytest

from gcs_planner.log.topics import STATE_TOPIC, CoverageMeter
from gcs_planner.log.writer import Recorder, RecorderError
from gcs_planner.nmpc import NmpcConfig
from gcs_planner.nmpc.config import nmpc_config_from_dict
from gcs_planner.nmpc.problem import NmpcProblem
from gcs_planner.nmpc.solver import NmpcError, NmpcSolver, horizon_nlp
from gcs_planner.nmpc.transcription import make_transcription
from gcs_planner.runs.rehearse import surveillance_nmpc, survey_start
from gcs_planner.tools.report import read_coverage
from sitl_aircraft.guidance import OrbitRef
from sitl_aircraft.integrator import DEFAULT_RATES, ClosedLoop
from sitl_aircraft.layout import STATE
from sitl_aircraft.model import sensor
from sitl_aircraft.params import ConfigError, Gains, load_params, params_from_dict
from sitl_aircraft.sun import SunTable
from sitl_aircraft.trim import TrimSolver
from sitl_aircraft.vehicle import VehicleConfig, vehicle_config_from_dict
from sitl_aircraft.vehicle.physics import Physics, VehicleModel, augmented_state

T0 = 1333267200.0  # 2012-04-01 08:00 UTC = 01:00 local daylight time in San Diego (the seed's start)


@pytest.fixture(scope="module")
def small():
    return load_params("hosseini2013")


# ------------------------------------------------------------------------------ NMPC objective
def test_objective_is_validated_and_needs_a_sensor():
    with pytest.raises(ConfigError, match="nmpc.objective"):
        nmpc_config_from_dict({"objective": "area"})
    with pytest.raises(ConfigError, match="nmpc.coverage_weight"):
        nmpc_config_from_dict({"coverage_weight": -1.0})
    assert NmpcConfig().objective == "energy"
    with pytest.raises(NmpcError, match="needs an aircraft with a sensor"):
        NmpcSolver(load_params("martin2018"), NmpcConfig(objective="coverage"))


def _objective(params, cfg, z, p):
    import casadi as ca

    pb = NmpcProblem(params, cfg)
    h = horizon_nlp(pb, make_transcription(pb))
    return float(ca.Function("f", [h.nlp["x"], h.nlp["p"]], [h.nlp["f"]])(z, h.params(p, z, 0.0)))  # no proximal term


@pytest.mark.slow
def test_coverage_stage_terms_and_their_units(small):
    """The coverage objectives replace eq. (27)'s energy in MJ by dimensionless stage terms:
    coverage_weight x c(h_k) / c_max (c the smoothed eq. 1) and energy_weight x total energy in
    full batteries, summed over the nodes, times objective_scale; the move and radius costs
    are the same."""
    rng = np.random.default_rng(3)
    base = NmpcConfig(v_min=10.0, v_max=25.0)
    pb = NmpcProblem(small, base)
    nlp = horizon_nlp(pb, make_transcription(pb))
    lo, hi = np.where(np.isfinite(nlp.lbx), nlp.lbx, -1.0), np.where(np.isfinite(nlp.ubx), nlp.ubx, 1.0)
    z = lo + rng.uniform(0.1, 0.9, lo.size) * (hi - lo)
    sun = (
        np.full(pb.n + 1, 0.3),
        np.full(pb.n + 1, 1.0),
        np.zeros(pb.n + 1),
        np.full(pb.n + 1, 0.5),
        np.full(pb.n + 1, 400.0),
    )
    p = pb.pack_params(np.array([0, 0, 100.0, 10.0, 0, 0, 1e6]), np.array([2.0, 0.07, 0.0]), sun, 0.0)
    from gcs_planner.nmpc.problem import BLOCK_X

    x = (z * nlp.scale).reshape(pb.n, -1)[:, BLOCK_X]
    h = x[:, STATE.h]
    te = x[:, STATE.E] + small.mass * small.atmosphere.g * h  # h0 = 0
    cov = float(np.sum(sensor.coverage_range(h, small.sensor)) / small.sensor.c_max)
    assert cov > 0
    k = base.objective_scale
    moves = _objective(small, base, z, p) + k * np.sum(te) / 1e6  # the published objective without its energy
    f_cov = _objective(small, base.replace(objective="coverage", coverage_weight=2.0), z, p)
    assert f_cov == pytest.approx(moves - k * 2.0 * cov, rel=1e-9)
    f_both = _objective(small, base.replace(objective="coverage+energy", coverage_weight=2.0, energy_weight=0.3), z, p)
    assert f_both == pytest.approx(moves - k * (2.0 * cov + 0.3 * np.sum(te) / small.battery.capacity), rel=1e-9)
    # the energy objective ignores the coverage weights: the published runs' objective
    assert _objective(small, base.replace(coverage_weight=5.0, energy_weight=3.0), z, p) == _objective(
        small, base, z, p
    )


def test_altitude_bounds_are_the_aircraft_limits(small):
    pb = NmpcProblem(small, surveillance_nmpc(NmpcConfig(), "coverage", small, False))
    lb, ub = pb.state_bounds()
    assert (lb[STATE.h], ub[STATE.h]) == (0.0, 5000.0)
    assert (pb.config.v_min, pb.config.v_max) == (10.0, 25.0)
    big = load_params("martin2018-surveillance")
    assert (
        surveillance_nmpc(NmpcConfig(), "coverage", big, False).v_min == NmpcConfig().v_min
    )  # its speeds are the published ones
    assert (
        surveillance_nmpc(NmpcConfig(v_min=12.0), "coverage", small, True).v_min == 12.0
    )  # a planning file's speeds are kept


@pytest.mark.slow  # about 3.5 s
def test_coverage_objective_climbs_to_the_sensor_by_day(small):
    """At 10:00 local time, from 300 m with the sun up, coverage alone climbs toward the
    sensor's best altitude (500 m) as fast as the power allows (measured: 434 m after the
    15 min horizon)."""
    t0 = T0 + 9 * 3600.0
    sun = SunTable.compute(small.site, small.solar, t0 - 600, t0 + 3600)
    tr = TrimSolver(small).solve(300.0, small.limits.station_radius, V=10.0)
    x0 = np.array([0, 0, 300.0, 10.0, 0, 0, 0.8 * small.battery.capacity])
    u0 = np.array([tr.thrust, tr.alpha, tr.bank])
    cov = NmpcSolver(small, surveillance_nmpc(NmpcConfig(), "coverage", small, False)).solve(x0, u0, t0, sun)
    assert cov.success, cov.return_status
    h = cov.trajectory.states[:, STATE.h]
    assert h[-1] > 400.0 and np.all(h <= 500.0 + 5.0)
    c = sensor.coverage_range_exact(h, small.sensor)
    assert c[-1] > 0.8 * small.sensor.c_max


# ------------------------------------------------------------------------------ gains
def test_gains_per_aircraft():
    assert load_params("martin2018").gains == Gains()
    g = load_params("hosseini2013").gains
    assert (g.k_gamma, g.k_h) == (0.05, 2e-3)
    with pytest.raises(ConfigError, match="gains.k_phi"):
        params_from_dict({**_dict("martin2018"), "gains": {"k_phi": 1.0}})
    with pytest.raises(ConfigError, match="gains.k_gamma"):
        params_from_dict({**_dict("martin2018"), "gains": {"k_gamma": -1.0}})


def _dict(name):
    from sitl_aircraft.params import params_to_dict

    return params_to_dict(load_params(name))


def test_small_aircraft_holds_its_orbit_with_its_gains_not_the_defaults(small):
    """The vehicle's closed loop at 1 s flies the aircraft's gains: the small aircraft's own hold
    a 100 m orbit, the high-altitude aircraft's defaults (k_gamma = 0.5) oscillate."""
    import casadi as ca

    n = 600
    sun = SunTable.compute(small.site, small.solar, T0 - 100, T0 + n + 100)
    cols = ca.DM(np.vstack(list(sun.sample(T0 + np.arange(n)))))
    swing = {}
    for name, p in (("own", small), ("default", small.replace(gains=Gains()))):
        tr = TrimSolver(p).solve(100.0, 3000.0, V=10.0)
        xa = augmented_state(np.array([0, -3000.0, 100.0, 10.0, 0, 0, p.battery.initial_energy]), tr)
        xs, _ = ClosedLoop(p, 1.0, DEFAULT_RATES).orbit(
            xa, OrbitRef(10.0, 0.0, 100.0, 1.0, 3000.0, tr.thrust, tr.alpha, tr.bank), cols, np.zeros((2, n))
        )
        swing[name] = float(np.degrees(np.abs(xs[STATE.gamma, 60:])).max())
    assert swing["own"] < 0.5
    assert swing["default"] > 3.0


# ------------------------------------------------------------------------------ start state
def test_vehicle_starts_at_the_origin(small):
    cfg = vehicle_config_from_dict(
        {"aircraft": "hosseini2013", "start": {"position": "origin", "speed": 10.0, "heading_deg": 90.0}}
    )
    ph = Physics(VehicleModel(cfg), T0, 10)
    x = ph.xa[:7]
    assert x[STATE.x] == x[STATE.y] == 0.0 and x[STATE.h] == 0.0
    assert x[STATE.V] == pytest.approx(10.0) and x[STATE.psi] == pytest.approx(math.pi / 2)
    assert ph.xa[8] == pytest.approx(TrimSolver(small).solve(0.0, small.limits.station_radius, V=10.0).alpha, abs=1e-6)
    assert VehicleConfig().start.position == "orbit"
    with pytest.raises(ConfigError, match="start.position"):
        vehicle_config_from_dict({"start": {"position": "home"}})


def test_surveillance_rehearsal_of_an_aircraft_without_sensor_is_refused_in_one_line(tmp_path):
    out = subprocess.run(
        [
            sys.executable,
            "-m",
            "gcs_planner.cli",
            "rehearse",
            "--aircraft",
            "martin2018",
            "--objective",
            "coverage",
            "--hours",
            "0.1",
            "--out",
            str(tmp_path),
            "--quiet",
        ],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert out.returncode == 2
    assert out.stderr.strip().count("\n") == 0 and "needs an aircraft with a [sensor]" in out.stderr


def test_survey_start_is_the_seeds():
    assert survey_start(load_params("hosseini2013")) == "2012-04-01T08:00:00"


# ------------------------------------------------------------------------------ the channel
def test_coverage_meter_integrates_eq_13(small):
    m = CoverageMeter(small.sensor)
    assert m.feed(0.0, 0.0).C_ms == 0.0
    r = m.feed(10.0, 500.0)
    assert r.c_m == pytest.approx(small.sensor.c_max)
    assert r.C_ms == pytest.approx(0.5 * small.sensor.c_max * 10.0)
    assert m.feed(10.0, 500.0).C_ms == r.C_ms  # a repeated state adds nothing
    assert m.feed(20.0, 900.0).c_m == 0.0  # above h_0: none
    assert m.C_ms == pytest.approx(small.sensor.c_max * 10.0) and r.C_kms == r.C_ms / 1e3


def test_recorder_writes_coverage_with_the_states(small, tmp_path):
    path = tmp_path / "c.mcap"
    with Recorder(path) as rec:
        with pytest.raises(RecorderError, match="no sensor"):
            rec.meter_coverage(load_params("martin2018").sensor)
        rec.meter_coverage(small.sensor)
        for k in range(5):
            rec.write(STATE_TOPIC, {"t": T0 + k, "x": 0.0, "y": 0.0, "h": 100.0 * k, "V": 10.0}, T0 + k)
        c = sensor.coverage_range_exact(100.0 * np.arange(5), small.sensor)
        assert rec.coverage_kms == pytest.approx(float(np.sum(0.5 * (c[1:] + c[:-1]))) / 1e3)  # 1 s apart
    cov = read_coverage(path)
    assert cov is not None and len(cov.t) == 5
    assert cov.C_kms[-1] == pytest.approx(rec.coverage_kms)
    assert cov.c_m[2] == pytest.approx(200.0 * math.tan(math.radians(30.0)))


# ------------------------------------------------------------------------------ in the loop
def _rehearse_cli(tmp_path, *args):
    out = subprocess.run(
        [sys.executable, "-m", "gcs_planner.cli", "rehearse", *args, "--out", str(tmp_path), "--json", "--quiet"],
        capture_output=True,
        text=True,
        timeout=1500,
    )
    assert out.returncode == 0, out.stderr[-2000:]
    return json.loads(out.stdout)


def _rehearse_here(capsys, tmp_path, *args):
    """The same command in this process (the vehicle and the solver in their own)."""
    from gcs_planner.cli import main

    capsys.readouterr()
    code = main(["rehearse", *args, "--out", str(tmp_path), "--json", "--quiet"])
    out, err = capsys.readouterr()
    assert code == 0, err[-2000:]
    return json.loads(out)


@pytest.mark.slow
def test_two_hour_surveillance_rehearsal_of_the_small_aircraft(tmp_path):
    """`rehearse --aircraft hosseini2013 --objective coverage+energy` at the seed's site and
    start (San Diego, 2012-04-01 01:00 UTC-7) from the origin at z = 0: exit 0, every plan
    flown, the coverage on its own channel, in the summary, the report and the replay."""
    s = _rehearse_cli(tmp_path, "--aircraft", "hosseini2013", "--objective", "coverage+energy", "--hours", "2")
    assert s["t_start_utc"] == "2012-04-01T08:00:00Z" and s["objective"] == "coverage+energy"
    assert s["hours"] == pytest.approx(2.0)
    assert s["n_unrecovered"] == 0 and s["plans_flown"] >= 80 and s["failsafe_share"] == 0.0
    assert s["coverage_kms"] > 0.0
    cov = read_coverage(s["mcap"])
    assert cov is not None and len(cov.t) > 7000
    assert cov.C_kms[-1] == pytest.approx(s["coverage_kms"])
    assert (s["latitude_deg"], s["longitude_deg"], s["utc_offset_h"]) == (32.7157, -117.1611, -7.0)
    from gcs_planner.tools.report import make_report

    make_report([s["mcap"]], tmp_path / "report")
    md = (tmp_path / "report" / "summary.md").read_text()
    assert "## Coverage" in md and f"{s['coverage_kms']:.1f}" in md
    from gcs_planner.tools.replay import replay_rerun

    rrd = replay_rerun(s["mcap"], tmp_path / "r.rrd", progress=False)
    assert rrd is not None and rrd.stat().st_size > 0


@pytest.mark.slow
def test_surveillance_rehearsal_of_the_high_altitude_aircraft(tmp_path, capsys):
    """martin2018 with the example sensor (docs/survey.md): a short coverage+energy rehearsal
    from the origin at the winter dawn (in this process: the small aircraft's runs the command)."""
    s = _rehearse_here(
        capsys,
        tmp_path,
        "--aircraft",
        "martin2018-surveillance",
        "--objective",
        "coverage+energy",
        "--season",
        "winter",
        "--hours",
        "0.25",
    )
    assert s["season"] == "winter" and s["objective"] == "coverage+energy"
    assert s["n_unrecovered"] == 0 and s["plans_flown"] >= 10 and s["failsafe_share"] == 0.0
    assert s["coverage_kms"] > 0.0
    assert read_coverage(s["mcap"]) is not None


@pytest.mark.slow
def test_energy_rehearsal_records_no_coverage(tmp_path, capsys):
    s = _rehearse_here(capsys, tmp_path, "--aircraft", "martin2018-surveillance", "--hours", "0.1")
    assert s["coverage_kms"] is None and s["objective"] == "energy"
    assert read_coverage(s["mcap"]) is None

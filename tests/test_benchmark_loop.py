"""The plain loop the benchmark measures the rehearsal against, and the benchmark's verdict."""

from __future__ import annotations

import numpy as np
import pytest

from gcs_planner.benchmark import TARGET_E_END_MJ, TARGET_P95_S, TARGET_RATIO, TARGET_RATIO_WARM, verdict
from gcs_planner.nmpc import NmpcConfig
from gcs_planner.nmpc.plain_loop import plain_day
from gcs_planner.nmpc.problem import NmpcProblem
from gcs_planner.nmpc.solver import horizon_nlp
from gcs_planner.nmpc.transcription import make_transcription
from sitl_aircraft.mission import Station, TimingGrid, dawn_utc, season
from sitl_aircraft.sun import SunTable
from sitl_aircraft.trim import TrimSolver, initial_state


@pytest.mark.slow
def test_the_plain_loop_solves_the_products_nlp(params, published_nmpc):
    """Same problem: the plain loop's NLP (horizon_nlp) solved by a bare nlpsol from the trim
    orbit reaches the objective of NmpcSolver's cold solve from the same state (the product
    stops at IPOPT's acceptable level: within 0.05 of a -42 objective, 0.1 %)."""
    import casadi as ca

    cfg = NmpcConfig()
    pb = NmpcProblem(params, cfg, TimingGrid(), Station.of(params))
    tr = make_transcription(pb)
    nlp = horizon_nlp(pb, tr)
    t0 = dawn_utc(season("winter"), params.site) + 3 * 3600.0
    sun = SunTable.compute(params.site, params.solar, t0 - 3600.0, t0 + 3 * 3600.0)
    trim = TrimSolver(params)
    x0 = initial_state(params, trim)
    m = trim.min_power_orbit()
    u_prev = np.array([m.thrust, m.alpha, m.bank])
    assert published_nmpc.config == cfg  # NmpcSolver(params, cfg), conftest.py's
    product = published_nmpc.solve(x0, u_prev, t0, sun)
    assert product.success
    sn = np.vstack(list(sun.sample(t0 + 8.0 * np.arange(pb.n + 1))))
    bare = ca.nlpsol(
        "bare",
        "ipopt",
        nlp.nlp,
        {"expand": True, "print_time": False, "ipopt.sb": "yes", "ipopt.print_level": 0, "ipopt.tol": 1e-6},
    )
    from gcs_planner.nmpc.warmstart import OrbitGuess

    w = OrbitGuess(pb, trim).guess(x0, t0, sun, u_prev, tr).w
    z0 = np.clip(w.ravel() / nlp.scale, nlp.lbx, nlp.ubx)
    r = bare(
        x0=z0,
        p=nlp.params(
            pb.pack_params(x0, u_prev, tuple(sn), params.limits.h_min), z0, 0.0
        ),  # a cold solve: no proximal term
        lbx=nlp.lbx,
        ubx=nlp.ubx,
        lbg=nlp.lbg,
        ubg=nlp.ubg,
    )
    assert bare.stats()["success"]
    assert float(r["f"]) == pytest.approx(product.objective, abs=0.05)


@pytest.mark.slow
@pytest.mark.parametrize("warm", [False, True], ids=["plain", "warm-started"])
def test_plain_loop_flies_and_times_each_solve(params, warm):
    r = plain_day("winter", 0.1, params=params, warm=warm)  # 5 periods of 80 s
    s = r.summary()
    assert s["n_solves"] == 5 and s["n_failed"] == 0
    assert r.solve_s.shape == (5,) and np.all(r.solve_s > 0) and s["wall_s"] > s["solve_s_total"]
    # the dawn battery (20 % of the capacity, Table 10) less 400 s of level flight at ~2.9 kW (1.2 MJ)
    e0 = params.battery.initial_energy / 1e6
    assert e0 - 1.5 < s["E_end_MJ"] < e0 - 0.8
    if warm:  # the shifted primal and dual values: a warm solve takes far fewer iterations than the cold first
        assert r.iterations[1:].max() < 0.5 * r.iterations[0], r.iterations


def _summary(**over):
    s = {"n_unrecovered": 0, "interrupted": False, "aborted": None, "solve_s_p95": 0.1, "E_end_MJ": 33.7}
    s.update(over)
    return s


def test_verdict_names_each_missed_target():
    assert all(verdict(_summary(), 0.5, "winter", 24.0).values())
    assert verdict(_summary(), TARGET_RATIO + 0.01, "winter", 24.0)["ratio"] is False
    # the warm-started plain loop's ratio, held to its own target when flown
    assert verdict(_summary(), 0.5, "winter", 24.0, TARGET_RATIO_WARM - 0.01)["ratio_warm"] is True
    assert verdict(_summary(), 0.5, "winter", 24.0, TARGET_RATIO_WARM + 0.01)["ratio_warm"] is False
    assert verdict(_summary(solve_s_p95=TARGET_P95_S + 0.001), 0.5, "winter", 24.0)["solve_p95"] is False
    assert verdict(_summary(E_end_MJ=TARGET_E_END_MJ - 0.01), 0.5, "winter", 24.0)["E_end"] is False
    assert verdict(_summary(n_unrecovered=1), 0.5, "winter", 24.0)["no_unrecovered_failure"] is False
    # no plain loop: no ratio; not the whole winter day: no energy target
    assert set(verdict(_summary(), None, "summer", 2.0)) == {"no_unrecovered_failure", "solve_p95"}

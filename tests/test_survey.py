"""``gcs-planner survey``: the surveillance mission of Hosseini & Mesbahi 2013 (eqs. 13-17)."""

from __future__ import annotations

import json

import casadi as ca
import numpy as np
import pytest

from gcs_planner.cli import main
from gcs_planner.survey import nlp
from gcs_planner.survey.cli import node_times, run_survey
from gcs_planner.survey.mission import (
    InfeasibleAircraft,
    Mission,
    check_balances,
    mission_times,
)
from sitl_aircraft.params import apply_overrides, load_params
from sitl_aircraft.sun import SunTable


@pytest.fixture(scope="module")
def setup():
    p = load_params("hosseini2013")
    m = Mission()
    t0, t1 = mission_times(p, m)
    return p, m, t0, t1, SunTable.compute(p.site, p.solar, t0 - 120.0, t1 + 120.0)


def test_mission_clock(setup):
    _, _, t0, t1, _ = setup
    # 01:00 PDT (UTC-7) on 2012-04-01 is 08:00 UTC; the mission ends at 24:00 local
    assert t0 == pytest.approx(1333267200.0) and t1 - t0 == 23 * 3600.0
    t = node_times(t0, t1, None, None)
    assert len(t) == 24 and np.allclose(np.diff(t), 3600.0)
    assert len(node_times(t0, t1, None, 300.0)) == 277


def test_printed_preset_refused_naming_the_balance(capsys):
    assert main(["survey", "--aircraft", "hosseini2013-printed", "--json"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "power balance cannot close" in err and "C_L = 4.29" in err
    assert "Traceback" not in err and "IPOPT" not in err


@pytest.mark.parametrize(
    "over, balance",
    [
        ({"mass": 40.0, "limits.alpha_max_deg": 2.0}, "lift"),
        ({"aero.cd0": 0.021}, "energy"),  # night flight at z = 0 needs more than the 30 W limit
        ({"battery.initial_soc": 0.6}, "energy"),  # the first night drains more than 0.35 SOC
    ],
)
def test_balances_named(setup, over, balance):
    p, m, t0, t1, sun = setup
    with pytest.raises(InfeasibleAircraft) as exc:
        check_balances(apply_overrides(p, over), m, sun, t0, t1)
    assert exc.value.balance == balance and f"{balance} balance cannot close" in str(exc.value)
    assert check_balances(p, m, sun, t0, t1).power == pytest.approx(29.92, abs=0.01)  # the fitting preset flies


@pytest.mark.parametrize(
    "argv, words",
    [
        (["--nodes", "1"], "--nodes 1 is out of range"),
        (["--date", "1999-04-01"], "2000..2099"),
        (["--date", "April"], "YYYY-MM-DD"),
        (["--aircraft", "martin2018"], "has no sensor"),
        (["--aircraft", "nosuch"], "no preset or file"),
    ],
)
def test_bad_input_one_line(capsys, argv, words):
    assert main(["survey", *argv]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and words in err


def test_bad_dt_is_a_usage_error(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["survey", "--dt", "5"])
    assert exc.value.code == 2 and "--dt 5 is out of range" in capsys.readouterr().err


def test_energy_height_cannot_create_energy(setup):
    """Without thrust the energy height of an interval can only fall, whatever the speed, path
    angle, angle of attack and bank do (no zig-zag leak): with x1 = x0 the H defect is
    -dt dH/dt > 0."""
    p, m, _, _, _ = setup
    frac = nlp.sub_points(60.0)
    fi = nlp._interval_function(p, m, frac)
    rng = np.random.default_rng(3)
    for _ in range(200):
        x0 = np.array([0.0, 0.0, rng.uniform(0, 3000), rng.uniform(10, 25), rng.uniform(-5, 5), 6e5, 0.0])
        x1 = x0.copy()
        x1[nlp.NODE.index("V")] = rng.uniform(10, 25)
        x1[nlp.NODE.index("h")] = x0[2] - (x1[3] ** 2 - x0[3] ** 2) / (2 * p.atmosphere.g)  # same H at both nodes
        u = np.array([0.0, rng.uniform(-0.07, 0.2), rng.uniform(-0.5, 0.5), rng.uniform(-0.14, 0.14), 0.0])
        d = np.asarray(fi(x0, x1, u, ca.DM(np.tile([[0.0], [0.0], [1.0], [0.0], [1.0]], len(frac))), 60.0)[0]).ravel()
        assert d[nlp.NODE.index("V")] > 0.0  # H1 - H0 - dt dH/dt > 0 with H1 = H0: dH/dt < 0


#: The command line of :func:`coverage_cli` after ``gcs-planner`` (``--out DIR`` follows).
COVERAGE_CLI = ("survey", "--objective", "coverage", "--dt", "3600", "--json")


@pytest.fixture(scope="module")
def coverage_cli(setup, tmp_path_factory):
    """``gcs-planner survey --objective coverage --dt 3600 --json --out DIR`` once, in this
    process: its exit status, its JSON, DIR, and what ``run_survey`` returned to it (the summary
    as returned, before the command adds its figures).  That is the solve of the hourly nodes
    (``run_survey(p, Mission(), "coverage", node_times(t0, t1, None, None))``: the same
    arguments, checked here; the same plan and audit to the bit), so :func:`hourly` takes it."""
    import contextlib
    import io

    import gcs_planner.survey.cli as survey_cli

    p, m, t0, t1, _ = setup
    real, calls = survey_cli.run_survey, []

    def kept(*args, **kwargs):
        plan, aud, sun, s = real(*args, **kwargs)
        calls.append((args, kwargs, (plan, aud, sun, dict(s))))
        return plan, aud, sun, s

    out = tmp_path_factory.mktemp("survey-coverage")
    with pytest.MonkeyPatch.context() as mp, contextlib.redirect_stdout(io.StringIO()) as stdout:
        mp.setattr(survey_cli, "run_survey", kept)
        code = main([*COVERAGE_CLI, "--out", str(out)])
    [(args, kwargs, ret)] = calls
    hourly_args = (p, m, "coverage", node_times(t0, t1, None, None), nlp.DEFAULT_SOC_WEIGHT, 290.0)
    assert not kwargs and len(args) == len(hourly_args) and np.array_equal(args[3], hourly_args[3])
    assert all(a == b for k, (a, b) in enumerate(zip(args, hourly_args)) if k != 3), args
    return {"code": code, "json": stdout.getvalue(), "out": out, "run": ret}


@pytest.fixture(scope="module")
def hourly(setup, coverage_cli):
    p, m, t0, t1, _ = setup
    t = node_times(t0, t1, None, None)
    return {
        obj: coverage_cli["run"] if obj == "coverage" else run_survey(p, m, obj, t) for obj in nlp.OBJECTIVES
    }  # the coverage solve is the command line's (coverage_cli)


def _flown_as_planned(cov_run, both_run) -> None:
    """The audit's checks: the plans flown again at 1 s (docs/survey.md, "The audit"); on the 300 s
    grid: benchmarks/bench_survey.py."""
    (_, cov_aud, _, cov), (_, aud, _, both) = cov_run, both_run
    assert abs(both["audit_SOC_end"] - both["SOC_end"]) <= 0.02
    # coverage alone leaves the final SOC open: the plan may burn surplus the 1 s truth stores
    assert cov["audit_SOC_end"] >= cov["SOC_end"] - 0.02
    assert both["closure_m"] < 500.0 and abs(both["audit_C_kms"] / both["C_kms"] - 1.0) < 0.03
    assert aud.states[:, 3].min() > 9.0 and cov_aud.states[:, 3].min() > 9.0


@pytest.mark.slow
def test_hourly_nodes_both_objectives(hourly):
    cov, both = hourly["coverage"][3], hourly["coverage+energy"][3]
    for s in (cov, both):
        assert s["success"] and s["solve_s"] < 300.0
        assert s["V_min_mps"] >= 10.0 - 1e-6 and s["V_max_mps"] <= 25.0 + 1e-6
        assert 0.25 - 1e-6 <= s["SOC_end"] <= 0.9 + 1e-6
    # the seed's qualitative result: a clearly higher SOC at nearly the same coverage
    assert both["SOC_end"] > cov["SOC_end"] + 0.1
    assert abs(both["C_kms"] - cov["C_kms"]) < 0.02 * cov["C_kms"]
    # and within 10 % of the seed's coverage (16226 / 16372 km*s)
    assert abs(both["C_kms"] / 16372.0 - 1.0) < 0.10
    _flown_as_planned(hourly["coverage"], hourly["coverage+energy"])


@pytest.mark.slow
def test_cli_json_and_figures(coverage_cli):
    code, tmp_path = coverage_cli["code"], coverage_cli["out"]  # main([*COVERAGE_CLI, "--out", str(tmp_path)])
    s = json.loads(coverage_cli["json"])
    assert code == 0
    for key in (
        "C_kms",
        "SOC_end",
        "z_max_m",
        "V_min_mps",
        "V_max_mps",
        "closure_m",
        "audit_SOC_end",
        "status",
        "solve_s",
    ):
        assert key in s
    assert s["SOC_end_determined"] is False and s["C_kms"] == pytest.approx(s["C_ms"] / 1e3)
    assert len(s["figures"]) == 5 and all((tmp_path / f.split("/")[-1]).stat().st_size > 10000 for f in s["figures"])

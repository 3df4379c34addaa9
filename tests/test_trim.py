"""Minimum-power trim, paper eq. (28), against docs/reference.md, "Minimum-power trim" (the published runs)."""

from __future__ import annotations

import json
import math

import pytest

from gcs_planner.cli import main
from sitl_aircraft.model import flight_rates
from sitl_aircraft.model.dynamics import ModelConstants
from sitl_aircraft.trim import TrimError, TrimSolver


def test_trim_matches_published_run(params):
    tr = TrimSolver(params).min_power_orbit()
    assert tr.V == pytest.approx(32.589, abs=0.05)
    assert tr.thrust == pytest.approx(74.42, abs=0.2)
    assert tr.alpha == pytest.approx(0.06826, abs=0.0005)
    assert tr.bank == pytest.approx(0.03608, abs=0.0002)
    assert tr.power == pytest.approx(2863.3, abs=3.0)
    assert tr.reynolds == pytest.approx(3.739e5, rel=1e-3)
    assert tr.rho == pytest.approx(0.11534, abs=1e-5)


def test_trim_is_an_equilibrium(params):
    tr = TrimSolver(params).min_power_orbit()
    r = flight_rates(tr.h, tr.V, 0.0, 0.0, tr.thrust, tr.alpha, tr.bank, params, ModelConstants.of(params).mu)
    assert abs(r.v_dot) < 1e-9 and abs(r.gamma_dot) < 1e-9
    assert r.psi_dot * tr.radius == pytest.approx(tr.V, rel=1e-9)


def test_glide_and_climb_trims(params):
    s = TrimSolver(params)
    lv = s.min_power_orbit()
    glide = s.solve(lv.h, lv.radius, V=lv.V, thrust=params.limits.thrust_min, gamma=None)
    # shallowest zero-power glide: sin(gamma) = -(T_level - T_min) / (m g) (Sec. II.D)
    expected = -math.asin((lv.thrust - params.limits.thrust_min) / (params.mass * params.atmosphere.g))
    assert glide.gamma == pytest.approx(expected, abs=2e-4)
    climb = s.solve(lv.h, lv.radius, V=lv.V, gamma=math.radians(2.0))
    assert climb.power > lv.power + params.mass * params.atmosphere.g * lv.V * math.sin(math.radians(2.0)) * 0.9


def test_impossible_trim_raises(params):
    with pytest.raises(TrimError, match="no steady flight"):
        TrimSolver(params).solve(18288.0, 50.0)  # 50 m circle needs far more than 5 deg bank


def test_table1_preset_differs(params):
    """With the printed Table 1 (213 kg, 1.58 m prop) the trim is not Table 10's."""
    from sitl_aircraft.params import load_params

    tr = TrimSolver(load_params("table1")).min_power_orbit()
    assert abs(tr.thrust - 74.42) > 5.0


def test_cli_trim_json(capsys):
    assert main(["trim", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    for key in ("V_mps", "thrust_N", "alpha_rad", "bank_rad", "power_W"):
        assert isinstance(out[key], float)
    assert out["power_W"] == pytest.approx(2863.3, abs=3.0)


def test_cli_config_error(capsys, tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text('base = "martin2018"\nwingspan = 42\n')
    assert main(["trim", "--aircraft", str(bad)]) == 2
    assert "wingspan" in capsys.readouterr().err

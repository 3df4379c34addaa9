"""The paper's two baselines (Sec. II.C, II.D) against Table 12, flown with the truth model."""

from __future__ import annotations

import json

import numpy as np
import pytest

from gcs_planner.cli import main

TABLE12_MJ = {  # end-of-day battery energy, paper Table 12 (docs/reference.md, "Published results")
    "winter": {"orbit": 19.84, "state-machine": 19.91},
    "spring": {"orbit": 45.18, "state-machine": 56.56},
    "summer": {"orbit": 69.03, "state-machine": 79.38},
    "fall": {"orbit": 45.19, "state-machine": 56.20},
}
TOLERANCE = {"orbit": 0.02, "state-machine": 0.05}


#: Winter in the fast lane, the other seasons in the full suite.
SEASONS = [s if s == "winter" else pytest.param(s, marks=pytest.mark.slow) for s in TABLE12_MJ]


@pytest.mark.parametrize("season_name", SEASONS)
@pytest.mark.parametrize("kind", ["orbit", "state-machine"])
def test_end_of_day_battery_matches_table12(flown, season_name, kind):
    e_end = flown[(season_name, kind)].summary()["E_end_MJ"]
    assert e_end == pytest.approx(TABLE12_MJ[season_name][kind], rel=TOLERANCE[kind])


@pytest.mark.parametrize("season_name", SEASONS)
def test_state_machine_at_least_orbit(flown, season_name):
    sm = flown[(season_name, "state-machine")].summary()["E_end_MJ"]
    orbit = flown[(season_name, "orbit")].summary()["E_end_MJ"]
    assert sm >= orbit * 0.995


@pytest.mark.parametrize("season_name", SEASONS)
def test_physical_bounds(flown, params, season_name):
    for res in (flown[(season_name, "orbit")], flown[(season_name, "state-machine")]):
        assert np.all(res.battery <= params.battery.capacity)
        assert np.all(res.battery >= 0.0)
        assert np.all(res.states[:, 2] >= params.limits.h_min - 10.0)
        assert np.all(res.states[:, 2] <= params.limits.h_max + 20.0)
        assert np.all(np.hypot(res.states[:, 0], res.states[:, 1]) < 3030.0)
        assert np.all(res.p_battery <= params.battery.charge_limit + 1e-6)


@pytest.mark.slow  # about 2-3 s: a whole orbit day
def test_orbit_is_steady(flown):
    res = flown[("winter", "orbit")]
    assert np.ptp(res.states[:, 2]) < 1.0
    assert np.ptp(res.states[:, 3]) < 0.05


@pytest.mark.slow
def test_state_machine_stages_in_order(flown):
    res = flown[("summer", "state-machine")]
    assert np.all(np.diff(res.stage) >= 0)
    assert set(np.unique(res.stage)) == {1, 2, 3, 4, 5}
    assert res.summary()["h_max_m"] > 24000.0


def test_cli_baseline_json(capsys):
    assert main(["baseline", "--season", "winter", "--kind", "orbit", "--hours", "2", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    for key in ("E_end_MJ", "E_max_MJ", "TE_end_MJ", "h_max_m", "wall_s"):
        assert isinstance(out[key], float)

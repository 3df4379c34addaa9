"""The day optimum in a wind (``optimize-day --wind``): the day NLP's ground track is carried by
the wind at every node as the NMPC's and the truth's are, its re-simulation flies the same wind
on the 1 s truth."""

from __future__ import annotations

import json
import math
import pathlib

import numpy as np
import pytest

from gcs_planner.cli import main
from gcs_planner.dayopt.optimize import _node_winds, optimize_day
from gcs_planner.dayopt.resim import resimulate
from sitl_aircraft.layout import STATE
from sitl_aircraft.mission import SEASONS, Station, dawn_utc
from sitl_aircraft.params import load_params
from sitl_aircraft.trim import initial_state
from sitl_aircraft.wind import parse_wind

P = load_params()
STATION = Station.of(P)
T0 = dawn_utc(SEASONS["winter"], P.site)


@pytest.fixture(scope="module")
def windy():
    """An hour from the winter dawn at 16 then 8 s nodes in 10 m/s from the west."""
    wind = parse_wind("10@270")
    return optimize_day(P, STATION, T0, initial_state(P), hours=1.0, grids=(16.0, 8.0), wind=wind), wind


def test_the_node_winds_are_the_field_at_each_nodes_altitude_and_time(tmp_path: pathlib.Path) -> None:
    table = tmp_path / "shear.csv"
    table.write_text("altitude_m,speed_mps,from_deg\n15000,4,270\n25000,24,270\n")
    w = _node_winds(parse_wind(str(table)), np.array([0.0, 60.0, 120.0]), np.array([15000.0, 20000.0, 25000.0]))
    assert w.shape == (2, 3) and np.allclose(w[0], 0.0, atol=1e-9) and np.allclose(w[1], [4.0, 14.0, 24.0])
    assert _node_winds(None, np.zeros(3), np.zeros(3)) is None
    assert _node_winds(parse_wind("calm"), np.zeros(3), np.zeros(3)) is None


@pytest.mark.slow  # the module's 1 h optimum in a wind, about 20 s
def test_a_windy_day_keeps_the_station(windy) -> None:
    opt, _ = windy
    assert opt.final.success, opt.final.status
    st = opt.states
    assert np.hypot(st[:, STATE.x], st[:, STATE.y]).max() <= STATION.radius_hard + 1.0
    assert opt.summary()["wind"] == "10@270"


@pytest.mark.slow
def test_the_windy_solution_obeys_the_wind_in_its_dynamics(windy) -> None:
    """Between nodes the ground track moves by the air-relative velocity plus the wind: the
    east displacement summed over the span is the air's plus 10 m/s x 1 h (implicit Euler: the
    rates at the right node), to a metre."""
    opt, _ = windy
    st, dt = opt.states, opt.final.dt
    h, v, gam, psi = (st[1:, i] for i in (STATE.h, STATE.V, STATE.gamma, STATE.psi))
    east_air = np.sum(dt * v * np.cos(gam) * np.sin(psi))
    north_air = np.sum(dt * v * np.cos(gam) * np.cos(psi))
    assert st[-1, STATE.y] - st[0, STATE.y] == pytest.approx(east_air + 10.0 * 3600.0, abs=1.0)
    assert st[-1, STATE.x] - st[0, STATE.x] == pytest.approx(north_air, abs=1.0)


@pytest.mark.slow
def test_the_resimulation_flies_the_same_wind(windy) -> None:
    """Flown by the autopilot on the 1 s truth in the same wind, the plan is tracked closer
    than the same plan flown in still air (the wind is in it, and in the truth the resimulation
    flies).  Open loop, the autopilot does not hold a windy optimum on its station (2 h in
    10 m/s: 4.2 km at most from the centre, 1.4 km behind the plan; docs/design.md,
    "Day optimum"): flying it by feedback is the remaining work."""
    opt, wind = windy
    plan = opt.trajectory()
    in_wind = resimulate(P, plan, opt.sun, wind=wind).summary(plan)
    still = resimulate(P, plan, opt.sun).summary(plan)
    assert math.isfinite(in_wind["E_end_MJ"]) and math.isfinite(still["E_end_MJ"])
    assert still["track_err_m_max"] > in_wind["track_err_m_max"]


def test_the_command_line_takes_the_wind(capsys: pytest.CaptureFixture[str]) -> None:
    code = main(["optimize-day", "--hours", "0.5", "--grids", "60", "--seed", "baseline", "--wind", "8@0", "--json"])
    s = json.loads(capsys.readouterr().out)
    assert code == 0 and s["wind"] == "8@0" and math.isfinite(s["resim_E_end_MJ"])
    assert main(["optimize-day", "--hours", "1", "--wind", "fast@west"]) == 2
    assert "wind" in capsys.readouterr().err

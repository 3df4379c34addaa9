"""The day optimum as a planner in the loop (``--planner day-optimal``)."""

from __future__ import annotations

import numpy as np
import pytest

from gcs_planner.dayopt.planner import DayOptimalPlanner
from gcs_planner.planners import PLANNERS
from gcs_planner.runs.planners import make_planner
from gcs_planner.runs.standalone import nmpc_seed, run_day
from sitl_aircraft.layout import STATE


def test_day_optimal_is_a_planner_and_needs_the_runs_end(params):
    from sitl_aircraft.mission import dawn_utc, season
    from sitl_aircraft.sun import SunTable

    assert "day-optimal" in PLANNERS
    t0 = dawn_utc(season("winter"), params.site)
    sun = SunTable.compute(params.site, params.solar, t0, t0 + 7200.0)
    with pytest.raises(ValueError, match="run's end"):
        make_planner("day-optimal", params, sun, fly_seed=nmpc_seed)
    with pytest.raises(ValueError, match="seed flyer"):
        make_planner("day-optimal", params, sun, t_end=sun.t[0] + 3600.0)
    planner = make_planner("day-optimal", params, sun, t_end=sun.t[0] + 3600.0, fly_seed=nmpc_seed)
    assert isinstance(planner, DayOptimalPlanner) and planner.fly_seed is nmpc_seed


@pytest.mark.slow
def test_day_optimal_in_the_loop_resolves_and_flies_its_plan(params, monkeypatch, published_nmpc):
    """40 min from the winter dawn, re-solved every 20 min: two day solves (the first seeded by
    the NMPC flown over the span, the second from the first, or from the NMPC again when that
    fails; one that fails both ways keeps the first),
    every 80 s period flown from a stored day solution without a failure.  The tracking of a
    plan made up to 20 min earlier may leave the hard radius (3300 m) by a few hundred metres
    (docs/design.md, "Day-optimal planner"): the bound catches worse."""
    import gcs_planner.dayopt.planner as mod

    monkeypatch.setattr(mod, "REPLAN_S", 1200.0)
    # the NMPC run_day builds by default (its config, grid and station; the day-optimal planner
    # does not solve with it): conftest.py's, built once
    r = run_day("winter", 40 / 60, params=params, planner_name="day-optimal", solver=published_nmpc)
    s = r.summary()
    assert s["n_solves"] == 30 and s["n_failed"] == 0
    resolves = [x for x in r.solves if x.iterations > 0]
    assert len(resolves) == 2 and resolves[1].t_start - resolves[0].t_start == 1200.0, [x.status for x in r.solves]
    assert s["max_radius_m"] < 3600.0
    assert np.all(np.isfinite(r.states[:, STATE.E]))

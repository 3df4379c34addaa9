"""One forecast of one case, as the loop makes it every 10 min of vehicle time: its wall time warm,
against the same forecast flown step by step (``SteadyFlyer._fly_steps``, every step's power
model on arrays of one element) in the same run.

For each forecast planner (the NMPC's day, the orbit, the state machine), in calm air and in a
west wind rising with altitude, from a winter state 3 h after dawn at h_min, half charged: the
median of ``REPEAT`` warm forecasts (``gcs_planner.forecast.model.forecast``, through the night
to the morning's lowest battery), and for the baselines the step-by-step flight of the same
steps.  Targets: each forecast at most ``TARGET_S`` warm, and the baselines' blocks at least
``SPEEDUP`` times faster than step by step (the numbers are the same, bit for bit:
tests/test_forecast.py).  Exit status 1 when a target is missed.  Usage::

    .venv/bin/python benchmarks/bench_forecast_steps.py
"""

from __future__ import annotations

import math
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

TARGET_S = 0.1
SPEEDUP = 5.0
REPEAT = 5
PROFILE = "altitude_m,speed_mps,from_deg\n18000,10,270\n20000,15,270\n22000,18,270\n24500,22,270\n"


def _median_s(fn) -> float:  # noqa: ANN001 (a thunk)
    fn()  # warm
    walls = []
    for _ in range(REPEAT):
        tic = time.perf_counter()
        fn()
        walls.append(time.perf_counter() - tic)
    return statistics.median(walls)


def main() -> int:
    from gcs_planner.forecast.model import DEFAULT_CLIMB_DEG, forecast
    from gcs_planner.forecast.steady import SteadyFlyer, WindSteps
    from sitl_aircraft.mission import SEASONS, Station, dawn_utc
    from sitl_aircraft.params import load_params
    from sitl_aircraft.sun import SunTable
    from sitl_aircraft.trim import TrimSolver
    from sitl_aircraft.wind import parse_wind

    p = load_params()
    station = Station.of(p)
    t0 = dawn_utc(SEASONS["winter"], p.site) + 3 * 3600.0
    trim = TrimSolver(p).min_power_orbit()
    x = np.array([station.radius, 0.0, p.limits.h_min, trim.V, 0.0, 0.0, 0.5 * p.battery.capacity])
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "profile.csv"
        path.write_text(PROFILE)
        west = parse_wind(str(path))
    ok = True
    for wind_name, wind in (("calm", None), ("west wind", west)):
        for planner in ("nmpc", "orbit", "state-machine"):
            if planner == "nmpc" and wind is not None:
                continue  # the NMPC's day in a wind steps its batch path
            f = forecast(p, station, t0, x, planner=planner, wind=wind)
            wall = _median_s(lambda: forecast(p, station, t0, x, planner=planner, wind=wind))  # noqa: B023
            line = f"{planner:14s} {wind_name:9s} forecast {wall * 1e3:7.1f} ms ({len(f.t)} steps)"
            good = wall <= TARGET_S
            if planner != "nmpc":
                flyer = SteadyFlyer(p, planner, station, climb_gamma=math.radians(DEFAULT_CLIMB_DEG), dt=60.0)
                n = len(f.t) - 1
                sun = [SunTable.of_days(p.site, p.solar, t0 - 600.0, t0 + n * 60.0 + 600.0)]
                args = (np.array([t0]), np.array([x[2]]), np.array([x[6]]), np.array([x[5]]), np.array([1]))
                winds = [wind] if wind is not None else None

                def blocks() -> None:
                    flyer.fly(*args, np.array([x[2]]), sun, n, winds=winds)  # noqa: B023

                def steps() -> None:
                    ws = WindSteps.of(p, args[0], n, 60.0, winds, station.radius_hard, station.radius)  # noqa: B023
                    flyer._fly_steps(*args, np.array([x[2]]), sun, n, ws)  # noqa: B023

                fast, slow = _median_s(blocks), _median_s(steps)
                good = good and slow / fast >= SPEEDUP
                line += f"; flight {fast * 1e3:6.1f} ms, step by step {slow * 1e3:6.1f} ms ({slow / fast:4.1f}x)"
            ok = ok and good
            print(line + ("  ok" if good else "  MISSED"))
    print(f"targets: at most {TARGET_S * 1e3:g} ms a forecast, {SPEEDUP:g}x step by step: {'met' if ok else 'MISSED'}")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())

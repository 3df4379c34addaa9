"""Speed of operator-side energy planning.

(a) A state-machine forecast from the winter dawn state through the next night, at least 24 h
    (``forecast``, steady orbits):
    wall time of the first call in this process (cold: trim schedule, sun table, imports
    warmed) and of later calls (warm, the median of 5).  Target: warm <= 1 s.
(b) The model-mode sweep of a whole year at 9 latitudes (-40 to 40 deg, every 10 deg: the sun
    rises there every day), 3285 days, state machine, on the local process pool over every core
    (``gcs-planner sweep``'s own code path, results and figures written to a temporary
    directory).  Target: <= 600 s.  Beside it, the same number of days of the 1 s RK4
    baseline (``fly_baseline``), extrapolated from a few days flown here, serial and spread
    over the same number of workers: the speed-up.

Exit status 1 when a target is missed.  Usage::

    .venv/bin/python benchmarks/bench_planning.py [--days 365] [--workers N]
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time

FORECAST_TARGET_S = 1.0
SWEEP_TARGET_S = 600.0
LATITUDES = [-40.0, -30.0, -20.0, -10.0, 0.0, 10.0, 20.0, 30.0, 40.0]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--days", type=int, default=365, help="days of the year swept (default 365)")
    ap.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    ap.add_argument("--baseline-days", type=int, default=3, help="days of the 1 s RK4 baseline flown to extrapolate")
    args = ap.parse_args()

    from gcs_planner.forecast.model import forecast
    from sitl_aircraft.mission import SEASONS, Station, start_utc, sunrise_utc
    from sitl_aircraft.params import apply_overrides, load_params
    from sitl_aircraft.trim import initial_state

    p = load_params()
    station = Station.of(p)
    x0 = initial_state(p)
    t0 = start_utc(p, season="winter")
    tic = time.perf_counter()
    f = forecast(p, station, t0, x0, planner="state-machine", hours=24.0)
    cold = time.perf_counter() - tic
    warm_runs = []
    for _ in range(5):
        tic = time.perf_counter()
        forecast(p, station, t0, x0, planner="state-machine", hours=24.0)
        warm_runs.append(time.perf_counter() - tic)
    warm = statistics.median(warm_runs)
    s = f.summary()
    print("(a) state-machine forecast from the winter dawn state through the next night (at least 24 h)")
    print(f"    cold (first call in the process) {cold:6.2f} s")
    print(f"    warm (median of 5)               {warm:6.2f} s   (target <= {FORECAST_TARGET_S:g} s)")
    print(f"    E_end {s['E_end_MJ']:.2f} MJ, margin {s['margin_MJ']:+.2f} MJ, survives {s['survives']}")

    # (b) the year at 9 latitudes
    import datetime as dt

    from gcs_planner.sweep.runner import run_sweep
    from gcs_planner.sweep.spec import spec_from_mapping

    first = dt.date(2026, 1, 1)
    last = first + dt.timedelta(days=args.days - 1)
    spec = spec_from_mapping(
        {
            "sweep": {
                "mode": "model",
                "planner": "state-machine",
                "latitude_deg": LATITUDES,
                "date": {"from": str(first), "to": str(last), "step_days": 1},
            }
        },
        "benchmark",
    )
    n = len(spec.cases())
    with tempfile.TemporaryDirectory(prefix="bench-sweep-") as out:
        tic = time.perf_counter()
        r = run_sweep(spec, out, workers=args.workers, progress=False)
        sweep_s = time.perf_counter() - tic
        figures = [os.path.basename(x) for x in r["figures"]]
    n_survive = sum(bool(x.get("survives")) for x in r["results"])
    n_perpetual = sum((x.get("E_gain_MJ") or -1.0) >= 0.0 for x in r["results"])

    # the 1 s RK4 baseline: a few days at spread latitudes and dates, extrapolated
    from gcs_planner.planners.baselines import fly_baseline

    # warm-up (compiles the closed loop), not counted
    fly_baseline(p, SEASONS["winter"], "state-machine", hours=0.5, station=station)
    base_times = []
    for k in range(args.baseline_days):
        lat = LATITUDES[(2 + 3 * k) % len(LATITUDES)]
        pk = apply_overrides(p, {"site.latitude_deg": lat})
        date = first + dt.timedelta(days=(97 * k) % max(1, args.days))
        tic = time.perf_counter()
        fly_baseline(pk, None, "state-machine", hours=24.0, t_start=sunrise_utc(date, pk.site), station=station)
        base_times.append(time.perf_counter() - tic)
    per_day = statistics.mean(base_times)
    serial = per_day * n
    parallel = serial / max(1, args.workers)
    print(
        f"(b) model-mode sweep: {args.days} days x {len(LATITUDES)} latitudes = {n} cases, state machine, "
        f"{args.workers} local workers"
    )
    print(
        f"    wall time                        {sweep_s:6.1f} s   (target <= {SWEEP_TARGET_S:g} s), "
        f"{1e3 * sweep_s / n:.1f} ms per case; {r['n_failed']} failed"
    )
    print(
        f"    survive the night {n_survive} / {n}, perpetual (end >= start) {n_perpetual} / {n}; figures "
        f"{', '.join(figures)}"
    )
    print(
        f"    1 s RK4 baseline: {per_day:.2f} s per day (mean of {len(base_times)}), {n} days = "
        f"{serial:.0f} s serial, {parallel:.0f} s over {args.workers} workers"
    )
    print(f"    speed-up over the baseline on the same workers: {parallel / sweep_s:.1f}x")

    ok = warm <= FORECAST_TARGET_S and sweep_s <= SWEEP_TARGET_S and r["n_failed"] == 0
    if not ok:
        print("bench_planning: a target was missed", file=sys.stderr)
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())

"""The default forecast against the NMPC that flies: the same night, asked at every hour.

For each case the NMPC is flown in its loop on the 1 s truth (the in-memory loop of
``python -m gcs_planner.runs.standalone``, whose battery equals a rehearsal's within 1 kJ), or
read from a rehearsal's recording (``--mcap``); then from its state at 0, 3, 6, ... 21 h the
default forecast (``planner="nmpc"``, the NMPC's day model) is asked through the coming night,
and compared with what the flown day then did over the same window:

* ``winter`` and ``summer`` (36 h from the published dawn): the lowest battery within 2 % and
  its time within 20 min, and the same ``survives`` verdict for a 10 % reserve (a reserve the
  day clears);
* ``weak`` (winter, a 120 Wh/kg battery: 59 MJ, empty in the night): "does not survive" at
  every hour before it happens, and ``t_empty_utc`` within 30 min of the battery running out;
* each forecast warm (the trim schedule built, imports done) in at most 1 s: the median and
  the largest of the warm calls are printed.

Exit status 1 when a target is missed.  Usage::

    .venv/bin/python benchmarks/bench_forecast.py [--cases winter,summer,weak] [--mcap winter=LOG.mcap ...]
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time

import numpy as np

E_TOL = 0.02
T_TOL_S = 20 * 60.0
EMPTY_TOL_S = 30 * 60.0
WARM_TARGET_S = 1.0
RESERVE_SOC = 0.10
ASK_H = list(range(0, 24, 3))
CASES = {  # season, hours flown, aircraft overrides
    "winter": ("winter", 36.0, {}),
    "summer": ("summer", 36.0, {}),
    "weak": ("winter", 20.0, {"battery.specific_energy_Wh_per_kg": 120.0}),
}


def fly_nmpc(season: str, hours: float, params):
    """The NMPC flown in its loop: (t, states) of the 1 s truth.  A run whose battery runs
    out flies its best-effort glide to the run's end (the loop's battery_empty)."""
    from gcs_planner.runs.standalone import run_day

    r = run_day(season, hours, params=params)
    if r.loop.battery_empty is not None:
        print(
            f"    the battery is empty at {(r.loop.battery_empty - r.t[0]) / 3600:.2f} h: glided to the end of the run",
            file=sys.stderr,
        )
    return r.t, r.states


def from_recording(path: str):
    from gcs_planner.log.flight import load_flight
    from sitl_aircraft.layout import STATE

    fl = load_flight(path)
    return fl.t, np.stack([fl.states[name] for name in STATE], axis=1), fl.recorded.vehicle_params


def check(name: str, t: np.ndarray, xs: np.ndarray, params, weak: bool) -> tuple[bool, list[float]]:
    from gcs_planner.forecast.model import forecast
    from sitl_aircraft.layout import STATE
    from sitl_aircraft.mission import Station

    station = Station.of(params)
    e = xs[:, STATE.E]
    empty = np.nonzero(e <= 0.0)[0]
    t_empty = float(t[empty[0]]) if len(empty) else None
    forecast(params, station, t[0], xs[0])  # warm: the trim schedule, the imports
    ok, walls = True, []
    print(
        f"{name}: {len(t) / 3600:.1f} h flown, battery {e[0] / 1e6:.2f} -> {e[-1] / 1e6:.2f} MJ"
        + (f", empty at {(t_empty - t[0]) / 3600:.2f} h" if t_empty else "")
    )
    for h in ASK_H:
        k = int(np.searchsorted(t, t[0] + h * 3600.0))
        if k >= len(t) or (t_empty is not None and t[k] >= t_empty):
            break
        tic = time.perf_counter()
        f = forecast(params, station, float(t[k]), xs[k], reserve_soc=RESERVE_SOC)
        walls.append(time.perf_counter() - tic)
        s = f.summary()
        if weak:
            fe = np.nonzero(f.E <= 0.0)[0]
            tf = float(f.t[fe[0]]) if len(fe) else None
            good = (not s["survives"]) and tf is not None and t_empty is not None and abs(tf - t_empty) <= EMPTY_TOL_S
            print(
                f"  at {h:2d} h: survives {s['survives']!s:5}  empty at "
                + (f"{(tf - t[0]) / 3600:6.2f} h ({(tf - t_empty) / 60:+5.1f} min)" if tf and t_empty else "-")
                + f"  {walls[-1]:.2f} s  {'ok' if good else 'MISSED'}"
            )
        else:
            end = f.night_end if f.night_end is not None else float(f.t[-1])
            if end > t[-1]:
                print(f"  at {h:2d} h: the night ends after the flown day; not compared")
                continue
            m = (t >= t[k]) & (t <= end)
            j = int(np.argmin(e[m]))
            e_true, t_true = float(e[m][j]), float(t[m][j])
            survives_true = bool(e_true >= RESERVE_SOC * params.battery.capacity)
            err = (s["E_min_MJ"] * 1e6 - e_true) / e_true
            f_t = float(f.t[int(np.argmin(f.E))])
            good = abs(err) <= E_TOL and abs(f_t - t_true) <= T_TOL_S and s["survives"] == survives_true
            print(
                f"  at {h:2d} h: lowest {s['E_min_MJ']:7.2f} MJ vs {e_true / 1e6:7.2f} ({100 * err:+5.2f} %), "
                f"at {(f_t - t[0]) / 3600:6.2f} h vs {(t_true - t[0]) / 3600:6.2f} h ({(f_t - t_true) / 60:+5.1f} "
                f"min), survives {s['survives']} vs {survives_true}  {walls[-1]:.2f} s  {'ok' if good else 'MISSED'}"
            )
        ok &= good
    return ok, walls


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", default="winter,summer,weak", help="comma-separated: winter, summer, weak")
    ap.add_argument(
        "--mcap",
        action="append",
        default=[],
        metavar="CASE=LOG.mcap",
        help="read a case's flown day from a rehearsal's recording instead of flying it in memory",
    )
    args = ap.parse_args()

    from sitl_aircraft.params import apply_overrides, load_params

    recorded = dict(item.split("=", 1) for item in args.mcap)
    all_ok, walls = True, []
    for name in args.cases.split(","):
        season, hours, over = CASES[name]
        tic = time.perf_counter()
        if name in recorded:
            t, xs, params = from_recording(recorded[name])
        else:
            params = apply_overrides(load_params(), over)
            t, xs = fly_nmpc(season, hours, params)
        print(f"({name}: the flown day in {time.perf_counter() - tic:.0f} s)")
        ok, w = check(name, t, xs, params, weak=name == "weak")
        all_ok &= ok
        walls += w
    warm_ok = max(walls) <= WARM_TARGET_S
    print(
        f"forecast wall time, warm: median {statistics.median(walls):.2f} s, max {max(walls):.2f} s "
        f"(target {WARM_TARGET_S:g} s: {'met' if warm_ok else 'MISSED'})"
    )
    print("all targets met" if all_ok and warm_ok else "TARGET MISSED")
    return 0 if all_ok and warm_ok else 1


if __name__ == "__main__":
    sys.exit(main())

"""Benchmark: why the NMPC solves in a process of its own in a rehearsal (gcs_planner.nmpc.worker).

    .venv/bin/python benchmarks/bench_solver_thread.py [--repeat 5]

Times the same cold NMPC solve (winter, 2 h after dawn) alone and beside a Python thread that
keeps the interpreter busy (as a link thread handling telemetry would), in this process.  CasADi
releases Python's lock during a solve but takes it back at every function evaluation, and each
take waits for the interpreter's switch interval while the other thread runs: the solve's wall
time grows several-fold although its CPU time does not.  Prints the medians; exit status 1 if
the busy thread costs the solve less than 1.5x (then a thread would do).
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import threading
import time

import numpy as np


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeat", type=int, default=5)
    a = ap.parse_args(argv)
    from gcs_planner.nmpc import NmpcConfig, NmpcSolver
    from gcs_planner.planners.baselines import initial_state
    from sitl_aircraft.mission import dawn_utc, season
    from sitl_aircraft.params import load_params
    from sitl_aircraft.sun import SunTable
    from sitl_aircraft.trim import TrimSolver

    p = load_params()
    t0 = dawn_utc(season("winter"), p.site) + 2 * 3600.0
    sun = SunTable.compute(p.site, p.solar, t0 - 3600.0, t0 + 3 * 3600.0)
    m = TrimSolver(p).min_power_orbit()
    x0, u = initial_state(p), np.array([m.thrust, m.alpha, m.bank])
    solver = NmpcSolver(p, NmpcConfig())

    def timed() -> float:
        tic = time.perf_counter()
        solver.solve_cold(x0, u, t0, sun)
        return time.perf_counter() - tic

    timed()
    alone = statistics.median(timed() for _ in range(a.repeat))
    stop = threading.Event()

    def busy() -> None:
        while not stop.is_set():
            json.dumps({"t": 1.0, "h": [1, 2, 3]})

    th = threading.Thread(target=busy, daemon=True)
    th.start()
    try:
        beside = statistics.median(timed() for _ in range(a.repeat))
    finally:
        stop.set()
        th.join()
    ratio = beside / alone
    print(
        f"NMPC cold solve alone {alone * 1e3:.0f} ms, beside a busy Python thread {beside * 1e3:.0f} ms: {ratio:.1f}x"
        f"  (a thread would do below 1.5x){'' if ratio >= 1.5 else '  CHANGED'}"
    )
    return 0 if ratio >= 1.5 else 1


if __name__ == "__main__":
    sys.exit(main())

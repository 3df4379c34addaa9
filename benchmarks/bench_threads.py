"""OpenBLAS threads and the project's solves: the same day optimum solved in two fresh processes,
one with the project's default (``OPENBLAS_NUM_THREADS=1``, set by ``import gcs_planner`` unless
the environment says otherwise) and one with OpenBLAS's own default (a thread a core), side by
side in the same run.

    .venv/bin/python benchmarks/bench_threads.py [--hours 4] [--grids 16,8] [--json]

Prints each process's wall and CPU seconds (user, system) and the day optimum's E_end; exit
status 1 when the two optima differ, or when one thread costs more CPU than a thread a core (the
reason for the default is gone).  The system time is where the threads spin (sched_yield) while
IPOPT's MUMPS and the other processes of a run need the cores.

Measured 2026-12-25 on this 2-core machine (4 h from the winter dawn, grids 16 and 8 s): one
thread 47.1 s wall, 46.6 s user + 4.8 s system; a thread a core 50.9 s wall, 53.5 s user +
27.5 s system; the same E_end to the last digit.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import time

SOLVE = """
import json, sys
from gcs_planner.dayopt.optimize import optimize_day
from sitl_aircraft.layout import STATE
from sitl_aircraft.mission import SEASONS, Station, dawn_utc
from sitl_aircraft.params import load_params
from sitl_aircraft.trim import initial_state
hours, grids = float(sys.argv[1]), tuple(float(g) for g in sys.argv[2].split(","))
P = load_params()
t0 = dawn_utc(SEASONS["winter"], P.site)
opt = optimize_day(P, Station.of(P), t0, initial_state(P), hours=hours, grids=grids)
print(json.dumps({"E_end_MJ": float(opt.states[-1, STATE.E] / 1e6), "success": bool(opt.final.success)}))
"""


def _run(threads: str | None, hours: float, grids: str) -> dict:
    env = dict(os.environ)
    env.pop("OPENBLAS_NUM_THREADS", None)
    if threads is not None:
        env["OPENBLAS_NUM_THREADS"] = threads
    else:  # OpenBLAS's own default: what a process gets without the project's setting
        env["OPENBLAS_NUM_THREADS"] = str(os.cpu_count() or 1)
    r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    tic = time.monotonic()
    out = subprocess.run(
        [sys.executable, "-c", SOLVE, str(hours), grids], env=env, capture_output=True, text=True, check=True
    )
    wall = time.monotonic() - tic
    r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    res = json.loads(out.stdout.strip().splitlines()[-1])
    res.update(
        threads=env["OPENBLAS_NUM_THREADS"],
        wall_s=round(wall, 2),
        user_s=round(r1.ru_utime - r0.ru_utime, 2),
        sys_s=round(r1.ru_stime - r0.ru_stime, 2),
    )
    return res


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--hours", type=float, default=4.0)
    ap.add_argument("--grids", default="16,8")
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args(argv)
    one = _run("1", a.hours, a.grids)
    many = _run(None, a.hours, a.grids)
    ok = (
        one["success"]
        and many["success"]
        and abs(one["E_end_MJ"] - many["E_end_MJ"]) <= 1e-6
        and one["user_s"] + one["sys_s"] <= many["user_s"] + many["sys_s"]
    )
    if a.json:
        print(json.dumps({"one_thread": one, "a_thread_a_core": many, "ok": ok}))
    else:
        for name, r in (("one thread", one), (f"{many['threads']} threads", many)):
            print(
                f"{name:<12} wall {r['wall_s']:6.1f} s  CPU {r['user_s']:6.1f} s user + {r['sys_s']:5.1f} s system"
                f"  E_end {r['E_end_MJ']:.6f} MJ"
            )
        print("ok" if ok else "FAILED: the optima differ or one thread costs more CPU")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())

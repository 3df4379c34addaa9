"""Benchmark: the NMPC's functions compiled (gcs_planner.nmpc.compiled) against CasADi's virtual machine.

    .venv/bin/python benchmarks/bench_compiled.py [--hours 3] [--repeat 2] [--json]

Flies the first ``--hours`` after the winter dawn in memory with the virtual machine's solver,
keeping every solve's input, then solves each input again with both solvers in turn (the
compiled one first compiled for this machine where it is not yet, outside the timings), so
that the machine's drift falls on both alike.  Prints the time an IPOPT iteration takes with
each and checks that they solve alike to the last digit (iterations and objective).  Exit
status 1 if the results differ or the compiled functions save less than 5 % an iteration.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--hours", type=float, default=3.0, help="hours after dawn flown for the inputs (default 3)")
    ap.add_argument("--repeat", type=int, default=2, help="times each input is solved by each solver (default 2)")
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args(argv)
    from gcs_planner.nmpc import NmpcConfig, NmpcSolver
    from gcs_planner.nmpc.compiled import CACHE_ENV
    from gcs_planner.runs.standalone import run_day
    from sitl_aircraft.params import load_params

    p, cfg = load_params(), NmpcConfig()
    compiled = NmpcSolver(p, cfg, iteration_callback=False, compile=True)
    if compiled.library is None:
        print("bench_compiled: no compiled functions (no C compiler, or compiling failed)", file=sys.stderr)
        return 1
    cache = os.environ.get(CACHE_ENV)
    with tempfile.TemporaryDirectory() as empty:  # a solver that finds no library: the virtual machine
        os.environ[CACHE_ENV] = empty
        try:
            vm = NmpcSolver(p, cfg, iteration_callback=False)
        finally:
            if cache is None:
                os.environ.pop(CACHE_ENV)
            else:
                os.environ[CACHE_ENV] = cache
    inputs = []
    run = vm._run

    def keep(*args):
        inputs.append(args[:-1])
        return run(*args)

    vm._run = keep
    run_day("winter", a.hours, solver=vm)
    vm._run = run
    seconds = {"vm": 0.0, "compiled": 0.0}
    iterations = {"vm": 0, "compiled": 0}
    alike = True
    for _ in range(a.repeat):
        for args in inputs:
            sols = {}
            for name, s in (("vm", vm), ("compiled", compiled)):
                tic = time.perf_counter()
                sols[name] = s._run(*args, time.perf_counter())
                seconds[name] += time.perf_counter() - tic
                iterations[name] += sols[name].iterations
            alike &= (
                sols["vm"].iterations == sols["compiled"].iterations
                and sols["vm"].objective == sols["compiled"].objective
            )
    ms = {k: 1e3 * seconds[k] / max(iterations[k], 1) for k in seconds}
    saving = 1.0 - ms["compiled"] / ms["vm"]
    out = {
        "solves": len(inputs) * a.repeat,
        "iterations": iterations["vm"],
        "ms_per_iteration_vm": ms["vm"],
        "ms_per_iteration_compiled": ms["compiled"],
        "saving": saving,
        "alike": alike,
        "library": str(compiled.library),
        "compile_s": compiled.compile_s,
    }
    if a.json:
        print(json.dumps(out))
    else:
        built = f"compiled here in {compiled.compile_s:.0f} s" if compiled.compile_s else "compiled before"
        print(
            f"{out['solves']} solves, {iterations['vm']} iterations each way: {ms['vm']:.2f} ms an iteration on "
            f"CasADi's virtual machine, {ms['compiled']:.2f} ms compiled ({100 * saving:.0f} % less; {built}); the "
            f"same results: {alike}"
        )
    return 0 if alike and saving >= 0.05 else 1


if __name__ == "__main__":
    sys.exit(main())

"""The project's processes run OpenBLAS on one thread unless the environment says otherwise
(``import gcs_planner`` / ``import sitl_aircraft``): its threads only spin beside these small
sparse solves (benchmarks/bench_threads.py measures what that costs)."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

SOLVE = """
import os, sys
import {package}  # noqa: F401
import casadi as ca
x = ca.MX.sym("x", 200)
A = ca.DM.rand(200, 200)
solver = ca.nlpsol("s", "ipopt", {{"x": x, "f": ca.sumsqr(ca.mtimes(A, x) - 1)}},
                   {{"print_time": False, "ipopt.print_level": 0, "ipopt.sb": "yes"}})
solver(x0=0)
print(len(os.listdir("/proc/self/task")))
"""


def _threads_after_a_solve(package: str, openblas: str | None) -> int:
    env = {k: v for k, v in os.environ.items() if k not in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS")}
    if openblas is not None:
        env["OPENBLAS_NUM_THREADS"] = openblas
    out = subprocess.run(
        [sys.executable, "-c", SOLVE.format(package=package)], env=env, capture_output=True, text=True, check=True
    )
    return int(out.stdout.strip().splitlines()[-1])


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="/proc/self/task")
@pytest.mark.parametrize("package", ["gcs_planner", "sitl_aircraft"])
def test_an_ipopt_solve_after_the_import_starts_no_blas_thread(package: str) -> None:
    assert _threads_after_a_solve(package, None) == 1
    if (os.cpu_count() or 1) > 1:  # the user's setting stands
        assert _threads_after_a_solve(package, str(os.cpu_count())) > 1

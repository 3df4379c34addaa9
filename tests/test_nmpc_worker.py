"""The NMPC solver in a process of its own (gcs_planner.nmpc.worker): the in-process solver's
answers to the last digit, the loop's drain run while it solves, bad input and a dead child
reported as NmpcError, a new child after a crash."""

from __future__ import annotations

import os
import signal
import time

import numpy as np
import pytest

from gcs_planner.nmpc import NmpcConfig
from gcs_planner.nmpc.solver import NmpcError
from gcs_planner.nmpc.worker import SolverProcess
from gcs_planner.planners.baselines import initial_state
from sitl_aircraft.mission import TimingGrid, dawn_utc, season
from sitl_aircraft.trim import TrimSolver

#: A 48 s horizon of 8 s nodes (tests/test_nmpc_compiled.py's GRID): a child that builds its NLP quickly.
SMALL_GRID = TimingGrid(node_s=8.0, shift_s=16.0, horizon_s=48.0)


@pytest.fixture(scope="module")
def setup(params, sun_tables):
    t0 = dawn_utc(season("winter"), params.site) + 2 * 3600.0
    m = TrimSolver(params).min_power_orbit()
    return t0, sun_tables["winter"], initial_state(params), np.array([m.thrust, m.alpha, m.bank])


@pytest.fixture(scope="session")  # not torn down when the run's order interleaves modules
def worker(params):
    with SolverProcess(params, NmpcConfig()) as w:
        yield w


@pytest.mark.slow
def test_the_child_solves_as_the_process_does(params, setup, worker, published_nmpc):
    t0, sun, x0, u = setup
    local = published_nmpc  # NmpcSolver(params, NmpcConfig()), conftest.py's
    calls = []
    worker.on_iteration = lambda: calls.append(time.monotonic())
    try:
        a_local, a_child = local.solve(x0, u, t0, sun), worker.solve(x0, u, t0, sun)
        tr = a_local.trajectory
        nxt = (tr.states[10], tr.controls[9, :3], tr.times[10], sun)
        b_local, b_child = local.solve(*nxt, warm=a_local), worker.solve(*nxt, warm=a_child)
    finally:
        worker.on_iteration = None
    for p, c in ((a_local, a_child), (b_local, b_child)):
        assert c.success and c.iterations == p.iterations and c.objective == p.objective
        np.testing.assert_array_equal(c.trajectory.states, p.trajectory.states)
        np.testing.assert_array_equal(c.trajectory.controls, p.trajectory.controls)
    assert b_child.warm_started
    assert len(calls) >= 5  # the drain ran while the child solved (every 2 ms)
    assert worker.solve_cold(*nxt).iterations == local.solve_cold(*nxt).iterations


@pytest.mark.slow
def test_bad_input_and_a_dead_child_are_nmpc_errors(params, setup, worker):
    t0, sun, x0, u = setup
    with pytest.raises(NmpcError, match="not covered by the sun table"):
        worker.solve(x0, u, t0 + 30 * 86400.0, sun)
    with pytest.raises(NmpcError, match="finite"):
        worker.solve(np.full(7, np.nan), u, t0, sun)
    assert worker.solve(x0, u, t0, sun).success  # the child lives on
    os.kill(worker._proc.pid, signal.SIGKILL)
    worker._proc.join(5.0)
    starts = worker.n_starts
    sol = worker.solve(x0, u, t0, sun)  # a dead child is found before the call: a new one answers
    assert sol.success and worker.n_starts == starts + 1
    worker.on_iteration = lambda: os.kill(worker._proc.pid, signal.SIGKILL)  # dies during the solve
    try:
        with pytest.raises(NmpcError, match="ended during a solve"):
            worker.solve(x0, u, t0, sun)
    finally:
        worker.on_iteration = None
    assert worker.solve(x0, u, t0, sun).success and worker.n_starts == starts + 2


@pytest.mark.slow  # a solver process started and ended (about 0.7 s CPU on the small grid, 3 s on the full one)
def test_close_ends_the_child(params):
    w = SolverProcess(params, NmpcConfig(), grid=SMALL_GRID)  # no solve: a small NLP to build
    proc = w._proc
    assert proc.is_alive()
    w.close()
    assert not proc.is_alive()
    w.close()  # idempotent

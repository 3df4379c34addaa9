"""The NMPC's functions compiled for this machine (gcs_planner.nmpc.compiled): the solves of
CasADi's virtual machine to the last digit, one library per NLP kept and found again, and a
missing compiler, a failing one or a damaged library costing only the speed."""

from __future__ import annotations

import logging
import shutil

import numpy as np
import pytest

from gcs_planner.nmpc import NmpcConfig, NmpcSolver, compiled
from gcs_planner.nmpc.worker import SolverProcess
from gcs_planner.planners.baselines import initial_state
from sitl_aircraft.mission import TimingGrid, dawn_utc, season
from sitl_aircraft.trim import TrimSolver

#: A short horizon (6 steps): its functions compile in about 5 s (12 steps: 16 s, measured here),
#: the full horizon's in about 80 s.
GRID = TimingGrid(node_s=8.0, shift_s=16.0, horizon_s=48.0)

needs_cc = pytest.mark.skipif(compiled.compiler() is None, reason="no C compiler on this machine")


@pytest.fixture(scope="module")
def case(params, sun_tables):
    t0 = dawn_utc(season("winter"), params.site) + 3 * 3600.0
    m = TrimSolver(params).min_power_orbit()
    return t0, sun_tables["winter"], initial_state(params), np.array([m.thrust, m.alpha, m.bank])


def _two_solves(solver, case):
    t0, sun, x0, u = case
    a = solver.solve(x0, u, t0, sun)
    tr = a.trajectory
    b = solver.solve(tr.states[2], tr.controls[1, :3], tr.times[2], sun, warm=a)
    return a, b


@pytest.mark.slow
@needs_cc
def test_compiled_functions_solve_to_the_last_digit(params, case):
    plain = NmpcSolver(params, NmpcConfig(), grid=GRID)
    assert plain.library is None  # nothing compiled yet: the virtual machine
    built = NmpcSolver(params, NmpcConfig(), grid=GRID, compile=True)
    assert built.library is not None and built.library.parent == compiled.cache_dir() and built.compile_s > 0.0
    again = NmpcSolver(params, NmpcConfig(), grid=GRID)  # a later solver finds the library and does not compile
    assert again.library == built.library and again.compile_s == 0.0
    by_vm = _two_solves(plain, case)
    for p, c in zip(by_vm, _two_solves(again, case)):
        assert c.success and c.return_status == p.return_status and c.iterations == p.iterations
        assert c.objective == p.objective
        np.testing.assert_array_equal(c.trajectory.states, p.trajectory.states)
        np.testing.assert_array_equal(c.trajectory.controls, p.trajectory.controls)
    # the solver process uses it too, and says so
    with SolverProcess(params, NmpcConfig(), grid=GRID) as w:
        assert w.library == str(built.library)
        t0, sun, x0, u = case
        assert w.solve(x0, u, t0, sun).objective == by_vm[0].objective


def test_each_nlp_has_its_own_library(params):
    a = NmpcSolver(params, NmpcConfig(), grid=GRID)
    key = compiled.nlp_key(a.nlp.nlp)
    assert key == compiled.nlp_key(NmpcSolver(params, NmpcConfig(), grid=GRID).nlp.nlp)  # the same NLP: the same name
    other = NmpcSolver(params, NmpcConfig(move_cost_bank=2.5), grid=GRID)
    assert compiled.nlp_key(other.nlp.nlp) != key
    assert compiled.nlp_key(NmpcSolver(params, NmpcConfig(transcription="implicit-euler"), grid=GRID).nlp.nlp) != key


def test_a_damaged_library_is_a_warning_and_the_virtual_machine(params, case, caplog):
    cfg = NmpcConfig(move_cost_thrust=0.003)  # an NLP of its own
    key = compiled.nlp_key(NmpcSolver(params, cfg, grid=GRID).nlp.nlp)
    path = compiled.cache_dir() / f"{key}.so"
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(b"not a shared library")
    try:
        with caplog.at_level(logging.WARNING, logger="gcs_planner.nmpc.solver"):
            s = NmpcSolver(params, cfg, grid=GRID)
        assert s.library is None
        assert "could not be loaded" in caplog.text
        assert _two_solves(s, case)[1].success
    finally:
        path.unlink()


@pytest.mark.parametrize(
    "cc, message", [("no-such-compiler-here", "no C compiler"), ("false", "failed on the NMPC's functions")]
)
def test_no_compiler_or_a_failing_one_costs_only_the_speed(params, case, caplog, monkeypatch, cc, message):
    if cc == "false" and shutil.which("false") is None:
        pytest.skip("no `false` program")
    monkeypatch.setenv("CC", cc)
    cfg = NmpcConfig(move_cost_alpha=1.5)  # an NLP of its own, never compiled
    with caplog.at_level(logging.WARNING, logger="gcs_planner.nmpc.solver"):
        s = NmpcSolver(params, cfg, grid=GRID, compile=True)
    assert s.library is None and message in caplog.text
    assert len(caplog.records) == 1 and "\n" not in caplog.records[0].getMessage()  # one line
    assert not any(p.name.startswith(".") for p in compiled.cache_dir().glob("*"))  # no partial library left
    assert _two_solves(s, case)[1].success
    with pytest.raises(compiled.CompileError, match=message):
        compiled.compile_library(s._warm, compiled.nlp_key(s.nlp.nlp))


@needs_cc
@pytest.mark.slow
def test_the_solver_process_compiles_when_asked_and_says_so(params, case):
    cfg = NmpcConfig(move_cost_thrust=0.0025)  # an NLP of its own
    calls = []
    with SolverProcess(params, cfg, grid=GRID, compile=True, on_compile=calls.append) as w:
        assert calls == [str(compiled.cache_dir())] and w.library is not None and w.compile_s > 0.0
        t0, sun, x0, u = case
        assert w.solve(x0, u, t0, sun).objective == NmpcSolver(params, cfg, grid=GRID).solve(x0, u, t0, sun).objective


@needs_cc
@pytest.mark.slow
def test_rehearse_compile_compiles_once_and_reports_it(tmp_path, capfd):
    """``gcs-planner rehearse --compile``: one line on stderr while compiling, the summary says
    compiled; the next rehearsal finds the library and compiles nothing."""
    import json

    from gcs_planner.cli import main

    planning = tmp_path / "grid.toml"
    planning.write_text("[grid]\nshift_s = 16.0\nhorizon_s = 56.0\n")  # 7 steps, an NLP of its own: compiles in seconds
    args = [
        "rehearse",
        "--hours",
        "0.05",
        "--out",
        str(tmp_path),
        "--planning-config",
        str(planning),
        "--quiet",
        "--json",
    ]
    assert main([*args, "--compile"]) == 0
    out, err = capfd.readouterr()
    s = json.loads(out)
    assert s["nmpc_compiled"] is True and 0.0 < s["nmpc_compile_s"] < s["wall_s"]
    assert [line for line in err.splitlines() if "compiling the NMPC's functions" in line] and "Traceback" not in err
    assert main(args) == 0
    out, err = capfd.readouterr()
    s = json.loads(out)
    assert s["nmpc_compiled"] is True and s["nmpc_compile_s"] == 0.0 and "compiling" not in err

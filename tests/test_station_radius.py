"""Every station radius either flies or says why in one line: a circle too tight for a steady
orbit at h_min is a configuration error (exit 2, one line naming the smallest radius that
flies, before any vehicle starts; within 5 s: benchmarks/bench_refusal.py); a circle that
flies at h_min but not at h_max is flown, the state machine's climb ending where the circle
stops being flyable."""

from __future__ import annotations

import json
import math
import re
import subprocess
import sys
import time

import pytest

from sitl_aircraft.params import ConfigError, load_params
from sitl_aircraft.trim import StationRadiusError, TrimError, TrimSolver, TrimTable

GCS = [sys.executable, "-m", "gcs_planner.cli"]
#: Wall seconds a refused radius may take (interpreter start and imports included):
#: benchmarks/bench_refusal.py measures it.
REFUSE_S = 5.0


@pytest.fixture(scope="module")
def solver() -> TrimSolver:
    return TrimSolver(load_params("martin2018"))


def test_smallest_radius_is_the_edge_of_the_steady_orbit(solver: TrimSolver) -> None:
    lim = solver.p.limits
    r_min = solver.smallest_radius()
    assert r_min == math.ceil(r_min)
    solver.min_power_orbit(radius=r_min)  # flies
    with pytest.raises(TrimError):
        solver.min_power_orbit(radius=r_min - 2.0)
    # the bank limit binds: the slowest level speed turning at bank_max, V^2 / (g tan(bank_max))
    tr = solver.min_power_orbit(radius=r_min)
    assert math.isclose(abs(tr.bank), math.radians(lim.bank_max_deg), rel_tol=1e-3)
    assert math.isclose(
        r_min, tr.V**2 / (solver.p.atmosphere.g * math.tan(math.radians(lim.bank_max_deg))), rel_tol=2e-3
    )
    # thinner air at h_max: a faster orbit, a wider circle; of the state machine's trims the level orbit binds there
    r_top = solver.smallest_radius(lim.h_max)
    assert r_top > 2.0 * r_min
    table = TrimTable.compute(solver, math.radians(2.0), radius=r_top)
    assert table.ceiling == lim.h_max


def test_a_tight_circle_is_a_config_error_naming_the_smallest(solver: TrimSolver) -> None:
    with pytest.raises(StationRadiusError) as e:
        solver.station_orbit(500.0)
    assert isinstance(e.value, ConfigError) and isinstance(e.value, TrimError)
    msg = str(e.value)
    assert f"{solver.smallest_radius():.0f} m" in msg and "500 m" in msg and "\n" not in msg
    with pytest.raises(StationRadiusError):
        TrimTable.compute(solver, math.radians(2.0), radius=500.0)


@pytest.mark.parametrize("radius", [2000.0, 2500.0])
def test_a_circle_flyable_below_h_max_gets_a_ceiling(solver: TrimSolver, radius: float) -> None:
    lim = solver.p.limits
    table = TrimTable.compute(solver, math.radians(2.0), radius=radius)
    assert lim.h_min < table.ceiling < lim.h_max
    solver.solve(table.ceiling, radius)  # the top row flies ...
    with pytest.raises(TrimError):
        solver.solve(table.ceiling + 2.0 * TrimTable.CEILING_TOL_M, radius)  # ... a little higher it does not
    assert all(b <= math.radians(lim.bank_max_deg) + 1e-9 for b in table.level[:, 3])


def test_the_smallest_radius_flies_level_only(solver: TrimSolver) -> None:
    table = TrimTable.compute(solver, math.radians(2.0), radius=solver.smallest_radius())
    assert table.ceiling < solver.p.limits.h_min + 50.0 and len(table.h) >= 2


def _run(args: list[str], timeout: float = 120.0) -> tuple[subprocess.CompletedProcess, float]:
    tic = time.monotonic()
    res = subprocess.run([*GCS, *args], capture_output=True, text=True, timeout=timeout)
    return res, time.monotonic() - tic


def _here(args: list[str], capsys: pytest.CaptureFixture[str]) -> subprocess.CompletedProcess:
    """``gcs-planner ARGS`` through its command line in this process (no interpreter to start)."""
    from gcs_planner.cli import main

    status = main(args)
    out, err = capsys.readouterr()
    return subprocess.CompletedProcess(args, status, out, err)


@pytest.mark.parametrize(
    "args",
    [
        ["forecast", "--radius", "1000"],
        ["forecast", "--set", "station.radius=500"],
        ["baseline", "--radius", "1000"],
        ["baseline", "--radius", "300", "--kind", "state-machine"],
        ["rehearse", "--radius", "100"],
        ["rehearse", "--radius", "100", "--planner", "orbit", "--hours", "0.05"],
        ["trim", "--radius", "100"],
    ],
)
def test_a_tight_circle_is_refused_in_one_line(args: list[str], solver: TrimSolver, tmp_path, capsys) -> None:
    """The rehearsals as processes (no vehicle may start), the others through the same command
    line in this process.  How long a refusal takes (at most REFUSE_S, interpreter start and
    imports included) is measured by benchmarks/bench_refusal.py: a wall-clock bound is the
    machine's load as much as the code's."""
    if args[0] == "rehearse":
        res, _ = _run([*args, "--out", str(tmp_path)], timeout=30.0)
    else:
        res = _here(args, capsys)
    assert res.returncode == 2, res.stderr
    err = res.stderr.strip()
    assert "\n" not in err and "Traceback" not in err, err
    radii = [float(x) for x in re.findall(r"the smallest radius there is (\d+) m", err)]
    assert radii == [solver.smallest_radius()], err
    assert res.stdout == ""
    if args[0] == "rehearse":
        assert list(tmp_path.iterdir()) == []  # refused before a recording or a vehicle started


@pytest.mark.slow
@pytest.mark.parametrize(
    "args",
    [
        ["forecast", "--radius", "2000"],
        ["forecast", "--radius", "2500"],
        ["forecast", "--set", "station.radius=2500"],
        ["baseline", "--radius", "2000"],
    ],
)
def test_a_circle_flyable_at_h_min_flies(args: list[str], capsys) -> None:
    res = _here([*args, "--json"], capsys)
    assert res.returncode == 0, res.stderr
    assert "Traceback" not in res.stderr
    out = json.loads(res.stdout)
    assert out["E_end_MJ"] > 0.0


@pytest.mark.slow
def test_the_state_machine_climbs_to_the_circles_ceiling(solver: TrimSolver, capsys) -> None:
    """On 2000 m (flyable at h_min, not at h_max) the state machine's summer climb ends at the
    ceiling of the circle's trims; on the aircraft's 3000 m at h_max."""
    lim = solver.p.limits
    for radius, top in (
        (2000.0, TrimTable.compute(solver, math.radians(2.0), radius=2000.0).ceiling),
        (3000.0, lim.h_max),
    ):
        res = _here(
            [
                "baseline",
                "--kind",
                "state-machine",
                "--season",
                "summer",
                "--hours",
                "14",
                "--radius",
                f"{radius:g}",
                "--json",
            ],
            capsys,
        )
        assert res.returncode == 0, res.stderr
        h = json.loads(res.stdout)["h_max_m"]
        assert top - 50.0 < h < top + 20.0, (radius, h, top)

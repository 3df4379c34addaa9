"""Shared fixtures: parameter presets and sun tables are computed once per session (sun tables
on first use).  Shared helpers are in ``helpers.py``."""

from __future__ import annotations

import json
import os
import time
from pathlib import Path

import lanes
import pytest

from sitl_aircraft.mission import SEASONS, dawn_utc
from sitl_aircraft.params import AircraftParams, load_params
from sitl_aircraft.sun import SunTable


def pytest_configure(config: pytest.Config) -> None:
    """Byte-compile the project's own packages once, before any worker or subprocess starts.
    Where PYTHONDONTWRITEBYTECODE is set (as on the CI machines) no interpreter writes a .pyc,
    so each vehicle, ground station and worker process would compile every module it imports
    from source again, the generated MAVLink dialect (sitl_aircraft/dialect/hale.py, the largest
    by far) first; a .pyc already there is read all the same.  compileall rewrites only
    the stale ones (sources newer than their .pyc), and Python checks each against its source.
    In an xdist worker: a computing worker's lower priority (tests/lanes.py)."""
    if hasattr(config, "workerinput"):  # an xdist worker: its controller did it
        lanes.lower_priority(config)
        return
    import compileall

    import gcs_planner
    import sitl_aircraft

    for pkg in (sitl_aircraft, gcs_planner):
        compileall.compile_dir(Path(pkg.__file__).parent, quiet=1)
    _rewrite_test_modules(config)


def _rewrite_test_modules(config: pytest.Config) -> None:
    """Write pytest's assertion-rewritten code of every test module once, in the controller:
    under PYTHONDONTWRITEBYTECODE pytest writes none, so each xdist worker (four) rewrote and
    compiled all of them while collecting (about 3 CPU s each); a worker reads the ones written
    here all the same (pytest reads its cached rewrite whatever that variable says).  pytest's
    own functions (pinned in constraints.txt); nothing is done where they are not there."""
    try:
        from _pytest.assertion.rewrite import (
            PYC_TAIL,
            _read_pyc,
            _rewrite_test,
            _write_pyc,
            assertstate_key,
            get_cache_dir,
        )
    except ImportError:
        return
    state = config.stash.get(assertstate_key, None)
    if state is None:  # --assert=plain
        return
    here = Path(__file__).parent
    for fn in sorted(here.glob("test_*.py")) + [here / "conftest.py"]:
        pyc = get_cache_dir(fn) / (fn.name[:-3] + PYC_TAIL)
        if _read_pyc(fn, pyc) is None:
            pyc.parent.mkdir(parents=True, exist_ok=True)
            source_hash, co = _rewrite_test(fn, config)
            _write_pyc(state, co, source_hash, pyc)


@pytest.fixture(scope="session")
def params() -> AircraftParams:
    return load_params("martin2018")


class _SunTables(dict):
    """The sun table of each season's day (dawn - 1 h to dawn + 26 h), computed on first use."""

    def __init__(self, params: AircraftParams) -> None:
        super().__init__()
        self.params = params

    def __missing__(self, name: str) -> SunTable:
        t0 = dawn_utc(SEASONS[name], self.params.site)
        self[name] = SunTable.compute(self.params.site, self.params.solar, t0 - 3600.0, t0 + 26 * 3600.0)
        return self[name]


@pytest.fixture(scope="session")
def sun_tables(params: AircraftParams) -> dict[str, SunTable]:
    return _SunTables(params)


class _Flown(dict):
    """Baseline days (``fly_baseline``, 24 h from the season's dawn on its sun table of
    :func:`sun_tables`), keyed (season, kind), flown on first use (about 1.5 s each)."""

    def __init__(self, params: AircraftParams, sun_tables: dict[str, SunTable]) -> None:
        super().__init__()
        self.params, self.sun_tables = params, sun_tables

    def __missing__(self, key: tuple[str, str]):  # noqa: ANN204 (a BaselineResult)
        from gcs_planner.planners.baselines import fly_baseline
        from sitl_aircraft.mission import season

        s, k = key
        self[key] = fly_baseline(self.params, season(s), k, sun=self.sun_tables[s])
        return self[key]


@pytest.fixture(scope="session")  # not torn down when the run's order interleaves modules
def flown(params: AircraftParams, sun_tables: dict[str, SunTable]) -> dict[tuple[str, str], object]:
    """The eight baseline days, flown once a process and only read (tests/test_baselines.py,
    test_forecast.py's truth: the same days bit for bit as ``fly_baseline`` with a sun table
    of its own, on the same 60 s grid from the dawn)."""
    return _Flown(params, sun_tables)


@pytest.fixture(scope="session", autouse=True)
def _own_compiled_cache(tmp_path_factory: pytest.TempPathFactory) -> None:
    """Compiled NMPC functions (gcs_planner.nmpc.compiled) and sun tables (sitl_aircraft.sun)
    in caches of the test session's own: the tests neither use nor fill the user's (child
    processes inherit the variables)."""
    import os

    from gcs_planner.nmpc.compiled import CACHE_ENV
    from sitl_aircraft import sun

    os.environ[CACHE_ENV] = str(tmp_path_factory.mktemp("compiled-nmpc"))
    # the sun tables too, one cache for the run's xdist workers and every process they start
    root = tmp_path_factory.getbasetemp()
    os.environ[sun.CACHE_ENV] = str((root.parent if os.environ.get("PYTEST_XDIST_WORKER") else root) / "sun-tables")


# -- the order tests run in ----------------------------------------------------------------------
#: Where the last run's durations are kept (pytest's cache, .pytest_cache/).
_DURATIONS_KEY = "hale/durations"
#: The durations that order a run without a cache: tests of 0.5 s or more (the others count as short).
_DURATIONS_FILE = Path(__file__).with_name("durations.json")


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """Longest first, a module's tests together (its module-scoped fixtures are set up once a
    worker): the modules by their longest test, in a module its tests by duration.  Durations
    are those of the last run here (pytest's cache), else those of tests/durations.json
    (seconds, from a whole run with xdist workers on a two-core machine, for a fresh clone; a
    test not there took under 0.5 s); a new slow test counts as longer than the short ones; ties
    keep their collected order.  With several workers (pytest-xdist, as pyproject.toml asks) the long runs start at
    once and the short tests fill the gaps at the end, instead of a long run starting last and
    running alone.  xdist hands each worker two tests at a time, so the longest few are dealt
    each with one of the shortest: two long runs never queue in one worker while another is free."""
    cache = getattr(config, "cache", None)
    known: dict[str, float] = json.loads(_DURATIONS_FILE.read_text()) if _DURATIONS_FILE.exists() else {}
    known.update(cache.get(_DURATIONS_KEY, {}) if cache is not None else {})

    def weight(item: pytest.Item) -> float:
        if item.nodeid in known:
            return known[item.nodeid]
        return 2.0 if item.get_closest_marker("slow") else 0.1

    module_of = {id(item): item.nodeid.split("::")[0] for item in items}
    longest: dict[str, float] = {}
    for item in items:
        longest[module_of[id(item)]] = max(longest.get(module_of[id(item)], 0.0), weight(item))
    order = {m: i for i, m in enumerate(sorted(longest, key=lambda m: -longest[m]))}  # stable
    items.sort(key=lambda item: (order[module_of[id(item)]], -weight(item)))
    k = min(_DEALT, len(items) // 2)
    heavy, light, rest = items[:k], items[len(items) - k :][::-1], items[k : len(items) - k]
    items[:] = [x for pair in zip(heavy, light) for x in pair] + rest
    lanes.check_markers(items)
    lanes.write_waiting(config, items)


def pytest_xdist_auto_num_workers(config: pytest.Config) -> int:
    """``-n auto``: a worker a core for the computing tests and two for those that wait on the
    wall clock (tests/lanes.py); a worker a core alone where ``-m`` leaves none of those (the
    fast lane, ``-m "not slow"``: every waiting test is slow)."""
    return lanes.cores() + (lanes.WAITING_WORKERS if lanes.selects_waiting(config) else 0)


def pytest_configure_node(node) -> None:  # noqa: ANN001 (xdist's WorkerController)
    """The file where the first worker names the waiting tests, and in a laned run each worker's
    lane (tests/lanes.py)."""
    node.workerinput["hale_lanes"] = str(_lanes_file(node.config))
    if _laned(node.config):
        node.workerinput["hale_lane"] = lanes.lane_of(node.gateway.id, lanes.cores())


def _laned(config: pytest.Config) -> bool:
    """More workers than cores with ``--dist load``: the two lanes of tests/lanes.py."""
    return config.getoption("dist") == "load" and int(config.getoption("numprocesses") or 0) > lanes.cores()


def _lanes_file(config: pytest.Config) -> Path:
    if not hasattr(config, "_hale_lanes"):
        import tempfile

        config._hale_lanes = Path(tempfile.mkdtemp(prefix="hale-lanes-")) / "waiting.json"
    return config._hale_lanes


def pytest_xdist_make_scheduler(config: pytest.Config, log):  # noqa: ANN001, ANN201 (xdist's types)
    """More workers than cores with ``--dist load``: the two lanes of tests/lanes.py, else xdist's own."""
    if not _laned(config):
        return None
    return lanes.LaneScheduling(config, log, lanes.cores(), _lanes_file(config))


#: How many of the longest tests are dealt each with a short one.
_DEALT = 6


#: Seconds per test id of this run (setup, call and teardown), gathered where the reports arrive.
_durations: dict[str, float] = {}


def pytest_runtest_logreport(report: pytest.TestReport) -> None:
    _durations[report.nodeid] = _durations.get(report.nodeid, 0.0) + report.duration


def pytest_sessionfinish(session: pytest.Session) -> None:
    """Keep this run's durations for the next run's order (not in a worker: the controlling
    process receives every worker's reports and writes once); remove the lanes' file."""
    config = session.config
    lanes_file = getattr(config, "_hale_lanes", None)
    if lanes_file is not None and not hasattr(config, "workerinput"):
        import shutil

        shutil.rmtree(lanes_file.parent, ignore_errors=True)
    cache = getattr(config, "cache", None)
    if cache is None or hasattr(config, "workerinput") or not _durations:
        return
    known = cache.get(_DURATIONS_KEY, {})
    known.update({k: round(v, 3) for k, v in _durations.items()})
    cache.set(_DURATIONS_KEY, known)


# -- rehearsals shared by the tests that only read them ----------------------------------------
# Each is flown once for the whole test run (helpers.run_once: across xdist workers too); its
# summary is the fixture's value and its files (summary["mcap"] and the files beside it) are
# read only (a test that changes one copies it first).

#: 12 minutes of vehicle time: 9 plans.
SHORT_H = 12.0 / 60.0


def _rehearsed(out: Path, **cfg: object) -> dict:
    from gcs_planner.run_settings import RehearsalConfig
    from gcs_planner.runs.rehearse import rehearse

    return json.loads(json.dumps(rehearse(RehearsalConfig(out_dir=out, progress=False, **cfg)), default=str))


@pytest.fixture(scope="session")
def dawn_nmpc_run(tmp_path_factory: pytest.TempPathFactory) -> dict:
    """``rehearse`` (in process): the NMPC for 12 min from the winter dawn, the defaults
    otherwise (tests/test_rehearsal.py, test_memory_loop.py)."""
    from helpers import run_once

    return run_once(
        tmp_path_factory, "dawn-nmpc", lambda d: _rehearsed(d, season="winter", planner="nmpc", hours=SHORT_H)
    )


@pytest.fixture(scope="session")
def noon_nmpc_run(tmp_path_factory: pytest.TempPathFactory) -> dict:
    """``rehearse`` (in process): the NMPC for 12 min from 4 h after the winter dawn
    (tests/test_rehearsal.py against the orbit, test_repeatable.py flies it again)."""
    from helpers import run_once

    return run_once(
        tmp_path_factory,
        "noon-nmpc",
        lambda d: _rehearsed(d, season="winter", planner="nmpc", hours=SHORT_H, start_offset_h=4.0),
    )


#: The command line of :func:`orbit_cli_run` after ``gcs-planner``.
ORBIT_CLI_ARGS = ("rehearse", "--planner", "orbit", "--hours", "0.1", "--json", "--quiet")


@pytest.fixture(scope="session")
def orbit_cli_run(tmp_path_factory: pytest.TempPathFactory) -> dict:
    """``gcs-planner rehearse --planner orbit --hours 0.1 --json --quiet`` as a process (the
    winter dawn, lockstep, calm): its summary (tests/test_live_layout.py, test_live_foxglove.py,
    test_rehearsal.py)."""
    import subprocess
    import sys

    from helpers import run_once

    def make(d: Path) -> dict:
        res = subprocess.run(
            [sys.executable, "-m", "gcs_planner.cli", *ORBIT_CLI_ARGS, "--out", str(d)],
            capture_output=True,
            text=True,
            timeout=300,
        )
        assert res.returncode == 0, res.stderr
        return json.loads(res.stdout)

    return run_once(tmp_path_factory, "orbit-cli", make)


@pytest.fixture(scope="session")
def published_nmpc(params: AircraftParams):
    """An NMPC solver of the published configuration (``NmpcSolver(params, NmpcConfig())``), built
    once a process (about 3 s): a solve keeps no state between calls, so the tests that only
    solve with it share it (tests/test_nmpc.py, test_nmpc_worker.py, test_memory_loop.py,
    test_battery_empty.py; test_day_optimal_planner.py only for its config, grid and station)."""
    from gcs_planner.nmpc import NmpcConfig, NmpcSolver

    return NmpcSolver(params, NmpcConfig())


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_protocol(item: pytest.Item, nextitem: pytest.Item | None):  # noqa: ANN201 (a hook wrapper)
    """With ``HALE_CPU_PROFILE=FILE``, append each test's wall and CPU seconds (this process and
    the children it waited for; and the whole machine's, which with ``-n 0`` is the test's) to
    FILE as a JSON line: where the suite's CPU goes, which the 2 cores bound (durations alone
    do not tell a test that waits from one that computes)."""
    out = os.environ.get("HALE_CPU_PROFILE")
    if not out:
        yield
        return
    t0, w0, m0 = os.times(), time.monotonic(), _machine_cpu_s()
    yield
    t1, w1, m1 = os.times(), time.monotonic(), _machine_cpu_s()
    cpu = sum(t1[:4]) - sum(t0[:4])
    row = {
        "id": item.nodeid,
        "cpu": round(cpu, 2),
        "wall": round(w1 - w0, 2),
        "machine_cpu": round(m1 - m0, 2),
        "end": round(time.time(), 2),  # the run's timeline: which tests ran together, and how busy the machine was
        "worker": os.environ.get("PYTEST_XDIST_WORKER", ""),
    }
    with open(out, "a") as f:
        f.write(json.dumps(row) + "\n")


def _machine_cpu_s() -> float:
    """CPU seconds the whole machine spent busy since boot (/proc/stat: user, nice, system, irq,
    softirq): with ``-n 0`` the difference over a test is its CPU, every process it started
    included, whether waited for or not."""
    with open("/proc/stat") as f:
        fields = f.readline().split()[1:]
    ticks = sum(int(fields[i]) for i in (0, 1, 2, 5, 6))
    return ticks / os.sysconf("SC_CLK_TCK")

"""gcs-planner sweep: specs validated at load, model-mode rows, re-runs skip finished cases,
a polar night is a failed row, the Dask cluster gives the local rows, figures, table12 preset."""

from __future__ import annotations

import dataclasses
import json
import subprocess
from collections.abc import Iterator
from pathlib import Path

import pytest
from helpers import alive, children_of, free_tcp_port

import gcs_planner.runs.rehearse  # noqa: F401  (imported outside capsys: its Progress binds sys.stderr at import)
from gcs_planner.cli import main
from gcs_planner.sweep.runner import make_batches, run_sweep
from gcs_planner.sweep.spec import load_spec, spec_from_mapping
from sitl_aircraft.params import ConfigError

SMALL = {"sweep": {"latitude_deg": [20.0, 40.0], "date": {"from": "2026-01-01", "to": "2026-01-05", "step_days": 2}}}
#: columns that differ between two runs of the same case (wall-clock)
WALL = {"wall_s"}


def _same(a: list[dict], b: list[dict]) -> None:
    assert len(a) == len(b)
    for ra, rb in zip(a, b):
        assert {k: v for k, v in ra.items() if k not in WALL} == {k: v for k, v in rb.items() if k not in WALL}


def test_spec_expands_the_product_and_date_ranges() -> None:
    spec = spec_from_mapping(
        {
            "reserve_soc": 0.1,
            "sweep": {
                **SMALL["sweep"],
                "planner": ["orbit", "state-machine"],
                "battery.specific_energy_Wh_per_kg": [200, 250],
            },
        }
    )
    cases = spec.cases()
    assert len(cases) == 2 * 2 * 3 * 2
    assert sorted({c.date for c in cases}) == ["2026-01-01", "2026-01-03", "2026-01-05"]
    assert {c.overrides for c in cases} == {
        (("battery.specific_energy_Wh_per_kg", 200),),
        (("battery.specific_energy_Wh_per_kg", 250),),
    }
    assert len({c.key for c in cases}) == len(cases)
    assert spec.cases()[0].key == cases[0].key  # stable
    assert set(spec.varying()) == {"planner", "date", "latitude_deg", "battery.specific_energy_Wh_per_kg"}
    # one batch per group of (aircraft values, planner, radius, hours): dates and sites share a batch
    batches = make_batches(cases, workers=1)
    assert len(batches) == 4 and all(len(b) == 6 for b in batches)
    year = spec_from_mapping({"sweep": {"date": {"from": "2026-01-01", "to": "2026-12-31"}}})
    assert len(year.cases()) == 365
    # each worker's first batch is small (the first rows within seconds); every case once
    batches = make_batches(year.cases(), workers=2)
    assert [len(b) for b in batches] == [8, 8, 38, 38, 46, 46, 46, 46, 46, 43]
    assert sorted(c.key for b in batches for c in b) == sorted(c.key for c in year.cases())


@pytest.mark.parametrize(
    "data, words",
    [
        ({"sweep": {"planer": ["orbit"]}}, "'planer'"),
        ({"sweep": {"planner": ["fast"]}}, "planner"),
        ({"sweep": {"mode": "sim"}}, "mode"),
        ({"sweep": {"latitude_deg": [95.0]}}, "latitude_deg"),
        ({"sweep": {"date": ["2026-13-01"]}}, "2026-13-01"),
        ({"sweep": {"date": {"from": "2026-01-01"}}}, "date"),
        ({"sweep": {"date": "2026-01-01", "season": "winter"}}, "season and date"),
        ({"sweep": {"battery.mass": [-1.0]}}, "battery.mass"),
        ({"sweep": {"battery.bogus": [1.0]}}, "battery.bogus"),
        ({"sweep": {"site.latitude_deg": [1.0]}}, "latitude_deg"),
        ({"sweep": {"hours": [0.0]}}, "hours"),
        ({"sweep": {"station_radius_m": [5.0]}}, "station_radius_m"),
        ({"sweep": {"latitude_deg": []}}, "empty"),
        ({"reserve_soc": 1.5, "sweep": {"hours": 24}}, "reserve_soc"),
        ({"speed": 2, "sweep": {"hours": 24}}, "speed"),
        ({"aircraft": "nope", "sweep": {"hours": 24}}, "nope"),
        ({}, "[sweep]"),
    ],
)
def test_bad_specs_are_one_line_errors(data: dict, words: str) -> None:
    with pytest.raises(ConfigError) as e:
        spec_from_mapping(data, "spec.toml")
    assert words in str(e.value) and "\n" not in str(e.value)


def test_bad_spec_file_on_the_command_line(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    f = tmp_path / "bad.toml"
    f.write_text('[sweep]\nlatitude_deg = [10, "north"]\n')
    assert main(["sweep", str(f), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip()
    assert "latitude_deg" in err and "\n" not in err
    f.write_text("[sweep\n")
    assert main(["sweep", str(f)]) == 2
    assert "not valid TOML" in capsys.readouterr().err
    assert main(["sweep", str(tmp_path / "missing.toml")]) == 2


@pytest.mark.slow  # about 4 s: a model sweep and its calendar
def test_model_sweep_rows_rerun_and_calendar(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    spec_file = tmp_path / "small.toml"
    spec_file.write_text(
        '[sweep]\nlatitude_deg = [20.0, 40.0]\ndate = {from = "2026-01-01", to = "2026-01-05", step_days = 2}\n'
    )
    out = tmp_path / "out"
    assert main(["sweep", str(spec_file), "--out", str(out), "--workers", "1", "--json"]) == 0
    s = json.loads(capsys.readouterr().out)
    assert (s["n_cases"], s["n_failed"]) == (6, 0) and len(s["results"]) == 6
    r = {(x["latitude_deg"], x["date"]): x for x in s["results"]}
    low, high = r[(20.0, "2026-01-03")], r[(40.0, "2026-01-03")]
    # the published aircraft keeps a winter station at 20 deg, not at 40 deg (its battery runs short)
    assert low["survives"] and low["margin_MJ"] > 0 and low["E_gain_MJ"] > 0
    assert not high["survives"] and high["margin_MJ"] < 0 and high["E_gain_MJ"] < 0
    # E_gain: 24 h after the start (the same time of day); the row's end is the next morning's lowest battery, later and
    # lower
    assert low["E_gain_MJ"] >= low["E_end_MJ"] - low["E_start_MJ"] - 1e-9 and low["t_min_utc"] > low["t_start_utc"]
    for col in ("E_end_MJ", "E_min_MJ", "margin_MJ", "survives", "wall_s", "status", "case_key"):
        assert col in low
    assert (out / "results.csv").is_file() and (out / "results.parquet").is_file()
    png = out / "calendar.png"
    assert png.is_file() and png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"

    import pandas as pd

    assert len(pd.read_parquet(out / "results.parquet")) == 6
    # a re-run with one more latitude runs the new cases only, and the old rows come back equal
    spec_file.write_text(
        '[sweep]\nlatitude_deg = [20.0, 40.0, 30.0]\ndate = {from = "2026-01-01", to = "2026-01-05", step_days = 2}\n'
    )
    assert main(["sweep", str(spec_file), "--out", str(out), "--workers", "1", "--json"]) == 0
    s2 = json.loads(capsys.readouterr().out)
    assert (s2["n_cases"], s2["n_skipped"]) == (9, 6)
    first = {x["case_key"]: x for x in s2["results"]}
    _same(s["results"], [first[x["case_key"]] for x in s["results"]])
    assert [x["wall_s"] for x in s["results"]] == [
        first[x["case_key"]]["wall_s"] for x in s["results"]
    ]  # not run again


def test_polar_night_is_a_failed_row(tmp_path: Path) -> None:
    spec = spec_from_mapping({"sweep": {"latitude_deg": [80.0, 30.0], "date": ["2026-12-21"]}})
    s = run_sweep(spec, tmp_path, workers=1, progress=False)
    polar, ok = s["results"]
    assert polar["status"] == "failed" and "does not rise" in polar["error"] and polar["E_end_MJ"] is None
    assert ok["status"] == "ok" and s["n_failed"] == 1
    # a re-run skips the finished case and runs the failed one again
    again = run_sweep(spec, tmp_path, workers=1, progress=False)
    assert (again["n_skipped"], again["n_failed"]) == (1, 1)
    # a smaller spec reports its own rows; the file keeps the others after them
    import pandas as pd

    one = run_sweep(
        spec_from_mapping({"sweep": {"latitude_deg": 30.0, "date": "2026-12-21"}}), tmp_path, workers=1, progress=False
    )
    assert (one["n_cases"], one["n_skipped"], len(one["results"])) == (1, 1, 1)
    assert list(pd.read_csv(tmp_path / "results.csv")["latitude_deg"]) == [30.0, 80.0]


@pytest.mark.slow  # about 2.3 s
def test_radius_and_line_figures(tmp_path: Path) -> None:
    spec = spec_from_mapping({"sweep": {"station_radius_m": [3000.0, 6000.0], "planner": "orbit", "hours": 6}})
    s = run_sweep(spec, tmp_path, workers=1, progress=False)
    assert [Path(f).name for f in s["figures"]] == ["radius.png"]
    assert [r["status"] for r in s["results"]] == ["ok", "ok"]
    assert s["results"][0]["E_end_MJ"] != s["results"][1]["E_end_MJ"]  # the orbit's bank, hence power and sun, change
    s = run_sweep(
        spec_from_mapping({"sweep": {"latitude_deg": [0.0, 30.0], "hours": 6}}),
        tmp_path / "l",
        workers=1,
        progress=False,
    )
    assert [Path(f).name for f in s["figures"]] == ["line-latitude_deg.png"]


def test_table12_preset_is_a_rehearsal_spec() -> None:
    spec = load_spec("table12")
    cases = spec.cases()
    assert len(cases) == 12 and {c.mode for c in cases} == {"rehearsal"}
    assert {c.season for c in cases} == {"winter", "spring", "summer", "fall"}
    assert {c.planner for c in cases} == {"orbit", "state-machine", "nmpc"}


#: Two short rehearsal cases (orbit, 3 min from the dawn of 2026-06-01 at 20 and 40 deg N).
REHEARSAL_SPEC = {
    "sweep": {
        "mode": "rehearsal",
        "planner": "orbit",
        "date": "2026-06-01",
        "latitude_deg": [20.0, 40.0],
        "hours": 0.05,
    }
}


@pytest.fixture(scope="session")
def local_rehearsals(tmp_path_factory: pytest.TempPathFactory) -> dict:
    """The rehearsal spec on the local pool (two workers), once for the module: read by the
    row test and compared with the Dask cluster's rows."""
    out = tmp_path_factory.mktemp("local-rehearsals")
    return run_sweep(spec_from_mapping(REHEARSAL_SPEC), out, workers=2, progress=False, figures=False)


@pytest.mark.slow
def test_rehearsal_sweep_row(local_rehearsals: dict) -> None:
    """A short rehearsal case: its row has the recording and the energy it recorded."""
    for r, lat in zip(local_rehearsals["results"], (20.0, 40.0)):
        assert r["status"] == "ok", r["error"]
        assert r["latitude_deg"] == lat and r["mode"] == "rehearsal"
        assert Path(r["mcap"]).is_file() and r["E_min_MJ"] <= r["E_start_MJ"]
        assert r["t_start_utc"].startswith("2026-06-01")


def _descendants(pid: int) -> set[int]:
    import psutil

    try:
        return {p.pid for p in psutil.Process(pid).children(recursive=True)}
    except psutil.NoSuchProcess:
        return set()


def _stop(proc: "subprocess.Popen[bytes]") -> None:
    import signal
    import subprocess

    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)  # dask's own clean shutdown (the worker's nanny ends its worker process)
        try:
            proc.wait(timeout=20)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(timeout=10)


@dataclasses.dataclass
class Cluster:
    """The README's one-machine Dask cluster, started as processes."""

    address: str
    worker: "subprocess.Popen[bytes]"
    worker_cwd: Path  # the worker's working directory: nothing may be written there
    scratch: Path


@pytest.fixture(scope="module")
def dask_cluster(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Cluster]:
    """``dask scheduler`` and ``dask worker`` (two processes of one thread, as the README's) on 127.0.0.1, started
    as subprocesses once for the module's Dask tests and stopped after them (their own clean
    shutdown, SIGINT); the worker's working directory is still empty then.  Module-scoped: an
    idle cluster of these four processes takes about a sixth of a core (heartbeats, system
    monitors), which a session-scoped one took from every test after the module's."""
    import sys

    from distributed import Client

    tmp = tmp_path_factory.mktemp("dask")
    dask_bin = Path(sys.executable).with_name("dask")
    port, dash = free_tcp_port(), free_tcp_port()
    address = f"tcp://127.0.0.1:{port}"
    worker_cwd, scratch = tmp / "worker-cwd", tmp / "scratch"
    for d in (worker_cwd, scratch):
        d.mkdir()
    logs = [open(tmp / f"{n}.log", "wb") for n in ("scheduler", "worker")]
    scheduler = subprocess.Popen(
        [
            str(dask_bin),
            "scheduler",
            "--host",
            "127.0.0.1",
            "--port",
            str(port),
            "--dashboard-address",
            f"127.0.0.1:{dash}",
        ],
        cwd=scratch,
        stdout=logs[0],
        stderr=subprocess.STDOUT,
    )
    worker = None
    try:
        worker = subprocess.Popen(
            [
                str(dask_bin),
                "worker",
                address,
                "--host",
                "127.0.0.1",
                "--nworkers",
                "2",
                "--nthreads",
                "1",
                "--no-dashboard",
                "--local-directory",
                str(scratch),
            ],
            cwd=worker_cwd,
            stdout=logs[1],
            stderr=subprocess.STDOUT,
        )
        with Client(address, timeout="30s") as c:
            c.wait_for_workers(2, timeout=60)
        yield Cluster(address, worker, worker_cwd, scratch)
    finally:
        if worker is not None:
            _stop(worker)
        _stop(scheduler)
        for f in logs:
            f.close()
    assert list(worker_cwd.iterdir()) == []


@pytest.mark.slow
def test_dask_cluster_gives_the_local_rows(tmp_path: Path, dask_cluster: Cluster) -> None:
    """2 latitudes x 3 dates of the model on the Dask cluster's two worker processes: the same
    rows as the local pool's (two worker processes); a re-run there skips them all."""
    spec = spec_from_mapping(SMALL)
    local = run_sweep(spec, tmp_path / "local", workers=2, progress=False)
    dask = run_sweep(spec, tmp_path / "dask", scheduler=dask_cluster.address, progress=False)
    assert (dask["n_cases"], dask["n_failed"]) == (6, 0)
    _same(local["results"], dask["results"])
    again = run_sweep(spec, tmp_path / "dask", scheduler=dask_cluster.address, progress=False)
    assert again["n_skipped"] == 6
    assert Path(dask["figures"][0]).name == "calendar.png"
    assert list(dask_cluster.worker_cwd.iterdir()) == []


@pytest.mark.slow
def test_rehearsal_sweep_on_a_dask_scheduler_and_worker(
    tmp_path: Path, local_rehearsals: dict, dask_cluster: Cluster
) -> None:
    """The README's one-machine cluster (``dask scheduler`` and ``dask worker`` on 127.0.0.1,
    started as subprocesses: the module's): a two-case rehearsal sweep there gives the local
    pool's rows (energies to the printed digits, the same status), its recordings land in the
    sweep's directory (resolved before submission), the worker's working directory stays empty,
    and no process the cases started outlives them."""
    import os
    import time

    spec = spec_from_mapping(REHEARSAL_SPEC)
    local = local_rehearsals
    assert [r["status"] for r in local["results"]] == ["ok", "ok"], [r["error"] for r in local["results"]]
    address, worker, worker_cwd = dask_cluster.address, dask_cluster.worker, dask_cluster.worker_cwd
    client_cwd = tmp_path / "client-cwd"
    client_cwd.mkdir()
    before = _descendants(worker.pid)
    cwd = os.getcwd()
    os.chdir(client_cwd)  # a relative --out is the client's, not the worker's
    try:
        on_dask = run_sweep(spec, "out", scheduler=address, progress=False, figures=False)
    finally:
        os.chdir(cwd)
    out = client_cwd / "out"
    assert on_dask["out"] == str(out)
    assert [r["status"] for r in on_dask["results"]] == ["ok", "ok"], [r["error"] for r in on_dask["results"]]
    for a, b in zip(local["results"], on_dask["results"]):
        assert (a["latitude_deg"], a["status"]) == (b["latitude_deg"], b["status"])
        for k in ("E_start_MJ", "E_end_MJ", "E_min_MJ", "margin_MJ"):
            assert f"{a[k]:.2f}" == f"{b[k]:.2f}", k
        assert Path(b["mcap"]).parent == out / "logs" and Path(b["mcap"]).is_file()
    assert list(worker_cwd.iterdir()) == []
    assert sorted(p.name for p in client_cwd.iterdir()) == ["out"]
    deadline = time.monotonic() + 10.0
    while _descendants(worker.pid) - before and time.monotonic() < deadline:
        time.sleep(0.2)
    assert not _descendants(worker.pid) - before  # no case or vehicle left behind


@pytest.mark.slow
def test_failed_rehearsal_case_line_names_the_whole_case(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture
) -> None:
    """A rehearsal case that cannot start (a polar night) is a failed row whose line on stderr
    names every value of the case, the aircraft's own (longitude, radius) where the spec gives
    none; nothing is written outside the sweep's directory (a relative --out is the caller's)."""
    monkeypatch.chdir(tmp_path)
    (tmp_path / "polar.toml").write_text(
        '[sweep]\nmode = "rehearsal"\nplanner = "orbit"\ndate = "2026-12-21"\n'
        'latitude_deg = 80.0\nhours = 0.05\n"battery.specific_energy_Wh_per_kg" = 300\n'
    )
    assert main(["sweep", "polar.toml", "--out", "out", "--workers", "1"]) == 0
    err = capsys.readouterr().err
    (line,) = [ln for ln in err.splitlines() if "failed:" in ln]
    for words in (
        "2026-12-21",
        "80.0000",
        "-106.6056",
        "radius 3000 m",
        "orbit",
        "0.05 h",
        "rehearsal",
        "martin2018",
        "battery.specific_energy_Wh_per_kg=300",
        "does not rise",
    ):
        assert words in line, (words, line)
    assert "None" not in line
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out", "polar.toml"]


def test_a_spec_of_more_than_the_case_limit_is_one_line_before_anything_is_listed(tmp_path: Path) -> None:
    """10^7 cases (1000 latitudes x 10^4 what-if values) are refused at load, in one line naming
    the dimensions, without building them (the list alone took 3.8 GB)."""
    from gcs_planner.sweep.spec import MAX_CASES

    lats = [round(-60.0 + 0.12 * i, 2) for i in range(1000)]
    scale = [round(0.5 + 1e-4 * i, 4) for i in range(10_000)]
    with pytest.raises(ConfigError) as exc:
        spec_from_mapping({"sweep": {"latitude_deg": lats, "panel.efficiency_scale": scale}})
    msg = str(exc.value)
    assert "\n" not in msg and "10,000,000 cases" in msg and f"{MAX_CASES:,}" in msg and "1000 latitude_deg" in msg


def _start_pool_sweep(tmp_path: Path, ignore_sigint: bool = False) -> tuple[subprocess.Popen, list[int]]:
    import signal
    import sys
    import time

    spec = tmp_path / "long.toml"
    spec.write_text(
        # 2190 cases: still running when the first rows are written (a forecast takes about 20 ms)
        '[sweep]\nlatitude_deg = [0.0, 5.0, 10.0, 15.0, 20.0, 25.0]\ndate = {from = "2026-01-01", to = "2026-12-31"}\n'
    )
    proc = subprocess.Popen(
        [sys.executable, "-m", "gcs_planner.cli", "sweep", str(spec), "--out", str(tmp_path / "out"), "--workers", "2"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,  # its own process group: Ctrl-C at its terminal is a SIGINT to the group
        # started as by a parent that ignores SIGINT (inherited): Ctrl-C must stop it all the same
        preexec_fn=(lambda: signal.signal(signal.SIGINT, signal.SIG_IGN)) if ignore_sigint else None,
    )
    deadline = time.monotonic() + 60.0
    workers: list[int] = []
    while time.monotonic() < deadline and not (tmp_path / "out" / "results.csv").is_file():
        time.sleep(0.2)
    workers = [p for p in children_of(proc.pid) if "spawn_main" in (Path("/proc") / str(p) / "cmdline").read_text()]
    assert len(workers) >= 2, "the sweep's pool workers did not start"
    return proc, workers


@pytest.mark.slow
@pytest.mark.skipif(not __import__("sys").platform.startswith("linux"), reason="PR_SET_PDEATHSIG is Linux's")
@pytest.mark.parametrize("ignore_sigint", [False, True], ids=["default", "inherited-ignore"])
def test_ctrl_c_stops_a_pool_sweep_without_a_traceback_and_keeps_its_rows(tmp_path: Path, ignore_sigint: bool) -> None:
    import os
    import signal
    import time

    proc, workers = _start_pool_sweep(tmp_path, ignore_sigint)
    os.killpg(proc.pid, signal.SIGINT)
    try:
        out, err = proc.communicate(timeout=60)
    except subprocess.TimeoutExpired:  # seen once in a full suite, not reproduced: leave nothing running
        os.killpg(proc.pid, signal.SIGKILL)
        raise
    assert "Traceback" not in err and "KeyboardInterrupt" not in err, err[-2000:]
    assert proc.returncode != 0
    time.sleep(0.5)
    assert not [w for w in workers if alive(w)]
    import pandas as pd

    rows = pd.read_csv(tmp_path / "out" / "results.csv")
    assert len(rows) > 0 and set(rows["status"]) == {"ok"}


@pytest.mark.wall_clock
@pytest.mark.slow
@pytest.mark.skipif(not __import__("sys").platform.startswith("linux"), reason="PR_SET_PDEATHSIG is Linux's")
def test_a_killed_pool_sweep_leaves_no_worker(tmp_path: Path) -> None:
    import os
    import signal
    import time

    proc, workers = _start_pool_sweep(tmp_path)
    os.kill(proc.pid, signal.SIGKILL)
    proc.communicate(timeout=30)
    deadline = time.monotonic() + 5.0
    while time.monotonic() < deadline and any(alive(w) for w in workers):
        time.sleep(0.1)
    assert not [w for w in workers if alive(w)]

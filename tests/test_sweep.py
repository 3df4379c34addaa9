"""gcs-planner sweep: specs validated at load, model-mode rows, re-runs skip finished cases,
a polar night is a failed row, the Dask cluster gives the local rows, figures, table12 preset."""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

import pytest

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


@pytest.mark.slow
def test_dask_local_cluster_gives_the_local_rows(tmp_path: Path) -> None:
    """2 latitudes x 3 dates on a LocalCluster of two worker processes: the same rows as the
    local pool's."""
    from distributed import LocalCluster

    spec = spec_from_mapping(SMALL)
    local = run_sweep(spec, tmp_path / "local", workers=2, progress=False)
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
        dask = run_sweep(spec, tmp_path / "dask", scheduler=cluster.scheduler_address, progress=False)
        assert (dask["n_cases"], dask["n_failed"]) == (6, 0)
        _same(local["results"], dask["results"])
        again = run_sweep(spec, tmp_path / "dask", scheduler=cluster.scheduler_address, progress=False)
        assert again["n_skipped"] == 6
    assert Path(dask["figures"][0]).name == "calendar.png"


@pytest.mark.slow
def test_rehearsal_sweep_row(tmp_path: Path) -> None:
    """A short rehearsal case: its row has the recording and the energy it recorded."""
    spec = spec_from_mapping(
        {"sweep": {"mode": "rehearsal", "planner": "orbit", "date": "2026-06-01", "latitude_deg": 30.0, "hours": 0.25}}
    )
    s = run_sweep(spec, tmp_path, workers=1, progress=False)
    (r,) = s["results"]
    assert r["status"] == "ok", r["error"]
    assert Path(r["mcap"]).is_file() and r["E_min_MJ"] <= r["E_start_MJ"]
    assert r["t_start_utc"].startswith("2026-06-01")


def _free_tcp_port() -> int:
    import socket

    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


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


@pytest.mark.slow
def test_rehearsal_sweep_on_a_dask_scheduler_and_worker(tmp_path: Path) -> None:
    """The README's one-machine cluster (``dask scheduler`` and ``dask worker`` on 127.0.0.1,
    started as subprocesses): a two-case rehearsal sweep there gives the local pool's rows
    (energies to the printed digits, the same status), its recordings land in the sweep's
    directory (resolved before submission), the worker's working directory stays empty, and
    no process the cases started outlives them."""
    import os
    import subprocess
    import sys
    import time

    from distributed import Client

    spec = spec_from_mapping(
        {
            "sweep": {
                "mode": "rehearsal",
                "planner": "orbit",
                "date": "2026-06-01",
                "latitude_deg": [20.0, 40.0],
                "hours": 0.05,
            }
        }
    )
    local = run_sweep(spec, tmp_path / "local", workers=2, progress=False, figures=False)
    assert [r["status"] for r in local["results"]] == ["ok", "ok"], [r["error"] for r in local["results"]]

    dask_bin = Path(sys.executable).with_name("dask")
    port, dash = _free_tcp_port(), _free_tcp_port()
    address = f"tcp://127.0.0.1:{port}"
    worker_cwd, scratch, client_cwd = (tmp_path / d for d in ("worker-cwd", "scratch", "client-cwd"))
    for d in (worker_cwd, scratch, client_cwd):
        d.mkdir()
    logs = [open(tmp_path / f"{n}.log", "wb") for n in ("scheduler", "worker")]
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
                "1",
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
            c.wait_for_workers(1, timeout=60)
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
        assert not _descendants(worker.pid) - before  # no case, vehicle or forecast worker left behind
    finally:
        if worker is not None:
            _stop(worker)
        _stop(scheduler)
        for f in logs:
            f.close()
    assert list(worker_cwd.iterdir()) == []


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

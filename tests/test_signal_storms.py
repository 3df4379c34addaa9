"""Signal storms: five signals within about 100 us at the vehicle (SIGTERM / SIGINT) and at the
ground station (SIGINT) never hang a process; each exits cleanly.  A ground station killed with
SIGKILL leaves no process of its run behind (the children die with it,
:func:`gcs_planner.child_process.die_with_parent`)."""

from __future__ import annotations

import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from helpers import alive, free_udp_port

from sitl_aircraft.signals import StopFlag

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="/proc, PR_SET_PDEATHSIG")


def _storm(pid: int, signums: list[int]) -> float:
    """Send ``signums`` to ``pid`` back to back; the wall seconds they took."""
    tic = time.perf_counter()
    for s in signums:
        os.kill(pid, s)
    return time.perf_counter() - tic


def _wait_text(path: Path, text: str, proc: subprocess.Popen, timeout: float = 120.0) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if path.exists() and text in path.read_text(errors="replace"):
            return
        assert proc.poll() is None, f"ended before saying {text!r}: {path.read_text(errors='replace')[-2000:]}"
        time.sleep(0.02)
    raise AssertionError(f"{text!r} not said within {timeout:.0f} s")


def _descendants(pid: int) -> set[int]:
    out: set[int] = set()
    todo = [pid]
    while todo:
        p = todo.pop()
        for task in Path(f"/proc/{p}/task").glob("*"):
            try:
                kids = [int(k) for k in (task / "children").read_text().split()]
            except OSError:
                continue
            for k in kids:
                if k not in out:
                    out.add(k)
                    todo.append(k)
    return out


def test_the_stop_flag_handler_nests():
    flag = StopFlag()
    assert not flag.is_set()
    flag.handler(signal.SIGTERM, None)
    flag.handler(signal.SIGINT, None)  # as if it interrupted itself: nothing to wait for
    assert flag.is_set() and flag.signum == signal.SIGTERM


def _vehicle(log: Path) -> subprocess.Popen:
    cmd = [
        sys.executable,
        "-m",
        "sitl_aircraft.cli",
        "--lockstep",
        "--gcs",
        f"udpout:127.0.0.1:{free_udp_port()}",
        "--hours",
        "1",
    ]
    return subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=log.open("w"))


def vehicle_storms(tmp_path: Path, n: int, rng: random.Random, tag: str = "") -> list[dict]:
    """``n`` vehicles started at once, each sent a storm of five SIGTERM / SIGINT (random) up to
    0.2 s after it said it flies: per vehicle, whether it hung (no exit within 20 s; then
    killed), its exit status, whether it said it stopped without a traceback, its log's tail and
    the storm's wall seconds (also benchmarks/bench_soak.py)."""
    procs = []
    for i in range(n):
        log = tmp_path / f"vehicle{tag}-{i}.log"
        procs.append((_vehicle(log), log))
    took = []
    for proc, log in procs:
        _wait_text(log, "flying from", proc)
        time.sleep(rng.uniform(0.0, 0.2))
        took.append(_storm(proc.pid, [rng.choice((signal.SIGTERM, signal.SIGINT)) for _ in range(5)]))
    out = []
    for (proc, log), t in zip(procs, took):
        try:
            rc, hung = proc.wait(timeout=20.0), False
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(10.0)
            rc, hung = None, True
        text = log.read_text()
        clean = "stopped after" in text and "Traceback" not in text
        out.append({"hung": hung, "rc": rc, "clean": clean, "tail": text[-1000:], "storm_s": t})
    return out


@pytest.mark.slow  # about 4 s: a vehicle
def test_a_signal_storm_stops_the_vehicle_cleanly(tmp_path):
    """One vehicle, one storm; the repeated trials (20 vehicles, four at a time) and the storms'
    own duration (tens of us) are benchmarks/bench_soak.py's (``vehicle-storm``)."""
    for r in vehicle_storms(tmp_path, 1, random.Random()):
        assert not r["hung"], f"the vehicle hung after a signal storm: {r['tail']}"
        assert r["rc"] == 0, r["tail"]
        assert r["clean"], r["tail"]


def _rehearsal(out: Path, planner: str) -> subprocess.Popen:
    out.mkdir(parents=True, exist_ok=True)
    return subprocess.Popen(
        [
            sys.executable,
            "-m",
            "gcs_planner.cli",
            "rehearse",
            "--hours",
            "2",
            "--planner",
            planner,
            "--out",
            str(out),
            "--json",
        ],
        stdout=subprocess.DEVNULL,
        stderr=(out / "gs.err").open("w"),
    )


def _vehicle_log(out: Path, proc: subprocess.Popen) -> Path:
    deadline = time.monotonic() + 120.0
    while time.monotonic() < deadline:
        logs = list(out.glob("*.vehicle.log"))
        if logs:
            return logs[0]
        assert proc.poll() is None, (out / "gs.err").read_text()[-2000:]
        time.sleep(0.05)
    raise AssertionError("no vehicle log")


def ground_station_storm(out: Path, planner: str, rng: random.Random) -> dict:
    """A rehearsal sent five SIGINTs back to back up to 3 s after its vehicle flies: whether it
    hung (no exit within 60 s; then killed), its exit status and stderr, the children it left
    alive 1 s after it ended and the storm's wall seconds (also benchmarks/bench_soak.py)."""
    gs = _rehearsal(out, planner)
    _wait_text(_vehicle_log(out, gs), "flying from", gs)
    time.sleep(rng.uniform(0.0, 3.0))
    kids = _descendants(gs.pid)
    took = _storm(gs.pid, [signal.SIGINT] * 5)
    try:
        rc, hung = gs.wait(timeout=60.0), False
    except subprocess.TimeoutExpired:
        gs.kill()
        gs.wait(10.0)
        rc, hung = None, True
    err = (out / "gs.err").read_text()
    time.sleep(1.0)
    left = [k for k in kids if alive(k)]
    for k in left:
        os.kill(k, signal.SIGKILL)
    return {"hung": hung, "rc": rc, "err": err, "left": left, "storm_s": took}


@pytest.mark.slow  # about 10 s: an NMPC rehearsal stopped by a storm of Ctrl-Cs
def test_a_sigint_storm_stops_the_ground_station_cleanly(tmp_path):
    """One storm at an NMPC rehearsal (the most children: the vehicle and the NMPC's solver); the
    repeated trials, NMPC and orbit in turn, and the storms' own duration are
    benchmarks/bench_soak.py's (``gs-storm``)."""
    r = ground_station_storm(tmp_path / "run", "nmpc", random.Random())
    assert not r["hung"], "the ground station hung after a SIGINT storm"
    assert r["rc"] == 130, (r["rc"], r["err"][-2000:])
    assert "Traceback" not in r["err"], r["err"][-3000:]
    assert not r["left"], "children left behind"


def ground_station_kill(out: Path, rng: random.Random) -> dict:
    """An NMPC rehearsal killed with SIGKILL up to 4 s after its vehicle flies: its children
    and those still alive 5 s later (then killed) (also benchmarks/bench_soak.py)."""
    gs = _rehearsal(out, "nmpc")
    _wait_text(_vehicle_log(out, gs), "flying from", gs)
    time.sleep(rng.uniform(0.0, 4.0))
    kids = _descendants(gs.pid)
    gs.kill()
    gs.wait(timeout=10.0)
    deadline = time.monotonic() + 5.0
    while time.monotonic() < deadline and any(alive(k) for k in kids):
        time.sleep(0.05)
    left = [k for k in kids if alive(k)]
    for k in left:
        os.kill(k, signal.SIGKILL)
    return {"kids": kids, "left": left}


@pytest.mark.wall_clock
@pytest.mark.slow  # about 8 s: a rehearsal killed with SIGKILL
def test_a_killed_ground_station_leaves_no_process_behind(tmp_path):
    """One kill; the repeated trials are benchmarks/bench_soak.py's (``gs-kill``)."""
    r = ground_station_kill(tmp_path / "run", random.Random())
    assert r["kids"]  # the vehicle at least (and the NMPC's solver)
    assert not r["left"], f"{len(r['left'])} of {len(r['kids'])} children alive 5 s after the ground station was killed"

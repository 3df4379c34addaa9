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

from gcs_planner.runs.rehearse import free_udp_port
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


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


def test_the_stop_flag_handler_nests():
    flag = StopFlag()
    assert not flag.is_set()
    flag.handler(signal.SIGTERM, None)
    flag.handler(signal.SIGINT, None)  # as if it interrupted itself: nothing to wait for
    assert flag.is_set() and flag.signum == signal.SIGTERM


@pytest.mark.slow  # about 30 s: 20 vehicles, four at a time
def test_a_signal_storm_stops_the_vehicle_cleanly(tmp_path):
    rng = random.Random()
    tries, batch = 20, 4
    took = []
    for b in range(tries // batch):
        procs = []
        for i in range(batch):
            log = tmp_path / f"vehicle{b}-{i}.log"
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
            procs.append((subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=log.open("w")), log))
        for proc, log in procs:
            _wait_text(log, "flying from", proc)
            time.sleep(rng.uniform(0.0, 0.2))
            sigs = [rng.choice((signal.SIGTERM, signal.SIGINT)) for _ in range(5)]
            took.append(_storm(proc.pid, sigs))
        for proc, log in procs:
            try:
                rc = proc.wait(timeout=20.0)
            except subprocess.TimeoutExpired:
                proc.kill()
                raise AssertionError(f"the vehicle hung after a signal storm: {log.read_text()[-1000:]}") from None
            text = log.read_text()
            assert rc == 0, text[-1000:]
            assert "stopped after" in text and "Traceback" not in text
    assert (
        sorted(took)[len(took) // 2] < 1e-3
    )  # storms of tens of us (a loaded machine preempts the sender now and then)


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


@pytest.mark.slow  # about 1 min: five rehearsals stopped by a storm of Ctrl-Cs
def test_a_sigint_storm_stops_the_ground_station_cleanly(tmp_path):
    rng = random.Random()
    took = []
    for i in range(5):
        out = tmp_path / f"run{i}"
        gs = _rehearsal(out, "orbit" if i % 2 else "nmpc")
        _wait_text(_vehicle_log(out, gs), "flying from", gs)
        time.sleep(rng.uniform(0.0, 3.0))
        kids = _descendants(gs.pid)
        took.append(_storm(gs.pid, [signal.SIGINT] * 5))
        try:
            rc = gs.wait(timeout=60.0)
        except subprocess.TimeoutExpired:
            gs.kill()
            raise AssertionError(f"try {i}: the ground station hung after a SIGINT storm") from None
        err = (out / "gs.err").read_text()
        assert rc == 130, (i, rc, err[-2000:])
        assert "Traceback" not in err, err[-3000:]
        time.sleep(1.0)
        assert not [k for k in kids if _alive(k)], f"try {i}: children left behind"
    assert sorted(took)[len(took) // 2] < 1e-3


@pytest.mark.slow  # about 40 s: three rehearsals killed with SIGKILL
def test_a_killed_ground_station_leaves_no_process_behind(tmp_path):
    rng = random.Random()
    for i in range(3):
        out = tmp_path / f"run{i}"
        gs = _rehearsal(out, "nmpc")
        _wait_text(_vehicle_log(out, gs), "flying from", gs)
        time.sleep(rng.uniform(0.0, 4.0))
        kids = _descendants(gs.pid)
        assert kids  # the vehicle at least (and the NMPC's solver, the forecast worker)
        gs.kill()
        gs.wait(timeout=10.0)
        deadline = time.monotonic() + 5.0
        while time.monotonic() < deadline and any(_alive(k) for k in kids):
            time.sleep(0.05)
        left = [k for k in kids if _alive(k)]
        for k in left:
            os.kill(k, signal.SIGKILL)
        assert not left, f"try {i}: {len(left)} of {len(kids)} children alive 5 s after the ground station was killed"

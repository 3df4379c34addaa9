"""Issue 11: nothing lost on a crash.  ``kill -9`` of a rehearsal, ``gcs-planner recover``: the
recording holds the vehicle's telemetry up to at most 10 s of vehicle time before the kill, also
when the kill falls in a solve (the loop drains the link while the solver's process works).

The vehicle's time at the kill comes from its own log (``--log-level DEBUG``: every accepted plan
with its wall time): in lockstep it flies a period (80 s) in about 15 ms of wall time and the
ground station needs some 0.1-0.3 s of wall time to read and record those 80 s of telemetry, so
a plan accepted more than 0.3 s before the kill counts as flown to its ``next_due`` (where the
vehicle held), one accepted later from its t0 (the ground station died while the vehicle flew
it or while its telemetry was on the way: no recording can hold what arrives after the kill).  The vehicle may fly a plan it
received before the kill after it, so its closing line is only an upper bound."""

from __future__ import annotations

import datetime as dt
import json
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from gcs_planner.log.reader import open_recording, recover
from gcs_planner.log.topics import STATE_TOPIC


def _vehicle_seconds(log: Path, timeout: float = 30.0) -> float | None:
    """Vehicle seconds flown, from the vehicle's closing line (it stops on the ground station's
    death); None if it did not stop: an orphaned vehicle was seen to hang in a futex wait
    (a known, separate bug: the caller kills it and this test checks the recording only)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        m = re.search(r"stopped after (\d+) s of vehicle time", log.read_text(errors="replace") if log.exists() else "")
        if m:
            return float(m.group(1))
        time.sleep(0.2)
    return None


#: Wall time the ground station may take to read and record a period's telemetry (module docstring).
LATENCY_S = 0.3
_ACCEPTED = re.compile(r"^(\S+ \S+) sitl-aircraft DEBUG plan \d+ accepted: t0 ([\d.]+), next_due ([\d.]+)", re.M)


def _vehicle_time_at(log: Path, wall: float) -> float:
    """The vehicle's time at wall time ``wall`` (UNIX s) from its accepted plans (module docstring)."""
    t = -1.0
    for stamp, t0, due in _ACCEPTED.findall(log.read_text(errors="replace")):
        w = dt.datetime.strptime(stamp, "%Y-%m-%d %H:%M:%S,%f").timestamp()  # the vehicle logs local time
        if w < wall - LATENCY_S:
            t = max(t, float(due))
        elif w < wall:
            t = max(t, float(t0))
    assert t > 0, "no plan accepted before the kill"
    return t


#: Long solves: the answer of the solver's process is held back for 3 s of wall time while the
#: loop drains the link (as it does while the solver works), so a solve takes a few seconds of
#: wall time while the vehicle's 80 s of the period were flown at its start.
LONG_SOLVES = """
import time
import gcs_planner.nmpc.worker as W
_receive = W.SolverProcess._receive
def slow_receive(self):
    answer = _receive(self)
    end = time.monotonic() + 3.0
    while time.monotonic() < end:
        if self.on_iteration is not None:
            self.on_iteration()
        time.sleep(W.WAIT_S)
    return answer
W.SolverProcess._receive = slow_receive
"""


@pytest.mark.slow
@pytest.mark.parametrize("kill_after_s,long_solves", [(0.0, False), (0.037, False), (0.11, False), (0.21, False), (0.55, False),
                                                      (1.3, False), (2.9, False), (0.9, True), (2.2, True), (4.1, True), (6.3, True)])
def test_kill_9_of_a_rehearsal_loses_at_most_10_s_of_vehicle_time(tmp_path, kill_after_s, long_solves):
    script = ("from pathlib import Path\nfrom gcs_planner.rehearse import RehearsalConfig, rehearse\n"
              + (LONG_SOLVES if long_solves else "") +
              "if __name__ == '__main__':\n"
              f"    rehearse(RehearsalConfig(planner='nmpc', hours=6.0, out_dir=Path({str(tmp_path)!r}), progress=False,\n"
              "                             vehicle_args=('--log-level', 'DEBUG')))\n")
    cmd = [sys.executable, "-c", script]  # gcs-planner rehearse --planner nmpc --hours 6, without the CLI around it
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 120.0
        while time.monotonic() < deadline:  # some plans flown, then a kill at a different phase of the period
            logs = list(tmp_path.glob("*.vehicle.log"))
            if logs and len(_ACCEPTED.findall(logs[0].read_text(errors="replace"))) >= (2 if long_solves else 5):
                break
            time.sleep(0.2)
        time.sleep(kill_after_s)
        assert proc.poll() is None, "the rehearsal ended before the kill"
        kill_wall = time.time()
        proc.send_signal(signal.SIGKILL)
        proc.wait(10.0)
    finally:
        if proc.poll() is None:
            proc.kill()
    mcap = next(tmp_path.glob("rehearsal-*.mcap"))
    vlog = mcap.with_suffix(".vehicle.log")
    flown = _vehicle_seconds(vlog)
    if flown is None:
        subprocess.run(["pkill", "-9", "-f", str(tmp_path)], check=False)
    at_kill = _vehicle_time_at(vlog, kill_wall)
    out = tmp_path / "recovered.mcap"
    recover(mcap, out)
    rec = open_recording(out)
    times = [m.json()["t"] for m in rec.iter_messages([STATE_TOPIC])]
    assert len(times) > 100
    t_start = times[0]  # the vehicle's first state is at its start
    if flown is not None:
        assert at_kill <= t_start + flown + 0.5  # (its closing line rounds to the second)
    lost = at_kill - max(times)
    print(json.dumps({"kill_after_s": kill_after_s, "long_solves": long_solves, "vehicle_s_at_kill": at_kill - t_start, "vehicle_s_at_stop": flown,
                      "recorded_s": max(times) - t_start, "lost_s": lost}))
    assert lost <= 10.0

"""Issues 11 and 27: nothing lost on a crash.  ``kill -9`` of a lockstep NMPC rehearsal at
random moments, ``gcs-planner recover``: the recovered file holds the vehicle's flight to within
10 s of vehicle time of the vehicle's own record, and always its ``/config``.

The vehicle's own record is what it says it flew: its closing line ("stopped after N s of
vehicle time", written when it stops on the ground station's death) and its onboard log (every
HALE_STATE it sent, ``LOG.onboard``).  Nothing is forgiven: in lockstep the vehicle flies a
period (80 s) in about 15 ms of wall time, so a kill nearly always falls after the period was
flown and before the ground station recorded its telemetry, and the vehicle may fly a plan it
received before the kill after it; the recording alone then lacks up to a period, and
``recover`` takes those states from the vehicle's onboard log (``sitl_aircraft.onboard_log``),
as an autopilot's DataFlash log completes a ground station's tlog.  /config is flushed before
the vehicle starts, so a kill within a second of "flying from" leaves it too."""

from __future__ import annotations

import json
import random
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from gcs_planner.log.reader import open_recording
from gcs_planner.log.topics import CONFIG_TOPIC, STATE_TOPIC
from gcs_planner.tools.recover import recover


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


#: Kill moments: wall seconds after the vehicle's "flying from" line, drawn once (seeded): five
#: within the first 1.5 s (the /config case), the rest anywhere in the first minute of flight.
#: benchmarks/bench_soak.py (``crash``) kills at every one of them (and with long solves at 0.9
#: and 4.1 s); the tests at the earliest of each kind: 0.098 s (the /config case) and 3.425 s
#: (in flight: measured, the recording alone lacked 50 s there and the onboard log held them).
_RNG = random.Random(27)
KILLS = [round(_RNG.uniform(0.0, 1.5), 3) for _ in range(5)] + [round(_RNG.uniform(1.5, 12.0), 3) for _ in range(5)]
#: Every (kill_after_s, long_solves) of the benchmark.
ALL_KILLS = [(k, False) for k in KILLS] + [(0.9, True), (4.1, True)]
#: Those the tests kill at.
TEST_KILLS = [(min(KILLS[:5]), False), (min(KILLS[5:]), False)]


def _onboard_times(path: Path) -> list[float]:
    """Vehicle times (UNIX s) of the HALE_STATEs in the vehicle's onboard log."""
    from gcs_planner.link import state_from_msg
    from sitl_aircraft.dialect import hale
    from sitl_aircraft.onboard_log import read_frames

    mav = hale.MAVLink(None, 255, 190)
    out = []
    for raw in read_frames(path):
        mav.buf, mav.buf_index, mav.expected_length = bytearray(), 0, hale.HEADER_LEN_V1 + 2
        out += [
            state_from_msg(m).t for m in mav.parse_buffer(raw) or [] if m.get_msgId() == hale.MAVLINK_MSG_ID_HALE_STATE
        ]
    return out


def kill_trial(tmp_path: Path, kill_after_s: float, long_solves: bool) -> dict:
    """``kill -9`` of a lockstep NMPC rehearsal ``kill_after_s`` wall s after its vehicle flies,
    then ``recover``: what the vehicle flew, what was recorded and recovered (vehicle s from the
    start), the recovered file's /config count and whether its states are in order (also
    benchmarks/bench_soak.py)."""
    script = (
        "from pathlib import Path\nfrom gcs_planner.run_settings import RehearsalConfig\n"
        "from gcs_planner.runs.rehearse import rehearse\n"
        + (LONG_SOLVES if long_solves else "")
        + "if __name__ == '__main__':\n"
        f"    rehearse(RehearsalConfig(planner='nmpc', hours=6.0, out_dir=Path({str(tmp_path)!r}), progress=False))\n"
    )
    cmd = [sys.executable, "-c", script]  # gcs-planner rehearse --planner nmpc --hours 6, without the CLI around it
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 120.0
        while time.monotonic() < deadline:
            logs = list(tmp_path.glob("*.vehicle.log"))
            if logs and "flying from" in logs[0].read_text(errors="replace"):
                break
            time.sleep(0.005)
        time.sleep(kill_after_s)
        assert proc.poll() is None, "the rehearsal ended before the kill"
        proc.send_signal(signal.SIGKILL)
        proc.wait(10.0)
    finally:
        if proc.poll() is None:
            proc.kill()
    mcap = next(p for p in tmp_path.glob("rehearsal-*.mcap") if "recovered" not in p.name)
    flown = _vehicle_seconds(mcap.with_suffix(".vehicle.log"))
    if flown is None:
        subprocess.run(["pkill", "-9", "-f", str(tmp_path)], check=False)
    onboard = _onboard_times(mcap.with_suffix(".onboard"))
    assert onboard, "the vehicle sent no state"
    t_start = onboard[0]  # the vehicle's first state is at its start
    vehicle_last = max(max(onboard), t_start + (flown if flown is not None else 0.0) - 0.5)  # (the closing line rounds)
    recorded = [
        m.json()["t"] for m in open_recording(mcap).iter_messages([STATE_TOPIC])
    ]  # what the ground station held
    out = tmp_path / "recovered.mcap"
    report = recover(mcap, out)
    rec = open_recording(out)
    times = [m.json()["t"] for m in rec.iter_messages([STATE_TOPIC])]
    return {
        "kill_after_s": kill_after_s,
        "long_solves": long_solves,
        "vehicle_s": vehicle_last - t_start,
        "vehicle_s_at_stop": flown,
        "recorded_s": (max(recorded) - t_start) if recorded else None,
        "recovered_s": max(times) - t_start,
        "from_onboard": report.onboard_states,
        "mcap_bytes": mcap.stat().st_size,
        "configs": rec.topics().get(CONFIG_TOPIC),
        "in_order": times == sorted(times),
    }


@pytest.mark.wall_clock
@pytest.mark.slow
@pytest.mark.parametrize("kill_after_s,long_solves", TEST_KILLS)
def test_kill_9_of_a_lockstep_rehearsal_keeps_the_vehicles_flight_and_its_config(tmp_path, kill_after_s, long_solves):
    r = kill_trial(tmp_path, kill_after_s, long_solves)
    print(json.dumps(r))
    assert r["configs"] == 1  # always the run's configuration
    assert r["recovered_s"] >= r["vehicle_s"] - 10.0
    assert r["in_order"]  # the onboard states follow the recorded ones (a held state may repeat)

"""A full disk ends a rehearsal cleanly, with its summary naming the file and the
error, and the recording so far recoverable.

The disk fills up through RLIMIT_FSIZE in the ground station's process (SIGXFSZ ignored, so a
write past the limit fails with EFBIG as a full disk fails with ENOSPC): no mount needed."""

from __future__ import annotations

import json
import resource
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from gcs_planner.log.reader import open_recording
from gcs_planner.log.topics import CONFIG_TOPIC, STATE_TOPIC
from gcs_planner.tools.recover import recover

LIMIT_BYTES = 700_000  # a 2 h orbit rehearsal records about 7.5 MB: full after some 10 min of flight


def _small_disk() -> None:
    signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
    resource.setrlimit(resource.RLIMIT_FSIZE, (LIMIT_BYTES, LIMIT_BYTES))


@pytest.mark.slow
def test_a_full_disk_ends_the_run_with_its_summary_and_a_recoverable_file(tmp_path: Path) -> None:
    out = tmp_path / "logs"
    p = subprocess.run(
        [
            sys.executable,
            "-m",
            "gcs_planner.cli",
            "rehearse",
            "--planner",
            "orbit",
            "--hours",
            "2",
            "--out",
            str(out),
            "--json",
            "--quiet",
        ],
        preexec_fn=_small_disk,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert p.returncode == 1, p.stderr
    assert "Traceback" not in p.stderr and len(p.stderr.splitlines()) <= 3, p.stderr
    s = json.loads(p.stdout)
    mcap = Path(s["mcap"])
    assert mcap.parent == out and s["aborted"].startswith("recording failed: ")
    assert str(mcap) in s["aborted"] and "File too large" in s["aborted"]
    assert 0.1 < s["hours"] < 2.0 and mcap.stat().st_size <= LIMIT_BYTES
    fixed = tmp_path / "fixed.mcap"
    report = recover(mcap, fixed)
    rec = open_recording(fixed)
    assert report.source_truncated and rec.topics()[CONFIG_TOPIC] == 1
    t = [m.json()["t"] for m in rec.iter_messages([STATE_TOPIC])]
    # the recording holds the flight up to the last flush before the failed write (10 s of
    # vehicle time) and a few seconds the vehicle flew on while the run ended
    assert t[-1] - t[0] >= s["hours"] * 3600.0 - 60.0, (t[-1] - t[0], s["hours"])

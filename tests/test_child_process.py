"""Child processes of the ground station: a background worker (the forecasts) ignores Ctrl-C and
runs at a lower CPU priority (gcs_planner.child_process.background_worker)."""

from __future__ import annotations

import subprocess
import sys

from gcs_planner.child_process import BACKGROUND_NICE


def test_a_background_worker_ignores_ctrl_c_and_yields_the_cpu():
    code = (
        "import os, signal\n"
        "from gcs_planner.child_process import background_worker\n"
        "before = os.nice(0)\n"
        "background_worker(os.getppid())\n"
        "os.kill(os.getpid(), signal.SIGINT)\n"  # would raise KeyboardInterrupt
        "print(os.nice(0) - before, signal.getsignal(signal.SIGINT) == signal.SIG_IGN)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == [str(BACKGROUND_NICE), "True"]

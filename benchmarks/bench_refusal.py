"""How long a station circle too tight to fly takes to be refused, process start included.

    .venv/bin/python benchmarks/bench_refusal.py [--limit 5.0] [--repeat 1]

Runs each command of tests/test_station_radius.py's refusal cases (``forecast``, ``baseline``,
``rehearse`` and ``trim`` with a radius below the smallest steady orbit at h_min) as the user
does, ``python -m gcs_planner.cli ...`` in a process of its own, and prints each one's wall
seconds (the slowest of ``--repeat`` runs), its exit status and the one line it printed.  Exit
status 1 when any took ``--limit`` seconds (README: "within 5 s, before any vehicle starts") or
more, or was not refused with exit status 2 in one line.  The test suite checks the refusal
itself (exit 2, one line naming the smallest radius, nothing started or written); this measures
the wall-clock bound, which depends on the machine's load (run it on a quiet machine).
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time

CASES = [
    ["forecast", "--radius", "1000"],
    ["forecast", "--set", "station.radius=500"],
    ["baseline", "--radius", "1000"],
    ["baseline", "--radius", "300", "--kind", "state-machine"],
    ["rehearse", "--radius", "100"],
    ["rehearse", "--radius", "100", "--planner", "orbit", "--hours", "0.05"],
    ["trim", "--radius", "100"],
]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--limit", type=float, default=5.0, help="wall seconds a refusal may take (default 5)")
    ap.add_argument("--repeat", type=int, default=1, help="runs of each command; the slowest counts")
    a = ap.parse_args()
    bad = 0
    for args in CASES:
        walls, res = [], None
        for _ in range(a.repeat):
            with tempfile.TemporaryDirectory() as d:
                full = [*args, "--out", d] if args[0] == "rehearse" else args
                tic = time.monotonic()
                res = subprocess.run(
                    [sys.executable, "-m", "gcs_planner.cli", *full], capture_output=True, text=True, timeout=60
                )
                walls.append(time.monotonic() - tic)
        err = res.stderr.strip()
        ok = res.returncode == 2 and "\n" not in err and max(walls) < a.limit
        bad += not ok
        print(f"{max(walls):6.2f} s  exit {res.returncode}  {'ok  ' if ok else 'MISS'}  {' '.join(args)}: {err[-90:]}")
    print(f"{len(CASES) - bad} of {len(CASES)} refused within {a.limit:g} s")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())

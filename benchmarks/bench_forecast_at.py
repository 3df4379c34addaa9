"""Benchmark: ``gcs-planner forecast --from LOG.mcap --at H`` end to end on a day's recording.

    .venv/bin/python benchmarks/bench_forecast_at.py [LOG.mcap] [--at H ...] [--repeat 3] [--target 3] [--json]

Runs the whole command (a new process each time: interpreter start, imports, reading the state
through the recording's MCAP index, the forecast itself) for each ``--at`` (default 0, the
middle and the end of the recording) ``--repeat`` times, and prints the wall time of each run
in seconds, beside the time the full decode of the recording (``load_flight``, what the command
did before it read the index) takes in this process.  Without ``LOG.mcap`` it first makes one:
a 24 h winter orbit rehearsal (``gcs-planner rehearse --planner orbit --hours 24``, about the
size of a 24 h NMPC rehearsal's, some 90 MB; a minute or two), in a temporary directory removed
at the end.  Exit status 1 if any run takes longer than ``--target`` seconds (default 3) or
fails.
"""

from __future__ import annotations

import argparse
import json
import os
import pathlib
import statistics
import subprocess
import sys
import tempfile
import time

BIN = pathlib.Path(sys.executable).parent


def _gcs_planner() -> list[str]:
    exe = BIN / "gcs-planner"
    return [str(exe)] if exe.exists() else [sys.executable, "-m", "gcs_planner.cli"]


def _make_recording(out: pathlib.Path) -> pathlib.Path:
    t = time.perf_counter()
    res = subprocess.run(
        [*_gcs_planner(), "rehearse", "--planner", "orbit", "--hours", "24", "--out", str(out), "--quiet", "--json"],
        capture_output=True,
        text=True,
    )
    if res.returncode != 0:
        raise SystemExit(f"bench_forecast_at: the rehearsal failed: {res.stderr.strip().splitlines()[-1:]}")
    path = pathlib.Path(json.loads(res.stdout)["mcap"])
    print(f"made {path} ({path.stat().st_size / 2**20:.0f} MB) in {time.perf_counter() - t:.0f} s", file=sys.stderr)
    return path


def _span_h(path: pathlib.Path) -> float:
    """Hours from the recording's first state to its last (the full decode, timed)."""
    from gcs_planner.log.flight import load_flight

    fl = load_flight(path)
    return float((fl.t[-1] - fl.t[0]) / 3600.0)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument(
        "log",
        nargs="?",
        type=pathlib.Path,
        default=None,
        metavar="LOG.mcap",
        help="the recording (default: make a 24 h orbit rehearsal)",
    )
    ap.add_argument(
        "--at",
        type=float,
        action="append",
        default=None,
        metavar="H",
        help="hours after the first state (repeatable; default 0, the middle, the end)",
    )
    ap.add_argument("--repeat", type=int, default=3, help="runs of each --at (default 3)")
    ap.add_argument("--target", type=float, default=3.0, help="longest run allowed, s (default 3)")
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args(argv)
    if a.repeat < 1 or not a.target > 0.0:
        ap.error("--repeat must be >= 1 and --target > 0")
    with tempfile.TemporaryDirectory(prefix="bench-forecast-at-") as tmp:
        path = a.log if a.log is not None else _make_recording(pathlib.Path(tmp))
        if not path.is_file():
            print(f"bench_forecast_at: {path} is not a file", file=sys.stderr)
            return 1
        t = time.perf_counter()
        span = _span_h(path)
        full_decode_s = time.perf_counter() - t
        ats = a.at if a.at is not None else [0.0, round(span / 2.0, 3), span]
        runs: dict[str, list[float]] = {}
        failed = []
        env = {**os.environ, "PYTHONWARNINGS": "ignore"}
        for at in ats:
            key = f"{at:g}"
            runs[key] = []
            for _ in range(a.repeat):
                t = time.perf_counter()
                res = subprocess.run(
                    [*_gcs_planner(), "forecast", "--from", str(path), "--at", repr(at), "--json"],
                    capture_output=True,
                    text=True,
                    env=env,
                )
                runs[key].append(time.perf_counter() - t)
                if res.returncode != 0:
                    failed.append(f"--at {at:g}: {res.stderr.strip()}")
        worst = max(max(v) for v in runs.values())
        ok = not failed and worst <= a.target
        out = {
            "log": str(path),
            "size_MB": path.stat().st_size / 2**20,
            "span_h": span,
            "target_s": a.target,
            "runs_s": runs,
            "median_s": {k: statistics.median(v) for k, v in runs.items()},
            "worst_s": worst,
            "full_decode_s": full_decode_s,
            "failed": failed,
            "ok": ok,
        }
    if a.json:
        print(json.dumps(out))
    else:
        print(f"forecast --from {out['log']} ({out['size_MB']:.0f} MB, {span:.2f} h) --at H, whole command, s:")
        for k, v in runs.items():
            print(f"  --at {k:>8}: " + "  ".join(f"{x:.2f}" for x in v) + f"   (median {statistics.median(v):.2f})")
        print(
            f"  worst {worst:.2f} s, target {a.target:g} s; the full decode (load_flight) alone takes "
            f"{full_decode_s:.2f} s here"
        )
        for f in failed:
            print(f"  FAILED {f}")
        print("OK" if ok else "MISSED")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())

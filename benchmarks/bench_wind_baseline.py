"""What knowing the wind is worth to the orbit baseline: two 0.5 h winter rehearsals of the orbit
planner in 15 m/s from the west, the wind hidden from the planner (``--hide-wind``: its plan is the
calm orbit and the autopilot chases it over the ground) and known (its predicted orbit is carried
by the wind as the truth's is).  Prints the battery at the end, the farthest distance from the
station centre and the breaches of each; exit status 1 unless the plan that knows the wind ends
with more energy, no farther out and with no more breaches.

    .venv/bin/python benchmarks/bench_wind_baseline.py [--hours 0.5] [--wind 15@270]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path


def rehearse(out: Path, hours: float, wind: str, *extra: str) -> dict:
    res = subprocess.run(
        [
            sys.executable,
            "-m",
            "gcs_planner.cli",
            "rehearse",
            "--planner",
            "orbit",
            "--hours",
            str(hours),
            "--wind",
            wind,
            "--out",
            str(out),
            "--quiet",
            "--json",
            *extra,
        ],
        capture_output=True,
        text=True,
    )
    if not res.stdout:
        raise SystemExit(f"bench_wind_baseline: the rehearsal failed: {res.stderr.strip().splitlines()[-1:]}")
    return json.loads(res.stdout)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--hours", type=float, default=0.5)
    ap.add_argument("--wind", default="15@270")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        blind = rehearse(Path(tmp) / "blind", args.hours, args.wind, "--hide-wind")
        aware = rehearse(Path(tmp) / "aware", args.hours, args.wind)
    for name, s in (("blind", blind), ("known", aware)):
        print(
            f"{name}: battery at the end {s['E_end_MJ']:.2f} MJ, farthest {s['max_radius_m']:.0f} m, "
            f"breaches {s['breaches']}"
        )
    ok = (
        aware["E_end_MJ"] > blind["E_end_MJ"]
        and aware["max_radius_m"] <= blind["max_radius_m"]
        and aware["breaches"] <= blind["breaches"]
    )
    print("knowing the wind helps the orbit" if ok else "KNOWING THE WIND DOES NOT HELP THE ORBIT")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())

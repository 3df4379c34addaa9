"""What the wind costs and whether the NMPC holds the station in it: a winter day in the loop.

Two full-day winter rehearsals (``gcs-planner rehearse``, lockstep, the NMPC): calm, and with a
west wind that rises with altitude (10 m/s at 18 km, 15 at 20 km, 18 at 22 km, 22 at 24.5 km;
the NMPC knows it: ``--wind FILE.csv``).  Prints the battery at the end of each, the energy
the wind costs, the largest distance from the station centre and the breaches.  Exit status 1
when the windy day breaches the station (the hard radius, 3300 m) or ends unrecovered.

    .venv/bin/python benchmarks/bench_wind.py [--hours 24]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

PROFILE = "altitude_m,speed_mps,from_deg\n18000,10,270\n20000,15,270\n22000,18,270\n24500,22,270\n"


def rehearse(out: Path, hours: float, *extra: str) -> dict:
    res = subprocess.run(
        [
            sys.executable,
            "-m",
            "gcs_planner.cli",
            "rehearse",
            "--hours",
            str(hours),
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
        raise SystemExit(f"bench_wind: the rehearsal failed: {res.stderr.strip().splitlines()[-1:]}")
    return json.loads(res.stdout)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--hours", type=float, default=24.0)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        profile = Path(tmp) / "profile.csv"
        profile.write_text(PROFILE)
        calm = rehearse(Path(tmp) / "calm", args.hours)
        windy = rehearse(Path(tmp) / "windy", args.hours, "--wind", str(profile))
    for name, s in (("calm", calm), ("wind", windy)):
        print(
            f"{name:5s}: battery at the end {s['E_end_MJ']:7.2f} MJ, farthest {s['max_radius_m']:6.0f} m, breaches "
            f"{s.get('vehicle_breaches', 0)}, unrecovered solves {s['n_unrecovered']}, wall {s['wall_s']:.0f} s"
        )
    print(f"the wind costs {calm['E_end_MJ'] - windy['E_end_MJ']:.2f} MJ over {args.hours:g} h")
    ok = windy.get("vehicle_breaches", 0) == 0 and windy["max_radius_m"] <= 3300.0 and windy["n_unrecovered"] == 0
    print("the station is held" if ok else "STATION NOT HELD")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())

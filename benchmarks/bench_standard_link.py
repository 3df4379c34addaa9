"""The NMPC over the standard MAVLink link for 30 min of vehicle time, paced: the two flights
tests/test_standard_link.py once flew at this length (it now flies 12 min of each).

    .venv/bin/python benchmarks/bench_standard_link.py [--hours 0.5] [--only hale|rc]

``hale``: our SITL answering as ArduPlane (``sitl-aircraft --protocol ardupilot --speedup 20``,
the published aircraft) and ``gcs-planner fly --connect tcp:...`` with the NMPC; ``rc``: the
same with ArduPlane SITL's plane (``--aircraft arduplane-sitl``, its 400 m fence at CMAC) at
30x.  An operator's pymavlink client watches the vehicle's own stream beside the planner.
Prints each flight's solves (count, failed, unrecovered, p50 / p95 s), its commands, plans
flown, energy at the end, the farthest position from the centre (the planner's and the
operator's), and wall time.  Exit status 1 when a flight misses what the test asked of its
30 min: hale, at least 20 commands all acknowledged ACCEPTED (superseded at most 1 %), at
least 10 plans flown, GUIDED throughout, inside the 3300 m fence; rc, exit 0, at least 20
solves and 15 plans flown, none unrecovered, every command ACCEPTED, inside the 400 m fence.
Paced at 20-30x a solve has 1.1-1.6 s of wall time (the loop's 32 s lead): on a loaded
machine solves come late and re-plans are skipped, which is what this measures.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

from helpers import free_tcp_port  # noqa: E402
from pymavlink.dialects.v20 import ardupilotmega as apm  # noqa: E402
from test_standard_link import BIN, CMAC, ROOT, Operator, _start_vehicle  # noqa: E402


def fly(kind: str, hours: float, tmp: Path) -> tuple[dict, Operator, int]:
    """One flight: the planner's summary, the operator who watched it, the planner's exit status."""
    port = free_tcp_port()
    extra: list[str] = []
    args: list[str] = []
    site = None
    speedup = 20.0
    if kind == "rc":
        site = f"{CMAC[0]},{CMAC[1]}"
        (tmp / "vehicle.toml").write_text('aircraft = "arduplane-sitl"\n')
        extra = ["--config", str(tmp / "vehicle.toml"), f"--site={site}"]
        args = ["--aircraft", "arduplane-sitl", f"--site={site}", "--radius", "400"]
        speedup = 30.0
    veh = _start_vehicle(port, speedup, hours + 0.5, tmp, *extra)
    op = Operator(port, CMAC) if kind == "rc" else Operator(port)
    try:
        r = subprocess.run(
            [
                str(BIN / "gcs-planner"),
                "fly",
                "--connect",
                f"tcp:127.0.0.1:{port}",
                *args,
                "--planner",
                "nmpc",
                "--hours",
                str(hours),
                "--out",
                str(tmp),
                "--json",
                "--quiet",
            ],
            capture_output=True,
            text=True,
            timeout=3600,
            cwd=ROOT,
        )
    finally:
        op.close()
        veh.terminate()
        veh.wait(timeout=20)
    if not r.stdout:
        print(r.stderr[-3000:], file=sys.stderr)
        return {}, op, r.returncode
    return json.loads(r.stdout), op, r.returncode


def misses(kind: str, s: dict, op: Operator, status: int, hours: float) -> list[str]:
    """What the flight missed of the test's 30 min criteria (empty: none)."""
    if not s:
        return [f"no summary (exit status {status})"]
    acks = op.guidance_acks()
    modes = [m for _, m in op.modes if m != 16]
    out = []
    checks = {
        "hours flown": s["hours"] >= hours - 0.01,
        "GUIDED throughout": modes == [15],
        "every command acknowledged": s["commands_unacknowledged"] == 0 and s["commands_refused"] == 0,
        "every ack ACCEPTED": all(res == apm.MAV_RESULT_ACCEPTED for _, _, res in acks),
        "no failsafe, abort, rejected state or breach": s["failsafe_share"] == 0.0
        and s["aborted"] is None
        and s["states_rejected"] == 0
        and s["vehicle_breaches"] == 0,
    }
    if kind == "hale":
        checks.update(
            {
                "exit status 0 or 1": status in (0, 1),
                ">= 20 commands": s["commands_sent"] >= 20,
                "superseded <= 1 %": s["commands_superseded"] <= 0.01 * s["commands_sent"],
                ">= 10 plans flown": s["plans_flown"] >= 10,
                "inside the 3300 m fence": op.radius_max < 3300.0 == s["fence_radius_m"],
            }
        )
    else:
        checks.update(
            {
                "exit status 0": status == 0,
                ">= 20 solves, none unrecovered": s["n_solves"] >= 20 and s["n_unrecovered"] == 0,
                ">= 15 plans flown": s["plans_flown"] >= 15,
                "every command ACCEPTED": s["commands_sent"] == s["commands_accepted"] == len(acks),
                "inside the 400 m fence": op.radius_max < 400.0 and s["max_radius_m"] < 400.0,
            }
        )
    out += [name for name, ok in checks.items() if not ok]
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--hours", type=float, default=0.5)
    ap.add_argument("--only", choices=("hale", "rc"))
    a = ap.parse_args()
    failed = False
    for kind in ("hale", "rc"):
        if a.only and kind != a.only:
            continue
        with tempfile.TemporaryDirectory() as d:
            tic = time.monotonic()
            s, op, status = fly(kind, a.hours, Path(d))
            wall = time.monotonic() - tic
            missed = misses(kind, s, op, status, a.hours)
        keys = (
            "n_solves",
            "n_failed",
            "n_unrecovered",
            "solve_s_p50",
            "solve_s_p95",
            "commands_sent",
            "commands_accepted",
            "commands_superseded",
            "plans_flown",
            "E_end_MJ",
            "max_radius_m",
        )
        row = {k: (round(s[k], 3) if isinstance(s.get(k), float) else s.get(k)) for k in keys}
        print(
            f"{kind}: {a.hours} h, exit {status}, {row}, operator max radius {op.radius_max:.1f} m, "
            f"wall {wall:.1f} s: {'MISSED ' + ', '.join(missed) if missed else 'ok'}"
        )
        failed |= bool(missed)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())

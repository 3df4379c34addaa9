"""Flood a rehearsal's ground-station port with hostile frames and compare with an undisturbed run.

    .venv/bin/python benchmarks/bench_flood.py [--hours 0.5] [--planner nmpc] [--frames 30000] [--rate 3000] [--no-signing]

Flies the same rehearsal twice (undisturbed, then with a :class:`gcs_planner.flood.Flooder`
thread sending spoofed sysid-1 heartbeats, NaN/inf/1e38 states, forged HALE_PLAN_ACKs,
wrong-key frames with the 2^48-10 timestamp and garbage at its port from the start) and prints
the battery at the end of both, their difference, and what the link refused.  Exit status 1
when the difference exceeds 0.2 % or the flooded run did not finish.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path

from gcs_planner import rehearse as rehearse_mod
from gcs_planner.flood import Flooder
from gcs_planner.rehearse import RehearsalConfig, rehearse


def run(cfg: RehearsalConfig, frames: int, rate: float, seed: int) -> tuple[dict, int]:
    port = rehearse_mod.free_udp_port()
    real = rehearse_mod.free_udp_port
    rehearse_mod.free_udp_port = lambda: port  # the flood knows the port before the vehicle starts
    flooder = Flooder(port, n=frames, rate=rate, seed=seed) if frames else None
    try:
        if flooder is not None:
            flooder.start()
        s = rehearse(cfg)
    finally:
        rehearse_mod.free_udp_port = real
        if flooder is not None:
            flooder.stop()
            flooder.join(5)
    return s, flooder.sent if flooder is not None else 0


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--hours", type=float, default=0.5)
    ap.add_argument("--planner", default="nmpc")
    ap.add_argument("--frames", type=int, default=30000)
    ap.add_argument("--rate", type=float, default=3000.0, help="hostile frames per wall second")
    ap.add_argument("--seed", type=int, default=11)
    ap.add_argument("--no-signing", action="store_true")
    ap.add_argument("--out", default=None)
    args = ap.parse_args()
    out = Path(args.out or tempfile.mkdtemp(prefix="bench-flood-"))
    common = dict(planner=args.planner, hours=args.hours, progress=False, signing=not args.no_signing)
    calm, _ = run(RehearsalConfig(out_dir=out / "calm", **common), 0, args.rate, args.seed)
    flood, sent = run(RehearsalConfig(out_dir=out / "flood", **common), args.frames, args.rate, args.seed)
    diff = flood["E_end_MJ"] - calm["E_end_MJ"]
    rel = abs(diff) / calm["E_end_MJ"]
    keys = ("rx_dropped_foreign", "rx_bad_signature", "states_rejected", "state_jumps")
    print(json.dumps({
        "hours": args.hours, "planner": args.planner, "signing": flood["signing"], "hostile_frames_sent": sent,
        "E_end_MJ_calm": calm["E_end_MJ"], "E_end_MJ_flood": flood["E_end_MJ"], "E_end_diff_MJ": diff, "E_end_diff_rel": rel,
        "wall_s_calm": calm["wall_s"], "wall_s_flood": flood["wall_s"], "max_radius_m_flood": flood["max_radius_m"],
        "n_unrecovered_flood": flood["n_unrecovered"], **{k: flood[k] for k in keys},
    }, indent=2))
    ok = rel <= 0.002 and flood["hours"] >= args.hours - 1e-6 and flood["n_unrecovered"] == 0
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())

"""Flood a rehearsal's ground-station port with hostile frames and compare with an undisturbed run.

    .venv/bin/python benchmarks/bench_flood.py [--hours 2] [--planner nmpc] [--frames 100000] [--rate 14286]
                                               [--delay 3] [--no-signing]

Flies the same rehearsal twice (undisturbed, then with a flooder process,
:func:`gcs_planner.testing.flood.flood_process`, sending spoofed sysid-1 heartbeats, NaN/inf/1e38
states, forged HALE_PLAN_ACKs, wrong-key frames with the 2^48-10 timestamp and garbage at its
port, ``--delay`` wall seconds after the run started: by default 10^5 frames in 7 s) and prints
the battery at the end of both, their difference, the states recorded (and the vehicle times
of the undisturbed run's states missing from the flooded one), and what the link
refused, from the summary and from the recording's ``link`` events.  Exit status 1 when the
energies differ at all, the flooded run lost a state or did not finish, or the summary's
counters and the events' disagree.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

from gcs_planner.log.reader import open_recording
from gcs_planner.log.topics import EVENT_TOPIC, STATE_TOPIC
from gcs_planner.run_settings import RehearsalConfig
from gcs_planner.runs import rehearse as rehearse_mod
from gcs_planner.runs.rehearse import rehearse
from gcs_planner.testing.flood import flood_process

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from helpers import free_udp_port  # noqa: E402


def run(cfg: RehearsalConfig, frames: int, rate: float, seed: int, delay_s: float = 3.0) -> tuple[dict, int]:
    """The rehearsal's summary and the hostile frames sent (a flooder process at its port)."""
    port = free_udp_port()
    real = rehearse_mod.LISTEN_PORT
    rehearse_mod.LISTEN_PORT = port  # the flood knows the port before the vehicle starts
    proc = flood_process(port, frames, rate, delay_s=delay_s, seed=seed) if frames else None
    try:
        s = rehearse(cfg)
    finally:
        rehearse_mod.LISTEN_PORT = real
        sent = 0
        if proc is not None:
            try:
                out, _ = proc.communicate(timeout=60)
            except subprocess.TimeoutExpired:
                proc.kill()
                out, _ = proc.communicate()
            words = (out or "").split()
            sent = int(words[-1]) if words and words[-1].isdigit() else -1
    return s, sent


def recorded(path: str) -> dict:
    """States recorded, their distinct vehicle times (s), and the last ``link`` event (what
    the events say).  A lockstep vehicle holding for a late plan repeats its state once a wall
    second: the times, not the count, are the flight's."""
    rec = open_recording(path)
    times = [m.json()["t"] for m in rec.iter_messages([STATE_TOPIC])]
    last: dict = {}
    for m in rec.iter_messages([EVENT_TOPIC]):
        ev = m.json()
        if ev.get("kind") == "link" and "rx_dropped_foreign" in ev.get("data", {}):
            last = ev
    return {"states": len(times), "times": set(times), "last_link_event": last}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--hours", type=float, default=2.0)
    ap.add_argument("--planner", default="nmpc")
    ap.add_argument("--frames", type=int, default=100000)
    ap.add_argument("--rate", type=float, default=100000 / 7.0, help="hostile frames per wall second")
    ap.add_argument("--delay", type=float, default=3.0, help="wall seconds from the start to the flood, s")
    ap.add_argument("--seed", type=int, default=11)
    ap.add_argument("--no-signing", action="store_true")
    ap.add_argument("--out", default=None)
    args = ap.parse_args()
    out = Path(args.out or tempfile.mkdtemp(prefix="bench-flood-"))
    common = dict(planner=args.planner, hours=args.hours, progress=False, signing=not args.no_signing)
    calm, _ = run(RehearsalConfig(out_dir=out / "calm", **common), 0, args.rate, args.seed)
    flood, sent = run(RehearsalConfig(out_dir=out / "flood", **common), args.frames, args.rate, args.seed, args.delay)
    diff = flood["E_end_MJ"] - calm["E_end_MJ"]
    rel = abs(diff) / calm["E_end_MJ"]
    keys = ("rx_dropped_foreign", "rx_bad_signature", "states_rejected", "state_jumps")
    rc, rf = recorded(calm["mcap"]), recorded(flood["mcap"])
    ev = rf["last_link_event"].get("data", {})
    agree = all(ev.get(k) == flood[k] for k in ("rx_dropped_foreign", "rx_bad_signature")) if ev else sent <= 0
    print(
        json.dumps(
            {
                "hours": args.hours,
                "planner": args.planner,
                "signing": flood["signing"],
                "hostile_frames_sent": sent,
                "E_end_MJ_calm": calm["E_end_MJ"],
                "E_end_MJ_flood": flood["E_end_MJ"],
                "E_end_diff_MJ": diff,
                "E_end_diff_rel": rel,
                "states_calm": rc["states"],
                "states_flood": rf["states"],
                "state_times_lost": len(rc["times"] - rf["times"]),
                "wall_s_calm": calm["wall_s"],
                "wall_s_flood": flood["wall_s"],
                "max_radius_m_flood": flood["max_radius_m"],
                "n_unrecovered_flood": flood["n_unrecovered"],
                **{k: flood[k] for k in keys},
                "last_link_event": rf["last_link_event"].get("text"),
                "counters_agree": agree,
            },
            indent=2,
        )
    )
    ok = (
        diff == 0.0
        and rc["times"] <= rf["times"]
        and flood["hours"] >= args.hours - 1e-6
        and flood["n_unrecovered"] == 0
        and agree
    )
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())

"""Soak the robustness paths: repeated pauses, signal storms and kills, and the wall-time bounds.

    .venv/bin/python benchmarks/bench_soak.py [--only KIND ...] [--pauses 3] [--vehicle-storms 20]
                                              [--gs-storms 5] [--gs-kills 3] [--out DIR]

KIND is one of ``pause``, ``loiter``, ``vehicle-storm``, ``gs-storm``, ``gs-kill``, ``crash``,
``battery`` (default: all).  The test suite flies one trial of each behaviour
(tests/test_wedge.py, tests/test_signal_storms.py, tests/test_crash_recording.py,
tests/test_battery_empty.py); this script flies the same trials (their functions, imported from
those files) many times, at random moments, and holds them to the wall-clock bounds that a test
on a shared machine cannot measure:

- ``pause``: a nominal lockstep NMPC rehearsal of 1 h, then ``--pauses`` ones whose vehicle is
  stopped (SIGSTOP) for 5-20 s at a random moment of the first half of the run: each must fly
  to its end (not aborted, exit 0, the whole hour, at least 90 % of the nominal plans, at most
  10 % in LOITER) within 1.5 x the nominal wall time + the pause + 40 s (one wait of the ground
  station for the vehicle, half its LS_GRACE, and slack).
- ``loiter``: a lockstep vehicle in the operator's LOITER: the loop aborts it as wedged after
  MAX_STALLS + 1 waits, within their time (half LS_GRACE each) + 10 s.
- ``vehicle-storm``: ``--vehicle-storms`` vehicles, four at a time, each sent five SIGTERM /
  SIGINT back to back: every one exits 0 with its closing line and no traceback within 20 s;
  the median storm took under 1 ms (the signals arrive within about 100 us).
- ``gs-storm``: ``--gs-storms`` rehearsals (NMPC and orbit in turn) sent five SIGINTs: each
  exits 130 within 60 s, no traceback, no child left; the median storm under 1 ms.
- ``gs-kill``: ``--gs-kills`` NMPC rehearsals killed with SIGKILL: no child alive 5 s later.
- ``crash``: ``kill -9`` of a lockstep NMPC rehearsal at each of the 12 seeded moments of
  tests/test_crash_recording.py (ALL_KILLS), then ``recover``: the recovered file holds the
  vehicle's flight to within 10 s of vehicle time, its /config once, its states in order.
- ``battery``: the weak-battery night of tests/test_battery_empty.py (1.5 h) against the nominal one:
  the nominal ends with exit 0, no empty battery, no breach; the weak one with exit 1 and an
  empty battery within 2 x the nominal's wall time (the battery screen spares IPOPT the
  infeasible horizons; before it the weak run took 35-66 s against a nominal 16 s).

Prints one JSON line per trial and a summary (trials, failures, hung); exit status 1 when any
trial failed, hung or missed its bound.

Measured 2026-12-24 22:32-22:58 (``--pauses 20 --pause-max 60 --vehicle-storms 50 --gs-storms 50
--gs-kills 50 --seed 28``, beside another session's benchmarks on the 2 cores), 1521 s: pause:
nominal 1 h 14.1 s wall, 45 plans; 20 pauses of 5.7-59.4 s all ended within their bounds (at most
0.66 of the bound), 18 with exit 0; two with exit 1: a 47 s pause 0.7 s in breached the fence
(4086 m: the failure policy flew the tail of the plan lost in the pause, which the vehicle, on
its orbit replacement, chased; fixed: a plan that did not get through is no tail to fall back
on), and a 51 s pause 3 s in ended with one unrecovered solve (after the resync the cold retry
ran out of IPOPT's 5 s CPU limit beside the other work; the orbit flew it, no breach).
loiter: wedged after 6 waits in 9.3 s (bound 19 s).  vehicle-storm: 50 of 50 stopped cleanly,
median storm 74 us (31 of 50 within 100 us, at most 222 us).  gs-storm: 50 of 50 exit 130, no
child left, median storm 36 us.  gs-kill: 50 of 50, no child of 3-4 left 5 s later.  crash: 12
of 12 recovered to the vehicle's last state (the recording alone lacked up to 80 s), every file
with /config.  battery: the weak night 8.5 s against a nominal 9.9 s (0.86x).  After the fix,
``--only pause --pauses 20 --pause-max 60 --seed 28`` (23:05-23:20): 20 of 20 pauses of 5.7-59.4 s
flown in full, exit 0, 44-46 plans, none in LOITER, at most 0.64 of the bound (nominal 11.9 s).
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import random
import shutil
import statistics
import sys
import tempfile
import time
import traceback
from pathlib import Path
from types import ModuleType

TESTS = Path(__file__).resolve().parents[1] / "tests"
KINDS = ("pause", "loiter", "vehicle-storm", "gs-storm", "gs-kill", "crash", "battery")


def _tests(name: str) -> ModuleType:
    """A test module of tests/ (its trial functions)."""
    if str(TESTS) not in sys.path:
        sys.path.insert(0, str(TESTS))
    spec = importlib.util.spec_from_file_location(name, TESTS / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


class Tally:
    def __init__(self) -> None:
        self.rows: list[dict] = []

    def add(self, kind: str, ok: bool, hung: bool = False, **data) -> None:
        row = {"kind": kind, "ok": bool(ok), "hung": bool(hung), **data}
        self.rows.append(row)
        print(json.dumps(row, default=str), flush=True)

    def summary(self) -> dict:
        out: dict = {}
        for r in self.rows:
            k = out.setdefault(r["kind"], {"trials": 0, "failed": 0, "hung": 0})
            k["trials"] += 1
            k["failed"] += 0 if r["ok"] else 1
            k["hung"] += 1 if r["hung"] else 0
        return out


def pause(out: Path, n: int, rng: random.Random, tally: Tally, pause_max: float = 20.0) -> None:
    w = _tests("test_wedge")
    tic = time.monotonic()
    gs = w._rehearse(out / "nominal", 1.0)
    rc, nominal = w._finish(gs, 900.0)
    wall_nominal = time.monotonic() - tic
    tally.add("pause", rc == 0 and nominal["aborted"] is None, nominal=True, wall_s=wall_nominal, rc=rc)
    for i in range(n):
        # the moment is drawn over the flight (the nominal wall time less the start-up, about
        # half of it); a draw after the run ended (its vehicle gone) is drawn again, earlier
        hi = 0.5 * wall_nominal
        for _ in range(4):
            delay, p = rng.uniform(0.5, hi), rng.uniform(5.0, pause_max)
            bound = 1.5 * wall_nominal + p + w.PAUSE_COST_S
            try:
                r = w.paused_trial(out / f"paused{i}", delay, p, hours=1.0, timeout=bound + 120.0)
                break
            except ProcessLookupError:  # the vehicle had already ended: the run was over
                shutil.rmtree(out / f"paused{i}", ignore_errors=True)
                hi = max(1.0, 0.6 * hi)
            except AssertionError as exc:  # the run did not end (then interrupted)
                r = None
                tally.add("pause", False, hung=True, delay_s=delay, pause_s=p, error=str(exc))
                break
        else:
            tally.add("pause", False, error="every drawn moment fell after the run's end")
            continue
        if r is None:
            continue
        s = r["summary"]
        ok = (
            r["wall"] <= bound
            and r["in_flight"]
            and r["stopped"]
            and s["aborted"] is None
            and r["rc"] == 0
            and abs(s["hours"] - 1.0) < 1e-6
            and s["plans_flown"] >= 0.9 * nominal["plans_flown"]
            and s["failsafe_share"] <= 0.10
        )
        tally.add(
            "pause",
            ok,
            hung=r["wall"] > bound,
            delay_s=round(delay, 2),
            pause_s=round(p, 2),
            wall_s=round(r["wall"], 1),
            bound_s=round(bound, 1),
            in_flight=r["in_flight"],
            stopped=r["stopped"],
            rc=r["rc"],
            aborted=s["aborted"],
            plans_flown=s["plans_flown"],
            plans_flown_nominal=nominal["plans_flown"],
            failsafe_share=s["failsafe_share"],
        )


def loiter(tally: Tally) -> None:
    from sitl_aircraft.mission import SEASONS, dawn_utc
    from sitl_aircraft.params import load_params
    from sitl_aircraft.sun import SunTable

    w = _tests("test_wedge")
    params = load_params("martin2018")
    t0 = dawn_utc(SEASONS["winter"], params.site)
    sun = SunTable.compute(params.site, params.solar, t0 - 3600.0, t0 + 26 * 3600.0)
    r = w.loiter_trial(params, sun)
    res = r["result"]
    ok = (
        r["wall"] <= r["bound"]
        and res.aborted is not None
        and "wedged" in res.aborted
        and "LOITER" in res.aborted
        and res.stalls == w.MAX_STALLS + 1
        and r["mode"] == "LOITER"
    )
    tally.add(
        "loiter", ok, hung=r["wall"] > r["bound"], wall_s=round(r["wall"], 2), bound_s=r["bound"], aborted=res.aborted
    )


def vehicle_storm(out: Path, n: int, rng: random.Random, tally: Tally) -> None:
    st = _tests("test_signal_storms")
    took = []
    for b in range(0, n, 4):
        for r in st.vehicle_storms(out, min(4, n - b), rng, tag=str(b)):
            took.append(r["storm_s"])
            ok = not r["hung"] and r["rc"] == 0 and r["clean"]
            tally.add("vehicle-storm", ok, hung=r["hung"], rc=r["rc"], storm_us=round(1e6 * r["storm_s"], 1))
    med = statistics.median(took)
    tally.add("vehicle-storm", med < 1e-3, median_storm_us=round(1e6 * med, 1))


def gs_storm(out: Path, n: int, rng: random.Random, tally: Tally) -> None:
    st = _tests("test_signal_storms")
    took = []
    for i in range(n):
        planner = "orbit" if i % 2 else "nmpc"
        r = st.ground_station_storm(out / f"storm{i}", planner, rng)
        took.append(r["storm_s"])
        ok = not r["hung"] and r["rc"] == 130 and "Traceback" not in r["err"] and not r["left"]
        tally.add(
            "gs-storm",
            ok,
            hung=r["hung"],
            planner=planner,
            rc=r["rc"],
            left=len(r["left"]),
            storm_us=round(1e6 * r["storm_s"], 1),
            err=None if ok else r["err"][-1000:],
        )
    med = statistics.median(took)
    tally.add("gs-storm", med < 1e-3, median_storm_us=round(1e6 * med, 1))


def gs_kill(out: Path, n: int, rng: random.Random, tally: Tally) -> None:
    st = _tests("test_signal_storms")
    for i in range(n):
        r = st.ground_station_kill(out / f"kill{i}", rng)
        tally.add("gs-kill", bool(r["kids"]) and not r["left"], kids=len(r["kids"]), left=len(r["left"]))


def crash(out: Path, tally: Tally) -> None:
    c = _tests("test_crash_recording")
    for i, (k, long_solves) in enumerate(c.ALL_KILLS):
        d = out / f"crash{i}"
        d.mkdir(parents=True)
        try:
            r = c.kill_trial(d, k, long_solves)
        except AssertionError as exc:  # e.g. the vehicle sent no state: data lost
            tally.add("crash", False, kill_after_s=k, long_solves=long_solves, error=str(exc))
            continue
        lost = r["vehicle_s"] - r["recovered_s"]
        ok = r["configs"] == 1 and lost <= 10.0 and r["in_order"]
        recorded_lost = r["vehicle_s"] - (r["recorded_s"] or 0.0)
        tally.add("crash", ok, lost_s=round(lost, 1), recording_alone_lacked_s=round(recorded_lost, 1), **r)


def battery(out: Path, tally: Tally) -> None:
    b = _tests("test_battery_empty")
    rc0, nominal, wall0 = b._run(out / "nominal", "martin2018", hours=1.5)
    weak = out / "weak.toml"
    weak.write_text(b.WEAK_TOML)
    rc, s, wall = b._run(out / "weak", str(weak), hours=1.5)
    ok = (
        rc0 == 0
        and nominal["battery_empty"] is None
        and nominal["breaches"] == 0
        and rc == 1
        and s["battery_empty"] is not None
        and wall <= 2.0 * wall0
    )
    tally.add("battery", ok, wall_s_nominal=round(wall0, 1), wall_s_weak=round(wall, 1), ratio=round(wall / wall0, 2))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--only", nargs="+", choices=KINDS, default=list(KINDS))
    ap.add_argument("--pauses", type=int, default=3)
    ap.add_argument("--pause-max", type=float, default=20.0, help="longest pause drawn, wall s (from 5 s)")
    ap.add_argument("--vehicle-storms", type=int, default=20)
    ap.add_argument("--gs-storms", type=int, default=5)
    ap.add_argument("--gs-kills", type=int, default=3)
    ap.add_argument("--seed", type=int, default=None, help="seed of the random moments (default: fresh)")
    ap.add_argument("--out", default=None)
    args = ap.parse_args()
    out = Path(args.out or tempfile.mkdtemp(prefix="bench-soak-"))
    rng = random.Random(args.seed)
    tally = Tally()
    tic = time.monotonic()
    for kind in args.only:
        d = out / kind
        d.mkdir(parents=True, exist_ok=True)
        try:
            if kind == "pause":
                pause(d, args.pauses, rng, tally, args.pause_max)
            elif kind == "loiter":
                loiter(tally)
            elif kind == "vehicle-storm":
                vehicle_storm(d, args.vehicle_storms, rng, tally)
            elif kind == "gs-storm":
                gs_storm(d, args.gs_storms, rng, tally)
            elif kind == "gs-kill":
                gs_kill(d, args.gs_kills, rng, tally)
            elif kind == "crash":
                crash(d, tally)
            elif kind == "battery":
                battery(d, tally)
        except Exception as exc:  # a trial that raised (a test's own assertion): counted, the rest go on
            tally.add(kind, False, error=f"{type(exc).__name__}: {exc}", where=traceback.format_exc()[-1500:])
    summary = tally.summary()
    failed = sum(k["failed"] for k in summary.values())
    wall = round(time.monotonic() - tic, 1)
    print(json.dumps({"summary": summary, "failed": failed, "wall_s": wall, "out": str(out)}))
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())

"""Every lockstep run ends: a vehicle paused at a random moment (SIGSTOP / SIGCONT) is flown on
to the end of the run, and a vehicle that never takes the plans (a LOITER that is not the
ground station's) is aborted with ``aborted`` saying why (docs/design.md, "Time" and "Failsafes")."""

from __future__ import annotations

import json
import os
import random
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
from helpers import free_udp_port

from gcs_planner.link import VehicleLink
from gcs_planner.loop import MAX_STALLS, PlannerLoop
from gcs_planner.planners import BaselinePlanner
from sitl_aircraft.link import Link

GCS = [sys.executable, "-m", "gcs_planner.cli"]
#: The rehearsal a pause falls into (lockstep NMPC, the default planner).
HOURS = 0.5
#: Plans a lockstep run of HOURS flies undisturbed: one a shift (80 s) of vehicle time.
NOMINAL_PLANS = HOURS * 3600.0 / 80.0
#: What a pause may cost beyond its own length, wall s: one wait for the vehicle (half its
#: LS_GRACE, 30 s) -- the documented bound -- plus slack for a loaded machine
#: (benchmarks/bench_soak.py measures it against a nominal run).
PAUSE_COST_S = 30.0 + 10.0


def _rehearse(out: Path, hours: float = HOURS) -> subprocess.Popen:
    out.mkdir(parents=True, exist_ok=True)
    return subprocess.Popen(
        [*GCS, "rehearse", "--hours", f"{hours:g}", "--out", str(out), "--json", "--quiet"],
        stdout=subprocess.PIPE,
        stderr=(out / "gs.err").open("w"),
        text=True,
    )


def _cmdline(pid: str) -> str:
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
    except OSError:
        return ""


def _state(pid: int) -> str:
    """A process's state letter (/proc/PID/stat: T when stopped)."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return ""


def _vehicle_pid(gs: subprocess.Popen, out: Path, timeout: float = 120.0) -> int:
    """The rehearsal's vehicle process (its child running ``sitl_aircraft.cli``: the first child
    of an NMPC rehearsal is multiprocessing's resource tracker, the next its solver), once it
    says it flies."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        logs = list(out.glob("*.vehicle.log"))
        if logs and "flying from" in logs[0].read_text(errors="replace"):
            kids = Path(f"/proc/{gs.pid}/task/{gs.pid}/children").read_text().split()
            vehicles = [k for k in kids if "sitl_aircraft.cli" in _cmdline(k)]
            if vehicles:
                return int(vehicles[0])
        assert gs.poll() is None, "the rehearsal ended before its vehicle flew"
        time.sleep(0.05)
    raise AssertionError("the vehicle did not start")


def _finish(gs: subprocess.Popen, timeout: float) -> tuple[int, dict]:
    try:
        stdout, _ = gs.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        gs.send_signal(signal.SIGINT)
        gs.communicate(timeout=30.0)
        raise AssertionError(f"the run did not end within {timeout:.0f} s") from None
    return gs.returncode, json.loads(stdout)


def paused_trial(out: Path, delay: float, pause: float, hours: float = HOURS, timeout: float = 600.0) -> dict:
    """One rehearsal whose vehicle is stopped (SIGSTOP) ``delay`` wall s after it said it flies,
    for ``pause`` s (SIGCONT): its exit status, summary and wall time, and whether the pause
    ended while the run was still flying (also benchmarks/bench_soak.py)."""
    tic = time.monotonic()
    gs = _rehearse(out, hours)
    veh = _vehicle_pid(gs, out)
    time.sleep(delay)
    try:
        os.kill(veh, signal.SIGSTOP)
    except ProcessLookupError:  # say what ended it (seen once in a full suite, not reproduced)
        gs.kill()
        err = (out / "gs.err").read_text(errors="replace")[-1500:]
        vlog = "".join(p.read_text(errors="replace")[-1500:] for p in out.glob("*.vehicle.log"))
        raise AssertionError(
            f"the vehicle was gone {delay:.1f} s after it flew (rehearsal exit {gs.poll()}):\n{err}\n{vlog}"
        ) from None
    time.sleep(pause)
    stopped = _state(veh) == "T"  # the vehicle, not another child, was the one paused
    os.kill(veh, signal.SIGCONT)
    in_flight = gs.poll() is None
    rc, s = _finish(gs, timeout)
    return {"rc": rc, "summary": s, "wall": time.monotonic() - tic, "in_flight": in_flight, "stopped": stopped}


@pytest.mark.wall_clock
@pytest.mark.slow  # about 30 s: a 0.5 h lockstep NMPC rehearsal paused for 5-20 s
@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="/proc and SIGSTOP")
def test_a_paused_vehicle_is_flown_to_the_end_of_the_run(tmp_path):
    """One pause at a random moment of the first seconds of flight (at most 2 s in: on a quiet
    machine the whole half hour flies in 3.6 s wall, and a pause drawn after it would find no
    flight to pause); the repeated trials, with the wall-time bound against a nominal run, are
    benchmarks/bench_soak.py's (``pause``)."""
    rng = random.Random()
    delay, pause = rng.uniform(0.5, 2.0), rng.uniform(5.0, 20.0)
    r = paused_trial(tmp_path / "paused", delay, pause, timeout=600.0 + pause)
    s = r["summary"]
    what = f"paused {pause:.1f} s at {delay:.1f} s after the vehicle flew; wall {r['wall']:.0f} s"
    assert r["stopped"] and r["in_flight"], what  # the vehicle was paused, inside the run
    # the vehicle flew on: the whole run, its plans, and the summary says so
    assert s["aborted"] is None and r["rc"] == 0, (what, s["aborted"], r["rc"])
    assert s["hours"] == pytest.approx(HOURS, abs=1e-6), what
    assert s["plans_flown"] >= 0.9 * NOMINAL_PLANS, what
    assert s["failsafe_share"] <= 0.10, what


def loiter_trial(params, sun, grace: float = 3.0) -> dict:
    """A lockstep vehicle (LS_GRACE ``grace``) put into LOITER by someone else, and the loop of an
    orbit planner on it: the loop's result, its wall time and the bound on it (MAX_STALLS + 1
    waits of half the grace, and the plans between), the vehicle's mode after it and the link's
    events (also benchmarks/bench_soak.py, which holds the loop to the bound)."""
    from sitl_aircraft.mission import dawn_utc, season
    from sitl_aircraft.vehicle import Clock, Vehicle, VehicleModel, vehicle_config_from_dict

    cfg = vehicle_config_from_dict({"lockstep": {"grace": grace, "failsafe_speedup": 50.0}})
    model = VehicleModel(cfg)
    port = free_udp_port()
    link = VehicleLink(f"udpin:127.0.0.1:{port}")
    vlink = Link(f"udpout:127.0.0.1:{port}", source_system=1, source_component=1)
    t_start = dawn_utc(season("winter"), model.params.site)
    veh = Vehicle(cfg, vlink, start=t_start, clock=Clock.lockstep(), hours=2.0, model=model)
    stop = threading.Event()
    th = threading.Thread(target=veh.run, args=(stop,), daemon=True)
    th.start()
    result: list = []
    bound = (MAX_STALLS + 1) * 0.5 * grace + 10.0  # the waits, half the vehicle's LS_GRACE each, and the plans between
    try:
        link.wait_heartbeat(10.0)
        link.fetch_params()
        link.set_mode("LOITER")  # the operator's (the loop did not command it)
        link.wait_for(lambda: link.state is not None and link.state.mode == "LOITER", 10.0, "LOITER")
        loop = PlannerLoop(link, BaselinePlanner(params, "orbit", sun), params, sun)
        runner = threading.Thread(target=lambda: result.append(loop.run(t_start + 25 * 80.0)), daemon=True)
        tic = time.monotonic()
        runner.start()
        runner.join(bound + 60.0)
        wall = time.monotonic() - tic
        assert not runner.is_alive(), "the loop did not end"
    finally:
        stop.set()
        th.join(10.0)
        link.close()
        vlink.close()
    return {"result": result[0], "wall": wall, "bound": bound, "mode": veh.mode_name, "events": link.events()}


@pytest.mark.wall_clock
@pytest.mark.slow  # about 10 s: six waits of 1.5 s, a few orbit plans
def test_a_vehicle_in_the_operators_loiter_is_aborted(params, sun_tables):
    """A lockstep vehicle put into LOITER by someone else holds its clock and flies none of the
    plans it accepts: the loop ends after MAX_STALLS + 1 waits with ``aborted`` naming the wedge.
    The wall-time bound on it is measured by benchmarks/bench_soak.py (``loiter``)."""
    r = loiter_trial(params, sun_tables["winter"])
    res = r["result"]
    assert res.aborted is not None and "wedged" in res.aborted and "LOITER" in res.aborted
    assert res.stalls == MAX_STALLS + 1
    assert r["mode"] == "LOITER"  # the operator's LOITER was left alone
    assert any(e.kind == "link" and "wedged" in e.text for e in r["events"])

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

from gcs_planner.link import VehicleLink
from gcs_planner.loop import MAX_STALLS, PlannerLoop
from gcs_planner.planners import BaselinePlanner
from gcs_planner.runs.rehearse import free_udp_port
from sitl_aircraft.link import Link

GCS = [sys.executable, "-m", "gcs_planner.cli"]
HOURS = 1.0
#: What a pause may cost beyond its own length, wall s: one wait for the vehicle (half its
#: LS_GRACE, 30 s) -- the documented bound -- plus slack for a loaded machine.
PAUSE_COST_S = 30.0 + 10.0


def _rehearse(out: Path) -> subprocess.Popen:
    out.mkdir(parents=True, exist_ok=True)
    return subprocess.Popen(
        [*GCS, "rehearse", "--hours", f"{HOURS:g}", "--out", str(out), "--json", "--quiet"],
        stdout=subprocess.PIPE,
        stderr=(out / "gs.err").open("w"),
        text=True,
    )


def _vehicle_pid(gs: subprocess.Popen, out: Path, timeout: float = 120.0) -> int:
    """The rehearsal's vehicle process, once it says it flies."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        logs = list(out.glob("*.vehicle.log"))
        if logs and "flying from" in logs[0].read_text(errors="replace"):
            kids = Path(f"/proc/{gs.pid}/task/{gs.pid}/children").read_text().split()
            if kids:
                return int(kids[0])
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


@pytest.mark.slow  # about 3 min: a nominal 1 h lockstep rehearsal, then three paused ones
@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="/proc and SIGSTOP")
def test_a_paused_vehicle_is_flown_to_the_end_of_the_run(tmp_path):
    tic = time.monotonic()
    rc, nominal = _finish(_rehearse(tmp_path / "nominal"), 600.0)
    wall_nominal = time.monotonic() - tic
    assert rc == 0 and nominal["aborted"] is None
    rng = random.Random()
    for i in range(3):
        out = tmp_path / f"paused{i}"
        tic = time.monotonic()
        gs = _rehearse(out)
        veh = _vehicle_pid(gs, out)
        delay, pause = rng.uniform(0.5, 0.5 * wall_nominal), rng.uniform(5.0, 20.0)
        time.sleep(delay)
        os.kill(veh, signal.SIGSTOP)
        time.sleep(pause)
        os.kill(veh, signal.SIGCONT)
        bound = 1.5 * wall_nominal + pause + PAUSE_COST_S
        rc, s = _finish(gs, bound + 120.0)
        wall = time.monotonic() - tic
        what = (
            f"try {i}: paused {pause:.1f} s at {delay:.1f} s after the vehicle flew; wall {wall:.0f} s (nominal "
            f"{wall_nominal:.0f} s)"
        )
        assert wall <= bound, what
        # the vehicle flew on: the whole run, its plans, and the summary says so
        assert s["aborted"] is None and rc == 0, (what, s["aborted"], rc)
        assert s["hours"] == pytest.approx(HOURS, abs=1e-6), what
        assert s["plans_flown"] >= 0.9 * nominal["plans_flown"], what
        assert s["failsafe_share"] <= 0.10, what


@pytest.mark.alone
@pytest.mark.slow  # about 15 s: six waits of 1.5 s, a few orbit plans
def test_a_vehicle_in_the_operators_loiter_is_aborted_within_the_bound(params, sun_tables):
    """A lockstep vehicle put into LOITER by someone else holds its clock and flies none of the
    plans it accepts: the loop ends after MAX_STALLS + 1 waits with ``aborted`` naming the wedge."""
    from sitl_aircraft.mission import dawn_utc, season
    from sitl_aircraft.vehicle import Clock, Vehicle, VehicleModel, vehicle_config_from_dict

    cfg = vehicle_config_from_dict({"lockstep": {"grace": 3.0, "failsafe_speedup": 50.0}})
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
    try:
        link.wait_heartbeat(10.0)
        link.fetch_params()
        link.set_mode("LOITER")  # the operator's (the loop did not command it)
        link.wait_for(lambda: link.state is not None and link.state.mode == "LOITER", 10.0, "LOITER")
        sun = sun_tables["winter"]
        loop = PlannerLoop(link, BaselinePlanner(params, "orbit", sun), params, sun)
        runner = threading.Thread(target=lambda: result.append(loop.run(t_start + 25 * 80.0)), daemon=True)
        tic = time.monotonic()
        runner.start()
        bound = (MAX_STALLS + 1) * 1.5 + 10.0  # the waits, half the vehicle's LS_GRACE each, and the plans between
        runner.join(bound + 60.0)
        wall = time.monotonic() - tic
        assert not runner.is_alive(), "the loop did not end"
    finally:
        stop.set()
        th.join(10.0)
        link.close()
        vlink.close()
    res = result[0]
    assert wall <= bound
    assert res.aborted is not None and "wedged" in res.aborted and "LOITER" in res.aborted
    assert res.stalls == MAX_STALLS + 1
    assert veh.mode_name == "LOITER"  # the operator's LOITER was left alone
    assert any(e.kind == "link" and "wedged" in e.text for e in link.events())

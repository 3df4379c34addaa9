"""The ground station's link survives hostile telemetry; plan ids; the vehicle's plan queue."""

from __future__ import annotations

import random
import subprocess
import sys

import numpy as np
import pytest
from helpers import free_udp_port

from gcs_planner.link import VehicleLink
from gcs_planner.log.reader import open_recording
from gcs_planner.log.topics import STATE_TOPIC
from gcs_planner.log.writer import Recorder
from gcs_planner.loop import PlannerLoop
from gcs_planner.planners import BaselinePlanner
from sitl_aircraft.autopilot import Autopilot
from sitl_aircraft.link import Link
from sitl_aircraft.trajectory import Trajectory
from sitl_aircraft.trim import TrimSolver


def _state(mav, t_us, x=0.0, h=18288.0, E=3e7):
    return mav.hale_state_encode(
        t_us,
        1000,
        x,
        -3000.0,
        h,
        32.6,
        0.0,
        0.0,
        E,
        0,
        2863,
        -2863,
        0,
        0.5,
        74,
        0.068,
        0.036,
        74,
        0.068,
        0.036,
        15,
        0,
        0,
        0,
        0,
    )


def test_absurd_valid_frames_are_dropped_and_counted(tmp_path):
    port = free_udp_port()
    with Recorder(tmp_path / "gcs.mcap") as rec, VehicleLink(f"udpin:127.0.0.1:{port}", recorder=rec) as link:
        veh = Link(f"udpout:127.0.0.1:{port}", source_system=1, source_component=1)
        good_t = 1482329710_000000
        veh.send(veh.mav.heartbeat_encode(1, 3, 0, 15, 4))  # the link binds to the vehicle at its heartbeat
        veh.send(_state(veh.mav, good_t))
        link.wait_state(timeout_s=5)
        rng = random.Random(7)
        for _ in range(300):
            kind = rng.randrange(4)
            if kind == 0:
                veh.send(_state(veh.mav, 2**63 + rng.randrange(2**62)))  # a time far beyond MCAP's range
            elif kind == 1:
                veh.send(_state(veh.mav, good_t, x=float("nan")))
            elif kind == 2:
                veh.send(_state(veh.mav, good_t, E=float("inf")))
            else:
                veh.send_raw(bytes(rng.randrange(256) for _ in range(rng.randrange(1, 300))))
        stray = Link(f"udpout:127.0.0.1:{port}", source_system=7, source_component=1)  # another system
        stray.send(_state(stray.mav, good_t + 500_000, x=999.0))
        stray.close()
        veh.send(_state(veh.mav, good_t + 1_000_000))
        st = link.wait_state(after=good_t * 1e-6 + 1.0, timeout_s=5)
        assert st.t == pytest.approx(good_t * 1e-6 + 1.0)
        assert link.bad_frames > 100 and link.record_errors == 0
        assert link.link.stats.rx_dropped_foreign == 1 and link.link.peer[1] == veh.local_address[1]
        veh.close()
    times = [m.json()["t"] for m in open_recording(tmp_path / "gcs.mcap").iter_messages([STATE_TOPIC])]
    assert times == [good_t * 1e-6, good_t * 1e-6 + 1.0]


def test_plan_ids_grow_with_the_start_time(params, sun_tables):
    class NoLink:
        def event(self, *a, **k):
            pass

    sun = sun_tables["winter"]
    loop_a = PlannerLoop(NoLink(), BaselinePlanner(params, "orbit", sun), params, sun)
    loop_b = PlannerLoop(NoLink(), BaselinePlanner(params, "orbit", sun), params, sun)  # a later session
    t0 = float(sun.t[100])
    a = [loop_a._next_plan_id(t0 + 80.0 * k) for k in range(5)]
    b = loop_b._next_plan_id(t0 + 80.0 * 5)
    assert a == sorted(a) and len(set(a)) == 5 and b > a[-1]
    assert loop_a._next_plan_id(t0 + 80.0 * 4) == a[-1] + 1  # a replacement for the same start
    assert b < 2**32


def _plan(pid, t0):
    states = np.tile([0.0, -3000.0, 18288.0, 32.6, 0.0, 0.0], (113, 1))
    return Trajectory(
        plan_id=pid, t0=t0, dt=8.0, next_due=t0 + 80.0, states=states, controls=np.tile([74.4, 0.068, 0.036], (112, 1))
    )


def test_a_new_plan_keeps_the_one_in_force(params):
    ap = Autopilot(params, TrimSolver(params), 3000.0)
    ap.accept(_plan(1, 0.0), 0.0)
    ap.accept(_plan(2, 80.0), 10.0)
    ap.accept(_plan(3, 160.0), 50.0)  # two plans queued ahead of the one flying
    assert ap.plan_at(50.0).plan_id == 1 and ap.covered(50.0)
    assert ap.plan_at(100.0).plan_id == 2 and ap.plan_at(170.0).plan_id == 3
    ap.accept(_plan(4, 80.0), 60.0)  # supersedes 2 and 3 from its start
    assert [ap.plan_at(t).plan_id for t in (60.0, 90.0, 200.0)] == [1, 4, 4]


@pytest.mark.wall_clock
@pytest.mark.slow
def test_fly_a_paced_vehicle(tmp_path):
    """``gcs-planner fly`` against a vehicle paced at 10x real time: plans arrive ahead of
    time, the heartbeat keeps up with the vehicle's clock, no failsafe.  (10x leaves a solve
    4 s of wall time: enough on a loaded 2-core machine, where 20x was not.)"""
    port = free_udp_port()
    veh = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "sitl_aircraft.cli",
            "--gcs",
            f"udpout:127.0.0.1:{port}",
            "--speedup",
            "10",
            "--hours",
            "1",
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    try:
        gcs = subprocess.run(
            [
                sys.executable,
                "-m",
                "gcs_planner.cli",
                "fly",
                "--connect",
                f"udpin:127.0.0.1:{port}",
                "--hours",
                "0.06",
                "--planner",
                "nmpc",
                "--out",
                str(tmp_path),
                "--quiet",
                "--json",
            ],
            capture_output=True,
            text=True,
            timeout=120,
        )
    finally:
        veh.terminate()
        out, _ = veh.communicate(timeout=10)
    assert gcs.returncode == 0, gcs.stderr
    import json

    s = json.loads(gcs.stdout)
    assert s["n_solves"] >= 3 and s["n_failed"] == 0 and s["n_rejected"] == 0
    assert s["failsafe_s"] == 0.0 and s["plans_flown"] >= 3
    # the vehicle keeps flying after the ground station has left (until terminated): its "GCS
    # heartbeat lost" then is right; during the flight (vehicle time at 10x the wall time since
    # the vehicle started) there must be none
    import datetime as dt

    stamps = [
        (dt.datetime.strptime(ln[:23], "%Y-%m-%d %H:%M:%S,%f"), ln) for ln in out.splitlines() if ln[:4].isdigit()
    ]
    t0 = stamps[0][0]
    during = [
        ln for w, ln in stamps if "failsafe" in ln.lower() and (w - t0).total_seconds() * 10.0 < s["hours"] * 3600.0
    ]
    assert not during, out


def test_status_text_keeps_the_vehicles_severity(tmp_path):
    """A STATUSTEXT's MAV_SEVERITY goes into its event's data, so /log gets the finer level."""
    from gcs_planner.log import foxglove as fx
    from gcs_planner.log.topics import EVENT_TOPIC

    port = free_udp_port()
    with Recorder(tmp_path / "gcs.mcap") as rec, VehicleLink(f"udpin:127.0.0.1:{port}", recorder=rec) as link:
        veh = Link(f"udpout:127.0.0.1:{port}", source_system=1, source_component=1)
        t_us = 1482329710_000000
        veh.send(veh.mav.heartbeat_encode(1, 3, 0, 15, 4))
        veh.send(_state(veh.mav, t_us))
        link.wait_state(timeout_s=5)
        for sev in (2, 5):  # CRITICAL, NOTICE
            veh.send(veh.mav.statustext_encode(sev, f"severity {sev}".encode()))
        veh.send(_state(veh.mav, t_us + 1_000_000))
        link.wait_state(after=t_us * 1e-6 + 1.0, timeout_s=5)
        veh.close()
    reader = open_recording(tmp_path / "gcs.mcap")
    texts = [m.json() for m in reader.iter_messages([EVENT_TOPIC]) if m.json()["kind"] == "statustext"]
    assert [(e["severity"], e["data"]) for e in texts] == [
        ("error", {"mav_severity": 2}),
        ("info", {"mav_severity": 5}),
    ]
    levels = [m.json()["level"] for m in reader.iter_messages([fx.LOG_TOPIC]) if m.json()["name"] == "statustext"]
    assert levels == [5, 2]  # FATAL (CRITICAL), INFO (NOTICE)

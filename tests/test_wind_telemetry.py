"""The wind the vehicle reports and the planner flies (gcs_planner.wind_estimate): the hale
vehicle streams WIND_COV (PX4's message, common.xml) before each state, the ground station
keeps the reports and plans with their recent mean, and a gale the ground station was told
nothing about is held by measuring it."""

from __future__ import annotations

import json
import math
import subprocess
import sys
import threading
from pathlib import Path

import numpy as np
import pytest
from helpers import free_udp_port

from gcs_planner.link import VehicleLink
from gcs_planner.log.reader import open_recording
from gcs_planner.log.topics import SOLVE_TOPIC
from gcs_planner.wind_estimate import MeasuredWind, WindReports, measured_wind
from sitl_aircraft.dialect import hale
from sitl_aircraft.link import Link
from sitl_aircraft.wind import components, parse_wind


def test_the_mean_takes_the_window_up_to_the_state_and_refuses_what_is_not_a_wind() -> None:
    r = WindReports()
    for k in range(100):
        assert r.add(1000.0 + k, 1.0 * k, -2.0, 20000.0)
    m = r.mean(1059.0, 10.0)  # reports 1050..1059
    assert m is not None and m.t == pytest.approx(1054.5) and m.north == pytest.approx(54.5) and m.east == -2.0
    assert r.mean(999.0, 60.0) is None  # nothing before the first report
    assert not r.add(1100.0, math.nan, 0.0, 20000.0) and not r.add(1100.0, 200.0, 0.0, 20000.0)
    assert len(r) == 100
    shown = [r.refuse() for _ in range(100)]  # a flood of bad reports: an event at the 1st, 10th and 100th
    assert [i + 1 for i, s in enumerate(shown) if s] == [1, 10, 100] and r.rejected == 100
    assert r.add(10.0, 0.0, 0.0, 0.0) and len(r) == 1  # a rewound vehicle clock starts over


def test_the_planners_wind_is_the_known_field_moved_onto_the_measurement(tmp_path: Path) -> None:
    r = WindReports()
    for k in range(60):
        r.add(2000.0 + k, *components(12.0, 270.0), 18000.0)
    mean = r.mean(2059.0, 60.0)
    calm = measured_wind(None, mean)  # nothing known: the measured wind everywhere, steady
    n, e = calm.at(np.array([15000.0, 25000.0]), 2100.0)
    assert np.allclose(n, 0.0, atol=1e-9) and np.allclose(e, 12.0) and not calm.calm
    assert "12.0 m/s from 270 deg" in calm.describe()
    table = tmp_path / "profile.csv"
    table.write_text("altitude_m,speed_mps,from_deg\n15000,5,200\n20000,10,250\n25000,22,300\n")
    profile = parse_wind(str(table))
    known = measured_wind(profile, mean)
    kn, ke = known.at(mean.h, mean.t)  # equals the measurement where it was taken
    assert float(kn) == pytest.approx(mean.north, abs=1e-9) and float(ke) == pytest.approx(mean.east, abs=1e-9)
    pn, pe = profile.at(25000.0, mean.t)  # elsewhere: the profile's shape, moved by the same amount
    qn, qe = known.at(25000.0, mean.t)
    bn, be = profile.at(mean.h, mean.t)
    assert float(qe - pe) == pytest.approx(mean.east - float(be)) and float(qn - pn) == pytest.approx(-float(bn))
    assert MeasuredWind(None, 0.0, 0.0, "measured").calm  # a calm measurement plans exactly as calm air


def test_the_vehicle_reports_the_wind_it_flies_in() -> None:
    """A lockstep vehicle in a 20 m/s westerly with reporting noise (0.5 m/s a component):
    WIND_COV goes out before HALE_STATE within a step (so a state's planner has every report up
    to it), at the aircraft's altitude, and a minute of reports averages to the truth."""
    from sitl_aircraft.mission import dawn_utc, season
    from sitl_aircraft.vehicle import Clock, Vehicle, VehicleModel, vehicle_config_from_dict

    cfg = vehicle_config_from_dict(
        {
            "lockstep": {"grace": 0.2, "failsafe_speedup": 200.0},
            "disturbances": {"wind": "20@270", "sensor_noise": True, "seed": 5},
        }
    )
    model = VehicleModel(cfg)
    port = free_udp_port()
    link = VehicleLink(f"udpin:127.0.0.1:{port}")
    vlink = Link(f"udpout:127.0.0.1:{port}", source_system=1, source_component=1)
    t_start = dawn_utc(season("winter"), model.params.site)
    veh = Vehicle(cfg, vlink, start=t_start, clock=Clock.lockstep(), hours=0.05, model=model)
    ids = [mid for _, mid, _ in veh.telemetry._streams]
    assert ids.index(hale.MAVLINK_MSG_ID_WIND_COV) < ids.index(hale.MAVLINK_MSG_ID_HALE_STATE)
    stop = threading.Event()
    th = threading.Thread(target=veh.run, args=(stop,), daemon=True)
    th.start()
    try:
        link.wait_heartbeat(10.0)
        st = link.wait_state(after=t_start + 120.0, timeout_s=30.0)  # the failsafe's LOITER, fast
    finally:
        stop.set()
        th.join(10.0)
        link.close()
        vlink.close()
    mean = link.wind_reports.mean(st.t, 60.0)
    assert mean is not None and len(link.wind_reports) >= 120
    assert abs(mean.north - 0.0) < 0.3 and abs(mean.east - 20.0) < 0.3, mean  # 60 draws of 0.5 m/s: 0.065 sigma
    assert abs(mean.h - st.h) < 50.0
    assert link.wind_reports.rejected == 0


@pytest.mark.slow  # about 30 s: an NMPC rehearsal of 0.3 h in a gale
def test_a_gale_nobody_told_the_ground_station_about_is_measured_and_held(tmp_path: Path) -> None:
    """The vehicle's truth blows 20 m/s from the west with gusts (its TOML's [disturbances]);
    the ground station knows no wind.  The NMPC plans every horizon with the reported wind
    (within 3 m/s of the truth; the first two plans, both planned from the state at the start,
    calm: nothing was flown nor reported yet) and keeps the hard radius (3300 m) with no
    breach.  Planned blind, the same day breaches (10.5 km, tests/test_wind.py shows it for a
    known profile hidden from the planner; ``--hide-wind`` hides the reports too)."""
    toml = tmp_path / "gale.toml"
    toml.write_text('[disturbances]\nwind = "20@270"\ngust_std = 1.5\nsensor_noise = true\nseed = 3\n')
    res = subprocess.run(
        [sys.executable, "-m", "gcs_planner.cli", "rehearse", "--hours", "0.3", "--vehicle-config", str(toml)]
        + ["--out", str(tmp_path), "--quiet", "--json"],
        capture_output=True,
        text=True,
        timeout=900,
    )
    assert res.stdout, res.stderr
    s = json.loads(res.stdout)
    assert s["aborted"] is None and s["vehicle_breaches"] == 0 and s["max_radius_m"] <= 3300.0, s
    solves = [m.json() for m in open_recording(Path(s["mcap"])).iter_messages([SOLVE_TOPIC])]
    assert len(solves) >= 13
    for q in solves[:2]:  # planned from the state at the start (lockstep: the state at the hold point)
        assert q["wind_north"] == q["wind_east"] == 0.0
    for q in solves[2:]:
        assert math.hypot(q["wind_north"] - 0.0, q["wind_east"] - 20.0) < 3.0, q

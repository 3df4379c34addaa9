"""Lockstep rehearsals repeat: the same case twice gives the same recorded states, plans and
solver iterations, bit for bit; raw frames are stamped with their own vehicle time."""

from __future__ import annotations

from pathlib import Path

import pytest
from helpers import flight_content

from gcs_planner.log.reader import open_recording
from gcs_planner.log.topics import PLAN_TOPIC, SOLVE_TOPIC, STATE_TOPIC
from gcs_planner.run_settings import RehearsalConfig
from gcs_planner.runs.rehearse import rehearse

pytestmark = pytest.mark.slow


#: 12 min of vehicle time (9 plans) from 4 h after the winter dawn: the case of conftest.py's ``noon_nmpc_run``.
HOURS, START_H = 0.2, 4.0


@pytest.fixture(scope="session")
def two_runs(tmp_path_factory, noon_nmpc_run):
    """The same case twice: conftest.py's run (flown once for the test run, also the NMPC of
    test_rehearsal.py's noon test) and this module's own."""
    cfg = RehearsalConfig(
        season="winter",
        planner="nmpc",
        hours=HOURS,
        start_offset_h=START_H,
        out_dir=tmp_path_factory.mktemp("run1"),
        progress=False,
    )
    again = rehearse(cfg)
    assert (noon_nmpc_run["t_start_utc"], noon_nmpc_run["planner"]) == (again["t_start_utc"], "nmpc")
    return [noon_nmpc_run, again]


def test_two_lockstep_rehearsals_record_the_same_states_and_plans(two_runs):
    a, b = (flight_content(Path(s["mcap"])) for s in two_runs)
    assert len(a[STATE_TOPIC]) >= HOURS * 3600 - 5
    assert len(a[PLAN_TOPIC]) >= 9
    for topic in (STATE_TOPIC, PLAN_TOPIC, SOLVE_TOPIC):
        assert len(a[topic]) == len(b[topic]), topic
        for (ta, pa), (tb, pb) in zip(a[topic], b[topic]):
            assert ta == tb and pa == pb, (topic, ta, tb)
    assert two_runs[0]["E_end_MJ"] == two_runs[1]["E_end_MJ"]
    assert two_runs[0]["iterations_mean"] == two_runs[1]["iterations_mean"]


def test_raw_downlink_frames_keep_the_vehicle_rhythm(two_runs):
    rec = open_recording(Path(two_runs[0]["mcap"]))
    states = {m.log_time_ns for m in rec.iter_messages([STATE_TOPIC])}
    frames = [m.log_time_ns for m in rec.iter_messages(["/mavlink/downlink"])]
    distinct = set(frames)
    # about one log time per second of vehicle time, as the state channel has
    assert len(distinct) >= 0.95 * len(states)
    assert distinct <= states | {min(frames)}
    # log times never go backwards by more than a second along the stream
    assert all(b >= a - 1_000_000_000 for a, b in zip(frames, frames[1:]))

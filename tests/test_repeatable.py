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


@pytest.fixture(scope="module")
def two_runs(tmp_path_factory):
    runs = []
    for i in range(2):
        out = tmp_path_factory.mktemp(f"run{i}")
        cfg = RehearsalConfig(
            season="winter", planner="nmpc", hours=0.25, start_offset_h=5.0, out_dir=out, progress=False
        )
        runs.append(rehearse(cfg))
    return runs


def test_two_lockstep_rehearsals_record_the_same_states_and_plans(two_runs):
    a, b = (flight_content(Path(s["mcap"])) for s in two_runs)
    assert len(a[STATE_TOPIC]) >= 0.25 * 3600 - 5
    assert len(a[PLAN_TOPIC]) >= 11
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

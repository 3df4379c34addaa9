"""Helpers shared by the tests (import as ``from helpers import ...``; tests/ is on the path)."""

from __future__ import annotations

from pathlib import Path

from gcs_planner.log.reader import open_recording
from gcs_planner.log.topics import PLAN_TOPIC, SOLVE_TOPIC, STATE_TOPIC

#: Fields that are wall-clock facts, not results: solve times, and whether the vehicle got to
#: a hold point before the next plan did (it then repeats the held state once per wall second).
WALL_FIELDS = ("solve_s", "total_s", "wall_solve_s", "holding")


def flight_content(path: Path, topics: tuple[str, ...] = (STATE_TOPIC, PLAN_TOPIC, SOLVE_TOPIC)) -> dict[str, list]:
    """What a lockstep run must repeat exactly: per topic, the (log time, payload) pairs without
    the wall-clock fields, a hold's repeats of one state kept once."""
    out: dict[str, list] = {t: [] for t in topics}
    for m in open_recording(path).iter_messages(list(topics)):
        item = (m.log_time_ns, {k: v for k, v in m.json().items() if k not in WALL_FIELDS})
        if not (m.topic == STATE_TOPIC and out[STATE_TOPIC] and out[STATE_TOPIC][-1] == item):
            out[m.topic].append(item)
    return out

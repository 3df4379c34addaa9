"""The suite's two lanes of xdist workers (tests/lanes.py): which runs start waiting workers."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import lanes
import pytest


class _Config:
    def __init__(self, markexpr: str) -> None:
        self.markexpr = markexpr

    def getoption(self, name: str, default: object = None) -> object:
        return self.markexpr if name == "markexpr" else default


@pytest.mark.parametrize(
    "markexpr, waiting",
    [("", True), ("not slow", False), ("slow", True), ("wall_clock", True), ("not wall_clock", False)],
)
def test_the_fast_lane_starts_no_waiting_worker(markexpr: str, waiting: bool) -> None:
    """The fast lane (``-m "not slow"``) selects no waiting test (each is slow too): a worker a
    core; the whole suite, or an expression that can select one, starts the two waiting workers."""
    assert lanes.selects_waiting(_Config(markexpr)) is waiting


@pytest.mark.parametrize("workerid, lane", [("gw0", "computing"), ("gw2", "waiting")])
def test_the_computing_workers_yield_to_the_waiting_ones(workerid: str, lane: str) -> None:
    """Of a laned run on two cores, gw0 computes and runs at nice +10 at least, gw2 waits and
    keeps the priority it was given (a process of its own: a priority, once lowered, stays
    lowered; this one may run in a computing worker, at nice 10 already)."""
    assert lanes.lane_of(workerid, 2) == lane
    code = (
        "import os, lanes\n"
        "class C: workerinput = {'workerid': %r, 'hale_lane': %r}\n"
        "before = os.nice(0); lanes.lower_priority(C()); print(before, os.nice(0))" % (workerid, lane)
    )
    out = subprocess.run([sys.executable, "-c", code], cwd=Path(__file__).parent, capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    before, after = map(int, out.stdout.split())
    assert after == (max(before, lanes.COMPUTING_NICE) if lane == "computing" else before)

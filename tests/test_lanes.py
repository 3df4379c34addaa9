"""The suite's two lanes of xdist workers (tests/lanes.py): which runs start waiting workers."""

from __future__ import annotations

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

"""Two lanes of pytest-xdist workers: one worker a core for the tests that compute, and two more
for the tests marked ``wall_clock``, which spend most of their time waiting on the clock (a
vehicle paced at 20x, a process paused or killed and watched for seconds) and little of it on a
core.  On one lane of a worker a core, each wait of those left a core idle.

The controller's scheduler (:class:`LaneScheduling`, from ``pytest_xdist_make_scheduler`` in
conftest.py) deals the collection in the order the workers collected it (conftest.py: longest
first): a computing worker takes the next computing test, or a waiting one when no computing
test is left; a waiting worker takes only waiting tests, and stops when none is left.  Which
tests wait is known where the markers are, in the workers: the first worker writes their ids to
the file the controller named (``workerinput["hale_lanes"]``), before it reports its collection.

The computing workers run at a lower priority (``nice`` +:data:`COMPUTING_NICE`, their children
too): a waiting test's vehicle and planner, paced on the wall clock, get a core as soon as they
need one, as on an idle machine, instead of a third of one beside two computing workers (a
paced NMPC flight's first solve took 11 s instead of 2 s, and its vehicle flew five re-plans
without a plan).

Each worker holds two tests at a time (the one it runs and the next: a worker runs a test when
it knows its successor), as ``--maxschedchunk 2`` asked of xdist's own load scheduling.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import pytest
from xdist.scheduler import LoadScheduling

#: The marker of the tests that wait on the wall clock (pyproject.toml declares it).
MARKER = "wall_clock"
#: Workers of the waiting lane, beside one a core.
WAITING_WORKERS = 2
#: How many tests a worker holds (the running one and its successor).
HELD = 2
#: How much lower the computing workers' priority is (``os.nice``; Linux's scheduler then gives a
#: waiting test's processes about nine tenths of a core they share with a computing one).
COMPUTING_NICE = 10


def cores() -> int:
    """The cores this process may run on."""
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1


def selects_waiting(config: pytest.Config) -> bool:
    """Whether the run's ``-m`` expression can select a waiting test (each is marked ``slow`` and
    ``wall_clock``; a test's other markers are taken to be absent)."""
    from _pytest.mark.expression import Expression

    expr = config.getoption("markexpr", "")
    if not expr:
        return True
    return Expression.compile(expr).evaluate(lambda name, **kwargs: name in ("slow", MARKER))


def check_markers(items: list[pytest.Item]) -> None:
    """Every waiting test is slow too (:func:`selects_waiting` counts on it)."""
    for item in items:
        if item.get_closest_marker(MARKER) and not item.get_closest_marker("slow"):
            raise pytest.UsageError(f"{item.nodeid}: a {MARKER} test is marked slow too (tests/lanes.py)")


def lane_of(workerid: str, computing: int) -> str:
    """``"computing"`` for the workers ``gw0 .. gw{computing-1}``, else ``"waiting"``."""
    return "computing" if int(workerid.removeprefix("gw")) < computing else "waiting"


def lower_priority(config: pytest.Config) -> None:
    """In a computing worker of a laned run: lower this process's priority (and its children's)
    to nice :data:`COMPUTING_NICE` at least."""
    workerinput = getattr(config, "workerinput", None)
    if workerinput and workerinput.get("hale_lane") == "computing" and hasattr(os, "nice"):
        os.nice(max(0, COMPUTING_NICE - os.nice(0)))


def write_waiting(config: pytest.Config, items: list[pytest.Item]) -> None:
    """In the first xdist worker of a laned run: the ids of the collected tests marked
    ``wall_clock``, to the controller's file (written whole, then renamed into place)."""
    workerinput = getattr(config, "workerinput", None)
    if not workerinput or "hale_lanes" not in workerinput or workerinput.get("workerid") != "gw0":
        return
    path = Path(workerinput["hale_lanes"])
    tmp = path.with_suffix(".tmp")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp.write_text(json.dumps([item.nodeid for item in items if item.get_closest_marker(MARKER)]))
        tmp.replace(path)
    except OSError:  # no file: one lane, the computing workers run every test
        pass


class LaneScheduling(LoadScheduling):
    """xdist's load scheduling with the workers ``gw0 .. gw{computing-1}`` for the computing tests
    and the others for the waiting ones (see the module docstring)."""

    def __init__(self, config: pytest.Config, log: Any, computing: int, lanes: Path) -> None:
        super().__init__(config, log)
        self.computing = computing
        self.lanes = lanes
        self.waiting: set[int] = set()

    def _waits(self, node: Any) -> bool:
        return lane_of(node.gateway.id, self.computing) == "waiting"

    def _eligible(self, node: Any) -> list[int]:
        if self._waits(node):
            return [i for i in self.pending if i in self.waiting]
        computing = [i for i in self.pending if i not in self.waiting]
        return computing or list(self.pending)  # a free core takes a waiting test at the end

    def check_schedule(self, node: Any, duration: float = 0) -> None:
        if node.shutting_down:
            return
        eligible = self._eligible(node)
        if not eligible:
            node.shutdown()  # it runs what it holds, then stops
            return
        send = eligible[: max(0, HELD - len(self.node2pending[node]))]
        if send:
            for i in send:
                self.pending.remove(i)
            self.node2pending[node].extend(send)
            node.send_runtest_some(send)

    def schedule(self) -> None:
        assert self.collection_is_completed
        if self.collection is not None:
            for node in self.nodes:
                self.check_schedule(node)
            return
        if not self._check_nodes_have_same_collection():
            self.log("**Different tests collected, aborting run**")
            return
        self.collection = next(iter(self.node2collection.values()))
        self.pending[:] = range(len(self.collection))
        ids = set(json.loads(self.lanes.read_text())) if self.lanes.exists() else set()
        self.waiting = {i for i, nodeid in enumerate(self.collection) if nodeid in ids}
        for node in self.nodes:
            self.check_schedule(node)

"""The planner loop's failure policy: warm solve, cold retry, previous tail, orbit."""

from __future__ import annotations

import numpy as np
import pytest

from gcs_planner.loop import PlannerLoop
from gcs_planner.nmpc import NmpcError
from gcs_planner.planners import BaselinePlanner, PlannerOutput
from gcs_planner.planners.baselines import initial_state
from gcs_planner.run_settings import LoopConfig
from gcs_planner.testing.faults import FaultInjection
from sitl_aircraft.mission import dawn_utc, season


class FakeLink:
    drains_while_solving = False

    def __init__(self) -> None:
        self.events = []

    def event(self, kind, text, severity="info", t=None, **data):
        self.events.append((kind, text, data))


class FlakyPlanner:
    """A planner that fails when told to (warm and cold), else flies the orbit."""

    name = "nmpc"
    wind = None
    set_iteration_hook = None

    def __init__(self, inner: BaselinePlanner, fail_warm: set[int], fail_cold: set[int]) -> None:
        self.inner, self.fail_warm, self.fail_cold, self.calls = inner, fail_warm, fail_cold, 0

    def observe(self, x, t):
        pass

    def plan(self, x0, u_prev, t0):
        self.calls += 1
        if self.calls - 1 in self.fail_warm:
            raise NmpcError("sun table does not cover the horizon")
        return self.inner.plan(x0, u_prev, t0)

    def plan_cold(self, x0, u_prev, t0):
        if self.calls - 1 in self.fail_cold:
            return PlannerOutput.failed("Maximum_Iterations_Exceeded")
        return self.inner.plan(x0, u_prev, t0)


@pytest.fixture()
def setup(params, sun_tables):
    sun = sun_tables["winter"]
    t0 = dawn_utc(season("winter"), params.site) + 3600.0
    return params, sun, t0, initial_state(params)


def test_policy_sequence(setup):
    params, sun, t0, x0 = setup
    flaky = FlakyPlanner(BaselinePlanner(params, "orbit", sun), fail_warm={1, 2, 3}, fail_cold={2, 3})
    link = FakeLink()
    loop = PlannerLoop(link, flaky, params, sun, config=LoopConfig())
    u = np.zeros(3)
    policies = []
    for k in range(5):
        out, rec = loop.plan_with_policy(x0, u, t0 + 80.0 * k)
        policies.append(rec.policy)
        tr = out.trajectory
        assert tr.t0 == pytest.approx(t0 + 80.0 * k)
        assert tr.states.shape[0] == tr.controls.shape[0] + 1
        assert np.all(np.isfinite(tr.states))
    # 0 fine; 1 warm fails, cold works; 2 both fail -> tail of plan 1; 3 both fail, the tail of
    # plan 1 still covers a shift -> tail again; 4 fine
    assert policies == ["warm", "cold-retry", "previous-tail", "previous-tail", "warm"]
    assert [e[0] for e in link.events] == ["solver-failure"] * 3


def test_orbit_when_no_tail(setup):
    params, sun, t0, x0 = setup
    flaky = FlakyPlanner(BaselinePlanner(params, "orbit", sun), fail_warm={0}, fail_cold={0})
    loop = PlannerLoop(FakeLink(), flaky, params, sun)
    out, rec = loop.plan_with_policy(x0, np.zeros(3), t0)
    assert rec.policy == "orbit" and not rec.success
    assert out.status == "orbit"


def test_injected_failures(setup):
    params, sun, t0, x0 = setup
    loop = PlannerLoop(
        FakeLink(), BaselinePlanner(params, "state-machine", sun), params, sun, faults=FaultInjection(fail_solves=(0,))
    )
    _, rec = loop.plan_with_policy(x0, np.zeros(3), t0)
    assert rec.policy == "orbit" and rec.status.startswith("injected failure")


def test_a_bug_in_the_planner_is_counted_and_flown_around(setup):
    params, sun, t0, x0 = setup

    class Broken(FlakyPlanner):
        def plan(self, x0, u_prev, t0):
            raise IndexError("a bug")

    loop = PlannerLoop(FakeLink(), Broken(BaselinePlanner(params, "orbit", sun), set(), set()), params, sun)
    out, rec = loop.plan_with_policy(x0, np.zeros(3), t0)
    assert rec.policy == "cold-retry" and loop.result.planner_bugs == 1
    assert rec.status.startswith("bug: IndexError")

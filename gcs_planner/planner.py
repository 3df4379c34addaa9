"""The planner loop: every 80 s of vehicle time, plan the next horizon and uplink it.

Timeline (vehicle time is the master clock; plans start on the 8 s node grid):

    t_k = t_first + k * shift.  Plan k starts at t_k, covers 15 min, and says the next plan is
    due at t_{k+1} = t_k + shift.

    As soon as plan k is acknowledged, the loop takes the latest measured state (at t_meas),
    predicts the state at t_{k+1} by flying the planner's model with the autopilot's tracking
    law along the plans already sent (:class:`StatePredictor`), solves plan k+1 from there and
    uplinks it.  The solve therefore overlaps the vehicle's flight of plan k (real-time NMPC
    with a one-period delay); the vehicle's feedback on the planned states absorbs the
    prediction error.  In lockstep the vehicle holds its clock at t_{k+1} until plan k+1
    arrives, so a slow solve costs wall time, never vehicle time, and a run is repeatable.
    With ``--speedup`` the loop waits until the vehicle is ``lead_s`` before t_{k+1}, and
    skips ahead on the grid if the vehicle is already too close.

Failure policy (always recorded on /planner/solve and /events):
    1. the planner's warm solve;  2. a cold retry;  3. the previous plan's tail from t_{k+1}
    (if it still covers at least one shift);  4. the minimum-power orbit from the predicted state.
A plan the vehicle refuses is replaced by the orbit plan; if that is refused too, the vehicle
is commanded to LOITER and the loop carries on with the next period.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np

from sitl_aircraft.integrator import TrackFlight
from sitl_aircraft.params import AircraftParams
from sitl_aircraft.plan import Plan
from sitl_aircraft.sun import SunTable

from .link import LinkTimeout, PlanUplinkError, VehicleLink
from .planners import BaselinePlanner, Planner, PlannerOutput
from .recorder import Recorder
from .topics import PLAN_TOPIC, SOLVE_TOPIC, PlanRecord, SolveRecord, VehicleState

__all__ = ["LoopConfig", "LoopResult", "PlannerLoop", "StatePredictor"]

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class LoopConfig:
    """Timing of the loop (vehicle-time seconds unless ``_wall``)."""

    shift_s: float = 80.0
    dt_node: float = 8.0
    lockstep: bool = True
    lead_s: float = 40.0  # --speedup: start planning this long before the next plan is due
    min_lead_s: float = 8.0  # --speedup: a plan must reach the vehicle this long before its start
    state_timeout_wall: float = 30.0
    fail_solves: tuple[int, ...] = ()  # fault injection (tests): these solve indices fail


@dataclass
class LoopResult:
    """What the loop did: per-solve statistics and the final state."""

    solves: list[SolveRecord] = field(default_factory=list)
    plans: int = 0
    rejected: int = 0
    final_state: VehicleState | None = None
    first_state: VehicleState | None = None
    max_radius: float = 0.0
    interrupted: bool = False


class StatePredictor:
    """Fly the planner's model with the autopilot's tracking law along the plans sent, to
    predict where the vehicle will be at the start of the next plan (1 s RK4 steps)."""

    def __init__(self, params: AircraftParams, sun: SunTable) -> None:
        self.sun = sun
        self._fly8 = TrackFlight(params, 1.0, 8)
        self._fly1 = TrackFlight(params, 1.0, 1)

    @staticmethod
    def _active(plans: list[Plan], t: float) -> Plan:
        for p in reversed(plans):
            if p.t0 <= t + 1e-6:
                return p
        return plans[0]

    def _refs(self, plans: list[Plan], times: np.ndarray) -> np.ndarray:
        out = np.empty((9, times.size))
        for i, t in enumerate(times):
            out[:, i] = np.asarray(self._active(plans, float(t)).reference(float(t)), dtype=float)
        return out

    def predict(self, x: np.ndarray, t: float, t_target: float, plans: list[Plan]) -> np.ndarray:
        """State (7,) at ``t_target`` from state ``x`` at ``t`` (UNIX s) under ``plans``."""
        n = int(round(t_target - t))
        x = np.asarray(x, dtype=float)
        if n <= 0 or not plans:
            return x
        times = t + np.arange(n, dtype=float)
        sun = np.vstack(list(self.sun.sample(times)))
        refs = self._refs(plans, times)
        i = 0
        while n - i >= 8:
            xs, _ = self._fly8.run(x, refs[:, i : i + 8], sun[:, i : i + 8])
            x, i = xs[:, -1], i + 8
        while i < n:
            xs, _ = self._fly1.run(x, refs[:, i : i + 1], sun[:, i : i + 1])
            x, i = xs[:, -1], i + 1
        return x


class PlannerLoop:
    """Plan, uplink and record for one vehicle until vehicle time ``t_end``."""

    def __init__(
        self,
        link: VehicleLink,
        planner: Planner,
        params: AircraftParams,
        sun: SunTable,
        *,
        recorder: Recorder | None = None,
        config: LoopConfig = LoopConfig(),
        progress: Callable[[VehicleState | None, SolveRecord | None], None] | None = None,
    ) -> None:
        self.link, self.planner, self.params, self.sun = link, planner, params, sun
        self.recorder = recorder
        self.cfg = config
        self.progress = progress
        self.predictor = StatePredictor(params, sun)
        self.orbit = BaselinePlanner(params, "orbit", sun, dt_node=config.dt_node) if planner.name != "orbit" else planner
        self.result = LoopResult()
        self._plan_id = 0
        self._prev: PlannerOutput | None = None
        self._n_solves = 0

    # -- one planning step with the failure policy ----------------------------------------------
    def _call(self, fn: Callable[..., PlannerOutput], x0: np.ndarray, u_prev: np.ndarray, t0: float, inject: bool) -> PlannerOutput | None:
        if inject:
            return PlannerOutput(t=np.array([t0]), states=np.zeros((1, 7)), controls=np.zeros((0, 4)), success=False, status="injected failure")
        try:
            return fn(x0, u_prev, t0)
        except (RuntimeError, ValueError, ArithmeticError) as exc:  # NmpcError and numerical trouble
            log.warning("planner %s raised: %s", self.planner.name, exc)
            return PlannerOutput(t=np.array([t0]), states=np.zeros((1, 7)), controls=np.zeros((0, 4)), success=False, status=f"error: {exc}")

    def plan_with_policy(self, x0: np.ndarray, u_prev: np.ndarray, t0: float) -> tuple[PlannerOutput, SolveRecord]:
        """Run the failure policy; returns the output to fly and its record."""
        idx = self._n_solves
        self._n_solves += 1
        inject = idx in self.cfg.fail_solves
        tic = time.perf_counter()
        attempts, policy = 1, "warm"
        out = self._call(self.planner.plan, x0, u_prev, t0, inject)
        first_status = out.status if out is not None else "none"
        if (out is None or not out.success) and hasattr(self.planner, "plan_cold"):
            attempts, policy = 2, "cold-retry"
            out = self._call(getattr(self.planner, "plan_cold"), x0, u_prev, t0, inject)
        if out is None or not out.success:
            tail = self._prev.tail(t0) if self._prev is not None else None
            if tail is not None and tail.t[-1] - t0 >= self.cfg.shift_s:
                attempts, policy, out = attempts + 1, "previous-tail", tail
            else:
                attempts, policy = attempts + 1, "orbit"
                out = self.orbit.plan(x0, u_prev, t0)
        if policy != "warm":
            self.link.event("solver-failure", f"{self.planner.name} at t0={t0:.0f}: {first_status}; flying {policy}", "warning", t=t0, policy=policy)
        rec = SolveRecord(
            plan_id=self._plan_id + 1, planner=self.planner.name if policy in ("warm", "cold-retry") else policy,
            t_start=t0, success=policy == "warm", status=first_status if policy == "warm" else f"{first_status} -> {policy}",
            iterations=int(out.iterations), solve_s=float(out.solve_s), total_s=time.perf_counter() - tic,
            attempts=attempts, policy=policy, objective=float(out.objective),
        )
        if policy in ("warm", "cold-retry"):
            self._prev = out
        return out, rec

    def _to_plan(self, out: PlannerOutput, t0: float) -> Plan:
        self._plan_id += 1
        lim = self.params.limits
        ctrl = np.column_stack([
            np.clip(out.controls[:, 0], lim.thrust_min, lim.thrust_max),
            np.clip(out.controls[:, 1], lim.alpha_min, lim.alpha_max),
            np.clip(out.controls[:, 2], -lim.bank_max, lim.bank_max),
        ])
        return Plan(plan_id=self._plan_id, t0=float(out.t[0]), dt=out.dt, next_due=t0 + self.cfg.shift_s,
                    states=out.states[:, :6].copy(), controls=ctrl)

    def _record_plan(self, plan: Plan, out: PlannerOutput, name: str) -> None:
        if self.recorder is None:
            return
        rec = PlanRecord(
            plan_id=plan.plan_id, planner=name, t0=plan.t0, dt=plan.dt, next_due=plan.next_due,
            states=out.states.tolist(), controls=out.controls.tolist(), predicted_E_end=float(out.states[-1, 6]),
            wall_solve_s=float(out.solve_s),
        )
        self.recorder.write(PLAN_TOPIC, rec.as_dict(), plan.t0)

    def _uplink(self, out: PlannerOutput, t0: float, name: str, x0: np.ndarray, u_prev: np.ndarray) -> Plan | None:
        plan = self._to_plan(out, t0)
        try:
            self.link.send_plan(plan)
        except PlanUplinkError as exc:
            self.result.rejected += 1
            self.link.event("plan-rejected", str(exc), "error", t=t0, plan_id=plan.plan_id)
            if name == "orbit":
                self.link.set_mode("LOITER")
                return None
            orbit = self.orbit.plan(x0, u_prev, t0)
            return self._uplink(orbit, t0, "orbit", x0, u_prev)
        self._record_plan(plan, out, name)
        self.result.plans += 1
        return plan

    # -- the loop --------------------------------------------------------------------------------
    def run(self, t_end: float, should_stop: Callable[[], bool] = lambda: False) -> LoopResult:
        """Plan until the vehicle reaches ``t_end`` (UNIX s of vehicle time)."""
        cfg = self.cfg
        st = self.link.wait_state(timeout_s=cfg.state_timeout_wall)
        self.result.first_state = st
        t_k = st.t if cfg.lockstep else st.t + cfg.lead_s
        x_pred = np.array(st.flight_state)
        x_pred = self.predictor.predict(x_pred, st.t, t_k, []) if not cfg.lockstep else x_pred
        u_prev = np.array([st.thrust, st.alpha, st.bank])
        plans: list[Plan] = []
        restarts = self.link.restarts
        while t_k < t_end - 1e-6 and not should_stop():
            self.planner.observe(x_pred, t_k)
            out, rec = self.plan_with_policy(x_pred, u_prev, t_k)
            plan = self._uplink(out, t_k, rec.planner, x_pred, u_prev)
            self.result.solves.append(rec)
            if self.recorder is not None:
                self.recorder.write(SOLVE_TOPIC, rec.as_dict(), t_k)
            if plan is not None:
                plans.append(plan)
                plans = plans[-3:]
                k_end = int(round(cfg.shift_s / plan.dt))
                u_prev = plan.controls[min(k_end, plan.n_intervals) - 1].copy()
            t_next = t_k + cfg.shift_s
            if not cfg.lockstep:
                self.link.wait_state(after=t_next - cfg.lead_s, timeout_s=cfg.state_timeout_wall)
            st = self.link.state
            assert st is not None
            self._track(st)
            if self.link.restarts != restarts or st.t > t_next - (0.0 if cfg.lockstep else cfg.min_lead_s) + 1e-6:
                # the vehicle restarted, its clock jumped, or it is already past the due time
                restarts = self.link.restarts
                self.link.event("resync", f"re-synchronising the plan schedule at vehicle time {st.t:.0f}", "warning", t=st.t)
                grid = cfg.dt_node
                t_next = st.t + (0.0 if cfg.lockstep else cfg.lead_s)
                t_next = np.ceil(t_next / grid - 1e-9) * grid if not cfg.lockstep else t_next
                plans = [] if self.link.restarts else plans
                x_pred = self.predictor.predict(np.array(st.flight_state), st.t, t_next, plans)
                self._prev = None
            else:
                x_pred = self.predictor.predict(np.array(st.flight_state), st.t, t_next, plans)
            if self.progress is not None:
                self.progress(st, rec)
            t_k = t_next
        # let the vehicle fly the last plan to the end of the run
        try:
            st = self.link.wait_state(after=t_end, timeout_s=cfg.state_timeout_wall)
        except LinkTimeout:
            st = self.link.state
        if st is not None:
            self._track(st)
        self.result.final_state = st
        self.result.interrupted = should_stop()
        return self.result

    def _track(self, st: VehicleState) -> None:
        self.result.max_radius = max(self.result.max_radius, float(np.hypot(st.x, st.y)))

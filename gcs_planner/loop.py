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

Energy forecast: every ``forecast_period_s`` of vehicle time the loop starts a forecast of its
own planner through the coming night from the measured state
(:class:`gcs_planner.forecast.in_loop.LoopForecaster`), records each answer on
``/planner/forecast`` at the state's time, hands it to ``on_forecast`` (the progress line),
uplinks it to the vehicle (:meth:`gcs_planner.link.VehicleLink.send_forecast`: the vehicle shows
it to stock ground stations, docs/gcs_compat.md) and raises a warning event when ``survives``
turns false.
"""

from __future__ import annotations

import contextlib
import logging
import math
import threading
import time
from dataclasses import dataclass, field
from typing import Any, Callable, Iterator

import numpy as np

from gcs_planner.forecast.in_loop import LoopForecaster
from gcs_planner.forecast.model import planner_of_run
from gcs_planner.link import LinkTimeout, PendingUplink, PlanUplinkError
from gcs_planner.log.topics import (
    FORECAST_TOPIC,
    PLAN_TOPIC,
    SOLVE_TOPIC,
    ForecastRecord,
    PlanRecord,
    SolveRecord,
    VehicleState,
)
from gcs_planner.log.writer import RecorderError, RecorderStoppedError
from gcs_planner.nmpc.solver import NmpcError
from gcs_planner.planners import BaselinePlanner, Planner, PlannerOutput
from gcs_planner.run_settings import LoopConfig
from gcs_planner.seams import PlannerLink, RecordSink
from gcs_planner.testing.faults import NO_FAULTS, FaultInjection
from gcs_planner.wind_estimate import measured_wind
from sitl_aircraft.integrator import DEFAULT_RATES, ClosedLoop, RateLimits
from sitl_aircraft.layout import AUGMENTED, CONTROL, REFERENCE, STATE
from sitl_aircraft.mission import Station
from sitl_aircraft.params import AircraftParams
from sitl_aircraft.plan import PLAN_ID_MODULUS, next_plan_id, plan_id_newer
from sitl_aircraft.sun import SunTable
from sitl_aircraft.trajectory import Trajectory

__all__ = ["LoopConfig", "LoopResult", "PlannerLoop", "StatePredictor"]

log = logging.getLogger(__name__)

#: Consecutive waits in which a live vehicle took no plan before the loop gives up (with a summary).
MAX_STALLS = 5
#: During an NMPC solve the link is drained (and its telemetry recorded) at most this often, wall
#: s: while the solver's process works, or between IPOPT iterations for a solver in this process
#: (the NMPC's ``set_iteration_hook``), so a killed run loses at most the recorder's flush period
#: of vehicle time, not the 80 s the vehicle flies during a solve.
DRAIN_PERIOD_S = 0.02
#: Frames handled by one such drain, at most (about 7 ms): a solver in a process of its own
#: (gcs_planner.nmpc.worker) waits for the drain to end before its answer is read.
DRAIN_BATCH = 100
#: A planner call that takes longer than this, wall s (a day-optimal solve, minutes), also gets a
#: thread that reads (and records) the link while it runs (the solver releases Python's lock:
#: CasADi calls do).  Not from the start: a thread contending for Python's lock with the
#: solver's own Python steps makes every solve slower (docs/design.md, "IPOPT settings").
DRAIN_AFTER_S = 1.0
#: The thread waits at most this long, wall s, for each batch of frames.
DRAIN_WAIT_S = 0.005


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
    planner_bugs: int = 0  # planner calls that raised unexpectedly (logged with traceback)
    forecasts: list[dict] = field(default_factory=list)  # the forecasts' answers (ForecastRecord dicts), oldest first
    stalls: int = 0  # waits in which the (live) vehicle did not reach the plan's start: re-planned from its time
    aborted: str | None = None  # why the loop ended early with a live vehicle (it stopped taking plans)
    breaches: int = 0  # station-keeping breaches (station radius, altitude band) the vehicle counted during the run
    battery_empty: float | None = (
        None  # vehicle time (UNIX s) of the first state with an empty battery; then a best-effort glide
    )
    station_lost: float | None = (
        None  # vehicle time (UNIX s) from when the station was not held (PlannerLoop._watch_station)
    )
    station_lost_reason: str | None = None  # why, one line


class StatePredictor:
    """Fly the planner's model with the vehicle's own autopilot (tracking law and command rate
    limits, :class:`sitl_aircraft.integrator.ClosedLoop`) along the plans sent, to predict
    where the vehicle will be at the start of the next plan (1 s RK4 steps)."""

    def __init__(
        self, params: AircraftParams, sun: SunTable, rates: RateLimits | None = None, wind: Any = None
    ) -> None:
        self.sun = sun
        self.wind = wind  # the wind field the planner knows (sitl_aircraft.wind.WindField; None: calm)
        self.loop = ClosedLoop(params, 1.0, rates or DEFAULT_RATES)

    @staticmethod
    def references(plans: list[Trajectory], times: np.ndarray) -> np.ndarray:
        """(9, n) track references at ``times``: later plans take over from their t0 on, as on
        the vehicle."""
        refs = np.empty((len(REFERENCE), times.size))
        refs[:] = plans[0].references(times)
        for p in sorted(plans, key=lambda q: q.t0)[1:]:
            mask = times >= p.t0 - 1e-9
            if mask.any():
                refs[:, mask] = p.references(times[mask])
        return refs

    def predict(self, st: VehicleState, t_target: float, plans: list[Trajectory]) -> np.ndarray:
        """State (7,) at ``t_target`` (UNIX s) from the measured state ``st`` under ``plans``."""
        x = np.array(st.model_state, dtype=float)
        n = int(round(t_target - st.t))
        if n <= 0 or not plans:
            return x
        times = st.t + np.arange(n, dtype=float)
        sun = np.vstack(list(self.sun.sample(times)))
        xa = np.concatenate([x, st.guidance])  # the AUGMENTED layout
        wind = np.zeros((2, n))
        if self.wind is not None and not self.wind.calm:  # at the measured altitude, each step's time
            wind[0], wind[1] = self.wind.at(np.full(n, x[STATE.h]), times + 0.5)
        xs, _ = self.loop.track(xa, self.references(plans, times), sun, wind)
        return xs[AUGMENTED.state, -1]


class PlannerLoop:
    """Plan, uplink and record for one vehicle until vehicle time ``t_end``."""

    def __init__(
        self,
        link: PlannerLink,
        planner: Planner,
        params: AircraftParams,
        sun: SunTable,
        *,
        recorder: RecordSink | None = None,
        config: LoopConfig = LoopConfig(),
        station: Station | None = None,
        faults: FaultInjection = NO_FAULTS,
        progress: Callable[[VehicleState | None, SolveRecord | None], None] | None = None,
        on_forecast: Callable[[dict], None] | None = None,
        wind: Any = None,
    ) -> None:
        """``wind``: the wind field the ground station knows (a :class:`sitl_aircraft.wind.WindField`;
        default the planner's own, None: calm), flown by the forecasts and watched for a station
        that cannot be held (:meth:`_watch_station`)."""
        self.link, self.planner, self.params, self.sun = link, planner, params, sun
        self.wind = wind if wind is not None else getattr(planner, "wind", None)
        self.recorder = recorder
        self.cfg = config
        self.faults = faults  # test hook
        self.progress = progress
        self.predictor = StatePredictor(params, sun, wind=planner.wind)
        self.orbit = (
            BaselinePlanner(params, "orbit", sun, grid=config.grid, station=station)
            if planner.name != "orbit"
            else planner
        )
        self.result = LoopResult()
        self._plan_id = 0
        self._prev: PlannerOutput | None = None
        self._n_solves = 0
        self._t_end = math.inf  # end of the run (vehicle time): the last plan is due there
        self.forecaster = LoopForecaster(
            params,
            station or Station.of(params),
            config.forecast_period_s,
            config.reserve_soc,
            planner=planner_of_run(planner.name),
            wind=self.wind,
        )
        self.on_forecast = on_forecast
        self._survives: bool | None = None
        self._fallback_due: float | None = None  # next_due of the last fallback plan uplinked
        self._own_loiter = False  # this ground station commanded LOITER and has not sent GUIDED since
        self._breach_last: int | None = None  # the vehicle's breach counter at the latest state looked at
        self.station = station or Station.of(params)
        self._outside_since: float | None = (
            None  # vehicle time of the first state of the stretch beyond the hard radius
        )
        self._wind_checked: float | None = (
            None  # vehicle time up to which the known wind was looked at (_watch_station)
        )
        self._wait_s = (
            config.state_timeout_wall
        )  # wall seconds a wait for the vehicle may take (run: agreed with LS_GRACE)
        self._drained = -math.inf
        self.drains = 0  # link drains during planner calls (while the solver works or on the thread)
        if planner.set_iteration_hook is not None and link.drains_while_solving:
            planner.set_iteration_hook(self._drain)

    def _drain(self) -> None:
        """Between IPOPT iterations: read (and record) what the link holds, at most every
        :data:`DRAIN_PERIOD_S`."""
        now = time.monotonic()
        if now - self._drained >= DRAIN_PERIOD_S:
            self._drained = now
            self.drains += 1
            self.link.pump(max_frames=DRAIN_BATCH)

    @contextlib.contextmanager
    def _draining(self) -> Iterator[None]:
        """While the block runs (the planner's call) longer than :data:`DRAIN_AFTER_S`, a thread
        pumps the MAVLink link: the main thread is inside the solver then and touches neither
        the link nor the recorder.  The in-memory link is pumped by the loop alone (it flies its
        vehicle when pumped)."""
        if not self.link.drains_while_solving:
            yield
            return
        stop = threading.Event()

        def run() -> None:
            if stop.wait(DRAIN_AFTER_S):
                return
            while not stop.is_set():
                try:
                    if self.link.pump(timeout=DRAIN_WAIT_S):
                        self.drains += 1
                except Exception:  # a bug: say so; the loop goes on and pumps after the solve
                    log.exception("bug in the link thread during a solve (it stops; the loop goes on)")
                    return

        th = threading.Thread(target=run, name="link-during-solve", daemon=True)
        th.start()
        try:
            yield
        finally:
            stop.set()
            th.join()

    # -- the energy forecast ---------------------------------------------------------------------
    def _forecast(self, st: VehicleState | None) -> None:
        """Forecast from ``st`` if one is due; record the answers made."""
        fc = self.forecaster
        if st is not None and fc.due(st.t):
            fc.submit(st.t, np.array(st.model_state, dtype=float))
        for t, summary in fc.poll():
            rec = ForecastRecord.of(t, summary)
            self.result.forecasts.append(rec.as_dict())
            self._write(FORECAST_TOPIC, rec.as_dict(), t)
            if self.on_forecast is not None:
                self.on_forecast(rec.as_dict())
            try:  # the vehicle shows it to stock ground stations
                self.link.send_forecast(rec.as_dict())
            except OSError as exc:  # a link that cannot send now: the next forecast tries again
                log.warning("forecast not uplinked: %s", exc)
            if not rec.survives and self._survives is not False:
                text = (
                    f"FORECAST: the battery does not last through the night (margin {rec.margin_MJ:+.2f} MJ, "
                    f"lowest {rec.E_min_MJ:.2f} MJ at {rec.t_min_utc}, state machine)"
                )
                self.link.event(
                    "forecast", text, "warning", t=t, margin_MJ=rec.margin_MJ
                )  # logged as a warning line too
            elif rec.survives and self._survives is False:
                self.link.event(
                    "forecast",
                    f"FORECAST: the battery lasts through the night again (margin {rec.margin_MJ:+.2f} MJ)",
                    "info",
                    t=t,
                )
            self._survives = rec.survives

    # -- one planning step with the failure policy ----------------------------------------------
    def _call(
        self, fn: Callable[..., PlannerOutput], x0: np.ndarray, u_prev: np.ndarray, t0: float, inject: bool
    ) -> PlannerOutput | None:
        if inject:
            return PlannerOutput.failed("injected failure")
        try:
            with self._draining():
                return fn(x0, u_prev, t0)
        except NmpcError as exc:  # input the NMPC cannot take (outside the sun table, NaN)
            log.warning("planner %s refused its input: %s", self.planner.name, exc)
            return PlannerOutput.failed(f"error: {exc}")
        except Exception as exc:  # a bug: say so with the traceback, count it, fly the fallback
            self.result.planner_bugs += 1
            log.exception("bug in planner %s at t0=%.0f (flying the failure policy)", self.planner.name, t0)
            return PlannerOutput.failed(f"bug: {type(exc).__name__}: {exc}")

    def plan_with_policy(self, x0: np.ndarray, u_prev: np.ndarray, t0: float) -> tuple[PlannerOutput, SolveRecord]:
        """Run the failure policy; returns the output to fly and its record."""
        idx = self._n_solves
        self._n_solves += 1
        inject = idx in self.faults.fail_solves
        tic = time.perf_counter()
        attempts, policy = 1, "warm"
        if (
            self.result.battery_empty is not None
        ):  # nothing to optimise without energy: the orbit plan, flown as a glide
            out = self.orbit.plan(x0, u_prev, t0)
            rec = SolveRecord(
                plan_id=self._plan_id_for(t0),
                planner="glide",
                t_start=t0,
                success=False,
                status="battery empty -> glide",
                iterations=int(out.iterations),
                solve_s=float(out.solve_s),
                total_s=time.perf_counter() - tic,
                attempts=1,
                policy="glide",
                objective=float(out.objective),
            )
            return out, rec
        out = self._call(self.planner.plan, x0, u_prev, t0, inject)
        first_status = out.status if out is not None else "none"
        if (out is None or not out.success) and self.planner.plan_cold is not None:
            attempts, policy = 2, "cold-retry"
            out = self._call(self.planner.plan_cold, x0, u_prev, t0, inject)
        if out is None or not out.success:
            prev = self._prev.trajectory if self._prev is not None else None
            if prev is not None and prev.t_end - t0 >= self.cfg.grid.shift_s:
                tail = PlannerOutput(
                    trajectory=prev.tail(t0), success=True, status="previous-tail", objective=self._prev.objective
                )
                attempts, policy, out = attempts + 1, "previous-tail", tail
            else:
                attempts, policy = attempts + 1, "orbit"
                out = self.orbit.plan(x0, u_prev, t0)
        if policy != "warm":
            self.link.event(
                "solver-failure",
                f"{self.planner.name} at t0={t0:.0f}: {first_status}; flying {policy}",
                "warning",
                t=t0,
                policy=policy,
            )
        rec = SolveRecord(
            plan_id=self._plan_id_for(t0),
            planner=self.planner.name if policy in ("warm", "cold-retry") else policy,
            t_start=t0,
            success=policy == "warm",
            status=first_status if policy == "warm" else f"{first_status} -> {policy}",
            iterations=int(out.iterations),
            solve_s=float(out.solve_s),
            total_s=time.perf_counter() - tic,
            attempts=attempts,
            policy=policy,
            objective=float(out.objective),
            **self._planned_wind(x0, t0),
        )
        if policy in ("warm", "cold-retry"):
            self._prev = out
        return out, rec

    def _planned_wind(self, x0: np.ndarray, t0: float) -> dict[str, float]:
        """The wind the planner flew from ``x0`` at ``t0`` (north, east, m/s; 0 in calm air)."""
        w = self.planner.wind
        if w is None or w.calm:
            return {"wind_north": 0.0, "wind_east": 0.0}
        n, e = w.at(float(x0[STATE.h]), t0)
        return {"wind_north": float(n), "wind_east": float(e)}

    def _plan_id_for(self, t0: float) -> int:
        """The id the next plan starting at ``t0`` gets.  Plan ids grow with the plan start (4 per
        node step), so a new ground-station session continues above the ids an earlier one left
        on the vehicle; a replacement plan for the same start gets the next id.  Modulo 2^32,
        skipping the reserved 0, as the vehicle compares them (:func:`sitl_aircraft.plan.plan_id_newer`)."""
        cand = (int(round(t0 / self.cfg.grid.node_s)) * 4) % PLAN_ID_MODULUS
        if self._plan_id == 0:
            return cand or 1
        return cand if plan_id_newer(cand, self._plan_id) else next_plan_id(self._plan_id)

    def _next_plan_id(self, t0: float) -> int:
        """Take the id of the next plan starting at ``t0`` (:meth:`_plan_id_for`)."""
        self._plan_id = self._plan_id_for(t0)
        return self._plan_id

    def _to_plan(self, out: PlannerOutput, t0: float) -> Trajectory:
        """The planner's trajectory as the plan to uplink: an id, the next plan due after one
        shift (or at the end of the run), the guidance controls clipped into the envelope."""
        self._next_plan_id(t0)
        assert out.trajectory is not None  # the failure policy always ends with a trajectory
        lim = self.params.limits
        ctrl = out.trajectory.controls.copy()
        ctrl[:, CONTROL.T] = np.clip(ctrl[:, CONTROL.T], lim.thrust_min, lim.thrust_max)
        ctrl[:, CONTROL.alpha] = np.clip(ctrl[:, CONTROL.alpha], lim.alpha_min, lim.alpha_max)
        ctrl[:, CONTROL.bank] = np.clip(ctrl[:, CONTROL.bank], -lim.bank_max, lim.bank_max)
        return out.trajectory.replace(
            plan_id=self._plan_id, next_due=min(t0 + self.cfg.grid.shift_s, self._t_end), controls=ctrl
        )

    def _record_plan(self, plan: Trajectory, out: PlannerOutput, name: str) -> None:
        """Record the plan as the vehicle received it (the wire's float32 guidance), with the
        planner's battery prediction."""
        if self.recorder is None:
            return
        rec = PlanRecord.of(plan.on_wire(), planner=name, wall_solve_s=float(out.solve_s))
        self._write(PLAN_TOPIC, rec.as_dict(), plan.t0)

    def _write(self, topic: str, payload: dict, t: float) -> None:
        """Record ``payload`` on ``topic`` at vehicle time ``t`` (s); a failed write is logged,
        never raised: after a failed write to the file (disk full) the recorder writes nothing
        more, says so in ``Recorder.failure``, and the rehearsal ends the run on it."""
        if self.recorder is None:
            return
        try:
            self.recorder.write(topic, payload, t)
        except RecorderStoppedError:
            pass  # said once, when the write failed
        except RecorderError as exc:
            log.warning("recording %s failed: %s", topic, exc)

    def _fresh_start(self, t0: float) -> float:
        """A start for a replacement of the plan that was to start at ``t0`` that is still ahead of
        the vehicle: ``t0`` itself, or the vehicle's newest time (lockstep: it holds there), or
        paced the first node-grid time ``min_lead_s`` ahead of it."""
        st = self.link.state
        if st is None:
            return t0
        if self.cfg.lockstep:
            return max(t0, st.t)
        grid = self.cfg.grid.node_s
        return max(t0, math.ceil((st.t + self.cfg.min_lead_s) / grid - 1e-9) * grid)

    def _fallback_uplink(self, t0: float, x0: np.ndarray, u_prev: np.ndarray, why: str) -> Trajectory | None:
        """Replace a refused or lost plan starting at ``t0`` by the orbit plan (synchronously),
        starting no earlier than the vehicle is now (never a start it refuses as START_IN_PAST),
        due at the next slot of the schedule after its start; tried twice, then LOITER."""
        self.result.rejected += 1
        self.link.event("plan-rejected", why, "error", t=t0)
        self._fallback_due = None
        err: Exception | None = None
        for _ in range(2):
            start = self._fresh_start(t0)
            if start >= self._t_end - 1e-6:
                return None  # the run is over
            x = x0
            if start > t0 + 1e-6 and self.link.state is not None:  # the vehicle moved on: from its newest state
                x = np.array(self.link.state.model_state, dtype=float)
            out = self.orbit.plan(x, u_prev, start)
            shift = self.cfg.grid.shift_s
            due = min(t0 + shift * max(1, math.ceil((start - t0) / shift + 1e-9)), self._t_end)
            if due <= start + 1e-6:
                due = min(start + shift, self._t_end)
            plan = self._to_plan(out, start).replace(next_due=due)
            try:
                self.link.send_plan(plan)
            except (PlanUplinkError, LinkTimeout) as exc:
                err = exc
                continue
            self._record_plan(plan, out, "orbit")
            self.result.plans += 1
            self._fallback_due = due
            self._plan_through()
            return plan
        self.link.event("plan-rejected", f"orbit fallback refused too ({err}); commanding LOITER", "error", t=t0)
        self.link.set_mode("LOITER")
        self._own_loiter = (
            True  # this ground station's LOITER, not the operator's: undone by the next plan it gets through
        )
        return None

    def _plan_through(self) -> None:
        """A plan is on its way or got through: after this ground station's own LOITER (:meth:`_fallback_uplink`)
        command GUIDED again, so the vehicle flies the plans it accepts (a LOITER commanded by
        anyone else is left alone: the vehicle keeps it, docs/design.md "Failsafes")."""
        if self._own_loiter:
            self._own_loiter = False
            self.link.set_mode("GUIDED")
            st = self.link.state
            self.link.event(
                "mode",
                "a plan got through after this ground station's LOITER: commanding GUIDED",
                "warning",
                t=st.t if st is not None else None,
            )

    # -- the loop --------------------------------------------------------------------------------
    def _confirm(self, pending: tuple, plans: list[Trajectory], quiet: bool = False) -> bool:
        """Wait for the acknowledgement of the plan in flight; on refusal or loss put the orbit
        plan in its place (in ``plans`` too).  True if the plan was accepted."""
        up, out, name, x0, u0 = pending
        try:
            self.link.finish_plan(up)
        except (PlanUplinkError, LinkTimeout) as exc:
            if quiet:
                return False
            if up.plan in plans:
                plans.remove(up.plan)
            fb = self._fallback_uplink(up.plan.t0, x0, u0, str(exc))
            if fb is not None:
                plans.append(fb)
                plans.sort(key=lambda p: p.t0)
            return False
        self._record_plan(up.plan, out, name)
        self.result.plans += 1
        self._plan_through()
        return True

    def _latest(self) -> VehicleState:
        """The newest vehicle state after reading what the link holds."""
        self.link.pump()
        st = self.link.state
        if st is None:
            raise LinkTimeout("no vehicle state yet")
        return st

    def _wait_end(self, t_end: float, t_last: float) -> VehicleState:
        """The vehicle's state at the end of the run: the first at ``t_end`` or later, or a
        lockstep hold on the last plan (started at ``t_last``), which ends on the vehicle's step
        at or before ``t_end`` when ``t_end`` falls between two of its steps."""
        last_id = self._plan_id

        def ended() -> bool:
            st = self.link.state
            if st is None:
                return False
            return st.t >= t_end - 1e-6 or (st.holding and st.plan_id == last_id and st.t >= t_last - 1e-6)

        self.link.wait_for(ended, self.cfg.state_timeout_wall, f"vehicle state at t >= {t_end:.1f}")
        return self._latest()

    def _wait_vehicle(self, t: float, epoch: int) -> bool:
        """Wait until the vehicle's clock reaches ``t`` (or it restarted, or its clock jumped):
        True.  False when it did not within the agreed wait but is not gone: a plan did not reach
        it, or it was silent for a while (a process paused, a link outage), so re-plan from its
        time (the waits count towards a wedge, :data:`MAX_STALLS`).  LinkTimeout when the vehicle
        is gone: nothing heard from it for ``vehicle_lost_wall`` (its last heartbeat, else the
        start of this wait)."""
        link = self.link
        tic = time.monotonic()
        try:
            link.wait_for(
                lambda: link.discontinuities != epoch or (link.state is not None and link.state.t >= t - 1e-6),
                self._wait_s,
                f"vehicle time {t:.0f}",
            )
            return True
        except LinkTimeout:
            heard = link.heartbeat_wall if link.heartbeat_wall is not None else tic
            if link.state is None or time.monotonic() - heard > self.cfg.vehicle_lost_wall:
                raise
            return False

    def _watch_battery(self, st: VehicleState | None) -> None:
        """The first state with an empty battery (the vehicle's flag): say so on /events; from then
        on every plan is the best-effort glide (:meth:`plan_with_policy`)."""
        if st is None or not st.battery_empty or self.result.battery_empty is not None:
            return
        self.result.battery_empty = st.t
        self.link.event(
            "battery-empty",
            f"the battery is empty at h {st.h:.0f} m: flying a best-effort glide (the orbit plan, "
            "the vehicle's altitude band relaxed to the ground) to the end of the run",
            "error",
            t=st.t,
            h=st.h,
        )

    def _watch_breaches(self, st: VehicleState | None) -> None:
        """Count the station-keeping breaches the vehicle reports (its HALE_STATE counters, from the
        run's first state on; a restart's counters from zero) and say so on /events when they rise."""
        if st is None:
            return
        if self._breach_last is None:  # the run's first state: breaches before it are not this run's
            self._breach_last = st.breaches
            return
        if st.breaches < self._breach_last:  # a restarted vehicle counts from zero again
            self._breach_last = 0
        new = st.breaches - self._breach_last
        if new > 0:
            self._breach_last = st.breaches
            self.result.breaches += new
            r = math.hypot(st.x, st.y)
            self.link.event(
                "breach",
                f"the vehicle left its station radius or altitude band {new} more time(s), "
                f"{self.result.breaches} in this run (now h {st.h:.0f} m, {r:.0f} m from the centre)",
                "error",
                t=st.t,
                breaches=self.result.breaches,
                h=st.h,
                r=r,
            )

    def _watch_station(self, st: VehicleState | None) -> bool:
        """Whether the station can still be held; False ends the run.  With a wind the ground
        station knows, the station is lost once the wind at every allowed altitude is more than
        the aircraft can hold within the hard radius (:mod:`sitl_aircraft.station_hold`); the
        wind is looked at every second over the coming horizon, past the run's end too (a plan
        into a wind that carries it off the station would be refused by the vehicle), and the run ends as soon as such a
        second is found, saying from when on /events and in ``aborted``, instead of drifting
        away.  A vehicle beyond the hard radius is watched too (:meth:`_station_at_end`)."""
        if st is None:
            return True
        if math.hypot(st.x, st.y) > self.station.radius_hard:
            self._outside_since = st.t if self._outside_since is None else self._outside_since
        else:
            self._outside_since = None
        wind = self.wind
        if wind is None or wind.calm or self.result.station_lost is not None:
            return self.result.station_lost is None
        from sitl_aircraft.station_hold import hold_envelope

        env = hold_envelope(self.params)
        t_to = st.t + self.cfg.grid.horizon_s  # past the run's end too: the last plans fly the whole horizon
        t_from = st.t if self._wind_checked is None else max(st.t, min(self._wind_checked, t_to))
        ts = np.arange(t_from, t_to + 0.5, 1.0)
        north, east = wind.at(env.h[None, :], ts[:, None])
        speed = np.hypot(north, east)
        lost = env.excess(speed, self.station.radius_hard) > 0.0
        self._wind_checked = float(ts[-1]) if ts.size else t_to
        if not lost.any():
            return True
        k = int(np.argmax(lost))
        self.result.station_lost = float(ts[k])
        self.result.station_lost_reason = env.describe_excess(speed[k], self.station.radius_hard)
        when = time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime(round(float(ts[k]))))
        self.result.aborted = f"station lost from {when} (the known wind): {self.result.station_lost_reason}"
        self.link.event(
            "station", self.result.aborted, "error", t=st.t, h=st.h, r=math.hypot(st.x, st.y), t_lost=float(ts[k])
        )
        return False

    def _station_at_end(self, st: VehicleState | None) -> None:
        """A run that ends with the vehicle beyond the hard radius lost its station from the
        first state of that stretch (as the loop saw its states)."""
        if st is None or self.result.station_lost is not None:
            return
        r = math.hypot(st.x, st.y)
        if r > self.station.radius_hard:
            self.result.station_lost = self._outside_since if self._outside_since is not None else st.t
            self.result.station_lost_reason = (
                f"the vehicle ended the run {r:.0f} m from the centre, beyond the hard radius "
                f"{self.station.radius_hard:.0f} m"
            )

    def _agree_grace(self) -> None:
        """Lockstep: wait for the vehicle at most half its LS_GRACE (read from its parameters),
        so a re-plan reaches it before its own grace runs out into LOITER; at most
        ``state_timeout_wall``.  Paced: ``state_timeout_wall``."""
        grace = self.link.params.get("LS_GRACE")
        self._wait_s = self.cfg.state_timeout_wall
        if self.cfg.lockstep and grace is not None and math.isfinite(grace) and grace > 0:
            self._wait_s = max(0.05, min(self.cfg.state_timeout_wall, 0.5 * float(grace)))
            self.link.event(
                "link",
                f"lockstep: waiting at most {self._wait_s:.1f} s wall for the vehicle (half its LS_GRACE "
                f"{grace:.1f} s)",
                "info",
                wait_s=self._wait_s,
                ls_grace=float(grace),
            )

    def _loiter_plan(self, st: VehicleState) -> list[Trajectory]:
        """What a paced vehicle flies until the first plan starts (its orbit, as the orbit
        baseline plans it from the measured state), so that plan starts where the vehicle will
        be; in lockstep the first plan starts now and nothing is flown before it."""
        if self.cfg.lockstep:
            return []
        out = self.orbit.plan(np.array(st.model_state, dtype=float), np.array(st.guidance, dtype=float), st.t)
        return [out.trajectory] if out.success and out.trajectory is not None else []

    def _predict(self, st: VehicleState, t_target: float, plans: list[Trajectory]) -> np.ndarray:
        """The state at ``t_target`` the next plan starts from, predicted from ``st``; first the
        wind the planner and the prediction fly is brought up to ``st``'s time
        (:meth:`_measure_wind`)."""
        self._measure_wind(st)
        return self.predictor.predict(st, t_target, plans)

    def _measure_wind(self, st: VehicleState) -> None:
        """With ``wind_from_telemetry``: the planner's wind from the mean of the vehicle's wind
        reports over the ``wind_window_s`` up to ``st`` (gcs_planner.wind_estimate): the known
        field corrected where the aircraft is, or the measured wind where none is known.  No
        reports: the known field (or calm) as it is."""
        if not self.cfg.wind_from_telemetry:
            return
        mean = self.link.wind_reports.mean(st.t, self.cfg.wind_window_s)
        if mean is None:
            return
        self.planner.wind = self.predictor.wind = measured_wind(self.wind, mean)

    def _first_start(self, st: VehicleState) -> float:
        """Start of the first plan: now in lockstep (the vehicle holds for it), else the first
        node-grid time at least ``lead_s`` ahead."""
        if self.cfg.lockstep:
            return st.t
        grid = self.cfg.grid.node_s
        return math.ceil((st.t + self.cfg.lead_s) / grid - 1e-9) * grid

    def run(self, t_end: float, should_stop: Callable[[], bool] = lambda: False) -> LoopResult:
        """Plan until the vehicle reaches ``t_end`` (UNIX s of vehicle time).  The last plan is due
        at ``t_end``, so a lockstep vehicle ends the run holding there."""
        cfg = self.cfg
        self._t_end = t_end
        self._agree_grace()
        st = self.link.wait_state(timeout_s=cfg.state_timeout_wall)
        self.result.first_state = st
        self._watch_breaches(st)
        self._watch_battery(st)
        self._watch_station(st)
        plans: list[Trajectory] = []
        t_k = self._first_start(st)
        x_pred = self._predict(st, t_k, plans or self._loiter_plan(st))
        u_prev = np.array(st.guidance)
        epoch = self.link.discontinuities
        pending: tuple[PendingUplink, PlannerOutput, str, np.ndarray, np.ndarray] | None = None
        stalls = 0
        stuck_t = -math.inf  # the vehicle time of the last stall
        t_k_last = t_k  # start of the last plan uplinked
        while t_k < t_end - 1e-6 and not should_stop() and self.result.station_lost is None:
            t_k_last = t_k
            self.planner.observe(x_pred, t_k)
            out, rec = self.plan_with_policy(x_pred, u_prev, t_k)
            if pending is not None and not self._confirm(pending, plans):
                # the previous plan did not get through: its orbit replacement is flying now (due
                # at t_k or, when the vehicle had moved on, a later slot); without one, start
                # from where the vehicle is: nothing accepted is left to fly it to t_k (a
                # lockstep vehicle holds where it is, a paced one flies its orbit).  Its output is
                # not flying, nor the one just solved after it: neither is a previous plan's tail
                # to fall back on (the vehicle, flying the orbit, would chase a plan it never had)
                self._prev = None
                st = self._latest()
                if self._fallback_due is not None and self._fallback_due > t_k + 1e-6:
                    t_k = self._fallback_due
                elif self._fallback_due is None and (
                    not plans or st.t > t_k - (0.0 if cfg.lockstep else cfg.min_lead_s) - 1e-6
                ):
                    t_k = self._first_start(st)
                if t_k >= t_end - 1e-6:
                    pending = None
                    break
                x_pred = self._predict(st, t_k, plans or self._loiter_plan(st))
                out, rec = self.plan_with_policy(x_pred, u_prev, t_k)
            plan = self._to_plan(out, t_k)
            pending = (self.link.start_plan(plan), out, rec.planner, x_pred, u_prev)
            # after its own LOITER: GUIDED right behind the plan, so the vehicle flies it to t_k and on
            self._plan_through()
            self.result.solves.append(rec)
            self._write(SOLVE_TOPIC, rec.as_dict(), t_k)
            plans = (plans + [plan])[-3:]  # assumed accepted; confirmed before the next uplink
            # the next plan's first move is limited against what this plan would fly next (the
            # control from the hand-over on, which is also the warm start's first control)
            u_prev = plan.controls[
                min(int(round(cfg.grid.shift_s / plan.dt)), plan.n_intervals - 1), CONTROL.guidance
            ].copy()
            t_next = t_k + cfg.grid.shift_s
            # lockstep: the vehicle runs ahead to the next plan's due time; let it start this
            # plan before planning the next, so the loop is never more than one plan ahead.
            # Otherwise: plan when the vehicle is lead_s before the next plan is due.
            reached = self._wait_vehicle(t_k if cfg.lockstep else t_next - cfg.lead_s, epoch)
            st = latest = self._latest()
            self._watch_breaches(latest)
            self._watch_battery(latest)
            if not self._watch_station(latest):
                break
            late = latest.t > t_next - (0.0 if cfg.lockstep else cfg.min_lead_s) + 1e-6
            if reached:
                if (
                    latest.t > stuck_t + 1e-6
                ):  # its clock moved on: not a wedge (a wait for the time it holds at is no progress)
                    stalls = 0
            else:
                self.result.stalls += 1
                stalls += 1
                stuck_t = latest.t
                if stalls > MAX_STALLS:
                    self.result.aborted = (
                        f"wedged: the vehicle's clock stayed at {latest.t:.0f} (mode {latest.mode}"
                        f"{', holding' if latest.holding else ''}) through {stalls} waits of {self._wait_s:.0f} s "
                        "for a plan's start"
                    )
                    self.link.event("link", self.result.aborted, "error", t=latest.t)
                    break
            if cfg.lockstep:
                # predict from the state at the hold point t_k, the same in every run, not from
                # whichever later state the link happened to read (runs repeat bit for bit)
                held = self.link.state_at(t_k)
                if held is not None:
                    st = held
                else:
                    log.warning("no vehicle state at the hold point %.0f: predicting from t = %.0f", t_k, st.t)
            if self.link.discontinuities != epoch or late or not reached:
                # the vehicle restarted or its clock jumped (plans for the old timeline are
                # void), we fell behind it, or it did not get to the plan's start (a plan lost
                # on the way, whatever its ack said): re-plan from its time
                what = (
                    "vehicle restart or clock jump"
                    if self.link.discontinuities != epoch
                    else "planner late"
                    if reached
                    else f"vehicle held at {latest.t:.0f} short of {t_k:.0f}"
                )
                epoch = self.link.discontinuities
                st = latest
                if not reached:
                    self._confirm(pending, plans, quiet=True)
                    pending, plans = None, []
                elif what != "planner late":
                    self._confirm(pending, plans, quiet=True)
                    pending, plans = None, []
                    st = self.link.wait_state(timeout_s=cfg.state_timeout_wall)
                t_next = self._first_start(st)
                self._prev = None
                self.link.event(
                    "resync", f"{what}: new plan schedule from vehicle time {t_next:.0f}", "warning", t=st.t
                )
            x_pred = self._predict(st, t_next, plans)
            self._forecast(st)
            if self.progress is not None:
                self.progress(st, rec)
            t_k = t_next
        if pending is not None:
            self._confirm(pending, plans)
        # let the vehicle fly the last plan to the end of the run (not when interrupted or aborted)
        try:
            ended = should_stop() or self.result.aborted is not None
            st = self._latest() if ended else self._wait_end(t_end, t_k_last)
        except LinkTimeout as e:
            st = self.link.state
            self.link.event("end", f"the run ends without the vehicle's state at its end: {e}", "warning")
        self.result.final_state = st
        self._watch_breaches(st)
        self._watch_battery(st)
        self._station_at_end(st)
        self._forecast(None)
        self.result.max_radius = self.link.max_radius
        self.result.interrupted = should_stop()
        if self.planner.set_iteration_hook is not None:
            self.planner.set_iteration_hook(None)  # the solver may outlive this loop and its link
        return self.result

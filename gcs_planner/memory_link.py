"""An in-memory link to an in-process lockstep vehicle: the planner loop without MAVLink.

:class:`MemoryLink` offers the members of :class:`gcs_planner.link.VehicleLink` that
:class:`gcs_planner.loop.PlannerLoop` uses (``pump``, ``state``, ``wait_for``,
``wait_state``, ``state_at``, ``start_plan`` / ``finish_plan`` / ``send_plan``, ``set_mode``,
``event`` / ``events``, ``discontinuities``, ``max_radius``) with the same semantics, for a
:class:`MemoryVehicle` that lives in the same process.  So tuning the NMPC in memory
(:mod:`gcs_planner.runs.standalone`) runs the loop, the state prediction, the failure policy
and the plan acceptance that fly.

The vehicle is the SITL's, in lockstep and in vehicle time only (no threads, sockets or wall
clock): the truth model (:class:`sitl_aircraft.integrator.ClosedLoop`, 1 s RK4 with the
command rate limits) flown by the vehicle's autopilot (:class:`sitl_aircraft.autopilot.Autopilot`:
plan schedule, hand-over at each plan's t0, LOITER, breach monitor), each plan checked with
:func:`sitl_aircraft.plan.validate_plan` against the vehicle's parameters (FS_PLAN_AGE,
plan_max_duration).  As on the vehicle, the clock runs up to the hold point ``min(newest
next_due, coverage end - LS_LOOKAHEAD)`` and holds there until the next plan arrives;
"waiting" for a vehicle time just flies there.  A wait that the held vehicle cannot satisfy
raises :class:`~gcs_planner.link.LinkTimeout` at once (the real link would time out after its
wall-clock timeout, which is shorter than the vehicle's lockstep grace).  Not modelled: the
vehicle's ``[disturbances]`` (wind, gusts, sensor noise: calm air, exact telemetry), the
ground-station heartbeat failsafe, restarts and clock jumps (``discontinuities`` stays 0).

Telemetry is one :class:`~gcs_planner.log.topics.VehicleState` per vehicle second, filled as the
vehicle fills HALE_STATE (``sitl_aircraft.vehicle.telemetry``): power flows from the
integrator's aux rows, thrust produced, alpha and bank flown, mode, active plan, breaches and
flags taken after each flown segment, one more state with the hold flag when the clock holds.
With ``wire_rounding`` (default) states and plans are rounded like the wire does: HALE_STATE's
float fields (V, gamma, psi, powers, thrust, alpha, bank) to float32, the plan's node values
to float32, t0 / next_due to the microsecond and dt to the millisecond, so a memory run
equals a MAVLink rehearsal of the same case.  No MAVLink is encoded.

An optional recorder (:class:`gcs_planner.log.writer.Recorder` or :class:`MemoryRecorder`) gets
the states and events on the topics the real link writes them to.
"""

from __future__ import annotations

import collections
import logging
import math
from dataclasses import dataclass
from typing import Any, Callable, Mapping

import numpy as np

from gcs_planner.link import MODE_NUMBERS, LinkTimeout, PlanUplinkError, StateHistory, UplinkReport
from gcs_planner.log.topics import EVENT_TOPIC, STATE_TOPIC, EventRecord, VehicleState
from gcs_planner.wind_estimate import WindReports
from sitl_aircraft.autopilot import MODE_GUIDED, MODE_NAMES, Autopilot
from sitl_aircraft.integrator import DEFAULT_RATES, ClosedLoop, RateLimits
from sitl_aircraft.layout import AUGMENTED, AUX
from sitl_aircraft.mission import Station
from sitl_aircraft.params import AircraftParams
from sitl_aircraft.plan import PlanRejected, PlanResult, validate_plan
from sitl_aircraft.sun import SunTable
from sitl_aircraft.trajectory import Trajectory
from sitl_aircraft.trim import TrimSolver, initial_state
from sitl_aircraft.vehicle import VehicleConfig
from sitl_aircraft.vehicle.physics import augmented_state, battery_change, monitor_segment, trim_aux

__all__ = ["MemoryVehicle", "MemoryLink", "MemoryUplink", "MemoryRecorder"]

log = logging.getLogger(__name__)

_TWO_PI = 2.0 * math.pi
#: Steps flown per segment at most (as the SITL: a decision of the autopilot at least every 600 s).
MAX_SEGMENT = 600


def _f32(v: Any) -> Any:
    """Round like a float32 field on the wire (float64 values of the float32 numbers)."""
    return np.asarray(v, dtype=np.float32).astype(np.float64)


def _p32(v: float) -> float:
    """A parameter value as the vehicle keeps it (float32, as PARAM_VALUE carries it)."""
    return float(np.float32(v))


#: The SITL vehicle's defaults, which the in-process vehicle shares.
_VEHICLE = VehicleConfig()


class MemoryVehicle:
    """The SITL vehicle in lockstep, in process (see the module docstring).

    ``t_start`` UNIX s of vehicle time at the first step, ``hours`` the vehicle time it can fly
    (like ``sitl-aircraft --hours``).  The vehicle's parameters (defaults as the SITL's, the
    station radius as a rehearsal sets it: the station's hard radius) are kept in float32 like
    its MAVLink parameters.  ``x0`` overrides the dawn state (Table 10) of the flight state.
    Outputs (states and STATUSTEXTs) queue in :attr:`outbox` in the order the vehicle would
    send them; :class:`MemoryLink` reads them.
    """

    def __init__(
        self,
        params: AircraftParams,
        t_start: float,
        hours: float = 24.0,
        *,
        dt: float = 1.0,
        rates: RateLimits = DEFAULT_RATES,
        station: Station | None = None,
        orbit_radius: float | None = None,
        alt_band: tuple[float, float] | None = None,
        plan_max_age: float = _VEHICLE.failsafe.plan_max_age,
        plan_timeout: float = _VEHICLE.failsafe.plan_timeout,
        plan_max_duration: float = _VEHICLE.failsafe.plan_max_duration,
        lookahead: float = _VEHICLE.lockstep.lookahead,
        x0: np.ndarray | None = None,
        trim_solver: TrimSolver | None = None,
        loop: ClosedLoop | None = None,
        wire_rounding: bool = True,
    ) -> None:
        p = self.p = params
        lim = p.limits
        self.dt = float(dt)
        self.t_start = float(t_start)
        self.n_steps = int(round(hours * 3600.0 / self.dt))
        self.wire_rounding = wire_rounding
        self.solver = trim_solver or TrimSolver(p)
        self.loop = loop if loop is not None else ClosedLoop(p, self.dt, rates)
        st = station or Station.of(p)
        lo, hi = alt_band or (max(0.0, lim.h_min - 100.0), min(40000.0, lim.h_max + 100.0))
        self.station_radius, self.alt_min, self.alt_max = _p32(st.radius_hard), _p32(lo), _p32(hi)
        self.plan_max_age, self.plan_timeout, self.lookahead = _p32(plan_max_age), _p32(plan_timeout), _p32(lookahead)
        self.plan_max_duration = float(plan_max_duration)
        self.ap = Autopilot(p, self.solver, orbit_radius or lim.station_radius)
        # the sun as the SITL tabulates and samples it (the same window, the same step starts)
        table = SunTable.of_days(p.site, p.solar, self.t_start - 600.0, self.t_start + self.n_steps * self.dt + 600.0)
        self._sun = np.vstack(list(table.sample(self.t_start + self.dt * np.arange(self.n_steps))))
        tr = self.solver.min_power_orbit()
        x = initial_state(p, self.solver) if x0 is None else np.asarray(x0, dtype=float)
        self.xa = augmented_state(x, tr)
        self.aux_last = trim_aux(tr)
        self.k = 0
        self.holding = False
        self.battery_empty = False
        self.outbox: list[tuple] = []  # ("state", VehicleState) | ("text", severity, text)
        self.accepted: list[Trajectory] = []  # every plan accepted, as the vehicle holds it
        self.plans_rejected: dict[str, int] = {}
        self._rec_x: list[np.ndarray] = []
        self._rec_aux: list[np.ndarray] = []
        self._x0 = self.xa.copy()

    # -- state --------------------------------------------------------------------------------
    @property
    def t(self) -> float:
        """Vehicle time now, UNIX s."""
        return self.t_start + self.k * self.dt

    def trajectory(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The truth flown: times (n+1,), augmented states (n+1, 10) from the start
        (:data:`~sitl_aircraft.layout.AUGMENTED`), aux rows (n, 9) of each step
        (:data:`~sitl_aircraft.layout.AUX`: p_solar, p_required, p_battery, p_curtailed, mu,
        commands, thrust)."""
        xs = np.hstack([self._x0[:, None]] + self._rec_x).T
        aux = np.hstack(self._rec_aux).T if self._rec_aux else np.empty((0, len(AUX)))
        return self.t_start + self.dt * np.arange(xs.shape[0]), xs, aux

    def _flags_state(self, kk: np.ndarray, xs: np.ndarray, aux: np.ndarray, holding: bool) -> list[VehicleState]:
        """VehicleStates as HALE_STATE carries them, for steps ``kk`` (columns of ``xs``/``aux``)."""
        ap = self.ap
        t_us = np.rint((self.t_start + kk * self.dt) * 1e6).astype(np.int64)
        boot_ms = np.rint(kk * self.dt * 1000.0).astype(np.int64) & 0xFFFFFFFF
        A = AUGMENTED
        wire32 = {  # the VehicleState fields HALE_STATE carries as float32
            "V": xs[A.V],
            "gamma": xs[A.gamma],
            "psi": np.mod(xs[A.psi], _TWO_PI),
            "p_solar": aux[AUX.p_solar],
            "p_required": aux[AUX.p_required],
            "p_battery": aux[AUX.p_battery],
            "p_curtailed": aux[AUX.p_curtailed],
            "mu": aux[AUX.mu],
            "thrust": aux[AUX.thrust],
            "alpha": xs[A.alpha_cmd],
            "bank": xs[A.bank_cmd],
        }
        wire64 = {"x": xs[A.x], "y": xs[A.y], "h": xs[A.h], "E": xs[A.E]}  # and as float64
        small = np.vstack(list(wire32.values()))
        if self.wire_rounding:
            small = _f32(small)
        names = (*wire32, *wire64)
        values = np.vstack([small, *wire64.values()]).T.tolist()
        mode = MODE_NAMES.get(ap.mode, str(ap.mode))
        breaches = ap.breach.radius_count + ap.breach.altitude_count
        out = []
        for j, (tu, bm) in enumerate(zip(t_us.tolist(), boot_ms.tolist())):
            out.append(
                VehicleState(
                    t=tu * 1e-6,
                    **dict(zip(names, values[j])),
                    mode=mode,
                    plan_id=ap.flying_plan_id,
                    battery_empty=self.battery_empty,
                    holding=holding,
                    breaches=breaches,
                    time_boot=bm * 1e-3,
                )
            )
        return out

    def _texts(self, events: list[tuple[int, str]]) -> None:
        for sev, text in events:
            self.outbox.append(("text", int(sev), text))

    # -- commands -----------------------------------------------------------------------------
    def receive_plan(self, plan: Trajectory) -> tuple[int, str]:
        """A complete plan arrives at vehicle time now: (HALE_PLAN_RESULT, text).  Validated and
        scheduled as on the vehicle (an accepted plan ends the lockstep hold); with an empty
        battery the altitude band is relaxed to the ground (``validate_plan(glide=True)``), so
        the ground station's best-effort glide is accepted below h_min as on the SITL."""
        if self.wire_rounding:
            plan = plan.on_wire()  # as the vehicle reassembles it from HALE_PLAN_CHUNK
        now = self.t
        try:
            validate_plan(
                plan,
                self.p,
                now,
                max_age_s=self.plan_max_age,
                max_duration_s=self.plan_max_duration,
                glide=self.battery_empty,
            )  # an empty battery: the band relaxed to the ground, as on the SITL
        except PlanRejected as rej:
            name = PlanResult.name(rej.reason)
            self.plans_rejected[name] = self.plans_rejected.get(name, 0) + 1
            self._texts([(4, f"Plan {rej.plan_id} {name}: {rej.text}")])
            return rej.reason, rej.text
        self.ap.accept(plan, now)
        self.accepted.append(plan)
        self.holding = False
        return PlanResult.ACCEPTED, ""

    def set_mode(self, mode: int) -> None:
        """Operator mode change (DO_SET_MODE); raises :class:`sitl_aircraft.autopilot.ModeError`."""
        self._texts(self.ap.set_mode(mode, float(self.xa[AUGMENTED.h])))

    # -- flying -------------------------------------------------------------------------------
    def hold_steps(self) -> int:
        """Whole steps from now to the lockstep hold (as the SITL's ``_hold_steps``)."""
        ap, t = self.ap, self.t
        h = t
        if ap.mode == MODE_GUIDED and ap.failsafe is None and ap.covered(t):
            newest = ap.newest_plan
            h = ap.coverage_end(t) - self.lookahead
            if newest is not None:
                h = min(h, newest.next_due)
            h = max(h, t)
        return int(math.floor((h - t) / self.dt + 1e-9))

    def advance(self) -> int:
        """Fly up to the hold point (or the end of the run); returns the steps flown.  On
        reaching the hold, one more state with the hold flag is sent (as the SITL does)."""
        k0 = self.k
        while self.k < self.n_steps:
            self._texts(
                self.ap.update(self.t, float(self.xa[AUGMENTED.h]), gcs_lost=False, plan_timeout=self.plan_timeout)
            )
            n = min(self.hold_steps(), self.n_steps - self.k, MAX_SEGMENT)
            if n <= 0:
                if not self.holding:
                    self.holding = True
                    kk = np.array([float(self.k)])
                    self.outbox.append(
                        ("state", self._flags_state(kk, self.xa[:, None], self.aux_last[:, None], True)[0])
                    )
                break
            self.holding = False
            self._fly(n)
        return self.k - k0

    @property
    def held(self) -> bool:
        """True when the clock cannot move without a new plan (or the run is over)."""
        return self.k >= self.n_steps or self.hold_steps() <= 0

    def _fly(self, n_max: int) -> None:
        ap = self.ap
        seg = ap.segment(self.t, n_max, self.dt, self.plan_timeout)
        n, k = seg.n, self.k
        sun = self._sun[:, k : k + n]
        wind = np.zeros((2, n))
        if seg.kind == "track":
            xs, aux = self.loop.track(self.xa, seg.refs, sun, wind)
        else:
            xs, aux = self.loop.orbit(self.xa, seg.ref, sun, wind)
        self._rec_x.append(xs)
        self._rec_aux.append(aux)
        self.xa = xs[:, -1].copy()
        self.aux_last = aux[:, -1].copy()
        self.battery_empty, text = battery_change(xs, self.battery_empty)
        if text is not None:
            self._texts([text])
        self.k = k + n
        self._texts(monitor_segment(ap, xs, self.station_radius, self.alt_min, self.alt_max))
        kk = k + 1.0 + np.arange(n)
        for st in self._flags_state(kk, xs, aux, False):
            self.outbox.append(("state", st))


@dataclass
class MemoryUplink:
    """A plan handed to the in-process vehicle: the plan sent, the vehicle's answer."""

    plan: Trajectory
    result: int
    text: str


class MemoryRecorder:
    """A recorder that keeps the messages of ``topics`` (all if None) in memory:
    ``messages[topic]`` is a list of ``(t_vehicle_s, payload)``."""

    def __init__(self, topics: tuple[str, ...] | None = None) -> None:
        self.topics = None if topics is None else frozenset(topics)
        self.messages: dict[str, list[tuple[float, dict[str, Any]]]] = collections.defaultdict(list)

    def write(self, topic: str, payload: Mapping[str, Any], t_vehicle_s: float, t_wall_ns: int | None = None) -> None:
        if self.topics is None or topic in self.topics:
            self.messages[topic].append((float(t_vehicle_s), dict(payload)))

    def payloads(self, topic: str) -> list[dict[str, Any]]:
        return [p for _, p in self.messages.get(topic, [])]


class MemoryLink:
    """The ground station's link to a :class:`MemoryVehicle` (see the module docstring).

    Lockstep only: the loop must run with ``LoopConfig(lockstep=True)``."""

    def __init__(self, vehicle: MemoryVehicle, *, recorder: Any = None) -> None:
        self.vehicle = vehicle
        self.recorder = recorder
        self.state: VehicleState | None = None
        self._history = StateHistory()
        self._events: collections.deque[EventRecord] = collections.deque(maxlen=1000)
        self._statustext: collections.deque[str] = collections.deque(maxlen=200)
        self._mode: str | None = None
        self._vehicle_time: float | None = None
        self.heartbeat_wall: float | None = None  # no heartbeats in memory
        self.params: dict[str, float] = {}  # nor parameters: the loop keeps its own state timeout
        self.drains_while_solving = False  # the vehicle flies only when pumped
        self.wind_reports = WindReports()  # none: the in-memory vehicle flies calm air

    # -- what the vehicle sent ------------------------------------------------------------------
    @property
    def n_states(self) -> int:
        """States received."""
        return self._history.n_states

    @property
    def max_radius(self) -> float:
        """Largest distance from the station centre seen, m."""
        return self._history.max_radius

    @property
    def flight_stats(self) -> dict[str, float | int]:
        """As :attr:`gcs_planner.link.VehicleLink.flight_stats`."""
        h = self._history
        return {"plans_flown": h.plans_flown, "failsafe_s": h.failsafe_s, "failsafe_share": h.failsafe_share}

    @property
    def discontinuities(self) -> int:
        """Vehicle restarts and clock jumps seen: never, in memory."""
        return 0

    restarts = discontinuities

    def _handle_outbox(self) -> int:
        box, self.vehicle.outbox = self.vehicle.outbox, []
        for item in box:
            if item[0] == "state":
                st: VehicleState = item[1]
                self.state = st
                self._history.add(int(round(st.t * 1e6)), st)
                self._vehicle_time = st.t
                if self.recorder is not None:
                    self.recorder.write(STATE_TOPIC, st.as_dict(), st.t)
                if self._mode is not None and st.mode != self._mode:
                    self.event("mode", f"mode {self._mode} -> {st.mode}", "warning" if st.mode != "GUIDED" else "info")
                self._mode = st.mode
            else:
                _, sev, text = item
                self._statustext.append(text)
                self.event(
                    "statustext",
                    text,
                    "error" if sev <= 3 else "warning" if sev <= 4 else "info",
                    mav_severity=int(sev),
                )
        return len(box)

    def pump(self, timeout: float = 0.0, max_frames: int = 5000) -> int:
        """Let the vehicle fly to its hold point and read what it sent; returns the number of
        messages read (``timeout`` and ``max_frames`` are ignored: nothing is waited for, all
        is read)."""
        self.vehicle.advance()
        return self._handle_outbox()

    def wait_for(self, predicate: Callable[[], bool], timeout_s: float, what: str) -> None:
        """Fly until ``predicate()`` holds; :class:`LinkTimeout` if the vehicle holds (lockstep,
        waiting for a plan) or its run ended before it does."""
        self.pump()
        if predicate():
            return
        v = self.vehicle
        why = "its run ended" if v.k >= v.n_steps else "it holds waiting for a plan (lockstep)"
        raise LinkTimeout(f"waiting for {what}: the in-memory vehicle is at {v.t:.0f} and {why}")

    def wait_heartbeat(self, timeout_s: float = 30.0) -> None:
        """The vehicle is always there."""

    def wait_state(self, after: float | None = None, timeout_s: float = 30.0) -> VehicleState:
        """The first state with vehicle time >= ``after`` (the newest, if None)."""
        self.wait_for(
            lambda: self.state is not None and (after is None or self.state.t >= after - 1e-6),
            timeout_s,
            "vehicle state" + (f" at t >= {after:.1f}" if after is not None else ""),
        )
        assert self.state is not None
        return self.state

    def state_at(self, t: float) -> VehicleState | None:
        """The state sent for vehicle time ``t`` among the last few hundred, or None."""
        return self._history.at(t)

    def statustexts(self) -> list[str]:
        return list(self._statustext)

    # -- events ---------------------------------------------------------------------------------
    def event(self, kind: str, text: str, severity: str = "info", t: float | None = None, **data: Any) -> EventRecord:
        """Record an event (and keep it for :meth:`events`)."""
        ev = EventRecord(kind=kind, text=text, severity=severity, data=data)
        self._events.append(ev)
        tv = t if t is not None else self._vehicle_time
        if tv is not None and self.recorder is not None:
            self.recorder.write(EVENT_TOPIC, ev.as_dict(), tv)
        log.log(logging.WARNING if severity != "info" else logging.INFO, "%s: %s", kind, text)
        return ev

    def events(self) -> list[EventRecord]:
        """Events since the link opened (most recent last, at most 1000)."""
        return list(self._events)

    # -- commands and plans ---------------------------------------------------------------------
    def set_mode(self, name: str) -> None:
        """Command a mode by name (GUIDED, LOITER)."""
        self.vehicle.set_mode(MODE_NUMBERS[name])
        self._handle_outbox()

    def start_plan(self, plan: Trajectory) -> MemoryUplink:
        """Hand ``plan`` to the vehicle at its time now; :meth:`finish_plan` reports the answer."""
        result, text = self.vehicle.receive_plan(plan)
        return MemoryUplink(plan, result, text)

    def finish_plan(self, up: MemoryUplink, **_: Any) -> UplinkReport:
        """The vehicle's answer: an :class:`UplinkReport` if it accepted the plan, else
        :class:`PlanUplinkError` (reason code and text, as from HALE_PLAN_ACK / STATUSTEXT)."""
        self._handle_outbox()
        if up.result != PlanResult.ACCEPTED:
            raise PlanUplinkError(up.plan.plan_id, up.result, up.text)
        return UplinkReport(up.plan.plan_id, 0, 0, 1, 0.0)

    def send_plan(self, plan: Trajectory, **kw: Any) -> UplinkReport:
        return self.finish_plan(self.start_plan(plan), **kw)

    def send_forecast(self, summary: dict[str, Any]) -> bool:
        """The in-process vehicle shows no forecast: False."""
        return False

    # -- lifetime -------------------------------------------------------------------------------
    def close(self) -> None:
        """Nothing to close."""

    def __enter__(self) -> "MemoryLink":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

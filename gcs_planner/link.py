"""The ground station's side of the MAVLink link: telemetry in SI, plan uplink, heartbeats.

One :class:`VehicleLink` per vehicle.  :meth:`VehicleLink.pump` reads what the UDP socket
holds, records every frame in both directions, decodes telemetry into
:class:`~gcs_planner.log.topics.VehicleState` (SI; scaled integers and sentinels are converted
here, at the boundary).  Every wait of the link pumps, and the planner pumps between solves;
the socket's receive buffer (1 MB asked; the kernel caps it at net.core.rmem_max, and a
warning says so when it is small) holds what arrives during a solve.

Why no receiver thread: CasADi hands the GIL back and forth hundreds of times per IPOPT solve,
and each hand-over waits for a busy Python thread's switch interval, so a thread decoding
telemetry made every solve 40 % slower (10x with a thread that never sleeps).  Only the
heartbeat has a thread of its own: it sleeps between heartbeats and costs the solver nothing.
:meth:`VehicleLink.send_plan` uplinks the chunks, waits for HALE_PLAN_ACK and resends lost
chunks.  The methods are safe to call from several threads (one pumps at a time).

The dialect is set in exactly one place: :mod:`sitl_aircraft.dialect` (generated module
``hale``, MAVLink 2), used through :class:`sitl_aircraft.link.Link`; no pymavlink globals or
environment variables.
"""

from __future__ import annotations

import collections
import logging
import math
import threading
import time
from dataclasses import dataclass
from typing import Any, Callable

from gcs_planner.errors import RunError
from gcs_planner.log.topics import EVENT_TOPIC, PARAMS_TOPIC, STATE_TOPIC, EventRecord, VehicleState
from gcs_planner.log.writer import Recorder, RecorderError, RecorderStoppedError
from gcs_planner.wind_estimate import WindReports
from sitl_aircraft.dialect import hale
from sitl_aircraft.link import Link
from sitl_aircraft.plan import PlanResult, encode_plan
from sitl_aircraft.trajectory import Trajectory

__all__ = [
    "VehicleLink",
    "LinkTimeout",
    "PlanUplinkError",
    "MODE_NAMES",
    "MODE_NUMBERS",
    "UplinkReport",
    "PendingUplink",
    "StateHistory",
    "BadTelemetry",
    "StateJump",
    "StateEnvelope",
]

log = logging.getLogger(__name__)

#: ArduPlane custom modes the SITL implements (HEARTBEAT.custom_mode).
MODE_NAMES = {0: "MANUAL", 11: "RTL", 12: "LOITER", 15: "GUIDED", 16: "INITIALISING"}
MODE_NUMBERS = {v: k for k, v in MODE_NAMES.items()}
GCS_SYSID = 255
#: Messages the ground station decodes; the rest of the vehicle's stream is recorded as it came.
DECODED_IDS = frozenset(
    {
        hale.MAVLINK_MSG_ID_HEARTBEAT,
        hale.MAVLINK_MSG_ID_HALE_STATE,
        hale.MAVLINK_MSG_ID_HALE_PLAN_ACK,
        hale.MAVLINK_MSG_ID_STATUSTEXT,
        hale.MAVLINK_MSG_ID_PARAM_VALUE,
        hale.MAVLINK_MSG_ID_COMMAND_ACK,
        hale.MAVLINK_MSG_ID_GLOBAL_POSITION_INT,
        hale.MAVLINK_MSG_ID_WIND_COV,
    }
)
#: Frames kept before the first vehicle time is known (their log time); beyond, not recorded.
MAX_PENDING_FRAMES = 10000
GCS_COMPID = hale.MAV_COMP_ID_MISSIONPLANNER


class LinkTimeout(RunError, TimeoutError):
    """The vehicle did not answer in time (no heartbeat, state or acknowledgement)."""


class PlanUplinkError(RunError, RuntimeError):
    """The vehicle refused a plan (reason code and text from HALE_PLAN_ACK / STATUSTEXT)."""

    def __init__(self, plan_id: int, reason: int, text: str) -> None:
        super().__init__(f"plan {plan_id} refused: {PlanResult.name(reason)} {text}".rstrip())
        self.plan_id = plan_id
        self.reason = reason


@dataclass(frozen=True)
class UplinkReport:
    """How a plan uplink went: chunks sent in all, chunks resent, rounds, wall seconds."""

    plan_id: int
    chunks: int
    resent: int
    rounds: int
    wall_s: float


@dataclass
class PendingUplink:
    """A plan whose chunks are on the way: the plan, its encoded chunks, counters."""

    plan: Trajectory
    chunks: list
    wall0: float
    sent: int = 0
    resent: int = 0


#: States kept for :meth:`VehicleLink.state_at` (at 1 Hz: the last 8 minutes of vehicle time).
STATE_HISTORY = 512


class StateHistory:
    """The telemetry states a link has received: the last :data:`STATE_HISTORY`
    by vehicle time (whole microseconds), how many arrived and the largest distance from the
    station centre seen (m); the vehicle time spanned (``span_s``: the sum of the steps forward
    between consecutive states, each under an hour), the part of it flown in LOITER (``failsafe_s``:
    the failsafe, or LOITER commanded when no plan got through) and the plans the vehicle
    reported flying (``plans_flown``: distinct non-zero active plan ids)."""

    def __init__(self) -> None:
        self._by_us: collections.OrderedDict[int, VehicleState] = collections.OrderedDict()
        self.n_states = 0
        self.max_radius = 0.0
        self.span_s = 0.0
        self.failsafe_s = 0.0
        self._flown: set[int] = set()
        self._last: VehicleState | None = None

    @property
    def plans_flown(self) -> int:
        """Distinct plans the vehicle reported flying."""
        return len(self._flown)

    @property
    def failsafe_share(self) -> float:
        """Share of the vehicle time spanned that was flown in LOITER (0 with no span)."""
        return self.failsafe_s / self.span_s if self.span_s > 0 else 0.0

    def add(self, key_us: int, st: VehicleState) -> None:
        """Keep ``st``, the state of vehicle time ``key_us`` (UNIX us)."""
        h = self._by_us
        h[key_us] = st
        h.move_to_end(key_us)
        if len(h) > STATE_HISTORY:
            h.popitem(last=False)
        self.n_states += 1
        self.max_radius = max(self.max_radius, (st.x * st.x + st.y * st.y) ** 0.5)
        if st.plan_id:
            self._flown.add(int(st.plan_id))
        last, self._last = self._last, st
        if last is not None and 0.0 < st.t - last.t < 3600.0:
            self.span_s += st.t - last.t
            if last.mode == "LOITER":
                self.failsafe_s += st.t - last.t

    def at(self, t: float) -> VehicleState | None:
        """The state kept for vehicle time ``t`` (UNIX s), or None."""
        return self._by_us.get(int(round(t * 1e6)))


class BadTelemetry(ValueError):
    """A valid MAVLink frame whose content cannot be a vehicle's (non-finite, implausible)."""


class StateJump(BadTelemetry):
    """A HALE_STATE no aircraft can reach from the previous accepted state in the time between."""


@dataclass(frozen=True)
class StateEnvelope:
    """The HALE_STATEs the ground station accepts: inside the flight envelope with a margin,
    and reachable from the previous accepted state.

    Envelope (with the aircraft, :meth:`of`): altitude in [-``h_margin``, h_max + ``h_margin``]
    (below h_min is allowed: an empty battery glides), airspeed in [``v_min``, ``v_max``],
    |gamma| <= gamma_max + ``gamma_margin`` (at most pi/2), battery energy in
    [-``e_margin`` x capacity, (1 + ``e_margin``) x capacity], distance from the station
    centre at most ``radius_factor`` x the hard station radius.  Without an aircraft the
    defaults are those of any plan on the wire (h 0-40 km, V 1-200 m/s, |gamma| <= 90 deg,
    1000 km).  Continuity, in the vehicle's own elapsed time (``time_boot`` difference; vehicle
    time may jump, the aircraft cannot): horizontal distance <= ``ground_speed_max`` x dt +
    ``jump_margin_xy``, altitude change <= ``climb_rate_max`` x dt + ``jump_margin_h``, battery
    change <= ``power_max`` x dt + ``jump_margin_e``.  The margins cover sensor noise and wind
    of the vehicle's ``[disturbances]``.
    """

    h_lo: float = -500.0
    h_hi: float = 40000.0
    v_min: float = 1.0
    v_max: float = 200.0
    gamma_max: float = math.pi / 2
    e_lo: float = -1e6
    e_hi: float = 1e10
    r_max: float = 1e6
    ground_speed_max: float = 300.0  # m/s: airspeed bound plus the largest wind of [disturbances]
    climb_rate_max: float = 150.0  # m/s
    power_max: float = 1e5  # W
    jump_margin_xy: float = 3000.0  # m
    jump_margin_h: float = 3000.0  # m
    jump_margin_e: float = 2e6  # J

    #: Margins of :meth:`of` (documented in docs/design.md, "Errors").
    H_MARGIN = 2000.0  # m
    GAMMA_MARGIN = math.radians(30.0)
    E_MARGIN = 0.01  # of the capacity
    RADIUS_FACTOR = 10.0  # hard station radii

    @classmethod
    def of(cls, params: Any, radius_hard: float | None = None) -> "StateEnvelope":
        """The envelope of aircraft ``params`` (an :class:`~sitl_aircraft.params.AircraftParams`)
        about a station with hard radius ``radius_hard`` (default the aircraft's)."""
        lim = params.limits
        cap = float(params.battery.capacity)
        r = float(radius_hard if radius_hard else lim.station_radius_hard)
        return cls(
            h_lo=-cls.H_MARGIN,
            h_hi=lim.h_max + cls.H_MARGIN,
            v_min=1.0,
            v_max=150.0,
            gamma_max=min(math.pi / 2, lim.gamma_max + cls.GAMMA_MARGIN),
            e_lo=-cls.E_MARGIN * cap,
            e_hi=(1.0 + cls.E_MARGIN) * cap,
            r_max=cls.RADIUS_FACTOR * r,
        )

    def check(self, st: VehicleState) -> None:
        """Raise :class:`BadTelemetry` if ``st`` is outside the envelope."""
        r = math.hypot(st.x, st.y)
        for name, v, lo, hi in (
            ("h", st.h, self.h_lo, self.h_hi),
            ("V", st.V, self.v_min, self.v_max),
            ("gamma", st.gamma, -self.gamma_max, self.gamma_max),
            ("E", st.E, self.e_lo, self.e_hi),
            ("radius", r, 0.0, self.r_max),
            ("psi", st.psi, -4 * math.pi, 4 * math.pi),
        ):
            if not (lo <= v <= hi):
                raise BadTelemetry(f"HALE_STATE {name} = {v:.6g} outside [{lo:.6g}, {hi:.6g}]")

    def check_step(self, prev: VehicleState, st: VehicleState) -> None:
        """Raise :class:`StateJump` if ``st`` cannot follow ``prev`` (same vehicle boot)."""
        dt = max(0.0, st.time_boot - prev.time_boot)
        dxy = math.hypot(st.x - prev.x, st.y - prev.y)
        dh, de = abs(st.h - prev.h), abs(st.E - prev.E)
        if dxy > self.ground_speed_max * dt + self.jump_margin_xy:
            raise StateJump(f"HALE_STATE moved {dxy:.0f} m in {dt:.1f} s")
        if dh > self.climb_rate_max * dt + self.jump_margin_h:
            raise StateJump(f"HALE_STATE altitude changed {dh:.0f} m in {dt:.1f} s")
        if de > self.power_max * dt + self.jump_margin_e:
            raise StateJump(f"HALE_STATE battery changed {de / 1e6:.2f} MJ in {dt:.1f} s")


#: Consecutive rejected jumps, each continuous with the one before, after which the stream is
#: taken as the vehicle's again (a vehicle that really moved, e.g. a simulator reset without a
#: restart); counted in ``state_reanchors``.
REANCHOR_AFTER = 10
#: Wall seconds between two ``link`` events about dropped foreign frames.
FOREIGN_EVENT_PERIOD_S = 10.0


#: Vehicle times accepted from telemetry (UNIX s): 2000-01-01 to 2100-01-01.
PLAUSIBLE_TIME = (946684800.0, 4102444800.0)


def _unix_s(iso: str) -> float:
    """An ISO 8601 time (naive: UTC) as UNIX seconds."""
    import datetime as dt

    t = dt.datetime.fromisoformat(str(iso).replace("Z", "+00:00"))
    return (t if t.tzinfo is not None else t.replace(tzinfo=dt.timezone.utc)).timestamp()


def state_from_msg(m: Any) -> VehicleState:
    """HALE_STATE (SI on the wire) → :class:`VehicleState`.  Raises :class:`BadTelemetry` for
    a state that is not finite or whose time is implausible (the frame is dropped and counted)."""
    flags = int(m.flags)
    t = m.time_unix_us * 1e-6
    if not (PLAUSIBLE_TIME[0] <= t <= PLAUSIBLE_TIME[1]):
        raise BadTelemetry(f"HALE_STATE time {m.time_unix_us} us is implausible")
    values = (
        m.x,
        m.y,
        m.h,
        m.V,
        m.gamma,
        m.psi,
        m.E_batt,
        m.P_solar,
        m.P_required,
        m.P_battery,
        m.P_curtailed,
        m.mu,
        m.thrust,
        m.alpha,
        m.bank,
    )
    if not all(math.isfinite(v) for v in values):
        raise BadTelemetry("HALE_STATE has a non-finite value")
    return VehicleState(
        t=t,
        x=float(m.x),
        y=float(m.y),
        h=float(m.h),
        V=float(m.V),
        gamma=float(m.gamma),
        psi=float(m.psi),
        E=float(m.E_batt),
        p_solar=float(m.P_solar),
        p_required=float(m.P_required),
        p_battery=float(m.P_battery),
        p_curtailed=float(m.P_curtailed),
        mu=float(m.mu),
        thrust=float(m.thrust),
        alpha=float(m.alpha),
        bank=float(m.bank),
        mode=MODE_NAMES.get(int(m.custom_mode), str(m.custom_mode)),
        plan_id=int(m.active_plan_id),
        battery_empty=bool(flags & hale.HALE_STATE_FLAG_BATTERY_EMPTY),
        holding=bool(flags & hale.HALE_STATE_FLAG_LOCKSTEP_HOLD),
        breaches=int(m.radius_breaches) + int(m.altitude_breaches),
        time_boot=m.time_boot_ms * 1e-3,
    )


class VehicleLink:
    """Connection to one vehicle (see the module docstring).

    ``url`` in pymavlink syntax (default listens like a ground station: ``udpin:127.0.0.1:14550``).
    ``recorder`` receives every raw frame, decoded state, parameter set and link event.
    ``chunk_filter(plan_id, chunk_index, attempt) -> bool`` can drop chunks on purpose (fault
    injection for tests: a lost chunk).
    """

    def __init__(
        self,
        url: str = "udpin:127.0.0.1:14550",
        *,
        recorder: Recorder | None = None,
        signing_key: bytes | None = None,
        target_system: int = 1,
        target_component: int = 1,
        chunk_filter: Callable[[int, int, int], bool] | None = None,
        heartbeat_period_s: float | None = None,
        envelope: StateEnvelope | None = None,
    ) -> None:
        self.recorder = recorder
        self.envelope = envelope or StateEnvelope()
        self.signing = signing_key is not None
        self.target = (target_system, target_component)
        self.chunk_filter = chunk_filter
        self._cv = threading.Condition()
        self._pending_frames: list[tuple[str, bytes, float]] = []
        self._rx_frames: list[tuple[bytes, float]] = []  # received frames not yet recorded
        self._vehicle_time: float | None = None
        self.state: VehicleState | None = None
        self._history = StateHistory()  # the last states by vehicle time, count, farthest radius
        self.wind_reports = WindReports()  # the vehicle's WIND_COV (gcs_planner.wind_estimate)
        self.bad_frames = 0  # valid MAVLink frames with absurd content, dropped
        self.pump_cpu_s = 0.0  # CPU time of the pumping thread inside pump(): receive, verify, decode, handle, record
        self.handler_errors = 0  # bugs met while handling a frame (logged with traceback)
        self.record_errors = 0  # recorder writes that failed
        self.frames_unrecorded = 0  # frames before the first vehicle time beyond the buffer
        self.states_rejected = 0  # HALE_STATEs outside the envelope or non-finite (also in bad_frames)
        self.state_jumps = 0  # HALE_STATEs no aircraft could reach from the previous one (also in bad_frames)
        self.state_reanchors = 0  # runs of REANCHOR_AFTER continuous "jumps" taken as the vehicle's
        self._jump_run: list[VehicleState] = []
        self._foreign_reported = 0  # dropped frames already reported in an event
        self._foreign_wall = -math.inf
        self.heartbeat: Any = None
        self.heartbeat_wall: float | None = None
        self.params: dict[str, float] = {}
        self._recorded_state_key: tuple[int, int] | None = (
            None  # (time_unix_us, time_boot_ms) of the last state recorded
        )
        self.drains_while_solving = True  # frames arrive while the planner solves: the loop reads them then
        self._acks: dict[int, Any] = {}
        self._in_flight: set[int] = set()  # plan ids between start_plan and finish_plan
        self.acks_ignored = 0  # HALE_PLAN_ACKs for plan ids not in flight (stale, duplicated or forged)
        self.acks_overruled = 0  # refusals or lost acks overruled by telemetry: the vehicle flies the plan
        self._statustext: collections.deque[str] = collections.deque(maxlen=200)
        self._events: collections.deque[EventRecord] = collections.deque(maxlen=1000)
        self._restarts = 0
        self._jumps = 0
        self._send_lock = threading.Lock()
        self._pump_lock = threading.Lock()
        self.heartbeat_period_s = heartbeat_period_s
        self._clock_ratio = 50.0  # vehicle seconds per wall second: measured, fast until known
        self._clock_ref: tuple[float, float] | None = None
        self._seen_hold = False
        self._closed = threading.Event()
        self.link = Link(
            url,
            source_system=GCS_SYSID,
            source_component=GCS_COMPID,
            signing_key=signing_key,
            on_frame=self._on_frame,
            peer_system=target_system,
            decode_ids=DECODED_IDS,
            bind_on_heartbeat=True,
        )
        if self.link.receive_buffer < 256 * 1024:
            log.warning(
                "UDP receive buffer is only %d bytes (net.core.rmem_max): telemetry arriving during a "
                "long solve may be dropped",
                self.link.receive_buffer,
            )
        self._hb_thread = threading.Thread(target=self._heartbeat_loop, name="gcs-heartbeat", daemon=True)
        self._hb_thread.start()

    # -- recording --------------------------------------------------------------------------
    def _record(self, method: str, *args: Any, **kw: Any) -> None:
        """Write to the recorder; a recording error is counted and logged, never raised (the
        link and the flight go on)."""
        if self.recorder is None:
            return
        try:
            getattr(self.recorder, method)(*args, **kw)
        except RecorderStoppedError:
            self.record_errors += 1  # the recording stopped at a failed write, said then
        except RecorderError as exc:
            self.record_errors += 1
            if self.record_errors <= 10:
                log.warning("recording failed (%s): %s", method, exc)

    def _on_frame(self, direction: str, raw: bytes, wall: float) -> None:
        if self.recorder is None:
            return
        if direction == "rx":
            # stamped in arrival order by pump(), after the frames before it were handled
            self._rx_frames.append((raw, wall))
            return
        self._record_frame("uplink", raw, wall)

    def _record_frame(self, d: str, raw: bytes, wall: float) -> None:
        """Record a raw frame at the vehicle time it belongs to: the time of the newest state
        received before it (a HALE_STATE frame: its own time)."""
        with self._cv:
            t = self._vehicle_time
            if t is None:  # before the first vehicle time: keep until we know it (bounded)
                if len(self._pending_frames) < MAX_PENDING_FRAMES:
                    self._pending_frames.append((d, raw, wall))
                else:
                    self.frames_unrecorded += 1
                return
        self._record("write_frame", d, raw, t, int(wall * 1e9))

    def event(self, kind: str, text: str, severity: str = "info", t: float | None = None, **data: Any) -> EventRecord:
        """Record an event (and keep it for :meth:`events`)."""
        ev = EventRecord(kind=kind, text=text, severity=severity, data=data)
        with self._cv:
            self._events.append(ev)
            tv = t if t is not None else self._vehicle_time
        if tv is not None:
            self._record("write", EVENT_TOPIC, ev.as_dict(), tv)
        log.log(logging.WARNING if severity != "info" else logging.INFO, "%s: %s", kind, text)
        return ev

    def events(self) -> list[EventRecord]:
        """Events since the link opened (most recent last, at most 1000)."""
        with self._cv:
            return list(self._events)

    # -- receiving --------------------------------------------------------------------------
    def _heartbeat_loop(self) -> None:
        """The only thread: it sleeps, wakes to send one HEARTBEAT, and sleeps again (so the
        vehicle sees the ground station also while a solve runs)."""
        while True:
            try:
                self._send_heartbeat()
            except OSError as exc:  # socket closed under us
                log.debug("heartbeat not sent: %s", exc)
            if self._closed.wait(self._heartbeat_period()):
                return

    def pump(self, timeout: float = 0.0, max_frames: int = 5000) -> int:
        """Handle the frames waiting, at most ``max_frames`` (after waiting up to ``timeout`` s
        of wall time for the first).  Returns the number of frames handled."""
        if self._closed.is_set():
            return 0
        with self._pump_lock:
            tic = time.thread_time()
            try:
                return self._pump_locked(timeout, max_frames)
            finally:
                self.pump_cpu_s += time.thread_time() - tic

    def _pump_locked(self, timeout: float, max_frames: int) -> int:
        """:meth:`pump` under its lock."""
        try:
            batch = self.link.recv(timeout=timeout, max_datagrams=max_frames)
        except OSError as exc:  # socket closed under us
            log.warning("link receive failed: %s", exc)
            return 0
        frames, self._rx_frames = self._rx_frames, []
        j = 0
        for raw, wall in frames:
            if j < len(batch) and raw is batch[j].raw:  # a decoded frame: handle it first
                self._handle_checked(batch[j].msg)
                j += 1
            self._record_frame("downlink", raw, wall)
        for r in batch[j:]:  # not recorded (no recorder)
            self._handle_checked(r.msg)
        self._report_foreign()
        return len(batch)

    def _report_foreign(self, final: bool = False) -> None:
        """A ``link`` event (at most one per :data:`FOREIGN_EVENT_PERIOD_S` of wall time; with
        ``final`` now) when frames were refused since the last one: ``dropped`` the new ones,
        ``rx_dropped_foreign`` and ``rx_bad_signature`` the totals so far as the summary counts
        them (:attr:`security_stats`), ``sender`` the last refused sender (``HOST:PORT``)."""
        s = self.link.stats
        n = s.refused
        now = time.monotonic()
        if n > self._foreign_reported and (final or now - self._foreign_wall >= FOREIGN_EVENT_PERIOD_S):
            self._foreign_wall = now
            new, self._foreign_reported = n - self._foreign_reported, n
            who = f"{s.last_refused[0]}:{s.last_refused[1]}" if s.last_refused is not None else "unknown"
            sec = self.security_stats
            self.event(
                "link",
                f"dropped {new} frames not from the bound vehicle or not signed by it (last from {who}; "
                f"{sec['rx_dropped_foreign']} foreign and {sec['rx_bad_signature']} bad signatures so far)",
                "warning",
                dropped=new,
                rx_dropped_foreign=sec["rx_dropped_foreign"],
                rx_bad_signature=sec["rx_bad_signature"],
                sender=who,
            )

    def refusals(self) -> dict[str, int]:
        """:attr:`security_stats`, after recording a last ``link`` event with the frames refused
        since the previous one, so the summary's counters are the last event's."""
        self._report_foreign(final=True)
        return self.security_stats

    @property
    def security_stats(self) -> dict[str, int]:
        """What the link refused: frames from other senders (``rx_dropped_foreign``: other
        endpoints, sysids or compids, and frames before the vehicle's heartbeat), wrongly signed
        or unsigned frames (``rx_bad_signature``), states outside the envelope or out of reach
        (``states_rejected``, ``state_jumps``), vehicle re-bindings (``rebinds``)."""
        s = self.link.stats
        return {
            "rx_dropped_foreign": s.rx_dropped_foreign + s.rx_foreign + s.rx_before_bind,
            "rx_bad_signature": s.rx_bad_signature + s.rx_unsigned,
            "states_rejected": self.states_rejected,
            "state_jumps": self.state_jumps,
            "rebinds": s.rebinds,
        }

    def _handle_checked(self, m: Any) -> None:
        """Handle one decoded message; one whose content cannot be converted (absurd values)
        is dropped and counted."""
        try:
            self._handle(m)
        except BadTelemetry as exc:
            self.bad_frames += 1
            if isinstance(exc, StateJump):
                self.state_jumps += 1
            elif m.get_msgId() == hale.MAVLINK_MSG_ID_HALE_STATE:
                self.states_rejected += 1
            if self.bad_frames <= 10:
                log.warning("dropped a %s message: %s", m.get_type(), exc)
        except Exception:  # a bug in a handler: say so with the traceback, keep the link
            self.handler_errors += 1
            log.exception("bug while handling a %s message (link goes on)", m.get_type())

    def _heartbeat_period(self) -> float:
        """Wall seconds between our heartbeats: as configured, else 1 s of wall time for a
        real-time or lockstep vehicle (whose heartbeat failsafe runs on the wall clock) and
        1 s of vehicle time for a SITL paced faster than real time (at most 50 per second)."""
        if self.heartbeat_period_s is not None:
            return self.heartbeat_period_s
        if self._seen_hold:
            return 1.0
        return min(1.0, max(0.02, 1.0 / max(self._clock_ratio, 1.0)))

    def _measure_clock(self, st: VehicleState) -> None:
        now = time.monotonic()
        self._seen_hold |= st.holding
        if self._clock_ref is None or st.t < self._clock_ref[0]:
            self._clock_ref = (st.t, now)
            return
        t_ref, w_ref = self._clock_ref
        if now - w_ref >= 1.0:
            self._clock_ratio = (st.t - t_ref) / (now - w_ref)
            self._clock_ref = (st.t, now)

    def send(self, msg: Any) -> bytes:
        """Send one message (thread-safe: sequence numbers and signing timestamps stay ordered)."""
        with self._send_lock:
            return self.link.send(msg)

    def _send_heartbeat(self) -> None:
        self.send(
            self.link.mav.heartbeat_encode(hale.MAV_TYPE_GCS, hale.MAV_AUTOPILOT_INVALID, 0, 0, hale.MAV_STATE_ACTIVE)
        )

    def _handle(self, m: Any) -> None:
        mid = m.get_msgId()
        if mid == hale.MAVLINK_MSG_ID_HALE_STATE:
            st = state_from_msg(m)
            self.envelope.check(st)
            self._check_reach(st)
            with self._cv:
                prev = self.state
                self.state = st
                self._history.add(int(m.time_unix_us), st)
                self._measure_clock(st)
                self._vehicle_time = st.t
                pending, self._pending_frames = self._pending_frames, []
                self._cv.notify_all()
            for d, raw, wall in pending:
                self._record("write_frame", d, raw, st.t, int(wall * 1e9))
            # a held state the vehicle repeats while it waits (lockstep) is recorded once: how
            # often it repeats depends on wall time, and repeat runs record the same states
            key = (int(m.time_unix_us), int(m.time_boot_ms))
            if key != self._recorded_state_key:
                self._recorded_state_key = key
                self._record("write", STATE_TOPIC, st.as_dict(), st.t)
            if prev is not None:
                self._check_continuity(prev, st)
        elif mid == hale.MAVLINK_MSG_ID_HEARTBEAT:
            if m.type == hale.MAV_TYPE_GCS:
                return
            with self._cv:
                old = self.heartbeat
                self.heartbeat = m
                self.heartbeat_wall = time.monotonic()
                self._cv.notify_all()
            if old is not None and old.custom_mode != m.custom_mode:
                self.event(
                    "mode",
                    f"mode {MODE_NAMES.get(old.custom_mode, old.custom_mode)} -> "
                    f"{MODE_NAMES.get(m.custom_mode, m.custom_mode)}",
                    "warning" if m.custom_mode != MODE_NUMBERS["GUIDED"] else "info",
                )
        elif mid == hale.MAVLINK_MSG_ID_GLOBAL_POSITION_INT:
            with self._cv:
                ref = self.state
            if self.recorder is not None and ref is not None:
                lat, lon, alt = m.lat * 1e-7, m.lon * 1e-7, m.alt * 1e-3  # degE7, degE7, mm AMSL
                t = ref.t + (m.time_boot_ms * 1e-3 - ref.time_boot)  # vehicle time of this fix
                if -90.0 <= lat <= 90.0 and -180.0 <= lon <= 180.0 and abs(t - ref.t) < 3600.0:
                    self._record("write_location", lat, lon, alt, t, frame_id="wgs84")
        elif mid == hale.MAVLINK_MSG_ID_WIND_COV:
            t = m.time_usec * 1e-6  # the vehicle's UNIX time, as HALE_STATE's
            with self._cv:
                ref = self.state
            why = None
            if not PLAUSIBLE_TIME[0] <= t <= PLAUSIBLE_TIME[1] or (ref is not None and abs(t - ref.t) > 3600.0):
                why = f"time {m.time_usec} us is not the vehicle's"
            elif not self.wind_reports.add(t, float(m.wind_x), float(m.wind_y), float(m.wind_alt)):
                why = f"not a wind ({m.wind_x!r}, {m.wind_y!r} m/s at {m.wind_alt!r} m)"
            if why is not None and self.wind_reports.refuse():
                self.event("telemetry", f"WIND_COV refused ({self.wind_reports.rejected} so far): {why}", "warning")
        elif mid == hale.MAVLINK_MSG_ID_HALE_PLAN_ACK:
            with self._cv:
                self._acks[int(m.plan_id)] = m
                self._cv.notify_all()
        elif mid == hale.MAVLINK_MSG_ID_STATUSTEXT:
            text = m.text if isinstance(m.text, str) else bytes(m.text).decode("utf-8", "replace")
            text = text.rstrip("\x00")
            with self._cv:
                self._statustext.append(text)
            sev = (
                "error"
                if m.severity <= hale.MAV_SEVERITY_ERROR
                else "warning"
                if m.severity <= hale.MAV_SEVERITY_WARNING
                else "info"
            )
            self.event("statustext", text, sev, mav_severity=int(m.severity))
        elif mid == hale.MAVLINK_MSG_ID_PARAM_VALUE:
            name = m.param_id if isinstance(m.param_id, str) else bytes(m.param_id).decode("ascii", "replace")
            with self._cv:
                self.params[name.rstrip("\x00")] = float(m.param_value)
                self._param_count = int(m.param_count)
                self._cv.notify_all()

    def _check_reach(self, st: VehicleState) -> None:
        """Raise :class:`StateJump` for a state out of reach of the previous accepted one.  A
        boot time that goes back is a restart (the frame comes from the bound, with signing the
        correctly signed, vehicle) and resets the reference."""
        with self._cv:
            prev = self.state
        if prev is None or st.time_boot + 1e-6 < prev.time_boot:
            self._jump_run = []
            return
        try:
            self.envelope.check_step(prev, st)
        except StateJump:
            run = self._jump_run
            try:
                if run:
                    self.envelope.check_step(run[-1], st)
            except StateJump:
                run.clear()
            run.append(st)
            if len(run) < REANCHOR_AFTER:
                raise
            self._jump_run = []
            self.state_reanchors += 1
            self.event(
                "link", f"vehicle state taken as continuous again after {REANCHOR_AFTER} consecutive jumps", "warning"
            )
            return
        self._jump_run = []

    def _check_continuity(self, prev: VehicleState, st: VehicleState) -> None:
        if st.time_boot + 1e-6 < prev.time_boot:
            with self._cv:
                self._restarts += 1
            self.event(
                "vehicle-restart",
                f"vehicle restarted (boot time {prev.time_boot:.1f} s -> {st.time_boot:.1f} s)",
                "warning",
            )
        elif st.t < prev.t - 1e-6 or (st.t - prev.t) - (st.time_boot - prev.time_boot) > 1.0:
            with self._cv:
                self._jumps += 1
            self.event("clock-jump", f"vehicle clock jumped by {st.t - prev.t:+.1f} s", "warning")

    @property
    def restarts(self) -> int:
        """Vehicle restarts seen (boot time went backwards)."""
        with self._cv:
            return self._restarts

    @property
    def discontinuities(self) -> int:
        """Restarts plus jumps of the vehicle clock seen: when it changes, plans made for the
        old timeline are void."""
        with self._cv:
            return self._restarts + self._jumps

    # -- waiting ----------------------------------------------------------------------------
    def wait_for(self, predicate: Callable[[], bool], timeout_s: float, what: str) -> None:
        """Block until ``predicate()`` (evaluated under the link's lock) holds; LinkTimeout after
        ``timeout_s`` of wall time."""
        deadline = time.monotonic() + timeout_s
        while True:
            with self._cv:
                if predicate():
                    return
            left = deadline - time.monotonic()
            if left <= 0:
                raise LinkTimeout(f"timed out after {timeout_s:.1f} s waiting for {what}")
            if self._pump_lock.locked():  # another thread pumps: let it
                with self._cv:
                    self._cv.wait(min(left, 0.05))
            else:
                self.pump(min(left, 0.05))

    def wait_heartbeat(self, timeout_s: float = 30.0) -> Any:
        """The vehicle's first HEARTBEAT."""
        self.wait_for(lambda: self.heartbeat is not None, timeout_s, "the vehicle's heartbeat")
        return self.heartbeat

    def wait_state(self, after: float | None = None, timeout_s: float = 30.0) -> VehicleState:
        """The first HALE_STATE with vehicle time >= ``after`` (any, if None)."""

        def ok() -> bool:
            return self.state is not None and (after is None or self.state.t >= after - 1e-6)

        self.wait_for(ok, timeout_s, "vehicle state" + (f" at t >= {after:.1f}" if after is not None else ""))
        with self._cv:
            st = self.state
        if st is None:  # cannot happen: ok() held
            raise LinkTimeout("no vehicle state")
        return st

    @property
    def n_states(self) -> int:
        """HALE_STATEs received."""
        with self._cv:
            return self._history.n_states

    @property
    def flight_stats(self) -> dict[str, float | int]:
        """What the vehicle reported flying: ``plans_flown`` (distinct active plan ids),
        ``failsafe_s`` and ``failsafe_share`` (vehicle time in LOITER, and its share of the time
        spanned; :class:`StateHistory`)."""
        with self._cv:
            h = self._history
            return {"plans_flown": h.plans_flown, "failsafe_s": h.failsafe_s, "failsafe_share": h.failsafe_share}

    @property
    def max_radius(self) -> float:
        """Largest distance from the station centre seen, m."""
        with self._cv:
            return self._history.max_radius

    def state_at(self, t: float) -> VehicleState | None:
        """The state the vehicle sent for vehicle time ``t`` (UNIX s, to the microsecond) among
        the last few hundred received, or None.  In lockstep the state at a hold point is the
        same in every run, whatever else has arrived since."""
        with self._cv:
            return self._history.at(t)

    def statustexts(self) -> list[str]:
        with self._cv:
            return list(self._statustext)

    # -- commands ---------------------------------------------------------------------------
    def command_long(self, command: int, *params: float) -> None:
        p = list(params) + [0.0] * (7 - len(params))
        self.send(self.link.mav.command_long_encode(*self.target, command, 0, *p))

    def set_message_interval(self, msg_id: int, interval_s: float) -> None:
        """Ask the vehicle to send ``msg_id`` every ``interval_s`` seconds of vehicle time."""
        self.command_long(hale.MAV_CMD_SET_MESSAGE_INTERVAL, float(msg_id), interval_s * 1e6)

    def set_mode(self, name: str) -> None:
        """Command an ArduPlane mode by name (GUIDED, LOITER)."""
        self.command_long(
            hale.MAV_CMD_DO_SET_MODE, float(hale.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED), float(MODE_NUMBERS[name])
        )

    def send_forecast(self, summary: dict[str, Any]) -> bool:
        """Uplink a night forecast for the vehicle to show to stock ground stations
        (docs/gcs_compat.md, "The night forecast"): three NAMED_VALUE_FLOATs stamped with the
        vehicle's boot time of its latest state (``time_boot_ms``): ``NIGHT_MJ`` the margin
        (``margin_MJ``, MJ), ``T_EMPTY_H`` the hours from that instant to ``t_empty_utc`` (-1:
        the battery does not run out), ``NIGHT_OK`` ``survives`` as 1 or 0.

        Returns False, sending nothing, before the first state or for a summary whose values are
        missing or not finite (logged)."""
        with self._cv:
            st = self.state
        if st is None:
            return False
        try:
            margin = float(summary["margin_MJ"])
            survives = summary["survives"]
            t_empty = summary.get("t_empty_utc")
            hours = -1.0 if t_empty is None else max(0.0, (_unix_s(t_empty) - st.t) / 3600.0)
            if not isinstance(survives, bool) or not (math.isfinite(margin) and math.isfinite(hours)):
                raise ValueError(f"margin {margin!r}, survives {survives!r}, empty {t_empty!r}")
        except (KeyError, TypeError, ValueError) as exc:
            log.warning("forecast not uplinked: %s", exc)
            return False
        boot_ms = int(round(st.time_boot * 1000.0)) & 0xFFFFFFFF
        for name, value in (("NIGHT_MJ", margin), ("T_EMPTY_H", hours), ("NIGHT_OK", 1.0 if survives else 0.0)):
            self.send(self.link.mav.named_value_float_encode(boot_ms, name.encode("ascii"), value))
        return True

    def fetch_params(self, timeout_s: float = 5.0) -> dict[str, float]:
        """All vehicle parameters (PARAM_REQUEST_LIST), recorded on /params at the vehicle time of
        the first state (waited for up to ``timeout_s``)."""
        self._param_count = -1
        self.send(self.link.mav.param_request_list_encode(*self.target))
        try:
            self.wait_for(
                lambda: self._param_count >= 0 and len(self.params) >= self._param_count,
                timeout_s,
                "the parameter list",
            )
        except LinkTimeout:
            self.event("link", f"parameter list incomplete: {len(self.params)} of {self._param_count}", "warning")
        try:  # /params is recorded at a vehicle time: the first state may still be on its way
            self.wait_for(lambda: self._vehicle_time is not None, timeout_s, "the vehicle's first state")
        except LinkTimeout:
            log.warning("no vehicle state yet: the parameter list is not recorded")
        with self._cv:
            params = dict(self.params)
            t = self._vehicle_time
        if t is not None:
            self._record("write", PARAMS_TOPIC, params, t)
        return params

    # -- plans ------------------------------------------------------------------------------
    def start_plan(self, plan: Trajectory) -> "PendingUplink":
        """Send all chunks of ``plan`` without waiting; :meth:`finish_plan` collects the ack."""
        chunks = encode_plan(plan, self.link.mav, target_system=self.target[0], target_component=self.target[1])
        with self._cv:
            self._acks.pop(plan.plan_id, None)
            self._in_flight.add(plan.plan_id)
        up = PendingUplink(plan, chunks, time.monotonic())
        self._send_chunks(up, list(range(len(chunks))), 0)
        return up

    def _send_chunks(self, up: "PendingUplink", todo: list[int], rnd: int) -> None:
        for k in todo:
            if self.chunk_filter is None or self.chunk_filter(up.plan.plan_id, k, rnd):
                self.send(up.chunks[k])
            up.sent += 1
            up.resent += rnd > 0

    def _flies(self, pid: int) -> bool:
        """The vehicle's newest state says it flies plan ``pid`` (call with ``_cv`` held)."""
        return self.state is not None and int(self.state.plan_id) == pid

    def _drop_stray_acks(self) -> None:
        """Forget (and count) acknowledgements of plan ids not in flight (call with ``_cv`` held)."""
        stray = [k for k in self._acks if k not in self._in_flight]
        for k in stray:
            del self._acks[k]
        self.acks_ignored += len(stray)

    def finish_plan(self, up: "PendingUplink", *, ack_timeout_s: float = 1.0, max_rounds: int = 6) -> UplinkReport:
        """Wait for the acknowledgement of a plan sent with :meth:`start_plan`, resending lost
        chunks.  Returns when the vehicle acknowledged ACCEPTED, or when its telemetry says it
        flies the plan (HALE_STATE active_plan_id: a lost ack, or a refusal the vehicle did not
        send, is overruled and counted in ``acks_overruled``; a refusal is believed once a state
        received after it and past the plan's start, or ``ack_timeout_s`` without one, says another
        plan flies); raises :class:`PlanUplinkError`
        when it refused the plan and :class:`LinkTimeout` when no acknowledgement came after
        ``max_rounds`` rounds.  Acknowledgements of ids not in flight are dropped and counted
        (``acks_ignored``).  Either error means the plan is not known to fly: the caller
        re-plans with a start still ahead of the vehicle (``PlannerLoop``)."""
        pid, n = up.plan.plan_id, len(up.chunks)
        try:
            return self._finish(up, pid, n, ack_timeout_s, max_rounds)
        finally:
            with self._cv:
                self._in_flight.discard(pid)
                self._acks.pop(pid, None)
                self._drop_stray_acks()

    def _finish(self, up: "PendingUplink", pid: int, n: int, ack_timeout_s: float, max_rounds: int) -> UplinkReport:
        def report(rnd: int) -> UplinkReport:
            return UplinkReport(pid, up.sent, up.resent, rnd, time.monotonic() - up.wall0)

        def overruled(rnd: int, why: str) -> UplinkReport:
            self.acks_overruled += 1
            self.event("ack-overruled", f"plan {pid}: {why}, but the vehicle reports flying it", "warning", plan_id=pid)
            return report(rnd)

        for rnd in range(1, max_rounds + 1):
            try:
                self.wait_for(
                    lambda: pid in self._acks or self._flies(pid), ack_timeout_s, f"the acknowledgement of plan {pid}"
                )
            except LinkTimeout:
                # the last chunk makes the vehicle report what is missing (or accept)
                self.event(
                    "chunk-resent",
                    f"plan {pid}: no acknowledgement, resending chunk {n - 1}",
                    "warning",
                    plan_id=pid,
                    chunks=[n - 1],
                )
                self._send_chunks(up, [n - 1], rnd)
                continue
            with self._cv:
                ack = self._acks.pop(pid, None)
                self._drop_stray_acks()
                flies = self._flies(pid)
                n_seen = self._history.n_states
            if ack is not None and ack.result not in (PlanResult.ACCEPTED, PlanResult.MISSING_CHUNKS) and not flies:
                # the state that says whether the vehicle flies it trails its ack (a refusal it did not
                # send): a refusal stands once a state received after it, past the plan's start, says
                # another plan flies
                t_past = up.plan.t0 + 1.0
                try:
                    self.wait_for(
                        lambda: self._flies(pid) or (self._history.n_states > n_seen and self.state.t >= t_past),
                        ack_timeout_s,
                        f"a state after plan {pid}'s refusal",
                    )
                except LinkTimeout:
                    pass
                with self._cv:
                    flies = self._flies(pid)
            if ack is None or ack.result == PlanResult.ACCEPTED:
                return report(rnd) if ack is not None else overruled(rnd, "no acknowledgement")
            if ack.result == PlanResult.MISSING_CHUNKS:
                todo = [k for k in range(n) if ack.missing_mask >> k & 1] or [n - 1]
                self.event("chunk-resent", f"plan {pid}: resending chunks {todo}", "warning", plan_id=pid, chunks=todo)
                self._send_chunks(up, todo, rnd)
                continue
            if flies:
                return overruled(rnd, f"refused ({PlanResult.name(int(ack.result))})")
            texts = self.statustexts()
            raise PlanUplinkError(pid, int(ack.result), texts[-1] if texts else "")
        with self._cv:
            flies = self._flies(pid)
        if flies:
            return overruled(max_rounds, "no acknowledgement")
        raise LinkTimeout(f"plan {pid}: no acknowledgement after {max_rounds} rounds")

    def send_plan(self, plan: Trajectory, **kw: Any) -> UplinkReport:
        """Uplink ``plan`` and wait for its acknowledgement (see :meth:`finish_plan`)."""
        return self.finish_plan(self.start_plan(plan), **kw)

    # -- lifetime ---------------------------------------------------------------------------
    def close(self) -> None:
        """Stop the heartbeat and close the socket (idempotent)."""
        self._closed.set()
        if self._hb_thread.is_alive() and threading.current_thread() is not self._hb_thread:
            self._hb_thread.join(timeout=2.0)
        with self._pump_lock, self._send_lock:
            self.link.close()

    def __enter__(self) -> "VehicleLink":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

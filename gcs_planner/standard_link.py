"""The ground station's standard-MAVLink vehicle link: plan for an ArduPlane or a PX4 fixed wing
(or our SITL with ``--protocol ardupilot`` / ``px4``) over the messages stock autopilots speak,
behind the interface
:class:`gcs_planner.loop.PlannerLoop` uses (``pump``, ``state``, ``wait_state``, ``wait_for``,
``start_plan`` / ``finish_plan`` / ``send_plan``, ``event``, ``set_mode``, ...), so the loop does
not know which link it talks to.  docs/gcs_compat.md, "The standard protocol", has the message
table side by side with the hale one.

Telemetry in (converted to SI here, at the edge), one :class:`~gcs_planner.log.topics.VehicleState`
per GLOBAL_POSITION_INT, in the local north-east frame about the station centre:

* x, y: latitude/longitude (degE7) about the station centre (:mod:`sitl_aircraft.geodesy`);
  h: GLOBAL_POSITION_INT ``alt`` (mm MSL) / 1000;
* V: VFR_HUD ``airspeed`` (m/s); gamma = asin((climb - w_z) / V), climb = -``vz`` (cm/s, down) /
  100, w_z the WIND ``speed_z`` (m/s, up); psi: ATTITUDE ``yaw`` (rad) wrapped to [0, 2 pi);
  bank: ATTITUDE ``roll``; alpha: ATTITUDE ``pitch`` - gamma; thrust: an estimate, VFR_HUD
  ``throttle`` (%) x the aircraft's thrust_max (a throttle is not a force);
* E, J: BATTERY_STATUS ``voltages[0]`` (mV; else SYS_STATUS ``voltage_battery``) x the charge left,
  (BATT_CAPACITY - ``current_consumed``) mAh x 3.6 C/mAh (ArduPilot's monitor counts the charge
  consumed from a full pack of BATT_CAPACITY); without ``current_consumed`` (-1), the remaining %
  of BATT_CAPACITY.  A nominal energy: a pack's voltage sags as it empties, and ArduPilot assumes
  a full pack at boot;
* t: SYSTEM_TIME's UNIX time less its boot time, plus the position's ``time_boot_ms`` (the
  vehicle's clock, so a paced SITL's vehicle time is kept); mode: HEARTBEAT ``custom_mode``
  (ArduPlane's numbers, :data:`ARDUPLANE_MODES`).

No state is made (and the reason is kept for the one line a wait that times out prints,
:meth:`StandardLink.why_no_state`) before a HEARTBEAT, a 3D fix (GPS_RAW_INT ``fix_type`` >= 3:
before it GLOBAL_POSITION_INT carries home with an altitude near 0), a plausible SYSTEM_TIME
(2000-2100), BATT_CAPACITY, an ATTITUDE and a VFR_HUD; from a position, attitude or airspeed
older than :data:`MAX_AGE_S` (vehicle time, against the newest ``time_boot_ms`` heard) or a
battery older than :data:`BATTERY_MAX_AGE_S`; or for values that are not finite, outside the
aircraft's envelope or out of reach of the previous state (:class:`gcs_planner.link.StateEnvelope`,
as the hale link checks HALE_STATE).  Each refusal is counted (``states_rejected``) and said in
one log line per reason.

Guidance out (ArduPlane's GUIDED, as a real ArduPlane 4.7 flight answered it): the
planned horizon, not its first node.  Every time the reference instant now + :data:`LAG_S` (the
autopilot's lag) crosses a node of the plan in force there, the setpoint of that instant is
computed from the plan (:func:`setpoint_from_plan`): the loiter circle that fits the planned path
around it (least squares over +-:data:`FIT_HALF_WINDOW_S`; the station centre at the planned
distance when the path is nearly straight; centre and radius moving at most :data:`STEP_MAX_M`
a node), the planned altitude and airspeed, then kept inside
the vehicle's fence (FENCE_RADIUS about home, less :data:`FENCE_MARGIN`) and the altitude band
(FENCE_ALT_MIN / FENCE_ALT_MAX above home, the aircraft's h_min / h_max) and the airspeed range
(AIRSPEED_MIN / AIRSPEED_MAX, the aircraft's ``limits.airspeed_*``).  What changed beyond
the dead bands goes out as COMMAND_INT: ``MAV_CMD_DO_REPOSITION`` (centre, radius in param3,
direction in param4, altitude MSL), ``MAV_CMD_GUIDED_CHANGE_SPEED`` (airspeed) and
``MAV_CMD_GUIDED_CHANGE_ALTITUDE`` (MSL).  Every COMMAND_ACK is checked: a command without one
within :data:`ACK_TIMEOUT_S` (wall) is sent again, up to :data:`MAX_TRIES` times; every result
is an event (``command-ack``; refusals and give-ups as warnings).

PX4 (``autopilot="px4"``; docs/gcs_compat.md, "PX4"): the guided mode is Hold (AUTO.LOITER;
custom_mode ``main << 16 | sub << 24``, :func:`px4_mode_name`); the setpoint goes out as
COMMAND_INT ``MAV_CMD_DO_REPOSITION`` (param1 -1, param2 0: no mode change, param3 the radius,
param4 NaN, centre, altitude MSL) and ``MAV_CMD_DO_CHANGE_SPEED`` (airspeed, m/s), on the circle
of the vehicle's NAV_LOITER_RAD (m; negative: counter-clockwise), the one PX4 flies a
reposition on; PX4's UNSUPPORTED to such a reposition (its commander's answer without the
mode-change flag; its navigator flies it in Hold) counts as taken.  The parameters are PX4's
(:data:`PX4_PARAMS`), the wind WIND_COV's.

Safety: the link never arms, takes off or changes the mode unless ``take_control``.  It commands
only while the vehicle reports GUIDED (PX4: Hold): when the operator switches to anything else it stops at
once (pending retries dropped) and says so (a ``guidance`` event); when GUIDED comes back it sends
the current setpoint again.  Signing is not offered on this link (refused with a key).
"""

from __future__ import annotations

import collections
import logging
import math
import threading
import time
from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as apm

from gcs_planner.link import (
    PLAUSIBLE_TIME,
    BadTelemetry,
    LinkTimeout,
    PlanUplinkError,
    StateEnvelope,
    StateHistory,
    UplinkReport,
)
from gcs_planner.log.topics import EVENT_TOPIC, PARAMS_TOPIC, STATE_TOPIC, EventRecord, VehicleState
from gcs_planner.log.writer import Recorder, RecorderError
from gcs_planner.wind_estimate import WindReports
from sitl_aircraft.geodesy import latlon_to_ne, ne_to_latlon
from sitl_aircraft.layout import REFERENCE
from sitl_aircraft.mission import Station
from sitl_aircraft.params import AircraftParams
from sitl_aircraft.tcp_link import open_link
from sitl_aircraft.trajectory import Trajectory
from sitl_aircraft.vehicle.ardupilot_protocol import ARDUPLANE_MODES as _VEHICLE_ARDUPLANE_MODES
from sitl_aircraft.wind import components

__all__ = [
    "StandardLink",
    "Setpoint",
    "setpoint_from_plan",
    "ARDUPLANE_MODES",
    "PX4_MAIN_MODES",
    "PX4_AUTO_SUB_MODES",
    "px4_custom_mode",
    "px4_mode_name",
    "CommandRefused",
    "AUTOPILOTS",
]

log = logging.getLogger(__name__)

#: ArduPlane's custom modes (HEARTBEAT.custom_mode): the table our SITL answers with.
ARDUPLANE_MODES = _VEHICLE_ARDUPLANE_MODES
MODE_NUMBERS = {v: k for k, v in ARDUPLANE_MODES.items()}

#: PX4's main modes (HEARTBEAT.custom_mode bits 16-23, px4_custom_mode.h).
PX4_MAIN_MODES = {1: "MANUAL", 2: "ALTCTL", 3: "POSCTL", 4: "AUTO", 5: "ACRO", 6: "OFFBOARD", 7: "STABILIZED"}
#: PX4's AUTO sub modes (custom_mode bits 24-31); AUTO.LOITER is the "Hold" the link guides in.
PX4_AUTO_SUB_MODES = {1: "READY", 2: "TAKEOFF", 3: "LOITER", 4: "MISSION", 5: "RTL", 6: "LAND"}
PX4_MAIN_AUTO, PX4_SUB_LOITER, PX4_SUB_RTL = 4, 3, 5
#: The loop's mode names (``set_mode("GUIDED")``, ``set_mode("LOITER")``) as PX4 (main, sub):
#: GUIDED is Hold (AUTO.LOITER); the loop's LOITER fallback (stop guiding, circle home) is AUTO.RTL,
#: which on a fixed wing loiters above home.
PX4_LOOP_MODES = {"GUIDED": (PX4_MAIN_AUTO, PX4_SUB_LOITER), "LOITER": (PX4_MAIN_AUTO, PX4_SUB_RTL)}


def px4_custom_mode(main: int, sub: int = 0) -> int:
    """HEARTBEAT.custom_mode of PX4's main mode ``main`` and sub mode ``sub``: main << 16 | sub << 24."""
    return (int(main) & 0xFF) << 16 | (int(sub) & 0xFF) << 24


def px4_mode_name(custom_mode: int) -> str:
    """The name of a PX4 custom mode: ``HOLD`` for AUTO.LOITER, ``AUTO.<SUB>`` for the other AUTO
    sub modes, the main mode's name otherwise; an unknown one as ``PX4(main,sub)``."""
    cm = int(custom_mode) & 0xFFFFFFFF
    main, sub = (cm >> 16) & 0xFF, (cm >> 24) & 0xFF
    if main == PX4_MAIN_AUTO:
        if sub == PX4_SUB_LOITER:
            return "HOLD"
        if sub in PX4_AUTO_SUB_MODES:
            return f"AUTO.{PX4_AUTO_SUB_MODES[sub]}"
        return f"PX4({main},{sub})"
    if main in PX4_MAIN_MODES and sub == 0:
        return PX4_MAIN_MODES[main]
    return f"PX4({main},{sub})"


PX4_MODE_NUMBERS = {"HOLD": px4_custom_mode(PX4_MAIN_AUTO, PX4_SUB_LOITER)} | {
    f"AUTO.{n}": px4_custom_mode(PX4_MAIN_AUTO, k) for k, n in PX4_AUTO_SUB_MODES.items() if k != PX4_SUB_LOITER
}
#: ``--autopilot`` choices (``auto``: from the vehicle, :func:`detect_autopilot`).
AUTOPILOTS = ("auto", "hale", "ardupilot", "px4")

GCS_SYSID, GCS_COMPID = 255, apm.MAV_COMP_ID_MISSIONPLANNER
MAV_CMD_GUIDED_CHANGE_SPEED = 43000
MAV_CMD_GUIDED_CHANGE_ALTITUDE = 43001
COMMAND_NAMES = {
    apm.MAV_CMD_DO_CHANGE_SPEED: "DO_CHANGE_SPEED",
    apm.MAV_CMD_DO_REPOSITION: "DO_REPOSITION",
    MAV_CMD_GUIDED_CHANGE_SPEED: "GUIDED_CHANGE_SPEED",
    MAV_CMD_GUIDED_CHANGE_ALTITUDE: "GUIDED_CHANGE_ALTITUDE",
    apm.MAV_CMD_DO_SET_MODE: "DO_SET_MODE",
    apm.MAV_CMD_SET_MESSAGE_INTERVAL: "SET_MESSAGE_INTERVAL",
    apm.MAV_CMD_REQUEST_MESSAGE: "REQUEST_MESSAGE",
}
RESULT_NAMES = {k: v.name.removeprefix("MAV_RESULT_") for k, v in apm.enums["MAV_RESULT"].items()}

#: Oldest position, attitude and airspeed a state is made of, s of vehicle time.
MAX_AGE_S = 2.0
#: Oldest battery reading a state is made of, s of vehicle time (the energy changes slowly).
BATTERY_MAX_AGE_S = 10.0
#: The autopilot's lag: the setpoint sent is the plan's at now + this, s of vehicle time.
LAG_S = 16.0
#: Half the window of planned positions the loiter circle is fitted to, s (a longer arc gives a
#: steadier centre: at +-40 s the fitted centre of the NMPC's 3 km orbits wandered by a kilometre
#: and every jump of the circle made the aircraft swing out past the fence).
FIT_HALF_WINDOW_S = 120.0
#: The loiter centre and radius move at most this far per setpoint (one node, 8 s), m: the
#: aircraft follows a circle that drifts, a jump it flies out of in a wide turn.
STEP_MAX_M = 100.0
#: Margin kept inside the fence circle: the larger of this many metres and 5 % of its radius.
FENCE_MARGIN = 50.0
#: Margin kept inside the altitude band, m.
ALT_MARGIN = 20.0
#: Dead bands: a setpoint differing by less is not sent again (m, m, m/s, m).
DEAD_BAND = {"centre": 5.0, "radius": 5.0, "speed": 0.1, "altitude": 1.0}
#: Wall seconds to wait for a COMMAND_ACK before sending the command again, and the tries.
ACK_TIMEOUT_S = 1.0
MAX_TRIES = 5
#: Telemetry the link asks for, s between messages (vehicle time): every state part at 1 Hz.
STREAMS_S = {
    apm.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 1.0,
    apm.MAVLINK_MSG_ID_ATTITUDE: 1.0,
    apm.MAVLINK_MSG_ID_VFR_HUD: 1.0,
    apm.MAVLINK_MSG_ID_WIND: 1.0,
    apm.MAVLINK_MSG_ID_WIND_COV: 1.0,
    apm.MAVLINK_MSG_ID_BATTERY_STATUS: 1.0,
    apm.MAVLINK_MSG_ID_SYS_STATUS: 1.0,
    apm.MAVLINK_MSG_ID_GPS_RAW_INT: 1.0,
    apm.MAVLINK_MSG_ID_SYSTEM_TIME: 1.0,
}
#: Parameters read by name: the pack's capacity (required), the fence and the airspeed range.
PARAMS_WANTED = (
    "BATT_CAPACITY",
    "FENCE_ENABLE",
    "FENCE_TYPE",
    "FENCE_RADIUS",
    "FENCE_ALT_MIN",
    "FENCE_ALT_MAX",
    "AIRSPEED_MIN",
    "AIRSPEED_MAX",
)
PARAMS_REQUIRED = ("BATT_CAPACITY",)
#: A PX4's parameters read by name, and the ArduPlane name of the same meaning they are kept
#: under as well (the fence, the band and the pack are then read the same way): the pack's
#: capacity (mAh), the geofence's largest distance from home and height above home (m, 0 = off),
#: the airspeed range (m/s) and the loiter radius PX4 flies a reposition with (m, negative:
#: counter-clockwise; kept as LOITER_RAD).
PX4_PARAMS = {
    "BAT1_CAPACITY": "BATT_CAPACITY",
    "GF_MAX_HOR_DIST": "FENCE_RADIUS",
    "GF_MAX_VER_DIST": "FENCE_ALT_MAX",
    "FW_AIRSPD_MIN": "AIRSPEED_MIN",
    "FW_AIRSPD_MAX": "AIRSPEED_MAX",
    "NAV_LOITER_RAD": "LOITER_RAD",
}
PX4_PARAMS_REQUIRED = ("BAT1_CAPACITY",)


class CommandRefused(PlanUplinkError):
    """The vehicle refused the setpoint commands of a plan (COMMAND_ACK result), or never
    acknowledged them."""

    def __init__(self, plan_id: int, result: int, text: str) -> None:
        RuntimeError.__init__(self, f"plan {plan_id}: {text}")
        self.plan_id = plan_id
        self.reason = result


@dataclass(frozen=True)
class Setpoint:
    """A GUIDED setpoint: loiter centre ``x``, ``y`` (m north, east of the station centre),
    ``radius`` m, clockwise unless ``ccw``, altitude ``h`` m MSL, airspeed ``V`` m/s; for plan
    ``plan_id`` at vehicle time ``t`` (UNIX s)."""

    x: float
    y: float
    radius: float
    ccw: bool
    h: float
    V: float
    plan_id: int
    t: float


def _fit_circle(x: np.ndarray, y: np.ndarray) -> tuple[float, float, float] | None:
    """Least-squares circle (Kasa) through the points: (cx, cy, R), or None if degenerate."""
    a = np.column_stack([2.0 * x, 2.0 * y, np.ones_like(x)])
    b = x * x + y * y
    try:
        sol, *_ = np.linalg.lstsq(a, b, rcond=None)
    except np.linalg.LinAlgError:
        return None
    cx, cy, c = (float(v) for v in sol)
    r2 = c + cx * cx + cy * cy
    if not (math.isfinite(r2) and r2 > 0.0):
        return None
    return cx, cy, math.sqrt(r2)


def setpoint_from_plan(
    plan: Trajectory,
    t_ref: float,
    *,
    fence_radius: float,
    home: tuple[float, float] = (0.0, 0.0),
    alt_band: tuple[float, float] = (-math.inf, math.inf),
    speed_band: tuple[float, float] = (0.0, math.inf),
    r_min: float = 50.0,
    previous: Setpoint | None = None,
    radius: float | None = None,
    ccw: bool | None = None,
) -> Setpoint:
    """The GUIDED setpoint of ``plan`` at vehicle time ``t_ref`` (UNIX s): the circle fitted to the
    planned positions within +-:data:`FIT_HALF_WINDOW_S` of it (turning the way the plan turns),
    the planned altitude and airspeed there; then kept inside the fence circle of
    ``fence_radius`` m about ``home`` (x, y m) less the margin (the radius shrunk to ``r_min`` m at
    least, then the centre moved towards home), the altitude inside ``alt_band`` (m MSL, less
    :data:`ALT_MARGIN`) and the airspeed inside ``speed_band`` (m/s).  With the ``previous``
    setpoint the centre and the radius move at most :data:`STEP_MAX_M` from it.  With ``radius``
    (m) and ``ccw`` the circle is that one (an autopilot that flies one loiter radius, PX4's
    NAV_LOITER_RAD): only its centre follows the plan, moved towards home to stay inside the fence."""
    fixed = radius is not None and math.isfinite(radius) and radius > 0.0
    ccw_fixed = bool(ccw) if fixed else None  # the fixed circle's direction (``ccw`` is reused below)
    t0, t1 = plan.t0, plan.t0 + plan.dt * plan.n_intervals
    tr = min(max(t_ref, t0), t1)
    times = np.clip(np.linspace(tr - FIT_HALF_WINDOW_S, tr + FIT_HALF_WINDOW_S, 31), t0, t1)
    refs = plan.references(times)
    xs, ys = refs[REFERENCE.x], refs[REFERENCE.y]
    here = plan.references(np.array([tr]))[:, 0]
    px, py = float(here[REFERENCE.x]), float(here[REFERENCE.y])
    psi = refs[REFERENCE.psi]
    turn = float(np.sum(np.arctan2(np.sin(np.diff(psi)), np.cos(np.diff(psi)))))  # > 0: right turn, clockwise
    hx, hy = home
    margin = max(FENCE_MARGIN, 0.05 * fence_radius)
    avail = fence_radius - margin
    fit = _fit_circle(xs, ys) if np.ptp(times) > 0 else None
    if fit is None or fit[2] > avail or not all(math.isfinite(v) for v in fit):
        cx, cy, r = hx, hy, math.hypot(px - hx, py - hy)  # nearly straight: about home at the planned distance
        ccw = False if fit is None else turn < 0.0
    else:
        cx, cy, r = fit
        ccw = turn < 0.0
    r = max(r, r_min)
    if ccw_fixed is not None:
        r = float(radius)  # type: ignore[arg-type]
    if previous is not None:
        step = math.hypot(cx - previous.x, cy - previous.y)
        if step > STEP_MAX_M:
            k = STEP_MAX_M / step
            cx, cy = previous.x + (cx - previous.x) * k, previous.y + (cy - previous.y) * k
        if ccw_fixed is None:
            r = min(max(r, previous.radius - STEP_MAX_M), previous.radius + STEP_MAX_M)
    d = math.hypot(cx - hx, cy - hy)
    if d + r > avail:
        if ccw_fixed is None:
            r = max(r_min, avail - d)
        if d + r > avail and d > 0.0:
            k = max(0.0, avail - r) / d
            cx, cy = hx + (cx - hx) * k, hy + (cy - hy) * k
    lo, hi = alt_band
    h = float(here[REFERENCE.h])
    if math.isfinite(lo) and math.isfinite(hi) and hi - lo > 2 * ALT_MARGIN:
        h = min(max(h, lo + ALT_MARGIN), hi - ALT_MARGIN)
    else:
        h = min(max(h, lo), hi)
    v = min(max(float(here[REFERENCE.V]), speed_band[0]), speed_band[1])
    if ccw_fixed is not None:
        ccw = ccw_fixed
    return Setpoint(cx, cy, r, ccw, h, v, int(plan.plan_id), float(t_ref))


@dataclass
class _Command:
    """A command in flight: the message, its name, the plan it serves, when and how often sent."""

    command: int
    msg: Any
    plan_id: int
    wall: float
    tries: int = 1


@dataclass
class StandardUplink:
    """A plan handed to the standard link (its setpoints go out as the plan advances)."""

    plan: Trajectory
    wall0: float
    chunks: list = field(default_factory=list)
    sent: int = 0
    resent: int = 0


class StandardLink:
    """The vehicle over standard MAVLink (module docstring).

    ``url``: ``tcp:HOST:PORT`` (ArduPilot SITL serves 5760), ``udpin:HOST:PORT`` or ``udpout:HOST:PORT``.
    ``params``: the vehicle's aircraft (the envelope, thrust estimate, the fallback altitude band);
    ``station``: the station kept (its centre is the frame's origin; its hard radius bounds the
    fence); ``take_control``: the link may change the mode (else it never does).
    """

    signing = False

    def __init__(
        self,
        url: str,
        *,
        params: AircraftParams,
        station: Station | None = None,
        recorder: Recorder | None = None,
        envelope: StateEnvelope | None = None,
        autopilot: str = "ardupilot",
        take_control: bool = False,
        lag_s: float = LAG_S,
        target_system: int = 1,
        target_component: int = 1,
        heartbeat_period_s: float = 1.0,
    ) -> None:
        if autopilot not in ("ardupilot", "px4"):
            raise ValueError(f"the standard link speaks ArduPlane's GUIDED and PX4's Hold, not {autopilot!r}")
        self.autopilot = autopilot
        self.px4 = autopilot == "px4"
        #: the mode the link guides in (the loop's "GUIDED"): ArduPlane's GUIDED, PX4's Hold
        self.guided_mode = "HOLD" if self.px4 else "GUIDED"
        self._params_wanted = tuple(PX4_PARAMS) if self.px4 else PARAMS_WANTED
        self._params_required = PX4_PARAMS_REQUIRED if self.px4 else PARAMS_REQUIRED
        self._cap_name = "BAT1_CAPACITY" if self.px4 else "BATT_CAPACITY"
        self._radius_warned = False
        self._reposition_wall = -math.inf  # when the link last sent a DO_REPOSITION (wall s)
        self.url = url
        self.p = params
        self.station = station or Station.of(params)
        self.recorder = recorder
        self.envelope = envelope or StateEnvelope.of(params, self.station.radius_hard)
        self.take_control = bool(take_control)
        self.lag_s = float(lag_s)
        self.target = (int(target_system), int(target_component))
        self.heartbeat_period_s = float(heartbeat_period_s)
        self._cv = threading.Condition()
        self._pump_lock = threading.Lock()
        self._send_lock = threading.Lock()
        self._closed = threading.Event()
        self.state: VehicleState | None = None
        self._history = StateHistory()
        self.heartbeat: Any = None
        self.heartbeat_wall: float | None = None
        self.params: dict[str, float] = {}
        self.drains_while_solving = False  # read between solves and in every wait (its setpoints go out then)
        self._msgs: dict[str, tuple[Any, float, float]] = {}  # type -> (message, wall, vehicle boot s when it arrived)
        self._boot_now = -math.inf  # the newest time_boot_ms heard, s
        self._boot_offset: float | None = None  # UNIX s at boot 0 (SYSTEM_TIME)
        self._fix = -1
        self.wind_reports = WindReports()  # the autopilot's WIND / WIND_COV (gcs_planner.wind_estimate)
        self._why = "no HEARTBEAT from the vehicle yet"
        self._why_logged: set[str] = set()
        self._events: collections.deque[EventRecord] = collections.deque(maxlen=1000)
        self._statustext: collections.deque[str] = collections.deque(maxlen=200)
        self._vehicle_time: float | None = None
        self._restarts = 0
        self._jumps = 0
        self.bad_frames = 0
        self.states_rejected = 0
        self.state_jumps = 0
        self.handler_errors = 0
        self.record_errors = 0
        self.frames_unrecorded = 0
        self.pump_cpu_s = 0.0
        self._breaches = 0  # fence or altitude-band exits seen in the states (the vehicle's own count is not standard)
        self._outside = False
        # guidance
        self._plans: list[Trajectory] = []
        self._node_key: tuple[int, int] | None = None
        self._sent: Setpoint | None = None  # the last setpoint commanded (all of it acknowledged or in flight)
        self._pending: dict[int, list[_Command]] = {}  # per command id, oldest first (acks name only the command)
        self._plan_results: dict[int, list[tuple[int, int]]] = {}  # plan id -> [(command, result)]
        self._commanded_plan = (
            0  # plan whose setpoint the vehicle flies (accepted last, or the same as the one accepted)
        )
        self._refused_since_sent = False  # a command of the setpoint sent last was refused or never acknowledged
        self._guiding = False
        self.command_stats: dict[str, int] = collections.Counter()
        self._acks_by_command: dict[int, Any] = {}
        self.link = open_link(
            url,
            source_system=GCS_SYSID,
            source_component=GCS_COMPID,
            peer_system=target_system,
            on_frame=self._on_frame,
            dialect=apm,
            bind_on_heartbeat=True,
        )
        self._hb_thread = threading.Thread(target=self._heartbeat_loop, name="gcs-heartbeat-std", daemon=True)
        self._hb_thread.start()

    # -- recording and events ---------------------------------------------------------------
    def _record(self, method: str, *args: Any, **kw: Any) -> None:
        if self.recorder is None:
            return
        try:
            getattr(self.recorder, method)(*args, **kw)
        except RecorderError as exc:
            self.record_errors += 1
            if self.record_errors <= 10:
                log.warning("recording failed (%s): %s", method, exc)

    def _on_frame(self, direction: str, raw: bytes, wall: float) -> None:
        t = self._vehicle_time
        if self.recorder is None:
            return
        if t is None:
            self.frames_unrecorded += 1
            return
        self._record("write_frame", "downlink" if direction == "rx" else "uplink", raw, t, int(wall * 1e9))

    def event(self, kind: str, text: str, severity: str = "info", t: float | None = None, **data: Any) -> EventRecord:
        """Record an event (and keep it for :meth:`events`); logged as a line too."""
        ev = EventRecord(kind=kind, text=text, severity=severity, data=data)
        with self._cv:
            self._events.append(ev)
            tv = t if t is not None else self._vehicle_time
        if tv is not None:
            self._record("write", EVENT_TOPIC, ev.as_dict(), tv)
        log.log(logging.WARNING if severity != "info" else logging.INFO, "%s: %s", kind, text)
        return ev

    def events(self) -> list[EventRecord]:
        with self._cv:
            return list(self._events)

    def statustexts(self) -> list[str]:
        with self._cv:
            return list(self._statustext)

    # -- sending ----------------------------------------------------------------------------
    def send(self, msg: Any) -> bytes:
        with self._send_lock:
            return self.link.send(msg)

    def _heartbeat_loop(self) -> None:
        while not self._closed.is_set():
            try:
                self.send(
                    apm.MAVLink_heartbeat_message(
                        apm.MAV_TYPE_GCS, apm.MAV_AUTOPILOT_INVALID, 0, 0, apm.MAV_STATE_ACTIVE, 3
                    )
                )
            except OSError as exc:
                log.debug("heartbeat not sent: %s", exc)
            if self._closed.wait(self.heartbeat_period_s):
                return

    def command_long(self, command: int, *params: float) -> None:
        p = list(params) + [0.0] * (7 - len(params))
        self.send(apm.MAVLink_command_long_message(*self.target, command, 0, *p))

    def set_message_interval(self, msg_id: int, interval_s: float) -> None:
        """Ask for ``msg_id`` every ``interval_s`` s (hale-dialect ids are skipped: a standard
        autopilot does not know them)."""
        if msg_id >= 54000:
            return
        self.command_long(apm.MAV_CMD_SET_MESSAGE_INTERVAL, float(msg_id), interval_s * 1e6)

    def set_mode(self, name: str) -> bool:
        """Command a mode by name, only with ``take_control``; without it say so and send
        nothing.  True if sent.  ArduPlane: its mode names.  PX4: the loop's GUIDED is Hold
        (AUTO.LOITER) and its LOITER AUTO.RTL (:data:`PX4_LOOP_MODES`), or PX4's names (HOLD,
        AUTO.RTL, ...): MAV_CMD_DO_SET_MODE with base mode MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
        param2 the main mode, param3 the sub mode."""
        if self.px4:
            if name in PX4_LOOP_MODES:
                main, sub = PX4_LOOP_MODES[name]
            elif name in PX4_MODE_NUMBERS:
                cm = PX4_MODE_NUMBERS[name]
                main, sub = (cm >> 16) & 0xFF, (cm >> 24) & 0xFF
            else:
                raise ValueError(f"no PX4 mode {name!r}")
            shown = px4_mode_name(px4_custom_mode(main, sub))
        else:
            shown = name
        if not self.take_control:
            self.event(
                "guidance", f"not commanding mode {shown}: the operator has control (no --take-control)", "warning"
            )
            return False
        if self.px4:
            self.command_long(
                apm.MAV_CMD_DO_SET_MODE, float(apm.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED), float(main), float(sub)
            )
        else:
            self.command_long(
                apm.MAV_CMD_DO_SET_MODE, float(apm.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED), float(MODE_NUMBERS[name])
            )
        self.event("guidance", f"commanding mode {shown} (--take-control)", "warning")
        return True

    # -- receiving --------------------------------------------------------------------------
    def pump(self, timeout: float = 0.0, max_frames: int = 5000) -> int:
        """Handle the frames waiting (after waiting up to ``timeout`` s for the first), then send
        the setpoints and retries due.  Returns the frames handled."""
        if self._closed.is_set():
            return 0
        with self._pump_lock:
            tic = time.thread_time()
            try:
                try:
                    batch = self.link.recv(timeout=timeout, max_datagrams=max_frames)
                except OSError as exc:
                    log.warning("link receive failed: %s", exc)
                    return 0
                for r in batch:
                    try:
                        self._handle(r.msg)
                    except BadTelemetry as exc:
                        self.bad_frames += 1
                        self._refuse(str(exc))
                    except Exception:  # a bug in a handler: say so, keep the link
                        self.handler_errors += 1
                        log.exception("bug while handling a %s message (link goes on)", r.msg.get_type())
                try:
                    self._guide()
                except Exception:
                    self.handler_errors += 1
                    log.exception("bug in the standard link's guidance (it goes on)")
                return len(batch)
            finally:
                self.pump_cpu_s += time.thread_time() - tic

    def _refuse(self, why: str) -> None:
        """A state not made or dropped: remember why (for the waits' one line), log each kind once."""
        self._why = why
        kind = why.split(":")[0]
        if kind not in self._why_logged:  # bad data is a warning; waiting for parts of the state (start-up) is not
            self._why_logged.add(kind)
            # mid-flight bad data is a warning line; before the first state the wait's one line says it
            bad = kind.startswith(("stale", "implausible")) and self.state is not None
            log.log(logging.WARNING if bad else logging.INFO, "standard link: %s", why)

    def _boot(self, ms: int) -> float:
        s = ms * 1e-3
        if s > self._boot_now:
            self._boot_now = s
        return s

    def _handle(self, m: Any) -> None:
        mid = m.get_msgId()
        name = m.get_type()
        now = time.monotonic()
        if mid == apm.MAVLINK_MSG_ID_HEARTBEAT:
            if m.type == apm.MAV_TYPE_GCS:
                return
            with self._cv:
                old = self.heartbeat
                self.heartbeat, self.heartbeat_wall = m, now
                self._cv.notify_all()
            if old is None:
                self.event(
                    "link", f"vehicle heartbeat: autopilot {m.autopilot}, mode {self._mode_name(m.custom_mode)}", "info"
                )
                if self._mode_name(m.custom_mode) != self.guided_mode:
                    self.event(
                        "guidance",
                        f"vehicle in {self._mode_name(m.custom_mode)}: waiting for the operator to switch to "
                        f"{self.guided_mode}" + ("" if not self.take_control else " (or --take-control commands it)"),
                        "warning",
                    )
            elif old.custom_mode != m.custom_mode:
                self._mode_changed(old.custom_mode, m.custom_mode)
            return
        if mid == apm.MAVLINK_MSG_ID_SYSTEM_TIME:
            boot = self._boot(m.time_boot_ms)
            t = m.time_unix_usec * 1e-6
            if PLAUSIBLE_TIME[0] <= t <= PLAUSIBLE_TIME[1]:
                off = t - boot
                if self._boot_offset is not None and abs(off - self._boot_offset) > 1.0:
                    with self._cv:
                        self._jumps += 1
                    self.event("clock-jump", f"vehicle clock jumped by {off - self._boot_offset:+.1f} s", "warning")
                self._boot_offset = off
        elif mid == apm.MAVLINK_MSG_ID_GPS_RAW_INT:
            self._fix = int(m.fix_type)
        elif mid == apm.MAVLINK_MSG_ID_PARAM_VALUE:
            pname = m.param_id if isinstance(m.param_id, str) else bytes(m.param_id).decode("ascii", "replace")
            pname = pname.rstrip("\x00")
            with self._cv:
                self.params[pname] = float(m.param_value)
                if self.px4 and pname in PX4_PARAMS:
                    self._px4_param(pname, float(m.param_value))
                self._cv.notify_all()
        elif mid == apm.MAVLINK_MSG_ID_COMMAND_ACK:
            self._on_ack(m)
        elif mid == apm.MAVLINK_MSG_ID_STATUSTEXT:
            text = (m.text if isinstance(m.text, str) else bytes(m.text).decode("utf-8", "replace")).rstrip("\x00")
            with self._cv:
                self._statustext.append(text)
            if self.px4 and "reposition is outside geofence" in text.lower():
                self._px4_reposition_refused(text)
            sev = (
                "error"
                if m.severity <= apm.MAV_SEVERITY_ERROR
                else "warning"
                if m.severity <= apm.MAV_SEVERITY_WARNING
                else "info"
            )
            self.event("statustext", text, sev, mav_severity=int(m.severity))
        elif mid in (apm.MAVLINK_MSG_ID_ATTITUDE, apm.MAVLINK_MSG_ID_GLOBAL_POSITION_INT):
            self._boot(m.time_boot_ms)
        elif mid in (apm.MAVLINK_MSG_ID_WIND, apm.MAVLINK_MSG_ID_WIND_COV):
            self._wind_report(m)
        if name in (
            "ATTITUDE",
            "VFR_HUD",
            "WIND",
            "WIND_COV",
            "BATTERY_STATUS",
            "SYS_STATUS",
            "GLOBAL_POSITION_INT",
            "HOME_POSITION",
        ):
            self._msgs[name] = (m, now, self._boot_now)
        if mid == apm.MAVLINK_MSG_ID_GLOBAL_POSITION_INT:
            st = self._make_state(m)
            if st is not None:
                self._accept(st)

    def _wind_report(self, m: Any) -> None:
        """Keep a WIND (ArduPilot: the direction it blows from, deg, and speed, m/s) or WIND_COV
        (PX4: north and east, m/s) report, stamped with the vehicle time of the newest boot time
        heard (neither message carries a UNIX time) at the latest position's altitude; none
        before the vehicle clock and a position are known (gcs_planner.wind_estimate)."""
        gpi = self._msgs.get("GLOBAL_POSITION_INT")
        if self._boot_offset is None or gpi is None or not math.isfinite(self._boot_now):
            return
        if m.get_msgId() == apm.MAVLINK_MSG_ID_WIND:
            north, east = (float(v) for v in components(m.speed, m.direction))
        else:
            north, east = float(m.wind_x), float(m.wind_y)
        if not self.wind_reports.add(self._boot_offset + self._boot_now, north, east, gpi[0].alt * 1e-3):
            if self.wind_reports.refuse():
                n = self.wind_reports.rejected
                self.event(
                    "telemetry", f"{m.get_type()} refused ({n} so far): not a wind ({north!r}, {east!r} m/s)", "warning"
                )

    def _px4_param(self, name: str, value: float) -> None:
        """Keep a PX4 parameter under its ArduPlane meaning too (:data:`PX4_PARAMS`); the fence
        is on where GF_MAX_HOR_DIST / GF_MAX_VER_DIST are positive (FENCE_TYPE bits 2 / 1)."""
        self.params[PX4_PARAMS[name]] = value
        pv = self.params
        bits = (2 if pv.get("GF_MAX_HOR_DIST", 0.0) > 0.0 else 0) | (1 if pv.get("GF_MAX_VER_DIST", 0.0) > 0.0 else 0)
        pv["FENCE_ENABLE"] = 1.0 if bits else 0.0
        pv["FENCE_TYPE"] = float(bits)

    def _px4_reposition_refused(self, text: str) -> None:
        """PX4's navigator drops a reposition outside its geofence with this STATUSTEXT only (the
        COMMAND_ACK comes from its commander, before): count the setpoint sent last refused, when
        this link sent a reposition in the last :data:`ACK_TIMEOUT_S` x :data:`MAX_TRIES` s (else
        it was someone else's)."""
        if time.monotonic() - self._reposition_wall > ACK_TIMEOUT_S * MAX_TRIES:
            return
        self.command_stats["refused"] += 1
        self._refused_since_sent = True
        pid = self._sent.plan_id if self._sent is not None else 0
        self._plan_results.setdefault(pid, []).append((apm.MAV_CMD_DO_REPOSITION, apm.MAV_RESULT_DENIED))
        self.event("command-ack", f"DO_REPOSITION for plan {pid}: dropped by the vehicle ({text})", "warning")

    def _mode_name(self, n: int) -> str:
        if self.px4:
            return px4_mode_name(n)
        return ARDUPLANE_MODES.get(int(n), str(n))

    def _mode_changed(self, old: int, new: int) -> None:
        a, b = self._mode_name(old), self._mode_name(new)
        g = self.guided_mode
        self.event("mode", f"mode {a} -> {b}", "info" if b == g else "warning")
        if a == g:
            dropped = sum(len(q) for q in self._pending.values())
            self.command_stats["dropped"] += dropped
            self._pending.clear()
            self._guiding = False
            self.event(
                "guidance",
                f"operator switched to {b}: guidance stopped (no setpoints until {g}"
                + (f"; {dropped} pending commands dropped)" if dropped else ")"),
                "warning",
                mode=b,
            )
        elif b == g:
            self._sent = None  # everything again
            self._node_key = None
            self.event("guidance", f"vehicle back in {g}: guidance resumes", "info")

    # -- the state --------------------------------------------------------------------------
    def why_no_state(self) -> str:
        """Why there is no usable state now (one line)."""
        if self.heartbeat is None:
            s = self.link.stats
            if s.rx_frames == 0 and (s.rx_bytes > 0 or s.rx_bad > 0):
                return (
                    f"no valid MAVLink from the vehicle: {s.rx_bytes} bytes received, {s.rx_bad} "
                    f"unparsable, no HEARTBEAT"
                )
            if s.rx_frames > 0:
                return f"{s.rx_frames} MAVLink frames but no vehicle HEARTBEAT (system {self.target[0]})"
            return "nothing received from the vehicle"
        if "GLOBAL_POSITION_INT" not in self._msgs:
            heard = sorted(self._msgs) or ["HEARTBEAT only"]
            return f"no GLOBAL_POSITION_INT from the vehicle (heard: {', '.join(heard)}): no position to plan from"
        return self._why

    def _make_state(self, gpi: Any) -> VehicleState | None:
        """The state of a GLOBAL_POSITION_INT, or None (the reason kept, :meth:`_refuse`)."""
        if self.heartbeat is None:
            self._refuse("no HEARTBEAT from the vehicle yet")
            return None
        if self._fix < 3:
            self._refuse(
                f"waiting for a 3D GPS fix (GPS_RAW_INT fix_type {self._fix if self._fix >= 0 else 'not heard'})"
            )
            return None
        if self._boot_offset is None:
            self._refuse("no vehicle clock yet (SYSTEM_TIME with a UNIX time in 2000-2100)")
            return None
        cap = self.params.get("BATT_CAPACITY")
        if cap is None or not (math.isfinite(cap) and cap > 0):
            self._refuse(f"pack capacity unknown: {self._cap_name} not read (or not positive)")
            return None
        boot = gpi.time_boot_ms * 1e-3
        if self._boot_now - boot > MAX_AGE_S:
            self.states_rejected += 1
            self._refuse(
                f"stale position: GLOBAL_POSITION_INT at boot {boot:.1f} s, {self._boot_now - boot:.1f} s behind the "
                f"vehicle's clock (more than {MAX_AGE_S:g} s): not planning from it"
            )
            return None
        parts = {}
        for name, max_age in (("ATTITUDE", MAX_AGE_S), ("VFR_HUD", MAX_AGE_S)):
            got = self._msgs.get(name)
            if got is None:
                self._refuse(f"no {name} yet: no {'attitude' if name == 'ATTITUDE' else 'airspeed'} to plan from")
                return None
            m, _, at = got
            age = boot - (m.time_boot_ms * 1e-3 if name == "ATTITUDE" else at)
            if abs(age) > max_age:
                self.states_rejected += 1
                self._refuse(
                    f"stale {name}: {abs(age):.1f} s from the position (more than {max_age:g} s): not planning from it"
                )
                return None
            parts[name] = m
        batt = self._msgs.get("BATTERY_STATUS") or self._msgs.get("SYS_STATUS")
        if batt is None:
            self._refuse("no BATTERY_STATUS or SYS_STATUS yet: no battery energy")
            return None
        if boot - batt[2] > BATTERY_MAX_AGE_S:
            self.states_rejected += 1
            self._refuse(f"stale battery: {boot - batt[2]:.1f} s old (more than {BATTERY_MAX_AGE_S:g} s)")
            return None
        e = self._energy(cap)
        if e is None:
            return None
        att, vfr = parts["ATTITUDE"], parts["VFR_HUD"]
        site = self.p.site
        lat, lon = gpi.lat * 1e-7, gpi.lon * 1e-7
        if not (-90.0 <= lat <= 90.0 and -180.0 <= lon <= 180.0):
            self.states_rejected += 1
            raise BadTelemetry(f"implausible position: lat {lat:.7f}, lon {lon:.7f}")
        x, y = (float(v) for v in latlon_to_ne(site.latitude_deg, site.longitude_deg, lat, lon))
        h = gpi.alt * 1e-3
        v = float(vfr.airspeed)
        wind, wcov = self._msgs.get("WIND"), self._msgs.get("WIND_COV")
        if wind is not None and math.isfinite(wind[0].speed_z):
            w_up = float(wind[0].speed_z)
        elif wcov is not None and math.isfinite(wcov[0].wind_z):
            w_up = -float(wcov[0].wind_z)  # WIND_COV's z is down
        else:
            w_up = 0.0
        climb = -gpi.vz * 0.01 - w_up
        gamma = math.asin(max(-1.0, min(1.0, climb / v))) if v > 0.1 else 0.0
        psi = float(att.yaw) % (2.0 * math.pi) if math.isfinite(att.yaw) else float("nan")
        thrust = max(0.0, min(100.0, float(vfr.throttle))) / 100.0 * self.p.limits.thrust_max
        values = (x, y, h, v, gamma, psi, e, float(att.pitch), float(att.roll))
        if not all(math.isfinite(q) for q in values):
            self.states_rejected += 1
            raise BadTelemetry(
                "implausible state: a value is not finite (NaN or inf in GLOBAL_POSITION_INT, ATTITUDE, "
                "VFR_HUD or the battery)"
            )
        mode = self._mode_name(self.heartbeat.custom_mode)
        st = VehicleState(
            t=self._boot_offset + boot,
            x=x,
            y=y,
            h=h,
            V=v,
            gamma=gamma,
            psi=psi,
            E=e,
            thrust=thrust,
            alpha=float(att.pitch) - gamma,
            bank=float(att.roll),
            mode=mode,
            plan_id=self._commanded_plan if mode == self.guided_mode else 0,
            breaches=self._breaches,
            time_boot=boot,
        )
        try:
            self.envelope.check(st)
        except BadTelemetry as exc:
            self.states_rejected += 1
            raise BadTelemetry(f"implausible state: {str(exc).replace('HALE_STATE ', '')}") from None
        prev = self.state
        if prev is not None and st.time_boot >= prev.time_boot:
            try:
                self.envelope.check_step(prev, st)
            except BadTelemetry as exc:
                self.state_jumps += 1
                raise BadTelemetry(f"implausible jump: {str(exc).replace('HALE_STATE ', '')}") from None
        return st

    def _energy(self, cap_mah: float) -> float | None:
        """Battery energy, J (module docstring), or None (the reason kept)."""
        bs = self._msgs.get("BATTERY_STATUS")
        ss = self._msgs.get("SYS_STATUS")
        volts = None
        consumed = None
        remaining = None
        if bs is not None:
            m = bs[0]
            if m.voltages[0] not in (65535, 0):
                volts = m.voltages[0] * 1e-3
            consumed = m.current_consumed if m.current_consumed >= 0 else None
            remaining = m.battery_remaining if m.battery_remaining >= 0 else None
        if volts is None and ss is not None and ss[0].voltage_battery not in (65535, 0):
            volts = ss[0].voltage_battery * 1e-3
        if remaining is None and ss is not None and ss[0].battery_remaining >= 0:
            remaining = ss[0].battery_remaining
        if volts is None:
            self._refuse(
                "no battery voltage (BATTERY_STATUS voltages[0] / SYS_STATUS voltage_battery unknown): no energy"
            )
            return None
        if consumed is not None:
            charge_mah = max(0.0, cap_mah - consumed)
        elif remaining is not None:
            charge_mah = cap_mah * remaining / 100.0
        else:
            self._refuse("no charge reading (BATTERY_STATUS current_consumed and battery_remaining unknown): no energy")
            return None
        return volts * charge_mah * 3.6

    def _accept(self, st: VehicleState) -> None:
        with self._cv:
            prev = self.state
            if prev is not None and st.time_boot + 1e-6 < prev.time_boot:
                self._restarts += 1
            self.state = st
            self._history.add(int(round(st.t * 1e6)), st)
            self._vehicle_time = st.t
            self._why = "ok"
            self._cv.notify_all()
        self._record("write", STATE_TOPIC, st.as_dict(), st.t)
        gpi = self._msgs["GLOBAL_POSITION_INT"][0]
        self._record("write_location", gpi.lat * 1e-7, gpi.lon * 1e-7, gpi.alt * 1e-3, st.t, frame_id="wgs84")
        if prev is not None and st.time_boot + 1e-6 < prev.time_boot:
            self.event(
                "vehicle-restart",
                f"vehicle restarted (boot time {prev.time_boot:.1f} s -> {st.time_boot:.1f} s)",
                "warning",
            )
        fence, band = self._fence(), self._alt_band(fence_only=True)
        out = math.hypot(st.x - fence[1][0], st.y - fence[1][1]) > fence[0] or not (band[0] <= st.h <= band[1])
        if out and not self._outside:
            self._breaches += 1
        self._outside = out

    # -- the loop's surface -----------------------------------------------------------------
    @property
    def discontinuities(self) -> int:
        with self._cv:
            return self._restarts + self._jumps

    @property
    def restarts(self) -> int:
        with self._cv:
            return self._restarts

    @property
    def n_states(self) -> int:
        with self._cv:
            return self._history.n_states

    @property
    def flight_stats(self) -> dict[str, float | int]:
        with self._cv:
            h = self._history
            return {"plans_flown": h.plans_flown, "failsafe_s": h.failsafe_s, "failsafe_share": h.failsafe_share}

    @property
    def max_radius(self) -> float:
        with self._cv:
            return self._history.max_radius

    @property
    def security_stats(self) -> dict[str, int]:
        s = self.link.stats
        return {
            "rx_dropped_foreign": s.rx_dropped_foreign + s.rx_foreign + s.rx_before_bind,
            "rx_bad_signature": 0,
            "states_rejected": self.states_rejected,
            "state_jumps": self.state_jumps,
            "rebinds": 0,
        }

    def refusals(self) -> dict[str, int]:
        """:attr:`security_stats` (the summary's counters)."""
        return self.security_stats

    def state_at(self, t: float) -> VehicleState | None:
        with self._cv:
            return self._history.at(t)

    def wait_for(self, predicate: Callable[[], bool], timeout_s: float, what: str) -> None:
        """Block until ``predicate()`` holds (pumping); LinkTimeout after ``timeout_s`` wall s."""
        deadline = time.monotonic() + timeout_s
        while True:
            with self._cv:
                if predicate():
                    return
            left = deadline - time.monotonic()
            if left <= 0:
                raise LinkTimeout(f"timed out after {timeout_s:.1f} s waiting for {what}")
            if self._pump_lock.locked():
                with self._cv:
                    self._cv.wait(min(left, 0.05))
            else:
                self.pump(min(left, 0.05))

    def wait_heartbeat(self, timeout_s: float = 30.0) -> Any:
        """The vehicle's first HEARTBEAT; then the telemetry is asked for and the parameters read."""
        try:
            self.wait_for(lambda: self.heartbeat is not None, timeout_s, "the vehicle's heartbeat")
        except LinkTimeout:
            raise LinkTimeout(f"no vehicle HEARTBEAT within {timeout_s:.0f} s: {self.why_no_state()}") from None
        for mid, iv in STREAMS_S.items():
            self.set_message_interval(mid, iv)
        self.command_long(apm.MAV_CMD_REQUEST_MESSAGE, float(apm.MAVLINK_MSG_ID_HOME_POSITION))
        return self.heartbeat

    def fetch_params(self, timeout_s: float = 5.0) -> dict[str, float]:
        """The parameters of :data:`PARAMS_WANTED`, read by name (a full list of ArduPlane's
        thousand is not needed); asked again every second; recorded on /params."""
        deadline = time.monotonic() + timeout_s
        wanted, required = self._params_wanted, self._params_required
        while time.monotonic() < deadline:
            for name in wanted:
                if name not in self.params:
                    self.send(apm.MAVLink_param_request_read_message(*self.target, name.encode("ascii"), -1))
            try:
                self.wait_for(
                    lambda: all(n in self.params for n in wanted),
                    min(1.0, max(0.0, deadline - time.monotonic())),
                    "the parameters",
                )
                break
            except LinkTimeout:
                if all(n in self.params for n in required) and time.monotonic() > deadline - timeout_s + 2.0:
                    break
        missing = [n for n in required if n not in self.params]
        if missing:
            self._refuse(f"pack capacity unknown: {', '.join(missing)} not answered")
        with self._cv:
            params = dict(self.params)
        if self._vehicle_time is not None:
            self._record("write", PARAMS_TOPIC, params, self._vehicle_time)
        return params

    def wait_state(self, after: float | None = None, timeout_s: float = 30.0) -> VehicleState:
        """The first state with vehicle time >= ``after`` (any if None); LinkTimeout saying why
        there is none (:meth:`why_no_state`)."""

        def ok() -> bool:
            return self.state is not None and (after is None or self.state.t >= after - 1e-6)

        try:
            self.wait_for(ok, timeout_s, "vehicle state")
        except LinkTimeout:
            raise LinkTimeout(f"no usable vehicle state within {timeout_s:.0f} s: {self.why_no_state()}") from None
        with self._cv:
            st = self.state
        assert st is not None
        return st

    # -- guidance ---------------------------------------------------------------------------
    def _fence(self) -> tuple[float, tuple[float, float]]:
        """(radius m, centre (x, y) m) of the fence kept: FENCE_RADIUS about home when the
        vehicle's circle fence is on, never beyond the station's hard radius."""
        r = float(self.station.radius_hard)
        pv = self.params
        on = pv.get("FENCE_ENABLE", 1.0) >= 1.0 and int(pv.get("FENCE_TYPE", 2.0)) & 2
        if on and pv.get("FENCE_RADIUS", 0.0) > 0.0:
            r = min(r, float(pv["FENCE_RADIUS"]))
        home = (0.0, 0.0)
        hp = self._msgs.get("HOME_POSITION")
        if hp is not None:
            site = self.p.site
            hx, hy = latlon_to_ne(site.latitude_deg, site.longitude_deg, hp[0].latitude * 1e-7, hp[0].longitude * 1e-7)
            if math.isfinite(hx) and math.isfinite(hy) and math.hypot(hx, hy) < 1e5:
                home = (float(hx), float(hy))
        return r, home

    def _alt_band(self, fence_only: bool = False) -> tuple[float, float]:
        """(lo, hi) m MSL: the aircraft's h_min .. h_max (``fence_only``: unbounded) within
        FENCE_ALT_MIN / MAX above home (home's altitude: GLOBAL_POSITION_INT alt - relative_alt)
        when those fences are on."""
        lim = self.p.limits
        lo, hi = (-math.inf, math.inf) if fence_only else (lim.h_min, lim.h_max)
        pv = self.params
        gpi = self._msgs.get("GLOBAL_POSITION_INT")
        home_alt = (gpi[0].alt - gpi[0].relative_alt) * 1e-3 if gpi is not None else 0.0
        on = pv.get("FENCE_ENABLE", 0.0) >= 1.0
        bits = int(pv.get("FENCE_TYPE", 0.0))
        if on and bits & 8 and "FENCE_ALT_MIN" in pv:
            lo = max(lo, home_alt + pv["FENCE_ALT_MIN"])
        if on and bits & 1 and "FENCE_ALT_MAX" in pv:
            hi = min(hi, home_alt + pv["FENCE_ALT_MAX"])
        return lo, hi

    def _speed_band(self) -> tuple[float, float]:
        """(lo, hi) m/s: the vehicle's AIRSPEED_MIN .. AIRSPEED_MAX when it has them, within the
        aircraft's airspeed range (``limits.airspeed_min`` / ``airspeed_max``) where it has one."""
        pv, lim = self.params, self.p.limits
        return (
            max(pv.get("AIRSPEED_MIN", 0.0), lim.airspeed_min),
            min(pv.get("AIRSPEED_MAX", math.inf), lim.airspeed_max or math.inf),
        )

    def _plan_at(self, t: float) -> Trajectory | None:
        best = None
        for p in self._plans:
            if p.t0 <= t + 1e-9:
                best = p
        return best

    def _fresh(self) -> bool:
        st = self.state
        return st is not None and self._boot_now - st.time_boot <= MAX_AGE_S

    def _guide(self) -> None:
        """Send the setpoint of the node ahead when due, and the retries (module docstring)."""
        self._retry()
        hb, st = self.heartbeat, self.state
        if hb is None or st is None or not self._plans or self._mode_name(hb.custom_mode) != self.guided_mode:
            return
        if not self._fresh():
            if self._guiding:
                self._guiding = False
                self.event("guidance", f"guidance paused: {self._why}", "warning")
            return
        now = st.t + max(0.0, self._boot_now - st.time_boot)
        t_ref = now + self.lag_s
        plan = self._plan_at(t_ref)
        if plan is None:
            return
        node = int(math.floor((t_ref - plan.t0) / plan.dt + 1e-9))
        key = (int(plan.plan_id), node)
        if key == self._node_key:
            return
        self._node_key = key
        if not self._guiding:
            self._guiding = True
        fence_r, home = self._fence()
        lim = self.p.limits
        r_min = max(50.0, 0.9 * st.V**2 / (self.p.atmosphere.g * math.tan(max(lim.bank_max, 1e-3))))
        radius, ccw = self._fixed_loiter()
        sp = setpoint_from_plan(
            plan,
            t_ref,
            fence_radius=fence_r,
            home=home,
            alt_band=self._alt_band(),
            speed_band=self._speed_band(),
            r_min=r_min,
            previous=self._sent,
            radius=radius,
            ccw=ccw,
        )
        self._command_setpoint(sp)

    def _fixed_loiter(self) -> tuple[float | None, bool | None]:
        """PX4 flies a reposition on its NAV_LOITER_RAD circle whatever param3 says (its
        navigator reads no radius from DO_REPOSITION): (radius m, counter-clockwise) of that
        parameter, so the circles planned are the ones flown; (None, None) for ArduPlane, or
        when a PX4 did not give it (then the plan's radius is sent, said once)."""
        if not self.px4:
            return None, None
        lr = self.params.get("NAV_LOITER_RAD")
        if lr is None or not math.isfinite(lr) or abs(lr) < 1.0:
            if not self._radius_warned:
                self._radius_warned = True
                self.event(
                    "guidance",
                    "NAV_LOITER_RAD not read: the planned radius is sent in DO_REPOSITION param3, which PX4 "
                    "ignores (it flies NAV_LOITER_RAD)",
                    "warning",
                )
            return None, None
        return abs(float(lr)), lr < 0.0

    def _command_setpoint(self, sp: Setpoint) -> None:
        """Send what of ``sp`` differs from the setpoint commanded beyond the dead bands.  When
        nothing does and that setpoint is held (every command of it ACCEPTED, none in flight),
        the vehicle flies ``sp``'s plan from now on: it becomes the commanded plan."""
        old = self._sent
        sent = self.command_stats["sent"]
        site = self.p.site
        if self.px4:
            self._command_setpoint_px4(sp, old)
        elif (
            old is None
            or math.hypot(sp.x - old.x, sp.y - old.y) > DEAD_BAND["centre"]
            or abs(sp.radius - old.radius) > DEAD_BAND["radius"]
            or sp.ccw != old.ccw
            or abs(sp.h - old.h) > DEAD_BAND["altitude"]
        ):
            lat, lon = ne_to_latlon(site.latitude_deg, site.longitude_deg, sp.x, sp.y)
            self._send_command(
                apm.MAV_CMD_DO_REPOSITION,
                sp.plan_id,
                apm.MAV_FRAME_GLOBAL,
                -1.0,
                0.0,
                sp.radius,
                1.0 if sp.ccw else 0.0,
                int(round(float(lat) * 1e7)),
                int(round(float(lon) * 1e7)),
                sp.h,
            )
        if not self.px4 and (old is None or abs(sp.V - old.V) > DEAD_BAND["speed"]):
            self._send_command(
                MAV_CMD_GUIDED_CHANGE_SPEED,
                sp.plan_id,
                apm.MAV_FRAME_GLOBAL,
                float(apm.SPEED_TYPE_AIRSPEED),
                sp.V,
                0.0,
                0.0,
                0,
                0,
                0.0,
            )
        if not self.px4 and (old is None or abs(sp.h - old.h) > DEAD_BAND["altitude"]):
            self._send_command(
                MAV_CMD_GUIDED_CHANGE_ALTITUDE, sp.plan_id, apm.MAV_FRAME_GLOBAL, 0.0, 0.0, 0.0, 0.0, 0, 0, sp.h
            )
        if self.command_stats["sent"] > sent:
            self._refused_since_sent = False
        elif not self._pending and not self._refused_since_sent and self._commanded_plan:
            self._commanded_plan = sp.plan_id
        self._sent = sp

    def _command_setpoint_px4(self, sp: Setpoint, old: Setpoint | None) -> None:
        """PX4's commands of ``sp`` (what changed beyond the dead bands): COMMAND_INT
        MAV_CMD_DO_REPOSITION (param1 -1: ground speed unchanged; param2 0: no mode change;
        param3 the radius, m; param4 NaN: no yaw; x/y the centre degE7, z the altitude m MSL,
        frame GLOBAL) and MAV_CMD_DO_CHANGE_SPEED (param1 0: airspeed; param2 m/s; param3 -1:
        throttle unchanged)."""
        site = self.p.site
        if (
            old is None
            or math.hypot(sp.x - old.x, sp.y - old.y) > DEAD_BAND["centre"]
            or abs(sp.radius - old.radius) > DEAD_BAND["radius"]
            or abs(sp.h - old.h) > DEAD_BAND["altitude"]
        ):
            lat, lon = ne_to_latlon(site.latitude_deg, site.longitude_deg, sp.x, sp.y)
            self._send_command(
                apm.MAV_CMD_DO_REPOSITION,
                sp.plan_id,
                apm.MAV_FRAME_GLOBAL,
                -1.0,
                0.0,
                sp.radius,
                math.nan,
                int(round(float(lat) * 1e7)),
                int(round(float(lon) * 1e7)),
                sp.h,
            )
        if old is None or abs(sp.V - old.V) > DEAD_BAND["speed"]:
            self._send_command(
                apm.MAV_CMD_DO_CHANGE_SPEED,
                sp.plan_id,
                apm.MAV_FRAME_GLOBAL,
                float(apm.SPEED_TYPE_AIRSPEED),
                sp.V,
                -1.0,
                0.0,
                0,
                0,
                0.0,
            )

    def _ack_taken(self, cmd: int, res: int) -> bool:
        """Whether an answer means the vehicle took the command: ACCEPTED; from a PX4 also
        UNSUPPORTED to a DO_REPOSITION (the link never sets its mode-change flag, and PX4's
        commander answers every such reposition UNSUPPORTED while its navigator flies it in Hold)."""
        if res == apm.MAV_RESULT_ACCEPTED:
            return True
        return self.px4 and cmd == apm.MAV_CMD_DO_REPOSITION and res == apm.MAV_RESULT_UNSUPPORTED

    def _send_command(
        self,
        command: int,
        plan_id: int,
        frame: int,
        p1: float,
        p2: float,
        p3: float,
        p4: float,
        x: int,
        y: int,
        z: float,
    ) -> None:
        msg = apm.MAVLink_command_int_message(*self.target, frame, command, 0, 0, p1, p2, p3, p4, x, y, float(z))
        if command == apm.MAV_CMD_DO_REPOSITION:
            self._reposition_wall = time.monotonic()
        self._pending.setdefault(command, []).append(_Command(command, msg, plan_id, time.monotonic()))
        self.command_stats["sent"] += 1
        self.send(msg)

    def _retry(self) -> None:
        """Send the newest command of each kind again when its ack is late; the older ones of
        its kind are then superseded (counted; an ack for one is taken as the newest's)."""
        now = time.monotonic()
        for cmd, queue in list(self._pending.items()):
            c = queue[-1]
            if now - c.wall < ACK_TIMEOUT_S:
                continue
            if len(queue) > 1:
                self.command_stats["superseded"] += len(queue) - 1
                del queue[:-1]
            if c.tries >= MAX_TRIES:
                del self._pending[cmd]
                self.command_stats["unacknowledged"] += 1
                self._refused_since_sent = True
                self._plan_results.setdefault(c.plan_id, []).append((cmd, -1))
                self.event(
                    "command-ack",
                    f"{COMMAND_NAMES.get(cmd, cmd)}: no COMMAND_ACK after {MAX_TRIES} tries",
                    "error",
                    command=cmd,
                    plan_id=c.plan_id,
                )
                continue
            c.tries += 1
            c.wall = now
            self.command_stats["resent"] += 1
            self.send(c.msg)

    def _on_ack(self, m: Any) -> None:
        cmd, res = int(m.command), int(m.result)
        name = COMMAND_NAMES.get(cmd, str(cmd))
        rname = RESULT_NAMES.get(res, str(res))
        queue = self._pending.get(cmd)
        c = queue.pop(0) if queue else None
        if queue is not None and not queue:
            del self._pending[cmd]
        self._acks_by_command[cmd] = m
        if c is None:
            if cmd in (
                apm.MAV_CMD_DO_REPOSITION,
                MAV_CMD_GUIDED_CHANGE_SPEED,
                MAV_CMD_GUIDED_CHANGE_ALTITUDE,
                apm.MAV_CMD_DO_CHANGE_SPEED,
            ):
                self.command_stats["acks_unexpected"] += 1
            elif res != apm.MAV_RESULT_ACCEPTED:  # a stream rate or a request: the data may come anyway
                self.event("command-ack", f"{name}: {rname}", "info", command=cmd, result=res)
            return
        self.command_stats["acknowledged"] += 1
        taken = self._ack_taken(cmd, res)
        self._plan_results.setdefault(c.plan_id, []).append((cmd, apm.MAV_RESULT_ACCEPTED if taken else res))
        if taken:
            self.command_stats["accepted"] += 1
            note = ""
            if res != apm.MAV_RESULT_ACCEPTED:
                self.command_stats["accepted_unsupported"] += 1
                note = (
                    " (PX4's commander answers so to a reposition without the mode-change flag; "
                    "in Hold its navigator flies it)"
                )
            self._commanded_plan = c.plan_id
            self.event(
                "command-ack",
                f"{name} for plan {c.plan_id}: {rname}{note}",
                "info",
                command=cmd,
                result=res,
                plan_id=c.plan_id,
            )
        else:
            self.command_stats["refused"] += 1
            self._refused_since_sent = True
            texts = self.statustexts()
            self.event(
                "command-ack",
                f"{name} for plan {c.plan_id}: {rname}" + (f" ({texts[-1]})" if texts else ""),
                "warning",
                command=cmd,
                result=res,
                plan_id=c.plan_id,
            )

    # -- plans ------------------------------------------------------------------------------
    def start_plan(self, plan: Trajectory) -> StandardUplink:
        """Take ``plan`` as the horizon to command from its t0 on (it supersedes the plans
        starting at or after its t0); its setpoints go out as the reference instant reaches
        its nodes."""
        keep = [p for p in self._plans if p.t0 < plan.t0 - 1e-9][-2:]
        self._plans = keep + [plan]
        self._plan_results.pop(int(plan.plan_id), None)
        self.command_stats["plans"] += 1
        return StandardUplink(plan, time.monotonic())

    def finish_plan(
        self, up: StandardUplink, *, ack_timeout_s: float = ACK_TIMEOUT_S, max_rounds: int = MAX_TRIES
    ) -> UplinkReport:
        """Wait until the setpoint commands sent for ``up.plan`` so far are acknowledged (at most
        ``ack_timeout_s`` x ``max_rounds`` + 1 wall s); raise :class:`CommandRefused` when the
        vehicle refused them all or acknowledged none.  Not in GUIDED (nothing commanded):
        returns at once."""
        pid = int(up.plan.plan_id)

        def settled() -> bool:
            return not any(c.plan_id == pid for q in self._pending.values() for c in q)

        try:
            self.wait_for(settled, ack_timeout_s * max_rounds + 1.0, f"the acknowledgements of plan {pid}")
        except LinkTimeout:
            pass
        results = self._plan_results.get(pid, [])
        report = UplinkReport(pid, len(results), 0, 1, time.monotonic() - up.wall0)
        if not results or any(r == apm.MAV_RESULT_ACCEPTED for _, r in results):
            return report
        cmd, res = results[-1]
        what = "no COMMAND_ACK" if res < 0 else RESULT_NAMES.get(res, str(res))
        raise CommandRefused(pid, res, f"{COMMAND_NAMES.get(cmd, cmd)} refused by the vehicle: {what}")

    def send_plan(self, plan: Trajectory, **kw: Any) -> UplinkReport:
        """Take ``plan`` and, if it is in force now, command its setpoint and wait for the acks."""
        up = self.start_plan(plan)
        self._node_key = None
        with self._pump_lock:
            self._guide()
        return self.finish_plan(up, **kw)

    def send_forecast(self, summary: dict[str, Any]) -> bool:
        """A stock autopilot has no place for the ground station's night forecast: False."""
        return False

    # -- lifetime ---------------------------------------------------------------------------
    def settle(self, timeout_s: float = 2.0) -> None:
        """Wait up to ``timeout_s`` wall s for the acknowledgements of the commands in flight
        (retrying as usual), so a run's counts end with every command answered or given up."""
        try:
            self.wait_for(lambda: not self._pending, timeout_s, "the last acknowledgements")
        except LinkTimeout:
            pass

    def close(self) -> None:
        if not self._closed.is_set() and self._pending:
            self.settle()
        self._closed.set()
        if self._hb_thread.is_alive() and threading.current_thread() is not self._hb_thread:
            self._hb_thread.join(timeout=2.0)
        with self._pump_lock, self._send_lock:
            self.link.close()

    def __enter__(self) -> "StandardLink":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def detect_autopilot(url: str, timeout_s: float = 10.0, hale_wait_s: float = 2.5, *, hale: bool = True) -> str:
    """Which link the vehicle at ``url`` needs: ``"hale"`` when it sends the hale dialect
    (HALE_STATE, ids 54000-54099) within ``hale_wait_s`` of its first HEARTBEAT, else from the
    HEARTBEAT's autopilot: ``"ardupilot"`` (MAV_AUTOPILOT_ARDUPILOTMEGA) or ``"px4"``.
    ``hale=False``: from the HEARTBEAT alone (``ardupilot`` or ``px4``).  LinkTimeout without a
    vehicle HEARTBEAT in ``timeout_s`` wall s.  The probe's socket is
    closed before it returns (the link opens its own)."""
    lk = open_link(url, source_system=GCS_SYSID, source_component=GCS_COMPID, dialect=apm)
    try:
        deadline = time.monotonic() + timeout_s
        hb = None
        hb_wall = 0.0
        while True:
            now = time.monotonic()
            if hb is None and now > deadline:
                raise LinkTimeout(f"no vehicle HEARTBEAT at {url} within {timeout_s:.0f} s")
            if hb is not None and now - hb_wall > hale_wait_s:
                break
            for r in lk.recv(timeout=0.1):
                if r.msg.get_msgId() == apm.MAVLINK_MSG_ID_HEARTBEAT and r.msg.type != apm.MAV_TYPE_GCS and hb is None:
                    hb, hb_wall = r.msg, time.monotonic()
            if hb is not None and not hale:
                break
            if lk.stats.rx_unknown and hb is not None:  # the hale dialect's ids are unknown to ardupilotmega
                return "hale"
        if hb.autopilot == apm.MAV_AUTOPILOT_PX4:
            return "px4"
        return "ardupilot"
    finally:
        lk.close()

"""``sitl-aircraft --protocol ardupilot``: the HALE physics answering only standard MAVLink, as
ArduPlane does (docs/gcs_compat.md, "The standard protocol").

What changes against the hale protocol (:mod:`.service`, :mod:`.telemetry`):

* No HALE_STATE, no HALE_PLAN_CHUNK (frames of the hale dialect are ignored, as ArduPlane would:
  it does not know them), no NAMED_VALUE_FLOAT forecast.  The lockstep clock is not offered
  (ArduPlane has none): paced or free-run only.
* Modes by ArduPlane's numbers: GUIDED 15, LOITER 12, RTL 11 (SET_MODE, MAV_CMD_DO_SET_MODE);
  others (MANUAL, FBWA, AUTO, ...) are refused with MAV_RESULT_DENIED and a STATUSTEXT (this
  SITL has no pilot inputs or missions).  LOITER and RTL fly the minimum-power orbit about the
  station centre (= home) at the altitude where they were entered.
* GUIDED flies the loiter target (:class:`GuidedTarget`): a circle of ``radius`` m about
  a point at altitude ``h`` m MSL at airspeed ``V`` m/s, flown with the vehicle's own orbit law
  (:func:`sitl_aircraft.guidance.orbit_controls` about the target point, the trim of that
  circle as feed-forward).  The vehicle starts in GUIDED on the LOITER orbit (as if an operator
  had just put it there); entering GUIDED again resumes the last target (ArduPlane would loiter
  about the current position: for a 3 km circle that would leave the station).
* Commands that move a GUIDED plane, each answered with COMMAND_ACK as ArduPlane answers them:

  - COMMAND_INT ``MAV_CMD_DO_REPOSITION`` (192): x/y lat/lon degE7, z altitude m (frame GLOBAL or
    GLOBAL_INT: MSL; GLOBAL_RELATIVE_ALT(_INT): above home, which is at 0 m MSL here), param3 the
    loiter radius m (> 0; 0 or NaN keeps the radius and direction), param4 the direction (0 or NaN
    clockwise, else counter-clockwise).  Not in GUIDED: FAILED, unless param2 has
    MAV_DO_REPOSITION_FLAGS_CHANGE_MODE (then GUIDED is entered).  DENIED: a position not finite
    or not on the globe, more than 1000 km from home, an unsupported frame.  A radius below the
    smallest steady circle of the aircraft at that altitude is flown at that smallest radius.
  - ``MAV_CMD_GUIDED_CHANGE_SPEED`` (43000, COMMAND_INT or COMMAND_LONG): param1 speed type
    (0 airspeed; others DENIED), param2 m/s within the trim solver's speed range, 5-100 m/s and
    the aircraft's airspeed range (``limits.airspeed_min`` .. ``airspeed_max``, ArduPlane's
    AIRSPEED_MIN .. AIRSPEED_MAX) where it has one (else DENIED, as ArduPlane).  Not in
    GUIDED: FAILED.  A speed the aircraft cannot hold level at the target altitude and radius is
    flown at the slowest steady speed there.
  - ``MAV_CMD_GUIDED_CHANGE_ALTITUDE`` (43001, COMMAND_INT): z m in frame GLOBAL (MSL) or
    GLOBAL_RELATIVE_ALT (above home); 0 and -1 DENIED (as ArduPlane), other frames DENIED.  Not in
    GUIDED: FAILED.
* Telemetry: the hale vehicle's standard streams (HEARTBEAT, GLOBAL_POSITION_INT, ATTITUDE,
  VFR_HUD, SYS_STATUS, BATTERY_STATUS, SYSTEM_TIME, GPS_RAW_INT, HOME_POSITION, ...) plus WIND
  (direction the wind comes from, deg; speed m/s; at the SR_SYSTEM_TIME rate, ArduPlane's EXTRA3
  group).  BATTERY_STATUS as ArduPilot's monitor reports it: ``voltages[0]`` the nominal
  :data:`~.telemetry.BATTERY_NOMINAL_V` (the model's battery has no voltage), ``current_consumed``
  the charge missing from a full pack of BATT_CAPACITY mAh (ArduPilot counts from a full pack at
  boot), ``battery_remaining`` the energy over the capacity, %, ``current_battery`` the discharge
  current at the nominal voltage, cA.  So energy = voltage x (BATT_CAPACITY - consumed) x 3.6 J.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from types import MappingProxyType
from typing import Any, Mapping, NamedTuple

from pymavlink.dialects.v20 import ardupilotmega as _apm

from ..autopilot import MODE_GUIDED, MODE_LOITER, Autopilot, ModeError, Segment
from ..dialect import hale
from ..geodesy import latlon_to_ne
from ..guidance import OrbitRef
from ..layout import AUGMENTED, AUX
from ..trim import Trim, TrimError
from .physics import Flown, Physics
from .service import MavlinkService, ParamTable
from .telemetry import BATTERY_NOMINAL_V, Telemetry, TelemetryRow, joules_per_mah
from .vehicle import Vehicle

__all__ = ["ARDUPLANE_MODES", "MODE_RTL", "GuidedTarget", "ArduPlaneAutopilot", "ArduPlaneVehicle"]

#: ArduPlane's custom modes (HEARTBEAT.custom_mode) by number.
ARDUPLANE_MODES: Mapping[int, str] = MappingProxyType(
    {
        0: "MANUAL",
        1: "CIRCLE",
        2: "STABILIZE",
        3: "TRAINING",
        4: "ACRO",
        5: "FBWA",
        6: "FBWB",
        7: "CRUISE",
        8: "AUTOTUNE",
        10: "AUTO",
        11: "RTL",
        12: "LOITER",
        13: "TAKEOFF",
        14: "AVOID_ADSB",
        15: "GUIDED",
        16: "INITIALISING",
        17: "QSTABILIZE",
        18: "QHOVER",
        19: "QLOITER",
        20: "QLAND",
        21: "QRTL",
        22: "QAUTOTUNE",
        23: "QACRO",
        24: "THERMAL",
        25: "LOITER_ALT_QLAND",
    }
)
MODE_RTL = 11
FLOWN_MODES = (MODE_GUIDED, MODE_LOITER, MODE_RTL)
#: DO_REPOSITION targets farther than this from home are refused, m.
MAX_TARGET_DISTANCE_M = 1.0e6
MAV_CMD_GUIDED_CHANGE_SPEED = 43000
MAV_CMD_GUIDED_CHANGE_ALTITUDE = 43001
_MSL_FRAMES = (hale.MAV_FRAME_GLOBAL, hale.MAV_FRAME_GLOBAL_INT)
_REL_FRAMES = (hale.MAV_FRAME_GLOBAL_RELATIVE_ALT, hale.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT)


@dataclass(frozen=True)
class GuidedTarget:
    """What GUIDED flies: a circle of ``radius`` m about (``x`` m north, ``y`` m east of the
    station centre), clockwise unless ``ccw``, at ``h`` m MSL and airspeed ``V`` m/s."""

    x: float
    y: float
    radius: float
    h: float
    V: float
    ccw: bool = False


class LoiterSegment(NamedTuple):
    """A :class:`~sitl_aircraft.autopilot.Segment` of kind ``"loiter"``: the orbit ``ref`` about
    ``centre`` (x, y m) instead of the station centre."""

    kind: str
    n: int
    refs: Any
    ref: OrbitRef
    plan_id: int
    centre: tuple[float, float]
    ccw: bool = False


class ArduPlaneAutopilot(Autopilot):
    """The autopilot's modes as ArduPlane's GUIDED / LOITER / RTL (module docstring); no plans."""

    def __init__(self, params: Any, trim_solver: Any, orbit_radius: float) -> None:
        super().__init__(params, trim_solver, orbit_radius)
        tr = trim_solver.min_power_orbit(radius=orbit_radius)
        self.target = GuidedTarget(0.0, 0.0, float(orbit_radius), float(params.limits.h_min), float(tr.V))
        self._guided_trims: dict[tuple[int, int, int], Trim] = {}
        self._r_min: dict[int, float] = {}
        self.guided_ref: OrbitRef = self._target_ref(self.target)

    # -- modes ------------------------------------------------------------------------------
    def set_mode(self, mode: int, h: float) -> list[tuple[int, str]]:
        if mode not in FLOWN_MODES:
            raise ModeError(
                f"mode {ARDUPLANE_MODES.get(mode, mode)} not flown by this SITL (GUIDED 15, LOITER 12, RTL 11)"
            )
        events = []
        if mode != self.mode or self.failsafe is not None:
            events.append((6, f"Mode {ARDUPLANE_MODES[mode]}"))
        self.mode = mode
        self.failsafe = None
        self._fs_from_guided = False
        if mode != MODE_GUIDED:
            self.loiter_ref = self._orbit_ref(h)
        return events

    def update(self, t: float, h: float, *, gcs_lost: bool, plan_timeout: float) -> list[tuple[int, str]]:
        """GCS-loss failsafe only (there are no plans): LOITER; regaining the ground station
        clears the failsafe and leaves the mode to the operator (as ArduPlane's RTL)."""
        if self.failsafe is None and gcs_lost:
            return self.enter_failsafe("GCS heartbeat lost", h)
        if self.failsafe is not None and not gcs_lost:
            self.failsafe = None
            return [(5, "GCS heartbeat regained")]
        return []

    def segment(self, t: float, n_max: int, dt: float, plan_timeout: float) -> Segment | LoiterSegment:  # type: ignore[override]
        self.flying_plan_id = 0
        if self.mode == MODE_GUIDED and self.failsafe is None:
            tg = self.target
            return LoiterSegment("loiter", n_max, None, self.guided_ref, 0, (tg.x, tg.y), tg.ccw)
        return Segment("orbit", n_max, None, self.loiter_ref, 0)

    # -- the GUIDED target ------------------------------------------------------------------
    def smallest_radius(self, h: float) -> float:
        """The smallest steady circle at altitude ``h`` (m), m (cached per 100 m)."""
        key = int(round(min(max(h, 1000.0), self.p.limits.h_max) / 100.0))
        r = self._r_min.get(key)
        if r is None:
            try:
                r = self.solver.smallest_radius(key * 100.0)
            except TrimError:
                r = self.orbit_radius
            self._r_min[key] = r
        return r

    def set_target(self, **changes: Any) -> GuidedTarget:
        """Change the GUIDED target (x, y, radius, h, V, ccw); the radius at least the smallest
        steady circle at its altitude."""
        tg = replace(self.target, **changes)
        tg = replace(tg, radius=max(tg.radius, self.smallest_radius(tg.h)))
        self.guided_ref = self._target_ref(tg)
        self.target = tg
        return tg

    def _target_ref(self, tg: GuidedTarget) -> OrbitRef:
        """The orbit reference of ``tg``: the trim of its circle at its airspeed (the slowest
        steady one when that speed cannot be held), altitude hold at ``tg.h``."""
        lim = self.p.limits
        h_trim = min(max(tg.h, 1000.0), lim.h_max)
        key = (int(round(h_trim / 10.0)), int(round(tg.radius / 10.0)), int(round(tg.V * 10.0)))
        tr = self._guided_trims.get(key)
        if tr is None:
            try:
                tr = self.solver.solve(key[0] * 10.0, key[1] * 10.0, V=key[2] / 10.0)
            except TrimError:
                try:
                    tr = self.solver.solve(key[0] * 10.0, key[1] * 10.0)
                except TrimError:
                    tr = self.solver.min_power_orbit(radius=self.orbit_radius)
            if len(self._guided_trims) > 4096:
                self._guided_trims.clear()
            self._guided_trims[key] = tr
        v_ref = max(tg.V, tr.V) if abs(tr.V - tg.V) > 0.05 else tg.V
        return OrbitRef(v_ref, 0.0, float(tg.h), 1.0, float(tg.radius), tr.thrust, tr.alpha, tr.bank)


class ArduPlanePhysics(Physics):
    """:class:`~.physics.Physics` that also flies :class:`LoiterSegment`: the compiled clockwise
    orbit about the target point, the state shifted by the centre (the dynamics and the sun do
    not depend on the position, so the shift is exact).  A counter-clockwise loiter is the
    clockwise one in the mirror east -> west: east position, heading, bank, the sun's east
    component and the wind's east component negated while it is flown, and back afterwards
    (the model is symmetric under that reflection when the sun is reflected with it)."""

    def _mirror_sun(self) -> Any:
        m = getattr(self, "_sun_mirrored", None)
        if m is None:
            m = self._sun_mirrored = self._sun * 1  # a copy (casadi DM)
            m[1, :] = -m[1, :]
        return m

    @staticmethod
    def _mirror(xs: Any) -> None:
        """Reflect augmented states (a column or columns) east -> west, in place."""
        a = AUGMENTED
        for i in (a.y, a.psi, a.bank_cmd):
            xs[i] *= -1.0

    def fly(self, seg: Any) -> Flown:
        if seg.kind != "loiter":
            return super().fly(seg)
        cx, cy = seg.centre
        ccw = bool(seg.ccw)
        ix, iy = AUGMENTED.x, AUGMENTED.y
        xa = self.xa.copy()
        xa[ix] -= cx
        xa[iy] -= cy
        if ccw:
            self._mirror(xa)
        self.xa = xa
        n_rec = len(self._rec_x)
        if ccw:
            sun, wind_of = self._sun, self.wind
            self._sun = self._mirror_sun()

            def mirrored_wind(n: int) -> Any:
                w = wind_of(n).copy()
                w[1] = -w[1]
                return w

            self.wind = mirrored_wind  # type: ignore[method-assign]
        try:
            flown = super().fly(Segment("orbit", seg.n, None, seg.ref, 0))
        finally:
            if ccw:
                self._sun = sun
                del self.wind
        seen: set[int] = set()

        def back(xs: Any, aux: Any = None) -> None:
            if id(xs) in seen:
                return
            seen.add(id(xs))
            if ccw:
                self._mirror(xs)
                if aux is not None:
                    aux[AUX.bank_cmd] *= -1.0
            xs[ix] += cx
            xs[iy] += cy

        recorded_aux = {id(q) for q in self._rec_aux[n_rec:]}
        for xs_r, aux_r in zip(
            self._rec_x[n_rec:], self._rec_aux[n_rec:]
        ):  # the test hook's record (Physics(record=True))
            back(xs_r, aux_r)
        if id(flown.xs) not in seen:
            back(flown.xs, flown.aux if id(flown.aux) not in recorded_aux else None)
        back(flown.prev)
        back(self.xa)
        if ccw:
            self.aux_last[AUX.bank_cmd] *= -1.0
            flown.wind[1] *= -1.0
        return flown


class ArduPlaneTelemetry(Telemetry):
    """The standard streams only, WIND added, BATTERY_STATUS as ArduPilot's monitor (module docstring)."""

    def set_rates(self, rates: Mapping[str, float]) -> None:
        super().set_rates(rates)
        ours = (hale.MAVLINK_MSG_ID_HALE_STATE, hale.MAVLINK_MSG_ID_WIND_COV)  # ArduPlane sends WIND instead
        streams = [s for s in self._streams if s[1] not in ours]
        m = self.steps_of(rates["SR_SYSTEM_TIME"])
        if m:
            streams.append((m, _apm.MAVLINK_MSG_ID_WIND, self._tm_wind))
        self._streams = streams

    def hold(self) -> None:  # no lockstep on this protocol: HEARTBEAT and SYSTEM_TIME of now
        self.heartbeat()
        ph = self.physics
        self.send(
            hale.MAVLink_system_time_message(int(round(ph.t * 1e6)), int(round(ph.k * self.dt * 1000.0)) & 0xFFFFFFFF)
        )

    def _tm_wind(self, row: TelemetryRow) -> None:
        wn, we = row.wind_north, row.wind_east
        speed = math.hypot(wn, we)
        came_from = math.degrees(math.atan2(-we, -wn)) % 360.0 if speed > 0.0 else 0.0
        self.send(_apm.MAVLink_wind_message(came_from, speed, 0.0))  # ardupilotmega's message, packed on our link

    def _tm_battery(self, row: TelemetryRow) -> None:
        e, p_batt = row.x[AUGMENTED.E], row.aux[AUX.p_battery]
        cap_j = self.monitor_capacity()
        cap_mah = cap_j / joules_per_mah()
        consumed = int(round(cap_mah - e / joules_per_mah()))
        current_ca = int(round(-p_batt / BATTERY_NOMINAL_V * 100.0))
        volts = [int(round(BATTERY_NOMINAL_V * 1000.0))] + [65535] * 9
        charge = hale.MAV_BATTERY_CHARGE_STATE_OK if e > 0.15 * cap_j else hale.MAV_BATTERY_CHARGE_STATE_LOW
        if e <= 1.0:
            charge = hale.MAV_BATTERY_CHARGE_STATE_EMERGENCY
        t_rem = int(min(2**31 - 1, e / -p_batt)) if p_batt < -1e-6 else 0
        self.send(
            hale.MAVLink_battery_status_message(
                0,
                hale.MAV_BATTERY_FUNCTION_ALL,
                hale.MAV_BATTERY_TYPE_LION,
                32767,
                volts,
                max(-32768, min(32767, current_ca)),
                max(-(2**31), min(2**31 - 1, consumed)),
                -1,
                max(0, min(100, int(round(100.0 * e / cap_j)))),
                t_rem,
                charge,
            )
        )

    def position_target(self, t: float | None = None) -> None:
        """POSITION_TARGET_GLOBAL_INT: in GUIDED the loiter target's centre and altitude, else the
        orbit's centre (home)."""
        ap = self.ap
        if isinstance(ap, ArduPlaneAutopilot) and ap.mode == MODE_GUIDED and ap.failsafe is None:
            t = self.physics.t if t is None else t
            tg = ap.target
            lat, lon = self._latlon(tg.x, tg.y)
            mask = (
                hale.POSITION_TARGET_TYPEMASK_VX_IGNORE
                | hale.POSITION_TARGET_TYPEMASK_VY_IGNORE
                | hale.POSITION_TARGET_TYPEMASK_VZ_IGNORE
                | hale.POSITION_TARGET_TYPEMASK_AX_IGNORE
                | hale.POSITION_TARGET_TYPEMASK_AY_IGNORE
                | hale.POSITION_TARGET_TYPEMASK_AZ_IGNORE
                | hale.POSITION_TARGET_TYPEMASK_YAW_IGNORE
                | hale.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE
            )
            self.send(
                hale.MAVLink_position_target_global_int_message(
                    int(round((t - self.t_start) * 1000.0)) & 0xFFFFFFFF,
                    hale.MAV_FRAME_GLOBAL_INT,
                    mask,
                    lat,
                    lon,
                    float(tg.h),
                    0.0,
                    0.0,
                    0.0,
                    0.0,
                    0.0,
                    0.0,
                    0.0,
                    0.0,
                )
            )
            return
        super().position_target(t)


def _finite(*vs: float) -> bool:
    return all(isinstance(v, (int, float)) and math.isfinite(v) for v in vs)


class ArduPlaneService(MavlinkService):
    """The hale service without the hale dialect, with the GUIDED commands (module docstring)."""

    ap: ArduPlaneAutopilot

    def _on_command_int(self, m: Any, src: tuple[int, int]) -> None:
        cmd = int(m.command)
        if cmd not in (hale.MAV_CMD_DO_REPOSITION, MAV_CMD_GUIDED_CHANGE_SPEED, MAV_CMD_GUIDED_CHANGE_ALTITUDE):
            return super()._on_command_int(m, src)
        if not self._for_me(m):
            self.stats.rx_ignored += 1
            return
        if cmd == hale.MAV_CMD_DO_REPOSITION:
            result = self._reposition(m)
        elif cmd == MAV_CMD_GUIDED_CHANGE_SPEED:
            result = self._change_speed(m.param1, m.param2)
        else:
            result = self._change_altitude(int(m.frame), float(m.z))
        self._count_and_ack(cmd, result, src)

    def _command(self, cmd: int, p: tuple, src: tuple[int, int]) -> None:
        if cmd == MAV_CMD_GUIDED_CHANGE_SPEED:  # COMMAND_LONG (no position): as COMMAND_INT
            return self._count_and_ack(cmd, self._change_speed(p[0], p[1]), src)
        if cmd in (hale.MAV_CMD_DO_REPOSITION, MAV_CMD_GUIDED_CHANGE_ALTITUDE):  # need a frame: COMMAND_INT only here
            self.tm.text(4, f"command {cmd}: send it as COMMAND_INT")
            return self._count_and_ack(cmd, hale.MAV_RESULT_UNSUPPORTED, src)
        return super()._command(cmd, p, src)

    def _count_and_ack(self, cmd: int, result: int, src: tuple[int, int]) -> None:
        if result == hale.MAV_RESULT_UNSUPPORTED:
            self.stats.commands_unsupported += 1
        elif result != hale.MAV_RESULT_ACCEPTED:
            self.stats.commands_denied += 1
        self._ack(cmd, result, src)

    def _guided(self) -> bool:
        return self.ap.mode == MODE_GUIDED and self.ap.failsafe is None

    def _h(self) -> float:
        return float(self.physics.xa[AUGMENTED.h])

    def _reposition(self, m: Any) -> int:
        frame, p2, radius, ccw = int(m.frame), m.param2, m.param3, m.param4
        lat, lon, z = m.x * 1e-7, m.y * 1e-7, float(m.z)
        if not (-90.0 <= lat <= 90.0 and -180.0 <= lon <= 180.0) or not _finite(z):
            return hale.MAV_RESULT_DENIED
        if frame not in _MSL_FRAMES + _REL_FRAMES:
            return hale.MAV_RESULT_DENIED
        site = self.p.site
        x, y = (float(v) for v in latlon_to_ne(site.latitude_deg, site.longitude_deg, lat, lon))
        if math.hypot(x, y) > MAX_TARGET_DISTANCE_M:
            return hale.MAV_RESULT_DENIED
        change_mode = _finite(p2) and int(p2) & hale.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE
        if not self._guided():
            if not change_mode:
                return hale.MAV_RESULT_FAILED
            self.tm.events(self.ap.set_mode(MODE_GUIDED, self._h()))
            self.tm.heartbeat()
        changes: dict[str, Any] = {"x": x, "y": y, "h": z}  # home is at 0 m MSL: relative = MSL
        if _finite(radius) and radius > 0.0:
            changes["radius"] = float(radius)
            changes["ccw"] = _finite(ccw) and ccw != 0.0  # the direction comes with a radius (as ArduPlane)
        self.ap.set_target(**changes)
        return hale.MAV_RESULT_ACCEPTED

    def _change_speed(self, speed_type: float, speed: float) -> int:
        if not self._guided():
            return hale.MAV_RESULT_FAILED
        if not _finite(speed_type, speed) or int(speed_type) != hale.SPEED_TYPE_AIRSPEED:
            return hale.MAV_RESULT_DENIED
        lo, hi = self.ap.solver.speed_range()
        if not (lo <= speed <= hi):
            return hale.MAV_RESULT_DENIED
        self.ap.set_target(V=float(speed))
        return hale.MAV_RESULT_ACCEPTED

    def _change_altitude(self, frame: int, z: float) -> int:
        if not self._guided():
            return hale.MAV_RESULT_FAILED
        if not _finite(z) or z in (-1.0, 0.0) or frame not in _MSL_FRAMES + _REL_FRAMES:
            return hale.MAV_RESULT_DENIED
        if not (0.0 < z <= 40000.0):
            return hale.MAV_RESULT_DENIED
        self.ap.set_target(h=z)
        return hale.MAV_RESULT_ACCEPTED

    def _request_message(self, p1: float) -> tuple[int, Any]:
        if _finite(p1) and int(p1) == hale.MAVLINK_MSG_ID_HALE_STATE:
            return hale.MAV_RESULT_DENIED, None
        return super()._request_message(p1)

    _handlers = MappingProxyType(
        {
            mid: fn
            for mid, fn in MavlinkService._handlers.items()
            if mid not in (hale.MAVLINK_MSG_ID_HALE_PLAN_CHUNK, hale.MAVLINK_MSG_ID_NAMED_VALUE_FLOAT)
        }
        | {hale.MAVLINK_MSG_ID_COMMAND_INT: _on_command_int}
    )


class ArduPlaneVehicle(Vehicle):
    """:class:`~.vehicle.Vehicle` answering as ArduPlane (module docstring); paced or free-run.
    A protocol that differs in a few answers (``--protocol px4``) gives its own classes here."""

    protocol = "ardupilot"
    autopilot_class: Any = ArduPlaneAutopilot
    telemetry_class: Any = ArduPlaneTelemetry
    service_class: Any = ArduPlaneService

    def __init__(self, cfg: Any, link: Any, *, start: float, clock: Any, **kw: Any) -> None:
        if clock.kind == "lockstep":
            from ..params import ConfigError

            raise ConfigError(f"--protocol {self.protocol} has no lockstep (the autopilot has none): use --speedup X")
        super().__init__(cfg, link, start=start, clock=clock, **kw)
        p = self.p
        self.physics = ArduPlanePhysics(
            self.model, self.t_start, self.n_steps, disturbances=cfg.disturbances, record=kw.get("record", False)
        )
        self.ap = self.autopilot_class(p, self.model.solver, cfg.autopilot.orbit_radius or p.limits.station_radius)
        self.telemetry = self.telemetry_class(
            p,
            link,
            sysid=self.sysid,
            physics=self.physics,
            ap=self.ap,
            pacer=self.pacer,
            stats=self.stats,
            wall=self.wall,
            disturbances=cfg.disturbances,
        )
        self.params = ParamTable(cfg, p, self.telemetry.use_params)
        self.service = self.service_class(
            cfg,
            link,
            sysid=self.sysid,
            params=p,
            ap=self.ap,
            physics=self.physics,
            pacer=self.pacer,
            telemetry=self.telemetry,
            param_table=self.params,
            stats=self.stats,
            wall=self.wall,
        )

    @property
    def mode_name(self) -> str:
        return ARDUPLANE_MODES.get(self.ap.mode, str(self.ap.mode))

    @property
    def guided_target(self) -> GuidedTarget:
        return self.ap.target

"""Telemetry: the MAVLink messages the vehicle sends, and their stream rates.

Each stream (:data:`STREAMS`) is encoded for each physics step of a flown segment at its
configured rate in simulated time; rates are rounded to whole physics steps (at most one
message of a kind per step).  Local north-east-up (x, y, h) becomes lat/lon about the station
centre ``params.site`` here and only here (WGS-84 local radii; altitude is MSL, home altitude
0).  STATUSTEXT is rate-limited (20 burst, 10 per wall second); dropped texts are counted.

The ground station's night forecast (:class:`NightForecast`, validated by the service before it
gets here) is shown the way stock ground stations show an autopilot's values: NAMED_VALUE_FLOAT
``NIGHT_MJ``, ``T_EMPTY_H`` and ``NIGHT_OK`` when it arrives and every
:data:`FORECAST_RESEND_S` of vehicle time, BATTERY_STATUS ``time_remaining`` counting down to
its empty battery, and a STATUSTEXT when the night stops (warning) or starts again (notice)
being survivable (docs/gcs_compat.md, "The night forecast").
"""

from __future__ import annotations

import logging
import math
from typing import Any, Callable, Mapping, NamedTuple

import numpy as np

from .. import __version__
from ..autopilot import MODE_GUIDED, MODE_INITIALISING, MODE_LOITER, Autopilot
from ..dialect import hale
from ..geodesy import ne_to_latlon
from ..layout import AUGMENTED, AUX, REFERENCE, STATE
from ..link import Link
from ..params import AircraftParams
from .clock import Pacer, TextLimiter, WallClock
from .disturbances import CALM, Disturbances
from .physics import Flown, Physics
from .stats import VehicleStats

__all__ = [
    "STREAMS",
    "BATTERY_NOMINAL_V",
    "FORECAST_NAMES",
    "FORECAST_MAX_AGE_S",
    "FORECAST_RESEND_S",
    "NightForecast",
    "Telemetry",
    "TelemetryRow",
    "joules_per_mah",
    "steps_of",
]

log = logging.getLogger(__name__)

#: The flight states within the augmented state (what the sensors measure).
_A_FLIGHT = AUGMENTED.span("x", "psi")

#: Telemetry streams: (param name, config field, message id).
STREAMS = (
    ("SR_HALE_STATE", "hale_state", hale.MAVLINK_MSG_ID_HALE_STATE),
    ("SR_ATTITUDE", "attitude", hale.MAVLINK_MSG_ID_ATTITUDE),
    ("SR_GLOBAL_POS", "global_position", hale.MAVLINK_MSG_ID_GLOBAL_POSITION_INT),
    ("SR_GPS_RAW", "gps_raw", hale.MAVLINK_MSG_ID_GPS_RAW_INT),
    ("SR_VFR_HUD", "vfr_hud", hale.MAVLINK_MSG_ID_VFR_HUD),
    ("SR_SYS_STATUS", "sys_status", hale.MAVLINK_MSG_ID_SYS_STATUS),
    ("SR_BATTERY", "battery_status", hale.MAVLINK_MSG_ID_BATTERY_STATUS),
    ("SR_SYSTEM_TIME", "system_time", hale.MAVLINK_MSG_ID_SYSTEM_TIME),
    ("SR_HOME", "home_position", hale.MAVLINK_MSG_ID_HOME_POSITION),
    ("SR_EXT_STATE", "extended_sys_state", hale.MAVLINK_MSG_ID_EXTENDED_SYS_STATE),
    ("SR_POS_TARGET", "position_target", hale.MAVLINK_MSG_ID_POSITION_TARGET_GLOBAL_INT),
    ("SR_WIND", "wind", hale.MAVLINK_MSG_ID_WIND_COV),
)

#: POSITION_TARGET_GLOBAL_INT type_mask: a plan's reference (position, velocity, yaw) ...
_TARGET_TRACK = (
    hale.POSITION_TARGET_TYPEMASK_AX_IGNORE
    | hale.POSITION_TARGET_TYPEMASK_AY_IGNORE
    | hale.POSITION_TARGET_TYPEMASK_AZ_IGNORE
    | hale.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE
)
#: ... or the centre of the LOITER circle at its altitude (position only)
_TARGET_ORBIT = (
    _TARGET_TRACK
    | hale.POSITION_TARGET_TYPEMASK_VX_IGNORE
    | hale.POSITION_TARGET_TYPEMASK_VY_IGNORE
    | hale.POSITION_TARGET_TYPEMASK_VZ_IGNORE
    | hale.POSITION_TARGET_TYPEMASK_YAW_IGNORE
)


#: The nominal pack voltage at which battery energies become ArduPilot's mAh (the model's
#: battery is an energy store without a voltage): 1 mAh = 3.6 C x 50 V = 180 J.
BATTERY_NOMINAL_V = 50.0


#: NAMED_VALUE_FLOAT names of the night forecast, both ways: the night margin (MJ, the lowest
#: battery above the reserve; negative: the energy missing), the hours from the message's
#: ``time_boot_ms`` to the empty battery (-1: it does not run empty within the forecast) and
#: whether the night is survivable (1 or 0).
FORECAST_NAMES = ("NIGHT_MJ", "T_EMPTY_H", "NIGHT_OK")
#: The forecast's NAMED_VALUE_FLOATs are sent again this often, s of vehicle time.
FORECAST_RESEND_S = 60.0
#: A forecast older than this (s of vehicle time since the instant it was anchored at) is no
#: longer shown: BATTERY_STATUS goes back to its own estimate, the NAMED_VALUE_FLOATs stop.
FORECAST_MAX_AGE_S = 3600.0


class NightForecast(NamedTuple):
    """The ground station's forecast through the coming night, as the vehicle holds it (SI):
    ``margin`` J (lowest battery above the reserve; negative: missing), ``t_empty`` s since boot
    when the battery runs out (None: not within the forecast), ``survives``, and ``t_anchor`` s
    since boot, the instant the ground station stated it at."""

    margin: float
    t_empty: float | None
    survives: bool
    t_anchor: float


def joules_per_mah() -> float:
    """Energy of one mAh at :data:`BATTERY_NOMINAL_V`, J."""
    return 3.6 * BATTERY_NOMINAL_V


def steps_of(rate_hz: float, dt: float) -> int:
    """Interval of a stream in physics steps of ``dt`` (0: off)."""
    if rate_hz <= 0.0:
        return 0
    return max(1, int(round(1.0 / (rate_hz * dt))))


def _i16(v: float) -> int:
    return max(-32768, min(32767, int(round(v))))


class TelemetryRow(NamedTuple):
    """What the stream encoders read for one physics step: ``k`` steps done after it, the truth
    augmented state ``x`` (:data:`~sitl_aircraft.layout.AUGMENTED`), the measured flight states
    ``meas`` (:data:`~sitl_aircraft.layout.STATE` x..psi, with sensor noise if any), the aux row
    ``aux`` (:data:`~sitl_aircraft.layout.AUX`), the attitude rates (rad/s: pitch = alpha +
    gamma, roll = bank, yaw = heading) and the wind (m/s)."""

    k: int
    x: list[float]
    meas: list[float]
    aux: list[float]
    pitch_rate: float
    roll_rate: float
    yaw_rate: float
    wind_north: float
    wind_east: float


class Telemetry:
    """Encodes and sends the vehicle's messages on ``link``.

    It reads the state it reports from the vehicle's parts: the truth state (``physics``), the
    autopilot (``ap``), the lockstep hold (``pacer``) and the boundary counters (``stats``, the
    link's).  ``disturbances`` may add sensor noise to the telemetered states.
    """

    def __init__(
        self,
        params: AircraftParams,
        link: Link,
        *,
        sysid: int,
        physics: Physics,
        ap: Autopilot,
        pacer: Pacer,
        stats: VehicleStats,
        wall: WallClock,
        disturbances: Disturbances = CALM,
    ) -> None:
        p = self.p = params
        self.link = link
        self.sysid = sysid
        self.physics = physics
        self.ap = ap
        self.pacer = pacer
        self.stats = stats
        self.dt = physics.dt
        self.t_start = physics.t_start
        self.disturbances = disturbances
        self._last_meas: tuple[int, list[float]] | None = None  # (step, noisy flight state) last drawn
        self._texts = TextLimiter(wall)
        self._streams: list[tuple[int, int, Callable[[TelemetryRow], None]]] = []
        self._segment_t = self.t_start
        self._pv: Mapping[str, float] = {}
        self.mode_reported = MODE_INITIALISING
        self._home_lat = int(round(p.site.latitude_deg * 1e7))
        self._home_lon = int(round(p.site.longitude_deg * 1e7))
        self._noise_rng = np.random.default_rng(int(disturbances.seed) + 1)
        self._wind_rng = np.random.default_rng(int(disturbances.seed) + 2)  # WIND_COV's estimation noise
        sigma = {
            "x": disturbances.noise_position,
            "y": disturbances.noise_position,
            "h": disturbances.noise_altitude,
            "V": disturbances.noise_speed,
            "gamma": math.radians(disturbances.noise_angle_deg),
            "psi": math.radians(disturbances.noise_angle_deg),
        }
        self._noise_sigma = np.array([sigma[name] for name in STATE.names[STATE.flight]])  # type: ignore[attr-defined]
        self.forecast: NightForecast | None = None  # the ground station's latest night forecast
        self._forecast_sent = -math.inf  # boot time the forecast's values were last sent, s

    # -- streams ----------------------------------------------------------------------------
    def steps_of(self, rate_hz: float) -> int:
        """Interval of a stream in physics steps (0: off)."""
        return steps_of(rate_hz, self.dt)

    def use_params(self, values: Mapping[str, float]) -> None:
        """Follow the parameter values: stream rates (SR_*), the battery monitor's capacity
        (BATT_CAPACITY) and the fence bits of SYS_STATUS (FENCE_ENABLE, FENCE_TYPE)."""
        self._pv = values
        self.set_rates(values)

    def set_rates(self, rates: Mapping[str, float]) -> None:
        """Rebuild the streams from the SR_* parameter values (Hz in vehicle time)."""
        enc = {
            hale.MAVLINK_MSG_ID_HALE_STATE: self._tm_hale_state,
            hale.MAVLINK_MSG_ID_ATTITUDE: self._tm_attitude,
            hale.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: self._tm_global_position,
            hale.MAVLINK_MSG_ID_GPS_RAW_INT: self._tm_gps_raw,
            hale.MAVLINK_MSG_ID_VFR_HUD: self._tm_vfr_hud,
            hale.MAVLINK_MSG_ID_SYS_STATUS: self._tm_sys_status,
            hale.MAVLINK_MSG_ID_BATTERY_STATUS: self._tm_battery,
            hale.MAVLINK_MSG_ID_SYSTEM_TIME: self._tm_system_time,
            hale.MAVLINK_MSG_ID_HOME_POSITION: self._tm_home_stream,
            hale.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: self._tm_extended_sys_state,
            hale.MAVLINK_MSG_ID_POSITION_TARGET_GLOBAL_INT: self._tm_position_target,
            hale.MAVLINK_MSG_ID_WIND_COV: self._tm_wind_cov,
        }
        streams = [(self.steps_of(1.0), hale.MAVLINK_MSG_ID_HEARTBEAT, self._tm_heartbeat)]
        for name, _, mid in STREAMS:
            m = self.steps_of(rates[name])
            if m:
                streams.append((m, mid, enc[mid]))
        # a step's wind goes out before its HALE_STATE: a ground station that plans from a state
        # has every wind report up to that state's time (repeat runs plan from the same winds)
        streams.sort(key=lambda s: s[1] != hale.MAVLINK_MSG_ID_WIND_COV)
        self._streams = streams

    def segment(self, flown: Flown) -> None:
        """Send every stream due in the steps of a flown segment."""
        k, xs, aux, prev, wind = flown.k, flown.xs, flown.aux, flown.prev, flown.wind
        self._segment_t = self.t_start + k * self.dt
        n = xs.shape[1]
        sel = [(m, fn) for (m, _, fn) in self._streams]
        meas = xs[_A_FLIGHT]
        if self.disturbances.sensor_noise:
            meas = meas + (self._noise_rng.standard_normal((n, meas.shape[0])) * self._noise_sigma).T
            self._last_meas = (k + n, meas[:, -1].tolist())  # what a hold at the segment's end reports
        prev_cols = np.hstack([prev[:, None], xs[:, :-1]])
        a = AUGMENTED
        pitch_rate = (xs[a.alpha_cmd] + xs[a.gamma] - prev_cols[a.alpha_cmd] - prev_cols[a.gamma]) / self.dt
        roll_rate = (xs[a.bank_cmd] - prev_cols[a.bank_cmd]) / self.dt
        dpsi = xs[a.psi] - prev_cols[a.psi]
        yaw_rate = np.arctan2(np.sin(dpsi), np.cos(dpsi)) / self.dt
        cols = (
            xs.T.tolist(),
            meas.T.tolist(),
            aux.T.tolist(),
            pitch_rate.tolist(),
            roll_rate.tolist(),
            yaw_rate.tolist(),
            wind[0].tolist(),
            wind[1].tolist(),
        )
        sent = 0
        for j in range(n):
            kk = k + j + 1  # steps done after this one
            row = None
            for m, fn in sel:
                if kk % m == 0:
                    if row is None:
                        row = TelemetryRow(kk, *(c[j] for c in cols))
                    fn(row)
                    sent += 1
        self.stats.telemetry_frames += sent
        if self.forecast is not None and (k + n) * self.dt - self._forecast_sent >= FORECAST_RESEND_S - 1e-9:
            self.forecast_values((k + n) * self.dt)

    # -- status -----------------------------------------------------------------------------
    def _flags(self) -> int:
        f = 0
        if self.physics.battery_empty:
            f |= hale.HALE_STATE_FLAG_BATTERY_EMPTY
        if self.ap.failsafe is not None:
            f |= hale.HALE_STATE_FLAG_FAILSAFE
        if self.ap.breach.radius_now:
            f |= hale.HALE_STATE_FLAG_RADIUS_BREACH
        if self.ap.breach.altitude_now:
            f |= hale.HALE_STATE_FLAG_ALTITUDE_BREACH
        if self.pacer.holding:
            f |= hale.HALE_STATE_FLAG_LOCKSTEP_HOLD
        if self.ap.flying_plan_id:
            f |= hale.HALE_STATE_FLAG_PLAN_ACTIVE
        return f

    def _system_status(self) -> int:
        if self.physics.battery_empty:
            return hale.MAV_STATE_EMERGENCY
        if self.ap.failsafe is not None:
            return hale.MAV_STATE_CRITICAL
        return hale.MAV_STATE_ACTIVE

    def send(self, msg: Any) -> None:
        self.link.send(msg)

    def heartbeat(self, mode: int | None = None) -> None:
        """HEARTBEAT with the autopilot's mode (or ``mode``)."""
        mode = self.ap.mode if mode is None else mode
        base = (
            hale.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
            | hale.MAV_MODE_FLAG_SAFETY_ARMED
            | hale.MAV_MODE_FLAG_STABILIZE_ENABLED
        )
        if mode in (MODE_GUIDED, MODE_LOITER):
            base |= hale.MAV_MODE_FLAG_GUIDED_ENABLED
        status = hale.MAV_STATE_BOOT if mode == MODE_INITIALISING else self._system_status()
        self.send(
            hale.MAVLink_heartbeat_message(
                hale.MAV_TYPE_FIXED_WING, hale.MAV_AUTOPILOT_ARDUPILOTMEGA, base, mode, status, 3
            )
        )

    def hold(self) -> None:
        """HEARTBEAT, SYSTEM_TIME and HALE_STATE of the current (held) instant."""
        self.heartbeat()
        ph = self.physics
        kk = ph.k
        t_us = int(round(ph.t * 1e6))
        self.send(hale.MAVLink_system_time_message(t_us, int(round(kk * self.dt * 1000.0)) & 0xFFFFFFFF))
        # the measurement of the held instant: with sensor noise the one already drawn for it
        # (the truth never reaches the ground station directly)
        meas = (
            self._last_meas[1]
            if self._last_meas is not None and self._last_meas[0] == kk
            else ph.xa[_A_FLIGHT].tolist()
        )
        self._tm_hale_state(TelemetryRow(kk, ph.xa.tolist(), meas, ph.aux_last.tolist(), 0.0, 0.0, 0.0, 0.0, 0.0))

    def home(self, t: float | None = None) -> None:
        """HOME_POSITION stamped with vehicle time ``t`` (default now)."""
        t = self.physics.t if t is None else t
        self.send(
            hale.MAVLink_home_position_message(
                self._home_lat,
                self._home_lon,
                0,
                0.0,
                0.0,
                0.0,
                [1.0, 0.0, 0.0, 0.0],
                0.0,
                0.0,
                0.0,
                int(round(t * 1e6)),
            )
        )

    def autopilot_version(self) -> None:
        major, minor, patch = (int(x) for x in (__version__.split(".") + ["0", "0"])[:3])
        caps = (
            hale.MAV_PROTOCOL_CAPABILITY_MAVLINK2
            | hale.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
            | hale.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
            | hale.MAV_PROTOCOL_CAPABILITY_MISSION_INT
            | hale.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE
            | hale.MAV_PROTOCOL_CAPABILITY_MISSION_RALLY
        )
        sw = (major << 24) | (minor << 16) | (patch << 8) | 255  # FIRMWARE_VERSION_TYPE_OFFICIAL
        self.send(
            hale.MAVLink_autopilot_version_message(caps, sw, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0, self.sysid)
        )

    # -- the night forecast -----------------------------------------------------------------
    def _boot_s(self) -> float:
        """Vehicle time since boot now, s."""
        return self.physics.k * self.dt

    def fresh_forecast(self, t_boot: float) -> NightForecast | None:
        """The forecast, if it is not older than :data:`FORECAST_MAX_AGE_S` at ``t_boot`` (s)."""
        fc = self.forecast
        if fc is None or t_boot - fc.t_anchor > FORECAST_MAX_AGE_S:
            return None
        return fc

    def set_forecast(self, fc: NightForecast) -> None:
        """Take a validated night forecast: its values go out at once, and a STATUSTEXT says
        so when the night stops (WARNING) or starts again (NOTICE) being survivable."""
        was = self.fresh_forecast(self._boot_s())
        self.forecast = fc
        now = self._boot_s()
        if not fc.survives and (was is None or was.survives):
            parts = [f"short {-fc.margin / 1e6:.1f} MJ"] if fc.margin < 0.0 else []
            if fc.t_empty is not None:
                parts.append(f"empty in {max(0.0, fc.t_empty - now) / 3600.0:.1f} h")
            self.text(hale.MAV_SEVERITY_WARNING, "Night forecast: " + (", ".join(parts) or "not survivable"))
        elif fc.survives and was is not None and not was.survives:
            self.text(hale.MAV_SEVERITY_NOTICE, f"Night forecast: lasts again, margin {fc.margin / 1e6:.1f} MJ")
        self.forecast_values(now)

    def forecast_values(self, t_boot: float | None = None) -> None:
        """The forecast's NAMED_VALUE_FLOATs (:data:`FORECAST_NAMES`) stamped ``t_boot`` (s since
        boot, default now): margin MJ, hours from then to empty (-1: not within the forecast),
        survivable 1/0.  Nothing once the forecast is stale."""
        t_boot = self._boot_s() if t_boot is None else t_boot
        fc = self.fresh_forecast(t_boot)
        self._forecast_sent = t_boot
        if fc is None:
            return
        ms = int(round(t_boot * 1000.0)) & 0xFFFFFFFF
        t_empty_h = -1.0 if fc.t_empty is None else max(0.0, fc.t_empty - t_boot) / 3600.0
        for name, value in zip(FORECAST_NAMES, (fc.margin / 1e6, t_empty_h, 1.0 if fc.survives else 0.0)):
            self.send(hale.MAVLink_named_value_float_message(ms, name.encode("ascii"), value))

    # -- texts and events -------------------------------------------------------------------
    def text(self, severity: int, text: str) -> None:
        """STATUSTEXT (rate-limited in wall time; dropped texts are counted)."""
        log.info("[%s] %s", severity, text)
        if not self._texts.take():
            self.stats.statustext_dropped += 1
            return
        self.stats.statustext_sent += 1
        self.send(hale.MAVLink_statustext_message(severity, text.encode("ascii", "replace")[:50], 0, 0))

    def events(self, events: list[tuple[int, str]]) -> None:
        """Autopilot events as STATUSTEXT, then a HEARTBEAT if the mode changed."""
        mode_changed = False
        for sev, text in events:
            self.text(sev, text)
            mode_changed = True
        if mode_changed and self.ap.mode != self.mode_reported:
            self.mode_reported = self.ap.mode
            self.heartbeat()

    # -- stream encoders --------------------------------------------------------------------
    def _tm_heartbeat(self, row: TelemetryRow) -> None:
        self.heartbeat()

    def _tm_hale_state(self, row: TelemetryRow) -> None:
        kk, x, m, a = row.k, row.x, row.meas, row.aux
        t_us = int(round((self.t_start + kk * self.dt) * 1e6))
        ap = self.ap
        self.send(
            hale.MAVLink_hale_state_message(
                t_us,
                int(round(kk * self.dt * 1000.0)) & 0xFFFFFFFF,
                m[STATE.x],
                m[STATE.y],
                m[STATE.h],
                m[STATE.V],
                m[STATE.gamma],
                m[STATE.psi] % (2.0 * math.pi),
                x[AUGMENTED.E],
                a[AUX.p_solar],
                a[AUX.p_required],
                a[AUX.p_battery],
                a[AUX.p_curtailed],
                a[AUX.mu],
                a[AUX.T_cmd],
                a[AUX.alpha_cmd],
                a[AUX.bank_cmd],
                a[AUX.thrust],
                x[AUGMENTED.alpha_cmd],
                x[AUGMENTED.bank_cmd],
                ap.mode,
                ap.flying_plan_id,
                ap.breach.radius_count,
                ap.breach.altitude_count,
                self._flags(),
            )
        )

    def _latlon(self, x: float, y: float) -> tuple[int, int]:
        lat, lon = ne_to_latlon(self.p.site.latitude_deg, self.p.site.longitude_deg, x, y)
        return int(round(float(lat) * 1e7)), int(round(float(lon) * 1e7))

    @staticmethod
    def _ground_velocity(row: TelemetryRow) -> tuple[float, float, float]:
        """Measured ground velocity north, east, up (m/s): airspeed vector plus wind."""
        m = row.meas
        v, gam, psi = m[STATE.V], m[STATE.gamma], m[STATE.psi]
        vh = v * math.cos(gam)
        return vh * math.cos(psi) + row.wind_north, vh * math.sin(psi) + row.wind_east, v * math.sin(gam)

    def _tm_attitude(self, row: TelemetryRow) -> None:
        x, m = row.x, row.meas
        yaw = math.atan2(math.sin(m[STATE.psi]), math.cos(m[STATE.psi]))
        self.send(
            hale.MAVLink_attitude_message(
                int(round(row.k * self.dt * 1000.0)) & 0xFFFFFFFF,
                x[AUGMENTED.bank_cmd],
                x[AUGMENTED.alpha_cmd] + m[STATE.gamma],
                yaw,
                row.roll_rate,
                row.pitch_rate,
                row.yaw_rate,
            )
        )

    def _tm_global_position(self, row: TelemetryRow) -> None:
        kk, m = row.k, row.meas
        lat, lon = self._latlon(m[STATE.x], m[STATE.y])
        vn, ve, vu = self._ground_velocity(row)
        hdg = int(round(math.degrees(m[STATE.psi] % (2.0 * math.pi)) * 100.0)) % 36000
        alt = int(round(m[STATE.h] * 1000.0))
        self.send(
            hale.MAVLink_global_position_int_message(
                int(round(kk * self.dt * 1000.0)) & 0xFFFFFFFF,
                lat,
                lon,
                alt,
                alt,
                _i16(vn * 100.0),
                _i16(ve * 100.0),
                _i16(-vu * 100.0),
                hdg,
            )
        )

    def _tm_gps_raw(self, row: TelemetryRow) -> None:
        kk, m = row.k, row.meas
        lat, lon = self._latlon(m[STATE.x], m[STATE.y])
        vn, ve, _ = self._ground_velocity(row)
        gs = math.hypot(vn, ve)
        cog = int(round(math.degrees(math.atan2(ve, vn) % (2.0 * math.pi)) * 100.0)) % 36000
        t_us = int(round((self.t_start + kk * self.dt) * 1e6))
        self.send(
            hale.MAVLink_gps_raw_int_message(
                t_us,
                hale.GPS_FIX_TYPE_3D_FIX,
                lat,
                lon,
                int(round(m[STATE.h] * 1000.0)),
                100,
                150,
                min(65534, int(round(gs * 100.0))),
                cog,
                14,
            )
        )

    def _tm_vfr_hud(self, row: TelemetryRow) -> None:
        m = row.meas
        vn, ve, vu = self._ground_velocity(row)
        throttle = int(round(100.0 * row.aux[AUX.thrust] / self.p.limits.thrust_max))
        hdg = int(round(math.degrees(m[STATE.psi] % (2.0 * math.pi)))) % 360
        self.send(
            hale.MAVLink_vfr_hud_message(
                m[STATE.V], math.hypot(vn, ve), hdg, max(0, min(100, throttle)), m[STATE.h], vu
            )
        )

    def _sensors(self) -> tuple[int, int, int]:
        """SYS_STATUS present, enabled, health bits.  GEOFENCE (the station) is always present,
        enabled while FENCE_ENABLE is 1 and FENCE_TYPE not 0, unhealthy while a monitored
        fence is breached."""
        s = hale
        present = (
            s.MAV_SYS_STATUS_SENSOR_3D_GYRO
            | s.MAV_SYS_STATUS_SENSOR_3D_ACCEL
            | s.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
            | s.MAV_SYS_STATUS_SENSOR_DIFFERENTIAL_PRESSURE
            | s.MAV_SYS_STATUS_SENSOR_GPS
            | s.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL
            | s.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
            | s.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL
            | s.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL
            | s.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
            | s.MAV_SYS_STATUS_SENSOR_BATTERY
            | s.MAV_SYS_STATUS_GEOFENCE
        )
        enabled = present
        if self._pv.get("FENCE_ENABLE", 1.0) < 1.0 or self._pv.get("FENCE_TYPE", 1.0) == 0.0:
            enabled &= ~s.MAV_SYS_STATUS_GEOFENCE
        health = present
        if self.physics.battery_empty:
            health &= ~s.MAV_SYS_STATUS_SENSOR_BATTERY
        if enabled & s.MAV_SYS_STATUS_GEOFENCE and (self.ap.breach.radius_now or self.ap.breach.altitude_now):
            health &= ~s.MAV_SYS_STATUS_GEOFENCE
        return present, enabled, health

    def monitor_capacity(self) -> float:
        """The battery monitor's capacity, J: BATT_CAPACITY (mAh at the nominal voltage), the
        aircraft's capacity before the parameters are known."""
        mah = self._pv.get("BATT_CAPACITY")
        return self.p.battery.capacity if mah is None else mah * joules_per_mah()

    def _tm_sys_status(self, row: TelemetryRow) -> None:
        cap = self.monitor_capacity()
        pct = int(round(100.0 * row.x[AUGMENTED.E] / cap))
        ls, st = self.link.stats, self.stats
        present, enabled, health = self._sensors()
        self.send(
            hale.MAVLink_sys_status_message(
                present,
                enabled,
                health,
                0,
                65535,
                -1,
                max(0, min(100, pct)),
                0,
                min(65535, ls.rx_bad),
                min(65535, ls.rx_unsigned + ls.rx_bad_signature),
                min(65535, self.ap.breach.radius_count),
                min(65535, self.ap.breach.altitude_count),
                min(65535, st.handler_errors + st.params_refused),
                0,
                0,
                0,
            )
        )

    def _tm_battery(self, row: TelemetryRow) -> None:
        e, p_batt = row.x[AUGMENTED.E], row.aux[AUX.p_battery]
        cap = self.monitor_capacity()
        frac = e / cap
        if e <= 1.0:
            charge = hale.MAV_BATTERY_CHARGE_STATE_EMERGENCY
        elif p_batt > 0.0:
            charge = hale.MAV_BATTERY_CHARGE_STATE_CHARGING
        elif frac < 0.05:
            charge = hale.MAV_BATTERY_CHARGE_STATE_CRITICAL
        elif frac < 0.15:
            charge = hale.MAV_BATTERY_CHARGE_STATE_LOW
        else:
            charge = hale.MAV_BATTERY_CHARGE_STATE_OK
        fc = self.fresh_forecast(row.k * self.dt)
        if fc is not None:  # the night forecast's time to empty (0, none: it lasts the night)
            t_rem = 0 if fc.t_empty is None else max(1, min(2**31 - 1, int(round(fc.t_empty - row.k * self.dt))))
        else:  # at the present draw
            t_rem = int(min(2**31 - 1, e / -p_batt)) if p_batt < -1e-6 else 0
        consumed_hj = int(round((self.p.battery.initial_energy - e) / 100.0))
        self.send(
            hale.MAVLink_battery_status_message(
                0,
                hale.MAV_BATTERY_FUNCTION_ALL,
                hale.MAV_BATTERY_TYPE_LION,
                32767,
                [65535] * 10,
                -1,
                -1,
                max(-(2**31), min(2**31 - 1, consumed_hj)),
                max(0, min(100, int(round(100.0 * frac)))),
                t_rem,
                charge,
            )
        )

    def _tm_wind_cov(self, row: TelemetryRow) -> None:
        """WIND_COV (common.xml, PX4's wind estimate): the wind at the aircraft, north and east
        (m/s, towards), down 0, at its altitude (m AMSL), stamped with vehicle UNIX time (us).
        The truth's wind (field, steady wind and gusts), with white noise of ``noise_wind``
        m/s per axis when ``sensor_noise`` is on (an estimator's error, drawn from a generator
        of its own: the other sensors' noise does not change); ``var_horiz`` is that noise's
        variance (0 without noise), the accuracies are NaN (not estimated)."""
        wn, we = row.wind_north, row.wind_east
        d = self.disturbances
        var = 0.0
        if d.sensor_noise and d.noise_wind > 0.0:
            dn, de = self._wind_rng.standard_normal(2) * d.noise_wind
            wn, we, var = wn + float(dn), we + float(de), d.noise_wind**2
        nan = float("nan")
        self.send(
            hale.MAVLink_wind_cov_message(
                int(round((self.t_start + row.k * self.dt) * 1e6)), wn, we, 0.0, var, 0.0, row.x[AUGMENTED.h], nan, nan
            )
        )

    def _tm_system_time(self, row: TelemetryRow) -> None:
        kk = row.k
        self.send(
            hale.MAVLink_system_time_message(
                int(round((self.t_start + kk * self.dt) * 1e6)), int(round(kk * self.dt * 1000.0)) & 0xFFFFFFFF
            )
        )

    def _tm_home_stream(self, row: TelemetryRow) -> None:
        self.home(self._segment_t)  # stamped with the start of the segment being encoded

    def extended_sys_state(self) -> None:
        """EXTENDED_SYS_STATE: a fixed-wing in the air (VTOL state undefined)."""
        self.send(hale.MAVLink_extended_sys_state_message(hale.MAV_VTOL_STATE_UNDEFINED, hale.MAV_LANDED_STATE_IN_AIR))

    def _tm_extended_sys_state(self, row: TelemetryRow) -> None:
        self.extended_sys_state()

    def position_target(self, t: float | None = None) -> None:
        """POSITION_TARGET_GLOBAL_INT at vehicle time ``t`` (default now): where the guidance
        is heading.  Flying a plan: the plan's reference at ``t`` (position, altitude MSL,
        velocity NED from V, gamma, psi, yaw = psi); otherwise the centre of the LOITER
        circle at its altitude (position only)."""
        t = self.physics.t if t is None else t
        ap = self.ap
        plan = ap.plan_at(t) if ap.flying_plan_id else None
        boot_ms = int(round((t - self.t_start) * 1000.0)) & 0xFFFFFFFF
        if plan is not None:
            ref = plan.references(np.array([t]))[:, 0]
            x, y, h, v, gam, psi = (
                float(ref[i])
                for i in (REFERENCE.x, REFERENCE.y, REFERENCE.h, REFERENCE.V, REFERENCE.gamma, REFERENCE.psi)
            )
            lat, lon = self._latlon(x, y)
            vh = v * math.cos(gam)
            self.send(
                hale.MAVLink_position_target_global_int_message(
                    boot_ms,
                    hale.MAV_FRAME_GLOBAL_INT,
                    _TARGET_TRACK,
                    lat,
                    lon,
                    h,
                    vh * math.cos(psi),
                    vh * math.sin(psi),
                    -v * math.sin(gam),
                    0.0,
                    0.0,
                    0.0,
                    math.atan2(math.sin(psi), math.cos(psi)),
                    0.0,
                )
            )
            return
        self.send(
            hale.MAVLink_position_target_global_int_message(
                boot_ms,
                hale.MAV_FRAME_GLOBAL_INT,
                _TARGET_ORBIT,
                self._home_lat,
                self._home_lon,
                float(ap.loiter_ref.h),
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

    def _tm_position_target(self, row: TelemetryRow) -> None:
        self.position_target(self.t_start + row.k * self.dt)

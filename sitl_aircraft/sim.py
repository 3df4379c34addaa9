"""The simulated vehicle: truth model, clock, autopilot and the MAVLink boundary.

Clock.  Vehicle time is simulated UTC (UNIX s) advancing in physics steps of ``dt`` (1 s,
which resolves the ~14 s phugoid with RK4); ``time_boot_ms`` counts from the start.  Three
pacings (:class:`Clock`):

* ``speedup X`` -- vehicle time runs X times wall time.
* ``lockstep`` -- as fast as the CPU allows while the plans cover the next stretch, up to
  ``min(newest.next_due, coverage_end - lookahead)``; there the clock *holds* and waits for the
  next plan.  While holding the vehicle sends HEARTBEAT, SYSTEM_TIME and HALE_STATE (flag
  LOCKSTEP_HOLD) once per wall second, and once at once when the hold starts.  If no plan
  arrives within ``grace`` wall seconds the failsafe LOITER takes over and the clock runs at
  ``failsafe_speedup`` times wall time until the next valid plan (then lockstep resumes).  With
  the same inputs (plans with the same contents) a lockstep run is bit-for-bit repeatable.
* ``free-run`` -- lockstep that never waits (benchmarks, offline runs without a planner).

Physics.  One compiled closed loop per mode (:class:`sitl_aircraft.integrator.ClosedLoop`),
called for whole segments (up to 60 steps) between decisions.  Telemetry is then encoded for
each step of the segment at its configured rate in simulated time; rates are rounded to whole
physics steps (at most one message of a kind per step).

MAVLink boundary.  Local north-east-up (x, y, h) becomes lat/lon about the station centre
``params.site`` here and only here (WGS-84 local radii; altitude is MSL, home altitude 0).
Incoming frames are handled one by one; anything malformed is counted and dropped; a handler
fed absurd values refuses them (COMMAND_ACK, PARAM_VALUE with the old value, HALE_PLAN_ACK).
STATUSTEXT is rate-limited (20 burst, 10 per wall second); dropped texts are counted.

Parameters (PARAM_REQUEST_LIST/READ/SET, REAL32): see :data:`PARAM_SPECS`.
"""

from __future__ import annotations

import dataclasses
import datetime as _dt
import logging
import math
import struct
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType
from typing import Any, Callable, Mapping

import numpy as np

from . import __version__
from .autopilot import (
    MODE_GUIDED,
    MODE_INITIALISING,
    MODE_LOITER,
    MODE_NAMES,
    Autopilot,
    ModeError,
)
from .dialect import hale
from .integrator import DEFAULT_RATES, ClosedLoop, RateLimits
from .link import Link, Received
from .mission import dawn_utc, season
from .params import AircraftParams, ConfigError, build_config, load_params, read_toml
from .plan import PlanAssembler, PlanRejected, PlanResult, validate_plan
from .sun import SunTable
from .trim import TrimSolver, initial_state

__all__ = [
    "StationConfig",
    "FailsafeConfig",
    "LockstepConfig",
    "TelemetryConfig",
    "AutopilotConfig",
    "ExtrasConfig",
    "VehicleConfig",
    "load_vehicle_config",
    "vehicle_config_from_dict",
    "Clock",
    "VehicleModel",
    "Vehicle",
    "VehicleStats",
    "RunSummary",
    "PARAM_SPECS",
    "STREAMS",
    "parse_start",
    "COMPONENT_ID",
]

log = logging.getLogger(__name__)
COMPONENT_ID = hale.MAV_COMP_ID_AUTOPILOT1
_WGS84_A = 6378137.0
_WGS84_E2 = 6.69437999014e-3


def _fd(default: float, lo: float, hi: float, doc: str, unit: str = "") -> Any:
    """An optional float config field with a default and an inclusive range."""
    return field(default=default, metadata={"range": (lo, hi), "doc": doc, "unit": unit})


# ---------------------------------------------------------------------------------------------
# configuration
# ---------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class StationConfig:
    """Station-keeping monitor (reported, not enforced).  0 means "from the aircraft"."""

    radius: float = _fd(0.0, 0.0, 1e6, "breach radius about the centre; 0: aircraft limits.station_radius_hard", "m")
    alt_min: float = _fd(0.0, 0.0, 40000.0, "lower edge of the altitude band; 0: limits.h_min - 100 m", "m")
    alt_max: float = _fd(0.0, 0.0, 40000.0, "upper edge of the altitude band; 0: limits.h_max + 100 m", "m")


@dataclass(frozen=True)
class FailsafeConfig:
    """Failsafe and plan acceptance (vehicle time)."""

    gcs_timeout: float = _fd(10.0, 1.0, 3600.0, "ground-station heartbeat timeout", "s")
    plan_timeout: float = _fd(600.0, 0.0, 86400.0, "failsafe when no new plan this long after next_due", "s")
    plan_max_age: float = _fd(30.0, 0.0, 3600.0, "oldest plan start accepted, before now", "s")
    plan_max_duration: float = _fd(3600.0, 1.0, 86400.0, "longest plan horizon accepted", "s")


@dataclass(frozen=True)
class LockstepConfig:
    """Lockstep clock."""

    lookahead: float = _fd(8.0, 0.0, 3600.0, "plan coverage required beyond the clock", "s")
    grace: float = _fd(60.0, 0.1, 3600.0, "wall time to wait for a plan at a hold", "s")
    failsafe_speedup: float = _fd(1.0, 0.01, 1e6, "clock pace (x wall time) after the grace ran out", "-")


@dataclass(frozen=True)
class TelemetryConfig:
    """Telemetry rates in simulated time, Hz (0: off; at most one per physics step)."""

    hale_state: float = _fd(1.0, 0.0, 100.0, "HALE_STATE", "Hz")
    attitude: float = _fd(1.0, 0.0, 100.0, "ATTITUDE", "Hz")
    global_position: float = _fd(1.0, 0.0, 100.0, "GLOBAL_POSITION_INT", "Hz")
    gps_raw: float = _fd(0.5, 0.0, 100.0, "GPS_RAW_INT", "Hz")
    vfr_hud: float = _fd(1.0, 0.0, 100.0, "VFR_HUD", "Hz")
    sys_status: float = _fd(0.5, 0.0, 100.0, "SYS_STATUS", "Hz")
    battery_status: float = _fd(0.2, 0.0, 100.0, "BATTERY_STATUS", "Hz")
    system_time: float = _fd(0.2, 0.0, 100.0, "SYSTEM_TIME", "Hz")
    home_position: float = _fd(0.1, 0.0, 100.0, "HOME_POSITION", "Hz")


@dataclass(frozen=True)
class AutopilotConfig:
    """Inner loop: command rate limits and the LOITER circle."""

    # defaults: the rates every prediction of this autopilot assumes (integrator.DEFAULT_RATES)
    thrust_rate: float = _fd(DEFAULT_RATES.thrust, 0.01, 1e5, "thrust command rate limit", "N/s")
    alpha_rate_deg: float = _fd(round(math.degrees(DEFAULT_RATES.alpha), 9), 0.01, 100.0, "angle-of-attack command rate limit", "deg/s")
    bank_rate_deg: float = _fd(round(math.degrees(DEFAULT_RATES.bank), 9), 0.01, 100.0, "bank command rate limit", "deg/s")
    orbit_radius: float = _fd(0.0, 0.0, 1e6, "LOITER radius; 0: aircraft limits.station_radius", "m")


@dataclass(frozen=True)
class ExtrasConfig:
    """Truth-model extras, all off by default: steady wind plus gusts, telemetry sensor noise."""

    wind_north: float = _fd(0.0, -100.0, 100.0, "steady wind towards north", "m/s")
    wind_east: float = _fd(0.0, -100.0, 100.0, "steady wind towards east", "m/s")
    gust_std: float = _fd(0.0, 0.0, 50.0, "gust standard deviation per axis (first-order Gauss-Markov); 0: off", "m/s")
    gust_tau: float = _fd(30.0, 0.1, 1e5, "gust correlation time", "s")
    sensor_noise: bool = field(default=False, metadata={"doc": "add white noise to the telemetered states"})
    noise_position: float = _fd(2.0, 0.0, 1000.0, "position noise (1 sigma)", "m")
    noise_altitude: float = _fd(3.0, 0.0, 1000.0, "altitude noise (1 sigma)", "m")
    noise_speed: float = _fd(0.2, 0.0, 100.0, "airspeed noise (1 sigma)", "m/s")
    noise_angle_deg: float = _fd(0.2, 0.0, 90.0, "flight-path and heading noise (1 sigma)", "deg")
    seed: float = _fd(0.0, 0.0, 2.0**32 - 1, "random seed of gusts and noise (integer)")


@dataclass(frozen=True)
class VehicleConfig:
    """The vehicle's configuration (TOML, ``--config``); every table optional."""

    aircraft: str = field(default="martin2018", metadata={"doc": "aircraft preset or TOML file"})
    dt: float = _fd(1.0, 0.05, 2.0, "physics step", "s")
    station: StationConfig = field(default=StationConfig(), metadata={"doc": "station keeping"})
    failsafe: FailsafeConfig = field(default=FailsafeConfig(), metadata={"doc": "failsafe"})
    lockstep: LockstepConfig = field(default=LockstepConfig(), metadata={"doc": "lockstep"})
    telemetry: TelemetryConfig = field(default=TelemetryConfig(), metadata={"doc": "telemetry rates"})
    autopilot: AutopilotConfig = field(default=AutopilotConfig(), metadata={"doc": "autopilot"})
    extras: ExtrasConfig = field(default=ExtrasConfig(), metadata={"doc": "truth-model extras"})

    def __post_init__(self) -> None:
        st = self.station
        if st.alt_min and st.alt_max and st.alt_min >= st.alt_max:
            raise ConfigError(f"station.alt_min ({st.alt_min}) must be below station.alt_max ({st.alt_max})")
        if self.extras.seed != int(self.extras.seed):
            raise ConfigError(f"extras.seed must be an integer, got {self.extras.seed}")


def vehicle_config_from_dict(data: dict[str, Any], base_dir: Path | None = None) -> VehicleConfig:
    """Validate a mapping (the TOML layout) into :class:`VehicleConfig`; an aircraft file name is
    resolved relative to ``base_dir``."""
    cfg = build_config(VehicleConfig, data, "")
    if base_dir is not None and (base_dir / cfg.aircraft).is_file():
        cfg = dataclasses.replace(cfg, aircraft=str(base_dir / cfg.aircraft))
    return cfg


def load_vehicle_config(path: str | Path) -> VehicleConfig:
    """Load and validate a vehicle TOML file (unknown keys are rejected, naming the key)."""
    p = Path(path)
    if not p.is_file():
        raise ConfigError(f"no vehicle config file {str(p)!r}")
    data = read_toml(p.read_text(), str(p))
    try:
        return vehicle_config_from_dict(data, p.parent)
    except ConfigError as exc:
        raise ConfigError(f"{p}: {exc}") from None


def parse_start(text: str) -> float:
    """UNIX time of an ISO 8601 date-time (naive means UTC)."""
    try:
        d = _dt.datetime.fromisoformat(text)
    except ValueError:
        raise ConfigError(f"--start {text!r} is not an ISO 8601 date-time (e.g. 2016-06-20T11:57:10Z)") from None
    if d.tzinfo is None:
        d = d.replace(tzinfo=_dt.timezone.utc)
    return d.timestamp()


# ---------------------------------------------------------------------------------------------
# clock
# ---------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Clock:
    """Pacing of vehicle time: ``kind`` "speedup" (``speedup`` x wall time), "lockstep" or "free"."""

    kind: str
    speedup: float = 1.0

    def __post_init__(self) -> None:
        if self.kind not in ("speedup", "lockstep", "free"):
            raise ConfigError(f"unknown clock {self.kind!r}")
        if not (self.speedup > 0.0 and math.isfinite(self.speedup)):
            raise ConfigError(f"speedup must be a positive number, got {self.speedup}")

    @classmethod
    def paced(cls, speedup: float) -> "Clock":
        return cls("speedup", float(speedup))

    @classmethod
    def lockstep(cls) -> "Clock":
        return cls("lockstep")

    @classmethod
    def free_run(cls) -> "Clock":
        return cls("free")


# ---------------------------------------------------------------------------------------------
# parameters and streams
# ---------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class ParamSpec:
    """One MAVLink parameter: name (<= 16 chars), range, unit, meaning."""

    name: str
    lo: float
    hi: float
    unit: str
    doc: str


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
)

PARAM_SPECS: tuple[ParamSpec, ...] = (
    ParamSpec("STN_RADIUS", 10.0, 1e6, "m", "station radius (breach monitor)"),
    ParamSpec("STN_ALT_MIN", 0.0, 40000.0, "m", "altitude band, lower edge"),
    ParamSpec("STN_ALT_MAX", 0.0, 40000.0, "m", "altitude band, upper edge"),
    ParamSpec("FS_GCS_TMO", 1.0, 3600.0, "s", "GCS heartbeat timeout"),
    ParamSpec("FS_PLAN_TMO", 0.0, 86400.0, "s", "plan timeout after next_due"),
    ParamSpec("FS_PLAN_AGE", 0.0, 3600.0, "s", "oldest plan start accepted"),
    ParamSpec("LS_LOOKAHEAD", 0.0, 3600.0, "s", "lockstep plan lookahead"),
    ParamSpec("LS_GRACE", 0.1, 3600.0, "s", "lockstep wall-clock grace"),
) + tuple(ParamSpec(name, 0.0, 100.0, "Hz", f"rate of {fld}") for name, fld, _ in STREAMS)


@dataclass
class VehicleStats:
    """Counters of the vehicle's MAVLink boundary (also in SYS_STATUS errors_count1..4)."""

    rx_handled: int = 0
    rx_ignored: int = 0  # valid frames of messages the vehicle does not act on, or not addressed to it
    handler_errors: int = 0  # absurd values that made a handler refuse (always answered when possible)
    commands_unsupported: int = 0
    commands_denied: int = 0
    params_refused: int = 0
    plans_accepted: int = 0
    plans_rejected: dict[str, int] = field(default_factory=dict)
    statustext_sent: int = 0
    statustext_dropped: int = 0
    telemetry_frames: int = 0


@dataclass(frozen=True)
class RunSummary:
    """What a :meth:`Vehicle.run` did: vehicle seconds, wall and CPU seconds, frames, counters."""

    sim_seconds: float
    wall_seconds: float
    cpu_seconds: float
    steps: int
    frames_sent: int
    final_state: tuple[float, ...]
    mode: str
    stats: dict[str, Any]
    link: dict[str, Any]

    @property
    def real_time_factor(self) -> float:
        return self.sim_seconds / max(self.wall_seconds, 1e-9)


class VehicleModel:
    """The compiled pieces of a vehicle (aircraft parameters, trim solver, closed loops),
    built once and reusable by several :class:`Vehicle` objects (tests, benchmarks)."""

    def __init__(self, cfg: VehicleConfig, params: AircraftParams | None = None) -> None:
        self.cfg = cfg
        self.params = params if params is not None else load_params(cfg.aircraft)
        a = cfg.autopilot
        self.rates = RateLimits(a.thrust_rate, math.radians(a.alpha_rate_deg), math.radians(a.bank_rate_deg))
        self.solver = TrimSolver(self.params)
        self.trim0 = self.solver.min_power_orbit()
        self.loop = ClosedLoop(self.params, cfg.dt, self.rates)
        self._suns: dict[tuple[float, float], SunTable] = {}

    def sun_columns(self, t_start: float, n: int) -> Any:
        """(5, n) casadi DM of the sun at the step starts t_start + k dt."""
        import casadi as ca

        dt = self.cfg.dt
        key = (t_start, n)
        table = self._suns.get(key)
        if table is None:
            table = SunTable.compute(self.params.site, self.params.solar, t_start - 600.0, t_start + n * dt + 600.0)
            self._suns = {key: table}
        s = table.sample(t_start + dt * np.arange(n))
        return ca.DM(np.vstack(list(s)))


class _TextLimiter:
    """Token bucket in wall time for STATUSTEXT."""

    def __init__(self, burst: float = 20.0, rate: float = 10.0) -> None:
        self.tokens, self.burst, self.rate, self.last = burst, burst, rate, time.monotonic()

    def take(self) -> bool:
        now = time.monotonic()
        self.tokens = min(self.burst, self.tokens + (now - self.last) * self.rate)
        self.last = now
        if self.tokens >= 1.0:
            self.tokens -= 1.0
            return True
        return False


# ---------------------------------------------------------------------------------------------
# the vehicle
# ---------------------------------------------------------------------------------------------
class Vehicle:
    """The simulated aircraft on a :class:`~sitl_aircraft.link.Link` (see module docstring).

    ``start`` UNIX s of vehicle time at the first step (dawn of a season), ``hours`` the
    vehicle time to fly, ``clock`` the pacing.  ``record`` keeps every step's augmented state
    and aux row (tests).  Call :meth:`run` (blocking; stop it from another thread with the
    ``stop`` event) and :meth:`close`.
    """

    def __init__(
        self,
        cfg: VehicleConfig,
        link: Link,
        *,
        start: float,
        clock: Clock,
        hours: float = 24.0,
        sysid: int = 1,
        model: VehicleModel | None = None,
        record: bool = False,
    ) -> None:
        if not (0.0 < hours <= 240.0):
            raise ConfigError(f"hours = {hours} out of range (0, 240]")
        if not (1 <= sysid <= 255):
            raise ConfigError(f"sysid = {sysid} out of range [1, 255]")
        self.cfg = cfg
        self.link = link
        self.clock = clock
        self.sysid = sysid
        self.model = model if model is not None else VehicleModel(cfg, None)
        p = self.p = self.model.params
        self.dt = cfg.dt
        self.t_start = float(start)
        self.n_steps = int(round(hours * 3600.0 / self.dt))
        self.k = 0
        self._sun = self.model.sun_columns(self.t_start, self.n_steps)
        tr = self.model.trim0
        x0 = initial_state(p, self.model.solver)
        self.xa = np.concatenate([x0, [tr.thrust, tr.alpha, tr.bank]])
        self.aux_last = np.array([0.0, tr.power, 0.0, 0.0, 0.0, tr.thrust, tr.alpha, tr.bank, tr.thrust])
        orbit_r = cfg.autopilot.orbit_radius or p.limits.station_radius
        self.ap = Autopilot(p, self.model.solver, orbit_r)
        self.assembler = PlanAssembler()
        self._plan_results: dict[int, int] = {}
        self.stats = VehicleStats()
        self._texts = _TextLimiter()
        self._record = record
        self._rec_x: list[np.ndarray] = []
        self._rec_aux: list[np.ndarray] = []
        self.param_values = self._initial_params()
        self._streams: list[tuple[int, int, Callable]] = []
        self._rebuild_streams()
        lat0 = math.radians(p.site.latitude_deg)
        w = 1.0 - _WGS84_E2 * math.sin(lat0) ** 2
        self._deg_per_m_n = math.degrees(1.0 / (_WGS84_A * (1.0 - _WGS84_E2) / w**1.5))
        self._deg_per_m_e = math.degrees(1.0 / (_WGS84_A / math.sqrt(w) * math.cos(lat0)))
        self._home_lat = int(round(p.site.latitude_deg * 1e7))
        self._home_lon = int(round(p.site.longitude_deg * 1e7))
        ex = cfg.extras
        self._gust_rng = np.random.default_rng(int(ex.seed))
        self._noise_rng = np.random.default_rng(int(ex.seed) + 1)
        self._gust = np.zeros(2)
        self._noise_sigma = np.array(
            [ex.noise_position, ex.noise_position, ex.noise_altitude, ex.noise_speed, math.radians(ex.noise_angle_deg), math.radians(ex.noise_angle_deg)]
        )
        self._battery_empty = False
        self._last_gcs_hb_t: float | None = None
        self._last_gcs_hb_wall = 0.0
        self._holding = False
        self._hold_wall = 0.0
        self._hold_tick = 0.0
        self._ls_paced = False  # lockstep after the grace ran out
        self._pace_wall0 = 0.0
        self._pace_k0 = 0
        self._mode_reported = MODE_INITIALISING

    # -- public state -----------------------------------------------------------------------
    @property
    def t(self) -> float:
        """Vehicle time now, UNIX s."""
        return self.t_start + self.k * self.dt

    @property
    def state(self) -> np.ndarray:
        """(x, y, h, V, gamma, psi, E) now, SI."""
        return self.xa[:7].copy()

    @property
    def mode_name(self) -> str:
        return MODE_NAMES[self.ap.mode]

    def trajectory(self) -> tuple[np.ndarray, np.ndarray]:
        """With ``record``: the (n, 10) augmented states after each step and (n, 9) aux rows."""
        if not self._rec_x:
            return np.empty((0, 10)), np.empty((0, 9))
        return np.hstack(self._rec_x).T, np.hstack(self._rec_aux).T

    # -- parameters -------------------------------------------------------------------------
    def _initial_params(self) -> dict[str, float]:
        c, lim = self.cfg, self.p.limits
        v = {
            "STN_RADIUS": c.station.radius or lim.station_radius_hard,
            "STN_ALT_MIN": c.station.alt_min or max(0.0, lim.h_min - 100.0),
            "STN_ALT_MAX": c.station.alt_max or min(40000.0, lim.h_max + 100.0),
            "FS_GCS_TMO": c.failsafe.gcs_timeout,
            "FS_PLAN_TMO": c.failsafe.plan_timeout,
            "FS_PLAN_AGE": c.failsafe.plan_max_age,
            "LS_LOOKAHEAD": c.lockstep.lookahead,
            "LS_GRACE": c.lockstep.grace,
        }
        for name, fld, _ in STREAMS:
            v[name] = float(getattr(c.telemetry, fld))
        return {k: float(np.float32(x)) for k, x in v.items()}

    def set_param(self, name: str, value: float) -> tuple[bool, str]:
        """Set a parameter; (accepted, reason).  Refuses unknown names, non-finite values,
        values out of range and an inverted altitude band."""
        spec = next((s for s in PARAM_SPECS if s.name == name), None)
        if spec is None:
            return False, f"unknown parameter {name!r}"
        if not math.isfinite(value) or not (spec.lo <= value <= spec.hi):
            return False, f"{name} = {value:g} outside [{spec.lo:g}, {spec.hi:g}] {spec.unit}"
        pv = self.param_values
        if name == "STN_ALT_MIN" and value >= pv["STN_ALT_MAX"] or name == "STN_ALT_MAX" and value <= pv["STN_ALT_MIN"]:
            return False, "STN_ALT_MIN must stay below STN_ALT_MAX"
        pv[name] = float(np.float32(value))
        if name.startswith("SR_"):
            self._rebuild_streams()
        return True, ""

    def _rebuild_streams(self) -> None:
        enc = {
            hale.MAVLINK_MSG_ID_HALE_STATE: self._tm_hale_state,
            hale.MAVLINK_MSG_ID_ATTITUDE: self._tm_attitude,
            hale.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: self._tm_global_position,
            hale.MAVLINK_MSG_ID_GPS_RAW_INT: self._tm_gps_raw,
            hale.MAVLINK_MSG_ID_VFR_HUD: self._tm_vfr_hud,
            hale.MAVLINK_MSG_ID_SYS_STATUS: self._tm_sys_status,
            hale.MAVLINK_MSG_ID_BATTERY_STATUS: self._tm_battery,
            hale.MAVLINK_MSG_ID_SYSTEM_TIME: self._tm_system_time,
            hale.MAVLINK_MSG_ID_HOME_POSITION: self._tm_home,
        }
        streams = [(self._steps_of(1.0), hale.MAVLINK_MSG_ID_HEARTBEAT, self._tm_heartbeat)]
        for name, _, mid in STREAMS:
            m = self._steps_of(self.param_values[name])
            if m:
                streams.append((m, mid, enc[mid]))
        self._streams = streams

    def _steps_of(self, rate_hz: float) -> int:
        """Interval of a stream in physics steps (0: off)."""
        if rate_hz <= 0.0:
            return 0
        return max(1, int(round(1.0 / (rate_hz * self.dt))))

    # -- the loop ---------------------------------------------------------------------------
    def run(self, stop: threading.Event | None = None) -> RunSummary:
        """Fly until ``hours`` of vehicle time have passed or ``stop`` is set."""
        wall0, cpu0 = time.perf_counter(), time.process_time()
        self._pace_wall0, self._pace_k0 = time.monotonic(), self.k
        self._send_heartbeat(MODE_INITIALISING)
        self._text(6, f"HALE SITL {__version__} sysid {self.sysid}, {self.p.name}, clock {self.clock.kind}")
        k0 = self.k
        while self.k < self.n_steps:
            if stop is not None and stop.is_set():
                break
            self._poll(0.0)
            self._decide()
            n = self._allowed_steps()
            if n <= 0:
                self._idle()
                continue
            if self._holding:
                self._holding = False
            self._fly(n)
        self._poll(0.0)
        wall = time.perf_counter() - wall0
        return RunSummary(
            sim_seconds=(self.k - k0) * self.dt,
            wall_seconds=wall,
            cpu_seconds=time.process_time() - cpu0,
            steps=self.k - k0,
            frames_sent=self.link.stats.tx_frames,
            final_state=tuple(float(v) for v in self.xa[:7]),
            mode=self.mode_name,
            stats=dataclasses.asdict(self.stats),
            link={k: v for k, v in dataclasses.asdict(self.link.stats).items()},
        )

    def _gcs_lost(self) -> bool:
        if self._last_gcs_hb_t is None:
            return False  # armed by the first ground-station heartbeat
        tmo = self.param_values["FS_GCS_TMO"]
        if self.t - self._last_gcs_hb_t <= tmo:
            return False
        if self.clock.kind == "free":
            return True
        if self.clock.kind == "lockstep" and not self._ls_paced:
            wall_limit = self.param_values["LS_GRACE"]
        else:
            x = self.clock.speedup if self.clock.kind == "speedup" else self.cfg.lockstep.failsafe_speedup
            wall_limit = tmo / x
        return time.monotonic() - self._last_gcs_hb_wall > wall_limit

    def _decide(self) -> None:
        ev = self.ap.update(self.t, float(self.xa[2]), gcs_lost=self._gcs_lost(), plan_timeout=self.param_values["FS_PLAN_TMO"])
        self._events(ev)

    def _hold_time(self) -> float:
        ap, t = self.ap, self.t
        if ap.mode == MODE_GUIDED and ap.failsafe is None and ap.covered(t):
            newest = ap.newest_plan
            h = ap.coverage_end(t) - self.param_values["LS_LOOKAHEAD"]
            if newest is not None:
                h = min(h, newest.next_due)
            return max(h, t)
        return t

    def _allowed_steps(self) -> int:
        remaining = self.n_steps - self.k
        kind = self.clock.kind
        if kind == "free":
            return min(remaining, 600)
        if kind == "speedup" or self._ls_paced:
            x = self.clock.speedup if kind == "speedup" else self.cfg.lockstep.failsafe_speedup
            due = int(math.floor((time.monotonic() - self._pace_wall0) * x / self.dt + 1e-9)) - (self.k - self._pace_k0)
            cap = max(1, int(0.02 * x / self.dt))
            return min(due, remaining, cap)
        n = int(math.floor((self._hold_time() - self.t) / self.dt + 1e-9))
        return min(n, remaining, 600)

    def _idle(self) -> None:
        """Nothing to fly now: wait for datagrams (and run the lockstep hold)."""
        now = time.monotonic()
        if self.clock.kind == "speedup" or self._ls_paced:
            x = self.clock.speedup if self.clock.kind == "speedup" else self.cfg.lockstep.failsafe_speedup
            next_wall = self._pace_wall0 + (self.k - self._pace_k0 + 1) * self.dt / x
            self._poll(min(max(next_wall - now, 0.0), 0.1))
            return
        # lockstep hold
        if not self._holding:
            self._holding = True
            self._hold_wall = now
            self._hold_tick = now
            self._send_hold_telemetry()
        elif now - self._hold_tick >= 1.0:
            self._hold_tick = now
            self._send_hold_telemetry()
        if now - self._hold_wall > self.param_values["LS_GRACE"]:
            self._events(self.ap.enter_failsafe("lockstep: no plan within the grace", float(self.xa[2])))
            self._ls_paced = True
            self._holding = False
            self._pace_wall0, self._pace_k0 = now, self.k
            return
        self._poll(min(0.1, max(0.0, self._hold_tick + 1.0 - now)))

    def _wind(self, n: int) -> np.ndarray:
        ex = self.cfg.extras
        w = np.empty((2, n))
        w[0], w[1] = ex.wind_north, ex.wind_east
        if ex.gust_std > 0.0:
            a = math.exp(-self.dt / ex.gust_tau)
            b = math.sqrt(1.0 - a * a) * ex.gust_std
            draws = self._gust_rng.standard_normal((n, 2))
            g = self._gust
            for j in range(n):
                g = a * g + b * draws[j]
                w[:, j] += g
            self._gust = g
        return w

    def _fly(self, n_max: int) -> None:
        t = self.t
        seg = self.ap.segment(t, n_max, self.dt, self.param_values["FS_PLAN_TMO"])
        n = seg.n
        k = self.k
        sun = self._sun[:, k : k + n]
        wind = self._wind(n)
        if seg.kind == "track":
            xs, aux = self.model.loop.track(self.xa, seg.refs, sun, wind)
        else:
            xs, aux = self.model.loop.orbit(self.xa, seg.ref, sun, wind)
        if self._record:
            self._rec_x.append(xs)
            self._rec_aux.append(aux)
        prev = self.xa
        self.xa = xs[:, -1].copy()
        self.aux_last = aux[:, -1].copy()
        # battery
        empty = xs[6] <= 1.0
        if empty.any() and not self._battery_empty:
            self._battery_empty = True
            self._text(1, "Battery empty: no thrust, gliding")
        elif self._battery_empty and not empty[-1]:
            self._battery_empty = False
            self._text(5, "Battery charging again")
        pv = self.param_values
        self._events(self.ap.monitor(xs[0], xs[1], xs[2], pv["STN_RADIUS"], pv["STN_ALT_MIN"], pv["STN_ALT_MAX"]))
        self._telemetry(k, xs, aux, prev, wind)
        self.k = k + n

    # -- telemetry --------------------------------------------------------------------------
    def _telemetry(self, k: int, xs: np.ndarray, aux: np.ndarray, prev: np.ndarray, wind: np.ndarray) -> None:
        n = xs.shape[1]
        streams = self._streams
        sel = [(m, fn) for (m, _, fn) in streams]
        meas = xs[:6]
        if self.cfg.extras.sensor_noise:
            meas = meas + (self._noise_rng.standard_normal((n, 6)) * self._noise_sigma).T
        prev_cols = np.hstack([prev[:, None], xs[:, :-1]])
        rates = (xs[7:10] + xs[[4]] * [[0.0], [1.0], [0.0]] - prev_cols[7:10] - prev_cols[[4]] * [[0.0], [1.0], [0.0]]) / self.dt
        dpsi = np.arctan2(np.sin(xs[5] - prev_cols[5]), np.cos(xs[5] - prev_cols[5])) / self.dt
        cols = {
            "x": xs.T.tolist(),
            "m": meas.T.tolist(),
            "a": aux.T.tolist(),
            "r": rates.T.tolist(),
            "dpsi": dpsi.tolist(),
            "w": wind.T.tolist(),
        }
        sent = 0
        for j in range(n):
            kk = k + j + 1  # steps done after this one
            row = None
            for m, fn in sel:
                if kk % m == 0:
                    if row is None:
                        row = (kk, cols["x"][j], cols["m"][j], cols["a"][j], cols["r"][j], cols["dpsi"][j], cols["w"][j])
                    fn(row)
                    sent += 1
        self.stats.telemetry_frames += sent

    def _flags(self) -> int:
        f = 0
        if self._battery_empty:
            f |= hale.HALE_STATE_FLAG_BATTERY_EMPTY
        if self.ap.failsafe is not None:
            f |= hale.HALE_STATE_FLAG_FAILSAFE
        if self.ap.breach.radius_now:
            f |= hale.HALE_STATE_FLAG_RADIUS_BREACH
        if self.ap.breach.altitude_now:
            f |= hale.HALE_STATE_FLAG_ALTITUDE_BREACH
        if self._holding:
            f |= hale.HALE_STATE_FLAG_LOCKSTEP_HOLD
        if self.ap.flying_plan_id:
            f |= hale.HALE_STATE_FLAG_PLAN_ACTIVE
        return f

    def _system_status(self) -> int:
        if self._battery_empty:
            return hale.MAV_STATE_EMERGENCY
        if self.ap.failsafe is not None:
            return hale.MAV_STATE_CRITICAL
        return hale.MAV_STATE_ACTIVE

    def _send(self, msg: Any) -> None:
        self.link.send(msg)

    def _send_heartbeat(self, mode: int | None = None) -> None:
        mode = self.ap.mode if mode is None else mode
        base = hale.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | hale.MAV_MODE_FLAG_SAFETY_ARMED | hale.MAV_MODE_FLAG_STABILIZE_ENABLED
        if mode in (MODE_GUIDED, MODE_LOITER):
            base |= hale.MAV_MODE_FLAG_GUIDED_ENABLED
        status = hale.MAV_STATE_BOOT if mode == MODE_INITIALISING else self._system_status()
        self._send(hale.MAVLink_heartbeat_message(hale.MAV_TYPE_FIXED_WING, hale.MAV_AUTOPILOT_ARDUPILOTMEGA, base, mode, status, 3))

    def _tm_heartbeat(self, row: tuple) -> None:
        self._send_heartbeat()

    def _tm_hale_state(self, row: tuple) -> None:
        kk, x, _, a, _, _, _ = row
        m = row[2]
        t_us = int(round((self.t_start + kk * self.dt) * 1e6))
        self._send(
            hale.MAVLink_hale_state_message(
                t_us, int(round(kk * self.dt * 1000.0)) & 0xFFFFFFFF, m[0], m[1], m[2], m[3], m[4], m[5] % (2.0 * math.pi), x[6],
                a[0], a[1], a[2], a[3], a[4], a[5], a[6], a[7], a[8], x[8], x[9],
                self.ap.mode, self.ap.flying_plan_id, self.ap.breach.radius_count, self.ap.breach.altitude_count, self._flags(),
            )
        )

    def _send_hold_telemetry(self) -> None:
        """HEARTBEAT, SYSTEM_TIME and HALE_STATE of the current (held) instant."""
        self._send_heartbeat()
        kk = self.k
        t_us = int(round(self.t * 1e6))
        self._send(hale.MAVLink_system_time_message(t_us, int(round(kk * self.dt * 1000.0)) & 0xFFFFFFFF))
        row = (kk, self.xa.tolist(), self.xa[:6].tolist(), self.aux_last.tolist(), [0.0, 0.0, 0.0], 0.0, [0.0, 0.0])
        self._tm_hale_state(row)

    def _latlon(self, x: float, y: float) -> tuple[int, int]:
        lat = self.p.site.latitude_deg + x * self._deg_per_m_n
        lon = self.p.site.longitude_deg + y * self._deg_per_m_e
        return int(round(lat * 1e7)), int(round(lon * 1e7))

    @staticmethod
    def _ground_velocity(m: list, w: list) -> tuple[float, float, float]:
        v, gam, psi = m[3], m[4], m[5]
        vh = v * math.cos(gam)
        return vh * math.cos(psi) + w[0], vh * math.sin(psi) + w[1], v * math.sin(gam)

    def _tm_attitude(self, row: tuple) -> None:
        kk, x, m, _, r, dpsi, _ = row
        yaw = math.atan2(math.sin(m[5]), math.cos(m[5]))
        self._send(hale.MAVLink_attitude_message(int(round(kk * self.dt * 1000.0)) & 0xFFFFFFFF, x[9], x[8] + m[4], yaw, r[2], r[1], dpsi))

    def _tm_global_position(self, row: tuple) -> None:
        kk, _, m, _, _, _, w = row
        lat, lon = self._latlon(m[0], m[1])
        vn, ve, vu = self._ground_velocity(m, w)
        hdg = int(round(math.degrees(m[5] % (2.0 * math.pi)) * 100.0)) % 36000
        alt = int(round(m[2] * 1000.0))
        self._send(
            hale.MAVLink_global_position_int_message(
                int(round(kk * self.dt * 1000.0)) & 0xFFFFFFFF, lat, lon, alt, alt, _i16(vn * 100.0), _i16(ve * 100.0), _i16(-vu * 100.0), hdg
            )
        )

    def _tm_gps_raw(self, row: tuple) -> None:
        kk, _, m, _, _, _, w = row
        lat, lon = self._latlon(m[0], m[1])
        vn, ve, _ = self._ground_velocity(m, w)
        gs = math.hypot(vn, ve)
        cog = int(round(math.degrees(math.atan2(ve, vn) % (2.0 * math.pi)) * 100.0)) % 36000
        t_us = int(round((self.t_start + kk * self.dt) * 1e6))
        self._send(hale.MAVLink_gps_raw_int_message(t_us, hale.GPS_FIX_TYPE_3D_FIX, lat, lon, int(round(m[2] * 1000.0)), 100, 150, min(65534, int(round(gs * 100.0))), cog, 14))

    def _tm_vfr_hud(self, row: tuple) -> None:
        _, x, m, a, _, _, w = row
        vn, ve, vu = self._ground_velocity(m, w)
        throttle = int(round(100.0 * a[8] / self.p.limits.thrust_max))
        hdg = int(round(math.degrees(m[5] % (2.0 * math.pi)))) % 360
        self._send(hale.MAVLink_vfr_hud_message(m[3], math.hypot(vn, ve), hdg, max(0, min(100, throttle)), m[2], vu))

    def _sensors(self) -> tuple[int, int, int]:
        s = hale
        present = (
            s.MAV_SYS_STATUS_SENSOR_3D_GYRO | s.MAV_SYS_STATUS_SENSOR_3D_ACCEL | s.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
            | s.MAV_SYS_STATUS_SENSOR_DIFFERENTIAL_PRESSURE | s.MAV_SYS_STATUS_SENSOR_GPS | s.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL
            | s.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION | s.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL
            | s.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL | s.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS | s.MAV_SYS_STATUS_SENSOR_BATTERY
        )
        health = present & ~s.MAV_SYS_STATUS_SENSOR_BATTERY if self._battery_empty else present
        return present, present, health

    def _tm_sys_status(self, row: tuple) -> None:
        x = row[1]
        cap = self.p.battery.capacity
        pct = int(round(100.0 * x[6] / cap))
        ls, st = self.link.stats, self.stats
        present, enabled, health = self._sensors()
        self._send(
            hale.MAVLink_sys_status_message(
                present, enabled, health, 0, 65535, -1, max(0, min(100, pct)), 0, min(65535, ls.rx_bad),
                min(65535, ls.rx_unsigned + ls.rx_bad_signature), min(65535, self.ap.breach.radius_count),
                min(65535, self.ap.breach.altitude_count), min(65535, st.handler_errors + st.params_refused), 0, 0, 0,
            )
        )

    def _tm_battery(self, row: tuple) -> None:
        _, x, _, a, _, _, _ = row
        e, p_batt = x[6], a[2]
        cap = self.p.battery.capacity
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
        t_rem = int(min(2**31 - 1, e / -p_batt)) if p_batt < -1e-6 else 0
        consumed_hj = int(round((self.p.battery.initial_energy - e) / 100.0))
        self._send(
            hale.MAVLink_battery_status_message(
                0, hale.MAV_BATTERY_FUNCTION_ALL, hale.MAV_BATTERY_TYPE_LION, 32767, [65535] * 10, -1, -1,
                max(-(2**31), min(2**31 - 1, consumed_hj)), max(0, min(100, int(round(100.0 * frac)))), t_rem, charge,
            )
        )

    def _tm_system_time(self, row: tuple) -> None:
        kk = row[0]
        self._send(hale.MAVLink_system_time_message(int(round((self.t_start + kk * self.dt) * 1e6)), int(round(kk * self.dt * 1000.0)) & 0xFFFFFFFF))

    def _tm_home(self, row: tuple | None = None) -> None:
        self._send(
            hale.MAVLink_home_position_message(
                self._home_lat, self._home_lon, 0, 0.0, 0.0, 0.0, [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, int(round(self.t * 1e6))
            )
        )

    def _autopilot_version(self) -> None:
        major, minor, patch = (int(x) for x in (__version__.split(".") + ["0", "0"])[:3])
        caps = (hale.MAV_PROTOCOL_CAPABILITY_MAVLINK2 | hale.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT | hale.MAV_PROTOCOL_CAPABILITY_COMMAND_INT)
        sw = (major << 24) | (minor << 16) | (patch << 8) | 255  # FIRMWARE_VERSION_TYPE_OFFICIAL
        self._send(hale.MAVLink_autopilot_version_message(caps, sw, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0, self.sysid))

    # -- texts and events -------------------------------------------------------------------
    def _text(self, severity: int, text: str) -> None:
        log.info("[%s] %s", severity, text)
        if not self._texts.take():
            self.stats.statustext_dropped += 1
            return
        self.stats.statustext_sent += 1
        self._send(hale.MAVLink_statustext_message(severity, text.encode("ascii", "replace")[:50], 0, 0))

    def _events(self, events: list[tuple[int, str]]) -> None:
        mode_changed = False
        for sev, text in events:
            self._text(sev, text)
            mode_changed = True
        if mode_changed and self.ap.mode != self._mode_reported:
            self._mode_reported = self.ap.mode
            self._send_heartbeat()

    # -- incoming ---------------------------------------------------------------------------
    def _poll(self, timeout: float) -> None:
        for r in self.link.recv(timeout=timeout, max_datagrams=2000):
            self._handle(r)

    def _for_me(self, m: Any) -> bool:
        ts = getattr(m, "target_system", 0)
        tc = getattr(m, "target_component", 0)
        return ts in (0, self.sysid) and tc in (0, COMPONENT_ID)

    def _handle(self, r: Received) -> None:
        m = r.msg
        hdr = m.get_header()
        src = (int(hdr.srcSystem), int(hdr.srcComponent))
        if src[0] == self.sysid and src[1] == COMPONENT_ID:
            self.stats.rx_ignored += 1
            return
        mid = m.get_msgId()
        handler = self._handlers.get(mid)
        if handler is None:
            self.stats.rx_ignored += 1
            return
        try:
            handler(self, m, src)
            self.stats.rx_handled += 1
        except (ValueError, TypeError, OverflowError, ArithmeticError, KeyError, IndexError, AttributeError, struct.error) as exc:
            self.stats.handler_errors += 1
            log.warning("refused a %s from %s: %s", m.get_type(), src, exc)

    def _on_heartbeat(self, m: Any, src: tuple[int, int]) -> None:
        if m.type == hale.MAV_TYPE_GCS:
            self._last_gcs_hb_t = self.t
            self._last_gcs_hb_wall = time.monotonic()

    def _ack(self, command: int, result: int, src: tuple[int, int]) -> None:
        self._send(hale.MAVLink_command_ack_message(command & 0xFFFF, result, 0, 0, src[0], src[1]))

    def _on_command_long(self, m: Any, src: tuple[int, int]) -> None:
        if not self._for_me(m):
            self.stats.rx_ignored += 1
            return
        params = (m.param1, m.param2, m.param3, m.param4, m.param5, m.param6, m.param7)
        self._command(int(m.command), params, src)

    def _on_command_int(self, m: Any, src: tuple[int, int]) -> None:
        if not self._for_me(m):
            self.stats.rx_ignored += 1
            return
        params = (m.param1, m.param2, m.param3, m.param4, float(m.x), float(m.y), m.z)
        self._command(int(m.command), params, src)

    def _command(self, cmd: int, p: tuple, src: tuple[int, int]) -> None:
        after: Callable[[], None] | None = None
        if cmd == hale.MAV_CMD_DO_SET_MODE:
            result = self._set_mode(p[0], p[1])
        elif cmd == hale.MAV_CMD_REQUEST_MESSAGE:
            result, after = self._request_message(p[0])
        elif cmd == hale.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            result, after = hale.MAV_RESULT_ACCEPTED, self._autopilot_version
        elif cmd == hale.MAV_CMD_GET_HOME_POSITION:
            result, after = hale.MAV_RESULT_ACCEPTED, self._tm_home
        elif cmd == hale.MAV_CMD_SET_MESSAGE_INTERVAL:
            result = self._set_interval(p[0], p[1])
        elif cmd == hale.MAV_CMD_GET_MESSAGE_INTERVAL:
            mid = _as_int(p[0])
            iv = self._interval_us(mid) if mid is not None else None
            if iv is None:
                result = hale.MAV_RESULT_DENIED
            else:
                result = hale.MAV_RESULT_ACCEPTED
                after = lambda: self._send(hale.MAVLink_message_interval_message(mid, iv))  # noqa: E731
        elif cmd == hale.MAV_CMD_COMPONENT_ARM_DISARM:
            result = hale.MAV_RESULT_ACCEPTED if p[0] == 1.0 else hale.MAV_RESULT_DENIED  # flying: no disarm
        else:
            result = hale.MAV_RESULT_UNSUPPORTED
        if result == hale.MAV_RESULT_UNSUPPORTED:
            self.stats.commands_unsupported += 1
        elif result != hale.MAV_RESULT_ACCEPTED:
            self.stats.commands_denied += 1
        self._ack(cmd, result, src)
        if after is not None:
            after()

    def _set_mode(self, base_mode: float, custom: float) -> int:
        b, c = _as_int(base_mode), _as_int(custom)
        if b is None or c is None or not (b & hale.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED):
            return hale.MAV_RESULT_DENIED
        try:
            ev = self.ap.set_mode(c, float(self.xa[2]))
        except ModeError as exc:
            self._text(4, str(exc))
            return hale.MAV_RESULT_DENIED
        self._events(ev)
        self._send_heartbeat()
        return hale.MAV_RESULT_ACCEPTED

    def _on_set_mode(self, m: Any, src: tuple[int, int]) -> None:
        if m.target_system not in (0, self.sysid):
            self.stats.rx_ignored += 1
            return
        self._ack(hale.MAV_CMD_DO_SET_MODE, self._set_mode(float(m.base_mode), float(m.custom_mode)), src)

    def _request_message(self, p1: float) -> tuple[int, Callable[[], None] | None]:
        mid = _as_int(p1)
        if mid == hale.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
            return hale.MAV_RESULT_ACCEPTED, self._autopilot_version
        if mid == hale.MAVLINK_MSG_ID_HOME_POSITION:
            return hale.MAV_RESULT_ACCEPTED, self._tm_home
        if mid == hale.MAVLINK_MSG_ID_HEARTBEAT:
            return hale.MAV_RESULT_ACCEPTED, self._send_heartbeat
        if mid == hale.MAVLINK_MSG_ID_HALE_STATE or mid == hale.MAVLINK_MSG_ID_SYSTEM_TIME:
            return hale.MAV_RESULT_ACCEPTED, self._send_hold_telemetry
        return hale.MAV_RESULT_DENIED, None

    def _stream_param(self, mid: int) -> str | None:
        return next((name for name, _, m in STREAMS if m == mid), None)

    def _interval_us(self, mid: int) -> int | None:
        if mid == hale.MAVLINK_MSG_ID_HEARTBEAT:
            return int(round(self._steps_of(1.0) * self.dt * 1e6))
        name = self._stream_param(mid)
        if name is None:
            return None
        steps = self._steps_of(self.param_values[name])
        return -1 if steps == 0 else int(round(steps * self.dt * 1e6))

    def _set_interval(self, p1: float, p2: float) -> int:
        mid = _as_int(p1)
        name = self._stream_param(mid) if mid is not None else None
        if name is None or not math.isfinite(p2):
            return hale.MAV_RESULT_DENIED
        if p2 == -1.0:
            rate = 0.0
        elif p2 == 0.0:
            fld = next(f for n_, f, _ in STREAMS if n_ == name)
            rate = float(getattr(self.cfg.telemetry, fld))
        elif p2 > 0.0:
            rate = min(1e6 / p2, 1.0 / self.dt)
        else:
            return hale.MAV_RESULT_DENIED
        ok, _ = self.set_param(name, rate)
        return hale.MAV_RESULT_ACCEPTED if ok else hale.MAV_RESULT_DENIED

    # parameters
    def _param_value(self, name: str, src: tuple[int, int] | None = None) -> None:
        names = [s.name for s in PARAM_SPECS]
        self._send(
            hale.MAVLink_param_value_message(
                name.encode("ascii"), self.param_values[name], hale.MAV_PARAM_TYPE_REAL32, len(names), names.index(name)
            )
        )

    def _on_param_request_list(self, m: Any, src: tuple[int, int]) -> None:
        if not self._for_me(m):
            self.stats.rx_ignored += 1
            return
        for s in PARAM_SPECS:
            self._param_value(s.name)

    def _on_param_request_read(self, m: Any, src: tuple[int, int]) -> None:
        if not self._for_me(m):
            self.stats.rx_ignored += 1
            return
        idx = int(m.param_index)
        if 0 <= idx < len(PARAM_SPECS):
            self._param_value(PARAM_SPECS[idx].name)
        elif idx < 0 and m.param_id in self.param_values:
            self._param_value(m.param_id)
        else:
            self.stats.params_refused += 1

    def _on_param_set(self, m: Any, src: tuple[int, int]) -> None:
        if not self._for_me(m):
            self.stats.rx_ignored += 1
            return
        name = m.param_id
        ok, why = self.set_param(name, float(m.param_value))
        if not ok:
            self.stats.params_refused += 1
            self._text(4, f"PARAM_SET refused: {why}")
        if name in self.param_values:
            self._param_value(name)  # the new value, or the old one echoed

    # plans
    def _plan_ack(self, plan_id: int, result: int, src: tuple[int, int], *, chunk_count: int = 0, mask: int = 0) -> None:
        active = self.ap.plan_at(self.t)
        self._send(
            hale.MAVLink_hale_plan_ack_message(src[0], src[1], plan_id & 0xFFFFFFFF, result, chunk_count & 0xFFFF, mask, active.plan_id if active else 0)
        )

    def _reject(self, rej: PlanRejected, src: tuple[int, int]) -> None:
        name = PlanResult.name(rej.reason)
        self.stats.plans_rejected[name] = self.stats.plans_rejected.get(name, 0) + 1
        self._plan_ack(rej.plan_id, rej.reason, src, chunk_count=rej.chunk_count, mask=rej.missing_mask)
        sev = 6 if rej.reason == PlanResult.MISSING_CHUNKS else 4
        self._text(sev, f"Plan {rej.plan_id} {name}: {rej.text}")

    def _on_plan_chunk(self, m: Any, src: tuple[int, int]) -> None:
        if not self._for_me(m):
            self.stats.rx_ignored += 1
            return
        now = self.t
        try:
            plan = self.assembler.add(m, now)
        except PlanRejected as rej:
            self._reject(rej, src)
            return
        if plan is None:
            return
        pid = plan.plan_id
        n_chunks = int(m.chunk_count)
        done = self._plan_results.get(pid)
        if done is not None:  # a resend of a plan already decided: answer the same
            self._plan_ack(pid, done, src, chunk_count=n_chunks)
            return
        try:
            validate_plan(plan, self.p, now, max_age_s=self.param_values["FS_PLAN_AGE"], max_duration_s=self.cfg.failsafe.plan_max_duration)
        except PlanRejected as rej:
            self._plan_results[pid] = rej.reason
            rej.chunk_count = n_chunks
            self._reject(rej, src)
            self._trim_results()
            return
        self.ap.accept(plan, now)
        self.assembler.accepted(pid)
        self._plan_results[pid] = PlanResult.ACCEPTED
        self._trim_results()
        self.stats.plans_accepted += 1
        self._ls_paced = False
        self._holding = False
        self._plan_ack(pid, PlanResult.ACCEPTED, src, chunk_count=n_chunks)
        log.debug("plan %d accepted: t0 %.1f, next_due %.1f, t_end %.1f", pid, plan.t0, plan.next_due, plan.t_end)

    def _trim_results(self) -> None:
        while len(self._plan_results) > 32:
            self._plan_results.pop(next(iter(self._plan_results)))

    _handlers: Mapping[int, Callable[["Vehicle", Any, tuple[int, int]], None]] = MappingProxyType({
        hale.MAVLINK_MSG_ID_HEARTBEAT: _on_heartbeat,
        hale.MAVLINK_MSG_ID_COMMAND_LONG: _on_command_long,
        hale.MAVLINK_MSG_ID_COMMAND_INT: _on_command_int,
        hale.MAVLINK_MSG_ID_SET_MODE: _on_set_mode,
        hale.MAVLINK_MSG_ID_PARAM_REQUEST_LIST: _on_param_request_list,
        hale.MAVLINK_MSG_ID_PARAM_REQUEST_READ: _on_param_request_read,
        hale.MAVLINK_MSG_ID_PARAM_SET: _on_param_set,
        hale.MAVLINK_MSG_ID_HALE_PLAN_CHUNK: _on_plan_chunk,
    })


def _as_int(v: float) -> int | None:
    """An integral float as int (None for NaN, inf, fractions or beyond 2^31)."""
    if not math.isfinite(v) or v != int(v) or abs(v) > 2**31:
        return None
    return int(v)


def _i16(v: float) -> int:
    return max(-32768, min(32767, int(round(v))))


def start_time(season_name: str | None, start_iso: str | None, params: AircraftParams) -> float:
    """Vehicle start (UNIX s): ``--start`` if given, else the season's dawn (default winter)."""
    if start_iso is not None:
        return parse_start(start_iso)
    return dawn_utc(season(season_name or "winter"), params.site)

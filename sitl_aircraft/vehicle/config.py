"""The vehicle's production configuration: frozen dataclasses validated from TOML (``--config``).

Every table is optional; unknown keys and out-of-range values are refused naming the key
(:func:`sitl_aircraft.params.build_config`).  Wind, gusts and sensor noise are the
``[disturbances]`` table (:mod:`sitl_aircraft.vehicle.disturbances`).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..integrator import DEFAULT_RATES
from ..mission import Station, start_utc
from ..params import AircraftParams, ConfigError, build_config, read_toml_file
from .disturbances import CALM, Disturbances

__all__ = [
    "StationConfig",
    "FailsafeConfig",
    "LockstepConfig",
    "TelemetryConfig",
    "AutopilotConfig",
    "StartConfig",
    "VehicleConfig",
    "vehicle_config_from_dict",
    "load_vehicle_config",
    "start_time",
    "with_station",
]


def _fd(default: float, lo: float, hi: float, doc: str, unit: str = "") -> Any:
    """An optional float config field with a default and an inclusive range."""
    return field(default=default, metadata={"range": (lo, hi), "doc": doc, "unit": unit})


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
    extended_sys_state: float = _fd(0.2, 0.0, 100.0, "EXTENDED_SYS_STATE", "Hz")
    position_target: float = _fd(0.5, 0.0, 100.0, "POSITION_TARGET_GLOBAL_INT (the guidance target)", "Hz")
    wind: float = _fd(1.0, 0.0, 100.0, "WIND_COV (the wind at the aircraft)", "Hz")


@dataclass(frozen=True)
class AutopilotConfig:
    """Inner loop: command rate limits and the LOITER circle."""

    # defaults: the rates every prediction of this autopilot assumes (integrator.DEFAULT_RATES)
    thrust_rate: float = _fd(DEFAULT_RATES.thrust, 0.01, 1e5, "thrust command rate limit", "N/s")
    alpha_rate_deg: float = _fd(
        round(math.degrees(DEFAULT_RATES.alpha), 9), 0.01, 100.0, "angle-of-attack command rate limit", "deg/s"
    )
    bank_rate_deg: float = _fd(
        round(math.degrees(DEFAULT_RATES.bank), 9), 0.01, 100.0, "bank command rate limit", "deg/s"
    )
    orbit_radius: float = _fd(0.0, 0.0, 1e6, "LOITER radius; 0: aircraft limits.station_radius", "m")


@dataclass(frozen=True)
class StartConfig:
    """Where the vehicle starts (the ``[start]`` table).  ``orbit`` (default): the dawn state of
    Table 10, the minimum-power orbit at h_min west of the centre heading north
    (:func:`sitl_aircraft.trim.initial_state`); ``origin``: over the station centre at
    ``altitude`` above h_min, heading ``heading_deg`` (0 north), in level flight at ``speed``
    (0: the least-power speed) with the trim's controls, the battery at its initial charge
    (Hosseini & Mesbahi's Table 1 start: the origin at z = 0, psi = 0, V = V_0)."""

    position: str = field(
        default="orbit",
        metadata={"doc": "orbit: Table 10's dawn orbit; origin: over the centre", "choices": ("orbit", "origin")},
    )
    altitude: float = _fd(0.0, 0.0, 40000.0, "start altitude above limits.h_min (position origin)", "m")
    heading_deg: float = _fd(0.0, -360.0, 360.0, "start heading, clockwise from north (position origin)", "deg")
    speed: float = _fd(0.0, 0.0, 300.0, "start airspeed (position origin); 0: the least-power speed there", "m/s")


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
    disturbances: Disturbances = field(default=CALM, metadata={"doc": "wind, gusts, sensor noise (hostile conditions)"})
    start: StartConfig = field(default=StartConfig(), metadata={"doc": "the start state"})

    def __post_init__(self) -> None:
        st = self.station
        if st.alt_min and st.alt_max and st.alt_min >= st.alt_max:
            raise ConfigError(f"station.alt_min ({st.alt_min}) must be below station.alt_max ({st.alt_max})")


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
    data = read_toml_file(p, "a vehicle TOML file")
    try:
        return vehicle_config_from_dict(data, p.parent)
    except ConfigError as exc:
        raise ConfigError(f"{p}: {exc}") from None


def start_time(
    season_name: str | None, start_iso: str | None, params: AircraftParams, date: str | None = None
) -> float:
    """Vehicle start (UNIX s): ``--start`` if given, else the dawn of ``--date`` at the
    aircraft's site, else the season's published dawn (default winter)
    (:func:`sitl_aircraft.mission.start_utc`)."""
    return start_utc(params, season=season_name, date=date, start=start_iso)


def with_station(cfg: VehicleConfig, station: Station) -> VehicleConfig:
    """``cfg`` fencing ``station``: the breach radius (``[station] radius``) its hard radius, the
    LOITER circle (``[autopilot] orbit_radius``) its soft radius unless the file sets one.  How
    ``gcs-planner rehearse`` and ``sitl-aircraft --radius`` set the vehicle's station."""
    return dataclasses.replace(
        cfg,
        station=dataclasses.replace(cfg.station, radius=station.radius_hard),
        autopilot=dataclasses.replace(cfg.autopilot, orbit_radius=cfg.autopilot.orbit_radius or station.radius),
    )

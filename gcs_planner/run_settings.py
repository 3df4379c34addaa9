"""What a run is asked to do: the rehearsal's settings and the planner loop's timing.

:class:`RehearsalConfig` (where and when, planner, aircraft, vehicle, pace, grid, station) is
built once, by the command line, a ``--like`` recording, a sweep case or the Python API, and
validated when it is built; :class:`LoopConfig` is the loop's part of it.  Both sit below the
recording (:mod:`gcs_planner.log.run_config` writes them to ``/config`` and reads them back)
and the runs that fly them (:mod:`gcs_planner.runs`).  Units: SI, hours where named ``_h``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from gcs_planner.planning_config import StationOverride
from sitl_aircraft.mission import SEASONS, TimingGrid, parse_date, parse_start, start_utc, utc_iso
from sitl_aircraft.params import PRESETS, AircraftParams, ConfigError, apply_overrides, load_params

__all__ = ["LoopConfig", "MAX_HOURS", "RehearsalConfig", "START_POSITIONS"]


@dataclass(frozen=True)
class RehearsalConfig:
    """One rehearsal: where and when (season, or date, or exact start; site and aircraft values
    by ``aircraft_overrides``), planner, duration (h), where the recording goes."""

    season: str = "winter"  # its published dawn is the start, unless date or start is given
    planner: str = "nmpc"
    hours: float = 24.0
    start_offset_h: float = 0.0  # start this long after the dawn (of the season or the date) or the exact start
    out_dir: Path = Path("logs")
    aircraft: str = "martin2018"  # the vehicle's (truth) parameters
    planner_aircraft: str | None = None  # the planner's model (default: the vehicle's)
    lockstep: bool = True
    speedup: float = 50.0
    vehicle_args: tuple[str, ...] = ()
    progress: bool = True
    mcap_name: str | None = None
    vehicle_config: str | None = (
        None  # the vehicle's TOML (failsafe, telemetry, disturbances...); aircraft and fence set here
    )
    wind: str | None = (
        None  # the truth's wind field (sitl_aircraft.wind.parse_wind), over the vehicle TOML's; the NMPC knows it
    )
    hide_wind: bool = False  # the planner flies calm whatever the truth's wind (to measure what knowing it is worth)
    nmpc_config: Any = None  # NmpcConfig (default: the published runs')
    grid: TimingGrid = field(default_factory=TimingGrid)  # the one planning grid
    station: StationOverride = field(default_factory=StationOverride)  # radii over the aircraft's
    date: str | None = None  # YYYY-MM-DD: start at this local date's dawn at the site (mission.sunrise_utc)
    start: str | None = None  # ISO 8601 (naive = UTC): the exact start
    aircraft_overrides: tuple[
        tuple[str, Any], ...
    ] = ()  # dotted aircraft values (site.latitude_deg, ...), vehicle's and planner's
    signing: bool = True  # MAVLink 2 signing both ways (rehearse: a fresh key per run; fly: the --signing-key file)
    start_position: str = (
        "orbit"  # the vehicle's start: orbit (Table 10's dawn orbit) or origin (over the centre; the survey's Table 1)
    )
    start_altitude: float = 0.0  # m above h_min at the origin start
    compile_nmpc: bool = (
        False  # compile the NMPC's functions first where this machine has none compiled (gcs_planner.nmpc.compiled)
    )

    def __post_init__(self) -> None:
        """Refuse absurd numbers, dates, sites and aircraft values at once (the vehicle would
        refuse them too, after a wait)."""
        for name, lo, hi, lo_open, unit in (
            ("hours", 0.0, MAX_HOURS, True, "h"),
            ("start_offset_h", 0.0, 48.0, False, "h after dawn"),
            ("speedup", 1e-3, 1e5, True, "x wall time"),
        ):
            v = getattr(self, name)
            number = isinstance(v, (int, float)) and not isinstance(v, bool)
            if not (number and (lo < v if lo_open else lo <= v) and v <= hi):  # NaN fails too
                raise ConfigError(f"{name} = {v!r} is out of range {'(' if lo_open else '['}{lo:g}, {hi:g}] {unit}")
        if self.date is not None and self.start is not None:
            raise ConfigError("give a date or an exact start, not both")
        if self.start_position not in START_POSITIONS:
            raise ConfigError(f"start_position = {self.start_position!r} is not one of {', '.join(START_POSITIONS)}")
        a = self.start_altitude
        if isinstance(a, bool) or not isinstance(a, (int, float)) or not 0.0 <= a <= 40000.0:
            raise ConfigError(f"start_altitude = {a!r} is out of range [0, 40000] m above h_min")
        if self.date is not None:
            parse_date(self.date)
        if self.start is not None:
            parse_start(self.start)
        if self.date is None and self.start is None and self.season not in SEASONS:
            raise ConfigError(f"unknown season {self.season!r}; choose one of {', '.join(SEASONS)}")
        over = dict(self.aircraft_overrides)
        if len(over) != len(self.aircraft_overrides) or not all(isinstance(k, str) for k in over):
            raise ConfigError(f"aircraft_overrides: expected distinct dotted names, got {self.aircraft_overrides!r}")
        # the values and the date's dawn checked on the aircraft when it is a preset (a file is
        # read when the run starts: a recording's configuration must not depend on it)
        base = load_params(self.aircraft if self.aircraft in PRESETS else "martin2018")
        params = apply_overrides(base, over)
        if self.date is not None and (
            self.aircraft in PRESETS or {"site.latitude_deg", "site.longitude_deg"} <= set(over)
        ):
            self.t_start(params)

    def t_start(self, params: AircraftParams) -> float:
        """The start of the run flown with the (overridden) aircraft ``params``, UNIX s: the
        exact ``start``, else the dawn of ``date`` at the site, else the season's published
        dawn; then ``start_offset_h`` later, on the node grid (:func:`sitl_aircraft.mission.start_utc`)."""
        node = self.grid.node_s
        offset_h = round(self.start_offset_h * 3600.0 / node) * node / 3600.0
        return start_utc(params, season=self.season, date=self.date, start=self.start, offset_h=offset_h)

    def vehicle_params(self) -> AircraftParams:
        """The vehicle's aircraft: ``aircraft`` with ``aircraft_overrides``."""
        return apply_overrides(load_params(self.aircraft), dict(self.aircraft_overrides))

    def planner_params(self, vehicle: AircraftParams | None = None) -> AircraftParams:
        """The planner's aircraft: ``planner_aircraft`` with ``aircraft_overrides``, else the vehicle's."""
        if self.planner_aircraft:
            return apply_overrides(load_params(self.planner_aircraft), dict(self.aircraft_overrides))
        return vehicle if vehicle is not None else self.vehicle_params()

    @property
    def case(self) -> str:
        """What the start is named by: the date, ``start-<ISO>``, or the season."""
        if self.date is not None:
            return str(parse_date(self.date))
        if self.start is not None:
            return "start-" + utc_iso(parse_start(self.start)).replace(":", "")
        return self.season


#: The longest rehearsal, h (the vehicle's own limit is 240 h).
MAX_HOURS = 239.5

#: Where the vehicle may start (:class:`~sitl_aircraft.vehicle.config.StartConfig`).
START_POSITIONS = ("orbit", "origin")


@dataclass(frozen=True)
class LoopConfig:
    """Timing of the loop (vehicle-time seconds unless ``_wall``)."""

    grid: TimingGrid = field(default_factory=TimingGrid)  # node step and re-plan period
    lockstep: bool = True
    lead_s: float = 40.0  # --speedup: start planning this long before the next plan is due
    min_lead_s: float = 8.0  # --speedup: a plan must reach the vehicle this long before its start
    state_timeout_wall: float = 30.0
    vehicle_lost_wall: float = 120.0  # wall s without a heartbeat or a state before the vehicle counts as gone
    forecast_period_s: float = 600.0  # energy forecast through the coming night this often (0: never)
    reserve_soc: float = 0.0  # the forecasts' reserve, fraction of capacity
    wind_from_telemetry: bool = True  # plan with the vehicle's reported wind (gcs_planner.wind_estimate)
    wind_window_s: float = 60.0  # the reported wind is averaged over this long before each plan

    def __post_init__(self) -> None:
        if not (1.0 <= self.wind_window_s <= 3600.0):
            raise ValueError(f"wind_window_s = {self.wind_window_s!r} must be in [1, 3600] s")
        if not (self.forecast_period_s == 0.0 or 60.0 <= self.forecast_period_s <= 86400.0):
            raise ValueError(f"forecast_period_s = {self.forecast_period_s!r} must be 0 (off) or in [60, 86400] s")
        if not (self.vehicle_lost_wall >= self.state_timeout_wall > 0.0):
            raise ValueError(
                f"vehicle_lost_wall = {self.vehicle_lost_wall!r} must be at least state_timeout_wall "
                f"= {self.state_timeout_wall!r} s (> 0)"
            )
        if not (0.0 <= self.reserve_soc < 1.0):
            raise ValueError(f"reserve_soc = {self.reserve_soc!r} must be in [0, 1)")

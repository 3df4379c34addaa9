"""The planning configuration: the one timing grid, the station override and the NMPC settings.

One TOML file (``--planning-config FILE``, also accepted as ``--nmpc-config``) with up to three
tables, each optional and validated like the aircraft file (unknown keys and out-of-range
values are refused with the key's name)::

    [grid]            # sitl_aircraft.mission.TimingGrid: node_s, shift_s, horizon_s
    shift_s = 80
    [station]         # radii overriding the aircraft's limits.station_radius* (0: the aircraft's)
    radius = 5000
    [nmpc]            # gcs_planner.nmpc.NmpcConfig (transcription, move limits, weights, ...)
    transcription = "radau"
    [nmpc.ipopt]
    acceptable_iter = 5

The grid is handed to the loop, the NMPC and the baselines in the loop; the station (the
aircraft's, or this override) to every planner, the vehicle's fence and the report.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

from gcs_planner.nmpc.config import NmpcConfig, nmpc_config_from_dict
from sitl_aircraft.mission import Station, TimingGrid
from sitl_aircraft.params import AircraftParams, ConfigError, build_config, read_toml_file

__all__ = ["StationOverride", "PlanningConfig", "planning_config_from_dict", "load_planning_config"]


@dataclass(frozen=True)
class StationOverride:
    """A mission's station radii; 0 keeps the aircraft's (``limits.station_radius*``)."""

    radius: float = field(
        default=0.0, metadata={"range": (0.0, 1e6), "doc": "soft station radius; 0: the aircraft's", "unit": "m"}
    )
    radius_hard: float = field(
        default=0.0,
        metadata={
            "range": (0.0, 1e6),
            "doc": "hard station radius; 0: the aircraft's margin above radius",
            "unit": "m",
        },
    )

    def resolve(self, params: AircraftParams) -> Station:
        """The station flown with the aircraft ``params``: its limits, these radii where set."""
        return Station.of(params, self.radius, self.radius_hard)


@dataclass(frozen=True)
class PlanningConfig:
    """Everything the planner side is configured with, apart from the aircraft."""

    grid: TimingGrid = field(default_factory=TimingGrid, metadata={"doc": "timing grid"})
    station: StationOverride = field(default_factory=StationOverride, metadata={"doc": "station override"})
    nmpc: NmpcConfig = field(default_factory=NmpcConfig, metadata={"doc": "NMPC settings"})

    def replace(self, **changes: Any) -> "PlanningConfig":
        return dataclasses.replace(self, **changes)


def planning_config_from_dict(data: Mapping[str, Any]) -> PlanningConfig:
    """Validate the mapping of a planning file (tables ``grid``, ``station``, ``nmpc``).  A file
    without tables (but ``[ipopt]``) is an NMPC file of old: its keys are the ``[nmpc]`` table's."""
    if not isinstance(data, Mapping):
        raise ConfigError(f"planning config: expected a table, got {type(data).__name__}")
    tables = {"grid", "station", "nmpc"}
    if data and not any(isinstance(v, Mapping) and k != "ipopt" for k, v in data.items()):
        data = {"nmpc": data}  # an NMPC file of old: its keys (and [ipopt]) without a table
    unknown = sorted(set(data) - tables)
    if unknown:
        what = f"table [{unknown[0]}]" if isinstance(data[unknown[0]], Mapping) else f"key {unknown[0]}"
        raise ConfigError(f"unknown {what}; allowed: [grid], [station], [nmpc]")
    kwargs: dict[str, Any] = {}
    if "grid" in data:
        kwargs["grid"] = build_config(TimingGrid, data["grid"], "grid")
    if "station" in data:
        kwargs["station"] = build_config(StationOverride, data["station"], "station")
    if "nmpc" in data:
        kwargs["nmpc"] = nmpc_config_from_dict(data["nmpc"], "nmpc")
    return PlanningConfig(**kwargs)


def load_planning_config(source: str | Path) -> PlanningConfig:
    """Read and validate a planning TOML file; errors name the file and the key."""
    path = Path(source)
    data = read_toml_file(path, "the planning configuration")
    try:
        return planning_config_from_dict(data)
    except ConfigError as exc:
        raise ConfigError(f"{path}: {exc}") from None

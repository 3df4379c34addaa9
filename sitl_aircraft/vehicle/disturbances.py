"""Hostile conditions of a rehearsal: disturbances of the truth model and the telemetry.

The ``[disturbances]`` table of the vehicle's TOML (:class:`~sitl_aircraft.vehicle.config.VehicleConfig`);
all off by default.  The planner is not told: it sees their effect through telemetry.

* Wind: a wind field by altitude and time (``wind``: calm, ``SPEED@FROM_DEG``, the built-in
  climatology ``climatology[:P]`` at the site and date, or a CSV table; :mod:`sitl_aircraft.wind`),
  plus a steady wind (north, east), plus gusts, a first-order Gauss-Markov process per axis
  with standard deviation ``gust_std`` and correlation time ``gust_tau``.
* Sensor noise: white noise on the telemetered states (position, altitude, airspeed,
  flight-path angle and heading) and on the wind the vehicle reports (WIND_COV); the truth
  model is not affected.

Gusts and noise draw from generators seeded from ``seed`` (gusts ``seed``, the states' noise
``seed + 1``, the reported wind's ``seed + 2``), so a run with the same disturbances is repeatable bit for bit.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any, Mapping

from ..params import ConfigError, build_config

__all__ = ["Disturbances", "CALM"]


def _fd(default: float, lo: float, hi: float, doc: str, unit: str = "") -> Any:
    return field(default=default, metadata={"range": (lo, hi), "doc": doc, "unit": unit})


@dataclass(frozen=True)
class Disturbances:
    """Disturbances of a vehicle run, all off by default (see the module docstring)."""

    wind: str = field(
        default="calm",
        metadata={
            "doc": (
                "wind field by altitude and time: calm, SPEED@FROM_DEG (m/s @ deg, the direction it blows from), "
                "climatology[:P] (the built-in radiosonde climatology at the site, the run's days, speed percentile P, "
                "25-99), or FILE.csv (altitude_m,speed_mps,from_deg[,time_utc])"
            )
        },
    )
    wind_north: float = _fd(0.0, -100.0, 100.0, "steady wind towards north", "m/s")
    wind_east: float = _fd(0.0, -100.0, 100.0, "steady wind towards east", "m/s")
    gust_std: float = _fd(0.0, 0.0, 50.0, "gust standard deviation per axis (first-order Gauss-Markov); 0: off", "m/s")
    gust_tau: float = _fd(30.0, 0.1, 1e5, "gust correlation time", "s")
    sensor_noise: bool = field(default=False, metadata={"doc": "add white noise to the telemetered states"})
    noise_position: float = _fd(2.0, 0.0, 1000.0, "position noise (1 sigma)", "m")
    noise_altitude: float = _fd(3.0, 0.0, 1000.0, "altitude noise (1 sigma)", "m")
    noise_speed: float = _fd(0.2, 0.0, 100.0, "airspeed noise (1 sigma)", "m/s")
    noise_angle_deg: float = _fd(0.2, 0.0, 90.0, "flight-path and heading noise (1 sigma)", "deg")
    noise_wind: float = _fd(0.5, 0.0, 50.0, "reported wind's error per axis (1 sigma, WIND_COV)", "m/s")
    seed: int = field(default=0, metadata={"range": (0, 2**32 - 2), "doc": "random seed of gusts and noise"})

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if f.name == "wind":
                if not isinstance(v, str):
                    raise ConfigError(
                        f"disturbances.wind: expected a text (calm, SPEED@FROM_DEG, climatology[:P], "
                        f"FILE.csv), got {v!r}"
                    )
                from ..wind import parse_wind

                if not v.strip().lower().startswith("climatology"):
                    parse_wind(v)  # the site and dates of a climatology are the run's: checked there
                continue
            if f.name == "sensor_noise":
                if not isinstance(v, bool):
                    raise ConfigError(f"disturbances.sensor_noise: expected true or false, got {v!r}")
                continue
            lo, hi = f.metadata["range"]
            if f.name == "seed":
                if isinstance(v, bool) or not isinstance(v, int):
                    raise ConfigError(f"disturbances.seed: expected an integer, got {v!r}")
            elif isinstance(v, bool) or not isinstance(v, (int, float)):
                raise ConfigError(f"disturbances.{f.name}: expected a number, got {v!r}")
            else:
                v = float(v)
                object.__setattr__(self, f.name, v)
            if not (lo <= v <= hi):  # also rejects NaN
                raise ConfigError(
                    f"disturbances.{f.name} = {v} is out of range [{lo}, {hi}] {f.metadata.get('unit', '')}".rstrip()
                )

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> "Disturbances":
        """Validate a mapping (unknown keys are refused, naming them)."""
        return build_config(cls, data, "disturbances")


#: No disturbance at all (the default of a vehicle).
CALM = Disturbances()

"""Energy forecasts: fly the aircraft model forward from a state and answer the operator.

Will the battery last the night, with what margin, when is it full, what does it hold at
sunset.  The baselines (``orbit``, ``state-machine``) are flown as steady orbits
(:mod:`gcs_planner.forecast.steady`, vectorised over cases: a sweep's whole batch is one
call of :func:`forecast_many`); ``nmpc`` flies the NMPC in its loop over the in-memory link
(:func:`gcs_planner.nmpc.standalone.run_day`, minutes per day).

Units: SI inside (J, m, s, UNIX time); the summary's keys carry their unit (``_MJ``,
``_utc`` ISO 8601).
"""

from __future__ import annotations

import datetime as dt
import math
import time
from dataclasses import dataclass, field
from typing import Any, Sequence

import numpy as np

from sitl_aircraft.layout import STATE
from sitl_aircraft.mission import Station
from sitl_aircraft.params import AircraftParams, ConfigError
from sitl_aircraft.sun import SunTable

from gcs_planner.planners.baselines import DEFAULT_CLIMB_DEG
from gcs_planner.planners.stages import StageRule, infer_stage

from .steady import STEADY_DT_S, SteadyFlyer

__all__ = ["Forecast", "ForecastError", "forecast", "forecast_many", "PLANNERS", "iso_utc", "MAX_FORECAST_H"]

PLANNERS = ("state-machine", "orbit", "nmpc")
#: The longest forecast, h (ten days).
MAX_FORECAST_H = 240.0


class ForecastError(ValueError):
    """A forecast that cannot be made (bad start state, horizon out of range)."""


def iso_utc(t: float | None) -> str | None:
    """ISO 8601 UTC of a UNIX time (to the second), None for None."""
    if t is None or not math.isfinite(t):
        return None
    return dt.datetime.fromtimestamp(round(t), dt.timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ")


@dataclass
class Forecast:
    """One forecast: time series (UNIX ``t`` s, altitude ``h`` m, battery ``E`` J, negative where
    the battery would have run short: see :mod:`.steady`) and what it means for the operator
    (:meth:`summary`)."""

    planner: str
    t: np.ndarray
    h: np.ndarray
    E: np.ndarray
    capacity: float
    reserve: float  # J
    sunsets: list[float]
    sunrises: list[float]
    wall_s: float
    label: str = ""
    overrides: dict[str, Any] = field(default_factory=dict)
    utc_offset_h: float = 0.0

    def summary(self) -> dict[str, Any]:
        """The answer: ``E_end_MJ``, ``E_min_MJ`` and ``t_min_utc`` (lowest battery and when),
        ``margin_MJ`` (lowest battery above the reserve; negative: the energy missing to keep
        it, the battery's shortfall included), ``survives`` (never below the reserve, never empty),
        ``t_full_utc`` (first time the battery is full, else None), ``E_sunset_MJ`` (at the first
        sunset of the forecast, else None), ``t_empty_utc`` (the battery runs out, else None),
        ``wall_s``; and what was asked."""
        k_min = int(np.argmin(self.E))
        full = np.nonzero(self.E >= self.capacity * (1.0 - 1e-6))[0]
        empty = np.nonzero(self.E <= 0.0)[0]
        sunset = next((s for s in self.sunsets if self.t[0] <= s <= self.t[-1]), None)
        e_sunset = float(np.interp(sunset, self.t, self.E)) if sunset is not None else None
        e_low = float(self.E[k_min])  # negative: the shortfall
        e_min = max(e_low, 0.0)
        return {
            "planner": self.planner,
            "label": self.label,
            "set": dict(self.overrides),
            "t_start_utc": iso_utc(float(self.t[0])),
            "t_end_utc": iso_utc(float(self.t[-1])),
            "hours": float((self.t[-1] - self.t[0]) / 3600.0),
            "E_start_MJ": float(self.E[0] / 1e6),
            "E_end_MJ": max(float(self.E[-1]), 0.0) / 1e6,
            "E_min_MJ": e_min / 1e6,
            "t_min_utc": iso_utc(float(self.t[k_min])),
            "reserve_MJ": self.reserve / 1e6,
            "margin_MJ": (e_low - self.reserve) / 1e6,
            "survives": bool(e_low >= self.reserve and e_low > 0.0),
            "t_full_utc": iso_utc(float(self.t[full[0]])) if len(full) else None,
            "t_empty_utc": iso_utc(float(self.t[empty[0]])) if len(empty) else None,
            "E_sunset_MJ": e_sunset / 1e6 if e_sunset is not None else None,
            "t_sunset_utc": iso_utc(sunset),
            "capacity_MJ": self.capacity / 1e6,
            "h_end_m": float(self.h[-1]),
            "wall_s": self.wall_s,
        }


def _check(params: AircraftParams, state: np.ndarray, hours: float, reserve_soc: float) -> np.ndarray:
    x = np.asarray(state, dtype=float).reshape(-1)
    if x.shape != (len(STATE),) or not np.all(np.isfinite(x)):
        raise ForecastError(f"the start state must be {len(STATE)} finite numbers ({', '.join(STATE)}), got {state!r}")
    if not (0.0 <= x[STATE.E] <= params.battery.capacity * 1.0001):
        raise ForecastError(f"battery energy {x[STATE.E] / 1e6:.3f} MJ is outside [0, {params.battery.capacity / 1e6:.3f}] MJ of this aircraft")
    if not (0.0 < hours <= MAX_FORECAST_H):
        raise ForecastError(f"forecast hours = {hours!r} is out of range (0, {MAX_FORECAST_H:g}] h")
    if not (0.0 <= reserve_soc < 1.0):
        raise ForecastError(f"reserve state of charge = {reserve_soc!r} is out of range [0, 1)")
    return x


def _sun(params: AircraftParams, t0: float, hours: float) -> SunTable:
    return SunTable.compute(params.site, params.solar, t0 - 600.0, t0 + hours * 3600.0 + 600.0)


def forecast_many(params: AircraftParams, station: Station, t0: Sequence[float], states: Sequence[np.ndarray], *,
                  planner: str = "state-machine", hours: float = 24.0, reserve_soc: float = 0.0,
                  climb_gamma: float = math.radians(DEFAULT_CLIMB_DEG), dt: float = STEADY_DT_S,
                  sites: Sequence[Any] | None = None) -> list[Forecast]:
    """Forecasts of one aircraft from many starts (UNIX ``t0``, states (7,)), in one vectorised
    steady-orbit run; ``sites`` gives each case its own site (default: the aircraft's)."""
    tic = time.perf_counter()
    if planner == "nmpc":
        return [forecast(params, station, t, x, planner="nmpc", hours=hours, reserve_soc=reserve_soc) for t, x in zip(t0, states)]
    xs = np.stack([_check(params, x, hours, reserve_soc) for x in states])
    sites = list(sites) if sites is not None else [params.site] * len(xs)
    suns = [SunTable.compute(site, params.solar, t - 600.0, t + hours * 3600.0 + 600.0) for site, t in zip(sites, t0)]
    flyer = SteadyFlyer(params, planner, station, climb_gamma=climb_gamma, dt=dt)
    stage, h_level = infer_stage(StageRule.of(params), xs[:, STATE.h], xs[:, STATE.gamma], xs[:, STATE.E])
    n = max(1, int(math.ceil(hours * 3600.0 / dt - 1e-9)))
    run = flyer.fly(np.asarray(t0, dtype=float), xs[:, STATE.h], xs[:, STATE.E], xs[:, STATE.psi], stage, h_level, suns, n)
    wall = (time.perf_counter() - tic) / len(xs)
    out = []
    for i, (sun, site) in enumerate(zip(suns, sites)):
        rises, sets = sun.crossings()
        out.append(Forecast(planner=planner, t=run.t[i], h=run.h[i], E=run.E[i], capacity=params.battery.capacity,
                            reserve=reserve_soc * params.battery.capacity, sunsets=sets, sunrises=rises, wall_s=wall,
                            utc_offset_h=site.utc_offset_h))
    return out


def forecast(params: AircraftParams, station: Station, t0: float, state: np.ndarray, *, planner: str = "state-machine",
             hours: float = 24.0, reserve_soc: float = 0.0, climb_gamma: float = math.radians(DEFAULT_CLIMB_DEG),
             dt: float = STEADY_DT_S, nmpc_config: Any = None) -> Forecast:
    """Fly ``planner`` for ``hours`` from ``state`` (x, y, h, V, gamma, psi, E; SI) at UNIX time
    ``t0`` with the aircraft ``params`` on ``station``; the reserve is ``reserve_soc`` of the
    capacity."""
    if planner not in PLANNERS:
        raise ConfigError(f"unknown planner {planner!r}; choose one of {', '.join(PLANNERS)}")
    if planner != "nmpc":
        return forecast_many(params, station, [t0], [state], planner=planner, hours=hours, reserve_soc=reserve_soc,
                             climb_gamma=climb_gamma, dt=dt)[0]
    from gcs_planner.nmpc import NmpcConfig, NmpcSolver
    from gcs_planner.nmpc.standalone import run_day

    tic = time.perf_counter()
    x = _check(params, state, hours, reserve_soc)
    solver = NmpcSolver(params, nmpc_config or NmpcConfig(), station=station)
    r = run_day(hours=hours, params=params, solver=solver, start_utc=t0, x0=x)
    sun = _sun(params, t0, hours)
    rises, sets = sun.crossings()
    return Forecast(planner="nmpc", t=r.t, h=r.states[:, STATE.h], E=r.states[:, STATE.E], capacity=params.battery.capacity,
                    reserve=reserve_soc * params.battery.capacity, sunsets=sets, sunrises=rises,
                    wall_s=time.perf_counter() - tic, utc_offset_h=params.site.utc_offset_h)

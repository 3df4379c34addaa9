"""Energy forecasts: fly the aircraft model forward from a state and answer the operator.

Will the battery last the night, with what margin, when is it full, what does it hold at
sunset.  Every planner but ``nmpc-loop`` is flown as steady orbits
(:mod:`gcs_planner.forecast.steady`, vectorised over cases: a sweep's whole batch is one
call of :func:`forecast_many`): ``nmpc`` the NMPC's day as a steady schedule
(:mod:`gcs_planner.forecast.nmpc_day`, a second or less), ``orbit`` and ``state-machine`` the
baselines; ``nmpc-loop`` flies the NMPC itself in its loop over the in-memory link, minutes
per day: that needs a run, so the caller passes one in (a :class:`LoopFlyer`, e.g.
:func:`gcs_planner.runs.standalone.fly_nmpc_loop`); this package never imports the loop.

The night: every forecast covers at least the state's coming night (:func:`night_window`):
from the state through the next sunset and the sunrise after it to the morning's lowest
battery, the first step after that sunrise at which the battery stops falling (the net power
into it has turned positive).  A longer ``hours`` is flown in full; a shorter one is extended
to the end of the night.

Units: SI inside (J, m, s, UNIX time); the summary's keys carry their unit (``_MJ``,
``_utc`` ISO 8601).
"""

from __future__ import annotations

import datetime as dt
import math
import time
from dataclasses import dataclass, field
from typing import Any, Callable, Protocol, Sequence

import numpy as np

from gcs_planner.errors import InputError
from gcs_planner.planners.baselines import DEFAULT_CLIMB_DEG
from gcs_planner.planners.stages import StageRule, infer_stage
from sitl_aircraft.layout import STATE
from sitl_aircraft.mission import Station
from sitl_aircraft.params import AircraftParams, ConfigError, Site
from sitl_aircraft.sun import SunTable

from .steady import STEADY_DT_S, SteadyFlyer

__all__ = [
    "Forecast",
    "ForecastError",
    "forecast",
    "forecast_many",
    "night_window",
    "planner_of_run",
    "PLANNERS",
    "iso_utc",
    "LoopFlyer",
    "MorningWatch",
    "MAX_FORECAST_H",
]

PLANNERS = ("nmpc", "state-machine", "orbit", "nmpc-loop")
#: Planners flown as steady orbits (the rest fly the loop).
STEADY_PLANNERS = ("nmpc", "state-machine", "orbit")
#: The night's search ends at the latest this long after its sunrise, h: the battery of every
#: aircraft measured turns within 1.5 h (the morning's lowest point).
MORNING_MAX_H = 6.0
#: An NMPC flown in its loop (``nmpc-loop``, about 0.1-0.5 s of CPU a period) stops once the
#: morning's lowest battery is behind it: this long after the lowest battery seen since sunrise, s,
#: with the battery this share of the capacity above it (:class:`MorningWatch`).
MORNING_CONFIRM_S = 3600.0
MORNING_CONFIRM_RISE = 0.01
#: sin of the apparent horizon's elevation (-0.833 deg: the standard sunrise).
APPARENT_HORIZON = math.sin(math.radians(-0.833))
#: The longest forecast, h (ten days).
MAX_FORECAST_H = 240.0


class ForecastError(InputError, ValueError):
    """A forecast that cannot be made (bad start state, horizon out of range)."""


class LoopFlyer(Protocol):
    """Flies the NMPC in its planner loop on the truth, in memory: from ``state`` (SI, the 7
    states) at UNIX ``t0`` for ``hours``, with the aircraft ``params`` on ``station`` and the
    NMPC configuration ``nmpc_config`` (None: the defaults), or until ``stop`` (called with the
    vehicle's time, UNIX s, and battery, J, before each plan) says True.  Returns the 1 s truth:
    times (UNIX s, (n+1,)) and states ((n+1, 7), :data:`sitl_aircraft.layout.STATE`)."""

    def __call__(
        self,
        params: AircraftParams,
        station: Station,
        t0: float,
        state: np.ndarray,
        hours: float,
        nmpc_config: Any = None,
        stop: Callable[[float, float], bool] | None = None,
    ) -> tuple[np.ndarray, np.ndarray]: ...


@dataclass
class MorningWatch:
    """Ends an expensive flight once the morning's lowest point is behind it (``stop`` of a
    :class:`LoopFlyer`): True at a vehicle time ``t`` (UNIX s) of at least ``not_before`` that is
    :data:`MORNING_CONFIRM_S` after the lowest battery seen since ``rise`` (the sunrise), with the
    battery ``E`` (J) :data:`MORNING_CONFIRM_RISE` of ``capacity`` (J) above that lowest.  A battery
    that does not turn is flown to the end of the search (``MORNING_MAX_H`` after the sunrise) as
    before.  What the forecast keeps ends at the night's end (or ``hours``), so the flight
    after it only confirmed the turn: the forecast is the same, flown in about half the time."""

    rise: float
    not_before: float
    capacity: float
    e_min: float = math.inf
    t_min: float = math.nan

    def __call__(self, t: float, E: float) -> bool:
        if t < self.rise:
            return False
        if E < self.e_min:
            self.e_min, self.t_min = E, t
        return (
            t >= self.not_before
            and t - self.t_min >= MORNING_CONFIRM_S
            and E >= self.e_min + MORNING_CONFIRM_RISE * self.capacity
        )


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
    night_end: float | None = None  # UNIX s: the morning's lowest point that ends the night window
    wind: str = "calm"  # the wind field flown (its sitl_aircraft.wind describe())
    drift: np.ndarray | None = None  # m carried downwind at each t (None: calm air)
    t_station_lost: float | None = None  # UNIX s: from when no allowed altitude holds the station in the wind
    station_lost_reason: str | None = None  # why, one line

    def summary(self) -> dict[str, Any]:
        """The answer: ``E_end_MJ``, ``E_min_MJ`` and ``t_min_utc`` (lowest battery and when),
        ``margin_MJ`` (lowest battery above the reserve; negative: the energy missing to keep
        it, the battery's shortfall included), ``survives`` (never below the reserve, never empty),
        ``t_full_utc`` (first time the battery is full, else None), ``E_sunset_MJ`` (at the first
        sunset of the forecast, else None), ``t_empty_utc`` (the battery runs out, else None),
        ``wall_s``; and what was asked.  The series always covers the coming night
        (``t_night_end_utc``: its morning's lowest point).

        The wind, apart from the battery: ``wind`` (the field flown), ``station_held`` (False
        once the wind at every allowed altitude is more than the aircraft can hold within the hard radius:
        :mod:`sitl_aircraft.station_hold`), ``t_station_lost_utc`` (from when, else None),
        ``station_lost_reason`` and ``drift_max_m`` (the farthest the wind carries the
        aircraft downwind at the altitudes flown, m).  ``survives`` is the battery's verdict
        alone: a station lost to the wind is not a battery that runs out."""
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
            "t_night_end_utc": iso_utc(self.night_end),
            "wind": self.wind,
            "station_held": self.t_station_lost is None,
            "t_station_lost_utc": iso_utc(self.t_station_lost),
            "station_lost_reason": self.station_lost_reason,
            "drift_max_m": float(np.max(self.drift)) if self.drift is not None and self.drift.size else 0.0,
            "wall_s": self.wall_s,
        }


def _check(params: AircraftParams, state: np.ndarray, hours: float, reserve_soc: float) -> np.ndarray:
    x = np.asarray(state, dtype=float).reshape(-1)
    if x.shape != (len(STATE),) or not np.all(np.isfinite(x)):
        raise ForecastError(f"the start state must be {len(STATE)} finite numbers ({', '.join(STATE)}), got {state!r}")
    if not (0.0 <= x[STATE.E] <= params.battery.capacity * 1.0001):
        raise ForecastError(
            f"battery energy {x[STATE.E] / 1e6:.3f} MJ is outside [0, "
            f"{params.battery.capacity / 1e6:.3f}] MJ of this aircraft"
        )
    if not (0.0 <= hours <= MAX_FORECAST_H):
        raise ForecastError(f"forecast hours = {hours!r} is out of range [0, {MAX_FORECAST_H:g}] h")
    if not (0.0 <= reserve_soc < 1.0):
        raise ForecastError(f"reserve state of charge = {reserve_soc!r} is out of range [0, 1)")
    return x


#: The step of the sun table :func:`night_window` finds sunset and sunrise on, s (a divisor of a day).
NIGHT_STEP_S = 300.0


def night_window(site: Site, solar: Any, t0: float) -> tuple[float | None, float | None]:
    """(sunset, sunrise) of the night a state at UNIX ``t0`` faces: with the sun up, the next
    sunset and the sunrise after it; with the sun down, (None, the next sunrise).  (None, None)
    where the sun does not set or rise within two days (polar day or night).  The sun counts
    as up from the apparent sunrise (its centre 0.833 deg below the horizon, refraction and
    its radius), so the dawn state of a day faces the night that ends that day, not the few
    minutes before its own geometric sunrise.  The sun is tabulated every 5 min of UTC (on
    whole days: one table a day for the states of every hour, read back, not computed again)."""
    sun = SunTable.of_days(site, solar, math.floor(t0 / NIGHT_STEP_S) * NIGHT_STEP_S, t0 + 2.0 * 86400.0, NIGHT_STEP_S)
    rises, sets = sun.crossings(t0 - 300.0, t0 + 2.0 * 86400.0)  # within the two days
    up = float(sun.sample(np.array([t0])).u[0]) > APPARENT_HORIZON
    sunset = next((s for s in sets if s > t0), None) if up else None
    if up and sunset is None:
        return None, None
    rise = next((r for r in rises if r > (sunset if sunset is not None else t0)), None)
    return (sunset, rise) if rise is not None else (None, None)


def _night_steps(site: Site, solar: Any, t0: float, hours: float, dt: float) -> tuple[int, float | None]:
    """Steps of ``dt`` to fly from ``t0``: ``hours`` or through the night's sunrise plus
    :data:`MORNING_MAX_H`, whichever is longer; and that sunrise (None: no night, 24 h)."""
    _, rise = night_window(site, solar, t0)
    span = max(hours * 3600.0, (rise - t0 + MORNING_MAX_H * 3600.0) if rise is not None else (hours or 24.0) * 3600.0)
    return max(1, int(math.ceil(span / dt - 1e-9))), rise


def _night_end(t: np.ndarray, E: np.ndarray, rise: float | None) -> int | None:
    """Index of the morning's lowest point: the lowest battery within :data:`MORNING_MAX_H`
    after ``rise`` (None without a sunrise, or if the battery still falls at the end)."""
    if rise is None:
        return None
    k0 = int(np.searchsorted(t, rise))
    k1 = int(np.searchsorted(t, rise + MORNING_MAX_H * 3600.0, side="right"))
    if k0 >= t.size:
        return None
    k = k0 + int(np.argmin(E[k0:k1]))
    return k if k < k1 - 1 else None


def _cut(t: np.ndarray, E: np.ndarray, t0: float, hours: float, rise: float | None) -> tuple[int, float | None]:
    """Samples kept of a forecast (through its night and at least ``hours``) and the night's end."""
    k_end = _night_end(t, E, rise)
    night_end = float(t[k_end]) if k_end is not None else None
    k_hours = int(np.searchsorted(t, t0 + hours * 3600.0 - 1e-6))
    keep = max(k_hours, k_end if k_end is not None else t.size - 1) + 1
    return min(keep, t.size), night_end


def planner_of_run(planner: str | None) -> str:
    """The forecast planner that models a run's planner: the NMPC's day for ``nmpc`` and
    ``day-optimal`` (the day optimum the NMPC approaches), the baselines for themselves."""
    return planner if planner in ("orbit", "state-machine") else "nmpc"


def forecast_many(
    params: AircraftParams,
    station: Station,
    t0: Sequence[float],
    states: Sequence[np.ndarray],
    *,
    planner: str = "nmpc",
    hours: float = 0.0,
    reserve_soc: float = 0.0,
    climb_gamma: float = math.radians(DEFAULT_CLIMB_DEG),
    dt: float = STEADY_DT_S,
    sites: Sequence[Any] | None = None,
    fly_loop: LoopFlyer | None = None,
    winds: Sequence[Any] | None = None,
) -> list[Forecast]:
    """Forecasts of one aircraft from many starts (UNIX ``t0``, states (7,)), in one vectorised
    steady-orbit run, each through its coming night and at least ``hours``; ``sites`` gives
    each case its own site (default: the aircraft's), ``winds`` its own wind field
    (:class:`sitl_aircraft.wind.WindField`, None: calm; default: calm for all); ``fly_loop``
    flies ``nmpc-loop``."""
    tic = time.perf_counter()
    if planner not in STEADY_PLANNERS:
        return [
            forecast(
                params,
                station,
                t,
                x,
                planner=planner,
                hours=hours,
                reserve_soc=reserve_soc,
                fly_loop=fly_loop,
                wind=winds[i] if winds is not None else None,
            )
            for i, (t, x) in enumerate(zip(t0, states))
        ]
    xs = np.stack([_check(params, x, hours, reserve_soc) for x in states])
    t0 = np.asarray(t0, dtype=float)
    sites = list(sites) if sites is not None else [params.site] * len(xs)
    steps = [_night_steps(site, params.solar, t, hours, dt) for site, t in zip(sites, t0)]
    n = max(k for k, _ in steps)
    suns = [SunTable.of_days(site, params.solar, t - 600.0, t + n * dt + 600.0) for site, t in zip(sites, t0)]
    flyer = SteadyFlyer(params, planner, station, climb_gamma=climb_gamma, dt=dt)
    # the state machine's stage at a state seen without its history: from the energy balance
    surplus = flyer.level_surplus(
        t0, np.clip(xs[:, STATE.h], params.limits.h_min, params.limits.h_max), xs[:, STATE.psi], suns
    )
    stage, h_level = infer_stage(StageRule.of(params), xs[:, STATE.h], surplus, xs[:, STATE.E])
    winds = list(winds) if winds is not None else [None] * len(xs)
    if len(winds) != len(xs):
        raise ForecastError(f"{len(winds)} wind fields for {len(xs)} forecasts")
    run = flyer.fly(t0, xs[:, STATE.h], xs[:, STATE.E], xs[:, STATE.psi], stage, h_level, suns, n, winds=winds)
    wall = (time.perf_counter() - tic) / len(xs)
    out = []
    for i, (sun, site) in enumerate(zip(suns, sites)):
        keep, night_end = _cut(run.t[i], run.E[i], t0[i], hours, steps[i][1])
        rises, sets = sun.crossings(t0[i] - 600.0, t0[i] + n * dt + 600.0)
        f = Forecast(
            planner=planner,
            t=run.t[i, :keep],
            h=run.h[i, :keep],
            E=run.E[i, :keep],
            capacity=params.battery.capacity,
            reserve=reserve_soc * params.battery.capacity,
            sunsets=sets,
            sunrises=rises,
            wall_s=wall,
            utc_offset_h=site.utc_offset_h,
            night_end=night_end,
        )
        if winds[i] is not None:
            f.wind = winds[i].describe()
        if run.drift is not None and run.wind_excess is not None:
            f.drift = run.drift[i, :keep]
            lost = np.nonzero(run.wind_excess[i, :keep] > 0.0)[0]
            if lost.size:
                f.t_station_lost = float(run.t[i, lost[0]])
                f.station_lost_reason = (
                    flyer.wind_steps.lost_text(i, int(lost[0])) if flyer.wind_steps is not None else None
                )
        out.append(f)
    return out


def forecast(
    params: AircraftParams,
    station: Station,
    t0: float,
    state: np.ndarray,
    *,
    planner: str = "nmpc",
    hours: float = 0.0,
    reserve_soc: float = 0.0,
    climb_gamma: float = math.radians(DEFAULT_CLIMB_DEG),
    dt: float = STEADY_DT_S,
    nmpc_config: Any = None,
    fly_loop: LoopFlyer | None = None,
    wind: Any = None,
) -> Forecast:
    """Fly ``planner`` from ``state`` (x, y, h, V, gamma, psi, E; SI) at UNIX time ``t0`` with
    the aircraft ``params`` on ``station`` through the coming night and for at least ``hours``
    (0: the night alone); the reserve is ``reserve_soc`` of the capacity; ``wind`` the wind
    field flown (:class:`sitl_aircraft.wind.WindField`; None: calm air).  ``nmpc-loop`` is
    flown by ``fly_loop`` (required for it), in calm air only (its in-memory vehicle has no
    wind): a wind is a :class:`ForecastError`."""
    if planner not in PLANNERS:
        raise ConfigError(f"unknown planner {planner!r}; choose one of {', '.join(PLANNERS)}")
    if planner in STEADY_PLANNERS:
        return forecast_many(
            params,
            station,
            [t0],
            [state],
            planner=planner,
            hours=hours,
            reserve_soc=reserve_soc,
            climb_gamma=climb_gamma,
            dt=dt,
            winds=[wind],
        )[0]
    if wind is not None and not wind.calm:
        raise ForecastError(
            f"planner nmpc-loop flies calm air (its in-memory vehicle has no wind): forecast the wind "
            f"{wind.describe()} with nmpc (the NMPC's day model), or give --wind calm"
        )
    if fly_loop is None:
        raise ConfigError(f"planner {planner!r} flies the NMPC in its loop: it needs a loop flyer (fly_loop)")
    tic = time.perf_counter()
    x = _check(params, state, hours, reserve_soc)
    n, rise = _night_steps(params.site, params.solar, t0, hours, 60.0)
    watch = MorningWatch(rise, t0 + hours * 3600.0, params.battery.capacity) if rise is not None else None
    t, states = fly_loop(params, station, t0, x, n / 60.0, nmpc_config, stop=watch)
    keep, night_end = _cut(t, states[:, STATE.E], t0, hours, rise)
    sun = SunTable.of_days(params.site, params.solar, t0 - 600.0, t0 + n * 60.0 + 600.0)
    rises, sets = sun.crossings(t0 - 600.0, t0 + n * 60.0 + 600.0)
    return Forecast(
        planner=planner,
        t=t[:keep],
        h=states[:keep, STATE.h],
        E=states[:keep, STATE.E],
        capacity=params.battery.capacity,
        reserve=reserve_soc * params.battery.capacity,
        sunsets=sets,
        sunrises=rises,
        wall_s=time.perf_counter() - tic,
        utc_offset_h=params.site.utc_offset_h,
        night_end=night_end,
    )

"""The sun over one mission day, precomputed once with pvlib and interpolated.

pvlib's SPA gives the sun position; Kasten-Young (1989) gives the relative air mass of the
geometric zenith; Spencer's formula with the configured solar constant gives the
extraterrestrial irradiance E0.  The day is tabulated on a 1-minute grid (as the paper did
with SMARTS) and linearly interpolated, so a model evaluation never calls pvlib.

Daylight is the geometric zenith below 90 deg; across the sunrise and sunset minute the
daylight fraction (which multiplies E0) interpolates linearly from 0 to 1, as the paper's
linearly interpolated SMARTS data did.

A computed table is kept on disk (:mod:`sitl_aircraft.disk_cache`), one per site, solar
constant, span, step and pvlib version, and read back instead of computed: every process of a
rehearsal (vehicle, ground station, NMPC solver) needs the same day, and importing pandas
and pvlib costs about a second each time.  :meth:`SunTable.of_days` asks for whole UTC days, so
that a process asking at times of its own (a forecast from any state) reads the table the
first such request computed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

import numpy as np

from .disk_cache import CACHE_ENV, cache_dir, cache_file, read_arrays, write_arrays
from .model.dynamics import SunSample
from .params import Site, SolarInput

__all__ = ["SunTable", "GRID_STEP_S", "HORIZON_AIRMASS", "CACHE_ENV", "cache_dir"]


GRID_STEP_S = 60.0
#: A UTC day, s (the tiles of :meth:`SunTable.of_days`).
DAY_S = 86400.0
#: Air mass used where the sun is down (Kasten-Young at zenith 90 deg); multiplied by a zero
#: daylight fraction there, it only keeps the formula finite.
HORIZON_AIRMASS = 37.92


@dataclass(frozen=True)
class SunTable:
    """Sun data of one day on a uniform grid of UNIX times ``t`` (s, UTC).

    Arrays: ``n, e, u`` unit sun vector (north, east, up); ``e0`` extraterrestrial irradiance
    times daylight fraction (W/m^2); ``airmass`` relative air mass; ``zenith``, ``azimuth``
    geometric zenith and azimuth (rad, azimuth clockwise from north).
    """

    t: np.ndarray
    n: np.ndarray
    e: np.ndarray
    u: np.ndarray
    e0: np.ndarray
    airmass: np.ndarray
    zenith: np.ndarray
    azimuth: np.ndarray

    @classmethod
    def compute(
        cls, site: Site, solar: SolarInput, t_start: float, t_end: float, step: float = GRID_STEP_S
    ) -> "SunTable":
        """Tabulate the sun from ``t_start`` to ``t_end`` (UNIX s) every ``step`` s with pvlib,
        or read the table computed before from the cache (module docstring)."""
        path = _cache_file(site, solar, t_start, t_end, step)
        table = _read(path) if path is not None else None
        if table is None:
            table = cls._compute(site, solar, t_start, t_end, step)
            if path is not None:
                _write(path, table)
        return table

    @classmethod
    def of_days(
        cls, site: Site, solar: SolarInput, t_start: float, t_end: float, step: float = GRID_STEP_S
    ) -> "SunTable":
        """A table covering ``t_start`` to ``t_end`` (UNIX s) on whole UTC days, on the grid of
        :meth:`compute` from ``t_start`` (the same instants, every ``step`` s, continued back to
        the day's first one): the same table (and cache file) for every span within the same
        days on the same grid, where :meth:`compute`'s table is the span's own.  For the tables
        a process asks for at times of its own (a forecast from any state): read back, not
        computed with pvlib each time; sampled at ``t_start + k step``, the values are
        :meth:`compute`'s (an instant off the grid interpolates between other points: the air
        mass near the horizon is far from linear, 0.05 MJ over a summer day)."""
        if not 0.0 < step <= DAY_S:
            raise ValueError(f"SunTable.of_days: step {step!r} s is not in (0, 1 day]")
        day0 = math.floor(t_start / DAY_S) * DAY_S
        g0 = t_start - math.floor((t_start - day0) / step) * step  # the grid's first instant of the day
        days = max(1, math.ceil((t_end - day0) / DAY_S))
        n = math.ceil((day0 + days * DAY_S - g0) / step)
        return cls.compute(site, solar, g0, g0 + n * step, step)

    @classmethod
    def _compute(cls, site: Site, solar: SolarInput, t_start: float, t_end: float, step: float) -> "SunTable":
        import pandas as pd
        import pvlib

        n_pts = int(np.ceil((t_end - t_start) / step)) + 1
        t = t_start + step * np.arange(n_pts)
        times = pd.DatetimeIndex(pd.to_datetime(t, unit="s", utc=True))
        pos = pvlib.solarposition.get_solarposition(times, site.latitude_deg, site.longitude_deg, method="nrel_numpy")
        zen_deg = pos["zenith"].to_numpy(dtype=float)
        az = np.radians(pos["azimuth"].to_numpy(dtype=float))
        zen = np.radians(zen_deg)
        am = pvlib.atmosphere.get_relative_airmass(np.minimum(zen_deg, 90.0), model="kastenyoung1989")
        am = np.nan_to_num(np.asarray(am, dtype=float), nan=HORIZON_AIRMASS)
        e0 = np.asarray(
            pvlib.irradiance.get_extra_radiation(times, solar_constant=solar.solar_constant, method="spencer"),
            dtype=float,
        )
        day = (zen_deg < 90.0).astype(float)
        sz = np.sin(zen)
        return cls(
            t=t, n=np.cos(az) * sz, e=np.sin(az) * sz, u=np.cos(zen), e0=e0 * day, airmass=am, zenith=zen, azimuth=az
        )

    @classmethod
    def rises_and_sets(
        cls, site: Site, solar: SolarInput, t_start: float, t_end: float
    ) -> tuple[list[float], list[float]]:
        """:meth:`crossings` of the table :meth:`compute` gives from ``t_start`` to ``t_end``
        (UNIX s), the same numbers; only they are kept on disk, not the table (a sweep over a
        year asks for a dawn a case: some 90 kB a table against a few hundred bytes)."""
        path = _cache_file(site, solar, t_start, t_end, GRID_STEP_S, kind="crossings")
        kept = read_arrays(path, ["rises", "sets"])
        if kept is not None and all(a.ndim == 1 for a in kept.values()):
            return [float(t) for t in kept["rises"]], [float(t) for t in kept["sets"]]
        rises, sets = cls._compute(site, solar, t_start, t_end, GRID_STEP_S).crossings()
        if path is not None:
            write_arrays(path, {"rises": np.asarray(rises, dtype=float), "sets": np.asarray(sets, dtype=float)})
        return rises, sets

    def sample(self, t: Any) -> SunSample:
        """The sun at UNIX time(s) ``t`` by linear interpolation (floats for a scalar ``t``)."""
        tt = np.asarray(t, dtype=float)
        if tt.min(initial=np.inf) < self.t[0] - 1e-6 or tt.max(initial=-np.inf) > self.t[-1] + 1e-6:
            raise ValueError(f"time {t} outside the sun table [{self.t[0]}, {self.t[-1]}]")
        vals = [np.interp(tt, self.t, a) for a in (self.n, self.e, self.u, self.e0, self.airmass)]
        if tt.ndim == 0:
            return SunSample(*(float(v) for v in vals))
        return SunSample(*vals)

    def crossings(self, t_from: float = -math.inf, t_to: float = math.inf) -> tuple[list[float], list[float]]:
        """Sunrise and sunset UNIX times in the table (geometric zenith crossing 90 deg,
        linearly interpolated between grid points), those from ``t_from`` to ``t_to`` (s)."""
        c = self.u  # cos(zenith)
        rises, sets = [], []
        for i in np.nonzero(np.sign(c[:-1]) != np.sign(c[1:]))[0]:
            frac = c[i] / (c[i] - c[i + 1])
            tc = float(self.t[i] + frac * (self.t[i + 1] - self.t[i]))
            if t_from <= tc <= t_to:
                (rises if c[i + 1] > c[i] else sets).append(tc)
        return rises, sets


def _cache_file(
    site: Site, solar: SolarInput, t_start: float, t_end: float, step: float, kind: str = "sun"
) -> Path | None:
    from importlib.metadata import PackageNotFoundError, version

    if cache_dir() is None:
        return None
    try:
        pv = version("pvlib")
    except PackageNotFoundError:
        pv = "?"
    return cache_file(kind, (site.latitude_deg, site.longitude_deg, solar.solar_constant, t_start, t_end, step, pv))


def _read(path: Path | None) -> SunTable | None:
    """The table in ``path``; None when there is none or it is not a whole table."""
    arrays = read_arrays(path, [f.name for f in fields(SunTable)])
    if arrays is None:
        return None
    n = arrays["t"].shape
    if len(n) != 1 or n[0] < 2 or any(a.shape != n for a in arrays.values()):
        return None
    return SunTable(**arrays)


def _write(path: Path | None, table: SunTable) -> None:
    write_arrays(path, {fl.name: getattr(table, fl.name) for fl in fields(SunTable)})

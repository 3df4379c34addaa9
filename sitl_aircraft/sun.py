"""The sun over one mission day, precomputed once with pvlib and interpolated.

pvlib's SPA gives the sun position; Kasten-Young (1989) gives the relative air mass of the
geometric zenith; Spencer's formula with the configured solar constant gives the
extraterrestrial irradiance E0.  The day is tabulated on a 1-minute grid (as the paper did
with SMARTS) and linearly interpolated, so a model evaluation never calls pvlib.

Daylight is the geometric zenith below 90 deg; across the sunrise and sunset minute the
daylight fraction (which multiplies E0) interpolates linearly from 0 to 1, as the paper's
linearly interpolated SMARTS data did.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from .model.dynamics import SunSample
from .params import Site, SolarInput

__all__ = ["SunTable", "GRID_STEP_S", "HORIZON_AIRMASS"]

GRID_STEP_S = 60.0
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
        """Tabulate the sun from ``t_start`` to ``t_end`` (UNIX s) every ``step`` s with pvlib."""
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

    def sample(self, t: Any) -> SunSample:
        """The sun at UNIX time(s) ``t`` by linear interpolation (floats for a scalar ``t``)."""
        tt = np.asarray(t, dtype=float)
        if tt.min(initial=np.inf) < self.t[0] - 1e-6 or tt.max(initial=-np.inf) > self.t[-1] + 1e-6:
            raise ValueError(f"time {t} outside the sun table [{self.t[0]}, {self.t[-1]}]")
        vals = [np.interp(tt, self.t, a) for a in (self.n, self.e, self.u, self.e0, self.airmass)]
        if tt.ndim == 0:
            return SunSample(*(float(v) for v in vals))
        return SunSample(*vals)

    def crossings(self) -> tuple[list[float], list[float]]:
        """Sunrise and sunset UNIX times in the table (geometric zenith crossing 90 deg,
        linearly interpolated between grid points)."""
        c = self.u  # cos(zenith)
        rises, sets = [], []
        for i in np.nonzero(np.sign(c[:-1]) != np.sign(c[1:]))[0]:
            frac = c[i] / (c[i] - c[i + 1])
            tc = float(self.t[i] + frac * (self.t[i + 1] - self.t[i]))
            (rises if c[i + 1] > c[i] else sets).append(tc)
        return rises, sets

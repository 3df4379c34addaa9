"""The sun over one mission day, precomputed once with pvlib and interpolated.

pvlib's SPA gives the sun position; Kasten-Young (1989) gives the relative air mass of the
geometric zenith; Spencer's formula with the configured solar constant gives the
extraterrestrial irradiance E0.  The day is tabulated on a 1-minute grid (as the paper did
with SMARTS) and linearly interpolated, so a model evaluation never calls pvlib.

Daylight is the geometric zenith below 90 deg; across the sunrise and sunset minute the
daylight fraction (which multiplies E0) interpolates linearly from 0 to 1, as the paper's
linearly interpolated SMARTS data did.

A computed table is kept on disk (``$HALE_SUN_CACHE``, else ``$XDG_CACHE_HOME/hale-sun`` or
``~/.cache/hale-sun``; ``HALE_SUN_CACHE=`` empty: none), one ``.npz`` per site, solar
constant, span, step and pvlib version, and read back instead of computed: every process of a
rehearsal (vehicle, ground station, forecast worker) needs the same day, and importing pandas
and pvlib costs about a second each time.  The arrays read are the ones computed (float64,
bit for bit); a file that cannot be read or does not hold the table is computed again.
"""

from __future__ import annotations

import hashlib
import os
import tempfile
import zipfile
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

import numpy as np

from .model.dynamics import SunSample
from .params import Site, SolarInput

__all__ = ["SunTable", "GRID_STEP_S", "HORIZON_AIRMASS", "CACHE_ENV", "cache_dir"]

#: The environment variable naming the directory of computed tables (empty: no cache).
CACHE_ENV = "HALE_SUN_CACHE"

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


def cache_dir() -> Path | None:
    """Where computed tables are kept (module docstring); None: not kept."""
    env = os.environ.get(CACHE_ENV)
    if env is not None:
        return Path(env) if env else None
    xdg = os.environ.get("XDG_CACHE_HOME")
    return (Path(xdg) if xdg else Path.home() / ".cache") / "hale-sun"


def _cache_file(site: Site, solar: SolarInput, t_start: float, t_end: float, step: float) -> Path | None:
    d = cache_dir()
    if d is None:
        return None
    from importlib.metadata import PackageNotFoundError, version

    try:
        pv = version("pvlib")
    except PackageNotFoundError:
        pv = "?"
    key = repr((site.latitude_deg, site.longitude_deg, solar.solar_constant, t_start, t_end, step, pv))
    return d / f"sun-{hashlib.sha256(key.encode()).hexdigest()[:32]}.npz"


def _read(path: Path) -> SunTable | None:
    """The table in ``path``; None when there is none or it is not a whole table."""
    try:
        with np.load(path, allow_pickle=False) as z:
            arrays = {f.name: np.array(z[f.name], dtype=float) for f in fields(SunTable)}
    except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile):
        return None
    n = arrays["t"].shape
    if len(n) != 1 or n[0] < 2 or any(a.shape != n or not np.all(np.isfinite(a)) for a in arrays.values()):
        return None
    return SunTable(**arrays)


def _write(path: Path, table: SunTable) -> None:
    """Keep ``table`` in ``path`` (written aside and renamed: a reader never sees half a file);
    a cache that cannot be written is skipped."""
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=path.parent, suffix=".tmp")
        try:
            with os.fdopen(fd, "wb") as f:
                np.savez(f, **{fl.name: getattr(table, fl.name) for fl in fields(SunTable)})
            os.replace(tmp, path)
        except BaseException:
            Path(tmp).unlink(missing_ok=True)
            raise
    except OSError:
        pass

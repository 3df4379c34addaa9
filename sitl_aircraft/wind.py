"""Horizontal wind as a function of altitude and time: the wind fields of the truth model.

A wind field answers :meth:`WindField.at`: the wind (north, east components, m/s, the
direction it blows *towards*, as the truth's ground track adds it) at altitudes ``h`` (m) and
UNIX times ``t`` (s).  Speeds and directions at the edges follow MAVLink's ``WIND`` message:
``speed`` m/s and ``from_deg`` the direction the wind blows FROM, clockwise from north.

Fields (:func:`parse_wind` reads them from one text, as the command line and the TOML give it):

* ``calm``;
* ``SPEED@FROM_DEG``: a uniform wind, the same at every altitude and time (``15@270``: 15 m/s
  from the west);
* ``climatology[:P]``: the built-in radiosonde climatology (:func:`climatology_profile`) at
  the site's latitude, the day of the run and the speed percentile ``P`` (25-99, default 50);
* ``FILE.csv``: a user's table with the header ``altitude_m,speed_mps,from_deg[,time_utc]``,
  interpolated linearly in altitude (on the north and east components, clamped to the
  table's range) and in time (between the table's times, ISO 8601 UTC, clamped).

A field is a frozen value: the same field gives the same wind, so runs are repeatable; its
:meth:`~WindField.describe` is what ``/config`` records.
"""

from __future__ import annotations

import csv
import datetime as dt
import math
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np

from .params import ConfigError

__all__ = [
    "WindField",
    "Calm",
    "TableWind",
    "parse_wind",
    "climatology_profile",
    "CALM_WIND",
    "components",
    "speed_from",
]

#: The speed percentiles the climatology tabulates (fractions).
_CLIMATOLOGY = Path(__file__).with_name("data") / "wind" / "climatology.npz"
#: The largest wind speed a field may hold, m/s (a typing error, not a stratospheric wind).
MAX_WIND_MPS = 150.0


def components(speed: Any, from_deg: Any) -> tuple[np.ndarray, np.ndarray]:
    """(north, east) m/s of a wind of ``speed`` m/s blowing FROM ``from_deg`` (clockwise from north)."""
    a = np.radians(np.asarray(from_deg, dtype=float))
    s = np.asarray(speed, dtype=float)
    return -s * np.cos(a), -s * np.sin(a)


def speed_from(north: Any, east: Any) -> tuple[np.ndarray, np.ndarray]:
    """(speed m/s, from_deg in [0, 360)) of a wind (north, east) m/s."""
    n, e = np.asarray(north, dtype=float), np.asarray(east, dtype=float)
    return np.hypot(n, e), np.mod(np.degrees(np.arctan2(-e, -n)), 360.0)


class WindField:
    """A wind field (the module docstring)."""

    def at(self, h: Any, t: Any) -> tuple[np.ndarray, np.ndarray]:
        """(north, east) wind, m/s, at altitudes ``h`` (m) and UNIX times ``t`` (s), broadcast."""
        raise NotImplementedError

    def describe(self) -> str:
        """The text that gives this field back to :func:`parse_wind` (recorded in ``/config``)."""
        raise NotImplementedError

    @property
    def calm(self) -> bool:
        return False


@dataclass(frozen=True)
class Calm(WindField):
    """No wind."""

    def at(self, h: Any, t: Any) -> tuple[np.ndarray, np.ndarray]:
        z = np.zeros(np.broadcast(np.asarray(h, dtype=float), np.asarray(t, dtype=float)).shape)
        return z, z.copy()

    def describe(self) -> str:
        return "calm"

    @property
    def calm(self) -> bool:
        return True


CALM_WIND = Calm()


@dataclass(frozen=True)
class TableWind(WindField):
    """A wind table: ``altitude_m`` (n,) increasing, ``north`` / ``east`` (k, n) m/s at the
    ``times`` (k,) UNIX s (k = 1: steady), interpolated linearly in altitude and time and
    clamped at the ends.  ``source`` is how it was given (its :meth:`describe`)."""

    altitude_m: tuple[float, ...]
    times: tuple[float, ...]
    north: tuple[tuple[float, ...], ...]
    east: tuple[tuple[float, ...], ...]
    source: str

    def __post_init__(self) -> None:
        h = np.asarray(self.altitude_m, dtype=float)
        n, e = np.asarray(self.north, dtype=float), np.asarray(self.east, dtype=float)
        if h.ndim != 1 or h.size < 1 or np.any(np.diff(h) <= 0.0) or not np.all(np.isfinite(h)):
            raise ConfigError(f"wind {self.source}: altitudes must be finite and increasing, got {h.tolist()}")
        if n.shape != (len(self.times), h.size) or e.shape != n.shape:
            raise ConfigError(f"wind {self.source}: {len(self.times)} times x {h.size} altitudes expected")
        if np.any(np.diff(np.asarray(self.times, dtype=float)) <= 0.0):
            raise ConfigError(f"wind {self.source}: the table's times must increase")
        s = np.hypot(n, e)
        if not np.all(np.isfinite(s)) or s.max() > MAX_WIND_MPS:
            raise ConfigError(f"wind {self.source}: speeds must be finite and at most {MAX_WIND_MPS:g} m/s")

    def at(self, h: Any, t: Any) -> tuple[np.ndarray, np.ndarray]:
        hs = np.asarray(self.altitude_m, dtype=float)
        hh, tt = np.broadcast_arrays(np.asarray(h, dtype=float), np.asarray(t, dtype=float))
        n_tab, e_tab = np.asarray(self.north, dtype=float), np.asarray(self.east, dtype=float)
        if len(self.times) == 1:
            return np.interp(hh, hs, n_tab[0]), np.interp(hh, hs, e_tab[0])
        ts = np.asarray(self.times, dtype=float)
        f = np.interp(tt, ts, np.arange(ts.size, dtype=float))
        i = np.minimum(f.astype(int), ts.size - 2)
        w = f - i
        out = []
        for tab in (n_tab, e_tab):
            lo = np.stack([np.interp(hh, hs, row) for row in tab])  # (k, ...) every time slice at h
            pick = (
                np.take_along_axis(lo, i[None, ...], axis=0)[0] * (1.0 - w)
                + np.take_along_axis(lo, (i + 1)[None, ...], axis=0)[0] * w
            )
            out.append(pick)
        return out[0], out[1]

    def describe(self) -> str:
        return self.source


def _uniform(text: str) -> TableWind:
    speed_s, _, from_s = text.partition("@")
    try:
        speed, from_deg = float(speed_s), float(from_s)
    except ValueError:
        raise ConfigError(f"wind {text!r}: expected SPEED@FROM_DEG (m/s @ deg, e.g. 15@270)") from None
    if not (math.isfinite(speed) and 0.0 <= speed <= MAX_WIND_MPS and math.isfinite(from_deg)):
        raise ConfigError(f"wind {text!r}: the speed must be in [0, {MAX_WIND_MPS:g}] m/s and the direction finite")
    n, e = components(speed, from_deg % 360.0)
    return TableWind((0.0,), (0.0,), ((float(n),),), ((float(e),),), f"{speed:g}@{from_deg % 360.0:g}")


def _csv(path: Path) -> TableWind:
    try:
        with open(path, newline="", encoding="utf-8") as fh:
            rows = list(csv.DictReader(fh))
    except (OSError, UnicodeDecodeError, csv.Error) as exc:
        raise ConfigError(f"wind file {path}: cannot read it: {exc}") from None
    need = ["altitude_m", "speed_mps", "from_deg"]
    if not rows or any(k not in rows[0] for k in need):
        raise ConfigError(f"wind file {path}: the header must be altitude_m,speed_mps,from_deg[,time_utc]")
    extra = set(rows[0]) - set(need) - {"time_utc"}
    if extra:
        raise ConfigError(
            f"wind file {path}: unknown column {sorted(extra)[0]!r}; columns: altitude_m,speed_mps,from_deg[,time_utc]"
        )
    timed = "time_utc" in rows[0]
    by_time: dict[float, list[tuple[float, float, float]]] = {}
    for k, r in enumerate(rows, start=2):
        try:
            h, s, d = float(r["altitude_m"]), float(r["speed_mps"]), float(r["from_deg"])
            t = _iso(r["time_utc"]) if timed else 0.0
        except (TypeError, ValueError) as exc:
            raise ConfigError(f"wind file {path}, line {k}: {exc}") from None
        if not (
            math.isfinite(h)
            and math.isfinite(s)
            and math.isfinite(d)
            and 0.0 <= s <= MAX_WIND_MPS
            and -1000.0 <= h <= 60000.0
        ):
            raise ConfigError(
                f"wind file {path}, line {k}: altitude_m in [-1000, 60000] m, speed_mps in [0, "
                f"{MAX_WIND_MPS:g}], from_deg finite"
            )
        by_time.setdefault(t, []).append((h, s, d))
    times = sorted(by_time)
    alts = sorted({h for rows_t in by_time.values() for h, _, _ in rows_t})
    north, east = [], []
    for t in times:
        got = sorted(by_time[t])
        hs = [h for h, _, _ in got]
        if len(set(hs)) != len(hs):
            raise ConfigError(
                f"wind file {path}: altitude {hs[[hs.count(x) > 1 for x in hs].index(True)]:g} m "
                f"given twice at one time"
            )
        n, e = components([s for _, s, _ in got], [d for _, _, d in got])
        north.append(tuple(np.interp(alts, hs, n)))
        east.append(tuple(np.interp(alts, hs, e)))
    return TableWind(tuple(alts), tuple(times), tuple(north), tuple(east), str(path))


def _iso(text: str) -> float:
    s = text.strip().replace("Z", "+00:00")
    t = dt.datetime.fromisoformat(s)
    if t.tzinfo is None:
        t = t.replace(tzinfo=dt.timezone.utc)
    return t.timestamp()


@lru_cache(maxsize=1)
def _climatology() -> dict[str, np.ndarray]:
    with np.load(_CLIMATOLOGY) as z:
        return {k: z[k] for k in z.files}


def climatology_profile(
    latitude_deg: float, day_of_year: int, percentile: float = 50.0
) -> tuple[np.ndarray, np.ndarray, np.ndarray, str]:
    """The built-in climatology's profile: (altitude_m (6,), speed_mps (6,), from_deg (6,),
    note) at ``latitude_deg`` (between the two stations that bracket it, linearly on the
    wind components; beyond the outermost stations, 34 deg N and S, the nearest one, said in
    ``note``), day of year ``day_of_year`` (1-366; 366 reads 365) and speed percentile
    ``percentile`` (25-99, linear between the tabulated 25, 50, 68.27, 75, 90, 95, 99).  The
    direction is each day's median-percentile direction (docs/reference.md, "Wind climatology")."""
    if not (25.0 <= percentile <= 99.0):
        raise ConfigError(f"wind percentile {percentile!r} is out of range [25, 99]")
    if not (1 <= int(day_of_year) <= 366):
        raise ConfigError(f"day of year {day_of_year!r} is out of range [1, 366]")
    c = _climatology()
    lats = c["latitude_deg"]
    day = min(int(day_of_year), 365) - 1
    pc = c["percentile"] * 100.0
    speed = c["speed_cms"][:, day].astype(float) / 100.0  # (station, percentile, altitude)
    sp = np.stack(
        [[np.interp(percentile, pc, speed[s, :, a]) for a in range(speed.shape[2])] for s in range(speed.shape[0])]
    )
    frm = c["from_cdeg"][:, day].astype(float) / 100.0  # (station, altitude)
    n, e = components(sp, frm)
    note = ""
    if latitude_deg <= lats[0] or latitude_deg >= lats[-1]:
        j = 0 if latitude_deg <= lats[0] else len(lats) - 1
        if abs(latitude_deg - lats[j]) > 0.5:
            note = (
                f"latitude {latitude_deg:g} deg is beyond the climatology's stations: {c['name'][j]} "
                f"({lats[j]:.2f} deg) is used"
            )
        nn, ee = n[j], e[j]
    else:
        j = int(np.searchsorted(lats, latitude_deg)) - 1
        w = (latitude_deg - lats[j]) / (lats[j + 1] - lats[j])
        nn, ee = n[j] * (1.0 - w) + n[j + 1] * w, e[j] * (1.0 - w) + e[j + 1] * w
    s, f = speed_from(nn, ee)
    return c["altitude_m"].astype(float), s, f, note


def _climatology_field(text: str, site: Any, t_start: float, t_end: float) -> TableWind:
    _, _, p_s = text.partition(":")
    try:
        p = float(p_s) if p_s else 50.0
    except ValueError:
        raise ConfigError(
            f"wind {text!r}: expected climatology or climatology:P (P the speed percentile, 25-99)"
        ) from None
    if site is None:
        raise ConfigError("wind climatology needs a site (its latitude)")
    # one profile per day of the run, at local noon, interpolated in time between them
    offset = float(getattr(site, "utc_offset_h", 0.0)) * 3600.0
    d0 = dt.datetime.fromtimestamp(t_start + offset, dt.timezone.utc).date()
    d1 = dt.datetime.fromtimestamp(max(t_end, t_start) + offset, dt.timezone.utc).date()
    days = [d0 + dt.timedelta(days=k) for k in range((d1 - d0).days + 1)]
    alts = None
    times, north, east = [], [], []
    for d in days:
        a, s, f, _ = climatology_profile(float(site.latitude_deg), d.timetuple().tm_yday, p)
        alts = a
        n, e = components(s, f)
        times.append(dt.datetime(d.year, d.month, d.day, 12, tzinfo=dt.timezone.utc).timestamp() - offset)
        north.append(tuple(n))
        east.append(tuple(e))
    assert alts is not None
    return TableWind(tuple(alts), tuple(times), tuple(north), tuple(east), f"climatology:{p:g}")


def parse_wind(text: str | None, *, site: Any = None, t_start: float = 0.0, t_end: float = 0.0) -> WindField:
    """The wind field ``text`` gives (module docstring); ``site`` (latitude, UTC offset) and the
    run's span ``t_start``-``t_end`` (UNIX s) place the climatology.  :class:`ConfigError` in
    one line for anything else."""
    if text is None:
        return CALM_WIND
    s = str(text).strip()
    if s.lower() in ("", "calm", "none", "0"):
        return CALM_WIND
    if s.lower().startswith("climatology"):
        return _climatology_field(s, site, t_start, t_end)
    if "@" in s:
        return _uniform(s)
    path = Path(s)
    if path.suffix.lower() == ".csv" or path.exists():
        return _csv(path)
    raise ConfigError(f"wind {s!r}: expected calm, SPEED@FROM_DEG, climatology[:P] or a FILE.csv")

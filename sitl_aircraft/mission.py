"""Mission cases of the paper (Table 3; docs/reference.md, "Mission cases"): dates and dawn start times.

The released runs use 2016 dates (Table 3 prints 2017) and start at dawn, given in seconds
after local (standard time) midnight at Albuquerque (UTC-7).
"""

from __future__ import annotations

import datetime as dt
import math
from dataclasses import dataclass, field
from typing import Any

from .params import AircraftParams, ConfigError, Site

__all__ = [
    "Season",
    "SEASONS",
    "season",
    "dawn_utc",
    "sunrise_utc",
    "local_midnight_utc",
    "parse_date",
    "parse_site",
    "check_start",
    "START_RANGE",
    "parse_start",
    "start_utc",
    "utc_iso",
    "utc_offset_of",
    "TimingGrid",
    "Station",
]


def _f(default: float, lo: float, hi: float, doc: str, unit: str = "") -> Any:
    return field(default=default, metadata={"range": (lo, hi), "doc": doc, "unit": unit})


@dataclass(frozen=True)
class TimingGrid:
    """The planning grid (paper Sec. III: 8 s nodes, re-planned every 80 s, 15 min horizon).

    Owned by the planning configuration (``[grid]``) and handed to the loop, the NMPC and the
    baselines in the loop.  The horizon has ``n_steps`` = floor(horizon / node) intervals (112
    for 900 s at 8 s, the published runs' ``horizon_length``, i.e. 896 s).
    """

    node_s: float = _f(8.0, 0.5, 60.0, "node step of the plans and the transcription", "s")
    shift_s: float = _f(80.0, 0.5, 3600.0, "re-plan period: a plan is flown this long before the next takes over", "s")
    horizon_s: float = _f(900.0, 16.0, 7200.0, "prediction horizon of every plan", "s")

    def __post_init__(self) -> None:
        m = self.shift_s / self.node_s
        if abs(m - round(m)) > 1e-9 or round(m) < 1 or round(m) >= self.n_steps:
            raise ConfigError(
                f"grid.shift_s ({self.shift_s}) must be a multiple of grid.node_s ({self.node_s}) below grid.horizon_s"
            )
        if abs(self.node_s - round(self.node_s)) > 1e-9:
            raise ConfigError(f"grid.node_s ({self.node_s}) must be a whole number of seconds (the 1 s truth step)")

    @property
    def n_steps(self) -> int:
        """Intervals N of a plan's horizon."""
        return int(math.floor(self.horizon_s / self.node_s + 1e-9))

    @property
    def shift_steps(self) -> int:
        """Intervals flown per re-plan (10)."""
        return int(round(self.shift_s / self.node_s))


@dataclass(frozen=True)
class Station:
    """The station to keep: a circle about the site (the origin of the local frame).

    ``radius`` is the soft limit (l1 penalty in the NMPC, the orbit's radius), ``radius_hard``
    the hard limit (NMPC constraint, the vehicle's breach fence, the report's outer circle), m.
    Defined by the aircraft's ``limits.station_radius*`` unless a mission setting overrides it
    (:meth:`of`).
    """

    radius: float
    radius_hard: float

    def __post_init__(self) -> None:
        if not (10.0 <= self.radius <= self.radius_hard <= 1e6):
            raise ConfigError(
                f"station radii must satisfy 10 m <= radius ({self.radius}) <= radius_hard "
                f"({self.radius_hard}) <= 1000 km"
            )

    @classmethod
    def of(cls, params: AircraftParams, radius: float = 0.0, radius_hard: float = 0.0) -> "Station":
        """The aircraft's station, with a mission's radii where they are given (non-zero).  A
        soft radius given alone keeps the aircraft's margin between the two."""
        lim = params.limits
        r = radius or lim.station_radius
        rh = radius_hard or (lim.station_radius_hard - lim.station_radius + r)
        return cls(float(r), float(rh))


@dataclass(frozen=True)
class Season:
    """One mission case: local date and dawn start (s after local standard midnight)."""

    name: str
    date: dt.date
    dawn_local_s: float


SEASONS: dict[str, Season] = {
    s.name: s
    for s in (
        Season("winter", dt.date(2016, 12, 21), 26110.0),
        Season("spring", dt.date(2016, 3, 19), 22440.0),
        Season("summer", dt.date(2016, 6, 20), 17830.0),
        Season("fall", dt.date(2016, 9, 22), 21490.0),
    )
}


def season(name: str) -> Season:
    """The season called ``name`` (winter, spring, summer, fall)."""
    try:
        return SEASONS[name]
    except KeyError:
        raise ConfigError(f"unknown season {name!r}; choose one of {', '.join(SEASONS)}") from None


_named_season = season  # (start_utc's keyword argument ``season`` hides the function)


def dawn_utc(s: Season, site: Site) -> float:
    """Dawn start of the season's run as UNIX time (s, UTC)."""
    midnight = dt.datetime.combine(s.date, dt.time(0), tzinfo=dt.timezone.utc)
    return midnight.timestamp() + s.dawn_local_s - site.utc_offset_h * 3600.0


def utc_offset_of(longitude_deg: float) -> float:
    """The nautical time zone of a longitude: local standard time minus UTC, whole hours
    (round(longitude / 15 deg); -7 h at Albuquerque)."""
    return float(round(longitude_deg / 15.0))


#: Start times a run may have (UNIX s): 2000-01-01 to 2099-12-01 UTC, so that a run of up to
#: 10 days stays inside the vehicle times the ground station accepts (2000-2100,
#: ``gcs_planner.link.PLAUSIBLE_TIME``) and every MAVLink time field fits.
START_RANGE = (946684800.0, 4099766400.0)


def check_start(t: float, what: str = "start") -> float:
    """``t`` (UNIX s) if it is a start :data:`START_RANGE` allows, else :class:`ConfigError`."""
    lo, hi = START_RANGE
    if not (lo <= t <= hi):  # NaN fails too
        raise ConfigError(f"{what} {_utc_text(t)} is out of range [2000-01-01, 2099-12-01] UTC")
    return t


def utc_iso(t: float) -> str:
    """ISO 8601 UTC of UNIX time ``t`` [s], microseconds kept, ``Z`` for UTC
    (``2024-01-15T14:03:00Z``): how every summary, record and command line writes a time."""
    return dt.datetime.fromtimestamp(t, dt.timezone.utc).isoformat().replace("+00:00", "Z")


def _utc_text(t: float) -> str:
    try:
        return dt.datetime.fromtimestamp(t, dt.timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ")
    except (OverflowError, OSError, ValueError):
        return f"{t!r} s"


def parse_date(text: str) -> dt.date:
    """A ``YYYY-MM-DD`` date of the command line or a sweep spec, in 2000-2099."""
    try:
        d = dt.date.fromisoformat(str(text).strip())
    except ValueError:
        raise ConfigError(f"date {text!r} is not YYYY-MM-DD (e.g. 2016-12-21)") from None
    if not (2000 <= d.year <= 2099 and (d.year, d.month) <= (2099, 11)):
        raise ConfigError(f"date {text!r} is out of range [2000-01-01, 2099-11-30]")
    return d


def local_midnight_utc(date: dt.date, site: Site) -> float:
    """UNIX time (s) of local standard midnight starting ``date`` at ``site``."""
    midnight = dt.datetime.combine(date, dt.time(0), tzinfo=dt.timezone.utc)
    return midnight.timestamp() - site.utc_offset_h * 3600.0


def sunrise_utc(date: dt.date, site: Site) -> float:
    """Dawn of ``date`` at ``site`` as the project defines it: the geometric sunrise, when the
    centre of the sun (pvlib's SPA, no refraction) rises through the horizon on that local
    (standard-time) date, rounded to the second; UNIX s.  It is the instant the model's solar
    power starts (:class:`sitl_aircraft.sun.SunTable` counts daylight from zenith 90 deg).  The
    paper's four start times (:data:`SEASONS`) lie within 60 s of it (tests/test_sun.py).

    Raises :class:`ConfigError` on a date without a sunrise there (polar day or night).
    """
    from .params import SolarInput
    from .sun import SunTable

    t0 = local_midnight_utc(date, site)
    solar = SolarInput(solar_constant=1361.0, k=1.0, tau=0.0, beta=1.0, reference_altitude=0.0)
    rises, _ = SunTable.rises_and_sets(site, solar, t0, t0 + 86400.0)
    if not rises:
        raise ConfigError(
            f"the sun does not rise on {date} at {site.latitude_deg:g} deg latitude "
            "(polar day or night); give an exact start time instead"
        )
    return float(round(rises[0]))


def parse_site(text: str) -> dict[str, float]:
    """``LAT,LON`` or ``LAT,LON,UTC_OFFSET_H`` (degrees north and east, hours) of a command line
    as the aircraft overrides ``site.latitude_deg``, ``site.longitude_deg``, ``site.utc_offset_h``;
    without an offset it is :func:`utc_offset_of` the longitude.  Raises :class:`ConfigError`
    (one line) on anything else or a value out of range."""
    parts = [p.strip() for p in str(text).split(",")]
    try:
        if len(parts) not in (2, 3):
            raise ValueError
        values = [float(p) for p in parts]
    except ValueError:
        raise ConfigError(f"--site {text!r} is not LAT,LON or LAT,LON,UTC_OFFSET_H (e.g. 47.6,-122.3)") from None
    lat, lon = values[0], values[1]
    off = values[2] if len(values) == 3 else utc_offset_of(lon)
    for name, v, lo, hi, unit in (
        ("latitude", lat, -90.0, 90.0, "deg"),
        ("longitude", lon, -180.0, 180.0, "deg"),
        ("UTC offset", off, -14.0, 14.0, "h"),
    ):
        if not (lo <= v <= hi):  # NaN fails too
            raise ConfigError(f"--site {text!r}: {name} {v:g} is out of range [{lo:g}, {hi:g}] {unit}")
    return {"site.latitude_deg": lat, "site.longitude_deg": lon, "site.utc_offset_h": off}


def parse_start(text: str) -> float:
    """UNIX time of an ISO 8601 date-time (naive means UTC)."""
    try:
        d = dt.datetime.fromisoformat(str(text).strip())
    except ValueError:
        raise ConfigError(f"--start {text!r} is not an ISO 8601 date-time (e.g. 2016-06-20T11:57:10Z)") from None
    if d.tzinfo is None:
        d = d.replace(tzinfo=dt.timezone.utc)
    try:
        t = d.timestamp()
    except (OverflowError, OSError, ValueError):
        t = float("nan")
    if not (START_RANGE[0] <= t <= START_RANGE[1]):
        raise ConfigError(f"--start {text!r} is out of range [2000-01-01, 2099-12-01] UTC")
    return t


def start_utc(
    params: AircraftParams,
    *,
    season: str | None = None,
    date: str | dt.date | None = None,
    start: str | float | None = None,
    offset_h: float = 0.0,
) -> float:
    """The start of a run, UNIX s: the exact ``start`` (ISO 8601, naive = UTC, or UNIX s) if
    given, else the dawn of ``date`` at ``params.site`` (:func:`sunrise_utc`), else the
    published dawn of ``season`` (default winter, :func:`dawn_utc`); then ``offset_h`` hours
    later.  Raises :class:`ConfigError` on a bad date or start, an unknown season, or a date
    without a sunrise at the site."""
    if start is not None:
        t = float(start) if isinstance(start, (int, float)) and not isinstance(start, bool) else parse_start(str(start))
    elif date is not None:
        t = sunrise_utc(date if isinstance(date, dt.date) else parse_date(date), params.site)
    else:
        t = dawn_utc(_named_season(season or "winter"), params.site)
    return check_start(t + float(offset_h) * 3600.0)

"""Mission cases of the paper (Table 3, REFERENCE.md): dates and dawn start times.

The released runs use 2016 dates (Table 3 prints 2017) and start at dawn, given in seconds
after local (standard time) midnight at Albuquerque (UTC-7).
"""

from __future__ import annotations

import datetime as dt
from dataclasses import dataclass

from .params import ConfigError, Site

__all__ = ["Season", "SEASONS", "season", "dawn_utc"]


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


def dawn_utc(s: Season, site: Site) -> float:
    """Dawn start of the season's run as UNIX time (s, UTC)."""
    midnight = dt.datetime.combine(s.date, dt.time(0), tzinfo=dt.timezone.utc)
    return midnight.timestamp() + s.dawn_local_s - site.utc_offset_h * 3600.0

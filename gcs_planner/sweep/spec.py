"""A sweep specification (TOML) and the cases it expands to.

    aircraft = "martin2018"      # settings (each optional): the aircraft preset or TOML file,
    reserve_soc = 0.1            # the reserve (state of charge) margin_MJ is measured against,
    out = "sweeps/year"          # the results' directory (the command line's --out wins)

    [sweep]                      # every list is a dimension, a scalar one value
    mode = "model"               # model (the model alone, fast) | rehearsal (the SITL loop)
    planner = ["state-machine", "orbit"]
    date = {from = "2026-01-01", to = "2026-12-31", step_days = 1}   # or a list of dates,
    # season = ["winter", "summer"]                                   # or the published starts
    latitude_deg = [0, 10, 20]
    longitude_deg = -106.6056    # the UTC offset is round(longitude / 15) h
    station_radius_m = 3000
    hours = 24
    wind = ["climatology:50", "climatology:90"]   # the wind flown: calm (the default), SPEED@FROM_DEG,
                                 # climatology[:P] at each case's site and dates, or FILE.csv
    "battery.specific_energy_Wh_per_kg" = [200, 250]                # any aircraft value

The cases are the Cartesian product of the dimensions, in the order above (the last varies
fastest).  Everything is validated at load: a bad key or value is one :class:`ConfigError`
naming it.
"""

from __future__ import annotations

import datetime as dt
import hashlib
import itertools
import json
import math
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path
from typing import Any, Mapping, Sequence

from sitl_aircraft.mission import SEASONS, parse_date, utc_offset_of
from sitl_aircraft.params import PRESETS, ConfigError, apply_overrides, load_params, read_toml, read_toml_file

__all__ = ["Case", "SweepSpec", "load_spec", "spec_from_mapping", "describe_row", "MODES", "DIMENSIONS", "SETTINGS"]

MODES = ("model", "rehearsal")
PLANNERS = ("state-machine", "orbit", "nmpc")
#: The named dimensions of ``[sweep]`` (anything else there is an aircraft value by dotted name).
DIMENSIONS = (
    "mode",
    "planner",
    "season",
    "date",
    "latitude_deg",
    "longitude_deg",
    "station_radius_m",
    "hours",
    "aircraft",
    "wind",
)
#: Settings above ``[sweep]``.
SETTINGS = ("aircraft", "reserve_soc", "out", "title")
#: The longest date range of a spec, days (ten years).
MAX_DAYS = 3660
#: The most cases a spec may make (the product of its dimensions' lengths): 10^5 model cases are
#: hours on a few cores, and every case is held in memory while the sweep runs; split a bigger one.
MAX_CASES = 100_000


@lru_cache(maxsize=8)
def _base(aircraft: str) -> Any:
    return load_params(aircraft)


@dataclass(frozen=True)
class Case:
    """One case of a sweep: everything that decides its result."""

    mode: str
    planner: str
    season: str | None  # the published start of a season, or
    date: str | None  # YYYY-MM-DD: the dawn of that local date at the site
    latitude_deg: float | None  # None: the aircraft's site
    longitude_deg: float | None
    station_radius_m: float  # 0: the aircraft's
    hours: float
    aircraft: str
    overrides: tuple[tuple[str, Any], ...] = ()  # dotted aircraft values
    reserve_soc: float = 0.0
    wind: str = "calm"  # the wind flown (sitl_aircraft.wind.parse_wind's text) at the case's site and dates

    @property
    def key(self) -> str:
        """A stable key of the case (16 hex digits of a SHA-1 of its values; a calm case's key
        is the one it had before sweeps had a wind)."""
        d = {
            "mode": self.mode,
            "planner": self.planner,
            "season": self.season,
            "date": self.date,
            "lat": self.latitude_deg,
            "lon": self.longitude_deg,
            "radius": self.station_radius_m,
            "hours": self.hours,
            "aircraft": self.aircraft,
            "set": [list(kv) for kv in self.overrides],
            "reserve": self.reserve_soc,
        }
        if self.wind != "calm":
            d["wind"] = self.wind
        return hashlib.sha1(json.dumps(d, sort_keys=True).encode()).hexdigest()[:16]

    def site_overrides(self) -> dict[str, float]:
        """The aircraft's ``site.*`` values of this case (none: the aircraft's own site)."""
        if self.latitude_deg is None and self.longitude_deg is None:
            return {}
        site = _base(self.aircraft).site
        lat = self.latitude_deg if self.latitude_deg is not None else site.latitude_deg
        lon = self.longitude_deg if self.longitude_deg is not None else site.longitude_deg
        return {
            "site.latitude_deg": float(lat),
            "site.longitude_deg": float(lon),
            "site.utc_offset_h": utc_offset_of(lon),
        }

    def describe(self) -> str:
        """The whole case in one line, the aircraft's own values where the case keeps them:
        ``2026-06-01 at 30.0000, -106.6056 (UTC-7 h), radius 3000 m, orbit, 0.05 h, rehearsal,
        martin2018, battery.specific_energy_Wh_per_kg=250`` (degrees, m, h)."""
        start = self.date if self.date is not None else f"{self.season} (its published dawn)"
        try:
            base = _base(self.aircraft)
        except ConfigError:  # an aircraft file gone since the sweep ran
            site, radius = (
                "the aircraft's site",
                (f"{self.station_radius_m:g} m" if self.station_radius_m else "the aircraft's"),
            )
        else:
            lat = self.latitude_deg if self.latitude_deg is not None else base.site.latitude_deg
            lon = self.longitude_deg if self.longitude_deg is not None else base.site.longitude_deg
            off = utc_offset_of(lon) if self.longitude_deg is not None else base.site.utc_offset_h
            site = f"{lat:.4f}, {lon:.4f} (UTC{off:+g} h)"
            radius = f"{self.station_radius_m or base.limits.station_radius:g} m"
        values = "".join(f", {k}={v}" for k, v in self.overrides)
        reserve = f", reserve {self.reserve_soc:g}" if self.reserve_soc else ""
        wind = f", wind {self.wind}" if self.wind != "calm" else ""
        return (
            f"{start} at {site}, radius {radius}, {self.planner}, {self.hours:g} h, {self.mode}, "
            f"{self.aircraft}{values}{reserve}{wind}"
        )

    def group(self) -> tuple:
        """What a model-mode batch shares (one aircraft, planner, station, horizon, reserve)."""
        return (self.aircraft, self.overrides, self.planner, self.station_radius_m, self.hours, self.reserve_soc)

    def columns(self, set_keys: Sequence[str]) -> dict[str, Any]:
        """The swept values of the case as result columns."""
        over = dict(self.overrides)
        return {
            "case_key": self.key,
            "mode": self.mode,
            "planner": self.planner,
            "season": self.season,
            "date": self.date,
            "latitude_deg": self.latitude_deg,
            "longitude_deg": self.longitude_deg,
            "station_radius_m": self.station_radius_m,
            "hours": self.hours,
            "aircraft": self.aircraft,
            **{k: over.get(k) for k in set_keys},
            "reserve_soc": self.reserve_soc,
            "wind": self.wind,
        }


@dataclass(frozen=True)
class SweepSpec:
    """A validated spec: its dimensions (name -> values) and settings."""

    dims: dict[str, list[Any]]
    aircraft: str = "martin2018"
    reserve_soc: float = 0.0
    out: str | None = None
    title: str = ""
    source: str = "<spec>"
    set_keys: tuple[str, ...] = field(default=())

    def varying(self) -> list[str]:
        """The dimensions with more than one value."""
        return [k for k, v in self.dims.items() if len(v) > 1]

    def cases(self) -> list[Case]:
        """The Cartesian product of the dimensions."""
        d = self.dims
        starts: list[tuple[str | None, str | None]] = (
            [(s, None) for s in d["season"]] if "season" in d else [(None, x) for x in d.get("date", [None])]
        )
        set_lists = [[(k, v) for v in d[k]] for k in self.set_keys]
        out = []
        for mode, planner, aircraft, over, (season, date), lat, lon, radius, hours, wind in itertools.product(
            d["mode"],
            d["planner"],
            d["aircraft"],
            list(itertools.product(*set_lists)),
            starts,
            d.get("latitude_deg", [None]),
            d.get("longitude_deg", [None]),
            d["station_radius_m"],
            d["hours"],
            d.get("wind", ["calm"]),
        ):
            if season is None and date is None:
                season = "winter"
            out.append(
                Case(
                    mode=mode,
                    planner=planner,
                    season=season,
                    date=date,
                    latitude_deg=lat,
                    longitude_deg=lon,
                    station_radius_m=radius,
                    hours=hours,
                    aircraft=aircraft,
                    overrides=tuple(over),
                    reserve_soc=self.reserve_soc,
                    wind=wind,
                )
            )
        return out


def describe_row(row: Mapping[str, Any], set_keys: Sequence[str] = ()) -> str:
    """:meth:`Case.describe` of a result row (its swept columns; ``set_keys``: the spec's
    aircraft values by dotted name)."""

    def num(k: str, default: Any = None) -> Any:
        v = row.get(k)
        return default if v is None or (isinstance(v, float) and math.isnan(v)) else v

    case = Case(
        mode=str(row.get("mode") or "model"),
        planner=str(row.get("planner")),
        season=row.get("season") or None,
        date=row.get("date") or None,
        latitude_deg=num("latitude_deg"),
        longitude_deg=num("longitude_deg"),
        station_radius_m=float(num("station_radius_m", 0.0)),
        hours=float(num("hours", 0.0)),
        aircraft=str(row.get("aircraft") or "martin2018"),
        overrides=tuple((k, row[k]) for k in set_keys if row.get(k) is not None),
        reserve_soc=float(num("reserve_soc", 0.0)),
        wind=str(row.get("wind") or "calm"),
    )
    return case.describe()


def _as_list(key: str, value: Any) -> list[Any]:
    if isinstance(value, list):
        if not value:
            raise ConfigError(f"[sweep] {key}: an empty list")
        return value
    return [value]


def _number(key: str, v: Any, lo: float, hi: float, unit: str, lo_open: bool = False) -> float:
    if (
        isinstance(v, bool)
        or not isinstance(v, (int, float))
        or not ((lo < v) if lo_open else (lo <= v))
        or not v <= hi
    ):
        raise ConfigError(f"[sweep] {key} = {v!r} is out of range {'(' if lo_open else '['}{lo:g}, {hi:g}] {unit}")
    return float(v)


def _dates(value: Any) -> list[str]:
    """``date``: a date, a list of dates, or ``{from, to, step_days}``."""
    if isinstance(value, dict):
        unknown = set(value) - {"from", "to", "step_days"}
        if unknown or "from" not in value or "to" not in value:
            raise ConfigError(
                f'[sweep] date: a range is {{from = "YYYY-MM-DD", to = "YYYY-MM-DD", step_days = 1}}, got {value!r}'
            )
        a, b = (parse_date(str(value[k])) for k in ("from", "to"))
        step = value.get("step_days", 1)
        if isinstance(step, bool) or not isinstance(step, int) or not 1 <= step <= 366:
            raise ConfigError(f"[sweep] date.step_days = {step!r} must be a whole number of days in [1, 366]")
        if b < a or (b - a).days > MAX_DAYS:
            raise ConfigError(f"[sweep] date: {a} to {b} is not a range of 0 to {MAX_DAYS} days")
        return [str(a + dt.timedelta(days=i)) for i in range(0, (b - a).days + 1, step)]
    return [str(parse_date(str(v))) for v in _as_list("date", value)]


def _wind(v: Any, base: Any) -> str:
    """One ``wind`` value, checked as :func:`sitl_aircraft.wind.parse_wind` reads it (the
    climatology at the aircraft's site: each case's own is placed when it runs)."""
    from sitl_aircraft.wind import parse_wind

    if not isinstance(v, str):
        raise ConfigError(f"[sweep] wind = {v!r}: calm, SPEED@FROM_DEG, climatology[:P] or FILE.csv (a text)")
    try:
        field = parse_wind(v, site=base.site)
    except ConfigError as exc:
        raise ConfigError(f"[sweep] {exc}") from None
    return "calm" if field.calm else v.strip()


def spec_from_mapping(data: Mapping[str, Any], source: str = "<spec>") -> SweepSpec:
    """Validate a spec's table (what :func:`load_spec` reads from TOML)."""
    unknown = set(data) - set(SETTINGS) - {"sweep"}
    if unknown:
        raise ConfigError(
            f"{source}: unknown setting {sorted(unknown)[0]!r}; settings: {', '.join(SETTINGS)}, and the [sweep] table"
        )
    sweep = data.get("sweep")
    if not isinstance(sweep, dict) or not sweep:
        raise ConfigError(f"{source}: no [sweep] table (its lists are the dimensions of the sweep)")
    try:
        return _validate(data, sweep, source)
    except ConfigError as exc:
        msg = str(exc)
        raise ConfigError(msg if msg.startswith(source) else f"{source}: {msg}") from None


def _validate(data: Mapping[str, Any], sweep: Mapping[str, Any], source: str) -> SweepSpec:
    aircraft = data.get("aircraft", "martin2018")
    if not isinstance(aircraft, str):
        raise ConfigError(f"aircraft = {aircraft!r}: a preset name ({', '.join(PRESETS)}) or a TOML file")
    reserve = data.get("reserve_soc", 0.0)
    if isinstance(reserve, bool) or not isinstance(reserve, (int, float)) or not 0.0 <= reserve < 1.0:
        raise ConfigError(f"reserve_soc = {reserve!r} is out of range [0, 1)")
    out = data.get("out")
    if out is not None and not isinstance(out, str):
        raise ConfigError(f"out = {out!r}: a directory name")
    title = data.get("title", "")
    if not isinstance(title, str):
        raise ConfigError(f"title = {title!r}: a string")
    if "season" in sweep and "date" in sweep:
        raise ConfigError("[sweep] season and date: give one of them (the published starts, or dates' dawns)")

    dims: dict[str, list[Any]] = {}
    dims["mode"] = _as_list("mode", sweep.get("mode", "model"))
    for m in dims["mode"]:
        if m not in MODES:
            raise ConfigError(f"[sweep] mode = {m!r}; choose one of {', '.join(MODES)}")
    dims["planner"] = _as_list("planner", sweep.get("planner", "state-machine"))
    for p in dims["planner"]:
        if p not in PLANNERS:
            raise ConfigError(f"[sweep] planner = {p!r}; choose one of {', '.join(PLANNERS)}")
    dims["aircraft"] = _as_list("aircraft", sweep.get("aircraft", aircraft))
    bases = {}
    for a in dims["aircraft"]:
        if not isinstance(a, str):
            raise ConfigError(f"[sweep] aircraft = {a!r}: a preset name or a TOML file")
        bases[a] = load_params(a)
    if "season" in sweep:
        dims["season"] = _as_list("season", sweep["season"])
        for s in dims["season"]:
            if s not in SEASONS:
                raise ConfigError(f"[sweep] season = {s!r}; choose one of {', '.join(SEASONS)}")
    if "date" in sweep:
        dims["date"] = _dates(sweep["date"])
    if "latitude_deg" in sweep:
        dims["latitude_deg"] = [
            _number("latitude_deg", v, -90.0, 90.0, "deg") for v in _as_list("latitude_deg", sweep["latitude_deg"])
        ]
    if "longitude_deg" in sweep:
        dims["longitude_deg"] = [
            _number("longitude_deg", v, -180.0, 180.0, "deg") for v in _as_list("longitude_deg", sweep["longitude_deg"])
        ]
    dims["station_radius_m"] = [
        _number("station_radius_m", v, 0.0, 1e6, "m (0: the aircraft's)")
        for v in _as_list("station_radius_m", sweep.get("station_radius_m", 0.0))
    ]
    for r in dims["station_radius_m"]:
        if 0.0 < r < 10.0:
            raise ConfigError(f"[sweep] station_radius_m = {r!r} is below 10 m")
    dims["hours"] = [
        _number("hours", v, 0.0, 239.5, "h", lo_open=True) for v in _as_list("hours", sweep.get("hours", 24.0))
    ]
    if "wind" in sweep:
        dims["wind"] = [_wind(v, next(iter(bases.values()))) for v in _as_list("wind", sweep["wind"])]

    set_keys = []
    for key, value in sweep.items():
        if key in DIMENSIONS:
            continue
        if key.startswith("site."):
            raise ConfigError(
                f"[sweep] {key}: give the site as latitude_deg and longitude_deg (the UTC offset follows the longitude)"
            )
        if "." not in key and key != "mass":
            raise ConfigError(
                f"[sweep] unknown key {key!r}; dimensions: {', '.join(DIMENSIONS)}, or an aircraft value by dotted "
                "name (battery.specific_energy_Wh_per_kg)"
            )
        dims[key] = _as_list(key, value)
        set_keys.append(key)
    n_cases = math.prod(len(v) for v in dims.values())
    if n_cases > MAX_CASES:  # before the values are checked one by one (10^7 cases: a 10^4-value dimension)
        sizes = " x ".join(f"{len(v)} {k}" for k, v in dims.items() if len(v) > 1)
        raise ConfigError(
            f"[sweep] {sizes} make {n_cases:,} cases, more than {MAX_CASES:,}: split the spec into several sweeps"
        )
    for key in set_keys:
        for v in dims[key]:
            for a, base in bases.items():
                try:
                    apply_overrides(base, {key: v})
                except ConfigError as exc:
                    raise ConfigError(f"[sweep] {key} = {v!r}: {str(exc).removeprefix('--set: ')}") from None
    if "nmpc" in dims["planner"] and "model" in dims["mode"]:
        pass  # allowed: the NMPC in its loop on the model (minutes per case)
    if "rehearsal" in dims["mode"]:
        for r in dims["station_radius_m"]:
            if r:  # a rehearsal's station must be valid on the aircraft
                from sitl_aircraft.mission import Station

                for base in bases.values():
                    Station.of(base, r)
    return SweepSpec(
        dims=dims,
        aircraft=aircraft,
        reserve_soc=float(reserve),
        out=out,
        title=title,
        source=source,
        set_keys=tuple(set_keys),
    )


def load_spec(source: str | Path) -> SweepSpec:
    """Read and validate a spec file, or a preset shipped in ``gcs_planner/sweep/presets``
    (``table12``)."""
    from importlib import resources

    name = str(source)
    preset = resources.files("gcs_planner.sweep").joinpath("presets", f"{name}.toml")
    if "/" not in name and not name.endswith(".toml") and preset.is_file():
        return spec_from_mapping(read_toml(preset.read_text(), f"preset {name}"), f"preset {name}")
    path = Path(source)
    if not path.is_file():
        raise ConfigError(f"no sweep spec {name!r} (a TOML file, or a preset: {', '.join(presets())})")
    return spec_from_mapping(read_toml_file(path, "a sweep spec"), str(path))


def presets() -> list[str]:
    """The names of the shipped specs."""
    from importlib import resources

    d = resources.files("gcs_planner.sweep").joinpath("presets")
    return sorted(p.name.removesuffix(".toml") for p in d.iterdir() if p.name.endswith(".toml"))

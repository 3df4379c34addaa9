"""Figures and tables of recorded flights, like the paper's (Martin et al. 2018).

:func:`make_report` reads one or more recordings (complete or truncated) and writes PNG figures
with matplotlib (Agg canvas, no display needed) and a markdown summary.  Time axes are the
site's clock: local standard time (UTC + the recorded site's ``utc_offset_h``, from ``/config``)
along the bottom, UTC along the top, the night shaded and sunrise and sunset marked (the
geometric sunrise and sunset of :class:`sitl_aircraft.sun.SunTable`, as
:func:`sitl_aircraft.mission.sunrise_utc` defines dawn).

* ``energy.png``: battery and total energy over the flight for all recordings on one axis
  (Figs. 16-17), in MJ with a kWh axis, against the local time of day (recordings of several
  dates overlay).
* ``power_<label>.png``: solar power in, power required out and battery power with the altitude
  (Fig. 14), with vertical lines at 1) battery full, 2) sunset, 3) minimum height reached.
* ``timeline_<label>.png``: the state of charge in %, the flight mode (GUIDED, the LOITER
  failsafe) and lockstep holds, the recorded events by kind and severity, and the link's
  health: states received per minute and the summary's counters (plans flown and refused,
  time in LOITER, stalls, frames dropped, states rejected).
* ``path_<label>.png``: the path from above and in 3D with the direction toward the sun
  (Figs. 9-10); in a wind, its field in the title and the drift (the station centre to the
  flight's mean position) drawn from above.
* ``orbit_<label>.png``: one orbit in detail (default 2 h after the start, 8 min): the path
  from above coloured by solar power with a golden pointer toward the sun, and panels of
  airspeed, angle of attack, bank, thrust and altitude (Fig. 11).
* ``summary.md`` (with a coverage table for a recording with ``/mission/coverage``): the Table-12 numbers (maximum total
  energy, final battery and final total energy in MJ and kWh, improvement over an orbit recording of the same season),
  the clock times (start, sunrise, sunset, the detailed orbit's window as the figure shows it), the
  state of charge, the link's health and the solver statistics of every recording; with a
  wind, or a station lost, the wind and drift (the field flown, station held and from when it
  was lost, the farthest and the mean position's distance from the centre and its bearing).

Total energy is E + m g (h - h_min) (the paper's battery plus potential energy). Legends name
the planner and season (``/config`` keys ``planner`` and ``season``, else the file name).
"""

from __future__ import annotations

import argparse
import datetime as dt
import math
import pathlib
import re
from collections.abc import Callable, Sequence
from typing import Any, Final, NamedTuple

import numpy as np

from gcs_planner.errors import InputError
from gcs_planner.log.flight import Flight, load_flight, sun_vectors

__all__ = [
    "LINK_COUNTERS",
    "ORBIT_WINDOW_S",
    "ReportError",
    "SunTimes",
    "add_cli",
    "make_report",
    "orbit_window_text",
    "summary_rows",
    "recorded_wind",
    "sun_times",
    "telemetry_gaps",
]

#: Length of the detailed orbit window [s] (the paper's orbit lasts about 8 min).
ORBIT_WINDOW_S: Final = 480.0
#: Default start of the detailed orbit after the start of a recording [h] (the paper: 2 h
#: after dawn).
DEFAULT_ORBIT_H: Final = 2.0
_MJ_PER_KWH: Final = 3.6
_DPI: Final = 110


class ReportError(InputError):
    """A report could not be made; the message names the file and the reason."""


# ---------------------------------------------------------------------------------------- helpers


def _percent(share: float) -> str:
    """A share as ``  42.0%`` (7 wide), ``      —`` when unknown (NaN)."""
    return f"{100.0 * share:>6.1f}%" if math.isfinite(share) else f"{'—':>7}"


def _lowest(a: np.ndarray) -> float:
    """The smallest finite value of ``a``; NaN when there is none (an import without the battery's
    capacity has no state of charge), without numpy's warning."""
    ok = np.isfinite(a)
    return float(np.min(a[ok])) if ok.any() else math.nan


def _peak(a: np.ndarray) -> float:
    """The largest finite value of ``a``; NaN when there is none (an import without the mass
    has no total energy), without numpy's warning."""
    ok = np.isfinite(a)
    return float(np.max(a[ok])) if ok.any() else math.nan


def _figure(w: float, h: float) -> Any:
    from matplotlib.figure import Figure

    return Figure(figsize=(w, h), dpi=_DPI, layout="constrained")


def _save(fig: Any, path: pathlib.Path, written: list[pathlib.Path]) -> None:
    try:
        fig.savefig(path)
    except OSError as exc:
        raise ReportError(f"cannot write {path}: {exc}") from exc
    written.append(path)


def _slug(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9]+", "_", text).strip("_").lower() or "flight"


def _kwh_axis(ax: Any) -> None:
    ax.secondary_yaxis("right", functions=(lambda mj: mj / _MJ_PER_KWH, lambda kwh: kwh * _MJ_PER_KWH)).set_ylabel(
        "energy [kWh]"
    )


# ---------------------------------------------------------------------------------------- clock time
def _local_midnight(t: float, offset_h: float) -> float:
    """UNIX s of the local (standard-time) midnight that starts the local date of ``t``."""
    return math.floor((t + offset_h * 3600.0) / 86400.0) * 86400.0 - offset_h * 3600.0


def _clock_text(t: float, offset_h: float = 0.0, date: bool = False) -> str:
    """``HH:MM`` (``YYYY-MM-DD HH:MM`` with ``date``) of UNIX ``t`` at UTC + ``offset_h``."""
    d = dt.datetime.fromtimestamp(round(t + offset_h * 3600.0), dt.UTC)
    return d.strftime("%Y-%m-%d %H:%M" if date else "%H:%M")


def _zone(offset_h: float) -> str:
    """``UTC-7`` for an offset of -7 h (``UTC+5:30`` for 5.5 h)."""
    sign = "-" if offset_h < 0 else "+"
    h, m = divmod(round(abs(offset_h) * 60.0), 60)
    return f"UTC{sign}{h}" + (f":{m:02d}" if m else "")


class _Clock:
    """The time axis of a flight's figures: hours since the local midnight of its first
    state's date (``x``), drawn as the local clock (``+1d`` past midnight) with UTC on top."""

    def __init__(self, flight: Flight) -> None:
        self.offset_h = float(flight.vehicle.utc_offset_h)
        self.t0 = float(flight.t[0])
        self.day0 = _local_midnight(self.t0, self.offset_h)

    def x(self, t: Any) -> Any:
        """Vehicle time [UNIX s] to local clock hours since the first local midnight."""
        return (np.asarray(t, dtype=float) - self.day0) / 3600.0

    @property
    def label(self) -> str:
        return (
            f"local standard time at the site ({_zone(self.offset_h)}), "
            f"{_clock_text(self.t0, self.offset_h, date=True)[:10]}"
        )


def _hhmm(x: float, days: bool = True) -> str:
    """Clock hours ``x`` (may pass 24) as ``HH:MM``, with ``+Nd`` for the following days (to the
    second, then the minute it is in, as :func:`_clock_text` and a clock)."""
    minutes = round(x * 3600.0) // 60
    day, rest = divmod(minutes, 24 * 60)
    text = f"{rest // 60:02d}:{rest % 60:02d}"
    return f"{text} +{day}d" if days and day > 0 else text


def _utc_axis(ax: Any, span_h: float, offset_h: float) -> None:
    """A UTC clock axis along the top of ``ax`` (whose x is local clock hours)."""
    from matplotlib.ticker import FuncFormatter, MultipleLocator

    off = float(offset_h)
    top = ax.secondary_xaxis("top", functions=(lambda x: x - off, lambda x: x + off))
    top.xaxis.set_major_locator(MultipleLocator(_tick_step(span_h)))
    top.xaxis.set_major_formatter(FuncFormatter(lambda x, _: _hhmm(x, days=False)))
    top.set_xlabel("UTC", fontsize=8)
    top.tick_params(labelsize=8)


def _clock_axes(ax: Any, span_h: float, offset_h: float | None, label: str, utc: bool = True) -> None:
    """Local clock ticks on ``ax``'s x axis and, with ``utc`` and a known ``offset_h``, a UTC
    axis along the top."""
    from matplotlib.ticker import FuncFormatter, MultipleLocator

    ax.xaxis.set_major_locator(MultipleLocator(_tick_step(span_h)))
    ax.xaxis.set_major_formatter(FuncFormatter(lambda x, _: _hhmm(x)))
    ax.set_xlabel(label)
    if utc and offset_h is not None:
        _utc_axis(ax, span_h, offset_h)


def _tick_step(span_h: float) -> float:
    """Clock tick spacing [h] for a span of ``span_h`` hours (5-10 ticks)."""
    return next(
        (
            s
            for lim, s in (
                (0.1, 1 / 60),
                (0.2, 1 / 30),
                (0.4, 1 / 12),
                (1.0, 0.25),
                (3.0, 0.5),
                (8.0, 1.0),
                (16.0, 2.0),
                (30.0, 3.0),
            )
            if span_h <= lim
        ),
        6.0,
    )


class SunTimes(NamedTuple):
    """Sunrises and sunsets [UNIX s] within a flight, and whether the sun is up at its start."""

    rises: list[float]
    sets: list[float]
    up_at_start: bool


def sun_times(flight: Flight) -> SunTimes:
    """Sunrise and sunset times [UNIX s] within the flight at its recorded site: the sun's
    centre through the horizon (geometric zenith 90 deg, pvlib SPA through
    :class:`sitl_aircraft.sun.SunTable`; the dawn of :func:`sitl_aircraft.mission.sunrise_utc`)."""
    from sitl_aircraft.params import Site, load_params
    from sitl_aircraft.sun import SunTable

    v = flight.vehicle
    site = Site(latitude_deg=v.latitude_deg, longitude_deg=v.longitude_deg, utc_offset_h=v.utc_offset_h)
    solar = v.solar if v.solar is not None else load_params("martin2018").solar  # the direction does not depend on it
    t0, t1 = float(flight.t[0]), float(flight.t[-1])
    table = SunTable.compute(site, solar, t0, max(t1, t0 + 60.0))
    rises, sets = table.crossings()
    return SunTimes([r for r in rises if t0 <= r <= t1], [x for x in sets if t0 <= x <= t1], bool(table.u[0] > 0.0))


def _nights(t0: float, t1: float, sun: SunTimes) -> list[tuple[float, float]]:
    """(start, end) [UNIX s] of the dark spans within [t0, t1]."""
    out, start = [], (None if sun.up_at_start else t0)
    for tc, kind in sorted([(r, "rise") for r in sun.rises] + [(x, "set") for x in sun.sets]):
        if kind == "set":
            start = tc
        elif start is not None:
            out.append((start, tc))
            start = None
    if start is not None:
        out.append((start, t1))
    return [(a, b) for a, b in out if b > a]


def _sun_marks(
    ax: Any, f: Flight, clock: _Clock, sun: SunTimes, *, text: bool = True, shade: bool = True, color: str = "goldenrod"
) -> None:
    """Shade the night and mark sunrise and sunset (with their local clock time) on ``ax``."""
    if shade:
        for a, b in _nights(float(f.t[0]), float(f.t[-1]), sun):
            ax.axvspan(clock.x(a), clock.x(b), color="0.9", zorder=0, lw=0)
    for tc, name in [(r, "sunrise") for r in sun.rises] + [(x, "sunset") for x in sun.sets]:
        ax.axvline(clock.x(tc), color=color, lw=1.0, ls="-.", zorder=1)
        if text:
            ax.annotate(
                f"{name} {_clock_text(tc, clock.offset_h)}",
                (clock.x(tc), 0.0),
                xycoords=("data", "axes fraction"),
                rotation=90,
                xytext=(3, 4),
                textcoords="offset points",
                va="bottom",
                fontsize=7,
                color="darkgoldenrod",
            )


def _first(mask: np.ndarray) -> int | None:
    idx = np.flatnonzero(mask)
    return int(idx[0]) if idx.size else None


def _station(ax: Any, flight: Flight) -> None:
    a = np.linspace(0.0, 2.0 * math.pi, 200)
    v = flight.vehicle
    for r, style, name in ((v.station_radius, "-", "station radius"), (v.station_radius_hard, ":", "hard radius")):
        if not math.isfinite(r):  # an imported autopilot log: no station
            continue
        ax.plot(r * np.sin(a) / 1e3, r * np.cos(a) / 1e3, style, color="0.45", lw=1.0, label=f"{name} {r / 1e3:g} km")


def _orbit_window(flight: Flight, orbit_h: float) -> tuple[int, int, str]:
    """Index range [i0, i1) of the detailed orbit and a note if it had to be moved: the
    ORBIT_WINDOW_S from ``orbit_h`` after the start, moved to the recording's last
    ORBIT_WINDOW_S when it ends before (the whole recording when it is shorter)."""
    t = flight.t
    start = t[0] + orbit_h * 3600.0
    note = ""
    if start + ORBIT_WINDOW_S > t[-1]:
        moved = max(t[0], t[-1] - ORBIT_WINDOW_S)
        how = f"moved from {orbit_h:g} h" if moved != start else "cut short"
        start = moved
        note = f" ({how}: the recording ends {(t[-1] - t[0]) / 3600.0:.2f} h after its start)"
    i0 = int(np.searchsorted(t, start))
    i1 = int(np.searchsorted(t, start + ORBIT_WINDOW_S, side="right"))
    return i0, max(i1, min(i0 + 2, t.size)), note


def orbit_window_text(flight: Flight, orbit_h: float) -> str:
    """The detailed orbit's window as the orbit figure's title and ``summary.md`` give it:
    local and UTC clock time of its start, hours after the recording's start, its length."""
    i0, i1, note = _orbit_window(flight, orbit_h)
    t0, off = float(flight.t[i0]), float(flight.vehicle.utc_offset_h)
    return (
        f"from {_clock_text(t0, off)} local ({_clock_text(t0)} UTC), {(t0 - flight.t[0]) / 3600.0:.2f} h after the "
        f"start, {(flight.t[i1 - 1] - t0) / 60.0:.1f} min{note}"
    )


# ---------------------------------------------------------------------------------------- figures
def _fig_energy(
    flights: Sequence[Flight], suns: Sequence[SunTimes], out: pathlib.Path, written: list[pathlib.Path]
) -> None:
    fig = _figure(9.0, 5.0)
    ax = fig.add_subplot()
    colors = [f"C{i % 10}" for i in range(len(flights))]
    clocks = [_Clock(f) for f in flights]
    for f, c, clock, sun in zip(flights, colors, clocks, suns):
        x = clock.x(f.t)
        ax.plot(x, f.states["E"] / 1e6, "-", color=c, lw=1.6, label=f"{f.label}: battery")
        ax.plot(x, f.total_energy / 1e6, "--", color=c, lw=1.6, label=f"{f.label}: total (battery + potential)")
        one = len(flights) == 1
        _sun_marks(ax, f, clock, sun, text=one, shade=one, color="goldenrod" if one else c)
    top = max(_peak(f.total_energy) for f in flights)
    caps = {round(f.vehicle.capacity / 1e6, 3) for f in flights if top > 0.6 * f.vehicle.capacity}
    for cap in sorted(caps):
        ax.axhline(cap, color="0.5", lw=0.8, ls=":")
        ax.annotate(
            "battery capacity",
            (0.0, cap),
            xycoords=("axes fraction", "data"),
            xytext=(4, 3),
            textcoords="offset points",
            fontsize=8,
            color="0.4",
        )
    offsets = {c.offset_h for c in clocks}
    dates = {c.label for c in clocks}
    span = max(float(c.x(f.t[-1]) - c.x(f.t[0])) for c, f in zip(clocks, flights))
    if len(dates) == 1:
        label = clocks[0].label
    else:  # several dates (or sites): the local time of day of each, overlaid
        label = "local standard time of day at each recording's site and date" + (
            f" ({_zone(next(iter(offsets)))})" if len(offsets) == 1 else ""
        )
    _clock_axes(ax, span, next(iter(offsets)) if len(offsets) == 1 else None, label)
    if len(flights) > 1:
        ax.plot([], [], color="0.4", lw=1.0, ls="-.", label="sunrise / sunset (recording's colour)")
    ax.set_ylabel("energy [MJ]")
    _kwh_axis(ax)
    ax.set_title("Battery and total energy (cf. Figs. 16-17)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="best")
    _save(fig, out / "energy.png", written)


def _fig_power(f: Flight, sun: SunTimes, slug: str, out: pathlib.Path, written: list[pathlib.Path]) -> None:
    s = f.states
    fig = _figure(9.0, 5.0)
    ax = fig.add_subplot()
    clock = _Clock(f)
    x = clock.x(f.t)
    ax.plot(x, s["p_solar"] / 1e3, color="C1", lw=1.2, label="solar power in")
    ax.plot(x, s["p_required"] / 1e3, color="C3", lw=1.2, label="power required out (propulsion + payload)")
    ax.plot(x, s["p_battery"] / 1e3, color="C0", lw=0.8, alpha=0.7, label="battery power (+ charging)")
    _clock_axes(ax, float(x[-1] - x[0]), clock.offset_h, clock.label)
    ax.set_ylabel("power [kW]")
    ax.grid(alpha=0.3)
    for a, b in _nights(float(f.t[0]), float(f.t[-1]), sun):
        ax.axvspan(clock.x(a), clock.x(b), color="0.9", zorder=0, lw=0)
    ax2 = ax.twinx()
    ax2.plot(x, s["h"] / 1e3, color="C2", lw=1.6, label="altitude")
    ax2.set_ylabel("altitude [km]", color="C2")
    # 1) battery full, 2) sunset, 3) minimum height reached after sunset; and the sunrise
    marks: list[tuple[float, str, str]] = []
    i_full = _first(s["E"] >= 0.999 * f.vehicle.capacity)
    if i_full is not None:
        marks.append((float(x[i_full]), f"1) battery full {_clock_text(f.t[i_full], clock.offset_h)}", "k"))
    for t_rise in sun.rises:
        marks.append((float(clock.x(t_rise)), f"sunrise {_clock_text(t_rise, clock.offset_h)}", "darkgoldenrod"))
    for t_set in sun.sets[:1]:
        marks.append((float(clock.x(t_set)), f"2) sunset {_clock_text(t_set, clock.offset_h)}", "darkgoldenrod"))
        i_min = _first((f.t >= t_set) & (s["h"] <= f.vehicle.h_min + 5.0))
        if i_min is not None:
            marks.append((float(x[i_min]), f"3) minimum height {_clock_text(f.t[i_min], clock.offset_h)}", "k"))
    span = max(float(x[-1] - x[0]), 1e-9)
    last = -math.inf
    for xm, text, color in sorted(marks):
        left = xm - last < 0.03 * span  # next to the previous mark: its label on the other side
        last = xm
        ax.axvline(xm, color=color, lw=0.8, ls="--")
        ax.annotate(
            text,
            (xm, 1.0),
            xycoords=("data", "axes fraction"),
            rotation=90,
            xytext=(-3 if left else 3, -4),
            textcoords="offset points",
            va="top",
            ha="right" if left else "left",
            fontsize=8,
            color=color,
        )
    lines = ax.get_legend_handles_labels()
    lines2 = ax2.get_legend_handles_labels()
    fig.legend(lines[0] + lines2[0], lines[1] + lines2[1], fontsize=8, loc="outside lower center", ncols=4)
    ax.set_title(f"Power in and out, and altitude: {f.label} (cf. Fig. 14; night shaded)")
    _save(fig, out / f"power_{slug}.png", written)


#: Colours of the flight modes on the timeline (others grey).
_MODE_COLORS: Final = {"GUIDED": "tab:green", "LOITER": "tab:red", "AUTO": "tab:blue", "MANUAL": "tab:purple"}
_SEVERITY_COLORS: Final = {"info": "tab:blue", "warning": "tab:orange", "error": "tab:red"}
#: Summary counters of the link's and the plans' health, as the timeline and summary.md show them.
LINK_COUNTERS: Final = (
    ("plans_flown", "plans flown", "d"),
    ("n_rejected", "plans refused", "d"),
    ("failsafe_s", "time in LOITER [s]", ".0f"),
    ("stalls", "lockstep stalls", "d"),
    ("rx_dropped_foreign", "frames from others dropped", "d"),
    ("rx_bad_signature", "bad signatures", "d"),
    ("states_rejected", "states rejected", "d"),
    ("state_jumps", "state jumps", "d"),
    ("rebinds", "re-binds", "d"),
)


def _spans(values: np.ndarray) -> list[tuple[int, int, Any]]:
    """Runs [i0, i1) of equal consecutive values, with the value."""
    if values.size == 0:
        return []
    change = np.flatnonzero(values[1:] != values[:-1]) + 1
    starts = np.r_[0, change]
    ends = np.r_[change, values.size]
    return [(int(a), int(b), values[a]) for a, b in zip(starts, ends)]


def telemetry_gaps(flight: Flight, gap_s: float = 5.0) -> int:
    """Gaps of more than ``gap_s`` s of vehicle time between consecutive recorded states."""
    return int(np.count_nonzero(np.diff(flight.t) > gap_s))


def _fig_timeline(f: Flight, sun: SunTimes, slug: str, out: pathlib.Path, written: list[pathlib.Path]) -> None:
    s = f.states
    clock = _Clock(f)
    x = clock.x(f.t)
    fig = _figure(11.0, 7.5)
    gs = fig.add_gridspec(4, 2, height_ratios=[2.2, 0.7, 1.2, 1.3], width_ratios=[4.0, 1.25])
    ax_soc = fig.add_subplot(gs[0, 0])
    ax_mode = fig.add_subplot(gs[1, 0], sharex=ax_soc)
    ax_ev = fig.add_subplot(gs[2, 0], sharex=ax_soc)
    ax_link = fig.add_subplot(gs[3, 0], sharex=ax_soc)
    ax_txt = fig.add_subplot(gs[:, 1])
    # state of charge
    ax_soc.plot(x, 100.0 * f.soc, color="C0", lw=1.6, label="state of charge")
    ax_soc.set_ylim(0.0, 105.0)
    ax_soc.set_ylabel("state of charge [%]")
    ax_soc.grid(alpha=0.3)
    _sun_marks(ax_soc, f, clock, sun)
    ax_soc.legend(fontsize=8, loc="upper left")
    # flight mode and lockstep holds
    dt_end = float(np.median(np.diff(x))) if x.size > 1 else 1.0 / 3600.0
    for i0, i1, mode in _spans(s["mode"]):
        xe = x[i1] if i1 < x.size else x[-1] + dt_end
        ax_mode.broken_barh([(x[i0], xe - x[i0])], (1.1, 0.8), color=_MODE_COLORS.get(str(mode), "0.6"), lw=0)
    for i0, i1, hold in _spans(s["holding"]):
        if hold:
            xe = x[i1] if i1 < x.size else x[-1] + dt_end
            ax_mode.broken_barh([(x[i0], max(xe - x[i0], dt_end))], (0.1, 0.8), color="0.35", lw=0)
    for mode in dict.fromkeys(str(m) for m in s["mode"]):
        ax_mode.plot(
            [],
            [],
            lw=6,
            color=_MODE_COLORS.get(mode, "0.6"),
            label={"LOITER": "LOITER (failsafe orbit)", "": "(no mode)"}.get(mode, mode),
        )
    if s["holding"].any():
        ax_mode.plot([], [], lw=6, color="0.35", label="holding for a plan (lockstep)")
    ax_mode.set_ylim(0.0, 2.0)
    ax_mode.set_yticks([0.5, 1.5], ["holding", "mode"], fontsize=8)
    ax_mode.legend(fontsize=7, loc="upper left", ncols=4, bbox_to_anchor=(0.0, -0.05))
    # events by kind, coloured by severity; solves that needed the failure policy
    kinds = sorted(
        {e.kind for _, e in f.events} | ({"solver policy"} if any(r.policy != "warm" for _, r in f.solves) else set())
    )
    row = {k: i for i, k in enumerate(kinds)}
    for sev, color in _SEVERITY_COLORS.items():
        pts = [(clock.x(t), row[e.kind]) for t, e in f.events if e.severity == sev]
        if pts:
            xs, ys = zip(*pts)
            ax_ev.scatter(xs, ys, s=22, marker="|" if sev == "info" else "o", color=color, label=sev, zorder=3)
    bad = (
        [(clock.x(t), row["solver policy"]) for t, r in f.solves if r.policy != "warm"]
        if "solver policy" in row
        else []
    )
    if bad:
        xs, ys = zip(*bad)
        ax_ev.scatter(
            xs, ys, s=22, marker="x", color="tab:orange", label="solve not warm (cold retry, tail, orbit)", zorder=3
        )
    ax_ev.set_yticks(range(len(kinds)), kinds, fontsize=7)
    ax_ev.set_ylim(-0.7, max(len(kinds), 1) - 0.3)
    ax_ev.grid(alpha=0.3, axis="x")
    ax_ev.set_ylabel("events", fontsize=8)
    if kinds:
        ax_ev.legend(fontsize=7, loc="upper left", ncols=4, bbox_to_anchor=(0.0, -0.05))
    else:
        ax_ev.text(
            0.5, 0.5, "no events recorded", transform=ax_ev.transAxes, ha="center", va="center", fontsize=8, color="0.4"
        )
    # link health: states received per minute of vehicle time
    minute = np.floor((f.t - f.t[0]) / 60.0).astype(int)
    counts = np.bincount(minute)
    if counts.size > 1 and f.t[-1] - f.t[0] < 60.0 * counts.size - 1.0:  # the last minute is not whole
        counts = counts[:-1]
    xm = clock.x(f.t[0] + 60.0 * np.arange(counts.size))
    ax_link.step(xm, counts, where="post", color="C4", lw=1.2, label="states received per minute")
    ax_link.set_ylim(0.0, max(65.0, float(counts.max()) * 1.1))
    ax_link.set_ylabel("states / min", fontsize=8)
    ax_link.grid(alpha=0.3)
    ax_link.legend(fontsize=7, loc="lower left")
    for a in (ax_soc, ax_mode, ax_ev):
        a.tick_params(labelbottom=False)
    _clock_axes(ax_link, float(x[-1] - x[0]), None, clock.label)
    _utc_axis(ax_soc, float(x[-1] - x[0]), clock.offset_h)
    # the summary's counters
    ax_txt.axis("off")
    lines = ["Link and plan health", ""]
    if f.summary:
        for key, name, fmt in LINK_COUNTERS:
            v = f.summary.get(key)
            lines.append(f"{name:<27}{format(v, fmt) if isinstance(v, (int, float)) else '—':>7}")
    else:
        lines.append("no /summary in the recording" + (" (truncated)" if f.truncated else ""))
    lines += [
        "",
        f"{'telemetry gaps > 5 s':<27}{telemetry_gaps(f):>7}",
        f"{'lowest state of charge':<27}{_percent(_lowest(f.soc))}",
        f"{'final state of charge':<27}{_percent(float(f.soc[-1]))}",
    ]
    ax_txt.text(
        0.0, 1.0, "\n".join(lines), va="top", ha="left", family="monospace", fontsize=7.5, transform=ax_txt.transAxes
    )
    fig.suptitle(f"Timeline: {f.label} (night shaded)")
    _save(fig, out / f"timeline_{slug}.png", written)


def _extent_km(f: Flight) -> float:
    """Half-width of a top view [km]: the hard station radius, or for an imported autopilot log
    (no station) the farthest the flight went from its home."""
    r = f.vehicle.station_radius_hard
    return (r if math.isfinite(r) else max(float(np.nanmax(f.radius)), 1.0)) / 1e3


def _sun_pointer(ax: Any, sun: np.ndarray | None, length_km: float, *, at: tuple[float, float] = (0.0, 0.0)) -> None:
    """A golden arrow toward the sun's azimuth on a top view (east, north in km)."""
    if sun is None:
        return
    e, n, u = sun
    horiz = math.hypot(e, n)
    if horiz < 1e-9:
        return
    elev = math.degrees(math.atan2(u, horiz))
    ax.annotate(
        "",
        xy=(at[0] + length_km * e / horiz, at[1] + length_km * n / horiz),
        xytext=at,
        arrowprops={"arrowstyle": "-|>", "color": "goldenrod", "lw": 2.5},
    )
    ax.plot([], [], color="goldenrod", lw=2.5, label=f"toward the sun (elevation {elev:.0f} deg)")


def _fig_path(f: Flight, slug: str, orbit_h: float, out: pathlib.Path, written: list[pathlib.Path]) -> None:
    from mpl_toolkits.mplot3d import Axes3D  # noqa: F401  (registers the 3d projection)

    s = f.states
    east, north, h = s["y"] / 1e3, s["x"] / 1e3, s["h"] / 1e3
    i0, _i1, _ = _orbit_window(f, orbit_h)
    t_sun = f.t[min(i0, f.n_states - 1)]
    sun_arr = sun_vectors(f, np.array([t_sun]))
    sun = sun_arr[0] if sun_arr is not None else None
    r_km = _extent_km(f)
    fig = _figure(13.0, 6.0)
    ax = fig.add_subplot(1, 2, 1)
    _station(ax, f)
    clock = _Clock(f)
    x_clock = clock.x(f.t)
    sc = ax.scatter(east, north, c=x_clock, s=1.0, cmap="viridis", rasterized=True)
    ax.plot(east[0], north[0], "k^", ms=6, label="start")
    _sun_pointer(ax, sun, 0.9 * r_km)
    ax.set_aspect("equal")
    lim = 1.08 * max(r_km, float(np.nanmax(np.abs(np.r_[east, north]))))
    ax.set_xlim(-lim, lim)
    ax.set_ylim(-lim, lim)
    ax.set_xlabel("east [km]")
    ax.set_ylabel("north [km]")
    ax.set_title("from above")
    ax.legend(fontsize=7, loc="lower left")
    from matplotlib.ticker import FuncFormatter, MultipleLocator

    fig.colorbar(
        sc,
        ax=ax,
        label=f"local time ({_zone(clock.offset_h)})",
        shrink=0.8,
        ticks=MultipleLocator(_tick_step(float(x_clock[-1] - x_clock[0]))),
        format=FuncFormatter(lambda v, _: _hhmm(v)),
    )

    ax3 = fig.add_subplot(1, 2, 2, projection="3d")
    keep = np.unique(np.linspace(0, f.n_states - 1, min(f.n_states, 20000)).astype(int))
    ax3.scatter(east[keep], north[keep], h[keep], c=x_clock[keep], s=0.6, cmap="viridis", rasterized=True)
    a = np.linspace(0, 2 * math.pi, 100)
    r = f.vehicle.station_radius / 1e3 if math.isfinite(f.vehicle.station_radius) else r_km
    for z in (f.vehicle.h_min / 1e3,):
        ax3.plot(r * np.sin(a), r * np.cos(a), np.full_like(a, z), color="0.5", lw=0.8)
    if sun is not None:
        # a golden pointer from above the centre of the path toward the sun, ending in a star
        z_top = float(np.nanmax(h))
        span = max(z_top - float(np.nanmin(h)), 0.5)
        tip = (sun[0] * r, sun[1] * r, z_top + 0.5 * span * max(sun[2], 0.0) + 0.1 * span)
        ax3.plot([0.0, tip[0]], [0.0, tip[1]], [z_top + 0.1 * span, tip[2]], color="goldenrod", lw=2.5, zorder=10)
        ax3.scatter([tip[0]], [tip[1]], [tip[2]], marker="*", s=160, color="goldenrod", zorder=11)
    ax3.set_xlabel("east [km]")
    ax3.set_ylabel("north [km]")
    ax3.set_zlabel("altitude [km]")
    ax3.set_title("in 3D (golden: toward the sun)")
    wind = recorded_wind(f)
    drift = _wind_row(f)
    if wind != "calm":
        ax.plot(
            [0.0, float(np.nanmean(east))],
            [0.0, float(np.nanmean(north))],
            "-",
            color="tab:red",
            lw=1.5,
            label=f"drift {drift['drift_m']:.0f} m",
        )
        ax.legend(fontsize=7, loc="lower left")
    fig.suptitle(
        f"Flight path: {f.label} (cf. Figs. 9-10; sun at {_clock_text(t_sun, clock.offset_h)} local, "
        f"{_clock_text(t_sun)} UTC)" + (f"; wind {wind}" if wind != "calm" else "")
    )
    _save(fig, out / f"path_{slug}.png", written)


def _fig_orbit(f: Flight, slug: str, orbit_h: float, out: pathlib.Path, written: list[pathlib.Path]) -> None:
    s = f.states
    i0, i1, _ = _orbit_window(f, orbit_h)
    sl = slice(i0, i1)
    clock = _Clock(f)
    x_clock = clock.x(f.t[sl])
    east, north = s["y"][sl] / 1e3, s["x"][sl] / 1e3
    mid = f.t[(i0 + i1 - 1) // 2]
    sun_arr = sun_vectors(f, np.array([mid]))
    fig = _figure(13.0, 7.0)
    gs = fig.add_gridspec(5, 2, width_ratios=[1.15, 1.0])
    ax = fig.add_subplot(gs[:, 0])
    _station(ax, f)
    sc = ax.scatter(east, north, c=s["p_solar"][sl] / 1e3, s=6, cmap="plasma")
    ax.plot(east, north, color="0.6", lw=0.5, zorder=0)
    ax.plot(east[0], north[0], "k^", ms=7, label="start of the window")
    if east.size > 1:
        ax.annotate(
            "",
            xy=(east[min(5, east.size - 1)], north[min(5, east.size - 1)]),
            xytext=(east[0], north[0]),
            arrowprops={"arrowstyle": "->", "color": "k"},
        )
    r_km = _extent_km(f)
    _sun_pointer(
        ax,
        sun_arr[0] if sun_arr is not None else None,
        0.6 * r_km,
        at=(float(np.nanmean(east)), float(np.nanmean(north))),
    )
    ax.set_aspect("equal")
    lim = 1.08 * r_km
    ax.set_xlim(-lim, lim)
    ax.set_ylim(-lim, lim)
    ax.set_xlabel("east [km]")
    ax.set_ylabel("north [km]")
    ax.legend(fontsize=7, loc="lower left")
    fig.colorbar(sc, ax=ax, label="solar power [kW]", shrink=0.7)
    panels = (
        ("airspeed V [m/s]", s["V"][sl]),
        ("angle of attack [deg]", np.degrees(s["alpha"][sl])),
        ("bank [deg]", np.degrees(s["bank"][sl])),
        ("thrust [N]", s["thrust"][sl]),
        ("altitude [m]", s["h"][sl]),
    )
    first = None
    for k, (name, values) in enumerate(panels):
        a = fig.add_subplot(gs[k, 1], sharex=first)
        first = first or a
        a.plot(x_clock, values, lw=1.3)
        a.set_ylabel(name, fontsize=8)
        a.grid(alpha=0.3)
        a.tick_params(labelsize=8)
        if k < len(panels) - 1:
            a.tick_params(labelbottom=False)
    _clock_axes(a, float(x_clock[-1] - x_clock[0]), clock.offset_h, f"local time ({_zone(clock.offset_h)})", utc=False)
    fig.suptitle(f"One orbit in detail: {f.label}, {orbit_window_text(f, orbit_h)} (cf. Fig. 11)", fontsize=10)
    _save(fig, out / f"orbit_{slug}.png", written)


# ---------------------------------------------------------------------------------------- summary
class Coverage(NamedTuple):
    """A recording's ``/mission/coverage`` (:class:`~gcs_planner.log.topics.CoverageRecord`):
    vehicle times (UNIX s), the coverage range c(h) of Hosseini & Mesbahi eq. (1) (m) and the
    coverage integral of eq. (13) since the first state (km*s)."""

    t: np.ndarray
    c_m: np.ndarray
    C_kms: np.ndarray


def read_coverage(path: pathlib.Path | str) -> Coverage | None:
    """The coverage recorded in ``path`` in vehicle-time order, or None if it has none (a run
    without a coverage objective); undecodable payloads are skipped."""
    import json

    from gcs_planner.log.reader import open_recording
    from gcs_planner.log.topics import COVERAGE_TOPIC, CoverageRecord, from_dict

    rows = []
    for msg in open_recording(path).iter_messages([COVERAGE_TOPIC]):
        try:
            r = from_dict(CoverageRecord, json.loads(msg.data))
        except (ValueError, TypeError):
            continue
        rows.append((r.t, r.c_m, r.C_kms))
    if not rows:
        return None
    a = np.array(sorted(rows), dtype=float)
    return Coverage(a[:, 0], a[:, 1], a[:, 2])


def summary_rows(flights: Sequence[Flight]) -> list[dict[str, Any]]:
    """The Table-12 numbers and solver statistics of each flight (energies in MJ and kWh,
    times in s wall; the battery capacity and the final and lowest state of charge from the
    recorded aircraft; the start as ``YYYY-MM-DD HH:MM`` UTC and local; the link's counters of
    :data:`LINK_COUNTERS` from the recording's ``/summary``, None without one). ``improvement_kWh`` is the final total
    energy minus that of the first ``orbit`` flight of the same season (None if there is none, or for the orbit
    itself)."""
    rows = []
    for f in flights:
        te = f.total_energy
        solve_s = np.array([r.solve_s for _, r in f.solves], dtype=float)
        iters = np.array([r.iterations for _, r in f.solves], dtype=float)
        rows.append(
            {
                "label": f.label,
                "file": f.path.name,
                "planner": f.planner or "?",
                "season": f.season or "?",
                "hours": float((f.t[-1] - f.t[0]) / 3600.0),
                "TE_max_MJ": _peak(te) / 1e6,
                "E_end_MJ": float(f.states["E"][-1] / 1e6),
                "capacity_MJ": float(f.vehicle.capacity / 1e6),
                "soc_end": float(f.soc[-1]),
                "soc_min": _lowest(f.soc),
                "t_start_utc": _clock_text(float(f.t[0]), 0.0, date=True),
                "t_start_local": _clock_text(float(f.t[0]), f.vehicle.utc_offset_h, date=True),
                "utc_offset_h": float(f.vehicle.utc_offset_h),
                "telemetry_gaps": telemetry_gaps(f),
                **{key: (f.summary or {}).get(key) for key, _, _ in LINK_COUNTERS},
                "TE_end_MJ": float(te[-1] / 1e6),
                "max_radius_m": float(np.nanmax(f.radius)),
                "n_solves": len(f.solves),
                "n_failed": int(sum(not r.success for _, r in f.solves)),
                "solve_s_mean": float(solve_s.mean()) if solve_s.size else None,
                "solve_s_p95": float(np.percentile(solve_s, 95)) if solve_s.size else None,
                "solve_s_max": float(solve_s.max()) if solve_s.size else None,
                "iterations_mean": float(iters.mean()) if iters.size else None,
                "iterations_max": int(iters.max()) if iters.size else None,
                "truncated": f.truncated,
                "improvement_kWh": None,
                **_coverage_row(f),
                **_wind_row(f),
            }
        )
    for row in rows:
        if row["planner"] == "orbit":
            continue
        ref = next((r for r in rows if r["planner"] == "orbit" and r["season"] == row["season"]), None)
        if ref is not None:
            row["improvement_kWh"] = (row["TE_end_MJ"] - ref["TE_end_MJ"]) / _MJ_PER_KWH
    return rows


def recorded_wind(f: Flight) -> str:
    """The wind a recording was flown in, as its ``/config`` records it: the vehicle's
    ``[disturbances] wind`` (a rehearsal's truth), else the one the ground station knew
    (``fly --wind``), else calm."""
    rc = f.recorded
    vc = getattr(rc, "vehicle_config", None)
    if vc is not None:
        return str(vc.disturbances.wind)
    return str((getattr(rc, "rehearsal", None) or {}).get("wind") or "calm")


def _wind_row(f: Flight) -> dict[str, Any]:
    """The wind keys of a summary row: ``wind`` (:func:`recorded_wind`), ``station_held`` and
    ``t_station_lost_utc`` (the recording's ``/summary``; None without), and the drift of the
    orbit: ``drift_m``, how far the mean position of the flight is from the station centre, and
    ``drift_to_deg``, toward which bearing (deg clockwise from north; None within 1 m)."""
    summ = f.summary or {}
    x, y = float(np.nanmean(f.states["x"])), float(np.nanmean(f.states["y"]))
    drift = math.hypot(x, y)
    return {
        "wind": recorded_wind(f),
        "station_held": summ.get("station_held"),
        "t_station_lost_utc": summ.get("t_station_lost_utc"),
        "drift_m": drift,
        "drift_to_deg": (math.degrees(math.atan2(y, x)) % 360.0) if drift >= 1.0 else None,
    }


def _coverage_row(f: Flight) -> dict[str, Any]:
    """The coverage keys of a summary row: ``coverage_kms`` (the integral of eq. 13 at the
    recording's end, km*s), ``coverage_mean_m`` (its mean range, m), ``objective``; None
    without ``/mission/coverage``."""
    cov = read_coverage(f.path)
    objective = (f.summary or {}).get("objective")
    if cov is None:
        return {"coverage_kms": None, "coverage_mean_m": None, "objective": objective}
    span = float(cov.t[-1] - cov.t[0])
    return {
        "coverage_kms": float(cov.C_kms[-1]),
        "coverage_mean_m": float(cov.C_kms[-1] * 1e3 / span) if span > 0 else None,
        "objective": objective,
    }


def _n(v: float | None, fmt: str = ".2f") -> str:
    return "—" if v is None or not math.isfinite(v) else format(v, fmt)


def _write_summary(
    flights: Sequence[Flight],
    suns: Sequence[SunTimes],
    figures: Sequence[pathlib.Path],
    out: pathlib.Path,
    orbit_h: float,
) -> pathlib.Path:
    rows = summary_rows(flights)
    k = _MJ_PER_KWH
    lines = [
        "# Flight report",
        "",
        (
            "Total energy = battery + m g (h - h_min). Improvement: final total energy minus that of "
            "the orbit recording of the same season (as in the paper's Table 12). Clock times are "
            "local standard time at the recording's site (UTC + its offset) and UTC, as on the figures."
        ),
        "",
        "## Energy (cf. Table 12)",
        "",
        (
            "| recording | planner | season | duration [h] | max total energy [MJ] | [kWh] "
            "| final battery [MJ] | [kWh] | final total energy [MJ] | [kWh] | improvement [kWh] "
            "| max distance [m] | battery capacity [MJ] | final SOC [%] | lowest SOC [%] |"
        ),
        "|---|---|---|--:|--:|--:|--:|--:|--:|--:|--:|--:|--:|--:|--:|",
    ]
    for r in rows:
        note = " (truncated)" if r["truncated"] else ""
        lines.append(
            f"| `{r['file']}`{note} | {r['planner']} | {r['season']} | {r['hours']:.2f} "
            f"| {r['TE_max_MJ']:.2f} | {r['TE_max_MJ'] / k:.2f} "
            f"| {r['E_end_MJ']:.2f} | {r['E_end_MJ'] / k:.2f} "
            f"| {r['TE_end_MJ']:.2f} | {r['TE_end_MJ'] / k:.2f} "
            f"| {_n(r['improvement_kWh'])} | {r['max_radius_m']:.0f} "
            f"| {r['capacity_MJ']:.2f} | {100.0 * r['soc_end']:.1f} | {100.0 * r['soc_min']:.1f} |"
        )
    lines += [
        "",
        "## Clock time",
        "",
        "| recording | zone | start (local) | start (UTC) | end (local) | sunrise (local) | sunset "
        "(local) | detailed orbit |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for f, r, sun in zip(flights, rows, suns):
        off, clock = r["utc_offset_h"], _Clock(f)  # "+1d": the day after the start's local date, as on the figures
        rises = ", ".join(_hhmm(clock.x(t)) for t in sun.rises) or "—"
        sets = ", ".join(_hhmm(clock.x(t)) for t in sun.sets) or "—"
        lines.append(
            f"| `{r['file']}` | {_zone(off)} | {r['t_start_local']} | {r['t_start_utc']} "
            f"| {_clock_text(float(f.t[-1]), off, date=True)} | {rises} | {sets} | {orbit_window_text(f, orbit_h)} |"
        )
    lines += [
        "",
        "## Link and plan health",
        "",
        "From each recording's `/summary` (— where it has none) and its recorded states.",
        "",
        "| recording | " + " | ".join(name for _, name, _ in LINK_COUNTERS) + " | telemetry gaps > 5 s |",
        "|---|" + "--:|" * (len(LINK_COUNTERS) + 1),
    ]
    for r in rows:
        cells = [format(r[key], fmt) if isinstance(r[key], (int, float)) else "—" for key, _, fmt in LINK_COUNTERS]
        lines.append(f"| `{r['file']}` | " + " | ".join(cells) + f" | {r['telemetry_gaps']} |")
    lines += [
        "",
        "## Solver",
        "",
        ("| recording | solves | failed | solve time mean [s] | p95 [s] | max [s] | iterations mean | max |"),
        "|---|--:|--:|--:|--:|--:|--:|--:|",
    ]
    for r in rows:
        lines.append(
            f"| `{r['file']}` | {r['n_solves']} | {r['n_failed']} | {_n(r['solve_s_mean'], '.3f')} "
            f"| {_n(r['solve_s_p95'], '.3f')} | {_n(r['solve_s_max'], '.3f')} "
            f"| {_n(r['iterations_mean'], '.1f')} | "
            f"{_n(r['iterations_max'], 'd') if r['iterations_max'] is not None else '—'} |"
        )
    if any(r["wind"] != "calm" or r["station_held"] is False for r in rows):
        lines += [
            "",
            "## Wind and drift",
            "",
            (
                "The wind each recording was flown in (its `/config`), whether the station was held (its `/summary`), "
                "and the drift: how far the mean position of the flight is from the station centre, and "
                "toward which bearing."
            ),
            "",
            "| recording | wind | station held | lost from (UTC) | max distance [m] | drift [m] | drift toward [deg] |",
            "|---|---|---|---|--:|--:|--:|",
        ]
        for r in rows:
            held = "—" if r["station_held"] is None else ("yes" if r["station_held"] else "**no**")
            lines.append(
                f"| `{r['file']}` | {r['wind']} | {held} | {r['t_station_lost_utc'] or '—'} | {r['max_radius_m']:.0f} "
                f"| {r['drift_m']:.0f} | {_n(r['drift_to_deg'], '.0f')} |"
            )
    covered = [r for r in rows if r["coverage_kms"] is not None]
    if covered:
        lines += [
            "",
            "## Coverage (Hosseini & Mesbahi eq. 13)",
            "",
            "From each recording's `/mission/coverage`: the sensor's exact coverage range c(h) of eq. (1) "
            "integrated over the flight.",
            "",
            "| recording | objective | coverage [km*s] | mean range [m] |",
            "|---|---|--:|--:|",
        ]
        for r in covered:
            lines.append(
                f"| `{r['file']}` | {r['objective'] or '—'} | {r['coverage_kms']:.1f} | "
                f"{_n(r['coverage_mean_m'], '.1f')} |"
            )
    lines += ["", "## Figures", ""]
    lines += [f"![{p.stem}]({p.name})" for p in figures]
    lines += [
        "",
        (
            f"Detailed orbit: {ORBIT_WINDOW_S / 60:.0f} min from {orbit_h:g} h after the start of each recording, "
            "or its last 8 min when it ends before (column *detailed orbit* above, as in each orbit figure's title)."
        ),
        "",
    ]
    for f in flights:
        if f.truncated:
            lines.append(f"* `{f.path.name}` is truncated ({f.stop_reason}); shown up to where it ends.")
        if f.skipped:
            lines.append(f"* `{f.path.name}`: {f.skipped} payloads could not be decoded.")
        lines.append(
            f"* `{f.path.name}`: vehicle data from {f.vehicle.source} (battery "
            f"{f.vehicle.capacity / 1e6:.2f} MJ, mass {f.vehicle.mass:.1f} kg, h_min "
            f"{f.vehicle.h_min:.0f} m; site {f.vehicle.latitude_deg:.4f}, {f.vehicle.longitude_deg:.4f}, "
            f"{_zone(f.vehicle.utc_offset_h)})."
        )
    path = out / "summary.md"
    try:
        path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    except OSError as exc:
        raise ReportError(f"cannot write {path}: {exc}") from exc
    return path


def make_report(
    paths: Sequence[pathlib.Path | str],
    out_dir: pathlib.Path | str,
    orbit_time: float | None = None,
    *,
    progress: bool = False,
) -> list[pathlib.Path]:
    """Write the figures and ``summary.md`` of the given recordings into ``out_dir``.

    Args:
        paths: one or more ``.mcap`` recordings (truncated ones are used up to where they end).
        out_dir: output directory (created).
        orbit_time: start of the detailed orbit after the start of each recording [h]; default
            2 h. Moved to the last 8 minutes when a recording ends before (the whole recording
            when it is shorter); the orbit figure and ``summary.md`` give the window used.
        progress: show progress lines on stderr while reading.

    Returns:
        The files written (PNGs, then ``summary.md``).

    Raises:
        ReportError: no recordings, a missing or unreadable one, a bad ``orbit_time``, or the
            output cannot be written.
    """
    if not paths:
        raise ReportError("no recordings given")
    orbit_h = DEFAULT_ORBIT_H if orbit_time is None else orbit_time
    if not (isinstance(orbit_h, (int, float)) and math.isfinite(orbit_h) and orbit_h >= 0.0):
        raise ReportError(f"orbit time must be a finite number of hours >= 0, got {orbit_time!r}")
    flights = [load_flight(p, error=ReportError, progress=progress) for p in paths]
    out = pathlib.Path(out_dir)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ReportError(f"cannot create {out}: {exc}") from exc
    written: list[pathlib.Path] = []
    suns = [sun_times(f) for f in flights]
    _fig_energy(flights, suns, out, written)
    used: set[str] = set()
    for f, sun in zip(flights, suns):
        slug = _slug(f.label)
        base, k = slug, 2
        while slug in used:
            slug, k = f"{base}_{k}", k + 1
        used.add(slug)
        _fig_power(f, sun, slug, out, written)
        _fig_timeline(f, sun, slug, out, written)
        _fig_path(f, slug, float(orbit_h), out, written)
        _fig_orbit(f, slug, float(orbit_h), out, written)
    written.append(_write_summary(flights, suns, written, out, float(orbit_h)))
    return written


# ---------------------------------------------------------------------------------------- cli
def _cmd_report(args: argparse.Namespace) -> int:
    files = make_report(args.logs, args.out, args.orbit_at, progress=True)
    print(f"wrote {len(files)} files to {args.out}:")
    for f in files:
        print(f"  {f}")
    return 0


def add_cli(
    add: Callable[[str, Callable[[argparse.Namespace], int], str], argparse.ArgumentParser],
) -> None:
    """Register ``report LOG.mcap [LOG.mcap ...] --out DIR [--orbit-at HOURS]``; the handler
    raises :class:`ReportError` on bad input."""
    sp = add("report", _cmd_report, "PNG figures like the paper's and a Table-12 summary of one or more recordings")
    sp.add_argument(
        "logs",
        type=pathlib.Path,
        nargs="+",
        metavar="LOG.mcap",
        help="recordings (several seasons and planners on one energy plot)",
    )
    sp.add_argument("--out", type=pathlib.Path, required=True, metavar="DIR", help="output directory")
    sp.add_argument(
        "--orbit-at",
        type=float,
        default=None,
        metavar="HOURS",
        help=f"start of the detailed orbit after the start [h] (default {DEFAULT_ORBIT_H:g})",
    )

"""The forecast figure: battery (MJ and % of capacity) and altitude against the site's clock
time, nights shaded, the reserve drawn, each variant's margin annotated (matplotlib, Agg)."""

from __future__ import annotations

import datetime as dt
from pathlib import Path
from typing import Sequence

import numpy as np

from .model import Forecast

__all__ = ["forecast_figure"]


def _clock(t: np.ndarray | float, offset_h: float) -> np.ndarray:
    """UNIX s to matplotlib date numbers of the site's local standard time."""
    import matplotlib.dates as mdates

    tt = np.atleast_1d(np.asarray(t, dtype=float)) + offset_h * 3600.0
    return mdates.date2num([dt.datetime.fromtimestamp(x, dt.timezone.utc).replace(tzinfo=None) for x in tt])


def _nights(f: Forecast) -> list[tuple[float, float]]:
    """(start, end) UNIX s of the nights within the forecast span."""
    t0, t1 = float(f.t[0]), float(f.t[-1])
    events = sorted([(s, "set") for s in f.sunsets] + [(r, "rise") for r in f.sunrises])
    out, start = [], None
    dark = not events or events[0][1] == "rise"  # before the first sunrise it is night
    start = t0 if dark else None
    for tc, kind in events:
        if kind == "set":
            start = tc
        elif start is not None:
            out.append((max(start, t0), min(tc, t1)))
            start = None
    if start is not None:
        out.append((max(start, t0), t1))
    return [(a, b) for a, b in out if b > a]


def forecast_figure(forecasts: Sequence[Forecast], path: Path, title: str = "") -> Path:
    """Write the figure of one or several forecasts (variants overlaid) to ``path`` (PNG)."""
    import matplotlib.dates as mdates
    from matplotlib.figure import Figure

    ref = forecasts[0]
    off = ref.utc_offset_h
    fig = Figure(figsize=(10, 6.5), layout="constrained")
    ax_e, ax_h = fig.subplots(2, 1, sharex=True, height_ratios=[2, 1])
    cap_mj = ref.capacity / 1e6
    for a, b in _nights(ref):
        for ax in (ax_e, ax_h):
            ax.axvspan(_clock(a, off)[0], _clock(b, off)[0], color="0.85", zorder=0, lw=0)
    for f in forecasts:
        s = f.summary()
        x = _clock(f.t, off)
        label = f.label or f.planner
        line, = ax_e.plot(x, f.E / 1e6, lw=1.6, label=f"{label}: margin {s['margin_MJ']:+.2f} MJ"
                          f"{'' if s['survives'] else ' (does not survive)'}")
        ax_h.plot(x, f.h / 1e3, lw=1.2, color=line.get_color())
        k = int(np.argmin(f.E))
        ax_e.annotate(f"lowest {f.E[k] / 1e6:.1f} MJ, margin {s['margin_MJ']:+.1f} MJ", (x[k], f.E[k] / 1e6), textcoords="offset points", xytext=(4, -12),
                      color=line.get_color(), fontsize=8, ha="right")
        ax_e.plot([x[k]], [f.E[k] / 1e6], "o", ms=4, color=line.get_color())
        if f.reserve > 0:
            ax_e.axhline(f.reserve / 1e6, color=line.get_color(), ls="--", lw=0.9)
    ax_e.axhline(0.0, color="k", lw=0.6)
    if ref.reserve > 0:
        ax_e.text(_clock(ref.t[0], off)[0], ref.reserve / 1e6, " reserve", va="bottom", fontsize=8)
    ax_e.set_ylabel("battery [MJ] (below 0: shortfall)")
    ax_e.set_ylim(bottom=min(0.0, ax_e.get_ylim()[0]))
    pct = ax_e.secondary_yaxis("right", functions=(lambda e: 100.0 * e / cap_mj, lambda q: q * cap_mj / 100.0))
    pct.set_ylabel(f"state of charge [%] of {cap_mj:.0f} MJ")
    ax_e.legend(loc="best", fontsize=8)
    ax_e.grid(alpha=0.3)
    ax_h.set_ylabel("altitude [km]")
    ax_h.grid(alpha=0.3)
    sign = "+" if off >= 0 else "-"
    ax_h.set_xlabel(f"local standard time (UTC{sign}{abs(off):g} h); nights shaded")
    span_h = (ref.t[-1] - ref.t[0]) / 3600.0
    ax_h.xaxis.set_major_locator(mdates.HourLocator(interval=max(1, int(round(span_h / 8.0)))))
    ax_h.xaxis.set_major_formatter(mdates.DateFormatter("%d %b %H:%M"))
    fig.suptitle(title or f"Energy forecast from {ref.summary()['t_start_utc']}")
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    return path

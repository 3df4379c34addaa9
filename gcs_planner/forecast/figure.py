"""The forecast figure an operator reads at a glance (matplotlib, Agg, PNG).

Three panels against the site's local standard time (bottom axis) and UTC (top axis):

* the battery in MJ, every variant's own line; below 0 (shaded, "energy missing") the
  forecast's ``E`` keeps falling as the energy the night still needed once the battery was
  empty; each variant's lowest point, full and empty times marked and labelled, sunsets and
  sunrises drawn across all panels, nights shaded, each variant's reserve dashed;
* the state of charge in % of EACH variant's own capacity (100 E / capacity), reserve dashed;
* the altitude in km.

Labels are placed so that their boxes do not overlap one another (measured with the
renderer, :func:`_place`).  Units: the forecasts are SI (UNIX s, J, m); the figure shows
MJ, %, km and clock times.
"""

from __future__ import annotations

import datetime as dt
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from .model import Forecast

__all__ = ["forecast_figure", "draw_forecast", "event_labels"]

#: Figure resolution, dots per inch (the labels are placed at this resolution).
DPI = 110
#: Extra room kept between two labels, px.
_GAP_PX = 3.0


def _clock(t: np.ndarray | float, offset_h: float) -> np.ndarray:
    """UNIX s to matplotlib date numbers (days) of the clock ``offset_h`` hours from UTC."""
    import matplotlib.dates as mdates

    tt = np.atleast_1d(np.asarray(t, dtype=float)) + offset_h * 3600.0
    return mdates.date2num([dt.datetime.fromtimestamp(x, dt.timezone.utc).replace(tzinfo=None) for x in tt])


def _unix(iso: str | None) -> float | None:
    """UNIX s of the summary's ISO 8601 UTC string (None stays None)."""
    if iso is None:
        return None
    return dt.datetime.strptime(iso, "%Y-%m-%dT%H:%M:%SZ").replace(tzinfo=dt.timezone.utc).timestamp()


def _hhmm(t: float, offset_h: float) -> str:
    """Clock time HH:MM of UNIX ``t`` (s) at ``offset_h`` hours from UTC."""
    return dt.datetime.fromtimestamp(round(t) + offset_h * 3600.0, dt.timezone.utc).strftime("%H:%M")


def _nights(f: Forecast, t0: float | None = None, t1: float | None = None) -> list[tuple[float, float]]:
    """(start, end) UNIX s of the nights of ``f``'s sun within [t0, t1] (s; default: its span)."""
    t0 = float(f.t[0]) if t0 is None else t0
    t1 = float(f.t[-1]) if t1 is None else t1
    events = sorted([(s, "set") for s in f.sunsets] + [(r, "rise") for r in f.sunrises])
    out = []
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


def _offset_name(off: float) -> str:
    sign = "+" if off >= 0 else "-"
    return f"UTC{sign}{abs(off):g} h"


# -- label placement ----------------------------------------------------------------------------


def _point_candidates() -> list[tuple[float, float]]:
    """Offsets (points) of a label from its marker, nearest first."""
    out = []
    for dy in (9, -9, 22, -22, 35, -35, 48, -48, 61, -61, 74, -74, 90, -90):
        for dx in (6, -6, 30, -30):
            out.append((dx, dy))
    return out


def _top_candidates() -> list[tuple[float, float]]:
    """Offsets (points) of a label hanging from the top of its axes, nearest first."""
    return [(dx, -3 - 12 * k) for k in range(10) for dx in (3, -3)]


def _overlap(a: Any, b: Any) -> float:
    """Overlap area (px^2) of two display bboxes."""
    w = min(a.x1, b.x1) - max(a.x0, b.x0)
    h = min(a.y1, b.y1) - max(a.y0, b.y0)
    return max(w, 0.0) * max(h, 0.0)


def _place(fig: Any, items: Sequence[tuple[Any, Any, list[tuple[float, float]]]]) -> None:
    """Give each (annotation, its axes, candidate offsets) the first offset whose box lies in
    its axes and overlaps no box placed before (with :data:`_GAP_PX` to spare); if none does,
    the offset with the least overlap.  The figure's layout must be final (drawn, frozen)."""
    renderer = fig.canvas.get_renderer()
    placed: list[Any] = []
    for ann, ax, cands in items:
        inside = ax.get_window_extent(renderer)
        best, best_cost = None, np.inf
        for dx, dy in cands:
            ann.xyann = (dx, dy)
            ann.set_horizontalalignment("left" if dx > 0 else "right")
            ann.set_verticalalignment("bottom" if dy > 0 else "top")
            bb = ann.get_window_extent(renderer).padded(_GAP_PX)
            out = (max(inside.x0 - bb.x0, 0) + max(bb.x1 - inside.x1, 0)) * bb.height + (
                max(inside.y0 - bb.y0, 0) + max(bb.y1 - inside.y1, 0)
            ) * bb.width
            cost = out + sum(_overlap(bb, p) for p in placed)
            if cost < best_cost:
                best, best_cost = (dx, dy), cost
            if cost == 0.0:
                break
        dx, dy = best  # type: ignore[misc]
        ann.xyann = (dx, dy)
        ann.set_horizontalalignment("left" if dx > 0 else "right")
        ann.set_verticalalignment("bottom" if dy > 0 else "top")
        placed.append(ann.get_window_extent(renderer).padded(_GAP_PX))


def event_labels(fig: Any) -> list[Any]:
    """The figure's event labels (lowest, full, empty, sunset, sunrise, energy missing):
    matplotlib annotations with gid ``event:KIND:VARIANT``."""
    return [t for ax in fig.axes for t in ax.texts if (t.get_gid() or "").startswith("event:")]


# -- the figure ---------------------------------------------------------------------------------


def draw_forecast(forecasts: Sequence[Forecast], title: str = "") -> Any:
    """The figure (a matplotlib Figure on an Agg canvas, layout final, labels placed) of one
    or several forecasts; the first is drawn as the reference (its nights, its clock).

    Lines carry gids ``E:LABEL`` (MJ), ``soc:LABEL`` (% of that variant's capacity) and
    ``h:LABEL`` (km); x data are matplotlib date numbers of the local clock."""
    import matplotlib.dates as mdates
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    ref = forecasts[0]
    off = ref.utc_offset_h
    fig = Figure(figsize=(11, 9.5), dpi=DPI, layout="constrained")
    FigureCanvasAgg(fig)
    ax_e, ax_s, ax_h = fig.subplots(3, 1, sharex=True, height_ratios=[2.2, 1.4, 1.0])
    x0 = _clock(min(float(f.t[0]) for f in forecasts), off)[0]  # every variant's whole span
    x1 = _clock(max(float(f.t[-1]) for f in forecasts), off)[0]
    for a, b in _nights(ref, min(float(f.t[0]) for f in forecasts), max(float(f.t[-1]) for f in forecasts)):
        for ax in (ax_e, ax_s, ax_h):
            ax.axvspan(_clock(a, off)[0], _clock(b, off)[0], color="0.88", zorder=0, lw=0)

    handles: list[Any] = []
    labels: list[tuple[Any, Any, list[tuple[float, float]]]] = []
    e_low = 0.0
    marks = []  # (kind, variant, x, y_MJ, colour, text)
    for i, f in enumerate(forecasts):
        s = f.summary()
        name = f.label or f.planner
        colour = f"C{i}"
        x = _clock(f.t, off)
        cap = f.capacity
        e_mj = f.E / 1e6
        lw = 2.2 if i == 0 else 1.5
        verdict = "survives" if s["survives"] else "DOES NOT SURVIVE"
        extra = f", empty {_hhmm(_unix(s['t_empty_utc']), off)}" if s["t_empty_utc"] else ""
        (line,) = ax_e.plot(
            x,
            e_mj,
            lw=lw,
            color=colour,
            gid=f"E:{name}",
            label=f"{name} ({cap / 1e6:.1f} MJ pack): {verdict}, margin {s['margin_MJ']:+.1f} MJ{extra}",
        )
        handles.append(line)
        ax_s.plot(x, 100.0 * f.E / cap, lw=lw, color=colour, gid=f"soc:{name}")
        ax_h.plot(x, f.h / 1e3, lw=lw, color=colour, gid=f"h:{name}")
        if f.reserve > 0:
            ax_e.axhline(f.reserve / 1e6, color=colour, ls="--", lw=0.9)
            ax_s.axhline(100.0 * f.reserve / cap, color=colour, ls="--", lw=0.9)
        e_low = min(e_low, float(np.min(e_mj)))

        k = int(np.argmin(f.E))
        if f.E[k] < 0.0:  # the summary's E_min_MJ is 0 (the battery is empty); the margin counts what is missing
            low = f"lowest: empty, {-f.E[k] / 1e6:.1f} MJ missing, {_hhmm(f.t[k], off)}"
        else:
            low = f"lowest {f.E[k] / 1e6:.1f} MJ, {_hhmm(f.t[k], off)}"
        marks.append(("lowest", name, x[k], e_mj[k], colour, low, "v"))
        t_full = _unix(s["t_full_utc"])
        if t_full is not None:
            marks.append(("full", name, _clock(t_full, off)[0], cap / 1e6, colour, f"full {_hhmm(t_full, off)}", "^"))
        t_empty = _unix(s["t_empty_utc"])
        if t_empty is not None:
            marks.append(("empty", name, _clock(t_empty, off)[0], 0.0, colour, f"empty {_hhmm(t_empty, off)}", "X"))

    # the shortfall: below 0 the battery is empty; the line is the energy still missing
    if e_low < 0.0:
        bottom = e_low * 1.08
        for ax, lo in ((ax_e, bottom), (ax_s, None)):
            ax.axhspan(lo if lo is not None else -1e9, 0.0, color="#f4c7c3", zorder=0.5, lw=0, alpha=0.6)
        handles.append(Patch(color="#f4c7c3", label="below 0: battery empty, the line is the energy missing"))
    for ax in (ax_e, ax_s):
        ax.axhline(0.0, color="k", lw=0.7)
    ax_s.axhline(100.0, color="0.4", lw=0.7, ls=":")
    top = max(f.capacity for f in forecasts) / 1e6
    ax_e.set_ylim(
        min(ax_e.get_ylim()[0], e_low * 1.08 if e_low < 0 else -2.0), top * 1.12
    )  # headroom: the sun's labels
    soc_min = min(min(100.0 * float(np.min(f.E)) / f.capacity for f in forecasts), 0.0)
    ax_s.set_ylim(soc_min * 1.08 - 3.0, 110.0)

    suns = sorted({round(t) for f in forecasts for t in f.sunsets if f.t[0] <= t <= f.t[-1]})
    rises = sorted({round(t) for f in forecasts for t in f.sunrises if f.t[0] <= t <= f.t[-1]})
    for kind, times in (("sunset", suns), ("sunrise", rises)):
        for n_sun, t in enumerate(times):
            xs = _clock(t, off)[0]
            for ax in (ax_e, ax_s, ax_h):
                ax.axvline(xs, color="0.35", lw=0.9, ls="-." if kind == "sunset" else ":", zorder=1)
            if n_sun >= 2:  # lines for all; clock times for the first two (they change by minutes a day)
                continue
            ann = ax_e.annotate(
                f"{kind} {_hhmm(t, off)}",
                (xs, 1.0),
                xycoords=("data", "axes fraction"),
                textcoords="offset points",
                annotation_clip=False,
                xytext=(3, -3),
                fontsize=8,
                color="0.2",
                gid=f"event:{kind}:",
                bbox=dict(boxstyle="round,pad=0.15", fc="white", ec="none", alpha=0.85),
            )
            labels.append((ann, ax_e, _top_candidates()))
    if suns or rises:
        handles.append(Line2D([], [], color="0.35", lw=0.9, ls="-.", label="sunset"))
        handles.append(Line2D([], [], color="0.35", lw=0.9, ls=":", label="sunrise"))
    handles.append(Patch(color="0.88", label="night"))
    for kind, marker in (("lowest", "v"), ("full", "^"), ("empty", "X")):
        if any(m[0] == kind for m in marks):
            handles.append(Line2D([], [], marker=marker, ms=7, color="0.6", mec="k", mew=0.6, ls="none", label=kind))
    if any(f.reserve > 0 for f in forecasts):
        handles.append(Line2D([], [], color="0.3", ls="--", lw=0.9, label="reserve (each variant's colour)"))

    if e_low < 0.0:
        ann = ax_e.annotate(
            "energy missing (battery empty)",
            (0.0, 0.0),
            xycoords=("axes fraction", "data"),
            textcoords="offset points",
            annotation_clip=False,
            xytext=(4, -4),
            fontsize=8,
            color="#a3281e",
            gid="event:missing:",
            bbox=dict(boxstyle="round,pad=0.15", fc="white", ec="none", alpha=0.85),
        )
        labels.insert(0, (ann, ax_e, [(4, -4 - 12 * k) for k in range(8)]))
    order = {"lowest": 0, "empty": 1, "full": 2}
    for kind, name, xm, ym, colour, text, marker in sorted(marks, key=lambda m: order[m[0]]):
        ax_e.plot(
            [xm],
            [ym],
            marker=marker,
            ms=7,
            color=colour,
            mec="k",
            mew=0.6,
            ls="none",
            zorder=5,
            gid=f"marker:{kind}:{name}",
            clip_on=False,
        )
        ann = ax_e.annotate(
            text,
            (xm, ym),
            textcoords="offset points",
            annotation_clip=False,
            xytext=(6, 9),
            fontsize=8,
            color=colour,
            gid=f"event:{kind}:{name}",
            arrowprops=dict(arrowstyle="-", lw=0.6, color=colour, shrinkA=0, shrinkB=3),
            bbox=dict(boxstyle="round,pad=0.15", fc="white", ec="none", alpha=0.85),
        )
        labels.append((ann, ax_e, _point_candidates()))
    for ann, _, _ in labels:
        ann.set_in_layout(False)

    ax_e.set_ylabel("battery [MJ]")
    ax_s.set_ylabel("state of charge\n[% of each variant's capacity]")
    ax_h.set_ylabel("altitude [km]")
    for ax in (ax_e, ax_s, ax_h):
        ax.grid(alpha=0.3)
        ax.set_xlim(x0, x1)
    span_h = (ref.t[-1] - ref.t[0]) / 3600.0
    step = next((k for k in (1, 2, 3, 4, 6, 12, 24) if span_h / k <= 12.0), 24)  # hours between ticks
    fmt = mdates.DateFormatter("%H:%M\n%d %b")
    ax_h.xaxis.set_major_locator(mdates.HourLocator(byhour=range(0, 24, step)) if step < 24 else mdates.DayLocator())
    ax_h.xaxis.set_major_formatter(fmt)
    ax_h.set_xlabel(f"local standard time ({_offset_name(off)})")
    shift = off / 24.0
    utc = ax_e.secondary_xaxis("top", functions=(lambda v: v - shift, lambda v: v + shift))
    utc.xaxis.set_major_locator(mdates.HourLocator(byhour=range(0, 24, step)) if step < 24 else mdates.DayLocator())
    utc.xaxis.set_major_formatter(mdates.DateFormatter("%H:%M\n%d %b"))
    utc.set_xlabel("UTC")
    utc.set_gid("utc")
    fig.legend(handles=handles, loc="outside lower center", ncols=2 if len(handles) > 4 else 1, fontsize=8)
    fig.suptitle(title or f"Energy forecast from {ref.summary()['t_start_utc']}")

    fig.canvas.draw()  # the final layout, then frozen: the labels are placed on it
    fig.set_layout_engine("none")
    _place(fig, labels)
    return fig


def forecast_figure(forecasts: Sequence[Forecast], path: Path, title: str = "") -> Path:
    """Write the figure of one or several forecasts (variants overlaid; the first is the
    reference, normally the nominal case) to ``path`` (PNG, :data:`DPI` dots per inch)."""
    fig = draw_forecast(forecasts, title)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=DPI)
    return path

"""Figures of a sweep (matplotlib, Agg, PNG into the sweep's directory), chosen by which
dimensions vary:

* ``date`` and ``latitude_deg``: the feasibility calendar (``calendar.png``), day of year (months
  marked) x latitude, one panel per combination of the other varying dimensions (e.g. the
  battery's specific energy), all on one colour scale: the colour is ``E_gain_MJ`` (battery at
  the end minus at the start of the day, MJ; >= 0: the day can be flown again, perpetual),
  the perpetual days outlined in black, the days that do not survive the night (``survives``
  false: below the reserve or empty) hatched ``///`` (the battery), the days whose station is
  lost to the wind (``station_held`` false: the wind at every allowed altitude is stronger than
  the aircraft can fly against) hatched ``\\\\`` in blue (the wind; both: crossed); on the right of
  each latitude row the number of days that survive and that are perpetual, and, in a sweep with
  a wind, the days the wind leaves the station held (:func:`calendar_counts`).
* ``station_radius_m``: the paper's Fig. 15 radius study, end-of-day energy against the
  station radius, one line per combination of the others.
* one dimension alone: ``E_end_MJ`` and ``margin_MJ`` against it.
"""

from __future__ import annotations

import datetime as dt
import math
import re
from pathlib import Path
from typing import Any, Sequence

__all__ = [
    "make_figures",
    "calendar_figure",
    "draw_calendar",
    "calendar_counts",
    "calendar_lines",
    "PERPETUAL_LABEL",
    "SURVIVES_LABEL",
    "FAILS_LABEL",
    "WIND_LABEL",
]

#: Dimensions (result columns) a figure can vary along.
_SWEPT = (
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
#: Most panels of one calendar figure (more make further files on the same colour scale).
MAX_PANELS = 6
#: Legend entries of the calendar.
PERPETUAL_LABEL = "perpetual (E_gain >= 0): inside the black outline"
SURVIVES_LABEL = "survives the night: not hatched"
FAILS_LABEL = "battery: does not survive the night: hatched ///"
WIND_LABEL = "wind: no altitude holds the station: blue \\\\\\"


def _plt() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _slug(d: dict[str, Any]) -> str:
    s = "-".join(f"{k.split('.')[-1]}{v}" for k, v in d.items())
    return re.sub(r"[^A-Za-z0-9_.=-]+", "_", s)


def _num(v: Any) -> float:
    return float(v) if v is not None else math.nan


def _split(
    rows: Sequence[dict[str, Any]], varying: Sequence[str], along: Sequence[str]
) -> list[tuple[dict[str, Any], list[dict]]]:
    """Rows grouped by the varying dimensions other than ``along``."""
    others = [k for k in varying if k not in along]
    groups: dict[tuple, list[dict]] = {}
    for r in rows:
        groups.setdefault(tuple(r.get(k) for k in others), []).append(r)
    return [(dict(zip(others, key)), g) for key, g in groups.items()]


def _doy(r: dict[str, Any]) -> int:
    return dt.date.fromisoformat(r["date"]).timetuple().tm_yday


def _ok(r: dict[str, Any]) -> bool:
    return r.get("status") == "ok"


def _perpetual(r: dict[str, Any]) -> bool:
    """A finished day whose battery ends at least where it started (``E_gain_MJ`` >= 0)."""
    return _ok(r) and r.get("E_gain_MJ") is not None and float(r["E_gain_MJ"]) >= 0.0


def _survives(r: dict[str, Any]) -> bool:
    return _ok(r) and bool(r.get("survives"))


def _wind_lost(r: dict[str, Any]) -> bool:
    """A finished day whose station the wind takes (``station_held`` false; a row without the
    column, calm, holds it)."""
    return _ok(r) and r.get("station_held") is False


def _windy(rows: Sequence[dict[str, Any]]) -> bool:
    """Rows of a sweep that flies a wind (any row's ``wind`` not calm)."""
    return any(str(r.get("wind") or "calm") != "calm" for r in rows)


def _panel_name(label: dict[str, Any]) -> str:
    return ", ".join(f"{k} {v}" for k, v in label.items())


def calendar_counts(rows: Sequence[dict[str, Any]]) -> list[dict[str, Any]]:
    """Per latitude (ascending) of one calendar panel: ``latitude_deg``, ``days`` (distinct
    dates), ``survives`` and ``perpetual`` (days, ``E_gain_MJ`` >= 0), ``wind_lost`` (days
    the wind takes the station: infeasible for the wind, whatever the battery) and ``failed``
    (rows that did not finish, e.g. no dawn)."""
    out = []
    for lat in sorted({float(r["latitude_deg"]) for r in rows}):
        g = [r for r in rows if float(r["latitude_deg"]) == lat]
        out.append(
            {
                "latitude_deg": lat,
                "days": len({r["date"] for r in g}),
                "survives": sum(map(_survives, g)),
                "perpetual": sum(map(_perpetual, g)),
                "wind_lost": sum(map(_wind_lost, g)),
                "failed": sum(not _ok(r) for r in g),
            }
        )
    return out


def calendar_lines(rows: Sequence[dict[str, Any]], varying: Sequence[str]) -> list[str]:
    """The calendar's counts as printed lines, per panel (the other varying dimensions) and
    latitude row; none unless date and latitude both vary."""
    if "date" not in varying or "latitude_deg" not in varying:
        return []
    lines = []
    windy = _windy(rows)
    for label, g in _split(rows, varying, ["date", "latitude_deg"]):
        counts = calendar_counts(g)
        lines.append(
            f"  calendar{' ' + _panel_name(label) if label else ''}: days that survive the night / are perpetual "
            f"(E_gain >= 0){' / lose the station to the wind' if windy else ''}, per latitude"
        )
        for c in counts:
            lines.append(
                f"    lat {c['latitude_deg']:+6.1f} deg: survives {c['survives']:3d} / {c['days']}, "
                f"perpetual {c['perpetual']:3d} / {c['days']}"
                + (f", wind {c['wind_lost']:3d} / {c['days']}" if windy else "")
                + (f", {c['failed']} failed" if c["failed"] else "")
            )
    return lines


def _edges(centres: Sequence[float], half: float) -> list[float]:
    """Cell edges around sorted ``centres`` (midpoints; ``half`` beyond a lone value)."""
    c = list(centres)
    if len(c) == 1:
        return [c[0] - half, c[0] + half]
    mids = [(a + b) / 2.0 for a, b in zip(c[:-1], c[1:])]
    return [c[0] - (mids[0] - c[0])] + mids + [c[-1] + (c[-1] - mids[-1])]


def _outline(mask: Any, xe: Sequence[float], ye: Sequence[float]) -> list[list[tuple[float, float]]]:
    """Segments of the boundary of the True cells of ``mask`` (lat x day) on the edges."""
    n, m = mask.shape
    segs = []
    for i in range(n):
        for j in range(m):
            if not mask[i, j]:
                continue
            if i == 0 or not mask[i - 1, j]:
                segs.append([(xe[j], ye[i]), (xe[j + 1], ye[i])])
            if i == n - 1 or not mask[i + 1, j]:
                segs.append([(xe[j], ye[i + 1]), (xe[j + 1], ye[i + 1])])
            if j == 0 or not mask[i, j - 1]:
                segs.append([(xe[j], ye[i]), (xe[j], ye[i + 1])])
            if j == m - 1 or not mask[i, j + 1]:
                segs.append([(xe[j + 1], ye[i]), (xe[j + 1], ye[i + 1])])
    return segs


def _month_ticks(ax: Any, year: int) -> None:
    """Major ticks at the first of each month (labelled Jan..Dec), day-of-year axis."""
    starts = [dt.date(year, mo, 1).timetuple().tm_yday for mo in range(1, 13)]
    ax.set_xticks(starts, [dt.date(year, mo, 1).strftime("%b") for mo in range(1, 13)], ha="left")


def calendar_norm(rows: Sequence[dict[str, Any]]) -> Any:
    """The colour scale of ``E_gain_MJ`` shared by every panel: from the lowest to the highest
    value of all ``rows`` (MJ), each side of 0 on its own half of the colour map (red: the day
    loses energy, green: perpetual), so the hue changes exactly at 0."""
    from matplotlib.colors import TwoSlopeNorm

    g = [float(r["E_gain_MJ"]) for r in rows if _ok(r) and r.get("E_gain_MJ") is not None]
    big = max((abs(v) for v in g), default=1.0) or 1.0
    eps = 0.02 * big  # one side empty: a sliver of it, so 0 stays the centre
    return TwoSlopeNorm(vcenter=0.0, vmin=min(min(g, default=-big), -eps), vmax=max(max(g, default=big), eps))


def calendar_cmap() -> Any:
    """Reds below 0 (darker: more energy lost over the day), greens from 0 up (perpetual):
    the hue changes at E_gain = 0, so a pale cell still reads on the right side."""
    import numpy as np
    from matplotlib import colormaps
    from matplotlib.colors import ListedColormap

    neg = colormaps["Reds"](np.linspace(0.85, 0.15, 128))
    pos = colormaps["Greens"](np.linspace(0.3, 0.9, 128))
    return ListedColormap(np.vstack([neg, pos]), name="e_gain")


def draw_calendar(
    panels: Sequence[tuple[dict[str, Any], Sequence[dict[str, Any]]]], title: str = "", norm: Any = None
) -> Any:
    """The feasibility calendar figure (matplotlib Figure): one panel per (label, rows) (one
    aircraft variant and planner each; dates x latitudes), all on ``norm`` (default
    :func:`calendar_norm` of all rows) and one colour bar; returns the figure."""
    import numpy as np
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.collections import LineCollection
    from matplotlib.figure import Figure
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch, Rectangle

    all_rows = [r for _, g in panels for r in g]
    norm = norm or calendar_norm(all_rows)
    n = len(panels)
    fig = Figure(figsize=(11, 1.2 + 3.3 * n), dpi=110, layout="constrained")
    FigureCanvasAgg(fig)
    axes = np.atleast_1d(fig.subplots(n, 1, sharex=True, sharey=True, squeeze=False)[:, 0])
    year = min(dt.date.fromisoformat(r["date"]) for r in all_rows).year
    mesh = None
    any_failed = any(not _ok(r) for r in all_rows)
    for ax, (label, rows) in zip(axes, panels):
        doys = sorted({_doy(r) for r in rows})
        lats = sorted({float(r["latitude_deg"]) for r in rows})
        gain = np.full((len(lats), len(doys)), np.nan)
        surv = np.zeros(gain.shape, dtype=bool)
        perp = np.zeros(gain.shape, dtype=bool)
        held = np.ones(gain.shape, dtype=bool)
        done = np.zeros(gain.shape, dtype=bool)
        di = {d: i for i, d in enumerate(doys)}
        li = {v: i for i, v in enumerate(lats)}
        for r in rows:
            i, j = li[float(r["latitude_deg"])], di[_doy(r)]
            done[i, j] = _ok(r)
            if _ok(r):
                gain[i, j] = _num(r.get("E_gain_MJ"))
                surv[i, j], perp[i, j], held[i, j] = _survives(r), _perpetual(r), not _wind_lost(r)
        xe = _edges(doys, 0.5)
        ye = _edges(lats, 2.5)
        mesh = ax.pcolormesh(xe, ye, np.ma.masked_invalid(gain), cmap=calendar_cmap(), norm=norm, shading="flat")
        mesh.set_gid("calendar-mesh")
        # hatch each run of days that do not survive (the battery), and of days the wind takes (the station)
        for bad, hatch, colour, gid in (
            (done & ~surv, "///", "0.2", "battery"),
            (done & ~held, "\\\\\\", "tab:blue", "wind"),
        ):
            for i in range(len(lats)):
                j = 0
                while j < len(doys):
                    if bad[i, j]:
                        k = j
                        while k + 1 < len(doys) and bad[i, k + 1]:
                            k += 1
                        patch = Rectangle(
                            (xe[j], ye[i]),
                            xe[k + 1] - xe[j],
                            ye[i + 1] - ye[i],
                            fill=False,
                            hatch=hatch,
                            edgecolor=colour,
                            lw=0.0,
                            zorder=2,
                        )
                        patch.set_gid(f"infeasible-{gid}")
                        ax.add_patch(patch)
                        j = k + 1
                    else:
                        j += 1
        segs = _outline(perp, xe, ye)
        if segs:
            ax.add_collection(LineCollection(segs, colors="k", linewidths=1.8, zorder=3, capstyle="projecting"))
        failed = [r for r in rows if not _ok(r)]
        if failed:
            ax.scatter(
                [_doy(r) for r in failed],
                [float(r["latitude_deg"]) for r in failed],
                marker="x",
                color="0.3",
                s=12,
                zorder=4,
            )
        ax.set_xlim(xe[0], xe[-1])
        ax.set_ylim(ye[0], ye[-1])
        ax.set_yticks(lats)
        ax.set_ylabel("latitude, deg")
        ax.set_title(_panel_name(label) or "", fontsize=10, loc="left")
        counts = {c["latitude_deg"]: c for c in calendar_counts(rows)}
        right = ax.twinx()
        right.set_ylim(ax.get_ylim())
        windy = _windy(all_rows)
        right.set_yticks(
            lats,
            [
                f"{counts[v]['survives']} | {counts[v]['perpetual']}"
                + (f" | {counts[v]['days'] - counts[v]['wind_lost']}" if windy else "")
                for v in lats
            ],
            fontsize=8,
        )
        right.set_ylabel(f"days survive | perpetual{' | station held' if windy else ''}\n(of {len(doys)})", fontsize=8)
        right.set_gid("counts")
        _month_ticks(ax, year)
        ax.tick_params(axis="x", labelbottom=True)
        top = ax.secondary_xaxis("top")
        top.tick_params(labelsize=7)
        if ax is axes[0]:
            top.set_xlabel("day of year", fontsize=8)
    axes[-1].set_xlabel(f"date ({year}; ticks: the first of each month)")
    fig.colorbar(
        mesh,
        ax=list(axes),
        label="E_gain: battery at the end minus the start of the day, MJ\n(>= 0: perpetual)",
        shrink=0.9,
    )
    handles = [
        Patch(facecolor="none", edgecolor="k", lw=1.8, label=PERPETUAL_LABEL),
        Patch(facecolor="white", edgecolor="0.5", lw=0.5, label=SURVIVES_LABEL),
        Patch(facecolor="white", edgecolor="0.2", lw=0.5, hatch="///", label=FAILS_LABEL),
    ]
    if _windy(all_rows):
        handles.append(Patch(facecolor="white", edgecolor="tab:blue", lw=0.5, hatch="\\\\\\", label=WIND_LABEL))
    if any_failed:
        handles.append(Line2D([], [], marker="x", color="0.3", ls="none", label="failed (no dawn)"))
    fig.legend(handles=handles, loc="outside lower center", ncols=min(len(handles), 3), fontsize=8)
    fig.suptitle(title or "Feasibility calendar")
    return fig


def calendar_figure(
    rows: Sequence[dict[str, Any]],
    path: Path,
    title: str = "",
    panels: Sequence[tuple[dict[str, Any], Sequence[dict[str, Any]]]] | None = None,
    norm: Any = None,
) -> Path:
    """Write the feasibility calendar (PNG) of ``rows`` (one panel) or of ``panels`` ((label,
    rows) each, on one colour scale) to ``path``."""
    fig = draw_calendar(panels if panels is not None else [({}, rows)], title, norm)
    fig.savefig(path, dpi=110)
    return path


def _radius_figure(rows: Sequence[dict[str, Any]], varying: Sequence[str], path: Path, title: str) -> Path:
    plt = _plt()
    fig, ax = plt.subplots(figsize=(7, 4.5), constrained_layout=True)
    for label, g in _split(rows, varying, ["station_radius_m"]):
        pts = sorted((float(r["station_radius_m"]), _num(r.get("E_end_MJ"))) for r in g if r.get("status") == "ok")
        if pts:
            x, y = zip(*pts)
            ax.plot([v / 1000.0 for v in x], y, "o-", label=", ".join(f"{k} {v}" for k, v in label.items()) or None)
    ax.set_xlabel("station radius, km")
    ax.set_ylabel("battery at the end, MJ")
    ax.set_title(title or "End-of-day energy against station radius (paper Fig. 15)")
    if ax.get_legend_handles_labels()[1]:
        ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _line_figure(rows: Sequence[dict[str, Any]], dim: str, path: Path, title: str) -> Path:
    plt = _plt()
    ok = [r for r in rows if r.get("status") == "ok"]
    fig, ax = plt.subplots(figsize=(8, 4.5), constrained_layout=True)
    if dim == "date":
        xs = [dt.date.fromisoformat(r["date"]) for r in ok]
    else:
        xs = [r.get(dim) for r in ok]
    categorical = any(isinstance(x, str) for x in xs)
    pos = list(range(len(xs))) if categorical else xs
    ax.plot(pos, [_num(r.get("E_end_MJ")) for r in ok], "o-", label="battery at the end, MJ")
    ax.plot(pos, [_num(r.get("margin_MJ")) for r in ok], "s--", label="margin, MJ")
    ax.axhline(0.0, color="k", lw=0.8)
    if categorical:
        ax.set_xticks(pos, [str(x) for x in xs])
    ax.set_xlabel(dim)
    ax.set_ylabel("MJ")
    ax.set_title(title or f"Sweep over {dim}")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def make_figures(
    rows: Sequence[dict[str, Any]], varying: Sequence[str], out_dir: Path, title: str = "", max_figures: int = 24
) -> list[Path]:
    """The figures that fit the varying dimensions (none when nothing varies)."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    paths: list[Path] = []
    varying = list(varying)
    if not rows or not varying:
        return paths
    if "date" in varying and "latitude_deg" in varying:
        groups = _split(rows, varying, ["date", "latitude_deg"])[: max_figures * MAX_PANELS]
        norm = calendar_norm([r for _, g in groups for r in g])  # one colour scale over every panel and file
        for k in range(0, len(groups), MAX_PANELS):
            name = "calendar.png" if k == 0 else f"calendar-{k // MAX_PANELS + 1}.png"
            paths.append(
                calendar_figure([], out_dir / name, title or "Feasibility calendar", groups[k : k + MAX_PANELS], norm)
            )
    if "station_radius_m" in varying:
        paths.append(_radius_figure(rows, varying, out_dir / "radius.png", title))
    if len(varying) == 1 and varying[0] not in ("station_radius_m",):
        paths.append(_line_figure(rows, varying[0], out_dir / f"line-{_slug({varying[0]: ''})}.png", title))
    return paths

"""Figures of a sweep (matplotlib, Agg, PNG into the sweep's directory), chosen by which
dimensions vary:

* ``date`` and ``latitude_deg``: the feasibility calendar, day of year x latitude, colour the
  margin (MJ above the reserve at the battery's lowest; negative a shortfall), the survival
  contour (margin 0) solid, the perpetual contour (end minus start of the day, ``E_gain_MJ``
  = 0: the day can be flown again) dashed.  One figure per combination of the other varying
  dimensions.
* ``station_radius_m``: the paper's Fig. 15 radius study, end-of-day energy against the
  station radius, one line per combination of the others.
* one dimension alone: ``E_end_MJ`` and ``margin_MJ`` against it.
"""

from __future__ import annotations

import datetime as dt
import itertools
import math
import re
from pathlib import Path
from typing import Any, Sequence

__all__ = ["make_figures", "calendar_figure"]

#: Dimensions (result columns) a figure can vary along.
_SWEPT = ("mode", "planner", "season", "date", "latitude_deg", "longitude_deg", "station_radius_m", "hours", "aircraft")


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


def _split(rows: Sequence[dict[str, Any]], varying: Sequence[str], along: Sequence[str]) -> list[tuple[dict[str, Any], list[dict]]]:
    """Rows grouped by the varying dimensions other than ``along``."""
    others = [k for k in varying if k not in along]
    groups: dict[tuple, list[dict]] = {}
    for r in rows:
        groups.setdefault(tuple(r.get(k) for k in others), []).append(r)
    return [(dict(zip(others, key)), g) for key, g in groups.items()]


def calendar_figure(rows: Sequence[dict[str, Any]], path: Path, title: str = "") -> Path:
    """The feasibility calendar of ``rows`` (one aircraft and planner; dates x latitudes)."""
    import numpy as np

    plt = _plt()
    doys = sorted({dt.date.fromisoformat(r["date"]).timetuple().tm_yday for r in rows})
    lats = sorted({float(r["latitude_deg"]) for r in rows})
    margin = np.full((len(lats), len(doys)), np.nan)
    gain = np.full_like(margin, np.nan)
    di = {d: i for i, d in enumerate(doys)}
    li = {l: i for i, l in enumerate(lats)}
    for r in rows:
        if r.get("status") != "ok":
            continue
        i, j = li[float(r["latitude_deg"])], di[dt.date.fromisoformat(r["date"]).timetuple().tm_yday]
        margin[i, j], gain[i, j] = _num(r.get("margin_MJ")), _num(r.get("E_gain_MJ"))
    fig, ax = plt.subplots(figsize=(10, 4.8), constrained_layout=True)
    lim = np.nanmax(np.abs(margin)) if np.isfinite(margin).any() else 1.0
    X, Y = np.meshgrid(doys, lats)
    mesh = ax.pcolormesh(X, Y, np.ma.masked_invalid(margin), cmap="RdYlGn", vmin=-lim, vmax=lim, shading="nearest")
    fig.colorbar(mesh, ax=ax, label="margin at the lowest battery, MJ (negative: shortfall)")
    handles = []
    if len(doys) > 1 and len(lats) > 1:
        from matplotlib.lines import Line2D

        if np.isfinite(margin).any() and np.nanmin(margin) < 0.0 < np.nanmax(margin):
            ax.contour(X, Y, margin, levels=[0.0], colors="k", linewidths=1.6)
        if np.isfinite(gain).any() and np.nanmin(gain) < 0.0 < np.nanmax(gain):
            ax.contour(X, Y, gain, levels=[0.0], colors="k", linewidths=1.2, linestyles="--")
        handles = [Line2D([], [], color="k", lw=1.6, label="survives (margin 0)"),
                   Line2D([], [], color="k", lw=1.2, ls="--", label="perpetual (end = start of day)")]
        ax.legend(handles=handles, loc="upper right", fontsize=8)
    failed = [r for r in rows if r.get("status") != "ok"]
    if failed:
        ax.scatter([dt.date.fromisoformat(r["date"]).timetuple().tm_yday for r in failed],
                   [float(r["latitude_deg"]) for r in failed], marker="x", color="0.3", s=12, label="failed (no dawn)")
    ax.set_xlabel("day of year")
    ax.set_ylabel("latitude, deg")
    ax.set_title(title or "Feasibility calendar")
    fig.savefig(path, dpi=110)
    plt.close(fig)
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


def make_figures(rows: Sequence[dict[str, Any]], varying: Sequence[str], out_dir: Path, title: str = "",
                 max_figures: int = 24) -> list[Path]:
    """The figures that fit the varying dimensions (none when nothing varies)."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    paths: list[Path] = []
    varying = list(varying)
    if not rows or not varying:
        return paths
    if "date" in varying and "latitude_deg" in varying:
        for label, g in itertools.islice(_split(rows, varying, ["date", "latitude_deg"]), max_figures):
            name = "calendar" + (f"-{_slug(label)}" if label else "") + ".png"
            t = title or "Feasibility calendar"
            if label:
                t += " (" + ", ".join(f"{k} {v}" for k, v in label.items()) + ")"
            paths.append(calendar_figure(g, out_dir / name, t))
    if "station_radius_m" in varying:
        paths.append(_radius_figure(rows, varying, out_dir / "radius.png", title))
    if len(varying) == 1 and varying[0] not in ("station_radius_m",):
        paths.append(_line_figure(rows, varying[0], out_dir / f"line-{_slug({varying[0]: ''})}.png", title))
    return paths

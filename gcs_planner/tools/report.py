"""Figures and tables of recorded flights, like the paper's (Martin et al. 2018).

:func:`make_report` reads one or more recordings (complete or truncated) and writes PNG figures
with matplotlib (Agg canvas, no display needed) and a markdown summary:

* ``energy.png``: battery and total energy over the flight for all recordings on one axis
  (Figs. 16-17), in MJ with a kWh axis.
* ``power_<label>.png``: solar power in, power required out and battery power with the altitude
  (Fig. 14), with vertical lines at 1) battery full, 2) sunset, 3) minimum height reached.
* ``path_<label>.png``: the path from above and in 3D with the direction toward the sun
  (Figs. 9-10).
* ``orbit_<label>.png``: one orbit in detail (default 2 h after the start, 8 min): the path
  from above coloured by solar power with a golden pointer toward the sun, and panels of
  airspeed, angle of attack, bank, thrust and altitude (Fig. 11).
* ``summary.md``: the Table-12 numbers (maximum total energy, final battery and final total
  energy in MJ and kWh, improvement over an orbit recording of the same season) and the solver
  statistics of every recording.

Total energy is E + m g (h - h_min) (the paper's battery plus potential energy). Legends name
the planner and season (``/config`` keys ``planner`` and ``season``, else the file name).
"""

from __future__ import annotations

import argparse
import math
import pathlib
import re
from collections.abc import Callable, Sequence
from typing import Any, Final

import numpy as np

from gcs_planner.log.flight import Flight, load_flight, sun_vectors, sunsets

__all__ = ["ReportError", "ORBIT_WINDOW_S", "add_cli", "make_report", "summary_rows"]

#: Length of the detailed orbit window [s] (the paper's orbit lasts about 8 min).
ORBIT_WINDOW_S: Final = 480.0
#: Default start of the detailed orbit after the start of a recording [h] (the paper: 2 h
#: after dawn).
DEFAULT_ORBIT_H: Final = 2.0
_MJ_PER_KWH: Final = 3.6
_DPI: Final = 110


class ReportError(Exception):
    """A report could not be made; the message names the file and the reason."""


# ---------------------------------------------------------------------------------------- helpers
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
    ax.secondary_yaxis("right", functions=(lambda mj: mj / _MJ_PER_KWH,
                                           lambda kwh: kwh * _MJ_PER_KWH)).set_ylabel(
        "energy [kWh]")


def _time_label(flight: Flight) -> str:
    return "time since the start of the recording [h]"


def _first(mask: np.ndarray) -> int | None:
    idx = np.flatnonzero(mask)
    return int(idx[0]) if idx.size else None


def _station(ax: Any, flight: Flight) -> None:
    a = np.linspace(0.0, 2.0 * math.pi, 200)
    v = flight.vehicle
    for r, style, name in ((v.station_radius, "-", "station radius"),
                           (v.station_radius_hard, ":", "hard radius")):
        ax.plot(r * np.sin(a) / 1e3, r * np.cos(a) / 1e3, style, color="0.45", lw=1.0,
                label=f"{name} {r / 1e3:g} km")


def _orbit_window(flight: Flight, orbit_h: float) -> tuple[int, int, str]:
    """Index range [i0, i1) of the detailed orbit and a note if it had to be moved."""
    t = flight.t
    start = t[0] + orbit_h * 3600.0
    note = ""
    if start + ORBIT_WINDOW_S > t[-1]:
        start = max(t[0], t[-1] - ORBIT_WINDOW_S)
        note = (f" (moved: the recording ends {(t[-1] - t[0]) / 3600.0:.2f} h after its start)")
    i0 = int(np.searchsorted(t, start))
    i1 = int(np.searchsorted(t, start + ORBIT_WINDOW_S, side="right"))
    return i0, max(i1, min(i0 + 2, t.size)), note


# ---------------------------------------------------------------------------------------- figures
def _fig_energy(flights: Sequence[Flight], out: pathlib.Path, written: list[pathlib.Path]) -> None:
    fig = _figure(9.0, 5.0)
    ax = fig.add_subplot()
    colors = [f"C{i % 10}" for i in range(len(flights))]
    for f, c in zip(flights, colors):
        ax.plot(f.hours, f.states["E"] / 1e6, "-", color=c, lw=1.6, label=f"{f.label}: battery")
        ax.plot(f.hours, f.total_energy / 1e6, "--", color=c, lw=1.6,
                label=f"{f.label}: total (battery + potential)")
    top = max(float(np.nanmax(f.total_energy)) for f in flights)
    caps = {round(f.vehicle.capacity / 1e6, 3) for f in flights if top > 0.6 * f.vehicle.capacity}
    for cap in sorted(caps):
        ax.axhline(cap, color="0.5", lw=0.8, ls=":")
        ax.annotate("battery capacity", (0.0, cap), xycoords=("axes fraction", "data"),
                    xytext=(4, 3), textcoords="offset points", fontsize=8, color="0.4")
    ax.set_xlabel(_time_label(flights[0]))
    ax.set_ylabel("energy [MJ]")
    _kwh_axis(ax)
    ax.set_title("Battery and total energy (cf. Figs. 16-17)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="best")
    _save(fig, out / "energy.png", written)


def _fig_power(f: Flight, slug: str, out: pathlib.Path, written: list[pathlib.Path]) -> None:
    s = f.states
    fig = _figure(9.0, 5.0)
    ax = fig.add_subplot()
    hrs = f.hours
    ax.plot(hrs, s["p_solar"] / 1e3, color="C1", lw=1.2, label="solar power in")
    ax.plot(hrs, s["p_required"] / 1e3, color="C3", lw=1.2,
            label="power required out (propulsion + payload)")
    ax.plot(hrs, s["p_battery"] / 1e3, color="C0", lw=0.8, alpha=0.7,
            label="battery power (+ charging)")
    ax.set_xlabel(_time_label(f))
    ax.set_ylabel("power [kW]")
    ax.grid(alpha=0.3)
    ax2 = ax.twinx()
    ax2.plot(hrs, s["h"] / 1e3, color="C2", lw=1.6, label="altitude")
    ax2.set_ylabel("altitude [km]", color="C2")
    # 1) battery full, 2) sunset, 3) minimum height reached after sunset
    marks: list[tuple[float, str]] = []
    i_full = _first(s["E"] >= 0.999 * f.vehicle.capacity)
    if i_full is not None:
        marks.append((float(hrs[i_full]), "1) battery full"))
    for t_set in sunsets(f):
        h_set = (t_set - f.t[0]) / 3600.0
        marks.append((h_set, "2) sunset"))
        after = (f.t >= t_set) & (s["h"] <= f.vehicle.h_min + 5.0)
        i_min = _first(after)
        if i_min is not None:
            marks.append((float(hrs[i_min]), "3) minimum height"))
        break
    for x, text in marks:
        ax.axvline(x, color="k", lw=0.8, ls="--")
        ax.annotate(text, (x, 1.0), xycoords=("data", "axes fraction"), rotation=90,
                    xytext=(3, -4), textcoords="offset points", va="top", fontsize=8)
    lines = ax.get_legend_handles_labels()
    lines2 = ax2.get_legend_handles_labels()
    fig.legend(lines[0] + lines2[0], lines[1] + lines2[1], fontsize=8, loc="outside lower center",
               ncols=4)
    ax.set_title(f"Power in and out, and altitude: {f.label} (cf. Fig. 14)")
    _save(fig, out / f"power_{slug}.png", written)


def _sun_pointer(ax: Any, sun: np.ndarray | None, length_km: float, *, at: tuple[float, float] = (0.0, 0.0)) -> None:
    """A golden arrow toward the sun's azimuth on a top view (east, north in km)."""
    if sun is None:
        return
    e, n, u = sun
    horiz = math.hypot(e, n)
    if horiz < 1e-9:
        return
    elev = math.degrees(math.atan2(u, horiz))
    ax.annotate("", xy=(at[0] + length_km * e / horiz, at[1] + length_km * n / horiz), xytext=at,
                arrowprops={"arrowstyle": "-|>", "color": "goldenrod", "lw": 2.5})
    ax.plot([], [], color="goldenrod", lw=2.5, label=f"toward the sun (elevation {elev:.0f} deg)")


def _fig_path(f: Flight, slug: str, orbit_h: float, out: pathlib.Path,
              written: list[pathlib.Path]) -> None:
    from mpl_toolkits.mplot3d import Axes3D  # noqa: F401  (registers the 3d projection)

    s = f.states
    east, north, h = s["y"] / 1e3, s["x"] / 1e3, s["h"] / 1e3
    i0, i1, _ = _orbit_window(f, orbit_h)
    t_sun = f.t[min(i0, f.n_states - 1)]
    sun_arr = sun_vectors(f, np.array([t_sun]))
    sun = sun_arr[0] if sun_arr is not None else None
    r_km = f.vehicle.station_radius_hard / 1e3
    fig = _figure(13.0, 6.0)
    ax = fig.add_subplot(1, 2, 1)
    _station(ax, f)
    sc = ax.scatter(east, north, c=f.hours, s=1.0, cmap="viridis", rasterized=True)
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
    fig.colorbar(sc, ax=ax, label=_time_label(f), shrink=0.8)

    ax3 = fig.add_subplot(1, 2, 2, projection="3d")
    keep = np.unique(np.linspace(0, f.n_states - 1, min(f.n_states, 20000)).astype(int))
    ax3.scatter(east[keep], north[keep], h[keep], c=f.hours[keep], s=0.6, cmap="viridis",
                rasterized=True)
    a = np.linspace(0, 2 * math.pi, 100)
    r = f.vehicle.station_radius / 1e3
    for z in (f.vehicle.h_min / 1e3,):
        ax3.plot(r * np.sin(a), r * np.cos(a), np.full_like(a, z), color="0.5", lw=0.8)
    if sun is not None:
        # a golden pointer from above the centre of the path toward the sun, ending in a star
        z_top = float(np.nanmax(h))
        span = max(z_top - float(np.nanmin(h)), 0.5)
        tip = (sun[0] * r, sun[1] * r, z_top + 0.5 * span * max(sun[2], 0.0) + 0.1 * span)
        ax3.plot([0.0, tip[0]], [0.0, tip[1]], [z_top + 0.1 * span, tip[2]], color="goldenrod",
                 lw=2.5, zorder=10)
        ax3.scatter([tip[0]], [tip[1]], [tip[2]], marker="*", s=160, color="goldenrod",
                    zorder=11)
    ax3.set_xlabel("east [km]")
    ax3.set_ylabel("north [km]")
    ax3.set_zlabel("altitude [km]")
    ax3.set_title("in 3D (golden: toward the sun)")
    when = (t_sun - f.t[0]) / 3600.0
    fig.suptitle(f"Flight path: {f.label} (cf. Figs. 9-10; sun at {when:.2f} h)")
    _save(fig, out / f"path_{slug}.png", written)


def _fig_orbit(f: Flight, slug: str, orbit_h: float, out: pathlib.Path,
               written: list[pathlib.Path]) -> None:
    s = f.states
    i0, i1, note = _orbit_window(f, orbit_h)
    sl = slice(i0, i1)
    minutes = (f.t[sl] - f.t[i0]) / 60.0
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
        ax.annotate("", xy=(east[min(5, east.size - 1)], north[min(5, east.size - 1)]),
                    xytext=(east[0], north[0]),
                    arrowprops={"arrowstyle": "->", "color": "k"})
    r_km = f.vehicle.station_radius_hard / 1e3
    _sun_pointer(ax, sun_arr[0] if sun_arr is not None else None, 0.6 * r_km,
                 at=(float(np.nanmean(east)), float(np.nanmean(north))))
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
        a.plot(minutes, values, lw=1.3)
        a.set_ylabel(name, fontsize=8)
        a.grid(alpha=0.3)
        a.tick_params(labelsize=8)
        if k < len(panels) - 1:
            a.tick_params(labelbottom=False)
    a.set_xlabel("time in the window [min]")
    start_h = (f.t[i0] - f.t[0]) / 3600.0
    fig.suptitle(f"One orbit in detail: {f.label}, {start_h:.2f} h after the start, "
                 f"{(f.t[i1 - 1] - f.t[i0]) / 60.0:.1f} min{note} (cf. Fig. 11)")
    _save(fig, out / f"orbit_{slug}.png", written)


# ---------------------------------------------------------------------------------------- summary
def summary_rows(flights: Sequence[Flight]) -> list[dict[str, Any]]:
    """The Table-12 numbers and solver statistics of each flight (energies in MJ and kWh,
    times in s wall; the battery capacity and the final state of charge from the recorded
    aircraft). ``improvement_kWh`` is the final total energy minus that of the first
    ``orbit`` flight of the same season (None if there is none, or for the orbit itself)."""
    rows = []
    for f in flights:
        te = f.total_energy
        solve_s = np.array([r.solve_s for _, r in f.solves], dtype=float)
        iters = np.array([r.iterations for _, r in f.solves], dtype=float)
        rows.append({
            "label": f.label,
            "file": f.path.name,
            "planner": f.planner or "?",
            "season": f.season or "?",
            "hours": float((f.t[-1] - f.t[0]) / 3600.0),
            "TE_max_MJ": float(np.nanmax(te) / 1e6),
            "E_end_MJ": float(f.states["E"][-1] / 1e6),
            "capacity_MJ": float(f.vehicle.capacity / 1e6),
            "soc_end": float(f.soc[-1]),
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
        })
    for row in rows:
        if row["planner"] == "orbit":
            continue
        ref = next((r for r in rows if r["planner"] == "orbit" and r["season"] == row["season"]),
                   None)
        if ref is not None:
            row["improvement_kWh"] = (row["TE_end_MJ"] - ref["TE_end_MJ"]) / _MJ_PER_KWH
    return rows


def _n(v: float | None, fmt: str = ".2f") -> str:
    return "—" if v is None or not math.isfinite(v) else format(v, fmt)


def _write_summary(flights: Sequence[Flight], figures: Sequence[pathlib.Path],
                   out: pathlib.Path, orbit_h: float) -> pathlib.Path:
    rows = summary_rows(flights)
    k = _MJ_PER_KWH
    lines = [
        "# Flight report",
        "",
        "Total energy = battery + m g (h - h_min). Improvement: final total energy minus that of "
        "the orbit recording of the same season (as in the paper's Table 12).",
        "",
        "## Energy (cf. Table 12)",
        "",
        "| recording | planner | season | duration [h] | max total energy [MJ] | [kWh] "
        "| final battery [MJ] | [kWh] | final total energy [MJ] | [kWh] | improvement [kWh] "
        "| max distance [m] | battery capacity [MJ] | final SOC [%] |",
        "|---|---|---|--:|--:|--:|--:|--:|--:|--:|--:|--:|--:|--:|",
    ]
    for r in rows:
        note = " (truncated)" if r["truncated"] else ""
        lines.append(
            f"| `{r['file']}`{note} | {r['planner']} | {r['season']} | {r['hours']:.2f} "
            f"| {r['TE_max_MJ']:.2f} | {r['TE_max_MJ'] / k:.2f} "
            f"| {r['E_end_MJ']:.2f} | {r['E_end_MJ'] / k:.2f} "
            f"| {r['TE_end_MJ']:.2f} | {r['TE_end_MJ'] / k:.2f} "
            f"| {_n(r['improvement_kWh'])} | {r['max_radius_m']:.0f} "
            f"| {r['capacity_MJ']:.2f} | {100.0 * r['soc_end']:.1f} |"
        )
    lines += [
        "",
        "## Solver",
        "",
        "| recording | solves | failed | solve time mean [s] | p95 [s] | max [s] "
        "| iterations mean | max |",
        "|---|--:|--:|--:|--:|--:|--:|--:|",
    ]
    for r in rows:
        lines.append(
            f"| `{r['file']}` | {r['n_solves']} | {r['n_failed']} | {_n(r['solve_s_mean'], '.3f')} "
            f"| {_n(r['solve_s_p95'], '.3f')} | {_n(r['solve_s_max'], '.3f')} "
            f"| {_n(r['iterations_mean'], '.1f')} | {_n(r['iterations_max'], 'd') if r['iterations_max'] is not None else '—'} |"
        )
    lines += ["", "## Figures", ""]
    lines += [f"![{p.stem}]({p.name})" for p in figures]
    lines += ["", f"Detailed orbit: {orbit_h:g} h after the start of each recording, "
              f"{ORBIT_WINDOW_S / 60:.0f} min.", ""]
    for f in flights:
        if f.truncated:
            lines.append(f"* `{f.path.name}` is truncated ({f.stop_reason}); shown up to where "
                         "it ends.")
        if f.skipped:
            lines.append(f"* `{f.path.name}`: {f.skipped} payloads could not be decoded.")
        lines.append(f"* `{f.path.name}`: vehicle data from {f.vehicle.source} (battery "
                     f"{f.vehicle.capacity / 1e6:.2f} MJ, mass {f.vehicle.mass:.1f} kg, h_min "
                     f"{f.vehicle.h_min:.0f} m).")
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
            2 h. Moved to the last 8 minutes when a recording is shorter.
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
    _fig_energy(flights, out, written)
    used: set[str] = set()
    for f in flights:
        slug = _slug(f.label)
        base, k = slug, 2
        while slug in used:
            slug, k = f"{base}_{k}", k + 1
        used.add(slug)
        _fig_power(f, slug, out, written)
        _fig_path(f, slug, float(orbit_h), out, written)
        _fig_orbit(f, slug, float(orbit_h), out, written)
    written.append(_write_summary(flights, written, out, float(orbit_h)))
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
    sp = add("report", _cmd_report,
             "PNG figures like the paper's and a Table-12 summary of one or more recordings")
    sp.add_argument("logs", type=pathlib.Path, nargs="+", metavar="LOG.mcap",
                    help="recordings (several seasons and planners on one energy plot)")
    sp.add_argument("--out", type=pathlib.Path, required=True, metavar="DIR",
                    help="output directory")
    sp.add_argument("--orbit-at", type=float, default=None, metavar="HOURS",
                    help=f"start of the detailed orbit after the start [h] (default "
                         f"{DEFAULT_ORBIT_H:g})")

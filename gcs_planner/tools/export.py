"""Recordings as tables and telemetry logs: tlog and CSV export.

* :func:`export_tlog`: the raw MAVLink frames as a standard telemetry log (``.tlog``): each record
  is an 8-byte big-endian timestamp in microseconds since the UNIX epoch (the recorded vehicle
  time) followed by the frame bytes, as MAVProxy writes them. ``pymavlink.mavutil`` and
  MAVExplorer read it.
* :func:`export_csv`: one CSV per JSON topic (``states.csv``, ``plans.csv`` with one row per plan,
  ``solves.csv``, ``events.csv``, ``location.csv``, and flattened other topics such as
  ``config.csv``); the header line names every column with its unit, e.g. ``h [m]``.

The recording is read through :mod:`gcs_planner.log.flight`.  Times are vehicle time (UNIX
seconds of the simulated UTC clock) unless a column says ``wall``.
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import json
import math
import pathlib
import struct
from collections.abc import Callable, Iterable, Mapping, Sequence
from typing import Any, Final

import numpy as np

from gcs_planner.errors import InputError
from gcs_planner.log import topics as tp
from gcs_planner.log.flight import (
    FRAME_TOPICS,
    STATE_FIELDS,
    STATE_UNITS,
    Flight,
    Progress,
    iter_frames,
    load_flight,
    open_checked,
)
from gcs_planner.log.foxglove import LOG_TOPIC, MAP_HORIZON_TOPIC, MAP_STATION_TOPIC, SCENE_TOPIC
from gcs_planner.log.reader import RecordingError
from gcs_planner.log.writer import DOWNLINK_TOPIC, LOCATION_TOPIC, UPLINK_TOPIC
from sitl_aircraft.layout import CONTROL, STATE

_TLOG_STAMP: Final = struct.Struct(">Q")
#: The recorder's Foxglove views, derived from the events, states, plans and configuration: no
#: tables of their own (``events.csv`` has the log lines, ``states.csv`` the flown path).
FOXGLOVE_VIEWS: Final = (LOG_TOPIC, SCENE_TOPIC, MAP_STATION_TOPIC, MAP_HORIZON_TOPIC)
_SOLVE_UNITS: Final[Mapping[str, str]] = {
    f.name: ("s wall" if f.name in ("solve_s", "total_s") else tp.field_unit(tp.SolveRecord, f.name))
    for f in dataclasses.fields(tp.SolveRecord)
}

__all__ = ["ExportError", "add_cli", "export_csv", "export_tlog"]


class ExportError(InputError):
    """An export could not be made: the message names the file and the reason."""


# ---------------------------------------------------------------------------------------- tlog
def export_tlog(
    path: pathlib.Path | str,
    out: pathlib.Path | str,
    *,
    directions: Iterable[str] = ("downlink", "uplink"),
    progress: bool = False,
) -> int:
    """Write the recorded raw MAVLink frames as a ``.tlog`` (MAVProxy's telemetry log format).

    Each record is the frame's vehicle time as an unsigned 64-bit big-endian integer of
    microseconds since the UNIX epoch, followed by the frame bytes. Frames are written in
    recording (arrival) order, both directions by default, as MAVProxy logs them.

    Args:
        path: the ``.mcap`` recording (a truncated one is exported up to where it ends).
        out: the ``.tlog`` to write (replaced if it exists; written to ``out.partial`` first).
        directions: which frame channels to include.
        progress: show a progress line on stderr.

    Returns:
        The number of frames written.

    Raises:
        ExportError: bad input, no frames in the recording, or the output cannot be written.
    """
    reader = open_checked(path, ExportError)
    directions = tuple(directions)
    total = sum(reader.topics().get(FRAME_TOPICS.get(d, ""), 0) for d in directions)
    out_path = pathlib.Path(out)
    tmp = out_path.with_name(out_path.name + ".partial")
    bar = Progress(f"tlog {out_path.name}", total, enabled=progress)
    n = 0
    try:
        out_path.parent.mkdir(parents=True, exist_ok=True)
        with open(tmp, "wb") as f:
            for msg, frame in iter_frames(reader, directions, ExportError):
                f.write(_TLOG_STAMP.pack(msg.log_time_ns // 1000))
                f.write(frame)
                n += 1
                if n % 8192 == 0:
                    bar.update(n)
        if n == 0:
            tmp.unlink(missing_ok=True)
            raise ExportError(
                f"recording {reader.path} has no MAVLink frames on "
                f"{', '.join(FRAME_TOPICS[d] for d in directions)}; no tlog written"
            )
        tmp.replace(out_path)
    except OSError as exc:
        tmp.unlink(missing_ok=True)
        raise ExportError(f"cannot write {out_path}: {exc}") from exc
    bar.done(f"{n} frames")
    return n


# ---------------------------------------------------------------------------------------- csv
def _fmt(v: Any) -> Any:
    """A CSV cell: floats with full precision (NaN as empty), dicts/lists as JSON."""
    if v is None:
        return ""
    if isinstance(v, (float, np.floating)):
        return "" if not math.isfinite(float(v)) else repr(float(v))
    if isinstance(v, (dict, list)):
        return json.dumps(v, separators=(",", ":"))
    if isinstance(v, np.generic):
        return v.item()
    return v


def _header(name: str, unit: str) -> str:
    return f"{name} [{unit}]" if unit else name


def _write_csv(path: pathlib.Path, header: Sequence[str], rows: Iterable[Sequence[Any]]) -> None:
    with open(path, "w", newline="", encoding="utf-8") as f:
        w = csv.writer(f)
        w.writerow(header)
        for row in rows:
            w.writerow([_fmt(v) for v in row])


def _flatten(obj: Any, prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    if isinstance(obj, Mapping):
        for k, v in obj.items():
            key = f"{prefix}.{k}" if prefix else str(k)
            if isinstance(v, Mapping):
                out.update(_flatten(v, key))
            else:
                out[key] = v
    return out


def _plan_row(t_log: float, plan: tp.PlanRecord) -> list[Any]:
    ns, nc = len(STATE), len(CONTROL)
    st = np.asarray(plan.states, dtype=float) if plan.states else np.zeros((0, ns))
    ct = np.asarray(plan.controls, dtype=float) if plan.controls else np.zeros((0, nc))
    if st.ndim != 2 or st.shape[1] < ns:
        st = np.full((0, ns), np.nan)
    if ct.ndim != 2 or ct.shape[1] < nc:
        ct = np.full((0, nc), np.nan)
    first = st[0] if len(st) else np.full(ns, np.nan)
    last = st[-1] if len(st) else np.full(ns, np.nan)
    r = np.hypot(st[:, STATE.x], st[:, STATE.y]) if len(st) else np.array([np.nan])
    xyh = STATE.span("x", "h")

    def stat(a: np.ndarray, fn: Callable[[np.ndarray], Any]) -> float:
        return float(fn(a)) if a.size else math.nan

    return [
        t_log,
        plan.plan_id,
        plan.planner,
        plan.t0,
        plan.dt,
        plan.next_due,
        len(st),
        len(ct),
        (len(ct) * plan.dt) if len(ct) else math.nan,
        plan.predicted_E_end,
        plan.wall_solve_s,
        *first[xyh],
        first[STATE.E],
        *last[xyh],
        last[STATE.E],
        stat(r, np.max),
        stat(st[:, STATE.h], np.min),
        stat(st[:, STATE.h], np.max),
        stat(ct[:, CONTROL.T], np.mean),
        stat(np.degrees(ct[:, CONTROL.alpha]), np.mean),
        stat(np.degrees(np.abs(ct[:, CONTROL.bank])), np.max),
    ]


_PLAN_HEADER: Final = [
    ("log_time", "s"),
    ("plan_id", "-"),
    ("planner", ""),
    ("t0", "s"),
    ("dt", "s"),
    ("next_due", "s"),
    ("n_states", "-"),
    ("n_controls", "-"),
    ("horizon", "s"),
    ("predicted_E_end", "J"),
    ("wall_solve", "s wall"),
    ("x_start", "m"),
    ("y_start", "m"),
    ("h_start", "m"),
    ("E_start", "J"),
    ("x_end", "m"),
    ("y_end", "m"),
    ("h_end", "m"),
    ("E_end", "J"),
    ("radius_max", "m"),
    ("h_min", "m"),
    ("h_max", "m"),
    ("thrust_mean", "N"),
    ("alpha_mean", "deg"),
    ("bank_abs_max", "deg"),
]


def export_csv(path: pathlib.Path | str, out_dir: pathlib.Path | str, *, progress: bool = False) -> list[pathlib.Path]:
    """Write one CSV per JSON topic of a recording into ``out_dir``.

    Files: ``states.csv`` (every VehicleState field plus ``total_energy [J]`` and the state of
    charge ``soc [-]`` against the recorded battery capacity), ``plans.csv`` (one
    row per plan: times, horizon length, first/last predicted state, extremes and mean controls),
    ``solves.csv``, ``events.csv`` (``data`` as JSON), ``location.csv`` (if recorded), and for any
    other JSON topic (``/config``, ``/params``, ``/summary``, ...) a CSV of its flattened keys
    (``battery.mass``), one row per message; the Foxglove views (``/log``, ``/scene``, ``/map/*``)
    are derived from those and get none. The header names each column with its unit in
    brackets; times are vehicle time [s since the UNIX epoch].

    Returns:
        The files written.

    Raises:
        ExportError: bad input, no states in the recording, or ``out_dir`` cannot be written.
    """
    flight = load_flight(path, error=ExportError, progress=progress)
    out = pathlib.Path(out_dir)
    written: list[pathlib.Path] = []
    try:
        out.mkdir(parents=True, exist_ok=True)
        s = flight.states
        names = list(STATE_FIELDS)
        header = [_header(n, STATE_UNITS.get(n, "")) for n in names] + ["total_energy [J]", "soc [-]"]
        te = flight.total_energy
        soc = flight.soc
        cols = [s[n] for n in names]
        rows = ([c[i] for c in cols] + [te[i], soc[i]] for i in range(flight.n_states))
        _write_csv(out / "states.csv", header, rows)
        written.append(out / "states.csv")

        _write_csv(
            out / "plans.csv",
            [_header(n, u) for n, u in _PLAN_HEADER],
            (_plan_row(t, p) for t, p in flight.plans),
        )
        written.append(out / "plans.csv")

        solve_fields = [f.name for f in dataclasses.fields(tp.SolveRecord)]
        _write_csv(
            out / "solves.csv",
            ["log_time [s]"] + [_header(n, _SOLVE_UNITS.get(n, "")) for n in solve_fields],
            ([t] + [getattr(r, n) for n in solve_fields] for t, r in flight.solves),
        )
        written.append(out / "solves.csv")

        _write_csv(
            out / "events.csv",
            ["log_time [s]", "kind", "severity", "text", "data [json]"],
            ([t, e.kind, e.severity, e.text, e.data] for t, e in flight.events),
        )
        written.append(out / "events.csv")

        written.extend(_export_other_topics(flight, out))
    except OSError as exc:
        raise ExportError(f"cannot write CSV files to {out}: {exc}") from exc
    return written


def _export_other_topics(flight: Flight, out: pathlib.Path) -> list[pathlib.Path]:
    """location.csv and flattened CSVs of the JSON topics that have no table of their own."""
    done = {
        tp.STATE_TOPIC,
        tp.PLAN_TOPIC,
        tp.SOLVE_TOPIC,
        tp.EVENT_TOPIC,
        DOWNLINK_TOPIC,
        UPLINK_TOPIC,
        *FOXGLOVE_VIEWS,
    }
    others = [t for t in flight.topics if t not in done]
    if not others:
        return []
    reader = open_checked(flight.path, ExportError)
    rows: dict[str, list[tuple[float, dict[str, Any]]]] = {t: [] for t in others}
    channels = reader.channels()
    json_topics = [t for t in others if channels.get(t) and channels[t].message_encoding == "json"]
    try:
        for msg in reader.iter_messages(json_topics):
            try:
                data = json.loads(msg.data)
            except ValueError:
                continue
            rows[msg.topic].append((msg.log_time_ns * 1e-9, _flatten(data)))
    except RecordingError as exc:
        raise ExportError(f"cannot read {flight.path}: {exc}") from exc
    written = []
    for topic in json_topics:
        if not rows[topic]:
            continue
        if topic == LOCATION_TOPIC:
            name = "location.csv"
            header = ["log_time [s]", "latitude [deg]", "longitude [deg]", "altitude [m]"]
            body = ([t, d.get("latitude"), d.get("longitude"), d.get("altitude")] for t, d in rows[topic])
        else:
            name = topic.strip("/").replace("/", "_") + ".csv"
            keys: list[str] = []
            for _, d in rows[topic]:
                keys.extend(k for k in d if k not in keys)
            header = ["log_time [s]"] + keys
            body = ([t] + [d.get(k) for k in keys] for t, d in rows[topic])
        _write_csv(out / name, header, body)
        written.append(out / name)
    return written


# ---------------------------------------------------------------------------------------- cli
def _cmd_export(args: argparse.Namespace) -> int:
    if args.tlog is not None:
        n = export_tlog(args.log, args.tlog, progress=True)
        print(f"wrote {n} frames to {args.tlog}")
    else:
        files = export_csv(args.log, args.csv, progress=True)
        print(f"wrote {len(files)} CSV files to {args.csv}: {', '.join(f.name for f in files)}")
    return 0


def add_cli(
    add: Callable[[str, Callable[[argparse.Namespace], int], str], argparse.ArgumentParser],
) -> None:
    """Register ``export LOG.mcap (--tlog OUT.tlog | --csv DIR)``; the handler raises
    :class:`ExportError` on bad input."""
    sp = add("export", _cmd_export, "Export a recording as a MAVLink tlog or as CSV tables")
    sp.add_argument("log", type=pathlib.Path, metavar="LOG.mcap", help="the recording")
    group = sp.add_mutually_exclusive_group(required=True)
    group.add_argument(
        "--tlog",
        type=pathlib.Path,
        metavar="OUT.tlog",
        help="write the raw frames (both directions) as a telemetry log",
    )
    group.add_argument("--csv", type=pathlib.Path, metavar="DIR", help="write one CSV per JSON topic into DIR")

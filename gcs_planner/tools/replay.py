"""Replay a recording: in the Rerun viewer (or to an ``.rrd`` file), or as a MAVLink stream.

:func:`replay_rerun` converts a recording (complete or truncated) into a Rerun recording with a
blueprint:

* **3D view** (east-north-up, metres; the recording's north-east-up frame with x and y swapped so
  the scene is right-handed): the flown path up to the time cursor, the whole path faintly, the
  aircraft as a wing-shaped marker (not to scale) in its attitude (heading psi, pitch
  theta = alpha + gamma, bank phi), the station cylinder (soft and hard radius between h_min and
  h_max), the sun direction as an arrow at the aircraft, and the predicted horizon of the latest
  plan.
* **Map** (Rerun MapView): the track, the aircraft, the station circles and the plan horizon.
* **Time series**: battery and total energy [MJ], altitude [m], airspeed [m/s], solar, required
  and battery power [W], bank and angle of attack [deg], thrust [N], solve time [s wall] and
  iterations; with ``/mission/coverage`` (a surveillance run) the coverage range [m] and the
  coverage integral [km*s].
* **Events** as a text log.

The timeline ``vehicle_time`` is the recorded vehicle time (a timestamp timeline). Long series are
sent with ``send_columns`` (one Arrow chunk per series), so a 24 h recording converts in seconds.

:func:`replay_mavlink` re-emits the recorded downlink frames over UDP or TCP, paced by the
recorded vehicle time divided by ``speed``, so MAVProxy or QGroundControl can watch a past
flight. The frames are sent as recorded (bytes); no dialect is needed.

rerun is imported only inside the functions that need it.
"""

from __future__ import annotations

import argparse
import math
import pathlib
import select
import socket
import time
import uuid
from collections.abc import Callable, Iterable
from typing import Any, Final

import numpy as np

from gcs_planner.errors import InputError
from gcs_planner.log.flight import Flight, Progress, iter_frames, load_flight, open_checked, sun_vectors
from sitl_aircraft.layout import STATE

__all__ = [
    "ReplayError",
    "TIMELINE",
    "add_cli",
    "body_to_enu_quaternion",
    "build_blueprint",
    "parse_url",
    "replay_mavlink",
    "replay_rerun",
]

#: Name of the Rerun timeline of vehicle time (a timestamp timeline).
TIMELINE: Final = "vehicle_time"
#: Quaternion (x, y, z, w) of the rotation NED -> ENU: 180 deg about (1, 1, 0)/sqrt(2).
_Q_NED_TO_ENU: Final = np.array([math.sqrt(0.5), math.sqrt(0.5), 0.0, 0.0])
_GOLD: Final = (255, 190, 0)
_GREY: Final = (140, 140, 140)


class ReplayError(InputError):
    """A replay could not be made; the message names the file or URL and the reason."""


# ---------------------------------------------------------------------------------------- geometry
def body_to_enu_quaternion(psi: Any, theta: Any, phi: Any) -> np.ndarray:
    """Rotation of the aircraft body frame (forward-right-down) into east-north-up, as
    quaternions ``(x, y, z, w)``, shape ``(N, 4)``.

    Args:
        psi: heading [rad], clockwise from north.
        theta: pitch [rad], nose up positive (here alpha + gamma).
        phi: bank [rad], positive right wing down.

    The body-to-NED rotation is the aerospace 3-2-1 sequence Rz(psi) Ry(theta) Rx(phi); NED to
    ENU is a fixed half turn about (1, 1, 0)/sqrt(2).
    """
    psi, theta, phi = (np.atleast_1d(np.asarray(a, dtype=float)) for a in (psi, theta, phi))
    cy, sy = np.cos(psi / 2), np.sin(psi / 2)
    cp, sp = np.cos(theta / 2), np.sin(theta / 2)
    cr, sr = np.cos(phi / 2), np.sin(phi / 2)
    w = cr * cp * cy + sr * sp * sy
    x = sr * cp * cy - cr * sp * sy
    y = cr * sp * cy + sr * cp * sy
    z = cr * cp * sy - sr * sp * cy
    # q = q_T (x) q_nb, Hamilton product with q_T = (w=0, x=a, y=a, z=0)
    a = math.sqrt(0.5)
    qw = -a * x - a * y
    qx = a * w + a * z
    qy = a * w - a * z
    qz = a * y - a * x
    q = np.stack([qx, qy, qz, qw], axis=-1)
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def _enu(x: np.ndarray, y: np.ndarray, h: np.ndarray) -> np.ndarray:
    """North ``x``, east ``y``, altitude ``h`` [m] to scene points (east, north, up) [m], (N, 3)."""
    return np.column_stack([np.asarray(y, float), np.asarray(x, float), np.asarray(h, float)])


def _circle(radius: float, z: float, n: int = 129) -> np.ndarray:
    a = np.linspace(0.0, 2.0 * math.pi, n)
    return np.column_stack([radius * np.sin(a), radius * np.cos(a), np.full(n, z)])


def _wing_marker(span: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A flat delta wing with a small fin, in body axes (forward, right, down) [m]:
    vertices, triangles and an outline (closed strip)."""
    length = 0.45 * span
    v = np.array(
        [
            [0.5 * length, 0.0, 0.0],  # nose
            [-0.5 * length, -0.5 * span, 0.0],  # left tip
            [-0.3 * length, 0.0, 0.0],  # trailing-edge notch
            [-0.5 * length, 0.5 * span, 0.0],  # right tip
            [-0.5 * length, 0.0, -0.18 * span],  # fin top (up = -down)
            [-0.1 * length, 0.0, 0.0],  # fin root front
        ]
    )
    tri = np.array([[0, 1, 2], [0, 2, 3], [2, 4, 5]], dtype=np.uint32)
    outline = v[[0, 1, 2, 3, 0]]
    return v, tri, outline


def _decimate(n: int, max_points: int) -> np.ndarray:
    """Indices of at most ``max_points`` evenly spread samples out of ``n`` (first and last kept)."""
    if n <= max_points:
        return np.arange(n)
    return np.unique(np.linspace(0, n - 1, max_points).round().astype(int))


# ---------------------------------------------------------------------------------------- rerun
_SERIES: Final = (
    # (entity, name with unit, colour, state key or callable)
    ("plots/energy/battery", "battery [MJ]", (30, 120, 220)),
    ("plots/energy/total", "total = battery + m g (h - h_min) [MJ]", (230, 120, 20)),
    ("plots/soc", "battery state of charge [%]", (30, 120, 220)),
    ("plots/altitude", "altitude [m]", (60, 160, 60)),
    ("plots/airspeed", "airspeed [m/s]", (150, 60, 200)),
    ("plots/power/solar", "solar [W]", (240, 180, 0)),
    ("plots/power/required", "required, propulsion + payload [W]", (200, 40, 40)),
    ("plots/power/battery", "battery, + charging [W]", (30, 120, 220)),
    ("plots/power/curtailed", "curtailed solar [W]", (160, 160, 160)),
    ("plots/attitude/bank", "bank [deg]", (200, 40, 40)),
    ("plots/attitude/alpha", "angle of attack [deg]", (30, 120, 220)),
    ("plots/thrust", "thrust [N]", (120, 80, 40)),
)


def build_blueprint(*, has_solver: bool = True, has_coverage: bool = False) -> Any:
    """The Rerun blueprint of a replay (see the module docstring)."""
    import rerun as rr
    import rerun.blueprint as rrb

    flown = rrb.VisibleTimeRanges(
        timeline=TIMELINE,
        start=rr.TimeRangeBoundary.infinite(),
        end=rr.TimeRangeBoundary.cursor_relative(),
    )
    view3d = rrb.Spatial3DView(
        origin="world",
        name="3D (east, north, up; m)",
        overrides={"world/path/flown": flown},
    )
    map_view = rrb.MapView(
        origin="map",
        name="Map",
        zoom=13.0,
        overrides={"map/track": flown},
    )
    events = rrb.TextLogView(origin="events", name="Events")

    def ts(origin: str, name: str) -> Any:
        return rrb.TimeSeriesView(origin=origin, name=name)

    plots = [
        ts("plots/energy", "Energy [MJ]"),
        ts("plots/altitude", "Altitude [m]"),
        ts("plots/airspeed", "Airspeed [m/s]"),
        ts("plots/power", "Power [W]"),
        ts("plots/attitude", "Bank, angle of attack [deg]"),
        ts("plots/thrust", "Thrust [N]"),
    ]
    if has_coverage:
        plots += [ts("plots/coverage/range", "Coverage range [m]"), ts("plots/coverage/integral", "Coverage [km*s]")]
    if has_solver:
        plots += [ts("plots/solver/solve_time", "Solve time [s wall]"), ts("plots/solver/iterations", "Iterations")]
    left = rrb.Vertical(
        view3d,
        rrb.Horizontal(map_view, events, column_shares=[1, 1]),
        row_shares=[3, 2],
    )
    right = rrb.Grid(*plots, grid_columns=2)
    return rrb.Blueprint(
        rrb.Horizontal(left, right, column_shares=[3, 2]),
        rrb.TimePanel(state="collapsed"),
        collapse_panels=False,
    )


def _times(t_s: np.ndarray) -> np.ndarray:
    """Vehicle time [s since the epoch] as datetime64[ns] (exact at microseconds)."""
    return (np.round(np.asarray(t_s, dtype=float) * 1e6).astype(np.int64) * 1000).astype("datetime64[ns]")


def _log_coverage(rec: Any, cov: Any) -> None:
    """The recording's ``/mission/coverage`` as two time series: c(h) [m], the integral [km*s]."""
    import rerun as rr

    tcol = [rr.TimeColumn(TIMELINE, timestamp=_times(cov.t))]
    for entity, name, values, color in (
        ("plots/coverage/range", "coverage range c(h) [m]", cov.c_m, (40, 150, 60)),
        ("plots/coverage/integral", "coverage C [km*s]", cov.C_kms, (120, 60, 170)),
    ):
        rec.log(entity, rr.SeriesLines(names=name, colors=[color], widths=1.5), static=True)
        rec.send_columns(entity, indexes=tcol, columns=rr.Scalars.columns(scalars=values))


def _log_flight(rec: Any, flight: Flight, *, marker_span_m: float, progress: Progress) -> None:
    """Send everything of ``flight`` to the recording stream ``rec``."""
    import rerun as rr

    s = flight.states
    v = flight.vehicle
    n = flight.n_states
    tcol = [rr.TimeColumn(TIMELINE, timestamp=_times(s["t"]))]
    pos = _enu(s["x"], s["y"], s["h"])
    step = 0

    def tick(what: str) -> None:
        nonlocal step
        step += 1
        progress.update(step, what, force=True)

    # ---- static scene: frame, station cylinder, whole path, marker geometry
    rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
    strips, colors, radii = [], [], []
    has_station = math.isfinite(v.station_radius) and math.isfinite(v.h_min)  # an imported autopilot log has none
    for radius, color, width in (
        (
            (v.station_radius, (40, 170, 40), 8.0),
            (v.station_radius_hard, (210, 50, 50), 5.0),
        )
        if has_station
        else ()
    ):
        for z in (v.h_min, v.h_max):
            strips.append(_circle(radius, z))
            colors.append(color)
            radii.append(width)
    for a in np.linspace(0.0, 2.0 * math.pi, 12 if has_station else 0, endpoint=False):
        e, nn = v.station_radius * math.sin(a), v.station_radius * math.cos(a)
        strips.append(np.array([[e, nn, v.h_min], [e, nn, v.h_max]]))
        colors.append((40, 170, 40))
        radii.append(4.0)
    rec.log(
        "world/station",
        rr.LineStrips3D(strips, colors=colors, radii=radii),
        static=True,
    )
    rec.log(
        "world/station/centre",
        rr.Points3D(
            [[0.0, 0.0, v.h_min if has_station else 0.0]], radii=30.0, colors=[(40, 170, 40)], labels=["station"]
        ),
        static=True,
    )
    keep = _decimate(n, 20000)
    rec.log(
        "world/path/full",
        rr.LineStrips3D([pos[keep]], colors=[(170, 170, 190, 110)], radii=3.0),
        static=True,
    )
    verts, tri, outline = _wing_marker(marker_span_m)
    rec.log(
        "world/aircraft/marker",
        rr.Mesh3D(vertex_positions=verts, triangle_indices=tri, albedo_factor=(230, 60, 30, 255)),
        static=True,
    )
    rec.log(
        "world/aircraft/outline",
        rr.LineStrips3D([outline], colors=[(60, 20, 10)], radii=4.0),
        static=True,
    )
    tick("scene")

    # ---- flown path: one 2-point segment per state, shown from the start up to the cursor
    if n >= 2:
        seg = np.stack([np.vstack([pos[:1], pos[:-1]]), pos], axis=1)  # (n, 2, 3)
        rec.send_columns(
            "world/path/flown",
            indexes=tcol,
            columns=rr.LineStrips3D.columns(strips=seg),
        )
        rec.log("world/path/flown", rr.LineStrips3D.from_fields(colors=[(30, 110, 230)], radii=6.0), static=True)
    tick("path")

    # ---- aircraft attitude
    theta = s["alpha"] + s["gamma"]
    quat = body_to_enu_quaternion(np.nan_to_num(s["psi"]), np.nan_to_num(theta), np.nan_to_num(s["bank"]))
    rec.send_columns(
        "world/aircraft",
        indexes=tcol,
        columns=rr.Transform3D.columns(translation=np.nan_to_num(pos), quaternion=quat),
    )
    tick("attitude")

    # ---- sun direction at the aircraft (every 10 s)
    idx = np.unique(np.concatenate([np.searchsorted(s["t"], np.arange(s["t"][0], s["t"][-1], 10.0)), [n - 1]]))
    sun = sun_vectors(flight, s["t"][idx])
    if sun is not None:
        length = 0.35 * (v.station_radius if has_station else max(float(np.nanmax(flight.radius)), 100.0))
        up = sun[:, 2] > 0.0
        sun_colors = np.where(up[:, None], np.array(_GOLD), np.array(_GREY)).astype(np.uint8)
        rec.send_columns(
            "world/sun",
            indexes=[rr.TimeColumn(TIMELINE, timestamp=_times(s["t"][idx]))],
            columns=rr.Arrows3D.columns(origins=np.nan_to_num(pos[idx]), vectors=length * sun, colors=sun_colors),
        )
        rec.log("world/sun", rr.Arrows3D.from_fields(radii=15.0, labels=["sun"], show_labels=True), static=True)
    tick("sun")

    # ---- predicted horizons of the plans, and the same on the map
    for t_plan, plan in flight.plans:
        st = np.asarray(plan.states, dtype=float)
        if st.ndim != 2 or st.shape[0] < 2 or st.shape[1] <= STATE.h:
            continue
        rec.set_time(TIMELINE, timestamp=np.datetime64(int(round(t_plan * 1e6)), "us"))
        color = (20, 190, 210) if plan.planner == "nmpc" else (230, 150, 30)
        rec.log(
            "world/horizon",
            rr.LineStrips3D(
                [_enu(st[:, STATE.x], st[:, STATE.y], st[:, STATE.h])],
                colors=[color],
                radii=5.0,
                labels=[f"plan {plan.plan_id} ({plan.planner})"],
            ),
        )
        lat, lon = v.latlon(st[:, STATE.x], st[:, STATE.y])
        rec.log(
            "map/horizon",
            rr.GeoLineStrings(lat_lon=[np.column_stack([lat, lon])], colors=[color], radii=rr.Radius.ui_points(2.0)),
        )
    tick("plans")

    # ---- map: station, track, aircraft
    for radius, color in (
        ((v.station_radius, (40, 170, 40)), (v.station_radius_hard, (210, 50, 50))) if has_station else ()
    ):
        c = _circle(radius, 0.0)
        lat, lon = v.latlon(c[:, 1], c[:, 0])
        rec.log(
            f"map/station/r{int(radius)}",
            rr.GeoLineStrings(lat_lon=[np.column_stack([lat, lon])], colors=[color], radii=rr.Radius.ui_points(1.5)),
            static=True,
        )
    lat, lon = v.latlon(s["x"], s["y"])
    latlon = np.nan_to_num(np.column_stack([lat, lon]))
    rec.send_columns("map/track", indexes=tcol, columns=rr.GeoPoints.columns(positions=latlon))
    rec.log("map/track", rr.GeoPoints.from_fields(colors=[(30, 110, 230)], radii=rr.Radius.ui_points(1.5)), static=True)
    rec.send_columns("map/aircraft", indexes=tcol, columns=rr.GeoPoints.columns(positions=latlon))
    rec.log(
        "map/aircraft", rr.GeoPoints.from_fields(colors=[(230, 60, 30)], radii=rr.Radius.ui_points(6.0)), static=True
    )
    tick("map")

    # ---- time series
    data = {
        "plots/energy/battery": s["E"] / 1e6,
        "plots/energy/total": flight.total_energy / 1e6,
        "plots/soc": 100.0 * flight.soc,
        "plots/altitude": s["h"],
        "plots/airspeed": s["V"],
        "plots/power/solar": s["p_solar"],
        "plots/power/required": s["p_required"],
        "plots/power/battery": s["p_battery"],
        "plots/power/curtailed": s["p_curtailed"],
        "plots/attitude/bank": np.degrees(s["bank"]),
        "plots/attitude/alpha": np.degrees(s["alpha"]),
        "plots/thrust": s["thrust"],
    }
    for entity, name, color in _SERIES:
        rec.log(entity, rr.SeriesLines(names=name, colors=[color], widths=1.5), static=True)
        rec.send_columns(entity, indexes=tcol, columns=rr.Scalars.columns(scalars=data[entity]))
    if flight.solves:
        ts_ = np.array([t for t, _ in flight.solves])
        scol = [rr.TimeColumn(TIMELINE, timestamp=_times(ts_))]
        solve_s = np.array([r.solve_s for _, r in flight.solves], dtype=float)
        iters = np.array([r.iterations for _, r in flight.solves], dtype=float)
        for entity, name, values, color in (
            ("plots/solver/solve_time", "solve time [s wall]", solve_s, (200, 40, 40)),
            ("plots/solver/iterations", "iterations [-]", iters, (30, 120, 220)),
        ):
            rec.log(entity, rr.SeriesPoints(names=name, colors=[color], marker_sizes=2.5), static=True)
            rec.send_columns(entity, indexes=scol, columns=rr.Scalars.columns(scalars=values))
    tick("time series")

    # ---- events (and failed solves)
    levels = {"info": "INFO", "warning": "WARN", "error": "ERROR"}
    rows = [(t, f"[{e.kind}] {e.text}", levels.get(e.severity, "INFO")) for t, e in flight.events]
    rows += [
        (t, f"[solve] plan {r.plan_id} {r.planner}: {r.status} after {r.iterations} it, policy {r.policy}", "WARN")
        for t, r in flight.solves
        if not r.success
    ]
    if flight.truncated:
        rows.append((float(s["t"][-1]), f"[recording] truncated: {flight.stop_reason}", "WARN"))
    rows.sort(key=lambda r: r[0])
    if rows:
        rec.send_columns(
            "events",
            indexes=[rr.TimeColumn(TIMELINE, timestamp=_times(np.array([r[0] for r in rows])))],
            columns=rr.TextLog.columns(text=[r[1] for r in rows], level=[r[2] for r in rows]),
        )
    tick("events")


def _viewer_executable() -> str | None:
    """The Rerun viewer shipped with rerun-sdk: on PATH, or beside this Python (a virtual
    environment's ``bin`` that is not on PATH); None lets rerun search itself."""
    import shutil
    import sys

    found = shutil.which("rerun")
    if found:
        return found
    beside = pathlib.Path(sys.executable).parent / ("rerun.exe" if sys.platform == "win32" else "rerun")
    return str(beside) if beside.exists() else None


def replay_rerun(
    path: pathlib.Path | str,
    rrd: pathlib.Path | str | None = None,
    *,
    progress: bool = True,
    marker_span_m: float = 400.0,
    spawn_port: int = 9876,
) -> pathlib.Path | None:
    """Convert a recording to Rerun: write ``rrd``, or open the viewer if ``rrd`` is None.

    A truncated recording is replayed up to where it ends (a warning is added to the event log).

    Args:
        path: the ``.mcap`` recording.
        rrd: the ``.rrd`` file to write (replaced if it exists); None spawns the Rerun viewer
            (needs a display).
        progress: show progress lines on stderr.
        marker_span_m: span of the aircraft marker in the 3D view [m] (not to scale: the real
            wing would be a dot at the scale of the station).
        spawn_port: TCP port of the spawned viewer.

    Returns:
        The ``.rrd`` path written, or None when streaming to the viewer.

    Raises:
        ReplayError: bad input (missing file, not MCAP, no states), the ``.rrd`` cannot be
            written, or the viewer cannot be started.
    """
    import rerun as rr

    if not (isinstance(marker_span_m, (int, float)) and 0.0 < marker_span_m < 1e5):
        raise ReplayError(f"marker_span_m must be in (0, 1e5) m, got {marker_span_m!r}")
    flight = load_flight(path, error=ReplayError, progress=progress)
    from gcs_planner.tools.report import read_coverage

    coverage = read_coverage(flight.path)
    blueprint = build_blueprint(has_solver=bool(flight.solves), has_coverage=coverage is not None)
    rec = rr.RecordingStream(
        application_id="hale_gcs_replay",
        recording_id=uuid.uuid4(),
        send_properties=True,
    )
    out: pathlib.Path | None = None
    try:
        if rrd is not None:
            out = pathlib.Path(rrd)
            try:
                out.parent.mkdir(parents=True, exist_ok=True)
                if out.exists():
                    out.unlink()
            except OSError as exc:
                raise ReplayError(f"cannot write {out}: {exc}") from exc
            rec.save(out, default_blueprint=blueprint)
        else:
            import os
            import sys

            if sys.platform.startswith("linux") and not (
                os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")
            ):
                raise ReplayError(
                    "no display to open the Rerun viewer on (DISPLAY and WAYLAND_DISPLAY are unset); "
                    "use --rrd OUT.rrd and open the file where there is one"
                )
            rr.spawn(port=spawn_port, default_blueprint=blueprint, executable_path=_viewer_executable(), recording=rec)
    except (RuntimeError, OSError, ValueError) as exc:
        target = str(rrd) if rrd is not None else "the Rerun viewer"
        raise ReplayError(f"cannot open {target}: {exc}; use --rrd OUT.rrd without a display") from exc
    bar = Progress(f"rerun {flight.path.name} ({flight.n_states} states)", 9, enabled=progress)
    try:
        rec.set_time(TIMELINE, timestamp=np.datetime64(int(round(flight.t[0] * 1e6)), "us"))
        rec.log("recording", rr.TextDocument(_describe(flight), media_type="text/markdown"), static=True)
        _log_flight(rec, flight, marker_span_m=float(marker_span_m), progress=bar)
        if coverage is not None:
            _log_coverage(rec, coverage)
        rec.flush()
    finally:
        if out is not None:
            rec.disconnect()
    bar.done()
    if out is not None and (not out.exists() or out.stat().st_size == 0):
        raise ReplayError(f"Rerun did not write {out}")
    return out


def _describe(flight: Flight) -> str:
    v = flight.vehicle
    t = flight.t
    lines = [
        f"# {flight.label}",
        "",
        f"* recording: "
        f"`{flight.path.name}`{' (truncated: ' + str(flight.stop_reason) + ')' if flight.truncated else ''}",
        f"* {flight.n_states} states over {(t[-1] - t[0]) / 3600.0:.2f} h of vehicle time",
        f"* {len(flight.plans)} plans, {len(flight.solves)} solves, {len(flight.events)} events",
        f"* station {v.latitude_deg:.4f} N, {v.longitude_deg:.4f} E, radius {v.station_radius:.0f} m "
        f"(hard {v.station_radius_hard:.0f} m), band {v.h_min:.0f}-{v.h_max:.0f} m ({v.source})",
        f"* battery capacity {v.capacity / 1e6:.2f} MJ ({v.capacity / 3.6e6:.2f} kWh), mass "
        f"{v.mass:.1f} kg, state of charge {100.0 * flight.soc[0]:.1f} % to "
        f"{100.0 * flight.soc[-1]:.1f} %",
    ]
    return "\n".join(lines)


# ---------------------------------------------------------------------------------------- mavlink
def parse_url(url: str) -> tuple[str, str, int]:
    """Split a pymavlink-style URL into (kind, host, port).

    Kinds: ``udpout`` (send to HOST:PORT), ``udpin`` / ``udp`` (listen on HOST:PORT and send to
    whoever sends to it, as pymavlink does), ``udpbcast`` (broadcast to HOST:PORT), ``tcp``
    (connect to HOST:PORT), ``tcpin`` (listen on HOST:PORT, serve one client).

    Raises:
        ReplayError: an unsupported scheme, or a missing or bad port.
    """
    kinds = ("udpout", "udpin", "udp", "udpbcast", "tcp", "tcpin")
    parts = url.split(":")
    if len(parts) != 3 or parts[0] not in kinds:
        raise ReplayError(f"unsupported MAVLink URL {url!r}; use one of {', '.join(k + ':HOST:PORT' for k in kinds)}")
    kind, host, port_text = parts
    try:
        port = int(port_text)
    except ValueError:
        raise ReplayError(f"MAVLink URL {url!r}: port {port_text!r} is not a number") from None
    kind = "udpin" if kind == "udp" else kind
    lowest = 0 if kind in ("udpin", "tcpin") else 1  # listening on port 0: any free port
    if not lowest <= port < 65536:
        raise ReplayError(f"MAVLink URL {url!r}: port must be in {lowest}..65535")
    return kind, host or "0.0.0.0", port


class _Sink:
    """Where replayed frames go: one datagram (UDP) or one write (TCP) per frame."""

    def __init__(self, url: str, wait_peer_s: float) -> None:
        self.kind, host, port = parse_url(url)
        self.url = url
        self.peer: tuple[str, int] | None = None
        self._conn: socket.socket | None = None
        try:
            if self.kind.startswith("udp"):
                self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                if self.kind == "udpin":
                    self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
                    self.sock.bind((host, port))
                else:
                    if self.kind == "udpbcast":
                        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_BROADCAST, 1)
                    self.peer = (host, port)
                self.sock.setblocking(False)
            elif self.kind == "tcp":
                self.sock = socket.create_connection((host, port), timeout=wait_peer_s)
            else:  # tcpin
                server = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
                server.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
                server.bind((host, port))
                server.listen(1)
                server.settimeout(wait_peer_s)
                try:
                    self.sock, _ = server.accept()
                finally:
                    server.close()
        except TimeoutError as exc:
            raise ReplayError(f"{url}: no peer within {wait_peer_s:g} s") from exc
        except OSError as exc:
            raise ReplayError(f"cannot open {url}: {exc}") from exc

    def wait_for_peer(self, timeout_s: float) -> None:
        """For ``udpin``: block until a ground station sends something (its address is the
        destination), at most ``timeout_s`` [s wall]."""
        if self.kind != "udpin":
            return
        deadline = time.monotonic() + timeout_s
        while self.peer is None:
            left = deadline - time.monotonic()
            if left <= 0:
                raise ReplayError(
                    f"{self.url}: no ground station sent anything within {timeout_s:g} s; "
                    "start it first, or use udpout:HOST:PORT"
                )
            select.select([self.sock], [], [], min(left, 0.5))
            self.drain()

    def drain(self) -> None:
        """Read and discard what the peer sent (heartbeats...), remembering its address."""
        if not self.kind.startswith("udp"):
            return
        while True:
            try:
                _, addr = self.sock.recvfrom(65535)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:  # e.g. ICMP port unreachable reported on the socket
                return
            if self.kind == "udpin":
                self.peer = addr

    def send(self, frame: bytes) -> None:
        try:
            if self.kind.startswith("udp"):
                if self.peer is not None:
                    self.sock.sendto(frame, self.peer)
            else:
                self.sock.sendall(frame)
        except ConnectionRefusedError:
            pass  # UDP: nobody listening right now; a ground station may come later
        except OSError as exc:
            raise ReplayError(f"sending to {self.url} failed: {exc}") from exc

    def close(self) -> None:
        self.sock.close()


def replay_mavlink(
    path: pathlib.Path | str,
    url: str,
    speed: float = 1.0,
    *,
    directions: Iterable[str] = ("downlink",),
    wait_peer_s: float = 30.0,
    progress: bool = True,
    sleep: Callable[[float], None] = time.sleep,
) -> int:
    """Re-emit the recorded frames over UDP/TCP, paced by recorded vehicle time / ``speed``.

    Frames go out in recording order, each when the wall clock (monotonic) has advanced by
    (its vehicle time - the first frame's vehicle time) / ``speed`` since the start. When the
    vehicle time jumps backwards (a vehicle restart), pacing restarts from that frame.

    Args:
        path: the ``.mcap`` recording (a truncated one is replayed up to where it ends).
        url: ``udpout:HOST:PORT`` (e.g. ``udpout:127.0.0.1:14550`` for QGroundControl or
            MAVProxy's ``--master=udpin:...``), ``udpin:HOST:PORT`` / ``udp:HOST:PORT``,
            ``udpbcast:``, ``tcp:``, ``tcpin:`` (see :func:`parse_url`).
        speed: playback speed, vehicle seconds per wall second (> 0; ``inf`` = no pacing).
        directions: frame channels to re-emit (default the vehicle's downlink).
        wait_peer_s: for ``udpin``/``tcpin``/``tcp``: how long to wait for the peer [s wall].
        progress: show a progress line on stderr.
        sleep: the sleep function (tests may pass a fake one).

    Returns:
        The number of frames sent.

    Raises:
        ReplayError: bad input, bad URL or speed, no frames, no peer, or a send failure.
    """
    try:
        speed = float(speed)
    except (TypeError, ValueError):
        raise ReplayError(f"speed must be a number > 0, got {speed!r}") from None
    if not speed > 0.0:
        raise ReplayError(f"speed must be > 0 (vehicle s per wall s), got {speed!r}")
    reader = open_checked(path, ReplayError)
    directions = tuple(directions)
    counts = reader.topics()
    from gcs_planner.log.writer import DOWNLINK_TOPIC, UPLINK_TOPIC

    topic_of = {"downlink": DOWNLINK_TOPIC, "uplink": UPLINK_TOPIC}
    total = sum(counts.get(topic_of.get(d, ""), 0) for d in directions)
    if total == 0 and not reader.truncated:
        raise ReplayError(f"recording {reader.path} has no MAVLink frames to replay")
    sink = _Sink(url, wait_peer_s)
    bar = Progress(f"mavlink {reader.path.name} -> {url} x{speed:g}", total, enabled=progress)
    sent = 0
    try:
        sink.wait_for_peer(wait_peer_s)
        t_ref_ns: int | None = None
        wall_ref = 0.0
        last_ns = -1
        for msg, frame in iter_frames(reader, directions, ReplayError):
            if t_ref_ns is None or msg.log_time_ns < last_ns:
                t_ref_ns, wall_ref = msg.log_time_ns, time.monotonic()
            last_ns = msg.log_time_ns
            if math.isfinite(speed):
                due = wall_ref + (msg.log_time_ns - t_ref_ns) * 1e-9 / speed
                wait = due - time.monotonic()
                if wait > 0:
                    sleep(wait)
            sink.send(frame)
            sent += 1
            if sent % 64 == 0:
                sink.drain()
                bar.update(sent, f"t+{(msg.log_time_ns - t_ref_ns) * 1e-9:8.1f} s")
    finally:
        sink.close()
    if sent == 0:
        raise ReplayError(f"recording {reader.path} has no readable MAVLink frames to replay")
    bar.done(f"{sent} frames")
    return sent


# ---------------------------------------------------------------------------------------- cli
def _cmd_replay(args: argparse.Namespace) -> int:
    if args.mavlink is not None:
        n = replay_mavlink(args.log, args.mavlink, args.speed)
        print(f"sent {n} frames to {args.mavlink}")
        return 0
    if args.speed != 1.0:
        raise ReplayError("--speed applies to --mavlink only")
    out = replay_rerun(args.log, args.rrd)
    if out is not None:
        print(f"wrote {out}; open it with: rerun {out}")
    return 0


def add_cli(
    add: Callable[[str, Callable[[argparse.Namespace], int], str], argparse.ArgumentParser],
) -> None:
    """Register ``replay LOG.mcap [--rrd OUT.rrd | --mavlink URL [--speed X]]``; the handler
    raises :class:`ReplayError` on bad input."""
    sp = add(
        "replay",
        _cmd_replay,
        "Replay a recording in the Rerun viewer (or to an .rrd file), or as a MAVLink stream",
    )
    sp.add_argument("log", type=pathlib.Path, metavar="LOG.mcap", help="the recording")
    group = sp.add_mutually_exclusive_group()
    group.add_argument(
        "--rrd", type=pathlib.Path, metavar="OUT.rrd", help="write a Rerun file instead of opening the viewer"
    )
    group.add_argument("--mavlink", metavar="URL", help="re-emit the downlink frames, e.g. udpout:127.0.0.1:14550")
    sp.add_argument(
        "--speed",
        type=float,
        default=1.0,
        metavar="X",
        help="MAVLink playback speed, vehicle s per wall s (default 1; inf = no pacing)",
    )

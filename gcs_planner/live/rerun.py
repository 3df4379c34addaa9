"""``--live rerun[:URL|:FILE.rrd]``: the replay's Rerun blueprint, fed live from the recorder.

The outputs of :func:`gcs_planner.tools.replay.build_blueprint` are logged message by message
as the recorder writes them (a tee, :class:`~gcs_planner.live.tee.LiveTee`: bounded, dropping
and counting), on the same entity paths as ``gcs-planner replay`` and the same timeline
(``vehicle_time``, the vehicle's clock):

* ``/telemetry/state``: the aircraft (``world/aircraft``, its attitude), the flown path
  (``world/path/flown``, one segment per state), and the time series ``plots/energy/battery``
  [MJ], ``plots/altitude`` [m], ``plots/airspeed`` [m/s], ``plots/power/*`` [W],
  ``plots/attitude/*`` [deg], ``plots/thrust`` [N];
* ``/telemetry/location``: the map's track and aircraft (``map/track``, ``map/aircraft``, deg);
* ``/planner/plan``: the predicted horizon (``world/horizon``, m east, north, up);
* ``/planner/solve``: ``plots/solver/solve_time`` [s wall], ``plots/solver/iterations``;
* ``/events``: the event log (``events``);
* ``/config``: the station's circles at h_min and h_max (``world/station``, static).

States and positions are logged at most every :attr:`RerunLive.min_state_interval_s` of wall
time (20 a second: a lockstep rehearsal records thousands a second, and logging each would
cost the run's process CPU); the flown path joins the states logged.  A real-time ``fly``
(a state a second) loses none.

Where to: ``rerun`` spawns Rerun's viewer (needs a display; started with ``--bind 127.0.0.1``,
port 9876: :func:`viewer_command`; it stays open after the run), ``rerun:URL``
connects to a running one (``rerun+http://127.0.0.1:9876/proxy``, Rerun's gRPC address), and
``rerun:FILE.rrd`` writes the stream to a file as the run goes.  What the replay derives
from the whole flight (the sun, the decimated full path, total energy, state of charge, the
horizons on the map) is only in ``gcs-planner replay``.
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
import time
import uuid
from typing import Any

import numpy as np

from gcs_planner.live.foxglove import LiveError
from gcs_planner.live.tee import LiveTee, Message

__all__ = ["RerunLive", "parse_rerun_spec", "viewer_command"]

#: The port of the viewer ``--live rerun`` spawns (Rerun's default).
SPAWN_PORT = 9876


def viewer_command(port: int) -> list[str]:
    """The command of the viewer ``--live rerun`` spawns: Rerun's own viewer, its server bound
    to 127.0.0.1 (``rr.spawn`` leaves the viewer's default, every interface)."""
    from gcs_planner.tools.replay import _viewer_executable

    return [_viewer_executable() or "rerun", "--port", str(int(port)), "--bind", "127.0.0.1", "--expect-data-soon"]


#: The time series of a state, entity -> (field, scale, name).
_SERIES = {
    "plots/energy/battery": ("E", 1e-6, "battery [MJ]"),
    "plots/altitude": ("h", 1.0, "altitude [m]"),
    "plots/airspeed": ("V", 1.0, "airspeed [m/s]"),
    "plots/power/solar": ("p_solar", 1.0, "solar [W]"),
    "plots/power/required": ("p_required", 1.0, "required [W]"),
    "plots/power/battery": ("p_battery", 1.0, "battery [W]"),
    "plots/power/curtailed": ("p_curtailed", 1.0, "curtailed [W]"),
    "plots/attitude/bank": ("bank", 180.0 / math.pi, "bank [deg]"),
    "plots/attitude/alpha": ("alpha", 180.0 / math.pi, "angle of attack [deg]"),
    "plots/thrust": ("thrust", 1.0, "thrust [N]"),
}


def parse_rerun_spec(rest: str | None) -> tuple[str, str | None]:
    """The part after ``rerun:`` -> ("spawn", None), ("connect", URL) or ("save", PATH).

    Raises:
        LiveError: an address that is neither a Rerun URL nor an ``.rrd`` path.
    """
    if not rest:
        return "spawn", None
    if rest.startswith(("rerun://", "rerun+http://", "rerun+https://")):
        return "connect", rest
    if rest.endswith(".rrd"):
        return "save", rest
    raise LiveError(f"--live rerun:{rest}: give a viewer's address (rerun+http://127.0.0.1:9876/proxy) or a FILE.rrd")


def _f(v: Any) -> float:
    return float(v) if isinstance(v, (int, float)) and not isinstance(v, bool) else float("nan")


class RerunLive:
    """A Rerun recording stream fed from the recorder (module docstring).

    Args:
        mode, target: from :func:`parse_rerun_spec`.
        queue_size: messages the tee holds before dropping [messages].

    Raises:
        LiveError: no display to spawn a viewer on, or the stream cannot be opened.
    """

    name = "rerun"
    #: Wall time between two states (and two positions) logged [s]: a lockstep rehearsal
    #: records thousands a second, a viewer shows 20; plans, solves and events are all logged.
    min_state_interval_s: float = 0.05
    #: Wall time the end of the run waits for the stream to reach the viewer or file [s].
    flush_timeout_s: float = 2.0

    def __init__(self, mode: str, target: str | None, *, queue_size: int = 4096) -> None:
        import rerun as rr

        from gcs_planner.tools.replay import build_blueprint

        self._rr = rr
        self.target = target or "spawned viewer"
        self.viewer: subprocess.Popen | None = None  # the viewer spawned (left running when the run ends)
        self.rec = rr.RecordingStream(application_id="hale_gcs_live", recording_id=uuid.uuid4(), send_properties=True)
        blueprint = build_blueprint(has_solver=True)
        try:
            if mode == "save":
                self.rec.save(target, default_blueprint=blueprint)
            elif mode == "connect":
                self.rec.connect_grpc(target, default_blueprint=blueprint)
            else:
                if sys.platform.startswith("linux") and not (
                    os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")
                ):
                    raise LiveError(
                        "--live rerun: no display to open the Rerun viewer on; give rerun:URL of a running "
                        "viewer or rerun:FILE.rrd"
                    )
                self.viewer = subprocess.Popen(
                    viewer_command(SPAWN_PORT), stdin=subprocess.DEVNULL, start_new_session=True
                )
                self.target = f"rerun+http://127.0.0.1:{SPAWN_PORT}/proxy"
                self.rec.connect_grpc(self.target, default_blueprint=blueprint)
        except LiveError:
            raise
        except (RuntimeError, OSError, ValueError) as exc:
            raise LiveError(f"--live rerun: cannot open {self.target}: {exc}") from None
        self._last_pos: np.ndarray | None = None
        self._last_state_wall = self._last_fix_wall = -math.inf
        self.states_skipped = 0
        self._static_done = False
        self.rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        for entity, (_, _, name) in _SERIES.items():
            self.rec.log(entity, rr.SeriesLines(names=name, widths=1.5), static=True)
        self.rec.log(
            "plots/solver/solve_time", rr.SeriesPoints(names="solve time [s wall]", marker_sizes=2.5), static=True
        )
        self.rec.log("plots/solver/iterations", rr.SeriesPoints(names="iterations [-]", marker_sizes=2.5), static=True)
        self.rec.log("world/path/flown", rr.LineStrips3D.from_fields(colors=[(30, 110, 230)], radii=6.0), static=True)
        self.rec.log(
            "map/track", rr.GeoPoints.from_fields(colors=[(30, 110, 230)], radii=rr.Radius.ui_points(1.5)), static=True
        )
        self.tee = LiveTee("rerun", self._deliver, maxsize=queue_size)

    def _time(self, log_ns: int) -> None:
        self.rec.set_time("vehicle_time", timestamp=np.datetime64(int(log_ns), "ns"))

    def _deliver(self, msg: Message) -> None:
        topic, _schema, _meta, data, log_ns, _pub = msg
        handler = self._handlers.get(topic)
        if handler is None:
            return
        self._time(log_ns)
        handler(self, json.loads(data))

    def _state(self, s: dict[str, Any]) -> None:
        now = time.monotonic()
        if now - self._last_state_wall < self.min_state_interval_s:  # a lockstep run: thousands a second
            self.states_skipped += 1
            return
        self._last_state_wall = now
        rr = self._rr
        from gcs_planner.tools.replay import body_to_enu_quaternion

        x, y, h = _f(s.get("x")), _f(s.get("y")), _f(s.get("h"))
        if all(math.isfinite(v) for v in (x, y, h)):
            pos = np.array([y, x, h])  # east, north, up from north, east, up
            q = body_to_enu_quaternion(_f(s.get("psi")), _f(s.get("alpha")) + _f(s.get("gamma")), _f(s.get("bank")))
            self.rec.log(
                "world/aircraft",
                rr.Transform3D(translation=pos, quaternion=np.nan_to_num(q[0] if np.ndim(q) == 2 else q)),
            )
            prev = self._last_pos if self._last_pos is not None else pos
            self.rec.log("world/path/flown", rr.LineStrips3D([np.stack([prev, pos])]))
            self._last_pos = pos
        for entity, (field, scale, _) in _SERIES.items():
            v = _f(s.get(field)) * scale
            if math.isfinite(v):
                self.rec.log(entity, rr.Scalars(v))

    def _location(self, fix: dict[str, Any]) -> None:
        now = time.monotonic()
        if now - self._last_fix_wall < self.min_state_interval_s:
            return
        self._last_fix_wall = now
        rr = self._rr
        lat, lon = _f(fix.get("latitude")), _f(fix.get("longitude"))
        if math.isfinite(lat) and math.isfinite(lon):
            self.rec.log("map/track", rr.GeoPoints(lat_lon=[[lat, lon]]))
            self.rec.log(
                "map/aircraft",
                rr.GeoPoints(lat_lon=[[lat, lon]], colors=[(230, 60, 30)], radii=rr.Radius.ui_points(6.0)),
            )

    def _plan(self, p: dict[str, Any]) -> None:
        rr = self._rr
        nodes = [n for n in p.get("states") or [] if isinstance(n, dict)]
        pts = np.array([[_f(n.get("y")), _f(n.get("x")), _f(n.get("h"))] for n in nodes])
        if len(pts) >= 2:
            color = (20, 190, 210) if p.get("planner") == "nmpc" else (230, 150, 30)
            self.rec.log(
                "world/horizon",
                rr.LineStrips3D(
                    [np.nan_to_num(pts)],
                    colors=[color],
                    radii=5.0,
                    labels=[f"plan {p.get('plan_id')} ({p.get('planner')})"],
                ),
            )

    def _solve(self, r: dict[str, Any]) -> None:
        rr = self._rr
        for entity, field in (("plots/solver/solve_time", "solve_s"), ("plots/solver/iterations", "iterations")):
            v = _f(r.get(field))
            if math.isfinite(v):
                self.rec.log(entity, rr.Scalars(v))

    def _event(self, e: dict[str, Any]) -> None:
        levels = {"info": "INFO", "warning": "WARN", "error": "ERROR"}
        self.rec.log(
            "events",
            self._rr.TextLog(f"[{e.get('kind')}] {e.get('text')}", level=levels.get(e.get("severity"), "INFO")),
        )

    def _config(self, c: dict[str, Any]) -> None:
        from gcs_planner.tools.replay import _circle

        rr = self._rr
        lim = (c.get("vehicle_params") or {}).get("limits") or {}
        r_soft, r_hard = _f(lim.get("station_radius")), _f(lim.get("station_radius_hard"))
        h_min, h_max = _f(lim.get("h_min")), _f(lim.get("h_max"))
        strips, colors = [], []
        for radius, color in ((r_soft, (40, 170, 40)), (r_hard, (210, 50, 50))):
            for z in (h_min, h_max):
                if math.isfinite(radius) and math.isfinite(z):
                    strips.append(_circle(radius, z))
                    colors.append(color)
        if strips:
            self.rec.log("world/station", rr.LineStrips3D(strips, colors=colors, radii=6.0), static=True)

    _handlers = {
        "/telemetry/state": _state,
        "/telemetry/location": _location,
        "/planner/plan": _plan,
        "/planner/solve": _solve,
        "/events": _event,
        "/config": _config,
    }

    def stats(self) -> dict[str, Any]:
        """The tee's counters (messages) and where the stream goes."""
        return {**self.tee.stats(), "url": self.target, "states_skipped": self.states_skipped}

    def close(self) -> None:
        """Deliver what is queued (at most 2 s), flush and end the stream."""
        self.tee.close()
        try:
            self.rec.flush(timeout_sec=self.flush_timeout_s)  # a vanished viewer: at most this long
            self.rec.disconnect()
        except Exception:  # noqa: BLE001 - a vanished viewer
            pass

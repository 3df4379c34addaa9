"""The wind the ground station measures: the vehicle's wind reports and the planner's estimate.

Autopilots report the wind they estimate at the aircraft: PX4 (and the hale vehicle) in
``WIND_COV`` of common.xml (``wind_x`` north, ``wind_y`` east, m/s the air moves towards;
``wind_alt`` m AMSL), ArduPilot in ``WIND`` of ardupilotmega.xml (``direction`` the wind blows
from, deg clockwise from north; ``speed`` m/s).  Each link keeps the reports it accepts in a
:class:`WindReports`, stamped with vehicle time (UNIX s).

Before each plan the loop (:meth:`gcs_planner.loop.PlannerLoop`) averages the reports of the
last ``LoopConfig.wind_window_s`` up to the state it plans from (:meth:`WindReports.mean`: a
boxcar that removes gusts and the estimator's noise, and depends only on the reports, so a
lockstep repeat plans from the same wind) and gives the planner :func:`measured_wind`: the
wind field the ground station was told (a profile, or calm) shifted by the difference between
the measured mean and that field at the aircraft's altitude and the mean's time.  Without a
profile this is the measured wind at every altitude, steady over the horizon (the NMPC flies
one wind a horizon, :meth:`gcs_planner.planners.NmpcPlanner.wind_at`); with one, the profile's
shape in altitude and time with its error where the aircraft is removed.
"""

from __future__ import annotations

import collections
import math
import threading
from dataclasses import dataclass
from typing import Any

import numpy as np

from sitl_aircraft.wind import MAX_WIND_MPS, WindField, speed_from

__all__ = ["WindReport", "WindReports", "MeasuredWind", "measured_wind"]

#: Reports kept per link (an hour at WIND_COV's default 1 Hz).
MAX_REPORTS = 3600


@dataclass(frozen=True)
class WindReport:
    """One wind report: vehicle time ``t`` (UNIX s), ``north`` / ``east`` (m/s, towards) at
    altitude ``h`` (m AMSL)."""

    t: float
    north: float
    east: float
    h: float


class WindReports:
    """The wind reports a link accepted, oldest first (at most :data:`MAX_REPORTS`).  Reports
    with a non-finite value or a speed above :data:`sitl_aircraft.wind.MAX_WIND_MPS` are not
    kept; the link counts those and the ones it refuses itself in ``rejected``.  Thread-safe:
    a link's reader thread adds while the loop reads."""

    def __init__(self) -> None:
        self._reports: collections.deque[WindReport] = collections.deque(maxlen=MAX_REPORTS)
        self._lock = threading.Lock()
        self.rejected = 0

    def refuse(self) -> bool:
        """Count a refused report; True when it is worth an event (the 1st, 10th, 100th, ...: a
        flood of bad reports is counted, not logged frame by frame)."""
        self.rejected += 1
        return math.log10(self.rejected).is_integer()

    def add(self, t: float, north: float, east: float, h: float) -> bool:
        """Keep a report; False when it is implausible (the caller :meth:`refuse` s it)."""
        values = (t, north, east, h)
        if not all(isinstance(v, (int, float)) and math.isfinite(v) for v in values) or (
            math.hypot(north, east) > MAX_WIND_MPS
        ):
            return False
        with self._lock:
            if self._reports and t < self._reports[-1].t:  # a restarted or rewound vehicle: start over
                self._reports.clear()
            self._reports.append(WindReport(float(t), float(north), float(east), float(h)))
        return True

    def __len__(self) -> int:
        return len(self._reports)

    @property
    def latest(self) -> WindReport | None:
        with self._lock:
            return self._reports[-1] if self._reports else None

    def mean(self, t_to: float, window_s: float) -> WindReport | None:
        """The mean of the reports with ``t_to - window_s < t <= t_to`` (time, components and
        altitude averaged); None when there is none."""
        with self._lock:
            rows = [(r.t, r.north, r.east, r.h) for r in self._reports if t_to - window_s < r.t <= t_to + 1e-6]
        if not rows:
            return None
        t, n, e, h = np.mean(np.asarray(rows, dtype=float), axis=0)
        return WindReport(float(t), float(n), float(e), float(h))


@dataclass(frozen=True)
class MeasuredWind(WindField):
    """``base`` (the wind field the ground station was told; calm if none) plus a steady
    ``north`` / ``east`` correction (m/s) from the measured wind; ``source`` its description."""

    base: WindField | None
    north: float
    east: float
    source: str

    def at(self, h: Any, t: Any) -> tuple[np.ndarray, np.ndarray]:
        shape = np.broadcast(np.asarray(h, dtype=float), np.asarray(t, dtype=float)).shape
        if self.base is None or self.base.calm:
            return np.full(shape, self.north), np.full(shape, self.east)
        n, e = self.base.at(h, t)
        return np.asarray(n) + self.north, np.asarray(e) + self.east

    def describe(self) -> str:
        return self.source

    @property
    def calm(self) -> bool:
        return (self.base is None or self.base.calm) and self.north == 0.0 and self.east == 0.0


def measured_wind(base: WindField | None, report: WindReport) -> MeasuredWind:
    """The planner's wind from a mean report (module docstring): ``base`` shifted so that it
    equals the report at the report's altitude and time."""
    if base is None or base.calm:
        dn, de = report.north, report.east
        name = "measured"
    else:
        bn, be = base.at(report.h, report.t)
        dn, de = report.north - float(bn), report.east - float(be)
        name = f"{base.describe()} corrected by the measured wind"
    speed, came_from = speed_from(report.north, report.east)
    text = f"{name}: {float(speed):.1f} m/s from {float(came_from):.0f} deg at {report.h:.0f} m"
    return MeasuredWind(base, dn, de, text)

"""The autopilot: modes, plan following, the LOITER failsafe and station-keeping monitoring.

Modes carry ArduPlane's numbers so that standard tools name them:

* ``GUIDED`` (15) -- follow the time-tagged plan with :func:`sitl_aircraft.guidance.track_controls`
  (plan controls as feed-forward plus feedback on the planned states, interpolated per physics
  step).  Without a plan covering the current time (before the first plan) it circles like
  LOITER and waits.  The vehicle starts in GUIDED, waiting, so the first valid plan is flown
  without a mode command.
* ``LOITER`` (12) -- the minimum-power orbit about the station centre at the altitude where the
  mode was entered (:meth:`sitl_aircraft.trim.TrimSolver.min_power_orbit` for that altitude,
  flown with :func:`sitl_aircraft.guidance.orbit_controls`).  Also the failsafe.
* ``INITIALISING`` (16) -- reported before the first step only.

Plans: accepted plans are scheduled by their start time.  At time t the autopilot flies the
plan with the latest ``t0 <= t``; accepting a plan drops every scheduled plan that starts at or
after its t0 (ids increase, so it supersedes them): a new plan replaces the active one
atomically at its own t0.

Failsafe (GUIDED -> LOITER, with a STATUSTEXT and ``HEARTBEAT.system_status`` CRITICAL):
the plan being flown ran out; no new plan for ``plan_timeout`` s after the newest plan's
``next_due``; the ground-station heartbeat was lost; lockstep waited longer than its grace.
The next valid plan accepted after the failsafe returns the vehicle to GUIDED at its t0.
A LOITER chosen by the operator is left alone by plans (set GUIDED to fly them).

Rate limits: the commanded thrust, angle of attack and bank move at most ``rate * dt`` per
physics step towards the guidance output (the previous command is part of the integrated
state, so the limiter is inside the compiled closed loop).

Station keeping is monitored, not enforced: leaving the station radius or the altitude band
counts a breach and is reported.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from .guidance import OrbitRef
from .layout import AUX, REFERENCE
from .params import AircraftParams
from .trajectory import Trajectory
from .trim import Trim, TrimError, TrimSolver

__all__ = [
    "MODE_LOITER",
    "MODE_GUIDED",
    "MODE_INITIALISING",
    "MODE_NAMES",
    "SETTABLE_MODES",
    "Segment",
    "Autopilot",
    "ModeError",
    "N_AUX",
]

MODE_LOITER = 12
MODE_GUIDED = 15
MODE_INITIALISING = 16
MODE_NAMES = {MODE_LOITER: "LOITER", MODE_GUIDED: "GUIDED", MODE_INITIALISING: "INITIALISING"}
SETTABLE_MODES = (MODE_LOITER, MODE_GUIDED)
N_AUX = len(AUX)  # p_solar, p_required, p_battery, p_curtailed, mu, T_cmd, alpha_cmd, bank_cmd, thrust produced


class ModeError(ValueError):
    """A mode change was refused (unknown or not settable mode)."""


class Segment(NamedTuple):
    """What to fly next: ``kind`` "track" (``refs`` (9, n), :data:`~sitl_aircraft.layout.REFERENCE`
    rows) or "orbit" (``ref``), for ``n`` steps."""

    kind: str
    n: int
    refs: np.ndarray | None
    ref: OrbitRef | None
    plan_id: int


@dataclass
class _Breach:
    radius_now: bool = False
    altitude_now: bool = False
    radius_count: int = 0
    altitude_count: int = 0


class Autopilot:
    """Mode logic, plan schedule, failsafe and station-keeping monitor (see module docstring).

    ``orbit_radius`` (m) is the LOITER circle about the station centre.  All times are vehicle
    time (UNIX s).  Methods that change the mode return STATUSTEXT events as
    ``(severity, text)`` pairs (MAV_SEVERITY numbers).
    """

    def __init__(self, params: AircraftParams, trim_solver: TrimSolver, orbit_radius: float) -> None:
        self.p = params
        self.solver = trim_solver
        self.orbit_radius = float(orbit_radius)
        self.mode = MODE_GUIDED  # waiting for the first plan: circles until one covers the time
        self.failsafe: str | None = None
        self._fs_from_guided = False
        self._fs_plan_id = 0
        self._flying_plan = False
        self._schedule: list[Trajectory] = []  # sorted by t0
        self._trims: dict[int, Trim] = {}
        self.loiter_ref: OrbitRef = self._orbit_ref(params.limits.h_min)
        self.breach = _Breach()
        self.flying_plan_id = 0

    # -- plans ------------------------------------------------------------------------------
    @property
    def newest_plan(self) -> Trajectory | None:
        """The last accepted plan (the one that sets next_due), if any."""
        return max(self._schedule, key=lambda p: p.plan_id) if self._schedule else None

    def plan_at(self, t: float) -> Trajectory | None:
        """The scheduled plan in force at ``t`` (latest t0 <= t), or None; it may have ended."""
        best = None
        for p in self._schedule:
            if p.t0 <= t + 1e-9:
                best = p
            else:
                break
        return best

    def covered(self, t: float) -> bool:
        """True when the plan in force at ``t`` has not ended."""
        p = self.plan_at(t)
        return p is not None and t < p.t_end - 1e-9

    def coverage_end(self, t: float) -> float:
        """End of the time covered without a gap from ``t`` by the schedule (``t`` if none).

        Plan i is in force on [t0_i, t0_{i+1}) and covers it up to its own t_end."""
        sched = self._schedule
        idx = [i for i, p in enumerate(sched) if p.t0 <= t + 1e-9]
        if not idx:
            return t
        i = idx[-1]
        while True:
            p = sched[i]
            if i + 1 < len(sched) and sched[i + 1].t0 <= p.t_end + 1e-9:
                i += 1
                continue
            return max(t, p.t_end)

    def accept(self, plan: Trajectory, t: float) -> None:
        """Schedule a validated plan; it supersedes every scheduled plan starting at or after
        its t0 and plans that ended before ``t`` are forgotten."""
        before = [p for p in self._schedule if p.t0 < plan.t0 - 1e-9 and p.t_end > t]
        # of those, the plan in force now and the ones still to start remain scheduled
        current = self.plan_at(t)
        keep = [p for p in before if p is current or p.t0 > t + 1e-9]
        self._schedule = sorted(keep + [plan], key=lambda p: p.t0)

    # -- modes ------------------------------------------------------------------------------
    def set_mode(self, mode: int, h: float) -> list[tuple[int, str]]:
        """Operator mode change (SET_MODE / DO_SET_MODE).  Clears a failsafe.  Raises ModeError."""
        if mode not in SETTABLE_MODES:
            raise ModeError(f"mode {mode} not supported (GUIDED 15, LOITER 12)")
        events = []
        if mode != self.mode or self.failsafe is not None:
            events.append((6, f"Mode {MODE_NAMES[mode]}"))
        self.mode = mode
        self.failsafe = None
        self._fs_from_guided = False
        self._flying_plan = False
        self.loiter_ref = self._orbit_ref(h)
        return events

    def enter_failsafe(self, reason: str, h: float) -> list[tuple[int, str]]:
        """Switch to the LOITER failsafe (if not in one already) and say why."""
        if self.failsafe is not None:
            return []
        newest = self.newest_plan
        self._fs_plan_id = newest.plan_id if newest else 0
        self.failsafe = reason
        self._fs_from_guided = self.mode == MODE_GUIDED
        events = [(2, f"Failsafe: {reason}")]
        if self.mode != MODE_LOITER:
            self.mode = MODE_LOITER
            self.loiter_ref = self._orbit_ref(h)
            events.append((2, "Mode LOITER (failsafe)"))
        self._flying_plan = False
        return events

    def update(self, t: float, h: float, *, gcs_lost: bool, plan_timeout: float) -> list[tuple[int, str]]:
        """Mode transitions due at time ``t`` (altitude ``h``): failsafes and the return to
        GUIDED.  Call before flying each segment."""
        ev: list[tuple[int, str]] = []
        covering = self.covered(t)
        newest = self.newest_plan
        if self.failsafe is None:
            if gcs_lost:
                ev += self.enter_failsafe("GCS heartbeat lost", h)
            elif self.mode == MODE_GUIDED and self._flying_plan and not covering:
                ev += self.enter_failsafe("plan ran out", h)
            elif self.mode == MODE_GUIDED and newest is not None and t > newest.next_due + plan_timeout + 1e-9:
                ev += self.enter_failsafe(f"no new plan {plan_timeout:.0f} s after it was due", h)
        else:
            if self._fs_from_guided:
                p = self.plan_at(t)
                if covering and p is not None and p.plan_id > self._fs_plan_id and not gcs_lost:
                    self.failsafe = None
                    self._fs_from_guided = False
                    self.mode = MODE_GUIDED
                    ev.append((5, f"Mode GUIDED: plan {p.plan_id} valid, failsafe cleared"))
            elif not gcs_lost and self.failsafe == "GCS heartbeat lost":
                self.failsafe = None
                ev.append((5, "GCS heartbeat regained"))
        return ev

    def segment(self, t: float, n_max: int, dt: float, plan_timeout: float) -> Segment:
        """The next stretch to fly from ``t``: at most ``n_max`` steps of ``dt``, ending at the
        next time the autopilot must decide again (plan run-out, plan deadline, a plan start)."""
        tracking = self.mode == MODE_GUIDED and self.failsafe is None and self.covered(t)
        if tracking:
            end = self.coverage_end(t)
            newest = self.newest_plan
            if newest is not None:
                end = min(end, newest.next_due + plan_timeout)
            n = max(1, min(n_max, int(math.ceil((end - t) / dt - 1e-9))))
            ts = t + dt * np.arange(n)
            refs = np.empty((len(REFERENCE), n))
            for p in self._schedule:  # sorted by t0: later plans overwrite from their t0 on
                mask = ts >= p.t0 - 1e-9
                if mask.any():
                    refs[:, mask] = p.references(ts[mask])
            self._flying_plan = True
            p_now = self.plan_at(t)
            self.flying_plan_id = p_now.plan_id if p_now else 0
            return Segment("track", n, refs, None, self.flying_plan_id)
        self.flying_plan_id = 0
        n = n_max
        waiting = self.mode == MODE_GUIDED or (self.failsafe is not None and self._fs_from_guided)
        if waiting:
            starts = [p.t0 for p in self._schedule if p.t0 > t + 1e-9]
            if starts:
                n = max(1, min(n, int(math.ceil((min(starts) - t) / dt - 1e-9))))
        return Segment("orbit", n, None, self.loiter_ref, 0)

    # -- station keeping --------------------------------------------------------------------
    def monitor(
        self, x: np.ndarray, y: np.ndarray, h: np.ndarray, radius: float, alt_min: float, alt_max: float
    ) -> list[tuple[int, str]]:
        """Count breaches over a flown segment (arrays of the states after each step)."""
        ev: list[tuple[int, str]] = []
        b = self.breach
        r = np.hypot(x, y)
        out_r = r > radius
        out_h = (h < alt_min) | (h > alt_max)
        for arr, attr, cnt, what in (
            (out_r, "radius_now", "radius_count", "station radius"),
            (out_h, "altitude_now", "altitude_count", "altitude band"),
        ):
            prev = getattr(b, attr)
            seq = np.concatenate(([prev], arr))
            rising = int(np.count_nonzero(seq[1:] & ~seq[:-1]))
            falling = int(np.count_nonzero(~seq[1:] & seq[:-1]))
            if rising:
                setattr(b, cnt, getattr(b, cnt) + rising)
                if what == "station radius":
                    ev.append((4, f"Breach: outside station radius {radius:.0f} m (r={float(r[arr][0]):.0f} m)"))
                else:
                    ev.append(
                        (4, f"Breach: altitude {float(h[arr][0]):.0f} m outside [{alt_min:.0f}, {alt_max:.0f}] m")
                    )
            elif falling and not arr[-1]:
                ev.append((6, f"Back inside the {what}"))
            setattr(b, attr, bool(arr[-1]))
        return ev

    # -- loiter -----------------------------------------------------------------------------
    def _orbit_ref(self, h: float) -> OrbitRef:
        lim = self.p.limits
        hh = int(round(min(max(h, 1000.0), lim.h_max)))
        tr = self._trims.get(hh)
        if tr is None:
            try:
                tr = self.solver.min_power_orbit(h=float(hh), radius=self.orbit_radius)
            except TrimError:
                tr = self.solver.min_power_orbit(radius=self.orbit_radius)
            self._trims[hh] = tr
        return OrbitRef(tr.V, 0.0, float(hh), 1.0, self.orbit_radius, tr.thrust, tr.alpha, tr.bank)

"""The simulated vehicle: the loop that composes physics, autopilot, clock, telemetry and the
MAVLink service on one :class:`~sitl_aircraft.link.Link`.

Each turn of :meth:`Vehicle.run`: handle the frames waiting, let the autopilot decide (modes,
failsafes), ask the pacer how many steps may be flown now, then fly them as one segment
(:mod:`.physics`) and send its telemetry (:mod:`.telemetry`); with nothing to fly, idle
(lockstep hold, or wait for the paced clock) while listening (:mod:`.clock`, :mod:`.service`).
"""

from __future__ import annotations

import dataclasses
import math
import threading
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from .. import __version__
from ..autopilot import MODE_GUIDED, MODE_INITIALISING, MODE_NAMES, Autopilot
from ..layout import AUGMENTED
from ..link import Link
from ..params import ConfigError
from ..plan import PlanAssembler
from ..signals import StopFlag
from .clock import Clock, MonotonicClock, Pacer, WallClock
from .config import VehicleConfig
from .physics import Physics, VehicleModel
from .service import MavlinkService, ParamTable
from .stats import VehicleStats
from .telemetry import Telemetry

__all__ = ["Vehicle", "RunSummary"]


@dataclass(frozen=True)
class RunSummary:
    """What a :meth:`Vehicle.run` did: vehicle seconds, wall and CPU seconds, frames, counters."""

    sim_seconds: float
    wall_seconds: float
    cpu_seconds: float
    steps: int
    frames_sent: int
    final_state: tuple[float, ...]
    mode: str
    stats: dict[str, Any]
    link: dict[str, Any]

    @property
    def real_time_factor(self) -> float:
        return self.sim_seconds / max(self.wall_seconds, 1e-9)


class Vehicle:
    """The simulated aircraft on a :class:`~sitl_aircraft.link.Link` (see module docstring).

    ``start`` UNIX s of vehicle time at the first step (dawn of a season), ``hours`` the
    vehicle time to fly, ``clock`` the pacing, ``wall_clock`` the wall time it is paced
    against (default the real monotonic clock; tests pass a
    :class:`~sitl_aircraft.vehicle.clock.ManualClock`).  Wind, gusts and sensor noise come
    from ``cfg.disturbances``.  Test hook: ``record`` (keep every step's augmented state and aux row,
    :meth:`trajectory`).  Call :meth:`run` (blocking; stop it from another thread with the
    ``stop`` event).
    """

    def __init__(
        self,
        cfg: VehicleConfig,
        link: Link,
        *,
        start: float,
        clock: Clock,
        hours: float = 24.0,
        sysid: int = 1,
        model: VehicleModel | None = None,
        record: bool = False,
        wall_clock: WallClock | None = None,
    ) -> None:
        if not (0.0 < hours <= 240.0):
            raise ConfigError(f"hours = {hours} out of range (0, 240]")
        if not (1 <= sysid <= 255):
            raise ConfigError(f"sysid = {sysid} out of range [1, 255]")
        self.cfg = cfg
        self.link = link
        self.clock = clock
        self.sysid = sysid
        self.wall = wall_clock if wall_clock is not None else MonotonicClock()
        self.model = model if model is not None else VehicleModel(cfg, None)
        p = self.p = self.model.params
        self.dt = cfg.dt
        self.t_start = float(start)
        self.n_steps = int(round(hours * 3600.0 / self.dt))
        disturbances = cfg.disturbances
        self.physics = Physics(self.model, self.t_start, self.n_steps, disturbances=disturbances, record=record)
        self.ap = Autopilot(p, self.model.solver, cfg.autopilot.orbit_radius or p.limits.station_radius)
        self.stats = VehicleStats()
        self.pacer = Pacer(clock, self.wall, self.dt, cfg.lockstep.failsafe_speedup)
        self.telemetry = Telemetry(
            p,
            link,
            sysid=sysid,
            physics=self.physics,
            ap=self.ap,
            pacer=self.pacer,
            stats=self.stats,
            wall=self.wall,
            disturbances=disturbances,
        )
        self.params = ParamTable(cfg, p, self.telemetry.use_params)
        self.service = MavlinkService(
            cfg,
            link,
            sysid=sysid,
            params=p,
            ap=self.ap,
            physics=self.physics,
            pacer=self.pacer,
            telemetry=self.telemetry,
            param_table=self.params,
            stats=self.stats,
            wall=self.wall,
        )

    # -- public state -----------------------------------------------------------------------
    @property
    def k(self) -> int:
        """Physics steps done."""
        return self.physics.k

    @property
    def t(self) -> float:
        """Vehicle time now, UNIX s."""
        return self.physics.t

    @property
    def xa(self) -> np.ndarray:
        """The augmented state now (:data:`~sitl_aircraft.layout.AUGMENTED`: x, y, h, V, gamma,
        psi, E, T_cmd, alpha_cmd, bank_cmd)."""
        return self.physics.xa

    @property
    def state(self) -> np.ndarray:
        """(x, y, h, V, gamma, psi, E) now, SI."""
        return self.physics.xa[AUGMENTED.state].copy()  # type: ignore[attr-defined]

    @property
    def mode_name(self) -> str:
        return MODE_NAMES[self.ap.mode]

    @property
    def param_values(self) -> dict[str, float]:
        """The MAVLink parameters by name (read; change them with :meth:`set_param`)."""
        return self.params.values

    @property
    def assembler(self) -> PlanAssembler:
        return self.service.assembler

    def set_param(self, name: str, value: float) -> tuple[bool, str]:
        """Set a parameter; (accepted, reason) (see :meth:`ParamTable.set`)."""
        return self.params.set(name, value)

    def trajectory(self) -> tuple[np.ndarray, np.ndarray]:
        """With ``record``: the (n, 10) augmented states after each step and (n, 9) aux rows."""
        return self.physics.trajectory()

    # -- the loop ---------------------------------------------------------------------------
    def run(self, stop: threading.Event | StopFlag | None = None) -> RunSummary:
        """Fly until ``hours`` of vehicle time have passed or ``stop`` is set (read once per step;
        ``sitl-aircraft`` hands it a :class:`~sitl_aircraft.signals.StopFlag` its signal handlers set)."""
        wall0, cpu0 = time.perf_counter(), time.process_time()
        self.pacer.start(self.k)
        self.telemetry.heartbeat(MODE_INITIALISING)
        self.telemetry.text(6, f"HALE SITL {__version__} sysid {self.sysid}, {self.p.name}, clock {self.clock.kind}")
        k0 = self.k
        while self.k < self.n_steps:
            if stop is not None and stop.is_set():
                break
            self.service.poll(0.0)
            self._decide()
            n = self.pacer.allowed_steps(self.k, self.n_steps - self.k, self._hold_steps)
            if n <= 0:
                self._idle()
                continue
            self.pacer.holding = False
            self._fly(n)
        self.service.poll(0.0)
        wall = time.perf_counter() - wall0
        return RunSummary(
            sim_seconds=(self.k - k0) * self.dt,
            wall_seconds=wall,
            cpu_seconds=time.process_time() - cpu0,
            steps=self.k - k0,
            frames_sent=self.link.stats.tx_frames,
            final_state=tuple(float(v) for v in self.xa[AUGMENTED.state]),  # type: ignore[attr-defined]
            mode=self.mode_name,
            stats=dataclasses.asdict(self.stats),
            link=dict(dataclasses.asdict(self.link.stats)),
        )

    def _decide(self) -> None:
        ev = self.ap.update(
            self.t,
            float(self.xa[AUGMENTED.h]),
            gcs_lost=self.service.gcs_lost(),
            plan_timeout=self.params["FS_PLAN_TMO"],
        )
        self.telemetry.events(ev)

    def _hold_steps(self) -> int:
        """Lockstep: whole steps from now to the hold (the newest plan's next_due, or the
        coverage of the plans less LS_LOOKAHEAD)."""
        ap, t = self.ap, self.t
        h = t
        if ap.mode == MODE_GUIDED and ap.failsafe is None and ap.covered(t):
            newest = ap.newest_plan
            h = ap.coverage_end(t) - self.params["LS_LOOKAHEAD"]
            if newest is not None:
                h = min(h, newest.next_due)
            h = max(h, t)
        return int(math.floor((h - t) / self.dt + 1e-9))

    def _idle(self) -> None:
        """Nothing to fly now: wait for datagrams (and run the lockstep hold)."""
        step = self.pacer.idle(self.k, self.params["LS_GRACE"])
        if step.send_hold:
            self.telemetry.hold()
        if step.grace_out:
            self.telemetry.events(
                self.ap.enter_failsafe("lockstep: no plan within the grace", float(self.xa[AUGMENTED.h]))
            )
            self.pacer.fall_back(self.k)
            return
        self.service.poll(step.wait)

    def _fly(self, n_max: int) -> None:
        seg = self.ap.segment(self.t, n_max, self.dt, self.params["FS_PLAN_TMO"])
        flown = self.physics.fly(seg)
        if flown.battery_text is not None:
            self.telemetry.text(*flown.battery_text)
        self.telemetry.events(self.physics.breaches(self.ap, flown, *self.params.fence_limits()))
        self.telemetry.segment(flown)

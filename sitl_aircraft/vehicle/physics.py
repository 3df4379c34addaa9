"""Physics stepping: the truth model integrated in segments, wind, battery and breaches.

One compiled closed loop per mode (:class:`sitl_aircraft.integrator.ClosedLoop`), called for
whole segments (up to 600 steps) between decisions of the autopilot.  The augmented state is
:data:`~sitl_aircraft.layout.AUGMENTED` (x, y, h, V, gamma, psi, E, T_cmd, alpha_cmd,
bank_cmd): the truth state plus the rate-limited commands; each step also gives an aux row,
:data:`~sitl_aircraft.layout.AUX` (p_solar, p_required, p_battery, p_curtailed, mu, T_cmd,
alpha_cmd, bank_cmd, thrust produced).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..autopilot import Autopilot, Segment
from ..integrator import ClosedLoop, RateLimits
from ..layout import AUGMENTED, AUX
from ..params import AircraftParams, load_params
from ..sun import SunTable
from ..trim import Trim, TrimSolver, initial_state
from ..wind import parse_wind
from .config import VehicleConfig
from .disturbances import CALM, Disturbances

__all__ = ["VehicleModel", "Physics", "Flown", "augmented_state", "trim_aux", "battery_change", "monitor_segment"]

#: Steps of one piece of a segment flown in an altitude-varying wind (the wind is taken at the
#: piece's starting altitude: at most 5 deg of climb, about 170 m in 60 s).
WIND_PIECE_STEPS = 60
#: Battery energy (J) at or below which the battery counts as empty.
BATTERY_EMPTY_J = 1.0


def augmented_state(x: np.ndarray, trim: Trim) -> np.ndarray:
    """The augmented state of the state ``x`` (:data:`~sitl_aircraft.layout.STATE`) with the
    trim's controls as the last commands."""
    xa = np.empty(len(AUGMENTED))
    xa[AUGMENTED.state] = x  # type: ignore[attr-defined]
    xa[AUGMENTED.T_cmd], xa[AUGMENTED.alpha_cmd], xa[AUGMENTED.bank_cmd] = trim.thrust, trim.alpha, trim.bank
    return xa


def trim_aux(trim: Trim) -> np.ndarray:
    """The aux row before the first step: the trim's power and commands, thrust produced."""
    aux = np.zeros(len(AUX))
    aux[AUX.p_required] = trim.power
    aux[AUX.T_cmd], aux[AUX.alpha_cmd], aux[AUX.bank_cmd] = trim.thrust, trim.alpha, trim.bank
    aux[AUX.thrust] = trim.thrust
    return aux


def battery_change(xs: np.ndarray, was_empty: bool) -> tuple[bool, tuple[int, str] | None]:
    """Battery empty after the flown augmented states ``xs`` (columns), and the STATUSTEXT
    (severity, text) of a change from ``was_empty``, if any."""
    empty = xs[AUGMENTED.E] <= BATTERY_EMPTY_J
    if empty.any() and not was_empty:
        return True, (1, "Battery empty: no thrust, gliding")
    if was_empty and not empty[-1]:
        return False, (5, "Battery charging again")
    return was_empty, None


def monitor_segment(
    ap: Autopilot, xs: np.ndarray, radius: float, alt_min: float, alt_max: float
) -> list[tuple[int, str]]:
    """Station-keeping breaches over the flown augmented states ``xs`` (columns), counted by
    the autopilot's monitor."""
    return ap.monitor(xs[AUGMENTED.x], xs[AUGMENTED.y], xs[AUGMENTED.h], radius, alt_min, alt_max)


def start_state(cfg: VehicleConfig, p: AircraftParams, solver: TrimSolver, trim0: Trim) -> tuple[np.ndarray, Trim]:
    """The vehicle's first state (x, y, h, V, gamma, psi, E), SI, and the trim whose controls
    are the first commands, as ``cfg.start`` says (:class:`~sitl_aircraft.vehicle.config.StartConfig`):
    Table 10's dawn orbit (``trim0``), or over the origin at h_min + altitude (at most h_max)
    with the given heading, in the least-power level flight there (at ``speed`` if set; the
    circle of the station radius)."""
    st = cfg.start
    if st.position != "origin":
        return initial_state(p, solver), trim0
    h = min(p.limits.h_min + st.altitude, p.limits.h_max)
    tr = solver.solve(h, p.limits.station_radius, V=st.speed or None, guess=trim0)
    x = np.array([0.0, 0.0, h, tr.V, 0.0, math.radians(st.heading_deg), p.battery.initial_energy])
    return x, tr


class VehicleModel:
    """The compiled pieces of a vehicle (aircraft parameters, trim solver, closed loops),
    built once and reusable by several vehicles (tests, benchmarks)."""

    def __init__(self, cfg: VehicleConfig, params: AircraftParams | None = None) -> None:
        self.cfg = cfg
        self.params = params if params is not None else load_params(cfg.aircraft)
        a = cfg.autopilot
        self.rates = RateLimits(a.thrust_rate, math.radians(a.alpha_rate_deg), math.radians(a.bank_rate_deg))
        self.solver = TrimSolver(self.params)
        self.trim0 = self.solver.min_power_orbit()
        self.loop = ClosedLoop(self.params, cfg.dt, self.rates)
        self._suns: dict[tuple[float, float], SunTable] = {}

    def sun_columns(self, t_start: float, n: int) -> Any:
        """(5, n) casadi DM of the sun at the step starts t_start + k dt."""
        import casadi as ca

        dt = self.cfg.dt
        key = (t_start, n)
        table = self._suns.get(key)
        if table is None:
            table = SunTable.of_days(self.params.site, self.params.solar, t_start - 600.0, t_start + n * dt + 600.0)
            self._suns = {key: table}
        s = table.sample(t_start + dt * np.arange(n))
        return ca.DM(np.vstack(list(s)))


@dataclass(frozen=True)
class Flown:
    """A flown segment: ``k`` steps done before it, the (10, n) augmented states
    (:data:`~sitl_aircraft.layout.AUGMENTED`) and (9, n) aux rows (:data:`~sitl_aircraft.layout.AUX`)
    after each step, the state before it (``prev``), the (2, n) wind and the STATUSTEXT
    (severity, text) of a battery change, if any."""

    k: int
    xs: np.ndarray
    aux: np.ndarray
    prev: np.ndarray
    wind: np.ndarray
    battery_text: tuple[int, str] | None

    @property
    def n(self) -> int:
        return int(self.xs.shape[1])


class Physics:
    """The truth state of one vehicle run from ``t_start`` (UNIX s) for ``n_steps`` steps.

    ``record`` keeps every step's augmented state and aux row (:meth:`trajectory`)."""

    def __init__(
        self,
        model: VehicleModel,
        t_start: float,
        n_steps: int,
        *,
        disturbances: Disturbances = CALM,
        record: bool = False,
    ) -> None:
        self.model = model
        self.dt = model.cfg.dt
        self.t_start = float(t_start)
        self.n_steps = int(n_steps)
        self.k = 0
        self.disturbances = disturbances
        p = model.params
        self._sun = model.sun_columns(self.t_start, self.n_steps)
        x0, tr = start_state(model.cfg, p, model.solver, model.trim0)
        self.xa = augmented_state(x0, tr)
        self.aux_last = trim_aux(tr)
        self.battery_empty = False
        self._field = parse_wind(
            disturbances.wind, site=p.site, t_start=self.t_start, t_end=self.t_start + self.n_steps * self.dt
        )
        self._gust_rng = np.random.default_rng(int(disturbances.seed))
        self._gust = np.zeros(2)
        self._record = record
        self._rec_x: list[np.ndarray] = []
        self._rec_aux: list[np.ndarray] = []

    @property
    def t(self) -> float:
        """Vehicle time now, UNIX s."""
        return self.t_start + self.k * self.dt

    def trajectory(self) -> tuple[np.ndarray, np.ndarray]:
        """With ``record``: the (n, 10) augmented states after each step and (n, 9) aux rows."""
        if not self._rec_x:
            return np.empty((0, len(AUGMENTED))), np.empty((0, len(AUX)))
        return np.hstack(self._rec_x).T, np.hstack(self._rec_aux).T

    def wind(self, n: int) -> np.ndarray:
        """(2, n) wind (north, east) of the next ``n`` steps: the wind field at the altitude the
        segment starts at and each step's time, plus the steady wind, plus gusts."""
        fi = self.disturbances
        w = np.empty((2, n))
        w[0], w[1] = fi.wind_north, fi.wind_east
        if not self._field.calm:
            t = self.t + self.dt * (np.arange(n) + 0.5)
            wn, we = self._field.at(np.full(n, self.xa[AUGMENTED.h]), t)
            w[0] += wn
            w[1] += we
        if fi.gust_std > 0.0:
            a = math.exp(-self.dt / fi.gust_tau)
            b = math.sqrt(1.0 - a * a) * fi.gust_std
            draws = self._gust_rng.standard_normal((n, 2))
            g = self._gust
            for j in range(n):
                g = a * g + b * draws[j]
                w[:, j] += g
            self._gust = g
        return w

    def fly(self, seg: Segment) -> Flown:
        """Integrate the segment ``seg`` (from the autopilot) and advance the clock.  With a
        wind field that varies in altitude, a segment is flown in pieces of at most
        :data:`WIND_PIECE_STEPS` steps, each with the wind at its starting altitude."""
        if not self._field.calm and seg.n > WIND_PIECE_STEPS:
            parts = []
            for j in range(0, seg.n, WIND_PIECE_STEPS):
                m = min(WIND_PIECE_STEPS, seg.n - j)
                refs = None if seg.refs is None else seg.refs[:, j : j + m]
                parts.append(self.fly(seg._replace(n=m, refs=refs)))
            first = parts[0]
            return Flown(
                first.k,
                np.hstack([q.xs for q in parts]),
                np.hstack([q.aux for q in parts]),
                first.prev,
                np.hstack([q.wind for q in parts]),
                next((q.battery_text for q in parts if q.battery_text is not None), None),
            )
        n, k = seg.n, self.k
        sun = self._sun[:, k : k + n]
        wind = self.wind(n)
        if seg.kind == "track":
            xs, aux = self.model.loop.track(self.xa, seg.refs, sun, wind)
        else:
            xs, aux = self.model.loop.orbit(self.xa, seg.ref, sun, wind)
        if self._record:
            self._rec_x.append(xs)
            self._rec_aux.append(aux)
        prev = self.xa
        self.xa = xs[:, -1].copy()
        self.aux_last = aux[:, -1].copy()
        self.battery_empty, text = battery_change(xs, self.battery_empty)
        self.k = k + n
        return Flown(k, xs, aux, prev, wind, text)

    @staticmethod
    def breaches(ap: Autopilot, flown: Flown, radius: float, alt_min: float, alt_max: float) -> list[tuple[int, str]]:
        """Station-keeping breaches over a flown segment (counted by the autopilot's monitor)."""
        return monitor_segment(ap, flown.xs, radius, alt_min, alt_max)

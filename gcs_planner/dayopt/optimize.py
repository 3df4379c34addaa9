"""The whole-day optimum, coarse to fine: :func:`optimize_day`.

Each grid (default 32 s, then 16 s, then 8 s nodes) is one :class:`~gcs_planner.dayopt.nlp.DayNlp`
solved from the previous grid's solution interpolated onto it; the coarsest starts from a
flown day (:class:`~gcs_planner.dayopt.guess.DaySeed`, e.g. the NMPC's closed loop on the
truth) or from the state machine's 1 s day (:func:`~gcs_planner.dayopt.guess.baseline_guess`).  The finest
solution is the answer (:class:`DayOptimum`); :func:`~gcs_planner.dayopt.resim.resimulate`
flies it with the vehicle's autopilot on the truth.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any, Sequence

import numpy as np

from gcs_planner.errors import InputError
from gcs_planner.nmpc.config import NmpcConfig
from sitl_aircraft.layout import STATE
from sitl_aircraft.mission import Station
from sitl_aircraft.model import dynamics
from sitl_aircraft.params import AircraftParams
from sitl_aircraft.sun import SunTable
from sitl_aircraft.trajectory import Trajectory
from sitl_aircraft.trim import TrimSolver
from sitl_aircraft.wind import WindField

from .guess import DaySeed, baseline_guess, interpolate_guess, seed_guess
from .nlp import BLOCK_X, DayNlp, GridSolution

__all__ = ["DEFAULT_GRIDS", "MAX_HOURS", "SEEDED_GRIDS", "DayOptError", "DayOptimum", "check_span", "optimize_day"]

#: Node steps of the coarse-to-fine sequence from the baseline, s.
DEFAULT_GRIDS = (32.0, 16.0, 8.0)
#: From a flown day (a :class:`~gcs_planner.dayopt.guess.DaySeed`): the finest grid alone, s.
SEEDED_GRIDS = (8.0,)
#: IPOPT on the coarser grids (their solutions only seed the next grid: loose, capped) and on
#: the finest one (from an interpolated solution: a small barrier to start, acceptable once the
#: scaled error stays below 1e-3 for 5 iterations: the long tails of tiny steps change the end
#: energy by under 0.01 %).
COARSE_IPOPT = {"mu_init": 0.1, "tol": 1e-4, "acceptable_tol": 1e-2, "acceptable_iter": 3, "max_iter": 300}
FINE_IPOPT = {"mu_init": 1e-3, "tol": 1e-5, "acceptable_tol": 1e-3, "acceptable_iter": 5, "max_iter": 1500}
#: The regulariser's homotopy: after the finest grid at ``move_weight``, the same NLP again with
#: this move weight, warm-started from that solution and its multipliers.
FINAL_MOVE_WEIGHT = 1e-3
#: A grid is solved again when its solution's altitudes move a node's wind by more than this, m/s.
WIND_REFINE_MPS = 0.5
#: The longest span, h.
MAX_HOURS = 48.0


class DayOptError(InputError, ValueError):
    """A day optimisation that cannot be set up (bad span, grid or start state)."""


@dataclass
class DayOptimum:
    """The solution on the finest grid and what it took: one :class:`GridSolution` per grid."""

    params: AircraftParams
    station: Station
    transcription: str
    objective: str
    grids: list[GridSolution]
    sun: SunTable
    u_prev: np.ndarray
    resim: dict[str, Any] | None = None
    wall_s: float = 0.0
    extra: dict[str, Any] = field(default_factory=dict)
    wind: WindField | None = None  # the wind the day flew in (None: still air)

    @property
    def final(self) -> GridSolution:
        """The answer: the last solve on the finest grid that succeeded (a homotopy re-solve
        that did not converge leaves the solution it started from), else the last solve."""
        fine = [g for g in self.grids if g.dt == self.grids[-1].dt and g.success]
        return fine[-1] if fine else self.grids[-1]

    @property
    def t(self) -> np.ndarray:
        return self.final.times

    @property
    def states(self) -> np.ndarray:
        return self.final.states

    @property
    def controls(self) -> np.ndarray:
        return self.final.controls

    @property
    def total_energy(self) -> np.ndarray:
        p = self.params
        return dynamics.total_energy(self.states[:, STATE.E], self.states[:, STATE.h], p.limits.h_min, p)

    def trajectory(self) -> Trajectory:
        """The solution as a plan (states at the nodes, controls held on each step)."""
        return Trajectory(t0=float(self.t[0]), dt=self.final.dt, states=self.states, controls=self.controls)

    def summary(self) -> dict[str, Any]:
        """The ``--json`` keys (times in hours from the start)."""
        t, st = self.t, self.states
        th = (t - t[0]) / 3600.0
        cap = self.params.battery.capacity
        full = np.nonzero(st[:, STATE.E] >= cap * (1.0 - 1e-4))[0]
        k_peak = int(np.argmax(st[:, STATE.h]))
        f = self.final
        return {
            "transcription": self.transcription,
            "objective": self.objective,
            "wind": "calm" if self.wind is None else self.wind.describe(),
            "t_start_utc": _iso(float(t[0])),
            "hours": float(th[-1]),
            "node_s": f.dt,
            "E_start_MJ": float(st[0, STATE.E] / 1e6),
            "E_end_MJ": float(st[-1, STATE.E] / 1e6),
            "TE_end_MJ": float(self.total_energy[-1] / 1e6),
            "t_full_from_h": float(th[full[0]]) if full.size else None,
            "t_full_to_h": float(th[full[-1]]) if full.size else None,
            "h_peak_m": float(st[k_peak, STATE.h]),
            "t_peak_h": float(th[k_peak]),
            "V_min_mps": float(st[:, STATE.V].min()),
            "V_max_mps": float(st[:, STATE.V].max()),
            "r_max_m": float(np.hypot(st[:, STATE.x], st[:, STATE.y]).max()),
            "n_var": f.n_var,
            "solve_s": float(sum(g.solve_s for g in self.grids)),
            "build_s": float(sum(g.build_s for g in self.grids)),
            "status": f.status,
            "success": bool(f.success),
            "grids": [
                {
                    "node_s": g.dt,
                    "move_weight": g.move_weight,
                    "n_var": g.n_var,
                    "iterations": g.iterations,
                    "solve_s": g.solve_s,
                    "status": g.status,
                    "E_end_MJ": float(g.states[-1, STATE.E] / 1e6),
                }
                for g in self.grids
            ],
            "resim_E_end_MJ": None if self.resim is None else self.resim["E_end_MJ"],
            "resim": self.resim,
            "wall_s": self.wall_s,
        }


def _log(log: Any, sol: GridSolution) -> None:
    if log is not None:
        log(
            f"  {sol.dt:4.0f} s nodes, move weight {sol.move_weight:g}: {sol.n_var} variables, built in "
            f"{sol.build_s:.1f} s, {sol.iterations} iterations in {sol.solve_s:.1f} s, {sol.status}, E_end "
            f"{sol.states[-1, STATE.E] / 1e6:.3f} MJ"
        )


def _iso(t: float) -> str:
    import datetime as dt

    return dt.datetime.fromtimestamp(round(t), dt.timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ")


def check_span(
    params: AircraftParams, x0: np.ndarray, hours: float, grids: Sequence[float]
) -> tuple[np.ndarray, list[float]]:
    """The start state (7) and the grid steps, s, checked (:class:`DayOptError` otherwise)."""
    x = np.asarray(x0, dtype=float).reshape(-1)
    if x.shape != (len(STATE),) or not np.all(np.isfinite(x)):
        raise DayOptError(f"the start state must be {len(STATE)} finite numbers ({', '.join(STATE)})")
    if not (0.0 <= x[STATE.E] <= params.battery.capacity * 1.0001):
        raise DayOptError(
            f"battery energy {x[STATE.E] / 1e6:.3f} MJ is outside [0, {params.battery.capacity / 1e6:.3f}] MJ"
        )
    if not (math.isfinite(hours) and 0.0 < hours <= MAX_HOURS):
        raise DayOptError(f"--hours {hours!r} is out of range (0, {MAX_HOURS:g}]")
    gs = [float(g) for g in grids]
    if not gs or any(not (math.isfinite(g) and 1.0 <= g <= 600.0 and abs(g - round(g)) < 1e-9) for g in gs):
        raise DayOptError(f"grid steps must be whole seconds in [1, 600], got {list(grids)}")
    for g in gs:
        if abs(gs[0] / g - round(gs[0] / g)) > 1e-9:
            raise DayOptError(f"grid step {g:g} s does not divide the first grid's {gs[0]:g} s")
        if hours * 3600.0 / gs[0] < 2:
            raise DayOptError(f"--hours {hours:g} is shorter than two steps of {gs[0]:g} s")
    return x, gs


def optimize_day(
    params: AircraftParams,
    station: Station,
    t0: float,
    x0: np.ndarray,
    *,
    hours: float = 24.0,
    transcription: str = "implicit-euler",
    objective: str = "battery",
    grids: Sequence[float] = DEFAULT_GRIDS,
    u_prev: np.ndarray | None = None,
    config: NmpcConfig | None = None,
    move_weight: float = 0.01,
    final_move_weight: float | None = FINAL_MOVE_WEIGHT,
    guess_kind: str = "state-machine",
    seed: DaySeed | None = None,
    ipopt: dict[str, Any] | None = None,
    log: Any = None,
    wind: WindField | None = None,
) -> DayOptimum:
    """Maximise the battery (or total) energy at ``t0 + hours`` from state ``x0`` at UNIX ``t0``
    on ``station``, solving on each grid of ``grids`` in turn.  ``u_prev``: the guidance
    controls flown before ``t0`` (None: unknown, the first step's moves are free).  ``seed``:
    the flown day the first grid starts from (None: the ``guess_kind`` baseline).
    ``final_move_weight``: smaller than ``move_weight``, the finest grid is solved once more
    with it (None: not).  ``log``: called with a line per solve.  ``wind``: the wind field the
    day flies in (None or calm: still air): each node's wind is the field at the node's time
    and the altitude the grid's guess has there; when the solution's altitudes change a node's
    wind by more than :data:`WIND_REFINE_MPS`, the grid is solved once more from its solution
    with the winds at its altitudes (:func:`_node_winds`)."""
    tic = time.perf_counter()
    x0, gs = check_span(params, x0, hours, grids)
    cfg = (config or NmpcConfig()).replace(transcription=transcription)
    span = round(hours * 3600.0 / gs[0]) * gs[0]  # whole steps of the coarsest grid
    sun = SunTable.of_days(params.site, params.solar, t0 - 600.0, t0 + span + 1200.0)
    free = u_prev is None
    if u_prev is None:
        tr = TrimSolver(params).min_power_orbit()
        u_prev = np.array([tr.thrust, tr.alpha, tr.bank])
    u_prev = np.asarray(u_prev, float)[:3]
    # the start inside the bounds (the truth a metre below h_min), as the NMPC does
    lim = params.limits
    x0 = x0.copy()
    x0[STATE.h] = min(max(x0[STATE.h], lim.h_min), lim.h_max)
    x0[STATE.gamma] = min(max(x0[STATE.gamma], -lim.gamma_max), lim.gamma_max)
    x0[STATE.E] = min(max(x0[STATE.E], 0.0), params.battery.capacity)
    sols: list[GridSolution] = []
    for i, dt in enumerate(gs):
        n = int(round(span / dt))
        base = dict(COARSE_IPOPT) if i < len(gs) - 1 else dict(FINE_IPOPT)
        if i == 0 and len(gs) == 1 and seed is None:
            base["mu_init"] = COARSE_IPOPT["mu_init"]  # a single grid starts from the baseline
        opts = {**base, **(ipopt or {})}
        windy = wind is not None and not wind.calm
        nlp = DayNlp(params, cfg, station, dt, n, objective=objective, move_weight=move_weight, ipopt=opts, windy=windy)
        tn = t0 + dt * np.arange(n + 1)
        sun_nodes = np.vstack(list(sun.sample(tn)))
        if not sols and seed is not None:
            guess = seed_guess(seed, nlp.problem, nlp.transcription, t0, n, u_prev)
        elif not sols:
            guess = baseline_guess(params, station, nlp.problem, nlp.transcription, t0, x0, n, sun, u_prev, guess_kind)
        else:
            c = sols[-1]
            guess = interpolate_guess(c.times, c.states, c.controls, nlp.problem, nlp.transcription, t0, n, u_prev)
        winds = _node_winds(wind, tn, np.concatenate([[x0[STATE.h]], guess[:, BLOCK_X][:, STATE.h]]))
        sol = nlp.solve(t0, x0, u_prev, sun_nodes, guess, first_move_free=free, wind_nodes=winds)
        sols.append(sol)
        _log(log, sol)
        if windy:
            again = _node_winds(wind, tn, sol.states[:, STATE.h])
            if np.abs(again - winds).max() > WIND_REFINE_MPS:
                winds = again
                sol = nlp.solve(t0, x0, u_prev, sun_nodes, sol.w, first_move_free=free, warm=sol, wind_nodes=winds)
                sol.build_s = 0.0  # the same NLP
                sols.append(sol)
                _log(log, sol)
        if i == len(gs) - 1 and final_move_weight is not None and final_move_weight < move_weight:
            sol = nlp.solve(
                t0,
                x0,
                u_prev,
                sun_nodes,
                sol.w,
                first_move_free=free,
                move_weight=final_move_weight,
                warm=sol,
                wind_nodes=winds,
            )
            sol.build_s = 0.0  # the same NLP
            sols.append(sol)
            _log(log, sol)
    return DayOptimum(
        params=params,
        station=station,
        transcription=transcription,
        objective=objective,
        grids=sols,
        sun=sun,
        u_prev=u_prev,
        wall_s=time.perf_counter() - tic,
        wind=wind if wind is not None and not wind.calm else None,
    )


def _node_winds(wind: WindField | None, times: np.ndarray, h: np.ndarray) -> np.ndarray | None:
    """(2, N+1) wind (north, east, m/s) of ``wind`` at the node ``times`` and altitudes ``h``;
    None in still air."""
    if wind is None or wind.calm:
        return None
    n, e = wind.at(np.asarray(h, float), np.asarray(times, float))
    return np.vstack([np.broadcast_to(n, times.shape), np.broadcast_to(e, times.shape)]).astype(float)

"""The whole-day optimum as a planner in the loop (``--planner day-optimal``).

Every :attr:`DayOptimalPlanner.replan_s` (default one hour) of vehicle time it re-optimises the
rest of the run, from the state the loop hands it to the run's end, as one NLP
(:func:`gcs_planner.dayopt.optimize.optimize_day`: the battery at the end maximised on the
NMPC's model, blocks and transcription, here on one grid of :attr:`day_grid_s` nodes); the
first solve starts from the NMPC flown over the span in memory (by the run's
:class:`~gcs_planner.dayopt.guess.SeedFlyer`), each later one from the
previous day solution (and, when that fails, once more from the NMPC).  Every 80 s in between it uplinks the next 15 min
of the stored day solution, sampled on the planning grid (states linear between the day's nodes, controls held at
each 8 s step's midpoint), with node 0 the loop's state: the vehicle's autopilot tracks it like
any plan, and the hourly re-solve from the measured state takes up what the tracking lost.

A day solve that fails both ways keeps the previous day solution (status ``kept (...)``) until
the next re-solve is due; without one the planner fails and the loop's failure policy flies the orbit.
"""

from __future__ import annotations

import math
import time
from typing import Any

import numpy as np

from gcs_planner.planners import PlannerOutput
from sitl_aircraft.layout import STATE
from sitl_aircraft.mission import Station, TimingGrid
from sitl_aircraft.params import AircraftParams
from sitl_aircraft.sun import SunTable
from sitl_aircraft.trajectory import Trajectory

from .guess import DaySeed, SeedError, SeedFlyer
from .optimize import DayOptError, optimize_day

__all__ = ["DayOptimalPlanner", "REPLAN_S", "DAY_GRID_S"]

#: Vehicle time between day re-solves, s.
REPLAN_S = 3600.0
#: Node step of the day NLP in the loop, s: the planning grid's (on 32 s nodes the plan's chords
#: cut the station circle and its implicit-Euler steps damp what the truth flies).
DAY_GRID_S = 8.0
#: IPOPT for a re-solve (it starts from the previous day solution: a small barrier, loose stop).
REPLAN_IPOPT = {"mu_init": 1e-3, "tol": 1e-4, "acceptable_tol": 1e-3, "acceptable_iter": 3, "max_iter": 500}


class DayOptimalPlanner:
    """The day optimum re-solved every ``replan_s`` to ``t_end`` (UNIX s, the run's end)."""

    name = "day-optimal"
    plan_cold = None  # a failed re-solve keeps the stored day solution
    set_iteration_hook = None  # its long day solves are drained by the loop's thread

    def __init__(
        self,
        params: AircraftParams,
        sun: SunTable,
        *,
        t_end: float,
        fly_seed: SeedFlyer,
        grid: TimingGrid | None = None,
        station: Station | None = None,
        config: Any = None,
        replan_s: float | None = None,
        day_grid_s: float = DAY_GRID_S,
        log: Any = None,
        wind: Any = None,
    ) -> None:
        """``wind``: the wind field the day solves fly in (a :class:`sitl_aircraft.wind.WindField`;
        None: calm); the loop replaces it with the measured wind before each plan."""
        self.params, self.sun = params, sun
        self.wind = wind
        self.fly_seed = fly_seed
        self.grid = grid or TimingGrid()
        self.station = station or Station.of(params)
        self.config = config
        self.t_end = float(t_end)
        self.replan_s = float(REPLAN_S if replan_s is None else replan_s)
        self.day_grid_s = float(day_grid_s)
        self.log = log
        self.day: Trajectory | None = None  # the stored day solution
        self.t_solved = -math.inf
        self.n_day_solves = 0
        self.day_solve_s: list[float] = []

    def observe(self, x: np.ndarray, t: float) -> None:
        """Nothing: the state the loop hands :meth:`plan` is what a re-solve starts from."""

    def _resolve(self, x0: np.ndarray, u_prev: np.ndarray, t0: float) -> tuple[bool, str, int, float]:
        n = int((self.t_end - t0) // self.day_grid_s)
        if n < 2:
            return False, "too little of the run left for a day solve", 0, 0.0
        hours = n * self.day_grid_s / 3600.0
        tic = time.perf_counter()

        def solve(from_nmpc: bool) -> Any:
            if from_nmpc:  # the NMPC flown over the span on the truth, in memory
                seed = self.fly_seed(
                    self.params, self.station, t0, hours + 0.05, np.asarray(x0, float), self.config.transcription
                )
            else:
                d = self.day
                seed = DaySeed(
                    t=d.times, states=d.states, controls=d.controls[:, :3], source="the previous day solution"
                )
            return optimize_day(
                self.params,
                self.station,
                t0,
                np.asarray(x0, float),
                hours=hours,
                grids=(self.day_grid_s,),
                u_prev=u_prev,
                config=self.config,
                seed=seed,
                ipopt=REPLAN_IPOPT,
                wind=self.wind,
                **({} if from_nmpc else {"final_move_weight": None}),
            )  # re-solves: one solve

        iterations = 0
        try:
            opt = solve(self.day is None)
            if (
                not opt.final.success and self.day is not None
            ):  # the previous solution led nowhere: from the NMPC once more
                iterations = opt.final.iterations
                opt = solve(True)
        except (DayOptError, SeedError) as exc:
            return False, f"no day solve: {exc}", iterations, time.perf_counter() - tic
        wall = time.perf_counter() - tic
        f = opt.final
        self.n_day_solves += 1
        self.day_solve_s.append(wall)
        if self.log is not None:
            self.log(
                f"day-optimal: {f.dt:.0f} s nodes to the run's end, {f.iterations} iterations in {wall:.1f} s, "
                f"{f.status}, battery at the end {f.states[-1, STATE.E] / 1e6:.2f} MJ"
            )
        self.t_solved = t0  # a failed re-solve is not tried again before the next one is due
        if not f.success:
            return False, f.status, iterations + f.iterations, wall
        self.day = opt.trajectory()
        return True, f.status, iterations + f.iterations, wall

    def plan(self, x0: np.ndarray, u_prev: np.ndarray, t0: float) -> PlannerOutput:
        x0 = np.asarray(x0, float)
        status, iterations, solve_s = "day-plan", 0, 0.0
        if self.day is None or t0 - self.t_solved >= self.replan_s - 1e-6:
            ok, why, iterations, solve_s = self._resolve(x0, np.asarray(u_prev, float), t0)
            status = why if ok else f"kept ({why})"
        if self.day is None:
            return PlannerOutput(trajectory=None, success=False, status=status, iterations=iterations, solve_s=solve_s)
        g = self.grid
        tn = t0 + g.node_s * np.arange(g.n_steps + 1)
        states = self.day.states_at(tn)
        controls = self.day.controls_at(tn[:-1] + 0.5 * g.node_s)
        # node 0 is the loop's state; the heading continuous with it
        states[:, STATE.psi] += 2.0 * math.pi * np.round((x0[STATE.psi] - states[0, STATE.psi]) / (2.0 * math.pi))
        states[0] = x0
        traj = Trajectory(t0=t0, dt=g.node_s, states=states, controls=controls)
        return PlannerOutput(trajectory=traj, success=True, status=status, iterations=iterations, solve_s=solve_s)

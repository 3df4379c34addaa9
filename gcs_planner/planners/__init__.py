"""Planners the ground-station loop can run: the NMPC and the paper's two baselines.

Every planner answers the same question: from state ``x0`` (SI, 7 states) at vehicle time
``t0`` (UNIX s), what should the vehicle fly for the next horizon?  The answer is a
:class:`PlannerOutput`: a :class:`~sitl_aircraft.trajectory.Trajectory` on the node grid
(states at the nodes, controls T, alpha, bank, P_battery held on each interval) and the solver
statistics.

The baselines in the loop predict their own guidance with the planner's model (1 s RK4 with
the autopilot's orbit law) and sample it on the node grid; the vehicle then tracks that plan
like any other, so all three planners go through the same uplink, tracking and recording.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from sitl_aircraft.mission import Station, TimingGrid
from sitl_aircraft.layout import AUX, STATE
from sitl_aircraft.params import AircraftParams
from sitl_aircraft.sun import SunTable
from sitl_aircraft.trajectory import Trajectory

from gcs_planner.planners.baselines import DEFAULT_CLIMB_DEG, BaselineFlyer

__all__ = ["PlannerOutput", "Planner", "BaselinePlanner", "NmpcPlanner", "make_planner", "PLANNERS"]

PLANNERS = ("nmpc", "orbit", "state-machine", "day-optimal")


@dataclass
class PlannerOutput:
    """A planner's answer: the planned horizon on the node grid (``trajectory``, None when the
    planner failed) with its solver statistics."""

    trajectory: Trajectory | None
    success: bool
    status: str
    iterations: int = 0
    solve_s: float = 0.0
    objective: float = 0.0

    @classmethod
    def failed(cls, status: str) -> "PlannerOutput":
        return cls(trajectory=None, success=False, status=status)


class Planner(Protocol):
    """What the loop needs of a planner."""

    name: str

    def plan(self, x0: np.ndarray, u_prev: np.ndarray, t0: float) -> PlannerOutput: ...

    def observe(self, x: np.ndarray, t: float) -> None:
        """The measured state at vehicle time ``t`` (lets stateful planners update)."""


class BaselinePlanner:
    """The orbit or the state machine (Sec. II.C/II.D) as a planner in the loop."""

    def __init__(
        self,
        params: AircraftParams,
        kind: str,
        sun: SunTable,
        *,
        grid: TimingGrid | None = None,
        station: Station | None = None,
        climb_gamma: float = math.radians(DEFAULT_CLIMB_DEG),
    ) -> None:
        self.grid = grid = grid or TimingGrid()
        self.name = kind
        self.sun = sun
        self.flyer = BaselineFlyer(params, kind, climb_gamma=climb_gamma, dt=1.0, chunk=int(round(grid.node_s)), station=station)

    def observe(self, x: np.ndarray, t: float) -> None:
        """Nothing: the state machine's stages advance with the stretch of each plan the vehicle
        flies (see :meth:`plan`)."""

    def plan(self, x0: np.ndarray, u_prev: np.ndarray, t0: float) -> PlannerOutput:
        tic = time.perf_counter()
        g = self.grid
        steps_per_node = int(round(g.node_s / self.flyer.dt))
        n_steps = g.n_steps * steps_per_node
        sun_cols = np.vstack(list(self.sun.sample(t0 + self.flyer.dt * np.arange(n_steps))))
        # the stretch the vehicle flies before the next plan advances the state machine's
        # memory (as if it flew it), the rest of the horizon is a prediction only
        n_fly = min(n_steps, int(round(g.shift_s / self.flyer.dt)))
        s1, a1, _ = self.flyer.fly(np.asarray(x0, dtype=float), sun_cols[:, :n_fly], u0=u_prev, commit=True)
        s2, a2, _ = self.flyer.fly(s1[-1], sun_cols[:, n_fly:], commit=False)
        states, aux = np.vstack([s1, s2]), np.vstack([a1, a2])
        nodes = np.vstack([x0, states[steps_per_node - 1 :: steps_per_node]])
        per = aux.reshape(g.n_steps, steps_per_node, -1).mean(axis=1)
        controls = per[:, [AUX.T_cmd, AUX.alpha_cmd, AUX.bank_cmd, AUX.p_battery]]  # the CONTROL layout
        traj = Trajectory(t0=t0, dt=g.node_s, states=nodes, controls=controls)
        return PlannerOutput(trajectory=traj, success=True, status=self.name, solve_s=time.perf_counter() - tic)


class NmpcPlanner:
    """The paper's NMPC (Sec. II.B) as a planner: warm-started from its previous solution,
    with a cold retry for the failure policy."""

    name = "nmpc"

    def __init__(self, params: AircraftParams, sun: SunTable, config: Any = None, h0: float | None = None, solver: Any = None,
                 *, grid: TimingGrid | None = None, station: Station | None = None, wind: Any = None) -> None:
        from gcs_planner.nmpc import NmpcConfig, NmpcSolver

        self.sun = sun
        self.wind = wind  # a sitl_aircraft.wind.WindField the planner knows (None: calm)
        self.grid = grid or TimingGrid()
        self.h0 = params.limits.h_min if h0 is None else h0
        self.solver = solver if solver is not None else NmpcSolver(params, config or NmpcConfig(), grid=grid, station=station)
        self._last: Any = None

    def observe(self, x: np.ndarray, t: float) -> None:
        """Nothing to update: the NMPC is stateless apart from its warm start."""

    def set_iteration_hook(self, fn: Any) -> None:
        """Call ``fn()`` while the solver works (between IPOPT iterations, or while the solver's
        process solves; None: nothing); the loop drains its link there."""
        self.solver.on_iteration = fn

    def _out(self, sol: Any) -> PlannerOutput:
        if sol.success:
            self._last = sol
        return PlannerOutput(
            trajectory=sol.trajectory if sol.success else None, success=bool(sol.success),
            status=str(sol.return_status), iterations=int(sol.iterations), solve_s=float(sol.solve_s), objective=float(sol.objective),
        )

    def wind_at(self, x0: np.ndarray, t0: float) -> tuple[float, float]:
        """The wind the horizon from ``x0`` at ``t0`` flies in (north, east, m/s): the known
        field at the state's altitude, halfway through the horizon; calm without one."""
        if self.wind is None or self.wind.calm:
            return (0.0, 0.0)
        n, e = self.wind.at(float(x0[STATE.h]), t0 + 0.5 * self.grid.horizon_s)
        return (float(n), float(e))

    def plan(self, x0: np.ndarray, u_prev: np.ndarray, t0: float) -> PlannerOutput:
        return self._out(self.solver.solve(x0, u_prev, t0, self.sun, self.h0, warm=self._last, wind=self.wind_at(x0, t0)))

    def plan_cold(self, x0: np.ndarray, u_prev: np.ndarray, t0: float) -> PlannerOutput:
        return self._out(self.solver.solve_cold(x0, u_prev, t0, self.sun, self.h0, wind=self.wind_at(x0, t0)))


def make_planner(
    name: str, params: AircraftParams, sun: SunTable, nmpc_config: Any = None, nmpc_solver: Any = None,
    *, grid: TimingGrid | None = None, station: Station | None = None, t_end: float | None = None, log: Any = None,
    wind: Any = None,
) -> Planner:
    """The planner called ``name`` (nmpc, orbit, state-machine, day-optimal) on the planning
    ``grid`` for the ``station`` (defaults: 8 s / 80 s / 900 s, the aircraft's station);
    ``nmpc_solver`` reuses an :class:`~gcs_planner.nmpc.NmpcSolver` built beforehand (building
    takes about a second).  ``t_end``: the run's end, UNIX s (the day-optimal planner's horizon;
    required for it); ``log``: where it reports its day solves; ``wind``: the wind field the
    NMPC knows (a :class:`sitl_aircraft.wind.WindField`; None: calm)."""
    if name == "nmpc":
        return NmpcPlanner(params, sun, nmpc_config, solver=nmpc_solver, grid=grid, station=station, wind=wind)
    if name in ("orbit", "state-machine"):
        return BaselinePlanner(params, name, sun, grid=grid, station=station)
    if name == "day-optimal":
        from gcs_planner.planners.day_optimal import DayOptimalPlanner

        if t_end is None:
            raise ValueError("the day-optimal planner needs the run's end (t_end)")
        return DayOptimalPlanner(params, sun, t_end=t_end, grid=grid, station=station, config=nmpc_config, log=log)
    raise ValueError(f"unknown planner {name!r}; choose one of {', '.join(PLANNERS)}")

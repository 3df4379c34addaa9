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
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from gcs_planner.planners.baselines import DEFAULT_CLIMB_DEG, BaselineFlyer
from sitl_aircraft.layout import AUX, STATE
from sitl_aircraft.mission import Station, TimingGrid
from sitl_aircraft.params import AircraftParams
from sitl_aircraft.sun import SunTable
from sitl_aircraft.trajectory import Trajectory

__all__ = ["PlannerOutput", "Planner", "BaselinePlanner", "NmpcPlanner", "PLANNERS"]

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
    """What the loop needs of a planner (``tests/test_seams.py`` checks every planner).

    Attributes:
        name: the planner's name (:data:`PLANNERS`).
        wind: the wind field the planner knows (a :class:`sitl_aircraft.wind.WindField`; None:
            calm); the loop's state prediction flies it too.
        plan_cold: a second try from no warm start after a failed :meth:`plan` (None: none).
        set_iteration_hook: sets a function the solver calls while it works, so the loop can
            read its link meanwhile (None: the planner has no long solves).
    """

    name: str
    wind: Any
    plan_cold: Callable[[np.ndarray, np.ndarray, float], PlannerOutput] | None
    set_iteration_hook: Callable[[Callable[[], None] | None], None] | None

    def plan(self, x0: np.ndarray, u_prev: np.ndarray, t0: float) -> PlannerOutput: ...

    def observe(self, x: np.ndarray, t: float) -> None:
        """The measured state at vehicle time ``t`` (lets stateful planners update)."""


class BaselinePlanner:
    """The orbit or the state machine (Sec. II.C/II.D) as a planner in the loop."""

    wind: Any = None  # the wind field it knows (None: calm air)
    plan_cold = None  # a steady law: no second try
    set_iteration_hook = None  # no long solves

    def __init__(
        self,
        params: AircraftParams,
        kind: str,
        sun: SunTable,
        *,
        grid: TimingGrid | None = None,
        station: Station | None = None,
        climb_gamma: float = math.radians(DEFAULT_CLIMB_DEG),
        wind: Any = None,
    ) -> None:
        """``wind``: the wind field the baseline knows (a :class:`sitl_aircraft.wind.WindField`;
        None: calm): its predicted orbit is carried by it as the truth's is, so the plan's ground
        track is the one the vehicle flies (a calm plan in a wind makes the autopilot chase it)."""
        self.grid = grid = grid or TimingGrid()
        self.name = kind
        self.sun = sun
        self.wind = wind
        self.flyer = BaselineFlyer(
            params, kind, climb_gamma=climb_gamma, dt=1.0, chunk=int(round(grid.node_s)), station=station
        )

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
        w = self.wind
        s1, a1, _ = self.flyer.fly(
            np.asarray(x0, dtype=float), sun_cols[:, :n_fly], u0=u_prev, commit=True, wind=w, t0=t0
        )
        s2, a2, _ = self.flyer.fly(s1[-1], sun_cols[:, n_fly:], commit=False, wind=w, t0=t0 + n_fly * self.flyer.dt)
        states, aux = np.vstack([s1, s2]), np.vstack([a1, a2])
        nodes = np.vstack([x0, states[steps_per_node - 1 :: steps_per_node]])
        per = aux.reshape(g.n_steps, steps_per_node, -1).mean(axis=1)
        controls = per[:, [AUX.T_cmd, AUX.alpha_cmd, AUX.bank_cmd, AUX.p_battery]]  # the CONTROL layout
        traj = Trajectory(t0=t0, dt=g.node_s, states=nodes, controls=controls)
        return PlannerOutput(trajectory=traj, success=True, status=self.name, solve_s=time.perf_counter() - tic)


#: The battery screen fires when what the battery and the height can give is below this share of
#: the least the horizon needs (the bound is within 0.3 % of where IPOPT stops finding a solution).
BATTERY_SCREEN_MARGIN = 0.95


class NmpcPlanner:
    """The paper's NMPC (Sec. II.B) as a planner: warm-started from its previous solution,
    with a cold retry for the failure policy.

    Before solving, a battery screen (:meth:`battery_short`): with the sun down over the whole
    horizon, the NLP is infeasible when the battery (above the energy bound ``e_min``) and the
    height and speed above the cheapest orbit cannot pay for the horizon at the minimum-power
    level orbit at h_min (``h >= h_min`` and ``E >= e_min`` are hard bounds of every node).
    IPOPT then spends its whole budget (up to ``max_cpu_time`` a solve, warm and cold) failing;
    the screen answers that failure at once (status ``Battery_Short: ...``) and the loop flies
    its failure policy (the previous plan's tail, else the orbit) until the battery is empty
    and the glide takes over."""

    name = "nmpc"

    def __init__(
        self,
        params: AircraftParams,
        sun: SunTable,
        config: Any = None,
        h0: float | None = None,
        solver: Any = None,
        *,
        grid: TimingGrid | None = None,
        station: Station | None = None,
        wind: Any = None,
    ) -> None:
        from gcs_planner.nmpc import NmpcConfig
        from gcs_planner.nmpc.rti import make_nmpc_solver

        self.sun = sun
        self.wind = wind  # a sitl_aircraft.wind.WindField the planner knows (None: calm)
        self.grid = grid or TimingGrid()
        self.h0 = params.limits.h_min if h0 is None else h0
        self.solver = (
            solver
            if solver is not None
            else make_nmpc_solver(params, config or NmpcConfig(), grid=grid, station=station)
        )
        self.params = params
        self._last: Any = None
        self._floor: tuple[float, float, float] | None | bool = (
            False  # (W, m/s, thrust work share) of the cheapest orbit; None: no trim
        )
        self.screened = 0  # solves the battery screen answered without IPOPT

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
            trajectory=sol.trajectory if sol.success else None,
            success=bool(sol.success),
            status=str(sol.return_status),
            iterations=int(sol.iterations),
            solve_s=float(sol.solve_s),
            objective=float(sol.objective),
        )

    def wind_at(self, x0: np.ndarray, t0: float) -> tuple[float, float]:
        """The wind the horizon from ``x0`` at ``t0`` flies in (north, east, m/s): the known
        field at the state's altitude, halfway through the horizon; calm without one."""
        if self.wind is None or self.wind.calm:
            return (0.0, 0.0)
        n, e = self.wind.at(float(x0[STATE.h]), t0 + 0.5 * self.grid.horizon_s)
        return (float(n), float(e))

    def _cheapest_orbit(self) -> tuple[float, float, float] | None:
        """(electric power W, speed m/s, propulsive efficiency T V / (P - P_payload)) of the
        minimum-power level orbit at h_min within the hard station radius; None if it has no trim."""
        if self._floor is False:
            from sitl_aircraft.trim import TrimError, TrimSolver

            p = self.params
            station = getattr(self.solver, "station", None) or Station.of(p)
            try:
                tr = TrimSolver(p).min_power_orbit(radius=station.radius_hard)
                prop = tr.power - p.propulsion.payload_power
                self._floor = (float(tr.power), float(tr.V), float(tr.thrust * tr.V / prop)) if prop > 0 else None
            except (TrimError, ValueError, ArithmeticError):
                self._floor = None
        return self._floor  # type: ignore[return-value]

    def battery_short(self, x0: np.ndarray, t0: float) -> str | None:
        """Why the horizon from ``x0`` at ``t0`` cannot be flown inside the NMPC's bounds, or None
        (see the class docstring).  Only with the sun down at every node (no solar power to count);
        the need is the cheapest orbit's power over the horizon, the offer the battery above
        ``e_min`` plus the mechanical energy above that orbit (m g (h - h_min) and the kinetic energy
        above its speed) at the orbit's propulsive efficiency (a generous exchange: less thrust is
        spent more efficiently), and it fires only below :data:`BATTERY_SCREEN_MARGIN` of the need."""
        floor = self._cheapest_orbit()
        if floor is None:
            return None
        grid = getattr(self.solver, "grid", None) or self.grid
        horizon = grid.n_steps * grid.node_s
        sun = self.sun.sample(t0 + grid.node_s * np.arange(grid.n_steps + 1))
        if np.any(np.asarray(sun.e0) > 0.0):
            return None
        p_min, v_min, eta = floor
        p = self.params
        e_min = float(getattr(getattr(self.solver, "config", None), "e_min", 0.0))
        mech = p.mass * (
            p.atmosphere.g * max(0.0, float(x0[STATE.h]) - p.limits.h_min)
            + 0.5 * max(0.0, float(x0[STATE.V]) ** 2 - v_min**2)
        )
        offer = float(x0[STATE.E]) - e_min + mech / eta
        need = p_min * horizon
        if offer >= BATTERY_SCREEN_MARGIN * need:
            return None
        return (
            f"Battery_Short: {offer / 1e6:.3f} MJ (battery above e_min and height) for a {horizon:.0f} s night horizon "
            f"that needs {need / 1e6:.3f} MJ at the cheapest orbit ({p_min:.0f} W): not solved"
        )

    def _screen(self, x0: np.ndarray, t0: float) -> PlannerOutput | None:
        why = self.battery_short(x0, t0)
        if why is None:
            return None
        self.screened += 1
        return PlannerOutput.failed(why)

    def plan(self, x0: np.ndarray, u_prev: np.ndarray, t0: float) -> PlannerOutput:
        short = self._screen(x0, t0)
        if short is not None:
            return short
        return self._out(
            self.solver.solve(x0, u_prev, t0, self.sun, self.h0, warm=self._last, wind=self.wind_at(x0, t0))
        )

    def plan_cold(self, x0: np.ndarray, u_prev: np.ndarray, t0: float) -> PlannerOutput:
        short = self._screen(x0, t0)
        if short is not None:
            return short
        return self._out(self.solver.solve_cold(x0, u_prev, t0, self.sun, self.h0, wind=self.wind_at(x0, t0)))

"""The planner a run flies, by name (:data:`gcs_planner.planners.PLANNERS`).

It sits with the runs because the day-optimal planner needs one: its first day solve is seeded
by the NMPC flown in its loop, the run's ``fly_seed`` (:func:`gcs_planner.runs.standalone.nmpc_seed`).
"""

from __future__ import annotations

from typing import Any

from gcs_planner.dayopt.guess import SeedFlyer
from gcs_planner.dayopt.planner import DayOptimalPlanner
from gcs_planner.planners import PLANNERS, BaselinePlanner, NmpcPlanner, Planner
from sitl_aircraft.mission import Station, TimingGrid
from sitl_aircraft.params import AircraftParams
from sitl_aircraft.sun import SunTable

__all__ = ["make_planner"]


def make_planner(
    name: str,
    params: AircraftParams,
    sun: SunTable,
    nmpc_config: Any = None,
    nmpc_solver: Any = None,
    *,
    grid: TimingGrid | None = None,
    station: Station | None = None,
    t_end: float | None = None,
    log: Any = None,
    wind: Any = None,
    fly_seed: SeedFlyer | None = None,
) -> Planner:
    """The planner called ``name`` (nmpc, orbit, state-machine, day-optimal) on the planning
    ``grid`` for the ``station`` (defaults: 8 s / 80 s / 900 s, the aircraft's station);
    ``nmpc_solver`` reuses an :class:`~gcs_planner.nmpc.NmpcSolver` built beforehand (building
    takes about a second).  ``t_end``: the run's end, UNIX s (the day-optimal planner's horizon;
    required for it); ``log``: where it reports its day solves; ``wind``: the wind field the
    NMPC and the baselines know (a :class:`sitl_aircraft.wind.WindField`; None: calm); ``fly_seed``: what flies
    the day-optimal planner's seed (required for it)."""
    if name == "nmpc":
        return NmpcPlanner(params, sun, nmpc_config, solver=nmpc_solver, grid=grid, station=station, wind=wind)
    if name in ("orbit", "state-machine"):
        return BaselinePlanner(params, name, sun, grid=grid, station=station, wind=wind)
    if name == "day-optimal":
        if t_end is None or fly_seed is None:
            raise ValueError("the day-optimal planner needs the run's end (t_end) and a seed flyer (fly_seed)")
        return DayOptimalPlanner(
            params,
            sun,
            t_end=t_end,
            fly_seed=fly_seed,
            grid=grid,
            station=station,
            config=nmpc_config,
            log=log,
            wind=wind,
        )
    raise ValueError(f"unknown planner {name!r}; choose one of {', '.join(PLANNERS)}")

"""The NMPC closed with the truth model, without MAVLink: the planner loop over an in-memory link.

:func:`run_day` runs the code that flies: :class:`~gcs_planner.loop.PlannerLoop` (80 s
cadence, :class:`~gcs_planner.loop.StatePredictor`, the failure policy warm -> cold retry
-> previous tail -> orbit, plan uplink with acknowledgement) with the NMPC planner
(:func:`~gcs_planner.runs.planners.make_planner`), in lockstep, over a
:class:`~gcs_planner.memory_link.MemoryLink` to an in-process vehicle that flies the truth
model with the vehicle's autopilot and plan acceptance.  It is a rehearsal
(:func:`gcs_planner.runs.rehearse.rehearse`) without the subprocess, the sockets and the recording,
so tuning the NMPC here tunes what flies.

    python -m gcs_planner.runs.standalone --season winter --hours 24
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from collections import Counter
from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np

from gcs_planner.dayopt.guess import DaySeed
from gcs_planner.log.topics import EVENT_TOPIC, PLAN_TOPIC, EventRecord, PlanRecord, SolveRecord, VehicleState
from gcs_planner.loop import LoopResult, PlannerLoop
from gcs_planner.memory_link import MemoryLink, MemoryRecorder, MemoryVehicle
from gcs_planner.nmpc.config import TRANSCRIPTIONS, NmpcConfig
from gcs_planner.nmpc.rti import make_nmpc_solver
from gcs_planner.nmpc.solver import NmpcSolver
from gcs_planner.planning_config import PlanningConfig, load_planning_config
from gcs_planner.run_settings import LoopConfig, RehearsalConfig
from gcs_planner.runs.planners import make_planner
from gcs_planner.runs.summary import summarise
from gcs_planner.testing.faults import FaultInjection
from sitl_aircraft.layout import AUGMENTED, AUX, STATE
from sitl_aircraft.mission import SEASONS, Station, TimingGrid, dawn_utc
from sitl_aircraft.mission import season as get_season
from sitl_aircraft.params import AircraftParams, ConfigError, load_params
from sitl_aircraft.sun import SunTable

__all__ = ["StandaloneResult", "run_day", "fly_nmpc_loop", "nmpc_seed", "main"]

#: The loop's failure-policy steps, in order (SolveRecord.policy).
POLICIES = ("warm", "cold-retry", "previous-tail", "orbit")


@dataclass
class StandaloneResult:
    """A flown closed loop: the truth at every 1 s step, what the loop did (its
    :class:`~gcs_planner.loop.LoopResult`: one :class:`SolveRecord` per period), the plans
    the vehicle accepted (PlanRecord payloads) and the summary a rehearsal would print."""

    season: str
    transcription: str
    t: np.ndarray  # UNIX s, (n+1,)
    states: np.ndarray  # (n+1, len(STATE)) the truth, sitl_aircraft.layout.STATE
    aux: np.ndarray  # (n, len(AUX)) the closed loop's outputs, sitl_aircraft.layout.AUX
    h0: float
    mass_g: float
    loop: LoopResult
    plans: list[dict[str, Any]] = field(default_factory=list)
    events: list[EventRecord] = field(default_factory=list)
    rehearsal_summary: dict[str, Any] = field(default_factory=dict)
    wall_s: float = 0.0

    # -- per solve -----------------------------------------------------------------------------
    @property
    def solves(self) -> list[SolveRecord]:
        return self.loop.solves

    @property
    def outcomes(self) -> list[str]:
        """The failure policy's outcome of each period: warm, cold-retry, previous-tail, orbit."""
        return [s.policy for s in self.solves]

    @property
    def solver_solves(self) -> list[SolveRecord]:
        """The periods flown on a plan the planner solved (warm or cold retry)."""
        return [s for s in self.solves if s.policy in ("warm", "cold-retry")]

    @property
    def solve_s(self) -> list[float]:
        return [s.solve_s for s in self.solver_solves]

    @property
    def iterations(self) -> list[int]:
        return [s.iterations for s in self.solver_solves]

    @property
    def statuses(self) -> list[str]:
        return [s.status for s in self.solves]

    @property
    def final_state(self) -> VehicleState | None:
        return self.loop.final_state

    @property
    def total_energy(self) -> np.ndarray:
        return self.states[:, STATE.E] + self.mass_g * (self.states[:, STATE.h] - self.h0)

    # -- plans against the truth -----------------------------------------------------------------
    def _truth_index(self, t: float) -> int | None:
        i = int(round(t - self.t[0]))
        return i if 0 <= i < self.t.size and abs(self.t[i] - t) < 1e-6 else None

    def plan_vs_truth(self) -> tuple[np.ndarray, np.ndarray]:
        """Per accepted plan: (plan's total energy minus the truth's at its next_due, J), and the
        largest horizontal distance between the truth and the plan's track while it was flown
        (t0 to next_due, m)."""
        d_te, err = [], []
        for p in self.plans:
            st = np.asarray(PlanRecord(**p).states, dtype=float)  # the recorded rows, in the STATE order
            tn = p["t0"] + p["dt"] * np.arange(st.shape[0])
            i_due = self._truth_index(p["next_due"])
            if i_due is not None and np.isfinite(st[:, STATE.E]).all():
                e_p = np.interp(p["next_due"], tn, st[:, STATE.E])
                h_p = np.interp(p["next_due"], tn, st[:, STATE.h])
                d_te.append(e_p + self.mass_g * (h_p - self.h0) - self.total_energy[i_due])
            i0 = self._truth_index(p["t0"])
            if i0 is not None:
                i1 = i_due if i_due is not None else self.t.size - 1
                tt = self.t[i0:i1]
                if tt.size:
                    dx = self.states[i0:i1, STATE.x] - np.interp(tt, tn, st[:, STATE.x])
                    dy = self.states[i0:i1, STATE.y] - np.interp(tt, tn, st[:, STATE.y])
                    err.append(float(np.max(np.hypot(dx, dy))))
        return np.asarray(d_te), np.asarray(err)

    def summary(self) -> dict[str, Any]:
        """The rehearsal's summary keys (:func:`gcs_planner.runs.summary.summarise`) and the tuning
        statistics of the NMPC (solve times and iterations of the planner's own solves)."""
        s = np.asarray(self.solve_s) if self.solve_s else np.zeros(1)
        it = np.asarray(self.iterations) if self.iterations else np.zeros(1)
        r = np.hypot(self.states[:, STATE.x], self.states[:, STATE.y])
        d_te, err = self.plan_vs_truth()
        pol = Counter(self.outcomes)
        rs = self.rehearsal_summary
        out = {
            "season": self.season,
            "transcription": self.transcription,
            "hours": float((self.t[-1] - self.t[0]) / 3600.0),
            "E_end_MJ": float(self.states[-1, STATE.E] / 1e6),
            "TE_end_MJ": float(self.total_energy[-1] / 1e6),
            "E_max_MJ": float(self.states[:, STATE.E].max() / 1e6),
            "h_max_m": float(self.states[:, STATE.h].max()),
            "h_end_m": float(self.states[-1, STATE.h]),
            "max_radius_m": float(r.max()),
            "n_solves": len(self.solves),
            "n_failed": int(sum(o != "warm" for o in self.outcomes)),
            "n_cold_retry": pol["cold-retry"],
            "n_tail": pol["previous-tail"],
            "n_orbit": pol["orbit"],
            "n_unrecovered": pol["previous-tail"] + pol["orbit"],
            "n_rejected": self.loop.rejected,
            "n_plans": self.loop.plans,
            "planner_bugs": int(self.loop.planner_bugs),
            "policies": {k: pol[k] for k in POLICIES},
            "solve_s_p50": float(np.percentile(s, 50)),
            "solve_s_p95": float(np.percentile(s, 95)),
            "solve_s_max": float(s.max()),
            "solve_s_total": float(s.sum()),
            "iter_p50": float(np.percentile(it, 50)),
            "iter_p95": float(np.percentile(it, 95)),
            "iter_max": int(it.max()),
            "iter_mean": float(it.mean()),
            "plan_minus_truth_TE_per_period_kJ": float(d_te.mean() / 1e3) if d_te.size else 0.0,
            "plan_minus_truth_TE_sum_MJ": float(d_te.sum() / 1e6) if d_te.size else 0.0,
            "track_err_m_p50": float(np.percentile(err, 50)) if err.size else 0.0,
            "track_err_m_max": float(err.max()) if err.size else 0.0,
            "curtailed_MJ": float(self.aux[:, AUX.p_curtailed].sum() / 1e6),
            "solar_in_MJ": float(self.aux[:, AUX.p_solar].sum() / 1e6),
            "vehicle_breaches": int(rs.get("vehicle_breaches", 0)),
            "breaches": int(self.loop.breaches),
            "battery_empty": rs.get(
                "battery_empty"
            ),  # UTC ISO of the first state with an empty battery (then a glide), or None
            "wall_s": self.wall_s,
        }
        return out


def run_day(
    season: str = "winter",
    hours: float = 24.0,
    *,
    params: AircraftParams | None = None,
    config: NmpcConfig | None = None,
    start_offset_s: float = 0.0,
    start_utc: float | None = None,
    x0: np.ndarray | None = None,
    solver: NmpcSolver | None = None,
    ipopt_extra: dict[str, Any] | None = None,
    grid: TimingGrid | None = None,
    station: Station | None = None,
    fail_solves: tuple[int, ...] = (),
    wire_rounding: bool = True,
    progress: bool = False,
    planner_name: str = "nmpc",
    stop: Callable[[float, float], bool] | None = None,
) -> StandaloneResult:
    """Fly ``hours`` of the season's day from dawn (+ ``start_offset_s``) with the NMPC in the
    planner loop, in lockstep over the in-memory link (see the module docstring).  ``start_utc``
    (UNIX s) replaces the season's dawn.

    ``solver`` reuses an :class:`NmpcSolver` (its config, grid and station); otherwise one is
    built from ``config`` / ``ipopt_extra`` / ``grid`` / ``station`` (default: the aircraft's).  ``x0`` replaces the
    vehicle's dawn state (Table 10: the trim orbit at h_min, battery at 20 %).  ``fail_solves`` injects
    planner failures (a :class:`~gcs_planner.testing.faults.FaultInjection`); ``wire_rounding`` rounds states and plans
    like MAVLink does (float32), as in a rehearsal.  ``planner_name``: another planner of
    :func:`~gcs_planner.runs.planners.make_planner` in the same loop (``day-optimal``).  ``stop``:
    called with the vehicle's time (UNIX s) and battery (J) before each plan; True ends the
    flight there (what was flown until then is the same as in a run without it).
    """
    tic = time.perf_counter()
    p = params or load_params()
    nmpc = solver or make_nmpc_solver(p, config or NmpcConfig(), ipopt_extra=ipopt_extra, grid=grid, station=station)
    cfg = nmpc.config
    grid, station = nmpc.grid, nmpc.station
    t_start = (dawn_utc(get_season(season), p.site) if start_utc is None else float(start_utc)) + start_offset_s
    t_end = t_start + hours * 3600.0
    # the planner's sun and the vehicle's run length as a rehearsal makes them
    sun = SunTable.of_days(p.site, p.solar, t_start - 3600.0, t_start + (hours + 2.0) * 3600.0)
    planner = make_planner(
        planner_name, p, sun, cfg, nmpc_solver=nmpc, grid=grid, station=station, t_end=t_end, fly_seed=nmpc_seed
    )
    vehicle = MemoryVehicle(
        p, t_start, hours + 0.5, station=station, orbit_radius=station.radius, x0=x0, wire_rounding=wire_rounding
    )
    rec = MemoryRecorder(topics=(PLAN_TOPIC, EVENT_TOPIC))
    link = MemoryLink(vehicle, recorder=rec)
    n_periods = max(1, int(math.ceil(hours * 3600.0 / grid.shift_s - 1e-9)))

    def report(st: VehicleState | None, sr: SolveRecord | None) -> None:
        k = len(loop.result.solves)
        if st is None or sr is None or not (k % 45 == 1 or k == n_periods):
            return
        print(
            f"  {(st.t - t_start) / 3600.0:5.2f} h  E {st.E / 1e6:7.2f} MJ  h {st.h:8.1f} m  r "
            f"{math.hypot(st.x, st.y):6.0f} m  solve {sr.solve_s:.3f} s  it {sr.iterations:3d}  {sr.policy}",
            file=sys.stderr,
            flush=True,
        )

    loop = PlannerLoop(
        link,
        planner,
        p,
        sun,
        recorder=rec,
        station=station,
        progress=report if progress else None,
        config=LoopConfig(grid=grid, lockstep=True),
        faults=FaultInjection(fail_solves=tuple(fail_solves)),
    )

    def stopped() -> bool:
        return stop is not None and stop(vehicle.t_start + vehicle.dt * vehicle.k, float(vehicle.xa[AUGMENTED.E]))

    res = loop.run(t_end, should_stop=stopped)
    wall = time.perf_counter() - tic
    t, xs, aux = vehicle.trajectory()
    out = StandaloneResult(
        season=season,
        transcription=cfg.transcription,
        t=t,
        states=xs[:, AUGMENTED.state].copy(),
        aux=aux,
        h0=p.limits.h_min,
        mass_g=p.mass * p.atmosphere.g,
        loop=res,
        plans=rec.payloads(PLAN_TOPIC),
        events=link.events(),
        wall_s=wall,
    )
    out.rehearsal_summary = summarise(
        res, p, RehearsalConfig(season=season, planner=planner_name, hours=hours), wall, None, None
    )
    return out


def fly_nmpc_loop(
    params: AircraftParams,
    station: Station,
    t0: float,
    state: np.ndarray,
    hours: float,
    nmpc_config: NmpcConfig | None = None,
    stop: Callable[[float, float], bool] | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """The forecasts' ``nmpc-loop`` (a :class:`gcs_planner.forecast.model.LoopFlyer`): the NMPC
    flown in its loop (:func:`run_day`) from ``state`` (SI) at UNIX ``t0`` for ``hours`` or until
    ``stop`` (:func:`run_day`); the 1 s truth's times (UNIX s) and states
    (:data:`~sitl_aircraft.layout.STATE`)."""
    solver = make_nmpc_solver(params, nmpc_config or NmpcConfig(), station=station)
    r = run_day(hours=hours, params=params, solver=solver, start_utc=t0, x0=np.asarray(state, float), stop=stop)
    return r.t, r.states


def nmpc_seed(
    params: AircraftParams, station: Station, t0: float, hours: float, x0: np.ndarray, transcription: str | None = None
) -> DaySeed:
    """The day optimizer's seed (a :class:`gcs_planner.dayopt.guess.SeedFlyer`): the NMPC in
    the planner loop flown on the truth (:func:`run_day`, in memory, a few minutes for a day)
    for ``hours`` from state ``x0`` at UNIX ``t0``: its 1 s truth states and the thrust
    produced, alpha and bank commanded.  ``transcription``: the NMPC's (default its configured
    one); the day NLP's own is the better seed (docs/design.md, "Day optimum")."""
    tic = time.perf_counter()
    cfg = NmpcConfig() if transcription is None else NmpcConfig(transcription=transcription)
    res = run_day("winter", hours, params=params, config=cfg, start_utc=t0, x0=np.asarray(x0, float), station=station)
    ctrl = res.aux[:, [AUX.thrust, AUX.alpha_cmd, AUX.bank_cmd]]
    return DaySeed(
        t=res.t, states=res.states, controls=ctrl, source="the NMPC in the loop", seed_s=time.perf_counter() - tic
    )


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m gcs_planner.runs.standalone", description=__doc__.split("\n\n")[0])
    ap.add_argument("--season", default="winter", choices=list(SEASONS))
    ap.add_argument("--hours", type=float, default=24.0)
    ap.add_argument("--start-hour", type=float, default=0.0, help="start this many hours after dawn")
    ap.add_argument(
        "--planning-config",
        default=None,
        metavar="FILE",
        help="planning TOML ([grid], [station], [nmpc]) as for gcs-planner rehearse",
    )
    ap.add_argument("--transcription", default=None, choices=TRANSCRIPTIONS, help="overrides the planning file's")
    ap.add_argument("--params", default="martin2018", help="preset or TOML file of the aircraft")
    ap.add_argument("--fail-solves", default="", help="comma-separated solve indices that fail (fault injection)")
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    ap.add_argument("--progress", action="store_true")
    a = ap.parse_args(argv)
    try:
        params = load_params(a.params)
        planning = load_planning_config(a.planning_config) if a.planning_config else PlanningConfig()
        fails = tuple(int(x) for x in a.fail_solves.split(",") if x.strip())
    except (ConfigError, ValueError) as exc:
        print(f"standalone: {exc}", file=sys.stderr)
        return 2
    cfg = planning.nmpc.replace(transcription=a.transcription) if a.transcription else planning.nmpc
    r = run_day(
        a.season,
        a.hours,
        params=params,
        config=cfg,
        start_offset_s=a.start_hour * 3600.0,
        grid=planning.grid,
        station=planning.station.resolve(params),
        fail_solves=fails,
        progress=a.progress,
    )
    s = r.summary()
    if a.json:
        print(json.dumps(s))
    else:
        for k, v in s.items():
            print(f"{k:36s} {v:.4g}" if isinstance(v, float) else f"{k:36s} {v}")
    return 0 if s["n_orbit"] == 0 and s["battery_empty"] is None else 1


if __name__ == "__main__":
    raise SystemExit(main())

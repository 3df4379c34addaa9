"""The NMPC closed with the truth model, without MAVLink: the paper's receding horizon.

Every ``shift_s`` (80 s) of simulated time: solve from the CURRENT truth state, then fly the
plan for 80 s on the truth model (RK4 at 1 s, :class:`~sitl_aircraft.integrator.ClosedLoop`, the vehicle's autopilot:
the autopilot's plan-tracking law on the planned states, linearly interpolated between the
nodes, with the planned controls held on [t_k, t_{k+1}) as feed-forward), in chunks of 10 s.

Failure policy (always counted): retry cold from the trim orbit; then fly the previous plan's
tail; then the orbit (LOITER) for the period.

    python -m gcs_planner.nmpc.standalone --season winter --hours 24
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from sitl_aircraft.guidance import OrbitRef
from sitl_aircraft.integrator import DEFAULT_RATES, ClosedLoop
from sitl_aircraft.mission import SEASONS, dawn_utc, season as get_season
from sitl_aircraft.params import AircraftParams, load_params
from sitl_aircraft.sun import SunTable
from sitl_aircraft.trim import TrimSolver

from .config import TRANSCRIPTIONS, NmpcConfig
from .solver import NmpcSolution, NmpcSolver

__all__ = ["StandaloneResult", "run_day", "main"]


@dataclass
class StandaloneResult:
    """A flown closed loop: the truth at every 1 s step and the statistics of every solve."""

    season: str
    transcription: str
    t: np.ndarray  # UNIX s, (n+1,)
    states: np.ndarray  # (n+1, 7)
    aux: np.ndarray  # (n, 9) p_solar, p_required, p_battery, p_curtailed, mu, T_cmd, alpha, phi, thrust
    h0: float
    mass_g: float
    solve_s: list[float] = field(default_factory=list)
    iterations: list[int] = field(default_factory=list)
    statuses: list[str] = field(default_factory=list)
    warm_started: list[bool] = field(default_factory=list)
    outcomes: list[str] = field(default_factory=list)  # ok, cold-retry, tail, orbit
    predicted_te: list[float] = field(default_factory=list)  # plan's TE at the end of each period
    flown_te: list[float] = field(default_factory=list)  # truth's TE there
    track_err_m: list[float] = field(default_factory=list)  # max |truth - plan| position per period
    wall_s: float = 0.0

    @property
    def total_energy(self) -> np.ndarray:
        return self.states[:, 6] + self.mass_g * (self.states[:, 2] - self.h0)

    def summary(self) -> dict[str, Any]:
        s = np.asarray(self.solve_s) if self.solve_s else np.zeros(1)
        it = np.asarray(self.iterations) if self.iterations else np.zeros(1)
        r = np.hypot(self.states[:, 0], self.states[:, 1])
        d_te = np.asarray(self.flown_te) - np.asarray(self.predicted_te)
        out = {
            "season": self.season,
            "transcription": self.transcription,
            "hours": float((self.t[-1] - self.t[0]) / 3600.0),
            "E_end_MJ": float(self.states[-1, 6] / 1e6),
            "TE_end_MJ": float(self.total_energy[-1] / 1e6),
            "E_max_MJ": float(self.states[:, 6].max() / 1e6),
            "h_max_m": float(self.states[:, 2].max()),
            "h_end_m": float(self.states[-1, 2]),
            "max_radius_m": float(r.max()),
            "n_solves": len(self.solve_s),
            "n_failed": int(sum(o != "ok" for o in self.outcomes)),
            "n_cold_retry": int(sum(o == "cold-retry" for o in self.outcomes)),
            "n_tail": int(sum(o == "tail" for o in self.outcomes)),
            "n_orbit": int(sum(o == "orbit" for o in self.outcomes)),
            "solve_s_p50": float(np.percentile(s, 50)),
            "solve_s_p95": float(np.percentile(s, 95)),
            "solve_s_max": float(s.max()),
            "solve_s_total": float(s.sum()),
            "iter_p50": float(np.percentile(it, 50)),
            "iter_p95": float(np.percentile(it, 95)),
            "iter_max": int(it.max()),
            "iter_mean": float(it.mean()),
            "plan_minus_truth_TE_per_period_kJ": float(-d_te.mean() / 1e3) if d_te.size else 0.0,
            "plan_minus_truth_TE_sum_MJ": float(-d_te.sum() / 1e6) if d_te.size else 0.0,
            "track_err_m_p50": float(np.percentile(self.track_err_m, 50)) if self.track_err_m else 0.0,
            "track_err_m_max": float(max(self.track_err_m)) if self.track_err_m else 0.0,
            "curtailed_MJ": float(self.aux[:, 3].sum() / 1e6),
            "solar_in_MJ": float(self.aux[:, 0].sum() / 1e6),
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
    x0: np.ndarray | None = None,
    solver: NmpcSolver | None = None,
    ipopt_extra: dict[str, Any] | None = None,
    progress: bool = False,
) -> StandaloneResult:
    """Fly ``hours`` of the season's day from dawn (+ ``start_offset_s``) with the NMPC.

    ``x0`` defaults to the dawn state of the baselines (Table 10: the trim orbit at h_min,
    battery at 20 %), also when starting later.  Returns the truth at every second and the
    solve statistics.
    """
    from gcs_planner.baselines import initial_state

    tic = time.perf_counter()
    p = params or load_params()
    cfg = config or (solver.config if solver else NmpcConfig())
    se = get_season(season)
    trim_solver = TrimSolver(p)
    nmpc = solver or NmpcSolver(p, cfg, trim_solver=trim_solver, ipopt_extra=ipopt_extra)
    t_start = dawn_utc(se, p.site) + start_offset_s
    shift = nmpc.grid.shift_s
    chunk = 10
    n_periods = int(round(hours * 3600.0 / shift))
    steps_per_period = int(round(shift))
    if abs(shift - steps_per_period) > 1e-9 or steps_per_period % chunk:
        raise ValueError(f"shift_s ({shift}) must be a whole multiple of {chunk} s for the 1 s truth loop")
    sun = SunTable.compute(p.site, p.solar, t_start - 600.0, t_start + n_periods * shift + nmpc.grid.horizon_s + 600.0)
    loop = ClosedLoop(p, 1.0, DEFAULT_RATES, chunks=(chunk, 1))
    no_wind = np.zeros((2, chunk))
    trim = trim_solver.min_power_orbit()
    x = np.asarray(x0, float).copy() if x0 is not None else initial_state(p, trim_solver)
    u_prev = np.array([trim.thrust, trim.alpha, trim.bank])
    u_cmd = u_prev.copy()  # the autopilot's last (rate-limited) command
    h0 = p.limits.h_min
    n = n_periods * steps_per_period
    states = np.empty((n + 1, 7))
    aux = np.empty((n, 9))
    states[0] = x
    res = StandaloneResult(season=season, transcription=cfg.transcription, t=t_start + np.arange(n + 1.0), states=states,
                           aux=aux, h0=h0, mass_g=p.mass * p.atmosphere.g)
    last_good: NmpcSolution | None = None
    for k in range(n_periods):
        t = t_start + k * shift
        sol = nmpc.solve(x, u_prev, t, sun, h0, warm=last_good)
        spent = sol.solve_s
        outcome = "ok"
        if not sol.success:
            sol = nmpc.solve_cold(x, u_prev, t, sun, h0)
            spent += sol.solve_s
            outcome = "cold-retry" if sol.success else "failed"
        res.solve_s.append(spent)
        res.iterations.append(sol.iterations)
        res.statuses.append(sol.return_status)
        res.warm_started.append(sol.warm_started)
        plan: NmpcSolution | None = None
        if sol.success:
            plan = sol
            last_good = sol
        elif last_good is not None and last_good.t[-1] >= t + shift:
            plan = last_good
            outcome = "tail"
        else:
            outcome = "orbit"
        res.outcomes.append(outcome)
        i0 = k * steps_per_period
        err = 0.0
        for c in range(steps_per_period // chunk):
            tc = t + c * chunk + np.arange(chunk, dtype=float)
            sun_cols = np.vstack(list(sun.sample(tc)))
            if plan is not None:
                refs = plan.track_refs(tc)
                xs, ax = loop.track(np.concatenate([x, u_cmd]), refs, sun_cols, no_wind)
                err = max(err, float(np.max(np.hypot(np.r_[x[0], xs[0, :-1]] - refs[0], np.r_[x[1], xs[1, :-1]] - refs[1]))))
            else:
                ref = OrbitRef(trim.V, 0.0, max(x[2], h0), 1.0, nmpc.station.radius, trim.thrust, trim.alpha, trim.bank)
                xs, ax = loop.orbit(np.concatenate([x, u_cmd]), ref, sun_cols, no_wind)
            j = i0 + c * chunk
            states[j + 1 : j + chunk + 1] = xs[:7].T
            aux[j : j + chunk] = ax.T
            x, u_cmd = xs[:7, -1], xs[7:, -1]
        # the previous applied controls for the next first move: the plan's feed-forward at
        # the hand-over (what the plan applied; the autopilot's feedback is not the plan's), or
        # the last command when no plan was flown
        t_next = t + shift
        if plan is not None:
            u_prev = plan.track_refs(np.array([t_next]))[6:9, 0]
        else:
            u_prev = aux[i0 + steps_per_period - 1, 5:8].copy()
        if plan is not None:
            res.track_err_m.append(err)
            e_p, h_p = plan.predicted_energy(t + shift)
            res.predicted_te.append(e_p + res.mass_g * (h_p - h0))
            res.flown_te.append(x[6] + res.mass_g * (x[2] - h0))
        if progress and (k % 45 == 0 or k == n_periods - 1):
            hrs = (k + 1) * shift / 3600.0
            print(
                f"  {hrs:5.2f} h  E {x[6] / 1e6:7.2f} MJ  h {x[2]:8.1f} m  r {math.hypot(x[0], x[1]):6.0f} m"
                f"  solve {spent:.3f} s  it {sol.iterations:3d}  {outcome}",
                file=sys.stderr, flush=True,
            )
    res.wall_s = time.perf_counter() - tic
    return res


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m gcs_planner.nmpc.standalone", description=__doc__.split("\n\n")[0])
    ap.add_argument("--season", default="winter", choices=list(SEASONS))
    ap.add_argument("--hours", type=float, default=24.0)
    ap.add_argument("--start-hour", type=float, default=0.0, help="start this many hours after dawn")
    ap.add_argument("--transcription", default="implicit-euler", choices=TRANSCRIPTIONS)
    ap.add_argument("--rk4-substeps", type=int, default=4)
    ap.add_argument("--radau-degree", type=int, default=3)
    ap.add_argument("--params", default="martin2018", help="preset or TOML file of the aircraft")
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    ap.add_argument("--progress", action="store_true")
    a = ap.parse_args(argv)
    cfg = NmpcConfig(transcription=a.transcription, rk4_substeps=a.rk4_substeps, radau_degree=a.radau_degree)
    r = run_day(a.season, a.hours, params=load_params(a.params), config=cfg, start_offset_s=a.start_hour * 3600.0, progress=a.progress)
    s = r.summary()
    if a.json:
        print(json.dumps(s))
    else:
        for k, v in s.items():
            print(f"{k:36s} {v:.4g}" if isinstance(v, float) else f"{k:36s} {v}")
    return 0 if s["n_orbit"] == 0 else 1


if __name__ == "__main__":
    raise SystemExit(main())

"""The plain receding-horizon loops: the yardsticks the product's speed is measured against.

What someone writes first with CasADi for the paper's NMPC, and nothing more: the same NLP
(:func:`~gcs_planner.nmpc.solver.horizon_nlp`: eq. (27), the configured transcription, the
same scaling, bounds and IPOPT tolerances), ``nlpsol('ipopt')`` built once, solved cold once
from the trim orbit, then every 80 s from the measured state with the previous solution
shifted by one period (primal only, its last block repeated; IPOPT's default barrier start),
and the plan flown for 80 s by the vehicle's autopilot on the 1 s RK4 truth
(:class:`~sitl_aircraft.integrator.ClosedLoop`).  No SITL process, no MAVLink, no recording,
no state prediction, no failure policy (a failed solve's plan is flown as it is).

``warm=True`` is the well-warm-started plain loop, the fastest plain baseline: the published
runs' implicit Euler at 8 s, IPOPT + MUMPS at ``tol`` 1e-6, and from the second solve on the
previous solution's primal AND dual values shifted by one period (their last block repeated) as
IPOPT's warm start (``warm_start_init_point``, ``mu_init`` 1e-5, the pushes 1e-6).

``gcs-planner benchmark`` runs both and a full rehearsal in one process, one after the other,
and prints the ratio of the rehearsal's wall time to each.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from gcs_planner.nmpc.config import NmpcConfig
from gcs_planner.nmpc.problem import BLOCK_U, BLOCK_X, NmpcProblem
from gcs_planner.nmpc.solver import SUCCESS_STATUSES, horizon_nlp
from gcs_planner.nmpc.transcription import make_transcription
from gcs_planner.nmpc.warmstart import OrbitGuess, fill_slacks
from sitl_aircraft.integrator import DEFAULT_RATES, ClosedLoop
from sitl_aircraft.layout import AUGMENTED, STATE
from sitl_aircraft.mission import Station, TimingGrid, dawn_utc
from sitl_aircraft.mission import season as get_season
from sitl_aircraft.params import AircraftParams, load_params
from sitl_aircraft.sun import SunTable
from sitl_aircraft.trajectory import Trajectory
from sitl_aircraft.trim import TrimSolver, initial_state

__all__ = ["PlainResult", "plain_day", "WARM_TOL", "WARM_MU_INIT"]

#: The warm-started plain loop's IPOPT tolerance, barrier start and warm-start pushes.
WARM_TOL = 1e-6
WARM_MU_INIT = 1e-5
WARM_PUSH = 1e-6


@dataclass(frozen=True)
class PlainResult:
    """A flown plain loop: wall time ``wall_s`` (s, NLP build included), the battery at the end
    ``E_end_J``, the per-solve wall times ``solve_s`` (s) and IPOPT iterations, and how many
    solves did not succeed."""

    wall_s: float
    build_s: float
    E_end_J: float
    solve_s: np.ndarray
    iterations: np.ndarray
    n_failed: int

    def summary(self) -> dict[str, float]:
        return {
            "wall_s": self.wall_s,
            "build_s": self.build_s,
            "E_end_MJ": self.E_end_J / 1e6,
            "n_solves": int(self.solve_s.size),
            "n_failed": self.n_failed,
            "solve_s_total": float(self.solve_s.sum()),
            "solve_s_p50": float(np.percentile(self.solve_s, 50)),
            "solve_s_p95": float(np.percentile(self.solve_s, 95)),
            "iter_mean": float(self.iterations.mean()),
        }


def plain_day(
    season: str = "winter",
    hours: float = 24.0,
    *,
    params: AircraftParams | None = None,
    config: NmpcConfig | None = None,
    warm: bool = False,
) -> PlainResult:
    """Fly ``hours`` of the season's day from dawn (Table 10 state) with the plain loop
    (``warm``: the well-warm-started one, module docstring; ``config`` then defaults to implicit
    Euler)."""
    import casadi as ca

    tic = time.perf_counter()
    p = params or load_params()
    cfg = config or (NmpcConfig(transcription="implicit-euler") if warm else NmpcConfig())
    grid = TimingGrid()
    problem = NmpcProblem(p, cfg, grid, Station.of(p))
    tr = make_transcription(problem)
    nlp = horizon_nlp(problem, tr)
    ip = cfg.ipopt
    opts = {
        "expand": True,
        "print_time": False,
        "error_on_fail": False,
        "ipopt.sb": "yes",
        "ipopt.print_level": 0,
        "ipopt.linear_solver": ip.linear_solver,
        "ipopt.tol": WARM_TOL if warm else ip.tol,
        "ipopt.acceptable_tol": ip.acceptable_tol,
        "ipopt.acceptable_iter": ip.acceptable_iter,
        "ipopt.constr_viol_tol": ip.constr_viol_tol,
        "ipopt.max_iter": ip.max_iter,
        "ipopt.max_cpu_time": ip.max_cpu_time,
    }
    solver = ca.nlpsol("plain", "ipopt", nlp.nlp, opts)
    warm_solver = None
    if warm:
        push = WARM_PUSH
        warm_opts = dict(
            opts,
            **{
                "ipopt.warm_start_init_point": "yes",
                "ipopt.mu_init": WARM_MU_INIT,
                "ipopt.warm_start_bound_push": push,
                "ipopt.warm_start_mult_bound_push": push,
                "ipopt.warm_start_slack_bound_push": push,
                "ipopt.warm_start_bound_frac": push,
                "ipopt.warm_start_slack_bound_frac": push,
            },
        )
        warm_solver = ca.nlpsol("plain_warm", "ipopt", nlp.nlp, warm_opts)
    build_s = time.perf_counter() - tic
    t0 = dawn_utc(get_season(season), p.site)
    sun = SunTable.of_days(p.site, p.solar, t0 - 3600.0, t0 + (hours + 2.0) * 3600.0)
    trim = TrimSolver(p)
    x = initial_state(p, trim)
    tmin = trim.min_power_orbit()
    xa = np.concatenate([x, [tmin.thrust, tmin.alpha, tmin.bank]])
    truth = ClosedLoop(p, 1.0, DEFAULT_RATES)
    n, shift = problem.n, grid.shift_steps
    period = int(round(grid.shift_s))
    w = OrbitGuess(problem, trim).guess(x, t0, sun, xa[7:], tr).w
    solve_s, iters, failed = [], [], 0
    lam: tuple[np.ndarray, np.ndarray] | None = None
    t = t0
    for _ in range(int(np.ceil(hours * 3600.0 / grid.shift_s - 1e-9))):
        x, u_prev = xa[AUGMENTED.state], xa[7:]
        fill_slacks(problem, w, u_prev)
        sun_nodes = np.vstack(list(sun.sample(t + grid.node_s * np.arange(n + 1))))
        s0 = time.perf_counter()
        z0 = np.clip(w.ravel() / nlp.scale, nlp.lbx, nlp.ubx)
        par = nlp.params(
            problem.pack_params(x, u_prev, tuple(sun_nodes), p.limits.h_min), z0, cfg.prox_weight if iters else 0.0
        )
        args = dict(x0=z0, p=par, lbx=nlp.lbx, ubx=nlp.ubx, lbg=nlp.lbg, ubg=nlp.ubg)
        use = solver
        if warm_solver is not None and lam is not None:
            args.update(lam_x0=lam[0].ravel(), lam_g0=lam[1].ravel())
            use = warm_solver
        res = use(**args)
        solve_s.append(time.perf_counter() - s0)
        st = use.stats()
        iters.append(int(st.get("iter_count", -1)))
        failed += st.get("return_status") not in SUCCESS_STATUSES
        w = (np.asarray(res["x"]).ravel() * nlp.scale).reshape(n, -1)
        plan = Trajectory(t0=t, dt=grid.node_s, states=np.vstack([x, w[:, BLOCK_X]]), controls=w[:, BLOCK_U].copy())
        times = t + np.arange(period, dtype=float)
        xs, _ = truth.track(xa, plan.references(times), np.vstack(list(sun.sample(times))), np.zeros((2, period)))
        xa = xs[:, -1].copy()
        t += period
        w = np.vstack([w[shift:], np.repeat(w[-1:], shift, axis=0)])  # shifted, the last block held
        if warm_solver is not None:  # the multipliers shifted the same way, block by block
            lx = np.asarray(res["lam_x"]).reshape(n, -1)
            lg = np.asarray(res["lam_g"]).reshape(n, -1)
            lam = tuple(np.vstack([a[shift:], np.repeat(a[-1:], shift, axis=0)]) for a in (lx, lg))
    return PlainResult(
        wall_s=time.perf_counter() - tic,
        build_s=build_s,
        E_end_J=float(xa[STATE.E]),
        solve_s=np.array(solve_s),
        iterations=np.array(iters),
        n_failed=int(failed),
    )

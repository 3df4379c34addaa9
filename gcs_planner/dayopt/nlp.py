"""One NLP over a whole day on one grid: the NMPC's blocks, transcription and constraints,
mapped over the stages.

The decision variables are the NMPC's blocks (:mod:`gcs_planner.nmpc.problem`: controls,
l1 slacks, the state at the right node, transcription extras), N of them for the whole span;
the parameters are the initial state, the previous guidance controls and the sun at every
node (and, in a ``windy`` NLP, the wind at every node: the ground track carried by it as the
NMPC's and the truth's are).  One stage function (the transcription's defects and power balance, the soft and hard
station radius, the move limits; and the stage's l1 cost) is built in SX from
:class:`~gcs_planner.nmpc.problem.NmpcProblem` and :mod:`gcs_planner.nmpc.transcription`
and mapped over the N stages (``Function.map``), so building a 10 800-stage NLP takes seconds.

Objective: maximise the end-of-span battery energy E_N (``objective="battery"``) or the total
energy E_N + m g (h_N - h_min) (``"total"``), in MJ, minus ``move_weight`` times the NMPC's
l1 move costs (a regulariser: the end energy alone leaves the controls free wherever the
battery is full).  The soft station radius is a constraint at every node (its slack fixed at
0): the NMPC's 10 MJ per metre and node makes it one in effect, and as a cost it would
outweigh the end energy by orders of magnitude; the hard radius stays as it is.  The move
weight is a parameter of the NLP: :meth:`DayNlp.solve` can re-solve with a smaller one from a
solution and its multipliers (IPOPT's warm start), a homotopy on the regulariser.  Over a grid step of dt
the move limits are the NMPC's per-8 s limits times dt / 8 s (the same rates).
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from gcs_planner.nmpc.config import NmpcConfig
from gcs_planner.nmpc.problem import (
    BLOCK_EXTRA,
    BLOCK_S,
    BLOCK_U,
    BLOCK_X,
    CONTROL_SCALE,
    MOVES,
    N_ENV,
    N_G,
    N_G_MOVES,
    N_G_STATION,
    N_S,
    N_SUN,
    N_X,
    RADIUS_G_SCALE,
    SLACK,
    SLACK_SCALE,
    STATE_SCALE,
    NmpcProblem,
)
from gcs_planner.nmpc.solver import SUCCESS_STATUSES
from gcs_planner.nmpc.transcription import Transcription, make_transcription
from sitl_aircraft.layout import STATE
from sitl_aircraft.mission import Station
from sitl_aircraft.params import AircraftParams

__all__ = ["DayNlp", "GridSolution", "OBJECTIVES", "NMPC_NODE_S"]

OBJECTIVES = ("battery", "total")
#: The grid step the NMPC's move limits and radius weight are given for, s.
NMPC_NODE_S = 8.0
#: IPOPT from a solution and its multipliers (the regulariser's homotopy): the barrier where
#: the previous solve stopped, the start left where it is.
#: The homotopy's re-solve (``solve(warm=...)``) is capped at 400 iterations: the ones that
#: converged took 17-71 (docs/design.md, "Day optimum"); one that has not by then is dropped
#: (``DayOptimum.final`` keeps the solution it started from).
WARM_IPOPT = {
    "warm_start_init_point": "yes",
    "mu_init": 1e-6,
    "warm_start_bound_push": 1e-9,
    "warm_start_slack_bound_push": 1e-9,
    "warm_start_mult_bound_push": 1e-9,
    "max_iter": 400,
}


def stage_problem(params: AircraftParams, config: NmpcConfig, station: Station, dt: float) -> NmpcProblem:
    """The NMPC's problem (model functions, bounds, scales) with grid step ``dt``: the
    transcription only reads ``dt`` (the NMPC's grid type stops at 60 s nodes and 2 h)."""
    pb = NmpcProblem(params, config, station=station)
    pb.dt = float(dt)
    return pb


@dataclass
class GridSolution:
    """One solve on one grid: blocks (N, nb) physical, IPOPT's status, iterations, wall time."""

    dt: float
    t0: float
    x0: np.ndarray
    w: np.ndarray
    status: str
    success: bool
    iterations: int
    solve_s: float
    build_s: float
    n_var: int
    objective: float
    move_weight: float = 0.0
    lam_x: np.ndarray | None = None  # IPOPT's multipliers (scaled variables), for a warm start
    lam_g: np.ndarray | None = None

    @property
    def states(self) -> np.ndarray:
        """(N+1, 7): node 0 = x0."""
        return np.vstack([self.x0, self.w[:, BLOCK_X]])

    @property
    def controls(self) -> np.ndarray:
        return self.w[:, BLOCK_U].copy()

    @property
    def times(self) -> np.ndarray:
        return self.t0 + self.dt * np.arange(self.w.shape[0] + 1)


class DayNlp:
    """The NLP for ``n`` steps of ``dt`` s, built once (``nlpsol('ipopt', ...)`` on the mapped MX
    graph: ``expand=True`` evaluates about three times faster but takes minutes to build a day)."""

    def __init__(
        self,
        params: AircraftParams,
        config: NmpcConfig,
        station: Station,
        dt: float,
        n: int,
        *,
        objective: str = "battery",
        move_weight: float = 0.01,
        ipopt: dict[str, Any] | None = None,
        expand: bool = False,
        windy: bool = False,
    ) -> None:
        import casadi as ca

        if objective not in OBJECTIVES:
            raise ValueError(f"unknown objective {objective!r}; choose one of {', '.join(OBJECTIVES)}")
        tic = time.perf_counter()
        self.params, self.config, self.station, self.dt, self.n = params, config, station, float(dt), int(n)
        self.move_weight = float(move_weight)
        self.windy = bool(windy)
        ne = N_ENV if windy else N_SUN  # a node's environment: the sun, then (windy) the wind
        pb = self.problem = stage_problem(params, config, station, dt)
        tr: Transcription = make_transcription(pb)
        self.transcription = tr
        nb = self.nb = BLOCK_EXTRA + tr.n_extra
        scale_blk = np.concatenate([CONTROL_SCALE, SLACK_SCALE, STATE_SCALE, tr.extra_scale])
        self.scale_blk = scale_blk
        costs = pb.move_costs.copy()
        costs[SLACK.s_r] = 0.0  # the soft radius is a constraint here (its slack is fixed at 0)
        r_soft, r_hard = station.radius, station.radius_hard

        # ---- one stage: (w_k scaled, x_k, u_{k-1} guidance, sun_k, sun_k+1) -> (g_k, cost_k)
        zk = ca.SX.sym("zk", nb)
        xp = ca.SX.sym("x_prev", N_X)
        up = ca.SX.sym("u_prev", N_G)
        sk, sk1 = ca.SX.sym("sun_k", ne), ca.SX.sym("sun_k1", ne)
        w = zk * ca.DM(scale_blk)
        u, s, x, ex = w[BLOCK_U], w[BLOCK_S], w[BLOCK_X], w[BLOCK_EXTRA:nb]
        gd, gp = tr.defects(xp, x, u, sk, sk1, ex)
        r2 = x[STATE.x] * x[STATE.x] + x[STATE.y] * x[STATE.y]
        g = list(gd) + list(gp)
        g.append(((r2 - r_soft * r_soft) / (2.0 * r_soft) - s[SLACK.s_r]) / RADIUS_G_SCALE)
        g.append(r2 / (r_hard * r_hard) - 1.0)
        for j, (i, k) in enumerate(MOVES):
            du = u[i] - up[j]
            g.append((s[k] + du) / SLACK_SCALE[k])
            g.append((s[k] - du) / SLACK_SCALE[k])
        cost = sum(float(costs[i]) * s[i] for i in range(N_S))
        stage = ca.Function("day_stage", [zk, xp, up, sk, sk1], [ca.vertcat(*g), cost])
        self.ng = int(stage.size1_out(0))

        # ---- the whole span, mapped
        N = self.n
        Z = ca.MX.sym("z", nb * N)
        P = ca.MX.sym("p", N_X + N_G + ne * (N + 1) + 1)
        x0, u0 = P[0:N_X], P[N_X : N_X + N_G]
        sun = ca.reshape(P[N_X + N_G : N_X + N_G + ne * (N + 1)], ne, N + 1)
        mw = P[-1]  # the move weight
        Zm = ca.reshape(Z, nb, N)
        Wm = Zm * ca.repmat(ca.DM(scale_blk), 1, N)
        Xs = Wm[BLOCK_X.start : BLOCK_X.stop, :]
        Ug = Wm[[BLOCK_U.start + i for i, _ in MOVES], :]
        Xprev = ca.horzcat(x0, Xs[:, : N - 1]) if N > 1 else x0
        Uprev = ca.horzcat(u0, Ug[:, : N - 1]) if N > 1 else u0
        G, C = stage.map(N, "serial")(Zm, Xprev, Uprev, sun[:, :N], sun[:, 1:])
        xN = Xs[:, N - 1]
        e_end = xN[STATE.E]
        if objective == "total":
            e_end = e_end + pb.mass_g * (xN[STATE.h] - params.limits.h_min)
        f = -e_end / 1e6 + mw * ca.sum2(C)
        self.n_var = nb * N
        nlp = {"x": Z, "p": P, "f": f, "g": ca.vec(G)}
        opts = {
            "expand": expand,
            "print_time": False,
            "error_on_fail": False,
            "calc_lam_p": False,
            "ipopt.sb": "yes",
            "ipopt.print_level": 0,
            "ipopt.linear_solver": config.ipopt.linear_solver,
            "ipopt.tol": 1e-6,
            "ipopt.acceptable_tol": 1e-4,
            "ipopt.acceptable_iter": 10,
            "ipopt.constr_viol_tol": 1e-6,
            "ipopt.max_iter": 3000,
            "ipopt.max_cpu_time": 3600.0,
            "ipopt.mu_strategy": "monotone",
        }
        if config.ipopt.linear_solver == "mumps" and not config.ipopt.mumps_scaling:
            opts.update({"ipopt.mumps_scaling": 0, "ipopt.mumps_permuting_scaling": 0})
        opts.update({f"ipopt.{k}": v for k, v in (ipopt or {}).items()})
        self.solver = ca.nlpsol("day_opt", "ipopt", nlp, opts)
        self._nlp, self._opts = nlp, opts
        self._warm_solver: Any = None

        # ---- bounds (scaled), by block; constraint bounds by block
        lbx, ubx = pb.state_bounds()
        lbu, ubu = pb.control_bounds()
        lbs, ubs = pb.slack_bounds()
        ubs = ubs.copy()
        ubs[: SLACK.s_r] *= self.dt / NMPC_NODE_S
        ubs[SLACK.s_r] = 0.0
        lbe, ube = tr.extra_bounds()
        self.lb_blk = np.concatenate([lbu, lbs, lbx, lbe]) / scale_blk
        self.ub_blk = np.concatenate([ubu, ubs, ubx, ube]) / scale_blk
        nd, npw = tr.n_dyn, tr.n_pow
        lbg = np.concatenate([np.zeros(nd), np.zeros(npw), np.full(N_G_STATION, -np.inf), np.zeros(N_G_MOVES)])
        ubg = np.concatenate([np.zeros(nd), np.full(npw, np.inf), np.zeros(N_G_STATION), np.full(N_G_MOVES, np.inf)])
        assert lbg.size == self.ng
        self.lbg, self.ubg = np.tile(lbg, N), np.tile(ubg, N)
        self.build_s = time.perf_counter() - tic

    def warm_solver(self) -> Any:
        """The same NLP with IPOPT started from given primal and dual values (built once)."""
        import casadi as ca

        if self._warm_solver is None:
            opts = {**self._opts, **{f"ipopt.{k}": v for k, v in WARM_IPOPT.items()}}
            self._warm_solver = ca.nlpsol("day_opt_warm", "ipopt", self._nlp, opts)
        return self._warm_solver

    def solve(
        self,
        t0: float,
        x0: np.ndarray,
        u_prev: np.ndarray,
        sun_nodes: np.ndarray,
        guess: np.ndarray,
        *,
        first_move_free: bool = False,
        move_weight: float | None = None,
        warm: GridSolution | None = None,
        wind_nodes: np.ndarray | None = None,
    ) -> GridSolution:
        """Solve from state ``x0`` (7) at UNIX ``t0``; ``u_prev`` the guidance controls before
        (T, alpha, bank); ``sun_nodes`` (5, N+1); ``guess`` (N, nb) physical blocks.
        ``first_move_free``: no move limit on the first step (``u_prev`` unknown).
        ``move_weight``: replaces the one given at construction.  ``warm``: a solution of this
        NLP whose multipliers start IPOPT (:data:`WARM_IPOPT`; ``guess`` should be its blocks).
        ``wind_nodes`` (2, N+1): the wind (north, east, m/s) at the nodes, required by a
        ``windy`` NLP (the ground track carried by it, linear between the nodes)."""
        N, nb = self.n, self.nb
        env = np.asarray(sun_nodes, float)
        if self.windy:
            if wind_nodes is None or np.shape(wind_nodes) != (2, N + 1):
                raise ValueError(f"a windy day NLP needs the wind at its {N + 1} nodes, (2, {N + 1})")
            env = np.vstack([env, np.asarray(wind_nodes, float)])
        lbx, ubx = np.tile(self.lb_blk, N), np.tile(self.ub_blk, N)
        if first_move_free:
            ubx[BLOCK_S.start : BLOCK_S.start + SLACK.s_r] = np.inf
        z0 = np.clip(np.asarray(guess, float).ravel() / np.tile(self.scale_blk, N), lbx, ubx)
        mw = self.move_weight if move_weight is None else float(move_weight)
        p = np.concatenate([x0, np.asarray(u_prev, float)[:N_G], env.T.ravel(), [mw]])
        solver = self.solver if warm is None else self.warm_solver()
        lam = {} if warm is None else {"lam_x0": warm.lam_x, "lam_g0": warm.lam_g}
        tic = time.perf_counter()
        res = solver(x0=z0, p=p, lbx=lbx, ubx=ubx, lbg=self.lbg, ubg=self.ubg, **lam)
        wall = time.perf_counter() - tic
        st = solver.stats()
        status = str(st.get("return_status", "unknown"))
        z = np.asarray(res["x"]).ravel()
        ok = bool(st.get("success", False)) and status in SUCCESS_STATUSES and bool(np.all(np.isfinite(z)))
        w = (z * np.tile(self.scale_blk, N)).reshape(N, nb)
        return GridSolution(
            dt=self.dt,
            t0=t0,
            x0=np.asarray(x0, float).copy(),
            w=w,
            status=status,
            success=ok,
            iterations=int(st.get("iter_count", -1)),
            solve_s=wall,
            build_s=self.build_s,
            n_var=self.n_var,
            objective=float(res["f"]),
            move_weight=mw,
            lam_x=np.asarray(res["lam_x"]).ravel(),
            lam_g=np.asarray(res["lam_g"]).ravel(),
        )

"""The NMPC solver: eq. (27) transcribed (or the coverage objective of
:mod:`gcs_planner.nmpc.config`), built ONCE with ``nlpsol('ipopt', ..., expand=True)``
and re-solved with new parameters (initial state, previous controls, sun at the nodes, h0).

Two IPOPT instances share the one NLP: a cold one (trim-orbit guess, ``mu_init`` large) and a
warm one (``warm_start_init_point yes``, small ``mu_init``) fed the shifted previous solution,
primal and dual.  Both are created in the constructor; :attr:`NmpcSolver.n_builds` counts NLP
constructions (always 1).  Their NLP functions run compiled to machine code where this
machine has them compiled (:mod:`gcs_planner.nmpc.compiled`: the same iterates, 14-16 % less
time an iteration), else on CasADi's virtual machine.

Between IPOPT iterations the solver calls :attr:`NmpcSolver.on_iteration` (when set; an
IPOPT ``iteration_callback``): the planner loop drains the vehicle link there, so telemetry is
recorded (and flushed) while a long solve runs, not left in the socket buffer.

A failed solve is not an exception: the :class:`NmpcSolution` says ``success=False`` with
IPOPT's ``return_status``; the caller applies the failure policy (retry cold with
:meth:`NmpcSolver.solve_cold`, then the previous plan's tail, then the orbit).
:class:`NmpcError` is raised for unusable input (a state outside the sun table, NaNs).
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from gcs_planner.nmpc import compiled
from gcs_planner.nmpc.buffered import BufferedFunction
from gcs_planner.nmpc.config import NmpcConfig
from gcs_planner.nmpc.fit import fit_to_aircraft
from gcs_planner.nmpc.problem import (
    BLOCK_EXTRA,
    BLOCK_S,
    BLOCK_U,
    BLOCK_X,
    CONTROL_SCALE,
    MOVES,
    N_G,
    N_G_MOVES,
    N_G_STATION,
    N_S,
    N_SUN,
    N_WIND,
    N_X,
    RADIUS_G_SCALE,
    SLACK,
    SLACK_SCALE,
    STATE_SCALE,
    NmpcProblem,
)
from gcs_planner.nmpc.transcription import Transcription, make_transcription
from gcs_planner.nmpc.warmstart import OrbitGuess, TailRollout, WarmStart, fill_slacks, shift_warm
from sitl_aircraft.layout import STATE
from sitl_aircraft.mission import Station, TimingGrid
from sitl_aircraft.model import sensor
from sitl_aircraft.params import AircraftParams
from sitl_aircraft.sun import SunTable
from sitl_aircraft.trajectory import Trajectory
from sitl_aircraft.trim import TrimSolver

log = logging.getLogger(__name__)

__all__ = ["NmpcError", "NmpcSolution", "NmpcSolver", "HorizonNlp", "horizon_nlp", "SUCCESS_STATUSES"]

SUCCESS_STATUSES = ("Solve_Succeeded", "Solved_To_Acceptable_Level")
TWO_PI = 2.0 * math.pi
#: The block entries the proximal term (NmpcConfig.prox_weight) holds near the warm start: T, alpha, bank.
PROX_CONTROLS = tuple(BLOCK_U.start + i for i, _ in MOVES)


class NmpcError(RuntimeError):
    """The NMPC could not be set up or called with the given input (not a failed solve)."""


@dataclass
class NmpcSolution:
    """One solve.  ``trajectory``: the planned horizon (node 0 = the given initial state,
    heading continuous with it; states x..E, controls T, alpha, bank, P_battery held on
    [t_k, t_{k+1})); IPOPT's ``return_status`` and ``iterations``; ``solve_s`` wall time of
    the call; ``objective`` as IPOPT saw it without the proximal term (scaled eq. 27); ``warm`` the data for the next
    warm start; ``warm_started`` whether this solve was; ``slacks`` (N, 4) the l1 slacks."""

    trajectory: Trajectory
    success: bool
    return_status: str
    iterations: int
    solve_s: float
    objective: float
    warm: WarmStart | None
    warm_started: bool = False
    slacks: np.ndarray = field(default_factory=lambda: np.zeros((0, N_S)))


def _iteration_hook_class() -> type:
    import casadi as ca

    class IterationHook(ca.Callback):
        """IPOPT's iteration callback: calls the solver's ``on_iteration`` (never stops the solve)."""

        def __init__(self, solver: "NmpcSolver", nx: int, ng: int, npar: int) -> None:
            ca.Callback.__init__(self)
            self._solver, self._dims = solver, {"x": nx, "lam_x": nx, "g": ng, "lam_g": ng, "lam_p": npar, "f": 1}
            self.construct("nmpc_iteration", {})

        def get_n_in(self) -> int:
            return ca.nlpsol_n_out()

        def get_n_out(self) -> int:
            return 1

        def get_name_in(self, i: int) -> str:
            return ca.nlpsol_out(i)

        def get_name_out(self, i: int) -> str:
            return "ret"

        def get_sparsity_in(self, i: int) -> Any:
            return ca.Sparsity.dense(self._dims.get(ca.nlpsol_out(i), 0), 1)  # must match the NLP's

        def eval(self, arg: Any) -> list:
            fn = self._solver.on_iteration
            if fn is not None:
                try:
                    fn()
                except Exception:  # noqa: BLE001 - a bug in the hook must not stop the solve
                    self._solver.iteration_hook_errors += 1
                    logging.getLogger(__name__).exception("bug in the NMPC iteration hook")
            return [0]

    return IterationHook


def _IterationHook(solver: "NmpcSolver", nx: int, ng: int, npar: int) -> Any:  # noqa: N802 (a class made on first use)
    global _HOOK_CLASS
    if _HOOK_CLASS is None:
        _HOOK_CLASS = _iteration_hook_class()
    return _HOOK_CLASS(solver, nx, ng, npar)


_HOOK_CLASS: type | None = None
#: Build the solvers with the iteration callback (False: without, for measuring its cost).
ITERATION_CALLBACK = True
#: The IPOPT interface's derivative options and the functions of a built solver that hold them
#: (CasADi's ``nlpsol`` takes them instead of generating its own): a second solver of the same
#: NLP is built from the first's.
DERIVATIVES = {"grad_f": "nlp_grad_f", "jac_g": "nlp_jac_g", "hess_lag": "nlp_hess_l"}
#: Every how many IPOPT iterations the callback runs (each call copies the iterate into Python,
#: about 0.1-0.3 ms here; an iteration takes 3-10 ms).
ITERATION_CALLBACK_STEP = 3


@dataclass(frozen=True)
class HorizonNlp:
    """Eq. (27) transcribed on the horizon: the CasADi NLP ``nlp`` (``x``: the N blocks scaled,
    ``p``: :meth:`NmpcProblem.pack_params`, ``f``, ``g``), the block scales ``scale`` (physical =
    scaled x scale) and the scaled bounds ``lbx``/``ubx``/``lbg``/``ubg``."""

    nlp: dict[str, Any]
    scale: np.ndarray
    lbx: np.ndarray
    ubx: np.ndarray
    lbg: np.ndarray
    ubg: np.ndarray
    n_blocks: int
    prox: bool = False

    def params(self, p: np.ndarray, z_ref: np.ndarray, prox_weight: float) -> np.ndarray:
        """The NLP's parameter vector: ``p`` (:meth:`NmpcProblem.pack_params`), then, when the
        NLP has the proximal term (``prox``), its weight and the guidance controls of the
        reference ``z_ref`` (scaled decision variables: the warm start)."""
        if not self.prox:
            return p
        ref = np.asarray(z_ref, float).reshape(self.n_blocks, -1)[:, PROX_CONTROLS]
        return np.concatenate([p, [float(prox_weight)], ref.ravel()])

    def prox_term(self, z: np.ndarray, z_ref: np.ndarray, prox_weight: float) -> float:
        """The proximal term's value at ``z`` (in the units of ``f``), so that eq. (27)'s
        objective is ``f`` minus it."""
        if not self.prox or prox_weight == 0.0:
            return 0.0
        d = (np.asarray(z, float) - np.asarray(z_ref, float)).reshape(self.n_blocks, -1)[:, PROX_CONTROLS]
        return 0.5 * float(prox_weight) * float(np.sum(d * d))


def horizon_nlp(pb: NmpcProblem, tr: Transcription) -> HorizonNlp:
    """The one NLP of the receding horizon for ``pb`` with transcription ``tr`` (block layout of
    :mod:`gcs_planner.nmpc.problem`); every solver of it (:class:`NmpcSolver`, the benchmark's
    plain loop) is built from this."""
    import casadi as ca

    cfg = pb.config
    coverage, energy = _objective_terms(pb)
    e_cap, c_max = pb.params.battery.capacity, pb.params.sensor.c_max
    n = pb.n
    nb = BLOCK_EXTRA + tr.n_extra
    ng = tr.n_dyn + tr.n_pow + N_G_STATION + N_G_MOVES
    scale_blk = np.concatenate([CONTROL_SCALE, SLACK_SCALE, STATE_SCALE, tr.extra_scale])
    z = ca.SX.sym("z", n * nb)
    par = ca.SX.sym("p", pb.n_par)
    x0, u_prev, suns, h0 = pb.unpack_params(par)
    wind = pb.wind_of(par)
    suns = [ca.vertcat(s, wind) for s in suns]  # each node's environment: the sun, then the wind (NmpcProblem.rates)
    costs = pb.move_costs
    r_soft, r_hard = pb.station.radius, pb.station.radius_hard
    env = N_SUN + N_WIND

    def block_terms(w: Any, x_prev: Any, u_last: Any, env_k: Any, env_k1: Any, h0: Any) -> list[Any]:
        """Block k's constraint rows, its stage term and its move costs (``w`` its scaled variables)."""
        u, s, x, ex = w[BLOCK_U], w[BLOCK_S], w[BLOCK_X], w[BLOCK_EXTRA:nb]
        gd, gp = tr.defects(x_prev, x, u, env_k, env_k1, ex)
        r2 = x[STATE.x] * x[STATE.x] + x[STATE.y] * x[STATE.y]
        gb = gd + gp
        gb.append(((r2 - r_soft * r_soft) / (2.0 * r_soft) - s[SLACK.s_r]) / RADIUS_G_SCALE)
        gb.append(r2 / (r_hard * r_hard) - 1.0)
        for i, m in MOVES:  # control i's move, its slack m
            du = u[i] - u_last[i]
            gb.append((s[m] + du) / SLACK_SCALE[m])
            gb.append((s[m] - du) / SLACK_SCALE[m])
        if energy == 1.0 and not coverage:  # the published runs' objective (eq. 27), exactly
            stage = (x[STATE.E] + cfg.altitude_weight * pb.mass_g * (x[STATE.h] - h0)) / 1e6
        else:  # dimensionless stage terms (gcs_planner.nmpc.config): c(h_k) dt / (c_max dt), total energy / capacity
            stage = 0.0
            if energy:
                stage = stage + energy * (x[STATE.E] + cfg.altitude_weight * pb.mass_g * (x[STATE.h] - h0)) / e_cap
            if coverage:
                stage = stage + coverage * sensor.coverage_range(x[STATE.h], pb.params.sensor) / c_max
        return [ca.vertcat(*gb), ca.SX(stage), ca.SX(sum(costs[i] * s[i] for i in range(N_S)))]

    # Each block's terms are built once, as a function of its own and the previous block's
    # unscaled variables (the first block: of x0 and u_prev), and called at every node: called on
    # the NLP's symbols, it gives the graph that building every node by hand gives (the same
    # constants folded in the same order: the same numbers to the last bit), in a fifth of the time.
    bz, bzp, bx0, bu0 = ca.SX.sym("z", nb), ca.SX.sym("z_prev", nb), ca.SX.sym("x0", N_X), ca.SX.sym("u_prev", N_G)
    be0, be1, bh0 = ca.SX.sym("env_k", env), ca.SX.sym("env_k1", env), ca.SX.sym("h0")
    bw, bwp = bz * scale_blk, bzp * scale_blk
    first = ca.Function("first_block", [bz, bx0, bu0, be0, be1, bh0], block_terms(bw, bx0, bu0, be0, be1, bh0))
    later = ca.Function("block", [bz, bzp, be0, be1, bh0], block_terms(bw, bwp[BLOCK_X], bwp[BLOCK_U], be0, be1, bh0))
    g: list[Any] = []
    j = 0.0
    for k in range(n):
        zk = z[k * nb : (k + 1) * nb]
        if k == 0:
            gk, stage_k, moves_k = first(zk, x0, u_prev, suns[0], suns[1], h0)
        else:
            gk, stage_k, moves_k = later(zk, z[(k - 1) * nb : k * nb], suns[k], suns[k + 1], h0)
        g.append(gk)
        j = j - stage_k + moves_k
    gv = ca.cse(ca.vertcat(*g))  # the trapezoid's two nodes share their state-only terms: 20 % fewer instructions
    assert gv.shape[0] == n * ng
    p_all, f = par, cfg.objective_scale * j
    if cfg.prox_weight > 0.0:  # w/2 |u - u_ref|^2 on the scaled guidance controls (NmpcConfig.prox_weight)
        wp, ur = ca.SX.sym("prox_w"), ca.SX.sym("u_ref", n * len(PROX_CONTROLS))
        uz = ca.vertcat(*[z[k * nb + i] for k in range(n) for i in PROX_CONTROLS])
        f = f + 0.5 * wp * ca.sumsqr(uz - ur)
        p_all = ca.vertcat(par, wp, ur)
    lbx_s, ubx_s = pb.state_bounds()
    lbu, ubu = pb.control_bounds()
    lbs, ubs = pb.slack_bounds()
    # s >= |u_k - u_k-1| (the two move rows) implies s >= 0: that bound as well makes the active
    # set degenerate where a control holds (three active constraints on two variables), where
    # the interior point crawls; without it the winter day ends 0.03 MJ higher
    lbs[[m for _, m in MOVES]] = -np.inf
    lbe, ube = tr.extra_bounds()
    lb_blk = np.concatenate([lbu, lbs, lbx_s, lbe]) / scale_blk
    ub_blk = np.concatenate([ubu, ubs, ubx_s, ube]) / scale_blk
    nd, npw = tr.n_dyn, tr.n_pow
    lbg_blk = np.concatenate([np.zeros(nd), np.zeros(npw), np.full(N_G_STATION, -np.inf), np.zeros(N_G_MOVES)])
    ubg_blk = np.concatenate([np.zeros(nd), np.full(npw, np.inf), np.zeros(N_G_STATION), np.full(N_G_MOVES, np.inf)])
    return HorizonNlp(
        nlp={"x": z, "p": p_all, "f": f, "g": gv},
        scale=np.tile(scale_blk, n),
        lbx=np.tile(lb_blk, n),
        ubx=np.tile(ub_blk, n),
        lbg=np.tile(lbg_blk, n),
        ubg=np.tile(ubg_blk, n),
        n_blocks=n,
        prox=cfg.prox_weight > 0.0,
    )


def _objective_terms(pb: NmpcProblem) -> tuple[float, float]:
    """The weights (coverage, energy) of ``pb.config.objective``: (0, 1) for the published
    runs' energy objective; a coverage objective for an aircraft without a sensor is refused
    (:class:`NmpcError`)."""
    cfg = pb.config
    if cfg.objective == "energy":
        return 0.0, 1.0
    if pb.params.sensor.model == "none":
        raise NmpcError(
            f"objective {cfg.objective!r} needs an aircraft with a sensor; {pb.params.name} has none "
            f'([sensor] model = "linear")'
        )
    return cfg.coverage_weight, (cfg.energy_weight if cfg.objective == "coverage+energy" else 0.0)


class NmpcSolver:
    """The NMPC of the paper for one parameter set and configuration, built once."""

    def __init__(
        self,
        params: AircraftParams,
        config: NmpcConfig | None = None,
        trim_solver: TrimSolver | None = None,
        ipopt_extra: dict[str, Any] | None = None,
        *,
        grid: TimingGrid | None = None,
        station: Station | None = None,
        iteration_callback: bool = True,
        compile: bool = False,
        on_compile: Any = None,
    ) -> None:
        """``grid``: the planning grid (default 8 s / 80 s / 900 s); ``station``: the station
        (default the aircraft's); ``ipopt_extra``: further IPOPT options passed verbatim
        (names without ``ipopt.``); ``iteration_callback``: False builds IPOPT without the
        callback that runs :attr:`on_iteration` (a solver in a process of its own,
        :mod:`gcs_planner.nmpc.worker`); ``compile``: compile the NLP's functions for this
        machine when no compiled library is cached (:mod:`gcs_planner.nmpc.compiled`; a cached
        one is used either way: :attr:`library`); ``on_compile``: called (no arguments) when
        that compiling starts.  :attr:`config` is ``config`` (default the published one) fitted
        to the aircraft (:func:`gcs_planner.nmpc.fit.fit_to_aircraft`: unchanged for the
        published aircraft)."""
        self.params = params
        self._compile = compile
        self._on_compile = on_compile
        self.library: Path | None = None  # the compiled functions in use (None: CasADi's virtual machine)
        self.compile_s = 0.0  # wall s this solver spent compiling them
        self._iteration_callback = iteration_callback
        self._ipopt_extra = dict(ipopt_extra or {})
        self.grid = grid or TimingGrid()
        trim_solver = trim_solver or TrimSolver(params)
        # the published settings where they fit the aircraft, fitted where not (gcs_planner.nmpc.fit)
        self.config = fit_to_aircraft(config or NmpcConfig(), params, self.grid, station, trim_solver)
        self.problem = NmpcProblem(params, self.config, self.grid, station)
        self.station = self.problem.station
        self.transcription: Transcription = make_transcription(self.problem)
        self.n_builds = 0
        self._buffered: dict[int, BufferedFunction] = {}  # the solvers' calls on numpy buffers (_call)
        self.on_iteration: Any = None  # called with no arguments between IPOPT iterations (None: nothing)
        self.iteration_hook_errors = 0  # exceptions raised by on_iteration (logged, the solve goes on)
        self._build()
        self._guess = OrbitGuess(self.problem, trim_solver)
        self._rollout = TailRollout(self.problem)

    # ------------------------------------------------------------------------------- building
    @property
    def block_size(self) -> int:
        return BLOCK_EXTRA + self.transcription.n_extra

    @property
    def block_g_size(self) -> int:
        return self.transcription.n_dyn + self.transcription.n_pow + N_G_STATION + N_G_MOVES

    def _build(self) -> None:
        import casadi as ca

        cfg = self.config
        self.nlp = horizon_nlp(self.problem, self.transcription)
        nlp = self.nlp.nlp
        self._scale = self.nlp.scale
        self._lbx, self._ubx, self._lbg, self._ubg = self.nlp.lbx, self.nlp.ubx, self.nlp.lbg, self.nlp.ubg
        ip = cfg.ipopt
        base = {
            "expand": True,
            "print_time": False,
            "error_on_fail": False,
            "calc_lam_p": False,
            "ipopt.sb": "yes",
            "ipopt.print_level": ip.print_level,
            "ipopt.linear_solver": ip.linear_solver,
            "ipopt.tol": ip.tol,
            "ipopt.acceptable_tol": ip.acceptable_tol,
            "ipopt.acceptable_iter": ip.acceptable_iter,
            "ipopt.constr_viol_tol": ip.constr_viol_tol,
            "ipopt.max_iter": ip.max_iter,
            "ipopt.max_cpu_time": ip.max_cpu_time,
            "ipopt.hessian_approximation": ip.hessian_approximation,
        }
        if ip.linear_solver == "mumps":
            base["ipopt.mumps_pivot_order"] = ip.mumps_pivot_order
            if not ip.mumps_scaling:
                base.update({"ipopt.mumps_scaling": 0, "ipopt.mumps_permuting_scaling": 0})
        base.update({f"ipopt.{k}": v for k, v in self._ipopt_extra.items()})
        cold = dict(base, **{"ipopt.mu_init": ip.mu_init_cold})
        warm = dict(
            base,
            **{
                "ipopt.mu_init": ip.mu_init_warm,
                "ipopt.warm_start_init_point": "yes",
                "ipopt.warm_start_bound_push": ip.warm_start_bound_push,
                "ipopt.warm_start_mult_bound_push": ip.warm_start_mult_bound_push,
                "ipopt.warm_start_slack_bound_push": ip.warm_start_slack_bound_push,
                # the relative pushes follow the absolute ones: a warm start stays where it was
                "ipopt.warm_start_bound_frac": ip.warm_start_bound_push,
                "ipopt.warm_start_slack_bound_frac": ip.warm_start_slack_bound_push,
            },
        )
        use_hook = ITERATION_CALLBACK and self._iteration_callback
        self._hook = (
            _IterationHook(self, self._lbx.size, self._lbg.size, int(nlp["p"].shape[0])) if use_hook else None
        )  # kept alive with the solver
        for opts in (cold, warm) if use_hook else ():
            opts.update(
                {
                    "iteration_callback": self._hook,
                    "iteration_callback_step": ITERATION_CALLBACK_STEP,
                    "iteration_callback_ignore_errors": True,
                }
            )
        self._ipopt_options = {"cold": cold, "warm": warm}  # as built (gcs_planner.nmpc.rti builds more from them)
        self.library = self._library(nlp, warm)
        if self.library is not None:  # the same functions compiled (gcs_planner.nmpc.compiled): the same iterates
            try:
                lib = str(self.library)
                self._cold = ca.nlpsol("nmpc_cold", "ipopt", lib, {k: v for k, v in cold.items() if k != "expand"})
                self._warm = ca.nlpsol("nmpc_warm", "ipopt", lib, {k: v for k, v in warm.items() if k != "expand"})
            except RuntimeError as exc:  # a library CasADi cannot load (damaged, another machine's)
                log.warning(
                    "the compiled NMPC functions %s could not be loaded (%s); CasADi's virtual machine instead",
                    self.library,
                    str(exc).strip().splitlines()[-1] if str(exc).strip() else "no message",
                )
                self.library = None
        if self.library is None:
            self._cold = ca.nlpsol("nmpc_cold", "ipopt", nlp, cold)
            # the same NLP: the warm solver takes the derivatives the cold one generated (its own
            # generation costs about 0.5 s; the functions are the same, so are the iterates)
            derivatives = {opt: self._cold.get_function(fn) for opt, fn in DERIVATIVES.items()}
            self._warm = ca.nlpsol("nmpc_warm", "ipopt", nlp, dict(warm, **derivatives))
        self._buffered.clear()
        self.n_builds += 1

    def _library(self, nlp: dict[str, Any], warm_opts: dict[str, Any]) -> Path | None:
        """The cached compiled library of ``nlp``; compiled first when the solver was built
        with ``compile`` (a warning, and None, when that fails)."""
        import casadi as ca

        key = compiled.nlp_key(nlp)
        lib = compiled.find(key)
        if lib is None and self._compile:
            log.info(
                "compiling the NMPC's functions for this machine (once; about 1-2 min) into %s", compiled.cache_dir()
            )
            if self._on_compile is not None:
                self._on_compile()
            tic = time.perf_counter()
            try:
                lib, _ = compiled.compile_library(ca.nlpsol("nmpc_source", "ipopt", nlp, warm_opts), key)
            except compiled.CompileError as exc:
                log.warning("%s", exc)
            self.compile_s = time.perf_counter() - tic  # the source's solver built too: all this costs the caller
        return lib

    # ------------------------------------------------------------------------------- solving
    def sun_at_nodes(self, sun: SunTable, t0: float) -> np.ndarray:
        """(5, N+1) the sun at the node times from ``t0``."""
        t = t0 + self.grid.node_s * np.arange(self.problem.n + 1)
        try:
            return np.vstack(list(sun.sample(t)))
        except ValueError as exc:
            raise NmpcError(f"NMPC horizon from t0 = {t0:.0f} is not covered by the sun table: {exc}") from exc

    def initial_guess(self, x0: np.ndarray, t0: float, sun: SunTable, u_prev: np.ndarray) -> WarmStart:
        """The trim-orbit guess from ``x0`` (primal only)."""
        return self._guess.guess(np.asarray(x0, float), t0, sun, np.asarray(u_prev, float), self.transcription)

    def shifted(self, warm: WarmStart, t0: float, sun: SunTable) -> WarmStart | None:
        """``warm`` shifted to start at ``t0``, or None if it does not reach that far."""

        def rows(times: np.ndarray) -> np.ndarray:
            return np.vstack(list(sun.sample(np.clip(times, sun.t[0], sun.t[-1])))).T

        return shift_warm(warm, t0, self.grid.node_s, self._rollout, rows, self.transcription)

    def solve(
        self,
        x0: np.ndarray,
        u_prev: np.ndarray,
        t0: float,
        sun_table: SunTable,
        h0: float | None = None,
        warm: WarmStart | NmpcSolution | None = None,
        wind: tuple[float, float] = (0.0, 0.0),
    ) -> NmpcSolution:
        """Solve the horizon starting at UNIX time ``t0`` from state ``x0`` (7, SI) with the
        previous applied controls ``u_prev`` (T, alpha, bank).  ``warm``: the previous solution
        (or its :class:`WarmStart`), shifted here to ``t0``; None solves cold from the trim
        orbit.  ``h0``: the reference altitude of the potential energy (default h_min);
        ``wind``: the wind over the horizon (north, east, m/s) that carries the ground track."""
        tic = time.perf_counter()
        x0 = np.asarray(x0, dtype=float).ravel()
        u_prev = np.asarray(u_prev, dtype=float).ravel()[:N_G]
        if x0.size != N_X or not np.all(np.isfinite(x0)) or u_prev.size != N_G or not np.all(np.isfinite(u_prev)):
            raise NmpcError(
                f"NMPC needs a finite {N_X}-state and {N_G} previous controls, got x0={x0}, u_prev={u_prev}"
            )
        h0 = self.params.limits.h_min if h0 is None else float(h0)
        x0, u_prev = self._admissible(x0, u_prev)
        sun_nodes = self.sun_at_nodes(sun_table, t0)
        ws: WarmStart | None = warm.warm if isinstance(warm, NmpcSolution) else warm
        if ws is not None:
            ws = self.shifted(ws, t0, sun_table)
        use_warm = ws is not None and ws.has_duals
        if ws is None:
            ws = self.initial_guess(x0, t0, sun_table, u_prev)
        wind = tuple(float(w) for w in wind)
        if len(wind) != 2 or not all(math.isfinite(w) and abs(w) <= 150.0 for w in wind):
            raise NmpcError(f"NMPC needs a finite wind (north, east) of at most 150 m/s, got {wind}")
        return self._run(x0, u_prev, t0, sun_nodes, h0, ws, use_warm, tic, wind)

    def _admissible(self, x0: np.ndarray, u_prev: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The initial state and previous controls clipped into the bounds of the problem
        (altitude, airspeed, flight-path angle, battery; controls), so that a state a hair
        outside the envelope (the truth a metre below h_min, a feedback command beyond the
        limits) does not make the first interval infeasible.  Positions are kept."""
        lb, ub = self.problem.state_bounds()
        x = x0.copy()
        hg = STATE.span("h", "gamma")
        x[hg] = np.clip(x[hg], lb[hg], ub[hg])
        x[STATE.E] = min(max(x[STATE.E], lb[STATE.E]), ub[STATE.E])
        lbu, ubu = self.problem.control_bounds()
        return x, np.clip(u_prev, lbu[:N_G], ubu[:N_G])

    def solve_cold(
        self,
        x0: np.ndarray,
        u_prev: np.ndarray,
        t0: float,
        sun_table: SunTable,
        h0: float | None = None,
        wind: tuple[float, float] = (0.0, 0.0),
    ) -> NmpcSolution:
        """The cold retry: the trim-orbit guess, no multipliers, IPOPT's cold start."""
        return self.solve(x0, u_prev, t0, sun_table, h0, warm=None, wind=wind)

    def _accepted(self, stats: dict[str, Any], status: str, res: dict[str, Any]) -> bool:
        """Whether a solve's result ``res`` (its ``stats`` and ``status``) is a plan to fly."""
        finite = bool(np.all(np.isfinite(np.asarray(res["x"]))))
        return bool(stats.get("success", False)) and status in SUCCESS_STATUSES and finite

    def _call(self, solver: Any, args: dict[str, Any]) -> tuple[dict[str, Any], dict[str, Any]]:
        """``solver(**args)`` and its statistics; a CasADi solver called on numpy buffers
        (:class:`~gcs_planner.nmpc.buffered.BufferedFunction`: the same iterates, without converting
        some 12 000 numbers to and from ``DM`` a solve)."""
        import casadi as ca

        if not isinstance(solver, ca.Function):  # a real-time scheme's own (gcs_planner.nmpc.rti.StageQp)
            return solver(**args), solver.stats()
        b = self._buffered.get(id(solver))
        if b is None or b.f is not solver:
            b = self._buffered[id(solver)] = BufferedFunction(solver)
        return b(**args), b.stats()

    def _run(
        self,
        x0: np.ndarray,
        u_prev: np.ndarray,
        t0: float,
        sun_nodes: np.ndarray,
        h0: float,
        ws: WarmStart,
        use_warm: bool,
        tic: float,
        wind: tuple[float, float] = (0.0, 0.0),
    ) -> NmpcSolution:
        pb, n, nb = self.problem, self.problem.n, self.block_size
        psi = BLOCK_X.start + STATE.psi  # the heading in a block
        off = TWO_PI * math.floor(x0[STATE.psi] / TWO_PI + 0.5)  # wrap the heading into (-pi, pi]
        x0w = x0.copy()
        x0w[STATE.psi] -= off
        w = ws.w.copy()
        w[:, psi] -= off
        if self.transcription.n_extra:
            w[:, BLOCK_EXTRA + self.transcription.extra_psi_index] -= off
        # keep the heading guess continuous with the (wrapped) initial state
        jump = TWO_PI * np.round((w[0, psi] - x0w[STATE.psi]) / TWO_PI)
        if jump:
            w[:, psi] -= jump
            if self.transcription.n_extra:
                w[:, BLOCK_EXTRA + self.transcription.extra_psi_index] -= jump
        fill_slacks(pb, w, u_prev)
        z0 = np.clip(w.ravel() / self._scale, self._lbx, self._ubx)
        prox_w = self.config.prox_weight if use_warm else 0.0
        p = self.nlp.params(pb.pack_params(x0w, u_prev, tuple(sun_nodes), h0, wind), z0, prox_w)
        args: dict[str, Any] = dict(x0=z0, p=p, lbx=self._lbx, ubx=self._ubx, lbg=self._lbg, ubg=self._ubg)
        if use_warm:
            assert ws.lam_x is not None and ws.lam_g is not None
            args["lam_x0"] = ws.lam_x.ravel()
            args["lam_g0"] = ws.lam_g.ravel()
            solver = self._warm
        else:
            solver = self._cold
        res, st = self._call(solver, args)
        status = str(st.get("return_status", "unknown"))
        zs = np.asarray(res["x"]).ravel()
        ok = self._accepted(st, status, res)
        blocks = (zs * self._scale).reshape(n, nb)
        blocks[:, psi] += off
        if self.transcription.n_extra:
            blocks[:, BLOCK_EXTRA + self.transcription.extra_psi_index] += off
        states = np.vstack([x0, blocks[:, BLOCK_X]])  # node 0 = the admissible x0
        controls = blocks[:, BLOCK_U].copy()
        lam_x = np.asarray(res["lam_x"]).ravel().reshape(n, nb)
        lam_g = np.asarray(res["lam_g"]).ravel().reshape(n, self.block_g_size)
        warm = WarmStart(t0=t0, w=blocks, lam_x=lam_x, lam_g=lam_g) if ok else None
        return NmpcSolution(
            trajectory=Trajectory(t0=t0, dt=self.grid.node_s, states=states, controls=controls),
            success=ok,
            return_status=status,
            iterations=int(st.get("iter_count", -1)),
            solve_s=time.perf_counter() - tic,
            objective=float(np.asarray(res["f"]).ravel()[0]) - self.nlp.prox_term(zs, z0, prox_w),
            warm=warm,
            warm_started=use_warm,
            slacks=blocks[:, BLOCK_S].copy(),
        )

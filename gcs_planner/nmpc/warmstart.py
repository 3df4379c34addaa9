"""Initial guesses of the NMPC: the trim orbit (first and cold solves) and the shifted previous
solution, primal and dual (every other solve).

Both work on the block layout of :mod:`gcs_planner.nmpc.problem`: a guess is an (N, nb) array
of physical block values [u (4), s (4), x_{k+1} (7), transcription extras] with the heading
unwrapped (absolute); the multipliers are in the scaled units IPOPT saw.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from gcs_planner.nmpc.problem import BLOCK_EXTRA, BLOCK_S, BLOCK_U, BLOCK_X, N_U, N_X, SLACK, NmpcProblem
from gcs_planner.nmpc.transcription import Transcription
from sitl_aircraft.guidance import OrbitRef
from sitl_aircraft.integrator import ClosedLoop
from sitl_aircraft.layout import AUGMENTED, AUX, CONTROL, STATE
from sitl_aircraft.sun import SunTable
from sitl_aircraft.trim import TrimError, TrimSolver

__all__ = ["WarmStart", "OrbitGuess", "TailRollout", "shift_warm", "fill_slacks"]


@dataclass(frozen=True)
class WarmStart:
    """What the next solve starts from: node-0 time ``t0`` (UNIX s), the primal blocks ``w``
    (N, nb; physical, absolute heading) and the multipliers of the bounds and the constraints
    by block (``lam_x`` (N, nb), ``lam_g`` (N, ng); scaled units), ``None`` for a primal-only
    guess."""

    t0: float
    w: np.ndarray
    lam_x: np.ndarray | None = None
    lam_g: np.ndarray | None = None

    @property
    def has_duals(self) -> bool:
        return self.lam_x is not None and self.lam_g is not None


def fill_slacks(problem: NmpcProblem, w: np.ndarray, u_prev: np.ndarray) -> None:
    """Set the move and radius slacks of the blocks ``w`` (in place) to the values the controls
    and positions imply: s = |u_k - u_{k-1}| (within the move limit), s_r = radius excess."""
    g = CONTROL.guidance
    moves = slice(BLOCK_S.start + SLACK.s_T, BLOCK_S.start + SLACK.s_bank + 1)
    u = w[:, g]
    prev = np.vstack([np.asarray(u_prev, float)[None, g], u[:-1]])
    _, ub = problem.slack_bounds()
    w[:, moves] = np.clip(np.abs(u - prev), 0.0, ub[SLACK.s_T : SLACK.s_bank + 1])
    xs = w[:, BLOCK_X]
    r2 = xs[:, STATE.x] ** 2 + xs[:, STATE.y] ** 2
    w[:, BLOCK_S.start + SLACK.s_r] = np.maximum((r2 - problem.station.radius**2) / (2.0 * problem.station.radius), 0.0)


class TailRollout:
    """Extends a shifted plan by holding its last controls: one grid step of the planner's
    model with explicit RK4 at ~1 s sub-steps (stable for the phugoid), compiled once."""

    def __init__(self, problem: NmpcProblem) -> None:
        import casadi as ca

        self.problem = problem
        dt = problem.dt
        m = max(1, int(np.ceil(dt / 1.0)))
        hs = dt / m
        x = ca.SX.sym("x", N_X)
        u = ca.SX.sym("u", N_U)
        sun = ca.SX.sym("sun", 5)

        def f(xx: Any) -> tuple[Any, Any]:
            return ca.vertcat(*problem.rates(xx, u, sun)), problem.net_power(xx, u, sun)

        xn, q = x, 0.0
        for _ in range(m):
            k1, n1 = f(xn)
            k2, n2 = f(xn + 0.5 * hs * k1)
            k3, n3 = f(xn + 0.5 * hs * k2)
            k4, n4 = f(xn + hs * k3)
            xn = xn + hs / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
            q = q + hs / 6.0 * (n1 + 2 * n2 + 2 * n3 + n4)
        self._fn = ca.Function("tail_step", [x, u, sun], [xn, q / dt])

    def extend(self, w: np.ndarray, n_new: int, sun_rows: np.ndarray, transcription: Transcription) -> np.ndarray:
        """``n_new`` more blocks after the blocks ``w`` (physical); ``sun_rows`` (n_new, 5) the
        sun at the new blocks' right nodes."""
        p = self.problem
        lbx, ubx = p.state_bounds()
        lbu, ubu = p.control_bounds()
        nb = w.shape[1]
        out = np.empty((n_new, nb))
        last = w[-1].copy()
        x = last[BLOCK_X].copy()
        u = last[BLOCK_U].copy()
        dt = p.dt
        for i in range(n_new):
            xn, net = self._fn(x, u, sun_rows[i])
            xn = np.asarray(xn).ravel()
            E, P, hg = STATE.E, CONTROL.P_battery, STATE.span("h", "gamma")
            pb = float(np.clip(float(net), lbu[P], ubu[P]))
            xn[E] = min(max(x[E] + dt * pb, lbx[E]), ubx[E])
            pb = (xn[E] - x[E]) / dt
            xn[hg] = np.clip(xn[hg], lbx[hg], ubx[hg])
            blk = last.copy()
            blk[BLOCK_U] = u
            blk[BLOCK_U.start + P] = pb
            blk[BLOCK_X] = xn
            if transcription.n_extra:
                blk[BLOCK_EXTRA:] = transcription.guess_extra(x, xn)
            out[i] = blk
            x = xn
        return out


def shift_warm(
    prev: WarmStart, t0: float, dt: float, rollout: TailRollout, sun_rows_fn: Any, transcription: Transcription
) -> WarmStart | None:
    """The previous solution shifted to start at ``t0`` (a whole number of grid steps later),
    its tail extended by :class:`TailRollout`; multipliers shifted likewise, the tail's copied
    from the last block.  ``None`` when nothing of it overlaps the new horizon.

    ``sun_rows_fn(times)`` gives the sun (n, 5) at UNIX times.
    """
    n = prev.w.shape[0]
    m = int(round((t0 - prev.t0) / dt))
    if m < 0 or m >= n:
        return None
    if m == 0:
        return prev
    t_new = t0 + dt * np.arange(n - m + 1, n + 1)
    w_keep = prev.w[m:]
    tail = rollout.extend(w_keep, m, sun_rows_fn(t_new), transcription)
    w = np.vstack([w_keep, tail])
    lam_x = lam_g = None
    if prev.has_duals:
        assert prev.lam_x is not None and prev.lam_g is not None
        lam_x = np.vstack([prev.lam_x[m:], np.repeat(prev.lam_x[-1:], m, axis=0)])
        lam_g = np.vstack([prev.lam_g[m:], np.repeat(prev.lam_g[-1:], m, axis=0)])
    return WarmStart(t0=t0, w=w, lam_x=lam_x, lam_g=lam_g)


class OrbitGuess:
    """The trim orbit from the current state: the minimum-power orbit at the current altitude
    (:class:`~sitl_aircraft.trim.TrimSolver`, eq. 28) flown from ``x0`` with the autopilot's
    orbit guidance on the truth step for the horizon, sampled at the grid nodes."""

    def __init__(self, problem: NmpcProblem, trim_solver: TrimSolver | None = None) -> None:
        self.problem = problem
        self.trim_solver = trim_solver or TrimSolver(problem.params)
        dt = problem.dt
        self._sub = max(1, int(round(dt)))
        self.loop = ClosedLoop(problem.params, dt / self._sub, None, chunks=(self._sub, 1))
        self._trims: dict[int, Any] = {}

    def _trim(self, h: float) -> Any:
        key = int(round(h / 50.0))
        if key not in self._trims:
            try:
                self._trims[key] = self.trim_solver.solve(key * 50.0, self.problem.station.radius)
            except TrimError:
                self._trims[key] = self.trim_solver.min_power_orbit()
        return self._trims[key]

    def guess(
        self, x0: np.ndarray, t0: float, sun: SunTable, u_prev: np.ndarray, transcription: Transcription
    ) -> WarmStart:
        p = self.problem
        lim = p.params.limits
        n, dt, sub = p.n, p.dt, self._sub
        h = float(np.clip(x0[STATE.h], lim.h_min, lim.h_max))
        tr = self._trim(h)
        ref = OrbitRef(tr.V, 0.0, h, 1.0, p.station.radius, tr.thrust, tr.alpha, tr.bank)
        t_steps = t0 + (dt / sub) * np.arange(n * sub)
        sun_cols = np.vstack(list(sun.sample(t_steps)))
        nb = BLOCK_EXTRA + transcription.n_extra
        w = np.zeros((n, nb))
        x = np.asarray(x0, float).copy()
        lbx, ubx = p.state_bounds()
        no_wind = np.zeros((2, sub))
        for k in range(n):
            xs, aux = self.loop.orbit(
                np.concatenate([x, u_prev[CONTROL.guidance]]), ref, sun_cols[:, k * sub : (k + 1) * sub], no_wind
            )
            xn = xs[AUGMENTED.state, -1].copy()
            xn = np.clip(xn, lbx, ubx)
            w[k, BLOCK_U.start + CONTROL.T : BLOCK_U.start + CONTROL.bank + 1] = aux[AUX.T_cmd : AUX.bank_cmd + 1].mean(
                axis=1
            )
            w[k, BLOCK_U.start + CONTROL.P_battery] = (xn[STATE.E] - x[STATE.E]) / dt
            w[k, BLOCK_X] = xn
            if transcription.n_extra:
                w[k, BLOCK_EXTRA:] = transcription.guess_extra(x, xn)
            x = xn
        fill_slacks(p, w, u_prev)
        return WarmStart(t0=t0, w=w)

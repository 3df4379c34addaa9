"""Transcriptions of the dynamics on the 8 s grid, swappable (rockit style).

Each turns one grid interval [t_k, t_{k+1}] with the controls u_k held into equality defects
(scaled by the state scales) and the power balance of eq. (23) (scaled by 1 kW, >= 0):

* ``implicit-euler`` (the published runs: GEKKO with 2 nodes per step behaves like it):  x_{k+1} = x_k + dt f(x_{k+1},
  u_k, sun_{k+1});  P_solar - P_batt - P_N >= 0 at node
  k+1.  A-stable: it damps the ~14 s phugoid that one explicit 8 s step would amplify.
* ``trapezoidal`` (the default): x_{k+1} = x_k + dt/2 (f(x_k, u_k, sun_k) + f(x_{k+1}, u_k,
  sun_{k+1})); the power balance is the trapezoid of the two nodes' net power.  Second order
  with implicit Euler's variables: the truth flies its plans (an 8 s step of the trim orbit:
  0.16 m and 0.85 W off the exact circle and charge, against 11 m and 35 W).  A-stable but not
  L-stable: an 8 s step leaves the 14 s phugoid undamped rather than amplified.
* ``rk4``: multiple shooting with ``rk4_substeps`` explicit RK4 sub-steps (2 s at 4: stable
  and accurate for the phugoid), the sun linear in time within the step.  The battery takes
  P_batt constant on the step, bounded by the RK4 quadrature of P_solar - P_N over the step:
  dt P_batt <= integral (P_solar - P_N) dt, i.e. what the truth model's battery would get.
* ``radau``: Radau IIA collocation with ``radau_degree`` points per step (the states at the
  interior points are extra variables of the block); the same integral power balance with
  the Radau quadrature weights.  Degree 1 is implicit Euler.
* ``truth``: multiple shooting on the vehicle's own truth step
  (:class:`sitl_aircraft.integrator.TruthStep`): 1 s RK4 sub-steps, the sun held over each
  second at its start, as the truth holds it, and the battery stage by stage: each RK4
  stage's battery power p is a variable of the block (4 a second), bounded by the battery's
  limits and by the stage's net power (p <= P_solar - P_N, a power row each), the battery
  the RK4 quadrature of those p over the step and P_battery their mean.  Maximising the
  battery puts each p at min(P_solar - P_N, charge limit), which is what the truth's battery
  takes at that stage: the plan is what the truth flies, where the integral balance of
  ``rk4`` lets an optimum store peaks of solar power above the charge limit against troughs
  below it (``gcs-planner optimize-day``'s ``truth_defect``).  The grid step is a whole
  number of seconds.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from gcs_planner.nmpc.config import TRANSCRIPTIONS
from gcs_planner.nmpc.problem import N_U, N_X, POWER_SCALE, STATE_SCALE, NmpcProblem
from sitl_aircraft.layout import CONTROL

__all__ = ["Transcription", "ImplicitEuler", "Trapezoidal", "RK4", "Radau", "Truth", "make_transcription"]


class Transcription:
    """One interval of the grid: ``defects(xk, xk1, u, sun_k, sun_k1, z) -> (g_dyn, g_pow)``."""

    name = ""

    def __init__(self, problem: NmpcProblem) -> None:
        self.problem = problem
        self.dt = problem.dt

    # transcription-specific variables per block (collocation states)
    n_extra = 0

    @property
    def extra_scale(self) -> np.ndarray:
        return np.tile(STATE_SCALE, self.n_extra // N_X)

    def extra_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        lb, ub = self.problem.state_bounds()
        k = self.n_extra // N_X
        # interior points: only the airspeed bounds (keep 1/V finite) and the battery's; the
        # envelope (radius, h, gamma) is imposed at the nodes, so that a state just outside it
        # (the truth dips a metre below h_min) cannot make the first interval infeasible
        lb, ub = lb.copy(), ub.copy()
        lb[[0, 1, 2, 4]], ub[[0, 1, 2, 4]] = -np.inf, np.inf
        return np.tile(lb, k), np.tile(ub, k)

    @property
    def extra_psi_index(self) -> np.ndarray:
        """Positions of psi inside the extra variables (shifted with the heading offset)."""
        return np.arange(5, self.n_extra, N_X)

    def guess_extra(self, xk: np.ndarray, xk1: np.ndarray) -> np.ndarray:
        return np.zeros(0)

    @property
    def n_dyn(self) -> int:
        return N_X

    @property
    def n_pow(self) -> int:
        return 1

    def defects(self, xk: Any, xk1: Any, u: Any, sun_k: Any, sun_k1: Any, z: Any) -> tuple[list[Any], list[Any]]:
        raise NotImplementedError

    def defect_function(self) -> Any:
        """The CasADi Function (xk, xk1, u, sun_k, sun_k1, z) -> (g_dyn, g_pow), scaled units of
        the NLP (g_dyn in units of the state scales, g_pow in kW)."""
        import casadi as ca

        xk, xk1 = ca.SX.sym("xk", N_X), ca.SX.sym("xk1", N_X)
        u = ca.SX.sym("u", N_U)
        sk, sk1 = ca.SX.sym("sun_k", 5), ca.SX.sym("sun_k1", 5)
        z = ca.SX.sym("z", self.n_extra)
        gd, gp = self.defects(xk, xk1, u, sk, sk1, z)
        return ca.Function(
            f"defects_{self.name.replace('-', '_')}",
            [xk, xk1, u, sk, sk1, z],
            [ca.vertcat(*gd), ca.vertcat(*gp)],
            ["xk", "xk1", "u", "sun_k", "sun_k1", "z"],
            ["g_dyn", "g_pow"],
        )


def _scaled(dx: list[Any]) -> list[Any]:
    return [dx[i] / STATE_SCALE[i] for i in range(N_X)]


class ImplicitEuler(Transcription):
    """Backward Euler on the grid, power balance at the right node (the published runs)."""

    name = "implicit-euler"

    def defects(self, xk, xk1, u, sun_k, sun_k1, z):  # type: ignore[override]
        p, dt = self.problem, self.dt
        f = p.rates(xk1, u, sun_k1)
        g = _scaled([xk1[i] - xk[i] - dt * f[i] for i in range(N_X)])
        return g, [(p.net_power(xk1, u, sun_k1) - u[CONTROL.P_battery]) / POWER_SCALE]


class Trapezoidal(Transcription):
    """The trapezoidal rule on the grid (Crank-Nicolson), the controls held: second order, the
    same variables as implicit Euler; the power balance is the trapezoid of the two nodes."""

    name = "trapezoidal"

    def defects(self, xk, xk1, u, sun_k, sun_k1, z):  # type: ignore[override]
        p, dt = self.problem, self.dt
        f0, f1 = p.rates(xk, u, sun_k), p.rates(xk1, u, sun_k1)
        g = _scaled([xk1[i] - xk[i] - 0.5 * dt * (f0[i] + f1[i]) for i in range(N_X)])
        q = 0.5 * (p.net_power(xk, u, sun_k) + p.net_power(xk1, u, sun_k1))
        return g, [(q - u[CONTROL.P_battery]) / POWER_SCALE]


class RK4(Transcription):
    """Multiple shooting with explicit RK4 sub-steps and an integral power balance."""

    name = "rk4"

    def defects(self, xk, xk1, u, sun_k, sun_k1, z):  # type: ignore[override]
        import casadi as ca

        p, dt = self.problem, self.dt
        m = self.problem.config.rk4_substeps
        hs = dt / m

        def sun_at(frac: float) -> Any:
            return (1.0 - frac) * sun_k + frac * sun_k1

        def f(x: Any, s: Any) -> tuple[Any, Any]:
            return ca.vertcat(*p.rates(x, u, s)), p.net_power(x, u, s)

        x = ca.vertcat(*[xk[i] for i in range(N_X)])
        q = 0.0
        for j in range(m):
            s0, sh, s1 = sun_at(j / m), sun_at((j + 0.5) / m), sun_at((j + 1.0) / m)
            k1, n1 = f(x, s0)
            k2, n2 = f(x + 0.5 * hs * k1, sh)
            k3, n3 = f(x + 0.5 * hs * k2, sh)
            k4, n4 = f(x + hs * k3, s1)
            x = x + hs / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
            q = q + hs / 6.0 * (n1 + 2 * n2 + 2 * n3 + n4)
        g = _scaled([xk1[i] - x[i] for i in range(N_X)])
        return g, [(q / dt - u[CONTROL.P_battery]) / POWER_SCALE]


class Radau(Transcription):
    """Radau IIA collocation, ``radau_degree`` points per step (right end = node k+1)."""

    name = "radau"

    def __init__(self, problem: NmpcProblem) -> None:
        super().__init__(problem)
        import casadi as ca

        d = problem.config.radau_degree
        self.d = d
        tau = np.append(0.0, np.asarray(ca.collocation_points(d, "radau"), dtype=float))
        self.tau = tau
        # C[r, j]: derivative of the r-th Lagrange basis at tau_j; B[j]: quadrature weights
        C = np.zeros((d + 1, d + 1))
        B = np.zeros(d + 1)
        for r in range(d + 1):
            coeff = np.poly1d([1.0])
            for s in range(d + 1):
                if s != r:
                    coeff *= np.poly1d([1.0, -tau[s]]) / (tau[r] - tau[s])
            dcoeff = np.polyder(coeff)
            for j in range(d + 1):
                C[r, j] = dcoeff(tau[j])
        # Radau IIA quadrature weights: integrals of the Lagrange basis of the d collocation
        # points alone (tau_1..tau_d); B[0] = 0
        for r in range(1, d + 1):
            lag = np.poly1d([1.0])
            for s in range(1, d + 1):
                if s != r:
                    lag *= np.poly1d([1.0, -tau[s]]) / (tau[r] - tau[s])
            B[r] = np.polyint(lag)(1.0)
        self.C, self.B = C, B
        self.n_extra = N_X * (d - 1)

    @property
    def n_dyn(self) -> int:
        return N_X * self.d

    def guess_extra(self, xk: np.ndarray, xk1: np.ndarray) -> np.ndarray:
        return np.concatenate([xk + t * (xk1 - xk) for t in self.tau[1:-1]]) if self.d > 1 else np.zeros(0)

    def defects(self, xk, xk1, u, sun_k, sun_k1, z):  # type: ignore[override]
        import casadi as ca

        p, dt, d = self.problem, self.dt, self.d
        xs = [ca.vertcat(*[xk[i] for i in range(N_X)])]
        xs += [z[N_X * j : N_X * (j + 1)] for j in range(d - 1)]
        xs.append(ca.vertcat(*[xk1[i] for i in range(N_X)]))
        g: list[Any] = []
        q = 0.0
        for j in range(1, d + 1):
            s = (1.0 - self.tau[j]) * sun_k + self.tau[j] * sun_k1
            xp = sum(self.C[r, j] * xs[r] for r in range(d + 1))
            f = p.rates(xs[j], u, s)
            g += _scaled([xp[i] - dt * f[i] for i in range(N_X)])
            q = q + self.B[j] * p.net_power(xs[j], u, s)
        return g, [(q - u[CONTROL.P_battery]) / POWER_SCALE]


class Truth(Transcription):
    """Multiple shooting on the truth's own 1 s RK4 steps, the battery stage by stage: each
    RK4 stage's battery power is a variable of the block (``n_extra``: 4 a second), at most
    the stage's net power and within the battery's limits, and the battery is their RK4
    quadrature, as the truth's is."""

    name = "truth"

    def __init__(self, problem: NmpcProblem) -> None:
        super().__init__(problem)
        m = int(round(self.dt))
        if m < 1 or abs(self.dt - m) > 1e-9:
            raise ValueError(f"the truth transcription needs a grid step of whole seconds, not {self.dt:g} s")
        self.substeps = m
        self.n_extra = 4 * m

    @property
    def extra_scale(self) -> np.ndarray:
        return np.full(self.n_extra, POWER_SCALE)

    def extra_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        b = self.problem.params.battery
        return np.full(self.n_extra, -b.discharge_limit), np.full(self.n_extra, b.charge_limit)

    @property
    def extra_psi_index(self) -> np.ndarray:
        return np.zeros(0, dtype=int)

    def guess_extra(self, xk: np.ndarray, xk1: np.ndarray) -> np.ndarray:
        """Every stage at the step's mean battery power."""
        return np.full(self.n_extra, (xk1[6] - xk[6]) / self.dt)

    @property
    def n_dyn(self) -> int:
        return N_X + 1  # the defects, and P_battery the stages' mean

    @property
    def n_pow(self) -> int:
        return self.n_extra

    def defects(self, xk, xk1, u, sun_k, sun_k1, z):  # type: ignore[override]
        import casadi as ca

        p, m = self.problem, self.substeps

        def f(x: Any, s: Any) -> tuple[Any, Any]:
            return ca.vertcat(*p.rates(x, u, s)), p.net_power(x, u, s)

        x = ca.vertcat(*[xk[i] for i in range(N_X)])
        pw: list[Any] = []
        stored = 0.0
        for j in range(m):
            s = (1.0 - j / m) * sun_k + (j / m) * sun_k1  # the second's start, held over it
            k1, n1 = f(x, s)
            k2, n2 = f(x + 0.5 * k1, s)
            k3, n3 = f(x + 0.5 * k2, s)
            k4, n4 = f(x + k3, s)
            x = x + (k1 + 2 * k2 + 2 * k3 + k4) / 6.0
            pj = [z[4 * j + i] for i in range(4)]
            stored = stored + (pj[0] + 2 * pj[1] + 2 * pj[2] + pj[3]) / 6.0  # J: the truth's RK4 of its battery
            pw += [(n - q) / POWER_SCALE for n, q in zip((n1, n2, n3, n4), pj)]
        x_end = [x[i] for i in range(N_X - 1)] + [xk[N_X - 1] + stored]
        tie = (u[CONTROL.P_battery] * self.dt - stored) / (POWER_SCALE * self.dt)
        return _scaled([xk1[i] - x_end[i] for i in range(N_X)]) + [tie], pw


def make_transcription(problem: NmpcProblem) -> Transcription:
    """The transcription named by ``problem.config.transcription``."""
    name = problem.config.transcription
    cls = {"implicit-euler": ImplicitEuler, "trapezoidal": Trapezoidal, "rk4": RK4, "radau": Radau, "truth": Truth}.get(
        name
    )
    if cls is None:  # config validation normally catches this
        raise ValueError(f"unknown transcription {name!r}; choose one of {', '.join(TRANSCRIPTIONS)}")
    return cls(problem)

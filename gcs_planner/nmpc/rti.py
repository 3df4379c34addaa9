"""A real-time NMPC: the warm re-plans of :class:`~gcs_planner.nmpc.solver.NmpcSolver`'s NLP by a
cheaper scheme than IPOPT to convergence.

:class:`RtiSolver` is an :class:`NmpcSolver` (the same ``solve`` / ``solve_cold`` and
:class:`~gcs_planner.nmpc.solver.NmpcSolution`): the SAME NLP (:func:`~gcs_planner.nmpc.solver.horizon_nlp`),
the same shifted warm start (primal and dual, :mod:`gcs_planner.nmpc.warmstart`), the same
parameters, bounds and proximal term.  Only the warm solves change:

* ``hpipm`` (the default): the real-time iteration (one SQP step a re-plan, ``max_iter`` 1) on the
  stage-wise QP that :class:`StageQp` makes of the NLP's linearisation and solves with HPIPM's
  Riccati interior point (``casadi.conic('hpipm')``): each block's linearised defects are solved
  for the step of x_k+1 (a 7 x 7 solve a block: the trapezoid's implicit defects become the
  explicit gap x_k+1 = A_k (x_k, u_k-1, u_k, s_k) + b_k that HPIPM needs), the block's other rows
  and the Hessian's terms in x_k+1 are expressed in the stage's variables by the same
  substitution, the previous guidance controls ride along as 3 more states (the move limits),
  and each stage's Hessian block is made positive definite by clipping its eigenvalues at
  ``hessian_reg``: that changes the step, not the NLP's solution (a fixed point is a KKT point
  of the NLP).  ``hessian_reg`` 1e-8 and ``convexify`` ``clip`` are the measured best
  (docs/design.md, "Real-time NMPC (`--scheme rti`)", with the other values).
  The QP's multipliers are mapped back to the NLP's rows, so the next re-plan starts from
  the shifted primal and dual as IPOPT's warm start does.
* ``ipopt`` ("real-time IPOPT"): IPOPT from the warm start with at most
  ``max_iter`` iterations (3).  IPOPT's warm start is an interior point at mu 1e-5, so each
  iteration is a full primal-dual Newton step on the barrier problem; what a re-plan leaves
  unconverged (mostly the far half of the horizon that the shifted tail re-routes), the next
  re-plan goes on from, as the proximal term's argument in docs/design.md already has it.
* ``sqp``: CasADi's ``sqpmethod`` with ``max_iter`` SQP steps (1: the real-time iteration) and
  the QP solver ``qpsol`` (``osqp`` or ``qrqp``; hpipm and fatrop need an OCP whose dynamics rows
  are ``x_k+1 = f(x_k, u_k)`` with a diagonal ``-I`` block: the trapezoid's implicit defects
  are not, see :func:`structured_solvers`).

A fast solve's plan is flown when its iterate is finite and the constraint rows of its first
``check_blocks`` blocks (the period flown and the next: the defects, the power balance, the
radii and the move limits) are violated by at most ``viol_tol`` in the NLP's scaled units
(0.5: 500 m, 5 m/s, 25 mrad, 0.5 MJ, 500 W of the scales of :mod:`gcs_planner.nmpc.problem`: a
check against a broken step, not against a real-time step's ordinary residual, mostly the jump
of the new initial state off the shifted plan in block 0); otherwise IPOPT solves the same warm
start to convergence (a fallback: :attr:`RtiSolver.fallbacks`).  The first solve of a run and
the failure policy's cold retry stay IPOPT's cold solves.

The QP and the NLP's functions are called on numpy buffers (:mod:`gcs_planner.nmpc.buffered`:
the same iterates, without converting their 60 000 numbers to and from CasADi's ``DM``).  What
each scheme measured (``benchmarks/bench_rti.py``, ``gcs-planner benchmark --scheme rti``) is in
docs/design.md, "Real-time NMPC (`--scheme rti`)".
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from gcs_planner.nmpc.buffered import BufferedFunction
from gcs_planner.nmpc.config import NmpcConfig
from gcs_planner.nmpc.solver import SUCCESS_STATUSES, NmpcSolution, NmpcSolver
from sitl_aircraft.params import AircraftParams

__all__ = ["RtiSolver", "RtiRecord", "SCHEMES", "StageQp", "structured_solvers", "make_nmpc_solver"]

#: The fast schemes of the warm solves (module docstring).
SCHEMES = ("hpipm", "ipopt", "sqp")
#: Statuses of a fast solve that stopped at its iteration budget (or made its real-time steps): flown if it checks.
BUDGET_STATUSES = ("Maximum_Iterations_Exceeded", "Maximum_CpuTime_Exceeded", "RTI_Step")


@dataclass(frozen=True)
class RtiRecord:
    """One warm solve of an :class:`RtiSolver`: the fast scheme's wall seconds, iterations, status
    and the largest scaled violation of its first blocks' rows; ``accepted``: its plan was flown
    (else IPOPT's, after ``fallback_s`` more seconds)."""

    fast_s: float
    iterations: int
    status: str
    first_viol: float
    accepted: bool
    fallback_s: float = 0.0


class RtiSolver(NmpcSolver):
    """:class:`NmpcSolver` whose warm solves take the fast ``scheme`` (module docstring);
    ``max_iter``: its iteration budget; ``qpsol``: the QP solver of ``sqp``; ``check_blocks`` and
    ``viol_tol``: the acceptance test of a fast plan.  Other arguments as :class:`NmpcSolver`'s."""

    def __init__(
        self,
        params: AircraftParams,
        config: NmpcConfig | None = None,
        *,
        scheme: str = "hpipm",
        max_iter: int = 1,
        qpsol: str = "osqp",
        check_blocks: int = 20,
        viol_tol: float = 0.5,
        convexify: str = "clip",
        hessian_reg: float = 1e-8,
        **kwargs: Any,
    ) -> None:
        if scheme not in SCHEMES:
            raise ValueError(f"unknown real-time scheme {scheme!r}; choose one of {', '.join(SCHEMES)}")
        self.scheme, self.max_iter, self.qpsol = scheme, int(max_iter), qpsol
        self.check_blocks, self.viol_tol = int(check_blocks), float(viol_tol)
        self.convexify, self.hessian_reg = convexify, float(hessian_reg)
        self.records: list[RtiRecord] = []
        self.fast = True  # False: the warm solves are IPOPT's (the reference), as NmpcSolver's
        self._in_fast = False
        super().__init__(params, config, **kwargs)
        self._fast = self._build_fast()

    @property
    def name(self) -> str:
        """The scheme as the benchmark prints it (``hpipm-rti-1``, ``ipopt-rti-3``, ``sqp-osqp-1``)."""
        if self.scheme == "sqp":
            return f"sqp-{self.qpsol}-{self.max_iter}"
        tail = "-reflect" if self.scheme == "hpipm" and self.convexify == "reflect" else ""
        return f"{self.scheme}-rti-{self.max_iter}{tail}"

    @property
    def fallbacks(self) -> int:
        return sum(not r.accepted for r in self.records)

    def _build_fast(self) -> Any:
        import casadi as ca

        nlp = self.nlp.nlp
        warm = dict(self._ipopt_options["warm"])
        if self.scheme == "hpipm":
            return StageQp(self, self.max_iter, convexify=self.convexify, reg=self.hessian_reg)
        if self.scheme == "ipopt":
            opts = dict(warm, **{"ipopt.max_iter": self.max_iter})
            if self.library is not None:  # the same compiled functions as the converged solver's
                return ca.nlpsol(
                    "nmpc_rti", "ipopt", str(self.library), {k: v for k, v in opts.items() if k != "expand"}
                )
            return ca.nlpsol("nmpc_rti", "ipopt", nlp, opts)
        qp_opts: dict[str, Any] = {"error_on_fail": False}
        if self.qpsol == "qrqp":
            qp_opts.update(print_iter=False, print_header=False, print_info=False)
        elif self.qpsol == "osqp":
            qp_opts["osqp"] = {"verbose": False, "eps_abs": 1e-5, "eps_rel": 1e-5, "max_iter": 4000, "polish": False}
        opts = {
            "expand": True,
            "print_time": False,
            "error_on_fail": False,
            "calc_lam_p": False,
            "qpsol": self.qpsol,
            "qpsol_options": qp_opts,
            "max_iter": self.max_iter,
            "print_header": False,
            "print_iteration": False,
            "print_status": False,
            "tol_pr": 1e-6,
            "tol_du": 1e-6,
        }
        return ca.nlpsol("nmpc_rti_sqp", "sqpmethod", nlp, opts)

    # ------------------------------------------------------------------------------- solving
    def _first_viol(self, res: dict[str, Any]) -> float:
        """The largest scaled violation of the constraint rows of the first ``check_blocks`` blocks."""
        m = min(self.check_blocks, self.problem.n) * self.block_g_size
        g = np.asarray(res["g"]).ravel()[:m]
        v = np.maximum(self._lbg[:m] - g, g - self._ubg[:m])
        return float(np.max(v, initial=0.0)) if np.all(np.isfinite(g)) else float("inf")

    def _accepted(self, stats: dict[str, Any], status: str, res: dict[str, Any]) -> bool:
        if not self._in_fast:
            return super()._accepted(stats, status, res)
        finite = bool(np.all(np.isfinite(np.asarray(res["x"])))) and bool(np.all(np.isfinite(np.asarray(res["lam_g"]))))
        viol = self._first_viol(res)
        self._fast_check = (viol, finite)
        return finite and (status in SUCCESS_STATUSES or status in BUDGET_STATUSES) and viol <= self.viol_tol

    def _run(
        self,
        x0: np.ndarray,
        u_prev: np.ndarray,
        t0: float,
        sun_nodes: np.ndarray,
        h0: float,
        ws: Any,
        use_warm: bool,
        tic: float,
        wind: tuple[float, float] = (0.0, 0.0),
    ) -> NmpcSolution:
        if not use_warm or not self.fast:  # the first solve of a run, the cold retry: IPOPT's cold start
            return super()._run(x0, u_prev, t0, sun_nodes, h0, ws, use_warm, tic, wind)
        ipopt, self._warm, self._in_fast = self._warm, self._fast, True
        self._fast_check = (float("inf"), False)
        try:
            sol = super()._run(x0, u_prev, t0, sun_nodes, h0, ws, use_warm, tic, wind)
        except RuntimeError as exc:  # a QP solver's hard error: the converged solve instead
            sol = None
            status = f"error: {str(exc).strip().splitlines()[-1] if str(exc).strip() else 'no message'}"
        finally:
            self._warm, self._in_fast = ipopt, False
        fast_s = time.perf_counter() - tic
        if sol is not None:
            status = sol.return_status
            if sol.success:
                self.records.append(RtiRecord(fast_s, sol.iterations, status, self._fast_check[0], True))
                return sol
        t1 = time.perf_counter()
        fb = super()._run(x0, u_prev, t0, sun_nodes, h0, ws, use_warm, tic, wind)  # solve_s counts both
        self.records.append(
            RtiRecord(
                fast_s,
                sol.iterations if sol is not None else 0,
                status,
                self._fast_check[0],
                False,
                time.perf_counter() - t1,
            )
        )
        if sol is not None:
            fb.iterations += sol.iterations
        return fb


class StageQp:
    """The real-time iteration on HPIPM's stage-wise QP (module docstring, ``hpipm``).  Called
    like CasADi's ``nlpsol`` (``x0``, ``p``, bounds, ``lam_x0``, ``lam_g0``; returns ``x``, ``f``,
    ``g``, ``lam_x``, ``lam_g``; :meth:`stats`), so that :class:`RtiSolver` flies it where IPOPT's
    warm solver was.  Stage k's variables: X_k = (x_k, the guidance controls u_k-1) and
    U_k = (u_k, s_k) of block k; X_0 is fixed (x_0 and u_prev are parameters)."""

    def __init__(
        self,
        solver: NmpcSolver,
        steps: int = 1,
        qp_tol: float = 1e-5,
        qp_iter: int = 50,
        convexify: str = "clip",
        reg: float = 1e-8,
    ) -> None:
        import casadi as ca

        from gcs_planner.nmpc.problem import BLOCK_S, BLOCK_U, BLOCK_X, MOVES, N_G, N_X

        if solver.transcription.n_extra:
            raise ValueError(
                f"the hpipm scheme needs a transcription without extra variables, not {solver.config.transcription}"
            )
        self.steps = max(1, int(steps))
        if convexify not in ("clip", "reflect", "none"):
            raise ValueError(f"convexify is clip, reflect or none, not {convexify!r}")
        self.convexify = convexify
        nlp, lib = solver.nlp.nlp, solver.library
        self.N = N = solver.problem.n
        self.nb = nb = solver.block_size
        self.ngb = ngb = solver.block_g_size
        self.nd = nd = solver.transcription.n_dyn
        self.ngl = ngl = ngb - nd
        self.nx, self.nu = nx, nu = N_X + N_G, BLOCK_S.stop - BLOCK_U.start
        self.gx = np.arange(BLOCK_X.start, BLOCK_X.stop)  # a block's state x_k+1
        self.gus = np.arange(BLOCK_U.start, BLOCK_S.stop)  # its controls and slacks
        self.gug = np.array([BLOCK_U.start + i for i, _ in MOVES])  # its guidance controls
        if lib is not None:  # the compiled functions IPOPT uses (the same numbers)
            self.f_jac, self.f_grad = ca.external("nlp_jac_g", str(lib)), ca.external("nlp_grad_f", str(lib))
            self.f_hess = ca.external("nlp_hess_l", str(lib))
            self.f_f, self.f_g = ca.external("nlp_f", str(lib)), ca.external("nlp_g", str(lib))
        else:
            z, p, g, f = nlp["x"], nlp["p"], nlp["g"], nlp["f"]
            lf, lg = ca.SX.sym("lam_f"), ca.SX.sym("lam_g", g.shape[0])
            self.f_jac = ca.Function("rti_jac_g", [z, p], [g, ca.jacobian(g, z)])
            self.f_grad = ca.Function("rti_grad_f", [z, p], [f, ca.gradient(f, z)])
            self.f_hess = ca.Function("rti_hess_l", [z, p, lf, lg], [ca.triu(ca.hessian(lf * f + ca.dot(lg, g), z)[0])])
            self.f_f, self.f_g = ca.Function("rti_f", [z, p], [f]), ca.Function("rti_g", [z, p], [g])
        # the Jacobian's nonzeros into (N, ngb, 2 nb): block k's rows against [block k-1 | block k]
        jr, jc = (np.asarray(v) for v in self.f_jac.sparsity_out(1).get_triplet())
        kr, kc = jr // ngb, jc // nb
        if not np.all((kc == kr) | (kc == kr - 1)):
            raise ValueError("a block's rows reach beyond the previous block: not the stage-wise layout")
        self.j_idx = (kr, jr % ngb, jc % nb + np.where(kc == kr, nb, 0))
        # the Hessian's upper triangle into (N, 2 nb, 2 nb): block k against [block k | block k+1]
        hr, hc = (np.asarray(v) for v in self.f_hess.sparsity_out(0).get_triplet())
        kr, kc = hr // nb, hc // nb
        if not np.all((kc == kr) | (kc == kr + 1)):
            raise ValueError("the Hessian couples blocks further apart than neighbours")
        self.h_idx = (kr, hr % nb, hc % nb + np.where(kc == kr, 0, nb))
        diag = hr == hc
        self.h_diag = (self.h_idx[0][diag], self.h_idx[1][diag], self.h_idx[2][diag])
        # the QP: v = [X_0 U_0 X_1 U_1 ... X_N], rows [gap_0 lin_0 gap_1 lin_1 ...] (HPIPM's order)
        ns = nx + nu
        self.nv = ns * N + nx
        self.na = (nx + ngl) * N
        xoff = ns * np.arange(N + 1)
        self.u_pos = (xoff[:N, None] + nx + np.arange(nu)).ravel()  # U_k in v, stage-major
        self.x_pos = (xoff[1:, None] + np.arange(N_X)).ravel()  # the x part of X_1..X_N
        # the stage blocks' patterns: the Hessian dense over x_k and u_k (and whatever the gap's A
        # reaches), diagonal over u_k-1 and s_k (no curvature: they enter linearly); the gap rows
        # dense over A's columns; the other rows where the Jacobian or its substitution reaches
        jpat = np.zeros((ngb, 2 * nb), bool)
        jpat[self.j_idx[1], self.j_idx[2]] = True
        jw = np.concatenate(
            [jpat[:, self.gx], jpat[:, self.gug], jpat[:, nb + self.gus], jpat[:, nb + self.gx]], axis=1
        )
        self.acol = jw[:nd, :ns].any(axis=0)
        core = self.acol.copy()
        core[:N_X] = True
        core[nx : nx + (BLOCK_U.stop - BLOCK_U.start)] = True
        self.core = core
        self.hmask = np.outer(core, core) | np.eye(ns, dtype=bool)
        self.hmask_n = np.zeros((nx, nx), bool)
        self.hmask_n[:N_X, :N_X] = True
        self.hmask_n |= np.eye(nx, dtype=bool)
        self.gmask = np.zeros((nx, ns), bool)
        self.gmask[:N_X] = self.acol
        self.gmask[N_X + np.arange(N_G), nx + np.arange(N_G)] = True  # u_k-1 of the next stage = u_k's guidance
        self.lmask = jw[nd:, :ns] | (jw[nd:, ns:].any(axis=1)[:, None] & self.acol[None, :])
        rows, cols = [], []
        hr0, hc0 = np.nonzero(self.hmask)
        for k in range(N):
            rows.append(xoff[k] + hr0)
            cols.append(xoff[k] + hc0)
        hr0, hc0 = np.nonzero(self.hmask_n)
        rows.append(xoff[N] + hr0)
        cols.append(xoff[N] + hc0)
        hr, hc = np.concatenate(rows), np.concatenate(cols)
        self.h_perm = np.lexsort((hr, hc))  # CasADi's column-major order
        self.h_sp = ca.Sparsity.triplet(self.nv, self.nv, hr[self.h_perm].tolist(), hc[self.h_perm].tolist())
        rows, cols = [], []
        gr0, gc0 = np.nonzero(self.gmask)
        lr0, lc0 = np.nonzero(self.lmask)
        for k in range(N):
            a0 = k * (nx + ngl)
            rows += [a0 + gr0, a0 + np.arange(nx), a0 + nx + lr0]
            cols += [xoff[k] + gc0, xoff[k + 1] + np.arange(nx), xoff[k] + lc0]
        ar, ac = np.concatenate(rows), np.concatenate(cols)
        self.a_perm = np.lexsort((ar, ac))
        self.a_sp = ca.Sparsity.triplet(self.na, self.nv, ar[self.a_perm].tolist(), ac[self.a_perm].tolist())
        hp = {
            "iter_max": int(qp_iter),
            "res_g_max": qp_tol,
            "res_b_max": qp_tol,
            "res_d_max": qp_tol,
            "res_m_max": qp_tol,
        }
        opts = {"N": N, "nx": [nx] * (N + 1), "nu": [nu] * N + [0], "ng": [ngl] * N + [0], "hpipm": hp}
        self.qp = ca.conic("rti_hpipm", "hpipm", {"h": self.h_sp, "a": self.a_sp}, dict(opts, error_on_fail=False))
        # each call on numpy arrays in place (gcs_planner.nmpc.buffered: no DM conversions)
        self._qp, self._jac, self._grad, self._hess, self._f, self._g = (
            BufferedFunction(f) for f in (self.qp, self.f_jac, self.f_grad, self.f_hess, self.f_f, self.f_g)
        )
        self.reg = float(reg)  # the smallest eigenvalue of a stage's Hessian block
        self._stats: dict[str, Any] = {}

    def stats(self) -> dict[str, Any]:
        return self._stats

    def __call__(self, **args: Any) -> dict[str, Any]:
        z = np.asarray(args["x0"], float).ravel().copy()
        lam_g = np.asarray(args["lam_g0"], float).ravel()
        lam_x = np.asarray(args["lam_x0"], float).ravel()
        p = args["p"]
        times = []
        ok, status, qp_it = True, "", 0
        for _ in range(self.steps):
            t = time.perf_counter()
            dz, lam_x, lam_g, qs = self._step(z, p, lam_g, args)
            times.append(time.perf_counter() - t)
            qp_it += int(qs.get("iter_count", 0))
            ok = bool(qs.get("success", False)) and bool(np.all(np.isfinite(dz)))
            status = "RTI_Step" if ok else f"RTI_QP_Failed ({qs.get('return_status', '?')})"
            if not ok:
                break
            z = z + dz
        self._stats = {
            "success": ok,
            "return_status": status,
            "iter_count": len(times),
            "qp_iter": qp_it,
            "step_s": times,
        }
        f, g = float(self._f.call(z, p)[0][0]), self._g.call(z, p)[0]
        return {"x": z, "f": f, "g": g, "lam_x": lam_x, "lam_g": lam_g}

    def _step(self, z: np.ndarray, p: Any, lam_g: np.ndarray, args: dict[str, Any]) -> tuple:
        N, nb, ngb, nd, ngl, nx, nu = self.N, self.nb, self.ngb, self.nd, self.ngl, self.nx, self.nu
        gx, gus, gug = self.gx, self.gus, self.gug
        ns, n7 = nx + nu, len(gx)
        g, jac = self._jac.call(z, p)
        _, grad = self._grad.call(z, p)
        (hess,) = self._hess.call(z, p, 1.0, lam_g)
        J = np.zeros((N, ngb, 2 * nb))
        J[self.j_idx] = jac
        W = np.zeros((N, 2 * nb, 2 * nb))
        W[self.h_idx] = hess
        W += np.transpose(W, (0, 2, 1))
        W[self.h_diag] *= 0.5
        G = g.reshape(N, ngb)
        gb = grad.reshape(N, nb)
        # block k's rows against w = (x_k, u_k-1 guidance, u_k, s_k, x_k+1)
        Jw = np.concatenate([J[:, :, gx], J[:, :, gug], J[:, :, nb + gus], J[:, :, nb + gx]], axis=2)
        Jw[0, :, :nx] = 0.0  # x_0 and u_prev are parameters
        J1 = Jw[:, :nd, ns:]
        A = -np.linalg.solve(J1, Jw[:, :nd, :ns])  # x_k+1 = A v_k + b
        b = -np.linalg.solve(J1, G[:, :nd, None])[:, :, 0]
        L1 = Jw[:, nd:, ns:]
        C = Jw[:, nd:, :ns] + L1 @ A
        c = G[:, nd:] + np.einsum("kij,kj->ki", L1, b)
        # stage k's quadratic in w: block k's own terms but x_k+1's own (stage k+1's), and block k-1's
        # terms in x_k with block k (the cross window); x_k's own from block k-1
        own = W[:, :nb, :nb]
        ib = np.concatenate([gus, gx])
        Ww = np.zeros((N, ns + n7, ns + n7))
        Ww[:, nx:, nx:] = own[:, ib][:, :, ib]
        Ww[:, ns:, ns:] = 0.0
        cross = W[:-1, :nb, nb:][:, np.concatenate([gx, gug])][:, :, ib]
        Ww[1:, :nx, nx:] = cross
        Ww[1:, nx:, :nx] = np.transpose(cross, (0, 2, 1))
        Ww[1:, :n7, :n7] = own[:-1][:, gx][:, :, gx]
        E = np.concatenate([np.broadcast_to(np.eye(ns), (N, ns, ns)), A], axis=1)
        H = np.transpose(E, (0, 2, 1)) @ Ww @ E
        q = np.einsum("kji,kj->ki", E, np.einsum("kij,kj->ki", Ww[:, :, ns:], b))  # E^T W (0, b)
        q[:, nx:] += gb[:, gus]
        q[1:, :n7] += gb[:-1, gx]
        off = np.abs(H[:, ~self.hmask]).max(initial=0.0)
        cmask = np.outer(self.core, self.core)
        Hc = H[:, cmask].reshape(N, int(self.core.sum()), -1)
        if self.convexify != "none":
            ev, V = np.linalg.eigh(Hc)
            ev = np.abs(ev) if self.convexify == "reflect" else ev
            Hc = (V * np.maximum(ev, self.reg)[:, None, :]) @ np.transpose(V, (0, 2, 1))
        H[:, cmask] = Hc.reshape(N, -1)
        dg = np.arange(ns)[~self.core]
        H[:, dg, dg] = self.reg
        H[0, :nx, :] = 0.0
        H[0, :, :nx] = 0.0
        H[0, np.arange(nx), np.arange(nx)] = 1.0
        HN = np.zeros((nx, nx))
        HN[:n7, :n7] = own[-1][gx][:, gx]
        ev, V = np.linalg.eigh(HN[:n7, :n7])
        HN[:n7, :n7] = (V * np.maximum(ev, self.reg)) @ V.T
        HN[np.arange(n7, nx), np.arange(n7, nx)] = self.reg
        gv = np.concatenate([q.ravel(), gb[-1, gx], np.zeros(nx - n7)])
        Agap = np.zeros((N, nx, ns))
        Agap[:, :n7] = A
        Agap[:, n7:, nx : nx + len(gug)] = np.eye(len(gug))  # the next stage's u_k-1 = this u_k (T, alpha, bank first)
        off = max(off, np.abs(C[:, ~self.lmask]).max(initial=0.0), np.abs(Agap[:, ~self.gmask]).max(initial=0.0))
        if not off <= 1e-9:  # a term outside the patterns (another layout): not this QP
            return np.full(z.size, np.nan), np.zeros(z.size), lam_g, {"success": False, "return_status": "pattern"}
        avals = np.concatenate([Agap[:, self.gmask], -np.ones((N, nx)), C[:, self.lmask]], axis=1).ravel()[self.a_perm]
        lba = np.zeros((N, nx + ngl))
        lba[:, :n7] = -b
        uba = lba.copy()
        lbg = np.asarray(args["lbg"]).reshape(N, ngb)[:, nd:]
        ubg = np.asarray(args["ubg"]).reshape(N, ngb)[:, nd:]
        lba[:, nx:], uba[:, nx:] = lbg - c, ubg - c
        Z = z.reshape(N, nb)
        lbx, ubx = np.asarray(args["lbx"]).reshape(N, nb), np.asarray(args["ubx"]).reshape(N, nb)
        lbv, ubv = np.full(self.nv, -np.inf), np.full(self.nv, np.inf)
        lbv[:nx] = ubv[:nx] = 0.0
        lbv[self.u_pos], ubv[self.u_pos] = (lbx[:, gus] - Z[:, gus]).ravel(), (ubx[:, gus] - Z[:, gus]).ravel()
        lbv[self.x_pos], ubv[self.x_pos] = (lbx[:, gx] - Z[:, gx]).ravel(), (ubx[:, gx] - Z[:, gx]).ravel()
        hvals = np.concatenate([H[:, self.hmask].ravel(), HN[self.hmask_n]])[self.h_perm]
        r = self._qp(h=hvals, g=gv, a=avals, lba=lba, uba=uba, lbx=lbv, ubx=ubv)
        qs = self._qp.stats()
        dv, lv, la = r["x"], r["lam_x"], r["lam_a"].reshape(N, nx + ngl)
        dz = np.zeros((N, nb))
        dz[:, gus] = dv[self.u_pos].reshape(N, nu)
        dz[:, gx] = dv[self.x_pos].reshape(N, n7)
        lx = np.zeros((N, nb))
        lx[:, gus] = lv[self.u_pos].reshape(N, nu)
        lx[:, gx] = lv[self.x_pos].reshape(N, n7)
        # the multipliers of the NLP's rows: the gap rows are -J1^-1 (the defects' linearisation), the
        # other rows had L1 J1^-1 of the defects taken off
        lam_r = la[:, nx:]
        rhs = la[:, :n7] + np.einsum("kji,kj->ki", L1, lam_r)
        lam_dyn = -np.linalg.solve(np.transpose(J1, (0, 2, 1)), rhs[:, :, None])[:, :, 0]
        return dz.ravel(), lx.ravel(), np.concatenate([lam_dyn, lam_r], axis=1).ravel(), qs


def structured_solvers(solver: NmpcSolver) -> dict[str, str]:
    """Whether CasADi's OCP-structured solvers take ``solver``'s NLP as it is: ``fatrop``
    (``nlpsol``, ``structure_detection auto``) and ``hpipm`` (as the QP of ``sqpmethod``); each
    name maps to ``"ok"`` or the first line of CasADi's refusal."""
    import casadi as ca

    out: dict[str, str] = {}
    nlp = solver.nlp.nlp
    eq = [bool(v) for v in (solver.nlp.lbg == solver.nlp.ubg)]
    tries = {
        "fatrop": lambda: ca.nlpsol(
            "rti_fatrop",
            "fatrop",
            nlp,
            {"expand": True, "structure_detection": "auto", "equality": eq, "fatrop": {"print_level": 0}},
        ),
        "hpipm": lambda: ca.nlpsol(
            "rti_hpipm", "sqpmethod", nlp, {"expand": True, "qpsol": "hpipm", "qpsol_options": {"error_on_fail": False}}
        ),
    }
    for name, build in tries.items():
        try:
            build()
            out[name] = "ok"
        except RuntimeError as exc:
            lines = [ln.strip() for ln in str(exc).strip().splitlines() if ln.strip()]
            why = next((ln for ln in lines if "does not correspond" in ln), None)  # the structure refused
            why = why or next((ln for ln in lines if "Assertion" in ln), lines[-1] if lines else "?")
            out[name] = why.split(" Structure is:")[0][:300]
    return out


def make_nmpc_solver(params: AircraftParams, config: NmpcConfig | None = None, **kwargs: Any) -> NmpcSolver:
    """The NMPC solver ``config.scheme`` asks for (:data:`gcs_planner.nmpc.config.SCHEMES`):
    :class:`NmpcSolver` (``ipopt``) or the real-time :class:`RtiSolver` (``rti``: HPIPM, one
    step); ``kwargs`` as :class:`NmpcSolver`'s."""
    cfg = config or NmpcConfig()
    if cfg.scheme == "rti":
        return RtiSolver(params, cfg, **kwargs)
    return NmpcSolver(params, cfg, **kwargs)

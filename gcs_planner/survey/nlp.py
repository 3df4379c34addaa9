"""The whole-mission NLP of Hosseini & Mesbahi 2013, eqs. (13)-(17), on the project's model.

Transcription (docs/survey.md, "The NLP"): N intervals of length dt between N + 1 nodes.

* Node states: x, y, h, V, psi (unwrapped), E (battery energy, J) and the coverage integral
  C (eq. 13, m*s).  Interval controls, held over the interval: thrust T, angle of attack
  alpha, bank phi, path angle gamma and the battery terminal power P_battery (W, positive
  charging).  The seed's (n_v, n_h) are L cos(phi)/W and L sin(phi)/W of these
  (:func:`sitl_aircraft.model.dynamics.load_factors`).
* Energy height.  Altitude and speed are not integrated separately (a trapezoid on the z, V,
  gamma equations creates mechanical energy under a speed/path-angle zig-zag): the node
  energy height H = h + V^2 / (2 g) changes by dt V (T - D) / (m g), the model's
  h_dot + V V_dot / g at the interval's midpoint, where only thrust adds energy and drag only
  takes it; h changes by dt V sin(gamma).  The path angle is quasi-steady: the model's
  gamma_dot is 0 at the midpoint (lift balances cos(gamma) of the weight, so n_v = cos gamma),
  with |gamma| <= limits.gamma_max_deg (small).
* The heading turns at the model's psi_dot, constant over the interval: the position changes
  by the exact mean of V (cos, sin)(psi) cos(gamma) over that turn (V at the midpoint),
  (cos, sin)(psi_mid) sinc(dpsi / 2).  Solar power (eq. 3 with the incidence of eqs. 4-5)
  and the coverage c(h) are averaged over M sub-points of the interval (M = ceil(dt / 30 s))
  with h, V and psi linear and the sun at each sub-point's time, so a long interval's solar
  power is the mean over the headings it sweeps (no free tilt toward the sun at the nodes).
* Battery: E changes by dt dE/dt of the model's battery (the Li-S circuit, eqs. 6-9), E within
  [soc_min, soc_max] x capacity (eq. 7), P_battery within the charge and discharge limits
  (eq. 8), and the power balance P_sun + (-P_battery) - P_eng >= 0 (eq. 16: surplus can be
  burnt).
* Objective: ``coverage`` maximises C(t_f) / C_ref; ``coverage+energy`` maximises
  C(t_f) / C_ref + SOC(t_f), with C_ref = c_max (t_f - t_0) (the sensor at its best all
  mission), so one SOC unit weighs like the whole mission's best coverage (the paper's literal
  C + SOC with C in km*s weighs one SOC unit like 1 km*s, 6e-5 of its C).

Built with casadi's Opti on one SX interval function mapped over the intervals; solved with
IPOPT, first with its monotone barrier strategy, then, if that does not converge, again from
the same guess with the adaptive one (:data:`MU_STRATEGIES`).  SI units throughout.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from sitl_aircraft.model import battery as batt
from sitl_aircraft.model import dynamics, sensor
from sitl_aircraft.model.atmosphere import density
from sitl_aircraft.model.propulsion import power_required
from sitl_aircraft.params import AircraftParams
from sitl_aircraft.sun import SunTable

from .mission import Mission, SurveyError

__all__ = ["CTRL", "DEFAULT_SOC_WEIGHT", "NODE", "OBJECTIVES", "SurveyPlan", "solve_survey", "sub_points"]

OBJECTIVES = ("coverage", "coverage+energy")
#: The NLP's node states and interval controls, in order.
NODE = ("x", "y", "h", "V", "psi", "E", "C")
CTRL = ("T", "alpha", "phi", "gamma", "P_battery")
_NI = {n: i for i, n in enumerate(NODE)}
_CI = {n: i for i, n in enumerate(CTRL)}
#: Default weight W of SOC(t_f) next to C(t_f) / C_ref in the coverage+energy objective.
DEFAULT_SOC_WEIGHT = 0.1
#: Weight of the control-smoothness and bank regularisation (mean of squared scaled
#: control steps and bank) next to an objective of order 1.
REGULARISATION = 1e-3
#: IPOPT's options (besides the iteration and wall-time limits).
IPOPT_OPTIONS: dict[str, Any] = {"tol": 1e-7, "acceptable_tol": 1e-5, "acceptable_iter": 10}
#: IPOPT's barrier strategies, tried in turn from the same guess until one converges (monotone
#: first: it solved every case tried, faster; docs/design.md, "IPOPT settings").
MU_STRATEGIES = ("monotone", "adaptive")
#: Sub-point spacing of the interval averages, s.
SUB_STEP_S = 30.0


def sub_points(dt: float) -> np.ndarray:
    """Fractions of an interval where the averages are taken: M midpoints of M equal parts."""
    m = max(1, math.ceil(dt / SUB_STEP_S - 1e-9))
    return (np.arange(m) + 0.5) / m


@dataclass
class SurveyPlan:
    """A solved (or failed) survey: node times ``t`` (UNIX s, N+1), ``X`` (N+1, 7) in
    :data:`NODE` order, ``U`` (N, 5) in :data:`CTRL` order, IPOPT's status and time."""

    params: AircraftParams
    mission: Mission
    objective: str
    t: np.ndarray
    X: np.ndarray
    U: np.ndarray
    status: str
    success: bool
    solve_s: float
    iterations: int
    c_ref: float
    extras: dict[str, Any] = field(default_factory=dict)

    def col(self, name: str) -> np.ndarray:
        """A node state by name."""
        return self.X[:, _NI[name]]

    def ctrl(self, name: str) -> np.ndarray:
        """An interval control by name."""
        return self.U[:, _CI[name]]

    @property
    def soc(self) -> np.ndarray:
        return self.col("E") / self.params.battery.capacity


def _interval_function(p: AircraftParams, m: Mission, frac: np.ndarray) -> Any:
    import casadi as ca

    g = p.atmosphere.g
    mu_air = dynamics.ModelConstants.of(p).mu
    nm = len(frac)
    x0 = ca.SX.sym("x0", len(NODE))
    x1 = ca.SX.sym("x1", len(NODE))
    u = ca.SX.sym("u", len(CTRL))
    sun = ca.SX.sym("sun", 5, nm)
    dt = ca.SX.sym("dt")
    thrust, alpha, phi, gam, pb = (u[_CI[k]] for k in CTRL)
    h0, h1, v0, v1 = x0[_NI["h"]], x1[_NI["h"]], x0[_NI["V"]], x1[_NI["V"]]
    ps0, ps1 = x0[_NI["psi"]], x1[_NI["psi"]]
    hm, vm, psm = 0.5 * (h0 + h1), 0.5 * (v0 + v1), 0.5 * (ps0 + ps1)
    r = dynamics.flight_rates(hm, vm, gam, psm, thrust, alpha, phi, p, mu_air)
    e_height_rate = r.h_dot + vm * r.v_dot / g  # = V (T - D) / (m g)
    # position: the exact mean of (cos, sin)(psi) over a turn of constant rate, psi from psi0 to
    # psi1: (cos, sin)(psi_mid) sinc(dpsi / 2), at the midpoint speed
    half = 0.5 * (ps1 - ps0)
    sinc = ca.if_else(ca.fabs(half) < 1e-4, 1.0 - half * half / 6.0, ca.sin(half) / half)
    xd = vm * ca.cos(psm) * ca.cos(gam) * sinc
    yd = vm * ca.sin(psm) * ca.cos(gam) * sinc
    p_sun = cov = 0
    for j, f in enumerate(frac):
        hs, vs, pss = h0 + f * (h1 - h0), v0 + f * (v1 - v0), ps0 + f * (ps1 - ps0)
        s = dynamics.SunSample(*(sun[i, j] for i in range(5)))
        p_sun += dynamics.powers(hs, vs, gam, pss, thrust, alpha, phi, s, p).solar / nm
        cov += sensor.coverage_range(hs, p.sensor) / nm
    p_eng = power_required(thrust, vm, density(hm, p.atmosphere), p.propulsion)
    defects = ca.vertcat(
        x1[_NI["x"]] - x0[_NI["x"]] - dt * xd,
        x1[_NI["y"]] - x0[_NI["y"]] - dt * yd,
        h1 - h0 - dt * r.h_dot,
        (h1 + v1 * v1 / (2 * g)) - (h0 + v0 * v0 / (2 * g)) - dt * e_height_rate,
        ps1 - ps0 - dt * r.psi_dot,
        x1[_NI["E"]] - x0[_NI["E"]] - dt * batt.energy_rate(pb, p.battery),
        x1[_NI["C"]] - x0[_NI["C"]] - dt * cov,
    )
    lift_ratio = r.gamma_dot * vm / g  # = L cos(phi) / W - cos(gamma): 0 is the quasi-steady lift balance
    n_v, n_h = dynamics.load_factors(hm, vm, alpha, phi, p, mu_air)
    path = ca.vertcat(lift_ratio, n_h, n_v, r.psi_dot, p_sun - pb - p_eng)
    return ca.Function(
        "survey_interval",
        [x0, x1, u, sun, dt],
        [defects, path, p_sun, p_eng, cov],
        ["x0", "x1", "u", "sun", "dt"],
        ["defects", "path", "p_sun", "p_eng", "cov"],
    )


def _sun_blocks(sun: SunTable, t: np.ndarray, frac: np.ndarray) -> np.ndarray:
    """(5, M N) sun samples (rows n, e, u, e0, airmass) at the sub-points, interval after
    interval: the argument of the mapped interval function (one (5, M) block per interval)."""
    tt = t[:-1, None] + np.diff(t)[:, None] * frac[None, :]  # (N, M): column k M + j is interval k, sub-point j
    return np.stack([np.asarray(v, dtype=float) for v in sun.sample(tt.ravel())])


def _guess(p: AircraftParams, m: Mission, t: np.ndarray, sun: SunTable) -> tuple[np.ndarray, np.ndarray]:
    """A circle at V_min, at z = 0 while the sun is low and at h_max of the sensor while it is
    high, the battery drained at night and charged by day."""
    n = len(t) - 1
    g = p.atmosphere.g
    span = t[-1] - t[0]
    omega = 2 * math.pi * max(1, round(0.5 * m.psi_dot_max * span / (2 * math.pi))) / span
    tau = t - t[0]
    psi = omega * tau
    rad = m.v_min / omega
    elev = np.asarray(sun.sample(t).u)
    target = np.where(
        elev > math.sin(math.radians(25.0)),
        min(p.sensor.h_max if p.sensor.model != "none" else 0.0, p.limits.h_max),
        p.limits.h_min,
    )
    target[0] = target[-1] = p.limits.h_min
    climb = m.v_min * math.sin(0.5 * p.limits.gamma_max)
    h = target.astype(float).copy()
    for _ in range(2):  # rate-limit the ramps both ways
        for k in range(1, n + 1):
            h[k] = min(h[k], h[k - 1] + climb * (t[k] - t[k - 1]))
        for k in range(n - 1, -1, -1):
            h[k] = min(h[k], h[k + 1] + climb * (t[k + 1] - t[k]))
    b = p.battery
    soc = np.interp(
        tau,
        [0, 0.3 * span, 0.6 * span, span],
        [b.initial_soc, b.soc_min + 0.05, b.soc_max, 0.5 * (b.soc_min + b.soc_max)],
    )
    cov = np.asarray(sensor.coverage_range(h, p.sensor), dtype=float)
    c = np.concatenate([[0.0], np.cumsum(0.5 * (cov[1:] + cov[:-1]) * np.diff(t))])
    X = np.column_stack(
        [rad * np.sin(psi), rad * (1 - np.cos(psi)), h, np.full(n + 1, m.v_min), psi, soc * b.capacity, c]
    )
    gam = np.arcsin(np.clip(np.diff(h) / np.diff(t) / m.v_min, -1, 1))
    phi = math.atan(m.v_min * omega / g)
    hm = 0.5 * (h[1:] + h[:-1])
    q_s = 0.5 * np.asarray(density(hm, p.atmosphere)) * m.v_min**2 * p.aero.wing_area
    cl = p.mass * g * np.cos(gam) / math.cos(phi) / q_s
    alpha = (
        cl / p.aero.cl_alpha
        if p.aero.model == "drag_polar"
        else np.full(n, 0.5 * (p.limits.alpha_min + p.limits.alpha_max))
    )
    drag = (
        q_s * (p.aero.cd0 + p.aero.induced_drag_factor * cl * cl)
        if p.aero.model == "drag_polar"
        else np.full(n, 0.1 * p.limits.thrust_max)
    )
    thrust = np.clip(drag + p.mass * g * np.sin(gam), p.limits.thrust_min, p.limits.thrust_max)
    pb = np.diff(soc * b.capacity) / np.diff(t)
    U = np.column_stack([thrust, alpha, np.full(n, phi), gam, np.clip(pb, -b.discharge_limit, b.charge_limit)])
    return X, U


def solve_survey(
    p: AircraftParams,
    m: Mission,
    objective: str,
    t: np.ndarray,
    sun: SunTable,
    soc_weight: float = DEFAULT_SOC_WEIGHT,
    max_iter: int = 3000,
    max_wall_s: float = 290.0,
    verbose: bool = False,
) -> SurveyPlan:
    """Build and solve the survey NLP on the node times ``t`` (UNIX s, uniform); see the
    module docstring."""
    import casadi as ca

    if objective not in OBJECTIVES:
        raise SurveyError(f"objective {objective!r} is not one of {', '.join(OBJECTIVES)}")
    n = len(t) - 1
    dts = np.diff(t)
    frac = sub_points(float(dts.max()))
    fi = _interval_function(p, m, frac)
    fmap = fi.map(n, "serial")
    lim, b = p.limits, p.battery
    cap = b.capacity
    c_ref = p.sensor.c_max * (t[-1] - t[0])
    xs = np.array([1e4, 1e4, 1e3, 10.0, 100.0, cap, c_ref])  # node scales
    us = np.array([lim.thrust_max, 0.1, 0.3, 0.1, max(b.charge_limit, b.discharge_limit, 1.0)])
    opti = ca.Opti()
    Xs = opti.variable(len(NODE), n + 1)
    Us = opti.variable(len(CTRL), n)
    X = ca.diag(xs) @ Xs
    U = ca.diag(us) @ Us
    defects, path, _, _, _ = fmap(X[:, :-1], X[:, 1:], U, ca.DM(_sun_blocks(sun, t, frac)), ca.DM(dts).T)
    # defect scales: the node scales, the energy height's in m of V^2 / (2 g) at V_min, the
    # coverage's in one interval at the best coverage range
    ds = xs.copy()
    ds[_NI["V"]] = m.v_min**2 / (2 * p.atmosphere.g)
    ds[_NI["C"]] = p.sensor.c_max * float(dts.max())
    opti.subject_to(ca.vec(ca.diag(1.0 / ds) @ defects) == 0)
    P_W = max(b.charge_limit, b.discharge_limit, 1.0)
    opti.subject_to(path[0, :] == 0)
    opti.subject_to(opti.bounded(-m.n_h_max, path[1, :], m.n_h_max))
    opti.subject_to(opti.bounded(-m.n_v_max, path[2, :], m.n_v_max))
    opti.subject_to(opti.bounded(-m.psi_dot_max * 60.0, 60.0 * path[3, :], m.psi_dot_max * 60.0))
    opti.subject_to(path[4, :] / P_W >= 0)
    # bounds (eq. 16)
    opti.subject_to(opti.bounded(lim.h_min / xs[2], Xs[_NI["h"], :], lim.h_max / xs[2]))
    opti.subject_to(opti.bounded(m.v_min / xs[3], Xs[_NI["V"], :], m.v_max / xs[3]))
    opti.subject_to(opti.bounded(b.soc_min, Xs[_NI["E"], :], b.soc_max))
    opti.subject_to(opti.bounded(lim.thrust_min / us[0], Us[_CI["T"], :], 1.0))
    opti.subject_to(opti.bounded(lim.alpha_min / us[1], Us[_CI["alpha"], :], lim.alpha_max / us[1]))
    opti.subject_to(opti.bounded(-lim.bank_max / us[2], Us[_CI["phi"], :], lim.bank_max / us[2]))
    opti.subject_to(opti.bounded(-lim.gamma_max / us[3], Us[_CI["gamma"], :], lim.gamma_max / us[3]))
    opti.subject_to(opti.bounded(-b.discharge_limit / us[4], Us[_CI["P_battery"], :], b.charge_limit / us[4]))
    # boundary conditions (eq. 17, Table 1)
    start = {"x": 0.0, "y": 0.0, "h": lim.h_min, "V": m.v_min, "psi": 0.0, "E": b.initial_energy, "C": 0.0}
    for k, v in start.items():
        opti.subject_to(Xs[_NI[k], 0] == v / xs[_NI[k]])
    opti.subject_to(Us[_CI["gamma"], 0] == 0.0)  # gamma_0 = 0
    if m.return_to_origin:
        for k in ("x", "y", "h"):
            opti.subject_to(Xs[_NI[k], n] == start[k] / xs[_NI[k]])
    c_end = X[_NI["C"], n] / c_ref
    soc_end = X[_NI["E"], n] / cap
    # a small regularisation: the path is otherwise degenerate (any closed track of the same
    # altitude profile covers the same); smooth controls and little bank are preferred
    reg = REGULARISATION * (ca.sumsqr(Us[:, 1:] - Us[:, :-1]) + ca.sumsqr(Us[_CI["phi"], :])) / n
    opti.minimize(-(c_end + soc_weight * soc_end) + reg if objective == "coverage+energy" else -c_end + reg)
    X0, U0 = _guess(p, m, t, sun)
    opti.set_initial(Xs, (X0 / xs).T)
    opti.set_initial(Us, (U0 / us).T)
    opts = {
        **{f"ipopt.{k}": v for k, v in IPOPT_OPTIONS.items()},
        "ipopt.max_iter": max_iter,
        "ipopt.max_wall_time": max_wall_s,
        "ipopt.print_level": 5 if verbose else 0,
        "print_time": False,
        "ipopt.sb": "yes",
        "expand": True,
    }
    tic = time.perf_counter()
    attempts = []
    iterations = 0
    for strategy in MU_STRATEGIES:  # the failure policy: the next strategy from the same guess
        left = max_wall_s - (time.perf_counter() - tic)
        if attempts and left < 5.0:
            break
        opti.solver("ipopt", {**opts, "ipopt.mu_strategy": strategy, "ipopt.max_wall_time": max(left, 1.0)})
        try:
            get = opti.solve().value
            success = True
        except RuntimeError:  # IPOPT did not converge: keep its last iterate and status
            get = opti.debug.value
            success = False
        stats = opti.stats()
        iterations += int(stats.get("iter_count", 0))
        attempts.append(f"{strategy}: {stats.get('return_status', 'unknown')}")
        if success:
            break
    solve_s = time.perf_counter() - tic
    Xv = np.asarray(get(X)).T
    Uv = np.asarray(get(U)).reshape(len(CTRL), n).T
    return SurveyPlan(
        p,
        m,
        objective,
        t,
        Xv,
        Uv,
        str(stats.get("return_status", "unknown")),
        success and bool(stats.get("success", False)),
        solve_s,
        iterations,
        c_ref,
        {"attempts": attempts},
    )


def interval_values(plan: SurveyPlan, sun: SunTable) -> dict[str, np.ndarray]:
    """Per-interval solar power, engine power (W) and mean coverage range (m) of a plan."""
    import casadi as ca

    p, m = plan.params, plan.mission
    frac = sub_points(float(np.diff(plan.t).max()))
    fi = _interval_function(p, m, frac)
    n = len(plan.t) - 1
    fmap = fi.map(n, "serial")
    out = fmap(
        ca.DM(plan.X[:-1].T),
        ca.DM(plan.X[1:].T),
        ca.DM(plan.U.T),
        ca.DM(_sun_blocks(sun, plan.t, frac)),
        ca.DM(np.diff(plan.t)).T,
    )
    path = np.asarray(out[1])
    return {
        "p_sun": np.asarray(out[2]).ravel(),
        "p_eng": np.asarray(out[3]).ravel(),
        "cov": np.asarray(out[4]).ravel(),
        "n_v": path[2],
        "n_h": path[1],
        "psi_dot": path[3],
    }

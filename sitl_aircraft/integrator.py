"""The truth-model time step: RK4 on the flight states with the physical battery.

Why RK4 with a short step: the aircraft has a lightly damped phugoid (period ~14 s,
REFERENCE.md).  Classical RK4 at h = 1 s resolves it with omega h = 0.45, where its amplitude
error per step is ~(omega h)^6/144 = 6e-5, i.e. negligible next to the phugoid's own
aerodynamic damping (time constant ~90 s).  One explicit 8 s step would be unstable; the
planner's transcriptions are implicit (see gcs_planner.nmpc).

Battery (paper eqs. 23-24, REFERENCE.md limits): the battery takes P_solar - P_N within its
charge and discharge limits, never exceeds its capacity (the surplus solar power is
curtailed) and never goes below zero: with an empty battery (or one at its discharge limit)
the motor gets only the power there is, and the thrust is scaled down accordingly (the
aircraft glides).

The step is compiled once per parameter set with CasADi (a ~10 us call), so a 24 h day at
1 s costs about a second of CPU.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np

from .model import backend, dynamics, propulsion
from .model.atmosphere import density
from .params import AircraftParams

__all__ = ["StepAux", "TruthStep", "OrbitFlight", "TrackFlight", "N_STATE", "N_CONTROL", "N_SUN", "N_WIND"]

N_STATE = 7  # x, y, h, V, gamma, psi, E
N_CONTROL = 3  # T, alpha, phi
N_SUN = 5  # n, e, u, e0, airmass
N_WIND = 2  # wind north, east (m/s), steady over the step


class StepAux(NamedTuple):
    """Power flows over one step (W, averaged over the step) and the obliquity."""

    p_solar: float
    p_required: float
    p_battery: float
    p_curtailed: float
    mu: float
    thrust: float  # thrust actually produced, N (less than commanded on an empty battery)


def _powered_thrust(h: Any, v: Any, e_batt: Any, thrust: Any, p_solar: Any, p: AircraftParams) -> Any:
    """Thrust the power system can deliver: all of it unless the battery is empty or at its
    discharge limit, then scaled by available / demanded propulsion power."""
    rho = density(h, p.atmosphere)
    p_prop = propulsion.propulsion_power(thrust, v, rho, p.propulsion)
    discharge = backend.where(e_batt > 0.0, p.battery.discharge_limit, 0.0)
    avail = p_solar + discharge - p.propulsion.payload_power
    scale = backend.clip(avail / backend.fmax(p_prop, 1e-9), 0.0, 1.0)
    return thrust * scale


def _rates(x: Any, u: Any, sun: Any, wind: Any, p: AircraftParams, mu_air: float) -> tuple[list[Any], list[Any]]:
    import casadi as ca

    _, _, h, v, gam, psi, e_batt = (x[i] for i in range(N_STATE))
    thrust, alpha, phi = u[0], u[1], u[2]
    s = dynamics.SunSample(sun[0], sun[1], sun[2], sun[3], sun[4])
    pw0 = dynamics.powers(h, v, gam, psi, thrust, alpha, phi, s, p)
    t_eff = _powered_thrust(h, v, e_batt, thrust, pw0.solar, p)
    r = dynamics.flight_rates(h, v, gam, psi, t_eff, alpha, phi, p, mu_air)
    rho = density(h, p.atmosphere)
    p_req = propulsion.power_required(t_eff, v, rho, p.propulsion)
    b = p.battery
    p_batt = ca.fmin(ca.fmax(pw0.solar - p_req, -b.discharge_limit), b.charge_limit)
    xdot = [r.x_dot + wind[0], r.y_dot + wind[1], r.h_dot, r.v_dot, r.gamma_dot, r.psi_dot, p_batt]
    return xdot, [pw0.solar, p_req, pw0.mu, t_eff]


@dataclass
class TruthStep:
    """Compiled RK4 step ``x_next, aux = step(x, u, sun, wind)`` of length ``dt`` seconds.

    ``x`` is (x, y, h, V, gamma, psi, E) in SI; ``u`` (T, alpha, phi); ``sun`` a
    :class:`~sitl_aircraft.model.dynamics.SunSample` held over the step; ``wind`` (north, east)
    m/s.  The battery energy is clipped to [0, capacity] after the step; the energy that did
    not fit is reported as curtailed power.
    """

    params: AircraftParams
    dt: float = 1.0

    def __post_init__(self) -> None:
        import casadi as ca

        p = self.params
        mu_air = dynamics.ModelConstants.of(p).mu
        x = ca.SX.sym("x", N_STATE)
        u = ca.SX.sym("u", N_CONTROL)
        sun = ca.SX.sym("sun", N_SUN)
        wind = ca.SX.sym("wind", N_WIND)
        dt = self.dt

        def f(xx: Any) -> tuple[Any, Any]:
            xd, aux = _rates(xx, u, sun, wind, p, mu_air)
            return ca.vertcat(*xd), aux

        k1, a1 = f(x)
        k2, _ = f(x + 0.5 * dt * k1)
        k3, _ = f(x + 0.5 * dt * k2)
        k4, a4 = f(x + dt * k3)
        xn = x + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
        cap = p.battery.capacity
        e_raw = xn[6]
        e_new = ca.fmin(ca.fmax(e_raw, 0.0), cap)
        xn = ca.vertcat(xn[:6], e_new)
        p_batt = (e_new - x[6]) / dt
        curtailed = (e_raw - e_new) / dt
        aux = ca.vertcat(0.5 * (a1[0] + a4[0]), 0.5 * (a1[1] + a4[1]), p_batt, ca.fmax(curtailed, 0.0), a1[2], a1[3])
        self._fn = ca.Function("truth_step", [x, u, sun, wind], [xn, aux], ["x", "u", "sun", "wind"], ["x_next", "aux"])

    def __call__(self, x: np.ndarray, u: np.ndarray, sun: dynamics.SunSample, wind: tuple[float, float] = (0.0, 0.0)) -> tuple[np.ndarray, StepAux]:
        xn, aux = self._fn(x, u, list(sun), list(wind))
        return np.asarray(xn).ravel(), StepAux(*np.asarray(aux).ravel().tolist())

    @property
    def function(self) -> Any:
        """The CasADi Function (for ``mapaccum`` or code generation)."""
        return self._fn


class OrbitFlight:
    """The truth step closed with :func:`sitl_aircraft.guidance.orbit_controls`, compiled and
    accumulated over ``chunk`` steps per call (one CasADi call per chunk keeps a 24 h day at
    1 s steps near a second of CPU).

    ``run(x, ref, sun_cols)`` flies ``chunk`` steps with a constant orbit reference; sun_cols is
    a (5, chunk) array of the sun at each step's start.  Returns the states after each step
    (7, chunk) and the aux rows (6, chunk): p_solar, p_required, p_battery, p_curtailed, mu,
    thrust.
    """

    def __init__(self, params: AircraftParams, dt: float = 1.0, chunk: int = 10) -> None:
        import casadi as ca

        from .guidance import OrbitRef, orbit_controls

        self.step = TruthStep(params, dt)
        self.chunk = chunk
        x = ca.SX.sym("x", N_STATE)
        ref = ca.SX.sym("ref", len(OrbitRef._fields))
        sun = ca.SX.sym("sun", N_SUN)
        wind = ca.SX.sym("wind", N_WIND)
        u = ca.vertcat(*orbit_controls(x[0], x[1], x[2], x[3], x[4], x[5], OrbitRef(*(ref[i] for i in range(ref.shape[0]))), params))
        xn, aux = self.step.function(x, u, sun, wind)
        one = ca.Function("orbit_step", [x, ref, sun, wind], [xn, ca.vertcat(aux[:5], u[0], u[1], u[2], aux[5])])
        self._acc = one.mapaccum(chunk)
        self._ca = ca

    def run(self, x: np.ndarray, ref: Any, sun_cols: np.ndarray, wind: tuple[float, float] = (0.0, 0.0)) -> tuple[np.ndarray, np.ndarray]:
        ca = self._ca
        refm = ca.repmat(ca.DM(list(ref)), 1, self.chunk)
        windm = ca.repmat(ca.DM(list(wind)), 1, self.chunk)
        xs, aux = self._acc(ca.DM(x), refm, ca.DM(sun_cols), windm)
        return xs.full(), aux.full()


class TrackFlight:
    """The truth step closed with :func:`sitl_aircraft.guidance.track_controls`, accumulated
    over ``chunk`` steps per call.

    ``run(x, refs, sun_cols)``: ``refs`` is a (9, chunk) array of the planned
    :class:`~sitl_aircraft.guidance.TrackRef` at each step's start; returns the states after
    each step (7, chunk) and aux rows (9, chunk): p_solar, p_required, p_battery, p_curtailed,
    mu, T_cmd, alpha, phi, thrust produced.
    """

    def __init__(self, params: AircraftParams, dt: float = 1.0, chunk: int = 10) -> None:
        import casadi as ca

        from .guidance import TrackRef, track_controls

        self.step = TruthStep(params, dt)
        self.chunk = chunk
        x = ca.SX.sym("x", N_STATE)
        ref = ca.SX.sym("ref", len(TrackRef._fields))
        sun = ca.SX.sym("sun", N_SUN)
        wind = ca.SX.sym("wind", N_WIND)
        u = ca.vertcat(*track_controls(x[0], x[1], x[2], x[3], x[4], x[5], TrackRef(*(ref[i] for i in range(ref.shape[0]))), params))
        xn, aux = self.step.function(x, u, sun, wind)
        one = ca.Function("track_step", [x, ref, sun, wind], [xn, ca.vertcat(aux[:5], u[0], u[1], u[2], aux[5])])
        self.function = one
        self._acc = one.mapaccum(chunk)
        self._ca = ca

    def run(self, x: np.ndarray, refs: np.ndarray, sun_cols: np.ndarray, wind: tuple[float, float] = (0.0, 0.0)) -> tuple[np.ndarray, np.ndarray]:
        ca = self._ca
        windm = ca.repmat(ca.DM(list(wind)), 1, self.chunk)
        xs, aux = self._acc(ca.DM(x), ca.DM(refs), ca.DM(sun_cols), windm)
        return xs.full(), aux.full()

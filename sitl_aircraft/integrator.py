"""The truth-model time step: RK4 on the flight states with the physical battery.

Why RK4 with a short step: the aircraft has a lightly damped phugoid (period ~14 s,
docs/reference.md, "Numerics").  Classical RK4 at h = 1 s resolves it with omega h = 0.45, where its amplitude
error per step is ~(omega h)^6/144 = 6e-5, i.e. negligible next to the phugoid's own
aerodynamic damping (time constant ~90 s).  One explicit 8 s step would be unstable; the
planner's transcriptions are implicit (see gcs_planner.nmpc).

Battery (paper eqs. 23-24, limits of docs/reference.md, "Aircraft preset martin2018"): the battery takes P_solar - P_N
within its charge and discharge limits, never exceeds its capacity (the battery management's
``soc_max``; the surplus solar power is curtailed) and never goes below zero (``soc_min``);
an equivalent-circuit battery stores p - R I^2 of the terminal power p
(:mod:`sitl_aircraft.model.battery`).  With an empty battery (or one at its discharge limit)
the motor gets only the power there is, and the thrust is scaled down accordingly (the
aircraft glides).

The step is compiled once per parameter set with CasADi (a ~10 us call), so a 24 h day at
1 s costs about a second of CPU.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, NamedTuple

import numpy as np

from .layout import AUGMENTED, AUX, CONTROL, STATE
from .model import backend, battery, dynamics, propulsion
from .model.atmosphere import density
from .params import AircraftParams

if TYPE_CHECKING:
    from .guidance import OrbitRef

__all__ = [
    "StepAux",
    "TruthStep",
    "RateLimits",
    "ClosedLoop",
    "DEFAULT_RATES",
    "N_STATE",
    "N_AUG",
    "N_CONTROL",
    "N_SUN",
    "N_WIND",
]

N_STATE = len(STATE)  # x, y, h, V, gamma, psi, E
N_CONTROL = CONTROL.guidance.stop - CONTROL.guidance.start  # type: ignore[attr-defined]  # T, alpha, bank
N_SUN = len(dynamics.SunSample._fields)  # n, e, u, e0, airmass
N_WIND = 2  # wind north, east (m/s), steady over the step
N_AUG = len(AUGMENTED)  # the state plus the last command: thrust, alpha, bank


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
    discharge = backend.where(e_batt > p.battery.energy_min, p.battery.discharge_limit, 0.0)
    avail = p_solar + discharge - p.propulsion.payload_power
    scale = backend.clip(avail / backend.fmax(p_prop, 1e-9), 0.0, 1.0)
    return thrust * scale


class _RateAux(NamedTuple):
    """What the state derivative also gives at one evaluation: solar power, power required,
    obliquity and thrust produced."""

    p_solar: Any
    p_required: Any
    mu: Any
    thrust: Any


def _rates(x: Any, u: Any, sun: Any, wind: Any, p: AircraftParams, mu_air: float) -> tuple[list[Any], _RateAux]:
    """State derivative in :data:`~sitl_aircraft.layout.STATE` order and the step's aux values;
    ``u`` is the guidance controls (T, alpha, bank)."""
    import casadi as ca

    h, v, gam, psi, e_batt = x[STATE.h], x[STATE.V], x[STATE.gamma], x[STATE.psi], x[STATE.E]
    thrust, alpha, phi = u[CONTROL.T], u[CONTROL.alpha], u[CONTROL.bank]
    s = dynamics.SunSample(*(sun[i] for i in range(N_SUN)))
    pw0 = dynamics.powers(h, v, gam, psi, thrust, alpha, phi, s, p)
    t_eff = _powered_thrust(h, v, e_batt, thrust, pw0.solar, p)
    r = dynamics.flight_rates(h, v, gam, psi, t_eff, alpha, phi, p, mu_air)
    rho = density(h, p.atmosphere)
    p_req = propulsion.power_required(t_eff, v, rho, p.propulsion)
    b = p.battery
    p_batt = ca.fmin(ca.fmax(pw0.solar - p_req, -b.discharge_limit), b.charge_limit)
    rates = {
        "x": r.x_dot + wind[0],
        "y": r.y_dot + wind[1],
        "h": r.h_dot,
        "V": r.v_dot,
        "gamma": r.gamma_dot,
        "psi": r.psi_dot,
        "E": battery.energy_rate(p_batt, b),
    }
    return [rates[name] for name in STATE], _RateAux(pw0.solar, p_req, pw0.mu, t_eff)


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
        e_raw = xn[STATE.E]
        e_new = ca.fmin(ca.fmax(e_raw, p.battery.energy_min), p.battery.energy_max)
        xn = ca.vertcat(xn[STATE.flight], e_new)  # type: ignore[attr-defined]
        p_batt = (e_new - x[STATE.E]) / dt
        curtailed = (e_raw - e_new) / dt
        aux = ca.vertcat(
            *StepAux(
                p_solar=0.5 * (a1.p_solar + a4.p_solar),
                p_required=0.5 * (a1.p_required + a4.p_required),
                p_battery=p_batt,
                p_curtailed=ca.fmax(curtailed, 0.0),
                mu=a1.mu,
                thrust=a1.thrust,
            )
        )
        self._fn = ca.Function("truth_step", [x, u, sun, wind], [xn, aux], ["x", "u", "sun", "wind"], ["x_next", "aux"])

    def __call__(
        self, x: np.ndarray, u: np.ndarray, sun: dynamics.SunSample, wind: tuple[float, float] = (0.0, 0.0)
    ) -> tuple[np.ndarray, StepAux]:
        xn, aux = self._fn(x, u, list(sun), list(wind))
        return np.asarray(xn).ravel(), StepAux(*np.asarray(aux).ravel().tolist())

    @property
    def function(self) -> Any:
        """The CasADi Function (for ``mapaccum`` or code generation)."""
        return self._fn


@dataclass(frozen=True)
class RateLimits:
    """Command rate limits: thrust N/s, alpha rad/s, bank rad/s."""

    thrust: float
    alpha: float
    bank: float


#: The vehicle's default command rate limits (``[autopilot]`` of the vehicle config).
DEFAULT_RATES = RateLimits(50.0, math.radians(2.0), math.radians(3.0))


class ClosedLoop:
    """The truth step (:class:`~sitl_aircraft.integrator.TruthStep`) closed with the guidance
    laws and the rate limiter, compiled once and accumulated with ``mapaccum``.

    This is the autopilot of the vehicle (GUIDED tracking and LOITER orbit) and of every
    prediction of it: the baselines, the planner's state prediction, the NMPC's initial guess.
    ``rates=None`` flies without a command rate limiter.  The guidance laws fly the aircraft's
    feedback gains (``params.gains``, the ``[gains]`` table of its file).

    The integrated state is ``xa``, :data:`~sitl_aircraft.layout.AUGMENTED` (x, y, h, V, gamma,
    psi, E, T_cmd, alpha_cmd, bank_cmd): the flight state plus the last command.  ``track(xa, refs, sun, wind)`` and
    ``orbit(xa, ref, sun, wind)`` fly ``n`` steps (n = columns of ``sun``, any n >= 1: it is
    split into the compiled chunk sizes) and return the augmented states after each step
    (10, n) and the aux rows (9, n), :data:`~sitl_aircraft.layout.AUX`: p_solar, p_required,
    p_battery, p_curtailed (W, step means), mu, the guidance commands T, alpha, bank before the
    rate limiter, thrust produced.
    ``refs`` is (9, n) :class:`~sitl_aircraft.guidance.TrackRef` rows, ``ref`` an
    :class:`~sitl_aircraft.guidance.OrbitRef` (8,), ``wind`` (2, n) north/east m/s.
    """

    def __init__(
        self,
        params: AircraftParams,
        dt: float,
        rates: RateLimits | None = DEFAULT_RATES,
        chunks: tuple[int, ...] = (60, 10, 1),
    ) -> None:
        import casadi as ca

        from .guidance import OrbitRef, TrackRef, orbit_controls, track_controls

        self._ca = ca
        self.dt = dt
        self.step = TruthStep(params, dt)
        xa = ca.SX.sym("xa", N_AUG)
        sun = ca.SX.sym("sun", N_SUN)
        wind = ca.SX.sym("wind", N_WIND)
        big = 1e9  # no rate limit
        dmax = ca.DM([rates.thrust * dt, rates.alpha * dt, rates.bank * dt] if rates is not None else [big, big, big])

        def close(ug: tuple[Any, Any, Any], ref: Any, name: str) -> Any:
            ugv = ca.vertcat(*ug)
            up = xa[AUGMENTED.commands]  # type: ignore[attr-defined]
            u = up + ca.fmin(ca.fmax(ugv - up, -dmax), dmax)
            xn, aux = self.step.function(xa[AUGMENTED.state], u, sun, wind)  # type: ignore[attr-defined]
            # the aux row by name: the step's power flows and thrust, the guidance commands
            row = dict(zip(StepAux._fields, ca.vertsplit(aux)))
            row.update(zip(AUGMENTED.names[AUGMENTED.commands], ca.vertsplit(ugv)))  # type: ignore[attr-defined]
            # AUGMENTED is the state, then the commands
            return ca.Function(
                name, [xa, ref, sun, wind], [ca.vertcat(xn, u), ca.vertcat(*(row[field] for field in AUX))]
            )

        tref = ca.SX.sym("tref", len(TrackRef._fields))
        oref = ca.SX.sym("oref", len(OrbitRef._fields))
        s = [xa[AUGMENTED.index(name)] for name in STATE.names[STATE.flight]]  # type: ignore[attr-defined]
        ftrack = close(
            track_controls(*s, TrackRef(*(tref[i] for i in range(tref.shape[0]))), params), tref, "track_step"
        )
        forbit = close(
            orbit_controls(*s, OrbitRef(*(oref[i] for i in range(oref.shape[0]))), params), oref, "orbit_step"
        )
        self.chunks = tuple(sorted(set(chunks), reverse=True))
        if self.chunks[-1] != 1:
            raise ValueError("chunk sizes must include 1")
        self._track = {n: ftrack.mapaccum(n) for n in self.chunks}
        self._orbit = {n: forbit.mapaccum(n) for n in self.chunks}

    def _pieces(self, n: int) -> list[int]:
        out = []
        for c in self.chunks:
            while n >= c:
                out.append(c)
                n -= c
        return out

    def _run(self, fns: dict, xa: Any, ref: Any, ref_cols: bool, sun: Any, wind: Any) -> tuple[np.ndarray, np.ndarray]:
        # numpy in and out of the compiled chunks: CasADi takes the arrays as they are (a DM made
        # and sliced per chunk cost more than the chunk's ten steps)
        sun, wind, ref = np.asarray(sun, dtype=float), np.asarray(wind, dtype=float), np.asarray(ref, dtype=float)
        n = int(sun.shape[1])
        x = np.asarray(xa, dtype=float)
        xs_parts, aux_parts = [], []
        i = 0
        for c in self._pieces(n):
            r = ref[:, i : i + c] if ref_cols else ref
            xs, aux = fns[c](x, r, sun[:, i : i + c], wind[:, i : i + c])
            xs, aux = xs.full(), aux.full()
            xs_parts.append(xs)
            aux_parts.append(aux)
            x = xs[:, -1]
            i += c
        if len(xs_parts) == 1:
            return xs_parts[0], aux_parts[0]
        return np.hstack(xs_parts), np.hstack(aux_parts)

    def track(self, xa: np.ndarray, refs: np.ndarray, sun: Any, wind: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Fly the plan references ``refs`` (9, n); see the class docstring."""
        return self._run(self._track, xa, refs, True, sun, wind)

    def orbit(
        self, xa: np.ndarray, ref: OrbitRef | np.ndarray, sun: Any, wind: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """Fly the orbit ``ref`` for n steps; see the class docstring."""
        return self._run(self._orbit, xa, np.asarray(list(ref), dtype=float), False, sun, wind)

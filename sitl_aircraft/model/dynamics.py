"""Point-mass flight dynamics and energy balance, paper eqs. (4)-(9) and (22)-(26).

State (SI, north-east-up frame of :mod:`sitl_aircraft.model.solar`):
    x north (m), y east (m), h altitude (m), V airspeed (m/s), gamma flight-path angle (rad),
    psi heading clockwise from north (rad), E battery energy (J).
Controls: T thrust (N), alpha angle of attack (rad), phi bank (rad), and, in the optimiser,
P_battery (W, positive charging).
Sun inputs: unit sun vector (north, east, up) and direct-normal irradiance (W/m^2).

The functions take and return plain tuples so the same code runs on floats, numpy arrays
and CasADi symbols.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, NamedTuple

from ..params import AircraftParams
from .aero import lift_drag
from .atmosphere import density, pressure, viscosity
from .backend import lib, where
from .propulsion import power_required
from .solar import dni_at_altitude, obliquity, solar_power

__all__ = [
    "STATE_NAMES",
    "CONTROL_NAMES",
    "FlightRates",
    "Powers",
    "flight_rates",
    "powers",
    "dni",
    "SunSample",
    "pressure_ratio",
    "total_energy",
    "ModelConstants",
    "load_factors",
    "controls_from_load_factors",
]

STATE_NAMES = ("x", "y", "h", "V", "gamma", "psi", "E")
CONTROL_NAMES = ("T", "alpha", "phi")


@dataclass(frozen=True)
class ModelConstants:
    """Derived constants of a parameter set, computed once (mu from Sutherland's law)."""

    mu: float

    @classmethod
    def of(cls, p: AircraftParams) -> "ModelConstants":
        return cls(mu=viscosity(p.atmosphere, p.aero))


class FlightRates(NamedTuple):
    """Time derivatives of the flight states, eqs. (4)-(9)."""

    x_dot: Any
    y_dot: Any
    h_dot: Any
    v_dot: Any
    gamma_dot: Any
    psi_dot: Any


class Powers(NamedTuple):
    """Power flows, W: solar in (16), required out (22), and the obliquity (14)."""

    solar: Any
    required: Any
    mu: Any


def flight_rates(
    h: Any, v: Any, gamma: Any, psi: Any, thrust: Any, alpha: Any, phi: Any, p: AircraftParams, mu: float
) -> FlightRates:
    """Zero-wind point-mass equations of motion, eqs. (4)-(9); ``mu`` air viscosity, Pa s."""
    m = lib(h, v, gamma, psi, thrust, alpha, phi)
    g = p.atmosphere.g
    rho = density(h, p.atmosphere)
    lift, drag = lift_drag(rho, v, alpha, mu, p.aero)
    cg, sg = m.cos(gamma), m.sin(gamma)
    mass = p.mass
    return FlightRates(
        x_dot=v * m.cos(psi) * cg,
        y_dot=v * m.sin(psi) * cg,
        h_dot=v * sg,
        v_dot=(thrust - drag) / mass - g * sg,
        gamma_dot=lift * m.cos(phi) / (mass * v) - g / v * cg,
        psi_dot=lift * m.sin(phi) / (mass * v * cg),
    )


def load_factors(h: Any, v: Any, alpha: Any, phi: Any, p: AircraftParams, mu: float) -> tuple[Any, Any]:
    """The seed's vertical and horizontal load factors (n_v, n_h) = (L cos phi, L sin phi) / W,
    Hosseini & Mesbahi eq. (11), of our controls alpha, phi (rad); dimensionless."""
    m = lib(h, v, alpha, phi)
    lift, _ = lift_drag(density(h, p.atmosphere), v, alpha, mu, p.aero)
    w = p.mass * p.atmosphere.g
    return lift * m.cos(phi) / w, lift * m.sin(phi) / w


def controls_from_load_factors(
    n_v: Any, n_h: Any, thrust: Any, h: Any, v: Any, p: AircraftParams
) -> tuple[Any, Any, Any]:
    """Our controls (T, alpha, phi) of the seed's (n_v, n_h, T) at altitude h (m) and speed v
    (m/s), for the drag polar (Hosseini & Mesbahi eqs. 11-12):

        n = sqrt(n_v^2 + n_h^2),  C_L = n W / (rho V^2 S / 2),  alpha = C_L / cl_alpha,
        phi = atan2(n_h, n_v),    T unchanged.

    With these, :func:`flight_rates` is the seed's eq. (10) term by term (L cos phi / W = n_v,
    L sin phi / W = n_h, D from eq. 12).  Raises ValueError for the fits of Martin et al.
    (their C_L(alpha, Re) is not inverted here)."""
    if p.aero.model != "drag_polar":
        raise ValueError("controls_from_load_factors needs aero.model = 'drag_polar'")
    m = lib(n_v, n_h, thrust, h, v)
    atan2 = m.arctan2 if m.__name__ == "numpy" else m.atan2
    n = m.sqrt(n_v * n_v + n_h * n_h)
    cl = n * p.mass * p.atmosphere.g / (0.5 * density(h, p.atmosphere) * v * v * p.aero.wing_area)
    return thrust, cl / p.aero.cl_alpha, atan2(n_h, n_v)


class SunSample(NamedTuple):
    """The sun at one instant: unit vector toward it (north, east, up), extraterrestrial
    irradiance E0 times the daylight fraction (W/m^2; 0 at night) and the relative air mass
    of the geometric zenith (finite, clamped at the horizon)."""

    n: Any
    e: Any
    u: Any
    e0: Any
    airmass: Any


def dni(h: Any, sun: SunSample, p: AircraftParams) -> Any:
    """Direct-normal irradiance at the aircraft, W/m^2 (docs/reference.md, "Solar input").

    At the fit's reference altitude (21.62 km, the published runs) unless
    ``p.solar.pressure_scaled_airmass``, which scales the air mass with p(h)/p(21.62 km).
    ``solar.model = "constant"``: the constant P_sd of Hosseini & Mesbahi (eq. 3) whenever the
    sun is up (``sun.e0 > 0``), 0 otherwise.
    """
    if p.solar.model == "constant":
        return where(sun.e0 > 0.0, p.solar.constant_irradiance * p.solar.irradiance_scale, 0.0)
    ratio = pressure_ratio(h, p) if p.solar.pressure_scaled_airmass else 1.0
    return dni_at_altitude(sun.e0, sun.airmass, ratio, p.solar)


def powers(
    h: Any, v: Any, gamma: Any, psi: Any, thrust: Any, alpha: Any, phi: Any, sun: SunSample, p: AircraftParams
) -> Powers:
    """Solar power in and power required out, eqs. (14)-(16) and (18)-(22), W.

    Pitch theta = alpha + gamma (paper, below eq. 13), or gamma alone with
    ``panel.pitch_reference = "flight_path"`` (Hosseini & Mesbahi eq. 5).
    """
    rho = density(h, p.atmosphere)
    pitch = gamma if p.panel.pitch_reference == "flight_path" else alpha + gamma
    mu = obliquity(pitch, phi, psi, sun.n, sun.e, sun.u)
    return Powers(
        solar=solar_power(mu, dni(h, sun, p), p),
        required=power_required(thrust, v, rho, p.propulsion),
        mu=mu,
    )


def pressure_ratio(h: Any, p: AircraftParams) -> Any:
    """p(h) / p(reference altitude of the DNI fit), for the air-mass pressure option."""
    return pressure(h, p.atmosphere) / pressure(p.solar.reference_altitude, p.atmosphere)


def total_energy(e_batt: Any, h: Any, h0: float, p: AircraftParams) -> Any:
    """Total stored energy E_batt + m g (h - h0), J, eqs. (25)-(26)."""
    return e_batt + p.mass * p.atmosphere.g * (h - h0)

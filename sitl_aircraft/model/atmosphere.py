"""Atmosphere: isothermal stratosphere of the 1976 Standard Atmosphere, paper eq. (17), or
its troposphere (``atmosphere.model = "standard_troposphere"``).

The stratosphere is valid from 11 km to 20 km (the standard's isothermal layer) and used by
the paper up to the 24.3 km ceiling.  The troposphere (0-11 km, for low-altitude aircraft such
as Hosseini & Mesbahi's, who cite the 1976 standard): T = T0 - L h,
p = p0 (T/T0)^(g/(R L)), rho = p / (R T).  SI units: m, kg/m^3, Pa, K, Pa s.
"""

from __future__ import annotations

from typing import Any

from ..params import Aero, Atmosphere
from .backend import fmax, lib

__all__ = ["density", "pressure", "viscosity"]


def _troposphere_ratio(h: Any, atm: Atmosphere) -> Any:
    """T(h) / T0 of the troposphere model (kept above 0.5: h below about 22 km)."""
    return fmax(1.0 - atm.lapse_rate * h / atm.t_0, 0.5)


def density(h: Any, atm: Atmosphere) -> Any:
    """Air density rho(h), kg/m^3, eq. (17): rho_11 exp(-g/(R T_11) (h - 11 000 m)); or the
    troposphere's rho0 (T/T0)^(g/(R L) - 1), rho0 = p0 / (R T0)."""
    if atm.model == "standard_troposphere":
        rho0 = atm.p_0 / (atm.r_air * atm.t_0)
        return rho0 * _troposphere_ratio(h, atm) ** (atm.g / (atm.r_air * atm.lapse_rate) - 1.0)
    return atm.rho_11 * lib(h).exp(-(atm.g / (atm.r_air * atm.t_11)) * (h - 11000.0))


def pressure(h: Any, atm: Atmosphere) -> Any:
    """Static pressure p(h), Pa, with the same isothermal scale height as eq. (17); or the
    troposphere's p0 (T/T0)^(g/(R L))."""
    if atm.model == "standard_troposphere":
        return atm.p_0 * _troposphere_ratio(h, atm) ** (atm.g / (atm.r_air * atm.lapse_rate))
    return atm.p_11 * lib(h).exp(-(atm.g / (atm.r_air * atm.t_11)) * (h - 11000.0))


def viscosity(atm: Atmosphere, aero: Aero) -> float:
    """Dynamic viscosity mu, Pa s, from Sutherland's law at T_11 (published runs: ~1.4217e-5)."""
    t = atm.t_11
    return aero.sutherland_mu_ref * t**1.5 / (t + aero.sutherland_s)

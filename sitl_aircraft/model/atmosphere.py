"""Atmosphere: isothermal stratosphere of the 1976 Standard Atmosphere, paper eq. (17).

Valid from 11 km to 20 km (the standard's isothermal layer) and used by the paper up to the
24.3 km ceiling.  SI units: m, kg/m^3, Pa, K, Pa s.
"""

from __future__ import annotations

from typing import Any

from ..params import Aero, Atmosphere
from .backend import lib

__all__ = ["density", "pressure", "viscosity"]


def density(h: Any, atm: Atmosphere) -> Any:
    """Air density rho(h), kg/m^3, eq. (17): rho_11 exp(-g/(R T_11) (h - 11 000 m))."""
    return atm.rho_11 * lib(h).exp(-(atm.g / (atm.r_air * atm.t_11)) * (h - 11000.0))


def pressure(h: Any, atm: Atmosphere) -> Any:
    """Static pressure p(h), Pa, with the same isothermal scale height as eq. (17)."""
    return atm.p_11 * lib(h).exp(-(atm.g / (atm.r_air * atm.t_11)) * (h - 11000.0))


def viscosity(atm: Atmosphere, aero: Aero) -> float:
    """Dynamic viscosity mu, Pa s, from Sutherland's law at T_11 (published runs: ~1.4217e-5)."""
    t = atm.t_11
    return aero.sutherland_mu_ref * t**1.5 / (t + aero.sutherland_s)

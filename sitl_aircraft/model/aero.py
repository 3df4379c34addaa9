"""Aerodynamics: paper eqs. (1)-(3) with the surface fits (10) and (11), Tables 4 and 5, or
the drag polar of Hosseini & Mesbahi 2013 eq. (12), selected by ``aero.model``.

The fits take the angle of attack in DEGREES; everything else here is SI (alpha in rad at the
interface, converted at the one call below).  Valid for Re 1.5e5..4.5e5 and alpha 0..10 deg.

The drag polar (``aero.model = "drag_polar"``): C_L = cl_alpha alpha (alpha from the zero-lift
line, a linear lift curve: the seed gives lift through the load factor, eq. 12, and never
names alpha), C_D = C_D0 + K C_L^2 with K = 1 / (pi e AR).
"""

from __future__ import annotations

import math
from typing import Any

from ..params import Aero

__all__ = ["reynolds", "lift_coefficient", "drag_coefficient", "lift_drag", "polar_drag_coefficient"]

_DEG = 180.0 / math.pi


def reynolds(rho: Any, v: Any, mu: float, aero: Aero) -> Any:
    """Reynolds number Re = rho V c / mu with c = sqrt(S AR)/AR, dimensionless."""
    return rho * v * aero.chord / mu


def polar_drag_coefficient(cl: Any, aero: Aero) -> Any:
    """C_D = C_D0 + K C_L^2, K = 1/(pi e AR) (Hosseini & Mesbahi eq. 12), dimensionless."""
    return aero.cd0 + aero.induced_drag_factor * cl * cl


def lift_coefficient(alpha: Any, re: Any, aero: Aero) -> Any:
    """C_L(alpha, Re), eq. (10) (or cl_alpha alpha for the drag polar); alpha in rad
    (converted to degrees for the fit)."""
    if aero.model == "drag_polar":
        return aero.cl_alpha * alpha
    a = alpha * _DEG
    a1, a2, a3, a4, a5, a6 = aero.cl
    return a1 + a2 * a + a3 * re + a4 * a * a + a5 * re * re + a6 * a * re


def drag_coefficient(alpha: Any, re: Any, aero: Aero) -> Any:
    """C_D(alpha, Re), eq. (11) (or the drag polar of eq. 12 of Hosseini & Mesbahi); alpha in
    rad (converted to degrees for the fit)."""
    if aero.model == "drag_polar":
        return polar_drag_coefficient(aero.cl_alpha * alpha, aero)
    a = alpha * _DEG
    b1, b2, b3, b4, b5, b6, b7, b8, b9 = aero.cd
    re2 = re * re
    return (b1 + b2 * re + b3 * re2) + a * (b4 + b5 * re + b6 * re2) + a * a * (b7 + b8 * re + b9 * re2)


def lift_drag(rho: Any, v: Any, alpha: Any, mu: float, aero: Aero) -> tuple[Any, Any]:
    """Lift and drag forces (L, D) in N, eqs. (1)-(3): q = rho V^2 / 2, L = q C_L S, D = q C_D S."""
    re = reynolds(rho, v, mu, aero)
    qs = 0.5 * rho * v * v * aero.wing_area
    return qs * lift_coefficient(alpha, re, aero), qs * drag_coefficient(alpha, re, aero)

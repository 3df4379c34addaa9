"""Propulsion: paper eqs. (18)-(22), or the constant propeller efficiency of Hosseini &
Mesbahi 2013 eq. (2) (``propulsion.model = "constant_efficiency"``).  SI: N, m/s, kg/m^3, W."""

from __future__ import annotations

from typing import Any

from ..params import Propulsion
from .backend import lib

__all__ = ["propeller_efficiency", "propulsion_power", "power_required"]


def propeller_efficiency(thrust: Any, v: Any, rho: Any, prop: Propulsion) -> Any:
    """Ideal (actuator-disk) propeller efficiency, eq. (19):
    eta_prop = 2 / (1 + sqrt(T / (A_disk V^2 rho/2) + 1)), A_disk = pi R_prop^2 (eq. 18);
    the constant ``prop_efficiency`` for the constant-efficiency model."""
    if prop.model == "constant_efficiency":
        return prop.prop_efficiency
    return 2.0 / (1.0 + lib(thrust, v, rho).sqrt(thrust / (prop.disk_area * v * v * rho * 0.5) + 1.0))


def propulsion_power(thrust: Any, v: Any, rho: Any, prop: Propulsion) -> Any:
    """Electrical power drawn by the propulsion system, W, eqs. (20)-(21):
    P_prop = V T / (eta_prop eta_motor) (Hosseini & Mesbahi eq. 2 with eta_motor = 1)."""
    return v * thrust / (propeller_efficiency(thrust, v, rho, prop) * prop.motor_efficiency)


def power_required(thrust: Any, v: Any, rho: Any, prop: Propulsion) -> Any:
    """Total power required for flight P_N = P_payload + P_propulsion, W, eq. (22)."""
    return prop.payload_power + propulsion_power(thrust, v, rho, prop)

"""Battery: the ideal store of Martin et al. (eq. 24) or the Li-S equivalent circuit of Hosseini
& Mesbahi 2013 (eqs. 6-9), selected by ``battery.model``.

The state stays the stored energy E (J) in both: for the circuit E = V_oc Q SOC, the energy
at the open-circuit voltage, so SOC = E / (Q V_oc) is derived.  ``p_battery`` is the power at
the battery's terminals, positive charging (the project's sign; the seed's P_Batt is its
negative, positive discharging).  With the current I (A, positive discharging) the seed's
eq. (6) reads P_Batt = V_oc I - R I^2, whose root is eq. (9)'s

    I = (V_oc - sqrt(V_oc^2 - 4 R P_Batt)) / (2 R) = -2 p / (V_oc + sqrt(V_oc^2 + 4 R p)),

written in the second form, which needs no division by R (R = 0 is the ideal store).  The
stored energy changes at dE/dt = -V_oc I = p - R I^2: charging stores less than the terminals
take and discharging drains more than they give, the resistive loss R I^2 both ways.  SOC
bounds (eq. 7) are ``battery.soc_min``/``soc_max``; the terminal power limits (eq. 8) are
``charge_limit``/``discharge_limit``.  Floats, numpy arrays or CasADi symbols; SI units.
"""

from __future__ import annotations

from typing import Any

from ..params import Battery
from .backend import fmax, lib

__all__ = ["current", "energy_rate", "loss", "seed_terminal_power", "soc_rate"]


def current(p_battery: Any, b: Battery) -> Any:
    """Battery current I, A, positive discharging, for the terminal power ``p_battery`` (W,
    positive charging), eq. (9); the ideal store has no voltage: I = -p / V_oc."""
    voc = b.open_circuit_voltage
    if b.model != "equivalent_circuit":
        return -p_battery / voc
    r = b.internal_resistance
    root = lib(p_battery).sqrt(fmax(voc * voc + 4.0 * r * p_battery, 1e-9 * voc * voc))
    return -2.0 * p_battery / (voc + root)


def energy_rate(p_battery: Any, b: Battery) -> Any:
    """dE/dt of the stored energy, W: ``p_battery`` itself for the ideal store (Martin et al.
    eq. 24); -V_oc I = p - R I^2 for the circuit (eqs. 6, 9)."""
    if b.model != "equivalent_circuit":
        return p_battery
    return -b.open_circuit_voltage * current(p_battery, b)


def loss(p_battery: Any, b: Battery) -> Any:
    """Resistive loss R I^2, W (0 for the ideal store)."""
    if b.model != "equivalent_circuit":
        return 0.0 * p_battery
    i = current(p_battery, b)
    return b.internal_resistance * i * i


def soc_rate(p_battery: Any, b: Battery) -> Any:
    """d SOC / dt, 1/s, eq. (9): -I / Q (Q in A s)."""
    return energy_rate(p_battery, b) / b.capacity


def seed_terminal_power(soc_dot: Any, b: Battery) -> Any:
    """The seed's P_Batt of eq. (6) (W, positive discharging) from d SOC / dt (1/s):
    -V_oc Q SOC' - R (Q SOC')^2 with Q in A s."""
    q = b.capacity_Ah * 3600.0
    return -b.open_circuit_voltage * q * soc_dot - b.internal_resistance * (q * soc_dot) ** 2

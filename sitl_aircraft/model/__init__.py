"""The aircraft and energy model of Martin et al. 2018 (Sec. II.A, eqs. 1-26).

Pure functions on floats, numpy arrays or CasADi symbols; SI units; frame north-east-up
(see :mod:`sitl_aircraft.model.solar`).
"""

from .aero import drag_coefficient, lift_coefficient, lift_drag, reynolds
from .atmosphere import density, pressure, viscosity
from .dynamics import (
    CONTROL_NAMES,
    STATE_NAMES,
    FlightRates,
    ModelConstants,
    Powers,
    SunSample,
    dni,
    flight_rates,
    powers,
    pressure_ratio,
    total_energy,
)
from .propulsion import power_required, propeller_efficiency, propulsion_power
from .solar import obliquity, panel_efficiency, solar_power, sun_vector, wing_normal

__all__ = [
    "CONTROL_NAMES", "STATE_NAMES", "FlightRates", "ModelConstants", "Powers", "SunSample",
    "density", "dni", "drag_coefficient", "flight_rates", "lift_coefficient", "lift_drag",
    "obliquity", "panel_efficiency", "power_required", "powers", "pressure", "pressure_ratio",
    "propeller_efficiency", "propulsion_power", "reynolds", "solar_power", "sun_vector",
    "total_energy", "viscosity", "wing_normal",
]

"""The aircraft and energy model of Martin et al. 2018 (Sec. II.A, eqs. 1-26), with the
variants of Hosseini & Mesbahi 2013 (drag polar, constant propeller and cell efficiencies,
constant irradiance, Li-S equivalent-circuit battery, coverage sensor) chosen by the aircraft
file (:mod:`sitl_aircraft.params`).

Pure functions on floats, numpy arrays or CasADi symbols; SI units; frame north-east-up
(see :mod:`sitl_aircraft.model.solar`).
"""

from . import battery, sensor
from .aero import drag_coefficient, lift_coefficient, lift_drag, polar_drag_coefficient, reynolds
from .atmosphere import density, pressure, viscosity
from .dynamics import (
    CONTROL_NAMES,
    STATE_NAMES,
    FlightRates,
    ModelConstants,
    Powers,
    SunSample,
    controls_from_load_factors,
    dni,
    flight_rates,
    load_factors,
    powers,
    pressure_ratio,
    total_energy,
)
from .propulsion import power_required, propeller_efficiency, propulsion_power
from .solar import obliquity, panel_efficiency, solar_power, sun_vector, wing_normal

__all__ = [
    "CONTROL_NAMES",
    "STATE_NAMES",
    "FlightRates",
    "ModelConstants",
    "Powers",
    "SunSample",
    "battery",
    "controls_from_load_factors",
    "density",
    "dni",
    "load_factors",
    "polar_drag_coefficient",
    "sensor",
    "drag_coefficient",
    "flight_rates",
    "lift_coefficient",
    "lift_drag",
    "obliquity",
    "panel_efficiency",
    "power_required",
    "powers",
    "pressure",
    "pressure_ratio",
    "propeller_efficiency",
    "propulsion_power",
    "reynolds",
    "solar_power",
    "sun_vector",
    "total_energy",
    "viscosity",
    "wing_normal",
]

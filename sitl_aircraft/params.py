"""Aircraft, site and solar parameters as frozen dataclasses, loaded from TOML.

All values are SI (kg, m, s, N, W, J, rad) unless the field name carries a unit suffix
(``_deg``, ``_Wh_per_kg``).  The TOML files use the same names.  Two presets ship with the
package (``sitl_aircraft/presets``):

* ``martin2018`` -- the values of the published runs of Martin et al. 2018 (JGCD 41(12)), which
  reproduce the paper's Table 10 trim and Table 12 energies.  Default.
* ``table1`` -- the values printed in the paper's Table 1 (213 kg, 1.58 m propeller, 59.5 kWh,
  80 000 ft ceiling).  With them the Table 10 trim is not reproducible; kept for comparison.
* ``hosseini2013`` -- the small solar UAV of Hosseini & Mesbahi 2013 (surveillance, Li-S
  battery) in the reading that fits the paper's figures (b = 7.11 m, S = 1.566 m^2) with the
  values the paper leaves out (docs/survey.md).
* ``hosseini2013-printed`` -- the same aircraft exactly as printed (b = 0.711 m,
  S = 0.1566 m^2); it cannot fly (``gcs-planner survey`` says which balance fails).
* ``martin2018-surveillance`` -- martin2018 with an example sensor (not from either paper) for
  a surveillance rehearsal of the high-altitude aircraft (docs/survey.md).

Model variants, each selected by a ``model`` key of its table (defaults: Martin et al.):
``aero.model`` (``fits`` of eqs. 10-11 | ``drag_polar`` C_D = C_D0 + K C_L^2),
``propulsion.model`` (``actuator_disk`` eq. 19 | ``constant_efficiency`` T V / eta_prop),
``panel.model`` (``fit`` eq. 15 | ``constant``), ``solar.model`` (``dni_fit`` | ``constant``
irradiance P_sd), ``battery.model`` (``ideal`` | ``equivalent_circuit`` of a Li-S pack),
``atmosphere.model`` (``isothermal_stratosphere`` eq. 17 | ``standard_troposphere``) and
``sensor.model`` (``none`` | ``linear`` coverage range).

Loading validates every key: an unknown key, a wrong type or a value outside its documented
range raises :class:`ConfigError` naming the key (``aircraft.mass``) and the allowed range.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any, Mapping, TypeVar, get_type_hints

__all__ = [
    "ConfigError",
    "Aero",
    "Propulsion",
    "Battery",
    "Panel",
    "Atmosphere",
    "Limits",
    "Site",
    "SolarInput",
    "Sensor",
    "Gains",
    "AircraftParams",
    "PRESETS",
    "load_params",
    "params_from_dict",
    "params_to_dict",
    "build_config",
    "read_toml",
    "read_toml_file",
    "parse_override",
    "apply_overrides",
]

PRESETS = ("martin2018", "table1", "hosseini2013", "hosseini2013-printed", "martin2018-surveillance", "arduplane-sitl")


class ConfigError(ValueError):
    """A configuration file or mapping is invalid; the message names the offending key."""


def _f(lo: float, hi: float, doc: str, unit: str = "") -> Any:
    """A required float field with an inclusive allowed range [lo, hi]."""
    return field(metadata={"range": (lo, hi), "doc": doc, "unit": unit})


def _fd(default: float, lo: float, hi: float, doc: str, unit: str = "") -> Any:
    """An optional float field (``default``) with an inclusive allowed range [lo, hi]."""
    return field(default=default, metadata={"range": (lo, hi), "doc": doc, "unit": unit})


def _choice(default: str, choices: tuple[str, ...], doc: str) -> Any:
    """An optional string field restricted to ``choices`` (the first the default)."""
    return field(default=default, metadata={"choices": choices, "doc": doc})


@dataclass(frozen=True)
class Aero:
    """Aerodynamic model, paper eqs. (1)-(3), (10), (11); Tables 4 and 5.

    The lift and drag fits take the angle of attack in DEGREES and the Reynolds number
    Re = rho V c / mu with chord c = sqrt(S AR)/AR (the published runs).
    """

    wing_area: float = _f(0.01, 1e3, "wing (and solar panel) area S", "m^2")
    aspect_ratio: float = _f(1.0, 100.0, "aspect ratio AR", "-")
    sutherland_mu_ref: float = _f(1e-7, 1e-4, "Sutherland constant C1 of mu = C1 T^1.5/(T+S)", "Pa s K^-0.5")
    sutherland_s: float = _f(1.0, 1000.0, "Sutherland temperature S", "K")
    cl: tuple[float, ...] = field(metadata={"len": 6, "doc": "a1..a6 of eq. (10), Table 4"})
    cd: tuple[float, ...] = field(metadata={"len": 9, "doc": "b1..b9 of eq. (11), Table 5"})
    model: str = _choice(
        "fits",
        ("fits", "drag_polar"),
        (
            "fits: C_L, C_D of eqs. (10)-(11) (Martin et al.); drag_polar: C_L = cl_alpha alpha, "
            "C_D = cd0 + K C_L^2, K = 1/(pi oswald AR) (Hosseini & Mesbahi eq. 12)"
        ),
    )
    cd0: float = _fd(0.02, 0.0, 1.0, "parasitic drag coefficient C_D0 of the drag polar", "-")
    oswald: float = _fd(1.0, 0.1, 1.0, "Oswald efficiency e of the drag polar", "-")
    cl_alpha: float = _fd(
        2.0 * math.pi, 0.1, 10.0, "lift-curve slope of the drag polar (alpha from zero lift)", "1/rad"
    )

    @property
    def induced_drag_factor(self) -> float:
        """K = 1 / (pi e AR) of the drag polar (Hosseini & Mesbahi eq. 12), dimensionless."""
        return 1.0 / (math.pi * self.oswald * self.aspect_ratio)

    @property
    def chord(self) -> float:
        """Mean chord used in the Reynolds number, m: sqrt(S*AR)/AR."""
        return math.sqrt(self.wing_area * self.aspect_ratio) / self.aspect_ratio


@dataclass(frozen=True)
class Propulsion:
    """Propeller and motor, paper eqs. (18)-(22)."""

    prop_radius: float = _f(0.05, 20.0, "propeller disk radius R_prop", "m")
    motor_efficiency: float = _f(0.01, 1.0, "motor efficiency eta_motor", "-")
    payload_power: float = _f(0.0, 1e5, "payload power P_payload", "W")
    model: str = _choice(
        "actuator_disk",
        ("actuator_disk", "constant_efficiency"),
        (
            "actuator_disk: eta_prop of eq. (19) (Martin et al.); constant_efficiency: eta_prop = "
            "prop_efficiency (Hosseini & Mesbahi eq. 2)"
        ),
    )
    prop_efficiency: float = _fd(0.7, 0.01, 1.0, "propeller efficiency eta_prop of the constant-efficiency model", "-")

    @property
    def disk_area(self) -> float:
        """Propeller disk area A_disk = pi R^2, m^2 (eq. 18)."""
        return math.pi * self.prop_radius**2


@dataclass(frozen=True)
class Battery:
    """Battery, paper eqs. (23)-(24); Table 1 (and the published-run values)."""

    mass: float = _f(0.0, 1e4, "battery mass", "kg")
    specific_energy_Wh_per_kg: float = _f(1.0, 5000.0, "battery specific energy", "Wh/kg")
    initial_soc: float = _f(0.0, 1.0, "state of charge at dawn", "-")
    charge_limit: float = _f(0.0, 1e6, "maximum charge power P_battery_max", "W")
    discharge_limit: float = _f(0.0, 1e6, "maximum discharge power -P_battery_min", "W")
    model: str = _choice(
        "ideal",
        ("ideal", "equivalent_circuit"),
        (
            "ideal: dE/dt = P_battery (Martin et al. eq. 24); equivalent_circuit: open-circuit voltage "
            "and internal resistance (Hosseini & Mesbahi eqs. 6-9, losses R I^2)"
        ),
    )
    open_circuit_voltage: float = _fd(12.6, 0.1, 2000.0, "open-circuit voltage V_oc of the circuit model", "V")
    internal_resistance: float = _fd(0.0125, 0.0, 100.0, "internal resistance R of the circuit model", "ohm")
    capacity_Ah: float = _fd(26.4, 0.001, 1e6, "charge capacity Q of the circuit model", "Ah")
    soc_min: float = _fd(0.0, 0.0, 1.0, "lowest state of charge the battery management allows (eq. 7)", "-")
    soc_max: float = _fd(1.0, 0.0, 1.0, "highest state of charge the battery management allows (eq. 7)", "-")

    def __post_init__(self) -> None:
        if self.soc_min >= self.soc_max:
            raise ConfigError(f"battery.soc_min ({self.soc_min}) must be below battery.soc_max ({self.soc_max})")
        if not (self.soc_min <= self.initial_soc <= self.soc_max):
            raise ConfigError(
                f"battery.initial_soc ({self.initial_soc}) must lie in [soc_min, soc_max] = "
                f"[{self.soc_min}, {self.soc_max}]"
            )
        if self.model == "equivalent_circuit":
            pack = self.capacity_Ah * self.open_circuit_voltage
            stated = self.mass * self.specific_energy_Wh_per_kg
            if abs(stated - pack) > 0.01 * pack:
                raise ConfigError(
                    f"battery: mass x specific_energy_Wh_per_kg = {stated:.1f} Wh but capacity_Ah x "
                    f"open_circuit_voltage = {pack:.1f} Wh; give specific_energy_Wh_per_kg = "
                    f"{pack / self.mass:.3f}"
                )
            p_max = (
                self.open_circuit_voltage**2 / (4.0 * self.internal_resistance)
                if self.internal_resistance > 0
                else math.inf
            )
            if self.discharge_limit >= p_max:
                raise ConfigError(
                    f"battery.discharge_limit ({self.discharge_limit} W) must be below the circuit's "
                    f"maximum power V_oc^2 / (4 R) = {p_max:.1f} W (eq. 9)"
                )

    @property
    def capacity(self) -> float:
        """Battery capacity E_batt_max, J (the circuit model: Q V_oc, the energy at open-circuit voltage)."""
        if self.model == "equivalent_circuit":
            return self.capacity_Ah * 3600.0 * self.open_circuit_voltage
        return self.mass * self.specific_energy_Wh_per_kg * 3600.0

    @property
    def energy_min(self) -> float:
        """Lowest stored energy the battery management allows, J (soc_min x capacity)."""
        return self.soc_min * self.capacity

    @property
    def energy_max(self) -> float:
        """Highest stored energy the battery management allows, J (soc_max x capacity)."""
        return self.soc_max * self.capacity

    @property
    def initial_energy(self) -> float:
        """Battery energy at dawn, J."""
        return self.initial_soc * self.capacity


@dataclass(frozen=True)
class Panel:
    """Solar panel efficiency fit, paper eq. (15), Table 7:
    eta = c1 log10(G + c2) - c3 G + c4, G in W/m^2."""

    c1: float = _f(-10.0, 10.0, "c1 of eq. (15)")
    c2: float = _f(1e-9, 10.0, "c2 of eq. (15) (keeps log10 finite at G = 0)", "W/m^2")
    c3: float = _f(-1.0, 1.0, "c3 of eq. (15)", "m^2/W")
    c4: float = _f(-10.0, 10.0, "c4 of eq. (15)")
    efficiency_scale: float = field(
        default=1.0,
        metadata={
            "range": (0.0, 2.0),
            "unit": "-",
            "doc": ("factor on eta of eq. (15) for what-ifs (soiled or degraded panels); 1 for the published runs"),
        },
    )
    model: str = _choice(
        "fit",
        ("fit", "constant"),
        ("fit: eta(G) of eq. (15) (Martin et al.); constant: eta = efficiency (Hosseini & Mesbahi eq. 3)"),
    )
    efficiency: float = _fd(0.22, 0.0, 1.0, "cell efficiency eta_sol of the constant model", "-")
    pitch_reference: str = _choice(
        "body",
        ("body", "flight_path"),
        (
            "body: the panels pitch with alpha + gamma (Martin et al., below eq. 13); flight_path: with "
            "gamma alone (Hosseini & Mesbahi eq. 5)"
        ),
    )


@dataclass(frozen=True)
class Atmosphere:
    """Isothermal stratosphere of the 1976 Standard Atmosphere, paper eq. (17), Table 8."""

    g: float = _f(9.0, 10.5, "gravitational acceleration", "m/s^2")
    r_air: float = _f(200.0, 400.0, "specific gas constant of air R_air", "J/(kg K)")
    rho_11: float = _f(0.1, 1.0, "air density at 11 km", "kg/m^3")
    t_11: float = _f(150.0, 300.0, "air temperature at 11 km (and above, isothermal)", "K")
    p_11: float = _f(1e4, 5e4, "air pressure at 11 km (for the air-mass pressure option)", "Pa")
    model: str = _choice(
        "isothermal_stratosphere",
        ("isothermal_stratosphere", "standard_troposphere"),
        (
            "isothermal_stratosphere: eq. (17), 11-20 km (Martin et al.); standard_troposphere: the 1976 "
            "Standard Atmosphere's 0-11 km layer (constant lapse rate), for low-altitude aircraft"
        ),
    )
    t_0: float = _fd(288.15, 150.0, 350.0, "sea-level temperature of the troposphere model", "K")
    p_0: float = _fd(101325.0, 5e4, 1.2e5, "sea-level pressure of the troposphere model", "Pa")
    lapse_rate: float = _fd(0.0065, 0.0, 0.02, "temperature lapse rate of the troposphere model", "K/m")


@dataclass(frozen=True)
class Limits:
    """Flight envelope and mission limits, paper eq. (27) and Table 1."""

    h_min: float = _f(0.0, 40000.0, "minimum altitude", "m")
    h_max: float = _f(0.0, 40000.0, "maximum altitude", "m")
    alpha_min_deg: float = _f(-10.0, 20.0, "minimum angle of attack (range of the fits)", "deg")
    alpha_max_deg: float = _f(-10.0, 20.0, "maximum angle of attack (range of the fits)", "deg")
    bank_max_deg: float = _f(0.0, 60.0, "bank angle limit |phi|", "deg")
    gamma_max_deg: float = _f(0.0, 30.0, "flight-path angle limit |gamma|", "deg")
    thrust_min: float = _f(0.0, 1e4, "minimum thrust", "N")
    thrust_max: float = _f(0.0, 1e5, "maximum thrust", "N")
    station_radius: float = _f(10.0, 1e6, "station-keeping radius R_max (soft in the NMPC)", "m")
    station_radius_hard: float = _f(10.0, 1e6, "hard station radius", "m")
    # the autopilot's airspeed range (ArduPlane's AIRSPEED_MIN / AIRSPEED_MAX); 0: none, the
    # envelope alone bounds the speed
    airspeed_min: float = _fd(0.0, 0.0, 300.0, "slowest airspeed the autopilot flies; 0: none", "m/s")
    airspeed_max: float = _fd(0.0, 0.0, 300.0, "fastest airspeed the autopilot flies; 0: none", "m/s")

    @property
    def alpha_min(self) -> float:
        """Minimum angle of attack, rad."""
        return math.radians(self.alpha_min_deg)

    @property
    def alpha_max(self) -> float:
        """Maximum angle of attack, rad."""
        return math.radians(self.alpha_max_deg)

    @property
    def bank_max(self) -> float:
        """Bank angle limit, rad."""
        return math.radians(self.bank_max_deg)

    @property
    def gamma_max(self) -> float:
        """Flight-path angle limit, rad."""
        return math.radians(self.gamma_max_deg)


@dataclass(frozen=True)
class Site:
    """Station centre: the origin of the local north-east-up frame."""

    latitude_deg: float = _f(-90.0, 90.0, "station latitude", "deg")
    longitude_deg: float = _f(-180.0, 180.0, "station longitude (east positive)", "deg")
    utc_offset_h: float = _f(-14.0, 14.0, "local standard time minus UTC", "h")


@dataclass(frozen=True)
class SolarInput:
    """Direct-normal irradiance at altitude (docs/reference.md, "Solar input": the fit of the paper's SMARTS runs):

    DNI = E0 * k * exp(-tau * m^beta), m = Kasten-Young (1989) air mass of the geometric zenith,
    E0 = extraterrestrial irradiance (Spencer) with the given solar constant.
    With ``pressure_scaled_airmass`` the air mass is multiplied by p(h)/p(reference_altitude)
    at the aircraft's actual altitude (eq. 17 atmosphere); otherwise it is the value at
    ``reference_altitude`` (21.62 km, as in the published runs).
    """

    solar_constant: float = _f(1000.0, 2000.0, "solar constant", "W/m^2")
    k: float = _f(0.0, 1.5, "DNI fit prefactor", "-")
    tau: float = _f(0.0, 5.0, "DNI fit optical depth", "-")
    beta: float = _f(0.0, 2.0, "DNI fit air-mass exponent", "-")
    reference_altitude: float = _f(0.0, 40000.0, "altitude of the DNI fit", "m")
    pressure_scaled_airmass: bool = field(default=False, metadata={"doc": "scale air mass with p(h)"})
    irradiance_scale: float = field(
        default=1.0,
        metadata={
            "range": (0.0, 2.0),
            "unit": "-",
            "doc": ("factor on the DNI for what-ifs (haze, a darker forecast); 1 for the published runs"),
        },
    )
    model: str = _choice(
        "dni_fit",
        ("dni_fit", "constant"),
        (
            "dni_fit: the DNI fit above (Martin et al.); constant: constant_irradiance whenever the sun is "
            "up (Hosseini & Mesbahi's P_sd)"
        ),
    )
    constant_irradiance: float = _fd(380.0, 0.0, 2000.0, "irradiance P_sd of the constant model", "W/m^2")


@dataclass(frozen=True)
class Sensor:
    """Surveillance sensor, Hosseini & Mesbahi eq. (1), Table 4: coverage range c(z) grows as
    z tan(theta) up to h_max, falls linearly to zero at h_0 and is zero above."""

    model: str = _choice("none", ("none", "linear"), "none: no sensor; linear: the coverage range of eq. (1)")
    fov_deg: float = _fd(30.0, 0.1, 89.0, "field-of-view angle theta", "deg")
    h_max: float = _fd(500.0, 1.0, 1e5, "altitude of the largest coverage range h_max", "m")
    h_0: float = _fd(750.0, 1.0, 1e5, "altitude above which the coverage is zero h_0", "m")

    def __post_init__(self) -> None:
        if self.h_0 <= self.h_max:
            raise ConfigError(f"sensor.h_0 ({self.h_0}) must be above sensor.h_max ({self.h_max})")

    @property
    def fov(self) -> float:
        """Field-of-view angle theta, rad."""
        return math.radians(self.fov_deg)

    @property
    def c_max(self) -> float:
        """Largest coverage range h_max tan(theta), m."""
        return self.h_max * math.tan(self.fov)


@dataclass(frozen=True)
class Gains:
    """Feedback gains of the autopilot's guidance laws (:mod:`sitl_aircraft.guidance`), SI:
    k_r 1/m, k_psi rad/rad, k_gamma rad/rad, k_V 1/s, k_h rad/m, k_y 1/m, k_x 1/s.  The
    ``[gains]`` table of an aircraft file; the defaults suit the high-altitude aircraft
    (martin2018).  A light, slow aircraft needs a slower path-angle loop: with k_gamma = 0.5 the
    loop of the 4 kg hosseini2013 at 10 m/s is faster than the 1 s physics step and diverges
    (its preset sets k_gamma = 0.05, k_h = 2e-3, the survey audit's gains)."""

    k_r: float = _fd(1.0 / 1000.0, 0.0, 1.0, "orbit radius gain (vector-field circle)", "1/m")
    k_psi: float = _fd(0.5, 0.0, 10.0, "bank per heading error", "rad/rad")
    k_gamma: float = _fd(0.5, 0.0, 10.0, "angle of attack per path-angle error", "rad/rad")
    k_v: float = _fd(0.1, 0.0, 10.0, "thrust per mass per speed error", "1/s")
    k_h: float = _fd(2e-4, 0.0, 1.0, "path-angle command per altitude error", "rad/m")
    gamma_cmd_max: float = _fd(0.087, 0.0, 1.0, "largest path-angle correction", "rad")
    k_y: float = _fd(1.0 / 200.0, 0.0, 1.0, "heading correction per cross-track error (atan)", "1/m")
    k_x: float = _fd(1.0 / 100.0, 0.0, 1.0, "speed correction per along-track error", "1/s")
    v_cmd_max: float = _fd(5.0, 0.0, 100.0, "largest speed correction", "m/s")


@dataclass(frozen=True)
class AircraftParams:
    """Everything the aircraft and energy model needs (paper Sec. II.A)."""

    name: str = field(metadata={"doc": "preset or file name"})
    mass: float = _f(1.0, 1e5, "total mass m", "kg")
    aero: Aero = field(metadata={"doc": "aerodynamics"})
    propulsion: Propulsion = field(metadata={"doc": "propulsion"})
    battery: Battery = field(metadata={"doc": "battery"})
    panel: Panel = field(metadata={"doc": "solar panel"})
    atmosphere: Atmosphere = field(metadata={"doc": "atmosphere"})
    limits: Limits = field(metadata={"doc": "limits"})
    site: Site = field(metadata={"doc": "site"})
    solar: SolarInput = field(metadata={"doc": "solar input"})
    sensor: Sensor = field(default_factory=Sensor, metadata={"doc": "surveillance sensor (none by default)"})
    gains: Gains = field(default_factory=Gains, metadata={"doc": "autopilot feedback gains (guidance laws)"})

    def __post_init__(self) -> None:
        lim = self.limits
        if lim.h_min >= lim.h_max:
            raise ConfigError(f"limits.h_min ({lim.h_min}) must be below limits.h_max ({lim.h_max})")
        if lim.alpha_min_deg >= lim.alpha_max_deg:
            raise ConfigError("limits.alpha_min_deg must be below limits.alpha_max_deg")
        if lim.thrust_min > lim.thrust_max:
            raise ConfigError("limits.thrust_min must not exceed limits.thrust_max")
        if lim.station_radius_hard < lim.station_radius:
            raise ConfigError("limits.station_radius_hard must be at least limits.station_radius")
        if lim.airspeed_min and lim.airspeed_max and lim.airspeed_min >= lim.airspeed_max:
            raise ConfigError(
                f"limits.airspeed_min ({lim.airspeed_min}) must be below limits.airspeed_max ({lim.airspeed_max})"
            )

    def replace(self, **changes: Any) -> "AircraftParams":
        """A copy with top-level fields replaced (validated again)."""
        return dataclasses.replace(self, **changes)


T = TypeVar("T")


def build_config(cls: type[T], data: Mapping[str, Any], path: str = "") -> T:
    """Validate a nested mapping (a TOML table) into the frozen dataclass ``cls``.

    Every field's type is checked (float, int, bool, str with optional ``choices``, tuples of
    numbers with a ``len``, nested dataclasses); numbers against the inclusive ``range`` in the
    field metadata.  Unknown keys, wrong types and out-of-range values raise
    :class:`ConfigError` naming the dotted key (``nmpc.ipopt.tol``); missing keys take the
    field's default or are an error.  Used for the aircraft, the vehicle and the NMPC configs.
    """
    if not isinstance(data, Mapping):
        raise ConfigError(f"{path or 'config'}: expected a table, got {type(data).__name__}")
    hints = get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls)}  # type: ignore[arg-type]
    unknown = sorted(set(data) - set(fields))
    if unknown:
        where = f"{path}." if path else ""
        raise ConfigError(f"unknown key {where}{unknown[0]!s}; allowed keys: {', '.join(sorted(fields))}")
    kwargs: dict[str, Any] = {}
    for name, f in fields.items():
        key = f"{path}.{name}" if path else name
        if name not in data:
            if f.default is not dataclasses.MISSING or f.default_factory is not dataclasses.MISSING:
                continue
            raise ConfigError(f"missing key {key} ({f.metadata.get('doc', '')})")
        value = data[name]
        hint = hints[name]
        if dataclasses.is_dataclass(hint):
            kwargs[name] = build_config(hint, value, key)  # type: ignore[arg-type]
        elif hint is float:
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise ConfigError(f"{key}: expected a number, got {value!r}")
            value = float(value)
            lo, hi = f.metadata["range"]
            if not (lo <= value <= hi):  # also rejects NaN
                unit = f.metadata.get("unit", "")
                raise ConfigError(f"{key} = {value} is out of range [{lo}, {hi}] {unit}".rstrip())
            kwargs[name] = value
        elif hint is int:
            if isinstance(value, bool) or not isinstance(value, int):
                raise ConfigError(f"{key}: expected an integer, got {value!r}")
            lo, hi = f.metadata["range"]
            if not (lo <= value <= hi):
                raise ConfigError(f"{key} = {value} is out of range [{lo}, {hi}]")
            kwargs[name] = value
        elif hint is bool:
            if not isinstance(value, bool):
                raise ConfigError(f"{key}: expected true or false, got {value!r}")
            kwargs[name] = value
        elif hint is str:
            choices = f.metadata.get("choices")
            if not isinstance(value, str) or (choices is not None and value not in choices):
                allowed = f"one of {', '.join(choices)}" if choices is not None else "a string"
                raise ConfigError(f"{key} = {value!r} is not {allowed}")
            kwargs[name] = value
        else:  # tuple[float, ...]
            n = f.metadata["len"]
            if not isinstance(value, (list, tuple)) or len(value) != n:
                raise ConfigError(f"{key}: expected a list of {n} numbers")
            out = []
            for i, v in enumerate(value):
                if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                    raise ConfigError(f"{key}[{i}]: expected a finite number, got {v!r}")
                out.append(float(v))
            kwargs[name] = tuple(out)
    return cls(**kwargs)


def params_from_dict(data: Mapping[str, Any], name: str = "custom") -> AircraftParams:
    """Validate a nested mapping (the TOML layout) into :class:`AircraftParams`."""
    data = dict(data)
    data.setdefault("name", name)
    return build_config(AircraftParams, data, "")


def params_to_dict(params: Any) -> dict[str, Any]:
    """The nested mapping of a parameter dataclass (inverse of :func:`params_from_dict`)."""
    return dataclasses.asdict(params)


def _deep_merge(base: dict[str, Any], over: Mapping[str, Any]) -> dict[str, Any]:
    out = dict(base)
    for k, v in over.items():
        if isinstance(v, Mapping) and isinstance(out.get(k), Mapping):
            out[k] = _deep_merge(dict(out[k]), v)
        else:
            out[k] = v
    return out


#: Deepest nesting of tables and arrays a configuration file may have (the deepest of ours is 4).
MAX_TOML_DEPTH = 32


def _too_deep(value: Any, limit: int) -> bool:
    """Whether ``value`` nests tables/arrays more than ``limit`` levels (iterative: no recursion)."""
    todo = [(value, 0)]
    while todo:
        v, d = todo.pop()
        if d > limit:
            return True
        if isinstance(v, dict):
            todo.extend((x, d + 1) for x in v.values())
        elif isinstance(v, list):
            todo.extend((x, d + 1) for x in v)
    return False


def read_toml(text: str, where: str) -> dict[str, Any]:
    """The table of TOML ``text`` (from ``where``, named in errors); malformed TOML or tables and
    arrays nested more than :data:`MAX_TOML_DEPTH` levels raise :class:`ConfigError`."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{where}: not valid TOML: {exc}") from exc
    except RecursionError:  # tomllib parses nested arrays and inline tables recursively
        raise ConfigError(f"{where}: tables or arrays nested too deeply (at most {MAX_TOML_DEPTH} levels)") from None
    if _too_deep(data, MAX_TOML_DEPTH):
        raise ConfigError(f"{where}: tables or arrays nested too deeply (at most {MAX_TOML_DEPTH} levels)")
    return data


def read_toml_file(path: Path, what: str) -> dict[str, Any]:
    """The table of the TOML file ``path`` (a ``what`` file: "an aircraft TOML file"); an
    unreadable, binary or malformed file raises :class:`ConfigError` naming the file."""
    try:
        text = Path(path).read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"{path}: cannot read {what}: {exc}") from None
    return read_toml(text, str(path))


def _from_toml(text: str, where: str, default_name: str) -> AircraftParams:
    return _from_table(read_toml(text, where), where, default_name)


def _from_table(data: dict[str, Any], where: str, default_name: str) -> AircraftParams:
    base = data.pop("base", None)
    own_name = data.pop("name", default_name)
    if base is not None:
        if base not in PRESETS or base == default_name:
            raise ConfigError(f"{where}: base = {base!r} is not a preset ({', '.join(PRESETS)})")
        data = _deep_merge(params_to_dict(load_params(base)), data)
    data["name"] = own_name
    try:
        return params_from_dict(data)
    except ConfigError as exc:
        raise ConfigError(f"{where}: {exc}") from None


def load_params(source: str | Path = "martin2018") -> AircraftParams:
    """Load aircraft parameters from a preset name or a TOML file.

    A file may start from a preset with a top-level ``base = "martin2018"`` key and override
    only some values; without ``base`` it must give every key.
    """
    if isinstance(source, str) and source in PRESETS:
        text = resources.files("sitl_aircraft.presets").joinpath(f"{source}.toml").read_text()
        return _from_toml(text, f"preset {source}", source)
    path = Path(source)
    if not path.is_file():
        raise ConfigError(f"no preset or file named {str(source)!r}; presets: {', '.join(PRESETS)}")
    return _from_table(read_toml_file(path, "an aircraft TOML file"), str(path), path.stem)


def parse_override(text: str) -> tuple[str, Any]:
    """``KEY=VALUE`` of a command line (``battery.specific_energy_Wh_per_kg=250``) as
    (dotted key, value); the value is read as a TOML value (number, boolean, string, list),
    a bare word as a string."""
    key, sep, raw = text.partition("=")
    key, raw = key.strip(), raw.strip()
    if not sep or not key or not raw:
        raise ConfigError(f"--set {text!r}: expected KEY=VALUE, e.g. battery.specific_energy_Wh_per_kg=250")
    try:
        value = tomllib.loads(f"v = {raw}")["v"]
    except tomllib.TOMLDecodeError:
        value = raw
    except RecursionError:
        raise ConfigError(f"--set {key}: the value nests arrays or tables too deeply") from None
    if _too_deep(value, MAX_TOML_DEPTH):
        raise ConfigError(f"--set {key}: the value nests arrays or tables too deeply (at most {MAX_TOML_DEPTH} levels)")
    return key, value


def apply_overrides(params: AircraftParams, overrides: Mapping[str, Any]) -> AircraftParams:
    """``params`` with values replaced by their dotted names (``battery.mass``, ``mass``,
    ``site.latitude_deg``), validated like an aircraft TOML file: an unknown key or a value
    out of range raises :class:`ConfigError` naming it."""
    if not overrides:
        return params
    data = params_to_dict(params)
    for key, value in overrides.items():
        *tables, leaf = key.split(".")
        node = data
        for i, t in enumerate(tables):
            sub = node.get(t)
            if not isinstance(sub, dict):
                where = ".".join(tables[: i + 1])
                raise ConfigError(
                    f"unknown aircraft value {key!r}: {where!r} is not a table; tables: "
                    f"{', '.join(k for k, v in data.items() if isinstance(v, dict))}"
                )
            node = sub
        if leaf not in node or isinstance(node[leaf], dict):
            raise ConfigError(
                f"unknown aircraft value {key!r}; keys{' of ' + '.'.join(tables) if tables else ''}: "
                f"{', '.join(k for k, v in node.items() if not isinstance(v, dict))}"
            )
        node[leaf] = value
    try:
        return params_from_dict(data, params.name)
    except ConfigError as exc:
        raise ConfigError(f"--set: {exc}") from None

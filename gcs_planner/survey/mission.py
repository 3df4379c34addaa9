"""The survey mission: the seed's boundary conditions (Hosseini & Mesbahi 2013, Table 1), its
envelope (eq. 16, values the paper does not give assumed as in docs/survey.md), the time grid,
and the check that refuses an aircraft whose balances cannot close before any NLP is built.

SI units inside (m, s, W, J, rad); local clock hours only at the edges.
"""

from __future__ import annotations

import datetime as dt
import math
from dataclasses import dataclass

import numpy as np

from gcs_planner.errors import InputError
from sitl_aircraft.model import battery as batt
from sitl_aircraft.model import dynamics
from sitl_aircraft.model.aero import lift_drag
from sitl_aircraft.model.atmosphere import density
from sitl_aircraft.model.propulsion import power_required
from sitl_aircraft.model.solar import solar_power
from sitl_aircraft.params import AircraftParams
from sitl_aircraft.sun import SunTable

__all__ = ["DEFAULT_DATE", "InfeasibleAircraft", "Mission", "SurveyError", "check_balances", "mission_times"]

#: The seed's date (Fig. 2: April 1st, 2012, San Diego).
DEFAULT_DATE = "2012-04-01"


class SurveyError(InputError, ValueError):
    """A survey that cannot be set up or solved; the message is one line a user can act on."""


class InfeasibleAircraft(SurveyError):
    """The aircraft cannot fly the mission: ``balance`` is "lift", "power" or "energy"."""

    def __init__(self, balance: str, message: str) -> None:
        super().__init__(message)
        self.balance = balance


@dataclass(frozen=True)
class Mission:
    """The seed's mission and envelope, SI.

    Table 1: start at the origin, z = 0, psi = gamma = 0, V = V_min, SOC = the aircraft's
    ``battery.initial_soc`` (0.9); end at the origin at z = 0 (``return_to_origin``).  From 01:00
    to 24:00 local time (the paper's 24 hourly nodes).  Eq. (16): V_min <= V <= V_max,
    |n_v| <= n_v_max, |n_h| <= n_h_max, |psi_dot| <= psi_dot_max; thrust, SOC and battery power
    limits come from the aircraft.  V_min, V_max, the load-factor and heading-rate limits are
    not printed in the paper (assumed, docs/survey.md)."""

    date: str = DEFAULT_DATE
    start_local_h: float = 1.0
    end_local_h: float = 24.0
    v_min: float = 10.0
    v_max: float = 25.0
    n_v_max: float = 2.0
    n_h_max: float = 0.5
    psi_dot_max: float = 1.0 / 60.0
    return_to_origin: bool = True

    @property
    def duration(self) -> float:
        """Mission length, s."""
        return (self.end_local_h - self.start_local_h) * 3600.0


def mission_times(p: AircraftParams, m: Mission) -> tuple[float, float]:
    """UNIX start and end of the mission: ``start_local_h`` and ``end_local_h`` on ``m.date`` in
    the site's local time (UTC + ``site.utc_offset_h``)."""
    try:
        day = dt.date.fromisoformat(m.date)
    except ValueError:
        raise SurveyError(f"--date {m.date!r} is not YYYY-MM-DD") from None
    if not (2000 <= day.year <= 2099):
        raise SurveyError(f"--date {m.date}: the sun is tabulated for 2000..2099 only")
    midnight = dt.datetime(day.year, day.month, day.day, tzinfo=dt.UTC).timestamp() - p.site.utc_offset_h * 3600.0
    return midnight + m.start_local_h * 3600.0, midnight + m.end_local_h * 3600.0


@dataclass(frozen=True)
class LevelFlight:
    """Least-power level flight at one altitude: power (W, at the battery terminals), speed
    (m/s), C_L; ``cl_at_vmin`` the C_L that V_min would need."""

    power: float
    v: float
    cl: float
    cl_at_vmin: float


def level_flight(p: AircraftParams, m: Mission, h: float) -> LevelFlight | None:
    """The least power to fly level (n = 1) at altitude h over V_min..V_max with C_L within the
    aircraft's alpha range (drag polar and fits alike, through the model's lift and drag);
    None if no speed of the envelope can lift the weight."""
    mu = dynamics.ModelConstants.of(p).mu
    rho = density(h, p.atmosphere)
    w = p.mass * p.atmosphere.g
    best: LevelFlight | None = None
    alphas = np.linspace(p.limits.alpha_min, p.limits.alpha_max, 801)
    cl_at_vmin = w / (0.5 * rho * m.v_min**2 * p.aero.wing_area)
    for v in np.linspace(m.v_min, m.v_max, 301):
        lift, drag = lift_drag(rho, float(v), alphas, mu, p.aero)
        ok = lift >= w
        if not ok.any():
            continue
        i = int(np.argmax(ok))  # the smallest alpha that lifts the weight (drag grows with alpha)
        # interpolate alpha between i-1 and i so that L = W
        if i > 0:
            f = (w - lift[i - 1]) / (lift[i] - lift[i - 1])
            d = drag[i - 1] + f * (drag[i] - drag[i - 1])
        else:
            d = drag[0]
        pw = float(power_required(d, float(v), rho, p.propulsion))
        if best is None or pw < best.power:
            best = LevelFlight(pw, float(v), w / (0.5 * rho * float(v) ** 2 * p.aero.wing_area), cl_at_vmin)
    return best


def check_balances(p: AircraftParams, m: Mission, sun: SunTable, t0: float, t1: float) -> LevelFlight:
    """Refuse an aircraft that cannot fly the mission, naming the balance that cannot close:

    * lift: no speed in [V_min, V_max] lifts the weight at the start altitude within the
      aircraft's alpha range;
    * power: level flight needs more than the most the sun (wing facing it) and the battery
      (discharge limit) can give together;
    * energy: the night from the start until the sun alone carries level flight needs more
      battery energy (with the circuit's losses) than lies between the initial SOC and
      ``soc_min``, or more power than the battery's discharge limit.

    Returns the least-power level flight at the start altitude.  Raises
    :class:`InfeasibleAircraft`."""
    h0 = p.limits.h_min
    lf = level_flight(p, m, h0)
    name = p.name
    if lf is None:
        raise InfeasibleAircraft(
            "lift",
            (
                f"lift balance cannot close: {name} cannot lift its {p.mass:g} kg at {h0:g} m at any speed from "
                f"{m.v_min:g} to {m.v_max:g} m/s (at V_min it needs C_L = {level_cl(p, m, h0):.2f})"
            ),
        )
    b = p.battery
    tt = np.arange(t0, t1 + 1.0, 60.0)
    s = sun.sample(tt)
    sunny = dynamics.SunSample(*s)
    dni = np.asarray(dynamics.dni(h0, sunny, p), dtype=float) * np.ones_like(tt)
    p_sun_max = float(np.max(solar_power(1.0, dni, p)))
    if lf.power > p_sun_max + b.discharge_limit:
        raise InfeasibleAircraft(
            "power",
            (
                f"power balance cannot close: level flight of {name} needs at least {lf.power:.0f} W (V = {lf.v:.1f} "
                f"m/s, C_L = {lf.cl:.2f}; at V_min = {m.v_min:g} m/s it would need C_L = {lf.cl_at_vmin:.2f}), the sun "
                f"gives at most {p_sun_max:.1f} W and the battery {b.discharge_limit:g} W"
            ),
        )
    # the first night: until the sun on a level wing carries level flight
    level_sun = np.asarray(solar_power(s.u, dni, p), dtype=float)
    carried = np.nonzero(level_sun >= lf.power)[0]
    t_sun = float(tt[carried[0]]) if carried.size else t1
    need = -float(batt.energy_rate(-lf.power, b)) * (t_sun - t0) if lf.power <= b.discharge_limit else math.inf
    have = (b.initial_soc - b.soc_min) * b.capacity
    if lf.power > b.discharge_limit or need > have:
        hours = (t_sun - t0) / 3600.0
        raise InfeasibleAircraft(
            "energy",
            (
                f"energy balance cannot close: {name} needs {lf.power:.1f} W for level flight, for {hours:.1f} h from "
                f"the start until the sun carries it; the battery gives at most {b.discharge_limit:g} W and holds "
                f"{have / 1e3:.0f} kJ above soc_min" + (f" (needed {need / 1e3:.0f} kJ)" if math.isfinite(need) else "")
            ),
        )
    return lf


def level_cl(p: AircraftParams, m: Mission, h: float) -> float:
    """C_L of level flight at V_min and altitude h."""
    return p.mass * p.atmosphere.g / (0.5 * density(h, p.atmosphere) * m.v_min**2 * p.aero.wing_area)

"""The published NMPC settings fitted to an aircraft they were not chosen for.

The defaults of :class:`~gcs_planner.nmpc.config.NmpcConfig` are the published runs', chosen for
their aircraft (:data:`PUBLISHED_AIRCRAFT`: a 172 MJ battery, the least-power orbit at 32.6 m/s
on an 8 s grid).  For an aircraft far from it some of them do not fit, and
:func:`fit_to_aircraft` replaces those, each only where the configuration holds its published
value (a value a planning file sets otherwise is kept):

* **Airspeed bounds** (``v_min``, ``v_max``, m/s): the aircraft's airspeed range
  (``limits.airspeed_min`` / ``airspeed_max``, ArduPlane's AIRSPEED_MIN / AIRSPEED_MAX) where it
  has one.  The published 15 m/s lower bound lies above a small aircraft's whole low-speed
  envelope (the start orbit at 10 m/s is then outside the problem).
* **Energy-valued weights** (the move costs and the radius weight, MJ per unit) and the
  objective scale: where the battery is more than :data:`ENERGY_DECADE` times smaller or larger
  than the published aircraft's, the weights are multiplied by the ratio of the capacities and
  the objective scale divided by it, so that the costs weigh against the stored energy as in
  the published runs and IPOPT sees numbers of the published problem's size (published costs
  on a 0.15 MJ battery swamp the energy terms by a factor of about a thousand).
* **Transcription**: the trapezoidal rule (the published default) where the planning grid's
  node step is longer than the aircraft's phugoid period at its least-power level orbit on the
  station, 2 pi V / (sqrt(2) g) (Lanchester's).  The trapezoid does not damp an oscillation its
  step cannot resolve: the discrete image alternates from node to node, and the NLP uses it to
  plan level flight at speeds and powers the aircraft cannot fly.  Radau collocation
  (L-stable) damps it instead.

The rules are the energy objective's (eq. 27, the published runs'): the surveillance
objectives weigh dimensionless stage terms and come with their own speed range
(:func:`gcs_planner.runs.rehearse.surveillance_nmpc`), and are returned as given.  For the
published aircraft no rule applies and the configuration is returned as given (the same
object), so its runs are unchanged.
"""

from __future__ import annotations

import functools
import logging
import math
from dataclasses import fields
from typing import Any

from gcs_planner.nmpc.config import NmpcConfig
from sitl_aircraft.mission import Station, TimingGrid
from sitl_aircraft.params import AircraftParams, load_params
from sitl_aircraft.trim import TrimError, TrimSolver

__all__ = [
    "PUBLISHED_AIRCRAFT",
    "ENERGY_DECADE",
    "STIFF_TRANSCRIPTION",
    "fit_to_aircraft",
    "phugoid_period",
    "fitted_changes",
]

log = logging.getLogger(__name__)

#: The aircraft the published settings were chosen for (its battery is the energy reference).
PUBLISHED_AIRCRAFT = "martin2018"
#: The energy-valued weights are scaled where the battery is this many times smaller or larger.
ENERGY_DECADE = 10.0
#: The transcription taken where the trapezoid cannot resolve the phugoid.
STIFF_TRANSCRIPTION = "radau"
#: The weights in MJ per unit (scaled with the battery) and the factor on the objective (scaled inversely).
ENERGY_WEIGHTS = ("move_cost_thrust", "move_cost_alpha", "move_cost_bank", "radius_weight")


@functools.cache
def _reference_capacity() -> float:
    """The published aircraft's battery capacity, J."""
    return float(load_params(PUBLISHED_AIRCRAFT).battery.capacity)


def phugoid_period(speed: float, g: float) -> float:
    """Lanchester's phugoid period at airspeed ``speed`` (m/s) under gravity ``g`` (m/s^2), s:
    2 pi V / (sqrt(2) g)."""
    return 2.0 * math.pi * speed / (math.sqrt(2.0) * g)


def fit_to_aircraft(
    config: NmpcConfig,
    params: AircraftParams,
    grid: TimingGrid | None = None,
    station: Station | None = None,
    trim_solver: TrimSolver | None = None,
) -> NmpcConfig:
    """``config`` with the published settings that do not fit ``params`` replaced (module
    docstring), on the planning ``grid`` (default 8 s nodes) for the ``station`` (default the
    aircraft's: its soft radius is the least-power orbit's).  ``trim_solver``: the aircraft's,
    if built already.  Returns ``config`` itself when nothing changes."""
    pub = NmpcConfig()
    if config.objective != "energy":
        return config
    grid = grid or TimingGrid()
    station = station or Station.of(params)
    lim = params.limits
    changes: dict[str, Any] = {}
    if lim.airspeed_min and config.v_min == pub.v_min:
        changes["v_min"] = float(lim.airspeed_min)
    if lim.airspeed_max and config.v_max == pub.v_max:
        changes["v_max"] = float(lim.airspeed_max)
    ratio = params.battery.capacity / _reference_capacity()
    if not (1.0 / ENERGY_DECADE <= ratio <= ENERGY_DECADE):
        for name in ENERGY_WEIGHTS:
            if getattr(config, name) == getattr(pub, name):
                changes[name] = getattr(pub, name) * ratio
        if config.objective_scale == pub.objective_scale:
            changes["objective_scale"] = pub.objective_scale / ratio
    if config.transcription == pub.transcription == "trapezoidal":
        try:
            speed = (trim_solver or TrimSolver(params)).min_power_orbit(radius=station.radius).V
        except TrimError:
            speed = None  # no steady orbit: the NMPC says so itself, the transcription is moot
        if speed is not None and grid.node_s > phugoid_period(speed, params.atmosphere.g):
            changes["transcription"] = STIFF_TRANSCRIPTION
    if not changes:
        return config
    fitted = config.replace(**changes)
    log.info("NMPC settings fitted to %s: %s", params.name, fitted_changes(config, fitted))
    return fitted


def fitted_changes(before: NmpcConfig, after: NmpcConfig) -> str:
    """The settings that differ, ``name old -> new``, comma-separated (empty: none)."""
    out = []
    for f in fields(NmpcConfig):
        a, b = getattr(before, f.name), getattr(after, f.name)
        if a != b:
            out.append(f"{f.name} {a:.4g} -> {b:.4g}" if isinstance(a, float) else f"{f.name} {a} -> {b}")
    return ", ".join(out)

"""The paper's two reference trajectories, flown with the truth model alone (no MAVLink).

* ``orbit`` -- Sec. II.C: the minimum-power trim (eq. 28) on the station circle at h_min for
  the whole day.  The battery takes what solar power exceeds demand within its charge rate and
  capacity; the excess is curtailed.
* ``state-machine`` -- Sec. II.D: five stages, always at the minimum-power speed of the
  current altitude on the station circle:
    1. level at h_min until the battery is full;
    2. climb at a constant flight-path angle (``climb_gamma``; the paper used "the average
       climb angle of the optimised flight" without giving it: default 2.0 deg, about
       1.1 m/s at h_min; see ``gcs-planner baseline --climb-deg`` and the table below)
       until h_max or until the battery begins to drain;
    3. level at that altitude until the battery begins to drain;
    4. descend in the shallowest zero-thrust glide (sin gamma = -T_level/(m g), recomputed as
       the density changes) to h_min;
    5. level at h_min for the rest of the day.
  "The battery begins to drain" is taken as the battery more than ``drain_margin`` below
  full (default 2 % of capacity, 3.4 MJ: the per-orbit swing of solar power makes an
  instantaneous test chatter); "full" as within that margin of capacity.

  End-of-day battery (MJ) against the paper's Table 12 (19.91, 56.56, 79.38, 56.20), margin 2 %:

  ===========  ======  ======  ======  ======
  climb angle  winter  spring  summer  fall
  ===========  ======  ======  ======  ======
  0.5 deg      24.14   57.63   81.37   57.84
  1.0 deg      24.83   57.82   81.57   57.75
  2.0 deg      19.89   57.66   81.53   57.84
  3.0 deg      19.90   57.84   81.57   57.76
  ===========  ======  ======  ======  ======

  Below ~1.5 deg the winter climb is slow enough to be flown on solar power alone, and the
  state machine gains over the orbit; from 2 deg on it stops at once, as in the paper (whose
  winter state machine ends 0.07 MJ above its orbit).  With 2 deg, the margin moves the
  equinox results by -9 % (0.1 %), +2 % (2 %), -4 % (5 %).

Integration: classical RK4 at 1 s steps on the full point-mass dynamics with the autopilot's
orbit guidance (:mod:`sitl_aircraft.integrator`), accurate for the ~14 s phugoid.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from sitl_aircraft.guidance import OrbitRef
from sitl_aircraft.integrator import OrbitFlight
from sitl_aircraft.mission import Season, dawn_utc
from sitl_aircraft.params import AircraftParams
from sitl_aircraft.sun import SunTable
from sitl_aircraft.trim import TrimSolver, TrimTable

__all__ = ["BaselineResult", "fly_baseline", "initial_state", "DEFAULT_CLIMB_DEG", "KINDS"]

KINDS = ("orbit", "state-machine")
DEFAULT_CLIMB_DEG = 2.0
DEFAULT_DRAIN_MARGIN = 0.02
DAY_S = 86400.0


@dataclass
class BaselineResult:
    """A flown baseline day; time series sampled every ``dt`` s (SI units)."""

    kind: str
    season: str
    t: np.ndarray  # UNIX s
    states: np.ndarray  # (N, 7) x, y, h, V, gamma, psi, E
    p_solar: np.ndarray
    p_required: np.ndarray
    p_battery: np.ndarray
    p_curtailed: np.ndarray
    stage: np.ndarray
    h0: float
    capacity: float
    mass_g: float
    wall_s: float
    climb_gamma: float
    stage_times: dict[str, float] = field(default_factory=dict)

    @property
    def battery(self) -> np.ndarray:
        return self.states[:, 6]

    @property
    def total_energy(self) -> np.ndarray:
        """E_batt + m g (h - h0), J (eqs. 25-26)."""
        return self.states[:, 6] + self.mass_g * (self.states[:, 2] - self.h0)

    def summary(self) -> dict[str, float | str]:
        te = self.total_energy
        r = np.hypot(self.states[:, 0], self.states[:, 1])
        return {
            "kind": self.kind,
            "season": self.season,
            "E_end_MJ": float(self.battery[-1] / 1e6),
            "E_end_kWh": float(self.battery[-1] / 3.6e6),
            "E_max_MJ": float(self.battery.max() / 1e6),
            "TE_end_MJ": float(te[-1] / 1e6),
            "TE_max_MJ": float(te.max() / 1e6),
            "h_max_m": float(self.states[:, 2].max()),
            "max_radius_m": float(r.max()),
            "solar_in_MJ": float(self.p_solar.sum() * (self.t[1] - self.t[0]) / 1e6),
            "curtailed_MJ": float(self.p_curtailed.sum() * (self.t[1] - self.t[0]) / 1e6),
            "climb_deg": math.degrees(self.climb_gamma),
            "wall_s": self.wall_s,
            **{f"t_{k}_h": v for k, v in self.stage_times.items()},
        }


def initial_state(p: AircraftParams, trim_solver: TrimSolver | None = None) -> np.ndarray:
    """Dawn state (Table 10): the minimum-power orbit at h_min, west of the centre heading
    north (clockwise circle), battery at its initial state of charge."""
    tr = (trim_solver or TrimSolver(p)).min_power_orbit()
    return np.array([0.0, -tr.radius, tr.h, tr.V, 0.0, 0.0, p.battery.initial_energy])


def fly_baseline(
    p: AircraftParams,
    season: Season,
    kind: Literal["orbit", "state-machine"],
    *,
    hours: float = 24.0,
    climb_gamma: float = math.radians(DEFAULT_CLIMB_DEG),
    drain_margin: float = DEFAULT_DRAIN_MARGIN,
    dt: float = 1.0,
    chunk: int = 10,
    sun: SunTable | None = None,
) -> BaselineResult:
    """Fly one baseline from the season's dawn for ``hours`` hours."""
    if kind not in KINDS:
        raise ValueError(f"unknown baseline {kind!r}; choose one of {', '.join(KINDS)}")
    tic = time.perf_counter()
    t0 = dawn_utc(season, p.site)
    n_chunks = int(round(hours * 3600.0 / (dt * chunk)))
    n = n_chunks * chunk
    sun = sun or SunTable.compute(p.site, p.solar, t0 - 600.0, t0 + n * dt + 600.0)
    t_steps = t0 + dt * np.arange(n)
    s = sun.sample(t_steps)
    sun_cols = np.vstack(list(s))
    solver = TrimSolver(p)
    lim = p.limits
    radius = lim.station_radius
    level0 = solver.min_power_orbit()
    table = TrimTable.compute(solver, climb_gamma, radius) if kind == "state-machine" else None
    flight = OrbitFlight(p, dt, chunk)
    x = initial_state(p, solver)
    cap = p.battery.capacity
    margin = drain_margin * cap
    states = np.empty((n + 1, 7))
    aux = np.empty((n, 9))
    stages = np.zeros(n + 1, dtype=int)
    states[0] = x
    stage = 1
    h_level = lim.h_min
    stage_times: dict[str, float] = {}
    stages[0] = stage
    for k in range(n_chunks):
        h, e = x[2], x[6]
        if kind == "orbit":
            ref = OrbitRef(level0.V, 0.0, level0.h, 1.0, radius, level0.thrust, level0.alpha, level0.bank)
        else:
            assert table is not None
            prev = stage
            if stage == 1 and e >= cap - margin:
                stage = 2
            elif stage == 2 and (h >= lim.h_max - 1.0 or e < cap - margin):
                stage = 3
            elif stage == 3 and e < cap - margin:
                stage = 4
            elif stage == 4 and h <= lim.h_min + 15.0:  # level off before the floor
                stage = 5
            if stage != prev:
                stage_times[f"stage{stage}"] = (k * chunk * dt) / 3600.0
            if stage == 2:
                v, t_, a, b, gam, _ = table.at("climb", h)
                ref = OrbitRef(v, gam, h, 0.0, radius, t_, a, b)
            elif stage == 4:
                v, t_, a, b, gam, _ = table.at("glide", h)
                ref = OrbitRef(v, gam, h, 0.0, radius, t_, a, b)
            else:
                if stage == 3 and prev != 3:
                    h_level = max(h, lim.h_min)  # hold the altitude where the climb ended
                h_hold = h_level if stage == 3 else lim.h_min
                v, t_, a, b, _, _ = table.at("level", h_hold)
                ref = OrbitRef(v, 0.0, h_hold, 1.0, radius, t_, a, b)
        i0 = k * chunk
        xs, ax = flight.run(x, ref, sun_cols[:, i0 : i0 + chunk])
        states[i0 + 1 : i0 + chunk + 1] = xs.T
        aux[i0 : i0 + chunk] = ax.T
        stages[i0 + 1 : i0 + chunk + 1] = stage
        x = xs[:, -1]
    wall = time.perf_counter() - tic
    t_all = t0 + dt * np.arange(n + 1)
    return BaselineResult(
        kind=kind, season=season.name, t=t_all, states=states,
        p_solar=aux[:, 0], p_required=aux[:, 1], p_battery=aux[:, 2], p_curtailed=aux[:, 3], stage=stages,
        h0=lim.h_min, capacity=cap, mass_g=p.mass * p.atmosphere.g, wall_s=wall, climb_gamma=climb_gamma,
        stage_times=stage_times,
    )

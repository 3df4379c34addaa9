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
  "Full" is taken as the battery within ``full_margin`` of capacity (0.1 %) and "the battery
  begins to drain" as more than ``drain_margin`` below it (2 %, 3.4 MJ): the per-orbit swing of
  solar power would make one threshold chatter, and with one threshold the result depends on
  how often the stages are decided (winter, one 2 % threshold: 19.88 MJ deciding every 10 s,
  26.12 MJ every 80 s; with the two thresholds 20.22 and 20.49 MJ).

  End-of-day battery (MJ) against the paper's Table 12 (19.91, 56.56, 79.38, 56.20):

  ===========  ======  ======  ======  ======
  climb angle  winter  spring  summer  fall
  ===========  ======  ======  ======  ======
  0.5 deg      23.62   57.83   81.58   57.78
  1.0 deg      24.34   57.71   81.46   57.67
  2.0 deg      20.22   57.81   81.56   57.73
  3.0 deg      19.93   57.76   81.50   57.71
  ===========  ======  ======  ======  ======

  Below ~1.5 deg the winter climb is slow enough to be flown on solar power alone, and the
  state machine gains over the orbit; from 2 deg on it stops soon, as in the paper (whose
  winter state machine ends 0.07 MJ above its orbit).  With 2 deg, a drain margin of 0.5 % /
  2 % / 5 % gives spring 55.44 / 57.81 / 54.26 MJ and winter 19.93 / 20.22 / 24.14 MJ.

Integration: classical RK4 at 1 s steps on the full point-mass dynamics with the autopilot's
orbit guidance (:mod:`sitl_aircraft.integrator`), accurate for the ~14 s phugoid.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

from sitl_aircraft.guidance import OrbitRef
from sitl_aircraft.integrator import DEFAULT_RATES, ClosedLoop
from sitl_aircraft.layout import AUGMENTED, AUX, STATE
from sitl_aircraft.mission import Season, Station, dawn_utc
from sitl_aircraft.params import AircraftParams
from sitl_aircraft.sun import SunTable
from sitl_aircraft.trim import TrimSolver, TrimTable, initial_state  # initial_state: moved to the vehicle, re-exported

from .stages import DEFAULT_DRAIN_MARGIN, DEFAULT_FULL_MARGIN, StageRule, next_stage

__all__ = ["BaselineFlyer", "BaselineResult", "fly_baseline", "initial_state", "DEFAULT_CLIMB_DEG", "KINDS"]

KINDS = ("orbit", "state-machine")
DEFAULT_CLIMB_DEG = 2.0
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
        return self.states[:, STATE.E]

    @property
    def total_energy(self) -> np.ndarray:
        """E_batt + m g (h - h0), J (eqs. 25-26)."""
        return self.states[:, STATE.E] + self.mass_g * (self.states[:, STATE.h] - self.h0)

    def summary(self) -> dict[str, float | str]:
        te = self.total_energy
        r = np.hypot(self.states[:, STATE.x], self.states[:, STATE.y])
        return {
            "kind": self.kind,
            "season": self.season,
            "E_end_MJ": float(self.battery[-1] / 1e6),
            "E_end_kWh": float(self.battery[-1] / 3.6e6),
            "E_max_MJ": float(self.battery.max() / 1e6),
            "TE_end_MJ": float(te[-1] / 1e6),
            "TE_max_MJ": float(te.max() / 1e6),
            "h_max_m": float(self.states[:, STATE.h].max()),
            "max_radius_m": float(r.max()),
            "solar_in_MJ": float(self.p_solar.sum() * (self.t[1] - self.t[0]) / 1e6),
            "curtailed_MJ": float(self.p_curtailed.sum() * (self.t[1] - self.t[0]) / 1e6),
            "climb_deg": math.degrees(self.climb_gamma),
            "wall_s": self.wall_s,
            **{f"t_{k}_h": v for k, v in self.stage_times.items()},
        }


class BaselineFlyer:
    """The baseline guidance (orbit or state machine) flying the truth model in chunks.

    Keeps the state machine's stage between calls, so the same object can fly a whole day
    (:func:`fly_baseline`) or predict the next 15 min again and again as a planner in the loop
    (:class:`gcs_planner.planners.BaselinePlanner`).
    """

    def __init__(
        self,
        p: AircraftParams,
        kind: str,
        *,
        climb_gamma: float = math.radians(DEFAULT_CLIMB_DEG),
        drain_margin: float = DEFAULT_DRAIN_MARGIN,
        full_margin: float = DEFAULT_FULL_MARGIN,
        dt: float = 1.0,
        chunk: int = 10,
        trim_solver: TrimSolver | None = None,
        station: Station | None = None,
    ) -> None:
        """``station``: the circle to orbit (default the aircraft's ``limits.station_radius``)."""
        if kind not in KINDS:
            raise ValueError(f"unknown baseline {kind!r}; choose one of {', '.join(KINDS)}")
        self.p, self.kind, self.dt, self.chunk = p, kind, dt, chunk
        self.climb_gamma = climb_gamma
        self.solver = trim_solver or TrimSolver(p)
        self.radius = (station or Station.of(p)).radius
        self.level0 = self.solver.station_orbit(
            self.radius
        )  # too tight a circle: a StationRadiusError naming the smallest
        self.table = (
            TrimTable.compute(self.solver, climb_gamma, radius=self.radius) if kind == "state-machine" else None
        )
        self.loop = ClosedLoop(p, dt, DEFAULT_RATES, chunks=(chunk, 1))
        self.u = np.array([self.level0.thrust, self.level0.alpha, self.level0.bank])  # last command
        self.rule = StageRule.of(p, drain_margin, full_margin)
        if self.table is not None:  # the climb ends where the circle stops being flyable (below h_max on a tight one)
            self.rule = self.rule.below(self.table.ceiling)
        self.stage = 1
        self.h_level = p.limits.h_min
        self._sun_up: bool | None = None  # the sun's side of the horizon at the last decision

    def reference(self, stage: int, h: float) -> OrbitRef:
        """The orbit reference of ``stage`` at altitude ``h`` (m)."""
        radius = self.radius
        if self.kind == "orbit":
            lv = self.level0
            return OrbitRef(lv.V, 0.0, lv.h, 1.0, radius, lv.thrust, lv.alpha, lv.bank)
        assert self.table is not None
        if stage in (2, 4):
            v, t_, a, b, gam, _ = self.table.at("climb" if stage == 2 else "glide", h)
            return OrbitRef(v, gam, h, 0.0, radius, t_, a, b)
        h_hold = self.h_level if stage == 3 else self.p.limits.h_min
        v, t_, a, b, _, _ = self.table.at("level", h_hold)
        return OrbitRef(v, 0.0, h_hold, 1.0, radius, t_, a, b)

    def fly(
        self,
        x: np.ndarray,
        sun_cols: np.ndarray,
        *,
        u0: np.ndarray | None = None,
        commit: bool = True,
        wind: Any = None,
        t0: float = 0.0,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Fly ``sun_cols.shape[1]`` steps (a multiple of ``chunk``) from state ``x`` (7,) with
        the vehicle's autopilot (orbit law and command rate limits), the last command ``u0``
        (default: the one this flyer left off with), in the wind field ``wind`` (a
        :class:`sitl_aircraft.wind.WindField` taken at each chunk's starting altitude and each
        step's time from UNIX ``t0``, as the truth flies it; None: calm air).

        Returns states after each step (n, 7), aux rows (n, 9) and stages (n,).  With
        ``commit=False`` the stage and command memory are restored afterwards (a prediction).
        """

        saved = (self.stage, self.h_level, self.u.copy(), self._sun_up)
        n = sun_cols.shape[1]
        sun = np.asarray(sun_cols, dtype=float)
        field = None if wind is None or wind.calm else wind
        wind = np.zeros((2, self.chunk))
        xa = np.concatenate([np.asarray(x, dtype=float), self.u if u0 is None else np.asarray(u0, dtype=float)])
        states, aux, stages = np.empty((n, len(STATE))), np.empty((n, len(AUX))), np.empty(n, dtype=int)
        for i0 in range(0, n, self.chunk):
            h = float(xa[AUGMENTED.h])
            up = bool(sun_cols[2, i0] > 0.0)
            rose = up and self._sun_up is False
            self._sun_up = up
            self.stage, self.h_level = next_stage(self.rule, self.stage, self.h_level, h, float(xa[AUGMENTED.E]), rose)
            if field is not None:
                wn, we = field.at(np.full(self.chunk, h), t0 + self.dt * (i0 + np.arange(self.chunk) + 0.5))
                wind = np.vstack([wn, we])
            xs, ax = self.loop.orbit(xa, self.reference(self.stage, h), sun[:, i0 : i0 + self.chunk], wind)
            states[i0 : i0 + self.chunk] = xs[AUGMENTED.state].T
            aux[i0 : i0 + self.chunk] = ax.T
            stages[i0 : i0 + self.chunk] = self.stage
            xa = xs[:, -1]
        self.u = xa[AUGMENTED.commands].copy()
        if not commit:
            self.stage, self.h_level, self.u, self._sun_up = saved
        return states, aux, stages


def fly_baseline(
    p: AircraftParams,
    season: Season | None,
    kind: Literal["orbit", "state-machine"],
    *,
    hours: float = 24.0,
    climb_gamma: float = math.radians(DEFAULT_CLIMB_DEG),
    drain_margin: float = DEFAULT_DRAIN_MARGIN,
    dt: float = 1.0,
    chunk: int = 10,
    sun: SunTable | None = None,
    t_start: float | None = None,
    station: Station | None = None,
) -> BaselineResult:
    """Fly one baseline for ``hours`` hours from ``t_start`` (UNIX s; default the season's
    published dawn at ``p.site``, :func:`sitl_aircraft.mission.start_utc` for a date or an
    exact start) on ``station`` (default the aircraft's).  ``sun`` must cover the span flown
    (default: tabulated for it, multi-day runs included)."""
    if t_start is None and season is None:
        raise ValueError("fly_baseline: give a season or a start time")
    tic = time.perf_counter()
    flyer = BaselineFlyer(
        p, kind, climb_gamma=climb_gamma, drain_margin=drain_margin, dt=dt, chunk=chunk, station=station
    )
    t0 = float(t_start) if t_start is not None else dawn_utc(season, p.site)
    n = int(round(hours * 3600.0 / (dt * chunk))) * chunk
    sun = sun or SunTable.of_days(p.site, p.solar, t0 - 600.0, t0 + n * dt + 600.0)
    sun_cols = np.vstack(list(sun.sample(t0 + dt * np.arange(n))))
    x = initial_state(p, flyer.solver)
    states, aux, stages = flyer.fly(x, sun_cols)
    states = np.vstack([x, states])
    stages = np.concatenate([[1], stages])
    changes = np.nonzero(np.diff(stages))[0]
    stage_times = {f"stage{stages[i + 1]}": float(i * dt / 3600.0) for i in changes}
    lim = p.limits
    return BaselineResult(
        kind=kind,
        season=season.name if season is not None else "",
        t=t0 + dt * np.arange(n + 1),
        states=states,
        p_solar=aux[:, AUX.p_solar],
        p_required=aux[:, AUX.p_required],
        p_battery=aux[:, AUX.p_battery],
        p_curtailed=aux[:, AUX.p_curtailed],
        stage=stages,
        h0=lim.h_min,
        capacity=p.battery.capacity,
        mass_g=p.mass * p.atmosphere.g,
        wall_s=time.perf_counter() - tic,
        climb_gamma=climb_gamma,
        stage_times=stage_times,
    )

"""The day optimum flown again: its states and controls as the references of the vehicle's
own closed-loop autopilot (:meth:`sitl_aircraft.integrator.ClosedLoop.track`, tracking law
and command rate limits) on the 1 s RK4 truth step, no wind, as
:class:`gcs_planner.loop.StatePredictor` flies a plan; no NMPC.  What the bound is worth
when flown."""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from sitl_aircraft.integrator import DEFAULT_RATES, ClosedLoop
from sitl_aircraft.layout import AUGMENTED, AUX, CONTROL, STATE
from sitl_aircraft.params import AircraftParams
from sitl_aircraft.sun import SunTable
from sitl_aircraft.trajectory import Trajectory

__all__ = ["Resim", "resimulate"]


@dataclass
class Resim:
    """The truth at 1 s: UNIX ``t`` (n+1,), ``states`` (n+1, 7), ``aux`` (n, len(AUX))."""

    t: np.ndarray
    states: np.ndarray
    aux: np.ndarray
    h0: float
    mass_g: float
    wall_s: float

    def summary(self, plan: Trajectory) -> dict[str, Any]:
        st = self.states
        te = st[:, STATE.E] + self.mass_g * (st[:, STATE.h] - self.h0)
        ps = plan.states_at(self.t)
        err = np.hypot(st[:, STATE.x] - ps[:, STATE.x], st[:, STATE.y] - ps[:, STATE.y])
        return {
            "E_end_MJ": float(st[-1, STATE.E] / 1e6),
            "TE_end_MJ": float(te[-1] / 1e6),
            "r_max_m": float(np.hypot(st[:, STATE.x], st[:, STATE.y]).max()),
            "h_min_m": float(st[:, STATE.h].min()),
            "h_max_m": float(st[:, STATE.h].max()),
            "V_min_mps": float(st[:, STATE.V].min()),
            "V_max_mps": float(st[:, STATE.V].max()),
            "track_err_m_max": float(err.max()),
            "curtailed_MJ": float(self.aux[:, AUX.p_curtailed].sum() / 1e6),
            "wall_s": self.wall_s,
        }


def resimulate(params: AircraftParams, plan: Trajectory, sun: SunTable, x0: np.ndarray | None = None) -> Resim:
    """Fly ``plan`` from its first state (or ``x0``) to its end at 1 s steps."""
    tic = time.perf_counter()
    loop = ClosedLoop(params, 1.0, DEFAULT_RATES)
    n = int(round(plan.t_end - plan.t0))
    times = plan.t0 + np.arange(n, dtype=float)
    x = np.asarray(plan.states[0] if x0 is None else x0, dtype=float)
    xa = np.concatenate([x, plan.controls[0, CONTROL.guidance]])
    sun_cols = np.vstack(list(sun.sample(times)))
    xs, aux = loop.track(xa, plan.references(times), sun_cols, np.zeros((2, n)))
    states = np.vstack([x, xs[AUGMENTED.state].T])
    return Resim(t=np.append(times, plan.t0 + n), states=states, aux=aux.T, h0=params.limits.h_min,
                 mass_g=params.mass * params.atmosphere.g, wall_s=time.perf_counter() - tic)

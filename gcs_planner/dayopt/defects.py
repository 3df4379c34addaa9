"""How far the day optimum is from what the truth flies: each grid step of the optimum flown on
the vehicle's 1 s RK4 truth (:class:`sitl_aircraft.integrator.TruthStep`, the physics the
SITL flies) from the optimum's own node state, with the optimum's controls (thrust, angle of
attack, bank) held over the step, as the plan hands them to the autopilot.  The state the truth
reaches at the step's end minus the optimum's next node is the step's *truth defect*: zero for
a transcription that is the truth, the transcription's local error otherwise.

:func:`truth_defects` measures it for every step at once (the truth's step mapped over all the
grid steps, one second at a time).  Its summary (``optimize-day --json``: ``truth_defect``)
says why a re-simulation may fall short of the optimum: a plan whose steps each miss their
next node by metres, or gain energy the truth does not give, cannot be flown to its value.
The energy line sums the steps' battery defects (MJ): what the truth would have given less
(negative) or more than the plan, step by step, had every step started on the plan.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from sitl_aircraft.integrator import TruthStep
from sitl_aircraft.layout import CONTROL, STATE
from sitl_aircraft.params import AircraftParams
from sitl_aircraft.sun import SunTable
from sitl_aircraft.trajectory import Trajectory
from sitl_aircraft.wind import WindField

__all__ = ["TruthDefects", "truth_defects"]


@dataclass(frozen=True)
class TruthDefects:
    """Per grid step k: UNIX ``t`` (n,) of its start and ``defects`` (n, 7), the truth's state
    at the step's end minus the plan's next node (SI: m, m/s, rad, J)."""

    t: np.ndarray
    defects: np.ndarray

    def summary(self) -> dict[str, Any]:
        """The ``truth_defect`` keys: the largest and the median horizontal miss (m), the
        largest altitude (m), airspeed (m/s) and path-angle (rad) misses, the largest battery
        miss of a step (kJ), the battery misses summed (MJ) and the start of the worst
        step in position (hours from the first node)."""
        d = self.defects
        pos = np.hypot(d[:, STATE.x], d[:, STATE.y])
        k = int(np.argmax(pos))
        return {
            "position_m_max": float(pos.max()),
            "position_m_p50": float(np.median(pos)),
            "altitude_m_max": float(np.abs(d[:, STATE.h]).max()),
            "airspeed_mps_max": float(np.abs(d[:, STATE.V]).max()),
            "path_angle_rad_max": float(np.abs(d[:, STATE.gamma]).max()),
            "energy_kJ_max": float(np.abs(d[:, STATE.E]).max() / 1e3),
            "energy_MJ_sum": float(d[:, STATE.E].sum() / 1e6),
            "worst_step_h": float((self.t[k] - self.t[0]) / 3600.0),
        }


def truth_defects(
    params: AircraftParams, plan: Trajectory, sun: SunTable, wind: WindField | None = None
) -> TruthDefects:
    """Each step of ``plan`` (nodes every ``plan.dt`` s, a whole number of seconds) flown for
    ``plan.dt`` s of 1 s truth steps from its node state with its controls held (module
    docstring); the sun at each second's start as the truth step holds it, the ``wind``
    (None: still air) at the node's altitude and each second's midpoint, as
    :func:`~gcs_planner.dayopt.resim.resimulate` takes it."""
    sub = int(round(plan.dt))
    if sub < 1 or abs(plan.dt - sub) > 1e-9:
        raise ValueError(f"the plan's step must be a whole number of seconds, not {plan.dt:g}")
    states = np.asarray(plan.states, dtype=float)
    n = states.shape[0] - 1
    t = plan.t0 + plan.dt * np.arange(n)
    step = TruthStep(params, 1.0).function.map(n)
    x = states[:-1].T.copy()
    u = np.asarray(plan.controls, dtype=float)[:n, CONTROL.guidance].T
    calm = wind is None or wind.calm
    w = np.zeros((2, n))
    for j in range(sub):
        s = np.vstack(list(sun.sample(t + j)))
        if not calm:
            assert wind is not None
            w = np.vstack(wind.at(states[:-1, STATE.h], t + j + 0.5))
        x = np.asarray(step(x, u, s, w)[0])
    return TruthDefects(t=t, defects=x.T - states[1:])

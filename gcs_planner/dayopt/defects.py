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
(negative) or more than the plan, step by step, had every step started on the plan.  The
open-loop flight (:func:`open_loop`) flies the plan's controls from its first state to its
end on the truth, the steps' defects piling up: its battery at the end and its largest
distance from the plan's nodes (a plan the truth flies is flown so to centimetres; the
re-simulation, :mod:`gcs_planner.dayopt.resim`, flies it by the autopilot's feedback instead).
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

__all__ = ["GAP_TOL", "OPEN_LOOP_M", "TruthDefects", "open_loop", "resim_gap", "truth_defects"]

#: A re-simulation within this fraction of the optimum's battery flies it (the issue's 0.1 %).
GAP_TOL = 0.001
#: An open-loop flight this close to the plan's nodes (m) and within :data:`GAP_TOL` of its
#: battery is the plan's own flight: the truth gives the plan for its controls.
OPEN_LOOP_M = 10.0


@dataclass(frozen=True)
class TruthDefects:
    """Per grid step k: UNIX ``t`` (n,) of its start and ``defects`` (n, 7), the truth's state
    at the step's end minus the plan's next node (SI: m, m/s, rad, J)."""

    t: np.ndarray
    defects: np.ndarray
    #: The open-loop flight (:func:`open_loop`): battery at the end (J), largest distance from
    #: the plan's nodes (m); None where it was not flown.
    open_loop_E_end: float | None = None
    open_loop_position_max: float | None = None

    def summary(self) -> dict[str, Any]:
        """The ``truth_defect`` keys: the largest and the median horizontal miss (m), the
        largest altitude (m), airspeed (m/s) and path-angle (rad) misses, the largest battery
        miss of a step (kJ), the battery misses summed (MJ), the start of the worst
        step in position (hours from the first node) and the open-loop flight's battery at
        the end (MJ) and largest distance from the plan (m)."""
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
            "open_loop_E_end_MJ": None if self.open_loop_E_end is None else self.open_loop_E_end / 1e6,
            "open_loop_position_m_max": self.open_loop_position_max,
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
    e_end, pos_max = open_loop(params, plan, sun, wind)
    return TruthDefects(t=t, defects=x.T - states[1:], open_loop_E_end=e_end, open_loop_position_max=pos_max)


def open_loop(
    params: AircraftParams, plan: Trajectory, sun: SunTable, wind: WindField | None = None
) -> tuple[float, float]:
    """``plan``'s controls flown on the 1 s truth from its first state to its end (held over
    each step; the sun and ``wind`` as :func:`truth_defects` takes them, the wind at the
    truth's altitude): the battery at the end (J) and the largest horizontal distance from
    the plan's nodes (m)."""
    sub = int(round(plan.dt))
    states = np.asarray(plan.states, dtype=float)
    n = states.shape[0] - 1
    step = TruthStep(params, 1.0).function.mapaccum(sub)
    u = np.asarray(plan.controls, dtype=float)[:n, CONTROL.guidance]
    t = plan.t0 + plan.dt * np.arange(n)
    offsets = np.arange(sub, dtype=float)
    sun_all = np.vstack(list(sun.sample((t[:, None] + offsets[None, :]).ravel())))  # (5, n sub)
    calm = wind is None or wind.calm
    x = states[0].copy()
    worst = 0.0
    for k in range(n):
        cols = slice(k * sub, (k + 1) * sub)
        w = np.zeros((2, sub))
        if not calm:
            assert wind is not None
            w = np.vstack(wind.at(np.full(sub, x[STATE.h]), t[k] + offsets + 0.5))
        xs = np.asarray(step(x, np.repeat(u[k][:, None], sub, axis=1), sun_all[:, cols], w)[0])
        x = xs[:, -1]
        worst = max(worst, float(np.hypot(x[STATE.x] - states[k + 1, STATE.x], x[STATE.y] - states[k + 1, STATE.y])))
    return float(x[STATE.E]), worst


def resim_gap(e_plan: float, e_resim: float, d: dict[str, Any]) -> dict[str, Any]:
    """Why the re-simulation's battery ``e_resim`` differs from the optimum's ``e_plan`` (both
    MJ), from the truth defects' summary ``d``: ``pct`` (the re-simulation's difference, %),
    ``reason`` (None: within :data:`GAP_TOL`; ``"tracking"``: the plan's controls flown open
    loop on the truth give its battery and its path, so the autopilot's tracking is what falls
    short; ``"transcription"``: they do not, the plan is not a flight the truth gives) and a
    ``text`` for the console."""
    pct = 100.0 * (e_resim / e_plan - 1.0)
    if abs(pct) <= 100.0 * GAP_TOL:
        return {"pct": pct, "reason": None, "text": "the re-simulation flies the optimum"}
    ol, ol_m = d["open_loop_E_end_MJ"], d["open_loop_position_m_max"]
    if abs(ol / e_plan - 1.0) <= GAP_TOL and ol_m <= OPEN_LOOP_M:
        return {
            "pct": pct,
            "reason": "tracking",
            "text": "the truth flies the optimum's own controls to its battery, the autopilot's tracking law does not",
        }
    return {
        "pct": pct,
        "reason": "transcription",
        "text": f"the optimum is not what the truth flies: a step misses it by up to {d['position_m_max']:.1f} m",
    }

"""A survey plan flown again at 1 s: the plan's states and controls as the references of the
autopilot's tracking law (:func:`sitl_aircraft.guidance.track_controls`: the plan's controls
as feed-forward plus feedback on its states) on the project's truth step
(:class:`sitl_aircraft.integrator.TruthStep`, RK4 at 1 s, the same aircraft model with its
battery management), no wind, no re-planning.

The references between the nodes are the NLP's own reading of an interval: h, V and psi
linear, gamma, T, alpha and phi held, and x, y integrated at 1 s along that heading.  The
gains are the autopilot's defaults scaled for a slow, light aircraft (:data:`AUDIT_GAINS`;
the default k_gamma = 0.5 rad/rad makes the path-angle loop of a 4 kg aircraft at 10 m/s
faster than a 1 s step can follow).  The coverage of the flight is the exact, unsmoothed
c(z) of eq. (1), in m*s.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from sitl_aircraft.guidance import Gains, TrackRef, track_controls
from sitl_aircraft.integrator import N_SUN, StepAux, TruthStep
from sitl_aircraft.layout import STATE
from sitl_aircraft.model import sensor
from sitl_aircraft.sun import SunTable

from .nlp import SurveyPlan

__all__ = ["AUDIT_GAINS", "Audit", "audit_plan"]

#: Tracking gains of the audit (SI, see :class:`sitl_aircraft.guidance.Gains`).
AUDIT_GAINS = Gains(
    k_psi=0.5, k_gamma=0.05, k_v=0.1, k_h=2e-3, gamma_cmd_max=0.1, k_y=1.0 / 200.0, k_x=1.0 / 100.0, v_cmd_max=3.0
)


@dataclass
class Audit:
    """The 1 s flight: UNIX ``t`` (n+1,), ``states`` (n+1, 7) in STATE order, ``aux`` (n, 6)
    StepAux rows, ``refs`` (n, 9) the tracked references, the exact coverage ``C`` (m*s),
    the battery ``capacity`` (J)."""

    t: np.ndarray
    states: np.ndarray
    aux: np.ndarray
    refs: np.ndarray
    C: float
    wall_s: float
    capacity: float

    @property
    def soc(self) -> np.ndarray:
        """State of charge at each second."""
        return self.states[:, STATE.E] / self.capacity

    def closure(self) -> float:
        """Distance from the origin at the end, m (3-D)."""
        e = self.states[-1]
        return float(np.sqrt(e[STATE.x] ** 2 + e[STATE.y] ** 2 + e[STATE.h] ** 2))


def references(plan: SurveyPlan, dt: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """Times (n,) and TrackRef rows (n, 9) every ``dt`` s from the plan's start (see module)."""
    t = plan.t
    ts = t[0] + dt * np.arange(round(float(t[-1] - t[0]) / dt))
    k = np.clip(np.searchsorted(t, ts, side="right") - 1, 0, len(t) - 2)
    f = (ts - t[k]) / (t[k + 1] - t[k])

    def lin(name: str) -> np.ndarray:
        c = plan.col(name)
        return c[k] + f * (c[k + 1] - c[k])

    h, v, psi = lin("h"), lin("V"), lin("psi")
    gam = plan.ctrl("gamma")[k]
    # x, y along the heading, midpoint rule at dt, restarted at every node
    vm = v + 0.5 * dt * (np.diff(np.append(v, plan.col("V")[-1])) / dt)
    psm = psi + 0.5 * (np.diff(np.append(psi, plan.col("psi")[-1])))
    xd = vm * np.cos(psm) * np.cos(gam) * dt
    yd = vm * np.sin(psm) * np.cos(gam) * dt
    x = np.empty_like(ts)
    y = np.empty_like(ts)
    for j in range(len(t) - 1):
        sel = np.nonzero(k == j)[0]
        if sel.size == 0:
            continue
        x[sel] = plan.col("x")[j] + np.concatenate([[0.0], np.cumsum(xd[sel][:-1])])
        y[sel] = plan.col("y")[j] + np.concatenate([[0.0], np.cumsum(yd[sel][:-1])])
    refs = np.column_stack([x, y, h, v, gam, psi, plan.ctrl("T")[k], plan.ctrl("alpha")[k], plan.ctrl("phi")[k]])
    return ts, refs


def _closed_step(plan: SurveyPlan) -> Any:
    import casadi as ca

    p = plan.params
    step = TruthStep(p, 1.0)
    x = ca.SX.sym("x", len(STATE))
    ref = ca.SX.sym("ref", len(TrackRef._fields))
    sun = ca.SX.sym("sun", N_SUN)
    flight = [x[STATE.index(n)] for n in ("x", "y", "h", "V", "gamma", "psi")]
    u = track_controls(*flight, TrackRef(*(ref[i] for i in range(ref.shape[0]))), p, AUDIT_GAINS)
    xn, aux = step.function(x, ca.vertcat(*u), sun, ca.DM.zeros(2))
    return ca.Function("audit_step", [x, ref, sun], [xn, aux])


def audit_plan(plan: SurveyPlan, sun: SunTable, chunk: int = 3600) -> Audit:
    """Fly ``plan`` from its first state at 1 s (see the module docstring)."""
    tic = time.perf_counter()
    p = plan.params
    ts, refs = references(plan)
    s = sun.sample(ts)
    suns = np.stack([np.asarray(v, dtype=float) for v in s])
    f = _closed_step(plan)
    fa = f.mapaccum(chunk)
    x0 = plan.X[0]
    state = np.array([x0[0], x0[1], x0[2], x0[3], plan.ctrl("gamma")[0], x0[4], x0[5]])
    states = [state[None, :]]
    auxes = []
    n = len(ts)
    i = 0
    while i < n:
        c = min(chunk, n - i)
        fn = fa if c == chunk else f.mapaccum(c)
        xs, aux = fn(state, refs[i : i + c].T, suns[:, i : i + c])
        xs = np.asarray(xs)
        states.append(xs.T)
        auxes.append(np.asarray(aux).T)
        state = xs[:, -1]
        i += c
    st = np.vstack(states)
    ax = np.vstack(auxes)
    cov = np.asarray(sensor.coverage_range_exact(st[:, STATE.h], p.sensor), dtype=float)
    c_int = float(np.sum(0.5 * (cov[1:] + cov[:-1])))
    return Audit(
        np.append(ts, ts[-1] + 1.0),
        st,
        ax.reshape(-1, len(StepAux._fields)),
        refs,
        c_int,
        time.perf_counter() - tic,
        p.battery.capacity,
    )

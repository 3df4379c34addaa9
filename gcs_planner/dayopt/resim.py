"""The day optimum flown again: its states and controls as the references of the vehicle's
own closed-loop autopilot (:meth:`sitl_aircraft.integrator.ClosedLoop.track`, tracking law
and command rate limits) on the 1 s RK4 truth step, in the day's wind if it has one, no NMPC.
What the bound is worth when flown.

The references between the plan's nodes are the plan's own path at 1 s (:func:`path_references`):
each step flown on the truth from its node with its controls, the step's truth defect (what
it misses the next node by) spread linearly over the step so that the path meets every node;
for a plan the truth flies (``--transcription truth``) that is its flight, second by second,
where the nodes' linear interpolation cuts the corners of a fast manoeuvre (the truth
transcription's winter hour, flown between 15 and 53 m/s: 30.57 MJ tracked on the
interpolated nodes, the plan's 33.20 MJ on its path).

The autopilot tracks the plan's point at the clock time, as it flies any plan, until it has
lost it: when the truth is more than :data:`REPHASE_M` from the point it tracks (checked every
grid step), the horizontal references (x, y, heading) are re-phased to the plan time whose
position is nearest the truth (the along-track phase), while altitude, airspeed, path angle
and the feed-forward controls stay those of the clock time.  Without it, a point-tracking law
that falls kilometres behind the plan's point (at the altitude peak, where the plan rides
h_max fast) chases it at full speed for the rest of the day; re-phasing is what an operator
re-uploading the plan from the aircraft's position does.  ``phase_s_max`` in the summary is
the largest phase shift, in seconds of plan time.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from sitl_aircraft.integrator import DEFAULT_RATES, ClosedLoop, TruthStep
from sitl_aircraft.layout import AUGMENTED, AUX, CONTROL, REFERENCE, STATE
from sitl_aircraft.params import AircraftParams
from sitl_aircraft.sun import SunTable
from sitl_aircraft.trajectory import Trajectory
from sitl_aircraft.wind import WindField

__all__ = ["Resim", "resimulate", "path_references", "PHASE_WINDOW_S", "REPHASE_M"]

#: How far the along-track phase may move per re-phasing, s of plan time either way (the
#: circle's period is about 10 min: a window well inside half of it cannot jump a lap).
PHASE_WINDOW_S = 60.0
#: The plan's point counts as lost beyond this distance, m (the station's soft-to-hard margin:
#: the tracking law's along-track feedback holds errors far below it).
REPHASE_M = 300.0


@dataclass
class Resim:
    """The truth at 1 s: UNIX ``t`` (n+1,), ``states`` (n+1, 7), ``aux`` (n, len(AUX)), the
    along-track phase ``phase_s`` (n,) used at each step (plan time minus clock time, s)."""

    t: np.ndarray
    states: np.ndarray
    aux: np.ndarray
    h0: float
    mass_g: float
    wall_s: float
    phase_s: np.ndarray
    #: (2, n) the horizontal references flown at each step (x, y; re-phased), m.
    ref_xy: np.ndarray | None = None

    def summary(self, plan: Trajectory) -> dict[str, Any]:
        st = self.states
        te = st[:, STATE.E] + self.mass_g * (st[:, STATE.h] - self.h0)
        if self.ref_xy is not None:  # the plan's path as flown (path_references)
            rx, ry = self.ref_xy
        else:
            ps = plan.states_at(self.t[:-1] + self.phase_s)
            rx, ry = ps[:, STATE.x], ps[:, STATE.y]
        err = np.hypot(st[:-1, STATE.x] - rx, st[:-1, STATE.y] - ry)
        return {
            "E_end_MJ": float(st[-1, STATE.E] / 1e6),
            "TE_end_MJ": float(te[-1] / 1e6),
            "r_max_m": float(np.hypot(st[:, STATE.x], st[:, STATE.y]).max()),
            "h_min_m": float(st[:, STATE.h].min()),
            "h_max_m": float(st[:, STATE.h].max()),
            "V_min_mps": float(st[:, STATE.V].min()),
            "V_max_mps": float(st[:, STATE.V].max()),
            "track_err_m_max": float(err.max()),
            "phase_s_max": float(np.abs(self.phase_s).max()),
            "curtailed_MJ": float(self.aux[:, AUX.p_curtailed].sum() / 1e6),
            "wall_s": self.wall_s,
        }


def _nearest_phase(plan: Trajectory, t: float, phase: float, xy: np.ndarray) -> float:
    """The phase (s) within :data:`PHASE_WINDOW_S` of ``phase`` whose plan position at
    ``t + phase`` is nearest ``xy``, to 1 s (clamped to the plan's span)."""
    cand = phase + np.arange(-PHASE_WINDOW_S, PHASE_WINDOW_S + 1.0)
    tc = np.clip(t + cand, plan.t0, plan.t_end)
    p = plan.states_at(tc)
    d2 = (p[:, STATE.x] - xy[0]) ** 2 + (p[:, STATE.y] - xy[1]) ** 2
    return float(tc[int(np.argmin(d2))] - t)


def path_references(
    params: AircraftParams, plan: Trajectory, sun: SunTable, wind: WindField | None = None
) -> np.ndarray:
    """(9, n) :data:`~sitl_aircraft.layout.REFERENCE` rows at each second of ``plan`` (n its
    span in s; grid steps of whole seconds): the flight rows the plan's own path (module
    docstring; the wind at each node's altitude), the controls held over each step."""
    sub = int(round(plan.dt))
    states = np.asarray(plan.states, dtype=float)
    n = states.shape[0] - 1
    t = plan.t0 + plan.dt * np.arange(n)
    step = TruthStep(params, 1.0).function.map(n)
    u = np.asarray(plan.controls, dtype=float)[:n, CONTROL.guidance]
    path = np.empty((n, sub, states.shape[1]))
    x = states[:-1].T.copy()
    w = np.zeros((2, n))
    for j in range(sub):
        path[:, j] = x.T
        if wind is not None and not wind.calm:
            w = np.vstack(wind.at(states[:-1, STATE.h], t + j + 0.5))
        x = np.asarray(step(x, u.T, np.vstack(list(sun.sample(t + j))), w)[0])
    tau = (np.arange(sub, dtype=float) / sub)[None, :, None]
    path += tau * (states[1:] - x.T)[:, None, :]  # the step's defect spread over it: the path meets each node
    refs = np.empty((len(REFERENCE), n * sub))
    refs[REFERENCE.flight] = path.reshape(n * sub, -1)[:, STATE.flight].T  # type: ignore[attr-defined]
    refs[REFERENCE.guidance] = np.repeat(u, sub, axis=0).T  # type: ignore[attr-defined]
    return refs


def resimulate(
    params: AircraftParams,
    plan: Trajectory,
    sun: SunTable,
    x0: np.ndarray | None = None,
    wind: WindField | None = None,
) -> Resim:
    """Fly ``plan`` from its first state (or ``x0``) to its end at 1 s steps, re-phased when
    the plan's point is lost (module docstring); in ``wind`` (None: still air), taken at each
    plan step's starting altitude and every second's midpoint, as the vehicle's physics do."""
    tic = time.perf_counter()
    step = max(1, int(round(plan.dt)))
    loop = ClosedLoop(params, 1.0, DEFAULT_RATES, chunks=(step, 1))
    n = int(round(plan.t_end - plan.t0))
    times = plan.t0 + np.arange(n, dtype=float)
    x = np.asarray(plan.states[0] if x0 is None else x0, dtype=float)
    xa = np.concatenate([x, plan.controls[0, CONTROL.guidance]])
    sun_cols = np.vstack(list(sun.sample(times)))
    refs = path_references(params, plan, sun, wind)[:, :n]
    horiz = [REFERENCE.index(k) for k in ("x", "y", "psi")]
    no_wind = np.zeros((2, step))
    xs_parts, aux_parts, ref_parts = [], [], []
    phase = np.zeros(n)
    ph = 0.0
    for i in range(0, n, step):
        j = min(i + step, n)
        if i:
            p = plan.states_at(np.array([times[i] + ph]))[0]
            if np.hypot(xa[STATE.x] - p[STATE.x], xa[STATE.y] - p[STATE.y]) > REPHASE_M:
                ph = _nearest_phase(plan, times[i], ph, xa[[STATE.x, STATE.y]])
        r = refs[:, i:j]
        if ph:
            r = r.copy()
            r[horiz] = refs[horiz][:, np.clip(np.arange(i, j) + int(round(ph)), 0, n - 1)]
        phase[i:j] = ph
        w = no_wind[:, : j - i]
        if wind is not None and not wind.calm:
            w = np.vstack(wind.at(np.full(j - i, xa[STATE.h]), times[i:j] + 0.5))
        xs, aux = loop.track(xa, r, sun_cols[:, i:j], w)
        xs_parts.append(xs)
        aux_parts.append(aux)
        ref_parts.append(r[horiz[:2]])
        xa = xs[:, -1]
    xs_all = np.hstack(xs_parts)
    states = np.vstack([x, xs_all[AUGMENTED.state].T])
    return Resim(
        t=np.append(times, plan.t0 + n),
        states=states,
        aux=np.hstack(aux_parts).T,
        h0=params.limits.h_min,
        mass_g=params.mass * params.atmosphere.g,
        wall_s=time.perf_counter() - tic,
        phase_s=phase,
        ref_xy=np.hstack(ref_parts),
    )

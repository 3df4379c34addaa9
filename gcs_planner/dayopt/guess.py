"""Initial guesses of the day NLP: the state machine's 1 s day sampled at the nodes (the
coarsest grid), a flown day (:class:`DaySeed`: the NMPC's closed-loop day on the truth, or a
recording) sampled at the nodes, and a coarser solution interpolated onto a finer grid.

Both give (N, nb) physical blocks in the NMPC's layout (:mod:`gcs_planner.nmpc.problem`),
heading unwrapped, slacks filled from the controls and positions (:func:`fill_slacks`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

import numpy as np

from gcs_planner.errors import InputError
from gcs_planner.nmpc.problem import BLOCK_EXTRA, BLOCK_U, BLOCK_X, NmpcProblem
from gcs_planner.nmpc.transcription import Transcription
from gcs_planner.nmpc.warmstart import fill_slacks
from sitl_aircraft.layout import CONTROL, STATE
from sitl_aircraft.mission import Station
from sitl_aircraft.params import AircraftParams
from sitl_aircraft.sun import SunTable
from sitl_aircraft.trim import TrimSolver, TrimTable

__all__ = ["DaySeed", "SeedError", "baseline_guess", "interpolate_guess", "recording_seed", "seed_guess", "SeedFlyer"]


def _blocks(
    problem: NmpcProblem, tr: Transcription, states: np.ndarray, controls: np.ndarray, u_prev: np.ndarray
) -> np.ndarray:
    """Blocks from node states (N+1, 7) and controls (N, 4); the battery power from the states."""
    n = controls.shape[0]
    lbx, ubx = problem.state_bounds()
    lbu, ubu = problem.control_bounds()
    xs = states.copy()
    xs[1:] = np.clip(xs[1:], lbx, ubx)
    w = np.zeros((n, BLOCK_EXTRA + tr.n_extra))
    u = np.clip(controls, lbu, ubu)
    u[:, CONTROL.P_battery] = np.clip(
        np.diff(xs[:, STATE.E]) / problem.dt, lbu[CONTROL.P_battery], ubu[CONTROL.P_battery]
    )
    w[:, BLOCK_U] = u
    w[:, BLOCK_X] = xs[1:]
    if tr.n_extra:
        for k in range(n):
            w[k, BLOCK_EXTRA:] = tr.guess_extra(xs[k], xs[k + 1])
    fill_slacks(problem, w, u_prev)
    return w


def baseline_guess(
    params: AircraftParams,
    station: Station,
    problem: NmpcProblem,
    tr: Transcription,
    t0: float,
    x0: np.ndarray,
    n: int,
    sun: SunTable,
    u_prev: np.ndarray,
    kind: str = "state-machine",
) -> np.ndarray:
    """The baseline (``state-machine`` or ``orbit``) flown at 1 s from the dawn orbit for the
    span, its states at the nodes; controls: the trim of its stage (level, climb, glide) at each
    node's altitude (:class:`~sitl_aircraft.trim.TrimTable`).  The baseline starts in the dawn
    orbit; from another state the guess is shifted to start at ``x0`` (battery and altitude
    offsets kept, clipped to the bounds)."""
    from gcs_planner.planners.baselines import DEFAULT_CLIMB_DEG, fly_baseline

    dt = problem.dt
    hours = n * dt / 3600.0
    res = fly_baseline(params, None, kind, hours=hours + 30.0 / 3600.0, t_start=t0, sun=sun, station=station)
    tn = t0 + dt * np.arange(n + 1)
    st = np.empty((n + 1, len(STATE)))
    for j in range(len(STATE)):
        col = res.states[:, j]
        if j == STATE.psi:
            col = np.unwrap(col)
        st[:, j] = np.interp(tn, res.t, col)
    # start at x0 (a recorded state): offset the whole guess by the difference at node 0
    d = np.asarray(x0, float) - st[0]
    st[:, STATE.psi] += d[STATE.psi]
    st[:, STATE.E] += d[STATE.E]
    st[:, STATE.h] += d[STATE.h] * np.exp(-(tn - t0) / 3600.0)
    st[0] = x0
    table = TrimTable.compute(TrimSolver(params), math.radians(DEFAULT_CLIMB_DEG), radius=station.radius)
    ctrl = np.zeros((n, 4))
    for k in range(n):
        h, gam = st[k + 1, STATE.h], st[k + 1, STATE.gamma]
        kind_k = "climb" if gam > 1e-3 else ("glide" if gam < -1e-3 else "level")
        _, T, a, b, _, _ = table.at(kind_k, h)
        ctrl[k, :3] = (T, a, b)
    return _blocks(problem, tr, st, ctrl, u_prev)


def interpolate_guess(
    coarse_t: np.ndarray,
    coarse_states: np.ndarray,
    coarse_controls: np.ndarray,
    problem: NmpcProblem,
    tr: Transcription,
    t0: float,
    n: int,
    u_prev: np.ndarray,
) -> np.ndarray:
    """A coarser solution (node times, states (Nc+1, 7), controls (Nc, 4)) on the finer grid of
    ``problem.dt``: states linear between the coarse nodes (heading unwrapped), controls linear
    between the coarse steps' midpoints (held at the ends)."""
    tn = t0 + problem.dt * np.arange(n + 1)
    st = np.empty((n + 1, len(STATE)))
    for j in range(len(STATE)):
        col = coarse_states[:, j]
        if j == STATE.psi:
            col = np.unwrap(col)
        st[:, j] = np.interp(tn, coarse_t, col)
    tm = 0.5 * (coarse_t[:-1] + coarse_t[1:])
    tc = 0.5 * (tn[:-1] + tn[1:])
    ctrl = np.column_stack([np.interp(tc, tm, coarse_controls[:, j]) for j in range(coarse_controls.shape[1])])
    return _blocks(problem, tr, st, ctrl, u_prev)


class SeedError(InputError, ValueError):
    """A flown day that cannot seed the span (too short, not finite, unreadable)."""


@dataclass(frozen=True)
class DaySeed:
    """A flown day as a guess: UNIX ``t`` (n+1,) s, ``states`` (n+1, 7) in the
    :data:`~sitl_aircraft.layout.STATE` order, and the controls flown from each ``t[i]`` to
    ``t[i+1]``, ``controls`` (n, 3): thrust N, alpha rad, bank rad (the model's inputs, Sec. II.A);
    ``source`` says where it came from; ``seed_s`` the wall time it took to get, s."""

    t: np.ndarray
    states: np.ndarray
    controls: np.ndarray
    source: str
    seed_s: float = 0.0


class SeedFlyer(Protocol):
    """Flies the NMPC in its planner loop on the truth for ``hours`` from the state ``x0`` (SI)
    at UNIX ``t0``, with the aircraft ``params`` on ``station`` and the NMPC's ``transcription``
    (None: its configured one): the flown day as a :class:`DaySeed` (its 1 s truth states and
    the thrust produced, alpha and bank commanded).  A run provides it
    (:func:`gcs_planner.runs.standalone.nmpc_seed`): the day optimizer never imports the loop."""

    def __call__(
        self,
        params: AircraftParams,
        station: Station,
        t0: float,
        hours: float,
        x0: np.ndarray,
        transcription: str | None = None,
    ) -> DaySeed: ...


def recording_seed(path: Path) -> DaySeed:
    """The states of a recording (``/telemetry/state``: position, airspeed, angles, battery,
    thrust produced, alpha and bank) as a seed."""
    import time

    from gcs_planner.log.flight import load_flight

    tic = time.perf_counter()
    fl = load_flight(path, error=SeedError)
    s = fl.states
    st = np.column_stack([s[k] for k in STATE.names]).astype(float)
    ctrl = np.column_stack([s["thrust"], s["alpha"], s["bank"]]).astype(float)[:-1]
    return DaySeed(
        t=np.asarray(s["t"], float),
        states=st,
        controls=ctrl,
        source=f"recording {path}",
        seed_s=time.perf_counter() - tic,
    )


def seed_guess(
    seed: DaySeed, problem: NmpcProblem, tr: Transcription, t0: float, n: int, u_prev: np.ndarray
) -> np.ndarray:
    """``seed`` sampled on the grid of ``n`` steps of ``problem.dt`` from UNIX ``t0`` (states
    at the nodes, controls between the samples' midpoints, :func:`interpolate_guess`)."""
    t_end = t0 + n * problem.dt
    t = np.asarray(seed.t, float)
    if t.size < 2 or not (np.all(np.isfinite(seed.states)) and np.all(np.isfinite(seed.controls))):
        raise SeedError(f"the seed ({seed.source}) has fewer than two samples or values that are not finite")
    if t[0] > t0 + 1.0 or t[-1] < t_end - 60.0:
        raise SeedError(
            f"the seed ({seed.source}) spans {(t[0] - t0) / 3600:.3f} h to {(t[-1] - t0) / 3600:.3f} h "
            f"from the start, not the whole 0 to {(t_end - t0) / 3600:.3f} h"
        )
    ctrl = np.column_stack([seed.controls, np.zeros(seed.controls.shape[0])])
    return interpolate_guess(t, seed.states, ctrl, problem, tr, t0, n, u_prev)

"""The wind an aircraft can hold its station in, and what holding it costs.

An aircraft holds its place over the ground in a wind by flying into it: facing the wind at an
airspeed equal to the wind speed it stands still over the ground, and any airspeed above that
lets it make its way back upwind to the centre after each turn.  The strongest wind it can
hold against at altitude ``h`` is therefore its fastest steady straight level flight there
(:attr:`HoldEnvelope.v_max`), bounded by the aircraft model's own limits (the smallest angle
of attack of the fits, the thrust limit: the trim of :class:`sitl_aircraft.trim.TrimSolver`);
in a stronger wind it is carried downwind at the difference and leaves any station, its hard
radius first.  The station cannot be held at all once the wind at *every* allowed altitude
(h_min to h_max) is above that speed (:meth:`HoldEnvelope.excess` > 0): no choice of flight
level helps then.

What it costs: in a wind weaker than the slowest straight flight the aircraft orbits as in
calm air (its airspeed, hence its power, is the orbit's; only the bank varies round the
circle); in a stronger one it flies into the wind at the wind's speed, and the power required
is that of straight level flight at that airspeed (:meth:`HoldEnvelope.power`), at most at
:attr:`HoldEnvelope.v_max`.

Units: SI (m, m/s, W, UNIX s).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache
from typing import Any

import numpy as np

from .params import AircraftParams
from .trim import MAX_RADIUS_M, TrimError, TrimSolver

__all__ = ["HoldEnvelope", "hold_envelope", "N_ALTITUDES", "N_SPEEDS"]

#: Altitudes of the envelope from h_min to h_max (about every 500 m for the published aircraft).
N_ALTITUDES = 13
#: Airspeeds tabulated between the slowest and the fastest straight level flight at each altitude.
N_SPEEDS = 10
#: Resolution of the fastest airspeed, m/s.
V_TOL = 0.05


@dataclass(frozen=True)
class HoldEnvelope:
    """Straight level flight of one aircraft by altitude: ``h`` (n,) m from h_min to h_max,
    ``v_min`` and ``v_max`` (n,) the slowest (its minimum power) and the fastest airspeed,
    m/s, and ``p_grid`` (n, N_SPEEDS) W required at ``v_grid`` (n, N_SPEEDS) m/s from v_min to
    v_max."""

    h: np.ndarray
    v_min: np.ndarray
    v_max: np.ndarray
    v_grid: np.ndarray
    p_grid: np.ndarray

    def _row(self, h: Any) -> tuple[np.ndarray, np.ndarray]:
        f = np.clip(np.interp(np.asarray(h, dtype=float), self.h, np.arange(self.h.size, dtype=float)), 0.0, self.h.size - 1.000001)
        i = f.astype(int)
        return i, f - i

    def v_max_at(self, h: Any) -> np.ndarray:
        """The fastest straight level airspeed at altitudes ``h`` (m), m/s (linear in h, clamped)."""
        return np.interp(np.asarray(h, dtype=float), self.h, self.v_max)

    def power(self, h: Any, v: Any) -> np.ndarray:
        """Power required (W) in straight level flight at altitudes ``h`` (m) and airspeeds
        ``v`` (m/s), clamped to [v_min, v_max] there; bilinear in (altitude, the airspeed's
        fraction of the range)."""
        hh, vv = np.broadcast_arrays(np.asarray(h, dtype=float), np.asarray(v, dtype=float))
        i, w = self._row(hh)
        out = np.zeros(hh.shape)
        grid = np.linspace(0.0, 1.0, self.v_grid.shape[1])
        for j, wj in ((i, 1.0 - w), (i + 1, w)):
            lo, hi = self.v_min[j], self.v_max[j]
            frac = np.clip((vv - lo) / np.maximum(hi - lo, 1e-9), 0.0, 1.0)
            k = np.minimum((frac * (grid.size - 1)).astype(int), grid.size - 2)
            u = frac * (grid.size - 1) - k
            p = self.p_grid[j, k] * (1.0 - u) + self.p_grid[j, k + 1] * u
            out = out + wj * p
        return out

    def excess(self, speed: Any) -> np.ndarray:
        """How much the wind exceeds what the aircraft can hold at the best altitude, m/s:
        ``speed`` (..., n) the wind speed at the envelope's altitudes ``h``; the minimum over
        them of speed - v_max.  Positive: the station cannot be held at any allowed altitude."""
        return np.min(np.asarray(speed, dtype=float) - self.v_max, axis=-1)

    def describe_excess(self, speed: np.ndarray) -> str:
        """One line on why a wind of ``speed`` (n,) m/s at the envelope's altitudes cannot be held."""
        j = int(np.argmin(speed - self.v_max))
        return (f"the wind at every altitude from {self.h[0]:.0f} to {self.h[-1]:.0f} m is stronger than the aircraft can fly "
                f"against (least: {speed[j]:.1f} m/s at {self.h[j]:.0f} m, where it flies at most {self.v_max[j]:.1f} m/s)")


def _fastest(solver: TrimSolver, h: float, v_lo: float) -> float:
    """The fastest straight level airspeed at ``h`` (m) above ``v_lo`` (m/s, which flies), by bisection."""
    lo, hi = v_lo, 100.0  # the trim's own airspeed bound
    try:
        solver.solve(h, MAX_RADIUS_M, V=hi)
        return hi
    except TrimError:
        pass
    while hi - lo > V_TOL:
        mid = 0.5 * (lo + hi)
        try:
            solver.solve(h, MAX_RADIUS_M, V=mid)
            lo = mid
        except TrimError:
            hi = mid
    return lo


@lru_cache(maxsize=16)
def hold_envelope(params: AircraftParams) -> HoldEnvelope:
    """The :class:`HoldEnvelope` of an aircraft (cached: about 0.5 s to build).
    :class:`~sitl_aircraft.trim.TrimError` when it has no level flight at some allowed altitude."""
    solver = TrimSolver(params)
    lim = params.limits
    hs = np.linspace(lim.h_min, lim.h_max, N_ALTITUDES) if lim.h_max > lim.h_min else np.array([lim.h_min, lim.h_min + 1.0])
    v_min, v_max, grid, power = [], [], [], []
    for h in hs:
        slow = solver.solve(float(h), MAX_RADIUS_M)
        fast = _fastest(solver, float(h), slow.V)
        vs = np.linspace(slow.V, fast, N_SPEEDS)
        ps, guess = [], slow
        for v in vs:
            try:
                guess = solver.solve(float(h), MAX_RADIUS_M, V=float(v), guess=guess)
                ps.append(guess.power)
            except TrimError:  # the bisection's last speed flew: repeat the neighbour
                ps.append(ps[-1] if ps else slow.power)
        v_min.append(slow.V)
        v_max.append(fast)
        grid.append(vs)
        power.append(ps)
    if not all(math.isfinite(v) for v in v_max):
        raise TrimError(f"no straight level flight of {params.name} over its altitude band")
    return HoldEnvelope(h=hs, v_min=np.array(v_min), v_max=np.array(v_max), v_grid=np.array(grid), p_grid=np.array(power))

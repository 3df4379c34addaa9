"""The wind an aircraft can hold its station in, and what holding it costs.

Two ways keep an aircraft over its station in a wind (both within the hard radius ``R``):

* turning: circles (or, once the circle's downwind side needs more bank than the limit, loops
  with an upwind leg between them) at the slowest straight level airspeed ``v_min``.  Each
  full turn, of air radius v_min^2 / (g tan(bank_max)), lasts 2 pi v_min / (g tan(bank_max))
  and the wind carries the aircraft w times that downwind; the upwind leg (v_min > w) gains
  it back.  The excursion stays within the station's diameter 2 R while
  w <= g R tan(bank_max) / (pi v_min) (:meth:`HoldEnvelope.w_turn`);
* facing the wind: at an airspeed equal to the wind speed the aircraft stands still over the
  ground, from ``v_min`` up to its fastest straight level flight ``v_max``.

``v_min`` and ``v_max`` (:class:`HoldEnvelope`) are the trim's (:class:`sitl_aircraft.trim.TrimSolver`:
the minimum power, and the highest speed within the aircraft model's limits: the smallest angle
of attack of the fits, the thrust limit), by altitude from h_min to h_max.  A wind between
the two ways (w_turn < w < v_min), or above v_max, cannot be held at that altitude; above v_max
it carries the aircraft away at the difference.  The station cannot be held at all once the
wind at *every* allowed altitude is one of those (:meth:`HoldEnvelope.excess` > 0): no flight
level helps then.

What it costs: turning, the power of the calm orbit (the airspeed is the orbit's; only the bank
varies round the circle); facing the wind, that of straight level flight at the wind's speed
(:meth:`HoldEnvelope.power`), at most at ``v_max``.

Units: SI (m, m/s, W, rad).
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
    turn_rate_g: float = 0.0  # g tan(bank_max), m/s^2: the sharpest level turn's lateral acceleration

    def _row(self, h: Any) -> tuple[np.ndarray, np.ndarray]:
        f = np.clip(
            np.interp(np.asarray(h, dtype=float), self.h, np.arange(self.h.size, dtype=float)),
            0.0,
            self.h.size - 1.000001,
        )
        i = f.astype(int)
        return i, f - i

    def v_min_at(self, h: Any) -> np.ndarray:
        """The slowest (minimum-power) straight level airspeed at altitudes ``h`` (m), m/s."""
        return np.interp(np.asarray(h, dtype=float), self.h, self.v_min)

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

    def w_turn(self, radius_hard: float) -> np.ndarray:
        """The strongest wind (n,) m/s the aircraft holds by turning within a hard radius of
        ``radius_hard`` m at each of the envelope's altitudes (the module docstring)."""
        return self.turn_rate_g * float(radius_hard) / (math.pi * self.v_min)

    def shortfall(self, speed: Any, radius_hard: float) -> np.ndarray:
        """By how much (m/s, (..., n)) a wind of ``speed`` (..., n) at the envelope's altitudes
        is outside both ways of holding the station there (<= 0: held, turning or facing it)."""
        w = np.asarray(speed, dtype=float)
        turning = w - self.w_turn(radius_hard)
        facing = np.maximum(self.v_min - w, w - self.v_max)
        return np.minimum(turning, facing)

    def excess(self, speed: Any, radius_hard: float) -> np.ndarray:
        """The shortfall at the best altitude, m/s (:meth:`shortfall`'s minimum over the
        altitudes ``h``): positive, the station cannot be held at any allowed altitude."""
        return np.min(self.shortfall(speed, radius_hard), axis=-1)

    def describe_excess(self, speed: np.ndarray, radius_hard: float) -> str:
        """One line on why a wind of ``speed`` (n,) m/s at the envelope's altitudes cannot be held."""
        j = int(np.argmin(self.shortfall(speed, radius_hard)))
        return (
            f"the wind at every altitude from {self.h[0]:.0f} to {self.h[-1]:.0f} m is more than the aircraft can hold "
            f"within the hard radius {radius_hard:.0f} m (nearest: {speed[j]:.1f} m/s at {self.h[j]:.0f} m, where it "
            f"holds up to {self.w_turn(radius_hard)[j]:.1f} m/s turning or {self.v_min[j]:.1f}-{self.v_max[j]:.1f} "
            f"m/s facing the wind)"
        )


def _fastest(solver: TrimSolver, h: float, v_lo: float) -> float:
    """The fastest straight level airspeed at ``h`` (m) above ``v_lo`` (m/s, which flies), by bisection."""
    lo, hi = v_lo, solver.speed_range()[1]  # the trim's own airspeed bound, within the aircraft's airspeed range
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
    """The :class:`HoldEnvelope` of an aircraft (cached: some 300 trim solves).
    :class:`~sitl_aircraft.trim.TrimError` when it has no level flight at some allowed altitude."""
    solver = TrimSolver(params)
    lim = params.limits
    hs = (
        np.linspace(lim.h_min, lim.h_max, N_ALTITUDES)
        if lim.h_max > lim.h_min
        else np.array([lim.h_min, lim.h_min + 1.0])
    )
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
    return HoldEnvelope(
        h=hs,
        v_min=np.array(v_min),
        v_max=np.array(v_max),
        v_grid=np.array(grid),
        p_grid=np.array(power),
        turn_rate_g=params.atmosphere.g * math.tan(lim.bank_max),
    )

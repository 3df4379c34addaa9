"""Steady turning flight (trim) and the minimum-power orbit, paper eq. (28).

One small NLP, built once per parameter set with CasADi and solved with IPOPT:

    minimise   P_N(T, alpha, V, h)                      (eq. 22)
    over       V, T, alpha, phi, gamma
    subject to V_dot = 0, gamma_dot = 0                 (eqs. 4, 5)
               psi_dot R = V cos(gamma)                 (steady circle of ground radius R)

Any of V, T, gamma can be fixed (bounds lb = ub), which gives the three trims the state
machine needs: the minimum-power level orbit (V, T free, gamma = 0), the climb at a given
flight-path angle and speed, and the shallowest zero-thrust glide at a given speed (T fixed at
its minimum, gamma free).  The paper solved eq. (28) with SciPy root finding inside SLSQP;
the solution is the same.

This lives with the vehicle because its autopilot needs the orbit (LOITER, the failsafe);
the ground station uses it for the baselines.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from . import disk_cache
from .model import aero, atmosphere, dynamics, propulsion
from .params import AircraftParams, ConfigError

__all__ = ["Trim", "TrimError", "StationRadiusError", "TrimSolver", "TrimTable", "initial_state", "MAX_RADIUS_M"]

#: The largest ground radius searched for a steady orbit, m (a station's own upper limit).
MAX_RADIUS_M = 1e6
#: The airspeeds a free-speed trim is searched in, m/s.
SPEED_SEARCH_MPS = (5.0, 100.0)


class TrimError(RuntimeError):
    """No steady flight exists for the requested condition (or IPOPT failed to find it)."""


class StationRadiusError(TrimError, ConfigError):
    """A station circle too tight to be flown as a steady level orbit at h_min (the bank limit
    holds the turn): a configuration error whose message names the smallest radius that can be."""


@dataclass(frozen=True)
class Trim:
    """A steady-turn trim point; SI units (N, rad, m/s, W, kg/m^3)."""

    h: float
    radius: float
    V: float
    thrust: float
    alpha: float
    bank: float
    gamma: float
    power: float
    reynolds: float
    rho: float
    CL: float
    CD: float

    def as_dict(self) -> dict[str, float]:
        """Fields with units in the key, as printed by ``gcs-planner trim --json``."""
        d = asdict(self)
        return {
            "h_m": d["h"],
            "radius_m": d["radius"],
            "V_mps": d["V"],
            "thrust_N": d["thrust"],
            "alpha_rad": d["alpha"],
            "alpha_deg": math.degrees(d["alpha"]),
            "bank_rad": d["bank"],
            "bank_deg": math.degrees(d["bank"]),
            "gamma_rad": d["gamma"],
            "power_W": d["power"],
            "reynolds": d["reynolds"],
            "rho_kgpm3": d["rho"],
            "CL": d["CL"],
            "CD": d["CD"],
        }


class TrimSolver:
    """Trim NLP built once for a parameter set; :meth:`solve` re-solves it for (h, R, fixes)."""

    def __init__(self, p: AircraftParams) -> None:
        import casadi as ca

        self.p = p
        self._mu = atmosphere.viscosity(p.atmosphere, p.aero)
        w = ca.SX.sym("w", 5)  # V, T, alpha, phi, gamma  (scaled below)
        par = ca.SX.sym("par", 2)  # h, R
        self._scale = np.array([30.0, 100.0, 0.1, 0.05, 0.05])
        v, t, a, phi, gam = (w[i] * self._scale[i] for i in range(5))
        h, r = par[0], par[1]
        rates = dynamics.flight_rates(h, v, gam, 0.0, t, a, phi, p, self._mu)
        rho = atmosphere.density(h, p.atmosphere)
        pn = propulsion.power_required(t, v, rho, p.propulsion)
        g = ca.vertcat(rates.v_dot, rates.gamma_dot, rates.psi_dot * r - v * ca.cos(gam))
        nlp = {"x": w, "p": par, "f": pn / 1000.0, "g": g}
        opts = {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes", "ipopt.tol": 1e-12}
        self._solver = ca.nlpsol("trim", "ipopt", nlp, opts)

    def solve(
        self,
        h: float,
        radius: float,
        *,
        V: float | None = None,
        thrust: float | None = None,
        gamma: float | None = 0.0,
        guess: Trim | None = None,
    ) -> Trim:
        """Minimum-power steady circle of ground radius ``radius`` (m) at altitude ``h`` (m).

        ``V``, ``thrust`` and ``gamma`` fix those quantities when given (``gamma=None`` frees
        the flight-path angle).  Bank and alpha are bounded by the flight envelope, a free
        airspeed by :meth:`speed_range`.
        """
        lim = self.p.limits
        v_lo, v_hi = self.speed_range()
        lb = [v_lo, lim.thrust_min, lim.alpha_min, -lim.bank_max, -lim.gamma_max]
        ub = [v_hi, lim.thrust_max, lim.alpha_max, lim.bank_max, lim.gamma_max]
        for i, fixed in ((0, V), (1, thrust), (4, gamma)):
            if fixed is not None:
                lb[i] = ub[i] = fixed
        x0 = [guess.V, guess.thrust, guess.alpha, guess.bank, guess.gamma] if guess else [33.0, 75.0, 0.07, 0.036, 0.0]
        x0 = [min(max(x, lo), hi) for x, lo, hi in zip(x0, lb, ub)]
        s = self._scale
        res = self._solver(x0=np.array(x0) / s, lbx=np.array(lb) / s, ubx=np.array(ub) / s, lbg=0, ubg=0, p=[h, radius])
        if not self._solver.stats()["success"]:
            raise TrimError(
                f"no steady flight at h = {h:.0f} m, R = {radius:.0f} m"
                f" (V={V}, T={thrust}, gamma={gamma}): {self._solver.stats()['return_status']}"
            )
        v, t, a, phi, gam = (float(x) for x in np.asarray(res["x"]).ravel() * s)
        rho = float(atmosphere.density(h, self.p.atmosphere))
        re = float(aero.reynolds(rho, v, self._mu, self.p.aero))
        return Trim(
            h=h,
            radius=radius,
            V=v,
            thrust=t,
            alpha=a,
            bank=phi,
            gamma=gam,
            power=float(propulsion.power_required(t, v, rho, self.p.propulsion)),
            reynolds=re,
            rho=rho,
            CL=float(aero.lift_coefficient(a, re, self.p.aero)),
            CD=float(aero.drag_coefficient(a, re, self.p.aero)),
        )

    def min_power_orbit(self, h: float | None = None, radius: float | None = None) -> Trim:
        """The minimum-power level orbit, eq. (28); defaults: h_min and the station radius."""
        lim = self.p.limits
        return self.solve(lim.h_min if h is None else h, lim.station_radius if radius is None else radius)

    def _has_orbit(self, h: float, radius: float) -> bool:
        try:
            self.solve(h, radius)
        except TrimError:
            return False
        return True

    def smallest_radius(self, h: float | None = None, tol: float = 0.5) -> float:
        """The smallest ground radius (m) of a steady level orbit at altitude ``h`` (m; default
        h_min), found by bisecting the trim over the radius to within ``tol`` (m) and rounded up
        to the metre (so the radius returned has an orbit).  About V^2 / (g tan(bank_max)) at the
        slowest speed the wing holds level (the bank limit binds, not the thrust).  TrimError
        when no radius up to :data:`MAX_RADIUS_M` has one (no level flight at that altitude)."""
        h = self.p.limits.h_min if h is None else float(h)
        lo, hi = 10.0, 1000.0
        if self._has_orbit(h, lo):
            return lo
        while not self._has_orbit(h, hi):
            lo, hi = hi, 2.0 * hi
            if hi > MAX_RADIUS_M:
                raise TrimError(
                    f"no steady level flight of {self.p.name} at h = {h:.0f} m at any radius up to "
                    f"{MAX_RADIUS_M / 1e3:.0f} km"
                )
        while hi - lo > tol:
            mid = 0.5 * (lo + hi)
            lo, hi = (lo, mid) if self._has_orbit(h, mid) else (mid, hi)
        r = float(math.ceil(hi))
        return r if self._has_orbit(h, r) else hi

    def speed_range(self) -> tuple[float, float]:
        """The airspeeds (m/s) a trim with a free speed is sought in: 5 to 100 m/s, within the
        autopilot's airspeed range (``limits.airspeed_min`` / ``airspeed_max``) where the
        aircraft has one."""
        lim = self.p.limits
        return max(SPEED_SEARCH_MPS[0], lim.airspeed_min), min(
            SPEED_SEARCH_MPS[1], lim.airspeed_max or SPEED_SEARCH_MPS[1]
        )

    def station_orbit(self, radius: float | None = None) -> Trim:
        """The minimum-power level orbit at h_min on a station of ``radius`` (m; default the
        aircraft's): what the vehicle starts on and the orbit baseline flies.
        :class:`StationRadiusError` when the circle is too tight for a steady orbit there,
        naming the smallest radius that has one (and the one the state machine's climb to h_max
        needs in full)."""
        lim = self.p.limits
        r = lim.station_radius if radius is None else float(radius)
        try:
            return self.min_power_orbit(radius=r)
        except TrimError:
            r_min = self.smallest_radius(lim.h_min)  # TrimError (no level flight at all) propagates
            if r >= r_min:
                raise
            r_top = self.smallest_radius(lim.h_max)
            raise StationRadiusError(
                f"station radius {r:g} m is too tight for {self.p.name}: no steady orbit at h_min = {lim.h_min:.0f} m "
                f"within its bank limit of {lim.bank_max_deg:g} deg; the smallest radius there is {r_min:.0f} m "
                f"({r_top:.0f} m for the state machine to climb to h_max = {lim.h_max:.0f} m)"
            ) from None


@dataclass(frozen=True)
class TrimTable:
    """Trims tabulated over altitude and interpolated linearly (the state machine's schedule).

    ``level``: minimum-power level orbit; ``climb``: the same speed climbing at ``climb_gamma``;
    ``glide``: the same speed with minimum thrust and the shallowest steady descent.
    Each array row is (V, T, alpha, bank, gamma, power).

    The table runs from h_min up to h_max, or up to the highest altitude (to a few metres)
    where the station's circle can still be flown steadily (:attr:`ceiling`): the air thins
    with height, the slowest level speed rises and a tight circle would need more bank than
    the limit allows (a circle flown at h_min only: its one row, twice).  A station too tight
    even at h_min is a :class:`StationRadiusError`.
    """

    h: np.ndarray
    level: np.ndarray
    climb: np.ndarray
    glide: np.ndarray
    climb_gamma: float

    #: The altitude resolution of the ceiling, m.
    CEILING_TOL_M = 5.0

    @property
    def ceiling(self) -> float:
        """The table's top, m: h_max, or lower where the station's circle stops being flyable."""
        return float(self.h[-1])

    @classmethod
    def compute(
        cls, solver: TrimSolver, climb_gamma: float, radius: float | None = None, step: float = 250.0
    ) -> "TrimTable":
        """Rows every ``step`` m from h_min to h_max (or the ceiling) on a circle of ``radius``
        (m; default the aircraft's station radius), climbing at ``climb_gamma`` (rad); kept on
        disk and read back (:mod:`sitl_aircraft.disk_cache`: some 75 IPOPT trims, 0.3-1 s)."""
        lim = solver.p.limits
        r = lim.station_radius if radius is None else radius
        path = _table_file(solver.p, climb_gamma, r, step)
        kept = disk_cache.read_arrays(path, ("h", "level", "climb", "glide"))
        if kept is not None and kept["h"].ndim == 1 and kept["h"].size >= 2:
            rows = {k: kept[k] for k in ("level", "climb", "glide")}
            if all(a.shape == (kept["h"].size, 6) for a in rows.values()):
                return cls(h=kept["h"], climb_gamma=climb_gamma, **rows)
        table = cls._compute(solver, climb_gamma, r, step)
        disk_cache.write_arrays(path, {"h": table.h, "level": table.level, "climb": table.climb, "glide": table.glide})
        return table

    @classmethod
    def _compute(cls, solver: TrimSolver, climb_gamma: float, r: float, step: float) -> "TrimTable":
        lim = solver.p.limits
        hs = np.append(np.arange(lim.h_min, lim.h_max, step), lim.h_max)

        def row(h: float, guess: Trim | None) -> tuple[Trim, Trim, Trim]:
            lv = solver.solve(h, r, guess=guess)
            cl = solver.solve(h, r, V=lv.V, gamma=climb_gamma, guess=lv)
            gl = solver.solve(h, r, V=lv.V, thrust=lim.thrust_min, gamma=None, guess=lv)
            return lv, cl, gl

        solver.station_orbit(r)  # a circle too tight at h_min: the error names the smallest radius
        done: list[tuple[float, tuple[Trim, Trim, Trim]]] = []
        for h in hs:
            try:
                done.append((float(h), row(float(h), done[-1][1][0] if done else None)))
            except TrimError:
                if not done:
                    raise
                lo, hi = done[-1][0], float(h)  # the circle flies at lo, not at hi: the ceiling is between
                top = None
                while hi - lo > cls.CEILING_TOL_M:
                    mid = 0.5 * (lo + hi)
                    try:
                        top = (mid, row(mid, done[-1][1][0]))
                        lo = mid
                    except TrimError:
                        hi = mid
                if top is not None and top[0] == lo:
                    done.append(top)
                break
        if len(done) == 1:  # a circle flown at h_min only: its row twice (a table interpolates between two rows)
            done.append(done[0])
        rows = {
            key: np.array(
                [(t.V, t.thrust, t.alpha, t.bank, t.gamma, t.power) for _, trims in done for t in trims[i : i + 1]]
            )
            for i, key in enumerate(("level", "climb", "glide"))
        }
        return cls(h=np.array([h for h, _ in done]), climb_gamma=climb_gamma, **rows)

    def at(self, kind: str, h: float) -> tuple[float, float, float, float, float, float]:
        """(V, T, alpha, bank, gamma, power) of ``kind`` at altitude ``h`` (clamped to the table)."""
        tab = getattr(self, kind)
        return tuple(float(np.interp(h, self.h, tab[:, j])) for j in range(tab.shape[1]))  # type: ignore[return-value]


def initial_state(p: AircraftParams, trim_solver: TrimSolver | None = None) -> np.ndarray:
    """Dawn state (Table 10): the minimum-power orbit at h_min, west of the centre heading
    north (clockwise circle), battery at its initial state of charge.
    (x, y, h, V, gamma, psi, E) in SI.  Used by the SITL and the baselines."""
    tr = (trim_solver or TrimSolver(p)).min_power_orbit()
    return np.array([0.0, -tr.radius, tr.h, tr.V, 0.0, 0.0, p.battery.initial_energy])


def _table_file(p: AircraftParams, climb_gamma: float, radius: float, step: float) -> Path | None:
    """The kept :class:`TrimTable` of these inputs: the aircraft's every value, CasADi's version
    and the source of the model and of this module."""
    if disk_cache.cache_dir() is None:
        return None
    import casadi as ca

    here = Path(__file__).resolve().parent
    code = disk_cache.source_digest([Path(__file__).resolve(), here / "params.py", *(here / "model").glob("*.py")])
    key = (repr(p), float(climb_gamma), float(radius), float(step), ca.__version__, code)
    return disk_cache.cache_file("trim", key)

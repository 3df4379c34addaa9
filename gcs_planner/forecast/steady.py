"""The baselines flown as a sequence of steady orbits: fast, vectorised over cases.

Both baselines (paper Sec. II.C/II.D) always fly a steady circle on the station: a trim of
:class:`sitl_aircraft.trim.TrimTable` (level, climbing at a fixed flight-path angle, or the
zero-thrust glide) at the current altitude.  Over such a stretch the flight states are known
without integrating the ~14 s phugoid, and only the battery and the altitude change slowly.
This module steps them with a long step ``dt`` (default 30 s):

* altitude: h += V sin(gamma) dt, clamped to the climb's end (h_max) and the glide's
  level-off;
* battery (eqs. 23-24): the solar power of eqs. (14)-(16) is averaged over the orbit's
  heading (``n_phase`` headings equally spaced around the circle, the aircraft's attitude of
  the trim), each heading's battery power clipped to the charge and discharge limits
  separately; the energy is clipped at capacity (the surplus is curtailed) but not at zero:
  a negative battery energy is the shortfall, the energy a battery would have needed to keep
  flying the same way (an empty battery of the truth model would make the aircraft glide).  The solar
  and power functions are the aircraft model's own (:mod:`sitl_aircraft.model.dynamics`).
* stages: the state machine's rule (:mod:`gcs_planner.planners.stages`) at every step.

What it leaves out: the autopilot's transients (the first minute from a state off the
circle, the pitch-over at a stage change) and the heading's phase around the orbit at a given
instant.  Against the 1 s RK4 truth-model baseline the end-of-day battery agrees within the
figures that tests/test_forecast.py asserts and the benchmark prints (docs/design.md,
"Forecast").

Every quantity is an array over cases (one date, site and start per case), so a year of days
at several latitudes is one numpy computation per aircraft.
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass
from functools import lru_cache
from typing import Any

import numpy as np

from gcs_planner.planners.stages import LEVEL_OFF_M, StageRule, next_stage
from sitl_aircraft.mission import Station
from sitl_aircraft.model import dynamics
from sitl_aircraft.params import AircraftParams
from sitl_aircraft.trim import TrimSolver, TrimTable

__all__ = ["SteadyFlyer", "SteadyRun", "WindSteps", "trim_table", "STEADY_DT_S", "N_SUB", "KINDS"]

KINDS = ("orbit", "state-machine", "nmpc")
#: Step of the steady-orbit integration, s.
STEADY_DT_S = 60.0
#: Headings per step at which the solar power is evaluated (each step turns about 37 deg).
N_SUB = 3
#: Track angles round the ground circle at which the solar power is evaluated in a wind.
N_TRACK = 16
#: Steps of one stage :meth:`SteadyFlyer._fly_one` flies ahead at a time (4 h of 60 s steps).
BLOCK_STEPS = 240


@lru_cache(maxsize=16)
def trim_table(params: AircraftParams, climb_gamma: float, radius: float) -> TrimTable:
    """The state machine's trim schedule of an aircraft on a circle of ``radius`` (m), climbing
    at ``climb_gamma`` (rad), up to h_max or the circle's ceiling (cached: about 0.2 s to
    build).  :class:`~sitl_aircraft.trim.StationRadiusError` (a configuration error naming the
    smallest radius) when the circle is too tight at h_min."""
    return TrimTable.compute(TrimSolver(params), climb_gamma, radius=radius)


@dataclass
class SteadyRun:
    """Time series of a batch of cases, arrays (n_cases, n_steps + 1): UNIX ``t`` (s),
    altitude ``h`` (m), battery ``E`` (J; negative: the shortfall), ``stage``; per step (n_cases, n_steps) the mean
    ``p_solar``, ``p_required``, ``p_battery`` and ``p_curtailed`` (W)."""

    t: np.ndarray
    h: np.ndarray
    E: np.ndarray
    stage: np.ndarray
    p_solar: np.ndarray
    p_required: np.ndarray
    p_battery: np.ndarray
    p_curtailed: np.ndarray
    drift: np.ndarray | None = None  # (n_cases, n_steps + 1) m carried downwind (None: calm air)
    wind_excess: np.ndarray | None = None  # (n_cases, n_steps + 1) m/s: WindSteps.excess (None: calm air)

    @classmethod
    def stepped(
        cls,
        t: np.ndarray,
        h: np.ndarray,
        e: np.ndarray,
        stage: np.ndarray,
        powers: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray],
        ws: Any,
    ) -> "SteadyRun":
        """The run of a flyer's arrays: ``powers`` (p_solar, p_required, p_battery,
        p_curtailed), the drift and wind excess of its :class:`WindSteps` ``ws`` (None: calm)."""
        ps, pr, pb, pc = powers
        extra = ws.series() if ws is not None else {}
        return cls(t=t, h=h, E=e, stage=stage, p_solar=ps, p_required=pr, p_battery=pb, p_curtailed=pc, **extra)


class SteadyFlyer:
    """One aircraft flying one baseline as steady orbits, for any number of cases at once.

    ``kind`` is ``orbit`` (the minimum-power level orbit at h_min, Sec. II.C) or
    ``state-machine`` (Sec. II.D, climbing at ``climb_gamma`` rad).
    """

    def __init__(
        self,
        params: AircraftParams,
        kind: str,
        station: Station,
        *,
        climb_gamma: float,
        dt: float = STEADY_DT_S,
        n_sub: int = N_SUB,
    ) -> None:
        if kind not in KINDS:
            raise ValueError(f"unknown baseline {kind!r}; choose one of {', '.join(KINDS)}")
        self.p, self.kind, self.dt = params, kind, float(dt)
        self.table = trim_table(params, float(climb_gamma), float(station.radius))
        self.rule = StageRule.of(params).below(self.table.ceiling)  # a tight circle's table ends below h_max
        self.radius = float(station.radius)
        self.radius_hard = float(station.radius_hard)
        self.wind_steps: WindSteps | None = None  # the wind of the last fly() (None: calm air)
        self._sub = (np.arange(n_sub) + 0.5) / n_sub  # fractions of a step's turn where the sun is evaluated
        tb = self.table
        self._tabs = np.stack([tb.level, tb.climb, tb.glide])
        self._index = np.arange(len(tb.h), dtype=float)  # fractional row of an altitude: interp(h, table.h, index)

    def _rows(self, kind: int, h: np.ndarray) -> np.ndarray:
        """Trim rows (n, 6: V, T, alpha, bank, gamma, power) of table ``kind`` (0 level, 1 climb,
        2 glide) at altitudes ``h``, linearly interpolated (clamped to the table)."""
        f = np.minimum(np.interp(h, self.table.h, self._index), len(self._index) - 1.000001)
        i = f.astype(int)
        w = (f - i)[:, None]
        tab = self._tabs[kind]
        return tab[i] * (1.0 - w) + tab[i + 1] * w

    def _reference(self, stage: np.ndarray, h: np.ndarray, h_level: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The trim rows flown in each case's stage and the altitude they are flown at."""
        if self.kind == "orbit":
            return self._orbit_row, self._orbit_h
        h_hold = np.where(stage == 3, h_level, self.p.limits.h_min)
        ref = self._rows(0, h_hold)
        h_fly = h_hold
        for st, kind in ((2, 1), (4, 2)):
            moving = stage == st
            if moving.any():
                ref = np.where(moving[:, None], self._rows(kind, h), ref)
                h_fly = np.where(moving, h, h_fly)
        return ref, h_fly

    def level_surplus(self, t: np.ndarray, h: np.ndarray, psi: np.ndarray, suns: list) -> np.ndarray:
        """Solar power minus the level orbit's power required, W, of each case (n,) at UNIX
        ``t``, altitude ``h`` and heading ``psi`` (the orbit's attitude, n_sub headings over one
        step's turn): positive where the sun carries the level flight."""
        sun = [s.sample(np.array([tt + 0.5 * self.dt])) for s, tt in zip(suns, t)]
        sk = dynamics.SunSample(*(np.stack([getattr(s, f) for s in sun]) for f in dynamics.SunSample._fields))
        v, thrust, alpha, bank, gam, p_req = self._rows(0, np.asarray(h, dtype=float)).T

        def col(a: np.ndarray) -> np.ndarray:
            return a[:, None]

        turn = v * np.cos(gam) / self.radius * self.dt
        pw = dynamics.powers(
            col(h), col(v), col(gam), col(psi) + col(turn) * self._sub, col(thrust), col(alpha), col(bank), sk, self.p
        )
        return pw.solar.mean(axis=1) - p_req

    def fly(
        self,
        t0: np.ndarray,
        h0: np.ndarray,
        e0: np.ndarray,
        psi0: np.ndarray,
        stage0: np.ndarray,
        h_level0: np.ndarray,
        suns: list,
        n_steps: int,
        winds: list | None = None,
    ) -> SteadyRun:
        """Fly ``n_steps`` steps of ``dt`` from UNIX times ``t0`` (n_cases,) with altitude ``h0``,
        battery ``e0``, heading ``psi0``, state-machine stage ``stage0`` and held altitude
        ``h_level0``; ``suns`` one :class:`~sitl_aircraft.sun.SunTable` per case covering its span;
        ``winds`` one :class:`sitl_aircraft.wind.WindField` (or None: calm) per case, flown as
        :class:`WindSteps` says (None, or every case calm: calm air, the same numbers as before)."""
        ws = self.wind_steps = WindSteps.of(
            self.p, np.asarray(t0, dtype=float), n_steps, self.dt, winds, self.radius_hard, self.radius
        )
        if self.kind == "nmpc":
            return self._fly_nmpc(t0, h0, e0, psi0, suns, n_steps, ws)
        if self.kind == "orbit" and ws is None:
            return self._fly_orbit(t0, h0, e0, psi0, stage0, suns, n_steps)
        if len(t0) == 1:
            return self._fly_one(t0, h0, e0, psi0, stage0, h_level0, suns, n_steps, ws)
        return self._fly_steps(t0, h0, e0, psi0, stage0, h_level0, suns, n_steps, ws)

    def _step_times(self, t0: np.ndarray, suns: list, n_steps: int) -> tuple[np.ndarray, dynamics.SunSample]:
        """The step times (n_cases, n_steps + 1), UNIX s, from ``t0`` every ``dt``, and the sun at
        each step's midpoint (arrays (n_cases, n_steps)) from each case's table."""
        dt = self.dt
        t = np.asarray(t0, dtype=float)[:, None] + (np.arange(n_steps + 1) * dt)[None, :]
        sun = [s.sample(m) for s, m in zip(suns, t[:, :-1] + 0.5 * dt)]
        return t, dynamics.SunSample(*(np.stack([getattr(s, f) for s in sun]) for f in dynamics.SunSample._fields))

    def _fly_steps(
        self,
        t0: np.ndarray,
        h0: np.ndarray,
        e0: np.ndarray,
        psi0: np.ndarray,
        stage0: np.ndarray,
        h_level0: np.ndarray,
        suns: list,
        n_steps: int,
        ws: "WindSteps | None",
    ) -> SteadyRun:
        """:meth:`fly` step by step: the state machine, and the orbit in a wind."""
        p, dt, rule = self.p, self.dt, self.rule
        n = len(t0)
        t, sun = self._step_times(t0, suns, n_steps)
        # the sun's elevation at each step start
        up = np.stack([s.sample(tt).u for s, tt in zip(suns, t[:, :-1])]) > 0.0
        b, lim = p.battery, p.limits
        cap = b.capacity
        h = np.asarray(h0, dtype=float).copy()
        e = np.asarray(e0, dtype=float).copy()
        psi = np.asarray(psi0, dtype=float).copy()
        stage = np.asarray(stage0).astype(int).copy()
        h_level = np.asarray(h_level0, dtype=float).copy()
        sun_up = up[:, 0].copy()
        self._orbit_h = np.full(n, lim.h_min)
        self._orbit_row = self._rows(0, self._orbit_h)
        out_h, out_e, out_st = (
            np.empty((n, n_steps + 1)),
            np.empty((n, n_steps + 1)),
            np.empty((n, n_steps + 1), dtype=np.int8),
        )
        ps, pr, pb, pc = (np.empty((n, n_steps)) for _ in range(4))
        out_h[:, 0], out_e[:, 0], out_st[:, 0] = h, e, stage
        for k in range(n_steps):
            if self.kind == "state-machine":
                rose = up[:, k] & ~sun_up
                sun_up = up[:, k]
                stage, h_level = next_stage(rule, stage, h_level, h, e, rose)
            ref, h_fly = self._reference(stage, h, h_level)
            v, thrust, alpha, bank, gam, p_req = ref.T
            if ws is not None:  # holding the station in the wind: flown into it where it outruns the orbit
                p_req = p_req + ws.step(k, h_fly, self._orbit_power(h_fly))
            turn = v * np.cos(gam) / self.radius * dt  # heading change over the step (clockwise)
            sk = dynamics.SunSample(*(a[:, k, None] for a in sun))

            def col(a: np.ndarray) -> np.ndarray:
                return a[:, None]

            # the headings flown during the step: the midpoints of n_sub equal parts of its turn
            pw = dynamics.powers(
                col(h_fly),
                col(v),
                col(gam),
                col(psi) + col(turn) * self._sub,
                col(thrust),
                col(alpha),
                col(bank),
                sk,
                p,
            )
            net = np.clip(pw.solar - col(p_req), -b.discharge_limit, b.charge_limit).mean(axis=1)
            p_sun = pw.solar.mean(axis=1)
            if (
                ws is not None
            ):  # in a wind: the headings of the ground circle (or into the wind), by the time spent at each
                hd, bk, wt, windy = ws.headings(k, h_fly, v * np.cos(gam))
                pw_w = dynamics.powers(col(h_fly), col(v), col(gam), hd, col(thrust), col(alpha), bk, sk, p)
                net = np.where(
                    windy, (wt * np.clip(pw_w.solar - col(p_req), -b.discharge_limit, b.charge_limit)).sum(axis=1), net
                )
                p_sun = np.where(windy, (wt * pw_w.solar).sum(axis=1), p_sun)
            e_raw = e + dt * net
            e_new = np.minimum(e_raw, cap)  # below 0: the energy the battery would have had to give (the shortfall)
            ps[:, k], pr[:, k] = p_sun, p_req
            pb[:, k], pc[:, k] = (e_new - e) / dt, np.maximum(e_raw - e_new, 0.0) / dt
            e = e_new
            psi = np.mod(psi + turn, 2.0 * math.pi)
            # altitude: the climb and the glide move it, a level stage holds its altitude
            h_next = h_fly + v * np.sin(gam) * dt
            h = np.where(
                stage == 2,
                np.minimum(h_next, rule.h_max),
                np.where(stage == 4, np.maximum(h_next, lim.h_min + LEVEL_OFF_M), h_fly),
            )
            out_h[:, k + 1], out_e[:, k + 1], out_st[:, k + 1] = h, e, stage
        return SteadyRun.stepped(t, out_h, out_e, out_st, (ps, pr, pb, pc), ws)

    def _fly_one(
        self,
        t0: np.ndarray,
        h0: np.ndarray,
        e0: np.ndarray,
        psi0: np.ndarray,
        stage0: np.ndarray,
        h_level0: np.ndarray,
        suns: list,
        n_steps: int,
        ws: "WindSteps | None",
    ) -> SteadyRun:
        """:meth:`_fly_steps` for one case (the loop's forecast, ``gcs-planner forecast``), a
        stage at a time: the flight of a stage (its trim rows, altitudes, headings, the wind's
        extra power and headings) does not depend on the battery, so the steps up to the next
        change of stage are flown as one block, the power model evaluated once for the block, and
        only the battery and the state machine's rule are stepped one by one (on floats).  A
        block is flown ahead for up to :data:`BLOCK_STEPS` steps and cut where the rule changes
        the stage.  The same operations on the same numbers as step by step, bit for bit
        (tests/test_forecast.py, tests/test_wind_forecast.py)."""
        p, dt, rule = self.p, self.dt, self.rule
        b, lim = p.battery, p.limits
        cap, d_lim, c_lim = b.capacity, b.discharge_limit, b.charge_limit
        machine = self.kind == "state-machine"
        t, sun = self._step_times(t0, suns, n_steps)
        up = (np.stack([s.sample(tt).u for s, tt in zip(suns, t[:, :-1])]) > 0.0)[0].tolist()
        self._orbit_h = np.full(1, lim.h_min)
        self._orbit_row = self._rows(0, self._orbit_h)
        out_h, out_e = np.empty((1, n_steps + 1)), np.empty((1, n_steps + 1))
        out_st = np.empty((1, n_steps + 1), dtype=np.int8)
        ps, pr, pb, pc = (np.empty((1, n_steps)) for _ in range(4))
        h, e, psi = float(h0[0]), float(e0[0]), float(psi0[0])
        stage, h_level = int(np.asarray(stage0)[0]), float(h_level0[0])
        out_h[0, 0], out_e[0, 0], out_st[0, 0] = h, e, stage
        sun_up = up[0]
        if machine:  # the rule at the first step (the sun cannot have risen since it)
            stage, h_level = _next_stage_one(rule, stage, h_level, h, e, False)
        windy = ws is not None and bool(ws.windy[0])
        two_pi = 2.0 * math.pi
        k = 0
        while k < n_steps:
            m = min(BLOCK_STEPS, n_steps - k)
            # the stage's flight for m steps: trim rows, altitude flown, turn, heading, next altitude
            st, hl = np.array([stage]), np.array([h_level])
            rows, h_fly, turns = np.empty((m, 6)), np.empty(m), np.empty(m)
            hs, psis = np.empty(m + 1), np.empty(m + 1)
            hs[0], psis[0] = h, psi
            level = not machine or stage in (1, 3, 5)  # its trim row and altitude the same at every step
            h_arr = np.array([h])
            for j in range(m):
                if j == 0 or not level:
                    ref, hf = self._reference(st, h_arr, hl)
                    v, thrust, alpha, bank, gam, _ = ref.T
                    turn = v * np.cos(gam) / self.radius * dt
                    h_next = hf + v * np.sin(gam) * dt
                    h_arr = np.where(
                        st == 2,
                        np.minimum(h_next, rule.h_max),
                        np.where(st == 4, np.maximum(h_next, lim.h_min + LEVEL_OFF_M), hf),
                    )
                    row, hf0, turn0, h1 = ref[0], float(hf[0]), float(turn[0]), float(h_arr[0])
                rows[j], h_fly[j], turns[j], hs[j + 1] = row, hf0, turn0, h1
                psis[j + 1] = (psis[j] + turn0) % two_pi
            v, thrust, alpha, bank, gam, p_req = rows.T
            if ws is not None:
                extra, drift = ws.block_step(k, h_fly, self._orbit_power(h_fly))
                p_req = p_req + extra

            def col(a: np.ndarray) -> np.ndarray:
                return a[:, None]

            sk = dynamics.SunSample(*(a[0, k : k + m, None] for a in sun))
            pw = dynamics.powers(
                col(h_fly),
                col(v),
                col(gam),
                col(psis[:-1]) + col(turns) * self._sub,
                col(thrust),
                col(alpha),
                col(bank),
                sk,
                p,
            )
            if windy:  # the headings of the ground circle (or into the wind), by the time spent at each
                hd, bk, wt = ws.block_headings(k, h_fly, v * np.cos(gam))
                pw_w = dynamics.powers(col(h_fly), col(v), col(gam), hd, col(thrust), col(alpha), bk, sk, p)
                net = (wt * np.clip(pw_w.solar - col(p_req), -d_lim, c_lim)).sum(axis=1)
                p_sun = (wt * pw_w.solar).sum(axis=1)
            else:
                net = np.clip(pw.solar - col(p_req), -d_lim, c_lim).mean(axis=1)
                p_sun = pw.solar.mean(axis=1)
            # the battery, step by step, and the rule at each next step: the block ends where it changes the stage
            nets, hs_l = net.tolist(), hs.tolist()
            done, new = m, None
            for j in range(m):
                e_raw = e + dt * nets[j]
                e_new = min(e_raw, cap)  # below 0: the shortfall
                pb[0, k + j], pc[0, k + j] = (e_new - e) / dt, max(e_raw - e_new, 0.0) / dt
                e = e_new
                out_e[0, k + j + 1], out_st[0, k + j + 1] = e, stage
                if machine and k + j + 1 < n_steps:
                    rose = up[k + j + 1] and not sun_up
                    sun_up = up[k + j + 1]
                    nxt = _next_stage_one(rule, stage, h_level, hs_l[j + 1], e, rose)
                    if nxt[0] != stage:
                        done, new = j + 1, nxt
                        break
            ps[0, k : k + done], pr[0, k : k + done] = p_sun[:done], p_req[:done]
            out_h[0, k + 1 : k + done + 1] = hs[1 : done + 1]
            if ws is not None:
                ws.add_drift(drift[:done])
            h, psi = hs_l[done], float(psis[done])
            if new is not None:
                stage, h_level = new
            k += done
        return SteadyRun.stepped(t, out_h, out_e, out_st, (ps, pr, pb, pc), ws)

    def _fly_orbit(
        self,
        t0: np.ndarray,
        h0: np.ndarray,
        e0: np.ndarray,
        psi0: np.ndarray,
        stage0: np.ndarray,
        suns: list,
        n_steps: int,
    ) -> SteadyRun:
        """The orbit in calm air, all steps at once: its trim row, altitude (h_min) and turn are the
        same at every step, so the headings of every step are known before the battery is stepped,
        and the power model is evaluated once for the whole run instead of once a step.  The same
        operations as :meth:`_fly_steps` on the same numbers, bit for bit (tests/test_forecast.py);
        some 10x faster for one case (the loop's forecast of an orbit rehearsal)."""
        p, dt = self.p, self.dt
        b, lim = p.battery, p.limits
        n = len(t0)
        t, sun = self._step_times(t0, suns, n_steps)
        h_fly = np.full(n, lim.h_min)
        v, thrust, alpha, bank, gam, p_req = self._rows(0, h_fly).T
        turn = v * np.cos(gam) / self.radius * dt  # heading change over a step (clockwise)
        psi = np.empty((n, n_steps))
        x = np.asarray(psi0, dtype=float).copy()
        for k in range(n_steps):
            psi[:, k] = x
            x = np.mod(x + turn, 2.0 * math.pi)

        def cell(a: np.ndarray) -> np.ndarray:
            return a[:, None, None]

        # the headings flown during each step: the midpoints of n_sub equal parts of its turn
        pw = dynamics.powers(
            cell(h_fly),
            cell(v),
            cell(gam),
            psi[:, :, None] + cell(turn) * self._sub,
            cell(thrust),
            cell(alpha),
            cell(bank),
            dynamics.SunSample(*(a[:, :, None] for a in sun)),
            p,
        )
        net = np.clip(pw.solar - cell(p_req), -b.discharge_limit, b.charge_limit).mean(axis=2)
        out_e = np.empty((n, n_steps + 1))
        e = np.asarray(e0, dtype=float).copy()
        out_e[:, 0] = e
        for k in range(n_steps):  # below 0: the energy the battery would have had to give (the shortfall)
            e = np.minimum(e + dt * net[:, k], b.capacity)
            out_e[:, k + 1] = e
        e_raw = out_e[:, :-1] + dt * net
        # the altitude: level at h_min (a climb or glide stage moves it off once, as step by step)
        stage = np.asarray(stage0).astype(int)
        h_next = h_fly + v * np.sin(gam) * dt
        h1 = np.where(
            stage == 2,
            np.minimum(h_next, self.rule.h_max),
            np.where(stage == 4, np.maximum(h_next, lim.h_min + LEVEL_OFF_M), h_fly),
        )
        out_h = np.empty((n, n_steps + 1))
        out_h[:, 0], out_h[:, 1:] = h0, h1[:, None]
        return SteadyRun(
            t=t,
            h=out_h,
            E=out_e,
            stage=np.repeat(stage.astype(np.int8)[:, None], n_steps + 1, axis=1),
            p_solar=pw.solar.mean(axis=2),
            p_required=np.repeat(p_req[:, None], n_steps, axis=1),
            p_battery=(out_e[:, 1:] - out_e[:, :-1]) / dt,
            p_curtailed=np.maximum(e_raw - out_e[:, 1:], 0.0) / dt,
        )

    def _orbit_power(self, h: np.ndarray) -> np.ndarray:
        """The level orbit's power required at altitudes ``h``, W (the calm air's cost of holding the station)."""
        return self._rows(0, h)[:, 5]

    def _fly_nmpc(
        self,
        t0: np.ndarray,
        h0: np.ndarray,
        e0: np.ndarray,
        psi0: np.ndarray,
        suns: list,
        n_steps: int,
        ws: "WindSteps | None" = None,
    ) -> SteadyRun:
        """The NMPC's day as steady orbits (:mod:`gcs_planner.forecast.nmpc_day`): the sun's
        power plus the NMPC's gain over the level orbit (:func:`~gcs_planner.forecast.nmpc_day.nmpc_gain`)
        goes to the battery first, to the altitude once the battery is full (a climb at the
        flight-path angle that takes the surplus, at most the aircraft's limit, up to h_max;
        above it the surplus is curtailed); a deficit is paid from the altitude first (a
        descent at the power the sun gives, at most the zero-thrust glide), from the battery
        once at h_min.  Stages recorded: 1 charging at its altitude, 2 climbing, 3 level at
        h_max curtailing, 4 descending, 5 level on the battery."""
        from .nmpc_day import CLIMB_GAIN, nmpc_gain

        p, dt = self.p, self.dt
        b, lim = p.battery, p.limits
        cap = b.capacity
        h_lo, h_hi = lim.h_min, self.rule.h_max
        n = len(t0)
        t, sun = self._step_times(t0, suns, n_steps)
        gain = nmpc_gain(np.degrees(np.arcsin(np.clip(sun.u, -1.0, 1.0))), p)
        # the level orbit's solar power at every step, tabulated at three altitudes and
        # interpolated linearly between them (the sun's power changes slowly with altitude);
        # the heading turns with the orbit at h_min's speed
        h_tab = np.array([h_lo, 0.5 * (h_lo + h_hi), h_hi])
        rows = self._rows(0, h_tab)
        turn0 = rows[0, 0] / self.radius * dt
        psi = np.asarray(psi0, dtype=float)[:, None, None] + turn0 * (
            np.arange(n_steps)[None, :, None] + self._sub[None, None, :]
        )
        sub = dynamics.SunSample(*(a[:, :, None] for a in sun))
        p_tab = np.stack(
            [
                dynamics.powers(h_j, r[0], r[4], psi, r[1], r[2], r[3], sub, p).solar.mean(axis=2)
                for h_j, r in zip(h_tab, rows)
            ]
        )  # (3, n, n_steps)
        if ws is not None:  # in a wind: the headings of the ground circle (or into the wind), by the time spent at each
            for j, (h_j, r) in enumerate(zip(h_tab, rows)):
                hd, bk, wt, windy = ws.headings_all(h_j, r[0] * math.cos(r[4]))
                solar = (wt * dynamics.powers(h_j, r[0], r[4], hd, r[1], r[2], bk, sub, p).solar).sum(axis=2)
                p_tab[j] = np.where(windy[:, None], solar, p_tab[j])
        idx = np.arange(len(self.table.h), dtype=float)
        tabs = np.concatenate(
            [self._tabs[0][:, [0, 5]], self._tabs[1][:, [5]], self._tabs[2][:, [4, 5]]], axis=1
        )  # V, P_lev, P_climb, gamma_glide, P_glide
        h = np.clip(np.asarray(h0, dtype=float).copy(), h_lo, h_hi)
        e = np.asarray(e0, dtype=float).copy()
        s_climb = math.sin(self.table.climb_gamma)
        s_max = math.sin(lim.gamma_max)
        out_h, out_e, out_st = (
            np.empty((n, n_steps + 1)),
            np.empty((n, n_steps + 1)),
            np.empty((n, n_steps + 1), dtype=np.int8),
        )
        ps, pr, pb, pc = (np.empty((n, n_steps)) for _ in range(4))
        out_h[:, 0], out_e[:, 0], out_st[:, 0] = h, e, 1
        if n == 1 and ws is None:  # one case in calm air (the loop's forecast): the same steps on floats
            _steady_one(
                float(h[0]),
                float(e[0]),
                n_steps,
                dt,
                (h_lo, h_hi, cap, b.charge_limit, b.discharge_limit, CLIMB_GAIN, s_climb, s_max),
                self.table.h,
                tabs,
                h_tab,
                p_tab[:, 0, :],
                gain[0],
                (out_h[0], out_e[0], out_st[0], ps[0], pr[0], pb[0], pc[0]),
            )
            return SteadyRun.stepped(t, out_h, out_e, out_st, (ps, pr, pb, pc), None)
        for k in range(n_steps):
            fr = np.minimum(np.interp(h, self.table.h, idx), len(idx) - 1.000001)
            i = fr.astype(int)
            w = (fr - i)[:, None]
            v, p_lev, p_climb, g_glide, p_glide = (tabs[i] * (1.0 - w) + tabs[i + 1] * w).T
            if ws is not None:  # the wind's extra power at every stage's altitude (flown into the wind)
                extra = ws.step(k, h, p_lev)
                p_lev, p_climb, p_glide = p_lev + extra, p_climb + extra, p_glide + extra
            p_sun = np.where(
                h <= h_tab[1],
                p_tab[0, :, k] + (p_tab[1, :, k] - p_tab[0, :, k]) * (h - h_tab[0]) / (h_tab[1] - h_tab[0]),
                p_tab[1, :, k] + (p_tab[2, :, k] - p_tab[1, :, k]) * (h - h_tab[1]) / max(h_tab[2] - h_tab[1], 1e-9),
            )
            p_sun = p_sun + gain[:, k]
            net = p_sun - p_lev
            # surplus: the battery first, then the climb, then curtailed
            room = np.maximum(cap - e, 0.0) / dt
            charge = np.clip(np.minimum(net, room), 0.0, b.charge_limit)
            rest = np.where(net > 0.0, np.maximum(net - charge - (1.0 - CLIMB_GAIN) * gain[:, k], 0.0), 0.0)
            dp_climb = np.maximum(p_climb - p_lev, 1e-6) / s_climb  # W per unit sin(gamma) of climb
            s_up = np.where(h < h_hi - 1.0, np.minimum(rest / dp_climb, s_max), 0.0)
            curtailed = rest - s_up * dp_climb
            # deficit: the altitude first (down to the zero-thrust glide), then the battery
            above = h > h_lo + 1.0
            s_glide = np.sin(g_glide)  # < 0
            dp_down = np.maximum(p_lev - p_glide, 1e-6) / -s_glide  # W saved per unit sin(gamma) of descent
            s_dn = np.where((net < 0.0) & above, np.maximum(net / dp_down, s_glide), 0.0)
            h_new = np.clip(h + v * (s_up + s_dn) * dt, h_lo, h_hi)
            # the part of a descent step flown level at h_min pays its deficit from the battery
            flown = np.where(s_dn < 0.0, np.clip((h - h_new) / np.maximum(-v * s_dn * dt, 1e-9), 0.0, 1.0), 1.0)
            p_batt = np.where(
                net >= 0.0, charge, np.where(above, (net - s_dn * dp_down) * flown + net * (1.0 - flown), net)
            )
            p_batt = np.maximum(p_batt, -b.discharge_limit)
            e_new = np.minimum(e + p_batt * dt, cap)  # below 0: the shortfall
            ps[:, k], pb[:, k], pc[:, k] = p_sun, (e_new - e) / dt, curtailed
            pr[:, k] = p_sun - p_batt - curtailed
            out_st[:, k + 1] = np.where(
                s_up > 0.0, 2, np.where(s_dn < 0.0, 4, np.where(net >= 0.0, np.where(curtailed > 0.0, 3, 1), 5))
            )
            e, h = e_new, h_new
            out_h[:, k + 1], out_e[:, k + 1] = h, e
        return SteadyRun.stepped(t, out_h, out_e, out_st, (ps, pr, pb, pc), ws)


def _next_stage_one(
    rule: StageRule, stage: int, h_level: float, h: float, e: float, sunrise: bool
) -> tuple[int, float]:
    """:func:`~gcs_planner.planners.stages.next_stage` of one case on Python numbers (the same
    comparisons, the same result)."""
    if stage == 1 and e >= rule.full:
        return 2, h_level
    if stage == 2 and (h >= rule.h_max - 1.0 or e < rule.draining):
        return 3, max(h, rule.h_min)
    if stage == 3 and e < rule.draining:
        return 4, h_level
    if stage == 4 and h <= rule.h_min + LEVEL_OFF_M:
        return 5, h_level
    if stage == 5 and sunrise:
        return 1, h_level
    return stage, h_level


def _steady_one(
    h: float,
    e: float,
    n_steps: int,
    dt: float,
    consts: tuple[float, ...],
    table_h: np.ndarray,
    tabs: np.ndarray,
    h_tab: np.ndarray,
    p_tab: np.ndarray,
    gain: np.ndarray,
    out: tuple[np.ndarray, ...],
) -> None:
    """:meth:`SteadyFlyer._fly_nmpc`'s steps for one case in calm air, on Python floats: the same
    operations in the same order (IEEE doubles both ways: the same numbers,
    tests/test_forecast.py), without numpy's overhead on one-element arrays. ``tabs`` (V, P_lev,
    P_climb, gamma_glide, P_glide) at the altitudes ``table_h``; ``p_tab`` (3, n_steps) the
    sun's power at ``h_tab``; ``gain`` (n_steps,) the NMPC's gain; ``out`` the (n_steps + 1)
    rows h, E, stage and the (n_steps) rows P_solar, P_required, P_battery, P_curtailed, written
    in place.
    """
    h_lo, h_hi, cap, charge_limit, discharge_limit, climb_gain, s_climb, s_max = consts
    out_h, out_e, out_st, ps, pr, pb, pc = out
    xs, rows = [float(x) for x in table_h], tabs.tolist()
    last = len(xs) - 1.000001
    h0, h1, h2 = (float(x) for x in h_tab)
    span1, span2 = h1 - h0, max(h2 - h1, 1e-9)
    p0, p1, p2 = (r.tolist() for r in p_tab)
    gains = gain.tolist()
    slopes = [1.0 / (xs[j + 1] - xs[j]) for j in range(len(xs) - 1)]  # np.interp's, the index rising by 1
    res = np.empty((7, n_steps))
    st = np.empty(n_steps, dtype=np.int8)
    hs, es = np.empty(n_steps), np.empty(n_steps)
    for k in range(n_steps):
        if h <= xs[0]:
            fr = 0.0
        elif h >= xs[-1]:
            fr = float(len(xs) - 1)
        else:
            j = bisect.bisect_right(xs, h) - 1
            fr = slopes[j] * (h - xs[j]) + j
        fr = min(fr, last)
        i = int(fr)
        w = fr - i
        a, c = rows[i], rows[i + 1]
        v, p_lev, p_climb, g_glide, p_glide = (a[m] * (1.0 - w) + c[m] * w for m in range(5))
        if h <= h1:
            p_sun = p0[k] + (p1[k] - p0[k]) * (h - h0) / span1
        else:
            p_sun = p1[k] + (p2[k] - p1[k]) * (h - h1) / span2
        p_sun = p_sun + gains[k]
        net = p_sun - p_lev
        room = max(cap - e, 0.0) / dt
        charge = min(max(min(net, room), 0.0), charge_limit)
        rest = max(net - charge - (1.0 - climb_gain) * gains[k], 0.0) if net > 0.0 else 0.0
        dp_climb = max(p_climb - p_lev, 1e-6) / s_climb
        s_up = min(rest / dp_climb, s_max) if h < h_hi - 1.0 else 0.0
        curtailed = rest - s_up * dp_climb
        above = h > h_lo + 1.0
        s_glide = float(np.sin(g_glide))
        dp_down = max(p_lev - p_glide, 1e-6) / -s_glide
        s_dn = max(net / dp_down, s_glide) if (net < 0.0 and above) else 0.0
        h_new = min(max(h + v * (s_up + s_dn) * dt, h_lo), h_hi)
        flown = min(max((h - h_new) / max(-v * s_dn * dt, 1e-9), 0.0), 1.0) if s_dn < 0.0 else 1.0
        if net >= 0.0:
            p_batt = charge
        elif above:
            p_batt = (net - s_dn * dp_down) * flown + net * (1.0 - flown)
        else:
            p_batt = net
        p_batt = max(p_batt, -discharge_limit)
        e_new = min(e + p_batt * dt, cap)
        res[0, k], res[1, k], res[2, k] = p_sun, (e_new - e) / dt, curtailed
        res[3, k] = p_sun - p_batt - curtailed
        st[k] = 2 if s_up > 0.0 else 4 if s_dn < 0.0 else (3 if curtailed > 0.0 else 1) if net >= 0.0 else 5
        e, h = e_new, h_new
        hs[k], es[k] = h, e
    ps[:], pb[:], pc[:], pr[:] = res[0], res[1], res[2], res[3]
    out_st[1:], out_h[1:], out_e[1:] = st, hs, es


class WindSteps:
    """The wind of a batch of cases over the steps of a steady run, and what it does to them
    (:mod:`sitl_aircraft.station_hold`): the aircraft holds its station by flying into the wind.

    * power: where the wind at the altitude flown is faster than the slowest straight flight
      there, the aircraft flies into it at the wind's speed (at most its fastest,
      :attr:`~sitl_aircraft.station_hold.HoldEnvelope.v_max`) and needs that straight flight's
      power when it is more than the calm orbit's (:meth:`step`: the extra, W);
    * drift: a wind faster than ``v_max`` at the altitude flown carries it downwind at the
      difference (``drift``, m, accumulated over the steps);
    * the verdict: ``excess`` at each step's start, how far the wind is outside what the
      aircraft can hold within the hard radius at the best of the allowed altitudes (m/s; > 0:
      no altitude holds the station, :meth:`~sitl_aircraft.station_hold.HoldEnvelope.excess`).

    The wind is taken at each step's midpoint (power, drift) and start (verdict), at the
    envelope's altitudes, linearly between them on its north and east components."""

    def __init__(
        self,
        env: Any,
        dt: float,
        mid: tuple[np.ndarray, np.ndarray],
        start: tuple[np.ndarray, np.ndarray],
        radius_hard: float,
        radius: float = 0.0,
        g: float = 9.80665,
        bank_max: float = 0.0,
    ) -> None:
        self.env, self.dt, self.radius_hard = env, dt, float(radius_hard)
        self.radius, self.g, self.bank_max = (
            float(radius or radius_hard),
            float(g),
            float(bank_max),
        )  # the ground circle flown
        self._mid = mid  # north, east (n_cases, n_steps, n_alt)
        speed = np.hypot(*start)  # (n_cases, n_steps + 1, n_alt)
        self.excess = env.excess(speed, self.radius_hard)
        self._start_speed = speed
        n = mid[0].shape[0]
        self._drift = [np.zeros(n)]
        self._idx = np.arange(env.h.size, dtype=float)
        self.windy = np.zeros(n, dtype=bool)  # the cases that fly a wind (set by of())

    @classmethod
    def of(
        cls,
        params: AircraftParams,
        t0: np.ndarray,
        n_steps: int,
        dt: float,
        winds: list | None,
        radius_hard: float,
        radius: float = 0.0,
    ) -> "WindSteps | None":
        """The batch's wind (None when every case is calm: the calm run's numbers, untouched)."""
        if winds is None or all(w is None or w.calm for w in winds):
            return None
        from sitl_aircraft.station_hold import hold_envelope

        env = hold_envelope(params)
        steps = np.arange(n_steps + 1) * dt
        shape = (len(t0), n_steps + 1, env.h.size)
        north, east = np.zeros(shape), np.zeros(shape)
        mn, me = np.zeros((len(t0), n_steps, env.h.size)), np.zeros((len(t0), n_steps, env.h.size))
        for i, (t, w) in enumerate(zip(t0, winds)):
            if w is None or w.calm:
                continue
            north[i], east[i] = w.at(env.h[None, :], (t + steps)[:, None])
            mn[i], me[i] = w.at(env.h[None, :], (t + steps[:-1] + 0.5 * dt)[:, None])
        out = cls(env, dt, (mn, me), (north, east), radius_hard, radius, params.atmosphere.g, params.limits.bank_max)
        out.windy = np.array([w is not None and not w.calm for w in winds])
        return out

    def speed(self, k: int, h: np.ndarray) -> np.ndarray:
        """The wind speed (m/s) of each case at its altitude ``h`` (n,) at step ``k``'s midpoint."""
        f = np.clip(np.interp(h, self.env.h, self._idx), 0.0, self._idx[-1] - 1e-6)
        i = f.astype(int)
        w = f - i
        j = np.minimum(i + 1, self._idx.size - 1)
        rows = np.arange(h.size)
        comp = [c[rows, k, i] * (1.0 - w) + c[rows, k, j] * w for c in self._mid]
        return np.hypot(*comp)

    def step(self, k: int, h: np.ndarray, p_orbit: np.ndarray) -> np.ndarray:
        """Step ``k`` at altitudes ``h`` (n,): the extra power (W) over the calm orbit's
        ``p_orbit`` (n,) that holding the station takes, and the step's drift (recorded)."""
        env = self.env
        w = self.speed(k, h)
        v_max = env.v_max_at(h)
        p_into = env.power(h, np.minimum(w, v_max))
        extra = np.where(w > np.interp(h, env.h, env.v_min), np.maximum(p_into - p_orbit, 0.0), 0.0)
        self._drift.append(self._drift[-1] + np.maximum(w - v_max, 0.0) * self.dt)
        return extra

    def _block_at(self, k: int, h: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(north, east) of case 0 at the midpoints of steps ``k, k + 1, ...`` at altitudes ``h``
        (m,), one a step: :meth:`_at`'s numbers for one case over a block of steps."""
        f = np.clip(np.interp(h, self.env.h, self._idx), 0.0, self._idx[-1] - 1e-6)
        i = f.astype(int)
        w = f - i
        j = np.minimum(i + 1, self._idx.size - 1)
        ks = k + np.arange(np.size(h))
        return tuple(c[0, ks, i] * (1.0 - w) + c[0, ks, j] * w for c in self._mid)  # type: ignore[return-value]

    def block_step(self, k: int, h: np.ndarray, p_orbit: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`step` of case 0 for the steps ``k, k + 1, ...`` at altitudes ``h`` (m,): the
        extra power (m,) W, and the drift of each step (m,) m, not yet recorded (:meth:`add_drift`)."""
        env = self.env
        w = np.hypot(*self._block_at(k, h))
        v_max = env.v_max_at(h)
        p_into = env.power(h, np.minimum(w, v_max))
        extra = np.where(w > np.interp(h, env.h, env.v_min), np.maximum(p_into - p_orbit, 0.0), 0.0)
        return extra, np.maximum(w - v_max, 0.0) * self.dt

    def add_drift(self, drift: np.ndarray) -> None:
        """Record the drift (m,) m of case 0's next steps (:meth:`block_step`), as :meth:`step` does."""
        for d in drift.tolist():
            self._drift.append(self._drift[-1] + d)

    def block_headings(self, k: int, h: np.ndarray, v_h: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """:meth:`headings` of case 0 for the steps ``k, k + 1, ...``: headings, banks and time
        shares (m, N_TRACK) at altitudes ``h`` (m,) and horizontal airspeeds ``v_h`` (m,)."""
        north, east = self._block_at(k, h)
        return self._headings(north, east, v_h, self.env.v_min_at(h))

    def _headings(
        self, north: np.ndarray, east: np.ndarray, v_h: Any, v_min: Any
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Headings (..., N_TRACK) rad, their banks (rad) and their shares of the time (summing
        to 1) of an aircraft holding its station in the wind (north, east) (...) m/s at
        horizontal airspeed ``v_h``: round the clockwise ground circle of the station radius
        (the track angles equally spaced, the heading turned into the wind by the crab angle c,
        the bank of the ground circle tan(phi) = v_g^2 / (g R cos c) within the limit, each
        weighted by the time it takes, 1 / ground speed v_g), or, in a wind faster than
        ``v_min``, facing it wings level."""
        chi = (np.arange(N_TRACK) + 0.5) * (2.0 * math.pi / N_TRACK)
        n, e, vh = north[..., None], east[..., None], np.asarray(v_h, dtype=float)[..., None]
        cross = -n * np.sin(chi) + e * np.cos(chi)  # the wind across the track (to its right)
        s = np.clip(-cross / vh, -0.999, 0.999)
        psi = chi + np.arcsin(s)
        ground = vh * np.sqrt(1.0 - s * s) + n * np.cos(chi) + e * np.sin(chi)
        wt = 1.0 / np.maximum(ground, 0.05 * vh)
        wt = wt / wt.sum(axis=-1, keepdims=True)
        bank = np.minimum(np.arctan(ground**2 / (self.g * self.radius * np.sqrt(1.0 - s * s))), self.bank_max)
        facing = (np.hypot(north, east) > v_min)[..., None]
        psi = np.where(facing, np.arctan2(-e, -n), psi)
        wt = np.where(facing, 1.0 / N_TRACK, wt)
        bank = np.where(facing, 0.0, bank)
        return psi, bank, wt

    def _at(self, h: Any, k: Any = slice(None)) -> tuple[np.ndarray, np.ndarray]:
        """(north, east) at the midpoints of steps ``k`` at altitudes ``h`` ((n,) or a scalar), linear in altitude."""
        f = float(np.clip(np.interp(h, self.env.h, self._idx), 0.0, self._idx[-1] - 1e-6)) if np.ndim(h) == 0 else None
        if f is not None:
            i, w = int(f), f - int(f)
            return tuple(c[:, k, i] * (1.0 - w) + c[:, k, min(i + 1, self._idx.size - 1)] * w for c in self._mid)  # type: ignore[return-value]
        fa = np.clip(np.interp(h, self.env.h, self._idx), 0.0, self._idx[-1] - 1e-6)
        i = fa.astype(int)
        w = fa - i
        j = np.minimum(i + 1, self._idx.size - 1)
        rows = np.arange(np.size(h))
        return tuple(c[rows, k, i] * (1.0 - w) + c[rows, k, j] * w for c in self._mid)  # type: ignore[return-value]

    def headings(self, k: int, h: np.ndarray, v_h: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Step ``k``: headings, banks and time shares (n, N_TRACK) at altitudes ``h`` (n,) and
        horizontal airspeeds ``v_h`` (n,), and which cases fly a wind (n,) bool (the calm ones
        keep the calm model's headings)."""
        north, east = self._at(h, k)
        psi, bank, wt = self._headings(north, east, v_h, self.env.v_min_at(h))
        return psi, bank, wt, self.windy

    def headings_all(self, h: float, v_h: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Every step at altitude ``h``: headings, banks and time shares (n, n_steps, N_TRACK) at the
        horizontal airspeed ``v_h``, and which cases fly a wind (n,)."""
        north, east = self._at(float(h))
        psi, bank, wt = self._headings(north, east, v_h, float(self.env.v_min_at(h)))
        return psi, bank, wt, self.windy

    def series(self) -> dict[str, np.ndarray]:
        """``drift`` (n_cases, n_steps + 1) m and ``wind_excess`` (n_cases, n_steps + 1) m/s, for :class:`SteadyRun`."""
        return {"drift": np.stack(self._drift, axis=1), "wind_excess": self.excess}

    def lost_text(self, i: int, k: int) -> str:
        """Why case ``i`` cannot hold its station at step ``k``'s start (one line)."""
        return self.env.describe_excess(self._start_speed[i, k], self.radius_hard)

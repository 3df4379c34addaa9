"""The forecast the ground station keeps during a run: through the coming night, from the
measured state, every ``period_s`` of vehicle time, in a worker process.

The worker process keeps the forecasts off the vehicle's clock: a lockstep vehicle never
waits for one, and the loop only collects the answers that are ready (:meth:`poll`).  Each
forecast depends only on the state and time it starts from, so it is the same in every run,
and the same wherever it is computed: at the end of a run (``poll(wait=True)``) the forecasts
the worker has not finished are flown in this process, which no longer has a solver to give
way to, instead of waiting for a worker whose lower priority (``nice``) starves it on a loaded
machine (a short rehearsal otherwise waited 8-15 s for it beside other jobs).
"""

from __future__ import annotations

import concurrent.futures as cf
import logging
import math
import multiprocessing
import os
from typing import Any

import numpy as np

from gcs_planner.child_process import background_worker
from sitl_aircraft.mission import Station
from sitl_aircraft.params import AircraftParams

__all__ = ["LoopForecaster"]

log = logging.getLogger("gcs_planner.forecast")


def _forecast_job(
    params: AircraftParams,
    station: Station,
    planner: str,
    t: float,
    state: np.ndarray,
    reserve_soc: float,
    wind: Any = None,
) -> dict[str, Any]:
    """One forecast through the coming night in the worker (module level: it is pickled by name)."""
    from .model import forecast

    return forecast(params, station, t, state, planner=planner, reserve_soc=reserve_soc, wind=wind).summary()


class LoopForecaster:
    """Forecasts through the coming night (:func:`gcs_planner.forecast.model.night_window`)
    every ``period_s`` of vehicle time (``period_s`` 0: never), flying ``planner`` (a forecast
    planner: :func:`gcs_planner.forecast.model.planner_of_run` of the run's own), as
    ``gcs-planner forecast`` does from the same state, in the wind the planner knows (``wind``,
    a :class:`sitl_aircraft.wind.WindField`; None: calm)."""

    def __init__(
        self,
        params: AircraftParams,
        station: Station,
        period_s: float = 600.0,
        reserve_soc: float = 0.0,
        planner: str = "nmpc",
        wind: Any = None,
    ) -> None:
        self.params, self.station, self.period_s, self.reserve_soc = (
            params,
            station,
            float(period_s),
            float(reserve_soc),
        )
        self.planner = planner
        self.wind = None if wind is None or wind.calm else wind
        self._pool: cf.ProcessPoolExecutor | None = None
        self._pending: list[tuple[float, cf.Future, tuple[Any, ...]]] = []
        self._t_first: float | None = None  # the schedule: t_first + k period
        self._next_t = -math.inf
        self.failures = 0

    @property
    def enabled(self) -> bool:
        return self.period_s > 0.0 and self.failures < 3

    def due(self, t: float) -> bool:
        """Whether the state at vehicle time ``t`` starts the next forecast."""
        return self.enabled and t >= self._next_t - 1e-6

    def submit(self, t: float, state: np.ndarray) -> None:
        """Start a forecast from ``state`` (7,) at ``t``; the next is due at the next multiple of
        the period after the first forecast (the loop's states come every re-plan period, so a
        forecast starts from the first state at or after its due time)."""
        if self._t_first is None:
            self._t_first = t
        k = math.floor((t - self._t_first) / self.period_s + 1e-9) + 1
        self._next_t = self._t_first + k * self.period_s
        if self._pool is None:
            self._pool = cf.ProcessPoolExecutor(
                max_workers=1,
                mp_context=multiprocessing.get_context("spawn"),
                initializer=background_worker,
                initargs=(os.getpid(),),
            )  # a killed ground station leaves no worker; it gives way to the solver
        args = (
            self.params,
            self.station,
            self.planner,
            float(t),
            np.asarray(state, dtype=float),
            self.reserve_soc,
            self.wind,
        )
        try:
            fut = self._pool.submit(_forecast_job, *args)
        except (cf.process.BrokenProcessPool, RuntimeError) as exc:
            self._failed(f"the forecast worker is gone ({exc})")
            return
        self._pending.append((float(t), fut, args))

    def _failed(self, why: str) -> None:
        self.failures += 1
        log.warning("forecast: %s%s", why, "; no more forecasts in this run" if not self.enabled else "")

    def poll(self, wait: bool = False) -> list[tuple[float, dict[str, Any]]]:
        """The forecasts finished so far, oldest first, as (t_state, summary); with ``wait``
        all of them (at the end of a run: those the worker has not finished are flown here)."""
        out = []
        while self._pending and (wait or self._pending[0][1].done()):
            t, fut, args = self._pending.pop(0)
            try:
                if fut.done():
                    out.append((t, fut.result(timeout=60.0)))
                else:  # the same forecast, here and now (see the module docstring); the
                    # worker's copy is left to close() (a future cancelled here would upset the
                    # pool's thread when close() ends the worker)
                    out.append((t, _forecast_job(*args)))
            except (
                ValueError,
                cf.TimeoutError,
                cf.process.BrokenProcessPool,
            ) as exc:  # a state it cannot take, a dead worker
                self._failed(f"no forecast from t = {t:.0f}: {exc}")
            except Exception:  # a bug in the forecast: say so with the traceback; the run goes on
                log.exception("bug in the forecast from t = %.0f", t)
                self._failed("a forecast failed")
        return out

    def close(self) -> None:
        """End the worker, also one still busy with a forecast no longer wanted (the process
        would otherwise wait for it at exit)."""
        if self._pool is not None:
            procs = list((getattr(self._pool, "_processes", None) or {}).values())
            self._pool.shutdown(wait=False, cancel_futures=True)
            for proc in procs:
                if proc.is_alive():
                    proc.terminate()
            self._pool = None

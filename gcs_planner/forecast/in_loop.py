"""The forecast the ground station keeps during a run: through the coming night, from the
measured state, every ``period_s`` of vehicle time, in the loop's own process.

Every planner of the loop is forecast by a steady flyer
(:func:`gcs_planner.forecast.model.planner_of_run`: the NMPC's day, the orbit, the state
machine), which flies one case a stage at a time on floats (:mod:`gcs_planner.forecast.steady`):
tens of milliseconds a forecast (benchmarks/bench_forecast_steps.py), once per ten minutes of
vehicle time, less than starting a worker process for them would cost (a second of CPU and a
process a run).  Each forecast depends only on the state and time it starts from, so it is the
same in every run and the same as ``gcs-planner forecast`` from the recorded state.
"""

from __future__ import annotations

import logging
import math
from typing import Any

import numpy as np

from sitl_aircraft.mission import Station
from sitl_aircraft.params import AircraftParams

__all__ = ["LoopForecaster"]

log = logging.getLogger("gcs_planner.forecast")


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
        self._ready: list[tuple[float, dict[str, Any]]] = []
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
        """Forecast from ``state`` (7,) at ``t``; the next is due at the next multiple of the
        period after the first forecast (the loop's states come every re-plan period, so a
        forecast starts from the first state at or after its due time)."""
        from .model import forecast

        if self._t_first is None:
            self._t_first = t
        k = math.floor((t - self._t_first) / self.period_s + 1e-9) + 1
        self._next_t = self._t_first + k * self.period_s
        try:
            f = forecast(
                self.params,
                self.station,
                float(t),
                np.asarray(state, dtype=float),
                planner=self.planner,
                reserve_soc=self.reserve_soc,
                wind=self.wind,
            )
        except ValueError as exc:  # a state it cannot take (ForecastError), a sun table that does not cover it
            self._failed(f"no forecast from t = {t:.0f}: {exc}")
            return
        except Exception:  # a bug in the forecast: say so with the traceback; the run goes on
            log.exception("bug in the forecast from t = %.0f", t)
            self._failed("a forecast failed")
            return
        self._ready.append((float(t), f.summary()))

    def _failed(self, why: str) -> None:
        self.failures += 1
        log.warning("forecast: %s%s", why, "; no more forecasts in this run" if not self.enabled else "")

    def poll(self) -> list[tuple[float, dict[str, Any]]]:
        """The forecasts made since the last poll, oldest first, as (t_state, summary)."""
        out, self._ready = self._ready, []
        return out

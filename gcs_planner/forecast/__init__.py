"""Operator-side energy planning: forecasts from a state (:mod:`.model`, flown as steady
orbits by :mod:`.steady`), their figure (:mod:`.figure`) and command (:mod:`.cli`)."""

from .model import Forecast, ForecastError, forecast, forecast_many

__all__ = ["Forecast", "ForecastError", "forecast", "forecast_many"]

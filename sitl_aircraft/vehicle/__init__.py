"""The simulated vehicle, in parts whose module names say what they hold:

* :mod:`.config` -- the production configuration (TOML ``--config``): :class:`VehicleConfig` and its tables.
* :mod:`.clock` -- pacing of vehicle time (:class:`Clock`: paced, lockstep, free run), the wall
  clock it runs against (:class:`MonotonicClock`, :class:`ManualClock` for tests) and :class:`Pacer`.
* :mod:`.physics` -- the compiled model (:class:`VehicleModel`) and the truth state stepped in segments.
* :mod:`.telemetry` -- the messages the vehicle sends and their stream rates (:data:`STREAMS`).
* :mod:`.service` -- the MAVLink service: commands, parameters (:data:`PARAM_SPECS`), modes, plans, heartbeats.
* :mod:`.mission_protocol` -- the mission protocol: empty mission and rally, the station as a fence circle.
* :mod:`.mavftp` -- MAVFTP answered without a file system (a NAK, so tools fall back at once).
* :mod:`.disturbances` -- hostile conditions (:class:`Disturbances`: wind, gusts, sensor noise), the ``[disturbances]``
  table.
* :mod:`.vehicle` -- :class:`Vehicle`, the loop composing them.
"""

from .clock import Clock, ManualClock, MonotonicClock, WallClock
from .config import (
    AutopilotConfig,
    FailsafeConfig,
    LockstepConfig,
    StationConfig,
    TelemetryConfig,
    VehicleConfig,
    load_vehicle_config,
    start_time,
    vehicle_config_from_dict,
    with_station,
)
from .disturbances import Disturbances
from .physics import VehicleModel
from .service import COMPONENT_ID, PARAM_SPECS, ParamSpec
from .stats import VehicleStats
from .telemetry import STREAMS
from .vehicle import RunSummary, Vehicle

__all__ = [
    "StationConfig",
    "FailsafeConfig",
    "LockstepConfig",
    "TelemetryConfig",
    "AutopilotConfig",
    "VehicleConfig",
    "load_vehicle_config",
    "vehicle_config_from_dict",
    "start_time",
    "with_station",
    "Clock",
    "WallClock",
    "MonotonicClock",
    "ManualClock",
    "Disturbances",
    "VehicleModel",
    "Vehicle",
    "VehicleStats",
    "RunSummary",
    "ParamSpec",
    "PARAM_SPECS",
    "STREAMS",
    "COMPONENT_ID",
]

"""The counters of the vehicle's MAVLink boundary, shared by the service and the telemetry."""

from __future__ import annotations

from dataclasses import dataclass, field

__all__ = ["VehicleStats"]


@dataclass
class VehicleStats:
    """Counters of the vehicle's MAVLink boundary (also in SYS_STATUS errors_count1..4)."""

    rx_handled: int = 0
    rx_ignored: int = 0  # valid frames of messages the vehicle does not act on, or not addressed to it
    handler_errors: int = 0  # bugs met while handling a frame (logged with traceback)
    commands_unsupported: int = 0
    commands_denied: int = 0
    params_refused: int = 0
    plans_accepted: int = 0
    plans_rejected: dict[str, int] = field(default_factory=dict)
    statustext_sent: int = 0
    statustext_dropped: int = 0
    telemetry_frames: int = 0
    forecasts_taken: int = 0  # night forecasts from the ground station shown
    forecast_dropped: int = 0  # forecast values refused (sender, value, time or an inconsistent set)

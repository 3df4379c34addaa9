"""The seams of the planner loop: what a vehicle link and a record sink must offer.

:class:`gcs_planner.loop.PlannerLoop` talks to its vehicle through a :class:`PlannerLink` and
records through a :class:`RecordSink`, and asks nothing else of them: a new link (a third
autopilot protocol, a replay) implements these members and the loop does not change.  The links
today: :class:`gcs_planner.link.VehicleLink` (the hale protocol over MAVLink),
:class:`gcs_planner.standard_link.StandardLink` (ArduPlane / PX4 over standard MAVLink) and
:class:`gcs_planner.memory_link.MemoryLink` (an in-process vehicle); the sinks:
:class:`gcs_planner.log.writer.Recorder` (MCAP) and
:class:`gcs_planner.memory_link.MemoryRecorder`.  The planner's side is
:class:`gcs_planner.planners.Planner`.  ``tests/test_seams.py`` checks every implementation
against these, member by member and parameter by parameter.

Units: SI, vehicle time in UNIX s, wall time in ``time.monotonic()`` s.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any, Protocol, runtime_checkable

from gcs_planner.log.topics import EventRecord, VehicleState
from gcs_planner.wind_estimate import WindReports
from sitl_aircraft.trajectory import Trajectory

__all__ = ["PlannerLink", "RecordSink"]


@runtime_checkable
class RecordSink(Protocol):
    """Where a run's records go: ``payload`` (a mapping or dataclass of JSON-able values) on
    ``topic`` at vehicle time ``t_vehicle_s``."""

    def write(self, topic: str, payload: Any, t_vehicle_s: float, t_wall_ns: int | None = None) -> None: ...


@runtime_checkable
class PlannerLink(Protocol):
    """A vehicle as the planner loop sees it.

    Attributes:
        state: the latest accepted vehicle state, or None before the first.
        discontinuities: vehicle restarts and clock jumps seen so far (the loop re-plans from
            the vehicle's time when it changes).
        max_radius: the largest distance from the station centre of any accepted state, m.
        heartbeat_wall: wall time of the vehicle's latest heartbeat (None: none heard, or a
            link without heartbeats): a vehicle heard recently is alive though its state waits.
        params: the vehicle's parameters read so far (``LS_GRACE`` sets the lockstep wait).
        drains_while_solving: whether frames arrive on their own while the planner solves, so
            the loop reads (and records) the link during a solve; an in-process vehicle flies
            only when pumped.
        wind_reports: the wind the vehicle reported, by vehicle time (empty for a vehicle that
            reports none); the loop plans with their recent mean.
    """

    state: VehicleState | None
    heartbeat_wall: float | None
    params: Mapping[str, float]
    drains_while_solving: bool
    wind_reports: WindReports

    @property
    def discontinuities(self) -> int: ...

    @property
    def max_radius(self) -> float: ...

    def event(self, kind: str, text: str, severity: str = "info", t: float | None = None, **data: Any) -> EventRecord:
        """Record and log an event of the run (``/events``)."""

    def pump(self, timeout: float = 0.0, max_frames: int = 5000) -> int:
        """Handle what the vehicle sent (at most ``max_frames``, waiting up to ``timeout`` wall s
        for the first); the number handled."""

    def wait_for(self, predicate: Callable[[], bool], timeout_s: float, what: str) -> None:
        """Pump until ``predicate()`` holds; LinkTimeout after ``timeout_s`` wall s."""

    def wait_state(self, after: float | None = None, timeout_s: float = 30.0) -> VehicleState:
        """The first state at or after vehicle time ``after``; LinkTimeout after ``timeout_s``."""

    def state_at(self, t: float) -> VehicleState | None:
        """The accepted state at vehicle time ``t`` (a hold point), if still held."""

    def set_mode(self, name: str) -> Any:
        """Command the vehicle's mode by name (``GUIDED``, ``LOITER``)."""

    def start_plan(self, plan: Trajectory) -> Any:
        """Send ``plan`` without waiting; :meth:`finish_plan` collects the answer."""

    def finish_plan(self, up: Any, **kw: Any) -> Any:
        """The vehicle's answer to a plan sent by :meth:`start_plan` (an uplink report); raises
        PlanUplinkError when it refused or never answered."""

    def send_plan(self, plan: Trajectory, **kw: Any) -> Any:
        """:meth:`start_plan` then :meth:`finish_plan`."""

    def send_forecast(self, summary: dict[str, Any]) -> bool:
        """Show the night forecast's answer on the vehicle (False: this link cannot)."""

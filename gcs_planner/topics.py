"""What the ground station records, topic by topic: the JSON payloads of the MCAP channels.

Every payload is a flat JSON object in SI units (angles in rad, energies in J, powers in W,
times in UNIX seconds of VEHICLE time unless the key says ``wall``).  The MCAP log time of a
message is its vehicle time.  Readers (replay, report, export) use the dataclasses here to
decode the payloads; writers use ``as_dict``.

Topics
------
``/telemetry/state``   :class:`VehicleState`, one per HALE_STATE received (the truth, decoded)
``/telemetry/location`` foxglove.LocationFix (written by the recorder)
``/planner/plan``      :class:`PlanRecord`, each plan uplinked, with its whole horizon
``/planner/solve``     :class:`SolveRecord`, each planner call (NMPC statistics)
``/events``            :class:`EventRecord`, mode changes, failsafes, breaches, rejections...
``/config``            the run configuration (one message at the start)
``/params``            the vehicle's parameter set as read over MAVLink
``/mavlink/downlink``, ``/mavlink/uplink``  raw MAVLink 2 frames
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any, Mapping, TypeVar

__all__ = [
    "STATE_TOPIC",
    "PLAN_TOPIC",
    "SOLVE_TOPIC",
    "EVENT_TOPIC",
    "CONFIG_TOPIC",
    "PARAMS_TOPIC",
    "SUMMARY_TOPIC",
    "VehicleState",
    "PlanRecord",
    "SolveRecord",
    "EventRecord",
    "from_dict",
]

STATE_TOPIC = "/telemetry/state"
PLAN_TOPIC = "/planner/plan"
SOLVE_TOPIC = "/planner/solve"
EVENT_TOPIC = "/events"
CONFIG_TOPIC = "/config"
PARAMS_TOPIC = "/params"
SUMMARY_TOPIC = "/summary"


@dataclass(frozen=True)
class VehicleState:
    """The vehicle's state and power flows at vehicle time ``t`` (SI, north-east-up frame
    about the station centre, heading clockwise from north)."""

    t: float  # UNIX s (vehicle clock, simulated UTC)
    x: float  # m north of the station centre
    y: float  # m east
    h: float  # m altitude
    V: float  # m/s airspeed
    gamma: float  # rad flight-path angle
    psi: float  # rad heading
    E: float  # J battery energy
    p_solar: float = 0.0  # W
    p_required: float = 0.0  # W (propulsion + payload)
    p_battery: float = 0.0  # W, positive charging
    p_curtailed: float = 0.0  # W of solar power that did not fit
    mu: float = 0.0  # obliquity (eq. 14)
    thrust: float = 0.0  # N produced
    alpha: float = 0.0  # rad
    bank: float = 0.0  # rad
    mode: str = ""  # GUIDED, LOITER, ...
    plan_id: int = 0  # active plan
    battery_empty: bool = False
    holding: bool = False  # lockstep: the vehicle holds its clock waiting for a plan
    breaches: int = 0  # station-keeping breaches counted by the vehicle
    time_boot: float = 0.0  # s since vehicle boot

    def as_dict(self) -> dict[str, Any]:
        # flat scalars: a shallow copy (dataclasses.asdict deep-copies, 10x slower at 1 Hz)
        return dict(self.__dict__)

    @property
    def flight_state(self) -> tuple[float, float, float, float, float, float, float]:
        """(x, y, h, V, gamma, psi, E): the model's state vector."""
        return (self.x, self.y, self.h, self.V, self.gamma, self.psi, self.E)


@dataclass(frozen=True)
class PlanRecord:
    """A plan as uplinked: node times and the predicted horizon of the planner."""

    plan_id: int
    planner: str  # nmpc, orbit, state-machine, fallback-tail, fallback-orbit
    t0: float  # UNIX s of node 0
    dt: float  # s between nodes
    next_due: float  # UNIX s the next plan is due
    states: list[list[float]]  # (N+1) x [x, y, h, V, gamma, psi, E] predicted
    controls: list[list[float]]  # N x [T, alpha, phi, P_battery]
    predicted_E_end: float = 0.0  # J at the end of the horizon
    wall_solve_s: float = 0.0

    def as_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


@dataclass(frozen=True)
class SolveRecord:
    """One planner call (NMPC solve with its failure policy)."""

    plan_id: int
    planner: str
    t_start: float  # UNIX s the plan starts
    success: bool
    status: str  # IPOPT return status or the baseline's name
    iterations: int
    solve_s: float  # wall s of the successful (or last) attempt
    total_s: float  # wall s of all attempts
    attempts: int
    policy: str  # "warm", "cold-retry", "previous-tail", "orbit"
    objective: float = 0.0

    def as_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


@dataclass(frozen=True)
class EventRecord:
    """Something an operator wants to see in a log: kind, severity and a sentence."""

    kind: str  # mode, failsafe, breach, plan-rejected, plan-accepted, chunk-resent, solver-failure, vehicle-restart, clock-jump, statustext, link
    text: str
    severity: str = "info"  # info, warning, error
    data: dict[str, Any] = field(default_factory=dict)

    def as_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


T = TypeVar("T")


def from_dict(cls: type[T], data: Mapping[str, Any]) -> T:
    """Rebuild a payload dataclass from its JSON object, ignoring keys it does not know and
    turning JSON nulls (NaN when written) back into NaN for float fields."""
    names = {f.name: f for f in dataclasses.fields(cls)}  # type: ignore[arg-type]
    kwargs = {}
    for k, v in data.items():
        if k in names:
            if v is None and names[k].type in ("float", float):
                v = float("nan")
            kwargs[k] = v
    return cls(**kwargs)

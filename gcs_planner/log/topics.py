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
``/config``            the run configuration in full (one message at the start; see
                       :mod:`gcs_planner.log.run_config`)
``/params``            the vehicle's parameter set as read over MAVLink
``/summary``           the run's summary (one message at the end, :data:`SUMMARY_FIELDS`)
``/mission/coverage``  :class:`CoverageRecord`, the sensor's coverage at each state (a surveillance
                       rehearsal; written by the recorder from ``/telemetry/state``)
``/mavlink/downlink``, ``/mavlink/uplink``  raw MAVLink 2 frames

Schemas: every JSON channel's JSON Schema is generated from the payload dataclass
(:func:`json_schema`): field types from the annotations, and a unit and a description per
field from the field's ``metadata`` (``unit``, ``doc``) or else from the table registered next
to the dataclass with :func:`document` (:data:`FIELD_DOCS`).
"""

from __future__ import annotations

import dataclasses
import types
import typing
from dataclasses import dataclass, field
from typing import Any, Mapping, TypeVar

from sitl_aircraft.layout import CONTROL, STATE, Layout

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
    "EVENT_DATA_FIELDS",
    "ForecastRecord",
    "FORECAST_TOPIC",
    "COVERAGE_TOPIC",
    "DOWNLINK_TOPIC",
    "UPLINK_TOPIC",
    "LOCATION_TOPIC",
    "FRAME_SCHEMA_NAME",
    "CoverageRecord",
    "CoverageMeter",
    "from_dict",
    "FIELD_DOCS",
    "SUMMARY_FIELDS",
    "document",
    "field_doc",
    "field_unit",
    "json_schema",
    "layout_rows",
    "table_schema",
]

STATE_TOPIC = "/telemetry/state"
PLAN_TOPIC = "/planner/plan"
SOLVE_TOPIC = "/planner/solve"
EVENT_TOPIC = "/events"
CONFIG_TOPIC = "/config"
PARAMS_TOPIC = "/params"
SUMMARY_TOPIC = "/summary"
FORECAST_TOPIC = "/planner/forecast"
COVERAGE_TOPIC = "/mission/coverage"
#: Raw MAVLink 2 frames received from the vehicle, and sent to it (:data:`FRAME_SCHEMA_NAME`).
DOWNLINK_TOPIC = "/mavlink/downlink"
UPLINK_TOPIC = "/mavlink/uplink"
#: ``foxglove.LocationFix`` positions.
LOCATION_TOPIC = "/telemetry/location"
#: Schema of the raw-frame channels: JSON objects whose ``frame`` is the MAVLink frame, base64
#: (docs/recording.md, "The raw MAVLink frames").
FRAME_SCHEMA_NAME = "hale.MavlinkFrame"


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
    def model_state(self) -> tuple[float, ...]:
        """The model's state vector in the :data:`~sitl_aircraft.layout.STATE` order (x, y, h, V,
        gamma, psi, E); the field names are the layout's."""
        from sitl_aircraft.layout import STATE

        return tuple(getattr(self, name) for name in STATE.names)

    @property
    def guidance(self) -> tuple[float, float, float]:
        """What the autopilot last commanded, in the :data:`~sitl_aircraft.layout.CONTROL`
        guidance order (thrust N, alpha rad, bank rad)."""
        return (self.thrust, self.alpha, self.bank)


#: Field -> (unit, description) of the payload dataclasses; filled by :func:`document` next
#: to each dataclass.  A field's own ``metadata`` (``unit``, ``doc``) takes precedence.
FIELD_DOCS: dict[type, dict[str, tuple[str, str]]] = {}


def document(cls: type, docs: Mapping[str, tuple[str, str]]) -> None:
    """Register the (unit, description) of the fields of ``cls`` (units: SI symbols, ``-`` for
    a dimensionless number, ``""`` for text and flags)."""
    FIELD_DOCS.setdefault(cls, {}).update(docs)


document(
    VehicleState,
    {
        "t": ("s", "vehicle time, UNIX seconds (simulated UTC)"),
        "x": ("m", "position north of the station centre"),
        "y": ("m", "position east of the station centre"),
        "h": ("m", "altitude"),
        "V": ("m/s", "airspeed"),
        "gamma": ("rad", "flight-path angle"),
        "psi": ("rad", "heading, clockwise from north"),
        "E": ("J", "battery energy"),
        "p_solar": ("W", "solar power into the electrical system"),
        "p_required": ("W", "power required (propulsion + payload)"),
        "p_battery": ("W", "battery power, positive charging"),
        "p_curtailed": ("W", "solar power that did not fit into the battery"),
        "mu": ("-", "obliquity of the sun on the panel (eq. 14)"),
        "thrust": ("N", "thrust produced"),
        "alpha": ("rad", "angle of attack"),
        "bank": ("rad", "bank angle"),
        "mode": ("", "flight mode (GUIDED, LOITER, ...)"),
        "plan_id": ("-", "id of the plan being flown"),
        "battery_empty": ("", "the battery is empty"),
        "holding": ("", "lockstep: the vehicle holds its clock waiting for a plan"),
        "breaches": ("-", "station-keeping breaches counted by the vehicle"),
        "time_boot": ("s", "vehicle time since boot"),
    },
)


def layout_rows(rows: Any, layout: Layout, what: str) -> list[list[Any]]:
    """The rows of a recorded matrix as lists in ``layout``'s order: from the objects a
    recording holds (component name -> value; a missing one is None) or from the lists of an
    older recording (returned as they are).

    Raises:
        TypeError: ``rows`` is not a list of objects or of lists (names ``what``).
    """
    if not isinstance(rows, list):
        raise TypeError(f"{what}: expected a list of rows, got {type(rows).__name__}")
    if not rows or not isinstance(rows[0], Mapping):
        if not all(isinstance(r, list) for r in rows):
            raise TypeError(f"{what}: expected rows as objects or lists")
        return rows  # the older form: lists in the layout's order
    names = layout.names
    if not all(isinstance(r, Mapping) for r in rows):
        raise TypeError(f"{what}: expected every row as an object")
    return [[r.get(n) for n in names] for r in rows]


def _row_objects(rows: list[list[Any]], layout: Layout) -> list[dict[str, Any]]:
    names = layout.names
    return [dict(zip(names, r)) for r in rows]


@dataclass(frozen=True)
class PlanRecord:
    """A plan as uplinked: node times and the predicted horizon of the planner.

    ``states`` and ``controls`` are held as rows of numbers in the
    :data:`~sitl_aircraft.layout.STATE` and :data:`~sitl_aircraft.layout.CONTROL` order and
    recorded (:meth:`as_dict`) as one object per node named by those layouts (``{"x": ..,
    "y": .., ...}``), so that viewers show each component with its unit; both forms are accepted
    when a record is built (recordings before the named rows hold lists)."""

    plan_id: int
    planner: str  # nmpc, orbit, state-machine, or the policy that replaced it: previous-tail, orbit
    t0: float  # UNIX s of node 0
    dt: float  # s between nodes
    next_due: float  # UNIX s the next plan is due
    states: list[list[float]] = field(metadata={"layout": STATE})  # (N+1) x [x, y, h, V, gamma, psi, E] predicted
    controls: list[list[float]] = field(metadata={"layout": CONTROL})  # N x [T, alpha, bank, P_battery]
    predicted_E_end: float = 0.0  # J at the end of the horizon
    wall_solve_s: float = 0.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "states", layout_rows(self.states, STATE, "plan states"))
        object.__setattr__(self, "controls", layout_rows(self.controls, CONTROL, "plan controls"))

    def as_dict(self) -> dict[str, Any]:
        """The recorded form: the rows as objects named by the layouts (a shallow copy
        otherwise: dataclasses.asdict deep-copies, 8-16 ms a plan, 10-20 s a day)."""
        d = dict(self.__dict__)
        d["states"] = _row_objects(self.states, STATE)
        d["controls"] = _row_objects(self.controls, CONTROL)
        return d

    @classmethod
    def of(cls, traj: Any, planner: str, wall_solve_s: float = 0.0) -> "PlanRecord":
        """The record of an uplinked :class:`~sitl_aircraft.trajectory.Trajectory`."""
        d = traj.as_dict()
        return cls(planner=planner, predicted_E_end=float(traj.states[-1, STATE.E]), wall_solve_s=wall_solve_s, **d)

    def trajectory(self) -> Any:
        """The recorded plan as a :class:`~sitl_aircraft.trajectory.Trajectory`."""
        from sitl_aircraft.trajectory import Trajectory

        return Trajectory.from_dict(dataclasses.asdict(self))


document(
    PlanRecord,
    {
        "plan_id": ("-", "plan id (grows with the start time)"),
        "planner": (
            "",
            "planner that made the plan: nmpc, orbit, state-machine, or the failure policy's previous-tail, orbit",
        ),
        "t0": ("s", "vehicle time of node 0, UNIX seconds"),
        "dt": ("s", "time between nodes"),
        "next_due": ("s", "vehicle time the next plan is due, UNIX seconds"),
        "states": (
            "",
            "predicted states at the nodes t0 + i dt, i = 0..N: one object per node (the state layout: x, y, "
            "h, V, gamma, psi, E)",
        ),
        "controls": (
            "",
            "planned controls, held from node i to i+1, i = 0..N-1: one object per interval (the control layout: T, "
            "alpha, bank, P_battery)",
        ),
        "predicted_E_end": ("J", "predicted battery energy at the end of the horizon"),
        "wall_solve_s": ("s", "wall time of the solve that made the plan"),
    },
)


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
    wind_north: float = 0.0  # m/s, the wind the planner flew at the plan's start (towards north)
    wind_east: float = 0.0  # m/s, towards east

    def as_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


document(
    SolveRecord,
    {
        "plan_id": ("-", "id of the plan solved for"),
        "planner": ("", "planner called"),
        "t_start": ("s", "vehicle time the plan starts, UNIX seconds"),
        "success": ("", "the solve succeeded"),
        "status": ("", "IPOPT return status or the baseline's name"),
        "iterations": ("-", "solver iterations"),
        "solve_s": ("s", "wall time of the successful (or last) attempt"),
        "total_s": ("s", "wall time of all attempts"),
        "attempts": ("-", "attempts made"),
        "policy": ("", "failure policy taken: warm, cold-retry, previous-tail, orbit"),
        "objective": ("MJ", "objective value (scaled total energy)"),
        "wind_north": ("m/s", "wind the planner flew at the plan's start and altitude, towards north"),
        "wind_east": ("m/s", "wind the planner flew at the plan's start and altitude, towards east"),
    },
)


#: Key -> (unit, description, JSON type) of what an event's ``data`` may hold (which keys
#: depends on the kind); the ``hale.Event`` schema lists them.
EVENT_DATA_FIELDS: Mapping[str, tuple[str, str, str]] = {
    "pid": ("-", "process id of the vehicle (kind vehicle)", "integer"),
    "plan_id": ("-", "plan concerned (solver-failure, chunk-resent, ack-overruled)", "integer"),
    "planner": ("", "planner that was called (solver-failure)", "string"),
    "policy": ("", "failure policy flown (solver-failure)", "string"),
    "chunks": ("-", "indices of the plan chunks resent (chunk-resent)", "integer[]"),
    "margin_MJ": ("MJ", "night margin of the forecast (forecast)", "number"),
    "mav_severity": ("-", "the vehicle's MAV_SEVERITY of the message, 0 emergency to 7 debug (statustext)", "integer"),
    "dropped": ("-", "frames dropped since the last such event (link)", "integer"),
    "rx_dropped_foreign": (
        "-",
        "frames dropped as not from the bound vehicle so far, as the summary counts them (link)",
        "integer",
    ),
    "rx_bad_signature": (
        "-",
        "frames with a wrong, missing or replayed signature so far, as the summary counts them (link)",
        "integer",
    ),
    "sender": ("", "HOST:PORT of the last refused sender (link)", "string"),
    "wait_s": ("s", "wall time the ground station waits for the vehicle in lockstep (link)", "number"),
    "ls_grace": ("s", "the vehicle's lockstep grace LS_GRACE (link)", "number"),
}


@dataclass(frozen=True)
class EventRecord:
    """Something an operator wants to see in a log: kind, severity and a sentence."""

    # mode, plan-rejected, chunk-resent, solver-failure, resync, vehicle-restart, clock-jump, statustext, link, vehicle
    kind: str
    text: str
    severity: str = "info"  # info, warning, error
    data: dict[str, Any] = field(default_factory=dict, metadata={"keys": EVENT_DATA_FIELDS})

    def as_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


document(
    EventRecord,
    {
        "kind": (
            "",
            "mode, plan-rejected, chunk-resent, solver-failure, resync, vehicle-restart, clock-jump, "
            "statustext (failsafes and breaches, as the vehicle reports them), link, vehicle (its process)",
        ),
        "text": ("", "what happened, one sentence"),
        "severity": ("", "info, warning or error"),
        "data": ("", "details of the event (keys depend on the kind)"),
    },
)


@dataclass(frozen=True)
class ForecastRecord:
    """An energy forecast the ground station made in the loop from a measured state
    (:mod:`gcs_planner.forecast`): the answer of ``gcs-planner forecast`` for it."""

    t_state: float  # UNIX s of the state it starts from
    planner: str
    hours: float
    E_start_MJ: float
    E_end_MJ: float
    E_min_MJ: float
    t_min_utc: str
    reserve_MJ: float
    margin_MJ: float
    survives: bool
    t_full_utc: str | None = None
    t_empty_utc: str | None = None
    E_sunset_MJ: float | None = None
    t_sunset_utc: str | None = None
    t_end_utc: str = ""
    wall_s: float = 0.0

    @classmethod
    def of(cls, t_state: float, summary: dict[str, Any]) -> "ForecastRecord":
        names = {f.name for f in dataclasses.fields(cls)} - {"t_state"}
        return cls(t_state=t_state, **{k: summary[k] for k in names if k in summary})

    def as_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


document(
    ForecastRecord,
    {
        "t_state": ("s", "vehicle time of the state the forecast starts from, UNIX seconds"),
        "planner": ("", "strategy flown in the forecast (state-machine)"),
        "hours": ("h", "length of the forecast (through the coming night)"),
        "E_start_MJ": ("MJ", "battery at the start"),
        "E_end_MJ": ("MJ", "battery at the end"),
        "E_min_MJ": ("MJ", "lowest battery"),
        "t_min_utc": ("", "when the battery is lowest, ISO 8601 UTC"),
        "reserve_MJ": ("MJ", "reserve the battery must keep"),
        "margin_MJ": ("MJ", "lowest battery above the reserve; negative: energy missing"),
        "survives": ("", "never below the reserve, never empty"),
        "t_full_utc": ("", "first time the battery is full, ISO 8601 UTC, or null"),
        "t_empty_utc": ("", "the battery runs out, ISO 8601 UTC, or null"),
        "E_sunset_MJ": ("MJ", "battery at the first sunset of the forecast, or null"),
        "t_sunset_utc": ("", "that sunset, ISO 8601 UTC, or null"),
        "t_end_utc": ("", "end of the forecast, ISO 8601 UTC"),
        "wall_s": ("s", "wall time the forecast took"),
    },
)


#: Key -> (unit, description) of the ``/summary`` payload (``runs.summary.summarise``).
SUMMARY_FIELDS: Mapping[str, tuple[str, str]] = {
    "season": ("", "season flown (null when a date or an exact start was flown)"),
    "planner": ("", "planner"),
    "hours": ("h", "vehicle time flown"),
    "E_end_MJ": ("MJ", "battery energy at the end"),
    "E_end_kWh": ("kWh", "battery energy at the end"),
    "TE_end_MJ": ("MJ", "total energy at the end, E + m g (h - h_min)"),
    "h_end_m": ("m", "altitude at the end"),
    "max_radius_m": ("m", "largest distance from the station centre"),
    "wall_s": ("s", "wall time of the run"),
    "n_solves": ("-", "planner calls"),
    "n_failed": ("-", "planner calls that were not a first-attempt warm solve"),
    "n_unrecovered": ("-", "NMPC calls that fell back to the previous tail or an orbit"),
    "n_rejected": ("-", "plans the vehicle rejected"),
    "n_plans": ("-", "plans uplinked"),
    "plans_flown": ("-", "distinct plans the vehicle reported flying (HALE_STATE active_plan_id); 0 fails the run"),
    "failsafe_s": ("s", "vehicle time flown in LOITER (failsafe, or commanded when no plan got through)"),
    "failsafe_share": ("-", "failsafe_s over the vehicle time spanned; above 0.1 (FAILSAFE_SHARE_MAX) fails the run"),
    "stalls": ("-", "waits in which the live vehicle did not reach a plan's start (re-planned from its time)"),
    "aborted": ("", "why the loop ended early with a live vehicle (null: it did not)"),
    "n_forecasts": ("-", "energy forecasts through the coming night made in the loop (/planner/forecast)"),
    "forecast_margin_min_MJ": ("MJ", "smallest night margin of those forecasts (null: none made)"),
    "solve_s_p50": ("s", "median wall time of a successful solve"),
    "solve_s_p95": ("s", "95th percentile wall time of a successful solve"),
    "solve_s_max": ("s", "longest successful solve, wall time"),
    "iterations_mean": ("-", "mean solver iterations"),
    "iterations_max": ("-", "most solver iterations"),
    "nmpc_compiled": ("-", "whether the NMPC's functions ran compiled for this machine (null: no NMPC in the run)"),
    "nmpc_compile_s": (
        "s",
        "wall time this run spent compiling them (part of wall_s; 0: compiled before, or not compiled)",
    ),
    "frames_rx": ("-", "MAVLink frames received"),
    "frames_tx": ("-", "MAVLink frames sent"),
    "frames_per_s": ("1/s", "MAVLink frames per wall second"),
    "link_cpu_s": (
        "s",
        "CPU time the ground station spent receiving, verifying, decoding, handling and recording "
        "frames (its link's pump)",
    ),
    "vehicle_breaches": ("-", "station-keeping breaches counted by the vehicle"),
    "breaches": (
        "-",
        "station-keeping breaches (station radius, altitude band) during the run; any makes the exit status 1",
    ),
    "battery_empty": (
        "",
        "UTC ISO 8601 of the first state with an empty battery, then a best-effort glide (null: never); "
        "makes the exit status 1",
    ),
    "interrupted": ("", "the run was interrupted (Ctrl-C)"),
    "mcap": ("", "path of the recording"),
    "mcap_bytes": ("B", "size of the recording when the summary was written"),
    "date": ("", "local (standard-time) date of the start at the site"),
    "t_start_utc": ("", "start, ISO 8601 UTC"),
    "latitude_deg": ("deg", "station latitude"),
    "longitude_deg": ("deg", "station longitude (east positive)"),
    "utc_offset_h": ("h", "local standard time minus UTC at the site"),
    "station_radius_m": ("m", "soft station radius kept (the orbit's)"),
    "signing": ("", "the link was signed (MAVLink 2 signing both ways)"),
    "rx_dropped_foreign": (
        "-",
        "frames dropped as not from the bound vehicle (other endpoint, sysid or compid; before its heartbeat)",
    ),
    "rx_bad_signature": ("-", "frames dropped for a wrong or missing signature, or a replayed timestamp"),
    "states_rejected": ("-", "HALE_STATEs dropped as non-finite or outside the flight envelope"),
    "state_jumps": ("-", "HALE_STATEs dropped as out of reach of the previous state"),
    "rebinds": ("-", "times a correctly signed vehicle heartbeat moved the binding to a new endpoint"),
    "objective": ("", "the NMPC's objective: energy, coverage or coverage+energy (null: another planner)"),
    "coverage_kms": (
        "km*s",
        "coverage integral of Hosseini & Mesbahi eq. (13) over the run, /mission/coverage (null: not recorded)",
    ),
    "station_held": (
        "-",
        "whether the station was held: no known wind beyond what any allowed altitude holds, and "
        "the vehicle inside the hard radius at the end",
    ),
    "t_station_lost_utc": ("-", "when the station was lost (ISO 8601 UTC; null: held)"),
    "station_lost_reason": ("", "why the station was lost (null: held)"),
}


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


# ------------------------------------------------------------------------------ JSON Schema
def field_doc(cls: type, name: str) -> tuple[str, str]:
    """(unit, description) of field ``name`` of dataclass ``cls``: from the field's metadata
    (``unit``, ``doc``), else from :data:`FIELD_DOCS`, else ``("", "")``."""
    fields = {f.name: f for f in dataclasses.fields(cls)}  # type: ignore[arg-type]
    table = FIELD_DOCS.get(cls, {}).get(name, ("", ""))
    f = fields.get(name)
    meta = f.metadata if f is not None else {}
    return str(meta.get("unit", table[0])), str(meta.get("doc", table[1]))


def field_unit(cls: type, name: str) -> str:
    """The unit of field ``name`` of ``cls`` (``""`` if it has none)."""
    return field_doc(cls, name)[0]


def _describe(unit: str, doc: str) -> str:
    if unit and unit not in ("-", "SI"):
        return f"{doc} [{unit}]" if doc else f"[{unit}]"
    return doc


def _type_schema(hint: Any, depth: int = 0) -> dict[str, Any]:
    """JSON Schema of a Python type annotation (dataclasses nested, Optional collapsed)."""
    if depth > 8:
        return {}
    origin = typing.get_origin(hint)
    args = typing.get_args(hint)
    if origin in (typing.Union, types.UnionType):
        inner = [a for a in args if a is not type(None)]
        return _type_schema(inner[0], depth + 1) if len(inner) == 1 else {}
    if origin is typing.Literal:
        return {"enum": list(args)}
    if origin is typing.ClassVar:
        return {}
    if dataclasses.is_dataclass(hint) and isinstance(hint, type):
        return json_schema(hint, _depth=depth + 1)
    if hint is bool:
        return {"type": "boolean"}
    if hint is int:
        return {"type": "integer"}
    if hint is float:
        return {"type": "number"}
    if hint is str:
        return {"type": "string"}
    if hint in (list, tuple, set, frozenset) or origin in (list, tuple, set, frozenset, typing.Sequence):
        items = [a for a in args if a is not Ellipsis]
        out: dict[str, Any] = {"type": "array"}
        if items and (len(set(map(repr, items))) == 1):
            out["items"] = _type_schema(items[0], depth + 1)
        if origin is tuple and items and Ellipsis not in args:
            out["minItems"] = out["maxItems"] = len(items)
        return out
    if hint in (dict, Mapping) or origin in (dict, Mapping, typing.Mapping):
        out = {"type": "object"}
        if len(args) == 2 and args[1] is not Any:
            out["additionalProperties"] = _type_schema(args[1], depth + 1)
        return out
    import pathlib

    if isinstance(hint, type) and issubclass(hint, pathlib.PurePath):
        return {"type": "string"}
    return {}


def json_schema(
    cls: type, *, title: str | None = None, description: str | None = None, _depth: int = 0
) -> dict[str, Any]:
    """The JSON Schema of dataclass ``cls`` as recorded (``dataclasses.asdict``): one property
    per field with its JSON type, its ``unit`` and a ``description`` ending in the unit;
    nested dataclasses become nested objects.  Floats that are not finite are recorded as
    null (said in the description of the object)."""
    hints = typing.get_type_hints(cls)  # every payload's annotations resolve (tests check each schema)
    props: dict[str, Any] = {}
    required: list[str] = []
    for f in dataclasses.fields(cls):  # type: ignore[arg-type]
        unit, doc = field_doc(cls, f.name)
        prop = dict(_type_schema(hints.get(f.name, Any), _depth))
        desc = _describe(unit, doc)
        if desc:
            prop["description"] = desc
        if unit:
            prop["unit"] = unit
        choices = f.metadata.get("choices") if f.metadata else None
        if choices:
            prop["enum"] = list(choices)
        layout = f.metadata.get("layout") if f.metadata else None
        if layout is not None:  # rows of a matrix, recorded as objects named by the layout
            prop = {**prop, "type": "array", "items": _layout_schema(layout)}
        keys = f.metadata.get("keys") if f.metadata else None
        if keys:  # a free-form mapping whose possible keys are documented
            prop["properties"] = _keys_schema(keys)
            prop["additionalProperties"] = True
        props[f.name] = prop
        if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:  # type: ignore[misc]
            required.append(f.name)
    doc = (cls.__doc__ or "").strip()
    if doc.startswith(f"{cls.__name__}("):  # the dataclass's generated signature
        doc = ""
    schema: dict[str, Any] = {"type": "object"}
    if title or _depth == 0:
        schema["title"] = title or cls.__name__
    text = description if description is not None else " ".join(doc.split())
    if text:
        schema["description"] = text
    schema["properties"] = props
    if required:
        schema["required"] = required
    return schema


def _layout_schema(layout: Layout) -> dict[str, Any]:
    """Object schema of one row of ``layout``: every component a number with its unit."""
    props = {}
    for f in layout.fields:
        props[f.name] = {"type": "number", "description": _describe(f.unit, f.doc), "unit": f.unit}
    return {"type": "object", "title": layout.title, "properties": props, "required": list(layout.names)}


def _keys_schema(keys: Mapping[str, tuple[str, str, str]]) -> dict[str, Any]:
    """Properties of a table key -> (unit, description, JSON type; ``T[]``: array of T)."""
    props: dict[str, Any] = {}
    for key, (unit, doc, kind) in keys.items():
        prop: dict[str, Any] = (
            {"type": "array", "items": {"type": kind[:-2]}} if kind.endswith("[]") else {"type": kind}
        )
        desc = _describe(unit, doc)
        if desc:
            prop["description"] = desc
        if unit:
            prop["unit"] = unit
        props[key] = prop
    return props


def table_schema(
    title: str,
    description: str,
    table: Mapping[str, tuple[str, str]],
    types_: Mapping[str, Mapping[str, Any]] | None = None,
) -> dict[str, Any]:
    """An object schema listing the keys of ``table`` (key -> (unit, description)), for
    payloads without a dataclass (``/summary``, ``/params``); more keys are allowed."""
    props: dict[str, Any] = {}
    for key, (unit, doc) in table.items():
        prop = dict((types_ or {}).get(key, {}))
        desc = _describe(unit, doc)
        if desc:
            prop["description"] = desc
        if unit:
            prop["unit"] = unit
        props[key] = prop
    return {
        "title": title,
        "description": description,
        "type": "object",
        "properties": props,
        "additionalProperties": True,
    }


@dataclass(frozen=True)
class CoverageRecord:
    """The surveillance sensor's coverage at one vehicle state (Hosseini & Mesbahi 2013): the
    coverage range c(h) of eq. (1) (exact, unsmoothed) and the coverage integral C of eq. (13)
    from the run's first state to ``t`` (trapezoid over the states received), in m*s and in
    the paper's "km" (km*s)."""

    t: float
    h: float
    c_m: float
    C_ms: float
    C_kms: float

    def as_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


document(
    CoverageRecord,
    {
        "t": ("s", "vehicle time of the state, UNIX seconds"),
        "h": ("m", "altitude of the state"),
        "c_m": ("m", "coverage range c(h) of Hosseini & Mesbahi eq. (1), exact"),
        "C_ms": ("m*s", "coverage integral of eq. (13) since the run's first state (trapezoid over the states)"),
        "C_kms": ("km*s", 'the same in the paper\'s unit (its "km")'),
    },
)


class CoverageMeter:
    """Integrates the coverage of eq. (13) over the states of a run: ``feed(t, h)`` returns
    the :class:`CoverageRecord` of that state (c(h) exact, eq. 1; C by the trapezoid rule over
    the states fed, in vehicle time order; a state not later than the last adds nothing)."""

    def __init__(self, sensor: Any) -> None:
        self.sensor = sensor
        self.C_ms = 0.0
        self._last: tuple[float, float] | None = None

    def feed(self, t: float, h: float) -> CoverageRecord:
        from sitl_aircraft.model.sensor import coverage_range_exact

        c = float(coverage_range_exact(float(h), self.sensor))
        if self._last is not None and t > self._last[0]:
            self.C_ms += 0.5 * (c + self._last[1]) * (t - self._last[0])
        if self._last is None or t > self._last[0]:
            self._last = (float(t), c)
        return CoverageRecord(t=float(t), h=float(h), c_m=c, C_ms=self.C_ms, C_kms=self.C_ms / 1e3)

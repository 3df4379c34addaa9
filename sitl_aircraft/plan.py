"""Plans on the wire: validation, HALE_PLAN_CHUNK encoding and the vehicle's reassembly.

A plan is a :class:`~sitl_aircraft.trajectory.Trajectory` (8 s nodes over the 15 min horizon,
vehicle time) with a ``plan_id`` and ``next_due``, the time the ground station sends the next
plan (t0 + 80 s): the vehicle flies a plan until a newer one starts, and in lockstep holds its
clock at ``next_due`` until the next plan arrives.

On the wire (dialect :mod:`sitl_aircraft.dialect`): HALE_PLAN_CHUNK messages of up to 6 nodes
each (:func:`encode_plan`), acknowledged with HALE_PLAN_ACK.  The vehicle reassembles them with
:class:`PlanAssembler` and checks the result with :func:`validate_plan`; both raise
:class:`PlanRejected` with a ``HALE_PLAN_RESULT`` reason code.

Protocol rules the assembler enforces (the ground station must follow them):

* plan ids increase modulo 2^32 (4294967295 is followed by 1); id 0 is reserved; chunk
  ``k`` carries nodes ``6k .. 6k+5``;
* every chunk repeats the plan header (t0, dt, next_due, chunk_count, node_total) exactly;
* an identical repeat of a chunk is harmless (lost acks make resends normal); a repeat with
  different content is rejected (DUPLICATE_OR_INCONSISTENT) and the partial plan dropped;
* missing chunks are reported (MISSING_CHUNKS with ``missing``) when the chunk with the highest
  index still awaited arrives: first the last chunk of the plan, after a report the highest
  missing one.  So the ground station resends the missing chunks in increasing order and
  gets a new report, or the ACCEPTED ack, after the last of them.  Resending any chunk of a
  plan that was already accepted answers ACCEPTED again.
"""

from __future__ import annotations

import math
from collections import OrderedDict
from dataclasses import dataclass
from typing import Any

import numpy as np

from .dialect import MAX_CHUNKS, NODES_PER_CHUNK, hale
from .layout import CONTROL, STATE
from .params import AircraftParams
from .trajectory import Trajectory

__all__ = [
    "PlanRejected",
    "PlanResult",
    "validate_plan",
    "encode_plan",
    "decode_chunk_header",
    "PlanAssembler",
    "STATE_FIELDS",
    "CONTROL_FIELDS",
    "MAX_PLAN_DURATION_S",
    "PLAN_MARGINS",
    "plan_id_newer",
    "next_plan_id",
]

#: Plan-chunk field names of the flight states and guidance controls, in layout order.
STATE_FIELDS = ("x", "y", "h", "V", "gamma", "psi")
CONTROL_FIELDS = ("thrust", "alpha", "bank")
_FLIGHT, _GUIDANCE = STATE.flight, CONTROL.guidance  # type: ignore[attr-defined]
#: Longest plan horizon accepted by default, s (64 chunks of 6 nodes at 8 s would be 51 min).
MAX_PLAN_DURATION_S = 3600.0
_DT_RANGE = (0.1, 600.0)  # s


class PlanResult:
    """HALE_PLAN_RESULT codes of the dialect (ints, as on the wire)."""

    ACCEPTED = hale.HALE_PLAN_RESULT_ACCEPTED
    NAN_OR_INF = hale.HALE_PLAN_RESULT_NAN_OR_INF
    OUT_OF_LIMITS = hale.HALE_PLAN_RESULT_OUT_OF_LIMITS
    START_IN_PAST = hale.HALE_PLAN_RESULT_START_IN_PAST
    MISSING_CHUNKS = hale.HALE_PLAN_RESULT_MISSING_CHUNKS
    DUPLICATE_OR_INCONSISTENT = hale.HALE_PLAN_RESULT_DUPLICATE_OR_INCONSISTENT
    UNKNOWN_PLAN = hale.HALE_PLAN_RESULT_UNKNOWN_PLAN
    TOO_LONG = hale.HALE_PLAN_RESULT_TOO_LONG
    BAD_TIMING = hale.HALE_PLAN_RESULT_BAD_TIMING
    BAD_SIGNATURE = hale.HALE_PLAN_RESULT_BAD_SIGNATURE

    @staticmethod
    def name(code: int) -> str:
        """Short name of a result code (``"MISSING_CHUNKS"``), or ``"UNKNOWN_<n>"``."""
        entry = hale.enums["HALE_PLAN_RESULT"].get(code)
        return entry.name.removeprefix("HALE_PLAN_RESULT_") if entry is not None else f"UNKNOWN_{code}"


class PlanRejected(Exception):
    """A plan (or one of its chunks) is refused.

    ``reason`` is the HALE_PLAN_RESULT code, ``text`` a message for the operator (also sent as
    STATUSTEXT), ``plan_id`` the plan concerned, ``missing`` the missing chunk indices (for
    MISSING_CHUNKS) and ``chunk_count`` the number of chunks the vehicle expects (0: unknown).
    """

    def __init__(
        self, reason: int, text: str, *, plan_id: int = 0, missing: tuple[int, ...] = (), chunk_count: int = 0
    ) -> None:
        super().__init__(f"plan {plan_id} rejected ({PlanResult.name(reason)}): {text}")
        self.reason = int(reason)
        self.text = text
        self.plan_id = int(plan_id)
        self.missing = tuple(missing)
        self.chunk_count = int(chunk_count)

    @property
    def missing_mask(self) -> int:
        """The missing chunks as the 64-bit mask of HALE_PLAN_ACK."""
        mask = 0
        for k in self.missing:
            if 0 <= k < MAX_CHUNKS:
                mask |= 1 << k
        return mask


#: Margins of a plan's states beyond the aircraft's envelope (:func:`validate_plan`): a plan
#: starts from a measured or predicted state, which noise, wind or a glide on an empty battery
#: may put a little outside the envelope; anything beyond these is no plan for this aircraft.
PLAN_MARGINS = {
    "h": 1000.0,  # m below limits.h_min and above limits.h_max
    "gamma": math.radians(5.0),  # rad beyond limits.gamma_max
    "radius": 1500.0,  # m beyond the hard station radius (STN_RADIUS on the vehicle)
}
#: Airspeed range of plan states, m/s (the NMPC's default bounds are 15-60 m/s).
PLAN_V_RANGE = (10.0, 80.0)
#: Largest |heading| of plan states, rad (headings are continuous within a plan, not wrapped).
PLAN_PSI_MAX = 1000.0
#: Serial-number arithmetic of plan ids (RFC 1982 on 32 bits).
PLAN_ID_MODULUS = 2**32


def plan_id_newer(a: int, b: int) -> bool:
    """True if plan id ``a`` is newer than ``b`` modulo 2^32: ``a - b`` mod 2^32 in (0, 2^31).
    So 1 is newer than 4294967295 (the ids wrap around), and an id 2^31 or more behind is older."""
    d = (int(a) - int(b)) % PLAN_ID_MODULUS
    return 0 < d < PLAN_ID_MODULUS // 2


def next_plan_id(pid: int) -> int:
    """The id after ``pid`` modulo 2^32, skipping the reserved 0."""
    n = (int(pid) + 1) % PLAN_ID_MODULUS
    return n or 1


def validate_plan(
    plan: Trajectory,
    params: AircraftParams,
    now: float,
    *,
    max_age_s: float,
    max_duration_s: float = MAX_PLAN_DURATION_S,
    station_radius: float | None = None,
    glide: bool = False,
) -> None:
    """Check a complete plan against the aircraft limits at vehicle time ``now`` (UNIX s).
    ``glide``: the vehicle's battery is empty, so the altitude band is relaxed down to the
    ground (0 m): a best-effort glide below h_min is accepted, not refused as OUT_OF_LIMITS.

    Raises :class:`PlanRejected` with: NAN_OR_INF (any non-finite value; the last node's
    controls do not exist), UNKNOWN_PLAN (id 0), BAD_TIMING (dt outside [0.1, 600] s, next_due
    outside (t0, t_end], t0 further ahead of ``now`` than the plan's own horizon), TOO_LONG
    (horizon over ``max_duration_s``), START_IN_PAST (t0 more than ``max_age_s`` before ``now``,
    or the plan already ended), OUT_OF_LIMITS (thrust, alpha, bank outside the flight envelope
    by more than float32 rounding; states outside the envelope plus :data:`PLAN_MARGINS`:
    h_min - 1 km <= h <= h_max + 1 km, 10 <= V <= 80 m/s, |gamma| <= gamma_max + 5 deg, distance
    from the centre <= ``station_radius`` (default ``limits.station_radius_hard``) + 1.5 km,
    |psi| <= 1000 rad).
    """
    pid = plan.plan_id
    if pid <= 0 or pid >= PLAN_ID_MODULUS:
        raise PlanRejected(PlanResult.UNKNOWN_PLAN, f"plan id {pid} is reserved or does not fit 32 bits", plan_id=pid)
    scalars = np.array([plan.t0, plan.dt, plan.next_due])
    states, controls = plan.states[:, _FLIGHT], plan.controls[:, _GUIDANCE]  # what the vehicle flies
    if not (np.isfinite(scalars).all() and np.isfinite(states).all() and np.isfinite(controls).all()):
        bad = "states" if not np.isfinite(states).all() else "controls" if not np.isfinite(controls).all() else "timing"
        raise PlanRejected(PlanResult.NAN_OR_INF, f"non-finite value in the {bad}", plan_id=pid)
    if not (_DT_RANGE[0] <= plan.dt <= _DT_RANGE[1]):
        raise PlanRejected(
            PlanResult.BAD_TIMING, f"dt = {plan.dt} s outside [{_DT_RANGE[0]}, {_DT_RANGE[1]}] s", plan_id=pid
        )
    if not (plan.t0 < plan.next_due <= plan.t_end + 1e-6):
        raise PlanRejected(
            PlanResult.BAD_TIMING,
            f"next_due {plan.next_due:.3f} outside (t0, t_end] = ({plan.t0:.3f}, {plan.t_end:.3f}]",
            plan_id=pid,
        )
    if plan.t_end - plan.t0 > max_duration_s + 1e-6:
        raise PlanRejected(
            PlanResult.TOO_LONG, f"horizon {plan.t_end - plan.t0:.0f} s exceeds {max_duration_s:.0f} s", plan_id=pid
        )
    if plan.t0 - now > plan.t_end - plan.t0 + 1e-6:
        raise PlanRejected(
            PlanResult.BAD_TIMING,
            f"t0 is {plan.t0 - now:.0f} s ahead: more than the plan's horizon {plan.t_end - plan.t0:.0f} s",
            plan_id=pid,
        )
    if plan.t0 < now - max_age_s:
        raise PlanRejected(
            PlanResult.START_IN_PAST, f"t0 is {now - plan.t0:.1f} s in the past (max {max_age_s:.1f} s)", plan_id=pid
        )
    if plan.t_end <= now:
        raise PlanRejected(PlanResult.START_IN_PAST, f"plan ended {now - plan.t_end:.1f} s ago", plan_id=pid)
    lim = params.limits
    c, s = plan.controls, plan.states
    r_max = (station_radius if station_radius is not None else lim.station_radius_hard) + PLAN_MARGINS["radius"]
    g_max = lim.gamma_max + PLAN_MARGINS["gamma"]
    checks = (
        ("thrust", c[:, CONTROL.T], lim.thrust_min, lim.thrust_max, "N"),
        ("alpha", c[:, CONTROL.alpha], lim.alpha_min, lim.alpha_max, "rad"),
        ("bank", c[:, CONTROL.bank], -lim.bank_max, lim.bank_max, "rad"),
        (
            "h",
            s[:, STATE.h],
            0.0 if glide else max(0.0, lim.h_min - PLAN_MARGINS["h"]),
            lim.h_max + PLAN_MARGINS["h"],
            "m",
        ),
        ("V", s[:, STATE.V], PLAN_V_RANGE[0], PLAN_V_RANGE[1], "m/s"),
        ("gamma", s[:, STATE.gamma], -g_max, g_max, "rad"),
        ("radius", np.hypot(s[:, STATE.x], s[:, STATE.y]), 0.0, r_max, "m"),
        ("psi", s[:, STATE.psi], -PLAN_PSI_MAX, PLAN_PSI_MAX, "rad"),
    )
    for name, v, lo, hi, unit in checks:
        tol = 1e-6 * max(1.0, abs(lo), abs(hi))  # float32 rounding on the wire
        bad = np.nonzero((v < lo - tol) | (v > hi + tol))[0]
        if bad.size:
            i = int(bad[0])
            raise PlanRejected(
                PlanResult.OUT_OF_LIMITS, f"{name}[{i}] = {v[i]:.6g} {unit} outside [{lo:.6g}, {hi:.6g}]", plan_id=pid
            )


def _us(t: float) -> int:
    return int(round(t * 1e6))


def encode_plan(plan: Trajectory, mav: Any, *, target_system: int = 1, target_component: int = 1) -> list:
    """The HALE_PLAN_CHUNK messages of ``plan`` (objects of ``mav``, a dialect ``MAVLink``;
    pack or send them in order).  Times go as UNIX microseconds, dt as milliseconds, values as
    float32.  Raises ValueError if the plan needs more than 64 chunks or its times do not fit."""
    n_nodes = plan.n_intervals + 1
    n_chunks = -(-n_nodes // NODES_PER_CHUNK)
    if n_chunks > MAX_CHUNKS:
        raise ValueError(f"plan {plan.plan_id} has {n_nodes} nodes: more than {MAX_CHUNKS} chunks of {NODES_PER_CHUNK}")
    if not (0 < plan.plan_id < 2**32):
        raise ValueError(f"plan id {plan.plan_id} does not fit uint32 (0 is reserved)")
    dt_ms = int(round(plan.dt * 1000.0))
    t0_us, due_us = _us(plan.t0), _us(plan.next_due)
    if not (0 <= t0_us < 2**64 and 0 <= due_us < 2**64 and 0 < dt_ms < 2**32):
        raise ValueError("plan times do not fit the wire format")
    ctrl = np.zeros((n_nodes, len(CONTROL_FIELDS)))
    ctrl[:-1] = plan.controls[:, _GUIDANCE]
    states = plan.states[:, _FLIGHT]
    out = []
    for k in range(n_chunks):
        a = k * NODES_PER_CHUNK
        b = min(a + NODES_PER_CHUNK, n_nodes)
        cols = {}
        for j, name in enumerate(CONTROL_FIELDS):
            cols[name] = _pad(ctrl[a:b, j])
        for j, name in enumerate(STATE_FIELDS):
            cols[name] = _pad(states[a:b, j])
        out.append(
            mav.hale_plan_chunk_encode(
                target_system,
                target_component,
                plan.plan_id,
                k,
                n_chunks,
                t0_us,
                dt_ms,
                due_us,
                n_nodes,
                a,
                b - a,
                cols["thrust"],
                cols["alpha"],
                cols["bank"],
                cols["x"],
                cols["y"],
                cols["h"],
                cols["V"],
                cols["gamma"],
                cols["psi"],
            )
        )
    return out


def _pad(v: np.ndarray) -> list[float]:
    out = [float(x) for x in v]
    return out + [0.0] * (NODES_PER_CHUNK - len(out))


def decode_chunk_header(msg: Any) -> tuple[int, int, int, int, int]:
    """(t0_us, dt_ms, next_due_us, chunk_count, node_total) of a HALE_PLAN_CHUNK."""
    return (int(msg.t0_us), int(msg.dt_ms), int(msg.next_due_us), int(msg.chunk_count), int(msg.node_total))


@dataclass
class _Partial:
    header: tuple[int, int, int, int, int]
    chunks: dict[int, np.ndarray]  # chunk index -> (node_count, 9) float64 of the float32 values
    first_seen: float
    report_at: int  # chunk index whose arrival triggers a MISSING_CHUNKS report


class PlanAssembler:
    """Vehicle side: feed HALE_PLAN_CHUNK messages, get complete plans (see module docstring).

    ``max_partial`` plans are assembled at a time (the oldest partial is dropped when a new id
    arrives), ``max_age_s`` (vehicle time) drops a partial that has not completed.  The
    assembler does not check values against limits; run :func:`validate_plan` on its output.
    """

    def __init__(self, *, max_partial: int = 4, max_age_s: float = 120.0, remember: int = 8) -> None:
        self._partials: OrderedDict[int, _Partial] = OrderedDict()
        self._done: OrderedDict[int, Trajectory] = OrderedDict()
        self._max_partial = max_partial
        self._max_age = max_age_s
        self._remember = remember
        self.newest_id = 0  # highest plan id accepted so far (see :meth:`accepted`)

    def missing(self, plan_id: int) -> list[int]:
        """Chunk indices of ``plan_id`` not received yet ([] when complete or unknown)."""
        part = self._partials.get(plan_id)
        if part is None:
            return []
        return [k for k in range(part.header[3]) if k not in part.chunks]

    def accepted(self, plan_id: int) -> None:
        """Record that ``plan_id`` passed validation and was scheduled: chunks of older ids
        (modulo 2^32, :func:`plan_id_newer`) are refused from now on (UNKNOWN_PLAN).  Complete but invalid plans do not
        move this mark."""
        if self.newest_id == 0 or plan_id_newer(plan_id, self.newest_id):
            self.newest_id = int(plan_id)

    def add(self, msg: Any, now: float) -> Trajectory | None:
        """Add one chunk received at vehicle time ``now`` (UNIX s).

        Returns the complete :class:`~sitl_aircraft.trajectory.Trajectory` when this chunk completes it (also when it
        repeats a chunk of a plan completed before: acknowledge again), else None.  Raises
        :class:`PlanRejected` for an inconsistent chunk (the partial plan is dropped) or to
        report missing chunks (the partial plan is kept).
        """
        self._expire(now)
        pid = int(msg.plan_id)
        header = decode_chunk_header(msg)
        _, dt_ms, _, count, total = header
        k, first, n = int(msg.chunk_index), int(msg.first_node), int(msg.node_count)
        if pid == 0:
            raise PlanRejected(PlanResult.UNKNOWN_PLAN, "plan id 0 is reserved", plan_id=pid)
        if count > MAX_CHUNKS or total > MAX_CHUNKS * NODES_PER_CHUNK:
            raise PlanRejected(
                PlanResult.TOO_LONG, f"{count} chunks / {total} nodes (max {MAX_CHUNKS} chunks)", plan_id=pid
            )
        expected_count = -(-total // NODES_PER_CHUNK)
        if (
            total < 2
            or count != expected_count
            or not (0 <= k < count)
            or first != k * NODES_PER_CHUNK
            or n != min(NODES_PER_CHUNK, total - first)
            or dt_ms == 0
        ):
            self._partials.pop(pid, None)
            raise PlanRejected(
                PlanResult.DUPLICATE_OR_INCONSISTENT,
                f"chunk {k}/{count}: nodes {first}+{n} of {total} do not tile the plan in chunks of {NODES_PER_CHUNK}",
                plan_id=pid,
            )
        data = np.array([msg.thrust, msg.alpha, msg.bank, msg.x, msg.y, msg.h, msg.V, msg.gamma, msg.psi], dtype=float)[
            :, :n
        ].T
        done = self._done.get(pid)
        if done is not None:
            if self._chunk_matches(done, header, first, data):
                return done
            raise PlanRejected(
                PlanResult.DUPLICATE_OR_INCONSISTENT, f"chunk {k} differs from the accepted plan {pid}", plan_id=pid
            )
        if self.newest_id and pid != self.newest_id and not plan_id_newer(pid, self.newest_id):
            raise PlanRejected(
                PlanResult.UNKNOWN_PLAN,
                f"plan id {pid} is older than plan {self.newest_id} (ids must increase)",
                plan_id=pid,
            )
        part = self._partials.get(pid)
        if part is None:
            while len(self._partials) >= self._max_partial:
                self._partials.popitem(last=False)
            part = _Partial(header, {}, now, count - 1)
            self._partials[pid] = part
        elif part.header != header:
            self._partials.pop(pid, None)
            raise PlanRejected(
                PlanResult.DUPLICATE_OR_INCONSISTENT,
                f"chunk {k} header differs from the plan's earlier chunks",
                plan_id=pid,
                chunk_count=count,
            )
        prev = part.chunks.get(k)
        if prev is not None and not _same_f32(prev, data):
            self._partials.pop(pid, None)
            raise PlanRejected(
                PlanResult.DUPLICATE_OR_INCONSISTENT,
                f"chunk {k} repeated with different content",
                plan_id=pid,
                chunk_count=count,
            )
        part.chunks[k] = data
        if len(part.chunks) == count:
            del self._partials[pid]
            plan = self._build(pid, part)
            self._done[pid] = plan
            while len(self._done) > self._remember:
                self._done.popitem(last=False)
            return plan
        if k >= part.report_at:
            miss = tuple(j for j in range(count) if j not in part.chunks)
            part.report_at = max(miss)
            raise PlanRejected(
                PlanResult.MISSING_CHUNKS,
                f"missing chunks {_ranges(miss)} of {count}",
                plan_id=pid,
                missing=miss,
                chunk_count=count,
            )
        return None

    @staticmethod
    def _chunk_matches(plan: Trajectory, header: tuple, first: int, data: np.ndarray) -> bool:
        t0_us, dt_ms, due_us, _, total = header
        if (t0_us, dt_ms, due_us, total) != (
            _us(plan.t0),
            int(round(plan.dt * 1000)),
            _us(plan.next_due),
            plan.n_intervals + 1,
        ):
            return False
        n = data.shape[0]
        ctrl = np.zeros((n, len(CONTROL_FIELDS)))
        m = max(0, min(n, plan.n_intervals - first))
        ctrl[:m] = plan.controls[first : first + m, _GUIDANCE]
        ref = np.hstack([ctrl, plan.states[first : first + n, _FLIGHT]])
        ref[m:, :3] = data[m:, :3]  # the last node's controls are not part of the plan
        return _same_f32(ref, data)

    def _build(self, pid: int, part: _Partial) -> Trajectory:
        t0_us, dt_ms, due_us, count, total = part.header
        rows = np.vstack([part.chunks[k] for k in range(count)])
        nc = len(CONTROL_FIELDS)  # chunk rows: the guidance controls, then the flight states
        return Trajectory(
            t0=t0_us / 1e6,
            dt=dt_ms / 1000.0,
            states=rows[:, nc:],
            controls=rows[: total - 1, :nc],
            plan_id=pid,
            next_due=due_us / 1e6,
        )

    def _expire(self, now: float) -> None:
        for pid in [p for p, part in self._partials.items() if now - part.first_seen > self._max_age]:
            del self._partials[pid]


def _same_f32(a: np.ndarray, b: np.ndarray) -> bool:
    return a.shape == b.shape and np.array_equal(a.astype(np.float32), b.astype(np.float32), equal_nan=True)


def _ranges(ks: tuple[int, ...]) -> str:
    parts, i = [], 0
    while i < len(ks):
        j = i
        while j + 1 < len(ks) and ks[j + 1] == ks[j] + 1:
            j += 1
        parts.append(str(ks[i]) if i == j else f"{ks[i]}-{ks[j]}")
        i = j + 1
    return ",".join(parts)

"""The one trajectory type: node times, states and controls, from the solver to the wire, the
vehicle and the recording.

A trajectory is N control intervals of ``dt`` seconds from ``t0`` (UNIX s of vehicle time):

* ``states[i]`` (:data:`~sitl_aircraft.layout.STATE`: x, y, h, V, gamma, psi, E) is the state
  at ``t_i = t0 + i dt``, i = 0..N;
* ``controls[i]`` (:data:`~sitl_aircraft.layout.CONTROL`: T, alpha, bank, P_battery) is held
  on ``[t_i, t_{i+1})``, i = 0..N-1.

Between nodes the states are interpolated linearly (heading along the shorter arc) and the
controls are held (:meth:`Trajectory.references`).  A trajectory that is uplinked as a plan
also has a ``plan_id`` and says when the next plan is due (``next_due``); the wire carries the
guidance part (six flight states, three guidance controls, float32), so a trajectory decoded
from the wire has NaN battery energy and battery power (:meth:`Trajectory.on_wire` gives the
planner's trajectory as the vehicle receives it, the form that is recorded).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from .guidance import TrackRef
from .layout import CONTROL, REFERENCE, STATE

__all__ = ["Trajectory"]

_N_FLIGHT = STATE.flight.stop  # type: ignore[attr-defined]
_N_GUIDANCE = CONTROL.guidance.stop  # type: ignore[attr-defined]


def _padded(a: Any, width: int, known: int, what: str) -> np.ndarray:
    """``a`` as a float array of ``width`` columns; ``known`` columns alone are padded with NaN."""
    arr = np.array(a, dtype=float)
    if arr.ndim != 2 or arr.shape[1] not in (known, width):
        raise ValueError(f"trajectory {what} must have {known} or {width} columns, got shape {arr.shape}")
    if arr.shape[1] == known:
        arr = np.hstack([arr, np.full((arr.shape[0], width - known), np.nan)])
    return arr


@dataclass(frozen=True, eq=False)
class Trajectory:
    """See the module docstring.  ``t0``, ``next_due`` UNIX s; ``dt`` s; ``states`` (N+1, 7)
    and ``controls`` (N, 4), copied read-only (six or three columns are accepted and padded with
    NaN: the parts the wire does not carry).  Shapes are checked here; values against the
    aircraft's limits by :func:`sitl_aircraft.plan.validate_plan`."""

    t0: float
    dt: float
    states: np.ndarray
    controls: np.ndarray
    plan_id: int = 0
    next_due: float = math.nan

    def __post_init__(self) -> None:
        st = _padded(self.states, len(STATE), _N_FLIGHT, "states")
        co = _padded(self.controls, len(CONTROL), _N_GUIDANCE, "controls")
        if st.shape[0] < 2:
            raise ValueError(f"a trajectory needs N >= 1 intervals, got {st.shape[0]} node(s)")
        if co.shape[0] != st.shape[0] - 1:
            raise ValueError(
                f"trajectory controls must be (N, {len(CONTROL)}) = ({st.shape[0] - 1}, {len(CONTROL)}), got {co.shape}"
            )
        st.setflags(write=False)
        co.setflags(write=False)
        object.__setattr__(self, "states", st)
        object.__setattr__(self, "controls", co)
        object.__setattr__(self, "plan_id", int(self.plan_id))
        object.__setattr__(self, "t0", float(self.t0))
        object.__setattr__(self, "dt", float(self.dt))
        object.__setattr__(self, "next_due", float(self.next_due))

    # -- the grid ---------------------------------------------------------------------------
    @property
    def n_intervals(self) -> int:
        """Number of control intervals N."""
        return int(self.controls.shape[0])

    @property
    def t_end(self) -> float:
        """Time of the last node, UNIX s: t0 + N dt."""
        return self.t0 + self.n_intervals * self.dt

    @property
    def times(self) -> np.ndarray:
        """Node times, UNIX s, (N+1,)."""
        return self.t0 + self.dt * np.arange(self.n_intervals + 1)

    def covers(self, t: float) -> bool:
        """True when ``t`` (UNIX s) is in [t0, t_end)."""
        return self.t0 <= t < self.t_end

    # -- interpolation ----------------------------------------------------------------------
    def _where(self, t: Any) -> tuple[np.ndarray, np.ndarray]:
        tt = np.atleast_1d(np.asarray(t, dtype=float))
        s = np.clip((tt - self.t0) / self.dt, 0.0, float(self.n_intervals))
        i = np.minimum(np.floor(s).astype(int), self.n_intervals - 1)
        return i, s - i

    def states_at(self, t: Any) -> np.ndarray:
        """States at times ``t`` (UNIX s, n of them) as (n, 7): linear between the nodes,
        heading along the shorter arc; times are clamped to [t0, t_end]."""
        i, f = self._where(t)
        a, b = self.states[i], self.states[i + 1]
        out = a + (b - a) * f[:, None]
        dpsi = np.arctan2(np.sin(b[:, STATE.psi] - a[:, STATE.psi]), np.cos(b[:, STATE.psi] - a[:, STATE.psi]))
        out[:, STATE.psi] = a[:, STATE.psi] + dpsi * f
        return out

    def controls_at(self, t: Any) -> np.ndarray:
        """Controls held at times ``t`` (UNIX s, n of them) as (n, 4); clamped to the plan."""
        i, _ = self._where(t)
        return self.controls[i]

    def references(self, t: Any) -> np.ndarray:
        """Track references at times ``t`` (UNIX s, n of them) as a (9, n) array in the
        :data:`~sitl_aircraft.layout.REFERENCE` order (the autopilot's
        :class:`~sitl_aircraft.guidance.TrackRef`)."""
        out = np.empty((len(REFERENCE), np.size(t)))
        out[REFERENCE.flight] = self.states_at(t)[:, STATE.flight].T  # type: ignore[attr-defined]
        out[REFERENCE.guidance] = self.controls_at(t)[:, CONTROL.guidance].T  # type: ignore[attr-defined]
        return out

    def reference(self, t: float) -> TrackRef:
        """The :class:`~sitl_aircraft.guidance.TrackRef` at time ``t`` (UNIX s; clamped)."""
        return TrackRef(*(float(v) for v in self.references(t)[:, 0]))

    # -- derived trajectories ---------------------------------------------------------------
    def tail(self, t_start: float) -> "Trajectory":
        """The part from the node at or before ``t_start`` on (same id, dt and grid).

        ``next_due`` is kept if it is still after the new t0, else moved to the new t_end.
        Raises ValueError when fewer than one interval would remain.
        """
        k = max(int(math.floor((t_start - self.t0) / self.dt + 1e-9)), 0)
        if k >= self.n_intervals:
            raise ValueError(f"t_start {t_start} leaves no interval of the trajectory (t_end {self.t_end})")
        t0 = self.t0 + k * self.dt
        due = self.next_due if t0 < self.next_due <= self.t_end else self.t_end
        return dataclasses.replace(self, t0=t0, next_due=due, states=self.states[k:], controls=self.controls[k:])

    def on_wire(self) -> "Trajectory":
        """This trajectory as the vehicle receives it: the guidance part rounded to float32 as
        the plan chunks carry it, times to the microsecond and dt to the millisecond; the
        battery energy and power stay the planner's (they are not sent)."""
        st = self.states.copy()
        co = self.controls.copy()
        st[:, STATE.flight] = st[:, STATE.flight].astype(np.float32)  # type: ignore[attr-defined]
        co[:, CONTROL.guidance] = co[:, CONTROL.guidance].astype(np.float32)  # type: ignore[attr-defined]
        return dataclasses.replace(
            self,
            t0=round(self.t0 * 1e6) / 1e6,
            dt=round(self.dt * 1000.0) / 1000.0,
            next_due=round(self.next_due * 1e6) / 1e6 if math.isfinite(self.next_due) else self.next_due,
            states=st,
            controls=co,
        )

    def replace(self, **changes: Any) -> "Trajectory":
        """A copy with fields replaced (e.g. a new ``plan_id`` and ``next_due``)."""
        return dataclasses.replace(self, **changes)

    # -- records ----------------------------------------------------------------------------
    def as_dict(self) -> dict[str, Any]:
        """JSON form (NaN stays NaN; the recorder writes it as null)."""
        return {
            "plan_id": self.plan_id,
            "t0": self.t0,
            "dt": self.dt,
            "next_due": self.next_due,
            "states": self.states.tolist(),
            "controls": self.controls.tolist(),
        }

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> "Trajectory":
        """Inverse of :meth:`as_dict` (JSON nulls become NaN)."""

        def arr(v: Any) -> np.ndarray:
            return np.array([[np.nan if x is None else x for x in row] for row in v], dtype=float)

        nd = d.get("next_due")
        return cls(
            t0=float(d["t0"]),
            dt=float(d["dt"]),
            states=arr(d["states"]),
            controls=arr(d["controls"]),
            plan_id=int(d.get("plan_id", 0)),
            next_due=math.nan if nd is None else float(nd),
        )

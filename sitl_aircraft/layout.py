"""The project's vocabulary: named layouts of the state, control and reference vectors.

Every array that stacks these quantities along an axis uses the order defined here, and code
outside this module indexes it by name (``xs[:, STATE.h]``, ``u[CONTROL.T]``,
``STATE.flight`` for the six flight states) instead of bare numbers.  SI units, radians;
the local frame is north-east-up about the station centre, heading clockwise from north, bank
positive right wing down (paper Sec. II.A, eqs. 4-9 and 23-24).
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["Field", "Layout", "STATE", "CONTROL", "REFERENCE", "AUGMENTED", "AUX"]


@dataclass(frozen=True)
class Field:
    """One named component: its name, SI unit and meaning."""

    name: str
    unit: str
    doc: str


class Layout:
    """An ordered set of named components; ``layout.<name>`` is the component's index."""

    def __init__(self, title: str, fields: tuple[Field, ...]) -> None:
        self.title = title
        self.fields = fields
        self.names = tuple(f.name for f in fields)
        if len(set(self.names)) != len(self.names):
            raise ValueError(f"layout {title}: duplicate names {self.names}")
        for i, f in enumerate(fields):
            setattr(self, f.name, i)

    def __len__(self) -> int:
        return len(self.fields)

    def __iter__(self):  # type: ignore[no-untyped-def]
        return iter(self.names)

    def index(self, name: str) -> int:
        """Index of component ``name`` (KeyError naming the layout if there is none)."""
        try:
            return self.names.index(name)
        except ValueError:
            raise KeyError(f"{self.title} has no component {name!r}; components: {', '.join(self.names)}") from None

    def span(self, first: str, last: str) -> slice:
        """The slice from component ``first`` to ``last``, both included."""
        return slice(self.index(first), self.index(last) + 1)

    def unit(self, name: str) -> str:
        return self.fields[self.index(name)].unit

    def __repr__(self) -> str:
        return f"Layout({self.title}: {', '.join(self.names)})"


_FLIGHT = (
    Field("x", "m", "north of the station centre"),
    Field("y", "m", "east of the station centre"),
    Field("h", "m", "altitude"),
    Field("V", "m/s", "airspeed"),
    Field("gamma", "rad", "flight-path angle"),
    Field("psi", "rad", "heading, clockwise from north"),
)
_GUIDANCE = (
    Field("T", "N", "thrust"),
    Field("alpha", "rad", "angle of attack"),
    Field("bank", "rad", "bank angle, positive right wing down"),
)

#: The model's state (eqs. 4-9 and 24): the six flight states and the battery energy.
STATE = Layout("state", _FLIGHT + (Field("E", "J", "battery energy"),))
STATE.flight = STATE.span("x", "psi")  # type: ignore[attr-defined]

#: The controls held on a node interval: the autopilot's feed-forward and the battery power.
CONTROL = Layout("control", _GUIDANCE + (Field("P_battery", "W", "battery power, positive charging"),))
CONTROL.guidance = CONTROL.span("T", "bank")  # type: ignore[attr-defined]

#: What the autopilot tracks (:class:`sitl_aircraft.guidance.TrackRef`): flight states to follow
#: and the controls to hold.
REFERENCE = Layout("reference", _FLIGHT + _GUIDANCE)
REFERENCE.flight = REFERENCE.span("x", "psi")  # type: ignore[attr-defined]
REFERENCE.guidance = REFERENCE.span("T", "bank")  # type: ignore[attr-defined]

#: The closed loop's state (:class:`sitl_aircraft.integrator.ClosedLoop`): the model's state
#: and the autopilot's last, rate-limited commands.
AUGMENTED = Layout(
    "augmented state", STATE.fields + tuple(Field(f"{f.name}_cmd", f.unit, f"commanded {f.doc}") for f in _GUIDANCE)
)
AUGMENTED.state = AUGMENTED.span("x", "E")  # type: ignore[attr-defined]
AUGMENTED.commands = AUGMENTED.span("T_cmd", "bank_cmd")  # type: ignore[attr-defined]

#: The closed loop's per-step outputs (the integrator's ``aux`` rows).
AUX = Layout(
    "aux",
    (
        Field("p_solar", "W", "solar power into the system"),
        Field("p_required", "W", "propulsion and payload power"),
        Field("p_battery", "W", "battery power, positive charging"),
        Field("p_curtailed", "W", "solar power that did not fit"),
        Field("mu", "-", "obliquity of the panels (eq. 14)"),
        Field("T_cmd", "N", "thrust command"),
        Field("alpha_cmd", "rad", "angle-of-attack command"),
        Field("bank_cmd", "rad", "bank command"),
        Field("thrust", "N", "thrust produced"),
    ),
)

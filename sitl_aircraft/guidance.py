"""Inner-loop guidance laws of the autopilot (symbolic-capable, SI units, rad).

``track_controls`` follows a planned trajectory (the GUIDED mode): the plan's controls as
feed-forward plus feedback on the planned states, so that a model mismatch between planner
and vehicle does not build up between re-plans:

    along/cross-track errors e_x, e_y of (x, y) in the frame of the planned heading
    heading  psi_cmd = psi_ref - atan(k_y e_y);  bank phi = phi_ref + k_psi wrap(psi_cmd - psi)
    speed    V_cmd = V_ref - k_x e_x;            thrust T = T_ref + m k_V (V_cmd - V)
    path     gamma_cmd = gamma_ref + k_h (h_ref - h); alpha = alpha_ref + k_gamma (gamma_cmd - gamma)

``orbit_controls`` flies a clockwise circle about the station centre (the LOITER mode, the
failsafe and both baselines): feed-forward trim controls plus feedback

    heading  psi_cmd = psi_tangent + atan(k_r (r - R))       (vector-field circle)
    bank     phi     = phi_ff + k_psi wrap(psi_cmd - psi)
    path     alpha   = alpha_ff + k_gamma (gamma_cmd - gamma), gamma_cmd = gamma_ff + k_h (h_ref - h)
    speed    T       = T_ff + m k_V (V_ref - V)

all clipped to the flight envelope.  The gains are the aircraft's (``[gains]`` of its file,
:class:`~sitl_aircraft.params.Gains`).  Holding gamma through alpha also damps the phugoid.
Works on floats, numpy arrays and CasADi symbols.
"""

from __future__ import annotations

from typing import Any, NamedTuple

from .model.backend import clip, lib
from .params import AircraftParams, Gains

__all__ = ["Gains", "OrbitRef", "TrackRef", "orbit_controls", "track_controls", "wrap_angle"]


class OrbitRef(NamedTuple):
    """Reference of a steady orbit: speed, flight-path angle, altitude to hold (NaN-free;
    ``hold_h`` 0 or 1 selects altitude hold), radius and the trim feed-forward controls."""

    V: Any
    gamma: Any
    h: Any
    hold_h: Any
    radius: Any
    thrust: Any
    alpha: Any
    bank: Any


def wrap_angle(a: Any) -> Any:
    """Angle wrapped to (-pi, pi], rad."""
    m = lib(a)
    return m.atan2(m.sin(a), m.cos(a)) if m.__name__ != "numpy" else m.arctan2(m.sin(a), m.cos(a))


def orbit_controls(
    x: Any, y: Any, h: Any, v: Any, gamma: Any, psi: Any, ref: OrbitRef, p: AircraftParams, g: Gains | None = None
) -> tuple[Any, Any, Any]:
    """(T, alpha, phi) that fly the clockwise orbit ``ref`` about the origin; gains ``g``
    (default the aircraft's, ``p.gains``)."""
    g = p.gains if g is None else g
    m = lib(x, y, h, v, gamma, psi)
    atan2 = m.atan2 if m.__name__ != "numpy" else m.arctan2
    lim = p.limits
    r = m.sqrt(x * x + y * y + 1e-6)
    psi_tangent = atan2(y, x) + 0.5 * 3.141592653589793
    psi_cmd = psi_tangent + m.atan(g.k_r * (r - ref.radius))
    phi = clip(ref.bank + g.k_psi * wrap_angle(psi_cmd - psi), -lim.bank_max, lim.bank_max)
    gamma_cmd = ref.gamma + ref.hold_h * clip(g.k_h * (ref.h - h), -g.gamma_cmd_max, g.gamma_cmd_max)
    alpha = clip(ref.alpha + g.k_gamma * (gamma_cmd - gamma), lim.alpha_min, lim.alpha_max)
    thrust = clip(ref.thrust + p.mass * g.k_v * (ref.V - v), lim.thrust_min, lim.thrust_max)
    return thrust, alpha, phi


class TrackRef(NamedTuple):
    """Planned state and controls at one instant (SI): position, altitude, speed, path angle,
    heading and the feed-forward thrust, angle of attack and bank."""

    x: Any
    y: Any
    h: Any
    V: Any
    gamma: Any
    psi: Any
    thrust: Any
    alpha: Any
    bank: Any


def track_controls(
    x: Any, y: Any, h: Any, v: Any, gamma: Any, psi: Any, ref: TrackRef, p: AircraftParams, g: Gains | None = None
) -> tuple[Any, Any, Any]:
    """(T, alpha, phi) that follow the planned trajectory point ``ref``; gains ``g`` (default
    the aircraft's, ``p.gains``)."""
    g = p.gains if g is None else g
    m = lib(x, y, h, v, gamma, psi)
    lim = p.limits
    cr, sr = m.cos(ref.psi), m.sin(ref.psi)
    dx, dy = x - ref.x, y - ref.y
    e_along = dx * cr + dy * sr
    e_cross = -dx * sr + dy * cr
    psi_cmd = ref.psi - m.atan(g.k_y * e_cross)
    phi = clip(ref.bank + g.k_psi * wrap_angle(psi_cmd - psi), -lim.bank_max, lim.bank_max)
    v_cmd = ref.V - clip(g.k_x * e_along, -g.v_cmd_max, g.v_cmd_max)
    thrust = clip(ref.thrust + p.mass * g.k_v * (v_cmd - v), lim.thrust_min, lim.thrust_max)
    gamma_cmd = ref.gamma + clip(g.k_h * (ref.h - h), -g.gamma_cmd_max, g.gamma_cmd_max)
    alpha = clip(ref.alpha + g.k_gamma * (gamma_cmd - gamma), lim.alpha_min, lim.alpha_max)
    return thrust, alpha, phi

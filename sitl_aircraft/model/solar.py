"""Solar power: sun vector (12), wing normal (13), obliquity (14), panel efficiency (15),
solar power (16), and the direct-normal irradiance fit of docs/reference.md ("Solar input");
or Hosseini & Mesbahi's P_sun = eta_sol P_sd S cos i (eq. 3) with a constant cell efficiency
(``panel.model = "constant"``).  The incidence of their eqs. (4)-(5), cos i = s_A . z with
s_A = R1(phi) R2(gamma) R3(psi) s_E, is the same dot product as eq. (14) here with the pitch
gamma (``panel.pitch_reference = "flight_path"``; tests/test_model_variants.py).

Frame (the whole project): local north-east-up about the station centre.  Position x north,
y east, h up (paper eqs. 7-9); heading psi clockwise from north (psi = 0 flies north,
pi/2 east); positive bank phi is right wing down; solar azimuth clockwise from north, zenith
from the vertical.  In this frame the sun direction is s = (cos az sin Z, sin az sin Z, cos Z),
and the wing normal of eq. (13) (which the paper writes in east-north-up order, with the
published runs' A = 90 deg - azimuth) becomes

    n = (-cos phi sin theta cos psi - sin phi sin psi,
         -cos phi sin theta sin psi + sin phi cos psi,
          cos phi cos theta),       theta = alpha + gamma (pitch).

Both vectors are unit vectors, so eq. (14) is their dot product.  Units: W, W/m^2, rad.
"""

from __future__ import annotations

from typing import Any

from ..params import AircraftParams, Panel, SolarInput
from .backend import lib, smooth_max0

__all__ = [
    "sun_vector",
    "wing_normal",
    "obliquity",
    "panel_efficiency",
    "solar_power",
    "dni_at_altitude",
    "OBLIQUITY_SMOOTHING",
]

#: Width of the smooth max(mu, 0) that keeps the panel from producing power with the sun
#: behind it while staying differentiable (relative effect < 1e-6 for mu > 0.001).
OBLIQUITY_SMOOTHING = 1e-3


def sun_vector(azimuth: Any, zenith: Any) -> tuple[Any, Any, Any]:
    """Unit vector toward the sun (north, east, up), eq. (12); angles in rad."""
    m = lib(azimuth, zenith)
    sz = m.sin(zenith)
    return m.cos(azimuth) * sz, m.sin(azimuth) * sz, m.cos(zenith)


def wing_normal(pitch: Any, bank: Any, heading: Any) -> tuple[Any, Any, Any]:
    """Unit normal of the (flat) wing's upper surface (north, east, up), eq. (13); rad."""
    m = lib(pitch, bank, heading)
    cph, sph = m.cos(bank), m.sin(bank)
    cth, sth = m.cos(pitch), m.sin(pitch)
    cps, sps = m.cos(heading), m.sin(heading)
    return (
        -cph * sth * cps - sph * sps,
        -cph * sth * sps + sph * cps,
        cph * cth,
    )


def obliquity(pitch: Any, bank: Any, heading: Any, sun_n: Any, sun_e: Any, sun_u: Any) -> Any:
    """Obliquity factor mu_solar = s . n, eq. (14) (cosine of the incidence angle)."""
    nn, ne, nu = wing_normal(pitch, bank, heading)
    return sun_n * nn + sun_e * ne + sun_u * nu


def panel_efficiency(g_sol: Any, panel: Panel) -> Any:
    """Panel efficiency eta(G) = c1 log10(G + c2) - c3 G + c4, eq. (15); G in W/m^2 (the
    constant ``panel.efficiency`` for ``panel.model = "constant"``)."""
    if panel.model == "constant":
        return panel.efficiency
    return panel.c1 * lib(g_sol).log10(g_sol + panel.c2) - panel.c3 * g_sol + panel.c4


def solar_power(mu: Any, dni: Any, p: AircraftParams) -> Any:
    """Electrical solar power P_solar = mu eta(mu F) S F, W, eqs. (15)-(16).

    ``mu`` is clipped smoothly at zero (no power with the sun behind the wing); ``dni`` is the
    direct-normal irradiance F at the aircraft, W/m^2 (diffuse light ignored, as in the paper).
    ``panel.efficiency_scale`` multiplies eta (1 in the published runs; a what-if knob).
    """
    mu_pos = smooth_max0(mu, OBLIQUITY_SMOOTHING)
    g = mu_pos * dni
    return g * (panel_efficiency(g, p.panel) * p.panel.efficiency_scale) * p.aero.wing_area


def dni_at_altitude(e0: Any, airmass: Any, pressure_ratio: Any, solar: SolarInput) -> Any:
    """Direct-normal irradiance, W/m^2 (docs/reference.md, "Solar input": the fit of the SMARTS runs):

    DNI = E0 k exp(-tau (m p/p_ref)^beta)

    ``e0`` extraterrestrial irradiance, W/m^2, already multiplied by the fraction of the sun
    above the horizon (0 at night; see :class:`sitl_aircraft.sun.SunTable`); ``airmass`` the
    relative Kasten-Young air mass of the geometric zenith (finite, >= 1); ``pressure_ratio``
    p(h)/p(reference altitude), 1 for the published runs.  ``solar.irradiance_scale``
    multiplies the result (1 in the published runs; a what-if knob).
    """
    return (
        e0
        * (solar.k * solar.irradiance_scale)
        * lib(e0, airmass, pressure_ratio).exp(-solar.tau * (airmass * pressure_ratio) ** solar.beta)
    )

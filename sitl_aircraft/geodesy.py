"""North/east about the station to latitude/longitude and back: the project's one geodesy.

The local frame is a tangent plane at the station centre (``Site``): x north, y east, m.
Degrees per metre come from the WGS-84 meridional and prime-vertical radii of curvature at the
centre's latitude (a = 6 378 137 m, e^2 = 6.69437999014e-3), so the error is below 1 m within
50 km of the centre (the curvature of the radii is neglected).  Works on floats and numpy arrays.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

__all__ = ["WGS84_A", "WGS84_E2", "deg_per_m", "ne_to_latlon", "latlon_to_ne"]

WGS84_A = 6378137.0  # m, semi-major axis
WGS84_E2 = 6.69437999014e-3  # first eccentricity squared


def deg_per_m(latitude_deg: float) -> tuple[float, float]:
    """(degrees of latitude per metre north, degrees of longitude per metre east) at a latitude."""
    lat0 = math.radians(latitude_deg)
    w = 1.0 - WGS84_E2 * math.sin(lat0) ** 2
    meridional = WGS84_A * (1.0 - WGS84_E2) / w**1.5  # m per rad of latitude
    prime_vertical = WGS84_A / math.sqrt(w)  # m per rad of longitude at the equator of the parallel
    return math.degrees(1.0 / meridional), math.degrees(1.0 / (prime_vertical * math.cos(lat0)))


def ne_to_latlon(latitude_deg: float, longitude_deg: float, x: Any, y: Any) -> tuple[Any, Any]:
    """Latitude and longitude (deg) of the points ``x`` m north and ``y`` m east of the centre."""
    dn, de = deg_per_m(latitude_deg)
    return latitude_deg + np.multiply(x, dn), longitude_deg + np.multiply(y, de)


def latlon_to_ne(latitude_deg: float, longitude_deg: float, lat: Any, lon: Any) -> tuple[Any, Any]:
    """Inverse of :func:`ne_to_latlon`: metres north and east of the centre."""
    dn, de = deg_per_m(latitude_deg)
    return np.subtract(lat, latitude_deg) / dn, np.subtract(lon, longitude_deg) / de

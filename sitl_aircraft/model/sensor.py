"""Surveillance sensor: the coverage range c(z) of Hosseini & Mesbahi 2013, eq. (1).

    c(z) = z tan(theta)                                   0 <= z <= h_max
    c(z) = h_max tan(theta) (h_0 - z) / (h_0 - h_max)     h_max <= z <= h_0
    c(z) = 0                                              z >= h_0 (and z <= 0)

Read literally the second branch goes negative above h_0; the paper's text says the coverage
is zero there, so it is clamped at 0: c = max(0, min(a z, b (h_0 - z))) with a = tan(theta),
b = h_max tan(theta) / (h_0 - h_max).

For the optimizer both corners are rounded with the same width w (m of coverage range,
:data:`COVERAGE_SMOOTHING`): smooth min(u, v) = (u + v - sqrt((u - v)^2 + w^2)) / 2 and smooth
max(x, 0) = (x + sqrt(x^2 + w^2)) / 2.  The first lies in [min - w/2, min], the second in
[max, max + w/2], so the smoothed range is within w/2 of eq. (1) everywhere (largest at the
corners z = h_max, z = h_0 and z = 0; tests/test_model_variants.py).  SI units: m.
"""

from __future__ import annotations

import math
from typing import Any

from ..params import Sensor
from .backend import fmax, fmin, lib

__all__ = ["COVERAGE_SMOOTHING", "coverage_range", "coverage_range_exact"]

#: Corner width w of the smoothed coverage range, m: the smoothed c(z) is within w/2 = 5 m of
#: eq. (1) (1.7 % of the 288.7 m peak of the seed's sensor, at the corners only).  Narrower
#: corners stall IPOPT on the survey (docs/survey.md: 2 m never converged, 10 m did).
COVERAGE_SMOOTHING = 10.0


def _slopes(s: Sensor) -> tuple[float, float]:
    t = math.tan(s.fov)
    return t, s.h_max * t / (s.h_0 - s.h_max)


def coverage_range_exact(z: Any, s: Sensor) -> Any:
    """c(z) of eq. (1) clamped at 0 outside [0, h_0], m (not differentiable at the corners)."""
    a, b = _slopes(s)
    return fmax(fmin(a * z, b * (s.h_0 - z)), 0.0 * z)


def coverage_range(z: Any, s: Sensor, width: float = COVERAGE_SMOOTHING) -> Any:
    """The smoothed c(z), m, within ``width``/2 of :func:`coverage_range_exact` (module doc).
    0 for an aircraft without a sensor (``sensor.model = "none"``)."""
    if s.model == "none":
        return 0.0 * z
    a, b = _slopes(s)
    m = lib(z)
    u, v = a * z, b * (s.h_0 - z)
    smin = 0.5 * (u + v - m.sqrt((u - v) * (u - v) + width * width))
    return 0.5 * (smin + m.sqrt(smin * smin + width * width))

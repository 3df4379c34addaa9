"""The NMPC's day as a steady schedule: the default forecast of an NMPC-flown aircraft.

The NMPC of the loop (paper Sec. III, its objective the total energy E + m g (h - h_min) summed
over the horizon) flies a day that a few rules describe to within what the forecast needs
(measured against the NMPC flown in its loop on the 1 s truth: ``benchmarks/bench_forecast.py``):

1. while the sun carries it and the battery is not full, it stays near h_min and charges the
   battery, gaining over the level minimum-power orbit by tilting the panels toward the sun
   and shaping its path: the *gain* below, a function of the sun's elevation;
2. once the battery is full it puts the surplus into altitude (up to h_max, at most the
   flight-path angle limit); at h_max the rest is curtailed;
3. when the sun no longer carries the level flight it spends the altitude first (a descent
   at the power the sun still gives, at most the zero-thrust glide), keeping the battery full
   as long as it can, and only at h_min draws on the battery;
4. at night it flies the minimum-power level orbit at h_min.

:meth:`gcs_planner.forecast.steady.SteadyFlyer.fly` with ``kind="nmpc"`` flies these rules on
the aircraft model's own trim schedule and solar power; only the gain is distilled from the
NMPC.  The stage of the day therefore comes from the sun and the energy balance of each step,
never from one instant's flight-path angle.

The gain (W of total-energy rate over the level orbit at the same altitude and sun) was
measured on the published aircraft (``martin2018``) flying the NMPC in its loop at
Albuquerque: ten-minute averages of d(E + m g h)/dt minus the level orbit's net power, in
elevation bins, over the hours the battery was not full and the aircraft within 600 m of
h_min (winter and summer days, two days each, 124 ten-minute bins; the standard deviation
within a bin is about 200 W, the orbit's phase).  It is scaled by the panel's efficiency and
the irradiance scale of the aircraft flown (a what-if with 90 % panels gains 90 %).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from sitl_aircraft.params import AircraftParams

__all__ = ["nmpc_gain", "GAIN_ELEVATION_DEG", "GAIN_W", "CLIMB_GAIN"]

#: Sun elevations of the gain table, deg.
GAIN_ELEVATION_DEG = np.array(
    [0.0, 0.82, 2.60, 4.34, 5.23, 6.81, 8.77, 11.39, 14.84, 18.51, 22.74, 27.96, 31.19, 37.55, 43.51, 65.0, 90.0]
)
#: The NMPC's total-energy gain over the level orbit at those elevations, W (above 43.5 deg,
#: where no NMPC day had its battery short of full, extrapolated linearly to 0 at 65 deg).
GAIN_W = np.array(
    [0.0, 302.0, 464.0, 412.0, 370.0, 534.0, 691.0, 662.0, 656.0, 725.0, 669.0, 608.0, 561.0, 394.0, 208.0, 0.0, 0.0]
)
#: Share of the gain the NMPC keeps while it climbs with a full battery (its pitch is taken by
#: the climb): the winter day's climb, 6.7-8.3 h after dawn, gains this share (measured 0.65).
CLIMB_GAIN = 0.65


def nmpc_gain(elevation_deg: Any, p: AircraftParams) -> np.ndarray:
    """The NMPC's gain over the level orbit, W, at sun elevations ``elevation_deg`` (deg;
    0 with the sun down), for aircraft ``p`` (scaled by its panel efficiency and irradiance
    scales)."""
    el = np.asarray(elevation_deg, dtype=float)
    g = np.interp(el, GAIN_ELEVATION_DEG, GAIN_W, left=0.0, right=GAIN_W[-1])
    return np.where(el > 0.0, g, 0.0) * (p.panel.efficiency_scale * p.solar.irradiance_scale)

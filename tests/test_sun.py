"""Sun position and direct-normal irradiance against the published SMARTS values and pvlib."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pvlib
import pytest

from sitl_aircraft.mission import SEASONS
from sitl_aircraft.model import dni

PUBLISHED_NOON_DNI = {"winter": 1339.5, "spring": 1321.0, "summer": 1272.7, "fall": 1300.9}  # W/m^2, 21.62 km


@pytest.mark.parametrize("season", list(SEASONS))
def test_noon_dni_matches_smarts(season, params, sun_tables):
    tab = sun_tables[season]
    i = int(np.argmax(tab.u))
    fine = tab.t[i] + np.arange(-120.0, 120.0, 1.0)
    s = tab.sample(fine)
    k = int(np.argmax(s.u))
    value = dni(params.solar.reference_altitude, tab.sample(fine[k]), params)
    assert value == pytest.approx(PUBLISHED_NOON_DNI[season], rel=0.005)


@pytest.mark.parametrize("season", list(SEASONS))
def test_sunrise_sunset_within_a_minute_of_pvlib(season, params, sun_tables):
    """Crossings of the geometric horizon in the 1-minute table vs pvlib SPA at 1 s."""
    tab = sun_tables[season]
    rises, sets = tab.crossings()
    assert rises and sets
    for tc in rises[:1] + sets[:1]:
        t = tc + np.arange(-300.0, 300.0, 1.0)
        pos = pvlib.solarposition.get_solarposition(
            pd.to_datetime(t, unit="s", utc=True), params.site.latitude_deg, params.site.longitude_deg
        )
        z = pos["zenith"].to_numpy()
        j = int(np.argmin(np.abs(z - 90.0)))
        assert abs(t[j] - tc) < 60.0


def test_night_has_no_irradiance(params, sun_tables):
    tab = sun_tables["winter"]
    night = tab.t[tab.u < -0.05]
    assert night.size > 0
    assert np.all(dni(18288.0, tab.sample(night), params) == 0.0)


def test_pressure_scaled_airmass_brightens_above_reference(params, sun_tables):
    scaled = params.replace(solar=type(params.solar)(**{**params.solar.__dict__, "pressure_scaled_airmass": True}))
    tab = sun_tables["winter"]
    s = tab.sample(float(tab.t[int(np.argmax(tab.u))]))
    ref = dni(21620.0, s, params)
    assert dni(21620.0, s, scaled) == pytest.approx(ref, rel=1e-12)
    assert dni(24000.0, s, scaled) > ref > dni(18288.0, s, scaled)


def test_sample_outside_table_raises(sun_tables):
    tab = sun_tables["winter"]
    with pytest.raises(ValueError):
        tab.sample(tab.t[-1] + 3600.0)

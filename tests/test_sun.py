"""Sun position and direct-normal irradiance against the published SMARTS values and pvlib."""

from __future__ import annotations

import numpy as np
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
    import pandas as pd
    import pvlib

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


# ------------------------------------------------------------------------------ dawn
#: How many seconds each published start time (Table 3, mission.SEASONS) lies before the
#: geometric sunrise of the same date at Albuquerque (mission.sunrise_utc).
PUBLISHED_LEAD_S = {"winter": 30.0, "spring": 46.0, "summer": 1.0, "fall": 43.0}


@pytest.mark.parametrize("name", list(SEASONS))
def test_published_start_times_are_the_geometric_sunrise(name, params):
    """The project's dawn (geometric sunrise, pvlib SPA, local standard-time date) is within
    60 s of each of the four published start times at the published site."""
    from sitl_aircraft.mission import dawn_utc, sunrise_utc

    s = SEASONS[name]
    rise = sunrise_utc(s.date, params.site)
    assert rise == round(rise)  # rounded to the second
    lead = rise - dawn_utc(s, params.site)
    assert abs(lead) < 60.0
    assert lead == pytest.approx(PUBLISHED_LEAD_S[name], abs=1.0)


def test_dawn_is_where_the_sun_table_turns_daylight_on(params):
    """At sunrise_utc the sun's centre crosses the geometric horizon: zenith 90 deg within a
    second, and the table's daylight (e0) is zero a minute before and on a minute after."""
    import datetime as dt

    import pandas as pd
    import pvlib

    from sitl_aircraft.mission import sunrise_utc
    from sitl_aircraft.sun import SunTable

    rise = sunrise_utc(dt.date(2026, 6, 21), params.site)
    t = rise + np.arange(-2.0, 2.5, 0.5)
    z = pvlib.solarposition.get_solarposition(
        pd.to_datetime(t, unit="s", utc=True), params.site.latitude_deg, params.site.longitude_deg, method="nrel_numpy"
    )["zenith"].to_numpy()
    assert z[0] > 90.0 > z[-1]
    tab = SunTable.compute(params.site, params.solar, rise - 600.0, rise + 600.0)
    assert tab.sample(rise - 60.0).e0 == 0.0 and tab.sample(rise + 60.0).e0 > 0.0

"""The one geodesy (north/east about the station to latitude/longitude) against the standard
WGS-84 lengths of a degree (e.g. the table in any geodesy text: 110 574 m / 111 320 m at the
equator, 111 132 m / 78 847 m at 45 deg, 111 694 m of latitude at the pole)."""

from __future__ import annotations

import numpy as np
import pytest

from sitl_aircraft.geodesy import deg_per_m, latlon_to_ne, ne_to_latlon


@pytest.mark.parametrize("lat, m_per_deg_lat, m_per_deg_lon", [(0.0, 110574.0, 111320.0), (45.0, 111132.0, 78847.0)])
def test_length_of_a_degree(lat, m_per_deg_lat, m_per_deg_lon):
    dn, de = deg_per_m(lat)
    assert 1.0 / dn == pytest.approx(m_per_deg_lat, abs=1.0)
    assert 1.0 / de == pytest.approx(m_per_deg_lon, abs=1.0)


def test_round_trip_and_arrays():
    x, y = np.array([0.0, 3000.0, -3000.0]), np.array([-3000.0, 0.0, 1500.0])
    lat, lon = ne_to_latlon(35.0853, -106.6056, x, y)
    assert lat[0] == 35.0853 and lon[1] == -106.6056 and lat[1] > 35.0853 and lon[0] < -106.6056
    xb, yb = latlon_to_ne(35.0853, -106.6056, lat, lon)
    np.testing.assert_allclose(xb, x, atol=1e-6)
    np.testing.assert_allclose(yb, y, atol=1e-6)

"""Shared fixtures: parameter presets and sun tables are computed once per session."""

from __future__ import annotations

import pytest

from sitl_aircraft.mission import SEASONS, dawn_utc
from sitl_aircraft.params import AircraftParams, load_params
from sitl_aircraft.sun import SunTable


@pytest.fixture(scope="session")
def params() -> AircraftParams:
    return load_params("martin2018")


@pytest.fixture(scope="session")
def sun_tables(params: AircraftParams) -> dict[str, SunTable]:
    out = {}
    for name, s in SEASONS.items():
        t0 = dawn_utc(s, params.site)
        out[name] = SunTable.compute(params.site, params.solar, t0 - 3600.0, t0 + 26 * 3600.0)
    return out

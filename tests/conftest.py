"""Shared fixtures: parameter presets and sun tables are computed once per session (sun tables
on first use).  Shared helpers are in ``helpers.py``."""

from __future__ import annotations

import pytest

from sitl_aircraft.mission import SEASONS, dawn_utc
from sitl_aircraft.params import AircraftParams, load_params
from sitl_aircraft.sun import SunTable


@pytest.fixture(scope="session")
def params() -> AircraftParams:
    return load_params("martin2018")


class _SunTables(dict):
    """The sun table of each season's day (dawn - 1 h to dawn + 26 h), computed on first use."""

    def __init__(self, params: AircraftParams) -> None:
        super().__init__()
        self.params = params

    def __missing__(self, name: str) -> SunTable:
        t0 = dawn_utc(SEASONS[name], self.params.site)
        self[name] = SunTable.compute(self.params.site, self.params.solar, t0 - 3600.0, t0 + 26 * 3600.0)
        return self[name]


@pytest.fixture(scope="session")
def sun_tables(params: AircraftParams) -> dict[str, SunTable]:
    return _SunTables(params)


@pytest.fixture(scope="session", autouse=True)
def _own_compiled_cache(tmp_path_factory: pytest.TempPathFactory) -> None:
    """Compiled NMPC functions (gcs_planner.nmpc.compiled) in a cache of the test session's
    own: the tests neither use nor fill the user's (child processes inherit the variable)."""
    import os

    from gcs_planner.nmpc.compiled import CACHE_ENV

    os.environ[CACHE_ENV] = str(tmp_path_factory.mktemp("compiled-nmpc"))

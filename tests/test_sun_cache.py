"""Tables kept on disk (sitl_aircraft.disk_cache: sun tables, trim schedules): a table read
back is the table computed, bit for bit, without importing pandas or pvlib; a damaged file is
computed again; an empty HALE_SUN_CACHE keeps nothing."""

from __future__ import annotations

import dataclasses
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from helpers import count_sun_computes

from sitl_aircraft import sun
from sitl_aircraft.mission import dawn_utc, season
from sitl_aircraft.params import load_params

P = load_params("martin2018")
T0 = dawn_utc(season("winter"), P.site)


def _arrays(t: sun.SunTable) -> dict[str, np.ndarray]:
    return {f.name: getattr(t, f.name) for f in dataclasses.fields(t)}


def test_a_kept_table_is_the_computed_one(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv(sun.CACHE_ENV, str(tmp_path))
    first = sun.SunTable.compute(P.site, P.solar, T0, T0 + 6 * 3600.0)
    files = list(tmp_path.glob("sun-*.npz"))
    assert len(files) == 1
    again = sun.SunTable.compute(P.site, P.solar, T0, T0 + 6 * 3600.0)
    for name, a in _arrays(first).items():
        assert np.array_equal(a, getattr(again, name)), name
    assert np.array_equal(sun.SunTable._compute(P.site, P.solar, T0, T0 + 6 * 3600.0, 60.0).e0, again.e0)
    # another span, site or solar constant is another table
    other = sun.SunTable.compute(P.site, dataclasses.replace(P.solar, solar_constant=1300.0), T0, T0 + 6 * 3600.0)
    assert len(list(tmp_path.glob("sun-*.npz"))) == 2 and not np.array_equal(other.e0, first.e0)


def test_a_process_reads_it_without_pandas_or_pvlib(tmp_path: Path) -> None:
    code = (
        "import sys; from sitl_aircraft.sun import SunTable; from sitl_aircraft.params import load_params;"
        "p = load_params('martin2018'); t = SunTable.compute(p.site, p.solar, 1.48e9, 1.48e9 + 3600.0);"
        "print(int('pandas' in sys.modules), int('pvlib' in sys.modules), repr(float(t.e0.sum())))"
    )
    env = {**os.environ, sun.CACHE_ENV: str(tmp_path)}
    cold = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True).stdout
    warm = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True).stdout
    assert cold.split()[:2] == ["1", "1"] and warm.split()[:2] == ["0", "0"]
    assert cold.split()[2] == warm.split()[2]


def test_a_damaged_file_is_computed_again_and_no_cache_keeps_nothing(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv(sun.CACHE_ENV, str(tmp_path))
    good = sun.SunTable.compute(P.site, P.solar, T0, T0 + 3600.0)
    (f,) = tmp_path.glob("sun-*.npz")
    f.write_bytes(f.read_bytes()[:100])  # cut short
    assert np.array_equal(sun.SunTable.compute(P.site, P.solar, T0, T0 + 3600.0).u, good.u)
    np.savez(f, t=np.arange(3.0))  # a file of another shape
    assert np.array_equal(sun.SunTable.compute(P.site, P.solar, T0, T0 + 3600.0).u, good.u)
    monkeypatch.setenv(sun.CACHE_ENV, "")
    assert sun.cache_dir() is None
    sun.SunTable.compute(P.site, P.solar, T0 + 7200.0, T0 + 9000.0)
    assert len(list(tmp_path.glob("sun-*.npz"))) == 1


def test_spans_of_the_same_days_on_the_same_grid_share_one_table(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Forecasts from states 80 s apart ask SunTable.of_days for spans of their own: one table is
    computed (on the grid of the first), the others read it, and sampled on their own grid
    the values are compute()'s of their own span, bit for bit."""
    real = sun.SunTable._compute.__func__
    computed = count_sun_computes(monkeypatch, tmp_path)
    for k in range(4):
        t = T0 + 600.0 + 240.0 * k  # states on the 60 s grid of T0
        table = sun.SunTable.of_days(P.site, P.solar, t - 600.0, t + 14 * 3600.0)
        assert table.t[0] <= t - 600.0 and table.t[-1] >= t + 14 * 3600.0
        own = real(sun.SunTable, P.site, P.solar, t - 600.0, t + 14 * 3600.0, 60.0)
        at = t + 60.0 * np.arange(14 * 60)
        for name, a in own.sample(at)._asdict().items():
            assert np.array_equal(a, getattr(table.sample(at), name)), (k, name)
    assert len(computed) == 1 and len(list(tmp_path.glob("sun-*.npz"))) == 1
    with pytest.raises(ValueError, match="not in"):
        sun.SunTable.of_days(P.site, P.solar, T0, T0 + 3600.0, step=0.0)


def test_a_kept_trim_schedule_is_the_computed_one(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """The state machine's trim schedule (some 75 IPOPT trims) is computed once and read back,
    bit for bit; another climb angle or aircraft is another schedule."""
    from sitl_aircraft.trim import TrimSolver, TrimTable

    monkeypatch.setenv(sun.CACHE_ENV, str(tmp_path))
    solver = TrimSolver(P)
    first = TrimTable.compute(solver, 0.05)
    (f,) = tmp_path.glob("trim-*.npz")
    solved = []
    monkeypatch.setattr(TrimSolver, "solve", lambda *a, **k: solved.append(a) or pytest.fail("solved again"))
    again = TrimTable.compute(solver, 0.05)
    assert not solved
    for name in ("h", "level", "climb", "glide"):
        assert np.array_equal(getattr(first, name), getattr(again, name)), name
    assert again.climb_gamma == first.climb_gamma
    monkeypatch.undo()
    monkeypatch.setenv(sun.CACHE_ENV, str(tmp_path))
    f.write_bytes(f.read_bytes()[:50])  # damaged: computed again
    assert np.array_equal(TrimTable.compute(solver, 0.05).level, first.level)
    TrimTable.compute(solver, 0.04)
    heavier = dataclasses.replace(P, mass=P.mass + 10.0)
    TrimTable.compute(TrimSolver(heavier), 0.05)
    assert len(list(tmp_path.glob("trim-*.npz"))) == 3


def test_a_dawn_keeps_its_crossings_not_the_days_table(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """``sunrise_utc`` (each sweep case asks for one) keeps the day's sunrise and sunset times,
    a few hundred bytes, not the day's table (some 90 kB); read back, they are the computed
    table's crossings, without computing again; a polar night is refused both times."""
    import datetime as dt

    from sitl_aircraft.mission import local_midnight_utc, sunrise_utc
    from sitl_aircraft.params import ConfigError, Site

    computed = count_sun_computes(monkeypatch, tmp_path)
    day = dt.date(2016, 12, 21)
    first = sunrise_utc(day, P.site)
    (kept,) = tmp_path.iterdir()
    assert kept.name.startswith("crossings-") and kept.stat().st_size < 2000 and len(computed) == 1
    assert sunrise_utc(day, P.site) == first and len(computed) == 1
    t0 = local_midnight_utc(day, P.site)
    rises, _ = sun.SunTable._compute(P.site, P.solar, t0, t0 + 86400.0, sun.GRID_STEP_S).crossings()  # zenith only
    assert first == round(rises[0])
    north = Site(latitude_deg=80.0, longitude_deg=0.0, utc_offset_h=0.0)
    for _ in range(2):
        with pytest.raises(ConfigError, match="does not rise"):
            sunrise_utc(day, north)
    assert len(computed) == 3  # the dawn, the table computed here, the polar night once

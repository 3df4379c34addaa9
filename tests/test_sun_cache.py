"""Sun tables kept on disk (sitl_aircraft.sun): a table read back is the table computed, bit
for bit, without importing pandas or pvlib; a damaged file is computed again; an empty
HALE_SUN_CACHE keeps nothing."""

from __future__ import annotations

import dataclasses
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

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

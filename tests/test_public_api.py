"""The Python API: ``import gcs_planner`` is fast and gives a small documented surface
with ``__version__``; a notebook-style session uses only that surface (the README's example,
run as written: a short rehearsal recorded, loaded into DataFrames, something computed)."""

from __future__ import annotations

import importlib.metadata
import math
import pathlib
import re
import subprocess
import sys

import numpy as np
import pytest

import gcs_planner as gp

README = pathlib.Path(__file__).resolve().parents[1] / "README.md"


def _readme_example() -> str:
    text = README.read_text(encoding="utf-8")
    section = text.split("\n## Python API\n", 1)[1].split("\n## ", 1)[0]
    (code,) = re.findall(r"```python\n(.*?)```", section, flags=re.DOTALL)
    return code


def test_the_surface_and_its_version():
    assert gp.__version__ == importlib.metadata.version("hale-gcs")
    assert sorted(gp.__all__) == [
        "__version__",
        "baseline",
        "dataframes",
        "forecast_from",
        "load",
        "run_rehearsal",
        "trim",
    ]
    for name in gp.__all__[1:]:
        fn = getattr(gp, name)
        assert callable(fn) and fn.__doc__, name
    with pytest.raises(AttributeError):
        gp.no_such_function  # noqa: B018


def test_import_is_light():
    """``import gcs_planner`` loads neither CasADi nor pandas nor pvlib (the README says so)."""
    code = (
        "import sys, gcs_planner; print(sorted(m for m in ('casadi', 'pandas', 'pvlib', 'matplotlib') "
        "if m in sys.modules))"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60, check=True)
    assert r.stdout.strip() == "[]"


def test_a_submodule_import_does_not_hide_a_function():
    import gcs_planner.forecast
    import gcs_planner.runs.rehearse  # noqa: F401

    assert gp.run_rehearsal.__module__ == gp.forecast_from.__module__ == "gcs_planner.api"


def test_trim_and_baseline():
    tr = gp.trim()
    assert tr.power == pytest.approx(2863.3, abs=0.5) and tr.V == pytest.approx(32.59, abs=0.01)  # README, "Measured"
    b = gp.baseline("orbit", season="winter", hours=1.0)
    s = b.summary()
    assert s["kind"] == "orbit" and b.t[-1] - b.t[0] == pytest.approx(3600.0)
    with pytest.raises(Exception, match="unknown baseline kind"):
        gp.baseline("zigzag")


def test_dataframes_of_a_synthetic_recording(tmp_path):
    from test_export import write_synthetic_recording

    path = tmp_path / "run.mcap"
    written = write_synthetic_recording(path, hours=0.2, planner="nmpc")
    frames = gp.dataframes(path)
    assert set(frames) == {"states", "solves", "plans", "events"}
    st = frames["states"]
    assert len(st) == written["n_states"] and str(st.index.tz) == "UTC" and st.index.name == "time_utc"
    assert st.index[0].timestamp() == pytest.approx(written["t0"])
    assert st.attrs["units"]["h"] == "m" and st.attrs["units"]["soc"] == "-"
    f = gp.load(path)
    np.testing.assert_allclose(st["soc"].to_numpy(), f.states["E"] / f.vehicle.capacity)
    assert len(frames["solves"]) == len(f.solves) and len(frames["plans"]) == len(f.plans)
    assert (frames["plans"]["n_nodes"] > 1).all()
    # a forecast from the state recorded 0.1 h in: it starts there, with the recorded battery
    night = gp.forecast_from(path, at_h=0.1, hours=12.0)
    k = int(np.searchsorted(f.t, f.t[0] + 360.0))
    assert night.t[0] == pytest.approx(f.t[k]) and night.E[0] == pytest.approx(f.states["E"][k])
    assert night.summary()["hours"] >= 12.0 and night.night_end == night.t[-1]  # at least 12 h: through the night
    with pytest.raises(Exception, match="outside the recording"):
        gp.forecast_from(path, at_h=5.0)


@pytest.mark.slow  # a short rehearsal through the vehicle subprocess: about 7 s here, more on a loaded machine
def test_the_readme_notebook(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)  # the example writes into ./logs
    ns: dict = {}
    exec(compile(_readme_example(), str(README), "exec"), ns)  # noqa: S102
    summary, states = ns["summary"], ns["states"]
    mcap = pathlib.Path(summary["mcap"])
    assert mcap.parent.resolve() == (tmp_path / "logs").resolve() and mcap.exists()
    # one row a second, SI units, and the battery power integrates to the energy used
    assert float(np.median(np.diff(states["t"]))) == pytest.approx(1.0)
    used_MJ = (states["E"].iloc[0] - states["E"].iloc[-1]) / 1e6
    assert used_MJ > 0.0 and ns["drawn_MJ"] == pytest.approx(used_MJ, rel=0.02)
    assert 0.0 < ns["soc"].min() <= ns["soc"].max() <= 1.0
    margin = ns["night"].summary()["margin_MJ"]
    assert math.isfinite(margin)
    assert "MJ drawn; night margin" in capsys.readouterr().out

"""Wind fields of the truth: the built-in climatology against its radiosonde source, the
uniform and tabulated fields, the ``wind`` command, and a rehearsal the wind carries."""

from __future__ import annotations

import json
import pathlib
import subprocess
import sys

import numpy as np
import pytest
from test_forecast_at import orbit_rehearsal

from sitl_aircraft.params import ConfigError, load_params
from sitl_aircraft.vehicle.disturbances import Disturbances
from sitl_aircraft.wind import climatology_profile, components, parse_wind, speed_from

STATIONS = pathlib.Path(__file__).resolve().parents[2] / "shared" / "wind" / "stations"
P = load_params()


def _station(name: str):
    scipy_io = pytest.importorskip("scipy.io")
    path = STATIONS / f"sttn_deg{name}.mat"
    if not path.is_file():
        pytest.skip(f"{path} is not here (the radiosonde source of the climatology)")
    return scipy_io.loadmat(path, squeeze_me=True, struct_as_record=False)["tst_station"]


@pytest.mark.parametrize("name", ["35N", "20N", "00N", "15S", "35S"])
@pytest.mark.parametrize("day", [1, 15, 100, 196, 365])
def test_the_climatology_gives_each_stations_own_profile(name: str, day: int) -> None:
    """At a station's latitude the profile is the file's: every percentile's speed within
    0.01 m/s (interpolated between percentiles where asked between them), the median's
    direction turned to the direction the wind blows from."""
    st = _station(name)
    for k, perc in enumerate(st.percs):
        alts, speed, from_deg, note = climatology_profile(float(st.lat), day, 100.0 * float(perc))
        assert note == "" and np.allclose(alts, st.alts)
        assert np.allclose(speed, st.wnd_mag[day - 1, k], atol=0.011), (name, day, perc)
    _, _, from_deg, _ = climatology_profile(float(st.lat), day, 50.0)
    diff = (from_deg - (st.wnd_dir[day - 1, 1] + 180.0)) % 360.0
    assert np.all(np.minimum(diff, 360.0 - diff) < 0.02)


def test_the_srinagar_january_jet_is_a_westerly() -> None:
    """The file's angle is where the wind blows to: the January jet stream over Srinagar, a
    westerly, must come FROM the west here (and the tropical easterly jet over India in July
    from the east)."""
    _, speed, from_deg, _ = climatology_profile(34.0833, 15, 50.0)
    assert speed[0] > 25.0 and 250.0 < from_deg[0] < 290.0
    _, speed, from_deg, _ = climatology_profile(20.25, 196, 50.0)
    assert speed[1] > 20.0 and 60.0 < from_deg[1] < 120.0


def test_between_stations_and_beyond_them() -> None:
    lo, hi = climatology_profile(24.85, 100, 50.0), climatology_profile(30.3167, 100, 50.0)
    mid = climatology_profile(27.58, 100, 50.0)
    n_lo, e_lo = components(lo[1], lo[2])
    n_hi, e_hi = components(hi[1], hi[2])
    n_mid, e_mid = components(mid[1], mid[2])
    assert np.allclose(n_mid, 0.5 * (n_lo + n_hi), atol=0.05) and np.allclose(e_mid, 0.5 * (e_lo + e_hi), atol=0.05)
    far = climatology_profile(50.0, 100, 50.0)
    assert "beyond the climatology's stations" in far[3] and np.allclose(
        far[1], climatology_profile(34.0833, 100, 50.0)[1]
    )
    with pytest.raises(ConfigError, match="percentile"):
        climatology_profile(0.0, 100, 10.0)


def test_uniform_wind_and_its_direction_convention() -> None:
    w = parse_wind("15@270")  # from the west: blows towards the east
    n, e = w.at(np.array([0.0, 20e3]), 0.0)
    assert np.allclose(n, 0.0, atol=1e-9) and np.allclose(e, 15.0)
    s, f = speed_from(*components(7.0, 45.0))
    assert s == pytest.approx(7.0) and f == pytest.approx(45.0)
    assert parse_wind("15@270").describe() == "15@270" and parse_wind("calm").calm and parse_wind(None).calm


def test_a_csv_table_is_interpolated_in_altitude_and_time(tmp_path: pathlib.Path) -> None:
    path = tmp_path / "wind.csv"
    path.write_text(
        "altitude_m,speed_mps,from_deg,time_utc\n"
        "18000,10,0,2026-01-01T00:00:00Z\n22000,20,0,2026-01-01T00:00:00Z\n"
        "18000,30,90,2026-01-01T06:00:00Z\n22000,30,90,2026-01-01T06:00:00Z\n"
    )
    w = parse_wind(str(path))
    t0 = 1767225600.0  # 2026-01-01T00:00Z
    n, e = w.at(np.array([20000.0, 17000.0, 30000.0]), t0)
    assert np.allclose(n, [-15.0, -10.0, -20.0]) and np.allclose(
        e, 0.0
    )  # from north: towards south; clamped at the ends
    n, e = w.at(20000.0, t0 + 3 * 3600.0)
    assert float(n) == pytest.approx(-7.5) and float(e) == pytest.approx(-15.0)


@pytest.mark.parametrize(
    "text, words",
    [
        ("fast", "expected calm, SPEED@FROM_DEG"),
        ("x@270", "expected SPEED@FROM_DEG"),
        ("-3@270", "speed must be in"),
        ("500@270", "speed must be in"),
        ("climatology:5", "out of range [25, 99]"),
        ("/nonexistent/wind.csv", "cannot read it"),
    ],
)
def test_bad_wind_is_one_clear_error(text: str, words: str) -> None:
    with pytest.raises(ConfigError, match=words.replace("[", r"\[").replace("]", r"\]")):
        parse_wind(text, site=P.site, t_start=1.7e9, t_end=1.7e9)


@pytest.mark.parametrize(
    "content, words",
    [
        ("h,speed\n1,2\n", "the header must be"),
        ("altitude_m,speed_mps,from_deg,gust\n1,2,3,4\n", "unknown column 'gust'"),
        ("altitude_m,speed_mps,from_deg\n18000,abc,0\n", "line 2"),
        ("altitude_m,speed_mps,from_deg\n18000,nan,0\n", "line 2"),
        ("altitude_m,speed_mps,from_deg\n18000,5,0\n18000,6,0\n", "given twice"),
    ],
)
def test_bad_wind_file_is_one_clear_error(tmp_path: pathlib.Path, content: str, words: str) -> None:
    path = tmp_path / "w.csv"
    path.write_text(content)
    with pytest.raises(ConfigError, match=words):
        parse_wind(str(path))
    with pytest.raises(ConfigError, match="wind"):
        Disturbances(wind=str(path))


def test_the_wind_command(tmp_path: pathlib.Path) -> None:
    res = subprocess.run(
        [
            sys.executable,
            "-m",
            "gcs_planner.cli",
            "wind",
            "--site",
            "34.08,74.83",
            "--date",
            "2026-01-15",
            "--percentile",
            "50",
            "--json",
        ],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert res.returncode == 0, res.stderr
    out = json.loads(res.stdout)
    assert set(out) >= {"altitude_m", "speed_mps", "from_deg"} and len(out["speed_mps"]) == 6
    st = _station("35N")
    assert np.allclose(out["speed_mps"], st.wnd_mag[14, 1], atol=1.0)  # within 1 m/s of the file's day
    bad = subprocess.run(
        [sys.executable, "-m", "gcs_planner.cli", "wind", "--wind", "junk"], capture_output=True, text=True, timeout=120
    )
    assert bad.returncode == 2 and len(bad.stderr.strip().splitlines()) == 1 and "Traceback" not in bad.stderr


@pytest.mark.slow
def test_the_truth_is_carried_by_the_wind_and_repeats(
    tmp_path: pathlib.Path, tmp_path_factory: pytest.TempPathFactory, capsys: pytest.CaptureFixture[str]
) -> None:
    """A 15 m/s west wind the orbit planner does not know carries the aircraft east of its
    circle (the station radius 3000 m); the same wind flown twice records the same flight.
    The calm and the first windy flight are the whole command's (subprocesses), shared with the
    tests that read the same flights (tests/test_forecast_at.py's orbit_rehearsal); the second
    windy flight is flown here, in this process, from the same command line."""
    from gcs_planner.cli import main
    from gcs_planner.log.flight import load_flight

    calm = orbit_rehearsal(tmp_path_factory)
    windy = orbit_rehearsal(tmp_path_factory, "--wind", "15@270")
    again = _rehearse_here(
        capsys, "--planner", "orbit", "--hours", "0.2", "--out", str(tmp_path / "w2"), "--wind", "15@270"
    )
    assert calm["max_radius_m"] < 3100.0 and windy["max_radius_m"] > calm["max_radius_m"] + 300.0
    a, b = load_flight(windy["mcap"]), load_flight(again["mcap"])
    assert (
        np.array_equal(a.states["y"], b.states["y"])
        and a.states["y"].mean() > load_flight(calm["mcap"]).states["y"].mean() + 200.0
    )
    code = main(["rehearse", "--planner", "orbit", "--hours", "0.2", "--out", str(tmp_path), "--wind", "15@"])
    err = capsys.readouterr().err
    assert code == 2 and "SPEED@FROM_DEG" in err and "Traceback" not in err


@pytest.mark.slow
def test_the_nmpc_that_knows_the_wind_keeps_the_station_and_the_blind_one_does_not(
    tmp_path: pathlib.Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """A west wind of 10-22 m/s rising with altitude (15 m/s at 20 km): the NMPC given the
    field holds the hard radius (3300 m) with no breach; the same run with the wind hidden from
    the planner (``--hide-wind``) is carried out of the station and breaches (at about 860 s of
    the 1080 flown).  The command runs in this process (the vehicle and the solver in their own)."""
    profile = tmp_path / "profile.csv"
    profile.write_text("altitude_m,speed_mps,from_deg\n18000,10,270\n20000,15,270\n22000,18,270\n24500,22,270\n")
    nmpc = ("--hours", "0.3", "--wind", str(profile))
    aware = _rehearse_here(capsys, *nmpc, "--out", str(tmp_path / "aware"))
    blind = _rehearse_here(capsys, *nmpc, "--hide-wind", "--out", str(tmp_path / "blind"))
    assert aware["vehicle_breaches"] == 0 and aware["max_radius_m"] <= 3300.0 and aware["n_unrecovered"] == 0, aware
    assert blind["max_radius_m"] > 3300.0 and blind["vehicle_breaches"] >= 1, blind


def _rehearse_here(capsys: pytest.CaptureFixture[str], *args: str) -> dict:
    """``gcs-planner rehearse ARGS --quiet --json`` in this process: its summary (any exit status)."""
    from gcs_planner.cli import main

    capsys.readouterr()
    main(["rehearse", *args, "--quiet", "--json"])
    out, err = capsys.readouterr()
    assert out, err
    return json.loads(out)

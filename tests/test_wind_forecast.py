"""Wind in the forecasts, the rehearsal's station verdict and the sweep's calendar: the wind an
aircraft can hold its station in (sitl_aircraft.station_hold), a wind no altitude holds said
by the forecast (and from when) apart from the battery, a rehearsal in it ending with a clear
status, a forecast from a windy rehearsal agreeing with it, and a latitude x date sweep at the
climatology's 50th and 90th percentiles separating battery from wind."""

from __future__ import annotations

import datetime as dt
import functools
import json
import math
import pathlib
import subprocess
import sys

import numpy as np
import pytest
from helpers import free_udp_port
from test_forecast_at import orbit_rehearsal

from gcs_planner.cli import main
from gcs_planner.forecast.model import forecast, iso_utc
from sitl_aircraft.mission import Station, start_utc
from sitl_aircraft.params import load_params
from sitl_aircraft.station_hold import hold_envelope
from sitl_aircraft.trim import initial_state
from sitl_aircraft.wind import parse_wind

P = load_params()
STATION = Station.of(P)


@functools.cache
def _env():  # noqa: ANN202 (a HoldEnvelope)
    """The aircraft's station-holding envelope (about a second of trim solves: at first use, not
    when a worker collects the module)."""
    return hold_envelope(P)


T0 = start_utc(P, season="winter")  # as forecast --season winter starts


def _iso(t: float) -> str:
    return dt.datetime.fromtimestamp(t, dt.timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ")


def _ramp(path: pathlib.Path, t_calm: float, t_full: float, speed: float = 80.0) -> pathlib.Path:
    """A west wind, the same at every altitude: calm until ``t_calm``, rising linearly to
    ``speed`` m/s at ``t_full`` (UNIX s)."""
    rows = ["altitude_m,speed_mps,from_deg,time_utc"]
    for t, s in ((t_calm, 0.0), (t_full, speed)):
        rows += [f"{h},{s},270,{_iso(t)}" for h in (15000, 30000)]
    path.write_text("\n".join(rows) + "\n")
    return path


def _lost_from(t_calm: float, t_full: float, speed: float = 80.0) -> float:
    """The first time the ramp of :func:`_ramp` leaves no altitude that holds the station (the
    envelope's verdict every 0.5 s; the wind is the same at every altitude).  Its first loss is
    the gap between turning and facing the wind (about 28 m/s), not the fastest flight."""
    env = _env()
    t = np.arange(t_calm, t_full + 0.5, 0.5)
    w = speed * np.clip((t - t_calm) / (t_full - t_calm), 0.0, 1.0)
    lost = env.excess(np.repeat(w[:, None], env.h.size, axis=1), STATION.radius_hard) > 0.0
    assert not lost[0] and lost[-1]
    return float(t[np.argmax(lost)])


def test_the_wind_the_aircraft_holds_its_station_in() -> None:
    """The fastest straight level flight rises with altitude (thinner air); turning holds less
    wind higher up (the slowest speed rises); between the two ways a wind is not held there,
    and a wind above v_max at every altitude is lost."""
    env = _env()
    assert np.all(np.diff(env.v_max) > 0.0) and np.all(env.v_max > env.v_min + 5.0)
    w_turn = env.w_turn(STATION.radius_hard)
    assert np.all(np.diff(w_turn) < 0.0) and np.all(w_turn < env.v_min)
    # about g R tan(5 deg) / (pi v_min): 27.7 m/s at h_min for the published aircraft and 3300 m
    assert w_turn[0] == pytest.approx(P.atmosphere.g * 3300.0 * math.tan(math.radians(5.0)) / (math.pi * env.v_min[0]))
    # the numbers README gives: turning up to 27.7 m/s at h_min and 17.5 m/s at h_max, facing 32.6-40.8 and 51.5-68.1
    # m/s
    assert (round(w_turn[0], 1), round(w_turn[-1], 1)) == (27.7, 17.5)
    assert [round(float(v), 1) for v in (env.v_min[0], env.v_max[0], env.v_min[-1], env.v_max[-1])] == [
        32.6,
        40.8,
        51.5,
        68.1,
    ]
    held = lambda w: float(env.excess(np.full(env.h.size, w), STATION.radius_hard)) <= 0.0  # noqa: E731
    assert held(0.0) and held(15.0) and held(0.5 * (env.v_min[0] + env.v_max[0]))
    assert not held(env.v_max[-1] + 1.0)  # faster than the aircraft anywhere
    assert not held(w_turn[0] + 0.5) and w_turn[0] + 0.5 < env.v_min[0]  # too strong to turn in, too slow to face
    # facing the wind costs the straight flight at the wind's speed: more the faster
    p = env.power(env.h[0], np.array([env.v_min[0], 0.5 * (env.v_min[0] + env.v_max[0]), env.v_max[0]]))
    assert np.all(np.diff(p) > 0.0)


def test_a_wind_no_altitude_holds_is_said_apart_from_the_battery() -> None:
    """30 m/s from the west: too strong to turn in within the 3300 m hard radius and too slow
    to face at every allowed altitude.  The forecast says the station is lost from its start,
    and, apart from it, that the battery lasts the night (turning costs no extra power)."""
    x = initial_state(P)
    calm = forecast(P, STATION, T0, x, planner="state-machine").summary()
    windy = forecast(P, STATION, T0, x, planner="state-machine", wind=parse_wind("30@270")).summary()
    assert (
        calm["station_held"]
        and calm["t_station_lost_utc"] is None
        and calm["wind"] == "calm"
        and calm["drift_max_m"] == 0.0
    )
    assert not windy["station_held"] and windy["t_station_lost_utc"] == windy["t_start_utc"]
    assert "hard radius 3300 m" in windy["station_lost_reason"]
    assert windy["survives"] and windy["margin_MJ"] > 0.0 and windy["t_empty_utc"] is None
    # a wind it can fly against at h_min costs energy there (facing it, 38 m/s), holds the station
    faced = forecast(P, STATION, T0, x, planner="nmpc", wind=parse_wind("38@270")).summary()
    assert (
        faced["station_held"]
        and faced["margin_MJ"] < forecast(P, STATION, T0, x, planner="nmpc").summary()["margin_MJ"] - 5.0
    )


def test_a_calm_field_forecasts_the_calm_numbers() -> None:
    x = initial_state(P)
    for planner in ("nmpc", "state-machine", "orbit"):
        a = forecast(P, STATION, T0, x, planner=planner)
        b = forecast(P, STATION, T0, x, planner=planner, wind=parse_wind("calm"))
        assert np.array_equal(a.E, b.E) and np.array_equal(a.h, b.h)


def test_the_forecast_says_from_when_the_station_is_lost(
    tmp_path: pathlib.Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """Calm until 2 h after dawn, then a west wind rising to 80 m/s an hour later: the station
    is lost from when the wind leaves no altitude that holds it (to the forecast's 60 s step);
    the command line says so, a bad --wind is one line."""
    t_calm, t_full = T0 + 2 * 3600.0, T0 + 3 * 3600.0
    path = _ramp(tmp_path / "ramp.csv", t_calm, t_full)
    expect = _lost_from(t_calm, t_full)
    f = forecast(P, STATION, T0, initial_state(P), planner="nmpc", wind=parse_wind(str(path)))
    s = f.summary()
    assert not s["station_held"] and 0.0 <= f.t_station_lost - expect < 60.0 + 1e-6, (
        s["t_station_lost_utc"],
        iso_utc(expect),
    )
    assert s["drift_max_m"] > 100e3  # 80 m/s is faster than the aircraft: carried away
    assert main(["forecast", "--season", "winter", "--wind", str(path), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert (out["station_held"], out["t_station_lost_utc"], out["wind"]) == (False, s["t_station_lost_utc"], str(path))
    assert main(["forecast", "--season", "winter", "--wind", str(path)]) == 0
    assert f"STATION LOST to the wind ({path}) from {s['t_station_lost_utc']}" in capsys.readouterr().out
    assert main(["forecast", "--wind", "15@"]) == 2
    err = capsys.readouterr().err
    assert "SPEED@FROM_DEG" in err and len(err.strip().splitlines()) == 1 and "Traceback" not in err


def test_nmpc_loop_refuses_a_wind() -> None:
    from gcs_planner.forecast.model import ForecastError

    with pytest.raises(ForecastError, match="calm air"):
        forecast(P, STATION, T0, initial_state(P), planner="nmpc-loop", wind=parse_wind("15@270"))


def _cli(*args: str, timeout: float = 600) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "gcs_planner.cli", *args], capture_output=True, text=True, timeout=timeout
    )


@pytest.mark.slow
def test_a_rehearsal_in_a_wind_no_altitude_holds_ends_saying_so(
    tmp_path: pathlib.Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """Calm for 330 s, then within a second a west wind of 80 m/s, faster than the aircraft
    flies anywhere: the orbit rehearsal of 0.5 h ends as soon as the gale is within its
    planning horizon (15 min: no plan into it would keep the station), exit status 1, the
    summary's station_held false, from when (to the second) and the one-line reason; a
    forecast from its recording (the recorded wind by default) loses the station at the same
    time, to its 60 s step."""
    t0 = start_utc(P, season="winter")
    t_calm, t_full = t0 + 330.0, t0 + 331.0
    path = _ramp(tmp_path / "gale.csv", t_calm, t_full)
    expect = _lost_from(t_calm, t_full)
    assert expect - t_calm <= 1.0
    res = _cli(
        "rehearse",
        "--planner",
        "orbit",
        "--hours",
        "0.5",
        "--wind",
        str(path),
        "--out",
        str(tmp_path),
        "--quiet",
        "--json",
    )
    assert res.returncode == 1, res.stderr
    s = json.loads(res.stdout)
    assert s["station_held"] is False and s["aborted"].startswith(
        f"station lost from {s['t_station_lost_utc']} (the known wind): the wind at every altitude"
    )
    lost = dt.datetime.fromisoformat(s["t_station_lost_utc"].replace("Z", "+00:00")).timestamp()
    assert 0.0 <= lost - expect <= 1.0 and s["hours"] * 3600.0 <= 80.0 and s["wall_s"] < 60.0, s
    assert "station lost" in res.stderr
    assert main(["forecast", "--from", s["mcap"], "--at", "0", "--json"]) == 0
    f = json.loads(capsys.readouterr().out)
    assert f["wind"] == str(path) and f["station_held"] is False
    t_f = dt.datetime.fromisoformat(f["t_station_lost_utc"].replace("Z", "+00:00")).timestamp()
    assert 0.0 <= t_f - expect < 60.0 + 1e-6
    assert main(["forecast", "--from", s["mcap"], "--at", "0", "--wind", "calm", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["station_held"] is True


@pytest.mark.slow
def test_a_forecast_from_a_windy_rehearsal_agrees_with_it(
    tmp_path: pathlib.Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """A state-machine rehearsal of 3 h from dawn in a west wind rising with altitude (10-22 m/s,
    15 m/s at 20 km): its state 1 h after dawn, forecast with the recorded wind (the default),
    ends within 0.5 % of the battery the rehearsal had 3 h after dawn (tests/test_forecast.py's
    rule for a calm day, whose rehearsal and forecast run as whole commands) and holds the
    station.  Both commands run in this process (the vehicle in its own)."""
    from gcs_planner.log.flight import load_flight

    profile = tmp_path / "profile.csv"
    profile.write_text("altitude_m,speed_mps,from_deg\n18000,10,270\n20000,15,270\n22000,18,270\n24500,22,270\n")
    capsys.readouterr()
    main(
        [
            "rehearse",
            "--planner",
            "state-machine",
            "--hours",
            "3",
            "--wind",
            str(profile),
            "--out",
            str(tmp_path),
            "--quiet",
            "--json",
        ]
    )
    res = capsys.readouterr()
    assert res.out, res.err
    s = json.loads(res.out)
    assert s["station_held"] is True and s["aborted"] is None
    code = main(["forecast", "--from", s["mcap"], "--at", "1", "--json"])
    fc = capsys.readouterr()
    assert code == 0, fc.err
    out = json.loads(fc.out)
    assert out["wind"] == str(profile) and out["station_held"] and out["planner"] == "state-machine"
    fl = load_flight(s["mcap"])
    t = fl.t
    k1 = int(np.argmin(np.abs(t - (t[0] + 3600.0))))
    k = int(np.argmin(np.abs(t - (t[0] + 3 * 3600.0))))
    assert abs(t[k] - (t[0] + 3 * 3600.0)) <= 1.0
    from sitl_aircraft.layout import STATE

    f = forecast(
        fl.recorded.vehicle_params,
        Station(fl.vehicle.station_radius, fl.vehicle.station_radius_hard),
        t[k1],
        np.array([fl.states[name][k1] for name in STATE]),
        planner="state-machine",
        wind=parse_wind(str(profile)),
    )
    assert f.summary()["E_min_MJ"] == pytest.approx(out["E_min_MJ"], abs=1e-9)
    assert float(np.interp(t[k], f.t, f.E)) / 1e6 == pytest.approx(fl.states["E"][k] / 1e6, rel=0.005)
    # calm air's forecast of the same rehearsal misses it (the wind's downwind bank faces the morning sun)
    calm = forecast(
        fl.recorded.vehicle_params,
        Station(fl.vehicle.station_radius, fl.vehicle.station_radius_hard),
        t[k1],
        np.array([fl.states[name][k1] for name in STATE]),
        planner="state-machine",
    )
    assert abs(float(np.interp(t[k], calm.t, calm.E)) / fl.states["E"][k] - 1.0) > 0.02


@pytest.mark.slow
def test_a_sweep_at_the_50th_and_90th_percentile_separates_battery_from_wind(
    tmp_path: pathlib.Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """Latitude x date in January with the climatology at its 50th and 90th percentile: at 40
    deg the battery does not last the night (whatever the wind); at 34 deg (Srinagar) the 90th
    percentile's jet leaves no altitude that holds the station on a day whose battery lasts,
    the 50th does not; the rows say which (``infeasible``) and the calendar hatches the wind's
    days apart from the battery's."""
    from gcs_planner.sweep.figures import WIND_LABEL, draw_calendar

    spec = tmp_path / "wind.toml"
    spec.write_text(
        '[sweep]\nlatitude_deg = [20.0, 34.0, 40.0]\ndate = ["2026-01-01", "2026-01-05"]\n'
        'wind = ["climatology:50", "climatology:90"]\n'
    )
    out = tmp_path / "out"
    assert main(["sweep", str(spec), "--out", str(out), "--workers", "1", "--json"]) == 0
    s = json.loads(capsys.readouterr().out)
    assert (s["n_cases"], s["n_failed"]) == (12, 0)
    r = {(x["latitude_deg"], x["date"], x["wind"]): x for x in s["results"]}
    assert all(
        "battery" in (r[(40.0, d, w)]["infeasible"] or "")
        for d in ("2026-01-01", "2026-01-05")
        for w in ("climatology:50", "climatology:90")
    )
    assert all(r[(34.0, d, "climatology:50")]["infeasible"] is None for d in ("2026-01-01", "2026-01-05"))
    windy = [r[(34.0, d, "climatology:90")] for d in ("2026-01-01", "2026-01-05")]
    assert any(
        x["infeasible"] == "wind" and x["survives"] and not x["station_held"] and x["t_station_lost_utc"] for x in windy
    )
    assert all(
        r[(20.0, d, w)]["infeasible"] is None
        for d in ("2026-01-01", "2026-01-05")
        for w in ("climatology:50", "climatology:90")
    )
    assert (out / "calendar.png").is_file()
    header = (out / "results.csv").read_text().splitlines()[0].split(",")
    assert {"wind", "station_held", "t_station_lost_utc", "infeasible"} <= set(header)
    panels = [({"wind": w}, [x for x in s["results"] if x["wind"] == w]) for w in ("climatology:50", "climatology:90")]
    fig = draw_calendar(panels)
    axes = [a for a in fig.axes if a.get_gid() != "counts" and a.get_title(loc="left").startswith("wind")]
    gids = [{p.get_gid() for p in a.patches} for a in axes]
    assert "infeasible-battery" in gids[0] and "infeasible-wind" not in gids[0]
    assert {"infeasible-battery", "infeasible-wind"} <= gids[1]
    assert WIND_LABEL in [t.get_text() for t in fig.legends[0].get_texts()]
    # a calm case's key is the one it had before the wind dimension (finished sweeps resume)
    import hashlib

    from gcs_planner.sweep.spec import Case

    calm = Case(
        mode="model",
        planner="state-machine",
        season=None,
        date="2026-01-01",
        latitude_deg=20.0,
        longitude_deg=None,
        station_radius_m=0.0,
        hours=24.0,
        aircraft="martin2018",
    )
    old = {
        "mode": "model",
        "planner": "state-machine",
        "season": None,
        "date": "2026-01-01",
        "lat": 20.0,
        "lon": None,
        "radius": 0.0,
        "hours": 24.0,
        "aircraft": "martin2018",
        "set": [],
        "reserve": 0.0,
    }
    assert (
        calm.key == hashlib.sha1(json.dumps(old, sort_keys=True).encode()).hexdigest()[:16]
        and "wind" not in calm.describe()
    )


def test_a_bad_sweep_wind_is_one_line(tmp_path: pathlib.Path, capsys: pytest.CaptureFixture[str]) -> None:
    spec = tmp_path / "bad.toml"
    spec.write_text('[sweep]\nwind = ["climatology:10"]\n')
    assert main(["sweep", str(spec), "--out", str(tmp_path / "o"), "--json"]) == 2
    err = capsys.readouterr().err
    assert "percentile" in err and len(err.strip().splitlines()) == 1


@pytest.mark.slow
def test_fly_knows_the_wind_it_is_given(tmp_path: pathlib.Path, capsys: pytest.CaptureFixture[str]) -> None:
    """``fly --wind FIELD``: the ground station flying a running (lockstep) vehicle knows the
    field, ends the run when a gale within its horizon leaves no altitude that holds the
    station (exit 1, station_held false, from when), and records the field in /config, so a
    forecast from the recording flies it by default; a bad field is one line before connecting."""

    t0 = start_utc(P, season="winter")
    path = _ramp(tmp_path / "gale.csv", t0 + 330.0, t0 + 331.0)
    expect = _lost_from(t0 + 330.0, t0 + 331.0)
    port = free_udp_port()
    veh = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "sitl_aircraft.cli",
            "--gcs",
            f"udpout:127.0.0.1:{port}",
            "--season",
            "winter",
            "--lockstep",
            "--hours",
            "1",
            "--wind",
            str(path),
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    try:
        gcs = _cli(
            "fly",
            "--connect",
            f"udpin:127.0.0.1:{port}",
            "--hours",
            "0.5",
            "--planner",
            "orbit",
            "--wind",
            str(path),
            "--out",
            str(tmp_path),
            "--quiet",
            "--json",
            timeout=120,
        )
    finally:
        veh.terminate()
        veh.communicate(timeout=10)
    assert gcs.returncode == 1, gcs.stderr
    s = json.loads(gcs.stdout)
    lost = dt.datetime.fromisoformat(s["t_station_lost_utc"].replace("Z", "+00:00")).timestamp()
    assert (
        s["station_held"] is False and s["aborted"].startswith("station lost from") and 0.0 <= lost - expect <= 1.0
    ), s
    assert main(["forecast", "--from", s["mcap"], "--at", "0", "--json"]) == 0
    f = json.loads(capsys.readouterr().out)
    assert f["wind"] == str(path) and f["station_held"] is False
    bad = _cli(
        "fly", "--connect", f"udpin:127.0.0.1:{free_udp_port()}", "--wind", "15@", "--out", str(tmp_path), timeout=20
    )
    assert bad.returncode == 2 and "SPEED@FROM_DEG" in bad.stderr and len(bad.stderr.strip().splitlines()) == 1


@pytest.mark.slow
def test_the_report_shows_the_wind_and_the_drift(
    tmp_path: pathlib.Path, tmp_path_factory: pytest.TempPathFactory
) -> None:
    """A 0.2 h orbit rehearsal in 15 m/s from the west: the report's summary has its wind, the
    station held, and the drift of the orbit downwind (the wind blows to 90 deg: the drift has
    an eastward part; the clockwise orbit law's lag turns it south of east).  The rehearsal is
    tests/test_wind.py's (flown once a test run: tests/test_forecast_at.py's orbit_rehearsal)."""
    from gcs_planner.tools.report import make_report

    s = orbit_rehearsal(tmp_path_factory, "--wind", "15@270")
    make_report([pathlib.Path(s["mcap"])], tmp_path / "report")
    text = (tmp_path / "report" / "summary.md").read_text()
    assert "## Wind and drift" in text
    row = next(line for line in text.splitlines() if line.startswith("| `") and "15@270" in line).split("|")
    held, drift, bearing = row[3].strip(), float(row[6]), float(row[7])
    assert held == "yes" and drift > 100.0 and 0.0 < bearing < 180.0, row

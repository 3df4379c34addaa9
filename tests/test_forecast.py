"""Energy forecasts: the steady-orbit model against the 1 s truth, the operator's answer, the
command line, and the forecast the ground station keeps in the loop."""

from __future__ import annotations

import json
import math
import pathlib
import subprocess
import sys

import numpy as np
import pytest
from helpers import children_of, free_udp_port

from gcs_planner.cli import main
from gcs_planner.forecast.model import Forecast, forecast, night_window
from gcs_planner.log.flight import load_flight
from gcs_planner.planners.stages import StageRule, infer_stage, next_stage
from sitl_aircraft.layout import STATE
from sitl_aircraft.mission import SEASONS, Station, dawn_utc
from sitl_aircraft.params import apply_overrides, load_params
from sitl_aircraft.sun import SunTable
from sitl_aircraft.trim import initial_state

P = load_params()
STATION = Station.of(P)


def _dawn(season: str) -> float:
    return dawn_utc(SEASONS[season], P.site)


def _at(f: Forecast, t: float) -> float:
    """The forecast's battery at UNIX ``t``, J."""
    return float(np.interp(t, f.t, f.E))


def _run(capsys: pytest.CaptureFixture[str], *args: str) -> tuple[int, dict | None, str]:
    code = main(list(args))
    out, err = capsys.readouterr()
    return code, (json.loads(out) if code == 0 and "--json" in args else None), err


# -- the steady-orbit model against the 1 s RK4 truth with the autopilot --------------------------


@pytest.mark.parametrize(
    "season",
    ["winter", "spring", "summer", "fall"],
)
@pytest.mark.slow  # about 2-3 s a season
def test_steady_orbit_day_matches_the_truth_model(flown, season: str) -> None:
    """The orbit baseline's whole day: end-of-day battery within 0.02 MJ of the 1 s truth."""
    truth = flown[(season, "orbit")]  # conftest.py's: fly_baseline(P, SEASONS[season], "orbit") bit for bit
    f = forecast(P, STATION, _dawn(season), initial_state(P), planner="orbit", hours=24.0)
    day = f.t <= f.t[0] + 86400.0
    assert _at(f, f.t[0] + 86400.0) / 1e6 == pytest.approx(truth.battery[-1] / 1e6, abs=0.02)
    assert f.E[day].min() / 1e6 == pytest.approx(truth.battery.min() / 1e6, abs=0.02)


@pytest.mark.parametrize(
    "season",
    ["winter", "spring", "summer", "fall"],
)
@pytest.mark.slow  # about 2.5 s a season
def test_steady_state_machine_day_matches_the_truth_model(flown, season: str) -> None:
    """The state machine's day: within 0.3 MJ (0.5 % in spring) of the 1 s truth, climbing to the
    same ceiling; the steady glide reaches h_min about 100 s early (docs/design.md, "Forecast")."""
    truth = flown[(season, "state-machine")]  # conftest.py's: fly_baseline(P, SEASONS[season], ...) bit for bit
    f = forecast(P, STATION, _dawn(season), initial_state(P), planner="state-machine", hours=24.0)
    assert _at(f, f.t[0] + 86400.0) / 1e6 == pytest.approx(truth.battery[-1] / 1e6, abs=0.3)
    assert f.h.max() == pytest.approx(truth.states[:, STATE.h].max(), abs=100.0)


def test_a_forecast_covers_the_whole_night_to_the_mornings_lowest_point() -> None:
    """From the winter dawn state every planner's forecast runs through the next night to the
    morning's lowest battery, 45-50 min after the next sunrise (the battery still drains
    then); a longer ``hours`` is flown in full; the lowest point is the night's end."""
    t0 = _dawn("winter")
    _, rise = night_window(P.site, P.solar, t0)
    for planner in ("nmpc", "state-machine", "orbit"):
        f = forecast(P, STATION, t0, initial_state(P), planner=planner)
        s = f.summary()
        assert 40 * 60 <= f.night_end - rise <= 55 * 60 and f.t[-1] == f.night_end, planner
        assert s["t_min_utc"] == s["t_night_end_utc"] and s["E_min_MJ"] == pytest.approx(f.E[-1] / 1e6)
        assert np.all(np.diff(f.E[f.t >= rise][:5]) < 0)  # still draining just after sunrise
    longer = forecast(P, STATION, t0, initial_state(P), hours=48.0)
    assert (
        longer.t[-1] - t0 == pytest.approx(48 * 3600.0)
        and longer.night_end == forecast(P, STATION, t0, initial_state(P)).night_end
    )
    # the state machine's lowest point of that night (the issue's --hours 48 figure: 15.63 MJ at 08:02 local)
    assert forecast(P, STATION, t0, initial_state(P), planner="state-machine").summary()["E_min_MJ"] == pytest.approx(
        15.63, abs=0.05
    )


# -- the answer ---------------------------------------------------------------------------------


def _synthetic(E_MJ: list[float], reserve_MJ: float = 0.0) -> Forecast:
    t = 1.7e9 + 3600.0 * np.arange(len(E_MJ))
    return Forecast(
        planner="state-machine",
        t=t,
        h=np.full(t.size, 18288.0),
        E=np.array(E_MJ) * 1e6,
        capacity=100e6,
        reserve=reserve_MJ * 1e6,
        sunsets=[float(t[2]) + 1800.0],
        sunrises=[],
        wall_s=0.1,
    )


def test_summary_margin_full_sunset_and_shortfall() -> None:
    s = _synthetic([30, 60, 100, 80, 40, 25], reserve_MJ=10).summary()
    assert s["E_min_MJ"] == 25 and s["margin_MJ"] == 15 and s["survives"]
    assert s["t_full_utc"] == "2023-11-15T00:13:20Z" and s["t_min_utc"] == "2023-11-15T03:13:20Z"
    assert s["E_sunset_MJ"] == pytest.approx(90.0)  # halfway between 100 and 80
    low = _synthetic([30, 20, 5, -12, -20, -8], reserve_MJ=10).summary()
    assert not low["survives"] and low["margin_MJ"] == -30 and low["E_min_MJ"] == 0 and low["E_end_MJ"] == 0
    assert low["t_empty_utc"] == "2023-11-15T01:13:20Z" and low["t_full_utc"] is None
    assert not _synthetic([30, 0.0, 5]).summary()["survives"]  # an empty battery does not survive


def test_the_stage_rule_starts_a_new_day_at_sunrise() -> None:
    rule = StageRule.of(P)
    assert next_stage(rule, 5, P.limits.h_min, P.limits.h_min, 50e6, sunrise=False)[0] == 5
    assert next_stage(rule, 5, P.limits.h_min, P.limits.h_min, 50e6, sunrise=True)[0] == 1
    stages, _ = next_stage(
        rule,
        np.array([1, 2, 3, 4]),
        np.full(4, 20e3),
        np.array([18288.0, 24289.0, 20e3, 18300.0]),
        np.array([rule.full, rule.full, rule.draining - 1, 1e6]),
    )
    assert list(stages) == [2, 3, 4, 5]
    st, hl = infer_stage(
        rule,
        np.array([18288.0, 21000.0, 21000.0, 21000.0]),
        np.array([0.0, 500.0, -100.0, -100.0]),
        np.array([30e6, rule.full, rule.full, rule.draining - 1]),
    )
    assert list(st) == [1, 2, 3, 4] and hl[2] == 21000.0


def test_the_state_machines_stage_comes_from_the_energy_balance_not_the_path_angle() -> None:
    """A state above h_min with a full battery: climbing in the morning sun and holding in the
    evening whatever its flight-path angle (an NMPC climbs and dives on every orbit)."""
    t0 = _dawn("winter")
    for dt_h, gamma, climbs in ((4.0, -0.05, True), (4.0, 0.05, True), (9.0, 0.05, False), (9.0, -0.05, False)):
        x = initial_state(P)
        x[STATE.h], x[STATE.gamma], x[STATE.E] = 21000.0, gamma, P.battery.capacity
        f = forecast(P, STATION, t0 + dt_h * 3600.0, x, planner="state-machine")
        assert (f.h[10] > 21000.0 + 50.0) == climbs, (dt_h, gamma)


def test_a_two_day_forecast_climbs_again_on_the_second_day() -> None:
    f = forecast(P, STATION, _dawn("summer"), initial_state(P), hours=48.0)
    day2 = f.t >= f.t[0] + 86400.0
    assert f.h[day2].max() > P.limits.h_max - 10.0


def test_the_night_a_state_faces() -> None:
    """In daylight (from the apparent sunrise on: the dawn state, 30 s before the geometric
    one, included) the next sunset and the sunrise after it; at night the coming sunrise."""
    t = _dawn("winter")
    rises, sets = SunTable.compute(P.site, P.solar, t - 600, t + 2 * 86400).crossings()
    next_rise = next(r for r in rises if r > sets[0])
    for t_day in (t, t + 60.0, sets[0] - 60.0):
        ss, rr = night_window(P.site, P.solar, t_day)
        assert ss == pytest.approx(sets[0], abs=1.0) and rr == pytest.approx(next_rise, abs=1.0)
    assert night_window(P.site, P.solar, sets[0] + 3600.0) == (None, pytest.approx(next_rise, abs=1.0))
    assert night_window(P.site, P.solar, t - 3600.0)[1] == pytest.approx(
        rises[0] if rises[0] < sets[0] else t, abs=120.0
    )
    arctic = apply_overrides(P, {"site.latitude_deg": 78.0, "site.longitude_deg": 15.0})  # December: polar night
    assert night_window(arctic.site, arctic.solar, t) == (None, None)


def test_the_states_of_a_day_find_their_night_on_one_table(tmp_path: pathlib.Path, monkeypatch) -> None:
    """night_window tabulates the sun on 5 min of UTC: the states of a whole day, re-plans
    (80 s) apart, read the one table the first computed, and find the same night."""
    from helpers import count_sun_computes

    computed = count_sun_computes(monkeypatch, tmp_path)
    t = _dawn("winter")
    sets = SunTable.compute(P.site, P.solar, t - 600, t + 2 * 86400).crossings()[1]
    computed.clear()
    nights = {night_window(P.site, P.solar, t + 80.0 * k) for k in range(0, int((sets[0] - t) / 80.0), 7)}
    assert [step for _, step in computed] == [300.0] and len(nights) == 1


# -- the command line ---------------------------------------------------------------------------


@pytest.mark.slow  # about 3.5 s
def test_winter_from_dawn_survives_and_a_200_Wh_per_kg_battery_does_not(
    capsys: pytest.CaptureFixture[str], tmp_path: pathlib.Path
) -> None:
    code, s, _ = _run(capsys, "forecast", "--season", "winter", "--json")
    assert code == 0 and s["survives"] and s["planner"] == "nmpc" and s["margin_MJ"] > 25.0
    assert s["t_min_utc"] == s["t_night_end_utc"] > "2016-12-22T14:15"  # the next morning's lowest point, after sunrise
    code, s, _ = _run(
        capsys,
        "forecast",
        "--season",
        "winter",
        "--set",
        "battery.specific_energy_Wh_per_kg=200",
        "--set",
        "battery.specific_energy_Wh_per_kg=250,propulsion.payload_power=400",
        "--out",
        str(tmp_path),
        "--json",
    )
    assert code == 0 and s["survives"] and s["set"] == {}  # the top level: the nominal case, always flown first
    weak = s["variants"][1]
    assert not weak["survives"] and weak["margin_MJ"] < 0 and weak["t_empty_utc"] is not None
    assert weak["capacity_MJ"] == pytest.approx(200 * 136.7 * 3600 / 1e6)
    assert [v["set"] for v in s["variants"]] == [
        {},
        {"battery.specific_energy_Wh_per_kg": 200},
        {"battery.specific_energy_Wh_per_kg": 250, "propulsion.payload_power": 400},
    ]
    assert pathlib.Path(s["figure"]).stat().st_size > 20_000


def test_forecast_from_a_state_file(capsys: pytest.CaptureFixture[str], tmp_path: pathlib.Path) -> None:
    x = initial_state(P)
    state = {"t_utc": "2016-12-21T22:00:00Z", **{k: float(v) for k, v in zip(STATE, x)}}
    state["E"] = 170e6
    path = tmp_path / "state.json"
    path.write_text(json.dumps(state))
    code, s, _ = _run(capsys, "forecast", "--state", str(path), "--hours", "12", "--reserve-soc", "0.2", "--json")
    assert code == 0 and s["t_start_utc"] == "2016-12-21T22:00:00Z" and s["E_start_MJ"] == pytest.approx(170.0)
    # 15:00 local with 170 MJ: 12 h would look fine, the whole night (to the morning's lowest point) does not clear a
    # 20 % reserve
    assert s["t_min_utc"] == s["t_night_end_utc"] > "2016-12-22T14:15" and not s["survives"]
    assert s["reserve_MJ"] == pytest.approx(0.2 * P.battery.capacity / 1e6)
    assert s["margin_MJ"] == pytest.approx(s["E_min_MJ"] - s["reserve_MJ"])


@pytest.mark.parametrize(
    "args, words",
    [
        (["--set", "battery.nope=3"], "unknown aircraft value 'battery.nope'"),
        (["--set", "battery.mass=-3"], "out of range"),
        (["--set", "junk"], "expected KEY=VALUE"),
        (["--hours", "nan"], "--hours"),
        (["--hours", "1e9"], "out of range"),
        (["--reserve-soc", "1.5"], "out of range"),
        (["--at", "1"], "--at needs --from"),
        (["--from", "/nonexistent.mcap"], "nonexistent"),
        (["--state", "/nonexistent.json"], "cannot read the state file"),
        (["--date", "2026-02-30"], "not YYYY-MM-DD"),
        (["--site", "78,15", "--date", "2026-12-21"], "does not rise"),
    ],
)
def test_bad_input_is_one_line(capsys: pytest.CaptureFixture[str], args: list[str], words: str) -> None:
    with pytest.raises(SystemExit) if args[0] in ("--hours", "--reserve-soc") else _nothing():
        code, _, err = _run(capsys, "forecast", *args)
        assert code == 2
        lines = [ln for ln in err.splitlines() if ln.strip()]
        assert len(lines) == 1 and words in lines[0] and "Traceback" not in err, err
    if args[0] in ("--hours", "--reserve-soc"):  # argparse's one-line usage error
        err = capsys.readouterr().err
        assert words in err and "Traceback" not in err


class _nothing:
    def __enter__(self) -> None:
        return None

    def __exit__(self, *exc: object) -> bool:
        return False


@pytest.mark.parametrize(
    "content, words",
    [
        ("{", "cannot read the state file"),
        ('{"t": 1.7e9, "h": 18288, "V": 32, "gamma": 0, "E": "x"}', "E must be a finite number"),
        ('{"t": 1.7e9, "h": 18288, "V": 32, "gamma": 0}', "missing 'E'"),
        ('{"t": 1.7e9, "h": 18288, "V": 32, "gamma": 0, "E": 1e6, "foo": 1}', "unknown key 'foo'"),
        ('{"t": 1.7e9, "h": 18288, "V": 32, "gamma": 0, "E": 1e12}', "outside [0,"),
        ("[1, 2]", "one JSON object"),
    ],
)
def test_bad_state_file_is_one_line(
    capsys: pytest.CaptureFixture[str], tmp_path: pathlib.Path, content: str, words: str
) -> None:
    path = tmp_path / "s.json"
    path.write_text(content)
    code, _, err = _run(capsys, "forecast", "--state", str(path))
    assert code == 2 and words in err and len(err.strip().splitlines()) == 1, err


# -- against a rehearsal, and in the loop ---------------------------------------------------------


def _cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "gcs_planner.cli", *args], capture_output=True, text=True, timeout=600)


@pytest.mark.slow
def test_forecast_from_a_recorded_state_matches_the_rehearsal(tmp_path: pathlib.Path) -> None:
    """A state-machine rehearsal's state 1 h after dawn, flown 2 h ahead with the state machine,
    ends within 0.5 % of the battery the rehearsal had then; the loop's own forecasts are on
    /planner/forecast every 10 min of vehicle time and repeat a forecast made afterwards."""
    res = _cli("rehearse", "--planner", "state-machine", "--hours", "3", "--out", str(tmp_path), "--quiet", "--json")
    assert res.returncode == 0, res.stderr
    mcap = json.loads(res.stdout)["mcap"]
    fc = _cli("forecast", "--from", mcap, "--at", "1", "--json")
    assert fc.returncode == 0, fc.stderr
    s = json.loads(fc.stdout)
    assert s["planner"] == "state-machine"  # the recording's own planner
    fl = load_flight(mcap)
    t = fl.t
    k1 = int(np.argmin(np.abs(t - (t[0] + 3600.0))))
    k = int(np.argmin(np.abs(t - (t[0] + 3 * 3600.0))))
    assert abs(t[k] - (t[0] + 3 * 3600.0)) <= 1.0
    f = forecast(
        fl.recorded.vehicle_params,
        Station(fl.vehicle.station_radius, fl.vehicle.station_radius_hard),
        t[k1],
        np.array([fl.states[name][k1] for name in STATE]),
        planner="state-machine",
    )
    assert f.summary()["E_min_MJ"] == pytest.approx(s["E_min_MJ"], abs=1e-9)
    assert _at(f, t[k]) / 1e6 == pytest.approx(fl.states["E"][k] / 1e6, rel=0.005)

    from gcs_planner.log.reader import open_recording

    recs = [m.json() for m in open_recording(mcap).iter_messages(["/planner/forecast"])]
    assert len(recs) == 18
    starts = np.array([r["t_state"] for r in recs])
    due = starts[0] + 600.0 * np.arange(starts.size)  # every 10 min, from the first state at or after each
    assert starts[0] == pytest.approx(t[0]) and np.all((starts >= due - 1e-6) & (starts < due + 80.0))
    first = recs[0]
    x0 = np.array([fl.states[name][0] for name in STATE])
    again = forecast(
        fl.recorded.vehicle_params,
        Station(fl.vehicle.station_radius, fl.vehicle.station_radius_hard),
        t[0],
        x0,
        planner="state-machine",
    ).summary()
    assert first["margin_MJ"] == pytest.approx(again["margin_MJ"], abs=1e-9) and first["survives"]


@pytest.mark.slow
def test_the_loop_warns_when_the_night_is_not_survivable(tmp_path: pathlib.Path) -> None:
    aircraft = tmp_path / "small.toml"
    aircraft.write_text('base = "martin2018"\n[battery]\nspecific_energy_Wh_per_kg = 200.0\n')
    res = _cli(
        "rehearse",
        "--planner",
        "orbit",
        "--hours",
        "0.25",
        "--aircraft",
        str(aircraft),
        "--out",
        str(tmp_path),
        "--quiet",
        "--json",
    )
    assert res.returncode == 0, res.stderr
    s = json.loads(res.stdout)
    assert s["n_forecasts"] >= 1 and s["forecast_margin_min_MJ"] < 0
    assert "FORECAST: the battery does not last through the night" in res.stderr
    events = [e for _, e in load_flight(s["mcap"]).events if e.kind == "forecast"]
    assert len(events) == 1 and events[0].severity == "warning" and math.isfinite(events[0].data["margin_MJ"])


@pytest.mark.slow
def test_forecast_from_a_live_vehicle() -> None:
    """``--connect``: the latest HALE_STATE of a running vehicle (paced, so its clock moves)."""

    port = free_udp_port()
    veh = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "sitl_aircraft.cli",
            "--gcs",
            f"udpout:127.0.0.1:{port}",
            "--season",
            "summer",
            "--speedup",
            "5",
            "--hours",
            "1",
        ],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        res = _cli("forecast", "--connect", f"udpin:127.0.0.1:{port}", "--timeout", "60", "--hours", "6", "--json")
    finally:
        veh.terminate()
        veh.wait(timeout=10)
    assert res.returncode == 0, res.stderr
    s = json.loads(res.stdout)
    t0 = dawn_utc(SEASONS["summer"], P.site)
    start = np.datetime64(s["t_start_utc"].rstrip("Z")).astype("datetime64[s]").astype(float)
    assert 0.0 <= start - t0 < 3600.0 and s["E_start_MJ"] == pytest.approx(P.battery.initial_energy / 1e6, abs=0.5)
    assert s["source"] == f"udpin:127.0.0.1:{port}" and s["hours"] > 24.0  # at least 6 h: through the night


def test_no_live_vehicle_is_one_line() -> None:

    res = _cli("forecast", "--connect", f"udpin:127.0.0.1:{free_udp_port()}", "--timeout", "0.5")
    assert res.returncode == 2 and "no vehicle state at" in res.stderr and len(res.stderr.strip().splitlines()) == 1, (
        res.stderr
    )


@pytest.mark.slow
def test_the_nmpc_day_model_agrees_with_the_nmpc_loop_over_a_night_and_a_morning(
    capsys: pytest.CaptureFixture[str], tmp_path: pathlib.Path
) -> None:
    """``--planner nmpc-loop`` flies the NMPC itself (in its loop, on the 1 s truth) from a state
    at night; the default ``nmpc`` day model gives the same lowest battery within 2 % and the
    same time within 20 min (the whole-day comparison: benchmarks/bench_forecast.py)."""
    x = initial_state(P)
    state = {
        "t_utc": "2016-12-21T12:30:00Z",
        **{k: float(v) for k, v in zip(STATE, x)},
    }  # 05:30 local, 1.75 h before sunrise
    state["E"] = 60e6
    path = tmp_path / "night.json"
    path.write_text(json.dumps(state))
    code, loop, _ = _run(capsys, "forecast", "--state", str(path), "--planner", "nmpc-loop", "--json")
    assert code == 0 and loop["planner"] == "nmpc-loop"
    code, model, _ = _run(capsys, "forecast", "--state", str(path), "--json")
    assert code == 0 and model["planner"] == "nmpc"
    assert model["E_min_MJ"] == pytest.approx(loop["E_min_MJ"], rel=0.02)
    t_loop, t_model = (
        np.datetime64(s["t_min_utc"].rstrip("Z")).astype("datetime64[s]").astype(float) for s in (loop, model)
    )
    assert abs(t_loop - t_model) <= 20 * 60.0


@pytest.mark.slow
@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="PR_SET_PDEATHSIG is Linux's")
def test_a_killed_ground_station_leaves_no_vehicle(tmp_path: pathlib.Path) -> None:
    import os
    import signal
    import time

    gcs = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "gcs_planner.cli",
            "rehearse",
            "--planner",
            "orbit",
            "--hours",
            "6",
            "--out",
            str(tmp_path),
            "--quiet",
        ],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        deadline = time.monotonic() + 60.0
        while (
            not (kids := children_of(gcs.pid)) or not any(f.stat().st_size > 100_000 for f in tmp_path.glob("*.mcap"))
        ) and time.monotonic() < deadline:  # the vehicle flying, forecasts made
            time.sleep(0.05)
        assert kids, kids
    finally:
        os.kill(gcs.pid, signal.SIGKILL)
        gcs.wait(timeout=10)
    deadline = time.monotonic() + 10.0
    while (
        any(
            pathlib.Path(f"/proc/{k}").exists()
            and "Z" not in pathlib.Path(f"/proc/{k}/stat").read_text().rsplit(")", 1)[1].split()[0]
            for k in kids
        )
        and time.monotonic() < deadline
    ):
        time.sleep(0.2)
    alive = [
        k
        for k in kids
        if pathlib.Path(f"/proc/{k}").exists()
        and "Z" not in pathlib.Path(f"/proc/{k}/stat").read_text().rsplit(")", 1)[1].split()[0]
    ]
    assert not alive


@pytest.mark.slow
def test_the_night_ends_at_the_mornings_lowest_point_at_every_latitude_and_season() -> None:
    """A sweep's batch (forecast_many, the dates and latitudes of a year sweep): each forecast's
    night ends where the battery has turned (the hour after it never lower), so no answer stops
    while the battery still falls; a 48 h forecast from the same start keeps the same night."""
    import datetime as dt

    from gcs_planner.forecast.model import forecast_many
    from sitl_aircraft.mission import sunrise_utc
    from sitl_aircraft.params import Site

    lats = [-40.0, -20.0, 0.0, 20.0, 40.0]
    dates = ["2026-01-15", "2026-04-15", "2026-07-15", "2026-10-15"]
    sites = [Site(lat, -106.6056, -7.0) for lat in lats for _ in dates]
    t0s = [sunrise_utc(dt.date.fromisoformat(d), site) for site, d in zip(sites, dates * len(lats))]
    for planner in ("nmpc", "state-machine"):
        fcs = forecast_many(P, STATION, t0s, [initial_state(P)] * len(t0s), planner=planner, sites=sites)
        longer = forecast_many(P, STATION, t0s, [initial_state(P)] * len(t0s), planner=planner, hours=48.0, sites=sites)
        for f, g in zip(fcs, longer):
            assert f.night_end is not None and f.t[-1] == f.night_end and g.night_end == f.night_end
            after = (g.t > f.night_end) & (g.t <= f.night_end + 3600.0)
            assert g.E[after].min() >= f.E[-1] - 1.0, (planner, f.summary()["t_start_utc"])


def test_the_morning_watch_ends_a_flight_only_once_the_lowest_battery_is_behind_it() -> None:
    """nmpc-loop's flight ends 1 h after the lowest battery since sunrise with the battery 1 % of
    the capacity above it (and not before the hours asked for); a battery that never turns is
    flown on."""
    from gcs_planner.forecast.model import MORNING_CONFIRM_RISE, MORNING_CONFIRM_S, MorningWatch

    cap, rise = 100e6, 10_000.0
    w = MorningWatch(rise, 0.0, cap)
    assert not w(rise - 80.0, 10e6)  # night: before the sunrise nothing counts
    t = rise
    lowest = 20e6
    for k in range(100):  # still falling for 30 min after sunrise
        assert not w(t, lowest - 1e4 * k)
        t += 18.0
    e_min, t_min = w.e_min, w.t_min
    assert e_min == lowest - 1e4 * 99
    # rising again: ends at the first look at least an hour after the lowest with 1 % more
    stop_at = None
    for k in range(1, 200):
        if w(t_min + 80.0 * k, e_min + 2e4 * k):
            stop_at = 80.0 * k
            break
    assert stop_at is not None and stop_at >= MORNING_CONFIRM_S
    assert 2e4 * stop_at / 80.0 >= MORNING_CONFIRM_RISE * cap
    # the hours asked for come first
    late = MorningWatch(rise, rise + 10 * 3600.0, cap)
    late(rise, 1e6)
    assert not late(rise + 2 * 3600.0, 50e6) and late(rise + 10 * 3600.0, 50e6)
    # a battery that never turns: never stopped
    drain = MorningWatch(rise, 0.0, cap)
    assert not any(drain(rise + 80.0 * k, 30e6 - 1e4 * k) for k in range(400))


def test_one_calm_case_is_flown_on_floats_as_the_batch_flies_it() -> None:
    """The NMPC day of one case in calm air (the loop's forecast) steps on Python floats; a batch
    steps on numpy arrays: the same numbers, bit for bit, over a winter day and night from four
    starts (full battery at h_max, low battery at h_min, half way, near empty), which between
    them charge, climb, curtail, descend and fly on the battery."""
    from gcs_planner.forecast.model import DEFAULT_CLIMB_DEG
    from gcs_planner.forecast.steady import SteadyFlyer

    flyer = SteadyFlyer(P, "nmpc", STATION, climb_gamma=math.radians(DEFAULT_CLIMB_DEG), dt=60.0)
    t0 = dawn_utc(SEASONS["winter"], P.site)
    sun = SunTable.of_days(P.site, P.solar, t0 - 3600.0, t0 + 30 * 3600.0, 60.0)
    lim, cap = P.limits, P.battery.capacity
    starts = [
        (lim.h_max, cap),
        (lim.h_min, 0.2 * cap),
        (0.5 * (lim.h_min + lim.h_max), 0.5 * cap),
        (lim.h_min, 0.02 * cap),
    ]
    n = int(28 * 3600 / flyer.dt)
    batch = flyer._fly_nmpc(
        np.full(4, t0), np.array([h for h, _ in starts]), np.array([e for _, e in starts]), np.zeros(4), [sun] * 4, n
    )
    stages = set()
    for i, (h, e) in enumerate(starts):
        one = flyer._fly_nmpc(np.array([t0]), np.array([h]), np.array([e]), np.zeros(1), [sun], n)
        for name in ("h", "E", "stage", "p_solar", "p_required", "p_battery", "p_curtailed"):
            assert np.array_equal(getattr(one, name)[0], getattr(batch, name)[i]), (i, name)
        stages |= set(one.stage[0].tolist())
    assert stages == {1, 2, 3, 4, 5}


@pytest.mark.parametrize("kind,wind", [("state-machine", None), ("state-machine", "west"), ("orbit", "west")])
def test_one_case_is_flown_a_stage_at_a_time_as_step_by_step(
    kind: str, wind: str | None, tmp_path: pathlib.Path
) -> None:
    """One case (the loop's forecast) flies a stage at a time, the power model evaluated once a
    block of steps; step by step it is evaluated once a step: the same numbers, bit for bit, over
    a day and a night from starts in every stage (full battery at h_max, charging at h_min,
    climbing (in summer up to h_max), gliding down, on the battery at night), in calm air and in a
    west wind falling with altitude (faster than the aircraft low down: its drift too)."""
    from gcs_planner.forecast.model import DEFAULT_CLIMB_DEG
    from gcs_planner.forecast.steady import SteadyFlyer, WindSteps
    from sitl_aircraft.wind import parse_wind

    flyer = SteadyFlyer(P, kind, STATION, climb_gamma=math.radians(DEFAULT_CLIMB_DEG), dt=60.0)
    lim, cap = P.limits, P.battery.capacity
    profile = tmp_path / "profile.csv"  # faster than the aircraft flies low down (41 m/s): it drifts there
    profile.write_text("altitude_m,speed_mps,from_deg\n18000,45,270\n20000,40,270\n22000,30,270\n24500,25,270\n")
    field = parse_wind(str(profile)) if wind else None
    starts = [  # (season, hours after its dawn, h, E / capacity, stage, held altitude)
        ("winter", 0.0, lim.h_min, 0.2, 1, lim.h_min),
        ("winter", 3.0, lim.h_max, 1.0, 3, lim.h_max),
        ("winter", 2.0, 0.5 * (lim.h_min + lim.h_max), 0.97, 2, lim.h_min),
        ("winter", 9.0, 0.6 * lim.h_max + 0.4 * lim.h_min, 0.5, 4, lim.h_max),
        ("winter", 12.0, lim.h_min, 0.4, 5, lim.h_min),
        ("summer", 1.0, lim.h_min, 0.9, 1, lim.h_min),  # climbs to h_max
    ]
    if wind:  # in a wind the step-by-step reference costs 0.7 s a start: the morning, the night, the summer climb
        starts = [starts[0], starts[4], starts[5]]
    n = int(18 * 3600 / flyer.dt)
    stages: set[int] = set()
    reached, drifted = 0.0, 0.0
    for season, hours, h, soc, stage, held in starts:
        t0 = dawn_utc(SEASONS[season], P.site) + hours * 3600.0
        args = (np.array([t0]), np.array([h]), np.array([soc * cap]), np.array([0.3]), np.array([stage]))
        sun = [SunTable.of_days(P.site, P.solar, t0 - 600.0, t0 + n * flyer.dt + 600.0)]
        one = flyer.fly(*args, np.array([held]), sun, n, winds=[field] if field else None)
        drift = flyer.wind_steps.series()["drift"] if field else None
        ws = WindSteps.of(P, args[0], n, flyer.dt, [field], STATION.radius_hard, STATION.radius) if field else None
        stepped = flyer._fly_steps(*args, np.array([held]), sun, n, ws)
        for name in ("t", "h", "E", "stage", "p_solar", "p_required", "p_battery", "p_curtailed"):
            assert np.array_equal(getattr(one, name), getattr(stepped, name)), (hours, name)
        if field:
            assert np.array_equal(drift, stepped.drift) and np.array_equal(one.wind_excess, stepped.wind_excess)
            drifted = max(drifted, float(drift.max()))
        stages |= set(one.stage[0].tolist())
        reached = max(reached, float(one.h.max()))
    if kind == "state-machine":  # every stage flown, the climb up to h_max
        assert stages == {1, 2, 3, 4, 5} and reached >= lim.h_max - 1.0
    assert wind is None or drifted > 0.0


def test_the_calm_orbit_is_flown_all_at_once_as_step_by_step() -> None:
    """The orbit in calm air evaluates the power model once for all its steps; step by step (as
    in a wind) it evaluates it once a step: the same numbers, bit for bit, for a batch and for
    one case, from starts over the seasons' days and nights, batteries from empty to full, every
    stage the state at the start may be taken to be in, headings beyond a turn."""
    from gcs_planner.forecast.model import DEFAULT_CLIMB_DEG
    from gcs_planner.forecast.steady import SteadyFlyer

    flyer = SteadyFlyer(P, "orbit", STATION, climb_gamma=math.radians(DEFAULT_CLIMB_DEG), dt=60.0)
    lim, cap = P.limits, P.battery.capacity
    seasons = ["winter", "summer", "spring", "fall", "winter", "winter", "summer"]
    t0 = np.array([dawn_utc(SEASONS[s], P.site) + h * 3600.0 for s, h in zip(seasons, [0, 5, 11, 14, 20, 8.3, 17])])
    h0 = np.linspace(lim.h_min, lim.h_max, 7)
    e0 = np.array([0.0, 0.02, 0.2, 0.5, 0.8, 0.99, 1.0]) * cap
    psi0 = np.array([-7.0, -1.0, 0.0, 0.5, 3.1, 6.3, 9.0])
    stage0 = np.array([1, 2, 3, 4, 5, 1, 2])
    n = int(28 * 3600 / flyer.dt)
    suns = [SunTable.of_days(P.site, P.solar, t - 600.0, t + n * flyer.dt + 600.0) for t in t0]
    for rows in (list(range(7)), [0], [3], [6]):
        args = (t0[rows], h0[rows], e0[rows], psi0[rows], stage0[rows])
        at_once = flyer.fly(*args, h0[rows], [suns[i] for i in rows], n)
        stepped = flyer._fly_steps(*args, h0[rows], [suns[i] for i in rows], n, None)
        for name in ("t", "h", "E", "stage", "p_solar", "p_required", "p_battery", "p_curtailed"):
            assert np.array_equal(getattr(at_once, name), getattr(stepped, name)), (rows, name)
    assert at_once.E[0, -1] != e0[6] and (stepped.p_curtailed > 0).any()

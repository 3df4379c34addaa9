"""Any site, any date: --site, --date, --start and --radius through mission, the vehicle, the
baselines and rehearsals (parse_site, start_utc, the recorded /config, --like, bad input)."""

from __future__ import annotations

import datetime as dt
import json
import pathlib
import subprocess
import sys

import pytest
from helpers import flight_content, free_udp_port

from gcs_planner.log import topics as tp
from gcs_planner.log.reader import open_recording
from gcs_planner.log.run_config import RecordedConfig
from gcs_planner.log.writer import LOCATION_TOPIC
from gcs_planner.run_settings import RehearsalConfig
from sitl_aircraft.mission import SEASONS, dawn_utc, parse_site, start_utc, sunrise_utc, utc_offset_of
from sitl_aircraft.params import ConfigError, Site, apply_overrides, load_params

SEATTLE = "47.6,-122.3"
SOLSTICE = "2026-06-21"
#: The geometric sunrise at 47.6 N 122.3 W on 2026-06-21 (local standard time UTC-8): 04:17:40
SEATTLE_DAWN = dt.datetime(2026, 6, 21, 12, 17, 40, tzinfo=dt.timezone.utc).timestamp()


def _cli(module: str, *args: str, timeout: float = 300.0) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", module, *args], capture_output=True, text=True, timeout=timeout)


def _here(capsys: pytest.CaptureFixture[str], *args: str) -> subprocess.CompletedProcess:
    """``gcs-planner ARGS`` through its command line in this process (no interpreter to start)."""
    from gcs_planner.cli import main

    status = main(list(args))
    out, err = capsys.readouterr()
    return subprocess.CompletedProcess(args, status, out, err)


def _iso(t: float) -> str:
    return dt.datetime.fromtimestamp(t, dt.timezone.utc).isoformat().replace("+00:00", "Z")


# ------------------------------------------------------------------------------ parse_site, start_utc
def test_parse_site() -> None:
    assert parse_site("47.6,-122.3") == {
        "site.latitude_deg": 47.6,
        "site.longitude_deg": -122.3,
        "site.utc_offset_h": -8.0,
    }
    assert parse_site(" 35.0853, -106.6056 ")["site.utc_offset_h"] == -7.0  # the published runs' UTC-7
    assert parse_site("51.5,-0.1,1")["site.utc_offset_h"] == 1.0  # given: kept (summer time, if one wants)
    assert utc_offset_of(172.5) == 12.0 and utc_offset_of(-172.5) == -12.0
    for bad, what in (
        ("95,0", "latitude 95 is out of range"),
        ("0,181", "longitude 181 is out of range"),
        ("0,0,15", "UTC offset 15 is out of range"),
        ("nan,0", "latitude nan"),
        ("47.6", "is not LAT,LON"),
        ("a,b", "is not LAT,LON"),
        ("1,2,3,4", "is not LAT,LON"),
    ):
        with pytest.raises(ConfigError, match=what) as exc:
            parse_site(bad)
        assert "\n" not in str(exc.value)


def test_start_utc_exact_start_wins_then_the_date_then_the_season() -> None:
    p = load_params("martin2018")
    seattle = apply_overrides(p, parse_site(SEATTLE))
    assert start_utc(p) == dawn_utc(SEASONS["winter"], p.site)  # default: the winter's published dawn
    assert start_utc(p, season="summer") == dawn_utc(SEASONS["summer"], p.site)
    assert start_utc(seattle, season="summer", date=SOLSTICE) == SEATTLE_DAWN
    # a season at another site: the published local clock time (04:57:10) in the site's zone
    assert (
        start_utc(seattle, season="summer") == dt.datetime(2016, 6, 20, 12, 57, 10, tzinfo=dt.timezone.utc).timestamp()
    )
    assert start_utc(seattle, date=dt.date(2026, 6, 21), offset_h=1.5) == SEATTLE_DAWN + 5400.0
    exact = "2026-06-21T13:00:00.5+01:00"
    assert (
        start_utc(seattle, season="summer", date=SOLSTICE, start=exact)
        == dt.datetime(2026, 6, 21, 12, 0, 0, 500000, tzinfo=dt.timezone.utc).timestamp()
    )
    assert (
        start_utc(p, start="2026-06-21T12:00:00") == dt.datetime(2026, 6, 21, 12, tzinfo=dt.timezone.utc).timestamp()
    )  # naive: UTC
    with pytest.raises(ConfigError, match="sun does not rise"):
        start_utc(apply_overrides(p, parse_site("78,15")), date="2026-12-21")
    with pytest.raises(ConfigError, match="not YYYY-MM-DD"):
        start_utc(p, date="2026-13-01")
    with pytest.raises(ConfigError, match="unknown season"):
        start_utc(p, season="monsoon")


def test_dawn_is_on_the_local_standard_date() -> None:
    """The dawn of a date lies on that local (standard-time) date, far east and far west."""
    for lat, lon in ((-36.85, 174.76), (21.3, -157.85), (64.1, -21.9)):
        site = Site(lat, lon, utc_offset_of(lon))
        d = dt.date(2026, 3, 20)
        rise = sunrise_utc(d, site)
        local = dt.datetime.fromtimestamp(rise, dt.timezone.utc) + dt.timedelta(hours=site.utc_offset_h)
        assert local.date() == d and 3 <= local.hour <= 9, (lat, lon, local)


def test_rehearsal_config_refuses_bad_dates_and_sites_at_once() -> None:
    site = tuple(parse_site("78,15").items())
    for kw, what in (
        (dict(date="2026-13-01"), "not YYYY-MM-DD"),
        (dict(start="noon"), "not an ISO 8601"),
        (dict(date=SOLSTICE, start="2026-06-21T12:00:00Z"), "not both"),
        (dict(date="2026-12-21", aircraft_overrides=site), "sun does not rise"),
        (dict(aircraft_overrides=(("site.latitude_deg", 95.0),)), "out of range"),
        (dict(aircraft_overrides=(("site.altitude", 1.0),)), "unknown aircraft value"),
        (dict(season="monsoon"), "unknown season"),
    ):
        with pytest.raises(ConfigError, match=what):
            RehearsalConfig(**kw)
    cfg = RehearsalConfig(date=SOLSTICE, aircraft_overrides=tuple(parse_site(SEATTLE).items()), start_offset_h=0.01)
    assert cfg.t_start(cfg.vehicle_params()) == SEATTLE_DAWN + 32.0  # 36 s after dawn, on the 8 s node grid
    assert cfg.case == SOLSTICE
    exact = RehearsalConfig(start="2026-06-21T12:00:00Z", start_offset_h=1.0)
    assert exact.t_start(exact.vehicle_params()) == dt.datetime(2026, 6, 21, 13, tzinfo=dt.timezone.utc).timestamp()


# ------------------------------------------------------------------------------ the vehicle
@pytest.mark.slow
def test_sitl_aircraft_date_site_radius() -> None:
    """``sitl-aircraft --date --site --radius``: its first state is at the date's dawn at the
    site, its GPS is at the site, its fence (STN_RADIUS) the radius plus the aircraft's margin."""
    from gcs_planner.link import VehicleLink

    port = free_udp_port()
    link = VehicleLink(f"udpin:127.0.0.1:{port}")
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "sitl_aircraft.cli",
            "--gcs",
            f"udpout:127.0.0.1:{port}",
            "--lockstep",
            "--date",
            SOLSTICE,
            "--site",
            SEATTLE,
            "--radius",
            "5000",
            "--hours",
            "1",
        ],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        link.wait_heartbeat(timeout_s=60.0)
        st = link.wait_state(timeout_s=30.0)
        params = link.fetch_params()
    finally:
        proc.terminate()
        _, err = proc.communicate(timeout=30)
        link.close()
    assert st.t == SEATTLE_DAWN
    assert params["STN_RADIUS"] == 5300.0
    assert "(2026-06-21T12:17:40Z) at 47.6000, -122.3000 (UTC-8 h), LOITER radius 5000 m, fence 5300 m" in err


# ------------------------------------------------------------------------------ the baselines
@pytest.mark.slow
def test_baseline_at_another_site_and_date(capsys: pytest.CaptureFixture[str]) -> None:
    res = _here(
        capsys,
        "baseline",
        "--site",
        SEATTLE,
        "--date",
        SOLSTICE,
        "--radius",
        "5000",
        "--hours",
        "0.5",
        "--json",
    )
    assert res.returncode == 0, res.stderr
    s = json.loads(res.stdout)
    assert (s["t_start_utc"], s["latitude_deg"], s["longitude_deg"], s["utc_offset_h"], s["station_radius_m"]) == (
        _iso(SEATTLE_DAWN),
        47.6,
        -122.3,
        -8.0,
        5000.0,
    )
    assert s["max_radius_m"] == pytest.approx(5000.0, abs=1.0)
    default = json.loads(_here(capsys, "baseline", "--hours", "0.5", "--json").stdout)
    assert (
        default["t_start_utc"] == _iso(dawn_utc(SEASONS["winter"], load_params().site))
        and default["season"] == "winter"
    )


def test_fly_baseline_keeps_its_season_callers() -> None:
    from gcs_planner.planners.baselines import fly_baseline
    from sitl_aircraft.mission import Station

    p = load_params()
    a = fly_baseline(p, SEASONS["winter"], "orbit", hours=0.2)
    b = fly_baseline(p, None, "orbit", hours=0.2, t_start=dawn_utc(SEASONS["winter"], p.site), station=Station.of(p))
    assert a.season == "winter" and (a.t == b.t).all() and (a.states == b.states).all()


# ------------------------------------------------------------------------------ rehearse
@pytest.mark.slow
def test_rehearse_at_another_site_and_date_and_like(tmp_path: pathlib.Path, capsys: pytest.CaptureFixture[str]) -> None:
    """A short CLI rehearsal at 47.6 N 122.3 W on 2026-06-21 with a 5000 m station: its /config,
    its states and the vehicle's fence say so, and ``--like`` flies the same again (the first
    through the command line in this process, the ``--like`` as a process of its own)."""
    res = _here(
        capsys,
        "rehearse",
        "--hours",
        "0.05",
        "--planner",
        "orbit",
        "--site",
        SEATTLE,
        "--date",
        SOLSTICE,
        "--radius",
        "5000",
        "--out",
        str(tmp_path / "a"),
        "--quiet",
        "--json",
    )
    assert res.returncode == 0, res.stderr
    s = json.loads(res.stdout)
    first = pathlib.Path(s["mcap"])
    assert first.name.startswith(f"rehearsal-{SOLSTICE}-orbit-")
    assert (
        s["season"],
        s["date"],
        s["t_start_utc"],
        s["latitude_deg"],
        s["longitude_deg"],
        s["utc_offset_h"],
        s["station_radius_m"],
    ) == (None, SOLSTICE, _iso(SEATTLE_DAWN), 47.6, -122.3, -8.0, 5000.0)
    assert 4900.0 < s["max_radius_m"] < 5100.0
    rc = RecordedConfig.from_recording(first)
    site = rc.vehicle_params.site
    assert (site.latitude_deg, site.longitude_deg, site.utc_offset_h) == (47.6, -122.3, -8.0)
    assert rc.planner_params.site == site
    assert rc.t_start == SEATTLE_DAWN and rc.raw["date"] == SOLSTICE and rc.raw["dawn_utc"] == _iso(SEATTLE_DAWN)
    assert rc.rehearsal["date"] == SOLSTICE and rc.station_radii() == (5000.0, 5300.0)
    assert rc.vehicle_config.station.radius == 5300.0 and rc.vehicle_config.autopilot.orbit_radius == 5000.0
    assert "--date" in rc.vehicle_command
    states = [m.json() for m in open_recording(first).iter_messages([tp.STATE_TOPIC])]
    assert states[0]["t"] == SEATTLE_DAWN and states[-1]["t"] == SEATTLE_DAWN + 180.0
    fixes = [m.json() for m in open_recording(first).iter_messages([LOCATION_TOPIC])]
    assert fixes and all(abs(f["latitude"] - 47.6) < 0.1 and abs(f["longitude"] + 122.3) < 0.1 for f in fixes)
    # the vehicle flew the overridden aircraft written beside the recording, fenced at 5300 m
    # (/params is not checked: it is recorded only when a state arrived before the list did)
    from sitl_aircraft.vehicle import load_vehicle_config

    vcfg = load_vehicle_config(first.with_suffix(".vehicle.toml"))
    assert vcfg.station.radius == 5300.0 and load_params(vcfg.aircraft) == rc.vehicle_params
    # --like: the same site, date, station, states
    again = _cli("gcs_planner.cli", "rehearse", "--like", str(first), "--out", str(tmp_path / "b"), "--quiet", "--json")
    assert again.returncode == 0, again.stderr
    second = pathlib.Path(json.loads(again.stdout)["mcap"])
    rc2 = RecordedConfig.from_recording(second)
    assert (rc2.vehicle_params, rc2.t_start, rc2.raw["date"], rc2.station_radii()) == (
        rc.vehicle_params,
        rc.t_start,
        SOLSTICE,
        (5000.0, 5300.0),
    )
    assert flight_content(first) == flight_content(second)


@pytest.mark.slow
@pytest.mark.parametrize(
    "args, what",
    [
        (("--date", "2026-13-01"), "date '2026-13-01' is not YYYY-MM-DD"),
        (("--site", "95,0"), "latitude 95 is out of range"),
        (("--site", "78,15", "--date", "2026-12-21"), "the sun does not rise on 2026-12-21 at 78 deg latitude"),
        (("--date", SOLSTICE, "--season", "winter"), "not allowed with argument"),
        (("--start", "noon"), "is not an ISO 8601 date-time"),
    ],
)
def test_bad_site_or_date_is_one_line(tmp_path: pathlib.Path, args: tuple[str, ...], what: str) -> None:
    """rehearse, baseline and sitl-aircraft: one line, exit 2, no traceback, no recording."""
    out = tmp_path / "logs"
    runs = [
        subprocess.Popen(
            [sys.executable, "-m", module, *cmd], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
        )
        for module, cmd in (
            ("gcs_planner.cli", ("rehearse", "--hours", "0.05", "--planner", "orbit", "--out", str(out), *args)),
            ("gcs_planner.cli", ("baseline", "--hours", "0.05", *args)),
            ("sitl_aircraft.cli", ("--hours", "0.01", "--free-run", *args)),
        )
    ]
    for proc in runs:
        stdout, err = proc.communicate(timeout=120.0)
        err = err.strip()
        assert proc.returncode == 2, (proc.args, stdout, err)
        assert "Traceback" not in err and len(err.splitlines()) == 1 and what in err, (proc.args, err)
    assert not out.exists()


# ------------------------------------------------------------------------------ multi-day
@pytest.mark.slow
def test_sun_tables_cover_runs_longer_than_a_day() -> None:
    """A 30 h run from the solstice dawn at 47.6 N: the vehicle's sun columns and the
    model-alone baseline see the second day's sunrise (the tables span the run, not a day)."""
    import numpy as np

    from gcs_planner.planners.baselines import fly_baseline
    from sitl_aircraft.vehicle import VehicleConfig, VehicleModel

    p = apply_overrides(load_params(), parse_site(SEATTLE))
    second_dawn = sunrise_utc(dt.date(2026, 6, 22), p.site)
    n = 30 * 3600
    cols = np.asarray(VehicleModel(VehicleConfig(), p).sun_columns(SEATTLE_DAWN, n))
    up = cols[2] > 0.0  # sun vector's up component, step k at SEATTLE_DAWN + k
    k = int(second_dawn - SEATTLE_DAWN)
    assert not up[k - 120] and up[k + 120] and up[n - 1]
    res = fly_baseline(p, None, "orbit", hours=30.0, t_start=SEATTLE_DAWN)
    day2 = res.t[1:] > second_dawn + 600.0
    assert res.t[-1] == SEATTLE_DAWN + n and (res.p_solar[day2] > 0.0).all()

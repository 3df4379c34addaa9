"""Tests of gcs_planner.tools.report: figures and the Table-12 summary of synthetic recordings."""

from __future__ import annotations

import datetime as dt
import math
import pathlib

import pytest
from test_export import truncate_copy, write_synthetic_recording

from gcs_planner.log.flight import load_flight
from gcs_planner.log.run_config import AssumedConfigWarning
from gcs_planner.tools.report import (
    ReportError,
    make_report,
    orbit_window_text,
    summary_rows,
    sun_times,
)

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="session")  # not torn down when the run's order interleaves modules
def recordings(tmp_path_factory: pytest.TempPathFactory) -> list[pathlib.Path]:
    d = tmp_path_factory.mktemp("recs")
    nmpc = d / "run_a.mcap"
    orbit = d / "run_b.mcap"
    write_synthetic_recording(nmpc, hours=1.0, planner="nmpc", season="winter")
    write_synthetic_recording(orbit, hours=1.0, planner="orbit", season="winter", gain=0.8)
    return [nmpc, orbit]


def _check_files(files: list[pathlib.Path]) -> None:
    assert files, "no files written"
    for f in files:
        assert f.exists() and f.stat().st_size > 0, f
        if f.suffix == ".png":
            assert f.read_bytes()[:8] == PNG_MAGIC, f
            assert f.stat().st_size > 10_000, f  # something was drawn
    assert files[-1].name == "summary.md"


@pytest.mark.slow
def test_report_two_recordings(recordings: list[pathlib.Path], tmp_path: pathlib.Path) -> None:
    files = make_report(recordings, tmp_path / "rep", orbit_time=0.5)
    _check_files(files)
    names = {f.name for f in files}
    assert {
        "energy.png",
        "power_nmpc_winter.png",
        "path_nmpc_winter.png",
        "timeline_nmpc_winter.png",
        "orbit_nmpc_winter.png",
        "power_orbit_winter.png",
        "timeline_orbit_winter.png",
        "summary.md",
    } <= names
    text = (tmp_path / "rep" / "summary.md").read_text()
    assert "| nmpc | winter |" in text and "| orbit | winter |" in text
    assert "[kWh]" in text and "improvement" in text
    assert "| battery capacity [MJ] | final SOC [%] |" in text and "vehicle_params (martin2018)" in text
    rows = {r["planner"]: r for r in summary_rows([load_flight(p) for p in recordings])}
    assert rows["orbit"]["improvement_kWh"] is None
    imp = rows["nmpc"]["improvement_kWh"]
    assert imp == pytest.approx((rows["nmpc"]["TE_end_MJ"] - rows["orbit"]["TE_end_MJ"]) / 3.6)
    assert imp > 0
    assert f"{imp:.2f}" in text
    assert rows["nmpc"]["n_solves"] >= 40 and rows["nmpc"]["n_failed"] >= 1


@pytest.mark.slow  # about 2.7 s
def test_report_default_orbit_time_and_truncated(recordings: list[pathlib.Path], tmp_path: pathlib.Path) -> None:
    """Default orbit at 2 h is moved into a 1 h recording; a chopped file still reports."""
    cut = truncate_copy(recordings[0], tmp_path / "cut.mcap", 0.5)
    files = make_report([cut], tmp_path / "rep")
    _check_files(files)
    text = (tmp_path / "rep" / "summary.md").read_text()
    assert "truncated" in text


def test_label_from_file_name(tmp_path: pathlib.Path) -> None:
    path = tmp_path / "summer_state-machine.mcap"
    write_synthetic_recording(path, hours=0.2, config=False, season="summer")
    with pytest.warns(AssumedConfigWarning, match="no /config message; assuming preset martin2018"):
        f = load_flight(path)
    assert (f.planner, f.season) == ("state-machine", "summer")
    with pytest.warns(AssumedConfigWarning):
        files = make_report([path], tmp_path / "rep", orbit_time=0.0)
    assert any(p.name == "orbit_state_machine_summer.png" for p in files)
    assert "vehicle data from assumed preset martin2018" in (tmp_path / "rep" / "summary.md").read_text()


def test_bad_input(recordings: list[pathlib.Path], tmp_path: pathlib.Path) -> None:
    with pytest.raises(ReportError, match="no recordings"):
        make_report([], tmp_path)
    with pytest.raises(ReportError, match="does not exist"):
        make_report([tmp_path / "missing.mcap"], tmp_path)
    with pytest.raises(ReportError, match="orbit time"):
        make_report(recordings[:1], tmp_path, orbit_time=-1.0)
    notmcap = tmp_path / "x.mcap"
    notmcap.write_text("hello")
    with pytest.raises(ReportError, match="x.mcap"):
        make_report([notmcap], tmp_path)


@pytest.mark.slow  # about 3-5 s: reports drawn through the command line
def test_cli_hook(recordings: list[pathlib.Path], tmp_path: pathlib.Path) -> None:
    from gcs_planner.cli import (
        main,  # the real command line, with the module's add_cli hook
    )

    assert main(["report", str(recordings[0]), "--out", str(tmp_path / "r"), "--orbit-at", "0.25"]) == 0
    assert (tmp_path / "r" / "summary.md").exists()


# ---------------------------------------------------------------------------------------- clock time
def _write_recording(
    path: pathlib.Path,
    t0: float,
    seconds: int,
    *,
    loiter: tuple[int, int] = (0, 0),
    summary: dict | None = None,
    step: int = 1,
) -> pathlib.Path:
    """A small recording: full /config (martin2018 at Albuquerque, UTC-7), a state every
    ``step`` s for ``seconds`` from UNIX ``t0`` on the station circle, LOITER in the seconds
    ``loiter``, held for the first 3 s, events, and ``summary`` as /summary."""
    from gcs_planner.log import topics as tp
    from gcs_planner.log.run_config import config_record
    from gcs_planner.log.writer import Recorder
    from gcs_planner.run_settings import RehearsalConfig
    from sitl_aircraft.params import load_params

    params = load_params("martin2018")
    cap = params.battery.capacity
    with Recorder(path, flush_period_s=5.0) as rec:
        rec.write(
            tp.CONFIG_TOPIC,
            config_record(RehearsalConfig(planner="orbit", hours=seconds / 3600.0), vehicle_params=params, t_start=t0),
            t0,
        )
        for i in range(0, seconds, step):
            th = i * 33.0 / 3000.0
            mode = "LOITER" if loiter[0] <= i < loiter[1] else "GUIDED"
            st = tp.VehicleState(
                t=t0 + i,
                x=3000.0 * math.cos(th),
                y=3000.0 * math.sin(th),
                h=18288.0,
                V=33.0,
                gamma=0.0,
                psi=th + math.pi / 2,
                E=0.5 * cap - 2800.0 * i,
                p_solar=0.0,
                p_required=2800.0,
                p_battery=-2800.0,
                mode=mode,
                holding=i < 3,
            )
            rec.write(tp.STATE_TOPIC, st.as_dict(), st.t)
            if i == loiter[0] and loiter[1] > loiter[0]:  # (a multiple of step)
                rec.write(
                    tp.EVENT_TOPIC,
                    tp.EventRecord("statustext", "GCS heartbeat lost: LOITER", "warning").as_dict(),
                    st.t,
                )
        if summary is not None:
            rec.write(tp.SUMMARY_TOPIC, summary, t0 + seconds - 1)
    return path


def _winter_dawn() -> float:
    from sitl_aircraft.mission import SEASONS, dawn_utc
    from sitl_aircraft.params import load_params

    return dawn_utc(SEASONS["winter"], load_params("martin2018").site)


def _local(t: float, offset_h: float = -7.0) -> str:
    return dt.datetime.fromtimestamp(round(t + offset_h * 3600.0), dt.UTC).strftime("%H:%M")


def test_a_recording_shorter_than_the_orbit_window_is_summarised_as_drawn(tmp_path: pathlib.Path) -> None:
    """Summary.md said "2 h after the start, 8 min" of a recording of 3 minutes whose
    orbit figure shows its whole 3 minutes; now both give the window drawn."""
    t0 = _winter_dawn()
    rec = _write_recording(tmp_path / "short.mcap", t0, 180)
    files = make_report([rec], tmp_path / "rep")
    _check_files(files)
    text = (tmp_path / "rep" / "summary.md").read_text()
    window = orbit_window_text(load_flight(rec), 2.0)
    assert "0.00 h after the start, 3.0 min (moved from 2 h: the recording ends 0.05 h after its start)" in window
    assert f"from {_local(t0)} local ({_local(t0, 0.0)} UTC)" in window
    row = next(line for line in text.splitlines() if line.startswith("| `short.mcap` | UTC-7 |"))
    assert window in row
    assert "2 h after the start of each recording, 8 min" not in text  # the old, contradicting sentence
    assert orbit_window_text(load_flight(rec), 0.0).endswith(
        "3.0 min (cut short: the recording ends 0.05 h after its start)"
    )


def test_summary_in_clock_time_with_sunset_and_link_health(tmp_path: pathlib.Path) -> None:
    """A recording across the winter sunset: start local and UTC, the sunset at the time
    sunrise_utc's definition gives (the sun's centre through the horizon), the night shaded,
    the LOITER span, and the /summary's link counters, in summary.md and summary_rows."""
    from sitl_aircraft.mission import SEASONS
    from sitl_aircraft.params import load_params
    from sitl_aircraft.sun import SunTable

    site = load_params("martin2018").site
    midnight = dt.datetime.combine(SEASONS["winter"].date, dt.time(0), tzinfo=dt.UTC).timestamp() + 7 * 3600.0
    sunset = SunTable.compute(site, load_params("martin2018").solar, midnight, midnight + 86400.0).crossings()[1][0]
    t0 = float(round(sunset - 600.0))
    counters = {
        "plans_flown": 7,
        "n_rejected": 1,
        "failsafe_s": 120.0,
        "stalls": 2,
        "rx_dropped_foreign": 31,
        "rx_bad_signature": 4,
        "states_rejected": 5,
        "state_jumps": 0,
        "rebinds": 0,
    }
    rec = _write_recording(tmp_path / "dusk.mcap", t0, 1200, loiter=(300, 420), summary=counters)
    f = load_flight(rec)
    sun = sun_times(f)
    assert sun.up_at_start and sun.rises == [] and len(sun.sets) == 1 and abs(sun.sets[0] - sunset) < 1.0
    files = make_report([rec], tmp_path / "rep")
    _check_files(files)
    assert (tmp_path / "rep" / "timeline_orbit_winter.png").stat().st_size > 20_000
    text = (tmp_path / "rep" / "summary.md").read_text()
    local0 = dt.datetime.fromtimestamp(t0 - 7 * 3600.0, dt.UTC).strftime("%Y-%m-%d %H:%M")
    utc0 = dt.datetime.fromtimestamp(t0, dt.UTC).strftime("%Y-%m-%d %H:%M")
    assert f"| `dusk.mcap` | UTC-7 | {local0} | {utc0} |" in text
    assert f"| — | {_local(sunset)} |" in text  # no sunrise, the sunset
    assert "| `dusk.mcap` | 7 | 1 | 120 | 2 | 31 | 4 | 5 | 0 | 0 | 0 |" in text
    (row,) = summary_rows([f])
    assert row["rx_dropped_foreign"] == 31 and row["failsafe_s"] == 120.0 and row["telemetry_gaps"] == 0
    assert row["soc_min"] == pytest.approx(f.soc[-1]) and row["soc_min"] < 0.5


def test_link_health_without_a_summary_is_a_dash(recordings: list[pathlib.Path], tmp_path: pathlib.Path) -> None:
    cut = truncate_copy(recordings[0], tmp_path / "cut.mcap", 0.3)
    make_report([cut], tmp_path / "rep")
    text = (tmp_path / "rep" / "summary.md").read_text()
    row = next(line for line in text.splitlines() if line.startswith("| `cut.mcap` | — |"))
    assert row.count("—") == 9


def test_clock_labels() -> None:
    """The figures' clock: local time past midnight gets +Nd, zones are named as UTC offsets."""
    from gcs_planner.tools.report import _clock_text, _hhmm, _local_midnight, _zone

    assert (_hhmm(7.25), _hhmm(25.5), _hhmm(49.0), _hhmm(25.5, days=False)) == (
        "07:15",
        "01:30 +1d",
        "01:00 +2d",
        "01:30",
    )
    assert (_zone(-7.0), _zone(5.5), _zone(0.0)) == ("UTC-7", "UTC+5:30", "UTC+0")
    t = dt.datetime(2016, 12, 21, 14, 15, tzinfo=dt.UTC).timestamp()  # 07:15 at UTC-7
    assert _clock_text(t, -7.0) == "07:15" and _clock_text(t, -7.0, date=True) == "2016-12-21 07:15"
    assert _local_midnight(t, -7.0) == dt.datetime(2016, 12, 21, 7, 0, tzinfo=dt.UTC).timestamp()
    assert _clock_text(t + 18 * 3600.0, -7.0, date=True) == "2016-12-22 01:15"


@pytest.mark.slow  # about 3.5 s
def test_a_second_day_is_marked(tmp_path: pathlib.Path) -> None:
    """26 h from the winter dawn: two sunrises, the second on the next local day (+1d), in
    summary.md as on the figures' clock."""
    t0 = _winter_dawn() - 600.0
    rec = _write_recording(tmp_path / "days.mcap", t0, 26 * 3600, step=60)
    sun = sun_times(load_flight(rec))
    assert len(sun.rises) == 2 and len(sun.sets) == 1 and not sun.up_at_start
    make_report([rec], tmp_path / "rep")
    text = (tmp_path / "rep" / "summary.md").read_text()
    rises = f"{_local(sun.rises[0])}, {_local(sun.rises[1])} +1d"
    assert f"| {rises} | {_local(sun.sets[0])} |" in text

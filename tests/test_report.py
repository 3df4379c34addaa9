"""Tests of gcs_planner.tools.report: figures and the Table-12 summary of synthetic recordings."""

from __future__ import annotations

import pathlib

import pytest

from gcs_planner.tools.report import ReportError, make_report, summary_rows
from gcs_planner.log.flight import load_flight
from gcs_planner.log.run_config import AssumedConfigWarning
from test_export import truncate_copy, write_synthetic_recording

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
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


def test_report_two_recordings(recordings: list[pathlib.Path], tmp_path: pathlib.Path) -> None:
    files = make_report(recordings, tmp_path / "rep", orbit_time=0.5)
    _check_files(files)
    names = {f.name for f in files}
    assert {"energy.png", "power_nmpc_winter.png", "path_nmpc_winter.png",
            "orbit_nmpc_winter.png", "power_orbit_winter.png", "summary.md"} <= names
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


def test_report_default_orbit_time_and_truncated(recordings: list[pathlib.Path],
                                                 tmp_path: pathlib.Path) -> None:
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


def test_cli_hook(recordings: list[pathlib.Path], tmp_path: pathlib.Path) -> None:
    from gcs_planner.cli import main  # the real command line, with the module's add_cli hook

    assert main(["report", str(recordings[0]), "--out", str(tmp_path / "r"), "--orbit-at", "0.25"]) == 0
    assert (tmp_path / "r" / "summary.md").exists()

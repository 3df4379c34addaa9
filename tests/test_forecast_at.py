"""``forecast --from LOG --at H`` reads its start state through the MCAP index
(gcs_planner.forecast.cli.start_from_recording, RecordingReader.message_times and the
time-bounded iter_messages) and gives exactly the state the full decode (load_flight) gives:
on a rehearsal's recording, a truncated one, one still being written, and a synthetic one with
repeated and backward times, bad payloads and small chunks."""

from __future__ import annotations

import json
import pathlib
import shutil
import subprocess
import sys

import numpy as np
import pytest
from helpers import run_once

from gcs_planner.forecast.cli import start_from_recording
from gcs_planner.forecast.model import ForecastError
from gcs_planner.log import topics as tp
from gcs_planner.log.flight import load_flight
from gcs_planner.log.reader import RecordingReader, open_recording
from gcs_planner.log.writer import Recorder
from sitl_aircraft.layout import STATE
from sitl_aircraft.mission import Station


def _reference(path: pathlib.Path, at_h: float | None) -> tuple[float, np.ndarray, object, Station, str]:
    """The start state as the full decode gives it (what start_from_recording did before)."""
    fl = load_flight(path)
    t = fl.t
    if at_h is None:
        k = t.size - 1
    else:
        assert 0.0 <= at_h <= (t[-1] - t[0]) / 3600.0 + 1e-9
        k = min(int(np.searchsorted(t, t[0] + at_h * 3600.0 - 1e-6)), t.size - 1)
    x = np.array([fl.states[name][k] for name in STATE], dtype=float)
    station = Station(fl.vehicle.station_radius, fl.vehicle.station_radius_hard)
    return float(t[k]), x, fl.recorded.vehicle_params, station, f"{path} at {(t[k] - t[0]) / 3600.0:.3f} h"


def _assert_same(path: pathlib.Path, at_h: float | None, spy: "_Spy | None" = None) -> None:
    t, x, params, station, source = _reference(path, at_h)
    if spy is not None:
        spy.active = True
    try:
        got = start_from_recording(path, at_h)
    finally:
        if spy is not None:
            spy.active = False
    assert got.t == t, (at_h, got.t, t)
    np.testing.assert_array_equal(got.state, x)
    assert got.params == params and (got.station.radius, got.station.radius_hard) == (
        station.radius,
        station.radius_hard,
    )
    assert got.source == source


def orbit_rehearsal(tmp_path_factory: pytest.TempPathFactory, *extra: str) -> dict:
    """The summary of ``gcs-planner rehearse --planner orbit --hours 0.2 --quiet --json [extra]``
    (a subprocess: the whole command), flown once for the whole test run whichever test asks
    first (this module's recording, tests/test_wind.py's calm and 15@270 flights, the report
    of tests/test_wind_forecast.py), with its exit status as ``returncode`` (a wind that carries
    the orbit over the fence ends with 1); its files are only read (or copied first)."""

    def fly(out: pathlib.Path) -> dict:
        res = subprocess.run(
            [
                sys.executable,
                "-m",
                "gcs_planner.cli",
                "rehearse",
                "--planner",
                "orbit",
                "--hours",
                "0.2",
                "--out",
                str(out),
                "--quiet",
                "--json",
                *extra,
            ],
            capture_output=True,
            text=True,
            timeout=600,
        )
        assert res.stdout, res.stderr
        return {**json.loads(res.stdout), "returncode": res.returncode}

    return run_once(tmp_path_factory, "orbit-0.2h" + "".join(f"-{a.replace('/', '_')}" for a in extra), fly)


@pytest.fixture(scope="module")
def recording(tmp_path_factory: pytest.TempPathFactory) -> pathlib.Path:
    s = orbit_rehearsal(tmp_path_factory)
    assert s["returncode"] == 0, s
    return pathlib.Path(s["mcap"])  # read only, or copied first


def _span_h(path: pathlib.Path) -> float:
    t = load_flight(path).t
    return float((t[-1] - t[0]) / 3600.0)


class _Spy:
    """Counts the state-topic reads of RecordingReader.iter_messages, with and without a span."""

    def __init__(self, monkeypatch: pytest.MonkeyPatch) -> None:
        self.bounded = self.whole = 0
        self.active = False
        orig = RecordingReader.iter_messages

        def spy(reader, topics=None, **kw):  # type: ignore[no-untyped-def]
            if self.active and topics is not None and tp.STATE_TOPIC in topics:
                if kw.get("start_ns") is not None and kw.get("end_ns") is not None:
                    self.bounded += 1
                else:
                    self.whole += 1
            return orig(reader, topics, **kw)

        monkeypatch.setattr(RecordingReader, "iter_messages", spy)


@pytest.mark.slow
def test_the_indexed_read_gives_the_full_decodes_state(
    recording: pathlib.Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    span = _span_h(recording)
    assert open_recording(recording).indexed and span > 0.19
    spy = _Spy(monkeypatch)
    for at in (0.0, 1e-7, 0.05, 0.1, 0.1 + 0.5 / 3600.0, span - 1.0 / 3600.0, span, span + 5e-10, None):
        _assert_same(recording, at, spy)
    assert spy.whole == 0 and spy.bounded >= 9 * 2  # only spans of log time were read, never the whole topic


@pytest.mark.slow  # the module's recording: a 0.2 h orbit rehearsal flown once a run (about 5 s)
def test_message_times_are_the_log_times_of_the_messages(recording: pathlib.Path) -> None:
    r = open_recording(recording)
    times = r.message_times(tp.STATE_TOPIC)
    assert times == sorted(m.log_time_ns for m in r.iter_messages([tp.STATE_TOPIC]))
    assert r.message_times("/no/such/topic") == []
    lo, hi = times[100], times[110]
    got = [m.log_time_ns for m in r.iter_messages([tp.STATE_TOPIC], start_ns=lo, end_ns=hi)]
    assert got == [t for t in times if lo <= t <= hi]


@pytest.mark.slow  # the module's recording: a 0.2 h orbit rehearsal flown once a run (about 5 s)
def test_a_truncated_recording_is_scanned_and_gives_the_same_state(
    recording: pathlib.Path, tmp_path: pathlib.Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    cut = tmp_path / "cut.mcap"
    data = recording.read_bytes()
    cut.write_bytes(data[: int(len(data) * 0.6)])
    r = open_recording(cut)
    assert not r.indexed and r.message_times(tp.STATE_TOPIC) is None
    span = _span_h(cut)
    assert 0.05 < span < 0.19
    spy = _Spy(monkeypatch)
    for at in (0.0, 0.05, span, None):
        _assert_same(cut, at, spy)
    assert spy.whole == 4
    with pytest.raises(ForecastError, match="outside the recording"):
        start_from_recording(cut, span + 0.01)


@pytest.mark.slow  # the module's recording: a 0.2 h orbit rehearsal flown once a run (about 5 s)
def test_a_recording_still_being_written_is_read(recording: pathlib.Path, tmp_path: pathlib.Path) -> None:
    """A recorder that has flushed but not closed: no summary yet; the states so far."""
    r = open_recording(recording)
    config = next(r.iter_messages([tp.CONFIG_TOPIC])).json()
    states = [m.json() for m in r.iter_messages([tp.STATE_TOPIC])][:300]
    path = tmp_path / "growing.mcap"
    rec = Recorder(path, flush_period_s=10.0)
    try:
        rec.write(tp.CONFIG_TOPIC, config, states[0]["t"])
        for s in states:
            rec.write(tp.STATE_TOPIC, s, s["t"])
        rec.flush()
        assert not open_recording(path).indexed
        _assert_same(path, None)
        _assert_same(path, 0.02)
        with pytest.raises(ForecastError, match="outside the recording"):
            start_from_recording(path, 1.0)
    finally:
        rec.close()
    assert open_recording(path).indexed
    _assert_same(path, 0.02)


@pytest.mark.slow  # the module's recording: a 0.2 h orbit rehearsal flown once a run (about 5 s)
def test_repeated_and_backward_times_bad_payloads_and_small_chunks(
    recording: pathlib.Path, tmp_path: pathlib.Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Holds (one state repeated with its time), a restart (time going back), payloads that do
    not decode (among them the first and the last by time), and chunks of a few states: the
    index path gives the full decode's state at every time, on the chunk boundaries too."""
    r = open_recording(recording)
    config = next(r.iter_messages([tp.CONFIG_TOPIC])).json()
    base = [m.json() for m in r.iter_messages([tp.STATE_TOPIC])][:200]
    t0 = base[0]["t"]
    path = tmp_path / "odd.mcap"
    with Recorder(path, flush_period_s=1e6, chunk_size_bytes=3000, foxglove=False) as rec:
        rec.write(tp.CONFIG_TOPIC, config, t0)
        rec.write(tp.STATE_TOPIC, {"t": t0 - 1.0, "E": 1.0}, t0 - 1.0)  # the first by time: fields missing
        for i, s in enumerate(base[:120]):
            rec.write(tp.STATE_TOPIC, s, s["t"])
            if i % 17 == 5:  # held: the same time again, another battery
                rec.write(tp.STATE_TOPIC, {**s, "E": s["E"] + 1.0, "holding": True}, s["t"])
            if i == 40:
                rec.write(tp.STATE_TOPIC, {"t": s["t"] + 0.5}, s["t"] + 0.5)  # fields missing
        for s in base[60:140]:  # a restart: back to an earlier time, then on
            rec.write(tp.STATE_TOPIC, {**s, "E": s["E"] - 5.0}, s["t"])
        last_t = base[139]["t"] + 3.0
        rec.write(tp.STATE_TOPIC, {"t": last_t + 1.0, "h": 1.0}, last_t + 1.0)  # the last by time: fields missing
        rec.write(tp.STATE_TOPIC, {**base[139], "t": last_t}, last_t)
        rec.write(tp.STATE_TOPIC, {**base[139], "t": last_t, "E": 1.0}, last_t)  # the last of equals wins
    reader = open_recording(path)
    assert reader.indexed and len(reader._summary.chunk_indexes) > 20  # noqa: SLF001 (the test needs the chunk count)
    span = _span_h(path)
    spy = _Spy(monkeypatch)
    fl = load_flight(path)
    ats = (
        [0.0, span, None]
        + [float((t - fl.t[0]) / 3600.0) for t in fl.t[::7]]
        + [float((t - fl.t[0]) / 3600.0 + 0.3 / 3600) for t in fl.t[::11]]
    )
    for at in ats:
        if at is None or at <= span + 1e-9:
            _assert_same(path, at, spy)
    assert spy.whole == 0 and spy.bounded > 0
    assert start_from_recording(path, None).state[STATE.E] == 1.0


@pytest.mark.slow  # the module's recording: a 0.2 h orbit rehearsal flown once a run (about 5 s)
def test_out_of_range_at_is_one_line(recording: pathlib.Path, tmp_path: pathlib.Path) -> None:
    cut = tmp_path / "cut.mcap"
    shutil.copyfile(recording, cut)
    with open(cut, "r+b") as f:
        f.truncate(cut.stat().st_size // 2)
    for path in (recording, cut):
        res = subprocess.run(
            [sys.executable, "-m", "gcs_planner.cli", "forecast", "--from", str(path), "--at", "5"],
            capture_output=True,
            text=True,
            timeout=120,
        )
        lines = [ln for ln in res.stderr.splitlines() if ln.strip()]
        assert res.returncode == 2 and len(lines) == 1 and "outside the recording (0 to" in lines[0], res.stderr

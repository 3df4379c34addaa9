"""Every config reader refuses a deeply nested TOML in one line,
``--speedup 0`` is refused, ``forecast --state`` refuses states outside the envelope naming the
field and its range, two rehearsals started in the same second in one ``--out`` get files of
their own, and ``fly`` on a busy port leaves no file."""

from __future__ import annotations

import datetime as dt
import json
import socket
import subprocess
import sys
import threading
import types
from pathlib import Path

import pytest

from gcs_planner.cli import main as gcs_main
from gcs_planner.planning_config import load_planning_config
from gcs_planner.run_settings import RehearsalConfig
from gcs_planner.runs import rehearse as rehearse_mod
from gcs_planner.runs.rehearse import rehearse, reserve_name
from gcs_planner.sweep.spec import load_spec
from sitl_aircraft.params import ConfigError, load_params, parse_override
from sitl_aircraft.vehicle.config import load_vehicle_config

DEPTH = 100_000


@pytest.fixture(scope="module")
def deep(tmp_path_factory) -> Path:
    """``x = [[[...]]]``, 10^5 levels."""
    p = tmp_path_factory.mktemp("deep") / "deep.toml"
    p.write_text("x = " + "[" * DEPTH + "]" * DEPTH + "\n")
    return p


@pytest.fixture(scope="module")
def deep_table(tmp_path_factory) -> Path:
    """Inline tables 10^5 levels deep: ``x = {a = {a = ...}}``."""
    p = tmp_path_factory.mktemp("deep") / "deep_table.toml"
    p.write_text("x = " + "{a = " * DEPTH + "1" + "}" * DEPTH + "\n")
    return p


@pytest.mark.parametrize(
    "reader",
    [load_params, load_vehicle_config, load_planning_config, load_spec],
    ids=["aircraft", "vehicle", "planning", "sweep"],
)
@pytest.mark.parametrize("which", ["deep", "deep_table"])
def test_every_config_reader_refuses_a_deeply_nested_toml_in_one_line(reader, which, request):
    path = request.getfixturevalue(which)
    with pytest.raises(ConfigError, match="nested too deeply") as exc:
        reader(path)
    assert str(path) in str(exc.value) and "\n" not in str(exc.value)


def test_a_moderately_nested_toml_is_refused_too_before_anything_recurses_on_it(tmp_path):
    p = tmp_path / "forty.toml"
    p.write_text("x = " + "[" * 40 + "]" * 40 + "\n")  # parses, but deeper than any configuration
    with pytest.raises(ConfigError, match="at most 32 levels"):
        load_params(p)
    with pytest.raises(ConfigError, match="too deeply"):
        parse_override("battery.x=" + "[" * DEPTH + "]" * DEPTH)


@pytest.mark.slow
@pytest.mark.parametrize(
    "cmd",
    [
        ["gcs_planner.cli", "rehearse", "--aircraft"],
        ["gcs_planner.cli", "rehearse", "--vehicle-config"],
        ["gcs_planner.cli", "rehearse", "--planning-config"],
        ["gcs_planner.cli", "sweep"],
        ["sitl_aircraft.cli", "--config"],
    ],
    ids=["rehearse-aircraft", "rehearse-vehicle", "rehearse-planning", "sweep", "sitl-aircraft"],
)
def test_the_commands_say_it_in_one_line(cmd, deep, tmp_path):
    p = subprocess.run(
        [
            sys.executable,
            "-m",
            *cmd,
            str(deep),
            "--out" if cmd[0] == "gcs_planner.cli" else "--hours",
            str(tmp_path) if cmd[0] == "gcs_planner.cli" else "0.1",
        ],
        capture_output=True,
        text=True,
        timeout=120,
    )
    lines = p.stderr.strip().splitlines()
    assert p.returncode == 2, p.stderr[-500:]
    assert len(lines) == 1 and "nested too deeply" in lines[0] and "Traceback" not in p.stderr, p.stderr[-500:]
    assert not any(tmp_path.glob("*.mcap"))


def test_speedup_0_is_refused_not_lockstep(capsys, tmp_path):
    assert gcs_main(["rehearse", "--speedup", "0", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "speedup = 0.0 is out of range (0.001, 100000]" in err[0], err
    assert not list(tmp_path.iterdir())


STATE = {
    "t_utc": "2016-12-21T14:00:00",
    "x": 0.0,
    "y": -3000.0,
    "h": 18288.0,
    "V": 32.6,
    "gamma": 0.0,
    "psi": 0.0,
    "E": 3e7,
}


@pytest.mark.parametrize(
    "field,value,shown",
    [
        ("h", 1e9, "h = 1e+09 m is outside [0, 26289] m"),
        ("V", 0.0, "V = 0 m/s is outside [1, 150] m/s"),
        ("x", 1e30, "x = 1e+30 m is outside [-33000, 33000] m"),
        ("y", -1e30, "y = -1e+30 m is outside"),
        ("h", -1.0, "h = -1 m is outside"),
        ("gamma", 3.0, "gamma = 3 rad is outside"),
        ("psi", 1e6, "psi = 1e+06 rad is outside"),
        ("V", 1e4, "V = 10000 m/s is outside"),
    ],
)
def test_forecast_state_outside_the_envelope_is_one_line_naming_the_field_and_range(
    capsys, tmp_path, field, value, shown
):
    p = tmp_path / "s.json"
    p.write_text(json.dumps({**STATE, field: value}))
    assert gcs_main(["forecast", "--state", str(p)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and shown in err[0] and "martin2018" in err[0], err


def test_a_recording_name_taken_gets_the_next_free_one_even_under_a_race(tmp_path):
    got: list[Path] = []
    threads = [
        threading.Thread(target=lambda: got.append(reserve_name(tmp_path, "rehearsal-winter-orbit-20261224-120000")))
        for _ in range(20)
    ]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert len(set(got)) == 20 and tmp_path / "rehearsal-winter-orbit-20261224-120000.mcap" in got
    assert tmp_path / "rehearsal-winter-orbit-20261224-120000-20.mcap" in got


@pytest.mark.slow
def test_two_rehearsals_started_in_the_same_second_in_one_out_dir_keep_both_recordings(tmp_path, monkeypatch):
    class Frozen(dt.datetime):
        @classmethod
        def now(cls, tz=None):
            return dt.datetime(2026, 12, 24, 12, 0, 0, tzinfo=tz)

    fake = types.SimpleNamespace(**{k: getattr(dt, k) for k in dir(dt) if not k.startswith("_")})
    fake.datetime = Frozen
    monkeypatch.setattr(rehearse_mod, "dt", fake)
    cfg = RehearsalConfig(planner="orbit", hours=0.1, out_dir=tmp_path, progress=False)
    a, b = rehearse(cfg), rehearse(cfg)
    assert Path(a["mcap"]).name == "rehearsal-winter-orbit-20261224-120000.mcap"
    assert Path(b["mcap"]).name == "rehearsal-winter-orbit-20261224-120000-2.mcap"
    assert Path(a["mcap"]).stat().st_size > 10_000 and Path(b["mcap"]).stat().st_size > 10_000
    assert a["hours"] > 0.09 and b["hours"] > 0.09


def test_fly_on_a_busy_port_leaves_no_stub_recording(tmp_path):
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
        p = subprocess.run(
            [
                sys.executable,
                "-m",
                "gcs_planner.cli",
                "fly",
                "--connect",
                f"udpin:127.0.0.1:{port}",
                "--out",
                str(tmp_path),
                "--planner",
                "orbit",
            ],
            capture_output=True,
            text=True,
            timeout=120,
        )
    lines = p.stderr.strip().splitlines()  # (a warning that the link is unsigned may come first)
    assert p.returncode == 1 and f"UDP port {port}" in lines[-1] and "Traceback" not in p.stderr
    assert list(tmp_path.iterdir()) == []
